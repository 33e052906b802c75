//! [`NamedArray`]s as a [safetensors](https://huggingface.co/docs/safetensors) file (feature
//! `safetensors`): an 8-byte header length, a JSON header (dtype, shape and byte offsets of each
//! tensor), then the values' little-endian bytes exactly as in memory, so a round trip is bit
//! for bit. Element types `F32`, `F64`, `U64`, `BOOL`. Read elsewhere with
//! `safetensors.numpy.load_file` or `torch`.
//!
//! ```
//! # #[cfg(feature = "safetensors")] {
//! use dynode_autodiff::{Arrays, safetensors};
//! let mut arrays = Arrays::new();
//! arrays.push_values("w".into(), vec![2, 2], vec![1.0f32, 2.0, 3.0, 4.0])?;
//! let bytes = safetensors::encode(&arrays.into_vec())?;
//! let back = safetensors::decode(&bytes)?;
//! assert_eq!(back[0].shape, [2, 2]);
//! # }
//! # Ok::<(), dynode_autodiff::AutodiffError>(())
//! ```

use std::borrow::Cow;
use std::collections::HashMap;

use ::safetensors::{Dtype, SafeTensors, View};

use crate::arrays::{ArrayData, NamedArray};
use crate::error::{AutodiffError, Result};

/// The `__metadata__` of the files this module writes.
const FORMAT: (&str, &str) = ("format", "dynode-checkpoint");

/// An array as a safetensors tensor (its bytes converted on demand).
struct Tensor<'a>(&'a NamedArray);

impl View for Tensor<'_> {
    fn dtype(&self) -> Dtype {
        match self.0.data {
            ArrayData::F32(_) => Dtype::F32,
            ArrayData::F64(_) => Dtype::F64,
            ArrayData::U64(_) => Dtype::U64,
            ArrayData::Bool(_) => Dtype::BOOL,
        }
    }
    fn shape(&self) -> &[usize] {
        &self.0.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Owned(self.0.data.to_le_bytes())
    }
    fn data_len(&self) -> usize {
        self.0.data.len() * self.0.data.width()
    }
}

/// Encodes `arrays` (names unique) as one safetensors file.
pub fn encode(arrays: &[NamedArray]) -> Result<Vec<u8>> {
    let info = HashMap::from([(FORMAT.0.to_string(), FORMAT.1.to_string())]);
    ::safetensors::serialize(
        arrays.iter().map(|a| (a.name.as_str(), Tensor(a))),
        Some(info),
    )
    .map_err(|e| AutodiffError::ArrayFile(format!("encoding safetensors: {e}")))
}

/// Decodes a safetensors file written by [`encode`] or another tool (in the element types
/// above); errors say which tensor is wrong and why.
pub fn decode(bytes: &[u8]) -> Result<Vec<NamedArray>> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| AutodiffError::ArrayFile(format!("not a safetensors file: {e}")))?;
    let mut out = Vec::new();
    for (name, view) in st.tensors() {
        let dtype = match view.dtype() {
            Dtype::F32 => "f32",
            Dtype::F64 => "f64",
            Dtype::U64 => "u64",
            Dtype::BOOL => "bool",
            other => {
                return Err(AutodiffError::ArrayFile(format!(
                    "tensor `{name}` has dtype {other:?}, not one of F32, F64, U64, BOOL"
                )));
            }
        };
        let data = ArrayData::from_le_bytes(dtype, view.data()).map_err(|e| match e {
            AutodiffError::ArrayFile(why) => {
                AutodiffError::ArrayFile(format!("tensor `{name}`: {why}"))
            }
            other => other,
        })?;
        out.push(NamedArray {
            shape: view.shape().to_vec(),
            name,
            data,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Arrays;

    #[test]
    fn round_trip_is_bit_for_bit_in_every_element_type() {
        let mut a = Arrays::new();
        a.push_values("f".into(), vec![3], vec![1.5f32, -0.0, f32::MIN_POSITIVE])
            .unwrap();
        a.push_values("d".into(), vec![1, 2], vec![std::f64::consts::PI, 1e-300])
            .unwrap();
        a.push_values("u".into(), vec![2], vec![0u64, u64::MAX])
            .unwrap();
        a.push_values("b".into(), vec![2], vec![true, false])
            .unwrap();
        let items = a.into_vec();
        let mut back = decode(&encode(&items).unwrap()).unwrap();
        back.sort_by(|x, y| x.name.cmp(&y.name));
        let mut items = items;
        items.sort_by(|x, y| x.name.cmp(&y.name));
        assert_eq!(back, items);
    }

    #[test]
    fn damaged_bytes_are_an_error_not_a_panic() {
        let mut a = Arrays::new();
        a.push_values("w".into(), vec![4], vec![1.0f32; 4]).unwrap();
        let bytes = encode(&a.into_vec()).unwrap();
        for cut in [0, 4, 8, bytes.len() - 1] {
            let err = decode(&bytes[..cut]).unwrap_err();
            assert!(err.to_string().contains("safetensors"), "{err}");
        }
    }
}
