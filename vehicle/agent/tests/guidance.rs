//! The T-MPC++ guidance planner: homotopy classification by winding angles,
//! distinct collision-free guidance trajectories in a corridor, stable class
//! ids over consecutive cycles, determinism, and its run time.
use std::f64::consts::PI;
use tandem_common::geometry::{Polyline, Vec2};
use tandem_vehicle::planning::guidance::{
    classify, winding_angle, GuidanceInput, GuidanceOutput, GuidanceParams, GuidancePlanner, HomotopyClass, Side,
};
use tandem_vehicle::planning::{Cov2, Horizon, Prediction, Reference};

const HORIZON: Horizon = Horizon { steps: 35, dt_s: 0.2 };
const EGO_RADIUS_M: f64 = 1.0;

fn obstacle(id: u32, mean: Vec<Vec2>, dynamic: bool) -> Prediction {
    let n = mean.len();
    Prediction {
        id,
        radius_m: 0.3,
        dynamic,
        mean,
        cov: vec![Cov2::isotropic(0.1); n],
    }
}

fn standing(id: u32, at: Vec2) -> Prediction {
    obstacle(id, vec![at; HORIZON.steps + 1], true)
}

fn walking(id: u32, from: Vec2, v: Vec2) -> Prediction {
    let mean = (0..=HORIZON.steps)
        .map(|k| from.plus(v.scale(k as f64 * HORIZON.dt_s)))
        .collect();
    obstacle(id, mean, true)
}

/// A path through `waypoints` at the given times, sampled at t_k.
fn timed_path(waypoints: &[(f64, Vec2)]) -> Vec<Vec2> {
    (0..=HORIZON.steps)
        .map(|k| {
            let t = k as f64 * HORIZON.dt_s;
            let i = waypoints
                .iter()
                .rposition(|w| w.0 <= t)
                .unwrap()
                .min(waypoints.len() - 2);
            let ((ta, a), (tb, b)) = (waypoints[i], waypoints[i + 1]);
            a.plus(b.minus(a).scale(((t - ta) / (tb - ta)).clamp(0.0, 1.0)))
        })
        .collect()
}

fn corridor(right: f64, left: f64) -> Reference {
    let path = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(40.0, 0.0)]).unwrap();
    Reference::with_constant_bounds(path, right, left)
}

fn input<'a>(reference: &'a Reference, obstacles: &'a [Prediction], x: f64, dt_since_last_s: f64) -> GuidanceInput<'a> {
    GuidanceInput {
        start: Vec2::new(x, 0.0),
        heading_rad: 0.0,
        speed_mps: 4.0,
        reference,
        s0_m: x,
        reference_speed_mps: 4.0,
        obstacles,
        ego_radius_m: EGO_RADIUS_M,
        horizon: HORIZON,
        dt_since_last_s,
    }
}

/// Every trajectory has steps + 1 points from the start, inside the shrunk
/// corridor, outside every inflated tube at its samples, in its class.
fn check_output(out: &GuidanceOutput, inp: &GuidanceInput, params: &GuidanceParams) {
    check_output_within(out, inp, params, 1e-6);
}

