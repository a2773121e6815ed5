//! Constant-velocity predictions of the dynamic obstacles with Gaussian
//! position uncertainty growing over the horizon.
//!
//! The covariance at step k is Σ_k = Σ_0 + (k·dt)²·(σ_v²·I + Σ_tv): σ_v
//! (`velocity_sigma_mps`) is the spread of a constant but unknown velocity
//! (a walker's intent), Σ_tv the velocity covariance of the object's track.
//! Σ_0 is the track's position covariance, or σ_p² I
//! (`position_sigma_m`) for an object without one (the simulator's ground
//! truth). Static obstacles keep Σ_0.
//!
//! Why not the tracker's own model run ahead (`Track::predict`): its
//! process noise is sized for following a walker from frame to frame, and
//! as a forecast it spreads far too wide for a 7 s horizon (white
//! acceleration of 1 m/s² gives σ ≈ 4.6 m at 4 s). The track's posterior
//! at the planning time is what is used; the position–velocity correlation
//! is dropped.
use tandem_common::geometry::Vec2;
use tandem_types::{Footprint, Object, ObjectClass, Uncertainty};

/// A 2×2 symmetric covariance, m².
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cov2 {
    /// Var(x).
    pub xx: f64,
    /// Cov(x, y).
    pub xy: f64,
    /// Var(y).
    pub yy: f64,
}

impl Cov2 {
    /// From (xx, xy, yy).
    pub fn of(c: [f64; 3]) -> Self {
        Self {
            xx: c[0],
            xy: c[1],
            yy: c[2],
        }
    }

    /// The sum of two covariances (of independent errors).
    pub fn plus(self, o: Self) -> Self {
        Self {
            xx: self.xx + o.xx,
            xy: self.xy + o.xy,
            yy: self.yy + o.yy,
        }
    }

    /// This covariance times `k`.
    pub fn scale(self, k: f64) -> Self {
        Self {
            xx: k * self.xx,
            xy: k * self.xy,
            yy: k * self.yy,
        }
    }

    /// Isotropic covariance with standard deviation `sigma_m`.
    pub fn isotropic(sigma_m: f64) -> Self {
        Self {
            xx: sigma_m * sigma_m,
            xy: 0.0,
            yy: sigma_m * sigma_m,
        }
    }

    /// aᵀ Σ a.
    pub fn quad(&self, a: Vec2) -> f64 {
        a.x * a.x * self.xx + 2.0 * a.x * a.y * self.xy + a.y * a.y * self.yy
    }
}

/// One obstacle's predicted motion over the horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Object id (the simulator's, or the tracker's).
    pub id: u32,
    /// Radius of the disc that bounds the obstacle, metres.
    pub radius_m: f64,
    /// True for pedestrians and cyclists (guidance treats them as tubes).
    pub dynamic: bool,
    /// Mean position at steps k = 0..=N (k = 0: the planning time).
    pub mean: Vec<Vec2>,
    /// Position covariance at the same steps.
    pub cov: Vec<Cov2>,
}

/// Parameters of the predictor (`[planning.prediction]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PredictionParams {
    /// Position standard deviation at k = 0, metres.
    pub position_sigma_m: f64,
    /// Velocity standard deviation per axis, m/s.
    pub velocity_sigma_mps: f64,
    /// An object of unknown class (a tracked cluster no detection
    /// explained) moving at least this fast is predicted as a moving actor,
    /// m/s; slower, as a static obstacle.
    pub unknown_moving_speed_mps: f64,
}

/// The state an actor is predicted from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActorState {
    /// Object id.
    pub id: u32,
    /// Position, metres.
    pub position: Vec2,
    /// Velocity over ground, m/s.
    pub velocity: Vec2,
    /// Bounding radius, metres.
    pub radius_m: f64,
    /// Moving actor (pedestrian, cyclist) rather than a static obstacle.
    pub dynamic: bool,
    /// The track's uncertainty, if the object is tracked.
    pub uncertainty: Option<Uncertainty>,
}

