//! [`Var`], a tensor on a tape: the handle, what it reads (shape, values, gradient), and the
//! ops on it, each of which records one node (an [`Op`]) and computes its value.
//!
//! Ops that can fail on shapes come in pairs: `try_x` returns a `Result`, `x` panics with the
//! same message (naming the op and both shapes) at the caller's location.

use std::cell::Ref;
use std::ops::{Add, Div, Mul, Neg, Sub};

use crate::error::{AutodiffError, Result};
use crate::kernels;
use crate::nn::Activation;
use crate::op::{Binary, NodeId, Op, Over, Unary};
use crate::scalar::Scalar;
use crate::tape::{Tape, Values};

/// A tensor on a [`Tape`]: a cheap, copyable handle to a node holding a 2-D row-major matrix
/// `[rows, cols]` (batch × features by convention).
///
/// Ops on `Var`s record new nodes: the std operators `+ - * /` (elementwise, broadcasting a
/// `[1, c]` row, an `[r, 1]` column or a `[1, 1]` scalar), `-x`, scalar operands, and the
/// methods in this type. A `Var` from before a [`Tape::reset`] or from inside a finished
/// [`Tape::no_grad`] scope is stale: using it panics.
#[derive(Clone, Copy)]
pub struct Var<'t, T: Scalar = f32> {
    pub(crate) tape: &'t Tape<T>,
    pub(crate) id: NodeId,
    pub(crate) stamp: u32,
}

impl<T: Scalar> std::fmt::Debug for Var<'_, T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let inner = self.tape.inner.borrow();
        match inner.stamps.get(self.id) {
            Some(&g) if g == self.stamp => write!(
                f,
                "Var(node {}, {}, shape {:?})",
                self.id,
                inner.ops[self.id].name(),
                inner.shapes[self.id]
            ),
            _ => write!(f, "Var(stale node {})", self.id),
        }
    }
}

// ----- Var basics ---------------------------------------------------------------------------

impl<'t, T: Scalar> Var<'t, T> {
    /// The tape this tensor lives on.
    pub fn tape(&self) -> &'t Tape<T> {
        self.tape
    }

    /// `(rows, cols)`.
    #[track_caller]
    pub fn shape(&self) -> (usize, usize) {
        self.tape.check(self);
        self.tape.shape_of(self.id)
    }

    /// Number of rows (the batch size, by convention).
    #[track_caller]
    pub fn rows(&self) -> usize {
        self.shape().0
    }

    /// Number of columns (features).
    #[track_caller]
    pub fn cols(&self) -> usize {
        self.shape().1
    }

    /// Whether backward will propagate through this tensor (it depends on a trainable
    /// parameter and was not computed under `no_grad`).
    #[track_caller]
    pub fn requires_grad(&self) -> bool {
        self.tape.check(self);
        self.tape.requires_grad_of(self.id)
    }

    /// The values, row-major. Drop the returned borrow before recording more ops.
    #[track_caller]
    pub fn value(&self) -> Ref<'t, [T]> {
        self.tape.check(self);
        let id = self.id;
        Ref::map(self.tape.inner.borrow(), move |inner| {
            Values {
                values: &inner.values,
                ops: &inner.ops,
                shapes: &inner.shapes,
                params: &inner.params.values,
            }
            .get(id)
        })
    }

    /// A copy of the values, row-major.
    #[track_caller]
    pub fn to_vec(&self) -> Vec<T> {
        self.value().to_vec()
    }

    /// The single value of a `[1, 1]` tensor.
    ///
    /// # Panics
    /// When the tensor is not `[1, 1]`.
    #[track_caller]
    pub fn item(&self) -> T {
        let shape = self.shape();
        assert!(
            shape == (1, 1),
            "item: tensor has shape {shape:?}, not [1, 1]"
        );
        self.value()[0]
    }

    /// The gradient of the last backward pass with respect to this tensor, if backward
    /// reached it (useful for inspecting e.g. dQ/da). Parameters: use [`Tape::grad`].
    #[track_caller]
    pub fn grad(&self) -> Option<Vec<T>> {
        self.tape.check(self);
        let inner = self.tape.inner.borrow();
        (inner.has_grad[self.id] && !matches!(inner.ops[self.id], Op::Param(_)))
            .then(|| inner.grads[self.id].clone())
    }
}

