//! T-MPC++ as a whole: guided planners keep their class, the fallback
//! engages when guidance finds nothing, infeasibility brakes, and whole
//! experiment runs are deterministic and reach the goal on time.
use std::path::Path;
use tandem_common::geometry::{Polyline, Vec2};
use tandem_vehicle::autonomy::{ego_geometry, make_planner};
use tandem_vehicle::config::VehicleConfig;
use tandem_vehicle::experiment::{run_one, ComputeDelay, RunOptions};
use tandem_vehicle::planning::guidance::classify;
use tandem_vehicle::planning::mpc::model::ix;
use tandem_vehicle::planning::{Cov2, PlannerKind, PlanningInput, Prediction, Reference};

fn config() -> VehicleConfig {
    VehicleConfig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml"),
        &[],
    )
    .expect("config")
}

fn standing(id: u32, at: Vec2, n: usize) -> Prediction {
    Prediction {
        id,
        radius_m: 0.3,
        dynamic: true,
        mean: vec![at; n + 1],
        cov: vec![Cov2::isotropic(0.1); n + 1],
    }
}

fn wide_road() -> Reference {
    let path = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(120.0, 0.0)]).unwrap();
    Reference::with_constant_bounds(path, -4.5, 4.5)
}

#[test]
fn guided_planners_stay_in_their_class_and_the_fallback_is_classified() {
    let cfg = config();
    let n = cfg.planning.horizon.steps;
    let ego = ego_geometry(&cfg.sim.ego);
    let mut planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego, 2).unwrap();
    let reference = wide_road();
    // A pedestrian in the middle of a 9 m road: pass left or right.
    let obs = [standing(7, Vec2::new(14.0, 0.0), n)];
    let x0 = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0];
    let mut guided_seen = std::collections::BTreeSet::new();
    for cycle in 0..5 {
        let plan = planner.plan(&PlanningInput {
            t_s: cycle as f64 * 0.1,
            x0,
            reference: &reference,
            reference_speed_mps: 2.0,
            stop_s_m: None,
            obstacles: &obs,
        });
        assert!(!plan.braking);
        let centre = ego.length_m / 2.0 - ego.rear_overhang_m;
        for c in &plan.candidates {
            let got = classify(
                &c.trajectory.points(centre),
                &obs,
                cfg.planning.guidance.pass_threshold_rad,
            );
            if c.guided && c.feasible {
                assert_eq!(got.label(), c.class_label, "slot {} left its class", c.slot);
                guided_seen.insert(c.class_label.clone());
            }
        }
        let chosen = plan.chosen().expect("a feasible plan");
        assert!(chosen.feasible && chosen.max_slack_m <= cfg.planning.mpc.slack_tolerance_m);
    }
    assert!(guided_seen.len() >= 2, "both sides planned: {guided_seen:?}");
}

#[test]
fn fallback_engages_when_guidance_finds_nothing_and_tmpc_without_it_brakes() {
    let mut cfg = config();
    // Guidance that cannot connect anything: edges may not move.
    cfg.planning.guidance.max_speed_mps = 1e-3;
    let n = cfg.planning.horizon.steps;
    let ego = ego_geometry(&cfg.sim.ego);
    let reference = wide_road();
    let obs = [standing(7, Vec2::new(14.0, 0.0), n)];
    let input = PlanningInput {
        t_s: 0.0,
        x0: [0.0, 0.0, 0.0, 2.0, 0.0, 0.0],
        reference: &reference,
        reference_speed_mps: 2.0,
        stop_s_m: None,
        obstacles: &obs,
    };
    let mut tmpc = make_planner(PlannerKind::Tmpc, &cfg.planning, ego, 2).unwrap();
    let plan = tmpc.plan(&input);
    assert_eq!(plan.guidance_paths, 0);
    let c = plan.chosen().expect("the fallback");
    assert!(!c.guided && c.feasible && !plan.braking);
    let mut nofb = make_planner(PlannerKind::TmpcNofallback, &cfg.planning, ego, 2).unwrap();
    let plan = nofb.plan(&input);
    assert!(plan.braking && plan.chosen.is_none());
}

