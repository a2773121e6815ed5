//! The vehicle interface: how the vehicle core reaches a vehicle's
//! actuators and learns how it moved, whatever sits behind it.
//!
//! Three implementations:
//! - the simulated ego actuated directly (the agent's `DirectActuation`);
//! - [`SimDbwLink`](crate::sim_link::SimDbwLink): the simulated ego behind
//!   the simulated drive-by-wire chain (driver → CAN → ECU emulator);
//! - [`CanVehicle`](crate::can_vehicle::CanVehicle): a car on a CAN bus,
//!   whose motion comes back in the Movebox status frames.
use crate::driver::{DbwCommand, MoveboxDriver};
use tandem_types::EgoState;
pub use tandem_types::VehicleMotion;

/// A vehicle the core can drive.
pub trait VehicleInterface: Send + std::fmt::Debug {
    /// One control cycle at `now_s`, `dt_s` after the last one: commands
    /// `cmd` and reports how the vehicle moves. `ego` is the core's current
    /// ego state (what a simulated vehicle starts this cycle from).
    fn cycle(&mut self, now_s: f64, dt_s: f64, cmd: &DbwCommand, ego: &EgoState) -> VehicleMotion;

    /// The drive-by-wire driver, if the vehicle is behind one (its health
    /// decides `Manual` and faults).
    fn driver(&self) -> Option<&MoveboxDriver>;

    /// The drive-by-wire driver, mutable (health is counted as it is read).
    fn driver_mut(&mut self) -> Option<&mut MoveboxDriver>;

    /// Integrity and protocol counters, `(name, count)`, for diagnostics.
    fn counters(&self) -> Vec<(String, u64)>;

    /// Short name for logs and status (`sim`, `sim-dbw`, `can:<bus>`).
    fn name(&self) -> String;

    /// The simulated chain, when this is one (frame injection, traffic mirror).
    fn as_sim_link(&mut self) -> Option<&mut crate::sim_link::SimDbwLink> {
        None
    }

    /// The simulated chain, when this is one.
    fn as_sim_link_ref(&self) -> Option<&crate::sim_link::SimDbwLink> {
        None
    }
}

/// Counters of a serialisable counter struct, prefixed, for
/// [`VehicleInterface::counters`].
pub fn counters_of<T: serde::Serialize>(prefix: &str, c: &T) -> Vec<(String, u64)> {
    let mut v = Vec::new();
    if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(c) {
        for (k, x) in m {
            if let Some(n) = x.as_u64() {
                v.push((format!("{prefix}.{k}"), n));
            }
        }
    }
    v
}
