//! The elementwise loops behind the ops: forward values, input gradients, broadcasting.
//!
//! Written as plain slice loops over contiguous row-major data so the compiler vectorises
//! them; broadcasting has fast paths for the shapes that matter (same shape, a `[1, c]` bias
//! row, a `[1, 1]` scalar) and a general strided path. Every entry point is a
//! [`simd_kernel!`]: compiled for each SIMD level and dispatched at run time (`simd.rs`), with
//! the same bits at every level.

use crate::op::{Binary, Unary};
use crate::scalar::Scalar;
use crate::simd::simd_kernel;

/// `dst[k] = f(k)` when `first` (the gradient's first contribution), else `dst[k] += f(k)`.
#[inline(always)]
pub(crate) fn accumulate<T: Scalar>(dst: &mut [T], first: bool, f: impl Fn(usize) -> T) {
    if first {
        for (k, d) in dst.iter_mut().enumerate() {
            *d = f(k);
        }
    } else {
        for (k, d) in dst.iter_mut().enumerate() {
            *d += f(k);
        }
    }
}

simd_kernel! {
    /// True when no element is NaN or infinite.
    pub(crate) fn all_finite[T: Scalar](x: &[T]) -> bool {
        // 0 * x is 0 for finite x and NaN otherwise; summing keeps the loop branch-free, and
        // 16 independent sums (any order gives the same verdict) let it vectorise.
        const LANES: usize = 16;
        let mut acc = [T::ZERO; LANES];
        let chunks = x.chunks_exact(LANES);
        let tail = chunks.remainder();
        for c in chunks {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a += T::ZERO * v;
            }
        }
        for (a, &v) in acc.iter_mut().zip(tail) {
            *a += T::ZERO * v;
        }
        acc.iter().all(|&a| a == T::ZERO)
    }
}

simd_kernel! {
    /// `dst = c · g` (first contribution) or `dst += c · g`: the gradient of scalar ops and of
    /// `lin_comb` terms.
    pub(crate) fn scaled_accumulate[T: Scalar](dst: &mut [T], first: bool, g: &[T], c: T) {
        accumulate(dst, first, |k| g[k] * c);
    }
}

simd_kernel! {
    /// `out += c · x`: one term of a `lin_comb`.
    pub(crate) fn add_scaled[T: Scalar](out: &mut [T], c: T, x: &[T]) {
        for (o, &v) in out.iter_mut().zip(x) {
            *o += c * v;
        }
    }
}

simd_kernel! {
    /// `out = scale · x + shift`.
    pub(crate) fn affine_forward[T: Scalar](out: &mut [T], x: &[T], scale: T, shift: T) {
        for (o, &v) in out.iter_mut().zip(x) {
            *o = scale * v + shift;
        }
    }
}

simd_kernel! {
    /// `dst[j] += Σ_rows g[row, j]` over the rows of `g` (`cols` wide), in row order: a bias
    /// gradient.
    pub(crate) fn add_row_sums[T: Scalar](dst: &mut [T], g: &[T], cols: usize) {
        for row in g.chunks_exact(cols) {
            for (d, &v) in dst.iter_mut().zip(row) {
                *d += v;
            }
        }
    }
}

/// Result shape of broadcasting `a` with `b`: each dimension equal, or 1 on one side.
pub(crate) fn broadcast_shape(a: (usize, usize), b: (usize, usize)) -> Option<(usize, usize)> {
    let dim = |x: usize, y: usize| {
        if x == y || y == 1 {
            Some(x)
        } else if x == 1 {
            Some(y)
        } else {
            None
        }
    };
    Some((dim(a.0, b.0)?, dim(a.1, b.1)?))
}

/// Offset of element `(i, j)` of the broadcast result in an operand of shape `s`.
#[inline(always)]
fn at(s: (usize, usize), i: usize, j: usize) -> usize {
    (if s.0 == 1 { 0 } else { i * s.1 }) + if s.1 == 1 { 0 } else { j }
}

#[inline(always)]
fn apply<T: Scalar>(kind: Binary, x: T, y: T) -> T {
    match kind {
        Binary::Add => x + y,
        Binary::Sub => x - y,
        Binary::Mul => x * y,
        Binary::Div => x / y,
        // NaN-propagating (`f32::min` would return the other operand): a NaN is never hidden
        // (`x + y` is NaN when either is; an infinity alone takes the plain branch).
        Binary::Min | Binary::Max if x.partial_cmp(&y).is_none() => x + y,
        Binary::Min => x.min(y),
        Binary::Max => x.max(y),
    }
}

