//! Workloads of dynode-rl: `sac_update_b128_h256` (one SAC update, the exact workload of
//! `shared/bench/torch_reference.py`, with its matrix-product roofline) and whole-run
//! environment steps/s of `sac`, `mve-sac` and `dynode-sac` on cartpole-swingup (fixed
//! budgets), each with the matrix-product FLOPs of one env step counted from the shapes
//! (update, value expansion, model training amortised, acting) and the fraction of the
//! core's FMA peak the run reaches on them.

use std::collections::BTreeMap;
use std::time::Instant;

use dynode_dynamics::{ModelConfig, ModelKind, Solver};
use dynode_rl::{Algorithm, Batch, NullSink, RewardSource, RlConfig, Sac, SacConfig, Trainer};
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
            name: "run_mve-sac_cartpole-swingup",
            run: run_mve_sac,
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

/// The critic step on `rows` rows (both critics, forward + backward to the weights).
fn critic_step_gemms(rows: usize, critic: &[usize]) -> Vec<Gemm> {
    let mut g = mlp_gemms(rows, critic, false);
    g.extend(mlp_gemms(rows, critic, false));
    g
}

/// The actor step on `b` states: actor forward + backward, both frozen critics forward and
/// backward to their input (no weight gradients).
fn actor_step_gemms(b: usize, actor: &[usize], critic: &[usize]) -> Vec<Gemm> {
    let mut g = mlp_gemms(b, actor, false);
    for _ in 0..2 {
        g.extend(mlp_gemms(b, critic, true).into_iter().filter(|g| !g.ta));
    }
    g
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
    }
    g.extend(forward(mlp_gemms(b, &actor, false))); // a' ~ π(s')
    g.extend(critic_step_gemms(b, &critic));
    g.extend(actor_step_gemms(b, &actor, &critic));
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

/// Products with how often each runs per environment step, by part of the step.
#[derive(Default)]
struct StepProducts {
    parts: Vec<(&'static str, Vec<(Gemm, f64)>)>,
}

impl StepProducts {
    fn add(&mut self, part: &'static str, gemms: impl IntoIterator<Item = Gemm>, times: f64) {
        let list = match self.parts.iter_mut().find(|(p, _)| *p == part) {
            Some((_, l)) => l,
            None => {
                self.parts.push((part, Vec::new()));
                &mut self.parts.last_mut().expect("just pushed").1
            }
        };
        list.extend(gemms.into_iter().map(|g| (g, times)));
    }

    fn flops_of(list: &[(Gemm, f64)]) -> f64 {
        list.iter().map(|(g, t)| g.flops() * t).sum()
    }

