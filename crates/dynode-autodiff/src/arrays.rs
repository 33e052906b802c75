//! Named arrays: how a checkpoint hands its bulk numbers (parameters, optimiser moments, replay
//! data) to a file format, without the libraries doing IO.
//!
//! A checkpoint type moves its large vectors into an [`Arrays`] (`take_arrays`), leaving small
//! metadata that serialises with serde, and takes them back (`put_arrays`) with every name,
//! element type and shape checked. File formats write them (safetensors with this crate's
//! `safetensors` feature, npz in the experiments crate); the values are moved, never converted,
//! so a round trip is bit for bit.

use crate::error::{AutodiffError, Result};

/// The values of one array, flat and row-major, in one of the element types checkpoints use.
#[derive(Clone, Debug, PartialEq)]
pub enum ArrayData {
    /// 32-bit floats (network parameters, optimiser moments).
    F32(Vec<f32>),
    /// 64-bit floats (observations, actions, rewards).
    F64(Vec<f64>),
    /// Unsigned 64-bit integers (episode ids, step indices).
    U64(Vec<u64>),
    /// Booleans (termination flags).
    Bool(Vec<bool>),
}

impl ArrayData {
    /// The element type's name: `"f32"`, `"f64"`, `"u64"` or `"bool"`.
    pub fn dtype(&self) -> &'static str {
        match self {
            ArrayData::F32(_) => f32::DTYPE,
            ArrayData::F64(_) => f64::DTYPE,
            ArrayData::U64(_) => u64::DTYPE,
            ArrayData::Bool(_) => bool::DTYPE,
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            ArrayData::F32(v) => v.len(),
            ArrayData::F64(v) => v.len(),
            ArrayData::U64(v) => v.len(),
            ArrayData::Bool(v) => v.len(),
        }
    }

    /// True without elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes per element: 4, 8, 8 or 1.
    pub fn width(&self) -> usize {
        match self {
            ArrayData::F32(_) => 4,
            ArrayData::F64(_) | ArrayData::U64(_) => 8,
            ArrayData::Bool(_) => 1,
        }
    }

    /// The values as little-endian bytes, exactly as file formats (safetensors, `.npy`) store
    /// them; `bool` as one byte 0 or 1.
    pub fn to_le_bytes(&self) -> Vec<u8> {
        match self {
            ArrayData::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ArrayData::F64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ArrayData::U64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            ArrayData::Bool(v) => v.iter().map(|&b| u8::from(b)).collect(),
        }
    }

    /// Values of `dtype` (a [`dtype`](Self::dtype) name) from little-endian bytes: the inverse
    /// of [`to_le_bytes`](Self::to_le_bytes), bit for bit. Errors on an unknown type, a length
    /// that is not a whole number of values, or a `bool` byte other than 0 and 1.
    pub fn from_le_bytes(dtype: &str, bytes: &[u8]) -> Result<ArrayData> {
        fn chunks<const N: usize, T>(bytes: &[u8], f: fn([u8; N]) -> T) -> Result<Vec<T>> {
            if !bytes.len().is_multiple_of(N) {
                return Err(AutodiffError::ArrayFile(format!(
                    "{} bytes are not a whole number of {N}-byte values",
                    bytes.len()
                )));
            }
            Ok(bytes
                .chunks_exact(N)
                .map(|c| f(c.try_into().expect("chunks_exact gives N bytes")))
                .collect())
        }
        Ok(match dtype {
            "f32" => ArrayData::F32(chunks(bytes, f32::from_le_bytes)?),
            "f64" => ArrayData::F64(chunks(bytes, f64::from_le_bytes)?),
            "u64" => ArrayData::U64(chunks(bytes, u64::from_le_bytes)?),
            "bool" => ArrayData::Bool(
                bytes
                    .iter()
                    .map(|&b| match b {
                        0 => Ok(false),
                        1 => Ok(true),
                        _ => Err(AutodiffError::ArrayFile(format!("{b} is not a bool"))),
                    })
                    .collect::<Result<_>>()?,
            ),
            other => {
                return Err(AutodiffError::ArrayFile(format!(
                    "element type {other} is not one of f32, f64, u64, bool"
                )));
            }
        })
    }
}

/// An element type of [`ArrayData`]: `f32`, `f64`, `u64`, `bool`.
pub trait Element: Sized {
    /// Its [`ArrayData::dtype`] name.
    const DTYPE: &'static str;
    /// Wraps values.
    fn wrap(values: Vec<Self>) -> ArrayData;
    /// The values, if `data` holds this type (else `data` back).
    fn unwrap(data: ArrayData) -> std::result::Result<Vec<Self>, ArrayData>;
}

macro_rules! element {
    ($t:ty, $name:literal, $variant:ident) => {
        impl Element for $t {
            const DTYPE: &'static str = $name;
            fn wrap(values: Vec<Self>) -> ArrayData {
                ArrayData::$variant(values)
            }
            fn unwrap(data: ArrayData) -> std::result::Result<Vec<Self>, ArrayData> {
                match data {
                    ArrayData::$variant(v) => Ok(v),
                    other => Err(other),
                }
            }
        }
    };
}
element!(f32, "f32", F32);
element!(f64, "f64", F64);
element!(u64, "u64", U64);
element!(bool, "bool", Bool);

/// One array: a name, a shape (row-major) and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedArray {
    /// Its name, unique in its [`Arrays`] (e.g. `sac.params.actor.0.weight`).
    pub name: String,
    /// Its shape; the product of the dimensions is the number of values.
    pub shape: Vec<usize>,
    /// The values.
    pub data: ArrayData,
}

