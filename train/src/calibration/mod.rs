//! Does a dataset version pose the paper's problem at the paper's difficulty? The figures of
//! the twin's calibration (`sim-physics.md` section 7), each beside its band: reference models
//! scored with trial-grouped folds over every trial of the version (the project's random forest
//! on static features, the same forest on the window's composition, the forest on both and the
//! window's texture, and a logistic regression on the section's features; the best of the four
//! is the figure), single-array and six-array species and direction, how often the array
//! reading strongest is the nearest one, the distance forests against the mean predictor, the
//! leakage guards (models that must not beat chance), the confusion structure, and the real
//! data's marginals. `scensory sim calibrate` runs a twin campaign into a version and judges it
//! with this; the oracle ceiling, a property of the twin's mixtures, is the simulator's own.
//!
//! Map: [`set`] reads the version, [`folds`] the grouped cross-validation, [`logistic`] the
//! second reference model, [`marginals`] the samples' marginals; this module the figures.

pub mod folds;
pub mod logistic;
pub mod marginals;
pub mod set;

use crate::Result;
use crate::baselines::rf::{RandomForest, RandomForestRegression, RfConfig};
use crate::features::static_features;
pub use marginals::Marginals;
use scensory_labeling::MOX_CHANNELS;
use serde::{Deserialize, Serialize};
pub use set::Set;
use std::ops::ControlFlow;

/// Chance on the five-species task (%).
const SPECIES_CHANCE: f64 = 20.0;
/// A guard may beat chance by this much (points).
const GUARD_MARGIN: f64 = 5.0;
/// The logistic regression fits on at most this many training rows per fold.
const LINEAR_ROWS: usize = 1_500;
/// Below this a stored gas value is taken as this (the build's shift keeps the training
/// windows at or above zero; a test window may dip under it).
const COMPOSITION_FLOOR: f32 = 1e-3;

/// The composition of a window of `channels` channels: the centred log-ratios of its gas
/// channels' means (each channel's log mean less their average) and that average, the log of
/// their geometric mean. Section 7's second reference is a CNN or gradient boosting on the raw
/// window, which learns the ratios between channels that carry a mixture; a forest's
/// axis-aligned splits cannot form a ratio from raw channels, so it is given them in the
/// coordinates of a composition (Aitchison's, as the oracle's).
pub fn composition(window: &[f32], channels: usize) -> Vec<f32> {
    let gas = scensory_labeling::GAS_CHANNELS.min(channels);
    let steps = window.len() / channels.max(1);
    let logs: Vec<f64> = (0..gas)
        .map(|c| {
            let sum: f64 = (0..steps)
                .filter_map(|t| window.get(t * channels + c))
                .map(|&v| f64::from(v))
                .sum();
            let mean = sum / steps.max(1) as f64;
            mean.max(f64::from(COMPOSITION_FLOOR)).ln()
        })
        .collect();
    let centre = logs.iter().sum::<f64>() / gas.max(1) as f64;
    logs.iter()
        .map(|l| (l - centre) as f32)
        .chain([centre as f32])
        .collect()
}

/// The texture of a window of `channels` channels, per gas channel: the standard deviation of
/// its first differences, and that and the standard deviation of its second differences over
/// the channel's mean level (population deviations; a level below [`COMPOSITION_FLOOR`] counts
/// as the floor), laid out `[rough x G, rough / level x G, second / level x G]`. Section 2.4
/// writes the twin's direction cues into the signal's dynamics, not its level: a source behind
/// the board reaches it through a wake filter with half the fluctuation, "front/back is encoded
/// as amplitude, smoothness and delay"; and section 2.5's fluctuation intensity falls with the
/// distance to the source. A CNN on the raw window (section 7's second reference) could learn
/// both through its first layer's differences (a small one, three convolutions in PyTorch on a
/// default calibration version, reached 38-39 % on direction where this forest reaches 50 %);
/// a forest on means, deviations and maxima does not see them, and one on the raw steps splits
/// one sample at a time, so it is given the differences' spread. The trainable textured forest
/// (`features::textured_features`) reads the same spreads, without the ratios to the level:
/// the training pipeline scales its windows, and a ratio to a scaled level means nothing.
pub fn texture(window: &[f32], channels: usize) -> Vec<f32> {
    let gas = scensory_labeling::GAS_CHANNELS.min(channels);
    let steps = window.len() / channels.max(1);
    let at = |t: usize, c: usize| window.get(t * channels + c).map_or(0.0, |&v| f64::from(v));
    let spreads = crate::features::difference_spreads(window, channels);
    let mut rough = Vec::with_capacity(gas);
    let mut relative = Vec::with_capacity(gas);
    let mut second = Vec::with_capacity(gas);
    for (c, &[r, curvature]) in spreads.iter().enumerate().take(gas) {
        let level = ((0..steps).map(|t| at(t, c)).sum::<f64>() / steps.max(1) as f64)
            .max(f64::from(COMPOSITION_FLOOR));
        rough.push(r as f32);
        relative.push((r / level) as f32);
        second.push((curvature / level) as f32);
    }
    rough.into_iter().chain(relative).chain(second).collect()
}

/// [`texture`]'s values per gas channel.
const TEXTURE_PER_GAS: usize = 3;

