//! # dynode-experiments
//!
//! The `dynode` command-line tool: everything users run to reproduce the DyNODE paper
//! (Martinez Alvarez et al.) on top of the library crates. This is the only crate of the
//! workspace that does file IO, CLI parsing, logging (Rerun) and plotting.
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
//! | `dynode reproduce table1\|fig2\|fig3\|fig4\|fig8 [--quick] --out DIR` | runs + report of a shipped config; everything goes under `DIR` |
//! | `dynode tasks` | the tasks (the MuJoCo ones with the `mujoco` feature) |
//!
//! ## Features
//! - `mujoco`: cheetah-run and walker-walk through dynode-mujoco (see [`tasks`]). Without it
//!   (or without the MuJoCo library at run time) naming them is an error saying what to do,
//!   and `reproduce` reports their rows as not available.
//!
//! ## Runs
//! Each run (model: [`run`]; agent: [`agent`]) writes its own directory: `config.ron` (the config actually used),
//! `metrics.csv`, `checkpoint.json` (atomic, periodic), `recording.rrd` (Rerun) and
//! `summary.json`. Re-running a finished run skips it; an interrupted run resumes from its
//! checkpoint bit for bit. One process at a time owns a run directory (a lock); files of
//! another run, or truncated ones, are refused, never mixed in ([`rundir`],
//! docs/reliability.md).
//!
//! ## Modules
//! - [`config`]: RON experiment configs, strict parsing and validation.
//! - [`data`]: training and held-out data with seeds derived from (task, seed);
//!   [`data::to_rollout`] converts env trajectories for the dynamics crate.
//! - [`tasks`]: the one task registry (pure-Rust and MuJoCo tasks).
//! - [`run`]: one model run; [`agent`]: one agent run and agent configs; [`rundir`]: the run
//!   directory both write (lock, atomic files, cross-checks); [`sweep`]: many runs of either
//!   kind, in parallel or as a Slurm script.
//! - [`fig3`]: the MountainCar phase-space figure (SAC policy data, NN vs DyNODE).
//! - [`report`]: aggregation, Table 1; [`plot`]: PNG figures; [`record`]: Rerun recordings.
//! - [`cli`]: the command-line interface; [`output`]: its stdout (a closed pipe is not an
//!   error).

pub mod agent;
pub mod cli;
pub mod config;
pub mod data;
pub mod fig3;
pub mod output;
pub mod plot;
pub mod record;
pub mod report;
pub mod run;
pub mod rundir;
pub mod sweep;
pub mod tasks;