simd_kernel! {
    /// Forward of a broadcasting binary op into `out` of shape `so`.
    pub(crate) fn binary_forward[T: Scalar](
        kind: Binary,
        out: &mut [T],
        so: (usize, usize),
        a: &[T],
        sa: (usize, usize),
        b: &[T],
        sb: (usize, usize),
    ) {
        macro_rules! run {
            ($f:expr) => {{
                let f = $f;
                if sa == so && sb == so {
                    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                        *o = f(x, y);
                    }
                } else if sa == so && sb == (1, so.1) {
                    for (orow, arow) in out.chunks_exact_mut(so.1).zip(a.chunks_exact(so.1)) {
                        for ((o, &x), &y) in orow.iter_mut().zip(arow).zip(b) {
                            *o = f(x, y);
                        }
                    }
                } else if sa == so && sb == (1, 1) {
                    let y = b[0];
                    for (o, &x) in out.iter_mut().zip(a) {
                        *o = f(x, y);
                    }
                } else {
                    for i in 0..so.0 {
                        for j in 0..so.1 {
                            out[i * so.1 + j] = f(a[at(sa, i, j)], b[at(sb, i, j)]);
                        }
                    }
                }
            }};
        }
        match kind {
            Binary::Add => run!(|x: T, y: T| x + y),
            Binary::Sub => run!(|x: T, y: T| x - y),
            Binary::Mul => run!(|x: T, y: T| x * y),
            Binary::Div => run!(|x: T, y: T| x / y),
            Binary::Min => run!(|x: T, y: T| apply(Binary::Min, x, y)),
            Binary::Max => run!(|x: T, y: T| apply(Binary::Max, x, y)),
        }
    }
}

/// Adds `f(i, j)` for every element of the broadcast result into `dst` of shape `sd`,
/// summing over the broadcast dimensions.
#[inline(always)]
fn reduce_into<T: Scalar>(
    dst: &mut [T],
    first: bool,
    sd: (usize, usize),
    so: (usize, usize),
    f: impl Fn(usize, usize, usize) -> T,
) {
    if sd == so {
        let c = so.1;
        accumulate(dst, first, |k| f(k / c, k % c, k));
        return;
    }
    if first {
        dst.fill(T::ZERO);
    }
    if sd == (1, so.1) {
        for i in 0..so.0 {
            for j in 0..so.1 {
                dst[j] += f(i, j, i * so.1 + j);
            }
        }
    } else {
        for i in 0..so.0 {
            for j in 0..so.1 {
                dst[at(sd, i, j)] += f(i, j, i * so.1 + j);
            }
        }
    }
}

/// Values with their shape (row-major).
pub(crate) type Shaped<'a, T> = (&'a [T], (usize, usize));

/// Gradient of a binary op with respect to its left (`wrt_rhs` false) or right operand, added
/// into `dst` (shape `sd`). Ties of min/max send the gradient to the left operand only.
pub(crate) fn binary_grad<T: Scalar>(
    wrt_rhs: bool,
    kind: Binary,
    (dst, first): (&mut [T], bool),
    sd: (usize, usize),
    (g, so): Shaped<'_, T>,
    (a, sa): Shaped<'_, T>,
    (b, sb): Shaped<'_, T>,
) {
    binary_grad_at(wrt_rhs, kind, dst, first, sd, g, so, a, sa, b, sb)
}

simd_kernel! {
    fn binary_grad_at[T: Scalar](
        wrt_rhs: bool,
        kind: Binary,
        dst: &mut [T],
        first: bool,
        sd: (usize, usize),
        g: &[T],
        so: (usize, usize),
        a: &[T],
        sa: (usize, usize),
        b: &[T],
        sb: (usize, usize),
    ) {
        if !wrt_rhs {
            let same = sa == so && sb == so;
            match kind {
                Binary::Add | Binary::Sub => reduce_into(dst, first, sd, so, |_, _, k| g[k]),
                Binary::Mul if same => accumulate(dst, first, |k| g[k] * b[k]),
                Binary::Mul => reduce_into(dst, first, sd, so, |i, j, k| g[k] * b[at(sb, i, j)]),
                Binary::Div => reduce_into(dst, first, sd, so, |i, j, k| g[k] / b[at(sb, i, j)]),
                Binary::Min => reduce_into(dst, first, sd, so, |i, j, k| {
                    if a[at(sa, i, j)] <= b[at(sb, i, j)] {
                        g[k]
                    } else {
                        T::ZERO
                    }
                }),
                Binary::Max => reduce_into(dst, first, sd, so, |i, j, k| {
                    if a[at(sa, i, j)] >= b[at(sb, i, j)] {
                        g[k]
                    } else {
                        T::ZERO
                    }
                }),
            }
        } else {
            let same = sa == so && sb == so;
            match kind {
                Binary::Add => reduce_into(dst, first, sd, so, |_, _, k| g[k]),
                Binary::Sub => reduce_into(dst, first, sd, so, |_, _, k| -g[k]),
                Binary::Mul if same => accumulate(dst, first, |k| g[k] * a[k]),
                Binary::Mul => reduce_into(dst, first, sd, so, |i, j, k| g[k] * a[at(sa, i, j)]),
                Binary::Div => reduce_into(dst, first, sd, so, |i, j, k| {
                    let y = b[at(sb, i, j)];
                    -g[k] * a[at(sa, i, j)] / (y * y)
                }),
                Binary::Min => reduce_into(dst, first, sd, so, |i, j, k| {
                    if a[at(sa, i, j)] <= b[at(sb, i, j)] {
                        T::ZERO
                    } else {
                        g[k]
                    }
                }),
                Binary::Max => reduce_into(dst, first, sd, so, |i, j, k| {
                    if a[at(sa, i, j)] >= b[at(sb, i, j)] {
                        T::ZERO
                    } else {
                        g[k]
                    }
                }),
            }
        }
    }
}

