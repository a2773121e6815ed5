//! Every Zenoh key expression of Tandem, each returned with its QoS preset.
//!
//! | key | message | QoS |
//! |---|---|---|
//! | `tandem/v/<vid>/alive` | liveliness token | — |
//! | `tandem/t/<tid>/alive` | liveliness token | — |
//! | `tandem/v/<vid>/state` | `VehicleState`, 50 Hz | DataHigh |
//! | `tandem/v/<vid>/control/grant` | queryable `GrantRequest` → `GrantReply` | InteractiveHigh |
//! | `tandem/v/<vid>/control/cmd` | `DriveCommand`, 50 Hz | RealTime |
//! | `tandem/v/<vid>/assist` | `AssistanceRequest`, on change and every `core.assistance.repeat_s` while open | InteractiveHigh |
//! | `tandem/v/<vid>/diag` | `Diagnostics`, 1 Hz | Background |
//! | `tandem/v/<vid>/status` | queryable → `Status` | InteractiveHigh |
//! | `tandem/v/<vid>/media/<tid>/to_vehicle` | `MediaSignal` tower → vehicle | InteractiveLow |
//! | `tandem/v/<vid>/media/<tid>/to_tower` | `MediaSignal` vehicle → tower | InteractiveLow |
//! | `tandem/v/<vid>/media/<tid>/stats` | `MediaStats`, 1 Hz | Background |
use crate::qos::{self, Qos};

/// Root of the key space.
pub const ROOT: &str = "tandem";

/// A key expression with the QoS its samples use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stream {
    /// The key expression.
    pub key: String,
    /// The QoS preset of this stream.
    pub qos: Qos,
}

/// An id that is not a single safe key chunk.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("invalid id {0:?}: use 1-64 characters of [A-Za-z0-9_-]")]
pub struct InvalidId(pub String);

/// Checks that `id` is a single literal key chunk (no `/`, wildcards or `$`).
pub fn validate_id(id: &str) -> Result<&str, InvalidId> {
    let ok =
        !id.is_empty() && id.len() <= 64 && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(id)
    } else {
        Err(InvalidId(id.to_owned()))
    }
}

fn vehicle(vid: &str, rest: &str) -> String {
    format!("{ROOT}/v/{vid}/{rest}")
}

/// Liveliness token of vehicle `vid`.
pub fn vehicle_alive(vid: &str) -> String {
    vehicle(vid, "alive")
}

/// Liveliness tokens of all vehicles.
pub fn all_vehicles_alive() -> String {
    format!("{ROOT}/v/*/alive")
}

/// Liveliness token of tower `tid`.
pub fn tower_alive(tid: &str) -> String {
    format!("{ROOT}/t/{tid}/alive")
}

/// The vehicle id in a vehicle liveliness key, if it is one.
pub fn vehicle_id_from_alive(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix("/v/")?;
    let vid = rest.strip_suffix("/alive")?;
    validate_id(vid).ok()
}

/// Vehicle state, 50 Hz.
pub fn state(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "state"),
        qos: qos::DATA_HIGH,
    }
}

/// State of all vehicles.
pub fn all_states() -> String {
    format!("{ROOT}/v/*/state")
}

/// The vehicle id in any `tandem/v/<vid>/...` key.
pub fn vehicle_id_from_key(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix("/v/")?;
    let vid = rest.split('/').next()?;
    validate_id(vid).ok()
}

/// Remote drive commands, 50 Hz.
pub fn control_cmd(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "control/cmd"),
        qos: qos::REAL_TIME,
    }
}

/// Control-grant queryable.
pub fn control_grant(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "control/grant"),
        qos: qos::INTERACTIVE_HIGH,
    }
}

/// Assistance requests of vehicle `vid`: sent when raised, repeated while
/// open, and on each change of status. Reliable: a tower must not miss one.
pub fn assist(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "assist"),
        qos: qos::INTERACTIVE_HIGH,
    }
}

/// Assistance requests of all vehicles.
pub fn all_assist() -> String {
    format!("{ROOT}/v/*/assist")
}

/// Diagnostics, 1 Hz.
pub fn diag(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "diag"),
        qos: qos::BACKGROUND,
    }
}

/// The planner's chosen trajectory and alternatives, 10 Hz.
pub fn plan(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "plan"),
        qos: qos::DATA,
    }
}

/// The objects the autonomy plans around, with predictions, 10 Hz.
pub fn objects(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "objects"),
        qos: qos::DATA,
    }
}

/// The obstacle returns of the latest perceived LiDAR scan, thinned, 2 Hz.
pub fn points(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "points"),
        qos: qos::DATA,
    }
}

