//! Workloads of dynode-rl: `sac_update_b128_h256` (one SAC update, the exact workload of
//! `shared/bench/torch_reference.py`, with its matrix-product roofline) and whole-run
//! environment steps/s of `sac` and `dynode-sac` on cartpole-swingup (fixed budgets).

use std::time::Instant;

use dynode_rl::{Algorithm, Batch, NullSink, RlConfig, Sac, SacConfig, Trainer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::autodiff::{Gemm, mlp_gemms, randn, roofline_details};
use super::{Measurement, Workload, steps_per_second};

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload {
            name: "sac_update_b128_h256",
            run: sac_update_b128_h256,
        },
        Workload {
            name: "run_sac_cartpole-swingup",
            run: run_sac,
        },
        Workload {
            name: "run_dynode-sac_cartpole-swingup",
            run: run_dynode_sac,
        },
    ]
}

/// Forward-only products of an MLP.
fn forward(g: Vec<Gemm>) -> impl Iterator<Item = Gemm> {
    g.into_iter().filter(|g| !g.ta && !g.tb)
}

/// The products of one SAC update as the tape performs them: critics forward + backward
/// (weights), target critics and actor forward on s', actor forward + backward, and the
/// frozen critics forward + backward to their input (no weight gradients).
fn sac_gemms(b: usize, obs: usize, act: usize, h: usize) -> Vec<Gemm> {
    let critic = [obs + act, h, h, 1];
    let actor = [obs, h, h, 2 * act];
    let mut g = Vec::new();
    for _ in 0..2 {
        g.extend(forward(mlp_gemms(b, &critic, false))); // targets
        g.extend(mlp_gemms(b, &critic, false)); // critic step
        // Actor step through the frozen critic: forward and input gradients only.
        g.extend(mlp_gemms(b, &critic, true).into_iter().filter(|g| !g.ta));
    }
    g.extend(forward(mlp_gemms(b, &actor, false))); // a' ~ π(s')
    g.extend(mlp_gemms(b, &actor, false)); // actor step
    g
}

/// torch_reference.py's `sac`: obs 5, act 1, batch 128, 2 x 256 ReLU, twin critics and
/// targets, actor, temperature, Polyak.
fn sac_update_b128_h256(secs: f64) -> Measurement {
    const B: usize = 128;
    let (obs, act) = (5, 1);
    let mut sac = Sac::new(obs, act, &SacConfig::default(), 0).expect("valid config");
    sac.tape().set_matmul_threads(super::threads());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let f64s = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<f64>>();
    let batch = Batch {
        size: B,
        obs: f64s(randn(B * obs, &mut rng)),
        actions: (0..B * act).map(|_| rng.random_range(-1.0..1.0)).collect(),
        rewards: f64s(randn(B, &mut rng)),
        next_obs: f64s(randn(B * obs, &mut rng)),
        terminated: vec![false; B],
    };
    let steps_per_s = steps_per_second(secs, || {
        sac.update(&batch).expect("finite update");
    });
    let gemms = sac_gemms(B, obs, act, 256);
    Measurement {
        steps_per_s,
        details: roofline_details(&gemms, steps_per_s, secs),
    }
}

/// Environment steps/s of a whole run (acting, env, replay, model training, updates) over a
/// fixed budget after the random initial steps (`secs` is not used: the budget is fixed so
/// that model-training rounds are amortised the same way every time).
fn whole_run(mut config: RlConfig, budget: u64) -> Measurement {
    config.eval.every = 0;
    config.matmul_threads = super::threads();
    config.total_steps = config.learning_starts + budget;
    let env = dynode_envs::make("cartpole-swingup").expect("registered task");
    let mut trainer = Trainer::new(config.clone(), env).expect("valid config");
    trainer
        .run_until(config.learning_starts, &mut NullSink)
        .expect("random steps");
    let start = Instant::now();
    trainer
        .run_until(config.total_steps, &mut NullSink)
        .expect("run");
    let secs = start.elapsed().as_secs_f64();
    Measurement {
        steps_per_s: budget as f64 / secs,
        details: vec![format!(
            "{budget} env steps from step {} ({} SAC updates, {:.1} s)",
            config.learning_starts,
            trainer.agent().updates(),
            secs
        )],
    }
}

/// SAC with the reference defaults: 1000 steps after the 1000 random ones.
fn run_sac(_secs: f64) -> Measurement {
    whole_run(RlConfig::new(Algorithm::Sac), 1000)
}

/// DyNODE-SAC with the defaults (DyNODE-RK4 4 x 200 ELU, H = 10 expansion, learned reward,
/// 125 model steps every 250 env steps) except a 100-step model warm-up and value expansion
/// from the first update, over 250 steps (one model-training round).
fn run_dynode_sac(_secs: f64) -> Measurement {
    let mut c = RlConfig::new(Algorithm::DynodeSac);
    c.model_training.warmup_steps = 100;
    c.mve.start_step = c.learning_starts;
    whole_run(c, 250)
}
