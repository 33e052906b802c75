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
//!   A file the user names for a command's output (`--out FILE`) is never replaced at all:
//!   [`write_new_output`] publishes its temporary file with a hard link, which fails if
//!   anything is there, so of two writers exactly one wins ([`check_new_output`] refuses an
//!   existing file before the work starts; only `--slurm FILE` regenerates its own script,
//!   [`replace_own_output`]).
//! - **Only empty or own directories become run directories.** [`claim_dir`] refuses a
//!   directory that holds files but no `config.ron` ([`check_claimable`]) before writing
//!   anything, and accepts what a claim killed at any point leaves (the lock file, our
//!   temporary files).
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
    /// The revision of the training rules the spec records
    /// ([`TrainingRules`](crate::config::TrainingRules)).
    fn training_rules(&self) -> u32;
    /// The revision this build makes the spec's run under (its model's
    /// [`training_rules`](dynode_dynamics::ModelConfig::training_rules), 1 without a model).
    fn current_training_rules(&self) -> u32;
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
///
/// A directory without `config.ron` is claimed only if it is missing or holds nothing but what
/// an interrupted claim leaves ([`check_claimable`]: the lock file, our temporary files); any
/// other content (a user's files, another tool's, a run whose config.ron was deleted) is
/// refused before anything is written, the lock file included.
pub fn claim_dir<T: DirSpec>(spec: &T, dir: &Path) -> Result<RunDir<T>> {
    check_claimable(dir)?;
    let lock = lock_dir(dir)?;
    // Again under the lock: something may have been written there since the first look.
    check_claimable(dir)?;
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
                let (then, now) = (old.training_rules(), spec.training_rules());
                if then != now {
                    // Resuming, or skipping it as finished, would give results of two rules.
                    format!(
                        "its config.ron records revision {then} of the training rules, this \
                         build makes the run under revision {now}: its checkpoint and results \
                         are another build's; keep them with the build that made them"
                    )
                } else {
                    "its config.ron is another run's".to_string()
                }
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

/// Checks that `dir` may be claimed as a run directory: it is missing, holds `config.ron`
/// (whether it is this run's is checked by [`claim_dir`]), or holds nothing but what a claim
/// killed at any point leaves: the lock file and temporary files of [`write_atomic`] for the
/// run's own files (a dead process's `config.ron.<pid>.<n>.tmp`, ...). Anything else is
/// refused, naming what the directory holds: claiming would replace its files (`metrics.csv`,
/// `recording.rrd`) or mix a new run into them.
pub fn check_claimable(dir: &Path) -> Result<()> {
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("inspecting {}", dir.display())),
        // A symbolic link to a directory is followed, as `create_dir_all` follows it.
        Ok(_) if dir.is_dir() => {}
        Ok(m) => bail!(
            "{}: exists and is a {}, not a run directory; use another --out directory",
            dir.display(),
            kind(&m.file_type()).replace("non-regular file", "file")
        ),
    }
    if std::fs::symlink_metadata(dir.join(files::CONFIG)).is_ok() {
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))?;
    let mut foreign = Vec::new();
    for entry in entries {
        let entry = entry.with_context(|| format!("listing {}", dir.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        if !(is_file && (name == files::LOCK || is_our_tmp(&name))) {
            foreign.push(name);
        }
    }
    if foreign.is_empty() {
        return Ok(());
    }
    foreign.sort();
    let n = foreign.len();
    let mut listed = foreign
        .iter()
        .take(5)
        .map(String::as_str)
        .collect::<Vec<_>>()
        .join(", ");
    if n > 5 {
        listed.push_str(&format!(" and {} more", n - 5));
    }
    bail!(
        "{} is not empty but holds no {} (it holds {listed}): refusing to make it a run \
         directory, which would replace or mix with its files; use a new or empty --out \
         directory, or, if it is a dynode run whose {} was deleted, put that file back",
        dir.display(),
        files::CONFIG,
        files::CONFIG
    )
}

/// Whether `dir` is a run directory as `dynode report` finds them: it holds `config.ron` and is
/// not the output of a sweep or reproduction (whose config.ron is the experiment's, beside its
/// `runs/`, or, before any run has started, e.g. after `reproduce --slurm`, alone: an
/// experiment config has a top-level `name`, a run's an `experiment` label).
pub fn is_run_dir(dir: &Path) -> bool {
    let config = dir.join(files::CONFIG);
    config.is_file() && !dir.join(files::RUNS).is_dir() && !is_experiment_config(&config)
}

/// Whether the RON file at `path` is an experiment's config (a struct with a top-level `name`
/// field: `ModelAccuracyConfig`, `AgentConfig`, `Fig3Config`, `FitConfig`), not a run's
/// `config.ron` (whose experiment is its `experiment` field). Unreadable: not one.
fn is_experiment_config(path: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path) else {
        return false;
    };
    match ron::from_str::<ron::Value>(&text) {
        Ok(ron::Value::Map(m)) => m
            .iter()
            .any(|(k, _)| *k == ron::Value::String("name".into())),
        _ => false,
    }
}

