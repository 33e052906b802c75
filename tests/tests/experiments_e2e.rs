//! End-to-end tests of the `dynode` CLI (run in-process through
//! `dynode_experiments::cli::main_with_args`): a small reproduction profile produces its table,
//! plots and recordings and gives identical metrics when run again; an interrupted run resumes
//! bit for bit; corrupt configs and checkpoints give clear errors and leave earlier results
//! untouched; a written `.rrd` decodes back to the logged values; bad input (oversized or
//! do-nothing settings, hostile names and paths for Slurm scripts) is refused with errors that
//! name the file or flag, the field and the reason.

use std::path::{Path, PathBuf};

use dynode_experiments::provenance::{Machine, Stretch};
use dynode_experiments::record::{read_scalars, read_views};
use dynode_experiments::results::{RunSummary, read_metrics, read_summary};
use dynode_tests::{dynode, dynode_stdout, s, tmp};

/// A profile even smaller than `configs/quick/table1.ron`, to keep the test fast: two tasks,
/// three small models, two sample sizes, one seed, a short evaluation.
const TEST_PROFILE: &str = r#"(
    name: "e2e",
    tasks: ["cartpole-swingup", "mountaincar-continuous"],
    models: [
        (kind: Nn, hidden: [32, 32], iterations: 60),
        (kind: DyNode(solver: Euler, window: 10, substeps: 1), hidden: [32, 32], iterations: 30),
        (kind: DyNode(solver: Rk4, window: 5, substeps: 1), hidden: [32, 32], iterations: 30),
    ],
    samples: [200, 400],
    seeds: [0],
    data: (max_len: 100),
    eval: (sequences: 3, steps: 40, seed: 77),
    output: (checkpoint_every: 10, log_every: 5, recording: true),
)
"#;

/// All run directories under `out/runs`, sorted.
fn run_dirs(out: &Path) -> Vec<PathBuf> {
    fn walk(p: &Path, acc: &mut Vec<PathBuf>) {
        if p.join("config.ron").exists() {
            acc.push(p.to_path_buf());
            return;
        }
        let mut es: Vec<_> = std::fs::read_dir(p)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_dir())
            .collect();
        es.sort();
        for e in es {
            walk(&e, acc);
        }
    }
    let mut acc = Vec::new();
    walk(&out.join("runs"), &mut acc);
    acc
}

/// A summary without its wall-clock timings (which differ between identical runs).
fn results(dir: &Path) -> RunSummary {
    let mut s = read_summary(dir).unwrap();
    s.timing.train_seconds = 0.0;
    s.timing.eval_seconds = 0.0;
    s
}

