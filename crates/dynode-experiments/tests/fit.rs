//! `dynode fit` end to end on the shipped pendulum log (docs/data/pendulum.csv: irregular
//! steps, noise, dropouts): fit -> the run directory of every run (summary, recording,
//! resume-or-skip) -> `predict` -> `export` -> [`ExportedModel::load`] predicting exactly what
//! `predict` wrote; bad input is refused before anything is written, and changed data never
//! resume an old run.

use std::path::{Path, PathBuf};

use dynode_dynamics::export::ExportedModel;
use dynode_experiments::logdata::{LogSource, States};
use dynode_experiments::results::RunSummary;

mod common;
use common::scratch;

fn dynode(args: &[&str]) -> anyhow::Result<String> {
    let mut all = vec!["dynode".to_string()];
    all.extend(args.iter().map(|s| s.to_string()));
    let mut out = Vec::new();
    dynode_experiments::cli::main_with_output(all, &mut out)?;
    Ok(String::from_utf8(out).unwrap())
}

fn pendulum() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/data/pendulum.csv")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `dynode fit` on `data` into `out` with small settings (seconds, not minutes).
fn fit_args<'a>(data: &'a str, out: &'a str, model: &'a str) -> Vec<&'a str> {
    vec![
        "fit",
        "--data",
        data,
        "--state",
        "theta,omega",
        "--action",
        "torque",
        "--time",
        "t",
        "--episode",
        "episode",
        "--model",
        model,
        "--hidden",
        "32,32",
        "--iterations",
        "300",
        "--eval-steps",
        "20",
        "--out",
        out,
    ]
}

#[test]
fn fit_predict_export_and_load_agree() {
    let dir = scratch("fit-e2e");
    let dir = dir.path();
    let data = pendulum();
    let run = dir.join("rk4");
    let line = dynode(&fit_args(s(&data), s(&run), "dynode-rk4")).unwrap();
    assert!(line.contains("at irregular steps"), "{line}");
    let summary: RunSummary =
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary.task, "pendulum");
    assert!(summary.eval.mpe.is_finite() && summary.eval.mpe < summary.no_change_mpe);
    assert_eq!(summary.eval.mpe_up_to.len(), 20);
    assert!(run.join("recording.rrd").is_file());
    // Again: skipped, the same summary.
    dynode(&fit_args(s(&data), s(&run), "dynode-rk4")).unwrap();
    let again: RunSummary =
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(again, summary);
    // Re-evaluated asking for more sequences than the held-out episodes hold: the line says
    // how many were evaluated, not how many were asked for.
    // Its report goes to a file in directories that do not exist yet: they are created.
    let eval_json = dir.join("new/eval.json");
    let line = dynode(&[
        "evaluate",
        s(&run),
        "--sequences",
        "100000",
        "--out",
        s(&eval_json),
    ])
    .unwrap();
    assert!(line.contains("of the 100000 asked for)"), "{line}");
    assert!(eval_json.is_file());
    // A directory is no file for the report: refused before evaluating (no line printed).
    let e = dynode(&["evaluate", s(&run), "--out", s(dir)]).unwrap_err();
    assert!(
        e.to_string().contains("refusing to replace a directory"),
        "{e:#}"
    );
    // The report of the built-in tasks, on this run.
    let report = dir.join("report");
    dynode(&["report", s(&run), "--out", s(&report)]).unwrap();
    let table = std::fs::read_to_string(report.join("table1.md")).unwrap();
    assert!(table.contains("pendulum"), "{table}");
    // A user's own system is not laid out against the paper's Table 1.
    assert!(table.starts_with("# Model accuracy (MPE)\n"), "{table}");
    assert!(
        !table.contains("(paper)") && !table.contains("CartPole"),
        "{table}"
    );
    assert!(report.join("fig4.png").is_file());

    // Predictions for every row of the log, from each episode's first state.
    let csv = dir.join("pred.csv");
    let predict = |out: &Path| {
        dynode(&[
            "predict",
            "--model",
            s(&run),
            "--data",
            s(&data),
            "--out",
            s(out),
        ])
    };
    predict(&csv).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "file,row,episode,t,theta,omega");
    assert_eq!(lines.len(), 1 + 1500, "a prediction per input row");
    assert!(
        predict(&csv).unwrap_err().to_string().contains("exists"),
        "never replaces a file"
    );
    let npy = dir.join("predictions/of/pendulum.npy");
    predict(&npy).unwrap();
    // Not into a data directory: `fit --data DIR` would read the prediction as data.
    let logs = dir.join("logs");
    std::fs::create_dir(&logs).unwrap();
    std::fs::copy(&data, logs.join("pendulum.csv")).unwrap();
    let predict_from_logs = |out: &Path| {
        dynode(&[
            "predict",
            "--model",
            s(&run),
            "--data",
            s(&logs),
            "--out",
            s(out),
        ])
    };
    let into_logs = logs.join("pred.csv");
    let e = predict_from_logs(&into_logs).unwrap_err();
    assert!(e.to_string().contains("is in the data directory"), "{e:#}");
    assert!(!into_logs.exists());
    // Its subdirectories are not read by `fit`: allowed.
    let below = logs.join("predictions/pred.csv");
    predict_from_logs(&below).unwrap();
    assert!(below.is_file());

    // Export, then load it as a downstream crate would and predict the first episode.
    let exported = dir.join("exported");
    dynode(&["export", "--model", s(&run), "--out", s(&exported)]).unwrap();
    let model = ExportedModel::load(&exported).unwrap();
    // An export is a directory: a file at --out is named, not an OS error.
    let e = dynode(&["export", "--model", s(&run), "--out", s(&eval_json)]).unwrap_err();
    assert!(
        e.to_string().contains("exists and is not a directory"),
        "{e:#}"
    );
    assert_eq!(model.description.state, ["theta", "omega"]);
    assert_eq!(model.description.time.as_deref(), Some("t"));
    let source = LogSource {
        path: data.clone(),
        state: vec!["theta".into(), "omega".into()],
        action: vec!["torque".into()],
        time: Some("t".into()),
        episode: Some("episode".into()),
        dt: None,
        max_gap: None,
        held_out: 0.2,
    };
    let first = &source.load(States::Initial).unwrap().episodes[0];
    let pred = model
        .rollout_timed(&first.states[..2], &first.actions, &first.dts().unwrap(), 1)
        .unwrap();
    for k in [0, first.len() - 1] {
        let fields: Vec<f64> = lines[2 + k]
            .split(',')
            .skip(4)
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(
            fields,
            pred[k * 2..k * 2 + 2],
            "row {k}: predict and the export agree"
        );
    }
    // Exporting again is idempotent; another model's export in the same place is refused.
    dynode(&["export", "--model", s(&run), "--out", s(&exported)]).unwrap();
    let nn = dir.join("nn");
    dynode(&fit_args(s(&data), s(&nn), "nn")).unwrap();
    let e = dynode(&["export", "--model", s(&nn), "--out", s(&exported)]).unwrap_err();
    assert!(e.to_string().contains("holds another export"), "{e}");
    let nn_spec = std::fs::read_to_string(nn.join("config.ron")).unwrap();
    assert!(
        nn_spec.contains("time_input: true"),
        "the NN gets dt on timed data"
    );
}

