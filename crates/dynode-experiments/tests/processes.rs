//! Tests that run the real `dynode` binary as separate processes (only this package's tests
//! get its path, `CARGO_BIN_EXE_dynode`): two processes on one run directory or `--out` (one
//! is refused with the holder's pid, the other finishes), and fault injection (runs killed
//! with SIGKILL at random points, resumed each time, end byte-identical to an uninterrupted
//! run). `cargo xtask faults --kills N` runs the fault test with more kills
//! (`DYNODE_FAULT_KILLS`, `DYNODE_FAULT_SEED`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng as _, SeedableRng as _};

mod common;
use common::{DYNODE, agent_config, scratch};

/// A model run with frequent checkpoints (about a second in the dev profile).
fn model_spec(iterations: u64) -> String {
    format!(
        r#"(
    experiment: "processes",
    task: "mountaincar-continuous",
    model: (kind: DyNode(solver: Euler, window: 10, substeps: 1), hidden: [16, 16], iterations: {iterations}, seed: 3),
    samples: 300,
    seed: 3,
    data: (max_len: 100),
    eval: (sequences: 3, steps: 40, seed: 77),
    output: (checkpoint_every: 10, log_every: 5, recording: true),
)
"#
    )
}

fn dynode(args: &[&Path]) -> Command {
    let mut c = Command::new(DYNODE);
    c.args(args).stdout(Stdio::null()).stderr(Stdio::piped());
    c
}

/// `dynode train-model --config SPEC --out DIR`.
fn train_model(spec: &Path, dir: &Path) -> Command {
    let mut c = dynode(&[Path::new("train-model"), Path::new("--config"), spec]);
    c.args([Path::new("--out"), dir]);
    c
}