#[test]
fn test_profile_produces_outputs_and_reruns_identically() {
    let root = tmp("profile");
    let root = root.path();
    let config = root.join("e2e.ron");
    std::fs::write(&config, TEST_PROFILE).unwrap();
    let (a, b) = (root.join("a"), root.join("b"));
    for out in [&a, &b] {
        dynode(&[
            "reproduce",
            "table1",
            "--config",
            s(&config),
            "--out",
            s(out),
            "--jobs",
            "2",
            "--quiet",
        ])
        .unwrap();
    }
    // Table, plots, recordings, config copy.
    let table = std::fs::read_to_string(a.join("table1.md")).unwrap();
    assert!(table.contains("| 200 | CartPole-Swingup |"), "{table}");
    assert!(table.contains("| 200 | MountainCar |"), "{table}");
    // The paper's rows of tasks this profile does not run stay, with our cells empty.
    assert!(
        table.contains("| 200 | Cheetah-Run | — | 0.109 ± 0.015 |"),
        "{table}"
    );
    assert!(
        table.contains("0.371 ± 0.065"),
        "paper value missing:\n{table}"
    );
    // Where the runs were computed: this machine, every run.
    let here = format!("## Computed on\n\n- {}: ", Machine::this());
    assert!(table.contains(&here), "{table}");
    for png in ["fig2.png", "fig4.png"] {
        let bytes = std::fs::read(a.join(png)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{png}");
        assert!(dynode_experiments::plot::is_dynode_png(&bytes), "{png}");
        assert!(bytes.len() > 10_000, "{png} is suspiciously small");
    }
    assert!(a.join("config.ron").exists());
    let dirs_a = run_dirs(&a);
    assert_eq!(dirs_a.len(), 2 * 3 * 2);
    for d in &dirs_a {
        for f in [
            "config.ron",
            "metrics.csv",
            "checkpoint.json",
            "summary.json",
            "recording.rrd",
        ] {
            assert!(d.join(f).exists(), "{} missing in {}", f, d.display());
        }
        let s = read_summary(d).unwrap();
        assert!(s.eval.mpe.is_finite() && s.eval.mpe > 0.0);
        assert_eq!(s.eval.per_step.len(), 40);
    }
    // The second, independent run gives identical metrics and results.
    let dirs_b = run_dirs(&b);
    assert_eq!(dirs_a.len(), dirs_b.len());
    for (da, db) in dirs_a.iter().zip(&dirs_b) {
        assert_eq!(
            std::fs::read(da.join("metrics.csv")).unwrap(),
            std::fs::read(db.join("metrics.csv")).unwrap(),
            "{}",
            da.display()
        );
        assert_eq!(results(da), results(db), "{}", da.display());
    }
    // Re-running into an existing output skips finished runs and leaves them as they were.
    let before = std::fs::read(dirs_a[0].join("summary.json")).unwrap();
    dynode(&[
        "reproduce",
        "table1",
        "--config",
        s(&config),
        "--out",
        s(&a),
        "--quiet",
    ])
    .unwrap();
    assert_eq!(
        before,
        std::fs::read(dirs_a[0].join("summary.json")).unwrap()
    );

    // The recording decodes back to the logged values.
    let d = dirs_a
        .iter()
        .find(|d| d.ends_with("runs/mountaincar-continuous/dynode-rk4/n200/seed0"))
        .unwrap();
    let rrd = d.join("recording.rrd");
    let step = read_scalars(&rrd, "step").unwrap();
    let metrics = read_metrics(&d.join("metrics.csv")).unwrap();
    let logged: Vec<(i64, f64)> = metrics
        .iter()
        .map(|r| (r.iteration as i64, r.loss))
        .collect();
    assert_eq!(step["train/loss"], logged);
    let horizon = read_scalars(&rrd, "horizon").unwrap();
    let summary = read_summary(d).unwrap();
    let curve: Vec<f64> = horizon["mpe/up_to"].iter().map(|p| p.1).collect();
    assert_eq!(curve, summary.eval.mpe_up_to);
    assert_eq!(horizon["mpe/per_step"].len(), 40);
    let eval = read_scalars(&rrd, "eval_step").unwrap();
    // True and predicted of a dimension are siblings under one parent (one plot).
    for seq in [0, 2] {
        for dim in ["position", "velocity"] {
            for series in ["true", "predicted"] {
                let e = format!("eval/seq{seq}/{dim}/{series}");
                assert_eq!(eval.get(&e).map(Vec::len), Some(41), "{e}");
            }
        }
    }
    // Every series is also on the `overview` timeline the default layout opens on.
    let overview = read_scalars(&rrd, "overview").unwrap();
    assert_eq!(overview["train/loss"], logged);
    assert_eq!(overview["mpe/up_to"], horizon["mpe/up_to"]);
    assert_eq!(
        overview["eval/seq0/position/predicted"],
        eval["eval/seq0/position/predicted"]
    );
    // The blueprint: loss, gradient norm, MPE, the drawings, true vs predicted per dimension.
    let views = read_views(&rrd).unwrap();
    let view = |class: &str, origin: &str| (class.to_string(), origin.to_string());
    for v in [
        view("TimeSeries", "/train/loss"),
        view("TimeSeries", "/train/grad_norm"),
        view("TimeSeries", "/mpe"),
        view("2D", "/real"),
        view("2D", "/imagined"),
        view("TimeSeries", "/eval/seq0/position"),
        view("TimeSeries", "/eval/seq0/velocity"),
        view("2D", "/phase_space"),
    ] {
        assert!(views.contains(&v), "no view {v:?} in {views:?}");
    }
    assert_eq!(views.len(), 8, "{views:?}");
}

#[test]
fn interrupted_run_resumes_bit_for_bit() {
    let root = tmp("resume");
    let root = root.path();
    let (full, cut) = (root.join("full"), root.join("cut"));
    let common = [
        "train-model",
        "--task",
        "mountaincar-continuous",
        "--model",
        "dynode-euler",
        "--samples",
        "300",
        "--seed",
        "3",
        "--iterations",
        "40",
        "--hidden",
        "24,24",
    ];
    let with = |out: &Path, extra: &[&str]| {
        let mut v: Vec<String> = common.iter().map(|s| s.to_string()).collect();
        v.extend(["--out".to_string(), s(out).to_string()]);
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let run = |v: Vec<String>| {
        let mut all = vec!["dynode".to_string()];
        all.extend(v);
        dynode_experiments::cli::main_with_output(all, &mut std::io::sink())
    };
    run(with(&full, &[])).unwrap();
    run(with(&cut, &["--stop-after", "17"])).unwrap();
    assert!(cut.join("checkpoint.json").exists());
    assert!(
        !cut.join("summary.json").exists(),
        "a stopped run is not finished"
    );
    run(with(&cut, &[])).unwrap();
    assert_eq!(
        std::fs::read(full.join("metrics.csv")).unwrap(),
        std::fs::read(cut.join("metrics.csv")).unwrap()
    );
    assert_eq!(results(&full), results(&cut));
    // Stopped and resumed on one machine: one stretch of history, as if never stopped.
    assert_eq!(
        results(&cut).computed_on,
        [Stretch {
            from: 0,
            to: 40,
            machine: Some(Machine::this())
        }]
    );
    // `evaluate` on the finished run reproduces the summary's MPE.
    let report = root.join("eval.json");
    dynode(&["evaluate", s(&full), "--out", s(&report)]).unwrap();
    let rep: dynode_dynamics::EvalReport =
        serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(rep.mpe, results(&full).eval.mpe);
}

#[test]
fn corrupt_config_and_checkpoint_give_clear_errors_and_keep_results() {
    let root = tmp("corrupt");
    let root = root.path();
    let good = root.join("good.ron");
    let small = TEST_PROFILE
        .replace(
            r#"tasks: ["cartpole-swingup", "mountaincar-continuous"]"#,
            r#"tasks: ["mountaincar-continuous"]"#,
        )
        .replace("samples: [200, 400]", "samples: [200]");
    std::fs::write(&good, &small).unwrap();
    let out = root.join("out");
    dynode(&[
        "reproduce",
        "table1",
        "--config",
        s(&good),
        "--out",
        s(&out),
        "--quiet",
    ])
    .unwrap();
    let table_before = std::fs::read(out.join("table1.md")).unwrap();
    let dirs = run_dirs(&out);
    let summaries_before: Vec<Vec<u8>> = dirs
        .iter()
        .map(|d| std::fs::read(d.join("summary.json")).unwrap())
        .collect();

    // Unknown field: file, line, field.
    let bad = root.join("bad.ron");
    std::fs::write(
        &bad,
        small.replace("seeds: [0],", "seeds: [0],\n    sedes: [1],"),
    )
    .unwrap();
    let e = dynode(&[
        "reproduce",
        "table1",
        "--config",
        s(&bad),
        "--out",
        s(&out),
        "--quiet",
    ])
    .unwrap_err();
    let msg = format!("{e:#}");
    assert!(msg.contains("bad.ron:11:"), "{msg}");
    assert!(msg.contains("sedes"), "{msg}");
    // Wrong type: file, line, field.
    std::fs::write(&bad, small.replace("seeds: [0]", "seeds: [\"zero\"]")).unwrap();
    let msg = format!(
        "{:#}",
        dynode(&["sweep", s(&bad), "--out", s(&out)]).unwrap_err()
    );
    assert!(msg.contains("bad.ron:10:"), "{msg}");
    assert!(msg.contains("field `seeds[0]`"), "{msg}");
    // Impossible values name the field.
    for (from, to, field) in [
        ("steps: 40", "steps: 0", "eval.steps"),
        ("window: 10,", "window: 0,", "models[1].kind.window"),
        (
            "iterations: 60)",
            "iterations: 60, state_noise_std: -1.0)",
            "models[0].state_noise_std",
        ),
        ("mountaincar-continuous", "mountaincar-discrete", "tasks[0]"),
    ] {
        std::fs::write(&bad, small.replace(from, to)).unwrap();
        let msg = format!(
            "{:#}",
            dynode(&["sweep", s(&bad), "--out", s(&out)]).unwrap_err()
        );
        assert!(
            msg.contains("bad.ron") && msg.contains(field),
            "{field}: {msg}"
        );
    }
    assert_eq!(table_before, std::fs::read(out.join("table1.md")).unwrap());

    // A corrupt checkpoint of an interrupted run: a clear error naming the file; finished runs
    // and the corrupt file itself are left alone.
    let more = root.join("more.ron");
    std::fs::write(
        &more,
        small.replace("samples: [200]", "samples: [200, 300]"),
    )
    .unwrap();
    dynode(&[
        "sweep",
        s(&more),
        "--out",
        s(&out),
        "--stop-after",
        "10",
        "--quiet",
    ])
    .unwrap();
    let stopped = out.join("runs/mountaincar-continuous/dynode-euler/n300/seed0");
    let ck = stopped.join("checkpoint.json");
    assert!(ck.exists() && !stopped.join("summary.json").exists());
    std::fs::write(&ck, b"{\"model\": {\"format\": \"dynode-model\", trunc").unwrap();
    let msg = format!(
        "{:#}",
        dynode(&["sweep", s(&more), "--out", s(&out), "--quiet"]).unwrap_err()
    );
    assert!(msg.contains("1 of 6 runs failed"), "{msg}");
    let msg = format!(
        "{:#}",
        dynode(&[
            "train-model",
            "--config",
            s(&stopped.join("config.ron")),
            "--out",
            s(&stopped),
        ])
        .unwrap_err()
    );
    assert!(
        msg.contains("checkpoint.json") && msg.contains("corrupt"),
        "{msg}"
    );
    assert_eq!(
        std::fs::read(&ck).unwrap(),
        b"{\"model\": {\"format\": \"dynode-model\", trunc"
    );
    for (d, before) in dirs.iter().zip(&summaries_before) {
        assert_eq!(&std::fs::read(d.join("summary.json")).unwrap(), before);
    }
    // The other interrupted runs were resumed and finished.
    let other = out.join("runs/mountaincar-continuous/nn/n300/seed0");
    assert!(other.join("summary.json").exists());
}

/// A tiny one-run profile (well under a second) for the bad-input tests.
const TINY: &str = r#"(
    name: "tiny",
    tasks: ["mountaincar-continuous"],
    models: [(kind: Nn, hidden: [8], iterations: 3)],
    samples: [50],
    seeds: [0],
    data: (max_len: 50),
    eval: (sequences: 1, steps: 5, seed: 77),
    output: (checkpoint_every: 0, log_every: 1, recording: false),
)
"#;

/// `{e:#}` of a failing CLI call.
fn error_of(args: &[&str]) -> String {
    format!("{:#}", dynode(args).expect_err("must fail"))
}

#[test]
fn oversized_and_do_nothing_settings_are_refused_before_anything_runs() {
    let root = tmp("sizes");
    let root = root.path();
    let bad = root.join("bad.ron");
    let out = root.join("out");
    for (from, to, field, reason) in [
        (
            "hidden: [8]",
            "hidden: [8, 100000, 100000]",
            "models[0].hidden[1]",
            "of weights",
        ),
        (
            "iterations: 3)",
            "iterations: 3, batch_size: 1000000000)",
            "models[0].batch_size",
            "activations",
        ),
        (
            "samples: [50]",
            "samples: [1000000000000]",
            "samples[0]",
            "of training data",
        ),
        (
            "sequences: 1,",
            "sequences: 1000000000,",
            "eval.sequences",
            "held-out",
        ),
        ("steps: 5,", "steps: 1000000000,", "eval.steps", "held-out"),
        (
            "iterations: 3)",
            "iterations: 100000000000)",
            "models[0].iterations",
            "metrics rows",
        ),
        (
            "iterations: 3)",
            "iterations: 0)",
            "models[0].iterations",
            "at least 1",
        ),
        (
            "sequences: 1,",
            "sequences: 0,",
            "eval.sequences",
            "at least 1",
        ),
        (
            "log_every: 1,",
            "log_every: 0,",
            "output.log_every",
            "at least 1",
        ),
        (
            "hidden: [8]",
            "hidden: []",
            "models[0].hidden",
            "at least one layer",
        ),
        (
            "name: \"tiny\"",
            "name: \"a\\nb\"",
            "name",
            "control characters",
        ),
    ] {
        let text = TINY.replace(from, to);
        assert_ne!(text, TINY, "{from}");
        std::fs::write(&bad, text).unwrap();
        let msg = error_of(&["sweep", s(&bad), "--out", s(&out)]);
        assert!(
            msg.contains(&format!("bad.ron: field `{field}`")) && msg.contains(reason),
            "{field}: {msg}"
        );
        if reason != "at least 1" && field != "name" && !reason.contains("layer") {
            assert!(msg.contains("limit: 8 GiB"), "{msg}");
        }
    }
    assert!(!out.exists(), "nothing may be written for a refused config");
    // Flags that bypass config files are checked the same way and named.
    let m = |args: &[&str]| error_of(args);
    let o = s(&out);
    let msg = m(&[
        "collect",
        "--task",
        "cartpole-swingup",
        "--samples",
        "1000000000000",
        "--out",
        o,
    ]);
    assert!(
        msg.starts_with("--samples 1000000000000: ") && msg.contains("PiB"),
        "{msg}"
    );
    let msg = m(&[
        "collect",
        "--task",
        "cartpole-swingup",
        "--max-len",
        "0",
        "--out",
        o,
    ]);
    assert!(msg.starts_with("--max-len 0: "), "{msg}");
    let msg = m(&["train-model", "--hidden", "100000,100000", "--out", o]);
    assert!(
        msg.starts_with("--hidden 100000,100000: hidden[0]: 100000 units need ~"),
        "{msg}"
    );
    let msg = m(&["train-model", "--samples", "1000000000000", "--out", o]);
    assert!(msg.starts_with("--samples 1000000000000: "), "{msg}");
    let msg = m(&["train-model", "--iterations", "0", "--out", o]);
    assert!(
        msg.starts_with("--iterations 0: must be at least 1"),
        "{msg}"
    );
    assert!(!out.exists());
    // `evaluate` checks its flags before loading anything.
    let run = root.join("run");
    dynode(&[
        "train-model",
        "--task",
        "mountaincar-continuous",
        "--model",
        "nn",
        "--samples",
        "50",
        "--iterations",
        "2",
        "--hidden",
        "8",
        "--out",
        s(&run),
    ])
    .unwrap();
    // `--horizon` is the old name of `--steps`.
    for (flag, field) in [
        ("--sequences", "sequences"),
        ("--steps", "steps"),
        ("--horizon", "steps"),
    ] {
        let msg = m(&["evaluate", s(&run), flag, "10000000000"]);
        assert!(
            msg.starts_with(&format!("--{field} 10000000000: ")) && msg.contains("limit: 8 GiB"),
            "{msg}"
        );
    }
    let msg = m(&["evaluate", s(&run), "--sequences", "0"]);
    assert!(msg.contains("must be at least 1"), "{msg}");
}

#[test]
fn messages_name_the_flag_once_without_doubled_prefixes_or_raw_identifiers() {
    let root = tmp("messages");
    let root = root.path();
    let out = root.join("out");
    // `--task` errors name the flag, not a config field.
    let msg = error_of(&["train-model", "--task", "nope", "--out", s(&out)]);
    assert!(
        msg.starts_with("--task nope: unknown task \"nope\"; known: "),
        "{msg}"
    );
    assert!(
        !msg.contains("<command line>") && !msg.contains("tasks[0]"),
        "{msg}"
    );
    let msg = error_of(&["collect", "--task", "nope", "--out", s(&out)]);
    assert!(msg.starts_with("--task nope: unknown task"), "{msg}");
    // clap's own errors come back as clap errors (the binary prints them as they are).
    let e = dynode(&["train-model", "--smaples", "3"]).unwrap_err();
    let usage = e.downcast_ref::<clap::Error>().expect("a clap error");
    assert_eq!(usage.exit_code(), 2);
    let text = usage.to_string();
    assert!(
        text.starts_with("error: ") && !text.contains("error: error:"),
        "{text}"
    );
    // An OS error is printed once.
    let missing = root.join("missing.ron");
    let msg = error_of(&["sweep", s(&missing), "--out", s(&out)]);
    assert_eq!(msg.matches("No such file or directory").count(), 1, "{msg}");
    assert!(msg.contains("missing.ron"), "{msg}");
    let msg = error_of(&[
        "reproduce",
        "table1",
        "--config",
        s(&missing),
        "--out",
        s(&out),
    ]);
    assert_eq!(msg.matches("No such file or directory").count(), 1, "{msg}");
    // Enum names as a config writes them, not as raw identifiers.
    let agents = root.join("agents.ron");
    std::fs::write(
        &agents,
        r#"(name: "a", tasks: ["mountaincar-continuous"], algorithms: ["sac"], seeds: [0],
            rl: (algorithm: ppo))"#,
    )
    .unwrap();
    let msg = error_of(&["train-agent", "--config", s(&agents), "--out", s(&out)]);
    assert!(msg.contains("`mve-sac`") && !msg.contains("r#"), "{msg}");
    // Help texts do not hard-code counts that drift from the shipped configs.
    let (r, help) = dynode_stdout(&["reproduce", "--help"]);
    r.unwrap();
    assert!(
        help.contains("table1") && !help.contains("4 tasks"),
        "{help}"
    );
}

