//! DyNODE: an MLP vector field `ds/dt = f(s, a)`, integrated over each control step with the
//! action held constant, trained with the path loss over whole action sequences.

use dynode_autodiff::{Scalar, Tape, Var};
use dynode_ode::solve_fixed;

use crate::config::{ModelConfig, ModelKind, Solver};
use crate::error::{DynamicsError, Result};
use crate::model::{Dynamics, Model};
use crate::normalize::Normalizer;
use crate::shared::{Core, Prepared, loss_between, mean_over_steps};

/// The DyNODE model. In normalised units the vector field is
/// `ds̃/dt = shift + scale ⊙ f(s̃, ã)` with `shift = μ_Δ / (σ_s dt)` and
/// `scale = σ_Δ / (σ_s dt)` from the training data (so `f` is of order one); with
/// normalisation off it is exactly `ds/dt = f(s, a)`. One control step is `substeps` steps of
/// the solver over `dt`; a step of another duration (data logged at irregular times) is
/// `substeps` steps over that duration. Built with a config of kind [`ModelKind::DyNode`].
pub type DyNode<T = f32> = Model<NeuralOde, T>;

/// DyNODE's kind of [`Model`]: the solver and the sub-steps that integrate the learned vector
/// field over one control step, and the path loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NeuralOde {
    solver: Solver,
    substeps: usize,
}

impl<T: Scalar> DyNode<T> {
    /// The learned vector field `ds/dt` in observation units, at a batch of observations and
    /// actions (`[batch, obs_dim]`, `[batch, act_dim]`).
    pub fn vector_field(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<Vec<f64>> {
        let c = &self.core;
        if obs.len() != batch * c.obs_dim || actions.len() != batch * c.act_dim {
            return Err(DynamicsError::Data(format!(
                "vector_field: {} observation and {} action values for batch {batch}",
                obs.len(),
                actions.len()
            )));
        }
        // A NaN would pass the network's max-like activations as a number.
        if let Some(i) = obs.iter().chain(actions).position(|v| !v.is_finite()) {
            return Err(DynamicsError::Data(format!(
                "vector_field: input value {i} (observations, then actions) is not finite"
            )));
        }
        let n = &c.norm;
        let (mut s, mut a) = (Vec::new(), Vec::new());
        Normalizer::normalize_into(obs, &n.obs_mean, &n.obs_std, &mut s);
        Normalizer::normalize_into(actions, &n.act_mean, &n.act_std, &mut a);
        let ds = c.tape.no_grad(|| {
            let t = &c.tape;
            field(
                c,
                t.constant(&s, batch, c.obs_dim),
                t.constant(&a, batch, c.act_dim),
            )
            .to_vec()
        });
        // ds/dt = σ_s ⊙ ds̃/dt.
        Ok(ds
            .iter()
            .enumerate()
            .map(|(i, &v)| v.to_f64() * n.obs_std[i % c.obs_dim])
            .collect())
    }
}

/// The normalised vector field.
fn field<'t, T: Scalar>(core: &Core<T>, s: Var<'t, T>, a: Var<'t, T>) -> Var<'t, T> {
    core.out_map(core.net_on(s, a, None))
}

impl Dynamics for NeuralOde {
    fn from_config(config: &ModelConfig) -> Result<Self> {
        match config.kind {
            ModelKind::DyNode {
                solver, substeps, ..
            } => Ok(NeuralOde { solver, substeps }),
            ModelKind::Nn => Err(DynamicsError::Config {
                field: "kind".into(),
                why: format!("DyNode needs kind DyNode, got {:?}", config.kind),
            }),
        }
    }

    /// One control step: `substeps` solver steps over `dt` with the action held constant.
    /// Durations per row (`[batch, 1]`) integrate every row over its own `dt_i` at once, in
    /// rescaled time `τ = t / dt_i ∈ [0, 1]`: `ds/dτ = dt_i f(s, a)`, the same `substeps`
    /// steps of `dt_i / substeps` each.
    fn step<'t, T: Scalar>(
        &self,
        core: &Core<T>,
        s: Var<'t, T>,
        a: Var<'t, T>,
        dt: Option<Var<'t, T>>,
    ) -> Result<Var<'t, T>> {
        let tableau = Solver::tableau(self.solver);
        match dt {
            None => {
                let f = |_t: f64, y: &Var<'t, T>, a: &Var<'t, T>| field(core, *y, *a);
                Ok(solve_fixed(&f, tableau, 0.0, core.dt, &s, &a, self.substeps)?.y1)
            }
            Some(dt) => {
                let f = |_t: f64, y: &Var<'t, T>, (a, dt): &(Var<'t, T>, Var<'t, T>)| {
                    field(core, *y, *a) * *dt
                };
                Ok(solve_fixed(&f, tableau, 0.0, 1.0, &s, &(a, dt), self.substeps)?.y1)
            }
        }
    }

    /// The path loss: open-loop rollout from the window's first state through its actions,
    /// mean error over all predicted states and dimensions (normalised units).
    fn loss<'t, T: Scalar>(
        &self,
        core: &Core<T>,
        tape: &'t Tape<T>,
        p: &Prepared<T>,
    ) -> Result<Var<'t, T>> {
        let (b, o, a) = (p.batch, core.obs_dim, core.act_dim);
        let mut s = tape.constant(&p.start, b, o);
        mean_over_steps(p.steps, |k| {
            let act = tape.constant(&p.actions[k * b * a..(k + 1) * b * a], b, a);
            s = self.step(core, s, act, p.dt_at(tape, k))?;
            let target = tape.constant(&p.targets[k * b * o..(k + 1) * b * o], b, o);
            Ok(loss_between(core.config.loss(), s, target))
        })
    }
}
