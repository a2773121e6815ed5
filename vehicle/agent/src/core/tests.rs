use super::*;
use crate::config::VehicleConfig;
use crate::plan_loop::{ComputeDelay, InlineExecutor, PlanExecutor};
use crate::world::World;
use std::path::Path;

mod assistance;

const WALL0: u64 = 1_700_000_000_000_000_000;
const DT: f64 = 0.01;

fn cfg() -> VehicleConfig {
    VehicleConfig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml"),
        &[],
    )
    .unwrap()
}

fn core() -> (VehicleCore, Polyline) {
    let cfg = cfg();
    let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
    let path = world.sim.path_to_goal();
    (VehicleCore::new("veh", "track", cfg.core, world.sim, 7), path)
}

/// A planner "thread" under the test's control: requests made before
/// `stall_at_s` are planned and answer `delay_s` later in the core's time,
/// later ones never; every request is kept.
#[derive(Debug)]
struct Scripted {
    inner: InlineExecutor,
    stall_at_s: f64,
    requests: std::sync::Arc<std::sync::Mutex<Vec<crate::autonomy::PlanRequest>>>,
    alive: bool,
}

impl Scripted {
    fn new(
        planner: Box<dyn crate::planning::Planner>,
        a: &crate::autonomy::Autonomy,
        delay_s: f64,
        stall_at_s: f64,
    ) -> Self {
        Self {
            inner: InlineExecutor::new(planner, a, ComputeDelay::Fixed(delay_s)),
            stall_at_s,
            requests: Default::default(),
            alive: true,
        }
    }
}

impl PlanExecutor for Scripted {
    fn submit(&mut self, t_s: f64, req: crate::autonomy::PlanRequest) -> Option<crate::plan_loop::Computed> {
        self.requests.lock().unwrap().push(req.clone());
        (t_s < self.stall_at_s).then(|| self.inner.submit(t_s, req)).flatten()
    }

    fn ready(&mut self, t_s: f64) -> Vec<crate::plan_loop::ReadyPlan> {
        self.inner.ready(t_s)
    }

    fn alive(&self) -> bool {
        self.alive
    }

    fn reset(&mut self) {
        self.inner.reset();
    }
}

fn wall(t: f64) -> u64 {
    WALL0 + (t * 1e9) as u64
}

/// A request sent at `t` by a tower whose clock agrees with `wall`,
/// echoing a state of vehicle time `t` received at once.
fn request_at(t: f64, tower: &str, action: Action, token: u64, resume: bool) -> GrantRequest {
    GrantRequest {
        header: Some(header(tower, wall(t))),
        action: action as i32,
        grant_token: token,
        resume_autonomy: resume,
        echo_clock_t_s: t,
        echo_received_ns: wall(t),
        assistance_request_id: 0,
    }
}

fn ask(c: &mut VehicleCore, t: f64, tower: &str, action: Action, token: u64, resume: bool) -> GrantOutcome {
    c.on_grant_request(t, &request_at(t, tower, action, token, resume))
}

/// Acquires the grant for `tower` at `t` and returns its token.
fn acquire(c: &mut VehicleCore, t: f64, tower: &str) -> u64 {
    let out = ask(c, t, tower, Action::Acquire, 0, false);
    assert!(out.reply.granted, "{:?}", out.refusal);
    out.reply.grant_token
}

/// A command sent at `t` (clocks in step), echoing the state of time `t`
/// received at once.
fn command(tower: &str, token: u64, seq: u64, t: f64, steer: f64, accel: f64) -> DriveCommand {
    skewed(tower, token, seq, t, steer, accel, 0)
}

/// Like [`command`] from a tower whose clock is `skew_ns` ahead of
/// `wall`. Delivered at `t + d`, it is a command that spent `d` on the link.
fn skewed(tower: &str, token: u64, seq: u64, t: f64, steer: f64, accel: f64, skew_ns: i64) -> DriveCommand {
    let tower_wall = |t: f64| (wall(t) as i64 + skew_ns) as u64;
    DriveCommand {
        header: Some(header(tower, tower_wall(t))),
        grant_token: token,
        seq,
        steering_rad: steer,
        accel_mps2: accel,
        gear: Gear::Drive as i32,
        echo_clock_t_s: t,
        echo_received_ns: tower_wall(t),
    }
}

/// Steps from `t` for `secs`, calling `each` before every step.
fn run(c: &mut VehicleCore, t: &mut f64, secs: f64, mut each: impl FnMut(&mut VehicleCore, f64, u64)) {
    let n = (secs / DT).round() as u64;
    for i in 0..n {
        *t += DT;
        each(c, *t, i);
        c.step(*t, DT);
    }
}

#[test]
fn autonomy_drives_the_test_track_to_the_goal() {
    let (mut c, path) = core();
    let (mut t, mut max_lat, mut max_v) = (0.0, 0.0f64, 0.0f64);
    while !c.goal_reached() && t < 120.0 {
        t += DT;
        c.step(t, DT);
        let p = c.sim().ego().pose.p;
        max_lat = max_lat.max(path.project(p, None).lateral.abs());
        max_v = max_v.max(c.sim().ego().speed_mps);
    }
    assert!(max_v < 5.0 * 1.05, "speed overshoot to {max_v} m/s");
    assert!(c.goal_reached(), "goal not reached in {t} s");
    let mut t2 = t;
    run(&mut c, &mut t2, 0.1, |_, _, _| {});
    assert!(max_lat < 0.3, "max lateral error {max_lat} m");
    let nominal = path.length() / 5.0;
    assert!(t > nominal && t < nominal * 1.4, "took {t} s for a nominal {nominal} s");
    let end = path.point_at(path.length());
    assert!(
        c.sim().ego().pose.p.dist(end) < 1.5,
        "stopped {} m from the end",
        c.sim().ego().pose.p.dist(end)
    );
    assert_eq!(c.sim().ego().speed_mps, 0.0);
    assert_eq!(c.mode(), Mode::Autonomous);
}

