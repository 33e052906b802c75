//! `dynode reproduce`: a table or figure of the paper from a shipped config (or `--config`):
//! its runs (a sweep of model or agent runs, or Figure 3's pipeline), then its report, all
//! under `--out`. Tasks that cannot run here (MuJoCo without the `mujoco` feature or library)
//! are left out and shown as "n/a".

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::ValueEnum;
use serde::Serialize;

use crate::config::agent::AgentConfig;
use crate::config::{ConfigError, ConfigFile, ModelAccuracyConfig, to_ron};
use crate::fig3::Fig3Config;
use crate::outln;
use crate::output::{Output, note};
use crate::run::RunOptions;
use crate::rundir::{lock_dir, write_atomic};
use crate::{report, sweep};

/// What `reproduce` can reproduce.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Target {
    /// Table 1: MPE of the NN baseline, DyNODE-Euler and DyNODE-RK4 at 200, 500 and 3000
    /// samples on the paper's tasks (configs/table1.ron).
    Table1,
    /// Figure 2: MPE vs training samples.
    Fig2,
    /// Figure 3: MountainCar phase space of a SAC policy's data, true and reconstructed.
    Fig3,
    /// Figure 4: prediction error vs horizon, 1000 samples.
    Fig4,
    /// Figure 8: SAC vs MVE-SAC vs DyNODE-SAC learning curves.
    Fig8,
}

impl Target {
    /// The target's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Target::Table1 => "table1",
            Target::Fig2 => "fig2",
            Target::Fig3 => "fig3",
            Target::Fig4 => "fig4",
            Target::Fig8 => "fig8",
        }
    }
}

/// What a reproduction is asked to do (the `reproduce` command's flags).
#[derive(Clone, Debug)]
pub struct Settings {
    /// Which table or figure.
    pub target: Target,
    /// The quick profile.
    pub quick: bool,
    /// Output directory: everything goes under it.
    pub out: PathBuf,
    /// Parallel runs (default: the number of cores).
    pub jobs: Option<usize>,
    /// An experiment config instead of the shipped one.
    pub config: Option<PathBuf>,
    /// No progress output.
    pub quiet: bool,
    /// `--slurm FILE`: write a Slurm script (job array + aggregation) instead of running.
    pub slurm: Option<PathBuf>,
}

/// A shipped config: its path for messages and its text, embedded at build time.
macro_rules! shipped {
    ($name:literal) => {
        (
            concat!("configs/", $name),
            include_str!(concat!("../../../configs/", $name)),
        )
    };
}

/// The shipped config of a target: (its path for messages, its text), embedded at build time.
pub fn shipped_config(target: Target, quick: bool) -> (&'static str, &'static str) {
    match (target, quick) {
        (Target::Table1, false) => shipped!("table1.ron"),
        (Target::Table1, true) => shipped!("quick/table1.ron"),
        (Target::Fig2, false) => shipped!("fig2.ron"),
        (Target::Fig2, true) => shipped!("quick/fig2.ron"),
        (Target::Fig3, false) => shipped!("fig3.ron"),
        (Target::Fig3, true) => shipped!("quick/fig3.ron"),
        (Target::Fig4, false) => shipped!("fig4.ron"),
        (Target::Fig4, true) => shipped!("quick/fig4.ron"),
        (Target::Fig8, false) => shipped!("fig8.ron"),
        (Target::Fig8, true) => shipped!("quick/fig8.ron"),
    }
}

/// The config text of a reproduction: `--config FILE` or the shipped one, with a label for
/// messages.
fn reproduction_config(a: &Settings) -> Result<(String, String)> {
    Ok(match &a.config {
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|source| ConfigError::Io {
                path: p.clone(),
                source,
            })?,
        ),
        None => {
            let (path, text) = shipped_config(a.target, a.quick);
            (format!("{path} (built into this binary)"), text.to_string())
        }
    })
}

/// Tasks that cannot run here, with the reason.
pub type Unavailable = Vec<(String, String)>;

