//! Remote assistance in the core: the triggers raise requests, a tower
//! answers one, hand-back's refusals, and requests that clear by themselves.
use super::*;
use crate::assist::{Closing, Reason};
use crate::autonomy::{ego_geometry, make_planner, Autonomy};
use crate::planning::{PlannerKind, Reference};
use tandem_common::msg::AssistanceStatus;

/// A core on `scenario` driven by T-MPC++ planning inline (50 ms compute
/// delay), fed the simulator's truth.
fn planned_core(scenario: &str) -> (VehicleCore, VehicleConfig) {
    let cfg = cfg();
    let opts = crate::world::WorldOptions {
        scenario: Some(scenario.into()),
        ..Default::default()
    };
    let world = World::load(&cfg.world, cfg.sim, &opts).unwrap();
    let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
    let speed = world.scenario.reference_speed_mps;
    let autonomy = Autonomy::new(cfg.planning, reference, speed, Some(world.sim.goal_s_m()));
    let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
    let executor = InlineExecutor::new(planner, &autonomy, ComputeDelay::Fixed(0.05));
    let mut params = cfg.core;
    params.autonomy.speed_mps = speed;
    let c = VehicleCore::new("veh", scenario, params, world.sim, 7)
        .with_planner(PlanLoop::new(autonomy, Box::new(executor)), "tmpc");
    (c, cfg)
}

fn acquire_answering(c: &mut VehicleCore, t: f64, tower: &str, request: u64) -> GrantOutcome {
    let mut req = request_at(t, tower, Action::Acquire, 0, false);
    req.assistance_request_id = request;
    c.on_grant_request(t, &req)
}

/// `blocked-lane`: the car stops before the barriers and, within
/// `stuck_after_s` + 1 s of its standstill (stuck, or no feasible plan
/// first), asks for help naming what blocks and where, and holds still; of
/// two towers the one answering the open request gets control, the other is
/// told it is taken; a request id that is not open is refused; the request
/// is sent, repeated and marked accepted, and its first applied command
/// recorded (the hazard lights: the next test but one).
#[test]
fn blocked_lane_asks_for_help_once_stuck_and_one_of_two_towers_takes_it() {
    let (mut c, cfg) = planned_core("blocked-lane");
    let mut t = 0.0;
    let (mut still_since, mut asked_at) = (None, None);
    let mut sent = Vec::new();
    while t < 40.0 && asked_at.is_none() {
        t += DT;
        c.step(t, DT);
        let v = c.ego().speed_mps;
        if v <= cfg.core.standstill_speed_mps && c.distance_m() > 5.0 {
            still_since.get_or_insert(t);
        } else {
            still_since = None;
        }
        if c.mode() == Mode::AssistanceRequested {
            asked_at = Some(t);
        }
        sent.extend(c.assistance_msg(wall(t)));
    }
    let asked_at = asked_at.expect("a request for help");
    let still = still_since.expect("stopped before the barriers");
    let limit = cfg.core.assistance.stuck_after_s;
    assert!(
        asked_at - still <= limit + 1.0 + 1e-9,
        "asked {:.2} s after standstill (limit {limit} s + 1 s)",
        asked_at - still
    );
    assert_eq!(c.sim().monitor().events().len(), 0, "stopped short of the zone");
    let standing = c.assistance_records()[0]
        .standstill_t_s
        .expect("raised at a standstill");
    assert!(
        (standing - still).abs() <= 0.1 + 1e-9,
        "the record's standstill {standing} vs {still}"
    );
    let (id, reason) = c.assistance_active().unwrap();
    assert!(matches!(reason, Reason::Stuck | Reason::NoFeasiblePlan), "{reason:?}");
    let m = sent.last().expect("the request was sent").clone();
    assert_eq!((m.request_id, m.status), (id, AssistanceStatus::Open as i32));
    assert!(!m.blocking_object_ids.is_empty(), "names what blocks: {m:?}");
    assert!(
        m.blocked_to_s_m > m.route_progress_m && m.blocked_from_s_m < m.route_progress_m + 15.0,
        "the stretch is just ahead: {m:?}"
    );
    assert_eq!(m.mode, Mode::AssistanceRequested as i32);
    assert_eq!(c.state_msg(0).assistance_request_id, id);
    assert!(c
        .status_msg(0)
        .mode_changes
        .last()
        .unwrap()
        .reason
        .starts_with("assistance needed"));
    // It holds still and asks again every repeat_s.
    let mut repeats = 0;
    run(&mut c, &mut t, 2.05, |c, t, _| {
        repeats += c.assistance_msg(wall(t)).is_some() as usize
    });
    assert_eq!(repeats, 2, "repeated every {} s", cfg.core.assistance.repeat_s);
    assert!(c.ego().speed_mps <= cfg.core.standstill_speed_mps);
    assert_eq!(c.mode(), Mode::AssistanceRequested);

    assert_eq!(
        refusal(acquire_answering(&mut c, t, "rct-b", id + 7)),
        Some(Refusal::RequestNotOpen)
    );
    let out = acquire_answering(&mut c, t, "rct-a", id);
    assert!(out.reply.granted, "{:?}", out.refusal);
    assert_eq!(c.mode(), Mode::Remote);
    let taken = acquire_answering(&mut c, t + 0.1, "rct-b", id);
    assert_eq!(refusal(taken), Some(Refusal::HeldByOther("rct-a".into())));
    let m = c.assistance_msg(wall(t)).expect("the change is sent");
    assert_eq!(m.status, AssistanceStatus::Accepted as i32);
    assert_eq!(m.accepted_by, "rct-a");
    let rec = c.assistance_records().last().unwrap().clone();
    assert_eq!((rec.accepted_by.as_str(), rec.accepted_t_s), ("rct-a", Some(t)));
    assert!(rec.first_command_t_s.is_none());
    let token = out.reply.grant_token;
    c.on_drive_command(t + 0.02, &command("rct-a", token, 1, t + 0.02, 0.0, 0.0))
        .unwrap();
    let rec = c.assistance_records().last().unwrap();
    assert_eq!(rec.first_command_t_s, Some(t + 0.02));
}