#[inline(always)]
fn sigmoid<T: Scalar>(x: T) -> T {
    T::ONE / (T::ONE + (-x).exp())
}

simd_kernel! {
    /// Forward of an elementwise function.
    pub(crate) fn unary_forward[T: Scalar](kind: Unary, out: &mut [T], x: &[T]) {
        macro_rules! map {
            ($f:expr) => {{
                let f = $f;
                for (o, &v) in out.iter_mut().zip(x) {
                    *o = f(v);
                }
            }};
        }
        match kind {
            Unary::Exp => map!(|v: T| v.exp()),
            Unary::Log => map!(|v: T| v.ln()),
            Unary::Sqrt => map!(|v: T| v.sqrt()),
            Unary::Square => map!(|v: T| v * v),
            Unary::Abs => map!(|v: T| v.abs()),
            Unary::Tanh => map!(|v: T| v.tanh()),
            Unary::Sigmoid => map!(|v: T| sigmoid(v)),
            // `v <= 0` is false for a NaN, which so passes ReLU and ELU as a NaN.
            Unary::Relu => map!(|v: T| if v <= T::ZERO { T::ZERO } else { v }),
            Unary::Elu => map!(|v: T| {
                // exp of min(v, 0): no overflow for large v, and the select stays branch-free.
                let e = (if v < T::ZERO { v } else { T::ZERO }).exp() - T::ONE;
                if v <= T::ZERO { e } else { v }
            }),
            Unary::Silu => map!(|v: T| v * sigmoid(v)),
            Unary::Softplus => map!(|v: T| {
                // max(v, 0) + ln(1 + e^-|v|): stable for any v.
                let m = if v > T::ZERO { v } else { T::ZERO };
                m + (-v.abs()).exp().ln_1p()
            }),
        }
    }
}

/// `dst = f(g, x, y)` (first contribution) or `dst += f(g, x, y)`, zipped so the loop
/// has no bounds checks and vectorises.
#[inline(always)]
fn accumulate3<T: Scalar>(
    dst: &mut [T],
    first: bool,
    g: &[T],
    x: &[T],
    y: &[T],
    f: impl Fn(T, T, T) -> T,
) {
    let it = dst.iter_mut().zip(g).zip(x).zip(y);
    if first {
        for (((d, &g), &x), &y) in it {
            *d = f(g, x, y);
        }
    } else {
        for (((d, &g), &x), &y) in it {
            *d += f(g, x, y);
        }
    }
}

simd_kernel! {
    /// Gradient of an elementwise function, from input `x` and output `y`, added into `dst`.
    pub(crate) fn unary_grad[T: Scalar](
        kind: Unary,
        dst: &mut [T],
        first: bool,
        g: &[T],
        x: &[T],
        y: &[T],
    ) {
        let (zero, one) = (T::ZERO, T::ONE);
        let two = T::from_f64(2.0);
        let half = T::from_f64(0.5);
        match kind {
            Unary::Exp => accumulate3(dst, first, g, x, y, |g, _, y| g * y),
            Unary::Log => accumulate3(dst, first, g, x, y, |g, x, _| g / x),
            Unary::Sqrt => accumulate3(dst, first, g, x, y, |g, _, y| g * half / y),
            Unary::Square => accumulate3(dst, first, g, x, y, |g, x, _| g * two * x),
            Unary::Abs => accumulate3(dst, first, g, x, y, |g, x, _| {
                if x > zero {
                    g
                } else if x < zero {
                    -g
                } else {
                    zero
                }
            }),
            Unary::Tanh => accumulate3(dst, first, g, x, y, |g, _, y| g * (one - y * y)),
            Unary::Sigmoid => accumulate3(dst, first, g, x, y, |g, _, y| g * y * (one - y)),
            Unary::Relu => accumulate3(
                dst,
                first,
                g,
                x,
                y,
                |g, x, _| if x > zero { g } else { zero },
            ),
            Unary::Elu => accumulate3(dst, first, g, x, y, |g, x, y| {
                if x > zero { g } else { g * (y + one) }
            }),
            Unary::Silu => accumulate3(dst, first, g, x, y, |g, x, _| {
                silu_derivative(g, x, sigmoid(x))
            }),
            Unary::Softplus => accumulate3(dst, first, g, x, y, |g, x, _| g * sigmoid(x)),
        }
    }
}

