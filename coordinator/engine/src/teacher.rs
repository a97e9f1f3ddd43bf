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

use gprl_core::rng::{PortableRng, normal};
use serde::{Deserialize, Serialize};

use crate::eval::Spend;
use crate::eval::ucb::ReturnStats;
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

/// CMA-ES as ask and tell (module doc): a pure function of its start, its settings and its random stream.
#[derive(Clone, Debug)]
pub struct Cmaes {
    /// Dimensions.
    n: usize,
    /// Candidates per generation (λ).
    lambda: usize,
    /// The recombination weights of the best μ = λ/2, positive, summing to 1.
    weights: Vec<f64>,
    /// The variance-effective selection mass, `1 / Σ w_i²`.
    mueff: f64,
    /// Learning rate of the rank-one path.
    cc: f64,
    /// Learning rate of the step-size path.
    cs: f64,
    /// Learning rate of the rank-one update.
    c1: f64,
    /// Learning rate of the rank-μ update.
    cmu: f64,
    /// Damping of the step-size update.
    damps: f64,
    /// E‖N(0, I)‖, approximated.
    chi_n: f64,
    /// The mean.
    mean: Vec<f64>,
    /// The step size.
    sigma: f64,
    /// The covariance, row-major n × n.
    cov: Vec<f64>,
    /// Its lower Cholesky factor, row-major, for the current generation.
    chol: Vec<f64>,
    /// The rank-one evolution path.
    pc: Vec<f64>,
    /// The step-size evolution path (whitened).
    ps: Vec<f64>,
    /// Generations told so far.
    generation: u32,
    /// The steps `L·z_k` of the candidates last asked for.
    steps: Vec<Vec<f64>>,
    /// Where the candidates come from.
    rng: PortableRng,
}

/// The most σ may grow to or shrink to, so a run of failures or successes never leaves the finite numbers.
const SIGMA_RANGE: (f64, f64) = (1e-12, 1e12);

