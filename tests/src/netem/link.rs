//! An emulated link between two network namespaces: the vehicle's and the
//! tower's, joined by a pair of TUN devices whose packets pass through a
//! [`Direction`] model per direction in user space (this kernel has no
//! netem qdisc). Addresses: vehicle 10.77.0.1, tower 10.77.0.2 (point to
//! point, no route anywhere else).
use super::model::{Direction, Drop as Lost, Verdict};
use super::netns::Netns;
use super::profile::LinkProfile;
use super::tun;
use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The vehicle's address on the link.
pub const VEHICLE_ADDR: &str = "10.77.0.1";
/// The tower's address on the link.
pub const TOWER_ADDR: &str = "10.77.0.2";

/// Counters of one direction.
#[derive(Debug, Default)]
pub struct DirectionStats {
    /// Packets offered.
    pub offered: AtomicU64,
    /// Packets delivered.
    pub delivered: AtomicU64,
    /// Lost in outages.
    pub lost_outage: AtomicU64,
    /// Lost at random.
    pub lost_random: AtomicU64,
    /// Dropped by the full bottleneck queue.
    pub lost_queue: AtomicU64,
    /// Bytes delivered.
    pub bytes: AtomicU64,
    /// Delivered packets of Zenoh's UDP link (port [`ZENOH_PORT`]): the
    /// best-effort, high-priority streams (commands, state).
    pub zenoh_udp: AtomicU64,
    /// Delivered packets of Zenoh's TCP link: the reliable and bulk streams.
    pub zenoh_tcp: AtomicU64,
    /// Delivered packets of any other UDP flow (WebRTC media).
    pub other_udp: AtomicU64,
}

/// The port the vehicle's Zenoh listens on, TCP and UDP.
pub const ZENOH_PORT: u16 = 7447;

/// What an IPv4 packet carries, by protocol and port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Zenoh over UDP.
    ZenohUdp,
    /// Zenoh over TCP.
    ZenohTcp,
    /// Other UDP.
    OtherUdp,
    /// Anything else (ICMP, other TCP, not IPv4).
    Other,
}

/// Classifies a raw IPv4 packet as read from the TUN device.
pub fn classify(packet: &[u8]) -> Flow {
    if packet.len() < 20 || packet[0] >> 4 != 4 {
        return Flow::Other;
    }
    let ihl = usize::from(packet[0] & 0x0f) * 4;
    if packet.len() < ihl + 4 {
        return Flow::Other;
    }
    let port = |i: usize| u16::from_be_bytes([packet[ihl + i], packet[ihl + i + 1]]);
    let zenoh = port(0) == ZENOH_PORT || port(2) == ZENOH_PORT;
    match (packet[9], zenoh) {
        (17, true) => Flow::ZenohUdp,
        (6, true) => Flow::ZenohTcp,
        (17, false) => Flow::OtherUdp,
        _ => Flow::Other,
    }
}

impl DirectionStats {
    /// A snapshot as plain numbers.
    pub fn snapshot(&self) -> serde_json::Value {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        serde_json::json!({
            "offered": g(&self.offered), "delivered": g(&self.delivered),
            "lost_outage": g(&self.lost_outage), "lost_random": g(&self.lost_random),
            "lost_queue": g(&self.lost_queue), "bytes": g(&self.bytes),
            "zenoh_udp": g(&self.zenoh_udp), "zenoh_tcp": g(&self.zenoh_tcp),
            "other_udp": g(&self.other_udp),
        })
    }
}

