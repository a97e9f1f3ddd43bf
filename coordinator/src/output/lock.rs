//! The lock on a run directory: a process that writes a run (`gprl train`, `gprl train --resume`, the library's
//! [`crate::session::train`] and [`crate::session::resume_from`]) holds it for as long as it may write, so a second
//! process (two resumes of one directory, a train into a directory in use) fails at once with the holder's pid
//! and host instead of interleaving its checkpoints with the first one's.
//!
//! The lock is the operating system's advisory lock on `DIR/gprl.lock` (`flock` on Unix, through
//! [`std::fs::File::try_lock`]), never the file's mere presence: the kernel releases it when its holder exits
//! in any way (a `kill -9` included), so a lock file left by a dead process is no lock, and the next process
//! takes it over. The file records the holder (`pid 1234 on host h`), which is what the error quotes. Readers
//! (`gprl show`, `gprl eval`) take no lock: every file is replaced atomically.
//!
//! Released, the lock file is removed, while still locked, so nobody can lock it between its removal and its
//! unlocking. A process that opened the file just before it was removed would then hold a lock on a file that
//! no longer has a name; [`RunLock::acquire`] checks that the name still leads to the file it locked, and tries
//! again when it does not.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use super::OutputError;

/// The lock file's name inside the run directory.
pub(crate) const LOCK_FILE: &str = "gprl.lock";

/// How many times [`RunLock::acquire`] tries again when the file it locked was removed by the holder before it.
const ATTEMPTS: u32 = 10;

/// A held run-directory lock; dropping it releases the lock and removes the lock file (see the module doc).
#[derive(Debug)]
pub(crate) struct RunLock {
    /// The lock file.
    path: PathBuf,
    /// The open lock file: the lock lasts as long as it is open.
    file: File,
    /// The directory, when acquiring the lock created it: removed again on release if nothing was written into
    /// it (a run that could not start leaves no empty directory behind).
    created: Option<PathBuf>,
}

/// An I/O error on `path`.
fn io(path: &Path, error: std::io::Error) -> OutputError {
    OutputError::Io {
        path: path.display().to_string(),
        error,
    }
}

impl RunLock {
    /// Takes the lock of the run directory `dir`, creating the directory first when `create` is set; fails with
    /// [`OutputError::InUse`] when another process holds it.
    pub(crate) fn acquire(dir: &Path, create: bool) -> Result<RunLock, OutputError> {
        let created = if create && !dir.exists() {
            std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
            Some(dir.to_path_buf())
        } else {
            None
        };
        let taken = Self::take(dir, create);
        if taken.is_err()
            && let Some(dir) = &created
        {
            // Only an empty directory goes; one another process is using holds its lock file.
            let _ = std::fs::remove_dir(dir);
        }
        let (path, mut file) = taken?;
        // Who holds it, for the error a second process gets.
        let holder = format!("pid {} on host {}\n", std::process::id(), hostname());
        file.set_len(0)
            .and_then(|()| file.write_all(holder.as_bytes()))
            .map_err(|e| io(&path, e))?;
        Ok(RunLock { path, file, created })
    }

    /// Opens and locks `dir/gprl.lock`, trying again when the file was removed under us.
    fn take(dir: &Path, create: bool) -> Result<(PathBuf, File), OutputError> {
        let path = dir.join(LOCK_FILE);
        if !dir.is_dir() {
            return Err(io(
                dir,
                std::io::Error::new(std::io::ErrorKind::NotFound, "no such run directory"),
            ));
        }
        for _ in 0..ATTEMPTS {
            if create {
                // The holder before us may have removed the directory it had created.
                std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
            }
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| io(&path, e))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    return Err(OutputError::InUse {
                        path: dir.display().to_string(),
                        holder: holder_of(&path),
                    });
                }
                Err(TryLockError::Error(e)) => return Err(io(&path, e)),
            }
            if names_file(&path, &file) {
                return Ok((path, file));
            }
        }
        Err(io(
            &path,
            std::io::Error::other("the lock file keeps being replaced by other processes"),
        ))
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Removed while locked (see the module doc); failures only leave a file whose lock is gone.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
        if let Some(dir) = &self.created {
            let _ = std::fs::remove_dir(dir);
        }
    }
}

/// Whether `path` still names the open `file` (not a newer file created after ours was removed).
#[cfg(unix)]
fn names_file(path: &Path, file: &File) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(path), file.metadata()) {
        (Ok(named), Ok(open)) => (named.dev(), named.ino()) == (open.dev(), open.ino()),
        _ => false,
    }
}

/// Whether `path` still names the open `file` (elsewhere, a locked file cannot be removed).
#[cfg(not(unix))]
fn names_file(path: &Path, _file: &File) -> bool {
    path.exists()
}

/// The holder recorded in the lock file at `path`, for an error message.
fn holder_of(path: &Path) -> String {
    let mut text = String::new();
    // The holder writes its line right after locking; a reader in between sees an empty file.
    let read = File::open(path).and_then(|f| f.take(256).read_to_string(&mut text));
    let line = text.lines().next().unwrap_or("").trim();
    if read.is_err() || line.is_empty() {
        "a process that has not recorded its pid yet".to_string()
    } else {
        // The file is ours to read but anyone's to write: print it as data, not as terminal controls.
        line.chars().flat_map(char::escape_debug).collect()
    }
}

/// This machine's name, for the lock file (the pid alone is ambiguous on a shared file system).
pub(crate) fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("gprl-lock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_second_lock_names_the_holder_and_a_released_lock_can_be_taken_again() {
        let dir = scratch("second");
        let first = RunLock::acquire(&dir, true).unwrap();
        let text = std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap();
        assert!(
            text.starts_with(&format!("pid {} on host ", std::process::id())),
            "{text}"
        );
        // A second open file description conflicts even inside one process.
        let err = RunLock::acquire(&dir, true).unwrap_err().to_string();
        assert!(
            err.contains("is in use by another gprl") && err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        drop(first);
        assert!(!dir.exists(), "the directory it created, empty, goes with the lock");
        // A directory that holds something stays, and only the lock file goes.
        let again = RunLock::acquire(&dir, true).unwrap();
        std::fs::write(dir.join("config.toml"), "").unwrap();
        drop(again);
        assert!(dir.join("config.toml").exists() && !dir.join(LOCK_FILE).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_stale_lock_file_is_taken_over_and_a_missing_directory_is_not_created_unless_asked() {
        let dir = scratch("stale");
        assert!(RunLock::acquire(&dir, false).is_err());
        assert!(!dir.exists(), "a resume of a missing directory does not create it");
        // What a process killed with SIGKILL leaves: the file with its pid, no lock.
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(LOCK_FILE), "pid 999999999 on host gone\n").unwrap();
        let lock = RunLock::acquire(&dir, false).unwrap();
        let text = std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap();
        assert!(text.starts_with(&format!("pid {} ", std::process::id())), "{text}");
        drop(lock);
        assert!(dir.is_dir(), "a directory it did not create stays");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