/// Refuses `out`, the output directory of `flag` (`report --out`, `reproduce --out`), if it is
/// a run directory ([`is_run_dir`]): the command's files (`runs.csv`, `table1.md`, a
/// reproduction's `config.ron`) would be mixed into the run or replace its own.
pub fn refuse_run_dir_as_out(flag: &str, out: &Path) -> Result<()> {
    if is_run_dir(out) {
        bail!(
            "{flag} {}: a run directory (it holds {}): this command's files would be mixed \
             into it or replace the run's own; choose another directory, e.g. a new one beside \
             it",
            out.display(),
            files::CONFIG
        );
    }
    Ok(())
}

/// `path` made absolute with its symbolic links and `..` resolved, as far as it exists (the
/// missing rest is appended, its `..` resolved lexically): for comparing paths that may not
/// exist yet, such as an `--out` directory.
pub fn resolved_path(path: &Path) -> PathBuf {
    use std::path::Component;
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = PathBuf::new();
    // Whether `out` exists (and is canonical) so far.
    let mut real = true;
    for c in abs.components() {
        if real && let Ok(r) = std::fs::canonicalize(out.join(c)) {
            out = r;
            continue;
        }
        real = matches!(c, Component::RootDir | Component::Prefix(_));
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

/// Whether `inner` is `outer` or inside it, once both are [`resolved_path`]s.
pub fn is_within(inner: &Path, outer: &Path) -> bool {
    resolved_path(inner).starts_with(resolved_path(outer))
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

/// Checks, before a command does its work, that the file the user named for its output
/// (`--out FILE`) can be written by [`write_new_output`]: nothing is there yet. An existing
/// file is refused (it may be anything: a user's CSV, a run's `summary.json` or
/// `checkpoint.json`), as is a directory, link, device or pipe.
pub fn check_new_output(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => Err(not_a_file(path, &m)),
        Ok(_) => Err(exists(path)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("inspecting {}", path.display())),
    }
}

/// Writes a file the user named for a command's output (`--out FILE` of `collect`, `evaluate`,
/// `predict`) as a new file: never replacing anything, even a file that appears while it is
/// written (of two processes writing the same new file, exactly one succeeds, the other gets
/// the error of [`check_new_output`]). Missing parent directories are created first, as the
/// commands that write a directory create it. The content is written to a temporary file
/// beside it and published whole (see [`write_atomic`]).
pub fn write_new_output(path: &Path, bytes: &[u8]) -> Result<()> {
    create_parent(path)?;
    write_atomic_as(path, |f| f.write_all(bytes), Publish::New)
}

/// Checks, before a command does its work, that [`replace_own_output`] may write `path`:
/// nothing is there, or a regular file whose content `is_own` recognises as an earlier output
/// of the command.
pub fn check_own_output(path: &Path, is_own: impl Fn(&[u8]) -> bool) -> Result<bool> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_file() => {
            let old = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            if is_own(&old) {
                Ok(true)
            } else {
                Err(exists(path))
            }
        }
        _ => check_new_output(path).map(|()| false),
    }
}

