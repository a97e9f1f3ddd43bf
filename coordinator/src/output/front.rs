//! `front.csv` and `front.json`: the final population's Pareto front (mean return vs complexity), one entry per
//! distinct policy. NSGA-II often keeps several copies of one policy (e.g. seven `(theta + theta_dot) > 0` that
//! differ only in dead code or in the order of `+` and `×` operands); members whose simplified bytecode is
//! identical (with those operands in a canonical order) compute the same action for every observation, so the
//! files list them once ([`distinct`]), and the entry records the ids it stands for. `front.json` is a pure function of the configuration and seed:
//! identical runs give identical bytes (no timings in it).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{OutputError, RunDir, csv_field};

/// One member of the Pareto front.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontEntry {
    /// Policy id.
    pub id: u64,
    /// Mean training return.
    pub mean: f64,
    /// Standard deviation of the training returns.
    pub std: f64,
    /// Number of training episodes.
    pub evaluations: u64,
    /// The complexity objective (of the evolved trees).
    pub complexity: u32,
    /// Complexity of the simplified trees (what the formula shows).
    pub simplified_complexity: u32,
    /// Names of the observation features the policy reads.
    pub features: Vec<String>,
    /// The simplified formula over observation names.
    pub formula: String,
    /// The bytecode that was evaluated, in hex.
    pub bytecode: String,
    /// Whether this is the chosen policy.
    pub chosen: bool,
    /// Mean validation return (runs with `[validation]`: the front is then over validation means).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_mean: Option<f64>,
    /// Standard deviation of the validation returns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_std: Option<f64>,
    /// The id of the policy whose constants were tuned into this one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tuned_from: Option<u64>,
    /// How many other front members are the same policy (same simplified, canonically ordered bytecode) and
    /// are not listed.
    #[serde(default)]
    pub duplicates: usize,
    /// Their ids, increasing.
    #[serde(default)]
    pub duplicate_ids: Vec<u64>,
}

/// The front as a user reads it: `members` (each with its key, the bytecode of its simplified team with the
/// operands of `+` and `×` in canonical order) grouped
/// by key, each group listed once by its representative — the chosen policy if it is in the group, else
/// the member with the most evaluations (then the higher mean, the lower complexity, the lower id) — which
/// records the others' ids. Sorted by complexity, then decreasing mean, then id.
pub fn distinct(members: Vec<(FrontEntry, Vec<u8>)>) -> Vec<FrontEntry> {
    let mut groups: BTreeMap<Vec<u8>, Vec<FrontEntry>> = BTreeMap::new();
    for (entry, key) in members {
        groups.entry(key).or_default().push(entry);
    }
    let mut out: Vec<FrontEntry> = groups
        .into_values()
        .map(|mut group| {
            group.sort_by(|a, b| {
                b.chosen
                    .cmp(&a.chosen)
                    .then(b.evaluations.cmp(&a.evaluations))
                    .then(b.mean.total_cmp(&a.mean))
                    .then(a.complexity.cmp(&b.complexity))
                    .then(a.id.cmp(&b.id))
            });
            let mut rest = group.split_off(1);
            let mut rep = group.pop().expect("a group has a member");
            rest.sort_by_key(|e| e.id);
            rep.duplicates = rest.len();
            rep.duplicate_ids = rest.iter().map(|e| e.id).collect();
            rep
        })
        .collect();
    out.sort_by(|a, b| {
        a.complexity
            .cmp(&b.complexity)
            .then(b.mean.total_cmp(&a.mean))
            .then(a.id.cmp(&b.id))
    });
    out
}

/// `front.json`: the distinct policies of the front, by increasing complexity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontFile {
    /// The environment id.
    pub env: String,
    /// The run seed.
    pub seed: u64,
    /// Generations run.
    pub generations: u32,
    /// The distinct policies (see [`distinct`]).
    pub front: Vec<FrontEntry>,
}

/// Writes `front.json` and `front.csv`.
pub fn write(dir: &RunDir, file: &FrontFile) -> Result<(), OutputError> {
    dir.write_json("front.json", file)?;
    let mut csv = String::from(
        "id,mean,std,evaluations,complexity,simplified_complexity,features,formula,bytecode,chosen,duplicates,duplicate_ids\n",
    );
    for e in &file.front {
        let ids: Vec<String> = e.duplicate_ids.iter().map(u64::to_string).collect();
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            e.id,
            e.mean,
            e.std,
            e.evaluations,
            e.complexity,
            e.simplified_complexity,
            csv_field(&e.features.join(" ")),
            csv_field(&e.formula),
            e.bytecode,
            e.chosen,
            e.duplicates,
            ids.join(" ")
        ));
    }
    dir.write("front.csv", csv.as_bytes())
}

/// The names of the observation indices `features` in `env` (`x7` for an index it does not name).
pub fn feature_names(env: &gprl_core::envs::EnvSpec, features: &std::collections::BTreeSet<u16>) -> Vec<String> {
    features
        .iter()
        .map(|&i| {
            env.obs_names
                .get(usize::from(i))
                .cloned()
                .unwrap_or_else(|| format!("x{i}"))
        })
        .collect()
}
