//! `front.json` checked against what the run keeps of the policies it lists, before `gprl show` prints it or
//! serves its page: a reader trusts the formulas and means of the front as much as the chosen policy's, and
//! `policy.json` is already checked against its genome ([`PolicyFile::verify`]).
//!
//! `front.json` holds no genomes, so each entry is derived again from the run's other files: the final
//! population in `checkpoint.json` (every member's genome and training statistics, when the checkpoint ended
//! where the front did) and the chosen policy in `policy.json` (verified first). An entry is what its genome
//! gives ([`report::entry`]: bytecode, formula, features, complexities) with its member's training statistics,
//! marked chosen exactly when it is `policy.json`'s policy. Without `[validation]` the listed front is a pure
//! function of the population, so it must be exactly the population's ([`report::live_front`]): no entry may be
//! left out or added. With `[validation]` the front is chosen on validation means the checkpoint does not keep,
//! and its tuned policies have no genome kept anywhere unless chosen; those entries are reported as unchecked
//! ([`FrontCheck::unchecked`]) instead of trusted silently.

use gprl_engine::checkpoint::Checkpoint;
use gprl_engine::genome::{Genome, GenomeVisitor, Shape};
use gprl_engine::population::Individual;

use super::front::{FrontEntry, FrontFile};
use super::policy::PolicyFile;
use super::report;

/// What a check of `front.json` could not derive again, for the reader to be told.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrontCheck {
    /// Ids of the entries whose genome no file keeps (tuned policies of a validated run, or every entry but the
    /// chosen one when `checkpoint.json` is missing or from a later end), in the file's order.
    pub unchecked: Vec<u64>,
    /// Why they could not be checked.
    pub why: &'static str,
}

/// How `front.json` differs from what the run's files give.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FrontError {
    /// A field of the whole file (`env`, `seed`) differs from `policy.json`'s.
    #[error("front.json's {field} is {recorded}, but policy.json's is {expected}: one of them was edited")]
    Run {
        /// The field.
        field: &'static str,
        /// What front.json says.
        recorded: String,
        /// What policy.json says.
        expected: String,
    },
    /// An entry's field differs from what its genome and its member give.
    #[error(
        "front.json's entry #{id}: {field} is {recorded}, but {origin} gives {derived}: the entry (or {file}) was \
         edited"
    )]
    Entry {
        /// The entry's policy id.
        id: u64,
        /// The field.
        field: &'static str,
        /// What front.json says (quoted).
        recorded: String,
        /// What the run's files give (quoted).
        derived: String,
        /// Where that comes from, e.g. "its genome in checkpoint.json".
        origin: &'static str,
        /// The file that holds it.
        file: &'static str,
    },
    /// An entry names a policy the final population does not hold.
    #[error(
        "front.json's entry #{id} is no member of the run's final population (checkpoint.json): the entry was \
         edited or added"
    )]
    NotAMember {
        /// The entry's policy id.
        id: u64,
    },
    /// The population's front lists a policy that front.json leaves out, or front.json lists one off it.
    #[error(
        "front.json {what} policy #{id}, but the final population's front (checkpoint.json) {other}: an entry was \
         removed, added or reordered"
    )]
    Listing {
        /// The policy.
        id: u64,
        /// "lists" or "leaves out".
        what: &'static str,
        /// What the population's front does with it.
        other: &'static str,
    },
    /// A genome of the run's files cannot be used (it has no readable form or does not compile).
    #[error("policy #{id}'s genome cannot be used to check front.json: {error}")]
    Genome {
        /// The policy.
        id: u64,
        /// Why.
        error: String,
    },
}

/// Checks `front` against `policy` (already verified against its genome) and, when given, the run's checkpoint;
/// the first difference is the error.
pub fn check(
    front: &FrontFile,
    policy: &PolicyFile,
    checkpoint: Option<&Checkpoint>,
) -> Result<FrontCheck, FrontError> {
    /// [`check`] once the genome is known.
    struct Check<'a> {
        /// The file checked.
        front: &'a FrontFile,
        /// The chosen policy.
        policy: &'a PolicyFile,
        /// The run's checkpoint.
        checkpoint: Option<&'a Checkpoint>,
    }
    impl GenomeVisitor for Check<'_> {
        type Output = Result<FrontCheck, FrontError>;
        fn visit<G: Genome>(self) -> Self::Output {
            check_with::<G>(self.front, self.policy, self.checkpoint)
        }
    }
    policy.genome_kind.visit(Check {
        front,
        policy,
        checkpoint,
    })
}

