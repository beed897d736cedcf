//! Seed streams and the few distributions the simulator draws from, written out so the bits do
//! not depend on a distribution crate's version: Box-Muller normals, Marsaglia-Tsang gammas,
//! Dirichlet as normalised gammas, and the exact Ornstein-Uhlenbeck update. Every
//! transcendental goes through `libm`; the generator is ChaCha8 seeded from SplitMix64.

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// SplitMix64's output function: a strong 64-bit mixer.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from `master` and a key path (stream id, unit id, trial index...).
pub fn derive(master: u64, key: &[u64]) -> u64 {
    key.iter().fold(splitmix64(master), |acc, k| {
        splitmix64(acc ^ splitmix64(*k))
    })
}

/// Stable 64-bit hash of a name (FNV-1a), for keys such as a plate id.
pub fn hash_name(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// One independent random stream.
#[derive(Debug, Clone)]
pub struct Stream {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl Stream {
    /// The stream keyed by `key` under `master`.
    pub fn new(master: u64, key: &[u64]) -> Self {
        let mut seed = [0u8; 32];
        let mut s = derive(master, key);
        for chunk in seed.chunks_exact_mut(8) {
            s = splitmix64(s);
            chunk.copy_from_slice(&s.to_le_bytes());
        }
        Self {
            rng: ChaCha8Rng::from_seed(seed),
            spare: None,
        }
    }

    /// Uniform in [0, 1), 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Log-uniform in [lo, hi) (both positive).
    pub fn log_between(&mut self, lo: f64, hi: f64) -> f64 {
        libm::exp(self.between(libm::log(lo), libm::log(hi)))
    }

    /// Standard normal (Box-Muller; the second value of each pair is kept for the next call).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // 1 - u is in (0, 1], so the log is finite.
        let r = libm::sqrt(-2.0 * libm::log(1.0 - self.uniform()));
        let th = std::f64::consts::TAU * self.uniform();
        self.spare = Some(r * libm::sin(th));
        r * libm::cos(th)
    }

    /// `exp(sigma * N(0, 1))`: a lognormal factor with median 1.
    pub fn lognormal(&mut self, sigma: f64) -> f64 {
        libm::exp(sigma * self.normal())
    }

    /// Gamma(shape, 1) by Marsaglia and Tsang (2000); shapes below 1 use the `U^(1/a)` boost.
    pub fn gamma(&mut self, shape: f64) -> f64 {
        if shape < 1.0 {
            let u = 1.0 - self.uniform();
            return self.gamma(shape + 1.0) * libm::pow(u, 1.0 / shape);
        }
        let d = shape - 1.0 / 3.0;
        let c = 1.0 / libm::sqrt(9.0 * d);
        loop {
            let x = self.normal();
            let v = 1.0 + c * x;
            if v <= 0.0 {
                continue;
            }
            let v = v * v * v;
            let u = 1.0 - self.uniform();
            if libm::log(u) < 0.5 * x * x + d - d * v + d * libm::log(v) {
                return d * v;
            }
        }
    }

    /// Dirichlet(`concentration * mean`); `mean` sums to 1. Zero entries stay zero.
    pub fn dirichlet<const N: usize>(&mut self, mean: &[f64; N], concentration: f64) -> [f64; N] {
        let mut out = [0.0; N];
        for (o, m) in out.iter_mut().zip(mean) {
            if *m > 0.0 {
                *o = self.gamma(concentration * m);
            }
        }
        let total: f64 = out.iter().sum();
        if total > 0.0 {
            for o in &mut out {
                *o /= total;
            }
        }
        out
    }
}

/// A stationary Ornstein-Uhlenbeck process updated exactly, so its statistics do not depend on
/// the step: `x <- a x + s sqrt(1 - a^2) xi`, `a = exp(-dt / tau)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ou {
    a: f64,
    kick: f64,
    /// The current value.
    pub x: f64,
}

impl Ou {
    /// A process with stationary std `s` and time constant `tau_s`, stepped every `dt_s`, started
    /// from a draw of its stationary distribution.
    pub fn new(s: f64, tau_s: f64, dt_s: f64, rng: &mut Stream) -> Self {
        let a = libm::exp(-dt_s / tau_s);
        Self {
            a,
            kick: s * libm::sqrt(1.0 - a * a),
            x: s * rng.normal(),
        }
    }

    /// One step.
    pub fn step(&mut self, rng: &mut Stream) -> f64 {
        self.x = self.a * self.x + self.kick * rng.normal();
        self.x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // First outputs of the reference SplitMix64 generator seeded with 0 (Vigna's splitmix64.c
        // advances the state by the golden gamma, then mixes).
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(0x9E37_79B9_7F4A_7C15), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn streams_are_keyed() {
        let mut a = Stream::new(7, &[1, 2]);
        let mut b = Stream::new(7, &[1, 2]);
        let mut c = Stream::new(7, &[2, 1]);
        let (x, y, z) = (a.uniform(), b.uniform(), c.uniform());
        assert_eq!(x.to_bits(), y.to_bits());
        assert_ne!(x.to_bits(), z.to_bits());
    }

    #[test]
    fn moments_of_the_distributions() {
        let mut r = Stream::new(42, &[0]);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            s1 += z;
            s2 += z * z;
        }
        let mean = s1 / n as f64;
        assert!(mean.abs() < 0.01, "normal mean {mean}");
        assert!((s2 / n as f64 - 1.0).abs() < 0.01, "normal variance");
        for shape in [0.4, 1.0, 3.5, 40.0] {
            let m: f64 = (0..50_000).map(|_| r.gamma(shape)).sum::<f64>() / 50_000.0;
            assert!((m / shape - 1.0).abs() < 0.03, "gamma({shape}) mean {m}");
        }
        let mean = [0.5, 0.3, 0.2, 0.0];
        let mut acc = [0.0; 4];
        for _ in 0..20_000 {
            let d = r.dirichlet(&mean, 50.0);
            assert!((d.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert_eq!(d[3], 0.0);
            for (a, x) in acc.iter_mut().zip(d) {
                *a += x / 20_000.0;
            }
        }
        for (a, m) in acc.iter().zip(mean) {
            assert!((a - m).abs() < 0.005, "dirichlet mean {a} vs {m}");
        }
    }

    #[test]
    fn ou_is_stationary_with_its_time_constant() {
        let mut r = Stream::new(3, &[0]);
        let (s, tau, dt) = (2.0, 5.0, 0.05);
        let mut p = Ou::new(s, tau, dt, &mut r);
        let n = 400_000;
        let lag = (tau / dt) as usize;
        let mut xs = Vec::with_capacity(n);
        for _ in 0..n {
            xs.push(p.step(&mut r));
        }
        let var = xs.iter().map(|x| x * x).sum::<f64>() / n as f64;
        assert!((var.sqrt() / s - 1.0).abs() < 0.05, "std {}", var.sqrt());
        let cov = xs.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (n - lag) as f64;
        // Autocorrelation at lag tau is 1/e.
        assert!(
            (cov / var - (-1.0f64).exp()).abs() < 0.05,
            "acf {}",
            cov / var
        );
    }
}
