//! Pedestrians moved by the social-force model (Helbing & Molnár, "Social
//! force model for pedestrian dynamics", Phys. Rev. E 51, 1995).
//!
//! Each pedestrian relaxes towards its desired velocity (desired speed
//! towards its goal, time constant `relaxation_time_s`), is repelled by the
//! others through the elliptical potential `V0·exp(−b/σ)` of the 1995 paper
//! (the ellipse stretched along the other's step `v·Δt`), and by static
//! obstacles through `U0·exp(−d/R)` of the distance `d` to the obstacle's
//! footprint. Forces from behind (outside the field of view `2φ`) are
//! weighted by `c`. Speeds are capped at `max_speed_factor` times the
//! desired speed. Overlapping bodies are pushed apart by the contact force
//! of Helbing, Farkas & Vicsek (2000), `k·(2r − d)` per unit mass, so dense
//! counter-flows brush rather than pass through each other. Gaussian
//! acceleration noise (`noise_mps2`) models the
//! randomness of real walking.
//!
//! Reaction to the vehicle is optional and off by default: pedestrians then
//! do not yield, the worst case for the planner. When on, the vehicle's
//! footprint repels like an obstacle with its own strength and range.
//!
//! Gap acceptance is optional too and off by default (`gap_acceptance_s` 0):
//! a pedestrian then steps off the kerb (or walks on after a pause) the
//! moment its time comes, even into the side of a passing car. When on, it
//! looks first: it sets off only if walking straight on at its desired speed
//! would keep it clear of the vehicle, assumed to hold its velocity, for the
//! next `gap_acceptance_s` seconds, and otherwise keeps standing and looks
//! again next step. Real pedestrians cross on gaps this way (the Highway
//! Capacity Manual's critical gap: crossing time plus a start-up time).
//! Once walking, a pedestrian is committed and does not look again.
//!
//! All pedestrians are updated synchronously from the state at the start of
//! the step, in id order, so a run is deterministic for a given seed.
use crate::collision::{distance_and_direction, Footprint};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use tandem_common::geometry::{Pose2, Vec2};

/// Social-force parameters (`[sim.pedestrians]` in `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SocialForceParams {
    /// Relaxation time towards the desired velocity, seconds.
    pub relaxation_time_s: f64,
    /// Pedestrian–pedestrian potential strength V0, m²/s².
    pub pedestrian_strength_m2ps2: f64,
    /// Pedestrian–pedestrian potential range σ, metres.
    pub pedestrian_range_m: f64,
    /// Step horizon Δt of the elliptical potential, seconds.
    pub step_horizon_s: f64,
    /// Obstacle potential strength U0, m²/s².
    pub obstacle_strength_m2ps2: f64,
    /// Obstacle potential range R, metres.
    pub obstacle_range_m: f64,
    /// Half angle φ of the field of view, degrees.
    pub field_of_view_half_deg: f64,
    /// Weight c of forces from outside the field of view.
    pub out_of_view_weight: f64,
    /// Speed cap as a multiple of the desired speed.
    pub max_speed_factor: f64,
    /// Standard deviation of the acceleration noise, m/s² per axis.
    pub noise_mps2: f64,
    /// Whether pedestrians are repelled by the vehicle (default off: they do not yield).
    pub react_to_vehicle: bool,
    /// Vehicle potential strength, m²/s² (when reacting).
    pub vehicle_strength_m2ps2: f64,
    /// Vehicle potential range, metres (when reacting).
    pub vehicle_range_m: f64,
    /// Time ahead a pedestrian about to set off checks that its straight walk
    /// stays clear of the vehicle, seconds; 0 turns the check off (default:
    /// they step off whatever the car does).
    pub gap_acceptance_s: f64,
    /// Body contact stiffness per unit mass, 1/s² (pushes overlapping bodies apart).
    pub contact_stiffness_per_s2: f64,
    /// Footprint radius, metres.
    pub radius_m: f64,
    /// Height, metres.
    pub height_m: f64,
    /// Distance at which a goal counts as reached, metres.
    pub goal_tolerance_m: f64,
}

/// What a pedestrian is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Standing at the spawn point until the start time.
    Waiting,
    /// Walking to the goal (or to its pause point first).
    Walking,
    /// Standing at its pause point until `Pause::until_s`.
    Paused,
    /// Standing at the goal.
    Arrived,
}

