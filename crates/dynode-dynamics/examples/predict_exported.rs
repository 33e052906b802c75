//! A downstream program using an exported model without the CLI: loads `model.json` +
//! `model.safetensors` (written by `dynode export`) and predicts open loop from a state
//! through a sequence of actions, each held for its own duration. It depends on
//! `dynode-dynamics` (feature `export`) alone.
//!
//! ```sh
//! cargo run -p dynode-dynamics --features export --example predict_exported -- DIR [STEPS]
//! ```
//! starts from the zero state, holds the zero action for STEPS (default 10) steps of the
//! model's nominal `dt`, and prints the predicted states as CSV.

use std::path::PathBuf;

use dynode_dynamics::export::ExportedModel;

const USAGE: &str = "usage: predict_exported DIR [STEPS] (DIR: written by `dynode export`)";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir: PathBuf = args.next().ok_or(USAGE)?.into();
    let steps: usize = match args.next() {
        Some(s) => s.parse().map_err(|_| format!("STEPS {s:?}: not a count"))?,
        None => 10,
    };
    if steps == 0 {
        return Err("STEPS must be at least 1".into());
    }
    let model = ExportedModel::load(&dir)?;
    let d = &model.description;
    let start = vec![0.0; d.obs_dim];
    let actions = vec![0.0; steps * d.act_dim];
    // With a time column the model was fitted on irregular steps: give each step its duration
    // (here all the nominal one); a fixed-step model takes `rollout`.
    let states = match &d.time {
        Some(_) => model.rollout_timed(&start, &actions, &vec![d.dt; steps], 1)?,
        None => model.rollout(&start, &actions, 1)?,
    };
    println!("step,time,{}", d.state.join(","));
    for (k, s) in std::iter::once(start.as_slice())
        .chain(states.chunks(d.obs_dim))
        .enumerate()
    {
        let values: Vec<String> = s.iter().map(f64::to_string).collect();
        println!("{k},{},{}", k as f64 * d.dt, values.join(","));
    }
    Ok(())
}
