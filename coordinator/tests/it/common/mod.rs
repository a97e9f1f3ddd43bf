//! Helpers shared by the coordinator's integration tests (each test file that needs one says `mod common;`).

use gprl_coordinator::session::StopFlag;
use gprl_engine::progress::{GenerationReport, Progress, RunStart};

/// A progress that sets the stop flag once a given generation is reported: the run stops after that generation,
/// with its checkpoint, as on a SIGINT between generations.
pub struct StopAt {
    /// The generation.
    pub at: u32,
    /// The run's stop flag.
    pub stop: StopFlag,
}

impl Progress for StopAt {
    fn start(&mut self, _: &RunStart) {}
    fn generation(&mut self, r: &GenerationReport) {
        if r.generation == self.at {
            self.stop.stop();
        }
    }
    fn message(&mut self, _: &str) {}
    fn finish(&mut self) {}
}
