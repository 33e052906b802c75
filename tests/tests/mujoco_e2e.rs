//! The MuJoCo tasks through the `dynode` CLI: a tiny Table-1-style run on cheetah-run (collect,
//! train a few iterations, evaluate, report). Like dynode-mujoco's own tests, it needs MuJoCo
//! (CI installs it and builds with `--features dynode-experiments/mujoco`, as `cargo xtask test`
//! does) and fails with the reason when it is missing, unless `DYNODE_SKIP_MUJOCO=1` asks to skip;
//! a build without the feature skips with a note (it cannot run them at all).

use dynode_experiments::results::read_summary;
use dynode_experiments::tasks;
use dynode_tests::{dynode, s, tmp};

/// Whether the MuJoCo tasks can run; panics with the reason when the feature is on but MuJoCo
/// is missing, unless `DYNODE_SKIP_MUJOCO=1`.
fn mujoco_available(test: &str) -> bool {
    if !tasks::mujoco_compiled() {
        eprintln!(
            "*** SKIPPED {test}: built without the `mujoco` feature of dynode-experiments \
             (`cargo xtask test` turns it on)"
        );
        return false;
    }
    match tasks::check_available("cheetah-run") {
        Ok(()) => true,
        Err(e) if std::env::var("DYNODE_SKIP_MUJOCO").as_deref() == Ok("1") => {
            eprintln!("*** SKIPPED {test}: DYNODE_SKIP_MUJOCO=1 and MuJoCo is unavailable: {e}");
            false
        }
        Err(e) => panic!(
            "{test} needs MuJoCo: {e}\n(set DYNODE_SKIP_MUJOCO=1 to skip the MuJoCo tests explicitly)"
        ),
    }
}

const CHEETAH: &str = r#"(
    name: "e2e-cheetah",
    tasks: ["cheetah-run"],
    models: [
        (kind: Nn, hidden: [16, 16], iterations: 6),
        (kind: DyNode(solver: Euler, window: 4, substeps: 1), hidden: [16, 16], iterations: 3),
    ],
    samples: [200],
    seeds: [0],
    data: (max_len: 100),
    eval: (sequences: 2, steps: 20, seed: 77),
    output: (checkpoint_every: 2, log_every: 1, recording: true),
)
"#;

#[test]
fn cheetah_run_table1_style_run_through_the_cli() {
    if !mujoco_available("cheetah_run_table1_style_run_through_the_cli") {
        return;
    }
    let root = tmp("cheetah");
    let root = root.path();
    let data = root.join("data.json");
    dynode(&[
        "collect",
        "--task",
        "cheetah-run",
        "--samples",
        "150",
        "--max-len",
        "100",
        "--out",
        s(&data),
    ])
    .unwrap();
    let trajs: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(&data).unwrap()).unwrap();
    assert_eq!(trajs.len(), 2);
    assert_eq!(trajs[0]["obs_dim"], 17);

    let config = root.join("cheetah.ron");
    std::fs::write(&config, CHEETAH).unwrap();
    let out = root.join("out");
    dynode(&[
        "reproduce",
        "table1",
        "--config",
        s(&config),
        "--out",
        s(&out),
        "--quiet",
    ])
    .unwrap();
    let run = out.join("runs/cheetah-run/dynode-euler/n200/seed0");
    let summary = read_summary(&run).unwrap();
    assert_eq!(summary.iterations, 3);
    assert!(summary.eval.mpe.is_finite() && summary.eval.mpe > 0.0);
    assert_eq!(summary.eval.per_dim.len(), 17);
    assert!(run.join("recording.rrd").exists());
    let table = std::fs::read_to_string(out.join("table1.md")).unwrap();
    let row = table
        .lines()
        .find(|l| l.starts_with("| 200 | Cheetah-Run |"))
        .unwrap_or_else(|| panic!("no Cheetah-Run row:\n{table}"));
    assert_eq!(row.matches("(n=1)").count(), 2, "{row}");
    assert!(!table.contains("n/a"), "{table}");
    // `evaluate` on the run's checkpoint reproduces its MPE.
    let rep = root.join("eval.json");
    dynode(&["evaluate", s(&run), "--out", s(&rep)]).unwrap();
    let rep: dynode_dynamics::EvalReport =
        serde_json::from_slice(&std::fs::read(&rep).unwrap()).unwrap();
    assert_eq!(rep.mpe, summary.eval.mpe);
}

#[test]
fn unavailable_mujoco_tasks_are_reported_not_failed() {
    if tasks::check_available("walker-walk").is_ok() {
        eprintln!("(MuJoCo is available here: the n/a path is covered by the report unit tests)");
        return;
    }
    let root = tmp("na");
    let root = root.path();
    let config = root.join("mixed.ron");
    std::fs::write(
        &config,
        CHEETAH.replace(
            r#"tasks: ["cheetah-run"]"#,
            r#"tasks: ["mountaincar-continuous", "walker-walk"]"#,
        ),
    )
    .unwrap();
    let out = root.join("out");
    dynode(&[
        "reproduce",
        "table1",
        "--config",
        s(&config),
        "--out",
        s(&out),
        "--quiet",
    ])
    .unwrap();
    let table = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(table.contains("| 200 | Walker-Walk | n/a |"), "{table}");
    assert!(table.contains("- walker-walk: task walker-walk"), "{table}");
    assert!(
        out.join("runs/mountaincar-continuous/nn/n200/seed0/summary.json")
            .exists()
    );
    let e = format!(
        "{:#}",
        dynode(&[
            "collect",
            "--task",
            "walker-walk",
            "--out",
            s(&root.join("w.json"))
        ])
        .unwrap_err()
    );
    assert!(
        e.contains("--features mujoco") || e.contains("pip install"),
        "{e}"
    );
}