/// Trial resamples behind each accuracy's interval.
const RESAMPLES: usize = 1_000;

/// How a calibration is computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Options {
    /// Folds of the trial-grouped cross-validation.
    pub folds: usize,
    /// Seeds the folds and the forests.
    pub seed: u64,
    /// The forests' settings.
    pub forest: RfConfig,
    /// At most this many windows of each table train and score the models (evenly thinned;
    /// neighbouring windows overlap, so little is lost and the forests stay affordable). The
    /// nearest-array figure, which trains nothing, reads every window.
    pub max_windows: usize,
    /// Species expected to be confused with one another (the twin's closest mixtures).
    pub confusable: Vec<String>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            folds: 5,
            seed: 0,
            forest: RfConfig::default(),
            max_windows: 6_000,
            confusable: Vec::new(),
        }
    }
}

/// Where a figure must lie.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Band {
    /// Between `lo` and `hi`, both included.
    Within {
        /// Lowest passing value.
        lo: f64,
        /// Highest passing value.
        hi: f64,
    },
    /// At least `lo`.
    AtLeast {
        /// Lowest passing value.
        lo: f64,
    },
    /// At most `hi`.
    AtMost {
        /// Highest passing value.
        hi: f64,
    },
    /// Reported, not judged (a part of another figure).
    Reported,
}

impl Band {
    /// Whether `v` lies in the band.
    pub fn holds(self, v: f64) -> bool {
        match self {
            Band::Within { lo, hi } => (lo..=hi).contains(&v),
            Band::AtLeast { lo } => v >= lo,
            Band::AtMost { hi } => v <= hi,
            Band::Reported => true,
        }
    }
}

impl std::fmt::Display for Band {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = f.precision().unwrap_or(1);
        match *self {
            Band::Within { lo, hi } => write!(f, "{lo:.p$}-{hi:.p$}"),
            Band::AtLeast { lo } => write!(f, ">= {lo:.p$}"),
            Band::AtMost { hi } => write!(f, "<= {hi:.p$}"),
            Band::Reported => write!(f, "-"),
        }
    }
}

/// One figure of a calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Figure {
    /// Stable name (the JSON key scripts read).
    pub key: String,
    /// What it is, for people.
    pub label: String,
    /// Its unit: `%`, `m`, `s`, `ppb`, `%RH`, `degC` or empty.
    pub unit: String,
    /// The value; `None` when the version holds nothing to compute it from (a FAIL).
    pub value: Option<f64>,
    /// Its 95 % interval over the trials ([`folds::trial_interval`]), for the accuracies the
    /// bands judge: how far another campaign of as many trials might put it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interval: Option<[f64; 2]>,
    /// Where it must lie.
    pub band: Band,
    /// What the band is measured against (chance, the majority class, the mean predictor),
    /// when there is such a floor.
    pub floor: Option<f64>,
    /// Where the band comes from.
    pub source: String,
}

impl Figure {
    /// A figure named `key` with its value and band (no floor, no source).
    pub fn new(key: &str, label: &str, unit: &str, value: Option<f64>, band: Band) -> Self {
        Self {
            key: key.into(),
            label: label.into(),
            unit: unit.into(),
            value: value.filter(|v| v.is_finite()),
            interval: None,
            band,
            floor: None,
            source: String::new(),
        }
    }

    /// With the floor it is measured against.
    pub fn floor(mut self, floor: f64) -> Self {
        self.floor = Some(floor);
        self
    }

    /// With its interval over the trials.
    pub fn interval(mut self, interval: Option<[f64; 2]>) -> Self {
        self.interval = interval;
        self
    }

    /// With where its band comes from.
    pub fn source(mut self, source: &str) -> Self {
        self.source = source.into();
        self
    }

    /// A judged figure passes when it was computed and lies in its band; a reported one always.
    pub fn pass(&self) -> bool {
        match self.band {
            Band::Reported => true,
            band => self.value.is_some_and(|v| band.holds(v)),
        }
    }
}

/// A row-normalised confusion matrix (%), rows the true class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Confusion {
    /// Class names, in row order.
    pub classes: Vec<String>,
    /// `rows[true][predicted]`, each row summing to 100 (or 0 for an unseen class).
    pub rows: Vec<Vec<f64>>,
}

/// A calibration's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The version judged (`NAME@vN`).
    pub dataset: String,
    /// Trials in it.
    pub trials: usize,
    /// Single-array windows used (after thinning) and in the version.
    pub windows_single: [usize; 2],
    /// Multi-array windows used (after thinning) and in the version.
    pub windows_multi: [usize; 2],
    /// The options used.
    pub options: Options,
    /// The figures, in table order.
    pub figures: Vec<Figure>,
    /// The single-array species reference's confusion matrix.
    pub confusion: Confusion,
    /// The samples' marginals.
    pub marginals: Option<Marginals>,
}

impl Report {
    /// Whether every judged figure passes.
    pub fn passed(&self) -> bool {
        self.figures.iter().all(Figure::pass)
    }

    /// The figure named `key`.
    pub fn figure(&self, key: &str) -> Option<&Figure> {
        self.figures.iter().find(|f| f.key == key)
    }
}

