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

/// Orders connect endpoints so that reliable links (TCP) are established
/// before best-effort ones (UDP), and marks the reliable ones
/// `exit_on_failure=true`, which makes Zenoh open them one after the other
/// instead of concurrently.
///
/// Why: the peer sends its initial declarations (subscribers, queryables,
/// liveliness tokens) on the first link of the new transport. If that is the
/// UDP link and a datagram is lost, the declarations are lost for good and
/// discovery never completes (seen under load on 2 cores).
pub fn order_connect_endpoints(endpoints: &[String]) -> Vec<String> {
    let has_best_effort = endpoints.iter().any(|e| e.starts_with("udp/"));
    let (reliable, other): (Vec<&String>, Vec<&String>) = endpoints.iter().partition(|e| !e.starts_with("udp/"));
    reliable
        .into_iter()
        .map(|e| {
            if !has_best_effort || e.contains("exit_on_failure") {
                e.clone()
            } else if e.contains('#') {
                format!("{e};exit_on_failure=true")
            } else {
                format!("{e}#exit_on_failure=true")
            }
        })
        .chain(other.into_iter().cloned())
        .collect()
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
            ["tcp/10.0.0.1:7447#exit_on_failure=true", "udp/10.0.0.1:7447"]
        );
        let only_tcp = ["tcp/a:1".to_string()];
        assert_eq!(order_connect_endpoints(&only_tcp), ["tcp/a:1"]);
        let with_cfg = ["tcp/a:1#so_sndbuf=1".to_string(), "udp/a:1".to_string()];
        assert_eq!(
            order_connect_endpoints(&with_cfg)[0],
            "tcp/a:1#so_sndbuf=1;exit_on_failure=true"
        );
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
    }
}
