//! The detector/cluster merge: the detector's boxes and the LiDAR clusters of
//! one frame in, one list of objects out, each object once.
//!
//! - **Association**: a detection and a cluster are paired when their
//!   bird's-eye-view centres lie within the gate of the detection's class
//!   (`[perception.merge]`); among the admitted pairs the matching of least
//!   total `distance - gate` is taken. As in de Groot et al. (Sec.
//!   "Perception"), it is solved as a minimum-cost flow by successive
//!   shortest paths ([`min_cost_matching`]). A pair costs less the closer it
//!   is, and an unmatched detection or cluster costs nothing, so a pair is
//!   only taken when it lowers the total: the same rule as the tracker's
//!   "unmatched" column costing the gate.
//! - **Rules**: a matched object is the detection (class, size, yaw and
//!   position), since a learned box covers the whole object and a cluster
//!   of a car or cyclist sees only its near surfaces; but a matched
//!   pedestrian takes its cluster's centre: a walker's cluster wraps its
//!   visible half and the shape stage corrects its centre by π r / 4, a few
//!   centimetres off, where the detector's box is off by its noise
//!   (σ = 0.15 m per axis on the simulated one). An unmatched detection is kept
//!   (the detector can see an object with few returns). An unmatched cluster
//!   becomes an [`ObjectClass::Unknown`] with its own geometry (something is
//!   there, but nothing says what).
//!
//! Deterministic: the same inputs give the same output, in detection order
//! then cluster order.
use crate::track::Measurement;
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use tandem_types::ObjectClass;

/// `[perception.merge]`: the centre-distance gates between a detection and a
/// cluster, per class of the detection (the detector's class is the one
/// trusted; a cluster's comes from its size alone).
///
/// Chosen a priori, not tuned: each gate is the detector's position error
/// (σ = 0.15 m per axis, `sim.sensors.detector.position_noise_m`; the 2-D
/// error exceeds 3σ = 0.45 m 1 % of the time) plus half the extent of the
/// class that a cluster may miss, since a cluster's centre lies on the
/// surfaces it sees. Too tight a gate leaves an object twice (the detection
/// and an unknown cluster beside it), which the planner survives; too wide a
/// gate lets a detection swallow a neighbour's cluster, which loses an
/// obstacle. Hence per class, and no wider than the class needs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MergeParams {
    /// Gate of a car detection, metres (1.35: half a 1.8 m car width, the
    /// side a cluster may miss, plus 0.45).
    pub max_distance_car_m: f64,
    /// Gate of a cyclist detection, metres (1.35: half a 1.8 m bicycle
    /// seen end on, with no corrector to restore it, plus 0.45).
    pub max_distance_bicycle_m: f64,
    /// Gate of a pedestrian detection, metres (0.75: a 0.3 m shoulder
    /// half-width plus 0.45).
    pub max_distance_pedestrian_m: f64,
    /// Gate of any other detection (barrier, cone, wall, unknown), metres
    /// (1.45: half a 2 m barrier seen end on plus 0.45).
    pub max_distance_other_m: f64,
    /// A detector frame merges with a scan that ends within this time of
    /// it, seconds (0.05: half the 10 Hz period, so each scan meets at most
    /// the one frame of its own revolution).
    pub max_time_offset_s: f64,
}

impl MergeParams {
    /// The gate of a detection of `class`, metres.
    pub fn gate(&self, class: ObjectClass) -> f64 {
        match class {
            ObjectClass::Car => self.max_distance_car_m,
            ObjectClass::Cyclist => self.max_distance_bicycle_m,
            ObjectClass::Pedestrian => self.max_distance_pedestrian_m,
            _ => self.max_distance_other_m,
        }
    }
}

/// Where a merged object comes from (indices into the inputs of [`merge`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// A detection and the cluster it matched.
    Matched {
        /// Index of the detection.
        detection: usize,
        /// Index of the cluster.
        cluster: usize,
    },
    /// A detection no cluster matched.
    Detection(usize),
    /// A cluster no detection matched.
    Cluster(usize),
}

