//! The WebSocket's client message (`{"subscribe": [...]}`).
#![no_main]

use botlab_server::api::ws::Subscribe;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = serde_json::from_slice::<Subscribe>(data);
});
