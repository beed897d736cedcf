//! The paper's world-frame evidence map (methods, "Closed-loop fungal source localization"):
//! each accepted prediction from robot pose `s_t = (x_t, y_t, psi_t)` spreads an annular field
//! over the grid,
//!
//! ```text
//! L_t(g) = exp(-(r_t(g) - d_t)^2 / (2 sigma_r^2)) * sum_k pi_tk exp(-wrap_angle(phi_t(g) - alpha_k)^2 / (2 sigma_phi^2))
//! ```
//!
//! with `r_t`, `phi_t` the cell's range and robot-relative bearing, `d_t` the predicted distance
//! and `pi_t` the whole four-bin direction distribution; it is accepted when the target
//! species' probability `q >= tau_s` and `max pi >= tau_d`, and then
//! `H_t = lambda H_{t-1} + w_t L_t / sum(L_t)` with `w_t = q * max pi`. The candidate is the
//! grid maximum, its peak concentration `C_t(rho)` the share of the map within `rho` of it. The
//! map is an additive confidence, not a posterior (as the paper says). Defaults are the
//! paper's: sigma_r 0.10 m, sigma_phi 25 deg, bins at 135/45/-135/-45 deg, tau_s 0.485, tau_d
//! 0.425, lambda 0.985, a 12 x 12 m grid at 0.05 m.

use crate::range::{fraction, positive};
use crate::{PerceptionError, Result};
use scensory_labeling::wrap_angle;
use serde::Deserialize;

/// The evidence map's parameters (a `[evidence]` table; every key optional).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvidenceConfig {
    /// Range spread of one observation (m).
    pub sigma_r_m: f64,
    /// Bearing spread (deg).
    pub sigma_phi_deg: f64,
    /// Direction bin centres in the sensor's frame, bins 0..=3 (deg; 0 forward, counterclockwise
    /// positive): the paper's 135, 45, -135, -45, as DESIGN section 3 numbers the bins.
    pub bin_centres_deg: [f64; 4],
    /// Least target-species probability of an accepted prediction.
    pub tau_species: f64,
    /// Least largest direction-bin probability of an accepted prediction.
    pub tau_direction: f64,
    /// Decay applied to the map at each accepted update.
    pub decay: f64,
    /// Side of the square grid (m).
    pub size_m: f64,
    /// Cell size (m).
    pub resolution_m: f64,
    /// World position of the grid's lower-left corner (m); none: the grid is centred on the
    /// world origin (a caller that knows its map centres it there, as `localize` does).
    pub origin_m: Option<[f64; 2]>,
    /// Least total MOx excess (V, the six MOx channels smoothed and baseline-subtracted) of an
    /// accepted prediction: a detection gate, ours, not the paper's (0, the default, is off).
    /// The models never saw clean air (a dataset's windows all have a culture within 0.65 m),
    /// so their calls far from any source carry no evidence; the gate keeps those out.
    pub min_gas_excess_v: f64,
}

impl Default for EvidenceConfig {
    fn default() -> Self {
        Self {
            sigma_r_m: 0.10,
            sigma_phi_deg: 25.0,
            bin_centres_deg: [135.0, 45.0, -135.0, -45.0],
            tau_species: 0.485,
            tau_direction: 0.425,
            decay: 0.985,
            size_m: 12.0,
            resolution_m: 0.05,
            origin_m: None,
            min_gas_excess_v: 0.0,
        }
    }
}

/// Most cells a map may have (a 12 m map at 0.05 m is 57,600).
const MAX_CELLS: usize = 4_000_000;

impl EvidenceConfig {
    /// Checks every value, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| PerceptionError::Config {
            field: format!("evidence.{field}"),
            reason,
        };
        positive("evidence.sigma_r_m", self.sigma_r_m)?;
        positive("evidence.sigma_phi_deg", self.sigma_phi_deg)?;
        positive("evidence.size_m", self.size_m)?;
        positive("evidence.resolution_m", self.resolution_m)?;
        fraction("evidence.tau_species", self.tau_species)?;
        fraction("evidence.tau_direction", self.tau_direction)?;
        fraction("evidence.decay", self.decay)?;
        if self
            .bin_centres_deg
            .iter()
            .chain(self.origin_m.iter().flatten())
            .any(|v| !v.is_finite())
        {
            return Err(bad("bin_centres_deg / origin_m", "must be finite".into()));
        }
        let side = (self.size_m / self.resolution_m).round();
        if side * side > MAX_CELLS as f64 {
            return Err(bad(
                "resolution_m",
                format!(
                    "{side} x {side} cells is more than {MAX_CELLS}: coarsen it or shrink size_m"
                ),
            ));
        }
        Ok(())
    }
}