/// The operator passes on the opposing lane: hand-back is refused there
/// (off the route) and taken back in the lane past the zone, where
/// autonomy plans on and drives to the goal; the record has the whole
/// story.
#[test]
fn hand_back_is_refused_off_the_route_and_taken_in_the_lane_past_the_zone() {
    let (mut c, cfg) = planned_core("blocked-lane");
    let mut t = 0.0;
    while t < 40.0 && c.mode() != Mode::AssistanceRequested {
        t += DT;
        c.step(t, DT);
    }
    let (id, _) = c.assistance_active().expect("asked for help");
    let m = c.assistance_msg(wall(t)).expect("the request");
    let (from, to) = (m.blocked_from_s_m, m.blocked_to_s_m);
    assert!(to > from, "a blocked stretch: {m:?}");
    let out = acquire_answering(&mut c, t, "rct", id);
    let token = out.reply.grant_token;
    let path = c.path.clone();
    // A driver on the opposing lane (3.5 m left) past the zone and back:
    // pure pursuit on the offset line.
    let mut pursuit = tandem_common::tracking::PurePursuit::new(tandem_common::tracking::PurePursuitParams {
        wheelbase_m: cfg.sim.ego.wheelbase_m,
        lookahead_min_m: 5.0,
        lookahead_gain_s: 0.8,
        max_steering_rad: 0.45,
    });
    // As the virtual operator: out over 10 m before the request's blocked
    // stretch, on the opposing lane along it and 5 m beyond, back over 10 m.
    let offset = |s: f64| {
        let share = ((s - (from - 10.0)) / 10.0).min(1.0 - (s - (to + 5.0)) / 10.0);
        3.5 * share.clamp(0.0, 1.0)
    };
    let (mut seq, mut off_route_refused, mut handed_back_at) = (0, false, None);
    while t < 90.0 && handed_back_at.is_none() {
        t += DT;
        let e = *c.ego();
        let look = 5.0 + 0.8 * e.speed_mps;
        let s_now = path.project(e.pose.p, None).s;
        let steer = pursuit.steer(&path, e.pose, e.speed_mps, offset(s_now + look));
        let accel = (2.0 - e.speed_mps).clamp(-3.0, 1.0);
        if ((t / DT).round() as u64).is_multiple_of(2) {
            seq += 1;
            c.on_drive_command(t, &command("rct", token, seq, t, steer.steering_rad, accel))
                .unwrap();
        }
        c.step(t, DT);
        let lateral = path.project(c.ego().pose.p, None).lateral;
        if lateral > 2.5 && !off_route_refused {
            let r = refusal(ask(&mut c, t, "rct", Action::Release, token, true));
            assert!(matches!(r, Some(Refusal::OffRoute(_))), "{r:?}");
            assert_eq!(c.mode(), Mode::Remote, "stays with the operator");
            off_route_refused = true;
        }
        if s_now > to + 17.0 && lateral.abs() < 0.3 {
            let out = ask(&mut c, t, "rct", Action::Release, token, true);
            if out.refusal.is_none() {
                handed_back_at = Some(t);
            }
        }
    }
    assert!(off_route_refused, "refused on the opposing lane");
    let back = handed_back_at.expect("handed back in the lane past the zone");
    assert_eq!(c.mode(), Mode::Autonomous);
    assert_eq!(c.sim().monitor().events().len(), 0);
    while t < back + 60.0 && !c.goal_reached() {
        t += DT;
        c.step(t, DT);
    }
    assert!(c.goal_reached(), "autonomy drove on to the goal");
    let rec = c.assistance_records().last().unwrap();
    assert_eq!(rec.closing, Some(Closing::HandedBack));
    assert_eq!(rec.closed_t_s, Some(back));
    let moving = rec.moving_again_t_s.expect("autonomy moved again");
    assert!(
        moving > back && moving < back + 5.0,
        "moving again {:.2} s after hand-back",
        moving - back
    );
    assert_eq!(c.sim().monitor().events().len(), 0);
    assert!(c.assistance_active().is_none());
}

