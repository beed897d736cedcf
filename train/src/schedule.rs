//! What burn 0.22 lacks for the paper's protocol: a learning-rate schedule driven by a validation
//! metric ([`ReduceLrOnPlateau`]) and early stopping that remembers the best epoch
//! ([`EarlyStopping`]; the loop keeps that epoch's weights and restores them).
//!
//! Both follow the reference code (PyTorch's `ReduceLROnPlateau` with the paper's settings, and
//! the reference `EarlyStopping` on validation accuracy with a strict `>`), so an epoch count read
//! off the paper means the same here. Not here: the loop itself (see `fit`).

use serde::{Deserialize, Serialize};

/// Which way a metric improves.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Higher is better (accuracy).
    #[default]
    Max,
    /// Lower is better (an error).
    Min,
}

impl Mode {
    /// The metric turned so that higher is better.
    fn signed(self, metric: f64) -> f64 {
        match self {
            Mode::Max => metric,
            Mode::Min => -metric,
        }
    }
}

/// `ReduceLROnPlateau` (by default in mode `max`; [`ReduceLrOnPlateau::with_mode`] turns it) (a higher metric is better) with a relative threshold, as
/// PyTorch defines it: an epoch improves when `metric > best * (1 + threshold)` (for a negative
/// best, `best + |best| * threshold`); after more than `patience` epochs in a row without
/// improvement the rate is multiplied by `factor` (not below `min_lr`) and the count restarts.
/// With patience 3 the cut comes on the fourth flat epoch, as in PyTorch. In mode `min` an epoch
/// improves when `metric < best - |best| * threshold` (PyTorch's `best * (1 - threshold)` for a
/// positive best).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReduceLrOnPlateau {
    /// Which way the metric improves.
    #[serde(default)]
    pub mode: Mode,
    /// Multiplier on a cut.
    pub factor: f64,
    /// Flat epochs tolerated before a cut.
    pub patience: usize,
    /// Relative improvement needed to count.
    pub threshold: f64,
    /// The rate never goes below this.
    pub min_lr: f64,
    lr: f64,
    best: f64,
    bad_epochs: usize,
}

impl ReduceLrOnPlateau {
    /// The paper's single-array species and direction schedule: factor 0.5, patience 3, and
    /// PyTorch's defaults for the rest (threshold 1e-4 relative, min_lr 0, no cooldown).
    pub fn paper(lr: f64) -> Self {
        Self::new(lr, 0.5, 3, 1e-4, 0.0)
    }

    /// Starting at `lr`.
    pub fn new(lr: f64, factor: f64, patience: usize, threshold: f64, min_lr: f64) -> Self {
        Self {
            mode: Mode::Max,
            factor,
            patience,
            threshold,
            min_lr,
            lr,
            best: f64::NEG_INFINITY,
            bad_epochs: 0,
        }
    }

    /// The same schedule watching a metric that improves the `mode` way.
    pub fn with_mode(mut self, mode: Mode) -> Self {
        self.mode = mode;
        self
    }

    /// The current rate.
    pub fn lr(&self) -> f64 {
        self.lr
    }

    /// Feeds one epoch's metric; returns the rate for the next epoch.
    pub fn step(&mut self, metric: f64) -> f64 {
        // Mode min is mode max on the negated metric (`best` holds the signed best).
        let metric = self.mode.signed(metric);
        // The first epoch always improves (the bar would be -inf + inf = NaN).
        let bar = self.best + self.best.abs() * self.threshold;
        if self.best == f64::NEG_INFINITY || metric > bar {
            self.best = metric;
            self.bad_epochs = 0;
        } else {
            self.bad_epochs += 1;
        }
        if self.bad_epochs > self.patience {
            let cut = (self.lr * self.factor).max(self.min_lr);
            // PyTorch skips cuts smaller than eps = 1e-8.
            if self.lr - cut > 1e-8 {
                self.lr = cut;
            }
            self.bad_epochs = 0;
        }
        self.lr
    }
}

/// What [`EarlyStopping::observe`] decided about an epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// A new best: keep this epoch's weights.
    Improved,
    /// Not better; go on.
    Wait,
    /// `patience` epochs in a row without a new best: stop and restore the best weights.
    Stop,
}

/// Early stopping: in mode `max` (validation accuracy) a new best must be strictly greater, in
/// mode `min` (validation MAE) strictly below `best - min_delta`; after `patience` epochs in a row
/// without one, stop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EarlyStopping {
    /// Epochs without a new best before stopping.
    pub patience: usize,
    /// Which way the metric improves.
    #[serde(default)]
    pub mode: Mode,
    /// How much better a new best must be (0: strictly better).
    #[serde(default)]
    pub min_delta: f64,
    best: Option<(usize, f64)>,
    since_best: usize,
}

impl EarlyStopping {
    /// The paper's patience: 20 epochs.
    pub const PAPER_PATIENCE: usize = 20;

    /// The distance recipe's `min_delta` on validation MAE.
    pub const PAPER_MIN_DELTA: f64 = 1e-6;

    /// Stopping after `patience` flat epochs of a metric where higher is better.
    pub fn new(patience: usize) -> Self {
        Self {
            patience,
            mode: Mode::Max,
            min_delta: 0.0,
            best: None,
            since_best: 0,
        }
    }

