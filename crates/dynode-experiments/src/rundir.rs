//! Run directories, the one implementation shared by model runs ([`crate::run`]) and agent runs
//! ([`crate::agent`]).
//!
//! A run directory holds `config.ron` (the spec), `metrics.csv`, `checkpoint.json` (the
//! checkpoint's metadata) with its array files (`checkpoint.<sha>.safetensors`, for agents also
//! `replay.<sha>.npz`; see [`crate::arrayfile`]), `recording.rrd`, `summary.json` (written last:
//! a finished run) and `dynode.lock`. It keeps these invariants:
//! - **One process at a time.** [`claim_dir`] takes an exclusive OS lock on `dynode.lock`
//!   (which holds the owner's pid) for as long as the returned [`RunDir`] lives; another
//!   process gets "DIR is in use by pid N". The OS releases the lock when its process dies,
//!   even by SIGKILL, so there is nothing stale to clean up. [`lock_dir`] does the same for a
//!   command's `--out`.
//! - **Whole files only.** [`write_atomic`] writes a temporary `NAME.<pid>.<n>.tmp` beside the
//!   target and renames it over; a failed write removes its temporary file, claiming a
//!   directory removes those of dead processes, and only regular files are ever replaced.
//!   A checkpoint's array files are written first, under names holding their checksums, then
//!   `checkpoint.json`, which records their sizes and SHA-256; loading verifies both before
//!   restoring anything. Array files no `checkpoint.json` refers to any more (an older
//!   checkpoint's, or those of a save interrupted before its metadata) are removed after the
//!   next successful save.
//! - **Every file belongs to the spec.** Checkpoints and summaries carry the spec's hash
//!   ([`RunDir::spec_hash`]); a checkpoint also records how many metrics rows it covers and a
//!   digest of them ([`Stamp`]). Resuming or skipping a run checks all of them, so a metrics,
//!   checkpoint or summary file of another run, or a truncated one, is an error naming the file,
//!   never silently mixed in. A summary must also carry its config.ron's labels (task, model or
//!   algorithm, samples, seed), which the hash does not cover. Nothing else is deleted.
//! - **Values checked before use.** A checkpoint's values (normaliser, `dt`, counters within
//!   the config's totals, evaluations: [`CheckpointFile::validate`]) are checked when it is
//!   loaded, before its array files are read: an impossible one is "FILE is corrupt: what".

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Context, Result, bail};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use dynode_autodiff::Arrays;

use crate::arrayfile::{ArrayFile, ArrayFormat};
use crate::config::{parse_ron, to_ron};

/// File names inside a run directory.
pub mod files {
    /// The spec.
    pub const CONFIG: &str = "config.ron";
    /// Metrics.
    pub const METRICS: &str = "metrics.csv";
    /// Checkpoint (its metadata; the arrays are in files named after [`ARRAY_STEMS`]).
    pub const CHECKPOINT: &str = "checkpoint.json";
    /// Stem of a checkpoint's safetensors file (`checkpoint.<sha>.safetensors`).
    pub const WEIGHTS_STEM: &str = "checkpoint";
    /// Stem of an agent checkpoint's replay buffer file (`replay.<sha>.npz`).
    pub const REPLAY_STEM: &str = "replay";
    /// Stems of checkpoint array files (`STEM.<16 hex digits of SHA-256>.EXT`).
    pub const ARRAY_STEMS: [&str; 2] = [WEIGHTS_STEM, REPLAY_STEM];
    /// Summary.
    pub const SUMMARY: &str = "summary.json";
    /// Rerun recording.
    pub const RECORDING: &str = "recording.rrd";
    /// The lock of the directory's owner process (its pid inside).
    pub const LOCK: &str = "dynode.lock";
    /// The folder of a sweep's or reproduction's output that holds its run directories
    /// (`OUT/runs/<task>/...`; `OUT/config.ron` is then the experiment's config, not a run's).
    pub const RUNS: &str = "runs";
    /// Files written through [`super::write_atomic`], whose stale temporary files a claim
    /// removes.
    pub(crate) const ATOMIC: [&str; 4] = [CONFIG, METRICS, CHECKPOINT, SUMMARY];
}

/// What to do about a corrupt or foreign `summary.json` (true for both run kinds: the run
/// resumes from its checkpoint, which only re-evaluates it if the checkpoint is final).
pub const SUMMARY_REMEDY: &str = "delete it and run the run again: it resumes from its \
                                  checkpoint, which only re-evaluates it if the checkpoint is \
                                  final";

/// FNV-1a, 64 bits: a stable hash (unlike `std`'s hashers, the same on every build and machine).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// [`fnv1a64`] as 16 hex digits (as stored in JSON: exact in every JSON reader).
pub fn digest(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a64(bytes))
}

/// The kind of a run: what a `summary.json` says it is (`"kind": "model"` or `"agent"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunKind {
    /// A model run ([`crate::run`]).
    Model,
    /// An agent run ([`crate::agent`]).
    Agent,
}

impl RunKind {
    /// `model` or `agent`, as in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            RunKind::Model => "model",
            RunKind::Agent => "agent",
        }
    }
}

