//! The run directory and the files written into it: the effective `config.toml`, `checkpoint.json`,
//! `front.csv`/`front.json` ([`front`]), `policy.json` ([`policy`]), `history.csv` ([`history`]),
//! `run.json` ([`run_info`]) and `pareto.svg` ([`pareto`]). Every file is written atomically (a temporary
//! file renamed over the target), so a reader or a crash never sees half a file.

pub mod front;
pub mod history;
pub mod pareto;
pub mod policy;
pub mod run_info;

use std::path::{Path, PathBuf};

/// An I/O or encoding failure on a named file.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Reading, writing or renaming failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A JSON file could not be encoded or decoded.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: String,
        /// The serde_json error.
        source: serde_json::Error,
    },
    /// The Pareto plot could not be drawn.
    #[error("{path}: cannot draw the plot: {message}")]
    Plot {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// The directory of one run (default `runs/<env>-<seed>`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    /// Its path.
    pub path: PathBuf,
}

impl RunDir {
    /// A run directory at `path` (not created until [`RunDir::create`]).
    pub fn new(path: impl Into<PathBuf>) -> RunDir {
        RunDir { path: path.into() }
    }

    /// The default directory of a run: `runs/<env>-<seed>`.
    pub fn default_for(env_id: &str, seed: u64) -> RunDir {
        RunDir::new(Path::new("runs").join(format!("{env_id}-{seed}")))
    }

    /// Creates the directory (and its parents).
    pub fn create(&self) -> Result<(), OutputError> {
        std::fs::create_dir_all(&self.path).map_err(|source| OutputError::Io {
            path: self.path.display().to_string(),
            source,
        })
    }

    /// The path of `name` inside the directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Atomically writes `bytes` to `name` inside the directory.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<(), OutputError> {
        write_atomic(&self.file(name), bytes)
    }

    /// Atomically writes `value` as pretty JSON (with a final newline) to `name`.
    pub fn write_json<T: serde::Serialize>(&self, name: &str, value: &T) -> Result<(), OutputError> {
        let path = self.file(name);
        let mut text = serde_json::to_vec_pretty(value).map_err(|source| OutputError::Json {
            path: path.display().to_string(),
            source,
        })?;
        text.push(b'\n');
        write_atomic(&path, &text)
    }

    /// Reads and decodes the JSON file `name`.
    pub fn read_json<T: serde::de::DeserializeOwned>(&self, name: &str) -> Result<T, OutputError> {
        read_json(&self.file(name))
    }
}

/// Reads and decodes a JSON file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, OutputError> {
    let bytes = std::fs::read(path).map_err(|source| OutputError::Io {
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|source| OutputError::Json {
        path: path.display().to_string(),
        source,
    })
}

/// Writes `bytes` to a temporary file beside `path`, syncs it, then renames it over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    use std::io::Write;
    let io = |p: &Path, source| OutputError::Io {
        path: p.display().to_string(),
        source,
    };
    let mut tmp_name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| io(&tmp, e))?;
    f.sync_all().map_err(|e| io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

/// One CSV field, quoted when it holds a comma, a quote or a line break (RFC 4180).
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
