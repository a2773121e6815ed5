//! The chance-constrained MPC: bounds, dynamics, obstacle avoidance, the
//! chance constraint against Monte Carlo, homotopy-guided solutions.
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use tandem_common::geometry::{Polyline, Vec2};
use tandem_vehicle::planning::mpc::model::ix;
use tandem_vehicle::planning::mpc::{chance, EgoGeometry, Mpc, MpcParams, MpcProblem};
use tandem_vehicle::planning::{Cov2, Horizon, Prediction, Reference};

fn params() -> MpcParams {
    let cfg = tandem_vehicle::config::VehicleConfig::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml"),
        &[],
    )
    .expect("config");
    cfg.planning.mpc
}

fn ego() -> EgoGeometry {
    EgoGeometry {
        wheelbase_m: 2.7,
        length_m: 4.54,
        width_m: 1.76,
        rear_overhang_m: 0.91,
    }
}

const H: Horizon = Horizon { steps: 35, dt_s: 0.2 };

fn straight() -> Reference {
    let path = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(200.0, 0.0)]).unwrap();
    Reference::with_constant_bounds(path, -1.75, 5.25)
}

fn standing(id: u32, at: Vec2, sigma: f64) -> Prediction {
    Prediction {
        id,
        radius_m: 0.3,
        dynamic: true,
        mean: vec![at; H.steps + 1],
        cov: vec![Cov2::isotropic(sigma); H.steps + 1],
    }
}

/// An unguided problem at 2 m/s reference speed, no stop point.
fn unguided<'a>(x0: [f64; 6], reference: &'a Reference, obstacles: &'a [Prediction]) -> MpcProblem<'a> {
    MpcProblem {
        x0,
        reference,
        reference_speed_mps: 2.0,
        stop_s_m: None,
        obstacles,
        guidance: None,
        reinitialise: false,
    }
}

fn check_bounds_and_dynamics(mpc: &Mpc, x0: [f64; 6], sol: &tandem_vehicle::planning::mpc::MpcSolution) {
    let p = mpc.params();
    assert_eq!(sol.states.len(), H.steps + 1);
    assert_eq!(sol.states[0], x0);
    for u in &sol.inputs {
        assert!(
            u[0] <= p.max_accel_mps2 + 1e-6 && u[0] >= -p.max_decel_mps2 - 1e-6,
            "{u:?}"
        );
        assert!(u[1].abs() <= p.max_steering_rate_radps + 1e-6);
    }
    for x in &sol.states[1..] {
        assert!(x[ix::V] >= -1e-3 && x[ix::V] <= p.max_speed_mps + 1e-3, "{x:?}");
        assert!(x[ix::DELTA].abs() <= p.max_steering_rad + 1e-3, "{x:?}");
    }
    // The plan is the rollout; the QP's own states agree to solver tolerance.
    let roll = mpc.model().rollout(&x0, &sol.inputs, H.dt_s);
    assert_eq!(roll, sol.states);
    assert!(sol.dynamics_defect < 0.05, "defect {}", sol.dynamics_defect);
}

#[test]
fn accelerates_to_the_reference_speed_on_an_empty_road() {
    let reference = straight();
    let mut mpc = Mpc::new(params(), H, ego());
    let x0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let pb = unguided(x0, &reference, &[]);
    let sol = mpc.solve(&pb);
    assert!(sol.feasible, "{:?}", sol.failure);
    check_bounds_and_dynamics(&mpc, x0, &sol);
    let last = sol.states.last().unwrap();
    assert!((last[ix::V] - 2.0).abs() < 0.1, "end speed {}", last[ix::V]);
    assert!(sol.states.iter().all(|x| x[ix::Y].abs() < 0.05));
    eprintln!("qp times {:?}", sol.qp_times_s);
}

#[test]
fn passes_a_pedestrian_standing_in_the_lane_and_keeps_the_chance_margin() {
    let reference = straight();
    let mut mpc = Mpc::new(params(), H, ego());
    let obs = [standing(1, Vec2::new(10.0, 0.0), 0.1)];
    let mut x0 = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0];
    // Closed loop for 8 s: replan each 0.2 s from the plan's next state.
    let mut min_clear = f64::INFINITY;
    for _ in 0..40 {
        let pb = unguided(x0, &reference, &obs);
        let sol = mpc.solve(&pb);
        assert!(sol.feasible, "{:?}", sol.failure);
        check_bounds_and_dynamics(&mpc, x0, &sol);
        assert!(sol.min_margin_m > -0.05, "margin {}", sol.min_margin_m);
        x0 = sol.states[1];
        for &off in mpc.disc_offsets_m() {
            let c = Vec2::new(x0[0] + off * x0[2].cos(), x0[1] + off * x0[2].sin());
            min_clear = min_clear.min(c.dist(Vec2::new(10.0, 0.0)) - mpc.disc_radius_m() - 0.3);
        }
    }
    assert!(x0[0] > 14.0, "it passed the pedestrian: x = {}", x0[0]);
    assert!(min_clear > 0.0, "clearance {min_clear}");
}

