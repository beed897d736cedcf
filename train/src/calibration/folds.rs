//! Trial-grouped cross-validation: every trial's windows fall in one fold, so no model is scored
//! on a trial it was fitted on (its windows overlap and share the trial's mixture). Within each
//! species the trials are shuffled with the seed and dealt in turn, so every fold holds every
//! species about equally (sklearn's StratifiedGroupKFold, simplified).

use crate::Result;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// The fold of each trial, given the trials' species labels.
pub fn assign(species: &[u8], folds: usize, seed: u64) -> Vec<usize> {
    let folds = folds.max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![0; species.len()];
    let mut next = 0;
    let mut labels: Vec<u8> = species.to_vec();
    labels.sort_unstable();
    labels.dedup();
    for label in labels {
        let mut trials: Vec<usize> = (0..species.len())
            .filter(|&t| species[t] == label)
            .collect();
        trials.shuffle(&mut rng);
        for t in trials {
            out[t] = next % folds;
            next += 1;
        }
    }
    out
}

/// The 95 % interval (%) of an accuracy whose rows are grouped in trials: whole trials drawn with
/// replacement `resamples` times (seeded), each draw's pooled accuracy, the 2.5th and 97.5th
/// percentiles of those (nearest rank). Windows of one trial share its mixture and overlap in
/// time, so the trial, not the window, is what varies from campaign to campaign. `hits[r]` is
/// whether row `r` was called right (`None`: not scored); `None` when nothing was scored.
pub fn trial_interval(
    hits: &[Option<bool>],
    row_trial: &[usize],
    resamples: usize,
    seed: u64,
) -> Option<[f64; 2]> {
    let mut per_trial: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
    for (hit, &trial) in hits.iter().zip(row_trial) {
        if let Some(hit) = hit {
            let t = per_trial.entry(trial).or_default();
            t.0 += usize::from(*hit);
            t.1 += 1;
        }
    }
    let trials: Vec<(usize, usize)> = per_trial.into_values().collect();
    if trials.is_empty() || resamples == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws: Vec<f64> = (0..resamples)
        .map(|_| {
            let (hit, n) = (0..trials.len()).fold((0, 0), |(h, n), _| {
                let t = trials[rng.random_range(0..trials.len())];
                (h + t.0, n + t.1)
            });
            100.0 * hit as f64 / n.max(1) as f64
        })
        .collect();
    draws.sort_by(f64::total_cmp);
    let rank = |q: f64| draws[((q * resamples as f64).ceil() as usize).clamp(1, resamples) - 1];
    Some([rank(0.025), rank(0.975)])
}

/// The rows of `matrix` (`dim` values per row) at `rows`, back to back.
pub fn select<T: Copy>(matrix: &[T], dim: usize, rows: &[usize]) -> Vec<T> {
    rows.iter()
        .flat_map(|&r| matrix[r * dim..(r + 1) * dim].iter().copied())
        .collect()
}

