//! CAN frames over UDP multicast, one frame per datagram, in python-can's
//! `udp_multicast` wire format: a msgpack map with the keys `timestamp`,
//! `arbitration_id`, `is_extended_id`, `is_remote_frame`, `is_error_frame`,
//! `channel`, `dlc`, `data` (bin), `is_fd`, `bitrate_switch`,
//! `error_state_indicator`. Default group and port are python-can's
//! (239.74.163.2:43113), so a python-can peer can join the same bus.
//!
//! Every node receives on the group port (address reuse lets several nodes
//! share it) and sends from its own ephemeral socket; datagrams whose source
//! is that socket are its own echoes and are dropped. Outgoing multicast
//! leaves through `interface` (127.0.0.1 by default: the bus stays on the
//! machine, or inside the network namespace it runs in).
//!
//! Known limits: IPv4 only; remote, error and CAN FD frames are refused as
//! malformed; no flow control beyond the socket buffers.
use super::{BusError, CanBus};
use crate::CanFrame;
use socket2::{Domain, Protocol, SockAddr, Socket, Type};
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::time::Duration;

/// UDP multicast bus configuration (`[dbw.bus]` with `kind = "udp"`).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct UdpBusConfig {
    /// Multicast group (python-can's default 239.74.163.2).
    pub group: Ipv4Addr,
    /// UDP port (python-can's default 43113).
    pub port: u16,
    /// Address of the interface multicast goes out of and is joined on.
    pub interface: Ipv4Addr,
    /// Multicast time-to-live (hops).
    pub ttl: u32,
}

impl Default for UdpBusConfig {
    fn default() -> Self {
        Self {
            group: Ipv4Addr::new(239, 74, 163, 2),
            port: 43113,
            interface: Ipv4Addr::LOCALHOST,
            ttl: 1,
        }
    }
}

#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Wire {
    timestamp: f64,
    arbitration_id: u32,
    is_extended_id: bool,
    #[serde(default)]
    is_remote_frame: bool,
    #[serde(default)]
    is_error_frame: bool,
    #[serde(default)]
    channel: Option<String>,
    dlc: u8,
    #[serde(with = "serde_bytes")]
    data: Vec<u8>,
    #[serde(default)]
    is_fd: bool,
    #[serde(default)]
    bitrate_switch: bool,
    #[serde(default)]
    error_state_indicator: bool,
}

/// A node on a UDP multicast CAN bus.
#[derive(Debug)]
pub struct UdpBus {
    rx: UdpSocket,
    tx: UdpSocket,
    tx_addr: SocketAddr,
    dest: SocketAddrV4,
    name: String,
    buf: Vec<u8>,
}

impl UdpBus {
    /// Joins the bus described by `c`.
    pub fn open(c: &UdpBusConfig) -> Result<Self, BusError> {
        let name = format!("udp:{}:{}", c.group, c.port);
        let io = |what: &str| {
            let name = name.clone();
            let what = what.to_owned();
            move |source| BusError::Io {
                bus: name,
                what,
                source,
            }
        };
        let rx = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).map_err(io("socket"))?;
        rx.set_reuse_address(true).map_err(io("SO_REUSEADDR"))?;
        rx.set_reuse_port(true).map_err(io("SO_REUSEPORT"))?;
        rx.bind(&SockAddr::from(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, c.port)))
            .map_err(io("bind"))?;
        rx.join_multicast_v4(&c.group, &c.interface)
            .map_err(io("joining the multicast group"))?;
        let tx = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).map_err(io("socket"))?;
        tx.bind(&SockAddr::from(SocketAddrV4::new(c.interface, 0)))
            .map_err(io("bind"))?;
        tx.set_multicast_if_v4(&c.interface).map_err(io("IP_MULTICAST_IF"))?;
        tx.set_multicast_ttl_v4(c.ttl).map_err(io("IP_MULTICAST_TTL"))?;
        tx.set_multicast_loop_v4(true).map_err(io("IP_MULTICAST_LOOP"))?;
        let tx: UdpSocket = tx.into();
        let tx_addr = tx.local_addr().map_err(io("local address"))?;
        Ok(Self {
            rx: rx.into(),
            tx,
            tx_addr,
            dest: SocketAddrV4::new(c.group, c.port),
            name,
            buf: vec![0; 2048],
        })
    }

    fn malformed(&self, what: String) -> BusError {
        BusError::Malformed {
            bus: self.name.clone(),
            what,
        }
    }
}