// ----- ops: each records one node ----------------------------------------------------------

impl<'t, T: Scalar> Var<'t, T> {
    #[track_caller]
    fn same_tape(&self, other: &Var<'t, T>) {
        assert!(
            std::ptr::eq(self.tape, other.tape),
            "an op mixed Vars of two different tapes"
        );
        self.tape.check(self);
        self.tape.check(other);
    }

    // ----- matrix products ----------------------------------------------------------------

    fn matmul_impl(self, rhs: Var<'t, T>, ta: bool, tb: bool, op: &'static str) -> Result<Self> {
        self.same_tape(&rhs);
        let (sa, sb) = (self.tape.shape_of(self.id), self.tape.shape_of(rhs.id));
        let (m, ka) = if ta { (sa.1, sa.0) } else { sa };
        let (kb, n) = if tb { (sb.1, sb.0) } else { sb };
        if ka != kb {
            return Err(AutodiffError::ShapeMismatch {
                op,
                lhs: sa,
                rhs: sb,
                why: format!("inner dimensions {ka} and {kb} differ"),
            });
        }
        let rg = self.requires_grad() || rhs.requires_grad();
        let (a, b) = (self.id, rhs.id);
        let threads = self.tape.matmul_threads();
        Ok(self
            .tape
            .push(Op::MatMul { a, b, ta, tb }, (m, n), rg, |v, out| {
                T::gemm(
                    out,
                    false,
                    (v.get(a), sa, ta),
                    (v.get(b), sb, tb),
                    T::ONE,
                    threads,
                )
            }))
    }

