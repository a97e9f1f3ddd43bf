//! The checkpoint written (atomically) after every generation: everything the engine needs to continue
//! exactly where it stopped — configuration, environment, the survivors with their returns, the evolution
//! RNG's state, the id and episode counters and the history so far. Resuming from it gives the same
//! final result, byte for byte, as a run that never stopped (f64 values round-trip exactly through JSON).

use gprl_core::envs::EnvSpec;
use gprl_core::rng::PortableRng;
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::genome::GenomeKind;
use crate::output::history::HistoryRow;
use crate::output::{OutputError, RunDir};
use crate::population::SavedIndividual;

/// File name of the checkpoint inside the run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";
/// Format version of the checkpoint file. 2: the genome is named (`genome`, and each member's genome under
/// its representation's field) and members may carry a mean behaviour descriptor.
pub const CHECKPOINT_FORMAT: u32 = 2;

/// The engine's state after a completed generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// [`CHECKPOINT_FORMAT`].
    pub format: u32,
    /// Which representation the members' genomes are.
    pub genome: GenomeKind,
    /// The effective configuration.
    pub config: RunConfig,
    /// The environment the run evolves in.
    pub env: EnvSpec,
    /// The last completed generation (0 = the initial population).
    pub generation: u32,
    /// The id the next new policy gets.
    pub next_id: u64,
    /// The evolution RNG, as it was after that generation.
    pub rng: PortableRng,
    /// The survivors of that generation, by increasing id.
    pub population: Vec<SavedIndividual>,
    /// Training episodes so far.
    pub episodes: u64,
    /// Training steps so far.
    pub steps: u64,
    /// Evaluator batches so far.
    pub batches: u64,
    /// Training wall-clock seconds so far (all sessions).
    pub wall_seconds: f64,
    /// Sessions so far (1 + resumes).
    pub sessions: u32,
    /// One row per completed generation.
    pub history: Vec<HistoryRow>,
}

/// Why a checkpoint cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// It could not be read or decoded.
    #[error("cannot load the checkpoint: {0}")]
    Load(OutputError),
    /// It was written by another format version.
    #[error(
        "{path}: checkpoint format {found}, but this gprl reads format {CHECKPOINT_FORMAT} only; finish the run \
         with the gprl that started it, or start it again"
    )]
    Format {
        /// The file.
        path: String,
        /// The version found.
        found: u32,
    },
}

impl Checkpoint {
    /// Writes the checkpoint atomically into `dir`.
    pub fn save(&self, dir: &RunDir) -> Result<(), OutputError> {
        dir.write(CHECKPOINT_FILE, &self.to_bytes(dir)?)
    }

    /// The file's bytes: compact JSON (it is written every generation and read only by gprl).
    pub fn to_bytes(&self, dir: &RunDir) -> Result<Vec<u8>, OutputError> {
        serde_json::to_vec(self).map_err(|error| OutputError::Json {
            path: dir.file(CHECKPOINT_FILE).display().to_string(),
            error,
        })
    }

    /// Reads the checkpoint of `dir`.
    pub fn load(dir: &RunDir) -> Result<Checkpoint, CheckpointError> {
        // The format first: a checkpoint of another format need not parse as this one.
        let header: Header = dir.read_json(CHECKPOINT_FILE).map_err(CheckpointError::Load)?;
        if header.format != CHECKPOINT_FORMAT {
            return Err(CheckpointError::Format {
                path: dir.file(CHECKPOINT_FILE).display().to_string(),
                found: header.format,
            });
        }
        dir.read_json(CHECKPOINT_FILE).map_err(CheckpointError::Load)
    }
}

/// The one field every checkpoint format has.
#[derive(Deserialize)]
struct Header {
    /// The format version.
    format: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_of_another_format_is_refused_with_what_to_do() {
        let dir = RunDir::new(std::env::temp_dir().join(format!("gprl-ck-format-{}", std::process::id())));
        dir.create().unwrap();
        // The start of a format-1 checkpoint (before the genome was named): it must not even need to parse.
        dir.write(
            CHECKPOINT_FILE,
            br#"{"format":1,"config":{},"population":[{"id":0,"team":{}}]}"#,
        )
        .unwrap();
        let err = Checkpoint::load(&dir).unwrap_err().to_string();
        assert!(
            err.contains("checkpoint format 1, but this gprl reads format 2 only") && err.contains("start it again"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir.path).unwrap();
    }
}
