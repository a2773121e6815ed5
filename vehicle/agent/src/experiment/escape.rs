//! Hindsight avoidability of a contact, for the collision classification.
//!
//! The simulated pedestrians do not react to the vehicle, so an object's
//! true path after it sets off (its last start from standstill before the
//! contact: stepping off the kerb, or walking on after a pause) does not
//! depend on what the ego does. Knowing that path, could the ego have stayed
//! clear from the set-off on, after a reaction time, by braking to a stop,
//! holding its speed or speeding up to the planner's top speed, straight
//! along its heading then (the lane, on the straight crossing roads)? If
//! none of the three stays clear, the object walked into a car that no
//! planner could have moved out of its way along the lane: the contact was
//! unavoidable once it set off. Every other object's true path
//! counts too: stopping short of one walker in another's path is no escape.
//! Swerving is not tried, so
//! "unavoidable" here is along the lane only.
//!
//! Evaluation code: it reads the simulator's ground truth on purpose.
use crate::sim::collision::{distance, Footprint};
use tandem_common::geometry::{Pose2, Vec2};

/// Below this speed an object stands, m/s.
pub const STANDING_MPS: f64 = 0.1;

/// The ego's limits for the counterfactual manoeuvres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EscapeParams {
    /// Time between the set-off and the manoeuvre, s (a replan period plus
    /// the compute delay).
    pub reaction_s: f64,
    /// Braking deceleration, m/s².
    pub brake_decel_mps2: f64,
    /// Acceleration, m/s².
    pub accel_mps2: f64,
    /// Top speed, m/s.
    pub max_speed_mps: f64,
    /// Body length, m.
    pub length_m: f64,
    /// Body width, m.
    pub width_m: f64,
    /// Rear axle to rear bumper, m.
    pub rear_overhang_m: f64,
}

/// The first counterfactual manoeuvre that stays clear, or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Escape {
    /// Braking to a stop.
    Brake,
    /// Holding the speed.
    Hold,
    /// Speeding up to the top speed.
    SpeedUp,
    /// None: unavoidable along the lane once the object set off.
    None,
    /// Not classified (the object's track is missing).
    Unknown,
}

impl Escape {
    /// Name in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Brake => "brake",
            Self::Hold => "hold",
            Self::SpeedUp => "speed-up",
            Self::None => "none",
            Self::Unknown => "unknown",
        }
    }
}

/// One sample of a pose history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// Simulated time, s.
    pub t_s: f64,
    /// Pose (the ego's: rear axle).
    pub pose: Pose2,
    /// Speed, m/s.
    pub speed_mps: f64,
}

/// When the object last set off before `contact_t_s`: the first sample of
/// its last stretch above [`STANDING_MPS`] (the history's start if it never
/// stood).
pub fn set_off_time(track: &[PoseSample], contact_t_s: f64) -> f64 {
    let mut start = track.first().map(|s| s.t_s).unwrap_or(contact_t_s);
    for w in track.windows(2) {
        if w[1].t_s > contact_t_s {
            break;
        }
        if w[0].speed_mps <= STANDING_MPS && w[1].speed_mps > STANDING_MPS {
            start = w[1].t_s;
        }
    }
    start
}

/// Distance travelled along the heading `t` seconds after the set-off by
/// a manoeuvre from speed `v0`.
fn travelled(m: Escape, v0: f64, t: f64, p: &EscapeParams) -> f64 {
    let r = p.reaction_s.min(t);
    let after = t - r;
    let d0 = v0 * r;
    match m {
        Escape::Hold | Escape::None | Escape::Unknown => d0 + v0 * after,
        Escape::Brake => {
            let stop = v0 / p.brake_decel_mps2.max(1e-9);
            let tb = after.min(stop);
            d0 + v0 * tb - 0.5 * p.brake_decel_mps2 * tb * tb
        }
        Escape::SpeedUp => {
            let top = p.max_speed_mps.max(v0);
            let ta = ((top - v0) / p.accel_mps2.max(1e-9)).min(after);
            d0 + v0 * ta + 0.5 * p.accel_mps2 * ta * ta + top * (after - ta)
        }
    }
}