#[test]
fn bad_input_is_refused_before_anything_is_written() {
    let dir = scratch("fit-bad");
    let dir = dir.path();
    let out = dir.join("run");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "t,x,v,u\n0,0,0,0\n0.1,0.5,x1,0\n").unwrap();
    let mut args = fit_args(s(&bad), s(&out), "nn");
    args[4] = "x,v";
    args[6] = "u";
    args.drain(9..11); // no episode column
    let refused = |args: &[&str]| dynode(args).unwrap_err().to_string();
    let e = refused(&args);
    assert!(
        e.contains("bad.csv: line 3, column `v`: `x1` is not a number"),
        "{e}"
    );
    let e = refused(&fit_args(s(&bad), s(&out), "nn"));
    assert!(
        e.contains("no column `theta` (the state column asked for)"),
        "{e}"
    );
    assert!(!out.exists(), "nothing written for bad input");
    // A model directory that is not a run's is named as such (not as a missing file).
    let p = dir.join("p.csv");
    let e = refused(&[
        "predict",
        "--model",
        s(dir),
        "--data",
        s(&bad),
        "--out",
        s(&p),
    ]);
    assert!(e.contains("not a run directory (no config.ron)"), "{e}");
    // A run config says the run: a flag beside it that it would ignore is refused.
    let e = refused(&[
        "train-model",
        "--config",
        s(&bad),
        "--seed",
        "3",
        "--out",
        s(&out),
    ]);
    assert!(
        e.contains("'--config <CONFIG>' cannot be used with '--seed"),
        "{e}"
    );
    // A preset named beside a model config file would be ignored: refused.
    let mut args = fit_args(s(&bad), s(&out), "dynode-euler");
    args.extend(["--model-config", "m.ron"]);
    let e = refused(&args);
    assert!(
        e.contains("'--model <MODEL>' cannot be used with '--model-config"),
        "{e}"
    );
    // A second --hidden would add layers to the first: refused.
    let mut args = fit_args(s(&bad), s(&out), "nn");
    args.extend(["--hidden", "4"]);
    let e = refused(&args);
    assert!(
        e.contains("'--hidden <HIDDEN>' cannot be used multiple times"),
        "{e}"
    );
    // A negative fraction reaches the range check (not clap's "unexpected argument '-0'").
    let mut args = fit_args(s(&bad), s(&out), "nn");
    args.extend(["--held-out", "-0.5"]);
    let e = refused(&args);
    assert!(e.contains("-0.5: must be in (0, 1)"), "{e}");
    // A report of nothing (no run directory under the path) is an error, not an empty table.
    let empty = dir.join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = refused(&["report", s(&empty), "--out", s(&dir.join("rep"))]);
    assert!(
        e.contains("no run directory (one holding config.ron)"),
        "{e}"
    );
    assert!(!dir.join("rep").exists());
    assert!(!out.exists(), "nothing written for bad input");

    // Data that change under a run are never mixed into it.
    let data = dir.join("log.csv");
    std::fs::copy(pendulum(), &data).unwrap();
    let mut args = fit_args(s(&data), s(&out), "dynode-euler");
    args.extend(["--stop-after", "20"]);
    dynode(&args).unwrap();
    // The run's config.ron given to fit is named for what it is, with the command that runs it.
    let spec = out.join("config.ron");
    let e = format!(
        "{:#}",
        dynode(&["fit", "--config", s(&spec), "--out", s(&dir.join("x"))]).unwrap_err()
    );
    assert!(
        e.contains("a run's config.ron (one run of a fit), not a fit config")
            && e.contains("dynode train-model --config"),
        "{e}"
    );
    let mut text = std::fs::read_to_string(&data).unwrap();
    text.push_str("10,0,0,0,0\n10,0.05,0,0,0\n");
    std::fs::write(&data, text).unwrap();
    let e = format!(
        "{:#}",
        dynode(&fit_args(s(&data), s(&out), "dynode-euler")).unwrap_err()
    );
    assert!(e.contains("the data changed since the run in"), "{e}");
    // The run's own spec (its config.ron) reads the files again and sees they changed.
    let e = format!("{:#}", dynode(&["evaluate", s(&out)]).unwrap_err());
    assert!(
        e.contains("the data changed since this run was set up"),
        "{e}"
    );
}

