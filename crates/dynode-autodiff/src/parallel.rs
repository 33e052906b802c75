//! When a matrix product pays for more than one thread, decided by measuring the machine the
//! program runs on.
//!
//! Splitting a product over threads pays only above some size, and where that size lies
//! depends on the CPU and on whether its other cores are free: on a 2-vCPU AVX-512 VM two
//! threads were slower on every training workload, on a quiet 2-core Zen they gain 1.4-1.6x
//! from 64 x 200 x 200 on (docs/results.md). So no fixed threshold is right everywhere. The
//! first time a tape is asked for `threads > 1` ([`Tape::set_matmul_threads`](crate::Tape::set_matmul_threads)),
//! a ladder of products of the shapes the paper's networks use is timed on one thread and
//! on `threads` threads, each product after a pause long enough for the pool's threads to
//! fall asleep (as between the products of a training step), interleaved, best of several
//! rounds (~0.3 s in all), and products
//! are split from the smallest rung from which every larger rung gains at least 10%; when no
//! rung gains, every product stays on the calling thread. The plan is measured once per
//! process and thread count ([`ParallelPlan::for_threads`]).
//!
//! Results never depend on the plan: faer splits a product over output blocks, never along
//! the summation, so every thread count and threshold gives the same bits (tested).
//!
//! The environment variable `DYNODE_PARALLEL_MIN_MACS` replaces the measurement: a number of
//! multiply-adds from which products split, or `never` (another value is ignored with the
//! measurement used instead, see [`ParallelPlan::env_override`]); a program can install its
//! own threshold ([`ParallelPlan::install`]).

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use crate::error::{AutodiffError, Result};

/// The products timed, `(rows, inner, cols)`: batch 64-256 against the 64-512 wide layers
/// of the paper's networks, smallest first.
const LADDER: [(usize, usize, usize); 6] = [
    (64, 64, 64),
    (64, 128, 128),
    (64, 200, 200),
    (128, 256, 256),
    (256, 256, 256),
    (256, 512, 512),
];

/// How much faster split products must be on a rung (and every larger one) to be split:
/// 10%, so timing noise alone does not turn the second thread on.
const MIN_GAIN: f64 = 1.1;

/// Timing rounds per rung (the best of them counts).
const ROUNDS: usize = 5;

/// One product of the measurement ladder.
#[derive(Clone, Debug, PartialEq)]
pub struct Rung {
    /// `(rows, inner, cols)`.
    pub shape: (usize, usize, usize),
    /// Seconds for one product on the calling thread (best round).
    pub one_thread_secs: f64,
    /// Seconds for one product split over the plan's threads (best round).
    pub split_secs: f64,
}

impl Rung {
    /// Multiply-adds of one product.
    pub fn macs(&self) -> usize {
        self.shape.0 * self.shape.1 * self.shape.2
    }

    /// How many times faster the split product is.
    pub fn gain(&self) -> f64 {
        self.one_thread_secs / self.split_secs
    }
}

/// Where a plan's threshold comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanSource {
    /// Timed on this machine ([`ParallelPlan::measure`]).
    Measured,
    /// Set by `DYNODE_PARALLEL_MIN_MACS`.
    Environment,
    /// Given by the program ([`ParallelPlan::install`]).
    Installed,
}

/// From which size the products of a tape with `threads` threads are split.
#[derive(Clone, Debug, PartialEq)]
pub struct ParallelPlan {
    /// Threads a split product uses.
    pub threads: usize,
    /// Products of at least this many multiply-adds are split; `None`: none is.
    pub min_macs: Option<usize>,
    /// The timings behind a measured plan (empty when set by the environment).
    pub rungs: Vec<Rung>,
    /// Measured or set.
    pub source: PlanSource,
}

impl ParallelPlan {
    /// The plan for `threads` threads, measured the first time it is asked for in this process
    /// (or taken from `DYNODE_PARALLEL_MIN_MACS`) and the same afterwards. One thread never
    /// splits and measures nothing.
    pub fn for_threads(threads: usize) -> ParallelPlan {
        if threads <= 1 {
            return ParallelPlan {
                threads: 1,
                min_macs: None,
                rungs: Vec::new(),
                source: PlanSource::Measured,
            };
        }
        static_plans(|plans| planned(plans, threads).clone())
    }

