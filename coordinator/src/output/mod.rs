//! The run directory and the files written into it: the effective `config.toml`, `checkpoint.json`,
//! `front.csv`/`front.json` ([`front`]), `policy.json` ([`policy`]), `history.csv` ([`history`]),
//! `run.json` ([`run_info`]) and `pareto.svg` ([`pareto`]). Every file is written atomically (a temporary
//! file renamed over the target), so a reader or a crash never sees half a file.

pub mod front;
pub mod history;
pub mod pareto;
pub mod policy;
pub mod report;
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

/// A deferred set of files: computed (e.g. serialised) on the writer thread, so the engine only pays for
/// a cheap copy of its state.
pub type FileJob = Box<dyn FnOnce() -> Result<Vec<PendingFile>, OutputError> + Send>;

/// What the engine and the writer thread share.
#[derive(Default)]
struct WriterSlot {
    /// The newest set not yet started; a newer submission replaces it (only the latest state matters).
    next: Option<FileJob>,
    /// The writer is writing a set.
    busy: bool,
    /// The first error, reported by the next `submit` or `wait`.
    error: Option<OutputError>,
    /// No more submissions: the thread ends once `next` is empty.
    closed: bool,
}

/// Writes per-generation files (checkpoint, history) atomically on a helper thread, so that
/// serialisation and fsync overlap with the next generation's simulation instead of delaying it.
///
/// Submissions coalesce: if a set has not started when a newer one arrives, only the newer one is
/// written, so the engine never waits for the disk and the files on disk are never older than the set
/// being written. [`BackgroundWriter::wait`] returns once the latest submission is on disk.
pub struct BackgroundWriter {
    /// The shared slot and its condition variable (signalled on every change).
    shared: std::sync::Arc<(std::sync::Mutex<WriterSlot>, std::sync::Condvar)>,
    /// The helper thread.
    handle: Option<std::thread::JoinHandle<()>>,
}

impl BackgroundWriter {
    /// Starts the helper thread.
    pub fn new() -> BackgroundWriter {
        let shared = std::sync::Arc::new((std::sync::Mutex::new(WriterSlot::default()), std::sync::Condvar::new()));
        let theirs = shared.clone();
        let handle = std::thread::Builder::new()
            .name("gprl-writer".into())
            .spawn(move || {
                let (lock, cv) = &*theirs;
                loop {
                    let job = {
                        let Ok(mut slot) = lock.lock() else { return };
                        loop {
                            if let Some(job) = slot.next.take() {
                                slot.busy = true;
                                break job;
                            }
                            if slot.closed {
                                return;
                            }
                            slot = match cv.wait(slot) {
                                Ok(s) => s,
                                Err(_) => return,
                            };
                        }
                    };
                    let result = job().and_then(|files| {
                        files
                            .iter()
                            .try_for_each(|f| write_atomic_with(&f.path, &f.bytes, f.sync))
                    });
                    let Ok(mut slot) = lock.lock() else { return };
                    slot.busy = false;
                    if let Err(e) = result {
                        slot.error.get_or_insert(e);
                    }
                    cv.notify_all();
                }
            })
            .expect("spawning the file writer thread");
        BackgroundWriter {
            shared,
            handle: Some(handle),
        }
    }

    /// Queues `job`, replacing a queued set that has not started; returns an earlier write's error.
    pub fn submit(&mut self, job: FileJob) -> Result<(), OutputError> {
        let (lock, cv) = &*self.shared;
        let mut slot = lock.lock().map_err(|_| writer_gone())?;
        if let Some(e) = slot.error.take() {
            return Err(e);
        }
        slot.next = Some(job);
        cv.notify_all();
        Ok(())
    }

    /// Waits until the latest submission is on disk; returns the first write error, if any.
    pub fn wait(&mut self) -> Result<(), OutputError> {
        let (lock, cv) = &*self.shared;
        let mut slot = lock.lock().map_err(|_| writer_gone())?;
        while slot.next.is_some() || slot.busy {
            slot = cv.wait(slot).map_err(|_| writer_gone())?;
        }
        match slot.error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// The error for a writer thread that panicked.
fn writer_gone() -> OutputError {
    OutputError::Io {
        path: String::new(),
        error: std::io::Error::other("the file writer thread has stopped"),
    }
}

impl Default for BackgroundWriter {
    fn default() -> BackgroundWriter {
        BackgroundWriter::new()
    }
}

impl Drop for BackgroundWriter {
    fn drop(&mut self) {
        // Write what was queued, then let the thread end.
        if let Ok(mut slot) = self.shared.0.lock() {
            slot.closed = true;
            self.shared.1.notify_all();
        }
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
