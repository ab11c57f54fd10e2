//! The Pi ⇄ Pico serial protocol of the stock MBot firmware, plus botlab's own topics.
//!
//! A frame is `0xFF 0xFE len_lo len_hi cs1 topic_lo topic_hi payload… cs2`, payloads are the packed
//! little-endian C structs of the stock firmware. Encoding writes into a caller's buffer and
//! decoding reads from a fixed buffer, so nothing allocates: the same code runs on the Pico.
//!
//! The streaming `Decoder` that finds frames in a byte stream is in `decoder`.

mod decoder;
#[cfg(test)]
mod fixtures;

pub use decoder::{Decoder, DecoderStats};

use core::fmt;

/// First byte of every frame.
pub const SYNC: u8 = 0xFF;
/// Second byte of every frame: the protocol version.
pub const VERSION: u8 = 0xFE;
/// Header bytes before the payload.
pub const HEADER_LEN: usize = 7;
/// The largest payload of any known topic (`mbot_imu_t`).
pub const MAX_PAYLOAD: usize = 76;
/// The largest frame of any known topic.
pub const MAX_FRAME: usize = HEADER_LEN + MAX_PAYLOAD + 1;

/// Topic ids. The stock ones come from mbot_firmware; botlab's own (240…) do not collide with
/// them and stay below 255, so the stock tools, which write ids modulo 255, keep working.
pub mod topic {
    /// Pi → Pico: Unix time, once a second; the Pico's motors stop without it.
    pub const TIMESYNC: u16 = 201;
    /// Pico → Pi: the odometry pose.
    pub const ODOMETRY: u16 = 210;
    /// Pi → Pico: set the odometry pose.
    pub const ODOMETRY_RESET: u16 = 211;
    /// Pi → Pico: body velocity command.
    pub const VEL_CMD: u16 = 214;
    /// Pico → Pi: IMU sample.
    pub const IMU: u16 = 220;
    /// Pico → Pi: encoder counts.
    pub const ENCODERS: u16 = 221;
    /// Pi → Pico: set the encoder counts.
    pub const ENCODERS_RESET: u16 = 222;
    /// Pico → Pi: analog inputs (battery on channel 3).
    pub const ANALOG_IN: u16 = 223;
    /// Pi → Pico: raw PWM per motor (bypasses the controller).
    pub const MOTOR_PWM_CMD: u16 = 230;
    /// Pi → Pico: wheel speed setpoints (rad/s).
    pub const MOTOR_VEL_CMD: u16 = 231;
    /// Pico → Pi: measured wheel speeds (rad/s).
    pub const MOTOR_VEL: u16 = 232;
    /// Pico → Pi: applied PWM per motor.
    pub const MOTOR_PWM: u16 = 233;
    /// Pico → Pi: measured body velocity.
    pub const VEL: u16 = 234;
    /// botlab, both ways: controller gains and limits (Pi sets, Pico echoes what it applied).
    pub const CONTROLLER_GAINS: u16 = 240;
    /// botlab, Pico → Pi: controller telemetry (commanded vs measured, every tick).
    pub const CONTROLLER_TELEMETRY: u16 = 241;
    /// botlab, both ways: the feed-forward calibration lines (Pi sets, Pico echoes).
    pub const CALIBRATION: u16 = 242;
}

/// `pose2D_t`: a stamped planar pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2D {
    /// Unix time, µs.
    pub utime: i64,
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Radians.
    pub theta: f32,
}

/// `twist2D_t`: a stamped body velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist2D {
    /// Unix time, µs.
    pub utime: i64,
    /// Forward, m/s.
    pub vx: f32,
    /// Sideways, m/s (0 on a differential drive).
    pub vy: f32,
    /// Turn rate, rad/s, counter-clockwise.
    pub wz: f32,
}

/// `mbot_imu_t`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Imu {
    /// Unix time, µs.
    pub utime: i64,
    /// rad/s.
    pub gyro: [f32; 3],
    /// m/s².
    pub accel: [f32; 3],
    /// Magnetometer, sensor units.
    pub mag: [f32; 3],
    /// Roll, pitch, yaw, rad.
    pub angles_rpy: [f32; 3],
    /// Orientation quaternion.
    pub angles_quat: [f32; 4],
    /// °C.
    pub temp: f32,
}

