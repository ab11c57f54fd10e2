//! The MBot's Pico firmware logic, `no_std` so the same code runs on the RP2040 and in host
//! tests and in botlab's simulator: the serial protocol (stock topics and botlab's own),
//! motor calibration, odometry, the wheel speed loop and the safety watchdogs.
#![cfg_attr(not(test), no_std)]

pub mod bounds;
pub mod calibration;
pub mod control;
pub mod main_loop;
pub mod odometry;
pub mod protocol;

pub use main_loop::{Firmware, FirmwareConfig, Hardware, WatchdogConfig};
