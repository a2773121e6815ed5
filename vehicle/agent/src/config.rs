//! `config/vehicle.toml`: the agent's identity, rates, world and core
//! parameters. Paths inside are relative to the file.
use crate::autonomy::PlanningConfig;
use crate::core::CoreParams;
use crate::dbw::bus::BusConfig;
use crate::dbw::driver::DriverParams;
use crate::dbw::ecu::EcuParams;
use crate::sim::SimParams;
use std::path::{Path, PathBuf};
use tandem_common::config::{self, Check, ConfigError};
use tandem_common::fields;

/// The vehicle agent's configuration.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Runtime wiring.
    pub agent: AgentConfig,
    /// Which world to simulate.
    pub world: WorldConfig,
    /// Simulator parameters: ego vehicle, actors, sensors.
    pub sim: SimParams,
    /// Which vehicle the agent drives.
    pub vehicle: VehicleSection,
    /// Drive-by-wire over CAN.
    pub dbw: DbwConfig,
    /// Vehicle core parameters.
    pub core: CoreParams,
    /// Remote driving: the shield between the operator and the actuators.
    pub remote: RemoteConfig,
    /// What the autonomy is fed.
    pub autonomy: crate::inputs::AutonomyInputs,
    /// Motion planning.
    pub planning: PlanningConfig,
    /// Camera video and cabin audio to the towers.
    pub media: crate::media::MediaConfig,
    /// The planner experiment's seed sets and compute-delay model.
    pub experiment: crate::experiment::ExperimentConfig,
    /// LiDAR perception stages.
    pub perception: tandem_perception::PerceptionParams,
    /// Localization: the NDT map and matcher, the EKF.
    pub localization: tandem_localization::LocalizationParams,
}

/// `[remote]`: shared control.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteConfig {
    /// Whether the shield filters the operator's commands.
    pub shield: ShieldMode,
    /// Its rollout.
    pub shield_rollout: tandem_planning::shield::ShieldParams,
}

/// `remote.shield`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ShieldMode {
    /// Commands that would meet a pedestrian or cyclist are braked.
    On,
    /// The operator's commands are applied as validated.
    Off,
}

/// `[vehicle]`: which vehicle the agent drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSection {
    /// The vehicle interface.
    pub backend: Backend,
}

/// The vehicle interface (`vehicle.backend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// The embedded simulated ego (through the simulated drive-by-wire chain
    /// when `dbw.enabled`).
    Sim,
    /// A car with a Movebox on the `dbw.bus` CAN bus: commands go there, the
    /// ego's motion comes from its status frames (`vehicle ecu-emulator`
    /// stands in for the car here).
    Can,
}

/// Runtime wiring.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// Vehicle id, one key chunk of `[A-Za-z0-9_-]`.
    pub id: String,
    /// Zenoh JSON5 configuration, relative to this file.
    pub zenoh_config: PathBuf,
    /// Physics and control rate, Hz.
    pub physics_hz: f64,
    /// State publication rate, Hz.
    pub state_hz: f64,
    /// Diagnostics publication rate, Hz.
    pub diag_hz: f64,
    /// Objects publication rate (`tandem/v/<vid>/objects`), Hz.
    pub objects_hz: f64,
    /// Obstacle points publication rate (`tandem/v/<vid>/points`), Hz.
    pub points_hz: f64,
    /// Rate bounds of the open control keys, checked before decoding.
    pub rate_bounds: RateBounds,
}

/// Rate bounds of the control keys (`[agent.rate_bounds]`).
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateBounds {
    /// `tandem/v/<vid>/control/cmd`.
    pub command: crate::teleop::RateBound,
    /// `tandem/v/<vid>/control/grant`.
    pub grant: crate::teleop::RateBound,
}

/// Drive-by-wire over CAN (`[dbw]`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DbwConfig {
    /// Drive the simulated vehicle through driver → CAN → ECU emulator
    /// (else the actuator targets reach the simulated vehicle directly).
    pub enabled: bool,
    /// The Movebox CAN database, relative to this file.
    pub dbc: PathBuf,
    /// External bus the traffic is mirrored to and frames are accepted from
    /// (`in_process`: none).
    pub bus: BusConfig,
    /// The driver.
    pub driver: DriverParams,
    /// The simulated box.
    pub ecu_emulator: EcuParams,
}

/// The embedded simulated world.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Default scenario file, relative to this file; other scenarios are
    /// looked up by name next to it.
    pub scenario: PathBuf,
    /// Projection origin latitude for lat/lon maps, degrees (default: first node).
    pub origin_lat_deg: Option<f64>,
    /// Projection origin longitude for lat/lon maps, degrees.
    pub origin_lon_deg: Option<f64>,
}