/// `mbot_encoders_t`. Index 0 is the left wheel, 1 the right, 2 unused on the Classic.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Encoders {
    /// Unix time, µs.
    pub utime: i64,
    /// Accumulated counts.
    pub ticks: [i64; 3],
    /// Counts since the previous message.
    pub delta_ticks: [i32; 3],
    /// µs since the previous message.
    pub delta_time: i32,
}

/// `mbot_analog_t`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Analog {
    /// Unix time, µs.
    pub utime: i64,
    /// ADC counts.
    pub raw: [i16; 4],
    /// Volts (battery = `volts[3]`).
    pub volts: [f32; 4],
}

/// `mbot_motor_pwm_t`: duty per motor, −1…1.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorPwm {
    /// Unix time, µs.
    pub utime: i64,
    /// Duty per motor.
    pub pwm: [f32; 3],
}

/// `mbot_motor_vel_t`: wheel speeds, rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorVel {
    /// Unix time, µs.
    pub utime: i64,
    /// Wheel speed per motor, rad/s.
    pub velocity: [f32; 3],
}

/// How the wheel speed loop turns a wheel speed setpoint into PWM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum ControlMode {
    /// Calibration feed-forward only: the stock firmware's open loop.
    FeedForward,
    /// Wheel PIDs only, no feed-forward.
    Pid,
    /// Feed-forward plus PID correction (the default).
    #[default]
    FeedForwardPid,
}

impl ControlMode {
    fn code(self) -> u32 {
        match self {
            ControlMode::FeedForward => 0,
            ControlMode::Pid => 1,
            ControlMode::FeedForwardPid => 2,
        }
    }

    fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(ControlMode::FeedForward),
            1 => Some(ControlMode::Pid),
            2 => Some(ControlMode::FeedForwardPid),
            _ => None,
        }
    }
}

/// botlab's gains topic: everything a user tunes while the robot runs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gains {
    /// Unix time, µs.
    pub utime: i64,
    /// Feed-forward, PID or both.
    pub mode: ControlMode,
    /// Angular-velocity PID: kp, ki, kd.
    pub angular: [f32; 3],
    /// Wheel speed PIDs: kp, ki, kd.
    pub wheel: [f32; 3],
    /// Body acceleration limit when speeding up, m/s².
    pub accel_mps2: f32,
    /// Body acceleration limit when slowing down, m/s².
    pub decel_mps2: f32,
    /// Motors stop when no velocity command came for this long, ms.
    pub cmd_timeout_ms: u32,
}

/// botlab's telemetry topic: what the loop was asked for and what it measured, every tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Telemetry {
    /// Unix time, µs.
    pub utime: i64,
    /// Body command as received: vx m/s, wz rad/s.
    pub cmd: [f32; 2],
    /// Body command after the acceleration limit.
    pub cmd_filtered: [f32; 2],
    /// Measured body velocity: vx m/s, wz rad/s.
    pub measured: [f32; 2],
    /// Wheel speed setpoints, rad/s (left, right).
    pub wheel_target: [f32; 2],
    /// Measured wheel speeds, rad/s.
    pub wheel_measured: [f32; 2],
    /// Applied duty.
    pub pwm: [f32; 2],
    /// Bit 0: command timeout; bit 1: no timesync; bit 2: raw PWM override.
    pub flags: u32,
}

/// The feed-forward line of one wheel and direction: `pwm = slope · speed + intercept`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Line {
    /// Duty per rad/s of wheel speed.
    pub slope: f32,
    /// Duty at the extrapolated zero speed (the static friction to overcome).
    pub intercept: f32,
}

/// botlab's calibration topic: forward and backward lines per wheel (left, right).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CalibrationMsg {
    /// Unix time, µs.
    pub utime: i64,
    /// `[left, right]` lines for positive wheel speed.
    pub positive: [Line; 2],
    /// `[left, right]` lines for negative wheel speed (slope and intercept of |pwm| vs |speed|).
    pub negative: [Line; 2],
}

/// Every message the protocol knows.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(missing_docs)]
pub enum Message {
    Timesync { utime: i64 },
    Odometry(Pose2D),
    OdometryReset(Pose2D),
    VelCmd(Twist2D),
    Imu(Imu),
    Encoders(Encoders),
    EncodersReset(Encoders),
    AnalogIn(Analog),
    MotorPwmCmd(MotorPwm),
    MotorVelCmd(MotorVel),
    MotorVel(MotorVel),
    MotorPwm(MotorPwm),
    Vel(Twist2D),
    Gains(Gains),
    Telemetry(Telemetry),
    Calibration(CalibrationMsg),
}

