//! Model configuration: everything the paper and the reference code vary, serialisable (RON
//! configs in the experiments crate), validated with errors that name the field.

use dynode_autodiff::{Activation, AdamConfig, Init};
use serde::{Deserialize, Serialize};

use crate::error::{DynamicsError, Result};

/// The fixed-step solver DyNODE integrates its vector field with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Solver {
    /// Explicit Euler (DyNODE-Euler).
    Euler,
    /// Midpoint, RK2.
    Midpoint,
    /// Classic fourth-order Runge-Kutta (DyNODE-RK4).
    Rk4,
}

impl Solver {
    pub(crate) fn tableau(self) -> &'static dynode_ode::ButcherTableau {
        match self {
            Solver::Euler => &dynode_ode::EULER,
            Solver::Midpoint => &dynode_ode::MIDPOINT,
            Solver::Rk4 => &dynode_ode::RK4,
        }
    }
}

/// Which model, with its model-specific settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ModelKind {
    /// The NN baseline: an MLP on `(s, a)` predicting the (normalised) state delta, trained on
    /// single transitions.
    Nn,
    /// DyNODE: an MLP vector field `ds/dt = f(s, a)`, integrated over each control step with
    /// the action held constant, trained with the path loss over windows of `window` steps.
    DyNode {
        /// The solver.
        solver: Solver,
        /// `H`: actions per training window (paper: 20 for Euler, 7 for RK4). Configs of
        /// earlier versions call it `horizon`.
        #[serde(alias = "horizon")]
        window: usize,
        /// `m`: solver steps per control step.
        substeps: usize,
    },
}

/// The training loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Loss {
    /// Mean absolute error (the paper's path loss).
    L1,
    /// Mean squared error (the reference code).
    Mse,
}

/// An optional learned reward `r(s, a)` trained beside the dynamics (the reference code's
/// reward head: 3 x 200 ReLU, tanh output).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardHeadConfig {
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Output activation (tanh bounds rewards to [-1, 1], which suits dm_control's [0, 1]).
    pub output_activation: Activation,
    /// The head predicts `scale` times its output activation, so that a bounded activation
    /// covers a task's rewards (tanh with `scale: 100.0` spans mountain car's goal reward of
    /// 100); 1 (the reference code's, and left out when written) changes nothing.
    #[serde(skip_serializing_if = "RewardHeadConfig::is_unscaled")]
    pub scale: f64,
}

impl RewardHeadConfig {
    /// The closed interval the head can predict: its output activation's range times
    /// [`scale`](Self::scale).
    pub fn range(&self) -> (f64, f64) {
        let (lo, hi) = self.output_activation.range();
        (lo * self.scale, hi * self.scale)
    }

    fn is_unscaled(scale: &f64) -> bool {
        *scale == 1.0
    }
}

impl Default for RewardHeadConfig {
    fn default() -> Self {
        RewardHeadConfig {
            hidden: vec![200; 3],
            activation: Activation::Relu,
            output_activation: Activation::Tanh,
            scale: 1.0,
        }
    }
}

/// The latest revision of the training rules ([`ModelConfig::training_rules`]).
pub const TRAINING_RULES: u32 = 2;