impl ActorState {
    /// Moves the actor `dt_s` ahead at its velocity; its position
    /// covariance grows by dt²·Σ_tv.
    pub fn advance(&mut self, dt_s: f64) {
        self.position = self.position.plus(self.velocity.scale(dt_s));
        if let Some(u) = &mut self.uncertainty {
            let grown = Cov2::of(u.position_cov).plus(Cov2::of(u.velocity_cov).scale(dt_s * dt_s));
            u.position_cov = [grown.xx, grown.xy, grown.yy];
        }
    }
}

/// Discs the planners see for each object: one per pedestrian or cyclist
/// (or moving object of unknown class, see [`PredictionParams`]), a row
/// along each box obstacle. Ids of the extra discs of a box are
/// `id · 1000 + i`.
pub fn actors_from_objects(objects: &[Object], p: &PredictionParams) -> Vec<ActorState> {
    let mut out = Vec::with_capacity(objects.len());
    for o in objects {
        let moving_unknown = o.class == ObjectClass::Unknown && o.velocity.norm() >= p.unknown_moving_speed_mps;
        let dynamic = o.class.is_dynamic() || moving_unknown;
        match o.footprint {
            Footprint::Disc { radius_m } => out.push(ActorState {
                id: o.id,
                position: o.pose.p,
                velocity: o.velocity,
                radius_m,
                dynamic,
                uncertainty: o.uncertainty,
            }),
            Footprint::Box {
                half_length_m,
                half_width_m,
            } if dynamic => out.push(ActorState {
                id: o.id,
                position: o.pose.p,
                velocity: o.velocity,
                radius_m: half_length_m.hypot(half_width_m),
                dynamic,
                uncertainty: o.uncertainty,
            }),
            Footprint::Box {
                half_length_m,
                half_width_m,
            } => {
                let n = ((half_length_m / half_width_m.max(0.1)).ceil() as usize).clamp(1, 12);
                let seg = 2.0 * half_length_m / n as f64;
                let r = (0.5 * seg).hypot(half_width_m);
                let h = Vec2::new(o.pose.yaw.cos(), o.pose.yaw.sin());
                for i in 0..n {
                    let along = -half_length_m + (i as f64 + 0.5) * seg;
                    out.push(ActorState {
                        id: if n == 1 { o.id } else { o.id * 1000 + i as u32 },
                        position: o.pose.p.plus(h.scale(along)),
                        velocity: Vec2::new(0.0, 0.0),
                        radius_m: r,
                        dynamic: false,
                        uncertainty: o.uncertainty,
                    });
                }
            }
        }
    }
    out
}

