//! Linux SocketCAN raw sockets through the `socketcan` crate: the backend
//! for the car's `can0` and for `vcan` bench set-ups. Cyclic transmission is
//! the driver's own 100 Hz timer, not the kernel broadcast manager.
//!
//! This backend compiles everywhere Linux does; opening it needs a kernel
//! with AF_CAN and an interface of that name (the project's VM has neither,
//! and its tests skip with a message saying so).
use super::{BusError, CanBus};
use crate::CanFrame;
use socketcan::{CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, StandardId};
use std::time::Duration;

/// A raw SocketCAN socket bound to one interface.
pub struct SocketCanBus {
    sock: CanSocket,
    name: String,
}

impl std::fmt::Debug for SocketCanBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketCanBus").field("name", &self.name).finish()
    }
}

impl SocketCanBus {
    /// Opens `interface` (e.g. `can0`, `vcan0`).
    pub fn open(interface: &str) -> Result<Self, BusError> {
        let name = format!("socketcan:{interface}");
        let sock = CanSocket::open(interface).map_err(|source| BusError::Io {
            bus: name.clone(),
            what: "opening the interface (needs AF_CAN and the interface)".into(),
            source,
        })?;
        Ok(Self { sock, name })
    }

    fn io(&self, what: &str, source: std::io::Error) -> BusError {
        BusError::Io {
            bus: self.name.clone(),
            what: what.into(),
            source,
        }
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let id: Id = if frame.extended {
            ExtendedId::new(frame.id).map(Id::Extended)
        } else {
            StandardId::new(frame.id as u16).map(Id::Standard)
        }
        .ok_or_else(|| BusError::Malformed {
            bus: self.name.clone(),
            what: format!("id {:#x}", frame.id),
        })?;
        let f = socketcan::CanFrame::new(id, frame.payload()).ok_or_else(|| BusError::Malformed {
            bus: self.name.clone(),
            what: "payload".into(),
        })?;
        self.sock.write_frame(&f).map_err(|e| self.io("write", e))
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let t = timeout.max(Duration::from_micros(1));
        self.sock.set_read_timeout(t).map_err(|e| self.io("read timeout", e))?;
        match self.sock.read_frame() {
            Ok(f) => {
                let (id, extended) = match f.id() {
                    Id::Standard(s) => (s.as_raw() as u32, false),
                    Id::Extended(e) => (e.as_raw(), true),
                };
                if !matches!(f, socketcan::CanFrame::Data(_)) {
                    return Err(BusError::Malformed {
                        bus: self.name.clone(),
                        what: "remote or error frame".into(),
                    });
                }
                CanFrame::new(id, extended, f.data())
                    .map(Some)
                    .map_err(|e| BusError::Malformed {
                        bus: self.name.clone(),
                        what: e.to_string(),
                    })
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => Ok(None),
            Err(e) => Err(self.io("read", e)),
        }
    }

    fn name(&self) -> String {
        self.name.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg_attr(
        not(has_vcan),
        ignore = "needs SocketCAN (AF_CAN) and a vcan0 interface (ip link add vcan0 type vcan) at build time"
    )]
    fn vcan_round_trip() {
        let mut a = SocketCanBus::open("vcan0").unwrap();
        let mut b = SocketCanBus::open("vcan0").unwrap();
        let f = CanFrame::new(0x123, false, &[1, 2, 3]).unwrap();
        a.send(&f).unwrap();
        assert_eq!(b.recv_timeout(Duration::from_secs(1)).unwrap(), Some(f));
    }
}
