//! A linear teacher for the initial population (`[teacher]`): before generation 0 is evaluated, CMA-ES searches
//! the gains of a linear feedback, `output_j = Σ_i w_ji · observation_i`, on episode returns, and the policy it
//! ends with joins the initial population as an ordinary member ([`Genome::linear`]: for tree GP one balanced sum
//! of `w·x` terms per output), beside the best candidate of its last generation. Evolution then keeps,
//! simplifies or drops them like any other member: the teacher is only a seed, never the objective (the paper's
//! Table 4 found imitation as the objective worse than direct GP).
//!
//! Why: for many control tasks a linear feedback is most of a good policy (Mania, Guy and Recht, "Simple random
//! search of static linear policies is competitive for reinforcement learning", NeurIPS 2018), and an evolution
//! strategy over its few gains finds one in a few thousand episodes, where tree GP, whose constants move only
//! by mutation, needs hundreds of generations to line up four or five terms with the right gains
//! (InvertedDoublePendulum-v5 in docs/results.md, "A linear teacher").
//!
//! The strategy is CMA-ES (Hansen and Ostermeier, "Completely derandomized self-adaptation in evolution
//! strategies", Evolutionary Computation 2001), with the update and default settings of Hansen's tutorial ("The
//! CMA evolution strategy: a tutorial", arXiv:1604.00772), sampling through the Cholesky factor of the
//! covariance (`C = L·Lᵀ`, so a candidate is `m + σ·L·z` and the step-size path whitens with `L⁻¹`). Per
//! CMA-ES generation `t`:
//!
//! - the λ = `population` candidates `x_k = m + σ·L·z_k`, `z_k ~ N(0, I)`, from `m = 0` and `σ = sigma`;
//! - every candidate plays the same `candidate_episodes` episodes, seeds [`seeds::teacher_seed`]`(run, t, e)`:
//!   common random numbers within a generation, so the ranking sees what the gains do rather than which initial
//!   states were drawn; new ones in each generation, so no candidate is fitted to a fixed set of states;
//! - the candidates are ranked by mean return (an invalid or uncompilable one last, ties to the lower index),
//!   and `m`, the paths, `C` and `σ` move as the tutorial says.
//!
//! It runs the whole generations `episodes` covers (`⌊episodes / (population · candidate_episodes)⌋`), one
//! evaluator batch each, so its result is the same for any number of workers. The random stream is the portable
//! [`gprl_core::rng`] stream of [`seeds::teacher_rng`], so the teacher is the same on every machine (the reason
//! the `cmaes` crate, which draws from `rand`'s generators, is not used; see [`crate::tune`]).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::cmaes::Cmaes;
use crate::eval::Spend;
use crate::eval::{EpisodeJob, EpisodeResult, PolicyCode};
use crate::genome::{Genome, Shape};
use crate::invalid::Invalid;
use crate::seeds;

/// Most candidates per CMA-ES generation, episodes per candidate ([`crate::tune::bound`]'s limit), or CMA-ES
/// generations: far past what helps, small enough that a typo cannot queue billions of jobs.
pub(crate) const MAX_TEACHER: u64 = crate::tune::MAX_TUNING;

/// Most gains (observations × outputs) the teacher searches: its covariance matrix has the square of it, and
/// past a few hundred gains CMA-ES needs far more episodes than a seed is worth.
pub const MAX_TEACHER_GAINS: usize = 1000;

/// The `[teacher]` section. Absent (or `episodes = 0`), off; present, each key it leaves out has its
/// [`Default`] value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherConfig {
    /// The most episodes the teacher spends (0: off); it runs the whole CMA-ES generations they cover. They count
    /// in the run's training episodes (generation 0's) and in its budget.
    pub episodes: u64,
    /// Candidates per CMA-ES generation (λ; the best half, μ = λ/2, moves the mean).
    pub population: usize,
    /// The starting step size σ, in the gains' own unit (every gain starts at 0).
    pub sigma: f64,
    /// Episodes each candidate plays per CMA-ES generation (the same seeds for all of them).
    pub candidate_episodes: u32,
}

impl Default for TeacherConfig {
    /// Off; the other keys hold the values a section that only sets `episodes` gets (chosen on
    /// InvertedDoublePendulum-v5 and LunarLanderContinuous-v3, docs/results.md).
    fn default() -> TeacherConfig {
        TeacherConfig {
            episodes: 0,
            population: 16,
            sigma: 0.3,
            candidate_episodes: 1,
        }
    }
}

impl TeacherConfig {
    /// Whether the teacher is off (then the configuration file leaves the section out, as before it existed).
    pub fn is_off(&self) -> bool {
        self.episodes == 0
    }

    /// Episodes per CMA-ES generation.
    fn per_generation(&self) -> u64 {
        (self.population as u64).saturating_mul(u64::from(self.candidate_episodes))
    }

