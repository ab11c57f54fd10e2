//! What the robot loop does with what the link delivers: odometry (which paces the control
//! steps), the firmware's telemetry and gains, lidar scans (handed to SLAM once odometry covers
//! them), the simulator's truth, devices going down and up; and with SLAM's results.

use super::link::LinkEvent;
use super::robot_loop::{RobotLoop, PENDING_SCANS, TELEMETRY_KEPT};
use super::slam_worker::{SlamJob, SlamResult};
use super::state::{ScanUpdate, SlamStatus, TelemetrySample};
use super::FirmwareGains;
use mbot_firmware::control::ControllerConfig;
use mbot_firmware::protocol::Message;
use robot_core::geometry::Pose2;
use robot_core::scan::StampedPose;
use robot_core::slam::SlamMode;
use std::sync::Arc;

impl RobotLoop {
    pub(super) fn event(&mut self, event: LinkEvent) {
        match event {
            LinkEvent::Telemetry(Message::Odometry(p)) => {
                let sample = StampedPose {
                    time_us: p.utime,
                    pose: Pose2::new(f64::from(p.x), f64::from(p.y), f64::from(p.theta)),
                };
                if self.fusion.push_odometry(sample) {
                    self.submit_ready_scans();
                    self.maybe_control(sample.time_us);
                }
            }
            LinkEvent::Telemetry(Message::Telemetry(t)) => {
                self.telemetry_seq += 1;
                if self.telemetry.len() >= TELEMETRY_KEPT {
                    self.telemetry.pop_front();
                }
                self.telemetry.push_back(TelemetrySample {
                    seq: self.telemetry_seq,
                    t: t.utime as f64 * 1e-6,
                    cmd: t.cmd,
                    measured: t.measured,
                    wheel_target: t.wheel_target,
                    wheel_measured: t.wheel_measured,
                    pwm: t.pwm,
                });
            }
            LinkEvent::Telemetry(Message::Gains(g)) => {
                // The firmware's echo: what it really applied.
                self.pid.send_modify(|s| {
                    s.firmware = FirmwareGains::of(
                        &ControllerConfig::default().with_gains(&g),
                        g.cmd_timeout_ms,
                    )
                });
            }
            LinkEvent::Telemetry(_) => {}
            LinkEvent::Scan(scan) => {
                let pose = self.pose();
                self.publishers.scan.send_replace(Arc::new(ScanUpdate {
                    pose,
                    beams: scan
                        .beams
                        .iter()
                        .map(|b| (b.angle_rad, b.range_m))
                        .collect(),
                }));
                if self.pending_scans.len() >= PENDING_SCANS {
                    self.pending_scans.pop_front();
                }
                self.pending_scans.push_back(scan);
                self.submit_ready_scans();
            }
            LinkEvent::Truth(t) => {
                self.truth.push(t);
            }
            LinkEvent::DeviceDown(device, reason) => {
                self.safety.device_down(device, reason);
                self.stop_motors();
                self.publish_status(true);
            }
            LinkEvent::DeviceUp(device) => {
                self.safety.device_up(device);
                self.publish_status(true);
            }
        }
    }

    /// Hands SLAM the scans that odometry now covers.
    fn submit_ready_scans(&mut self) {
        let Some(latest) = self.fusion.odometry().last().map(|o| o.time_us) else {
            return;
        };
        while let Some(scan) = self.pending_scans.front() {
            let (first, last) = scan.time_span_us();
            if last > latest {
                return;
            }
            let Some(scan) = self.pending_scans.pop_front() else {
                return;
            };
            // From a little before the previous scan: SLAM interpolates the motion since then.
            let from = first - 500_000;
            let truth = if self.slam_mode == SlamMode::MappingOnly {
                self.truth.since(from).to_vec()
            } else {
                Vec::new()
            };
            self.slam.submit(SlamJob {
                odometry: self.fusion.odometry().since(from).to_vec(),
                truth,
                scan,
            });
        }
    }

    pub(super) fn slam_result(&mut self, result: SlamResult) {
        self.home.get_or_insert(result.estimate.pose);
        self.fusion
            .correct(result.estimate.pose, result.estimate.time_us);
        let s = &self.slam_status;
        self.slam_status = SlamStatus {
            mode: result.mode.name().into(),
            n_eff: result.n_eff,
            particles: result.particles,
            scans: s.scans + 1,
            scans_dropped: result.dropped,
            update_ms: if s.scans == 0 {
                result.update_ms
            } else {
                0.9 * s.update_ms + 0.1 * result.update_ms
            },
            global: result.global,
        };
        self.latest_map = Some(result.map);
    }
}
