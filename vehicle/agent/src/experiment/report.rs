//! Experiment results: the CSV of every run and the Table I summary.
use super::escape::Escape;
use super::run::{CollisionRecord, RunResult};
use std::fmt::Write;
use tandem_common::stats::quantile;
use tandem_perception::mot::MotSummary;

/// One row of the table: a planner at one pedestrian count.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// Planner.
    pub planner: String,
    /// Pedestrians.
    pub pedestrians: usize,
    /// Runs.
    pub runs: usize,
    /// Task duration over the runs that reached the goal: mean, s.
    pub duration_mean_s: f64,
    /// Task duration: standard deviation, s.
    pub duration_std_s: f64,
    /// Runs with at least one collision.
    pub collisions: usize,
    /// Runs with a collision while the ego was moving.
    pub collisions_moving: usize,
    /// Runs with a contact some manoeuvre along the lane would have
    /// escaped from the object's set-off on ([`Escape`](super::escape::Escape)).
    pub collisions_avoidable: usize,
    /// Runs with such an avoidable contact while the ego was moving.
    pub collisions_moving_avoidable: usize,
    /// Runs that did not reach the goal in time.
    pub timeouts: usize,
    /// Average velocity, mean over runs, m/s.
    pub avg_speed_mps: f64,
    /// Smallest ego–pedestrian distance over all runs, m.
    pub min_pedestrian_distance_m: f64,
    /// Planner cycle wall time over all cycles: median, ms.
    pub planner_p50_ms: f64,
    /// Planner cycle wall time: 99th percentile, ms.
    pub planner_p99_ms: f64,
    /// Cycles ending in the braking trajectory.
    pub braking_cycles: usize,
    /// Cycles the fallback planner was chosen.
    pub fallback_cycles: usize,
}

