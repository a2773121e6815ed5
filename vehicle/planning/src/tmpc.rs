//! T-MPC++: guidance, P guided MPCs plus the non-guided fallback run in
//! parallel, and the decision among their results.
//!
//! The same type with other settings is T-MPC (no fallback, P guided) and
//! LMPCC (no guidance, only the non-guided planner), so the baselines share
//! the objective, constraints and solver exactly.
use super::guidance::{classify, GuidanceInput, GuidanceParams, GuidancePlanner, HomotopyClass};
use super::mpc::model::ix;
use super::mpc::{EgoGeometry, Mpc, MpcParams, MpcProblem, MpcSolution};
use super::pass_ahead::hurried_pass;
use super::plan::{Candidate, Plan, Planner, PlanningInput, Trajectory};
use super::{DecisionParams, Horizon};
use tandem_common::geometry::Vec2;

/// One guided slot: its MPC and the class it is following.
#[derive(Debug, Clone)]
struct Slot {
    mpc: Mpc,
    class_id: Option<u64>,
}

/// T-MPC++ / T-MPC / LMPCC.
#[derive(Debug)]
pub struct TmpcPlanner {
    name: &'static str,
    horizon: Horizon,
    guidance: Option<GuidancePlanner>,
    slots: Vec<Slot>,
    fallback: Option<Mpc>,
    decision: DecisionParams,
    centre_offset_m: f64,
    last_class: Option<u64>,
    last_t_s: Option<f64>,
    /// The trajectory driven since the last cycle.
    last_trajectory: Option<Trajectory>,
    workers: usize,
}

/// Fresh class id for the fallback's class when guidance did not find it.
pub const UNGUIDED_CLASS: u64 = u64::MAX;

impl TmpcPlanner {
    /// A planner with `decision.guided_planners` guided slots (guidance off
    /// when 0) and the fallback when `decision.fallback`. `workers` threads
    /// solve the slots (at least 1).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: &'static str,
        horizon: Horizon,
        mpc: MpcParams,
        guidance: GuidanceParams,
        decision: DecisionParams,
        ego: EgoGeometry,
        workers: usize,
    ) -> Self {
        let guided = decision.guided_planners;
        let mut g = guidance;
        g.max_paths = guided.max(1);
        Self {
            name,
            horizon,
            guidance: (guided > 0).then(|| GuidancePlanner::new(g)),
            slots: (0..guided)
                .map(|_| Slot {
                    mpc: Mpc::new(mpc, horizon, ego),
                    class_id: None,
                })
                .collect(),
            fallback: decision.fallback.then(|| Mpc::new(mpc, horizon, ego)),
            decision,
            centre_offset_m: ego.centre_offset_m(),
            last_class: None,
            last_t_s: None,
            last_trajectory: None,
            workers: workers.max(1),
        }
    }

    fn ego_radius(&self) -> f64 {
        self.slots
            .first()
            .map(|s| &s.mpc)
            .or(self.fallback.as_ref())
            .map(|m| m.disc_radius_m())
            .unwrap_or(1.0)
    }
}

fn problem<'a>(input: &PlanningInput<'a>, guidance: Option<&'a [Vec2]>, reinitialise: bool) -> MpcProblem<'a> {
    MpcProblem {
        x0: input.x0,
        reference: input.reference,
        reference_speed_mps: input.reference_speed_mps,
        stop_s_m: input.stop_s_m,
        obstacles: input.obstacles,
        guidance,
        reinitialise,
    }
}

/// A job for one worker: a slot's MPC and its problem.
struct Job<'a, 'b> {
    index: usize,
    mpc: &'a mut Mpc,
    problem: MpcProblem<'b>,
}

/// Solves `jobs` on `workers` scoped threads, results in job order. Each
/// worker takes the next unsolved job when it is free, so five MPCs on two
/// cores finish in about the time of the slowest half, not of a fixed
/// three-job share.
fn solve_parallel(jobs: Vec<Job>, workers: usize) -> Vec<(usize, MpcSolution)> {
    let n = jobs.len();
    if workers <= 1 || n <= 1 {
        return jobs.into_iter().map(|j| (j.index, j.mpc.solve(&j.problem))).collect();
    }
    let queue = std::sync::Mutex::new(jobs.into_iter());
    let mut out: Vec<(usize, MpcSolution)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers.min(n))
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let next = queue.lock().expect("job queue").next();
                        match next {
                            Some(j) => done.push((j.index, j.mpc.solve(&j.problem))),
                            None => return done,
                        }
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("an MPC worker panicked"))
            .collect()
    });
    out.sort_by_key(|(i, _)| *i);
    out
}