/// A running emulated link; dropping it stops the threads and removes the
/// namespaces.
pub struct EmulatedLink {
    /// The vehicle's namespace.
    pub vehicle: Netns,
    /// The tower's namespace.
    pub tower: Netns,
    /// Vehicle → tower counters.
    pub up: Arc<DirectionStats>,
    /// Tower → vehicle counters.
    pub down: Arc<DirectionStats>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

struct Due {
    at: Instant,
    seq: u64,
    packet: Vec<u8>,
}

impl PartialEq for Due {
    fn eq(&self, o: &Self) -> bool {
        (self.at, self.seq) == (o.at, o.seq)
    }
}
impl Eq for Due {}
impl PartialOrd for Due {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Due {
    // Earliest first in a max-heap.
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (o.at, o.seq).cmp(&(self.at, self.seq))
    }
}

fn readable(f: &File, timeout_ms: i32) -> bool {
    let mut p = libc::pollfd {
        fd: f.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd.
    unsafe { libc::poll(&mut p, 1, timeout_ms) > 0 }
}

fn pump(
    mut src: File,
    mut dst: File,
    mut model: Direction,
    t0: Instant,
    stats: Arc<DirectionStats>,
    stop: Arc<AtomicBool>,
) -> Vec<std::thread::JoinHandle<()>> {
    let (tx, rx) = std::sync::mpsc::channel::<Due>();
    let s2 = stop.clone();
    let st2 = stats.clone();
    let reader = std::thread::spawn(move || {
        let mut buf = vec![0u8; 65536];
        let mut seq = 0u64;
        while !stop.load(Ordering::Relaxed) {
            if !readable(&src, 50) {
                continue;
            }
            let Ok(n) = src.read(&mut buf) else { break };
            stats.offered.fetch_add(1, Ordering::Relaxed);
            let now = Instant::now();
            match model.on_packet(now.duration_since(t0).as_secs_f64(), n) {
                Verdict::Lost(d) => {
                    let c = match d {
                        Lost::Outage => &stats.lost_outage,
                        Lost::Random => &stats.lost_random,
                        Lost::Queue => &stats.lost_queue,
                    };
                    c.fetch_add(1, Ordering::Relaxed);
                }
                Verdict::Deliver(at_s) => {
                    seq += 1;
                    let at = t0 + Duration::from_secs_f64(at_s);
                    if tx
                        .send(Due {
                            at,
                            seq,
                            packet: buf[..n].to_vec(),
                        })
                        .is_err()
                    {
                        break;
                    }
                }
            }
        }
    });
    let writer = std::thread::spawn(move || {
        let mut heap = BinaryHeap::new();
        while !s2.load(Ordering::Relaxed) {
            let wait = heap
                .peek()
                .map(|d: &Due| d.at.saturating_duration_since(Instant::now()))
                .unwrap_or(Duration::from_millis(50))
                .min(Duration::from_millis(50));
            match rx.recv_timeout(wait) {
                Ok(d) => heap.push(d),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                Err(_) => break,
            }
            while heap.peek().is_some_and(|d| d.at <= Instant::now()) {
                let d = heap.pop().expect("peeked");
                if dst.write_all(&d.packet).is_ok() {
                    st2.delivered.fetch_add(1, Ordering::Relaxed);
                    st2.bytes.fetch_add(d.packet.len() as u64, Ordering::Relaxed);
                    match classify(&d.packet) {
                        Flow::ZenohUdp => &st2.zenoh_udp,
                        Flow::ZenohTcp => &st2.zenoh_tcp,
                        Flow::OtherUdp => &st2.other_udp,
                        Flow::Other => continue,
                    }
                    .fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    });
    vec![reader, writer]
}

impl EmulatedLink {
    /// Brings up the link of `profile` between two fresh namespaces named
    /// after `tag` (keep it short and unique per test), seeded by `seed`.
    pub fn start(profile: &LinkProfile, tag: &str, seed: u64) -> anyhow::Result<Self> {
        let vehicle = Netns::create(&format!("tdm-v-{tag}"))?;
        let tower = Netns::create(&format!("tdm-t-{tag}"))?;
        let (tv, tt) = (format!("tv{tag}"), format!("tt{tag}"));
        let fv = tun::open(&tv).map_err(|e| anyhow::anyhow!("TUN {tv}: {e}"))?;
        let ft = tun::open(&tt).map_err(|e| anyhow::anyhow!("TUN {tt}: {e}"))?;
        vehicle.adopt(&tv)?;
        tower.adopt(&tt)?;
        vehicle.ip(&["addr", "add", VEHICLE_ADDR, "peer", TOWER_ADDR, "dev", &tv])?;
        tower.ip(&["addr", "add", TOWER_ADDR, "peer", VEHICLE_ADDR, "dev", &tt])?;
        vehicle.ip(&["link", "set", &tv, "up", "mtu", "1500"])?;
        tower.ip(&["link", "set", &tt, "up", "mtu", "1500"])?;
        let stop = Arc::new(AtomicBool::new(false));
        let up = Arc::new(DirectionStats::default());
        let down = Arc::new(DirectionStats::default());
        let t0 = Instant::now();
        let (up_model, down_model) = profile.models(seed)?;
        let mut threads = pump(fv.try_clone()?, ft.try_clone()?, up_model, t0, up.clone(), stop.clone());
        threads.extend(pump(ft, fv, down_model, t0, down.clone(), stop.clone()));
        Ok(Self {
            vehicle,
            tower,
            up,
            down,
            stop,
            threads,
        })
    }
}

impl Drop for EmulatedLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packet(proto: u8, sport: u16, dport: u16) -> Vec<u8> {
        let mut p = vec![0u8; 28];
        p[0] = 0x45;
        p[9] = proto;
        p[20..22].copy_from_slice(&sport.to_be_bytes());
        p[22..24].copy_from_slice(&dport.to_be_bytes());
        p
    }

    #[test]
    fn packets_are_told_apart_by_protocol_and_port() {
        assert_eq!(classify(&packet(17, 40000, ZENOH_PORT)), Flow::ZenohUdp);
        assert_eq!(classify(&packet(17, ZENOH_PORT, 40000)), Flow::ZenohUdp);
        assert_eq!(classify(&packet(6, ZENOH_PORT, 40000)), Flow::ZenohTcp);
        assert_eq!(classify(&packet(17, 50000, 50001)), Flow::OtherUdp);
        assert_eq!(classify(&packet(1, 0, 0)), Flow::Other);
        assert_eq!(classify(&[0x60; 40]), Flow::Other, "IPv6");
        assert_eq!(classify(&[0x45; 10]), Flow::Other, "truncated");
    }
}