/// Encodes a frame in python-can's `udp_multicast` format.
pub fn pack(frame: &CanFrame, timestamp_s: f64, channel: &str) -> Vec<u8> {
    let w = Wire {
        timestamp: timestamp_s,
        arbitration_id: frame.id,
        is_extended_id: frame.extended,
        is_remote_frame: false,
        is_error_frame: false,
        channel: Some(channel.to_owned()),
        dlc: frame.len,
        data: frame.payload().to_vec(),
        is_fd: false,
        bitrate_switch: false,
        error_state_indicator: false,
    };
    rmp_serde::to_vec_named(&w).expect("a plain struct always serialises")
}

/// Decodes a datagram in python-can's `udp_multicast` format.
pub fn unpack(bytes: &[u8]) -> Result<CanFrame, String> {
    let w: Wire = rmp_serde::from_slice(bytes).map_err(|e| format!("not a python-can udp_multicast message: {e}"))?;
    if w.is_remote_frame || w.is_error_frame || w.is_fd {
        return Err("remote, error and CAN FD frames are not supported".into());
    }
    if w.data.len() != w.dlc as usize {
        return Err(format!("dlc {} but {} data bytes", w.dlc, w.data.len()));
    }
    CanFrame::new(w.arbitration_id, w.is_extended_id, &w.data).map_err(|e| e.to_string())
}

impl CanBus for UdpBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let bytes = pack(frame, now, "tandem");
        self.tx.send_to(&bytes, self.dest).map_err(|source| BusError::Io {
            bus: self.name.clone(),
            what: "send".into(),
            source,
        })?;
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let io = |what: &str, source| BusError::Io {
            bus: self.name.clone(),
            what: what.to_owned(),
            source,
        };
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                self.rx.set_nonblocking(true).map_err(|e| io("non-blocking", e))?;
            } else {
                self.rx.set_nonblocking(false).map_err(|e| io("blocking", e))?;
                self.rx
                    .set_read_timeout(Some(left))
                    .map_err(|e| io("read timeout", e))?;
            }
            let (n, from) = match self.rx.recv_from(&mut self.buf) {
                Ok(r) => r,
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                    return Ok(None)
                }
                Err(e) => return Err(io("receive", e)),
            };
            if from == self.tx_addr {
                // Our own frame, looped back by the kernel.
                continue;
            }
            return unpack(&self.buf[..n]).map(Some).map_err(|w| self.malformed(w));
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
    fn pack_and_unpack_round_trip_and_refuse_garbage() {
        let f = CanFrame::new(0x1ABC_DEF0, true, &[1, 2, 3]).unwrap();
        assert_eq!(unpack(&pack(&f, 1.5, "x")).unwrap(), f);
        assert!(unpack(b"\x93\x01\x02\x03").is_err());
        assert!(unpack(&[]).is_err());
    }

    #[test]
    fn two_nodes_exchange_frames_over_loopback_multicast() {
        // A port of our own so parallel tests and other buses do not meet.
        let port = 43113 + (std::process::id() % 1000) as u16 + 1;
        let c = UdpBusConfig {
            port,
            ..Default::default()
        };
        let mut a = UdpBus::open(&c).unwrap();
        let mut b = UdpBus::open(&c).unwrap();
        let f = CanFrame::new(0x200, false, &[9, 8, 7, 6, 5, 4, 3, 2]).unwrap();
        a.send(&f).unwrap();
        assert_eq!(b.recv_timeout(Duration::from_secs(2)).unwrap(), Some(f));
        assert_eq!(
            a.recv_timeout(Duration::from_millis(100)).unwrap(),
            None,
            "own echo dropped"
        );
    }
}
