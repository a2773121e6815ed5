//! The vehicle's decision core: path tracking or the plan loop, modes,
//! control grant, command validation and deadman, stepped with explicit time
//! over two traits: the [`VehicleInterface`] (actuator targets out, measured
//! motion and drive-by-wire status in) and the [`SensorSource`] (sensor data
//! in; the simulated world is one, and moves its ego by the actuator
//! targets).
//!
//! No I/O: the agent feeds it decoded messages and the clock and publishes
//! what it returns. Remote commands are written to the actuator targets in
//! the same call that validates them, so "applied" is the moment
//! [`VehicleCore::on_drive_command`] returns `Ok`.
//!
//! One `VehicleCore`, its methods by job:
//! - this file: the state, construction, the vehicle interface and accessors;
//! - `behaviour.rs`: the mode machine's behaviour per step (events, the
//!   physics step, the plan watchdog, SafeStop, the guards of leaving it);
//! - `grant_protocol.rs`: grant requests, drive commands, tower clocks;
//! - `assistance.rs`: the assistance triggers per step, the request's life,
//!   hand-back's conditions;
//! - `shared_control.rs`: the shield between the operator's commands and
//!   the actuators;
//! - `dbw_health.rs`: what the drive-by-wire box reports, mapped to modes;
//! - `messages.rs`: the state, plan, diagnostics and status messages.
use crate::assist::{AssistParams, Assistance, Monitor, PlanVerdict};
use crate::control::{ActuatorCommand, PathTracker, TrackerParams};
use crate::dbw::driver::{DbwCommand, Health};
use crate::dbw::interface::{VehicleInterface, VehicleMotion};
use crate::dbw::movebox::gear;
use crate::dbw::sim_link::SimDbwLink;
use crate::inputs::{AutonomyInputs, FeedParams, InputError, InputFeed};
use crate::localize::LocalizationFeed;
use crate::modes::{Event, ModeMachine};
use crate::plan_loop::PlanLoop;
use crate::sim::SimWorld;
use crate::teleop::{
    ClockEstimate, ClockParams, ClockSync, CommandLimits, CommandValidator, Deadman, DeadmanParams, Grant,
    GrantManager, Refusal, RejectReason, SampleOutcome, Stage, ValidCommand,
};
use std::collections::BTreeMap;
use tandem_common::codec::header;
use tandem_common::geometry::Polyline;
use tandem_common::msg::{
    grant_request::Action, Counter, DeadmanStage, Diagnostics, DriveCommand, Gaussian2D, Gear, GrantReply,
    GrantRequest, Localization, Mode, ObstaclePoints, PlanSet, PlannedTrajectory, Pose2D, Status, TrackedObject,
    TrackedObjects, VehicleState,
};
use tandem_common::stats::LatencyRecorder;
use tandem_types::{EgoState, SensorFrame, SensorSource};

mod assistance;
mod behaviour;
mod shared_control;
pub use shared_control::{ShieldEvent, ShieldReport};
mod dbw_health;
mod grant_protocol;
mod messages;

/// Everything the core needs to know, from `config/vehicle.toml`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CoreParams {
    /// Autonomous path tracking.
    pub autonomy: TrackerParams,
    /// Remote-command limits.
    pub limits: CommandLimits,
    /// Deadman timing.
    pub deadman: DeadmanParams,
    /// Deceleration of the SafeStop manoeuvre, m/s².
    pub safe_stop_decel_mps2: f64,
    /// Grant expiry without a valid command, ms.
    pub grant_expiry_ms: u32,
    /// Speed below which the vehicle counts as stationary, m/s.
    pub standstill_speed_mps: f64,
    /// A plan older than this (since it was requested) is not driven on:
    /// SafeStop, `plan stale` (default: 3 replan periods), ms.
    pub max_plan_age_ms: u32,
    /// Autonomy this long without a usable NDT match (the localizer lost,
    /// or no scans: dead reckoning): SafeStop, `localization lost`, ms.
    pub max_localization_lost_ms: u32,
    /// The towers' clock-offset estimation.
    pub clock: ClockParams,
    /// When to ask a tower for help, and hand-back's conditions.
    pub assistance: AssistParams,
}

/// Result of a grant request, with the reply to send.
#[derive(Debug, Clone, PartialEq)]
pub struct GrantOutcome {
    /// Reply for the requesting tower.
    pub reply: GrantReply,
    /// Refusal, if refused.
    pub refusal: Option<Refusal>,
}

