//! One array board's sensors (`sim-physics.md` sections 2.4-2.5 and 4): the near-field
//! fluctuations and shadow filtering as this board sees them, six MOx sensors
//! (Langmuir-saturating power law, asymmetric first-order response with a slow tail, T/RH
//! dependence, drift, divider + 10-bit ADC, noise), the electrochemical HCHO cell (linear with
//! cross-sensitivities, slow first order) and the SHT31.
//!
//! Every unit's latents (baseline resistance, gains, time constants, offsets) are drawn once from
//! its own seed stream, so a unit is the same unit in every trial of a campaign.

use crate::random::{Ou, Stream};
use crate::species::{ALD, K, MOLAR_MASS};
use crate::transport::{BoardField, GAS_SENSORS};

/// Number of MOx sensors on a board.
pub const MOX: usize = 6;
/// Supply and load resistor of the MOx dividers.
const SUPPLY_V: f64 = 5.0;
const LOAD_OHM: f64 = 10_000.0;

/// A MOx type's datasheet-derived constants.
struct MoxKind {
    /// Power-law exponent.
    beta: f64,
    /// Scale (1/ppm, before the calibration scale).
    k_per_ppm: f64,
    /// Rise and decay time constants (s).
    tau_rise_s: f64,
    tau_decay_s: f64,
    /// Clean-air resistance over the load resistor: log-uniform range.
    r_air_ratio: [f64; 2],
    /// Relative class sensitivity.
    s: [f64; K],
}

/// `mq3, mq7, mq135, mq136, mq138, tgs2602`: exponents from the datasheet slopes, scales from
/// their datasheet points, class sensitivities read off the target-gas lists.
const KINDS: [MoxKind; MOX] = [
    MoxKind {
        beta: 0.5,
        k_per_ppm: 0.15,
        tau_rise_s: 8.0,
        tau_decay_s: 30.0,
        r_air_ratio: [2.0, 8.0],
        s: [1.0, 0.25, 0.05, 0.4, 0.15, 0.10],
    },
    MoxKind {
        beta: 0.63,
        k_per_ppm: 0.1,
        tau_rise_s: 10.0,
        tau_decay_s: 40.0,
        r_air_ratio: [2.0, 8.0],
        s: [0.10, 0.04, 0.05, 0.12, 0.03, 0.03],
    },
    MoxKind {
        beta: 0.31,
        k_per_ppm: 0.6,
        tau_rise_s: 10.0,
        tau_decay_s: 40.0,
        r_air_ratio: [2.0, 8.0],
        s: [0.6, 0.4, 0.5, 0.4, 0.6, 0.2],
    },
    MoxKind {
        beta: 0.28,
        k_per_ppm: 0.2,
        tau_rise_s: 12.0,
        tau_decay_s: 45.0,
        r_air_ratio: [2.0, 8.0],
        s: [0.15, 0.05, 1.0, 0.1, 0.05, 0.05],
    },
    MoxKind {
        beta: 0.35,
        k_per_ppm: 0.2,
        tau_rise_s: 10.0,
        tau_decay_s: 35.0,
        r_air_ratio: [2.0, 8.0],
        s: [0.7, 0.8, 0.1, 0.8, 1.0, 0.3],
    },
    MoxKind {
        beta: 0.55,
        // A quarter of the datasheet's 0.6/ppm for ethanol: with its strong sulfur and aromatic
        // sensitivity the full value drives the divider to the rail on every near pass.
        k_per_ppm: 0.15,
        tau_rise_s: 4.0,
        tau_decay_s: 15.0,
        r_air_ratio: [1.0, 6.0],
        s: [0.5, 0.3, 3.0, 0.4, 0.8, 0.3],
    },
];

