//! The streaming frame decoder: bytes in as they arrive, messages out, resynchronising after
//! garbage, bad headers and bad checksums and counting what it drops.

use super::{checksum, Message, ProtocolError, HEADER_LEN, MAX_FRAME, MAX_PAYLOAD, SYNC, VERSION};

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
    use crate::protocol::fixtures::{encode, every_topic};
    use crate::protocol::{payload_len, topic, Pose2D, Twist2D};
    use rand::{Rng, SeedableRng};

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
