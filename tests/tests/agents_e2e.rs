//! End-to-end tests of the RL commands (in-process through
//! `dynode_experiments::cli::main_with_args`): `train-agent` gives identical results when run
//! twice, an interrupted agent run resumes bit for bit, corrupt configs and checkpoints give
//! clear errors and leave earlier results alone, the recording decodes back to the metrics, and
//! tiny `reproduce fig3` / `reproduce fig8` profiles write their figures and tables.

use std::path::Path;

use dynode_experiments::provenance::{Machine, Stretch};
use dynode_experiments::record::read_scalars;
use dynode_experiments::results::{AgentSummary, read_agent_metrics, read_agent_summary};
use dynode_tests::{dynode, s, tmp};

/// A tiny agent config: SAC and DyNODE-SAC (value expansion from step 300) on MountainCar,
/// 400 env steps, small networks.
const AGENTS: &str = r#"(
    name: "e2e-agents",
    tasks: ["mountaincar-continuous"],
    algorithms: ["sac", "dynode-sac"],
    seeds: [0],
    rl: (
        total_steps: 400,
        initial_random_steps: 200,
        learning_starts: 200,
        sac: (hidden: [16, 16], batch_size: 16),
        mve: (horizon: 3, start_step: 300),
        model: Some((kind: DyNode(solver: Rk4, window: 3, substeps: 1), hidden: [16, 16], batch_size: 16)),
        model_training: (every: 50, steps: 5, warmup_steps: 20),
        eval: (every: 200, episodes: 1),
    ),
    output: (checkpoint_every: 100, log_every: 50, recording: true),
)
"#;

/// A summary without its wall-clock timings.
fn results(dir: &Path) -> AgentSummary {
    let mut s = read_agent_summary(dir).unwrap();
    s.timing.train_seconds = 0.0;
    s.timing.steps_per_second = 0.0;
    s
}

const RUNS: [&str; 2] = [
    "runs/mountaincar-continuous/sac/seed0",
    "runs/mountaincar-continuous/dynode-sac/seed0",
];

