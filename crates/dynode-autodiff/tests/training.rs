//! Optimisers, checkpoints, Polyak averaging, no_grad, errors on bad input.

use dynode_autodiff::{
    Activation, Adam, AdamConfig, AutodiffError, Init, Mlp, MlpConfig, Module, ParallelPlan,
    ParamSnapshot, PlanSource, Sgd, SimdLevel, Tape, clip_grad_norm, with_simd_level,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn adam_minimises_a_quadratic() {
    // f(p) = sum (p - c)^2 with c = [1, -2, 3].
    let tape = Tape::<f64>::new();
    let p = tape.param("p", vec![0.0; 3], 1, 3);
    let mut adam = Adam::new(&tape, vec![p], AdamConfig::with_lr(0.05));
    let c = [1.0, -2.0, 3.0];
    for _ in 0..2000 {
        let loss = (tape.var(p) - tape.constant(&c, 1, 3)).square().sum();
        tape.backward(loss).unwrap();
        adam.step(&tape).unwrap();
        // Grads are zeroed by the step.
        assert!(tape.grad(p).iter().all(|&g| g == 0.0));
    }
    for (x, want) in tape.param_value(p).iter().zip(c) {
        assert!((x - want).abs() < 1e-3, "{x} vs {want}");
    }
}

#[test]
fn adam_matches_the_update_formula_bit_for_bit() {
    let tape = Tape::<f32>::new();
    let init = [0.5f32, -1.25, 2.0];
    let p = tape.param("p", init.to_vec(), 1, 3);
    let cfg = AdamConfig {
        lr: 0.01,
        beta1: 0.8,
        beta2: 0.99,
        eps: 1e-6,
        weight_decay: 0.0,
        decoupled: false,
    };
    let mut adam = Adam::new(&tape, vec![p], cfg);
    // Loss = sum(w * p) has gradient w, a known constant.
    let w = [0.3f32, -0.7, 1.1];
    let (mut m, mut v, mut x) = ([0f32; 3], [0f32; 3], init);
    for t in 1..=3i32 {
        let loss = (tape.var(p) * tape.constant(&w, 1, 3)).sum();
        tape.backward(loss).unwrap();
        adam.step(&tape).unwrap();
        let step_size = (cfg.lr / (1.0 - cfg.beta1.powi(t))) as f32;
        let bc2 = ((1.0 - cfg.beta2.powi(t)).sqrt()) as f32;
        for i in 0..3 {
            m[i] = 0.8f32 * m[i] + (1.0f64 - 0.8) as f32 * w[i];
            v[i] = 0.99f32 * v[i] + (1.0f64 - 0.99) as f32 * w[i] * w[i];
            x[i] -= step_size * m[i] / (v[i].sqrt() / bc2 + 1e-6f32);
        }
        let got = tape.param_value(p).to_vec();
        for i in 0..3 {
            assert_eq!(got[i].to_bits(), x[i].to_bits(), "step {t} element {i}");
        }
    }
}

#[test]
fn sgd_step_and_clipping() {
    let tape = Tape::<f64>::new();
    let p = tape.param("p", vec![1.0, 2.0], 1, 2);
    let loss = (tape.var(p) * 3.0).sum() * 4.0; // grad = 12 per element
    tape.backward(loss).unwrap();
    // A bound that would flip the gradients (negative) or not clip (NaN) is an error.
    assert!(clip_grad_norm(&tape, &[p], -1.0).is_err());
    assert!(clip_grad_norm(&tape, &[p], f64::NAN).is_err());
    let norm = clip_grad_norm(&tape, &[p], 1.0).unwrap();
    assert!((norm - (2.0f64 * 144.0).sqrt()).abs() < 1e-12);
    let g = tape.grad(p).to_vec();
    assert!(((g[0] * g[0] + g[1] * g[1]).sqrt() - 1.0).abs() < 1e-5);
    let mut sgd = Sgd::new(&tape, vec![p], 0.5);
    sgd.step(&tape).unwrap();
    let v = tape.param_value(p).to_vec();
    assert!((v[0] - (1.0 - 0.5 * g[0])).abs() < 1e-15);
}

#[test]
fn non_finite_loss_names_the_op_and_changes_nothing() {
    let tape = Tape::<f32>::new();
    let p = tape.param("p", vec![-1.0, 2.0], 1, 2);
    let loss = tape.var(p).ln().sum(); // ln(-1) = NaN
    let err = tape.backward(loss).unwrap_err();
    match &err {
        AutodiffError::NonFinite { op, .. } => assert_eq!(*op, "log"),
        other => panic!("unexpected {other:?}"),
    }
    assert!(err.to_string().contains("log"), "{err}");
    assert!(tape.grad(p).iter().all(|&g| g == 0.0));
    assert!(tape.find_non_finite().is_some());
}

/// A NaN passes ReLU, ELU, minimum and maximum as a NaN (comparison forms would turn it
/// into 0 or the other operand), at every SIMD level, so `backward` still finds it and names
/// the op that produced it.
#[test]
fn activations_and_extrema_propagate_nan() {
    for level in SimdLevel::available() {
        with_simd_level(level, || {
            let tape = Tape::<f32>::new();
            let p = tape.param("p", vec![-1.0, 2.0, 0.5, -3.0], 1, 4);
            let x = tape.var(p).ln(); // [NaN, ln 2, ln 0.5, NaN]
            let zero = tape.constant(&[0.0; 4], 1, 4);
            for y in [x.relu(), x.elu(), x.maximum(zero), x.minimum(zero)] {
                let v = y.to_vec();
                assert!(v[0].is_nan() && v[3].is_nan(), "{level:?}: {v:?}");
                assert!(v[1].is_finite() && v[2].is_finite(), "{level:?}: {v:?}");
            }
            let err = tape.backward(x.relu().sum()).unwrap_err();
            assert!(
                matches!(err, AutodiffError::NonFinite { op: "log", .. }),
                "{err}"
            );
        })
        .unwrap();
    }
}

#[test]
fn optimiser_refuses_non_finite_gradients() {
    let tape = Tape::<f32>::new();
    let p = tape.param("p", vec![0.0], 1, 1);
    let mut adam = Adam::new(&tape, vec![p], AdamConfig::default());
    // d/dp sqrt(p) at 0 is +inf while the loss is finite.
    let loss = tape.var(p).sqrt().sum();
    tape.backward(loss).unwrap();
    let err = adam.step(&tape).unwrap_err();
    assert!(
        err.to_string().contains("gradient of parameter `p`"),
        "{err}"
    );
    assert_eq!(tape.param_value(p)[0], 0.0);
}

#[test]
fn shape_errors_name_the_op_and_both_shapes() {
    let tape = Tape::<f32>::new();
    let a = tape.full(2, 3, 1.0);
    let b = tape.full(4, 5, 1.0);
    let e = a.try_matmul(b).unwrap_err().to_string();
    assert!(
        e.contains("matmul") && e.contains("(2, 3)") && e.contains("(4, 5)"),
        "{e}"
    );
    let e = a.try_add(b).unwrap_err().to_string();
    assert!(
        e.contains("add") && e.contains("(2, 3)") && e.contains("(4, 5)"),
        "{e}"
    );
    assert!(tape.try_concat_cols(&[a, b]).is_err());
    assert!(a.try_slice_cols(2, 2).is_err());
    assert!(tape.try_constant(&[1.0; 5], 2, 3).is_err());
    let panic = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| a * b)).unwrap_err();
    let msg = panic.downcast_ref::<String>().unwrap();
    assert!(msg.contains("mul") && msg.contains("(2, 3)"), "{msg}");
}

