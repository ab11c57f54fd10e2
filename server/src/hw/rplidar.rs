//! The Slamtec RPLidar A1/A2 serial protocol (PROTOCOLS.md §3), both ways: requests and
//! response descriptors, and a streaming decoder of SCAN measurement nodes that validates the
//! start-flag pair and the check bit, resynchronises after garbage, counts what it dropped and
//! assembles one [`LidarScan`] per rotation. The encoding half is the emulator's.

use robot_core::geometry::wrap_angle;
use robot_core::scan::{Beam, LidarScan};

/// Every request starts with this byte; every response descriptor with it and [`DESCRIPTOR_2`].
pub const SYNC: u8 = 0xA5;
/// The descriptor's second byte.
pub const DESCRIPTOR_2: u8 = 0x5A;

/// A request's command byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Command {
    /// Stop scanning (no response).
    Stop = 0x25,
    /// Reboot the core (no descriptor).
    Reset = 0x40,
    /// Start a scan.
    Scan = 0x20,
    /// Model, firmware, hardware and serial number.
    GetInfo = 0x50,
    /// Health status.
    GetHealth = 0x52,
    /// Motor speed (A2/A3; the A1's motor is switched by DTR).
    MotorPwm = 0xF0,
}

impl Command {
    /// The command of a byte, if it is one this driver speaks.
    pub fn from_byte(b: u8) -> Option<Self> {
        [
            Command::Stop,
            Command::Reset,
            Command::Scan,
            Command::GetInfo,
            Command::GetHealth,
            Command::MotorPwm,
        ]
        .into_iter()
        .find(|c| *c as u8 == b)
    }
}

/// A request without payload: `A5 cmd`.
pub fn request(command: Command) -> [u8; 2] {
    [SYNC, command as u8]
}

/// The motor-speed request: `A5 F0 02 pwm_lo pwm_hi checksum`, checksum the XOR of the rest.
pub fn motor_pwm_request(pwm: u16) -> [u8; 6] {
    let [lo, hi] = pwm.to_le_bytes();
    let mut r = [SYNC, Command::MotorPwm as u8, 2, lo, hi, 0];
    r[5] = r[..5].iter().fold(0, |a, b| a ^ b);
    r
}

/// Response data types.
pub mod data_type {
    /// SCAN's measurement nodes.
    pub const SCAN: u8 = 0x81;
    /// GET_INFO's answer.
    pub const INFO: u8 = 0x04;
    /// GET_HEALTH's answer.
    pub const HEALTH: u8 = 0x06;
}

/// A response descriptor: `A5 5A`, a u32 of length (low 30 bits) and send mode (high 2), the
/// data type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Descriptor {
    /// Bytes per answer (per node for SCAN).
    pub length: u32,
    /// 0 single answer, 1 a stream of them.
    pub mode: u8,
    /// See [`data_type`].
    pub data_type: u8,
}

impl Descriptor {
    /// The descriptor SCAN answers with.
    pub const SCAN: Descriptor = Descriptor {
        length: 5,
        mode: 1,
        data_type: data_type::SCAN,
    };
    /// GET_INFO's.
    pub const INFO: Descriptor = Descriptor {
        length: 20,
        mode: 0,
        data_type: data_type::INFO,
    };
    /// GET_HEALTH's.
    pub const HEALTH: Descriptor = Descriptor {
        length: 3,
        mode: 0,
        data_type: data_type::HEALTH,
    };

    /// Its 7 bytes.
    pub fn encode(&self) -> [u8; 7] {
        let word = (self.length & 0x3FFF_FFFF) | (u32::from(self.mode & 3) << 30);
        let [a, b, c, d] = word.to_le_bytes();
        [SYNC, DESCRIPTOR_2, a, b, c, d, self.data_type]
    }

    /// Parses 7 bytes; `None` without the `A5 5A` start.
    pub fn decode(bytes: &[u8; 7]) -> Option<Self> {
        if bytes[0] != SYNC || bytes[1] != DESCRIPTOR_2 {
            return None;
        }
        let word = u32::from_le_bytes([bytes[2], bytes[3], bytes[4], bytes[5]]);
        Some(Descriptor {
            length: word & 0x3FFF_FFFF,
            mode: (word >> 30) as u8,
            data_type: bytes[6],
        })
    }
}

