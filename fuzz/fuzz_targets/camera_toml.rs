//! Camera files (`parse_camera`: TOML, then each value's range): a camera that reads writes
//! back as TOML that reads to the same camera.
#![no_main]

use botlab_server::files::parse_camera;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(camera) = parse_camera(text) else {
        return;
    };
    assert_eq!(camera.validate(), Ok(()));
    let saved = toml::to_string(&camera).expect("a camera encodes");
    let again = parse_camera(&saved)
        .unwrap_or_else(|e| panic!("a saved camera does not read: {e:#}\n{saved}"));
    assert_eq!(again, camera);
});
