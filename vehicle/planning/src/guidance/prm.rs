//! Visibility-PRM in (x, y, t).
//!
//! The free space is the road corridor (the reference's bounds shrunk by the
//! ego radius) minus the obstacle tubes: a disc of inflated radius around
//! each obstacle's predicted mean, linear between the prediction steps.
//! Nodes are points (x, y, t); an edge is the straight (x, y, t) segment
//! between two nodes, which means constant velocity between them.
//!
//! Visibility-PRM (Siméon et al.) with the T-MPC modifications (de Groot et
//! al.): a sample that sees no guard becomes a guard; one that sees exactly
//! two guards becomes a connector between them if they are in different
//! components, or, if they are already connected, if its two-segment path is
//! in a different homotopy class than every connector already between them
//! (else it replaces the equivalent connector when it is cheaper). The goals
//! count as a single guard: a sample seeing one guard and several goals
//! connects to the cheapest goal it may. A connector needs one guard earlier
//! and one later than itself, with a velocity change at it within the
//! acceleration limit.
//!
//! A sample that sees more than two guards joins, as in the original
//! visibility-PRM, the cheapest (earlier, later) pair of guards from
//! different components, and is discarded if they are all connected. In
//! (x, y, t) the one-way visibility cones (forward in time, bounded speed)
//! leave many guards mutually invisible, and with "exactly two" alone
//! samples that see three or more are the majority in cluttered scenes and
//! the guards stay disconnected.
//!
//! "Sees" means: the later node is at least [`MIN_EDGE_DT_S`] later, the
//! segment's speed is at most the maximum speed, it does not go backwards
//! along the reference by more than [`BACKWARD_TOLERANCE_M`], it leaves the
//! start with a velocity the acceleration limit allows from the current one,
//! it stays in the corridor, and it misses every tube (checked exactly: the
//! relative motion is linear between prediction steps).
use super::homotopy::{obstacle_at, visit_breakpoints, winding_angle_timed};
use crate::{Prediction, Reference};
use tandem_common::geometry::{Polyline, Vec2};

/// The smallest time between the two ends of an edge, s.
pub const MIN_EDGE_DT_S: f64 = 0.1;
/// How far an edge may go backwards along the reference, m.
pub const BACKWARD_TOLERANCE_M: f64 = 0.5;
/// Longest piece of an edge between corridor checks, m. On a curve of
/// radius R a chord this long cuts the inner bound by up to 2²/(8R) m
/// between the checks (2 cm at R = 25 m).
const CORRIDOR_CHECK_SPACING_M: f64 = 2.0;

/// One obstacle as an (x, y, t) tube.
#[derive(Debug, Clone)]
pub struct Tube {
    /// Obstacle id.
    pub id: u32,
    /// Inflated radius: obstacle + ego + clearance, m.
    pub radius_m: f64,
    /// Mean at steps k = 0..=N.
    pub mean: Vec<Vec2>,
    /// Largest speed between consecutive steps, m/s (0 for a static one).
    pub max_speed_mps: f64,
}

/// The obstacle tubes of one planning cycle.
#[derive(Debug, Clone)]
pub struct Tubes {
    /// One per obstacle with a non-empty prediction.
    pub tubes: Vec<Tube>,
    /// Prediction step, s.
    pub dt_s: f64,
}

