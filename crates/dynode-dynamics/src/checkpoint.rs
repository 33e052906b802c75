//! A model's checkpoint: config, sizes, normalisation, parameters, optimiser and RNG state,
//! enough to restore the model and resume its training bit for bit.

use dynode_autodiff::{Adam, AdamState, Arrays, ParamSnapshot, Scalar};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::config::ModelConfig;
use crate::error::{DynamicsError, Result};
use crate::normalize::{Normalizer, NormalizerError};
use crate::shared::{Core, OutMap, per_second};

const CHECKPOINT_FORMAT: &str = "dynode-model";
/// Version of [`ModelCheckpoint`]'s format.
pub const CHECKPOINT_VERSION: u32 = 1;

/// A model's full state: config, sizes, normalisation, parameters, optimiser and RNG state.
/// Serialisable with serde; restoring it resumes training bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "T: Scalar")]
pub struct ModelCheckpoint<T: Scalar = f32> {
    /// Always `"dynode-model"`.
    pub format: String,
    /// [`CHECKPOINT_VERSION`] when written.
    pub version: u32,
    /// The model's config.
    pub config: ModelConfig,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Control interval.
    pub dt: f64,
    /// Normalisation.
    pub normalizer: Normalizer,
    /// Network (and reward head) parameters.
    pub params: ParamSnapshot<T>,
    /// Adam's moments.
    pub optimizer: AdamState<T>,
    /// The batch-sampling RNG.
    pub rng: ChaCha8Rng,
    /// Training steps taken.
    pub iteration: u64,
    /// The revision of the training rules the model was trained under (the writing build's
    /// [`ModelConfig::training_rules`]); `None` in checkpoints written before they recorded it
    /// (2026-12-24), which are taken to be this build's. A model restored from a checkpoint of
    /// another revision predicts, but refuses to train ([`DynamicsError::OtherTrainingRules`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_rules: Option<u32>,
}

/// What makes a checkpoint's values impossible for the model it describes (a hand-edited or
/// damaged file): found by [`ModelCheckpoint::validate`] before anything is restored.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum CorruptCheckpoint {
    /// A size of 0.
    #[error("obs_dim is {obs_dim} and act_dim {act_dim}: both must be at least 1")]
    Dims {
        /// Observation width.
        obs_dim: usize,
        /// Action width.
        act_dim: usize,
    },
    /// A control interval that is not finite and positive.
    #[error("dt is {0}: the control interval must be finite and > 0")]
    Dt(f64),
    /// Normalisation statistics of the wrong lengths or with impossible values.
    #[error("{0}")]
    Normalizer(NormalizerError),
}

impl From<NormalizerError> for CorruptCheckpoint {
    fn from(e: NormalizerError) -> Self {
        CorruptCheckpoint::Normalizer(e)
    }
}

impl<T: Scalar> ModelCheckpoint<T> {
    /// Checks the values a model would use without further checks: the sizes, `dt`, and the
    /// normaliser ([`Normalizer::validate`]: lengths `obs_dim`/`act_dim`, finite means, stds
    /// finite and positive within a fit's range, an output map that `T` holds). Parameters and
    /// optimiser state are checked against the model when restored. [`DynamicsModel::restore`]
    /// calls it first; a loader calls it to say which file is corrupt.
    ///
    /// [`DynamicsModel::restore`]: crate::DynamicsModel::restore
    pub fn validate(&self) -> Result<(), CorruptCheckpoint> {
        if self.obs_dim == 0 || self.act_dim == 0 {
            return Err(CorruptCheckpoint::Dims {
                obs_dim: self.obs_dim,
                act_dim: self.act_dim,
            });
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(CorruptCheckpoint::Dt(self.dt));
        }
        let dt = per_second(&self.config.kind).then_some(self.dt);
        OutMap::<T>::of(&self.normalizer, self.obs_dim, self.act_dim, dt)?;
        Ok(())
    }