impl Cmaes {
    /// A strategy over `mean0.len()` dimensions from `mean0` with step size `sigma`, `lambda` candidates per
    /// generation (at least 2) and the random stream `rng`.
    pub fn new(mean0: &[f64], sigma: f64, lambda: usize, rng: PortableRng) -> Cmaes {
        let n = mean0.len();
        let nf = n as f64;
        let lambda = lambda.max(2);
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu).map(|i| (mu as f64 + 0.5).ln() - (i as f64).ln()).collect();
        let total: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / total).collect();
        let mueff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let c1 = 2.0 / ((nf + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(2.0 * (mueff - 2.0 + 1.0 / mueff) / ((nf + 2.0).powi(2) + mueff));
        let damps = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Cmaes {
            n,
            lambda,
            weights,
            mueff,
            cc,
            cs,
            c1,
            cmu,
            damps,
            chi_n,
            mean: mean0.to_vec(),
            sigma,
            cov: identity(n),
            chol: identity(n),
            pc: vec![0.0; n],
            ps: vec![0.0; n],
            generation: 0,
            steps: Vec::new(),
            rng,
        }
    }

    /// The mean: the strategy's estimate of the best point.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The step size.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// This generation's λ candidates (one normal draw per dimension and candidate, in order).
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        // A covariance that lost positive definiteness to rounding starts over from the identity.
        self.chol = cholesky(&self.cov, self.n).unwrap_or_else(|| {
            self.cov = identity(self.n);
            self.pc.iter_mut().for_each(|v| *v = 0.0);
            self.ps.iter_mut().for_each(|v| *v = 0.0);
            identity(self.n)
        });
        let n = self.n;
        self.steps = (0..self.lambda)
            .map(|_| {
                let z: Vec<f64> = (0..n).map(|_| normal(&mut self.rng)).collect();
                lower_times(&self.chol, n, &z)
            })
            .collect();
        self.steps
            .iter()
            .map(|y| self.mean.iter().zip(y).map(|(m, y)| m + self.sigma * y).collect())
            .collect()
    }

    /// The scores of the candidates of the last [`Cmaes::ask`], in its order (higher is better; NaN counts as
    /// the worst): moves the mean, the paths, the covariance and the step size.
    pub fn tell(&mut self, scores: &[f64]) {
        assert_eq!(scores.len(), self.steps.len(), "one score per candidate asked for");
        let key = |s: f64| if s.is_nan() { f64::NEG_INFINITY } else { s };
        let mut order: Vec<usize> = (0..scores.len()).collect();
        order.sort_by(|&a, &b| key(scores[b]).total_cmp(&key(scores[a])).then(a.cmp(&b)));
        let n = self.n;
        // The best μ, but only those with a score: a failed candidate's step says nothing about where to go, so
        // the weights are renormalised over the valid ones among the μ, and with none the generation is spent and
        // the strategy stays where it was.
        let best: Vec<(f64, &Vec<f64>)> = order
            .iter()
            .zip(&self.weights)
            .filter(|&(&i, _)| key(scores[i]) > f64::NEG_INFINITY)
            .map(|(&i, &w)| (w, &self.steps[i]))
            .collect();
        if best.is_empty() {
            self.generation += 1;
            return;
        }
        // Renormalised only when some were dropped: with all μ valid the weights are the tutorial's, bit for bit.
        let best: Vec<(f64, &Vec<f64>)> = if best.len() < self.weights.len() {
            let total: f64 = best.iter().map(|(w, _)| w).sum();
            best.into_iter().map(|(w, y)| (w / total, y)).collect()
        } else {
            best
        };
        let mut yw = vec![0.0; n];
        for (w, y) in &best {
            for (acc, v) in yw.iter_mut().zip(y.iter()) {
                *acc += w * v;
            }
        }
        let mean: Vec<f64> = self.mean.iter().zip(&yw).map(|(m, y)| m + self.sigma * y).collect();
        if mean.iter().any(|v| !v.is_finite()) {
            // Nothing finite to move to: the generation is spent and the strategy stays where it was.
            self.generation += 1;
            return;
        }
        self.mean = mean;
        let white = lower_solve(&self.chol, n, &yw);
        let (cs, cc, mueff) = (self.cs, self.cc, self.mueff);
        for (p, v) in self.ps.iter_mut().zip(&white) {
            *p = (1.0 - cs) * *p + (cs * (2.0 - cs) * mueff).sqrt() * v;
        }
        let ps_norm = norm(&self.ps);
        self.generation += 1;
        let decay = 1.0 - (1.0 - cs).powi(2 * self.generation as i32);
        let hsig = ps_norm / decay.sqrt() / self.chi_n < 1.4 + 2.0 / (n as f64 + 1.0);
        let h = if hsig { 1.0 } else { 0.0 };
        for (p, v) in self.pc.iter_mut().zip(&yw) {
            *p = (1.0 - cc) * *p + h * (cc * (2.0 - cc) * mueff).sqrt() * v;
        }
        let (c1, cmu) = (self.c1, self.cmu);
        // Without hsig the rank-one update lost the path's share; the tutorial gives it back to C.
        let keep = 1.0 - c1 - cmu + (1.0 - h) * c1 * cc * (2.0 - cc);
        for r in 0..n {
            for c in 0..n {
                let rank_mu: f64 = best.iter().map(|(w, y)| w * y[r] * y[c]).sum();
                let v = keep * self.cov[r * n + c] + c1 * self.pc[r] * self.pc[c] + cmu * rank_mu;
                self.cov[r * n + c] = v;
            }
        }
        let sigma = self.sigma * ((self.cs / self.damps) * (ps_norm / self.chi_n - 1.0)).exp();
        self.sigma = if sigma.is_finite() {
            sigma.clamp(SIGMA_RANGE.0, SIGMA_RANGE.1)
        } else {
            SIGMA_RANGE.1
        };
    }
}

