//! Trajectories logged from the user's own system: CSV, NumPy `.npy` and `.npz` files read
//! into named columns, validated before any training (errors name the file, the row and the
//! column), cut into episodes (a directory of files, an episode column, time gaps) and turned
//! into the dynamics crate's [`Dataset`] and [`EvalSet`].
//!
//! Layout: one row per sample; row `t` holds the state `s_t`, the action `a_t` applied from
//! it until the next row, and optionally its time. The last row of an episode ends it (its
//! action cells are not read). With a time column each transition lasts its own `t_{k+1} -
//! t_k` (irregular sampling; a gap larger than [`LogSource::max_gap`] starts a new episode);
//! without one every transition lasts [`LogSource::dt`].
//!
//! Columns: a CSV file's header names them; an `.npz` archive's 1-D arrays are columns named
//! like the array (a 2-D array `x` of `k` columns gives `x[0]` .. `x[k-1]`); a 2-D `.npy`
//! array's columns are named `0`, `1`, ... . Rows in messages: a CSV file's `line N` (as an
//! editor numbers them, the header is line 1), an array's `row N` (0-based, as numpy indexes).
//!
//! Parquet is not read: its Rust readers (`parquet`, `arrow`) would add well over a hundred
//! crates to the build for one more input format; `pandas.read_parquet(f).to_csv(...)` or
//! `numpy.savez` convert a file in one line.

use std::fmt;
use std::path::{Path, PathBuf};

use dynode_dynamics::{Dataset, EvalSet, Rollout};
use serde::{Deserialize, Serialize};

/// A data file that cannot be used, with the file, the row and the column where that is known.
#[derive(Debug, thiserror::Error)]
pub enum DataFileError {
    /// The file or directory cannot be read (the OS error is the source).
    #[error("{path}: cannot read")]
    Io {
        /// The file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// Not a readable CSV / npy / npz file, or of an unsupported shape or type.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A column asked for is not in the file.
    #[error(
        "{path}: no column `{column}` (the {role} column asked for); the file has: {available}"
    )]
    UnknownColumn {
        /// The file.
        path: PathBuf,
        /// The name asked for.
        column: String,
        /// `state`, `action`, `time` or `episode`.
        role: &'static str,
        /// The file's column names.
        available: String,
    },
    /// A cell that is not a usable value: not a number, empty, NaN or infinite, a time that
    /// does not increase.
    #[error("{path}: {row}, column `{column}`: {reason}")]
    Cell {
        /// The file.
        path: PathBuf,
        /// Where in the file.
        row: Row,
        /// The column.
        column: String,
        /// What is wrong.
        reason: String,
    },
    /// The data are valid but too few for what is asked (a training window, the held-out
    /// evaluation).
    #[error("{path}: {reason}")]
    TooFew {
        /// The file or directory.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
}

/// A row of a data file, as a person finds it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Row {
    /// A CSV line, 1-based (the header is line 1).
    Line(usize),
    /// An array index, 0-based.
    Index(usize),
}

impl fmt::Display for Row {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Row::Line(n) => write!(f, "line {n}"),
            Row::Index(n) => write!(f, "row {n}"),
        }
    }
}

/// Where logged data are and how to read them: the `data` of `dynode fit` (flags or RON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogSource {
    /// A `.csv`, `.npy` or `.npz` file, or a directory of them (one or more episodes each,
    /// read in file-name order).
    pub path: PathBuf,
    /// The state columns, in the model's order.
    pub state: Vec<String>,
    /// The action columns.
    pub action: Vec<String>,
    /// The time column (seconds; strictly increasing within an episode). Without one every
    /// transition lasts `dt`.
    #[serde(default)]
    pub time: Option<String>,
    /// A column naming each row's episode (numbers or text; an episode's rows are consecutive).
    #[serde(default)]
    pub episode: Option<String>,
    /// The sampling interval when there is no time column.
    #[serde(default)]
    pub dt: Option<f64>,
    /// With a time column: a step longer than this (seconds) is a gap that ends the episode
    /// and starts another; `None`: 3 times the median step.
    #[serde(default)]
    pub max_gap: Option<f64>,
    /// Fraction of the episodes held out for evaluation (the last ones, in file and row
    /// order; a single episode is cut in time instead).
    #[serde(default = "default_held_out")]
    pub held_out: f64,
}

fn default_held_out() -> f64 {
    0.2
}

/// The median step is multiplied by this for the default [`LogSource::max_gap`].
const GAP_FACTOR: f64 = 3.0;

/// An episode read from a file: `T + 1` states, `T` actions and (timed data) `T` durations.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// The file it comes from.
    pub file: PathBuf,
    /// The file's rows it spans (data rows, 0-based, end exclusive).
    pub rows: std::ops::Range<usize>,
    /// How the file names its rows (to turn `rows` into [`Row`]s).
    pub csv: bool,
    /// `(T + 1) x state`, row-major.
    pub states: Vec<f64>,
    /// `T x action`.
    pub actions: Vec<f64>,
    /// Each row's time (`T + 1`), with a time column.
    pub times: Option<Vec<f64>>,
}

impl Episode {
    /// Transitions `T`.
    pub fn len(&self) -> usize {
        self.rows.len().saturating_sub(1)
    }

    /// True when the episode has no transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The durations of the transitions, with a time column.
    pub fn dts(&self) -> Option<Vec<f64>> {
        self.times
            .as_ref()
            .map(|t| t.windows(2).map(|w| w[1] - w[0]).collect())
    }

    /// The file's name of data row `r` of this episode.
    pub fn row(&self, r: usize) -> Row {
        row_ref(self.csv, self.rows.start + r)
    }

    fn describe(&self) -> String {
        let last = self.rows.end.saturating_sub(1);
        format!(
            "{} ({} to {})",
            self.file.display(),
            row_ref(self.csv, self.rows.start),
            row_ref(self.csv, last)
        )
    }

    /// Rows `from..to` of this episode (`to` inclusive of the last state) as an episode.
    fn cut(&self, from: usize, to: usize, s: usize, a: usize) -> Episode {
        Episode {
            file: self.file.clone(),
            rows: self.rows.start + from..self.rows.start + to + 1,
            csv: self.csv,
            states: self.states[from * s..(to + 1) * s].to_vec(),
            actions: self.actions[from * a..to * a].to_vec(),
            times: self.times.as_ref().map(|t| t[from..=to].to_vec()),
        }
    }
}

fn row_ref(csv: bool, data_row: usize) -> Row {
    if csv {
        // Line 1 is the header.
        Row::Line(data_row + 2)
    } else {
        Row::Index(data_row)
    }
}