/// One pedestrian.
#[derive(Debug, Clone, PartialEq)]
pub struct Pedestrian {
    /// Object id.
    pub id: u32,
    /// Position, metres.
    pub position: Vec2,
    /// Velocity, m/s.
    pub velocity: Vec2,
    /// Current goal.
    pub goal: Vec2,
    /// Where it came from (the next goal when walking back and forth).
    pub origin: Vec2,
    /// Desired walking speed, m/s.
    pub desired_speed_mps: f64,
    /// Time it starts walking, seconds.
    pub start_time_s: f64,
    /// Walk back and forth between origin and goal instead of stopping.
    pub repeat: bool,
    /// Phase.
    pub phase: Phase,
    /// A stop on the way (a pedestrian who halts in the lane), if any.
    pub pause: Option<Pause>,
}

/// A stop on a pedestrian's way to its goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pause {
    /// Where it stops, metres.
    pub at: Vec2,
    /// How long it stands there, seconds.
    pub duration_s: f64,
    /// When it walks on (set on arrival), seconds.
    pub until_s: Option<f64>,
}

impl Pedestrian {
    /// Heading of the pedestrian: its velocity's, else towards its goal.
    pub fn heading(&self) -> f64 {
        let d = if self.velocity.norm() > 1e-3 {
            self.velocity
        } else {
            self.goal.minus(self.position)
        };
        d.y.atan2(d.x)
    }
}

/// Elliptical potential argument b of Helbing & Molnár (1995), for the
/// relative position `r` (me minus other) and the other's step `step`.
fn ellipse_b(r: Vec2, step: Vec2) -> f64 {
    let s = step.norm();
    let a = r.norm() + r.minus(step).norm();
    0.5 * (a * a - s * s).max(0.0).sqrt()
}

fn weight(p: &SocialForceParams, desired_dir: Vec2, force: Vec2) -> f64 {
    let n = force.norm();
    if n < 1e-12 {
        return 1.0;
    }
    // The source lies against the force.
    if desired_dir.dot(force.scale(-1.0)) >= n * p.field_of_view_half_deg.to_radians().cos() {
        1.0
    } else {
        p.out_of_view_weight
    }
}

/// A static footprint that repels pedestrians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Repeller {
    /// Pose of the footprint.
    pub pose: Pose2,
    /// Footprint.
    pub footprint: Footprint,
}

/// The ego vehicle as pedestrians see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Body footprint and its pose.
    pub body: Repeller,
    /// Velocity of the body, m/s.
    pub velocity: Vec2,
}

/// Clearance a pedestrian keeps from the vehicle when judging a gap, metres.
const GAP_CLEARANCE_M: f64 = 0.5;

/// Whether `ped`, walking straight towards `target` at its desired speed,
/// stays clear of `vehicle` (holding its velocity) for `horizon_s` seconds.
fn gap_is_open(ped: &Pedestrian, target: Vec2, vehicle: &Vehicle, p: &SocialForceParams, horizon_s: f64) -> bool {
    let to = target.minus(ped.position);
    let walk = to.scale(ped.desired_speed_mps / to.norm().max(1e-9));
    let dt = 0.1;
    let steps = (horizon_s / dt).ceil() as usize;
    (0..=steps).all(|k| {
        let t = (k as f64 * dt).min(horizon_s);
        // Never beyond the target: it stops there.
        let along = (ped.desired_speed_mps * t).min(to.norm());
        let at = ped.position.plus(walk.scale(along / ped.desired_speed_mps.max(1e-9)));
        let pose = Pose2 {
            p: vehicle.body.pose.p.plus(vehicle.velocity.scale(t)),
            yaw: vehicle.body.pose.yaw,
        };
        let (d, _) = distance_and_direction(&vehicle.body.footprint, pose, at);
        d > p.radius_m + GAP_CLEARANCE_M
    })
}

