//! CMA-ES (Hansen and Ostermeier, "Completely derandomized self-adaptation in evolution strategies",
//! Evolutionary Computation 2001) as ask and tell, with the update and default settings of Hansen's tutorial
//! ("The CMA evolution strategy: a tutorial", arXiv:1604.00772), sampling through the Cholesky factor of the
//! covariance (`C = L·Lᵀ`, so a candidate is `m + σ·L·z` and the step-size path whitens with `L⁻¹`). Candidates
//! are ranked by score (higher is better; NaN and −∞ last, ties to the lower index), and the best μ = λ/2 with a
//! score move the mean, the paths, `C` and `σ`.
//!
//! The strategy knows nothing of episodes: the linear teacher ([`crate::teacher`]) and the constant tuning
//! ([`crate::tune`], `strategy = "cmaes"`) score its candidates. Its random stream is a portable
//! [`gprl_core::rng`] stream, so a search is the same on every machine (the `cmaes` crate draws from `rand`'s
//! generators, whose streams `rand` does not promise to keep across versions and platforms).

use gprl_core::rng::{PortableRng, normal};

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
    fn cholesky_factors_and_solves() {
        let a = [4.0, 2.0, 2.0, 3.0];
        let l = cholesky(&a, 2).unwrap();
        assert_eq!(l, vec![2.0, 0.0, 1.0, 2f64.sqrt()]);
        let y = lower_times(&l, 2, &[1.0, -1.0]);
        assert_eq!(lower_solve(&l, 2, &y), vec![1.0, -1.0]);
        assert!(cholesky(&[1.0, 2.0, 2.0, 1.0], 2).is_none(), "not positive definite");
    }
}