/// GET_HEALTH's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// 0 good, 1 warning, 2 error (the core needs a RESET).
    pub status: u8,
    /// The device's error code.
    pub error_code: u16,
}

impl Health {
    /// Parses the 3 data bytes.
    pub fn decode(b: &[u8; 3]) -> Self {
        Health {
            status: b[0],
            error_code: u16::from_le_bytes([b[1], b[2]]),
        }
    }

    /// The 3 data bytes.
    pub fn encode(&self) -> [u8; 3] {
        let [lo, hi] = self.error_code.to_le_bytes();
        [self.status, lo, hi]
    }
}

/// GET_INFO's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Info {
    /// Model id.
    pub model: u8,
    /// Firmware version, minor then major.
    pub firmware: [u8; 2],
    /// Hardware version.
    pub hardware: u8,
    /// Serial number.
    pub serial: [u8; 16],
}

impl Info {
    /// Parses the 20 data bytes.
    pub fn decode(b: &[u8; 20]) -> Self {
        let mut serial = [0; 16];
        serial.copy_from_slice(&b[4..20]);
        Info {
            model: b[0],
            firmware: [b[1], b[2]],
            hardware: b[3],
            serial,
        }
    }

    /// The 20 data bytes.
    pub fn encode(&self) -> [u8; 20] {
        let mut b = [0; 20];
        b[..4].copy_from_slice(&[
            self.model,
            self.firmware[0],
            self.firmware[1],
            self.hardware,
        ]);
        b[4..].copy_from_slice(&self.serial);
        b
    }
}

/// One SCAN measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Node {
    /// The first sample of a new rotation.
    pub start: bool,
    /// Signal quality, 0…63.
    pub quality: u8,
    /// Angle, degrees clockwise seen from above, 0…360.
    pub angle_deg: f32,
    /// Distance, mm; 0 is no return.
    pub distance_mm: f32,
}

/// Bytes per SCAN node.
pub const NODE_LEN: usize = 5;

impl Node {
    /// A beam in the robot frame (counter-clockwise) as a node.
    pub fn from_beam(beam: &Beam, start: bool) -> Self {
        let deg = (-f64::from(beam.angle_rad)).to_degrees().rem_euclid(360.0);
        let has_return = beam.range_m.is_finite() && beam.range_m > 0.0;
        Node {
            start,
            quality: if has_return { 47 } else { 0 },
            angle_deg: deg as f32,
            distance_mm: if has_return {
                beam.range_m * 1000.0
            } else {
                0.0
            },
        }
    }

    /// Its 5 bytes.
    pub fn encode(&self) -> [u8; NODE_LEN] {
        let s = u8::from(self.start);
        let b0 = (self.quality.min(63) << 2) | ((1 - s) << 1) | s;
        let angle_q6 =
            ((self.angle_deg.rem_euclid(360.0) * 64.0).round() as u32 % (360 * 64)) as u16;
        let [a0, a1] = ((angle_q6 << 1) | 1).to_le_bytes();
        let distance_q2 = (self.distance_mm * 4.0)
            .round()
            .clamp(0.0, f32::from(u16::MAX)) as u16;
        let [d0, d1] = distance_q2.to_le_bytes();
        [b0, a0, a1, d0, d1]
    }

    /// Parses 5 bytes; `None` when the start-flag pair or the check bit is wrong.
    pub fn decode(b: &[u8; NODE_LEN]) -> Option<Self> {
        let start = b[0] & 1 == 1;
        let not_start = b[0] & 2 == 2;
        if start == not_start || b[1] & 1 != 1 {
            return None;
        }
        let angle_q6 = u16::from_le_bytes([b[1], b[2]]) >> 1;
        let distance_q2 = u16::from_le_bytes([b[3], b[4]]);
        Some(Node {
            start,
            quality: b[0] >> 2,
            angle_deg: f32::from(angle_q6) / 64.0,
            distance_mm: f32::from(distance_q2) / 4.0,
        })
    }

    /// The beam in the robot frame: counter-clockwise, metres.
    pub fn beam(&self, time_us: i64) -> Beam {
        Beam {
            range_m: self.distance_mm / 1000.0,
            angle_rad: wrap_angle(-f64::from(self.angle_deg).to_radians()) as f32,
            time_us,
        }
    }
}

