//! NSGA-II (Deb et al. 2002): fast non-dominated sorting, crowding distance, (μ+λ) environmental selection
//! and the binary tournament on (rank, crowding) used to choose parents (DEAP's `selTournamentDCD`).
//!
//! Every objective is *maximised*; callers negate the ones to minimise (complexity). Points are given in a
//! fixed order (the population sorted by policy id) and every tie is broken by that order, so the result is
//! a pure function of the input and the random stream.

use std::cmp::Ordering;

use gprl_core::rng::{PortableRng, below, unit_f64};

/// `a` dominates `b`: at least as good on every objective and strictly better on one (all maximised).
pub(crate) fn dominates<const M: usize>(a: &[f64; M], b: &[f64; M]) -> bool {
    let mut strictly = false;
    for (x, y) in a.iter().zip(b) {
        if x < y {
            return false;
        }
        if x > y {
            strictly = true;
        }
    }
    strictly
}

/// The Pareto front of the points (front 0 of [`non_dominated_sort`]; empty for no points), indices in
/// increasing order.
pub fn first_front<const M: usize>(points: &[[f64; M]]) -> Vec<usize> {
    non_dominated_sort(points).into_iter().next().unwrap_or_default()
}

/// Splits the points into non-dominated fronts (front 0 is the Pareto front). Each front lists indices
/// in increasing order; every index appears in exactly one front.
pub fn non_dominated_sort<const M: usize>(points: &[[f64; M]]) -> Vec<Vec<usize>> {
    let n = points.len();
    // Deb's bookkeeping: who each point dominates, and how many points dominate it.
    let mut dominated_by_me: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut domination_count = vec![0usize; n];
    for i in 0..n {
        for j in (i + 1)..n {
            if dominates(&points[i], &points[j]) {
                dominated_by_me[i].push(j);
                domination_count[j] += 1;
            } else if dominates(&points[j], &points[i]) {
                dominated_by_me[j].push(i);
                domination_count[i] += 1;
            }
        }
    }
    let mut fronts = Vec::new();
    let mut current: Vec<usize> = (0..n).filter(|&i| domination_count[i] == 0).collect();
    while !current.is_empty() {
        let mut next = Vec::new();
        for &i in &current {
            for &j in &dominated_by_me[i] {
                domination_count[j] -= 1;
                if domination_count[j] == 0 {
                    next.push(j);
                }
            }
        }
        next.sort_unstable();
        fronts.push(current);
        current = next;
    }
    fronts
}

/// Crowding distance of each member of `front` (indices into `points`), in the order of `front`.
///
/// As DEAP's `assignCrowdingDist`: per objective, the extremes get +∞ and every interior member adds
/// `(next − prev) / (M · (max − min))`; an objective on which the whole front is equal adds nothing (but
/// its extremes are still +∞). Ties in an objective are ordered by position in `front`.
pub fn crowding_distance<const M: usize>(points: &[[f64; M]], front: &[usize]) -> Vec<f64> {
    let n = front.len();
    let mut distance = vec![0.0; n];
    if n == 0 {
        return distance;
    }
    let mut order: Vec<usize> = (0..n).collect();
    // `m` indexes the objective inside every point, not `points` itself.
    #[allow(clippy::needless_range_loop)]
    for m in 0..M {
        // Stable sort on the value alone: equal values keep their position order (deterministic).
        order.sort_by(|&a, &b| points[front[a]][m].total_cmp(&points[front[b]][m]).then(a.cmp(&b)));
        let lo = points[front[order[0]]][m];
        let hi = points[front[order[n - 1]]][m];
        distance[order[0]] = f64::INFINITY;
        distance[order[n - 1]] = f64::INFINITY;
        if hi == lo {
            continue;
        }
        let norm = M as f64 * (hi - lo);
        for w in order.windows(3) {
            let (prev, cur, next) = (w[0], w[1], w[2]);
            distance[cur] += (points[front[next]][m] - points[front[prev]][m]) / norm;
        }
    }
    distance
}

/// Non-domination rank and crowding distance (within its front) of every point.
#[derive(Clone, Debug, PartialEq)]
pub struct Ranking {
    /// Index of the point's front (0 = Pareto front).
    pub rank: Vec<usize>,
    /// Crowding distance within the point's front.
    pub crowding: Vec<f64>,
    /// The fronts, as returned by [`non_dominated_sort`].
    pub fronts: Vec<Vec<usize>>,
}

