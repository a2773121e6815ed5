//! Headless runs: the simulated world driven by the autonomous path tracker
//! in simulated time, as fast as the machine allows. No I/O and no clock:
//! the experiment harnesses, benchmarks and tests build on this.
use crate::control::{PathTracker, TrackerParams};
use crate::sim::{EgoState, Observations, SimWorld};

/// What a headless run did.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadlessRun {
    /// Physics steps taken.
    pub steps: u64,
    /// Simulated time at the end, seconds.
    pub sim_time_s: f64,
    /// Whether the ego stopped at the goal.
    pub goal_reached: bool,
    /// Ego state after every step.
    pub trajectory: Vec<EgoState>,
}

/// Drives `world` along its route with the tracker until the goal, the
/// scenario's time-out or `max_time_s`, stepping `dt_s`; `observe` sees every
/// step's observations.
pub fn drive(
    world: &mut SimWorld,
    tracker: TrackerParams,
    dt_s: f64,
    max_time_s: f64,
    mut observe: impl FnMut(&SimWorld, &Observations),
) -> HeadlessRun {
    let path = world.path_to_goal();
    let mut t = PathTracker::new(tracker);
    let mut run = HeadlessRun {
        steps: 0,
        sim_time_s: 0.0,
        goal_reached: false,
        trajectory: Vec::new(),
    };
    // Half a step of slack absorbs the rounding of the accumulated time.
    while world.t_s() < max_time_s - 0.5 * dt_s && !world.timed_out() {
        let ego = *world.ego();
        let out = t.step(dt_s, &path, ego.pose, ego.speed_mps);
        let obs = world.step(dt_s, out.command);
        observe(world, &obs);
        run.steps += 1;
        run.trajectory.push(*world.ego());
        if out.at_goal && world.ego().speed_mps < 0.05 {
            run.goal_reached = true;
            break;
        }
    }
    run.sim_time_s = world.t_s();
    run
}