/// Arrays with unique names, in the order they were added.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Arrays {
    items: Vec<NamedArray>,
}

fn bad(why: String) -> AutodiffError {
    AutodiffError::Checkpoint(why)
}

impl Arrays {
    /// No arrays.
    pub fn new() -> Self {
        Arrays::default()
    }

    /// Adds an array; an error for a name already present or values that do not fill `shape`.
    pub fn push(&mut self, name: String, shape: Vec<usize>, data: ArrayData) -> Result<()> {
        if shape.iter().product::<usize>() != data.len() {
            return Err(bad(format!(
                "array `{name}` has {} values for shape {shape:?}",
                data.len()
            )));
        }
        if self.contains(&name) {
            return Err(bad(format!("two arrays are named `{name}`")));
        }
        self.items.push(NamedArray { name, shape, data });
        Ok(())
    }

    /// Adds `values` as an array of `shape`.
    pub fn push_values<T: Element>(
        &mut self,
        name: String,
        shape: Vec<usize>,
        values: Vec<T>,
    ) -> Result<()> {
        self.push(name, shape, T::wrap(values))
    }

    /// Arrays from a list (checked as by [`Arrays::push`]).
    pub fn from_vec(items: Vec<NamedArray>) -> Result<Self> {
        let mut a = Arrays::new();
        for i in items {
            a.push(i.name, i.shape, i.data)?;
        }
        Ok(a)
    }

    /// The arrays, in the order they were added.
    pub fn into_vec(self) -> Vec<NamedArray> {
        self.items
    }

    /// The arrays, in the order they were added.
    pub fn iter(&self) -> std::slice::Iter<'_, NamedArray> {
        self.items.iter()
    }

    /// Number of arrays.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True without arrays.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Whether an array is named `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.items.iter().any(|a| a.name == name)
    }

    /// Removes and returns the array `name`'s values, checked to be of type `T` and of `shape`.
    pub fn take<T: Element>(&mut self, name: &str, shape: &[usize]) -> Result<Vec<T>> {
        let (got, values) = self.take_any::<T>(name)?;
        if got != shape {
            return Err(bad(format!(
                "array `{name}` has shape {got:?}, expected {shape:?}"
            )));
        }
        Ok(values)
    }

    /// Removes and returns the array `name`'s shape and values, checked to be of type `T`.
    pub fn take_any<T: Element>(&mut self, name: &str) -> Result<(Vec<usize>, Vec<T>)> {
        let Some(i) = self.items.iter().position(|a| a.name == name) else {
            return Err(bad(format!("array `{name}` is missing")));
        };
        let a = self.items.remove(i);
        match T::unwrap(a.data) {
            Ok(v) => Ok((a.shape, v)),
            Err(d) => Err(bad(format!(
                "array `{name}` holds {}, expected {}",
                d.dtype(),
                T::DTYPE
            ))),
        }
    }

    /// Adds vectors as 1-D arrays `{prefix}.0`, `{prefix}.1`, ...
    pub fn push_seq<T: Element>(&mut self, prefix: &str, seq: Vec<Vec<T>>) -> Result<()> {
        for (i, v) in seq.into_iter().enumerate() {
            let n = v.len();
            self.push_values(format!("{prefix}.{i}"), vec![n], v)?;
        }
        Ok(())
    }

    /// Removes the 1-D arrays `{prefix}.0`, `{prefix}.1`, ... (up to the first missing index).
    pub fn take_seq<T: Element>(&mut self, prefix: &str) -> Result<Vec<Vec<T>>> {
        let mut out = Vec::new();
        while self.contains(&format!("{prefix}.{}", out.len())) {
            let name = format!("{prefix}.{}", out.len());
            let (shape, v) = self.take_any::<T>(&name)?;
            if shape.len() != 1 {
                return Err(bad(format!(
                    "array `{name}` has shape {shape:?}, expected one dimension"
                )));
            }
            out.push(v);
        }
        Ok(out)
    }

    /// Checks that every array was taken: a leftover is an error naming it.
    pub fn finish(self) -> Result<()> {
        match self.items.first() {
            None => Ok(()),
            Some(a) => Err(bad(format!(
                "unexpected array `{}` ({} arrays left over)",
                a.name,
                self.items.len()
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_come_back_checked() {
        let mut a = Arrays::new();
        a.push_values("x".into(), vec![2, 2], vec![1.0f32, 2.0, 3.0, 4.0])
            .unwrap();
        assert!(a.push_values("x".into(), vec![1], vec![1u64]).is_err());
        assert!(a.push_values("y".into(), vec![3], vec![true]).is_err());
        a.push_seq("m", vec![vec![1.0f64], vec![2.0, 3.0]]).unwrap();
        assert!(a.clone().take::<f64>("x", &[2, 2]).is_err());
        assert!(a.clone().take::<f32>("x", &[4]).is_err());
        assert_eq!(
            a.take::<f32>("x", &[2, 2]).unwrap(),
            vec![1.0, 2.0, 3.0, 4.0]
        );
        let left = a.clone();
        assert!(left.finish().unwrap_err().to_string().contains("`m.0`"));
        assert_eq!(
            a.take_seq::<f64>("m").unwrap(),
            vec![vec![1.0], vec![2.0, 3.0]]
        );
        a.finish().unwrap();
    }
}
