//! Pieces shared by the dm_control tasks: `rewards.tolerance` and MuJoCo's soft joint limit.

/// The sigmoids of dm_control's `rewards.tolerance`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sigmoid {
    /// `exp(-0.5 (d scale)^2)` with `scale = sqrt(-2 ln v)`, i.e. `v^(d^2)`.
    Gaussian,
    /// `1 - d (1 - v)` while `|d (1 - v)| < 1`, else 0.
    Linear,
    /// `1 - (d sqrt(1 - v))^2` while `|d sqrt(1 - v)| < 1`, else 0.
    Quadratic,
    /// `1 / cosh(d acosh(1 / v))`.
    Hyperbolic,
    /// `1 / ((d sqrt(1 / v - 1))^2 + 1)`.
    LongTail,
    /// `1 / (|d| (1 / v - 1) + 1)`.
    Reciprocal,
}

/// dm_control's `rewards.tolerance(x, bounds=(lo, hi), margin, sigmoid, value_at_margin)`:
/// 1 inside `[lo, hi]`; outside, 0 when `margin == 0`, else `sigmoid(distance / margin)`.
/// Written as dm_control computes it (same operation order).
pub fn tolerance(
    x: f64,
    lo: f64,
    hi: f64,
    margin: f64,
    sigmoid: Sigmoid,
    value_at_margin: f64,
) -> f64 {
    let in_bounds = lo <= x && x <= hi;
    if margin == 0.0 {
        return if in_bounds { 1.0 } else { 0.0 };
    }
    if in_bounds {
        return 1.0;
    }
    let d = if x < lo { lo - x } else { x - hi } / margin;
    let v = value_at_margin;
    match sigmoid {
        Sigmoid::Gaussian => {
            let scale = (-2.0 * v.ln()).sqrt();
            (-0.5 * (d * scale) * (d * scale)).exp()
        }
        Sigmoid::Linear => {
            let s = d * (1.0 - v);
            if s.abs() < 1.0 { 1.0 - s } else { 0.0 }
        }
        Sigmoid::Quadratic => {
            let s = d * (1.0 - v).sqrt();
            if s.abs() < 1.0 { 1.0 - s * s } else { 0.0 }
        }
        Sigmoid::Hyperbolic => 1.0 / (d * (1.0 / v).acosh()).cosh(),
        Sigmoid::LongTail => {
            let s = d * (1.0 / v - 1.0).sqrt();
            1.0 / (s * s + 1.0)
        }
        Sigmoid::Reciprocal => 1.0 / (d.abs() * (1.0 / v - 1.0) + 1.0),
    }
}

/// MuJoCo's soft limit of one joint (one dof, margin 0, solimp `(0.9, 0.95, 0.001, 0.5, 2)`,
/// solref `(timeconst, 1)` after MuJoCo's clamp to twice the timestep).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SoftLimit {
    /// Lower bound of the joint range.
    pub lo: f64,
    /// Upper bound of the joint range.
    pub hi: f64,
    /// Stiffness `1 / (dmax^2 timeconst^2 dampratio^2)`.
    pub k: f64,
    /// Damping `2 / (dmax timeconst)`.
    pub b: f64,
    /// `dof_invweight0` of the dof: `(M^-1)_jj` at qpos0.
    pub invweight0: f64,
}

const SOLIMP_DMIN: f64 = 0.9;
const SOLIMP_DMAX: f64 = 0.95;
const SOLIMP_WIDTH: f64 = 0.001;
const SOLIMP_MID: f64 = 0.5;

impl SoftLimit {
    /// The limit with solref `(timeconst, 1)` (already clamped to `>= 2 timestep`).
    pub const fn new(lo: f64, hi: f64, timeconst: f64, invweight0: f64) -> Self {
        Self {
            lo,
            hi,
            k: 1.0 / (SOLIMP_DMAX * SOLIMP_DMAX * timeconst * timeconst),
            b: 2.0 / (SOLIMP_DMAX * timeconst),
            invweight0,
        }
    }