/// Why entries without a kept genome could not be checked, by the case.
const NO_CHECKPOINT: &str =
    "checkpoint.json is missing or from a later end of the run, so only the chosen policy's entry could be checked";
/// As [`NO_CHECKPOINT`], for a validated run's tuned policies.
const TUNED: &str = "tuned policies that were not chosen keep no genome in any file";

/// [`check`] for a known genome.
fn check_with<G: Genome>(
    front: &FrontFile,
    policy: &PolicyFile,
    checkpoint: Option<&Checkpoint>,
) -> Result<FrontCheck, FrontError> {
    let run = |field, recorded: String, expected: String| {
        if recorded == expected {
            Ok(())
        } else {
            Err(FrontError::Run {
                field,
                recorded,
                expected,
            })
        }
    };
    run("env", format!("{:?}", front.env), format!("{:?}", policy.env.id))?;
    // policy.json's test seed is the run's seed.
    run("seed", front.seed.to_string(), policy.test_seed.to_string())?;
    let env = &policy.env;
    let shape = Shape::of(env);
    // The checkpoint holds this front's population only when it ended where the front did (a run taken further
    // with `--resume --generations` keeps its earlier end's front until it ends again).
    let checkpoint = checkpoint.filter(|ck| {
        ck.generation == front.generations
            && ck.config.evolution.generations == front.generations
            && ck.genome == policy.genome_kind
    });
    let members: Vec<Individual<G>> = match checkpoint {
        Some(ck) => ck
            .population
            .iter()
            .map(|saved| {
                Individual::restore(saved.clone(), &shape).map_err(|error| FrontError::Genome { id: saved.id, error })
            })
            .collect::<Result<_, _>>()?,
        None => Vec::new(),
    };
    let genome = G::restore(policy.genome.clone()).ok_or_else(|| FrontError::Genome {
        id: policy.id,
        error: format!("policy.json holds a {} genome", policy.genome.kind().as_str()),
    })?;
    let chosen =
        Individual::new(policy.id, genome, &shape).map_err(|error| FrontError::Genome { id: policy.id, error })?;
    let derive = |m: &Individual<G>| {
        report::entry(m, env, &shape, policy.id).map_err(|u| FrontError::Genome {
            id: u.id,
            error: u.error,
        })
    };
    let mut unchecked = Vec::new();
    for e in &front.front {
        let member = members.iter().find(|m| m.id == e.id);
        let (derived, source, file) = match member {
            Some(m) => {
                let (mut d, key) = derive(m)?;
                // What the checkpoint does not keep: the validation statistics and the duplicates (checked below).
                d.validation_mean = e.validation_mean;
                d.validation_std = e.validation_std;
                d.tuned_from = e.tuned_from;
                d.duplicates = e.duplicates;
                d.duplicate_ids = e.duplicate_ids.clone();
                if m.id == policy.id {
                    chosen_fields(&mut d, policy);
                }
                check_duplicates(e, &key, &members, &derive)?;
                (d, "its member in checkpoint.json", "checkpoint.json")
            }
            None if e.id == policy.id => {
                let (mut d, _) = derive(&chosen)?;
                // A tuned or off-checkpoint chosen policy: its training statistics are policy.json's.
                d.mean = policy.train_mean;
                d.std = policy.train_std;
                d.evaluations = policy.train_evaluations;
                d.duplicates = e.duplicates;
                d.duplicate_ids = e.duplicate_ids.clone();
                chosen_fields(&mut d, policy);
                (d, "its genome in policy.json", "policy.json")
            }
            None => {
                if checkpoint.is_some() && e.tuned_from.is_none() {
                    return Err(FrontError::NotAMember { id: e.id });
                }
                if e.chosen {
                    return Err(FrontError::Entry {
                        id: e.id,
                        field: "chosen",
                        recorded: "true".into(),
                        derived: format!("#{}", policy.id),
                        origin: "policy.json's chosen policy",
                        file: "policy.json",
                    });
                }
                unchecked.push(e.id);
                continue;
            }
        };
        compare(e, &derived, source, file)?;
    }
    let validated = checkpoint.is_some_and(|ck| !ck.config.validation.is_off());
    if checkpoint.is_some() && !validated {
        // Without validation the listed front is the population's, entry for entry.
        let expected = report::live_front(env, &members, Some(policy.id));
        let missing = |listed: &[FrontEntry], other: &[FrontEntry]| {
            listed
                .iter()
                .find(|e| !other.iter().any(|o| o.id == e.id))
                .map(|e| e.id)
        };
        if let Some(id) = missing(&front.front, &expected) {
            return Err(FrontError::Listing {
                id,
                what: "lists",
                other: "does not",
            });
        }
        if let Some(id) = missing(&expected, &front.front) {
            return Err(FrontError::Listing {
                id,
                what: "leaves out",
                other: "lists it",
            });
        }
        for (e, d) in front.front.iter().zip(&expected) {
            compare(
                e,
                d,
                "the final population's front in checkpoint.json",
                "checkpoint.json",
            )?;
        }
    }
    let why = if unchecked.is_empty() {
        ""
    } else if checkpoint.is_some() {
        TUNED
    } else {
        NO_CHECKPOINT
    };
    Ok(FrontCheck { unchecked, why })
}