    fn flops(&self) -> f64 {
        self.parts.iter().map(|(_, l)| Self::flops_of(l)).sum()
    }
}

/// Evaluations of the model's network per predicted control step (solver stages x
/// sub-steps; 1 for the NN).
fn evaluations_per_step(m: &ModelConfig) -> usize {
    match m.kind {
        ModelKind::Nn => 1,
        ModelKind::DyNode {
            solver, substeps, ..
        } => {
            let stages = match solver {
                Solver::Euler => 1,
                Solver::Midpoint => 2,
                Solver::Rk4 => 4,
            };
            stages * substeps
        }
    }
}

/// The products of one environment step of `c` (obs `obs`, act `act`) when the run does
/// `updates` SAC updates and `model_steps` model training steps per env step. Counted for the
/// default delays (`actor_update_every = target_update_every = 1`) and value expansion on.
fn run_products(
    c: &RlConfig,
    obs: usize,
    act: usize,
    updates: f64,
    model_steps: f64,
) -> StepProducts {
    let s = &c.sac;
    let b = s.batch_size;
    let widths = |input: usize, output: usize| {
        let mut w = vec![input];
        w.extend(&s.hidden);
        w.push(output);
        w
    };
    let (actor, critic) = (widths(obs, 2 * act), widths(obs + act, 1));
    let mut p = StepProducts::default();
    p.add("acting", forward(mlp_gemms(1, &actor, false)), 1.0);
    let Some(m) = c.model_config() else {
        let mut g = Vec::new();
        for _ in 0..2 {
            g.extend(forward(mlp_gemms(b, &critic, false)));
        }
        g.extend(forward(mlp_gemms(b, &actor, false)));
        p.add("update", g, updates);
        p.add("update", critic_step_gemms(b, &critic), updates);
        p.add("update", actor_step_gemms(b, &actor, &critic), updates);
        return p;
    };
    let h = c.mve.horizon;
    p.add("update", critic_step_gemms((h + 1) * b, &critic), updates);
    p.add("update", actor_step_gemms(b, &actor, &critic), updates);
    // Value expansion: the policy at s_1..s_{H+1}, the model and reward at steps 1..H, the
    // target critics at s_{H+1}.
    let mut net = vec![obs + act];
    net.extend(&m.hidden);
    net.push(obs);
    let evals = evaluations_per_step(&m);
    let head = m.reward_head.as_ref().map(|r| {
        let mut w = vec![obs + act];
        w.extend(&r.hidden);
        w.push(1);
        w
    });
    let reward = head
        .as_ref()
        .filter(|_| c.mve.reward == RewardSource::Learned);
    let x = "expansion";
    p.add(
        x,
        forward(mlp_gemms(b, &actor, false)),
        updates * (h + 1) as f64,
    );
    p.add(x, forward(mlp_gemms(b, &critic, false)), updates * 2.0);
    p.add(
        x,
        forward(mlp_gemms(b, &net, false)),
        updates * (h * evals) as f64,
    );
    if let Some(r) = reward {
        p.add(x, forward(mlp_gemms(b, r, false)), updates * h as f64);
    }
    // Model training: every network evaluation of the window forward and backward (input
    // gradients wherever the state depends on the parameters: all but the first evaluation
    // for DyNODE's rollout, none for the NN's teacher-forced steps); the reward head on every
    // step of the windows, one product over `window x batch` rows (training rules revision 2).
    let mb = m.batch_size;
    let t = "model training";
    match m.kind {
        ModelKind::Nn => p.add(t, mlp_gemms(mb, &net, false), model_steps),
        ModelKind::DyNode { window, .. } => {
            let n = window * evals;
            p.add(t, mlp_gemms(mb, &net, false), model_steps);
            p.add(t, mlp_gemms(mb, &net, true), model_steps * (n - 1) as f64);
        }
    }
    if let Some(r) = &head {
        p.add(t, mlp_gemms(m.window() * mb, r, false), model_steps);
    }
    p
}

/// A product's shape and transposes: `(m, k, n, ta, tb)`.
type Shape = (usize, usize, usize, bool, bool);

/// Seconds faer alone takes for `list` (each distinct product timed on its own, on
/// `--threads` threads, weighted by how often it runs).
fn faer_seconds(list: &[(Gemm, f64)]) -> f64 {
    let mut times: BTreeMap<Shape, (Gemm, f64)> = BTreeMap::new();
    for &(g, t) in list {
        times
            .entry((g.m, g.k, g.n, g.ta, g.tb))
            .or_insert((g, 0.0))
            .1 += t;
    }
    times
        .values()
        .map(|&(g, t)| super::autodiff::time_gemms(&[g], 0.05).0 * t)
        .sum()
}

/// CPU seconds (user + system) this process has used, from `/proc/self/stat` (`None` where
/// that file does not exist). Printed beside the wall time: on a shared machine the wall time
/// also counts the time other processes held the cores.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (in parentheses): utime and stime are the 12th and 13th.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on every Linux configuration cargo targets.
    Some(ticks / 100.0)
}

