//! Validation of remote drive commands. A command is applied only when every
//! check passes; otherwise it is rejected with one [`RejectReason`], counted
//! by the caller.
//!
//! Checks, in order: a grant exists, the sender holds it, the token matches,
//! the vehicle is in Remote mode, the sequence number is strictly above the
//! last applied one, the tower's clock offset is known well enough to age
//! the command, the command is not older than the age limit (nor from the
//! future beyond the skew allowance), values are finite, within range, and
//! the gear is Drive or Neutral.
//!
//! The age is the caller's: receipt time minus the sender's stamp on the
//! vehicle's clock, through the estimated clock offset ([`super::clock`]).
use super::Grant;
use tandem_common::msg::{DriveCommand, Gear};

/// Accepted command ranges and ages.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CommandLimits {
    /// Largest |road-wheel angle|, radians.
    pub max_steering_rad: f64,
    /// Largest acceleration, m/s².
    pub max_accel_mps2: f64,
    /// Largest deceleration (positive), m/s².
    pub max_decel_mps2: f64,
    /// Oldest command applied (sender stamp to receipt, on the vehicle's
    /// clock through the estimated offset), ms.
    pub max_command_age_ms: u32,
    /// Largest tolerated stamp in the future (clock skew), ms.
    pub max_future_skew_ms: u32,
}

/// Why a command was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    /// No tower holds the grant.
    NoGrant,
    /// The sender is not the grant holder.
    NotGrantHolder,
    /// Token does not match the live grant.
    BadToken,
    /// The vehicle is not in Remote mode (SafeStop, Manual, Autonomous).
    NotRemoteMode,
    /// Sequence number not above the last applied one (duplicate or reordered).
    StaleSequence,
    /// The tower's clock offset is unknown or too uncertain to age the command.
    ClockUnsynchronised,
    /// Older than the age limit.
    TooOld,
    /// Stamped in the future beyond the skew allowance.
    FromFuture,
    /// NaN or infinite value.
    NonFinite,
    /// Steering or acceleration outside the limits.
    OutOfRange,
    /// Gear other than Drive or Neutral.
    BadGear,
}

impl RejectReason {
    /// Every reason, for exhaustive tests and zeroed counters.
    pub const ALL: [RejectReason; 11] = [
        RejectReason::NoGrant,
        RejectReason::NotGrantHolder,
        RejectReason::BadToken,
        RejectReason::NotRemoteMode,
        RejectReason::StaleSequence,
        RejectReason::ClockUnsynchronised,
        RejectReason::TooOld,
        RejectReason::FromFuture,
        RejectReason::NonFinite,
        RejectReason::OutOfRange,
        RejectReason::BadGear,
    ];

    /// Stable counter name.
    pub fn as_str(&self) -> &'static str {
        match self {
            RejectReason::NoGrant => "no_grant",
            RejectReason::NotGrantHolder => "not_grant_holder",
            RejectReason::BadToken => "bad_token",
            RejectReason::NotRemoteMode => "not_remote_mode",
            RejectReason::StaleSequence => "stale_sequence",
            RejectReason::ClockUnsynchronised => "clock_unsynchronised",
            RejectReason::TooOld => "too_old",
            RejectReason::FromFuture => "from_future",
            RejectReason::NonFinite => "non_finite",
            RejectReason::OutOfRange => "out_of_range",
            RejectReason::BadGear => "bad_gear",
        }
    }
}

/// A command that passed every check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidCommand {
    /// Sequence number.
    pub seq: u64,
    /// Road-wheel angle, radians.
    pub steering_rad: f64,
    /// Acceleration, m/s².
    pub accel_mps2: f64,
    /// Age at receipt, seconds (sender stamp to receipt on the vehicle's
    /// clock; may be slightly negative within the offset's uncertainty).
    pub age_s: f64,
}

/// Remembers the last applied sequence number of the current grant.
#[derive(Debug, Clone)]
pub struct CommandValidator {
    limits: CommandLimits,
    last_seq: Option<u64>,
}

