//! `config/tower.toml`: the station's identity, rates and input sources.
//! Paths inside are relative to the file.
use crate::input::keyboard::KeyboardParams;
use crate::input::virtual_operator::VirtualOperatorParams;
use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};
use tandem_common::config::{self, Check, ConfigError};
use tandem_common::fields;

/// The tower station's configuration.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TowerConfig {
    /// Runtime wiring.
    pub station: StationConfig,
    /// The simulated human driver.
    pub virtual_operator: VirtualOperatorConfig,
    /// Keyboard driving.
    pub keyboard: KeyboardParams,
    /// Vehicle video and audio.
    pub media: crate::media::MediaConfig,
    /// The bird's-eye view of what the vehicle plans around.
    pub bev: BevConfig,
}

/// `[bev]`: the live bird's-eye view window.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BevConfig {
    /// `auto`: a window when a display exists and the station is not
    /// headless; `none`: never.
    pub window: crate::media::config::Display,
    /// Redraws per second, Hz.
    pub window_hz: f64,
}

/// Runtime wiring.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// Tower id, one key chunk of `[A-Za-z0-9_-]`.
    pub id: String,
    /// Zenoh JSON5 configuration, relative to this file.
    pub zenoh_config: PathBuf,
    /// Drive command rate, Hz.
    pub command_hz: f64,
    /// Status line and round-trip probe rate, Hz.
    pub status_hz: f64,
    /// Timeout of a grant request, ms.
    pub grant_timeout_ms: u64,
    /// Pause between refused grant requests, ms.
    pub grant_retry_ms: u64,
    /// Ask for control again on our own when the vehicle fell back to SafeStop
    /// while we held the grant (after a link outage). Unattended sources only.
    pub auto_reacquire: bool,
    /// Stop sending commands while the vehicle's newest state is older than
    /// this (a dead downlink: the operator would drive blind), ms.
    pub max_state_age_ms: u64,
    /// Control counts as lost when the vehicle has applied none of the
    /// commands sent this long ago (token no longer accepted), ms.
    pub commands_lost_after_ms: u64,
    /// At start-up, wait this long for another tower alive under the same
    /// id, or named by the vehicle as its grant holder, to leave (a killed
    /// one stays alive for a Zenoh lease and holds the grant until it
    /// lapses), then refuse to run, ms.
    pub duplicate_id_wait_ms: u64,
    /// Where the command loop runs. `own-thread` (the default) keeps it off
    /// the runtime that media and WebRTC use; `shared` runs it there, as
    /// before issue 16, and exists only to measure the difference
    /// (`make netem-repeat`).
    #[serde(default)]
    pub command_executor: CommandExecutor,
}

/// Where the tower's command loop runs (`station.command_executor`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommandExecutor {
    /// Its own thread with a current-thread runtime.
    #[default]
    OwnThread,
    /// A task on the main multi-thread runtime, beside media and WebRTC.
    Shared,
}

/// The virtual operator's route and driving style.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualOperatorConfig {
    /// Lanelet2 map the operator knows, relative to this file.
    pub map: PathBuf,
    /// Lanelet ids of the route; empty: the longest chain.
    #[serde(default)]
    pub route: Vec<i64>,
    /// Driving parameters.
    #[serde(flatten)]
    pub params: VirtualOperatorParams,
}