    /// [`DynamicsError::OtherTrainingRules`] if the checkpoint records another revision of the
    /// training rules than this build gives its config: what training the restored model would
    /// refuse, for a caller that resumes training to say before it starts.
    pub fn check_training_rules(&self) -> Result<()> {
        self.training_rules
            .map_or(Ok(()), |recorded| trained_under(recorded, &self.config))
    }

    /// Moves the parameters (`{prefix}.params.NAME`, `[rows, cols]`) and Adam's moments
    /// (`{prefix}.adam.m.I`, `{prefix}.adam.v.I`) into `arrays`, leaving the metadata: how a
    /// checkpoint file keeps them in a tensor format.
    pub fn take_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        self.params
            .take_arrays(&format!("{prefix}.params"), arrays)?;
        self.optimizer
            .take_arrays(&format!("{prefix}.adam"), arrays)?;
        Ok(())
    }

    /// Takes back what [`take_arrays`](Self::take_arrays) moved out (types and shapes checked).
    pub fn put_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        self.params
            .put_arrays(&format!("{prefix}.params"), arrays)?;
        self.optimizer
            .put_arrays(&format!("{prefix}.adam"), arrays)?;
        Ok(())
    }
}

/// [`DynamicsError::OtherTrainingRules`] unless parameters trained under revision `recorded`
/// may train on under `config`'s revision in this build.
pub(crate) fn trained_under(recorded: u32, config: &ModelConfig) -> Result<()> {
    let current = config.training_rules();
    if recorded == current {
        return Ok(());
    }
    Err(DynamicsError::OtherTrainingRules { recorded, current })
}

impl<T: Scalar> Core<T> {
    pub fn checkpoint(&self) -> ModelCheckpoint<T> {
        ModelCheckpoint {
            format: CHECKPOINT_FORMAT.into(),
            version: CHECKPOINT_VERSION,
            config: self.config.clone(),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            dt: self.dt,
            normalizer: self.norm.clone(),
            params: self.tape.snapshot(&self.params()),
            optimizer: self.adam.state().clone(),
            rng: self.rng.clone(),
            iteration: self.iteration,
            training_rules: Some(self.trained_under),
        }
    }

    pub fn restore(&mut self, c: &ModelCheckpoint<T>) -> Result<()> {
        if c.format != CHECKPOINT_FORMAT || c.version != CHECKPOINT_VERSION {
            return Err(DynamicsError::Checkpoint(format!(
                "format `{}` version {}, this build reads `{CHECKPOINT_FORMAT}` version \
                 {CHECKPOINT_VERSION}",
                c.format, c.version
            )));
        }
        if c.config != self.config || c.obs_dim != self.obs_dim || c.act_dim != self.act_dim {
            return Err(DynamicsError::Checkpoint(format!(
                "checkpoint of a `{}` model with obs_dim {}, act_dim {} (and its config) does \
                 not match this `{}` model with obs_dim {}, act_dim {}",
                c.config.name(),
                c.obs_dim,
                c.act_dim,
                self.config.name(),
                self.obs_dim,
                self.act_dim
            )));
        }
        c.validate()?;
        // Check everything before changing anything: parameters are validated by restore's
        // own checks, the optimiser state by a trial load into a copy.
        let params = self.params();
        let mut adam = Adam::try_new(&self.tape, params.clone(), self.config.optimizer)?;
        adam.load_state(c.optimizer.clone())?;
        let dt = per_second(&self.config.kind).then_some(c.dt);
        let out_map = OutMap::of(&c.normalizer, self.obs_dim, self.act_dim, dt)
            .map_err(CorruptCheckpoint::from)?;
        self.tape.restore(&params, &c.params)?;
        self.adam = adam;
        self.norm = c.normalizer.clone();
        self.out_affine = out_map;
        self.dt = c.dt;
        self.rng = c.rng.clone();
        self.iteration = c.iteration;
        self.trained_under = c.training_rules.unwrap_or(self.config.training_rules());
        Ok(())
    }
}
