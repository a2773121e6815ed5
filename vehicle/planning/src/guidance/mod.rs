//! Guidance planner of T-MPC / T-MPC++ (de Groot et al., "Topology-Driven
//! Parallel Trajectory Optimization in Dynamic Environments", IEEE T-RO
//! 2024): up to P trajectories over the horizon, each in a distinct homotopy
//! class with respect to the predicted obstacles, to initialise and
//! constrain one MPC each.
//!
//! One cycle ([`GuidancePlanner::plan`]):
//! 1. The start node is the ego now, (x, y, t = 0); goals are spread across
//!    the road at the horizon end, at the distance the reference speed
//!    covers (within what the acceleration limit allows).
//! 2. [`prm`]: a visibility-PRM in (x, y, t) with the predicted obstacle
//!    tubes as obstacles. Its first samples are last cycle's nodes, shifted
//!    in time by the elapsed period and re-validated; then one sample on the
//!    reference at half the horizon; then random samples in the corridor,
//!    within the distance range the ego can reach at the sample's time.
//! 3. Depth-first search enumerates start → goal paths; [`homotopy`]
//!    classifies each by winding angles (left, right, or not passed per
//!    obstacle); per class the cheapest path is kept and the P cheapest
//!    classes are returned.
//! 4. [`spline`]: each path is smoothed by natural cubic splines in time and
//!    resampled at t_k = k·dt: through the graph nodes, or if that changes
//!    the class, leaves the corridor or enters a tube at a sample, through
//!    the linear path at closer and closer knots (2, 1, 0.5 s by default);
//!    if none is valid, the linear interpolation itself.
//! 5. Classes keep their ids across cycles: a class with the same topology
//!    as one returned last cycle takes its id, a new one takes a fresh id.
//!
//! Pure and deterministic: no I/O or clock, one seeded ChaCha RNG, vectors
//! only (no hash-order dependence). Design note: `README.md` in this folder.
pub mod homotopy;
pub mod prm;
pub mod spline;

pub use homotopy::{classify, winding_angle, winding_angle_timed, HomotopyClass, Side};

use crate::{Horizon, Prediction, Reference};
use prm::{Corridor, Kind, Limits, Node, Prm, Tubes, MIN_EDGE_DT_S};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tandem_common::geometry::Vec2;

/// Parameters of the guidance planner (`[planning.guidance]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GuidanceParams {
    /// Trajectories returned at most, P.
    pub max_paths: usize,
    /// Samples per cycle, including last cycle's propagated nodes.
    pub samples: usize,
    /// Start → goal paths the graph search enumerates at most.
    pub max_candidates: usize,
    /// |winding| from which an obstacle counts as passed, rad.
    pub pass_threshold_rad: f64,
    /// Largest speed of a graph edge, m/s.
    pub max_speed_mps: f64,
    /// Largest velocity change at a node (and from the current velocity), m/s².
    pub max_accel_mps2: f64,
    /// Goals across the road per row at the horizon end.
    pub goals_lateral: usize,
    /// Rows of goals: at the reference-speed distance and evenly shorter,
    /// down to the braking distance (with one row: the reference distance only).
    pub goals_longitudinal: usize,
    /// Extra clearance added to ego + obstacle radius, m.
    pub clearance_m: f64,
    /// Interior path nodes closer than this in time are dropped from the
    /// spline through the nodes, s.
    pub spline_min_knot_gap_s: f64,
    /// If the spline through the nodes is invalid, splines through the
    /// linear path with knots this far apart, then halved down to 0.5 s, are
    /// tried before the linear path itself, s.
    pub spline_knot_spacing_s: f64,
    /// Path cost weight of the squared speed error, s/m.
    pub speed_weight: f64,
    /// Path cost weight of the squared lateral offset from the reference, 1/(m·s).
    pub lateral_weight: f64,
    /// Path cost per metre a goal falls short of the reference-speed distance.
    pub progress_weight: f64,
    /// Re-use last cycle's nodes as the first samples.
    pub propagate_nodes: bool,
    /// RNG seed.
    pub seed: u64,
}