impl TowerConfig {
    /// Loads `path` with `--set` overrides and resolves relative paths.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let mut c: TowerConfig = config::load(path, overrides)?;
        c.station.zenoh_config = config::resolve_relative(path, &c.station.zenoh_config);
        c.virtual_operator.map = config::resolve_relative(path, &c.virtual_operator.map);
        let field = |field: &str, message: String| ConfigError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            message,
        };
        tandem_common::keys::validate_id(&c.station.id).map_err(|e| field("station.id", e.to_string()))?;
        c.media.validate().map_err(|(f, m)| field(&f, m))?;
        let mut ck = Check::new(path);
        c.check(&mut ck);
        ck.finish()?;
        Ok(c)
    }

    /// Every section's values: finite, in range, and in order where they
    /// bound each other.
    fn check(&self, ck: &mut Check) {
        let s = &self.station;
        ck.section("station")
            .above_within("command_hz", s.command_hz, 0.0, 1000.0)
            .above_within("status_hz", s.status_hz, 0.0, 1000.0)
            .require("grant_timeout_ms", (1..=60_000).contains(&s.grant_timeout_ms), || {
                format!("{} is not in [1, 60000] ms", s.grant_timeout_ms)
            })
            .require("grant_retry_ms", (1..=60_000).contains(&s.grant_retry_ms), || {
                format!("{} is not in [1, 60000] ms", s.grant_retry_ms)
            })
            // Below one command period every state would look stale.
            .require(
                "max_state_age_ms",
                s.max_state_age_ms as f64 * 1e-3 * s.command_hz >= 1.0 && s.max_state_age_ms <= 10_000,
                || format!("{} ms is not in [one command period, 10000] ms", s.max_state_age_ms),
            )
            .require(
                "commands_lost_after_ms",
                (100..=10_000).contains(&s.commands_lost_after_ms),
                || format!("{} is not in [100, 10000] ms", s.commands_lost_after_ms),
            )
            .require("duplicate_id_wait_ms", s.duplicate_id_wait_ms <= 60_000, || {
                format!("{} is above 60000 ms", s.duplicate_id_wait_ms)
            });
        // Drawing takes tens of ms; more than 30 Hz would only load the tower.
        ck.section("bev")
            .above_within("window_hz", self.bev.window_hz, 0.0, 30.0);
        let v = &self.virtual_operator.params;
        ck.section("virtual_operator")
            .all_positive(&fields!(v; speed_mps, pedal_gain_per_s, max_accel_mps2, max_decel_mps2))
            // More than a lane's width off the centre is not a lane any more.
            .within("lateral_offset_m", v.lateral_offset_m, -2.0, 2.0);
        let a = &v.assist;
        ck.section("virtual_operator.assist")
            .all_non_negative(&fields!(a; reaction_time_s, perception_latency_s))
            .all_positive(&fields!(a; pass_taper_m, pass_speed_mps, hand_back_lateral_m, hand_back_retry_s))
            .non_negative("pass_margin_m", a.pass_margin_m)
            .within("pass_offset_m", a.pass_offset_m, -8.0, 8.0);
        let p = &v.pursuit;
        ck.section("virtual_operator.pursuit")
            .all_positive(&fields!(p; wheelbase_m, lookahead_min_m, max_steering_rad))
            .non_negative("lookahead_gain_s", p.lookahead_gain_s)
            .below("max_steering_rad", p.max_steering_rad, "a right angle", FRAC_PI_2);
        let k = &self.keyboard;
        ck.section("keyboard")
            .all_positive(
                &fields!(k; steer_step_rad, accel_step_mps2, max_steering_rad, max_accel_mps2, max_decel_mps2),
            )
            .below("max_steering_rad", k.max_steering_rad, "a right angle", FRAC_PI_2)
            .at_most(
                "steer_step_rad",
                k.steer_step_rad,
                "keyboard.max_steering_rad",
                k.max_steering_rad,
            )
            .at_most(
                "accel_step_mps2",
                k.accel_step_mps2,
                "keyboard.max_accel_mps2",
                k.max_accel_mps2,
            );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_loads() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tower.toml");
        let c = TowerConfig::load(&p, &[]).unwrap();
        assert_eq!(c.station.command_hz, 50.0);
        assert!(c.virtual_operator.map.exists());
        let e = TowerConfig::load(&p, &["station.command_hz=0".into()]).unwrap_err();
        assert!(e.to_string().contains("station.command_hz"), "{e}");
    }

    /// Each override is rejected, naming the file and this field.
    #[test]
    fn every_section_rejects_bad_values_naming_the_field() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tower.toml");
        for (set, field) in [
            ("station.status_hz=nan", "station.status_hz"),
            ("station.grant_timeout_ms=0", "station.grant_timeout_ms"),
            ("station.grant_retry_ms=0", "station.grant_retry_ms"),
            ("station.max_state_age_ms=5", "station.max_state_age_ms"),
            ("station.commands_lost_after_ms=0", "station.commands_lost_after_ms"),
            ("bev.window_hz=0", "bev.window_hz"),
            ("bev.window_hz=100", "bev.window_hz"),
            ("virtual_operator.speed_mps=-1.0", "virtual_operator.speed_mps"),
            ("virtual_operator.max_decel_mps2=nan", "virtual_operator.max_decel_mps2"),
            (
                "virtual_operator.lateral_offset_m=inf",
                "virtual_operator.lateral_offset_m",
            ),
            (
                "virtual_operator.pursuit.wheelbase_m=0",
                "virtual_operator.pursuit.wheelbase_m",
            ),
            (
                "virtual_operator.pursuit.max_steering_rad=2.0",
                "virtual_operator.pursuit.max_steering_rad",
            ),
            (
                "virtual_operator.pursuit.lookahead_gain_s=-0.1",
                "virtual_operator.pursuit.lookahead_gain_s",
            ),
            ("keyboard.max_accel_mps2=nan", "keyboard.max_accel_mps2"),
            ("keyboard.steer_step_rad=0.5", "keyboard.steer_step_rad"),
        ] {
            let e = TowerConfig::load(&p, &[set.into()]).expect_err(set);
            match &e {
                ConfigError::Field { field: f, path, .. } => {
                    assert_eq!(f, field, "{set}: {e}");
                    assert!(path.ends_with("tower.toml"), "{e}");
                }
                other => panic!("{set}: not a field error: {other}"),
            }
        }
    }
}