impl Planner for TmpcPlanner {
    fn name(&self) -> &'static str {
        self.name
    }

    fn reset(&mut self) {
        if let Some(g) = &mut self.guidance {
            g.reset();
        }
        for s in &mut self.slots {
            s.mpc.reset();
            s.class_id = None;
        }
        if let Some(f) = &mut self.fallback {
            f.reset();
        }
        self.last_class = None;
        self.last_t_s = None;
        self.last_trajectory = None;
    }

    fn plan(&mut self, input: &PlanningInput) -> Plan {
        let x0 = input.x0;
        let dt_since = self.last_t_s.map(|t| input.t_s - t).unwrap_or(0.0);
        self.last_t_s = Some(input.t_s);
        let ego_radius = self.ego_radius();
        let centre =
            Vec2::new(x0[0], x0[1]).plus(Vec2::new(x0[ix::PSI].cos(), x0[ix::PSI].sin()).scale(self.centre_offset_m));
        let guidance = self.guidance.as_mut().map(|g| {
            g.plan(&GuidanceInput {
                start: centre,
                heading_rad: x0[ix::PSI],
                speed_mps: x0[ix::V],
                reference: input.reference,
                s0_m: x0[ix::S],
                reference_speed_mps: input.reference_speed_mps,
                obstacles: input.obstacles,
                ego_radius_m: ego_radius,
                horizon: self.horizon,
                dt_since_last_s: dt_since,
            })
        });
        let trajs = guidance.as_ref().map(|g| g.trajectories.as_slice()).unwrap_or(&[]);
        // Slots keep their class when guidance still finds it; free slots
        // take the remaining classes, best first.
        let mut assigned: Vec<Option<usize>> = vec![None; self.slots.len()];
        let mut taken = vec![false; trajs.len()];
        for (si, slot) in self.slots.iter().enumerate() {
            if let Some(id) = slot.class_id {
                if let Some(ti) = trajs.iter().position(|t| t.class_id == id) {
                    if !taken[ti] {
                        assigned[si] = Some(ti);
                        taken[ti] = true;
                    }
                }
            }
        }
        let mut reinit = vec![false; self.slots.len()];
        for si in 0..self.slots.len() {
            if assigned[si].is_none() {
                if let Some(ti) = (0..trajs.len()).find(|&t| !taken[t]) {
                    assigned[si] = Some(ti);
                    taken[ti] = true;
                    reinit[si] = true;
                }
            }
            self.slots[si].class_id = assigned[si].map(|t| trajs[t].class_id);
        }
        let mut jobs = Vec::new();
        let nslots = self.slots.len();
        for (si, slot) in self.slots.iter_mut().enumerate() {
            if let Some(ti) = assigned[si] {
                jobs.push(Job {
                    index: si,
                    mpc: &mut slot.mpc,
                    problem: problem(input, Some(&trajs[ti].points), reinit[si]),
                });
            } else {
                slot.mpc.reset();
            }
        }
        if let Some(f) = &mut self.fallback {
            jobs.push(Job {
                index: nslots,
                mpc: f,
                problem: problem(input, None, false),
            });
        }
        let results = solve_parallel(jobs, self.workers);
        let pass = self
            .guidance
            .as_ref()
            .map(|g| g.params().pass_threshold_rad)
            .unwrap_or(std::f64::consts::FRAC_PI_2);
        let mut candidates = Vec::with_capacity(results.len());
        let mut qp_times = Vec::new();
        for (index, sol) in results {
            qp_times.extend_from_slice(&sol.qp_times_s);
            let guided = index < nslots;
            let (class_id, class): (Option<u64>, Option<HomotopyClass>) = if guided {
                let t = &trajs[assigned[index].expect("assigned")];
                (Some(t.class_id), Some(t.class.clone()))
            } else {
                // The fallback's class, from its own trajectory: one of the
                // guided classes if it matches, else its own.
                let traj = Trajectory {
                    t0_s: input.t_s,
                    dt_s: self.horizon.dt_s,
                    states: sol.states.clone(),
                    inputs: vec![],
                };
                let c = classify(&traj.points(self.centre_offset_m), input.obstacles, pass);
                let id = trajs
                    .iter()
                    .find(|t| t.class == c)
                    .map(|t| t.class_id)
                    .unwrap_or(UNGUIDED_CLASS);
                (Some(id), Some(c))
            };
            candidates.push(Candidate {
                slot: index,
                guided,
                class_id,
                class_label: class.map(|c| c.label()).unwrap_or_default(),
                cost: sol.cost,
                feasible: sol.feasible,
                max_slack_m: sol.max_slack_m,
                failure: sol.failure.clone(),
                trajectory: Trajectory {
                    t0_s: input.t_s,
                    dt_s: self.horizon.dt_s,
                    states: sol.states,
                    inputs: sol.inputs,
                },
            });
        }
        // Decision: lowest cost among the feasible, last class discounted;
        // a pass ahead of a walker who set off only at a calm speed.
        let calm = self.decision.pass_ahead_speed_factor * input.reference_speed_mps;
        let admissible = |c: &Candidate| {
            c.feasible
                && (calm <= 0.0
                    || hurried_pass(&c.trajectory, input.obstacles, self.centre_offset_m, ego_radius, calm).is_none())
        };
        let chosen = candidates
            .iter()
            .enumerate()
            .filter(|(_, c)| admissible(c))
            .map(|(i, c)| {
                let k = if c.class_id.is_some() && c.class_id == self.last_class {
                    self.decision.consistency_discount
                } else {
                    1.0
                };
                (i, c.cost * k)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .map(|(i, _)| i);
        let guidance_paths = trajs.len();
        let plan = match chosen {
            Some(i) => {
                self.last_class = candidates[i].class_id;
                Plan {
                    trajectory: candidates[i].trajectory.clone(),
                    chosen: Some(i),
                    braking: false,
                    committed: false,
                    candidates,
                    qp_times_s: qp_times,
                    guidance_paths,
                }
            }
            None => {
                self.last_class = None;
                let m = self
                    .slots
                    .first()
                    .map(|s| &s.mpc)
                    .or(self.fallback.as_ref())
                    .expect("a planner slot");
                let tried: Vec<&Trajectory> = candidates.iter().map(|c| &c.trajectory).collect();
                let (states, inputs, committed) = m.safest_recovery(
                    &problem(input, None, false),
                    input.t_s,
                    self.last_trajectory.as_ref(),
                    &tried,
                );
                Plan {
                    trajectory: Trajectory {
                        t0_s: input.t_s,
                        dt_s: self.horizon.dt_s,
                        states,
                        inputs,
                    },
                    chosen: None,
                    braking: true,
                    committed,
                    candidates,
                    qp_times_s: qp_times,
                    guidance_paths,
                }
            }
        };
        self.last_trajectory = Some(plan.trajectory.clone());
        plan
    }
}