/// Squared distance from the origin to the segment r0 → r1.
fn seg_dist2_to_origin(r0: Vec2, r1: Vec2) -> f64 {
    let d = r1.minus(r0);
    let len2 = d.dot(d);
    let u = if len2 > 0.0 {
        (-r0.dot(d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = r0.plus(d.scale(u));
    q.dot(q)
}

impl Tubes {
    /// Tubes of `obstacles`, each inflated by `inflation_m` (ego radius and
    /// clearance).
    pub fn new(obstacles: &[Prediction], inflation_m: f64, dt_s: f64) -> Self {
        let tubes = obstacles
            .iter()
            .filter(|o| !o.mean.is_empty())
            .map(|o| {
                let max_speed_mps = if dt_s > 0.0 {
                    o.mean.windows(2).map(|w| w[0].dist(w[1]) / dt_s).fold(0.0, f64::max)
                } else {
                    0.0
                };
                Tube {
                    id: o.id,
                    radius_m: (o.radius_m + inflation_m).max(0.0),
                    mean: o.mean.clone(),
                    max_speed_mps,
                }
            })
            .collect();
        Self { tubes, dt_s }
    }

    /// True if `p` at time `t` is outside every tube.
    pub fn point_free(&self, p: Vec2, t: f64) -> bool {
        self.tubes.iter().all(|o| {
            let r = p.minus(obstacle_at(&o.mean, self.dt_s, t));
            r.dot(r) >= o.radius_m * o.radius_m
        })
    }

    /// True if the straight (x, y, t) segment from (`pa`, `ta`) to (`pb`,
    /// `tb`) misses every tube, `ta < tb`.
    pub fn segment_free(&self, pa: Vec2, ta: f64, pb: Vec2, tb: f64) -> bool {
        self.segment_free_within(pa, ta, pb, tb, None)
    }

    /// Per tube, the radius a segment from `p` at time `t` may use: the
    /// inflated radius, or just under the distance at `t` if `p` is inside
    /// (so that a start already too close may still move away).
    pub fn radii_from(&self, p: Vec2, t: f64) -> Vec<f64> {
        self.tubes
            .iter()
            .map(|o| {
                let d = p.dist(obstacle_at(&o.mean, self.dt_s, t));
                if d < o.radius_m {
                    (d - 1e-6).max(0.0)
                } else {
                    o.radius_m
                }
            })
            .collect()
    }

    /// [`Tubes::segment_free`] with the radii `radii` (one per tube) instead
    /// of the inflated ones.
    pub fn segment_free_within(&self, pa: Vec2, ta: f64, pb: Vec2, tb: f64, radii: Option<&[f64]>) -> bool {
        let mid = pa.plus(pb).scale(0.5);
        let half_len = 0.5 * pa.dist(pb);
        let tm = 0.5 * (ta + tb);
        self.tubes.iter().enumerate().all(|(i, o)| {
            let radius = radii.map_or(o.radius_m, |r| r[i]);
            let r2 = radius * radius;
            // Bounding discs first: the ego stays within half_len of mid, the
            // obstacle within max_speed·(tb-ta)/2 of its mid-time position.
            let reach = radius + half_len + o.max_speed_mps * 0.5 * (tb - ta);
            if mid.dist(obstacle_at(&o.mean, self.dt_s, tm)) >= reach {
                return true;
            }
            if o.max_speed_mps == 0.0 {
                let c = o.mean[0];
                return seg_dist2_to_origin(pa.minus(c), pb.minus(c)) >= r2;
            }
            let mut prev = pa.minus(obstacle_at(&o.mean, self.dt_s, ta));
            let vel = pb.minus(pa).scale(1.0 / (tb - ta));
            visit_breakpoints(&o.mean, self.dt_s, ta, tb, |t, c| {
                let r = pa.plus(vel.scale(t - ta)).minus(c);
                let free = seg_dist2_to_origin(prev, r) >= r2;
                prev = r;
                free
            })
        })
    }
}

/// The part of the road corridor the planner works in.
#[derive(Debug, Clone)]
pub struct Corridor<'a> {
    reference: &'a Reference,
    local: Polyline,
    s_base: f64,
    margin_m: f64,
}

impl<'a> Corridor<'a> {
    /// The corridor of `reference` between arc lengths `s_from` and `s_to`,
    /// bounds shrunk by `margin_m` (the ego radius).
    pub fn new(reference: &'a Reference, s_from: f64, s_to: f64, margin_m: f64) -> Self {
        let path = &reference.path;
        let len = path.length();
        let s_from = s_from.clamp(0.0, len);
        let s_to = s_to.clamp(s_from, len);
        let mut pts = vec![path.point_at(s_from)];
        let mut s = 0.0;
        let verts = path.points();
        for w in verts.windows(2) {
            s += w[0].dist(w[1]);
            if s > s_from && s < s_to {
                pts.push(w[1]);
            }
        }
        pts.push(path.point_at(s_to));
        let local = Polyline::new(pts.clone()).unwrap_or_else(|_| {
            // A zero-length window: a short piece along the heading.
            let h = path.heading_at(s_from);
            Polyline::new(vec![pts[0], pts[0].plus(Vec2::new(h.cos(), h.sin()).scale(0.1))])
                .expect("two distinct points")
        });
        Self {
            reference,
            local,
            s_base: s_from,
            margin_m,
        }
    }

    /// (s, lateral) of `p`, searching near `s_hint`.
    pub fn frenet(&self, p: Vec2, s_hint: f64) -> (f64, f64) {
        let pr = self.local.project(p, Some((s_hint - self.s_base, 10.0)));
        (pr.s + self.s_base, pr.lateral)
    }

    /// The lateral offsets allowed for the body centre at `s`: (low, high),
    /// possibly empty (low > high) on a road narrower than the ego.
    pub fn lateral_range(&self, s: f64) -> (f64, f64) {
        let (r, l) = self.reference.bounds_at(s);
        (r + self.margin_m, l - self.margin_m)
    }

    /// How far `p` is outside the shrunk corridor (projection near
    /// `s_hint`), m; 0 inside.
    pub fn violation(&self, p: Vec2, s_hint: f64) -> f64 {
        let (s, l) = self.frenet(p, s_hint);
        let (lo, hi) = self.lateral_range(s);
        (lo - l).max(l - hi).max(0.0)
    }

    /// True if `p` is inside the shrunk corridor (projection near `s_hint`).
    pub fn contains(&self, p: Vec2, s_hint: f64) -> bool {
        self.violation(p, s_hint) <= 1e-9
    }

    /// True if the interior of the segment between `a` and `b` stays inside
    /// (checked every [`CORRIDOR_CHECK_SPACING_M`], at least at the middle
    /// of a segment longer than 1 m). From the start, which may be outside
    /// (tracking error), the allowed violation shrinks linearly from the
    /// start's own to zero at `b`.
    fn segment_inside(&self, a: &Node, b: &Node) -> bool {
        let len = a.p.dist(b.p);
        let n = if len > 1.0 {
            ((len / CORRIDOR_CHECK_SPACING_M).ceil() as usize).max(2)
        } else {
            1
        };
        let slack = if a.kind == Kind::Start {
            self.violation(a.p, a.s)
        } else {
            0.0
        };
        (1..n).all(|i| {
            let u = i as f64 / n as f64;
            let p = a.p.plus(b.p.minus(a.p).scale(u));
            self.violation(p, a.s + u * (b.s - a.s)) <= slack * (1.0 - u) + 1e-9
        })
    }
}

/// What a graph node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The ego now.
    Start,
    /// A goal at the horizon end.
    Goal,
    /// A guard: a sample that saw no other guard.
    Guard,
    /// A connector between two guards.
    Connector,
}

/// A node in (x, y, t) with its Frenet coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Node {
    /// Position, m.
    pub p: Vec2,
    /// Time from now, s.
    pub t: f64,
    /// Arc length along the reference, m.
    pub s: f64,
    /// Lateral offset from the reference, m, positive left.
    pub l: f64,
    /// Role.
    pub kind: Kind,
}

