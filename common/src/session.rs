//! Zenoh wiring shared by the binaries: configuration from
//! `config/zenoh/*.json5` with endpoint overrides, and publishers, puts and
//! replies that carry the stream's QoS and the message's encoding.
use crate::codec::{self, WireMessage};
use crate::keys::Stream;
use std::path::Path;
use zenoh::bytes::Encoding;

/// Zenoh configuration or session failure.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The JSON5 file could not be read or parsed.
    #[error("{path}: invalid Zenoh configuration: {message}")]
    Config {
        /// File path.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// An endpoint override is not a valid Zenoh locator.
    #[error("endpoint {endpoint:?}: {message}")]
    Endpoint {
        /// The endpoint string.
        endpoint: String,
        /// What is wrong.
        message: String,
    },
}

/// Zenoh priorities (numeric, 1 = RealTime … 4 = DataHigh) the best-effort
/// UDP link carries when the tower has both links: drive commands, motion
/// data and vehicle state, the streams in [`crate::qos`] that are
/// best-effort. Everything reliable (grants, signalling, plans, diagnostics)
/// rides the TCP link, which takes every priority.
pub const UDP_LINK_PRIORITIES: &str = "1-4";

/// Orders connect endpoints so that reliable links (TCP) are established
/// before best-effort ones (UDP), marks the reliable ones
/// `exit_on_failure=true`, which makes Zenoh open them one after the other
/// instead of concurrently, and, with both kinds present, gives each its
/// link-selection metadata (`?prio=0-7;rel=1` on TCP,
/// `?prio=`[`UDP_LINK_PRIORITIES`]`;rel=0` on UDP) unless it has its own.
///
/// Why the order: the peer sends its initial declarations (subscribers,
/// queryables, liveliness tokens) on the first link of the new transport. If
/// that is the UDP link and a datagram is lost, the declarations are lost for
/// good and discovery never completes (seen under load on 2 cores).
///
/// Why the metadata: Zenoh picks, per message, the link whose reliability
/// and priority range both match, so control provably rides UDP and bulk
/// TCP (without it the choice falls back to reliability alone, and a
/// reliable control stream added later would silently take TCP).
pub fn order_connect_endpoints(endpoints: &[String]) -> Vec<String> {
    let has_best_effort = endpoints.iter().any(|e| e.starts_with("udp/"));
    let has_reliable = endpoints.iter().any(|e| !e.starts_with("udp/"));
    let both = has_best_effort && has_reliable;
    let (reliable, other): (Vec<&String>, Vec<&String>) = endpoints.iter().partition(|e| !e.starts_with("udp/"));
    reliable
        .into_iter()
        .map(|e| {
            let e = if both {
                with_metadata(e, "prio=0-7;rel=1")
            } else {
                e.clone()
            };
            if !has_best_effort || e.contains("exit_on_failure") {
                e
            } else if e.contains('#') {
                format!("{e};exit_on_failure=true")
            } else {
                format!("{e}#exit_on_failure=true")
            }
        })
        .chain(other.into_iter().map(|e| {
            if both {
                with_metadata(e, &format!("prio={UDP_LINK_PRIORITIES};rel=0"))
            } else {
                e.clone()
            }
        }))
        .collect()
}

/// `endpoint` with `metadata` (`?…`, before any `#config`) unless it has
/// metadata already.
fn with_metadata(endpoint: &str, metadata: &str) -> String {
    if endpoint.contains('?') {
        return endpoint.to_owned();
    }
    match endpoint.split_once('#') {
        Some((locator, config)) => format!("{locator}?{metadata}#{config}"),
        None => format!("{endpoint}?{metadata}"),
    }
}

