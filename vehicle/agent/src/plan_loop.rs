//! The one plan/track loop: the agent's planning thread, `vehicle
//! experiment` and the core's tests all drive through [`PlanLoop::tick`].
//!
//! Each tick, in this order: the plans that are ready take over (the newest
//! last), a plan is requested when one is due and handed to the
//! [`PlanExecutor`], a plan an executor made ready at once takes over, and
//! the tracker follows the plan being driven. Where the planner runs is the
//! executor's business:
//! - [`InlineExecutor`]: on the caller's thread, its plan taking over a
//!   [`ComputeDelay`] of the caller's (simulated) time later: deterministic
//!   runs;
//! - [`ThreadExecutor`]: on its own thread, plans taking over in the first
//!   tick after they arrive (the agent, where physics follows the wall
//!   clock).
use crate::autonomy::{Autonomy, PlanRequest};
use crate::control::ActuatorCommand;
use crate::planning::{Plan, Planner, Prediction, Reference};
use std::sync::mpsc;
use std::time::Instant;
use tandem_common::geometry::Vec2;
use tandem_types::{EgoState, Object, State};

/// When an inline plan takes over, counted from its request: the agent
/// plans on its own thread and drives the previous plan meanwhile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ComputeDelay {
    /// At once, in zero simulated time (what the experiment did before the
    /// delay was modelled; not what the agent does).
    Zero,
    /// After a fixed time, s: a worst case that keeps the runs
    /// deterministic.
    Fixed(f64),
    /// After the planner's measured wall time for that cycle (varies with
    /// the machine's load, so the runs are not repeatable).
    Measured,
}

impl ComputeDelay {
    /// As written in reports.
    pub fn describe(self) -> String {
        match self {
            Self::Zero => "none (plans drive at once)".into(),
            Self::Fixed(s) => format!("fixed {:.0} ms", s * 1e3),
            Self::Measured => "measured (each cycle's wall time)".into(),
        }
    }

    /// The delay of a plan that took `wall_s` to compute, s.
    pub fn of(self, wall_s: f64) -> f64 {
        match self {
            Self::Zero => 0.0,
            Self::Fixed(s) => s,
            Self::Measured => wall_s,
        }
    }
}

/// A plan an executor finished, ready to take over.
#[derive(Debug, Clone)]
pub struct ReadyPlan {
    /// The plan.
    pub plan: Plan,
    /// The predictions it was planned around.
    pub obstacles: Vec<Prediction>,
    /// The planner's wall time for it, ms.
    pub wall_ms: f64,
}

/// A plan computed within a tick (inline executors), for the caller's
/// bookkeeping.
#[derive(Debug, Clone)]
pub struct Computed {
    /// When it was requested, s.
    pub requested_t_s: f64,
    /// The state it was planned from.
    pub x0: State,
    /// The plan.
    pub plan: Plan,
    /// The planner's wall time, ms.
    pub wall_ms: f64,
}

/// Where the planner runs.
pub trait PlanExecutor: Send + std::fmt::Debug {
    /// Hands over `req`, made at `t_s`. An executor that plans at once
    /// returns what it computed.
    fn submit(&mut self, t_s: f64, req: PlanRequest) -> Option<Computed>;

    /// The plans ready to take over at `t_s`, oldest first.
    fn ready(&mut self, t_s: f64) -> Vec<ReadyPlan>;

    /// Whether the planner still runs (a thread can die).
    fn alive(&self) -> bool;

    /// Forgets the planner's memory and any plan still on its way (after a
    /// mode change: the vehicle has moved on).
    fn reset(&mut self);
}

/// What one tick gave.
#[derive(Debug, Clone)]
pub struct Tick {
    /// The actuator targets.
    pub command: ActuatorCommand,
    /// A plan computed in this tick (inline executors).
    pub computed: Option<Computed>,
    /// A plan took over in this tick: its planner's wall time, ms.
    pub accepted_ms: Option<f64>,
}

