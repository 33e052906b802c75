//! Fit a small MLP to `y = sin(2x) + 0.5 x` with Adam and print the loss as it falls.
//!
//! Run: `cargo run --release -p dynode-autodiff --example fit_mlp`

use dynode_autodiff::{Activation, Adam, AdamConfig, Init, Mlp, MlpConfig, Module, Tape};
use rand::SeedableRng;

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut tape = Tape::<f32>::new();
    let config = MlpConfig::new(1, &[64, 64], 1, Activation::Silu, Activation::Identity)
        .with_init(Init::Orthogonal { gain: 1.0 });
    let mlp = Mlp::new(&tape, "mlp", &config, &mut rng);
    let mut adam = Adam::new(&tape, mlp.params(), AdamConfig::with_lr(3e-3));

    let n = 256;
    let xs: Vec<f32> = (0..n)
        .map(|i| -3.0 + 6.0 * i as f32 / (n - 1) as f32)
        .collect();
    let ys: Vec<f32> = xs.iter().map(|&x| (2.0 * x).sin() + 0.5 * x).collect();

    for step in 0..=2000 {
        tape.reset();
        let x = tape.constant(&xs, n, 1);
        let y = tape.constant(&ys, n, 1);
        let loss = (mlp.forward(x) - y).square().mean();
        if step % 250 == 0 {
            println!("step {step:5}  mse {:.6}", loss.item());
        }
        tape.backward(loss).expect("the loss is finite");
        adam.step(&tape).expect("the gradients are finite");
    }
    let probe = 1.0f32;
    let pred = tape.no_grad(|| mlp.forward(tape.constant(&[probe], 1, 1)).item());
    println!(
        "f({probe}) = {pred:.4} (true {:.4})",
        (2.0 * probe).sin() + 0.5 * probe
    );
}
