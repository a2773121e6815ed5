//! Drive-by-wire over CAN: the Movebox protocol (`config/dbc/movebox.dbc`),
//! a DBC-driven codec, the CAN bus behind a trait, the driver, and the
//! simulated chain to the ECU emulator.
//!
//! - [`dbc`]: DBC loading and signal encoding/decoding (Intel and Motorola).
//! - [`movebox`]: the protocol's names, enums and fault flags.
//! - [`driver`]: the agent's driver: cyclic commands, status checks, health.
//! - [`bus`]: the [`CanBus`](bus::CanBus) trait and its in-process, UDP and
//!   SocketCAN backends.
//! - [`ecu`]: the box side, an emulator of the Movebox ECU (lives with its
//!   protocol, so the simulator needs no drive-by-wire code).
//! - [`sim_link`]: driver → in-process bus → ECU emulator, per control cycle.
//! - [`interface`]: the [`VehicleInterface`](interface::VehicleInterface) the
//!   vehicle core drives; [`can_vehicle`]: a car on a CAN bus behind it.
pub mod bus;
pub mod can_vehicle;
pub mod dbc;
pub mod driver;
pub mod ecu;
pub mod frame;
pub mod interface;
pub mod movebox;
pub mod sim_link;

pub use frame::{CanFrame, FrameError};
