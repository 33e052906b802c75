//! The array files of checkpoints: [`dynode_autodiff::Arrays`] encoded as safetensors (network
//! weights and optimiser moments; [`dynode_autodiff::safetensors`]) or npz (the replay buffer),
//! each named by and recorded with its SHA-256 checksum in the checkpoint's metadata
//! ([`ArrayFile`]).
//!
//! Both formats hold the values' little-endian bytes exactly as in memory, so a round trip is
//! bit for bit, and both are read by other tools: `safetensors.numpy.load_file` (or
//! `torch`/`safetensors` in Rust) and `numpy.load`. Element types: `f32` (`F32`, `<f4`), `f64`
//! (`F64`, `<f8`), `u64` (`U64`, `<u8`), `bool` (`BOOL`, `|b1`). The npz archive is stored
//! uncompressed with a fixed timestamp, so the same arrays always give the same bytes (the file
//! names and checksums of an interrupted and an uninterrupted run agree).

use std::io::{Cursor, Read as _, Write as _};

use anyhow::{Context, Result, bail};
use dynode_autodiff::{ArrayData, NamedArray};
use serde::{Deserialize, Serialize};

/// A file format of an [`ArrayFile`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArrayFormat {
    /// [safetensors](https://huggingface.co/docs/safetensors): an 8-byte header length, a JSON
    /// header (dtype, shape, byte offsets per tensor), the raw data.
    Safetensors,
    /// numpy's `.npz`: a zip archive of one `.npy` file per array (stored, not compressed).
    Npz,
}

impl ArrayFormat {
    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            ArrayFormat::Safetensors => "safetensors",
            ArrayFormat::Npz => "npz",
        }
    }

    /// Encodes `arrays`.
    pub fn encode(self, arrays: &[NamedArray]) -> Result<Vec<u8>> {
        match self {
            ArrayFormat::Safetensors => Ok(dynode_autodiff::safetensors::encode(arrays)?),
            ArrayFormat::Npz => encode_npz(arrays),
        }
    }

    /// Decodes a file written by [`encode`](Self::encode) (or another tool, in these dtypes).
    pub fn decode(self, bytes: &[u8]) -> Result<Vec<NamedArray>> {
        match self {
            ArrayFormat::Safetensors => Ok(dynode_autodiff::safetensors::decode(bytes)?),
            ArrayFormat::Npz => decode_npz(bytes),
        }
    }
}

/// An array file of a checkpoint, as its metadata records it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArrayFile {
    /// The file's name in the run directory: `STEM.<first 16 hex digits of sha256>.EXT`.
    pub file: String,
    /// Its format.
    pub format: ArrayFormat,
    /// Its size in bytes.
    pub bytes: u64,
    /// SHA-256 of its bytes, 64 hex digits.
    pub sha256: String,
}

impl ArrayFile {
    /// The record of `bytes` to be written as a file of `format` named after `stem` and the
    /// checksum.
    pub fn of(stem: &str, format: ArrayFormat, bytes: &[u8]) -> ArrayFile {
        let sha256 = sha256_hex(bytes);
        ArrayFile {
            file: format!("{stem}.{}.{}", &sha256[..16], format.extension()),
            format,
            bytes: bytes.len() as u64,
            sha256,
        }
    }

    /// Whether `name` has the form of an array file's name of `stem` (`STEM.<16 hex>.EXT`).
    pub fn is_name_of(stem: &str, name: &str) -> bool {
        let Some(rest) = name.strip_prefix(stem).and_then(|r| r.strip_prefix('.')) else {
            return false;
        };
        [ArrayFormat::Safetensors, ArrayFormat::Npz]
            .iter()
            .any(|f| {
                rest.strip_suffix(f.extension())
                    .and_then(|h| h.strip_suffix('.'))
                    .is_some_and(|h| h.len() == 16 && h.bytes().all(|b| b.is_ascii_hexdigit()))
            })
    }
}

pub use dynode_dynamics::export::sha256_hex;

fn encode_npz(arrays: &[NamedArray]) -> Result<Vec<u8>> {
    use zip::write::SimpleFileOptions;
    let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
    for a in arrays {
        let options = SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .last_modified_time(zip::DateTime::default())
            .unix_permissions(0o644)
            .large_file(a.data.len() * 8 >= u32::MAX as usize);
        zip.start_file(format!("{}.npy", a.name), options)
            .context("encoding npz")?;
        let shape: Vec<u64> = a.shape.iter().map(|&d| d as u64).collect();
        let written = match &a.data {
            ArrayData::F32(v) => write_npy(&mut zip, &shape, v),
            ArrayData::F64(v) => write_npy(&mut zip, &shape, v),
            ArrayData::U64(v) => write_npy(&mut zip, &shape, v),
            ArrayData::Bool(v) => write_npy(&mut zip, &shape, v),
        };
        written.with_context(|| format!("encoding array `{}` as .npy", a.name))?;
    }
    Ok(zip.finish().context("encoding npz")?.into_inner())
}

/// Writes `values` of `shape` as one `.npy` file through `w`.
pub fn write_npy<T, W>(w: &mut W, shape: &[u64], values: &[T]) -> std::io::Result<()>
where
    T: npyz::AutoSerialize + Copy,
    W: std::io::Write,
{
    use npyz::WriterBuilder as _;
    let mut out = std::io::BufWriter::with_capacity(1 << 20, w);
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(&mut out)
        .begin_nd()?;
    writer.extend(values.iter().copied())?;
    writer.finish()?;
    out.flush()
}

