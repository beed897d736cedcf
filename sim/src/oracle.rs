//! The species ceiling of `sim-physics.md` section 7, step 6: how well the true trial mixture
//! `w` alone tells the species apart, before any sensor sees it. A Monte Carlo as section 3.2
//! describes: cultures drawn exactly as the twin draws them ([`Species::draw`]), a quadratic
//! discriminant (QDA) fitted on the additive log-ratios of `w` from one set of plates and
//! scored on cultures from other plates, since a lab's test trials use plates the way its
//! training trials do but a model never knows a plate's own mixture. About 80-88 % is the
//! target; above 92 % the trial mixtures are too tight (lower `kappa`).

use crate::SimConfig;
use crate::random::Stream;
use crate::species::{K, SPECIES, Species};
use scensory_arm::nalgebra::{SMatrix, SVector};

/// Additive log-ratio coordinates of a mixture (the last class as reference).
type Alr = SVector<f64, { K - 1 }>;

/// Key of the oracle's streams, apart from every stream a world draws.
const ORACLE: u64 = 0x6f72_6163_6c65;
/// Plates per species in each half (a campaign's five species have two each; section 7 asks
/// for at least eight in a calibration set).
const PLATES: usize = 8;

/// A class fraction below this counts as this in a log-ratio: a Dirichlet draw with a small
/// concentration (a minor class of a loose plate) can underflow to exactly 0, whose log would
/// leave a class without a covariance; a billionth of the emission is none either way.
const FRACTION_FLOOR: f64 = 1e-9;

fn alr(w: &[f64; K]) -> Alr {
    let at = |k: usize| w[k].max(FRACTION_FLOOR);
    Alr::from_fn(|k, _| libm::log(at(k) / at(K - 1)))
}

/// `trials` cultures of `sp`, spread over [`PLATES`] plates of the half `half`.
fn cultures(sp: &Species, config: &SimConfig, trials: usize, seed: u64, half: u64) -> Vec<Alr> {
    let species = crate::random::hash_name(sp.id);
    (0..trials)
        .map(|t| {
            let p = (t % PLATES) as u64;
            let mut plate = Stream::new(seed, &[ORACLE, half, species, p]);
            let mut trial = Stream::new(seed, &[ORACLE, half, species, p, t as u64]);
            alr(&sp.draw(config, &mut plate, &mut trial).weights)
        })
        .collect()
}

/// A class's Gaussian: mean, inverse covariance, log-determinant.
struct Gaussian {
    mean: Alr,
    inverse: SMatrix<f64, { K - 1 }, { K - 1 }>,
    log_det: f64,
}

impl Gaussian {
    fn fit(x: &[Alr]) -> Option<Self> {
        let n = x.len() as f64;
        let mean = x.iter().sum::<Alr>() / n;
        let mut cov = x
            .iter()
            .map(|v| (v - mean) * (v - mean).transpose())
            .sum::<SMatrix<f64, { K - 1 }, { K - 1 }>>()
            / (n - 1.0).max(1.0);
        // A whisker of ridge keeps a degenerate class invertible.
        cov += SMatrix::identity() * 1e-9;
        let chol = cov.cholesky()?;
        let log_det = 2.0
            * chol
                .l()
                .diagonal()
                .iter()
                .map(|d| libm::log(*d))
                .sum::<f64>();
        Some(Self {
            mean,
            inverse: chol.inverse(),
            log_det,
        })
    }

    fn log_likelihood(&self, x: &Alr) -> f64 {
        let d = x - self.mean;
        -0.5 * ((d.transpose() * self.inverse * d)[(0, 0)] + self.log_det)
    }
}

/// The QDA oracle's accuracy (0..1) on `trials` test cultures per species after fitting on as
/// many from other plates; `None` if a class could not be fitted (fewer than two cultures).
pub fn oracle_accuracy(config: &SimConfig, trials: usize, seed: u64) -> Option<f64> {
    let classes: Vec<Gaussian> = SPECIES
        .iter()
        .map(|sp| Gaussian::fit(&cultures(sp, config, trials, seed, 0)))
        .collect::<Option<_>>()?;
    let (mut right, mut total) = (0usize, 0usize);
    for (label, sp) in SPECIES.iter().enumerate() {
        for x in cultures(sp, config, trials, seed, 1) {
            let best = classes
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.log_likelihood(&x).total_cmp(&b.1.log_likelihood(&x)))
                .map(|(i, _)| i);
            right += usize::from(best == Some(label));
            total += 1;
        }
    }
    (total > 0).then(|| right as f64 / total as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tighter_mixtures_are_easier_to_tell_apart() {
        let at = |kappa: f64| {
            let mut c = SimConfig::default();
            c.emission.kappa = Some(kappa);
            oracle_accuracy(&c, 300, 5).unwrap_or(0.0)
        };
        let (loose, tight) = (at(60.0), at(1000.0));
        assert!(loose < tight, "kappa 60: {loose}, kappa 1000: {tight}");
        let default = oracle_accuracy(&SimConfig::default(), 300, 5).unwrap_or(0.0);
        eprintln!("oracle: kappa 60 {loose:.3}, 1000 {tight:.3}, default {default:.3}");
        assert!((0.5..=0.99).contains(&default), "{default}");
    }

    #[test]
    fn the_oracle_is_seeded() {
        let c = SimConfig::default();
        assert_eq!(oracle_accuracy(&c, 50, 1), oracle_accuracy(&c, 50, 1));
    }
}
