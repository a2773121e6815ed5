//! Named QoS presets. Each stream in [`crate::keys`] carries one of these.
//!
//! Reliability only picks a link in Zenoh (UDP never retransmits): best-effort
//! streams ride the UDP link when one exists, reliable ones TCP.
use zenoh::qos::{CongestionControl, Priority, Reliability};

/// Priority, congestion control, express flag and reliability of a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Preset name, for logs and docs.
    pub name: &'static str,
    /// Zenoh priority.
    pub priority: Priority,
    /// Drop or block when the link queue is full.
    pub congestion: CongestionControl,
    /// Send at once instead of batching.
    pub express: bool,
    /// Link choice: best effort (UDP) or reliable (TCP).
    pub reliability: Reliability,
}

/// Drive commands and motion data: newest wins, never queue behind bulk.
pub const REAL_TIME: Qos = Qos {
    name: "RealTime",
    priority: Priority::RealTime,
    congestion: CongestionControl::Drop,
    express: true,
    reliability: Reliability::BestEffort,
};

/// Grant and assistance exchanges: must arrive, block rather than drop.
pub const INTERACTIVE_HIGH: Qos = Qos {
    name: "InteractiveHigh",
    priority: Priority::InteractiveHigh,
    congestion: CongestionControl::Block,
    express: true,
    reliability: Reliability::Reliable,
};

/// Media signalling (SDP, ICE).
pub const INTERACTIVE_LOW: Qos = Qos {
    name: "InteractiveLow",
    priority: Priority::InteractiveLow,
    congestion: CongestionControl::Block,
    express: false,
    reliability: Reliability::Reliable,
};

/// Vehicle state at 50 Hz: a stale sample is worthless, drop under congestion.
pub const DATA_HIGH: Qos = Qos {
    name: "DataHigh",
    priority: Priority::DataHigh,
    congestion: CongestionControl::Drop,
    express: false,
    reliability: Reliability::BestEffort,
};

/// Objects and plans at 10 Hz.
pub const DATA: Qos = Qos {
    name: "Data",
    priority: Priority::Data,
    congestion: CongestionControl::Drop,
    express: false,
    reliability: Reliability::Reliable,
};

/// Diagnostics at 1 Hz.
pub const BACKGROUND: Qos = Qos {
    name: "Background",
    priority: Priority::Background,
    congestion: CongestionControl::Drop,
    express: false,
    reliability: Reliability::Reliable,
};
