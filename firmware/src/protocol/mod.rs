//! The Pi ⇄ Pico serial protocol of the stock MBot firmware, plus botlab's own topics.
//!
//! A frame is `0xFF 0xFE len_lo len_hi cs1 topic_lo topic_hi payload… cs2`, payloads are the packed
//! little-endian C structs of the stock firmware. Encoding writes into a caller's buffer and
//! decoding reads from a fixed buffer, so nothing allocates: the same code runs on the Pico.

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

/// What the streaming decoder dropped, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DecoderStats {
    /// Frames decoded.
    pub frames: u32,
    /// Bytes skipped while looking for a frame start.
    pub garbage_bytes: u32,
    /// Headers with a wrong version byte, a bad header checksum or an oversized length.
    pub bad_headers: u32,
    /// Frames whose payload checksum failed.
    pub bad_checksums: u32,
    /// Well-formed frames on a topic this decoder does not know.
    pub unknown_topics: u32,
    /// Well-formed frames whose length or contents do not fit their topic.
    pub bad_payloads: u32,
}

/// A streaming frame decoder: feed it bytes as they arrive, get messages out.
///
/// After a bad header or checksum it rescans from the byte after the false sync, so a frame
/// that starts inside garbage or a truncated frame is still found.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Decoder {
            buf: [0; MAX_FRAME],
            len: 0,
            stats: DecoderStats::default(),
        }
    }
}

enum Parse {
    NeedMore,
    Frame(usize, Result<Message, ProtocolError>),
    /// Drop this many bytes, for this reason.
    Skip(usize, SkipReason),
}

enum SkipReason {
    Garbage,
    BadHeader,
    BadChecksum,
}

impl Decoder {
    /// A decoder with an empty buffer and zero counts.
    pub fn new() -> Self {
        Self::default()
    }

    /// What was decoded and dropped so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Feeds one byte; returns a message when it completes one.
    pub fn push(&mut self, byte: u8) -> Option<Message> {
        self.buf[self.len] = byte;
        self.len += 1;
        loop {
            match parse(&self.buf[..self.len]) {
                Parse::NeedMore => return None,
                Parse::Frame(n, result) => {
                    self.consume(n);
                    match result {
                        // Counters wrap (after weeks at 220 Hz) rather than panic.
                        Ok(msg) => {
                            self.stats.frames = self.stats.frames.wrapping_add(1);
                            return Some(msg);
                        }
                        Err(ProtocolError::UnknownTopic(_)) => {
                            self.stats.unknown_topics = self.stats.unknown_topics.wrapping_add(1)
                        }
                        Err(_) => self.stats.bad_payloads = self.stats.bad_payloads.wrapping_add(1),
                    }
                }
                Parse::Skip(n, reason) => {
                    let s = &mut self.stats;
                    match reason {
                        SkipReason::Garbage => {
                            s.garbage_bytes = s.garbage_bytes.wrapping_add(n as u32)
                        }
                        SkipReason::BadHeader => s.bad_headers = s.bad_headers.wrapping_add(1),
                        SkipReason::BadChecksum => {
                            s.bad_checksums = s.bad_checksums.wrapping_add(1)
                        }
                    }
                    self.consume(n);
                }
            }
        }
    }

    /// Feeds a slice, calling `on_message` for every message it completes.
    pub fn feed(&mut self, bytes: &[u8], mut on_message: impl FnMut(Message)) {
        for &b in bytes {
            if let Some(msg) = self.push(b) {
                on_message(msg);
            }
        }
    }

    fn consume(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }
}

