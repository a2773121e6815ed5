//! The CAN bus behind one trait, with three backends:
//! - [`in_process`]: a broadcast hub inside one process, for the simulator
//!   and tests (no sockets, no threads of its own);
//! - [`udp`]: CAN frames in UDP multicast datagrams, wire-compatible with
//!   python-can's `udp_multicast` interface (msgpack), for tests across
//!   processes and network namespaces;
//! - [`socketcan`](self::socketcan): Linux SocketCAN raw sockets through the
//!   `socketcan` crate, for the car (`can0`) and `vcan` bench set-ups.
//!
//! A bus is broadcast: every frame one node sends reaches every other node,
//! not the sender.
pub mod in_process;
pub mod socketcan;
pub mod udp;

use super::CanFrame;
use std::time::Duration;

pub use in_process::{InProcessBus, InProcessHub};
pub use udp::{UdpBus, UdpBusConfig};

/// A bus operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The OS refused a socket operation.
    #[error("{bus}: {what}: {source}")]
    Io {
        /// Bus name.
        bus: String,
        /// What was attempted.
        what: String,
        /// Underlying error.
        source: std::io::Error,
    },
    /// All other nodes are gone (in-process bus).
    #[error("{0}: the bus is closed")]
    Closed(String),
    /// A datagram or frame that is not a valid CAN frame (counted, skipped).
    #[error("{bus}: malformed frame: {what}")]
    Malformed {
        /// Bus name.
        bus: String,
        /// What was wrong.
        what: String,
    },
}

/// One node on a CAN bus.
pub trait CanBus: Send {
    /// Sends one frame to every other node.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;
    /// Waits up to `timeout` for the next frame from another node.
    /// Malformed input is an error the caller counts; the next call goes on.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError>;
    /// The next waiting frame, if any, without waiting.
    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        self.recv_timeout(Duration::ZERO)
    }
    /// A name for logs and errors (`udp:239.74.163.2:43113`, `socketcan:can0`, ...).
    fn name(&self) -> String;
}

/// Errors after which one [`drain`] stops reading, so a dead socket that
/// keeps failing cannot hold a control cycle.
pub const MAX_ERRORS_PER_DRAIN: u64 = 1000;

/// What one [`drain`] saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Drained {
    /// Frames handed on.
    pub frames: u64,
    /// Receive errors (malformed datagrams, socket errors), dropped.
    pub errors: u64,
}

/// Hands every frame waiting on `bus` to `on_frame`, without waiting.
/// Malformed frames are dropped and counted; reading stops when the bus is
/// empty or after [`MAX_ERRORS_PER_DRAIN`] errors.
pub fn drain(bus: &mut dyn CanBus, mut on_frame: impl FnMut(&CanFrame)) -> Drained {
    let mut d = Drained::default();
    loop {
        match bus.try_recv() {
            Ok(Some(f)) => {
                d.frames += 1;
                on_frame(&f);
            }
            Ok(None) => return d,
            Err(_) => {
                d.errors += 1;
                if d.errors >= MAX_ERRORS_PER_DRAIN {
                    return d;
                }
            }
        }
    }
}

/// Which bus to open (`[dbw.bus]` in `config/vehicle.toml`).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BusConfig {
    /// Only the in-process bus between the driver and the ECU emulator.
    InProcess,
    /// UDP multicast (python-can `udp_multicast` compatible).
    Udp(UdpBusConfig),
    /// Linux SocketCAN interface.
    Socketcan {
        /// Interface name, e.g. `can0` or `vcan0`.
        interface: String,
    },
}

impl BusConfig {
    /// Opens an external bus; `None` for [`BusConfig::InProcess`].
    pub fn open(&self) -> Result<Option<Box<dyn CanBus>>, BusError> {
        Ok(match self {
            BusConfig::InProcess => None,
            BusConfig::Udp(c) => Some(Box::new(UdpBus::open(c)?)),
            BusConfig::Socketcan { interface } => Some(Box::new(socketcan::SocketCanBus::open(interface)?)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bus that replays a script: `Some(true)` a frame, `Some(false)` an
    /// error, then empty (or failing forever with `fail_forever`).
    struct Scripted {
        script: std::collections::VecDeque<bool>,
        fail_forever: bool,
    }

    impl CanBus for Scripted {
        fn send(&mut self, _: &CanFrame) -> Result<(), BusError> {
            Ok(())
        }
        fn recv_timeout(&mut self, _: Duration) -> Result<Option<CanFrame>, BusError> {
            let malformed = || BusError::Malformed {
                bus: "scripted".into(),
                what: "test".into(),
            };
            match self.script.pop_front() {
                Some(true) => Ok(Some(CanFrame::new(0x200, false, &[1]).unwrap())),
                Some(false) => Err(malformed()),
                None if self.fail_forever => Err(malformed()),
                None => Ok(None),
            }
        }
        fn name(&self) -> String {
            "scripted".into()
        }
    }

    #[test]
    fn drain_skips_malformed_frames_and_a_dead_socket_cannot_hold_it() {
        let mut bus = Scripted {
            script: [true, false, true, true].into(),
            fail_forever: false,
        };
        let mut seen = 0;
        let d = drain(&mut bus, |f| {
            assert_eq!(f.id, 0x200);
            seen += 1;
        });
        assert_eq!(d, Drained { frames: 3, errors: 1 });
        assert_eq!(seen, 3);
        let mut dead = Scripted {
            script: [true].into(),
            fail_forever: true,
        };
        let d = drain(&mut dead, |_| {});
        assert_eq!(
            d,
            Drained {
                frames: 1,
                errors: MAX_ERRORS_PER_DRAIN
            }
        );
    }
}
