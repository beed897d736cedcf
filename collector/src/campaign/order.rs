//! Which species goes in which slot of which day: Williams-square counterbalancing, rotating
//! blocks, or a seeded shuffle, so that day drift and time of day cannot stand in for the label
//! (DESIGN section 5). Pure functions over species indices; samples, dates and waypoints are the
//! planner's business.
//!
//! Every order deals the same multiset to a day: `trials_per_day / S` of each of the `S`
//! species, plus `trials_per_day % S` extra slots that go round the species in turn from day to
//! day ([`extras`]), so at the end of every day each species' running total is within one of every
//! other's.

use super::schedule::Order;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Key of the seed stream for `order = "random"` under the campaign seed.
const ORDER_STREAM: u64 = 0x006f_7264_6572; // "order"

/// The rows of a Williams design over `n` treatments: each row is an order of `0..n`.
///
/// The first row is `0, 1, n-1, 2, n-2, ...` and row `r` adds `r` (mod `n`). Every treatment
/// takes every position once over `n` rows (a Latin square). For even `n` every ordered pair
/// `a -> b` of different treatments also follows each other exactly once (first-order carry-over
/// balance). For odd `n` one square cannot do that, so the `n` rows are followed by the same rows
/// reversed: every block of `n` rows is still a Latin square, and over all `2n` rows every ordered
/// pair follows each other exactly twice.
pub fn williams_square(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return Vec::new();
    }
    let first: Vec<usize> = (0..n)
        .map(|j| {
            // Position j takes 0, 1, n-1, 2, n-2, ...: the odd positions count up from the
            // front, the even ones down from the back.
            if j % 2 == 1 {
                j.div_ceil(2)
            } else {
                (n - j / 2) % n
            }
        })
        .collect();
    let mut rows: Vec<Vec<usize>> = (0..n)
        .map(|r| first.iter().map(|&v| (v + r) % n).collect())
        .collect();
    if n % 2 == 1 {
        let reversed: Vec<Vec<usize>> = rows
            .iter()
            .map(|row| row.iter().rev().copied().collect())
            .collect();
        rows.extend(reversed);
    }
    rows
}

/// The species that get day `day`'s (0-based) `trials_per_day % n` extra slots, in ascending
/// order: the extras are dealt round the species in turn, continuing from the previous day, so
/// after every day the totals differ by at most one.
pub fn extras(n: usize, trials_per_day: usize, day: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let r = trials_per_day % n;
    let mut out: Vec<usize> = (0..r).map(|k| (day * r + k) % n).collect();
    out.sort_unstable();
    out
}

/// The species index of each slot of day `day` (0-based) for `n` species.
///
/// - `Counterbalanced`: day `d` uses Williams row `d mod rows` and its slots cycle through it; the
///   last, partial cycle keeps the row's order but holds only the day's [`extras`].
/// - `Blocked`: contiguous blocks, one per species, in the species order rotated by `d`.
/// - `Random`: the day's balanced multiset shuffled with a stream of `seed` keyed by the day.
pub fn day_order(
    order: Order,
    n: usize,
    trials_per_day: usize,
    day: usize,
    seed: u64,
) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let full = trials_per_day / n;
    let extra = extras(n, trials_per_day, day);
    let count = |s: usize| full + usize::from(extra.contains(&s));
    match order {
        Order::Counterbalanced => {
            let rows = williams_square(n);
            let row = rows
                .get(day % rows.len().max(1))
                .cloned()
                .unwrap_or_default();
            let mut out = Vec::with_capacity(trials_per_day);
            for _ in 0..full {
                out.extend_from_slice(&row);
            }
            out.extend(row.iter().filter(|s| extra.contains(s)));
            out
        }
        Order::Blocked => (0..n)
            .map(|k| (k + day) % n)
            .flat_map(|s| std::iter::repeat_n(s, count(s)))
            .collect(),
        Order::Random => {
            let mut out: Vec<usize> = (0..n)
                .flat_map(|s| std::iter::repeat_n(s, count(s)))
                .collect();
            let key = scensory_sim::random::derive(seed, &[ORDER_STREAM, day as u64]);
            shuffle(&mut out, key);
            out
        }
    }
}

/// Fisher-Yates with a ChaCha8 stream. The index draw is written here (multiply-shift on 64 bits)
/// rather than taken from `rand`'s distributions, so the order cannot change with its version.
fn shuffle<T>(items: &mut [T], seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in (1..items.len()).rev() {
        let bound = (i + 1) as u128;
        let j = ((u128::from(rng.next_u64()) * bound) >> 64) as usize;
        items.swap(i, j);
    }
}