/// Constant-velocity prediction of `actors` over `n_steps` steps of `dt_s`.
pub fn predict(actors: &[ActorState], n_steps: usize, dt_s: f64, p: &PredictionParams) -> Vec<Prediction> {
    actors
        .iter()
        .map(|a| {
            let v = if a.dynamic { a.velocity } else { Vec2::new(0.0, 0.0) };
            let mean = (0..=n_steps)
                .map(|k| a.position.plus(v.scale(k as f64 * dt_s)))
                .collect();
            let (now, track_velocity) = match a.uncertainty {
                Some(u) => (Cov2::of(u.position_cov), Cov2::of(u.velocity_cov)),
                None => (Cov2::isotropic(p.position_sigma_m), Cov2::default()),
            };
            let velocity = Cov2::isotropic(p.velocity_sigma_mps).plus(track_velocity);
            let cov = (0..=n_steps)
                .map(|k| {
                    let t = if a.dynamic { k as f64 * dt_s } else { 0.0 };
                    now.plus(velocity.scale(t * t))
                })
                .collect();
            Prediction {
                id: a.id,
                radius_m: a.radius_m,
                dynamic: a.dynamic,
                mean,
                cov,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_velocity_with_growing_covariance() {
        let a = ActorState {
            id: 3,
            position: Vec2::new(1.0, 2.0),
            velocity: Vec2::new(0.5, -1.0),
            radius_m: 0.3,
            dynamic: true,
            uncertainty: None,
        };
        let p = PredictionParams {
            position_sigma_m: 0.1,
            velocity_sigma_mps: 0.2,
            unknown_moving_speed_mps: 0.5,
        };
        let pr = &predict(&[a], 35, 0.2, &p)[0];
        assert_eq!(pr.mean.len(), 36);
        assert!(pr.mean[10].dist(Vec2::new(2.0, 0.0)) < 1e-12);
        assert!((pr.cov[0].xx - 0.01).abs() < 1e-12);
        assert!((pr.cov[35].xx - (0.01 + (7.0f64 * 0.2).powi(2))).abs() < 1e-12);
        assert!(pr.cov.windows(2).all(|w| w[1].xx >= w[0].xx));
    }

    #[test]
    fn a_tracked_actor_starts_from_its_track_and_spreads_by_its_velocity_doubt() {
        let p = PredictionParams {
            position_sigma_m: 0.1,
            velocity_sigma_mps: 0.2,
            unknown_moving_speed_mps: 0.5,
        };
        let mut a = ActorState {
            id: 3,
            position: Vec2::new(1.0, 2.0),
            velocity: Vec2::new(1.0, 0.0),
            radius_m: 0.3,
            dynamic: true,
            uncertainty: Some(Uncertainty {
                position_cov: [0.04, 0.01, 0.09],
                velocity_cov: [0.25, 0.0, 0.16],
            }),
        };
        a.advance(0.1);
        assert!(a.position.dist(Vec2::new(1.1, 2.0)) < 1e-12);
        let u = a.uncertainty.unwrap();
        assert!((u.position_cov[0] - (0.04 + 0.01 * 0.25)).abs() < 1e-12);
        assert!((u.position_cov[2] - (0.09 + 0.01 * 0.16)).abs() < 1e-12);
        let pr = &predict(&[a], 20, 0.2, &p)[0];
        let t: f64 = 4.0;
        let c = pr.cov[20];
        assert!(
            (c.xx - (u.position_cov[0] + t * t * (0.04 + 0.25))).abs() < 1e-12,
            "{c:?}"
        );
        assert!((c.xy - u.position_cov[1]).abs() < 1e-12, "{c:?}");
        assert!(
            (c.yy - (u.position_cov[2] + t * t * (0.04 + 0.16))).abs() < 1e-12,
            "{c:?}"
        );
        // A static tracked object keeps its track's position covariance.
        let still = ActorState { dynamic: false, ..a };
        let pr = &predict(&[still], 20, 0.2, &p)[0];
        assert!(pr.cov.iter().all(|c| (c.xx - u.position_cov[0]).abs() < 1e-12));
    }

    #[test]
    fn an_unknown_object_that_moves_is_a_moving_actor() {
        let p = PredictionParams {
            position_sigma_m: 0.1,
            velocity_sigma_mps: 0.2,
            unknown_moving_speed_mps: 0.5,
        };
        let object = |class, vx: f64| Object {
            id: 1,
            class,
            pose: tandem_common::geometry::Pose2::default(),
            velocity: Vec2::new(vx, 0.0),
            footprint: Footprint::Box {
                half_length_m: 0.3,
                half_width_m: 0.3,
            },
            height_m: 1.7,
            uncertainty: None,
        };
        let a = actors_from_objects(&[object(ObjectClass::Unknown, 1.2)], &p);
        assert!(a.len() == 1 && a[0].dynamic && a[0].velocity.x == 1.2, "{a:?}");
        let a = actors_from_objects(&[object(ObjectClass::Unknown, 0.2)], &p);
        assert!(a.iter().all(|a| !a.dynamic && a.velocity.x == 0.0), "{a:?}");
        let a = actors_from_objects(&[object(ObjectClass::Barrier, 1.2)], &p);
        assert!(a.iter().all(|a| !a.dynamic), "a known static class stays static");
    }
}