impl GuidanceParams {
    /// The defaults (also in `config/vehicle.toml`).
    pub fn defaults_for_tests() -> Self {
        Self {
            max_paths: 4,
            samples: 200,
            max_candidates: 64,
            pass_threshold_rad: 0.8,
            max_speed_mps: 8.0,
            max_accel_mps2: 3.0,
            goals_lateral: 5,
            goals_longitudinal: 5,
            clearance_m: 0.2,
            spline_min_knot_gap_s: 0.4,
            spline_knot_spacing_s: 2.0,
            speed_weight: 1.0,
            lateral_weight: 0.2,
            progress_weight: 2.0,
            propagate_nodes: true,
            seed: 1,
        }
    }
}

/// One cycle's input.
#[derive(Debug, Clone, Copy)]
pub struct GuidanceInput<'a> {
    /// Vehicle body-centre position now (k = 0), m.
    pub start: Vec2,
    /// Heading now, rad.
    pub heading_rad: f64,
    /// Speed now, m/s.
    pub speed_mps: f64,
    /// Reference path and corridor.
    pub reference: &'a Reference,
    /// Ego progress along `reference.path`, m.
    pub s0_m: f64,
    /// Reference speed, m/s.
    pub reference_speed_mps: f64,
    /// Static and dynamic obstacles; each mean has `horizon.steps + 1` entries.
    pub obstacles: &'a [Prediction],
    /// Ego disc radius, m; obstacles are inflated by their radius + this +
    /// `clearance_m`, the corridor shrunk by this.
    pub ego_radius_m: f64,
    /// Horizon.
    pub horizon: Horizon,
    /// Time since the previous `plan()`, s (0 on the first call): last
    /// cycle's nodes are shifted back in time by this.
    pub dt_since_last_s: f64,
}

/// One guidance trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct GuidanceTrajectory {
    /// Stable id: the same homotopy class keeps its id across cycles.
    pub class_id: u64,
    /// The homotopy class.
    pub class: HomotopyClass,
    /// `steps + 1` body-centre positions at t_k = k·dt; `points[0] == start`.
    pub points: Vec<Vec2>,
    /// Path cost of the graph path (length + speed and lateral penalties), m.
    pub cost: f64,
    /// True if `points` are the spline, false if the linear fallback.
    pub smoothed: bool,
}

/// One cycle's output.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GuidanceOutput {
    /// At most `max_paths` trajectories in distinct classes, cheapest first.
    pub trajectories: Vec<GuidanceTrajectory>,
    /// Graph nodes (start, goals, guards, connectors).
    pub nodes: usize,
    /// Guards among them (without start and goals).
    pub guards: usize,
    /// Connectors among them.
    pub connectors: usize,
    /// Start → goal paths found by the search.
    pub candidate_paths: usize,
}

/// Goals closer than this to the centre goal are left out, m.
const GOAL_MIN_SPACING_M: f64 = 0.3;
/// The closest uniform knot spacing tried when smoothing, s.
const SPLINE_MIN_KNOT_SPACING_S: f64 = 0.5;
/// Goal rows closer than this to the previous row are left out, m.
const GOAL_MIN_ROW_SPACING_M: f64 = 1.0;

/// A node kept for the next cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
struct KeptNode {
    p: Vec2,
    t: f64,
    s: f64,
}

/// The guidance planner, with its state across cycles.
#[derive(Debug, Clone)]
pub struct GuidancePlanner {
    params: GuidanceParams,
    rng: ChaCha8Rng,
    kept: Vec<KeptNode>,
    classes: Vec<(HomotopyClass, u64)>,
    next_id: u64,
}

/// Distance covered in `t` from speed `v0`, changing speed towards
/// `v_target` at `accel` and holding it.
fn progress(v0: f64, v_target: f64, accel: f64, t: f64) -> f64 {
    if accel <= 0.0 {
        return v0 * t;
    }
    let dv = v_target - v0;
    let t1 = (dv.abs() / accel).min(t);
    let a = accel * dv.signum();
    let v1 = v0 + a * t1;
    v0 * t1 + 0.5 * a * t1 * t1 + v1 * (t - t1)
}