/// A run spec as a run directory's `config.ron` holds it, with the types of the files its run
/// writes there.
pub trait DirSpec: Clone + PartialEq + Serialize + DeserializeOwned {
    /// `summary.json`.
    type Summary: SummaryFile;
    /// `checkpoint.json`.
    type Checkpoint: CheckpointFile;
    /// A row of `metrics.csv`.
    type Metric: MetricsCsv;
    /// The name of the experiment the run was made for. A label only: two specs that differ in
    /// nothing else are the same run (Table 1's runs are also Figure 2's).
    fn experiment(&self) -> &str;
    /// Relabels the spec.
    fn set_experiment(&mut self, name: &str);
    /// What the summary `s` says of its run that this spec contradicts (its task, model or
    /// algorithm, samples, seed), as `its model is "nn", config.ron's model is "dynode-rk4"`
    /// clauses joined by `; `; `None` if nothing. A stamped summary must agree too: the spec
    /// hash does not cover these labels, which the summary holds on its own.
    fn summary_mismatch(&self, s: &Self::Summary) -> Option<String>;
}

/// The `summary_mismatch` clause of a label, if the summary's `ours` is not config.ron's
/// `theirs`.
pub fn label_mismatch<T: PartialEq + std::fmt::Debug>(
    what: &str,
    ours: T,
    config_field: &str,
    theirs: T,
) -> Option<String> {
    (ours != theirs)
        .then(|| format!("its {what} is {ours:?}, config.ron's {config_field} is {theirs:?}"))
}

/// The clauses of [`label_mismatch`] joined by `; `, `None` if there are none.
pub fn mismatches(clauses: impl IntoIterator<Item = Option<String>>) -> Option<String> {
    let v: Vec<String> = clauses.into_iter().flatten().collect();
    (!v.is_empty()).then(|| v.join("; "))
}

/// What a `summary.json` holds: written last, its presence marks a finished run.
pub trait SummaryFile: Serialize + DeserializeOwned {
    /// The kind of run it summarises (written as `"kind"`).
    const KIND: RunKind;
    /// [`RunDir::spec_hash`] of its run (empty in summaries of older versions).
    fn spec_hash(&self) -> &str;
    /// What makes its values impossible for any run (e.g. an evaluation without returns),
    /// if anything: reported as the file being corrupt.
    fn corruption(&self) -> Option<String> {
        None
    }
}

/// Refuses a summary read from `path` that [`SummaryFile::corruption`] finds impossible.
pub fn check_summary_values<T: SummaryFile>(path: &Path, s: &T) -> Result<()> {
    match s.corruption() {
        None => Ok(()),
        Some(why) => bail!("{} is corrupt: {why} ({SUMMARY_REMEDY})", path.display()),
    }
}

/// What a `checkpoint.json` holds: metadata, whose bulk arrays are moved to array files when
/// saved and put back when loaded.
pub trait CheckpointFile: Serialize + DeserializeOwned {
    /// What it is, for messages: "a dynode model-run checkpoint".
    const WHAT: &'static str;
    /// Moves the bulk arrays out, grouped by file: (stem from [`files::ARRAY_STEMS`], format,
    /// arrays).
    fn take_arrays(&mut self) -> Result<Vec<(&'static str, ArrayFormat, Arrays)>>;
    /// Puts back the arrays of all its files.
    fn put_arrays(&mut self, arrays: Arrays) -> Result<()>;
    /// The array files its metadata records (none: a checkpoint of an older version, every
    /// value inline in the JSON).
    fn array_files(&self) -> &[ArrayFile];
    /// Records the array files.
    fn set_array_files(&mut self, files: Vec<ArrayFile>);
    /// Checks the metadata's values (what the libraries' `validate` checks, and the counters
    /// against the config it holds): an error saying what is wrong, which [`load_checkpoint`]
    /// reports as the file being corrupt.
    fn validate(&self) -> Result<()>;
}

/// A row of a run's `metrics.csv`: three columns under a header.
pub trait MetricsCsv: Sized {
    /// The header line (without its newline).
    const HEADER: &'static str;
    /// Parses a row's three fields.
    fn parse(fields: &[&str]) -> Result<Self>;
    /// The row's three fields, comma-separated (no newline); `f64`'s `Display` round-trips,
    /// so rows read back serialise to the same text.
    fn csv(&self) -> String;
}

/// The identity of the run a `config.ron` text describes: [`digest`] of the text without its
/// top-level `experiment:` line (the label does not define the run: Table 1's runs are also
/// Figure 2's).
///
/// A run directory is checked against the hash of the config.ron it *stores* ([`RunDir`],
/// [`stored_spec_hash`]), not of the spec as this version would write it: a later version that
/// adds a field with a default to the spec still accepts the directory's config.ron as the same
/// run ([`claim_dir`] compares parsed specs), and its checkpoints and summaries still match.
pub fn spec_hash_of_text(text: &str) -> String {
    let kept: String = text
        .lines()
        .filter(|l| !l.starts_with("    experiment:"))
        .flat_map(|l| [l, "\n"])
        .collect();
    digest(kept.as_bytes())
}

/// [`spec_hash_of_text`] of the `config.ron` stored in `dir`.
pub fn stored_spec_hash(dir: &Path) -> Result<String> {
    let path = dir.join(files::CONFIG);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(spec_hash_of_text(&text))
}

/// What a checkpoint records of the run directory it was written in.
///
/// Checkpoints written before stamps existed load with an empty `spec_hash`; their cross-checks
/// are skipped (there is nothing to check against), as before.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stamp {
    /// [`RunDir::spec_hash`] of the run.
    pub spec_hash: String,
    /// Rows of `metrics.csv` the checkpoint covers (those up to its iteration or step).
    pub metrics_rows: usize,
    /// [`digest`] of those rows' canonical CSV (with its header).
    pub metrics_digest: String,
}

