//! Exported models: a trained model's weights and normalisation in safetensors
//! (`model.safetensors`) and a small JSON description of its architecture (`model.json`), for
//! other tools and for Rust code without the CLI ([`ExportedModel::load`]).
//!
//! `model.safetensors` holds, as `F32` (weights) and `F64` (normalisation) arrays:
//! - `net.{i}.weight` `[inputs, outputs]` and `net.{i}.bias` `[1, outputs]` for each layer `i`
//!   (`y = x W + b`; the description's `activation` after every layer but the last),
//! - `normalizer.{obs_mean, obs_std, act_mean, act_std, delta_mean, delta_std}`.
//!
//! In Python: `w = safetensors.numpy.load_file("model.safetensors")`, `json.load(open(
//! "model.json"))`; the description's `step` says how one prediction is computed from them.

use std::ops::Deref;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use dynode_autodiff::{Arrays, NamedArray};
use dynode_dynamics::{DynamicsModel, ModelConfig, ModelKind, Normalizer, build_model};
use serde::{Deserialize, Serialize};

use crate::arrayfile::{ArrayFormat, sha256_hex};
use crate::rundir::write_atomic;

/// The weights file of an export.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The description file of an export.
pub const DESCRIPTION_FILE: &str = "model.json";
const FORMAT: &str = "dynode-exported-model";
/// Version of the export format.
pub const EXPORT_VERSION: u32 = 1;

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

/// Writes `model.safetensors` and `model.json` of `model` into `out` (created if needed).
/// Existing files of an earlier export are replaced only by identical ones: another model's
/// export is refused, never overwritten.
pub fn export(model: &dyn DynamicsModel, names: &Names, out: &Path) -> Result<Vec<PathBuf>> {
    let mut ck = model.checkpoint();
    let mut arrays = Arrays::new();
    for rec in &mut ck.params.params {
        arrays.push_values(
            rec.name.clone(),
            vec![rec.rows, rec.cols],
            std::mem::take(&mut rec.data),
        )?;
    }
    let n = &ck.normalizer;
    for (name, v) in normalizer_arrays(n) {
        arrays.push_values(format!("normalizer.{name}"), vec![v.len()], v.to_vec())?;
    }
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
    let weights = ArrayFormat::Safetensors.encode(&arrays.into_vec())?;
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
    let mut json = serde_json::to_vec_pretty(&description)?;
    json.push(b'\n');
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let files = [
        (out.join(WEIGHTS_FILE), weights),
        (out.join(DESCRIPTION_FILE), json),
    ];
    for (path, bytes) in &files {
        if let Ok(old) = std::fs::read(path)
            && &old != bytes
        {
            bail!(
                "{} holds another export: choose another --out, or delete it to replace it",
                path.display()
            );
        }
    }
    // Weights first: a description never names weights that are not there.
    for (path, bytes) in &files {
        write_atomic(path, bytes)?;
    }
    Ok(files.into_iter().map(|(p, _)| p).collect())
}

fn normalizer_arrays(n: &Normalizer) -> [(&'static str, &[f64]); 6] {
    [
        ("obs_mean", &n.obs_mean),
        ("obs_std", &n.obs_std),
        ("act_mean", &n.act_mean),
        ("act_std", &n.act_std),
        ("delta_mean", &n.delta_mean),
        ("delta_std", &n.delta_std),
    ]
}

/// A model loaded from an export: its description and the model, which predicts like the
/// trained one bit for bit (it derefs to [`DynamicsModel`]: `predict`, `rollout`,
/// `rollout_timed`).
///
/// ```no_run
/// use dynode_experiments::export::ExportedModel;
/// let model = ExportedModel::load("exported/pendulum-rk4".as_ref())?;
/// let d = &model.description;
/// // One step from a state through an action, over the model's dt.
/// let next = model.predict(&vec![0.0; d.obs_dim], &vec![0.0; d.act_dim], 1)?;
/// # Ok::<(), anyhow::Error>(())
/// ```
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
    pub fn load(dir: &Path) -> Result<ExportedModel> {
        let desc_path = dir.join(DESCRIPTION_FILE);
        let weights_path = dir.join(WEIGHTS_FILE);
        let text = std::fs::read(&desc_path)
            .with_context(|| format!("reading {}", desc_path.display()))?;
        let description: ModelDescription = serde_json::from_slice(&text).with_context(|| {
            format!("{} is not a dynode model description", desc_path.display())
        })?;
        if description.format != FORMAT || description.version != EXPORT_VERSION {
            bail!(
                "{}: format `{}` version {}, this build reads `{FORMAT}` version {EXPORT_VERSION}",
                desc_path.display(),
                description.format,
                description.version
            );
        }
        let bytes = std::fs::read(&weights_path)
            .with_context(|| format!("reading {}", weights_path.display()))?;
        if sha256_hex(&bytes) != description.weights_sha256 {
            bail!(
                "{} does not match {} (its SHA-256 differs): the files of two exports are mixed \
                 or one is damaged",
                weights_path.display(),
                desc_path.display()
            );
        }
        let model = rebuild(&description, ArrayFormat::Safetensors.decode(&bytes)?)
            .with_context(|| format!("loading {}", weights_path.display()))?;
        Ok(ExportedModel { description, model })
    }

    /// The model.
    pub fn model(&self) -> &dyn DynamicsModel {
        self.model.as_ref()
    }
}

/// The model of `d` with the parameters and normalisation of `arrays` (every array used).
fn rebuild(d: &ModelDescription, arrays: Vec<NamedArray>) -> Result<Box<dyn DynamicsModel>> {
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
