//! A [`Perceiver`] and the localizer on a thread of their own, so that the
//! LiDAR's ray casting (on the simulated world), NDT scan matching and the
//! perception stages, tens of milliseconds a scan, stay out of the 100 Hz
//! physics and control loop and its lock.
//!
//! The core sends each step's detections, GNSS fix, twist and measured ego
//! state. With a localizer the thread first localizes the step (EKF
//! predict and twist, GNSS, NDT on its scan) and publishes the estimate at
//! once; the step is then perceived from that estimate (before the first
//! estimate it is not perceived). Without one it is perceived from the ego
//! state sent. On the simulated
//! world the LiDAR is handed over to this thread
//! ([`tandem_sim::SimWorld::defer_lidar`]) and the world puts one sweep per
//! step into the same queue, so sweeps and steps arrive in order. The
//! thread publishes the tracked objects after each batch it drains; the
//! core reads the latest.
//!
//! When the thread falls behind (more than one scan waiting), it perceives
//! the newest scan and drops the older ones, counted; detections always
//! reach the tracker in order. Not deterministic (real time): experiments
//! run the perceiver inline instead.
use crate::localize::{Estimate, LocalizationFeed, LocalizationReport};
use crate::perceiver::Perceiver;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use tandem_perception::deskew::Twist;
use tandem_sim::sensors::{Lidar, LidarSink, LidarSweep};
use tandem_sim::SimWorld;
use tandem_types::{DetectionFrame, EgoState, GnssFix, LidarScan, Object};

/// What the core sends.
#[derive(Debug)]
enum Input {
    /// A simulated LiDAR's sweep over one physics step.
    Sweep(LidarSweep),
    /// The end of one step: its detections, scans and the ego state.
    Step {
        t_s: f64,
        detections: Option<DetectionFrame>,
        scans: Vec<LidarScan>,
        gnss: Option<GnssFix>,
        ego: EgoState,
        truth: Option<EgoState>,
        twist: Twist,
    },
    Stop,
}

/// The thread's latest output.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Perceived {
    /// Batches processed.
    pub seq: u64,
    /// Time of the latest step taken in, seconds.
    pub t_s: f64,
    /// The confirmed tracks as objects, world frame.
    pub objects: Vec<Object>,
    /// Scans perceived.
    pub scans: u64,
    /// Scans dropped because a newer one was waiting.
    pub scans_dropped: u64,
    /// Wall time of each LiDAR stage so far (empty without LiDAR scans).
    pub stages: Vec<crate::perceiver::StageTime>,
    /// The latest scan's thinned obstacle returns.
    pub points: std::sync::Arc<crate::perceiver::ScanPoints>,
}

/// One step as the core sends it.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// End of the step, s.
    pub t_s: f64,
    /// The detector frame due in it.
    pub detections: Option<&'a DetectionFrame>,
    /// The scans completed in it (on the simulated world they come from the
    /// thread's own LiDAR instead).
    pub scans: &'a [LidarScan],
    /// The GNSS fix due in it.
    pub gnss: Option<&'a GnssFix>,
    /// The ego state: the one to perceive from without a localizer, the
    /// measured one (speed, steering) with it.
    pub ego: EgoState,
    /// A simulated world's true ego state, to judge the estimate by
    /// (evaluation only, never an input).
    pub truth: Option<EgoState>,
    /// The twist measured over the step.
    pub twist: Twist,
}

/// The perception thread.
#[derive(Debug)]
pub struct PerceptionThread {
    tx: Sender<Input>,
    latest: Arc<Mutex<Perceived>>,
    estimate: Arc<Mutex<Option<Estimate>>>,
    report: Arc<Mutex<Option<LocalizationReport>>>,
    handle: Option<JoinHandle<()>>,
}

impl PerceptionThread {
    /// Starts `perceiver` and `localization` on their own thread; when
    /// either takes LiDAR scans (LiDAR perception, or any localization) and
    /// `sim` has a LiDAR, the simulated LiDAR is fired there too.
    pub fn spawn(
        perceiver: Option<Perceiver>,
        localization: Option<LocalizationFeed>,
        sim: Option<&mut SimWorld>,
    ) -> std::io::Result<Self> {
        let (tx, rx) = channel();
        let takes_lidar = localization.is_some() || perceiver.as_ref().is_some_and(|p| p.takes_lidar());
        let lidar = match (takes_lidar, sim) {
            (true, Some(sim)) => {
                let sweeps = tx.clone();
                // A send fails only once the thread has gone; the sweep is
                // then of no use to anyone.
                sim.defer_lidar(LidarSink::new(move |s| {
                    let _ = sweeps.send(Input::Sweep(s));
                }))
            }
            _ => None,
        };
        let latest = Arc::new(Mutex::new(Perceived::default()));
        let estimate = Arc::new(Mutex::new(None));
        let report = Arc::new(Mutex::new(None));
        let out = Outputs {
            perceived: latest.clone(),
            estimate: estimate.clone(),
            report: report.clone(),
        };
        let handle = std::thread::Builder::new()
            .name("perception".into())
            .spawn(move || run(perceiver, localization, lidar, rx, out))?;
        Ok(Self {
            tx,
            latest,
            estimate,
            report,
            handle: Some(handle),
        })
    }