/// `g · silu'(x)` from `s = sigmoid(x)`: one expression for [`unary_grad`] (which recomputes
/// `s`) and [`silu_grad`] (which reads the forward's), so both give the same bits.
#[inline(always)]
fn silu_derivative<T: Scalar>(g: T, x: T, s: T) -> T {
    g * s * (T::ONE + x * (T::ONE - s))
}

simd_kernel! {
    /// Gradient of SiLU added into `dst`, from its input `x` and the forward's `s =
    /// sigmoid(x)` (an `Op::Silu` node): no `exp` in the backward pass.
    pub(crate) fn silu_grad[T: Scalar](dst: &mut [T], first: bool, g: &[T], x: &[T], s: &[T]) {
        accumulate3(dst, first, g, x, s, silu_derivative);
    }
}

/// Whether a `LinearAct` node can fuse activation `kind`: its derivative must be a function of
/// the activation's output alone, so the pre-activation need not be stored.
pub(crate) fn fuses_from_output(kind: Unary) -> bool {
    matches!(
        kind,
        Unary::Relu | Unary::Tanh | Unary::Sigmoid | Unary::Elu
    )
}

simd_kernel! {
    /// `out = act(out + bias)` row by row (`bias` is one row): the output pass of a fused
    /// layer, after the product wrote `x · W` into `out`. The same operations as the separate
    /// bias add then [`unary_forward`], so the same bits.
    pub(crate) fn bias_act_forward[T: Scalar](out: &mut [T], bias: &[T], kind: Unary) {
        macro_rules! map {
            ($f:expr) => {{
                let f = $f;
                for row in out.chunks_exact_mut(bias.len()) {
                    for (o, &c) in row.iter_mut().zip(bias) {
                        *o = f(*o + c);
                    }
                }
            }};
        }
        let zero = T::ZERO;
        match kind {
            Unary::Relu => map!(|v: T| if v <= zero { zero } else { v }),
            Unary::Tanh => map!(|v: T| v.tanh()),
            Unary::Sigmoid => map!(|v: T| sigmoid(v)),
            Unary::Elu => map!(|v: T| {
                let e = (if v < zero { v } else { zero }).exp() - T::ONE;
                if v <= zero { e } else { v }
            }),
            other => unreachable!("{other:?} is not fused (fuses_from_output)"),
        }
    }
}

simd_kernel! {
    /// Backward of a fused layer's activation in one pass: `dz = g · act'(y)` from the output
    /// `y`, and `bias_grad += Σ_rows dz` when the bias trains. The same per-element operations
    /// (in the same order) as [`unary_grad`] then the bias's row sums, so the same bits.
    pub(crate) fn act_grad_bias[T: Scalar](
        dz: &mut [T],
        g: &[T],
        y: &[T],
        kind: Unary,
        bias_grad: Option<&mut [T]>,
        cols: usize,
    ) {
        macro_rules! run {
            ($f:expr) => {{
                let f = $f;
                let rows = dz.chunks_exact_mut(cols).zip(g.chunks_exact(cols)).zip(y.chunks_exact(cols));
                match bias_grad {
                    Some(bg) => {
                        for ((d, g), y) in rows {
                            for (((d, &g), &y), b) in d.iter_mut().zip(g).zip(y).zip(bg.iter_mut()) {
                                let v = f(g, y);
                                *d = v;
                                *b += v;
                            }
                        }
                    }
                    None => {
                        for ((d, g), y) in rows {
                            for ((d, &g), &y) in d.iter_mut().zip(g).zip(y) {
                                *d = f(g, y);
                            }
                        }
                    }
                }
            }};
        }
        let (zero, one) = (T::ZERO, T::ONE);
        match kind {
            // y > 0 exactly when the pre-activation is > 0 (relu, and elu since e^x - 1 <= 0
            // for x <= 0), so these select as `unary_grad` does on the input.
            Unary::Relu => run!(|g: T, y: T| if y > zero { g } else { zero }),
            Unary::Elu => run!(|g: T, y: T| if y > zero { g } else { g * (y + one) }),
            Unary::Tanh => run!(|g: T, y: T| g * (one - y * y)),
            Unary::Sigmoid => run!(|g: T, y: T| g * y * (one - y)),
            other => unreachable!("{other:?} is not fused (fuses_from_output)"),
        }
    }
}