/// [`check_output`] with a tolerance on the corridor (curved roads: edges
/// are checked against it every 2 m).
fn check_output_within(out: &GuidanceOutput, inp: &GuidanceInput, params: &GuidanceParams, corridor_tol_m: f64) {
    for tr in &out.trajectories {
        assert_eq!(tr.points.len(), HORIZON.steps + 1);
        assert_eq!(tr.points[0], inp.start);
        for (k, p) in tr.points.iter().enumerate() {
            let pr = inp.reference.path.project(*p, None);
            let (lo, hi) = inp.reference.bounds_at(pr.s);
            assert!(
                pr.lateral >= lo + EGO_RADIUS_M - corridor_tol_m && pr.lateral <= hi - EGO_RADIUS_M + corridor_tol_m,
                "{}: k={k} lateral {} outside [{lo}, {hi}] shrunk by the ego radius",
                tr.class.label(),
                pr.lateral
            );
            for o in inp.obstacles {
                let r = o.radius_m + EGO_RADIUS_M + params.clearance_m;
                assert!(
                    p.dist(o.mean[k]) >= r - 1e-6,
                    "{}: k={k} {p:?} within {r} of obstacle {} at {:?}",
                    tr.class.label(),
                    o.id,
                    o.mean[k]
                );
            }
        }
        assert_eq!(classify(&tr.points, inp.obstacles, params.pass_threshold_rad), tr.class);
    }
    for (i, a) in out.trajectories.iter().enumerate() {
        for b in &out.trajectories[i + 1..] {
            assert_ne!(a.class, b.class, "classes must be distinct");
            assert_ne!(a.class_id, b.class_id);
        }
    }
    assert!(
        out.trajectories.windows(2).all(|w| w[0].cost <= w[1].cost),
        "best first"
    );
}

#[test]
fn winding_classifies_passes_around_a_static_obstacle() {
    let obs = [obstacle(3, vec![Vec2::new(10.0, 0.0); HORIZON.steps + 1], false)];
    let left = timed_path(&[
        (0.0, Vec2::new(0.0, 0.0)),
        (2.5, Vec2::new(10.0, 2.0)),
        (7.0, Vec2::new(28.0, 0.0)),
    ]);
    let right = timed_path(&[
        (0.0, Vec2::new(0.0, 0.0)),
        (2.5, Vec2::new(10.0, -2.0)),
        (7.0, Vec2::new(28.0, 0.0)),
    ]);
    let behind = timed_path(&[(0.0, Vec2::new(0.0, 0.0)), (7.0, Vec2::new(7.0, 0.5))]);
    let w = winding_angle(&left, &obs[0].mean);
    assert!(
        (-PI - 1e-9..-2.5).contains(&w),
        "left pass winds clockwise by nearly π: {w}"
    );
    assert!(winding_angle(&right, &obs[0].mean) > 2.5);
    assert!(winding_angle(&behind, &obs[0].mean).abs() < 0.2);
    assert_eq!(classify(&left, &obs, 0.8).sides, vec![(3, Side::Left)]);
    assert_eq!(classify(&right, &obs, 0.8).sides, vec![(3, Side::Right)]);
    assert_eq!(classify(&behind, &obs, 0.8).sides, vec![(3, Side::NotPassed)]);
    // Two different paths on the same side: one class.
    let wide_left = timed_path(&[
        (0.0, Vec2::new(0.0, 0.0)),
        (1.0, Vec2::new(4.0, 3.5)),
        (7.0, Vec2::new(30.0, 1.0)),
    ]);
    assert_eq!(classify(&wide_left, &obs, 0.8), classify(&left, &obs, 0.8));
    assert_ne!(classify(&left, &obs, 0.8), classify(&right, &obs, 0.8));
}