#[test]
fn tmpc_drives_the_test_track_through_the_drive_by_wire_chain() {
    use crate::autonomy::{ego_geometry, make_planner, Autonomy};
    use crate::planning::{PlannerKind, Reference};
    let cfg = cfg();
    let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
    let db = std::sync::Arc::new(crate::dbw::dbc::Database::load(&cfg.dbw.dbc).unwrap());
    let e = &cfg.sim.ego;
    let link = SimDbwLink::new(db, cfg.dbw.driver, cfg.dbw.ecu_emulator, e.track_m, e.wheelbase_m);
    let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
    let goal = world.sim.goal_s_m();
    let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(e), 1);
    let autonomy = Autonomy::new(cfg.planning, reference, cfg.core.autonomy.speed_mps, Some(goal));
    let plan_loop = PlanLoop::inline(autonomy, planner.unwrap(), ComputeDelay::Zero);
    let mut c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7)
        .with_drive_by_wire(link)
        .with_planner(plan_loop, "tmpc");
    let mut t = 0.0;
    while !c.goal_reached() && t < 90.0 {
        t += DT;
        c.step(t, DT);
        assert_eq!(c.mode(), Mode::Autonomous, "at {t:.2} s: {:?}", c.modes.log());
    }
    assert!(c.goal_reached(), "goal not reached in {t} s");
    assert!(!c.state_msg(0).plan_class.is_empty());
}

/// At the goal the car stops and stays stopped, even when the planner
/// aims past the route's end (as it does when the estimate lags the car):
/// it brakes once within the goal tolerance, stands within a braking
/// distance of there (10 m short of the planner's stop point), and has
/// not moved 10 s later.
#[test]
fn the_car_stops_at_the_goal_and_stays_there_whatever_the_planner_aims_at() {
    use crate::autonomy::{ego_geometry, make_planner, Autonomy};
    use crate::planning::{PlannerKind, Reference};
    let cfg = cfg();
    let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
    let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
    let length = world.sim.path().length();
    // The planner's stop point 10 m beyond the end of the route.
    let autonomy = Autonomy::new(cfg.planning, reference, 3.0, Some(world.sim.goal_s_m() + 10.0));
    let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
    let mut c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7)
        .with_planner(PlanLoop::inline(autonomy, planner, ComputeDelay::Zero), "tmpc");
    let tolerance = cfg.core.autonomy.goal_tolerance_m;
    let mut t = 0.0;
    while length - c.progress_m > tolerance && t < 90.0 {
        t += DT;
        c.step(t, DT);
    }
    assert!(t < 90.0, "the goal tolerance was not reached");
    let (entered, v) = (c.distance_m(), c.sim().ego().speed_mps);
    while !c.goal_reached() && t < 120.0 {
        t += DT;
        c.step(t, DT);
    }
    assert!(c.goal_reached(), "no standstill at the goal in {t} s");
    // Braking at the stop deceleration, after the actuators' response.
    let braking_m = v * v / (2.0 * cfg.core.autonomy.stop_decel_mps2) + 0.3 * v;
    let rolled = c.distance_m() - entered;
    assert!(rolled <= braking_m, "rolled {rolled:.2} m from {v:.2} m/s");
    let stopped = c.distance_m();
    run(&mut c, &mut t, 10.0, |_, _, _| {});
    assert!(c.distance_m() - stopped < 0.01, "moved {} m", c.distance_m() - stopped);
    assert_eq!(c.mode(), Mode::Autonomous);
}

#[test]
fn grant_switches_to_remote_and_commands_drive() {
    let (mut c, _) = core();
    let mut t = 0.0;
    let g = ask(&mut c, t, "rct", Action::Acquire, 0, false);
    assert!(g.reply.granted && g.reply.grant_token != 0);
    assert_eq!(c.mode(), Mode::Remote);
    let token = g.reply.grant_token;
    run(&mut c, &mut t, 2.0, |c, t, i| {
        if i % 2 == 0 {
            c.on_drive_command(t, &command("rct", token, i + 1, t, 0.1, 1.0))
                .unwrap();
        }
    });
    let s = c.sim().ego();
    assert!((s.steering_rad - 0.1).abs() < 1e-9 && s.speed_mps > 1.5, "{s:?}");
    let refused = ask(&mut c, t, "other", Action::Acquire, 0, false);
    assert_eq!(refused.refusal, Some(Refusal::HeldByOther("rct".into())));
    assert_eq!(
        c.on_drive_command(t, &command("other", token, 9999, t, -0.4, 2.0)),
        Err(RejectReason::NotGrantHolder)
    );
    let d = c.diagnostics_msg(0);
    assert_eq!(d.commands_applied, 100);
    assert_eq!(
        d.rejected_commands
            .iter()
            .find(|c| c.name == "not_grant_holder")
            .unwrap()
            .count,
        1
    );
    assert_eq!(
        d.grant_refusals
            .iter()
            .find(|c| c.name == "held_by_other")
            .unwrap()
            .count,
        1
    );
}

