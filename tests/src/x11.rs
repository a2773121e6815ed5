//! A virtual X display for the window tests and screenshots of it: Xvfb
//! (Debian package `xvfb`, installed by `make test`; a test that cannot
//! start it fails rather than passes).
use anyhow::{anyhow, Context};
use std::path::Path;
use std::time::Duration;

/// A running Xvfb server; stopped when dropped.
pub struct Xvfb {
    child: std::process::Child,
    /// Its display name, e.g. `:93`.
    pub display: String,
}

impl Xvfb {
    /// Starts a 1280 × 1000 × 24 server on the first free display from a
    /// number derived from this process id plus `offset`, and waits until it
    /// accepts clients. A display another server holds (its lock file
    /// exists, or our server exits at once, or the lock names another pid)
    /// is skipped.
    pub fn start(offset: u32) -> anyhow::Result<Self> {
        let first = 90 + (std::process::id() + offset) % 400;
        for n in (first..first + 50).map(|n| 90 + (n - 90) % 400) {
            if Path::new(&format!("/tmp/.X{n}-lock")).exists() {
                continue;
            }
            let display = format!(":{n}");
            let mut child = std::process::Command::new("Xvfb")
                .args([display.as_str(), "-screen", "0", "1280x1000x24", "-nolisten", "tcp"])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .spawn()
                .context("Xvfb (Debian package xvfb, installed by make test)")?;
            let socket = format!("/tmp/.X11-unix/X{n}");
            let t0 = std::time::Instant::now();
            loop {
                if child.try_wait()?.is_some() {
                    // Lost the race for this display: try the next one.
                    break;
                }
                // Ours once the lock names our server's pid (Xvfb writes it).
                let lock = std::fs::read_to_string(format!("/tmp/.X{n}-lock")).unwrap_or_default();
                if Path::new(&socket).exists() && lock.trim().parse::<u32>().ok() == Some(child.id()) {
                    return Ok(Self { child, display });
                }
                if t0.elapsed() > Duration::from_secs(10) {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(anyhow!("Xvfb {display}: no socket {socket} after 10 s"));
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        Err(anyhow!("Xvfb: no free display from :{first} on"))
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A screenshot: packed RGB rows.
pub struct Screenshot {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Packed RGB, `width × height × 3` bytes.
    pub rgb: Vec<u8>,
}

impl Screenshot {
    /// The pixel at (x, y).
    pub fn at(&self, x: usize, y: usize) -> [u8; 3] {
        let k = 3 * (y * self.width + x);
        [self.rgb[k], self.rgb[k + 1], self.rgb[k + 2]]
    }

    /// How many pixels of the rectangle from the origin to (`w`, `h`) are
    /// exactly `c`.
    pub fn count_in(&self, w: usize, h: usize, c: [u8; 3]) -> usize {
        (0..h.min(self.height))
            .flat_map(|y| (0..w.min(self.width)).map(move |x| (x, y)))
            .filter(|&(x, y)| self.at(x, y) == c)
            .count()
    }
}

/// Grabs the root window of `display` as RGB and saves it as PNG at `png`.
pub fn screenshot(display: &str, png: &Path) -> anyhow::Result<Screenshot> {
    use gstreamer::prelude::*;
    let desc = format!(
        "ximagesrc display-name={display} use-damage=false num-buffers=1 ! videoconvert ! video/x-raw,format=RGB ! tee name=t \
         t. ! queue ! appsink name=sink sync=false t. ! queue ! pngenc ! filesink location=\"{}\"",
        png.display()
    );
    let p = tandem_common::media::gst::Pipeline::parse("screenshot", &desc)?;
    let sink = p.app_sink("sink")?;
    p.play()?;
    let sample = sink
        .try_pull_sample(gstreamer::ClockTime::from_seconds(5))
        .ok_or_else(|| anyhow!("no screenshot: {:?}", p.take_error()))?;
    let caps = sample.caps().ok_or_else(|| anyhow!("no caps"))?;
    let s = caps.structure(0).ok_or_else(|| anyhow!("no caps structure"))?;
    let (w, h) = (s.get::<i32>("width")? as usize, s.get::<i32>("height")? as usize);
    let map = sample.buffer().ok_or_else(|| anyhow!("no buffer"))?.map_readable()?;
    let stride = (w * 3).div_ceil(4) * 4;
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        rgb.extend_from_slice(&map[y * stride..y * stride + w * 3]);
    }
    // Let the PNG branch finish.
    if let Some(bus) = p.inner().bus() {
        let _ = bus.timed_pop_filtered(gstreamer::ClockTime::from_seconds(3), &[gstreamer::MessageType::Eos]);
    }
    Ok(Screenshot {
        width: w,
        height: h,
        rgb,
    })
}
