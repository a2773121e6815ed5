//! Vehicle operating modes, the typed events that change them, the
//! transition table, and the log of changes.
//!
//! `Autonomous` → (`AssistanceRequested`: hold, ask a tower) → `Remote` →
//! `Autonomous`, plus
//! `SafeStop` (brake to standstill in lane and hold) and `Manual` (the
//! safety driver took over; beats everything). Only the vehicle changes mode.
//!
//! [`next`] is the whole table: which event may move which mode where. The
//! guards that decide whether an event may be raised at all (the token, the
//! standstill, the drive-by-wire health) live with the authority rules in
//! the core; the table in `ARCHITECTURE.md` is checked against this one by a
//! test.
use tandem_common::msg::{Mode, ModeChange};

/// Largest number of mode changes kept.
const LOG_CAPACITY: usize = 256;

/// Everything that can change the mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub enum Event {
    /// A tower was granted control.
    Granted,
    /// The holder released control to autonomy.
    ReleasedToAutonomy,
    /// The holder released control: stop and hold.
    ReleasedToHold,
    /// An authorised request to leave SafeStop for autonomy.
    AutonomyResumed,
    /// The freshest applied remote command is older than the deadman time.
    Deadman,
    /// The grant lapsed without a valid command.
    GrantExpired,
    /// The drive-by-wire box reports a fault or its safe state.
    DbwFault,
    /// The drive-by-wire status stream stopped.
    DbwStatusTimeout,
    /// The safety driver took over.
    DriverOverride,
    /// The safety driver let go.
    DriverReleased,
    /// The safety driver pressed engage on the drive-by-wire box.
    DriverEngaged,
    /// The plan being driven is older than the plan-age limit, or the
    /// planner or the perception thread stopped.
    PlanStale,
    /// The localizer has been lost (no usable NDT match) for longer than
    /// the limit: the estimate is dead reckoning.
    LocalizationLost,
    /// An assistance trigger fired (stuck, no feasible plan, uncertain
    /// localization or perception): hold and ask a tower for help.
    AssistanceNeeded,
    /// The cause of the open assistance request cleared by itself.
    AssistanceCleared,
}

impl Event {
    /// Every event, for exhaustive tests.
    pub const ALL: [Event; 15] = [
        Event::Granted,
        Event::ReleasedToAutonomy,
        Event::ReleasedToHold,
        Event::AutonomyResumed,
        Event::Deadman,
        Event::GrantExpired,
        Event::DbwFault,
        Event::DbwStatusTimeout,
        Event::DriverOverride,
        Event::DriverReleased,
        Event::DriverEngaged,
        Event::PlanStale,
        Event::LocalizationLost,
        Event::AssistanceNeeded,
        Event::AssistanceCleared,
    ];

    /// Stable name: the mode log's reason and the report's cause.
    pub fn as_str(self) -> &'static str {
        match self {
            Event::Granted => "granted",
            Event::ReleasedToAutonomy => "released to autonomy",
            Event::ReleasedToHold => "released",
            Event::AutonomyResumed => "autonomy resumed",
            Event::Deadman => "deadman",
            Event::GrantExpired => "grant expired",
            Event::DbwFault => "drive-by-wire fault",
            Event::DbwStatusTimeout => "drive-by-wire status timeout",
            Event::DriverOverride => "driver override",
            Event::DriverReleased => "driver released",
            Event::DriverEngaged => "driver engaged",
            Event::PlanStale => "plan stale",
            Event::LocalizationLost => "localization lost",
            Event::AssistanceNeeded => "assistance needed",
            Event::AssistanceCleared => "assistance cleared",
        }
    }
}

/// The modes of the table, in its column order.
pub const MODES: [Mode; 5] = [
    Mode::Autonomous,
    Mode::AssistanceRequested,
    Mode::Remote,
    Mode::SafeStop,
    Mode::Manual,
];

