//! Exported models (feature `export`): a trained model's weights and normalisation as
//! safetensors (`model.safetensors`) and a small JSON description of its architecture
//! (`model.json`), for other tools, and [`ExportedModel::load`] for Rust code that only
//! predicts (this crate and `dynode-autodiff`; no CLI, no Rerun).
//!
//! `model.safetensors` holds, as `F32` (weights) and `F64` (normalisation) arrays:
//! - `net.{i}.weight` `[inputs, outputs]` and `net.{i}.bias` `[1, outputs]` for each layer `i`
//!   (`y = x W + b`; the description's `activation` after every layer but the last),
//! - `normalizer.{obs_mean, obs_std, act_mean, act_std, delta_mean, delta_std}`.
//!
//! In Python: `w = safetensors.numpy.load_file("model.safetensors")`, `json.load(open(
//! "model.json"))`; the description's `step` says how one prediction is computed from them.
//!
//! ```no_run
//! use dynode_dynamics::export::ExportedModel;
//! let model = ExportedModel::load("exported/pendulum-rk4".as_ref())?;
//! let d = &model.description;
//! // One step from a state through an action, over the model's dt.
//! let next = model.predict(&vec![0.0; d.obs_dim], &vec![0.0; d.act_dim], 1)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::ops::Deref;
use std::path::{Path, PathBuf};

use dynode_autodiff::{Arrays, NamedArray};
use serde::{Deserialize, Serialize};
use sha2::{Digest as _, Sha256};
use thiserror::Error;

use crate::{
    DynamicsError, DynamicsModel, ModelCheckpoint, ModelConfig, ModelKind, Normalizer, build_model,
};

/// The weights file of an export.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The description file of an export.
pub const DESCRIPTION_FILE: &str = "model.json";
const FORMAT: &str = "dynode-exported-model";
/// Version of the export format.
pub const EXPORT_VERSION: u32 = 1;

/// What can go wrong exporting or loading a model; every variant names the file.
#[derive(Debug, Error)]
pub enum ExportError {
    /// A file cannot be read (the I/O error is the [`source`](std::error::Error::source)).
    #[error("reading {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `model.json` is not a description this build reads.
    #[error("{path} is not a dynode model description: {why}")]
    Description {
        /// The file.
        path: PathBuf,
        /// Why (a JSON error, or the format and version found).
        why: String,
    },
    /// `model.safetensors` does not match its description's checksum.
    #[error(
        "{weights} does not match {description} (its SHA-256 differs): the files of two \
         exports are mixed or one is damaged"
    )]
    Checksum {
        /// The weights file.
        weights: PathBuf,
        /// The description file.
        description: PathBuf,
    },
    /// The weights do not fit the described model (missing, extra or misshapen arrays) or
    /// are not a safetensors file (what is wrong is the [`source`](std::error::Error::source)).
    #[error("loading {path}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What is wrong.
        source: DynamicsError,
    },
    /// The weights hold values no model can have (e.g. a normaliser std of 0): the file was
    /// edited or damaged before its checksum was written.
    #[error("{path} is corrupt: {error}")]
    Corrupt {
        /// The weights file.
        path: PathBuf,
        /// What is wrong (in the message, so not also a `source`).
        error: crate::CorruptCheckpoint,
    },
    /// The model cannot be exported (its parameters do not encode).
    #[error("exporting the model: {0}")]
    Export(#[source] DynamicsError),
}

