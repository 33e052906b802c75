//! Run-time SIMD dispatch for the elementwise and optimiser kernels: one binary runs them with
//! AVX-512, AVX2 or the baseline (SSE2 on x86-64) instructions, whichever the CPU has.
//!
//! A kernel is written once, as plain slice loops the compiler vectorises, and
//! [`simd_kernel!`](crate::simd::simd_kernel) compiles that same body three times: with the
//! AVX-512 target features, with AVX2 + FMA, and for the baseline target; each call picks the
//! copy for [`simd_level`]. The copies compute bit-identical results: Rust never contracts
//! `a * b + c` into a fused multiply-add and never reassociates float sums, so every level does
//! the same IEEE operations in the same order, only more lanes at a time (tested against the
//! baseline at every level the machine has). The matrix products are faer's, which picks its
//! own kernels by CPU detection.
//!
//! Why not pulp's dispatch (already a dependency of faer): its AVX-512 level needs pulp's
//! `x86-v4` cargo feature, which Cargo would also switch on for faer's own use of pulp and which
//! changes faer's matrix-vector kernels (slower, other bits) on AVX-512 machines
//! (docs/results.md). Dispatching here touches nothing of faer.

// The one unsafe operation: calling a `#[target_feature]` copy of a kernel, done only for a
// level that run-time detection found on this CPU.
#![allow(unsafe_code)]

use std::cell::Cell;
use std::sync::OnceLock;

use crate::error::{AutodiffError, Result};

/// An instruction-set level the elementwise kernels are compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SimdLevel {
    /// The compilation target's baseline (SSE2 on x86-64): always available.
    Baseline,
    /// AVX2 + FMA (x86-64-v3's vector part): 256-bit vectors.
    Avx2,
    /// AVX-512 F/BW/DQ/VL (x86-64-v4's vector part): 512-bit vectors.
    Avx512,
}

impl SimdLevel {
    /// The best level this CPU supports (detected once per process), capped by the
    /// environment variable `DYNODE_SIMD` when it names a level (`baseline`, `avx2`,
    /// `avx512`; to measure one level against another in the same binary; any other value is
    /// ignored, see [`SimdLevel::env_cap`]).
    pub fn detected() -> SimdLevel {
        static DETECTED: OnceLock<SimdLevel> = OnceLock::new();
        *DETECTED.get_or_init(|| {
            let cpu = detect();
            match Self::env_cap() {
                Ok(Some(cap)) => cpu.min(cap),
                _ => cpu,
            }
        })
    }

    /// The best level this CPU supports, whatever `DYNODE_SIMD` says: what identifies the
    /// machine's arithmetic (faer picks its matrix-product kernels by the same detection;
    /// the elementwise kernels give the same bits at every level).
    pub fn of_cpu() -> SimdLevel {
        static CPU: OnceLock<SimdLevel> = OnceLock::new();
        *CPU.get_or_init(detect)
    }

    /// The level `DYNODE_SIMD` names: `Ok(None)` when it is unset, an error naming the value
    /// when it names no level (then [`SimdLevel::detected`] ignores it).
    pub fn env_cap() -> Result<Option<SimdLevel>> {
        let Ok(value) = std::env::var("DYNODE_SIMD") else {
            return Ok(None);
        };
        [SimdLevel::Baseline, SimdLevel::Avx2, SimdLevel::Avx512]
            .into_iter()
            .find(|l| l.name() == value.trim())
            .map(Some)
            .ok_or_else(|| AutodiffError::InvalidArgument {
                op: "DYNODE_SIMD",
                why: format!("{value:?} is not a SIMD level (baseline, avx2, avx512); ignored"),
            })
    }

    /// Every level this CPU can run, lowest first.
    pub fn available() -> Vec<SimdLevel> {
        let best = Self::detected();
        [SimdLevel::Baseline, SimdLevel::Avx2, SimdLevel::Avx512]
            .into_iter()
            .filter(|&l| l <= best)
            .collect()
    }

    /// A short name: `"baseline"`, `"avx2"`, `"avx512"`.
    pub fn name(self) -> &'static str {
        match self {
            SimdLevel::Baseline => "baseline",
            SimdLevel::Avx2 => "avx2",
            SimdLevel::Avx512 => "avx512",
        }
    }
}

