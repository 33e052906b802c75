//! # dynode-autodiff
//!
//! Reverse-mode automatic differentiation over dense 2-D tensors (`[batch, features]`,
//! row-major), with matrix products by [faer](https://docs.rs/faer). Small and fast on the
//! shapes of neural ODE and RL training (batch 64–256, widths 1–1024).
//!
//! - A [`Tape`] records ops on [`Var`] tensors (one op enum, one backward match; creation
//!   order is the topological order, so backward is one reverse sweep of any depth).
//!   Parameters ([`Param`]) persist in the tape; [`Tape::reset`] clears the step's nodes and
//!   keeps their buffers, so a steady training loop allocates nothing.
//! - Gradients are computed only for nodes that lead to a trainable parameter;
//!   [`Tape::no_grad`] evaluates without recording anything.
//! - Ops: matmul (also with either operand transposed, no copies), `+ - * /` with row,
//!   column and scalar broadcasting, scalar operands, neg, exp, ln, sqrt, square, abs, tanh,
//!   sigmoid, relu, elu, silu, softplus, clamp, minimum/maximum, sums and means (all, over
//!   rows, over columns), concat and slice along either axis, [`Tape::lin_comb`] (a fused
//!   `y + Σ cᵢ kᵢ` for ODE solvers), detach.
//! - Modules [`Linear`] and [`Mlp`] with [`Init`]ialisers (PyTorch default, orthogonal,
//!   Xavier); optimisers [`Adam`] and [`Sgd`], [`clip_grad_norm`], Polyak averaging
//!   ([`Tape::polyak`]); versioned serde checkpoints ([`ParamSnapshot`]).
//! - [`gradcheck`]: finite differences in `f64`, used to test every op.
//! - Element types `f32` (the default) and `f64` ([`Scalar`]).
//! - Threads: [`Tape::set_matmul_threads`] splits the large products over rayon's pool, from
//!   the size at which splitting pays on this machine, measured once per process
//!   ([`ParallelPlan`]); results are bitwise the same for every thread count.
//!
//! Shape errors panic with the op's name and both shapes (the `try_*` variants return them as
//! [`AutodiffError`]); a non-finite loss makes [`Tape::backward`] fail with the op that first
//! produced a NaN or infinity, and optimisers refuse non-finite gradients.
//!
//! ## Example: fit a small MLP to `sin`
//!
//! ```
//! use dynode_autodiff::{Activation, Adam, AdamConfig, Mlp, MlpConfig, Module, Tape};
//! use rand::SeedableRng;
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let mut tape = Tape::<f32>::new();
//! let config = MlpConfig::new(1, &[32, 32], 1, Activation::Tanh, Activation::Identity);
//! let mlp = Mlp::new(&tape, "mlp", &config, &mut rng);
//! let mut adam = Adam::new(&tape, mlp.params(), AdamConfig::with_lr(1e-2));
//!
//! let xs: Vec<f32> = (0..64).map(|i| -3.0 + 6.0 * i as f32 / 63.0).collect();
//! let ys: Vec<f32> = xs.iter().map(|x| x.sin()).collect();
//! let mut loss_value = f32::INFINITY;
//! for _ in 0..500 {
//!     tape.reset();
//!     let x = tape.constant(&xs, 64, 1);
//!     let y = tape.constant(&ys, 64, 1);
//!     let loss = (mlp.forward(x) - y).square().mean();
//!     loss_value = loss.item();
//!     tape.backward(loss).unwrap();
//!     adam.step(&tape).unwrap();
//! }
//! assert!(loss_value < 1e-2, "mse {loss_value}");
//!
//! // Inference records nothing on the tape.
//! let before = tape.len();
//! let pred = tape.no_grad(|| mlp.forward(tape.constant(&[0.5], 1, 1)).item());
//! assert!((pred - 0.5f32.sin()).abs() < 0.1);
//! assert_eq!(tape.len(), before);
//! ```

// Reading order of the core: `op` (what a node is), `tape` (recording nodes, parameters),
// `var` (the tensor handle and the ops that record nodes), `backprop` (the backward pass),
// `snapshot` (checkpoints); `kernels` holds the elementwise loops both passes share.
mod arrays;
mod backprop;
mod error;
mod gradcheck;
mod init;
mod kernels;
mod nn;
mod op;
mod optim;
mod parallel;
#[cfg(feature = "safetensors")]
pub mod safetensors;
mod scalar;
mod simd;
mod snapshot;
mod tape;
mod var;

pub use arrays::{ArrayData, Arrays, Element, NamedArray};
pub use error::{AutodiffError, Result};
pub use gradcheck::{GradcheckConfig, GradcheckReport, gradcheck};
pub use init::Init;
pub use nn::{Activation, Linear, Mlp, MlpConfig, Module};
pub use optim::{Adam, AdamConfig, AdamState, Sgd, clip_grad_norm};
pub use parallel::{ParallelPlan, PlanSource, Rung};
pub use scalar::Scalar;
pub use simd::{SimdLevel, cpu_model, simd_level, with_simd_level};
pub use snapshot::{ParamRecord, ParamSnapshot, SNAPSHOT_VERSION};
pub use tape::{Param, Tape, TapeStats};
pub use var::Var;
