//! LCM event logs (the course robots' recordings) and the messages in them.
//!
//! A log is a sequence of events: sync word `0xEDA1DA01`, event number, timestamp (µs),
//! channel length, data length, channel, data; all big-endian. A message's data is its type's
//! fingerprint (u64) and then its fields in declaration order, big-endian, arrays as their
//! elements.

use thiserror::Error;

/// The word every event starts with.
pub const SYNC: u32 = 0xEDA1_DA01;

/// Bytes of an event before its channel name.
const HEADER_LEN: usize = 28;

/// Longest channel name accepted; LCM's own reader rejects names this long (a corrupt
/// length, not a name).
pub const MAX_CHANNEL_LEN: usize = 1000;

/// Why a log or a message could not be read.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LcmError {
    /// An event does not start with [`SYNC`].
    #[error("bad sync word {found:#010x} at byte {offset} (expected {SYNC:#010x})")]
    BadSync {
        /// Where the event should start.
        offset: usize,
        /// The word found there.
        found: u32,
    },
    /// A channel length that no event can have.
    #[error("event at byte {offset}: impossible channel length {length}")]
    BadChannelLength {
        /// Where the event starts.
        offset: usize,
        /// The length in the header.
        length: i32,
    },
    /// A negative data length.
    #[error("event at byte {offset}: impossible data length {length}")]
    BadDataLength {
        /// Where the event starts.
        offset: usize,
        /// The length in the header.
        length: i32,
    },
    /// The channel name is not UTF-8.
    #[error("event at byte {offset}: channel name is not UTF-8")]
    ChannelNotUtf8 {
        /// Where the event starts.
        offset: usize,
    },
    /// The message is of another type (or another version of the type).
    #[error("{type_name}: fingerprint {found:#018x}, expected {expected:#018x}")]
    Fingerprint {
        /// The type decoded.
        type_name: &'static str,
        /// Its fingerprint.
        expected: u64,
        /// The data's fingerprint.
        found: u64,
    },
    /// The data ends before the message does.
    #[error("{type_name}: message needs {needed} bytes, data has {available}")]
    TruncatedMessage {
        /// The type decoded.
        type_name: &'static str,
        /// Bytes needed up to the field being read.
        needed: usize,
        /// Bytes in the data.
        available: usize,
    },
    /// An array length field is negative.
    #[error("{type_name}: array length {field} is negative ({value})")]
    NegativeLength {
        /// The type decoded.
        type_name: &'static str,
        /// The length field.
        field: &'static str,
        /// Its value.
        value: i64,
    },
    /// Bytes follow the last field: the layout is not the one the fingerprint promises.
    #[error("{type_name}: {extra} bytes after the message")]
    TrailingBytes {
        /// The type decoded.
        type_name: &'static str,
        /// Bytes left over.
        extra: usize,
    },
}

/// One event of a log, borrowing from the log's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event<'a> {
    /// The logger's event counter.
    pub number: i64,
    /// When the logger received the message, µs.
    pub time_us: i64,
    /// The channel it was published on.
    pub channel: &'a str,
    /// The encoded message.
    pub data: &'a [u8],
    /// Byte offset of the event in the log (for error messages).
    pub offset: usize,
}

/// Iterator over a log's events. Stops after the first error; a last event cut short (a log
/// whose recording was interrupted) is skipped and reported by [`EventReader::truncated_tail`].
#[derive(Debug, Clone)]
pub struct EventReader<'a> {
    bytes: &'a [u8],
    offset: usize,
    truncated_tail: Option<usize>,
    done: bool,
}

