//! The tape: an arena of nodes in creation order (a Wengert list) and the parameters that
//! persist across steps: recording a node, the parameters and their handles, reset and
//! `no_grad`, and matrix-product threads. The ops it records are in `op.rs`, the backward pass
//! over them in `backprop.rs`.
//!
//! Creation order is a topological order, so backward is a single reverse sweep: no recursion,
//! no sorting, any depth. Node buffers are kept when the tape is reset and handed to the node
//! created at the same position next step, so a training loop that builds the same graph every
//! step allocates nothing once warm.

use std::cell::{Ref, RefCell};
use std::sync::atomic::{AtomicU32, Ordering};

use crate::error::{AutodiffError, Result};
use crate::op::{NodeId, Op};
use crate::scalar::Scalar;
use crate::var::Var;

/// A trainable (or frozen) parameter of a [`Tape`]: a handle, cheap to copy.
///
/// Parameters persist across [`Tape::reset`]; their values and gradients live in the tape.
/// A `Param` used with a different tape than the one that created it is a panic in the
/// tape's accessors (naming both tapes), and an error of the functions that return `Result`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Param {
    pub(crate) tape_id: u32,
    pub(crate) index: u32,
}

/// Parameters' values and gradients; separate vectors so that values can be read while
/// gradients are written.
#[derive(Default)]
pub(crate) struct ParamStore<T> {
    pub(crate) values: Vec<Vec<T>>,
    pub(crate) grads: Vec<Vec<T>>,
    pub(crate) shapes: Vec<(usize, usize)>,
    pub(crate) names: Vec<String>,
    pub(crate) trainable: Vec<bool>,
}

/// What a tape holds, behind its `RefCell`: one entry per node in each of `ops`, `shapes`,
/// `requires_grad` and `stamps` (indexed by [`NodeId`], in creation order), the node buffers,
/// the variable-length input lists, and the parameters.
pub(crate) struct Inner<T> {
    pub(crate) ops: Vec<Op<T>>,
    pub(crate) shapes: Vec<(usize, usize)>,
    pub(crate) requires_grad: Vec<bool>,
    /// A node's stamp; a [`Var`] is live while it carries the same one.
    pub(crate) stamps: Vec<u32>,
    /// Value buffers; may be longer than `ops` (kept for reuse).
    pub(crate) values: Vec<Vec<T>>,
    /// Gradient buffers; may be longer than `ops` (kept for reuse).
    pub(crate) grads: Vec<Vec<T>>,
    /// Whether the current backward pass has written the node's gradient buffer.
    pub(crate) has_grad: Vec<bool>,
    /// Variable-length input lists (concat, lin_comb) and their coefficients.
    pub(crate) links: Vec<NodeId>,
    pub(crate) coeffs: Vec<T>,
    /// Backward's buffer for gradients that belong to no node (fused layers); kept for reuse.
    pub(crate) scratch: Vec<T>,
    pub(crate) params: ParamStore<T>,
    next_stamp: u32,
    no_grad_depth: u32,
    /// Threads for large matrix products (1: all on the calling thread).
    pub(crate) matmul_threads: usize,
}

/// Records operations on 2-D tensors and computes gradients of a scalar loss with respect to
/// the trainable parameters it holds.
///
/// A `Tape` owns two things: **parameters**, which persist (create them once, with
/// [`Tape::param`] or a module such as [`Mlp`](crate::Mlp)), and the **nodes** of the current
/// step, which [`Tape::reset`] clears while keeping their buffers for the next step. Tensors are
/// [`Var`] handles into the tape; ops on them record nodes.
///
/// Element type `T` is `f32` (default) or `f64`. A tape is `Send` but not `Sync`: use one per
/// thread.
pub struct Tape<T: Scalar = f32> {
    id: u32,
    pub(crate) inner: RefCell<Inner<T>>,
}

impl<T: Scalar> Default for Tape<T> {
    fn default() -> Self {
        Self::new()
    }
}

static NEXT_TAPE_ID: AtomicU32 = AtomicU32::new(1);

/// Sizes of what a tape holds, for monitoring memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TapeStats {
    /// Nodes recorded since the last reset.
    pub nodes: usize,
    /// Node slots kept for reuse (at least `nodes`).
    pub slots: usize,
    /// Capacity, in elements, of all node value and gradient buffers.
    pub buffer_elements: usize,
    /// Number of parameters.
    pub params: usize,
    /// Elements in all parameters.
    pub param_elements: usize,
}