/// Why a payload or frame could not be decoded or encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProtocolError {
    /// The topic id is not one this protocol knows.
    UnknownTopic(u16),
    /// The payload length does not match the topic's struct.
    BadLength {
        /// Topic id.
        topic: u16,
        /// Expected payload bytes.
        expected: usize,
        /// Received payload bytes.
        got: usize,
    },
    /// An enum field holds a value no version of the protocol writes.
    BadValue(u16),
    /// The output buffer is smaller than the frame.
    BufferTooSmall,
}

impl fmt::Display for ProtocolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProtocolError::UnknownTopic(t) => write!(f, "unknown topic {t}"),
            ProtocolError::BadLength {
                topic,
                expected,
                got,
            } => write!(
                f,
                "topic {topic}: payload of {got} bytes, expected {expected}"
            ),
            ProtocolError::BadValue(t) => write!(f, "topic {t}: a field holds an invalid value"),
            ProtocolError::BufferTooSmall => write!(f, "output buffer too small for the frame"),
        }
    }
}

impl core::error::Error for ProtocolError {}

/// Little-endian writer over a fixed buffer; callers size the buffer by the topic.
struct Writer<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn bytes<const N: usize>(&mut self, b: [u8; N]) {
        self.buf[self.at..self.at + N].copy_from_slice(&b);
        self.at += N;
    }
    fn i64(&mut self, v: i64) {
        self.bytes(v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.bytes(v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(v.to_le_bytes());
    }
    fn i16(&mut self, v: i16) {
        self.bytes(v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(x.to_le_bytes());
        }
    }
}

/// Little-endian reader; the payload length is checked against the topic before reading.
struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0; N];
        out.copy_from_slice(&self.buf[self.at..self.at + N]);
        self.at += N;
        out
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.bytes())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.bytes())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.bytes())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.bytes())
    }
    fn f32s<const N: usize>(&mut self) -> [f32; N] {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f32();
        }
        out
    }
}

/// Payload bytes of a topic's struct, `None` for an unknown topic.
pub fn payload_len(topic: u16) -> Option<usize> {
    Some(match topic {
        topic::TIMESYNC => 8,
        topic::ODOMETRY | topic::ODOMETRY_RESET => 20,
        topic::VEL_CMD | topic::VEL => 20,
        topic::IMU => 76,
        topic::ENCODERS | topic::ENCODERS_RESET => 48,
        topic::ANALOG_IN => 32,
        topic::MOTOR_PWM_CMD | topic::MOTOR_PWM => 20,
        topic::MOTOR_VEL_CMD | topic::MOTOR_VEL => 20,
        topic::CONTROLLER_GAINS => 48,
        topic::CONTROLLER_TELEMETRY => 60,
        topic::CALIBRATION => 40,
        _ => return None,
    })
}

fn checksum(bytes: &[u8]) -> u8 {
    let sum = bytes.iter().fold(0u8, |acc, b| acc.wrapping_add(*b));
    255 - sum
}

impl Message {
    /// The topic id this message travels on.
    pub fn topic(&self) -> u16 {
        match self {
            Message::Timesync { .. } => topic::TIMESYNC,
            Message::Odometry(_) => topic::ODOMETRY,
            Message::OdometryReset(_) => topic::ODOMETRY_RESET,
            Message::VelCmd(_) => topic::VEL_CMD,
            Message::Imu(_) => topic::IMU,
            Message::Encoders(_) => topic::ENCODERS,
            Message::EncodersReset(_) => topic::ENCODERS_RESET,
            Message::AnalogIn(_) => topic::ANALOG_IN,
            Message::MotorPwmCmd(_) => topic::MOTOR_PWM_CMD,
            Message::MotorVelCmd(_) => topic::MOTOR_VEL_CMD,
            Message::MotorVel(_) => topic::MOTOR_VEL,
            Message::MotorPwm(_) => topic::MOTOR_PWM,
            Message::Vel(_) => topic::VEL,
            Message::Gains(_) => topic::CONTROLLER_GAINS,
            Message::Telemetry(_) => topic::CONTROLLER_TELEMETRY,
            Message::Calibration(_) => topic::CALIBRATION,
        }
    }