/// The stages a calibration reports as it goes (for a progress bar).
pub const STAGES: [&str; 8] = [
    "single-array species",
    "single-array direction",
    "six-array species",
    "six-array direction",
    "nearest array",
    "distance",
    "leakage guards",
    "marginals",
];

/// Computes every figure of the version `set` holds (see the module docs); `stage` is told the
/// index into [`STAGES`] of each stage as it starts, and stops the calibration there by
/// returning `Break` (then `Ok(None)`).
pub fn calibrate(
    set: &Set,
    dataset: &str,
    options: &Options,
    stage: &mut dyn FnMut(usize) -> ControlFlow<()>,
) -> Result<Option<Report>> {
    let trial_species: Vec<u8> = set.trials.iter().map(|t| t.species).collect();
    let trial_fold = folds::assign(&trial_species, options.folds, options.seed);
    let single = thinned(set.single.len(), options.max_windows);
    let multi = thinned(set.multi.len(), options.max_windows);
    let cv = Cv {
        trial_fold: &trial_fold,
        options,
    };
    let mut figures = Vec::new();

    if stage(0).is_break() {
        return Ok(None);
    }
    let s_rows = Rows::single(set, &single);
    let species_majority = majority(&s_rows.species);
    let (species, confusion_pred) = cv.best_classifier(&s_rows, &s_rows.species)?;
    figures.extend(species.figures(
        "single_species",
        "single-array species",
        Band::Within { lo: 60.0, hi: 80.0 },
        species_majority,
        "sim-physics.md section 7; paper 69.9 %",
    ));
    let confusion = confusion(&s_rows.species, &confusion_pred, &set.classes);
    figures.push(confusable_share(&confusion, &options.confusable));

    if stage(1).is_break() {
        return Ok(None);
    }
    let (direction, _) = cv.best_classifier(&s_rows, &s_rows.bin)?;
    figures.extend(direction.figures(
        "single_direction",
        "single-array direction",
        Band::Within { lo: 50.0, hi: 70.0 },
        majority(&s_rows.bin),
        "sim-physics.md section 7; paper 57.0 %",
    ));

    let m_rows = Rows::multi(set, &multi);
    if stage(2).is_break() {
        return Ok(None);
    }
    let multi_species = if m_rows.len() > 0 {
        cv.best_classifier(&m_rows, &m_rows.species)?.0
    } else {
        Scores::default()
    };
    figures.extend(multi_species.figures(
        "multi_species",
        "six-array species",
        Band::AtLeast {
            lo: species.best().unwrap_or(f64::NAN) + 5.0,
        },
        majority(&m_rows.species),
        "one array + 5 pts (paper: + 9.7)",
    ));
    if stage(3).is_break() {
        return Ok(None);
    }
    let multi_direction = if m_rows.len() > 0 {
        cv.best_classifier(&m_rows, &m_rows.bin)?.0
    } else {
        Scores::default()
    };
    figures.extend(multi_direction.figures(
        "multi_direction",
        "six-array direction (bed quadrant)",
        Band::AtLeast {
            lo: direction.best().unwrap_or(f64::NAN) + 10.0,
        },
        majority(&m_rows.bin),
        "one array + 10 pts (paper: + 18.7)",
    ));

    if stage(4).is_break() {
        return Ok(None);
    }
    let nearest = nearest_agreement(&set.single);
    figures.extend([
        Figure::new(
            "nearest_array",
            "strongest array is the nearest (own scale)",
            "%",
            nearest.relative,
            Band::AtLeast { lo: 60.0 },
        )
        .floor(nearest.floor)
        .source("a culture 0.1-0.65 m from a board: most of the time"),
        Figure::new(
            "nearest_array_raw",
            "  on the raw readings (units' gains differ)",
            "%",
            nearest.raw,
            Band::Reported,
        ),
    ]);

    if stage(5).is_break() {
        return Ok(None);
    }
    let [plain, textured, mean_mae] = cv.distance(&s_rows)?;
    figures.extend([
        Figure::new(
            "distance_mae",
            "distance forest MAE",
            "m",
            [plain, textured].into_iter().flatten().reduce(f64::min),
            Band::AtMost {
                hi: mean_mae.unwrap_or(f64::NAN) * 0.85,
            },
        )
        .floor(mean_mae.unwrap_or(f64::NAN))
        .source("15 % below the mean predictor (paper 0.110-0.131 m)"),
        Figure::new(
            "distance_mae_forest",
            "  random forest, static features",
            "m",
            plain,
            Band::Reported,
        ),
        Figure::new(
            "distance_mae_textured",
            "  random forest, ratios and texture",
            "m",
            textured,
            Band::Reported,
        ),
    ]);

    if stage(6).is_break() {
        return Ok(None);
    }
    figures.extend(cv.guards(set, &single, &s_rows, species_majority)?);

    if stage(7).is_break() {
        return Ok(None);
    }
    figures.extend(marginal_figures(set.marginals.as_ref()));

    Ok(Some(Report {
        dataset: dataset.into(),
        trials: set.trials.len(),
        windows_single: [single.len(), set.single.len()],
        windows_multi: [multi.len(), set.multi.len()],
        options: options.clone(),
        figures,
        confusion,
        marginals: set.marginals.clone(),
    }))
}

