//! The state trait [`OdeState`]: the only thing the solvers need of a state type, implemented
//! here for `f64`, `Vec<f64>` and `[f64; N]` (and, behind the `autodiff` feature, for tensors).

/// What an explicit Runge-Kutta solver needs of a state: one fused linear combination, an error
/// norm computed from values, a finiteness check and a shape.
///
/// Every stage input, every new state and every dense-output value is `base + Σ cᵢ kᵢ` with
/// `f64` coefficients (step size times tableau entries). Implementations do this as **one**
/// operation: for autodiff tensors it is one tape node, so a stage costs one node and one
/// backward pass over it rather than a chain of additions.
///
/// Implementations may skip terms whose coefficient is exactly zero (Dormand-Prince has several).
///
/// ```
/// use dynode_ode::OdeState;
/// let y = vec![1.0, 2.0];
/// let k = [vec![1.0, 0.0], vec![0.0, 1.0]];
/// assert_eq!(y.lin_comb(&[0.5, -1.0], &k), vec![1.5, 1.0]);
/// ```
pub trait OdeState: Clone {
    /// `self + Σ coeffs[i] * terms[i]`. `coeffs` and `terms` have the same length and every term
    /// has the shape of `self`.
    fn lin_comb(&self, coeffs: &[f64], terms: &[Self]) -> Self;

    /// As [`lin_comb`](Self::lin_comb), written into `out`, reusing its storage where the type
    /// has any (the no-allocation path for owned vectors). `out` may hold anything on entry.
    fn lin_comb_into(&self, coeffs: &[f64], terms: &[Self], out: &mut Self) {
        *out = self.lin_comb(coeffs, terms);
    }

    /// Weighted RMS norm of the error `e = Σ coeffs[i] * terms[i]`, computed from values only
    /// (never part of a gradient graph):
    /// `sqrt(mean_j (e_j / (atol + rtol * max(|self_j|, |y1_j|)))²)`, where `self` is the state
    /// at the start of the step and `y1` at its end. A value `<= 1` means "within tolerance".
    /// Returns NaN or infinity when the inputs are not finite.
    fn error_norm(&self, y1: &Self, coeffs: &[f64], terms: &[Self], rtol: f64, atol: f64) -> f64;

    /// True when every component is finite.
    fn is_finite(&self) -> bool;

    /// Shape `(rows, cols)`; flat vectors report `(1, len)`. Used to check that a vector field
    /// returns a value of the state's shape.
    fn shape(&self) -> (usize, usize);
}

/// Scale of the component error: `atol + rtol * max(|a|, |b|)`.
#[inline]
pub(crate) fn err_scale(a: f64, b: f64, rtol: f64, atol: f64) -> f64 {
    atol + rtol * a.abs().max(b.abs())
}

/// Shared kernel: `out = base + Σ c_i t_i` on slices (out and base of equal length).
#[inline]
fn lin_comb_slices<'a>(
    base: &[f64],
    coeffs: &[f64],
    terms: impl Iterator<Item = &'a [f64]>,
    out: &mut [f64],
) {
    out.copy_from_slice(base);
    for (&c, t) in coeffs.iter().zip(terms) {
        if c != 0.0 {
            for (o, &x) in out.iter_mut().zip(t) {
                *o += c * x;
            }
        }
    }
}

/// Shared kernel of [`OdeState::error_norm`] on slices.
#[inline]
fn error_norm_slices<'a>(
    y0: &[f64],
    y1: &[f64],
    coeffs: &[f64],
    terms: impl Iterator<Item = &'a [f64]> + Clone,
    rtol: f64,
    atol: f64,
) -> f64 {
    let n = y0.len();
    if n == 0 {
        return 0.0;
    }
    let mut sum = 0.0;
    for j in 0..n {
        let mut e = 0.0;
        for (&c, t) in coeffs.iter().zip(terms.clone()) {
            if c != 0.0 {
                e += c * t[j];
            }
        }
        let r = e / err_scale(y0[j], y1[j], rtol, atol);
        sum += r * r;
    }
    (sum / n as f64).sqrt()
}

impl OdeState for f64 {
    fn lin_comb(&self, coeffs: &[f64], terms: &[Self]) -> Self {
        let mut out = *self;
        for (&c, &t) in coeffs.iter().zip(terms) {
            if c != 0.0 {
                out += c * t;
            }
        }
        out
    }

