//! Acceptance test of issue 8: every trajectory of dm_control's cheetah-run and walker-walk
//! recordings (this crate's tests/fixtures, copied from shared/reference) replays on the real
//! engine to 1e-9 in state, observation and reward.

mod common;

fn replay(file: &str) {
    if !common::mujoco_available(file) {
        return;
    }
    let json = std::fs::read_to_string(common::fixtures().join(file)).unwrap();
    let report = dynode_mujoco::reference::replay_json(&json).unwrap();
    println!("{report}");
    assert_eq!(report.trajectories.len(), 5);
    assert!(report.trajectories.iter().all(|t| t.steps == 200));
    assert_eq!(report.tolerance, dynode_mujoco::reference::TOLERANCE);
    assert!(report.passed(), "{report}");
}

#[test]
fn cheetah_run_matches_dm_control() {
    replay("dmc_cheetah_run.json");
}

#[test]
fn walker_walk_matches_dm_control() {
    replay("dmc_walker_walk.json");
}

#[test]
fn replay_rejects_other_tasks() {
    // A dynode-envs task's recording, from that crate's fixtures.
    let reacher = dynode_envs::reference::fixtures_dir().join("dmc_reacher_easy.json");
    let json = std::fs::read_to_string(reacher).unwrap();
    assert!(matches!(
        dynode_mujoco::reference::replay_json(&json),
        Err(dynode_mujoco::reference::ReplayError::UnknownSource(_))
    ));
}

/// The child half of `mujoco_warnings_do_not_reach_stdout`: loads cheetah-run (whose XML uses
/// the deprecated `settotalmass`) when asked to by the parent, else does nothing.
#[test]
fn child_loads_cheetah() {
    if std::env::var_os("DYNODE_MUJOCO_CHILD").is_some() {
        dynode_mujoco::make("cheetah-run").unwrap();
    }
}

/// MuJoCo's warnings go to stderr: stdout carries the commands' results (it used to get
/// MuJoCo's `settotalmass` deprecation warning at every cheetah load).
#[test]
fn mujoco_warnings_do_not_reach_stdout() {
    if !common::mujoco_available("mujoco_warnings_do_not_reach_stdout") {
        return;
    }
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_loads_cheetah",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("DYNODE_MUJOCO_CHILD", "1")
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stdout}{stderr}");
    assert!(
        stdout.contains("1 passed"),
        "the child test did not run: {stdout}"
    );
    assert!(
        !stdout.contains("settotalmass") && !stdout.to_lowercase().contains("warning"),
        "MuJoCo wrote to stdout: {stdout}"
    );
    assert!(
        stderr.contains("MuJoCo warning"),
        "no warning on stderr: {stderr}"
    );
}