#[test]
fn infeasible_everywhere_gives_the_braking_trajectory() {
    let cfg = config();
    let n = cfg.planning.horizon.steps;
    let ego = ego_geometry(&cfg.sim.ego);
    let reference = wide_road();
    // A row of obstacles across the whole road 3 m ahead of the bumper at 4 m/s.
    let obs: Vec<Prediction> = (0..10)
        .map(|i| standing(i, Vec2::new(7.5, -4.5 + i as f64), n))
        .collect();
    for kind in [PlannerKind::Tmpc, PlannerKind::Lmpcc] {
        let mut p = make_planner(kind, &cfg.planning, ego, 2).unwrap();
        let plan = p.plan(&PlanningInput {
            t_s: 0.0,
            x0: [0.0, 0.0, 0.0, 4.0, 0.0, 0.0],
            reference: &reference,
            reference_speed_mps: 4.0,
            stop_s_m: None,
            obstacles: &obs,
        });
        assert!(
            plan.braking,
            "{kind:?}: {:?}",
            plan.candidates.iter().map(|c| &c.failure).collect::<Vec<_>>()
        );
        assert!(plan.candidates.iter().all(|c| !c.feasible));
        let v: Vec<f64> = plan.trajectory.states.iter().map(|x| x[ix::V]).collect();
        assert!(
            v.windows(2).all(|w| w[1] <= w[0] + 1e-9) && v.last().unwrap().abs() < 1e-9,
            "{v:?}"
        );
    }
}

/// The configured compute delay (fixed, deterministic).
fn cfg_delay() -> ComputeDelay {
    let c = config();
    c.experiment.delay(c.experiment.compute_delay)
}

fn run(seed: u64, pedestrians: usize, planner: PlannerKind) -> tandem_vehicle::experiment::RunResult {
    run_with(&config(), seed, pedestrians, planner)
}

/// The default configuration with the simulator's true ego state (an
/// oracle): the planner's own figures, apart from localization.
fn truth_ego_config() -> VehicleConfig {
    let mut cfg = config();
    cfg.autonomy.ego = tandem_vehicle::inputs::EgoInput::SimTruth;
    cfg
}

fn run_with(
    cfg: &VehicleConfig,
    seed: u64,
    pedestrians: usize,
    planner: PlannerKind,
) -> tandem_vehicle::experiment::RunResult {
    run_one(
        cfg,
        &RunOptions {
            scenario: "crossing".into(),
            pedestrians,
            seed,
            planner,
            workers: 2,
            keep_trajectories: true,
            compute_delay: cfg_delay(),
        },
    )
    .expect("run")
}

#[test]
fn an_experiment_run_is_deterministic() {
    let (a, b) = (run(3, 2, PlannerKind::Tmpc), run(3, 2, PlannerKind::Tmpc));
    assert!(a.reached && b.reached);
    assert_eq!(a.duration_s, b.duration_s);
    assert_eq!(a.collisions, b.collisions);
    assert_eq!(a.min_pedestrian_distance_m, b.min_pedestrian_distance_m);
    assert_eq!(a.trace.len(), b.trace.len());
    for (x, y) in a.trace.iter().zip(&b.trace) {
        assert_eq!((x.ego, x.speed_mps), (y.ego, y.speed_mps));
    }
}

#[test]
fn without_pedestrians_tmpc_takes_path_length_over_reference_speed() {
    let r = run(1, 0, PlannerKind::Tmpc);
    // crossing: 36 m at 2 m/s, from rest at the MPC's acceleration limit
    // (v / 2a lost), the first plan one compute delay after the start.
    let cfg = config();
    let delay = match cfg_delay() {
        ComputeDelay::Fixed(s) => s,
        _ => 0.0,
    };
    let ideal = 36.0 / 2.0 + 2.0 / (2.0 * cfg.planning.mpc.max_accel_mps2) + delay;
    assert!(r.reached && r.collisions == 0);
    assert!(r.duration_s <= 1.05 * ideal, "{} s against {ideal} s", r.duration_s);
}

/// T-MPC++ on the first five evaluation seeds (never tuned on) at 4
/// crossing pedestrians, compute delay in the loop, objects from the LiDAR
/// and the ego state from the simulator (ORACLE: this is the planner's
/// test; with `ego = "ndt-ekf"` seed 1002 has a contact while moving, see
/// BENCHMARKS "Table I with NDT + EKF"): no contact while the ego moves,
/// and every run reaches the goal.
#[test]
fn tmpc_never_hits_a_pedestrian_while_moving_on_evaluation_seeds() {
    let cfg = truth_ego_config();
    let (first, _) = cfg.experiment.seeds(tandem_vehicle::experiment::SeedSet::Evaluation);
    for seed in first..first + 5 {
        let r = run_with(&cfg, seed, 4, PlannerKind::Tmpc);
        let moving: Vec<_> = r.contacts.iter().filter(|c| c.moving).collect();
        assert!(moving.is_empty(), "seed {seed}: contact while moving: {moving:?}");
        assert!(r.reached, "seed {seed}: timed out");
    }
}