#[test]
fn slurm_scripts_quote_hostile_names_and_paths() {
    use dynode_experiments::sweep::shell_quote;
    let root = tmp("slurm");
    let root = root.path();
    let config = root.join("c $(touch pwned1).ron");
    std::fs::write(
        &config,
        TINY.replace(
            "name: \"tiny\"",
            "name: \"x $(touch pwned2) `touch pwned3`\"",
        ),
    )
    .unwrap();
    let out = root.join("out$(touch_pwned4)");
    let script_path = root.join("job.sh");
    let (r, stdout) = dynode_stdout(&[
        "sweep",
        s(&config),
        "--out",
        s(&out),
        "--slurm",
        s(&script_path),
    ]);
    r.unwrap();
    assert!(stdout.contains("1 array tasks"), "{stdout}");
    assert!(
        out.join("slurm").is_dir(),
        "Slurm needs the log directory before the job starts"
    );
    let script = std::fs::read_to_string(&script_path).unwrap();
    assert!(
        script.contains("#SBATCH --job-name=dynode-x___touch_pwned2___touch_pwned3_\n"),
        "{script}"
    );
    // Run the command part with the binary replaced by a printer of its argv.
    let exe = std::env::current_exe().unwrap();
    let exe = shell_quote(s(&exe));
    assert!(script.contains(&format!("exec {exe} sweep ")), "{script}");
    let script = script.replace(&format!("exec {exe} "), "printf '%s\\n' ");
    std::fs::write(&script_path, &script).unwrap();
    let syntax = std::process::Command::new("bash")
        .arg("-n")
        .arg(&script_path)
        .status()
        .unwrap();
    assert!(syntax.success());
    let run = std::process::Command::new("bash")
        .arg(&script_path)
        .current_dir(root)
        .env("SLURM_ARRAY_TASK_ID", "0")
        .output()
        .unwrap();
    assert!(run.status.success(), "{run:?}");
    assert_eq!(
        String::from_utf8(run.stdout).unwrap(),
        format!(
            "sweep\n{}\n--out\n{}\n--index\n0\n--jobs\n1\n",
            s(&config),
            s(&out)
        )
    );
    for name in std::fs::read_dir(root).unwrap() {
        let name = name.unwrap().file_name().into_string().unwrap();
        assert!(!name.starts_with("pwned"), "injected: {name}");
    }
    // An output directory Slurm's #SBATCH --output cannot hold is refused, naming --out.
    let spaced = root.join("with space");
    let msg = error_of(&[
        "sweep",
        s(&config),
        "--out",
        s(&spaced),
        "--slurm",
        s(&script_path),
    ]);
    assert!(
        msg.starts_with("--out ") && msg.contains("#SBATCH --output"),
        "{msg}"
    );
}

