//! The build's configuration (`--config dataset.toml`): every parameter of DESIGN section 7,
//! the paper's values by default. The resolved configuration is written into the manifest in
//! the same form, so a version's `config` can be saved as TOML and passed back, and `predict`
//! cuts a recording with the configuration its run's dataset was built with.
//!
//! Not here: what the parameters do (the [`crate::pipeline`] stages) or the split rule's
//! logic ([`crate::split`]).

use crate::split::SplitRule;
use crate::{DatasetError, Result};
use scensory_labeling::{DistanceBand, LabelRules, StablePose};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Most samples a filter may span (a minute at 10 Hz).
const MAX_FILTER_SAMPLES: usize = 600;
/// Most samples in a window or between window starts (ten minutes at 10 Hz).
const MAX_WINDOW_SAMPLES: usize = 6000;
/// Longest gap the build may fill by interpolation (s).
const MAX_GAP_S: f64 = 60.0;

/// Everything a build is parameterised by.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BuildConfig {
    /// Grid, smoothing and baseline.
    pub preprocess: PreprocessConfig,
    /// Windows and filters.
    pub windows: WindowConfig,
    /// Held-out splits.
    pub split: SplitRule,
}

/// Preprocessing parameters (DESIGN section 7 defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreprocessConfig {
    /// Longest gap filled by interpolation (s); longer gaps split segments.
    pub max_gap_s: f64,
    /// Trailing moving-average length (samples).
    pub mean_samples: usize,
    /// Savitzky-Golay window (samples, odd; order 2).
    pub savgol_window: usize,
    /// Filtered samples before `present` that make the baseline.
    pub baseline_samples: usize,
}

impl PreprocessConfig {
    /// The most empty 100 ms grid cells filled by interpolation (`max_gap_s`, whole cells).
    pub fn max_gap_cells(&self) -> usize {
        (self.max_gap_s * 1e9 / crate::pipeline::preprocess::GRID_NS as f64).floor() as usize
    }
}

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self {
            max_gap_s: 0.5,
            mean_samples: 10,
            savgol_window: 41,
            baseline_samples: 5,
        }
    }
}

/// Window cutting parameters (written as plain numbers, degrees and seconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "WindowsFile", into = "WindowsFile")]
pub struct WindowConfig {
    /// Samples per window (3 s).
    pub length: usize,
    /// Samples between window starts.
    pub stride: usize,
    /// Boundary, distance band and stable-pose rules.
    pub rules: LabelRules,
}

impl Default for WindowConfig {
    fn default() -> Self {
        Self {
            length: 30,
            stride: 10,
            rules: LabelRules::default(),
        }
    }
}

/// [`WindowConfig`] as written: plain numbers, degrees and seconds.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct WindowsFile {
    /// Samples per window.
    pub length: usize,
    /// Samples between window starts.
    pub stride: usize,
    /// Bearings this close to an axis are dropped (deg).
    pub boundary_deg: f64,
    /// Kept mean distances, exclusive (m).
    pub distance_band_m: [f64; 2],
    /// The stable-pose look-back (s).
    pub stable_window_s: f64,
    /// Two positions in the look-back this far apart mean the source moved (m).
    pub stable_tolerance_m: f64,
}

impl Default for WindowsFile {
    fn default() -> Self {
        WindowConfig::default().into()
    }
}

impl From<WindowConfig> for WindowsFile {
    fn from(s: WindowConfig) -> Self {
        Self {
            length: s.length,
            stride: s.stride,
            boundary_deg: s.rules.boundary_rad.to_degrees(),
            distance_band_m: [s.rules.distance_band.min_m, s.rules.distance_band.max_m],
            stable_window_s: s.rules.stable_pose.window_ns as f64 / 1e9,
            stable_tolerance_m: s.rules.stable_pose.tolerance_m,
        }
    }
}

impl TryFrom<WindowsFile> for WindowConfig {
    type Error = String;

    fn try_from(f: WindowsFile) -> Result<Self, String> {
        if f.length == 0 || f.stride == 0 {
            return Err(format!(
                "windows: length and stride must be at least 1 (got {} and {})",
                f.length, f.stride
            ));
        }
        let window_ok =
            f.stable_window_s.is_finite() && (0.0..=3600.0).contains(&f.stable_window_s);
        let tolerance_ok = f.stable_tolerance_m.is_finite() && f.stable_tolerance_m > 0.0;
        if !(window_ok && tolerance_ok) {
            return Err(format!(
                "windows: stable_window_s must be 0 to 3600 and stable_tolerance_m > 0 (got {} and {})",
                f.stable_window_s, f.stable_tolerance_m
            ));
        }
        let e = |e: scensory_labeling::LabelError| format!("windows: {e}");
        let rules = LabelRules {
            distance_band: DistanceBand::new(f.distance_band_m[0], f.distance_band_m[1])
                .map_err(e)?,
            stable_pose: StablePose {
                window_ns: (f.stable_window_s * 1e9).round() as u64,
                tolerance_m: f.stable_tolerance_m,
            },
            ..LabelRules::default()
        }
        .with_boundary_deg(f.boundary_deg)
        .map_err(e)?;
        Ok(Self {
            length: f.length,
            stride: f.stride,
            rules,
        })
    }
}