#[test]
fn deadman_degrades_then_safe_stops_and_holds() {
    let (mut c, _) = core();
    let mut t = 0.0;
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    run(&mut c, &mut t, 2.0, |c, t, i| {
        if i % 2 == 0 {
            seq += 1;
            c.on_drive_command(t, &command("rct", token, seq, t, 0.05, 1.0))
                .unwrap();
        }
    });
    let last_cmd = t - DT;
    let v0 = c.sim().ego().speed_mps;
    // 150 ms after the last command: degraded, coasting, steering held.
    run(&mut c, &mut t, 0.16, |_, _, _| {});
    assert_eq!(c.mode(), Mode::Remote);
    assert_eq!(c.state_msg(0).deadman, DeadmanStage::Degraded as i32);
    assert!(c.actuators().accel_mps2 <= 0.0 && (c.actuators().steering_rad - 0.05).abs() < 1e-12);
    let v1 = c.sim().ego().speed_mps;
    assert!(v1 <= v0 + 0.16 * 1.0 + 1e-9, "accelerated only until the degrade time");
    run(&mut c, &mut t, 0.1, |_, _, _| {});
    assert_eq!(c.mode(), Mode::Remote);
    // No acceleration commanded; what the powertrain lag still delivers
    // decays from below 1 m/s² with its time constant.
    let tau = cfg().sim.ego.actuators.powertrain_time_constant_s;
    assert!(
        c.sim().ego().speed_mps <= v1 + 1.0 * tau * (-0.16 / tau).exp() + 1e-9,
        "no acceleration while degraded"
    );
    // At 500 ms: SafeStop.
    run(&mut c, &mut t, 0.25, |_, _, _| {});
    assert_eq!(c.mode(), Mode::SafeStop);
    let st = c.status_msg(0);
    let gap = st.safe_stop_t_s - last_cmd;
    assert!((0.4999..0.52).contains(&gap), "SafeStop {gap} s after the last command");
    // Late commands are refused while the grant is still live.
    assert_eq!(
        c.on_drive_command(t, &command("rct", token, 9_999, t, 0.0, 1.0)),
        Err(RejectReason::NotRemoteMode)
    );
    // Brakes at 3 m/s² (once the brake lag has settled) to standstill and holds.
    run(&mut c, &mut t, 0.3, |_, _, _| {});
    let v = c.sim().ego().speed_mps;
    run(&mut c, &mut t, 0.3, |_, _, _| {});
    assert!(c.sim().ego().speed_mps > 0.0, "still braking, not yet stopped");
    let decel = (v - c.sim().ego().speed_mps) / 0.3;
    assert!((decel - 3.0).abs() < 0.1, "decel {decel}");
    run(&mut c, &mut t, 3.0, |_, _, _| {});
    assert_eq!(c.sim().ego().speed_mps, 0.0);
    assert!(c.status_msg(0).standstill_t_s > 0.0);
    assert_eq!(
        c.on_drive_command(t, &command("rct", token, 10_000, t, 0.0, 1.0)),
        Err(RejectReason::NoGrant),
        "the grant lapsed 3 s after the last command"
    );
    let p = c.sim().ego().pose.p;
    run(&mut c, &mut t, 2.0, |_, _, _| {});
    assert_eq!(c.sim().ego().pose.p, p, "holds");
    assert_eq!(c.mode(), Mode::SafeStop);
    // A new grant (same tower, restarted) takes over again.
    let g = ask(&mut c, t, "rct", Action::Acquire, 0, false);
    assert!(g.reply.granted && g.reply.grant_token != token);
    assert_eq!(c.mode(), Mode::Remote);
    assert_eq!(
        c.on_drive_command(t, &command("rct", token, 10_001, t, 0.0, 1.0)),
        Err(RejectReason::BadToken)
    );
}

/// Drives remotely for `secs` from `t` with commands every 20 ms.
fn drive(c: &mut VehicleCore, t: &mut f64, token: u64, seq: &mut u64, secs: f64, accel: f64) {
    run(c, t, secs, |c, t, i| {
        if i % 2 == 0 {
            *seq += 1;
            c.on_drive_command(t, &command("rct", token, *seq, t, 0.0, accel))
                .unwrap();
        }
    });
}

fn refusal(out: GrantOutcome) -> Option<Refusal> {
    out.refusal
}

#[test]
fn release_to_autonomy_or_to_safe_stop_and_resume_with_the_releasers_token() {
    let (mut c, _) = core();
    let mut t = 1.0;
    let token = acquire(&mut c, t, "rct");
    assert_eq!(
        refusal(ask(&mut c, t, "rct", Action::Release, token ^ 1, true)),
        Some(Refusal::BadToken)
    );
    assert!(refusal(ask(&mut c, t, "rct", Action::Release, token, true)).is_none());
    assert_eq!(c.mode(), Mode::Autonomous);
    run(&mut c, &mut t, 1.0, |_, _, _| {});
    assert!(c.sim().ego().speed_mps > 0.5, "autonomy drives on");

    let token = acquire(&mut c, t, "rct");
    ask(&mut c, t, "rct", Action::Release, token, false);
    assert_eq!(c.mode(), Mode::SafeStop);
    assert_eq!(
        refusal(ask(&mut c, t, "", Action::ResumeAutonomy, 0, false)),
        Some(Refusal::Malformed)
    );
    assert_eq!(
        refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)),
        Some(Refusal::NotStandstill),
        "the stop completes first"
    );
    run(&mut c, &mut t, 3.0, |_, _, _| {});
    // "Stop and hold": nobody resumes without the releasing tower's token.
    for (tower, tok) in [("rct", 0), ("other", token), ("rct", token ^ 1)] {
        assert_eq!(
            refusal(ask(&mut c, t, tower, Action::ResumeAutonomy, tok, false)),
            Some(Refusal::NoAuthority),
            "{tower} {tok}"
        );
    }
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)).is_none());
    assert_eq!(c.mode(), Mode::Autonomous);
    assert_eq!(
        refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)),
        Some(Refusal::NotStopped)
    );
    let log: Vec<_> = c.status_msg(0).mode_changes.iter().map(|m| m.reason.clone()).collect();
    assert_eq!(
        log,
        [
            "granted",
            "released to autonomy",
            "granted",
            "released",
            "autonomy resumed"
        ]
    );
    let refusals = c.diagnostics_msg(0).grant_refusals;
    let n = |name: &str| refusals.iter().find(|r| r.name == name).map_or(0, |r| r.count);
    assert_eq!((n("no_authority"), n("not_standstill"), n("bad_token")), (3, 1, 1));
}

