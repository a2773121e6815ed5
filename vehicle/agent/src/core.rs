//! The vehicle's decision core: simulated vehicle, path tracking, modes,
//! control grant, command validation and deadman, stepped with explicit time.
//!
//! No I/O: the agent feeds it decoded messages and the clock and publishes
//! what it returns. Remote commands are written to the actuator targets in
//! the same call that validates them, so "applied" is the moment
//! [`VehicleCore::on_drive_command`] returns `Ok`.
use crate::autonomy::{Autonomy, PlanRequest};
use crate::control::{ActuatorCommand, PathTracker, TrackerParams};
use crate::dbw::driver::{DbwCommand, Health};
use crate::dbw::interface::{VehicleInterface, VehicleMotion};
use crate::dbw::movebox::gear;
use crate::dbw::sim_link::SimDbwLink;
use crate::inputs::AutonomyInputs;
use crate::modes::{Event, ModeMachine};
use crate::planning::Plan;
use crate::sim::{Observations, SimWorld};
use crate::teleop::{
    ClockEstimate, ClockParams, ClockSync, CommandLimits, CommandValidator, Deadman, DeadmanParams, Grant,
    GrantManager, Refusal, RejectReason, SampleOutcome, Stage, ValidCommand,
};
use std::collections::BTreeMap;
use tandem_common::codec::header;
use tandem_common::geometry::Polyline;
use tandem_common::msg::{
    grant_request::Action, Counter, DeadmanStage, Diagnostics, DriveCommand, Gear, GrantReply, GrantRequest, Mode,
    PlanSet, PlannedTrajectory, Pose2D, Status, VehicleState,
};
use tandem_common::stats::LatencyRecorder;
use tandem_types::EgoState;

/// Everything the core needs to know, from `config/vehicle.toml`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CoreParams {
    /// Autonomous path tracking.
    pub autonomy: TrackerParams,
    /// Remote-command limits.
    pub limits: CommandLimits,
    /// Deadman timing.
    pub deadman: DeadmanParams,
    /// Deceleration of the SafeStop manoeuvre, m/s².
    pub safe_stop_decel_mps2: f64,
    /// Grant expiry without a valid command, ms.
    pub grant_expiry_ms: u32,
    /// Speed below which the vehicle counts as stationary, m/s.
    pub standstill_speed_mps: f64,
    /// A plan older than this (since it was requested) is not driven on:
    /// SafeStop, `plan stale` (default: 3 replan periods), ms.
    pub max_plan_age_ms: u32,
    /// The towers' clock-offset estimation.
    pub clock: ClockParams,
}

/// Result of a grant request, with the reply to send.
#[derive(Debug, Clone, PartialEq)]
pub struct GrantOutcome {
    /// Reply for the requesting tower.
    pub reply: GrantReply,
    /// Refusal, if refused.
    pub refusal: Option<Refusal>,
}

/// One SafeStop: when the last valid remote command had arrived, when the
/// vehicle entered SafeStop and when it stood still (vehicle clock, s).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SafeStopRecord {
    /// Why, typed.
    pub cause: Event,
    /// Why, as logged (the cause's name, with the fault's detail).
    pub reason: String,
    /// Arrival of the last applied remote command (0 if none yet).
    pub last_command_t_s: f64,
    /// Its sender's stamp on the vehicle clock: the deadman counts from here.
    pub last_command_sent_t_s: f64,
    /// SafeStop entry.
    pub safe_stop_t_s: f64,
    /// Standstill (0 while still moving).
    pub standstill_t_s: f64,
}

/// The simulated ego actuated directly, without drive-by-wire.
#[derive(Debug)]
struct DirectActuation;

impl VehicleInterface for DirectActuation {
    fn cycle(&mut self, _now_s: f64, _dt_s: f64, cmd: &DbwCommand, _ego: &EgoState) -> VehicleMotion {
        VehicleMotion::Actuate(ActuatorCommand {
            steering_rad: cmd.steering_rad,
            accel_mps2: cmd.accel_mps2,
        })
    }

    fn driver(&self) -> Option<&crate::dbw::driver::MoveboxDriver> {
        None
    }

    fn driver_mut(&mut self) -> Option<&mut crate::dbw::driver::MoveboxDriver> {
        None
    }

    fn counters(&self) -> Vec<(String, u64)> {
        Vec::new()
    }

    fn name(&self) -> String {
        "sim".into()
    }
}

/// The vehicle core.
#[derive(Debug)]
pub struct VehicleCore {
    id: String,
    map_name: String,
    params: CoreParams,
    path: Polyline,
    sim: SimWorld,
    vehicle: Box<dyn VehicleInterface>,
    tracker: PathTracker,
    autonomy: Option<Autonomy>,
    inputs: AutonomyInputs,
    planner_name: String,
    planner_ms: f64,
    grants: GrantManager,
    validator: CommandValidator,
    deadman: Deadman,
    modes: ModeMachine,
    remote: Option<ValidCommand>,
    actuators: ActuatorCommand,
    rejected: BTreeMap<&'static str, u64>,
    decode_errors: BTreeMap<String, u64>,
    grant_refusals: BTreeMap<&'static str, u64>,
    latency: LatencyRecorder,
    applied: u64,
    deadline_misses: u64,
    t_s: f64,
    progress_m: f64,
    distance_m: f64,
    goal_reached: bool,
    last_seq: u64,
    last_command_t_s: f64,
    last_command_sent_t_s: f64,
    safe_stop_t_s: f64,
    standstill_t_s: f64,
    safe_stops: Vec<SafeStopRecord>,
    /// Clock-offset estimators by tower id (the most recent few).
    clocks: BTreeMap<String, (f64, ClockSync)>,
    /// Tower whose clock the diagnostics show (the last to prove itself).
    clock_tower: String,
    /// What put the vehicle in its current SafeStop.
    stop_cause: Option<Event>,
    /// The grant live when that SafeStop began: its token may resume.
    stop_authority: Option<Grant>,
    /// The planner (on its thread) still runs.
    planner_alive: bool,
    /// Commands the agent dropped at its rate bound before decoding.
    rate_limited: u64,
    gaps: CommandGaps,
}

/// Gaps between consecutive applied commands of one grant: at the sender
/// (its stamps: a stall of the tower) and at arrival (the link or the
/// vehicle). Where a long gap was made is the difference of the two.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct CommandGaps {
    /// Largest gap between the send times, ms.
    pub send_max_ms: f64,
    /// Largest gap between the arrivals, ms.
    pub arrival_max_ms: f64,
    /// Send gaps above 100 ms.
    pub send_over_100ms: u64,
    /// Arrival gaps above 100 ms.
    pub arrival_over_100ms: u64,
    /// The five largest arrival gaps: (arrival time s, arrival gap ms, send gap ms).
    pub largest: Vec<(f64, f64, f64)>,
    #[serde(skip)]
    last: Option<(f64, f64)>,
}

impl CommandGaps {
    fn record(&mut self, sent_s: f64, arrived_s: f64) {
        if let Some((ls, la)) = self.last {
            let (gs, ga) = ((sent_s - ls) * 1e3, (arrived_s - la) * 1e3);
            self.send_max_ms = self.send_max_ms.max(gs);
            self.arrival_max_ms = self.arrival_max_ms.max(ga);
            self.send_over_100ms += (gs > 100.0) as u64;
            self.arrival_over_100ms += (ga > 100.0) as u64;
            self.largest.push((arrived_s, ga, gs));
            self.largest.sort_by(|a, b| b.1.total_cmp(&a.1));
            self.largest.truncate(5);
        }
        self.last = Some((sent_s, arrived_s));
    }
}

/// Towers whose clocks are tracked at once; the least recently heard goes.
const MAX_CLOCKS: usize = 16;

fn count<K: Ord>(map: &mut BTreeMap<K, u64>, k: K) {
    *map.entry(k).or_insert(0) += 1;
}

fn counters<K: ToString>(map: &BTreeMap<K, u64>) -> Vec<Counter> {
    map.iter()
        .map(|(k, v)| Counter {
            name: k.to_string(),
            count: *v,
        })
        .collect()
}

