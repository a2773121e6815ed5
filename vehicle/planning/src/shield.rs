//! Shared control: a safety shield between the remote operator and the
//! actuators. Each commanded (steering, acceleration) is rolled forward
//! over a short horizon with the kinematic bicycle (an acceleration held
//! for `hold_s`, by default the whole horizon, then the speed reached
//! kept; braking is held to a stop), against the
//! predictions of pedestrians and cyclists and the planner's own chance
//! constraint; when the rollout would violate it, the closest command that
//! does not is applied instead: the same steering with the least braking
//! that keeps clear, or, with none, the braking that keeps the most
//! clearance. A walker who stands close to the car's path is passed at a
//! walking pace (a constant-velocity prediction cannot see them step out).
//! Static obstacles (cones, barriers, parked cars) count over the stopping
//! time only, plus `static_lookahead_s`: a driver steers around them, so
//! the command is held no longer than it takes to stop before one.
//! On a clear road the operator's command passes unchanged.
//!
//! Design note: `vehicle/planning/README.md` ("Shield").
use crate::mpc::chance::{margin, normal, probit};
use crate::mpc::model::{ix, Bicycle, State};
use crate::mpc::EgoGeometry;
use crate::prediction::{Cov2, Prediction};
use tandem_common::geometry::Vec2;

/// `[remote.shield]` parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ShieldParams {
    /// How far each command is rolled forward, s.
    pub horizon_s: f64,
    /// The rollout's step (and the predictions'), s.
    pub dt_s: f64,
    /// Braking candidates are this far apart, m/s².
    pub brake_step_mps2: f64,
    /// A pedestrian or cyclist standing this close to the car (body disc
    /// centre to them) might step out: the car passes slowly, m.
    pub near_standing_m: f64,
    /// ... at most this fast, m/s (it can stop within a walker's first step).
    pub near_standing_speed_mps: f64,
    /// A static obstacle counts while the car could still stop before it:
    /// over the stopping time at the hardest braking plus this, s.
    pub static_lookahead_s: f64,
    /// A commanded acceleration is rolled out held this long, then the
    /// speed reached is kept, s (a braking command is held throughout).
    pub hold_s: f64,
    /// ε of each chance constraint (the planner's `planning.mpc.risk`;
    /// filled in, not in the file).
    #[serde(skip_deserializing, default)]
    pub risk: f64,
    /// Discs along the body (the planner's `planning.mpc.discs`; filled in).
    #[serde(skip_deserializing, default)]
    pub discs: usize,
    /// The hardest braking applied, m/s², positive (`core.limits.max_decel_mps2`; filled in).
    #[serde(skip_deserializing, default)]
    pub max_decel_mps2: f64,
    /// The hardest acceleration applied, m/s² (`core.limits.max_accel_mps2`; filled in).
    #[serde(skip_deserializing, default)]
    pub max_accel_mps2: f64,
    /// How fast the road wheels follow a steering command, rad/s
    /// (`sim.ego.actuators.max_steering_rate_radps`; filled in).
    #[serde(skip_deserializing, default)]
    pub steering_rate_radps: f64,
}

/// A remote command: road-wheel angle (rad) and acceleration (m/s²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Road-wheel angle, rad, positive left.
    pub steering_rad: f64,
    /// Acceleration, m/s²; negative brakes.
    pub accel_mps2: f64,
}

/// What the shield did with one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// The command to apply.
    pub command: Command,
    /// It differs from the operator's.
    pub intervened: bool,
    /// The operator's command would have met this object this far ahead, s.
    pub conflict: Option<(u32, f64)>,
}

/// What the rollouts of one filtered command run against: the time and
/// state now, the predictions (from `t0_s`), and what holds for every
/// candidate.
struct Situation<'a> {
    t_s: f64,
    x0: State,
    obstacles: &'a [Prediction],
    t0_s: f64,
    /// Static obstacles count over this much of the rollout, s.
    static_s: f64,
    /// Each obstacle's present clearance where a static one is already
    /// inside its margin (else 0), m.
    present: Vec<f64>,
}

