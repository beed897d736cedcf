//! Box temperature and humidity (`sim-physics.md` section 2.6). About 25 W of sensor heaters
//! warm the sealed box over the room; the air follows the warm walls and boards within a minute
//! and is pulled toward the room while the fan runs. The water-vapour pressure is the lab's
//! (plus a little from the agar while the lid is open), so relative humidity comes from
//! temperature through the Magnus formula and the two channels are anti-correlated, as in a
//! sealed, heated box.

use crate::random::{Ou, Stream};

/// The walls and boards warm up with this time constant (s).
const WARM_TAU_S: f64 = 45.0 * 60.0;
/// Sealed-box air follows the walls with this time constant (s).
const AIR_TAU_S: f64 = 30.0;
/// Slow wander of the box temperature: std (degC) and time constant (s).
const WANDER_C: f64 = 0.15;
const WANDER_TAU_S: f64 = 600.0;
/// Agar evaporation with the lid open, as vapour pressure per second in the 0.9 m^3 box (hPa/s):
/// 0.5 g/h, 1 g/m^3 of vapour is about 1.40 hPa at 30 degC.
const AGAR_HPA_PER_S: f64 = 0.5 / 3600.0 / 0.9 * 1.40;
/// The sealed box sheds extra vapour to its walls with this time constant (s).
const VAPOUR_TAU_S: f64 = 1800.0;

/// Saturation vapour pressure over water (hPa), Magnus (Sonntag 1990 constants).
pub fn saturation_hpa(t_c: f64) -> f64 {
    6.112 * libm::exp(17.62 * t_c / (243.12 + t_c))
}

/// A day's draw of the room and the box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DayClimate {
    /// Room temperature (degC).
    pub room_c: f64,
    /// Warmed box's rise over the room (degC).
    pub warm_rise_c: f64,
    /// Lab vapour pressure (hPa).
    pub vapour_hpa: f64,
}

/// The box's temperature and humidity state.
#[derive(Debug, Clone)]
pub struct Climate {
    day: DayClimate,
    powered_s: f64,
    air_c: f64,
    vapour_hpa: f64,
    wander: Ou,
    dt_s: f64,
    rng: Stream,
}

impl Climate {
    /// The box on `day`, powered for `powered_s`, stepped every `dt_s`.
    pub fn new(day: DayClimate, powered_s: f64, dt_s: f64, mut rng: Stream) -> Self {
        let wander = Ou::new(WANDER_C, WANDER_TAU_S, dt_s, &mut rng);
        let mut c = Self {
            day,
            powered_s,
            air_c: 0.0,
            vapour_hpa: day.vapour_hpa,
            wander,
            dt_s,
            rng,
        };
        c.air_c = c.wall_c();
        c
    }

    /// Starts a new day's climate (the air keeps its state and relaxes to the new one).
    pub fn set_day(&mut self, day: DayClimate) {
        self.day = day;
    }

    fn wall_c(&self) -> f64 {
        self.day.room_c
            + self.day.warm_rise_c * (1.0 - libm::exp(-self.powered_s / WARM_TAU_S))
            + self.wander.x
    }

    /// One step; `fan_rate_per_s` is the air-change rate (0 when off).
    pub fn step(&mut self, fan_rate_per_s: f64, lid_open: bool) {
        let dt = self.dt_s;
        self.powered_s += dt;
        self.wander.step(&mut self.rng);
        let wall = self.wall_c();
        // dT/dt = (wall - T)/tau_air + fan (room - T), integrated exactly for held inputs.
        let rate = 1.0 / AIR_TAU_S + fan_rate_per_s;
        let target = (wall / AIR_TAU_S + fan_rate_per_s * self.day.room_c) / rate;
        self.air_c = target + (self.air_c - target) * libm::exp(-rate * dt);
        let v_rate = 1.0 / VAPOUR_TAU_S + fan_rate_per_s;
        let source = if lid_open { AGAR_HPA_PER_S } else { 0.0 };
        let v_target = self.day.vapour_hpa + source / v_rate;
        self.vapour_hpa = v_target + (self.vapour_hpa - v_target) * libm::exp(-v_rate * dt);
    }

    /// The operator opens the box: a fraction of the air is room air.
    pub fn open_box(&mut self, exchange: f64) {
        self.air_c += exchange * (self.day.room_c - self.air_c);
        self.vapour_hpa += exchange * (self.day.vapour_hpa - self.vapour_hpa);
    }

    /// Box air temperature (degC).
    pub fn air_c(&self) -> f64 {
        self.air_c
    }

    /// Relative humidity (%RH) of the box air at temperature `t_c`.
    pub fn rh_at(&self, t_c: f64) -> f64 {
        100.0 * self.vapour_hpa / saturation_hpa(t_c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magnus_reference_points() {
        // 6.112 hPa at 0 degC; 42.4 hPa at 30 degC (WMO tables: 42.43).
        assert!((saturation_hpa(0.0) - 6.112).abs() < 1e-12);
        assert!((saturation_hpa(30.0) - 42.4).abs() < 0.1);
    }

    #[test]
    fn the_fan_cools_the_box_and_raises_its_humidity() {
        let day = DayClimate {
            room_c: 27.0,
            warm_rise_c: 4.0,
            vapour_hpa: 6.0,
        };
        let mut c = Climate::new(day, 1e6, 0.05, Stream::new(1, &[0]));
        let (t0, rh0) = (c.air_c(), c.rh_at(c.air_c()));
        for _ in 0..(300.0 / 0.05) as usize {
            c.step(60.0 / 3600.0 / 0.9, false);
        }
        let (t1, rh1) = (c.air_c(), c.rh_at(c.air_c()));
        assert!(t1 < t0 - 1.0 && t1 > 27.0, "{t0} -> {t1}");
        assert!(rh1 > rh0, "{rh0} -> {rh1}");
    }
}
