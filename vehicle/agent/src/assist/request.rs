//! The assistance request's life: raised by a trigger, sent and repeated
//! while open, accepted by one tower (the grant protocol, with its id),
//! cancelled when its cause clears by itself, closed at hand-back; every
//! request kept as a record with its times (the hand-over figures).
use super::{Monitor, Reason, Trigger};
use tandem_common::codec::header;
use tandem_common::geometry::Pose2;
use tandem_common::msg::{AssistanceRequest, AssistanceStatus, Mode, Pose2D};

/// Largest number of records kept.
const RECORDS: usize = 256;

/// How a request ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Closing {
    /// Its cause cleared by itself before a tower answered.
    Cancelled,
    /// The operator handed back to autonomy.
    HandedBack,
    /// Autonomy resumed from SafeStop (a tower's resume, the driver's engage).
    Resumed,
    /// The safety driver took over.
    Driver,
    /// A new cause replaced it (a soft hold that became a SafeStop).
    Superseded,
}

/// One request and its times (vehicle clock, s).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AssistanceRecord {
    /// Request id.
    pub id: u64,
    /// Why.
    pub reason: Reason,
    /// For the operator.
    pub detail: String,
    /// Raised.
    pub raised_t_s: f64,
    /// Route arc length there, m.
    pub progress_m: f64,
    /// Since when the car had been standing when it was raised (`None`:
    /// raised while moving).
    pub standstill_t_s: Option<f64>,
    /// A tower took control with it.
    pub accepted_t_s: Option<f64>,
    /// That tower.
    pub accepted_by: String,
    /// Its first applied remote command.
    pub first_command_t_s: Option<f64>,
    /// The request ended.
    pub closed_t_s: Option<f64>,
    /// How.
    pub closing: Option<Closing>,
    /// After a hand-back: autonomy drove above `moving_speed_mps` again.
    pub moving_again_t_s: Option<f64>,
}

/// The request being worked on.
#[derive(Debug, Clone)]
struct Active {
    id: u64,
    raised_t_s: f64,
    progress_m: f64,
    accepted_by: String,
    trigger: Trigger,
    pose: Pose2,
    mode: Mode,
    status: AssistanceStatus,
    status_t_s: f64,
    /// A change not sent yet.
    dirty: bool,
    last_sent_t_s: f64,
}

/// The vehicle's assistance state: the triggers' monitor, the request
/// being worked on, and the records.
#[derive(Debug, Clone)]
pub struct Assistance {
    /// The triggers.
    pub monitor: Monitor,
    active: Option<Active>,
    /// A closed request's last message, not sent yet.
    farewell: Option<Active>,
    records: Vec<AssistanceRecord>,
    next_id: u64,
    standing_since: Option<f64>,
}

impl Assistance {
    /// Nothing asked yet.
    pub fn new(monitor: Monitor) -> Self {
        Self {
            monitor,
            active: None,
            farewell: None,
            records: Vec::new(),
            next_id: 1,
            standing_since: None,
        }
    }

    /// Raises a request for `trigger` at `t_s`, the vehicle at `pose` and
    /// `progress_m`, holding in `mode`; its id. A request still being
    /// worked on is closed first (a new cause replaces it).
    pub fn raise(&mut self, t_s: f64, trigger: Trigger, pose: Pose2, progress_m: f64, mode: Mode) -> u64 {
        if self.active.is_some() {
            self.close(t_s, Closing::Superseded);
        }
        let id = self.next_id;
        self.next_id += 1;
        if self.records.len() == RECORDS {
            self.records.remove(0);
        }
        self.records.push(AssistanceRecord {
            id,
            reason: trigger.reason,
            detail: trigger.detail.clone(),
            raised_t_s: t_s,
            progress_m,
            standstill_t_s: self.standing_since,
            accepted_t_s: None,
            accepted_by: String::new(),
            first_command_t_s: None,
            closed_t_s: None,
            closing: None,
            moving_again_t_s: None,
        });
        self.active = Some(Active {
            id,
            raised_t_s: t_s,
            progress_m,
            accepted_by: String::new(),
            trigger,
            pose,
            mode,
            status: AssistanceStatus::Open,
            status_t_s: t_s,
            dirty: true,
            last_sent_t_s: f64::NEG_INFINITY,
        });
        id
    }

    /// The request waiting for a tower, if any: (id, reason).
    pub fn open(&self) -> Option<(u64, Reason)> {
        self.active
            .as_ref()
            .filter(|a| a.status == AssistanceStatus::Open)
            .map(|a| (a.id, a.trigger.reason))
    }