#[test]
fn train_agent_is_deterministic_and_resumes_bit_for_bit() {
    let root = tmp("train");
    let root = root.path();
    let config = root.join("agents.ron");
    std::fs::write(&config, AGENTS).unwrap();
    let (a, b, cut) = (root.join("a"), root.join("b"), root.join("cut"));
    for out in [&a, &b] {
        dynode(&[
            "train-agent",
            "--config",
            s(&config),
            "--out",
            s(out),
            "--quiet",
        ])
        .unwrap();
    }
    // Interrupted at env step 250 (a multiple of log_every), then resumed.
    dynode(&[
        "train-agent",
        "--config",
        s(&config),
        "--out",
        s(&cut),
        "--stop-after",
        "230",
        "--quiet",
    ])
    .unwrap();
    for run in RUNS {
        assert!(cut.join(run).join("checkpoint.json").exists());
        assert!(!cut.join(run).join("summary.json").exists(), "{run}");
        let m = read_agent_metrics(&cut.join(run).join("metrics.csv")).unwrap();
        assert_eq!(m.iter().map(|r| r.step).max(), Some(250), "{run}");
    }
    // The first part of SAC's run as if computed on another CPU (what a run resumed in a
    // later session on another machine looks like): its history must say so.
    let ck_path = cut.join(RUNS[0]).join("checkpoint.json");
    let mut ck: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ck_path).unwrap()).unwrap();
    let part = &mut ck["computed_on"][0];
    assert_eq!(
        (&part["from"], &part["to"]),
        (&0.into(), &250.into()),
        "{part:#}"
    );
    part["machine"]["cpu"] = "Another CPU".into();
    std::fs::write(&ck_path, ck.to_string()).unwrap();
    // `report --partial` shows the stopped runs at their checkpoint; without it they are
    // listed as unfinished and there is nothing to report.
    let rep_partial = root.join("report-partial");
    assert!(dynode(&["report", s(&cut), "--out", s(&rep_partial)]).is_err());
    dynode(&["report", s(&cut), "--partial", "--out", s(&rep_partial)]).unwrap();
    let md = std::fs::read_to_string(rep_partial.join("agents.md")).unwrap();
    assert!(
        md.contains("| mountaincar-continuous | dynode-sac | 250 |"),
        "{md}"
    );
    for run in RUNS {
        assert!(md.contains(&format!("{run}: env step 250 of 400")), "{md}");
    }
    let csv = std::fs::read_to_string(rep_partial.join("agents.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 2,
        "one evaluation (step 200) per run: {csv}"
    );
    // An impossible evaluation in the checkpoint: an error naming the file, nothing reported.
    let good = std::fs::read(&ck_path).unwrap();
    let mut bad = ck.clone();
    bad["trainer"]["evals"][0]["step"] = 300.into();
    std::fs::write(&ck_path, bad.to_string()).unwrap();
    let e = format!(
        "{:#}",
        dynode(&["report", s(&cut), "--partial", "--out", s(&rep_partial)]).unwrap_err()
    );
    assert!(
        e.contains(&format!(
            "{} is corrupt: evals[0] is at env step 300, after the checkpoint's step 250",
            ck_path.display()
        )),
        "{e}"
    );
    std::fs::write(&ck_path, good).unwrap();
    dynode(&[
        "train-agent",
        "--config",
        s(&config),
        "--out",
        s(&cut),
        "--quiet",
    ])
    .unwrap();
    for run in RUNS {
        let (da, db, dc) = (a.join(run), b.join(run), cut.join(run));
        for f in [
            "config.ron",
            "metrics.csv",
            "checkpoint.json",
            "summary.json",
            "recording.rrd",
        ] {
            assert!(da.join(f).exists(), "{f} missing in {}", da.display());
        }
        let metrics = std::fs::read(da.join("metrics.csv")).unwrap();
        assert_eq!(
            metrics,
            std::fs::read(db.join("metrics.csv")).unwrap(),
            "{run}"
        );
        assert_eq!(
            metrics,
            std::fs::read(dc.join("metrics.csv")).unwrap(),
            "{run}"
        );
        assert_eq!(results(&da), results(&db), "{run}");
        // Resumed on the machine that began it: one stretch, as if never stopped.
        let here = Machine::this();
        let whole = vec![Stretch {
            from: 0,
            to: 400,
            machine: Some(here.clone()),
        }];
        assert_eq!(results(&da).computed_on, whole, "{run}");
        let mut resumed = results(&dc);
        if run == RUNS[0] {
            let parts: Vec<(u64, u64, String)> = resumed
                .computed_on
                .iter()
                .map(|p| (p.from, p.to, p.machine.as_ref().unwrap().cpu.clone()))
                .collect();
            assert_eq!(
                parts,
                [(0, 250, "Another CPU".into()), (250, 400, here.cpu.clone())]
            );
            // The numbers are the same (the "other CPU" was this one).
            resumed.computed_on = whole;
        }
        assert_eq!(results(&da), resumed, "{run}");
        let sum = results(&da);
        assert_eq!(sum.steps, 400);
        assert_eq!(
            sum.evals.iter().map(|e| e.step).collect::<Vec<_>>(),
            [200, 400]
        );
        assert!(sum.final_eval_return.unwrap().is_finite());
        // Metrics on the env-step axis: episodes, evaluations, windowed losses.
        let rows = read_agent_metrics(&da.join("metrics.csv")).unwrap();
        let steps_of = |name: &str| -> Vec<u64> {
            rows.iter()
                .filter(|r| r.name == name)
                .map(|r| r.step)
                .collect()
        };
        assert_eq!(steps_of("eval/return"), [200, 400]);
        assert_eq!(steps_of("train/critic_loss"), [200, 250, 300, 350, 400]);
        if run.contains("dynode-sac") {
            assert!(!steps_of("model/loss").is_empty());
        }
        // The recording holds the same values on the `step` timeline.
        let rec = read_scalars(&da.join("recording.rrd"), "step").unwrap();
        let logged: Vec<(i64, f64)> = rows
            .iter()
            .filter(|r| r.name == "train/critic_loss")
            .map(|r| (r.step as i64, r.value))
            .collect();
        assert_eq!(rec["train/critic_loss"], logged);
        assert_eq!(rec["eval/return"].len(), 2);
    }
    // Running again skips the finished runs and leaves them as they were.
    let before = std::fs::read(a.join(RUNS[1]).join("summary.json")).unwrap();
    dynode(&[
        "train-agent",
        "--config",
        s(&config),
        "--out",
        s(&a),
        "--quiet",
    ])
    .unwrap();
    assert_eq!(
        before,
        std::fs::read(a.join(RUNS[1]).join("summary.json")).unwrap()
    );
    // `report` aggregates agent runs: agents.md, agents.csv, fig8.png.
    let rep = root.join("report");
    dynode(&["report", s(&a), "--out", s(&rep)]).unwrap();
    let md = std::fs::read_to_string(rep.join("agents.md")).unwrap();
    assert!(
        md.contains("| mountaincar-continuous | dynode-sac | 400 |"),
        "{md}"
    );
    assert!(
        std::fs::read(rep.join("fig8.png"))
            .unwrap()
            .starts_with(b"\x89PNG")
    );
    assert!(!rep.join("table1.md").exists());
    // The report names the machine, and the run resumed on another one.
    assert!(
        md.contains(&format!(
            "## Computed on\n\n- {}: 2 of 2 runs",
            Machine::this()
        )),
        "{md}"
    );
    assert!(!md.contains("Resumed on another machine"), "{md}");
    let rep_cut = root.join("report-cut");
    dynode(&["report", s(&cut), "--out", s(&rep_cut)]).unwrap();
    let md = std::fs::read_to_string(rep_cut.join("agents.md")).unwrap();
    assert!(md.contains("- Another CPU ("), "{md}");
    assert!(
        md.contains("- mountaincar-continuous sac seed 0: steps 0-250 on Another CPU"),
        "{md}"
    );
}