impl VehicleCore {
    /// New core driving `sim` autonomously along its route to the goal.
    /// `grant_seed` seeds the grant tokens.
    pub fn new(id: &str, map_name: &str, params: CoreParams, sim: SimWorld, grant_seed: u64) -> Self {
        let path = sim.path_to_goal();
        let rejected = RejectReason::ALL.iter().map(|r| (r.as_str(), 0)).collect();
        Self {
            id: id.to_owned(),
            map_name: map_name.to_owned(),
            params,
            sim,
            vehicle: Box::new(DirectActuation),
            tracker: PathTracker::new(params.autonomy),
            autonomy: None,
            inputs: AutonomyInputs::default(),
            planner_name: "tracker".into(),
            planner_ms: 0.0,
            grants: GrantManager::new(params.grant_expiry_ms as u64, grant_seed),
            validator: CommandValidator::new(params.limits),
            deadman: Deadman::new(params.deadman),
            modes: ModeMachine::default(),
            path,
            remote: None,
            actuators: ActuatorCommand::default(),
            rejected,
            decode_errors: BTreeMap::new(),
            grant_refusals: BTreeMap::new(),
            latency: LatencyRecorder::default(),
            applied: 0,
            deadline_misses: 0,
            t_s: 0.0,
            progress_m: 0.0,
            distance_m: 0.0,
            goal_reached: false,
            last_seq: 0,
            last_command_t_s: 0.0,
            last_command_sent_t_s: 0.0,
            safe_stop_t_s: 0.0,
            standstill_t_s: 0.0,
            safe_stops: Vec::new(),
            clocks: BTreeMap::new(),
            clock_tower: String::new(),
            stop_cause: None,
            stop_authority: None,
            planner_alive: true,
            rate_limited: 0,
            gaps: CommandGaps::default(),
        }
    }

    /// The planner thread died (or came back): a dead planner stops the car
    /// at the next step of autonomous driving.
    pub fn set_planner_alive(&mut self, alive: bool) {
        self.planner_alive = alive;
    }

    /// Samples the agent dropped at its rate bounds so far.
    pub fn set_rate_limited(&mut self, n: u64) {
        self.rate_limited = n;
    }

    /// Adds the clock exchange a request or command of `tower` carries,
    /// received at `now_s`. Call only once the sender proved itself (holds
    /// the grant with its token, or asks while nobody holds it).
    fn clock_sample(&mut self, tower: &str, echo_t_s: f64, echo_ns: u64, stamp_ns: u64, now_s: f64) {
        if !self.clocks.contains_key(tower) && self.clocks.len() >= MAX_CLOCKS {
            let oldest = self
                .clocks
                .iter()
                .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
                .map(|(k, _)| k.clone());
            if let Some(k) = oldest {
                self.clocks.remove(&k);
            }
        }
        let params = self.params.clock;
        let entry = self
            .clocks
            .entry(tower.to_owned())
            .or_insert_with(|| (now_s, ClockSync::new(params)));
        entry.0 = now_s;
        if entry.1.add(echo_t_s, echo_ns, stamp_ns, now_s) == SampleOutcome::Stepped {
            tracing::warn!(tower, "tower clock stepped: offset re-estimated");
        }
        self.clock_tower = tower.to_owned();
    }

    /// The usable clock estimate of `tower` at `now_s`.
    fn clock_of(&self, tower: &str, now_s: f64) -> Option<ClockEstimate> {
        self.clocks.get(tower).and_then(|(_, c)| c.usable(now_s))
    }

    fn standstill(&self) -> bool {
        self.sim.ego().speed_mps <= self.params.standstill_speed_mps
    }

    /// The drive-by-wire box can take commands (always, without one).
    fn dbw_healthy(&mut self) -> bool {
        let t = self.t_s;
        self.vehicle.driver_mut().is_none_or(|d| d.health(t) == Health::Ok)
    }

    /// Guards of every way out of SafeStop through a request.
    fn may_leave_stop(&mut self) -> Result<(), Refusal> {
        if !self.standstill() {
            return Err(Refusal::NotStandstill);
        }
        if !self.dbw_healthy() {
            return Err(Refusal::DbwUnhealthy);
        }
        if self.stop_cause == Some(Event::DriverReleased) {
            return Err(Refusal::AwaitingEngage);
        }
        Ok(())
    }

    /// Drives the simulated vehicle through the drive-by-wire chain
    /// (driver → CAN → ECU emulator) instead of directly.
    pub fn with_drive_by_wire(mut self, link: SimDbwLink) -> Self {
        self.vehicle = Box::new(link);
        self
    }

    /// Drives `vehicle` (a car on a CAN bus, …) instead of the simulated ego:
    /// the world then follows the vehicle's measured motion.
    pub fn with_vehicle(mut self, vehicle: Box<dyn VehicleInterface>) -> Self {
        self.vehicle = vehicle;
        self
    }

    /// The vehicle interface's name (`sim`, `sim-dbw`, `can:<bus>`).
    pub fn vehicle_name(&self) -> String {
        self.vehicle.name()
    }

    /// Feeds the autonomy from `inputs` (default: the simulator's ground truth).
    pub fn with_inputs(mut self, inputs: AutonomyInputs) -> Self {
        self.inputs = inputs;
        self
    }

    /// What the autonomy is fed.
    pub fn inputs(&self) -> AutonomyInputs {
        self.inputs
    }

    /// Drives autonomously with a planner instead of the path tracker.
    /// `planner_name` is what the status reports.
    pub fn with_planner(mut self, autonomy: Autonomy, planner_name: &str) -> Self {
        self.autonomy = Some(autonomy);
        self.planner_name = planner_name.to_owned();
        self
    }

    /// The planner-driven autonomy, when in use.
    pub fn autonomy_mut(&mut self) -> Option<&mut Autonomy> {
        self.autonomy.as_mut()
    }

    /// A planning request when one is due in autonomous mode (for a planner
    /// running on another thread; see [`Autonomy::take_planner`]).
    pub fn planning_request(&mut self, now_s: f64) -> Option<PlanRequest> {
        if !matches!(self.mode(), Mode::Autonomous | Mode::AssistanceRequested) {
            return None;
        }
        if !self.autonomy.as_ref()?.due(now_s) {
            return None;
        }
        let ego = self.inputs.ego(&self.sim);
        let objects = self.inputs.objects(&self.sim);
        let a = self.autonomy.as_mut()?;
        let r = a.request(now_s, &ego, &objects);
        if r.is_some() {
            a.mark_pending();
        }
        r
    }

    /// A plan computed elsewhere, and the planner's wall time for it.
    pub fn accept_plan(&mut self, plan: Plan, planner_ms: f64) {
        if let Some(a) = &mut self.autonomy {
            a.accept(plan);
            self.planner_ms = planner_ms;
        }
    }

