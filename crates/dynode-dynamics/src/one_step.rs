//! The NN baseline: an MLP on `(s, a)` predicting the normalised one-step state change,
//! trained on single transitions.

use dynode_autodiff::{Scalar, Tape, Var};

use crate::config::{ModelConfig, ModelKind};
use crate::error::{DynamicsError, Result};
use crate::model::{Core, Prepared, impl_dynamics_model, loss_between};

/// The one-step NN baseline: `s' = s + μ_Δ + σ_Δ ⊙ net(s̃, ã)` (in normalised units
/// `s̃' = s̃ + shift + scale ⊙ net(s̃, ã)`), trained with a one-step loss on the normalised delta.
pub struct NnModel<T: Scalar = f32> {
    pub(crate) core: Core<T>,
}

impl<T: Scalar> NnModel<T> {
    /// A new, untrained model (config kind must be [`ModelKind::Nn`]). `env_dt` is the
    /// control timestep, used when the config does not set `dt`.
    pub fn new(config: &ModelConfig, obs_dim: usize, act_dim: usize, env_dt: f64) -> Result<Self> {
        if config.kind != ModelKind::Nn {
            return Err(DynamicsError::Config {
                field: "kind".into(),
                why: format!("NnModel needs kind Nn, got {:?}", config.kind),
            });
        }
        Ok(NnModel {
            core: Core::new(config, obs_dim, act_dim, env_dt)?,
        })
    }
}

fn step<'t, T: Scalar>(core: &Core<T>, s: Var<'t, T>, a: Var<'t, T>) -> Result<Var<'t, T>> {
    Ok(s + core.out_map(core.net_on(s, a)))
}

/// Teacher-forced one-step loss over every transition of the windows, on the normalised delta.
fn loss<'t, T: Scalar>(core: &Core<T>, tape: &'t Tape<T>, p: &Prepared<T>) -> Result<Var<'t, T>> {
    let (b, o, a) = (p.batch, core.obs_dim, core.act_dim);
    let mut total = None;
    let mut x = tape.constant(&p.start, b, o);
    for k in 0..p.horizon {
        let act = tape.constant(&p.actions[k * b * a..(k + 1) * b * a], b, a);
        let next = tape.constant(&p.targets[k * b * o..(k + 1) * b * o], b, o);
        let pred = core.net_on(x, act);
        // The target delta in the network's units: (s̃' - s̃ - shift) / scale (constants only).
        let target = match &core.out_affine {
            None => next - x,
            Some(m) => {
                (next - x - tape.constant(&m.shift, 1, o)) * tape.constant(&m.inv_scale, 1, o)
            }
        };
        let l = loss_between(core.config.loss(), pred, target);
        total = Some(match total {
            None => l,
            Some(t) => t + l,
        });
        x = next;
    }
    let total = total.expect("horizon >= 1, checked when preparing the batch");
    Ok(total.scale(T::from_f64(1.0 / p.horizon as f64)))
}

impl_dynamics_model!(NnModel, step, loss);