impl Tick {
    /// Standing without a plan: straight wheels, braking at `decel_mps2`.
    pub fn standing(decel_mps2: f64) -> Self {
        Self {
            command: ActuatorCommand {
                steering_rad: 0.0,
                accel_mps2: -decel_mps2,
            },
            computed: None,
            accepted_ms: None,
        }
    }
}

/// Planner-driven autonomy with its planner.
#[derive(Debug)]
pub struct PlanLoop {
    autonomy: Autonomy,
    executor: Box<dyn PlanExecutor>,
}

impl PlanLoop {
    /// `autonomy` planned by `executor`.
    pub fn new(autonomy: Autonomy, executor: Box<dyn PlanExecutor>) -> Self {
        Self { autonomy, executor }
    }

    /// `autonomy` planned by `planner` on the caller's thread, each plan
    /// taking over `delay` after its request.
    pub fn inline(autonomy: Autonomy, planner: Box<dyn Planner>, delay: ComputeDelay) -> Self {
        let executor = InlineExecutor::new(planner, &autonomy, delay);
        Self::new(autonomy, Box::new(executor))
    }

    /// `autonomy` planned by `planner` on a thread of its own.
    pub fn threaded(autonomy: Autonomy, planner: Box<dyn Planner>) -> std::io::Result<Self> {
        let executor = ThreadExecutor::spawn(planner, &autonomy)?;
        Ok(Self::new(autonomy, Box::new(executor)))
    }

    /// The autonomy (plan, plan age, progress, predictions).
    pub fn autonomy(&self) -> &Autonomy {
        &self.autonomy
    }

    /// Whether the planner still runs.
    pub fn alive(&self) -> bool {
        self.executor.alive()
    }

    /// Forgets the plan, the planner's memory and plans on their way, and
    /// finds the ego at `ego` on the whole route again.
    pub fn reset(&mut self, t_s: f64, ego: Vec2) {
        self.autonomy.reset(t_s, ego);
        self.executor.reset();
    }

    /// Lets the plans that are ready at `t_s` take over; the planner's wall
    /// time of the last one, ms.
    pub fn receive(&mut self, t_s: f64) -> Option<f64> {
        let mut accepted = None;
        for r in self.executor.ready(t_s) {
            if self.autonomy.accept(r.plan, r.obstacles) {
                accepted = Some(r.wall_ms);
            }
        }
        accepted
    }

    /// One control cycle at `t_s` from the ego state `ego`: ready plans take
    /// over, a plan around `objects()` is requested when due, and the
    /// tracker follows the plan (brakes without one).
    pub fn tick(&mut self, t_s: f64, ego: &EgoState, objects: impl FnOnce() -> Vec<Object>) -> Tick {
        let mut accepted_ms = self.receive(t_s);
        let mut computed = None;
        if self.autonomy.due(t_s) {
            if let Some(req) = self.autonomy.request(t_s, ego, &objects()) {
                self.autonomy.mark_pending();
                computed = self.executor.submit(t_s, req);
                accepted_ms = self.receive(t_s).or(accepted_ms);
            }
        }
        Tick {
            command: self.autonomy.track(t_s, ego),
            computed,
            accepted_ms,
        }
    }
}

/// What every executor needs to run the planner on a request.
#[derive(Debug, Clone)]
struct Targets {
    reference: Reference,
    speed_mps: f64,
    stop_s_m: Option<f64>,
}

impl Targets {
    fn of(a: &Autonomy) -> Self {
        let (speed_mps, stop_s_m) = a.targets();
        Self {
            reference: a.reference().clone(),
            speed_mps,
            stop_s_m,
        }
    }

    /// Runs `planner` on `req`, timing it: the plan and its wall time, s.
    fn plan(&self, planner: &mut dyn Planner, req: &PlanRequest) -> (Plan, f64) {
        let start = Instant::now();
        let plan = Autonomy::run(planner, &self.reference, self.speed_mps, self.stop_s_m, req);
        (plan, start.elapsed().as_secs_f64())
    }
}