/// The shield.
#[derive(Debug, Clone)]
pub struct Shield {
    params: ShieldParams,
    model: Bicycle,
    disc_offsets_m: Vec<f64>,
    disc_radius_m: f64,
    /// The body rectangle in the rear-axle frame: rear and front ends
    /// along the heading, half width, m.
    body: (f64, f64, f64),
    kappa: f64,
}

impl Shield {
    /// A shield for a car of geometry `ego`.
    pub fn new(params: ShieldParams, ego: EgoGeometry) -> Self {
        let (disc_offsets_m, disc_radius_m) = ego.discs(params.discs);
        Self {
            params,
            model: Bicycle {
                wheelbase_m: ego.wheelbase_m,
            },
            disc_offsets_m,
            disc_radius_m,
            body: (
                -ego.rear_overhang_m,
                ego.length_m - ego.rear_overhang_m,
                0.5 * ego.width_m,
            ),
            kappa: probit(1.0 - params.risk),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &ShieldParams {
        &self.params
    }

    /// Steps the predictions must have: the horizon in steps of `dt_s`.
    pub fn steps(&self) -> usize {
        (self.params.horizon_s / self.params.dt_s).ceil() as usize
    }

    /// The command to apply at `t_s` from state `x0` when the operator asks
    /// for `wanted`; `predictions` start at `t0_s` in steps of `dt_s`
    /// (the dynamic ones over the horizon, the static ones over the
    /// stopping time plus `static_lookahead_s`).
    pub fn filter(&self, t_s: f64, x0: &State, wanted: Command, predictions: &[Prediction], t0_s: f64) -> Verdict {
        let now = self.situation(t_s, x0, predictions, t0_s);
        let Some(conflict) = self.first_conflict(&now, wanted) else {
            return Verdict {
                command: wanted,
                intervened: false,
                conflict: None,
            };
        };
        // Candidates on a ladder from the hardest braking up to the
        // operator's own (never faster than asked): the safe one closest to
        // the operator's; with none safe, the one that keeps the most
        // clearance (a walker setting off just beside the car is cleared by
        // going on, not by stopping in their way).
        let p = self.params;
        let top = wanted.accel_mps2.max(-p.max_decel_mps2);
        let n = ((top + p.max_decel_mps2) / p.brake_step_mps2).ceil() as usize;
        let mut best: Option<(f64, f64)> = None;
        for k in 0..=n {
            let a = (-p.max_decel_mps2 + k as f64 * p.brake_step_mps2).min(top);
            let c = Command {
                accel_mps2: a,
                ..wanted
            };
            let clear = self.clearance(&now, c).min(0.0);
            let better = best.is_none_or(|(b_a, b_clear)| {
                clear > b_clear + 1e-9
                    || (clear >= b_clear - 1e-9
                        && (a - wanted.accel_mps2).abs() < (b_a - wanted.accel_mps2).abs() - 1e-9)
            });
            if better {
                best = Some((a, clear));
            }
        }
        let accel = best.map_or(-p.max_decel_mps2, |(a, _)| a);
        Verdict {
            command: Command {
                accel_mps2: accel,
                ..wanted
            },
            intervened: true,
            conflict: Some(conflict),
        }
    }

    /// The least clearance over the horizon of `cmd`, held, to the
    /// obstacles' chance-constraint margins (negative: violated), m.
    fn clearance(&self, now: &Situation, cmd: Command) -> f64 {
        let mut worst = f64::INFINITY;
        self.rollout(now, cmd, |_, _, c| {
            worst = worst.min(c);
            false
        });
        worst
    }

    /// The first step at which `cmd`, held, brings an ego disc inside an
    /// obstacle's chance-constraint margin: (object id, time ahead s).
    fn first_conflict(&self, now: &Situation, cmd: Command) -> Option<(u32, f64)> {
        let mut hit = None;
        self.rollout(now, cmd, |id, ahead_s, clear| {
            if clear < 0.0 {
                hit = Some((id, ahead_s));
            }
            hit.is_some()
        });
        hit
    }

    /// What every candidate of one [`Shield::filter`] call is rolled out
    /// against.
    fn situation<'a>(&self, t_s: f64, x0: &State, obstacles: &'a [Prediction], t0_s: f64) -> Situation<'a> {
        let p = self.params;
        // A static obstacle already inside its margin (perceived boxes
        // overlap, or a tight pass) counts only if the car closes on it:
        // braking beside it helps nothing.
        let present = obstacles
            .iter()
            .map(|o| match (o.dynamic, o.mean.first(), o.cov.first()) {
                (false, Some(&mu), Some(cov)) => self.body_clearance(x0, mu, cov, o.radius_m).min(0.0),
                _ => 0.0,
            })
            .collect();
        Situation {
            t_s,
            x0: *x0,
            obstacles,
            t0_s,
            // From the speed now, so every candidate is held to the same stretch.
            static_s: x0[ix::V].max(0.0) / p.max_decel_mps2.max(1e-9) + p.static_lookahead_s,
            present,
        }
    }

