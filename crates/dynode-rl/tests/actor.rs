//! The squashed Gaussian's log-probability: against the closed form on known values (also
//! far in the tails, where the naive `log(1 - tanh² + 1e-6)` is wrong) and against a
//! numerical integral of the density (it integrates to one).

use dynode_autodiff::{Module, Tape};
use dynode_rl::{Actor, squashed_gaussian_log_prob};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// An actor whose output is the constant `[mu, raw_log_std]` (all weights zero).
fn constant_actor(tape: &Tape<f32>, mu: f32, raw: f32) -> Actor {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let actor = Actor::new(
        tape,
        3,
        1,
        &[8],
        dynode_autodiff::Activation::Relu,
        (-10.0, 2.0),
        &mut rng,
    );
    for p in actor.params() {
        let n = tape.param_value(p).len();
        tape.set_param_value(p, &vec![0.0; n]).unwrap();
    }
    let last = actor.net().layers().last().unwrap().bias;
    tape.set_param_value(last, &[mu, raw]).unwrap();
    actor
}

/// The bounded log-std for a raw output, as the reference code: `-10 + 6 (tanh(raw) + 1)`.
fn log_std_of(raw: f64) -> f64 {
    -10.0 + 0.5 * 12.0 * (raw.tanh() + 1.0)
}

#[test]
fn log_prob_matches_the_closed_form() {
    let tape = Tape::<f32>::new();
    let (mu, raw) = (0.3f32, 0.2f32);
    let actor = constant_actor(&tape, mu, raw);
    let ls = log_std_of(raw as f64);
    let noise = [-2.0f32, -0.5, 0.0, 0.7, 1.5, 3.0];
    let (a, lp) = tape.no_grad(|| {
        let obs = tape.constant(&[0.0; 18], 6, 3);
        let (a, lp) = actor.sample(obs, &noise);
        (a.to_vec(), lp.to_vec())
    });
    for (i, &e) in noise.iter().enumerate() {
        let u = mu as f64 + ls.exp() * e as f64;
        let want = squashed_gaussian_log_prob(&[u], &[mu as f64], &[ls]);
        assert!((a[i] as f64 - u.tanh()).abs() < 1e-6);
        // f32 arithmetic on values of order 1-10.
        assert!(
            (lp[i] as f64 - want).abs() < 1e-4 * want.abs().max(1.0),
            "noise {e}: log pi {} vs closed form {want}",
            lp[i]
        );
    }
}

#[test]
fn log_prob_is_exact_far_in_the_tails() {
    // u = mu + sigma e = 8: tanh(u) rounds to 1 in f32, so 1 - tanh² is 0 and the naive
    // formula is -inf (or, with the reference's + 1e-6, off by ~14 nats).
    let tape = Tape::<f32>::new();
    let actor = constant_actor(&tape, 8.0, -20.0); // log std -10: u = 8 + e 4.5e-5
    let lp = tape.no_grad(|| {
        let obs = tape.constant(&[0.0; 3], 1, 3);
        actor.sample(obs, &[0.0]).1.item()
    });
    // Closed form: log N(u; u, σ) = 10 - ½ ln 2π; log(1 - tanh² 8) = 2 ln 2 - 16 - 2 ln(1 + e^-16).
    let log_sech2 = 2.0 * (2f64.ln() - 8.0 - (1.0 + (-16f64).exp()).ln());
    let want = 10.0 - 0.5 * (2.0 * std::f64::consts::PI).ln() - log_sech2;
    assert!((lp as f64 - want).abs() < 1e-4, "{lp} vs {want}");
    assert!(lp.is_finite());
}

#[test]
fn density_integrates_to_one() {
    // ∫ π(a) da over (-1, 1) with a = tanh(u): ∫ exp(log π(tanh u)) (1 - tanh² u) du.
    let tape = Tape::<f32>::new();
    let (mu, raw) = (0.4f32, 0.1f32);
    let actor = constant_actor(&tape, mu, raw);
    let sigma = log_std_of(raw as f64).exp();
    let n = 4001;
    let (lo, hi) = (mu as f64 - 8.0 * sigma, mu as f64 + 8.0 * sigma);
    let du = (hi - lo) / (n - 1) as f64;
    let us: Vec<f64> = (0..n).map(|i| lo + du * i as f64).collect();
    let noise: Vec<f32> = us
        .iter()
        .map(|&u| ((u - mu as f64) / sigma) as f32)
        .collect();
    let lp = tape.no_grad(|| {
        let obs = tape.constant(&vec![0.0; 3 * n], n, 3);
        actor.sample(obs, &noise).1.to_vec()
    });
    let integral: f64 = us
        .iter()
        .zip(&lp)
        .enumerate()
        .map(|(i, (&u, &l))| {
            let w = if i == 0 || i == n - 1 { 0.5 } else { 1.0 };
            w * (l as f64).exp() * (1.0 - u.tanh().powi(2)) * du
        })
        .sum();
    // Trapezoid rule on 4001 points over ±8 σ; the error is dominated by f32 log-probs.
    assert!((integral - 1.0).abs() < 1e-3, "integral {integral}");
}
