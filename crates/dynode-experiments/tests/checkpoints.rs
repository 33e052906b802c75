//! Checkpoint files (in-process runs): an agent checkpoint is `checkpoint.json` metadata plus
//! a safetensors file (weights, Adam moments) and an npz file (replay buffer) that numpy reads
//! back value for value; a model run's weights are in safetensors; a damaged, truncated or
//! missing array file is an error naming it (nothing is deleted, nothing panics); a checkpoint
//! in the JSON format of earlier versions still resumes, bit for bit; array files of older
//! checkpoints are removed after a save.

use std::path::{Path, PathBuf};
use std::process::Command;

use dynode_experiments::agent::AgentCheckpoint;
use dynode_experiments::arrayfile::{ArrayFormat, sha256_hex};
use dynode_experiments::run::RunCheckpoint;

mod common;
use common::{agent_config, scratch};
use dynode_experiments::rundir::{files, load_checkpoint, save_json};

fn dynode(args: &[&str]) -> anyhow::Result<()> {
    let mut all = vec!["dynode".to_string()];
    all.extend(args.iter().map(|s| s.to_string()));
    dynode_experiments::cli::main_with_output(all, &mut std::io::sink())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const RUN: &str = "runs/mountaincar-continuous/dynode-sac/seed0";

/// Writes `ck` as versions before array files did: one JSON value, without `files`.
fn save_legacy(path: &Path, ck: &impl serde::Serialize) {
    let mut v = serde_json::to_value(ck).unwrap();
    v.as_object_mut().unwrap().remove("files");
    save_json(path, &v, false).unwrap();
}

/// The checkpoint array files in `dir`, sorted.
fn array_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".safetensors") || n.ends_with(".npz"))
        .collect();
    v.sort();
    v
}

/// The summary's JSON without its wall-clock fields.
fn results(run: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("timing");
    v
}

/// A Python with numpy: the MuJoCo venv's, else `python3`; `None` (with a note) if neither.
fn python_with_numpy() -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/mujoco-venv/bin/python");
    for py in [venv, PathBuf::from("python3")] {
        let ok = Command::new(&py)
            .args(["-c", "import numpy"])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return Some(py);
        }
    }
    eprintln!("note: no Python with numpy found; the numpy interop check is skipped");
    None
}

/// Reads every array of `npz` and `safetensors` with numpy (safetensors by its documented
/// layout: 8-byte header length, JSON header, raw data) and prints `name dtype shape sha256`
/// of each array's bytes.
const READ_WITH_NUMPY: &str = r#"
import hashlib, json, struct, sys
import numpy as np
for name, arr in np.load(sys.argv[1]).items():
    print(name, arr.dtype.str, list(arr.shape), hashlib.sha256(arr.tobytes()).hexdigest())
raw = open(sys.argv[2], "rb").read()
n = struct.unpack("<Q", raw[:8])[0]
header = json.loads(raw[8:8 + n])
types = {"F32": "<f4", "F64": "<f8", "U64": "<u8", "BOOL": "|b1"}
for name, t in header.items():
    if name == "__metadata__":
        continue
    a, b = t["data_offsets"]
    arr = np.frombuffer(raw[8 + n + a:8 + n + b], dtype=types[t["dtype"]]).reshape(t["shape"])
    print(name, arr.dtype.str, list(arr.shape), hashlib.sha256(arr.tobytes()).hexdigest())
"#;

