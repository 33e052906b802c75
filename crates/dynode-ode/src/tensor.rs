//! [`OdeState`] for autodiff tensors ([`dynode_autodiff::Var`]), behind the `autodiff`
//! feature (off by default): solve on a tape and backpropagate through every stage.
//!
//! A state is a `[rows, cols]` tensor, typically a batch of states `[batch, state_dim]`. Every
//! linear combination of a stage, a step or a dense output is **one** `lin_comb` node; step
//! sizes and tableau entries enter only as its `f64` coefficients (converted to the tape's
//! scalar), so they are constants of the graph. The adaptive controller's error norm reads
//! values (an RMS over the whole batch: one step size for all rows) and records nothing.
//!
//! ```
//! use dynode_autodiff::{Tape, Var};
//! use dynode_ode::{solve_fixed, OdeError, RK4};
//!
//! // dy/dt = -k y for a batch of two states, with a trainable rate k. Name the tape's lifetime
//! // (here `'t`) in the closure's argument types: the field maps `Var<'t>` to `Var<'t>`.
//! fn solve<'t>(tape: &'t Tape<f64>, k: Var<'t, f64>) -> Result<Var<'t, f64>, OdeError> {
//!     let field = |_t: f64, y: &Var<'t, f64>, k: &Var<'t, f64>| -(*y * *k);
//!     let y0 = tape.constant(&[1.0, 2.0], 2, 1);
//!     Ok(solve_fixed(&field, &RK4, 0.0, 1.0, &y0, &k, 10)?.y1)
//! }
//! let tape = Tape::<f64>::new();
//! let k = tape.param("k", vec![0.5], 1, 1);
//! let y1 = solve(&tape, tape.var(k))?;
//! tape.backward(y1.sum()).unwrap();
//! // d/dk Σ y_i(1) = -(1 + 2) e^{-k}.
//! let want = -3.0 * (-0.5f64).exp();
//! assert!((tape.grad(k)[0] - want).abs() < 1e-6);
//! # Ok::<(), OdeError>(())
//! ```

use dynode_autodiff::{Scalar, Var};

use crate::OdeState;
use crate::state::err_scale;
use crate::tableau::MAX_STAGES;

impl<'t, T: Scalar> OdeState for Var<'t, T> {
    fn lin_comb(&self, coeffs: &[f64], terms: &[Self]) -> Self {
        let n = coeffs.len().min(terms.len());
        let mut buf = [(T::ZERO, *self); MAX_STAGES];
        let mut heap = Vec::new();
        let list: &mut [(T, Var<'t, T>)] = if n <= MAX_STAGES {
            &mut buf[..]
        } else {
            heap.resize(n, (T::ZERO, *self));
            &mut heap[..]
        };
        let mut m = 0;
        for (&c, v) in coeffs.iter().zip(terms) {
            if c != 0.0 {
                list[m] = (T::from_f64(c), *v);
                m += 1;
            }
        }
        self.tape().lin_comb(*self, &list[..m])
    }

    fn error_norm(&self, y1: &Self, coeffs: &[f64], terms: &[Self], rtol: f64, atol: f64) -> f64 {
        let y0v = self.value();
        let y1v = y1.value();
        let tv: Vec<_> = coeffs
            .iter()
            .zip(terms)
            .filter(|(c, _)| **c != 0.0)
            .map(|(&c, t)| (c, t.value()))
            .collect();
        let n = y0v.len();
        if n == 0 {
            return 0.0;
        }
        let mut sum = 0.0;
        for j in 0..n {
            let e: f64 = tv.iter().map(|(c, t)| c * t[j].to_f64()).sum();
            let r = e / err_scale(y0v[j].to_f64(), y1v[j].to_f64(), rtol, atol);
            sum += r * r;
        }
        (sum / n as f64).sqrt()
    }

    fn is_finite(&self) -> bool {
        self.value().iter().all(|x| x.is_finite())
    }

    fn shape(&self) -> (usize, usize) {
        Var::shape(self)
    }
}