/// A core on the track driven by T-MPC++ at 3 m/s through the executor
/// `make` builds around the planner and the autonomy.
fn track_core(
    make: impl FnOnce(Box<dyn crate::planning::Planner>, &Autonomy) -> Box<dyn PlanExecutor>,
) -> (VehicleCore, VehicleConfig) {
    let cfg = cfg();
    let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
    let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
    let autonomy = Autonomy::new(cfg.planning, reference, 3.0, Some(world.sim.goal_s_m()));
    let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
    let executor = make(planner, &autonomy);
    let c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7)
        .with_planner(PlanLoop::new(autonomy, executor), "tmpc");
    (c, cfg)
}

/// Hand-back needs a fresh feasible plan: with a planner that stopped
/// answering it is refused, and the vehicle stays in Remote.
#[test]
fn hand_back_without_a_fresh_plan_is_refused() {
    // Plans until 2 s, then none.
    let (mut c, cfg) = track_core(|p, a| Box::new(Scripted::new(p, a, 0.03, 2.0)));
    let mut t = 0.0;
    run(&mut c, &mut t, 1.0, |_, _, _| {});
    let token = acquire(&mut c, t, "rct");
    let mut seq = 0;
    drive(&mut c, &mut t, token, &mut seq, 0.5, 0.0);
    let out = ask(&mut c, t, "rct", Action::Release, token, true);
    assert!(out.refusal.is_none(), "shadow plans are fresh: {:?}", out.refusal);
    assert_eq!(c.mode(), Mode::Autonomous);
    let token = acquire(&mut c, t, "rct");
    drive(&mut c, &mut t, token, &mut seq, 1.5, 0.0);
    assert!(t > 2.0 + cfg.core.max_plan_age_ms as f64 * 1e-3);
    let out = ask(&mut c, t, "rct", Action::Release, token, true);
    assert_eq!(out.refusal, Some(Refusal::NoFeasiblePlan));
    assert_eq!(out.reply.reason, "hand-back refused: no feasible plan");
    assert_eq!(c.mode(), Mode::Remote);
    assert_eq!(c.status_msg(0).state.unwrap().grant_holder, "rct", "still the holder");
}