/// What the scan decoder has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScanStats {
    /// Valid nodes.
    pub nodes: u64,
    /// Bytes skipped to find valid nodes again.
    pub garbage_bytes: u64,
    /// Places where the stream stopped decoding (a bad flag pair or check bit, an angle of
    /// 360° or more) and was resynchronised.
    pub bad_nodes: u64,
    /// Rotations completed.
    pub rotations: u64,
    /// Rotations dropped for holding more than [`MAX_ROTATION_NODES`] nodes: the angle never
    /// wrapped round, which only a faulty lidar sends.
    pub overlong_rotations: u64,
}

/// Valid nodes in a row, each a small step of angle on from the last, that must follow a skip
/// before any of them counts: a window of random bytes passes the start-flag and check-bit
/// tests one time in four.
const RESYNC_NODES: usize = 3;
/// The largest angle step between neighbouring nodes that resynchronising accepts, degrees
/// (an A1 or A2 samples every 0.5–2°).
const RESYNC_STEP_DEG: f32 = 10.0;
/// A rotation with fewer beams is what a burst of garbage left, not a scan.
const MIN_BEAMS: usize = 50;
/// A rotation with more nodes is dropped: the fastest RPLidars (S3: 32 k samples/s at 10 Hz)
/// send about 3200, and a stream whose angle never wraps must not grow without bound.
pub const MAX_ROTATION_NODES: usize = 8192;

/// The SCAN stream decoder: bytes in, rotations out. Rotations are cut where the angle wraps
/// around, so a start flag that garbage forged or ate neither cuts one short nor merges two.
#[derive(Debug, Clone)]
pub struct ScanDecoder {
    pending: Vec<u8>,
    /// In step with the node boundaries (the stream may start in the middle of a node).
    synced: bool,
    /// The largest angle in the rotation being collected, degrees clockwise.
    rotation_max_deg: f32,
    /// The rotation being collected; `None` until the first start flag.
    rotation: Option<Vec<Beam>>,
    stats: ScanStats,
    max_range_m: f32,
    /// Arrival time of the previous chunk, for stamping the nodes of the next one.
    last_chunk_us: Option<i64>,
}

impl ScanDecoder {
    /// A decoder whose scans report `max_range_m`.
    pub fn new(max_range_m: f32) -> Self {
        ScanDecoder {
            pending: Vec::with_capacity(64),
            synced: false,
            rotation_max_deg: 0.0,
            rotation: None,
            stats: ScanStats::default(),
            max_range_m,
            last_chunk_us: None,
        }
    }

    /// Counts so far.
    pub fn stats(&self) -> ScanStats {
        self.stats
    }