/// A planar pose in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading of the sensor's forward axis (rad, counterclockwise from world x).
    pub heading: f64,
}

/// One prediction as the map takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The target species' probability.
    pub species_probability: f64,
    /// The direction distribution over bins 0..=3.
    pub direction: [f64; 4],
    /// The predicted distance (m).
    pub distance_m: f64,
    /// The window's newest total MOx excess (V), for the detection gate.
    pub gas_excess_v: f64,
}

/// The accumulated evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct EvidenceMap {
    config: EvidenceConfig,
    side: usize,
    cells: Vec<f64>,
    updates: usize,
    /// Per cell, whether a source can be there; `None`: anywhere.
    support: Option<Vec<bool>>,
}

impl EvidenceMap {
    /// An empty map (checked settings).
    pub fn new(config: EvidenceConfig) -> Result<Self> {
        config.validate()?;
        let side = ((config.size_m / config.resolution_m).round() as usize).max(1);
        Ok(Self {
            cells: vec![0.0; side * side],
            side,
            config,
            updates: 0,
            support: None,
        })
    }

    /// Keeps the evidence to the cells whose centre `can_hold` a source: an observation's field
    /// is zero elsewhere (and so is what the map held there), so the peak never sits inside a
    /// wall or outside the room.
    pub fn restrict(&mut self, can_hold: impl Fn([f64; 2]) -> bool) {
        let side = self.side;
        let support: Vec<bool> = (0..self.cells.len())
            .map(|i| can_hold(self.centre(i % side, i / side)))
            .collect();
        for (h, &ok) in self.cells.iter_mut().zip(&support) {
            if !ok {
                *h = 0.0;
            }
        }
        self.support = Some(support);
    }

    /// The settings.
    pub fn config(&self) -> &EvidenceConfig {
        &self.config
    }

    /// Cells per side.
    pub fn side(&self) -> usize {
        self.side
    }

    /// The map, row after row from the lower-left corner (row = y index).
    pub fn cells(&self) -> &[f64] {
        &self.cells
    }

    /// Accepted updates so far.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// World position of the grid's lower-left corner (m).
    pub fn origin(&self) -> [f64; 2] {
        let half = self.config.size_m / 2.0;
        self.config.origin_m.unwrap_or([-half, -half])
    }

    /// World centre of cell `(ix, iy)`.
    pub fn centre(&self, ix: usize, iy: usize) -> [f64; 2] {
        let r = self.config.resolution_m;
        let o = self.origin();
        [o[0] + (ix as f64 + 0.5) * r, o[1] + (iy as f64 + 0.5) * r]
    }

    /// The weight `w_t` of an observation the thresholds accept, `None` if they reject it.
    pub fn weight(&self, o: &Observation) -> Option<f64> {
        let best = o.direction.iter().copied().fold(0.0, f64::max);
        let ok = o.species_probability >= self.config.tau_species
            && best >= self.config.tau_direction
            && o.distance_m.is_finite()
            && o.gas_excess_v >= self.config.min_gas_excess_v;
        ok.then_some(o.species_probability * best)
    }

    /// `L_t` of an observation from `pose` over every cell (zero outside the support, if
    /// [`Self::restrict`] set one).
    pub fn field(&self, pose: Pose2, o: &Observation) -> Vec<f64> {
        let c = &self.config;
        let (two_r2, two_p2) = (
            2.0 * c.sigma_r_m * c.sigma_r_m,
            2.0 * c.sigma_phi_deg.to_radians().powi(2),
        );
        let alphas = c.bin_centres_deg.map(f64::to_radians);
        let mut out = Vec::with_capacity(self.cells.len());
        for iy in 0..self.side {
            for ix in 0..self.side {
                let [x, y] = self.centre(ix, iy);
                let (dx, dy) = (x - pose.x, y - pose.y);
                let r = dx.hypot(dy);
                let phi = wrap_angle(dy.atan2(dx) - pose.heading);
                let radial = (-(r - o.distance_m).powi(2) / two_r2).exp();
                let angular: f64 = o
                    .direction
                    .iter()
                    .zip(alphas)
                    .map(|(p, a)| p * (-wrap_angle(phi - a).powi(2) / two_p2).exp())
                    .sum();
                out.push(radial * angular);
            }
        }
        if let Some(support) = &self.support {
            for (v, &ok) in out.iter_mut().zip(support) {
                if !ok {
                    *v = 0.0;
                }
            }
        }
        out
    }

