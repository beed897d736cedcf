//! The five species' emission profiles (`sim-physics.md` section 3.2): mean secondary-metabolite
//! mixtures over six compound classes and relative total emission. The numbers are engineering
//! estimates informed by the literature; they place the two Penicillia and Xylaria close
//! together and Trichoderma and B. adusta apart, which is the confusion the paper reports.

use crate::config::SimConfig;
use crate::random::Stream;
use crate::{Result, SimError};

/// Compound classes, in the order of every 6-vector in the simulator.
pub const CLASSES: [&str; 6] = ["ALC", "KET", "SUL", "ALD", "ARO", "TER"];

/// Number of compound classes.
pub const K: usize = 6;

/// Index of alcohols.
pub const ALC: usize = 0;
/// Index of ketones/lactones.
pub const KET: usize = 1;
/// Index of sulfur volatiles.
pub const SUL: usize = 2;
/// Index of aliphatic aldehydes.
pub const ALD: usize = 3;
/// Index of aromatics.
pub const ARO: usize = 4;
/// Index of terpenes.
pub const TER: usize = 5;

/// Molar mass (g/mol) of a representative compound per class, to turn kg/m^3 into ppm:
/// ethanol/isopentanol, 3-octanone/6PP, DMDS, acetaldehyde/hexanal, benzaldehyde/anisyl,
/// sesquiterpenes/geosmin.
pub const MOLAR_MASS: [f64; K] = [60.0, 130.0, 94.0, 60.0, 115.0, 190.0];

/// The primary-metabolism part every culture shares (ethanol and acetaldehyde).
pub const PRIMARY: [f64; K] = [0.7, 0.0, 0.0, 0.3, 0.0, 0.0];

/// A species the simulator can emit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Species {
    /// Id as in DESIGN section 3.
    pub id: &'static str,
    /// Display name.
    pub name: &'static str,
    /// Mean secondary mixture (sums to 1), in [`CLASSES`] order.
    pub mixture: [f64; K],
    /// Median total emission relative to the Penicillia.
    pub relative_emission: f64,
}

/// The paper's five isolates.
pub const SPECIES: [Species; 5] = [
    Species {
        id: "x510",
        name: "Xylaria cubensis 510",
        mixture: [0.37, 0.16, 0.05, 0.09, 0.14, 0.19],
        relative_emission: 0.8,
    },
    Species {
        id: "p_toxicarium",
        name: "Penicillium toxicarium",
        mixture: [0.42, 0.15, 0.04, 0.09, 0.08, 0.22],
        relative_emission: 1.0,
    },
    Species {
        id: "p513",
        name: "Penicillium sp. 513",
        mixture: [0.40, 0.16, 0.05, 0.08, 0.10, 0.21],
        relative_emission: 1.0,
    },
    Species {
        id: "t508",
        name: "Trichoderma sp. 508",
        mixture: [0.28, 0.36, 0.03, 0.06, 0.07, 0.20],
        relative_emission: 1.6,
    },
    Species {
        id: "b_adusta",
        name: "Bjerkandera adusta",
        mixture: [0.24, 0.08, 0.07, 0.14, 0.37, 0.10],
        relative_emission: 0.7,
    },
];

impl Species {
    /// The species with this id.
    pub fn by_id(id: &str) -> Result<&'static Species> {
        SPECIES
            .iter()
            .find(|s| s.id == id)
            .ok_or_else(|| SimError::UnknownSpecies {
                id: id.to_string(),
                known: SPECIES.map(|s| s.id).join(", "),
            })
    }

    /// The mean mixture with its differences from the other species scaled by `contrast`, in
    /// log-ratio (Aitchison) geometry: `log v' = log g + contrast * (log v - log g)`, `g` the
    /// classes' geometric means over the five species, renormalised. 1 is the table itself.
    /// Every Aitchison distance between two species scales by `contrast`, so which
    /// species are close, hence the confusion structure, stays; every fraction stays positive.
    pub fn contrasted(&self, contrast: f64) -> [f64; K] {
        let log_g: [f64; K] = std::array::from_fn(|k| {
            SPECIES.iter().map(|s| libm::log(s.mixture[k])).sum::<f64>() / SPECIES.len() as f64
        });
        let v: [f64; K] = std::array::from_fn(|k| {
            libm::exp(log_g[k] + contrast * (libm::log(self.mixture[k]) - log_g[k]))
        });
        let total: f64 = v.iter().sum();
        v.map(|x| x / total)
    }
}

