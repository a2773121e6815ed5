//! A car on a CAN bus (`[vehicle] backend = "can"`): the agent's Movebox
//! driver on the configured bus (UDP multicast here, SocketCAN on a car),
//! with the ego's motion taken from the box's status frames.
//!
//! Inputs: status frames (`MB_STATUS`, `MB_STEER_STATUS`, `MB_WHEEL_SPEEDS`,
//! `MB_MOTION_STATUS`) received since the last cycle. Outputs: the cycle's
//! command frames, and the measured ego motion:
//! - speed: the mean of the rear wheel speeds (the rear axle's speed);
//! - road-wheel angle and yaw rate: as the box measures them;
//! - acceleration: the box's longitudinal acceleration;
//! - pose: dead-reckoned from the start pose with the speed and the yaw rate
//!   (midpoint rule). It drifts with wheel-speed scale errors and yaw-rate
//!   bias; the localization issue replaces it with NDT + EKF.
//!
//! Limits: before the first status the ego stands where it started; when the
//! status stream stops, the last measurement stands (pose frozen, speed as
//! last reported, so it never reads as a standstill) and the driver's status
//! time-out turns the silence into a SafeStop. A bus error is counted, never
//! fatal.
use crate::bus::{drain, CanBus};
use crate::driver::{BoxStatus, DbwCommand, Health, MoveboxDriver};
use crate::interface::{counters_of, VehicleInterface, VehicleMotion};
use tandem_common::geometry::Pose2;
use tandem_types::EgoState;

/// Bus-level counters.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct BusCounters {
    /// Frames received from the bus.
    pub frames_received: u64,
    /// Frames sent to the bus.
    pub frames_sent: u64,
    /// Receive or send errors (malformed datagrams, socket errors).
    pub bus_errors: u64,
}

/// The car behind the bus.
pub struct CanVehicle {
    driver: MoveboxDriver,
    bus: Box<dyn CanBus>,
    ego: EgoState,
    counters: BusCounters,
}

impl std::fmt::Debug for CanVehicle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanVehicle")
            .field("bus", &self.bus.name())
            .field("ego", &self.ego)
            .field("counters", &self.counters)
            .finish()
    }
}

impl CanVehicle {
    /// The car on `bus`, spoken to by `driver`, standing at `start`.
    pub fn new(driver: MoveboxDriver, bus: Box<dyn CanBus>, start: Pose2) -> Self {
        Self {
            driver,
            bus,
            ego: EgoState {
                pose: start,
                ..Default::default()
            },
            counters: BusCounters::default(),
        }
    }

    /// The measured ego motion after the last cycle.
    pub fn ego(&self) -> &EgoState {
        &self.ego
    }

    /// Bus counters.
    pub fn bus_counters(&self) -> &BusCounters {
        &self.counters
    }
}

/// The ego motion `dt_s` after `prev`, from the box's status `s`.
pub fn dead_reckon(prev: &EgoState, s: &BoxStatus, dt_s: f64) -> EgoState {
    let [_, _, rl, rr] = s.wheel_speeds_mps;
    let v = 0.5 * (rl + rr);
    let r = s.yaw_rate_radps;
    // Midpoint rule on the average speed and heading over the step.
    let v_mid = 0.5 * (prev.speed_mps + v);
    let yaw_mid = prev.pose.yaw + 0.5 * r * dt_s;
    let mut pose = prev.pose;
    pose.p.x += v_mid * dt_s * yaw_mid.cos();
    pose.p.y += v_mid * dt_s * yaw_mid.sin();
    pose.yaw = tandem_common::geometry::wrap_angle(prev.pose.yaw + r * dt_s);
    EgoState {
        pose,
        speed_mps: v,
        lateral_speed_mps: 0.0,
        yaw_rate_radps: r,
        accel_mps2: s.long_accel_mps2,
        lateral_accel_mps2: v * r,
        steering_rad: s.steer_angle_rad,
    }
}

impl VehicleInterface for CanVehicle {
    fn cycle(&mut self, now_s: f64, dt_s: f64, cmd: &DbwCommand, _ego: &EgoState) -> VehicleMotion {
        // A malformed datagram is dropped; a dead socket shows as the
        // status time-out.
        let driver = &mut self.driver;
        let d = drain(self.bus.as_mut(), |f| driver.on_frame(now_s, f));
        self.counters.frames_received += d.frames;
        self.counters.bus_errors += d.errors;
        // Motion is known only while the status is fresh; a silent box
        // leaves the last measurement standing (not a standstill: the driver's
        // time-out stops the vehicle instead).
        if !matches!(self.driver.health(now_s), Health::Starting | Health::StatusTimeout) {
            self.ego = dead_reckon(&self.ego, self.driver.status(), dt_s);
        }
        for f in self.driver.frames(now_s, cmd) {
            match self.bus.send(&f) {
                Ok(()) => self.counters.frames_sent += 1,
                Err(_) => self.counters.bus_errors += 1,
            }
        }
        VehicleMotion::Measured(self.ego)
    }

    fn driver(&self) -> Option<&MoveboxDriver> {
        Some(&self.driver)
    }

    fn driver_mut(&mut self) -> Option<&mut MoveboxDriver> {
        Some(&mut self.driver)
    }

    fn counters(&self) -> Vec<(String, u64)> {
        let mut v = counters_of("driver", self.driver.counters());
        v.extend(counters_of("bus", &self.counters));
        v
    }

    fn name(&self) -> String {
        format!("can:{}", self.bus.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_common::geometry::Vec2;

    #[test]
    fn dead_reckoning_follows_the_status() {
        let straight = BoxStatus {
            wheel_speeds_mps: [2.0; 4],
            ..Default::default()
        };
        let mut e = EgoState::default();
        for _ in 0..100 {
            e = dead_reckon(&e, &straight, 0.01);
        }
        // Accelerating from rest to 2 m/s in the first step: 0.01 s at 1 m/s
        // average, then 0.99 s at 2 m/s.
        assert!((e.pose.p.x - 1.99).abs() < 1e-9, "{:?}", e.pose);
        assert_eq!(e.speed_mps, 2.0);
        // A quarter circle at yaw rate v/R with R = 5 m ends near (5, 5).
        let turn = BoxStatus {
            wheel_speeds_mps: [2.0; 4],
            yaw_rate_radps: 0.4,
            ..Default::default()
        };
        let mut e = EgoState {
            speed_mps: 2.0,
            ..Default::default()
        };
        let steps = (std::f64::consts::FRAC_PI_2 / 0.4 / 0.001).round() as usize;
        for _ in 0..steps {
            e = dead_reckon(&e, &turn, 0.001);
        }
        assert!(e.pose.p.dist(Vec2::new(5.0, 5.0)) < 0.01, "{:?}", e.pose);
        assert!((e.pose.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-3);
    }
}