/// The same listing from our own reader.
fn listing_in_rust(npz: &Path, st: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for (path, format) in [(npz, ArrayFormat::Npz), (st, ArrayFormat::Safetensors)] {
        let arrays = format.decode(&std::fs::read(path).unwrap()).unwrap();
        for a in arrays {
            let (descr, bytes): (&str, Vec<u8>) = match &a.data {
                dynode_autodiff::ArrayData::F32(v) => {
                    ("<f4", v.iter().flat_map(|x| x.to_le_bytes()).collect())
                }
                dynode_autodiff::ArrayData::F64(v) => {
                    ("<f8", v.iter().flat_map(|x| x.to_le_bytes()).collect())
                }
                dynode_autodiff::ArrayData::U64(v) => {
                    ("<u8", v.iter().flat_map(|x| x.to_le_bytes()).collect())
                }
                dynode_autodiff::ArrayData::Bool(v) => {
                    ("|b1", v.iter().map(|&b| b as u8).collect())
                }
            };
            out.push(format!(
                "{} {descr} {:?} {}",
                a.name,
                a.shape,
                sha256_hex(&bytes)
            ));
        }
    }
    out.sort();
    out
}

#[test]
fn agent_checkpoints_are_array_files_that_numpy_reads_and_resume_exactly() {
    let root = scratch("agent");
    let root = root.path();
    let config = root.join("agent.ron");
    std::fs::write(&config, agent_config(500, &["dynode-sac"], false)).unwrap();
    let (full, cut, legacy) = (root.join("full"), root.join("cut"), root.join("legacy"));
    let train = |out: &Path, extra: &[&str]| {
        let args = [
            "train-agent",
            "--config",
            s(&config),
            "--out",
            s(out),
            "--quiet",
        ];
        dynode(&[&args[..], extra].concat())
    };
    train(&full, &[]).unwrap();
    for out in [&cut, &legacy] {
        train(out, &["--stop-after", "300"]).unwrap();
    }
    let run = cut.join(RUN);
    let names = array_files(&run);
    assert_eq!(names.len(), 2, "{names:?}");
    let (npz, st) = (run.join(&names[1]), run.join(&names[0]));
    assert!(names[0].starts_with("checkpoint.") && names[1].starts_with("replay."));
    // The metadata records each file's size and checksum, and is small.
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join(files::CHECKPOINT)).unwrap()).unwrap();
    let recorded = meta["files"].as_array().unwrap();
    assert_eq!(recorded.len(), 2);
    for f in recorded {
        let bytes = std::fs::read(run.join(f["file"].as_str().unwrap())).unwrap();
        assert_eq!(f["bytes"].as_u64().unwrap(), bytes.len() as u64);
        assert_eq!(f["sha256"].as_str().unwrap(), sha256_hex(&bytes));
    }
    assert!(
        std::fs::metadata(run.join(files::CHECKPOINT))
            .unwrap()
            .len()
            < 100_000
    );
    // Standard headers.
    let raw = std::fs::read(&st).unwrap();
    let n = u64::from_le_bytes(raw[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&raw[8..8 + n]).unwrap();
    assert_eq!(header["sac.params.actor.0.weight"]["dtype"], "F32");
    assert_eq!(header["model.params.net.0.weight"]["dtype"], "F32");
    assert_eq!(std::fs::read(&npz).unwrap()[..4], *b"PK\x03\x04");
    let rust = listing_in_rust(&npz, &st);
    assert!(
        rust.iter()
            .any(|l| l.starts_with("replay.obs <f8 [300, 2] ")),
        "{rust:?}"
    );
    assert!(
        rust.iter()
            .any(|l| l.starts_with("replay.terminated |b1 [300] ")),
        "{rust:?}"
    );
    if let Some(py) = python_with_numpy() {
        let o = Command::new(py)
            .args(["-c", READ_WITH_NUMPY, s(&npz), s(&st)])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut numpy: Vec<String> = String::from_utf8(o.stdout)
            .unwrap()
            .lines()
            .map(|l| l.replace(", ", ","))
            .collect();
        numpy.sort();
        let rust: Vec<String> = rust.iter().map(|l| l.replace(", ", ",")).collect();
        assert_eq!(numpy, rust, "numpy reads other values than ours");
    }

    // Damaged array files: an error naming the file, nothing deleted or rewritten.
    let good = std::fs::read(&npz).unwrap();
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 1;
    let resume = |out: &Path| train(out, &[]);
    for (case, bytes, want) in [
        ("flipped", Some(flipped), "SHA-256 differs"),
        (
            "truncated",
            Some(good[..good.len() - 7].to_vec()),
            "bytes, the checkpoint records",
        ),
        ("deleted", None, "is missing, but"),
    ] {
        match &bytes {
            Some(b) => std::fs::write(&npz, b).unwrap(),
            None => std::fs::remove_file(&npz).unwrap(),
        }
        let msg = format!("{:#}", resume(&cut).unwrap_err());
        assert!(msg.contains(&npz.display().to_string()), "{case}: {msg}");
        assert!(msg.contains(want), "{case}: {msg}");
        assert!(
            msg.contains("to restart this run from scratch"),
            "{case}: {msg}"
        );
        assert_eq!(
            array_files(&run).len(),
            1 + usize::from(bytes.is_some()),
            "{case}"
        );
        assert!(!run.join("summary.json").exists(), "{case}");
    }
    std::fs::write(&npz, &good).unwrap();

    // The same checkpoint in the JSON format of earlier versions (every value inline, no
    // array files) resumes too.
    let legacy_run = legacy.join(RUN);
    let path = legacy_run.join(files::CHECKPOINT);
    let old: AgentCheckpoint = load_checkpoint(&path, "", |_| Ok(())).unwrap();
    save_legacy(&path, &old);
    for f in array_files(&legacy_run) {
        std::fs::remove_file(legacy_run.join(f)).unwrap();
    }
    assert!(std::fs::metadata(&path).unwrap().len() > 100_000);

    for out in [&cut, &legacy] {
        resume(out).unwrap();
        let (a, b) = (full.join(RUN), out.join(RUN));
        assert_eq!(
            std::fs::read(a.join("metrics.csv")).unwrap(),
            std::fs::read(b.join("metrics.csv")).unwrap()
        );
        assert_eq!(results(&a), results(&b));
        // Only the final checkpoint's array files are left, the same as the full run's.
        assert_eq!(array_files(&a), array_files(&b));
        assert_eq!(array_files(&b).len(), 2);
    }
}

