//! Choosing the returned policy after the last generation, as the paper does: among the policies evaluated
//! enough times (at least `min_evaluations` × the largest evaluation count, the authors' code used 0.8),
//! the lowest-complexity one whose mean return is within a tolerance of the best (default), the knee of
//! their Pareto front, or simply the best mean.
//!
//! Tolerance rule: with `best` the largest mean among the candidates, a candidate qualifies when
//! `mean ≥ best − tolerance · |best|`; when `best == 0` the scale is the spread (max − min) of the
//! candidates' means instead, so the rule never degenerates to "exactly the best". Among the qualifying
//! ones the lowest complexity wins, then the higher mean, then the lower id.
//!
//! A candidate whose mean is not finite never qualifies under any rule. The engine never passes one (a policy
//! with a non-finite return is invalid and dropped before selection, see [`crate::eval::ucb`]), but the picker does
//! not rely on it: a NaN would otherwise order above every number and leave no candidate "within tolerance".
//!
//! In the run configuration `pick` is one top-level value in one of these forms ([`PICK_FORMS`]):
//! `pick = "knee"`, `pick = "best"`, `pick = { tolerance = 0.02 }`, and with the evaluation floor spelled out,
//! `pick = { tolerance = 0.02, min_evaluations = 0.8 }` or `pick = { rule = "knee", min_evaluations = 0.8 }`
//! (`[pick]` with the same keys is the same table). Left out, `min_evaluations` is 0.8 and the rule is the
//! tolerance 0.02. The configuration is written back in the explicit table form.

use std::fmt;

use serde::de::{self, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::population::Individual;
use crate::search::select;

/// How the returned policy is chosen among the well-evaluated candidates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PickRule {
    /// The knee of the candidates' Pareto front: the member farthest from the line joining its two
    /// extremes (lowest complexity, best mean), in objectives normalised to [0, 1].
    Knee,
    /// The highest mean return (ties: lower complexity, then lower id).
    Best,
    /// The lowest complexity whose mean is within `tolerance` (relative, see the module doc) of the best.
    Tolerance(f64),
}

/// The `pick` value of the run configuration (its TOML forms are in the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct PickConfig {
    /// Which rule chooses among the well-evaluated candidates.
    pub rule: PickRule,
    /// Candidates need at least this fraction of the largest evaluation count in the final population.
    pub min_evaluations: f64,
}

/// The default tolerance of the tolerance rule (2 % of the best mean).
pub(crate) const DEFAULT_TOLERANCE: f64 = 0.02;

/// The default evaluation floor (the authors' code: 0.8 × the largest evaluation count).
pub(crate) const DEFAULT_MIN_EVALUATIONS: f64 = 0.8;

/// The accepted forms of `pick`, quoted by every error about it.
pub const PICK_FORMS: &str = "pick = \"knee\", \"best\", { tolerance = 0.02 }, { tolerance = 0.02, \
                              min_evaluations = 0.8 } or { rule = \"knee\" | \"best\", min_evaluations = 0.8 }";

impl Default for PickConfig {
    fn default() -> PickConfig {
        PickConfig {
            rule: PickRule::Tolerance(DEFAULT_TOLERANCE),
            min_evaluations: DEFAULT_MIN_EVALUATIONS,
        }
    }
}

impl Serialize for PickConfig {
    /// Always the explicit table: `{ tolerance = t, min_evaluations = m }` or `{ rule = "…", min_evaluations = m }`.
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(2))?;
        match self.rule {
            PickRule::Knee => map.serialize_entry("rule", "knee")?,
            PickRule::Best => map.serialize_entry("rule", "best")?,
            PickRule::Tolerance(t) => map.serialize_entry("tolerance", &t)?,
        }
        map.serialize_entry("min_evaluations", &self.min_evaluations)?;
        map.end()
    }
}

impl<'de> Deserialize<'de> for PickConfig {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<PickConfig, D::Error> {
        deserializer.deserialize_any(PickVisitor)
    }
}

/// Reads the forms listed in [`PICK_FORMS`]; every error names the key and the accepted forms.
struct PickVisitor;

/// The rule named by a string (`"knee"`, `"best"`), or an error quoting the accepted forms.
fn named_rule<E: de::Error>(key: &str, name: &str) -> Result<PickRule, E> {
    match name {
        "knee" => Ok(PickRule::Knee),
        "best" => Ok(PickRule::Best),
        "tolerance" => Err(E::custom(format!(
            "{key} = \"tolerance\" needs its value: write pick = {{ tolerance = 0.02 }} (accepted: {PICK_FORMS})"
        ))),
        other => Err(E::custom(format!(
            "{key} = \"{other}\" is not a rule (accepted: {PICK_FORMS})"
        ))),
    }
}

