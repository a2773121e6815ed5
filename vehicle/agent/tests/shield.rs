//! Shared control: the shield between a remote operator and the actuators,
//! in the vehicle core stepped in simulated time. A careless operator (the
//! tower's driver model, pure pursuit on the route at 4 m/s, blind to
//! pedestrians) drives `crossing` with 4 pedestrians; the objects are the
//! simulator's (ORACLE: these runs measure the shield, not perception).
use std::path::Path;
use tandem_common::codec::header;
use tandem_common::geometry::Polyline;
use tandem_common::msg::{grant_request::Action, DriveCommand, Gear, GrantRequest};
use tandem_common::tracking::{PurePursuit, PurePursuitParams};
use tandem_vehicle::autonomy::ego_geometry;
use tandem_vehicle::config::VehicleConfig;
use tandem_vehicle::core::VehicleCore;
use tandem_vehicle::planning::shield::Shield;
use tandem_vehicle::world::{World, WorldOptions};

const WALL0: u64 = 1_700_000_000_000_000_000;
const DT: f64 = 0.01;

fn config() -> VehicleConfig {
    VehicleConfig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml"),
        &[],
    )
    .expect("config")
}

fn wall(t: f64) -> u64 {
    WALL0 + (t * 1e9) as u64
}

/// What one remote drive gave.
struct Drive {
    collisions: usize,
    /// (time, ego speed at contact) of each contact.
    contacts: Vec<(f64, f64)>,
    interventions: u64,
    path: Vec<tandem_common::geometry::Vec2>,
    reached_end: bool,
    /// Route arc length reached, m.
    final_s_m: f64,
}

/// Drives `scenario` (seed, pedestrians) remotely from t = 0 with the
/// operator at `speed_mps`, the shield on or off, for at most 40 s. The
/// shield sees the simulator's objects (ORACLE), or with `lidar`
/// perception's: the simulated LiDAR and detector through ground removal,
/// clustering, the compare-map filter on this static map, and tracking
/// (the true ego).
fn drive(
    cfg: &VehicleConfig,
    scenario: &str,
    pedestrians: Option<usize>,
    seed: Option<u64>,
    shield: bool,
    speed_mps: f64,
    lidar: Option<&std::sync::Arc<tandem_perception::map_filter::StaticMap>>,
) -> Drive {
    let opts = WorldOptions {
        scenario: Some(scenario.into()),
        pedestrians,
        seed,
        overrides: vec![],
    };
    let world = World::load(&cfg.world, cfg.sim, &opts).unwrap();
    let path: Polyline = world.sim.path_to_goal();
    let mut c = VehicleCore::new("veh", scenario, cfg.core, world.sim, 7);
    if let Some(map) = lidar {
        use tandem_vehicle::inputs::{AutonomyInputs, EgoInput, FeedParams, ObjectInput};
        let inputs = AutonomyInputs {
            objects: ObjectInput::Lidar,
            ego: EgoInput::SimTruth,
        };
        c = c
            .with_inputs(inputs, FeedParams::of(cfg).with_static_map(Some(map.clone())), None)
            .expect("LiDAR inputs on the simulated world");
    }
    if shield {
        let s = Shield::new(cfg.remote.shield_rollout, ego_geometry(&cfg.sim.ego));
        c = c.with_shield(s, cfg.planning.prediction);
    }
    let grant = c.on_grant_request(
        0.0,
        &GrantRequest {
            header: Some(header("rct", wall(0.0))),
            action: Action::Acquire as i32,
            echo_clock_t_s: 0.0,
            echo_received_ns: wall(0.0),
            ..Default::default()
        },
    );
    assert!(grant.reply.granted, "{:?}", grant.refusal);
    let token = grant.reply.grant_token;
    let mut pursuit = PurePursuit::new(PurePursuitParams {
        wheelbase_m: cfg.sim.ego.wheelbase_m,
        lookahead_min_m: 5.0,
        lookahead_gain_s: 0.8,
        max_steering_rad: 0.45,
    });
    let (mut t, mut seq, mut trace) = (0.0, 0u64, Vec::new());
    let mut reached_end = false;
    while t < 40.0 {
        t += DT;
        if ((t / DT).round() as u64).is_multiple_of(2) {
            let e = *c.ego();
            let out = pursuit.steer(&path, e.pose, e.speed_mps, 0.0);
            // Slows down only for the end of the route.
            let target = speed_mps.min((2.0 * (out.remaining_m - 1.0).max(0.0)).sqrt());
            let accel = (target - e.speed_mps).clamp(-4.0, 1.5);
            seq += 1;
            let cmd = DriveCommand {
                header: Some(header("rct", wall(t))),
                grant_token: token,
                seq,
                steering_rad: out.steering_rad,
                accel_mps2: accel,
                gear: Gear::Drive as i32,
                echo_clock_t_s: t,
                echo_received_ns: wall(t),
            };
            c.on_drive_command(t, &cmd).unwrap();
            if out.remaining_m < 1.5 && e.speed_mps < 0.05 {
                reached_end = true;
                break;
            }
        }
        c.step(t, DT);
        trace.push(c.sim().ego().pose.p);
    }
    Drive {
        collisions: c.sim().monitor().events().len(),
        contacts: c
            .sim()
            .monitor()
            .events()
            .iter()
            .map(|e| (e.t_s, e.ego_speed_mps))
            .collect(),
        interventions: c.shield_report().map_or(0, |r| r.interventions),
        final_s_m: trace.last().map_or(0.0, |p| path.project(*p, None).s),
        path: trace,
        reached_end,
    }
}