#[test]
fn model_checkpoints_keep_their_weights_in_safetensors_and_old_ones_still_resume() {
    let root = scratch("model");
    let root = root.path();
    let (full, cut, legacy) = (root.join("full"), root.join("cut"), root.join("legacy"));
    let args = |out: &Path| {
        vec![
            "train-model".to_string(),
            "--task".into(),
            "mountaincar-continuous".into(),
            "--model".into(),
            "dynode-euler".into(),
            "--samples".into(),
            "300".into(),
            "--iterations".into(),
            "40".into(),
            "--out".into(),
            s(out).into(),
        ]
    };
    let run = |out: &Path, extra: &[&str]| {
        let mut a = args(out);
        a.extend(extra.iter().map(|s| s.to_string()));
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        dynode(&a)
    };
    run(&full, &[]).unwrap();
    run(&cut, &["--stop-after", "20"]).unwrap();
    run(&legacy, &["--stop-after", "20"]).unwrap();
    let names = array_files(&cut);
    assert_eq!(names.len(), 1, "{names:?}");
    let st = cut.join(&names[0]);
    let arrays = ArrayFormat::Safetensors
        .decode(&std::fs::read(&st).unwrap())
        .unwrap();
    assert!(arrays.iter().any(|a| a.name == "model.params.net.0.weight"));
    assert!(arrays.iter().any(|a| a.name == "model.adam.v.0"));

    // A damaged safetensors file: an error naming it.
    let good = std::fs::read(&st).unwrap();
    let mut bad = good.clone();
    let last = bad.len() - 1;
    bad[last] ^= 0x80;
    std::fs::write(&st, &bad).unwrap();
    let msg = format!("{:#}", run(&cut, &[]).unwrap_err());
    assert!(
        msg.contains(&format!("{} is corrupt", st.display())) && msg.contains("SHA-256"),
        "{msg}"
    );
    let msg = format!("{:#}", dynode(&["evaluate", s(&cut)]).unwrap_err());
    assert!(
        msg.contains(&format!("{} is corrupt", st.display())),
        "{msg}"
    );
    assert!(!msg.contains("restart"), "{msg}");
    std::fs::write(&st, &good).unwrap();

    // The checkpoint in the JSON format of earlier versions.
    let path = legacy.join(files::CHECKPOINT);
    let old: RunCheckpoint = load_checkpoint(&path, "", |_| Ok(())).unwrap();
    save_legacy(&path, &old);
    for f in array_files(&legacy) {
        std::fs::remove_file(legacy.join(f)).unwrap();
    }
    for out in [&cut, &legacy] {
        run(out, &[]).unwrap();
        assert_eq!(
            std::fs::read(full.join("metrics.csv")).unwrap(),
            std::fs::read(out.join("metrics.csv")).unwrap()
        );
        assert_eq!(results(&full), results(out));
        assert_eq!(array_files(&full), array_files(out));
    }
}

