//! `checkpoint.json` on disk: the engine's [`Checkpoint`] value read from and written into a run directory. The
//! value, its format and its checks are the engine's (`gprl_engine::checkpoint`); this module adds the file.

use gprl_engine::checkpoint::{CHECKPOINT_FILE, Checkpoint, CheckpointError};

use super::{OutputError, RunDir};

/// Why the checkpoint of a run directory cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointFileError {
    /// It could not be read.
    #[error("cannot load the checkpoint: {0}")]
    Load(OutputError),
    /// It is not a checkpoint's JSON.
    #[error("cannot load the checkpoint: {path}: {error}")]
    Decode {
        /// The file.
        path: String,
        /// The decoder's error.
        error: serde_json::Error,
    },
    /// It decodes, but cannot be resumed: another format, or inconsistent.
    #[error("{path}: {error}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        error: CheckpointError,
    },
}

impl CheckpointFileError {
    /// `error` about the checkpoint of `dir`.
    pub(crate) fn of(dir: &RunDir, error: CheckpointError) -> CheckpointFileError {
        let path = dir.file(CHECKPOINT_FILE).display().to_string();
        match error {
            CheckpointError::Decode(error) => CheckpointFileError::Decode { path, error },
            error => CheckpointFileError::Invalid { path, error },
        }
    }
}

/// Reads and checks the checkpoint of `dir`.
pub fn load(dir: &RunDir) -> Result<Checkpoint, CheckpointFileError> {
    let path = dir.file(CHECKPOINT_FILE);
    let bytes = std::fs::read(&path).map_err(|error| {
        CheckpointFileError::Load(OutputError::Io {
            path: path.display().to_string(),
            error,
        })
    })?;
    Checkpoint::decode(&bytes).map_err(|e| CheckpointFileError::of(dir, e))
}

/// The bytes of `ck` for `dir`'s checkpoint file (refused, naming the file, when it could not be resumed).
pub(crate) fn bytes(ck: &Checkpoint, dir: &RunDir) -> Result<Vec<u8>, OutputError> {
    let path = || dir.file(CHECKPOINT_FILE).display().to_string();
    ck.encode().map_err(|e| match e {
        CheckpointError::Decode(error) => OutputError::Json { path: path(), error },
        CheckpointError::Inconsistent { problem } => OutputError::Unwritable { path: path(), problem },
        e => OutputError::Unwritable {
            path: path(),
            problem: e.to_string(),
        },
    })
}

/// Writes `ck` atomically into `dir`.
pub fn save(ck: &Checkpoint, dir: &RunDir) -> Result<(), OutputError> {
    dir.write(CHECKPOINT_FILE, &bytes(ck, dir)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_of_another_format_is_refused_naming_the_file() {
        let dir = RunDir::new(std::env::temp_dir().join(format!("gprl-ck-format-{}", std::process::id())));
        dir.create().unwrap();
        dir.write(
            CHECKPOINT_FILE,
            br#"{"format":1,"config":{},"population":[{"id":0,"team":{}}]}"#,
        )
        .unwrap();
        let err = load(&dir).unwrap_err().to_string();
        assert!(
            err.contains("checkpoint.json: checkpoint format 1, but this gprl reads format 2 only"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir.path).unwrap();
    }
}