/// Slow tail: fraction and time constant range (s).
const SLOW_FRACTION: f64 = 0.25;
const SLOW_TAU_S: [f64; 2] = [120.0, 300.0];
/// Temperature and humidity coefficients of ln(Rs) (per degC, per %RH).
const A_T: f64 = -0.015;
const A_H: f64 = -0.005;
/// Drift: per-hour rate std, random walk per sqrt(h), warm-up excess and its time constant (h).
const DRIFT_RATE_PER_H: f64 = 0.0075;
const DRIFT_WALK_PER_SQRT_H: f64 = 0.002;
const WARMUP: f64 = 0.3;
const WARMUP_TAU_H: f64 = 12.0;
/// MOx 1/f-like noise (V, s), board supply ripple (V), rare spikes (probability, V).
const FLICKER_V: f64 = 0.003;
const FLICKER_TAU_S: f64 = 10.0;
const RIPPLE_V: f64 = 0.0015;
const SPIKE_P: f64 = 1e-4;
const SPIKE_V: f64 = 0.05;
/// HCHO cross-sensitivities per class (Dart datasheet; aldehydes estimated).
const HCHO_CROSS: [f64; K] = [0.45, 0.03, 0.12, 0.45, 0.07, 0.02];
const HCHO_NATIVE_PER_ALD: f64 = 0.02;
const HCHO_TAU_S: f64 = 15.0;
const HCHO_NOISE_PPB: f64 = 4.0;
const HCHO_RH_PPB_PER_PCT_S: f64 = 2.0;
/// Fluctuations: far-field intensity, decay length (m), time constant (s), board correlation.
const I_INF: f64 = 0.3;
const I_R_M: f64 = 0.3;
const FLUCT_TAU_S: f64 = 1.0;
const FLUCT_RHO: f64 = 0.7;
/// Intermittency gate block length (s); wake filter on the shadowed part (s).
const GATE_BLOCK_S: f64 = 0.5;
const WAKE_FILTER_TAU_S: f64 = 1.0;
/// SHT31: time constants (s), per-unit offsets and white noise (degC, %RH).
const SHT_T_TAU_S: f64 = 15.0;
const SHT_RH_TAU_S: f64 = 8.0;
const SHT_T_OFFSET: f64 = 0.1;
const SHT_RH_OFFSET: f64 = 0.5;
const SHT_T_NOISE: f64 = 0.015;
const SHT_RH_NOISE: f64 = 0.07;

/// Molar volume at 25 degC (L/mol): ppm = mg/m^3 x 24.45 / M.
const MOLAR_VOLUME_L: f64 = 24.45;

/// Converts class concentrations (kg/m^3) to ppm.
pub fn to_ppm(c: &[f64; K]) -> [f64; K] {
    std::array::from_fn(|k| c[k] * 1e6 * MOLAR_VOLUME_L / MOLAR_MASS[k])
}

/// Settings a board takes from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSettings {
    /// Calibration scale on the MOx sensitivities.
    pub k_scale: f64,
    /// Reported value per divider volt.
    pub output_gain: f64,
    /// MOx white noise (V).
    pub white_v: f64,
    /// Per-array sensitivity spread (lognormal sigma).
    pub sensitivity_spread: f64,
    /// Fluctuation intensity at the source.
    pub i0: f64,
    /// Intermittency gate on.
    pub gate: bool,
    /// Step (s) of the sensor dynamics; the field is held over [`Board::tick`]'s substeps.
    pub dt_s: f64,
}

#[derive(Debug, Clone)]
struct MoxUnit {
    r_air: f64,
    k_eff: [f64; K],
    beta: f64,
    a_rise: f64,
    a_decay: f64,
    a_slow: f64,
    y_fast: f64,
    y_slow: f64,
    drift_rate_per_h: f64,
    walk: f64,
    day_offset: f64,
    flicker: Ou,
}

/// One array board.
#[derive(Debug, Clone)]
pub struct Board {
    settings: BoardSettings,
    mox: Vec<MoxUnit>,
    hcho_ppb: f64,
    hcho_offset_ppb: f64,
    hcho_a: f64,
    rh_rate: f64,
    last_rh: Option<f64>,
    sht_t: f64,
    sht_rh: f64,
    sht_offsets: [f64; 2],
    z_board: Ou,
    z_sensor: Vec<Ou>,
    gate_open: bool,
    gate_left_s: f64,
    wake: [[f64; K]; GAS_SENSORS],
    exposure_ppm: [[f64; K]; GAS_SENSORS],
    noise: Stream,
    fluct: Stream,
    drift: Stream,
    /// Board self-heating over the box air (degC).
    pub rise_c: f64,
}