/// Writes a file the user named that the command regenerates (`--slurm FILE`), replacing only
/// an earlier one of its own: an existing file whose content `is_own` does not recognise (a
/// user's file, a run's) is refused as by [`check_new_output`], a missing one is written as by
/// [`write_new_output`].
pub fn replace_own_output(path: &Path, bytes: &[u8], is_own: impl Fn(&[u8]) -> bool) -> Result<()> {
    if check_own_output(path, is_own)? {
        write_atomic(path, bytes)
    } else {
        write_new_output(path, bytes)
    }
}

/// Creates the missing parent directories of `path`.
fn create_parent(path: &Path) -> Result<()> {
    if let Some(p) = path.parent()
        && !p.as_os_str().is_empty()
    {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
    }
    Ok(())
}

/// The error for an output file that exists.
fn exists(path: &Path) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: exists; name another file, or delete this one first (dynode never replaces an \
         existing file with a command's output)",
        path.display()
    )
}

/// The error for a target that is not a regular file.
fn not_a_file(path: &Path, m: &std::fs::Metadata) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: refusing to replace a {} with a file",
        path.display(),
        kind(&m.file_type())
    )
}

/// How [`write_atomic_as`] puts its temporary file in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Publish {
    /// Renamed over the target (a regular file there is replaced).
    Replace,
    /// Hard-linked to the target's name, which fails if anything is there, then removed.
    New,
}

/// [`write_atomic`] with the content written by `write` (a failure of `write`, like any other,
/// removes the temporary file).
fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<()> {
    write_atomic_as(path, write, Publish::Replace)
}

/// [`write_atomic_with`], publishing the temporary file as `publish` says.
fn write_atomic_as(
    path: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
    publish: Publish,
) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => return Err(not_a_file(path, &m)),
        Ok(_) if publish == Publish::New => return Err(exists(path)),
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
    let done = written.and_then(|()| match publish {
        Publish::Replace => std::fs::rename(&tmp, path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), path.display())),
        Publish::New => publish_new(&tmp, path, |a, b| std::fs::hard_link(a, b)),
    });
    if done.is_err() || publish == Publish::New {
        let _ = std::fs::remove_file(&tmp);
    }
    done
}

