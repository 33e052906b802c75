//! Workloads of dynode-envs: env steps per second per task (`env_<task>`), one core, uniform
//! random actions over the action spec, reset when an episode ends (terminated or truncated):
//! the protocol of `shared/bench/env_reference.py`, whose peers are dm_control (MuJoCo) and
//! gymnasium.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use dynode_envs::Env;
use dynode_envs::uniform_action;

use super::{Measurement, Workload, steps_per_second};

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload {
            name: "env_cartpole-swingup",
            run: |s| run("cartpole-swingup", s),
        },
        Workload {
            name: "env_cartpole-balance",
            run: |s| run("cartpole-balance", s),
        },
        Workload {
            name: "env_reacher-easy",
            run: |s| run("reacher-easy", s),
        },
        Workload {
            name: "env_reacher-hard",
            run: |s| run("reacher-hard", s),
        },
        Workload {
            name: "env_mountaincar-continuous",
            run: |s| run("mountaincar-continuous", s),
        },
    ]
}

/// Peer steps/s measured with env_reference.py (shared/bench/README.md's machine).
fn peer(task: &str) -> (&'static str, f64) {
    match task {
        "cartpole-swingup" | "cartpole-balance" => ("dm_control", 6_300.0),
        "reacher-easy" | "reacher-hard" => ("dm_control", 17_500.0),
        _ => ("gymnasium", 32_000.0),
    }
}

/// Steps `env` with uniform random actions for about `secs` seconds, resetting at the end of
/// each episode: (steps/s, episodes finished, reward sum). Shared with the MuJoCo workloads.
pub fn random_steps(env: &mut dyn Env, secs: f64) -> (f64, u64, f64) {
    let spec = env.action_spec().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut action = vec![0.0; spec.dim()];
    env.reset(Some(0));
    let mut episodes = 0u64;
    let mut reward_sum = 0.0;
    let sps = steps_per_second(secs, || {
        uniform_action(&spec, &mut rng, &mut action).expect("bounded action spec");
        let out = env.step(&action).expect("valid action");
        reward_sum += out.reward;
        if out.terminated || out.truncated {
            env.reset(None);
            episodes += 1;
        }
    });
    (sps, episodes, reward_sum)
}

fn run(task: &str, secs: f64) -> Measurement {
    let mut env = dynode_envs::make(task).expect("registered task");
    let (sps, episodes, reward_sum) = random_steps(env.as_mut(), secs);
    let (name, peer_sps) = peer(task);
    Measurement {
        steps_per_s: sps,
        details: vec![format!(
            "{:.0}x the {name} peer ({peer_sps:.0} steps/s); {episodes} episodes, \
             reward sum {reward_sum:.1}",
            sps / peer_sps
        )],
    }
}
