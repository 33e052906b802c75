//! Weight initialisers: PyTorch's default for `nn.Linear`, orthogonal, Xavier (Glorot) uniform.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal, Uniform};
use serde::{Deserialize, Serialize};

use crate::error::{AutodiffError, Result};
use crate::scalar::Scalar;

/// How a layer's weight `[in, out]` and bias `[1, out]` are initialised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// PyTorch's `nn.Linear` default: weight and bias `U(-1/sqrt(in), 1/sqrt(in))`.
    TorchDefault,
    /// Orthogonal weight (rows or columns orthonormal, times `gain`), zero bias: the DyNODE
    /// reference code's choice.
    Orthogonal {
        /// Scale of the orthogonal matrix.
        gain: f64,
    },
    /// Xavier / Glorot uniform weight `U(-a, a)`, `a = gain sqrt(6 / (in + out))`, zero bias.
    XavierUniform {
        /// Scale.
        gain: f64,
    },
}

impl Init {
    /// Checks the gain is finite and positive.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Init::Orthogonal { gain } | Init::XavierUniform { gain }
                if !(gain.is_finite() && gain > 0.0) =>
            {
                Err(AutodiffError::InvalidArgument {
                    op: "Init",
                    why: format!("gain must be finite and > 0, got {gain}"),
                })
            }
            _ => Ok(()),
        }
    }

    /// A weight `[inputs, outputs]`, row-major.
    pub fn weight<T: Scalar>(&self, inputs: usize, outputs: usize, rng: &mut impl Rng) -> Vec<T> {
        let w: Vec<f64> = match *self {
            Init::TorchDefault => {
                let bound = 1.0 / (inputs as f64).sqrt();
                uniform(inputs * outputs, bound, rng)
            }
            Init::XavierUniform { gain } => {
                let bound = gain * (6.0 / (inputs + outputs) as f64).sqrt();
                uniform(inputs * outputs, bound, rng)
            }
            Init::Orthogonal { gain } => orthogonal(inputs, outputs, gain, rng),
        };
        w.into_iter().map(T::from_f64).collect()
    }

    /// A bias `[1, outputs]` for a layer with `inputs` inputs.
    pub fn bias<T: Scalar>(&self, inputs: usize, outputs: usize, rng: &mut impl Rng) -> Vec<T> {
        match *self {
            Init::TorchDefault => uniform(outputs, 1.0 / (inputs as f64).sqrt(), rng)
                .into_iter()
                .map(T::from_f64)
                .collect(),
            Init::Orthogonal { .. } | Init::XavierUniform { .. } => vec![T::ZERO; outputs],
        }
    }
}

fn uniform(n: usize, bound: f64, rng: &mut impl Rng) -> Vec<f64> {
    let dist = Uniform::new_inclusive(-bound, bound).expect("bound is finite and >= 0");
    (0..n).map(|_| dist.sample(rng)).collect()
}

/// An `[inputs, outputs]` matrix whose shorter side is orthonormal, times `gain`: the transpose
/// of PyTorch's `orthogonal_` on an `[outputs, inputs]` weight (same distribution).
fn orthogonal(inputs: usize, outputs: usize, gain: f64, rng: &mut impl Rng) -> Vec<f64> {
    // Orthonormalise the columns of a tall Gaussian matrix [tall, short].
    let (tall, short) = (inputs.max(outputs), inputs.min(outputs));
    let mut cols: Vec<Vec<f64>> = (0..short)
        .map(|_| (0..tall).map(|_| StandardNormal.sample(rng)).collect())
        .collect();
    for j in 0..short {
        // Modified Gram-Schmidt, twice for numerical orthogonality ("twice is enough").
        for _ in 0..2 {
            for i in 0..j {
                let (done, rest) = cols.split_at_mut(j);
                let d: f64 = done[i].iter().zip(&rest[0]).map(|(a, b)| a * b).sum();
                for (x, q) in rest[0].iter_mut().zip(&done[i]) {
                    *x -= d * q;
                }
            }
        }
        let norm = cols[j].iter().map(|x| x * x).sum::<f64>().sqrt();
        cols[j].iter_mut().for_each(|x| *x /= norm);
    }
    // cols[j][i] is element (i, j) of the tall matrix Q.
    let mut out = vec![0.0; inputs * outputs];
    for i in 0..inputs {
        for o in 0..outputs {
            out[i * outputs + o] = gain
                * if inputs >= outputs {
                    cols[o][i]
                } else {
                    cols[i][o]
                };
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn gram(w: &[f64], rows: usize, cols: usize, of_cols: bool) -> Vec<f64> {
        let n = if of_cols { cols } else { rows };
        let mut g = vec![0.0; n * n];
        for a in 0..n {
            for b in 0..n {
                g[a * n + b] = if of_cols {
                    (0..rows).map(|i| w[i * cols + a] * w[i * cols + b]).sum()
                } else {
                    (0..cols).map(|j| w[a * cols + j] * w[b * cols + j]).sum()
                };
            }
        }
        g
    }

    #[test]
    fn orthogonal_has_orthonormal_short_side() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for (i, o) in [(6, 200), (200, 200), (200, 5)] {
            let w: Vec<f64> = Init::Orthogonal { gain: 1.0 }.weight(i, o, &mut rng);
            let g = gram(&w, i, o, i >= o);
            let n = i.min(o);
            for a in 0..n {
                for b in 0..n {
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!(
                        (g[a * n + b] - want).abs() < 1e-12,
                        "({i},{o}) gram[{a},{b}]"
                    );
                }
            }
        }
    }

    #[test]
    fn torch_default_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let w: Vec<f64> = Init::TorchDefault.weight(100, 50, &mut rng);
        assert!(w.iter().all(|x| x.abs() <= 0.1));
        assert!(w.iter().any(|x| x.abs() > 0.09), "uses the whole range");
        let b: Vec<f64> = Init::TorchDefault.bias(100, 50, &mut rng);
        assert_eq!(b.len(), 50);
        assert!(b.iter().all(|x| x.abs() <= 0.1));
    }

    #[test]
    fn xavier_bounds_and_zero_bias() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let init = Init::XavierUniform { gain: 1.0 };
        let w: Vec<f32> = init.weight(10, 20, &mut rng);
        let a = (6.0f32 / 30.0).sqrt();
        assert!(w.iter().all(|x| x.abs() <= a));
        assert!(init.bias::<f32>(10, 20, &mut rng).iter().all(|&x| x == 0.0));
        assert!(Init::Orthogonal { gain: -1.0 }.validate().is_err());
    }
}
