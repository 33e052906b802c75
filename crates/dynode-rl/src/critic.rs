//! The twin Q critics and their Polyak-averaged targets (clipped double Q).
//!
//! All four networks live on the agent's tape; the targets' parameters are frozen
//! (`trainable = false`) and move only by [`Tape::polyak`].

use dynode_autodiff::{Activation, Mlp, MlpConfig, Module, Param, Result, Tape, Var};
use rand::Rng;

/// `Q1, Q2: (obs, action) -> R` and their targets.
pub struct Critic {
    q1: Mlp,
    q2: Mlp,
    target1: Mlp,
    target2: Mlp,
    online: Vec<Param>,
    targets: Vec<Param>,
}

impl Critic {
    /// Two critics `obs_dim + act_dim -> hidden -> 1` (PyTorch default initialisation) and
    /// targets initialised as copies.
    pub fn new(
        tape: &Tape<f32>,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        activation: Activation,
        rng: &mut impl Rng,
    ) -> Self {
        let cfg = MlpConfig::new(
            obs_dim + act_dim,
            hidden,
            1,
            activation,
            Activation::Identity,
        );
        let q1 = Mlp::new(tape, "q1", &cfg, rng);
        let q2 = Mlp::new(tape, "q2", &cfg, rng);
        let target1 = Mlp::new(tape, "q1_target", &cfg, rng);
        let target2 = Mlp::new(tape, "q2_target", &cfg, rng);
        let mut online = q1.params();
        online.extend(q2.params());
        let mut targets = target1.params();
        targets.extend(target2.params());
        for (&t, &s) in targets.iter().zip(&online) {
            let v = tape.param_value(s).to_vec();
            tape.set_param_value(t, &v).expect("same shapes");
            tape.set_trainable(t, false);
        }
        Critic {
            q1,
            q2,
            target1,
            target2,
            online,
            targets,
        }
    }

    /// Both critics at `x = concat(obs, action)`: `([rows, 1], [rows, 1])`.
    pub fn q<'t>(&self, x: Var<'t, f32>) -> (Var<'t, f32>, Var<'t, f32>) {
        (self.q1.forward(x), self.q2.forward(x))
    }

    /// `min(Q1', Q2')` of the targets at `x`.
    pub fn target_min<'t>(&self, x: Var<'t, f32>) -> Var<'t, f32> {
        self.target1.forward(x).minimum(self.target2.forward(x))
    }

    /// The online critics' parameters (Q1 then Q2).
    pub fn online_params(&self) -> &[Param] {
        &self.online
    }

    /// The targets' parameters, in the same order.
    pub fn target_params(&self) -> &[Param] {
        &self.targets
    }

    /// Freezes or unfreezes the online critics (frozen while recording the actor loss).
    pub fn set_trainable(&self, tape: &Tape<f32>, trainable: bool) {
        for &p in &self.online {
            tape.set_trainable(p, trainable);
        }
    }

    /// `target = (1 - tau) target + tau online`.
    pub fn polyak(&self, tape: &Tape<f32>, tau: f32) -> Result<()> {
        tape.polyak(&self.targets, &self.online, tau)
    }
}
