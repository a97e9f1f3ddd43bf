//! `policy.json`: the chosen policy, everything needed to read it (formula, features, environment) and to
//! run it again (bytecode and its SHA-256, the seed scheme of its test episodes).
//!
//! The formula is what a reader trusts and the bytecode is what runs, so before `gprl eval` runs a policy or
//! `gprl show` prints it, [`PolicyFile::verify`] derives both again from the genome the file holds: the bytecode
//! must hash to `bytecode_sha256` and be exactly the genome compiled, and the formula, features and
//! complexities must be the genome's. An edited bytecode, formula or genome is an error naming what differs.
//! Files written before `bytecode_sha256` existed have no hash and are checked against their genome alone.

use gprl_core::bytecode::ActionKind;
use gprl_core::bytecode::validate::program_hash;
use gprl_core::envs::EnvSpec;
use serde::{Deserialize, Serialize};

use gprl_engine::finish::pick::PickRule;
use gprl_engine::genome::{Genome, GenomeKind, GenomeVisitor, SavedGenome, Shape};

/// The contents of `policy.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyFile {
    /// The simplified formula over observation names.
    pub formula: String,
    /// What the protected operators in the formula do.
    pub formula_note: String,
    /// The complexity objective (of the evolved trees).
    pub complexity: u32,
    /// Complexity of the simplified trees.
    pub simplified_complexity: u32,
    /// Names of the observation features the policy reads.
    pub features: Vec<String>,
    /// The bytecode (hex) that was trained and tested.
    pub bytecode: String,
    /// The hex SHA-256 of the bytecode's bytes (the content hash workers know it by); absent in files written
    /// before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bytecode_sha256: Option<String>,
    /// Mean return over the test episodes (those with an admissible return; see `test_invalid_episodes`).
    pub test_mean: f64,
    /// Standard deviation (population) of the test returns.
    pub test_std: f64,
    /// Number of test episodes.
    pub test_episodes: u64,
    /// Test episodes whose return was NaN, infinite or beyond ±1e100 (not in the mean and std); written only
    /// when there were any.
    #[serde(default, skip_serializing_if = "gprl_engine::eval::ucb::is_zero")]
    pub test_invalid_episodes: u64,
    /// Seed of the test episode stream: episode `i` runs with `seeds::test_seed(test_seed, id, i)`.
    pub test_seed: u64,
    /// Policy id in its run.
    pub id: u64,
    /// Mean training return.
    pub train_mean: f64,
    /// Standard deviation of the training returns.
    pub train_std: f64,
    /// Number of training episodes.
    pub train_evaluations: u64,
    /// Mean return over the validation episodes the pick compared (runs with `[validation]` only): episode `i`
    /// runs with `seeds::validation_seed(test_seed, i)`, the same seeds for every validated policy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_mean: Option<f64>,
    /// Standard deviation (population) of the validation returns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_std: Option<f64>,
    /// Number of validation episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_episodes: Option<u64>,
    /// The id of the policy whose constants were tuned into this one (runs with `[tuning]`, when the pick chose a
    /// tuned policy); its training statistics are then those of its last tuning comparison.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tuned_from: Option<u64>,
    /// The rule that chose it.
    pub pick: PickRule,
    /// The environment it was trained in.
    pub env: EnvSpec,
    /// Observation names, in input order.
    pub obs_names: Vec<String>,
    /// How its outputs become actions.
    pub action_kind: ActionKind,
    /// Which representation the policy is (`tree`, `linear`); files written before this field hold tree GP.
    #[serde(rename = "genome", default = "GenomeKind::legacy")]
    pub genome_kind: GenomeKind,
    /// The evolved genome, lossless: `team` (the trees) for tree GP, `linear` (the program) for linear GP.
    #[serde(flatten)]
    pub genome: SavedGenome,
}

/// Why a policy file cannot be trusted: what it says differs from what its genome gives.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// `bytecode` is not hex.
    #[error("bytecode is not hex: {0}")]
    Hex(String),
    /// The bytecode does not hash to `bytecode_sha256`.
    #[error("bytecode_sha256 is {recorded} but the bytecode hashes to {actual}: the bytecode (or its hash) was edited")]
    Hash {
        /// The hash the file records.
        recorded: String,
        /// The hash of its bytecode.
        actual: String,
    },
    /// The genome cannot be read back or compiled.
    #[error("its {kind} genome cannot be used: {error}")]
    Genome {
        /// The representation the file names.
        kind: &'static str,
        /// Why.
        error: String,
    },
    /// The bytecode is not the genome compiled.
    #[error(
        "the bytecode ({recorded} bytes, sha256 {recorded_hash}) is not its genome compiled ({derived} bytes, sha256 \
         {derived_hash}): the bytecode or the genome was edited"
    )]
    Bytecode {
        /// Length of the file's bytecode.
        recorded: usize,
        /// Its hash.
        recorded_hash: String,
        /// Length of the compiled genome.
        derived: usize,
        /// Its hash.
        derived_hash: String,
    },
    /// A field derived from the genome (formula, features, complexities) says something else.
    #[error("{field} is {recorded}, but its genome gives {derived}: one of them was edited")]
    Derived {
        /// The field.
        field: &'static str,
        /// What the file says (quoted).
        recorded: String,
        /// What the genome gives (quoted).
        derived: String,
    },
}

