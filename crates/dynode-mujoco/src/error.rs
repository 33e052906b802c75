//! [`MujocoError`]: everything that can go wrong finding, loading or running MuJoCo.

use dynode_envs::EnvError;

/// How to get MuJoCo, repeated by every "not found" error.
pub const INSTALL_HINT: &str = "install it with `pip install mujoco==4.0.1 dm-control==1.0.52` \
     (or run `crates/dynode-mujoco/install-mujoco.sh`), or point MUJOCO_LIB / MUJOCO_DIR at it \
     (see docs/mujoco.md)";

/// Errors of this crate. Env-level errors (bad actions, states) stay [`EnvError`]s.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MujocoError {
    /// The MuJoCo shared library was not found.
    #[error("MuJoCo library (libmujoco) not found: {detail}; {INSTALL_HINT}")]
    LibraryNotFound {
        /// Where it was looked for.
        detail: String,
    },
    /// The library exists but could not be loaded or lacks a function.
    #[error("could not load the MuJoCo library {path}: {detail}")]
    LibraryLoad {
        /// The library file.
        path: String,
        /// The loader's message.
        detail: String,
    },
    /// The crate was compiled without MuJoCo's C headers, so it knows no struct layout.
    #[error(
        "dynode-mujoco was compiled without MuJoCo's C headers ({detail}); {INSTALL_HINT}: the next \
         cargo build rebuilds it once the install script's venv is filled (for MuJoCo installed \
         elsewhere, set MUJOCO_INCLUDE, or run `cargo clean -p dynode-mujoco`)"
    )]
    NoHeaders {
        /// Why the build script found none.
        detail: String,
    },
    /// The library's version differs from the headers the crate was compiled against.
    #[error(
        "MuJoCo library {library} differs from the headers dynode-mujoco was compiled against \
         ({headers}); rebuild (`cargo clean -p dynode-mujoco`) or point MUJOCO_LIB at the matching library"
    )]
    VersionMismatch {
        /// The library's version and path.
        library: String,
        /// The headers' version and directory.
        headers: String,
    },
    /// dm_control's suite folder (the task XML files) was not found.
    #[error(
        "dm_control's suite XML files not found: {detail}; {INSTALL_HINT}, or set DM_CONTROL_SUITE"
    )]
    SuiteNotFound {
        /// Where it was looked for.
        detail: String,
    },
    /// MuJoCo rejected a model file.
    #[error("MuJoCo could not load {path}: {message}")]
    Load {
        /// The file.
        path: String,
        /// MuJoCo's message.
        message: String,
    },
    /// A model does not have what a task needs (a body, joint, sensor...), or MuJoCo failed.
    #[error("model: {0}")]
    Model(String),
    /// An env-level error (unknown task name, bad configuration).
    #[error(transparent)]
    Env(#[from] EnvError),
}
