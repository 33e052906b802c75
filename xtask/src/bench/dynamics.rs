//! Workloads of dynode-dynamics: DyNODE training steps as in `torch_reference.py`
//! (`dynode_euler_h20_b64`, `dynode_rk4_h7_b64`), run through the library's own model code.

use dynode_autodiff::Init;
use dynode_dynamics::{DyNode, DynamicsModel, Loss, ModelConfig, ModelKind, Solver, Windows};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::autodiff::{mlp_gemms, randn, roofline_details};
use super::{Measurement, Workload, steps_per_second};

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload {
            name: "dynode_euler_h20_b64",
            run: |secs| dynode_step(Solver::Euler, 20, secs),
        },
        Workload {
            name: "dynode_rk4_h7_b64",
            run: |secs| dynode_step(Solver::Rk4, 7, secs),
        },
    ]
}

/// One DyNODE training step: vector field obs 5 + act 1 -> 200 x4 ELU -> 5, batch 64 windows
/// of `horizon` steps, dt 0.05, L1 path loss, backward, Adam; no normalisation, like the
/// reference workload.
fn dynode_step(solver: Solver, horizon: usize, secs: f64) -> Measurement {
    const B: usize = 64;
    const OBS: usize = 5;
    let mut config = ModelConfig::new(ModelKind::DyNode {
        solver,
        window: horizon,
        substeps: 1,
    });
    config.hidden = vec![200; 4];
    config.loss = Some(Loss::L1);
    config.normalize = false;
    config.init = Init::TorchDefault;
    config.dt = Some(0.05);
    let mut model = DyNode::<f32>::new(&config, OBS, 1, 0.05).expect("valid config");
    model.tape().set_matmul_threads(super::threads());
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let f64s = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<f64>>();
    let batch = Windows {
        batch: B,
        steps: horizon,
        obs_dim: OBS,
        act_dim: 1,
        start: f64s(randn(B * OBS, &mut rng)),
        actions: f64s(randn(horizon * B, &mut rng)),
        targets: f64s(randn(horizon * B * OBS, &mut rng)),
        rewards: vec![0.0; horizon * B],
        dts: Vec::new(),
    };
    let steps_per_s = steps_per_second(secs, || {
        model.train_on_batch(&batch).expect("finite loss");
    });
    let evaluations = horizon * if solver == Solver::Rk4 { 4 } else { 1 };
    let widths = [OBS + 1, 200, 200, 200, 200, OBS];
    let gemms: Vec<_> = (0..evaluations)
        .flat_map(|_| mlp_gemms(B, &widths, true))
        .collect();
    Measurement {
        steps_per_s,
        details: roofline_details(&gemms, steps_per_s, secs),
    }
}