/// Summaries per (planner, pedestrians), in the order first seen.
pub fn summarise(runs: &[RunResult]) -> Vec<Summary> {
    let mut keys: Vec<(String, usize)> = Vec::new();
    for r in runs {
        let k = (r.planner.clone(), r.pedestrians);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|(planner, peds)| {
            let rs: Vec<&RunResult> = runs
                .iter()
                .filter(|r| r.planner == planner && r.pedestrians == peds)
                .collect();
            let d: Vec<f64> = rs.iter().filter(|r| r.reached).map(|r| r.duration_s).collect();
            let mean = if d.is_empty() {
                f64::NAN
            } else {
                d.iter().sum::<f64>() / d.len() as f64
            };
            let std = if d.len() < 2 {
                0.0
            } else {
                (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt()
            };
            let mut times: Vec<f64> = rs.iter().flat_map(|r| r.planner_ms.iter().copied()).collect();
            times.sort_by(f64::total_cmp);
            Summary {
                planner,
                pedestrians: peds,
                runs: rs.len(),
                duration_mean_s: mean,
                duration_std_s: std,
                collisions: rs.iter().filter(|r| r.collisions > 0).count(),
                collisions_moving: rs.iter().filter(|r| r.contacts.iter().any(|c| c.moving)).count(),
                collisions_avoidable: rs.iter().filter(|r| r.contacts.iter().any(avoidable)).count(),
                collisions_moving_avoidable: rs
                    .iter()
                    .filter(|r| r.contacts.iter().any(|c| c.moving && avoidable(c)))
                    .count(),
                timeouts: rs.iter().filter(|r| !r.reached).count(),
                avg_speed_mps: rs.iter().map(|r| r.avg_speed_mps).sum::<f64>() / rs.len().max(1) as f64,
                min_pedestrian_distance_m: rs
                    .iter()
                    .map(|r| r.min_pedestrian_distance_m)
                    .fold(f64::INFINITY, f64::min),
                planner_p50_ms: quantile(&times, 0.5),
                planner_p99_ms: quantile(&times, 0.99),
                braking_cycles: rs.iter().map(|r| r.braking_cycles).sum(),
                fallback_cycles: rs.iter().map(|r| r.fallback_cycles).sum(),
            }
        })
        .collect()
}

/// Avoidable: some manoeuvre escaped it (unclassified contacts count as
/// avoidable, so a missing track never flatters the planner).
fn avoidable(c: &CollisionRecord) -> bool {
    c.escape != Escape::None
}

/// Every run as CSV.
pub fn runs_csv(runs: &[RunResult]) -> String {
    let mut s = String::from(
        "planner,pedestrians,seed,duration_s,reached,collisions,first_collision_t_s,first_collision_ego_speed_mps,avg_speed_mps,min_pedestrian_distance_m,planner_p50_ms,planner_p99_ms,planner_max_ms,cycles,braking_cycles,committed_cycles,fallback_cycles,max_chosen_slack_m,first_collision_moving,first_collision_output,first_collision_homotopy_class,first_collision_prediction_error_m,compute_delay,autonomy_inputs,mota,motp_m,id_switches,ped_position_rmse_m,ped_velocity_rmse_mps,localization_lateral_rms_m,localization_lateral_max_m,localization_yaw_rms_deg,localization_lost_s\n",
    );
    let untracked = MotSummary {
        mota: f64::NAN,
        motp_m: f64::NAN,
        position_rmse_m: f64::NAN,
        velocity_rmse_mps: f64::NAN,
        ..MotSummary::default()
    };
    for r in runs {
        let first = r.contacts.first();
        let t = r.tracking.unwrap_or(untracked);
        let _ = writeln!(
            s,
            "{},{},{},{:.3},{},{},{:.2},{:.2},{:.3},{:.3},{:.3},{:.3},{:.3},{},{},{},{},{:.4},{},{},{},{:.2},{},{},{:.3},{:.3},{},{:.3},{:.3},{:.4},{:.4},{:.3},{:.2}",
            r.planner,
            r.pedestrians,
            r.seed,
            r.duration_s,
            r.reached,
            r.collisions,
            r.first_collision_t_s,
            r.first_collision_ego_speed_mps,
            r.avg_speed_mps,
            r.min_pedestrian_distance_m,
            r.planner_p50_ms,
            r.planner_p99_ms,
            r.planner_max_ms,
            r.cycles,
            r.braking_cycles,
            r.committed_cycles,
            r.fallback_cycles,
            r.max_chosen_slack_m,
            first.map(|c| c.moving.to_string()).unwrap_or_default(),
            first.map(|c| c.output.name()).unwrap_or_default(),
            first.map(|c| c.homotopy_class.as_str()).unwrap_or_default(),
            first.map_or(f64::NAN, |c| c.prediction_error_m),
            r.compute_delay,
            r.inputs,
            t.mota,
            t.motp_m,
            t.id_switches,
            t.position_rmse_m,
            t.velocity_rmse_mps,
            r.localization_lateral_rms_m,
            r.localization_lateral_max_m,
            r.localization_yaw_rms_deg,
            r.localization_lost_s
        );
    }
    s
}

/// The (planner, pedestrians) groups of the runs that `has`, in order of
/// first appearance.
fn groups(runs: &[RunResult], has: impl Fn(&RunResult) -> bool) -> Vec<(String, usize)> {
    let mut keys: Vec<(String, usize)> = Vec::new();
    for r in runs.iter().filter(|r| has(r)) {
        let k = (r.planner.clone(), r.pedestrians);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys
}

/// The ego estimate against the truth per planner and pedestrian count
/// (runs with `ego = "ndt-ekf"`), as Markdown: the worst run of each
/// figure, and the GNSS + odometry baseline's (empty without such runs).
pub fn localization_markdown(runs: &[RunResult]) -> String {
    let keys = groups(runs, |r| r.localization.is_some());
    if keys.is_empty() {
        return String::new();
    }
    let mut s = String::from(
        "| pedestrians | planner | runs | lateral RMS, worst run [m] | lateral max [m] | longitudinal RMS, worst [m] | yaw RMS, worst [°] | lost, worst [s] | losses | GNSS + odometry lateral max [m] | scan p99, worst [ms] |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (planner, peds) in keys {
        let reports: Vec<&crate::localize::LocalizationReport> = runs
            .iter()
            .filter(|r| r.planner == planner && r.pedestrians == peds)
            .filter_map(|r| r.localization.as_ref())
            .collect();
        let worst =
            |f: &dyn Fn(&crate::localize::LocalizationReport) -> f64| reports.iter().map(|r| f(r)).fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "| {peds} | {planner} | {} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {} | {:.2} | {:.1} |",
            reports.len(),
            worst(&|r| r.ndt_ekf.lateral_rms_m),
            worst(&|r| r.ndt_ekf.lateral_max_m),
            worst(&|r| r.ndt_ekf.longitudinal_rms_m),
            worst(&|r| r.ndt_ekf.yaw_rms_deg),
            worst(&|r| r.ndt_ekf.lost_s),
            reports.iter().map(|r| r.scans.losses).sum::<usize>(),
            worst(&|r| r.gnss_odometry.map_or(f64::NAN, |g| g.lateral_max_m)),
            worst(&|r| r.scan_ms[1]),
        );
    }
    s
}

/// Every contact of every run as CSV, classified.
pub fn contacts_csv(runs: &[RunResult]) -> String {
    let mut s = String::from(
        "planner,pedestrians,seed,t_s,object_id,object_class,ego_speed_mps,moving,output,homotopy_class,plan_age_s,prediction_error_m,moving_for_s,escape\n",
    );
    for r in runs {
        for c in &r.contacts {
            let _ = writeln!(
                s,
                "{},{},{},{:.2},{},{},{:.2},{},{},{},{:.3},{:.2},{:.2},{}",
                r.planner,
                r.pedestrians,
                r.seed,
                c.t_s,
                c.object_id,
                c.object_class,
                c.ego_speed_mps,
                c.moving,
                c.output.name(),
                c.homotopy_class,
                c.plan_age_s,
                c.prediction_error_m,
                c.moving_for_s,
                c.escape.name()
            );
        }
    }
    s
}

/// The first contact of every run that had one, as a Markdown table.
pub fn contacts_markdown(runs: &[RunResult]) -> String {
    let mut s = String::from(
        "| planner | pedestrians | seed | t [s] | ego speed [m/s] | ego | output driving | homotopy class | prediction error [m] | object moving for [s] | escape from its set-off |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut any = false;
    for r in runs {
        let Some(c) = r.contacts.first() else { continue };
        any = true;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.2} | {} | {} | {} | {:.2} | {:.1} | {} |",
            r.planner,
            r.pedestrians,
            r.seed,
            c.t_s,
            c.ego_speed_mps,
            if c.moving { "moving" } else { "stopped" },
            c.output.name(),
            if c.homotopy_class.is_empty() {
                "–"
            } else {
                &c.homotopy_class
            },
            c.prediction_error_m,
            c.moving_for_s,
            c.escape.name()
        );
    }
    if any {
        s
    } else {
        "No collisions.\n".into()
    }
}

