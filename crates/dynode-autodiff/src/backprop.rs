//! Backprop: [`Tape::backward`], one reverse sweep over the tape in creation order, and
//! `backward_node`, the one match over [`Op`] that sends a node's gradient to its inputs.
//!
//! Creation order is a topological order, so no sorting is needed: node `i` has received every
//! contribution to its gradient once the sweep reaches it. Also here: the non-finite checks
//! around backward ([`Tape::find_non_finite`], [`Tape::check_grads_finite`]).

use crate::error::{AutodiffError, Result};
use crate::kernels;
use crate::op::{NodeId, Op, Over};
use crate::scalar::{Operand, Scalar};
use crate::tape::{Inner, Param, Tape, Values};
use crate::var::Var;

impl<T: Scalar> Tape<T> {
    /// Backpropagates from the `[1, 1]` tensor `loss`, **adding** the gradient of `loss` to
    /// the gradient of every trainable parameter it depends on (optimisers zero them after
    /// each step; see also [`Tape::zero_grad`]).
    ///
    /// Only nodes that lead to a trainable parameter are visited. A non-finite loss is an
    /// error naming the first op that produced a non-finite value; gradients are not touched.
    pub fn backward(&self, loss: Var<'_, T>) -> Result<()> {
        self.check(&loss);
        let mut guard = self.inner.borrow_mut();
        let inner = &mut *guard;
        let root = loss.id;
        if inner.shapes[root] != (1, 1) {
            return Err(AutodiffError::NotALoss(format!(
                "the loss must be a [1, 1] tensor, got {:?} (reduce it with sum() or mean())",
                inner.shapes[root]
            )));
        }
        if !inner.requires_grad[root] {
            return Err(AutodiffError::NotALoss(
                "the loss depends on no trainable parameter (or was computed under no_grad)".into(),
            ));
        }
        if !inner.values[root][0].is_finite() {
            let mut err = first_non_finite(inner).unwrap_or(AutodiffError::NonFinite {
                what: "loss".into(),
                op: inner.ops[root].name(),
                node: root,
                shape: (1, 1),
            });
            if let AutodiffError::NonFinite { what, .. } = &mut err {
                *what = format!("loss (origin: first non-finite {what})");
            }
            return Err(err);
        }
        inner.has_grad[..=root].fill(false);
        inner.grads[root].clear();
        inner.grads[root].push(T::ONE);
        inner.has_grad[root] = true;
        let mut scratch = std::mem::take(&mut inner.scratch);
        for i in (0..=root).rev() {
            if !inner.has_grad[i] || !inner.requires_grad[i] {
                continue;
            }
            let g = std::mem::take(&mut inner.grads[i]);
            backward_node(inner, i, &g, &mut scratch);
            inner.grads[i] = g;
        }
        inner.scratch = scratch;
        Ok(())
    }

    /// Scans every recorded value and reports the first NaN or infinity, with the op that
    /// produced it. `None` when everything is finite.
    pub fn find_non_finite(&self) -> Option<AutodiffError> {
        first_non_finite(&self.inner.borrow())
    }

    /// Reports the first parameter among `params` whose gradient holds a NaN or infinity (or
    /// that was created by another tape).
    pub fn check_grads_finite(&self, params: &[Param]) -> Result<()> {
        let inner = self.inner.borrow();
        for &p in params {
            let i = self.try_param_index(p, "check_grads_finite")?;
            if !kernels::all_finite(&inner.params.grads[i]) {
                return Err(AutodiffError::NonFinite {
                    what: format!("gradient of parameter `{}`", inner.params.names[i]),
                    op: "backward",
                    node: i,
                    shape: inner.params.shapes[i],
                });
            }
        }
        Ok(())
    }
}

