//! Butcher tableaus as data: [`EULER`], [`MIDPOINT`], [`RK4`], [`DOPRI5`], user tableaus through
//! [`ButcherTableau::new`], and [`Method`], the serialisable name of a built-in one.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use crate::OdeError;

/// Most stages a tableau may have (keeps per-stage scratch small and fixed).
pub const MAX_STAGES: usize = 16;

/// An explicit Runge-Kutta method as data: nodes `c`, strictly lower-triangular matrix `a`,
/// weights `b`; optionally an embedded error estimate (`b - b̂`) and dense-output polynomials.
///
/// One stepper, [`ExplicitRk`](crate::ExplicitRk), runs every tableau. For a step of size `h`
/// from `(t, y)`: `kᵢ = f(t + cᵢh, y + h Σⱼ<ᵢ aᵢⱼ kⱼ)`, `y₁ = y + h Σ bᵢ kᵢ`, error estimate
/// `h Σ (bᵢ - b̂ᵢ) kᵢ`.
#[derive(Debug, Clone, PartialEq)]
pub struct ButcherTableau {
    name: Cow<'static, str>,
    c: Cow<'static, [f64]>,
    /// Row `i` (i >= 1) holds `a[i][0..i]`, rows packed one after the other.
    a: Cow<'static, [f64]>,
    b: Cow<'static, [f64]>,
    order: u32,
    /// `b - b̂` and the order of the embedded method `b̂`.
    error: Option<(Cow<'static, [f64]>, u32)>,
    /// Dense output: `bᵢ(θ) = Σⱼ dense[i * degree + j] θ^(j+1)`, with its degree.
    dense: Option<(Cow<'static, [f64]>, usize)>,
}

/// Explicit (forward) Euler: 1 stage, order 1.
pub static EULER: ButcherTableau = ButcherTableau {
    name: Cow::Borrowed("euler"),
    c: Cow::Borrowed(&[0.0]),
    a: Cow::Borrowed(&[]),
    b: Cow::Borrowed(&[1.0]),
    order: 1,
    error: None,
    dense: None,
};

/// Explicit midpoint (RK2): 2 stages, order 2.
pub static MIDPOINT: ButcherTableau = ButcherTableau {
    name: Cow::Borrowed("midpoint"),
    c: Cow::Borrowed(&[0.0, 0.5]),
    a: Cow::Borrowed(&[0.5]),
    b: Cow::Borrowed(&[0.0, 1.0]),
    order: 2,
    error: None,
    dense: None,
};

/// Classic fourth-order Runge-Kutta: 4 stages, order 4.
pub static RK4: ButcherTableau = ButcherTableau {
    name: Cow::Borrowed("rk4"),
    c: Cow::Borrowed(&[0.0, 0.5, 0.5, 1.0]),
    a: Cow::Borrowed(&[0.5, 0.0, 0.5, 0.0, 0.0, 1.0]),
    b: Cow::Borrowed(&[1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0]),
    order: 4,
    error: None,
    dense: None,
};

/// Dormand-Prince 5(4) (Dormand & Prince 1980; Hairer, Nørsett & Wanner, *Solving ODEs I*):
/// 7 stages, first-same-as-last (6 new evaluations per step), order 5 propagated, embedded
/// order-4 error estimate, order-4 dense output (Shampine's coefficients, as in `scipy`'s RK45).
pub static DOPRI5: ButcherTableau = ButcherTableau {
    name: Cow::Borrowed("dopri5"),
    c: Cow::Borrowed(&[0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0]),
    a: Cow::Borrowed(&[
        1.0 / 5.0,
        3.0 / 40.0,
        9.0 / 40.0,
        44.0 / 45.0,
        -56.0 / 15.0,
        32.0 / 9.0,
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ]),
    b: Cow::Borrowed(&[
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
        0.0,
    ]),
    order: 5,
    // b - b̂, b̂ = [5179/57600, 0, 7571/16695, 393/640, -92097/339200, 187/2100, 1/40].
    error: Some((
        Cow::Borrowed(&[
            71.0 / 57600.0,
            0.0,
            -71.0 / 16695.0,
            71.0 / 1920.0,
            -17253.0 / 339200.0,
            22.0 / 525.0,
            -1.0 / 40.0,
        ]),
        4,
    )),
    dense: Some((
        Cow::Borrowed(&[
            1.0,
            -8048581381.0 / 2820520608.0,
            8663915743.0 / 2820520608.0,
            -12715105075.0 / 11282082432.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            131558114200.0 / 32700410799.0,
            -68118460800.0 / 10900136933.0,
            87487479700.0 / 32700410799.0,
            0.0,
            -1754552775.0 / 470086768.0,
            14199869525.0 / 1410260304.0,
            -10690763975.0 / 1880347072.0,
            0.0,
            127303824393.0 / 49829197408.0,
            -318862633887.0 / 49829197408.0,
            701980252875.0 / 199316789632.0,
            0.0,
            -282668133.0 / 205662961.0,
            2019193451.0 / 616988883.0,
            -1453857185.0 / 822651844.0,
            0.0,
            40617522.0 / 29380423.0,
            -110615467.0 / 29380423.0,
            69997945.0 / 29380423.0,
        ]),
        4,
    )),
};

fn invalid(reason: impl Into<String>) -> OdeError {
    OdeError::InvalidTableau {
        reason: reason.into(),
    }
}

fn all_finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

impl ButcherTableau {
    /// A user tableau of `s = b.len()` stages: `c` of length `s`, `a` with `s` rows where row `i`
    /// has `i` entries (row 0 empty: the method is explicit), and the order of accuracy.
    /// Checks shapes, finiteness and `1 <= s <= MAX_STAGES`.
    ///
    /// ```
    /// use dynode_ode::ButcherTableau;
    /// // Heun's method (explicit trapezoid), order 2.
    /// let heun = ButcherTableau::new("heun", vec![0.0, 1.0], vec![vec![], vec![1.0]], vec![0.5, 0.5], 2)?;
    /// assert_eq!(heun.stages(), 2);
    /// # Ok::<(), dynode_ode::OdeError>(())
    /// ```
    pub fn new(
        name: impl Into<String>,
        c: Vec<f64>,
        a: Vec<Vec<f64>>,
        b: Vec<f64>,
        order: u32,
    ) -> Result<Self, OdeError> {
        let s = b.len();
        if s == 0 || s > MAX_STAGES {
            return Err(invalid(format!("{s} stages (must be 1..={MAX_STAGES})")));
        }
        if c.len() != s || a.len() != s {
            return Err(invalid(format!(
                "c has {} entries and a {} rows; b has {s}",
                c.len(),
                a.len()
            )));
        }
        let mut packed = Vec::with_capacity(s * (s - 1) / 2);
        for (i, row) in a.iter().enumerate() {
            if row.len() != i {
                return Err(invalid(format!(
                    "row {i} of a has {} entries, an explicit method needs {i}",
                    row.len()
                )));
            }
            packed.extend_from_slice(row);
        }
        if !all_finite(&c) || !all_finite(&packed) || !all_finite(&b) {
            return Err(invalid("non-finite coefficient"));
        }
        if order == 0 {
            return Err(invalid("order must be at least 1"));
        }
        // Consistency: order >= 1 needs Σ bᵢ = 1, and each node the sum of its row
        // (cᵢ = Σⱼ aᵢⱼ, which makes a time-dependent field integrate like its autonomous form).
        // The slack is a few roundings of coefficients written as decimals.
        let tol = 1e-12;
        let sum_b: f64 = b.iter().sum();
        if (sum_b - 1.0).abs() > tol * s as f64 {
            return Err(invalid(format!("the weights b sum to {sum_b}, not 1")));
        }
        for (i, row) in a.iter().enumerate() {
            let sum: f64 = row.iter().sum();
            if (c[i] - sum).abs() > tol * (1.0 + c[i].abs()) * (1 + i) as f64 {
                return Err(invalid(format!(
                    "node c[{i}] = {} but row {i} of a sums to {sum} (need c[i] = Σ a[i][j])",
                    c[i]
                )));
            }
        }
        Ok(Self {
            name: Cow::Owned(name.into()),
            c: Cow::Owned(c),
            a: Cow::Owned(packed),
            b: Cow::Owned(b),
            order,
            error: None,
            dense: None,
        })
    }

    /// Adds an embedded method `b_hat` of order `embedded_order`, making the tableau usable by
    /// the adaptive solver (the error estimate is `h Σ (bᵢ - b̂ᵢ) kᵢ`).
    pub fn with_embedded(mut self, b_hat: Vec<f64>, embedded_order: u32) -> Result<Self, OdeError> {
        if b_hat.len() != self.stages() || !all_finite(&b_hat) || embedded_order == 0 {
            return Err(invalid(
                "embedded weights: wrong length, non-finite, or order 0",
            ));
        }
        let e: Vec<f64> = self.b.iter().zip(&b_hat).map(|(b, bh)| b - bh).collect();
        self.error = Some((Cow::Owned(e), embedded_order));
        Ok(self)
    }

    /// Adds dense output: `coeffs[i]` are the coefficients of `bᵢ(θ) = Σⱼ coeffs[i][j] θ^(j+1)`,
    /// so that `y(t + θh) ≈ y + h Σ bᵢ(θ) kᵢ` (every row of the same length).
    pub fn with_dense_output(mut self, coeffs: Vec<Vec<f64>>) -> Result<Self, OdeError> {
        let degree = coeffs.first().map_or(0, Vec::len);
        if coeffs.len() != self.stages()
            || degree == 0
            || coeffs.iter().any(|r| r.len() != degree || !all_finite(r))
        {
            return Err(invalid(
                "dense output: one row of equal, non-zero length per stage",
            ));
        }
        self.dense = Some((Cow::Owned(coeffs.concat()), degree));
        Ok(self)
    }

    /// Name (`"rk4"`, ...).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of stages `s`.
    pub fn stages(&self) -> usize {
        self.b.len()
    }

    /// Nodes `c` (length `s`).
    pub fn c(&self) -> &[f64] {
        &self.c
    }

    /// Row `i` of `a`: the `i` coefficients of stages `0..i` in stage `i`.
    pub fn a_row(&self, i: usize) -> &[f64] {
        let start = i * i.saturating_sub(1) / 2;
        &self.a[start..start + i]
    }

    /// Weights `b` of the propagated solution.
    pub fn b(&self) -> &[f64] {
        &self.b
    }

    /// Order of the propagated solution.
    pub fn order(&self) -> u32 {
        self.order
    }

    /// Error weights `b - b̂`, when the tableau has an embedded method.
    pub fn error_weights(&self) -> Option<&[f64]> {
        self.error.as_ref().map(|(e, _)| &e[..])
    }

    /// Order of the embedded method, when there is one.
    pub fn embedded_order(&self) -> Option<u32> {
        self.error.as_ref().map(|&(_, o)| o)
    }

    /// True when the tableau has dense-output polynomials.
    pub fn has_dense_output(&self) -> bool {
        self.dense.is_some()
    }

    /// First same as last: the last stage is evaluated at `(t + h, y₁)` (`c = 1` and its row of
    /// `a` equals `b`), so it is the next step's first stage. Dopri5 is FSAL.
    pub fn is_fsal(&self) -> bool {
        let s = self.stages();
        s >= 2
            && self.c[s - 1] == 1.0
            && self.b[s - 1] == 0.0
            && self.a_row(s - 1) == &self.b[..s - 1]
    }

    /// Stages a fixed step needs: trailing stages with zero weight only serve the error
    /// estimate (or FSAL) and are skipped (Dopri5: 6 of 7).
    pub(crate) fn fixed_stages(&self) -> usize {
        self.b.iter().rposition(|&b| b != 0.0).map_or(1, |i| i + 1)
    }

    /// Writes `h * bᵢ(θ)` for every stage into `out` (dense output weights).
    pub(crate) fn dense_weights(&self, theta: f64, h: f64, out: &mut Vec<f64>) -> bool {
        let Some((d, degree)) = &self.dense else {
            return false;
        };
        out.clear();
        for i in 0..self.stages() {
            let mut acc = 0.0;
            let mut p = theta;
            for j in 0..*degree {
                acc += d[i * degree + j] * p;
                p *= theta;
            }
            out.push(h * acc);
        }
        true
    }
}

/// The built-in methods by name: the serialisable choice a config makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// [`EULER`].
    Euler,
    /// [`MIDPOINT`].
    Midpoint,
    /// [`RK4`].
    Rk4,
    /// [`DOPRI5`].
    Dopri5,
}

impl Method {
    /// Every built-in method.
    pub const ALL: [Method; 4] = [Method::Euler, Method::Midpoint, Method::Rk4, Method::Dopri5];