#[test]
fn winding_classifies_passes_around_a_moving_obstacle() {
    // A pedestrian crossing the road at x = 12 from right to left at 1 m/s.
    let ped = walking(5, Vec2::new(12.0, -4.0), Vec2::new(0.0, 1.0));
    let obs = [ped];
    // Fast ego along the centre: at x = 12 at t = 1.5 s, pedestrian at y = -2.5
    // (on the ego's right): the ego passes left of (in front of) it.
    let ahead = timed_path(&[(0.0, Vec2::new(0.0, 0.0)), (7.0, Vec2::new(56.0, 0.0))]);
    // Slow ego: at x = 12 at t = 6 s, the pedestrian is at y = +2 by then:
    // the ego passes behind it, to its right.
    let behind = timed_path(&[(0.0, Vec2::new(0.0, 0.0)), (7.0, Vec2::new(14.0, 0.0))]);
    // Walking alongside it at its pace, 6 m away, never passing it.
    let along = timed_path(&[(0.0, Vec2::new(6.0, -4.0)), (7.0, Vec2::new(6.0, 3.0))]);
    assert_eq!(classify(&ahead, &obs, 0.8).sides, vec![(5, Side::Left)]);
    assert_eq!(classify(&behind, &obs, 0.8).sides, vec![(5, Side::Right)]);
    assert_eq!(classify(&along, &obs, 0.8).sides, vec![(5, Side::NotPassed)]);
    // The same side but a different path: merged.
    let ahead_wide = timed_path(&[
        (0.0, Vec2::new(0.0, 0.0)),
        (2.0, Vec2::new(14.0, 1.5)),
        (7.0, Vec2::new(50.0, 0.0)),
    ]);
    assert_eq!(classify(&ahead_wide, &obs, 0.8), classify(&ahead, &obs, 0.8));
    // An obstacle behind the ego is never passed.
    let back = [standing(9, Vec2::new(-8.0, 1.0))];
    assert_eq!(classify(&ahead, &back, 0.8).sides, vec![(9, Side::NotPassed)]);
    let label = HomotopyClass {
        sides: vec![(3, Side::Left), (5, Side::Right), (7, Side::NotPassed)],
    }
    .label();
    assert_eq!(label, "L3 R5 -7");
}

#[test]
fn pedestrian_in_the_road_middle_gives_left_and_right_passes() {
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-4.0, 4.0);
    let obs = [standing(1, Vec2::new(10.0, 0.0))];
    let inp = input(&reference, &obs, 0.0, 0.0);
    let out = GuidancePlanner::new(params).plan(&inp);
    check_output(&out, &inp, &params);
    let sides: Vec<Side> = out.trajectories.iter().map(|t| t.class.side_of(1)).collect();
    assert!(out.trajectories.len() >= 2, "{sides:?}");
    assert!(sides.contains(&Side::Left) && sides.contains(&Side::Right), "{sides:?}");
    // The passes clear the pedestrian laterally where the ego is at x = 10.
    for tr in &out.trajectories {
        if tr.class.side_of(1) == Side::Left {
            assert!(tr.points.iter().all(|p| (p.x - 10.0).abs() > 1.5 || p.y > 0.0));
        }
    }
}

#[test]
fn lane_corridor_fits_only_the_left_pass() {
    // The ego lane with the opposite lane on its left (-1.75 / +5.25): the
    // body centre may use lateral offsets [-0.75, 4.25], the pedestrian's
    // inflated disc blocks [-1.5, 1.5], so there is no gap on its right.
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-1.75, 5.25);
    let obs = [standing(1, Vec2::new(10.0, 0.0))];
    let inp = input(&reference, &obs, 0.0, 0.0);
    let out = GuidancePlanner::new(params).plan(&inp);
    check_output(&out, &inp, &params);
    assert!(!out.trajectories.is_empty());
    assert!(out.trajectories.iter().all(|t| t.class.side_of(1) != Side::Right));
    assert!(out.trajectories.iter().any(|t| t.class.side_of(1) == Side::Left));
}

#[test]
fn class_ids_stay_stable_as_the_scene_advances() {
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-4.0, 4.0);
    let obs_at = |t: f64| [walking(1, Vec2::new(14.0, -0.5 + 0.2 * t), Vec2::new(0.0, 0.2))];
    let mut planner = GuidancePlanner::new(params);
    let mut by_side: Vec<(Side, u64)> = Vec::new();
    let mut stable = 0;
    let mut comparisons = 0;
    for cycle in 0..20 {
        let t = cycle as f64 * 0.1;
        let obs = obs_at(t);
        let inp = input(&reference, &obs, 4.0 * t, if cycle == 0 { 0.0 } else { 0.1 });
        let out = planner.plan(&inp);
        check_output(&out, &inp, &params);
        assert!(!out.trajectories.is_empty());
        for tr in &out.trajectories {
            let side = tr.class.side_of(1);
            match by_side.iter().find(|(s, _)| *s == side) {
                Some((_, id)) => {
                    comparisons += 1;
                    if *id == tr.class_id {
                        stable += 1;
                    }
                }
                None => by_side.push((side, tr.class_id)),
            }
        }
        // Ids follow the topology: Left and Right never share an id.
        by_side.retain(|(s, _)| out.trajectories.iter().any(|tr| tr.class.side_of(1) == *s));
    }
    assert!(comparisons >= 20, "{comparisons}");
    assert_eq!(stable, comparisons, "a class that stays returned keeps its id");
}