impl Stamp {
    /// The stamp of a checkpoint of `spec_hash` covering `rows` metrics rows whose canonical CSV
    /// is `csv`.
    pub fn new(spec_hash: String, rows: usize, csv: &str) -> Stamp {
        Stamp {
            spec_hash,
            metrics_rows: rows,
            metrics_digest: digest(csv.as_bytes()),
        }
    }

    /// Whether it was written by a version without stamps.
    pub fn is_legacy(&self) -> bool {
        self.spec_hash.is_empty()
    }

    /// Checks that the checkpoint at `ck` was written for the run `spec_hash`.
    pub fn check_owner(&self, ck: &Path, spec_hash: &str) -> Result<()> {
        if self.is_legacy() || self.spec_hash == spec_hash {
            return Ok(());
        }
        bail!(
            "{} belongs to another run (its spec hash is {}, this directory's config.ron has \
             {spec_hash}); put this run's checkpoint back, or delete it to restart this run from \
             scratch",
            ck.display(),
            self.spec_hash
        )
    }

    /// Checks the checkpoint at `ck` against the metrics read back from `metrics` (`None`: the
    /// file is missing): `rows` rows up to the checkpoint, whose canonical CSV is `csv`.
    pub fn check_metrics(
        &self,
        ck: &Path,
        metrics: &Path,
        rows: Option<usize>,
        csv: &str,
    ) -> Result<()> {
        if self.is_legacy() {
            return Ok(());
        }
        let restore = "put this run's metrics.csv back, or delete checkpoint.json to restart \
                       this run from scratch";
        match rows {
            None if self.metrics_rows > 0 => bail!(
                "{} is missing, but {} covers {} metrics rows; {restore}",
                metrics.display(),
                ck.display(),
                self.metrics_rows
            ),
            Some(n) if n != self.metrics_rows => bail!(
                "{} does not match {}: it holds {n} rows up to the checkpoint, the checkpoint \
                 covers {} (truncated, or another run's?); {restore}",
                metrics.display(),
                ck.display(),
                self.metrics_rows
            ),
            Some(_) if digest(csv.as_bytes()) != self.metrics_digest => bail!(
                "{} does not match {}: its {} rows up to the checkpoint differ from those the \
                 checkpoint was written with (another run's metrics?); {restore}",
                metrics.display(),
                ck.display(),
                self.metrics_rows
            ),
            _ => Ok(()),
        }
    }
}

/// Checks that the summary at `path`, stamped `summary_hash`, belongs to the run `spec_hash`
/// and says what config.ron says: `mismatch` is what it contradicts of the spec
/// ([`DirSpec::summary_mismatch`]). A summary of another hash is another run's; one with this
/// run's hash that contradicts the spec was edited: it is corrupt. A summary written before
/// stamps (empty hash) is checked by `mismatch` alone (then it is another run's).
pub fn check_summary(
    path: &Path,
    summary_hash: &str,
    spec_hash: &str,
    mismatch: Option<String>,
) -> Result<()> {
    let why = if summary_hash.is_empty() {
        match mismatch {
            None => return Ok(()),
            Some(m) => m,
        }
    } else if summary_hash != spec_hash {
        format!("its spec hash is {summary_hash}, this directory's config.ron has {spec_hash}")
    } else if let Some(m) = mismatch {
        bail!(
            "{} is corrupt: it has this run's spec hash, but {m} ({SUMMARY_REMEDY})",
            path.display()
        )
    } else {
        return Ok(());
    };
    bail!(
        "{} belongs to another run ({why}); put this run's summary.json back, or {SUMMARY_REMEDY}",
        path.display()
    )
}

/// An exclusive lock on a directory, held until dropped (or the process ends).
#[derive(Debug)]
pub struct DirLock {
    _file: File,
}

/// Locks `dir` (created if missing) for this process: `dir/dynode.lock`, holding our pid.
/// Another holder, in this process or another, makes it an error naming its pid.
pub fn lock_dir(dir: &Path) -> Result<DirLock> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(files::LOCK);
    let mut file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("opening lock file {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {
            file.set_len(0)
                .and_then(|()| file.write_all(std::process::id().to_string().as_bytes()))
                .with_context(|| format!("writing lock file {}", path.display()))?;
            Ok(DirLock { _file: file })
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            // The holder writes its pid just after locking: give it a moment.
            let mut pid = String::new();
            for _ in 0..50 {
                pid = std::fs::read_to_string(&path).unwrap_or_default();
                if !pid.trim().is_empty() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            let pid = match pid.trim() {
                "" => "unknown".to_string(),
                p => p.to_string(),
            };
            bail!(
                "{} is in use by pid {pid} (lock file {}); wait for it to finish, or use \
                 another directory",
                dir.display(),
                path.display()
            )
        }
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}

