//! CLEAR-MOT (Bernardin and Stiefelhagen, "Evaluating Multiple Object
//! Tracking Performance: The CLEAR MOT Metrics", 2008) and the position and
//! velocity errors of matched tracks: tracks against reference objects,
//! frame by frame.
//!
//! Each frame: a reference object keeps the track it was matched to in the
//! previous frame while that track is still within `threshold_m`; the rest
//! are matched by least total distance within the threshold (the merge's
//! [`min_cost_matching`]). A reference object matched to another track than
//! before is an identity switch. Unmatched references are misses, unmatched
//! tracks false positives.
//!
//! - MOTA = 1 − (misses + false positives + switches) / references (can be
//!   negative);
//! - MOTP = mean distance of the matches, metres;
//! - RMSE of position and velocity over the matches;
//! - the velocity lag at set-off: when a reference that stood (below
//!   [`STILL_MPS`]) starts to move (at [`MOVING_MPS`] or more), the time
//!   until its matched track's velocity along the reference's reaches half
//!   the reference's speed, in [`LAG_BIN_S`] bins; a walker who stops again,
//!   leaves, or is not caught up with within the last bin's start counts in
//!   the last bin ("not caught up").
//!
//! Pure: ids and positions in, figures out; the caller decides what the
//! references are (the simulator's ground truth, labels).
use crate::merge::min_cost_matching;
use std::collections::BTreeMap;

/// One object of one frame, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotObject {
    /// Id (the reference's, or the track's).
    pub id: u32,
    /// Position, metres.
    pub position: [f64; 2],
    /// Velocity, m/s.
    pub velocity: [f64; 2],
}

/// Below this speed a reference stands, m/s.
pub const STILL_MPS: f64 = 0.2;
/// From this speed a reference that stood has set off, m/s.
pub const MOVING_MPS: f64 = 0.5;
/// Width of a set-off lag bin, seconds.
pub const LAG_BIN_S: f64 = 0.1;
/// Set-off lag bins; the last one holds lags of `(LAG_BINS - 1) · LAG_BIN_S`
/// (3 s) or more and the set-offs never caught up with.
pub const LAG_BINS: usize = 31;

/// The accumulated figures.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct MotSummary {
    /// Reference objects over all frames.
    pub references: u64,
    /// Matches over all frames.
    pub matches: u64,
    /// Unmatched references.
    pub misses: u64,
    /// Unmatched tracks.
    pub false_positives: u64,
    /// References matched to another track than in their previous match.
    pub id_switches: u64,
    /// Multiple-object tracking accuracy (NaN without references).
    pub mota: f64,
    /// Multiple-object tracking precision: mean match distance, metres
    /// (NaN without matches).
    pub motp_m: f64,
    /// Root-mean-square position error of the matches, metres.
    pub position_rmse_m: f64,
    /// Root-mean-square velocity error of the matches, m/s.
    pub velocity_rmse_mps: f64,
    /// Set-offs of references that stood.
    pub set_offs: u64,
    /// Their velocity lags, counted in [`LAG_BIN_S`] bins (see the module
    /// note).
    pub set_off_lag: [u32; LAG_BINS],
}

/// The CLEAR-MOT accumulator.
#[derive(Debug, Clone)]
pub struct ClearMot {
    threshold_m: f64,
    /// Reference id → the track id it was last matched to.
    last: BTreeMap<u32, u32>,
    s: MotSummary,
    distance_sum: f64,
    position_sq_sum: f64,
    velocity_sq_sum: f64,
    /// References seen standing, ready to set off.
    standing: std::collections::BTreeSet<u32>,
    /// References that set off and whose track has not caught up: the
    /// set-off time.
    set_off_at: BTreeMap<u32, f64>,
}

fn dist(a: &MotObject, b: &MotObject) -> f64 {
    (a.position[0] - b.position[0]).hypot(a.position[1] - b.position[1])
}

impl ClearMot {
    /// An accumulator matching within `threshold_m` metres.
    pub fn new(threshold_m: f64) -> Self {
        Self {
            threshold_m,
            last: BTreeMap::new(),
            s: MotSummary::default(),
            distance_sum: 0.0,
            position_sq_sum: 0.0,
            velocity_sq_sum: 0.0,
            standing: Default::default(),
            set_off_at: BTreeMap::new(),
        }
    }

