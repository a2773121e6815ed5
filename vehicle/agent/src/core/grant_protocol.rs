use super::*;

impl<S: SensorSource> VehicleCore<S> {
    /// Adds the clock exchange a request or command of `tower` carries,
    /// received at `now_s`. Call only once the sender proved itself (holds
    /// the grant with its token, or asks while nobody holds it).
    pub(super) fn clock_sample(&mut self, tower: &str, echo_t_s: f64, echo_ns: u64, stamp_ns: u64, now_s: f64) {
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
    pub(super) fn clock_of(&self, tower: &str, now_s: f64) -> Option<ClockEstimate> {
        self.clocks.get(tower).and_then(|(_, c)| c.usable(now_s))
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
                let wanted = ActuatorCommand {
                    steering_rad: v.steering_rad,
                    accel_mps2: v.accel_mps2,
                };
                self.actuators = self.shielded(now_s, wanted);
                self.remote = Some(v);
                self.deadman.feed(now_s - v.age_s);
                self.grants.renew((now_s * 1000.0) as u64);
                self.latency.record_s(v.age_s);
                self.applied += 1;
                self.last_seq = v.seq;
                self.last_command_t_s = now_s;
                self.last_command_sent_t_s = self.last_command_sent_t_s.max(now_s - v.age_s);
                self.gaps.record(now_s - v.age_s, now_s);
                self.assist.command_applied(now_s);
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
    pub(super) fn acquire(&mut self, now_s: f64, tower: &str, req: &GrantRequest) -> Result<u64, Refusal> {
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
        // Answering a request that another tower took, or that cleared.
        let answering = req.assistance_request_id;
        if answering != 0 && self.assist.open().map(|(id, _)| id) != Some(answering) {
            return Err(Refusal::RequestNotOpen);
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
            steering_rad: self.ego.steering_rad,
            accel_mps2: 0.0,
        };
        self.raise(Event::Granted, None, None);
        self.refresh_shield(now_s, true);
        // Whoever takes control while the vehicle asks for help answers it.
        self.assist.accept(now_s, tower);
        self.deadman.arm(now_s);
        self.gaps.last = None;
        Ok(g.token)
    }

    /// Release by the holder with its token: to autonomy, or stop and hold.
    pub(super) fn release(&mut self, tower: &str, req: &GrantRequest) -> Result<u64, Refusal> {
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
        if mode == Mode::Remote && req.resume_autonomy {
            // Hand-back: the holder only, and only where autonomy can go on.
            match self.grants.current() {
                Some(g) if g.holder != tower => return Err(Refusal::NotHolder),
                Some(g) if g.token != req.grant_token => return Err(Refusal::BadToken),
                _ => self.hand_back_check()?,
            }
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
    pub(super) fn resume(&mut self, tower: &str, req: &GrantRequest) -> Result<u64, Refusal> {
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
}