    /// The request being worked on (open or accepted): (id, reason).
    pub fn active(&self) -> Option<(u64, Reason)> {
        self.active.as_ref().map(|a| (a.id, a.trigger.reason))
    }

    fn record(&mut self) -> Option<&mut AssistanceRecord> {
        self.active.as_ref()?;
        self.records.last_mut()
    }

    /// Tower `tower` took control at `t_s` while a request was open.
    pub fn accept(&mut self, t_s: f64, tower: &str) {
        let Some(a) = self.active.as_mut().filter(|a| a.status == AssistanceStatus::Open) else {
            return;
        };
        a.status = AssistanceStatus::Accepted;
        a.accepted_by = tower.to_owned();
        a.status_t_s = t_s;
        a.dirty = true;
        if let Some(r) = self.record() {
            r.accepted_t_s = Some(t_s);
            r.accepted_by = tower.to_owned();
        }
    }

    /// The vehicle now holds in `mode` (a soft request whose hold became a
    /// SafeStop, say): the next message says so.
    pub fn holding_in(&mut self, mode: Mode) {
        if let Some(a) = self.active.as_mut().filter(|a| a.mode != mode) {
            a.mode = mode;
            a.dirty = true;
        }
    }

    /// A remote command was applied at `t_s`.
    pub fn command_applied(&mut self, t_s: f64) {
        if let Some(r) = self.record().filter(|r| r.accepted_t_s.is_some()) {
            r.first_command_t_s.get_or_insert(t_s);
        }
    }

    /// Ends the request being worked on at `t_s`.
    pub fn close(&mut self, t_s: f64, how: Closing) {
        let Some(mut a) = self.active.take() else {
            return;
        };
        a.status = match how {
            Closing::Cancelled => AssistanceStatus::Cancelled,
            _ => AssistanceStatus::Closed,
        };
        a.status_t_s = t_s;
        a.dirty = true;
        if let Some(r) = self.records.last_mut() {
            r.closed_t_s = Some(t_s);
            r.closing = Some(how);
        }
        self.farewell = Some(a);
    }

    /// The car is `standing` at `t_s` (a request raised now says since when).
    pub fn standing(&mut self, t_s: f64, standing: bool) {
        match standing {
            true => {
                self.standing_since.get_or_insert(t_s);
            }
            false => self.standing_since = None,
        }
    }

    /// Autonomy at `speed_mps` at `t_s`: marks when it moves again after a
    /// hand-back.
    pub fn autonomy_speed(&mut self, t_s: f64, speed_mps: f64) {
        let moving = self.monitor.params().moving_speed_mps;
        if let Some(r) = self.records.last_mut() {
            if r.closing == Some(Closing::HandedBack) && r.moving_again_t_s.is_none() && speed_mps > moving {
                r.moving_again_t_s = Some(t_s);
            }
        }
    }

    /// Every request so far (the newest 256).
    pub fn records(&self) -> &[AssistanceRecord] {
        &self.records
    }

    /// The message to send at `t_s` (stamped `stamp_ns`, from `vid`): a
    /// change not sent yet, or an open request whose repeat is due.
    pub fn message(&mut self, t_s: f64, stamp_ns: u64, vid: &str) -> Option<AssistanceRequest> {
        let repeat_s = self.monitor.params().repeat_s;
        let a = match (self.farewell.take(), self.active.as_mut()) {
            (Some(f), _) => f,
            (None, Some(a)) if a.dirty || (a.status == AssistanceStatus::Open && t_s - a.last_sent_t_s >= repeat_s) => {
                a.dirty = false;
                a.last_sent_t_s = t_s;
                a.clone()
            }
            _ => return None,
        };
        let (from, to) = a.trigger.stretch.unwrap_or((a.progress_m, a.progress_m));
        Some(AssistanceRequest {
            header: Some(header(vid, stamp_ns)),
            request_id: a.id,
            reason: a.trigger.reason.wire() as i32,
            detail: a.trigger.detail,
            t_s: a.raised_t_s,
            route_progress_m: a.progress_m,
            pose: Some(Pose2D {
                x_m: a.pose.p.x,
                y_m: a.pose.p.y,
                yaw_rad: a.pose.yaw,
            }),
            blocking_object_ids: a.trigger.blocking,
            blocked_from_s_m: from,
            blocked_to_s_m: to,
            status: a.status as i32,
            accepted_by: a.accepted_by,
            mode: a.mode as i32,
            status_t_s: a.status_t_s,
        })
    }
}