/// `path`'s JSON with `edit` applied.
fn edit_json(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(path, serde_json::to_vec(&v).unwrap()).unwrap();
}

/// A hand-edited model-run checkpoint.json (normaliser vectors of the wrong length, a std of 0
/// or below, a NaN std, an absurd mean, an iteration beyond the config's) is refused as
/// corrupt by a resumed run, `evaluate` and `export`, naming the file and what is wrong: no
/// panic, nothing deleted, no summary claiming work never done. A summary.json whose labels
/// were edited (keeping the spec hash) is refused by the skip and by `report`.
#[test]
fn hand_edited_model_checkpoints_and_summaries_are_corrupt() {
    let root = scratch("edited-model");
    let root = root.path();
    let run = root.join("run");
    let train = |extra: &[&str]| {
        let args = [
            "train-model",
            "--task",
            "mountaincar-continuous",
            "--model",
            "nn",
            "--samples",
            "300",
            "--iterations",
            "20",
            "--out",
            s(&run),
        ];
        dynode(&[&args[..], extra].concat())
    };
    train(&["--stop-after", "10"]).unwrap();
    let ck = run.join(files::CHECKPOINT);
    let good = std::fs::read(&ck).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: [(Edit, &str); 8] = [
        (
            |v| v["model"]["normalizer"]["obs_std"] = serde_json::json!([1.0]),
            "normalizer.obs_std has 1 values, but the model's obs_dim is 2",
        ),
        (
            |v| v["model"]["normalizer"]["act_std"] = serde_json::json!([1.0, 1.0]),
            "normalizer.act_std has 2 values, but the model's act_dim is 1",
        ),
        (
            |v| v["model"]["normalizer"]["delta_mean"] = serde_json::json!([]),
            "normalizer.delta_mean has 0 values, but the model's obs_dim is 2",
        ),
        (
            |v| v["model"]["normalizer"]["obs_std"][0] = serde_json::json!(0.0),
            "normalizer.obs_std[0] is 0.0: a std must be finite",
        ),
        (
            |v| v["model"]["normalizer"]["delta_std"][1] = serde_json::json!(-2.0),
            "normalizer.delta_std[1] is -2.0: a std must be finite",
        ),
        // JSON has no NaN: `null`, as serde_json writes one, fails to parse.
        (
            |v| v["model"]["normalizer"]["act_std"][0] = serde_json::Value::Null,
            "is corrupt or not a dynode model-run checkpoint",
        ),
        (
            |v| v["model"]["normalizer"]["obs_mean"][1] = serde_json::json!(1e308),
            "normalizer.obs_mean[1] is 1e308: a mean must be finite",
        ),
        (
            |v| v["model"]["iteration"] = serde_json::json!(1_000_000_000u64),
            "its iteration is 1000000000, beyond the run's 20 iterations (model.iterations)",
        ),
    ];
    for (edit, want) in cases {
        std::fs::write(&ck, &good).unwrap();
        edit_json(&ck, edit);
        let edited = std::fs::read(&ck).unwrap();
        let msg = format!("{:#}", train(&[]).unwrap_err());
        let prefix = if want.starts_with("is corrupt") {
            format!("{} {want}", ck.display())
        } else {
            format!("{} is corrupt: {want}", ck.display())
        };
        assert!(msg.contains(&prefix), "{want}: {msg}");
        assert!(
            msg.contains("(delete it to restart this run from scratch)"),
            "{want}: {msg}"
        );
        assert_eq!(std::fs::read(&ck).unwrap(), edited, "{want}: rewritten");
        assert!(!run.join(files::SUMMARY).exists(), "{want}");
    }
    std::fs::write(&ck, &good).unwrap();
    train(&[]).unwrap();
    let summary = std::fs::read(run.join(files::SUMMARY)).unwrap();

    // The finished run's checkpoint edited: `evaluate` and `export` refuse it (without the
    // remedy: deleting it would not bring the model back), and write nothing.
    let good = std::fs::read(&ck).unwrap();
    edit_json(&ck, |v| {
        v["model"]["normalizer"]["obs_std"] = serde_json::json!([1.0])
    });
    let exported = root.join("exported");
    for cmd in [
        vec!["evaluate", s(&run)],
        vec!["export", "--model", s(&run), "--out", s(&exported)],
    ] {
        let msg = format!("{:#}", dynode(&cmd).unwrap_err());
        let want = format!(
            "{} is corrupt: normalizer.obs_std has 1 values, but the model's obs_dim is 2",
            ck.display()
        );
        assert!(msg.contains(&want), "{cmd:?}: {msg}");
        assert!(!msg.contains("restart"), "{cmd:?}: {msg}");
    }
    assert!(!exported.exists());
    std::fs::write(&ck, &good).unwrap();
    dynode(&["evaluate", s(&run)]).unwrap();

    // summary.json with another run's labels but this run's spec hash: edited, so corrupt,
    // for the re-run's skip and for `report` (which used to print the edited row).
    let summary_path = run.join(files::SUMMARY);
    let report = root.join("report");
    for (field, value, want) in [
        (
            "seed",
            serde_json::json!(7),
            "its seed is 7, config.ron's seed is 0",
        ),
        (
            "model",
            serde_json::json!("dynode-rk4"),
            "its model is \"dynode-rk4\", config.ron's model is \"nn\"",
        ),
        (
            "samples",
            serde_json::json!(1000),
            "its samples is 1000, config.ron's samples is 300",
        ),
        (
            "task",
            serde_json::json!("pendulum"),
            "its task is \"pendulum\", config.ron's task is \"mountaincar-continuous\"",
        ),
        // Its own numbers too, where config.ron fixes them.
        (
            "iterations",
            serde_json::json!(5),
            "its iterations is 5, config.ron's model.iterations is 20",
        ),
    ] {
        std::fs::write(&summary_path, &summary).unwrap();
        edit_json(&summary_path, |v| v[field] = value);
        let want = format!(
            "{} is corrupt: it has this run's spec hash, but {want} (delete it and run the run \
             again",
            summary_path.display()
        );
        let msg = format!("{:#}", train(&[]).unwrap_err());
        assert!(msg.contains(&want), "{field}: {msg}");
        let msg = format!(
            "{:#}",
            dynode(&["report", s(&run), "--out", s(&report)]).unwrap_err()
        );
        assert!(msg.contains(&want), "{field}: report: {msg}");
    }
    std::fs::write(&summary_path, &summary).unwrap();
    train(&[]).unwrap();
    dynode(&["report", s(&run), "--out", s(&report)]).unwrap();
}