#[test]
fn same_seed_same_inputs_same_outputs() {
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-4.0, 4.0);
    let run = |seed: u64| {
        let mut planner = GuidancePlanner::new(GuidanceParams { seed, ..params });
        (0..5)
            .map(|c| {
                let t = c as f64 * 0.1;
                let obs = [
                    walking(1, Vec2::new(12.0, -3.0), Vec2::new(0.1, 0.8)),
                    standing(2, Vec2::new(22.0, 2.0)),
                ];
                let obs: Vec<Prediction> = obs
                    .into_iter()
                    .map(|mut o| {
                        for m in &mut o.mean {
                            *m = m.plus(Vec2::new(0.0, 0.08 * t));
                        }
                        o
                    })
                    .collect();
                planner.plan(&input(&reference, &obs, 4.0 * t, if c == 0 { 0.0 } else { 0.1 }))
            })
            .collect::<Vec<_>>()
    };
    let a = run(7);
    assert_eq!(a, run(7));
    assert!(a.iter().all(|o| !o.trajectories.is_empty()));
    let mut reset = GuidancePlanner::new(GuidanceParams { seed: 7, ..params });
    let obs = [standing(1, Vec2::new(10.0, 0.0))];
    let first = reset.plan(&input(&reference, &obs, 0.0, 0.0));
    reset.plan(&input(&reference, &obs, 0.4, 0.1));
    reset.reset();
    assert_eq!(reset.plan(&input(&reference, &obs, 0.0, 0.0)), first);
}

#[test]
fn without_obstacles_one_class_along_the_reference() {
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-1.75, 5.25);
    let inp = input(&reference, &[], 0.0, 0.0);
    let out = GuidancePlanner::new(params).plan(&inp);
    check_output(&out, &inp, &params);
    assert_eq!(out.trajectories.len(), 1);
    let tr = &out.trajectories[0];
    assert!(tr.class.passes_nothing() && tr.class.sides.is_empty());
    assert!(tr.points.iter().all(|p| p.y.abs() < 0.3), "{:?}", tr.points);
    assert!(
        tr.points.windows(2).all(|w| w[1].x >= w[0].x - 1e-9),
        "forward along the path"
    );
    // 4 m/s for 7 s.
    assert!(
        (tr.points[HORIZON.steps].x - 28.0).abs() < 1.0,
        "{:?}",
        tr.points[HORIZON.steps]
    );
}

#[test]
fn far_and_behind_obstacles_are_not_passed() {
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-4.0, 4.0);
    let obs = [standing(4, Vec2::new(-6.0, 0.5)), standing(8, Vec2::new(15.0, 40.0))];
    let inp = input(&reference, &obs, 0.0, 0.0);
    let out = GuidancePlanner::new(params).plan(&inp);
    check_output(&out, &inp, &params);
    assert_eq!(out.trajectories.len(), 1);
    assert!(
        out.trajectories[0].class.passes_nothing(),
        "{}",
        out.trajectories[0].class.label()
    );
    assert_eq!(out.trajectories[0].class.label(), "-4 -8");
}