    /// Rolls `cmd` forward from `now` (an acceleration held for `hold_s`,
    /// then the speed kept) and calls `each(object, time ahead,
    /// clearance)` for every ego disc (the body, for a static obstacle) and
    /// obstacle at every step, until it returns true.
    fn rollout(&self, now: &Situation, cmd: Command, mut each: impl FnMut(u32, f64, f64) -> bool) {
        if now.obstacles.is_empty() {
            return;
        }
        let p = self.params;
        let mut x = now.x0;
        let cruise = Command {
            accel_mps2: cmd.accel_mps2.min(0.0),
            ..cmd
        };
        for k in 1..=self.steps() {
            let held = if k as f64 * p.dt_s <= p.hold_s + 1e-9 {
                cmd
            } else {
                cruise
            };
            x = self.advance(&x, held);
            let t = now.t_s + k as f64 * p.dt_s;
            for (o, present) in now.obstacles.iter().zip(&now.present) {
                if !o.dynamic {
                    if k as f64 * p.dt_s > now.static_s + 1e-9 {
                        continue;
                    }
                    let (Some(&mu), Some(cov)) = (o.mean.first(), o.cov.first()) else {
                        continue;
                    };
                    if each(
                        o.id,
                        k as f64 * p.dt_s,
                        self.body_clearance(&x, mu, cov, o.radius_m) - present,
                    ) {
                        return;
                    }
                    continue;
                }
                // Past its last step an obstacle is not checked (a set-off
                // hypothesis ends; real predictions cover the horizon).
                let i = ((t - now.t0_s) / p.dt_s).round().max(0.0) as usize;
                let (Some(&mu), Some(&grown)) = (o.mean.get(i), o.cov.get(i)) else {
                    continue;
                };
                // A walker standing still is held to the slow pass below, not
                // to an intent spread that would grow over the lane.
                let standing = o.mean.len() > 1 && o.mean[o.mean.len() - 1].dist(o.mean[0]) < 0.5;
                let cov = if standing { o.cov[0] } else { grown };
                for off in &self.disc_offsets_m {
                    let mut clear = self.disc_clearance(&x, *off, mu, &cov, o.radius_m);
                    // Passing a walker who stands (and might step out): slowly.
                    if standing && self.disc_centre(&x, *off).dist(mu) < p.near_standing_m {
                        clear = clear.min(p.near_standing_speed_mps - x[ix::V]);
                    }
                    if each(o.id, k as f64 * p.dt_s, clear) {
                        return;
                    }
                }
            }
        }
    }

    /// The centre of the body disc `off_m` ahead of the rear axle at `x`.
    fn disc_centre(&self, x: &State, off_m: f64) -> Vec2 {
        Vec2::new(x[ix::X] + off_m * x[ix::PSI].cos(), x[ix::Y] + off_m * x[ix::PSI].sin())
    }