/// `train-model` arguments of a small MountainCar run (checkpoints at 25 hold two metrics rows).
fn small_run(out: &Path, model: &str, samples: &str, extra: &[&str]) -> anyhow::Result<()> {
    let mut args = vec![
        "train-model",
        "--task",
        "mountaincar-continuous",
        "--model",
        model,
        "--samples",
        samples,
        "--iterations",
        "40",
        "--hidden",
        "16,16",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    dynode(&args)
}

/// The error of a command, with its causes.
fn err_of(r: anyhow::Result<()>) -> String {
    format!("{:#}", r.expect_err("the command should fail"))
}

#[test]
fn resume_skip_evaluate_and_report_refuse_files_of_other_runs() {
    let root = tmp("crosscheck");
    let root = root.path();
    let (a, b, full) = (root.join("a"), root.join("b"), root.join("full"));
    let euler = "dynode-euler";
    small_run(&full, euler, "300", &[]).unwrap();
    // Two interrupted runs that differ only in their samples (the same model config).
    small_run(&a, euler, "300", &["--stop-after", "25"]).unwrap();
    small_run(&b, euler, "200", &["--stop-after", "25"]).unwrap();
    let (metrics, ck) = (a.join("metrics.csv"), a.join("checkpoint.json"));
    let good_metrics = std::fs::read(&metrics).unwrap();
    let good_ck = std::fs::read(&ck).unwrap();
    let text = String::from_utf8(good_metrics.clone()).unwrap();
    let truncated = text
        .lines()
        .take(2)
        .map(|l| format!("{l}\n"))
        .collect::<String>();
    let zeroed = vec![0u8; good_metrics.len()];
    let other = std::fs::read(b.join("metrics.csv")).unwrap();
    for (case, bytes, want) in [
        (
            "zeroed",
            Some(zeroed.as_slice()),
            "holds 0 rows up to the checkpoint",
        ),
        (
            "truncated",
            Some(truncated.as_bytes()),
            "holds 1 rows up to the checkpoint",
        ),
        ("deleted", None, "metrics.csv is missing"),
        ("swapped", Some(other.as_slice()), "differ from those"),
    ] {
        match bytes {
            Some(b) => std::fs::write(&metrics, b).unwrap(),
            None => std::fs::remove_file(&metrics).unwrap(),
        }
        let msg = err_of(small_run(&a, euler, "300", &[]));
        assert!(
            msg.contains(&format!("{} does not match", metrics.display()))
                || msg.contains(&format!("{} is missing", metrics.display())),
            "{case}: {msg}"
        );
        assert!(msg.contains(want), "{case}: {msg}");
        // Nothing was deleted or rewritten.
        assert_eq!(std::fs::read(&ck).unwrap(), good_ck, "{case}");
        assert!(!a.join("summary.json").exists(), "{case}");
    }
    // Another run's checkpoint (same model config, other samples).
    std::fs::write(&metrics, &good_metrics).unwrap();
    std::fs::copy(b.join("checkpoint.json"), &ck).unwrap();
    let msg = err_of(small_run(&a, euler, "300", &[]));
    assert!(
        msg.contains(&format!("{} belongs to another run", ck.display())),
        "{msg}"
    );
    // Rows after the checkpoint (written just before an interruption) are dropped, as they
    // should be: the run resumes and ends as the uninterrupted one.
    std::fs::write(&ck, &good_ck).unwrap();
    std::fs::write(&metrics, format!("{text}30,0.5,0.5\n")).unwrap();
    small_run(&a, euler, "300", &[]).unwrap();
    assert_eq!(
        std::fs::read(&metrics).unwrap(),
        std::fs::read(full.join("metrics.csv")).unwrap()
    );
    assert_eq!(results(&a), results(&full));

    // A finished run whose summary.json is another run's: skipping and report refuse it.
    small_run(&b, euler, "200", &[]).unwrap();
    let summary = a.join("summary.json");
    let good_summary = std::fs::read(&summary).unwrap();
    std::fs::copy(b.join("summary.json"), &summary).unwrap();
    let msg = err_of(small_run(&a, euler, "300", &[]));
    assert!(
        msg.contains(&format!("{} belongs to another run", summary.display())),
        "{msg}"
    );
    let msg = err_of(dynode(&["report", s(root), "--out", s(&root.join("rep"))]));
    assert!(
        msg.contains(&format!("{} belongs to another run", summary.display())),
        "{msg}"
    );
    std::fs::write(&summary, &good_summary).unwrap();
    dynode(&["report", s(root), "--out", s(&root.join("rep"))]).unwrap();

    // `evaluate` refuses a checkpoint of another model copied into a run directory.
    let nn = root.join("nn");
    small_run(&nn, "nn", "300", &[]).unwrap();
    std::fs::copy(&ck, nn.join("checkpoint.json")).unwrap();
    let msg = err_of(dynode(&["evaluate", s(&nn)]));
    assert!(
        msg.contains("belongs to another model: it holds dynode-euler")
            && msg.contains("config.ron is nn"),
        "{msg}"
    );
}

#[test]
fn outputs_never_replace_directories_or_links() {
    let root = tmp("kinds");
    let root = root.path();
    let dir = root.join("taken");
    std::fs::create_dir(&dir).unwrap();
    std::fs::write(dir.join("keep"), b"x").unwrap();
    let link = root.join("link");
    std::os::unix::fs::symlink(dir.join("keep"), &link).unwrap();
    for (out, what) in [(&dir, "directory"), (&link, "symbolic link")] {
        let msg = err_of(dynode(&[
            "collect",
            "--task",
            "mountaincar-continuous",
            "--samples",
            "10",
            "--out",
            s(out),
        ]));
        assert_eq!(
            msg,
            format!(
                "{}: refusing to replace a {what} with a file",
                out.display()
            )
        );
    }
    assert!(dir.join("keep").exists() && std::fs::read_link(&link).is_ok());
    let mut names: Vec<_> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert_eq!(names, ["link", "taken"], "no temporary file left");
}

/// Every file of `dir` (recursively, relative names) with its bytes.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    fn walk(root: &Path, p: &Path, acc: &mut Vec<(PathBuf, Vec<u8>)>) {
        for e in std::fs::read_dir(p).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, acc);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_path_buf();
                acc.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    let mut acc = Vec::new();
    walk(dir, dir, &mut acc);
    acc.sort();
    acc
}