/// One SafeStop: when the last valid remote command had arrived, when the
/// vehicle entered SafeStop and when it stood still (vehicle clock, s).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SafeStopRecord {
    /// Why, typed.
    pub cause: Event,
    /// Why, as logged (the cause's name, with the fault's detail).
    pub reason: String,
    /// Arrival of the last applied remote command (0 if none yet).
    pub last_command_t_s: f64,
    /// Its sender's stamp on the vehicle clock (0 if none yet).
    pub last_command_sent_t_s: f64,
    /// What the deadman counted from: the freshest applied command's send
    /// time under this grant, or the grant itself when none was applied yet
    /// (0 when it was not armed).
    pub deadman_from_t_s: f64,
    /// SafeStop entry.
    pub safe_stop_t_s: f64,
    /// Standstill (0 while still moving).
    pub standstill_t_s: f64,
}

/// The simulated ego actuated directly, without drive-by-wire.
#[derive(Debug)]
struct DirectActuation;

impl VehicleInterface for DirectActuation {
    fn cycle(&mut self, _now_s: f64, _dt_s: f64, cmd: &DbwCommand, _ego: &EgoState) -> VehicleMotion {
        VehicleMotion::Actuate(ActuatorCommand {
            steering_rad: cmd.steering_rad,
            accel_mps2: cmd.accel_mps2,
        })
    }

    fn driver(&self) -> Option<&crate::dbw::driver::MoveboxDriver> {
        None
    }

    fn driver_mut(&mut self) -> Option<&mut crate::dbw::driver::MoveboxDriver> {
        None
    }

    fn counters(&self) -> Vec<(String, u64)> {
        Vec::new()
    }

    fn name(&self) -> String {
        "sim".into()
    }
}

/// The vehicle core over the sensor source `S` (by default the simulated
/// world).
#[derive(Debug)]
pub struct VehicleCore<S: SensorSource = SimWorld> {
    id: String,
    map_name: String,
    params: CoreParams,
    path: Polyline,
    sensors: S,
    /// The vehicle's state: measured, or the simulated ego's.
    ego: EgoState,
    vehicle: Box<dyn VehicleInterface>,
    tracker: PathTracker,
    autonomy: Option<PlanLoop>,
    feed: InputFeed,
    planner_name: String,
    planner_ms: f64,
    /// A plan took over since the last [`VehicleCore::take_new_plan`].
    new_plan: bool,
    grants: GrantManager,
    validator: CommandValidator,
    deadman: Deadman,
    modes: ModeMachine,
    remote: Option<ValidCommand>,
    actuators: ActuatorCommand,
    rejected: BTreeMap<&'static str, u64>,
    decode_errors: BTreeMap<String, u64>,
    grant_refusals: BTreeMap<&'static str, u64>,
    latency: LatencyRecorder,
    applied: u64,
    deadline_misses: u64,
    t_s: f64,
    progress_m: f64,
    distance_m: f64,
    goal_reached: bool,
    last_seq: u64,
    last_command_t_s: f64,
    last_command_sent_t_s: f64,
    safe_stop_t_s: f64,
    standstill_t_s: f64,
    safe_stops: Vec<SafeStopRecord>,
    /// Clock-offset estimators by tower id (the most recent few).
    clocks: BTreeMap<String, (f64, ClockSync)>,
    /// Tower whose clock the diagnostics show (the last to prove itself).
    clock_tower: String,
    /// What put the vehicle in its current SafeStop.
    stop_cause: Option<Event>,
    /// The grant live when that SafeStop began: its token may resume.
    stop_authority: Option<Grant>,
    /// Commands the agent dropped at its rate bound before decoding.
    rate_limited: u64,
    gaps: CommandGaps,
    /// Remote assistance: the triggers, the request, the records.
    assist: Assistance,
    /// The verdict on the plan that took over last, not yet assessed.
    plan_verdict: Option<PlanVerdict>,
    /// When the assistance triggers were last assessed, s.
    assessed_t_s: f64,
    /// The shield between the operator and the actuators, if on.
    shared: Option<shared_control::SharedControl>,
}

/// Gaps between consecutive applied commands of one grant: at the sender
/// (its stamps: a stall of the tower) and at arrival (the link or the
/// vehicle). Where a long gap was made is the difference of the two.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct CommandGaps {
    /// Largest gap between the send times, ms.
    pub send_max_ms: f64,
    /// Largest gap between the arrivals, ms.
    pub arrival_max_ms: f64,
    /// Send gaps above 100 ms.
    pub send_over_100ms: u64,
    /// Arrival gaps above 100 ms.
    pub arrival_over_100ms: u64,
    /// The five largest arrival gaps: (arrival time s, arrival gap ms, send gap ms).
    pub largest: Vec<(f64, f64, f64)>,
    #[serde(skip)]
    last: Option<(f64, f64)>,
}

