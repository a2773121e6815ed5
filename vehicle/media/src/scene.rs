//! The latest picture of the simulated world for the synthetic camera and
//! microphone: the physics loop writes it while anyone watches, the feeds
//! read the newest one.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use tandem_common::geometry::Pose2;
use tandem_common::sync::lock;
use tandem_sim::actors::ObjectTruth;

/// One snapshot.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    /// Rear-axle pose of the ego in the map frame.
    pub ego: Pose2,
    /// Ego speed, m/s.
    pub speed_mps: f64,
    /// Every object in the world.
    pub objects: Vec<ObjectTruth>,
}

/// Shared between the physics loop (writer) and the feeds (readers).
#[derive(Debug, Default)]
pub struct SceneFeed {
    scene: Mutex<Arc<Scene>>,
    wanted: AtomicBool,
}

impl SceneFeed {
    /// A new, shared feed.
    pub fn shared() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// Whether a feed is running (the physics loop skips the copy otherwise).
    pub fn wanted(&self) -> bool {
        self.wanted.load(Ordering::Relaxed)
    }

    /// Set by the media service while feeds run.
    pub fn set_wanted(&self, on: bool) {
        self.wanted.store(on, Ordering::Relaxed);
    }

    /// Replaces the snapshot.
    pub fn publish(&self, scene: Scene) {
        *lock(&self.scene) = Arc::new(scene);
    }

    /// The newest snapshot.
    pub fn latest(&self) -> Arc<Scene> {
        lock(&self.scene).clone()
    }
}