/// Reads node values, resolving parameter leaves to the parameter storage.
pub(crate) struct Values<'a, T> {
    pub(crate) values: &'a [Vec<T>],
    pub(crate) ops: &'a [Op<T>],
    pub(crate) shapes: &'a [(usize, usize)],
    pub(crate) params: &'a [Vec<T>],
}

impl<'a, T> Values<'a, T> {
    #[inline]
    pub(crate) fn get(&self, id: NodeId) -> &'a [T] {
        match self.ops[id] {
            Op::Param(p) => &self.params[p as usize],
            _ => &self.values[id],
        }
    }

    /// Shape of a node recorded before the one being computed.
    #[inline]
    pub(crate) fn shape(&self, id: NodeId) -> (usize, usize) {
        self.shapes[id]
    }
}

impl<T: Scalar> Tape<T> {
    /// An empty tape with no parameters.
    pub fn new() -> Self {
        Tape {
            id: NEXT_TAPE_ID.fetch_add(1, Ordering::Relaxed),
            inner: RefCell::new(Inner {
                ops: Vec::new(),
                shapes: Vec::new(),
                requires_grad: Vec::new(),
                stamps: Vec::new(),
                values: Vec::new(),
                grads: Vec::new(),
                has_grad: Vec::new(),
                links: Vec::new(),
                coeffs: Vec::new(),
                scratch: Vec::new(),
                params: ParamStore::default(),
                next_stamp: 0,
                no_grad_depth: 0,
                matmul_threads: 1,
            }),
        }
    }

    /// Runs the large matrix products of this tape (forward and backward) on `threads` threads
    /// of rayon's global pool; `1` (the default) keeps everything on the calling thread.
    ///
    /// Worth it for a single run on an otherwise idle machine: on 2 cores the 64-256 x 200-256
    /// products of the paper's networks run ~1.4-1.6x faster (docs/results.md). Which products
    /// are split is measured on this machine the first time a thread count is asked for
    /// ([`ParallelPlan::for_threads`](crate::ParallelPlan::for_threads), ~0.3 s, once per
    /// process): only sizes where the split gains at least 10%, none where it never does (a
    /// busy or virtualised second core). Results are bitwise identical for every thread count:
    /// the products are split over output blocks, never along the summation. Leave it at 1
    /// when runs already occupy every core (sweeps).
    ///
    /// # Panics
    /// When `threads` is 0.
    #[track_caller]
    pub fn set_matmul_threads(&self, threads: usize) {
        assert!(threads >= 1, "set_matmul_threads: threads must be >= 1");
        // Measure now, not inside the first product of a training step.
        crate::parallel::split_from(threads);
        self.inner.borrow_mut().matmul_threads = threads;
    }

    /// The thread count set by [`Tape::set_matmul_threads`].
    pub fn matmul_threads(&self) -> usize {
        self.inner.borrow().matmul_threads
    }

    /// Forgets every node (not the parameters), keeping all buffers for reuse.
    ///
    /// Taking `&mut self` means no `Var` of the old step can outlive this call.
    pub fn reset(&mut self) {
        let inner = self.inner.get_mut();
        truncate(inner, 0, 0);
    }

    /// Number of nodes recorded since the last reset.
    pub fn len(&self) -> usize {
        self.inner.borrow().ops.len()
    }