    /// Stopping after `patience` epochs of a metric where lower is better that fail to go below
    /// the best by more than `min_delta`.
    pub fn min(patience: usize, min_delta: f64) -> Self {
        Self {
            mode: Mode::Min,
            min_delta,
            ..Self::new(patience)
        }
    }

    /// Feeds `metric` of `epoch` (0-based).
    pub fn observe(&mut self, epoch: usize, metric: f64) -> Verdict {
        let (mode, delta) = (self.mode, self.min_delta);
        let better = self
            .best
            .is_none_or(|(_, best)| mode.signed(metric) > mode.signed(best) + delta);
        if better {
            self.best = Some((epoch, metric));
            self.since_best = 0;
            return Verdict::Improved;
        }
        self.since_best += 1;
        if self.since_best >= self.patience {
            Verdict::Stop
        } else {
            Verdict::Wait
        }
    }

    /// The best epoch and its metric so far.
    pub fn best(&self) -> Option<(usize, f64)> {
        self.best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plateau_cuts_on_the_fourth_flat_epoch_and_restarts_the_count() {
        let mut s = ReduceLrOnPlateau::paper(1e-3);
        // Epoch 0 sets the best (0.5); 1..=3 are flat (3 bad epochs, not more than patience).
        for m in [0.5, 0.5, 0.4, 0.5] {
            assert_eq!(s.step(m), 1e-3);
        }
        // The fourth flat epoch cuts to 5e-4 and resets the count.
        assert_eq!(s.step(0.5), 5e-4);
        // Three more flat epochs keep 5e-4, the fourth cuts again.
        for _ in 0..3 {
            assert_eq!(s.step(0.45), 5e-4);
        }
        assert_eq!(s.step(0.45), 2.5e-4);
    }

    #[test]
    fn plateau_needs_a_relative_improvement_above_the_threshold() {
        let mut s = ReduceLrOnPlateau::new(1.0, 0.5, 0, 1e-2, 0.0);
        s.step(0.5);
        // 0.504 is not above 0.5 * 1.01 = 0.505: a flat epoch, and patience 0 cuts at once.
        assert_eq!(s.step(0.504), 0.5);
        // 0.6 improves: no cut.
        assert_eq!(s.step(0.6), 0.5);
    }

    #[test]
    fn plateau_never_goes_below_min_lr() {
        let mut s = ReduceLrOnPlateau::new(1.0, 0.1, 0, 1e-4, 0.05);
        s.step(1.0);
        assert_eq!(s.step(0.0), 0.1);
        assert_eq!(s.step(0.0), 0.05);
        assert_eq!(s.step(0.0), 0.05);
    }

    #[test]
    fn plateau_in_min_mode_cuts_when_the_error_stops_falling() {
        let mut s = ReduceLrOnPlateau::new(1e-3, 0.5, 1, 1e-4, 0.0).with_mode(Mode::Min);
        // 0.5 sets the best; 0.4 improves (below 0.5 - 0.5e-4).
        assert_eq!(s.step(0.5), 1e-3);
        assert_eq!(s.step(0.4), 1e-3);
        // 0.39999 is not below 0.4 - 0.4e-4 = 0.39996: flat (1 bad epoch, not more than 1).
        assert_eq!(s.step(0.39999), 1e-3);
        // A rise is flat too: the second bad epoch cuts.
        assert_eq!(s.step(0.6), 5e-4);
        // A real fall is an improvement.
        assert_eq!(s.step(0.3), 5e-4);
        assert_eq!(s.step(0.3), 5e-4);
        assert_eq!(s.step(0.3), 2.5e-4);
    }

    #[test]
    fn early_stopping_in_min_mode_needs_a_fall_beyond_min_delta() {
        let mut e = EarlyStopping::min(2, 1e-6);
        assert_eq!(e.observe(0, 0.2), Verdict::Improved);
        assert_eq!(e.observe(1, 0.1), Verdict::Improved);
        // 0.1 - 5e-7 is within min_delta: not a new best.
        assert_eq!(e.observe(2, 0.1 - 5e-7), Verdict::Wait);
        assert_eq!(e.observe(3, 0.3), Verdict::Stop);
        assert_eq!(e.best(), Some((1, 0.1)));
    }

    #[test]
    fn early_stopping_tracks_the_best_epoch_and_stops_after_patience() {
        let mut e = EarlyStopping::new(3);
        assert_eq!(e.observe(0, 0.4), Verdict::Improved);
        assert_eq!(e.observe(1, 0.6), Verdict::Improved);
        // Equal is not better (strict >).
        assert_eq!(e.observe(2, 0.6), Verdict::Wait);
        assert_eq!(e.observe(3, 0.5), Verdict::Wait);
        assert_eq!(e.best(), Some((1, 0.6)));
        // The third flat epoch in a row stops.
        assert_eq!(e.observe(4, 0.59), Verdict::Stop);
        assert_eq!(e.best(), Some((1, 0.6)));
    }

    #[test]
    fn a_new_best_restarts_the_patience() {
        let mut e = EarlyStopping::new(2);
        e.observe(0, 0.1);
        assert_eq!(e.observe(1, 0.1), Verdict::Wait);
        assert_eq!(e.observe(2, 0.2), Verdict::Improved);
        assert_eq!(e.observe(3, 0.2), Verdict::Wait);
        assert_eq!(e.observe(4, 0.0), Verdict::Stop);
        assert_eq!(e.best(), Some((2, 0.2)));
    }
}