    /// The CMA-ES generations the teacher runs.
    pub fn generations(&self) -> u64 {
        if self.is_off() {
            return 0;
        }
        self.episodes / self.per_generation().max(1)
    }

    /// The episodes the teacher spends: its whole generations' (0 when off).
    pub fn max_episodes(&self) -> u64 {
        self.generations().saturating_mul(self.per_generation())
    }

    /// Checks the section; the error names the key, its value and what is allowed.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        if self.is_off() {
            return Ok(());
        }
        crate::tune::bound("teacher.population", self.population as u64, 4)?;
        crate::tune::bound("teacher.candidate_episodes", u64::from(self.candidate_episodes), 1)?;
        if !(self.sigma.is_finite() && self.sigma > 0.0 && self.sigma <= 100.0) {
            return Err(Invalid::new(
                "teacher.sigma",
                &self.sigma,
                "must be a number in (0, 100]",
            ));
        }
        if self.episodes < self.per_generation() {
            return Err(Invalid::new(
                "teacher.episodes",
                &self.episodes,
                format!(
                    "buys no CMA-ES generation: one takes teacher.population × teacher.candidate_episodes = {} \
                     episodes",
                    self.per_generation()
                ),
            ));
        }
        if self.generations() > MAX_TEACHER {
            return Err(Invalid::new(
                "teacher.episodes",
                &self.episodes,
                format!("buys more than {MAX_TEACHER} CMA-ES generations; raise teacher.population or lower it"),
            ));
        }
        Ok(())
    }
}

/// What the teacher produced.
#[derive(Clone, Debug)]
pub struct Taught<G> {
    /// The policies for the initial population: the strategy's final mean, then the best candidate of its last
    /// generation when that is another policy.
    pub genomes: Vec<G>,
    /// What it spent.
    pub spend: Spend,
    /// CMA-ES generations run.
    pub generations: u64,
    /// The best candidate's mean return in the last generation (`None` when none was valid).
    pub last_best: Option<f64>,
}

/// Why the teacher cannot serve a run.
#[derive(Debug, thiserror::Error)]
pub enum TeacherError {
    /// The genome has no linear form, and why.
    #[error("no linear policy for the teacher to tune: {0}")]
    NoLinearForm(String),
    /// Too many gains.
    #[error(
        "a linear policy over {inputs} observations and {outputs} outputs has {gains} gains, more than the {max} \
         the teacher searches"
    )]
    TooManyGains {
        /// Observations.
        inputs: usize,
        /// Outputs.
        outputs: usize,
        /// Their product.
        gains: usize,
        /// [`MAX_TEACHER_GAINS`].
        max: usize,
    },
}

/// The linear policy the teacher tunes for `shape` under the genome settings `genome`, all gains 0, or why
/// there is none.
pub fn template<G: Genome>(shape: &Shape, genome: &G::Config) -> Result<G, TeacherError> {
    let gains = shape.n_inputs.saturating_mul(shape.n_outputs);
    if gains > MAX_TEACHER_GAINS {
        return Err(TeacherError::TooManyGains {
            inputs: shape.n_inputs,
            outputs: shape.n_outputs,
            gains,
            max: MAX_TEACHER_GAINS,
        });
    }
    G::linear(shape, genome).map_err(TeacherError::NoLinearForm)
}

