//! The fixed-step and adaptive `f64` paths allocate nothing per step once a stepper's buffers
//! exist: checked with a counting global allocator.
// A global allocator needs `unsafe impl GlobalAlloc`; this one only counts and forwards to the
// system allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use dynode_ode::{AdaptiveOptions, DOPRI5, ExplicitRk, InPlace, Method};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCS.load(Ordering::SeqCst);
    f();
    ALLOCS.load(Ordering::SeqCst) - before
}

// One test function: the counter is global, and tests of one binary run in parallel threads.
#[test]
fn steady_state_solves_do_not_allocate() {
    let vec_field = InPlace(|_t: f64, y: &[f64], u: &f64, dy: &mut [f64]| {
        dy[0] = y[1];
        dy[1] = -9.81 * y[0].sin() - 0.1 * y[1] + u;
    });
    let arr_field = |_t: f64, y: &[f64; 2], u: &f64| [y[1], -9.81 * y[0].sin() - 0.1 * y[1] + u];
    for m in Method::ALL {
        let mut rk = ExplicitRk::new(m.tableau());
        let mut y = vec![1.0, 0.0];
        rk.integrate_fixed(&vec_field, 0.0, 0.05, 4, &mut y, &0.5)
            .unwrap();
        let n = allocations(|| {
            for k in 0..100 {
                let t = k as f64 * 0.05;
                rk.integrate_fixed(&vec_field, t, t + 0.05, 4, &mut y, &0.5)
                    .unwrap();
            }
        });
        assert_eq!(n, 0, "{m:?} Vec<f64> + InPlace allocated {n} times");

        let mut rka = ExplicitRk::new(m.tableau());
        let mut ya = [1.0, 0.0];
        // The first call creates the stage buffers.
        rka.integrate_fixed(&arr_field, 0.0, 0.0125, 1, &mut ya, &0.5)
            .unwrap();
        let n = allocations(|| {
            rka.integrate_fixed(&arr_field, 0.0125, 5.0, 399, &mut ya, &0.5)
                .unwrap();
        });
        assert_eq!(n, 0, "{m:?} [f64; 2] allocated {n} times");
        assert!(ya[0].is_finite() && y[0].is_finite());
    }
    // Adaptive without output times: no allocation either after the first call.
    let mut rk = ExplicitRk::new(&DOPRI5);
    let opts = AdaptiveOptions::with_tolerances(1e-8, 1e-10);
    let mut y = vec![1.0, 0.0];
    rk.solve_adaptive(&vec_field, 0.0, 1.0, &mut y, &0.5, &[], &opts)
        .unwrap();
    let n = allocations(|| {
        let (_ys, stats) = rk
            .solve_adaptive(&vec_field, 1.0, 10.0, &mut y, &0.5, &[], &opts)
            .unwrap();
        assert!(stats.steps > 50);
    });
    // The error weights are copied once per solve (one allocation), never per step.
    assert!(n <= 1, "adaptive allocated {n} times");
}