#[test]
fn no_grad_records_nothing_and_stale_vars_panic() {
    let tape = Tape::<f32>::new();
    let p = tape.param("p", vec![2.0], 1, 1);
    let x = tape.var(p) * 3.0;
    let n = tape.len();
    let mut inner = None;
    let v = tape.no_grad(|| {
        let y = x * x;
        assert!(!y.requires_grad());
        inner = Some(y);
        y.item()
    });
    assert_eq!(v, 36.0);
    assert_eq!(tape.len(), n);
    let stale = inner.unwrap();
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stale.item()));
    assert!(
        r.is_err(),
        "a Var from a finished no_grad scope must not be usable"
    );
    // The tape is still usable for training.
    tape.backward((x * x).sum()).unwrap();
    assert_eq!(tape.grad(p)[0], 36.0);
}

#[test]
fn backward_needs_a_scalar_loss_with_parameters() {
    let tape = Tape::<f32>::new();
    let c = tape.full(1, 1, 3.0);
    assert!(matches!(tape.backward(c), Err(AutodiffError::NotALoss(_))));
    let p = tape.param("p", vec![1.0, 2.0], 1, 2);
    assert!(matches!(
        tape.backward(tape.var(p)),
        Err(AutodiffError::NotALoss(_))
    ));
}

