//! The outgoing side of the serial link: whole frames queue here and leave as fast as the USB
//! port takes them; when the host stops reading, new frames are dropped whole (never cut), so
//! the control loop never blocks and the host never sees a torn frame.

use mbot_firmware::protocol::{Message, MAX_FRAME};

/// A byte FIFO of whole protocol frames.
pub struct TxQueue<const N: usize> {
    buf: [u8; N],
    start: usize,
    end: usize,
}

impl<const N: usize> TxQueue<N> {
    /// An empty queue.
    pub const fn new() -> Self {
        TxQueue {
            buf: [0; N],
            start: 0,
            end: 0,
        }
    }

    /// Encodes `msg` and queues the frame; returns false (and queues nothing) when it does not
    /// fit.
    pub fn push(&mut self, msg: &Message) -> bool {
        let mut frame = [0; MAX_FRAME];
        let Ok(len) = msg.encode(&mut frame) else {
            return false;
        };
        if N - (self.end - self.start) < len {
            return false;
        }
        if N - self.end < len {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        self.buf[self.end..self.end + len].copy_from_slice(&frame[..len]);
        self.end += len;
        true
    }

    /// The bytes waiting to be sent.
    pub fn pending(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    /// Marks the first `n` pending bytes as sent.
    pub fn consume(&mut self, n: usize) {
        self.start = (self.start + n).min(self.end);
        if self.start == self.end {
            self.clear();
        }
    }

    /// Forgets everything queued (the host went away: stale telemetry is worthless).
    pub fn clear(&mut self) {
        self.start = 0;
        self.end = 0;
    }
}