    /// Takes in the frame at `t_s` seconds.
    pub fn frame(&mut self, t_s: f64, references: &[MotObject], tracks: &[MotObject]) {
        let thr = self.threshold_m;
        let mut pair: Vec<Option<usize>> = vec![None; references.len()];
        let mut taken = vec![false; tracks.len()];
        // Correspondences of the previous frame hold while within the threshold.
        for (r, reference) in references.iter().enumerate() {
            let Some(&id) = self.last.get(&reference.id) else {
                continue;
            };
            if let Some(t) = tracks.iter().position(|t| t.id == id) {
                if !taken[t] && dist(reference, &tracks[t]) <= thr {
                    pair[r] = Some(t);
                    taken[t] = true;
                }
            }
        }
        let free_r: Vec<usize> = (0..references.len()).filter(|r| pair[*r].is_none()).collect();
        let free_t: Vec<usize> = (0..tracks.len()).filter(|t| !taken[*t]).collect();
        let costs: Vec<Vec<Option<f64>>> = free_r
            .iter()
            .map(|&r| {
                free_t
                    .iter()
                    .map(|&t| {
                        let d = dist(&references[r], &tracks[t]);
                        (d <= thr).then_some(d - thr - 1e-9)
                    })
                    .collect()
            })
            .collect();
        for (i, m) in min_cost_matching(&costs).into_iter().enumerate() {
            if let Some(j) = m {
                let (r, t) = (free_r[i], free_t[j]);
                pair[r] = Some(t);
                taken[t] = true;
                if self.last.get(&references[r].id).is_some_and(|&id| id != tracks[t].id) {
                    self.s.id_switches += 1;
                }
            }
        }
        for (r, p) in pair.iter().enumerate() {
            let Some(t) = *p else {
                self.s.misses += 1;
                continue;
            };
            let (a, b) = (&references[r], &tracks[t]);
            self.last.insert(a.id, b.id);
            let d = dist(a, b);
            self.s.matches += 1;
            self.distance_sum += d;
            self.position_sq_sum += d * d;
            self.velocity_sq_sum += (a.velocity[0] - b.velocity[0]).powi(2) + (a.velocity[1] - b.velocity[1]).powi(2);
        }
        self.s.references += references.len() as u64;
        self.s.false_positives += taken.iter().filter(|t| !**t).count() as u64;
        for (r, p) in references.iter().zip(&pair) {
            self.set_off(t_s, r, p.map(|t| &tracks[t]));
        }
    }

    /// The set-off lag bookkeeping of `reference`, matched to `track`.
    fn set_off(&mut self, t_s: f64, reference: &MotObject, track: Option<&MotObject>) {
        let id = reference.id;
        let [vx, vy] = reference.velocity;
        let speed = vx.hypot(vy);
        if speed < STILL_MPS {
            if self.set_off_at.remove(&id).is_some() {
                self.s.set_off_lag[LAG_BINS - 1] += 1;
            }
            self.standing.insert(id);
            return;
        }
        if speed >= MOVING_MPS && self.standing.remove(&id) {
            self.s.set_offs += 1;
            self.set_off_at.insert(id, t_s);
        }
        let Some(&t0) = self.set_off_at.get(&id) else {
            return;
        };
        let along = track.map_or(0.0, |t| (t.velocity[0] * vx + t.velocity[1] * vy) / speed);
        let lag = t_s - t0;
        let bin = if along >= 0.5 * speed {
            ((lag / LAG_BIN_S + 1e-9).floor() as usize).min(LAG_BINS - 1)
        } else if lag >= (LAG_BINS - 1) as f64 * LAG_BIN_S {
            LAG_BINS - 1
        } else {
            return;
        };
        self.s.set_off_lag[bin] += 1;
        self.set_off_at.remove(&id);
    }

    /// The figures so far; set-offs still waiting for their track count as
    /// not caught up.
    pub fn summary(&self) -> MotSummary {
        let mut s = self.s;
        s.set_off_lag[LAG_BINS - 1] += self.set_off_at.len() as u32;
        let m = s.matches as f64;
        MotSummary {
            mota: 1.0 - (s.misses + s.false_positives + s.id_switches) as f64 / s.references as f64,
            motp_m: self.distance_sum / m,
            position_rmse_m: (self.position_sq_sum / m).sqrt(),
            velocity_rmse_mps: (self.velocity_sq_sum / m).sqrt(),
            ..s
        }
    }
}

