//! Reading the real data in `tests/data`, shared by the integration tests.

use std::path::PathBuf;

/// The bytes of a file under `tests/data`; a missing file fails the test, naming it.
pub fn bytes(path: &str) -> Vec<u8> {
    let full = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/data")
        .join(path);
    std::fs::read(full).unwrap_or_else(|e| panic!("{path}: {e}"))
}
