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
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A JSON file could not be encoded or decoded.
    #[error("{path}: {error}")]
    Json {
        /// The file.
        path: String,
        /// The serde_json error.
        error: serde_json::Error,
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
        std::fs::create_dir_all(&self.path).map_err(|error| OutputError::Io {
            path: self.path.display().to_string(),
            error,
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
        let mut text = serde_json::to_vec_pretty(value).map_err(|error| OutputError::Json {
            path: path.display().to_string(),
            error,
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
    let bytes = std::fs::read(path).map_err(|error| OutputError::Io {
        path: path.display().to_string(),
        error,
    })?;
    serde_json::from_slice(&bytes).map_err(|error| OutputError::Json {
        path: path.display().to_string(),
        error,
    })
}

/// Writes `bytes` to a temporary file beside `path`, syncs it, then renames it over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    write_atomic_with(path, bytes, true)
}

/// As [`write_atomic`]; `sync` chooses whether the data is flushed to the device before the rename (the
/// rename alone is atomic for readers and process crashes; the flush also covers power loss).
pub fn write_atomic_with(path: &Path, bytes: &[u8], sync: bool) -> Result<(), OutputError> {
    use std::io::Write;
    let io = |p: &Path, error| OutputError::Io {
        path: p.display().to_string(),
        error,
    };
    let mut tmp_name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| io(&tmp, e))?;
    if sync {
        f.sync_all().map_err(|e| io(&tmp, e))?;
    }
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

/// A file for [`BackgroundWriter`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PendingFile {
    /// Where it goes.
    pub path: PathBuf,
    /// Its contents.
    pub bytes: Vec<u8>,
    /// Whether to flush it to the device before the rename (see [`write_atomic_with`]).
    pub sync: bool,
}

/// Writes files atomically on a helper thread, one set at a time and in order, so that per-generation
/// checkpoints (and their fsync) overlap with the next generation's simulation instead of delaying it.
pub struct BackgroundWriter {
    /// Sends a set of (path, bytes) to write.
    tx: Option<std::sync::mpsc::SyncSender<Vec<PendingFile>>>,
    /// The outcome of each set, in order.
    done: std::sync::mpsc::Receiver<Result<(), OutputError>>,
    /// Whether a set is being written.
    pending: bool,
    /// The helper thread.
    handle: Option<std::thread::JoinHandle<()>>,
}

impl BackgroundWriter {
    /// Starts the helper thread.
    pub fn new() -> BackgroundWriter {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<PendingFile>>(1);
        let (done_tx, done) = std::sync::mpsc::channel();
        let handle = std::thread::Builder::new()
            .name("gprl-writer".into())
            .spawn(move || {
                for files in rx {
                    let result = files
                        .iter()
                        .try_for_each(|f| write_atomic_with(&f.path, &f.bytes, f.sync));
                    if done_tx.send(result).is_err() {
                        break;
                    }
                }
            })
            .expect("spawning the file writer thread");
        BackgroundWriter {
            tx: Some(tx),
            done,
            pending: false,
            handle: Some(handle),
        }
    }

    /// Waits for the previous set (returning its error, if any), then queues `files`.
    pub fn submit(&mut self, files: Vec<PendingFile>) -> Result<(), OutputError> {
        self.wait()?;
        let lost = |files: &[PendingFile]| OutputError::Io {
            path: files.first().map(|f| f.path.display().to_string()).unwrap_or_default(),
            error: std::io::Error::other("the file writer thread has stopped"),
        };
        let tx = self.tx.as_ref().ok_or_else(|| lost(&files))?;
        tx.send(files).map_err(|e| lost(&e.0))?;
        self.pending = true;
        Ok(())
    }

    /// Waits until everything queued is on disk, returning the error of the last set, if any.
    pub fn wait(&mut self) -> Result<(), OutputError> {
        if !self.pending {
            return Ok(());
        }
        self.pending = false;
        self.done.recv().unwrap_or_else(|_| {
            Err(OutputError::Io {
                path: String::new(),
                error: std::io::Error::other("the file writer thread has stopped"),
            })
        })
    }
}

impl Default for BackgroundWriter {
    fn default() -> BackgroundWriter {
        BackgroundWriter::new()
    }
}

impl Drop for BackgroundWriter {
    fn drop(&mut self) {
        // Finish what was queued: closing the channel ends the thread after its last set.
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// One CSV field, quoted when it holds a comma, a quote or a line break (RFC 4180).
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
