//! Gradient checks: every op against finite differences (f64), hand-derived cases, and
//! composite graphs (an MLP, a 10-step Euler rollout of an MLP vector field).

use dynode_autodiff::{
    Activation, GradcheckConfig, Init, Mlp, MlpConfig, Module, Param, SimdLevel, Tape, Var,
    gradcheck, with_simd_level,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A parameter with values drawn from `U(lo, hi)`, away from kinks when `lo > 0`.
fn param(tape: &Tape<f64>, name: &str, r: usize, c: usize, lo: f64, hi: f64, seed: u64) -> Param {
    let mut g = rng(seed);
    let data: Vec<f64> = (0..r * c).map(|_| g.random_range(lo..hi)).collect();
    tape.param(name, data, r, c)
}

/// A fixed random weighting, so the loss depends on every output element differently.
fn weights(r: usize, c: usize, seed: u64) -> Vec<f64> {
    let mut g = rng(seed);
    (0..r * c).map(|_| g.random_range(-1.0..1.0)).collect()
}

fn weighted_sum<'t>(y: Var<'t, f64>, seed: u64) -> Var<'t, f64> {
    let (r, c) = y.shape();
    let w = y.tape().constant(&weights(r, c, seed), r, c);
    (y * w).sum()
}

fn check(tape: &Tape<f64>, params: &[Param], f: impl for<'t> Fn(&'t Tape<f64>) -> Var<'t, f64>) {
    let report = gradcheck(
        tape,
        params,
        |t| weighted_sum(f(t), 99),
        GradcheckConfig::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(report.checked > 0);
}

macro_rules! unary_check {
    ($name:ident, $lo:expr, $hi:expr, $x:ident => $body:expr) => {
        #[test]
        fn $name() {
            let tape = Tape::<f64>::new();
            // Mixed signs (where the domain allows) exercise both branches of piecewise ops.
            let p = param(&tape, "x", 4, 3, $lo, $hi, 1);
            check(&tape, &[p], |t| {
                let $x = t.var(p);
                $body
            });
        }
    };
}

unary_check!(grad_exp, -2.0, 2.0, x => x.exp());
unary_check!(grad_ln, 0.2, 3.0, x => x.ln());
unary_check!(grad_sqrt, 0.2, 3.0, x => x.sqrt());
unary_check!(grad_square, -2.0, 2.0, x => x.square());
unary_check!(grad_abs, -2.0, 2.0, x => x.abs());
unary_check!(grad_tanh, -2.0, 2.0, x => x.tanh());
unary_check!(grad_sigmoid, -4.0, 4.0, x => x.sigmoid());
unary_check!(grad_relu, -2.0, 2.0, x => x.relu());
unary_check!(grad_elu, -2.0, 2.0, x => x.elu());
unary_check!(grad_silu, -4.0, 4.0, x => x.silu());
unary_check!(grad_softplus, -4.0, 4.0, x => x.softplus());
unary_check!(grad_neg, -2.0, 2.0, x => -x);
unary_check!(grad_clamp, -2.0, 2.0, x => x.clamp(-0.7, 0.9));
unary_check!(grad_scale_shift, -2.0, 2.0, x => x.scale_shift(-1.5, 0.25));
unary_check!(grad_scalar_ops, -2.0, 2.0, x => ((x + 1.0) * 2.0 - 0.5) / 4.0);
unary_check!(grad_scalar_lhs_ops, 0.5, 2.0, x => (2.0 - x) + 3.0 * x + (1.0 + x));
unary_check!(grad_sum, -2.0, 2.0, x => x.sum());
unary_check!(grad_mean, -2.0, 2.0, x => x.mean());
unary_check!(grad_sum_over_rows, -2.0, 2.0, x => x.sum_over_rows());
unary_check!(grad_mean_over_rows, -2.0, 2.0, x => x.mean_over_rows());
unary_check!(grad_sum_over_cols, -2.0, 2.0, x => x.sum_over_cols());
unary_check!(grad_mean_over_cols, -2.0, 2.0, x => x.mean_over_cols());
unary_check!(grad_slice_cols, -2.0, 2.0, x => x.slice_cols(1, 2));
unary_check!(grad_slice_rows, -2.0, 2.0, x => x.slice_rows(1, 2));
unary_check!(grad_reuse_same_input, -2.0, 2.0, x => x * x + x);