/// The evaluation seeds of the crossing experiment (`[experiment]`), none
/// used to set the shield's parameters.
fn evaluation_seeds(cfg: &VehicleConfig, n: usize) -> Vec<u64> {
    let [first, last] = cfg.experiment.evaluation_seeds;
    (first..=last).take(n).collect()
}

/// Test 1 of the issue, on the first 50 evaluation seeds of `crossing`
/// with 4 pedestrians: with the shield off the careless operator collides
/// in many runs; with it on, in at most a tenth as many, and most drives
/// still reach the end of the route. The target, no contact at
/// all, is not met: over all 100 evaluation seeds 3 runs still have one
/// ([`shield_benchmark`], `BENCHMARKS.md`).
#[test]
fn the_shield_keeps_a_careless_operator_off_the_pedestrians_it_would_hit() {
    let cfg = config();
    let (mut on, mut off, mut interventions, mut ends, mut runs_off) = (0, 0, 0, 0, 0);
    let mut hit_seeds = Vec::new();
    for seed in evaluation_seeds(&cfg, 50) {
        let a = drive(&cfg, "crossing", Some(4), Some(seed), true, 4.0, None);
        let b = drive(&cfg, "crossing", Some(4), Some(seed), false, 4.0, None);
        on += a.collisions;
        off += b.collisions;
        interventions += a.interventions;
        ends += a.reached_end as usize;
        if a.collisions > 0 {
            hit_seeds.push(seed);
        }
        runs_off += (b.collisions > 0) as usize;
    }
    eprintln!("50 seeds: collisions with the shield {on}, without {off}; interventions {interventions}; {ends} reached the end");
    assert!(
        runs_off >= 10,
        "without the shield the careless operator collides: {runs_off}/50 runs"
    );
    assert!(
        hit_seeds.len() * 10 <= runs_off,
        "runs with a contact: {} with the shield (seeds {hit_seeds:?}), {runs_off} without",
        hit_seeds.len()
    );
    // Measured: 35 of 50 within 40 s. The others wait behind a walker who
    // stands on or beside the path: the shield only brakes, it does not
    // steer round (BENCHMARKS.md). This bounds a regression.
    assert!(ends >= 30, "{ends}/50 reached the end within 40 s");
}

/// Test 2: an operator on the empty track is never overruled, and the path
/// is the shield-off path.
#[test]
fn on_a_clear_road_the_shield_changes_nothing() {
    let cfg = config();
    let a = drive(&cfg, "track", None, None, true, 4.0, None);
    let b = drive(&cfg, "track", None, None, false, 4.0, None);
    assert_eq!(a.interventions, 0);
    assert!(a.reached_end && b.reached_end);
    assert_eq!(a.path.len(), b.path.len());
    let worst = a.path.iter().zip(&b.path).map(|(p, q)| p.dist(*q)).fold(0.0, f64::max);
    assert!(worst <= 0.05, "paths differ by {worst} m");
}

/// Static obstacles: the careless operator drives `blocked-lane` along its
/// lane, into the construction zone. With the shield off the car runs into
/// the cones at speed; with it on, it is braked, touches nothing, and never
/// reaches the end of the route (the operator never steers round).
#[test]
fn the_shield_stops_a_careless_operator_before_a_construction_zone() {
    let cfg = config();
    let off = drive(&cfg, "blocked-lane", None, None, false, 4.0, None);
    assert!(
        off.contacts.first().is_some_and(|c| c.1 > 2.0),
        "without the shield the car meets the zone at speed: {:?}",
        off.contacts
    );
    let on = drive(&cfg, "blocked-lane", None, None, true, 4.0, None);
    eprintln!(
        "construction zone: shield off, contacts at (t s, ego m/s) {:?}; on, stood at x = {:.2} m (rear axle) after {} interventions",
        off.contacts,
        on.path.last().map_or(f64::NAN, |p| p.x),
        on.interventions
    );
    assert_eq!(on.collisions, 0, "{:?}", on.contacts);
    assert!(on.interventions > 0);
    assert!(!on.reached_end);
}