/// Splits `tasks` into those that can run here and those that cannot (with the reason);
/// any other error (an unknown name) is returned.
pub fn available_tasks(tasks: &[String]) -> Result<(Vec<String>, Unavailable)> {
    let (mut ok, mut missing) = (Vec::new(), Vec::new());
    for t in tasks {
        match crate::tasks::check_available(t) {
            Ok(()) => ok.push(crate::tasks::canonical(t)?.to_string()),
            Err(e) if e.is_unavailable() => {
                missing.push((crate::tasks::canonical(t)?.to_string(), e.to_string()))
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok((ok, missing))
}

/// Writes a reproduction's `config.ron` under `out`, saying when it replaces a different one
/// (an earlier reproduction with another config in the same directory).
fn write_reproduction_config(out: &Path, text: &str) -> Result<()> {
    let path = out.join("config.ron");
    if std::fs::read_to_string(&path).is_ok_and(|old| old != text) {
        note(format_args!(
            "note: replacing {} (an earlier reproduction's config; its runs stay under runs/ \
             and are not part of this report)",
            path.display()
        ));
    }
    write_atomic(&path, text.as_bytes())
}

/// A reproduction under way: its settings, the label of its config (for messages) and the
/// worker threads it runs on.
struct Reproduction<'a> {
    settings: &'a Settings,
    label: String,
    jobs: usize,
}

impl Reproduction<'_> {
    /// ` (quick)` for the quick profile, else nothing.
    fn quick(&self) -> &'static str {
        if self.settings.quick { " (quick)" } else { "" }
    }

    /// Says on stderr what is about to run, and which tasks are left out.
    fn announce(&self, runs: usize, missing: &[(String, String)]) {
        note(format_args!(
            "reproduce {}{}: {runs} runs from {} -> {}",
            self.settings.target.name(),
            self.quick(),
            self.label,
            self.settings.out.display()
        ));
        for (t, why) in missing {
            note(format_args!("note: {t} left out (shown as n/a): {why}"));
        }
    }

    /// Runs a sweep reproduction: writes its `config`, leaves out the runs of `tasks` that
    /// cannot run here (listed in the report), runs the others of `specs`, then reports on them
    /// (under `out/runs`); `layout` names the recordings' paths in the message. Returns the
    /// number of runs.
    fn sweep<J: sweep::Job>(
        &self,
        config: &impl Serialize,
        tasks: &[String],
        specs: Vec<J>,
        layout: &str,
        out: &mut Output,
    ) -> Result<usize> {
        write_reproduction_config(&self.settings.out, &to_ron(config))?;
        let (ok, missing) = available_tasks(tasks)?;
        let specs: Vec<J> = specs
            .into_iter()
            .filter(|s| ok.iter().any(|t| t == s.task()))
            .collect();
        let root = &self.settings.out;
        self.announce(specs.len(), &missing);
        let progress = !self.settings.quiet;
        let results = sweep::run_sweep(&specs, root, self.jobs, &RunOptions::default(), progress);
        let sweep_result = sweep::finish_sweep(&results);
        // Only this config's runs: `runs/` may hold an earlier config's runs with another
        // protocol.
        let dirs: Vec<PathBuf> = specs
            .iter()
            .map(|s| root.join(s.rel_dir()))
            .filter(|d| d.exists())
            .collect();
        let mut c = crate::results::collect(&dirs)?;
        c.unavailable = missing.into_iter().collect();
        let rep = report::write_report(&c, root, 1000)?;
        sweep_result?;
        rep.print(out);
        // Only when the runs wrote recordings (a config may turn them off).
        if dirs
            .iter()
            .any(|d| d.join(crate::rundir::files::RECORDING).is_file())
        {
            outln!(
                out,
                "recordings: {}/runs/{layout}/recording.rrd (open with `rerun FILE`)",
                root.display()
            );
        }
        Ok(specs.len())
    }
}