impl PolicyFile {
    /// The bytecode to run, once everything the file says of it is derived again from its genome (see the module
    /// doc); the first difference is the error.
    pub fn verify(&self) -> Result<Vec<u8>, PolicyError> {
        /// [`PolicyFile::verify`] once the genome is known.
        struct Verify<'a>(&'a PolicyFile);
        impl GenomeVisitor for Verify<'_> {
            type Output = Result<Vec<u8>, PolicyError>;
            fn visit<G: Genome>(self) -> Self::Output {
                self.0.verify_with::<G>()
            }
        }
        self.genome_kind.visit(Verify(self))
    }

    /// [`PolicyFile::verify`] for a known genome.
    fn verify_with<G: Genome>(&self) -> Result<Vec<u8>, PolicyError> {
        let bytes = hex::decode(&self.bytecode).map_err(|e| PolicyError::Hex(e.to_string()))?;
        let actual = program_hash(&bytes);
        if let Some(recorded) = &self.bytecode_sha256
            && !recorded.eq_ignore_ascii_case(&actual)
        {
            return Err(PolicyError::Hash {
                recorded: recorded.clone(),
                actual,
            });
        }
        let kind = self.genome_kind.as_str();
        let genome_error = |error: String| PolicyError::Genome { kind, error };
        let genome = G::restore(self.genome.clone())
            .ok_or_else(|| genome_error(format!("the file holds a {} genome", self.genome.kind().as_str())))?;
        let shape = Shape::of(&self.env);
        let compiled = genome.compile(&shape).map_err(genome_error)?.encode();
        if compiled != bytes {
            return Err(PolicyError::Bytecode {
                recorded: bytes.len(),
                recorded_hash: actual,
                derived: compiled.len(),
                derived_hash: program_hash(&compiled),
            });
        }
        let readable = genome.readable(&self.env, &shape).map_err(genome_error)?;
        let derived = |field: &'static str, recorded: String, derived: String| {
            if recorded == derived {
                Ok(())
            } else {
                Err(PolicyError::Derived {
                    field,
                    recorded,
                    derived,
                })
            }
        };
        derived(
            "formula",
            format!("{:?}", self.formula),
            format!("{:?}", readable.formula),
        )?;
        derived(
            "features",
            format!("{:?}", self.features),
            format!("{:?}", super::front::feature_names(&self.env, &readable.features)),
        )?;
        derived(
            "complexity",
            self.complexity.to_string(),
            genome.complexity().to_string(),
        )?;
        derived(
            "simplified_complexity",
            self.simplified_complexity.to_string(),
            readable.simplified_complexity.to_string(),
        )?;
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_policy_file_from_before_the_genome_seam_reads_as_tree_gp_and_writes_back_the_same() {
        // Recorded by a gprl that had no `genome` field.
        let old = include_str!("../../../tests/golden/Acrobot-v1-0/policy.json");
        assert!(!old.contains("\"genome\""));
        let policy: PolicyFile = serde_json::from_str(old).expect("an old policy.json still reads");
        assert_eq!(policy.genome_kind, GenomeKind::Tree);
        assert_eq!(policy.genome.kind(), GenomeKind::Tree);
        let new = serde_json::to_string_pretty(&policy).unwrap();
        let without: Vec<&str> = new
            .lines()
            .filter(|l| !l.trim_start().starts_with("\"genome\":"))
            .collect();
        assert_eq!(without, old.lines().collect::<Vec<_>>());
        assert!(new.contains("\"genome\": \"tree\""));
    }

    /// Every golden policy file: recorded by earlier gprls, without a hash.
    fn golden() -> Vec<(std::path::PathBuf, PolicyFile)> {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden");
        let mut files: Vec<_> = std::fs::read_dir(&root)
            .unwrap()
            .map(|e| e.unwrap().path().join("policy.json"))
            .collect();
        files.sort();
        files
            .into_iter()
            .map(|p| {
                let policy = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
                (p, policy)
            })
            .collect()
    }

    #[test]
    fn every_recorded_policy_verifies_and_each_edit_is_named() {
        let all = golden();
        assert!(all.len() >= 15, "{} golden policies", all.len());
        for (path, policy) in &all {
            assert_eq!(policy.bytecode_sha256, None, "{}", path.display());
            let bytes = policy.verify().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(hex::encode(bytes), policy.bytecode);
        }
        let (_, original) = &all[0];
        let mut hashed = original.clone();
        hashed.bytecode_sha256 = Some(program_hash(&hex::decode(&original.bytecode).unwrap()));
        assert!(hashed.verify().is_ok());

        // The bytecode edited (its last hex digit), the hash left: the hash differs.
        let mut edited = hashed.clone();
        let last = edited.bytecode.pop().unwrap();
        edited.bytecode.push(if last == '0' { '1' } else { '0' });
        assert!(
            matches!(edited.verify(), Err(PolicyError::Hash { .. })),
            "{:?}",
            edited.verify()
        );
        // ... and its hash updated too, or no hash at all: the bytecode is not the genome compiled.
        let mut rehashed = edited.clone();
        rehashed.bytecode_sha256 = Some(program_hash(&hex::decode(&edited.bytecode).unwrap()));
        for e in [
            rehashed,
            PolicyFile {
                bytecode_sha256: None,
                ..edited
            },
        ] {
            let err = e.verify().unwrap_err();
            assert!(matches!(err, PolicyError::Bytecode { .. }), "{err}");
            assert!(err.to_string().contains("is not its genome compiled"), "{err}");
        }
        // The formula edited: named, with both versions.
        let mut formula = hashed.clone();
        formula.formula = "action = 1".to_string();
        let err = formula.verify().unwrap_err().to_string();
        assert!(
            err.starts_with("formula is \"action = 1\", but its genome gives \"")
                && err.contains(&original.formula.replace('\n', "\\n")),
            "{err}"
        );
        let mut features = hashed.clone();
        features.features.push("made_up".to_string());
        assert!(features.verify().unwrap_err().to_string().starts_with("features is ["));
        let mut not_hex = hashed;
        not_hex.bytecode.push('z');
        assert!(matches!(not_hex.verify(), Err(PolicyError::Hex(_))));
    }
}
