//! The RPLidar's bytes: response descriptors, GET_HEALTH and GET_INFO answers and SCAN nodes
//! round-trip through their encoders; the SCAN stream decoder, fed in chunks whose sizes come
//! from the input, never panics and only emits rotations that make sense.
#![no_main]

use botlab_server::hw::rplidar::{Descriptor, Health, Info, Node, ScanDecoder, NODE_LEN};
use libfuzzer_sys::fuzz_target;
use std::f32::consts::PI;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, stream)) = data.split_first() else {
        return;
    };
    if let Some(b) = stream.first_chunk::<7>() {
        if let Some(d) = Descriptor::decode(b) {
            assert_eq!(&d.encode(), b);
        }
    }
    if let Some(b) = stream.first_chunk::<3>() {
        assert_eq!(&Health::decode(b).encode(), b);
    }
    if let Some(b) = stream.first_chunk::<20>() {
        assert_eq!(&Info::decode(b).encode(), b);
    }
    for b in stream.chunks_exact(NODE_LEN) {
        let b: &[u8; NODE_LEN] = b.try_into().expect("chunks of NODE_LEN");
        if let Some(node) = Node::decode(b).filter(|n| n.angle_deg < 360.0) {
            assert_eq!(&node.encode(), b, "{node:?}");
        }
    }

    let mut decoder = ScanDecoder::new(12.0);
    let mut last_time = i64::MIN;
    let mut scans = 0;
    for (k, bytes) in stream.chunks(usize::from(chunk) + 1).enumerate() {
        decoder.feed(bytes, 1_000_000 + 1000 * k as i64, |scan| {
            scans += 1;
            assert!(
                scan.beams.len() >= 50,
                "a rotation of {} beams",
                scan.beams.len()
            );
            for beam in &scan.beams {
                assert!(beam.range_m.is_finite() && beam.range_m >= 0.0);
                assert!(beam.angle_rad.is_finite() && beam.angle_rad.abs() <= PI + 1e-6);
                assert!(beam.time_us >= last_time, "beams go back in time");
                last_time = beam.time_us;
            }
        });
    }
    let stats = decoder.stats();
    assert_eq!(stats.rotations, scans);
    assert!(stats.nodes * NODE_LEN as u64 + stats.garbage_bytes <= stream.len() as u64);
});
