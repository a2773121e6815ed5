//! The live bird's-eye view: the picture of [`crate::bev`] redrawn at
//! `[bev] window_hz` from the station's latest state, objects and points,
//! shown in a window (`appsrc → videoconvert → ximagesink`, the same
//! GStreamer output the camera windows use).
//!
//! Opens when `[bev] window = "auto"`, a display exists and the station is
//! not headless. Limits: one window at a fixed 900 × 900 px; nothing to
//! pan, zoom or click; the window is not drawn before the first objects
//! message.
use crate::bev::{render_rgb, VIEW_PX};
use std::time::Duration;
use tandem_common::media::gst::{GstError, Pipeline};
use tandem_common::msg::{ObstaclePoints, TrackedObjects, VehicleState};
use tracing::warn;

/// What the window draws: the latest state, objects and points.
pub type ViewSource =
    std::sync::Arc<dyn Fn() -> Option<(Option<VehicleState>, TrackedObjects, Option<ObstaclePoints>)> + Send + Sync>;

/// A running window; closes when dropped.
pub struct BevWindow {
    pipeline: Pipeline,
    src: gstreamer_app::AppSrc,
}

impl BevWindow {
    /// Opens the window (on `DISPLAY`).
    pub fn open() -> Result<Self, GstError> {
        let desc = format!(
            "appsrc name=src is-live=true format=time do-timestamp=true block=false \
             caps=video/x-raw,format=RGB,width={VIEW_PX},height={VIEW_PX},framerate=0/1 \
             ! videoconvert ! ximagesink sync=false"
        );
        let pipeline = Pipeline::parse("bird's-eye view window", &desc)?;
        let src = pipeline.app_src("src")?;
        pipeline.play()?;
        Ok(Self { pipeline, src })
    }

    /// Shows one packed RGB frame of `VIEW_PX` × `VIEW_PX`.
    pub fn show(&self, rgb: Vec<u8>) -> Result<(), GstError> {
        self.pipeline.push(&self.src, rgb)
    }
}

impl Drop for BevWindow {
    fn drop(&mut self) {
        let _ = self.src.end_of_stream();
    }
}

/// Redraws the window every `1 / hz` s until the task is dropped; a failed
/// frame is logged once and the window goes on.
pub async fn run(window: BevWindow, hz: f64, view: ViewSource) {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let window = std::sync::Arc::new(window);
    let mut warned = false;
    loop {
        tick.tick().await;
        let (w, v) = (window.clone(), view.clone());
        // Drawing takes tens of ms: off the async workers.
        let shown = tokio::task::spawn_blocking(move || -> Result<bool, String> {
            let Some((state, objects, points)) = v() else {
                return Ok(false);
            };
            let rgb = render_rgb(state.as_ref(), &objects, points.as_ref())?;
            w.show(rgb).map_err(|e| e.to_string())?;
            Ok(true)
        })
        .await
        .unwrap_or_else(|e| Err(e.to_string()));
        if let Err(e) = shown {
            if !warned {
                warned = true;
                warn!(error = %e, "bird's-eye view window");
            }
        }
    }
}

/// Whether the window should open: `auto`, not headless, a display.
pub fn wanted(cfg: &crate::config::BevConfig, headless: bool) -> bool {
    !headless
        && cfg.window == crate::media::config::Display::Auto
        && (std::env::var_os("DISPLAY").is_some() || std::env::var_os("WAYLAND_DISPLAY").is_some())
}
