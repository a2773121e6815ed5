//! The Tandem vehicle agent.
//!
//! Pure, deterministic algorithms stepped with explicit time:
//! - [`sim`]: the embedded simulated world (map, ego dynamics, pedestrians,
//!   cyclists, obstacles, sensors, collision checking).
//! - [`planning`]: T-MPC++ (guidance, parallel chance-constrained MPCs on
//!   clarabel, decision) and its baselines (LMPCC, T-MPC, Autoware-like).
//! - [`control`]: path tracking (pure pursuit + speed PI) and the tracker of
//!   planned trajectories.
//! - [`autonomy`]: predictions, plan requests at the planner's rate, tracking in between.
//! - [`plan_loop`]: the one plan/track loop, the planner inline or on its thread.
//! - [`inputs`]: what the autonomy is fed (the simulator's ground truth, labelled as an
//!   oracle, or the simulated detector's boxes).
//! - [`teleop`]: control grant, command validation, staged deadman.
//! - [`dbw`]: drive-by-wire over CAN (Movebox DBC, codec, bus backends, driver).
//! - [`modes`]: operating modes.
//! - [`assist`]: when the autonomy needs a human, and the request it keeps open.
//! - [`core`]: all of the above combined into one steppable core over a
//!   vehicle interface and a sensor source.
//! - [`headless`]: the world driven by the path tracker in simulated time.
//! - [`media`]: camera video and cabin audio to the towers over WebRTC.
//!
//! Wiring: [`agent`] connects the core to Zenoh and the clock; [`world`]
//! loads the scenario and its map; [`simulate`] runs scenarios headless;
//! [`experiment`] runs the planner comparison of the paper's Table I;
//! [`can_tools`] are the `vehicle can` bench tools; [`ecu_process`] is
//! `vehicle ecu-emulator`, the box and the car behind a CAN bus; [`config`] reads `config/vehicle.toml`.
pub mod agent;
pub mod assist;
pub mod autonomy;
pub mod can_tools;
pub mod config;
pub use tandem_control as control;
pub mod core;
pub mod ecu_process;
pub use tandem_dbw as dbw;
pub mod experiment;
pub mod headless;
pub mod inputs;
pub mod localize;
pub mod map_build;
pub use tandem_vehicle_media as media;
pub mod modes;
pub mod perceive;
pub mod perceiver;
pub mod perception_thread;
pub mod plan_loop;
pub use tandem_planning as planning;
pub use tandem_sim as sim;
pub mod simulate;
pub mod teleop;
pub mod world;