    /// Writes the whole frame into `out`; returns its length.
    pub fn encode(&self, out: &mut [u8]) -> Result<usize, ProtocolError> {
        let topic = self.topic();
        let len = payload_len(topic).ok_or(ProtocolError::UnknownTopic(topic))?;
        let total = HEADER_LEN + len + 1;
        if out.len() < total {
            return Err(ProtocolError::BufferTooSmall);
        }
        let [len_lo, len_hi] = (len as u16).to_le_bytes();
        let [topic_lo, topic_hi] = topic.to_le_bytes();
        out[..HEADER_LEN].copy_from_slice(&[
            SYNC,
            VERSION,
            len_lo,
            len_hi,
            checksum(&[len_lo, len_hi]),
            topic_lo,
            topic_hi,
        ]);
        self.write_payload(&mut Writer {
            buf: &mut out[HEADER_LEN..HEADER_LEN + len],
            at: 0,
        });
        out[HEADER_LEN + len] = checksum(&out[5..HEADER_LEN + len]);
        Ok(total)
    }

    fn write_payload(&self, w: &mut Writer<'_>) {
        match self {
            Message::Timesync { utime } => w.i64(*utime),
            Message::Odometry(p) | Message::OdometryReset(p) => {
                w.i64(p.utime);
                w.f32s(&[p.x, p.y, p.theta]);
            }
            Message::VelCmd(t) | Message::Vel(t) => {
                w.i64(t.utime);
                w.f32s(&[t.vx, t.vy, t.wz]);
            }
            Message::Imu(m) => {
                w.i64(m.utime);
                w.f32s(&m.gyro);
                w.f32s(&m.accel);
                w.f32s(&m.mag);
                w.f32s(&m.angles_rpy);
                w.f32s(&m.angles_quat);
                w.f32s(&[m.temp]);
            }
            Message::Encoders(e) | Message::EncodersReset(e) => {
                w.i64(e.utime);
                e.ticks.iter().for_each(|t| w.i64(*t));
                e.delta_ticks.iter().for_each(|t| w.i32(*t));
                w.i32(e.delta_time);
            }
            Message::AnalogIn(a) => {
                w.i64(a.utime);
                a.raw.iter().for_each(|r| w.i16(*r));
                w.f32s(&a.volts);
            }
            Message::MotorPwmCmd(m) | Message::MotorPwm(m) => {
                w.i64(m.utime);
                w.f32s(&m.pwm);
            }
            Message::MotorVelCmd(m) | Message::MotorVel(m) => {
                w.i64(m.utime);
                w.f32s(&m.velocity);
            }
            Message::Gains(g) => {
                w.i64(g.utime);
                w.u32(g.mode.code());
                w.f32s(&g.angular);
                w.f32s(&g.wheel);
                w.f32s(&[g.accel_mps2, g.decel_mps2]);
                w.u32(g.cmd_timeout_ms);
            }
            Message::Telemetry(t) => {
                w.i64(t.utime);
                for pair in [
                    t.cmd,
                    t.cmd_filtered,
                    t.measured,
                    t.wheel_target,
                    t.wheel_measured,
                    t.pwm,
                ] {
                    w.f32s(&pair);
                }
                w.u32(t.flags);
            }
            Message::Calibration(c) => {
                w.i64(c.utime);
                for line in c.positive.iter().chain(&c.negative) {
                    w.f32s(&[line.slope, line.intercept]);
                }
            }
        }
    }