/// A claimed run directory of a run of spec type `S`: locked for this process while it lives.
#[derive(Debug)]
pub struct RunDir<S> {
    path: PathBuf,
    spec_hash: String,
    _lock: DirLock,
    _spec: PhantomData<fn() -> S>,
}

impl<S: DirSpec> RunDir<S> {
    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The identity of its run: [`spec_hash_of_text`] of its stored config.ron, which its
    /// checkpoints and summaries are stamped with and checked against.
    pub fn spec_hash(&self) -> &str {
        &self.spec_hash
    }

    /// A file of the directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// The summary of the run if it finished earlier, checked to be `spec`'s.
    pub fn finished(&self, spec: &S) -> Result<Option<S::Summary>> {
        let path = self.file(files::SUMMARY);
        if !path.exists() {
            return Ok(None);
        }
        let s: S::Summary = load_summary(&path)?;
        check_summary(
            &path,
            s.spec_hash(),
            &self.spec_hash,
            spec.summary_mismatch(&s),
        )?;
        Ok(Some(s))
    }

    /// The checkpoint, if there is one, checked by `check` (its stamp and what it is of)
    /// before its array files are read (so a checkpoint.json of another run is reported as
    /// that, not as missing arrays). A corrupt one is an error saying that deleting
    /// checkpoint.json restarts the run.
    pub fn checkpoint(
        &self,
        check: impl FnOnce(&S::Checkpoint) -> Result<()>,
    ) -> Result<Option<S::Checkpoint>> {
        let path = self.file(files::CHECKPOINT);
        if !path.exists() {
            return Ok(None);
        }
        load_checkpoint(&path, "delete it to restart this run from scratch", check).map(Some)
    }

    /// Reads `metrics.csv`, keeping the rows `covered` by the checkpoint, and checks them
    /// against the checkpoint's `stamp`. Rows after the checkpoint are dropped: metrics are
    /// written before their checkpoint, so an interruption between the two leaves some.
    pub fn resume_metrics(
        &self,
        stamp: &Stamp,
        covered: impl Fn(&S::Metric) -> bool,
    ) -> Result<Vec<S::Metric>> {
        let path = self.file(files::METRICS);
        let (mut rows, present) = if path.exists() {
            (read_metrics(&path)?, true)
        } else {
            (Vec::new(), false)
        };
        rows.retain(covered);
        let n = present.then_some(rows.len());
        stamp.check_metrics(&self.file(files::CHECKPOINT), &path, n, &metrics_csv(&rows))?;
        Ok(rows)
    }

    /// Writes `metrics.csv` (`rows`), then the checkpoint `make` builds from their [`Stamp`]:
    /// a checkpoint never refers to rows that are not on disk.
    pub fn save_checkpoint(
        &self,
        rows: &[S::Metric],
        make: impl FnOnce(Stamp) -> S::Checkpoint,
    ) -> Result<()> {
        let csv = metrics_csv(rows);
        write_atomic(&self.file(files::METRICS), csv.as_bytes())?;
        let ck = make(Stamp::new(self.spec_hash.clone(), rows.len(), &csv));
        save_checkpoint(&self.path, ck)
    }

    /// Writes `summary.json` (with its `"kind"`): the run is finished.
    pub fn save_summary(&self, s: &S::Summary) -> Result<()> {
        save_summary(&self.file(files::SUMMARY), s)
    }
}

/// Claims `dir` for `spec`: locks it, removes temporary files left by dead processes, and writes
/// `config.ron`, or checks that the one there is the same run (possibly written by another
/// experiment, whose label it keeps; a directory holding another run, of either kind, is
/// refused, never overwritten).
pub fn claim_dir<T: DirSpec>(spec: &T, dir: &Path) -> Result<RunDir<T>> {
    let lock = lock_dir(dir)?;
    remove_stale_tmp(dir)?;
    let path = dir.join(files::CONFIG);
    let claimed = |text: &str, lock| RunDir {
        path: dir.to_path_buf(),
        spec_hash: spec_hash_of_text(text),
        _lock: lock,
        _spec: PhantomData,
    };
    if path.exists() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let why = match parse_ron::<T>(&text, &path) {
            Ok(mut old) => {
                old.set_experiment(spec.experiment());
                if &old == spec {
                    return Ok(claimed(&text, lock));
                }
                "its config.ron is another run's".to_string()
            }
            Err(e) => format!("its config.ron is not a config of this kind of run: {e}"),
        };
        bail!(
            "{} holds a different run ({why}): refusing to overwrite it; use another --out \
             directory or delete it",
            dir.display(),
        );
    }
    let text = to_ron(spec);
    write_atomic(&path, text.as_bytes())?;
    Ok(claimed(&text, lock))
}

