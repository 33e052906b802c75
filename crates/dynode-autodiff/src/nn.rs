//! Modules: [`Linear`] layers and [`Mlp`]s with a choice of activation and initialiser.
//!
//! Modules hold [`Param`] handles into a [`Tape`]; `forward` records the layer on the tape of
//! its input. Weights are stored `[in, out]` so that a layer is `x · W + b` on a batch `x` of
//! shape `[batch, in]`.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{AutodiffError, Result};
use crate::init::Init;
use crate::op::Unary;
use crate::scalar::Scalar;
use crate::tape::{Param, Tape};
use crate::var::Var;

/// Something with parameters.
pub trait Module {
    /// The module's parameters, in a fixed order (used by optimisers and checkpoints).
    fn params(&self) -> Vec<Param>;
}

/// An elementwise activation function.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// No activation.
    Identity,
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// `1 / (1 + e^-x)`.
    Sigmoid,
    /// ELU (alpha 1): the DyNODE reference code's vector field.
    Elu,
    /// SiLU / swish `x sigmoid(x)`: the reference code's NN baseline.
    Silu,
    /// `ln(1 + e^x)`.
    Softplus,
}

impl Activation {
    /// Every activation, in declaration order (for tests and listings).
    pub const ALL: [Activation; 7] = [
        Activation::Identity,
        Activation::Relu,
        Activation::Tanh,
        Activation::Sigmoid,
        Activation::Elu,
        Activation::Silu,
        Activation::Softplus,
    ];

    /// Applies the activation.
    #[track_caller]
    pub fn apply<'t, T: Scalar>(self, x: Var<'t, T>) -> Var<'t, T> {
        match self {
            Activation::Identity => x,
            Activation::Relu => x.relu(),
            Activation::Tanh => x.tanh(),
            Activation::Sigmoid => x.sigmoid(),
            Activation::Elu => x.elu(),
            Activation::Silu => x.silu(),
            Activation::Softplus => x.softplus(),
        }
    }

    /// The closed hull of the values the activation can output, `(low, high)` (infinite when
    /// unbounded): what a network ending in it can predict at all (tanh: `[-1, 1]`).
    pub fn range(self) -> (f64, f64) {
        match self {
            Activation::Identity => (f64::NEG_INFINITY, f64::INFINITY),
            Activation::Relu | Activation::Softplus => (0.0, f64::INFINITY),
            Activation::Tanh => (-1.0, 1.0),
            Activation::Sigmoid => (0.0, 1.0),
            Activation::Elu => (-1.0, f64::INFINITY),
            // x sigmoid(x) is smallest at x = -1.2785: -0.2785.
            Activation::Silu => (-0.278_464_542_761_074, f64::INFINITY),
        }
    }

    /// The elementwise op behind the activation (`None` for the identity).
    pub(crate) fn unary(self) -> Option<Unary> {
        match self {
            Activation::Identity => None,
            Activation::Relu => Some(Unary::Relu),
            Activation::Tanh => Some(Unary::Tanh),
            Activation::Sigmoid => Some(Unary::Sigmoid),
            Activation::Elu => Some(Unary::Elu),
            Activation::Silu => Some(Unary::Silu),
            Activation::Softplus => Some(Unary::Softplus),
        }
    }
}

/// A fully connected layer `x · W + b`, `W: [in, out]`, `b: [1, out]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Linear {
    /// `[in, out]`.
    pub weight: Param,
    /// `[1, out]`.
    pub bias: Param,
    inputs: usize,
    outputs: usize,
}

impl Linear {
    /// A new layer whose parameters are named `{name}.weight` and `{name}.bias`.
    ///
    /// # Panics
    /// When `inputs` or `outputs` is 0 or the initialiser's gain is not finite and > 0; see
    /// [`Linear::try_new`].
    #[track_caller]
    pub fn new<T: Scalar>(
        tape: &Tape<T>,
        name: &str,
        inputs: usize,
        outputs: usize,
        init: Init,
        rng: &mut impl Rng,
    ) -> Self {
        Self::try_new(tape, name, inputs, outputs, init, rng).unwrap_or_else(|e| panic!("{e}"))
    }

    /// A new layer, or an error when `inputs` or `outputs` is 0 or the initialiser is invalid
    /// ([`Init::validate`]); nothing is drawn from `rng` then.
    pub fn try_new<T: Scalar>(
        tape: &Tape<T>,
        name: &str,
        inputs: usize,
        outputs: usize,
        init: Init,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        if inputs == 0 || outputs == 0 {
            return Err(AutodiffError::InvalidArgument {
                op: "Linear",
                why: format!(
                    "layer `{name}`: {inputs} inputs, {outputs} outputs: both must be >= 1"
                ),
            });
        }
        init.validate()?;
        let w = init.weight(inputs, outputs, rng);
        let b = init.bias(inputs, outputs, rng);
        Ok(Linear {
            weight: tape.param(format!("{name}.weight"), w, inputs, outputs),
            bias: tape.param(format!("{name}.bias"), b, 1, outputs),
            inputs,
            outputs,
        })
    }

