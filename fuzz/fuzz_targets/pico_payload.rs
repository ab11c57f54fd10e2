//! Each topic's payload decoder: topic id (2 bytes, little-endian) then the payload. A decoded
//! payload re-encodes byte for byte; a rejected one is rejected for the right reason.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mbot_firmware::protocol::{payload_len, Message, ProtocolError, HEADER_LEN, MAX_FRAME};

fuzz_target!(|data: &[u8]| {
    let Some((topic, payload)) = data.split_first_chunk::<2>() else {
        return;
    };
    let topic = u16::from_le_bytes(*topic);
    match Message::decode(topic, payload) {
        Ok(msg) => {
            assert_eq!(msg.topic(), topic);
            let mut frame = [0; MAX_FRAME];
            let n = msg.encode(&mut frame).expect("a decoded message encodes");
            assert_eq!(&frame[HEADER_LEN..n - 1], payload);
            assert_eq!(frame[5..7], topic.to_le_bytes());
        }
        Err(ProtocolError::UnknownTopic(t)) => {
            assert_eq!(t, topic);
            assert!(payload_len(topic).is_none());
        }
        Err(ProtocolError::BadLength { expected, got, .. }) => {
            assert_eq!(Some(expected), payload_len(topic));
            assert_eq!(got, payload.len());
            assert_ne!(expected, got);
        }
        Err(ProtocolError::BadValue(t)) => assert_eq!(t, topic),
        Err(ProtocolError::BufferTooSmall) => panic!("decoding never writes"),
    }
});