    /// Applies an observation from `pose`: the decayed map plus its normalised field, if the
    /// thresholds accept it (and its field reaches the grid). Says whether it was accepted.
    pub fn update(&mut self, pose: Pose2, o: &Observation) -> bool {
        let Some(w) = self.weight(o) else {
            return false;
        };
        let l = self.field(pose, o);
        let total: f64 = l.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return false;
        }
        for (h, v) in self.cells.iter_mut().zip(l) {
            *h = self.config.decay * *h + w * v / total;
        }
        self.updates += 1;
        true
    }

    /// The candidate: the grid maximum's cell centre and value (`None` while the map is empty).
    pub fn peak(&self) -> Option<([f64; 2], f64)> {
        let (i, &v) = self
            .cells
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))?;
        (v > 0.0).then(|| (self.centre(i % self.side, i / self.side), v))
    }

    /// Clears the evidence within `radius` (m) of `p` (a suppressed candidate's spot).
    pub fn clear_near(&mut self, p: [f64; 2], radius: f64) {
        for i in 0..self.cells.len() {
            let [x, y] = self.centre(i % self.side, i / self.side);
            if (x - p[0]).hypot(y - p[1]) <= radius {
                self.cells[i] = 0.0;
            }
        }
    }

    /// The map as a `nav_msgs/OccupancyGrid` in frame `map` (each cell 0 to 100: its share of
    /// the maximum), for Foxglove's map panel.
    pub fn to_msg(
        &self,
        stamp: scensory_labeling::Timestamp,
    ) -> scensory_dataset::recording::msg::OccupancyGrid {
        use scensory_dataset::recording::{msg, ros_time};
        let max = self.cells.iter().copied().fold(0.0, f64::max);
        msg::OccupancyGrid {
            header: msg::Header {
                stamp: ros_time(stamp),
                frame_id: "map".into(),
            },
            map_load_time: ros_time(stamp),
            resolution: self.config.resolution_m as f32,
            width: self.side as u32,
            height: self.side as u32,
            position: msg::Xyz {
                x: self.origin()[0],
                y: self.origin()[1],
                z: 0.0,
            },
            orientation: msg::Quaternion::default(),
            data: self
                .cells
                .iter()
                .map(|v| {
                    if max > 0.0 {
                        (100.0 * v / max).round() as i8
                    } else {
                        0
                    }
                })
                .collect(),
        }
    }

    /// `C_t(rho)`: the share of the map's total within `rho` (m) of the peak.
    pub fn concentration(&self, rho: f64) -> f64 {
        let Some((p, _)) = self.peak() else {
            return 0.0;
        };
        let total: f64 = self.cells.iter().sum();
        let mut near = 0.0;
        for (i, v) in self.cells.iter().enumerate() {
            let [x, y] = self.centre(i % self.side, i / self.side);
            if (x - p[0]).hypot(y - p[1]) <= rho + 1e-12 {
                near += v;
            }
        }
        if total > 0.0 { near / total } else { 0.0 }
    }
}

/// Local confirmation at the standoff (supplement): of `M` valid near-source predictions, `m`
/// hits; confirmed when `M >= min_valid` and `m / M >= min_share` (the paper: 4 and 0.60).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Confirmation {
    /// Least valid predictions.
    pub min_valid: usize,
    /// Least share of hits.
    pub min_share: f64,
    /// Valid predictions so far (`M`).
    pub valid: usize,
    /// Hits among them (`m`).
    pub hits: usize,
}

impl Default for Confirmation {
    fn default() -> Self {
        Self {
            min_valid: 4,
            min_share: 0.60,
            valid: 0,
            hits: 0,
        }
    }
}

impl Confirmation {
    /// Counts one valid prediction, a hit or not.
    pub fn record(&mut self, hit: bool) {
        self.valid += 1;
        self.hits += usize::from(hit);
    }

