//! The run directory and the files written into it: the effective `config.toml`, `checkpoint.json`,
//! `front.csv`/`front.json` ([`front`]), `policy.json` ([`policy`]), `history.csv` ([`history`]),
//! `run.json` ([`run_info`]) and `pareto.svg` ([`pareto`]). Every file is written atomically (a temporary
//! file renamed over the target, and removed again when the write fails), so a reader or a crash never sees
//! half a file and a failed write (a full disk) leaves no `*.tmp` behind. A process that writes a run holds the
//! directory's lock ([`lock`]), so two processes never write one run. Only the TensorBoard log in `tb/`
//! ([`tensorboard`]) is appended to instead, while the run goes on, as TensorBoard's reader expects.

pub mod archive;
pub mod checkpoint;
pub mod front;
pub mod front_check;
pub mod history;
pub mod lock;
pub mod pareto;
pub mod policy;
pub mod report;
pub mod run_info;
pub mod tensorboard;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use lock::RunLock;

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
    /// Another process holds the run directory's lock.
    #[error(
        "{path} is in use by another gprl ({holder}; lock file {path}/{}): wait for it to finish or stop it, or \
         choose another directory",
        lock::LOCK_FILE
    )]
    InUse {
        /// The run directory.
        path: String,
        /// Who holds it, as its lock file says (`pid 1234 on host h`).
        holder: String,
    },
    /// A value that the file cannot hold faithfully (e.g. a non-finite number, which JSON writes as `null`).
    #[error("{path}: refusing to write it: {problem}")]
    Unwritable {
        /// The file.
        path: String,
        /// What is wrong with the value.
        problem: String,
    },
}

/// The directory of one run (default `runs/<env>-<seed>`), possibly with its lock held.
#[derive(Clone, Debug)]
pub struct RunDir {
    /// Its path.
    pub path: PathBuf,
    /// The directory's lock, when this value (or a clone it was made from) holds it; released when the last
    /// clone goes (the writer thread holds one while it writes).
    lock: Option<Arc<RunLock>>,
}

/// Two run directories are the same directory by path, whether or not either holds the lock.
impl PartialEq for RunDir {
    fn eq(&self, other: &RunDir) -> bool {
        self.path == other.path
    }
}

impl Eq for RunDir {}

impl RunDir {
    /// A run directory at `path` (not created until [`RunDir::create`]), its lock not held.
    pub fn new(path: impl Into<PathBuf>) -> RunDir {
        RunDir {
            path: path.into(),
            lock: None,
        }
    }

    /// This directory with its lock held (see [`lock`]): a clone of `self` if it already holds it, else the lock
    /// is taken, creating the directory first when `create` is set (without it, a missing directory is an
    /// error). Fails with [`OutputError::InUse`], naming the holder, when another process holds it.
    pub fn locked(&self, create: bool) -> Result<RunDir, OutputError> {
        if self.lock.is_some() {
            return Ok(self.clone());
        }
        Ok(RunDir {
            path: self.path.clone(),
            lock: Some(Arc::new(RunLock::acquire(&self.path, create)?)),
        })
    }

