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
use crate::dbw::movebox::gear;
use crate::dbw::sim_link::SimDbwLink;
use crate::modes::ModeMachine;
use crate::planning::Plan;
use crate::sim::{Observations, SimWorld};
use crate::teleop::{
    CommandLimits, CommandValidator, Deadman, DeadmanParams, GrantManager, Refusal, RejectReason, Stage, ValidCommand,
};
use std::collections::BTreeMap;
use tandem_common::codec::header;
use tandem_common::geometry::Polyline;
use tandem_common::msg::{
    grant_request::Action, Counter, DeadmanStage, Diagnostics, DriveCommand, Gear, GrantReply, GrantRequest, Mode,
    PlanSet, PlannedTrajectory, Pose2D, Status, VehicleState,
};
use tandem_common::stats::LatencyRecorder;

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
    /// Why.
    pub reason: String,
    /// Arrival of the last applied remote command (0 if none yet).
    pub last_command_t_s: f64,
    /// SafeStop entry.
    pub safe_stop_t_s: f64,
    /// Standstill (0 while still moving).
    pub standstill_t_s: f64,
}

/// The vehicle core.
#[derive(Debug)]
pub struct VehicleCore {
    id: String,
    map_name: String,
    params: CoreParams,
    path: Polyline,
    sim: SimWorld,
    dbw: Option<SimDbwLink>,
    tracker: PathTracker,
    autonomy: Option<Autonomy>,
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
    safe_stop_t_s: f64,
    standstill_t_s: f64,
    safe_stops: Vec<SafeStopRecord>,
}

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
            dbw: None,
            tracker: PathTracker::new(params.autonomy),
            autonomy: None,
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
            safe_stop_t_s: 0.0,
            standstill_t_s: 0.0,
            safe_stops: Vec::new(),
        }
    }

    /// Drives the simulated vehicle through the drive-by-wire chain
    /// (driver → CAN → ECU emulator) instead of directly.
    pub fn with_drive_by_wire(mut self, link: SimDbwLink) -> Self {
        self.dbw = Some(link);
        self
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
        let ego = *self.sim.ego();
        let objects = self.sim.objects();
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

    /// Every SafeStop so far (the first 1024).
    pub fn safe_stops(&self) -> &[SafeStopRecord] {
        &self.safe_stops
    }

    /// The drive-by-wire chain, when in use.
    pub fn dbw(&self) -> Option<&SimDbwLink> {
        self.dbw.as_ref()
    }

    /// The drive-by-wire chain, mutable (frame injection, traffic mirroring).
    pub fn dbw_mut(&mut self) -> Option<&mut SimDbwLink> {
        self.dbw.as_mut()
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

    fn enter(&mut self, to: Mode, reason: &str) {
        if self.modes.set(self.t_s, to, reason) {
            match to {
                Mode::SafeStop => {
                    self.safe_stop_t_s = self.t_s;
                    self.standstill_t_s = 0.0;
                    self.deadman.disarm();
                    if self.safe_stops.len() < 1024 {
                        self.safe_stops.push(SafeStopRecord {
                            reason: reason.to_owned(),
                            last_command_t_s: self.last_command_t_s,
                            safe_stop_t_s: self.t_s,
                            standstill_t_s: 0.0,
                        });
                    }
                }
                Mode::Autonomous => {
                    self.tracker.reset();
                    if let Some(a) = &mut self.autonomy {
                        a.reset(self.t_s);
                    }
                    self.deadman.disarm();
                }
                _ => {}
            }
        }
    }

    /// A decoded drive command arrived at vehicle time `now_s` and wall time
    /// `now_wall_ns`. Applied to the actuators at once when valid.
    pub fn on_drive_command(
        &mut self,
        now_s: f64,
        now_wall_ns: u64,
        cmd: &DriveCommand,
    ) -> Result<ValidCommand, RejectReason> {
        let remote = self.mode() == Mode::Remote;
        match self.validator.validate(self.grants.current(), remote, now_wall_ns, cmd) {
            Ok(v) => {
                self.actuators = ActuatorCommand {
                    steering_rad: v.steering_rad,
                    accel_mps2: v.accel_mps2,
                };
                self.remote = Some(v);
                self.deadman.feed(now_s);
                self.grants.renew((now_s * 1000.0) as u64);
                self.latency.record_s(v.age_s);
                self.applied += 1;
                self.last_seq = v.seq;
                self.last_command_t_s = now_s;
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
        let tower = req.header.as_ref().map(|h| h.source_id.clone()).unwrap_or_default();
        let now_ms = (now_s * 1000.0) as u64;
        let result: Result<u64, Refusal> = match Action::try_from(req.action) {
            _ if tower.is_empty() => Err(Refusal::Malformed),
            _ if self.mode() == Mode::Manual => Err(Refusal::Manual),
            Ok(Action::Acquire) => self.grants.acquire(now_ms, &tower).map(|g| {
                self.validator.reset();
                self.remote = None;
                self.actuators = ActuatorCommand {
                    steering_rad: self.sim.ego().steering_rad,
                    accel_mps2: 0.0,
                };
                self.enter(Mode::Remote, "granted");
                self.deadman.arm(now_s);
                g.token
            }),
            Ok(Action::Release) => self.grants.release(&tower, req.grant_token).map(|_| {
                if self.mode() == Mode::Remote || self.mode() == Mode::SafeStop {
                    if req.resume_autonomy {
                        self.enter(Mode::Autonomous, "released to autonomy");
                    } else {
                        self.enter(Mode::SafeStop, "released");
                    }
                }
                0
            }),
            Ok(Action::ResumeAutonomy) => {
                if self.mode() != Mode::SafeStop {
                    Err(Refusal::NotStopped)
                } else {
                    match self.grants.current().cloned() {
                        Some(g) if g.holder != tower => Err(Refusal::HeldByOther(g.holder)),
                        Some(g) if g.token != req.grant_token => Err(Refusal::BadToken),
                        _ => {
                            self.grants.revoke();
                            self.enter(Mode::Autonomous, "autonomy resumed");
                            Ok(0)
                        }
                    }
                }
            }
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

    /// Counts a grant request that could not be decoded.
    pub fn count_grant_refusal(&mut self, reason: &'static str) {
        count(&mut self.grant_refusals, reason);
    }

    /// Advances the world to `now_s` by `dt_s`: grant expiry, deadman, mode
    /// behaviour, physics; returns what the simulated sensors saw.
    pub fn step(&mut self, now_s: f64, dt_s: f64) -> Observations {
        self.t_s = now_s;
        if self.grants.expire((now_s * 1000.0) as u64).is_some() && self.mode() == Mode::Remote {
            self.enter(Mode::SafeStop, "grant expired");
        }
        let state = *self.sim.ego();
        match self.mode() {
            Mode::Remote => match self.deadman.stage(now_s) {
                Stage::Expired => {
                    self.enter(Mode::SafeStop, "deadman");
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
                let a = self.autonomy.as_mut().expect("autonomy");
                self.actuators = a.command(now_s, &self.sim);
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
        let obs = match &mut self.dbw {
            None => self.sim.step(dt_s, self.actuators),
            Some(link) => {
                let mode = self.modes.mode();
                let cmd = DbwCommand {
                    enable: mode != Mode::Manual,
                    steering_rad: self.actuators.steering_rad,
                    accel_mps2: self.actuators.accel_mps2,
                    gear: gear::DRIVE,
                    hazard: mode == Mode::SafeStop,
                    horn: false,
                };
                let applied = link.cycle(now_s, &cmd, self.sim.ego());
                self.sim.step(dt_s, applied)
            }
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

    /// What the drive-by-wire box reports decides `Manual` and faults.
    fn dbw_mode_logic(&mut self, now_s: f64) {
        let Some(link) = &mut self.dbw else { return };
        let health = link.driver.health(now_s);
        let mode = self.modes.mode();
        match health {
            Health::DriverOverride if mode != Mode::Manual => {
                self.grants.revoke();
                self.remote = None;
                self.enter(Mode::Manual, "driver override");
            }
            Health::DriverOverride => {}
            // The safety driver let go: stay stopped until told to resume.
            _ if mode == Mode::Manual => self.enter(Mode::SafeStop, "driver released"),
            Health::Fault(why) if mode != Mode::SafeStop => {
                self.enter(Mode::SafeStop, &format!("drive-by-wire fault: {why}"));
            }
            Health::StatusTimeout if mode != Mode::SafeStop => {
                self.enter(Mode::SafeStop, "drive-by-wire status timeout");
            }
            _ => {}
        }
    }

    fn dbw_counters(&self) -> Vec<Counter> {
        let Some(link) = &self.dbw else { return Vec::new() };
        let mut v = Vec::new();
        let push = |v: &mut Vec<Counter>, prefix: &str, j: serde_json::Value| {
            if let serde_json::Value::Object(m) = j {
                for (k, x) in m {
                    if let Some(n) = x.as_u64() {
                        v.push(Counter {
                            name: format!("{prefix}.{k}"),
                            count: n,
                        });
                    }
                }
            }
        };
        push(
            &mut v,
            "driver",
            serde_json::to_value(link.driver.counters()).unwrap_or_default(),
        );
        push(
            &mut v,
            "ecu",
            serde_json::to_value(link.ecu.counters()).unwrap_or_default(),
        );
        let st = link.driver.status();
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
        }
    }

    /// The diagnostics message, stamped `stamp_ns`.
    pub fn diagnostics_msg(&self, stamp_ns: u64) -> Diagnostics {
        Diagnostics {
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
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/vehicle.toml"),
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

    fn request(tower: &str, action: Action, token: u64, resume: bool) -> GrantRequest {
        GrantRequest {
            header: Some(header(tower, 0)),
            action: action as i32,
            grant_token: token,
            resume_autonomy: resume,
        }
    }

    /// Acquires the grant for `tower` at `t` and returns its token.
    fn acquire(c: &mut VehicleCore, t: f64, tower: &str) -> u64 {
        c.on_grant_request(t, &request(tower, Action::Acquire, 0, false))
            .reply
            .grant_token
    }

    fn command(tower: &str, token: u64, seq: u64, t: f64, steer: f64, accel: f64) -> DriveCommand {
        DriveCommand {
            header: Some(header(tower, wall(t))),
            grant_token: token,
            seq,
            steering_rad: steer,
            accel_mps2: accel,
            gear: Gear::Drive as i32,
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
        let g = c.on_grant_request(t, &request("rct", Action::Acquire, 0, false));
        assert!(g.reply.granted && g.reply.grant_token != 0);
        assert_eq!(c.mode(), Mode::Remote);
        let token = g.reply.grant_token;
        run(&mut c, &mut t, 2.0, |c, t, i| {
            if i % 2 == 0 {
                c.on_drive_command(t, wall(t), &command("rct", token, i + 1, t, 0.1, 1.0))
                    .unwrap();
            }
        });
        let s = c.sim().ego();
        assert!((s.steering_rad - 0.1).abs() < 1e-9 && s.speed_mps > 1.5, "{s:?}");
        let refused = c.on_grant_request(t, &request("other", Action::Acquire, 0, false));
        assert_eq!(refused.refusal, Some(Refusal::HeldByOther("rct".into())));
        assert_eq!(
            c.on_drive_command(t, wall(t), &command("other", token, 9999, t, -0.4, 2.0)),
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
                c.on_drive_command(t, wall(t), &command("rct", token, seq, t, 0.05, 1.0))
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
            c.on_drive_command(t, wall(t), &command("rct", token, 9_999, t, 0.0, 1.0)),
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
            c.on_drive_command(t, wall(t), &command("rct", token, 10_000, t, 0.0, 1.0)),
            Err(RejectReason::NoGrant),
            "the grant lapsed 3 s after the last command"
        );
        let p = c.sim().ego().pose.p;
        run(&mut c, &mut t, 2.0, |_, _, _| {});
        assert_eq!(c.sim().ego().pose.p, p, "holds");
        assert_eq!(c.mode(), Mode::SafeStop);
        // A new grant (same tower, restarted) takes over again.
        let g = c.on_grant_request(t, &request("rct", Action::Acquire, 0, false));
        assert!(g.reply.granted && g.reply.grant_token != token);
        assert_eq!(c.mode(), Mode::Remote);
        assert_eq!(
            c.on_drive_command(t, wall(t), &command("rct", token, 10_001, t, 0.0, 1.0)),
            Err(RejectReason::BadToken)
        );
    }

    #[test]
    fn release_to_autonomy_or_to_safe_stop_and_resume() {
        let (mut c, _) = core();
        let mut t = 1.0;
        let token = acquire(&mut c, t, "rct");
        assert!(
            c.on_grant_request(t, &request("rct", Action::Release, token ^ 1, true))
                .refusal
                == Some(Refusal::BadToken)
        );
        assert!(c
            .on_grant_request(t, &request("rct", Action::Release, token, true))
            .refusal
            .is_none());
        assert_eq!(c.mode(), Mode::Autonomous);
        run(&mut c, &mut t, 1.0, |_, _, _| {});
        assert!(c.sim().ego().speed_mps > 0.5, "autonomy drives on");

        let token = acquire(&mut c, t, "rct");
        c.on_grant_request(t, &request("rct", Action::Release, token, false));
        assert_eq!(c.mode(), Mode::SafeStop);
        assert_eq!(
            c.on_grant_request(t, &request("", Action::ResumeAutonomy, 0, false))
                .refusal,
            Some(Refusal::Malformed)
        );
        assert!(c
            .on_grant_request(t, &request("rct", Action::ResumeAutonomy, 0, false))
            .refusal
            .is_none());
        assert_eq!(c.mode(), Mode::Autonomous);
        assert_eq!(
            c.on_grant_request(t, &request("rct", Action::ResumeAutonomy, 0, false))
                .refusal,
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
    }

    #[test]
    fn grant_expires_without_commands() {
        let (mut c, _) = core();
        let mut t = 0.0;
        c.on_grant_request(t, &request("rct", Action::Acquire, 0, false));
        run(&mut c, &mut t, 3.1, |_, _, _| {});
        assert_eq!(c.mode(), Mode::SafeStop, "deadman first");
        assert!(c.state_msg(0).grant_holder.is_empty(), "then the grant lapsed");
        assert!(
            c.on_grant_request(t, &request("other", Action::Acquire, 0, false))
                .reply
                .granted
        );
    }

    #[test]
    fn same_seed_same_run() {
        let go = || {
            let (mut c, _) = core();
            let mut t = 0.0;
            let token = acquire(&mut c, 0.0, "rct");
            run(&mut c, &mut t, 1.0, |c, t, i| {
                let _ = c.on_drive_command(t, wall(t), &command("rct", token, i + 1, t, 0.2, 0.5));
            });
            (token, c.sim().ego().pose.p)
        };
        assert_eq!(go(), go());
    }
}