    /// The limit's constraint row at position `q`, velocity `v` (`None` when inactive: MuJoCo
    /// adds the row only when `dist < margin = 0`). Computed per RK4 stage, as MuJoCo's
    /// `mj_forward` does at each stage.
    #[inline]
    pub fn row(&self, q: f64, v: f64) -> Option<LimitRow> {
        // Distance to the violated bound (negative when active) and the Jacobian sign.
        let (r, jc) = if q > self.hi {
            (self.hi - q, -1.0)
        } else if q < self.lo {
            (q - self.lo, 1.0)
        } else {
            return None;
        };
        if r >= 0.0 {
            return None;
        }
        let dist = r.abs();
        // The impedance depends on the violation within the solimp width.
        let imp = if dist >= SOLIMP_WIDTH {
            SOLIMP_DMAX
        } else {
            let z = dist / SOLIMP_WIDTH;
            // power 2, midpoint 0.5
            let y = if z <= SOLIMP_MID {
                z * z / SOLIMP_MID
            } else {
                1.0 - (1.0 - z) * (1.0 - z) / (1.0 - SOLIMP_MID)
            };
            SOLIMP_DMIN + y * (SOLIMP_DMAX - SOLIMP_DMIN)
        };
        let aref = -self.b * (jc * v) - self.k * imp * r;
        let reg = (1.0 - imp) / imp * self.invweight0;
        Some(LimitRow {
            jc,
            aref,
            reg,
            d: 1.0 / reg,
        })
    }

    /// The exact generalised constraint force on the dof (0 when the limit is inactive), given
    /// its position `q`, velocity `v`, unconstrained acceleration `a0` and `inv_m = (M^-1)_jj`:
    /// the closed-form optimum `max(0, (aref - J a0) / (A + R))` of MuJoCo's convex problem with
    /// one row. MuJoCo's Newton solver reaches it only when it iterates to convergence; see
    /// [`newton_2dof`] for what it actually returns.
    #[inline]
    pub fn force(&self, q: f64, v: f64, a0: f64, inv_m: f64) -> f64 {
        let Some(row) = self.row(q, v) else {
            return 0.0;
        };
        let f = ((row.aref - row.jc * a0) / (inv_m + row.reg)).max(0.0);
        row.jc * f
    }
}

/// One active limit row: Jacobian sign `jc` on its dof, reference acceleration `aref`,
/// regulariser `R = (1 - imp) / imp * dof_invweight0` and `D = 1 / R`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LimitRow {
    pub jc: f64,
    pub aref: f64,
    pub reg: f64,
    pub d: f64,
}

/// `mjOption` defaults (not overridden by the dm_control XMLs): `tolerance`, `ls_tolerance`,
/// `ls_iterations`, `iterations`.
const SOLVER_TOLERANCE: f64 = 1e-8;
const LS_TOLERANCE: f64 = 0.01;
const LS_ITERATIONS: usize = 50;
const SOLVER_ITERATIONS: usize = 100;

#[inline]
fn mul2(m: &[[f64; 2]; 2], v: &[f64; 2]) -> [f64; 2] {
    [
        m[0][0] * v[0] + m[0][1] * v[1],
        m[1][0] * v[0] + m[1][1] * v[1],
    ]
}

#[inline]
fn solve2(m: &[[f64; 2]; 2], v: &[f64; 2]) -> [f64; 2] {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    [
        (m[1][1] * v[0] - m[0][1] * v[1]) / det,
        (m[0][0] * v[1] - m[1][0] * v[0]) / det,
    ]
}

