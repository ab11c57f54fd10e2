//! The robot's configuration file (TOML): firmware settings (geometry, calibration, gains,
//! watchdogs), the runtime's (SLAM, navigation, control) and the simulator's. Every section
//! and field is optional; missing ones take the MBot Classic defaults. Gains changed through
//! the API are written back.

use crate::files::{read_text, write_atomically};
use crate::runtime::RuntimeConfig;
use anyhow::{Context, Result};
use mbot_firmware::FirmwareConfig;
use robot_core::sim::SimConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// The Pico's settings.
    pub firmware: FirmwareConfig,
    /// The Pi's autonomy.
    pub runtime: RuntimeConfig,
    /// The simulated robot.
    pub sim: SimConfig,
}

impl RobotConfig {
    /// Reads `path`; a file that does not exist yet gives the defaults (it is created on the
    /// first save).
    pub fn load(path: &Path) -> Result<Self> {
        if !path.exists() {
            return Ok(Self::default());
        }
        let text = read_text(path)?;
        Self::parse(&text).with_context(|| format!("{}: invalid configuration", path.display()))
    }

    /// Parses and checks a configuration file's text.
    pub fn parse(text: &str) -> Result<Self> {
        let config: RobotConfig = toml::from_str(text)?;
        config.runtime.slam.validate()?;
        Ok(config)
    }

    /// Writes the configuration to `path` atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = toml::to_string_pretty(self).context("cannot encode the configuration")?;
        Ok(write_atomically(path, text.as_bytes())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_survive_a_round_trip_through_toml() {
        let config = RobotConfig::default();
        let text = toml::to_string_pretty(&config).expect("encodes");
        let back: RobotConfig = toml::from_str(&text).expect("decodes");
        assert_eq!(back, config);
    }

    #[test]
    fn a_partial_file_takes_defaults_and_unknown_fields_are_refused() {
        let c: RobotConfig =
            toml::from_str("[firmware.controller.wheel]\nkp = 0.5\nki = 0.1\nkd = 0.0\n")
                .expect("partial");
        assert_eq!(c.firmware.controller.wheel.kp, 0.5);
        assert_eq!(
            c.firmware.controller.angular,
            RobotConfig::default().firmware.controller.angular
        );
        assert!(toml::from_str::<RobotConfig>("[firmware]\nwheel_size = 3\n").is_err());
    }

    #[test]
    fn a_missing_file_is_the_defaults_and_a_bad_one_names_itself() {
        let dir = std::env::temp_dir().join(format!("botlab-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let missing = dir.join("none.toml");
        assert_eq!(
            RobotConfig::load(&missing).expect("defaults"),
            RobotConfig::default()
        );
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[runtime]\nmap_size_m = \"big\"\n").expect("write");
        let err = format!("{:#}", RobotConfig::load(&bad).expect_err("invalid"));
        assert!(err.contains("bad.toml"), "{err}");
        let good = dir.join("good.toml");
        RobotConfig::default().save(&good).expect("saves");
        assert_eq!(
            RobotConfig::load(&good).expect("loads"),
            RobotConfig::default()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