/// Full status snapshot queryable.
pub fn status(vid: &str) -> Stream {
    Stream {
        key: vehicle(vid, "status"),
        qos: qos::INTERACTIVE_HIGH,
    }
}

/// WebRTC signalling from tower `tid` to vehicle `vid`.
pub fn media_to_vehicle(vid: &str, tid: &str) -> Stream {
    Stream {
        key: vehicle(vid, &format!("media/{tid}/to_vehicle")),
        qos: qos::INTERACTIVE_LOW,
    }
}

/// Signalling to vehicle `vid` from every tower (the vehicle's subscriber).
pub fn media_to_vehicle_all(vid: &str) -> String {
    vehicle(vid, "media/*/to_vehicle")
}

/// The tower id in a `media/<tid>/…` key.
pub fn tower_id_from_media_key(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix("/v/")?;
    let mut parts = rest.split('/');
    let (_vid, media, tid) = (parts.next()?, parts.next()?, parts.next()?);
    (media == "media").then_some(tid)
}

/// WebRTC signalling from vehicle `vid` to tower `tid`.
pub fn media_to_tower(vid: &str, tid: &str) -> Stream {
    Stream {
        key: vehicle(vid, &format!("media/{tid}/to_tower")),
        qos: qos::INTERACTIVE_LOW,
    }
}

/// Media sender statistics of vehicle `vid` for tower `tid`, 1 Hz.
pub fn media_stats(vid: &str, tid: &str) -> Stream {
    Stream {
        key: vehicle(vid, &format!("media/{tid}/stats")),
        qos: qos::BACKGROUND,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_key_space() {
        assert_eq!(vehicle_alive("car1"), "tandem/v/car1/alive");
        assert_eq!(tower_alive("rct-2"), "tandem/t/rct-2/alive");
        assert_eq!(state("car1").key, "tandem/v/car1/state");
        assert_eq!(control_cmd("car1").key, "tandem/v/car1/control/cmd");
        assert_eq!(control_grant("car1").key, "tandem/v/car1/control/grant");
        assert_eq!(diag("car1").key, "tandem/v/car1/diag");
        assert_eq!(status("car1").key, "tandem/v/car1/status");
        assert_eq!(all_vehicles_alive(), "tandem/v/*/alive");
        assert_eq!(
            media_to_vehicle("car1", "rct").key,
            "tandem/v/car1/media/rct/to_vehicle"
        );
        assert_eq!(media_to_tower("car1", "rct").key, "tandem/v/car1/media/rct/to_tower");
        assert_eq!(media_stats("car1", "rct").key, "tandem/v/car1/media/rct/stats");
        assert_eq!(media_to_vehicle("car1", "rct").qos.name, "InteractiveLow");
        assert_eq!(
            tower_id_from_media_key("tandem/v/car1/media/rct/to_vehicle"),
            Some("rct")
        );
        assert_eq!(tower_id_from_media_key("tandem/v/car1/state"), None);
    }

    #[test]
    fn keys_carry_their_presets() {
        assert_eq!(control_cmd("a").qos.name, "RealTime");
        assert!(control_cmd("a").qos.express);
        assert_eq!(state("a").qos.name, "DataHigh");
        assert_eq!(control_grant("a").qos.name, "InteractiveHigh");
        assert_eq!(diag("a").qos.name, "Background");
    }

    #[test]
    fn every_key_is_a_valid_zenoh_key_expression() {
        for k in [
            vehicle_alive("v-1"),
            tower_alive("t_1"),
            state("v").key,
            control_cmd("v").key,
            control_grant("v").key,
            diag("v").key,
            status("v").key,
            all_vehicles_alive(),
        ] {
            assert!(zenoh::key_expr::KeyExpr::try_from(k.clone()).is_ok(), "{k}");
        }
    }

    #[test]
    fn ids_are_validated() {
        assert!(validate_id("car-01_a").is_ok());
        for bad in ["", "a/b", "*", "a$b", "x?y", &"z".repeat(65)] {
            assert!(validate_id(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn vehicle_id_is_parsed_from_alive_key() {
        assert_eq!(vehicle_id_from_alive("tandem/v/car1/alive"), Some("car1"));
        assert_eq!(vehicle_id_from_alive("tandem/t/rct/alive"), None);
        assert_eq!(vehicle_id_from_alive("tandem/v/a/b/alive"), None);
        assert_eq!(vehicle_id_from_key("tandem/v/car1/state"), Some("car1"));
        assert_eq!(vehicle_id_from_key("tandem/t/x/alive"), None);
    }
}