/// A dynamics model's full configuration. Defaults follow the DyNODE reference code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// NN baseline or DyNODE.
    pub kind: ModelKind,
    /// Hidden widths (reference: 4 x 200).
    #[serde(default = "default_hidden")]
    pub hidden: Vec<usize>,
    /// Hidden activation; `None`: ELU for DyNODE, SiLU for the NN (the reference code).
    #[serde(default)]
    pub activation: Option<Activation>,
    /// Initialiser (reference: orthogonal, zero biases).
    #[serde(default = "default_init")]
    pub init: Init,
    /// Training loss; `None`: L1 for DyNODE (the paper's path loss), MSE for the NN (the
    /// reference code).
    #[serde(default)]
    pub loss: Option<Loss>,
    /// Control interval the model steps over; `None`: the env's control timestep.
    #[serde(default)]
    pub dt: Option<f64>,
    /// Std of Gaussian noise added to the input states during training, in observation units
    /// (the paper adds noise "for better performance"; 0 disables it).
    #[serde(default)]
    pub state_noise_std: f64,
    /// Normalise states, actions and outputs with statistics of the training data.
    #[serde(default = "default_true")]
    pub normalize: bool,
    /// With normalisation: every std at least this fraction of its group's largest (see
    /// [`Normalizer::fit_with_floor`](crate::Normalizer::fit_with_floor)); `None`: the raw
    /// stds (a dimension that barely moved in the data keeps its tiny std).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std_floor: Option<f64>,
    /// Optimiser (Adam, reference lr 1e-3).
    #[serde(default)]
    pub optimizer: AdamConfig,
    /// Clip gradients to this global norm (`None`: no clipping).
    #[serde(default)]
    pub grad_clip: Option<f64>,
    /// Windows (DyNODE) or transitions (NN) per training step.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Training steps.
    #[serde(default = "default_iterations")]
    pub iterations: u64,
    /// Seed of the initialisation and of batch sampling.
    #[serde(default)]
    pub seed: u64,
    /// A learned reward head (for model-based RL without the true reward function).
    #[serde(default)]
    pub reward_head: Option<RewardHeadConfig>,
    /// The model's name in run directories, reports and figures, in place of the kind's
    /// (`nn`, `dynode-rk4`, ...): needed to tell apart two models of one kind in one
    /// experiment, e.g. an ablation over the window or the sub-steps. Letters, digits, `-`,
    /// `_` and `.` only (it is a directory name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// NN only: the network also takes each transition's `dt / dt_model` as an input, so that
    /// one model predicts over irregular time steps (data with a time column). DyNODE needs no
    /// such input: it integrates its vector field over each transition's own `dt`. Off (and
    /// absent from written configs) for the fixed-step data of the built-in tasks.
    #[serde(default, skip_serializing_if = "is_false")]
    pub time_input: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn default_hidden() -> Vec<usize> {
    vec![200; 4]
}
fn default_init() -> Init {
    Init::Orthogonal { gain: 1.0 }
}
fn default_true() -> bool {
    true
}
fn default_batch() -> usize {
    64
}
fn default_iterations() -> u64 {
    2000
}

impl ModelConfig {
    /// A config of `kind` with every other field at its default.
    pub fn new(kind: ModelKind) -> Self {
        ModelConfig {
            kind,
            hidden: default_hidden(),
            activation: None,
            init: default_init(),
            loss: None,
            dt: None,
            state_noise_std: 0.0,
            normalize: true,
            std_floor: None,
            optimizer: AdamConfig::default(),
            grad_clip: None,
            batch_size: default_batch(),
            iterations: default_iterations(),
            seed: 0,
            reward_head: None,
            label: None,
            time_input: false,
        }
    }

    /// The NN baseline with the reference architecture.
    pub fn nn() -> Self {
        Self::new(ModelKind::Nn)
    }

    /// DyNODE-Euler as in the paper (H = 20, one Euler step per control step).
    pub fn dynode_euler() -> Self {
        Self::new(ModelKind::DyNode {
            solver: Solver::Euler,
            window: 20,
            substeps: 1,
        })
    }

    /// DyNODE-RK4 as in the paper (H = 7, one RK4 step per control step).
    pub fn dynode_rk4() -> Self {
        Self::new(ModelKind::DyNode {
            solver: Solver::Rk4,
            window: 7,
            substeps: 1,
        })
    }

    /// The hidden activation in effect.
    pub fn activation(&self) -> Activation {
        self.activation.unwrap_or(match self.kind {
            ModelKind::Nn => Activation::Silu,
            ModelKind::DyNode { .. } => Activation::Elu,
        })
    }

    /// The loss in effect.
    pub fn loss(&self) -> Loss {
        self.loss.unwrap_or(match self.kind {
            ModelKind::Nn => Loss::Mse,
            ModelKind::DyNode { .. } => Loss::L1,
        })
    }

    /// Training window length: `H` for DyNODE, 1 for the NN.
    pub fn window(&self) -> usize {
        match self.kind {
            ModelKind::Nn => 1,
            ModelKind::DyNode { window, .. } => window,
        }
    }