/// Advances all pedestrians by `dt_s` at time `t_s`. `vehicle` is the ego,
/// used only when `react_to_vehicle` or gap acceptance is on.
pub fn step(
    peds: &mut [Pedestrian],
    obstacles: &[Repeller],
    vehicle: Option<Vehicle>,
    p: &SocialForceParams,
    t_s: f64,
    dt_s: f64,
    rng: &mut ChaCha8Rng,
) {
    let snapshot: Vec<(Vec2, Vec2, Phase)> = peds.iter().map(|q| (q.position, q.velocity, q.phase)).collect();
    for (i, ped) in peds.iter_mut().enumerate() {
        // Noise is drawn for everyone every step so one pedestrian's phase
        // does not shift the random stream of the others.
        let noise = Vec2::new(StandardNormal.sample(rng), StandardNormal.sample(rng)).scale(p.noise_mps2);
        let looks_clear = |ped: &Pedestrian, target: Vec2| match vehicle {
            Some(v) if p.gap_acceptance_s > 0.0 => gap_is_open(ped, target, &v, p, p.gap_acceptance_s),
            _ => true,
        };
        match ped.phase {
            Phase::Waiting if t_s >= ped.start_time_s && looks_clear(ped, ped.pause.map_or(ped.goal, |q| q.at)) => {
                ped.phase = Phase::Walking
            }
            Phase::Paused
                if ped.pause.and_then(|q| q.until_s).is_some_and(|u| t_s >= u) && looks_clear(ped, ped.goal) =>
            {
                ped.phase = Phase::Walking;
                ped.pause = None;
            }
            Phase::Waiting | Phase::Arrived | Phase::Paused => {
                ped.velocity = Vec2::default();
                continue;
            }
            Phase::Walking => {}
        }
        if let Some(q) = &mut ped.pause {
            if q.until_s.is_none() && ped.position.dist(q.at) <= p.goal_tolerance_m {
                q.until_s = Some(t_s + q.duration_s);
                ped.phase = Phase::Paused;
                ped.velocity = Vec2::default();
                continue;
            }
        }
        let target = ped.pause.map_or(ped.goal, |q| q.at);
        let to_goal = target.minus(ped.position);
        if ped.pause.is_none() && to_goal.norm() <= p.goal_tolerance_m {
            if ped.repeat {
                std::mem::swap(&mut ped.goal, &mut ped.origin);
            } else {
                ped.phase = Phase::Arrived;
                ped.velocity = Vec2::default();
                continue;
            }
        }
        let to_goal = ped.pause.map_or(ped.goal, |q| q.at).minus(ped.position);
        let e = to_goal.scale(1.0 / to_goal.norm().max(1e-9));
        let mut f = e
            .scale(ped.desired_speed_mps)
            .minus(ped.velocity)
            .scale(1.0 / p.relaxation_time_s);
        // Other pedestrians: −∇V(b(r)) by central differences.
        for (j, &(pos_j, vel_j, phase_j)) in snapshot.iter().enumerate() {
            if j == i || phase_j == Phase::Arrived && pos_j.dist(ped.position) > 5.0 {
                continue;
            }
            let r = ped.position.minus(pos_j);
            if r.norm() > 10.0 {
                continue;
            }
            let step = vel_j.scale(p.step_horizon_s);
            let v = |r: Vec2| p.pedestrian_strength_m2ps2 * (-ellipse_b(r, step) / p.pedestrian_range_m).exp();
            let h = 1e-5;
            let grad = Vec2::new(
                (v(r.plus(Vec2::new(h, 0.0))) - v(r.minus(Vec2::new(h, 0.0)))) / (2.0 * h),
                (v(r.plus(Vec2::new(0.0, h))) - v(r.minus(Vec2::new(0.0, h)))) / (2.0 * h),
            );
            let fij = grad.scale(-1.0);
            f = f.plus(fij.scale(weight(p, e, fij)));
            // Body contact (Helbing, Farkas & Vicsek 2000): a stiff push
            // when two bodies overlap, whatever the field of view.
            let overlap = 2.0 * p.radius_m - r.norm();
            if overlap > 0.0 {
                f = f.plus(r.scale(p.contact_stiffness_per_s2 * overlap / r.norm().max(1e-9)));
            }
        }
        let mut repel = |rep: &Repeller, strength: f64, range: f64| {
            let (d, away) = distance_and_direction(&rep.footprint, rep.pose, ped.position);
            if d > 5.0 {
                return;
            }
            let overlap = p.radius_m - d;
            let d = (d - p.radius_m).max(0.0);
            let fo = away.scale(strength / range * (-d / range).exp());
            f = f.plus(fo.scale(weight(p, e, fo)));
            if overlap > 0.0 {
                f = f.plus(away.scale(p.contact_stiffness_per_s2 * overlap));
            }
        };
        for o in obstacles {
            repel(o, p.obstacle_strength_m2ps2, p.obstacle_range_m);
        }
        if let (true, Some(v)) = (p.react_to_vehicle, vehicle) {
            repel(&v.body, p.vehicle_strength_m2ps2, p.vehicle_range_m);
        }
        f = f.plus(noise);
        let mut vel = ped.velocity.plus(f.scale(dt_s));
        let cap = p.max_speed_factor * ped.desired_speed_mps;
        if vel.norm() > cap {
            vel = vel.scale(cap / vel.norm());
        }
        ped.velocity = vel;
        ped.position = ped.position.plus(vel.scale(dt_s));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    pub(crate) fn params() -> SocialForceParams {
        SocialForceParams {
            relaxation_time_s: 0.5,
            pedestrian_strength_m2ps2: 2.1,
            pedestrian_range_m: 0.3,
            step_horizon_s: 2.0,
            obstacle_strength_m2ps2: 10.0,
            obstacle_range_m: 0.2,
            field_of_view_half_deg: 100.0,
            out_of_view_weight: 0.5,
            max_speed_factor: 1.3,
            noise_mps2: 0.05,
            react_to_vehicle: false,
            vehicle_strength_m2ps2: 20.0,
            vehicle_range_m: 0.5,
            gap_acceptance_s: 0.0,
            contact_stiffness_per_s2: 1500.0,
            radius_m: 0.3,
            height_m: 1.75,
            goal_tolerance_m: 0.3,
        }
    }

    fn ped(id: u32, from: Vec2, to: Vec2, speed: f64) -> Pedestrian {
        Pedestrian {
            id,
            position: from,
            velocity: Vec2::default(),
            goal: to,
            origin: from,
            desired_speed_mps: speed,
            start_time_s: 0.0,
            repeat: false,
            phase: Phase::Waiting,
            pause: None,
        }
    }

    #[test]
    fn crossing_flows_reach_their_goals_and_keep_clear() {
        // Two groups of four cross a 10 m street in opposite directions.
        let mut peds = Vec::new();
        for k in 0..4 {
            let y = -1.5 + k as f64;
            peds.push(ped(k, Vec2::new(-5.0, y), Vec2::new(5.0, y + 0.2), 1.3));
            peds.push(ped(10 + k, Vec2::new(5.0, y + 0.3), Vec2::new(-5.0, y), 1.2));
        }
        let p = params();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut min_gap = f64::INFINITY;
        let dt = 0.01;
        for k in 0..3000 {
            step(&mut peds, &[], None, &p, k as f64 * dt, dt, &mut rng);
            for a in 0..peds.len() {
                for b in a + 1..peds.len() {
                    min_gap = min_gap.min(peds[a].position.dist(peds[b].position));
                }
            }
        }
        for q in &peds {
            assert_eq!(q.phase, Phase::Arrived, "pedestrian {} at {:?}", q.id, q.position);
        }
        // Bodies (0.3 m radius) brush at most: less than 10 cm of overlap.
        assert!(min_gap > 0.5, "closest approach {min_gap} m");
    }

    #[test]
    fn walls_repel_and_without_others_the_walk_is_straight() {
        let p = SocialForceParams {
            noise_mps2: 0.0,
            ..params()
        };
        let wall = Repeller {
            pose: Pose2 {
                p: Vec2::new(0.0, 0.8),
                yaw: 0.0,
            },
            footprint: Footprint::Box {
                half_length_m: 5.0,
                half_width_m: 0.1,
            },
        };
        let mut peds = vec![ped(0, Vec2::new(-4.0, 0.0), Vec2::new(4.0, 0.0), 1.4)];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut max_y: f64 = 0.0;
        for k in 0..1000 {
            step(&mut peds, &[wall], None, &p, k as f64 * 0.01, 0.01, &mut rng);
            max_y = max_y.max(peds[0].position.y);
        }
        assert_eq!(peds[0].phase, Phase::Arrived);
        assert!(max_y <= 1e-9, "pushed away from the wall, never towards it: {max_y}");
        let mut alone = vec![ped(0, Vec2::new(-4.0, 0.0), Vec2::new(4.0, 0.0), 1.4)];
        for k in 0..300 {
            step(&mut alone, &[], None, &p, k as f64 * 0.01, 0.01, &mut rng);
        }
        assert!(alone[0].position.y.abs() < 1e-12);
        assert!(
            (alone[0].velocity.norm() - 1.4).abs() < 0.01,
            "reaches the desired speed"
        );
    }

    #[test]
    fn waits_until_its_start_time() {
        let mut peds = vec![ped(0, Vec2::new(0.0, 0.0), Vec2::new(4.0, 0.0), 1.4)];
        peds[0].start_time_s = 1.0;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for k in 0..99 {
            step(&mut peds, &[], None, &params(), k as f64 * 0.01, 0.01, &mut rng);
        }
        assert_eq!(peds[0].position, Vec2::new(0.0, 0.0));
        for k in 99..200 {
            step(&mut peds, &[], None, &params(), k as f64 * 0.01, 0.01, &mut rng);
        }
        assert!(peds[0].position.x > 0.3);
    }

    /// A car 4.5 m long driving along y = 0 at `speed` with its centre at `x`.
    fn car(x: f64, speed: f64) -> Vehicle {
        Vehicle {
            body: Repeller {
                pose: Pose2 {
                    p: Vec2::new(x, 0.0),
                    yaw: 0.0,
                },
                footprint: Footprint::Box {
                    half_length_m: 2.25,
                    half_width_m: 0.9,
                },
            },
            velocity: Vec2::new(speed, 0.0),
        }
    }

    /// Steps a kerb-side walker (crossing y = -2.5 → 5 at x = 0, due at t = 0)
    /// for one second beside `vehicle`; true if it stepped off.
    fn steps_off(gap_s: f64, vehicle: Vehicle) -> bool {
        let p = SocialForceParams {
            gap_acceptance_s: gap_s,
            noise_mps2: 0.0,
            ..params()
        };
        let mut peds = vec![ped(0, Vec2::new(0.0, -2.5), Vec2::new(0.0, 5.0), 1.5)];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for k in 0..100 {
            step(&mut peds, &[], Some(vehicle), &p, k as f64 * 0.01, 0.01, &mut rng);
        }
        peds[0].position.y > -2.4
    }

    #[test]
    fn with_gap_acceptance_a_walker_waits_for_the_car_beside_it_and_not_for_one_far_away() {
        // Off: it steps into the side of the passing car (the worst case).
        assert!(steps_off(0.0, car(0.0, 2.0)));
        // On: beside it, or about to arrive, it waits; the car keeps moving
        // in this test, so one second later it is still waiting.
        assert!(!steps_off(3.0, car(0.0, 2.0)), "car alongside");
        assert!(!steps_off(3.0, car(-6.0, 2.0)), "car arriving within the gap");
        assert!(!steps_off(3.0, car(0.0, 0.0)), "stopped across its path");
        // Far away, already past, or stopped short of its path: it goes.
        assert!(steps_off(3.0, car(-30.0, 2.0)), "car far away");
        assert!(steps_off(3.0, car(6.0, 2.0)), "car gone by");
        assert!(steps_off(3.0, car(-5.0, 0.0)), "car stopped short of its path");
    }

    #[test]
    fn a_pausing_pedestrian_stands_at_its_pause_point_then_walks_on() {
        let mut peds = vec![ped(0, Vec2::new(0.0, 0.0), Vec2::new(6.0, 0.0), 1.4)];
        peds[0].pause = Some(Pause {
            at: Vec2::new(3.0, 0.0),
            duration_s: 2.0,
            until_s: None,
        });
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut t = 0.0;
        while peds[0].phase != Phase::Paused && t < 10.0 {
            step(&mut peds, &[], None, &params(), t, 0.01, &mut rng);
            t += 0.01;
        }
        let stopped_at = peds[0].position;
        assert!(stopped_at.dist(Vec2::new(3.0, 0.0)) <= 0.3, "{stopped_at:?}");
        let paused_t = t;
        while t < paused_t + 1.9 {
            step(&mut peds, &[], None, &params(), t, 0.01, &mut rng);
            t += 0.01;
        }
        assert_eq!(peds[0].position, stopped_at, "it stands still for its pause");
        while t < paused_t + 8.0 {
            step(&mut peds, &[], None, &params(), t, 0.01, &mut rng);
            t += 0.01;
        }
        assert_eq!(peds[0].phase, Phase::Arrived);
        assert!(peds[0].position.dist(Vec2::new(6.0, 0.0)) <= 0.3);
    }
}