/// The `.npy` files of an npz archive: `(array name, npy bytes)` in archive order.
pub fn npz_entries(bytes: &[u8]) -> Result<Vec<(String, Vec<u8>)>> {
    let mut zip = zip::ZipArchive::new(Cursor::new(bytes)).context("not an npz (zip) file")?;
    let mut out = Vec::new();
    for i in 0..zip.len() {
        let mut file = zip.by_index(i).context("reading the npz archive")?;
        let file_name = file.name().context("reading the npz archive")?.into_owned();
        let Some(name) = npyz::npz::array_name_from_file_name(&file_name).map(str::to_string)
        else {
            continue;
        };
        let mut npy = Vec::with_capacity(file.size() as usize);
        file.read_to_end(&mut npy)
            .with_context(|| format!("reading array `{name}`"))?;
        out.push((name, npy));
    }
    Ok(out)
}

fn decode_npz(bytes: &[u8]) -> Result<Vec<NamedArray>> {
    let mut out = Vec::new();
    for (name, npy) in npz_entries(bytes)? {
        let arr = npyz::NpyFile::new(&npy[..]).with_context(|| format!("array `{name}`"))?;
        if arr.order() != npyz::Order::C {
            bail!("array `{name}` is in Fortran order, not C (row-major)");
        }
        let shape = arr.shape().iter().map(|&d| d as usize).collect();
        let descr = arr.dtype().descr();
        let data = match descr.as_str() {
            "'<f4'" => ArrayData::F32(arr.into_vec()?),
            "'<f8'" => ArrayData::F64(arr.into_vec()?),
            "'<u8'" => ArrayData::U64(arr.into_vec()?),
            "'|b1'" => ArrayData::Bool(arr.into_vec()?),
            other => bail!("array `{name}` has dtype {other}, not one of <f4, <f8, <u8, |b1"),
        };
        out.push(NamedArray { name, shape, data });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<NamedArray> {
        let a = |name: &str, shape: Vec<usize>, data| NamedArray {
            name: name.into(),
            shape,
            data,
        };
        vec![
            a(
                "w",
                vec![2, 2],
                ArrayData::F32(vec![1.5, -0.0, f32::MIN_POSITIVE, f32::from_bits(1)]),
            ),
            a("x", vec![3], ArrayData::F64(vec![0.1, f64::MAX, -1e-300])),
            a("id", vec![2], ArrayData::U64(vec![0, u64::MAX])),
            a("done", vec![2], ArrayData::Bool(vec![true, false])),
            a("empty", vec![0, 4], ArrayData::F64(vec![])),
        ]
    }

    fn sorted(mut v: Vec<NamedArray>) -> Vec<NamedArray> {
        v.sort_by(|a, b| a.name.cmp(&b.name));
        v
    }

    #[test]
    fn both_formats_round_trip_bit_for_bit_and_deterministically() {
        for f in [ArrayFormat::Safetensors, ArrayFormat::Npz] {
            let bytes = f.encode(&sample()).unwrap();
            assert_eq!(bytes, f.encode(&sample()).unwrap(), "{f:?}");
            let back = f.decode(&bytes).unwrap();
            // Bit patterns, not float equality (-0.0, subnormals).
            let bits = |v: &[NamedArray]| format!("{:?}", sorted(v.to_vec()));
            assert_eq!(bits(&back), bits(&sample()), "{f:?}");
        }
    }

    #[test]
    fn headers_are_the_standard_ones() {
        let st = ArrayFormat::Safetensors.encode(&sample()).unwrap();
        let n = u64::from_le_bytes(st[..8].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&st[8..8 + n]).unwrap();
        assert_eq!(header["w"]["dtype"], "F32");
        assert_eq!(header["w"]["shape"], serde_json::json!([2, 2]));
        assert_eq!(header["done"]["dtype"], "BOOL");
        assert_eq!(header["__metadata__"]["format"], "dynode-checkpoint");
        let npz = ArrayFormat::Npz.encode(&sample()).unwrap();
        assert_eq!(&npz[..4], b"PK\x03\x04");
        let mut zip = zip::ZipArchive::new(Cursor::new(&npz[..])).unwrap();
        let mut npy = Vec::new();
        zip.by_name("x.npy").unwrap().read_to_end(&mut npy).unwrap();
        assert_eq!(&npy[..6], b"\x93NUMPY");
        let header = String::from_utf8_lossy(&npy[10..]);
        assert!(header.contains("'descr': '<f8'"), "{header}");
        assert!(header.contains("'fortran_order': False"), "{header}");
        assert!(header.contains("'shape': (3,"), "{header}");
    }

    #[test]
    fn damaged_files_are_errors() {
        for f in [ArrayFormat::Safetensors, ArrayFormat::Npz] {
            let bytes = f.encode(&sample()).unwrap();
            assert!(f.decode(&bytes[..bytes.len() / 2]).is_err(), "{f:?}");
            assert!(f.decode(b"").is_err(), "{f:?}");
        }
        assert!(ArrayFile::is_name_of(
            "replay",
            "replay.0123456789abcdef.npz"
        ));
        assert!(!ArrayFile::is_name_of("replay", "replay.0123.npz"));
        assert!(!ArrayFile::is_name_of(
            "replay",
            "checkpoint.0123456789abcdef.npz"
        ));
    }
}
