//! LCM event logs (the course robots' recordings) and the messages in them.
//!
//! A log is a sequence of events: sync word `0xEDA1DA01`, event number, timestamp (µs),
//! channel length, data length, channel, data; all big-endian. A message's data is its type's
//! fingerprint (u64) and then its fields in declaration order, big-endian, arrays as their
//! elements.

mod messages;
mod schema;

pub use messages::{
    LcmMessage, LidarMsg, MaebotEncodersMsg, MbotEncoderMsg, OccupancyGridMsg, Odometry2015Msg,
    PoseXytMsg,
};
pub use schema::{types, LcmType, Member, MemberType};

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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) use super::messages::tests::{lidar_data, pose_data};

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

    fn all(bytes: &[u8]) -> (Vec<Result<Event<'_>, LcmError>>, Option<usize>) {
        let mut r = EventReader::new(bytes);
        let events = r.by_ref().collect();
        (events, r.truncated_tail())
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
}