/// Reads a run directory's `config.ron`.
pub fn read_spec<T: DirSpec>(dir: &Path) -> Result<T> {
    let path = dir.join(files::CONFIG);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(parse_ron(&text, &path)?)
}

/// Removes the temporary files of [`files::ATOMIC`] in `dir`: `NAME.<pid>.<n>.tmp`, and
/// `NAME.tmp` of older versions. Only called with `dir` locked, so their writers are dead.
fn remove_stale_tmp(dir: &Path) -> Result<()> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("listing {}", dir.display()))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if is_our_tmp(name) && entry.file_type().is_ok_and(|t| t.is_file()) {
            let p = entry.path();
            std::fs::remove_file(&p)
                .with_context(|| format!("removing stale temporary file {}", p.display()))?;
        }
    }
    Ok(())
}

/// Whether `name` is a temporary file of [`write_atomic`] for one of [`files::ATOMIC`] or a
/// checkpoint array file.
fn is_our_tmp(name: &str) -> bool {
    let Some(stem) = name.strip_suffix(".tmp") else {
        return false;
    };
    // An array file's name (`STEM.<hex>.EXT`) is what precedes `.<pid>.<n>`.
    let array_file = stem.rsplitn(3, '.').nth(2).filter(|f| {
        files::ARRAY_STEMS
            .iter()
            .any(|s| ArrayFile::is_name_of(s, f))
    });
    files::ATOMIC.iter().copied().chain(array_file).any(|f| {
        stem == f
            || stem
                .strip_prefix(f)
                .and_then(|r| r.strip_prefix('.'))
                .is_some_and(|r| {
                    let mut parts = r.split('.');
                    let num = |p: Option<&str>| {
                        p.is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
                    };
                    num(parts.next()) && num(parts.next()) && parts.next().is_none()
                })
    })
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, then a rename.
/// A `path` that exists and is not a regular file (a directory, symlink, device, ...) is
/// refused, never replaced.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// [`write_atomic`] for a file the user named (`--out FILE`, `--slurm FILE`): its missing parent
/// directories are created first, as the commands that write a directory create it.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(p) = path.parent()
        && !p.as_os_str().is_empty()
    {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
    }
    write_atomic(path, bytes)
}

/// [`write_atomic`] with the content written by `write` (a failure of `write`, like any other,
/// removes the temporary file).
fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => bail!(
            "{}: refusing to replace a {} with a file",
            path.display(),
            kind(&m.file_type())
        ),
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("inspecting {}", path.display())),
    }
    let Some(name) = path.file_name() else {
        bail!("{}: not a file name", path.display());
    };
    static SERIAL: AtomicU64 = AtomicU64::new(0);
    let mut tmp_name = name.to_os_string();
    tmp_name.push(format!(
        ".{}.{}.tmp",
        std::process::id(),
        SERIAL.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = path.with_file_name(tmp_name);
    // `create_new`: never follow something already at the temporary name.
    let mut f = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .with_context(|| format!("creating {}", tmp.display()))?;
    let written = write(&mut f)
        .and_then(|()| f.sync_all())
        .with_context(|| format!("writing {}", tmp.display()));
    drop(f);
    let done = written.and_then(|()| {
        std::fs::rename(&tmp, path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
    });
    if done.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    done
}

/// A file type in words, for messages.
fn kind(t: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if t.is_dir() {
        "directory"
    } else if t.is_symlink() {
        "symbolic link"
    } else if t.is_block_device() || t.is_char_device() {
        "device"
    } else if t.is_fifo() {
        "named pipe"
    } else if t.is_socket() {
        "socket"
    } else {
        "non-regular file"
    }
}

/// Writes `value` as JSON to `path` atomically.
pub fn save_json<T: Serialize>(path: &Path, value: &T, pretty: bool) -> Result<()> {
    let json = if pretty {
        serde_json::to_vec_pretty(value)
    } else {
        serde_json::to_vec(value)
    }
    .with_context(|| format!("serialising {}", path.display()))?;
    write_atomic(path, &json)
}

/// Reads JSON from `path`; a file that does not parse is an error saying it is corrupt or not
/// `what`, then `remedy` (if any: say what to do only where it is true).
pub fn load_json<T: DeserializeOwned>(path: &Path, what: &str, remedy: &str) -> Result<T> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| {
        let remedy = if remedy.is_empty() {
            String::new()
        } else {
            format!(" ({remedy})")
        };
        format!("{} is corrupt or not {what}{remedy}", path.display())
    })
}

/// Reads a run's `metrics.csv` (a header line, then three-column rows); a row that does not
/// parse is an error naming the file, the line and the row.
pub fn read_metrics<R: MetricsCsv>(path: &Path) -> Result<Vec<R>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let bad = || {
            format!(
                "{}:{}: malformed metrics row {line:?}",
                path.display(),
                i + 1
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 3 {
            bail!(bad());
        }
        rows.push(R::parse(&f).with_context(bad)?);
    }
    Ok(rows)
}

/// The canonical CSV of metrics rows: what `metrics.csv` holds (rows read back serialise to
/// the same text).
pub fn metrics_csv<R: MetricsCsv>(rows: &[R]) -> String {
    let mut s = format!("{}\n", R::HEADER);
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    s
}