impl MotSummary {
    /// The figures of several accumulations (runs) taken together: counts
    /// added, MOTA recomputed, MOTP and RMSE weighted by matches.
    pub fn pooled(parts: &[MotSummary]) -> MotSummary {
        let mut s = MotSummary::default();
        let (mut d, mut p2, mut v2) = (0.0, 0.0, 0.0);
        for q in parts {
            s.references += q.references;
            s.matches += q.matches;
            s.misses += q.misses;
            s.false_positives += q.false_positives;
            s.id_switches += q.id_switches;
            s.set_offs += q.set_offs;
            for (a, b) in s.set_off_lag.iter_mut().zip(q.set_off_lag) {
                *a += b;
            }
            if q.matches > 0 {
                let m = q.matches as f64;
                d += q.motp_m * m;
                p2 += q.position_rmse_m.powi(2) * m;
                v2 += q.velocity_rmse_mps.powi(2) * m;
            }
        }
        let m = s.matches as f64;
        MotSummary {
            mota: 1.0 - (s.misses + s.false_positives + s.id_switches) as f64 / s.references as f64,
            motp_m: d / m,
            position_rmse_m: (p2 / m).sqrt(),
            velocity_rmse_mps: (v2 / m).sqrt(),
            ..s
        }
    }
}

impl MotSummary {
    /// The `q` quantile of the set-off lags, seconds (the upper edge of its
    /// bin); `None` without set-offs or when it falls in the last bin (3 s or
    /// more, or never caught up).
    pub fn set_off_lag_quantile_s(&self, q: f64) -> Option<f64> {
        let n: u32 = self.set_off_lag.iter().sum();
        if n == 0 {
            return None;
        }
        let want = (q * n as f64).ceil().max(1.0) as u32;
        let mut seen = 0;
        for (i, c) in self.set_off_lag.iter().enumerate() {
            seen += c;
            if seen >= want {
                return (i < LAG_BINS - 1).then(|| (i + 1) as f64 * LAG_BIN_S);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(id: u32, x: f64, y: f64) -> MotObject {
        MotObject {
            id,
            position: [x, y],
            velocity: [1.0, 0.0],
        }
    }

    #[test]
    fn perfect_tracks_score_one_and_zero_error() {
        let mut m = ClearMot::new(2.0);
        for k in 0..10 {
            let x = k as f64 * 0.1;
            m.frame(0.0, &[at(1, x, 0.0), at(2, x, 5.0)], &[at(11, x, 0.0), at(12, x, 5.0)]);
        }
        let s = m.summary();
        assert_eq!(
            (s.references, s.matches, s.misses, s.false_positives, s.id_switches),
            (20, 20, 0, 0, 0)
        );
        assert_eq!(s.mota, 1.0);
        assert_eq!(s.motp_m, 0.0);
        assert_eq!(s.velocity_rmse_mps, 0.0);
    }

    #[test]
    fn misses_false_positives_and_a_switch_are_counted() {
        let mut m = ClearMot::new(2.0);
        // Frame 1: one reference tracked, a ghost far away.
        m.frame(0.0, &[at(1, 0.0, 0.0)], &[at(11, 0.5, 0.0), at(99, 30.0, 0.0)]);
        // Frame 2: the track is lost, another picks the reference up: a switch.
        m.frame(0.0, &[at(1, 0.1, 0.0)], &[at(12, 0.1, 0.3)]);
        // Frame 3: a second reference nobody tracks: a miss.
        m.frame(0.0, &[at(1, 0.2, 0.0), at(2, 10.0, 0.0)], &[at(12, 0.2, 0.0)]);
        let s = m.summary();
        assert_eq!(s.references, 4);
        assert_eq!(s.matches, 3);
        assert_eq!(s.misses, 1);
        assert_eq!(s.false_positives, 1);
        assert_eq!(s.id_switches, 1);
        assert!((s.mota - (1.0 - 3.0 / 4.0)).abs() < 1e-12);
        assert!((s.motp_m - (0.5 + 0.3 + 0.0) / 3.0).abs() < 1e-12);
        assert!((s.position_rmse_m - ((0.25 + 0.09) / 3.0f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn a_held_correspondence_wins_over_a_closer_newcomer() {
        // The reference stays with its track while within the threshold,
        // even when another track comes closer: no switch.
        let mut m = ClearMot::new(2.0);
        m.frame(0.0, &[at(1, 0.0, 0.0)], &[at(11, 0.0, 0.0)]);
        m.frame(0.0, &[at(1, 0.0, 0.0)], &[at(11, 1.5, 0.0), at(12, 0.1, 0.0)]);
        let s = m.summary();
        assert_eq!(s.id_switches, 0);
        assert_eq!(s.false_positives, 1);
        assert!((s.motp_m - 0.75).abs() < 1e-12);
    }

    #[test]
    fn beyond_the_threshold_is_a_miss_and_a_false_positive() {
        let mut m = ClearMot::new(1.0);
        m.frame(0.0, &[at(1, 0.0, 0.0)], &[at(11, 1.5, 0.0)]);
        let s = m.summary();
        assert_eq!((s.matches, s.misses, s.false_positives), (0, 1, 1));
        assert_eq!(s.mota, -1.0);
        assert!(s.motp_m.is_nan());
    }

    /// A walker stands, sets off at 1.4 m/s at 0.5 s; its track's velocity
    /// ramps up by 0.3 m/s a frame and reaches half the walker's speed
    /// (0.7 m/s) 0.2 s after the set-off: the 0.2–0.3 s bin. A second
    /// walker sets off and stops again before its track moves: not caught
    /// up. One who is first seen walking has no set-off.
    #[test]
    fn the_velocity_lag_at_set_off_is_binned() {
        let obj = |id: u32, x: f64, vx: f64| MotObject {
            id,
            position: [x, 0.0],
            velocity: [vx, 0.0],
        };
        let mut m = ClearMot::new(2.0);
        for k in 0..12 {
            let t = 0.1 * k as f64;
            let moving = k >= 5;
            let v = if moving { 1.4 } else { 0.0 };
            let track_v = if moving { 0.3 * (k - 4) as f64 } else { 0.0 };
            // Walker 2 walks only in frames 5..=7; walker 3 always walks.
            let v2 = if (5..=7).contains(&k) { 1.4 } else { 0.0 };
            m.frame(
                t,
                &[obj(1, 0.0, v), obj(2, 10.0, v2), obj(3, 20.0, 1.0)],
                &[obj(11, 0.0, track_v), obj(12, 10.0, 0.0), obj(13, 20.0, 1.0)],
            );
        }
        let s = m.summary();
        assert_eq!(s.set_offs, 2);
        let mut want = [0; LAG_BINS];
        want[2] = 1;
        want[LAG_BINS - 1] = 1;
        assert_eq!(s.set_off_lag, want);
        assert!((s.set_off_lag_quantile_s(0.5).unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(s.set_off_lag_quantile_s(0.9), None);
        let pooled = MotSummary::pooled(&[s, s]);
        assert_eq!((pooled.set_offs, pooled.set_off_lag[2]), (4, 2));
    }

    #[test]
    fn pooled_runs_give_the_figures_of_one_long_run() {
        let frames = |m: &mut ClearMot, x0: f64| {
            m.frame(0.0, &[at(1, x0, 0.0)], &[at(11, x0 + 0.4, 0.0)]);
            m.frame(0.1, &[at(1, x0, 0.0), at(2, x0, 9.0)], &[at(11, x0 + 0.2, 0.0)]);
        };
        let (mut a, mut b, mut both) = (ClearMot::new(2.0), ClearMot::new(2.0), ClearMot::new(2.0));
        frames(&mut a, 0.0);
        frames(&mut b, 100.0);
        frames(&mut both, 0.0);
        frames(&mut both, 100.0);
        let p = MotSummary::pooled(&[a.summary(), b.summary()]);
        let w = both.summary();
        assert_eq!(
            (p.references, p.matches, p.misses, p.false_positives),
            (w.references, w.matches, w.misses, w.false_positives)
        );
        for (x, y) in [
            (p.mota, w.mota),
            (p.motp_m, w.motp_m),
            (p.position_rmse_m, w.position_rmse_m),
        ] {
            assert!((x - y).abs() < 1e-12, "{x} vs {y}");
        }
    }
}
