//! Where MuJoCo and dm_control's task files are found at run time.
//!
//! - The library: `$MUJOCO_LIB` (the `libmujoco.so.*` file, or a directory holding it), else
//!   `$MUJOCO_DIR` (a directory holding it, e.g. the `mujoco` package folder), else the folder of
//!   the installed Python package `mujoco`, asked of `$DYNODE_MUJOCO_PYTHON`, `python3`, then the
//!   venv of `install-mujoco.sh` (`<workspace>/target/mujoco-venv`), without importing it.
//! - dm_control's suite (cheetah.xml, walker.xml, cartpole.xml, reacher.xml and `common/`):
//!   `$DM_CONTROL_SUITE`, else `<dm_control package>/suite`, asked the same way.
//!
//! The headers are found the same way at build time (build.rs; `$MUJOCO_INCLUDE` first).
//! Nothing is copied into the repository.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::error::MujocoError;

#[allow(dead_code)]
mod common {
    include!("locate_common.rs");
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The MuJoCo shared library to load.
pub fn library_path() -> Result<PathBuf, MujocoError> {
    let not_found = |detail: String| MujocoError::LibraryNotFound { detail };
    for var in ["MUJOCO_LIB", "MUJOCO_DIR"] {
        if let Some(p) = std::env::var_os(var) {
            let p = PathBuf::from(p);
            if var == "MUJOCO_LIB" && p.is_file() {
                return Ok(p);
            }
            return common::library_in_dir(&p)
                .ok_or_else(|| not_found(format!("{var}={} holds no libmujoco", p.display())));
        }
    }
    match common::python_package_dir(&workspace(), "mujoco") {
        Ok((dir, py)) => common::library_in_dir(&dir).ok_or_else(|| {
            not_found(format!(
                "the mujoco package at {} (found by {}) holds no libmujoco",
                dir.display(),
                py.display()
            ))
        }),
        Err(tried) => Err(not_found(format!(
            "MUJOCO_LIB and MUJOCO_DIR unset, and no Python package `mujoco` (asked {tried})"
        ))),
    }
}

static SUITE: OnceLock<Result<PathBuf, MujocoError>> = OnceLock::new();

/// dm_control's `suite/` folder (found once per process).
pub fn suite_dir() -> Result<PathBuf, MujocoError> {
    SUITE
        .get_or_init(|| {
            let not_found = |detail: String| MujocoError::SuiteNotFound { detail };
            if let Some(p) = std::env::var_os("DM_CONTROL_SUITE") {
                let p = PathBuf::from(p);
                return if p.join("cheetah.xml").is_file() {
                    Ok(p)
                } else {
                    Err(not_found(format!(
                        "DM_CONTROL_SUITE={} has no cheetah.xml",
                        p.display()
                    )))
                };
            }
            match common::python_package_dir(&workspace(), "dm_control") {
                Ok((dir, _)) if dir.join("suite/cheetah.xml").is_file() => Ok(dir.join("suite")),
                Ok((dir, _)) => Err(not_found(format!(
                    "the dm_control package at {} has no suite/cheetah.xml",
                    dir.display()
                ))),
                Err(tried) => Err(not_found(format!(
                    "DM_CONTROL_SUITE unset, and no Python package `dm_control` (asked {tried})"
                ))),
            }
        })
        .clone()
}

/// A file of dm_control's suite, e.g. `suite_xml("cheetah.xml")`.
pub fn suite_xml(file: &str) -> Result<PathBuf, MujocoError> {
    let p = suite_dir()?.join(file);
    if p.is_file() {
        Ok(p)
    } else {
        Err(MujocoError::SuiteNotFound {
            detail: format!("{} does not exist", p.display()),
        })
    }
}