fn min_dist(d: f64) -> String {
    if d.is_finite() {
        format!("{d:.2}")
    } else {
        "–".into()
    }
}

/// The summary as a Markdown table in the paper's format (Table I), plus
/// the minimum pedestrian distance and planner times.
pub fn markdown(rows: &[Summary]) -> String {
    let mut s = String::from(
        "| pedestrians | planner | task duration [s] mean (std) | collisions | of which ego moving | avoidable: all / moving | time-outs | avg. velocity [m/s] | min. distance to pedestrians [m] | planner time p50 / p99 [ms] |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} ({:.1}) | {}/{} | {} | {} / {} | {}/{} | {:.2} | {} | {:.1} / {:.1} |",
            r.pedestrians,
            r.planner,
            r.duration_mean_s,
            r.duration_std_s,
            r.collisions,
            r.runs,
            r.collisions_moving,
            r.collisions_avoidable,
            r.collisions_moving_avoidable,
            r.timeouts,
            r.runs,
            r.avg_speed_mps,
            min_dist(r.min_pedestrian_distance_m),
            r.planner_p50_ms,
            r.planner_p99_ms
        );
    }
    s
}

/// CLEAR-MOT of the pedestrian tracks per planner and pedestrian count,
/// pooled over the runs, as Markdown (empty when no run was tracked).
pub fn tracking_markdown(runs: &[RunResult]) -> String {
    let keys = groups(runs, |r| r.tracking.is_some());
    if keys.is_empty() {
        return String::new();
    }
    let mut s = String::from(
        "| pedestrians | planner | references | MOTA | MOTP [m] | misses | false positives | ID switches | position RMSE [m] | velocity RMSE [m/s] | set-offs | velocity lag at set-off p50 / p90 [s] | not caught up in 3 s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (planner, peds) in keys {
        let parts: Vec<MotSummary> = runs
            .iter()
            .filter(|r| r.planner == planner && r.pedestrians == peds)
            .filter_map(|r| r.tracking)
            .collect();
        let t = MotSummary::pooled(&parts);
        // Without a reference object MOTA is undefined (false positives over nothing).
        let mota = if t.references == 0 {
            "–".to_owned()
        } else {
            format!("{:.3}", t.mota)
        };
        let lag = |q: f64| match t.set_off_lag_quantile_s(q) {
            Some(v) => format!("≤ {v:.1}"),
            None if t.set_offs == 0 => "–".to_owned(),
            None => "≥ 3".to_owned(),
        };
        let _ = writeln!(
            s,
            "| {peds} | {planner} | {} | {mota} | {:.3} | {} | {} | {} | {:.3} | {:.3} | {} | {} / {} | {} |",
            t.references,
            t.motp_m,
            t.misses,
            t.false_positives,
            t.id_switches,
            t.position_rmse_m,
            t.velocity_rmse_mps,
            t.set_offs,
            lag(0.5),
            lag(0.9),
            t.set_off_lag[tandem_perception::mot::LAG_BINS - 1]
        );
    }
    s
}

