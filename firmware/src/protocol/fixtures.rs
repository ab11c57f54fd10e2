//! One message of every topic and a frame encoder, for the protocol's tests.

use super::*;

/// One message on each of the 16 topics, extreme and negative values among them.
pub(super) fn every_topic() -> [Message; 16] {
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

/// `msg` as a frame, and the frame's length.
pub(super) fn encode(msg: &Message) -> ([u8; MAX_FRAME], usize) {
    let mut buf = [0u8; MAX_FRAME];
    let n = msg.encode(&mut buf).expect("every topic fits MAX_FRAME");
    (buf, n)
}
