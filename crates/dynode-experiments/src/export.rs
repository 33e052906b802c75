//! `dynode export`: writes a trained model's export (`model.safetensors` + `model.json`, the
//! format of [`dynode_dynamics::export`]) into a directory, never replacing another model's
//! export. Loading needs only `dynode-dynamics` with its `export` feature:
//! [`ExportedModel::load`].

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use dynode_dynamics::DynamicsModel;
pub use dynode_dynamics::export::{
    DESCRIPTION_FILE, EXPORT_VERSION, ExportedModel, Layer, ModelDescription, Names, WEIGHTS_FILE,
};

use crate::rundir::write_atomic;

/// Writes `model.safetensors` and `model.json` of `model` into `out` (created if needed).
/// Existing files of an earlier export are replaced only by identical ones: another model's
/// export is refused, never overwritten.
pub fn export(model: &dyn DynamicsModel, names: &Names, out: &Path) -> Result<Vec<PathBuf>> {
    let export = dynode_dynamics::export::export(model, names)?;
    if out.exists() && !out.is_dir() {
        bail!(
            "{}: exists and is not a directory (an export is a directory holding {WEIGHTS_FILE} \
             and {DESCRIPTION_FILE})",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let files = [
        (out.join(WEIGHTS_FILE), export.weights),
        (out.join(DESCRIPTION_FILE), export.description),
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