impl Board {
    /// A board whose units are drawn from `units` and whose noise comes from the other streams.
    pub fn new(
        settings: BoardSettings,
        mut units: Stream,
        mut noise: Stream,
        mut fluct: Stream,
        drift: Stream,
        rise_c: f64,
    ) -> Self {
        let dt = settings.dt_s;
        let tick = 2.0 * dt;
        let mox = KINDS
            .iter()
            .map(|m| {
                let gain = units.lognormal(0.2);
                let spread = settings.sensitivity_spread;
                let k_eff = std::array::from_fn(|k| {
                    m.k_per_ppm * settings.k_scale * m.s[k] * gain * units.lognormal(spread)
                });
                let tau = |t: f64, u: &mut Stream| t * u.lognormal(0.15);
                let tau_rise = tau(m.tau_rise_s, &mut units);
                let tau_decay = tau(m.tau_decay_s, &mut units);
                let tau_slow = units.between(SLOW_TAU_S[0], SLOW_TAU_S[1]);
                MoxUnit {
                    r_air: LOAD_OHM * units.log_between(m.r_air_ratio[0], m.r_air_ratio[1]),
                    k_eff,
                    beta: m.beta,
                    a_rise: 1.0 - libm::exp(-dt / tau_rise),
                    a_decay: 1.0 - libm::exp(-dt / tau_decay),
                    a_slow: 1.0 - libm::exp(-dt / tau_slow),
                    y_fast: f64::NAN,
                    y_slow: f64::NAN,
                    drift_rate_per_h: DRIFT_RATE_PER_H * units.normal(),
                    walk: 0.0,
                    day_offset: 0.0,
                    flicker: Ou::new(FLICKER_V, FLICKER_TAU_S, tick, &mut noise),
                }
            })
            .collect();
        let z_board = Ou::new(1.0, FLUCT_TAU_S, tick, &mut fluct);
        let z_sensor = (0..GAS_SENSORS)
            .map(|_| Ou::new(1.0, FLUCT_TAU_S, tick, &mut fluct))
            .collect();
        Self {
            settings,
            mox,
            hcho_ppb: 0.0,
            hcho_offset_ppb: units.between(5.0, 25.0),
            hcho_a: 1.0 - libm::exp(-dt / HCHO_TAU_S),
            rh_rate: 0.0,
            last_rh: None,
            sht_t: f64::NAN,
            sht_rh: f64::NAN,
            sht_offsets: [
                SHT_T_OFFSET * units.normal(),
                SHT_RH_OFFSET * units.normal(),
            ],
            z_board,
            z_sensor,
            gate_open: true,
            gate_left_s: 0.0,
            wake: [[0.0; K]; GAS_SENSORS],
            exposure_ppm: [[0.0; K]; GAS_SENSORS],
            noise,
            fluct,
            drift,
            rise_c,
        }
    }

    /// What each gas sensor saw at the last tick (ppm per class, fluctuations included).
    pub fn exposure_ppm(&self) -> &[[f64; K]; GAS_SENSORS] {
        &self.exposure_ppm
    }

    /// Starts a day: each MOx's baseline shifts by a fresh day offset.
    pub fn set_day_drift(&mut self, sigma: f64, rng: &mut Stream) {
        for m in &mut self.mox {
            m.day_offset = sigma * rng.normal();
        }
    }

