//! # dynode-experiments
//!
//! The `dynode` command-line tool: everything users run to reproduce the DyNODE paper
//! (Martinez Alvarez et al.) on top of the library crates. This is the crate of the
//! workspace that does CLI parsing, logging (Rerun), plotting and the run directories' file IO;
//! the libraries read files only where reading is their concept (`dynode_dynamics::export`,
//! behind its `export` feature, loads an exported model; `dynode_envs::reference` replays
//! recorded reference trajectories).
//!
//! ## CLI overview (`dynode --help`, `dynode <command> --help`)
//!
//! | command | what it does |
//! |---|---|
//! | `dynode collect` | random-policy rollouts of a task, as JSON |
//! | `dynode train-model` | one (task, model, samples, seed) run into its own directory |
//! | `dynode evaluate` | evaluates a run's checkpoint on held-out sequences |
//! | `dynode sweep CONFIG --out DIR` | every run of an experiment config, on a worker pool (`--jobs`), or a Slurm job-array script (`--slurm FILE`) |
//! | `dynode train-agent --config FILE --out DIR` | every (task, algorithm, seed) agent run of an agent config (SAC, MVE-SAC, DyNODE-SAC), each in its own directory, or a Slurm job-array script (`--slurm FILE`) |
//! | `dynode report RUN_DIRS... --out DIR` | Table 1 (markdown, next to the paper's values), `runs.csv`, Figure 2 and 4 PNGs; for agent runs `agents.md`, `agents.csv`, Figure 8 |
//! | `dynode reproduce table1\|fig2\|fig3\|fig4\|fig8 [--quick] --out DIR` | runs + report of a shipped config; everything goes under `DIR`; `--slurm FILE`: a Slurm script (job array + aggregation afterok) instead |
//! | `dynode fit --data FILE --state COLS --action COLS [--time COL] --model M --out DIR` | a model of logged trajectories (CSV, .npy, .npz; irregular steps with a time column), evaluated on held-out episodes, in its own run directory ([`logdata`]) |
//! | `dynode predict --model DIR --data FILE --out FILE.csv\|.npy` | a fitted model's open-loop predictions from a file's initial states and actions |
//! | `dynode export --model DIR --out DIR` | a run's model as safetensors + JSON, loaded by [`dynode_dynamics::export::ExportedModel::load`] |
//! | `dynode tasks` | the tasks (the MuJoCo ones with the `mujoco` feature) |
//!
//! ## Features
//! - `mujoco`: cheetah-run and walker-walk through dynode-mujoco (see [`tasks`]). Without it
//!   (or without the MuJoCo library at run time) naming them is an error saying what to do,
//!   and `reproduce` reports their rows as not available.
//!
//! ## Runs
//! Each run (model: [`run`]; agent: [`agent`]) writes its own directory: `config.ron` (the
//! config actually used), `metrics.csv`, a checkpoint (atomic, periodic: `checkpoint.json`
//! metadata with the weights in `checkpoint.<sha>.safetensors` and, for agents, the replay
//! buffer in `replay.<sha>.npz`; [`arrayfile`]), `recording.rrd` (Rerun) and `summary.json` (with its `"kind"`, `model` or `agent`). Re-running a finished
//! run skips it; an interrupted run resumes from its checkpoint bit for bit. One process at a
//! time owns a run directory (a lock); files of another run, or truncated ones, are refused,
//! never mixed in ([`rundir`], docs/reliability.md).
//!
//! ## Modules
//! From the bottom up:
//! - [`tasks`]: the one task registry (pure-Rust and MuJoCo tasks); [`data`]: training and
//!   held-out data with seeds derived from (task, seed); [`output`]: the CLI's stdout (a closed
//!   pipe is not an error).
//! - [`config`]: RON experiment configs, strict parsing and validation, and the model run's
//!   spec ([`config::RunSpec`]); [`config::agent`]: agent configs and the agent run's spec.
//! - [`arrayfile`]: checkpoint array files (safetensors, npz) with their SHA-256 records.
//! - [`logdata`]: logged trajectories (CSV, .npy, .npz) read and validated, cut into episodes
//!   at gaps, as datasets (timed with a time column) and held-out sets; `dynode predict`'s
//!   output.
//! - [`rundir`]: the run directory of either kind: claiming, file names, the lock, atomic
//!   writes, JSON/CSV load and save with the "corrupt" messages, checkpoint stamps, the
//!   checkpoint's metadata and array files (written arrays first, verified before loading).
//! - [`results`]: what runs produce, with an explicit kind: summaries, metrics rows, and the
//!   [`results::Collection`] of finished runs read from directories.
//! - [`run`]: the model-run loop; [`agent`]: the agent-run loop (each readable top to bottom);
//!   [`record`]: their Rerun recordings (one recording helper for every writer).
//! - [`sweep`]: many runs of either kind, on a worker pool or as a Slurm script.
//! - [`stats`]: mean, std, standard error, medians and quantiles, divergence, the paired sign
//!   test and the bootstrap; [`paper`]: the paper's Table 1 values; [`agreement`]: a
//!   reproduction's ordering and ratios against them; [`curves`]: learning-curve summaries of
//!   agent runs (Figure 8);
//!   [`plot`]: PNG figures; [`report`]: tables and CSVs (and the figures, through [`plot`]).
//! - [`export`]: writes a trained model as safetensors + JSON; the format and
//!   [`ExportedModel`](dynode_dynamics::export::ExportedModel), which loads it back for
//!   prediction without the CLI, are `dynode-dynamics`' (feature `export`).
//! - [`fig3`]: the MountainCar phase-space figure (SAC policy data, NN vs DyNODE).
//! - [`reproduce`]: `dynode reproduce` (a shipped config's runs, then its report).
//! - [`cli`]: the command-line interface: parses arguments and dispatches.

pub mod agent;
pub mod agreement;
pub mod arrayfile;
pub mod cli;
pub mod config;
pub mod curves;
pub mod data;
pub mod export;
pub mod fig3;
pub mod logdata;
pub mod output;
pub mod paper;
pub mod plot;
pub mod provenance;
pub mod record;
pub mod report;
pub mod reproduce;
pub mod results;
pub mod run;
pub mod rundir;
pub mod stats;
pub mod sweep;
pub mod tasks;

/// What the unit tests of several modules share.
#[cfg(test)]
pub(crate) mod test_support {
    /// A fresh, empty directory under the system temp dir (`dynode-NAME-...`), removed when the
    /// returned value is dropped, so when the test ends, passed or failed. Keep it for the
    /// test's scope: `let dir = scratch("x"); let dir = dir.path();`.
    pub(crate) fn scratch(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix(&format!("dynode-{name}-"))
            .tempdir()
            .expect("a scratch directory under the system temp dir")
    }
}
