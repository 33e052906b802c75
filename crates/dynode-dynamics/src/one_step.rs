//! The NN baseline: an MLP on `(s, a)` predicting the normalised one-step state change,
//! trained on single transitions.

use dynode_autodiff::{Scalar, Tape, Var};

use crate::config::{ModelConfig, ModelKind};
use crate::error::{DynamicsError, Result};
use crate::model::{Dynamics, Model};
use crate::shared::{Core, Prepared, loss_between, mean_over_steps};

/// The one-step NN baseline: `s' = s + μ_Δ + σ_Δ ⊙ net(s̃, ã)` (in normalised units
/// `s̃' = s̃ + shift + scale ⊙ net(s̃, ã)`), trained with a one-step loss on the normalised
/// delta. Built with a config of kind [`ModelKind::Nn`].
pub type NnModel<T = f32> = Model<OneStep, T>;

/// The NN baseline's kind of [`Model`]: the network predicts the state change of one control
/// step; trained teacher-forced on single transitions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OneStep;

impl Dynamics for OneStep {
    fn from_config(config: &ModelConfig) -> Result<Self> {
        if config.kind != ModelKind::Nn {
            return Err(DynamicsError::Config {
                field: "kind".into(),
                why: format!("NnModel needs kind Nn, got {:?}", config.kind),
            });
        }
        Ok(OneStep)
    }

    fn step<'t, T: Scalar>(
        &self,
        core: &Core<T>,
        s: Var<'t, T>,
        a: Var<'t, T>,
        dt: Option<Var<'t, T>>,
    ) -> Result<Var<'t, T>> {
        Ok(s + core.out_map(core.net_on(s, a, dt)))
    }

    /// Teacher-forced one-step loss over every transition of the windows, on the normalised
    /// delta.
    fn loss<'t, T: Scalar>(
        &self,
        core: &Core<T>,
        tape: &'t Tape<T>,
        p: &Prepared<T>,
    ) -> Result<Var<'t, T>> {
        let (b, o, a) = (p.batch, core.obs_dim, core.act_dim);
        let mut x = tape.constant(&p.start, b, o);
        mean_over_steps(p.steps, |k| {
            let act = tape.constant(&p.actions[k * b * a..(k + 1) * b * a], b, a);
            let next = tape.constant(&p.targets[k * b * o..(k + 1) * b * o], b, o);
            let pred = core.net_on(x, act, p.dt_at(tape, k));
            // The target delta in the network's units: (s̃' - s̃ - shift) / scale (constants only).
            let target = match &core.out_affine {
                None => next - x,
                Some(m) => {
                    (next - x - tape.constant(&m.shift, 1, o)) * tape.constant(&m.inv_scale, 1, o)
                }
            };
            x = next;
            Ok(loss_between(core.config.loss(), pred, target))
        })
    }
}