#[test]
fn curved_road_keeps_the_corridor_and_passes_both_sides() {
    // A 90° left curve of radius 25 m, corridor ±4 m, a pedestrian on the
    // centreline 12 m ahead.
    let params = GuidanceParams::defaults_for_tests();
    let arc: Vec<Vec2> = (0..=60)
        .map(|i| {
            let a = std::f64::consts::FRAC_PI_2 * i as f64 / 60.0;
            Vec2::new(25.0 * a.sin(), 25.0 * (1.0 - a.cos()))
        })
        .collect();
    let reference = Reference::with_constant_bounds(Polyline::new(arc).unwrap(), -4.0, 4.0);
    let obs = [standing(1, reference.path.point_at(12.0))];
    let inp = input(&reference, &obs, 0.0, 0.0);
    let out = GuidancePlanner::new(params).plan(&inp);
    check_output_within(&out, &inp, &params, 0.03);
    let sides: Vec<Side> = out.trajectories.iter().map(|t| t.class.side_of(1)).collect();
    assert!(sides.contains(&Side::Left) && sides.contains(&Side::Right), "{sides:?}");
    // Progress along the curve: the best path ends well past the pedestrian.
    let end = reference.path.project(out.trajectories[0].points[HORIZON.steps], None);
    assert!(end.s > 20.0, "{}", end.s);
}

#[test]
fn standstill_with_a_zero_reference_speed_stays_put() {
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-1.75, 5.25);
    let mut inp = input(&reference, &[], 0.0, 0.0);
    inp.speed_mps = 0.0;
    inp.reference_speed_mps = 0.0;
    let out = GuidancePlanner::new(params).plan(&inp);
    check_output(&out, &inp, &params);
    assert_eq!(out.trajectories.len(), 1);
    assert!(out.trajectories[0].points.iter().all(|p| p.dist(inp.start) < 0.5));
}

#[test]
fn a_start_outside_the_corridor_or_too_close_to_a_pedestrian_still_gets_guidance() {
    let params = GuidanceParams::defaults_for_tests();
    let reference = corridor(-1.75, 5.25);
    // Body centre 0.15 m beyond the shrunk right bound, a pedestrian 1.2 m
    // behind-left (inside its inflated 1.5 m disc) walking away.
    let obs = [walking(1, Vec2::new(-1.0, 0.0), Vec2::new(-0.5, 0.5))];
    let mut inp = input(&reference, &obs, 0.0, 0.0);
    inp.start = Vec2::new(0.0, -0.9);
    let out = GuidancePlanner::new(params).plan(&inp);
    assert!(!out.trajectories.is_empty());
    for tr in &out.trajectories {
        assert_eq!(tr.points.len(), HORIZON.steps + 1);
        assert_eq!(tr.points[0], inp.start);
        for p in &tr.points[10..] {
            let pr = reference.path.project(*p, None);
            assert!(pr.lateral >= -0.75 - 1e-6 && pr.lateral <= 4.25 + 1e-6, "{p:?}");
        }
    }
}

/// The crossing scene of [`timing`] at time `t`: 4 pedestrians walking
/// across a ±4 m road back and forth, 3 static obstacles.
fn crossing_scene(t: f64) -> Vec<Prediction> {
    let crossing = |id: u32, x: f64, speed: f64, phase: f64| {
        let u = (speed * t + phase) % 16.0;
        let (y, vy) = if u < 8.0 { (-4.0 + u, speed) } else { (12.0 - u, -speed) };
        walking(id, Vec2::new(x, y), Vec2::new(0.0, vy))
    };
    let mut obs = vec![
        crossing(1, 15.0, 1.0, 0.0),
        crossing(2, 30.0, 0.8, 5.0),
        crossing(3, 45.0, 1.2, 10.0),
        crossing(4, 62.0, 0.6, 3.0),
    ];
    for (id, at) in [
        (10, Vec2::new(22.0, -2.5)),
        (11, Vec2::new(38.0, 2.5)),
        (12, Vec2::new(55.0, 0.0)),
    ] {
        obs.push(obstacle(id, vec![at; HORIZON.steps + 1], false));
    }
    obs
}

/// Statistics of driving the crossing scene by following the best guidance
/// trajectory exactly (an ideal tracker: the ego moves to the trajectory at
/// t = 0.1 s each cycle; it brakes at 3 m/s² when there is none).
struct Drive {
    times_ms: Vec<f64>,
    trajectories: [usize; 5],
    smoothed: usize,
    min_clearance_m: f64,
    x_end: f64,
}