/// Puts the complete temporary file `tmp` at `path` (in the same directory) unless something
/// is there: `link` (a hard link) fails with `AlreadyExists` if anything is, so of two writers
/// exactly one wins. On a file system without hard links (FAT, some network file systems) the
/// file is created exclusively (`create_new`) and `tmp` copied into it: still never replacing
/// anything, but a kill during that copy leaves a partial file. The caller removes `tmp`.
fn publish_new(
    tmp: &Path,
    path: &Path,
    link: impl FnOnce(&Path, &Path) -> std::io::Result<()>,
) -> Result<()> {
    let taken = |e: &std::io::Error| e.kind() == std::io::ErrorKind::AlreadyExists;
    match link(tmp, path) {
        Ok(()) => return Ok(()),
        Err(e) if taken(&e) => {
            return Err(match std::fs::symlink_metadata(path) {
                Ok(m) if !m.file_type().is_file() => not_a_file(path, &m),
                _ => exists(path),
            });
        }
        // No hard links here: EPERM (FAT's answer), EOPNOTSUPP, or "unsupported".
        Err(e)
            if e.kind() == std::io::ErrorKind::Unsupported
                || matches!(e.raw_os_error(), Some(1 | 95)) => {}
        Err(e) => {
            return Err(e)
                .with_context(|| format!("linking {} to {}", tmp.display(), path.display()));
        }
    }
    let mut out = match OpenOptions::new().write(true).create_new(true).open(path) {
        Ok(f) => f,
        Err(e) if taken(&e) => return Err(exists(path)),
        Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
    };
    let copied = File::open(tmp)
        .and_then(|mut from| std::io::copy(&mut from, &mut out))
        .and_then(|_| out.sync_all())
        .with_context(|| format!("writing {}", path.display()));
    if copied.is_err() {
        // Ours: `create_new` made it.
        let _ = std::fs::remove_file(path);
    }
    copied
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

/// The settings in which two configs differ, as `field: found vs expected` (dotted paths, at
/// most three, then "..."), for the messages that refuse a checkpoint of another config:
/// naming the setting tells a user which edit or which run the file came from.
pub fn differing_settings<T: Serialize>(found: &T, expected: &T) -> String {
    fn walk(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
        use serde_json::Value;
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let sub = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(va), Some(vb)) => walk(&sub, va, vb, out),
                        (va, vb) => {
                            let show =
                                |v: Option<&Value>| v.map_or("absent".into(), Value::to_string);
                            out.push(format!("{sub}: {} vs {}", show(va), show(vb)));
                        }
                    }
                }
            }
            _ if a != b => out.push(format!("{path}: {a} vs {b}")),
            _ => {}
        }
    }
    let (Ok(a), Ok(b)) = (serde_json::to_value(found), serde_json::to_value(expected)) else {
        return "settings differ".into();
    };
    let mut out = Vec::new();
    walk("", &a, &b, &mut out);
    match out.len() {
        0 => "no setting differs".into(),
        1..=3 => out.join(", "),
        _ => format!("{}, ...", out[..3].join(", ")),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::test_support::scratch;

    #[test]
    fn differing_settings_name_the_fields() {
        let a = dynode_dynamics::ModelConfig::dynode_rk4();
        let mut b = a.clone();
        assert_eq!(differing_settings(&a, &b), "no setting differs");
        b.iterations += 1;
        b.hidden = vec![8];
        assert_eq!(
            differing_settings(&a, &b),
            format!(
                "hidden: [200,200,200,200] vs [8], iterations: {} vs {}",
                a.iterations, b.iterations
            )
        );
        b.batch_size += 1;
        b.seed += 1;
        assert!(differing_settings(&a, &b).ends_with(", ..."));
    }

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

    /// A run's config.ron marks a run directory; an experiment's config.ron alone (a
    /// reproduction root after `reproduce --slurm`, before its first run) does not, nor with
    /// its `runs/` beside it.
    #[test]
    fn a_run_dir_is_told_from_an_experiment_root() {
        let dir = scratch("run-or-root");
        let (run, root) = (dir.path().join("run"), dir.path().join("root"));
        std::fs::create_dir_all(&run).unwrap();
        std::fs::create_dir_all(&root).unwrap();
        write_atomic(&run.join(files::CONFIG), to_ron(&quick_run()).as_bytes()).unwrap();
        let experiment = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/quick/fig8.ron"),
        )
        .unwrap();
        write_atomic(&root.join(files::CONFIG), experiment.as_bytes()).unwrap();
        assert!(is_run_dir(&run));
        assert!(!is_run_dir(&root));
        assert!(refuse_run_dir_as_out("--out", &root).is_ok());
        std::fs::create_dir_all(root.join(files::RUNS)).unwrap();
        assert!(!is_run_dir(&root));
        // An unreadable config.ron still counts as a run's (refused as an --out).
        write_atomic(&root.join(files::CONFIG), b"(not ron").unwrap();
        std::fs::remove_dir(root.join(files::RUNS)).unwrap();
        assert!(is_run_dir(&root));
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

    /// A run directory written before the training rules of its run changed (DyNODE-SAC's
    /// reward head, revision 2) is refused, never resumed or skipped as finished under mixed
    /// rules; the runs that no revision changed (SAC, MVE-SAC's one-step windows, Table 1's
    /// models without a reward head) keep their config.ron text, so their directories (and
    /// spec hashes) stay valid.
    #[test]
    fn a_run_dir_of_older_training_rules_is_refused() {
        use crate::config::ConfigFile as _;
        use crate::config::agent::AgentConfig;
        let runs = AgentConfig::from_ron(
            include_str!("../../../configs/quick/fig8.ron"),
            Path::new("configs/quick/fig8.ron"),
        )
        .unwrap()
        .runs();
        let rules: Vec<(&str, u32)> = runs
            .iter()
            .map(|r| (r.rl.algorithm.name(), r.training_rules))
            .collect();
        assert_eq!(
            rules,
            [
                ("sac", 1),
                ("sac", 1),
                ("mve-sac", 1),
                ("mve-sac", 1),
                ("dynode-sac", 2),
                ("dynode-sac", 2)
            ]
        );
        for r in &runs[..4] {
            assert!(!to_ron(r).contains("training_rules"), "{}", to_ron(r));
        }
        assert!(
            quick_run().training_rules == 1 && !to_ron(&quick_run()).contains("training_rules")
        );
        let dynode = &runs[4];
        let text = to_ron(dynode);
        assert!(text.contains("    training_rules: 2,\n"), "{text}");
        // The config.ron an older build wrote for the same run.
        let dir = scratch("old-rules");
        let dir = dir.path();
        let old = text.replace("    training_rules: 2,\n", "");
        write_atomic(&dir.join(files::CONFIG), old.as_bytes()).unwrap();
        let err = claim_dir(dynode, dir).unwrap_err().to_string();
        assert!(
            err.contains("holds a different run")
                && err.contains("records revision 1 of the training rules"),
            "{err}"
        );
        assert_eq!(
            std::fs::read_to_string(dir.join(files::CONFIG)).unwrap(),
            old,
            "untouched"
        );
        // The same directory is the run of an unchanged SAC spec.
        let sac = scratch("old-rules-sac");
        write_atomic(&sac.path().join(files::CONFIG), to_ron(&runs[0]).as_bytes()).unwrap();
        claim_dir(&runs[0], sac.path()).unwrap();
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
        // Files that are not ours make a directory without config.ron unclaimable: these are
        // in an existing run directory.
        drop(claim_dir(&quick_run(), dir).unwrap());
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
    fn a_non_empty_directory_without_config_is_refused_untouched() {
        let root = scratch("foreign");
        let root = root.path();
        let spec = quick_run();
        // A user's folder, another tool's checkpoint, a run whose config.ron was deleted
        // (re-run with another seed), a directory holding only a subdirectory or a file of a
        // name a claim leaves, but a directory.
        let user = root.join("user");
        std::fs::create_dir(&user).unwrap();
        std::fs::write(user.join("metrics.csv"), b"mine\n").unwrap();
        std::fs::write(user.join("recording.rrd"), b"mine").unwrap();
        let tool = root.join("tool");
        std::fs::create_dir(&tool).unwrap();
        std::fs::write(tool.join("checkpoint.json"), b"{}").unwrap();
        let run = root.join("run");
        let mut seed0 = spec.clone();
        seed0.seed = 0;
        drop(claim_dir(&seed0, &run).unwrap());
        std::fs::write(run.join("metrics.csv"), b"iteration,loss,grad_norm\n").unwrap();
        std::fs::remove_file(run.join(files::CONFIG)).unwrap();
        let nested = root.join("nested");
        std::fs::create_dir_all(nested.join("sub")).unwrap();
        let odd = root.join("odd");
        std::fs::create_dir_all(odd.join("config.ron.1.2.tmp")).unwrap();
        let mut seed1 = spec.clone();
        seed1.seed = 1;
        for (dir, holds) in [
            (&user, "metrics.csv, recording.rrd"),
            (&tool, "checkpoint.json"),
            (&run, "metrics.csv"),
            (&nested, "sub"),
            (&odd, "config.ron.1.2.tmp"),
        ] {
            let before = listing(dir);
            let e = claim_dir(&seed1, dir).unwrap_err().to_string();
            let want = format!(
                "{} is not empty but holds no config.ron (it holds {holds}): refusing to make it \
                 a run directory",
                dir.display()
            );
            assert!(e.starts_with(&want), "{e}");
            assert!(e.contains("put that file back"), "{e}");
            assert_eq!(
                listing(dir),
                before,
                "nothing written, not even a lock file"
            );
        }
        assert_eq!(std::fs::read(user.join("metrics.csv")).unwrap(), b"mine\n");
        // A file where the directory should be.
        let file = root.join("file");
        std::fs::write(&file, b"x").unwrap();
        let e = claim_dir(&spec, &file).unwrap_err().to_string();
        assert!(
            e.contains("exists and is a file, not a run directory"),
            "{e}"
        );
        // Many files: the first five are named, the rest counted.
        for i in 0..7 {
            std::fs::write(nested.join(format!("f{i}")), b"x").unwrap();
        }
        let e = claim_dir(&spec, &nested).unwrap_err().to_string();
        assert!(
            e.contains("(it holds f0, f1, f2, f3, f4 and 3 more)"),
            "{e}"
        );
    }

    #[test]
    fn a_claim_killed_at_any_point_leaves_a_claimable_directory() {
        let root = scratch("killed-claim");
        let root = root.path();
        let spec = quick_run();
        // What a kill leaves at each point of a claim: the directory (create_dir_all), the
        // empty lock file (open), the lock file with its pid, the config's temporary file (of
        // this version, of older ones), then config.ron itself.
        let config = to_ron(&spec);
        let states: [&[(&str, &[u8])]; 6] = [
            &[],
            &[(files::LOCK, b"")],
            &[(files::LOCK, b"4242")],
            &[(files::LOCK, b"4242"), ("config.ron.4242.0.tmp", b"(exper")],
            &[(files::LOCK, b"4242"), ("config.ron.tmp", b"")],
            &[(files::LOCK, b"4242"), (files::CONFIG, config.as_bytes())],
        ];
        for (i, state) in states.iter().enumerate() {
            let dir = root.join(format!("state{i}"));
            std::fs::create_dir(&dir).unwrap();
            for (name, bytes) in state.iter() {
                std::fs::write(dir.join(name), bytes).unwrap();
            }
            let claimed = claim_dir(&spec, &dir).unwrap_or_else(|e| panic!("state {i}: {e:#}"));
            assert_eq!(listing(&dir), [files::CONFIG, files::LOCK], "state {i}");
            assert_eq!(
                std::fs::read_to_string(dir.join(files::CONFIG)).unwrap(),
                to_ron(&spec)
            );
            drop(claimed);
        }
        // A directory that does not exist yet is created.
        drop(claim_dir(&spec, &root.join("new/run")).unwrap());
    }

    #[test]
    fn new_outputs_never_replace_a_file() {
        let dir = scratch("new-output");
        let dir = dir.path();
        let target = dir.join("sub/out.json");
        write_new_output(&target, b"first").unwrap();
        for e in [
            check_new_output(&target).unwrap_err(),
            write_new_output(&target, b"second").unwrap_err(),
        ] {
            assert_eq!(
                e.to_string(),
                format!(
                    "{}: exists; name another file, or delete this one first (dynode never \
                     replaces an existing file with a command's output)",
                    target.display()
                )
            );
        }
        assert_eq!(std::fs::read(&target).unwrap(), b"first");
        assert_eq!(
            listing(&dir.join("sub")),
            ["out.json"],
            "no temporary file left"
        );
        // Directories, links (dangling ones too) and devices are refused as by write_atomic.
        let link = dir.join("dangling");
        std::os::unix::fs::symlink(dir.join("nowhere"), &link).unwrap();
        for (p, what) in [(dir.join("sub"), "directory"), (link, "symbolic link")] {
            let e = write_new_output(&p, b"x").unwrap_err().to_string();
            assert_eq!(
                e,
                format!("{}: refusing to replace a {what} with a file", p.display())
            );
            assert_eq!(check_new_output(&p).unwrap_err().to_string(), e);
        }
        assert!(!dir.join("nowhere").exists(), "a link is never followed");
    }

    #[test]
    fn of_writers_racing_on_one_new_output_exactly_one_wins() {
        let dir = scratch("race");
        let dir = dir.path();
        let target = dir.join("pred.csv");
        for round in 0..20 {
            let n = 8;
            let barrier = std::sync::Barrier::new(n);
            let results: Vec<Result<()>> = std::thread::scope(|scope| {
                let handles: Vec<_> = (0..n)
                    .map(|i| {
                        let (barrier, target) = (&barrier, &target);
                        scope.spawn(move || {
                            // Every writer has passed the check that nothing is there and
                            // writes its temporary file at once: only publishing decides.
                            write_atomic_as(
                                target,
                                |f| {
                                    barrier.wait();
                                    f.write_all(format!("writer {i}").as_bytes())
                                },
                                Publish::New,
                            )
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            let won: Vec<usize> = (0..n).filter(|&i| results[i].is_ok()).collect();
            assert_eq!(won.len(), 1, "round {round}: {results:?}");
            for r in results.iter().filter(|r| r.is_err()) {
                let e = r.as_ref().unwrap_err().to_string();
                assert!(e.contains("pred.csv: exists; name another file"), "{e}");
            }
            assert_eq!(
                std::fs::read_to_string(&target).unwrap(),
                format!("writer {}", won[0]),
                "the winner's whole content"
            );
            assert_eq!(listing(dir), ["pred.csv"], "no temporary file left");
            std::fs::remove_file(&target).unwrap();
        }
    }

    #[test]
    fn without_hard_links_a_new_output_is_still_never_replaced() {
        let dir = scratch("no-links");
        let dir = dir.path();
        let (tmp, target) = (dir.join("t.tmp"), dir.join("out"));
        std::fs::write(&tmp, b"content").unwrap();
        let unsupported = |_: &Path, _: &Path| Err(std::io::Error::from_raw_os_error(1));
        publish_new(&tmp, &target, unsupported).unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"content");
        let e = publish_new(&tmp, &target, unsupported).unwrap_err();
        assert!(e.to_string().contains("out: exists"), "{e}");
        assert_eq!(std::fs::read(&target).unwrap(), b"content");
        // Other link errors are reported, naming both paths.
        let e = publish_new(&tmp, &dir.join("x"), |_, _| {
            Err(std::io::Error::from_raw_os_error(28))
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("linking") && !dir.join("x").exists());
    }

    #[test]
    fn only_own_outputs_are_regenerated_in_place() {
        let dir = scratch("own");
        let dir = dir.path();
        let own = |b: &[u8]| b.starts_with(b"#!own");
        let p = dir.join("job.sh");
        replace_own_output(&p, b"#!own 1", own).unwrap();
        replace_own_output(&p, b"#!own 2", own).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"#!own 2");
        let user = dir.join("notes.sh");
        std::fs::write(&user, b"echo mine").unwrap();
        let e = replace_own_output(&user, b"#!own", own).unwrap_err();
        assert!(e.to_string().contains("notes.sh: exists"), "{e}");
        assert_eq!(std::fs::read(&user).unwrap(), b"echo mine");
        assert!(check_own_output(&dir.join("missing"), own).is_ok_and(|own| !own));
    }

    #[test]
    fn paths_are_compared_resolved() {
        let dir = scratch("paths");
        let dir = dir.path();
        let data = dir.join("data");
        std::fs::create_dir(&data).unwrap();
        let link = dir.join("link");
        std::os::unix::fs::symlink(&data, &link).unwrap();
        assert!(is_within(&data, &data));
        assert!(is_within(&data.join("new/run"), &data), "missing paths too");
        assert!(is_within(&link.join("run"), &data), "through a link");
        assert!(
            is_within(&dir.join("x/../data/run"), &data),
            "`..` resolved"
        );
        assert!(
            !is_within(&dir.join("data2"), &data),
            "by component, not by prefix"
        );
        assert!(!is_within(&dir.join("data/../run"), &data));
        assert!(!is_within(dir, &data));
        assert_eq!(resolved_path(&link), std::fs::canonicalize(&data).unwrap());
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