#[test]
fn chance_constraint_matches_monte_carlo() {
    // Ego disc at the origin, obstacle mean 2 m away along x with σ = 0.4 m:
    // place the mean where the constraint is tight and sample.
    let (r, sigma, eps): (f64, f64, f64) = (1.2, 0.4, 0.05);
    let kappa = chance::probit(1.0 - eps);
    let a = Vec2::new(-1.0, 0.0); // from the mean towards the ego
    let cov = Cov2::isotropic(sigma);
    let d = chance::margin(a, &cov, r, kappa); // tight: aᵀ(p − μ) = margin
    let mu = Vec2::new(d, 0.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let n = Normal::new(0.0, sigma).unwrap();
    let trials = 200_000;
    let (mut half_plane, mut collide) = (0u32, 0u32);
    for _ in 0..trials {
        let o = Vec2::new(mu.x + n.sample(&mut rng), mu.y + n.sample(&mut rng));
        if a.dot(Vec2::new(0.0, 0.0).minus(o)) < r {
            half_plane += 1;
        }
        if o.norm() < r {
            collide += 1;
        }
    }
    let p_half = half_plane as f64 / trials as f64;
    let p_coll = collide as f64 / trials as f64;
    // The linearised constraint's violation probability is ε; the collision
    // probability is bounded by it (and not far below for a small σ).
    assert!((p_half - eps).abs() < 0.003, "half-plane {p_half}");
    assert!(p_coll <= eps + 0.002 && p_coll > 0.3 * eps, "collision {p_coll}");
}

/// Steps until a trajectory's body discs first touch a prediction's mean
/// (None: never), with the body as one 1.2 m disc per metre of length.
fn first_contact(states: &[[f64; 6]], o: &Prediction) -> Option<usize> {
    states.iter().enumerate().skip(1).find_map(|(k, x)| {
        let (c, s) = (x[ix::PSI].cos(), x[ix::PSI].sin());
        let hit = (0..=4).any(|i| {
            let off = -0.9 + i as f64 * (4.54 / 4.0);
            let p = Vec2::new(x[0] + c * off, x[1] + s * off);
            p.dist(o.mean[k.min(o.mean.len() - 1)]) < 0.3 + 1.0
        });
        hit.then_some(k)
    })
}

#[test]
fn the_braking_trajectory_does_not_stop_where_a_pedestrian_is_walking() {
    let reference = straight();
    let mpc = Mpc::new(params(), H, ego());
    let x0 = [0.0, 0.0, 0.0, 4.0, 0.0, 0.0];
    let plain = mpc.braking(&x0);
    // Where full braking comes to rest, a pedestrian arrives after 5 s at
    // 1.2 m/s from the right, walking straight on (not yielding); a gentler
    // stop is past their path by then.
    let rest = plain.0.last().unwrap();
    let front = Vec2::new(rest[0] + 3.0, rest[1]);
    let mean: Vec<Vec2> = (0..=H.steps)
        .map(|k| Vec2::new(front.x, front.y - 6.0 + 1.2 * k as f64 * H.dt_s))
        .collect();
    let walker = Prediction {
        id: 1,
        radius_m: 0.3,
        dynamic: true,
        mean,
        cov: vec![Cov2::isotropic(0.1); H.steps + 1],
    };
    assert!(
        first_contact(&plain.0, &walker).is_some(),
        "the setup must put full braking in the path"
    );
    let pb = MpcProblem {
        x0,
        reference: &reference,
        reference_speed_mps: 4.0,
        stop_s_m: None,
        obstacles: std::slice::from_ref(&walker),
        guidance: None,
        reinitialise: false,
    };
    let (states, inputs) = mpc.safest_braking(&pb);
    assert_eq!(first_contact(&states, &walker), None, "{states:?}");
    // Still braking: speed never rises and ends at standstill, on the road.
    let v: Vec<f64> = states.iter().map(|x| x[ix::V]).collect();
    assert!(
        v.windows(2).all(|w| w[1] <= w[0] + 1e-9) && v.last().unwrap().abs() < 1e-9,
        "{v:?}"
    );
    assert!(inputs.iter().all(|u| u[0] <= 0.0));
    assert!(states.iter().all(|x| x[1] > -1.75 && x[1] < 5.25), "{states:?}");
    // With nothing around, it is plain full braking.
    let empty = MpcProblem { obstacles: &[], ..pb };
    assert_eq!(mpc.safest_braking(&empty).0, plain.0);
}

#[test]
fn obstacle_screening_is_exact() {
    // Leaving every obstacle row out at first forces the re-solves that add
    // the violated ones; the plan must match the one with every row in.
    let reference = straight();
    let obs = [
        standing(1, Vec2::new(10.0, 0.0), 0.1),
        standing(2, Vec2::new(25.0, 1.5), 0.1),
    ];
    let pb = unguided([0.0, 0.0, 0.0, 2.0, 0.0, 0.0], &reference, &obs);
    let with = |screen: f64| {
        let mut p = params();
        p.obstacle_screen_m = screen;
        Mpc::new(p, H, ego()).solve(&pb)
    };
    let all_rows = with(f64::INFINITY);
    let generated = with(f64::NEG_INFINITY);
    let configured = with(params().obstacle_screen_m);
    assert!(all_rows.feasible && generated.feasible && configured.feasible);
    assert_eq!(
        all_rows.qp_times_s.len(),
        all_rows.sqp_iterations,
        "no re-solve with every row in"
    );
    assert!(
        generated.qp_times_s.len() > generated.sqp_iterations,
        "rows left out and violated must be added and the QP solved again"
    );
    for sol in [&generated, &configured] {
        let gap = sol
            .states
            .iter()
            .zip(&all_rows.states)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
        assert!(gap < 1e-3, "screened plan differs from the full one by {gap}");
        assert!(sol.min_margin_m > -0.05, "margin {}", sol.min_margin_m);
    }
}
