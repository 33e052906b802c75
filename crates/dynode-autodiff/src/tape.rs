//! The tape: an arena of nodes in creation order (a Wengert list), the parameters that persist
//! across steps, and the one backward pass.
//!
//! Creation order is a topological order, so backward is a single reverse sweep: no recursion,
//! no sorting, any depth. Node buffers are kept when the tape is reset and handed to the node
//! created at the same position next step, so a training loop that builds the same graph every
//! step allocates nothing once warm.

use std::cell::{Ref, RefCell};
use std::sync::atomic::{AtomicU32, Ordering};

use serde::{Deserialize, Serialize};

use crate::error::{AutodiffError, Result};
use crate::kernels;
use crate::scalar::Scalar;

/// Index of a node on the tape.
pub(crate) type NodeId = usize;

/// Elementwise functions of one input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Unary {
    Exp,
    Log,
    Sqrt,
    Square,
    Abs,
    Tanh,
    Sigmoid,
    Relu,
    Elu,
    Silu,
    Softplus,
}

/// Elementwise functions of two inputs (with broadcasting).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Min,
    Max,
}

/// Which dimension a reduction removes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Over {
    /// All elements: the result is `[1, 1]`.
    All,
    /// The rows: the result is `[1, cols]`.
    Rows,
    /// The columns: the result is `[rows, 1]`.
    Cols,
}

/// What produced a node. One variant per op; `backward` has one arm per variant.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Op<T> {
    /// Data given by the user (or a detached copy): no gradient.
    Constant,
    /// A leaf reading parameter `p`'s storage directly (no copy).
    Param(u32),
    /// `op(a) op(b)`, `op` = transpose when the flag is set.
    MatMul {
        a: NodeId,
        b: NodeId,
        ta: bool,
        tb: bool,
    },
    /// `x W + b`: a fully connected layer in one node (`b` is a `[1, out]` row).
    Linear {
        x: NodeId,
        w: NodeId,
        b: NodeId,
    },
    Binary {
        kind: Binary,
        a: NodeId,
        b: NodeId,
    },
    Unary {
        kind: Unary,
        x: NodeId,
    },
    /// `scale * x + shift` (neg, scalar add/sub/mul/div); backward needs only `scale`.
    Affine {
        x: NodeId,
        scale: T,
    },
    Clamp {
        x: NodeId,
        lo: T,
        hi: T,
    },
    Reduce {
        x: NodeId,
        over: Over,
        mean: bool,
    },
    /// Inputs are `links[start..start + len]`.
    ConcatCols {
        start: usize,
        len: usize,
    },
    ConcatRows {
        start: usize,
        len: usize,
    },
    /// Columns `first..first + out cols` of `x`.
    SliceCols {
        x: NodeId,
        first: usize,
    },
    SliceRows {
        x: NodeId,
        first: usize,
    },
    /// `links[start] + Σ coeffs[k] links[k]` for `k` in `start+1..start+len`.
    LinComb {
        start: usize,
        len: usize,
    },
}

impl<T> Op<T> {
    /// The op's name, as used in error messages.
    pub(crate) fn name(&self) -> &'static str {
        match self {
            Op::Constant => "constant",
            Op::Param(_) => "parameter",
            Op::MatMul { .. } => "matmul",
            Op::Linear { .. } => "linear",
            Op::Binary { kind, .. } => match kind {
                Binary::Add => "add",
                Binary::Sub => "sub",
                Binary::Mul => "mul",
                Binary::Div => "div",
                Binary::Min => "minimum",
                Binary::Max => "maximum",
            },
            Op::Unary { kind, .. } => match kind {
                Unary::Exp => "exp",
                Unary::Log => "log",
                Unary::Sqrt => "sqrt",
                Unary::Square => "square",
                Unary::Abs => "abs",
                Unary::Tanh => "tanh",
                Unary::Sigmoid => "sigmoid",
                Unary::Relu => "relu",
                Unary::Elu => "elu",
                Unary::Silu => "silu",
                Unary::Softplus => "softplus",
            },
            Op::Affine { .. } => "affine (scalar op)",
            Op::Clamp { .. } => "clamp",
            Op::Reduce { over, mean, .. } => match (over, mean) {
                (Over::All, false) => "sum",
                (Over::All, true) => "mean",
                (Over::Rows, false) => "sum_over_rows",
                (Over::Rows, true) => "mean_over_rows",
                (Over::Cols, false) => "sum_over_cols",
                (Over::Cols, true) => "mean_over_cols",
            },
            Op::ConcatCols { .. } => "concat_cols",
            Op::ConcatRows { .. } => "concat_rows",
            Op::SliceCols { .. } => "slice_cols",
            Op::SliceRows { .. } => "slice_rows",
            Op::LinComb { .. } => "lin_comb",
        }
    }
}