impl CommandValidator {
    /// New validator.
    pub fn new(limits: CommandLimits) -> Self {
        Self { limits, last_seq: None }
    }

    /// Limits in force.
    pub fn limits(&self) -> &CommandLimits {
        &self.limits
    }

    /// Forgets the sequence (a new grant starts a new sequence).
    pub fn reset(&mut self) {
        self.last_seq = None;
    }

    /// Checks `cmd`, `age_s` old at receipt (`None`: the clock offset is
    /// unknown), against the live `grant`. On success the sequence number
    /// is remembered.
    pub fn validate(
        &mut self,
        grant: Option<&Grant>,
        remote_mode: bool,
        age_s: Option<f64>,
        cmd: &DriveCommand,
    ) -> Result<ValidCommand, RejectReason> {
        let grant = grant.ok_or(RejectReason::NoGrant)?;
        let header = cmd.header.as_ref().ok_or(RejectReason::NotGrantHolder)?;
        if header.source_id != grant.holder {
            return Err(RejectReason::NotGrantHolder);
        }
        if cmd.grant_token != grant.token {
            return Err(RejectReason::BadToken);
        }
        if !remote_mode {
            return Err(RejectReason::NotRemoteMode);
        }
        if self.last_seq.is_some_and(|last| cmd.seq <= last) {
            return Err(RejectReason::StaleSequence);
        }
        let age_s = age_s.ok_or(RejectReason::ClockUnsynchronised)?;
        // NaN (never produced, but external input) counts as too old.
        if age_s.is_nan() || age_s * 1e3 > self.limits.max_command_age_ms as f64 {
            return Err(RejectReason::TooOld);
        }
        if -age_s * 1e3 > self.limits.max_future_skew_ms as f64 {
            return Err(RejectReason::FromFuture);
        }
        if !(cmd.steering_rad.is_finite() && cmd.accel_mps2.is_finite()) {
            return Err(RejectReason::NonFinite);
        }
        if cmd.steering_rad.abs() > self.limits.max_steering_rad
            || cmd.accel_mps2 > self.limits.max_accel_mps2
            || cmd.accel_mps2 < -self.limits.max_decel_mps2
        {
            return Err(RejectReason::OutOfRange);
        }
        if cmd.gear != Gear::Drive as i32 && cmd.gear != Gear::Neutral as i32 {
            return Err(RejectReason::BadGear);
        }
        self.last_seq = Some(cmd.seq);
        Ok(ValidCommand {
            seq: cmd.seq,
            steering_rad: cmd.steering_rad,
            accel_mps2: if cmd.gear == Gear::Neutral as i32 {
                cmd.accel_mps2.min(0.0)
            } else {
                cmd.accel_mps2
            },
            age_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_common::codec::header;

    const NOW: u64 = 1_000_000_000_000;

    fn limits() -> CommandLimits {
        CommandLimits {
            max_steering_rad: 0.5,
            max_accel_mps2: 2.0,
            max_decel_mps2: 6.0,
            max_command_age_ms: 250,
            max_future_skew_ms: 50,
        }
    }
    fn grant() -> Grant {
        Grant {
            holder: "rct".into(),
            token: 42,
            expires_at_ms: 10_000,
        }
    }
    fn cmd(seq: u64) -> DriveCommand {
        DriveCommand {
            header: Some(header("rct", NOW - 1_000_000)),
            grant_token: 42,
            seq,
            steering_rad: 0.1,
            accel_mps2: 0.5,
            gear: Gear::Drive as i32,
            ..Default::default()
        }
    }

    /// The age of `c` received at `NOW` (clocks in step).
    fn age(c: &DriveCommand) -> Option<f64> {
        Some((NOW as f64 - c.header.as_ref().map_or(0, |h| h.stamp_ns) as f64) * 1e-9)
    }

    /// A fresh command's age.
    const AGE: Option<f64> = Some(0.001);

    fn check(c: DriveCommand) -> Result<ValidCommand, RejectReason> {
        CommandValidator::new(limits()).validate(Some(&grant()), true, age(&c), &c)
    }

    #[test]
    fn valid_command_passes() {
        let v = check(cmd(1)).unwrap();
        assert_eq!(v.seq, 1);
        assert!((v.age_s - 0.001).abs() < 1e-9);
    }

    #[test]
    fn every_rejection_reason() {
        let mut v = CommandValidator::new(limits());
        assert_eq!(v.validate(None, true, AGE, &cmd(1)), Err(RejectReason::NoGrant));

        let mut c = cmd(1);
        c.header.as_mut().unwrap().source_id = "intruder".into();
        assert_eq!(check(c), Err(RejectReason::NotGrantHolder));

        let mut c = cmd(1);
        c.header = None;
        assert_eq!(check(c), Err(RejectReason::NotGrantHolder));

        let mut c = cmd(1);
        c.grant_token = 41;
        assert_eq!(check(c), Err(RejectReason::BadToken));

        assert_eq!(
            CommandValidator::new(limits()).validate(Some(&grant()), false, AGE, &cmd(1)),
            Err(RejectReason::NotRemoteMode)
        );

        let mut v = CommandValidator::new(limits());
        assert!(v.validate(Some(&grant()), true, AGE, &cmd(5)).is_ok());
        assert_eq!(
            v.validate(Some(&grant()), true, AGE, &cmd(5)),
            Err(RejectReason::StaleSequence)
        );
        assert_eq!(
            v.validate(Some(&grant()), true, AGE, &cmd(4)),
            Err(RejectReason::StaleSequence)
        );
        assert!(v.validate(Some(&grant()), true, AGE, &cmd(6)).is_ok());

        assert_eq!(
            CommandValidator::new(limits()).validate(Some(&grant()), true, None, &cmd(1)),
            Err(RejectReason::ClockUnsynchronised)
        );

        let mut c = cmd(1);
        c.header.as_mut().unwrap().stamp_ns = NOW - 251_000_000;
        assert_eq!(check(c), Err(RejectReason::TooOld));
        assert_eq!(
            CommandValidator::new(limits()).validate(Some(&grant()), true, Some(f64::NAN), &cmd(1)),
            Err(RejectReason::TooOld)
        );

        let mut c = cmd(1);
        c.header.as_mut().unwrap().stamp_ns = NOW + 51_000_000;
        assert_eq!(check(c), Err(RejectReason::FromFuture));

        for bad in [f64::NAN, f64::INFINITY] {
            let mut c = cmd(1);
            c.steering_rad = bad;
            assert_eq!(check(c), Err(RejectReason::NonFinite));
            let mut c = cmd(1);
            c.accel_mps2 = bad;
            assert_eq!(check(c), Err(RejectReason::NonFinite));
        }

        for (s, a) in [(0.51, 0.0), (-0.51, 0.0), (0.0, 2.01), (0.0, -6.01)] {
            let mut c = cmd(1);
            c.steering_rad = s;
            c.accel_mps2 = a;
            assert_eq!(check(c), Err(RejectReason::OutOfRange), "{s} {a}");
        }

        for g in [Gear::Unspecified, Gear::Park, Gear::Reverse] {
            let mut c = cmd(1);
            c.gear = g as i32;
            assert_eq!(check(c), Err(RejectReason::BadGear));
        }
        let mut c = cmd(1);
        c.gear = 99;
        assert_eq!(check(c), Err(RejectReason::BadGear));
    }

    #[test]
    fn rejected_command_does_not_advance_the_sequence() {
        let mut v = CommandValidator::new(limits());
        let mut bad = cmd(10);
        bad.steering_rad = 9.0;
        assert!(v.validate(Some(&grant()), true, AGE, &bad).is_err());
        assert!(v.validate(Some(&grant()), true, AGE, &cmd(2)).is_ok());
    }

    #[test]
    fn neutral_never_accelerates() {
        let mut c = cmd(1);
        c.gear = Gear::Neutral as i32;
        assert_eq!(check(c).unwrap().accel_mps2, 0.0);
    }
}
