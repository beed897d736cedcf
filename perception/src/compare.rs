//! How the live windows of a recording differ from the windows the dataset build cuts from it:
//! both are cut from the same samples, matched by array and last sample, and compared on the
//! gas channels (normalised RMS difference and correlation per channel) and, with a run set, on
//! what the runs call them. The build's windows are every presenting window of every usable
//! array (`scensory_dataset::cut_recording`, no label filter), so the comparison covers the
//! windows a model trained on that build saw.

use crate::models::ModelSet;
use crate::stream::{LiveConfig, LiveStream};
use crate::{PerceptionError, Result};
use scensory_dataset::cut_recording;
use scensory_dataset::recording::Recording;
use scensory_dataset::store::{FEATURES, add_shift};
use scensory_labeling::{GAS_CHANNELS, Timestamp};
use scensory_train::data::Shape;
use scensory_train::loaded::LoadedRun;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The live windows of a recording against the build's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Windows matched (the build's presenting windows whose last sample has a live window).
    pub windows: usize,
    /// The build's windows without a live one (the start-up, or a gap's warm-up, covers them).
    pub unmatched: usize,
    /// Per gas channel: RMS of (live - build) over the RMS of the build's values, over every
    /// matched window's samples.
    pub gas_nrms: [f64; GAS_CHANNELS],
    /// Per gas channel: the correlation of live and build values over those samples.
    pub gas_correlation: [f64; GAS_CHANNELS],
    /// Share of matched windows the species run calls alike on both, with a species run.
    pub species_agreement: Option<f64>,
    /// The same for the direction run.
    pub direction_agreement: Option<f64>,
}

/// Compares the live windows of `rec` (streamed with `config`) with the build's, cut with the
/// run set's settings; `file` names the recording in errors.
pub fn against_offline(
    rec: &Recording,
    file: &Path,
    models: &ModelSet,
    config: &LiveConfig,
) -> Result<Comparison> {
    let Some(how) = models.shared() else {
        return Err(PerceptionError::Models {
            run: file.to_path_buf(),
            reason: "no run says how its dataset cut recordings".into(),
        });
    };
    let (_, offline) = cut_recording(
        rec,
        file,
        &how.preprocess,
        &how.windows,
        &[0.0; GAS_CHANNELS],
    )
    .map_err(scensory_train::TrainError::from)?;
    let live = live_windows(rec, config)?;
    let mut pairs = Vec::new();
    let mut unmatched = 0;
    for w in offline {
        match live.get(&(w.array_id, w.end_ns)) {
            Some(l) if l.len() == w.features.len() => pairs.push((w.features, l.clone())),
            _ => unmatched += 1,
        }
    }
    let (gas_nrms, gas_correlation) = channel_stats(&pairs);
    let shape = Shape {
        steps: config.window,
        arrays: 1,
        channels: FEATURES,
    };
    let agreement = |run: &Option<LoadedRun>| -> Result<Option<f64>> {
        let Some(run) = run else { return Ok(None) };
        if pairs.is_empty() {
            return Ok(None);
        }
        let shift = run.how().map(|h| h.shift).unwrap_or_default();
        let stack = |live: bool| {
            let mut x: Vec<f32> = pairs
                .iter()
                .flat_map(|(o, l)| if live { l } else { o })
                .copied()
                .collect();
            add_shift(&mut x, &shift);
            x
        };
        let a = run.classify(stack(false), shape, file)?;
        let b = run.classify(stack(true), shape, file)?;
        let same = a.iter().zip(&b).filter(|(a, b)| a.label == b.label).count();
        Ok(Some(same as f64 / pairs.len() as f64))
    };
    Ok(Comparison {
        windows: pairs.len(),
        unmatched,
        gas_nrms,
        gas_correlation,
        species_agreement: agreement(&models.species)?,
        direction_agreement: agreement(&models.direction)?,
    })
}

/// Every live window of `rec`, by (array, last sample's grid time in ns).
fn live_windows(rec: &Recording, config: &LiveConfig) -> Result<BTreeMap<(u8, u64), Vec<f32>>> {
    let mut samples: Vec<&(Timestamp, scensory_dataset::recording::msg::ArraySample)> =
        rec.samples.iter().collect();
    samples.sort_by_key(|(t, _)| *t);
    let mut streams: BTreeMap<u8, LiveStream> = BTreeMap::new();
    let mut out = BTreeMap::new();
    for (t, s) in samples {
        let stream = match streams.entry(s.array_id) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                e.insert(LiveStream::new(config.clone())?)
            }
        };
        for row in stream.push(*t, s.values()) {
            if let Some(w) = row.window {
                out.insert((s.array_id, row.stamp.as_ns()), w);
            }
        }
    }
    Ok(out)
}

/// Normalised RMS difference and correlation per gas channel over every sample of the pairs.
fn channel_stats(pairs: &[(Vec<f32>, Vec<f32>)]) -> ([f64; GAS_CHANNELS], [f64; GAS_CHANNELS]) {
    let mut nrms = [f64::NAN; GAS_CHANNELS];
    let mut corr = [f64::NAN; GAS_CHANNELS];
    for c in 0..GAS_CHANNELS {
        let (mut n, mut so, mut sl, mut soo, mut sll, mut sol, mut sd) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for (o, l) in pairs {
            for (a, b) in o.chunks_exact(FEATURES).zip(l.chunks_exact(FEATURES)) {
                let (x, y) = (f64::from(a[c]), f64::from(b[c]));
                n += 1.0;
                so += x;
                sl += y;
                soo += x * x;
                sll += y * y;
                sol += x * y;
                sd += (y - x) * (y - x);
            }
        }
        if n > 0.0 && soo > 0.0 {
            nrms[c] = (sd / soo).sqrt();
            let cov = sol / n - so / n * sl / n;
            let vo = soo / n - (so / n).powi(2);
            let vl = sll / n - (sl / n).powi(2);
            if vo > 0.0 && vl > 0.0 {
                corr[c] = cov / (vo * vl).sqrt();
            }
        }
    }
    (nrms, corr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_stats_by_hand() {
        // Build values 1, 2, 3, 4 on channel 0; live 1, 2, 3, 6: differences 0, 0, 0, 2.
        let step = |v: f32| {
            let mut s = vec![0.0f32; FEATURES];
            s[0] = v;
            s
        };
        let o: Vec<f32> = [1.0, 2.0, 3.0, 4.0].iter().flat_map(|&v| step(v)).collect();
        let l: Vec<f32> = [1.0, 2.0, 3.0, 6.0].iter().flat_map(|&v| step(v)).collect();
        let (nrms, corr) = channel_stats(&[(o, l)]);
        // sqrt(4 / 30)
        assert!((nrms[0] - (4.0f64 / 30.0).sqrt()).abs() < 1e-12);
        // cov = (1+4+9+24)/4 - 2.5*3 = 2; var_o = 1.25; var_l = (1+4+9+36)/4 - 9 = 3.5.
        assert!((corr[0] - 2.0 / (1.25f64 * 3.5).sqrt()).abs() < 1e-12);
        // A channel that is zero everywhere has no figure.
        assert!(nrms[1].is_nan() && corr[1].is_nan());
    }
}