/// One object of the merged frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Merged {
    /// The object, in the frame of the inputs.
    pub measurement: Measurement,
    /// What it was made of.
    pub source: Source,
}

/// Merges one frame's detections with its clusters (both in the same frame):
/// matched and unmatched detections in detection order, then the unmatched
/// clusters in cluster order, as [`ObjectClass::Unknown`].
pub fn merge(detections: &[Measurement], clusters: &[Measurement], p: &MergeParams) -> Vec<Merged> {
    let costs: Vec<Vec<Option<f64>>> = detections
        .iter()
        .map(|d| {
            let gate = p.gate(d.class);
            clusters
                .iter()
                .map(|c| {
                    let dist = (d.position[0] - c.position[0]).hypot(d.position[1] - c.position[1]);
                    // NaN positions fail the comparison: never admitted.
                    (dist <= gate).then_some(dist - gate)
                })
                .collect()
        })
        .collect();
    let pairs = min_cost_matching(&costs);
    let mut matched = vec![false; clusters.len()];
    let mut out = Vec::with_capacity(detections.len() + clusters.len());
    for (i, (d, pair)) in detections.iter().zip(&pairs).enumerate() {
        let source = match *pair {
            Some(j) => {
                matched[j] = true;
                Source::Matched {
                    detection: i,
                    cluster: j,
                }
            }
            None => Source::Detection(i),
        };
        out.push(Merged {
            measurement: matched_measurement(d, pair.map(|j| &clusters[j])),
            source,
        });
    }
    for (j, c) in clusters.iter().enumerate().filter(|(j, _)| !matched[*j]) {
        out.push(Merged {
            measurement: Measurement {
                class: ObjectClass::Unknown,
                ..*c
            },
            source: Source::Cluster(j),
        });
    }
    out
}

/// A detection with the cluster it matched: the detection, except that a
/// pedestrian sits where its cluster is (with the cluster's position noise).
fn matched_measurement(d: &Measurement, cluster: Option<&Measurement>) -> Measurement {
    match cluster {
        Some(c) if d.class == ObjectClass::Pedestrian => Measurement {
            position: c.position,
            sigma_m: c.sigma_m,
            ..*d
        },
        _ => *d,
    }
}

/// The partial matching of least total cost between left nodes (rows) and
/// right nodes (columns): for each left node, its right node.
///
/// `costs[i][j]` is the cost of pairing left `i` with right `j`; `None`, NaN
/// or an infinite cost is not admissible, and a missing entry (a row shorter
/// than the longest) is `None`. Unmatched nodes cost nothing, so only pairs
/// of negative cost are ever worth taking: a pair costing 0 stays apart.
///
/// Minimum-cost flow by successive shortest paths on source → left → right
/// → sink with unit capacities: Bellman–Ford once for the first potentials,
/// then Dijkstra on the reduced costs (Johnson), augmenting while the
/// cheapest augmenting path has negative cost. The flow's cost falls by ever
/// smaller steps as it grows, so stopping at the first path that does not
/// pay gives the least cost over every flow size. Each path is one Dijkstra
/// run with a binary heap, stopped at the sink: O(k·E·log V) for k pairs, E
/// admissible pairs and V nodes.
///
/// Deterministic: among equally short paths, the one through the lowest
/// node indices is found first (nodes are settled in index order on ties).
pub fn min_cost_matching(costs: &[Vec<Option<f64>>]) -> Vec<Option<usize>> {
    let (n, m) = (costs.len(), costs.iter().map(Vec::len).max().unwrap_or(0));
    // Nodes: source 0, left 1..=n, right n+1..=n+m, sink n+m+1.
    let (source, sink) = (0, n + m + 1);
    let mut g = Graph::new(n + m + 2);
    for i in 0..n {
        g.add_edge(source, 1 + i, 0.0);
    }
    let mut pairs = Vec::new();
    for (i, row) in costs.iter().enumerate() {
        for (j, c) in row.iter().enumerate() {
            // A pair that costs 0 or more never lowers the total: left out.
            if let Some(c) = c.filter(|c| c.is_finite() && *c < 0.0) {
                pairs.push((i, j, g.add_edge(1 + i, 1 + n + j, c)));
            }
        }
    }
    for j in 0..m {
        g.add_edge(1 + n + j, sink, 0.0);
    }
    // The first graph has negative edges but no cycle: Bellman–Ford gives
    // potentials that make every reduced cost non-negative for Dijkstra.
    let mut potential: Vec<f64> = g
        .bellman_ford(source)
        .into_iter()
        .map(|d| if d.is_finite() { d } else { 0.0 })
        .collect();
    loop {
        let (dist, pred) = g.dijkstra(source, sink, &potential);
        let d = dist[sink];
        // The path's cost in the original costs; none left, or none that pays.
        if d.is_infinite() || d + potential[sink] - potential[source] >= 0.0 {
            break;
        }
        // Capped at the sink's distance (nodes beyond it were not settled),
        // every reduced cost stays non-negative.
        for (p, dv) in potential.iter_mut().zip(&dist) {
            *p += dv.min(d);
        }
        let mut v = sink;
        while let Some(e) = pred[v] {
            g.push(e);
            v = g.edges[e].from;
        }
    }
    let mut matching = vec![None; n];
    for (i, j, e) in pairs {
        if g.edges[e].cap == 0 {
            matching[i] = Some(j);
        }
    }
    matching
}