fn parse(b: &[u8]) -> Parse {
    if b.is_empty() {
        return Parse::NeedMore;
    }
    if b[0] != SYNC {
        let skip = b.iter().position(|&x| x == SYNC).unwrap_or(b.len());
        return Parse::Skip(skip, SkipReason::Garbage);
    }
    if b.len() < 2 {
        return Parse::NeedMore;
    }
    if b[1] != VERSION {
        return Parse::Skip(1, SkipReason::BadHeader);
    }
    if b.len() < 5 {
        return Parse::NeedMore;
    }
    let len = u16::from_le_bytes([b[2], b[3]]) as usize;
    if checksum(&b[2..4]) != b[4] || len > MAX_PAYLOAD {
        return Parse::Skip(1, SkipReason::BadHeader);
    }
    let total = HEADER_LEN + len + 1;
    if b.len() < total {
        return Parse::NeedMore;
    }
    if checksum(&b[5..HEADER_LEN + len]) != b[total - 1] {
        return Parse::Skip(1, SkipReason::BadChecksum);
    }
    let topic = u16::from_le_bytes([b[5], b[6]]);
    Parse::Frame(
        total,
        Message::decode(topic, &b[HEADER_LEN..HEADER_LEN + len]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn every_topic() -> [Message; 16] {
        let pose = Pose2D {
            utime: 1_700_000_000_123_456,
            x: 1.5,
            y: -2.25,
            theta: 3.1,
        };
        let twist = Twist2D {
            utime: -5,
            vx: 0.25,
            vy: 0.0,
            wz: -0.5,
        };
        let enc = Encoders {
            utime: 42,
            ticks: [i64::MAX, -7, 0],
            delta_ticks: [3, -4, i32::MIN],
            delta_time: 4545,
        };
        let pwm = MotorPwm {
            utime: 9,
            pwm: [0.5, -1.0, 0.0],
        };
        let vel = MotorVel {
            utime: 10,
            velocity: [12.5, -3.0, 0.0],
        };
        [
            Message::Timesync { utime: 123 },
            Message::Odometry(pose),
            Message::OdometryReset(pose),
            Message::VelCmd(twist),
            Message::Imu(Imu {
                utime: 1,
                gyro: [0.1, 0.2, 0.3],
                accel: [0.0, 0.0, 9.81],
                mag: [1.0, 2.0, 3.0],
                angles_rpy: [0.0, 0.1, -3.0],
                angles_quat: [1.0, 0.0, 0.0, 0.0],
                temp: 25.5,
            }),
            Message::Encoders(enc),
            Message::EncodersReset(enc),
            Message::AnalogIn(Analog {
                utime: 2,
                raw: [1, -2, 3, 4095],
                volts: [0.1, 0.2, 0.3, 11.1],
            }),
            Message::MotorPwmCmd(pwm),
            Message::MotorVelCmd(vel),
            Message::MotorVel(vel),
            Message::MotorPwm(pwm),
            Message::Vel(twist),
            Message::Gains(Gains {
                utime: 3,
                mode: ControlMode::Pid,
                angular: [0.15, 0.0, 0.001],
                wheel: [0.35, 0.0, 0.01],
                accel_mps2: 15.0,
                decel_mps2: 1.0,
                cmd_timeout_ms: 250,
            }),
            Message::Telemetry(Telemetry {
                utime: 4,
                cmd: [0.3, 0.1],
                cmd_filtered: [0.2, 0.1],
                measured: [0.19, 0.09],
                wheel_target: [4.0, -4.0],
                wheel_measured: [3.9, -4.1],
                pwm: [0.4, -0.41],
                flags: 0b101,
            }),
            Message::Calibration(CalibrationMsg {
                utime: 5,
                positive: [
                    Line {
                        slope: 0.05,
                        intercept: 0.08,
                    },
                    Line {
                        slope: 0.051,
                        intercept: 0.07,
                    },
                ],
                negative: [
                    Line {
                        slope: 0.049,
                        intercept: 0.09,
                    },
                    Line {
                        slope: 0.052,
                        intercept: 0.075,
                    },
                ],
            }),
        ]
    }

    fn encode(msg: &Message) -> ([u8; MAX_FRAME], usize) {
        let mut buf = [0u8; MAX_FRAME];
        let n = msg.encode(&mut buf).expect("every topic fits MAX_FRAME");
        (buf, n)
    }

    #[test]
    fn every_topic_round_trips_through_the_stream_decoder() {
        let mut decoder = Decoder::new();
        for msg in every_topic() {
            let (buf, n) = encode(&msg);
            assert_eq!(n, HEADER_LEN + payload_len(msg.topic()).unwrap_or(0) + 1);
            let mut got = None;
            decoder.feed(&buf[..n], |m| got = Some(m));
            assert_eq!(got, Some(msg));
        }
        assert_eq!(decoder.stats().frames, 16);
        assert_eq!(
            decoder.stats(),
            DecoderStats {
                frames: 16,
                ..Default::default()
            }
        );
    }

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
    fn the_decoder_resynchronises_after_garbage_and_counts_it() {
        let msg = Message::Timesync { utime: 77 };
        let (frame, n) = encode(&msg);
        let mut stream = [0u8; 64];
        let garbage = [0x00, 0xFF, 0x12, 0xFF, 0xFE, 0xFF, 0x01];
        stream[..garbage.len()].copy_from_slice(&garbage);
        stream[garbage.len()..garbage.len() + n].copy_from_slice(&frame[..n]);
        let mut decoder = Decoder::new();
        let mut got = 0;
        decoder.feed(&stream[..garbage.len() + n], |m| {
            assert_eq!(m, msg);
            got += 1;
        });
        assert_eq!(got, 1);
        let stats = decoder.stats();
        assert!(stats.garbage_bytes >= 2, "{stats:?}");
        assert!(stats.bad_headers >= 1, "{stats:?}");
    }

    #[test]
    fn a_corrupted_payload_is_rejected_and_the_next_frame_survives() {
        let a = Message::Odometry(Pose2D {
            utime: 1,
            x: 1.0,
            y: 2.0,
            theta: 0.5,
        });
        let b = Message::Timesync { utime: 2 };
        let (mut fa, na) = encode(&a);
        fa[10] ^= 0x40;
        let (fb, nb) = encode(&b);
        let mut decoder = Decoder::new();
        let mut got = [None, None];
        let mut k = 0;
        decoder.feed(&fa[..na], |m| {
            got[k] = Some(m);
            k += 1;
        });
        decoder.feed(&fb[..nb], |m| {
            got[k] = Some(m);
            k += 1;
        });
        assert_eq!(got, [Some(b), None]);
        assert_eq!(decoder.stats().bad_checksums, 1);
    }

    #[test]
    fn a_truncated_frame_followed_by_a_whole_one_loses_only_the_truncated_one() {
        let a = Message::Vel(Twist2D {
            utime: 5,
            vx: 0.1,
            vy: 0.0,
            wz: 0.2,
        });
        let (fa, na) = encode(&a);
        let mut decoder = Decoder::new();
        let mut got = 0;
        decoder.feed(&fa[..na / 2], |_| got += 1);
        decoder.feed(&fa[..na], |m| {
            assert_eq!(m, a);
            got += 1;
        });
        assert_eq!(got, 1);
    }

    #[test]
    fn unknown_topics_and_wrong_lengths_are_dropped_and_counted() {
        // A well-formed frame on topic 250 (unknown) and one on TIMESYNC with 4 bytes.
        let mut decoder = Decoder::new();
        for (topic, len) in [(250u16, 4usize), (topic::TIMESYNC, 4)] {
            let mut f = [0u8; 16];
            let [ll, lh] = (len as u16).to_le_bytes();
            let [tl, th] = topic.to_le_bytes();
            f[..7].copy_from_slice(&[SYNC, VERSION, ll, lh, checksum(&[ll, lh]), tl, th]);
            f[7..7 + len].copy_from_slice(&[1, 2, 3, 4]);
            f[7 + len] = checksum(&f[5..7 + len]);
            decoder.feed(&f[..8 + len], |m| panic!("decoded {m:?}"));
        }
        let stats = decoder.stats();
        assert_eq!(stats.unknown_topics, 1);
        assert_eq!(stats.bad_payloads, 1);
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

    #[test]
    fn random_bytes_never_panic_and_real_frames_inside_them_are_found() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let msgs = every_topic();
        let mut decoder = Decoder::new();
        let mut decoded = std::vec::Vec::new();
        let mut sent = std::vec::Vec::new();
        for round in 0..20_000 {
            let noise: u8 = rng.random();
            // Bias the noise towards sync and version bytes to exercise false starts.
            let byte = match noise % 8 {
                0 => SYNC,
                1 => VERSION,
                _ => rng.random(),
            };
            decoder.feed(&[byte], |m| decoded.push(m));
            if round % 100 == 0 {
                let msg = msgs[(round / 100) % msgs.len()];
                let (f, n) = encode(&msg);
                decoder.feed(&f[..n], |m| decoded.push(m));
                sent.push(msg);
            }
        }
        // Every frame sent comes out, in order (noise could add frames of its own).
        let mut found = decoded.iter();
        let missing = sent.iter().filter(|m| !found.any(|d| d == *m)).count();
        assert_eq!(missing, 0, "frames lost in the noise");
    }
}
