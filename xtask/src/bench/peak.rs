//! The machine's single-core f32 FMA peak, measured in the same run as the workloads: the
//! physical limit their speed is judged against (a roofline relative to faer's own rate hides
//! how much of the core a product leaves unused). Independent accumulator chains of fused
//! multiply-adds on the widest vectors the CPU has (AVX-512: 16 chains of 16 lanes; AVX2+FMA:
//! 14 chains of 8 lanes, as 16 would spill with 16 ymm registers), 2 FLOP per lane per FMA.

// `std::arch` intrinsics are unsafe to call; each kernel runs only after run-time detection of
// the features it is compiled for.
#![allow(unsafe_code)]

use std::sync::OnceLock;
use std::time::Instant;

/// What the bench prints about the machine.
#[derive(Clone, Debug)]
pub struct Machine {
    /// `model name` of /proc/cpuinfo (or "unknown").
    pub cpu: String,
    /// The vector kernel measured: "avx512f (512-bit)", "avx2+fma (256-bit)" or "none".
    pub simd: &'static str,
    /// Measured f32 FMA peak of one core, GFLOP/s (`None` without a vector FMA kernel).
    pub peak_gflops: Option<f64>,
}

static MACHINE: OnceLock<Machine> = OnceLock::new();

/// The machine, its peak measured once per process (~0.5 s).
pub fn machine() -> &'static Machine {
    MACHINE.get_or_init(measure)
}

fn measure() -> Machine {
    let cpu = dynode_autodiff::cpu_model();
    #[cfg(target_arch = "x86_64")]
    {
        type Kernel = fn(u64) -> f32;
        let pick: Option<(&'static str, Kernel, f64)> = if is_x86_feature_detected!("avx512f") {
            // SAFETY (in the closure): avx512f detected just above.
            Some((
                "avx512f (512-bit)",
                |n| unsafe { x86::fma512(n) },
                16.0 * 16.0,
            ))
        } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY (in the closure): avx2 and fma detected just above.
            Some((
                "avx2+fma (256-bit)",
                |n| unsafe { x86::fma256(n) },
                14.0 * 8.0,
            ))
        } else {
            None
        };
        if let Some((simd, kernel, fmas_per_iter)) = pick {
            return Machine {
                cpu,
                simd,
                peak_gflops: Some(best_rate(kernel, fmas_per_iter)),
            };
        }
    }
    Machine {
        cpu,
        simd: "none",
        peak_gflops: None,
    }
}

/// GFLOP/s of `kernel` (`fmas_per_iter` vector-lane FMAs per iteration): the best of 5 timed
/// runs of ~0.1 s after a warm-up, so a brief interruption does not lower the peak.
fn best_rate(kernel: fn(u64) -> f32, fmas_per_iter: f64) -> f64 {
    let mut iters = 1u64 << 16;
    loop {
        let t = Instant::now();
        std::hint::black_box(kernel(iters));
        if t.elapsed().as_secs_f64() > 0.02 {
            break;
        }
        iters *= 2;
    }
    let iters = iters * 5; // ~0.1 s
    (0..5)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(kernel(std::hint::black_box(iters)));
            2.0 * fmas_per_iter * iters as f64 / t.elapsed().as_secs_f64() / 1e9
        })
        .fold(0.0, f64::max)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// `n` iterations of 16 independent 512-bit FMA chains; returns their sum (kept live).
    #[target_feature(enable = "avx512f")]
    pub unsafe fn fma512(n: u64) -> f32 {
        let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
        let mut acc = [_mm512_set1_ps(1.0); 16];
        for _ in 0..n {
            for x in acc.iter_mut() {
                *x = _mm512_fmadd_ps(*x, a, b);
            }
        }
        let mut s = _mm512_setzero_ps();
        for x in acc {
            s = _mm512_add_ps(s, x);
        }
        _mm512_reduce_add_ps(s)
    }

    /// `n` iterations of 14 independent 256-bit FMA chains; returns their sum (kept live).
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn fma256(n: u64) -> f32 {
        let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
        let mut acc = [_mm256_set1_ps(1.0); 14];
        for _ in 0..n {
            for x in acc.iter_mut() {
                *x = _mm256_fmadd_ps(*x, a, b);
            }
        }
        let mut s = _mm256_setzero_ps();
        for x in acc {
            s = _mm256_add_ps(s, x);
        }
        let mut out = [0.0f32; 8];
        // SAFETY: `out` holds 8 f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
        out.iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernels compute what they claim (so the FLOPs counted are FLOPs done): after `n`
    /// iterations every lane of every chain holds `x_n` with `x_{i+1} = fma(x_i, a, b)`.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn kernels_do_the_fmas_they_count() {
        let lane = |n: u64| {
            let mut x = 1.0f32;
            for _ in 0..n {
                x = x.mul_add(0.999_999, 1e-7);
            }
            x
        };
        for n in [0u64, 1, 7, 1000] {
            if is_x86_feature_detected!("avx512f") {
                // SAFETY: avx512f detected.
                let s = unsafe { x86::fma512(n) };
                assert!((s - 256.0 * lane(n)).abs() <= 1e-3, "{n}: {s}");
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                // SAFETY: avx2 and fma detected.
                let s = unsafe { x86::fma256(n) };
                assert!((s - 112.0 * lane(n)).abs() <= 1e-3, "{n}: {s}");
            }
        }
        let m = machine();
        assert!(
            m.peak_gflops.is_none_or(|p| p.is_finite() && p > 0.0),
            "{m:?}"
        );
    }
}