/// `dynode train-agent --config CONFIG --out DIR --quiet --jobs 2`.
fn train_agent(config: &Path, out: &Path) -> Command {
    let mut c = dynode(&[Path::new("train-agent"), Path::new("--config"), config]);
    c.args([Path::new("--out"), out]);
    c.args(["--quiet", "--jobs", "2"]);
    c
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Waits until the lock file `dir/dynode.lock` names `child` (it has claimed the directory).
fn wait_for_lock(dir: &Path, child: &mut Child) {
    let (want, t) = (child.id().to_string(), Instant::now());
    while std::fs::read_to_string(dir.join("dynode.lock"))
        .ok()
        .as_deref()
        != Some(&want)
    {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the first process ended early"
        );
        assert!(t.elapsed() < Duration::from_secs(30), "no lock after 30 s");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// While a first process holds `locked`, a second one (`second`) fails at once, naming the
/// first's pid and the lock file; the first then finishes.
fn second_is_refused(mut first: Command, mut second: Command, locked: &Path) {
    let mut a = first.spawn().unwrap();
    wait_for_lock(locked, &mut a);
    let b = second.output().unwrap();
    assert!(
        a.try_wait().unwrap().is_none(),
        "the first process finished before the second was checked: make it longer"
    );
    let want = format!(
        "{} is in use by pid {} (lock file {})",
        locked.display(),
        a.id(),
        locked.join("dynode.lock").display()
    );
    assert!(
        !b.status.success() && stderr(&b).contains(&want),
        "{}",
        stderr(&b)
    );
    let a = a.wait_with_output().unwrap();
    assert!(a.status.success(), "{}", stderr(&a));
}

#[test]
fn a_second_process_on_a_run_dir_or_out_is_refused() {
    let root = scratch("lock");
    let root = root.path();
    let (spec, agents) = (root.join("run.ron"), root.join("agents.ron"));
    std::fs::write(&spec, model_spec(600)).unwrap();
    std::fs::write(&agents, agent_config(1200, &["sac", "dynode-sac"], true)).unwrap();
    for i in 0..3 {
        let dir = root.join(format!("model{i}"));
        second_is_refused(train_model(&spec, &dir), train_model(&spec, &dir), &dir);
        assert!(dir.join("summary.json").exists());
        let out = root.join(format!("agents{i}"));
        second_is_refused(train_agent(&agents, &out), train_agent(&agents, &out), &out);
        assert!(
            out.join("runs/mountaincar-continuous/sac/seed0/summary.json")
                .exists()
        );
    }
    // Slurm array tasks (`--index`) share their --out and lock only their own run directory.
    let out = root.join("array");
    let tasks: Vec<Child> = ["0", "1"]
        .into_iter()
        .map(|i| {
            let mut c = train_agent(&agents, &out);
            c.args(["--index", i]).spawn().unwrap()
        })
        .collect();
    for t in tasks {
        let o = t.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for algo in ["sac", "dynode-sac"] {
        let run = format!("runs/mountaincar-continuous/{algo}/seed0/summary.json");
        assert!(out.join(run).exists(), "{algo}");
    }
}

/// A JSON file without the wall-clock fields (`timing`, `train_seconds`), which differ between
/// identical runs; everything else must be identical.
fn without_timing(path: &Path) -> serde_json::Value {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("timing");
    o.remove("train_seconds");
    v
}

/// Every run directory under `root` (holding `config.ron`), relative to it.
fn run_dirs(root: &Path, at: &Path, out: &mut Vec<PathBuf>) {
    if at.join("config.ron").exists() {
        out.push(at.strip_prefix(root).unwrap().to_path_buf());
    }
    for e in std::fs::read_dir(at).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            run_dirs(root, &p, out);
        }
    }
}

/// Runs `cmd(dir)` to the end in `reference`, then kills it `kills` times (SIGKILL after a
/// random delay within the length of an uninterrupted run, seeded): in a fresh directory,
/// starts and kills it until a process ends on its own, then checks that the directory holds
/// the same metrics, checkpoints and summaries (minus timings) as the reference, and no
/// temporary files; again in another fresh directory until all kills are spent. Returns the
/// number of directories.
fn killed_and_resumed(
    cmd: impl Fn(&Path) -> Command,
    reference: &Path,
    faulty: &Path,
    kills: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> usize {
    let t = Instant::now();
    let o = cmd(reference).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let span = t.elapsed().as_secs_f64();
    let mut dirs = Vec::new();
    run_dirs(reference, reference, &mut dirs);
    assert!(!dirs.is_empty());
    let (mut killed, mut cycles) = (0, 0);
    while killed < kills {
        let dir = faulty.join(format!("cycle{cycles}"));
        cycles += 1;
        loop {
            let mut child = cmd(&dir).spawn().unwrap();
            std::thread::sleep(Duration::from_secs_f64(rng.random_range(0.0..span)));
            let running = killed < kills && child.try_wait().unwrap().is_none();
            if running {
                child.kill().unwrap();
                killed += 1;
            }
            let o = child.wait_with_output().unwrap();
            if !running {
                assert!(o.status.success(), "after {killed} kills: {}", stderr(&o));
                break;
            }
        }
        for d in &dirs {
            let (r, f) = (reference.join(d), dir.join(d));
            let ctx = format!("{} after {killed} kills", f.display());
            assert_eq!(
                std::fs::read(r.join("metrics.csv")).unwrap(),
                std::fs::read(f.join("metrics.csv")).unwrap(),
                "{ctx}"
            );
            for file in ["summary.json", "checkpoint.json"] {
                assert_eq!(
                    without_timing(&r.join(file)),
                    without_timing(&f.join(file)),
                    "{file} in {ctx}"
                );
            }
            for e in std::fs::read_dir(&f).unwrap() {
                let name = e.unwrap().file_name();
                assert!(
                    !name.to_string_lossy().ends_with(".tmp"),
                    "{name:?} in {ctx}"
                );
            }
        }
    }
    cycles
}

fn kills() -> usize {
    std::env::var("DYNODE_FAULT_KILLS").map_or(5, |k| k.parse().expect("DYNODE_FAULT_KILLS"))
}

#[test]
fn killed_runs_resume_to_identical_results() {
    let seed = std::env::var("DYNODE_FAULT_SEED").map_or(0, |s| s.parse().expect("seed"));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let root = scratch("faults");
    let root = root.path();
    let (spec, agents) = (root.join("run.ron"), root.join("agents.ron"));
    std::fs::write(&spec, model_spec(400)).unwrap();
    std::fs::write(&agents, agent_config(1200, &["sac", "dynode-sac"], true)).unwrap();
    let n = kills();
    let model = killed_and_resumed(
        |dir| train_model(&spec, dir),
        &root.join("model-ref"),
        &root.join("model"),
        n,
        &mut rng,
    );
    let agent = killed_and_resumed(
        |dir| train_agent(&agents, dir),
        &root.join("agents-ref"),
        &root.join("agents"),
        n,
        &mut rng,
    );
    eprintln!("{n} kills of each kind: {model} model run dirs, {agent} agent run dirs resumed");
}
