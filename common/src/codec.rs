//! The one codec of Tandem: protobuf payloads whose Zenoh encoding names the
//! message type (`application/protobuf;tandem.v1.DriveCommand`), with a schema
//! version in every [`Header`].
//!
//! Decoding never panics: every failure is a [`DecodeError`] whose
//! [`DecodeError::reason`] is a stable counter name.
use crate::msg::{self, Header};
use prost::Message;

/// Schema version written into every header and accepted on decode.
pub const SCHEMA_VERSION: u32 = 1;
/// Zenoh encoding prefix of every Tandem sample.
pub const ENCODING_PREFIX: &str = "application/protobuf";
/// Largest payload accepted by [`decode`]; bigger samples are rejected unread.
pub const MAX_PAYLOAD_BYTES: usize = 4 * 1024 * 1024;

/// A top-level wire message: it has a [`Header`] and a protobuf full name.
pub trait WireMessage: Message + Default {
    /// Protobuf full name, e.g. `tandem.v1.DriveCommand`.
    const FULL_NAME: &'static str;
    /// The message header, if present.
    fn header(&self) -> Option<&Header>;
    /// Sets the header.
    fn set_header(&mut self, header: Header);
}

macro_rules! wire_message {
    ($($t:ident),* $(,)?) => {$(
        impl WireMessage for msg::$t {
            const FULL_NAME: &'static str = concat!("tandem.v1.", stringify!($t));
            fn header(&self) -> Option<&Header> { self.header.as_ref() }
            fn set_header(&mut self, header: Header) { self.header = Some(header); }
        }
    )*};
}
wire_message!(
    VehicleState,
    DriveCommand,
    GrantRequest,
    GrantReply,
    Diagnostics,
    Status,
    PlanSet,
    TrackedObjects,
    ObstaclePoints,
    AssistanceRequest,
    MediaSignal,
    MediaStats
);

/// Why a payload could not be decoded.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum DecodeError {
    /// The sample's encoding names another message type, or is not protobuf.
    #[error("wrong encoding: expected {expected}, got {got:?}")]
    WrongEncoding {
        /// Encoding expected for this key.
        expected: String,
        /// Encoding carried by the sample.
        got: String,
    },
    /// The payload exceeds [`MAX_PAYLOAD_BYTES`].
    #[error("payload of {0} bytes exceeds the limit")]
    Oversize(usize),
    /// The bytes are not a valid protobuf message of the expected type.
    #[error("malformed protobuf: {0}")]
    Malformed(String),
    /// The message has no header.
    #[error("missing header")]
    MissingHeader,
    /// The sender speaks a schema version this build does not accept.
    #[error("unsupported schema version {got} (supported: {SCHEMA_VERSION})")]
    UnsupportedSchema {
        /// Version in the header.
        got: u32,
    },
}

impl DecodeError {
    /// Stable name used as a diagnostics counter.
    pub fn reason(&self) -> &'static str {
        match self {
            DecodeError::WrongEncoding { .. } => "wrong_encoding",
            DecodeError::Oversize(_) => "oversize",
            DecodeError::Malformed(_) => "malformed",
            DecodeError::MissingHeader => "missing_header",
            DecodeError::UnsupportedSchema { .. } => "unsupported_schema",
        }
    }
}

/// The encoding string of message type `M`.
pub fn encoding_of<M: WireMessage>() -> String {
    format!("{ENCODING_PREFIX};{}", M::FULL_NAME)
}

/// A header stamped now-ish by the caller (`stamp_ns` is passed in so that
/// algorithms and tests stay clock-free).
pub fn header(source_id: &str, stamp_ns: u64) -> Header {
    Header {
        schema_version: SCHEMA_VERSION,
        stamp_ns,
        source_id: source_id.to_owned(),
    }
}

/// Encodes `msg` into protobuf bytes.
pub fn encode<M: WireMessage>(msg: &M) -> Vec<u8> {
    msg.encode_to_vec()
}

