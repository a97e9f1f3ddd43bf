//! Linear programs ([`LinearProgram`]) as a [`Genome`]: the seam's operations over `linear/`, with `[linear]`
//! ([`LinearConfig`]) as their settings.

use gprl_core::envs::EnvSpec;
use gprl_core::rng::PortableRng;

use super::linear::{LinearConfig, LinearProgram, compile, readable, variation};
use super::{Genome, GenomeKind, Readable, SavedGenome, Shape};

/// What one instruction costs at most, counted generously: the 12-byte instruction, its compiled form and its
/// share of the decoded program a job runner caches.
const BYTES_PER_INSTRUCTION: u64 = 64;

impl Genome for LinearProgram {
    type Config = LinearConfig;
    const KIND: GenomeKind = GenomeKind::Linear;
    const FORMULA_NOTE: &'static str = readable::FORMULA_NOTE;

    fn random(shape: &Shape, cfg: &LinearConfig, rng: &mut PortableRng) -> LinearProgram {
        variation::random_program(shape, cfg, rng)
    }

    fn mutate(&self, _shape: &Shape, cfg: &LinearConfig, rng: &mut PortableRng) -> LinearProgram {
        variation::mutate(self, cfg, rng)
    }

    fn crossover(&self, other: &LinearProgram, cfg: &LinearConfig, rng: &mut PortableRng) -> LinearProgram {
        variation::segment_crossover(self, other, cfg, rng)
    }

    fn complexity(&self) -> u32 {
        LinearProgram::complexity(self)
    }

    fn random_size_bound(shape: &Shape, cfg: &LinearConfig) -> u64 {
        let l = cfg;
        let registers = (l.calc_for(shape.n_outputs) + shape.n_inputs + l.constants) as u64;
        (l.init_length_max as u64)
            .saturating_mul(BYTES_PER_INSTRUCTION)
            .saturating_add(registers.saturating_mul(8))
    }

    fn compile(&self, shape: &Shape) -> Result<gprl_core::bytecode::Program, String> {
        compile::compile(self, shape).map_err(|e| e.to_string())
    }

    fn readable(&self, env: &EnvSpec, shape: &Shape) -> Result<Readable, String> {
        let program = compile::compile(self, shape).map_err(|e| e.to_string())?;
        Ok(Readable {
            formula: readable::formula(self, env, shape),
            // Effective-code removal is linear GP's simplification: what is left is what is counted.
            simplified_complexity: LinearProgram::complexity(self),
            features: self.features(),
            // The effective code, compiled: two programs that differ only in code that cannot reach an
            // output are the same policy.
            dedup_key: program.encode(),
        })
    }

    fn save(&self) -> SavedGenome {
        SavedGenome::Linear { linear: self.clone() }
    }

    fn restore(saved: SavedGenome) -> Option<LinearProgram> {
        match saved {
            SavedGenome::Linear { linear } => Some(linear),
            SavedGenome::Tree { .. } => None,
        }
    }

    fn constants(&self) -> Vec<f64> {
        self.tunable_constants()
    }

    fn with_constants(&self, values: &[f64]) -> Option<LinearProgram> {
        self.with_tunable_constants(values)
    }

    fn linear(_: &Shape, _: &LinearConfig) -> Result<LinearProgram, String> {
        // A weighted sum needs a constant per weight, and a linear program has `linear.constants` registers for
        // all of its constants: not built (the configuration refuses `[teacher]` with linear GP).
        Err("linear GP has no linear-policy seed (the teacher seeds tree GP)".to_string())
    }
}
