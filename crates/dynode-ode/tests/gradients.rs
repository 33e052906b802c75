//! Gradients of a loss through RK4, Euler and Dopri5 solves on autodiff tensors agree with
//! central finite differences (the autodiff crate's `gradcheck`, in f64). Needs the `autodiff`
//! feature (`required-features` in Cargo.toml).

use dynode_autodiff::{GradcheckConfig, Param, Tape, Var, gradcheck};
use dynode_ode::{
    AdaptiveOptions, ButcherTableau, DOPRI5, EULER, ExplicitRk, RK4, VectorField, solve_adaptive,
};

const STATE: usize = 2;
const ACTION: usize = 1;
const HIDDEN: usize = 8;
const BATCH: usize = 3;

/// Parameters of a DyNODE-style field `f(s, a) = tanh([s, a] W1 + b1) W2 + b2`, plus the
/// initial states (a parameter too, so the gradient w.r.t. y0 is checked).
struct Params {
    w1: Param,
    b1: Param,
    w2: Param,
    b2: Param,
    y0: Param,
}

/// Deterministic, well-scaled values.
fn values(n: usize, seed: f64, scale: f64) -> Vec<f64> {
    (0..n)
        .map(|i| scale * (seed + 1.7 * i as f64).sin())
        .collect()
}

fn params(tape: &Tape<f64>) -> Params {
    let inp = STATE + ACTION;
    Params {
        w1: tape.param("w1", values(inp * HIDDEN, 0.3, 0.8), inp, HIDDEN),
        b1: tape.param("b1", values(HIDDEN, 1.1, 0.1), 1, HIDDEN),
        w2: tape.param("w2", values(HIDDEN * STATE, 2.3, 0.6), HIDDEN, STATE),
        b2: tape.param("b2", values(STATE, 0.7, 0.1), 1, STATE),
        y0: tape.param("y0", values(BATCH * STATE, 0.5, 1.0), BATCH, STATE),
    }
}

/// The vector field as a struct (how DyNODE implements it): the action is the argument.
struct Field<'t> {
    tape: &'t Tape<f64>,
    w1: Var<'t, f64>,
    b1: Var<'t, f64>,
    w2: Var<'t, f64>,
    b2: Var<'t, f64>,
}

impl<'t> VectorField<Var<'t, f64>, Var<'t, f64>> for Field<'t> {
    fn eval(&self, _t: f64, s: &Var<'t, f64>, a: &Var<'t, f64>) -> Var<'t, f64> {
        let x = self.tape.concat_cols(&[*s, *a]);
        (x.matmul(self.w1) + self.b1).tanh().matmul(self.w2) + self.b2
    }
}

fn field<'t>(tape: &'t Tape<f64>, p: &Params) -> Field<'t> {
    Field {
        tape,
        w1: tape.var(p.w1),
        b1: tape.var(p.b1),
        w2: tape.var(p.w2),
        b2: tape.var(p.b2),
    }
}

/// The action of control step `k` for the batch: `[BATCH, ACTION]`.
fn action<'t>(tape: &'t Tape<f64>, k: usize) -> Var<'t, f64> {
    tape.constant(&values(BATCH * ACTION, k as f64, 1.0), BATCH, ACTION)
}

/// A DyNODE path loss: roll out `horizon` control steps of `dt` with `m` fixed sub-steps each,
/// the action held constant over each control step; squared distance of every predicted state
/// to a target (smooth, so finite differences are accurate).
fn fixed_rollout<'t>(
    tape: &'t Tape<f64>,
    p: &Params,
    tableau: &ButcherTableau,
    horizon: usize,
    m: usize,
) -> Var<'t, f64> {
    let f = field(tape, p);
    let mut rk = ExplicitRk::new(tableau);
    let mut s = tape.var(p.y0);
    let dt = 0.1;
    let mut loss = tape.scalar(0.0);
    for k in 0..horizon {
        let a = action(tape, k);
        let t0 = k as f64 * dt;
        rk.integrate_fixed(&f, t0, t0 + dt, m, &mut s, &a).unwrap();
        let target = tape.constant(&values(BATCH * STATE, 3.0 + k as f64, 0.5), BATCH, STATE);
        loss = loss + (s - target).square().mean();
    }
    loss
}

fn all(p: &Params) -> Vec<Param> {
    vec![p.w1, p.b1, p.w2, p.b2, p.y0]
}

#[test]
fn rk4_rollout_gradients_match_finite_differences() {
    // The params are created in the same order on every fresh tape, so handles match.
    let tape = Tape::<f64>::new();
    let p = params(&tape);
    let report = gradcheck(
        &tape,
        &all(&p),
        |t| fixed_rollout(t, &p, &RK4, 5, 2),
        GradcheckConfig::default(),
    )
    .unwrap();
    eprintln!(
        "gradcheck rk4 H=5 m=2: {} elements, max abs err {:.2e}, max rel err {:.2e}",
        report.checked, report.max_abs_err, report.max_rel_err
    );
    assert_eq!(report.checked, 3 * 8 + 8 + 8 * 2 + 2 + 3 * 2);
}