/// Every `k`-th of `n` rows, `k` the smallest step that keeps at most `max`.
fn thinned(n: usize, max: usize) -> Vec<usize> {
    let step = n.div_ceil(max.max(1)).max(1);
    (0..n).step_by(step).collect()
}

/// The share (%) of the largest class.
fn majority(labels: &[u8]) -> f64 {
    let mut counts = [0usize; 256];
    for &l in labels {
        counts[usize::from(l)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(0);
    100.0 * top as f64 / labels.len().max(1) as f64
}

/// The windows a model sees: both feature sets, the labels, the trial of each.
struct Rows {
    /// Static features (mean, std, max per channel; per array for multi-array windows).
    forest: Vec<f32>,
    forest_dim: usize,
    /// Section 7's features, likewise.
    linear: Vec<f32>,
    linear_dim: usize,
    /// The composition ([`composition`]), likewise.
    ratios: Vec<f32>,
    ratios_dim: usize,
    /// The static features, the composition and the [`texture`], likewise.
    textured: Vec<f32>,
    textured_dim: usize,
    species: Vec<u8>,
    bin: Vec<u8>,
    distance_m: Vec<f32>,
    trial: Vec<usize>,
}

impl Rows {
    fn len(&self) -> usize {
        self.species.len()
    }

    /// The static features of row `row` (the forest's inputs).
    fn static_features(&self, row: usize) -> &[f32] {
        &self.forest[row * self.forest_dim..(row + 1) * self.forest_dim]
    }

    fn of(windows: &set::Rows, chosen: &[usize]) -> Self {
        let shape = windows.shape;
        let channels = shape.channels;
        let arrays = shape.arrays.max(1);
        let gas = scensory_labeling::GAS_CHANNELS.min(channels);
        let forest_dim = arrays * crate::features::PER_CHANNEL * channels;
        let ratios_dim = arrays * (gas + 1);
        let mut rows = Self {
            forest: Vec::new(),
            forest_dim,
            linear: Vec::new(),
            linear_dim: arrays * logistic::dim(channels),
            ratios: Vec::new(),
            ratios_dim,
            textured: Vec::new(),
            textured_dim: forest_dim + ratios_dim + arrays * TEXTURE_PER_GAS * gas,
            species: Vec::new(),
            bin: Vec::new(),
            distance_m: Vec::new(),
            trial: Vec::new(),
        };
        for &i in chosen {
            let w = windows.window(i);
            for a in 0..arrays {
                // Time-major, then array, then channel: array a's own steps x channels window.
                let own: Vec<f32> = (0..shape.steps)
                    .flat_map(|t| {
                        let at = (t * arrays + a) * channels;
                        w[at..at + channels].iter().copied()
                    })
                    .collect();
                let (plain, ratios) =
                    (static_features(&own, channels), composition(&own, channels));
                rows.textured.extend(plain.iter().chain(&ratios));
                rows.textured.extend(texture(&own, channels));
                rows.forest.extend(plain);
                rows.linear.extend(logistic::features(&own, channels));
                rows.ratios.extend(ratios);
            }
            rows.species.push(windows.species[i]);
            rows.bin.push(windows.bin[i]);
            rows.distance_m.push(windows.distance_m[i]);
            rows.trial.push(windows.trial[i]);
        }
        rows
    }

    fn single(set: &Set, chosen: &[usize]) -> Self {
        Self::of(&set.single, chosen)
    }

    fn multi(set: &Set, chosen: &[usize]) -> Self {
        Self::of(&set.multi, chosen)
    }
}

/// The four reference models' accuracies (%) on one task.
#[derive(Debug, Clone, Copy, Default)]
struct Scores {
    /// The best model's interval over the trials.
    interval: Option<[f64; 2]>,
    forest: Option<f64>,
    composition: Option<f64>,
    textured: Option<f64>,
    linear: Option<f64>,
}

impl Scores {
    fn best(self) -> Option<f64> {
        [self.forest, self.composition, self.textured, self.linear]
            .into_iter()
            .flatten()
            .reduce(f64::max)
    }

    /// The banded figure (the best model) and the four models' rows.
    fn figures(self, key: &str, label: &str, band: Band, floor: f64, source: &str) -> [Figure; 5] {
        [
            Figure::new(key, label, "%", self.best(), band)
                .interval(self.interval)
                .floor(floor)
                .source(source),
            Figure::new(
                &format!("{key}_forest"),
                "  random forest, static features",
                "%",
                self.forest,
                Band::Reported,
            ),
            Figure::new(
                &format!("{key}_composition"),
                "  random forest, log channel ratios",
                "%",
                self.composition,
                Band::Reported,
            ),
            Figure::new(
                &format!("{key}_textured"),
                "  random forest, ratios and texture",
                "%",
                self.textured,
                Band::Reported,
            ),
            Figure::new(
                &format!("{key}_logistic"),
                "  logistic regression, section 7 features",
                "%",
                self.linear,
                Band::Reported,
            ),
        ]
    }
}

/// Accuracy (%) of out-of-fold predictions.
fn accuracy(truth: &[u8], predicted: &[Option<usize>]) -> Option<f64> {
    let scored: Vec<bool> = hits(truth, predicted).into_iter().flatten().collect();
    (!scored.is_empty())
        .then(|| 100.0 * scored.iter().filter(|&&b| b).count() as f64 / scored.len() as f64)
}

/// Whether each out-of-fold prediction is right (`None`: not predicted).
fn hits(truth: &[u8], predicted: &[Option<usize>]) -> Vec<Option<bool>> {
    truth
        .iter()
        .zip(predicted)
        .map(|(&t, p)| p.map(|p| p == usize::from(t)))
        .collect()
}

/// The cross-validation every model goes through.
struct Cv<'a> {
    trial_fold: &'a [usize],
    options: &'a Options,
}

impl Cv<'_> {
    fn forest(
        &self,
        x: &[f32],
        dim: usize,
        row_trial: &[usize],
        y: &[u8],
    ) -> Result<Vec<Option<usize>>> {
        folds::cross_predict(
            row_trial,
            self.trial_fold,
            self.options.folds,
            |train, test| {
                let labels: Vec<u8> = train.iter().map(|&r| y[r]).collect();
                let rf = RandomForest::fit(
                    &folds::select(x, dim, train),
                    dim,
                    &labels,
                    &self.options.forest,
                    self.options.seed,
                )?;
                rf.predict(&folds::select(x, dim, test))
            },
        )
    }

    fn linear(
        &self,
        x: &[f32],
        dim: usize,
        row_trial: &[usize],
        y: &[u8],
    ) -> Result<Vec<Option<usize>>> {
        folds::cross_predict(
            row_trial,
            self.trial_fold,
            self.options.folds,
            |train, test| {
                // smartcore's L-BFGS reads its matrix element by element: fitted on an even
                // thinning of the training rows it stays affordable, and a linear model has
                // few parameters to fit.
                let train: Vec<usize> = thinned(train.len(), LINEAR_ROWS)
                    .into_iter()
                    .map(|i| train[i])
                    .collect();
                let labels: Vec<u8> = train.iter().map(|&r| y[r]).collect();
                let lr = logistic::Logistic::fit(&folds::select(x, dim, &train), dim, &labels)?;
                lr.predict(&folds::select(x, dim, test))
            },
        )
    }

    /// The four models' accuracies on labels `y`, and the best model's predictions.
    fn best_classifier(&self, rows: &Rows, y: &[u8]) -> Result<(Scores, Vec<Option<usize>>)> {
        let f = self.forest(&rows.forest, rows.forest_dim, &rows.trial, y)?;
        let c = self.forest(&rows.ratios, rows.ratios_dim, &rows.trial, y)?;
        let t = self.forest(&rows.textured, rows.textured_dim, &rows.trial, y)?;
        let l = self.linear(&rows.linear, rows.linear_dim, &rows.trial, y)?;
        let mut scores = Scores {
            interval: None,
            forest: accuracy(y, &f),
            composition: accuracy(y, &c),
            textured: accuracy(y, &t),
            linear: accuracy(y, &l),
        };
        let best = [
            (scores.forest, f),
            (scores.composition, c),
            (scores.textured, t),
            (scores.linear, l),
        ]
        .into_iter()
        .reduce(|a, b| if b.0 > a.0 { b } else { a })
        .map_or_else(Vec::new, |(_, p)| p);
        scores.interval =
            folds::trial_interval(&hits(y, &best), &rows.trial, RESAMPLES, self.options.seed);
        Ok((scores, best))
    }

    /// The MAE of the distance forest on static features, of the one on the textured features,
    /// and of the mean predictor (each fold's training mean), m.
    fn distance(&self, rows: &Rows) -> Result<[Option<f64>; 3]> {
        let y = &rows.distance_m;
        let forest = |x: &[f32], dim: usize| {
            folds::cross_predict(
                &rows.trial,
                self.trial_fold,
                self.options.folds,
                |train, test| {
                    let targets: Vec<f32> = train.iter().map(|&r| y[r]).collect();
                    let rf = RandomForestRegression::fit(
                        &folds::select(x, dim, train),
                        dim,
                        &targets,
                        &self.options.forest,
                        self.options.seed,
                    )?;
                    rf.predict(&folds::select(x, dim, test))
                },
            )
        };
        let plain = forest(&rows.forest, rows.forest_dim)?;
        let textured = forest(&rows.textured, rows.textured_dim)?;
        let mean = folds::cross_predict(
            &rows.trial,
            self.trial_fold,
            self.options.folds,
            |train, test| {
                let m = train.iter().map(|&r| f64::from(y[r])).sum::<f64>() / train.len() as f64;
                Ok(vec![m as f32; test.len()])
            },
        )?;
        let mae = |p: &[Option<f32>]| {
            let errors: Vec<f64> = y
                .iter()
                .zip(p)
                .filter_map(|(&t, p)| p.map(|p| f64::from((p - t).abs())))
                .collect();
            (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64)
        };
        Ok([mae(&plain), mae(&textured), mae(&mean)])
    }

    /// The leakage guards: forests on what must not identify the species.
    fn guards(
        &self,
        set: &Set,
        chosen: &[usize],
        rows: &Rows,
        majority: f64,
    ) -> Result<Vec<Figure>> {
        let w = &set.single;
        let channels = w.shape.channels;
        let mut baseline = Vec::new();
        let mut climate = Vec::new();
        let mut array = Vec::new();
        let mut time = Vec::new();
        let mut magnitude = Vec::new();
        const DAY_NS: u64 = 86_400_000_000_000;
        for (row, &i) in chosen.iter().enumerate() {
            let b = set.baselines.get(&(w.trial[i], w.array[i]));
            baseline.extend(b.map_or([0.0; scensory_dataset::store::FEATURES], |b| *b));
            let f = rows.static_features(row);
            for c in [scensory_labeling::HUMIDITY, scensory_labeling::TEMPERATURE] {
                climate.extend((0..crate::features::PER_CHANNEL).map(|k| f[k * channels + c]));
            }
            array.push(f32::from(w.array[i]));
            time.push(((w.start_ns[i] % DAY_NS) as f64 / 3.6e12) as f32);
            let mox: f32 = f[..MOX_CHANNELS].iter().map(|m| m.max(0.0)).sum();
            magnitude.push((mox + 1e-3).ln());
        }
        let chance_band = Band::AtMost {
            hi: SPECIES_CHANCE + GUARD_MARGIN,
        };
        let guard = |key: &str,
                     label: &str,
                     x: &[f32],
                     dim: usize,
                     band: Band,
                     source: &str|
         -> Result<Figure> {
            let p = self.forest(x, dim, &rows.trial, &rows.species)?;
            Ok(
                Figure::new(key, label, "%", accuracy(&rows.species, &p), band)
                    .floor(majority)
                    .source(source),
            )
        };
        let chance = "chance (20 %) + 5 pts";
        Ok(vec![
            guard(
                "guard_baseline",
                "guard: species from the pre-trial baseline",
                &baseline,
                scensory_dataset::store::FEATURES,
                chance_band,
                chance,
            )?,
            guard(
                "guard_climate",
                "guard: species from T/RH alone",
                &climate,
                2 * crate::features::PER_CHANNEL,
                chance_band,
                chance,
            )?,
            guard(
                "guard_array",
                "guard: species from the array id",
                &array,
                1,
                chance_band,
                chance,
            )?,
            guard(
                "guard_time",
                "guard: species from the time of day",
                &time,
                1,
                chance_band,
                chance,
            )?,
            guard(
                "guard_magnitude",
                "guard: species from total magnitude",
                &magnitude,
                1,
                Band::AtMost { hi: 35.0 },
                "a weak legitimate cue: <= 35 %",
            )?,
        ])
    }
}