    /// The revision of this crate's training rules that decides this config's results, for
    /// run directories and checkpoints to tell results of older builds from this one's
    /// ([`TRAINING_RULES`] is the latest). A revision changes the results of some configs
    /// only; each config names the latest revision that changed its own:
    ///
    /// - 1: every config, before 2026-12-24.
    /// - 2: a reward head trains on every step of a window (revision 1: on the first step
    ///   only, so with windows longer than one step it never saw an episode's last
    ///   transitions). Configs with a reward head and a window above 1 are at revision 2;
    ///   the others did not change.
    pub fn training_rules(&self) -> u32 {
        if self.reward_head.is_some() && self.window() > 1 {
            2
        } else {
            1
        }
    }

    /// The model's name: its [`label`](Self::label) if it has one, else its kind's
    /// ([`kind_name`](Self::kind_name)).
    pub fn name(&self) -> &str {
        self.label.as_deref().unwrap_or(self.kind_name())
    }

    /// The kind's short name: `nn`, `dynode-euler`, `dynode-rk4`, `dynode-midpoint`.
    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            ModelKind::Nn => "nn",
            ModelKind::DyNode { solver, .. } => match solver {
                Solver::Euler => "dynode-euler",
                Solver::Midpoint => "dynode-midpoint",
                Solver::Rk4 => "dynode-rk4",
            },
        }
    }

    /// Network evaluations per training window: `H x m x stages` for DyNODE, 1 for the NN.
    pub fn evaluations_per_window(&self) -> u128 {
        match self.kind {
            ModelKind::Nn => 1,
            ModelKind::DyNode {
                solver,
                window,
                substeps,
            } => crate::limits::product(&[
                window as u128,
                substeps as u128,
                solver.tableau().stages() as u128,
            ]),
        }
    }

    /// Checks the memory the sizes imply ([`crate::limits`]): the weights of the network and
    /// the reward head, and the activations of one training step.
    fn validate_sizes(&self) -> Result<()> {
        use crate::limits::{ACTIVATION_BYTES, check, check_mlp, mlp_units, product};
        let config = |(field, why): (String, String)| DynamicsError::Config { field, why };
        check_mlp("hidden", &self.hidden, 1).map_err(config)?;
        if let Some(r) = &self.reward_head {
            check_mlp("reward_head.hidden", &r.hidden, 1).map_err(config)?;
        }
        let evals = self.evaluations_per_window();
        let bytes = product(&[
            self.batch_size as u128,
            evals,
            mlp_units(&self.hidden),
            ACTIVATION_BYTES,
        ]);
        // Name the factor that is out of proportion.
        let field = match self.kind {
            ModelKind::DyNode {
                window, substeps, ..
            } if window.max(substeps) > self.batch_size => {
                if window >= substeps {
                    "kind.window"
                } else {
                    "kind.substeps"
                }
            }
            _ => "batch_size",
        };
        check(bytes, "activations per training step", || {
            format!(
                "{} windows x {evals} network evaluations x {} units",
                self.batch_size,
                mlp_units(&self.hidden)
            )
        })
        .map_err(|why| config((field.into(), why)))
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, why: String| {
            Err(DynamicsError::Config {
                field: field.into(),
                why,
            })
        };
        if let ModelKind::DyNode {
            window, substeps, ..
        } = self.kind
        {
            if window == 0 {
                return bad("kind.window", "must be at least 1".into());
            }
            if substeps == 0 {
                return bad("kind.substeps", "must be at least 1".into());
            }
        }
        if let Some(r) = &self.reward_head
            && !(r.scale.is_finite() && r.scale > 0.0)
        {
            return bad(
                "reward_head.scale",
                format!("{}: must be finite and > 0", r.scale),
            );
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(
                "hidden",
                format!(
                    "{:?}: need at least one layer, none of width 0",
                    self.hidden
                ),
            );
        }
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            return bad("dt", format!("{dt}: must be finite and > 0"));
        }
        if !(self.state_noise_std.is_finite() && self.state_noise_std >= 0.0) {
            return bad(
                "state_noise_std",
                format!("{}: must be finite and >= 0", self.state_noise_std),
            );
        }
        if let Some(f) = self.std_floor
            && !(f > 0.0 && f <= 1.0)
        {
            return bad("std_floor", format!("{f}: must be in (0, 1]"));
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        if let Some(c) = self.grad_clip
            && !(c.is_finite() && c > 0.0)
        {
            return bad("grad_clip", format!("{c}: must be finite and > 0"));
        }
        if let Err(e) = self.optimizer.validate() {
            return bad("optimizer", e.to_string());
        }
        if let Err(e) = self.init.validate() {
            return bad("init", e.to_string());
        }
        if let Some(label) = &self.label {
            let ok = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
            if label.is_empty() || label.starts_with('.') || !label.chars().all(ok) {
                return bad(
                    "label",
                    format!(
                        "{label:?}: a label names the run directory: letters, digits, `-`, `_` \
                         and `.` only, not starting with `.`"
                    ),
                );
            }
        }
        if self.time_input && self.kind != ModelKind::Nn {
            return bad(
                "time_input",
                "only the NN takes dt as an input; DyNODE integrates over each step's own dt"
                    .into(),
            );
        }
        if let Some(r) = &self.reward_head
            && (r.hidden.is_empty() || r.hidden.contains(&0))
        {
            return bad(
                "reward_head.hidden",
                format!("{:?}: need at least one layer, none of width 0", r.hidden),
            );
        }
        self.validate_sizes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_named() {
        for (c, name) in [
            (ModelConfig::nn(), "nn"),
            (ModelConfig::dynode_euler(), "dynode-euler"),
            (ModelConfig::dynode_rk4(), "dynode-rk4"),
        ] {
            c.validate().unwrap();
            assert_eq!(c.name(), name);
        }
        let mut c = ModelConfig::dynode_rk4();
        c.label = Some("rk4-window-14".into());
        c.validate().unwrap();
        assert_eq!((c.name(), c.kind_name()), ("rk4-window-14", "dynode-rk4"));
        for bad in ["", "..", "a/b", "x y"] {
            c.label = Some(bad.into());
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("`label`"), "{bad:?}: {e}");
        }
        assert_eq!(ModelConfig::dynode_euler().window(), 20);
        assert_eq!(ModelConfig::dynode_rk4().window(), 7);
        assert_eq!(ModelConfig::nn().loss(), Loss::Mse);
        assert_eq!(ModelConfig::dynode_rk4().activation(), Activation::Elu);
    }

    #[test]
    fn impossible_values_name_the_field() {
        let mut c = ModelConfig::dynode_euler();
        c.kind = ModelKind::DyNode {
            solver: Solver::Euler,
            window: 0,
            substeps: 1,
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("kind.window")
        );
        let mut c = ModelConfig::nn();
        c.state_noise_std = -0.1;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("state_noise_std")
        );
        let mut c = ModelConfig::nn();
        c.dt = Some(0.0);
        assert!(c.validate().unwrap_err().to_string().contains("`dt`"));
    }

    #[test]
    fn sizes_that_need_too_much_memory_name_the_field() {
        let field = |c: &ModelConfig| match c.validate() {
            Err(DynamicsError::Config { field, why }) => (field, why),
            other => panic!("{other:?}"),
        };
        let mut c = ModelConfig::dynode_rk4();
        c.hidden = vec![200, 100_000, 100_000];
        let (f, why) = field(&c);
        assert_eq!(f, "hidden[1]");
        assert!(why.contains("GiB of weights"), "{why}");
        let mut c = ModelConfig::nn();
        c.batch_size = 1_000_000_000;
        let (f, why) = field(&c);
        assert_eq!(f, "batch_size");
        assert!(why.contains("activations per training step"), "{why}");
        let mut c = ModelConfig::dynode_euler();
        c.kind = ModelKind::DyNode {
            solver: Solver::Rk4,
            window: 10_000_000,
            substeps: 1,
        };
        assert_eq!(field(&c).0, "kind.window");
        let mut c = ModelConfig::nn();
        c.reward_head = Some(RewardHeadConfig {
            hidden: vec![1 << 20; 2],
            ..RewardHeadConfig::default()
        });
        assert_eq!(field(&c).0, "reward_head.hidden[0]");
        // The paper's sizes are far below the limit.
        let mut c = ModelConfig::dynode_euler();
        c.batch_size = 4096;
        c.validate().unwrap();
    }
}