#[test]
fn euler_rollout_gradients_match_finite_differences() {
    let tape = Tape::<f64>::new();
    let p = params(&tape);
    gradcheck(
        &tape,
        &all(&p),
        |t| fixed_rollout(t, &p, &EULER, 10, 1),
        GradcheckConfig::default(),
    )
    .unwrap();
}

/// Dopri5, adaptive, with dense output at the loss times. Finite differences perturb the
/// parameters, which moves the accepted step sizes (continuously: the controller is smooth
/// between rejections), while the autodiff gradient treats step sizes as constants. With a
/// tight tolerance both equal the exact solution's gradient to O(tol), hence the tolerances
/// of the check: rtol 1e-5 with rtol = atol = 1e-10 in the solve.
#[test]
fn dopri5_adaptive_gradients_match_finite_differences() {
    fn loss<'t>(tape: &'t Tape<f64>, p: &Params) -> Var<'t, f64> {
        let f = field(tape, p);
        let a = action(tape, 0);
        let y0 = tape.var(p.y0);
        let opts = AdaptiveOptions::with_tolerances(1e-10, 1e-10);
        let ts = [0.25, 0.5, 0.75, 1.0];
        let sol = solve_adaptive(&f, &DOPRI5, 0.0, 1.0, &y0, &a, &ts, &opts).unwrap();
        assert!(sol.stats.steps > 5, "{:?}", sol.stats);
        let mut l = tape.scalar(0.0);
        for (k, y) in sol.ys.iter().enumerate() {
            let target = tape.constant(&values(BATCH * STATE, k as f64, 0.5), BATCH, STATE);
            l = l + (*y - target).square().mean();
        }
        l
    }
    let tape = Tape::<f64>::new();
    let p = params(&tape);
    let report = gradcheck(
        &tape,
        &all(&p),
        |t| loss(t, &p),
        GradcheckConfig {
            eps: 1e-5,
            atol: 1e-8,
            rtol: 1e-5,
        },
    )
    .unwrap();
    eprintln!(
        "gradcheck dopri5 adaptive: {} elements, max abs err {:.2e}, max rel err {:.2e}",
        report.checked, report.max_abs_err, report.max_rel_err
    );
}

/// The tensor path computes the same numbers as the plain f64 path (same operations, same
/// order), and an f32 tape agrees to f32 precision.
#[test]
fn tensor_and_f64_paths_agree() {
    let f64_field = |_t: f64, y: &Vec<f64>, k: &f64| y.iter().map(|v| -k * v * v).collect();
    let y0 = vec![1.0, 0.5, 2.0];
    let opts = AdaptiveOptions::with_tolerances(1e-8, 1e-10);
    let plain = solve_adaptive(&f64_field, &DOPRI5, 0.0, 2.0, &y0, &0.7, &[1.0], &opts).unwrap();

    fn on_tape<'t, T: dynode_autodiff::Scalar>(
        tape: &'t Tape<T>,
        y0: &[f64],
        opts: &AdaptiveOptions,
    ) -> (Vec<f64>, Vec<f64>, dynode_ode::Stats)
    where
        Var<'t, T>: std::ops::Mul<T, Output = Var<'t, T>>,
    {
        let k = T::from_f64(-0.7);
        let f = |_t: f64, y: &Var<'t, T>, _: &()| y.square() * k;
        let data: Vec<T> = y0.iter().map(|&v| T::from_f64(v)).collect();
        let y = tape.constant(&data, 1, y0.len());
        let sol = solve_adaptive(&f, &DOPRI5, 0.0, 2.0, &y, &(), &[1.0], opts).unwrap();
        let conv = |v: Var<'t, T>| v.to_vec().into_iter().map(T::to_f64).collect();
        (conv(sol.y1), conv(sol.ys[0]), sol.stats)
    }
    let tape64 = Tape::<f64>::new();
    let (y1, ym, stats) = on_tape(&tape64, &y0, &opts);
    // Same field values up to the order of the multiplication (-k v v vs v² (-k)): the
    // results agree to rounding, and the step sequence is identical.
    assert_eq!(stats, plain.stats);
    for (a, b) in y1.iter().zip(&plain.y1).chain(ym.iter().zip(&plain.ys[0])) {
        assert!((a - b).abs() < 1e-14, "{a} vs {b}");
    }
    let tape32 = Tape::<f32>::new();
    let (y1, _, _) = on_tape(&tape32, &y0, &opts);
    for (a, b) in y1.iter().zip(&plain.y1) {
        assert!((a - b).abs() < 1e-5, "f32 {a} vs f64 {b}");
    }
}