/// Runs the teacher (module doc) from `template` (its constants are the gains, [`Genome::constants`]) through
/// `simulate` (one batch per CMA-ES generation, candidates in order, each candidate's episodes together;
/// results in job order).
pub fn teach<G: Genome, E>(
    template: &G,
    shape: &Shape,
    cfg: &TeacherConfig,
    run_seed: u64,
    simulate: &mut dyn FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, E>,
) -> Result<Taught<G>, E> {
    let mut es = Cmaes::new(
        &template.constants(),
        cfg.sigma,
        cfg.population,
        seeds::teacher_rng(run_seed),
    );
    let compile = |x: &[f64]| -> Option<(G, Arc<PolicyCode>)> {
        let g = template.with_constants(x)?;
        let code = g.compile(shape).ok()?.encode();
        Some((g, Arc::new(PolicyCode::new(code))))
    };
    let e = u64::from(cfg.candidate_episodes);
    let mut spend = Spend::default();
    let mut last: Option<(f64, G)> = None;
    let generations = cfg.generations();
    for t in 0..generations {
        let candidates: Vec<Option<(G, Arc<PolicyCode>)>> = es.ask().iter().map(|x| compile(x)).collect();
        let mut jobs = Vec::new();
        for (_, code) in candidates.iter().flatten() {
            jobs.extend((0..e).map(|i| EpisodeJob {
                policy: code.clone(),
                seed: seeds::teacher_seed(run_seed, t, i),
                descriptor_indices: Vec::new(),
            }));
        }
        let results = if jobs.is_empty() { Vec::new() } else { simulate(jobs)? };
        spend.batches += u64::from(!results.is_empty());
        let mut at = 0usize;
        let mut scores = Vec::with_capacity(candidates.len());
        let mut best: Option<(f64, usize)> = None;
        for (k, c) in candidates.iter().enumerate() {
            if c.is_none() {
                scores.push(f64::NEG_INFINITY);
                continue;
            }
            let st = spend.played(&results[at..at + e as usize]);
            at += e as usize;
            let score = if st.is_valid() { st.mean } else { f64::NEG_INFINITY };
            if score > f64::NEG_INFINITY && best.is_none_or(|(b, _)| score > b) {
                best = Some((score, k));
            }
            scores.push(score);
        }
        if t + 1 == generations {
            last = best.and_then(|(s, k)| candidates[k].as_ref().map(|(g, _)| (s, g.clone())));
        }
        es.tell(&scores);
    }
    let mut genomes = Vec::new();
    if let Some(g) = template.with_constants(es.mean()) {
        genomes.push(g);
    }
    let last_best = last.as_ref().map(|(s, _)| *s);
    if let Some((_, g)) = last
        && genomes.first().is_none_or(|m| m.constants() != g.constants())
    {
        genomes.push(g);
    }
    Ok(Taught {
        genomes,
        spend,
        generations,
        last_best,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tree_template_is_a_weighted_sum_of_every_observation_per_output() {
        use crate::genome::tree::{Team, TreeConfig};
        let shape = Shape {
            n_inputs: 24,
            kind: gprl_core::bytecode::ActionKind::Continuous,
            n_outputs: 4,
        };
        let cfg = TreeConfig::default();
        let t: Team = template(&shape, &cfg).unwrap();
        assert_eq!(t.constants(), vec![0.0; 96]);
        // Balanced: 24 terms at a height of 6 (sums at depths 0 to 4, the products at 5, their leaves at 6), below
        // max_height 17.
        assert!(t.trees.iter().all(|tree| tree.height() == 6), "{t:?}");
        // Output j is Σ_i w_ji·x_i with the weights in output-major, then input order.
        let w: Vec<f64> = (0..96).map(|k| k as f64 * 0.25 - 3.0).collect();
        let g = t.with_constants(&w).unwrap();
        let x: Vec<f64> = (0..24).map(|i| (i as f64).sin()).collect();
        let out = g.eval(&x);
        for (j, o) in out.iter().enumerate() {
            let dot: f64 = (0..24).map(|i| w[24 * j + i] * x[i]).sum();
            assert!((o - dot).abs() < 1e-9, "output {j}: {o} against {dot}");
        }
        assert!(Genome::compile(&g, &shape).is_ok());
        // A tree GP whose max_height cannot hold the sum has no template.
        let low = TreeConfig {
            max_height: 4,
            init_depth_max: 2,
            mutation_depth_max: 2,
            ..TreeConfig::default()
        };
        let err = template::<Team>(&shape, &low).unwrap_err().to_string();
        assert!(err.contains("a tree of height 6, above tree.max_height = 4"), "{err}");
    }

    #[test]
    fn the_configuration_names_its_bad_keys() {
        let on = TeacherConfig {
            episodes: 1000,
            ..TeacherConfig::default()
        };
        assert!(on.validate().is_ok());
        assert_eq!(on.generations(), 62);
        assert_eq!(on.max_episodes(), 992);
        assert_eq!(TeacherConfig::default().max_episodes(), 0);
        for (cfg, key) in [
            (
                TeacherConfig {
                    population: 3,
                    ..on.clone()
                },
                "teacher.population",
            ),
            (
                TeacherConfig {
                    candidate_episodes: 0,
                    ..on.clone()
                },
                "teacher.candidate_episodes",
            ),
            (
                TeacherConfig {
                    sigma: 0.0,
                    ..on.clone()
                },
                "teacher.sigma",
            ),
            (
                TeacherConfig {
                    sigma: f64::INFINITY,
                    ..on.clone()
                },
                "teacher.sigma",
            ),
            (
                TeacherConfig {
                    episodes: 15,
                    ..on.clone()
                },
                "teacher.episodes",
            ),
            (
                TeacherConfig {
                    episodes: u64::MAX,
                    population: 4,
                    ..on.clone()
                },
                "teacher.episodes",
            ),
        ] {
            assert_eq!(cfg.validate().unwrap_err().key, key, "{cfg:?}");
        }
        // Off, the other keys are not looked at.
        assert!(
            TeacherConfig {
                population: 0,
                ..TeacherConfig::default()
            }
            .validate()
            .is_ok()
        );
    }
}
