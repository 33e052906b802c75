//! SAC learns cartpole-balance: a deterministic evaluation return above 800 within 20,000
//! environment steps, with the reference code's defaults (2 x 256 ReLU, batch 128, 1000
//! random steps). A few minutes in release, so ignored by default; run it with
//!
//!     cargo test --release -p dynode-rl --test learning -- --ignored --nocapture
//!
//! (results in docs/results.md).

use std::time::Instant;

use dynode_rl::{Algorithm, NullSink, RlConfig, Trainer};

#[test]
#[ignore = "a few minutes in release: cargo test --release -p dynode-rl -- --ignored"]
fn sac_learns_cartpole_balance() {
    let mut config = RlConfig::new(Algorithm::Sac);
    config.seed = 1;
    config.total_steps = 20_000;
    config.eval.every = 2_500;
    config.eval.episodes = 5;
    let env = dynode_envs::make("cartpole-balance").unwrap();
    let mut trainer = Trainer::new(config, env).unwrap();
    let start = Instant::now();
    let mut best = f64::NEG_INFINITY;
    let mut reached = None;
    for k in 1..=8u64 {
        trainer.run_until(k * 2_500, &mut NullSink).unwrap();
        let eval = trainer.evals().last().unwrap();
        println!(
            "step {:>6}: eval return {:7.1} (episodes {:?}) after {:.1} s",
            eval.step,
            eval.mean(),
            eval.returns.iter().map(|r| r.round()).collect::<Vec<_>>(),
            start.elapsed().as_secs_f64()
        );
        best = best.max(eval.mean());
        if eval.mean() > 800.0 {
            reached = Some(eval.step);
            break;
        }
    }
    assert!(
        reached.is_some(),
        "best evaluation return {best:.1} after 20,000 steps (needs > 800)"
    );
}