/// A trainable (or frozen) parameter of a [`Tape`]: a handle, cheap to copy.
///
/// Parameters persist across [`Tape::reset`]; their values and gradients live in the tape.
/// A `Param` used with a different tape than the one that created it is a panic.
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

pub(crate) struct Inner<T> {
    pub(crate) ops: Vec<Op<T>>,
    pub(crate) shapes: Vec<(usize, usize)>,
    pub(crate) requires_grad: Vec<bool>,
    stamps: Vec<u32>,
    /// Value buffers; may be longer than `ops` (kept for reuse).
    pub(crate) values: Vec<Vec<T>>,
    /// Gradient buffers; may be longer than `ops` (kept for reuse).
    grads: Vec<Vec<T>>,
    has_grad: Vec<bool>,
    /// Variable-length input lists (concat, lin_comb) and their coefficients.
    pub(crate) links: Vec<NodeId>,
    pub(crate) coeffs: Vec<T>,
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
    stamp: u32,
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

/// Reads node values, resolving parameter leaves to the parameter storage.
pub(crate) struct Values<'a, T> {
    values: &'a [Vec<T>],
    ops: &'a [Op<T>],
    shapes: &'a [(usize, usize)],
    params: &'a [Vec<T>],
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
    /// products of the paper's networks run ~1.4-1.6x faster (docs/results.md). Products below
    /// ~1M multiply-adds stay sequential (splitting them costs more than it saves). Results are
    /// bitwise identical for every thread count: the products are split over output blocks,
    /// never along the summation. Leave it at 1 when runs already occupy every core (sweeps).
    ///
    /// # Panics
    /// When `threads` is 0.
    #[track_caller]
    pub fn set_matmul_threads(&self, threads: usize) {
        assert!(threads >= 1, "set_matmul_threads: threads must be >= 1");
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
    #[track_caller]
    pub fn var(&self, p: Param) -> Var<'_, T> {
        let i = self.param_index(p);
        let (shape, trainable) = {
            let inner = self.inner.borrow();
            (inner.params.shapes[i], inner.params.trainable[i])
        };
        self.push(Op::Param(i as u32), shape, trainable, |_, _| {})
    }

    #[track_caller]
    pub(crate) fn param_index(&self, p: Param) -> usize {
        assert!(
            p.tape_id == self.id,
            "parameter {} belongs to another tape (tape {} used with tape {})",
            p.index,
            p.tape_id,
            self.id
        );
        p.index as usize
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
    #[track_caller]
    pub fn param_shape(&self, p: Param) -> (usize, usize) {
        let i = self.param_index(p);
        self.inner.borrow().params.shapes[i]
    }

    /// Name of a parameter.
    #[track_caller]
    pub fn param_name(&self, p: Param) -> String {
        let i = self.param_index(p);
        self.inner.borrow().params.names[i].clone()
    }

    /// The values of a parameter (row-major). Release the borrow before recording ops.
    #[track_caller]
    pub fn param_value(&self, p: Param) -> Ref<'_, [T]> {
        let i = self.param_index(p);
        Ref::map(self.inner.borrow(), |inner| {
            inner.params.values[i].as_slice()
        })
    }

    /// Overwrites a parameter's values; an error (and no change) if the length is wrong.
    #[track_caller]
    pub fn set_param_value(&self, p: Param, data: &[T]) -> Result<()> {
        let i = self.param_index(p);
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
    pub fn zero_grad(&self, params: &[Param]) {
        for &p in params {
            self.with_param_mut(p, |_, g| g.fill(T::ZERO));
        }
    }

    /// Freezes (`false`) or unfreezes a parameter. Frozen parameters get no gradient, and
    /// nodes depending only on frozen parameters and constants are skipped by backward.
    /// Takes effect for leaves created afterwards.
    #[track_caller]
    pub fn set_trainable(&self, p: Param, trainable: bool) {
        let i = self.param_index(p);
        self.inner.borrow_mut().params.trainable[i] = trainable;
    }

    /// Whether a parameter is trainable.
    #[track_caller]
    pub fn is_trainable(&self, p: Param) -> bool {
        let i = self.param_index(p);
        self.inner.borrow().params.trainable[i]
    }

    /// Polyak averaging: `target = (1 - tau) target + tau source`, parameter by parameter
    /// (SAC's target networks). Checks every shape before changing anything.
    pub fn polyak(&self, target: &[Param], source: &[Param], tau: T) -> Result<()> {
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
        let pairs: Vec<(usize, usize)> = target
            .iter()
            .zip(source)
            .map(|(&t, &s)| (self.param_index(t), self.param_index(s)))
            .collect();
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
            for (x, &y) in tv.iter_mut().zip(&ps.values[s]) {
                *x = keep * *x + tau * y;
            }
            ps.values[t] = tv;
        }
        Ok(())
    }