/// Reproduces `settings.target` under `settings.out` (locked for the command): writes the
/// config used (`config.ron`), runs and reports, then `timing.txt`. Lines go to `out`.
pub fn reproduce(settings: &Settings, out: &mut Output) -> Result<()> {
    let t = Instant::now();
    let (label, text) = reproduction_config(settings)?;
    let path = PathBuf::from(&label);
    let root = &settings.out;
    // Its config.ron would replace the run's.
    crate::rundir::refuse_run_dir_as_out("--out", root)?;
    std::fs::create_dir_all(root).with_context(|| format!("creating {}", root.display()))?;
    let _lock = lock_dir(root)?;
    let r = Reproduction {
        settings,
        label,
        jobs: settings.jobs.unwrap_or_else(sweep::default_jobs),
    };
    if let Some(file) = &settings.slurm {
        return write_slurm(settings, &text, &path, file, out);
    }
    let runs = match settings.target {
        Target::Table1 | Target::Fig2 | Target::Fig4 => {
            let config = ModelAccuracyConfig::from_ron(&text, &path)?;
            let layout = "<task>/<model>/n<samples>/seed<seed>";
            r.sweep(&config, &config.tasks, config.runs(), layout, out)?
        }
        Target::Fig8 => {
            let config = AgentConfig::from_ron(&text, &path)?;
            crate::config::validate_name(&config.name, &path)?;
            let layout = "<task>/<algorithm>/seed<seed>";
            r.sweep(&config, &config.tasks, config.runs(), layout, out)?
        }
        Target::Fig3 => {
            let config = Fig3Config::from_ron(&text, &path)?;
            write_reproduction_config(root, &to_ron(&config))?;
            r.announce(1, &[]);
            let f = crate::fig3::reproduce(&config, root, !settings.quiet)?;
            for p in [&f.table, &f.summary, &f.plot, &f.recording] {
                outln!(out, "wrote:  {}", p.display());
            }
            1
        }
    };
    let timing = format!(
        "reproduce {}{}: {} runs in {:.1} s with {} jobs\n",
        settings.target.name(),
        if settings.quick { " --quick" } else { "" },
        runs,
        t.elapsed().as_secs_f64(),
        r.jobs
    );
    write_atomic(&root.join("timing.txt"), timing.as_bytes())?;
    out.write(format_args!("{timing}"));
    Ok(())
}

