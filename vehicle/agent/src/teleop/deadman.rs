//! Staged deadman on the age of the freshest applied remote command: the
//! time since its *sender* stamped it (converted to the vehicle's clock with
//! the estimated clock offset), not since it arrived. A command that spent
//! 240 ms on the link is 240 ms old when it is applied.
//!
//! - `Ok` while the freshest command is younger than `degrade_after_ms`.
//! - `Degraded` after that: no acceleration, steering held.
//! - `Expired` at `deadman_ms`: the vehicle enters SafeStop.

/// Deadman timing.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DeadmanParams {
    /// Command gap after which acceleration stops and steering is held, ms.
    pub degrade_after_ms: u32,
    /// Command gap after which the vehicle performs a SafeStop, ms.
    pub deadman_ms: u32,
}

/// Deadman stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Not armed (not in remote driving).
    Idle,
    /// Commands are fresh.
    Ok,
    /// Gap above the degrade time.
    Degraded,
    /// Gap above the deadman time.
    Expired,
}

/// Deadman timer. Armed when a grant is given, fed by every applied command
/// with the vehicle time at which its sender stamped it.
#[derive(Debug, Clone)]
pub struct Deadman {
    params: DeadmanParams,
    last_s: Option<f64>,
}

impl Deadman {
    /// New, unarmed deadman.
    pub fn new(params: DeadmanParams) -> Self {
        Self { params, last_s: None }
    }

    /// Parameters.
    pub fn params(&self) -> &DeadmanParams {
        &self.params
    }

    /// Arms (or re-arms) at `now_s`, as if a command had just arrived.
    pub fn arm(&mut self, now_s: f64) {
        self.last_s = Some(now_s);
    }

    /// Disarms (leaving remote driving).
    pub fn disarm(&mut self) {
        self.last_s = None;
    }

    /// A command sent at vehicle time `sent_s` was applied. An older one
    /// (overtaken on the link) does not make the deadman younger.
    pub fn feed(&mut self, sent_s: f64) {
        self.last_s = Some(self.last_s.map_or(sent_s, |l| l.max(sent_s)));
    }

    /// Send time of the freshest applied command (or arming).
    pub fn last_feed_s(&self) -> Option<f64> {
        self.last_s
    }

    /// Stage at `now_s`.
    pub fn stage(&self, now_s: f64) -> Stage {
        let Some(last) = self.last_s else {
            return Stage::Idle;
        };
        // Microsecond resolution, so 1.150 - 1.000 counts as 150 ms.
        let gap_ms = ((now_s - last) * 1e6).round() / 1e3;
        if gap_ms >= self.params.deadman_ms as f64 {
            Stage::Expired
        } else if gap_ms >= self.params.degrade_after_ms as f64 {
            Stage::Degraded
        } else {
            Stage::Ok
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_follow_the_gap() {
        let mut d = Deadman::new(DeadmanParams {
            degrade_after_ms: 150,
            deadman_ms: 500,
        });
        assert_eq!(d.stage(0.0), Stage::Idle);
        d.arm(1.0);
        assert_eq!(d.stage(1.0), Stage::Ok);
        assert_eq!(d.stage(1.149), Stage::Ok);
        assert_eq!(d.stage(1.150), Stage::Degraded);
        assert_eq!(d.stage(1.499), Stage::Degraded);
        assert_eq!(d.stage(1.500), Stage::Expired);
        d.feed(1.6);
        assert_eq!(d.stage(1.7), Stage::Ok);
        d.feed(1.2);
        assert_eq!(d.last_feed_s(), Some(1.6), "an overtaken command is not fresher");
        d.disarm();
        assert_eq!(d.stage(9.0), Stage::Idle);
    }
}