simd_kernel! {
    /// One Adam update of a parameter, in one pass: optional decoupled decay `w *= decay`,
    /// L2 term `g + l2 · w`, both moments, the step, and the gradient zeroed. Per element the
    /// same operations in the same order as the separate passes it replaces.
    pub(crate) fn adam_update[T: Scalar](
        w: &mut [T],
        g: &mut [T],
        m: &mut [T],
        v: &mut [T],
        hyper: &AdamHyper<T>,
    ) {
        let h = *hyper;
        let step = |w: &mut T, g: &mut T, m: &mut T, v: &mut T, wi: T| {
            let gi = *g + h.l2 * wi;
            *m = h.b1 * *m + h.one_b1 * gi;
            *v = h.b2 * *v + h.one_b2 * gi * gi;
            let denom = v.sqrt() / h.bc2_sqrt + h.eps;
            *w = wi - h.step_size * *m / denom;
            *g = T::ZERO;
        };
        let it = w.iter_mut().zip(g.iter_mut()).zip(m.iter_mut()).zip(v.iter_mut());
        if h.decay_first {
            for (((w, g), m), v) in it {
                let wi = *w * h.decay;
                step(w, g, m, v, wi);
            }
        } else {
            for (((w, g), m), v) in it {
                let wi = *w;
                step(w, g, m, v, wi);
            }
        }
    }
}

/// Adam's per-step constants, converted to the element type once per step.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AdamHyper<T> {
    pub(crate) step_size: T,
    pub(crate) bc2_sqrt: T,
    pub(crate) b1: T,
    pub(crate) b2: T,
    pub(crate) one_b1: T,
    pub(crate) one_b2: T,
    pub(crate) eps: T,
    pub(crate) l2: T,
    /// Decoupled weight decay: `w *= decay` before the update.
    pub(crate) decay_first: bool,
    pub(crate) decay: T,
}

simd_kernel! {
    /// One SGD update in one pass (`b = mu b + g + wd w`, `w -= lr b`), gradient zeroed.
    pub(crate) fn sgd_update[T: Scalar](
        w: &mut [T],
        g: &mut [T],
        b: &mut [T],
        lr: T,
        mu: T,
        wd: T,
    ) {
        for ((w, g), b) in w.iter_mut().zip(g.iter_mut()).zip(b.iter_mut()) {
            let gi = *g + wd * *w;
            *b = mu * *b + gi;
            *w -= lr * *b;
            *g = T::ZERO;
        }
    }
}

simd_kernel! {
    /// Polyak averaging `target = keep · target + tau · source`.
    pub(crate) fn polyak_update[T: Scalar](target: &mut [T], source: &[T], keep: T, tau: T) {
        for (x, &y) in target.iter_mut().zip(source) {
            *x = keep * *x + tau * y;
        }
    }
}