/// A connector node and the two guards it joins (`from` earlier).
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// The connector's node index.
    pub node: usize,
    /// The earlier guard (or the start).
    pub from: usize,
    /// The later guard (or a goal).
    pub to: usize,
    /// Winding angle of from → node → to around each tube, rad.
    windings: Vec<f64>,
}

/// Limits and cost weights of the edges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest segment speed, m/s.
    pub max_speed_mps: f64,
    /// Largest velocity change at a node over the mean of its two segment
    /// durations, m/s².
    pub max_accel_mps2: f64,
    /// Ego velocity now, m/s.
    pub start_velocity: Vec2,
    /// Reference speed, m/s.
    pub reference_speed_mps: f64,
    /// Cost weight of the squared speed error, s/m.
    pub speed_weight: f64,
    /// Cost weight of the squared lateral offset, 1/(m·s).
    pub lateral_weight: f64,
    /// Cost per metre a goal falls short of `goal_s_m`.
    pub progress_weight: f64,
    /// Arc length of the reference-distance goals, m.
    pub goal_s_m: f64,
}

/// What became of an inserted sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inserted {
    /// In collision, outside the corridor, or not useful.
    Rejected,
    /// A new guard.
    Guard,
    /// A new connector.
    Connector,
    /// It replaced a connector of the same local homotopy class.
    Replaced,
}

