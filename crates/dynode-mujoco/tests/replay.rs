//! Acceptance test of issue 8: every trajectory of dm_control's cheetah-run and walker-walk
//! recordings (tests/fixtures, copied from shared/reference) replays on the real engine to 1e-9
//! in state, observation and reward.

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
    let json = std::fs::read_to_string(common::fixtures().join("dmc_reacher_easy.json")).unwrap();
    assert!(matches!(
        dynode_mujoco::reference::replay_json(&json),
        Err(dynode_mujoco::reference::ReplayError::UnknownSource(_))
    ));
}