    /// Makes products on `threads` threads split from `min_macs` multiply-adds (`None`:
    /// never) in this whole process, replacing the measured plan: for a program that has
    /// measured its own workload, or a test that must exercise the split path.
    pub fn install(threads: usize, min_macs: Option<usize>) {
        if threads <= 1 {
            return;
        }
        static_plans(|plans| {
            plans.retain(|p| p.threads != threads);
            plans.push(ParallelPlan {
                threads,
                min_macs,
                rungs: Vec::new(),
                source: PlanSource::Installed,
            });
        });
        publish(threads, min_macs);
    }

    /// Times the ladder now, on one thread and on `threads` threads (not cached: see
    /// [`ParallelPlan::for_threads`]).
    pub fn measure(threads: usize) -> ParallelPlan {
        let threads = threads.max(1);
        let par = Par::rayon(threads);
        // Start rayon's pool before anything is timed.
        time_product((64, 64, 64), par, 1);
        let rungs: Vec<Rung> = LADDER
            .iter()
            .map(|&shape| {
                let macs = shape.0 * shape.1 * shape.2;
                // ~1 ms of products per timing at ~20 G multiply-adds/s, 4 to 16 products.
                let reps = (20_000_000 / macs).clamp(4, 16);
                let (mut one, mut split) = (f64::INFINITY, f64::INFINITY);
                for _ in 0..ROUNDS {
                    one = one.min(time_product(shape, Par::Seq, reps));
                    split = split.min(time_product(shape, par, reps));
                }
                Rung {
                    shape,
                    one_thread_secs: one,
                    split_secs: split,
                }
            })
            .collect();
        ParallelPlan {
            threads,
            min_macs: threshold(&rungs),
            rungs,
            source: PlanSource::Measured,
        }
    }

    /// The threshold `DYNODE_PARALLEL_MIN_MACS` sets: `Ok(None)` when it is unset,
    /// `Ok(Some(None))` for `never`, an error naming the value when it is neither a count nor
    /// `never` (then the plan is measured).
    pub fn env_override() -> Result<Option<Option<usize>>> {
        let Ok(value) = std::env::var("DYNODE_PARALLEL_MIN_MACS") else {
            return Ok(None);
        };
        match value.trim() {
            "never" => Ok(Some(None)),
            v => v.parse::<usize>().map(|n| Some(Some(n))).map_err(|_| {
                AutodiffError::InvalidArgument {
                    op: "DYNODE_PARALLEL_MIN_MACS",
                    why: format!(
                        "{value:?} is neither a number of multiply-adds nor `never`; ignored"
                    ),
                }
            }),
        }
    }

    /// One line: the threshold and the gain on each rung.
    pub fn summary(&self) -> String {
        let from = match self.min_macs {
            Some(m) => format!(
                "products from {m} multiply-adds split over {} threads",
                self.threads
            ),
            None => format!("no product split over {} threads", self.threads),
        };
        match self.source {
            PlanSource::Environment => return format!("{from} (DYNODE_PARALLEL_MIN_MACS)"),
            PlanSource::Installed => return format!("{from} (installed by the program)"),
            PlanSource::Measured if self.rungs.is_empty() => return from,
            PlanSource::Measured => {}
        }
        let gains: Vec<String> = self
            .rungs
            .iter()
            .map(|r| {
                let (m, k, n) = r.shape;
                format!("{m}x{k}x{n} {:.2}x", r.gain())
            })
            .collect();
        format!("{from} (measured gains: {})", gains.join(", "))
    }
}

/// `f` on the process's plans (one per thread count), under their lock.
fn static_plans<R>(f: impl FnOnce(&mut Vec<ParallelPlan>) -> R) -> R {
    static PLANS: Mutex<Vec<ParallelPlan>> = Mutex::new(Vec::new());
    f(&mut PLANS.lock().unwrap_or_else(|e| e.into_inner()))
}

/// The plan for `threads` among `plans`, made (measured or taken from the environment) and
/// published to [`FAST`] when there is none yet.
fn planned(plans: &mut Vec<ParallelPlan>, threads: usize) -> &ParallelPlan {
    let i = match plans.iter().position(|p| p.threads == threads) {
        Some(i) => i,
        None => {
            let plan = match ParallelPlan::env_override() {
                Ok(Some(min_macs)) => ParallelPlan {
                    threads,
                    min_macs,
                    rungs: Vec::new(),
                    source: PlanSource::Environment,
                },
                _ => ParallelPlan::measure(threads),
            };
            publish(threads, plan.min_macs);
            plans.push(plan);
            plans.len() - 1
        }
    };
    &plans[i]
}

