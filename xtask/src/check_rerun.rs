//! `cargo xtask check-rerun [--sdk VERSION] PATH...`: checks that a released Rerun viewer reads
//! our recordings. Installs `rerun-sdk==VERSION` from PyPI into `target/rerun-venv-VERSION`
//! (idempotent), then, for every `.rrd` under the given paths, runs `rerun rrd verify` (the
//! viewer's loader, including its migration of files from older SDKs) and `rerun rrd print`, and
//! checks that a model run's recording holds its training loss and evaluation scalars, its
//! drawings and its default layout (a blueprint).
//!
//! Our files are written by the Rust SDK 0.36.3 (the newest that builds with this toolchain,
//! see docs/guide.md); the viewer is newer, so this is the check that the pairing works.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail, ensure};

/// The viewer release checked by default (the newest on PyPI when this was last checked).
pub const DEFAULT_SDK: &str = "0.46.1";

/// Arguments of `cargo xtask check-rerun`.
#[derive(clap::Args)]
pub struct CheckRerunArgs {
    /// The rerun-sdk version to check with.
    #[arg(long, default_value = DEFAULT_SDK)]
    sdk: String,
    /// Recordings, or directories searched recursively for `*.rrd`.
    #[arg(required = true)]
    paths: Vec<PathBuf>,
}

/// Runs the check.
pub fn run(root: &Path, args: CheckRerunArgs) -> Result<()> {
    let mut files = Vec::new();
    for p in &args.paths {
        find_rrd(p, &mut files)?;
    }
    ensure!(!files.is_empty(), "no .rrd files under {:?}", args.paths);
    let rerun = install(root, &args.sdk)?;
    for f in &files {
        check(&rerun, f).with_context(|| format!("rerun {} on {}", args.sdk, f.display()))?;
    }
    println!(
        "rerun-sdk {}: {} recordings verified and readable",
        args.sdk,
        files.len()
    );
    Ok(())
}

fn find_rrd(p: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    if p.is_file() {
        if p.extension().is_some_and(|e| e == "rrd") {
            out.push(p.to_path_buf());
        }
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
        .with_context(|| format!("listing {}", p.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for e in entries {
        find_rrd(&e, out)?;
    }
    Ok(())
}

/// The `rerun` CLI of a venv holding `rerun-sdk==version`, created if needed.
fn install(root: &Path, version: &str) -> Result<PathBuf> {
    let venv = root.join(format!("target/rerun-venv-{version}"));
    let rerun = venv.join("bin/rerun");
    let py = venv.join("bin/python3");
    let installed = Command::new(&py)
        .args(["-c", "import sys; from importlib.metadata import version; sys.exit(version('rerun-sdk') != sys.argv[1])", version])
        .output()
        .is_ok_and(|o| o.status.success());
    if installed && rerun.exists() {
        return Ok(rerun);
    }
    if !py.exists() {
        let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
        let status = Command::new(&python)
            .args(["-m", "venv"])
            .arg(&venv)
            .status()?;
        ensure!(
            status.success(),
            "`{python} -m venv {}` failed",
            venv.display()
        );
    }
    let status = Command::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
        ])
        .arg(format!("rerun-sdk=={version}"))
        .status()?;
    ensure!(status.success(), "pip install rerun-sdk=={version} failed");
    Ok(rerun)
}

fn check(rerun: &Path, file: &Path) -> Result<()> {
    let run = |args: &[&str]| -> Result<String> {
        let out = Command::new(rerun)
            .args(args)
            .arg(file)
            .env("RERUN_ANALYTICS", "0")
            .output()?;
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        if !out.status.success() {
            bail!("`rerun {}` failed: {text}", args.join(" "));
        }
        Ok(text)
    };
    run(&["rrd", "verify"])?;
    let listing = run(&["rrd", "print"])?;
    ensure!(listing.contains("Chunk("), "no data chunks: {listing}");
    // A model run's recording (next to its config.ron): the panels a reader looks for.
    let is_model_run = file.file_name().is_some_and(|n| n == "recording.rrd")
        && file.parent().is_some_and(|d| {
            std::fs::read_to_string(d.join("config.ron")).is_ok_and(|c| c.contains("samples:"))
        });
    if is_model_run {
        for entity in [
            "/train/loss",
            "/mpe/up_to",
            "/eval/seq0/",
            "/predicted",
            "/real/",
            "/imagined/",
        ] {
            ensure!(
                listing.contains(entity),
                "no {entity} entity in the recording"
            );
        }
        // Its default layout: a blueprint with a root container and views.
        for part in [
            "ViewportBlueprint:root_container",
            "ViewBlueprint:space_origin",
        ] {
            ensure!(
                listing.contains(part),
                "no blueprint ({part}) in the recording"
            );
        }
    }
    Ok(())
}
