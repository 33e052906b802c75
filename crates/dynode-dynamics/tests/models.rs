//! Model tests: DyNODE-Euler with H = 1 is a residual one-step model, path-loss gradients pass
//! gradcheck, DyNODE recovers a known linear vector field, checkpoints round-trip bit for bit,
//! checkpoints of other training rules refuse to train, bad input (a hand-edited checkpoint
//! included) is an error.

use dynode_autodiff::{GradcheckConfig, Init, gradcheck};
use dynode_dynamics::{
    CorruptCheckpoint, Dataset, DyNode, DynamicsError, DynamicsModel, Loss, ModelCheckpoint,
    ModelConfig, ModelKind, NnModel, NormalizerError, Rollout, Solver, Windows, load_model,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// ds/dt = A s + B a with A = [[0, 1], [-2, -0.5]], B = [0, 1]ᵀ.
fn linear_field(s: &[f64], a: f64) -> [f64; 2] {
    [s[1], -2.0 * s[0] - 0.5 * s[1] + a]
}

/// Exact-enough step of the linear system (RK4, 50 sub-steps).
fn linear_step(s: [f64; 2], a: f64, dt: f64) -> [f64; 2] {
    let h = dt / 50.0;
    let mut y = s;
    for _ in 0..50 {
        let k1 = linear_field(&y, a);
        let k2 = linear_field(&[y[0] + h / 2.0 * k1[0], y[1] + h / 2.0 * k1[1]], a);
        let k3 = linear_field(&[y[0] + h / 2.0 * k2[0], y[1] + h / 2.0 * k2[1]], a);
        let k4 = linear_field(&[y[0] + h * k3[0], y[1] + h * k3[1]], a);
        for j in 0..2 {
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    y
}

fn linear_dataset(rollouts: usize, len: usize, dt: f64, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Dataset::new(2, 1);
    for _ in 0..rollouts {
        let mut s = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let (mut obs, mut actions) = (s.to_vec(), Vec::new());
        for _ in 0..len {
            let a = rng.random_range(-1.0..1.0);
            s = linear_step(s, a, dt);
            actions.push(a);
            obs.extend(s);
        }
        data.push(Rollout {
            observations: obs,
            actions,
            rewards: vec![0.0; len],
        })
        .unwrap();
    }
    data
}

#[test]
fn dynode_euler_h1_is_a_residual_one_step_model() {
    let dt = 0.05;
    let mut euler = ModelConfig::new(ModelKind::DyNode {
        solver: Solver::Euler,
        window: 1,
        substeps: 1,
    });
    euler.hidden = vec![16, 16];
    euler.normalize = false;
    euler.seed = 3;
    let mut nn = euler.clone();
    nn.kind = ModelKind::Nn;
    nn.activation = Some(euler.activation());
    let dynode = DyNode::<f64>::new(&euler, 2, 1, dt).unwrap();
    let one_step = NnModel::<f64>::new(&nn, 2, 1, dt).unwrap();
    // Same seed, same widths: the same network.
    assert_eq!(
        dynode.tape().snapshot(&dynode.params()).params,
        one_step.tape().snapshot(&one_step.params()).params
    );
    let obs = [0.3, -0.7, 1.2, 0.4, -0.1, 0.05];
    let act = [0.5, -1.0, 0.25];
    let a = dynode.predict(&obs, &act, 3).unwrap();
    let b = one_step.predict(&obs, &act, 3).unwrap();
    for i in 0..6 {
        // s + dt f(s, a) against s + f(s, a): the increments differ by the factor dt.
        let (da, db) = (a[i] - obs[i], b[i] - obs[i]);
        assert!(
            (da - dt * db).abs() < 1e-14,
            "element {i}: {da} vs {dt} * {db}"
        );
    }
}

#[test]
fn path_loss_gradients_pass_gradcheck() {
    for (solver, loss) in [
        (Solver::Euler, Loss::Mse),
        (Solver::Rk4, Loss::L1),
        (Solver::Midpoint, Loss::L1),
    ] {
        let mut cfg = ModelConfig::new(ModelKind::DyNode {
            solver,
            window: 4,
            substeps: 2,
        });
        cfg.hidden = vec![6, 6];
        cfg.loss = Some(loss);
        cfg.init = Init::XavierUniform { gain: 1.0 };
        let mut model = DyNode::<f64>::new(&cfg, 2, 1, 0.1).unwrap();
        let data = linear_dataset(3, 10, 0.1, 1);
        // Normalisation on, so the gradient also flows through the output map.
        model.fit_normalizer(&data).unwrap();
        let batch = data
            .sample_windows(3, 4, &mut ChaCha8Rng::seed_from_u64(2))
            .unwrap();
        let params = model.params();
        let report = gradcheck(
            model.tape(),
            &params,
            |_| model.training_loss(&batch).unwrap(),
            GradcheckConfig::default(),
        )
        .unwrap_or_else(|e| panic!("{solver:?}/{loss:?}: {e}"));
        // (obs 2 + act 1) -> 6 -> 6 -> 2: every weight and bias checked.
        assert_eq!(report.checked, (3 * 6 + 6) + (6 * 6 + 6) + (6 * 2 + 2));
    }
}

#[test]
fn dynode_learns_a_linear_vector_field_within_one_percent() {
    let dt = 0.05;
    let data = linear_dataset(40, 50, dt, 7);
    let mut cfg = ModelConfig::dynode_rk4();
    cfg.kind = ModelKind::DyNode {
        solver: Solver::Rk4,
        // A short path loss: longer windows weight compounding errors and, at this budget,
        // leave the field less exact (measured: H = 1: 0.47%, 2: 0.61%, 3: 0.76%, 5: 1.04%).
        window: 2,
        substeps: 1,
    };
    cfg.hidden = vec![64, 64];
    cfg.loss = Some(Loss::Mse);
    cfg.batch_size = 128;
    cfg.seed = 11;
    let mut model = DyNode::<f32>::new(&cfg, 2, 1, dt).unwrap();
    model.fit_normalizer(&data).unwrap();
    for i in 0..5000 {
        // A step schedule settles the fit (Adam's noise floor at lr 1e-3 is ~1%).
        match i {
            2500 => model_lr(&mut model, 3e-4),
            4000 => model_lr(&mut model, 1e-4),
            _ => {}
        }
        model.train_step(&data).unwrap();
    }
    // A NaN input is an error (ELU would pass it on, a ReLU-like one would hide it).
    let e = model.vector_field(&[f64::NAN, 0.0], &[0.0], 1).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    // A learning rate that would make every weight NaN, or ascend, is an error.
    assert!(model.set_learning_rate(f64::NAN).is_err());
    assert!(model.set_learning_rate(-1e-3).is_err());
    // Compare on every training transition's state and action.
    let (mut err, mut norm) = (0.0, 0.0);
    for r in data.rollouts() {
        let n = r.len();
        let obs = &r.observations[..n * 2];
        let f = model.vector_field(obs, &r.actions, n).unwrap();
        for t in 0..n {
            let want = linear_field(&obs[2 * t..2 * t + 2], r.actions[t]);
            err += ((f[2 * t] - want[0]).powi(2) + (f[2 * t + 1] - want[1]).powi(2)).sqrt();
            norm += (want[0].powi(2) + want[1].powi(2)).sqrt();
        }
    }
    let relative = err / norm;
    println!("relative vector-field error {relative:.5}");
    assert!(
        relative < 0.01,
        "relative error of the learned field {relative}"
    );
}

fn model_lr(model: &mut DyNode<f32>, lr: f64) {
    model.set_learning_rate(lr).unwrap();
}

fn small_config(kind: ModelKind) -> ModelConfig {
    let mut cfg = ModelConfig::new(kind);
    cfg.hidden = vec![16, 16];
    cfg.batch_size = 8;
    cfg.state_noise_std = 0.01;
    cfg
}

/// The reward head trains on every step of a window (training rules revision 2): its loss is
/// the MSE of its predictions at the state before each step, and a reward that comes only on
/// a window's last step is learned. Revision 1 trained it on the first step only: with these
/// windows it never saw a non-zero reward, so the last assertion fails under it.
#[test]
fn reward_head_trains_on_every_step_of_a_window() {
    let (batch, steps, o, a) = (4, 3, 2, 1);
    let mut cfg = small_config(ModelKind::DyNode {
        solver: Solver::Rk4,
        window: steps,
        substeps: 1,
    });
    cfg.normalize = false; // predict_reward then sees the training inputs as they are
    cfg.state_noise_std = 0.0;
    cfg.optimizer.lr = 3e-3; // 12 rows to fit: converges in a few hundred steps
    cfg.reward_head = Some(dynode_dynamics::RewardHeadConfig {
        hidden: vec![16, 16],
        ..Default::default()
    });
    assert_eq!(cfg.training_rules(), 2);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut uniform =
        |n: usize| -> Vec<f64> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let mut w = Windows::zeros(batch, steps, o, a);
    w.start = uniform(batch * o);
    w.actions = uniform(steps * batch * a);
    w.targets = uniform(steps * batch * o);
    // Reward 0.8 on the last step of every window only (mountain car's goal is the last
    // transition of its episode, which a window never runs past).
    w.rewards = (0..steps * batch)
        .map(|i| if i / batch == steps - 1 { 0.8 } else { 0.0 })
        .collect();
    let mut m = DyNode::<f64>::new(&cfg, o, a, 0.05).unwrap();
    // The states before each step: the start, then the recorded states.
    let before: Vec<f64> = w
        .start
        .iter()
        .chain(&w.targets[..(steps - 1) * batch * o])
        .copied()
        .collect();
    let predicted = |m: &DyNode<f64>, k: usize| {
        m.predict_reward(
            &before[k * batch * o..(k + 1) * batch * o],
            w.actions_at(k),
            batch,
        )
        .unwrap()
        .unwrap()
    };
    let expected: f64 = (0..steps)
        .flat_map(|k| {
            let r = &w.rewards[k * batch..(k + 1) * batch];
            predicted(&m, k)
                .into_iter()
                .zip(r)
                .map(|(p, r)| (p - r) * (p - r))
                .collect::<Vec<_>>()
        })
        .sum::<f64>()
        / (steps * batch) as f64;
    let first_only: f64 = predicted(&m, 0).iter().map(|p| p * p).sum::<f64>() / batch as f64;
    let got = m.train_on_batch(&w).unwrap().reward_loss.unwrap();
    assert!(
        (got - expected).abs() < 1e-12,
        "reward loss {got}, the MSE over all steps {expected}"
    );
    assert!(
        (got - first_only).abs() > 1e-3,
        "{got} is the first step's MSE {first_only}"
    );
    for _ in 0..600 {
        m.train_on_batch(&w).unwrap();
    }
    let last = predicted(&m, steps - 1);
    assert!(
        last.iter().all(|&p| (p - 0.8).abs() < 0.1),
        "last-step rewards predicted {last:?}"
    );
    let first = predicted(&m, 0);
    assert!(
        first.iter().all(|&p| p.abs() < 0.1),
        "first-step rewards predicted {first:?}"
    );
}

/// A tanh reward head predicts at most 1, so it cannot learn a reward of 60 (mountain car's
/// goal gives 100); with `scale: 100` the same head does. Scale 1 is the reference code's head
/// bit for bit and is left out of the written config; a scale of 0 or NaN is a config error.
#[test]
fn a_scaled_reward_head_covers_rewards_beyond_its_activation() {
    let (batch, o, a) = (8, 2, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut w = Windows::zeros(batch, 1, o, a);
    w.start = (0..batch * o)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    w.actions = (0..batch * a)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    w.targets = w.start.clone();
    w.rewards = (0..batch)
        .map(|i| if i % 2 == 0 { 60.0 } else { 0.0 })
        .collect();
    let learned = |scale: f64| {
        let mut cfg = small_config(ModelKind::Nn);
        cfg.normalize = false;
        cfg.state_noise_std = 0.0;
        cfg.optimizer.lr = 3e-3;
        cfg.reward_head = Some(dynode_dynamics::RewardHeadConfig {
            hidden: vec![16, 16],
            scale,
            ..Default::default()
        });
        let mut m = NnModel::<f64>::new(&cfg, o, a, 0.05).unwrap();
        for _ in 0..800 {
            m.train_on_batch(&w).unwrap();
        }
        m.predict_reward(&w.start, &w.actions, batch)
            .unwrap()
            .unwrap()
    };
    let capped = learned(1.0);
    assert!(capped.iter().all(|&r| r <= 1.0), "{capped:?}");
    let scaled = learned(100.0);
    for (p, r) in scaled.iter().zip(&w.rewards) {
        assert!((p - r).abs() < 3.0, "predicted {p} for {r}: {scaled:?}");
    }

    let mut cfg = ModelConfig::nn();
    cfg.reward_head = Some(Default::default());
    assert_eq!(cfg.reward_head.as_ref().unwrap().range(), (-1.0, 1.0));
    let text = serde_json::to_string(&cfg).unwrap();
    assert!(!text.contains("scale"), "{text}");
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        cfg.reward_head.as_mut().unwrap().scale = bad;
        match cfg.validate() {
            Err(DynamicsError::Config { field, .. }) => assert_eq!(field, "reward_head.scale"),
            other => panic!("scale {bad}: {other:?}"),
        }
    }
}

#[test]
fn checkpoints_round_trip_and_resume_bit_for_bit() {
    let data = linear_dataset(5, 20, 0.05, 3);
    for kind in [
        ModelKind::Nn,
        ModelKind::DyNode {
            solver: Solver::Rk4,
            window: 3,
            substeps: 1,
        },
    ] {
        let mut cfg = small_config(kind);
        cfg.reward_head = Some(Default::default());
        let mut a = dynode_dynamics::build_model(&cfg, 2, 1, 0.05).unwrap();
        a.fit_normalizer(&data).unwrap();
        for _ in 0..5 {
            a.train_step(&data).unwrap();
        }
        let json = serde_json::to_string(&a.checkpoint()).unwrap();
        let ckpt: ModelCheckpoint = serde_json::from_str(&json).unwrap();
        let mut b = load_model(&ckpt).unwrap();
        assert_eq!(
            b.checkpoint(),
            a.checkpoint(),
            "{}: restored state differs",
            cfg.name()
        );
        // Training on from the checkpoint matches training on without interruption.
        for _ in 0..5 {
            let (ma, mb) = (a.train_step(&data).unwrap(), b.train_step(&data).unwrap());
            assert_eq!(ma.loss.to_bits(), mb.loss.to_bits());
            // Measured without grad_clip too (it used to be NaN unless clipping was on).
            assert!(cfg.grad_clip.is_none());
            assert!(
                ma.grad_norm.is_finite() && ma.grad_norm > 0.0,
                "{}",
                ma.grad_norm
            );
            assert_eq!(ma.grad_norm.to_bits(), mb.grad_norm.to_bits());
        }
        let obs = [0.1, 0.2];
        let pa = a.rollout(&obs, &[0.5, -0.5, 0.3], 1).unwrap();
        let pb = b.rollout(&obs, &[0.5, -0.5, 0.3], 1).unwrap();
        assert_eq!(pa, pb);
        assert!(a.predict_reward(&obs, &[0.5], 1).unwrap().is_some());
        // A checkpoint of another config is refused and changes nothing.
        let other = dynode_dynamics::build_model(&small_config(ModelKind::Nn), 2, 1, 0.05)
            .unwrap()
            .checkpoint();
        if cfg.kind != ModelKind::Nn || other.config != cfg {
            let before = b.checkpoint();
            assert!(b.restore(&other).is_err());
            assert_eq!(b.checkpoint(), before);
        }
    }
}

/// A checkpoint records the revision of the training rules its model was trained under. A
/// model restored from one of another revision predicts as it did, but refuses to train on
/// (which would give a model of two rules), and says so before anything changes; a checkpoint
/// written before checkpoints recorded it is taken to be this build's.
#[test]
fn a_checkpoint_of_other_training_rules_predicts_but_refuses_to_train() {
    let data = linear_dataset(5, 20, 0.05, 3);
    let mut cfg = small_config(ModelKind::DyNode {
        solver: Solver::Rk4,
        window: 3,
        substeps: 1,
    });
    cfg.reward_head = Some(Default::default());
    assert_eq!(cfg.training_rules(), 2);
    let mut a = dynode_dynamics::build_model(&cfg, 2, 1, 0.05).unwrap();
    a.fit_normalizer(&data).unwrap();
    a.train_step(&data).unwrap();
    let ckpt = a.checkpoint();
    assert_eq!(ckpt.training_rules, Some(2));
    assert!(ckpt.check_training_rules().is_ok());

    let mut old = ckpt.clone();
    old.training_rules = Some(1);
    let from_1_to_2 = |e: &DynamicsError| {
        matches!(
            e,
            DynamicsError::OtherTrainingRules {
                recorded: 1,
                current: 2
            }
        )
    };
    let e = old.check_training_rules().unwrap_err();
    assert!(from_1_to_2(&e), "{e}");
    let mut b = load_model(&old).unwrap();
    let (obs, actions) = ([0.1, 0.2], [0.5, -0.5, 0.3]);
    assert_eq!(
        b.rollout(&obs, &actions, 1).unwrap(),
        a.rollout(&obs, &actions, 1).unwrap()
    );
    let e = b.train_step(&data).unwrap_err();
    assert!(from_1_to_2(&e), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("revision 1") && msg.contains("revision 2"),
        "{msg}"
    );
    // Nothing moved, and its checkpoint still records the older revision.
    assert!(
        b.checkpoint() == old,
        "a refused training step changed the model"
    );

    // Written before checkpoints recorded the revision: no field, taken as this build's.
    let json = serde_json::to_string(&ckpt).unwrap();
    assert!(json.contains("\"training_rules\":2"), "{json}");
    let unrecorded: ModelCheckpoint =
        serde_json::from_str(&json.replace(",\"training_rules\":2", "")).unwrap();
    assert_eq!(unrecorded.training_rules, None);
    let mut c = load_model(&unrecorded).unwrap();
    c.train_step(&data).unwrap();
    assert_eq!(c.checkpoint().training_rules, Some(2));
}

/// A checkpoint edited by hand: its normaliser's vectors of the wrong length, stds of 0,
/// negative, tiny or non-finite, non-finite or absurd means, an output map beyond f32, a bad
/// dt. Each is refused by `validate`, `load_model` and `restore` with what is wrong, and
/// `restore` changes nothing (these used to panic with an index out of bounds, or load a
/// model whose predictions were NaN).
#[test]
fn corrupt_checkpoints_are_refused_before_anything_is_restored() {
    let data = linear_dataset(5, 20, 0.05, 3);
    for kind in [
        ModelKind::Nn,
        ModelKind::DyNode {
            solver: Solver::Rk4,
            window: 2,
            substeps: 1,
        },
    ] {
        let cfg = small_config(kind);
        let mut a = dynode_dynamics::build_model(&cfg, 2, 1, 0.05).unwrap();
        // An unfitted model's checkpoint (the identity normaliser) is valid.
        a.checkpoint().validate().unwrap();
        a.fit_normalizer(&data).unwrap();
        a.train_step(&data).unwrap();
        let good = a.checkpoint();
        good.validate().unwrap();
        type Edit = Box<dyn Fn(&mut ModelCheckpoint)>;
        let mut cases: Vec<(String, Edit, &str)> = Vec::new();
        for (field, _) in good.normalizer.fields() {
            for delta in [-1isize, 1] {
                let edit: Edit = Box::new(move |c: &mut ModelCheckpoint| {
                    let v = field_mut(c, field);
                    if delta < 0 {
                        v.pop();
                    } else {
                        v.push(1.0);
                    }
                });
                cases.push((
                    format!("{field} {delta:+}"),
                    edit,
                    "values, but the model's",
                ));
            }
        }
        for (field, value, want) in [
            ("obs_std", 0.0, "a std must be finite"),
            ("obs_std", -1.0, "a std must be finite"),
            ("act_std", 1e-9, "a std must be finite"),
            ("delta_std", f64::NAN, "a std must be finite"),
            ("obs_std", f64::INFINITY, "a std must be finite"),
            ("delta_std", 1e200, "a std must be finite"),
            ("obs_mean", f64::NAN, "a mean must be finite"),
            ("act_mean", f64::NEG_INFINITY, "a mean must be finite"),
            ("obs_mean", 1e308, "a mean must be finite"),
        ] {
            let edit: Edit = Box::new(move |c: &mut ModelCheckpoint| {
                field_mut(c, field)[0] = value;
            });
            cases.push((format!("{field}[0] = {value}"), edit, want));
        }
        // Stds within range whose ratio f32 cannot hold.
        let edit: Edit = Box::new(|c: &mut ModelCheckpoint| {
            c.normalizer.obs_std[1] = 1e-8;
            c.normalizer.delta_std[1] = 1e150;
        });
        cases.push(("output map".into(), edit, "32-bit floats cannot hold"));
        for dt in [0.0, -0.05, f64::NAN] {
            let edit: Edit = Box::new(move |c: &mut ModelCheckpoint| c.dt = dt);
            cases.push((format!("dt {dt}"), edit, "the control interval"));
        }
        for (case, edit, want) in cases {
            let mut bad = good.clone();
            edit(&mut bad);
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains(want), "{} {case}: {e}", cfg.name());
            // Loaded from scratch, as `evaluate`, `export` and a resumed run do.
            assert!(load_model(&bad).is_err(), "{} {case}", cfg.name());
            // Restored onto a live model, as an agent's model is.
            let mut b = load_model(&good).unwrap();
            match b.restore(&bad) {
                Err(DynamicsError::CorruptCheckpoint(c)) => {
                    assert!(c.to_string().contains(want), "{} {case}: {c}", cfg.name())
                }
                other => panic!("{} {case}: {other:?}", cfg.name()),
            }
            assert_eq!(
                b.checkpoint(),
                good,
                "{} {case}: restore changed",
                cfg.name()
            );
        }
        let mut bad = good.clone();
        bad.normalizer.obs_std = vec![1.0];
        assert_eq!(
            bad.validate(),
            Err(CorruptCheckpoint::Normalizer(NormalizerError::Length {
                field: "obs_std",
                len: 1,
                dim: "obs_dim",
                want: 2
            }))
        );
        let e = DynamicsError::from(bad.validate().unwrap_err()).to_string();
        assert_eq!(
            e,
            "corrupt checkpoint: normalizer.obs_std has 1 values, but the model's obs_dim is 2"
        );
    }
}

/// A normaliser vector of a checkpoint by name.
fn field_mut<'c>(c: &'c mut ModelCheckpoint, field: &str) -> &'c mut Vec<f64> {
    let n = &mut c.normalizer;
    match field {
        "obs_mean" => &mut n.obs_mean,
        "obs_std" => &mut n.obs_std,
        "act_mean" => &mut n.act_mean,
        "act_std" => &mut n.act_std,
        "delta_mean" => &mut n.delta_mean,
        "delta_std" => &mut n.delta_std,
        _ => unreachable!("{field}"),
    }
}