/// Decodes a sample of type `M`.
///
/// `encoding` is the sample's Zenoh encoding as a string; `None` skips the
/// encoding check (for payloads that arrive without one, e.g. query bodies
/// from clients that do not set it). An empty encoding string is accepted
/// only for the same reason: Zenoh's default encoding.
pub fn decode<M: WireMessage>(bytes: &[u8], encoding: Option<&str>) -> Result<M, DecodeError> {
    if let Some(enc) = encoding {
        let expected = encoding_of::<M>();
        if enc != expected && enc != "zenoh/bytes" && !enc.is_empty() {
            return Err(DecodeError::WrongEncoding {
                expected,
                got: enc.to_owned(),
            });
        }
    }
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(DecodeError::Oversize(bytes.len()));
    }
    let msg = M::decode(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    let header = msg.header().ok_or(DecodeError::MissingHeader)?;
    if header.schema_version != SCHEMA_VERSION {
        return Err(DecodeError::UnsupportedSchema {
            got: header.schema_version,
        });
    }
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{DriveCommand, Gear, GrantRequest, Status, VehicleState};

    fn cmd() -> DriveCommand {
        DriveCommand {
            header: Some(header("rct-1", 42)),
            grant_token: 0xdead_beef,
            seq: 7,
            steering_rad: -0.12,
            accel_mps2: 1.5,
            gear: Gear::Drive as i32,
            ..Default::default()
        }
    }

    #[test]
    fn round_trip_drive_command() {
        let c = cmd();
        let bytes = encode(&c);
        let back: DriveCommand = decode(&bytes, Some(&encoding_of::<DriveCommand>())).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn round_trip_status_with_nested_state() {
        let s = Status {
            header: Some(header("veh-1", 1)),
            state: Some(VehicleState {
                header: Some(header("veh-1", 1)),
                speed_mps: 3.0,
                ..Default::default()
            }),
            distance_m: 12.5,
            ..Default::default()
        };
        let back: Status = decode(&encode(&s), None).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn encoding_names_the_type() {
        assert_eq!(
            encoding_of::<DriveCommand>(),
            "application/protobuf;tandem.v1.DriveCommand"
        );
    }

    #[test]
    fn wrong_encoding_is_rejected() {
        let bytes = encode(&cmd());
        let err = decode::<DriveCommand>(&bytes, Some(&encoding_of::<GrantRequest>())).unwrap_err();
        assert_eq!(err.reason(), "wrong_encoding");
    }

    #[test]
    fn garbage_is_malformed() {
        let err = decode::<DriveCommand>(&[0xff, 0xff, 0xff, 0x01], None).unwrap_err();
        assert_eq!(err.reason(), "malformed");
    }

    #[test]
    fn missing_header_is_rejected() {
        let mut c = cmd();
        c.header = None;
        let err = decode::<DriveCommand>(&encode(&c), None).unwrap_err();
        assert_eq!(err, DecodeError::MissingHeader);
    }

    #[test]
    fn other_schema_version_is_rejected() {
        let mut c = cmd();
        c.header.as_mut().unwrap().schema_version = 99;
        let err = decode::<DriveCommand>(&encode(&c), None).unwrap_err();
        assert_eq!(err, DecodeError::UnsupportedSchema { got: 99 });
    }

    #[test]
    fn oversize_is_rejected_unread() {
        let big = vec![0u8; MAX_PAYLOAD_BYTES + 1];
        let err = decode::<DriveCommand>(&big, None).unwrap_err();
        assert_eq!(err.reason(), "oversize");
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..256)) {
            let _ = decode::<DriveCommand>(&bytes, None);
            let _ = decode::<GrantRequest>(&bytes, Some("text/plain"));
        }

        #[test]
        fn any_command_round_trips(seq in 0u64.., token in 0u64.., steer in -1.0f64..1.0, acc in -8.0f64..3.0) {
            let c = DriveCommand { header: Some(header("t", 5)), grant_token: token, seq, steering_rad: steer, accel_mps2: acc, gear: 4, ..Default::default() };
            let back: DriveCommand = decode(&encode(&c), None).unwrap();
            proptest::prop_assert_eq!(back, c);
        }
    }
}
