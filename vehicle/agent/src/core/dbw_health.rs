use super::*;

impl<S: SensorSource> VehicleCore<S> {
    /// The drive-by-wire box can take commands (always, without one).
    pub(super) fn dbw_healthy(&mut self) -> bool {
        let t = self.t_s;
        self.vehicle.driver_mut().is_none_or(|d| d.health(t) == Health::Ok)
    }

    /// What the drive-by-wire box reports decides `Manual` and faults.
    pub(super) fn dbw_mode_logic(&mut self, now_s: f64) {
        let Some(driver) = self.vehicle.driver_mut() else {
            return;
        };
        let health = driver.health(now_s);
        let engage = driver.status().driver_engage;
        let mode = self.modes.mode();
        match health {
            Health::DriverOverride if mode != Mode::Manual => {
                self.grants.revoke();
                self.remote = None;
                self.raise(Event::DriverOverride, None, None);
            }
            Health::DriverOverride => {}
            // The safety driver let go: stopped until they engage again.
            _ if mode == Mode::Manual => self.raise(Event::DriverReleased, None, None),
            Health::Fault(why) if self.modes.allows(Event::DbwFault) && mode != Mode::SafeStop => {
                // The box cannot drive: nobody keeps a grant on it.
                let g = self.grants.revoke();
                self.raise(Event::DbwFault, Some(&why), g);
            }
            Health::StatusTimeout if mode != Mode::SafeStop => {
                let g = self.grants.revoke();
                self.raise(Event::DbwStatusTimeout, None, g);
            }
            Health::Ok if mode == Mode::SafeStop && engage && self.standstill() => {
                self.grants.revoke();
                self.raise(Event::DriverEngaged, None, None);
            }
            _ => {}
        }
    }

    pub(super) fn dbw_counters(&self) -> Vec<Counter> {
        let mut v: Vec<Counter> = self
            .vehicle
            .counters()
            .into_iter()
            .map(|(name, count)| Counter { name, count })
            .collect();
        let Some(driver) = self.vehicle.driver() else { return v };
        let st = driver.status();
        v.push(Counter {
            name: format!("box.mode.{:?}", st.control_mode).to_lowercase(),
            count: 1,
        });
        for f in st.faults.names() {
            v.push(Counter {
                name: format!("box.fault.{f}"),
                count: 1,
            });
        }
        v
    }
}