/// `reproduce --slurm FILE`: writes the reproduction's `config.ron` under `out` and a Slurm
/// script whose array tasks run its runs from that file (`dynode sweep` or `train-agent
/// --index I`) and whose aggregation job (afterok) is `dynode reproduce` on the same config
/// and `--out`: every run is then finished and skipped, and the report is the one a local
/// `reproduce` writes.
fn write_slurm(
    settings: &Settings,
    text: &str,
    path: &Path,
    file: &Path,
    out: &mut Output,
) -> Result<()> {
    let root = &settings.out;
    let (command, name, runs, config_text) = match settings.target {
        Target::Table1 | Target::Fig2 | Target::Fig4 => {
            let config = ModelAccuracyConfig::from_ron(text, path)?;
            let runs = config.runs().len();
            (
                sweep::SlurmCommand::Sweep,
                config.name.clone(),
                runs,
                to_ron(&config),
            )
        }
        Target::Fig8 => {
            let config = AgentConfig::from_ron(text, path)?;
            crate::config::validate_name(&config.name, path)?;
            let runs = config.runs().len();
            (
                sweep::SlurmCommand::TrainAgent,
                config.name.clone(),
                runs,
                to_ron(&config),
            )
        }
        Target::Fig3 => anyhow::bail!(
            "--slurm: fig3 is one pipeline, not a sweep of runs; run `dynode reproduce fig3` on \
             one node"
        ),
    };
    // Before anything is written.
    sweep::check_slurm_file(file)?;
    write_reproduction_config(root, &config_text)?;
    let job = sweep::SlurmJob {
        command,
        aggregate: sweep::Aggregate::Reproduce(settings.target.name()),
        name: &name,
        config: &root.join("config.ron"),
        out: root,
        runs,
    };
    sweep::write_slurm(&job, file, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_configs_parse_and_validate() {
        for quick in [false, true] {
            for t in [
                Target::Table1,
                Target::Fig2,
                Target::Fig3,
                Target::Fig4,
                Target::Fig8,
            ] {
                let (path, text) = shipped_config(t, quick);
                let p = Path::new(path);
                match t {
                    Target::Fig3 => Fig3Config::from_ron(text, p).map(|_| ()),
                    Target::Fig8 => AgentConfig::from_ron(text, p).map(|_| ()),
                    _ => ModelAccuracyConfig::from_ron(text, p).map(|_| ()),
                }
                .unwrap_or_else(|e| panic!("{path}: {e}"));
                // Quick profiles stay on pure-Rust tasks (the README's main job needs no MuJoCo).
                if quick {
                    assert!(!text.contains("cheetah-run") && !text.contains("walker-walk"));
                }
            }
        }
    }

    /// The one-sitting Figure 8 profile (issue 15, item 3) parses and validates, and has the
    /// issue's shape: two of the paper's tasks, the three algorithms, at least 3 seeds, the
    /// reference update settings (only the step budget and the evaluation schedule changed).
    #[test]
    fn fig8_profile_parses_with_the_reference_updates() {
        let path = crate::config::configs_dir().join("fig8-profile.ron");
        let text = std::fs::read_to_string(&path).unwrap();
        let c = AgentConfig::from_ron(&text, &path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.tasks, ["cartpole-swingup", "reacher-easy"]);
        assert_eq!(c.algorithms.len(), 3);
        assert!(c.seeds.len() >= 3);
        let reference = dynode_rl::RlConfig::default();
        assert_eq!(c.rl.sac, reference.sac);
        assert_eq!(c.rl.mve, reference.mve);
        assert_eq!(c.rl.model_training, reference.model_training);
    }

    /// The Figure 8 variants differ from the profile only in what their comments declare:
    /// cheetah-run at 100k steps (SAC and DyNODE-SAC), and mountain car with Figure 3's
    /// exploration (the random steps, their repeat and the first update).
    #[test]
    fn fig8_variants_change_only_what_they_declare() {
        let load = |name: &str| {
            let path = crate::config::configs_dir().join(name);
            let text = std::fs::read_to_string(&path).unwrap();
            AgentConfig::from_ron(&text, &path).unwrap_or_else(|e| panic!("{e}"))
        };
        let profile = load("fig8-profile.ron");
        let long = load("fig8-cheetah-100k.ron");
        assert_eq!(long.tasks, ["cheetah-run"]);
        assert_eq!(long.algorithms, ["sac", "dynode-sac"]);
        assert_eq!(long.seeds, profile.seeds);
        assert_eq!(long.rl.total_steps, 100_000);
        let mut rl = long.rl.clone();
        rl.total_steps = profile.rl.total_steps;
        assert_eq!(rl, profile.rl);
        assert_eq!(long.output, profile.output);

        let explore = load("fig8-mountaincar-explore.ron");
        assert_eq!(explore.tasks, ["mountaincar-continuous"]);
        assert_eq!(
            (&explore.algorithms, &explore.seeds),
            (&profile.algorithms, &profile.seeds)
        );
        let fig3 = crate::fig3::Fig3Config::from_ron(
            shipped_config(Target::Fig3, false).1,
            Path::new("configs/fig3.ron"),
        )
        .unwrap();
        let mut rl = explore.rl.clone();
        assert_eq!(
            (
                rl.initial_random_steps,
                rl.initial_action_repeat,
                rl.learning_starts
            ),
            (
                fig3.agent.initial_random_steps,
                fig3.agent.initial_action_repeat,
                fig3.agent.learning_starts
            )
        );
        rl.initial_random_steps = profile.rl.initial_random_steps;
        rl.initial_action_repeat = profile.rl.initial_action_repeat;
        rl.learning_starts = profile.rl.learning_starts;
        assert_eq!(rl, profile.rl);
        assert_eq!(explore.output, profile.output);
    }

    /// The default protocol, chosen by the protocol study (docs/reproduction.md, "The default").
    const DEFAULT_PROTOCOL: &str = "authors-code";

    /// Table 1, Figure 2 and Figure 4 run the chosen candidate's tasks, models, data and
    /// evaluation at 5 seeds (so one `--out` shares their runs), and their quick profiles the
    /// same protocol with fewer iterations and seeds; Figure 3 its NN and DyNODE-RK4 models.
    #[test]
    fn the_shipped_profiles_run_the_default_protocol() {
        let path = crate::config::configs_dir().join(format!("protocols/{DEFAULT_PROTOCOL}.ron"));
        let chosen = ModelAccuracyConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        for t in [Target::Table1, Target::Fig2, Target::Fig4] {
            for quick in [false, true] {
                let (path, text) = shipped_config(t, quick);
                let c = ModelAccuracyConfig::from_ron(text, Path::new(path)).unwrap();
                assert_eq!((&c.data, &c.eval), (&chosen.data, &chosen.eval), "{path}");
                assert_eq!(c.models.len(), chosen.models.len(), "{path}");
                for (m, d) in c.models.iter().zip(&chosen.models) {
                    if quick {
                        let fewer = dynode_dynamics::ModelConfig {
                            iterations: d.iterations,
                            ..m.clone()
                        };
                        assert_eq!(&fewer, d, "{path}: only the iterations differ");
                        assert!(m.iterations < d.iterations, "{path}");
                    } else {
                        assert_eq!(m, d, "{path}");
                    }
                }
                if !quick {
                    assert_eq!(c.tasks, chosen.tasks, "{path}");
                    assert_eq!(c.seeds, [0, 1, 2, 3, 4], "{path}");
                }
            }
        }
        // Figure 3 trains the default's NN and DyNODE-RK4 (its own data: one random rollout).
        for quick in [false, true] {
            let (path, text) = shipped_config(Target::Fig3, quick);
            let c = Fig3Config::from_ron(text, Path::new(path)).unwrap();
            assert_eq!(c.models.len(), 2, "{path}");
            for (m, d) in c.models.iter().zip([&chosen.models[0], &chosen.models[2]]) {
                assert_eq!(m.kind, d.kind, "{path}");
                let same_iterations = dynode_dynamics::ModelConfig {
                    iterations: d.iterations,
                    ..m.clone()
                };
                assert_eq!(
                    &same_iterations, d,
                    "{path}: only the iterations may differ"
                );
                assert_eq!(m.iterations < d.iterations, quick, "{path}");
            }
        }
    }

    /// The protocol study's candidate configs (configs/protocols) parse and validate, and
    /// differ from today's protocol in what their header says.
    #[test]
    fn protocol_configs_parse_and_validate() {
        let dir = crate::config::configs_dir().join("protocols");
        let mut names = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let c = ModelAccuracyConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(c.seeds, vec![0, 1, 2], "{}", path.display());
            assert_eq!(c.runs().len(), 6 * 3 * 3 * 3, "{}", path.display());
            names.push(c);
        }
        let by = |n: &str| {
            names
                .iter()
                .find(|c| c.name == format!("protocol-{n}"))
                .unwrap_or_else(|| panic!("{n}"))
        };
        let today = by("today");
        assert_eq!(today.data.max_len, 200);
        assert_eq!(today.eval.windows, crate::config::EvalWindows::FreshResets);
        let episodes = by("episodes");
        assert_eq!(episodes.data.max_len, 1000);
        assert_eq!(
            episodes.eval.windows,
            crate::config::EvalWindows::Offsets {
                episode_steps: 1000
            }
        );
        assert_eq!(episodes.models, today.models);
        assert!(
            by("episodes-noise")
                .models
                .iter()
                .all(|m| m.state_noise_std > 0.0)
        );
        assert!(
            by("episodes-floor")
                .models
                .iter()
                .all(|m| m.std_floor.is_some())
        );
        assert!(
            by("episodes-equal-budget")
                .models
                .iter()
                .all(|m| m.iterations == 2000)
        );
        let authors = by("authors-code");
        assert!(authors.models.iter().all(|m| !m.normalize));
        assert!(
            authors.models[1..]
                .iter()
                .all(|m| m.window() == 40 && m.dt == Some(0.001))
        );
    }
}