    fn error_norm(&self, y1: &Self, coeffs: &[f64], terms: &[Self], rtol: f64, atol: f64) -> f64 {
        let e = 0.0.lin_comb(coeffs, terms);
        (e / err_scale(*self, *y1, rtol, atol)).abs()
    }

    fn is_finite(&self) -> bool {
        f64::is_finite(*self)
    }

    fn shape(&self) -> (usize, usize) {
        (1, 1)
    }
}

impl OdeState for Vec<f64> {
    fn lin_comb(&self, coeffs: &[f64], terms: &[Self]) -> Self {
        let mut out = vec![0.0; self.len()];
        lin_comb_slices(self, coeffs, terms.iter().map(Vec::as_slice), &mut out);
        out
    }

    fn lin_comb_into(&self, coeffs: &[f64], terms: &[Self], out: &mut Self) {
        // `resize` keeps the allocation once it has the right capacity.
        out.resize(self.len(), 0.0);
        lin_comb_slices(self, coeffs, terms.iter().map(Vec::as_slice), out);
    }

    fn error_norm(&self, y1: &Self, coeffs: &[f64], terms: &[Self], rtol: f64, atol: f64) -> f64 {
        error_norm_slices(
            self,
            y1,
            coeffs,
            terms.iter().map(Vec::as_slice),
            rtol,
            atol,
        )
    }

    fn is_finite(&self) -> bool {
        self.iter().all(|x| x.is_finite())
    }

    fn shape(&self) -> (usize, usize) {
        (1, self.len())
    }
}

impl<const N: usize> OdeState for [f64; N] {
    fn lin_comb(&self, coeffs: &[f64], terms: &[Self]) -> Self {
        let mut out = [0.0; N];
        lin_comb_slices(self, coeffs, terms.iter().map(|t| t.as_slice()), &mut out);
        out
    }

    fn lin_comb_into(&self, coeffs: &[f64], terms: &[Self], out: &mut Self) {
        lin_comb_slices(self, coeffs, terms.iter().map(|t| t.as_slice()), out);
    }

    fn error_norm(&self, y1: &Self, coeffs: &[f64], terms: &[Self], rtol: f64, atol: f64) -> f64 {
        error_norm_slices(
            self,
            y1,
            coeffs,
            terms.iter().map(|t| t.as_slice()),
            rtol,
            atol,
        )
    }

    fn is_finite(&self) -> bool {
        self.iter().all(|x| x.is_finite())
    }

    fn shape(&self) -> (usize, usize) {
        (1, N)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lin_comb_matches_for_all_f64_types() {
        let k = [vec![1.0, -2.0, 3.0], vec![0.5, 0.25, -1.0]];
        let y = vec![1.0, 1.0, 1.0];
        let expected = vec![1.0 + 2.0 * 1.0 - 0.5, 1.0 - 4.0 - 0.25, 1.0 + 6.0 + 1.0];
        assert_eq!(y.lin_comb(&[2.0, -1.0], &k), expected);
        let mut out = vec![9.0; 7];
        y.lin_comb_into(&[2.0, -1.0], &k, &mut out);
        assert_eq!(out, expected);
        let ka = [[1.0, -2.0, 3.0], [0.5, 0.25, -1.0]];
        assert_eq!([1.0; 3].lin_comb(&[2.0, -1.0], &ka).to_vec(), expected);
        assert_eq!(1.0.lin_comb(&[2.0, -1.0], &[1.0, 0.5]), 2.5);
    }

    #[test]
    fn error_norm_is_weighted_rms() {
        let y0 = vec![1.0, -3.0];
        let y1 = vec![2.0, 0.0];
        // e = [0.1, 0.3]; scales = 0.1 + 0.1 * [2, 3] = [0.3, 0.4].
        let n = y0.error_norm(&y1, &[1.0], &[vec![0.1, 0.3]], 0.1, 0.1);
        let expected = (((0.1f64 / 0.3).powi(2) + (0.3f64 / 0.4).powi(2)) / 2.0).sqrt();
        assert!((n - expected).abs() < 1e-15);
        assert!(!vec![1.0, f64::NAN].is_finite());
        assert!(
            y0.error_norm(&y1, &[1.0], &[vec![f64::NAN, 0.0]], 0.1, 0.1)
                .is_nan()
        );
    }
}
