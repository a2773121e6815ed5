//! `vehicle experiment`: the paper's Table I experiment. Every planner
//! drives the same seeded scenarios headless in simulated time; the runs go
//! to CSV, the summary to a Markdown table in the paper's format, and the
//! trajectories and speed profiles to plots.
//!
//! Wiring, not algorithm: it reads the wall clock to time the planner.
pub mod escape;
pub mod plot;
pub mod report;
pub mod run;

pub use report::{summarise, Summary};
pub use run::{run_one, ActiveOutput, CollisionRecord, ComputeDelay, RunOptions, RunResult};

use crate::config::VehicleConfig;
use crate::planning::{PlannerKind, Reference};
use crate::world::{World, WorldOptions};
use indicatif::{ProgressBar, ProgressStyle};
use run::ExperimentError;
use std::path::{Path, PathBuf};

/// `[experiment]` of `config/vehicle.toml`: the seed sets and how the
/// planner's compute time enters the loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// First and last seed of the tuning set: parameters are tuned here.
    pub tuning_seeds: [u64; 2],
    /// First and last seed of the evaluation set: never used for tuning;
    /// acceptance figures come from here.
    pub evaluation_seeds: [u64; 2],
    /// `fixed` (default: `compute_delay_ms`, deterministic), `measured`
    /// (each cycle's wall time) or `none` (plans drive at once).
    pub compute_delay: DelayModel,
    /// The fixed compute delay, ms.
    pub compute_delay_ms: f64,
}

/// How the compute delay is modelled (`experiment.compute_delay`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum DelayModel {
    /// `compute_delay_ms`, every cycle.
    Fixed,
    /// The cycle's measured wall time.
    Measured,
    /// No delay.
    None,
}

impl ExperimentConfig {
    /// The delay `model` means with this configuration.
    pub fn delay(&self, model: DelayModel) -> ComputeDelay {
        match model {
            DelayModel::Fixed => ComputeDelay::Fixed(self.compute_delay_ms * 1e-3),
            DelayModel::Measured => ComputeDelay::Measured,
            DelayModel::None => ComputeDelay::Zero,
        }
    }

    /// First seed and count of a named set.
    pub fn seeds(&self, set: SeedSet) -> (u64, usize) {
        let [a, b] = match set {
            SeedSet::Tuning => self.tuning_seeds,
            SeedSet::Evaluation => self.evaluation_seeds,
        };
        (a, (b + 1).saturating_sub(a) as usize)
    }

    /// The set seeds `first..first + runs` fall in, if wholly inside one.
    pub fn set_of(&self, first: u64, runs: usize) -> Option<SeedSet> {
        let last = first + runs.max(1) as u64 - 1;
        [SeedSet::Tuning, SeedSet::Evaluation].into_iter().find(|&s| {
            let [a, b] = match s {
                SeedSet::Tuning => self.tuning_seeds,
                SeedSet::Evaluation => self.evaluation_seeds,
            };
            a <= first && last <= b
        })
    }
}

/// The named seed sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SeedSet {
    /// For development and tuning.
    Tuning,
    /// Held back: never tuned on.
    Evaluation,
}

impl SeedSet {
    /// As in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tuning => "tuning",
            Self::Evaluation => "evaluation",
        }
    }
}

/// The experiment matrix.
#[derive(Debug, Clone)]
pub struct ExperimentSpec {
    /// Scenario name or path.
    pub scenario: String,
    /// Pedestrian counts.
    pub pedestrians: Vec<usize>,
    /// Runs per (planner, pedestrians), seeds `first_seed..first_seed + runs`.
    pub runs: usize,
    /// First seed.
    pub first_seed: u64,
    /// Planners, in table order.
    pub planners: Vec<PlannerKind>,
    /// MPC worker threads.
    pub workers: usize,
    /// Times each run is driven; every cycle keeps its fastest wall time
    /// (see [`RunResult::keep_fastest`]). 1: a single, raw measurement.
    pub timing_repeats: usize,
    /// Show a progress bar.
    pub progress: bool,
    /// When plans start to drive.
    pub compute_delay: ComputeDelay,
    /// The seed set the seeds belong to, for the reports (`None`: neither).
    pub seed_set: Option<SeedSet>,
}

/// Runs the whole matrix; the first seed of every (planner, pedestrians)
/// keeps its trajectory for the plots.
pub fn run_matrix(cfg: &VehicleConfig, spec: &ExperimentSpec) -> Result<Vec<RunResult>, ExperimentError> {
    let repeats = spec.timing_repeats.max(1);
    let total = (spec.pedestrians.len() * spec.planners.len() * spec.runs * repeats) as u64;
    let bar = if spec.progress {
        ProgressBar::new(total)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta} {msg}")
            .expect("template")
            .progress_chars("=> "),
    );
    let mut out = Vec::with_capacity(total as usize);
    for &n in &spec.pedestrians {
        for &planner in &spec.planners {
            for i in 0..spec.runs {
                let seed = spec.first_seed + i as u64;
                bar.set_message(format!("{} with {n} pedestrians, seed {seed}", planner.name()));
                let opts = RunOptions {
                    scenario: spec.scenario.clone(),
                    pedestrians: n,
                    seed,
                    planner,
                    workers: spec.workers,
                    keep_trajectories: i == 0,
                    compute_delay: spec.compute_delay,
                };
                let mut run = run_one(cfg, &opts)?;
                bar.inc(1);
                for _ in 1..repeats {
                    run.keep_fastest(&run_one(cfg, &opts)?)?;
                    bar.inc(1);
                }
                out.push(run);
            }
        }
    }
    bar.finish_and_clear();
    Ok(out)
}