/// How often the array reading strongest is the one nearest the source.
struct Nearest {
    /// Share (%) when each array's reading is taken over its own median reading.
    relative: Option<f64>,
    /// Share (%) on the readings as they are.
    raw: Option<f64>,
    /// What guessing an array at random would score (%).
    floor: f64,
}

/// Over the moments two or more arrays have a window (same trial, same start), how often the
/// array whose summed baseline-corrected MOx mean is largest is the one nearest the source.
///
/// The banded share takes each array's reading over that array's median reading in the version
/// (a unit calibration from the data, no labels): MOx units differ in gain and clean-air
/// resistance by more than the near-field gradient between two boards 0.1-0.65 m from the dish
/// (section 4.1's unit spread), so on raw readings the highest-gain board wins wherever it
/// stands. In the default calibration the raw share is 51.7 % and the board with the lowest
/// median reads strongest in 0.7 % of the moments it is nearest. Every window counts, not the
/// models' thinned share: thinning keeps some of a moment's arrays and drops others, which
/// makes the choice easier (62.7 % raw against a floor of 46.4 % with every fourth window).
fn nearest_agreement(w: &set::Rows) -> Nearest {
    let channels = w.shape.channels.max(1);
    let strength: Vec<f32> = (0..w.len())
        .map(|i| {
            w.window(i)
                .chunks(channels)
                .flat_map(|sample| &sample[..MOX_CHANNELS.min(sample.len())])
                .sum()
        })
        .collect();
    let mut per_array: std::collections::BTreeMap<u8, Vec<f32>> = Default::default();
    for (i, &s) in strength.iter().enumerate() {
        per_array.entry(w.array[i]).or_default().push(s);
    }
    let median: std::collections::BTreeMap<u8, f32> = per_array
        .into_iter()
        .map(|(array, mut s)| {
            s.sort_by(f32::total_cmp);
            (array, s[s.len() / 2].max(f32::MIN_POSITIVE))
        })
        .collect();
    // Per moment: (raw strength, relative strength, distance) of each array with a window.
    let mut moments: std::collections::BTreeMap<(usize, u64), Vec<[f32; 3]>> = Default::default();
    for (i, &s) in strength.iter().enumerate() {
        let relative = s / median.get(&w.array[i]).copied().unwrap_or(1.0);
        moments
            .entry((w.trial[i], w.start_ns[i]))
            .or_default()
            .push([s, relative, w.distance_m[i]]);
    }
    let contested: Vec<&Vec<[f32; 3]>> = moments.values().filter(|a| a.len() >= 2).collect();
    let argmax = |a: &[[f32; 3]], k: usize| {
        a.iter()
            .enumerate()
            .max_by(|x, y| x.1[k].total_cmp(&y.1[k]))
            .map(|(i, _)| i)
    };
    let share = |k: usize| {
        let hits = contested
            .iter()
            .filter(|a| {
                let nearest = a
                    .iter()
                    .enumerate()
                    .min_by(|x, y| x.1[2].total_cmp(&y.1[2]))
                    .map(|(i, _)| i);
                argmax(a, k) == nearest
            })
            .count();
        (!contested.is_empty()).then(|| 100.0 * hits as f64 / contested.len() as f64)
    };
    let chance: f64 = contested.iter().map(|a| 1.0 / a.len() as f64).sum();
    Nearest {
        relative: share(1),
        raw: share(0),
        floor: 100.0 * chance / contested.len().max(1) as f64,
    }
}