impl<'a> EventReader<'a> {
    /// A reader of the events in `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            offset: 0,
            truncated_tail: None,
            done: false,
        }
    }

    /// Offset of a last event cut short, once the iterator has reached it.
    pub fn truncated_tail(&self) -> Option<usize> {
        self.truncated_tail
    }

    fn read_event(&mut self) -> Result<Option<Event<'a>>, LcmError> {
        let offset = self.offset;
        let rest = self.bytes.get(offset..).unwrap_or_default();
        if rest.is_empty() {
            return Ok(None);
        }
        let Some(sync) = be_u32(rest, 0) else {
            // Fewer bytes than a sync word: an interrupted write.
            self.truncated_tail = Some(offset);
            return Ok(None);
        };
        if sync != SYNC {
            return Err(LcmError::BadSync {
                offset,
                found: sync,
            });
        }
        let header = (
            be_u64(rest, 4),
            be_u64(rest, 12),
            be_u32(rest, 20),
            be_u32(rest, 24),
        );
        let (Some(number), Some(time), Some(channel_len), Some(data_len)) = header else {
            self.truncated_tail = Some(offset);
            return Ok(None);
        };
        let (channel_len, data_len) = (channel_len as i32, data_len as i32);
        if channel_len <= 0 || channel_len as usize >= MAX_CHANNEL_LEN {
            return Err(LcmError::BadChannelLength {
                offset,
                length: channel_len,
            });
        }
        if data_len < 0 {
            return Err(LcmError::BadDataLength {
                offset,
                length: data_len,
            });
        }
        let channel_end = HEADER_LEN + channel_len as usize;
        let end = channel_end + data_len as usize;
        let (Some(channel), Some(data)) = (
            rest.get(HEADER_LEN..channel_end),
            rest.get(channel_end..end),
        ) else {
            self.truncated_tail = Some(offset);
            return Ok(None);
        };
        let channel =
            std::str::from_utf8(channel).map_err(|_| LcmError::ChannelNotUtf8 { offset })?;
        self.offset = offset + end;
        Ok(Some(Event {
            number: number as i64,
            time_us: time as i64,
            channel,
            data,
            offset,
        }))
    }
}

impl<'a> Iterator for EventReader<'a> {
    type Item = Result<Event<'a>, LcmError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let result = self.read_event().transpose();
        if !matches!(result, Some(Ok(_))) {
            self.done = true;
        }
        result
    }
}

impl std::iter::FusedIterator for EventReader<'_> {}

/// How many events a log has on one channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelCount {
    /// The channel.
    pub name: String,
    /// Events on it.
    pub count: usize,
    /// Fingerprint of its first message (`None` when shorter than 8 bytes).
    pub fingerprint: Option<u64>,
}

/// The channels of a log, in order of first appearance, with their event counts.
pub fn channel_counts(bytes: &[u8]) -> Result<Vec<ChannelCount>, LcmError> {
    let mut counts = Vec::new();
    for event in EventReader::new(bytes) {
        tally(&mut counts, &event?);
    }
    Ok(counts)
}

/// Counts one event into `counts`.
pub(crate) fn tally(counts: &mut Vec<ChannelCount>, event: &Event<'_>) {
    match counts.iter_mut().find(|c| c.name == event.channel) {
        Some(c) => c.count += 1,
        None => counts.push(ChannelCount {
            name: event.channel.to_owned(),
            count: 1,
            fingerprint: be_u64(event.data, 0),
        }),
    }
}

fn be_u32(bytes: &[u8], at: usize) -> Option<u32> {
    let b: [u8; 4] = bytes.get(at..at + 4)?.try_into().ok()?;
    Some(u32::from_be_bytes(b))
}

fn be_u64(bytes: &[u8], at: usize) -> Option<u64> {
    let b: [u8; 8] = bytes.get(at..at + 8)?.try_into().ok()?;
    Some(u64::from_be_bytes(b))
}

// ---------------------------------------------------------------------------------------------
// Type descriptions and fingerprints

/// The type of a struct member.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemberType {
    /// A primitive, by its LCM name (`int64_t`, `float`, …).
    Primitive(&'static str),
    /// A nested struct.
    Struct(&'static LcmType),
}

/// A struct member: type, name, and array dimensions (each a number or the name of an
/// earlier length field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Member {
    /// Its type.
    pub ty: MemberType,
    /// Its name.
    pub name: &'static str,
    /// Array dimensions, outermost first; empty for a scalar.
    pub dims: &'static [&'static str],
}

/// An LCM struct type, as much of its schema as the fingerprint depends on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LcmType {
    /// The struct's name (not part of the fingerprint).
    pub name: &'static str,
    /// Members in declaration order.
    pub members: &'static [Member],
}

impl LcmType {
    /// The fingerprint that starts every encoded message of this type (lcm-gen's rule).
    pub fn fingerprint(&self) -> u64 {
        self.hash_recursive(&mut Vec::new())
    }

    /// lcm-gen's base hash: member names, primitive type names and dimensions, but not the
    /// struct's name, so renaming a type keeps its messages readable.
    pub fn base_hash(&self) -> u64 {
        let mut v: i64 = 0x1234_5678;
        for m in self.members {
            v = hash_string(v, m.name);
            if let MemberType::Primitive(t) = m.ty {
                v = hash_string(v, t);
            }
            v = hash_update(v, m.dims.len() as u8);
            for dim in m.dims {
                let constant = dim.bytes().all(|b| b.is_ascii_digit());
                v = hash_update(v, if constant { 0 } else { 1 });
                v = hash_string(v, dim);
            }
        }
        v as u64
    }

