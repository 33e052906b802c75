//! The vector field `dy/dt = f(t, y, args)`: [`VectorField`], its blanket impl for closures, and
//! [`InPlace`] for allocation-free fields on `Vec<f64>`.
//!
//! `args` carries whatever is held constant over the solve (DyNODE: the action over one control
//! step). The field knows nothing of the solver or the step-size controller.

/// A vector field `dy/dt = f(t, y, args)` on states `S`, with arguments `A` held constant over a
/// solve.
///
/// Any closure `Fn(f64, &S, &A) -> S` is a vector field. Annotate the closure's argument types:
/// ```
/// use dynode_ode::{VectorField, solve_fixed, RK4};
/// // Exponential decay with the rate as the argument.
/// let f = |_t: f64, y: &f64, k: &f64| -k * y;
/// assert_eq!(f.eval(0.0, &2.0, &0.5), -1.0);
/// let sol = solve_fixed(&f, &RK4, 0.0, 1.0, &1.0, &0.5, 10).unwrap();
/// assert!((sol.y1 - (-0.5f64).exp()).abs() < 1e-7);
/// ```
pub trait VectorField<S, A: ?Sized = ()> {
    /// The time derivative of the state at `(t, y)`.
    fn eval(&self, t: f64, y: &S, args: &A) -> S;

    /// As [`eval`](Self::eval), written into `out` (which may hold anything on entry). Override to
    /// reuse `out`'s storage; the default assigns the result of `eval`.
    fn eval_into(&self, t: f64, y: &S, args: &A, out: &mut S) {
        *out = self.eval(t, y, args);
    }
}

impl<S, A: ?Sized, F> VectorField<S, A> for F
where
    F: Fn(f64, &S, &A) -> S + ?Sized,
{
    fn eval(&self, t: f64, y: &S, args: &A) -> S {
        self(t, y, args)
    }
}

/// An in-place vector field on `Vec<f64>`: wraps a closure `Fn(t, y, args, dy)` that writes the
/// derivative into `dy` (of `y`'s length). With an [`ExplicitRk`](crate::ExplicitRk) stepper that
/// is kept between calls, fixed-step and adaptive solves then allocate nothing per step.
///
/// ```
/// use dynode_ode::{ExplicitRk, InPlace, RK4};
/// let osc = InPlace(|_t: f64, y: &[f64], _: &(), dy: &mut [f64]| {
///     dy[0] = y[1];
///     dy[1] = -y[0];
/// });
/// let mut rk = ExplicitRk::new(&RK4);
/// let mut y = vec![1.0, 0.0];
/// rk.integrate_fixed(&osc, 0.0, std::f64::consts::PI, 100, &mut y, &()).unwrap();
/// assert!((y[0] + 1.0).abs() < 1e-7 && y[1].abs() < 1e-7);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct InPlace<F>(pub F);

impl<A: ?Sized, F> VectorField<Vec<f64>, A> for InPlace<F>
where
    F: Fn(f64, &[f64], &A, &mut [f64]),
{
    fn eval(&self, t: f64, y: &Vec<f64>, args: &A) -> Vec<f64> {
        let mut dy = vec![0.0; y.len()];
        (self.0)(t, y, args, &mut dy);
        dy
    }

    fn eval_into(&self, t: f64, y: &Vec<f64>, args: &A, out: &mut Vec<f64>) {
        out.resize(y.len(), 0.0);
        (self.0)(t, y, args, out);
    }
}