/// The mode `event` leads to from `mode`; `None` when it may not happen
/// there (the event is refused or ignored). `Some(mode)` itself means
/// allowed without a change (a re-grant in Remote).
pub fn next(mode: Mode, event: Event) -> Option<Mode> {
    use Event as E;
    use Mode as M;
    let driving = matches!(mode, M::Autonomous | M::AssistanceRequested | M::Remote);
    match (mode, event) {
        // The safety driver beats everything, and only the driver leaves Manual.
        (M::Manual, E::DriverReleased) => Some(M::SafeStop),
        (M::Manual, _) => None,
        (M::Unspecified, _) => None,
        (_, E::DriverOverride) => Some(M::Manual),
        (_, E::DriverReleased) => None,
        (_, E::Granted) => Some(M::Remote),
        (M::Remote | M::SafeStop, E::ReleasedToAutonomy) => Some(M::Autonomous),
        (M::Remote | M::SafeStop, E::ReleasedToHold) => Some(M::SafeStop),
        (M::SafeStop, E::AutonomyResumed | E::DriverEngaged) => Some(M::Autonomous),
        (M::Remote, E::Deadman | E::GrantExpired) => Some(M::SafeStop),
        (_, E::DbwFault | E::DbwStatusTimeout) if driving => Some(M::SafeStop),
        (M::Autonomous | M::AssistanceRequested, E::PlanStale | E::LocalizationLost) => Some(M::SafeStop),
        (M::Autonomous, E::AssistanceNeeded) => Some(M::AssistanceRequested),
        (M::AssistanceRequested, E::AssistanceCleared) => Some(M::Autonomous),
        _ => None,
    }
}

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

    /// Whether `event` may happen now (per [`next`]).
    pub fn allows(&self, event: Event) -> bool {
        next(self.mode, event).is_some()
    }

    /// Applies `event` at `t_s`; `detail` is appended to the logged reason.
    /// Returns the new mode when the mode changed.
    pub fn apply(&mut self, t_s: f64, event: Event, detail: Option<&str>) -> Option<Mode> {
        let to = next(self.mode, event).filter(|&to| to != self.mode)?;
        if self.log.len() == LOG_CAPACITY {
            self.log.remove(0);
        }
        self.log.push(ModeChange {
            t_s,
            from: self.mode as i32,
            to: to as i32,
            reason: match detail {
                Some(d) => format!("{}: {d}", event.as_str()),
                None => event.as_str().to_owned(),
            },
        });
        self.mode = to;
        Some(to)
    }

    /// Mode changes so far (the newest 256).
    pub fn log(&self) -> &[ModeChange] {
        &self.log
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_common::msg::mode_name;

    #[test]
    fn logs_changes_and_manual_beats_everything() {
        let mut m = ModeMachine::default();
        assert_eq!(m.apply(1.0, Event::Granted, None), Some(Mode::Remote));
        assert_eq!(m.apply(1.5, Event::Granted, None), None, "no change, not logged");
        assert_eq!(m.apply(2.0, Event::DriverOverride, None), Some(Mode::Manual));
        assert_eq!(m.apply(3.0, Event::Granted, None), None);
        assert_eq!(m.apply(3.0, Event::DbwStatusTimeout, None), None);
        assert_eq!(m.mode(), Mode::Manual);
        assert_eq!(m.apply(4.0, Event::DriverReleased, None), Some(Mode::SafeStop));
        assert_eq!(m.apply(5.0, Event::DbwFault, Some("checksum")), None, "already stopped");
        assert_eq!(m.log().len(), 3);
        assert_eq!(m.log()[0].to, Mode::Remote as i32);
        assert_eq!(m.log()[2].reason, "driver released");
    }

    /// The transition table of `ARCHITECTURE.md` ("Mode transitions"), one
    /// row per event, one column per mode; a cell is the resulting mode or
    /// `-` (refused or ignored).
    fn documented_table() -> Vec<(String, Vec<String>)> {
        let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../ARCHITECTURE.md")).unwrap();
        let start = doc.find("### Mode transitions").expect("ARCHITECTURE.md has the table");
        doc[start..]
            .lines()
            .skip_while(|l| !l.starts_with('|'))
            .take_while(|l| l.starts_with('|'))
            .skip(2)
            .map(|l| {
                let cells: Vec<String> = l.split('|').map(|c| c.trim().trim_matches('`').to_owned()).collect();
                (cells[1].clone(), cells[2..cells.len() - 1].to_vec())
            })
            .collect()
    }

    #[test]
    fn every_mode_event_pair_matches_the_documented_table() {
        let table = documented_table();
        assert_eq!(table.len(), Event::ALL.len(), "one row per event: {table:?}");
        for e in Event::ALL {
            let (_, cells) = table
                .iter()
                .find(|(name, _)| name == e.as_str())
                .unwrap_or_else(|| panic!("no row for {:?} ({})", e, e.as_str()));
            assert_eq!(cells.len(), MODES.len(), "{e:?}: one cell per mode");
            for (m, cell) in MODES.iter().zip(cells) {
                let want = next(*m, e).map(|to| mode_name(to as i32)).unwrap_or("-");
                assert_eq!(cell, want, "{} in {}", e.as_str(), mode_name(*m as i32));
            }
        }
    }

    #[test]
    fn manual_is_left_only_by_the_driver_and_safe_stop_only_with_authority() {
        for e in Event::ALL {
            let from_manual = next(Mode::Manual, e);
            assert_eq!(from_manual.is_some(), e == Event::DriverReleased, "{e:?}");
            let leaves_stop = next(Mode::SafeStop, e).is_some_and(|m| m != Mode::SafeStop);
            let authorised = matches!(
                e,
                Event::Granted
                    | Event::ReleasedToAutonomy
                    | Event::AutonomyResumed
                    | Event::DriverEngaged
                    | Event::DriverOverride
            );
            assert_eq!(leaves_stop, authorised, "{e:?}");
        }
    }
}
