//! Hooks for a progress display: the CLI draws bars from them, tests pass [`Silent`]. Training
//! never prints; it tells an [`Observer`] what happened.

use super::record::{SeedResult, SpeciesSeed};
use crate::fit::{Epoch, RegressionEpoch};

/// Hooks for a progress display.
pub trait Observer {
    /// A seed starts (at most `epochs` epochs).
    fn seed_started(&mut self, _seed: u64, _epochs: usize) {}
    /// An epoch ended.
    fn epoch(&mut self, _seed: u64, _epoch: &Epoch) {}
    /// A seed is scored.
    fn seed_finished(&mut self, _result: &SeedResult) {}
    /// An epoch of a distance regressor ended (a distance run calls `seed_started` once per
    /// species and seed).
    fn distance_epoch(&mut self, _seed: u64, _species: &str, _epoch: &RegressionEpoch) {}
    /// A species' regressor of a seed is scored.
    fn distance_finished(&mut self, _result: &SpeciesSeed) {}
    /// Run `index` of `total` of an ablation starts (`label`: which channels it has).
    fn ablation_step(&mut self, _label: &str, _index: usize, _total: usize) {}
}

/// No display.
#[derive(Debug, Default)]
pub struct Silent;

impl Observer for Silent {}
