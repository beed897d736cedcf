//! The twin's knobs. One `difficulty` in [0, 1] sets the five that `sim-physics.md` section 7
//! bisects (trial mixture concentration `kappa`, near-source fluctuation `i0`, MOx white noise,
//! bulk meander, board shadowing) log-linearly between their easy and hard ends; any of them can
//! still be pinned by hand. The rest are the table's other knobs and the calibration constants
//! fitted to the real data's channel ranges. Everything not here is a fixed model constant with
//! its source in `sim-physics.md`.
//!
//! A config file holds a `[sim]` table (or is one); unknown keys are errors naming their path.

use crate::{Result, SimError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The simulator's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// 0 = easy (separable, clean), 1 = hard; 0.5 reproduces the paper's difficulty.
    pub difficulty: f64,
    /// Source emission and mixtures.
    pub emission: EmissionConfig,
    /// Air transport.
    pub transport: TransportConfig,
    /// Sensors.
    pub sensors: SensorConfig,
    /// Box temperature and humidity.
    pub env: EnvConfig,
    /// Evaluate every puff at every sensor with every image source (slow; the reference the
    /// shortcuts are measured against).
    pub exact_field: bool,
    /// Merge old puffs that have drifted together (conserves mass and spread; off only to
    /// measure its effect).
    pub merge_puffs: bool,
}

/// Emission knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmissionConfig {
    /// Median total emission (ug/min) of a species with relative emission 1 (calibration knob).
    pub scale_ug_min: f64,
    /// Spread of the per-trial lognormal emission factor.
    pub sigma_e: f64,
    /// Per-trial Dirichlet concentration around the plate's mixture; `None` follows difficulty.
    pub kappa: Option<f64>,
    /// Per-plate Dirichlet concentration around the species mean.
    pub kappa_plate: f64,
    /// Scale on the species' differences from one another (log-ratio geometry, see
    /// `Species::contrasted`); 1 is `sim-physics.md`'s table, whose differences the sensors'
    /// broad, saturating responses all but erase.
    pub contrast: f64,
    /// Range of the shared ethanol/acetaldehyde fraction `phi`.
    pub phi: [f64; 2],
    /// Headspace released when the lid opens, as seconds of steady emission.
    pub burst_equiv_s: f64,
    /// Range of the burst's decay time (s).
    pub burst_tau_s: [f64; 2],
}

/// Transport knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransportConfig {
    /// Range of the per-trial turbulent diffusivity (m^2/s).
    pub d_eff_m2_s: [f64; 2],
    /// Std of the bulk-air meander (m/s); `None` follows difficulty.
    pub bulk_m_s: Option<f64>,
    /// Exhaust-fan flow (m^3/h).
    pub fan_m3_h: f64,
    /// First-order loss to the walls (1/h); sticky classes lose three times faster.
    pub wall_per_h: f64,
    /// Exhaust point in `bed` (m); default: the +x wall's centre, near the ceiling.
    pub exhaust_m: Option<[f64; 3]>,
    /// Fraction of the box air exchanged with the room when the operator opens it.
    pub open_exchange: f64,
}

/// Sensor knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Scale on the datasheet MOx sensitivities (calibration knob: the real data's multi-unit
    /// responses at tens of ppb need a steeper low-concentration response than the datasheet's
    /// ppm-range fits).
    pub mox_k_scale: f64,
    /// MOx output scale: reported value = gain x divider volts (the real channels reach about 6,
    /// which a 5 V divider cannot; confirm your firmware's unit).
    pub mox_output_gain: f64,
    /// MOx white noise before the ADC (mV); `None` follows difficulty.
    pub mox_white_mv: Option<f64>,
    /// Per-array spread (lognormal sigma) of each MOx's class sensitivities.
    pub sensitivity_spread: f64,
    /// Per-day drift of each MOx's baseline resistance (lognormal sigma).
    pub drift_day: f64,
    /// Lateral offset of the sensor columns from the board's centre line (m).
    pub column_offset_m: f64,
    /// Board shadowing of a source behind the board; `None` follows difficulty.
    pub shadow: Option<f64>,
    /// Fluctuation intensity next to the source; `None` follows difficulty.
    pub fluctuation_i0: Option<f64>,
    /// Intermittency gate (blocks of no signal far from the source).
    pub gate: bool,
}

