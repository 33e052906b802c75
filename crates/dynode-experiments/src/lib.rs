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
//! | `dynode report RUN_DIRS... --out DIR` | Table 1 (markdown, next to the paper's values), `runs.csv`, Figure 2 and 4 PNGs |
//! | `dynode reproduce table1\|fig2\|fig4 [--quick] --out DIR` | sweep + report of a shipped config; everything goes under `DIR` |
//! | `dynode train-agent`, `reproduce fig3\|fig8` | need `dynode-rl` (not in this build yet) |
//!
//! ## Runs
//! Each run writes its own directory (see [`run`]): `config.ron` (the config actually used),
//! `metrics.csv`, `checkpoint.json` (atomic, periodic), `recording.rrd` (Rerun) and
//! `summary.json`. Re-running a finished run skips it; an interrupted run resumes from its
//! checkpoint bit for bit.
//!
//! ## Modules
//! - [`config`]: RON experiment configs, strict parsing and validation.
//! - [`data`]: training and held-out data with seeds derived from (task, seed);
//!   [`data::to_rollout`] converts env trajectories for the dynamics crate.
//! - [`run`]: one run; [`sweep`]: many, in parallel or as a Slurm script.
//! - [`report`]: aggregation, Table 1; [`plot`]: PNG figures; [`record`]: Rerun recordings.
//! - [`cli`]: the command-line interface.

pub mod cli;
pub mod config;
pub mod data;
pub mod plot;
pub mod record;
pub mod report;
pub mod run;
pub mod sweep;
