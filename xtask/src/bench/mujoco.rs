//! Workloads of dynode-mujoco: env steps per second of cheetah-run and walker-walk on the MuJoCo
//! engine (`env_<task>`), with the protocol of `envs.rs` (one core, uniform random actions,
//! reset at the end of an episode). When MuJoCo is missing the workload prints an error line
//! and reports NaN instead of aborting the bench.

use super::{Measurement, Workload};

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload {
            name: "env_cheetah-run",
            run: |s| run("cheetah-run", s),
        },
        Workload {
            name: "env_walker-walk",
            run: |s| run("walker-walk", s),
        },
    ]
}

/// dm_control's Python loop on these tasks, steps/s (measured on this machine, issue 8).
fn peer(task: &str) -> f64 {
    match task {
        "cheetah-run" => 18_800.0,
        _ => 5_400.0,
    }
}

fn run(task: &str, secs: f64) -> Measurement {
    let mut env = match dynode_mujoco::make(task) {
        Ok(env) => env,
        Err(e) => {
            eprintln!("error: env_{task}: {e}");
            return Measurement {
                steps_per_s: f64::NAN,
                details: vec![format!("error: {e}")],
            };
        }
    };
    let (sps, episodes, reward_sum) = super::envs::random_steps(env.as_mut(), secs);
    let peer_sps = peer(task);
    let lib = dynode_mujoco::library()
        .map(|l| l.version().to_string())
        .unwrap_or_default();
    Measurement {
        steps_per_s: sps,
        details: vec![format!(
            "{:.2}x the dm_control peer ({peer_sps:.0} steps/s); MuJoCo {lib}; {episodes} \
             episodes, reward sum {reward_sum:.1}",
            sps / peer_sps
        )],
    }
}