    /// The last plan as a message, stamped `stamp_ns`.
    pub fn plan_msg(&self, stamp_ns: u64) -> Option<PlanSet> {
        let plan = self.autonomy.as_ref()?.plan()?;
        // Rear-axle poses and speeds of a trajectory, with its candidate's data.
        let traj = |t: &crate::planning::Trajectory| PlannedTrajectory {
            poses: t
                .states
                .iter()
                .map(|x| Pose2D {
                    x_m: x[0],
                    y_m: x[1],
                    yaw_rad: x[2],
                })
                .collect(),
            speeds_mps: t.states.iter().map(|x| x[3]).collect(),
            ..Default::default()
        };
        let candidate = |c: &crate::planning::Candidate| PlannedTrajectory {
            class_id: c.class_id.unwrap_or(0),
            class_label: c.class_label.clone(),
            cost: c.cost,
            feasible: c.feasible,
            max_slack_m: c.max_slack_m,
            guided: c.guided,
            ..traj(&c.trajectory)
        };
        let chosen = match plan.chosen() {
            Some(c) => candidate(c),
            None => PlannedTrajectory {
                class_label: "braking".into(),
                ..traj(&plan.trajectory)
            },
        };
        Some(PlanSet {
            header: Some(header(&self.id, stamp_ns)),
            planner: self.planner_name.clone(),
            t0_s: plan.trajectory.t0_s,
            dt_s: plan.trajectory.dt_s,
            chosen: Some(chosen),
            alternatives: plan
                .candidates
                .iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != plan.chosen)
                .map(|(_, c)| candidate(c))
                .collect(),
            braking: plan.braking,
            planner_ms: self.planner_ms,
        })
    }

    /// Gaps between consecutive applied commands.
    pub fn command_gaps(&self) -> &CommandGaps {
        &self.gaps
    }

    /// Every SafeStop so far (the first 1024).
    pub fn safe_stops(&self) -> &[SafeStopRecord] {
        &self.safe_stops
    }

    /// The drive-by-wire chain, when in use.
    pub fn dbw(&self) -> Option<&SimDbwLink> {
        self.vehicle.as_sim_link_ref()
    }

    /// The drive-by-wire chain, mutable (frame injection, traffic mirroring).
    pub fn dbw_mut(&mut self) -> Option<&mut SimDbwLink> {
        self.vehicle.as_sim_link()
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.modes.mode()
    }

    /// Simulated ground truth.
    pub fn sim(&self) -> &SimWorld {
        &self.sim
    }

    /// Current actuator targets.
    pub fn actuators(&self) -> ActuatorCommand {
        self.actuators
    }

    /// True once the route's end was reached in autonomous mode and the car stopped.
    pub fn goal_reached(&self) -> bool {
        self.goal_reached
    }

    /// Metres driven so far.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Vehicle time of the last step.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    /// Counts a sample that could not be decoded, by key and reason.
    pub fn count_decode_error(&mut self, key: &str, reason: &str) {
        count(&mut self.decode_errors, format!("{key}:{reason}"));
    }

    /// Counts a control-loop cycle that started late.
    pub fn count_deadline_miss(&mut self) {
        self.deadline_misses += 1;
    }

    /// Raises `event`; `authority` is the grant that was live when it
    /// happened (kept as the authority to leave a SafeStop it causes).
    fn raise(&mut self, event: Event, detail: Option<&str>, authority: Option<Grant>) {
        let Some(to) = self.modes.apply(self.t_s, event, detail) else {
            return;
        };
        match to {
            Mode::SafeStop => {
                self.safe_stop_t_s = self.t_s;
                self.standstill_t_s = 0.0;
                self.deadman.disarm();
                self.stop_cause = Some(event);
                self.stop_authority = authority;
                if self.safe_stops.len() < 1024 {
                    self.safe_stops.push(SafeStopRecord {
                        cause: event,
                        reason: self.modes.log().last().map(|m| m.reason.clone()).unwrap_or_default(),
                        last_command_t_s: self.last_command_t_s,
                        last_command_sent_t_s: self.last_command_sent_t_s,
                        safe_stop_t_s: self.t_s,
                        standstill_t_s: 0.0,
                    });
                }
            }
            Mode::Autonomous => {
                self.tracker.reset();
                let ego = self.sim.ego().pose.p;
                // Remote driving may have gone anywhere: find the ego on the
                // whole route again, not near where autonomy last saw it.
                self.progress_m = self.path.project(ego, None).s;
                if let Some(a) = &mut self.autonomy {
                    a.reset(self.t_s, ego);
                }
                self.deadman.disarm();
            }
            _ => {}
        }
        if to != Mode::SafeStop {
            self.stop_cause = None;
            self.stop_authority = None;
        }
    }

    /// A decoded drive command arrived at vehicle time `now_s`. Applied to
    /// the actuators at once when valid; its age comes from its sender's
    /// stamp through the holder's estimated clock offset.
    pub fn on_drive_command(&mut self, now_s: f64, cmd: &DriveCommand) -> Result<ValidCommand, RejectReason> {
        let remote = self.mode() == Mode::Remote;
        let proven = match (self.grants.current(), &cmd.header) {
            (Some(g), Some(h)) => (g.holder == h.source_id && g.token == cmd.grant_token).then(|| h.clone()),
            _ => None,
        };
        let age_s = proven.and_then(|h| {
            self.clock_sample(
                &h.source_id,
                cmd.echo_clock_t_s,
                cmd.echo_received_ns,
                h.stamp_ns,
                now_s,
            );
            let e = self.clock_of(&h.source_id, now_s)?;
            // The sender's stamp on the vehicle's clock.
            let sent_s = (h.stamp_ns as i64).saturating_sub(e.offset_ns) as f64 * 1e-9;
            Some(now_s - sent_s)
        });
        match self.validator.validate(self.grants.current(), remote, age_s, cmd) {
            Ok(v) => {
                self.actuators = ActuatorCommand {
                    steering_rad: v.steering_rad,
                    accel_mps2: v.accel_mps2,
                };
                self.remote = Some(v);
                self.deadman.feed(now_s - v.age_s);
                self.grants.renew((now_s * 1000.0) as u64);
                self.latency.record_s(v.age_s);
                self.applied += 1;
                self.last_seq = v.seq;
                self.last_command_t_s = now_s;
                self.last_command_sent_t_s = self.last_command_sent_t_s.max(now_s - v.age_s);
                self.gaps.record(now_s - v.age_s, now_s);
                Ok(v)
            }
            Err(r) => {
                count(&mut self.rejected, r.as_str());
                Err(r)
            }
        }
    }

    /// A grant request (already decoded) at vehicle time `now_s`.
    pub fn on_grant_request(&mut self, now_s: f64, req: &GrantRequest) -> GrantOutcome {
        self.t_s = self.t_s.max(now_s);
        let tower = req.header.as_ref().map(|h| h.source_id.clone()).unwrap_or_default();
        let result: Result<u64, Refusal> = match Action::try_from(req.action) {
            _ if tower.is_empty() => Err(Refusal::Malformed),
            _ if self.mode() == Mode::Manual => Err(Refusal::Manual),
            Ok(Action::Acquire) => self.acquire(now_s, &tower, req),
            Ok(Action::Release) => self.release(&tower, req),
            Ok(Action::ResumeAutonomy) => self.resume(&tower, req),
            _ => Err(Refusal::Malformed),
        };
        if let Err(r) = &result {
            count(&mut self.grant_refusals, r.reason());
        }
        let holder = self.grants.current().map(|g| g.holder.clone()).unwrap_or_default();
        GrantOutcome {
            reply: GrantReply {
                header: None,
                granted: result.as_ref().is_ok_and(|t| *t != 0),
                grant_token: *result.as_ref().unwrap_or(&0),
                expiry_ms: self.params.grant_expiry_ms,
                holder,
                reason: result.as_ref().err().map(|r| r.to_string()).unwrap_or_default(),
                mode: self.mode() as i32,
            },
            refusal: result.err(),
        }
    }

    /// Acquire: proof first (a name alone changes nothing, not even the
    /// clock estimate), then the vehicle's health and the clock.
    fn acquire(&mut self, now_s: f64, tower: &str, req: &GrantRequest) -> Result<u64, Refusal> {
        let now_ms = (now_s * 1000.0) as u64;
        if let Some(g) = self.grants.expire(now_ms) {
            if self.mode() == Mode::Remote {
                self.raise(Event::GrantExpired, None, Some(g));
            }
        }
        if let Some(g) = self.grants.current() {
            if g.holder != tower {
                return Err(Refusal::HeldByOther(g.holder.clone()));
            }
            if g.token != req.grant_token {
                return Err(Refusal::BadToken);
            }
        }
        let stamp_ns = req.header.as_ref().map_or(0, |h| h.stamp_ns);
        self.clock_sample(tower, req.echo_clock_t_s, req.echo_received_ns, stamp_ns, now_s);
        if self.mode() == Mode::SafeStop {
            self.may_leave_stop()?;
        } else if !self.dbw_healthy() {
            return Err(Refusal::DbwUnhealthy);
        }
        if self.clock_of(tower, now_s).is_none() {
            return Err(Refusal::ClockUnsynchronised);
        }
        let g = self.grants.acquire(now_ms, tower, req.grant_token)?;
        self.validator.reset();
        self.remote = None;
        self.actuators = ActuatorCommand {
            steering_rad: self.sim.ego().steering_rad,
            accel_mps2: 0.0,
        };
        self.raise(Event::Granted, None, None);
        self.deadman.arm(now_s);
        self.gaps.last = None;
        Ok(g.token)
    }

    /// Release by the holder with its token: to autonomy, or stop and hold.
    fn release(&mut self, tower: &str, req: &GrantRequest) -> Result<u64, Refusal> {
        let mode = self.mode();
        if mode == Mode::SafeStop && req.resume_autonomy {
            // Leaving a SafeStop: its guards before the grant goes.
            match self.grants.current() {
                Some(g) if g.holder != tower => return Err(Refusal::NotHolder),
                Some(g) if g.token != req.grant_token => return Err(Refusal::BadToken),
                _ => {}
            }
            self.may_leave_stop()?;
        }
        let g = self.grants.release(tower, req.grant_token)?;
        match (mode, req.resume_autonomy) {
            (Mode::Remote | Mode::SafeStop, true) => self.raise(Event::ReleasedToAutonomy, None, None),
            (Mode::Remote, false) => self.raise(Event::ReleasedToHold, None, Some(g)),
            // Already stopped: this tower's token still resumes it.
            (Mode::SafeStop, false) => self.stop_authority = Some(g),
            _ => {}
        }
        Ok(0)
    }

    /// Resume autonomy from SafeStop: the live grant's holder with its
    /// token, or, with none live, the holder of the grant that was live when
    /// the SafeStop began, with that token.
    fn resume(&mut self, tower: &str, req: &GrantRequest) -> Result<u64, Refusal> {
        if self.mode() != Mode::SafeStop {
            return Err(Refusal::NotStopped);
        }
        if self.stop_cause == Some(Event::DriverReleased) {
            return Err(Refusal::AwaitingEngage);
        }
        match (self.grants.current(), &self.stop_authority) {
            (Some(g), _) if g.holder != tower => return Err(Refusal::HeldByOther(g.holder.clone())),
            (Some(g), _) if g.token != req.grant_token => return Err(Refusal::BadToken),
            (Some(_), _) => {}
            (None, Some(a)) if a.holder == tower && a.token == req.grant_token => {}
            (None, _) => return Err(Refusal::NoAuthority),
        }
        self.may_leave_stop()?;
        self.grants.revoke();
        self.raise(Event::AutonomyResumed, None, None);
        Ok(0)
    }

    /// Counts a grant request that could not be decoded.
    pub fn count_grant_refusal(&mut self, reason: &'static str) {
        count(&mut self.grant_refusals, reason);
    }

    /// Advances the world to `now_s` by `dt_s`: grant expiry, deadman, mode
    /// behaviour, physics; returns what the simulated sensors saw.
    pub fn step(&mut self, now_s: f64, dt_s: f64) -> Observations {
        self.t_s = now_s;
        if let Some(g) = self.grants.expire((now_s * 1000.0) as u64) {
            if self.mode() == Mode::Remote {
                self.raise(Event::GrantExpired, None, Some(g));
            }
        }
        self.plan_watchdog(now_s);
        let state = *self.sim.ego();
        match self.mode() {
            Mode::Remote => match self.deadman.stage(now_s) {
                Stage::Expired => {
                    let g = self.grants.current().cloned();
                    self.raise(Event::Deadman, None, g);
                    self.actuators = self.safe_stop_command();
                }
                Stage::Degraded => {
                    let hold = self.remote.map(|r| r.steering_rad).unwrap_or(state.steering_rad);
                    self.actuators = ActuatorCommand {
                        steering_rad: hold,
                        accel_mps2: self.actuators.accel_mps2.min(0.0),
                    };
                }
                Stage::Ok | Stage::Idle => {}
            },
            Mode::SafeStop => self.actuators = self.safe_stop_command(),
            Mode::Autonomous | Mode::AssistanceRequested if self.autonomy.is_some() => {
                let ego = self.inputs.ego(&self.sim);
                let (inputs, sim) = (self.inputs, &self.sim);
                let a = self.autonomy.as_mut().expect("autonomy");
                self.actuators = a.command(now_s, &ego, || inputs.objects(sim));
                let remaining = self.path.length() - self.progress_m;
                if remaining <= self.params.autonomy.goal_tolerance_m
                    && state.speed_mps <= self.params.standstill_speed_mps
                    && !self.goal_reached
                {
                    self.goal_reached = true;
                }
            }
            Mode::Autonomous | Mode::AssistanceRequested => {
                let out = self.tracker.step(dt_s, &self.path, state.pose, state.speed_mps);
                self.actuators = out.command;
                if out.at_goal && state.speed_mps <= self.params.standstill_speed_mps && !self.goal_reached {
                    self.goal_reached = true;
                }
            }
            Mode::Manual | Mode::Unspecified => {
                self.actuators = self.safe_stop_command();
            }
        }
        let before = self.sim.ego().pose.p;
        let mode = self.modes.mode();
        let cmd = DbwCommand {
            enable: mode != Mode::Manual,
            steering_rad: self.actuators.steering_rad,
            accel_mps2: self.actuators.accel_mps2,
            gear: gear::DRIVE,
            hazard: mode == Mode::SafeStop,
            horn: false,
        };
        let obs = match self.vehicle.cycle(now_s, dt_s, &cmd, self.sim.ego()) {
            VehicleMotion::Actuate(applied) => self.sim.step(dt_s, applied),
            VehicleMotion::Measured(ego) => self.sim.step_measured(dt_s, ego),
        };
        self.dbw_mode_logic(now_s);
        let after = *self.sim.ego();
        self.distance_m += after.pose.p.dist(before);
        self.progress_m = self.path.project(after.pose.p, Some((self.progress_m, 10.0))).s;
        if self.mode() == Mode::SafeStop
            && self.standstill_t_s == 0.0
            && after.speed_mps <= self.params.standstill_speed_mps
        {
            self.standstill_t_s = now_s;
            if let Some(r) = self.safe_stops.last_mut() {
                r.standstill_t_s = now_s;
            }
        }
        obs
    }

    /// Autonomous driving on a plan too old, or with a dead planner, is
    /// driving open-loop: SafeStop (the assistance issue will ask for help
    /// here instead).
    fn plan_watchdog(&mut self, now_s: f64) {
        if !matches!(self.mode(), Mode::Autonomous | Mode::AssistanceRequested) {
            return;
        }
        let Some(age_s) = self.autonomy.as_ref().map(|a| a.plan_age_s(now_s)) else {
            return;
        };
        let limit_s = self.params.max_plan_age_ms as f64 * 1e-3;
        if !self.planner_alive {
            self.raise(Event::PlanStale, Some("planner thread stopped"), None);
        } else if age_s > limit_s {
            let detail = format!("plan {:.0} ms old", age_s * 1e3);
            self.raise(Event::PlanStale, Some(&detail), None);
        }
    }

    /// What the drive-by-wire box reports decides `Manual` and faults.
    fn dbw_mode_logic(&mut self, now_s: f64) {
        let Some(driver) = self.vehicle.driver_mut() else {
            return;
        };
        let health = driver.health(now_s);
        let engage = driver.status().driver_engage;
        let mode = self.modes.mode();
        match health {
            Health::DriverOverride if mode != Mode::Manual => {
                self.grants.revoke();
                self.remote = None;
                self.raise(Event::DriverOverride, None, None);
            }
            Health::DriverOverride => {}
            // The safety driver let go: stopped until they engage again.
            _ if mode == Mode::Manual => self.raise(Event::DriverReleased, None, None),
            Health::Fault(why) if self.modes.allows(Event::DbwFault) && mode != Mode::SafeStop => {
                // The box cannot drive: nobody keeps a grant on it.
                let g = self.grants.revoke();
                self.raise(Event::DbwFault, Some(&why), g);
            }
            Health::StatusTimeout if mode != Mode::SafeStop => {
                let g = self.grants.revoke();
                self.raise(Event::DbwStatusTimeout, None, g);
            }
            Health::Ok if mode == Mode::SafeStop && engage && self.standstill() => {
                self.grants.revoke();
                self.raise(Event::DriverEngaged, None, None);
            }
            _ => {}
        }
    }

    fn dbw_counters(&self) -> Vec<Counter> {
        let mut v: Vec<Counter> = self
            .vehicle
            .counters()
            .into_iter()
            .map(|(name, count)| Counter { name, count })
            .collect();
        let Some(driver) = self.vehicle.driver() else { return v };
        let st = driver.status();
        v.push(Counter {
            name: format!("box.mode.{:?}", st.control_mode).to_lowercase(),
            count: 1,
        });
        for f in st.faults.names() {
            v.push(Counter {
                name: format!("box.fault.{f}"),
                count: 1,
            });
        }
        v
    }

    fn safe_stop_command(&self) -> ActuatorCommand {
        ActuatorCommand {
            steering_rad: self.sim.ego().steering_rad,
            accel_mps2: -self.params.safe_stop_decel_mps2,
        }
    }

    fn deadman_stage(&self) -> DeadmanStage {
        match (self.mode(), self.deadman.stage(self.t_s)) {
            (Mode::SafeStop, _) if self.safe_stop_t_s > 0.0 => DeadmanStage::Expired,
            (_, Stage::Idle) => DeadmanStage::Unspecified,
            (_, Stage::Ok) => DeadmanStage::Ok,
            (_, Stage::Degraded) => DeadmanStage::Degraded,
            (_, Stage::Expired) => DeadmanStage::Expired,
        }
    }

    /// The state message, stamped `stamp_ns`.
    pub fn state_msg(&self, stamp_ns: u64) -> VehicleState {
        let s = self.sim.ego();
        VehicleState {
            header: Some(header(&self.id, stamp_ns)),
            t_s: self.t_s,
            pose: Some(Pose2D {
                x_m: s.pose.p.x,
                y_m: s.pose.p.y,
                yaw_rad: s.pose.yaw,
            }),
            speed_mps: s.speed_mps,
            yaw_rate_radps: s.yaw_rate_radps,
            accel_mps2: s.accel_mps2,
            steering_rad: s.steering_rad,
            gear: Gear::Drive as i32,
            mode: self.mode() as i32,
            grant_holder: self.grants.current().map(|g| g.holder.clone()).unwrap_or_default(),
            route_progress_m: self.progress_m,
            route_length_m: self.path.length(),
            deadman: self.deadman_stage() as i32,
            last_cmd_seq: self.last_seq,
            goal_reached: self.goal_reached,
            planner: self.planner_name.clone(),
            plan_class: self
                .autonomy
                .as_ref()
                .and_then(|a| a.plan())
                .map(|p| p.class_label())
                .unwrap_or_default(),
            clock_t_s: self.t_s,
            planner_ok: self.planner_ok(),
        }
    }

    /// The planner runs and, while it drives, its plan is young enough
    /// (true without one; in Remote or SafeStop nothing is planned).
    fn planner_ok(&self) -> bool {
        let limit_s = self.params.max_plan_age_ms as f64 * 1e-3;
        let planning = matches!(self.mode(), Mode::Autonomous | Mode::AssistanceRequested);
        match &self.autonomy {
            None => true,
            Some(a) => self.planner_alive && (!planning || a.plan().is_none() || a.plan_age_s(self.t_s) <= limit_s),
        }
    }

    /// The diagnostics message, stamped `stamp_ns`.
    pub fn diagnostics_msg(&self, stamp_ns: u64) -> Diagnostics {
        let clock = self
            .clocks
            .get(&self.clock_tower)
            .and_then(|(_, c)| c.estimate(self.t_s));
        Diagnostics {
            clock_offset_ns: clock.map_or(0, |e| e.offset_ns),
            clock_uncertainty_ms: clock.map_or(-1.0, |e| e.uncertainty_s * 1e3),
            clock_steps: self.clocks.values().map(|(_, c)| c.steps()).sum(),
            planner_alive: self.planner_alive,
            plan_age_ms: self
                .autonomy
                .as_ref()
                .filter(|a| a.plan().is_some())
                .map_or(-1.0, |a| a.plan_age_s(self.t_s) * 1e3),
            commands_rate_limited: self.rate_limited,
            header: Some(header(&self.id, stamp_ns)),
            uptime_s: self.t_s,
            rejected_commands: counters(&self.rejected),
            decode_errors: counters(&self.decode_errors),
            commands_applied: self.applied,
            deadline_misses: self.deadline_misses,
            command_latency: Some(self.latency.summary()),
            grant_refusals: counters(&self.grant_refusals),
            dbw: self.dbw_counters(),
        }
    }

    /// The full status snapshot, stamped `stamp_ns`.
    pub fn status_msg(&self, stamp_ns: u64) -> Status {
        let l = &self.params.limits;
        Status {
            header: Some(header(&self.id, stamp_ns)),
            state: Some(self.state_msg(stamp_ns)),
            diagnostics: Some(self.diagnostics_msg(stamp_ns)),
            mode_changes: self.modes.log().to_vec(),
            distance_m: self.distance_m,
            map: self.map_name.clone(),
            max_steering_rad: l.max_steering_rad,
            max_accel_mps2: l.max_accel_mps2,
            max_decel_mps2: l.max_decel_mps2,
            max_command_age_ms: l.max_command_age_ms,
            degrade_after_ms: self.params.deadman.degrade_after_ms,
            deadman_ms: self.params.deadman.deadman_ms,
            last_command_t_s: self.last_command_t_s,
            last_command_sent_t_s: self.last_command_sent_t_s,
            safe_stop_t_s: self.safe_stop_t_s,
            standstill_t_s: self.standstill_t_s,
            t_s: self.t_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::VehicleConfig;
    use crate::world::World;
    use std::path::Path;

    const WALL0: u64 = 1_700_000_000_000_000_000;
    const DT: f64 = 0.01;

    fn cfg() -> VehicleConfig {
        VehicleConfig::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml"),
            &[],
        )
        .unwrap()
    }

    fn core() -> (VehicleCore, Polyline) {
        let cfg = cfg();
        let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
        let path = world.sim.path_to_goal();
        (VehicleCore::new("veh", "track", cfg.core, world.sim, 7), path)
    }

    fn wall(t: f64) -> u64 {
        WALL0 + (t * 1e9) as u64
    }

    /// A request sent at `t` by a tower whose clock agrees with `wall`,
    /// echoing a state of vehicle time `t` received at once.
    fn request_at(t: f64, tower: &str, action: Action, token: u64, resume: bool) -> GrantRequest {
        GrantRequest {
            header: Some(header(tower, wall(t))),
            action: action as i32,
            grant_token: token,
            resume_autonomy: resume,
            echo_clock_t_s: t,
            echo_received_ns: wall(t),
        }
    }

    fn ask(c: &mut VehicleCore, t: f64, tower: &str, action: Action, token: u64, resume: bool) -> GrantOutcome {
        c.on_grant_request(t, &request_at(t, tower, action, token, resume))
    }

    /// Acquires the grant for `tower` at `t` and returns its token.
    fn acquire(c: &mut VehicleCore, t: f64, tower: &str) -> u64 {
        let out = ask(c, t, tower, Action::Acquire, 0, false);
        assert!(out.reply.granted, "{:?}", out.refusal);
        out.reply.grant_token
    }

    /// A command sent at `t` (clocks in step), echoing the state of time `t`
    /// received at once.
    fn command(tower: &str, token: u64, seq: u64, t: f64, steer: f64, accel: f64) -> DriveCommand {
        skewed(tower, token, seq, t, steer, accel, 0)
    }

    /// Like [`command`] from a tower whose clock is `skew_ns` ahead of
    /// `wall`. Delivered at `t + d`, it is a command that spent `d` on the link.
    fn skewed(tower: &str, token: u64, seq: u64, t: f64, steer: f64, accel: f64, skew_ns: i64) -> DriveCommand {
        let tower_wall = |t: f64| (wall(t) as i64 + skew_ns) as u64;
        DriveCommand {
            header: Some(header(tower, tower_wall(t))),
            grant_token: token,
            seq,
            steering_rad: steer,
            accel_mps2: accel,
            gear: Gear::Drive as i32,
            echo_clock_t_s: t,
            echo_received_ns: tower_wall(t),
        }
    }

    /// Steps from `t` for `secs`, calling `each` before every step.
    fn run(c: &mut VehicleCore, t: &mut f64, secs: f64, mut each: impl FnMut(&mut VehicleCore, f64, u64)) {
        let n = (secs / DT).round() as u64;
        for i in 0..n {
            *t += DT;
            each(c, *t, i);
            c.step(*t, DT);
        }
    }

    #[test]
    fn autonomy_drives_the_test_track_to_the_goal() {
        let (mut c, path) = core();
        let (mut t, mut max_lat, mut max_v) = (0.0, 0.0f64, 0.0f64);
        while !c.goal_reached() && t < 120.0 {
            t += DT;
            c.step(t, DT);
            let p = c.sim().ego().pose.p;
            max_lat = max_lat.max(path.project(p, None).lateral.abs());
            max_v = max_v.max(c.sim().ego().speed_mps);
        }
        assert!(max_v < 5.0 * 1.05, "speed overshoot to {max_v} m/s");
        assert!(c.goal_reached(), "goal not reached in {t} s");
        let mut t2 = t;
        run(&mut c, &mut t2, 0.1, |_, _, _| {});
        assert!(max_lat < 0.3, "max lateral error {max_lat} m");
        let nominal = path.length() / 5.0;
        assert!(t > nominal && t < nominal * 1.4, "took {t} s for a nominal {nominal} s");
        let end = path.point_at(path.length());
        assert!(
            c.sim().ego().pose.p.dist(end) < 1.5,
            "stopped {} m from the end",
            c.sim().ego().pose.p.dist(end)
        );
        assert_eq!(c.sim().ego().speed_mps, 0.0);
        assert_eq!(c.mode(), Mode::Autonomous);
    }

    #[test]
    fn tmpc_drives_the_test_track_through_the_drive_by_wire_chain() {
        use crate::autonomy::{ego_geometry, make_planner, Autonomy};
        use crate::planning::{PlannerKind, Reference};
        let cfg = cfg();
        let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
        let db = std::sync::Arc::new(crate::dbw::dbc::Database::load(&cfg.dbw.dbc).unwrap());
        let e = &cfg.sim.ego;
        let link = SimDbwLink::new(db, cfg.dbw.driver, cfg.dbw.ecu_emulator, e.track_m, e.wheelbase_m);
        let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
        let goal = world.sim.goal_s_m();
        let planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(e), 1);
        let autonomy = Autonomy::new(
            cfg.planning,
            planner,
            reference,
            cfg.core.autonomy.speed_mps,
            Some(goal),
        );
        let mut c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7)
            .with_drive_by_wire(link)
            .with_planner(autonomy, "tmpc");
        let mut t = 0.0;
        while !c.goal_reached() && t < 90.0 {
            t += DT;
            c.step(t, DT);
            assert_eq!(c.mode(), Mode::Autonomous, "at {t:.2} s: {:?}", c.modes.log());
        }
        assert!(c.goal_reached(), "goal not reached in {t} s");
        assert!(!c.state_msg(0).plan_class.is_empty());
    }

    #[test]
    fn grant_switches_to_remote_and_commands_drive() {
        let (mut c, _) = core();
        let mut t = 0.0;
        let g = ask(&mut c, t, "rct", Action::Acquire, 0, false);
        assert!(g.reply.granted && g.reply.grant_token != 0);
        assert_eq!(c.mode(), Mode::Remote);
        let token = g.reply.grant_token;
        run(&mut c, &mut t, 2.0, |c, t, i| {
            if i % 2 == 0 {
                c.on_drive_command(t, &command("rct", token, i + 1, t, 0.1, 1.0))
                    .unwrap();
            }
        });
        let s = c.sim().ego();
        assert!((s.steering_rad - 0.1).abs() < 1e-9 && s.speed_mps > 1.5, "{s:?}");
        let refused = ask(&mut c, t, "other", Action::Acquire, 0, false);
        assert_eq!(refused.refusal, Some(Refusal::HeldByOther("rct".into())));
        assert_eq!(
            c.on_drive_command(t, &command("other", token, 9999, t, -0.4, 2.0)),
            Err(RejectReason::NotGrantHolder)
        );
        let d = c.diagnostics_msg(0);
        assert_eq!(d.commands_applied, 100);
        assert_eq!(
            d.rejected_commands
                .iter()
                .find(|c| c.name == "not_grant_holder")
                .unwrap()
                .count,
            1
        );
        assert_eq!(
            d.grant_refusals
                .iter()
                .find(|c| c.name == "held_by_other")
                .unwrap()
                .count,
            1
        );
    }

    #[test]
    fn deadman_degrades_then_safe_stops_and_holds() {
        let (mut c, _) = core();
        let mut t = 0.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        run(&mut c, &mut t, 2.0, |c, t, i| {
            if i % 2 == 0 {
                seq += 1;
                c.on_drive_command(t, &command("rct", token, seq, t, 0.05, 1.0))
                    .unwrap();
            }
        });
        let last_cmd = t - DT;
        let v0 = c.sim().ego().speed_mps;
        // 150 ms after the last command: degraded, coasting, steering held.
        run(&mut c, &mut t, 0.16, |_, _, _| {});
        assert_eq!(c.mode(), Mode::Remote);
        assert_eq!(c.state_msg(0).deadman, DeadmanStage::Degraded as i32);
        assert!(c.actuators().accel_mps2 <= 0.0 && (c.actuators().steering_rad - 0.05).abs() < 1e-12);
        let v1 = c.sim().ego().speed_mps;
        assert!(v1 <= v0 + 0.16 * 1.0 + 1e-9, "accelerated only until the degrade time");
        run(&mut c, &mut t, 0.1, |_, _, _| {});
        assert_eq!(c.mode(), Mode::Remote);
        // No acceleration commanded; what the powertrain lag still delivers
        // decays from below 1 m/s² with its time constant.
        let tau = cfg().sim.ego.actuators.powertrain_time_constant_s;
        assert!(
            c.sim().ego().speed_mps <= v1 + 1.0 * tau * (-0.16 / tau).exp() + 1e-9,
            "no acceleration while degraded"
        );
        // At 500 ms: SafeStop.
        run(&mut c, &mut t, 0.25, |_, _, _| {});
        assert_eq!(c.mode(), Mode::SafeStop);
        let st = c.status_msg(0);
        let gap = st.safe_stop_t_s - last_cmd;
        assert!((0.4999..0.52).contains(&gap), "SafeStop {gap} s after the last command");
        // Late commands are refused while the grant is still live.
        assert_eq!(
            c.on_drive_command(t, &command("rct", token, 9_999, t, 0.0, 1.0)),
            Err(RejectReason::NotRemoteMode)
        );
        // Brakes at 3 m/s² (once the brake lag has settled) to standstill and holds.
        run(&mut c, &mut t, 0.3, |_, _, _| {});
        let v = c.sim().ego().speed_mps;
        run(&mut c, &mut t, 0.3, |_, _, _| {});
        assert!(c.sim().ego().speed_mps > 0.0, "still braking, not yet stopped");
        let decel = (v - c.sim().ego().speed_mps) / 0.3;
        assert!((decel - 3.0).abs() < 0.1, "decel {decel}");
        run(&mut c, &mut t, 3.0, |_, _, _| {});
        assert_eq!(c.sim().ego().speed_mps, 0.0);
        assert!(c.status_msg(0).standstill_t_s > 0.0);
        assert_eq!(
            c.on_drive_command(t, &command("rct", token, 10_000, t, 0.0, 1.0)),
            Err(RejectReason::NoGrant),
            "the grant lapsed 3 s after the last command"
        );
        let p = c.sim().ego().pose.p;
        run(&mut c, &mut t, 2.0, |_, _, _| {});
        assert_eq!(c.sim().ego().pose.p, p, "holds");
        assert_eq!(c.mode(), Mode::SafeStop);
        // A new grant (same tower, restarted) takes over again.
        let g = ask(&mut c, t, "rct", Action::Acquire, 0, false);
        assert!(g.reply.granted && g.reply.grant_token != token);
        assert_eq!(c.mode(), Mode::Remote);
        assert_eq!(
            c.on_drive_command(t, &command("rct", token, 10_001, t, 0.0, 1.0)),
            Err(RejectReason::BadToken)
        );
    }

    /// Drives remotely for `secs` from `t` with commands every 20 ms.
    fn drive(c: &mut VehicleCore, t: &mut f64, token: u64, seq: &mut u64, secs: f64, accel: f64) {
        run(c, t, secs, |c, t, i| {
            if i % 2 == 0 {
                *seq += 1;
                c.on_drive_command(t, &command("rct", token, *seq, t, 0.0, accel))
                    .unwrap();
            }
        });
    }

    fn refusal(out: GrantOutcome) -> Option<Refusal> {
        out.refusal
    }

    #[test]
    fn release_to_autonomy_or_to_safe_stop_and_resume_with_the_releasers_token() {
        let (mut c, _) = core();
        let mut t = 1.0;
        let token = acquire(&mut c, t, "rct");
        assert_eq!(
            refusal(ask(&mut c, t, "rct", Action::Release, token ^ 1, true)),
            Some(Refusal::BadToken)
        );
        assert!(refusal(ask(&mut c, t, "rct", Action::Release, token, true)).is_none());
        assert_eq!(c.mode(), Mode::Autonomous);
        run(&mut c, &mut t, 1.0, |_, _, _| {});
        assert!(c.sim().ego().speed_mps > 0.5, "autonomy drives on");

        let token = acquire(&mut c, t, "rct");
        ask(&mut c, t, "rct", Action::Release, token, false);
        assert_eq!(c.mode(), Mode::SafeStop);
        assert_eq!(
            refusal(ask(&mut c, t, "", Action::ResumeAutonomy, 0, false)),
            Some(Refusal::Malformed)
        );
        assert_eq!(
            refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)),
            Some(Refusal::NotStandstill),
            "the stop completes first"
        );
        run(&mut c, &mut t, 3.0, |_, _, _| {});
        // "Stop and hold": nobody resumes without the releasing tower's token.
        for (tower, tok) in [("rct", 0), ("other", token), ("rct", token ^ 1)] {
            assert_eq!(
                refusal(ask(&mut c, t, tower, Action::ResumeAutonomy, tok, false)),
                Some(Refusal::NoAuthority),
                "{tower} {tok}"
            );
        }
        assert_eq!(c.mode(), Mode::SafeStop);
        assert!(refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)).is_none());
        assert_eq!(c.mode(), Mode::Autonomous);
        assert_eq!(
            refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)),
            Some(Refusal::NotStopped)
        );
        let log: Vec<_> = c.status_msg(0).mode_changes.iter().map(|m| m.reason.clone()).collect();
        assert_eq!(
            log,
            [
                "granted",
                "released to autonomy",
                "granted",
                "released",
                "autonomy resumed"
            ]
        );
        let refusals = c.diagnostics_msg(0).grant_refusals;
        let n = |name: &str| refusals.iter().find(|r| r.name == name).map_or(0, |r| r.count);
        assert_eq!((n("no_authority"), n("not_standstill"), n("bad_token")), (3, 1, 1));
    }

    #[test]
    fn resume_after_a_deadman_needs_the_last_holders_token_even_once_the_grant_lapsed() {
        let (mut c, _) = core();
        let mut t = 0.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
        run(&mut c, &mut t, 4.0, |_, _, _| {});
        assert_eq!(c.mode(), Mode::SafeStop);
        assert!(c.state_msg(0).grant_holder.is_empty(), "lapsed");
        assert_eq!(
            refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, 0, false)),
            Some(Refusal::NoAuthority),
            "a name with no token: the hole of the old rule"
        );
        assert_eq!(
            refusal(ask(&mut c, t, "anyone", Action::ResumeAutonomy, 0, false)),
            Some(Refusal::NoAuthority)
        );
        assert!(refusal(ask(&mut c, t, "rct", Action::ResumeAutonomy, token, false)).is_none());
        assert_eq!(c.mode(), Mode::Autonomous);
    }

    #[test]
    fn a_held_grant_is_not_taken_by_naming_its_holder() {
        let (mut c, _) = core();
        let mut t = 0.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
        // A peer that read "rct" from the state stream asks in its name.
        let out = ask(&mut c, t, "rct", Action::Acquire, 0, false);
        assert_eq!(out.refusal, Some(Refusal::BadToken));
        assert!(!out.reply.granted && out.reply.grant_token == 0);
        // The real holder drives on, undisturbed.
        drive(&mut c, &mut t, token, &mut seq, 0.5, 1.0);
        assert_eq!(c.mode(), Mode::Remote);
        assert_eq!(c.diagnostics_msg(0).commands_applied, seq);
        // With its token it may re-acquire (a reconnect): new token, old one dead.
        let again = ask(&mut c, t, "rct", Action::Acquire, token, false);
        let fresh = again.reply.grant_token;
        assert!(again.reply.granted && fresh != token);
        assert_eq!(
            c.on_drive_command(t, &command("rct", token, seq + 1, t, 0.0, 0.0)),
            Err(RejectReason::BadToken)
        );
    }

    /// (The drive-by-wire health guard: `vehicle/agent/tests/drive_by_wire.rs`.)
    #[test]
    fn acquire_from_safe_stop_waits_for_standstill() {
        let (mut c, _) = core();
        let mut t = 0.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        drive(&mut c, &mut t, token, &mut seq, 2.0, 1.0);
        run(&mut c, &mut t, 0.6, |_, _, _| {});
        assert_eq!(c.mode(), Mode::SafeStop);
        assert!(c.sim().ego().speed_mps > 0.5, "still braking");
        assert_eq!(
            refusal(ask(&mut c, t, "rct", Action::Acquire, token, false)),
            Some(Refusal::NotStandstill)
        );
        run(&mut c, &mut t, 3.0, |_, _, _| {});
        assert!(ask(&mut c, t, "rct", Action::Acquire, token, false).reply.granted);
    }

    #[test]
    fn the_deadman_measures_the_commands_age_not_their_arrival() {
        // A steady 300 ms one-way delay on commands that were fresh a moment
        // ago: every command arrives 300 ms old, so none is applied and the
        // deadman ends in SafeStop 500 ms after the last fresh one was sent.
        let (mut c, _) = core();
        let mut t = 0.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
        let last_fresh = t - DT;
        let mut entered = None;
        run(&mut c, &mut t, 2.0, |c, now, i| {
            if i % 2 == 0 {
                seq += 1;
                let _ = c.on_drive_command(now, &command("rct", token, seq, now - 0.300, 0.0, 1.0));
            }
            if entered.is_none() && c.mode() == Mode::SafeStop {
                entered = Some(now);
            }
        });
        let entered = entered.expect("SafeStop under a constant 300 ms delay");
        assert!(
            (entered - last_fresh - 0.5).abs() < 0.03,
            "SafeStop {:.3} s after",
            entered - last_fresh
        );
        let d = c.diagnostics_msg(0);
        assert!(d.rejected_commands.iter().any(|r| r.name == "too_old" && r.count > 10));

        // 240 ms: applied, but the freshest command is older than the degrade
        // age, so no acceleration reaches the car.
        let (mut c, _) = core();
        let mut t = 0.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        drive(&mut c, &mut t, token, &mut seq, 1.0, 1.0);
        run(&mut c, &mut t, 1.0, |c, now, i| {
            if i % 2 == 0 {
                seq += 1;
                c.on_drive_command(now, &command("rct", token, seq, now - 0.240, 0.0, 1.0))
                    .unwrap();
            }
        });
        assert_eq!(c.mode(), Mode::Remote);
        assert_eq!(c.state_msg(0).deadman, DeadmanStage::Degraded as i32);
        assert!(c.actuators().accel_mps2 <= 0.0);
        let p99 = c.diagnostics_msg(0).command_latency.unwrap().p99_ms;
        assert!((239.0..=242.0).contains(&p99), "latency is the commands' age: {p99} ms");
    }

    #[test]
    fn a_tower_clock_step_applies_no_stale_command_and_stops_nothing() {
        for step_ns in [2_000_000_000i64, -2_000_000_000] {
            let (mut c, _) = core();
            let mut t = 1.0;
            let token = acquire(&mut c, t, "rct");
            let mut seq = 0;
            let mut applied_stale = 0;
            // 10 ms each way; the tower's wall clock jumps by ±2 s at 3 s.
            run(&mut c, &mut t, 4.0, |c, now, i| {
                if i % 2 == 0 {
                    seq += 1;
                    let sent = now - 0.010;
                    let skew = if now >= 3.0 { step_ns } else { 0 };
                    let mut cmd = skewed("rct", token, seq, sent, 0.0, 0.5, skew);
                    cmd.echo_clock_t_s = sent - 0.010;
                    cmd.echo_received_ns = (wall(sent) as i64 + skew) as u64;
                    if let Ok(v) = c.on_drive_command(now, &cmd) {
                        applied_stale += (v.age_s > 0.05) as u32;
                    }
                    // A command held 400 ms in a queue never counts as fresh.
                    if i % 50 == 0 {
                        seq += 1;
                        let old = skewed("rct", token, seq, now - 0.4, 0.0, 0.5, skew);
                        assert!(c.on_drive_command(now, &old).is_err(), "stale at {now}");
                    }
                }
            });
            assert_eq!(applied_stale, 0);
            assert_eq!(c.mode(), Mode::Remote, "no false SafeStop: {:?}", c.modes.log());
            let d = c.diagnostics_msg(0);
            assert_eq!(d.clock_steps, 1, "{step_ns}");
            assert!((d.clock_offset_ns - WALL0 as i64 - step_ns).abs() < 1_000_000, "{d:?}");
            assert!(d.clock_uncertainty_ms < 11.0, "{d:?}");
        }
    }

    #[test]
    fn no_grant_or_command_while_the_clock_offset_is_unknown_or_too_uncertain() {
        let (mut c, _) = core();
        let t = 1.0;
        // No state echoed yet.
        let mut req = request_at(t, "rct", Action::Acquire, 0, false);
        req.echo_received_ns = 0;
        assert_eq!(c.on_grant_request(t, &req).refusal, Some(Refusal::ClockUnsynchronised));
        // A 400 ms round trip: the offset is known to ±200 ms, beyond the bound.
        let mut req = request_at(t - 0.4, "rct", Action::Acquire, 0, false);
        req.echo_clock_t_s = t - 0.4;
        assert_eq!(c.on_grant_request(t, &req).refusal, Some(Refusal::ClockUnsynchronised));
        let token = acquire(&mut c, t, "rct");
        assert_eq!(c.mode(), Mode::Remote);
        // Once the estimate has aged out of its window, commands are refused.
        let later = t + c.params.clock.window_s + 1.0;
        let mut cmd = command("rct", token, 1, later, 0.0, 0.0);
        cmd.echo_received_ns = 0;
        assert_eq!(c.on_drive_command(later, &cmd), Err(RejectReason::ClockUnsynchronised));
    }

    #[test]
    fn a_stale_plan_or_a_dead_planner_stops_autonomy() {
        use crate::autonomy::{ego_geometry, make_planner, Autonomy};
        use crate::planning::{PlannerKind, Reference};
        let cfg = cfg();
        let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
        let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
        let goal = world.sim.goal_s_m();
        let mut planner = make_planner(PlannerKind::Tmpc, &cfg.planning, ego_geometry(&cfg.sim.ego), 1).unwrap();
        let autonomy = Autonomy::new(cfg.planning, None, reference.clone(), 3.0, Some(goal));
        let mut c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7).with_planner(autonomy, "tmpc");
        // A planner "thread" answering in 30 ms, until it stalls at 3 s.
        let mut t = 0.0;
        let mut pending: Option<(f64, PlanRequest)> = None;
        let mut stale_at = None;
        run(&mut c, &mut t, 4.0, |c, now, _| {
            if let Some((due, req)) = pending.take() {
                if now >= due {
                    let plan = Autonomy::run(planner.as_mut(), &reference, 3.0, Some(goal), &req);
                    c.accept_plan(plan, 30.0);
                } else {
                    pending = Some((due, req));
                }
            }
            if let Some(req) = c.planning_request(now) {
                if now < 3.0 {
                    pending = Some((now + 0.03, req));
                }
            }
            if stale_at.is_none() && c.mode() == Mode::SafeStop {
                stale_at = Some(now);
            }
        });
        let stale_at = stale_at.expect("SafeStop once the plans stop");
        // The last request went out before 3.0 and its plan is 300 ms old 0.3 s later.
        assert!((3.2..=3.35).contains(&stale_at), "stopped at {stale_at}");
        assert_eq!(c.safe_stops()[0].cause, Event::PlanStale);
        assert!(
            c.state_msg(0).planner_ok,
            "stopped, nothing to plan: the planner is not to blame"
        );
        assert!(c.diagnostics_msg(0).plan_age_ms > 300.0);

        // A dead planner thread: at once.
        let (mut c, _) = core();
        let cfg2 = cfg.clone();
        let autonomy = Autonomy::new(cfg2.planning, None, reference.clone(), 3.0, Some(goal));
        c = c.with_planner(autonomy, "tmpc");
        c.set_planner_alive(false);
        c.step(0.01, DT);
        assert_eq!(c.mode(), Mode::SafeStop);
        assert!(c.status_msg(0).mode_changes[0]
            .reason
            .contains("planner thread stopped"));
        assert!(!c.diagnostics_msg(0).planner_alive);
    }

    #[test]
    fn hand_back_after_40_m_of_remote_driving_finds_the_ego_on_the_route_again() {
        use crate::autonomy::Autonomy;
        use crate::planning::Reference;
        let cfg = cfg();
        let world = World::load(&cfg.world, cfg.sim, &Default::default()).unwrap();
        let path = world.sim.path_to_goal();
        let reference = Reference::new(world.sim.path().clone(), world.sim.boundaries(), 1.0);
        let autonomy = Autonomy::new(cfg.planning, None, reference, 3.0, Some(world.sim.goal_s_m()));
        let mut c = VehicleCore::new("veh", "track", cfg.core, world.sim, 7).with_planner(autonomy, "tmpc");
        let mut t = 0.0;
        let token = acquire(&mut c, t, "rct");
        let mut seq = 0;
        let start = c.sim().ego().pose.p;
        while c.sim().ego().pose.p.dist(start) < 40.0 && t < 30.0 {
            drive(&mut c, &mut t, token, &mut seq, 0.2, 1.0);
        }
        ask(&mut c, t, "rct", Action::Release, token, true);
        assert_eq!(c.mode(), Mode::Autonomous);
        let truth = path.project(c.sim().ego().pose.p, None).s;
        assert!(truth > 35.0, "{truth}");
        let req = c.planning_request(t).expect("a plan is due at hand-back");
        // The plan starts `plan_lead_ms` ahead: where the car, braking
        // without a plan, will be by then.
        let lead = cfg.planning.plan_lead_ms * 1e-3;
        let ahead = c.sim().ego().speed_mps * lead;
        assert!(
            (req.x0[5] - truth) > -0.5 && (req.x0[5] - truth) < ahead + 0.5,
            "planner starts at {} m, the ego is at {truth} m and covers at most {ahead} m in the lead",
            req.x0[5]
        );
        assert!((c.progress_m - truth).abs() < 0.5);
    }

    #[test]
    fn grant_expires_without_commands() {
        let (mut c, _) = core();
        let mut t = 0.0;
        acquire(&mut c, t, "rct");
        run(&mut c, &mut t, 3.1, |_, _, _| {});
        assert_eq!(c.mode(), Mode::SafeStop, "deadman first");
        assert!(c.state_msg(0).grant_holder.is_empty(), "then the grant lapsed");
        assert!(ask(&mut c, t, "other", Action::Acquire, 0, false).reply.granted);
    }

    #[test]
    fn same_seed_same_run() {
        let go = || {
            let (mut c, _) = core();
            let mut t = 0.0;
            let token = acquire(&mut c, 0.0, "rct");
            run(&mut c, &mut t, 1.0, |c, t, i| {
                let _ = c.on_drive_command(t, &command("rct", token, i + 1, t, 0.2, 0.5));
            });
            (token, c.sim().ego().pose.p)
        };
        assert_eq!(go(), go());
    }
}