/// Planner timing per planner over all runs: cycle wall time and clarabel's
/// per-QP solve time, as Markdown.
pub fn timing_markdown(runs: &[RunResult]) -> String {
    let mut names: Vec<&str> = Vec::new();
    for r in runs {
        if !names.contains(&r.planner.as_str()) {
            names.push(&r.planner);
        }
    }
    let mut s = String::from(
        "| planner | cycles | cycle p50 [ms] | cycle p99 [ms] | cycle max [ms] | QPs | QP p50 [ms] | QP p99 [ms] | QP max [ms] |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for n in names {
        let mut c: Vec<f64> = runs
            .iter()
            .filter(|r| r.planner == n)
            .flat_map(|r| r.planner_ms.iter().copied())
            .collect();
        let mut q: Vec<f64> = runs
            .iter()
            .filter(|r| r.planner == n)
            .flat_map(|r| r.qp_ms.iter().copied())
            .collect();
        c.sort_by(f64::total_cmp);
        q.sort_by(f64::total_cmp);
        let _ = writeln!(
            s,
            "| {n} | {} | {:.1} | {:.1} | {:.1} | {} | {:.2} | {:.2} | {:.2} |",
            c.len(),
            quantile(&c, 0.5),
            quantile(&c, 0.99),
            c.last().copied().unwrap_or(f64::NAN),
            q.len(),
            quantile(&q, 0.5),
            quantile(&q, 0.99),
            q.last().copied().unwrap_or(f64::NAN)
        );
    }
    s
}