impl CommandGaps {
    fn record(&mut self, sent_s: f64, arrived_s: f64) {
        if let Some((ls, la)) = self.last {
            let (gs, ga) = ((sent_s - ls) * 1e3, (arrived_s - la) * 1e3);
            self.send_max_ms = self.send_max_ms.max(gs);
            self.arrival_max_ms = self.arrival_max_ms.max(ga);
            self.send_over_100ms += (gs > 100.0) as u64;
            self.arrival_over_100ms += (ga > 100.0) as u64;
            self.largest.push((arrived_s, ga, gs));
            self.largest.sort_by(|a, b| b.1.total_cmp(&a.1));
            self.largest.truncate(5);
        }
        self.last = Some((sent_s, arrived_s));
    }
}

/// Towers whose clocks are tracked at once; the least recently heard goes.
const MAX_CLOCKS: usize = 16;

fn count<K: Ord>(map: &mut BTreeMap<K, u64>, k: K) {
    *map.entry(k).or_insert(0) += 1;
}

fn counters<K: ToString>(map: &BTreeMap<K, u64>) -> Vec<Counter> {
    map.iter()
        .map(|(k, v)| Counter {
            name: k.to_string(),
            count: *v,
        })
        .collect()
}

impl VehicleCore<SimWorld> {
    /// New core driving `sim` autonomously along its route to the goal,
    /// the simulated ego actuated directly; the autonomy is fed the
    /// simulator's ground truth. `grant_seed` seeds the grant tokens.
    pub fn new(id: &str, map_name: &str, params: CoreParams, sim: SimWorld, grant_seed: u64) -> Self {
        let path = sim.path_to_goal();
        let ego = *sim.ego();
        let feed = InputFeed::truth(&sim).expect("the simulated world has ground truth");
        Self::over(id, map_name, params, path, ego, sim, feed, grant_seed)
    }

    /// Simulated ground truth.
    pub fn sim(&self) -> &SimWorld {
        &self.sensors
    }

    /// Feeds the autonomy from `inputs`, perceiving with `params` on a
    /// thread of its own (the real-time agent): the perceiving inputs and,
    /// for `lidar`, the simulated LiDAR's ray casting leave the control
    /// loop.
    pub fn with_threaded_inputs(
        mut self,
        inputs: AutonomyInputs,
        params: FeedParams,
        localization: Option<LocalizationFeed>,
    ) -> Result<Self, InputError> {
        self.feed = InputFeed::threaded(inputs, params, &mut self.sensors, localization)?;
        Ok(self)
    }
}

impl<S: SensorSource> VehicleCore<S> {
    /// New core over `sensors` with the autonomy fed by `feed`, the vehicle
    /// at `ego`, driving autonomously along `path`. Until
    /// [`VehicleCore::with_vehicle`] it actuates a simulated ego directly,
    /// which needs a simulated world as the sensor source.
    #[allow(clippy::too_many_arguments)]
    pub fn over(
        id: &str,
        map_name: &str,
        params: CoreParams,
        path: Polyline,
        ego: EgoState,
        sensors: S,
        feed: InputFeed,
        grant_seed: u64,
    ) -> Self {
        let rejected = RejectReason::ALL.iter().map(|r| (r.as_str(), 0)).collect();
        Self {
            id: id.to_owned(),
            map_name: map_name.to_owned(),
            params,
            sensors,
            ego,
            vehicle: Box::new(DirectActuation),
            tracker: PathTracker::new(params.autonomy),
            autonomy: None,
            feed,
            planner_name: "tracker".into(),
            planner_ms: 0.0,
            new_plan: false,
            grants: GrantManager::new(params.grant_expiry_ms as u64, grant_seed),
            validator: CommandValidator::new(params.limits),
            deadman: Deadman::new(params.deadman),
            modes: ModeMachine::default(),
            path,
            remote: None,
            actuators: ActuatorCommand::default(),
            rejected,
            decode_errors: BTreeMap::new(),
            grant_refusals: BTreeMap::new(),
            latency: LatencyRecorder::default(),
            applied: 0,
            deadline_misses: 0,
            t_s: 0.0,
            progress_m: 0.0,
            distance_m: 0.0,
            goal_reached: false,
            last_seq: 0,
            last_command_t_s: 0.0,
            last_command_sent_t_s: 0.0,
            safe_stop_t_s: 0.0,
            standstill_t_s: 0.0,
            safe_stops: Vec::new(),
            clocks: BTreeMap::new(),
            clock_tower: String::new(),
            stop_cause: None,
            stop_authority: None,
            rate_limited: 0,
            gaps: CommandGaps::default(),
            assist: Assistance::new(Monitor::new(params.assistance)),
            plan_verdict: None,
            assessed_t_s: f64::NEG_INFINITY,
            shared: None,
        }
    }