/// The shield on LiDAR perception's tracks (`BENCHMARKS.md`, "Shared
/// control"): the first 20 evaluation seeds of `crossing` with 4
/// pedestrians, shield on and off. Not part of `make test` (debug: about 15
/// minutes): `cargo test -p tandem-vehicle --test shield -- --ignored
/// --nocapture shield_on_lidar_benchmark`.
#[test]
#[ignore]
fn shield_on_lidar_benchmark() {
    let mut cfg = config();
    cfg.autonomy.objects = tandem_vehicle::inputs::ObjectInput::Lidar;
    cfg.autonomy.ego = tandem_vehicle::inputs::EgoInput::SimTruth;
    let opts = WorldOptions {
        scenario: Some("crossing".into()),
        pedestrians: Some(4),
        seed: None,
        overrides: vec![],
    };
    let priors = tandem_vehicle::localize::priors(&cfg, &opts, None).expect("the static map");
    let map = priors.static_map.expect("a compare-map filter for LiDAR objects");
    let seeds = evaluation_seeds(&cfg, 20);
    let started = std::time::Instant::now();
    // The oracle's objects on the same seeds, side by side.
    for (name, lidar) in [("simulator objects (ORACLE)", None), ("LiDAR tracks", Some(&map))] {
        let (mut on, mut off, mut hit_on, mut hit_off, mut end_on, mut inter) = (0, 0, 0, 0, 0, 0);
        let (mut speeds, mut reached) = (Vec::new(), Vec::new());
        for &seed in &seeds {
            let a = drive(&cfg, "crossing", Some(4), Some(seed), true, 4.0, lidar);
            let b = drive(&cfg, "crossing", Some(4), Some(seed), false, 4.0, lidar);
            on += a.collisions;
            off += b.collisions;
            hit_on += (a.collisions > 0) as usize;
            hit_off += (b.collisions > 0) as usize;
            end_on += a.reached_end as usize;
            inter += a.interventions;
            speeds.extend(a.contacts.iter().map(|c| format!("{:.2}", c.1)));
            reached.push(a.final_s_m);
            eprintln!(
                "{name} seed {seed}: on {} off {}, on reached {:.1} m ({:.0} s)",
                a.collisions,
                b.collisions,
                a.final_s_m,
                started.elapsed().as_secs_f64()
            );
        }
        reached.sort_by(f64::total_cmp);
        println!(
            "| {name}, evaluation {}–{} | {} | {hit_on} ({on} contacts; ego m/s {}) | {hit_off} ({off} contacts) | {end_on} | median {:.1} m | {inter} |",
            seeds[0],
            seeds[seeds.len() - 1],
            seeds.len(),
            speeds.join(", "),
            reached[reached.len() / 2]
        );
    }
}

/// The figures of `BENCHMARKS.md` ("Shared control"): every tuning and
/// evaluation seed, shield on and off. Not part of `make test` (about 10
/// minutes): `cargo test -p tandem-vehicle --test shield -- --ignored --nocapture`.
#[test]
#[ignore]
fn shield_benchmark() {
    let cfg = config();
    let [ta, tb] = cfg.experiment.tuning_seeds;
    let [ea, eb] = cfg.experiment.evaluation_seeds;
    for (set, seeds) in [("tuning", ta..=tb), ("evaluation", ea..=eb)] {
        let (mut n, mut on, mut off, mut end_on, mut end_off, mut hit_on, mut hit_off, mut inter) =
            (0, 0, 0, 0, 0, 0, 0, 0);
        let mut speeds = Vec::new();
        for seed in seeds {
            let a = drive(&cfg, "crossing", Some(4), Some(seed), true, 4.0, None);
            let b = drive(&cfg, "crossing", Some(4), Some(seed), false, 4.0, None);
            n += 1;
            on += a.collisions;
            off += b.collisions;
            hit_on += (a.collisions > 0) as usize;
            hit_off += (b.collisions > 0) as usize;
            end_on += a.reached_end as usize;
            end_off += b.reached_end as usize;
            inter += a.interventions;
            speeds.extend(a.contacts.iter().map(|c| format!("{:.2}", c.1)));
        }
        println!(
            "| {set} | {n} | {hit_on} ({on} contacts; ego m/s {}) | {hit_off} ({off} contacts) | {end_on} | {end_off} | {inter} |",
            speeds.join(", ")
        );
    }
}