/// Ranks all points: fronts, then crowding distance inside each front.
pub fn rank<const M: usize>(points: &[[f64; M]]) -> Ranking {
    let fronts = non_dominated_sort(points);
    let mut rank = vec![0; points.len()];
    let mut crowding = vec![0.0; points.len()];
    for (r, front) in fronts.iter().enumerate() {
        for (&i, d) in front.iter().zip(crowding_distance(points, front)) {
            rank[i] = r;
            crowding[i] = d;
        }
    }
    Ranking { rank, crowding, fronts }
}

/// NSGA-II environmental selection: the indices of the `mu` survivors, in increasing index order.
///
/// Whole fronts are taken in rank order; the front that does not fit is cut by decreasing crowding
/// distance, ties going to the lower index (the older policy, since callers order points by id).
pub fn select<const M: usize>(points: &[[f64; M]], mu: usize) -> Vec<usize> {
    let mut chosen = Vec::with_capacity(mu.min(points.len()));
    for front in non_dominated_sort(points) {
        if chosen.len() >= mu {
            break;
        }
        if chosen.len() + front.len() <= mu {
            chosen.extend_from_slice(&front);
            continue;
        }
        let distance = crowding_distance(points, &front);
        let mut order: Vec<usize> = (0..front.len()).collect();
        order.sort_by(|&a, &b| distance[b].total_cmp(&distance[a]).then(front[a].cmp(&front[b])));
        let room = mu - chosen.len();
        chosen.extend(order[..room].iter().map(|&k| front[k]));
    }
    chosen.sort_unstable();
    chosen
}

/// A uniformly random permutation of `0..n` (Fisher–Yates on the portable stream).
pub(crate) fn permutation(n: usize, rng: &mut PortableRng) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = below(rng, i as u64 + 1) as usize;
        p.swap(i, j);
    }
    p
}

/// The winner of a binary tournament on (rank, crowding): lower rank wins, then larger crowding distance,
/// then a fair coin.
fn tournament(ranking: &Ranking, a: usize, b: usize, rng: &mut PortableRng) -> usize {
    match ranking.rank[a].cmp(&ranking.rank[b]) {
        Ordering::Less => return a,
        Ordering::Greater => return b,
        Ordering::Equal => {}
    }
    match ranking.crowding[a].total_cmp(&ranking.crowding[b]) {
        Ordering::Greater => a,
        Ordering::Less => b,
        Ordering::Equal => {
            if unit_f64(rng) < 0.5 {
                a
            } else {
                b
            }
        }
    }
}

/// Chooses `n` parents by binary tournaments on (rank, crowding), as DEAP's `selTournamentDCD`: each
/// random permutation of the population is cut into consecutive pairs and each pair yields its winner, so
/// every individual takes part in the same number of tournaments. Permutations are drawn until `n`
/// winners exist (DEAP requires `n` to be a multiple of 4 and `n ≤ len`; here any `n` works).
pub fn tournament_dcd(ranking: &Ranking, n: usize, rng: &mut PortableRng) -> Vec<usize> {
    let len = ranking.rank.len();
    if len == 0 {
        return Vec::new();
    }
    if len == 1 {
        return vec![0; n];
    }
    let mut chosen = Vec::with_capacity(n);
    while chosen.len() < n {
        let perm = permutation(len, rng);
        for pair in perm.chunks_exact(2) {
            if chosen.len() == n {
                break;
            }
            chosen.push(tournament(ranking, pair[0], pair[1], rng));
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use gprl_core::rng::rng_from_seed;

    #[test]
    fn dominance_is_strict() {
        assert!(dominates(&[1.0, 1.0], &[1.0, 0.0]));
        assert!(!dominates(&[1.0, 1.0], &[1.0, 1.0]));
        assert!(!dominates(&[2.0, 0.0], &[1.0, 1.0]));
    }

    #[test]
    fn permutation_is_a_permutation() {
        let mut rng = rng_from_seed(3);
        let mut p = permutation(50, &mut rng);
        p.sort_unstable();
        assert_eq!(p, (0..50).collect::<Vec<_>>());
    }

    #[test]
    fn tournaments_prefer_lower_rank() {
        // Point 0 dominates everything: it wins every tournament it enters.
        let points = [[10.0, -1.0], [5.0, -2.0], [4.0, -3.0], [3.0, -4.0]];
        let ranking = rank(&points);
        let mut rng = rng_from_seed(1);
        let chosen = tournament_dcd(&ranking, 4, &mut rng);
        assert_eq!(chosen.len(), 4);
        // Two permutations, each with two pairs: 0 is in exactly one pair per permutation and wins it.
        assert_eq!(chosen.iter().filter(|&&i| i == 0).count(), 2);
        assert!(!chosen.contains(&3), "the worst point never wins: {chosen:?}");
    }
}
