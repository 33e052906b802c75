//! Memory stays flat: after warm-up, a training step performs no heap allocation, over 10,000
//! steps (counted by a global allocator wrapper in this test binary, on the test's own thread
//! only: the test harness allocates on its thread too, e.g. to print "has been running for
//! over 60 seconds" on a slow machine).

// A counting allocator needs `unsafe impl GlobalAlloc`; it only forwards to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use dynode_autodiff::{Activation, Adam, AdamConfig, Mlp, MlpConfig, Module, Tape};
use rand::SeedableRng;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted (const-initialised: reading it never
    /// allocates).
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTED.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_training_steps_do_not_allocate() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut tape = Tape::<f32>::new();
    let cfg = MlpConfig::new(6, &[32, 32], 5, Activation::Silu, Activation::Identity);
    let net = Mlp::new(&tape, "net", &cfg, &mut rng);
    let mut adam = Adam::new(&tape, net.params(), AdamConfig::default());
    let xs: Vec<f32> = (0..16 * 6).map(|i| (i as f32 * 0.1).sin()).collect();
    let ys: Vec<f32> = (0..16 * 5).map(|i| (i as f32 * 0.2).cos()).collect();
    let mut step = |tape: &mut Tape<f32>| {
        tape.reset();
        let x = tape.constant(&xs, 16, 6);
        let y = tape.constant(&ys, 16, 5);
        // A path-loss-like graph: several evaluations, concat, lin_comb, slicing.
        let mut s = x;
        let mut loss = tape.scalar(0.0);
        for _ in 0..3 {
            let ds = net.forward(s);
            let a = s.slice_cols(5, 1);
            let next = tape.lin_comb(s.slice_cols(0, 5), &[(0.1, ds)]);
            loss = loss + (next - y).abs().mean();
            s = tape.concat_cols(&[next, a]);
        }
        tape.backward(loss).unwrap();
        adam.step(tape).unwrap();
        tape.no_grad(|| net.forward(x).sum().item())
    };
    for _ in 0..10 {
        step(&mut tape);
    }
    let stats = tape.stats();
    COUNTED.with(|c| c.set(true));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..10_000 {
        step(&mut tape);
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTED.with(|c| c.set(false));
    assert_eq!(
        after - before,
        0,
        "allocations in 10,000 steady-state steps"
    );
    assert_eq!(tape.stats(), stats, "tape buffers grew");
}
