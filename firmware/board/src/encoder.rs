//! Quadrature encoders counted by PIO state machines, widened to 64 bits in software.
//!
//! The PIO program is the table-driven decoder of Raspberry Pi's pico-examples
//! (`pio/quadrature_encoder`, BSD-3-Clause), the one the stock MBot firmware runs: it samples
//! both phases in a loop, jumps through a 16-entry table indexed by (previous phase bits, new
//! phase bits) to count up, down or not at all, and keeps pushing the signed 32-bit count in Y
//! to the RX FIFO without blocking. Every edge of both phases counts (×4 decoding), at up to
//! sysclk / 10 steps per second.

use rp2040_hal::pio::{
    Buffers, PIOBuilder, PIOExt, Rx, ShiftDirection, StateMachine, UninitStateMachine, PIO, SM0,
};

/// How many times to poll the RX FIFO for a fresh count before using the last one. One SM loop
/// is at most 10 PIO cycles, so a fresh count arrives within a few CPU polls.
const FRESH_COUNT_POLLS: u32 = 64;

/// One encoder on state machine 0 of its own PIO block.
///
/// The program jumps through a table, so it has to sit at PIO address 0; giving each encoder its
/// own PIO block (the RP2040 has two) avoids the HAL's `unsafe` program sharing.
pub struct QuadratureEncoder<P: PIOExt> {
    rx: Rx<(P, SM0)>,
    /// Kept so the running state machine and its block stay owned.
    _sm: StateMachine<(P, SM0), rp2040_hal::pio::Running>,
    _pio: PIO<P>,
    last_raw: u32,
    count: i64,
}

impl<P: PIOExt> QuadratureEncoder<P> {
    /// Installs the decoder and starts it on phases `pin_a` and `pin_a + 1` (already switched to
    /// the PIO function with pull-ups).
    pub fn start(mut pio: PIO<P>, sm: UninitStateMachine<(P, SM0)>, pin_a: u8) -> Self {
        let program = pio::pio_asm!(
            ".origin 0",
            // The jump table, indexed by (old A B, new A B). State 00:
            "    jmp update",    // 00 → 00
            "    jmp decrement", // 00 → 01
            "    jmp increment", // 00 → 10
            "    jmp update",    // 00 → 11 (skipped a step: ignore)
            // State 01:
            "    jmp increment", // 01 → 00
            "    jmp update",    // 01 → 01
            "    jmp update",    // 01 → 10
            "    jmp decrement", // 01 → 11
            // State 10:
            "    jmp decrement", // 10 → 00
            "    jmp update",    // 10 → 01
            "    jmp update",    // 10 → 10
            "    jmp increment", // 10 → 11
            // State 11: its last two entries are the actions themselves.
            "    jmp update",    // 11 → 00
            "    jmp increment", // 11 → 01
            "decrement:",
            // 11 → 10. A decrement whose target is the next address either way.
            "    jmp y--, update",
            ".wrap_target",
            "update:",
            // 11 → 11. Publish the count; PUSH also clears the ISR.
            "    mov isr, y",
            "    push noblock",
            // ISR = old phases (the low 2 bits kept in the OSR) then the new ones.
            "    out isr, 2",
            "    in pins, 2",
            "    mov osr, isr",
            "    mov pc, isr",
            "increment:",
            // PIO has no increment: negate, decrement, negate.
            "    mov y, ~y",
            "    jmp y--, increment_cont",
            "increment_cont:",
            "    mov y, ~y",
            ".wrap",
        );
        let installed = match pio.install(&program.program) {
            Ok(installed) => installed,
            // A fresh PIO block always has address 0 free.
            Err(_) => panic!("PIO address 0 taken"),
        };
        let (mut sm, rx, _tx) = PIOBuilder::from_installed_program(installed)
            .in_pin_base(pin_a)
            .in_shift_direction(ShiftDirection::Left)
            .out_shift_direction(ShiftDirection::Right)
            .buffers(Buffers::OnlyRx)
            .clock_divisor_fixed_point(1, 0)
            .build(sm);
        sm.set_pindirs([
            (pin_a, rp2040_hal::pio::PinDir::Input),
            (pin_a + 1, rp2040_hal::pio::PinDir::Input),
        ]);
        QuadratureEncoder {
            rx,
            _sm: sm.start(),
            _pio: pio,
            last_raw: 0,
            count: 0,
        }
    }

    /// The count since start, widened to 64 bits (call it at least once per 2³¹ counts: at the
    /// MBot's top speed that is hours).
    pub fn count(&mut self) -> i64 {
        // Drain the queued samples, then wait briefly for one taken after this call began.
        let mut raw = None;
        while let Some(sample) = self.rx.read() {
            raw = Some(sample);
        }
        for _ in 0..FRESH_COUNT_POLLS {
            if let Some(sample) = self.rx.read() {
                raw = Some(sample);
                break;
            }
        }
        if let Some(raw) = raw {
            // The state machine's counter is a wrapping i32: the difference of two readings is
            // right as long as fewer than 2³¹ counts passed between them.
            self.count += i64::from(raw.wrapping_sub(self.last_raw) as i32);
            self.last_raw = raw;
        }
        self.count
    }
}