/// Propagates the gradient `g` of node `i` to its inputs: the one backward match. `scratch` is
/// a reusable buffer for gradients that are not any node's (a fused layer's pre-activation).
fn backward_node<T: Scalar>(inner: &mut Inner<T>, i: NodeId, g: &[T], scratch: &mut Vec<T>) {
    let threads = inner.matmul_threads;
    let ops = &inner.ops;
    let shapes = &inner.shapes;
    let rg = &inner.requires_grad;
    let val = Values {
        values: &inner.values,
        ops,
        shapes: &inner.shapes,
        params: &inner.params.values,
    };
    let mut sink = Sink {
        grads: &mut inner.grads,
        has_grad: &mut inner.has_grad,
        param_grads: &mut inner.params.grads,
    };
    let out_shape = shapes[i];
    match ops[i] {
        Op::Constant | Op::Param(_) => {}
        Op::MatMul { a, b, ta, tb } => {
            let (sa, sb) = (shapes[a], shapes[b]);
            if rg[a] {
                let dst = sink.target(ops, shapes, a);
                if ta {
                    // A stored [k, m]: dA = op(B) g^T.
                    add_product(dst, (val.get(b), sb, tb), (g, out_shape, true), threads);
                } else {
                    // dA = g op(B)^T.
                    add_product(dst, (g, out_shape, false), (val.get(b), sb, !tb), threads);
                }
            }
            if rg[b] {
                let dst = sink.target(ops, shapes, b);
                if tb {
                    // B stored [n, k]: dB = g^T op(A).
                    add_product(dst, (g, out_shape, true), (val.get(a), sa, ta), threads);
                } else {
                    // dB = op(A)^T g.
                    add_product(dst, (val.get(a), sa, !ta), (g, out_shape, false), threads);
                }
            }
        }
        Op::Linear { x, w, b } => {
            let (sx, sw) = (shapes[x], shapes[w]);
            if rg[x] {
                let dst = sink.target(ops, shapes, x);
                add_product(dst, (g, out_shape, false), (val.get(w), sw, true), threads);
            }
            if rg[w] {
                let dst = sink.target(ops, shapes, w);
                add_product(dst, (val.get(x), sx, true), (g, out_shape, false), threads);
            }
            if rg[b] {
                let (dst, first) = sink.target(ops, shapes, b);
                if first {
                    dst.fill(T::ZERO);
                }
                kernels::add_row_sums(dst, g, out_shape.1);
            }
        }
        Op::LinearAct { x, w, b, act } => {
            let (sx, sw) = (shapes[x], shapes[w]);
            // dz = g act'(y), and the bias gradient, in one pass.
            scratch.resize(g.len(), T::ZERO);
            let dz = &mut scratch[..g.len()];
            let bias_grad = rg[b].then(|| {
                let (dst, first) = sink.target(ops, shapes, b);
                if first {
                    dst.fill(T::ZERO);
                }
                dst
            });
            kernels::act_grad_bias(dz, g, val.get(i), act, bias_grad, out_shape.1);
            let dz = &scratch[..g.len()];
            if rg[x] {
                let dst = sink.target(ops, shapes, x);
                add_product(dst, (dz, out_shape, false), (val.get(w), sw, true), threads);
            }
            if rg[w] {
                let dst = sink.target(ops, shapes, w);
                add_product(dst, (val.get(x), sx, true), (dz, out_shape, false), threads);
            }
        }
        Op::Binary { kind, a, b } => {
            let (va, vb) = (val.get(a), val.get(b));
            let (sa, sb) = (shapes[a], shapes[b]);
            if rg[a] {
                let (dst, first) = sink.target(ops, shapes, a);
                kernels::binary_grad(
                    false,
                    kind,
                    (dst, first),
                    sa,
                    (g, out_shape),
                    (va, sa),
                    (vb, sb),
                );
            }
            if rg[b] {
                let (dst, first) = sink.target(ops, shapes, b);
                kernels::binary_grad(
                    true,
                    kind,
                    (dst, first),
                    sb,
                    (g, out_shape),
                    (va, sa),
                    (vb, sb),
                );
            }
        }
        Op::Silu { x, s } => {
            if rg[x] {
                let (vx, vs) = (val.get(x), val.get(s));
                let (dst, first) = sink.target(ops, shapes, x);
                kernels::silu_grad(dst, first, g, vx, vs);
            }
        }
        Op::Unary { kind, x } => {
            if rg[x] {
                let (vx, vy) = (val.get(x), val.get(i));
                let (dst, first) = sink.target(ops, shapes, x);
                kernels::unary_grad(kind, dst, first, g, vx, vy);
            }
        }
        Op::Affine { x, scale } => {
            if rg[x] {
                let (dst, first) = sink.target(ops, shapes, x);
                kernels::scaled_accumulate(dst, first, g, scale);
            }
        }
        Op::Clamp { x, lo, hi } => {
            if rg[x] {
                let vx = val.get(x);
                let (dst, first) = sink.target(ops, shapes, x);
                kernels::accumulate(dst, first, |k| {
                    if vx[k] >= lo && vx[k] <= hi {
                        g[k]
                    } else {
                        T::ZERO
                    }
                });
            }
        }
        Op::Reduce { x, over, mean } => {
            if rg[x] {
                let (r, c) = shapes[x];
                let (dst, first) = sink.target(ops, shapes, x);
                let scale = |n: usize| {
                    if mean {
                        T::ONE / T::from_f64(n as f64)
                    } else {
                        T::ONE
                    }
                };
                match over {
                    Over::All => {
                        let v = g[0] * scale(r * c);
                        kernels::accumulate(dst, first, |_| v);
                    }
                    Over::Rows => {
                        let s = scale(r);
                        for row in dst.chunks_exact_mut(c) {
                            kernels::accumulate(row, first, |j| g[j] * s);
                        }
                    }
                    Over::Cols => {
                        let s = scale(c);
                        for (ri, row) in dst.chunks_exact_mut(c).enumerate() {
                            let v = g[ri] * s;
                            kernels::accumulate(row, first, |_| v);
                        }
                    }
                }
            }
        }
        Op::ConcatCols { start, len } => {
            let total = out_shape.1;
            let mut offset = 0;
            for k in start..start + len {
                let x = inner.links[k];
                let c = shapes[x].1;
                if rg[x] {
                    let (dst, first) = sink.target(ops, shapes, x);
                    for (ri, row) in dst.chunks_exact_mut(c).enumerate() {
                        let src = &g[ri * total + offset..ri * total + offset + c];
                        kernels::accumulate(row, first, |j| src[j]);
                    }
                }
                offset += c;
            }
        }
        Op::ConcatRows { start, len } => {
            let mut offset = 0;
            for k in start..start + len {
                let x = inner.links[k];
                let n = shapes[x].0 * shapes[x].1;
                if rg[x] {
                    let (dst, first) = sink.target(ops, shapes, x);
                    let src = &g[offset..offset + n];
                    kernels::accumulate(dst, first, |j| src[j]);
                }
                offset += n;
            }
        }
        Op::SliceCols { x, first: c0 } => {
            if rg[x] {
                let c = shapes[x].1;
                let w = out_shape.1;
                let (dst, first) = sink.target(ops, shapes, x);
                if first {
                    dst.fill(T::ZERO);
                }
                for (ri, row) in dst.chunks_exact_mut(c).enumerate() {
                    for j in 0..w {
                        row[c0 + j] += g[ri * w + j];
                    }
                }
            }
        }
        Op::SliceRows { x, first: r0 } => {
            if rg[x] {
                let c = shapes[x].1;
                let (dst, first) = sink.target(ops, shapes, x);
                if first {
                    dst.fill(T::ZERO);
                }
                for (d, &s) in dst[r0 * c..r0 * c + g.len()].iter_mut().zip(g) {
                    *d += s;
                }
            }
        }
        Op::LinComb { start, len } => {
            for k in start..start + len {
                let x = inner.links[k];
                if rg[x] {
                    let c = if k == start { T::ONE } else { inner.coeffs[k] };
                    let (dst, first) = sink.target(ops, shapes, x);
                    kernels::scaled_accumulate(dst, first, g, c);
                }
            }
        }
    }
}