#[test]
fn outputs_never_replace_existing_files() {
    let root = tmp("no-replace");
    let root = root.path();
    let run = root.join("run");
    small_run(&run, "nn", "200", &[]).unwrap();
    let before = snapshot(&run);
    // `evaluate --out` onto the run's own files (or any existing file): refused before the
    // evaluation, the run intact.
    for f in ["summary.json", "checkpoint.json", "config.ron"] {
        let target = run.join(f);
        let msg = err_of(dynode(&["evaluate", s(&run), "--out", s(&target)]));
        assert!(
            msg.starts_with(&format!("{}: exists; name another file", target.display())),
            "{msg}"
        );
    }
    // `collect --out` onto a run's metrics.csv or a user's CSV: refused before collecting.
    let user = root.join("mine.csv");
    std::fs::write(&user, "a,b\n1,2\n").unwrap();
    for target in [run.join("metrics.csv"), user.clone()] {
        let msg = err_of(dynode(&[
            "collect",
            "--task",
            "mountaincar-continuous",
            "--samples",
            "10",
            "--out",
            s(&target),
        ]));
        assert!(msg.contains(": exists; name another file"), "{msg}");
    }
    assert_eq!(snapshot(&run), before, "the run is untouched");
    assert_eq!(std::fs::read_to_string(&user).unwrap(), "a,b\n1,2\n");
    // A new file is written, once.
    let eval = root.join("eval.json");
    dynode(&["evaluate", s(&run), "--out", s(&eval)]).unwrap();
    let first = std::fs::read(&eval).unwrap();
    assert!(err_of(dynode(&["evaluate", s(&run), "--out", s(&eval)])).contains("exists"));
    assert_eq!(std::fs::read(&eval).unwrap(), first);
    let data = root.join("data.json");
    let collect = || {
        dynode(&[
            "collect",
            "--task",
            "mountaincar-continuous",
            "--samples",
            "10",
            "--out",
            s(&data),
        ])
    };
    collect().unwrap();
    assert!(err_of(collect()).contains("exists"));

    // `report --out` a run directory, `reproduce --out` a run directory: refused, nothing
    // written into it.
    let msg = err_of(dynode(&["report", s(&run), "--out", s(&run)]));
    assert!(
        msg.starts_with(&format!("--out {}: a run directory", run.display())),
        "{msg}"
    );
    let config = root.join("tiny.ron");
    std::fs::write(&config, TINY).unwrap();
    let msg = err_of(dynode(&[
        "reproduce",
        "table1",
        "--config",
        s(&config),
        "--out",
        s(&run),
        "--quiet",
    ]));
    assert!(
        msg.contains("a run directory (it holds config.ron)"),
        "{msg}"
    );
    // Nor a sweep's or an agent sweep's root (their runs/ and lock would go into the run), with
    // or without `--slurm`.
    let script = root.join("refused.sh");
    let agents = root.join("agents.ron");
    std::fs::write(
        &agents,
        r#"(name: "refused", tasks: ["mountaincar-continuous"], algorithms: ["sac"], seeds: [0],
            rl: (total_steps: 100, initial_random_steps: 50, learning_starts: 50,
                 sac: (hidden: [4], batch_size: 4), eval: (every: 100, episodes: 1)),
            output: (checkpoint_every: 100, log_every: 50, recording: false))"#,
    )
    .unwrap();
    for args in [
        vec!["sweep", s(&config), "--out", s(&run)],
        vec!["sweep", s(&config), "--out", s(&run), "--slurm", s(&script)],
        vec!["train-agent", "--config", s(&agents), "--out", s(&run)],
    ] {
        let msg = err_of(dynode(&args));
        assert!(
            msg.starts_with(&format!("--out {}: a run directory", run.display())),
            "{args:?}: {msg}"
        );
    }
    assert!(!script.exists());
    assert_eq!(snapshot(&run), before, "the run is untouched");

    // `--slurm FILE`: an earlier script of ours is regenerated in place, anything else is
    // refused before anything is written.
    let out = root.join("sweep");
    let script = root.join("job.sh");
    let slurm = |file: &Path| dynode(&["sweep", s(&config), "--out", s(&out), "--slurm", s(file)]);
    slurm(&script).unwrap();
    std::fs::write(
        &script,
        std::fs::read_to_string(&script).unwrap() + "# edited\n",
    )
    .unwrap();
    slurm(&script).unwrap();
    assert!(
        !std::fs::read_to_string(&script)
            .unwrap()
            .contains("# edited")
    );
    std::fs::remove_dir_all(&out).unwrap();
    let msg = err_of(slurm(&user));
    assert!(msg.contains("mine.csv: exists"), "{msg}");
    assert_eq!(std::fs::read_to_string(&user).unwrap(), "a,b\n1,2\n");
    assert!(!out.exists(), "nothing written for a refused --slurm FILE");
}