/// `model.json`: what a reader needs to rebuild the model from `model.safetensors`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelDescription {
    /// Always `"dynode-exported-model"`.
    pub format: String,
    /// [`EXPORT_VERSION`] when written.
    pub version: u32,
    /// `nn`, `dynode-euler`, `dynode-rk4`, ...
    pub kind: String,
    /// Observation (state) width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// The nominal step in seconds: one prediction of [`DynamicsModel::rollout`].
    pub dt: f64,
    /// State names, in the model's order (logged data: the state columns).
    pub state: Vec<String>,
    /// Action names.
    pub action: Vec<String>,
    /// The time column the model was fitted with, if any (then predict with per-step
    /// durations, [`DynamicsModel::rollout_timed`]).
    pub time: Option<String>,
    /// Layers of the network: the weight and bias array names and their sizes.
    pub layers: Vec<Layer>,
    /// The hidden activation (`Elu`, `Silu`, ...), after every layer but the last.
    pub activation: String,
    /// How one step is computed, in words (for readers in other languages).
    pub step: String,
    /// SHA-256 of `model.safetensors`.
    pub weights_sha256: String,
    /// The full model config (this crate rebuilds the model from it).
    pub config: ModelConfig,
}

/// One layer of the network in `model.safetensors`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layer {
    /// The weight array, `[inputs, outputs]`.
    pub weight: String,
    /// The bias array, `[1, outputs]`.
    pub bias: String,
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
}

/// How the model computes one step, for [`ModelDescription::step`].
fn step_text(config: &ModelConfig) -> String {
    let norm = "s~ = (s - obs_mean) / obs_std, a~ = (a - act_mean) / act_std";
    match config.kind {
        ModelKind::Nn => format!(
            "{norm}; x = concat(s~, a~{}); y = net(x); s' = s + delta_mean + delta_std * y",
            if config.time_input {
                ", dt / model.dt"
            } else {
                ""
            }
        ),
        ModelKind::DyNode {
            solver, substeps, ..
        } => format!(
            "{norm}; ds~/dt = (delta_mean + delta_std * net(concat(s~, a~))) / (obs_std * \
             model.dt); integrate over the step's dt with {solver:?}, {substeps} step(s), a \
             held constant; s' = obs_mean + obs_std * s~(dt)"
        ),
    }
}

/// Names of the state and action columns (and the time column) an export records.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Names {
    /// State names.
    pub state: Vec<String>,
    /// Action names.
    pub action: Vec<String>,
    /// The time column.
    pub time: Option<String>,
}

/// The two files of an export, as bytes: the caller writes them (weights first, so that a
/// description never names weights that are not there).
#[derive(Clone, Debug, PartialEq)]
pub struct ExportFiles {
    /// `model.safetensors`.
    pub weights: Vec<u8>,
    /// `model.json`, pretty-printed, ending in a newline.
    pub description: Vec<u8>,
}

/// The export of `model`: the same model always gives the same bytes.
pub fn export(model: &dyn DynamicsModel, names: &Names) -> Result<ExportFiles, ExportError> {
    let mut ck = model.checkpoint();
    let weights = weights_file(&mut ck).map_err(ExportError::Export)?;
    let layers = ck
        .params
        .params
        .iter()
        .filter(|r| r.name.starts_with("net.") && r.name.ends_with(".weight"))
        .map(|r| Layer {
            weight: r.name.clone(),
            bias: r.name.replace(".weight", ".bias"),
            inputs: r.rows,
            outputs: r.cols,
        })
        .collect();
    let description = ModelDescription {
        format: FORMAT.into(),
        version: EXPORT_VERSION,
        kind: ck.config.kind_name().into(),
        obs_dim: ck.obs_dim,
        act_dim: ck.act_dim,
        dt: ck.dt,
        state: names.state.clone(),
        action: names.action.clone(),
        time: names.time.clone(),
        layers,
        activation: format!("{:?}", ck.config.activation()),
        step: step_text(&ck.config),
        weights_sha256: sha256_hex(&weights),
        config: ck.config.clone(),
    };
    let mut description =
        serde_json::to_vec_pretty(&description).expect("a model description serialises");
    description.push(b'\n');
    Ok(ExportFiles {
        weights,
        description,
    })
}

/// `model.safetensors` of a checkpoint: its parameters (moved out) and its normalisation.
fn weights_file(ck: &mut ModelCheckpoint) -> crate::Result<Vec<u8>> {
    let mut arrays = Arrays::new();
    for rec in &mut ck.params.params {
        let values = std::mem::take(&mut rec.data);
        arrays.push_values(rec.name.clone(), vec![rec.rows, rec.cols], values)?;
    }
    for (name, v) in ck.normalizer.fields() {
        arrays.push_values(format!("normalizer.{name}"), vec![v.len()], v.to_vec())?;
    }
    Ok(dynode_autodiff::safetensors::encode(&arrays.into_vec())?)
}