    /// Decodes a payload that arrived on `topic`.
    pub fn decode(topic: u16, payload: &[u8]) -> Result<Message, ProtocolError> {
        let expected = payload_len(topic).ok_or(ProtocolError::UnknownTopic(topic))?;
        if payload.len() != expected {
            return Err(ProtocolError::BadLength {
                topic,
                expected,
                got: payload.len(),
            });
        }
        let mut r = Reader {
            buf: payload,
            at: 0,
        };
        let pose = |r: &mut Reader<'_>| Pose2D {
            utime: r.i64(),
            x: r.f32(),
            y: r.f32(),
            theta: r.f32(),
        };
        let twist = |r: &mut Reader<'_>| Twist2D {
            utime: r.i64(),
            vx: r.f32(),
            vy: r.f32(),
            wz: r.f32(),
        };
        let encoders = |r: &mut Reader<'_>| Encoders {
            utime: r.i64(),
            ticks: [r.i64(), r.i64(), r.i64()],
            delta_ticks: [r.i32(), r.i32(), r.i32()],
            delta_time: r.i32(),
        };
        let pwm = |r: &mut Reader<'_>| MotorPwm {
            utime: r.i64(),
            pwm: r.f32s(),
        };
        let vel = |r: &mut Reader<'_>| MotorVel {
            utime: r.i64(),
            velocity: r.f32s(),
        };
        Ok(match topic {
            topic::TIMESYNC => Message::Timesync { utime: r.i64() },
            topic::ODOMETRY => Message::Odometry(pose(&mut r)),
            topic::ODOMETRY_RESET => Message::OdometryReset(pose(&mut r)),
            topic::VEL_CMD => Message::VelCmd(twist(&mut r)),
            topic::VEL => Message::Vel(twist(&mut r)),
            topic::IMU => Message::Imu(Imu {
                utime: r.i64(),
                gyro: r.f32s(),
                accel: r.f32s(),
                mag: r.f32s(),
                angles_rpy: r.f32s(),
                angles_quat: r.f32s(),
                temp: r.f32(),
            }),
            topic::ENCODERS => Message::Encoders(encoders(&mut r)),
            topic::ENCODERS_RESET => Message::EncodersReset(encoders(&mut r)),
            topic::ANALOG_IN => Message::AnalogIn(Analog {
                utime: r.i64(),
                raw: [r.i16(), r.i16(), r.i16(), r.i16()],
                volts: r.f32s(),
            }),
            topic::MOTOR_PWM_CMD => Message::MotorPwmCmd(pwm(&mut r)),
            topic::MOTOR_PWM => Message::MotorPwm(pwm(&mut r)),
            topic::MOTOR_VEL_CMD => Message::MotorVelCmd(vel(&mut r)),
            topic::MOTOR_VEL => Message::MotorVel(vel(&mut r)),
            topic::CONTROLLER_GAINS => Message::Gains(Gains {
                utime: r.i64(),
                mode: ControlMode::from_code(r.u32()).ok_or(ProtocolError::BadValue(topic))?,
                angular: r.f32s(),
                wheel: r.f32s(),
                accel_mps2: r.f32(),
                decel_mps2: r.f32(),
                cmd_timeout_ms: r.u32(),
            }),
            topic::CONTROLLER_TELEMETRY => Message::Telemetry(Telemetry {
                utime: r.i64(),
                cmd: r.f32s(),
                cmd_filtered: r.f32s(),
                measured: r.f32s(),
                wheel_target: r.f32s(),
                wheel_measured: r.f32s(),
                pwm: r.f32s(),
                flags: r.u32(),
            }),
            topic::CALIBRATION => {
                let utime = r.i64();
                let mut lines = [Line::default(); 4];
                for line in &mut lines {
                    *line = Line {
                        slope: r.f32(),
                        intercept: r.f32(),
                    };
                }
                Message::Calibration(CalibrationMsg {
                    utime,
                    positive: [lines[0], lines[1]],
                    negative: [lines[2], lines[3]],
                })
            }
            _ => return Err(ProtocolError::UnknownTopic(topic)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::fixtures::encode;
    use super::*;

    #[test]
    fn the_worked_example_of_the_protocol_document_encodes_byte_for_byte() {
        let msg = Message::VelCmd(Twist2D {
            utime: 0,
            vx: 0.25,
            vy: 0.0,
            wz: 0.5,
        });
        let (buf, n) = encode(&msg);
        let expected = [
            0xff, 0xfe, 0x14, 0x00, 0xeb, 0xd6, 0x00, 0, 0, 0, 0, 0, 0, 0, 0, 0x00, 0x00, 0x80,
            0x3e, 0, 0, 0, 0, 0x00, 0x00, 0x00, 0x3f, 0x2c,
        ];
        assert_eq!(&buf[..n], &expected);
    }

    #[test]
    fn an_invalid_control_mode_is_a_bad_value() {
        let mut payload = [0u8; 48];
        payload[8] = 9;
        assert_eq!(
            Message::decode(topic::CONTROLLER_GAINS, &payload),
            Err(ProtocolError::BadValue(topic::CONTROLLER_GAINS))
        );
    }

    #[test]
    fn encoding_into_a_short_buffer_is_an_error() {
        let mut buf = [0u8; 10];
        assert_eq!(
            Message::Timesync { utime: 1 }.encode(&mut buf[..8]),
            Err(ProtocolError::BufferTooSmall)
        );
    }

    #[test]
    fn botlab_topics_do_not_collide_with_stock_ids_and_stay_below_255() {
        let stock = [
            201, 210, 211, 214, 220, 221, 222, 223, 230, 231, 232, 233, 234,
        ];
        for t in [
            topic::CONTROLLER_GAINS,
            topic::CONTROLLER_TELEMETRY,
            topic::CALIBRATION,
        ] {
            assert!(t < 255 && !stock.contains(&t));
        }
    }
}
