//! Errors of the autodiff crate: shape mismatches, non-finite values, checkpoint mismatches.

use thiserror::Error;

/// Everything that can go wrong in this crate, as a value (the panicking APIs format these).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AutodiffError {
    /// Two operands of an op do not fit together.
    #[error("{op}: shapes {lhs:?} and {rhs:?} do not fit ({why})")]
    ShapeMismatch {
        /// The op's name, e.g. `"matmul"`.
        op: &'static str,
        /// Shape `(rows, cols)` of the first operand.
        lhs: (usize, usize),
        /// Shape of the second operand.
        rhs: (usize, usize),
        /// What was expected.
        why: String,
    },
    /// An argument is out of range (slice bounds, empty concat, data length, ...).
    #[error("{op}: {why}")]
    InvalidArgument {
        /// The op's name.
        op: &'static str,
        /// What is wrong.
        why: String,
    },
    /// A value or gradient is NaN or infinite.
    #[error("non-finite {what} produced by op `{op}` (node {node}, shape {shape:?})")]
    NonFinite {
        /// `"value"`, `"loss"` or `"gradient of parameter NAME"`.
        what: String,
        /// The op that first produced a non-finite number.
        op: &'static str,
        /// Index of that node on the tape.
        node: usize,
        /// Its shape.
        shape: (usize, usize),
    },
    /// `backward` was called on something that is not a usable loss.
    #[error("backward: {0}")]
    NotALoss(String),
    /// A parameter checkpoint does not match the parameters it is loaded into.
    #[error("checkpoint mismatch: {0}")]
    Checkpoint(String),
    /// Bytes that are not a valid array file (safetensors, or values of an element type).
    #[error("array file: {0}")]
    ArrayFile(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = AutodiffError> = std::result::Result<T, E>;