/// A number for `pick.KEY` (an integer is taken as the same number), or an error naming the key.
fn number<'de, A: MapAccess<'de>>(map: &mut A, key: &str) -> Result<f64, A::Error> {
    map.next_value::<f64>()
        .map_err(|e| de::Error::custom(format!("pick.{key} must be a number: {e}")))
}

/// The value of `pick.rule`: a rule name (or, as configurations written before `pick` became one value
/// held it, `{ tolerance = t }`).
struct RuleValue(PickRule);

impl<'de> Deserialize<'de> for RuleValue {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<RuleValue, D::Error> {
        struct RuleVisitor;
        impl<'de> Visitor<'de> for RuleVisitor {
            type Value = RuleValue;

            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "pick.rule = \"knee\" or \"best\" ({PICK_FORMS})")
            }

            fn visit_str<E: de::Error>(self, v: &str) -> Result<RuleValue, E> {
                named_rule("pick.rule", v).map(RuleValue)
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<RuleValue, A::Error> {
                let mut tolerance = None;
                while let Some(key) = map.next_key::<String>()? {
                    if key != "tolerance" || tolerance.is_some() {
                        return Err(de::Error::custom(format!(
                            "pick.rule: unexpected key `{key}` (accepted: {PICK_FORMS})"
                        )));
                    }
                    tolerance = Some(number(&mut map, "rule.tolerance")?);
                }
                tolerance.map(|t| RuleValue(PickRule::Tolerance(t))).ok_or_else(|| {
                    de::Error::custom(format!("pick.rule = {{}} names no rule (accepted: {PICK_FORMS})"))
                })
            }
        }
        deserializer.deserialize_any(RuleVisitor)
    }
}

impl<'de> Visitor<'de> for PickVisitor {
    type Value = PickConfig;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(PICK_FORMS)
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<PickConfig, E> {
        Ok(PickConfig {
            rule: named_rule("pick", v)?,
            ..PickConfig::default()
        })
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<PickConfig, A::Error> {
        let (mut rule, mut tolerance, mut min_evaluations) = (None, None, None);
        while let Some(key) = map.next_key::<String>()? {
            let duplicate = match key.as_str() {
                "rule" => rule.replace(map.next_value::<RuleValue>()?.0).is_some(),
                "tolerance" => tolerance.replace(number(&mut map, "tolerance")?).is_some(),
                "min_evaluations" => min_evaluations.replace(number(&mut map, "min_evaluations")?).is_some(),
                other => {
                    return Err(de::Error::custom(format!(
                        "unknown key pick.{other} (accepted: {PICK_FORMS})"
                    )));
                }
            };
            if duplicate {
                return Err(de::Error::custom(format!("pick.{key} is given twice")));
            }
        }
        let rule = match (rule, tolerance) {
            (Some(_), Some(_)) => {
                return Err(de::Error::custom(format!(
                    "pick.rule and pick.tolerance are two rules: give one (accepted: {PICK_FORMS})"
                )));
            }
            (Some(r), None) => r,
            (None, Some(t)) => PickRule::Tolerance(t),
            (None, None) => PickRule::Tolerance(DEFAULT_TOLERANCE),
        };
        Ok(PickConfig {
            rule,
            min_evaluations: min_evaluations.unwrap_or(DEFAULT_MIN_EVALUATIONS),
        })
    }
}

/// A policy of the final population, as the picker sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Policy id (final tie-break, lower first).
    pub id: u64,
    /// Mean training return.
    pub mean: f64,
    /// Number of training episodes.
    pub evaluations: u64,
    /// Complexity (lower is simpler).
    pub complexity: u32,
}

/// Why no policy could be picked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PickError {
    /// The population was empty, or held no candidate with a finite mean.
    #[error("cannot pick a policy: the population holds no candidate with a finite mean return")]
    Empty,
    /// A tolerance that is negative or not finite.
    #[error("pick.tolerance must be a finite number ≥ 0, got {0}")]
    BadTolerance(f64),
    /// An evaluation fraction outside [0, 1].
    #[error("pick.min_evaluations must lie in [0, 1], got {0}")]
    BadFraction(f64),
}

impl PickConfig {
    /// Checks the parameters.
    pub(crate) fn validate(&self) -> Result<(), PickError> {
        if let PickRule::Tolerance(t) = self.rule
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(PickError::BadTolerance(t));
        }
        if !(0.0..=1.0).contains(&self.min_evaluations) {
            return Err(PickError::BadFraction(self.min_evaluations));
        }
        Ok(())
    }
}

