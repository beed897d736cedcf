//! Samples in, updates out: one [`LiveStream`] per array, and at every grid row that completes a
//! window, the run set applied to it. Each run gets the window as its dataset stored windows:
//! the run's gas shift added, then its own scaler (inside `scensory_train::loaded`). The
//! distance comes from the regressor of the species just predicted.

use crate::evidence::Observation;
use crate::models::ModelSet;
use crate::stream::{LiveConfig, LiveStream};
use crate::{PerceptionError, Result};
use scensory_dataset::recording::msg;
use scensory_dataset::recording::ros_time;
use scensory_dataset::store::{FEATURES, add_shift};
use scensory_labeling::{GAS_CHANNELS, MOX_CHANNELS, Timestamp};
use scensory_train::data::Shape;
use scensory_train::loaded::Call;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What the models made of one array's newest window.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Update {
    /// Grid time of the window's newest sample (in JSON: `stamp_ns`, ns since the epoch).
    #[serde(rename = "stamp_ns", serialize_with = "as_ns")]
    pub stamp: Timestamp,
    /// The array.
    pub array_id: u8,
    /// The species call, with a species run.
    pub species: Option<Call>,
    /// The direction bin call (classes `0`..`3`), with a direction run.
    pub direction: Option<Call>,
    /// The distance (m), with a distance run: by the regressor of the predicted species, or
    /// of the target species where one is set ([`Perceiver::with_target`]).
    pub distance_m: Option<f64>,
    /// The newest row's gas channels, smoothed and baseline-subtracted (what a gas-only
    /// baseline such as hill climbing reads).
    pub gas: [f64; GAS_CHANNELS],
}

fn as_ns<S: serde::Serializer>(t: &Timestamp, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_u64(t.as_ns())
}

/// The total excess of the six MOx channels over their baseline (V): how strongly the array
/// smells anything, what the detection gate and hill climbing read.
pub fn mox_excess(gas: &[f64; GAS_CHANNELS]) -> f64 {
    gas[..MOX_CHANNELS].iter().sum()
}

impl Update {
    /// [`mox_excess`] of the newest row.
    pub fn mox_excess(&self) -> f64 {
        mox_excess(&self.gas)
    }

    /// What the evidence map takes from this update when it seeks the species of label
    /// `target`: that species' probability, the whole direction distribution, the distance
    /// and the gas excess. `None` without a species or a direction call.
    pub fn observation(&self, target: usize) -> Option<Observation> {
        let species_probability = *self.species.as_ref()?.probabilities.get(target)?;
        let mut direction = [0.0; 4];
        for (d, v) in direction
            .iter_mut()
            .zip(&self.direction.as_ref()?.probabilities)
        {
            *d = *v;
        }
        Some(Observation {
            species_probability,
            direction,
            distance_m: self.distance_m.unwrap_or(f64::NAN),
            gas_excess_v: self.mox_excess(),
        })
    }

    /// The update as a perception log's `scensory_msgs/msg/Prediction`.
    pub fn to_msg(&self) -> msg::Prediction {
        let p = |c: &Option<Call>| {
            c.as_ref()
                .and_then(|c| c.probability)
                .map_or(f32::NAN, |v| v as f32)
        };
        msg::Prediction {
            stamp: ros_time(self.stamp),
            array_id: self.array_id,
            species: self
                .species
                .as_ref()
                .map(|c| c.class.clone())
                .unwrap_or_default(),
            species_probability: p(&self.species),
            direction_bin: self
                .direction
                .as_ref()
                .and_then(|c| u8::try_from(c.label).ok())
                .unwrap_or(u8::MAX),
            direction_probability: p(&self.direction),
            distance_m: self.distance_m.map_or(f32::NAN, |v| v as f32),
        }
    }
}

/// The models on live streams.
#[derive(Debug)]
pub struct Perceiver {
    models: ModelSet,
    config: LiveConfig,
    streams: BTreeMap<u8, LiveStream>,
    target: Option<String>,
}

/// At most this many arrays (the id is a byte; a stream is a few kilobytes).
const MAX_ARRAYS: usize = 256;

