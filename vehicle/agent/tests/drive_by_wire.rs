//! The drive-by-wire chain in simulated time: driver → CAN (in-process) →
//! ECU emulator → simulated vehicle, with faults injected into the bus.
use std::path::Path;
use std::sync::Arc;
use tandem_common::msg::{grant_request::Action, GrantRequest, Header, Mode};
use tandem_vehicle::config::VehicleConfig;
use tandem_vehicle::core::VehicleCore;
use tandem_vehicle::dbw::dbc::Database;
use tandem_vehicle::dbw::driver::{DbwCommand, Health, MoveboxDriver};
use tandem_vehicle::dbw::ecu::EcuEmulator;
use tandem_vehicle::dbw::movebox::{gear, ControlMode};
use tandem_vehicle::dbw::sim_link::SimDbwLink;
use tandem_vehicle::dbw::CanFrame;
use tandem_vehicle::sim::EgoState;
use tandem_vehicle::teleop::Refusal;
use tandem_vehicle::world::World;

const DT: f64 = 0.01;

fn cfg() -> VehicleConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml");
    VehicleConfig::load(&path, &["sim.sensors.lidar.enabled=false".into()]).unwrap()
}

fn db(cfg: &VehicleConfig) -> Arc<Database> {
    Arc::new(Database::load(&cfg.dbw.dbc).unwrap())
}

fn core(dbw: bool) -> VehicleCore {
    let cfg = cfg();
    let w = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
    let c = VehicleCore::new("veh", "track", cfg.core, w.sim, 1);
    if !dbw {
        return c;
    }
    let e = cfg.sim.ego;
    c.with_drive_by_wire(SimDbwLink::new(
        db(&cfg),
        cfg.dbw.driver,
        cfg.dbw.ecu_emulator,
        e.track_m,
        e.wheelbase_m,
    ))
}

fn run(c: &mut VehicleCore, t: &mut f64, secs: f64, mut each: impl FnMut(&mut VehicleCore, f64)) {
    for _ in 0..(secs / DT).round() as usize {
        *t += DT;
        each(c, *t);
        c.step(*t, DT);
    }
}

fn override_frame(db: &Database, alive: u8) -> CanFrame {
    db.encode_with_integrity("SIM_DRIVER_INPUT", &[("OVERRIDE", 1.0)], alive)
        .unwrap()
}

#[test]
fn through_the_ecu_emulator_the_track_drives_like_the_direct_path() {
    let mut ends = Vec::new();
    for dbw in [false, true] {
        let mut c = core(dbw);
        let mut t = 0.0;
        while !c.goal_reached() && t < 100.0 {
            run(&mut c, &mut t, 0.1, |_, _| {});
        }
        assert!(c.goal_reached(), "dbw {dbw}: goal not reached");
        assert_eq!(
            c.mode(),
            Mode::Autonomous,
            "dbw {dbw}: {:?}",
            c.status_msg(0).mode_changes
        );
        ends.push((t, c.sim().ego().pose.p, c.distance_m()));
    }
    assert!((ends[0].0 - ends[1].0).abs() < 1.0, "{ends:?}");
    assert!(ends[0].1.dist(ends[1].1) < 0.5, "{ends:?}");
    let c = core(true);
    assert!(c.dbw().is_some());
}