/// Binary ops over every broadcasting pattern: same shape, `[1, c]` row, `[r, 1]` column,
/// `[1, 1]` scalar, on either side.
fn binary_all_shapes(
    op: impl for<'t> Fn(Var<'t, f64>, Var<'t, f64>) -> Var<'t, f64> + Copy,
    lo: f64,
    hi: f64,
) {
    for (sa, sb) in [
        ((4, 3), (4, 3)),
        ((4, 3), (1, 3)),
        ((1, 3), (4, 3)),
        ((4, 3), (4, 1)),
        ((4, 1), (4, 3)),
        ((4, 3), (1, 1)),
        ((1, 1), (4, 3)),
        ((4, 1), (1, 3)),
    ] {
        let tape = Tape::<f64>::new();
        let a = param(&tape, "a", sa.0, sa.1, lo, hi, 2);
        let b = param(&tape, "b", sb.0, sb.1, lo, hi, 3);
        let report = gradcheck(
            &tape,
            &[a, b],
            |t| weighted_sum(op(t.var(a), t.var(b)), 7),
            GradcheckConfig::default(),
        );
        if let Err(e) = report {
            panic!("shapes {sa:?} {sb:?}: {e}");
        }
    }
}

#[test]
fn grad_add() {
    binary_all_shapes(|a, b| a + b, -2.0, 2.0);
}
#[test]
fn grad_sub() {
    binary_all_shapes(|a, b| a - b, -2.0, 2.0);
}
#[test]
fn grad_mul() {
    binary_all_shapes(|a, b| a * b, -2.0, 2.0);
}
#[test]
fn grad_div() {
    binary_all_shapes(|a, b| a / b, 0.5, 2.0);
}
#[test]
fn grad_minimum() {
    binary_all_shapes(|a, b| a.minimum(b), -2.0, 2.0);
}
#[test]
fn grad_maximum() {
    binary_all_shapes(|a, b| a.maximum(b), -2.0, 2.0);
}

#[test]
fn grad_matmul_all_transpose_variants() {
    let tape = Tape::<f64>::new();
    let a = param(&tape, "a", 4, 3, -1.0, 1.0, 4); // [4, 3]
    let b = param(&tape, "b", 3, 5, -1.0, 1.0, 5); // [3, 5]
    let bt = param(&tape, "bt", 5, 3, -1.0, 1.0, 6); // [5, 3]
    let at = param(&tape, "at", 3, 4, -1.0, 1.0, 7); // [3, 4]
    check(&tape, &[a, b], |t| t.var(a).matmul(t.var(b)));
    check(&tape, &[a, bt], |t| t.var(a).matmul_t(t.var(bt)));
    check(&tape, &[at, b], |t| t.var(at).t_matmul(t.var(b)));
}

#[test]
fn grad_linear() {
    let tape = Tape::<f64>::new();
    let x = param(&tape, "x", 4, 3, -1.0, 1.0, 15);
    let w = param(&tape, "w", 3, 5, -1.0, 1.0, 16);
    let b = param(&tape, "b", 1, 5, -1.0, 1.0, 17);
    check(&tape, &[x, w, b], |t| t.var(x).linear(t.var(w), t.var(b)));
    // Same values as matmul + bias.
    let fused = tape.var(x).linear(tape.var(w), tape.var(b)).to_vec();
    let split = (tape.var(x).matmul(tape.var(w)) + tape.var(b)).to_vec();
    assert_eq!(fused, split);
    assert!(tape.var(x).try_linear(tape.var(w), tape.var(x)).is_err());
}