/// Everything read from a [`LogSource`]: its episodes (gaps split), their files' digest and
/// the nominal step.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedData {
    /// Episodes in file and row order.
    pub episodes: Vec<Episode>,
    /// SHA-256 of the files read (names and bytes): a changed file is other data.
    pub digest: String,
    /// The nominal step: `dt`, or the median step of the time column.
    pub dt: f64,
    /// Whether transitions carry their own durations (a time column).
    pub timed: bool,
}

/// The columns of one file, as text (CSV) or numbers (arrays), read lazily and validated cell
/// by cell.
struct Table {
    path: PathBuf,
    names: Vec<String>,
    rows: usize,
    cells: Cells,
}

enum Cells {
    /// Rows of text cells.
    Text(Vec<csv::StringRecord>),
    /// Columns of numbers (or why a column cannot be read as numbers).
    Numbers(Vec<Result<Vec<f64>, String>>),
}

impl Table {
    fn read(path: &Path) -> Result<Table, DataFileError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let bytes = || {
            std::fs::read(path).map_err(|source| DataFileError::Io {
                path: path.to_path_buf(),
                source,
            })
        };
        let format = |reason: String| DataFileError::Format {
            path: path.to_path_buf(),
            reason,
        };
        match ext.as_deref() {
            Some("csv") => read_csv(path, &bytes()?),
            Some("npy") => {
                let bytes = bytes()?;
                if let Some((names, rows, columns)) = npy_records(&bytes).map_err(format)? {
                    return Ok(Table {
                        path: path.to_path_buf(),
                        names,
                        rows,
                        cells: Cells::Numbers(columns),
                    });
                }
                let (shape, values) = npy_values(&bytes).map_err(format)?;
                let (rows, cols) = match shape[..] {
                    [n] => (n, 1),
                    [n, k] => (n, k),
                    _ => {
                        return Err(format(format!(
                            "a 1-D or 2-D array, not of shape {shape:?}"
                        )));
                    }
                };
                let columns = (0..cols)
                    .map(|j| Ok((0..rows).map(|i| values[i * cols + j]).collect()))
                    .collect();
                Ok(Table {
                    path: path.to_path_buf(),
                    names: (0..cols).map(|j| j.to_string()).collect(),
                    rows,
                    cells: Cells::Numbers(columns),
                })
            }
            Some("npz") => read_npz(path, &bytes()?),
            _ => Err(format(
                "not a data file this reads: .csv, .npy or .npz (Parquet: convert it, see \
                 docs/guide.md)"
                    .into(),
            )),
        }
    }

    /// The index of column `name`, which the source asks for as its `role` column.
    fn column(&self, name: &str, role: &'static str) -> Result<usize, DataFileError> {
        self.names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| DataFileError::UnknownColumn {
                path: self.path.clone(),
                column: name.into(),
                role,
                available: list(&self.names),
            })
    }

    fn csv(&self) -> bool {
        matches!(self.cells, Cells::Text(_))
    }

    fn cell_error(&self, row: usize, col: usize, reason: String) -> DataFileError {
        DataFileError::Cell {
            path: self.path.clone(),
            row: row_ref(self.csv(), row),
            column: self.names[col].clone(),
            reason,
        }
    }

    /// The finite number in data row `row` of column `col`.
    fn number(&self, row: usize, col: usize) -> Result<f64, DataFileError> {
        let v = match &self.cells {
            Cells::Text(records) => {
                let text = records[row].get(col).unwrap_or("");
                if text.is_empty() {
                    return Err(self.cell_error(row, col, "empty (a value is missing)".into()));
                }
                text.parse::<f64>()
                    .map_err(|_| self.cell_error(row, col, format!("`{text}` is not a number")))?
            }
            Cells::Numbers(columns) => match &columns[col] {
                Ok(values) => values[row],
                Err(why) => {
                    return Err(DataFileError::Format {
                        path: self.path.clone(),
                        reason: format!("column `{}`: {why}", self.names[col]),
                    });
                }
            },
        };
        if !v.is_finite() {
            return Err(self.cell_error(row, col, format!("{v} (values must be finite)")));
        }
        Ok(v)
    }

    /// The episode key of data row `row` in column `col` (text as written, or the number).
    fn key(&self, row: usize, col: usize) -> Result<String, DataFileError> {
        match &self.cells {
            Cells::Text(records) => {
                let text = records[row].get(col).unwrap_or("");
                if text.is_empty() {
                    return Err(self.cell_error(row, col, "empty (the episode is missing)".into()));
                }
                Ok(text.to_string())
            }
            Cells::Numbers(_) => self.number(row, col).map(|v| v.to_string()),
        }
    }
}

/// At most 20 names, comma-separated.
fn list(names: &[String]) -> String {
    let mut s = names
        .iter()
        .take(20)
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > 20 {
        s.push_str(&format!(" and {} more", names.len() - 20));
    }
    s
}

fn read_csv(path: &Path, bytes: &[u8]) -> Result<Table, DataFileError> {
    let format = |reason: String| DataFileError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(bytes);
    let csv_error = |e: csv::Error| {
        let at = e
            .position()
            .map(|p| format!("line {}: ", p.line()))
            .unwrap_or_default();
        match e.kind() {
            csv::ErrorKind::UnequalLengths {
                expected_len, len, ..
            } => format(format!(
                "{at}{len} fields, the header has {expected_len} (every row needs a cell per \
                 column)"
            )),
            _ => format(format!("{at}not valid CSV: {e}")),
        }
    };
    let names: Vec<String> = reader
        .headers()
        .map_err(csv_error)?
        .iter()
        .map(str::to_string)
        .collect();
    if names.iter().all(String::is_empty) {
        return Err(format("no header line naming the columns".into()));
    }
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(format(format!("the header names column `{n}` twice")));
        }
    }
    let records = reader
        .records()
        .collect::<Result<Vec<_>, _>>()
        .map_err(csv_error)?;
    Ok(Table {
        path: path.to_path_buf(),
        names,
        rows: records.len(),
        cells: Cells::Text(records),
    })
}

