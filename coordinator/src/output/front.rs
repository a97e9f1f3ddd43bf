//! `front.csv` and `front.json`: every member of the final population's Pareto front (mean return vs
//! complexity). `front.json` is a pure function of the configuration and seed: identical runs give
//! identical bytes (no timings in it).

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
}

/// `front.json`: the front, by increasing complexity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontFile {
    /// The environment id.
    pub env: String,
    /// The run seed.
    pub seed: u64,
    /// Generations run.
    pub generations: u32,
    /// The members.
    pub front: Vec<FrontEntry>,
}

/// Writes `front.json` and `front.csv`.
pub fn write(dir: &RunDir, file: &FrontFile) -> Result<(), OutputError> {
    dir.write_json("front.json", file)?;
    let mut csv =
        String::from("id,mean,std,evaluations,complexity,simplified_complexity,features,formula,bytecode,chosen\n");
    for e in &file.front {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            e.id,
            e.mean,
            e.std,
            e.evaluations,
            e.complexity,
            e.simplified_complexity,
            csv_field(&e.features.join(" ")),
            csv_field(&e.formula),
            e.bytecode,
            e.chosen
        ));
    }
    dir.write("front.csv", csv.as_bytes())
}