    /// `x · W + b` for `x: [batch, in]`.
    ///
    /// # Panics
    /// When `x` does not have `in` columns.
    #[track_caller]
    pub fn forward<'t, T: Scalar>(&self, x: Var<'t, T>) -> Var<'t, T> {
        self.forward_act(x, Activation::Identity)
    }

    /// `act(x · W + b)`, in one fused node where the activation allows
    /// ([`Var::linear_act`]).
    ///
    /// # Panics
    /// When `x` does not have `in` columns.
    #[track_caller]
    pub fn forward_act<'t, T: Scalar>(&self, x: Var<'t, T>, act: Activation) -> Var<'t, T> {
        let tape = x.tape();
        assert!(
            x.cols() == self.inputs,
            "Linear: input has {} columns, the layer takes {}",
            x.cols(),
            self.inputs
        );
        x.linear_act(tape.var(self.weight), tape.var(self.bias), act)
    }

    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.outputs
    }
}

impl Module for Linear {
    fn params(&self) -> Vec<Param> {
        vec![self.weight, self.bias]
    }
}

/// Shape and activations of an [`Mlp`]; serialisable (part of model configs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpConfig {
    /// Layer widths from input to output, e.g. `[6, 200, 200, 5]`: `len - 1` layers.
    pub widths: Vec<usize>,
    /// One activation per layer (`widths.len() - 1`): the last is the output activation.
    pub activations: Vec<Activation>,
    /// Initialiser of every layer.
    pub init: Init,
}

impl MlpConfig {
    /// `input -> hidden[0] -> ... -> output`, `hidden_activation` after every hidden layer and
    /// `output_activation` after the last, PyTorch's default initialiser.
    pub fn new(
        input: usize,
        hidden: &[usize],
        output: usize,
        hidden_activation: Activation,
        output_activation: Activation,
    ) -> Self {
        let mut widths = vec![input];
        widths.extend_from_slice(hidden);
        widths.push(output);
        let mut activations = vec![hidden_activation; hidden.len()];
        activations.push(output_activation);
        MlpConfig {
            widths,
            activations,
            init: Init::TorchDefault,
        }
    }

    /// The same with another initialiser.
    pub fn with_init(mut self, init: Init) -> Self {
        self.init = init;
        self
    }

    /// Checks widths (at least two, none zero) and the activation count.
    pub fn validate(&self) -> Result<()> {
        let bad = |why: String| {
            Err(AutodiffError::InvalidArgument {
                op: "MlpConfig",
                why,
            })
        };
        if self.widths.len() < 2 {
            return bad(format!(
                "widths {:?}: need at least an input and an output width",
                self.widths
            ));
        }
        if self.widths.contains(&0) {
            return bad(format!("widths {:?}: a width is 0", self.widths));
        }
        if self.activations.len() != self.widths.len() - 1 {
            return bad(format!(
                "{} activations for {} layers (widths {:?})",
                self.activations.len(),
                self.widths.len() - 1,
                self.widths
            ));
        }
        self.init.validate()
    }
}

/// A multilayer perceptron: [`Linear`] layers, each followed by its activation.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    layers: Vec<Linear>,
    config: MlpConfig,
}

impl Mlp {
    /// Creates the layers on `tape`, parameters named `{name}.{layer}.weight` / `.bias`.
    ///
    /// # Panics
    /// When the config is invalid; see [`Mlp::try_new`].
    #[track_caller]
    pub fn new<T: Scalar>(
        tape: &Tape<T>,
        name: &str,
        config: &MlpConfig,
        rng: &mut impl Rng,
    ) -> Self {
        Self::try_new(tape, name, config, rng).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Creates the layers, or an error for an invalid config.
    pub fn try_new<T: Scalar>(
        tape: &Tape<T>,
        name: &str,
        config: &MlpConfig,
        rng: &mut impl Rng,
    ) -> Result<Self> {
        config.validate()?;
        let layers = config
            .widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| Linear::new(tape, &format!("{name}.{i}"), w[0], w[1], config.init, rng))
            .collect();
        Ok(Mlp {
            layers,
            config: config.clone(),
        })
    }

    /// Evaluates the network on a batch `x: [batch, widths[0]]`.
    #[track_caller]
    pub fn forward<'t, T: Scalar>(&self, x: Var<'t, T>) -> Var<'t, T> {
        self.layers
            .iter()
            .zip(&self.config.activations)
            .fold(x, |h, (layer, &act)| layer.forward_act(h, act))
    }

    /// The layers.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// The config it was built from.
    pub fn config(&self) -> &MlpConfig {
        &self.config
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.config.widths[0]
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        *self
            .config
            .widths
            .last()
            .expect("validated: at least two widths")
    }
}

impl Module for Mlp {
    fn params(&self) -> Vec<Param> {
        self.layers.iter().flat_map(Linear::params).collect()
    }
}
