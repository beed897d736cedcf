//! Trial-grouped cross-validation: every trial's windows fall in one fold, so no model is scored
//! on a trial it was fitted on (its windows overlap and share the trial's mixture). Within each
//! species the trials are shuffled with the seed and dealt in turn, so every fold holds every
//! species about equally (sklearn's StratifiedGroupKFold, simplified).

use crate::Result;
use rand::SeedableRng;
use rand::seq::SliceRandom;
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