fn read_npz(path: &Path, bytes: &[u8]) -> Result<Table, DataFileError> {
    let entries = crate::arrayfile::npz_entries(bytes).map_err(|e| DataFileError::Format {
        path: path.to_path_buf(),
        reason: format!("{e:#}"),
    })?;
    let (mut names, mut columns, mut rows) = (Vec::new(), Vec::new(), None::<(usize, String)>);
    for (name, npy) in entries {
        let arr = npy_values(&npy);
        let (shape, values) = match arr {
            Ok(a) => a,
            Err(why) => {
                names.push(name);
                columns.push(Err(why));
                continue;
            }
        };
        let (n, k) = match shape[..] {
            [n] => (n, None),
            [n, k] => (n, Some(k)),
            _ => {
                names.push(name);
                columns.push(Err(format!(
                    "shape {shape:?}: columns are 1-D or 2-D arrays"
                )));
                continue;
            }
        };
        match &rows {
            Some((r, first)) if *r != n => {
                return Err(DataFileError::Format {
                    path: path.to_path_buf(),
                    reason: format!("array `{name}` has {n} rows, array `{first}` {r}"),
                });
            }
            Some(_) => {}
            None => rows = Some((n, name.clone())),
        }
        match k {
            None => {
                names.push(name);
                columns.push(Ok(values));
            }
            Some(k) => {
                for j in 0..k {
                    names.push(format!("{name}[{j}]"));
                    columns.push(Ok((0..n).map(|i| values[i * k + j]).collect()));
                }
            }
        }
    }
    Ok(Table {
        path: path.to_path_buf(),
        names,
        rows: rows.map_or(0, |(r, _)| r),
        cells: Cells::Numbers(columns),
    })
}

/// The columns of a structured `.npy` (numpy's record array, e.g. `np.save(f,
/// df.to_records(index=False))`): one column per field, named by the field, or `None` when the
/// array is not structured. A field of another type than float64, float32, int64 or int32 is a
/// column that errors only when it is asked for.
#[allow(clippy::type_complexity)]
fn npy_records(
    bytes: &[u8],
) -> Result<Option<(Vec<String>, usize, Vec<Result<Vec<f64>, String>>)>, String> {
    let arr = npyz::NpyFile::new(bytes).map_err(|e| format!("not a .npy array: {e}"))?;
    let npyz::DType::Record(fields) = arr.dtype() else {
        return Ok(None);
    };
    let rows = match arr.shape() {
        [n] => *n as usize,
        shape => {
            return Err(format!(
                "a structured array of shape {shape:?}: it must be 1-D"
            ));
        }
    };
    let widths: Vec<usize> = fields
        .iter()
        .map(|f| f.dtype.num_bytes())
        .collect::<Option<_>>()
        .ok_or("a structured array with a field of variable size (object or string)")?;
    let record: usize = widths.iter().sum();
    let data = arr.into_inner();
    if data.len() < rows * record {
        return Err(format!(
            "{rows} records of {record} bytes need {} bytes of values, the file has {}",
            rows * record,
            data.len()
        ));
    }
    let (mut names, mut columns, mut offset) = (Vec::new(), Vec::new(), 0);
    for (field, width) in fields.iter().zip(&widths) {
        let at = |i: usize| &data[i * record + offset..i * record + offset + width];
        let decode = |f: fn(&[u8]) -> f64| -> Vec<f64> { (0..rows).map(|i| f(at(i))).collect() };
        let column = match &field.dtype {
            npyz::DType::Plain(ty) => match ty.to_string().as_str() {
                "<f8" => Ok(decode(|b| {
                    f64::from_le_bytes(b.try_into().expect("8 bytes"))
                })),
                "<f4" => Ok(decode(|b| {
                    f64::from(f32::from_le_bytes(b.try_into().expect("4 bytes")))
                })),
                "<i8" => Ok(decode(|b| {
                    i64::from_le_bytes(b.try_into().expect("8 bytes")) as f64
                })),
                "<i4" => Ok(decode(|b| {
                    f64::from(i32::from_le_bytes(b.try_into().expect("4 bytes")))
                })),
                other => Err(format!(
                    "field of dtype {other}: use float64, float32, int64 or int32"
                )),
            },
            _ => Err(
                "a field that is itself an array or a record: use one field per \
                      column"
                    .to_string(),
            ),
        };
        names.push(field.name.clone());
        columns.push(column);
        offset += width;
    }
    Ok(Some((names, rows, columns)))
}

/// A C-order `.npy` array of floats or integers, as `f64`s with its shape.
fn npy_values(bytes: &[u8]) -> Result<(Vec<usize>, Vec<f64>), String> {
    let arr = npyz::NpyFile::new(bytes).map_err(|e| format!("not a .npy array: {e}"))?;
    if arr.order() != npyz::Order::C {
        return Err("in Fortran order: save it in C (row-major) order".into());
    }
    let shape: Vec<usize> = arr.shape().iter().map(|&d| d as usize).collect();
    let descr = arr.dtype().descr();
    let err = |e: std::io::Error| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            let n: usize = shape.iter().product();
            format!(
                "truncated: the header says shape {shape:?} ({n} values of {}), the data ends \
                 before them",
                descr.trim_matches('\'')
            )
        } else {
            format!("reading the values: {e}")
        }
    };
    let values: Vec<f64> = match descr.as_str() {
        "'<f8'" => arr.into_vec::<f64>().map_err(err)?,
        "'<f4'" => arr
            .into_vec::<f32>()
            .map_err(err)?
            .into_iter()
            .map(f64::from)
            .collect(),
        "'<i8'" => arr
            .into_vec::<i64>()
            .map_err(err)?
            .into_iter()
            .map(|v| v as f64)
            .collect(),
        "'<i4'" => arr
            .into_vec::<i32>()
            .map_err(err)?
            .into_iter()
            .map(f64::from)
            .collect(),
        other => {
            return Err(format!(
                "dtype {other}: use float64, float32, int64 or int32"
            ));
        }
    };
    Ok((shape, values))
}

/// What a reader needs of the state columns: every row (training), or only each episode's
/// first (prediction from given initial states; later cells may be empty).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum States {
    /// Every row's state.
    All,
    /// Only the first row's state of each episode.
    Initial,
}

