//! The op vocabulary: [`Op`], what each node on the tape is, holding its inputs' node ids
//! and whatever else backward needs of it (values and shapes live on the tape, not here).
//!
//! Read this first: `tape.rs` records one `Op` per node, `var.rs` has the methods that record
//! each one, and `backprop.rs` has one backward arm per variant.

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
///
/// Small and `Copy`, so the tape is a plain `Vec<Op<T>>`: inputs are node ids of earlier
/// nodes, and ops with a variable number of inputs point into the tape's `links` (and
/// `coeffs`) instead of owning a list.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Op<T> {
    /// Data given by the user (or a detached copy): a leaf, no gradient.
    Constant,
    /// A leaf reading parameter `p`'s storage directly (no copy); its gradient goes straight
    /// into the parameter's.
    Param(u32),
    /// `op(a) op(b)`, `op` = transpose when the flag is set (no transposed copies); backward
    /// reads the flags to pick each input's gradient product.
    MatMul {
        a: NodeId,
        b: NodeId,
        ta: bool,
        tb: bool,
    },
    /// `x W + b`: a fully connected layer in one node (`b` is a `[1, out]` row), so no
    /// intermediate `x W` tensor is stored.
    Linear { x: NodeId, w: NodeId, b: NodeId },
    /// `act(x W + b)`: a layer and its activation in one node, for activations whose
    /// derivative is a function of their output (relu, tanh, sigmoid, elu), so only the output
    /// is stored; forward adds the bias and applies `act` in one pass after the product,
    /// backward forms `g · act'(y)` and the bias gradient in one pass before the products.
    LinearAct {
        x: NodeId,
        w: NodeId,
        b: NodeId,
        act: Unary,
    },
    /// `a kind b` elementwise, broadcasting a row, column or scalar; backward sums the
    /// gradient back down to each input's shape (read from the tape).
    Binary { kind: Binary, a: NodeId, b: NodeId },
    /// `kind(x)` elementwise; backward reads both `x` and this node's value (e.g. `exp`,
    /// `tanh` and `sigmoid` differentiate through their output).
    Unary { kind: Unary, x: NodeId },
    /// SiLU `x · s` with `s = sigmoid(x)` a node of its own (no gradient of its own): backward
    /// reads the forward's `s` instead of recomputing it (an `exp` and a division per
    /// element), at one more stored tensor; the same operations as [`Unary::Silu`], so the
    /// same bits. Pushed only where `x` needs a gradient.
    Silu { x: NodeId, s: NodeId },
    /// `scale * x + shift` (neg, scalar add/sub/mul/div); backward needs only `scale`.
    Affine { x: NodeId, scale: T },
    /// `x` clamped into `[lo, hi]`; backward passes the gradient where `lo <= x <= hi`.
    Clamp { x: NodeId, lo: T, hi: T },
    /// Sum (or mean, when `mean`) of `x` over `over`; backward spreads the gradient back over
    /// the reduced dimension, scaled by `1 / n` for a mean.
    Reduce { x: NodeId, over: Over, mean: bool },
    /// Inputs side by side along the columns; they are `links[start..start + len]`.
    ConcatCols { start: usize, len: usize },
    /// Inputs stacked along the rows; they are `links[start..start + len]`.
    ConcatRows { start: usize, len: usize },
    /// Columns `first..first + out cols` of `x` (the width is this node's shape).
    SliceCols { x: NodeId, first: usize },
    /// Rows `first..first + out rows` of `x`.
    SliceRows { x: NodeId, first: usize },
    /// `links[start] + Σ coeffs[k] links[k]` for `k` in `start+1..start+len` (a Runge-Kutta
    /// stage or step in one node).
    LinComb { start: usize, len: usize },
}

impl<T> Op<T> {
    /// The op's name, as used in error messages.
    pub(crate) fn name(&self) -> &'static str {
        match self {
            Op::Constant => "constant",
            Op::Param(_) => "parameter",
            Op::MatMul { .. } => "matmul",
            Op::Linear { .. } => "linear",
            Op::LinearAct { .. } => "linear + activation",
            Op::Silu { .. } => "silu",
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