impl Perceiver {
    /// The run set on streams set up as its datasets were built, with `startup_s` of clean air
    /// first (and the default drift tracking).
    pub fn new(models: ModelSet, startup_s: f64) -> Result<Self> {
        let Some((preprocess, window)) = models.stream_settings() else {
            return Err(PerceptionError::Models {
                run: PathBuf::from("models"),
                reason: "no run says how its dataset cut recordings".into(),
            });
        };
        let mut config = LiveConfig::new(preprocess, window);
        config.startup_s = startup_s;
        config.validate()?;
        Ok(Self {
            models,
            config,
            streams: BTreeMap::new(),
            target: None,
        })
    }

    /// Seeks `species`: the distance comes from its regressor whatever the species call (as
    /// the paper's mobile controller uses its target's). Refused if the species run does not
    /// know it.
    pub fn with_target(mut self, species: &str) -> Result<Self> {
        let known = self
            .models
            .species
            .as_ref()
            .is_some_and(|r| r.classes().iter().any(|c| c == species));
        if !known {
            return Err(PerceptionError::Models {
                run: self
                    .models
                    .species
                    .as_ref()
                    .map_or_else(|| PathBuf::from("models"), |r| r.dir.clone()),
                reason: format!("no species run that knows the target species {species}"),
            });
        }
        self.target = Some(species.to_string());
        Ok(self)
    }

    /// The target species' label in the species run, if a target is set.
    pub fn target_label(&self) -> Option<usize> {
        let target = self.target.as_deref()?;
        self.models
            .species
            .as_ref()?
            .classes()
            .iter()
            .position(|c| c == target)
    }

    /// Forgets every stream (a new start-up for each array), keeping the runs: one run set
    /// loaded once serves episode after episode.
    pub fn reset(&mut self) {
        self.streams.clear();
    }

    /// The stream settings.
    pub fn config(&self) -> &LiveConfig {
        &self.config
    }

    /// The run set.
    pub fn models(&self) -> &ModelSet {
        &self.models
    }

    /// Takes one sample of `array_id` and gives an update for every window it completes.
    pub fn push(
        &mut self,
        array_id: u8,
        stamp: Timestamp,
        values: [f64; 9],
    ) -> Result<Vec<Update>> {
        if !self.streams.contains_key(&array_id) && self.streams.len() >= MAX_ARRAYS {
            return Ok(Vec::new());
        }
        let stream = match self.streams.entry(array_id) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                e.insert(LiveStream::new(self.config.clone())?)
            }
        };
        let rows = stream.push(stamp, values);
        let mut out = Vec::new();
        for row in rows {
            if let (Some(window), Some(gas)) = (row.window, row.gas) {
                out.push(self.apply(array_id, row.stamp, window, gas)?);
            }
        }
        Ok(out)
    }

    /// The run set on one window (`window x 9`, unshifted).
    fn apply(
        &self,
        array_id: u8,
        stamp: Timestamp,
        window: Vec<f32>,
        gas: [f64; GAS_CHANNELS],
    ) -> Result<Update> {
        let shape = Shape {
            steps: self.config.window,
            arrays: 1,
            channels: FEATURES,
        };
        let source = PathBuf::from(format!("array {array_id} at {}", stamp.as_ns()));
        let shifted = |shift: Option<&[f64; GAS_CHANNELS]>| {
            let mut w = window.clone();
            if let Some(shift) = shift {
                add_shift(&mut w, shift);
            }
            w
        };
        let call = |run: &scensory_train::loaded::LoadedRun| -> Result<Option<Call>> {
            let w = shifted(run.how().map(|h| &h.shift));
            Ok(run.classify(w, shape, &source)?.into_iter().next())
        };
        let species = self
            .models
            .species
            .as_ref()
            .map(call)
            .transpose()?
            .flatten();
        let direction = self
            .models
            .direction
            .as_ref()
            .map(call)
            .transpose()?
            .flatten();
        let regressor = self
            .target
            .clone()
            .or_else(|| species.as_ref().map(|s| s.class.clone()));
        let distance_m = match (&self.models.distance, regressor) {
            (Some(d), Some(s)) => {
                let w = shifted(d.how().map(|h| &h.shift));
                d.distance(&s, w, shape, &source)?
                    .and_then(|v| v.first().copied())
                    .map(f64::from)
            }
            _ => None,
        };
        Ok(Update {
            stamp,
            array_id,
            species,
            direction,
            distance_m,
            gas,
        })
    }
}
