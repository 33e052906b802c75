//! The real `dynode` binary with a closed or full stdout: no panic, a quiet exit on a closed
//! pipe (code 0, files still written), one clear error on other write errors (code 1), and
//! clap's usage errors printed once with clap's exit code 2.

use std::process::{Command, Output, Stdio};

mod common;
use common::{DYNODE, scratch};

/// Runs `dynode args` with stdout a pipe whose reading end is already closed: every write to
/// it fails with EPIPE (`dynode ... | head -0`, deterministically).
fn with_closed_stdout(args: &[&str]) -> Output {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    Command::new(DYNODE)
        .args(args)
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

/// Runs `dynode args` with stdout `/dev/full` (every write fails with ENOSPC).
fn with_full_stdout(args: &[&str]) -> Output {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    Command::new(DYNODE)
        .args(args)
        .stdout(full)
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

/// The process's stderr without MuJoCo's own warnings (with the `mujoco` feature, `tasks`
/// loads cheetah-run, whose XML has a deprecated attribute; dynode-mujoco prints MuJoCo's
/// warnings on stderr, once each).
fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| !l.starts_with("MuJoCo warning: "))
        .map(|l| format!("{l}\n"))
        .collect()
}

#[test]
fn a_closed_stdout_is_a_quiet_exit() {
    for args in [&["tasks"][..], &["--help"], &["reproduce", "--help"]] {
        let o = with_closed_stdout(args);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
        assert_eq!(stderr(&o), "", "{args:?}");
    }
}

#[test]
fn a_full_stdout_is_one_clear_error() {
    let o = with_full_stdout(&["tasks"]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        stderr(&o),
        "error: writing to stdout: No space left on device (os error 28)\n"
    );
}

#[test]
fn reproduce_with_a_closed_stdout_still_writes_its_files() {
    let root = scratch("stdout-reproduce");
    let root = root.path();
    let config = root.join("tiny.ron");
    std::fs::write(
        &config,
        r#"(
            name: "tiny",
            tasks: ["mountaincar-continuous"],
            models: [(kind: Nn, hidden: [8], iterations: 3)],
            samples: [50],
            seeds: [0],
            data: (max_len: 50),
            eval: (sequences: 1, steps: 5, seed: 77),
            output: (checkpoint_every: 0, log_every: 1, recording: false),
        )"#,
    )
    .unwrap();
    for (name, run) in [
        ("closed", with_closed_stdout as fn(&[&str]) -> Output),
        ("full", with_full_stdout),
    ] {
        let out = root.join(name);
        let o = run(&[
            "reproduce",
            "table1",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        let err = stderr(&o);
        assert!(!err.contains("panicked"), "{err}");
        for f in ["timing.txt", "table1.md", "runs.csv", "config.ron"] {
            assert!(out.join(f).exists(), "{name}: {f} missing; stderr: {err}");
        }
        if name == "closed" {
            assert_eq!(o.status.code(), Some(0), "{err}");
        } else {
            assert_eq!(o.status.code(), Some(1), "{err}");
            assert!(
                err.ends_with("error: writing to stdout: No space left on device (os error 28)\n"),
                "{err}"
            );
        }
    }
}

#[test]
fn usage_errors_are_clap_s_own_with_exit_code_2() {
    let o = Command::new(DYNODE)
        .args(["train-model", "--smaples", "3"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.starts_with("error: unexpected argument '--smaples'"),
        "{err}"
    );
    assert_eq!(err.matches("error:").count(), 1, "{err}");
    // `--jobs 0` is refused (it used to run with one worker), for sweep and reproduce alike.
    for cmd in [&["sweep", "x.ron"][..], &["reproduce", "table1"]] {
        let o = Command::new(DYNODE)
            .args(cmd)
            .args(["--out", "/nonexistent/out", "--jobs", "0"])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{cmd:?}");
        let err = stderr(&o);
        assert!(
            err.starts_with("error: invalid value '0' for '--jobs <JOBS>': must be at least 1"),
            "{cmd:?}: {err}"
        );
    }
    // Other errors: one `error:` prefix, the OS error once.
    let o = Command::new(DYNODE)
        .args(["sweep", "/nonexistent/x.ron", "--out", "/nonexistent/out"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        stderr(&o),
        "error: /nonexistent/x.ron: cannot read config: No such file or directory (os error 2)\n"
    );
}

/// A sweep's failed runs: each error is printed once (it used to appear in the live progress
/// line, again in a list, and a third time inside the final summary line), with or without
/// the progress output.
#[test]
fn a_failed_run_is_reported_once() {
    let root = scratch("sweep-failure");
    let root = root.path();
    let config = root.join("c.ron");
    std::fs::write(
        &config,
        r#"(
    name: "once",
    tasks: ["mountaincar-continuous"],
    models: [(kind: Nn, hidden: [8], iterations: 3)],
    samples: [50, 60],
    seeds: [0],
    data: (max_len: 50),
    eval: (sequences: 1, steps: 5, seed: 1),
    output: (checkpoint_every: 0, log_every: 1, recording: false),
)"#,
    )
    .unwrap();
    let out = root.join("out");
    // Another file where the first run's config.ron belongs: that run fails, the other finishes.
    let taken = out.join("runs/mountaincar-continuous/nn/n50/seed0");
    std::fs::create_dir_all(&taken).unwrap();
    std::fs::write(taken.join("config.ron"), "not a run").unwrap();
    for quiet in [true, false] {
        let mut cmd = Command::new(DYNODE);
        cmd.arg("sweep").arg(&config).arg("--out").arg(&out);
        if quiet {
            cmd.arg("--quiet");
        }
        let o = cmd.output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert_eq!(
            err.matches("holds a different run").count(),
            1,
            "quiet {quiet}: {err}"
        );
        assert!(err.contains("1 of 2 runs failed"), "{err}");
    }
    assert!(
        out.join("runs/mountaincar-continuous/nn/n60/seed0/summary.json")
            .exists()
    );
}