#[test]
fn driver_override_means_manual_until_released() {
    let mut c = core(true);
    let d = db(&cfg());
    let mut t = 0.0;
    run(&mut c, &mut t, 3.0, |_, _| {});
    assert_eq!(c.mode(), Mode::Autonomous);
    assert!(c.sim().ego().speed_mps > 1.0);
    let mut alive = 0u8;
    run(&mut c, &mut t, 4.0, |c, _| {
        alive = (alive + 1) & 0x0F;
        c.dbw_mut().unwrap().inject(override_frame(&d, alive));
    });
    assert_eq!(c.mode(), Mode::Manual);
    assert_eq!(c.dbw().unwrap().ecu.mode(), ControlMode::DriverOverride);
    assert_eq!(
        c.sim().ego().speed_mps,
        0.0,
        "the emulated safety driver stopped the car"
    );
    // Neither the tower nor autonomy may command it.
    let req = GrantRequest {
        header: Some(Header {
            source_id: "rct".into(),
            ..Default::default()
        }),
        action: Action::Acquire as i32,
        ..Default::default()
    };
    let out = c.on_grant_request(t, &req);
    assert!(!out.reply.granted, "granted while in Manual");
    let resume = GrantRequest {
        action: Action::ResumeAutonomy as i32,
        ..req.clone()
    };
    assert!(!c.on_grant_request(t, &resume).reply.granted);
    assert_eq!(c.mode(), Mode::Manual);
    // Released: the vehicle stays stopped in SafeStop until told to resume.
    run(&mut c, &mut t, 1.0, |_, _| {});
    assert_eq!(c.mode(), Mode::SafeStop);
    let log = c.status_msg(0).mode_changes;
    assert!(log.iter().any(|m| m.reason == "driver override"), "{log:?}");
    assert!(log.iter().any(|m| m.reason == "driver released"), "{log:?}");
    // After the safety driver's release, no tower may resume or take over:
    // only the driver's engage on the box does.
    let out = c.on_grant_request(t, &resume);
    assert_eq!(out.refusal, Some(Refusal::AwaitingEngage), "{:?}", out.reply);
    assert_eq!(c.on_grant_request(t, &req).refusal, Some(Refusal::AwaitingEngage));
    run(&mut c, &mut t, 1.0, |_, _| {});
    assert_eq!(c.mode(), Mode::SafeStop, "holds until engaged");
    run(&mut c, &mut t, 0.05, |c, _| {
        alive = (alive + 1) & 0x0F;
        let f = d
            .encode_with_integrity("SIM_DRIVER_INPUT", &[("ENGAGE", 1.0)], alive)
            .unwrap();
        c.dbw_mut().unwrap().inject(f);
    });
    assert_eq!(c.mode(), Mode::Autonomous);
    assert!(
        c.status_msg(0)
            .mode_changes
            .iter()
            .any(|m| m.reason == "driver engaged"),
        "{:?}",
        c.status_msg(0).mode_changes
    );
    run(&mut c, &mut t, 2.0, |_, _| {});
    assert!(c.sim().ego().speed_mps > 0.5, "drives again");
}

/// The last steering frame (0x100) the driver sent since the last drain.
fn last_steering_frame(c: &mut VehicleCore) -> CanFrame {
    c.dbw_mut()
        .unwrap()
        .drain_traffic()
        .into_iter()
        .rfind(|f| f.id == 0x100)
        .expect("a steering frame was sent")
}

/// Drives for 2 s, injects `bad` once, and returns the core 1 s later.
fn inject_fault(bad: impl Fn(&Database, &CanFrame) -> CanFrame) -> VehicleCore {
    let mut c = core(true);
    let d = db(&cfg());
    let mut t = 0.0;
    run(&mut c, &mut t, 2.0, |_, _| {});
    let last_steer = last_steering_frame(&mut c);
    c.dbw_mut().unwrap().inject(bad(&d, &last_steer));
    run(&mut c, &mut t, 1.0, |_, _| {});
    c
}

fn dbw_counter(c: &VehicleCore, name: &str) -> u64 {
    c.diagnostics_msg(0)
        .dbw
        .iter()
        .find(|x| x.name == name)
        .map(|x| x.count)
        .unwrap_or(0)
}

#[test]
fn a_frozen_alive_counter_faults_the_box_and_the_vehicle_safe_stops() {
    // The same frame again: its alive counter did not advance.
    let c = inject_fault(|_, last| *last);
    assert_eq!(c.mode(), Mode::SafeStop);
    let log = c.status_msg(0).mode_changes;
    assert!(log.last().unwrap().reason.contains("counter"), "{log:?}");
    assert!(dbw_counter(&c, "ecu.counter_errors") >= 1);
}

