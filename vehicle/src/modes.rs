//! Vehicle operating modes and the log of their changes.
//!
//! `Autonomous` → (`AssistanceRequested`) → `Remote` → `Autonomous`, plus
//! `SafeStop` (brake to standstill in lane and hold) and `Manual` (the
//! safety driver took over; beats everything). Only the vehicle changes mode.
use tandem_common::msg::{Mode, ModeChange};

/// Largest number of mode changes kept.
const LOG_CAPACITY: usize = 256;

/// Current mode and its history.
#[derive(Debug, Clone)]
pub struct ModeMachine {
    mode: Mode,
    log: Vec<ModeChange>,
}

impl Default for ModeMachine {
    fn default() -> Self {
        Self {
            mode: Mode::Autonomous,
            log: Vec::new(),
        }
    }
}

impl ModeMachine {
    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Changes mode at `t_s` for `reason`. Returns false (and changes nothing)
    /// when already in `to`, or when `Manual` would be left by anything but
    /// the safety driver releasing it.
    pub fn set(&mut self, t_s: f64, to: Mode, reason: &str) -> bool {
        if to == self.mode || (self.mode == Mode::Manual && reason != "driver released") {
            return false;
        }
        if self.log.len() == LOG_CAPACITY {
            self.log.remove(0);
        }
        self.log.push(ModeChange {
            t_s,
            from: self.mode as i32,
            to: to as i32,
            reason: reason.to_owned(),
        });
        self.mode = to;
        true
    }

    /// Mode changes so far (the newest 256).
    pub fn log(&self) -> &[ModeChange] {
        &self.log
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logs_changes_and_manual_beats_everything() {
        let mut m = ModeMachine::default();
        assert!(m.set(1.0, Mode::Remote, "granted"));
        assert!(!m.set(1.5, Mode::Remote, "granted"));
        assert!(m.set(2.0, Mode::Manual, "driver override"));
        assert!(!m.set(3.0, Mode::Remote, "granted"));
        assert_eq!(m.mode(), Mode::Manual);
        assert!(m.set(4.0, Mode::Autonomous, "driver released"));
        assert_eq!(m.log().len(), 3);
        assert_eq!(m.log()[0].to, Mode::Remote as i32);
    }
}