impl VehicleConfig {
    /// Loads `path` with `--set` overrides, resolves relative paths, fills in
    /// the values defined once in another section (vehicle geometry from
    /// `[sim.ego]`, the autonomy's steering limit from `[dbw.ecu_emulator]`)
    /// and validates every section.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let mut c: VehicleConfig = config::load(path, overrides)?;
        c.agent.zenoh_config = config::resolve_relative(path, &c.agent.zenoh_config);
        c.world.scenario = config::resolve_relative(path, &c.world.scenario);
        c.dbw.dbc = config::resolve_relative(path, &c.dbw.dbc);
        c.fill_shared();
        let field = |field: &str, message: String| ConfigError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            message,
        };
        tandem_common::keys::validate_id(&c.agent.id).map_err(|e| field("agent.id", e.to_string()))?;
        c.media.validate().map_err(|(f, m)| field(&f, m))?;
        if c.vehicle.backend == Backend::Can && c.dbw.bus == crate::dbw::bus::BusConfig::InProcess {
            return Err(field(
                "dbw.bus",
                "vehicle.backend = \"can\" needs a bus outside the process (kind = \"udp\" or \"socketcan\")".into(),
            ));
        }
        let mut ck = Check::new(path);
        c.check_agent_and_world(&mut ck);
        c.check_sim(&mut ck);
        c.check_dbw(&mut ck);
        c.check_core(&mut ck);
        c.check_planning(&mut ck);
        c.check_experiment(&mut ck);
        c.check_perception(&mut ck);
        c.check_localization(&mut ck);
        ck.finish()?;
        Ok(c)
    }

    /// Copies the values each defined once into the structs that use them.
    fn fill_shared(&mut self) {
        let ego = self.sim.ego;
        let steer = self.dbw.ecu_emulator.max_steering_rad;
        self.sim.sensors.imu.wheelbase_m = ego.wheelbase_m;
        self.sim.sensors.odometry.wheelbase_m = ego.wheelbase_m;
        self.sim.sensors.odometry.track_m = ego.track_m;
        self.core.autonomy.pursuit.wheelbase_m = ego.wheelbase_m;
        self.core.autonomy.pursuit.max_steering_rad = steer;
        self.planning.mpc.max_steering_rad = steer;
        self.planning.autoware.max_steering_rad = steer;
        self.planning.tracking.max_steering_rad = steer;
        let sh = &mut self.remote.shield_rollout;
        sh.risk = self.planning.mpc.risk;
        sh.discs = self.planning.mpc.discs;
        sh.max_decel_mps2 = self.core.limits.max_decel_mps2;
        sh.max_accel_mps2 = self.core.limits.max_accel_mps2;
        sh.steering_rate_radps = self.sim.ego.actuators.max_steering_rate_radps;
    }

    fn check_agent_and_world(&self, ck: &mut Check) {
        let a = &self.agent;
        ck.section("agent")
            .above_within("physics_hz", a.physics_hz, 0.0, 1000.0)
            .above_within("state_hz", a.state_hz, 0.0, 1000.0)
            .above_within("diag_hz", a.diag_hz, 0.0, 1000.0)
            .above_within("objects_hz", a.objects_hz, 0.0, 1000.0)
            .above_within("points_hz", a.points_hz, 0.0, 1000.0)
            // All are published from the physics loop: no faster than it.
            .at_most("state_hz", a.state_hz, "agent.physics_hz", a.physics_hz)
            .at_most("diag_hz", a.diag_hz, "agent.physics_hz", a.physics_hz)
            .at_most("objects_hz", a.objects_hz, "agent.physics_hz", a.physics_hz)
            .at_most("points_hz", a.points_hz, "agent.physics_hz", a.physics_hz);
        let w = &self.world;
        ck.section("world").require(
            "origin_lat_deg",
            w.origin_lat_deg.is_some() == w.origin_lon_deg.is_some(),
            || "set both origin_lat_deg and origin_lon_deg, or neither".into(),
        );
        if let (Some(lat), Some(lon)) = (w.origin_lat_deg, w.origin_lon_deg) {
            ck.within("origin_lat_deg", lat, -90.0, 90.0)
                .within("origin_lon_deg", lon, -180.0, 180.0);
        }
    }

    fn check_sim(&self, ck: &mut Check) {
        let physics_dt_s = 1.0 / self.agent.physics_hz;
        let e = &self.sim.ego;
        ck.section("sim.ego")
            .all_positive(&fields!(e; wheelbase_m, length_m, width_m, height_m, track_m, max_speed_mps));
        ck.non_negative("rear_overhang_m", e.rear_overhang_m)
            .at_most(
                "rear_overhang_m",
                e.rear_overhang_m,
                "sim.ego.length_m less sim.ego.wheelbase_m",
                e.length_m - e.wheelbase_m,
            )
            .below("track_m", e.track_m, "sim.ego.width_m", e.width_m);
        let a = &e.actuators;
        ck.section("sim.ego.actuators").all_positive(&fields!(a;
            max_steering_rad, max_steering_rate_radps, steering_time_constant_s, max_accel_mps2,
            max_decel_mps2, powertrain_time_constant_s, brake_time_constant_s));
        ck.below(
            "max_steering_rad",
            a.max_steering_rad,
            "a right angle",
            std::f64::consts::FRAC_PI_2,
        );
        let st = &e.single_track;
        ck.section("sim.ego.single_track").all_positive(&fields!(st;
            mass_kg, yaw_inertia_kgm2, front_cornering_stiffness_npr, rear_cornering_stiffness_npr, max_substep_s));
        ck.above_within("friction", st.friction, 0.0, 2.0)
            .within("brake_front_share", st.brake_front_share, 0.0, 1.0)
            .require(
                "cg_to_front_m",
                st.cg_to_front_m > 0.0 && st.cg_to_front_m < e.wheelbase_m,
                || "must lie between the axles (0, sim.ego.wheelbase_m)".into(),
            )
            .non_negative("blend_low_mps", st.blend_low_mps)
            .below(
                "blend_low_mps",
                st.blend_low_mps,
                "sim.ego.single_track.blend_high_mps",
                st.blend_high_mps,
            )
            .at_most("max_substep_s", st.max_substep_s, "the physics period", physics_dt_s);

        let p = &self.sim.pedestrians;
        ck.section("sim.pedestrians").all_positive(&fields!(p;
            relaxation_time_s, pedestrian_strength_m2ps2, pedestrian_range_m, step_horizon_s,
            obstacle_strength_m2ps2, obstacle_range_m, vehicle_strength_m2ps2, vehicle_range_m,
            contact_stiffness_per_s2, radius_m, height_m, goal_tolerance_m));
        ck.non_negative("noise_mps2", p.noise_mps2)
            .non_negative("gap_acceptance_s", p.gap_acceptance_s)
            .above_within("field_of_view_half_deg", p.field_of_view_half_deg, 0.0, 180.0)
            .within("out_of_view_weight", p.out_of_view_weight, 0.0, 1.0)
            .within("max_speed_factor", p.max_speed_factor, 1.0, 10.0);
        let cy = &self.sim.cyclists;
        ck.section("sim.cyclists").all_positive(&fields!(cy;
            wheelbase_m, length_m, width_m, height_m, max_accel_mps2, max_steering_rad, lookahead_m));
        ck.below(
            "max_steering_rad",
            cy.max_steering_rad,
            "a right angle",
            std::f64::consts::FRAC_PI_2,
        );
        let o = &self.sim.obstacle_sizes;
        for (name, size) in [
            ("parked_car", o.parked_car),
            ("barrier", o.barrier),
            ("cone", o.cone),
            ("wall", o.wall),
        ] {
            ck.section(&format!("sim.obstacle_sizes.{name}"))
                .all_positive(&fields!(size; length_m, width_m, height_m));
        }

        let s = &self.sim.sensors;
        let l = &s.lidar;
        ck.section("sim.sensors.lidar")
            .above_within("rate_hz", l.rate_hz, 0.0, 10_000.0)
            .require("beams", l.beams >= 1, || "at least 1 beam".into())
            .require("columns", l.columns >= 1, || "at least 1 column".into())
            .within("lower_fov_deg", l.lower_fov_deg, -90.0, 90.0)
            .within("upper_fov_deg", l.upper_fov_deg, -90.0, 90.0)
            .below(
                "lower_fov_deg",
                l.lower_fov_deg,
                "sim.sensors.lidar.upper_fov_deg",
                l.upper_fov_deg,
            )
            .non_negative("min_range_m", l.min_range_m)
            .below(
                "min_range_m",
                l.min_range_m,
                "sim.sensors.lidar.max_range_m",
                l.max_range_m,
            )
            .positive("max_range_m", l.max_range_m)
            .non_negative("range_noise_m", l.range_noise_m)
            .within("dropout_probability", l.dropout_probability, 0.0, 1.0)
            .finite("mount_x_m", l.mount_x_m)
            .finite("mount_y_m", l.mount_y_m)
            .finite("mount_z_m", l.mount_z_m);
        let g = &s.gnss;
        ck.section("sim.sensors.gnss")
            .above_within("rate_hz", g.rate_hz, 0.0, 10_000.0)
            .all_non_negative(&fields!(g; noise_m, bias_m))
            .positive("bias_time_constant_s", g.bias_time_constant_s)
            .all_within(&fields!(g; dropout_probability, degraded_dropout_probability), 0.0, 1.0)
            .within("degraded_noise_factor", g.degraded_noise_factor, 1.0, 1000.0)
            .finite("antenna_x_m", g.antenna_x_m);
        let i = &s.imu;
        ck.section("sim.sensors.imu")
            .above_within("rate_hz", i.rate_hz, 0.0, 10_000.0)
            .all_non_negative(&fields!(i;
                accel_noise_mps2, gyro_noise_radps, accel_bias_mps2, gyro_bias_radps,
                accel_bias_walk_mps2_per_sqrt_s, gyro_bias_walk_radps_per_sqrt_s, vibration_damping,
                roughness_mps2_per_mps))
            .positive("vibration_frequency_hz", i.vibration_frequency_hz);
        let od = &s.odometry;
        ck.section("sim.sensors.odometry")
            .above_within("rate_hz", od.rate_hz, 0.0, 10_000.0)
            .all_non_negative(&fields!(od; speed_noise_mps, steering_noise_rad))
            .within("scale_error", od.scale_error, 0.0, 0.5);
        let d = &s.detector;
        ck.section("sim.sensors.detector")
            .above_within("rate_hz", d.rate_hz, 0.0, 10_000.0)
            .positive("range_m", d.range_m)
            .all_non_negative(&fields!(d; position_noise_m, size_noise_m, yaw_noise_rad, min_lidar_returns))
            .within("recall_far_factor", d.recall_far_factor, 0.0, 1.0);
        let r = &d.recall_near;
        ck.section("sim.sensors.detector.recall_near").all_within(
            &fields!(r; pedestrian, cyclist, car, other),
            0.0,
            1.0,
        );
        // Poisson means: a bound keeps a typo from flooding the frames.
        let fp = &d.false_positives_per_frame;
        ck.section("sim.sensors.detector.false_positives_per_frame").all_within(
            &fields!(fp; pedestrian, cyclist, car, other),
            0.0,
            100.0,
        );
    }

    fn check_dbw(&self, ck: &mut Check) {
        let physics_ms = 1000.0 / self.agent.physics_hz;
        let act = &self.sim.ego.actuators;
        let dr = &self.dbw.driver;
        // A time-out shorter than a control period fires between two frames.
        ck.section("dbw.driver")
            .above(
                "status_timeout_ms",
                dr.status_timeout_ms as f64,
                "the physics period, ms",
                physics_ms,
            )
            .positive("steer_rate_limit_radps", dr.steer_rate_limit_radps)
            .at_most(
                "steer_rate_limit_radps",
                dr.steer_rate_limit_radps,
                "sim.ego.actuators.max_steering_rate_radps",
                act.max_steering_rate_radps,
            )
            .require("body_every_cycles", dr.body_every_cycles >= 1, || "at least 1".into());
        let ecu = &self.dbw.ecu_emulator;
        ck.section("dbw.ecu_emulator")
            .above(
                "command_timeout_ms",
                ecu.command_timeout_ms as f64,
                "the physics period, ms",
                physics_ms,
            )
            .all_positive(&fields!(ecu;
                max_steering_rad, max_accel_mps2, max_decel_mps2, safe_state_decel_mps2,
                manual_hold_decel_mps2, override_decel_mps2, override_hold_ms, steering_ratio))
            // The box accepts no more than the car can do.
            .at_most(
                "max_steering_rad",
                ecu.max_steering_rad,
                "sim.ego.actuators.max_steering_rad",
                act.max_steering_rad,
            )
            .at_most(
                "max_accel_mps2",
                ecu.max_accel_mps2,
                "sim.ego.actuators.max_accel_mps2",
                act.max_accel_mps2,
            )
            .at_most(
                "max_decel_mps2",
                ecu.max_decel_mps2,
                "sim.ego.actuators.max_decel_mps2",
                act.max_decel_mps2,
            );
        for (name, v) in fields!(ecu; safe_state_decel_mps2, manual_hold_decel_mps2, override_decel_mps2) {
            ck.at_most(name, v, "dbw.ecu_emulator.max_decel_mps2", ecu.max_decel_mps2);
        }
    }

    fn check_core(&self, ck: &mut Check) {
        let ecu = &self.dbw.ecu_emulator;
        let a = &self.core.autonomy;
        ck.section("core.autonomy")
            .all_positive(&fields!(a; speed_mps, stop_decel_mps2, goal_tolerance_m))
            .at_most(
                "speed_mps",
                a.speed_mps,
                "sim.ego.max_speed_mps",
                self.sim.ego.max_speed_mps,
            )
            .at_most(
                "stop_decel_mps2",
                a.stop_decel_mps2,
                "dbw.ecu_emulator.max_decel_mps2",
                ecu.max_decel_mps2,
            );
        ck.section("core.autonomy.pursuit")
            .positive("lookahead_min_m", a.pursuit.lookahead_min_m)
            .non_negative("lookahead_gain_s", a.pursuit.lookahead_gain_s);
        let sp = &a.speed;
        ck.section("core.autonomy.speed")
            .positive("kp_per_s", sp.kp_per_s)
            .all_non_negative(&fields!(sp; ki_per_s2, integral_limit_mps2));
        self.output_limits(ck, fields!(sp; max_accel_mps2, max_decel_mps2));

        let lim = &self.core.limits;
        let dm = &self.core.deadman;
        ck.section("core.deadman")
            .positive("degrade_after_ms", dm.degrade_after_ms as f64)
            .below(
                "degrade_after_ms",
                dm.degrade_after_ms as f64,
                "core.deadman.deadman_ms",
                dm.deadman_ms as f64,
            )
            .within("deadman_ms", dm.deadman_ms as f64, 1.0, 10_000.0);
        // A NaN limit here would disable the command range check: positive() rejects it.
        ck.section("core.limits")
            .all_positive(&fields!(lim; max_steering_rad, max_accel_mps2, max_decel_mps2, max_command_age_ms))
            // Remote commands stay inside what the box accepts (which is inside the car's).
            .at_most(
                "max_steering_rad",
                lim.max_steering_rad,
                "dbw.ecu_emulator.max_steering_rad",
                ecu.max_steering_rad,
            )
            .at_most(
                "max_accel_mps2",
                lim.max_accel_mps2,
                "dbw.ecu_emulator.max_accel_mps2",
                ecu.max_accel_mps2,
            )
            .at_most(
                "max_decel_mps2",
                lim.max_decel_mps2,
                "dbw.ecu_emulator.max_decel_mps2",
                ecu.max_decel_mps2,
            )
            // A command older than the deadman would be applied after the deadman fired.
            .below(
                "max_command_age_ms",
                lim.max_command_age_ms as f64,
                "core.deadman.deadman_ms",
                dm.deadman_ms as f64,
            )
            // Tolerating more skew than age would let a skewed clock hide a stale command.
            .at_most(
                "max_future_skew_ms",
                lim.max_future_skew_ms as f64,
                "core.limits.max_command_age_ms",
                lim.max_command_age_ms as f64,
            );
        let core = &self.core;
        ck.section("core")
            .positive("safe_stop_decel_mps2", core.safe_stop_decel_mps2)
            .at_most(
                "safe_stop_decel_mps2",
                core.safe_stop_decel_mps2,
                "sim.ego.actuators.max_decel_mps2",
                self.sim.ego.actuators.max_decel_mps2,
            )
            .at_most(
                "safe_stop_decel_mps2",
                core.safe_stop_decel_mps2,
                "dbw.ecu_emulator.max_decel_mps2",
                ecu.max_decel_mps2,
            )
            // The grant must outlive the deadman, or it lapses before SafeStop (0: at once).
            .above(
                "grant_expiry_ms",
                core.grant_expiry_ms as f64,
                "core.deadman.deadman_ms",
                dm.deadman_ms as f64,
            )
            .strictly_within("standstill_speed_mps", core.standstill_speed_mps, 0.0, 1.0)
            // At least one replan period, or every plan would be stale on arrival.
            .require(
                "max_plan_age_ms",
                // (A bad replan_hz is planning's error, named there.)
                self.planning.replan_hz.is_nan()
                    || self.planning.replan_hz <= 0.0
                    || core.max_plan_age_ms as f64 * 1e-3 * self.planning.replan_hz >= 1.0,
                || {
                    format!(
                        "{} ms is shorter than one replan period of planning.replan_hz = {} Hz",
                        core.max_plan_age_ms, self.planning.replan_hz
                    )
                },
            );
        let sh = &self.remote.shield_rollout;
        ck.section("remote.shield_rollout")
            .all_positive(&fields!(sh; horizon_s, dt_s, brake_step_mps2))
            .non_negative("hold_s", sh.hold_s)
            .at_most("dt_s", sh.dt_s, "remote.shield_rollout.horizon_s", sh.horizon_s)
            .at_most("hold_s", sh.hold_s, "remote.shield_rollout.horizon_s", sh.horizon_s)
            .at_most("horizon_s", sh.horizon_s, "10 s", 10.0);
        let a = &core.assistance;
        ck.section("core.assistance")
            .all_positive(
                &fields!(a; stuck_after_s, stuck_progress_m, lookahead_m, corridor_half_width_m,
                unknown_ahead_m, max_position_std_m, max_track_std_m, repeat_s, max_hand_back_lateral_m,
                max_hand_back_heading_deg, moving_speed_mps),
            )
            .all_non_negative(&fields!(a; crossing_clear_s, persist_s, clear_after_s))
            .positive("infeasible_plans", a.infeasible_plans as f64)
            .at_most(
                "unknown_ahead_m",
                a.unknown_ahead_m,
                "core.assistance.lookahead_m",
                a.lookahead_m,
            )
            // Stuck needs progress the car can make at a crawl within the time.
            .below(
                "stuck_progress_m",
                a.stuck_progress_m,
                "core.assistance.lookahead_m",
                a.lookahead_m,
            );
        let clock = &core.clock;
        ck.section("core.clock")
            .positive("window_s", clock.window_s)
            .non_negative("drift_ppm", clock.drift_ppm)
            .within("drift_ppm", clock.drift_ppm, 0.0, 10_000.0)
            .positive("max_uncertainty_ms", clock.max_uncertainty_ms)
            // An offset uncertain by more than the age limit cannot tell a fresh command from a stale one.
            .below(
                "max_uncertainty_ms",
                clock.max_uncertainty_ms,
                "core.limits.max_command_age_ms",
                lim.max_command_age_ms as f64,
            );
        let rb = &self.agent.rate_bounds;
        ck.section("agent.rate_bounds")
            .all_positive(&[
                ("command.rate_hz", rb.command.rate_hz),
                ("command.burst", rb.command.burst),
                ("grant.rate_hz", rb.grant.rate_hz),
                ("grant.burst", rb.grant.burst),
            ])
            .require("command.burst", rb.command.burst >= 1.0, || {
                "must let one sample through".into()
            })
            .require("grant.burst", rb.grant.burst >= 1.0, || {
                "must let one sample through".into()
            });
    }

    fn check_experiment(&self, ck: &mut Check) {
        let e = &self.experiment;
        let [ta, tb] = e.tuning_seeds;
        let [ea, eb] = e.evaluation_seeds;
        ck.section("experiment")
            .require("tuning_seeds", ta <= tb, || {
                format!("[{ta}, {tb}] is not [first, last]")
            })
            .require("evaluation_seeds", ea <= eb, || {
                format!("[{ea}, {eb}] is not [first, last]")
            })
            // A seed in both sets would be tuned on and then reported as unseen.
            .require("evaluation_seeds", eb < ta || tb < ea, || {
                format!("[{ea}, {eb}] overlaps experiment.tuning_seeds [{ta}, {tb}]")
            })
            .within("compute_delay_ms", e.compute_delay_ms, 0.0, 1000.0);
    }

    fn check_perception(&self, ck: &mut Check) {
        let (g, c, s) = (
            &self.perception.ground,
            &self.perception.cluster,
            &self.perception.shape,
        );
        ck.section("perception.ground")
            .within("sensor_height_m", g.sensor_height_m as f64, -10.0, 10.0)
            .above_within("radial_divider_deg", g.radial_divider_deg as f64, 0.0, 90.0)
            .above_within("global_slope_max_deg", g.global_slope_max_deg as f64, 0.0, 89.0)
            .above_within("local_slope_max_deg", g.local_slope_max_deg as f64, 0.0, 89.0)
            .all_positive(&fields!(g; split_points_distance_m, split_height_m));
        ck.section("perception.cluster")
            .all_positive(&fields!(c; tolerance_m, voxel_leaf_m))
            .require("max_points", c.min_points <= c.max_points, || {
                format!("below perception.cluster.min_points ({})", c.min_points)
            });
        ck.section("perception.shape")
            .above_within("l_shape_step_deg", s.l_shape_step_deg, 0.0, 90.0)
            .all_positive(&fields!(s; closeness_min_m, pedestrian_max_extent_m));
        for (name, r) in [
            ("car_width_m", s.car_width_m),
            ("car_length_m", s.car_length_m),
            ("vehicle_height_m", s.vehicle_height_m),
            ("pedestrian_height_m", s.pedestrian_height_m),
        ] {
            ck.require(name, 0.0 <= r[0] && r[0] <= r[1], || {
                format!("{r:?} is not [low, high]")
            });
        }
        let m = &self.perception.merge;
        ck.section("perception.merge").all_positive(&fields!(m;
            max_distance_car_m, max_distance_bicycle_m, max_distance_pedestrian_m, max_distance_other_m, max_time_offset_s));
        let t = &self.perception.tracking;
        ck.section("perception.tracking")
            .all_positive(&fields!(t; detector_sigma_m, cluster_sigma_m));
    }

    fn check_localization(&self, ck: &mut Check) {
        let l = &self.localization;
        ck.section("localization").positive("scan_leaf_m", l.scan_leaf_m);
        ck.section("localization.map")
            .positive("resolution_m", l.map.resolution_m)
            .within("min_eigenvalue_ratio", l.map.min_eigenvalue_ratio, 1e-6, 1.0)
            .require("min_points_per_voxel", l.map.min_points_per_voxel >= 3, || {
                format!("{} is below 3 (a covariance needs them)", l.map.min_points_per_voxel)
            });
        let n = &l.ndt;
        ck.section("localization.ndt")
            .all_positive(&fields!(n; step_size_m, transformation_epsilon_m))
            .within("outlier_ratio", n.outlier_ratio, 1e-6, 1.0 - 1e-6)
            .require("threads", n.threads >= 1, || "must be at least 1".into())
            .require("max_iterations", n.max_iterations >= 1, || "must be at least 1".into());
        let e = &l.ekf;
        ck.section("localization.ekf")
            .positive("predict_rate_hz", e.predict_rate_hz)
            .all_positive(&fields!(e; pose_gate_dist, twist_gate_dist))
            .require("extend_state_step", (1..=500).contains(&e.extend_state_step), || {
                format!("{} is outside 1..=500", e.extend_state_step)
            });
        let z = &l.localizer;
        ck.section("localization.localizer")
            .all_positive(&fields!(z; pose_sigma_m, pose_yaw_sigma_rad, gnss_max_age_s, max_search_offset_m));
    }

    fn check_planning(&self, ck: &mut Check) {
        let pl = &self.planning;
        let act = &self.sim.ego.actuators;
        ck.section("planning")
            .positive("replan_hz", pl.replan_hz)
            // The planner is fed from the physics loop: it cannot replan faster.
            .at_most("replan_hz", pl.replan_hz, "agent.physics_hz", self.agent.physics_hz)
            // A lead beyond one replan period plans further ahead than the
            // next plan replaces it.
            .within("plan_lead_ms", pl.plan_lead_ms, 0.0, 1e3 / pl.replan_hz.max(1e-9))
            .require("horizon.steps", (1..=1000).contains(&pl.horizon.steps), || {
                format!("{} is not in [1, 1000]", pl.horizon.steps)
            })
            .above_within("horizon.dt_s", pl.horizon.dt_s, 0.0, 10.0);
        ck.section("planning.prediction")
            .all_non_negative(&fields!(pl.prediction; position_sigma_m, velocity_sigma_mps))
            .all_positive(&fields!(pl.prediction; unknown_moving_speed_mps));

        let m = &pl.mpc;
        ck.section("planning.mpc")
            .require("discs", (1..=16).contains(&m.discs), || {
                format!("{} is not in [1, 16]", m.discs)
            })
            .all_positive(&fields!(m;
                max_speed_mps, max_steering_rate_radps, obstacle_range_m, sqp_iterations, sqp_tolerance,
                qp_max_iterations, stop_decel_mps2, brake_decel_mps2))
            .all_non_negative(&fields!(m;
                w_contour, w_lag, w_velocity, w_accel, w_steering_rate, w_steering, terminal_factor,
                w_slack_linear, w_slack_quadratic, slack_tolerance_m, obstacle_screen_m,
                braking_steering_rate_radps))
            // ε = 0 is a certain constraint (infinite margin); ε ≥ 0.5 has a non-positive margin.
            .strictly_within("risk", m.risk, 0.0, 0.5)
            .at_most(
                "max_speed_mps",
                m.max_speed_mps,
                "sim.ego.max_speed_mps",
                self.sim.ego.max_speed_mps,
            )
            .at_most(
                "max_steering_rate_radps",
                m.max_steering_rate_radps,
                "sim.ego.actuators.max_steering_rate_radps",
                act.max_steering_rate_radps,
            )
            .at_most(
                "braking_steering_rate_radps",
                m.braking_steering_rate_radps,
                "sim.ego.actuators.max_steering_rate_radps",
                act.max_steering_rate_radps,
            )
            .at_most(
                "brake_decel_mps2",
                m.brake_decel_mps2,
                "dbw.ecu_emulator.max_decel_mps2",
                self.dbw.ecu_emulator.max_decel_mps2,
            );
        for (i, f) in m.braking_decel_fractions.iter().enumerate() {
            ck.above_within(&format!("braking_decel_fractions[{i}]"), *f, 0.0, 1.0);
        }
        ck.section("planning.mpc");
        self.output_limits(ck, fields!(m; max_accel_mps2, max_decel_mps2));

        let d = &pl.decision;
        ck.section("planning.decision")
            .require("guided_planners", d.fallback || d.guided_planners >= 1, || {
                "no planner at all: at least 1, or planning.decision.fallback = true".into()
            })
            .require("guided_planners", d.guided_planners <= 16, || "at most 16".into())
            .above_within("consistency_discount", d.consistency_discount, 0.0, 1.0);

        let g = &pl.guidance;
        ck.section("planning.guidance")
            .all_positive(&fields!(g;
                max_paths, samples, max_candidates, max_speed_mps, max_accel_mps2, goals_lateral,
                goals_longitudinal, spline_min_knot_gap_s, spline_knot_spacing_s))
            .all_non_negative(&fields!(g; clearance_m, speed_weight, lateral_weight, progress_weight))
            .above_within("pass_threshold_rad", g.pass_threshold_rad, 0.0, std::f64::consts::PI);

        let aw = &pl.autoware;
        ck.section("planning.autoware")
            .all_non_negative(&fields!(aw;
                lateral_margin_m, longitudinal_margin_m, stop_margin_m, static_speed_mps, avoid_margin_m,
                lookahead_gain_s))
            .all_positive(&fields!(aw; check_horizon_s, avoid_ramp_m, lookahead_min_m, max_steering_rate_radps))
            .at_most(
                "max_steering_rate_radps",
                aw.max_steering_rate_radps,
                "sim.ego.actuators.max_steering_rate_radps",
                act.max_steering_rate_radps,
            );
        self.output_limits(ck, fields!(aw; max_accel_mps2, decel_mps2));

        let t = &pl.tracking;
        ck.section("planning.tracking")
            .all_non_negative(&fields!(t; preview_s, k_speed_per_s, k_lateral_rad_per_m, k_heading))
            .within("preview_s", t.preview_s, 0.0, 2.0);
        self.output_limits(ck, fields!(t; max_accel_mps2, max_decel_mps2));
    }

    /// An autonomy output limit pair (`(field, value)` of the acceleration
    /// and the deceleration) in the current section: positive and inside what
    /// the drive-by-wire box accepts (it faults on anything beyond).
    fn output_limits(&self, ck: &mut Check, [accel, decel]: [(&str, f64); 2]) {
        let ecu = &self.dbw.ecu_emulator;
        ck.positive(accel.0, accel.1)
            .positive(decel.0, decel.1)
            .at_most(accel.0, accel.1, "dbw.ecu_emulator.max_accel_mps2", ecu.max_accel_mps2)
            .at_most(decel.0, decel.1, "dbw.ecu_emulator.max_decel_mps2", ecu.max_decel_mps2);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml")
    }

    #[test]
    fn shipped_config_loads() {
        let c = VehicleConfig::load(&shipped(), &[]).unwrap();
        assert_eq!(c.core.deadman.deadman_ms, 500);
        assert_eq!(c.core.deadman.degrade_after_ms, 150);
        assert!(c.world.scenario.exists());
    }

    #[test]
    fn override_and_validation_name_the_field() {
        let c = VehicleConfig::load(&shipped(), &["core.deadman.deadman_ms=800".into()]).unwrap();
        assert_eq!(c.core.deadman.deadman_ms, 800);
        let e = VehicleConfig::load(&shipped(), &["core.deadman.deadman_ms=100".into()]).unwrap_err();
        assert!(e.to_string().contains("core.deadman.degrade_after_ms"), "{e}");
        let e = VehicleConfig::load(&shipped(), &["agent.id=a/b".into()]).unwrap_err();
        assert!(
            e.to_string().contains("agent.id") && e.to_string().contains("vehicle.toml"),
            "{e}"
        );
    }

    /// The field an override is rejected for (panics if it loads).
    fn rejected_field(set: &str) -> String {
        match VehicleConfig::load(&shipped(), &[set.into()]) {
            Ok(_) => panic!("{set}: accepted"),
            Err(e @ ConfigError::Field { .. }) => {
                let ConfigError::Field { field, path, .. } = &e else {
                    unreachable!()
                };
                assert!(path.ends_with("vehicle.toml"), "{set}: {e}");
                assert!(e.to_string().contains(field.as_str()), "{e}");
                field.clone()
            }
            Err(e) => panic!("{set}: not a field error: {e}"),
        }
    }

    /// One bad override per section at least, each rejected naming its own
    /// field (or, for an order between two fields, the one that breaks it).
    #[test]
    fn every_section_rejects_bad_values_naming_the_field() {
        for (set, field) in [
            ("agent.state_hz=nan", "agent.state_hz"),
            ("agent.diag_hz=200", "agent.diag_hz"),
            ("sim.ego.wheelbase_m=nan", "sim.ego.wheelbase_m"),
            ("sim.ego.track_m=0", "sim.ego.track_m"),
            ("sim.ego.rear_overhang_m=3.0", "sim.ego.rear_overhang_m"),
            (
                "sim.ego.actuators.brake_time_constant_s=-0.1",
                "sim.ego.actuators.brake_time_constant_s",
            ),
            ("sim.ego.single_track.friction=nan", "sim.ego.single_track.friction"),
            (
                "sim.ego.single_track.max_substep_s=0.05",
                "sim.ego.single_track.max_substep_s",
            ),
            (
                "sim.pedestrians.relaxation_time_s=0",
                "sim.pedestrians.relaxation_time_s",
            ),
            (
                "sim.pedestrians.out_of_view_weight=1.5",
                "sim.pedestrians.out_of_view_weight",
            ),
            ("sim.cyclists.max_steering_rad=2.0", "sim.cyclists.max_steering_rad"),
            ("sim.obstacle_sizes.cone.width_m=nan", "sim.obstacle_sizes.cone.width_m"),
            (
                "sim.sensors.lidar.dropout_probability=1.5",
                "sim.sensors.lidar.dropout_probability",
            ),
            (
                "sim.sensors.lidar.lower_fov_deg=30.0",
                "sim.sensors.lidar.lower_fov_deg",
            ),
            ("sim.sensors.gnss.noise_m=-1.0", "sim.sensors.gnss.noise_m"),
            (
                "sim.sensors.imu.vibration_frequency_hz=nan",
                "sim.sensors.imu.vibration_frequency_hz",
            ),
            (
                "sim.sensors.odometry.scale_error=nan",
                "sim.sensors.odometry.scale_error",
            ),
            (
                "sim.sensors.detector.recall_near.cyclist=2.0",
                "sim.sensors.detector.recall_near.cyclist",
            ),
            (
                "sim.sensors.detector.recall_far_factor=nan",
                "sim.sensors.detector.recall_far_factor",
            ),
            (
                "sim.sensors.detector.min_lidar_returns=-1.0",
                "sim.sensors.detector.min_lidar_returns",
            ),
            (
                "sim.sensors.detector.false_positives_per_frame.car=-0.1",
                "sim.sensors.detector.false_positives_per_frame.car",
            ),
            ("dbw.driver.status_timeout_ms=5", "dbw.driver.status_timeout_ms"),
            ("dbw.driver.body_every_cycles=0", "dbw.driver.body_every_cycles"),
            (
                "dbw.driver.steer_rate_limit_radps=nan",
                "dbw.driver.steer_rate_limit_radps",
            ),
            ("dbw.ecu_emulator.steering_ratio=0", "dbw.ecu_emulator.steering_ratio"),
            (
                "dbw.ecu_emulator.safe_state_decel_mps2=7.0",
                "dbw.ecu_emulator.safe_state_decel_mps2",
            ),
            // The box's limits stay inside the car's.
            (
                "dbw.ecu_emulator.max_steering_rad=0.6",
                "dbw.ecu_emulator.max_steering_rad",
            ),
            ("dbw.ecu_emulator.max_decel_mps2=8.0", "dbw.ecu_emulator.max_decel_mps2"),
            ("core.autonomy.speed_mps=20.0", "core.autonomy.speed_mps"),
            (
                "core.autonomy.pursuit.lookahead_min_m=nan",
                "core.autonomy.pursuit.lookahead_min_m",
            ),
            (
                "core.autonomy.speed.max_decel_mps2=7.0",
                "core.autonomy.speed.max_decel_mps2",
            ),
            // A NaN limit would disable the range check of remote commands.
            ("core.limits.max_accel_mps2=nan", "core.limits.max_accel_mps2"),
            ("core.limits.max_steering_rad=nan", "core.limits.max_steering_rad"),
            ("core.limits.max_decel_mps2=-6.0", "core.limits.max_decel_mps2"),
            // Remote limits inside the box's: 0.9 rad is beyond its 0.50 rad.
            ("core.limits.max_steering_rad=0.9", "core.limits.max_steering_rad"),
            ("core.limits.max_accel_mps2=2.5", "core.limits.max_accel_mps2"),
            ("core.limits.max_command_age_ms=0", "core.limits.max_command_age_ms"),
            ("core.limits.max_command_age_ms=500", "core.limits.max_command_age_ms"),
            ("core.limits.max_future_skew_ms=400", "core.limits.max_future_skew_ms"),
            ("core.deadman.degrade_after_ms=0", "core.deadman.degrade_after_ms"),
            ("core.grant_expiry_ms=0", "core.grant_expiry_ms"),
            ("core.max_plan_age_ms=50", "core.max_plan_age_ms"),
            ("core.clock.max_uncertainty_ms=nan", "core.clock.max_uncertainty_ms"),
            ("core.clock.max_uncertainty_ms=300", "core.clock.max_uncertainty_ms"),
            ("core.clock.window_s=0", "core.clock.window_s"),
            (
                "agent.rate_bounds.command.rate_hz=nan",
                "agent.rate_bounds.command.rate_hz",
            ),
            ("agent.rate_bounds.grant.burst=0.5", "agent.rate_bounds.grant.burst"),
            ("core.grant_expiry_ms=500", "core.grant_expiry_ms"),
            ("core.safe_stop_decel_mps2=nan", "core.safe_stop_decel_mps2"),
            ("core.standstill_speed_mps=0", "core.standstill_speed_mps"),
            ("planning.replan_hz=0", "planning.replan_hz"),
            ("planning.replan_hz=nan", "planning.replan_hz"),
            ("planning.replan_hz=200", "planning.replan_hz"),
            ("planning.horizon.steps=0", "planning.horizon.steps"),
            ("planning.horizon.dt_s=0", "planning.horizon.dt_s"),
            (
                "planning.prediction.velocity_sigma_mps=nan",
                "planning.prediction.velocity_sigma_mps",
            ),
            ("planning.mpc.risk=0.5", "planning.mpc.risk"),
            ("planning.mpc.risk=0", "planning.mpc.risk"),
            ("planning.mpc.w_contour=nan", "planning.mpc.w_contour"),
            ("planning.mpc.discs=0", "planning.mpc.discs"),
            ("planning.mpc.sqp_iterations=0", "planning.mpc.sqp_iterations"),
            ("planning.mpc.max_decel_mps2=9.0", "planning.mpc.max_decel_mps2"),
            (
                "planning.mpc.braking_decel_fractions=[1.0, 0.0, 0.25]",
                "planning.mpc.braking_decel_fractions[1]",
            ),
            (
                "planning.mpc.max_steering_rate_radps=1.0",
                "planning.mpc.max_steering_rate_radps",
            ),
            (
                "planning.decision.consistency_discount=0",
                "planning.decision.consistency_discount",
            ),
            ("planning.guidance.samples=0", "planning.guidance.samples"),
            (
                "planning.guidance.pass_threshold_rad=nan",
                "planning.guidance.pass_threshold_rad",
            ),
            ("planning.autoware.decel_mps2=nan", "planning.autoware.decel_mps2"),
            (
                "planning.autoware.lateral_margin_m=-0.1",
                "planning.autoware.lateral_margin_m",
            ),
            (
                "planning.tracking.max_accel_mps2=3.0",
                "planning.tracking.max_accel_mps2",
            ),
            ("planning.tracking.k_heading=nan", "planning.tracking.k_heading"),
        ] {
            assert_eq!(rejected_field(set), field, "{set}");
        }
        let origin = |lat: &str, lon: &str| {
            VehicleConfig::load(
                &shipped(),
                &[
                    format!("world.origin_lat_deg={lat}"),
                    format!("world.origin_lon_deg={lon}"),
                ],
            )
        };
        assert!(origin("48.1", "11.5").is_ok());
        let e = origin("95.0", "11.5").unwrap_err();
        assert!(
            e.to_string().contains("world.origin_lat_deg") && e.to_string().contains("95"),
            "{e}"
        );
        let e = origin("48.1", "nan").unwrap_err();
        assert!(e.to_string().contains("world.origin_lon_deg"), "{e}");
        // Without the fallback, no guided planner is no planner.
        let e = VehicleConfig::load(
            &shipped(),
            &[
                "planning.decision.fallback=false".into(),
                "planning.decision.guided_planners=0".into(),
            ],
        )
        .unwrap_err();
        assert!(e.to_string().contains("planning.decision.guided_planners"), "{e}");
    }

    /// The geometry and the autonomy's steering limit are defined once and
    /// copied where they are used; a copy in the file is refused.
    #[test]
    fn shared_values_are_defined_once_and_filled_in() {
        let c = VehicleConfig::load(
            &shipped(),
            &[
                "sim.ego.wheelbase_m=2.9".into(),
                "sim.ego.track_m=1.6".into(),
                "dbw.ecu_emulator.max_steering_rad=0.45".into(),
                "core.limits.max_steering_rad=0.4".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.sim.sensors.imu.wheelbase_m, 2.9);
        assert_eq!(c.sim.sensors.odometry.wheelbase_m, 2.9);
        assert_eq!(c.sim.sensors.odometry.track_m, 1.6);
        assert_eq!(c.core.autonomy.pursuit.wheelbase_m, 2.9);
        for steer in [
            c.core.autonomy.pursuit.max_steering_rad,
            c.planning.mpc.max_steering_rad,
            c.planning.autoware.max_steering_rad,
            c.planning.tracking.max_steering_rad,
        ] {
            assert_eq!(steer, 0.45);
        }
        for copy in [
            "sim.sensors.imu.wheelbase_m=2.7",
            "sim.sensors.odometry.track_m=1.53",
            "sim.sensors.odometry.wheelbase_m=2.7",
            "core.autonomy.pursuit.wheelbase_m=2.7",
            "core.autonomy.pursuit.max_steering_rad=0.5",
            "planning.mpc.max_steering_rad=0.5",
            "planning.autoware.max_steering_rad=0.5",
            "planning.tracking.max_steering_rad=0.5",
        ] {
            let e = VehicleConfig::load(&shipped(), &[copy.into()]).unwrap_err();
            let field = copy.split('=').next().unwrap();
            let leaf = field.rsplit('.').next().unwrap();
            assert!(
                e.to_string().contains(leaf) && e.to_string().contains("unknown field"),
                "{copy}: {e}"
            );
        }
    }
}