/// Saves a checkpoint in the run directory `dir`: its array files first (atomically, named by
/// their checksums), then `checkpoint.json` recording them, then removes the array files it
/// no longer refers to.
pub fn save_checkpoint<C: CheckpointFile>(dir: &Path, mut ck: C) -> Result<()> {
    let mut written = Vec::new();
    for (stem, format, arrays) in ck.take_arrays()? {
        let bytes = format.encode(&arrays.into_vec())?;
        let rec = ArrayFile::of(stem, format, &bytes);
        write_atomic(&dir.join(&rec.file), &bytes)?;
        written.push(rec);
    }
    ck.set_array_files(written);
    save_json(&dir.join(files::CHECKPOINT), &ck, false)?;
    remove_stale_arrays(dir, ck.array_files())
}

/// Removes the checkpoint array files in `dir` other than `keep` (only called with `dir`
/// locked and a checkpoint referring to `keep` on disk).
fn remove_stale_arrays(dir: &Path, keep: &[ArrayFile]) -> Result<()> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("listing {}", dir.display()))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let ours = files::ARRAY_STEMS
            .iter()
            .any(|s| ArrayFile::is_name_of(s, name));
        if ours
            && !keep.iter().any(|k| k.file == name)
            && entry.file_type().is_ok_and(|t| t.is_file())
        {
            let p = entry.path();
            std::fs::remove_file(&p)
                .with_context(|| format!("removing stale checkpoint file {}", p.display()))?;
        }
    }
    Ok(())
}

/// Loads a checkpoint: its metadata, checked by `check`, then its array files, verified
/// against the sizes and checksums the metadata records before anything is restored. A corrupt
/// or missing file is an error naming it, followed by `remedy` (what to do about it where the
/// caller knows, e.g. that deleting checkpoint.json restarts the run).
pub fn load_checkpoint<C: CheckpointFile>(
    path: &Path,
    remedy: &str,
    check: impl FnOnce(&C) -> Result<()>,
) -> Result<C> {
    let mut ck: C = load_json(path, C::WHAT, remedy)?;
    check(&ck)?;
    let remedy_of = |file: &str| {
        if remedy.is_empty() {
            String::new()
        } else {
            format!(" ({})", remedy.replace("delete it", file))
        }
    };
    ck.validate().map_err(|e| {
        anyhow::anyhow!(
            "{} is corrupt: {e:#}{}",
            path.display(),
            remedy_of("delete it")
        )
    })?;
    if ck.array_files().is_empty() {
        return Ok(ck); // A checkpoint of an older version: every value inline.
    }
    let remedy = remedy_of(&format!("delete {}", path.display()));
    let corrupt = |file: &Path, why: String| {
        anyhow::anyhow!(
            "{} is corrupt (checkpoint {}: {why}){remedy}",
            file.display(),
            path.display()
        )
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut all = Vec::new();
    for f in ck.array_files() {
        if !files::ARRAY_STEMS
            .iter()
            .any(|s| ArrayFile::is_name_of(s, &f.file))
        {
            bail!(
                "{} is corrupt or not {}: it names the array file {:?}{remedy}",
                path.display(),
                C::WHAT,
                f.file
            );
        }
        let file = dir.join(&f.file);
        let bytes = match std::fs::read(&file) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
                "{} is missing, but {} refers to it{remedy}",
                file.display(),
                path.display()
            ),
            Err(e) => return Err(e).with_context(|| format!("reading {}", file.display())),
        };
        if bytes.len() as u64 != f.bytes {
            return Err(corrupt(
                &file,
                format!(
                    "it holds {} bytes, the checkpoint records {}",
                    bytes.len(),
                    f.bytes
                ),
            ));
        }
        if crate::arrayfile::sha256_hex(&bytes) != f.sha256 {
            return Err(corrupt(
                &file,
                "its SHA-256 differs from the one the checkpoint records".into(),
            ));
        }
        let arrays = f
            .format
            .decode(&bytes)
            .map_err(|e| corrupt(&file, format!("not a {} file: {e:#}", f.format.extension())))?;
        all.extend(arrays);
    }
    Arrays::from_vec(all)
        .map_err(anyhow::Error::from)
        .and_then(|a| ck.put_arrays(a))
        .with_context(|| {
            format!(
                "{} is corrupt or not {}: its array files do not fit it{remedy}",
                path.display(),
                C::WHAT
            )
        })?;
    Ok(ck)
}

/// `summary.json` as written: `"kind"` first, then the summary's fields.
#[derive(Serialize)]
struct WithKind<'a, T> {
    kind: RunKind,
    #[serde(flatten)]
    summary: &'a T,
}

/// Writes a summary to `path` atomically (pretty JSON, with its `"kind"`).
pub fn save_summary<T: SummaryFile>(path: &Path, summary: &T) -> Result<()> {
    let tagged = WithKind {
        kind: T::KIND,
        summary,
    };
    save_json(path, &tagged, true)
}

