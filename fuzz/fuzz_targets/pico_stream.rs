//! The Pico link's streaming decoder on arbitrary serial bytes: no panic, and every message it
//! finds re-encodes to the very frame it came from (the protocol is bit-exact both ways).
#![no_main]

use libfuzzer_sys::fuzz_target;
use mbot_firmware::protocol::{Decoder, Message, MAX_FRAME};

fuzz_target!(|data: &[u8]| {
    let mut decoder = Decoder::new();
    let mut messages: Vec<Message> = Vec::new();
    decoder.feed(data, |m| messages.push(m));
    assert_eq!(decoder.stats().frames as usize, messages.len());
    for msg in &messages {
        let mut frame = [0; MAX_FRAME];
        let n = msg.encode(&mut frame).expect("a decoded message encodes");
        assert!(
            data.windows(n).any(|w| w == &frame[..n]),
            "{msg:?} re-encodes to a frame that is not in the input"
        );
        let mut again = Decoder::new();
        let mut back = Vec::new();
        again.feed(&frame[..n], |m| back.push(m));
        assert_eq!(back.len(), 1, "a re-encoded frame decodes to one message");
        let mut frame2 = [0; MAX_FRAME];
        let n2 = back[0].encode(&mut frame2).expect("encodes");
        assert_eq!(&frame[..n], &frame2[..n2]);
    }
});
