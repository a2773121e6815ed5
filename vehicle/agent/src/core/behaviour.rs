use super::*;
use crate::assist::Reason;

impl<S: SensorSource> VehicleCore<S> {
    pub(super) fn standstill(&self) -> bool {
        self.ego.speed_mps <= self.params.standstill_speed_mps
    }

    /// Guards of every way out of SafeStop through a request.
    pub(super) fn may_leave_stop(&mut self) -> Result<(), Refusal> {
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

    /// Raises `event`; `authority` is the grant that was live when it
    /// happened (kept as the authority to leave a SafeStop it causes).
    pub(super) fn raise(&mut self, event: Event, detail: Option<&str>, authority: Option<Grant>) {
        let Some(to) = self.modes.apply(self.t_s, event, detail) else {
            return;
        };
        match to {
            Mode::SafeStop => {
                self.safe_stop_t_s = self.t_s;
                self.standstill_t_s = 0.0;
                let deadman_from_t_s = self.deadman.last_feed_s().unwrap_or(0.0);
                self.deadman.disarm();
                self.stop_cause = Some(event);
                self.stop_authority = authority;
                if self.safe_stops.len() < 1024 {
                    self.safe_stops.push(SafeStopRecord {
                        cause: event,
                        reason: self.modes.log().last().map(|m| m.reason.clone()).unwrap_or_default(),
                        last_command_t_s: self.last_command_t_s,
                        last_command_sent_t_s: self.last_command_sent_t_s,
                        deadman_from_t_s,
                        safe_stop_t_s: self.t_s,
                        standstill_t_s: 0.0,
                    });
                }
            }
            Mode::Autonomous => {
                self.tracker.reset();
                let ego = self.localized().pose.p;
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
        self.assistance_on_mode(event, to);
    }

    /// Advances the vehicle to `now_s` by `dt_s`: grant expiry, plans
    /// taking over, deadman, mode behaviour, one cycle of the vehicle and its
    /// sensors; returns what the sensors saw.
    pub fn step(&mut self, now_s: f64, dt_s: f64) -> SensorFrame {
        self.t_s = now_s;
        if let Some(g) = self.grants.expire((now_s * 1000.0) as u64) {
            if self.mode() == Mode::Remote {
                self.raise(Event::GrantExpired, None, Some(g));
            }
        }
        if self.autonomous() {
            if let Some(ms) = self.autonomy.as_mut().and_then(|l| l.receive(now_s)) {
                self.plan_taken(ms);
            }
        }
        self.plan_watchdog(now_s);
        let state = self.ego;
        match self.mode() {
            Mode::Remote => {
                match self.deadman.stage(now_s) {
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
                }
                // Autonomy plans on in the operator's shadow: hand-back
                // needs a fresh feasible plan.
                if self.mode() == Mode::Remote {
                    self.drive_autonomy(now_s, dt_s, &state);
                    self.refresh_shield(now_s, false);
                }
            }
            Mode::SafeStop => self.actuators = self.safe_stop_command(),
            Mode::Autonomous => {
                self.actuators = self
                    .drive_autonomy(now_s, dt_s, &state)
                    .unwrap_or_else(|| self.safe_stop_command());
            }
            Mode::AssistanceRequested => {
                // Hold at a standstill; autonomy plans on, to see whether
                // the cause clears by itself.
                self.drive_autonomy(now_s, dt_s, &state);
                self.actuators = self.safe_stop_command();
            }
            Mode::Manual | Mode::Unspecified => {
                self.actuators = self.safe_stop_command();
            }
        }
        self.assess_assistance(now_s);
        self.sense(now_s, dt_s)
    }

    /// One step of the autonomy (the plan loop, or the path tracker) on the
    /// ego estimate: its command, `None` before the first estimate (then
    /// nothing plans and no plan ages).
    fn drive_autonomy(&mut self, now_s: f64, dt_s: f64, state: &EgoState) -> Option<ActuatorCommand> {
        let Some(ego) = self.feed.ego(&self.sensors, state) else {
            if let Some(l) = &mut self.autonomy {
                l.reset(now_s, state.pose.p);
            }
            return None;
        };
        let driving = self.mode() == Mode::Autonomous;
        let (command, at_goal) = match self.autonomy.as_mut() {
            Some(l) => {
                let (feed, sensors) = (&self.feed, &self.sensors);
                let tick = l.tick(now_s, &ego, || feed.objects(sensors, &ego));
                if let Some(ms) = tick.accepted_ms {
                    self.plan_taken(ms);
                }
                let remaining = self.path.length() - self.progress_m;
                (tick.command, remaining <= self.params.autonomy.goal_tolerance_m)
            }
            None => {
                let out = self.tracker.step(dt_s, &self.path, ego.pose, ego.speed_mps);
                (out.command, out.at_goal)
            }
        };
        if !(driving && (at_goal || self.goal_reached)) {
            return Some(command);
        }
        if state.speed_mps <= self.params.standstill_speed_mps {
            self.goal_reached = true;
        }
        // At the goal the car stops and stays stopped. The planner aims at
        // the route's very end, which an estimate a few centimetres short
        // of it would have the car creep towards for ever.
        Some(ActuatorCommand {
            steering_rad: command.steering_rad,
            accel_mps2: -self.params.autonomy.stop_decel_mps2,
        })
    }

    /// The ego the autonomy drives on (the estimate; the measured state
    /// before the first one): route progress is the vehicle's own belief.
    fn localized(&self) -> EgoState {
        self.feed.ego(&self.sensors, &self.ego).unwrap_or(self.ego)
    }

    /// The vehicle's cycle on this step's actuator targets, and its sensors.
    fn sense(&mut self, now_s: f64, dt_s: f64) -> SensorFrame {
        let before = self.ego.pose.p;
        let mode = self.modes.mode();
        let cmd = DbwCommand {
            enable: mode != Mode::Manual,
            steering_rad: self.actuators.steering_rad,
            accel_mps2: self.actuators.accel_mps2,
            gear: gear::DRIVE,
            // Hazard lights while stopped for safety or waiting for help.
            hazard: matches!(mode, Mode::SafeStop | Mode::AssistanceRequested),
            horn: false,
        };
        let motion = self.vehicle.cycle(now_s, dt_s, &cmd, &self.ego);
        let frame = self.sensors.sense(dt_s, motion);
        self.ego = match motion {
            VehicleMotion::Measured(ego) => ego,
            // Only a simulated world is actuated (VehicleCore::over); a
            // source without a simulated ego leaves the state where it was.
            VehicleMotion::Actuate(_) => self.sensors.simulated_ego().unwrap_or(self.ego),
        };
        self.feed.observe(&frame, &self.sensors, &self.ego);
        self.dbw_mode_logic(now_s);
        let after = self.ego;
        self.distance_m += after.pose.p.dist(before);
        if let Some(e) = self.feed.ego(&self.sensors, &after) {
            self.progress_m = self.path.project(e.pose.p, Some((self.progress_m, 10.0))).s;
        }
        if self.mode() == Mode::SafeStop
            && self.standstill_t_s == 0.0
            && after.speed_mps <= self.params.standstill_speed_mps
        {
            self.standstill_t_s = now_s;
            if let Some(r) = self.safe_stops.last_mut() {
                r.standstill_t_s = now_s;
            }
        }
        frame
    }

    pub(super) fn autonomous(&self) -> bool {
        matches!(self.mode(), Mode::Autonomous | Mode::AssistanceRequested)
    }

    fn plan_taken(&mut self, planner_ms: f64) {
        self.planner_ms = planner_ms;
        self.new_plan = true;
        let moving = self.params.assistance.moving_speed_mps;
        self.plan_verdict = self
            .autonomy
            .as_ref()
            .and_then(|l| l.autonomy().plan())
            .map(|p| PlanVerdict {
                feasible: !p.braking,
                moves: p.trajectory.states.iter().any(|x| x[3] > moving),
            });
    }

    /// Autonomous driving on a plan too old, with a dead planner, or on a
    /// localizer lost too long, is driving open-loop: SafeStop, and a
    /// request for help from there.
    pub(super) fn plan_watchdog(&mut self, now_s: f64) {
        if !self.autonomous() {
            return;
        }
        if let Some(lost_s) = self.localization_lost_s() {
            let detail = format!("no usable NDT match for {lost_s:.1} s");
            self.raise(Event::LocalizationLost, Some(&detail), None);
            self.ask_from_safe_stop(Reason::LocalizationLost, &detail);
            return;
        }
        let Some((age_s, alive)) = self
            .autonomy
            .as_ref()
            .map(|l| (l.autonomy().plan_age_s(now_s), l.alive()))
        else {
            return;
        };
        let limit_s = self.params.max_plan_age_ms as f64 * 1e-3;
        let detail = if !alive {
            "planner thread stopped".to_owned()
        } else if !self.feed.alive() {
            // Planning on objects that no longer update is planning blind.
            "perception thread stopped".to_owned()
        } else if age_s > limit_s {
            format!("plan {:.0} ms old", age_s * 1e3)
        } else {
            return;
        };
        self.raise(Event::PlanStale, Some(&detail), None);
        self.ask_from_safe_stop(Reason::PlanStale, &detail);
    }

    /// How long since the localizer last used an NDT match (lost, or no
    /// scans), once that is longer than the limit (`None` otherwise, and on
    /// the truth).
    pub(super) fn localization_lost_s(&self) -> Option<f64> {
        let age_s = self.feed.localization_age_s()?;
        (age_s * 1e3 > self.params.max_localization_lost_ms as f64).then_some(age_s)
    }

    pub(super) fn safe_stop_command(&self) -> ActuatorCommand {
        ActuatorCommand {
            steering_rad: self.ego.steering_rad,
            accel_mps2: -self.params.safe_stop_decel_mps2,
        }
    }
}