    /// The method's tableau.
    pub fn tableau(self) -> &'static ButcherTableau {
        match self {
            Method::Euler => &EULER,
            Method::Midpoint => &MIDPOINT,
            Method::Rk4 => &RK4,
            Method::Dopri5 => &DOPRI5,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Order conditions up to order 4 (and the row-sum condition) for the built-in tableaus.
    #[test]
    fn builtin_tableaus_satisfy_their_order_conditions() {
        for m in Method::ALL {
            let t = m.tableau();
            let s = t.stages();
            let a = |i: usize, j: usize| if j < i { t.a_row(i)[j] } else { 0.0 };
            for i in 0..s {
                let row: f64 = t.a_row(i).iter().sum();
                assert!((row - t.c()[i]).abs() < 1e-14, "{}: row sum {i}", t.name());
            }
            let b = t.b();
            let c = t.c();
            let sum = |f: &dyn Fn(usize) -> f64| (0..s).map(f).sum::<f64>();
            let conds: Vec<(u32, f64, f64)> = vec![
                (1, sum(&|i| b[i]), 1.0),
                (2, sum(&|i| b[i] * c[i]), 0.5),
                (3, sum(&|i| b[i] * c[i] * c[i]), 1.0 / 3.0),
                (3, sum(&|i| b[i] * sum(&|j| a(i, j) * c[j])), 1.0 / 6.0),
                (4, sum(&|i| b[i] * c[i].powi(3)), 0.25),
                (
                    4,
                    sum(&|i| b[i] * c[i] * sum(&|j| a(i, j) * c[j])),
                    1.0 / 8.0,
                ),
                (
                    4,
                    sum(&|i| b[i] * sum(&|j| a(i, j) * c[j] * c[j])),
                    1.0 / 12.0,
                ),
                (
                    4,
                    sum(&|i| b[i] * sum(&|j| a(i, j) * sum(&|k| a(j, k) * c[k]))),
                    1.0 / 24.0,
                ),
            ];
            for (p, got, want) in conds {
                if p <= t.order() {
                    assert!(
                        (got - want).abs() < 1e-14,
                        "{} order {p}: {got} vs {want}",
                        t.name()
                    );
                }
            }
        }
        assert!(DOPRI5.is_fsal());
        assert!(!RK4.is_fsal());
        assert_eq!(DOPRI5.fixed_stages(), 6);
        assert_eq!(RK4.fixed_stages(), 4);
        // The error weights sum to zero (both methods are consistent).
        let e: f64 = DOPRI5.error_weights().unwrap().iter().sum();
        assert!(e.abs() < 1e-15);
    }

    #[test]
    fn dopri5_dense_output_ends_at_the_step() {
        let mut w = Vec::new();
        assert!(DOPRI5.dense_weights(1.0, 1.0, &mut w));
        for (wi, bi) in w.iter().zip(DOPRI5.b()) {
            assert!((wi - bi).abs() < 1e-14, "{wi} vs {bi}");
        }
        DOPRI5.dense_weights(0.0, 1.0, &mut w);
        assert!(w.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn user_tableaus_are_validated() {
        assert!(ButcherTableau::new("x", vec![], vec![], vec![], 1).is_err());
        assert!(
            ButcherTableau::new("x", vec![0.0, 1.0], vec![vec![], vec![]], vec![0.5, 0.5], 2)
                .is_err()
        );
        assert!(ButcherTableau::new("x", vec![0.0], vec![vec![]], vec![f64::NAN], 1).is_err());
        // Inconsistent: weights not summing to 1, a node that is not its row's sum.
        let e = ButcherTableau::new(
            "x",
            vec![0.0, 1.0],
            vec![vec![], vec![1.0]],
            vec![0.5, 0.6],
            2,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("sum to 1.1"), "{e}");
        let e = ButcherTableau::new(
            "x",
            vec![0.0, 0.5],
            vec![vec![], vec![1.0]],
            vec![0.5, 0.5],
            2,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("node c[1] = 0.5 but row 1 of a sums to 1"),
            "{e}"
        );
        // The built-in tableaus pass the same checks (their decimals within the slack).
        for t in [&EULER, &MIDPOINT, &RK4, &DOPRI5] {
            let rows = (0..t.stages()).map(|i| t.a_row(i).to_vec()).collect();
            ButcherTableau::new("copy", t.c().to_vec(), rows, t.b().to_vec(), t.order()).unwrap();
        }
        let heun = ButcherTableau::new(
            "heun",
            vec![0.0, 1.0],
            vec![vec![], vec![1.0]],
            vec![0.5, 0.5],
            2,
        )
        .unwrap();
        assert!(heun.clone().with_embedded(vec![1.0], 1).is_err());
        let heun_euler = heun.with_embedded(vec![1.0, 0.0], 1).unwrap();
        assert_eq!(heun_euler.error_weights(), Some(&[-0.5, 0.5][..]));
        assert_eq!(heun_euler.a_row(1), &[1.0]);
    }
}