    /// Clearance of that disc to an obstacle disc at `mu` (covariance
    /// `cov`, radius `radius_m`) beyond the chance constraint's margin, m.
    fn disc_clearance(&self, x: &State, off_m: f64, mu: Vec2, cov: &Cov2, radius_m: f64) -> f64 {
        let c = self.disc_centre(x, off_m);
        let a = normal(mu, c, Vec2::new(1.0, 0.0));
        a.dot(c.minus(mu)) - margin(a, cov, self.disc_radius_m + radius_m, self.kappa)
    }

    /// Clearance of the body rectangle at `x` to an obstacle disc at `mu`
    /// beyond the chance constraint's margin (negative: inside it), m. The
    /// exact body, not the discs that over-cover it: a construction zone is
    /// passed closer than the discs allow.
    fn body_clearance(&self, x: &State, mu: Vec2, cov: &Cov2, radius_m: f64) -> f64 {
        let (rear, front, half) = self.body;
        let (h, n) = (
            Vec2::new(x[ix::PSI].cos(), x[ix::PSI].sin()),
            Vec2::new(-x[ix::PSI].sin(), x[ix::PSI].cos()),
        );
        let d = mu.minus(Vec2::new(x[ix::X], x[ix::Y]));
        let (u, v) = (d.dot(h), d.dot(n));
        let (qu, qv) = (u.clamp(rear, front), v.clamp(-half, half));
        let q = Vec2::new(x[ix::X], x[ix::Y]).plus(h.scale(qu)).plus(n.scale(qv));
        let outside = mu.dist(q);
        if outside > 1e-9 {
            outside - margin(normal(mu, q, h), cov, radius_m, self.kappa)
        } else {
            // Inside the body: minus the depth to its nearest side.
            let depth = (u - rear).min(front - u).min(half - v.abs());
            -depth - margin(h, cov, radius_m, self.kappa)
        }
    }