#[test]
fn resume_after_a_deadman_needs_the_last_holders_token_even_once_the_grant_lapsed() {
    let (mut c, _) = core();
    let mut t = 0.0;
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
    run(&mut c, &mut t, 4.0, |_, _, _| {});
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(c.state_msg(0).grant_holder.is_empty(), "lapsed");
    assert_eq!(
        refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, 0, false)),
        Some(Refusal::NoAuthority),
        "a name with no token: the hole of the old rule"
    );
    assert_eq!(
        refusal(ask(&mut c, t, "anyone", Action::ResumeAutonomy, 0, false)),
        Some(Refusal::NoAuthority)
    );
    assert!(refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)).is_none());
    assert_eq!(c.mode(), Mode::Autonomous);
}

#[test]
fn a_held_grant_is_not_taken_by_naming_its_holder() {
    let (mut c, _) = core();
    let mut t = 0.0;
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
    // A peer that read "rct" from the state stream asks in its name.
    let out = ask(&mut c, t, "rct", Action::Acquire, 0, false);
    assert_eq!(out.refusal, Some(Refusal::BadToken));
    assert!(!out.reply.granted && out.reply.grant_token == 0);
    // The real holder drives on, undisturbed.
    drive(&mut c, &mut t, token, &mut seq, 0.5, 1.0);
    assert_eq!(c.mode(), Mode::Remote);
    assert_eq!(c.diagnostics_msg(0).commands_applied, seq);
    // With its token it may re-acquire (a reconnect): new token, old one dead.
    let again = ask(&mut c, t, "rct", Action::Acquire, token, false);
    let fresh = again.reply.grant_token;
    assert!(again.reply.granted && fresh != token);
    assert_eq!(
        c.on_drive_command(t, &command("rct", token, seq + 1, t, 0.0, 0.0)),
        Err(RejectReason::BadToken)
    );
}

/// (The drive-by-wire health guard: `vehicle/agent/tests/drive_by_wire.rs`.)
#[test]
fn acquire_from_safe_stop_waits_for_standstill() {
    let (mut c, _) = core();
    let mut t = 0.0;
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    drive(&mut c, &mut t, token, &mut seq, 2.0, 1.0);
    run(&mut c, &mut t, 0.6, |_, _, _| {});
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(c.sim().ego().speed_mps > 0.5, "still braking");
    assert_eq!(
        refusal(ask(&mut c, t, "rct", Action::Acquire, token, false)),
        Some(Refusal::NotStandstill)
    );
    run(&mut c, &mut t, 3.0, |_, _, _| {});
    assert!(ask(&mut c, t, "rct", Action::Acquire, token, false).reply.granted);
}

#[test]
fn the_deadman_measures_the_commands_age_not_their_arrival() {
    // A steady 300 ms one-way delay on commands that were fresh a moment
    // ago: every command arrives 300 ms old, so none is applied and the
    // deadman ends in SafeStop 500 ms after the last fresh one was sent.
    let (mut c, _) = core();
    let mut t = 0.0;
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
    let last_fresh = t - DT;
    let mut entered = None;
    run(&mut c, &mut t, 2.0, |c, now, i| {
        if i % 2 == 0 {
            seq += 1;
            let _ = c.on_drive_command(now, &command("rct", token, seq, now - 0.300, 0.0, 1.0));
        }
        if entered.is_none() && c.mode() == Mode::SafeStop {
            entered = Some(now);
        }
    });
    let entered = entered.expect("SafeStop under a constant 300 ms delay");
    assert!(
        (entered - last_fresh - 0.5).abs() < 0.03,
        "SafeStop {:.3} s after",
        entered - last_fresh
    );
    let d = c.diagnostics_msg(0);
    assert!(d.rejected_commands.iter().any(|r| r.name == "too_old" && r.count > 10));

    // 240 ms: applied, but the freshest command is older than the degrade
    // age, so no acceleration reaches the car.
    let (mut c, _) = core();
    let mut t = 0.0;
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
    run(&mut c, &mut t, 1.0, |c, now, i| {
        if i % 2 == 0 {
            seq += 1;
            c.on_drive_command(now, &command("rct", token, seq, now - 0.240, 0.0, 1.0))
                .unwrap();
        }
    });
    assert_eq!(c.mode(), Mode::Remote);
    assert_eq!(c.state_msg(0).deadman, DeadmanStage::Degraded as i32);
    assert!(c.actuators().accel_mps2 <= 0.0);
    let p99 = c.diagnostics_msg(0).command_latency.unwrap().p99_ms;
    assert!((239.0..=242.0).contains(&p99), "latency is the commands' age: {p99} ms");
}