simd_kernel! {
    /// `out += bias` row by row (`bias` is one row): a layer's output pass.
    pub(crate) fn add_bias[T: Scalar](out: &mut [T], bias: &[T]) {
        for row in out.chunks_exact_mut(bias.len()) {
            for (o, &c) in row.iter_mut().zip(bias) {
                *o += c;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! Every dispatched kernel at every SIMD level this machine has, against a plain scalar
    //! reference (one element at a time, `#[inline(never)]` so it stays scalar), bit for bit.

    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::simd::{SimdLevel, with_simd_level};

    const UNARY: [Unary; 11] = [
        Unary::Exp,
        Unary::Log,
        Unary::Sqrt,
        Unary::Square,
        Unary::Abs,
        Unary::Tanh,
        Unary::Sigmoid,
        Unary::Relu,
        Unary::Elu,
        Unary::Silu,
        Unary::Softplus,
    ];
    const BINARY: [Binary; 6] = [
        Binary::Add,
        Binary::Sub,
        Binary::Mul,
        Binary::Div,
        Binary::Min,
        Binary::Max,
    ];
    /// Odd sizes, so every level runs its vector body and a scalar tail.
    const ROWS: usize = 13;
    const COLS: usize = 37;

    /// Random values with the cases the kernels branch on: zeros, signs, large magnitudes
    /// (exp's overflow and underflow paths).
    fn data<T: Scalar>(n: usize, seed: u64) -> Vec<T> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| match i % 17 {
                0 => T::ZERO,
                1 => T::from_f64(rng.random_range(-120.0..120.0)),
                _ => T::from_f64(rng.random_range(-4.0..4.0)),
            })
            .collect()
    }

    fn positive<T: Scalar>(n: usize, seed: u64) -> Vec<T> {
        data::<T>(n, seed)
            .into_iter()
            .map(|v| v.abs() + T::from_f64(0.1))
            .collect()
    }

    fn same_bits<T: Scalar>(got: &[T], want: &[T], what: &str, level: SimdLevel) {
        assert_eq!(got.len(), want.len(), "{what} at {level}");
        for (k, (g, w)) in got.iter().zip(want).enumerate() {
            let equal = g.to_f64().to_bits() == w.to_f64().to_bits()
                || (g.to_f64().is_nan() && w.to_f64().is_nan());
            assert!(
                equal,
                "{what} at {level}: element {k}: {g} vs reference {w}"
            );
        }
    }

    #[inline(never)]
    fn ref_unary<T: Scalar>(kind: Unary, v: T) -> T {
        let mut out = [T::ZERO];
        with_simd_level(SimdLevel::Baseline, || unary_forward(kind, &mut out, &[v])).unwrap();
        out[0]
    }

    #[inline(never)]
    fn ref_unary_grad<T: Scalar>(kind: Unary, g: T, x: T, y: T) -> T {
        let mut out = [T::ZERO];
        with_simd_level(SimdLevel::Baseline, || {
            unary_grad(kind, &mut out, true, &[g], &[x], &[y])
        })
        .unwrap();
        out[0]
    }

    fn unary_kernels<T: Scalar>() {
        let x = data::<T>(ROWS * COLS, 1);
        let xp = positive::<T>(ROWS * COLS, 2);
        let g = data::<T>(ROWS * COLS, 3);
        let prior = data::<T>(ROWS * COLS, 4);
        for level in SimdLevel::available() {
            for kind in UNARY {
                let x = if matches!(kind, Unary::Log | Unary::Sqrt) {
                    &xp
                } else {
                    &x
                };
                let want: Vec<T> = x.iter().map(|&v| ref_unary(kind, v)).collect();
                let mut y = vec![T::ZERO; x.len()];
                with_simd_level(level, || unary_forward(kind, &mut y, x)).unwrap();
                same_bits(&y, &want, &format!("{kind:?} forward"), level);

                for first in [true, false] {
                    let want: Vec<T> = (0..x.len())
                        .map(|k| {
                            let d = ref_unary_grad(kind, g[k], x[k], y[k]);
                            if first { d } else { prior[k] + d }
                        })
                        .collect();
                    let mut dst = prior.clone();
                    with_simd_level(level, || unary_grad(kind, &mut dst, first, &g, x, &y))
                        .unwrap();
                    same_bits(
                        &dst,
                        &want,
                        &format!("{kind:?} grad (first {first})"),
                        level,
                    );
                }
            }
        }
    }

    #[test]
    fn unary_kernels_match_the_scalar_reference_at_every_level() {
        unary_kernels::<f32>();
        unary_kernels::<f64>();
    }

    /// SiLU as the tape records it with a gradient to form (a sigmoid node, the product, and
    /// `silu_grad` reading that sigmoid) against the one-node `Unary::Silu` reference: the
    /// same bits forward and backward.
    fn split_silu_kernels<T: Scalar>() {
        let x = data::<T>(ROWS * COLS, 11);
        let g = data::<T>(ROWS * COLS, 12);
        let prior = data::<T>(ROWS * COLS, 13);
        let shape = (ROWS, COLS);
        for level in SimdLevel::available() {
            let want_y: Vec<T> = x.iter().map(|&v| ref_unary(Unary::Silu, v)).collect();
            let (mut s, mut y) = (vec![T::ZERO; x.len()], vec![T::ZERO; x.len()]);
            with_simd_level(level, || {
                unary_forward(Unary::Sigmoid, &mut s, &x);
                binary_forward(Binary::Mul, &mut y, shape, &x, shape, &s, shape);
            })
            .unwrap();
            same_bits(&y, &want_y, "split SiLU forward", level);
            for first in [true, false] {
                let want: Vec<T> = (0..x.len())
                    .map(|k| {
                        let d = ref_unary_grad(Unary::Silu, g[k], x[k], y[k]);
                        if first { d } else { prior[k] + d }
                    })
                    .collect();
                let mut dst = prior.clone();
                with_simd_level(level, || silu_grad(&mut dst, first, &g, &x, &s)).unwrap();
                same_bits(&dst, &want, &format!("silu_grad (first {first})"), level);
            }
        }
    }

    #[test]
    fn split_silu_matches_the_one_node_silu_at_every_level() {
        split_silu_kernels::<f32>();
        split_silu_kernels::<f64>();
    }

    /// The fused layer passes against the separate ones (bias add, `unary_forward`,
    /// `unary_grad` on the pre-activation, bias row sums): the same bits.
    fn fused_layer_kernels<T: Scalar>() {
        let xw = data::<T>(ROWS * COLS, 5);
        let bias = data::<T>(COLS, 6);
        let g = data::<T>(ROWS * COLS, 7);
        let prior_bias = data::<T>(COLS, 8);
        for level in SimdLevel::available() {
            for kind in UNARY.into_iter().filter(|&k| fuses_from_output(k)) {
                let z: Vec<T> = (0..xw.len()).map(|k| xw[k] + bias[k % COLS]).collect();
                let want_y: Vec<T> = z.iter().map(|&v| ref_unary(kind, v)).collect();
                let mut y = xw.clone();
                with_simd_level(level, || bias_act_forward(&mut y, &bias, kind)).unwrap();
                same_bits(&y, &want_y, &format!("{kind:?} fused forward"), level);

                let want_dz: Vec<T> = (0..z.len())
                    .map(|k| ref_unary_grad(kind, g[k], z[k], y[k]))
                    .collect();
                let mut want_bias = prior_bias.clone();
                for row in want_dz.chunks_exact(COLS) {
                    for (b, &v) in want_bias.iter_mut().zip(row) {
                        *b += v;
                    }
                }
                let mut dz = vec![T::ZERO; z.len()];
                let mut bg = prior_bias.clone();
                with_simd_level(level, || {
                    act_grad_bias(&mut dz, &g, &y, kind, Some(&mut bg), COLS)
                })
                .unwrap();
                same_bits(&dz, &want_dz, &format!("{kind:?} fused backward"), level);
                same_bits(&bg, &want_bias, &format!("{kind:?} fused bias grad"), level);
                let mut dz2 = vec![T::ZERO; z.len()];
                with_simd_level(level, || act_grad_bias(&mut dz2, &g, &y, kind, None, COLS))
                    .unwrap();
                same_bits(
                    &dz2,
                    &want_dz,
                    &format!("{kind:?} fused backward, no bias"),
                    level,
                );
            }
            let mut out = xw.clone();
            with_simd_level(level, || add_bias(&mut out, &bias)).unwrap();
            let want: Vec<T> = (0..xw.len()).map(|k| xw[k] + bias[k % COLS]).collect();
            same_bits(&out, &want, "add_bias", level);
        }
    }

    #[test]
    fn fused_layer_kernels_match_the_separate_passes_at_every_level() {
        fused_layer_kernels::<f32>();
        fused_layer_kernels::<f64>();
    }

    fn binary_kernels<T: Scalar>() {
        let full = (ROWS, COLS);
        let shapes = [full, (1, COLS), (ROWS, 1), (1, 1)];
        for level in SimdLevel::available() {
            for kind in BINARY {
                for (sa, sb) in [
                    (full, full),
                    (full, (1, COLS)),
                    (full, (1, 1)),
                    (full, (ROWS, 1)),
                ]
                .into_iter()
                .chain(shapes.iter().map(|&s| (s, full)))
                {
                    let a = data::<T>(sa.0 * sa.1, 9);
                    let mut b = data::<T>(sb.0 * sb.1, 10);
                    if kind == Binary::Div {
                        b.iter_mut().for_each(|v| *v = v.abs() + T::ONE);
                    }
                    let so = broadcast_shape(sa, sb).unwrap();
                    let ai = |i: usize, j: usize| a[at(sa, i, j)];
                    let bi = |i: usize, j: usize| b[at(sb, i, j)];
                    let want: Vec<T> = (0..so.0 * so.1)
                        .map(|k| apply(kind, ai(k / so.1, k % so.1), bi(k / so.1, k % so.1)))
                        .collect();
                    let mut out = vec![T::ZERO; so.0 * so.1];
                    with_simd_level(level, || binary_forward(kind, &mut out, so, &a, sa, &b, sb))
                        .unwrap();
                    let what = format!("{kind:?} {sa:?} {sb:?}");
                    same_bits(&out, &want, &format!("{what} forward"), level);

                    // Gradients: every level against the baseline level.
                    let g = data::<T>(so.0 * so.1, 11);
                    let grads = |l: SimdLevel| {
                        with_simd_level(l, || {
                            let mut da = data::<T>(sa.0 * sa.1, 12);
                            let mut db = data::<T>(sb.0 * sb.1, 13);
                            binary_grad(
                                false,
                                kind,
                                (&mut da, false),
                                sa,
                                (&g, so),
                                (&a, sa),
                                (&b, sb),
                            );
                            binary_grad(
                                true,
                                kind,
                                (&mut db, true),
                                sb,
                                (&g, so),
                                (&a, sa),
                                (&b, sb),
                            );
                            (da, db)
                        })
                        .unwrap()
                    };
                    let (da, db) = grads(level);
                    let (wa, wb) = grads(SimdLevel::Baseline);
                    same_bits(&da, &wa, &format!("{what} lhs grad"), level);
                    same_bits(&db, &wb, &format!("{what} rhs grad"), level);
                }
            }
        }
    }

    #[test]
    fn binary_kernels_match_at_every_level() {
        binary_kernels::<f32>();
        binary_kernels::<f64>();
    }

    fn small_kernels<T: Scalar>() {
        let n = ROWS * COLS;
        let (x, g, prior) = (data::<T>(n, 14), data::<T>(n, 15), data::<T>(n, 16));
        let (c, s) = (T::from_f64(-0.37), T::from_f64(1.25));
        for level in SimdLevel::available() {
            let run = |f: &mut dyn FnMut()| with_simd_level(level, f).unwrap();
            let mut out = prior.clone();
            run(&mut || add_scaled(&mut out, c, &x));
            let want: Vec<T> = (0..n).map(|k| prior[k] + c * x[k]).collect();
            same_bits(&out, &want, "add_scaled", level);

            run(&mut || affine_forward(&mut out, &x, c, s));
            let want: Vec<T> = (0..n).map(|k| c * x[k] + s).collect();
            same_bits(&out, &want, "affine_forward", level);

            for first in [true, false] {
                let mut out = prior.clone();
                run(&mut || scaled_accumulate(&mut out, first, &g, c));
                let want: Vec<T> = (0..n)
                    .map(|k| if first { g[k] * c } else { prior[k] + g[k] * c })
                    .collect();
                same_bits(&out, &want, "scaled_accumulate", level);
            }

            let mut sums = prior[..COLS].to_vec();
            run(&mut || add_row_sums(&mut sums, &g, COLS));
            let mut want = prior[..COLS].to_vec();
            for i in 0..ROWS {
                for j in 0..COLS {
                    want[j] += g[i * COLS + j];
                }
            }
            same_bits(&sums, &want, "add_row_sums", level);

            let mut target = prior.clone();
            run(&mut || polyak_update(&mut target, &x, s, c));
            let want: Vec<T> = (0..n).map(|k| s * prior[k] + c * x[k]).collect();
            same_bits(&target, &want, "polyak_update", level);

            let mut ok = true;
            run(&mut || ok = all_finite(&x));
            assert!(ok, "all_finite at {level}");
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for pos in [0, 15, 16, n - 1] {
                    let mut y = x.clone();
                    y[pos] = T::from_f64(bad);
                    run(&mut || ok = all_finite(&y));
                    assert!(!ok, "all_finite at {level}: {bad} at {pos}");
                }
            }
        }
    }

    #[test]
    fn small_kernels_match_the_scalar_reference_at_every_level() {
        small_kernels::<f32>();
        small_kernels::<f64>();
    }

    fn optimiser_kernels<T: Scalar>() {
        let n = ROWS * COLS;
        let (w0, g0) = (data::<T>(n, 17), data::<T>(n, 18));
        let m0 = data::<T>(n, 19);
        let v0: Vec<T> = positive::<T>(n, 20);
        let f = T::from_f64;
        for level in SimdLevel::available() {
            for (l2, decay_first) in [(f(0.0), false), (f(0.01), false), (f(0.0), true)] {
                let h = AdamHyper {
                    step_size: f(1e-3 / (1.0 - 0.9f64.powi(3))),
                    bc2_sqrt: f((1.0 - 0.999f64.powi(3)).sqrt()),
                    b1: f(0.9),
                    b2: f(0.999),
                    one_b1: f(0.1),
                    one_b2: f(1.0 - 0.999),
                    eps: f(1e-8),
                    l2,
                    decay_first,
                    decay: f(1.0 - 1e-3 * 0.01),
                };
                let (mut w, mut g, mut m, mut v) = (w0.clone(), g0.clone(), m0.clone(), v0.clone());
                with_simd_level(level, || adam_update(&mut w, &mut g, &mut m, &mut v, &h)).unwrap();
                // The separate passes the fused one replaces (optim.rs before fusing).
                let (mut ww, mut wm, mut wv) = (w0.clone(), m0.clone(), v0.clone());
                if decay_first {
                    ww.iter_mut().for_each(|x| *x *= h.decay);
                }
                for k in 0..n {
                    let gi = g0[k] + l2 * ww[k];
                    wm[k] = h.b1 * wm[k] + h.one_b1 * gi;
                    wv[k] = h.b2 * wv[k] + h.one_b2 * gi * gi;
                    let denom = wv[k].sqrt() / h.bc2_sqrt + h.eps;
                    ww[k] -= h.step_size * wm[k] / denom;
                }
                let what = format!("adam (l2 {l2}, decoupled {decay_first})");
                same_bits(&w, &ww, &what, level);
                same_bits(&m, &wm, &what, level);
                same_bits(&v, &wv, &what, level);
                assert!(g.iter().all(|&x| x == T::ZERO), "{what}: gradient zeroed");
            }
            let (lr, mu, wd) = (f(0.01), f(0.9), f(1e-4));
            let (mut w, mut g, mut b) = (w0.clone(), g0.clone(), m0.clone());
            with_simd_level(level, || sgd_update(&mut w, &mut g, &mut b, lr, mu, wd)).unwrap();
            let (mut ww, mut wb) = (w0.clone(), m0.clone());
            for k in 0..n {
                let gi = g0[k] + wd * ww[k];
                wb[k] = mu * wb[k] + gi;
                ww[k] -= lr * wb[k];
            }
            same_bits(&w, &ww, "sgd", level);
            same_bits(&b, &wb, "sgd velocity", level);
            assert!(g.iter().all(|&x| x == T::ZERO), "sgd: gradient zeroed");
        }
    }

    #[test]
    fn optimiser_kernels_match_the_separate_passes_at_every_level() {
        optimiser_kernels::<f32>();
        optimiser_kernels::<f64>();
    }
}