/// A faulted box takes no grant (once the driver's disengagement has
/// acknowledged the fault the box is healthy and a fresh grant may be
/// taken), and a fault while a tower drives revokes its grant: no tower
/// keeps control of a car that cannot drive.
#[test]
fn a_faulted_box_refuses_a_grant_and_revokes_the_one_it_had() {
    // Faulted while still at standstill, so only the box's health refuses.
    let mut c = core(true);
    let mut t = 0.0;
    run(&mut c, &mut t, 0.05, |_, _| {});
    let frozen = last_steering_frame(&mut c);
    c.dbw_mut().unwrap().inject(frozen);
    for _ in 0..10 {
        if c.mode() == Mode::SafeStop {
            break;
        }
        run(&mut c, &mut t, DT, |_, _| {});
    }
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(c.sim().ego().speed_mps <= 0.05, "{}", c.sim().ego().speed_mps);
    assert_eq!(
        c.on_grant_request(t, &acquire_request(t, "rct")).refusal,
        Some(Refusal::DbwUnhealthy)
    );
    run(&mut c, &mut t, 0.5, |_, _| {});
    let out = c.on_grant_request(t, &acquire_request(t, "rct"));
    assert!(out.reply.granted, "healthy again: {:?}", out.refusal);

    // Granted on a healthy box, then the box faults under the tower.
    let mut c = core(true);
    let mut t = 0.0;
    run(&mut c, &mut t, 1.0, |_, _| {});
    let out = c.on_grant_request(t, &acquire_request(t, "rct"));
    assert!(out.reply.granted, "{:?}", out.refusal);
    let last_steer = last_steering_frame(&mut c);
    c.dbw_mut().unwrap().inject(last_steer);
    run(&mut c, &mut t, 0.2, |_, _| {});
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(c.state_msg(0).grant_holder.is_empty(), "the fault revoked the grant");
    let log = c.status_msg(0).mode_changes;
    assert!(log.last().unwrap().reason.starts_with("drive-by-wire fault"), "{log:?}");
}

/// An acquire at `t` with the clock exchange of a state of time `t`
/// received at once, from a tower whose clock reads `t` seconds.
fn acquire_request(t: f64, tower: &str) -> GrantRequest {
    let ns = (1.0e9 + t * 1e9) as u64;
    GrantRequest {
        header: Some(Header {
            source_id: tower.into(),
            stamp_ns: ns,
            ..Default::default()
        }),
        action: Action::Acquire as i32,
        echo_clock_t_s: t,
        echo_received_ns: ns,
        ..Default::default()
    }
}

#[test]
fn a_wrong_checksum_faults_the_box_and_the_vehicle_safe_stops() {
    let c = inject_fault(|_, last| {
        let mut f = *last;
        f.data[7] ^= 0x5A;
        f.data[6] = f.data[6].wrapping_add(0x10);
        f
    });
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(c.status_msg(0).mode_changes.last().unwrap().reason.contains("checksum"));
    assert!(dbw_counter(&c, "ecu.checksum_errors") >= 1);
}

#[test]
fn out_of_range_values_are_refused_never_wrapped() {
    let cfg = cfg();
    let d = db(&cfg);
    // Beyond the DBC range: the codec refuses to encode.
    let e = d.encode_with_integrity("MB_STEER_CMD", &[("STEER_ANGLE_TARGET", 20.0)], 0);
    assert!(e.is_err(), "20 rad encoded: {e:?}");
    // Within the DBC, beyond the car: the box refuses and faults.
    let c = inject_fault(|d, last| {
        let alive = (last.data[6] >> 4).wrapping_add(1) & 0x0F;
        d.encode_with_integrity(
            "MB_STEER_CMD",
            &[
                ("STEER_ENABLE", 1.0),
                ("STEER_ANGLE_TARGET", 0.9),
                ("STEER_RATE_LIMIT", 0.6),
            ],
            alive,
        )
        .unwrap()
    });
    assert_eq!(c.mode(), Mode::SafeStop);
    assert!(c.status_msg(0).mode_changes.last().unwrap().reason.contains("range"));
    assert!(
        c.sim().ego().steering_rad.abs() < 0.5,
        "the 0.9 rad target never reached the wheels"
    );
}