#[test]
fn a_tower_clock_step_applies_no_stale_command_and_stops_nothing() {
    for step_ns in [2_000_000_000i64, -2_000_000_000] {
        let (mut c, _) = core();
        let mut t = 1.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        let mut applied_stale = 0;
        // 10 ms each way; the tower's wall clock jumps by ±2 s at 3 s.
        run(&mut c, &mut t, 4.0, |c, now, i| {
            if i % 2 == 0 {
                seq += 1;
                let sent = now - 0.010;
                let skew = if now >= 3.0 { step_ns } else { 0 };
                let mut cmd = skewed("rct", token, seq, sent, 0.0, 0.5, skew);
                cmd.echo_clock_t_s = sent - 0.010;
                cmd.echo_received_ns = (wall(sent) as i64 + skew) as u64;
                if let Ok(v) = c.on_drive_command(now, &cmd) {
                    applied_stale += (v.age_s > 0.05) as u32;
                }
                // A command held 400 ms in a queue never counts as fresh.
                if i % 50 == 0 {
                    seq += 1;
                    let old = skewed("rct", token, seq, now - 0.4, 0.0, 0.5, skew);
                    assert!(c.on_drive_command(now, &old).is_err(), "stale at {now}");
                }
            }
        });
        assert_eq!(applied_stale, 0);
        assert_eq!(c.mode(), Mode::Remote, "no false SafeStop: {:?}", c.modes.log());
        let d = c.diagnostics_msg(0);
        assert_eq!(d.clock_steps, 1, "{step_ns}");
        assert!((d.clock_offset_ns - WALL0 as i64 - step_ns).abs() < 1_000_000, "{d:?}");
        assert!(d.clock_uncertainty_ms < 11.0, "{d:?}");
    }
}

#[test]
fn no_grant_or_command_while_the_clock_offset_is_unknown_or_too_uncertain() {
    let (mut c, _) = core();
    let t = 1.0;
    // No state echoed yet.
    let mut req = request_at(t, "rct", Action::Acquire, 0, false);
    req.echo_received_ns = 0;
    assert_eq!(c.on_grant_request(t, &req).refusal, Some(Refusal::ClockUnsynchronised));
    // A 400 ms round trip: the offset is known to ±200 ms, beyond the bound.
    let mut req = request_at(t - 0.4, "rct", Action::Acquire, 0, false);
    req.echo_clock_t_s = t - 0.4;
    assert_eq!(c.on_grant_request(t, &req).refusal, Some(Refusal::ClockUnsynchronised));
    let token = acquire(&mut c, t, "rct");
    assert_eq!(c.mode(), Mode::Remote);
    // Once the estimate has aged out of its window, commands are refused.
    let later = t + c.params.clock.window_s + 1.0;
    let mut cmd = command("rct", token, 1, later, 0.0, 0.0);
    cmd.echo_received_ns = 0;
    assert_eq!(c.on_drive_command(later, &cmd), Err(RejectReason::ClockUnsynchronised));
}

#[test]
fn a_stale_plan_or_a_dead_planner_stops_autonomy() {
    use crate::autonomy::{ego_geometry, make_planner, Autonomy};
    use crate::planning::{PlannerKind, Reference};
    let cfg = cfg();
    let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
    let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
    let goal = world.sim.goal_s_m();
    let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
    let autonomy = Autonomy::new(cfg.planning, reference.clone(), 3.0, Some(goal));
    // A planner "thread" answering in 30 ms, until it stalls at 3 s.
    let executor = Scripted::new(planner, &autonomy, 0.03, 3.0);
    let plan_loop = PlanLoop::new(autonomy, Box::new(executor));
    let mut c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7).with_planner(plan_loop, "tmpc");
    let mut t = 0.0;
    let mut stale_at = None;
    run(&mut c, &mut t, 4.0, |c, now, _| {
        if stale_at.is_none() && c.mode() == Mode::SafeStop {
            stale_at = Some(now);
        }
    });
    let stale_at = stale_at.expect("SafeStop once the plans stop");
    // The last request went out before 3.0 and its plan is 300 ms old 0.3 s later.
    assert!((3.2..=3.35).contains(&stale_at), "stopped at {stale_at}");
    assert_eq!(c.safe_stops()[0].cause, Event::PlanStale);
    assert!(
        c.state_msg(0).planner_ok,
        "stopped, nothing to plan: the planner is not to blame"
    );
    assert!(c.diagnostics_msg(0).plan_age_ms > 300.0);

    // A dead planner thread: at once.
    let (mut c, _) = core();
    let cfg2 = cfg.clone();
    let autonomy = Autonomy::new(cfg2.planning, reference.clone(), 3.0, Some(goal));
    let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
    let mut dead = Scripted::new(planner, &autonomy, 0.03, f64::INFINITY);
    dead.alive = false;
    c = c.with_planner(PlanLoop::new(autonomy, Box::new(dead)), "tmpc");
    c.step(0.01, DT);
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(c.status_msg(0).mode_changes[0]
        .reason
        .contains("planner thread stopped"));
    assert!(!c.diagnostics_msg(0).planner_alive);
}