    /// Whether this value holds the directory's lock.
    pub fn is_locked(&self) -> bool {
        self.lock.is_some()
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

/// The temporary file [`write_atomic`] writes beside `path` before renaming it over `path`.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut tmp_name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    tmp_name.push(".tmp");
    path.with_file_name(tmp_name)
}

/// As [`write_atomic`]; `sync` chooses whether the data is flushed to the device before the rename (the
/// rename alone is atomic for readers and process crashes; the flush also covers power loss). On failure the
/// temporary file is removed: a full disk must not leave a partial `checkpoint.json.tmp` beside the intact
/// checkpoint.
pub fn write_atomic_with(path: &Path, bytes: &[u8], sync: bool) -> Result<(), OutputError> {
    use std::io::Write;
    let io = |p: &Path, error| OutputError::Io {
        path: p.display().to_string(),
        error,
    };
    let tmp = temp_path(path);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
        f.write_all(bytes).map_err(|e| io(&tmp, e))?;
        if sync {
            f.sync_all().map_err(|e| io(&tmp, e))?;
        }
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| io(path, e))
    })();
    if written.is_err() {
        // Best effort: the error that matters is the write's; a file that cannot be removed is named by it.
        let _ = std::fs::remove_file(&tmp);
    }
    written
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
    /// Run once `next` is on disk (dropped with it when a newer set replaces it).
    next_done: Option<Box<dyn FnOnce() + Send>>,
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
    /// Run once the next submission is on disk ([`BackgroundWriter::then`]).
    then: Option<Box<dyn FnOnce() + Send>>,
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
                                break (job, slot.next_done.take());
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
                    let (job, done) = job;
                    let result = job().and_then(|files| {
                        files
                            .iter()
                            .try_for_each(|f| write_atomic_with(&f.path, &f.bytes, f.sync))
                    });
                    if let (Ok(()), Some(done)) = (&result, done) {
                        done();
                    }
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
            then: None,
        }
    }

    /// Queues `job`, replacing a queued set that has not started; returns an earlier write's error.
    pub fn submit(&mut self, job: FileJob) -> Result<(), OutputError> {
        let done = self.then.take();
        self.submit_then(job, done)
    }

    /// Runs `done` on the writer thread once the next submission is on disk (see [`BackgroundWriter::submit_then`]).
    pub fn then(&mut self, done: Box<dyn FnOnce() + Send>) {
        self.then = Some(done);
    }

    /// As [`BackgroundWriter::submit`], and runs `done` on the writer thread once the set is on disk (never, if a
    /// newer set replaces it before it starts or its write fails).
    pub fn submit_then(&mut self, job: FileJob, done: Option<Box<dyn FnOnce() + Send>>) -> Result<(), OutputError> {
        let (lock, cv) = &*self.shared;
        let mut slot = lock.lock().map_err(|_| writer_gone())?;
        if let Some(e) = slot.error.take() {
            return Err(e);
        }
        slot.next = Some(job);
        slot.next_done = done;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_no_temporary_file_and_the_old_file_intact() {
        let dir = std::env::temp_dir().join(format!("gprl-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // The rename fails: the target is a directory that is not empty (as a write fails on a full disk).
        let target = dir.join("checkpoint.json");
        std::fs::create_dir_all(target.join("inside")).unwrap();
        let err = write_atomic(&target, b"{}").unwrap_err().to_string();
        assert!(err.contains("checkpoint.json"), "{err}");
        assert!(!temp_path(&target).exists(), "the temporary file is left behind");
        assert!(target.join("inside").is_dir());
        // A write that succeeds leaves only its target.
        let ok = dir.join("run.json");
        write_atomic(&ok, b"{}").unwrap();
        assert_eq!(std::fs::read(&ok).unwrap(), b"{}");
        assert!(!temp_path(&ok).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_written_callback_runs_once_its_files_are_on_disk_and_never_for_a_replaced_set() {
        let dir = std::env::temp_dir().join(format!("gprl-written-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f");
        let (heard_tx, heard) = std::sync::mpsc::channel::<(u32, bool)>();
        let (started_tx, started) = std::sync::mpsc::channel::<()>();
        let (release, released) = std::sync::mpsc::channel::<()>();
        let mut released = Some(released);
        let mut writer = BackgroundWriter::new();
        for n in 0..3u32 {
            // Set 0 holds the writer until released, so set 1 is still queued when set 2 replaces it.
            let gate = if n == 0 { released.take() } else { None };
            let started_tx = started_tx.clone();
            let (job_path, done_path, heard_tx) = (path.clone(), path.clone(), heard_tx.clone());
            let job: FileJob = Box::new(move || {
                if let Some(gate) = gate {
                    started_tx.send(()).unwrap();
                    gate.recv().unwrap();
                }
                Ok(vec![PendingFile {
                    path: job_path,
                    bytes: n.to_string().into_bytes(),
                    sync: false,
                }])
            });
            let done: Box<dyn FnOnce() + Send> = Box::new(move || {
                let on_disk = std::fs::read_to_string(&done_path).unwrap() == n.to_string();
                heard_tx.send((n, on_disk)).unwrap();
            });
            writer.submit_then(job, Some(done)).unwrap();
            if n == 0 {
                started.recv().unwrap();
            }
        }
        release.send(()).unwrap();
        writer.wait().unwrap();
        drop(heard_tx);
        let heard: Vec<(u32, bool)> = heard.iter().collect();
        assert_eq!(heard, [(0, true), (2, true)]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