/// Writes `runs.csv`, `summary.md` and one plot per pedestrian count to
/// `dir`; returns the Markdown table.
pub fn write_results(
    cfg: &VehicleConfig,
    spec: &ExperimentSpec,
    runs: &[RunResult],
    dir: &Path,
) -> Result<String, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let write = |name: &str, text: &str| -> Result<PathBuf, String> {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
        Ok(p)
    };
    write("runs.csv", &report::runs_csv(runs))?;
    write("collisions.csv", &report::contacts_csv(runs))?;
    let table = format!(
        "{}\nPlanner timing (wall time of whole cycles on this machine; clarabel's own QP solve time{}):\n\n{}",
        report::markdown(&summarise(runs)),
        if spec.timing_repeats > 1 {
            format!("; each the fastest of {} identical repeats", spec.timing_repeats)
        } else {
            String::new()
        },
        report::timing_markdown(runs)
    );
    let header = format!(
        "# {} experiment\n\n{} runs per planner and pedestrian count, seeds {}..={} ({}); compute delay {}.\n\nAutonomy inputs: {}.\n\n",
        spec.scenario,
        spec.runs,
        spec.first_seed,
        spec.first_seed + spec.runs as u64 - 1,
        match spec.seed_set {
            Some(s) => format!("the {} set", s.name()),
            None => "neither the tuning nor the evaluation set".into(),
        },
        spec.compute_delay.describe(),
        cfg.autonomy.describe()
    );
    let collisions = format!(
        "\nFirst contact of each run with one (every contact: `collisions.csv`; plots: `collisions/`). \
         Moving: ego speed above {} m/s. Escape: in hindsight, from the moment the object last set off \
         (stepped off the kerb, or walked on after a pause), the first of braking to a stop, holding the \
         speed or speeding up to the top speed along the lane, after one replan period plus the compute \
         delay, that would have kept the car clear of its true path; `none`: unavoidable along the lane \
         (the simulated pedestrians do not react to the car). The `avoidable` column counts the others.\n\n{}",
        run::MOVING_SPEED_MPS,
        report::contacts_markdown(runs)
    );
    let tracking = match report::tracking_markdown(runs) {
        t if t.is_empty() => String::new(),
        t => format!(
            "\nTracking of the pedestrians (CLEAR-MOT against the simulator's ground truth, evaluation only; \
             frames at {} Hz, true pedestrians within {} m of the ego, tracks classed pedestrian, matched within {} m). \
             Set-off: a pedestrian who stood (below {} m/s) walks at {} m/s or more; its lag is the time until its track's \
             velocity along the walker's reaches half the walker's speed, in {} s bins:\n\n{t}",
            run::MOT_RATE_HZ,
            run::MOT_RANGE_M,
            run::MOT_THRESHOLD_M,
            tandem_perception::mot::STILL_MPS,
            tandem_perception::mot::MOVING_MPS,
            tandem_perception::mot::LAG_BIN_S,
        ),
    };
    let localization = match report::localization_markdown(runs) {
        l if l.is_empty() => String::new(),
        l => format!(
            "\nLocalization (NDT + EKF) against the simulator's ground truth, evaluation only; lost: time \
             without a usable estimate, the start-up included; the GNSS + odometry EKF runs beside it for \
             comparison; scan: wall time of one scan's localization:\n\n{l}"
        ),
    };
    write(
        "summary.md",
        &format!("{header}{table}{tracking}{localization}{collisions}"),
    )?;
    // Lane edges for the plots.
    let w = World::load(
        &cfg.world,
        cfg.sim,
        &WorldOptions {
            scenario: Some(spec.scenario.clone()),
            ..Default::default()
        },
    )?;
    let b = w.sim.boundaries();
    let goal = w.sim.goal_s_m() + 5.0;
    let reference = Reference::new(w.sim.path().clone(), b, 1.0);
    let edge = |right: bool| -> Vec<tandem_common::geometry::Vec2> {
        (0..=(goal as usize))
            .map(|s| {
                let (r, l) = reference.bounds_at(s as f64);
                reference.path.frenet_to_xy(s as f64, if right { r } else { l })
            })
            .collect()
    };
    let edges = [edge(true), edge(false)];
    for &n in &spec.pedestrians {
        let firsts: Vec<&RunResult> = runs
            .iter()
            .filter(|r| r.pedestrians == n && r.seed == spec.first_seed && !r.trace.is_empty())
            .collect();
        if firsts.is_empty() {
            continue;
        }
        plot::plot_runs(
            &dir.join(format!("pedestrians_{n}.png")),
            &format!("{}: {n} pedestrians, seed {}", spec.scenario, spec.first_seed),
            &edges,
            &firsts,
        )?;
    }
    let crashed: Vec<&RunResult> = runs
        .iter()
        .filter(|r| !r.contacts.is_empty() && !r.trace.is_empty())
        .take(MAX_COLLISION_PLOTS)
        .collect();
    if !crashed.is_empty() {
        let cdir = dir.join("collisions");
        std::fs::create_dir_all(&cdir).map_err(|e| format!("{}: {e}", cdir.display()))?;
        for r in crashed {
            plot::plot_collision(
                &cdir.join(format!("{}_p{}_seed{}.png", r.planner, r.pedestrians, r.seed)),
                &edges,
                r,
            )?;
        }
    }
    Ok(format!("{table}{collisions}"))
}

/// Collision runs plotted per experiment, at most.
const MAX_COLLISION_PLOTS: usize = 60;
