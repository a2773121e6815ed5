//! A simulated object-list detector: a stand-in for a learned 3-D detector,
//! named as simulated. It reports class-labelled 3-D boxes in the vehicle
//! frame (x forward from the rear axle, y left) for objects within range,
//! with Gaussian noise on position, size and yaw, misses whose probability
//! grows linearly with range, and false positives (a Poisson number per
//! frame at random places in range).
//!
//! Known limits: no occlusion, no field-of-view limit (360°), no
//! class confusion.
use crate::actors::{ActorClass, ObjectTruth};
use crate::collision::Footprint;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson, StandardNormal};
use tandem_common::geometry::{wrap_angle, Pose2};
pub use tandem_types::sensors::{Detection, DetectionFrame};

/// Detector parameters (`[sim.sensors.detector]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorParams {
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Detection range, metres.
    pub range_m: f64,
    /// Position noise per axis, metres (1σ).
    pub position_noise_m: f64,
    /// Size noise per dimension, metres (1σ).
    pub size_noise_m: f64,
    /// Yaw noise, radians (1σ).
    pub yaw_noise_rad: f64,
    /// Miss probability at zero range.
    pub miss_probability_near: f64,
    /// Miss probability at the range limit.
    pub miss_probability_far: f64,
    /// Mean number of false positives per frame.
    pub false_positives_per_frame: f64,
}

/// The simulated detector.
#[derive(Debug, Clone)]
pub struct SimulatedObjectDetector {
    p: DetectorParams,
    rng: ChaCha8Rng,
    next_s: f64,
}

fn size_of(o: &ObjectTruth) -> [f64; 3] {
    match o.footprint {
        Footprint::Disc { radius_m } => [2.0 * radius_m, 2.0 * radius_m, o.height_m],
        Footprint::Box {
            half_length_m,
            half_width_m,
        } => [2.0 * half_length_m, 2.0 * half_width_m, o.height_m],
    }
}

impl SimulatedObjectDetector {
    /// A detector seeded by `seed`, first frame at `t0_s`.
    pub fn new(p: DetectorParams, seed: u64, t0_s: f64) -> Self {
        Self {
            p,
            rng: ChaCha8Rng::seed_from_u64(seed),
            next_s: t0_s,
        }
    }

    fn n(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// The frame due up to `t_s`, if any, seen from `ego` (rear axle).
    pub fn sample(&mut self, t_s: f64, ego: Pose2, objects: &[ObjectTruth]) -> Option<DetectionFrame> {
        if t_s + 1e-9 < self.next_s {
            return None;
        }
        self.next_s += 1.0 / self.p.rate_hz;
        let (c, s) = (ego.yaw.cos(), ego.yaw.sin());
        let mut detections = Vec::new();
        for o in objects {
            let d = o.pose.p.minus(ego.p);
            let range = d.norm();
            // Draw for every object so the stream does not depend on ranges.
            let u: f64 = self.rng.gen();
            let noise = [self.n(), self.n(), self.n(), self.n(), self.n(), self.n()];
            if range > self.p.range_m {
                continue;
            }
            let miss = self.p.miss_probability_near
                + (self.p.miss_probability_far - self.p.miss_probability_near) * range / self.p.range_m;
            if u < miss {
                continue;
            }
            let size = size_of(o);
            let pn = self.p.position_noise_m;
            let sn = self.p.size_noise_m;
            detections.push(Detection {
                class: o.class,
                centre_m: [
                    c * d.x + s * d.y + noise[0] * pn,
                    -s * d.x + c * d.y + noise[1] * pn,
                    0.5 * size[2],
                ],
                size_m: [
                    (size[0] + noise[2] * sn).max(0.1),
                    (size[1] + noise[3] * sn).max(0.1),
                    (size[2] + noise[4] * sn).max(0.1),
                ],
                yaw_rad: wrap_angle(o.pose.yaw - ego.yaw + noise[5] * self.p.yaw_noise_rad),
                score: (1.0 - miss).clamp(0.05, 1.0),
                truth_id: Some(o.id),
            });
        }
        if self.p.false_positives_per_frame > 0.0 {
            let k = Poisson::new(self.p.false_positives_per_frame)
                .map(|d| d.sample(&mut self.rng) as usize)
                .unwrap_or(0);
            for _ in 0..k {
                let r = self.p.range_m * self.rng.gen::<f64>().sqrt();
                let a = self.rng.gen::<f64>() * std::f64::consts::TAU;
                detections.push(Detection {
                    class: ActorClass::Pedestrian,
                    centre_m: [r * a.cos(), r * a.sin(), 0.85],
                    size_m: [0.6, 0.6, 1.7],
                    yaw_rad: 0.0,
                    score: 0.3 * self.rng.gen::<f64>(),
                    truth_id: None,
                });
            }
        }
        Some(DetectionFrame { t_s, detections })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_common::geometry::Vec2;

    #[test]
    fn reports_near_objects_with_noise_misses_and_false_positives() {
        let p = DetectorParams {
            rate_hz: 10.0,
            range_m: 40.0,
            position_noise_m: 0.1,
            size_noise_m: 0.05,
            yaw_noise_rad: 0.05,
            miss_probability_near: 0.0,
            miss_probability_far: 0.5,
            false_positives_per_frame: 0.2,
        };
        let mut det = SimulatedObjectDetector::new(p, 5, 0.0);
        let ped = |id: u32, x: f64| ObjectTruth {
            id,
            class: ActorClass::Pedestrian,
            pose: Pose2 {
                p: Vec2::new(x, 2.0),
                yaw: 0.0,
            },
            velocity: Vec2::default(),
            footprint: Footprint::Disc { radius_m: 0.3 },
            height_m: 1.75,
        };
        let objects = [ped(1, 1.0), ped(2, 30.0), ped(3, 60.0)];
        // Ego turned left 90°: the object at (1, 2) is 2 m ahead, 1 m to the right.
        let ego = Pose2 {
            p: Vec2::default(),
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let (mut near, mut far, mut fp, mut err) = (0, 0, 0, 0.0);
        let frames = 1000;
        for k in 0..frames {
            let f = det.sample(k as f64 * 0.1, ego, &objects).expect("10 Hz");
            for d in &f.detections {
                match d.truth_id {
                    Some(1) => {
                        near += 1;
                        err += (d.centre_m[0] - 2.0).powi(2) + (d.centre_m[1] + 1.0).powi(2);
                    }
                    Some(2) => far += 1,
                    Some(3) => panic!("beyond range"),
                    _ => fp += 1,
                }
            }
        }
        assert!(near > 950, "near object seen {near}/{frames}");
        assert!(
            (550..750).contains(&far),
            "30 m object: miss p 0.375, seen {far}/{frames}"
        );
        assert!((120..290).contains(&fp), "false positives {fp}");
        let rms = (err / near as f64 / 2.0).sqrt();
        assert!((rms - 0.1).abs() < 0.02, "position rms {rms}");
    }
}
