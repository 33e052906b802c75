//! Workloads of dynode-autodiff: `nn_onestep_b128` (the NN baseline's training step) and the
//! faer matrix-product rate on the same shapes, which gives the roofline fraction, and the
//! fraction of the core's FMA peak the step's products reach.

use dynode_autodiff::{
    Activation, Adam, AdamConfig, Mlp, MlpConfig, Module, Scalar, SimdLevel, Tape, simd_level,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::{Measurement, Workload, steps_per_second};

pub fn workloads() -> Vec<Workload> {
    vec![Workload {
        name: "nn_onestep_b128",
        run: nn_onestep_b128,
    }]
}

/// One matrix product `op(A) op(B)` with `op(A): [m, k]`, `op(B): [k, n]`.
#[derive(Clone, Copy, Debug)]
pub struct Gemm {
    pub m: usize,
    pub k: usize,
    pub n: usize,
    pub ta: bool,
    pub tb: bool,
}

impl Gemm {
    pub fn flops(&self) -> f64 {
        2.0 * (self.m * self.k * self.n) as f64
    }
}

/// The products of one forward + backward pass of an MLP with `widths` on a batch, as the
/// tape performs them: forward `x W`, backward `xᵀ g` (weight) and, except for the first
/// layer when the input needs no gradient, `g Wᵀ` (input).
pub fn mlp_gemms(batch: usize, widths: &[usize], input_grad: bool) -> Vec<Gemm> {
    let mut out = Vec::new();
    for (i, w) in widths.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        out.push(Gemm {
            m: batch,
            k: a,
            n: b,
            ta: false,
            tb: false,
        });
        out.push(Gemm {
            m: a,
            k: batch,
            n: b,
            ta: true,
            tb: false,
        });
        if i > 0 || input_grad {
            out.push(Gemm {
                m: batch,
                k: b,
                n: a,
                ta: false,
                tb: true,
            });
        }
    }
    out
}

/// Seconds one pass over `gemms` takes with faer (f32, on `--threads` threads like the
/// workloads), and the GFLOP/s it reaches.
pub fn time_gemms(gemms: &[Gemm], secs: f64) -> (f64, f64) {
    let bufs: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = gemms
        .iter()
        .map(|g| {
            (
                vec![0.5f32; g.m * g.k],
                vec![0.25f32; g.k * g.n],
                vec![0f32; g.m * g.n],
            )
        })
        .collect();
    let mut bufs = bufs;
    let rate = steps_per_second(secs, || {
        for (g, (a, b, c)) in gemms.iter().zip(bufs.iter_mut()) {
            let sa = if g.ta { (g.k, g.m) } else { (g.m, g.k) };
            let sb = if g.tb { (g.n, g.k) } else { (g.k, g.n) };
            f32::gemm(
                c,
                false,
                (a, sa, g.ta),
                (b, sb, g.tb),
                1.0,
                super::threads(),
            );
        }
        std::hint::black_box(&bufs);
    });
    let flops: f64 = gemms.iter().map(Gemm::flops).sum();
    (1.0 / rate, flops * rate / 1e9)
}

/// Standard normal samples.
pub fn randn(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let x: f64 = StandardNormal.sample(rng);
            x as f32
        })
        .collect()
}

/// Roofline detail lines: FLOPs per step, the matmul-only bound and the fraction reached.
pub fn roofline_details(gemms: &[Gemm], steps_per_s: f64, secs: f64) -> Vec<String> {
    let flops: f64 = gemms.iter().map(Gemm::flops).sum();
    let (t_mm, gflops) = time_gemms(gemms, secs.min(2.0));
    vec![
        format!("{:.1} MFLOP of matrix products per step", flops / 1e6),
        format!(
            "faer alone on these products: {:.3} ms/step ({gflops:.1} GFLOP/s) = bound {:.1} steps/s",
            t_mm * 1e3,
            1.0 / t_mm
        ),
        format!(
            "roofline fraction {:.2} (achieved {:.1} GFLOP/s)",
            steps_per_s * t_mm,
            flops * steps_per_s / 1e9
        ),
        match super::fma_peak_gflops() {
            Some(peak) => format!(
                "fraction of the FMA peak {:.2} (products {:.1} GFLOP/s achieved, bound {:.1} \
                 steps/s at the peak of {peak:.1} GFLOP/s)",
                flops * steps_per_s / 1e9 / peak,
                flops * steps_per_s / 1e9,
                peak * 1e9 / flops
            ),
            None => "fraction of the FMA peak: not measured".into(),
        },
        simd_detail(),
    ]
}

/// The level the elementwise and optimiser kernels ran at (run-time dispatch; the
/// `DYNODE_SIMD` environment variable caps it, to measure one level against another).
pub fn simd_detail() -> String {
    let cap = match SimdLevel::env_cap() {
        Ok(None) => String::new(),
        Ok(Some(cap)) => format!("; capped by DYNODE_SIMD={cap}"),
        Err(e) => format!("; {e}"),
    };
    format!(
        "elementwise and optimiser kernels at SIMD level {}{cap}",
        simd_level()
    )
}

/// MLP 6 -> 200 x4 SiLU -> 5, batch 128, L1 loss, backward, Adam: torch_reference.py's
/// `nn_onestep`.
fn nn_onestep_b128(secs: f64) -> Measurement {
    const B: usize = 128;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut tape = Tape::<f32>::new();
    tape.set_matmul_threads(super::threads());
    let cfg = MlpConfig::new(6, &[200; 4], 5, Activation::Silu, Activation::Identity);
    let net = Mlp::new(&tape, "nn", &cfg, &mut rng);
    let mut adam = Adam::new(&tape, net.params(), AdamConfig::with_lr(1e-3));
    let xs = randn(B * 6, &mut rng);
    let ys = randn(B * 5, &mut rng);
    let steps_per_s = steps_per_second(secs, || {
        tape.reset();
        let x = tape.constant(&xs, B, 6);
        let y = tape.constant(&ys, B, 5);
        let loss = (net.forward(x) - y).abs().mean();
        tape.backward(loss).expect("finite loss");
        adam.step(&tape).expect("finite gradients");
    });
    let gemms = mlp_gemms(B, &cfg.widths, false);
    Measurement {
        steps_per_s,
        details: roofline_details(&gemms, steps_per_s, secs),
    }
}
