//! Exact collision checking between footprints in the horizontal plane
//! (the ego rectangle against pedestrian discs and cyclist, car and obstacle
//! boxes), with parry2d's GJK/EPA distance queries.
//!
//! A contact is a distance of at most `CONTACT_TOLERANCE_M`: touching counts.
//! The [`CollisionMonitor`] records one event when a contact starts (time,
//! object, class, relative speed) and the minimum distance to every object
//! over a run.
use crate::actors::{ActorClass, ObjectTruth};
use parry2d_f64::na::{Isometry2, Point2, Vector2};
use parry2d_f64::query::{self, PointQuery};
use parry2d_f64::shape::{Ball, Cuboid};
use std::collections::{BTreeMap, BTreeSet};
use tandem_common::geometry::{Pose2, Vec2};

/// Distances up to this count as contact, metres (absorbs rounding only).
pub const CONTACT_TOLERANCE_M: f64 = 1e-9;

pub use tandem_types::Footprint;

fn iso(p: Pose2) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(p.p.x, p.p.y), p.yaw)
}

/// Distance from the footprint `fp` at `pose` to the point `q` (0 inside)
/// and the unit direction from the footprint towards `q`.
pub fn distance_and_direction(fp: &Footprint, pose: Pose2, q: Vec2) -> (f64, Vec2) {
    let pt = Point2::new(q.x, q.y);
    let proj = match *fp {
        Footprint::Disc { radius_m } => Ball::new(radius_m).project_point(&iso(pose), &pt, true),
        Footprint::Box {
            half_length_m,
            half_width_m,
        } => Cuboid::new(Vector2::new(half_length_m, half_width_m)).project_point(&iso(pose), &pt, true),
    };
    let d = Vec2::new(q.x - proj.point.x, q.y - proj.point.y);
    let n = d.norm();
    if proj.is_inside || n < 1e-12 {
        // Inside: push out from the centre.
        let c = q.minus(pose.p);
        let cn = c.norm().max(1e-12);
        return (0.0, c.scale(1.0 / cn));
    }
    (n, d.scale(1.0 / n))
}

/// Distance between two footprints at their poses, metres (0 when they overlap).
pub fn distance(a: Pose2, fa: &Footprint, b: Pose2, fb: &Footprint) -> f64 {
    // Cheap bound first: far apart by bounding discs.
    let gap = a.p.dist(b.p) - fa.bounding_radius_m() - fb.bounding_radius_m();
    if gap > 1.0 {
        return gap;
    }
    let (ia, ib) = (iso(a), iso(b));
    let r = match (*fa, *fb) {
        (Footprint::Disc { radius_m: ra }, Footprint::Disc { radius_m: rb }) => {
            query::distance(&ia, &Ball::new(ra), &ib, &Ball::new(rb))
        }
        (
            Footprint::Disc { radius_m },
            Footprint::Box {
                half_length_m,
                half_width_m,
            },
        ) => query::distance(
            &ia,
            &Ball::new(radius_m),
            &ib,
            &Cuboid::new(Vector2::new(half_length_m, half_width_m)),
        ),
        (
            Footprint::Box {
                half_length_m,
                half_width_m,
            },
            Footprint::Disc { radius_m },
        ) => query::distance(
            &ia,
            &Cuboid::new(Vector2::new(half_length_m, half_width_m)),
            &ib,
            &Ball::new(radius_m),
        ),
        (
            Footprint::Box {
                half_length_m: la,
                half_width_m: wa,
            },
            Footprint::Box {
                half_length_m: lb,
                half_width_m: wb,
            },
        ) => query::distance(
            &ia,
            &Cuboid::new(Vector2::new(la, wa)),
            &ib,
            &Cuboid::new(Vector2::new(lb, wb)),
        ),
    };
    r.expect("ball and cuboid distance queries are supported")
}

/// Whether two footprints touch or overlap.
pub fn in_contact(a: Pose2, fa: &Footprint, b: Pose2, fb: &Footprint) -> bool {
    distance(a, fa, b, fb) <= CONTACT_TOLERANCE_M
}

/// The start of a contact between the ego vehicle and an object.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CollisionEvent {
    /// Simulation time, seconds.
    pub t_s: f64,
    /// Object id.
    pub object_id: u32,
    /// Object class.
    pub class: ActorClass,
    /// Speed of the ego relative to the object, m/s.
    pub relative_speed_mps: f64,
    /// Ego speed, m/s.
    pub ego_speed_mps: f64,
}

/// Records collision events and minimum distances over a run.
#[derive(Debug, Clone, Default)]
pub struct CollisionMonitor {
    in_contact: BTreeSet<u32>,
    events: Vec<CollisionEvent>,
    min_distance_m: BTreeMap<u32, (ActorClass, f64)>,
}

impl CollisionMonitor {
    /// Checks the ego footprint at `ego_pose` (its centre), moving at
    /// `ego_velocity`, against every object.
    pub fn update(
        &mut self,
        t_s: f64,
        ego_pose: Pose2,
        ego_fp: &Footprint,
        ego_velocity: Vec2,
        objects: &[ObjectTruth],
    ) {
        for o in objects {
            let d = distance(ego_pose, ego_fp, o.pose, &o.footprint);
            let e = self.min_distance_m.entry(o.id).or_insert((o.class, f64::INFINITY));
            e.1 = e.1.min(d);
            if d <= CONTACT_TOLERANCE_M {
                if self.in_contact.insert(o.id) {
                    self.events.push(CollisionEvent {
                        t_s,
                        object_id: o.id,
                        class: o.class,
                        relative_speed_mps: ego_velocity.minus(o.velocity).norm(),
                        ego_speed_mps: ego_velocity.norm(),
                    });
                }
            } else {
                self.in_contact.remove(&o.id);
            }
        }
    }