    /// The base hash plus the nested structs' hashes, rotated left by one; a type already
    /// being hashed further up contributes 0 (lcm-gen's cycle rule).
    fn hash_recursive(&self, parents: &mut Vec<&'static str>) -> u64 {
        // By name: a const's copies need not share an address.
        if parents.contains(&self.name) {
            return 0;
        }
        parents.push(self.name);
        let mut hash = self.base_hash();
        for m in self.members {
            if let MemberType::Struct(t) = m.ty {
                hash = hash.wrapping_add(t.hash_recursive(parents));
            }
        }
        parents.pop();
        hash.rotate_left(1)
    }
}

fn hash_update(v: i64, c: u8) -> i64 {
    // lcm-gen adds a C `char`: signed.
    ((v << 8) ^ (v >> 55)).wrapping_add(i64::from(c as i8))
}

fn hash_string(v: i64, s: &str) -> i64 {
    s.bytes().fold(hash_update(v, s.len() as u8), hash_update)
}

/// Schemas of the course's message types (`tests/data/lcm/types-*`).
pub mod types {
    use super::{LcmType, Member, MemberType};

    const fn scalar(ty: &'static str, name: &'static str) -> Member {
        Member {
            ty: MemberType::Primitive(ty),
            name,
            dims: &[],
        }
    }

    const fn array(ty: &'static str, name: &'static str, dims: &'static [&'static str]) -> Member {
        Member {
            ty: MemberType::Primitive(ty),
            name,
            dims,
        }
    }

    /// `pose_xyt_t` (2015, 2018); also the 2018 `odometry_t` and `pose2D_t`, which have the
    /// same members and so the same fingerprint.
    pub const POSE_XYT_T: LcmType = LcmType {
        name: "pose_xyt_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "x"),
            scalar("float", "y"),
            scalar("float", "theta"),
        ],
    };

    /// `lidar_t` (2018); also the 2015 `rplidar_laser_t` (same members).
    pub const LIDAR_T: LcmType = LcmType {
        name: "lidar_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int32_t", "num_ranges"),
            array("float", "ranges", &["num_ranges"]),
            array("float", "thetas", &["num_ranges"]),
            array("int64_t", "times", &["num_ranges"]),
            array("float", "intensities", &["num_ranges"]),
        ],
    };

    /// `odometry_t` of 2015 (pose, wheel distances and speeds).
    pub const ODOMETRY_2015_T: LcmType = LcmType {
        name: "odometry_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "x"),
            scalar("float", "y"),
            scalar("float", "theta"),
            scalar("float", "total_left_distance"),
            scalar("float", "total_right_distance"),
            scalar("float", "wheelbase"),
            scalar("float", "left_wheel_speed"),
            scalar("float", "right_wheel_speed"),
        ],
    };

    /// `mbot_encoder_t` as the 2018 logs hold it: the deltas are `int16_t`, not the
    /// `int64_t` of the bundled `.lcm` file (whose fingerprint no log matches).
    pub const MBOT_ENCODER_T: LcmType = LcmType {
        name: "mbot_encoder_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int64_t", "leftticks"),
            scalar("int64_t", "rightticks"),
            scalar("int16_t", "left_delta"),
            scalar("int16_t", "right_delta"),
        ],
    };

    /// `mbot_encoder_t` as the bundled 2018 `.lcm` file declares it (not what was logged).
    pub const MBOT_ENCODER_T_SCHEMA_FILE: LcmType = LcmType {
        name: "mbot_encoder_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int64_t", "leftticks"),
            scalar("int64_t", "rightticks"),
            scalar("int64_t", "left_delta"),
            scalar("int64_t", "right_delta"),
        ],
    };

    /// `maebot_encoders_t` (2015).
    pub const MAEBOT_ENCODERS_T: LcmType = LcmType {
        name: "maebot_encoders_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int32_t", "left_ticks_total"),
            scalar("int32_t", "right_ticks_total"),
        ],
    };

    /// `occupancy_grid_t` (2018): the SLAM map.
    pub const OCCUPANCY_GRID_T: LcmType = LcmType {
        name: "occupancy_grid_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "origin_x"),
            scalar("float", "origin_y"),
            scalar("float", "meters_per_cell"),
            scalar("int32_t", "width"),
            scalar("int32_t", "height"),
            scalar("int32_t", "num_cells"),
            array("int8_t", "cells", &["num_cells"]),
        ],
    };

    /// `mbot_imu_t` (2018); fingerprint only.
    pub const MBOT_IMU_T: LcmType = LcmType {
        name: "mbot_imu_t",
        members: &[
            scalar("int64_t", "utime"),
            array("float", "gyro", &["3"]),
            array("float", "accel", &["3"]),
            array("float", "mag", &["3"]),
            array("float", "tb_angles", &["3"]),
            scalar("float", "temp"),
        ],
    };

    /// `maebot_imu_t` (2015); fingerprint only.
    pub const MAEBOT_IMU_T: LcmType = LcmType {
        name: "maebot_imu_t",
        members: &[
            scalar("int64_t", "utime"),
            array("double", "raw_acceleration", &["3"]),
            array("double", "raw_angular_velocity", &["3"]),
            array("double", "raw_orientation", &["3"]),
        ],
    };

    /// `mbot_motor_command_t` (2018); fingerprint only.
    pub const MBOT_MOTOR_COMMAND_T: LcmType = LcmType {
        name: "mbot_motor_command_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("float", "trans_v"),
            scalar("float", "angular_v"),
        ],
    };

    /// `timestamp_t` (2018); fingerprint only.
    pub const TIMESTAMP_T: LcmType = LcmType {
        name: "timestamp_t",
        members: &[scalar("int64_t", "utime")],
    };

    /// `particle_t` (2018): nests `pose_xyt_t` twice; fingerprint only.
    pub const PARTICLE_T: LcmType = LcmType {
        name: "particle_t",
        members: &[
            Member {
                ty: MemberType::Struct(&POSE_XYT_T),
                name: "pose",
                dims: &[],
            },
            Member {
                ty: MemberType::Struct(&POSE_XYT_T),
                name: "parent_pose",
                dims: &[],
            },
            scalar("double", "weight"),
        ],
    };

    /// `particles_t` (2018): an array of `particle_t`; fingerprint only.
    pub const PARTICLES_T: LcmType = LcmType {
        name: "particles_t",
        members: &[
            scalar("int64_t", "utime"),
            scalar("int32_t", "num_particles"),
            Member {
                ty: MemberType::Struct(&PARTICLE_T),
                name: "particles",
                dims: &["num_particles"],
            },
        ],
    };
}