/// Sets in `d` what `policy.json` says of the chosen policy beyond its genome: whether it is chosen and, with
/// `[validation]`, its validation statistics and the policy it was tuned from.
fn chosen_fields(d: &mut FrontEntry, policy: &PolicyFile) {
    d.chosen = true;
    if policy.validation_mean.is_some() {
        d.validation_mean = policy.validation_mean;
        d.validation_std = policy.validation_std;
        d.tuned_from = policy.tuned_from;
    }
}

/// Checks that `e`'s duplicates are members with its key (its simplified, canonically ordered bytecode), as many
/// as it says.
fn check_duplicates<G: Genome>(
    e: &FrontEntry,
    key: &[u8],
    members: &[Individual<G>],
    derive: &impl Fn(&Individual<G>) -> Result<(FrontEntry, Vec<u8>), FrontError>,
) -> Result<(), FrontError> {
    let entry = |field, recorded: String, derived: String| FrontError::Entry {
        id: e.id,
        field,
        recorded,
        derived,
        origin: "checkpoint.json",
        file: "checkpoint.json",
    };
    if e.duplicates != e.duplicate_ids.len() {
        return Err(entry(
            "duplicates",
            e.duplicates.to_string(),
            format!("{} (the duplicate_ids listed)", e.duplicate_ids.len()),
        ));
    }
    for &id in &e.duplicate_ids {
        let Some(m) = members.iter().find(|m| m.id == id) else {
            return Err(entry(
                "duplicate_ids",
                format!("{:?}", e.duplicate_ids),
                format!("no member #{id}"),
            ));
        };
        if derive(m)?.1 != key {
            return Err(entry(
                "duplicate_ids",
                format!("{:?}", e.duplicate_ids),
                format!("#{id} as another policy"),
            ));
        }
    }
    Ok(())
}

/// The first field in which `recorded` differs from `derived`, as the error.
fn compare(
    recorded: &FrontEntry,
    derived: &FrontEntry,
    source: &'static str,
    file: &'static str,
) -> Result<(), FrontError> {
    let fields = |e: &FrontEntry| -> [(&'static str, String); 14] {
        [
            ("id", e.id.to_string()),
            ("bytecode", format!("{:?}", e.bytecode)),
            ("formula", format!("{:?}", e.formula)),
            ("features", format!("{:?}", e.features)),
            ("complexity", e.complexity.to_string()),
            ("simplified_complexity", e.simplified_complexity.to_string()),
            ("mean", format!("{:?}", e.mean)),
            ("std", format!("{:?}", e.std)),
            ("evaluations", e.evaluations.to_string()),
            ("chosen", e.chosen.to_string()),
            ("validation_mean", format!("{:?}", e.validation_mean)),
            ("validation_std", format!("{:?}", e.validation_std)),
            ("tuned_from", format!("{:?}", e.tuned_from)),
            ("duplicate_ids", format!("{:?}", e.duplicate_ids)),
        ]
    };
    for ((field, r), (_, d)) in fields(recorded).into_iter().zip(fields(derived)) {
        if r != d {
            return Err(FrontError::Entry {
                id: recorded.id,
                field,
                recorded: r,
                derived: d,
                origin: source,
                file,
            });
        }
    }
    Ok(())
}