/// The visibility-PRM graph of one planning cycle.
#[derive(Debug, Clone)]
pub struct Prm<'a> {
    tubes: &'a Tubes,
    corridor: &'a Corridor<'a>,
    limits: Limits,
    /// All nodes: index 0 is the start, then the goals, then samples.
    pub nodes: Vec<Node>,
    /// The connectors.
    pub links: Vec<Link>,
    /// Guards including the start (not the goals), by node index.
    guards: Vec<usize>,
    /// Goal node indices.
    goals: Vec<usize>,
    /// Union-find parents over node indices (goals share one component).
    parent: Vec<usize>,
    /// Tube radii for edges from the start (see [`Tubes::radii_from`]).
    start_radii: Vec<f64>,
}

impl<'a> Prm<'a> {
    /// A graph with the start and the goals.
    pub fn new(tubes: &'a Tubes, corridor: &'a Corridor<'a>, limits: Limits, start: Node, goals: &[Node]) -> Self {
        let mut nodes = vec![Node {
            kind: Kind::Start,
            ..start
        }];
        let mut parent = vec![0];
        let first_goal = 1;
        for g in goals {
            parent.push(first_goal);
            nodes.push(Node { kind: Kind::Goal, ..*g });
        }
        Self {
            tubes,
            corridor,
            limits,
            goals: (first_goal..nodes.len()).collect(),
            nodes,
            links: Vec::new(),
            guards: vec![0],
            parent,
            start_radii: tubes.radii_from(start.p, start.t),
        }
    }

    fn find(&self, mut i: usize) -> usize {
        while self.parent[i] != i {
            i = self.parent[i];
        }
        i
    }

    /// True if the straight edge from `e` to `l` (`e` earlier) is allowed
    /// and collision-free.
    fn edge_ok(&self, e: &Node, l: &Node) -> bool {
        let dt = l.t - e.t;
        if dt < MIN_EDGE_DT_S || l.s < e.s - BACKWARD_TOLERANCE_M {
            return false;
        }
        let d = l.p.minus(e.p);
        if d.norm() > self.limits.max_speed_mps * dt {
            return false;
        }
        if e.kind == Kind::Start {
            let dv = d.scale(1.0 / dt).minus(self.limits.start_velocity);
            if dv.norm() > self.limits.max_accel_mps2 * dt {
                return false;
            }
        }
        let radii = (e.kind == Kind::Start).then_some(self.start_radii.as_slice());
        self.tubes.segment_free_within(e.p, e.t, l.p, l.t, radii) && self.corridor.segment_inside(e, l)
    }

    /// The velocity change at `b` between a → b and b → c is within the
    /// acceleration limit.
    pub fn junction_ok(&self, a: &Node, b: &Node, c: &Node) -> bool {
        let v1 = b.p.minus(a.p).scale(1.0 / (b.t - a.t));
        let v2 = c.p.minus(b.p).scale(1.0 / (c.t - b.t));
        v2.minus(v1).norm() <= self.limits.max_accel_mps2 * 0.5 * (c.t - a.t)
    }

    /// Cost of the straight segment a → b: length plus weighted speed error
    /// and lateral offset, integrated over its duration.
    pub fn segment_cost(&self, a: &Node, b: &Node) -> f64 {
        let dt = (b.t - a.t).max(1e-9);
        let len = a.p.dist(b.p);
        let dv = len / dt - self.limits.reference_speed_mps;
        let lat2 = 0.5 * (a.l * a.l + b.l * b.l);
        len + (self.limits.speed_weight * dv * dv + self.limits.lateral_weight * lat2) * dt
    }

    /// Cost of a path through the nodes `path` (indices), with the goal
    /// cost of its last node.
    pub fn path_cost(&self, path: &[usize]) -> f64 {
        let segments: f64 = path
            .windows(2)
            .map(|w| self.segment_cost(&self.nodes[w[0]], &self.nodes[w[1]]))
            .sum();
        segments + path.last().map_or(0.0, |&n| self.goal_cost(&self.nodes[n]))
    }

    /// Cost of ending at `n`: the progress short of the reference goal
    /// distance, weighted (0 unless `n` is a goal).
    pub fn goal_cost(&self, n: &Node) -> f64 {
        if n.kind == Kind::Goal {
            self.limits.progress_weight * (self.limits.goal_s_m - n.s).max(0.0)
        } else {
            0.0
        }
    }

    fn local_cost(&self, a: &Node, q: &Node, b: &Node) -> f64 {
        self.segment_cost(a, q) + self.segment_cost(q, b) + self.goal_cost(b)
    }

