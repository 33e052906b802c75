//! The actor: a tanh-squashed Gaussian policy. One MLP maps the observation to the mean `μ`
//! and the raw log-std of a Gaussian over `u`; the action is `a = tanh(u)`, `u = μ + σ ε`.
//!
//! - The log-std is bounded smoothly as in the reference code:
//!   `log σ = lo + ½ (hi − lo) (tanh(raw) + 1)`, in `[lo, hi]` (default `[-10, 2]`).
//! - The log-probability of the squashed sample is
//!   `log π(a) = Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh(u_j)²)]`, with the correction
//!   computed by the stable identity `log(1 − tanh(u)²) = 2 (log 2 − u − softplus(−2u))`
//!   (no `+ 1e-6` fudge, exact for any `u`).
//! - Evaluation acts deterministically with `tanh(μ)`.

use dynode_autodiff::{Activation, Mlp, MlpConfig, Module, Param, Tape, Var};
use rand::Rng;

/// `½ ln 2π`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// The squashed Gaussian policy.
pub struct Actor {
    net: Mlp,
    act_dim: usize,
    log_std_min: f32,
    log_std_max: f32,
}

impl Actor {
    /// An actor `obs_dim -> hidden -> 2 act_dim` (PyTorch default initialisation, as the
    /// reference code's `nn.Linear`).
    pub fn new(
        tape: &Tape<f32>,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        activation: Activation,
        log_std_bounds: (f64, f64),
        rng: &mut impl Rng,
    ) -> Self {
        let cfg = MlpConfig::new(
            obs_dim,
            hidden,
            2 * act_dim,
            activation,
            Activation::Identity,
        );
        Actor {
            net: Mlp::new(tape, "actor", &cfg, rng),
            act_dim,
            log_std_min: log_std_bounds.0 as f32,
            log_std_max: log_std_bounds.1 as f32,
        }
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// Mean `μ` and bounded log-std of the Gaussian at `obs` (`[batch, obs_dim]`).
    pub fn distribution<'t>(&self, obs: Var<'t, f32>) -> (Var<'t, f32>, Var<'t, f32>) {
        let h = self.net.forward(obs);
        let a = self.act_dim;
        let mu = h.slice_cols(0, a);
        let half = 0.5 * (self.log_std_max - self.log_std_min);
        let log_std = h
            .slice_cols(a, a)
            .tanh()
            .scale_shift(half, self.log_std_min + half);
        (mu, log_std)
    }

    /// A reparameterised sample with standard normal `noise` (`[batch, act_dim]`, row-major):
    /// the action `tanh(μ + σ ε)` `[batch, act_dim]` and its log-probability `[batch, 1]`.
    pub fn sample<'t>(&self, obs: Var<'t, f32>, noise: &[f32]) -> (Var<'t, f32>, Var<'t, f32>) {
        let tape = obs.tape();
        let (mu, log_std) = self.distribution(obs);
        let e = tape.constant(noise, obs.rows(), self.act_dim);
        let u = mu + log_std.exp() * e;
        let action = u.tanh();
        // log N(u) = -ε²/2 - log σ - ½ ln 2π; -log(1 - tanh²u) = 2(u + softplus(-2u)) - 2 ln 2.
        let gauss = e
            .square()
            .scale_shift(-0.5, -(HALF_LN_2PI as f32) - 2.0 * std::f32::consts::LN_2);
        let correction = (u.scale(-2.0).softplus() + u).scale(2.0);
        let log_prob = (gauss - log_std + correction).sum_over_cols();
        (action, log_prob)
    }

    /// The deterministic action `tanh(μ)`.
    pub fn mean_action<'t>(&self, obs: Var<'t, f32>) -> Var<'t, f32> {
        self.distribution(obs).0.tanh()
    }
}

impl Module for Actor {
    fn params(&self) -> Vec<Param> {
        self.net.params()
    }
}

/// The log-density of `a = tanh(u)`, `u ~ N(μ, σ²)` per component, in plain `f64` by the
/// textbook formula `Σ log N(u) − log(1 − a²)`: the reference the tests compare with.
pub fn squashed_gaussian_log_prob(u: &[f64], mu: &[f64], log_std: &[f64]) -> f64 {
    u.iter()
        .zip(mu)
        .zip(log_std)
        .map(|((&u, &m), &ls)| {
            let z = (u - m) / ls.exp();
            let a = u.tanh();
            -0.5 * z * z - ls - HALF_LN_2PI - (1.0 - a * a).ln()
        })
        .sum()
}