/// Environment steps/s of a whole run (acting, env, replay, model training, updates) over a
/// fixed budget after the random initial steps (`secs` is not used: the budget is fixed so
/// that model-training rounds are amortised the same way every time), the matrix-product
/// FLOPs of one env step and the fraction of the FMA peak reached on them.
fn whole_run(mut config: RlConfig, budget: u64) -> Measurement {
    config.eval.every = 0;
    config.matmul_threads = super::threads();
    config.total_steps = config.learning_starts + budget;
    let env = dynode_envs::make("cartpole-swingup").expect("registered task");
    let (obs, act) = (env.observation_spec().dim(), env.action_spec().dim());
    let mut trainer = Trainer::new(config.clone(), env).expect("valid config");
    if config.matmul_threads >= 2 {
        eprintln!("threads: {}", trainer.thread_plan());
    }
    trainer
        .run_until(config.learning_starts, &mut NullSink)
        .expect("random steps");
    let counts = |t: &Trainer| (t.agent().updates(), t.model().map_or(0, |m| m.iteration()));
    let before = counts(&trainer);
    let cpu_start = cpu_seconds();
    let start = Instant::now();
    trainer
        .run_until(config.total_steps, &mut NullSink)
        .expect("run");
    let secs = start.elapsed().as_secs_f64();
    let cpu = cpu_start.zip(cpu_seconds()).map(|(a, b)| b - a);
    let after = counts(&trainer);
    let (updates, model_steps) = (after.0 - before.0, after.1 - before.1);
    let per_step = |n: u64| n as f64 / budget as f64;
    let products = run_products(&config, obs, act, per_step(updates), per_step(model_steps));
    let steps_per_s = budget as f64 / secs;
    let flops = products.flops();
    let parts: Vec<String> = products
        .parts
        .iter()
        .map(|(name, l)| format!("{name} {:.1}", StepProducts::flops_of(l) / 1e6))
        .collect();
    let all: Vec<(Gemm, f64)> = products.parts.iter().flat_map(|(_, l)| l.clone()).collect();
    let t_mm = faer_seconds(&all);
    let achieved = flops * steps_per_s / 1e9;
    let threads = super::threads();
    let mut details = vec![
        format!(
            "{budget} env steps from step {} ({updates} SAC updates, {model_steps} model \
             steps, {secs:.1} s wall, {} CPU)",
            config.learning_starts,
            cpu.map_or("?".into(), |c| format!("{c:.1} s"))
        ),
        format!(
            "{:.1} MFLOP of matrix products per env step ({})",
            flops / 1e6,
            parts.join(", ")
        ),
        format!(
            "faer alone on these products: {:.2} ms/env step ({:.1} GFLOP/s) = bound {:.1} \
             env steps/s; roofline fraction {:.2}",
            t_mm * 1e3,
            flops / t_mm / 1e9,
            1.0 / t_mm,
            steps_per_s * t_mm
        ),
    ];
    details.push(match super::fma_peak_gflops() {
        Some(peak) => format!(
            "fraction of the FMA peak {:.2} of one core{} (products {achieved:.1} GFLOP/s \
             achieved; {peak:.1} GFLOP/s per core)",
            achieved / peak,
            if threads > 1 {
                format!(
                    ", {:.2} of {threads} cores",
                    achieved / peak / threads as f64
                )
            } else {
                String::new()
            }
        ),
        None => "fraction of the FMA peak: not measured".into(),
    });
    Measurement {
        steps_per_s,
        details,
    }
}

/// SAC with the reference defaults: 1000 steps after the 1000 random ones.
fn run_sac(_secs: f64) -> Measurement {
    whole_run(RlConfig::new(Algorithm::Sac), 1000)
}

/// `algorithm` with the defaults except a 100-step model warm-up and value expansion from the
/// first update, over 250 steps (one model-training round of 125 steps, as the schedule
/// amortises it in a full run).
fn run_with_expansion(algorithm: Algorithm) -> Measurement {
    let mut c = RlConfig::new(algorithm);
    c.model_training.warmup_steps = 100;
    c.mve.start_step = c.learning_starts;
    whole_run(c, 250)
}

/// MVE-SAC (the NN baseline model 4 x 200 SiLU, H = 10, learned reward).
fn run_mve_sac(_secs: f64) -> Measurement {
    run_with_expansion(Algorithm::MveSac)
}

/// DyNODE-SAC with the defaults (DyNODE-RK4 4 x 200 ELU, H = 10 expansion, learned reward,
/// 125 model steps every 250 env steps).
fn run_dynode_sac(_secs: f64) -> Measurement {
    run_with_expansion(Algorithm::DynodeSac)
}
