//! A lidar like the RPLidar A1: it spins clockwise, each beam measured at its own time from
//! wherever the robot is then, so a moving robot's scan comes out skewed as on the real one.

use super::world::World;
use crate::geometry::Pose2;
use crate::scan::{Beam, LidarScan};
use mbot_firmware::bounds::{check, OutOfRange};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// The lidar's behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Rotations per second.
    pub rate_hz: f64,
    /// Beams per rotation.
    pub beams_per_rotation: u32,
    /// Range noise, standard deviation, m.
    pub range_noise_m: f64,
    /// Nearer returns are lost, m.
    pub min_range_m: f64,
    /// Farther returns are lost, m.
    pub max_range_m: f64,
    /// Probability that a beam returns nothing.
    pub dropout: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            rate_hz: 8.0,
            beams_per_rotation: 360,
            range_noise_m: 0.01,
            min_range_m: 0.15,
            max_range_m: 12.0,
            dropout: 0.02,
        }
    }
}

/// The spinning head: which beam is next and the rotation being collected.
#[derive(Debug, Clone)]
pub struct Lidar {
    config: LidarConfig,
    next_beam: u64,
    current: Vec<Beam>,
}

impl Lidar {
    /// A lidar whose first beam is measured at time 0.
    pub fn new(config: LidarConfig) -> Self {
        Lidar {
            config,
            next_beam: 0,
            current: Vec::with_capacity(config.beams_per_rotation as usize),
        }
    }

    /// The beams of the rotation in progress, measured so far.
    pub fn in_progress(&self) -> &[Beam] {
        &self.current
    }

    fn beam_time_us(&self, k: u64) -> i64 {
        let per_beam_s = 1.0 / (self.config.rate_hz * f64::from(self.config.beams_per_rotation));
        (k as f64 * per_beam_s * 1e6).round() as i64
    }

    /// Measures every beam due up to `time_us` from `pose`; returns the rotation it completes.
    pub fn advance(
        &mut self,
        time_us: i64,
        pose: Pose2,
        world: &World,
        rng: &mut impl Rng,
    ) -> Option<LidarScan> {
        let n = u64::from(self.config.beams_per_rotation.max(1));
        let mut done = None;
        while self.beam_time_us(self.next_beam) <= time_us {
            let k = self.next_beam % n;
            // Clockwise from straight ahead, as the RPLidar turns.
            let angle = -std::f64::consts::TAU * k as f64 / n as f64;
            let angle = crate::geometry::wrap_angle(angle);
            let c = &self.config;
            let hit = world.ray_distance(pose.position(), pose.theta + angle, c.max_range_m);
            let range = match hit {
                Some(d) if rng.random::<f64>() >= c.dropout => {
                    let noisy = d + c.range_noise_m * rng.sample::<f64, _>(StandardNormal);
                    if noisy >= c.min_range_m && noisy < c.max_range_m {
                        noisy
                    } else {
                        0.0
                    }
                }
                _ => 0.0,
            };
            self.current.push(Beam {
                range_m: range as f32,
                angle_rad: angle as f32,
                time_us: self.beam_time_us(self.next_beam),
            });
            self.next_beam += 1;
            if self.next_beam % n == 0 {
                let beams = std::mem::replace(&mut self.current, Vec::with_capacity(n as usize));
                done = Some(LidarScan {
                    time_us: beams.first().map_or(time_us, |b| b.time_us),
                    beams,
                    max_range_m: c.max_range_m as f32,
                });
            }
        }
        done
    }
}

impl LidarConfig {
    /// 1…50 rotations per second of 8…8192 beams, range noise 0…1 m, ranges 0…100 m with the
    /// minimum below the maximum, dropout 0…1.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        check("rate_hz", self.rate_hz, 1.0, 50.0)?;
        check(
            "beams_per_rotation",
            f64::from(self.beams_per_rotation),
            8.0,
            8192.0,
        )?;
        check("range_noise_m", self.range_noise_m, 0.0, 1.0)?;
        check("max_range_m", self.max_range_m, 0.1, 100.0)?;
        check("min_range_m", self.min_range_m, 0.0, self.max_range_m)?;
        check("dropout", self.dropout, 0.0, 1.0)
    }
}