/// A residual edge; edge `e ^ 1` is the reverse of edge `e`.
#[derive(Debug, Clone, Copy)]
struct Edge {
    from: usize,
    to: usize,
    cap: u32,
    cost: f64,
}

/// A flow network as residual edges.
#[derive(Debug)]
struct Graph {
    edges: Vec<Edge>,
    out: Vec<Vec<usize>>,
}

impl Graph {
    fn new(nodes: usize) -> Self {
        Self {
            edges: Vec::new(),
            out: vec![Vec::new(); nodes],
        }
    }

    /// Adds `from → to` of capacity 1 and its empty reverse; returns its id.
    fn add_edge(&mut self, from: usize, to: usize, cost: f64) -> usize {
        let id = self.edges.len();
        self.edges.push(Edge { from, to, cap: 1, cost });
        self.edges.push(Edge {
            from: to,
            to: from,
            cap: 0,
            cost: -cost,
        });
        self.out[from].push(id);
        self.out[to].push(id + 1);
        id
    }

    /// One unit of flow along edge `e`.
    fn push(&mut self, e: usize) {
        self.edges[e].cap -= 1;
        self.edges[e ^ 1].cap += 1;
    }

    /// Shortest distances from `s` over edges with capacity (infinite when
    /// unreachable); the graph must have no negative cycle. Edges added in
    /// layer order make one pass enough, and the second confirms it.
    fn bellman_ford(&self, s: usize) -> Vec<f64> {
        let mut dist = vec![f64::INFINITY; self.out.len()];
        dist[s] = 0.0;
        for _ in 0..self.out.len() {
            let mut changed = false;
            for e in self.edges.iter().filter(|e| e.cap > 0) {
                let d = dist[e.from] + e.cost;
                if d < dist[e.to] {
                    dist[e.to] = d;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        dist
    }

    /// Shortest distances from `s` in the reduced costs `cost + p[from] -
    /// p[to]` (non-negative up to rounding) and the edge reaching each node,
    /// exact up to `t`'s: nodes are settled nearest first (the lowest index
    /// on ties) until `t` is.
    fn dijkstra(&self, s: usize, t: usize, p: &[f64]) -> (Vec<f64>, Vec<Option<usize>>) {
        let nodes = self.out.len();
        let mut dist = vec![f64::INFINITY; nodes];
        let mut pred = vec![None; nodes];
        let mut done = vec![false; nodes];
        let mut queue = BinaryHeap::from([Queued { dist: 0.0, node: s }]);
        dist[s] = 0.0;
        while let Some(Queued { node: u, .. }) = queue.pop() {
            // Stale entries of a node already settled are skipped.
            if std::mem::replace(&mut done[u], true) {
                continue;
            }
            if u == t {
                break;
            }
            for &e in &self.out[u] {
                let Edge { to, cap, cost, .. } = self.edges[e];
                // Settled nodes stay settled, so rounding cannot make a loop.
                if cap == 0 || done[to] {
                    continue;
                }
                let d = dist[u] + cost + p[u] - p[to];
                if d < dist[to] {
                    dist[to] = d;
                    pred[to] = Some(e);
                    queue.push(Queued { dist: d, node: to });
                }
            }
        }
        (dist, pred)
    }
}

/// A node waiting in Dijkstra's queue; the max-heap pops the least
/// distance, then the lowest node.
#[derive(Debug, Clone, Copy)]
struct Queued {
    dist: f64,
    node: usize,
}

impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        other.dist.total_cmp(&self.dist).then(other.node.cmp(&self.node))
    }
}

impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Queued {}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn params() -> MergeParams {
        crate::configured().merge
    }

