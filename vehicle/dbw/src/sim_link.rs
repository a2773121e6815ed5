//! The simulated drive-by-wire chain: driver → in-process CAN bus → ECU
//! emulator → simulated actuators, and status frames back, all inside one
//! control cycle. A third node on the bus sees every frame, so the agent can
//! mirror the traffic onto an external bus (UDP, SocketCAN) for `vehicle
//! can dump`, and frames from that bus (fault injection, the emulated
//! safety driver) reach both ends as if they were on the same wire.
use super::bus::{CanBus, InProcessBus, InProcessHub};
use super::dbc::Database;
use super::driver::{DbwCommand, DriverParams, MoveboxDriver};
use super::ecu::{EcuEmulator, EcuParams};
use super::interface::{counters_of, VehicleInterface, VehicleMotion};
use super::CanFrame;
use std::sync::Arc;
use tandem_types::{ActuatorCommand, EgoState};

/// The chain.
#[derive(Debug)]
pub struct SimDbwLink {
    /// The agent's driver.
    pub driver: MoveboxDriver,
    /// The simulated box.
    pub ecu: EcuEmulator,
    driver_node: InProcessBus,
    ecu_node: InProcessBus,
    mirror: InProcessBus,
    track_m: f64,
    wheelbase_m: f64,
    injected: Vec<CanFrame>,
}

impl SimDbwLink {
    /// A chain speaking `db`, for a vehicle with `track_m` and `wheelbase_m`.
    pub fn new(db: Arc<Database>, driver: DriverParams, ecu: EcuParams, track_m: f64, wheelbase_m: f64) -> Self {
        let hub = InProcessHub::new();
        Self {
            driver: MoveboxDriver::new(db.clone(), driver),
            ecu: EcuEmulator::new(db, ecu),
            driver_node: hub.node("driver"),
            ecu_node: hub.node("ecu"),
            mirror: hub.node("mirror"),
            track_m,
            wheelbase_m,
            injected: Vec::new(),
        }
    }

    /// Queues a frame from an external bus for both ends (delivered at the
    /// next cycle).
    pub fn inject(&mut self, f: CanFrame) {
        self.injected.push(f);
    }

    /// One control cycle at `now_s` with the vehicle in state `ego`: the
    /// box reports the current state (its status stream is continuous, so a
    /// decision always sees a status at most one cycle old, however late the
    /// cycle runs), the driver's command frames reach the box, and the box
    /// returns the actuator targets.
    pub fn cycle(&mut self, now_s: f64, cmd: &DbwCommand, ego: &EgoState) -> ActuatorCommand {
        for f in std::mem::take(&mut self.injected) {
            self.driver.on_frame(now_s, &f);
            self.ecu.on_frame(now_s, &f);
        }
        let w = ego.wheel_speeds(self.track_m, self.wheelbase_m);
        for f in self.ecu.status_frames(ego, w) {
            // The in-process bus cannot fail.
            let _ = self.ecu_node.send(&f);
        }
        while let Ok(Some(f)) = self.driver_node.try_recv() {
            self.driver.on_frame(now_s, &f);
        }
        for f in self.driver.frames(now_s, cmd) {
            let _ = self.driver_node.send(&f);
        }
        while let Ok(Some(f)) = self.ecu_node.try_recv() {
            self.ecu.on_frame(now_s, &f);
        }
        self.ecu.actuators(now_s, ego)
    }

    /// Every frame put on the bus since the last call, in order.
    pub fn drain_traffic(&mut self) -> Vec<CanFrame> {
        let mut v = Vec::new();
        while let Ok(Some(f)) = self.mirror.try_recv() {
            v.push(f);
        }
        v
    }
}

impl VehicleInterface for SimDbwLink {
    fn cycle(&mut self, now_s: f64, _dt_s: f64, cmd: &DbwCommand, ego: &EgoState) -> VehicleMotion {
        VehicleMotion::Actuate(SimDbwLink::cycle(self, now_s, cmd, ego))
    }

    fn driver(&self) -> Option<&MoveboxDriver> {
        Some(&self.driver)
    }

    fn driver_mut(&mut self) -> Option<&mut MoveboxDriver> {
        Some(&mut self.driver)
    }

    fn counters(&self) -> Vec<(String, u64)> {
        let mut v = counters_of("driver", self.driver.counters());
        v.extend(counters_of("ecu", self.ecu.counters()));
        v
    }

    fn name(&self) -> String {
        "sim-dbw".into()
    }

    fn as_sim_link(&mut self) -> Option<&mut SimDbwLink> {
        Some(self)
    }

    fn as_sim_link_ref(&self) -> Option<&SimDbwLink> {
        Some(self)
    }
}