impl LogSource {
    /// Checks the settings themselves (names, numbers), before any file is read; errors name
    /// the field.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if self.state.is_empty() {
            return Err(("state", "need at least one state column".into()));
        }
        if self.action.is_empty() {
            return Err(("action", "need at least one action column".into()));
        }
        // Every column once, with the field that names it: an error points at the later use.
        let all: Vec<(&'static str, &String)> = (self.state.iter().map(|n| ("state", n)))
            .chain(self.action.iter().map(|n| ("action", n)))
            .chain(self.time.iter().map(|n| ("time", n)))
            .chain(self.episode.iter().map(|n| ("episode", n)))
            .collect();
        for (i, (field, n)) in all.iter().enumerate() {
            if n.trim().is_empty() {
                return Err((
                    field,
                    "an empty column name (two commas in a row, or one at the end?)".into(),
                ));
            }
            if let Some((first, _)) = all[..i].iter().find(|(_, m)| m == n) {
                let also = if first == field {
                    String::new()
                } else {
                    format!(" (also a {first} column)")
                };
                return Err((field, format!("column `{n}` is named twice{also}")));
            }
        }
        match (self.time.is_some(), self.dt) {
            (false, None) => {
                return Err((
                    "dt",
                    "without a time column, give the sampling interval (`--dt`)".into(),
                ));
            }
            (_, Some(dt)) if !(dt.is_finite() && dt > 0.0) => {
                return Err(("dt", format!("{dt}: must be finite and > 0")));
            }
            (true, Some(_)) => {
                return Err((
                    "dt",
                    "a time column gives each step its duration: drop dt".into(),
                ));
            }
            _ => {}
        }
        if let Some(g) = self.max_gap
            && !(g.is_finite() && g > 0.0)
        {
            return Err(("max_gap", format!("{g}: must be finite and > 0")));
        }
        if self.time.is_none() && self.max_gap.is_some() {
            return Err(("max_gap", "gaps need a time column".into()));
        }
        if !(self.held_out > 0.0 && self.held_out < 1.0) {
            return Err(("held_out", format!("{}: must be in (0, 1)", self.held_out)));
        }
        Ok(())
    }

    /// The files read, in order.
    pub fn files(&self) -> Result<Vec<PathBuf>, DataFileError> {
        let io = |source| DataFileError::Io {
            path: self.path.clone(),
            source,
        };
        if !self.path.is_dir() {
            std::fs::metadata(&self.path).map_err(io)?;
            return Ok(vec![self.path.clone()]);
        }
        let mut files = Vec::new();
        for entry in std::fs::read_dir(&self.path).map_err(io)? {
            let p = entry.map_err(io)?.path();
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if p.is_file() && matches!(ext.as_deref(), Some("csv" | "npy" | "npz")) {
                files.push(p);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(DataFileError::TooFew {
                path: self.path.clone(),
                reason: "no .csv, .npy or .npz file in this directory".into(),
            });
        }
        Ok(files)
    }

    /// Reads and validates every file: columns, cells, time order; then splits episodes at
    /// gaps.
    pub fn load(&self, states: States) -> Result<LoggedData, DataFileError> {
        let mut hasher_input = Vec::new();
        let mut episodes = Vec::new();
        for file in self.files()? {
            let bytes = std::fs::read(&file).map_err(|source| DataFileError::Io {
                path: file.clone(),
                source,
            })?;
            let name = file.file_name().map(|n| n.to_string_lossy().into_owned());
            hasher_input.extend(name.unwrap_or_default().as_bytes());
            hasher_input.push(0);
            hasher_input.extend((bytes.len() as u64).to_le_bytes());
            hasher_input.extend(&bytes);
            let table = Table::read(&file)?;
            episodes.extend(self.episodes_of(&table, states)?);
        }
        if episodes.iter().all(|e| e.states.is_empty()) {
            return Err(DataFileError::TooFew {
                path: self.path.clone(),
                reason: "no data rows (a header only?): nothing to fit or predict".into(),
            });
        }
        let timed = self.time.is_some();
        let dt = match self.dt {
            Some(dt) => dt,
            None => median_step(&episodes).ok_or_else(|| DataFileError::TooFew {
                path: self.path.clone(),
                reason: "no episode has two rows: no step to fit or predict".into(),
            })?,
        };
        if timed {
            let max_gap = self.max_gap.unwrap_or(GAP_FACTOR * dt);
            episodes = episodes
                .iter()
                .flat_map(|e| split_at_gaps(e, max_gap, self.state.len(), self.action.len()))
                .collect();
        }
        for e in &episodes {
            if let Some(j) = e.states[..self.state.len()].iter().position(|v| v.is_nan()) {
                return Err(DataFileError::Cell {
                    path: e.file.clone(),
                    row: e.row(0),
                    column: self.state[j].clone(),
                    reason: "the state is needed here: the step before is a gap, which starts a \
                             new episode (and prediction) from the logged state"
                        .into(),
                });
            }
        }
        Ok(LoggedData {
            episodes,
            digest: crate::arrayfile::sha256_hex(&hasher_input),
            dt,
            timed,
        })
    }

    /// The episodes of one file (before gap splitting), every cell used validated.
    fn episodes_of(&self, t: &Table, states: States) -> Result<Vec<Episode>, DataFileError> {
        let cols = |names: &[String], role| {
            names
                .iter()
                .map(|n| t.column(n, role))
                .collect::<Result<Vec<_>, _>>()
        };
        let (sc, ac) = (cols(&self.state, "state")?, cols(&self.action, "action")?);
        let tc = self
            .time
            .as_ref()
            .map(|n| t.column(n, "time"))
            .transpose()?;
        let ec = self
            .episode
            .as_ref()
            .map(|n| t.column(n, "episode"))
            .transpose()?;
        // Contiguous runs of one episode key.
        let mut bounds: Vec<(usize, usize)> = Vec::new();
        let mut seen: Vec<String> = Vec::new();
        let mut start = 0;
        if let Some(ec) = ec {
            let mut current: Option<String> = None;
            for r in 0..t.rows {
                let k = t.key(r, ec)?;
                if current.as_ref() != Some(&k) {
                    if seen.contains(&k) {
                        return Err(t.cell_error(
                            r,
                            ec,
                            format!(
                                "episode `{k}` again after other episodes (an episode's rows \
                                 must be consecutive)"
                            ),
                        ));
                    }
                    if r > 0 {
                        bounds.push((start, r));
                    }
                    start = r;
                    seen.push(k.clone());
                    current = Some(k);
                }
            }
        }
        if t.rows > start {
            bounds.push((start, t.rows));
        }
        let mut out = Vec::new();
        for (from, to) in bounds {
            let mut e = Episode {
                file: t.path.clone(),
                rows: from..to,
                csv: t.csv(),
                states: Vec::with_capacity((to - from) * sc.len()),
                actions: Vec::with_capacity((to - from) * ac.len()),
                times: tc.map(|_| Vec::with_capacity(to - from)),
            };
            for r in from..to {
                for &c in &sc {
                    // Given initial states only: a later row's state is used only where a gap
                    // starts a new episode (checked after the split), so it may be missing.
                    let v = match t.number(r, c) {
                        Ok(v) => v,
                        Err(_) if states == States::Initial && r != from => f64::NAN,
                        Err(e) => return Err(e),
                    };
                    e.states.push(v);
                }
                if r + 1 < to {
                    for &c in &ac {
                        e.actions.push(t.number(r, c)?);
                    }
                }
                if let (Some(c), Some(times)) = (tc, e.times.as_mut()) {
                    let time = t.number(r, c)?;
                    if let Some(&prev) = times.last()
                        && time <= prev
                    {
                        return Err(t.cell_error(
                            r,
                            c,
                            format!(
                                "time {time} is not after the previous row's {prev} (time must \
                                 increase within an episode; give an episode column if a new \
                                 episode starts here)"
                            ),
                        ));
                    }
                    times.push(time);
                }
            }
            out.push(e);
        }
        Ok(out)
    }
}

