//! On cartpole-swingup with 3000 random-policy samples, both the NN baseline and DyNODE beat
//! predicting "no change" by a wide margin on the paper's evaluation protocol (10 held-out
//! sequences of 200 steps, open loop from the true first state).

use dynode_dynamics::{
    Dataset, EvalSet, ModelConfig, build_model, constant_prediction, evaluate, score,
};
use dynode_envs::{Budget, make, random_rollouts};
use dynode_tests::to_rollout;

/// Smaller than the paper's 4 x 200 networks and budget, to keep the test suite fast; the
/// full-size models are run by the experiments.
fn train_and_score(mut config: ModelConfig, data: &Dataset, eval: &EvalSet, dt: f64) -> f64 {
    config.hidden = vec![64, 64];
    config.seed = 1;
    let mut model = build_model(&config, data.obs_dim(), data.act_dim(), dt).unwrap();
    model.fit_normalizer(data).unwrap();
    for _ in 0..config.iterations {
        model.train_step(data).unwrap();
    }
    evaluate(model.as_ref(), eval).unwrap().mpe
}

#[test]
fn nn_and_dynode_beat_no_change_on_cartpole_swingup() {
    let mut env = make("cartpole-swingup").unwrap();
    let dt = env.control_timestep();
    let train = random_rollouts(env.as_mut(), Budget::Transitions(3000), 200, 0).unwrap();
    let mut data = Dataset::new(5, 1);
    for t in &train {
        data.push(to_rollout(t)).unwrap();
    }
    assert_eq!(data.transitions(), 3000);
    // Held out: fresh resets with other seeds.
    let held_out = random_rollouts(env.as_mut(), Budget::Episodes(10), 200, 1_000_000).unwrap();
    let rollouts: Vec<_> = held_out.iter().map(to_rollout).collect();
    let eval = EvalSet::from_rollouts(&rollouts, 5, 1, 200).unwrap();
    let no_change = score(&eval, &constant_prediction(&eval)).mpe;

    let mut nn = ModelConfig::nn();
    nn.iterations = 1500;
    nn.batch_size = 128;
    let mut euler = ModelConfig::dynode_euler();
    euler.iterations = 600;
    for (name, config) in [("nn", nn), ("dynode-euler", euler)] {
        let mpe = train_and_score(config, &data, &eval, dt);
        println!("{name}: MPE {mpe:.4}, no-change MPE {no_change:.4}");
        assert!(
            mpe < 0.5 * no_change,
            "{name}: MPE {mpe} vs no-change {no_change}"
        );
    }
}