/// Which manoeuvre from the ego's state at the contact object's set-off
/// keeps the ego body clear of every object's true track (`others` as
/// well: stopping short of one walker in another's path is no escape),
/// from the set-off to the tracks' end, trying braking, holding and
/// speeding up in that order.
pub fn escape(
    ego: &[PoseSample],
    object: &[PoseSample],
    others: &[(&Footprint, &[PoseSample])],
    footprint: &Footprint,
    contact_t_s: f64,
    p: &EscapeParams,
) -> Escape {
    let t0 = set_off_time(object, contact_t_s);
    let Some(e0) = ego.iter().find(|s| s.t_s >= t0 - 1e-9) else {
        return Escape::Unknown;
    };
    let h = Vec2::new(e0.pose.yaw.cos(), e0.pose.yaw.sin());
    let body = Footprint::Box {
        half_length_m: p.length_m / 2.0,
        half_width_m: p.width_m / 2.0,
    };
    let centre_offset = p.length_m / 2.0 - p.rear_overhang_m;
    let clear_of = |m: Escape, fp: &Footprint, track: &[PoseSample]| {
        track.iter().filter(|o| o.t_s >= t0).all(|o| {
            let d = travelled(m, e0.speed_mps, o.t_s - t0, p) + centre_offset;
            let pose = Pose2 {
                p: e0.pose.p.plus(h.scale(d)),
                yaw: e0.pose.yaw,
            };
            distance(pose, &body, o.pose, fp) > 0.0
        })
    };
    [Escape::Brake, Escape::Hold, Escape::SpeedUp]
        .into_iter()
        .find(|&m| clear_of(m, footprint, object) && others.iter().all(|(fp, t)| clear_of(m, fp, t)))
        .unwrap_or(Escape::None)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> EscapeParams {
        EscapeParams {
            reaction_s: 0.2,
            brake_decel_mps2: 4.0,
            accel_mps2: 2.0,
            max_speed_mps: 3.0,
            length_m: 4.5,
            width_m: 1.8,
            rear_overhang_m: 1.0,
        }
    }

    /// Ego along +x from x = 0 at `v` m/s, sampled every 10 ms for 10 s.
    fn ego(v: f64) -> Vec<PoseSample> {
        (0..1000)
            .map(|k| {
                let t = k as f64 * 0.01;
                PoseSample {
                    t_s: t,
                    pose: Pose2 {
                        p: Vec2::new(v * t, 0.0),
                        yaw: 0.0,
                    },
                    speed_mps: v,
                }
            })
            .collect()
    }

    /// A walker at x = `x` crossing from y = 4 towards −y at 1.5 m/s from `start_s`.
    fn walker(x: f64, start_s: f64) -> Vec<PoseSample> {
        (0..1000)
            .map(|k| {
                let t = k as f64 * 0.01;
                let walking = t >= start_s;
                PoseSample {
                    t_s: t,
                    pose: Pose2 {
                        p: Vec2::new(x, 4.0 - 1.5 * (t - start_s).max(0.0)),
                        yaw: 0.0,
                    },
                    speed_mps: if walking { 1.5 } else { 0.0 },
                }
            })
            .collect()
    }

    const DISC: Footprint = Footprint::Disc { radius_m: 0.3 };

    #[test]
    fn the_set_off_is_the_last_start_from_standstill() {
        let w = walker(10.0, 3.0);
        assert!((set_off_time(&w, 5.0) - 3.0).abs() < 0.011);
        // Walking from the start: the history's start.
        assert_eq!(set_off_time(&walker(10.0, 0.0), 5.0), 0.0);
    }

    #[test]
    fn a_walker_setting_off_far_ahead_is_escaped_by_braking() {
        // Ego at 2 m/s; walker 20 m ahead sets off at 1 s: plenty of room.
        let e = escape(&ego(2.0), &walker(20.0, 1.0), &[], &DISC, 9.0, &params());
        assert_eq!(e, Escape::Brake);
    }

    #[test]
    fn stopping_short_of_one_walker_in_anothers_path_is_no_escape() {
        // Braking escapes the walker 20 m ahead (set off at 1 s: the car
        // stops with its front at 6.4 m), but a second walker crosses at
        // x = 6.2 m from 3.5 s, into the stopped car; holding 2 m/s clears
        // both.
        let ahead = walker(20.0, 1.0);
        let second = walker(6.2, 3.5);
        assert_eq!(escape(&ego(2.0), &ahead, &[], &DISC, 9.0, &params()), Escape::Brake);
        let e = escape(&ego(2.0), &ahead, &[(&DISC, &second)], &DISC, 9.0, &params());
        assert_eq!(e, Escape::Hold);
    }

    #[test]
    fn a_walker_stepping_out_beside_the_car_is_unavoidable() {
        // At 3 s the ego's rear axle is at 6 m (body 5 .. 9.5 m); a walker
        // at x = 10.2 m, 4 m to the side, reaches the body at ~4.9 s.
        // Braking stops the front at 10.4 m, over their line; holding 2 m/s
        // leaves the rear bumper at 8.7 m; speeding up (2 m/s², 3 m/s) at
        // 10.15 m, short of their line.
        let e = escape(&ego(2.0), &walker(10.2, 3.0), &[], &DISC, 5.5, &params());
        assert_eq!(e, Escape::None);
    }

    #[test]
    fn speeding_up_clears_a_walker_a_quicker_car_can_outrun() {
        // The same walker, with a car that accelerates at 3 m/s² to 5 m/s:
        // its rear bumper is at 12.25 m when they reach the body's side.
        let p = EscapeParams {
            accel_mps2: 3.0,
            max_speed_mps: 5.0,
            ..params()
        };
        let e = escape(&ego(2.0), &walker(10.2, 3.0), &[], &DISC, 5.5, &p);
        assert_eq!(e, Escape::SpeedUp);
    }
}