/// `--slurm` writes a job array of `train-agent` tasks (one per run) and runs nothing;
/// `--index` runs exactly that run.
#[test]
fn train_agent_slurm_script_and_index() {
    let root = tmp("slurm");
    let root = root.path();
    let config = root.join("agents.ron");
    std::fs::write(&config, AGENTS).unwrap();
    let (script, out) = (root.join("job.sh"), root.join("out"));
    dynode(&[
        "train-agent",
        "--config",
        s(&config),
        "--out",
        s(&out),
        "--slurm",
        s(&script),
    ])
    .unwrap();
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(text.contains("#SBATCH --array=0-1"), "{text}");
    assert!(text.contains("train-agent --config"), "{text}");
    assert!(text.contains("--index \"$SLURM_ARRAY_TASK_ID\""), "{text}");
    assert!(!out.join(RUNS[0]).exists());
    dynode(&[
        "train-agent",
        "--config",
        s(&config),
        "--out",
        s(&out),
        "--index",
        "1",
        "--quiet",
    ])
    .unwrap();
    assert!(!out.join(RUNS[0]).exists());
    assert!(out.join(RUNS[1]).join("summary.json").exists());
    let err = dynode(&[
        "train-agent",
        "--config",
        s(&config),
        "--out",
        s(&out),
        "--index",
        "2",
    ])
    .unwrap_err();
    assert!(format!("{err:#}").contains("--index 2"), "{err:#}");

    // `reproduce fig8 --slurm` leaves its root with the experiment's config.ron and no runs/
    // yet: that root is not a run directory, so the script can be regenerated and its array
    // tasks (`train-agent --out ROOT --index I`) accept it.
    let (repro, script) = (root.join("repro"), root.join("repro.sh"));
    for _ in 0..2 {
        dynode(&[
            "reproduce",
            "fig8",
            "--config",
            s(&config),
            "--out",
            s(&repro),
            "--slurm",
            s(&script),
        ])
        .unwrap();
    }
    assert!(repro.join("config.ron").is_file() && !repro.join("runs").exists());
    let (r, stdout) = dynode_tests::dynode_stdout(&[
        "train-agent",
        "--config",
        s(&repro.join("config.ron")),
        "--out",
        s(&repro),
        "--pending",
    ]);
    r.unwrap();
    assert_eq!(stdout.trim(), "0,1");
}