#[test]
fn hand_back_after_40_m_of_remote_driving_finds_the_ego_on_the_route_again() {
    use crate::autonomy::{ego_geometry, make_planner, Autonomy};
    use crate::planning::{PlannerKind, Reference};
    let cfg = cfg();
    let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
    let path = world.sim.path_to_goal();
    let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
    let autonomy = Autonomy::new(cfg.planning, reference, 3.0, Some(world.sim.goal_s_m()));
    let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
    // Plans arrive 30 ms after their request: autonomy plans on in the
    // operator's shadow (hand-back needs a fresh plan).
    let executor = Scripted::new(planner, &autonomy, 0.03, f64::INFINITY);
    let requests = executor.requests.clone();
    let mut c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7)
        .with_planner(PlanLoop::new(autonomy, Box::new(executor)), "tmpc");
    let mut t = 0.0;
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    let start = c.sim().ego().pose.p;
    // At the route's reference speed (3 m/s): a hand-back at a speed the
    // planner has no feasible plan from is refused.
    while c.sim().ego().pose.p.dist(start) < 40.0 && t < 30.0 {
        let accel = if c.sim().ego().speed_mps < 3.0 { 1.0 } else { 0.0 };
        drive(&mut c, &mut t, token, &mut seq, 0.2, accel);
    }
    assert!(
        requests.lock().unwrap().len() > 10,
        "shadow plans while driven remotely"
    );
    let out = ask(&mut c, t, "rct", Action::Release, token, true);
    assert!(out.refusal.is_none(), "{:?}", out.refusal);
    assert_eq!(c.mode(), Mode::Autonomous);
    let truth = path.project(c.sim().ego().pose.p, None).s;
    assert!(truth > 35.0, "{truth}");
    let before = requests.lock().unwrap().len();
    c.step(t + DT, DT);
    assert_eq!(
        requests.lock().unwrap().len(),
        before + 1,
        "the shadow plan is dropped: a new one is due"
    );
    let req = requests.lock().unwrap().pop().expect("a plan is due at hand-back");
    // The plan starts `plan_lead_ms` ahead: where the car, braking
    // without a plan, will be by then.
    let lead = cfg.planning.plan_lead_ms * 1e-3;
    let ahead = c.sim().ego().speed_mps * lead;
    assert!(
        (req.x0[5] - truth) > -0.5 && (req.x0[5] - truth) < ahead + 0.5,
        "planner starts at {} m, the ego is at {truth} m and covers at most {ahead} m in the lead",
        req.x0[5]
    );
    assert!((c.progress_m - truth).abs() < 0.5);
}

#[test]
fn grant_expires_without_commands() {
    let (mut c, _) = core();
    let mut t = 0.0;
    acquire(&mut c, t, "rct");
    run(&mut c, &mut t, 3.1, |_, _, _| {});
    assert_eq!(c.mode(), Mode::SafeStop, "deadman first");
    assert!(c.state_msg(0).grant_holder.is_empty(), "then the grant lapsed");
    assert!(ask(&mut c, t, "other", Action::Acquire, 0, false).reply.granted);
}

#[test]
fn same_seed_same_run() {
    let go = || {
        let (mut c, _) = core();
        let mut t = 0.0;
        let token = acquire(&mut c, 0.0, "rct");
        run(&mut c, &mut t, 1.0, |c, t, i| {
            let _ = c.on_drive_command(t, &command("rct", token, i + 1, t, 0.2, 0.5));
        });
        (token, c.sim().ego().pose.p)
    };
    assert_eq!(go(), go());
}

/// Fed by the simulated detector, the autonomy plans around detected boxes
/// (their ids, standing still), never the simulator's truth; through the
/// tracker it plans around tracks (track ids); fed by the LiDAR it plans
/// around tracked clusters that sit within 0.15 m of the true pedestrians;
/// the truth input sees the truth ids. All ask for plans with obstacles.
#[test]
fn the_perceived_inputs_plan_around_detections_and_tracks_and_the_truth_input_around_truth() {
    use crate::autonomy::{ego_geometry, make_planner, Autonomy};
    use crate::inputs::{AutonomyInputs, EgoInput, ObjectInput};
    use crate::planning::{PlannerKind, Reference};
    let cfg = cfg();
    let requests_with = |objects: ObjectInput| {
        let opts = crate::world::WorldOptions {
            scenario: Some("crossing".into()),
            pedestrians: Some(4),
            seed: Some(1001),
            overrides: vec![],
        };
        let world = World::load(&cfg.world, cfg.sim, &opts).unwrap();
        let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
        let autonomy = Autonomy::new(cfg.planning, reference, 2.0, Some(world.sim.goal_s_m()));
        let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
        // Plans never arrive: only the requests matter.
        let executor = Scripted::new(planner, &autonomy, 0.03, 0.0);
        let requests = executor.requests.clone();
        let inputs = AutonomyInputs {
            objects,
            ego: EgoInput::SimTruth,
        };
        // No plan, and no plan-age SafeStop meanwhile (it would stop the loop).
        let mut params = cfg.core;
        params.max_plan_age_ms = 10_000;
        let mut c = VehicleCore::new("veh", "crossing", params, world.sim, 7)
            .with_inputs(inputs, static_map_params(&cfg, &opts), None)
            .unwrap()
            .with_planner(PlanLoop::new(autonomy, Box::new(executor)), "tmpc");
        let mut t = 0.0;
        // The first request goes out before any detector frame, and waits
        // for its plan; a reset of the loop (what a hand-back does) asks again.
        run(&mut c, &mut t, 0.5, |_, _, _| {});
        let ego = c.sim().ego().pose.p;
        c.autonomy.as_mut().unwrap().reset(t, ego);
        c.step(t + DT, DT);
        let truth_ids: Vec<u32> = c.sim().objects().iter().map(|o| o.id).collect();
        let r = requests.lock().unwrap().clone();
        (r, truth_ids)
    };
    let (detected, truth_ids) = requests_with(ObjectInput::SimDetector);
    let last = detected.last().expect("requests");
    assert!(!last.obstacles.is_empty(), "the detector saw something");
    for o in &last.obstacles {
        assert!(
            o.id >= 1_000_000 && !truth_ids.contains(&o.id),
            "id {} is not a detection's",
            o.id
        );
        assert!(
            o.mean.windows(2).all(|w| w[0] == w[1]),
            "untracked: predicted standing still"
        );
    }
    let (tracked, truth_ids) = requests_with(ObjectInput::Detector);
    let last = tracked.last().expect("requests");
    assert!(!last.obstacles.is_empty(), "confirmed tracks after 0.5 s at 10 Hz");
    for o in &last.obstacles {
        let track_id = if o.id >= 1_000_000_000 { o.id / 1000 } else { o.id };
        assert!(
            track_id > 2_000_000 && !truth_ids.contains(&o.id),
            "id {} is not a track's",
            o.id
        );
    }
    let (lidar, truth_ids) = requests_with(ObjectInput::Lidar);
    let seen = lidar.last().expect("requests");
    assert!(!seen.obstacles.is_empty(), "LiDAR tracks after 0.5 s at 10 Hz");
    for o in &seen.obstacles {
        assert!(
            o.id > 2_000_000 && !truth_ids.contains(&o.id),
            "id {} is not a track's",
            o.id
        );
    }
    let (truth, truth_ids) = requests_with(ObjectInput::SimTruth);
    let last = truth.last().expect("requests");
    // The same seed and times: every LiDAR track sits on a true pedestrian.
    for o in &seen.obstacles {
        let nearest = last
            .obstacles
            .iter()
            .map(|t| t.mean[0].dist(o.mean[0]))
            .fold(f64::MAX, f64::min);
        assert!(
            nearest < 0.15,
            "track {} at {:?} is {nearest:.2} m from any object",
            o.id,
            o.mean[0]
        );
    }
    assert!(!last.obstacles.is_empty());
    assert!(last.obstacles.iter().all(|o| truth_ids.contains(&o.id)));
}