impl GuidancePlanner {
    /// A planner seeded from `params.seed`.
    pub fn new(params: GuidanceParams) -> Self {
        Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            kept: Vec::new(),
            classes: Vec::new(),
            next_id: 0,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &GuidanceParams {
        &self.params
    }

    /// Forgets the graph and the class ids and re-seeds: as new.
    pub fn reset(&mut self) {
        *self = Self::new(self.params);
    }

    /// One planning cycle.
    pub fn plan(&mut self, input: &GuidanceInput) -> GuidanceOutput {
        let p = self.params;
        let h = input.horizon;
        let horizon_s = h.steps as f64 * h.dt_s;
        if h.steps == 0 || h.dt_s.is_nan() || h.dt_s <= 0.0 || 2.0 * MIN_EDGE_DT_S >= horizon_s {
            self.kept.clear();
            self.classes.clear();
            return GuidanceOutput::default();
        }
        let path_len = input.reference.path.length();
        let s0 = input.s0_m.clamp(0.0, path_len);
        let vmax = p.max_speed_mps.max(0.0);
        let accel = p.max_accel_mps2.max(0.0);
        let v0 = input.speed_mps.clamp(0.0, vmax);
        let v_ref = input.reference_speed_mps.clamp(0.0, vmax);
        let tubes = Tubes::new(input.obstacles, input.ego_radius_m + p.clearance_m, h.dt_s);

        // Goals: at the distance the reference speed covers over the horizon.
        let d_goal = progress(v0, v_ref, accel, horizon_s).min(path_len - s0).max(0.0);
        let s_goal = s0 + d_goal;
        let corridor = Corridor::new(input.reference, s0 - 5.0, s_goal + 5.0, input.ego_radius_m);
        let (_, l0) = corridor.frenet(input.start, s0);
        let start = Node {
            p: input.start,
            t: 0.0,
            s: s0,
            l: l0,
            kind: Kind::Start,
        };
        // Rows of goals: the reference distance, then evenly shorter ones
        // down to the braking distance (slowing down, staying behind).
        let d_brake = progress(v0, 0.0, accel, horizon_s).min(d_goal);
        let rows = p.goals_longitudinal.max(1);
        let mut goals = Vec::new();
        let mut last_row = f64::INFINITY;
        for r in 0..rows {
            let d = if rows == 1 {
                d_goal
            } else {
                d_goal - (d_goal - d_brake) * r as f64 / (rows - 1) as f64
            };
            if last_row - d >= GOAL_MIN_ROW_SPACING_M {
                goals.extend(self.goals(input.reference, &corridor, &tubes, s0 + d, horizon_s));
                last_row = d;
            }
        }
        let d_near = if last_row.is_finite() { last_row } else { d_goal };
        let limits = Limits {
            max_speed_mps: vmax,
            max_accel_mps2: accel,
            start_velocity: Vec2::new(input.heading_rad.cos(), input.heading_rad.sin()).scale(v0),
            reference_speed_mps: v_ref,
            speed_weight: p.speed_weight,
            lateral_weight: p.lateral_weight,
            progress_weight: p.progress_weight,
            goal_s_m: s_goal,
        };
        let mut prm = Prm::new(&tubes, &corridor, limits, start, &goals);

        // Samples: propagated nodes, the reference sample, random ones.
        let mut budget = p.samples;
        if p.propagate_nodes && input.dt_since_last_s >= 0.0 {
            for k in std::mem::take(&mut self.kept) {
                if budget == 0 {
                    break;
                }
                let t = k.t - input.dt_since_last_s;
                if t < MIN_EDGE_DT_S || t > horizon_s - MIN_EDGE_DT_S {
                    continue;
                }
                let (s, l) = corridor.frenet(k.p, k.s);
                if s < s0 {
                    continue;
                }
                budget -= 1;
                prm.insert(Node {
                    p: k.p,
                    t,
                    s,
                    l,
                    kind: Kind::Guard,
                });
            }
        }
        self.kept.clear();
        if budget > 0 {
            budget -= 1;
            let t = 0.5 * horizon_s;
            let s = (s0 + progress(v0, v_ref, accel, t)).min(s_goal);
            let (lo, hi) = corridor.lateral_range(s);
            let l = 0.0f64.clamp(lo.min(hi), hi.max(lo));
            prm.insert(Node {
                p: input.reference.path.frenet_to_xy(s, l),
                t,
                s,
                l,
                kind: Kind::Guard,
            });
        }
        for _ in 0..budget {
            if let Some(q) = self.sample(&corridor, input, s0, (d_near, d_goal), v0, horizon_s) {
                prm.insert(q);
            }
        }

        // Candidate paths, their classes, the cheapest per class.
        let paths = prm.paths(p.max_candidates.max(1));
        let times: Vec<f64> = (0..=h.steps).map(|k| k as f64 * h.dt_s).collect();
        let mut best: Vec<(HomotopyClass, f64, usize, Vec<Vec2>)> = Vec::new();
        for (i, path) in paths.iter().enumerate() {
            let nodes: Vec<(f64, Vec2)> = path.iter().map(|&n| (prm.nodes[n].t, prm.nodes[n].p)).collect();
            let lin = spline::linear_resample(&nodes, &times);
            let class = classify(&lin, input.obstacles, p.pass_threshold_rad);
            let cost = prm.path_cost(path);
            match best.iter_mut().find(|b| b.0 == class) {
                Some(b) if cost < b.1 => *b = (class, cost, i, lin),
                Some(_) => {}
                None => best.push((class, cost, i, lin)),
            }
        }
        best.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)));
        best.truncate(p.max_paths);

        // Smoothing and class ids.
        let mut trajectories = Vec::with_capacity(best.len());
        let mut ids: Vec<(HomotopyClass, u64)> = Vec::with_capacity(best.len());
        let mut on_paths: Vec<usize> = Vec::new();
        for (class, cost, i, lin) in best {
            let path = &paths[i];
            let nodes: Vec<(f64, Vec2)> = path.iter().map(|&n| (prm.nodes[n].t, prm.nodes[n].p)).collect();
            let s_hint: Vec<f64> = {
                let sn: Vec<(f64, Vec2)> = path
                    .iter()
                    .map(|&n| (prm.nodes[n].t, Vec2::new(prm.nodes[n].s, 0.0)))
                    .collect();
                spline::linear_resample(&sn, &times).iter().map(|v| v.x).collect()
            };
            // Spline attempts from the smoothest: through the nodes, then
            // through the linear path at closer and closer knots.
            // Where the linear path itself is outside the corridor or in a
            // tube (only possible next to a start that already is), the
            // spline need not be better.
            let lin_free: Vec<bool> = lin
                .iter()
                .enumerate()
                .map(|(k, q)| tubes.point_free(*q, times[k]))
                .collect();
            let lin_inside: Vec<bool> = lin
                .iter()
                .enumerate()
                .map(|(k, q)| corridor.contains(*q, s_hint[k]))
                .collect();
            let valid = |pts: &[Vec2]| {
                pts.iter().enumerate().skip(1).all(|(k, q)| {
                    q.x.is_finite()
                        && q.y.is_finite()
                        && (!lin_free[k] || tubes.point_free(*q, times[k]))
                        && (!lin_inside[k] || corridor.contains(*q, s_hint[k]))
                }) && classify(pts, input.obstacles, p.pass_threshold_rad) == class
            };
            let mut smoothed = None;
            let through_nodes = spline::spline_resample(&nodes, &times, p.spline_min_knot_gap_s);
            if valid(&through_nodes) {
                smoothed = Some(through_nodes);
            }
            let mut spacing = p.spline_knot_spacing_s;
            while smoothed.is_none() && spacing >= SPLINE_MIN_KNOT_SPACING_S {
                let pts = spline::spline_resample_uniform(&nodes, &times, spacing);
                if valid(&pts) {
                    smoothed = Some(pts);
                }
                spacing *= 0.5;
            }
            let (mut points, smoothed) = match smoothed {
                Some(pts) => (pts, true),
                None => (lin, false),
            };
            points[0] = input.start;
            let class_id = self.class_id(&class, &ids);
            ids.push((class.clone(), class_id));
            trajectories.push(GuidanceTrajectory {
                class_id,
                class,
                points,
                cost,
                smoothed,
            });
            on_paths.extend(path.iter().copied());
        }
        // Kept for the next cycle: the selected paths' nodes first, then the
        // rest of the graph, each once.
        let mut taken = vec![false; prm.nodes.len()];
        for n in on_paths.into_iter().chain(0..prm.nodes.len()) {
            let nd = prm.nodes[n];
            if !taken[n] && matches!(nd.kind, Kind::Guard | Kind::Connector) {
                taken[n] = true;
                self.kept.push(KeptNode {
                    p: nd.p,
                    t: nd.t,
                    s: nd.s,
                });
            }
        }
        self.classes = ids;
        GuidanceOutput {
            trajectories,
            nodes: prm.nodes.len(),
            guards: prm.nodes.iter().filter(|n| n.kind == Kind::Guard).count(),
            connectors: prm.links.len(),
            candidate_paths: paths.len(),
        }
    }

    /// The id of `class`: last cycle's id of the same topology unless this
    /// cycle already used it, else a fresh one.
    fn class_id(&mut self, class: &HomotopyClass, used: &[(HomotopyClass, u64)]) -> u64 {
        let old = self
            .classes
            .iter()
            .find(|(c, id)| c.same_topology(class) && !used.iter().any(|(_, u)| u == id));
        match old {
            Some((_, id)) => *id,
            None => {
                let id = self.next_id;
                self.next_id += 1;
                id
            }
        }
    }

    /// Collision-free goals across the road at `s_goal`, time `t`: one on
    /// the reference (its lateral offset clamped into the corridor), the
    /// others evenly across the corridor, edges included.
    fn goals(&self, reference: &Reference, corridor: &Corridor, tubes: &Tubes, s_goal: f64, t: f64) -> Vec<Node> {
        let (lo, hi) = corridor.lateral_range(s_goal);
        let n = self.params.goals_lateral.max(1);
        let lats: Vec<f64> = if hi <= lo {
            vec![0.5 * (lo + hi)]
        } else {
            let centre = 0.0f64.clamp(lo, hi);
            let mut v = vec![centre];
            if n == 2 {
                v.push(if hi - centre >= centre - lo { hi } else { lo });
            } else if n > 2 {
                let spread = (0..n - 1).map(|i| lo + (hi - lo) * i as f64 / (n - 2) as f64);
                v.extend(spread.filter(|l| (l - centre).abs() > GOAL_MIN_SPACING_M));
            }
            v
        };
        let path = &reference.path;
        lats.into_iter()
            .map(|l| Node {
                p: path.frenet_to_xy(s_goal, l),
                t,
                s: s_goal,
                l,
                kind: Kind::Goal,
            })
            .filter(|g| tubes.point_free(g.p, t))
            .collect()
    }

    /// A random sample: time in (0, T), arc length within what the ego can
    /// reach by then and from where it can still reach the goals, lateral
    /// offset across the shrunk corridor.
    fn sample(
        &mut self,
        corridor: &Corridor,
        input: &GuidanceInput,
        s0: f64,
        (d_near, d_far): (f64, f64),
        v0: f64,
        horizon_s: f64,
    ) -> Option<Node> {
        let p = &self.params;
        let (vmax, accel) = (p.max_speed_mps.max(0.0), p.max_accel_mps2.max(0.0));
        let t = self.rng.gen_range(MIN_EDGE_DT_S..horizon_s - MIN_EDGE_DT_S);
        let lo = progress(v0, 0.0, accel, t).max(d_near - vmax * (horizon_s - t));
        let hi = progress(v0, vmax, accel, t).min(d_far);
        let u: f64 = self.rng.gen();
        let w: f64 = self.rng.gen();
        if hi < lo {
            return None;
        }
        let s = s0 + lo + u * (hi - lo);
        let (llo, lhi) = corridor.lateral_range(s);
        if lhi < llo {
            return None;
        }
        let l = llo + w * (lhi - llo);
        Some(Node {
            p: input.reference.path.frenet_to_xy(s, l),
            t,
            s,
            l,
            kind: Kind::Guard,
        })
    }
}