    /// Sends one step.
    pub fn submit(&self, step: StepInput<'_>) {
        let _ = self.tx.send(Input::Step {
            t_s: step.t_s,
            detections: step.detections.cloned(),
            scans: step.scans.to_vec(),
            gnss: step.gnss.copied(),
            ego: step.ego,
            truth: step.truth,
            twist: step.twist,
        });
    }

    /// The localizer's report so far (refreshed once a second; `None`
    /// without a localizer).
    pub fn localization_report(&self) -> Option<LocalizationReport> {
        self.report.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The localizer's latest estimate (`None` without a localizer or
    /// before its first estimate).
    pub fn estimate(&self) -> Option<Estimate> {
        *self.estimate.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The latest output.
    pub fn latest(&self) -> Perceived {
        self.latest.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The latest objects.
    pub fn objects(&self) -> Vec<Object> {
        self.latest.lock().unwrap_or_else(|e| e.into_inner()).objects.clone()
    }

    /// Whether the thread still runs.
    pub fn alive(&self) -> bool {
        self.handle.as_ref().is_some_and(|h| !h.is_finished())
    }
}

impl Drop for PerceptionThread {
    fn drop(&mut self) {
        let _ = self.tx.send(Input::Stop);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// One step as the perceiver takes it.
struct Step {
    t_s: f64,
    detections: Option<DetectionFrame>,
    scans: Vec<LidarScan>,
    gnss: Option<GnssFix>,
    ego: EgoState,
    truth: Option<EgoState>,
    twist: Twist,
}

/// Where the thread publishes.
struct Outputs {
    perceived: Arc<Mutex<Perceived>>,
    estimate: Arc<Mutex<Option<Estimate>>>,
    report: Arc<Mutex<Option<LocalizationReport>>>,
}

/// How often the localization report is refreshed, s (it sorts every
/// scan's time).
const REPORT_PERIOD_S: f64 = 1.0;

/// One drained batch: the steps in order, each with the scans completed
/// since the step before it; and whether to stop after it. Scans fired
/// after the batch's last step wait in `fired` for the next step (the world
/// puts a step's sweep in before the core sends the step).
fn steps_of(batch: Vec<Input>, lidar: &mut Option<Lidar>, fired: &mut Vec<LidarScan>) -> (Vec<Step>, bool) {
    let mut steps = Vec::new();
    let mut stop = false;
    for input in batch {
        match input {
            Input::Sweep(s) => {
                if let Some(l) = lidar.as_mut() {
                    fired.extend(l.fire_sweep(&s));
                }
            }
            Input::Step {
                t_s,
                detections,
                mut scans,
                gnss,
                ego,
                truth,
                twist,
            } => {
                scans.append(fired);
                steps.push(Step {
                    t_s,
                    detections,
                    scans,
                    gnss,
                    ego,
                    truth,
                    twist,
                });
            }
            Input::Stop => stop = true,
        }
    }
    (steps, stop)
}

fn run(
    mut perceiver: Option<Perceiver>,
    mut localization: Option<LocalizationFeed>,
    mut lidar: Option<Lidar>,
    rx: Receiver<Input>,
    out: Outputs,
) {
    let mut dropped = 0;
    let mut seq = 0;
    let mut fired = Vec::new();
    let mut reported_t_s = f64::NEG_INFINITY;
    while let Ok(first) = rx.recv() {
        let mut batch = vec![first];
        batch.extend(rx.try_iter());
        let (steps, stop) = steps_of(batch, &mut lidar, &mut fired);
        // Only the newest scan of the batch is worth its time.
        let newest = steps.iter().rposition(|s| !s.scans.is_empty());
        let mut t_s = None;
        for (i, mut step) in steps.into_iter().enumerate() {
            let keep = usize::from(Some(i) == newest);
            let n = step.scans.len();
            dropped += (n - keep) as u64;
            step.scans.drain(..n - keep);
            let seen_from = match localization.as_mut() {
                Some(l) => {
                    l.observe_parts(step.t_s, step.twist, step.gnss.as_ref(), &step.scans);
                    let estimate = l.estimate();
                    *out.estimate.lock().unwrap_or_else(|e| e.into_inner()) = estimate;
                    if let Some(truth) = &step.truth {
                        l.record(step.t_s, truth);
                    }
                    if step.t_s >= reported_t_s + REPORT_PERIOD_S || stop {
                        reported_t_s = step.t_s;
                        *out.report.lock().unwrap_or_else(|e| e.into_inner()) = Some(l.report());
                    }
                    l.ego(&step.ego)
                }
                None => Some(step.ego),
            };
            if let (Some(p), Some(ego)) = (perceiver.as_mut(), seen_from) {
                p.observe(step.detections.as_ref(), &step.scans, &ego, step.twist);
            }
            t_s = Some(step.t_s);
        }
        seq += 1;
        if let Some(perceiver) = &perceiver {
            let scans = perceiver.scans();
            let mut o = out.perceived.lock().unwrap_or_else(|e| e.into_inner());
            *o = Perceived {
                seq,
                t_s: t_s.unwrap_or(o.t_s),
                objects: perceiver.objects(),
                scans,
                scans_dropped: dropped,
                stages: perceiver.stage_times().summary(),
                points: if o.points.t_s == perceiver.points().t_s {
                    o.points.clone()
                } else {
                    std::sync::Arc::new(perceiver.points().clone())
                },
            };
        }
        if stop {
            break;
        }
    }
}