/// The row-normalised confusion matrix of out-of-fold predictions.
fn confusion(truth: &[u8], predicted: &[Option<usize>], classes: &[String]) -> Confusion {
    let k = classes.len();
    let mut counts = vec![vec![0usize; k]; k];
    for (&t, p) in truth.iter().zip(predicted) {
        if let Some(p) = p
            && usize::from(t) < k
            && *p < k
        {
            counts[usize::from(t)][*p] += 1;
        }
    }
    let rows = counts
        .into_iter()
        .map(|row| {
            let n: usize = row.iter().sum();
            row.into_iter()
                .map(|c| 100.0 * c as f64 / n.max(1) as f64)
                .collect()
        })
        .collect();
    Confusion {
        classes: classes.to_vec(),
        rows,
    }
}

/// Of the confusable species' errors, the share (%) that go to another confusable species,
/// against the share errors spread evenly over the other classes would give.
fn confusable_share(c: &Confusion, group: &[String]) -> Figure {
    let members: Vec<usize> = (0..c.classes.len())
        .filter(|&i| group.contains(&c.classes[i]))
        .collect();
    let (mut inside, mut errors) = (0.0, 0.0);
    for &t in &members {
        for (p, share) in c.rows[t].iter().enumerate() {
            if p != t {
                errors += share;
                if members.contains(&p) {
                    inside += share;
                }
            }
        }
    }
    let others = c.classes.len().saturating_sub(1).max(1) as f64;
    let even = 100.0 * (members.len().saturating_sub(1)) as f64 / others;
    let value = (members.len() >= 2 && errors > 0.0).then(|| 100.0 * inside / errors);
    Figure::new(
        "confusion_structure",
        "confusable species' errors among themselves",
        "%",
        value,
        Band::AtLeast { lo: 60.0 },
    )
    .floor(even)
    .source(&format!(
        "section 7: {} confused with each other",
        group.join(", ")
    ))
}