/// Reads a summary of the kind `T` from `path`; a corrupt file, or a summary of the other kind,
/// is an error naming it (followed by [`SUMMARY_REMEDY`]). Summaries of older versions have no
/// `"kind"` and are read as `T`.
pub fn load_summary<T: SummaryFile>(path: &Path) -> Result<T> {
    let what = format!("a dynode {}-run summary", T::KIND.name());
    let value: serde_json::Value = load_json(path, &what, SUMMARY_REMEDY)?;
    if let Some(kind) = summary_kind(&value, path)?
        && kind != T::KIND
    {
        bail!(
            "{} is the summary of a run of another kind ({}), not {what}",
            path.display(),
            kind.name()
        );
    }
    let s = serde_json::from_value(value).with_context(|| {
        format!(
            "{} is corrupt or not {what} ({SUMMARY_REMEDY})",
            path.display()
        )
    })?;
    check_summary_values(path, &s)?;
    Ok(s)
}

/// The `"kind"` of a summary's JSON (`None`: a summary of an older version, without one).
pub fn summary_kind(value: &serde_json::Value, path: &Path) -> Result<Option<RunKind>> {
    value
        .get("kind")
        .map(RunKind::deserialize)
        .transpose()
        .with_context(|| {
            format!(
                "{} is corrupt: its \"kind\" is neither \"model\" nor \"agent\" ({SUMMARY_REMEDY})",
                path.display()
            )
        })
}