/// The fused layer + activation node: gradients against finite differences, and values and
/// gradients bit for bit those of `linear` followed by the activation, for every activation
/// (fused or not) and every SIMD level of this machine.
#[test]
fn grad_linear_act_and_fused_equals_split() {
    for act in Activation::ALL {
        let mut tape = Tape::<f64>::new();
        let x = param(&tape, "x", 5, 3, -1.0, 1.0, 18);
        let w = param(&tape, "w", 3, 7, -1.0, 1.0, 19);
        let b = param(&tape, "b", 1, 7, -1.0, 1.0, 20);
        check(&tape, &[x, w, b], |t| {
            // Used twice, so the layer's output gradient has two contributions.
            let y = t.var(x).linear_act(t.var(w), t.var(b), act);
            y * 2.0 + y.square()
        });
        let grads = |tape: &mut Tape<f64>, fused: bool| {
            tape.zero_grad(&[x, w, b]);
            tape.reset();
            let (xv, wv, bv) = (tape.var(x), tape.var(w), tape.var(b));
            let y = if fused {
                xv.linear_act(wv, bv, act)
            } else {
                act.apply(xv.linear(wv, bv))
            };
            let values = y.to_vec();
            tape.backward(weighted_sum(y.square(), 3)).unwrap();
            let mut out: Vec<u64> = values.iter().map(|v| v.to_bits()).collect();
            for p in [x, w, b] {
                out.extend(tape.grad(p).iter().map(|v| v.to_bits()));
            }
            out
        };
        let split = grads(&mut tape, false);
        for level in SimdLevel::available() {
            let fused = with_simd_level(level, || grads(&mut tape, true)).unwrap();
            assert_eq!(fused, split, "{act:?} at {level}");
        }
    }
}

#[test]
fn grad_concat() {
    let tape = Tape::<f64>::new();
    let a = param(&tape, "a", 4, 2, -1.0, 1.0, 8);
    let b = param(&tape, "b", 4, 3, -1.0, 1.0, 9);
    let c = param(&tape, "c", 2, 3, -1.0, 1.0, 10);
    check(&tape, &[a, b], |t| {
        t.concat_cols(&[t.var(a), t.var(b), t.var(a)])
    });
    check(&tape, &[b, c], |t| t.concat_rows(&[t.var(b), t.var(c)]));
}

#[test]
fn grad_lin_comb() {
    let tape = Tape::<f64>::new();
    let y = param(&tape, "y", 3, 2, -1.0, 1.0, 11);
    let k1 = param(&tape, "k1", 3, 2, -1.0, 1.0, 12);
    let k2 = param(&tape, "k2", 3, 2, -1.0, 1.0, 13);
    check(&tape, &[y, k1, k2], |t| {
        let (y, k1, k2) = (t.var(y), t.var(k1), t.var(k2));
        t.lin_comb(y, &[(0.5, k1), (-2.0, k2), (0.25, y)]).tanh()
    });
}

#[test]
fn detach_stops_the_gradient() {
    let tape = Tape::<f64>::new();
    let x = param(&tape, "x", 2, 2, 0.5, 1.0, 14);
    let xv = tape.var(x);
    let loss = (xv * xv.detach()).sum();
    tape.backward(loss).unwrap();
    // d/dx sum(x * c) = c = x (not 2x).
    let want = tape.param_value(x).to_vec();
    assert_eq!(&*tape.grad(x), want.as_slice());
}

#[test]
fn hand_derived_linear_layer() {
    // y = x W + b, L = sum(y): dW = xᵀ 1, db = column counts.
    let tape = Tape::<f64>::new();
    let w = tape.param("w", vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3);
    let b = tape.param("b", vec![0.5, -0.5, 1.0], 1, 3);
    let x = tape.constant(&[1.0, 2.0, 3.0, 4.0], 2, 2);
    let y = x.matmul(tape.var(w)) + tape.var(b);
    assert_eq!(y.to_vec(), vec![9.5, 11.5, 16.0, 19.5, 25.5, 34.0]);
    tape.backward(y.sum()).unwrap();
    assert_eq!(&*tape.grad(w), &[4.0, 4.0, 4.0, 6.0, 6.0, 6.0]);
    assert_eq!(&*tape.grad(b), &[2.0, 2.0, 2.0]);
}