    fn object(class: ObjectClass, x: f64, y: f64) -> Measurement {
        Measurement {
            class,
            position: [x, y],
            size: [4.5, 1.8, 1.5],
            yaw: 0.3,
            sigma_m: 0.15,
        }
    }

    /// Total cost of a matching, after checking it is one: each right node at
    /// most once, every pair admissible.
    fn total(costs: &[Vec<Option<f64>>], matching: &[Option<usize>]) -> f64 {
        assert_eq!(matching.len(), costs.len());
        let mut used = std::collections::BTreeSet::new();
        let mut sum = 0.0;
        for (i, j) in matching.iter().enumerate().filter_map(|(i, j)| j.map(|j| (i, j))) {
            assert!(used.insert(j), "right {j} matched twice: {matching:?}");
            let c = costs[i][j].filter(|c| c.is_finite());
            sum += c.unwrap_or_else(|| panic!("({i}, {j}) is not admissible: {matching:?}"));
        }
        sum
    }

    /// The least total over every partial matching of rows `i..`, by
    /// enumeration: row `i` unmatched, or matched to each free column.
    fn brute_force(costs: &[Vec<Option<f64>>], i: usize, used: &mut Vec<bool>) -> f64 {
        if i == costs.len() {
            return 0.0;
        }
        let mut best = brute_force(costs, i + 1, used);
        for (j, c) in costs[i].iter().enumerate() {
            if let Some(c) = c.filter(|c| c.is_finite()) {
                if !used[j] {
                    used[j] = true;
                    best = best.min(c + brute_force(costs, i + 1, used));
                    used[j] = false;
                }
            }
        }
        best
    }

    /// Entries with inadmissible ones, NaN, and small integers for ties.
    fn entry() -> impl Strategy<Value = Option<f64>> {
        prop_oneof![
            2 => Just(None),
            1 => Just(Some(f64::NAN)),
            4 => (-10.0..10.0).prop_map(Some),
            3 => (-3i32..=3).prop_map(|k| Some(f64::from(k))),
        ]
    }

    fn matrix() -> impl Strategy<Value = Vec<Vec<Option<f64>>>> {
        (0usize..=5, 0usize..=5)
            .prop_flat_map(|(n, m)| proptest::collection::vec(proptest::collection::vec(entry(), m), n))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        #[test]
        fn the_matching_is_as_cheap_as_the_best_of_all_partial_matchings(costs in matrix()) {
            let m = costs.first().map_or(0, Vec::len);
            let best = brute_force(&costs, 0, &mut vec![false; m]);
            let got = total(&costs, &min_cost_matching(&costs));
            prop_assert!((got - best).abs() <= 1e-9, "{costs:?}: {got} against {best}");
        }
    }