/// Checks that the summary `s`, read from `path` in the run directory `dir`, belongs to the
/// run of the directory's `config.ron` (a spec of type `S`).
pub fn check_summary_in<S: DirSpec>(dir: &Path, s: &S::Summary, path: &Path) -> Result<()> {
    let spec: S = read_spec(dir)?;
    check_summary(
        path,
        s.spec_hash(),
        &stored_spec_hash(dir)?,
        spec.summary_mismatch(s),
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::test_support::scratch;

    fn listing(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    /// The identity of a new run directory claimed for `spec`.
    fn hash_of<T: DirSpec>(spec: &T) -> String {
        spec_hash_of_text(&to_ron(spec))
    }

    /// The first run of the quick Table 1 config.
    pub(crate) fn quick_run() -> crate::config::RunSpec {
        use crate::config::ConfigFile as _;
        crate::config::ModelAccuracyConfig::from_ron(
            include_str!("../../../configs/quick/table1.ron"),
            Path::new("configs/quick/table1.ron"),
        )
        .unwrap()
        .runs()
        .remove(0)
    }

    #[test]
    fn a_run_dir_keeps_the_identity_of_the_config_it_stores() {
        // An older version's config.ron, without a field this version writes (its default).
        let dir = scratch("stored-identity");
        let dir = dir.path();
        // Older versions wrote no `data` when it held the default (rollouts of at most 200).
        let mut spec = quick_run();
        spec.data = crate::config::DataConfig::default();
        let text = to_ron(&spec);
        let full_data = "    data: (\n        max_len: 200,\n    ),\n";
        assert!(text.contains(full_data), "{text}");
        let old = text.replace(full_data, "    data: (),\n");
        write_atomic(&dir.join(files::CONFIG), old.as_bytes()).unwrap();
        let claimed = claim_dir(&spec, dir).unwrap();
        // The same run, checked against what the directory stores (its checkpoints and summaries
        // were stamped with it), not against this version's canonical text.
        assert_eq!(claimed.spec_hash(), spec_hash_of_text(&old));
        assert_eq!(stored_spec_hash(dir).unwrap(), spec_hash_of_text(&old));
        assert_ne!(claimed.spec_hash(), hash_of(&spec));
        drop(claimed);
    }

    #[test]
    fn a_run_dir_is_shared_across_experiments_but_not_across_specs() {
        let dir = scratch("claim");
        let dir = dir.path();
        let table1 = quick_run();
        claim_dir(&table1, dir).unwrap();
        let mut fig2 = table1.clone();
        fig2.experiment = "fig2".into();
        claim_dir(&fig2, dir).unwrap();
        let kept = std::fs::read_to_string(dir.join(files::CONFIG)).unwrap();
        assert_eq!(kept, to_ron(&table1), "the first experiment's label stays");
        assert_eq!(hash_of(&fig2), hash_of(&table1), "the label is not the run");
        let mut other = fig2.clone();
        other.samples += 1;
        assert_ne!(hash_of(&other), hash_of(&table1));
        let err = claim_dir(&other, dir).unwrap_err().to_string();
        assert!(err.contains("holds a different run"), "{err}");
    }

    #[test]
    fn fnv1a64_matches_the_reference_values() {
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn a_second_lock_names_the_holder_and_a_dropped_lock_is_free() {
        let dir = scratch("lock");
        let dir = dir.path();
        let held = lock_dir(dir).unwrap();
        let e = lock_dir(dir).unwrap_err().to_string();
        let want = format!(
            "{} is in use by pid {} (lock file {})",
            dir.display(),
            std::process::id(),
            dir.join(files::LOCK).display()
        );
        assert!(e.starts_with(&want), "{e}");
        drop(held);
        lock_dir(dir).unwrap();
    }

    #[test]
    fn temporary_names_are_unique_and_never_left_behind() {
        let dir = scratch("tmp");
        let dir = dir.path();
        // No extension: no `X..tmp` beside it.
        let target = dir.join("X");
        write_atomic(&target, b"one").unwrap();
        write_atomic(&target, b"two").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"two");
        assert_eq!(listing(dir), ["X"]);
        // A write failing half-way (as on a full disk) removes its temporary file and keeps the
        // old content.
        let e = write_atomic_with(&target, |f| {
            f.write_all(b"par")?;
            Err(std::io::Error::from_raw_os_error(28))
        })
        .unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("writing") && msg.contains("os error 28"),
            "{msg}"
        );
        assert_eq!(msg.matches("os error").count(), 1, "{msg}");
        assert_eq!(std::fs::read(&target).unwrap(), b"two");
        assert_eq!(listing(dir), ["X"]);
    }

    #[test]
    fn only_regular_files_are_replaced() {
        let dir = scratch("kinds");
        let dir = dir.path();
        let sub = dir.join("sub");
        std::fs::create_dir(&sub).unwrap();
        let real = dir.join("real");
        std::fs::write(&real, b"kept").unwrap();
        let link = dir.join("link");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        for (p, what) in [(&sub, "directory"), (&link, "symbolic link")] {
            let e = write_atomic(p, b"x").unwrap_err().to_string();
            assert_eq!(
                e,
                format!("{}: refusing to replace a {what} with a file", p.display())
            );
        }
        let e = write_atomic(Path::new("/dev/null"), b"x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("refusing to replace a device"), "{e}");
        assert!(sub.is_dir() && std::fs::read_link(&link).unwrap() == real);
        assert_eq!(std::fs::read(&real).unwrap(), b"kept");
        assert_eq!(listing(dir), ["link", "real", "sub"]);
    }

    #[test]
    fn claiming_removes_stale_temporary_files_only() {
        let dir = scratch("stale");
        let dir = dir.path();
        let stale = [
            "checkpoint.json.4242.0.tmp",
            "metrics.csv.1.17.tmp",
            "checkpoint.json.tmp",
            "replay.0123456789abcdef.npz.42.0.tmp",
            "checkpoint.0123456789abcdef.safetensors.7.3.tmp",
        ];
        let kept = [
            "notes.tmp",
            "checkpoint.json.x.1.tmp",
            "data.json.1.2.tmp",
            "replay.npz.1.2.tmp",
            "replay.0123456789abcdef.npz",
        ];
        for f in stale.iter().chain(&kept) {
            std::fs::write(dir.join(f), b"partial").unwrap();
        }
        let _claimed = claim_dir(&quick_run(), dir).unwrap();
        let mut want: Vec<String> = kept.iter().map(|s| s.to_string()).collect();
        want.extend([files::CONFIG.to_string(), files::LOCK.to_string()]);
        want.sort();
        assert_eq!(listing(dir), want);
    }

    #[test]
    fn stamps_catch_other_and_truncated_metrics() {
        let (ck, m) = (Path::new("d/checkpoint.json"), Path::new("d/metrics.csv"));
        let stamp = Stamp::new("h".into(), 2, "a\n1\n2\n");
        stamp.check_owner(ck, "h").unwrap();
        stamp.check_metrics(ck, m, Some(2), "a\n1\n2\n").unwrap();
        let e = stamp.check_owner(ck, "g").unwrap_err().to_string();
        assert!(
            e.starts_with("d/checkpoint.json belongs to another run"),
            "{e}"
        );
        let err = |rows: Option<usize>, csv: &str| {
            stamp
                .check_metrics(ck, m, rows, csv)
                .unwrap_err()
                .to_string()
        };
        assert!(err(None, "a\n").starts_with("d/metrics.csv is missing"));
        assert!(err(Some(1), "a\n1\n").contains("holds 1 rows up to the checkpoint"));
        assert!(err(Some(2), "a\n1\n3\n").contains("differ from those"));
        // Stamps of older versions are not checked.
        Stamp::default().check_owner(ck, "h").unwrap();
        Stamp::default().check_metrics(ck, m, None, "").unwrap();
    }

    #[test]
    fn summaries_of_other_runs_are_refused() {
        let p = Path::new("d/summary.json");
        let edited = || Some("its seed is 3, config.ron's seed is 1".to_string());
        check_summary(p, "h", "h", None).unwrap();
        check_summary(p, "", "h", None).unwrap();
        let e = check_summary(p, "g", "h", None).unwrap_err().to_string();
        assert!(
            e.starts_with("d/summary.json belongs to another run"),
            "{e}"
        );
        let e = check_summary(p, "", "h", edited()).unwrap_err().to_string();
        assert!(
            e.starts_with(
                "d/summary.json belongs to another run (its seed is 3, config.ron's seed is 1)"
            ),
            "{e}"
        );
        // This run's hash with labels it does not have: edited, so corrupt.
        let e = check_summary(p, "h", "h", edited())
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "d/summary.json is corrupt: it has this run's spec hash, but its seed is 3, \
                 config.ron's seed is 1 (delete it and run the run again"
            ),
            "{e}"
        );
    }
}