    /// Whether the rule holds.
    pub fn confirmed(&self) -> bool {
        self.valid >= self.min_valid
            && self.valid > 0
            && self.hits as f64 >= self.min_share * self.valid as f64 - 1e-12
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A 3 x 3 map of 1 m cells centred on the origin, with wide spreads so the values are
    /// easy to compute by hand: sigma_r 1 m, sigma_phi 45 deg, no thresholds, decay 0.5.
    fn small() -> EvidenceMap {
        EvidenceMap::new(EvidenceConfig {
            sigma_r_m: 1.0,
            sigma_phi_deg: 45.0,
            tau_species: 0.0,
            tau_direction: 0.0,
            decay: 0.5,
            size_m: 3.0,
            resolution_m: 1.0,
            origin_m: Some([-1.5, -1.5]),
            ..EvidenceConfig::default()
        })
        .unwrap()
    }

    const FORWARD: Pose2 = Pose2 {
        x: 0.0,
        y: 0.0,
        heading: 0.0,
    };

    fn front_left(d: f64) -> Observation {
        Observation {
            species_probability: 1.0,
            direction: [0.0, 1.0, 0.0, 0.0],
            distance_m: d,
            gas_excess_v: 1.0,
        }
    }

    fn at(l: &[f64], ix: usize, iy: usize) -> f64 {
        l[iy * 3 + ix]
    }

    #[test]
    fn the_field_by_hand() {
        let m = small();
        let l = m.field(FORWARD, &front_left(1.0));
        // Cell (1, 0) in world (1, 0): r = 1, phi = 0, 45 deg off the front-left centre:
        // exp(0) * exp(-(pi/4)^2 / (2 (pi/4)^2)) = e^-0.5.
        assert!((at(&l, 2, 1) - (-0.5f64).exp()).abs() < 1e-12);
        // (0, 1): r = 1, phi = 90 deg, again 45 deg off: e^-0.5.
        assert!((at(&l, 1, 2) - (-0.5f64).exp()).abs() < 1e-12);
        // (1, 1): r = sqrt 2, on the bin centre: exp(-(sqrt2 - 1)^2 / 2).
        let want = (-(2f64.sqrt() - 1.0).powi(2) / 2.0).exp();
        assert!((at(&l, 2, 2) - want).abs() < 1e-12);
        // (-1, -1): r = sqrt 2, phi = -135 deg, 180 deg off (wrapped, not 360 - 180).
        let want = (-(2f64.sqrt() - 1.0).powi(2) / 2.0).exp() * (-8.0f64).exp();
        assert!((at(&l, 0, 0) - want).abs() < 1e-12);
        // Turning the robot by +90 deg turns the field with it: (1, 1) is now 45 deg off.
        let turned = Pose2 {
            heading: PI / 2.0,
            ..FORWARD
        };
        let l = m.field(turned, &front_left(1.0));
        // (-1, 1): bearing 135 deg, relative 45 deg: on the centre.
        assert!((at(&l, 0, 2) - (-(2f64.sqrt() - 1.0).powi(2) / 2.0).exp()).abs() < 1e-12);
    }

    #[test]
    fn every_bin_contributes_by_its_probability() {
        let m = small();
        let mixed = Observation {
            direction: [0.25, 0.25, 0.25, 0.25],
            ..front_left(1.0)
        };
        let l = m.field(FORWARD, &mixed);
        // Each diagonal cell sits on one bin centre: the four are alike.
        let d = [at(&l, 0, 0), at(&l, 2, 0), at(&l, 0, 2), at(&l, 2, 2)];
        assert!(d.iter().all(|v| (v - d[0]).abs() < 1e-12), "{d:?}");
    }

    #[test]
    fn updates_decay_normalise_and_weigh() {
        let mut m = small();
        let o = Observation {
            species_probability: 0.8,
            direction: [0.1, 0.6, 0.2, 0.1],
            distance_m: 1.0,
            gas_excess_v: 1.0,
        };
        assert!(m.update(FORWARD, &o));
        // One update adds its weight q * max pi = 0.48 in all.
        let sum: f64 = m.cells().iter().sum();
        assert!((sum - 0.48).abs() < 1e-12);
        let l = m.field(FORWARD, &o);
        let total: f64 = l.iter().sum();
        assert!((at(m.cells(), 2, 2) - 0.48 * at(&l, 2, 2) / total).abs() < 1e-12);
        // The second: 0.5 of the old, plus 0.48 again.
        assert!(m.update(FORWARD, &o));
        let sum: f64 = m.cells().iter().sum();
        assert!((sum - (0.5 * 0.48 + 0.48)).abs() < 1e-12);
        assert_eq!(m.updates(), 2);
        // The peak is the front-left diagonal cell.
        let (p, _) = m.peak().unwrap();
        assert_eq!(p, [1.0, 1.0]);
    }

    #[test]
    fn the_thresholds_gate_with_the_papers_values() {
        let m = EvidenceMap::new(EvidenceConfig::default()).unwrap();
        let o = |q: f64, best: f64| Observation {
            species_probability: q,
            direction: [
                best,
                (1.0 - best) / 3.0,
                (1.0 - best) / 3.0,
                (1.0 - best) / 3.0,
            ],
            distance_m: 0.5,
            gas_excess_v: 0.0,
        };
        assert_eq!(m.weight(&o(0.485, 0.425)), Some(0.485 * 0.425));
        assert_eq!(m.weight(&o(0.484, 0.9)), None);
        assert_eq!(m.weight(&o(0.9, 0.424)), None);
        let mut m = m;
        assert!(
            !m.update(FORWARD, &o(0.2, 0.9)),
            "rejected: the map stays empty"
        );
        assert!(m.peak().is_none() && m.updates() == 0);
        // The paper's grid: 240 x 240 cells of 5 cm.
        assert_eq!(m.side(), 240);
        // The detection gate (ours, off by default) rejects what smells of nothing.
        let gated = EvidenceMap::new(EvidenceConfig {
            min_gas_excess_v: 0.3,
            ..EvidenceConfig::default()
        })
        .unwrap();
        let mut weak = o(0.9, 0.9);
        weak.gas_excess_v = 0.29;
        assert_eq!(gated.weight(&weak), None);
        weak.gas_excess_v = 0.3;
        assert!(gated.weight(&weak).is_some());
    }

    #[test]
    fn a_restricted_map_keeps_its_evidence_where_a_source_can_be() {
        let mut m = small();
        // The front-left observation's best cell is (2, 2) (world (1, 1)); forbid x > 0.5.
        m.update(FORWARD, &front_left(1.0));
        assert!(at(m.cells(), 2, 2) > 0.0);
        m.restrict(|p| p[0] < 0.5);
        assert_eq!(at(m.cells(), 2, 2), 0.0);
        let l = m.field(FORWARD, &front_left(1.0));
        assert!((0..3).all(|iy| at(&l, 2, iy) == 0.0));
        // (0, 1) keeps its value: r = 1, 45 deg off the bin centre.
        assert!((at(&l, 1, 2) - (-0.5f64).exp()).abs() < 1e-12);
        // What survived the restriction decays; the new field still adds its whole weight, 1.
        let kept: f64 = m.cells().iter().sum();
        assert!(kept > 0.0 && kept < 1.0);
        m.update(FORWARD, &front_left(1.0));
        let (peak, _) = m.peak().unwrap();
        assert!(peak[0] < 0.5, "{peak:?}");
        assert!((m.cells().iter().sum::<f64>() - (0.5 * kept + 1.0)).abs() < 1e-12);
    }

    #[test]
    fn peak_concentration_by_hand() {
        let mut m = small();
        // Put 3 in the centre, 1 in each of its four neighbours, 0.5 in one corner.
        m.cells = vec![0.5, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 0.0];
        assert_eq!(m.peak(), Some(([0.0, 0.0], 3.0)));
        let total = 7.5;
        assert!((m.concentration(0.5) - 3.0 / total).abs() < 1e-12);
        assert!((m.concentration(1.0) - 7.0 / total).abs() < 1e-12);
        assert!((m.concentration(1.5) - 7.5 / total).abs() < 1e-12);
    }

    #[test]
    fn confirmation_needs_four_valid_and_sixty_percent_hits() {
        let run = |hits: &[bool]| {
            let mut c = Confirmation::default();
            for &h in hits {
                c.record(h);
            }
            c.confirmed()
        };
        assert!(!run(&[true, true, true]), "M = 3 < 4");
        assert!(run(&[true, true, true, false]), "3 of 4");
        assert!(run(&[true, true, true, false, false]), "3 of 5 = 0.60");
        assert!(!run(&[true, true, false, false, false]), "2 of 5");
        assert!(!run(&[]));
    }

    #[test]
    fn bad_settings_are_refused_naming_them() {
        let e = EvidenceMap::new(EvidenceConfig {
            resolution_m: 0.001,
            ..EvidenceConfig::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("evidence.resolution_m"), "{e}");
        let e = EvidenceMap::new(EvidenceConfig {
            decay: 1.5,
            ..EvidenceConfig::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("evidence.decay"), "{e}");
    }
}