/// The median of every step of every episode (`None` without one).
fn median_step(episodes: &[Episode]) -> Option<f64> {
    let mut steps: Vec<f64> = episodes.iter().filter_map(Episode::dts).flatten().collect();
    if steps.is_empty() {
        return None;
    }
    steps.sort_by(f64::total_cmp);
    Some(steps[steps.len() / 2])
}

/// The pieces of `e` between steps longer than `max_gap`.
fn split_at_gaps(e: &Episode, max_gap: f64, s: usize, a: usize) -> Vec<Episode> {
    let Some(dts) = e.dts() else {
        return vec![e.clone()];
    };
    let mut out = Vec::new();
    let mut from = 0;
    for (k, &dt) in dts.iter().enumerate() {
        if dt > max_gap {
            out.push(e.cut(from, k, s, a));
            from = k + 1;
        }
    }
    out.push(e.cut(from, dts.len(), s, a));
    out
}

/// The episodes of logged data split into training and held-out ones.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// Training episodes.
    pub train: Vec<Episode>,
    /// Held-out episodes (evaluation).
    pub held_out: Vec<Episode>,
}

impl LoggedData {
    /// The last `fraction` of the episodes (at least one, and at least one left for
    /// training) are held out; a single episode is cut in time at `1 - fraction` of its rows.
    pub fn split(&self, fraction: f64, s: usize, a: usize) -> Split {
        let n = self.episodes.len();
        if n == 0 {
            // `LogSource::load` refuses data without rows; nothing to split.
            return Split {
                train: Vec::new(),
                held_out: Vec::new(),
            };
        }
        if n == 1 {
            let e = &self.episodes[0];
            let rows = e.len() + 1;
            let cut = ((rows as f64) * (1.0 - fraction)).round() as usize;
            let cut = cut.clamp(1, rows.saturating_sub(1).max(1));
            if rows < 3 {
                return Split {
                    train: vec![e.clone()],
                    held_out: Vec::new(),
                };
            }
            // Rows [0, cut) train, [cut, rows) held out: no state in both.
            return Split {
                train: vec![e.cut(0, cut - 1, s, a)],
                held_out: vec![e.cut(cut, rows - 1, s, a)],
            };
        }
        let held = ((n as f64) * fraction).round().clamp(1.0, (n - 1) as f64) as usize;
        Split {
            train: self.episodes[..n - held].to_vec(),
            held_out: self.episodes[n - held..].to_vec(),
        }
    }
}

/// The dataset of episodes (timed when `timed`); rewards are 0 (logs have none).
pub fn to_dataset(
    episodes: &[Episode],
    s: usize,
    a: usize,
    timed: bool,
) -> anyhow::Result<Dataset> {
    let mut data = Dataset::new(s, a);
    for e in episodes.iter().filter(|e| !e.is_empty()) {
        let r = Rollout {
            observations: e.states.clone(),
            actions: e.actions.clone(),
            rewards: vec![0.0; e.len()],
        };
        match e.dts().filter(|_| timed) {
            Some(dts) => data.push_timed(r, dts)?,
            None => data.push(r)?,
        }
    }
    Ok(data)
}

/// Checks that the training episodes hold at least one window of `window` steps; the error
/// names the source and the longest episode.
pub fn check_window(source: &Path, train: &[Episode], window: usize) -> Result<(), DataFileError> {
    let longest = train.iter().max_by_key(|e| e.len());
    let rows = longest.map_or(0, |e| e.len() + 1);
    match longest {
        Some(e) if e.len() >= window => Ok(()),
        _ => Err(DataFileError::TooFew {
            path: source.to_path_buf(),
            reason: format!(
                "a training window of {window} steps needs an episode of {} rows; the longest \
                 training episode has {rows} row{}{} (gaps and episode changes end episodes)",
                window + 1,
                if rows == 1 { "" } else { "s" },
                longest.map_or(String::new(), |e| format!(", {}", e.describe())),
            ),
        }),
    }
}

/// The held-out evaluation set: consecutive, non-overlapping sequences of `steps` steps from
/// the held-out episodes, in order, at most `sequences` of them (each from its true first
/// state); timed when the data are.
pub fn eval_set(
    source: &Path,
    split: &Split,
    s: usize,
    a: usize,
    steps: usize,
    sequences: usize,
) -> Result<EvalSet, DataFileError> {
    let mut pieces = Vec::new();
    'outer: for e in &split.held_out {
        let mut from = 0;
        while from + steps <= e.len() {
            if pieces.len() == sequences {
                break 'outer;
            }
            pieces.push(e.cut(from, from + steps, s, a));
            from += steps;
        }
    }
    let too_few = || DataFileError::TooFew {
        path: source.to_path_buf(),
        reason: format!(
            "no held-out episode has the {steps} transitions an evaluation sequence needs (the \
             longest has {}): lower the evaluation steps or hold out more",
            split.held_out.iter().map(Episode::len).max().unwrap_or(0)
        ),
    };
    if pieces.is_empty() {
        return Err(too_few());
    }
    let rollouts: Vec<Rollout> = pieces
        .iter()
        .map(|e| Rollout {
            observations: e.states.clone(),
            actions: e.actions.clone(),
            rewards: vec![0.0; e.len()],
        })
        .collect();
    let set = EvalSet::from_rollouts(&rollouts, s, a, steps).map_err(|_| too_few())?;
    let dts: Vec<Vec<f64>> = pieces.iter().filter_map(Episode::dts).collect();
    if dts.len() == pieces.len() {
        let refs: Vec<&[f64]> = dts.iter().map(Vec::as_slice).collect();
        return set
            .with_durations(&refs)
            .map_err(|e| DataFileError::TooFew {
                path: source.to_path_buf(),
                reason: e.to_string(),
            });
    }
    Ok(set)
}

/// Logged data as a run's spec records them: the source and the digest of the files read when
/// the run was set up, so that a run never resumes on other data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogRun {
    /// Where the data are and how to read them (the path absolute).
    pub source: LogSource,
    /// [`LoggedData::digest`] of the files when the run was set up.
    pub digest: String,
}

/// What a run trains and evaluates on, read from logged data.
#[derive(Clone, Debug, PartialEq)]
pub struct FitData {
    /// The training episodes (timed with a time column).
    pub train: Dataset,
    /// The held-out sequences.
    pub held_out: EvalSet,
    /// The nominal step (the model's `dt`).
    pub dt: f64,
}