#[inline]
fn dot2(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// A line-search point: step, cost change, first and second derivative.
#[derive(Debug, Clone, Copy)]
struct LsPoint {
    alpha: f64,
    cost: f64,
    d0: f64,
    d1: f64,
}

/// MuJoCo's constraint solver (`mj_fwdConstraint` with the default Newton solver:
/// `warmstart`, `mj_solPrimal`, `PrimalSearch` of engine_solver.c) for a 2-dof system with one
/// limit row on dof `dof`, returning `qacc`. Ported step by step, not replaced by the closed
/// form, because MuJoCo stops early: warm-started from the previous step's `qacc` with the row
/// inactive at that start, its first Newton direction ignores the row, and after that line
/// search the Newton decrement is already below tolerance, up to ~1e-3 from the optimum in
/// `qacc` (the 2.5e-6-per-step discrepancy the closed form had). `m` is the mass matrix, `qfrc`
/// the smooth force, `qacc_smooth = M^-1 qfrc`, `ws` MuJoCo's `qacc_warmstart`. Checked against
/// MuJoCo 4.0.1 (cross_check.rs, the `_limits` fixtures).
pub(crate) fn newton_2dof(
    m: &[[f64; 2]; 2],
    qfrc: &[f64; 2],
    qacc_smooth: &[f64; 2],
    ws: &[f64; 2],
    dof: usize,
    row: &LimitRow,
) -> [f64; 2] {
    let mut j = [0.0; 2];
    j[dof] = row.jc;
    let dd = row.d;
    // Constraint cost and force of an inequality row at jar = J qacc - aref.
    let constraint = |jar: f64| -> (f64, f64, bool) {
        if jar < 0.0 {
            (0.5 * dd * jar * jar, -dd * jar, true)
        } else {
            (0.0, 0.0, false)
        }
    };
    let gauss = |ma: &[f64; 2], qacc: &[f64; 2]| -> f64 {
        0.5 * (ma[0] - qfrc[0]) * (qacc[0] - qacc_smooth[0])
            + 0.5 * (ma[1] - qfrc[1]) * (qacc[1] - qacc_smooth[1])
    };

    // warmstart: the better of qacc_warmstart and qacc_smooth.
    let cost_ws = constraint(dot2(&j, ws) - row.aref).0 + gauss(&mul2(m, ws), ws);
    let cost_smooth = constraint(dot2(&j, qacc_smooth) - row.aref).0;
    let mut qacc = if cost_ws > cost_smooth {
        *qacc_smooth
    } else {
        *ws
    };

    // One island holding both dofs: scale = 1 / sum of M's diagonal.
    let scale = 1.0 / (m[0][0] + m[1][1]);
    let tol = SOLVER_TOLERANCE;
    let mut ma = mul2(m, &qacc);
    let mut jaref = dot2(&j, &qacc) - row.aref;
    let gradient_of = |ma: &[f64; 2], jaref: f64| -> ([f64; 2], [[f64; 2]; 2]) {
        let (_, f, active) = constraint(jaref);
        let grad = [ma[0] - qfrc[0] - j[0] * f, ma[1] - qfrc[1] - j[1] * f];
        let mut h = *m;
        if active {
            h[dof][dof] += dd;
        }
        (grad, h)
    };
    let (mut grad, mut h) = gradient_of(&ma, jaref);
    let mut mgrad = solve2(m, &grad);
    let norm = |v: &[f64; 2]| dot2(v, v).sqrt();
    // Zero-iteration exits: duality-gap certificate (and gradient), then Newton decrement.
    let flg_gradient = scale * norm(&grad) < tol;
    let mut done = flg_gradient && (0.5 * scale * dot2(&grad, &mgrad)).max(0.0) < tol;
    if !done {
        mgrad = solve2(&h, &grad);
        done = flg_gradient && (0.5 * scale * dot2(&grad, &mgrad)).max(0.0) < tol;
    }
    let mut search = [-mgrad[0], -mgrad[1]];
    let system = LimitedSystem { m, qfrc, j: &j, dd };
    let mut iter = 0;
    while !done && iter < SOLVER_ITERATIONS {
        let (alpha, ls_improvement, mv, jv) =
            line_search(&system, &ma, jaref, &search, scale, tol * LS_TOLERANCE);
        if alpha == 0.0 {
            break;
        }
        for i in 0..2 {
            qacc[i] += alpha * search[i];
            ma[i] += alpha * mv[i];
        }
        jaref += alpha * jv;
        (grad, h) = gradient_of(&ma, jaref);
        mgrad = solve2(&h, &grad);
        let improvement = scale * ls_improvement;
        let gradient = scale * norm(&grad);
        let decrement = (0.5 * scale * dot2(&grad, &mgrad)).max(0.0);
        iter += 1;
        if (improvement > 0.0 && improvement < tol) || gradient < tol || decrement < tol {
            break;
        }
        search = [-mgrad[0], -mgrad[1]];
    }
    qacc
}

/// The cost along a search direction, as `PrimalPrepare` sets it up: Gauss plus one
/// inequality row, relative to the cost at `alpha = 0`.
struct LsCost {
    jaref: f64,
    jv: f64,
    g: [f64; 2],
    q: [f64; 3],
    evals: usize,
}

impl LsCost {
    /// `PrimalEval`.
    fn eval(&mut self, alpha: f64) -> LsPoint {
        self.evals += 1;
        let x = self.jaref + alpha * self.jv;
        let cost0 = if self.jaref < 0.0 { self.q[0] } else { 0.0 };
        let (mut t0, mut t1, mut t2) = (0.0, self.g[0], self.g[1]);
        let mut cost = 0.0;
        if x < 0.0 {
            t0 += self.q[0] - cost0;
            t1 += self.q[1];
            t2 += self.q[2];
        } else {
            cost -= cost0;
        }
        cost += alpha * alpha * t2 + alpha * t1 + t0;
        let d1 = 2.0 * t2;
        LsPoint {
            alpha,
            cost,
            d0: 2.0 * alpha * t2 + t1,
            // MuJoCo's mjMINVAL guard (cannot trigger here: M is positive definite).
            d1: if d1 <= 0.0 { 1e-15 } else { d1 },
        }
    }

    /// `updateBracket`: moves `p` to the best candidate on its side; its next Newton point.
    fn update_bracket(&mut self, p: &mut LsPoint, cands: &[LsPoint; 3]) -> Option<LsPoint> {
        let mut flag = false;
        for c in cands {
            if (p.d0 < 0.0 && c.d0 < 0.0 && p.d0 < c.d0)
                || (p.d0 > 0.0 && c.d0 > 0.0 && p.d0 > c.d0)
            {
                *p = *c;
                flag = true;
            }
        }
        flag.then(|| self.eval(p.alpha - p.d0 / p.d1))
    }
}

/// What [`newton_2dof`] minimises over, fixed during the solve: the 2-dof system (mass matrix
/// `m`, smooth force `qfrc`) and its one limit row (Jacobian `j`, `dd` the row's `D = 1 / R`).
struct LimitedSystem<'a> {
    m: &'a [[f64; 2]; 2],
    qfrc: &'a [f64; 2],
    j: &'a [f64; 2],
    dd: f64,
}