/// The species whose mixtures lie closest together (the two Penicillia and Xylaria, L1 0.08 to
/// 0.16 apart): section 7 expects a model's species errors to fall among them.
pub const CONFUSABLE: [&str; 3] = ["p_toxicarium", "p513", "x510"];

/// One culture's emission as a trial draws it (`sim-physics.md` section 3.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixture {
    /// The final class weights `w` (they sum to 1).
    pub weights: [f64; K],
    /// The plate's age factor (0.6-1.4): older plates emit more.
    pub age: f64,
    /// The trial's lognormal emission factor.
    pub g: f64,
}

impl Species {
    /// Draws a culture: the plate's mixture around the species' (contrasted) mean from `plate`,
    /// then the trial's emission factor, mixture around the plate's and shared primary fraction
    /// `phi` from `trial`; older plates shift up to 10 % of their weight from primary alcohols
    /// and aldehydes to terpenes and ketones.
    pub fn draw(&self, config: &SimConfig, plate: &mut Stream, trial: &mut Stream) -> Mixture {
        let e = &config.emission;
        let v_plate = plate.dirichlet(&self.contrasted(e.contrast), e.kappa_plate);
        let age = plate.between(0.6, 1.4);
        let g = trial.lognormal(e.sigma_e);
        let v_trial = trial.dirichlet(&v_plate, config.kappa());
        let phi = trial.between(e.phi[0], e.phi[1]);
        let mut w: [f64; K] = std::array::from_fn(|k| phi * PRIMARY[k] + (1.0 - phi) * v_trial[k]);
        let shift = (0.25 * (age - 1.0)).clamp(0.0, 0.1);
        let moved = shift * (w[ALC] + w[ALD]);
        w[ALC] *= 1.0 - shift;
        w[ALD] *= 1.0 - shift;
        w[TER] += 0.5 * moved;
        w[KET] += 0.5 * moved;
        Mixture { weights: w, age, g }
    }
}

/// L1 distance between two mixtures.
pub fn l1(a: &[f64; K], b: &[f64; K]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixtures_are_distributions_with_the_documented_distances() {
        for s in &SPECIES {
            assert!(
                (s.mixture.iter().sum::<f64>() - 1.0).abs() < 1e-9,
                "{}",
                s.id
            );
        }
        let m = |id| Species::by_id(id).map(|s| s.mixture);
        let (pt, p5, x, b) = (
            m("p_toxicarium").unwrap_or_default(),
            m("p513").unwrap_or_default(),
            m("x510").unwrap_or_default(),
            m("b_adusta").unwrap_or_default(),
        );
        assert!((l1(&pt, &p5) - 0.08).abs() < 1e-9);
        assert!((l1(&p5, &x) - 0.10).abs() < 1e-9);
        assert!((l1(&pt, &x) - 0.16).abs() < 1e-9);
        assert!(l1(&pt, &p5) < l1(&pt, &b) && l1(&pt, &p5) < l1(&p5, &b));
    }

    #[test]
    fn contrast_scales_log_ratio_differences_and_one_is_the_table() {
        for s in &SPECIES {
            let same = s.contrasted(1.0);
            assert!(
                same.iter()
                    .zip(&s.mixture)
                    .all(|(a, b)| (a - b).abs() < 1e-12)
            );
        }
        let (p5, pt) = (&SPECIES[2], &SPECIES[1]);
        let lr = |v: &[f64; K]| libm::log(v[ALC] / v[ARO]);
        let (a1, b1) = (p5.contrasted(1.0), pt.contrasted(1.0));
        let (a2, b2) = (p5.contrasted(2.0), pt.contrasted(2.0));
        // Any log-ratio between two species doubles at contrast 2.
        assert!(((lr(&a2) - lr(&b2)) - 2.0 * (lr(&a1) - lr(&b1))).abs() < 1e-9);
        assert!(l1(&a2, &b2) > l1(&a1, &b1));
        let flat = p5.contrasted(0.0);
        assert!((flat.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(l1(&flat, &pt.contrasted(0.0)) < 1e-12);
    }

    #[test]
    fn unknown_species_lists_the_known_ones() {
        let e = Species::by_id("p_notatum").map(|s| s.id);
        let msg = e.err().map(|e| e.to_string()).unwrap_or_default();
        assert!(
            msg.contains("p_notatum") && msg.contains("b_adusta"),
            "{msg}"
        );
    }
}