impl LogRun {
    /// Reads `source` (validated), checks it holds a training `window` and an evaluation of
    /// `sequences x steps`, and returns the run's record of it with the data.
    pub fn read(
        mut source: LogSource,
        window: usize,
        steps: usize,
        sequences: usize,
    ) -> anyhow::Result<(LogRun, FitData)> {
        source.path = std::path::absolute(&source.path).map_err(|e| DataFileError::Io {
            path: source.path.clone(),
            source: e,
        })?;
        let data = source.load(States::All)?;
        let fit = fit_data(&source, &data, window, steps, sequences)?;
        Ok((
            LogRun {
                source,
                digest: data.digest,
            },
            fit,
        ))
    }

    /// Reads the data again (a run resumed or evaluated later), refusing files that changed.
    pub fn load(&self, window: usize, steps: usize, sequences: usize) -> anyhow::Result<FitData> {
        let data = self.source.load(States::All)?;
        if data.digest != self.digest {
            anyhow::bail!(
                "{}: the data changed since this run was set up (SHA-256 {} then, {} now): \
                 restore them, or fit the new data into another --out directory",
                self.source.path.display(),
                self.digest,
                data.digest
            );
        }
        fit_data(&self.source, &data, window, steps, sequences)
    }
}

fn fit_data(
    source: &LogSource,
    data: &LoggedData,
    window: usize,
    steps: usize,
    sequences: usize,
) -> anyhow::Result<FitData> {
    let (s, a) = (source.state.len(), source.action.len());
    let split = data.split(source.held_out, s, a);
    check_window(&source.path, &split.train, window)?;
    let held_out = eval_set(&source.path, &split, s, a, steps, sequences)?;
    let train = to_dataset(&split.train, s, a, data.timed)?;
    Ok(FitData {
        train,
        held_out,
        dt: data.dt,
    })
}

/// Open-loop predictions of logged episodes, aligned with the input's rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Predictions {
    /// State names.
    pub state: Vec<String>,
    /// The time column's name, if any.
    pub time: Option<String>,
    /// One row per input row: the file, its row, the episode (segment) index, the time and
    /// the predicted state (each episode's first row: its given state).
    pub rows: Vec<PredictedRow>,
}

/// One row of [`Predictions`].
#[derive(Clone, Debug, PartialEq)]
pub struct PredictedRow {
    /// The input file.
    pub file: PathBuf,
    /// The row in it.
    pub row: Row,
    /// The episode (0-based, in input order; a gap starts a new one).
    pub episode: usize,
    /// The row's time, with a time column.
    pub time: Option<f64>,
    /// The predicted state.
    pub state: Vec<f64>,
}

/// Predicts every episode of `source` open loop from its first row's state through its
/// actions (over each step's own duration with a time column). Later rows' state cells are
/// not read (they may be empty).
pub fn predict_episodes(
    model: &dyn dynode_dynamics::DynamicsModel,
    source: &LogSource,
) -> anyhow::Result<Predictions> {
    let data = source.load(States::Initial)?;
    let s = source.state.len();
    let mut rows = Vec::new();
    for (i, e) in data.episodes.iter().enumerate() {
        let start = e.states[..s].to_vec();
        let predicted = if e.is_empty() {
            Ok(Vec::new())
        } else if let Some(dts) = e.dts() {
            model.rollout_timed(&start, &e.actions, &dts, 1)
        } else {
            model.rollout(&start, &e.actions, 1)
        }
        .map_err(|err| anyhow::anyhow!("predicting episode {i}, {}: {err}", e.describe()))?;
        for r in 0..e.rows.len() {
            let state = if r == 0 {
                start.clone()
            } else {
                predicted[(r - 1) * s..r * s].to_vec()
            };
            rows.push(PredictedRow {
                file: e.file.clone(),
                row: e.row(r),
                episode: i,
                time: e.times.as_ref().map(|t| t[r]),
                state,
            });
        }
    }
    Ok(Predictions {
        state: source.state.clone(),
        time: source.time.clone(),
        rows,
    })
}

