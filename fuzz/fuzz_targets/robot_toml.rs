//! robot.toml (`RobotConfig::parse`): a configuration that parses saves as text that parses
//! to a configuration that saves to the same text.
#![no_main]

use botlab_server::config::RobotConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(config) = RobotConfig::parse(text) else {
        return;
    };
    let saved = toml::to_string_pretty(&config).expect("a configuration encodes");
    let again = RobotConfig::parse(&saved)
        .unwrap_or_else(|e| panic!("a saved configuration does not parse: {e:#}\n{saved}"));
    assert_eq!(toml::to_string_pretty(&again).expect("encodes"), saved);
});