/// `dst = op(a) op(b)` on the first contribution to `dst` (`first`, from [`Sink::target`]),
/// `dst += op(a) op(b)` after: the product behind every matmul and linear gradient.
#[inline]
fn add_product<T: Scalar>(
    (dst, first): (&mut [T], bool),
    a: Operand<'_, T>,
    b: Operand<'_, T>,
    threads: usize,
) {
    T::gemm(dst, !first, a, b, T::ONE, threads);
}

/// Where a node's incoming gradient goes: its own buffer (written on first contribution,
/// accumulated afterwards) or, for a parameter leaf, the parameter's gradient (accumulated).
struct Sink<'a, T> {
    grads: &'a mut [Vec<T>],
    has_grad: &'a mut [bool],
    param_grads: &'a mut [Vec<T>],
}

impl<T: Scalar> Sink<'_, T> {
    /// The buffer to add node `id`'s gradient to, and whether it must be overwritten (first
    /// contribution) instead of accumulated. Sized and ready.
    #[inline]
    fn target(&mut self, ops: &[Op<T>], shapes: &[(usize, usize)], id: NodeId) -> (&mut [T], bool) {
        if let Op::Param(p) = ops[id] {
            return (&mut self.param_grads[p as usize], false);
        }
        let first = !self.has_grad[id];
        self.has_grad[id] = true;
        let buf = &mut self.grads[id];
        if first {
            buf.resize(shapes[id].0 * shapes[id].1, T::ZERO);
        }
        (buf, first)
    }
}

/// The first non-finite node value, in creation order (the origin of a NaN loss).
fn first_non_finite<T: Scalar>(inner: &Inner<T>) -> Option<AutodiffError> {
    let values = Values {
        values: &inner.values,
        ops: &inner.ops,
        shapes: &inner.shapes,
        params: &inner.params.values,
    };
    (0..inner.ops.len()).find_map(|i| {
        (!kernels::all_finite(values.get(i))).then(|| AutodiffError::NonFinite {
            what: "value".into(),
            op: inner.ops[i].name(),
            node: i,
            shape: inner.shapes[i],
        })
    })
}