// ---------------------------------------------------------------------------------------------
// Messages

/// A message type this module decodes.
pub trait LcmMessage: Sized {
    /// Its schema.
    const TYPE: &'static LcmType;

    /// Decodes one message's data, checking the fingerprint and that nothing is left over.
    fn decode(data: &[u8]) -> Result<Self, LcmError>;
}

/// Bounds-checked big-endian reading of one message.
struct Decoder<'a> {
    data: &'a [u8],
    pos: usize,
    ty: &'static LcmType,
}

impl<'a> Decoder<'a> {
    fn new(data: &'a [u8], ty: &'static LcmType) -> Result<Self, LcmError> {
        let mut d = Decoder { data, pos: 0, ty };
        let found = u64::from_be_bytes(d.take()?);
        let expected = ty.fingerprint();
        if found != expected {
            return Err(LcmError::Fingerprint {
                type_name: ty.name,
                expected,
                found,
            });
        }
        Ok(d)
    }

    fn truncated(&self, needed: usize) -> LcmError {
        LcmError::TruncatedMessage {
            type_name: self.ty.name,
            needed,
            available: self.data.len(),
        }
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8], LcmError> {
        let end = self.pos.checked_add(n).ok_or(self.truncated(usize::MAX))?;
        let b = self.data.get(self.pos..end).ok_or(self.truncated(end))?;
        self.pos = end;
        Ok(b)
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], LcmError> {
        let b = self.bytes(N)?;
        b.try_into().map_err(|_| self.truncated(self.pos))
    }