impl std::fmt::Display for SimdLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(target_arch = "x86_64")]
fn detect() -> SimdLevel {
    if is_x86_feature_detected!("avx512f")
        && is_x86_feature_detected!("avx512bw")
        && is_x86_feature_detected!("avx512dq")
        && is_x86_feature_detected!("avx512vl")
        && is_x86_feature_detected!("avx2")
        && is_x86_feature_detected!("fma")
    {
        SimdLevel::Avx512
    } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        SimdLevel::Avx2
    } else {
        SimdLevel::Baseline
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detect() -> SimdLevel {
    SimdLevel::Baseline
}

/// The CPU's model name as the OS reports it (`model name` of `/proc/cpuinfo` on Linux), or
/// `"unknown"`: to name the machine a measurement or a run was made on.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

thread_local! {
    /// A lower level forced on this thread by [`with_simd_level`].
    static FORCED: Cell<Option<SimdLevel>> = const { Cell::new(None) };
}

/// The level the kernels run at on this thread: the detected one, unless
/// [`with_simd_level`] forces a lower one.
#[inline]
pub fn simd_level() -> SimdLevel {
    FORCED.with(Cell::get).unwrap_or_else(SimdLevel::detected)
}

/// Runs `f` with this thread's kernels at `level` (to compare levels, or to measure one); an
/// error when the CPU lacks it. Results are the same at every level (module docs).
pub fn with_simd_level<R>(level: SimdLevel, f: impl FnOnce() -> R) -> Result<R> {
    if level > SimdLevel::detected() {
        return Err(AutodiffError::InvalidArgument {
            op: "with_simd_level",
            why: format!(
                "this CPU supports SIMD level {} at most, {level} was asked for",
                SimdLevel::detected()
            ),
        });
    }
    struct Restore(Option<SimdLevel>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCED.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(FORCED.with(|c| c.replace(Some(level))));
    Ok(f())
}

/// Defines a kernel compiled once per [`SimdLevel`] and dispatched on [`simd_level`] at each
/// call. Syntax: `simd_kernel! { $vis fn name[generics](args) -> ret { body } }`, generics in
/// brackets (may be empty). Everything the body calls must be `#[inline(always)]` (or trivially
/// inlined) so that it is compiled at the copy's level too.
macro_rules! simd_kernel {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident [$($gen:tt)*] ($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block
    ) => {
        $(#[$meta])*
        #[allow(unsafe_code, clippy::too_many_arguments)]
        $vis fn $name<$($gen)*>($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body<$($gen)*>($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            fn avx512<$($gen)*>($($arg: $ty),*) $(-> $ret)? {
                body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            fn avx2<$($gen)*>($($arg: $ty),*) $(-> $ret)? {
                body($($arg),*)
            }
            match $crate::simd::simd_level() {
                // SAFETY: `simd_level` returns only levels that run-time detection found.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::SimdLevel::Avx512 => unsafe { avx512($($arg),*) },
                // SAFETY: as above.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::SimdLevel::Avx2 => unsafe { avx2($($arg),*) },
                _ => body($($arg),*),
            }
        }
    };
}
pub(crate) use simd_kernel;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_ordered_and_forcing_is_scoped() {
        let best = SimdLevel::detected();
        let all = SimdLevel::available();
        assert_eq!(all.first(), Some(&SimdLevel::Baseline));
        assert_eq!(all.last(), Some(&best));
        assert_eq!(simd_level(), best);
        for &level in &all {
            let inside = with_simd_level(level, simd_level).unwrap();
            assert_eq!(inside, level);
            assert_eq!(simd_level(), best, "restored after {level}");
        }
        if best < SimdLevel::Avx512 {
            let err = with_simd_level(SimdLevel::Avx512, || ()).unwrap_err();
            assert!(err.to_string().contains("avx512"), "{err}");
        }
    }

    simd_kernel! {
        fn double_all[](x: &mut [f32]) {
            for v in x.iter_mut() {
                *v *= 2.0;
            }
        }
    }

    #[test]
    fn a_kernel_runs_at_every_level() {
        for level in SimdLevel::available() {
            let mut x: Vec<f32> = (0..37).map(|i| i as f32).collect();
            with_simd_level(level, || double_all(&mut x)).unwrap();
            assert!(x.iter().enumerate().all(|(i, &v)| v == 2.0 * i as f32));
        }
    }
}