fn mlp(tape: &Tape<f32>, seed: u64) -> Mlp {
    let cfg = MlpConfig::new(4, &[8], 2, Activation::Relu, Activation::Identity)
        .with_init(Init::Orthogonal { gain: 1.0 });
    Mlp::new(tape, "net", &cfg, &mut ChaCha8Rng::seed_from_u64(seed))
}

#[test]
fn checkpoint_round_trips_bit_for_bit_and_rejects_mismatches() {
    let tape = Tape::<f32>::new();
    let a = mlp(&tape, 1);
    let b = mlp(&tape, 2);
    let snap = tape.snapshot(&a.params());
    let json = serde_json::to_string(&snap).unwrap();
    let back: ParamSnapshot<f32> = serde_json::from_str(&json).unwrap();
    tape.restore(&b.params(), &back).unwrap();
    for (pa, pb) in a.params().into_iter().zip(b.params()) {
        let (va, vb) = (tape.param_value(pa).to_vec(), tape.param_value(pb).to_vec());
        assert_eq!(
            va.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            vb.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }
    // Wrong version, wrong shapes, wrong count: errors, and nothing changes.
    let before = tape.param_value(b.params()[0]).to_vec();
    let mut bad = back.clone();
    bad.version = 99;
    assert!(
        tape.restore(&b.params(), &bad)
            .unwrap_err()
            .to_string()
            .contains("version 99")
    );
    let mut bad = back.clone();
    bad.params[1].cols += 1;
    assert!(tape.restore(&b.params(), &bad).is_err());
    assert!(tape.restore(&b.params()[..2], &back).is_err());
    let mut corrupt = back.clone();
    corrupt.params[3].data.pop();
    assert!(tape.restore(&b.params(), &corrupt).is_err());
    assert_eq!(tape.param_value(b.params()[0]).to_vec(), before);
    // An f64 snapshot does not load into f32 parameters.
    let t64 = Tape::<f64>::new();
    let p64 = t64.param("net.0.weight", vec![0.0; 32], 4, 8);
    let s64 = t64.snapshot(&[p64]);
    let s32: ParamSnapshot<f32> =
        serde_json::from_str(&serde_json::to_string(&s64).unwrap()).unwrap();
    assert!(
        tape.restore(&b.params()[..1], &s32)
            .unwrap_err()
            .to_string()
            .contains("f64")
    );
}

#[test]
fn polyak_averages_and_checks_shapes() {
    let tape = Tape::<f64>::new();
    let s = tape.param("s", vec![1.0, 2.0], 1, 2);
    let t = tape.param("t", vec![0.0, 0.0], 1, 2);
    tape.polyak(&[t], &[s], 0.25).unwrap();
    assert_eq!(&*tape.param_value(t), &[0.25, 0.5]);
    let u = tape.param("u", vec![0.0; 3], 1, 3);
    assert!(tape.polyak(&[u], &[s], 0.5).is_err());
    assert_eq!(&*tape.param_value(u), &[0.0; 3]);
    // tau outside [0, 1] (or NaN) is an error that changes nothing.
    for tau in [5.0, -0.1, f64::NAN] {
        assert!(tape.polyak(&[t], &[s], tau).is_err(), "tau {tau}");
    }
    assert_eq!(&*tape.param_value(t), &[0.25, 0.5]);
}

#[test]
fn adam_state_round_trips() {
    let tape = Tape::<f32>::new();
    let p = tape.param("p", vec![1.0, 2.0], 1, 2);
    let mut adam = Adam::new(&tape, vec![p], AdamConfig::default());
    tape.backward(tape.var(p).square().sum()).unwrap();
    adam.step(&tape).unwrap();
    let state = adam.state().clone();
    let json = serde_json::to_string(&state).unwrap();
    let mut other = Adam::new(&tape, vec![p], AdamConfig::default());
    other
        .load_state(serde_json::from_str(&json).unwrap())
        .unwrap();
    assert_eq!(other.state(), &state);
    let q = tape.param("q", vec![1.0; 3], 1, 3);
    let mut wrong = Adam::new(&tape, vec![q], AdamConfig::default());
    assert!(wrong.load_state(state).is_err());
}

#[test]
fn mlp_config_is_validated() {
    let tape = Tape::<f32>::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut cfg = MlpConfig::new(3, &[4], 2, Activation::Tanh, Activation::Identity);
    cfg.activations.pop();
    assert!(Mlp::try_new(&tape, "m", &cfg, &mut rng).is_err());
    let cfg = MlpConfig::new(0, &[4], 2, Activation::Tanh, Activation::Identity);
    assert!(Mlp::try_new(&tape, "m", &cfg, &mut rng).is_err());
}

#[test]
fn same_seed_same_training_bitwise() {
    let run = || {
        let mut tape = Tape::<f32>::new();
        let net = mlp(&tape, 7);
        let mut adam = Adam::new(&tape, net.params(), AdamConfig::default());
        let xs: Vec<f32> = (0..32).map(|i| (i as f32 * 0.37).sin()).collect();
        for _ in 0..20 {
            tape.reset();
            let x = tape.constant(&xs, 8, 4);
            let loss = net.forward(x).square().mean();
            tape.backward(loss).unwrap();
            adam.step(&tape).unwrap();
        }
        param_bits(&tape, &net)
    };
    assert_eq!(run(), run());
}

/// The bits of every parameter of `net`, in order.
fn param_bits(tape: &Tape<f32>, net: &Mlp) -> Vec<u32> {
    net.params()
        .iter()
        .flat_map(|&p| {
            tape.param_value(p)
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Deterministic inputs `[rows, 6]` in [-1, 1) and targets `[rows, 5]` in [-1, 1).
fn regression_data(rows: usize) -> (Vec<f32>, Vec<f32>) {
    let xs = (0..rows * 6)
        .map(|i| ((i * 37 % 101) as f32) / 50.0 - 1.0)
        .collect();
    let ys = (0..rows * 5)
        .map(|i| ((i * 11 % 29) as f32) / 14.0 - 1.0)
        .collect();
    (xs, ys)
}

/// Training gives bitwise the same parameters at every SIMD level this machine has (the
/// dispatched elementwise and optimiser kernels do the same operations at every level), with
/// each activation and both kinds of weight decay.
#[test]
fn simd_levels_do_not_change_results() {
    fn train(act: Activation, decoupled: bool) -> Vec<u32> {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut tape = Tape::<f32>::new();
        let cfg = MlpConfig::new(6, &[40, 40], 5, act, Activation::Tanh);
        let net = Mlp::new(&tape, "net", &cfg, &mut rng);
        let mut config = AdamConfig::with_lr(1e-2);
        config.weight_decay = 1e-2;
        config.decoupled = decoupled;
        let mut adam = Adam::new(&tape, net.params(), config);
        let (xs, ys) = regression_data(33);
        for _ in 0..10 {
            tape.reset();
            let x = tape.constant(&xs, 33, 6);
            let y = tape.constant(&ys, 33, 5);
            let pred = net.forward(x);
            let loss = (pred - y).abs().mean() + (pred * 0.5).exp().sqrt().mean() * 0.1;
            tape.backward(loss).unwrap();
            adam.step(&tape).unwrap();
        }
        param_bits(&tape, &net)
    }
    for act in [
        Activation::Relu,
        Activation::Tanh,
        Activation::Elu,
        Activation::Silu,
        Activation::Softplus,
    ] {
        for decoupled in [false, true] {
            let runs: Vec<Vec<u32>> = SimdLevel::available()
                .into_iter()
                .map(|level| with_simd_level(level, || train(act, decoupled)).unwrap())
                .collect();
            assert!(
                runs.windows(2).all(|w| w[0] == w[1]),
                "{act:?} (decoupled {decoupled}): levels {:?} differ",
                SimdLevel::available()
            );
        }
    }
}

/// Training with the large products split over threads gives bitwise the same parameters as
/// on one thread (faer splits over output blocks, never along the summation).
#[test]
fn matmul_threads_do_not_change_results() {
    fn train(threads: usize) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut tape = Tape::<f32>::new();
        tape.set_matmul_threads(threads);
        assert_eq!(tape.matmul_threads(), threads);
        // 128 x 256 x 256 products (and the 128 x 6 x 256 ones): split whatever this
        // machine's measured plan says, so the split path is what is compared.
        let cfg = MlpConfig::new(6, &[256; 2], 5, Activation::Silu, Activation::Identity);
        let net = Mlp::new(&tape, "net", &cfg, &mut rng);
        let mut adam = Adam::new(&tape, net.params(), AdamConfig::with_lr(1e-3));
        let (xs, ys) = regression_data(128);
        for _ in 0..5 {
            tape.reset();
            let x = tape.constant(&xs, 128, 6);
            let y = tape.constant(&ys, 128, 5);
            let loss = (net.forward(x) - y).abs().mean();
            tape.backward(loss).unwrap();
            adam.step(&tape).unwrap();
        }
        net.params()
            .iter()
            .flat_map(|&p| tape.param_value(p).to_vec())
            .collect()
    }
    ParallelPlan::install(2, Some(0));
    let one = train(1);
    let two = train(2);
    assert!(
        one.iter()
            .zip(&two)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert_eq!(ParallelPlan::for_threads(2).source, PlanSource::Installed);
}

#[test]
fn linear_try_new_refuses_zero_widths_and_bad_gains() {
    let tape = Tape::<f32>::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let err = dynode_autodiff::Linear::try_new(&tape, "l", 0, 3, Init::TorchDefault, &mut rng)
        .unwrap_err();
    assert!(
        matches!(&err, AutodiffError::InvalidArgument { op: "Linear", why } if why.contains("0 inputs")),
        "{err}"
    );
    for gain in [f64::NAN, -1.0] {
        let init = Init::XavierUniform { gain };
        let err = dynode_autodiff::Linear::try_new(&tape, "l", 2, 3, init, &mut rng).unwrap_err();
        assert!(
            matches!(&err, AutodiffError::InvalidArgument { op: "Init", why } if why.contains("gain")),
            "{err}"
        );
    }
    assert!(tape.params().is_empty(), "no parameter was created");
    // A valid layer is the same as before: Linear::new draws the same weights.
    let mut a = ChaCha8Rng::seed_from_u64(1);
    let mut b = ChaCha8Rng::seed_from_u64(1);
    let l1 =
        dynode_autodiff::Linear::try_new(&tape, "a", 2, 3, Init::TorchDefault, &mut a).unwrap();
    let l2 = dynode_autodiff::Linear::new(&tape, "b", 2, 3, Init::TorchDefault, &mut b);
    assert_eq!(*tape.param_value(l1.weight), *tape.param_value(l2.weight));
}

#[test]
#[should_panic(expected = "layer `enc`: 0 inputs, 4 outputs: both must be >= 1")]
fn linear_new_with_zero_inputs_panics_clearly() {
    let tape = Tape::<f32>::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    dynode_autodiff::Linear::new(&tape, "enc", 0, 4, Init::TorchDefault, &mut rng);
}

#[test]
#[should_panic(expected = "gain must be finite and > 0, got -1")]
fn linear_new_with_negative_gain_panics_clearly() {
    let tape = Tape::<f32>::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    dynode_autodiff::Linear::new(
        &tape,
        "l",
        2,
        4,
        Init::XavierUniform { gain: -1.0 },
        &mut rng,
    );
}

#[test]
#[should_panic(expected = "a Param only works with the tape that created it")]
fn a_param_of_another_tape_panics_clearly_in_accessors() {
    let a = Tape::<f32>::new();
    let b = Tape::<f32>::new();
    let p = a.param("p", vec![1.0], 1, 1);
    let _ = b.param_value(p);
}

#[test]
fn a_param_of_another_tape_is_an_error_where_results_are_returned() {
    let a = Tape::<f32>::new();
    let b = Tape::<f32>::new();
    let p = a.param("p", vec![1.0], 1, 1);
    let q = b.param("q", vec![2.0], 1, 1);
    let foreign = |e: AutodiffError, op: &str| {
        assert!(
            matches!(&e, AutodiffError::InvalidArgument { op: o, why } if *o == op && why.contains("created by tape")),
            "{e}"
        );
    };
    foreign(b.set_param_value(p, &[3.0]).unwrap_err(), "set_param_value");
    foreign(b.polyak(&[q], &[p], 0.5).unwrap_err(), "polyak");
    foreign(
        b.check_grads_finite(&[p]).unwrap_err(),
        "check_grads_finite",
    );
    foreign(clip_grad_norm(&b, &[p], 1.0).unwrap_err(), "clip_grad_norm");
    foreign(
        Adam::try_new(&b, vec![q, p], AdamConfig::default())
            .err()
            .unwrap(),
        "Adam",
    );
    foreign(Sgd::try_new(&b, vec![q, p], 0.1).err().unwrap(), "Sgd");
    let snap = a.snapshot(&[p]);
    foreign(b.restore(&[p], &snap).unwrap_err(), "restore");
    // Nothing changed.
    assert_eq!((a.param_value(p)[0], b.param_value(q)[0]), (1.0, 2.0));
}

#[test]
fn sgd_refuses_a_bad_learning_rate() {
    let tape = Tape::<f32>::new();
    let p = tape.param("p", vec![1.0], 1, 1);
    for lr in [f64::NAN, f64::INFINITY, -0.1] {
        let err = Sgd::try_new(&tape, vec![p], lr).err().unwrap();
        assert!(
            matches!(&err, AutodiffError::InvalidArgument { op: "Sgd", why } if why.contains("finite and >= 0")),
            "{err}"
        );
    }
    assert!(Sgd::try_new(&tape, vec![p], 0.0).is_ok());
}

#[test]
fn clamp_refuses_crossed_or_nan_bounds() {
    let tape = Tape::<f32>::new();
    let x = tape.constant(&[-1.0, 0.5, 2.0], 1, 3);
    for (lo, hi) in [(1.0, 0.0), (f32::NAN, 1.0), (0.0, f32::NAN)] {
        let err = x.try_clamp(lo, hi).unwrap_err();
        assert!(
            matches!(&err, AutodiffError::InvalidArgument { op: "clamp", why } if why.contains("lo <= hi")),
            "{err}"
        );
    }
    assert_eq!(x.try_clamp(0.0, 1.0).unwrap().to_vec(), vec![0.0, 0.5, 1.0]);
    assert_eq!(
        x.try_clamp(f32::NEG_INFINITY, 1.0).unwrap().to_vec(),
        vec![-1.0, 0.5, 1.0]
    );
}

#[test]
#[should_panic(expected = "clamp: bounds [1, 0]: need lo <= hi")]
fn clamp_with_lo_above_hi_panics_clearly() {
    let tape = Tape::<f32>::new();
    let _ = tape.constant(&[0.5], 1, 1).clamp(1.0, 0.0);
}

/// `Activation::range` is the hull of what each activation outputs: every output of a wide grid
/// lies in it, and the grid comes within 1e-3 of each finite bound.
#[test]
fn activation_ranges_hold_their_outputs() {
    let xs: Vec<f64> = (-4000..=4000).map(|i| i as f64 * 0.005).collect();
    let tape = Tape::<f64>::new();
    for act in Activation::ALL {
        let (lo, hi) = act.range();
        let ys = act.apply(tape.constant(&xs, 1, xs.len())).to_vec();
        let (min, max) = ys
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
                (a.min(y), b.max(y))
            });
        assert!(
            lo <= min && max <= hi,
            "{act:?}: outputs {min}..{max}, range {lo}..{hi}"
        );
        for (bound, reached) in [(lo, min), (hi, max)] {
            if bound.is_finite() {
                assert!(
                    (bound - reached).abs() < 1e-3,
                    "{act:?}: {bound} vs {reached}"
                );
            }
        }
    }
}