/// Temperature and humidity knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Range of the room temperature of a day (degC).
    pub room_c: [f64; 2],
    /// Range of the warmed box's rise over the room (degC).
    pub warm_rise_c: [f64; 2],
    /// Range of a board's self-heating over the box air (degC).
    pub board_rise_c: [f64; 2],
    /// Range of a day's relative humidity at the warmed box temperature (%RH).
    pub rh_pct: [f64; 2],
    /// How long the rig has been powered when the simulation starts (h).
    pub powered_h: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            difficulty: 0.5,
            emission: EmissionConfig::default(),
            transport: TransportConfig::default(),
            sensors: SensorConfig::default(),
            env: EnvConfig::default(),
            exact_field: false,
            merge_puffs: true,
        }
    }
}

impl Default for EmissionConfig {
    fn default() -> Self {
        Self {
            // Section 7, step 7 (match the real data's marginals before the difficulty): 12
            // ug/min left the baseline-corrected MOx p99 at 4.4 against the real data's 6; 15,
            // with the output gain at 3.6, gives 5.6, and an HCHO maximum of 25 ppb (real 31).
            scale_ug_min: 15.0,
            // Section 7, step 5's floor: below 0.5 the total magnitude would start to tell the
            // species (it stays at chance, 21 %); 0.6 spread the 1/r magnitude that tells a
            // board its distance wider than the species' medians needed.
            sigma_e: 0.5,
            kappa: None,
            // Calibrated (sim-physics.md section 7, species knobs): with the section 3.2 table,
            // phi 0.3-0.6 and a 0.25 sensitivity spread, a gradient-boosting reference on
            // channel/sum ratios reached 36 % on one array's windows, against a 60-80 % target;
            // these four values give 65 % with the table's confusion structure kept. The
            // measurement is in the README. kappa_plate is section 7's cross-plate knob: at 1000
            // (the range's tight end) plates of one species were near copies, and the oracle
            // told the species from the mixture of a plate it had not seen 96.5 % of the time
            // (ceiling 92 %); plates cultured apart differ more: 150 gives 89.5 %.
            kappa_plate: 150.0,
            contrast: 3.0,
            phi: [0.1, 0.2],
            burst_equiv_s: 60.0,
            burst_tau_s: [5.0, 20.0],
        }
    }
}

impl Default for TransportConfig {
    fn default() -> Self {
        Self {
            // A trial runs with the fan off in a sealed box, so its mixing comes from the same
            // arm moves and board heating every trial: the eddy diffusivity varies less from
            // trial to trial than section 2's 2-10e-3 (open setups). Same mean; the 5x spread
            // scaled the near-field level by up to 5x, hiding a board's distance in its level.
            d_eff_m2_s: [0.004, 0.008],
            bulk_m_s: None,
            fan_m3_h: 60.0,
            wall_per_h: 0.2,
            exhaust_m: None,
            open_exchange: 0.05,
        }
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            mox_k_scale: 8_000.0,
            // With 15 ug/min, the real data's MOx p99 of about 6 (5.6 measured). A gain scales
            // signal and noise alike: it moves the marginal, not what a model can tell.
            mox_output_gain: 3.6,
            mox_white_mv: None,
            sensitivity_spread: 0.1,
            drift_day: 0.03,
            column_offset_m: 0.03,
            shadow: None,
            fluctuation_i0: None,
            gate: true,
        }
    }
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            room_c: [26.0, 28.0],
            warm_rise_c: [2.5, 4.0],
            board_rise_c: [0.3, 1.2],
            rh_pct: [12.5, 17.0],
            powered_h: 2.0,
        }
    }
}

