//! Checkpoints: [`ParamSnapshot`], the values of a list of parameters in a versioned serde
//! format, and [`Tape::snapshot`] / [`Tape::restore`] with the checks that make a restore all
//! or nothing.

use serde::{Deserialize, Serialize};

use crate::arrays::Arrays;
use crate::error::{AutodiffError, Result};
use crate::scalar::Scalar;
use crate::tape::{Param, Tape};

const SNAPSHOT_FORMAT: &str = "dynode-params";
/// Version of the parameter snapshot format; bumped on any incompatible change.
pub const SNAPSHOT_VERSION: u32 = 1;

/// Values of a list of parameters, serialisable with serde (checkpoints).
///
/// Versioned: [`Tape::restore`] rejects a snapshot of another format version, element type,
/// parameter count, name or shape with a message saying which.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "T: Scalar")]
pub struct ParamSnapshot<T: Scalar> {
    /// Always `"dynode-params"`.
    pub format: String,
    /// [`SNAPSHOT_VERSION`] when written.
    pub version: u32,
    /// `"f32"` or `"f64"`.
    pub dtype: String,
    /// One record per parameter, in the order given to [`Tape::snapshot`].
    pub params: Vec<ParamRecord<T>>,
}

/// One parameter in a [`ParamSnapshot`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "T: Scalar")]
pub struct ParamRecord<T: Scalar> {
    /// The parameter's name.
    pub name: String,
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Values, row-major. Empty while they are held in [`Arrays`]
    /// ([`ParamSnapshot::take_arrays`]): checkpoint metadata omits it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub data: Vec<T>,
}

impl<T: Scalar> Tape<T> {
    /// Copies the values of `params` into a serialisable snapshot (a checkpoint).
    ///
    /// # Panics
    /// When a parameter was created by another tape.
    #[track_caller]
    pub fn snapshot(&self, params: &[Param]) -> ParamSnapshot<T> {
        let idx: Vec<usize> = params.iter().map(|&p| self.param_index(p)).collect();
        let inner = self.inner.borrow();
        let ps = &inner.params;
        ParamSnapshot {
            format: SNAPSHOT_FORMAT.to_string(),
            version: SNAPSHOT_VERSION,
            dtype: T::NAME.to_string(),
            params: idx
                .into_iter()
                .map(|i| ParamRecord {
                    name: ps.names[i].clone(),
                    rows: ps.shapes[i].0,
                    cols: ps.shapes[i].1,
                    data: ps.values[i].clone(),
                })
                .collect(),
        }
    }

    /// Loads a snapshot into `params`. Checks format, version, element type, count, names and
    /// shapes first: on any mismatch nothing is changed and the error says what differs.
    pub fn restore(&self, params: &[Param], snapshot: &ParamSnapshot<T>) -> Result<()> {
        snapshot.check_header()?;
        let idx = params
            .iter()
            .map(|&p| self.try_param_index(p, "restore"))
            .collect::<Result<Vec<usize>>>()?;
        let mut inner = self.inner.borrow_mut();
        let ps = &mut inner.params;
        if idx.len() != snapshot.params.len() {
            return Err(AutodiffError::Checkpoint(format!(
                "snapshot has {} parameters, the model has {}",
                snapshot.params.len(),
                idx.len()
            )));
        }
        for (&i, rec) in idx.iter().zip(&snapshot.params) {
            if ps.names[i] != rec.name || ps.shapes[i] != (rec.rows, rec.cols) {
                return Err(AutodiffError::Checkpoint(format!(
                    "parameter `{}` [{}, {}] in the model, `{}` [{}, {}] in the snapshot",
                    ps.names[i], ps.shapes[i].0, ps.shapes[i].1, rec.name, rec.rows, rec.cols
                )));
            }
            if rec.data.len() != rec.rows * rec.cols {
                return Err(AutodiffError::Checkpoint(format!(
                    "parameter `{}` has {} values for shape [{}, {}]",
                    rec.name,
                    rec.data.len(),
                    rec.rows,
                    rec.cols
                )));
            }
        }
        for (&i, rec) in idx.iter().zip(&snapshot.params) {
            ps.values[i].copy_from_slice(&rec.data);
        }
        Ok(())
    }
}

impl<T: Scalar> ParamSnapshot<T> {
    /// Moves each parameter's values into `arrays` as `{prefix}.{name}`, shape `[rows, cols]`,
    /// leaving the snapshot's metadata (names, shapes). An error for two parameters of one name.
    pub fn take_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        for rec in &mut self.params {
            let data = std::mem::take(&mut rec.data);
            arrays.push_values(
                format!("{prefix}.{}", rec.name),
                vec![rec.rows, rec.cols],
                data,
            )?;
        }
        Ok(())
    }

    /// Takes back from `arrays` what [`take_arrays`](Self::take_arrays) moved out, checking each
    /// array's element type and shape.
    pub fn put_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        for rec in &mut self.params {
            rec.data = arrays.take(&format!("{prefix}.{}", rec.name), &[rec.rows, rec.cols])?;
        }
        Ok(())
    }

    fn check_header(&self) -> Result<()> {
        if self.format != SNAPSHOT_FORMAT {
            return Err(AutodiffError::Checkpoint(format!(
                "format is `{}`, expected `{SNAPSHOT_FORMAT}`",
                self.format
            )));
        }
        if self.version != SNAPSHOT_VERSION {
            return Err(AutodiffError::Checkpoint(format!(
                "format version {} is not supported (this build reads version {SNAPSHOT_VERSION})",
                self.version
            )));
        }
        if self.dtype != T::NAME {
            return Err(AutodiffError::Checkpoint(format!(
                "element type is {}, the model uses {}",
                self.dtype,
                T::NAME
            )));
        }
        Ok(())
    }
}