/// Plans on the caller's thread; each plan takes over a [`ComputeDelay`]
/// after its request, in the caller's time.
pub struct InlineExecutor {
    planner: Box<dyn Planner>,
    targets: Targets,
    delay: ComputeDelay,
    in_flight: Option<(f64, ReadyPlan)>,
}

impl std::fmt::Debug for InlineExecutor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InlineExecutor")
            .field("planner", &self.planner.name())
            .field("delay", &self.delay)
            .finish()
    }
}

impl InlineExecutor {
    /// `planner` for `autonomy`'s route and targets.
    pub fn new(planner: Box<dyn Planner>, autonomy: &Autonomy, delay: ComputeDelay) -> Self {
        Self {
            planner,
            targets: Targets::of(autonomy),
            delay,
            in_flight: None,
        }
    }
}

impl PlanExecutor for InlineExecutor {
    fn submit(&mut self, t_s: f64, req: PlanRequest) -> Option<Computed> {
        let (plan, wall_s) = self.targets.plan(self.planner.as_mut(), &req);
        let ready = ReadyPlan {
            plan: plan.clone(),
            obstacles: req.obstacles,
            wall_ms: wall_s * 1e3,
        };
        self.in_flight = Some((t_s + self.delay.of(wall_s), ready));
        Some(Computed {
            requested_t_s: t_s,
            x0: req.x0,
            plan,
            wall_ms: wall_s * 1e3,
        })
    }

    fn ready(&mut self, t_s: f64) -> Vec<ReadyPlan> {
        match self.in_flight.take() {
            Some((at, r)) if t_s + 1e-9 >= at => vec![r],
            other => {
                self.in_flight = other;
                Vec::new()
            }
        }
    }

    fn alive(&self) -> bool {
        true
    }

    fn reset(&mut self) {
        self.planner.reset();
        self.in_flight = None;
    }
}

/// Plans on a thread of its own: requests in, plans out.
#[derive(Debug)]
pub struct ThreadExecutor {
    requests: mpsc::Sender<PlanRequest>,
    plans: mpsc::Receiver<ReadyPlan>,
    thread: std::thread::JoinHandle<()>,
    sent_ok: bool,
}

impl ThreadExecutor {
    /// Starts the thread `planner` runs on, for `autonomy`'s route and targets.
    pub fn spawn(mut planner: Box<dyn Planner>, autonomy: &Autonomy) -> std::io::Result<Self> {
        let targets = Targets::of(autonomy);
        let (req_tx, req_rx) = mpsc::channel::<PlanRequest>();
        let (plan_tx, plan_rx) = mpsc::channel();
        let thread = std::thread::Builder::new().name("planner".into()).spawn(move || {
            while let Ok(req) = req_rx.recv() {
                let (plan, wall_s) = targets.plan(planner.as_mut(), &req);
                let ready = ReadyPlan {
                    plan,
                    obstacles: req.obstacles,
                    wall_ms: wall_s * 1e3,
                };
                if plan_tx.send(ready).is_err() {
                    break;
                }
            }
        })?;
        Ok(Self {
            requests: req_tx,
            plans: plan_rx,
            thread,
            sent_ok: true,
        })
    }
}

impl PlanExecutor for ThreadExecutor {
    fn submit(&mut self, _t_s: f64, req: PlanRequest) -> Option<Computed> {
        self.sent_ok &= self.requests.send(req).is_ok();
        None
    }

    fn ready(&mut self, _t_s: f64) -> Vec<ReadyPlan> {
        self.plans.try_iter().collect()
    }

    fn alive(&self) -> bool {
        self.sent_ok && !self.thread.is_finished()
    }

    /// The planner's memory lives on its thread and stays; plans on their
    /// way are dropped when they arrive (they were requested before the
    /// reset).
    fn reset(&mut self) {}
}