    #[test]
    fn empty_sides_match_nothing() {
        assert_eq!(min_cost_matching(&[]), Vec::<Option<usize>>::new());
        assert_eq!(min_cost_matching(&[vec![], vec![]]), vec![None, None]);
        assert_eq!(min_cost_matching(&[vec![None, Some(f64::NAN), Some(1.0)]]), vec![None]);
        let p = params();
        let car = object(ObjectClass::Car, 1.0, 2.0);
        assert!(merge(&[], &[], &p).is_empty());
        let only_detections = merge(&[car], &[], &p);
        assert_eq!(only_detections[0].source, Source::Detection(0));
        let only_clusters = merge(&[], &[car], &p);
        assert_eq!(only_clusters[0].source, Source::Cluster(0));
    }

    #[test]
    fn ties_go_to_the_lowest_indices() {
        let c = Some(-1.0);
        assert_eq!(min_cost_matching(&[vec![c, c], vec![c, c]]), vec![Some(0), Some(1)]);
        assert_eq!(
            min_cost_matching(&[vec![c, c], vec![c, c], vec![c, c]]),
            vec![Some(0), Some(1), None]
        );
    }

    #[test]
    fn the_crossed_assignment_beats_the_greedy_one() {
        // The nearest pair is detection 0 and cluster 0 (0.5 m: cost -0.85
        // at the 1.35 m car gate), but it leaves detection 1 beyond the gate
        // of cluster 1. The crossed pairs (0.9 m and 0.8 m: -0.45 - 0.55)
        // merge both and cost less.
        let p = params();
        assert_eq!(
            p.max_distance_car_m, 1.35,
            "the distances below assume the shipped gate"
        );
        let detections = [object(ObjectClass::Car, 0.0, 0.0), object(ObjectClass::Car, 1.3, 0.0)];
        let clusters = [object(ObjectClass::Car, 0.5, 0.0), object(ObjectClass::Car, -0.9, 0.0)];
        let sources: Vec<Source> = merge(&detections, &clusters, &p).iter().map(|m| m.source).collect();
        assert_eq!(
            sources,
            [
                Source::Matched {
                    detection: 0,
                    cluster: 1
                },
                Source::Matched {
                    detection: 1,
                    cluster: 0
                },
            ]
        );
        // The solver on its own: greedy takes -3 then nothing, the optimum
        // is -2 - 2.
        let costs = [vec![Some(-3.0), Some(-2.0)], vec![Some(-2.0), None]];
        assert_eq!(min_cost_matching(&costs), vec![Some(1), Some(0)]);
    }

    #[test]
    fn a_pair_beyond_the_gate_stays_unmatched() {
        let p = params();
        let walker = object(ObjectClass::Pedestrian, 10.0, 0.0);
        let near = object(ObjectClass::Unknown, 10.0 + 0.9 * p.max_distance_pedestrian_m, 0.0);
        let far = object(ObjectClass::Unknown, 10.0 + 1.1 * p.max_distance_pedestrian_m, 0.0);
        let sources = |c: Measurement| -> Vec<Source> { merge(&[walker], &[c], &p).iter().map(|m| m.source).collect() };
        assert_eq!(
            sources(near),
            [Source::Matched {
                detection: 0,
                cluster: 0
            }]
        );
        assert_eq!(sources(far), [Source::Detection(0), Source::Cluster(0)]);
        // The same distance is within a car's gate: the gate is the detection's.
        let car = Measurement {
            class: ObjectClass::Car,
            ..walker
        };
        assert!(matches!(merge(&[car], &[far], &p)[0].source, Source::Matched { .. }));
        // A NaN position is never admitted.
        let lost = object(ObjectClass::Unknown, f64::NAN, 0.0);
        assert_eq!(merge(&[walker], &[lost], &p).len(), 2);
    }

