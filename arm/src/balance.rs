//! Choosing waypoints from a pool of candidates so coverage cells fill evenly: within one draw,
//! and across many draws that share the pool (a campaign's trials), each group of draws (a
//! species) keeping its own tally so that what one group covers does not count for another.
//!
//! Pure selection: the pool's candidates were already found reachable and clear, and what else
//! a chosen waypoint must pass (a clear way down from the transit height) is the caller's
//! `admit`. The cells are the caller's too (indices; see `scensory-labeling`'s `Coverage`).

use crate::plan::Waypoint;
use rand::Rng;
use std::cmp::Ordering;

/// A reachable, collision-free waypoint and the coverage cells it fills.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The waypoint.
    pub waypoint: Waypoint,
    /// Indices of the cells it fills.
    pub cells: Vec<usize>,
}

/// Candidates to draw waypoints from; a candidate is drawn at most once over all draws.
#[derive(Debug, Clone)]
pub struct Pool {
    candidates: Vec<Candidate>,
    taken: Vec<bool>,
    /// Seeded tie-breaks, so equal scores do not fall back to pool order.
    jitter: Vec<f64>,
    reachable: Vec<bool>,
}

impl Pool {
    /// A pool of `candidates` over `cell_count` cells; `rng` seeds the tie-breaks.
    pub fn new(candidates: Vec<Candidate>, cell_count: usize, rng: &mut impl Rng) -> Self {
        let mut reachable = vec![false; cell_count];
        for c in candidates.iter().flat_map(|c| &c.cells) {
            if let Some(r) = reachable.get_mut(*c) {
                *r = true;
            }
        }
        let jitter = (0..candidates.len())
            .map(|_| rng.random_range(0.0..1e-6))
            .collect();
        Self {
            taken: vec![false; candidates.len()],
            candidates,
            jitter,
            reachable,
        }
    }

    /// Number of candidates, drawn or not.
    pub fn len(&self) -> usize {
        self.candidates.len()
    }

    /// Whether the pool has no candidates.
    pub fn is_empty(&self) -> bool {
        self.candidates.is_empty()
    }

    /// For each cell, whether some candidate fills it: a cell that is `false` cannot be covered
    /// from this pool.
    pub fn reachable_cells(&self) -> &[bool] {
        &self.reachable
    }

    /// The share of the candidates that fill at least one of `cells` (0 for an empty pool):
    /// what part of a draw a group of cells can expect.
    pub fn share_filling(&self, cells: &[usize]) -> f64 {
        if self.candidates.is_empty() {
            return 0.0;
        }
        let n = self
            .candidates
            .iter()
            .filter(|c| c.cells.iter().any(|x| cells.contains(x)))
            .count();
        n as f64 / self.candidates.len() as f64
    }

    /// Draws up to `count` waypoints at least `min_separation_m` apart, filling the cells as
    /// evenly as the pool allows, and adds their cells to every tally.
    ///
    /// Greedy: the rarest cell that a live candidate can still fill decides what is needed next;
    /// among the candidates that fill it, the one whose cells are rarest wins. Rarity is read
    /// from the tallies in order, a later one breaking the ties of those before it (a species'
    /// own tally first, then the campaign's). A winner that `admit` refuses is dropped and the
    /// choice made again. Fewer than `count` come back only when the pool runs out.
    pub fn draw(
        &mut self,
        count: usize,
        tallies: &mut [Tally<'_>],
        min_separation_m: f64,
        mut admit: impl FnMut(&Waypoint) -> bool,
    ) -> Vec<Waypoint> {
        let cell_count = tallies
            .iter()
            .map(|t| t.counts.len().min(t.targets.len()))
            .min()
            .unwrap_or(0);
        let mut alive: Vec<bool> = self.taken.iter().map(|t| !t).collect();
        let mut chosen: Vec<Waypoint> = Vec::with_capacity(count);
        while chosen.len() < count {
            let mut fillable = vec![false; cell_count];
            for (c, _) in self.candidates.iter().zip(&alive).filter(|(_, a)| **a) {
                for &cell in &c.cells {
                    if let Some(f) = fillable.get_mut(cell) {
                        *f = true;
                    }
                }
            }
            let fills = |c: usize| tallies.iter().map(move |t| t.fill(c));
            let Some(needed) = (0..cell_count)
                .filter(|&c| fillable[c])
                .min_by(|&a, &b| fills(a).partial_cmp(fills(b)).unwrap_or(Ordering::Equal))
            else {
                break;
            };
            let mut best: Option<(usize, Vec<f64>)> = None;
            for (i, c) in self.candidates.iter().enumerate() {
                if !alive[i] || !c.cells.contains(&needed) {
                    continue;
                }
                let mut score: Vec<f64> = tallies.iter().map(|t| t.rarity(&c.cells)).collect();
                score.push(self.jitter[i]);
                if best
                    .as_ref()
                    .is_none_or(|(_, s)| score.as_slice() > s.as_slice())
                {
                    best = Some((i, score));
                }
            }
            let Some((i, _)) = best else { break };
            alive[i] = false;
            let Candidate { waypoint, cells } = &self.candidates[i];
            if !admit(waypoint) {
                continue;
            }
            self.taken[i] = true;
            for (j, other) in self.candidates.iter().enumerate() {
                if alive[j]
                    && dist(other.waypoint.p_in_bed_m, waypoint.p_in_bed_m) < min_separation_m
                {
                    alive[j] = false;
                }
            }
            for t in tallies.iter_mut() {
                t.add(cells);
            }
            chosen.push(*waypoint);
        }
        chosen
    }
}

/// How full each cell is, against how full it should end up.
#[derive(Debug)]
pub struct Tally<'a> {
    /// Waypoints so far per cell.
    pub counts: &'a mut [usize],
    /// Each cell's wanted fill when every draw that shares this tally is done.
    pub targets: &'a [f64],
}