/// Data whose squares overflow cannot be normalised: an error, not stds of inf or NaN.
#[test]
fn data_too_large_to_normalise_is_an_error() {
    let mut data = Dataset::new(1, 1);
    data.push(Rollout {
        observations: vec![1e200, -1e200, 1e200],
        actions: vec![0.0, 1.0],
        rewards: vec![0.0; 2],
    })
    .unwrap();
    let mut m = dynode_dynamics::build_model(&small_config(ModelKind::Nn), 1, 1, 0.05).unwrap();
    let e = m.fit_normalizer(&data).unwrap_err().to_string();
    assert!(e.contains("too large to normalise"), "{e}");
    assert_eq!(m.normalizer(), &dynode_dynamics::Normalizer::identity(1, 1));
}

#[test]
fn same_seed_same_model_bitwise() {
    let data = linear_dataset(5, 20, 0.05, 4);
    let run = || {
        let mut m = dynode_dynamics::build_model(
            &small_config(ModelKind::DyNode {
                solver: Solver::Euler,
                window: 4,
                substeps: 2,
            }),
            2,
            1,
            0.05,
        )
        .unwrap();
        m.fit_normalizer(&data).unwrap();
        (0..10)
            .map(|_| m.train_step(&data).unwrap().loss.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let cfg = small_config(ModelKind::Nn);
    let mut m = dynode_dynamics::build_model(&cfg, 2, 1, 0.05).unwrap();
    assert!(m.predict(&[0.0; 3], &[0.0], 1).is_err(), "wrong obs length");
    assert!(
        m.predict(&[0.0; 2], &[0.0, 1.0], 1).is_err(),
        "wrong action length"
    );
    assert!(
        m.predict(&[f64::NAN, 0.0], &[0.0], 1).is_err(),
        "NaN observation"
    );
    assert!(
        m.rollout(&[0.0; 2], &[f64::INFINITY], 1).is_err(),
        "inf action"
    );
    let wrong = Dataset::new(3, 1);
    assert!(m.fit_normalizer(&wrong).is_err());
    let w = Windows {
        batch: 1,
        steps: 1,
        obs_dim: 2,
        act_dim: 1,
        start: vec![0.0; 2],
        actions: vec![0.0],
        targets: vec![0.0; 3],
        rewards: vec![0.0],
        dts: Vec::new(),
    };
    assert!(m.train_on_batch(&w).is_err(), "inconsistent window sizes");
    // An empty batch is an error for the loss as for training (it panicked, or gave NaN).
    for (batch, steps) in [(0, 1), (1, 0)] {
        let empty = Windows {
            batch,
            steps,
            start: vec![0.0; 2 * batch],
            actions: vec![0.0; batch * steps],
            targets: vec![0.0; 2 * batch * steps],
            rewards: vec![0.0; batch * steps],
            ..w.clone()
        };
        let e = m.loss_on_batch(&empty).unwrap_err().to_string();
        assert!(e.contains("empty batch"), "{e}");
    }
    let mut bad = ModelConfig::dynode_euler();
    bad.batch_size = 0;
    assert!(dynode_dynamics::build_model(&bad, 2, 1, 0.05).is_err());
}

#[test]
fn exploding_training_is_reported_with_the_iteration() {
    let data = linear_dataset(3, 20, 0.05, 5);
    let mut cfg = small_config(ModelKind::DyNode {
        solver: Solver::Euler,
        window: 5,
        substeps: 1,
    });
    cfg.optimizer.lr = 1e6; // diverges within a few steps
    cfg.state_noise_std = 0.0;
    let mut m = dynode_dynamics::build_model(&cfg, 2, 1, 0.05).unwrap();
    m.fit_normalizer(&data).unwrap();
    let err = (0..200)
        .find_map(|_| m.train_step(&data).err())
        .expect("lr 1e6 must blow up");
    let msg = err.to_string();
    assert!(
        msg.contains("non-finite") || msg.contains("diverged"),
        "{msg}"
    );
}

#[test]
fn a_diverging_rollout_names_the_iteration_and_step() {
    let data = linear_dataset(3, 20, 0.05, 5);
    let dynode = ModelKind::DyNode {
        solver: Solver::Euler,
        window: 3,
        substeps: 1,
    };
    for kind in [ModelKind::Nn, dynode] {
        let mut m = dynode_dynamics::build_model(&small_config(kind), 2, 1, 0.05).unwrap();
        m.fit_normalizer(&data).unwrap();
        for _ in 0..3 {
            m.train_step(&data).unwrap();
        }
        // A finite f64 start that overflows the model's f32: the first prediction is not finite.
        let err = m.rollout(&[1e300, 0.0], &[0.0, 0.0], 1).unwrap_err();
        match &err {
            dynode_dynamics::DynamicsError::Diverged {
                iteration, step, ..
            }
            | dynode_dynamics::DynamicsError::RolloutFailed {
                iteration, step, ..
            } => assert_eq!((*iteration, *step), (3, 0)),
            other => panic!("{other}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("at step 0, ") && msg.contains("after 3 training iterations"),
            "{msg}"
        );
    }
}

/// The protocol's training settings take effect: state noise changes what a training step sees
/// (a test that fails if noise were silently off), and a std floor changes the model's
/// normalisation of a dimension that barely moves in the data, but not of the others.
#[test]
fn state_noise_and_std_floor_take_effect() {
    let data = linear_dataset(4, 30, 0.05, 11);
    let batch = data
        .sample_windows(8, 1, &mut ChaCha8Rng::seed_from_u64(5))
        .unwrap();
    let first_loss = |noise: f64| {
        let mut cfg = small_config(ModelKind::Nn);
        cfg.state_noise_std = noise;
        let mut m = dynode_dynamics::build_model(&cfg, 2, 1, 0.05).unwrap();
        m.fit_normalizer(&data).unwrap();
        m.train_on_batch(&batch).unwrap().loss
    };
    assert_eq!(
        first_loss(0.0),
        first_loss(0.0),
        "deterministic without noise"
    );
    assert_ne!(
        first_loss(0.0),
        first_loss(0.1),
        "noise reaches the training inputs"
    );

    // Dimension 1 of this data set barely moves.
    let mut still = Dataset::new(2, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut obs, mut actions) = (vec![0.0, 1.0], Vec::new());
    for t in 0..40 {
        actions.push(rng.random_range(-1.0..1.0));
        obs.extend([t as f64 * 0.1, 1.0 + 1e-4 * (t % 2) as f64]);
    }
    still
        .push(Rollout {
            observations: obs,
            actions,
            rewards: vec![0.0; 40],
        })
        .unwrap();
    let stds = |floor: Option<f64>| {
        let mut cfg = small_config(ModelKind::Nn);
        cfg.std_floor = floor;
        let mut m = dynode_dynamics::build_model(&cfg, 2, 1, 0.05).unwrap();
        m.fit_normalizer(&still).unwrap();
        m.normalizer().obs_std.clone()
    };
    let (plain, floored) = (stds(None), stds(Some(0.1)));
    assert!(plain[1] < 1e-3, "{plain:?}");
    assert_eq!(floored[0], plain[0]);
    assert_eq!(floored[1], 0.1 * plain[0]);
}