/// `easy * (hard / easy)^d`: the log-linear map of section 7.
fn knob(d: f64, easy: f64, hard: f64) -> f64 {
    easy * libm::pow(hard / easy, d)
}

impl SimConfig {
    /// The default config at another difficulty.
    pub fn with_difficulty(difficulty: f64) -> Self {
        Self {
            difficulty,
            ..Self::default()
        }
    }

    /// Parses and validates a TOML text: either a `[sim]` table or the table itself.
    pub fn from_toml(text: &str) -> Result<Self> {
        let value: toml::Table = toml::from_str(text).map_err(|e| SimError::Parse {
            file: "<sim config>".into(),
            message: e.to_string(),
        })?;
        let table = match value.get("sim") {
            Some(toml::Value::Table(t)) if value.len() == 1 => t.clone(),
            _ => value,
        };
        let config: SimConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| SimError::Parse {
                file: "<sim config>".into(),
                message: format!("sim: {}", e.message()),
            })?;
        config.validate()?;
        Ok(config)
    }

    /// Loads a config file.
    pub fn load(path: &Path) -> Result<Self> {
        crate::load_file(path, Self::from_toml)
    }

    /// Checks every value's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let e = &self.emission;
        let t = &self.transport;
        let s = &self.sensors;
        let v = &self.env;
        range("sim.difficulty", self.difficulty, 0.0, 1.0)?;
        range("sim.emission.scale_ug_min", e.scale_ug_min, 1e-6, 1e6)?;
        range("sim.emission.sigma_e", e.sigma_e, 0.0, 3.0)?;
        if let Some(k) = e.kappa {
            range("sim.emission.kappa", k, 1.0, 1e6)?;
        }
        range("sim.emission.kappa_plate", e.kappa_plate, 1.0, 1e6)?;
        range("sim.emission.contrast", e.contrast, 0.0, 10.0)?;
        pair("sim.emission.phi", e.phi, 0.0, 0.95)?;
        range("sim.emission.burst_equiv_s", e.burst_equiv_s, 0.0, 3600.0)?;
        pair("sim.emission.burst_tau_s", e.burst_tau_s, 0.1, 600.0)?;
        pair("sim.transport.d_eff_m2_s", t.d_eff_m2_s, 1e-5, 0.1)?;
        if let Some(u) = t.bulk_m_s {
            range("sim.transport.bulk_m_s", u, 0.0, 0.5)?;
        }
        range("sim.transport.fan_m3_h", t.fan_m3_h, 1.0, 2000.0)?;
        range("sim.transport.wall_per_h", t.wall_per_h, 0.0, 10.0)?;
        if let Some(p) = t.exhaust_m {
            for (i, x) in p.iter().enumerate() {
                range(&format!("sim.transport.exhaust_m[{i}]"), *x, -10.0, 10.0)?;
            }
        }
        range("sim.transport.open_exchange", t.open_exchange, 0.0, 1.0)?;
        range("sim.sensors.mox_k_scale", s.mox_k_scale, 1e-3, 1e6)?;
        range("sim.sensors.mox_output_gain", s.mox_output_gain, 1e-3, 1e3)?;
        if let Some(n) = s.mox_white_mv {
            range("sim.sensors.mox_white_mv", n, 0.0, 100.0)?;
        }
        range(
            "sim.sensors.sensitivity_spread",
            s.sensitivity_spread,
            0.0,
            2.0,
        )?;
        range("sim.sensors.drift_day", s.drift_day, 0.0, 1.0)?;
        range("sim.sensors.column_offset_m", s.column_offset_m, 0.0, 0.045)?;
        if let Some(a) = s.shadow {
            range("sim.sensors.shadow", a, 0.0, 1.0)?;
        }
        if let Some(i) = s.fluctuation_i0 {
            range("sim.sensors.fluctuation_i0", i, 0.0, 5.0)?;
        }
        pair("sim.env.room_c", v.room_c, -10.0, 50.0)?;
        pair("sim.env.warm_rise_c", v.warm_rise_c, 0.0, 20.0)?;
        pair("sim.env.board_rise_c", v.board_rise_c, 0.0, 10.0)?;
        pair("sim.env.rh_pct", v.rh_pct, 0.5, 95.0)?;
        range("sim.env.powered_h", v.powered_h, 0.0, 1e5)?;
        Ok(())
    }

    /// Trial Dirichlet concentration (1000 easy .. 60 hard).
    pub fn kappa(&self) -> f64 {
        self.emission
            .kappa
            .unwrap_or_else(|| knob(self.difficulty, 1000.0, 60.0))
    }

    /// Bulk meander std (m/s) (0.5 .. 4.5 cm/s; section 7 maps 1 .. 6). The fan is off while
    /// the dish is presented, so the sealed box's air moves only by convection off the boards
    /// and the dish: 1.5 cm/s at the paper's difficulty, not 2.4. A meander that large swung
    /// the plume past the boards and flattened the near-field gradient a board's distance is
    /// read from (the distance forest stayed within 15 % of the mean predictor).
    pub fn bulk_m_s(&self) -> f64 {
        self.transport
            .bulk_m_s
            .unwrap_or_else(|| knob(self.difficulty, 0.005, 0.045))
    }

    /// MOx white noise (V) (1 .. 6 mV).
    pub fn mox_white_v(&self) -> f64 {
        self.sensors
            .mox_white_mv
            .unwrap_or_else(|| knob(self.difficulty, 1.0, 6.0))
            * 1e-3
    }

    /// Board shadowing strength (0.8 .. 0.3).
    pub fn shadow(&self) -> f64 {
        self.sensors
            .shadow
            .unwrap_or_else(|| knob(self.difficulty, 0.8, 0.3))
    }

    /// Fluctuation intensity at the source (0.5 .. 2).
    pub fn fluctuation_i0(&self) -> f64 {
        self.sensors
            .fluctuation_i0
            .unwrap_or_else(|| knob(self.difficulty, 0.5, 2.0))
    }
}