#[test]
fn hand_derived_l1_loss() {
    // L = mean |p - t|: dL/dp = sign(p - t) / n.
    let tape = Tape::<f64>::new();
    let p = tape.param("p", vec![1.0, -2.0, 0.5, 3.0], 1, 4);
    let t = tape.constant(&[0.0, 0.0, 1.0, 1.0], 1, 4);
    let loss = (tape.var(p) - t).abs().mean();
    assert_eq!(loss.item(), (1.0 + 2.0 + 0.5 + 2.0) / 4.0);
    tape.backward(loss).unwrap();
    assert_eq!(&*tape.grad(p), &[0.25, -0.25, -0.25, 0.25]);
}

#[test]
fn grad_mlp_every_activation() {
    for act in [
        Activation::Tanh,
        Activation::Sigmoid,
        Activation::Elu,
        Activation::Silu,
        Activation::Softplus,
        Activation::Relu,
    ] {
        let tape = Tape::<f64>::new();
        let cfg = MlpConfig::new(3, &[8, 8], 2, act, Activation::Identity)
            .with_init(Init::XavierUniform { gain: 1.0 });
        let mlp = Mlp::new(&tape, "mlp", &cfg, &mut rng(20));
        let xs = weights(5, 3, 21);
        let report = gradcheck(
            &tape,
            &mlp.params(),
            |t| weighted_sum(mlp.forward(t.constant(&xs, 5, 3)), 22),
            GradcheckConfig::default(),
        );
        if let Err(e) = report {
            panic!("{act:?}: {e}");
        }
    }
}

#[test]
fn grad_euler_rollout_of_an_mlp_vector_field() {
    // s_{k+1} = s_k + dt f(s_k, a_k), 10 steps, L1 path loss: the DyNODE-Euler graph.
    let tape = Tape::<f64>::new();
    let cfg = MlpConfig::new(3, &[16, 16], 2, Activation::Elu, Activation::Identity)
        .with_init(Init::Orthogonal { gain: 1.0 });
    let f = Mlp::new(&tape, "f", &cfg, &mut rng(30));
    let (batch, steps, dt) = (4, 10, 0.1);
    let s0 = weights(batch, 2, 31);
    let actions: Vec<Vec<f64>> = (0..steps).map(|k| weights(batch, 1, 40 + k)).collect();
    let targets: Vec<Vec<f64>> = (0..steps).map(|k| weights(batch, 2, 60 + k)).collect();
    let report = gradcheck(
        &tape,
        &f.params(),
        |t| {
            let mut s = t.constant(&s0, batch, 2);
            let mut loss = t.scalar(0.0);
            for k in 0..steps as usize {
                let a = t.constant(&actions[k], batch, 1);
                let ds = f.forward(t.concat_cols(&[s, a]));
                s = t.lin_comb(s, &[(dt, ds)]);
                // Shifted so no residual sits exactly at the kink of |.|.
                let target = t.constant(&targets[k], batch, 2);
                loss = loss + (s - target).abs().mean();
            }
            loss / steps as f64
        },
        GradcheckConfig::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    // 3·16+16 + 16·16+16 + 16·2+2 parameters, every one checked.
    assert_eq!(report.checked, 370);
}

#[test]
fn frozen_parameters_get_no_gradient() {
    let tape = Tape::<f64>::new();
    let a = tape.param("a", vec![2.0], 1, 1);
    let b = tape.param("b", vec![3.0], 1, 1);
    tape.set_trainable(b, false);
    let loss = tape.var(a) * tape.var(b);
    tape.backward(loss).unwrap();
    assert_eq!(tape.grad(a)[0], 3.0);
    assert_eq!(tape.grad(b)[0], 0.0);
}
