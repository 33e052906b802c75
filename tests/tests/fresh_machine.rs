//! A newcomer's README commands on a fresh machine, in a clean target directory: the main job
//! builds dynode-mujoco before the test command has installed MuJoCo, so its build script finds
//! no headers; once the install script fills the venv, the next build must compile the shim
//! (before, cargo never reran the build script and every MuJoCo test failed with "compiled
//! without MuJoCo's C headers", however often the test command ran), and the build after that
//! must not rebuild anything.
//!
//! The venv is simulated cheaply: a fresh `python3 -m venv --without-pip` in a scratch folder
//! (named by `DYNODE_MUJOCO_VENV`, as `install-mujoco.sh` and dynode-mujoco both honour) whose
//! site-packages points, through a `.pth` file, at the real venv that `cargo xtask test`
//! installed. Needs that venv: skipped, loudly, without it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn python_out(py: &Path, code: &str) -> String {
    let out = Command::new(py).args(["-c", code]).output().unwrap();
    assert!(out.status.success(), "{}: {code}", py.display());
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

/// The environment of a newcomer's shell: no variable pointing at MuJoCo.
fn clean_env<'a>(cmd: &'a mut Command, venv: &Path) -> &'a mut Command {
    for var in [
        "MUJOCO_INCLUDE",
        "MUJOCO_DIR",
        "MUJOCO_LIB",
        "DYNODE_MUJOCO_PYTHON",
        "DM_CONTROL_SUITE",
    ] {
        cmd.env_remove(var);
    }
    cmd.env("DYNODE_MUJOCO_VENV", venv)
}

fn build(target: &Path, venv: &Path) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace())
        .args(["build", "--offline", "--locked", "-p", "dynode-mujoco"])
        .args(["--example", "mujoco_replay"])
        .env("CARGO_TARGET_DIR", target);
    let out = clean_env(&mut cmd, venv).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "cargo build failed:\n{stderr}");
    stderr
}

/// Replays a cheetah fixture with the example; dm_control's suite is named explicitly, so that
/// only the MuJoCo library and headers are looked for.
fn replay(target: &Path, venv: &Path, suite: &Path) -> Output {
    let exe = target.join("debug/examples/mujoco_replay");
    let fixture = workspace().join("crates/dynode-mujoco/tests/fixtures/dmc_cheetah_run.json");
    let mut cmd = Command::new(exe);
    cmd.arg(fixture);
    clean_env(&mut cmd, venv)
        .env("DM_CONTROL_SUITE", suite)
        .output()
        .unwrap()
}

#[test]
fn mujoco_installed_after_the_first_build_is_picked_up_by_the_next() {
    let ws = workspace();
    let real_py = ws.join("target/mujoco-venv/bin/python3");
    if !real_py.exists() {
        eprintln!(
            "SKIPPED: {} missing; `cargo xtask test` installs it (crates/dynode-mujoco/install-mujoco.sh)",
            real_py.display()
        );
        return;
    }
    let system_has_mujoco = Command::new("python3")
        .args(["-c", "import mujoco"])
        .output()
        .is_ok_and(|o| o.status.success());
    if system_has_mujoco {
        eprintln!("SKIPPED: python3 on the PATH has mujoco, so no build here lacks the headers");
        return;
    }
    let real_site = python_out(
        &real_py,
        "import sysconfig; print(sysconfig.get_paths()['purelib'])",
    );
    let suite = Path::new(&real_site).join("dm_control/suite");
    let scratch = ws.join("target/fresh-machine-test");
    let _ = std::fs::remove_dir_all(&scratch);
    let (target, venv) = (scratch.join("target"), scratch.join("venv"));

    // 1. The main job's build, before MuJoCo is installed: no headers, MuJoCo calls fail.
    build(&target, &venv);
    let out = replay(&target, &venv, &suite);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("compiled without MuJoCo's C headers"),
        "expected the no-headers error before the install: {stderr}"
    );

    // 2. The test command installs MuJoCo into the venv.
    let status = Command::new(&real_py)
        .args(["-m", "venv", "--without-pip"])
        .arg(&venv)
        .status()
        .unwrap();
    assert!(status.success());
    let site = python_out(
        &venv.join("bin/python3"),
        "import sysconfig; print(sysconfig.get_paths()['purelib'])",
    );
    std::fs::write(
        Path::new(&site).join("real-venv.pth"),
        format!("{real_site}\n"),
    )
    .unwrap();

    // 3. Its build reruns the build script, which now finds the headers.
    let log = build(&target, &venv);
    assert!(
        log.contains("Compiling dynode-mujoco"),
        "dynode-mujoco was not rebuilt after the install:\n{log}"
    );
    let out = replay(&target, &venv, &suite);
    assert!(
        out.status.success(),
        "replay after the install failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );

    // 4. And a build after that is a no-op (the found headers are watched, not the venv).
    let log = build(&target, &venv);
    assert!(
        !log.contains("Compiling"),
        "a second build after the install rebuilt something:\n{log}"
    );
    std::fs::remove_dir_all(&scratch).unwrap();
}