#[test]
fn a_stopped_command_stream_drops_the_box_to_its_safe_state_within_its_timeout() {
    let cfg = cfg();
    let d = db(&cfg);
    let mut driver = MoveboxDriver::new(d.clone(), cfg.dbw.driver);
    let mut ecu = EcuEmulator::new(d.clone(), cfg.dbw.ecu_emulator);
    let ego = EgoState {
        speed_mps: 5.0,
        ..Default::default()
    };
    let cmd = DbwCommand {
        enable: true,
        steering_rad: 0.1,
        accel_mps2: 1.0,
        gear: gear::DRIVE,
        ..Default::default()
    };
    let mut t = 0.0;
    for _ in 0..100 {
        t += DT;
        for f in driver.frames(t, &cmd) {
            ecu.on_frame(t, &f);
        }
        let a = ecu.actuators(t, &ego);
        for f in ecu.status_frames(&ego, [5.0; 4]) {
            driver.on_frame(t, &f);
        }
        if t > 0.1 {
            assert_eq!(ecu.mode(), ControlMode::Autonomous, "t {t}");
            assert!((a.accel_mps2 - 1.0).abs() < 1e-9 && (a.steering_rad - 0.1).abs() < 1e-3);
        }
    }
    let last = t;
    // The driver goes silent; the box keeps running.
    let timeout = cfg.dbw.ecu_emulator.command_timeout_ms as f64 / 1000.0;
    let mut safe_at = None;
    while t < last + 0.5 {
        t += DT;
        let a = ecu.actuators(t, &ego);
        if ecu.mode() == ControlMode::SafeState && safe_at.is_none() {
            safe_at = Some(t);
            assert!(a.accel_mps2 <= -cfg.dbw.ecu_emulator.safe_state_decel_mps2 + 1e-9);
        }
    }
    let gap = safe_at.expect("no safe state") - last;
    assert!(
        gap > timeout - 1e-9 && gap <= timeout + DT + 1e-9,
        "safe state {gap} s after the last command"
    );
    assert!(ecu.faults().timeout);
    // The driver sees the fault and refuses to enable until acknowledged.
    for f in ecu.status_frames(&ego, [0.0; 4]) {
        driver.on_frame(t, &f);
    }
    assert!(matches!(driver.health(t), Health::Fault(_)));
    let frames = driver.frames(t, &cmd);
    let steer = d.decode(&frames[0]).unwrap();
    assert_eq!(steer.get("STEER_ENABLE"), Some(0.0), "enable refused while faulted");
    assert!(driver.counters().enable_refused >= 1);
    // Acknowledged (enable 0 on both streams): the fault clears, enable returns.
    for f in &frames {
        ecu.on_frame(t, f);
    }
    ecu.actuators(t, &ego);
    assert!(!ecu.faults().any());
    for f in ecu.status_frames(&ego, [0.0; 4]) {
        driver.on_frame(t, &f);
    }
    assert_eq!(driver.health(t), Health::Ok);
}

#[test]
fn the_driver_counts_bad_status_frames_and_notices_silence() {
    let cfg = cfg();
    let d = db(&cfg);
    let mut driver = MoveboxDriver::new(d.clone(), cfg.dbw.driver);
    let mut ecu = EcuEmulator::new(d, cfg.dbw.ecu_emulator);
    let ego = EgoState::default();
    let mut t = 0.0;
    assert_eq!(driver.health(t), Health::Starting);
    for k in 0..10 {
        t += DT;
        let mut frames = ecu.status_frames(&ego, [0.0; 4]);
        if k == 5 {
            frames[0].data[7] ^= 1; // corrupt one MB_STATUS checksum
        }
        if k == 7 {
            frames.remove(1); // lose one MB_STEER_STATUS: its counter then jumps
        }
        for f in &frames {
            driver.on_frame(t, f);
        }
    }
    assert_eq!(driver.counters().checksum_errors, 1);
    assert!(driver.counters().counter_jumps >= 1);
    assert_eq!(driver.health(t), Health::Ok);
    assert_eq!(driver.health(t + 0.2), Health::StatusTimeout);
    assert_eq!(driver.counters().status_timeouts, 1);
}