    /// Matrix product `self · rhs`: `[m, k] · [k, n] -> [m, n]`.
    ///
    /// # Panics
    /// When the inner dimensions differ; see [`Var::try_matmul`].
    #[track_caller]
    pub fn matmul(self, rhs: Var<'t, T>) -> Self {
        self.try_matmul(rhs).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Matrix product, or a shape error.
    pub fn try_matmul(self, rhs: Var<'t, T>) -> Result<Self> {
        self.matmul_impl(rhs, false, false, "matmul")
    }

    /// `self · rhsᵀ`: `[m, k] · [n, k]ᵀ -> [m, n]`, without copying the transpose.
    ///
    /// # Panics
    /// When the shapes do not fit; see [`Var::try_matmul_t`].
    #[track_caller]
    pub fn matmul_t(self, rhs: Var<'t, T>) -> Self {
        self.try_matmul_t(rhs).unwrap_or_else(|e| panic!("{e}"))
    }

    /// `self · rhsᵀ`, or a shape error.
    pub fn try_matmul_t(self, rhs: Var<'t, T>) -> Result<Self> {
        self.matmul_impl(rhs, false, true, "matmul_t")
    }

    /// `selfᵀ · rhs`: `[k, m]ᵀ · [k, n] -> [m, n]`, without copying the transpose.
    ///
    /// # Panics
    /// When the shapes do not fit; see [`Var::try_t_matmul`].
    #[track_caller]
    pub fn t_matmul(self, rhs: Var<'t, T>) -> Self {
        self.try_t_matmul(rhs).unwrap_or_else(|e| panic!("{e}"))
    }

    /// `selfᵀ · rhs`, or a shape error.
    pub fn try_t_matmul(self, rhs: Var<'t, T>) -> Result<Self> {
        self.matmul_impl(rhs, true, false, "t_matmul")
    }

    /// A fully connected layer in one node: `self · w + b` with `self: [m, k]`, `w: [k, n]`,
    /// `b: [1, n]` (cheaper than `matmul` then `+`: no intermediate tensor).
    ///
    /// # Panics
    /// When the shapes do not fit; see [`Var::try_linear`].
    #[track_caller]
    pub fn linear(self, w: Var<'t, T>, b: Var<'t, T>) -> Self {
        self.try_linear(w, b).unwrap_or_else(|e| panic!("{e}"))
    }

    /// `self · w + b`, or a shape error.
    pub fn try_linear(self, w: Var<'t, T>, b: Var<'t, T>) -> Result<Self> {
        self.linear_impl(w, b, None)
    }

    /// A fully connected layer and its activation, `act(self · w + b)`: one node (no stored
    /// pre-activation, the bias and activation applied in one pass after the product) when the
    /// activation's derivative follows from its output (relu, tanh, sigmoid, elu); `linear`
    /// then the activation otherwise. The same values and gradients, bit for bit, as
    /// `act.apply(self.linear(w, b))`.
    ///
    /// # Panics
    /// When the shapes do not fit; see [`Var::try_linear_act`].
    #[track_caller]
    pub fn linear_act(self, w: Var<'t, T>, b: Var<'t, T>, act: Activation) -> Self {
        self.try_linear_act(w, b, act)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// `act(self · w + b)`, or a shape error.
    #[track_caller]
    pub fn try_linear_act(self, w: Var<'t, T>, b: Var<'t, T>, act: Activation) -> Result<Self> {
        match act.unary() {
            Some(kind) if kernels::fuses_from_output(kind) => self.linear_impl(w, b, Some(kind)),
            _ => Ok(act.apply(self.try_linear(w, b)?)),
        }
    }

    fn linear_impl(self, w: Var<'t, T>, b: Var<'t, T>, act: Option<Unary>) -> Result<Self> {
        self.same_tape(&w);
        self.same_tape(&b);
        let (sx, sw, sb) = (
            self.tape.shape_of(self.id),
            self.tape.shape_of(w.id),
            self.tape.shape_of(b.id),
        );
        if sx.1 != sw.0 {
            return Err(AutodiffError::ShapeMismatch {
                op: "linear",
                lhs: sx,
                rhs: sw,
                why: format!("input has {} columns, the weight {} rows", sx.1, sw.0),
            });
        }
        if sb != (1, sw.1) {
            return Err(AutodiffError::ShapeMismatch {
                op: "linear",
                lhs: sw,
                rhs: sb,
                why: format!("the bias must be [1, {}]", sw.1),
            });
        }
        let rg = self.requires_grad() || w.requires_grad() || b.requires_grad();
        let (x, wi, bi) = (self.id, w.id, b.id);
        let shape = (sx.0, sw.1);
        let threads = self.tape.matmul_threads();
        let op = match act {
            Some(act) => Op::LinearAct {
                x,
                w: wi,
                b: bi,
                act,
            },
            None => Op::Linear { x, w: wi, b: bi },
        };
        Ok(self.tape.push(op, shape, rg, |v, out| {
            T::gemm(
                out,
                false,
                (v.get(x), sx, false),
                (v.get(wi), sw, false),
                T::ONE,
                threads,
            );
            match act {
                Some(act) => kernels::bias_act_forward(out, v.get(bi), act),
                None => kernels::add_bias(out, v.get(bi)),
            }
        }))
    }

    // ----- elementwise binary ---------------------------------------------------------------

    fn binary(self, rhs: Var<'t, T>, kind: Binary) -> Result<Self> {
        self.same_tape(&rhs);
        let (sa, sb) = (self.tape.shape_of(self.id), self.tape.shape_of(rhs.id));
        let Some(so) = kernels::broadcast_shape(sa, sb) else {
            return Err(AutodiffError::ShapeMismatch {
                op: Op::<T>::Binary { kind, a: 0, b: 0 }.name(),
                lhs: sa,
                rhs: sb,
                why: "each dimension must be equal, or 1 on one side (broadcast)".into(),
            });
        };
        let rg = self.requires_grad() || rhs.requires_grad();
        let (a, b) = (self.id, rhs.id);
        Ok(self.tape.push(Op::Binary { kind, a, b }, so, rg, |v, out| {
            kernels::binary_forward(kind, out, so, v.get(a), sa, v.get(b), sb)
        }))
    }

    /// Elementwise sum with broadcasting, or a shape error. Also `a + b`.
    pub fn try_add(self, rhs: Var<'t, T>) -> Result<Self> {
        self.binary(rhs, Binary::Add)
    }

    /// Elementwise difference with broadcasting, or a shape error. Also `a - b`.
    pub fn try_sub(self, rhs: Var<'t, T>) -> Result<Self> {
        self.binary(rhs, Binary::Sub)
    }

    /// Elementwise product with broadcasting, or a shape error. Also `a * b`.
    pub fn try_mul(self, rhs: Var<'t, T>) -> Result<Self> {
        self.binary(rhs, Binary::Mul)
    }

    /// Elementwise quotient with broadcasting, or a shape error. Also `a / b`.
    pub fn try_div(self, rhs: Var<'t, T>) -> Result<Self> {
        self.binary(rhs, Binary::Div)
    }

    /// Elementwise minimum with broadcasting, or a shape error.
    pub fn try_minimum(self, rhs: Var<'t, T>) -> Result<Self> {
        self.binary(rhs, Binary::Min)
    }

    /// Elementwise maximum with broadcasting, or a shape error.
    pub fn try_maximum(self, rhs: Var<'t, T>) -> Result<Self> {
        self.binary(rhs, Binary::Max)
    }

    /// Elementwise minimum (gradient to the smaller operand; ties go to `self`).
    ///
    /// # Panics
    /// When the shapes do not broadcast.
    #[track_caller]
    pub fn minimum(self, rhs: Var<'t, T>) -> Self {
        self.try_minimum(rhs).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Elementwise maximum (gradient to the larger operand; ties go to `self`).
    ///
    /// # Panics
    /// When the shapes do not broadcast.
    #[track_caller]
    pub fn maximum(self, rhs: Var<'t, T>) -> Self {
        self.try_maximum(rhs).unwrap_or_else(|e| panic!("{e}"))
    }

    // ----- elementwise unary ----------------------------------------------------------------

    #[track_caller]
    fn unary(self, kind: Unary) -> Self {
        self.tape.check(&self);
        let shape = self.tape.shape_of(self.id);
        let x = self.id;
        self.tape.push(
            Op::Unary { kind, x },
            shape,
            self.requires_grad(),
            |v, out| kernels::unary_forward(kind, out, v.get(x)),
        )
    }

    /// `e^x`.
    #[track_caller]
    pub fn exp(self) -> Self {
        self.unary(Unary::Exp)
    }
    /// Natural logarithm.
    #[track_caller]
    pub fn ln(self) -> Self {
        self.unary(Unary::Log)
    }
    /// Square root.
    #[track_caller]
    pub fn sqrt(self) -> Self {
        self.unary(Unary::Sqrt)
    }
    /// `x²`.
    #[track_caller]
    pub fn square(self) -> Self {
        self.unary(Unary::Square)
    }
    /// `|x|` (subgradient 0 at 0).
    #[track_caller]
    pub fn abs(self) -> Self {
        self.unary(Unary::Abs)
    }
    /// Hyperbolic tangent.
    #[track_caller]
    pub fn tanh(self) -> Self {
        self.unary(Unary::Tanh)
    }
    /// Logistic sigmoid `1 / (1 + e^-x)`.
    #[track_caller]
    pub fn sigmoid(self) -> Self {
        self.unary(Unary::Sigmoid)
    }
    /// `max(x, 0)` (subgradient 0 at 0).
    #[track_caller]
    pub fn relu(self) -> Self {
        self.unary(Unary::Relu)
    }
    /// ELU with alpha = 1: `x` for `x > 0`, else `e^x - 1`.
    #[track_caller]
    pub fn elu(self) -> Self {
        self.unary(Unary::Elu)
    }
    /// SiLU / swish: `x · sigmoid(x)`. With a gradient to form, the sigmoid is kept for the
    /// backward pass (one more stored tensor; the same bits either way).
    #[track_caller]
    pub fn silu(self) -> Self {
        if !self.requires_grad() {
            return self.unary(Unary::Silu);
        }
        let shape = self.tape.shape_of(self.id);
        let x = self.id;
        // The sigmoid node needs no gradient: the SiLU node's backward differentiates through
        // `x` alone.
        let s = self
            .tape
            .push(
                Op::Unary {
                    kind: Unary::Sigmoid,
                    x,
                },
                shape,
                false,
                |v, out| kernels::unary_forward(Unary::Sigmoid, out, v.get(x)),
            )
            .id;
        self.tape.push(Op::Silu { x, s }, shape, true, |v, out| {
            kernels::binary_forward(Binary::Mul, out, shape, v.get(x), shape, v.get(s), shape)
        })
    }
    /// Softplus `ln(1 + e^x)`, computed stably.
    #[track_caller]
    pub fn softplus(self) -> Self {
        self.unary(Unary::Softplus)
    }

    #[track_caller]
    fn affine(self, scale: T, shift: T) -> Self {
        self.tape.check(&self);
        let shape = self.tape.shape_of(self.id);
        let x = self.id;
        self.tape.push(
            Op::Affine { x, scale },
            shape,
            self.requires_grad(),
            |v, out| kernels::affine_forward(out, v.get(x), scale, shift),
        )
    }

    /// `c · x` (the scalar product for generic code; `x * c` for `f32`/`f64`).
    #[track_caller]
    pub fn scale(self, c: T) -> Self {
        self.affine(c, T::ZERO)
    }

    /// `scale · x + shift` in one node.
    #[track_caller]
    pub fn scale_shift(self, scale: T, shift: T) -> Self {
        self.affine(scale, shift)
    }

    /// Clamps every element into `[lo, hi]`; the gradient passes where `lo <= x <= hi`. An
    /// infinite bound clamps one side only.
    ///
    /// # Panics
    /// When `lo > hi` or a bound is NaN; see [`Var::try_clamp`].
    #[track_caller]
    pub fn clamp(self, lo: T, hi: T) -> Self {
        self.try_clamp(lo, hi).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Clamps every element into `[lo, hi]`, or an error when `lo > hi` or a bound is NaN
    /// (the result would be neither bound's clamp).
    #[track_caller]
    pub fn try_clamp(self, lo: T, hi: T) -> Result<Self> {
        self.tape.check(&self);
        let (l, h) = (lo.to_f64(), hi.to_f64());
        if l.is_nan() || h.is_nan() || l > h {
            return Err(AutodiffError::InvalidArgument {
                op: "clamp",
                why: format!("bounds [{l}, {h}]: need lo <= hi, neither NaN"),
            });
        }
        let shape = self.tape.shape_of(self.id);
        let x = self.id;
        Ok(self.tape.push(
            Op::Clamp { x, lo, hi },
            shape,
            self.requires_grad(),
            |v, out| {
                for (o, &xv) in out.iter_mut().zip(v.get(x)) {
                    *o = if xv < lo {
                        lo
                    } else if xv > hi {
                        hi
                    } else {
                        xv
                    };
                }
            },
        ))
    }

    /// Stop-gradient: a constant copy of the current value.
    #[track_caller]
    pub fn detach(self) -> Self {
        self.tape.check(&self);
        let shape = self.tape.shape_of(self.id);
        let x = self.id;
        self.tape.push(Op::Constant, shape, false, |v, out| {
            out.copy_from_slice(v.get(x))
        })
    }

    // ----- reductions -----------------------------------------------------------------------

    #[track_caller]
    fn reduce(self, over: Over, mean: bool) -> Self {
        self.tape.check(&self);
        let (r, c) = self.tape.shape_of(self.id);
        let shape = match over {
            Over::All => (1, 1),
            Over::Rows => (1, c),
            Over::Cols => (r, 1),
        };
        let x = self.id;
        self.tape.push(
            Op::Reduce { x, over, mean },
            shape,
            self.requires_grad(),
            |v, out| {
                let xv = v.get(x);
                match over {
                    Over::All => {
                        // Sum in f64: a mean over 10^5 f32 elements keeps its precision.
                        let s: f64 = xv.iter().map(|e| e.to_f64()).sum();
                        out[0] = T::from_f64(if mean { s / (r * c) as f64 } else { s });
                    }
                    Over::Rows => {
                        out.fill(T::ZERO);
                        for row in xv.chunks_exact(c) {
                            for (o, &e) in out.iter_mut().zip(row) {
                                *o += e;
                            }
                        }
                        if mean {
                            let s = T::ONE / T::from_f64(r as f64);
                            out.iter_mut().for_each(|o| *o *= s);
                        }
                    }
                    Over::Cols => {
                        for (o, row) in out.iter_mut().zip(xv.chunks_exact(c)) {
                            let s: T = row.iter().copied().sum();
                            *o = if mean { s / T::from_f64(c as f64) } else { s };
                        }
                    }
                }
            },
        )
    }

    /// Sum of all elements: `[1, 1]`.
    #[track_caller]
    pub fn sum(self) -> Self {
        self.reduce(Over::All, false)
    }
    /// Mean of all elements: `[1, 1]`.
    #[track_caller]
    pub fn mean(self) -> Self {
        self.reduce(Over::All, true)
    }
    /// Sum over the rows (the batch): `[r, c] -> [1, c]`.
    #[track_caller]
    pub fn sum_over_rows(self) -> Self {
        self.reduce(Over::Rows, false)
    }
    /// Mean over the rows (the batch): `[r, c] -> [1, c]`.
    #[track_caller]
    pub fn mean_over_rows(self) -> Self {
        self.reduce(Over::Rows, true)
    }
    /// Sum over the columns (the features): `[r, c] -> [r, 1]`.
    #[track_caller]
    pub fn sum_over_cols(self) -> Self {
        self.reduce(Over::Cols, false)
    }
    /// Mean over the columns (the features): `[r, c] -> [r, 1]`.
    #[track_caller]
    pub fn mean_over_cols(self) -> Self {
        self.reduce(Over::Cols, true)
    }

    // ----- slicing --------------------------------------------------------------------------

    /// Columns `start..start + len`: `[r, c] -> [r, len]`.
    ///
    /// # Panics
    /// When the range is outside the tensor; see [`Var::try_slice_cols`].
    #[track_caller]
    pub fn slice_cols(self, start: usize, len: usize) -> Self {
        self.try_slice_cols(start, len)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Columns `start..start + len`, or an error when out of range.
    pub fn try_slice_cols(self, start: usize, len: usize) -> Result<Self> {
        self.tape.check(&self);
        let (r, c) = self.tape.shape_of(self.id);
        if start + len > c || len == 0 {
            return Err(AutodiffError::InvalidArgument {
                op: "slice_cols",
                why: format!("columns {start}..{} of a [{r}, {c}] tensor", start + len),
            });
        }
        let x = self.id;
        Ok(self.tape.push(
            Op::SliceCols { x, first: start },
            (r, len),
            self.requires_grad(),
            |v, out| {
                for (orow, xrow) in out.chunks_exact_mut(len).zip(v.get(x).chunks_exact(c)) {
                    orow.copy_from_slice(&xrow[start..start + len]);
                }
            },
        ))
    }

    /// Rows `start..start + len`: `[r, c] -> [len, c]`.
    ///
    /// # Panics
    /// When the range is outside the tensor; see [`Var::try_slice_rows`].
    #[track_caller]
    pub fn slice_rows(self, start: usize, len: usize) -> Self {
        self.try_slice_rows(start, len)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Rows `start..start + len`, or an error when out of range.
    pub fn try_slice_rows(self, start: usize, len: usize) -> Result<Self> {
        self.tape.check(&self);
        let (r, c) = self.tape.shape_of(self.id);
        if start + len > r || len == 0 {
            return Err(AutodiffError::InvalidArgument {
                op: "slice_rows",
                why: format!("rows {start}..{} of a [{r}, {c}] tensor", start + len),
            });
        }
        let x = self.id;
        Ok(self.tape.push(
            Op::SliceRows { x, first: start },
            (len, c),
            self.requires_grad(),
            |v, out| out.copy_from_slice(&v.get(x)[start * c..(start + len) * c]),
        ))
    }
}

// ----- ops with several inputs, on the tape ---------------------------------------------------

impl<T: Scalar> crate::Tape<T> {
    fn concat(&self, parts: &[Var<'_, T>], cols: bool) -> Result<Var<'_, T>> {
        let op = if cols { "concat_cols" } else { "concat_rows" };
        let Some(first) = parts.first() else {
            return Err(AutodiffError::InvalidArgument {
                op,
                why: "nothing to concatenate".into(),
            });
        };
        let s0 = self.shape_of(first.id);
        let mut rg = false;
        let mut total = 0;
        for p in parts {
            first.same_tape(p);
            let s = self.shape_of(p.id);
            let fits = if cols { s.0 == s0.0 } else { s.1 == s0.1 };
            if !fits {
                return Err(AutodiffError::ShapeMismatch {
                    op,
                    lhs: s0,
                    rhs: s,
                    why: if cols {
                        "row counts differ".into()
                    } else {
                        "column counts differ".into()
                    },
                });
            }
            rg |= self.requires_grad_of(p.id);
            total += if cols { s.1 } else { s.0 };
        }
        let shape = if cols { (s0.0, total) } else { (total, s0.1) };
        let (start, len) = self.push_links(parts.iter().map(|p| (p.id, T::ZERO)));
        let op = if cols {
            Op::ConcatCols { start, len }
        } else {
            Op::ConcatRows { start, len }
        };
        Ok(self.push(op, shape, rg, |v, out| {
            let mut offset = 0;
            for p in parts {
                let src = v.get(p.id);
                if cols {
                    let c = v.shape(p.id).1;
                    for (ri, row) in src.chunks_exact(c).enumerate() {
                        let o = ri * shape.1 + offset;
                        out[o..o + c].copy_from_slice(row);
                    }
                    offset += c;
                } else {
                    out[offset..offset + src.len()].copy_from_slice(src);
                    offset += src.len();
                }
            }
        }))
    }

    /// Concatenates along columns: `[r, c1], [r, c2], ... -> [r, c1 + c2 + ...]`
    /// (e.g. state and action into the input of a vector field).
    ///
    /// # Panics
    /// When `parts` is empty or row counts differ; see [`Tape::try_concat_cols`].
    #[track_caller]
    pub fn concat_cols<'t>(&'t self, parts: &[Var<'t, T>]) -> Var<'t, T> {
        self.try_concat_cols(parts)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Concatenates along columns, or an error.
    pub fn try_concat_cols<'t>(&'t self, parts: &[Var<'t, T>]) -> Result<Var<'t, T>> {
        self.concat(parts, true)
    }

    /// Concatenates along rows (stacks batches): `[r1, c], [r2, c], ... -> [r1 + r2 + ..., c]`.
    ///
    /// # Panics
    /// When `parts` is empty or column counts differ; see [`Tape::try_concat_rows`].
    #[track_caller]
    pub fn concat_rows<'t>(&'t self, parts: &[Var<'t, T>]) -> Var<'t, T> {
        self.try_concat_rows(parts)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Concatenates along rows, or an error.
    pub fn try_concat_rows<'t>(&'t self, parts: &[Var<'t, T>]) -> Result<Var<'t, T>> {
        self.concat(parts, false)
    }

    /// `base + Σ cᵢ vᵢ` as one node, all of `base`'s shape: the update of a Runge-Kutta
    /// stage or step. Gradients flow to `base` and every `vᵢ`; the coefficients are constants.
    ///
    /// # Panics
    /// When a term's shape differs from `base`'s; see [`Tape::try_lin_comb`].
    #[track_caller]
    pub fn lin_comb<'t>(&'t self, base: Var<'t, T>, terms: &[(T, Var<'t, T>)]) -> Var<'t, T> {
        self.try_lin_comb(base, terms)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// `base + Σ cᵢ vᵢ`, or a shape error.
    pub fn try_lin_comb<'t>(
        &'t self,
        base: Var<'t, T>,
        terms: &[(T, Var<'t, T>)],
    ) -> Result<Var<'t, T>> {
        self.check(&base);
        let shape = self.shape_of(base.id);
        let mut rg = self.requires_grad_of(base.id);
        for (_, v) in terms {
            base.same_tape(v);
            let s = self.shape_of(v.id);
            if s != shape {
                return Err(AutodiffError::ShapeMismatch {
                    op: "lin_comb",
                    lhs: shape,
                    rhs: s,
                    why: "every term must have the shape of the base".into(),
                });
            }
            rg |= self.requires_grad_of(v.id);
        }
        let (start, len) = self.push_links(
            std::iter::once((base.id, T::ONE)).chain(terms.iter().map(|(c, v)| (v.id, *c))),
        );
        let b = base.id;
        Ok(self.push(Op::LinComb { start, len }, shape, rg, |v, out| {
            out.copy_from_slice(v.get(b));
            for &(c, t) in terms {
                kernels::add_scaled(out, c, v.get(t.id));
            }
        }))
    }
}

// ----- std operators --------------------------------------------------------------------------

macro_rules! var_binop {
    ($trait:ident, $method:ident, $try:ident) => {
        impl<'t, T: Scalar> $trait for Var<'t, T> {
            type Output = Var<'t, T>;
            /// Elementwise with broadcasting.
            ///
            /// # Panics
            /// When the shapes do not broadcast (see the `try_` method).
            #[track_caller]
            fn $method(self, rhs: Var<'t, T>) -> Var<'t, T> {
                self.$try(rhs).unwrap_or_else(|e| panic!("{e}"))
            }
        }
    };
}
var_binop!(Add, add, try_add);
var_binop!(Sub, sub, try_sub);
var_binop!(Mul, mul, try_mul);
var_binop!(Div, div, try_div);

impl<'t, T: Scalar> Neg for Var<'t, T> {
    type Output = Var<'t, T>;
    #[track_caller]
    fn neg(self) -> Var<'t, T> {
        self.affine(-T::ONE, T::ZERO)
    }
}

macro_rules! scalar_ops {
    ($t:ty) => {
        impl<'t> Add<$t> for Var<'t, $t> {
            type Output = Var<'t, $t>;
            #[track_caller]
            fn add(self, c: $t) -> Var<'t, $t> {
                self.affine(1.0, c)
            }
        }
        impl<'t> Sub<$t> for Var<'t, $t> {
            type Output = Var<'t, $t>;
            #[track_caller]
            fn sub(self, c: $t) -> Var<'t, $t> {
                self.affine(1.0, -c)
            }
        }
        impl<'t> Mul<$t> for Var<'t, $t> {
            type Output = Var<'t, $t>;
            #[track_caller]
            fn mul(self, c: $t) -> Var<'t, $t> {
                self.affine(c, 0.0)
            }
        }
        impl<'t> Div<$t> for Var<'t, $t> {
            type Output = Var<'t, $t>;
            #[track_caller]
            fn div(self, c: $t) -> Var<'t, $t> {
                self.affine(1.0 / c, 0.0)
            }
        }
        impl<'t> Add<Var<'t, $t>> for $t {
            type Output = Var<'t, $t>;
            #[track_caller]
            fn add(self, v: Var<'t, $t>) -> Var<'t, $t> {
                v.affine(1.0, self)
            }
        }
        impl<'t> Sub<Var<'t, $t>> for $t {
            type Output = Var<'t, $t>;
            #[track_caller]
            fn sub(self, v: Var<'t, $t>) -> Var<'t, $t> {
                v.affine(-1.0, self)
            }
        }
        impl<'t> Mul<Var<'t, $t>> for $t {
            type Output = Var<'t, $t>;
            #[track_caller]
            fn mul(self, v: Var<'t, $t>) -> Var<'t, $t> {
                v.affine(self, 0.0)
            }
        }
    };
}
scalar_ops!(f32);
scalar_ops!(f64);
