//! MAP-Elites' behaviour grid as data: the features that span it, the cell of a descriptor, and the archive a
//! grid search holds ([`Archive`]), which it hands back as a [`Grid`] ([`super::Search::grid`]) for others to show
//! (the coordinator renders `archive.json` and `archive.svg` from it).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::population::Individual;

/// One behaviour feature: the mean of `|obs[index]|` over the episodes, binned over `[low, high]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Feature {
    /// The observation index.
    pub index: u32,
    /// The lower end of the range (values below land in the first interval).
    pub low: f64,
    /// The upper end (values at or above land in the last interval).
    pub high: f64,
    /// Equal intervals the range is cut into (10).
    #[serde(default = "default_bins")]
    pub bins: u32,
}

/// The paper's resolution: ten intervals per feature.
fn default_bins() -> u32 {
    10
}

/// A cell of the grid: its interval on each feature.
pub type Cell = [u32; 2];

/// The interval of `v` on `f`, clamped to the edge intervals (see the module doc).
pub fn bin(f: &Feature, v: f64) -> u32 {
    let x = (v - f.low) / (f.high - f.low) * f64::from(f.bins);
    // `as` saturates (and maps NaN to 0); descriptors reaching here are finite.
    (x.floor().max(0.0) as u64).min(u64::from(f.bins - 1)) as u32
}

/// The cell of a policy whose mean descriptor is `descriptor` (one value per feature), or `None` when it has
/// none of that length.
pub fn cell_of(features: &[Feature], descriptor: &[f64]) -> Option<Cell> {
    if features.len() != 2 || descriptor.len() != 2 {
        return None;
    }
    Some([bin(&features[0], descriptor[0]), bin(&features[1], descriptor[1])])
}

/// The archive: its members by increasing id, and each non-empty cell's members (indices into them), best
/// first.
#[derive(Clone, Debug)]
pub struct Archive<G> {
    /// The policies held, by increasing id.
    pub members: Vec<Individual<G>>,
    /// Each non-empty cell, in (i, j) order, with its members best first (mean return descending, then id).
    pub cells: BTreeMap<Cell, Vec<usize>>,
}

impl<G> Default for Archive<G> {
    fn default() -> Archive<G> {
        Archive {
            members: Vec::new(),
            cells: BTreeMap::new(),
        }
    }
}

/// A grid search's archive with the features that span it: what [`super::Search::grid`] hands back after a
/// generation.
#[derive(Clone, Debug)]
pub struct Grid<G> {
    /// The two behaviour features.
    pub features: Vec<Feature>,
    /// The archive.
    pub archive: Archive<G>,
    /// The search's current members (the NSGA-II pass's population once it runs; the archive's members before).
    pub members: Vec<Individual<G>>,
}

impl<G> Grid<G> {
    /// The cell of policy `id`, a current member or one of the archive, by its mean descriptor.
    pub fn cell_of_policy(&self, id: u64) -> Option<Cell> {
        let find = |ms: &[Individual<G>]| ms.iter().find(|m| m.id == id).map(|m| m.descriptor.mean.clone());
        find(&self.members)
            .or_else(|| find(&self.archive.members))
            .and_then(|d| cell_of(&self.features, &d))
    }
}