/// Makes `min_macs` the threshold the product kernel reads for `threads` without a lock.
fn publish(threads: usize, min_macs: Option<usize>) {
    if let Some(slot) = FAST.get(threads) {
        slot.store(min_macs.unwrap_or(NEVER), Ordering::Relaxed);
    }
}

/// The smallest rung's size from which every larger rung gains at least [`MIN_GAIN`].
fn threshold(rungs: &[Rung]) -> Option<usize> {
    let mut from = None;
    for r in rungs.iter().rev() {
        if r.gain() < MIN_GAIN {
            break;
        }
        from = Some(r.macs());
    }
    from
}

/// Seconds per product of `shape` under `par`, over `reps` products, each timed alone after
/// [`GAP`] of work on the calling thread. In training, products alternate with elementwise
/// work, during which the pool's threads go to sleep; back-to-back products would keep them
/// awake and hide the cost of waking them (measured: on a 2-vCPU VM, splits that gain 1.3x
/// back to back made a SAC update 2x slower).
fn time_product((m, k, n): (usize, usize, usize), par: Par, reps: usize) -> f64 {
    let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.25 - 0.75).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.5 - 1.0).collect();
    let mut c = vec![0.0f32; m * n];
    let mut secs = 0.0;
    for _ in 0..reps {
        let gap = Instant::now();
        while gap.elapsed() < GAP {
            std::hint::spin_loop();
        }
        let a = MatRef::from_row_major_slice(&a, m, k);
        let b = MatRef::from_row_major_slice(&b, k, n);
        let dst = MatMut::from_row_major_slice_mut(&mut c, m, n);
        let start = Instant::now();
        matmul(dst, Accum::Replace, a, b, 1.0f32, par);
        secs += start.elapsed().as_secs_f64();
    }
    std::hint::black_box(&c);
    secs / reps as f64
}

/// The calling thread's work before each timed product (longer than rayon's threads spin
/// before they sleep).
const GAP: std::time::Duration = std::time::Duration::from_micros(200);

/// "Never split" in [`FAST`].
const NEVER: usize = usize::MAX;

/// The thresholds of the plans made so far, by thread count, for the product kernel to read
/// without a lock (0: no plan yet).
static FAST: [AtomicUsize; 65] = [const { AtomicUsize::new(0) }; 65];

/// Multiply-adds from which a product on `threads` threads is split (`usize::MAX`: never).
pub(crate) fn split_from(threads: usize) -> usize {
    if threads <= 1 {
        return NEVER;
    }
    match FAST.get(threads).map(|s| s.load(Ordering::Relaxed)) {
        // No plan yet, or more threads than the lock-free table holds (then under the lock,
        // without copying the plan).
        Some(0) | None => static_plans(|plans| planned(plans, threads).min_macs).unwrap_or(NEVER),
        Some(from) => from,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rung(gain: f64, shape: (usize, usize, usize)) -> Rung {
        Rung {
            shape,
            one_thread_secs: gain,
            split_secs: 1.0,
        }
    }

    #[test]
    fn the_threshold_is_where_every_larger_rung_gains() {
        let (s, m, l) = ((8, 8, 8), (16, 16, 16), (32, 32, 32));
        assert_eq!(
            threshold(&[rung(0.5, s), rung(1.3, m), rung(1.6, l)]),
            Some(16 * 16 * 16)
        );
        // A gain below the margin on a larger rung keeps the smaller ones sequential.
        assert_eq!(
            threshold(&[rung(1.5, s), rung(1.05, m), rung(1.6, l)]),
            Some(32 * 32 * 32)
        );
        assert_eq!(threshold(&[rung(1.5, s), rung(1.5, m), rung(0.9, l)]), None);
        assert_eq!(
            threshold(&[rung(1.2, s), rung(1.2, m), rung(1.2, l)]),
            Some(8 * 8 * 8)
        );
    }

    #[test]
    fn a_measured_plan_times_every_rung() {
        let plan = ParallelPlan::measure(2);
        // What this machine says (`cargo test -p dynode-autodiff parallel -- --nocapture`).
        eprintln!("{}", plan.summary());
        assert_eq!(plan.rungs.len(), LADDER.len());
        assert_eq!(plan.source, PlanSource::Measured);
        for r in &plan.rungs {
            assert!(r.one_thread_secs > 0.0 && r.split_secs > 0.0, "{r:?}");
        }
        assert_eq!(plan.min_macs, threshold(&plan.rungs));
        assert!(plan.summary().contains("64x64x64"), "{}", plan.summary());
        assert_eq!(ParallelPlan::for_threads(1).min_macs, None);
    }
}