/// The LiDAR input on the perception thread (the world's LiDAR handed over,
/// its sweeps fired and perceived there) gives exactly the objects the
/// inline perceiver gives over the same run, when the core waits for it
/// each step; and its objects sit on the true pedestrians.
#[test]
fn the_perception_thread_perceives_what_the_inline_perceiver_does() {
    use crate::inputs::{AutonomyInputs, EgoInput, ObjectInput};
    let cfg = cfg();
    let opts = crate::world::WorldOptions {
        scenario: Some("crossing".into()),
        pedestrians: Some(4),
        seed: Some(1002),
        overrides: vec![],
    };
    let inputs = AutonomyInputs {
        objects: ObjectInput::Lidar,
        ego: EgoInput::SimTruth,
    };
    let params = static_map_params(&cfg, &opts);
    let sim = || World::load(&cfg.world, cfg.sim, &opts).unwrap().sim;
    let mut inline = VehicleCore::new("veh", "crossing", cfg.core, sim(), 7)
        .with_inputs(inputs, params.clone(), None)
        .unwrap();
    let mut threaded = VehicleCore::new("veh", "crossing", cfg.core, sim(), 7)
        .with_threaded_inputs(inputs, params, None)
        .unwrap();
    let mut t = 0.0;
    for _ in 0..150 {
        t += DT;
        inline.step(t, DT);
        threaded.step(t, DT);
        let waited = std::time::Instant::now();
        while threaded.perceived().unwrap().t_s < threaded.sim().t_s() - 1e-9 {
            assert!(waited.elapsed().as_secs() < 10, "the perception thread fell silent");
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    }
    let p = threaded.perceived().unwrap();
    assert!(p.scans >= 14, "{} scans in 1.5 s", p.scans);
    assert_eq!(p.scans_dropped, 0, "the core waited each step");
    let objects = threaded.feed.objects(threaded.sim(), threaded.ego());
    assert_eq!(objects, inline.feed.objects(inline.sim(), inline.ego()));
    assert!(objects.len() >= 2, "{} tracks", objects.len());
    let truth = threaded.sim().objects();
    for o in &objects {
        let d = truth.iter().map(|q| q.pose.p.dist(o.pose.p)).fold(f64::MAX, f64::min);
        // A walker moves up to 0.1 s × 1.5 m/s between a scan and the step.
        assert!(d < 0.35, "track {} is {d:.2} m from any object", o.id);
    }
    assert!(threaded.feed.alive());
}

/// The perceiving inputs' parameters with the compare-map filter on the
/// map of a mapping drive of the world of `opts` (its facades, poles and
/// trees are no tracks).
fn static_map_params(cfg: &VehicleConfig, opts: &crate::world::WorldOptions) -> crate::inputs::FeedParams {
    use crate::inputs::{EgoInput, ObjectInput};
    let mut lidar = cfg.clone();
    lidar.autonomy.objects = ObjectInput::Lidar;
    lidar.autonomy.ego = EgoInput::SimTruth;
    let priors = crate::localize::priors(&lidar, opts, None).unwrap();
    crate::inputs::FeedParams::of(cfg).with_static_map(priors.static_map)
}

/// `ego = "ndt-ekf"` on the perception thread (the agent's wiring): the
/// car stands until the first estimate, then drives on it; the state
/// message carries the estimate (within 0.1 m of the truth), its
/// covariance and the localizer's state, not the oracle's label.
#[test]
fn the_threaded_localizer_publishes_its_estimate_in_the_state() {
    use tandem_common::msg::LocalizerState as W;
    let (cfg, priors, sim) = track_on_ndt_ekf(crate::inputs::ObjectInput::Lidar);
    // As the agent wires it: no GNSS + odometry baseline beside it.
    let localization = priors.localization.map(|l| l.without_baseline());
    let mut c = VehicleCore::new("veh", "track", cfg.core, sim, 7)
        .with_threaded_inputs(
            cfg.autonomy,
            crate::inputs::FeedParams::of(&cfg).with_static_map(priors.static_map),
            localization,
        )
        .unwrap();
    let first = c.state_msg(0).localization.unwrap();
    assert_eq!(first.source, "ndt-ekf");
    assert!(!first.oracle);
    assert_eq!(first.state, W::Uninitialised as i32);
    let mut t = 0.0;
    for _ in 0..300 {
        t += DT;
        c.step(t, DT);
        // Real time is not the point here: let the thread keep up.
        let waited = std::time::Instant::now();
        let behind = |c: &VehicleCore| {
            let now = c.sim().t_s();
            c.feed.estimate().map_or(now > 0.25, |e| e.t_s < now - 1e-9)
        };
        while behind(&c) && waited.elapsed().as_secs() < 10 {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    }
    let s = c.state_msg(0);
    let l = s.localization.unwrap();
    assert_eq!(l.state, W::Tracking as i32, "{l:?}");
    assert!(l.cov_xx > 0.0 && l.cov_yy > 0.0 && l.cov_yaw > 0.0, "{l:?}");
    let truth = l.sim_truth_pose.expect("a simulated world");
    let pose = s.pose.unwrap();
    let d = (pose.x_m - truth.x_m).hypot(pose.y_m - truth.y_m);
    assert!(d < 0.1, "the estimate is {d:.3} m off");
    assert!(c.sim().ego().speed_mps > 1.0, "it drove on the estimate");
    // The thread's report, against the simulated world's ego.
    let r = c.localization_report().expect("a report from the thread");
    assert!(r.ndt_ekf.samples >= 150, "{r:?}");
    assert!(r.ndt_ekf.lateral_max_m < 0.3 && r.scans.losses == 0, "{r:?}");
    assert!(r.gnss_odometry.is_none(), "no baseline in the agent");
}

/// A simulated world whose LiDAR goes blind (scans without a return, range 0) from
/// `blind_from_s` on, as a covered or failed sensor gives.
#[derive(Debug)]
struct BlindingLidar {
    sim: crate::sim::SimWorld,
    blind_from_s: f64,
}

impl SensorSource for BlindingLidar {
    fn sense(&mut self, dt_s: f64, motion: crate::dbw::interface::VehicleMotion) -> SensorFrame {
        let mut frame = self.sim.sense(dt_s, motion);
        if frame.t_s >= self.blind_from_s {
            for scan in &mut frame.lidar {
                scan.ranges_m.iter_mut().for_each(|r| *r = 0.0);
            }
        }
        frame
    }
    fn simulated_ego(&self) -> Option<EgoState> {
        self.sim.simulated_ego()
    }
    fn truth_objects(&self) -> Option<Vec<tandem_types::Object>> {
        self.sim.truth_objects()
    }
    fn name(&self) -> String {
        "sim with a blinding LiDAR".into()
    }
}

/// Localized, driving, then the LiDAR goes blind: the localizer dead-
/// reckons, and after `max_localization_lost_ms` without a usable match
/// the car goes to SafeStop for `localization lost`, not before.
#[test]
fn a_blind_lidar_stops_the_car_once_localization_is_lost_too_long() {
    let (cfg, priors, sim) = track_on_ndt_ekf(crate::inputs::ObjectInput::SimTruth);
    let (path, ego) = (sim.path_to_goal(), *sim.ego());
    let source = BlindingLidar { sim, blind_from_s: 3.0 };
    let feed = crate::inputs::InputFeed::truth(&source).unwrap();
    let mut c = VehicleCore::over("veh", "track", cfg.core, path, ego, source, feed, 7)
        .with_inputs(cfg.autonomy, crate::inputs::FeedParams::of(&cfg), priors.localization)
        .unwrap();
    let mut t = 0.0;
    let mut stopped_at = None;
    while t < 6.0 && stopped_at.is_none() {
        t += DT;
        c.step(t, DT);
        if c.mode() == Mode::SafeStop {
            stopped_at = Some(t);
        }
    }
    let at = stopped_at.expect("a SafeStop");
    let limit = cfg.core.max_localization_lost_ms as f64 * 1e-3;
    // The last match came from the last scan before 3.0 s (10 Hz).
    assert!(
        at > 3.0 + limit - 0.1 - 1e-9 && at < 3.0 + limit + 0.1,
        "SafeStop at {at:.2} s"
    );
    assert_eq!(c.safe_stops()[0].cause, Event::LocalizationLost);
    assert!(c.ego().speed_mps > 1.0, "it was driving when it stopped");
}

/// The configuration with `objects` and `ego = "ndt-ekf"`, the map priors
/// of a mapping drive of `track`, and `track`'s world to drive.
fn track_on_ndt_ekf(
    objects: crate::inputs::ObjectInput,
) -> (VehicleConfig, crate::localize::MapPriors, crate::sim::SimWorld) {
    let mut cfg = cfg();
    cfg.autonomy = AutonomyInputs {
        objects,
        ego: crate::inputs::EgoInput::NdtEkf,
    };
    let opts = crate::world::WorldOptions {
        scenario: Some("track".into()),
        ..Default::default()
    };
    let priors = crate::localize::priors(&cfg, &opts, None).unwrap();
    let sim = World::load(&cfg.world, cfg.sim, &opts).unwrap().sim;
    (cfg, priors, sim)
}