#[test]
fn runs_never_take_over_a_directory_that_is_not_theirs() {
    let root = tmp("takeover");
    let root = root.path();
    // A user's folder with a metrics.csv and a recording; another tool's checkpoint.
    let user = root.join("user");
    std::fs::create_dir(&user).unwrap();
    std::fs::write(user.join("metrics.csv"), "mine\n").unwrap();
    std::fs::write(user.join("recording.rrd"), "mine").unwrap();
    let tool = root.join("tool");
    std::fs::create_dir(&tool).unwrap();
    std::fs::write(tool.join("checkpoint.json"), "{}").unwrap();
    for dir in [&user, &tool] {
        let before = snapshot(dir);
        let msg = err_of(small_run(dir, "nn", "200", &[]));
        assert!(
            msg.contains(&format!(
                "{} is not empty but holds no config.ron",
                dir.display()
            )),
            "{msg}"
        );
        assert_eq!(
            snapshot(dir),
            before,
            "nothing written, not even a lock file"
        );
    }
    // A run whose config.ron was deleted, run again with another seed.
    let run = root.join("run");
    small_run(&run, "nn", "200", &["--stop-after", "25"]).unwrap();
    std::fs::remove_file(run.join("config.ron")).unwrap();
    let before = snapshot(&run);
    let msg = err_of(small_run(&run, "nn", "200", &["--seed", "1"]));
    assert!(
        msg.contains("holds no config.ron (it holds checkpoint."),
        "{msg}"
    );
    assert_eq!(snapshot(&run), before);
    // The same for a sweep's run directories.
    let out = root.join("sweep");
    let dir = out.join("runs/mountaincar-continuous/nn/n50/seed0");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("metrics.csv"), "mine\n").unwrap();
    let config = root.join("tiny.ron");
    std::fs::write(&config, TINY).unwrap();
    let msg = err_of(dynode(&["sweep", s(&config), "--out", s(&out), "--quiet"]));
    assert!(
        msg.contains("holds no config.ron (it holds metrics.csv)"),
        "{msg}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("metrics.csv")).unwrap(),
        "mine\n"
    );
}
