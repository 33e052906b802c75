//! Irregular time steps: a known linear system `ds/dt = A s + B u` logged at random intervals.
//! DyNODE, integrating each transition over its own duration, recovers the vector field; the
//! NN baseline that assumes a fixed step cannot predict such data, and the NN given `dt` as an
//! input does better than it.

use dynode_dynamics::{
    Dataset, DyNode, DynamicsModel, EvalSet, ModelConfig, ModelKind, Rollout, Solver, build_model,
    evaluate,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A damped oscillator with a force input: `x' = v`, `v' = -x - 0.3 v + u`.
fn field(s: &[f64], u: f64) -> [f64; 2] {
    [s[1], -s[0] - 0.3 * s[1] + u]
}

/// The exact-enough flow over `dt` with `u` held: RK4 with steps of at most 1 ms.
fn flow(s: [f64; 2], u: f64, dt: f64) -> [f64; 2] {
    let n = (dt / 1e-3).ceil() as usize;
    let h = dt / n as f64;
    let mut y = s;
    let add = |y: [f64; 2], k: [f64; 2], c: f64| [y[0] + c * k[0], y[1] + c * k[1]];
    for _ in 0..n {
        let k1 = field(&y, u);
        let k2 = field(&add(y, k1, h / 2.0), u);
        let k3 = field(&add(y, k2, h / 2.0), u);
        let k4 = field(&add(y, k3, h), u);
        y = [
            y[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            y[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        ];
    }
    y
}

/// An episode of `len` transitions at random intervals in `[0.02, 0.4]` s, random actions.
fn episode(rng: &mut ChaCha8Rng, len: usize) -> (Rollout, Vec<f64>) {
    let mut s = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
    let (mut obs, mut actions, mut dts) = (s.to_vec(), Vec::new(), Vec::new());
    for _ in 0..len {
        let (u, dt) = (rng.random_range(-1.0..1.0), rng.random_range(0.02..0.4));
        s = flow(s, u, dt);
        obs.extend(s);
        actions.push(u);
        dts.push(dt);
    }
    let rollout = Rollout {
        observations: obs,
        actions,
        rewards: vec![0.0; len],
    };
    (rollout, dts)
}

struct Data {
    train: Dataset,
    held_out: EvalSet,
}

fn data() -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut train = Dataset::new(2, 1);
    for _ in 0..30 {
        let (r, d) = episode(&mut rng, 40);
        train.push_timed(r, d).unwrap();
    }
    let held: Vec<_> = (0..8).map(|_| episode(&mut rng, 30)).collect();
    let rollouts: Vec<Rollout> = held.iter().map(|(r, _)| r.clone()).collect();
    let dts: Vec<&[f64]> = held.iter().map(|(_, d)| d.as_slice()).collect();
    let held_out = EvalSet::from_rollouts(&rollouts, 2, 1, 30)
        .unwrap()
        .with_durations(&dts)
        .unwrap();
    Data { train, held_out }
}

/// Small, quick settings shared by every model of these tests; `dt` is the nominal step.
fn small(mut c: ModelConfig) -> ModelConfig {
    c.hidden = vec![32, 32];
    c.batch_size = 32;
    c.iterations = 1500;
    c.dt = Some(0.2);
    c.seed = 3;
    c
}

fn trained(config: &ModelConfig, data: &Dataset) -> Box<dyn DynamicsModel> {
    let mut m = build_model(config, 2, 1, 0.2).unwrap();
    m.fit_normalizer(data).unwrap();
    for _ in 0..config.iterations {
        m.train_step(data).unwrap();
    }
    m
}

fn dynode_config() -> ModelConfig {
    small(ModelConfig::new(ModelKind::DyNode {
        solver: Solver::Rk4,
        window: 5,
        substeps: 1,
    }))
}

#[test]
fn dynode_recovers_the_vector_field_from_randomly_timed_samples() {
    let d = data();
    let config = dynode_config();
    let mut model = DyNode::<f32>::new(&config, 2, 1, 0.2).unwrap();
    model.fit_normalizer(&d.train).unwrap();
    for _ in 0..config.iterations {
        model.train_step(&d.train).unwrap();
    }
    // The learned ds/dt against the true one on a grid inside the data's range.
    let (mut err, mut norm) = (0.0, 0.0);
    for i in 0..9 {
        for j in 0..9 {
            for u in [-0.5, 0.0, 0.5] {
                let s = [-0.8 + 0.2 * i as f64, -0.8 + 0.2 * j as f64];
                let learned = model.vector_field(&s, &[u], 1).unwrap();
                let truth = field(&s, u);
                for k in 0..2 {
                    err += (learned[k] - truth[k]).powi(2);
                    norm += truth[k].powi(2);
                }
            }
        }
    }
    let relative = (err / norm).sqrt();
    let report = evaluate(&model, &d.held_out).unwrap();
    println!(
        "field relative RMS error {relative:.4}, held-out MPE {:.4}",
        report.mpe
    );
    assert!(relative < 0.1, "relative RMS error of the field {relative}");
    assert!(report.mpe < 0.05, "held-out MPE {}", report.mpe);
}

#[test]
fn the_fixed_step_nn_fails_on_irregular_steps_where_dynode_does_not() {
    let d = data();
    let dynode = trained(&dynode_config(), &d.train);
    let nn_fixed = trained(&small(ModelConfig::nn()), &d.train);
    let mut with_dt = small(ModelConfig::nn());
    with_dt.time_input = true;
    let nn_dt = trained(&with_dt, &d.train);
    let mpe = |m: &dyn DynamicsModel| evaluate(m, &d.held_out).unwrap().mpe;
    let (ode, fixed, timed) = (
        mpe(dynode.as_ref()),
        mpe(nn_fixed.as_ref()),
        mpe(nn_dt.as_ref()),
    );
    println!("held-out MPE: DyNODE-RK4 {ode:.4}, NN fixed-dt {fixed:.4}, NN with dt {timed:.4}");
    // The NN that assumes a fixed step cannot know how far each transition goes: several
    // times DyNODE's error. Given dt as an input it does far better (measured: close to
    // DyNODE; not asserted beyond beating the fixed-step NN).
    assert!(fixed > 3.0 * ode, "NN fixed-dt {fixed} vs DyNODE {ode}");
    assert!(timed < fixed, "NN with dt {timed} vs fixed-dt {fixed}");
    // The same data without their durations is refused by the timed rollout's checks, and a
    // fixed-step dataset cannot take a timed rollout.
    let mut mixed = Dataset::new(2, 1);
    let (r, dts) = episode(&mut ChaCha8Rng::seed_from_u64(1), 3);
    mixed.push(r.clone()).unwrap();
    assert!(mixed.push_timed(r, dts).is_err());
    let bad = dynode.rollout_timed(&[0.0, 0.0], &[0.0], &[-0.1], 1);
    assert!(bad.unwrap_err().to_string().contains("durations"));
}
