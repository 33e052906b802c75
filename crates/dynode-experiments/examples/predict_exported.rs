//! A downstream program using an exported model without the CLI: loads `model.json` +
//! `model.safetensors` (written by `dynode export`) and predicts open loop from a state
//! through a sequence of actions, each held for its own duration.
//!
//! ```sh
//! cargo run -p dynode-experiments --example predict_exported -- DIR [STEPS]
//! ```
//! starts from the zero state, holds the zero action for STEPS (default 10) steps of the
//! model's nominal `dt`, and prints the predicted states as CSV.

use std::path::PathBuf;

use anyhow::Context;
use dynode_experiments::export::ExportedModel;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir: PathBuf = args
        .next()
        .context("usage: predict_exported DIR [STEPS] (DIR: written by `dynode export`)")?
        .into();
    let steps: usize = match args.next() {
        Some(s) => s
            .parse()
            .with_context(|| format!("STEPS {s:?}: not a count"))?,
        None => 10,
    };
    anyhow::ensure!(steps > 0, "STEPS must be at least 1");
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