impl Predictions {
    /// CSV: `file,row,episode[,TIME],STATE...` (the row as `line N` or `row N`); floats in
    /// Rust's shortest round-trip form.
    pub fn to_csv(&self) -> anyhow::Result<Vec<u8>> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let mut header = vec!["file".to_string(), "row".into(), "episode".into()];
        header.extend(self.time.iter().cloned());
        header.extend(self.state.iter().cloned());
        w.write_record(&header)?;
        for r in &self.rows {
            let mut rec = vec![
                r.file.display().to_string(),
                r.row.to_string(),
                r.episode.to_string(),
            ];
            rec.extend(r.time.map(|t| t.to_string()));
            rec.extend(r.state.iter().map(f64::to_string));
            w.write_record(&rec)?;
        }
        w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// `.npy`: the predicted states, `float64 [rows, state]`, in input row order.
    pub fn to_npy(&self) -> anyhow::Result<Vec<u8>> {
        let shape = [self.rows.len() as u64, self.state.len() as u64];
        let values: Vec<f64> = self
            .rows
            .iter()
            .flat_map(|r| r.state.iter().copied())
            .collect();
        let mut out = Vec::new();
        crate::arrayfile::write_npy(&mut out, &shape, &values)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::scratch;

    fn source(path: &Path) -> LogSource {
        LogSource {
            path: path.to_path_buf(),
            state: vec!["x".into(), "v".into()],
            action: vec!["u".into()],
            time: Some("t".into()),
            episode: None,
            dt: None,
            max_gap: None,
            held_out: 0.2,
        }
    }

    /// The error of reading `csv` (written to a file of `name`) with the standard columns.
    fn error_of(name: &str, csv: &str) -> String {
        let dir = scratch(name);
        let dir = dir.path();
        let path = dir.join(format!("{name}.csv"));
        std::fs::write(&path, csv).unwrap();
        let e = source(&path).load(States::All).unwrap_err().to_string();
        assert!(e.contains(&format!("{name}.csv")), "names the file: {e}");
        e
    }

    #[test]
    fn each_bad_cell_is_named_by_file_line_and_column() {
        let head = "t,x,v,u,notes\n0,0,0,0,ok\n";
        let e = error_of("text", &format!("{head}0.1,abc,0,0,ok\n"));
        assert!(
            e.contains("line 3, column `x`: `abc` is not a number"),
            "{e}"
        );
        let e = error_of("empty", &format!("{head}0.1,1,,0,ok\n"));
        assert!(e.contains("line 3, column `v`: empty"), "{e}");
        let e = error_of("nan", &format!("{head}0.1,1,1,NaN,ok\n0.2,1,1,0,ok\n"));
        assert!(
            e.contains("line 3, column `u`: NaN (values must be finite)"),
            "{e}"
        );
        let e = error_of("inf", &format!("{head}0.1,1,1,0,ok\n0.2,inf,1,0,ok\n"));
        assert!(e.contains("line 4, column `x`: inf"), "{e}");
        let e = error_of("time", &format!("{head}0.1,1,1,0,ok\n0.1,1,1,0,ok\n"));
        assert!(
            e.contains("line 4, column `t`: time 0.1 is not after"),
            "{e}"
        );
        let e = error_of("fields", &format!("{head}0.1,1,1\n"));
        assert!(e.contains("line 3: 3 fields, the header has 5"), "{e}");
        let e = error_of("missing", "t,x,u\n0,0,0\n");
        assert!(
            e.contains("no column `v` (the state column asked for); the file has: `t`, `x`, `u`"),
            "{e}"
        );
        let e = error_of("twice", "t,x,x,v,u\n0,0,0,0,0\n");
        assert!(e.contains("names column `x` twice"), "{e}");
        // A column not asked for may hold anything.
        let dir = scratch("ok");
        let dir = dir.path();
        let path = dir.join("ok.csv");
        std::fs::write(&path, format!("{head}0.1,1,1,0,text here\n")).unwrap();
        assert_eq!(source(&path).load(States::All).unwrap().episodes.len(), 1);
        // Nor is the action of an episode's last row read (no transition follows it): loggers
        // leave it empty or NaN, and it is accepted and never used.
        for last in ["", "NaN"] {
            std::fs::write(&path, format!("{head}0.1,1,1,0.5,ok\n0.2,2,1,{last},ok\n")).unwrap();
            let data = source(&path).load(States::All).unwrap();
            assert_eq!(data.episodes.len(), 1);
            assert_eq!(data.episodes[0].actions, [0.0, 0.5], "{last:?}");
        }
    }

    #[test]
    fn episodes_come_from_a_column_files_and_gaps() {
        let dir = scratch("episodes");
        let dir = dir.path();
        let mut csv = String::from("ep,t,x,v,u\n");
        for (ep, t0) in [("a", 0.0), ("b", 5.0)] {
            for k in 0..6 {
                // A 1 s gap after the third row of episode b.
                let t = t0 + 0.1 * k as f64 + if ep == "b" && k >= 3 { 1.0 } else { 0.0 };
                csv.push_str(&format!("{ep},{t},{k},0,0.5\n"));
            }
        }
        std::fs::write(dir.join("1.csv"), &csv).unwrap();
        std::fs::write(dir.join("2.csv"), "ep,t,x,v,u\nz,0,0,0,0\nz,0.1,1,0,0\n").unwrap();
        std::fs::write(dir.join("readme.txt"), "not data").unwrap();
        let mut src = source(dir);
        src.episode = Some("ep".into());
        let data = src.load(States::All).unwrap();
        let lens: Vec<usize> = data.episodes.iter().map(Episode::len).collect();
        // a: 6 rows; b: 3 + 3 rows (split at the gap); the second file's z: 2 rows.
        assert_eq!(lens, [5, 2, 2, 1]);
        assert!(data.timed);
        assert!((data.dt - 0.1).abs() < 1e-9, "median step {}", data.dt);
        assert_eq!(data.episodes[2].row(0), Row::Line(11));
        // A repeated episode after another is an error naming its line.
        std::fs::write(
            dir.join("2.csv"),
            "ep,t,x,v,u\nz,0,0,0,0\ny,0,1,0,0\nz,1,0,0,0\n",
        )
        .unwrap();
        let e = src.load(States::All).unwrap_err().to_string();
        assert!(
            e.contains("2.csv: line 4, column `ep`: episode `z` again"),
            "{e}"
        );
    }

    #[test]
    fn too_few_rows_for_the_window_or_the_evaluation_is_an_error() {
        let dir = scratch("few");
        let dir = dir.path();
        let path = dir.join("few.csv");
        let rows: String = (0..10)
            .map(|k| format!("{},{k},0,0\n", 0.1 * k as f64))
            .collect();
        std::fs::write(&path, format!("t,x,v,u\n{rows}")).unwrap();
        let e = LogRun::read(source(&path), 20, 2, 1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("few.csv: a training window of 20 steps needs an episode of 21 rows"),
            "{e}"
        );
        assert!(e.contains("(line 2 to line 9)"), "{e}");
        let e = LogRun::read(source(&path), 2, 5, 1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no held-out episode has the 5 transitions"),
            "{e}"
        );
        let (_, fit) = LogRun::read(source(&path), 2, 1, 10).unwrap();
        // Rows 0..8 train, 8..10 held out (one sequence of one step).
        assert_eq!((fit.train.transitions(), fit.held_out.sequences), (7, 1));
        assert!(fit.train.is_timed() && !fit.held_out.dts.is_empty());

        // A file with a header and no rows is an error naming it, whether the step comes from
        // a time column or from `dt` (this used to panic in the split).
        std::fs::write(&path, "t,x,v,u\n").unwrap();
        let mut untimed = source(&path);
        untimed.time = None;
        untimed.dt = Some(0.1);
        for src in [source(&path), untimed] {
            let e = LogRun::read(src, 2, 1, 1).unwrap_err().to_string();
            assert!(e.contains("few.csv: no data rows"), "{e}");
        }
    }

    #[test]
    fn npz_and_npy_columns_are_read_by_name_with_rows_as_indices() {
        let dir = scratch("arrays");
        let dir = dir.path();
        let n = 12;
        let mut x: Vec<f64> = (0..n).map(|k| k as f64).collect();
        let t: Vec<f64> = (0..n).map(|k| 0.05 * k as f64).collect();
        let u: Vec<f32> = vec![0.5; n];
        let sv: Vec<f64> = vec![0.0; 2 * n];
        let encode = |x: &[f64]| {
            let mut a = Arrays::new();
            a.push_values("t".into(), vec![n], t.clone()).unwrap();
            a.push_values("x".into(), vec![n], x.to_vec()).unwrap();
            a.push_values("u".into(), vec![n], u.clone()).unwrap();
            a.push_values("s".into(), vec![n, 2], sv.clone()).unwrap();
            crate::arrayfile::ArrayFormat::Npz
                .encode(&a.into_vec())
                .unwrap()
        };
        use dynode_autodiff::Arrays;
        let path = dir.join("log.npz");
        std::fs::write(&path, encode(&x)).unwrap();
        let mut src = source(&path);
        src.state = vec!["x".into(), "s[1]".into()];
        let data = src.load(States::All).unwrap();
        assert_eq!(data.episodes[0].len(), n - 1);
        assert_eq!(data.episodes[0].actions[0], 0.5);
        x[5] = f64::NAN;
        std::fs::write(&path, encode(&x)).unwrap();
        let e = src.load(States::All).unwrap_err().to_string();
        assert!(e.contains("log.npz: row 5, column `x`: NaN"), "{e}");
        src.state = vec!["y".into()];
        let e = src.load(States::All).unwrap_err().to_string();
        assert!(
            e.contains("no column `y`") && e.contains("`s[0]`, `s[1]`"),
            "{e}"
        );
        // A 2-D .npy: columns 0, 1, ...
        let npy = dir.join("log.npy");
        let mut bytes = Vec::new();
        let m: Vec<f64> = (0..n)
            .flat_map(|k| [0.1 * k as f64, k as f64, 0.0, 1.0])
            .collect();
        crate::arrayfile::write_npy(&mut bytes, &[n as u64, 4], &m).unwrap();
        std::fs::write(&npy, bytes).unwrap();
        let src = LogSource {
            path: npy,
            state: vec!["1".into(), "2".into()],
            action: vec!["3".into()],
            time: Some("0".into()),
            ..source(&path)
        };
        assert_eq!(src.load(States::All).unwrap().episodes[0].len(), n - 1);
        // Cut short inside the values: the message gives the shape the header promised.
        let mut short = std::fs::read(&src.path).unwrap();
        short.truncate(short.len() - 5);
        std::fs::write(&src.path, short).unwrap();
        let e = src.load(States::All).unwrap_err().to_string();
        assert!(
            e.contains("truncated: the header says shape [12, 4] (48 values of <f8)"),
            "{e}"
        );
    }

    /// `np.savez_compressed` writes its arrays deflated: read like `np.savez`'s stored ones.
    #[test]
    fn deflated_npz_reads_like_a_stored_one() {
        use std::io::Write as _;
        let dir = scratch("deflated");
        let n = 12;
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        for (name, values) in [
            ("t", (0..n).map(|k| 0.05 * k as f64).collect::<Vec<_>>()),
            ("x", (0..n).map(|k| k as f64).collect()),
            ("v", vec![1.0; n]),
            ("u", vec![0.5; n]),
        ] {
            zip.start_file(format!("{name}.npy"), options).unwrap();
            let mut npy = Vec::new();
            crate::arrayfile::write_npy(&mut npy, &[n as u64], &values).unwrap();
            zip.write_all(&npy).unwrap();
        }
        let bytes = zip.finish().unwrap().into_inner();
        let mut archive = zip::ZipArchive::new(std::io::Cursor::new(&bytes[..])).unwrap();
        let method = archive.by_index(0).unwrap().compression();
        assert_eq!(method, zip::CompressionMethod::Deflated);
        let path = dir.path().join("log.npz");
        std::fs::write(&path, bytes).unwrap();
        let data = source(&path).load(States::All).unwrap();
        assert_eq!(data.episodes[0].len(), n - 1);
        assert_eq!(data.episodes[0].actions[0], 0.5);
    }

    /// A structured `.npy` as numpy writes it (`np.save` of a record array): fields `t` (f8),
    /// `x` (f4), `v` (i8), `u` (f8), `name` (a 3-byte string), `n` rows.
    fn record_npy(n: usize, x5: f32) -> Vec<u8> {
        let header = format!(
            "{{'descr': [('t', '<f8'), ('x', '<f4'), ('v', '<i8'), ('u', '<f8'), ('name', \
             '|S3')], 'fortran_order': False, 'shape': ({n},), }}"
        );
        let mut header = header.into_bytes();
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(b' ');
        }
        header.push(b'\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend((header.len() as u16).to_le_bytes());
        bytes.extend(header);
        for k in 0..n {
            bytes.extend((0.05 * k as f64).to_le_bytes());
            bytes.extend((if k == 5 { x5 } else { k as f32 }).to_le_bytes());
            bytes.extend((-(k as i64)).to_le_bytes());
            bytes.extend(0.5f64.to_le_bytes());
            bytes.extend(*b"abc");
        }
        bytes
    }

    #[test]
    fn structured_npy_fields_are_columns_by_name() {
        let dir = scratch("records");
        let dir = dir.path();
        let path = dir.join("log.npy");
        let n = 10;
        std::fs::write(&path, record_npy(n, 5.0)).unwrap();
        let data = source(&path).load(States::All).unwrap();
        let e = &data.episodes[0];
        assert_eq!(e.len(), n - 1);
        assert_eq!(e.states[2 * 3..2 * 3 + 2], [3.0, -3.0]);
        assert_eq!(e.actions[0], 0.5);
        // A bad value is named by row and field; a string field only when asked for.
        std::fs::write(&path, record_npy(n, f32::INFINITY)).unwrap();
        let err = source(&path).load(States::All).unwrap_err().to_string();
        assert!(err.contains("log.npy: row 5, column `x`"), "{err}");
        std::fs::write(&path, record_npy(n, 5.0)).unwrap();
        let mut src = source(&path);
        src.action = vec!["name".into()];
        let err = src.load(States::All).unwrap_err().to_string();
        assert!(err.contains("`name`") && err.contains("|S3"), "{err}");
        // Records cut short are a format error, not a panic.
        let mut short = record_npy(n, 5.0);
        short.truncate(short.len() - 7);
        std::fs::write(&path, short).unwrap();
        let err = source(&path).load(States::All).unwrap_err().to_string();
        assert!(err.contains("log.npy") && err.contains("bytes"), "{err}");
    }

    #[test]
    fn settings_are_checked_before_reading() {
        let mut s = source(Path::new("x.csv"));
        s.time = None;
        assert_eq!(s.check().unwrap_err().0, "dt");
        s.dt = Some(0.05);
        s.check().unwrap();
        s.action = vec!["x".into()];
        let (field, why) = s.check().unwrap_err();
        assert_eq!(field, "action");
        assert!(
            why.contains("`x` is named twice (also a state column)"),
            "{why}"
        );
        s.action = vec!["u".into()];
        s.episode = Some("u".into());
        assert_eq!(s.check().unwrap_err().0, "episode");
        s.episode = None;
        s.state = vec!["x".into(), String::new()];
        let (field, why) = s.check().unwrap_err();
        assert_eq!(field, "state");
        assert!(why.contains("empty column name"), "{why}");
        let e = source(Path::new("/nonexistent/x.csv"))
            .load(States::All)
            .unwrap_err();
        assert!(
            e.to_string().contains("/nonexistent/x.csv: cannot read"),
            "{e}"
        );
    }
}
