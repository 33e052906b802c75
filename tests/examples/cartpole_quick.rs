//! The README's main job: DyNODE and the NN baseline on cartpole-swingup, end to end.
//!
//! Collects 3000 random-policy transitions, trains the NN baseline, DyNODE-Euler and DyNODE-RK4
//! (the reference architecture, 4 x 200), and prints each model's mean prediction error on 10
//! held-out 200-step sequences (open loop from the true first state), next to predicting
//! "no change". Run: `cargo run --release -p dynode-tests --example cartpole_quick`.

use std::time::Instant;

use dynode_dynamics::{
    Dataset, EvalSet, ModelConfig, build_model, constant_prediction, evaluate, score,
};
use dynode_envs::{Budget, make, random_rollouts};
use dynode_tests::to_rollout;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let task = "cartpole-swingup";
    let mut env = make(task)?;
    let (obs_dim, act_dim) = (env.observation_spec().dim(), env.action_spec().dim());
    let train = random_rollouts(env.as_mut(), Budget::Transitions(3000), 200, 0)?;
    let mut data = Dataset::new(obs_dim, act_dim);
    for t in &train {
        data.push(to_rollout(t))?;
    }
    let held_out = random_rollouts(env.as_mut(), Budget::Episodes(10), 200, 1_000_000)?;
    let rollouts: Vec<_> = held_out.iter().map(to_rollout).collect();
    let eval = EvalSet::from_rollouts(&rollouts, obs_dim, act_dim, 200)?;
    println!(
        "{task}: {} training transitions in {} rollouts; 10 held-out sequences of 200 steps",
        data.transitions(),
        data.rollouts().len()
    );
    println!(
        "{:<14} {:>10} {:>12} {:>9}",
        "model", "MPE", "MPE@20", "train s"
    );
    let no_change = score(&eval, &constant_prediction(&eval));
    println!(
        "{:<14} {:>10.4} {:>12.4} {:>9}",
        "no change", no_change.mpe, no_change.mpe_up_to[19], "-"
    );
    let mut nn = ModelConfig::nn();
    nn.iterations = 3000;
    nn.batch_size = 128;
    let mut euler = ModelConfig::dynode_euler();
    euler.iterations = 1000;
    let mut rk4 = ModelConfig::dynode_rk4();
    rk4.iterations = 1000;
    for config in [nn, euler, rk4] {
        let start = Instant::now();
        let mut model = build_model(&config, obs_dim, act_dim, env.control_timestep())?;
        model.fit_normalizer(&data)?;
        for _ in 0..config.iterations {
            model.train_step(&data)?;
        }
        let seconds = start.elapsed().as_secs_f64();
        let report = evaluate(model.as_ref(), &eval)?;
        println!(
            "{:<14} {:>10.4} {:>12.4} {:>9.1}",
            config.name(),
            report.mpe,
            report.mpe_up_to[19],
            seconds
        );
    }
    println!("(paper, Table 1, 3000 samples: NN 0.246, DyNODE-Euler 0.253, DyNODE-RK4 0.272)");
    Ok(())
}