#[test]
fn crossing_through_the_ecu_emulator_gives_the_direct_result() {
    // The paper's crossing with four pedestrians, in simulated time, once
    // with the actuator targets applied directly and once through driver →
    // CAN → ECU emulator: the same collisions and nearly the same path.
    let cfg = cfg();
    let mut results = Vec::new();
    for dbw in [false, true] {
        let w = World::load(
            &cfg.world,
            cfg.sim,
            &tandem_vehicle::world::WorldOptions {
                scenario: Some("crossing".into()),
                pedestrians: Some(4),
                ..Default::default()
            },
        )
        .unwrap();
        let mut params = cfg.core;
        params.autonomy.speed_mps = w.scenario.reference_speed_mps;
        let mut c = VehicleCore::new("veh", "crossing", params, w.sim, 1);
        if dbw {
            let e = cfg.sim.ego;
            c = c.with_drive_by_wire(SimDbwLink::new(
                db(&cfg),
                cfg.dbw.driver,
                cfg.dbw.ecu_emulator,
                e.track_m,
                e.wheelbase_m,
            ));
        }
        let mut t = 0.0;
        while !c.goal_reached() && t < 40.0 {
            run(&mut c, &mut t, 0.1, |_, _| {});
        }
        let hits: Vec<u32> = c.sim().monitor().events().iter().map(|e| e.object_id).collect();
        results.push((c.goal_reached(), t, c.sim().ego().pose.p, hits, c.mode()));
    }
    let (direct, via_can) = (&results[0], &results[1]);
    assert!(direct.0 && via_can.0, "{results:?}");
    assert_eq!(direct.4, via_can.4, "same final mode");
    assert_eq!(direct.3, via_can.3, "same collisions");
    assert!((direct.1 - via_can.1).abs() < 0.5, "{results:?}");
    assert!(direct.2.dist(via_can.2) < 0.3, "{results:?}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

    /// Arbitrary frames on the bus (any id, length and payload) never panic
    /// the driver or the box; each one is accepted or counted as bad.
    #[test]
    fn arbitrary_frames_are_counted_never_panic(
        frames in proptest::collection::vec((0u32..0x800, 0usize..=8, proptest::array::uniform8(0u8..)), 1..40)
    ) {
        let cfg = cfg();
        let d = db(&cfg);
        let mut driver = MoveboxDriver::new(d.clone(), cfg.dbw.driver);
        let mut ecu = EcuEmulator::new(d, cfg.dbw.ecu_emulator);
        let ego = EgoState::default();
        for (k, (id, len, data)) in frames.iter().enumerate() {
            let f = CanFrame::new(*id, false, &data[..*len]).unwrap();
            let t = k as f64 * DT;
            driver.on_frame(t, &f);
            ecu.on_frame(t, &f);
            let a = ecu.actuators(t, &ego);
            proptest::prop_assert!(a.steering_rad.is_finite() && a.accel_mps2.is_finite());
            proptest::prop_assert!(a.steering_rad.abs() <= cfg.dbw.ecu_emulator.max_steering_rad + 1e-9);
            let _ = driver.health(t);
        }
        let dc = driver.counters();
        let ec = ecu.counters();
        let seen = dc.frames_accepted + dc.checksum_errors + dc.decode_errors;
        proptest::prop_assert!(seen <= frames.len() as u64);
        proptest::prop_assert!(ec.accepted + ec.checksum_errors + ec.counter_errors + ec.range_errors + ec.decode_errors <= frames.len() as u64);
    }
}
