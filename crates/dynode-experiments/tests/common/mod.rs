//! Shared by the tests that spawn the real `dynode` binary.

use std::path::PathBuf;

/// The binary under test (only this crate's own tests get its path from cargo).
pub const DYNODE: &str = env!("CARGO_BIN_EXE_dynode");

/// A fresh, empty directory under the system temp dir, unique to this process and `name`.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dynode-proc-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