    /// Feeds bytes that arrived at `time_us`; calls `on_scan` with each rotation completed.
    /// The nodes of a chunk are spread evenly over the time since the previous chunk: the
    /// lidar measured them one after the other while they were on their way.
    pub fn feed(&mut self, bytes: &[u8], time_us: i64, mut on_scan: impl FnMut(LidarScan)) {
        self.pending.extend_from_slice(bytes);
        let mut nodes = Vec::with_capacity(self.pending.len() / NODE_LEN);
        let node_at = |bytes: &[u8], at: usize| {
            let mut raw = [0; NODE_LEN];
            raw.copy_from_slice(&bytes[at..at + NODE_LEN]);
            Node::decode(&raw).filter(|n| n.angle_deg < 360.0)
        };
        let mut at = 0;
        while self.pending.len() - at >= NODE_LEN {
            if !self.synced {
                if self.pending.len() - at < RESYNC_NODES * NODE_LEN {
                    break;
                }
                let run: Option<Vec<Node>> = (0..RESYNC_NODES)
                    .map(|k| node_at(&self.pending, at + k * NODE_LEN))
                    .collect();
                let steady = run.is_some_and(|run| {
                    run.windows(2).all(|w| {
                        let step = (w[1].angle_deg - w[0].angle_deg).rem_euclid(360.0);
                        step > 0.0 && step < RESYNC_STEP_DEG
                    })
                });
                if steady {
                    self.synced = true;
                } else {
                    self.stats.garbage_bytes += 1;
                    at += 1;
                    continue;
                }
            }
            match node_at(&self.pending, at) {
                Some(node) => {
                    nodes.push(node);
                    at += NODE_LEN;
                }
                None => {
                    self.stats.bad_nodes += 1;
                    self.synced = false;
                }
            }
        }
        self.pending.drain(..at);
        let from_us = self.last_chunk_us.unwrap_or(time_us).min(time_us);
        self.last_chunk_us = Some(time_us);
        let n = nodes.len() as i64;
        for (k, node) in nodes.into_iter().enumerate() {
            self.stats.nodes += 1;
            let t = from_us + (time_us - from_us) * (k as i64 + 1) / n.max(1);
            // A rotation ends where the angle wraps around: flagged there by the lidar, and
            // also where garbage ate the flagged node. The first one starts at a flag.
            let new_rotation = match self.rotation {
                None => node.start,
                Some(_) => self.rotation_max_deg > 270.0 && node.angle_deg < 90.0,
            };
            if new_rotation {
                self.rotation_max_deg = 0.0;
                if let Some(beams) = self.rotation.take() {
                    if beams.len() >= MIN_BEAMS {
                        self.stats.rotations += 1;
                        on_scan(LidarScan {
                            time_us: beams[0].time_us,
                            beams,
                            max_range_m: self.max_range_m,
                        });
                    }
                }
                self.rotation = Some(Vec::with_capacity(512));
            }
            if self
                .rotation
                .as_ref()
                .is_some_and(|r| r.len() >= MAX_ROTATION_NODES)
            {
                self.stats.overlong_rotations += 1;
                self.rotation = None;
            }
            if let Some(r) = &mut self.rotation {
                r.push(node.beam(t));
                self.rotation_max_deg = self.rotation_max_deg.max(node.angle_deg);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    fn rotation_bytes(beams: usize, range_m: f32) -> Vec<u8> {
        (0..beams)
            .flat_map(|k| {
                let beam = Beam {
                    range_m: if k % 10 == 3 { 0.0 } else { range_m },
                    angle_rad: wrap_angle(-std::f64::consts::TAU * k as f64 / beams as f64) as f32,
                    time_us: 0,
                };
                Node::from_beam(&beam, k == 0).encode()
            })
            .collect()
    }

    #[test]
    fn a_node_encodes_and_decodes_to_the_same_beam_in_the_robot_frame() {
        let beam = Beam {
            range_m: 1.234,
            angle_rad: 0.5,
            time_us: 7,
        };
        let bytes = Node::from_beam(&beam, true).encode();
        assert_eq!(bytes[0] & 3, 0b01, "S = 1, !S = 0");
        assert_eq!(bytes[1] & 1, 1, "check bit");
        let node = Node::decode(&bytes).expect("valid");
        // Counter-clockwise 0.5 rad is clockwise 360° − 28.6°.
        assert!((node.angle_deg - (360.0 - 0.5f32.to_degrees())).abs() < 1.0 / 64.0);
        let back = node.beam(7);
        assert!((back.angle_rad - 0.5).abs() < 1e-3, "{back:?}");
        assert!((back.range_m - 1.234).abs() < 0.001, "{back:?}");
    }

    #[test]
    fn nodes_with_equal_start_bits_or_no_check_bit_are_rejected() {
        let good = Node::from_beam(
            &Beam {
                range_m: 1.0,
                angle_rad: 0.0,
                time_us: 0,
            },
            false,
        )
        .encode();
        let mut both = good;
        both[0] |= 3;
        assert_eq!(Node::decode(&both), None);
        let mut neither = good;
        neither[0] &= !3;
        assert_eq!(Node::decode(&neither), None);
        let mut no_check = good;
        no_check[1] &= !1;
        assert_eq!(Node::decode(&no_check), None);
    }

    #[test]
    fn descriptors_and_the_motor_request_have_the_documented_bytes() {
        assert_eq!(
            Descriptor::SCAN.encode(),
            [0xA5, 0x5A, 0x05, 0x00, 0x00, 0x40, 0x81]
        );
        assert_eq!(
            Descriptor::decode(&Descriptor::HEALTH.encode()),
            Some(Descriptor::HEALTH)
        );
        let r = motor_pwm_request(660);
        assert_eq!(&r[..5], &[0xA5, 0xF0, 0x02, 0x94, 0x02]);
        assert_eq!(r[5], 0xA5 ^ 0xF0 ^ 0x02 ^ 0x94 ^ 0x02);
    }

    #[test]
    fn one_scan_per_rotation_from_the_first_start_flag_with_stamps_spread_over_the_chunk() {
        let mut d = ScanDecoder::new(12.0);
        let mut scans = Vec::new();
        // Half a rotation before the first start flag is dropped.
        let first = rotation_bytes(360, 2.0);
        d.feed(&first[180 * NODE_LEN..], 0, |s| scans.push(s));
        for r in 0..3 {
            d.feed(&rotation_bytes(360, 2.0), (r + 1) * 125_000, |s| {
                scans.push(s)
            });
        }
        assert_eq!(scans.len(), 2, "the third rotation is still open");
        let s = &scans[1];
        assert_eq!(s.beams.len(), 360);
        let (from, to) = s.time_span_us();
        assert!(from > 125_000 && to == 250_000, "{from}..{to}");
        assert!(s.beams.windows(2).all(|w| w[0].time_us < w[1].time_us));
        assert_eq!(s.beams.iter().filter(|b| !s.is_return(b)).count(), 36);
        assert!((s.beams[90].angle_rad + std::f32::consts::FRAC_PI_2).abs() < 1e-3);
        assert_eq!(d.stats().garbage_bytes, 0);
    }

    #[test]
    fn random_garbage_forges_no_rotation_and_costs_at_most_a_few_beams() {
        let mut rng = StdRng::seed_from_u64(11);
        let mut bytes = Vec::new();
        for _ in 0..20 {
            let rotation = rotation_bytes(360, 1.5);
            for part in rotation.chunks(600) {
                bytes.extend_from_slice(part);
                bytes.extend((0..rng.random_range(1..40)).map(|_| rng.random::<u8>()));
            }
        }
        let mut d = ScanDecoder::new(12.0);
        let mut scans = Vec::new();
        for (k, chunk) in bytes.chunks(64).enumerate() {
            d.feed(chunk, k as i64 * 1000, |s| scans.push(s));
        }
        assert_eq!(scans.len(), 19, "{:?}", d.stats());
        for s in &scans {
            assert!(
                (350..=366).contains(&s.beams.len()),
                "{} beams: {:?}",
                s.beams.len(),
                d.stats()
            );
        }
    }

    #[test]
    fn garbage_between_nodes_is_skipped_and_counted_without_losing_the_stream() {
        let mut rng = StdRng::seed_from_u64(3);
        let mut bytes = Vec::new();
        for _ in 0..4 {
            let rotation = rotation_bytes(360, 1.5);
            bytes.extend_from_slice(&rotation[..900]);
            // Bytes that can never start a node: S and !S equal.
            bytes.extend((0..17).map(|_| (rng.random::<u8>() & !3) | 3));
            bytes.extend_from_slice(&rotation[900..]);
        }
        let mut d = ScanDecoder::new(12.0);
        let mut scans = Vec::new();
        for (k, chunk) in bytes.chunks(97).enumerate() {
            d.feed(chunk, k as i64 * 1000, |s| scans.push(s));
        }
        assert_eq!(scans.len(), 3);
        assert!(scans.iter().all(|s| s.beams.len() == 360));
        assert!(d.stats().garbage_bytes >= 4 * 17, "{:?}", d.stats());
    }

    #[test]
    fn a_rotation_whose_angle_never_wraps_is_dropped_at_its_bound() {
        let mut decoder = ScanDecoder::new(12.0);
        let nodes = 3 * MAX_ROTATION_NODES;
        let bytes: Vec<u8> = (0..nodes)
            .flat_map(|k| {
                let beam = Beam {
                    range_m: 1.0,
                    // Round and round between 0° and 180°, never past 270°.
                    angle_rad: -((k % 1800) as f32 * 0.1).to_radians(),
                    time_us: 0,
                };
                Node::from_beam(&beam, k == 0).encode()
            })
            .collect();
        let mut scans = 0;
        decoder.feed(&bytes, 1_000_000, |_| scans += 1);
        assert_eq!(scans, 0);
        assert!(decoder.stats().overlong_rotations >= 1);
        assert!(decoder.rotation.as_ref().map_or(0, Vec::len) <= MAX_ROTATION_NODES);
    }
}