/// The n × n identity, row-major.
fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

/// The Euclidean norm.
fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The lower Cholesky factor of the symmetric n × n matrix `a` (row-major), or `None` when `a` is not
/// (numerically) positive definite.
fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            if i == j {
                let d = a[i * n + i] - s;
                if !(d > 0.0 && d.is_finite()) {
                    return None;
                }
                l[i * n + i] = d.sqrt();
            } else {
                l[i * n + j] = (a[i * n + j] - s) / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// `L·z` for the lower-triangular `l`.
fn lower_times(l: &[f64], n: usize, z: &[f64]) -> Vec<f64> {
    (0..n).map(|i| (0..=i).map(|k| l[i * n + k] * z[k]).sum()).collect()
}

/// The `u` with `L·u = y` for the lower-triangular `l` (forward substitution).
fn lower_solve(l: &[f64], n: usize, y: &[f64]) -> Vec<f64> {
    let mut u = vec![0.0; n];
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i * n + k] * u[k]).sum();
        u[i] = (y[i] - s) / l[i * n + i];
    }
    u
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
            let mut st = ReturnStats::default();
            for r in &results[at..at + e as usize] {
                st.push(r.episode_return);
                spend.episodes += 1;
                spend.steps = spend.steps.saturating_add(r.steps);
            }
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
    use gprl_core::rng::rng_from_seed;

    /// A concave quadratic with its maximum 0 at (3, −2, 0.5), badly scaled.
    fn quadratic(x: &[f64]) -> f64 {
        -((x[0] - 3.0).powi(2) + 100.0 * (x[1] + 2.0).powi(2) + 0.01 * (x[2] - 0.5).powi(2))
    }

    #[test]
    fn cma_es_finds_the_maximum_of_an_ill_conditioned_quadratic() {
        let mut es = Cmaes::new(&[0.0, 0.0, 0.0], 0.5, 10, rng_from_seed(3));
        for _ in 0..400 {
            let xs = es.ask();
            let scores: Vec<f64> = xs.iter().map(|x| quadratic(x)).collect();
            es.tell(&scores);
        }
        let m = es.mean();
        assert!(
            (m[0] - 3.0).abs() < 1e-3 && (m[1] + 2.0).abs() < 1e-3 && (m[2] - 0.5).abs() < 1e-2,
            "{m:?}"
        );
    }

    #[test]
    fn the_strategy_is_a_pure_function_of_its_stream_and_survives_nan_scores() {
        let run = |seed: u64| {
            let mut es = Cmaes::new(&[1.0, 1.0], 0.3, 8, rng_from_seed(seed));
            for t in 0..50 {
                let xs = es.ask();
                // Every third generation's scores are NaN: ranked last, never a crash.
                let scores: Vec<f64> = xs
                    .iter()
                    .map(|x| {
                        if t % 3 == 0 {
                            f64::NAN
                        } else {
                            -(x[0] * x[0] + x[1] * x[1])
                        }
                    })
                    .collect();
                es.tell(&scores);
            }
            (es.mean().to_vec(), es.sigma())
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
        let (m, s) = run(5);
        assert!(
            m.iter().all(|v| v.is_finite() && v.abs() < 0.1) && s.is_finite(),
            "{m:?} {s}"
        );
    }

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
    fn cholesky_factors_and_solves() {
        let a = [4.0, 2.0, 2.0, 3.0];
        let l = cholesky(&a, 2).unwrap();
        assert_eq!(l, vec![2.0, 0.0, 1.0, 2f64.sqrt()]);
        let y = lower_times(&l, 2, &[1.0, -1.0]);
        assert_eq!(lower_solve(&l, 2, &y), vec![1.0, -1.0]);
        assert!(cholesky(&[1.0, 2.0, 2.0, 1.0], 2).is_none(), "not positive definite");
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