    fn i8(&mut self) -> Result<i8, LcmError> {
        Ok(i8::from_be_bytes(self.take()?))
    }
    fn i16(&mut self) -> Result<i16, LcmError> {
        Ok(i16::from_be_bytes(self.take()?))
    }
    fn i32(&mut self) -> Result<i32, LcmError> {
        Ok(i32::from_be_bytes(self.take()?))
    }
    fn i64(&mut self) -> Result<i64, LcmError> {
        Ok(i64::from_be_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32, LcmError> {
        Ok(f32::from_be_bytes(self.take()?))
    }

    /// A length field as a count.
    fn length(&mut self, field: &'static str) -> Result<usize, LcmError> {
        let value = self.i32()?;
        usize::try_from(value).map_err(|_| LcmError::NegativeLength {
            type_name: self.ty.name,
            field,
            value: i64::from(value),
        })
    }

    /// `n` elements of `size` bytes each; checks the length before allocating, so a corrupt
    /// count cannot ask for gigabytes.
    fn array<T>(
        &mut self,
        n: usize,
        size: usize,
        mut element: impl FnMut(&mut Self) -> Result<T, LcmError>,
    ) -> Result<Vec<T>, LcmError> {
        let needed = n
            .checked_mul(size)
            .and_then(|b| b.checked_add(self.pos))
            .ok_or(self.truncated(usize::MAX))?;
        if needed > self.data.len() {
            return Err(self.truncated(needed));
        }
        (0..n).map(|_| element(self)).collect()
    }

    fn finish(self) -> Result<(), LcmError> {
        let extra = self.data.len().saturating_sub(self.pos);
        if extra > 0 {
            return Err(LcmError::TrailingBytes {
                type_name: self.ty.name,
                extra,
            });
        }
        Ok(())
    }
}

/// `lidar_t` / `rplidar_laser_t`: one lidar rotation, parallel arrays per beam.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarMsg {
    /// Message time, µs.
    pub utime: i64,
    /// Ranges, metres.
    pub ranges: Vec<f32>,
    /// Beam angles, radians, in the sensor's own sense of rotation.
    pub thetas: Vec<f32>,
    /// Beam times, µs.
    pub times: Vec<i64>,
    /// Intensities, unitless.
    pub intensities: Vec<f32>,
}

impl LcmMessage for LidarMsg {
    const TYPE: &'static LcmType = &types::LIDAR_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let utime = d.i64()?;
        let n = d.length("num_ranges")?;
        let msg = LidarMsg {
            utime,
            ranges: d.array(n, 4, Decoder::f32)?,
            thetas: d.array(n, 4, Decoder::f32)?,
            times: d.array(n, 8, Decoder::i64)?,
            intensities: d.array(n, 4, Decoder::f32)?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `pose_xyt_t`, the 2018 `odometry_t` and `pose2D_t`: a stamped planar pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseXytMsg {
    /// µs.
    pub utime: i64,
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Radians.
    pub theta: f32,
}

impl LcmMessage for PoseXytMsg {
    const TYPE: &'static LcmType = &types::POSE_XYT_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = PoseXytMsg {
            utime: d.i64()?,
            x: d.f32()?,
            y: d.f32()?,
            theta: d.f32()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// The 2015 `odometry_t`: pose plus wheel odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry2015Msg {
    /// µs.
    pub utime: i64,
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Radians.
    pub theta: f32,
    /// Metres.
    pub total_left_distance: f32,
    /// Metres.
    pub total_right_distance: f32,
    /// Metres.
    pub wheelbase: f32,
    /// m/s.
    pub left_wheel_speed: f32,
    /// m/s.
    pub right_wheel_speed: f32,
}

impl LcmMessage for Odometry2015Msg {
    const TYPE: &'static LcmType = &types::ODOMETRY_2015_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = Odometry2015Msg {
            utime: d.i64()?,
            x: d.f32()?,
            y: d.f32()?,
            theta: d.f32()?,
            total_left_distance: d.f32()?,
            total_right_distance: d.f32()?,
            wheelbase: d.f32()?,
            left_wheel_speed: d.f32()?,
            right_wheel_speed: d.f32()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `mbot_encoder_t` (2018, as logged): tick totals and the last period's deltas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MbotEncoderMsg {
    /// µs.
    pub utime: i64,
    /// Left wheel ticks since start.
    pub left_ticks: i64,
    /// Right wheel ticks since start.
    pub right_ticks: i64,
    /// Left ticks in the last period.
    pub left_delta: i16,
    /// Right ticks in the last period.
    pub right_delta: i16,
}

impl LcmMessage for MbotEncoderMsg {
    const TYPE: &'static LcmType = &types::MBOT_ENCODER_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = MbotEncoderMsg {
            utime: d.i64()?,
            left_ticks: d.i64()?,
            right_ticks: d.i64()?,
            left_delta: d.i16()?,
            right_delta: d.i16()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `maebot_encoders_t` (2015): tick totals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaebotEncodersMsg {
    /// µs.
    pub utime: i64,
    /// Left wheel ticks since start.
    pub left_ticks_total: i32,
    /// Right wheel ticks since start.
    pub right_ticks_total: i32,
}

impl LcmMessage for MaebotEncodersMsg {
    const TYPE: &'static LcmType = &types::MAEBOT_ENCODERS_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let msg = MaebotEncodersMsg {
            utime: d.i64()?,
            left_ticks_total: d.i32()?,
            right_ticks_total: d.i32()?,
        };
        d.finish()?;
        Ok(msg)
    }
}

/// `occupancy_grid_t` (2018): the SLAM map, row-major from the lowest y, i8 log-odds.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGridMsg {
    /// µs.
    pub utime: i64,
    /// Map x of the grid's corner, metres.
    pub origin_x: f32,
    /// Map y of the grid's corner, metres.
    pub origin_y: f32,
    /// Cell size, metres.
    pub meters_per_cell: f32,
    /// Columns.
    pub width: i32,
    /// Rows.
    pub height: i32,
    /// Log-odds, row-major.
    pub cells: Vec<i8>,
}

impl OccupancyGridMsg {
    /// The map as a grid (checks size and cell count).
    pub fn to_grid(&self) -> Result<crate::grid::OccupancyGrid, crate::grid::GridError> {
        let bad_size = crate::grid::GridError::BadSize {
            width: self.width.max(0) as u64,
            height: self.height.max(0) as u64,
        };
        let width = usize::try_from(self.width).map_err(|_| bad_size.clone())?;
        let height = usize::try_from(self.height).map_err(|_| bad_size)?;
        crate::grid::OccupancyGrid::from_cells(
            width,
            height,
            f64::from(self.meters_per_cell),
            crate::geometry::Point2::new(f64::from(self.origin_x), f64::from(self.origin_y)),
            self.cells.clone(),
        )
    }
}

impl LcmMessage for OccupancyGridMsg {
    const TYPE: &'static LcmType = &types::OCCUPANCY_GRID_T;