fn range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(SimError::InvalidValue {
            field: field.into(),
            reason: format!("must be a number in [{lo}, {hi}], got {v}"),
        })
    }
}

fn pair(field: &str, v: [f64; 2], lo: f64, hi: f64) -> Result<()> {
    range(&format!("{field}[0]"), v[0], lo, hi)?;
    range(&format!("{field}[1]"), v[1], lo, hi)?;
    if v[0] > v[1] {
        return Err(SimError::InvalidValue {
            field: field.into(),
            reason: format!("low end {} is above high end {}", v[0], v[1]),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn difficulty_maps_log_linearly_and_pins_win() {
        let easy = SimConfig::with_difficulty(0.0);
        let hard = SimConfig::with_difficulty(1.0);
        assert!((easy.kappa() - 1000.0).abs() < 1e-9 && (hard.kappa() - 60.0).abs() < 1e-9);
        assert!((hard.mox_white_v() - 6e-3).abs() < 1e-12);
        assert!((SimConfig::default().kappa() - (1000.0f64 * 60.0).sqrt()).abs() < 1e-6);
        let mut pinned = hard;
        pinned.emission.kappa = Some(300.0);
        assert_eq!(pinned.kappa(), 300.0);
    }

    #[test]
    fn toml_overrides_and_errors_name_the_field() -> Result<()> {
        let c = SimConfig::from_toml("[sim]\ndifficulty = 0.2\n[sim.emission]\nkappa = 500\n")?;
        assert_eq!(c.difficulty, 0.2);
        assert_eq!(c.kappa(), 500.0);
        let bare = SimConfig::from_toml("difficulty = 0.7")?;
        assert_eq!(bare.difficulty, 0.7);
        let bad = SimConfig::from_toml("[emission]\nphi = [0.6, 0.3]\n");
        assert!(bad.is_err_and(|e| e.to_string().contains("sim.emission.phi")));
        let unknown = SimConfig::from_toml("[transport]\nfan_cfm = 3\n");
        assert!(unknown.is_err_and(|e| e.to_string().contains("fan_cfm")));
        Ok(())
    }
}