    /// Contacts so far, in time order.
    pub fn events(&self) -> &[CollisionEvent] {
        &self.events
    }

    /// Minimum distance to each object so far: id → (class, metres).
    pub fn min_distances(&self) -> &BTreeMap<u32, (ActorClass, f64)> {
        &self.min_distance_m
    }

    /// Minimum distance to each class seen, metres, keyed by class name.
    pub fn min_distance_by_class(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        for (class, d) in self.min_distance_m.values() {
            let e = out.entry(class.as_str().to_owned()).or_insert(f64::INFINITY);
            *e = d.min(*e);
        }
        out
    }

    /// Minimum distance to any object of `class`, metres (∞ if none).
    pub fn min_distance_to(&self, class: ActorClass) -> f64 {
        self.min_distance_m
            .values()
            .filter(|(c, _)| *c == class)
            .map(|(_, d)| *d)
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, yaw: f64) -> Pose2 {
        Pose2 {
            p: Vec2::new(x, y),
            yaw,
        }
    }

    const CAR: Footprint = Footprint::Box {
        half_length_m: 2.27,
        half_width_m: 0.88,
    };
    const PED: Footprint = Footprint::Disc { radius_m: 0.3 };

    #[test]
    fn disc_against_box_touching_and_one_centimetre_apart() {
        let car = pose(0.0, 0.0, 0.0);
        // Front face at x = 2.27: a disc centred at 2.57 touches it.
        assert!(in_contact(car, &CAR, pose(2.57, 0.0, 0.0), &PED));
        let d = distance(car, &CAR, pose(2.58, 0.0, 0.0), &PED);
        assert!((d - 0.01).abs() < 1e-9, "{d}");
        assert!(!in_contact(car, &CAR, pose(2.58, 0.0, 0.0), &PED));
        // At the corner the gap is Euclidean, not per axis.
        let c = pose(2.27 + 0.3, 0.88 + 0.3, 0.0);
        let d = distance(car, &CAR, c, &PED);
        assert!((d - (0.3f64.hypot(0.3) - 0.3)).abs() < 1e-9, "{d}");
    }

    #[test]
    fn rotated_boxes() {
        let a = pose(0.0, 0.0, 0.0);
        let unit = Footprint::Box {
            half_length_m: 0.5,
            half_width_m: 0.5,
        };
        // A square rotated 45° reaches √2/2 from its centre along x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let touching = pose(0.5 + h, 0.0, std::f64::consts::FRAC_PI_4);
        assert!(in_contact(a, &unit, touching, &unit));
        let apart = pose(0.5 + h + 0.01, 0.0, std::f64::consts::FRAC_PI_4);
        let d = distance(a, &unit, apart, &unit);
        assert!((d - 0.01).abs() < 1e-9, "{d}");
        // The same offset axis-aligned leaves a gap: rotation matters.
        let d = distance(a, &unit, pose(0.5 + h, 0.0, 0.0), &unit);
        assert!((d - (h - 0.5)).abs() < 1e-9, "{d}");
        assert!(distance(a, &unit, pose(1.01, 0.0, 0.0), &unit) > 0.0);
        // Rotated car against a disc beside its rotated flank.
        let car = pose(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(in_contact(car, &CAR, pose(-(0.88 + 0.3), 0.0, 0.0), &PED));
        assert!(!in_contact(car, &CAR, pose(-(0.88 + 0.31), 0.0, 0.0), &PED));
    }

    #[test]
    fn monitor_records_each_contact_once_and_minimum_distances() {
        let mut m = CollisionMonitor::default();
        let mut ped = ObjectTruth {
            id: 7,
            class: ActorClass::Pedestrian,
            pose: pose(5.0, 0.0, 0.0),
            velocity: Vec2::default(),
            footprint: PED,
            height_m: 1.75,
            uncertainty: None,
        };
        for k in 0..100 {
            let x = k as f64 * 0.05;
            m.update(k as f64 * 0.01, pose(x, 0.0, 0.0), &CAR, Vec2::new(5.0, 0.0), &[ped]);
        }
        assert_eq!(m.events().len(), 1);
        let e = m.events()[0];
        assert_eq!(e.object_id, 7);
        assert!((e.relative_speed_mps - 5.0).abs() < 1e-12);
        // First contact when the front reaches 4.7: x = 2.43, step 49 (x = 2.45).
        assert!((e.t_s - 0.49).abs() < 1e-9, "{}", e.t_s);
        assert_eq!(m.min_distance_to(ActorClass::Pedestrian), 0.0);
        ped.pose = pose(50.0, 0.0, 0.0);
        m.update(2.0, pose(0.0, 0.0, 0.0), &CAR, Vec2::default(), &[ped]);
        m.update(2.01, pose(48.0, 0.0, 0.0), &CAR, Vec2::default(), &[ped]);
        assert_eq!(m.events().len(), 2, "a new contact after separation is a new event");
    }
}