fn drive_crossing_scene(params: GuidanceParams, cycles: usize) -> Drive {
    let path = Polyline::new(vec![Vec2::new(0.0, 0.0), Vec2::new(120.0, 0.0)]).unwrap();
    let reference = Reference::with_constant_bounds(path, -4.0, 4.0);
    let mut planner = GuidancePlanner::new(params);
    let (mut pos, mut heading, mut speed) = (Vec2::new(0.0, 0.0), 0.0f64, 4.0f64);
    let mut d = Drive {
        times_ms: Vec::new(),
        trajectories: [0; 5],
        smoothed: 0,
        min_clearance_m: f64::INFINITY,
        x_end: 0.0,
    };
    for cycle in 0..cycles {
        let t = cycle as f64 * 0.1;
        let obs = crossing_scene(t);
        for o in &obs {
            d.min_clearance_m = d.min_clearance_m.min(pos.dist(o.mean[0]) - o.radius_m - EGO_RADIUS_M);
        }
        let inp = GuidanceInput {
            start: pos,
            heading_rad: heading,
            speed_mps: speed,
            s0_m: reference.path.project(pos, None).s,
            dt_since_last_s: if cycle == 0 { 0.0 } else { 0.1 },
            ..input(&reference, &obs, 0.0, 0.0)
        };
        let t0 = std::time::Instant::now();
        let out = planner.plan(&inp);
        d.times_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        d.trajectories[out.trajectories.len()] += 1;
        d.smoothed += out.trajectories.iter().filter(|t| t.smoothed).count();
        match out.trajectories.first() {
            Some(best) => {
                let next = best.points[0].plus(best.points[1].minus(best.points[0]).scale(0.5));
                let step = best.points[1].minus(best.points[0]);
                speed = step.norm() / HORIZON.dt_s;
                if step.norm() > 1e-6 {
                    heading = step.y.atan2(step.x);
                }
                pos = next;
            }
            None => {
                speed = (speed - 0.3).max(0.0);
                pos = pos.plus(Vec2::new(heading.cos(), heading.sin()).scale(speed * 0.1));
            }
        }
    }
    d.x_end = pos.x;
    d
}

#[test]
fn following_the_best_guidance_through_crossing_pedestrians_keeps_clear() {
    let params = GuidanceParams::defaults_for_tests();
    let d = drive_crossing_scene(params, 150);
    assert!(d.min_clearance_m > 0.0, "min clearance {}", d.min_clearance_m);
    assert!(d.x_end > 30.0, "progress {}", d.x_end);
    assert!(d.trajectories[0] <= 5, "{:?}", d.trajectories);
}

/// Run time of plan() over 20 s of the crossing scene (4 pedestrians, 3
/// static obstacles), one plan() every 0.1 s, the ego following the best
/// trajectory. `cargo test --release -p tandem-vehicle --test guidance --
/// --ignored --nocapture timing`.
#[test]
#[ignore]
fn timing() {
    let params = GuidanceParams::defaults_for_tests();
    let mut d = drive_crossing_scene(params, 200);
    d.times_ms.sort_by(f64::total_cmp);
    let n = d.times_ms.len();
    let mean = d.times_ms.iter().sum::<f64>() / n as f64;
    let total: usize = d.trajectories.iter().enumerate().map(|(k, c)| k * c).sum();
    println!(
        "guidance plan(): mean {mean:.2} ms, median {:.2} ms, p95 {:.2} ms, max {:.2} ms; cycles with 0..4 \
         trajectories {:?}; {}/{total} smoothed; min clearance {:.2} m; x after 20 s {:.1} m",
        d.times_ms[n / 2],
        d.times_ms[n * 95 / 100],
        d.times_ms[n - 1],
        d.trajectories,
        d.smoothed,
        d.min_clearance_m,
        d.x_end,
    );
}