    /// True when no node is recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Runs `f` without gradient tracking and forgets every node it recorded when it returns:
    /// inference that leaves the tape as it was. Copy results out inside `f` (e.g. with
    /// [`Var::to_vec`]); `Var`s created inside are stale afterwards.
    pub fn no_grad<R>(&self, f: impl FnOnce() -> R) -> R {
        let (n_ops, n_links) = {
            let mut inner = self.inner.borrow_mut();
            inner.no_grad_depth += 1;
            (inner.ops.len(), inner.links.len())
        };
        // Restore the tape even if `f` panics, so a caught panic leaves it usable.
        struct Restore<'a, T: Scalar>(&'a Tape<T>, usize, usize);
        impl<T: Scalar> Drop for Restore<'_, T> {
            fn drop(&mut self) {
                if let Ok(mut inner) = self.0.inner.try_borrow_mut() {
                    inner.no_grad_depth -= 1;
                    truncate(&mut inner, self.1, self.2);
                }
            }
        }
        let _restore = Restore(self, n_ops, n_links);
        f()
    }

    /// True inside a [`Tape::no_grad`] scope.
    pub fn is_no_grad(&self) -> bool {
        self.inner.borrow().no_grad_depth > 0
    }

    /// Sizes of what the tape holds (nodes, kept buffers, parameters).
    pub fn stats(&self) -> TapeStats {
        let inner = self.inner.borrow();
        TapeStats {
            nodes: inner.ops.len(),
            slots: inner.values.len(),
            buffer_elements: inner.values.iter().map(Vec::capacity).sum::<usize>()
                + inner.grads.iter().map(Vec::capacity).sum::<usize>(),
            params: inner.params.values.len(),
            param_elements: inner.params.values.iter().map(Vec::len).sum(),
        }
    }

    // ----- leaves -----------------------------------------------------------------------

    /// A constant `[rows, cols]` tensor holding a copy of `data` (row-major).
    ///
    /// # Panics
    /// When `data.len() != rows * cols`; see [`Tape::try_constant`].
    #[track_caller]
    pub fn constant(&self, data: &[T], rows: usize, cols: usize) -> Var<'_, T> {
        self.try_constant(data, rows, cols)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// A constant tensor holding a copy of `data`, or an error if the length is not `rows * cols`.
    pub fn try_constant(&self, data: &[T], rows: usize, cols: usize) -> Result<Var<'_, T>> {
        if data.len() != rows * cols {
            return Err(AutodiffError::InvalidArgument {
                op: "constant",
                why: format!(
                    "data has {} elements, shape [{rows}, {cols}] needs {}",
                    data.len(),
                    rows * cols
                ),
            });
        }
        Ok(self.push(Op::Constant, (rows, cols), false, |_, out| {
            out.copy_from_slice(data)
        }))
    }

    /// A constant `[rows, cols]` tensor with every element `value`.
    pub fn full(&self, rows: usize, cols: usize, value: T) -> Var<'_, T> {
        self.push(Op::Constant, (rows, cols), false, |_, out| out.fill(value))
    }

    /// A constant `[1, 1]` tensor.
    pub fn scalar(&self, value: T) -> Var<'_, T> {
        self.full(1, 1, value)
    }

    /// Creates a parameter named `name` of shape `[rows, cols]` with initial values `data`
    /// (row-major), trainable. Parameters persist across [`Tape::reset`].
    ///
    /// # Panics
    /// When `data.len() != rows * cols`; see [`Tape::try_param`].
    #[track_caller]
    pub fn param(&self, name: impl Into<String>, data: Vec<T>, rows: usize, cols: usize) -> Param {
        self.try_param(name, data, rows, cols)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// Creates a parameter, or an error if `data` does not have `rows * cols` elements.
    pub fn try_param(
        &self,
        name: impl Into<String>,
        data: Vec<T>,
        rows: usize,
        cols: usize,
    ) -> Result<Param> {
        let name = name.into();
        if data.len() != rows * cols {
            return Err(AutodiffError::InvalidArgument {
                op: "param",
                why: format!(
                    "parameter `{name}`: data has {} elements, shape [{rows}, {cols}] needs {}",
                    data.len(),
                    rows * cols
                ),
            });
        }
        let mut inner = self.inner.borrow_mut();
        let ps = &mut inner.params;
        let index = ps.values.len() as u32;
        ps.grads.push(vec![T::ZERO; data.len()]);
        ps.values.push(data);
        ps.shapes.push((rows, cols));
        ps.names.push(name);
        ps.trainable.push(true);
        Ok(Param {
            tape_id: self.id,
            index,
        })
    }

    /// The leaf tensor of parameter `p` (reads the parameter's storage, no copy).
    ///
    /// # Panics
    /// When `p` was created by another tape.
    #[track_caller]
    pub fn var(&self, p: Param) -> Var<'_, T> {
        let i = self.param_index(p);
        let (shape, trainable) = {
            let inner = self.inner.borrow();
            (inner.params.shapes[i], inner.params.trainable[i])
        };
        self.push(Op::Param(i as u32), shape, trainable, |_, _| {})
    }

    /// The storage index of `p`.
    ///
    /// # Panics
    /// When `p` was created by another tape (the message names both tapes).
    #[track_caller]
    pub(crate) fn param_index(&self, p: Param) -> usize {
        self.try_param_index(p, "param")
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// The storage index of `p`, or an error of `op` when `p` was created by another tape.
    pub(crate) fn try_param_index(&self, p: Param, op: &'static str) -> Result<usize> {
        if p.tape_id != self.id {
            return Err(AutodiffError::InvalidArgument {
                op,
                why: format!(
                    "Param #{} was created by tape {} and used with tape {}: a Param only \
                     works with the tape that created it",
                    p.index, p.tape_id, self.id
                ),
            });
        }
        Ok(p.index as usize)
    }

    // ----- parameters -------------------------------------------------------------------

    /// Every parameter of this tape, in creation order.
    pub fn params(&self) -> Vec<Param> {
        let n = self.inner.borrow().params.values.len();
        (0..n as u32)
            .map(|index| Param {
                tape_id: self.id,
                index,
            })
            .collect()
    }

    /// Shape `(rows, cols)` of a parameter.
    ///
    /// # Panics
    /// When `p` was created by another tape.
    #[track_caller]
    pub fn param_shape(&self, p: Param) -> (usize, usize) {
        let i = self.param_index(p);
        self.inner.borrow().params.shapes[i]
    }

    /// Name of a parameter.
    ///
    /// # Panics
    /// When `p` was created by another tape.
    #[track_caller]
    pub fn param_name(&self, p: Param) -> String {
        let i = self.param_index(p);
        self.inner.borrow().params.names[i].clone()
    }

    /// The values of a parameter (row-major). Release the borrow before recording ops.
    ///
    /// # Panics
    /// When `p` was created by another tape.
    #[track_caller]
    pub fn param_value(&self, p: Param) -> Ref<'_, [T]> {
        let i = self.param_index(p);
        Ref::map(self.inner.borrow(), |inner| {
            inner.params.values[i].as_slice()
        })
    }

    /// Overwrites a parameter's values; an error (and no change) if the length is wrong or
    /// `p` was created by another tape.
    pub fn set_param_value(&self, p: Param, data: &[T]) -> Result<()> {
        let i = self.try_param_index(p, "set_param_value")?;
        let mut inner = self.inner.borrow_mut();
        let dst = &mut inner.params.values[i];
        if dst.len() != data.len() {
            return Err(AutodiffError::InvalidArgument {
                op: "set_param_value",
                why: format!(
                    "parameter {i} has {} elements, got {}",
                    dst.len(),
                    data.len()
                ),
            });
        }
        dst.copy_from_slice(data);
        Ok(())
    }

    /// The accumulated gradient of a parameter (zeros before any backward).
    ///
    /// # Panics
    /// When `p` was created by another tape.
    #[track_caller]
    pub fn grad(&self, p: Param) -> Ref<'_, [T]> {
        let i = self.param_index(p);
        Ref::map(self.inner.borrow(), |inner| {
            inner.params.grads[i].as_slice()
        })
    }

    /// Runs `f` on a parameter's values and gradient (for optimisers).
    #[track_caller]
    pub(crate) fn with_param_mut<R>(&self, p: Param, f: impl FnOnce(&mut [T], &mut [T]) -> R) -> R {
        let i = self.param_index(p);
        let mut inner = self.inner.borrow_mut();
        let ps = &mut inner.params;
        f(&mut ps.values[i], &mut ps.grads[i])
    }

    /// Sets the gradients of `params` to zero.
    ///
    /// # Panics
    /// When a parameter was created by another tape.
    #[track_caller]
    pub fn zero_grad(&self, params: &[Param]) {
        for &p in params {
            self.with_param_mut(p, |_, g| g.fill(T::ZERO));
        }
    }

    /// Freezes (`false`) or unfreezes a parameter. Frozen parameters get no gradient, and
    /// nodes depending only on frozen parameters and constants are skipped by backward.
    /// Takes effect for leaves created afterwards.
    ///
    /// # Panics
    /// When `p` was created by another tape.
    #[track_caller]
    pub fn set_trainable(&self, p: Param, trainable: bool) {
        let i = self.param_index(p);
        self.inner.borrow_mut().params.trainable[i] = trainable;
    }

    /// Whether a parameter is trainable.
    ///
    /// # Panics
    /// When `p` was created by another tape.
    #[track_caller]
    pub fn is_trainable(&self, p: Param) -> bool {
        let i = self.param_index(p);
        self.inner.borrow().params.trainable[i]
    }

    /// Polyak averaging: `target = (1 - tau) target + tau source`, parameter by parameter
    /// (SAC's target networks). Checks every shape (and that every parameter is this tape's)
    /// before changing anything.
    pub fn polyak(&self, target: &[Param], source: &[Param], tau: T) -> Result<()> {
        let t = tau.to_f64();
        if !(0.0..=1.0).contains(&t) {
            return Err(AutodiffError::InvalidArgument {
                op: "polyak",
                why: format!("tau {t}: must be in [0, 1]"),
            });
        }
        if target.len() != source.len() {
            return Err(AutodiffError::InvalidArgument {
                op: "polyak",
                why: format!(
                    "{} target parameters, {} source parameters",
                    target.len(),
                    source.len()
                ),
            });
        }
        let pairs = target
            .iter()
            .zip(source)
            .map(|(&t, &s)| {
                Ok((
                    self.try_param_index(t, "polyak")?,
                    self.try_param_index(s, "polyak")?,
                ))
            })
            .collect::<Result<Vec<(usize, usize)>>>()?;
        let mut inner = self.inner.borrow_mut();
        let ps = &mut inner.params;
        for &(t, s) in &pairs {
            if ps.shapes[t] != ps.shapes[s] {
                return Err(AutodiffError::ShapeMismatch {
                    op: "polyak",
                    lhs: ps.shapes[t],
                    rhs: ps.shapes[s],
                    why: format!("target `{}` vs source `{}`", ps.names[t], ps.names[s]),
                });
            }
        }
        let keep = T::ONE - tau;
        for (t, s) in pairs {
            if t == s {
                continue;
            }
            // Split borrow: take the target out while reading the source.
            let mut tv = std::mem::take(&mut ps.values[t]);
            crate::kernels::polyak_update(&mut tv, &ps.values[s], keep, tau);
            ps.values[t] = tv;
        }
        Ok(())
    }

    // ----- recording --------------------------------------------------------------------

    /// Checks that `v` is a live node of this tape.
    #[track_caller]
    pub(crate) fn check(&self, v: &Var<'_, T>) {
        assert!(
            std::ptr::eq(self, v.tape),
            "a Var of another tape was used with this tape"
        );
        let inner = self.inner.borrow();
        assert!(
            inner.stamps.get(v.id) == Some(&v.stamp),
            "stale Var (node {}): it was created before Tape::reset or inside a finished \
             no_grad scope",
            v.id
        );
    }

    /// Shape of a live node.
    pub(crate) fn shape_of(&self, id: NodeId) -> (usize, usize) {
        self.inner.borrow().shapes[id]
    }

    /// Whether a node takes part in backward.
    pub(crate) fn requires_grad_of(&self, id: NodeId) -> bool {
        self.inner.borrow().requires_grad[id]
    }

    /// Records a node: `fill` computes its value into a buffer of `rows * cols` elements
    /// (reused from the node that held this position before the last reset).
    pub(crate) fn push(
        &self,
        op: Op<T>,
        shape: (usize, usize),
        inputs_require_grad: bool,
        fill: impl FnOnce(&Values<'_, T>, &mut [T]),
    ) -> Var<'_, T> {
        let mut guard = self.inner.borrow_mut();
        let inner = &mut *guard;
        let id = inner.ops.len();
        let n = if matches!(op, Op::Param(_)) {
            0
        } else {
            shape.0 * shape.1
        };
        let mut buf = if id < inner.values.len() {
            std::mem::take(&mut inner.values[id])
        } else {
            Vec::new()
        };
        // No clear-then-resize: a same-size buffer is overwritten in place by `fill`.
        buf.resize(n, T::ZERO);
        fill(
            &Values {
                values: &inner.values,
                ops: &inner.ops,
                shapes: &inner.shapes,
                params: &inner.params.values,
            },
            &mut buf,
        );
        if id < inner.values.len() {
            inner.values[id] = buf;
        } else {
            inner.values.push(buf);
            inner.grads.push(Vec::new());
        }
        inner.ops.push(op);
        inner.shapes.push(shape);
        inner
            .requires_grad
            .push(inputs_require_grad && inner.no_grad_depth == 0);
        let stamp = inner.next_stamp;
        inner.next_stamp = inner.next_stamp.wrapping_add(1);
        inner.stamps.push(stamp);
        if inner.has_grad.len() < inner.ops.len() {
            inner.has_grad.push(false);
        }
        Var {
            tape: self,
            id,
            stamp,
        }
    }

    /// Appends a variable-length input list (and coefficients) for concat / lin_comb nodes.
    pub(crate) fn push_links(&self, ids: impl Iterator<Item = (NodeId, T)>) -> (usize, usize) {
        let mut inner = self.inner.borrow_mut();
        let start = inner.links.len();
        for (id, c) in ids {
            inner.links.push(id);
            inner.coeffs.push(c);
        }
        (start, inner.links.len() - start)
    }
}

/// Drops nodes from `n_ops` on (their buffers stay for reuse) and links from `n_links` on.
fn truncate<T>(inner: &mut Inner<T>, n_ops: usize, n_links: usize) {
    inner.ops.truncate(n_ops);
    inner.shapes.truncate(n_ops);
    inner.requires_grad.truncate(n_ops);
    inner.stamps.truncate(n_ops);
    inner.links.truncate(n_links);
    inner.coeffs.truncate(n_links);
}