    #[test]
    fn matched_objects_are_the_detection_and_lone_clusters_are_unknown() {
        let p = params();
        let detection = Measurement {
            class: ObjectClass::Cyclist,
            position: [5.0, 1.0],
            size: [1.8, 0.6, 1.7],
            yaw: 1.2,
            sigma_m: 0.15,
        };
        // The cluster of the cyclist: only its near wheel seen, sized as a
        // pedestrian by the shape stage.
        let seen = Measurement {
            class: ObjectClass::Pedestrian,
            position: [5.0, 0.3],
            size: [0.6, 0.6, 1.7],
            yaw: 0.0,
            sigma_m: 0.15,
        };
        let lone = Measurement {
            class: ObjectClass::Car,
            position: [20.0, -4.0],
            size: [4.4, 1.9, 1.4],
            yaw: -0.4,
            sigma_m: 0.15,
        };
        let out = merge(&[detection], &[seen, lone], &p);
        assert_eq!(out.len(), 2, "{out:?}");
        assert_eq!(
            out[0],
            Merged {
                measurement: detection,
                source: Source::Matched {
                    detection: 0,
                    cluster: 0
                }
            }
        );
        let unknown = Measurement {
            class: ObjectClass::Unknown,
            ..lone
        };
        assert_eq!(
            out[1],
            Merged {
                measurement: unknown,
                source: Source::Cluster(1)
            }
        );
        // A detection without a cluster is kept as it is.
        let out = merge(&[detection], &[lone], &p);
        assert_eq!(out[0].measurement, detection);
        assert_eq!(out[0].source, Source::Detection(0));
        // A matched pedestrian keeps its class, size and yaw, at its
        // cluster's centre and with the cluster's position noise.
        let walker = Measurement {
            class: ObjectClass::Pedestrian,
            position: [8.0, 2.0],
            size: [0.6, 0.6, 1.75],
            yaw: 0.3,
            sigma_m: 0.15,
        };
        let cluster = Measurement {
            class: ObjectClass::Unknown,
            position: [8.2, 1.9],
            size: [0.5, 0.4, 1.6],
            yaw: 0.0,
            sigma_m: 0.08,
        };
        let out = merge(&[walker], &[cluster], &p);
        assert_eq!(out.len(), 1);
        assert_eq!(
            out[0].measurement,
            Measurement {
                position: [8.2, 1.9],
                sigma_m: 0.08,
                ..walker
            }
        );
    }

    #[test]
    fn the_same_frame_gives_the_same_merge_in_input_order() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let classes = [
            ObjectClass::Car,
            ObjectClass::Pedestrian,
            ObjectClass::Cyclist,
            ObjectClass::Cone,
        ];
        let mut random = |k: usize| -> Vec<Measurement> {
            (0..k)
                .map(|_| {
                    let class = classes[rng.gen_range(0..classes.len())];
                    object(class, rng.gen_range(0.0..30.0), rng.gen_range(-10.0..10.0))
                })
                .collect()
        };
        let (detections, clusters) = (random(150), random(200));
        let a = merge(&detections, &clusters, &params());
        assert_eq!(a, merge(&detections, &clusters, &params()));
        // Every input once, detections first in their order, then clusters.
        let mut seen_clusters = vec![0; clusters.len()];
        for (k, m) in a.iter().enumerate() {
            match m.source {
                Source::Matched { detection, cluster } => {
                    assert_eq!(detection, k);
                    seen_clusters[cluster] += 1;
                }
                Source::Detection(d) => assert_eq!(d, k),
                Source::Cluster(c) => {
                    assert!(k >= detections.len());
                    seen_clusters[c] += 1;
                }
            }
        }
        assert!(seen_clusters.iter().all(|n| *n == 1), "{seen_clusters:?}");
        let unmatched: Vec<usize> = a
            .iter()
            .filter_map(|m| match m.source {
                Source::Cluster(c) => Some(c),
                _ => None,
            })
            .collect();
        assert!(unmatched.windows(2).all(|w| w[0] < w[1]), "{unmatched:?}");
    }
}