/// Out-of-fold predictions: for each fold, `fit_predict(train_rows, test_rows)` fitted on the
/// other folds' rows and returning one prediction per test row; the folds run in parallel and
/// the result is in row order. A fold with no test rows, or no training rows, is skipped and
/// its rows get `None`.
pub fn cross_predict<T, F>(
    row_trial: &[usize],
    trial_fold: &[usize],
    folds: usize,
    fit_predict: F,
) -> Result<Vec<Option<T>>>
where
    T: Send + Clone,
    F: Fn(&[usize], &[usize]) -> Result<Vec<T>> + Sync,
{
    let fold_of = |r: usize| trial_fold.get(row_trial[r]).copied().unwrap_or(0);
    let per_fold: Vec<Result<(Vec<usize>, Vec<T>)>> = (0..folds)
        .into_par_iter()
        .map(|f| {
            let (test, train): (Vec<usize>, Vec<usize>) =
                (0..row_trial.len()).partition(|&r| fold_of(r) == f);
            if test.is_empty() || train.is_empty() {
                return Ok((Vec::new(), Vec::new()));
            }
            let predicted = fit_predict(&train, &test)?;
            Ok((test, predicted))
        })
        .collect();
    let mut out = vec![None; row_trial.len()];
    for fold in per_fold {
        let (test, predicted) = fold?;
        for (r, p) in test.into_iter().zip(predicted) {
            out[r] = Some(p);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_resamples_whole_trials() {
        // Two trials of ten rows, one all right and one all wrong: a draw holds both (50 %),
        // or one twice (0 or 100 %, a quarter of the draws each), so the interval spans all.
        let trial: Vec<usize> = (0..20).map(|r| r / 10).collect();
        let split: Vec<Option<bool>> = (0..20).map(|r| Some(r < 10)).collect();
        assert_eq!(trial_interval(&split, &trial, 1000, 1), Some([0.0, 100.0]));
        // Every row right: no spread at all; nothing scored: no interval.
        assert_eq!(
            trial_interval(&[Some(true); 20], &trial, 1000, 1),
            Some([100.0, 100.0])
        );
        assert_eq!(trial_interval(&[None; 20], &trial, 1000, 1), None);
        // A hundred such trials: the pooled accuracy is a mean of 100 coin flips of 0 or 100,
        // standard error 5 pts, so the interval is about 50 +- 10; the same seed, the same one.
        let trial: Vec<usize> = (0..1000).map(|r| r / 10).collect();
        let hits: Vec<Option<bool>> = (0..1000).map(|r| Some((r / 10) % 2 == 0)).collect();
        let [lo, hi] = trial_interval(&hits, &trial, 2000, 7).unwrap();
        assert!(
            (38.0..46.0).contains(&lo) && (54.0..62.0).contains(&hi),
            "{lo} {hi}"
        );
        assert_eq!(trial_interval(&hits, &trial, 2000, 7), Some([lo, hi]));
        // Windows alone would have said +- 3 pts: the trials are what the interval counts.
        assert!(hi - lo > 15.0);
    }

    #[test]
    fn each_fold_gets_each_species_and_trials_stay_whole() {
        // Ten trials, two species (5 each), five folds: every fold holds one trial of each.
        let species = [0, 1, 0, 1, 0, 1, 0, 1, 0, 1];
        let folds = assign(&species, 5, 3);
        for f in 0..5 {
            let mine: Vec<u8> = (0..10)
                .filter(|&t| folds[t] == f)
                .map(|t| species[t])
                .collect();
            assert_eq!(mine.len(), 2, "fold {f}: {mine:?}");
            assert!(mine.contains(&0) && mine.contains(&1), "fold {f}: {mine:?}");
        }
        assert_eq!(assign(&species, 5, 3), folds);
        assert_ne!(assign(&species, 5, 4), folds);
    }

    #[test]
    fn out_of_fold_predictions_never_see_their_own_trial() -> Result<()> {
        // Rows 0-3 of trial 0 (fold 0) and rows 4-5 of trial 1 (fold 1): each prediction is the
        // smallest training row, so it must come from the other trial.
        let row_trial = [0, 0, 0, 0, 1, 1];
        let trial_fold = [0, 1];
        let p = cross_predict(&row_trial, &trial_fold, 2, |train, test| {
            Ok(vec![train.iter().copied().min().unwrap_or(99); test.len()])
        })?;
        assert_eq!(
            p,
            vec![Some(4), Some(4), Some(4), Some(4), Some(0), Some(0)]
        );
        // A third, empty fold leaves nothing unpredicted.
        let p = cross_predict(&row_trial, &trial_fold, 3, |_, test| {
            Ok(vec![1u8; test.len()])
        })?;
        assert!(p.iter().all(Option::is_some));
        Ok(())
    }

    #[test]
    fn rows_are_selected_whole() {
        let m = [1, 2, 3, 4, 5, 6];
        assert_eq!(select(&m, 2, &[2, 0]), vec![5, 6, 1, 2]);
    }
}
