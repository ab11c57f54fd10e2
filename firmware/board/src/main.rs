//! The MBot control board's firmware (RP2040): the wiring of `mbot_firmware`'s host-tested
//! main loop to the board's pins, a USB CDC serial port to the Raspberry Pi, and the 220 Hz
//! tick from the hardware timer.
//!
//! The main loop polls USB as fast as it can, feeds received bytes through the protocol
//! decoder into `Firmware::handle`, runs `Firmware::tick` whenever 4545 µs have passed and
//! queues the telemetry frames for the host. The hardware watchdog resets the chip (and so
//! stops the motors) if the loop ever stalls or panics.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

mod board;
mod encoder;
mod link;

use mbot_firmware::protocol::Decoder;
use mbot_firmware::{Firmware, FirmwareConfig, Hardware};
use panic_halt as _;
use rp2040_hal as hal;
use rp2040_hal::fugit::ExtU32;
use rp2040_hal::gpio::{FunctionPio0, FunctionPio1, PullUp};
use rp2040_hal::pac;
use rp2040_hal::pio::PIOExt;
use usb_device::class_prelude::UsbBusAllocator;
use usb_device::prelude::{StringDescriptors, UsbDeviceBuilder, UsbDeviceState, UsbVidPid};
use usbd_serial::SerialPort;

use crate::board::Board;
use crate::encoder::QuadratureEncoder;
use crate::link::TxQueue;

/// The second-stage bootloader for the Pico's W25Q080-family flash, as the stock firmware
/// (pico-sdk's default board) uses; the boot ROM runs it from the first 256 bytes of flash.
#[link_section = ".boot2"]
#[used]
#[allow(unsafe_code)] // `link_section` counts as unsafe code; the linker script places it.
pub static BOOT2: [u8; 256] = rp2040_boot2::BOOT_LOADER_W25Q080;

/// The board's crystal.
const XOSC_HZ: u32 = 12_000_000;
/// The control period: 220 Hz, as the stock firmware since mid-2025.
const TICK_PERIOD_US: u64 = 4545;
/// PWM wrap: 125 MHz / (12 499 + 1) = 10 kHz.
const PWM_TOP: u16 = 12_499;
/// The watchdog's timeout: many ticks, far below anything a runaway robot could do much in.
const WATCHDOG_TIMEOUT_MS: u32 = 100;
/// Raspberry Pi's VID and the pico-sdk CDC PID, as the stock firmware enumerates, so the Pi's
/// udev rules and tools find the board as before.
const USB_VID_PID: UsbVidPid = UsbVidPid(0x2e8a, 0x000a);
/// Opening the port at this baud rate and closing it reboots into the USB bootloader (the
/// "1200 baud touch"), so the Pi can reflash without anyone pressing BOOTSEL.
const BOOTLOADER_BAUD: u32 = 1200;
/// Outgoing buffer: three ticks of telemetry (320 bytes each).
const TX_QUEUE_BYTES: usize = 1024;