impl BuildConfig {
    /// Reads a `dataset.toml`: syntax and type errors give the line and column, and every other
    /// problem is named by its field.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_telling_split(path).map(|(c, _)| c)
    }

    /// [`BuildConfig::load`], also saying whether the file sets `[split]` (a build whose
    /// configuration sets none starts from its parent's rule).
    pub fn load_telling_split(path: &Path) -> Result<(Self, bool)> {
        let text = std::fs::read_to_string(path).map_err(|error| DatasetError::Io {
            file: path.to_path_buf(),
            error,
        })?;
        let parse = |e: toml::de::Error| DatasetError::Parse {
            file: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        };
        let config: BuildConfig = toml::from_str(&text).map_err(parse)?;
        // Read again as a table only to see which sections it sets (it parsed already).
        let sets_split = toml::from_str::<toml::Table>(&text)
            .map(|t| t.contains_key("split"))
            .unwrap_or(false);
        let problems = config.check();
        if problems.is_empty() {
            Ok((config, sets_split))
        } else {
            Err(DatasetError::Config {
                file: path.to_path_buf(),
                problems,
            })
        }
    }

    /// Problems a parse cannot see, by field path. Every count is bounded (a minute of samples
    /// for the filters, ten for a window) so that no file can ask for an absurd allocation.
    pub fn check(&self) -> Vec<String> {
        let p = &self.preprocess;
        let w = &self.windows;
        let mut out = Vec::new();
        let mut bounded = |field: &str, value: usize, range: std::ops::RangeInclusive<usize>| {
            if !range.contains(&value) {
                out.push(format!(
                    "{field}: must be {} to {}, got {value}",
                    range.start(),
                    range.end()
                ));
            }
        };
        bounded(
            "preprocess.mean_samples",
            p.mean_samples,
            1..=MAX_FILTER_SAMPLES,
        );
        bounded(
            "preprocess.baseline_samples",
            p.baseline_samples,
            1..=MAX_FILTER_SAMPLES,
        );
        bounded(
            "preprocess.savgol_window",
            p.savgol_window,
            3..=MAX_FILTER_SAMPLES,
        );
        bounded("windows.length", w.length, 1..=MAX_WINDOW_SAMPLES);
        bounded("windows.stride", w.stride, 1..=MAX_WINDOW_SAMPLES);
        if p.savgol_window.is_multiple_of(2) {
            out.push(format!(
                "preprocess.savgol_window: {} must be odd (order 2)",
                p.savgol_window
            ));
        }
        if !(p.max_gap_s.is_finite() && (0.0..=MAX_GAP_S).contains(&p.max_gap_s)) {
            out.push(format!(
                "preprocess.max_gap_s: must be 0 to {MAX_GAP_S} s, got {}",
                p.max_gap_s
            ));
        }
        out.extend(self.split.check());
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::split::{TestSplit, Validation};

    fn load(text: &str) -> Result<BuildConfig> {
        let dir = tempfile::tempdir().map_err(|error| DatasetError::Io {
            file: "tempdir".into(),
            error,
        })?;
        let path = dir.path().join("dataset.toml");
        std::fs::write(&path, text).map_err(|error| DatasetError::Io {
            file: path.clone(),
            error,
        })?;
        BuildConfig::load(&path)
    }

    #[test]
    fn defaults_are_the_papers_and_round_trip() -> Result<()> {
        let c = load("")?;
        assert_eq!(c, BuildConfig::default());
        assert_eq!(c.windows.length, 30);
        assert_eq!(c.preprocess.savgol_window, 41);
        let text = toml::to_string(&c).map_err(|e| DatasetError::Format {
            file: "toml".into(),
            message: e.to_string(),
        })?;
        assert_eq!(load(&text)?, c);
        Ok(())
    }

    #[test]
    fn a_config_sets_what_it_names() -> Result<()> {
        let c = load(
            "[windows]\nstride = 15\nboundary_deg = 5.0\n\n[split]\nseed = 7\n\
             test = { by = \"days\", days = [4, 5] }\nvalidation = { by = \"windows\", fraction = 0.3 }\n",
        )?;
        assert_eq!(c.windows.stride, 15);
        assert!((c.windows.rules.boundary_rad - 5f64.to_radians()).abs() < 1e-15);
        assert_eq!(c.split.test, TestSplit::Days { days: vec![4, 5] });
        assert_eq!(c.split.validation, Validation::Windows { fraction: 0.3 });
        Ok(())
    }

    #[test]
    fn problems_name_the_field_or_the_line() {
        let message = |t: &str| load(t).err().map(|e| e.to_string()).unwrap_or_default();
        let m = message("[preprocess]\nsavgol_window = 40\nmean_samples = 0\n");
        assert!(
            m.contains("preprocess.savgol_window: 40") && m.contains("preprocess.mean_samples"),
            "{m}"
        );
        let m = message("[windows]\nstrid = 3\n");
        assert!(m.contains("line 2") && m.contains("strid"), "{m}");
        let m = message("[windows]\ndistance_band_m = [0.7, 0.1]\n");
        assert!(m.contains("distance_band"), "{m}");
        let m = message("[split]\ntest = { by = \"days\", days = [] }\n");
        assert!(m.contains("split.test.days"), "{m}");
    }
}