/// Loads a Zenoh JSON5 configuration and replaces the listen and connect
/// endpoints when overrides are given (empty slices keep the file's values).
/// Connect endpoints go through [`order_connect_endpoints`]; with a reliable
/// and a best-effort endpoint, opening the session waits until the reliable
/// link is up.
pub fn zenoh_config(path: &Path, listen: &[String], connect: &[String]) -> Result<zenoh::Config, SessionError> {
    let mut config = zenoh::Config::from_file(path).map_err(|e| SessionError::Config {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let connect = order_connect_endpoints(connect);
    for (field, eps) in [("listen/endpoints", listen), ("connect/endpoints", &connect[..])] {
        if eps.is_empty() {
            continue;
        }
        for e in eps {
            e.parse::<zenoh::config::EndPoint>()
                .map_err(|err| SessionError::Endpoint {
                    endpoint: e.clone(),
                    message: err.to_string(),
                })?;
        }
        let json = serde_json::to_string(eps).expect("strings serialise");
        config
            .insert_json5(field, &json)
            .map_err(|err| SessionError::Endpoint {
                endpoint: eps.join(","),
                message: err.to_string(),
            })?;
    }
    Ok(config)
}

/// The Zenoh encoding of message type `M`.
pub fn encoding<M: WireMessage>() -> Encoding {
    Encoding::from(codec::encoding_of::<M>())
}

/// Declares a publisher on `stream` with its QoS preset.
pub async fn declare_publisher(
    session: &zenoh::Session,
    stream: &Stream,
) -> zenoh::Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(stream.key.clone())
        .priority(stream.qos.priority)
        .congestion_control(stream.qos.congestion)
        .express(stream.qos.express)
        .reliability(stream.qos.reliability)
        .await
}

/// Encodes and publishes `msg` on `publisher`.
pub async fn put<M: WireMessage>(publisher: &zenoh::pubsub::Publisher<'_>, msg: &M) -> zenoh::Result<()> {
    publisher.put(codec::encode(msg)).encoding(encoding::<M>()).await
}

/// The encoding string of a sample or query payload, for [`codec::decode`].
pub fn encoding_str(e: &Encoding) -> String {
    e.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reliable_endpoints_come_first_and_are_awaited() {
        let eps = ["udp/10.0.0.1:7447".to_string(), "tcp/10.0.0.1:7447".to_string()];
        assert_eq!(
            order_connect_endpoints(&eps),
            [
                "tcp/10.0.0.1:7447?prio=0-7;rel=1#exit_on_failure=true",
                "udp/10.0.0.1:7447?prio=1-4;rel=0"
            ]
        );
        let only_tcp = ["tcp/a:1".to_string()];
        assert_eq!(order_connect_endpoints(&only_tcp), ["tcp/a:1"]);
        let with_cfg = ["tcp/a:1#so_sndbuf=1".to_string(), "udp/a:1?prio=1;rel=0".to_string()];
        assert_eq!(
            order_connect_endpoints(&with_cfg),
            [
                "tcp/a:1?prio=0-7;rel=1#so_sndbuf=1;exit_on_failure=true",
                "udp/a:1?prio=1;rel=0"
            ]
        );
        for e in order_connect_endpoints(&eps) {
            e.parse::<zenoh::config::EndPoint>().expect("a valid Zenoh endpoint");
        }
    }

    #[test]
    fn shipped_zenoh_configs_load_and_are_tuned() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/zenoh");
        for f in ["vehicle.json5", "tower.json5", "test.json5"] {
            let c = zenoh_config(&dir.join(f), &[], &["tcp/127.0.0.1:1".into(), "udp/127.0.0.1:1".into()]).unwrap();
            let lease = c.get_json("transport/link/tx/lease").unwrap();
            assert_eq!(lease, "1000", "{f}: lease");
            assert_eq!(
                c.get_json("scouting/multicast/enabled").unwrap(),
                "false",
                "{f}: multicast scouting"
            );
        }
        // The tower's own endpoints split the streams by link too.
        let c = zenoh_config(&dir.join("tower.json5"), &[], &[]).unwrap();
        let eps = c.get_json("connect/endpoints").unwrap();
        assert!(
            eps.contains(&format!("udp/127.0.0.1:7447?prio={UDP_LINK_PRIORITIES};rel=0")),
            "{eps}"
        );
        assert!(eps.contains("tcp/127.0.0.1:7447?prio=0-7;rel=1"), "{eps}");
    }
}