    /// Copies the values of `params` into a serialisable snapshot (a checkpoint).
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
        let idx: Vec<usize> = params.iter().map(|&p| self.param_index(p)).collect();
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

    // ----- backward ---------------------------------------------------------------------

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
        for i in (0..=root).rev() {
            if !inner.has_grad[i] || !inner.requires_grad[i] {
                continue;
            }
            let g = std::mem::take(&mut inner.grads[i]);
            backward_node(inner, i, &g);
            inner.grads[i] = g;
        }
        Ok(())
    }

    /// Scans every recorded value and reports the first NaN or infinity, with the op that
    /// produced it. `None` when everything is finite.
    pub fn find_non_finite(&self) -> Option<AutodiffError> {
        first_non_finite(&self.inner.borrow())
    }

    /// Reports the first parameter among `params` whose gradient holds a NaN or infinity.
    pub fn check_grads_finite(&self, params: &[Param]) -> Result<()> {
        let inner = self.inner.borrow();
        for &p in params {
            let i = self.param_index(p);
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

/// Drops nodes from `n_ops` on (their buffers stay for reuse) and links from `n_links` on.
fn truncate<T>(inner: &mut Inner<T>, n_ops: usize, n_links: usize) {
    inner.ops.truncate(n_ops);
    inner.shapes.truncate(n_ops);
    inner.requires_grad.truncate(n_ops);
    inner.stamps.truncate(n_ops);
    inner.links.truncate(n_links);
    inner.coeffs.truncate(n_links);
}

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

/// Propagates the gradient `g` of node `i` to its inputs: the one backward match.
fn backward_node<T: Scalar>(inner: &mut Inner<T>, i: NodeId, g: &[T]) {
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
                let (dst, first) = sink.target(ops, shapes, a);
                if ta {
                    // A stored [k, m]: dA = op(B) g^T.
                    T::gemm(
                        dst,
                        !first,
                        val.get(b),
                        sb,
                        tb,
                        g,
                        out_shape,
                        true,
                        T::ONE,
                        threads,
                    );
                } else {
                    // dA = g op(B)^T.
                    T::gemm(
                        dst,
                        !first,
                        g,
                        out_shape,
                        false,
                        val.get(b),
                        sb,
                        !tb,
                        T::ONE,
                        threads,
                    );
                }
            }
            if rg[b] {
                let (dst, first) = sink.target(ops, shapes, b);
                if tb {
                    // B stored [n, k]: dB = g^T op(A).
                    T::gemm(
                        dst,
                        !first,
                        g,
                        out_shape,
                        true,
                        val.get(a),
                        sa,
                        ta,
                        T::ONE,
                        threads,
                    );
                } else {
                    // dB = op(A)^T g.
                    T::gemm(
                        dst,
                        !first,
                        val.get(a),
                        sa,
                        !ta,
                        g,
                        out_shape,
                        false,
                        T::ONE,
                        threads,
                    );
                }
            }
        }
        Op::Linear { x, w, b } => {
            let (sx, sw) = (shapes[x], shapes[w]);
            if rg[x] {
                let (dst, first) = sink.target(ops, shapes, x);
                T::gemm(
                    dst,
                    !first,
                    g,
                    out_shape,
                    false,
                    val.get(w),
                    sw,
                    true,
                    T::ONE,
                    threads,
                );
            }
            if rg[w] {
                let (dst, first) = sink.target(ops, shapes, w);
                T::gemm(
                    dst,
                    !first,
                    val.get(x),
                    sx,
                    true,
                    g,
                    out_shape,
                    false,
                    T::ONE,
                    threads,
                );
            }
            if rg[b] {
                let (dst, first) = sink.target(ops, shapes, b);
                if first {
                    dst.fill(T::ZERO);
                }
                for row in g.chunks_exact(out_shape.1) {
                    for (d, &v) in dst.iter_mut().zip(row) {
                        *d += v;
                    }
                }
            }
        }
        Op::Binary { kind, a, b } => {
            let (va, vb) = (val.get(a), val.get(b));
            let (sa, sb) = (shapes[a], shapes[b]);
            if rg[a] {
                let (dst, first) = sink.target(ops, shapes, a);
                kernels::binary_grad_lhs(kind, dst, first, sa, g, out_shape, va, sa, vb, sb);
            }
            if rg[b] {
                let (dst, first) = sink.target(ops, shapes, b);
                kernels::binary_grad_rhs(kind, dst, first, sb, g, out_shape, va, sa, vb, sb);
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
                kernels::accumulate(dst, first, |k| g[k] * scale);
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
                    kernels::accumulate(dst, first, |j| g[j] * c);
                }
            }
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

// ----- checkpoints ---------------------------------------------------------------------------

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
    /// Values, row-major.
    pub data: Vec<T>,
}

impl<T: Scalar> ParamSnapshot<T> {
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
