use super::*;
use crate::planning::prediction::{actors_from_objects, predict, Prediction, PredictionParams};
use crate::planning::shield::{Command, Shield};

/// The predictions the shield checks against are refreshed at this
/// interval while in Remote (the objects change at 10 Hz), s.
const REFRESH_S: f64 = 0.1;

/// Largest number of interventions kept.
const EVENTS: usize = 256;

/// The shield in the core: its predictions and what it did.
#[derive(Debug, Clone)]
pub struct SharedControl {
    shield: Shield,
    prediction: PredictionParams,
    predictions: Vec<Prediction>,
    /// Time of the predictions' first step, s.
    t0_s: f64,
    report: ShieldReport,
}

/// What the shield did over the run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ShieldReport {
    /// Remote commands it checked.
    pub commands: u64,
    /// Of those, the ones it changed.
    pub interventions: u64,
    /// The last applied command was changed.
    #[serde(skip)]
    pub active: bool,
    /// The first interventions: when (vehicle clock, s), because of which
    /// object how far ahead (s), the operator's and the applied acceleration (m/s²).
    pub events: Vec<ShieldEvent>,
}

/// One intervention.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ShieldEvent {
    /// Vehicle time, s.
    pub t_s: f64,
    /// The object the operator's command would have met.
    pub object_id: u32,
    /// How far ahead, s.
    pub conflict_in_s: f64,
    /// The operator's acceleration, m/s².
    pub wanted_accel_mps2: f64,
    /// The one applied, m/s².
    pub applied_accel_mps2: f64,
}

impl<S: SensorSource> VehicleCore<S> {
    /// Filters every remote command through `shield`, predicting the
    /// objects with `prediction` (shared control; without it the
    /// operator's validated commands are applied as they are).
    pub fn with_shield(mut self, shield: Shield, prediction: PredictionParams) -> Self {
        self.shared = Some(SharedControl {
            shield,
            prediction,
            predictions: Vec::new(),
            t0_s: f64::NEG_INFINITY,
            report: ShieldReport::default(),
        });
        self
    }

    /// What the shield did (`None` without one).
    pub fn shield_report(&self) -> Option<&ShieldReport> {
        self.shared.as_ref().map(|s| &s.report)
    }

    /// The ego state the autonomy sees, as the planning model's state.
    fn model_state(&self) -> crate::planning::mpc::model::State {
        let e = self.feed.ego(&self.sensors, &self.ego).unwrap_or(self.ego);
        crate::autonomy::model_state(&e, self.progress_m)
    }

    /// Predicts the objects afresh when the last prediction is
    /// [`REFRESH_S`] old (or `force`).
    pub(super) fn refresh_shield(&mut self, now_s: f64, force: bool) {
        let due = self
            .shared
            .as_ref()
            .is_some_and(|s| force || now_s - s.t0_s >= REFRESH_S - 1e-9);
        if !due {
            return;
        }
        let ego = self.feed.ego(&self.sensors, &self.ego).unwrap_or(self.ego);
        let objects = self.feed.objects(&self.sensors, &ego);
        let Some(s) = self.shared.as_mut() else {
            return;
        };
        let actors = actors_from_objects(&objects, &s.prediction);
        s.predictions = predict(&actors, s.shield.steps(), s.shield.params().dt_s, &s.prediction);
        s.t0_s = now_s;
    }

    /// The actuator targets for the operator's `wanted` at `now_s`: as
    /// wanted, or braked by the shield.
    pub(super) fn shielded(&mut self, now_s: f64, wanted: ActuatorCommand) -> ActuatorCommand {
        let x0 = self.model_state();
        let Some(s) = self.shared.as_mut() else {
            return wanted;
        };
        let cmd = Command {
            steering_rad: wanted.steering_rad,
            accel_mps2: wanted.accel_mps2,
        };
        let v = s.shield.filter(now_s, &x0, cmd, &s.predictions, s.t0_s);
        let r = &mut s.report;
        r.commands += 1;
        r.active = v.intervened;
        if v.intervened {
            r.interventions += 1;
            if r.events.len() < EVENTS {
                let (object_id, conflict_in_s) = v.conflict.unwrap_or_default();
                r.events.push(ShieldEvent {
                    t_s: now_s,
                    object_id,
                    conflict_in_s,
                    wanted_accel_mps2: wanted.accel_mps2,
                    applied_accel_mps2: v.command.accel_mps2,
                });
            }
        }
        ActuatorCommand {
            steering_rad: v.command.steering_rad,
            accel_mps2: v.command.accel_mps2,
        }
    }
}