/// SHA-256 of `bytes` as 64 lowercase hex digits (the checksum of exports and checkpoints).
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A model loaded from an export: its description and the model, which predicts like the
/// trained one bit for bit (it derefs to [`DynamicsModel`]: `predict`, `rollout`,
/// `rollout_timed`).
pub struct ExportedModel {
    /// What `model.json` says.
    pub description: ModelDescription,
    model: Box<dyn DynamicsModel>,
}

impl Deref for ExportedModel {
    type Target = dyn DynamicsModel;
    fn deref(&self) -> &Self::Target {
        self.model.as_ref()
    }
}

impl ExportedModel {
    /// Reads `model.json` and `model.safetensors` from `dir` (checksum, names, shapes and the
    /// config all checked) and rebuilds the model.
    pub fn load(dir: &Path) -> Result<ExportedModel, ExportError> {
        let desc_path = dir.join(DESCRIPTION_FILE);
        let weights_path = dir.join(WEIGHTS_FILE);
        let read = |path: &Path| {
            std::fs::read(path).map_err(|source| ExportError::Read {
                path: path.to_path_buf(),
                source,
            })
        };
        let text = read(&desc_path)?;
        let description: ModelDescription =
            serde_json::from_slice(&text).map_err(|e| ExportError::Description {
                path: desc_path.clone(),
                why: e.to_string(),
            })?;
        if description.format != FORMAT || description.version != EXPORT_VERSION {
            return Err(ExportError::Description {
                path: desc_path,
                why: format!(
                    "format `{}` version {}, this build reads `{FORMAT}` version \
                     {EXPORT_VERSION}",
                    description.format, description.version
                ),
            });
        }
        let bytes = read(&weights_path)?;
        if sha256_hex(&bytes) != description.weights_sha256 {
            return Err(ExportError::Checksum {
                weights: weights_path,
                description: desc_path,
            });
        }
        let model = dynode_autodiff::safetensors::decode(&bytes)
            .map_err(DynamicsError::from)
            .and_then(|arrays| rebuild(&description, arrays))
            .map_err(|source| match source {
                DynamicsError::CorruptCheckpoint(error) => ExportError::Corrupt {
                    path: weights_path,
                    error,
                },
                source => ExportError::Weights {
                    path: weights_path,
                    source,
                },
            })?;
        Ok(ExportedModel { description, model })
    }

    /// The model.
    pub fn model(&self) -> &dyn DynamicsModel {
        self.model.as_ref()
    }
}

/// The model of `d` with the parameters and normalisation of `arrays` (every array used).
fn rebuild(d: &ModelDescription, arrays: Vec<NamedArray>) -> crate::Result<Box<dyn DynamicsModel>> {
    let mut model = build_model(&d.config, d.obs_dim, d.act_dim, d.dt)?;
    let mut arrays = Arrays::from_vec(arrays)?;
    let mut ck = model.checkpoint();
    for rec in &mut ck.params.params {
        rec.data = arrays.take(&rec.name, &[rec.rows, rec.cols])?;
    }
    let mut take =
        |name: &str, len: usize| arrays.take::<f64>(&format!("normalizer.{name}"), &[len]);
    let (o, a) = (d.obs_dim, d.act_dim);
    ck.normalizer = Normalizer {
        obs_mean: take("obs_mean", o)?,
        obs_std: take("obs_std", o)?,
        act_mean: take("act_mean", a)?,
        act_std: take("act_std", a)?,
        delta_mean: take("delta_mean", o)?,
        delta_std: take("delta_std", o)?,
    };
    arrays.finish()?;
    ck.dt = d.dt;
    model.restore(&ck)?;
    Ok(model)
}