    /// One step holding `cmd`: the wheels turn towards its angle at the
    /// steering rate, the speed never goes below zero.
    fn advance(&self, x: &State, cmd: Command) -> State {
        let p = self.params;
        let rate = ((cmd.steering_rad - x[ix::DELTA]) / p.dt_s).clamp(-p.steering_rate_radps, p.steering_rate_radps);
        // Braking ends at a standstill, not in reverse.
        let v = x[ix::V];
        let accel = if v + cmd.accel_mps2 * p.dt_s < 0.0 {
            -v / p.dt_s
        } else {
            cmd.accel_mps2
        };
        self.model.step(x, &[accel, rate], p.dt_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prediction::Cov2;

    fn shield() -> Shield {
        Shield::new(
            ShieldParams {
                horizon_s: 2.5,
                dt_s: 0.1,
                risk: 0.05,
                discs: 3,
                brake_step_mps2: 1.0,
                near_standing_m: 4.0,
                near_standing_speed_mps: 1.5,
                static_lookahead_s: 1.0,
                hold_s: 1.0,
                max_decel_mps2: 6.0,
                max_accel_mps2: 2.0,
                steering_rate_radps: 0.6,
            },
            EgoGeometry {
                wheelbase_m: 2.7,
                length_m: 4.6,
                width_m: 1.8,
                rear_overhang_m: 1.0,
            },
        )
    }

    /// A pedestrian at `(x, y)` walking at `(vx, vy)`, predicted from t = 0.
    fn walker(id: u32, x: f64, y: f64, vx: f64, vy: f64, dynamic: bool) -> Prediction {
        let steps = 40;
        Prediction {
            id,
            radius_m: 0.3,
            dynamic,
            mean: (0..=steps)
                .map(|k| Vec2::new(x + vx * 0.1 * k as f64, y + vy * 0.1 * k as f64))
                .collect(),
            cov: (0..=steps).map(|_| Cov2::isotropic(0.1)).collect(),
        }
    }

    fn at(v: f64) -> State {
        [0.0, 0.0, 0.0, v, 0.0, 0.0]
    }

    const GO: Command = Command {
        steering_rad: 0.0,
        accel_mps2: 1.0,
    };

    #[test]
    fn a_clear_road_changes_nothing() {
        let s = shield();
        let beside = walker(1, 10.0, 4.0, 0.0, 0.0, true);
        let v = s.filter(0.0, &at(4.0), GO, &[beside], 0.0);
        assert_eq!((v.command, v.intervened), (GO, false));
        assert_eq!(s.filter(0.0, &at(4.0), GO, &[], 0.0).command, GO);
    }

    #[test]
    fn a_pedestrian_crossing_ahead_is_braked_for_with_the_least_braking_that_keeps_clear() {
        let s = shield();
        // 9 m ahead, 2.5 m to the right, walking left at 1.2 m/s: in the
        // car's path in about 2 s.
        let crossing = walker(7, 9.0, -2.5, 0.0, 1.2, true);
        let v = s.filter(0.0, &at(4.0), GO, std::slice::from_ref(&crossing), 0.0);
        assert!(v.intervened);
        assert_eq!(v.conflict.map(|c| c.0), Some(7));
        assert!(v.command.accel_mps2 < 0.0, "{v:?}");
        assert_eq!(v.command.steering_rad, 0.0, "steering is the operator's");
        // The braking chosen keeps clear; one step less would not.
        let less = Command {
            accel_mps2: v.command.accel_mps2 + 1.0,
            ..GO
        };
        let now = s.situation(0.0, &at(4.0), std::slice::from_ref(&crossing), 0.0);
        assert!(s.first_conflict(&now, v.command).is_none());
        if less.accel_mps2 <= 0.0 {
            assert!(s.first_conflict(&now, less).is_some());
        }
    }

    /// A barrier is braked for once the car could only just stop before it,
    /// not from afar; one beside the path, passed by steering away, passed
    /// close alongside, or already within its margin and not closed on,
    /// changes nothing.
    #[test]
    fn a_static_obstacle_ahead_is_braked_for_within_the_stopping_distance_only() {
        let s = shield();
        // The body ends 3.6 m ahead of the axle; the barrier's disc is
        // 0.3 m, its margin 0.16 m more.
        let barrier = |x: f64, y: f64| walker(2, x, y, 0.0, 0.0, false);
        // 4 m/s: stopping takes 0.67 s, the lookahead 1.67 s (~6.7 m).
        assert!(
            !s.filter(0.0, &at(4.0), GO, &[barrier(20.0, 0.0)], 0.0).intervened,
            "far off"
        );
        let v = s.filter(0.0, &at(4.0), GO, &[barrier(7.0, 0.0)], 0.0);
        assert!(v.intervened && v.command.accel_mps2 < 0.0, "{v:?}");
        assert_eq!(v.conflict.map(|c| c.0), Some(2));
        let braked = v.command;
        let ahead = [barrier(7.0, 0.0)];
        assert!(s
            .first_conflict(&s.situation(0.0, &at(4.0), &ahead, 0.0), braked)
            .is_none());
        // Beside the path, 2.5 m left of the car's centre line.
        assert!(!s.filter(0.0, &at(4.0), GO, &[barrier(7.0, 2.5)], 0.0).intervened);
        // Steering hard left misses one ahead on the right.
        let left = Command {
            steering_rad: 0.4,
            ..GO
        };
        assert!(!s.filter(0.0, &at(4.0), left, &[barrier(8.0, -1.0)], 0.0).intervened);
        assert!(s.filter(0.0, &at(4.0), GO, &[barrier(8.0, -1.0)], 0.0).intervened);
        // A close pass, 0.6 m from the body side to the barrier's centre
        // (a disc abreast of it would be inside its margin, the body is
        // not): straight on is left alone; turning into it is not.
        let alongside = barrier(4.5, -1.5);
        assert!(s.disc_clearance(&at(2.0), 4.5, alongside.mean[0], &alongside.cov[0], 0.3) < 0.0);
        assert!(
            !s.filter(0.0, &at(2.0), GO, std::slice::from_ref(&alongside), 0.0)
                .intervened
        );
        let right = Command {
            steering_rad: -0.3,
            ..GO
        };
        assert!(s.filter(0.0, &at(2.0), right, &[alongside], 0.0).intervened);
        // Already inside the margin (0.3 m from the side): only closing on
        // it counts, and going straight past does not.
        let tight = barrier(1.3, -1.2);
        assert!(s.body_clearance(&at(2.0), tight.mean[0], &tight.cov[0], 0.3) < 0.0);
        assert!(!s.filter(0.0, &at(2.0), GO, &[tight], 0.0).intervened);
    }

    /// With a short `hold_s` (1 s here) an acceleration is judged held that
    /// long and then as the speed it reached: beside a walker who stands at
    /// the kerb the car starting from rest creeps on at a walking pace, and
    /// never passes them faster than `near_standing_speed_mps`. Held for the
    /// whole horizon (the shipped default) the same command is refused at
    /// rest and the car waits.
    #[test]
    fn with_a_short_hold_a_standing_walker_beside_the_path_is_passed_slowly_with_a_full_hold_waited_for() {
        let s = shield();
        let kerb = walker(4, 6.0, -2.6, 0.0, 0.0, true);
        let go = Command {
            steering_rad: 0.0,
            accel_mps2: 1.5,
        };
        let mut x = at(0.0);
        let (mut fastest_near, mut t) = (0.0f64, 0.0);
        while x[ix::X] < 12.0 && t < 20.0 {
            // The walker's prediction is made afresh at every command.
            let v = s.filter(0.0, &x, go, std::slice::from_ref(&kerb), 0.0);
            for _ in 0..5 {
                x = s.advance(&x, v.command);
                t += 0.1;
            }
            let near = s
                .disc_offsets_m
                .iter()
                .any(|off| s.disc_centre(&x, *off).dist(kerb.mean[0]) < 4.0);
            if near {
                fastest_near = fastest_near.max(x[ix::V]);
            }
        }
        assert!(
            x[ix::X] >= 12.0,
            "passed the walker: at x = {:.1} m after {t:.1} s",
            x[ix::X]
        );
        assert!(fastest_near > 0.5, "moved on beside them: {fastest_near:.2} m/s");
        assert!(fastest_near <= 1.5 + 0.1, "slowly: {fastest_near:.2} m/s");
        // Held for the whole horizon, the same command is refused at rest:
        // 1.5 m/s² for 7 s would pass them far too fast.
        let hold_all = Shield::new(
            ShieldParams {
                hold_s: 7.0,
                ..*s.params()
            },
            EgoGeometry {
                wheelbase_m: 2.7,
                length_m: 4.6,
                width_m: 1.8,
                rear_overhang_m: 1.0,
            },
        );
        let v = hold_all.filter(0.0, &at(0.0), go, &[kerb], 0.0);
        assert!(v.intervened && v.command.accel_mps2 <= 0.0, "{v:?}");
    }

    #[test]
    fn nothing_safe_means_full_braking() {
        let s = shield();
        // Walking into the car's front now: no braking avoids it.
        let close = walker(3, 3.0, -0.9, 0.0, 1.0, true);
        let v = s.filter(0.0, &at(4.0), GO, &[close], 0.0);
        assert_eq!(v.command.accel_mps2, -6.0);
    }

    #[test]
    fn the_rollout_stops_at_a_standstill() {
        let s = shield();
        let x = s.advance(
            &at(0.2),
            Command {
                steering_rad: 0.0,
                accel_mps2: -6.0,
            },
        );
        assert_eq!(x[ix::V], 0.0);
        assert!(x[ix::X] >= 0.0);
    }
}