    /// Winding angles of a → q → b around each tube.
    fn local_windings(&self, a: &Node, q: &Node, b: &Node) -> Vec<f64> {
        let path = [(a.t, a.p), (q.t, q.p), (b.t, b.p)];
        self.tubes
            .tubes
            .iter()
            .map(|o| winding_angle_timed(&path, &o.mean, self.tubes.dt_s))
            .collect()
    }

    /// Adds `q` by the visibility-PRM rules.
    pub fn insert(&mut self, q: Node) -> Inserted {
        let free = q.t > 0.0 && self.tubes.point_free(q.p, q.t) && self.corridor.contains(q.p, q.s);
        if !free {
            return Inserted::Rejected;
        }
        // Visible guards, earlier and later than q.
        let mut earlier: Vec<usize> = Vec::new();
        let mut later: Vec<usize> = Vec::new();
        for &g in &self.guards {
            let gn = &self.nodes[g];
            if gn.t < q.t {
                if self.edge_ok(gn, &q) {
                    earlier.push(g);
                }
            } else if self.edge_ok(&q, gn) {
                later.push(g);
            }
        }
        if earlier.is_empty() {
            // Not a connector (it needs an earlier guard); a guard if it
            // sees nothing at all.
            if !later.is_empty() || self.goals.iter().any(|&g| self.edge_ok(&q, &self.nodes[g])) {
                return Inserted::Rejected;
            }
            let i = self.nodes.len();
            self.nodes.push(Node { kind: Kind::Guard, ..q });
            self.parent.push(i);
            self.guards.push(i);
            return Inserted::Guard;
        }
        // The goals count as one guard: the cheapest goal q sees and can
        // turn towards from one of the earlier guards.
        let mut by_cost: Vec<(f64, usize)> = self
            .goals
            .iter()
            .map(|&g| {
                (
                    self.segment_cost(&q, &self.nodes[g]) + self.goal_cost(&self.nodes[g]),
                    g,
                )
            })
            .collect();
        by_cost.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let goal = by_cost.into_iter().map(|(_, g)| g).find(|&g| {
            let gn = &self.nodes[g];
            earlier.iter().any(|&e| self.junction_ok(&self.nodes[e], &q, gn)) && self.edge_ok(&q, gn)
        });
        let seen = earlier.len() + later.len() + usize::from(goal.is_some());
        if seen < 2 {
            return Inserted::Rejected;
        }
        // (earlier, later) pairs the acceleration limit allows at q, cheapest
        // first.
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for &e in &earlier {
            for &l in later.iter().chain(&goal) {
                let (en, ln) = (&self.nodes[e], &self.nodes[l]);
                if self.junction_ok(en, &q, ln) {
                    pairs.push((self.local_cost(en, &q, ln), e, l));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        if seen == 2 {
            // Exactly two guards: join them, or add a homotopy-distinct
            // connection between them (T-MPC).
            match pairs.first() {
                Some(&(_, e, l)) => self.connect(e, q, l),
                None => Inserted::Rejected,
            }
        } else {
            // More than two (classic visibility-PRM): join two components.
            let pick = pairs.iter().copied().find(|&(_, e, l)| self.find(e) != self.find(l));
            match pick {
                Some((_, e, l)) => self.connect(e, q, l),
                None => Inserted::Rejected,
            }
        }
    }

    /// Adds `q` as a connector between `e` and `l` (edges already checked),
    /// or lets it replace an equivalent, costlier connector.
    fn connect(&mut self, e: usize, q: Node, l: usize) -> Inserted {
        let (ce, cl) = (self.find(e), self.find(l));
        let (en, ln) = (self.nodes[e], self.nodes[l]);
        let windings = self.local_windings(&en, &q, &ln);
        if ce == cl {
            // Already connected: compare with the connectors between the same
            // two guards (the goals counting as one). Same endpoints: the
            // windings differ by a multiple of 2π, zero in the same class.
            let l_is_goal = ln.kind == Kind::Goal;
            let new_cost = self.local_cost(&en, &q, &ln);
            for k in 0..self.links.len() {
                let lk = &self.links[k];
                let same_pair = lk.from == e && (lk.to == l || (l_is_goal && self.nodes[lk.to].kind == Kind::Goal));
                let equivalent = same_pair
                    && lk
                        .windings
                        .iter()
                        .zip(&windings)
                        .all(|(a, b)| (a - b).abs() < std::f64::consts::PI);
                if !equivalent {
                    continue;
                }
                let (cn, tn) = (self.nodes[lk.node], self.nodes[lk.to]);
                if new_cost < self.local_cost(&en, &cn, &tn) {
                    let node = lk.node;
                    self.nodes[node] = Node {
                        kind: Kind::Connector,
                        ..q
                    };
                    self.links[k].to = l;
                    self.links[k].windings = windings;
                    return Inserted::Replaced;
                }
                return Inserted::Rejected;
            }
        } else {
            self.parent[ce] = cl;
        }
        let i = self.nodes.len();
        self.nodes.push(Node {
            kind: Kind::Connector,
            ..q
        });
        self.parent.push(cl);
        self.links.push(Link {
            node: i,
            from: e,
            to: l,
            windings,
        });
        Inserted::Connector
    }

    /// Paths from the start to any goal (node indices), depth first,
    /// checking the acceleration limit at the guards, at most `cap`.
    pub fn paths(&self, cap: usize) -> Vec<Vec<usize>> {
        let mut out: Vec<Vec<usize>> = vec![Vec::new(); self.nodes.len()];
        for (k, lk) in self.links.iter().enumerate() {
            out[lk.from].push(k);
        }
        let mut found = Vec::new();
        let mut path = vec![0usize];
        self.dfs(&out, &mut path, &mut found, cap);
        found
    }

    fn dfs(&self, out: &[Vec<usize>], path: &mut Vec<usize>, found: &mut Vec<Vec<usize>>, cap: usize) {
        let g = *path.last().expect("non-empty");
        for &k in &out[g] {
            if found.len() >= cap {
                return;
            }
            let lk = &self.links[k];
            if path.len() >= 2 {
                let prev = &self.nodes[path[path.len() - 2]];
                if !self.junction_ok(prev, &self.nodes[g], &self.nodes[lk.node]) {
                    continue;
                }
            }
            path.push(lk.node);
            path.push(lk.to);
            if self.nodes[lk.to].kind == Kind::Goal {
                found.push(path.clone());
            } else {
                self.dfs(out, path, found, cap);
            }
            path.pop();
            path.pop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Cov2;

    fn ped(id: u32, mean: Vec<Vec2>) -> Prediction {
        let n = mean.len();
        Prediction {
            id,
            radius_m: 0.3,
            dynamic: true,
            mean,
            cov: vec![Cov2::default(); n],
        }
    }

    #[test]
    fn segment_check_is_exact_against_a_moving_tube() {
        // A pedestrian crossing x = 10 upwards at 1 m/s, at y = 0 at t = 3 s.
        let mean: Vec<Vec2> = (0..=35).map(|k| Vec2::new(10.0, -3.0 + 0.2 * k as f64)).collect();
        let tubes = Tubes::new(&[ped(1, mean)], 0.7, 0.2);
        // Ego along y = 0 reaching x = 10 at t = 3: collides.
        assert!(!tubes.segment_free(Vec2::new(0.0, 0.0), 0.0, Vec2::new(20.0, 0.0), 6.0));
        // Reaching x = 10 at t = 1 (pedestrian still 2 m away): free.
        assert!(tubes.segment_free(Vec2::new(0.0, 0.0), 0.0, Vec2::new(20.0, 0.0), 2.0));
        // The grazing case: closest approach just outside vs just inside 1 m.
        let pass = |y: f64| tubes.segment_free(Vec2::new(5.0, y), 2.5, Vec2::new(15.0, y), 3.5);
        assert!(!pass(0.0));
        // Relative motion (10, -1) m/s: the distance to the line is y·10/√101.
        let y_free = 1.0 * 101f64.sqrt() / 10.0;
        assert!(pass(-(y_free + 1e-6)) && !pass(-(y_free - 1e-6)));
        assert!(tubes.point_free(Vec2::new(10.0, 0.0), 0.0) && !tubes.point_free(Vec2::new(10.0, 0.0), 3.0));
    }

    #[test]
    fn static_tube_check() {
        let o = Prediction {
            dynamic: false,
            ..ped(2, vec![Vec2::new(10.0, 0.0); 36])
        };
        let tubes = Tubes::new(&[o], 0.7, 0.2);
        assert!(!tubes.segment_free(Vec2::new(0.0, 0.5), 0.0, Vec2::new(20.0, 0.5), 4.0));
        assert!(tubes.segment_free(Vec2::new(0.0, 1.01), 0.0, Vec2::new(20.0, 1.01), 4.0));
    }
}
