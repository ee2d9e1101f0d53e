//! Selection: ranking of a generation (lower cost first, bad values last, ties by slot) and
//! tournament selection over ranks. Knows ranks, not laws or plants.

use std::cmp::Ordering;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// The ranking key of one slot: `bad` sorts last, then cost ascending, then slot index, so the
/// order is total and deterministic (NaN costs must be marked bad by the caller).
pub fn compare(a: (bool, f64, usize), b: (bool, f64, usize)) -> Ordering {
    a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2))
}

/// Slot indices sorted best first.
pub fn rank(keys: &[(bool, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..keys.len()).collect();
    order.sort_by(|&i, &j| compare((keys[i].0, keys[i].1, i), (keys[j].0, keys[j].1, j)));
    order
}

/// Position of every slot in `order` (0 = best).
pub fn positions(order: &[usize]) -> Vec<usize> {
    let mut pos = vec![0; order.len()];
    for (p, &slot) in order.iter().enumerate() {
        pos[slot] = p;
    }
    pos
}

/// Tournament of `size` slots drawn with replacement; returns the best of them (lowest position).
pub fn tournament(rng: &mut ChaCha8Rng, positions: &[usize], size: usize) -> usize {
    let n = positions.len();
    let mut best = rng.random_range(0..n);
    for _ in 1..size.max(1) {
        let c = rng.random_range(0..n);
        if positions[c] < positions[best] {
            best = c;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::random::{Purpose, stream};

    #[test]
    fn bad_values_rank_last_and_ties_break_by_slot() {
        let keys = [
            (false, 2.0),
            (true, 0.0),
            (false, 1.0),
            (false, 1.0),
            (false, -3.0),
        ];
        assert_eq!(rank(&keys), vec![4, 2, 3, 0, 1]);
    }

    #[test]
    fn tournament_win_rates_follow_rank() {
        // With size t over n slots the best slot wins with probability 1 - (1 - 1/n)^t.
        let n = 100;
        let pos: Vec<usize> = (0..n).collect();
        let mut rng = stream(9, Purpose::Breed, &[0]);
        let trials = 20_000;
        let wins = (0..trials)
            .filter(|_| tournament(&mut rng, &pos, 7) == 0)
            .count() as f64;
        let p = 1.0 - (1.0 - 1.0 / n as f64).powi(7);
        let sigma = (trials as f64 * p * (1.0 - p)).sqrt();
        assert!(
            (wins - trials as f64 * p).abs() < 5.0 * sigma,
            "{wins} wins, expected {}",
            trials as f64 * p
        );
    }
}
