//! The MBot control board's pins behind `mbot_firmware::Hardware`: the clock, the two encoders
//! and the two motor drivers. No logic lives here; it is all in the host-tested library.

use embedded_hal::digital::{OutputPin, PinState};
use embedded_hal::pwm::SetDutyCycle;
use mbot_firmware::protocol::Imu;
use mbot_firmware::Hardware;
use rp2040_hal::gpio::{bank0, FunctionSioOutput, Pin, PullDown};
use rp2040_hal::pac::{PIO0, PIO1};
use rp2040_hal::pwm::{FreeRunning, Pwm1, Slice};
use rp2040_hal::Timer;

use crate::encoder::QuadratureEncoder;

/// Per motor (left, right): −1 if a positive duty must drive the direction pin low instead of
/// high on your board. Positive duty has to make that wheel's encoder count up; a calibration
/// sweep that reports the wheel as reversed means one of these two tables is wrong.
pub const MOTOR_POLARITY: [f32; 2] = [1.0, 1.0];
/// Per encoder (left, right): −1 if its count falls while its motor runs at positive duty.
pub const ENCODER_POLARITY: [i64; 2] = [1, 1];

/// A motor direction pin.
pub type DirPin<I> = Pin<I, FunctionSioOutput, PullDown>;

/// Everything the control loop touches.
pub struct Board {
    /// The 1 MHz, 64-bit hardware timer.
    pub timer: Timer,
    /// PWM slice 1: channel A drives GPIO 2 (left), channel B GPIO 3 (right).
    pub pwm: Slice<Pwm1, FreeRunning>,
    /// GPIO 14, motor 0 (left) direction.
    pub dir_left: DirPin<bank0::Gpio14>,
    /// GPIO 15, motor 1 (right) direction.
    pub dir_right: DirPin<bank0::Gpio15>,
    /// Encoder 0 (left) on GPIO 6/7.
    pub encoder_left: QuadratureEncoder<PIO0>,
    /// Encoder 1 (right) on GPIO 8/9.
    pub encoder_right: QuadratureEncoder<PIO1>,
}

impl Hardware for Board {
    fn now_us(&mut self) -> u64 {
        self.timer.get_counter().ticks()
    }

    fn encoder_counts(&mut self) -> [i64; 2] {
        [
            ENCODER_POLARITY[0] * self.encoder_left.count(),
            ENCODER_POLARITY[1] * self.encoder_right.count(),
        ]
    }

    fn imu(&mut self) -> Option<Imu> {
        // The BHI160B on I2C0 (SDA GPIO 4, SCL GPIO 5) is not driven yet.
        None
    }

    fn set_pwm(&mut self, duty: [f32; 2]) {
        drive(
            &mut self.pwm.channel_a,
            &mut self.dir_left,
            MOTOR_POLARITY[0] * duty[0],
        );
        drive(
            &mut self.pwm.channel_b,
            &mut self.dir_right,
            MOTOR_POLARITY[1] * duty[1],
        );
    }
}

/// Sets one phase/enable motor driver: the sign on the direction pin, |duty| as the PWM level.
/// Anything not finite stops the motor.
fn drive(pwm: &mut impl SetDutyCycle, dir: &mut impl OutputPin, duty: f32) {
    let duty = if duty.is_finite() {
        duty.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let magnitude = if duty < 0.0 { -duty } else { duty };
    let max = pwm.max_duty_cycle();
    // Rounded; `as` saturates, and magnitude ≤ 1 keeps the level ≤ max.
    let level = (magnitude * f32::from(max) + 0.5) as u16;
    // Both errors are `Infallible` on the RP2040.
    let _ = dir.set_state(PinState::from(duty >= 0.0));
    let _ = pwm.set_duty_cycle(level.min(max));
}