#[test]
fn corrupt_agent_config_and_checkpoint_give_clear_errors() {
    let root = tmp("corrupt");
    let root = root.path();
    let config = root.join("agents.ron");
    let sac_only = AGENTS.replace(r#"["sac", "dynode-sac"]"#, r#"["sac"]"#);
    std::fs::write(&config, &sac_only).unwrap();
    let out = root.join("out");
    dynode(&[
        "train-agent",
        "--config",
        s(&config),
        "--out",
        s(&out),
        "--quiet",
    ])
    .unwrap();
    let done = out.join(RUNS[0]);
    let summary = std::fs::read(done.join("summary.json")).unwrap();

    let bad = root.join("bad.ron");
    // Each wrong config once; every part its error must name.
    let cases: [(&str, &str, &[&str]); 6] = [
        (
            "seeds: [0],",
            "seeds: [0],\n    colour: 1,",
            &["bad.ron:6:"],
        ),
        (
            "total_steps: 400",
            "total_steps: \"many\"",
            &["bad.ron:7:", "field `rl.total_steps`: Expected integer"],
        ),
        (r#"["sac"]"#, r#"["ppo"]"#, &["field `algorithms[0]`"]),
        (
            "batch_size: 16)",
            "batch_size: 0)",
            &["field `rl.sac.batch_size`"],
        ),
        (
            "log_every: 50",
            "log_every: 30",
            &["field `output.checkpoint_every`"],
        ),
        ("mountaincar-continuous", "pendulum", &["field `tasks[0]`"]),
    ];
    for (from, to, wants) in cases {
        std::fs::write(&bad, sac_only.replace(from, to)).unwrap();
        let msg = format!(
            "{:#}",
            dynode(&[
                "train-agent",
                "--config",
                s(&bad),
                "--out",
                s(&out),
                "--quiet"
            ])
            .unwrap_err()
        );
        for want in wants {
            assert!(
                msg.contains("bad.ron") && msg.contains(want),
                "{want}: {msg}"
            );
        }
    }
    // A corrupt checkpoint of an interrupted run: an error naming the file, which is kept.
    let longer = root.join("longer.ron");
    std::fs::write(&longer, sac_only.replace("seeds: [0]", "seeds: [0, 1]")).unwrap();
    dynode(&[
        "train-agent",
        "--config",
        s(&longer),
        "--out",
        s(&out),
        "--stop-after",
        "100",
        "--quiet",
    ])
    .unwrap();
    let ck = out.join("runs/mountaincar-continuous/sac/seed1/checkpoint.json");
    assert!(ck.exists());
    std::fs::write(&ck, b"{\"trainer\": trunc").unwrap();
    let msg = format!(
        "{:#}",
        dynode(&[
            "train-agent",
            "--config",
            s(&longer),
            "--out",
            s(&out),
            "--quiet"
        ])
        .unwrap_err()
    );
    assert!(
        msg.contains("checkpoint.json") && msg.contains("corrupt"),
        "{msg}"
    );
    assert_eq!(std::fs::read(&ck).unwrap(), b"{\"trainer\": trunc");
    assert_eq!(std::fs::read(done.join("summary.json")).unwrap(), summary);
    // A directory holding a model run is refused.
    let model_run = root.join("model");
    dynode(&[
        "train-model",
        "--task",
        "mountaincar-continuous",
        "--model",
        "nn",
        "--samples",
        "100",
        "--iterations",
        "3",
        "--hidden",
        "8",
        "--out",
        s(&model_run.join(RUNS[0])),
    ])
    .unwrap();
    let msg = format!(
        "{:#}",
        dynode(&[
            "train-agent",
            "--config",
            s(&config),
            "--out",
            s(&model_run),
            "--quiet"
        ])
        .unwrap_err()
    );
    assert!(msg.contains("holds a different run"), "{msg}");
}

/// Even smaller than configs/quick/fig3.ron.
const FIG3: &str = r#"(
    name: "e2e-fig3",
    agent: (
        total_steps: 400,
        initial_random_steps: 200,
        learning_starts: 200,
        sac: (hidden: [16, 16], batch_size: 16),
        eval: (every: 0, episodes: 1),
    ),
    agent_output: (checkpoint_every: 200, log_every: 100),
    data: (episodes: 2, seed: 11),
    eval: (episodes: 1, seed: 12),
    models: [
        (kind: Nn, hidden: [16, 16], iterations: 20),
        (kind: DyNode(solver: Rk4, window: 3, substeps: 1), hidden: [16, 16], iterations: 10),
    ],
)
"#;

#[test]
fn tiny_fig3_and_fig8_reproductions() {
    let root = tmp("figs");
    let root = root.path();
    let c3 = root.join("fig3.ron");
    std::fs::write(&c3, FIG3).unwrap();
    let out3 = root.join("fig3");
    dynode(&[
        "reproduce",
        "fig3",
        "--config",
        s(&c3),
        "--out",
        s(&out3),
        "--quiet",
    ])
    .unwrap();
    for f in [
        "fig3.png",
        "fig3.rrd",
        "fig3.json",
        "fig3.md",
        "config.ron",
        "timing.txt",
    ] {
        assert!(out3.join(f).exists(), "{f}");
    }
    let md = std::fs::read_to_string(out3.join("fig3.md")).unwrap();
    assert!(
        md.contains("| nn |") && md.contains("| dynode-rk4 |"),
        "{md}"
    );
    assert!(out3.join(RUNS[0]).join("summary.json").exists());
    let c8 = root.join("fig8.ron");
    std::fs::write(&c8, AGENTS.replace("seeds: [0]", "seeds: [0, 1]")).unwrap();
    let out8 = root.join("fig8");
    dynode(&[
        "reproduce",
        "fig8",
        "--config",
        s(&c8),
        "--out",
        s(&out8),
        "--quiet",
    ])
    .unwrap();
    let md = std::fs::read_to_string(out8.join("agents.md")).unwrap();
    assert!(
        md.contains("| mountaincar-continuous | sac | 400 |") && md.contains("(n=2)"),
        "{md}"
    );
    let png = std::fs::read(out8.join("fig8.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);
}

#[test]
fn oversized_and_do_nothing_agent_settings_are_refused() {
    let root = tmp("agent-sizes");
    let root = root.path();
    let bad = root.join("bad.ron");
    let out = root.join("out");
    for (from, to, field, reason) in [
        (
            "total_steps: 400,",
            "total_steps: 400, updates_per_step: 0,",
            "rl.updates_per_step",
            "at least 1",
        ),
        (
            "total_steps: 400,",
            "total_steps: 400, replay_capacity: 1000000000,",
            "rl.replay_capacity",
            "of replay buffer",
        ),
        (
            "sac: (hidden: [16, 16]",
            "sac: (hidden: [16, 100000, 100000]",
            "rl.sac.hidden[1]",
            "of weights",
        ),
        (
            "sac: (hidden: [16, 16], batch_size: 16)",
            "sac: (hidden: [16, 16], batch_size: 100000000), replay_capacity: 100000000",
            "rl.sac.batch_size",
            "activations per update",
        ),
        (
            "total_steps: 400,",
            "total_steps: 1000000000000,",
            "rl.total_steps",
            "metrics records",
        ),
        (
            "horizon: 3, start_step",
            "horizon: 10000000, start_step",
            "rl.mve.horizon",
            "value-expansion",
        ),
        (
            "hidden: [16, 16], batch_size: 16)),",
            "hidden: [1048576, 1048576], batch_size: 16)),",
            "rl.model.hidden[0]",
            "of weights",
        ),
        (
            "steps: 5, warmup_steps: 20",
            "steps: 0, warmup_steps: 0",
            "rl.model_training.steps",
            "never train",
        ),
        (
            "name: \"e2e-agents\"",
            "name: \"a\\n#SBATCH --wrap=x\"",
            "name",
            "control characters",
        ),
    ] {
        let text = AGENTS.replace(from, to);
        assert_ne!(text, AGENTS, "{from}");
        std::fs::write(&bad, text).unwrap();
        let e = dynode(&["train-agent", "--config", s(&bad), "--out", s(&out)]).unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains(&format!("bad.ron: field `{field}`")) && msg.contains(reason),
            "{field}: {msg}"
        );
    }
    assert!(!out.exists(), "nothing may be written for a refused config");
    // Figure 3's episode counts are bounded the same way.
    let bad3 = root.join("fig3.ron");
    std::fs::write(
        &bad3,
        FIG3.replace("episodes: 2, seed: 11", "episodes: 100000000, seed: 11"),
    )
    .unwrap();
    let e = dynode(&["reproduce", "fig3", "--config", s(&bad3), "--out", s(&out)]).unwrap_err();
    let msg = format!("{e:#}");
    assert!(
        msg.contains("field `data.episodes`") && msg.contains("limit: 8 GiB"),
        "{msg}"
    );
}

#[test]
fn agent_resume_skip_and_report_refuse_files_of_other_runs() {
    let root = tmp("crosscheck");
    let root = root.path();
    let config = root.join("agents.ron");
    let two_seeds = AGENTS
        .replace(r#"["sac", "dynode-sac"]"#, r#"["sac"]"#)
        .replace("seeds: [0]", "seeds: [0, 1]");
    std::fs::write(&config, &two_seeds).unwrap();
    let (out, full) = (root.join("out"), root.join("full"));
    let train = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "train-agent",
            "--config",
            s(&config),
            "--out",
            s(out),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        dynode(&args)
    };
    train(&full, &[]).unwrap();
    train(&out, &["--stop-after", "250"]).unwrap();
    let (r0, r1) = (
        out.join("runs/mountaincar-continuous/sac/seed0"),
        out.join("runs/mountaincar-continuous/sac/seed1"),
    );
    let metrics = r0.join("metrics.csv");
    let good = std::fs::read_to_string(&metrics).unwrap();
    // Truncated metrics: an error naming the file; the run is not finished.
    let cut: String = good.lines().take(3).map(|l| format!("{l}\n")).collect();
    std::fs::write(&metrics, &cut).unwrap();
    let msg = format!("{:#}", train(&out, &[]).unwrap_err());
    assert!(
        msg.contains(&format!("{} does not match", metrics.display())),
        "{msg}"
    );
    assert!(!r0.join("summary.json").exists());
    // Another seed's checkpoint.
    std::fs::write(&metrics, &good).unwrap();
    let ck = r0.join("checkpoint.json");
    let good_ck = std::fs::read(&ck).unwrap();
    std::fs::copy(r1.join("checkpoint.json"), &ck).unwrap();
    let msg = format!("{:#}", train(&out, &[]).unwrap_err());
    assert!(
        msg.contains(&format!("{} belongs to another run", ck.display())),
        "{msg}"
    );
    std::fs::write(&ck, &good_ck).unwrap();
    train(&out, &[]).unwrap();
    for seed in ["seed0", "seed1"] {
        let run = format!("runs/mountaincar-continuous/sac/{seed}");
        assert_eq!(
            std::fs::read(out.join(&run).join("metrics.csv")).unwrap(),
            std::fs::read(full.join(&run).join("metrics.csv")).unwrap()
        );
        assert_eq!(results(&out.join(&run)), results(&full.join(&run)));
    }
    // A swapped summary: skipping and report refuse it.
    let summary = r0.join("summary.json");
    std::fs::copy(r1.join("summary.json"), &summary).unwrap();
    let want = format!("{} belongs to another run", summary.display());
    let msg = format!("{:#}", train(&out, &[]).unwrap_err());
    assert!(msg.contains(&want), "{msg}");
    let rep = root.join("rep");
    let msg = format!(
        "{:#}",
        dynode(&["report", s(&out), "--out", s(&rep)]).unwrap_err()
    );
    assert!(msg.contains(&want), "{msg}");
}