/// MuJoCo's `PrimalSearch` (Newton line search on the piecewise-quadratic cost along `v`) for
/// the one inequality row of `system`, from the point with `M qacc = ma` and `J qacc - aref =
/// jaref`; returns `(alpha, improvement, M v, J v)`.
fn line_search(
    system: &LimitedSystem<'_>,
    ma: &[f64; 2],
    jaref: f64,
    v: &[f64; 2],
    scale: f64,
    tolerance: f64,
) -> (f64, f64, [f64; 2], f64) {
    let LimitedSystem { m, qfrc, j, dd } = *system;
    let mv = mul2(m, v);
    let jv = dot2(j, v);
    let snorm = dot2(v, v).sqrt();
    if snorm < 1e-15 {
        // mjMINVAL: search vector too small.
        return (0.0, 0.0, mv, jv);
    }
    let gtol = tolerance * snorm / scale;
    let dj0 = dd * jaref;
    let mut ls = LsCost {
        jaref,
        jv,
        g: [dot2(v, ma) - dot2(qfrc, v), 0.5 * dot2(v, &mv)],
        q: [0.5 * (jaref * dj0), jv * dj0, 0.5 * (jv * dd * jv)],
        evals: 0,
    };
    let found = |p: LsPoint| (p.alpha, -p.cost, mv, jv);

    let p0 = ls.eval(0.0);
    let mut p1 = ls.eval(p0.alpha - p0.d0 / p0.d1);
    if p1.d0.abs() < gtol && (p1.alpha == 0.0 || p1.cost < 0.0) {
        return found(p1);
    }
    let dir = if p1.d0 < 0.0 { 1.0 } else { -1.0 };

    // One-sided search.
    let mut p2 = p0;
    while p1.d0 * dir <= -gtol && ls.evals < LS_ITERATIONS {
        p2 = p1;
        p1 = ls.eval(p1.alpha - p1.d0 / p1.d1);
        if p1.d0.abs() < gtol && p1.cost < 0.0 {
            return found(p1);
        }
    }
    if ls.evals >= LS_ITERATIONS {
        return found(p1);
    }

    // Bracketed search.
    let mut p2next = p1;
    let mut p1next = ls.eval(p1.alpha - p1.d0 / p1.d1);
    while ls.evals < LS_ITERATIONS {
        let pmid = ls.eval(0.5 * (p1.alpha + p2.alpha));
        let cands = [p1next, p2next, pmid];
        let mut best: Option<LsPoint> = None;
        for c in cands {
            if c.d0.abs() < gtol && best.is_none_or(|b| c.cost < b.cost) {
                best = Some(c);
            }
        }
        if let Some(b) = best {
            return found(b);
        }
        let b1 = ls.update_bracket(&mut p1, &cands);
        if let Some(n) = b1 {
            p1next = n;
        }
        let b2 = ls.update_bracket(&mut p2, &cands);
        if let Some(n) = b2 {
            p2next = n;
        }
        if b1.is_none() && b2.is_none() {
            return found(pmid);
        }
    }
    if p1.cost <= p2.cost && p1.cost < 0.0 {
        found(p1)
    } else if p2.cost <= p1.cost && p2.cost < 0.0 {
        found(p2)
    } else {
        (0.0, 0.0, mv, jv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerance_matches_closed_forms() {
        // Gaussian with value 0.1 at the margin is 0.1^(d^2).
        let x: f64 = 0.7;
        let g = tolerance(x, 0.0, 0.0, 2.0, Sigmoid::Gaussian, 0.1);
        assert!((g - 0.1f64.powf((x / 2.0).powi(2))).abs() < 1e-15);
        assert_eq!(tolerance(0.5, 0.0, 0.0, 1.0, Sigmoid::Quadratic, 0.0), 0.75);
        assert_eq!(tolerance(1.5, 0.0, 0.0, 1.0, Sigmoid::Quadratic, 0.0), 0.0);
        assert_eq!(tolerance(0.3, 0.0, 0.5, 0.0, Sigmoid::Gaussian, 0.1), 1.0);
        assert_eq!(tolerance(0.6, 0.0, 0.5, 0.0, Sigmoid::Gaussian, 0.1), 0.0);
        assert!((tolerance(2.0, 0.0, 1.0, 0.5, Sigmoid::Linear, 0.5) - 0.0).abs() < 1e-15);
        assert!((tolerance(1.5, 0.0, 1.0, 0.5, Sigmoid::Linear, 0.5) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn limit_pushes_back_only_when_violated() {
        let lim = SoftLimit::new(-1.0, 1.0, 0.08, 1.0);
        assert_eq!(lim.force(0.5, 3.0, 1.0, 1.0), 0.0);
        assert!(lim.force(1.01, 0.0, 0.0, 1.0) < 0.0);
        assert!(lim.force(-1.01, 0.0, 0.0, 1.0) > 0.0);
        // Moving away fast from the bound with a large away-acceleration: no pull (one-sided).
        assert_eq!(lim.force(1.0001, -100.0, -1e4, 1.0), 0.0);
    }

    /// Cold-started (from `qacc_smooth`), the solver port reaches the closed-form optimum:
    /// one exact Newton step when the row is active there, a zero-iteration exit otherwise.
    #[test]
    fn newton_from_smooth_reaches_the_closed_form() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let lim = SoftLimit::new(-1.0, 1.0, 0.08, 0.9);
        let mut active = 0;
        for _ in 0..2000 {
            let m01 = rng.random_range(-0.05..0.05);
            let m = [[1.1, m01], [m01, 0.0344]];
            let qfrc = [rng.random_range(-20.0..20.0), rng.random_range(-1.0..1.0)];
            let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
            // Near either bound, inside the solimp width too.
            let q = side * rng.random_range(0.99..1.05);
            let v = rng.random_range(-3.0..3.0);
            let smooth = solve2(&m, &qfrc);
            let Some(row) = lim.row(q, v) else { continue };
            let inv = solve2(&m, &[1.0, 0.0]);
            let f = lim.force(q, v, smooth[0], inv[0]);
            active += usize::from(f != 0.0);
            let exact = [smooth[0] + inv[0] * f, smooth[1] + inv[1] * f];
            let got = newton_2dof(&m, &qfrc, &smooth, &smooth, 0, &row);
            let scale = 1.0 + exact[0].abs().max(exact[1].abs());
            for i in 0..2 {
                assert!(
                    (got[i] - exact[i]).abs() < 1e-12 * scale,
                    "{got:?} vs {exact:?}"
                );
            }
        }
        assert!(active > 100, "only {active} cases with the limit pushing");
    }
}
