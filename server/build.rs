//! Rebuild when the embedded dashboard or static files change: rust-embed reads them at compile
//! time, and cargo does not know to look there.
fn main() {
    println!("cargo:rerun-if-changed=../web");
    println!("cargo:rerun-if-changed=../static");
}
