//! The Movebox protocol's vocabulary on top of `config/dbc/movebox.dbc`:
//! message names, enum values and the status a driver reads back. The bit
//! layout lives only in the DBC.

/// Steering command, 100 Hz, driver → box.
pub const STEER_CMD: &str = "MB_STEER_CMD";
/// Longitudinal command, 100 Hz, driver → box.
pub const LONG_CMD: &str = "MB_LONG_CMD";
/// Body command (hazards, horn), 10 Hz, driver → box.
pub const BODY_CMD: &str = "MB_BODY_CMD";
/// Control mode, gear, enables and faults, 100 Hz, box → driver.
pub const STATUS: &str = "MB_STATUS";
/// Measured steering angle and rate, 100 Hz, box → driver.
pub const STEER_STATUS: &str = "MB_STEER_STATUS";
/// Wheel speeds, 100 Hz, box → driver.
pub const WHEEL_SPEEDS: &str = "MB_WHEEL_SPEEDS";
/// Accelerations and yaw rate, 100 Hz, box → driver.
pub const MOTION_STATUS: &str = "MB_MOTION_STATUS";
/// Simulation only: the emulated safety driver's hands and feet, test → ECU emulator.
pub const SIM_DRIVER_INPUT: &str = "SIM_DRIVER_INPUT";

/// `CONTROL_MODE` of `MB_STATUS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub enum ControlMode {
    /// The human drives; the box passes nothing on.
    #[default]
    Manual,
    /// The box applies the driver's commands.
    Autonomous,
    /// The human took over (wheel torque, pedal): beats every command.
    DriverOverride,
    /// The box dropped to its safe state after a fault.
    SafeState,
}

impl ControlMode {
    /// From the DBC value.
    pub fn from_raw(v: f64) -> Option<Self> {
        match v as i64 {
            0 => Some(Self::Manual),
            1 => Some(Self::Autonomous),
            2 => Some(Self::DriverOverride),
            3 => Some(Self::SafeState),
            _ => None,
        }
    }

    /// The DBC value.
    pub fn raw(self) -> f64 {
        match self {
            Self::Manual => 0.0,
            Self::Autonomous => 1.0,
            Self::DriverOverride => 2.0,
            Self::SafeState => 3.0,
        }
    }
}

/// `GEAR_REQUEST` / `GEAR` values.
pub mod gear {
    /// No request.
    pub const NONE: f64 = 0.0;
    /// Park.
    pub const PARK: f64 = 1.0;
    /// Reverse.
    pub const REVERSE: f64 = 2.0;
    /// Neutral.
    pub const NEUTRAL: f64 = 3.0;
    /// Drive.
    pub const DRIVE: f64 = 4.0;
}

/// The fault flags of `MB_STATUS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct Faults {
    /// A command's alive counter did not advance by one.
    pub counter: bool,
    /// A command's checksum did not match.
    pub checksum: bool,
    /// A command stream stopped.
    pub timeout: bool,
    /// A command value was outside the box's limits.
    pub range: bool,
    /// An actuator failed.
    pub actuator: bool,
}

impl Faults {
    /// Whether any flag is set.
    pub fn any(&self) -> bool {
        self.counter || self.checksum || self.timeout || self.range || self.actuator
    }

    /// Names of the set flags, for logs and reasons.
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        for (on, n) in [
            (self.counter, "counter"),
            (self.checksum, "checksum"),
            (self.timeout, "timeout"),
            (self.range, "range"),
            (self.actuator, "actuator"),
        ] {
            if on {
                v.push(n);
            }
        }
        v
    }

    /// Signal values for `MB_STATUS`.
    pub fn signals(&self) -> [(&'static str, f64); 5] {
        let b = |x: bool| if x { 1.0 } else { 0.0 };
        [
            ("FAULT_COUNTER", b(self.counter)),
            ("FAULT_CHECKSUM", b(self.checksum)),
            ("FAULT_TIMEOUT", b(self.timeout)),
            ("FAULT_RANGE", b(self.range)),
            ("FAULT_ACTUATOR", b(self.actuator)),
        ]
    }
}

/// Whether an alive counter moved from `prev` to `next` by exactly one (mod 16).
pub fn counter_advanced(prev: u8, next: u8) -> bool {
    (prev.wrapping_add(1) & 0x0F) == (next & 0x0F)
}