    /// One output tick (two dynamics steps with the field held): the board's nine channels.
    /// `field` is the puff field, `background` the well-mixed part (kg/m^3), `t_c`/`rh` the
    /// board's own temperature and humidity, `powered_h` how long the rig has been on.
    pub fn tick(
        &mut self,
        field: &BoardField,
        background: &[f64; K],
        t_c: f64,
        rh: f64,
        powered_h: f64,
    ) -> [f64; 9] {
        let tick_s = 2.0 * self.settings.dt_s;
        let conc = self.observed(field, background, tick_s);
        self.exposure_ppm = conc.map(|c| to_ppm(&c));
        // Temperature/humidity factor and drift, in ln(Rs / R_air).
        let env = A_T * (t_c - 20.0) + A_H * (rh - 65.0);
        let warm = WARMUP * libm::exp(-powered_h / WARMUP_TAU_H);
        let walk_step = DRIFT_WALK_PER_SQRT_H * libm::sqrt(tick_s / 3600.0);
        let ripple = RIPPLE_V * self.noise.normal();
        let mut out = [0.0; 9];
        for (i, m) in self.mox.iter_mut().enumerate() {
            let ppm = self.exposure_ppm[i];
            let load: f64 = m.k_eff.iter().zip(&ppm).map(|(k, c)| k * c).sum();
            m.walk += walk_step * self.drift.normal();
            let drift = m.day_offset + m.drift_rate_per_h * powered_h + m.walk + warm;
            let y_ss = -m.beta * libm::log1p(load) + env + drift;
            if m.y_fast.is_nan() {
                m.y_fast = y_ss;
                m.y_slow = y_ss;
            }
            for _ in 0..2 {
                // Resistance falls (y drops) on exposure: that is the rise of the signal.
                let a = if y_ss < m.y_fast { m.a_rise } else { m.a_decay };
                m.y_fast += (y_ss - m.y_fast) * a;
                m.y_slow += (y_ss - m.y_slow) * m.a_slow;
            }
            let y = (1.0 - SLOW_FRACTION) * m.y_fast + SLOW_FRACTION * m.y_slow;
            let rs = m.r_air * libm::exp(y);
            let mut v = SUPPLY_V * LOAD_OHM / (rs + LOAD_OHM);
            v += self.settings.white_v * self.noise.normal()
                + m.flicker.step(&mut self.noise)
                + ripple;
            if self.noise.uniform() < SPIKE_P {
                v += if self.noise.uniform() < 0.5 {
                    SPIKE_V
                } else {
                    -SPIKE_V
                };
            }
            let code = libm::round(v / SUPPLY_V * 1023.0).clamp(0.0, 1023.0);
            out[i] = self.settings.output_gain * code * SUPPLY_V / 1023.0;
        }
        // HCHO: native formaldehyde from aldehyde oxidation plus cross-talk, in ppb.
        let ppm = self.exposure_ppm[MOX];
        let input_ppb = 1000.0
            * (HCHO_NATIVE_PER_ALD * ppm[ALD]
                + HCHO_CROSS.iter().zip(&ppm).map(|(x, c)| x * c).sum::<f64>());
        for _ in 0..2 {
            self.hcho_ppb += (input_ppb - self.hcho_ppb) * self.hcho_a;
        }
        let d_rh = self.last_rh.map_or(0.0, |last| (rh - last) / tick_s);
        self.last_rh = Some(rh);
        self.rh_rate += (d_rh - self.rh_rate) * (1.0 - libm::exp(-tick_s / 5.0));
        let hcho = self.hcho_ppb
            + self.hcho_offset_ppb
            + HCHO_RH_PPB_PER_PCT_S * self.rh_rate
            + HCHO_NOISE_PPB * self.noise.normal();
        out[6] = libm::round(hcho).max(0.0);
        // SHT31.
        if self.sht_t.is_nan() {
            self.sht_t = t_c;
            self.sht_rh = rh;
        }
        self.sht_t += (t_c - self.sht_t) * (1.0 - libm::exp(-tick_s / SHT_T_TAU_S));
        self.sht_rh += (rh - self.sht_rh) * (1.0 - libm::exp(-tick_s / SHT_RH_TAU_S));
        let t = self.sht_t + self.sht_offsets[0] + SHT_T_NOISE * self.noise.normal();
        let h = self.sht_rh + self.sht_offsets[1] + SHT_RH_NOISE * self.noise.normal();
        out[7] = libm::round(h.clamp(0.0, 100.0) * 100.0) / 100.0;
        out[8] = libm::round(t * 100.0) / 100.0;
        out
    }

    /// The concentrations each gas sensor sees: puff part with fluctuations, shadow filtering
    /// and the intermittency gate, plus the background.
    #[allow(clippy::needless_range_loop)] // j and k index four parallel arrays
    fn observed(
        &mut self,
        field: &BoardField,
        background: &[f64; K],
        tick_s: f64,
    ) -> [[f64; K]; GAS_SENSORS] {
        let r = field.distance_m.unwrap_or(1.0);
        let i_c = I_INF + (self.settings.i0 - I_INF) * libm::exp(-r / I_R_M);
        let s2 = libm::log1p(i_c * i_c);
        let s = libm::sqrt(s2);
        let s2_sh = libm::log1p(0.25 * i_c * i_c);
        let s_sh = libm::sqrt(s2_sh);
        let zb = self.z_board.step(&mut self.fluct);
        self.gate_left_s -= tick_s;
        if self.gate_left_s <= 0.0 {
            self.gate_left_s += GATE_BLOCK_S;
            let gamma = (1.2 - r / 0.8).clamp(0.3, 1.0);
            self.gate_open = !self.settings.gate || self.fluct.uniform() < gamma;
        }
        let gate = if self.gate_open { 1.0 } else { 0.0 };
        let a_wake = 1.0 - libm::exp(-tick_s / WAKE_FILTER_TAU_S);
        let mut out = [[0.0; K]; GAS_SENSORS];
        for j in 0..GAS_SENSORS {
            let zs = self.z_sensor[j].step(&mut self.fluct);
            let z = libm::sqrt(FLUCT_RHO) * zb + libm::sqrt(1.0 - FLUCT_RHO) * zs;
            let f_front = libm::exp(s * z - 0.5 * s2);
            let f_shadow = libm::exp(s_sh * z - 0.5 * s2_sh);
            for k in 0..K {
                self.wake[j][k] += (field.shadow[j][k] - self.wake[j][k]) * a_wake;
                let puffs = field.front[j][k] * f_front + self.wake[j][k] * f_shadow;
                out[j][k] = gate * puffs + background[k];
            }
        }
        out
    }
}
