//! The robot's configuration file (TOML): firmware settings (geometry, calibration, gains,
//! watchdogs), the runtime's (SLAM, navigation, control) and the simulator's. Every section
//! and field is optional; missing ones take the MBot Classic defaults. Gains changed through
//! the API are written back.

use crate::files::{read_text, write_atomically};
use crate::runtime::{ConfigError, RuntimeConfig};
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
        config.validate()?;
        Ok(config)
    }

    /// Every field against its documented range (docs/config.md), named by its path in the
    /// file: checked at start and on every change, so the robot never runs on a typo.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.firmware
            .validate()
            .map_err(|e| ConfigError::from(e.within("firmware")))?;
        self.runtime.validate().map_err(|e| e.within("runtime"))?;
        self.sim
            .validate()
            .map_err(|e| ConfigError::from(e.within("sim")))
    }

    /// Writes the configuration to `path` atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = toml::to_string_pretty(self).context("cannot encode the configuration")?;
        write_atomically(path, text.as_bytes())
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

    #[test]
    fn the_defaults_are_within_every_range() {
        assert_eq!(RobotConfig::default().validate(), Ok(()));
    }

    #[test]
    fn a_value_out_of_range_is_refused_naming_its_field() {
        for (text, field) in [
            (
                "[runtime]\ncontrol_period_s = 0\n",
                "runtime.control_period_s",
            ),
            (
                "[runtime]\nteleop_timeout_s = -1\n",
                "runtime.teleop_timeout_s",
            ),
            (
                "[runtime]\nteleop_max_speed_mps = 100\n",
                "runtime.teleop_max_speed_mps",
            ),
            (
                "[firmware.controller.wheel]\nkp = 1e9\nki = 0\nkd = 0\n",
                "firmware.controller.wheel.kp",
            ),
            (
                "[runtime.navigation.motion.pure_pursuit]\nforward_gain_per_s = -1e308\n",
                "runtime.navigation.motion.pure_pursuit.forward_gain_per_s",
            ),
            (
                "[runtime.navigation.motion.pid.heading_pid]\nkp = 1e308\n",
                "runtime.navigation.motion.pid.heading_pid.kp",
            ),
            (
                "[sim.lidar]\nbeams_per_rotation = 0\n",
                "sim.lidar.beams_per_rotation",
            ),
        ] {
            let err = RobotConfig::parse(text).expect_err(text).to_string();
            assert!(
                err.starts_with(&format!("{field} = ")) && err.contains("outside its range"),
                "{text}: {err}"
            );
        }
    }

    /// Every field of the file, as `section.field` paths.
    fn leaf_paths(value: &toml::Value, prefix: &str, out: &mut Vec<String>) {
        match value {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let path = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    leaf_paths(v, &path, out);
                }
            }
            toml::Value::Array(items) if items.iter().all(toml::Value::is_table) => {
                for item in items {
                    leaf_paths(item, prefix, out);
                }
            }
            _ => out.push(prefix.to_string()),
        }
    }

    #[test]
    fn every_field_has_its_range_in_the_docs() {
        let docs = include_str!("../../docs/config.md");
        let defaults = toml::Value::try_from(RobotConfig::default()).expect("encodes");
        let mut paths = Vec::new();
        leaf_paths(&defaults, "", &mut paths);
        let missing: Vec<&String> = paths
            .iter()
            .filter(|p| !docs.contains(&format!("`{p}`")))
            .collect();
        assert!(missing.is_empty(), "not in docs/config.md: {missing:?}");
    }
}
