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

/// Loads a Zenoh JSON5 configuration and replaces the listen and connect
/// endpoints when overrides are given (empty slices keep the file's values).
pub fn zenoh_config(path: &Path, listen: &[String], connect: &[String]) -> Result<zenoh::Config, SessionError> {
    let mut config = zenoh::Config::from_file(path).map_err(|e| SessionError::Config {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    for (field, eps) in [("listen/endpoints", listen), ("connect/endpoints", connect)] {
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
