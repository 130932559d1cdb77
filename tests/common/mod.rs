//! Helpers shared by the end-to-end tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// A test-only executable of the `datamule-testkit` crate, which is built
/// beside `datamule` by `cargo test --workspace` (its own tests need it).
pub fn testkit_bin(name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_BIN_EXE_datamule")).with_file_name(name);
    assert!(
        path.exists(),
        "{} is not built: run the tests with `cargo test --workspace`, or `cargo build -p datamule-testkit` first",
        path.display()
    );
    path
}
