//! The elementwise loops behind the ops: forward values, input gradients, broadcasting.
//!
//! Written as plain slice loops over contiguous row-major data so the compiler vectorises
//! them; broadcasting has fast paths for the shapes that matter (same shape, a `[1, c]` bias
//! row, a `[1, 1]` scalar) and a general strided path.

use crate::op::{Binary, Unary};
use crate::scalar::Scalar;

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

/// True when no element is NaN or infinite.
pub(crate) fn all_finite<T: Scalar>(x: &[T]) -> bool {
    // 0 * x is 0 for finite x and NaN otherwise; summing keeps the loop branch-free.
    let mut acc = T::ZERO;
    for &v in x {
        acc += T::ZERO * v;
    }
    acc == T::ZERO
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
        Binary::Min => x.min(y),
        Binary::Max => x.max(y),
    }
}

/// Forward of a broadcasting binary op into `out` of shape `so`.
pub(crate) fn binary_forward<T: Scalar>(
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

/// Gradient of a binary op with respect to its left operand, added into `dst` (shape `sd`).
pub(crate) fn binary_grad_lhs<T: Scalar>(
    kind: Binary,
    (dst, first): (&mut [T], bool),
    sd: (usize, usize),
    (g, so): Shaped<'_, T>,
    (a, sa): Shaped<'_, T>,
    (b, sb): Shaped<'_, T>,
) {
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
}

/// Gradient of a binary op with respect to its right operand, added into `dst` (shape `sd`).
/// Ties of min/max send the gradient to the left operand only.
pub(crate) fn binary_grad_rhs<T: Scalar>(
    kind: Binary,
    (dst, first): (&mut [T], bool),
    sd: (usize, usize),
    (g, so): Shaped<'_, T>,
    (a, sa): Shaped<'_, T>,
    (b, sb): Shaped<'_, T>,
) {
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

#[inline(always)]
fn sigmoid<T: Scalar>(x: T) -> T {
    T::ONE / (T::ONE + (-x).exp())
}

/// Forward of an elementwise function.
pub(crate) fn unary_forward<T: Scalar>(kind: Unary, out: &mut [T], x: &[T]) {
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
        Unary::Relu => map!(|v: T| if v > T::ZERO { v } else { T::ZERO }),
        Unary::Elu => map!(|v: T| {
            // exp of min(v, 0): no overflow for large v, and the select stays branch-free.
            let e = (if v < T::ZERO { v } else { T::ZERO }).exp() - T::ONE;
            if v > T::ZERO { v } else { e }
        }),
        Unary::Silu => map!(|v: T| v * sigmoid(v)),
        Unary::Softplus => map!(|v: T| {
            // max(v, 0) + ln(1 + e^-|v|): stable for any v.
            let m = if v > T::ZERO { v } else { T::ZERO };
            m + (-v.abs()).exp().ln_1p()
        }),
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

/// Gradient of an elementwise function, from input `x` and output `y`, added into `dst`.
pub(crate) fn unary_grad<T: Scalar>(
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
            let s = sigmoid(x);
            g * s * (one + x * (one - s))
        }),
        Unary::Softplus => accumulate3(dst, first, g, x, y, |g, x, _| g * sigmoid(x)),
    }
}
