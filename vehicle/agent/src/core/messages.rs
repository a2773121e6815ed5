use super::*;

impl<S: SensorSource> VehicleCore<S> {
    /// The last plan as a message, stamped `stamp_ns`.
    pub fn plan_msg(&self, stamp_ns: u64) -> Option<PlanSet> {
        let plan = self.autonomy.as_ref()?.autonomy().plan()?;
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

    /// The objects the autonomy plans around, with their covariances and
    /// the planner's predictions of them, stamped `stamp_ns`.
    pub fn objects_msg(&self, stamp_ns: u64) -> TrackedObjects {
        let ego = self.feed.ego(&self.sensors, &self.ego).unwrap_or(self.ego);
        let driving = self.autonomy.as_ref().map(|l| l.autonomy());
        let predictions = driving.map(|a| a.driving_predictions()).unwrap_or_default();
        let (t0, dt) = driving
            .and_then(|a| a.plan())
            .map_or((0.0, 0.0), |p| (p.trajectory.t0_s, p.trajectory.dt_s));
        let objects = self
            .feed
            .objects(&self.sensors, &ego)
            .into_iter()
            .map(|o| {
                let [xx, xy, yy] = o.uncertainty.map_or([0.0; 3], |u| u.position_cov);
                let (length_m, width_m) = match o.footprint {
                    tandem_types::Footprint::Disc { radius_m } => (2.0 * radius_m, 2.0 * radius_m),
                    tandem_types::Footprint::Box {
                        half_length_m,
                        half_width_m,
                    } => (2.0 * half_length_m, 2.0 * half_width_m),
                };
                let prediction = predictions
                    .iter()
                    .find(|p| p.id == o.id && p.dynamic)
                    .map(|p| {
                        p.mean
                            .iter()
                            .zip(&p.cov)
                            .map(|(m, c)| Gaussian2D {
                                x_m: m.x,
                                y_m: m.y,
                                cov_xx: c.xx,
                                cov_xy: c.xy,
                                cov_yy: c.yy,
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                TrackedObject {
                    id: o.id,
                    class: object_class(o.class) as i32,
                    pose: Some(Pose2D {
                        x_m: o.pose.p.x,
                        y_m: o.pose.p.y,
                        yaw_rad: o.pose.yaw,
                    }),
                    vx_mps: o.velocity.x,
                    vy_mps: o.velocity.y,
                    length_m,
                    width_m,
                    height_m: o.height_m,
                    cov_xx: xx,
                    cov_xy: xy,
                    cov_yy: yy,
                    prediction,
                }
            })
            .collect();
        let inputs = self.feed.inputs();
        TrackedObjects {
            header: Some(header(&self.id, stamp_ns)),
            inputs: inputs.tag(),
            oracle: inputs.objects.is_oracle(),
            t_s: self.t_s,
            prediction_t0_s: t0,
            prediction_dt_s: dt,
            objects,
        }
    }

    /// The latest perceived scan's thinned obstacle returns, stamped
    /// `stamp_ns` (`None` without LiDAR perception or before its first scan).
    pub fn points_msg(&self, stamp_ns: u64) -> Option<ObstaclePoints> {
        let p = self.feed.points()?;
        let cm = |v: f64| (v * 100.0).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32;
        Some(ObstaclePoints {
            header: Some(header(&self.id, stamp_ns)),
            t_s: p.t_s,
            origin_x_m: p.origin.x,
            origin_y_m: p.origin.y,
            dx_cm: p.points.iter().map(|q| cm(q.x - p.origin.x)).collect(),
            dy_cm: p.points.iter().map(|q| cm(q.y - p.origin.y)).collect(),
            returns: p.returns as u32,
            on_map: p.on_map.clone(),
        })
    }

    pub(super) fn deadman_stage(&self) -> DeadmanStage {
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
        // The pose and yaw rate the autonomy drives on; the speed, steering
        // and acceleration as the vehicle interface measures them (wheel
        // speed: a standing car reads 0, an estimate never quite does).
        let estimated = self.feed.ego(&self.sensors, &self.ego);
        let s = estimated.as_ref().unwrap_or(&self.ego);
        VehicleState {
            localization: Some(self.localization_msg()),
            header: Some(header(&self.id, stamp_ns)),
            t_s: self.t_s,
            pose: Some(Pose2D {
                x_m: s.pose.p.x,
                y_m: s.pose.p.y,
                yaw_rad: s.pose.yaw,
            }),
            speed_mps: self.ego.speed_mps,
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
                .and_then(|l| l.autonomy().plan())
                .map(|p| p.class_label())
                .unwrap_or_default(),
            clock_t_s: self.t_s,
            planner_ok: self.planner_ok(),
            assistance_request_id: self.assist.active().map_or(0, |(id, _)| id),
            assistance_reason: self.assist.active().map_or(0, |(_, r)| r.wire() as i32),
            shield_interventions: self.shield_report().map_or(0, |r| r.interventions),
            shield_active: self.mode() == Mode::Remote && self.shield_report().is_some_and(|r| r.active),
        }
    }

    /// Where the published ego state comes from, with its covariance.
    fn localization_msg(&self) -> Localization {
        use tandem_common::msg::LocalizerState as W;
        use tandem_localization::LocalizerState as L;
        let ego = self.feed.inputs().ego;
        let truth = self.sensors.simulated_ego().map(|e| Pose2D {
            x_m: e.pose.p.x,
            y_m: e.pose.p.y,
            yaw_rad: e.pose.yaw,
        });
        let mut m = Localization {
            source: ego.name().into(),
            oracle: ego.is_oracle(),
            state: W::Oracle as i32,
            sim_truth_pose: truth,
            ..Default::default()
        };
        if !ego.is_oracle() {
            m.state = W::Uninitialised as i32;
            if let Some(e) = self.feed.estimate() {
                let [xx, xy, yy, yaw] = e.pose_cov;
                m.state = match e.state {
                    L::Uninitialised => W::Uninitialised,
                    L::Tracking => W::Tracking,
                    L::Lost => W::Lost,
                } as i32;
                (m.cov_xx, m.cov_xy, m.cov_yy, m.cov_yaw, m.nvtl) = (xx, xy, yy, yaw, e.nvtl);
            }
        }
        m
    }

    /// The planner runs and, while it drives, its plan is young enough
    /// (true without one; in Remote or SafeStop nothing is planned).
    pub(super) fn planner_ok(&self) -> bool {
        let limit_s = self.params.max_plan_age_ms as f64 * 1e-3;
        let planning = self.autonomous();
        match &self.autonomy {
            None => true,
            Some(l) => {
                let a = l.autonomy();
                l.alive() && (!planning || a.plan().is_none() || a.plan_age_s(self.t_s) <= limit_s)
            }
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
            planner_alive: self.autonomy.as_ref().is_none_or(|l| l.alive()),
            plan_age_ms: self
                .autonomy
                .as_ref()
                .filter(|l| l.autonomy().plan().is_some())
                .map_or(-1.0, |l| l.autonomy().plan_age_s(self.t_s) * 1e3),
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

/// The wire form of an object class.
fn object_class(c: tandem_types::ObjectClass) -> tandem_common::msg::ObjectClass {
    use tandem_common::msg::ObjectClass as W;
    use tandem_types::ObjectClass as C;
    match c {
        C::Pedestrian => W::Pedestrian,
        C::Cyclist => W::Cyclist,
        C::Car => W::Car,
        C::Barrier => W::Barrier,
        C::Cone => W::Cone,
        C::Wall => W::Wall,
        C::Unknown => W::Unknown,
    }
}