#[test]
fn run_directories_and_data_directories_are_kept_apart() {
    let dir = scratch("fit-apart");
    let dir = dir.path();
    let data = dir.join("logs");
    std::fs::create_dir(&data).unwrap();
    std::fs::copy(pendulum(), data.join("pendulum.csv")).unwrap();
    let before = std::fs::read_dir(&data).unwrap().count();
    let refused = |args: &[&str]| format!("{:#}", dynode(args).unwrap_err());
    // --out the data directory, or inside it (through `..` too): the next fit of the directory
    // would read the run's metrics.csv as data.
    for out in [data.clone(), data.join("run"), dir.join("x/../logs/run")] {
        let e = refused(&fit_args(s(&data), s(&out), "nn"));
        assert!(
            e.contains(&format!(
                "--out {}: is the data directory {} or inside it",
                out.display(),
                data.display()
            )),
            "{e}"
        );
    }
    assert_eq!(std::fs::read_dir(&data).unwrap().count(), before);
    // The data inside --out.
    let e = refused(&fit_args(s(&data.join("pendulum.csv")), s(&data), "nn"));
    assert!(e.contains("holds the data"), "{e}");
    let e = refused(&fit_args(s(&data), s(dir), "nn"));
    assert!(
        e.contains(&format!("--out {}: holds the data", dir.display())),
        "{e}"
    );
    // A fit beside its data is fine; its report may not go into the data directory.
    let run = dir.join("run");
    let mut args = fit_args(s(&data), s(&run), "nn");
    args[16] = "100"; // --iterations
    dynode(&args).unwrap();
    let e = refused(&["report", s(&run), "--out", s(&data)]);
    assert!(
        e.contains(&format!(
            "--out {}: is the data directory {} of the run",
            data.display(),
            data.display()
        )),
        "{e}"
    );
    assert_eq!(std::fs::read_dir(&data).unwrap().count(), before);
    // So the same fit again is skipped, reading the data as before.
    dynode(&args).unwrap();
}