impl Tally<'_> {
    fn fill(&self, cell: usize) -> f64 {
        self.counts[cell] as f64 / self.targets[cell].max(1e-9)
    }

    /// Sum over `cells` of `1 / (1 + n)^2`: cells nobody has filled count most.
    fn rarity(&self, cells: &[usize]) -> f64 {
        cells
            .iter()
            .map(|&cell| {
                let n = self.counts.get(cell).copied().unwrap_or(0) as f64;
                1.0 / ((1.0 + n) * (1.0 + n))
            })
            .sum()
    }

    fn add(&mut self, cells: &[usize]) {
        for &cell in cells {
            if let Some(n) = self.counts.get_mut(cell) {
                *n += 1;
            }
        }
    }
}

pub(crate) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Joints;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A candidate at `(x, y)` filling `cells` (joints are not looked at here).
    fn at(x: f64, y: f64, cells: &[usize]) -> Candidate {
        Candidate {
            waypoint: Waypoint {
                p_in_bed_m: [x, y, 0.1],
                joints: Joints::HOME,
            },
            cells: cells.to_vec(),
        }
    }

    /// A toy pool: quadrant cells 0-3 about the origin, where quadrant 0 has many candidates and
    /// the others few, as a workspace in front of an arm has.
    fn lopsided() -> Vec<Candidate> {
        let mut c = Vec::new();
        for k in 0..12 {
            c.push(at(0.1 + 0.1 * f64::from(k), 0.1, &[0]));
        }
        for k in 0..3 {
            let d = 0.1 + 0.1 * f64::from(k);
            c.push(at(-d, 0.2, &[1]));
            c.push(at(-d, -0.2, &[2]));
            c.push(at(d, -0.2, &[3]));
        }
        c
    }

    fn quadrants(w: &[Waypoint]) -> [usize; 4] {
        let mut n = [0; 4];
        for p in w.iter().map(|w| w.p_in_bed_m) {
            let q = match (p[0] > 0.0, p[1] > 0.0) {
                (true, true) => 0,
                (false, true) => 1,
                (false, false) => 2,
                (true, false) => 3,
            };
            n[q] += 1;
        }
        n
    }

    fn tally<'a>(counts: &'a mut [usize], targets: &'a [f64]) -> Tally<'a> {
        Tally { counts, targets }
    }

    #[test]
    fn one_draw_fills_every_quadrant_before_any_twice() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut pool = Pool::new(lopsided(), 4, &mut rng);
        let mut counts = [0; 4];
        let w = pool.draw(8, &mut [tally(&mut counts, &[2.0; 4])], 0.01, |_| true);
        assert_eq!(quadrants(&w), [2, 2, 2, 2]);
        assert_eq!(counts, [2, 2, 2, 2]);
    }

    #[test]
    fn draws_sharing_a_tally_balance_each_group_and_the_whole() {
        // Six draws of two waypoints, alternating between two groups (species), each group with
        // its own tally and all with the campaign's: by hand, group 0 takes quadrants 0 1 | 2 3 |
        // 0 1 and group 1 (its own tally tied, the campaign's deciding) 2 3 | 0 1 | 2 3, so each
        // group's six are 2/2/1/1 in some order, the best six can be over four cells, and the
        // campaign's twelve 3/3/3/3.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut pool = Pool::new(lopsided(), 4, &mut rng);
        let mut groups = [[0usize; 4]; 2];
        let mut campaign = [0usize; 4];
        let mut all = Vec::new();
        for draw in 0..6 {
            let g = draw % 2;
            let mut tallies = [
                tally(&mut groups[g], &[1.5; 4]),
                tally(&mut campaign, &[3.0; 4]),
            ];
            let w = pool.draw(2, &mut tallies, 0.01, |_| true);
            assert_eq!(quadrants(&w).iter().sum::<usize>(), 2, "draw {draw}");
            assert!(quadrants(&w).iter().all(|&n| n <= 1), "draw {draw}: {w:?}");
            all.extend(w);
        }
        assert_eq!(groups, [[2, 2, 1, 1], [1, 1, 2, 2]]);
        assert_eq!(campaign, [3, 3, 3, 3]);
        assert_eq!(quadrants(&all), [3, 3, 3, 3]);
        // Each candidate is drawn once over all the draws.
        for (i, a) in all.iter().enumerate() {
            assert!(all[i + 1..].iter().all(|b| b.p_in_bed_m != a.p_in_bed_m));
        }
    }

    #[test]
    fn without_the_campaign_tally_groups_pile_into_the_same_cells() {
        // The same six draws with only each group's tally: both groups break their ties the same
        // way, so the campaign ends 4/3/3/2 where it could be 3/3/3/3 (why a campaign shares one).
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut pool = Pool::new(lopsided(), 4, &mut rng);
        let mut groups = [[0usize; 4]; 2];
        let mut all = Vec::new();
        for draw in 0..6 {
            let g = draw % 2;
            all.extend(pool.draw(2, &mut [tally(&mut groups[g], &[1.5; 4])], 0.01, |_| true));
        }
        assert_eq!(quadrants(&all), [4, 3, 3, 2]);
    }

    #[test]
    fn a_tally_that_starts_full_in_one_cell_fills_the_others() {
        // What a dataset already holds: 4 in quadrant 0. Six more, targets 6/4 + 4/4 = 2.5:
        // fills 1.6 / 0 / 0 / 0, so quadrants 1, 2, 3 are needed in turn, twice.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut pool = Pool::new(lopsided(), 4, &mut rng);
        let mut counts = [4, 0, 0, 0];
        let w = pool.draw(6, &mut [tally(&mut counts, &[2.5; 4])], 0.01, |_| true);
        assert_eq!(quadrants(&w), [0, 2, 2, 2]);
        assert_eq!(counts, [4, 2, 2, 2]);
        // Of the 21 candidates, 12 fill quadrant 0 and 6 quadrants 1 or 2.
        assert_eq!(pool.share_filling(&[0]), 12.0 / 21.0);
        assert_eq!(pool.share_filling(&[1, 2]), 6.0 / 21.0);
        assert_eq!(pool.share_filling(&[4]), 0.0);
    }

    #[test]
    fn an_unreachable_cell_is_named_and_does_not_stall_the_draw() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut pool = Pool::new(lopsided(), 5, &mut rng);
        assert_eq!(pool.reachable_cells(), [true, true, true, true, false]);
        let mut counts = [0; 5];
        let w = pool.draw(4, &mut [tally(&mut counts, &[1.0; 5])], 0.01, |_| true);
        assert_eq!(quadrants(&w), [1, 1, 1, 1]);
        assert_eq!(counts[4], 0);
    }

    #[test]
    fn refused_and_too_close_candidates_are_skipped_and_a_short_pool_comes_back_short() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        // The three quadrant-1 candidates are 0.1 m apart: 0.15 m apart, a draw gets at most
        // two of them; `admit` refuses every quadrant-2 one.
        let mut pool = Pool::new(lopsided(), 4, &mut rng);
        let mut counts = [0; 4];
        let refuse_q2 = |w: &Waypoint| !(w.p_in_bed_m[0] < 0.0 && w.p_in_bed_m[1] < 0.0);
        let w = pool.draw(40, &mut [tally(&mut counts, &[10.0; 4])], 0.15, refuse_q2);
        let q = quadrants(&w);
        assert_eq!(q[2], 0);
        assert!((1..=2).contains(&q[1]));
        assert!(w.len() < 40);
        for (i, a) in w.iter().enumerate() {
            for b in &w[i + 1..] {
                assert!(dist(a.p_in_bed_m, b.p_in_bed_m) >= 0.15);
            }
        }
    }
}