    fn decode(data: &[u8]) -> Result<Self, LcmError> {
        let mut d = Decoder::new(data, Self::TYPE)?;
        let utime = d.i64()?;
        let origin_x = d.f32()?;
        let origin_y = d.f32()?;
        let meters_per_cell = d.f32()?;
        let width = d.i32()?;
        let height = d.i32()?;
        let n = d.length("num_cells")?;
        let cells = d.array(n, 1, Decoder::i8)?;
        d.finish()?;
        Ok(OccupancyGridMsg {
            utime,
            origin_x,
            origin_y,
            meters_per_cell,
            width,
            height,
            cells,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// One encoded event.
    pub(crate) fn event(number: i64, time_us: i64, channel: &str, data: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&SYNC.to_be_bytes());
        b.extend_from_slice(&number.to_be_bytes());
        b.extend_from_slice(&time_us.to_be_bytes());
        b.extend_from_slice(&(channel.len() as i32).to_be_bytes());
        b.extend_from_slice(&(data.len() as i32).to_be_bytes());
        b.extend_from_slice(channel.as_bytes());
        b.extend_from_slice(data);
        b
    }

    pub(crate) fn pose_data(utime: i64, x: f32, y: f32, theta: f32) -> Vec<u8> {
        let mut b = types::POSE_XYT_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&utime.to_be_bytes());
        for v in [x, y, theta] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b
    }

    pub(crate) fn lidar_data(utime: i64, beams: &[(f32, f32, i64)]) -> Vec<u8> {
        let mut b = types::LIDAR_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&utime.to_be_bytes());
        b.extend_from_slice(&(beams.len() as i32).to_be_bytes());
        beams
            .iter()
            .for_each(|x| b.extend_from_slice(&x.0.to_be_bytes()));
        beams
            .iter()
            .for_each(|x| b.extend_from_slice(&x.1.to_be_bytes()));
        beams
            .iter()
            .for_each(|x| b.extend_from_slice(&x.2.to_be_bytes()));
        beams
            .iter()
            .for_each(|_| b.extend_from_slice(&1.0f32.to_be_bytes()));
        b
    }

    fn all(bytes: &[u8]) -> (Vec<Result<Event<'_>, LcmError>>, Option<usize>) {
        let mut r = EventReader::new(bytes);
        let events = r.by_ref().collect();
        (events, r.truncated_tail())
    }

