//! The safety gate between the behaviours and the motors: while the emergency stop is engaged
//! or a device is down, no behaviour runs and every control step sends a raw stop.

use super::error::RuntimeError;
use super::link::Device;

/// The emergency stop and the devices that are down.
#[derive(Debug, Default)]
pub struct SafetyGate {
    estop: bool,
    /// Devices of the link that are down, and why: the autonomy waits for them.
    down: Vec<(Device, String)>,
}

impl SafetyGate {
    /// Whether the emergency stop is engaged.
    pub fn estop(&self) -> bool {
        self.estop
    }

    /// Engages (true) or releases the emergency stop; true when that changed it.
    pub fn set_estop(&mut self, engage: bool) -> bool {
        std::mem::replace(&mut self.estop, engage) != engage
    }

    /// Refuses a request that would move the robot while the emergency stop is engaged.
    pub fn check_motion_request(&self) -> Result<(), RuntimeError> {
        if self.estop {
            Err(RuntimeError::estop_engaged())
        } else {
            Ok(())
        }
    }

    /// `device` went down, and why.
    pub fn device_down(&mut self, device: Device, reason: String) {
        self.down.retain(|(d, _)| *d != device);
        self.down.push((device, reason));
    }

    /// `device` is back.
    pub fn device_up(&mut self, device: Device) {
        self.down.retain(|(d, _)| *d != device);
    }

    /// Whether behaviours may drive this step.
    pub fn is_open(&self) -> bool {
        !self.estop && self.down.is_empty()
    }

    /// Why the autonomy waits, if it does.
    pub fn paused(&self) -> Option<String> {
        (!self.down.is_empty()).then(|| {
            let what: Vec<String> = self
                .down
                .iter()
                .map(|(d, why)| format!("{} down: {why}", d.name()))
                .collect();
            what.join("; ")
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estop_closes_the_gate_and_refuses_motion_until_released() {
        let mut gate = SafetyGate::default();
        assert!(gate.is_open() && gate.check_motion_request().is_ok());
        assert!(gate.set_estop(true));
        assert!(!gate.set_estop(true), "engaging twice changed it");
        assert!(!gate.is_open());
        let refused = gate.check_motion_request().expect_err("refused");
        assert_eq!(refused.code, "estop_engaged");
        assert!(gate.set_estop(false));
        assert!(gate.is_open());
    }

    #[test]
    fn a_device_down_pauses_with_its_reason_until_it_is_back() {
        let mut gate = SafetyGate::default();
        gate.device_down(Device::Lidar, "no rotations for 2 s".into());
        gate.device_down(Device::Pico, "port closed".into());
        gate.device_down(Device::Lidar, "motor stalled".into());
        assert!(!gate.is_open());
        assert!(
            gate.check_motion_request().is_ok(),
            "a pause refuses requests"
        );
        assert_eq!(
            gate.paused().as_deref(),
            Some("pico down: port closed; lidar down: motor stalled")
        );
        gate.device_up(Device::Pico);
        gate.device_up(Device::Lidar);
        assert!(gate.is_open());
        assert_eq!(gate.paused(), None);
    }
}