#[hal::entry]
fn main() -> ! {
    let Some(mut pac) = pac::Peripherals::take() else {
        panic!("peripherals taken twice");
    };
    let mut watchdog = hal::Watchdog::new(pac.WATCHDOG);
    let Ok(clocks) = hal::clocks::init_clocks_and_plls(
        XOSC_HZ,
        pac.XOSC,
        pac.CLOCKS,
        pac.PLL_SYS,
        pac.PLL_USB,
        &mut pac.RESETS,
        &mut watchdog,
    ) else {
        panic!("clock setup failed");
    };
    let timer = hal::Timer::new(pac.TIMER, &mut pac.RESETS, &clocks);
    let sio = hal::Sio::new(pac.SIO);
    let pins = hal::gpio::Pins::new(
        pac.IO_BANK0,
        pac.PADS_BANK0,
        sio.gpio_bank0,
        &mut pac.RESETS,
    );

    // Motors: direction pins low and duty 0 before the PWM outputs connect.
    let mut pwm = hal::pwm::Slices::new(pac.PWM, &mut pac.RESETS).pwm1;
    pwm.set_div_int(1);
    pwm.set_top(PWM_TOP);
    pwm.enable();
    let dir_left = pins.gpio14.into_push_pull_output();
    let dir_right = pins.gpio15.into_push_pull_output();
    let _pwm_pins = (
        pwm.channel_a.output_to(pins.gpio2),
        pwm.channel_b.output_to(pins.gpio3),
    );

    // Encoders: one PIO block each, phases pulled up.
    let _encoder_pins = (
        pins.gpio6
            .into_pull_type::<PullUp>()
            .into_function::<FunctionPio0>(),
        pins.gpio7
            .into_pull_type::<PullUp>()
            .into_function::<FunctionPio0>(),
        pins.gpio8
            .into_pull_type::<PullUp>()
            .into_function::<FunctionPio1>(),
        pins.gpio9
            .into_pull_type::<PullUp>()
            .into_function::<FunctionPio1>(),
    );
    let (pio0, pio0_sm0, _, _, _) = pac.PIO0.split(&mut pac.RESETS);
    let (pio1, pio1_sm0, _, _, _) = pac.PIO1.split(&mut pac.RESETS);

    let mut board = Board {
        timer,
        pwm,
        dir_left,
        dir_right,
        encoder_left: QuadratureEncoder::start(pio0, pio0_sm0, 6),
        encoder_right: QuadratureEncoder::start(pio1, pio1_sm0, 8),
    };
    board.set_pwm([0.0; 2]);

    // USB: one CDC ACM port carries the protocol.
    let usb_bus = UsbBusAllocator::new(hal::usb::UsbBus::new(
        pac.USBCTRL_REGS,
        pac.USBCTRL_DPRAM,
        clocks.usb_clock,
        true,
        &mut pac.RESETS,
    ));
    let mut serial = SerialPort::new(&usb_bus);
    let strings = StringDescriptors::default()
        .manufacturer("botlab")
        .product("MBot control board")
        .serial_number("botlab-mbot");
    let Ok(builder) = UsbDeviceBuilder::new(&usb_bus, USB_VID_PID).strings(&[strings]) else {
        panic!("USB string descriptors");
    };
    let mut usb = builder.device_class(usbd_serial::USB_CLASS_CDC).build();

    // Calibration and gains arrive from the Pi (CALIBRATION topic 242, CONTROLLER_GAINS 240);
    // until then the feed-forward lines are zero and only the wheel PIDs drive.
    let mut firmware = Firmware::new(FirmwareConfig::default());
    let mut decoder = Decoder::new();
    let mut tx: TxQueue<TX_QUEUE_BYTES> = TxQueue::new();

    watchdog.start(WATCHDOG_TIMEOUT_MS.millis());
    let mut next_tick_us = board.now_us() + TICK_PERIOD_US;
    loop {
        watchdog.feed();

        if usb.poll(&mut [&mut serial]) {
            let mut rx = [0u8; 64];
            if let Ok(n) = serial.read(&mut rx) {
                let now_us = board.now_us();
                decoder.feed(&rx[..n], |msg| firmware.handle(&msg, now_us));
            }
        }
        if serial.line_coding().data_rate() == BOOTLOADER_BAUD && !serial.dtr() {
            board.set_pwm([0.0; 2]);
            hal::rom_data::reset_to_usb_boot(0, 0);
        }

        let now_us = board.now_us();
        if now_us >= next_tick_us {
            // Catch up at most one period: after a stall, restart the schedule from now.
            next_tick_us = if now_us - next_tick_us >= TICK_PERIOD_US {
                now_us + TICK_PERIOD_US
            } else {
                next_tick_us + TICK_PERIOD_US
            };
            if let Some(telemetry) = firmware.tick(&mut board) {
                for msg in &telemetry {
                    tx.push(msg);
                }
            }
            if let Some(echo) = firmware.take_echo(board.now_us()) {
                tx.push(&echo);
            }
        }

        if usb.state() == UsbDeviceState::Configured {
            if !tx.pending().is_empty() {
                // `WouldBlock` (the port's buffer is full) just leaves the bytes queued.
                if let Ok(n) = serial.write(tx.pending()) {
                    tx.consume(n);
                }
            }
        } else {
            tx.clear();
        }
    }
}
