//! Compiles the C shim (src/shim.c) against the MuJoCo headers of the installed `mujoco` wheel,
//! when they can be found; otherwise the crate still compiles and every MuJoCo call returns
//! `MujocoError::NoHeaders` at run time (so the workspace builds and tests without MuJoCo).
//!
//! Headers: `$MUJOCO_INCLUDE` (a directory holding `mujoco/mujoco.h`), else `$MUJOCO_DIR/include`,
//! else the `include/` folder of the `mujoco` Python package (see src/locate_common.rs).
//!
//! Found headers are watched, so the shim is rebuilt when they change or go away. Missing headers
//! are waited for: the venv folder of `install-mujoco.sh` is watched, so that installing MuJoCo
//! after a first build (README's main job, then its test command) rebuilds the crate with the
//! shim. Cargo reruns a build script on *every* build while a watched path is missing, so the
//! folder is created empty when it does not exist; the install script then fills it.

use std::path::{Path, PathBuf};

#[allow(dead_code)]
mod locate {
    include!("src/locate_common.rs");
}
use locate::{python_package_dir, venv_dir};

fn main() {
    println!("cargo::rustc-check-cfg=cfg(dynode_mujoco_shim)");
    for var in [
        "MUJOCO_INCLUDE",
        "MUJOCO_DIR",
        "DYNODE_MUJOCO_PYTHON",
        "DYNODE_MUJOCO_VENV",
        "PATH",
    ] {
        println!("cargo::rerun-if-env-changed={var}");
    }
    println!("cargo::rerun-if-changed=src/shim.c");
    println!("cargo::rerun-if-changed=src/locate_common.rs");
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let workspace = manifest.join("../..");
    let include = find_include(&workspace);
    match include {
        Ok(dir) => {
            let header = dir.join("mujoco/mujoco.h");
            println!("cargo::rerun-if-changed={}", header.display());
            cc::Build::new()
                .file("src/shim.c")
                .include(&dir)
                .warnings(true)
                .compile("dynode_mujoco_shim");
            println!("cargo::rustc-cfg=dynode_mujoco_shim");
            println!("cargo::rustc-env=DYNODE_MUJOCO_INCLUDE={}", dir.display());
        }
        Err(why) => {
            println!("cargo::rustc-env=DYNODE_MUJOCO_NO_HEADERS={why}");
            let venv = venv_dir(&workspace);
            if !venv.exists() {
                // Best effort: if it cannot be created, nothing is watched and a later
                // install needs `cargo clean -p dynode-mujoco` (said in the run-time error).
                let _ = std::fs::create_dir_all(&venv);
            }
            if venv.is_dir() {
                println!("cargo::rerun-if-changed={}", venv.display());
            }
        }
    }
}

fn has_header(dir: &Path) -> bool {
    dir.join("mujoco/mujoco.h").is_file()
}

fn find_include(workspace: &Path) -> Result<PathBuf, String> {
    if let Some(dir) = std::env::var_os("MUJOCO_INCLUDE") {
        let dir = PathBuf::from(dir);
        return if has_header(&dir) {
            Ok(dir)
        } else {
            Err(format!(
                "MUJOCO_INCLUDE={} has no mujoco/mujoco.h",
                dir.display()
            ))
        };
    }
    if let Some(dir) = std::env::var_os("MUJOCO_DIR") {
        let dir = PathBuf::from(dir).join("include");
        return if has_header(&dir) {
            Ok(dir)
        } else {
            Err(format!(
                "MUJOCO_DIR/include={} has no mujoco/mujoco.h",
                dir.display()
            ))
        };
    }
    match python_package_dir(workspace, "mujoco") {
        Ok((pkg, _)) if has_header(&pkg.join("include")) => Ok(pkg.join("include")),
        Ok((pkg, py)) => Err(format!(
            "the mujoco package at {} (found by {}) has no include/mujoco/mujoco.h",
            pkg.display(),
            py.display()
        )),
        Err(tried) => Err(format!(
            "no Python package `mujoco` found (asked {tried}); MUJOCO_INCLUDE and MUJOCO_DIR unset"
        )),
    }
}
