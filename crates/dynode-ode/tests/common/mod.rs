//! Shared helpers of the integration tests: test problems with exact or independently computed
//! solutions, and a least-squares slope fit.
#![allow(dead_code)]

/// Least-squares slope of `log(err)` against `log(h)`.
pub fn loglog_slope(hs: &[f64], errs: &[f64]) -> f64 {
    let xs: Vec<f64> = hs.iter().map(|h| h.ln()).collect();
    let ys: Vec<f64> = errs.iter().map(|e| e.ln()).collect();
    let n = xs.len() as f64;
    let mx = xs.iter().sum::<f64>() / n;
    let my = ys.iter().sum::<f64>() / n;
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

/// Max-norm distance.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// `n x n` matrix product, row-major.
pub fn matmul(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let mut c = vec![0.0; n * n];
    for i in 0..n {
        for k in 0..n {
            for j in 0..n {
                c[i * n + j] += a[i * n + k] * b[k * n + j];
            }
        }
    }
    c
}

/// Matrix exponential by scaling and squaring of a 30-term Taylor series (the test matrices have
/// small norms: this is accurate to a few ulps).
pub fn expm(a: &[f64], n: usize) -> Vec<f64> {
    let norm: f64 = a.iter().map(|x| x.abs()).sum();
    let squarings = (norm.max(1.0).log2().ceil() as i32 + 4).max(0);
    let scale = 0.5f64.powi(squarings);
    let a: Vec<f64> = a.iter().map(|x| x * scale).collect();
    let mut result = vec![0.0; n * n];
    let mut term = vec![0.0; n * n];
    for i in 0..n {
        result[i * n + i] = 1.0;
        term[i * n + i] = 1.0;
    }
    for k in 1..30 {
        term = matmul(&term, &a, n);
        for x in term.iter_mut() {
            *x /= k as f64;
        }
        for (r, t) in result.iter_mut().zip(&term) {
            *r += t;
        }
    }
    for _ in 0..squarings {
        result = matmul(&result, &result, n);
    }
    result
}

/// A non-normal 3x3 matrix with complex eigenvalues of negative real part.
pub const A3: [f64; 9] = [-1.0, 2.0, 0.5, -2.0, -0.3, 1.0, 0.0, -1.0, -0.5];

/// `y' = A3 y`.
// The state type is `Vec<f64>`, so the field takes `&Vec<f64>`.
#[allow(clippy::ptr_arg)]
pub fn linear_field(_t: f64, y: &Vec<f64>, _: &()) -> Vec<f64> {
    (0..3)
        .map(|i| (0..3).map(|j| A3[i * 3 + j] * y[j]).sum())
        .collect()
}

/// Exact solution of `y' = A3 y`: `expm(A3 t) y0`.
pub fn linear_exact(t: f64, y0: &[f64]) -> Vec<f64> {
    let at: Vec<f64> = A3.iter().map(|x| x * t).collect();
    let e = expm(&at, 3);
    (0..3)
        .map(|i| (0..3).map(|j| e[i * 3 + j] * y0[j]).sum())
        .collect()
}

/// Harmonic oscillator `x'' = -ω² x` with ω = 2, as `[x, v]`.
pub const OMEGA: f64 = 2.0;

/// Field of the harmonic oscillator.
pub fn oscillator(_t: f64, y: &[f64; 2], _: &()) -> [f64; 2] {
    [y[1], -OMEGA * OMEGA * y[0]]
}

/// Exact oscillator solution from `[1, 0]`.
pub fn oscillator_exact(t: f64) -> [f64; 2] {
    [(OMEGA * t).cos(), -OMEGA * (OMEGA * t).sin()]
}

/// Nonlinear, non-autonomous `y' = -t y³`: from y(0) = 1, `y = 1 / sqrt(1 + t²)`.
pub fn tcube(t: f64, y: &f64, _: &()) -> f64 {
    -t * y * y * y
}

/// Exact solution of [`tcube`] from y(0) = 1.
pub fn tcube_exact(t: f64) -> f64 {
    1.0 / (1.0 + t * t).sqrt()
}

/// Van der Pol oscillator `x'' = μ (1 - x²) x' - x` as `[x, v]`, μ the argument.
pub fn van_der_pol(_t: f64, y: &[f64; 2], mu: &f64) -> [f64; 2] {
    [y[1], mu * (1.0 - y[0] * y[0]) * y[1] - y[0]]
}

/// Kepler two-body problem (relative motion, μ = 1) as `[x, y, vx, vy]`.
pub fn two_body(_t: f64, s: &[f64; 4], _: &()) -> [f64; 4] {
    let r2 = s[0] * s[0] + s[1] * s[1];
    let r3 = r2 * r2.sqrt();
    [s[2], s[3], -s[0] / r3, -s[1] / r3]
}

/// Exact Kepler orbit with semi-major axis 1 and eccentricity `e`, starting at periapsis at
/// t = 0 (period 2π): Kepler's equation solved by Newton's method to machine precision.
pub fn kepler_exact(t: f64, e: f64) -> [f64; 4] {
    let m = t; // mean motion 1
    let mut ecc_anom = if e > 0.8 { std::f64::consts::PI } else { m };
    for _ in 0..50 {
        let f = ecc_anom - e * ecc_anom.sin() - m;
        let step = f / (1.0 - e * ecc_anom.cos());
        ecc_anom -= step;
        if step.abs() < 1e-16 {
            break;
        }
    }
    let (s, c) = ecc_anom.sin_cos();
    let b = (1.0 - e * e).sqrt();
    let denom = 1.0 - e * c;
    [c - e, b * s, -s / denom, b * c / denom]
}

/// Initial state of [`kepler_exact`].
pub fn kepler_initial(e: f64) -> [f64; 4] {
    kepler_exact(0.0, e)
}

/// Errors formatted for the test log.
pub fn fmt_errs(errs: &[f64]) -> String {
    errs.iter()
        .map(|e| format!("{e:.2e}"))
        .collect::<Vec<_>>()
        .join(" ")
}