/// The hard causes hold in SafeStop and ask from there; a fresh grant
/// answers; a resume closes the request.
#[test]
fn a_stale_plan_asks_for_help_from_safe_stop() {
    let (mut c, _) = track_core(|p, a| Box::new(Scripted::new(p, a, 0.03, 2.0)));
    let mut t = 0.0;
    run(&mut c, &mut t, 3.0, |_, _, _| {});
    assert_eq!(c.mode(), Mode::SafeStop);
    let (id, reason) = c.assistance_active().expect("asked for help");
    assert_eq!(reason, Reason::PlanStale);
    let m = c.assistance_msg(wall(t)).unwrap();
    assert_eq!(
        (m.mode, m.reason),
        (Mode::SafeStop as i32, Reason::PlanStale.wire() as i32)
    );
    assert!(m.detail.contains("ms old"), "{}", m.detail);
    // Nothing clears a hard cause by itself.
    run(&mut c, &mut t, 5.0, |_, _, _| {});
    assert_eq!(c.assistance_active(), Some((id, Reason::PlanStale)));
    let out = acquire_answering(&mut c, t, "rct", id);
    assert!(out.reply.granted, "{:?}", out.refusal);
    assert_eq!(c.assistance_records()[0].accepted_by, "rct");
    ask(&mut c, t, "rct", Action::Release, out.reply.grant_token, false);
    assert_eq!(c.mode(), Mode::SafeStop, "stop and hold");
    assert!(c.assistance_active().is_some(), "still being worked on");
}

/// A request whose cause clears by itself is cancelled, logged, and
/// autonomy drives on: no feasible plan for 3 s, then plans again.
#[test]
fn a_request_whose_cause_clears_is_cancelled_and_autonomy_drives_on() {
    let (mut c, cfg) = track_core(|p, a| {
        Box::new(Infeasible {
            inner: InlineExecutor::new(p, a, ComputeDelay::Fixed(0.03)),
            until_s: 5.0,
        })
    });
    let mut t = 0.0;
    let mut asked = None;
    while t < 20.0 && c.mode() != Mode::AssistanceRequested {
        t += DT;
        c.step(t, DT);
        asked = asked.or(c.assistance_active());
    }
    let (_, reason) = c.assistance_active().expect("asked");
    assert_eq!(reason, Reason::NoFeasiblePlan);
    let k = cfg.core.assistance.infeasible_plans as f64 / cfg.planning.replan_hz;
    assert!(
        (k - 0.2..=k + 0.3).contains(&t),
        "asked at {t:.2} s after {k} s of braking plans"
    );
    while t < 20.0 && c.mode() != Mode::Autonomous {
        t += DT;
        c.step(t, DT);
    }
    assert_eq!(c.mode(), Mode::Autonomous, "cancelled");
    let clear = cfg.core.assistance.clear_after_s;
    assert!(t > 5.0 + clear - 0.2 && t < 5.0 + clear + 0.5, "cancelled at {t:.2} s");
    let rec = c.assistance_records()[0].clone();
    assert_eq!(rec.closing, Some(Closing::Cancelled));
    let m = std::iter::from_fn(|| c.assistance_msg(wall(t))).last().unwrap();
    assert_eq!(m.status, AssistanceStatus::Cancelled as i32);
    assert!(c
        .status_msg(0)
        .mode_changes
        .last()
        .unwrap()
        .reason
        .starts_with("assistance cleared"));
    run(&mut c, &mut t, 3.0, |_, _, _| {});
    assert!(c.ego().speed_mps > 1.0, "drives on");
}

/// The inline planner whose plans are the braking fallback until `until_s`.
#[derive(Debug)]
struct Infeasible {
    inner: InlineExecutor,
    until_s: f64,
}