/// The marginals' figures.
fn marginal_figures(m: Option<&Marginals>) -> Vec<Figure> {
    let get = |f: fn(&Marginals) -> Option<f64>| m.and_then(f);
    // ref/ has no real-data figure for the shapes: reported, for `--against` to set beside a
    // lab's own.
    let shape = "reported: no real-data figure in ref/";
    vec![
        Figure::new(
            "mox_p99",
            "MOx p99 after baseline",
            "",
            get(|m| Some(m.mox_p99)),
            Band::Within { lo: 4.5, hi: 7.5 },
        )
        .source("real data: about 6"),
        Figure::new(
            "hcho_max",
            "HCHO maximum",
            "ppb",
            get(|m| Some(m.hcho_max)),
            Band::Within { lo: 20.0, hi: 40.0 },
        )
        .source("real data: about 31"),
        Figure::new(
            "rh_min",
            "RH lowest",
            "%RH",
            get(|m| Some(m.rh_pct[0])),
            Band::AtLeast { lo: 10.0 },
        )
        .source("real data: 10-21 %"),
        Figure::new(
            "rh_max",
            "RH highest",
            "%RH",
            get(|m| Some(m.rh_pct[1])),
            Band::AtMost { hi: 21.0 },
        )
        .source("real data: 10-21 %"),
        Figure::new(
            "t_min",
            "T lowest",
            "degC",
            get(|m| Some(m.t_c[0])),
            Band::AtLeast { lo: 27.7 },
        )
        .source("real data: 27.7-34 degC"),
        Figure::new(
            "t_max",
            "T highest",
            "degC",
            get(|m| Some(m.t_c[1])),
            Band::AtMost { hi: 34.0 },
        )
        .source("real data: 27.7-34 degC"),
        Figure::new(
            "mox_noise",
            "MOx noise in clean air (std)",
            "",
            get(|m| m.mox_noise),
            Band::Reported,
        )
        .source(shape),
        Figure::new(
            "autocorr_s",
            "MOx autocorrelation time",
            "s",
            get(|m| m.autocorr_s),
            Band::Reported,
        )
        .source(shape),
        Figure::new(
            "rise_s",
            "MOx rise to 63 %",
            "s",
            get(|m| m.rise_s),
            Band::Reported,
        )
        .source(shape),
        Figure::new(
            "decay_s",
            "MOx decay to 37 % under the purge",
            "s",
            get(|m| m.decay_s),
            Band::Reported,
        )
        .source(shape),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_array_is_judged_on_each_arrays_own_scale_and_on_raw_readings() {
        // (start, array, MOx level, HCHO, distance) of one trial. Array 0's unit reads high: its
        // levels 6, 3, 9 have the median 6; array 1's 5, 1.2, 2, 1.5 the median 2 (the upper
        // middle of four). Raw, array 0 reads strongest at every contested moment and is
        // nearest only at t=2 (1 of 3); on their own scales t=0 is 1 against 2.5, t=1 0.5
        // against 0.6, t=2 1.5 against 1: all three right. The lone window at t=3 is no
        // contest. HCHO (50 on array 1 at t=2) is no MOx and is not read.
        let windows = [
            (0, 0, 6.0, 0.0, 0.5),
            (0, 1, 5.0, 0.0, 0.2),
            (1, 0, 3.0, 0.0, 0.6),
            (1, 1, 1.2, 0.0, 0.3),
            (2, 0, 9.0, 0.0, 0.2),
            (2, 1, 2.0, 50.0, 0.4),
            (3, 1, 1.5, 0.0, 0.3),
        ];
        let mut rows = set::Rows {
            shape: scensory_dataset::store::Shape {
                steps: 2,
                arrays: 1,
                channels: 9,
            },
            ..set::Rows::default()
        };
        for (start, array, level, hcho, distance) in windows {
            let sample = [level, level, level, level, level, level, hcho, 100.0, 100.0];
            rows.features.extend(sample.iter().chain(&sample));
            rows.species.push(0);
            rows.bin.push(0);
            rows.distance_m.push(distance);
            rows.trial.push(0);
            rows.array.push(array);
            rows.start_ns.push(start);
        }
        let n = nearest_agreement(&rows);
        assert_eq!(n.relative, Some(100.0));
        assert!((n.raw.unwrap() - 100.0 / 3.0).abs() < 1e-9, "{:?}", n.raw);
        assert_eq!(n.floor, 50.0);
        assert_eq!(nearest_agreement(&set::Rows::default()).relative, None);
    }

    #[test]
    fn texture_is_the_spread_of_the_differences_raw_and_over_the_level() {
        // Four steps of nine channels. Gas channel 0 reads 1, 2, 4, 7: first differences 1, 2,
        // 3 (mean 2, deviations -1, 0, 1, population std sqrt(2/3)), second differences 1, 1
        // (std 0), level 14/4 = 3.5. Channel 1 holds 5 (no spread). The other gas channels read
        // 0, below the floor, which stands in as their level; humidity and temperature (the
        // last two) are not gas and are not read.
        let steps = [1.0f32, 2.0, 4.0, 7.0];
        let window: Vec<f32> = steps
            .iter()
            .flat_map(|&v| [v, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 40.0 * v, -3.0 * v])
            .collect();
        let t = texture(&window, 9);
        assert_eq!(t.len(), 21);
        let rough = (2.0f64 / 3.0).sqrt();
        assert!((f64::from(t[0]) - rough).abs() < 1e-6, "{t:?}");
        assert!((f64::from(t[7]) - rough / 3.5).abs() < 1e-6);
        assert_eq!(t[14], 0.0);
        for c in 1..7 {
            assert_eq!([t[c], t[7 + c], t[14 + c]], [0.0; 3], "channel {c}");
        }
        // A louder copy of the same signal is as rough relative to its level.
        let louder: Vec<f32> = window.iter().map(|v| 10.0 * v).collect();
        let l = texture(&louder, 9);
        assert!((l[0] - 10.0 * t[0]).abs() < 1e-5);
        assert!((l[7] - t[7]).abs() < 1e-6);
    }

    #[test]
    fn composition_is_the_centred_log_ratios_and_the_log_geometric_mean() {
        // Two steps of nine channels; the gas channels' means are e^0 .. e^6, so their logs are
        // 0..6, centred on 3. Humidity and temperature (the last two) are not gas.
        let e = std::f32::consts::E;
        let step: Vec<f32> = (0..7).map(|c| e.powi(c)).chain([15.0, 30.0]).collect();
        let window: Vec<f32> = step.iter().chain(&step).copied().collect();
        let c = composition(&window, 9);
        let want = [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 3.0];
        assert_eq!(c.len(), want.len());
        for (got, want) in c.iter().zip(want) {
            assert!((got - want).abs() < 1e-4, "{c:?}");
        }
        // Scaling every gas channel moves only the last coordinate; a channel at or below zero
        // counts as the floor.
        let doubled: Vec<f32> = window
            .iter()
            .enumerate()
            .map(|(i, v)| if i % 9 < 7 { 2.0 * v } else { *v })
            .collect();
        let d = composition(&doubled, 9);
        assert!(
            c[..7]
                .iter()
                .zip(&d[..7])
                .all(|(a, b)| (a - b).abs() < 1e-4)
        );
        assert!((d[7] - c[7] - 2.0f32.ln()).abs() < 1e-4);
        let mut dark = window.clone();
        dark[0] = -1.0;
        dark[9] = -1.0;
        let k = composition(&dark, 9);
        let logs: Vec<f64> = std::iter::once(f64::from(COMPOSITION_FLOOR).ln())
            .chain((1..7).map(f64::from))
            .collect();
        let centre = logs.iter().sum::<f64>() / 7.0;
        assert!((f64::from(k[0]) - (logs[0] - centre)).abs() < 1e-4);
    }
}