/// A seeded choice of `k` of `0..n` (a partial Fisher-Yates), in the order drawn.
pub(crate) fn choose(n: usize, k: usize, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let k = k.min(n);
    for i in 0..k {
        let bound = (n - i) as u128;
        let j = i + ((u128::from(rng.next_u64()) * bound) >> 64) as usize;
        idx.swap(i, j);
    }
    idx.truncate(k);
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(days: &[Vec<usize>], n: usize) -> Vec<usize> {
        let mut c = vec![0; n];
        for d in days {
            for &s in d {
                c[s] += 1;
            }
        }
        c
    }

    #[test]
    fn williams_rows_for_four_by_hand() {
        assert_eq!(
            williams_square(4),
            vec![
                vec![0, 1, 3, 2],
                vec![1, 2, 0, 3],
                vec![2, 3, 1, 0],
                vec![3, 0, 2, 1],
            ]
        );
    }

    #[test]
    fn williams_squares_are_balanced() {
        for n in 1..=9 {
            let rows = williams_square(n);
            let blocks = if n % 2 == 0 { 1 } else { 2 };
            assert_eq!(rows.len(), n * blocks);
            // Latin in every block of n rows.
            for block in rows.chunks(n) {
                for pos in 0..n {
                    let mut seen: Vec<usize> = block.iter().map(|r| r[pos]).collect();
                    seen.sort_unstable();
                    assert_eq!(seen, (0..n).collect::<Vec<_>>(), "n={n} pos={pos}");
                }
            }
            // Every ordered pair follows once (even n) or twice (odd n).
            let mut pairs = vec![0; n * n];
            for r in &rows {
                for w in r.windows(2) {
                    pairs[w[0] * n + w[1]] += 1;
                }
            }
            for a in 0..n {
                for b in 0..n {
                    let want = if a == b { 0 } else { blocks };
                    assert_eq!(pairs[a * n + b], want, "n={n} {a}->{b}");
                }
            }
        }
    }

    #[test]
    fn extras_rotate_and_totals_stay_within_one() {
        for order in [Order::Counterbalanced, Order::Blocked, Order::Random] {
            for n in 1..=6 {
                for t in 1..=8 {
                    let mut days = Vec::new();
                    for d in 0..10 {
                        let day = day_order(order, n, t, d, 3);
                        assert_eq!(day.len(), t);
                        days.push(day);
                        let c = counts(&days, n);
                        let (Some(lo), Some(hi)) = (c.iter().min(), c.iter().max()) else {
                            panic!("no species")
                        };
                        assert!(hi - lo <= 1, "{order:?} n={n} t={t} after day {d}: {c:?}");
                    }
                }
            }
        }
        assert_eq!(extras(4, 6, 0), vec![0, 1]);
        assert_eq!(extras(4, 6, 1), vec![2, 3]);
        assert_eq!(extras(5, 3, 1), vec![0, 3, 4]);
    }

    #[test]
    fn blocked_days_are_contiguous_and_rotate() {
        assert_eq!(
            day_order(Order::Blocked, 3, 6, 0, 0),
            vec![0, 0, 1, 1, 2, 2]
        );
        assert_eq!(
            day_order(Order::Blocked, 3, 6, 1, 0),
            vec![1, 1, 2, 2, 0, 0]
        );
        assert_eq!(day_order(Order::Blocked, 3, 4, 1, 0), vec![1, 1, 2, 0]);
    }

    #[test]
    fn random_days_are_seeded_shuffles_of_the_balanced_multiset() {
        let a = day_order(Order::Random, 4, 8, 2, 11);
        assert_eq!(a, day_order(Order::Random, 4, 8, 2, 11));
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, vec![0, 0, 1, 1, 2, 2, 3, 3]);
        // Other days and seeds give other orders (these two happen to differ).
        assert_ne!(a, day_order(Order::Random, 4, 8, 3, 11));
        assert_ne!(a, day_order(Order::Random, 4, 8, 2, 12));
    }

    #[test]
    fn counterbalanced_partial_cycle_keeps_the_row_order() {
        // Row 1 of the 4-square is 1 2 0 3; day 1's extras are {2, 3}.
        assert_eq!(
            day_order(Order::Counterbalanced, 4, 6, 1, 0),
            vec![1, 2, 0, 3, 2, 3]
        );
    }

    #[test]
    fn choose_is_a_seeded_subset() {
        let c = choose(10, 4, 5);
        assert_eq!(c, choose(10, 4, 5));
        assert_eq!(c.len(), 4);
        let mut s = c.clone();
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 4);
        assert!(c.iter().all(|&i| i < 10));
        assert_eq!(choose(3, 5, 1).len(), 3);
    }
}
