//! `vehicle can …`: bench tools for the drive-by-wire bus.
//! - `dump`: decode and print frames from a bus, like candump with signal
//!   names, and check each Movebox frame's checksum;
//! - `send`: encode a message from signal values (alive counter and checksum
//!   filled in) and send it, once or cyclically;
//! - `bench`: latency from a control decision to the frame on the bus, and
//!   cyclic send jitter at 100 Hz, on the in-process and UDP buses.
use crate::dbw::bus::{BusConfig, BusError, CanBus, InProcessHub, UdpBusConfig};
use crate::dbw::dbc::Database;
use crate::dbw::driver::{DbwCommand, DriverParams, MoveboxDriver};
use crate::dbw::CanFrame;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tandem_common::stats::{quantile, sorted};

/// A bus named on the command line: `udp`, `udp:PORT`, `socketcan:IFACE`.
pub fn parse_bus(spec: &str) -> Result<BusConfig, String> {
    match spec.split_once(':') {
        None if spec == "udp" => Ok(BusConfig::Udp(UdpBusConfig::default())),
        None if spec == "in-process" => Ok(BusConfig::InProcess),
        Some(("udp", port)) => port
            .parse()
            .map(|port| {
                BusConfig::Udp(UdpBusConfig {
                    port,
                    ..Default::default()
                })
            })
            .map_err(|_| format!("--bus {spec}: {port} is not a UDP port")),
        Some(("socketcan", iface)) if !iface.is_empty() => Ok(BusConfig::Socketcan {
            interface: iface.to_owned(),
        }),
        _ => Err(format!(
            "--bus {spec}: expected udp, udp:PORT, socketcan:IFACE or in-process"
        )),
    }
}

/// Opens an external bus for a tool.
pub fn open(cfg: &BusConfig) -> anyhow::Result<Box<dyn CanBus>> {
    cfg.open()?
        .ok_or_else(|| anyhow::anyhow!("the in-process bus exists only inside one process; use udp or socketcan"))
}

/// One line of `vehicle can dump`.
pub fn describe(db: &Database, f: &CanFrame) -> String {
    match db.decode(f) {
        Ok(d) => {
            let signals: Vec<String> = d.signals.iter().map(|(n, v)| format!("{n}={v}")).collect();
            let integrity = if d.message.starts_with("MB_") {
                match db.check_integrity(f) {
                    Ok(_) => "",
                    Err(_) => "  CHECKSUM MISMATCH",
                }
            } else {
                ""
            };
            format!("{f}  {} {}{integrity}", d.message, signals.join(" "))
        }
        Err(e) => format!("{f}  ({e})"),
    }
}

/// `vehicle can dump`: prints frames until `count` frames or `duration`.
pub fn dump(db: &Database, bus: &mut dyn CanBus, count: Option<u64>, duration: Option<Duration>) -> anyhow::Result<()> {
    let start = Instant::now();
    let epoch = std::time::SystemTime::now();
    let mut n = 0u64;
    loop {
        if count.is_some_and(|c| n >= c) || duration.is_some_and(|d| start.elapsed() >= d) {
            return Ok(());
        }
        match bus.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(f)) => {
                let t = epoch
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|e| e + start.elapsed())
                    .unwrap_or_default();
                println!("({:.6}) {}  {}", t.as_secs_f64(), bus.name(), describe(db, &f));
                n += 1;
            }
            Ok(None) => {}
            Err(e @ BusError::Malformed { .. }) => eprintln!("skipped: {e}"),
            Err(e) => return Err(e.into()),
        }
    }
}

/// Parses `NAME=VALUE` signal assignments.
pub fn parse_signals(args: &[String]) -> anyhow::Result<Vec<(String, f64)>> {
    args.iter()
        .map(|a| {
            let (k, v) = a
                .split_once('=')
                .ok_or_else(|| anyhow::anyhow!("{a}: expected SIGNAL=VALUE"))?;
            let v: f64 = v.parse().map_err(|_| anyhow::anyhow!("{a}: {v} is not a number"))?;
            Ok((k.to_owned(), v))
        })
        .collect()
}

/// Latency and jitter of the cyclic command path on one bus.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BusBench {
    /// Bus name.
    pub bus: String,
    /// Cycles run.
    pub cycles: u64,
    /// Decision → frame received by another node: p50, p99, max, microseconds.
    pub latency_us: [f64; 3],
    /// |period − 10 ms| of the received steering frames: p50, p99, max, microseconds.
    pub jitter_us: [f64; 3],
    /// Steering frames lost.
    pub lost: u64,
}

fn quantiles(v: Vec<f64>) -> [f64; 3] {
    if v.is_empty() {
        return [0.0; 3];
    }
    let v = sorted(v);
    [quantile(&v, 0.5), quantile(&v, 0.99), quantile(&v, 1.0)]
}

/// Runs the driver at 100 Hz on its own timer thread for `cycles` cycles on
/// `cfg`'s bus, with a receiver on a second node timing every steering frame.
pub fn bench(db: Arc<Database>, cfg: &BusConfig, cycles: u64) -> anyhow::Result<BusBench> {
    let (mut tx, mut rx): (Box<dyn CanBus>, Box<dyn CanBus>) = match cfg {
        BusConfig::InProcess => {
            let hub = InProcessHub::new();
            (Box::new(hub.node("driver")), Box::new(hub.node("receiver")))
        }
        other => (open(other)?, open(other)?),
    };
    let name = tx.name();
    let steer_id = 0x100;
    let t0 = Instant::now();
    let period = Duration::from_millis(10);
    let receiver = std::thread::spawn(move || -> Vec<(u8, f64)> {
        let mut got = Vec::new();
        let deadline = Instant::now() + period * (cycles as u32 + 100);
        while Instant::now() < deadline && (got.len() as u64) < cycles {
            if let Ok(Some(f)) = rx.recv_timeout(Duration::from_millis(50)) {
                if f.id == steer_id {
                    got.push((f.data[6] >> 4, t0.elapsed().as_secs_f64()));
                }
            }
        }
        got
    });
    let mut driver = MoveboxDriver::new(
        db,
        DriverParams {
            status_timeout_ms: 50,
            steer_rate_limit_radps: 0.6,
            body_every_cycles: 10,
        },
    );
    let mut decided = Vec::with_capacity(cycles as usize);
    let mut next = Instant::now();
    for k in 0..cycles {
        next += period;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
        let cmd = DbwCommand {
            enable: true,
            steering_rad: 0.01 * (k % 10) as f64,
            accel_mps2: 0.5,
            gear: crate::dbw::movebox::gear::DRIVE,
            ..Default::default()
        };
        // The decision instant: the driver encodes and the frames go out.
        let t = t0.elapsed().as_secs_f64();
        for f in driver.frames(t, &cmd) {
            tx.send(&f)?;
        }
        decided.push(t);
    }
    let got = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("receiver thread panicked"))?;
    // Match frames to cycles by order (the bus keeps order); losses show as fewer frames.
    let lost = cycles.saturating_sub(got.len() as u64);
    let latency: Vec<f64> = got.iter().zip(&decided).map(|((_, r), d)| (r - d) * 1e6).collect();
    let jitter: Vec<f64> = got.windows(2).map(|w| ((w[1].1 - w[0].1) - 0.01).abs() * 1e6).collect();
    Ok(BusBench {
        bus: name,
        cycles,
        latency_us: quantiles(latency),
        jitter_us: quantiles(jitter),
        lost,
    })
}