/// A hand-edited agent checkpoint.json (the model's normaliser of the wrong length or with a
/// std of 0, a step beyond the config's total, an evaluation without returns) is refused as
/// corrupt, naming the file: the sweep's other run finishes (this used to panic a worker
/// thread and take the whole sweep down, or finalise a run that never took its steps). An
/// agent summary with an evaluation without returns is corrupt for `report`.
#[test]
fn hand_edited_agent_checkpoints_are_corrupt_and_the_other_runs_go_on() {
    let root = scratch("edited-agent");
    let root = root.path();
    let config = root.join("agent.ron");
    std::fs::write(&config, agent_config(400, &["sac", "dynode-sac"], false)).unwrap();
    let out = root.join("out");
    let train = |extra: &[&str]| {
        let args = [
            "train-agent",
            "--config",
            s(&config),
            "--out",
            s(&out),
            "--quiet",
        ];
        dynode(&[&args[..], extra].concat())
    };
    train(&["--stop-after", "300"]).unwrap();
    let run = out.join(RUN);
    let ck = run.join(files::CHECKPOINT);
    let good = std::fs::read(&ck).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: [(Edit, &str); 4] = [
        (
            |v| v["trainer"]["model"]["normalizer"]["obs_std"] = serde_json::json!([1.0]),
            "model: normalizer.obs_std has 1 values, but the model's obs_dim is 2",
        ),
        (
            |v| v["trainer"]["model"]["normalizer"]["delta_std"][0] = serde_json::json!(0.0),
            "model: normalizer.delta_std[0] is 0.0: a std must be finite",
        ),
        (
            |v| v["trainer"]["step"] = serde_json::json!(1_000_000_000u64),
            "its step is 1000000000, beyond the run's 400 env steps (rl.total_steps)",
        ),
        (
            |v| v["trainer"]["evals"][0]["returns"] = serde_json::json!([]),
            "evals[0] (env step 200) has 0 returns, but the run's eval.episodes is 1",
        ),
    ];
    let other = out.join("runs/mountaincar-continuous/sac/seed0");
    for (i, (edit, want)) in cases.into_iter().enumerate() {
        std::fs::write(&ck, &good).unwrap();
        edit_json(&ck, edit);
        let msg = format!("{:#}", train(&[]).unwrap_err());
        let want = format!("{} is corrupt: {want}", ck.display());
        assert!(msg.contains("1 of 2 runs failed"), "{msg}");
        assert!(msg.contains(&want), "{msg}");
        assert!(
            msg.ends_with("(delete it to restart this run from scratch)"),
            "{msg}"
        );
        assert!(!run.join(files::SUMMARY).exists(), "{want}");
        // The other run finished on the first attempt, and is skipped after.
        assert!(other.join(files::SUMMARY).exists(), "case {i}: {msg}");
    }
    std::fs::write(&ck, &good).unwrap();
    train(&[]).unwrap();

    // An evaluation without returns in summary.json: `report` refuses it (it printed -0).
    let summary_path = run.join(files::SUMMARY);
    edit_json(&summary_path, |v| {
        v["evals"][0]["returns"] = serde_json::json!([])
    });
    let report = root.join("report");
    let msg = format!(
        "{:#}",
        dynode(&["report", s(&out), "--out", s(&report)]).unwrap_err()
    );
    let want = format!(
        "{} is corrupt: evals[0] (env step 200) has no returns",
        summary_path.display()
    );
    assert!(msg.contains(&want), "{msg}");
    let msg = format!("{:#}", train(&[]).unwrap_err());
    assert!(msg.contains(&want), "{msg}");

    // Its step count edited (this run's spec hash kept): config.ron fixes it, so corrupt.
    edit_json(&summary_path, |v| {
        v["evals"][0]["returns"] = serde_json::json!([1.0]);
        v["steps"] = serde_json::json!(100);
    });
    let msg = format!("{:#}", train(&[]).unwrap_err());
    assert!(
        msg.contains("its steps is 100, config.ron's rl.total_steps is"),
        "{msg}"
    );
}
