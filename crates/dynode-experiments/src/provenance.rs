//! Where a run was computed. Same seed, same config, same machine and version: the same bits.
//! A run resumed on another CPU (faer picks its matrix-product kernels by CPU detection, and
//! another kernel may sum in another order) or by another version of dynode goes on correctly
//! but is then the bit-for-bit run of neither. So each run's checkpoint and summary keep the
//! stretches of its steps (env steps, or training iterations) that each machine and version
//! (with the git commit of the build) computed, and a report names the runs that mixed them.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// What decides a run's bits besides its config: the CPU and the version of dynode.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Machine {
    /// The CPU's model name ([`dynode_autodiff::cpu_model`]).
    pub cpu: String,
    /// The best SIMD level the CPU has ([`dynode_autodiff::SimdLevel::of_cpu`]; not capped by
    /// `DYNODE_SIMD`, which changes no result).
    pub simd: String,
    /// dynode's version: `dynode-experiments`' package version, then `+` and the git commit
    /// the binary was built from when it was built in a git checkout (`0.1.0+68f0f91ab`;
    /// uncommitted changes are not recorded). Runs of older builds record the package version
    /// only.
    pub version: String,
}

impl Machine {
    /// This process's machine.
    pub fn this() -> Machine {
        Machine {
            cpu: dynode_autodiff::cpu_model(),
            simd: dynode_autodiff::SimdLevel::of_cpu().name().to_string(),
            version: version(),
        }
    }
}

/// This build's version: the package version, `+commit` when built from a git checkout
/// (`build.rs`).
pub fn version() -> String {
    env!("DYNODE_VERSION").to_string()
}

impl std::fmt::Display for Machine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}), dynode {}", self.cpu, self.simd, self.version)
    }
}

/// Steps `from..to` of a run, computed on `machine` (`None`: by a version that did not record
/// it).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stretch {
    /// First step (0 for a run's start).
    pub from: u64,
    /// The step it reached.
    pub to: u64,
    /// Who computed it.
    pub machine: Option<Machine>,
}

/// Records that `machine` computed a run's steps up to `to`, the run having been at `from`
/// when this process took it up: extends the last stretch when it is the same machine's and
/// ends at `from` (a run resumed where it was made stays one stretch, as if never stopped),
/// otherwise starts a new one, after an unrecorded one when the history does not reach `from`
/// (a checkpoint of a version that kept none).
pub fn record(history: &mut Vec<Stretch>, from: u64, to: u64, machine: &Machine) {
    let reached = history.last().map_or(0, |s| s.to);
    if reached < from {
        history.push(Stretch {
            from: reached,
            to: from,
            machine: None,
        });
    }
    match history.last_mut() {
        Some(last) if last.to == from && last.machine.as_ref() == Some(machine) => last.to = to,
        _ => history.push(Stretch {
            from,
            to,
            machine: Some(machine.clone()),
        }),
    }
}

/// A process's part of a run: the history it found (its checkpoint's), the step it took the
/// run up at, and this machine. [`Session::history`] is what a checkpoint at `to` records.
pub struct Session {
    earlier: Vec<Stretch>,
    resumed_at: u64,
    machine: Machine,
}

impl Session {
    /// This process takes up a run at step `resumed_at` (0 for a new run), after `earlier`.
    pub fn start(earlier: Vec<Stretch>, resumed_at: u64) -> Session {
        Session {
            earlier,
            resumed_at,
            machine: Machine::this(),
        }
    }

    /// The run's history once this process has reached step `to` ([`record`]).
    pub fn history(&self, to: u64) -> Vec<Stretch> {
        let mut h = self.earlier.clone();
        record(&mut h, self.resumed_at, to, &self.machine);
        h
    }
}