impl PlanExecutor for Infeasible {
    fn submit(&mut self, t_s: f64, req: crate::autonomy::PlanRequest) -> Option<crate::plan_loop::Computed> {
        self.inner.submit(t_s, req)
    }

    fn ready(&mut self, t_s: f64) -> Vec<crate::plan_loop::ReadyPlan> {
        let mut ready = self.inner.ready(t_s);
        if t_s < self.until_s {
            // Standing where it starts: the braking fallback of a planner
            // that found nothing.
            for r in &mut ready {
                r.plan.braking = true;
                r.plan.chosen = None;
                let mut x0 = r.plan.trajectory.states[0];
                x0[3] = 0.0;
                r.plan.trajectory.states.iter_mut().for_each(|x| *x = x0);
            }
        }
        ready
    }

    fn alive(&self) -> bool {
        true
    }

    fn reset(&mut self) {
        self.inner.reset();
    }
}

/// The hazard lights, as the drive-by-wire box gets them (the
/// `MB_BODY_CMD` frames on the bus, decoded with the DBC): off while
/// autonomy drives to the zone, on from the step the vehicle asks for help
/// and all the while it waits, off again once a tower drives it.
#[test]
fn the_hazard_lights_are_on_while_the_vehicle_waits_for_help() {
    let (c, cfg) = planned_core("blocked-lane");
    let db = std::sync::Arc::new(crate::dbw::dbc::Database::load(&cfg.dbw.dbc).unwrap());
    let e = &cfg.sim.ego;
    let link = SimDbwLink::new(
        db.clone(),
        cfg.dbw.driver,
        cfg.dbw.ecu_emulator,
        e.track_m,
        e.wheelbase_m,
    );
    let mut c = c.with_drive_by_wire(link);
    // The hazard bit of every body frame put on the bus in this step.
    let body = |c: &mut VehicleCore| -> Vec<bool> {
        let frames = c.dbw_mut().expect("the simulated drive-by-wire").drain_traffic();
        frames
            .iter()
            .filter_map(|f| db.decode(f).ok())
            .filter(|d| d.message == "MB_BODY_CMD")
            .map(|d| d.signals.iter().any(|(n, v)| n == "HAZARD_LIGHTS" && *v == 1.0))
            .collect()
    };
    let mut seen: std::collections::BTreeMap<(i32, bool), usize> = Default::default();
    let mut t = 0.0;
    let mut step = |c: &mut VehicleCore, t: &mut f64| {
        *t += DT;
        c.step(*t, DT);
        let mode = c.mode() as i32;
        for on in body(c) {
            *seen.entry((mode, on)).or_default() += 1;
        }
    };
    while t < 40.0 && c.mode() != Mode::AssistanceRequested {
        step(&mut c, &mut t);
    }
    let (id, _) = c.assistance_active().expect("asked for help");
    for _ in 0..300 {
        step(&mut c, &mut t);
    }
    assert_eq!(c.mode(), Mode::AssistanceRequested);
    let out = acquire_answering(&mut c, t, "rct-a", id);
    assert!(out.reply.granted, "{:?}", out.refusal);
    for seq in 1..=100 {
        let cmd = command("rct-a", out.reply.grant_token, seq, t, 0.0, 0.0);
        c.on_drive_command(t, &cmd).unwrap();
        step(&mut c, &mut t);
    }
    assert_eq!(c.mode(), Mode::Remote);
    let n = |m: Mode, on: bool| seen.get(&(m as i32, on)).copied().unwrap_or(0);
    assert!(
        n(Mode::Autonomous, false) > 100 && n(Mode::Autonomous, true) == 0,
        "{seen:?}"
    );
    assert!(
        n(Mode::AssistanceRequested, true) >= 29 && n(Mode::AssistanceRequested, false) == 0,
        "{seen:?}"
    );
    assert!(n(Mode::Remote, false) >= 9 && n(Mode::Remote, true) == 0, "{seen:?}");
}
