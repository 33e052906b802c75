//! The pure functions of every env (reward, terminal, draw_observation) refuse non-finite
//! inputs; trajectory accessors out of range panic with a message.

use dynode_envs::{Budget, EnvError, TASKS, make, random_rollouts};

#[test]
fn non_finite_observations_and_actions_are_errors_of_every_env() {
    for &task in TASKS {
        let mut env = make(task).unwrap();
        let obs = env.reset(Some(0)).to_vec();
        let action = vec![0.0; env.action_spec().dim()];
        assert!(env.reward(&obs, &action, &obs).is_ok(), "{task}");
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut o = obs.clone();
            let i = o.len() - 1;
            o[i] = bad;
            let non_finite = |r: Result<(), EnvError>, what: &str| match r {
                Err(EnvError::NonFiniteObservation { index, value }) => {
                    assert_eq!(index, i, "{task} {what}");
                    assert!(value.is_nan() == bad.is_nan(), "{task} {what}");
                }
                other => panic!("{task} {what} of {bad}: {other:?}"),
            };
            non_finite(env.reward(&o, &action, &obs).map(drop), "reward(obs)");
            non_finite(env.reward(&obs, &action, &o).map(drop), "reward(next_obs)");
            non_finite(env.terminal(&o).map(drop), "terminal");
            non_finite(env.draw_observation(&o).map(drop), "draw_observation");
            let mut a = action.clone();
            a[0] = bad;
            assert!(
                matches!(
                    env.reward(&obs, &a, &obs),
                    Err(EnvError::NonFiniteAction { index: 0, .. })
                ),
                "{task} reward(action = {bad})"
            );
        }
    }
}

/// The error text names the observation, not the physics state.
#[test]
fn the_error_says_observation() {
    let env = make("mountaincar-continuous").unwrap();
    let err = env.terminal(&[0.5, f64::NAN]).unwrap_err();
    assert_eq!(err.to_string(), "observation[1] is not finite (NaN)");
}

/// A batch's bad row is named, with the row's own error, in every env.
#[test]
fn reward_batch_names_the_row_that_fails() {
    for &task in TASKS {
        let mut env = make(task).unwrap();
        let obs = env.reset(Some(0)).to_vec();
        let (od, ad) = (obs.len(), env.action_spec().dim());
        let mut batch = obs.repeat(3);
        let actions = vec![0.0; 3 * ad];
        let mut out = vec![0.0; 3];
        env.reward_batch(&batch, &actions, &batch, &mut out)
            .unwrap();
        batch[2 * od] = f64::NAN;
        let err = env
            .reward_batch(&obs.repeat(3), &actions, &batch, &mut out)
            .unwrap_err();
        match &err {
            EnvError::InRow { row: 2, error } => assert!(
                matches!(**error, EnvError::NonFiniteObservation { index: 0, value } if value.is_nan()),
                "{task}: {error:?}"
            ),
            other => panic!("{task}: {other:?}"),
        }
        assert_eq!(
            err.to_string(),
            "row 2 of the batch: observation[0] is not finite (NaN)",
            "{task}"
        );
    }
}

#[test]
#[should_panic(expected = "Trajectory::obs(6): the trajectory has 6 rows")]
fn trajectory_obs_out_of_range_names_the_rows() {
    let mut env = make("cartpole-swingup").unwrap();
    let t = random_rollouts(env.as_mut(), Budget::Episodes(1), 5, 0).unwrap();
    let _ = t[0].obs(6);
}

#[test]
#[should_panic(expected = "Trajectory::action(5): the trajectory has 5 rows")]
fn trajectory_action_out_of_range_names_the_rows() {
    let mut env = make("cartpole-swingup").unwrap();
    let t = random_rollouts(env.as_mut(), Budget::Episodes(1), 5, 0).unwrap();
    let _ = t[0].action(5);
}
