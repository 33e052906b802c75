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

    /// The generalised constraint force on the dof (0 when the limit is inactive), given its
    /// position `q`, velocity `v`, unconstrained acceleration `a0` and `inv_m = (M^-1)_jj`.
    #[inline]
    pub fn force(&self, q: f64, v: f64, a0: f64, inv_m: f64) -> f64 {
        // Distance to the violated bound (negative when active) and the Jacobian sign.
        let (r, jc) = if q > self.hi {
            (self.hi - q, -1.0)
        } else if q < self.lo {
            (q - self.lo, 1.0)
        } else {
            return 0.0;
        };
        if r >= 0.0 {
            return 0.0;
        }
        let dist = r.abs();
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
        let f = ((aref - jc * a0) / (inv_m + reg)).max(0.0);
        jc * f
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
}