/// Indices of the candidates with a finite mean evaluated at least `fraction` × the largest evaluation count
/// among those.
pub(crate) fn well_evaluated(candidates: &[Candidate], fraction: f64) -> Vec<usize> {
    let finite = |c: &Candidate| c.mean.is_finite();
    let max = candidates
        .iter()
        .filter(|c| finite(c))
        .map(|c| c.evaluations)
        .max()
        .unwrap_or(0);
    let needed = fraction * max as f64;
    (0..candidates.len())
        .filter(|&i| finite(&candidates[i]) && candidates[i].evaluations as f64 >= needed)
        .collect()
}

/// Index (into `candidates`) of the chosen policy.
pub fn pick(candidates: &[Candidate], cfg: &PickConfig) -> Result<usize, PickError> {
    cfg.validate()?;
    let pool = well_evaluated(candidates, cfg.min_evaluations);
    if pool.is_empty() {
        return Err(PickError::Empty);
    }
    let c = |i: usize| &candidates[i];
    // Higher mean, then lower complexity, then lower id.
    let better = |a: usize, b: usize| {
        c(b).mean
            .total_cmp(&c(a).mean)
            .then(c(a).complexity.cmp(&c(b).complexity))
            .then(c(a).id.cmp(&c(b).id))
    };
    let best = *pool.iter().min_by(|&&a, &&b| better(a, b)).expect("pool is not empty");
    Ok(match cfg.rule {
        PickRule::Best => best,
        PickRule::Tolerance(tol) => {
            let best_mean = c(best).mean;
            let scale = if best_mean != 0.0 {
                best_mean.abs()
            } else {
                let lo = pool.iter().map(|&i| c(i).mean).fold(f64::INFINITY, f64::min);
                best_mean - lo
            };
            let threshold = best_mean - tol * scale;
            // With finite means and tol ≥ 0 the best always qualifies; falling back to it keeps this panic-free.
            pool.iter()
                .copied()
                .filter(|&i| c(i).mean >= threshold)
                .min_by(|&a, &b| c(a).complexity.cmp(&c(b).complexity).then(better(a, b)))
                .unwrap_or(best)
        }
        PickRule::Knee => knee(candidates, &pool),
    })
}

/// The pick's order over `candidates`: its choice, then its choice among the rest, and so on, until the rest
/// holds no candidate it can choose (the final phase validates and tunes in this order, [`crate::finish`]).
pub fn pick_order(candidates: &[Candidate], cfg: &PickConfig) -> Vec<usize> {
    let mut left: Vec<usize> = (0..candidates.len()).collect();
    let mut order = Vec::with_capacity(left.len());
    while !left.is_empty() {
        let pool: Vec<Candidate> = left.iter().map(|&i| candidates[i]).collect();
        let Ok(k) = pick(&pool, cfg) else { break };
        order.push(left.remove(k));
    }
    order
}

/// The knee of the Pareto front of `pool` (see [`PickRule::Knee`]).
fn knee(candidates: &[Candidate], pool: &[usize]) -> usize {
    let points: Vec<[f64; 2]> = pool
        .iter()
        .map(|&i| [candidates[i].mean, -f64::from(candidates[i].complexity)])
        .collect();
    let front: Vec<usize> = select::non_dominated_sort(&points)[0]
        .iter()
        .map(|&k| pool[k])
        .collect();
    let (mut lo_m, mut hi_m, mut lo_c, mut hi_c) = (f64::INFINITY, f64::NEG_INFINITY, u32::MAX, 0u32);
    for &i in &front {
        lo_m = lo_m.min(candidates[i].mean);
        hi_m = hi_m.max(candidates[i].mean);
        lo_c = lo_c.min(candidates[i].complexity);
        hi_c = hi_c.max(candidates[i].complexity);
    }
    let span_m = if hi_m > lo_m { hi_m - lo_m } else { 1.0 };
    let span_c = if hi_c > lo_c { f64::from(hi_c - lo_c) } else { 1.0 };
    // Normalised: x = simplicity (1 = simplest), y = score (1 = best). The extremes are (1, 0) and (0, 1);
    // the distance to the line x + y = 1 is proportional to x + y − 1.
    let gain = |i: usize| {
        let x = f64::from(hi_c - candidates[i].complexity) / span_c;
        let y = (candidates[i].mean - lo_m) / span_m;
        x + y - 1.0
    };
    *front
        .iter()
        .min_by(|&&a, &&b| {
            gain(b)
                .total_cmp(&gain(a))
                .then(candidates[b].mean.total_cmp(&candidates[a].mean))
                .then(candidates[a].complexity.cmp(&candidates[b].complexity))
                .then(candidates[a].id.cmp(&candidates[b].id))
        })
        .expect("a non-empty pool has a non-empty front")
}

impl<G> Individual<G> {
    /// This policy as the pick sees it on its training returns.
    pub(crate) fn candidate(&self) -> Candidate {
        Candidate {
            id: self.id,
            mean: self.stats.mean,
            evaluations: self.stats.n,
            complexity: self.complexity,
        }
    }
}
