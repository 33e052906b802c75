//! Shared by the integration tests: MuJoCo must be there (CI installs it), unless
//! `DYNODE_SKIP_MUJOCO=1` explicitly asks to skip, which is reported loudly.

use std::path::PathBuf;

/// Whether MuJoCo and dm_control are available; panics with the reason (and the fix) when they
/// are not, unless `DYNODE_SKIP_MUJOCO=1`, then prints a loud skip note and returns false.
pub fn mujoco_available(test: &str) -> bool {
    let found = dynode_mujoco::library()
        .map(|_| ())
        .and_then(|_| dynode_mujoco::locate::suite_dir().map(|_| ()));
    match found {
        Ok(()) => true,
        Err(e) if std::env::var("DYNODE_SKIP_MUJOCO").as_deref() == Ok("1") => {
            eprintln!("*** SKIPPED {test}: DYNODE_SKIP_MUJOCO=1 and MuJoCo is unavailable: {e}");
            false
        }
        Err(e) => panic!(
            "{test} needs MuJoCo: {e}\n(set DYNODE_SKIP_MUJOCO=1 to skip the MuJoCo tests explicitly)"
        ),
    }
}

/// The workspace's `tests/fixtures/` folder.
#[allow(dead_code)]
pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}
