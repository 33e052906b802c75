//! Measures a run directory's checkpoint in both formats: the JSON of earlier versions (every
//! value inline) and the current one (metadata JSON + safetensors/npz array files): sizes and
//! save/load times (median of 5), into a scratch copy. The numbers in docs/results.md
//! ("Checkpoint files") come from it.
//!
//! `cargo run --release -p dynode-experiments --example checkpoint_io -- model|agent RUN_DIR`

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dynode_experiments::agent::AgentCheckpoint;
use dynode_experiments::run::RunCheckpoint;
use dynode_experiments::rundir::{
    CheckpointFile, files, load_checkpoint, save_checkpoint, save_json,
};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Seconds of `f`, median of 5 runs.
fn time(mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut t = Vec::new();
    for _ in 0..5 {
        let start = Instant::now();
        f()?;
        t.push(start.elapsed().as_secs_f64());
    }
    Ok(median(t))
}

fn size(dir: &Path) -> Result<u64> {
    let mut n = 0;
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        let name = e.file_name().to_string_lossy().into_owned();
        if name == files::CHECKPOINT || name.ends_with(".safetensors") || name.ends_with(".npz") {
            n += e.metadata()?.len();
        }
    }
    Ok(n)
}

fn measure<C: CheckpointFile + Clone + PartialEq>(run: &Path) -> Result<()> {
    let ck: C = load_checkpoint(&run.join(files::CHECKPOINT), "", |_| Ok(()))?;
    let scratch: PathBuf =
        std::env::temp_dir().join(format!("dynode-ckpt-io-{}", std::process::id()));
    let (old, new) = (scratch.join("json"), scratch.join("arrays"));
    for d in [&old, &new] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    // The earlier format: the whole value as JSON (no array files).
    let save_old = time(|| save_json(&old.join(files::CHECKPOINT), &ck, false))?;
    let load =
        |dir: &Path| -> Result<C> { load_checkpoint(&dir.join(files::CHECKPOINT), "", |_| Ok(())) };
    let load_old = time(|| load(&old).map(drop))?;
    if load(&old)? != ck {
        bail!("the JSON checkpoint does not round-trip");
    }
    let save_new = time(|| save_checkpoint(&new, ck.clone()))?;
    let load_new = time(|| load(&new).map(drop))?;
    let (mut back, mut want) = (load(&new)?, ck.clone());
    back.set_array_files(Vec::new());
    want.set_array_files(Vec::new());
    if back != want {
        bail!("the array checkpoint does not round-trip");
    }
    println!("format        bytes        save s   load s (median of 5, load includes checks)");
    println!(
        "json    {:>12}  {save_old:>8.3} {load_old:>8.3}",
        size(&old)?
    );
    println!(
        "arrays  {:>12}  {save_new:>8.3} {load_new:>8.3}",
        size(&new)?
    );
    for e in std::fs::read_dir(&new)? {
        let e = e?;
        println!(
            "  {:<40} {:>12}",
            e.file_name().to_string_lossy(),
            e.metadata()?.len()
        );
    }
    std::fs::remove_dir_all(&scratch)?;
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.as_slice() {
        [kind, dir] if kind == "model" => measure::<RunCheckpoint>(Path::new(dir)),
        [kind, dir] if kind == "agent" => measure::<AgentCheckpoint>(Path::new(dir)),
        _ => bail!("usage: checkpoint_io model|agent RUN_DIR"),
    }
}