    /// Samples the agent dropped at its rate bounds so far.
    pub fn set_rate_limited(&mut self, n: u64) {
        self.rate_limited = n;
    }

    /// Drives the simulated vehicle through the drive-by-wire chain
    /// (driver → CAN → ECU emulator) instead of directly.
    pub fn with_drive_by_wire(mut self, link: SimDbwLink) -> Self {
        self.vehicle = Box::new(link);
        self
    }

    /// Drives `vehicle` (a car on a CAN bus, …) instead of the simulated ego:
    /// the world then follows the vehicle's measured motion.
    pub fn with_vehicle(mut self, vehicle: Box<dyn VehicleInterface>) -> Self {
        self.vehicle = vehicle;
        self
    }

    /// The vehicle interface's name (`sim`, `sim-dbw`, `can:<bus>`).
    pub fn vehicle_name(&self) -> String {
        self.vehicle.name()
    }

    /// Feeds the autonomy from `inputs` (default: the simulator's ground
    /// truth), perceiving with `params`; refused when the sensor source
    /// cannot give them.
    pub fn with_inputs(
        mut self,
        inputs: AutonomyInputs,
        params: FeedParams,
        localization: Option<LocalizationFeed>,
    ) -> Result<Self, InputError> {
        self.feed = InputFeed::new(inputs, params, &self.sensors, localization)?;
        Ok(self)
    }

    /// What the autonomy is fed.
    pub fn inputs(&self) -> AutonomyInputs {
        self.feed.inputs()
    }

    /// The localizer's accuracy against the simulated world's ego so far
    /// (`None` on the truth).
    pub fn localization_report(&self) -> Option<crate::localize::LocalizationReport> {
        self.feed.localization_report()
    }

    /// The perception thread's latest output, if perception runs on one.
    pub fn perceived(&self) -> Option<crate::perception_thread::Perceived> {
        self.feed.perceived()
    }

    /// Drives autonomously with a planner instead of the path tracker.
    /// `planner_name` is what the status reports.
    pub fn with_planner(mut self, plan_loop: PlanLoop, planner_name: &str) -> Self {
        self.autonomy = Some(plan_loop);
        self.planner_name = planner_name.to_owned();
        self
    }

    /// Whether the planner (if any) still runs.
    pub fn planner_alive(&self) -> bool {
        self.autonomy.as_ref().is_none_or(|l| l.alive())
    }

    /// Whether a plan took over since the last call.
    pub fn take_new_plan(&mut self) -> bool {
        std::mem::take(&mut self.new_plan)
    }

    /// The vehicle's state: measured, or the simulated ego's.
    pub fn ego(&self) -> &EgoState {
        &self.ego
    }

    /// Gaps between consecutive applied commands.
    pub fn command_gaps(&self) -> &CommandGaps {
        &self.gaps
    }

    /// Every SafeStop so far (the first 1024).
    pub fn safe_stops(&self) -> &[SafeStopRecord] {
        &self.safe_stops
    }

    /// The drive-by-wire chain, when in use.
    pub fn dbw(&self) -> Option<&SimDbwLink> {
        self.vehicle.as_sim_link_ref()
    }

    /// The drive-by-wire chain, mutable (frame injection, traffic mirroring).
    pub fn dbw_mut(&mut self) -> Option<&mut SimDbwLink> {
        self.vehicle.as_sim_link()
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.modes.mode()
    }

    /// Current actuator targets.
    pub fn actuators(&self) -> ActuatorCommand {
        self.actuators
    }

    /// True once the route's end was reached in autonomous mode and the car stopped.
    pub fn goal_reached(&self) -> bool {
        self.goal_reached
    }

    /// Metres driven so far.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Vehicle time of the last step.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    /// Counts a sample that could not be decoded, by key and reason.
    pub fn count_decode_error(&mut self, key: &str, reason: &str) {
        count(&mut self.decode_errors, format!("{key}:{reason}"));
    }

    /// Counts a control-loop cycle that started late.
    pub fn count_deadline_miss(&mut self) {
        self.deadline_misses += 1;
    }
}

#[cfg(test)]
mod tests;