    #[test]
    fn fingerprints_match_the_ones_in_the_logs() {
        use types::*;
        let cases: [(&'static LcmType, u64); 11] = [
            (&POSE_XYT_T, 0x1f31_7af1_2462_76ac),
            (&LIDAR_T, 0x89dc_5b87_9a50_56cf),
            (&MBOT_ENCODER_T, 0xa8b0_4e85_ffa9_d1d1),
            (&MBOT_IMU_T, 0x5d3f_1ec7_4214_2382),
            (&PARTICLES_T, 0xe2a7_67ec_6d2a_b420),
            (&OCCUPANCY_GRID_T, 0xd544_7e49_4a66_cc92),
            (&MAEBOT_ENCODERS_T, 0x7d09_0bfb_221d_74f9),
            (&MAEBOT_IMU_T, 0xed96_6784_1462_37ec),
            (&MBOT_MOTOR_COMMAND_T, 0xe817_386d_f0c4_05a3),
            (&TIMESTAMP_T, 0x4d0d_41c1_f105_b12f),
            // Not in any bundled log: pinned so a change to the rule shows.
            (&ODOMETRY_2015_T, 0x5bfe_6712_e31e_e3a9),
        ];
        for (ty, expected) in cases {
            assert_eq!(ty.fingerprint(), expected, "{}", ty.name);
        }
        assert_ne!(
            MBOT_ENCODER_T_SCHEMA_FILE.fingerprint(),
            MBOT_ENCODER_T.fingerprint()
        );
    }

    #[test]
    fn reads_events_and_reports_a_truncated_tail() {
        let mut log = event(0, 10, "A", b"xy");
        log.extend(event(1, 20, "BB", b""));
        let whole = log.len();
        let third = event(2, 30, "A", b"abcdef");
        log.extend_from_slice(&third[..third.len() - 3]);
        let (events, tail) = all(&log);
        let events: Vec<Event> = events.into_iter().map(|e| e.expect("event")).collect();
        assert_eq!(events.len(), 2);
        assert_eq!(
            events[0],
            Event {
                number: 0,
                time_us: 10,
                channel: "A",
                data: b"xy",
                offset: 0
            }
        );
        assert_eq!(events[1].channel, "BB");
        assert_eq!(tail, Some(whole));
        // A tail shorter than a header, or than a sync word.
        for cut in [3, 10] {
            let (events, tail) = all(&log[..whole + cut]);
            assert_eq!(events.len(), 2);
            assert_eq!(tail, Some(whole));
        }
        assert_eq!(all(&log[..whole]).1, None);
    }

    #[test]
    fn bad_sync_mid_file_is_an_error_with_its_offset() {
        let mut log = event(0, 10, "A", b"xy");
        let second = log.len();
        log.extend(event(1, 20, "A", b"xy"));
        log[second + 1] ^= 0xff;
        log.extend(event(2, 30, "A", b"xy"));
        let (events, _) = all(&log);
        assert_eq!(events.len(), 2);
        assert!(events[0].is_ok());
        assert!(matches!(
            events[1],
            Err(LcmError::BadSync { offset, .. }) if offset == second
        ));
        assert!(channel_counts(&log).is_err());
    }

    #[test]
    fn impossible_lengths_are_errors() {
        let mut log = event(0, 10, "A", b"xy");
        log[20..24].copy_from_slice(&(-1i32).to_be_bytes());
        assert!(matches!(
            all(&log).0[0],
            Err(LcmError::BadChannelLength {
                offset: 0,
                length: -1
            })
        ));
        let mut log = event(0, 10, "A", b"xy");
        log[24..28].copy_from_slice(&(-5i32).to_be_bytes());
        assert!(matches!(
            all(&log).0[0],
            Err(LcmError::BadDataLength { offset: 0, .. })
        ));
        let log = event(0, 10, "\u{0}\u{ff}", b"");
        let mut bad = log.clone();
        bad[28] = 0xff;
        assert!(matches!(
            all(&bad).0[0],
            Err(LcmError::ChannelNotUtf8 { offset: 0 })
        ));
    }

    #[test]
    fn channel_counts_in_order_of_appearance() {
        let mut log = event(0, 10, "B", &pose_data(1, 0.0, 0.0, 0.0));
        log.extend(event(1, 20, "A", b""));
        log.extend(event(2, 30, "B", b""));
        let counts = channel_counts(&log).expect("counts");
        assert_eq!(counts.len(), 2);
        assert_eq!((counts[0].name.as_str(), counts[0].count), ("B", 2));
        assert_eq!(counts[0].fingerprint, Some(types::POSE_XYT_T.fingerprint()));
        assert_eq!(
            (counts[1].name.as_str(), counts[1].fingerprint),
            ("A", None)
        );
    }

    #[test]
    fn decodes_a_pose_and_a_lidar_message() {
        let pose = PoseXytMsg::decode(&pose_data(7, 1.0, -2.0, 0.5)).expect("pose");
        assert_eq!(
            (pose.utime, pose.x, pose.y, pose.theta),
            (7, 1.0, -2.0, 0.5)
        );
        let lidar =
            LidarMsg::decode(&lidar_data(5, &[(1.5, 0.1, 6), (2.5, 0.2, 7)])).expect("lidar");
        assert_eq!(lidar.utime, 5);
        assert_eq!(lidar.ranges, [1.5, 2.5]);
        assert_eq!(lidar.thetas, [0.1, 0.2]);
        assert_eq!(lidar.times, [6, 7]);
        assert_eq!(lidar.intensities, [1.0, 1.0]);
    }

    #[test]
    fn wrong_fingerprint_names_both() {
        let data = pose_data(7, 1.0, -2.0, 0.5);
        let err = LidarMsg::decode(&data).expect_err("not a lidar message");
        assert_eq!(
            err,
            LcmError::Fingerprint {
                type_name: "lidar_t",
                expected: types::LIDAR_T.fingerprint(),
                found: types::POSE_XYT_T.fingerprint(),
            }
        );
        assert!(err.to_string().contains("0x89dc5b879a5056cf"), "{err}");
    }

    #[test]
    fn truncated_or_padded_data_is_an_error_not_a_panic() {
        let data = lidar_data(5, &[(1.5, 0.1, 6), (2.5, 0.2, 7)]);
        for cut in 0..data.len() {
            let err = LidarMsg::decode(&data[..cut]).expect_err("truncated");
            assert!(
                matches!(err, LcmError::TruncatedMessage { .. }),
                "{cut}: {err}"
            );
        }
        let mut long = data.clone();
        long.push(0);
        assert_eq!(
            LidarMsg::decode(&long),
            Err(LcmError::TrailingBytes {
                type_name: "lidar_t",
                extra: 1
            })
        );
        // A huge or negative count fails before allocating.
        let mut huge = data.clone();
        huge[16..20].copy_from_slice(&i32::MAX.to_be_bytes());
        assert!(matches!(
            LidarMsg::decode(&huge),
            Err(LcmError::TruncatedMessage { .. })
        ));
        huge[16..20].copy_from_slice(&(-3i32).to_be_bytes());
        assert!(matches!(
            LidarMsg::decode(&huge),
            Err(LcmError::NegativeLength { value: -3, .. })
        ));
    }

    #[test]
    fn decodes_the_other_types() {
        let mut b = types::ODOMETRY_2015_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&3i64.to_be_bytes());
        for v in 1..=8 {
            b.extend_from_slice(&(v as f32).to_be_bytes());
        }
        let odo = Odometry2015Msg::decode(&b).expect("odometry");
        assert_eq!((odo.utime, odo.x, odo.right_wheel_speed), (3, 1.0, 8.0));
        assert_eq!(odo.wheelbase, 6.0);

        let mut b = types::MBOT_ENCODER_T.fingerprint().to_be_bytes().to_vec();
        for v in [4i64, 100, -200] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b.extend_from_slice(&(-3i16).to_be_bytes());
        b.extend_from_slice(&5i16.to_be_bytes());
        let enc = MbotEncoderMsg::decode(&b).expect("encoder");
        assert_eq!(
            enc,
            MbotEncoderMsg {
                utime: 4,
                left_ticks: 100,
                right_ticks: -200,
                left_delta: -3,
                right_delta: 5
            }
        );

        let mut b = types::MAEBOT_ENCODERS_T
            .fingerprint()
            .to_be_bytes()
            .to_vec();
        b.extend_from_slice(&9i64.to_be_bytes());
        b.extend_from_slice(&(-1i32).to_be_bytes());
        b.extend_from_slice(&2i32.to_be_bytes());
        let enc = MaebotEncodersMsg::decode(&b).expect("maebot encoders");
        assert_eq!((enc.left_ticks_total, enc.right_ticks_total), (-1, 2));

        let mut b = types::OCCUPANCY_GRID_T.fingerprint().to_be_bytes().to_vec();
        b.extend_from_slice(&1i64.to_be_bytes());
        for v in [-1.0f32, -2.0, 0.5] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        for v in [3i32, 2, 6] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b.extend_from_slice(&[0, 1, 2, 0x80, 0x7f, 0xff]);
        let map = OccupancyGridMsg::decode(&b).expect("map");
        assert_eq!(map.cells, [0, 1, 2, -128, 127, -1]);
        let grid = map.to_grid().expect("grid");
        assert_eq!((grid.width(), grid.height()), (3, 2));
        let bad = OccupancyGridMsg { width: 4, ..map };
        assert!(bad.to_grid().is_err());
    }
}