/// The `## Computed on` section of a report: every machine that computed its runs, with the
/// number of runs, and each run that more than one computed (or partly an unrecorded one),
/// stretch by stretch. Empty when no run recorded any (summaries of older versions).
pub fn markdown<'a>(runs: impl IntoIterator<Item = (String, &'a [Stretch])>) -> String {
    let runs: Vec<(String, &[Stretch])> = runs.into_iter().collect();
    if runs.iter().all(|(_, h)| h.is_empty()) {
        return String::new();
    }
    let mut machines: Vec<(Option<&Machine>, usize)> = Vec::new();
    let mut mixed = Vec::new();
    for (label, history) in &runs {
        let mut seen: Vec<Option<&Machine>> = Vec::new();
        if history.is_empty() {
            seen.push(None);
        }
        for s in history.iter() {
            if !seen.contains(&s.machine.as_ref()) {
                seen.push(s.machine.as_ref());
            }
        }
        for m in &seen {
            match machines.iter_mut().find(|(k, _)| k == m) {
                Some((_, n)) => *n += 1,
                None => machines.push((*m, 1)),
            }
        }
        if seen.len() > 1 {
            mixed.push((label, history));
        }
    }
    let name =
        |m: Option<&Machine>| m.map_or_else(|| "not recorded".to_string(), Machine::to_string);
    let mut md = String::from("\n## Computed on\n\n");
    for (m, n) in &machines {
        let _ = writeln!(md, "- {}: {n} of {} runs", name(*m), runs.len());
    }
    if !mixed.is_empty() {
        md.push_str(
            "\nResumed on another machine or version (each part is bitwise reproducible on \
             its own machine, the whole run on none):\n",
        );
        for (label, history) in mixed {
            let parts: Vec<String> = history
                .iter()
                .map(|s| format!("steps {}-{} on {}", s.from, s.to, name(s.machine.as_ref())))
                .collect();
            let _ = writeln!(md, "- {label}: {}", parts.join("; "));
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn machine(cpu: &str) -> Machine {
        Machine {
            cpu: cpu.into(),
            simd: "avx2".into(),
            version: "0.1.0".into(),
        }
    }

    #[test]
    fn the_version_names_the_commit_of_a_git_build() {
        let v = version();
        let (package, commit) = v.split_once('+').unwrap_or((&v, ""));
        assert_eq!(package, env!("CARGO_PKG_VERSION"));
        // Built in a git checkout (this repository's tests are), the commit is HEAD's.
        if let Ok(out) = std::process::Command::new("git")
            .args(["rev-parse", "HEAD"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            && out.status.success()
        {
            let head = String::from_utf8(out.stdout).unwrap();
            assert!(
                commit.len() >= 7 && head.trim().starts_with(commit),
                "version {v}, HEAD {head}"
            );
        }
    }

    #[test]
    fn a_run_resumed_where_it_was_made_stays_one_stretch() {
        let (a, b) = (machine("A"), machine("B"));
        let mut h = Vec::new();
        record(&mut h, 0, 5000, &a);
        record(&mut h, 5000, 10000, &a);
        assert_eq!(
            h,
            vec![Stretch {
                from: 0,
                to: 10000,
                machine: Some(a.clone())
            }]
        );
        record(&mut h, 10000, 15000, &b);
        record(&mut h, 15000, 20000, &a);
        let parts: Vec<(u64, u64, &str)> = h
            .iter()
            .map(|s| (s.from, s.to, s.machine.as_ref().unwrap().cpu.as_str()))
            .collect();
        assert_eq!(
            parts,
            vec![(0, 10000, "A"), (10000, 15000, "B"), (15000, 20000, "A")]
        );
    }

    #[test]
    fn a_checkpoint_without_history_gets_an_unrecorded_stretch() {
        let mut h = Vec::new();
        record(&mut h, 7000, 9000, &machine("A"));
        assert_eq!(h.len(), 2);
        assert_eq!(
            (h[0].from, h[0].to, h[0].machine.is_none()),
            (0, 7000, true)
        );
        assert_eq!((h[1].from, h[1].to), (7000, 9000));
        // A resumed run that took no step adds nothing but a zero-length stretch once.
        let mut h = vec![];
        record(&mut h, 0, 0, &machine("A"));
        record(&mut h, 0, 0, &machine("A"));
        assert_eq!(h.len(), 1);
    }

    #[test]
    fn the_report_names_machines_and_mixed_runs() {
        let (a, b) = (machine("A"), machine("B"));
        let one = vec![Stretch {
            from: 0,
            to: 100,
            machine: Some(a.clone()),
        }];
        let mut two = one.clone();
        record(&mut two, 100, 200, &b);
        let md = markdown([
            ("x seed0".to_string(), &one[..]),
            ("x seed1".into(), &two[..]),
        ]);
        assert!(md.contains("- A (avx2), dynode 0.1.0: 2 of 2 runs"), "{md}");
        assert!(md.contains("- B (avx2), dynode 0.1.0: 1 of 2 runs"), "{md}");
        assert!(
            md.contains("- x seed1: steps 0-100 on A (avx2), dynode 0.1.0; steps 100-200 on B"),
            "{md}"
        );
        assert!(!md.contains("- x seed0:"), "{md}");
        // Summaries of older versions record nothing: no section.
        assert_eq!(markdown([("old".to_string(), &[][..])]), "");
        // Mixed with recorded ones, they are counted as not recorded.
        let md = markdown([("old".to_string(), &[][..]), ("new".into(), &one[..])]);
        assert!(md.contains("- not recorded: 1 of 2 runs"), "{md}");
    }
}