/// A walker crossing 3.5 m ahead of the rear axle in 3 s: every braking
/// trajectory stops the car across its path, while the plan being driven
/// (on at 3 m/s) is past it by then. Recovery drives that plan on; with no
/// previous plan it can only brake; with a walker that braking misses, it
/// brakes.
#[test]
fn recovery_completes_a_pass_rather_than_stopping_in_a_walkers_path() {
    use tandem_vehicle::planning::mpc::{Mpc, MpcProblem};
    use tandem_vehicle::planning::Trajectory;
    let cfg = config();
    let h = cfg.planning.horizon;
    let mpc = Mpc::new(cfg.planning.mpc, h, ego_geometry(&cfg.sim.ego));
    let reference = wide_road();
    let walker = |x: f64| Prediction {
        id: 1,
        radius_m: 0.3,
        dynamic: true,
        mean: (0..=h.steps)
            .map(|k| Vec2::new(x, -4.5 + 1.5 * k as f64 * h.dt_s))
            .collect(),
        cov: vec![Cov2::isotropic(0.01); h.steps + 1],
    };
    let x0 = [0.0, 0.0, 0.0, 3.0, 0.0, 0.0];
    let on_at_3 = Trajectory {
        t0_s: 0.0,
        dt_s: h.dt_s,
        states: (0..=h.steps)
            .map(|k| {
                let x = 3.0 * k as f64 * h.dt_s;
                [x, 0.0, 0.0, 3.0, 0.0, x]
            })
            .collect(),
        inputs: vec![[0.0, 0.0]; h.steps],
    };
    let recover = |obs: &[Prediction], prev: Option<&Trajectory>| {
        let pb = MpcProblem {
            x0,
            reference: &reference,
            reference_speed_mps: 3.0,
            stop_s_m: None,
            obstacles: obs,
            guidance: None,
            reinitialise: false,
        };
        mpc.safest_recovery(&pb, 0.0, prev, &[])
    };
    let (xs, _, on) = recover(&[walker(3.5)], Some(&on_at_3));
    assert!(on, "drove on");
    assert!(xs.last().unwrap()[ix::X] > 15.0, "{:?}", xs.last());
    let (xs, _, on) = recover(&[walker(3.5)], None);
    assert!(!on && xs.last().unwrap()[ix::V].abs() < 1e-9, "braked to a stop");
    // Far ahead: braking stops short of it, so the car brakes.
    let (_, _, on) = recover(&[walker(12.0)], Some(&on_at_3));
    assert!(!on, "braking is clear: it brakes");
}

/// A Table I run driving on NDT + EKF (the default ego) against the map of
/// its own mapping drive, on the first evaluation seed: it reaches the
/// goal, and the estimate meets the targets against the truth
/// (lateral RMS ≤ 0.10 m, max ≤ 0.30 m, yaw RMS ≤ 0.5°), localized from
/// the first scan on (≤ 0.2 s without an estimate) and never lost.
#[test]
fn a_table_i_run_on_ndt_ekf_localizes_within_the_targets() {
    let cfg = config();
    assert_eq!(
        cfg.autonomy.ego,
        tandem_vehicle::inputs::EgoInput::NdtEkf,
        "the default"
    );
    let (first, _) = cfg.experiment.seeds(tandem_vehicle::experiment::SeedSet::Evaluation);
    let r = run_with(&cfg, first, 4, PlannerKind::Tmpc);
    assert!(r.reached, "timed out");
    assert_eq!(r.inputs, "objects=lidar;ego=ndt-ekf");
    let l = r.localization.expect("a localization report");
    assert!(l.ndt_ekf.lateral_rms_m <= 0.10, "{l:?}");
    assert!(l.ndt_ekf.lateral_max_m <= 0.30, "{l:?}");
    assert!(l.ndt_ekf.yaw_rms_deg <= 0.5, "{l:?}");
    assert!(l.ndt_ekf.lost_s <= 0.2, "{l:?}");
    assert_eq!(l.scans.losses, 0, "{l:?}");
    assert!(l.ndt_ekf.samples > 1000, "{l:?}");
}
