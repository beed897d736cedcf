//! Air transport in the box (`sim-physics.md` section 2): Gaussian puffs released from the dish
//! carry the near field; retired puffs join a well-mixed background; everything decays with the
//! fan's air-change rate and a slow, reversible loss to the walls. Transport is compound-
//! independent (eddy diffusion dwarfs molecular diffusion), so each puff carries a 6-vector of
//! class masses and mixture ratios are preserved in the air.
//!
//! The field is evaluated only where the sensors are, at the 10 Hz output rate. The fast path
//! skips puff/sensor pairs more than 4 sigma apart, adds the floor and ceiling images only for
//! puffs within 3 sigma of the surface and evaluates them once per board (images are far from
//! the board, so their gradient across it is small); `exact` evaluates everything. Old puffs
//! that have drifted together are merged (mass, centroid and spread conserved). Tests measure
//! each shortcut's effect on the sensor output.
//!
//! Each puff's meander comes from its own counter-keyed normals, so merging one pair of puffs
//! leaves every other puff's path unchanged.

use crate::random::{Ou, Stream, derive, splitmix64};
use crate::species::{ARO, K, KET, TER};

/// Puffs are released every 0.1 s.
pub const PUFF_DT_S: f64 = 0.1;
/// Initial puff spread (m): half the dish radius.
const SIGMA0_M: f64 = 0.025;
/// A puff is retired into the background past this spread (m) ...
const RETIRE_SIGMA_M: f64 = 0.30;
/// ... or this age (s).
const RETIRE_AGE_S: f64 = 60.0;
/// Per-puff meander: std (m/s) and time constant (s); updated every `PUFF_DT_S`.
const MEANDER_M_S: f64 = 0.02;
const MEANDER_TAU_S: f64 = 1.5;
/// Puffs older than this (s) may merge when closer than `MERGE_SEPARATION` of their spread.
const MERGE_AGE_S: f64 = 3.0;
const MERGE_SEPARATION: f64 = 0.5;
/// Bulk meander time constant (s).
const BULK_TAU_S: f64 = 10.0;
/// Fraction of the dish's velocity a puff inherits, and how fast that wake decays (s).
const WAKE_FRACTION: f64 = 0.3;
const WAKE_TAU_S: f64 = 2.0;
/// Convective updraft near a (heated) board: speed (m/s) within this distance (m).
const UPDRAFT_M_S: f64 = 0.01;
const UPDRAFT_RANGE_M: f64 = 0.1;
/// Wrap-around path added for a source behind a board (m): half the board.
const WRAP_M: f64 = 0.06;
/// Desorption rate as a fraction of the wall-loss rate.
const DESORB_FRACTION: f64 = 0.1;

/// One board's geometry as the air sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardGeometry {
    /// Board centre in `bed` (m).
    pub centre: [f64; 3],
    /// Unit normal (the way it faces).
    pub normal: [f64; 3],
    /// Gas sensor positions in `bed` (m).
    pub sensors: [[f64; 3]; GAS_SENSORS],
}

/// Gas sensors per board (six MOx and the HCHO cell).
pub const GAS_SENSORS: usize = 7;

/// What one board's sensors see from the puffs at one instant (kg/m^3 per class).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoardField {
    /// Puffs in front of the board.
    pub front: [[f64; K]; GAS_SENSORS],
    /// Puffs behind it, already attenuated.
    pub shadow: [[f64; K]; GAS_SENSORS],
    /// Concentration-weighted distance (m) from the contributing puffs to the board centre;
    /// `None` when nothing contributes.
    pub distance_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Puff {
    id: u64,
    pos: [f64; 3],
    meander: [f64; 3],
    wake: [f64; 3],
    age_s: f64,
    /// Spread added by merging (m^2 per axis).
    extra_var: f64,
    mass: [f64; K],
}

/// The box's air: puffs, background, wall store, bulk flow.
#[derive(Debug, Clone)]
pub struct Air {
    size_m: [f64; 3],
    volume_m3: f64,
    puffs: Vec<Puff>,
    background: [f64; K],
    wall: [f64; K],
    bulk: [Ou; 3],
    meander_a: f64,
    meander_kick: f64,
    wake_decay: f64,
    d_eff_m2_s: f64,
    fan_on: bool,
    fan_rate_per_s: f64,
    fan_speed_m_s: f64,
    exhaust: [f64; 3],
    wall_rate_per_s: [f64; K],
    dt_s: f64,
    flow: Stream,
    meander_seed: u64,
    next_id: u64,
    steps: u64,
    merge: bool,
    retire_sigma_m: f64,
    retire_age_s: f64,
    wind_m_s: [f64; 3],
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Air {
    /// Still, clean air in a box of `size_m`, stepped every `dt_s`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        size_m: [f64; 3],
        dt_s: f64,
        bulk_m_s: f64,
        fan_m3_h: f64,
        wall_per_h: f64,
        exhaust: [f64; 3],
        mut flow: Stream,
        meander_seed: u64,
        merge: bool,
    ) -> Self {
        let volume_m3 = size_m[0] * size_m[1] * size_m[2];
        let bulk = [0, 1, 2].map(|_| Ou::new(bulk_m_s, BULK_TAU_S, dt_s, &mut flow));
        let meander_a = libm::exp(-PUFF_DT_S / MEANDER_TAU_S);
        let mut wall_rate_per_s = [wall_per_h / 3600.0; K];
        for k in [TER, KET, ARO] {
            wall_rate_per_s[k] *= 3.0;
        }
        let q = fan_m3_h / 3600.0;
        Self {
            size_m,
            volume_m3,
            puffs: Vec::new(),
            background: [0.0; K],
            wall: [0.0; K],
            bulk,
            meander_a,
            meander_kick: MEANDER_M_S * libm::sqrt(1.0 - meander_a * meander_a),
            wake_decay: libm::exp(-dt_s / WAKE_TAU_S),
            d_eff_m2_s: 0.005,
            fan_on: false,
            fan_rate_per_s: q / volume_m3,
            // Mean speed through the box's cross-section normal to its length.
            fan_speed_m_s: q / (size_m[1] * size_m[2]),
            exhaust,
            wall_rate_per_s,
            dt_s,
            flow,
            meander_seed,
            next_id: 0,
            steps: 0,
            merge,
            retire_sigma_m: RETIRE_SIGMA_M,
            retire_age_s: RETIRE_AGE_S,
            wind_m_s: [0.0; 3],
        }
    }

    /// Box volume (m^3).
    pub fn volume_m3(&self) -> f64 {
        self.volume_m3
    }

    /// The fan's air-change rate when on (1/s).
    pub fn fan_rate_per_s(&self) -> f64 {
        self.fan_rate_per_s
    }

    /// Switches the fan.
    pub fn set_fan(&mut self, on: bool) {
        self.fan_on = on;
    }

    /// Whether the fan runs.
    pub fn fan_on(&self) -> bool {
        self.fan_on
    }

    /// Sets the turbulent diffusivity (drawn per trial).
    pub fn set_diffusivity(&mut self, d_m2_s: f64) {
        self.d_eff_m2_s = d_m2_s;
    }

    /// Well-mixed background (kg/m^3 per class).
    pub fn background(&self) -> &[f64; K] {
        &self.background
    }

    /// Mass on the walls (kg per class).
    pub fn wall_store(&self) -> &[f64; K] {
        &self.wall
    }

    /// The same air at another scale: puffs are retired into the background past `sigma_m` of
    /// spread or `age_s` (the box's 0.30 m and 60 s keep its near field; a room's plume carries
    /// metres before it is mixed), and a steady ambient `wind_m_s` is added to the bulk flow.
    pub fn at_room_scale(mut self, sigma_m: f64, age_s: f64, wind_m_s: [f64; 3]) -> Self {
        self.retire_sigma_m = sigma_m;
        self.retire_age_s = age_s;
        self.wind_m_s = wind_m_s;
        self
    }

    /// Total airborne mass (kg): puffs plus background.
    pub fn airborne_kg(&self) -> f64 {
        let puffs: f64 = self.puffs.iter().flat_map(|p| p.mass).sum();
        puffs + self.background.iter().sum::<f64>() * self.volume_m3
    }

    /// Live puffs.
    pub fn puff_count(&self) -> usize {
        self.puffs.len()
    }

    /// Adds mass straight to the background (kg/m^3 per class), e.g. for tests.
    pub fn add_background(&mut self, c: &[f64; K]) {
        for (b, x) in self.background.iter_mut().zip(c) {
            *b += x;
        }
    }

    /// The operator opens the box: a fraction of the air is swapped for clean room air and the
    /// bulk flow is stirred.
    pub fn open_box(&mut self, exchange: f64) {
        let keep = 1.0 - exchange;
        for b in &mut self.background {
            *b *= keep;
        }
        for p in &mut self.puffs {
            for m in &mut p.mass {
                *m *= keep;
            }
        }
        for ou in &mut self.bulk {
            ou.x += 0.03 * self.flow.normal();
        }
    }

    /// Releases a puff of class masses `mass` (kg) at `pos`, moving with the dish's `velocity`.
    pub fn release(&mut self, pos: [f64; 3], velocity: [f64; 3], mass: [f64; K]) {
        let id = self.next_id;
        self.next_id += 1;
        let meander = self.normals(id, 0).map(|z| MEANDER_M_S * z);
        self.puffs.push(Puff {
            id,
            pos,
            meander,
            wake: velocity.map(|v| WAKE_FRACTION * v),
            age_s: 0.0,
            extra_var: 0.0,
            mass,
        });
    }

    /// Three standard normals keyed by a puff and a counter (Box-Muller on SplitMix64 bits).
    fn normals(&self, id: u64, n: u64) -> [f64; 3] {
        let mut h = derive(self.meander_seed, &[id, n]);
        let mut uniform = || {
            h = splitmix64(h);
            // In (0, 1]: the log below stays finite.
            ((h >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
        };
        let (u1, u2, u3, u4) = (uniform(), uniform(), uniform(), uniform());
        let r1 = libm::sqrt(-2.0 * libm::log(u1));
        let r2 = libm::sqrt(-2.0 * libm::log(u3));
        let th1 = std::f64::consts::TAU * u2;
        [
            r1 * libm::cos(th1),
            r1 * libm::sin(th1),
            r2 * libm::cos(std::f64::consts::TAU * u4),
        ]
    }

    fn sigma2(&self, p: &Puff) -> f64 {
        SIGMA0_M * SIGMA0_M + 2.0 * self.d_eff_m2_s * p.age_s + p.extra_var
    }

    #[allow(clippy::needless_range_loop)] // a indexes the three axes of four vectors
    /// Advances the air by one step; `boards` give the updraft near each board.
    pub fn step(&mut self, boards: &[BoardGeometry]) {
        let dt = self.dt_s;
        self.steps += 1;
        let meander_tick = self.steps.is_multiple_of(2);
        let bulk = [
            self.bulk[0].step(&mut self.flow),
            self.bulk[1].step(&mut self.flow),
            self.bulk[2].step(&mut self.flow),
        ];
        let fan = if self.fan_on {
            self.fan_rate_per_s
        } else {
            0.0
        };
        let decay: [f64; K] =
            std::array::from_fn(|k| libm::exp(-(fan + self.wall_rate_per_s[k]) * dt));
        let retire_sigma2 = self.retire_sigma_m * self.retire_sigma_m;
        let retire_age_s = self.retire_age_s;
        let mut retired = [0.0; K];
        let size = self.size_m;
        let steps = self.steps;
        for i in 0..self.puffs.len() {
            let kicks = if meander_tick {
                self.normals(self.puffs[i].id, steps)
            } else {
                [0.0; 3]
            };
            let p = &mut self.puffs[i];
            let mut v: [f64; 3] = std::array::from_fn(|a| bulk[a] + self.wind_m_s[a]);
            for a in 0..3 {
                if meander_tick {
                    p.meander[a] = self.meander_a * p.meander[a] + self.meander_kick * kicks[a];
                }
                p.wake[a] *= self.wake_decay;
                v[a] += p.meander[a] + p.wake[a];
            }
            for b in boards {
                let rel = sub(p.pos, b.centre);
                let across = dot(rel, b.normal).abs();
                let horizontal = libm::sqrt(rel[0] * rel[0] + rel[1] * rel[1]);
                if across < UPDRAFT_RANGE_M && horizontal < 0.06 + UPDRAFT_RANGE_M {
                    v[2] += UPDRAFT_M_S;
                }
            }
            if self.fan_on {
                let to = sub(self.exhaust, p.pos);
                let n = libm::sqrt(dot(to, to)).max(1e-6);
                for a in 0..3 {
                    v[a] += self.fan_speed_m_s * to[a] / n;
                }
            }
            for a in 0..3 {
                p.pos[a] += v[a] * dt;
                // Reflect at the walls, reversing the puff's own motion.
                if p.pos[a] < 0.0 {
                    p.pos[a] = -p.pos[a];
                    p.meander[a] = -p.meander[a];
                    p.wake[a] = -p.wake[a];
                } else if p.pos[a] > size[a] {
                    p.pos[a] = 2.0 * size[a] - p.pos[a];
                    p.meander[a] = -p.meander[a];
                    p.wake[a] = -p.wake[a];
                }
                p.pos[a] = p.pos[a].clamp(0.0, size[a]);
            }
            p.age_s += dt;
            for (m, d) in p.mass.iter_mut().zip(&decay) {
                *m *= d;
            }
        }
        let sigma0_2 = SIGMA0_M * SIGMA0_M;
        let d2 = 2.0 * self.d_eff_m2_s;
        self.puffs.retain(|p| {
            let done =
                p.age_s > retire_age_s || sigma0_2 + d2 * p.age_s + p.extra_var > retire_sigma2;
            if done {
                for (r, m) in retired.iter_mut().zip(&p.mass) {
                    *r += m;
                }
            }
            !done
        });
        for k in 0..K {
            let lw = self.wall_rate_per_s[k];
            let des = DESORB_FRACTION * lw;
            let c = self.background[k];
            let to_wall = lw * c * self.volume_m3 * dt;
            let from_wall = des * self.wall[k] * dt;
            self.background[k] =
                c * decay[k] + retired[k] / self.volume_m3 + from_wall / self.volume_m3;
            self.wall[k] += to_wall - from_wall;
        }
        if self.merge && meander_tick {
            self.merge_old_puffs();
        }
    }

    /// Merges each old puff with its successor (in release order) when they lie within half a
    /// spread of each other: masses add, centroid and velocities are mass-weighted, and the
    /// separation goes into the merged puff's spread, so mass and second moment are conserved.
    fn merge_old_puffs(&mut self) {
        let mut out: Vec<Puff> = Vec::with_capacity(self.puffs.len());
        let mut i = 0;
        while i < self.puffs.len() {
            let a = self.puffs[i];
            if let Some(b) = self.puffs.get(i + 1).copied()
                && a.age_s > MERGE_AGE_S
                && b.age_s > MERGE_AGE_S
            {
                let d = sub(a.pos, b.pos);
                let sep2 = dot(d, d);
                let s2 = self.sigma2(&b).min(self.sigma2(&a));
                if sep2 < MERGE_SEPARATION * MERGE_SEPARATION * s2 {
                    let (ma, mb): (f64, f64) = (a.mass.iter().sum(), b.mass.iter().sum());
                    let total = ma + mb;
                    if total > 0.0 {
                        let (wa, wb) = (ma / total, mb / total);
                        let mix = |x: [f64; 3], y: [f64; 3]| {
                            std::array::from_fn(|k| wa * x[k] + wb * y[k])
                        };
                        let age_s = wa * a.age_s + wb * b.age_s;
                        let var_a = 2.0 * self.d_eff_m2_s * a.age_s + a.extra_var;
                        let var_b = 2.0 * self.d_eff_m2_s * b.age_s + b.extra_var;
                        let var = wa * var_a + wb * var_b + wa * wb * sep2 / 3.0;
                        out.push(Puff {
                            id: a.id,
                            pos: mix(a.pos, b.pos),
                            meander: mix(a.meander, b.meander),
                            wake: mix(a.wake, b.wake),
                            age_s,
                            extra_var: (var - 2.0 * self.d_eff_m2_s * age_s).max(0.0),
                            mass: std::array::from_fn(|k| a.mass[k] + b.mass[k]),
                        });
                        i += 2;
                        continue;
                    }
                }
            }
            out.push(a);
            i += 1;
        }
        self.puffs = out;
    }

    /// The puff field at one board's sensors. `shadow` is the attenuation strength for sources
    /// behind the board.
    pub fn field_at(&self, board: &BoardGeometry, shadow: f64, exact: bool) -> BoardField {
        let mut out = BoardField::default();
        let height = self.size_m[2];
        let (mut wr, mut w) = (0.0, 0.0);
        for p in &self.puffs {
            let s2 = self.sigma2(p);
            let s = libm::sqrt(s2);
            let rel = sub(p.pos, board.centre);
            let r_c = libm::sqrt(dot(rel, rel));
            if !exact && r_c > 4.0 * s + 0.1 + WRAP_M {
                continue;
            }
            let cos_th = if r_c > 1e-9 {
                dot(rel, board.normal) / r_c
            } else {
                1.0
            };
            let behind = cos_th < 0.0;
            let (atten, wrap) = if behind {
                (1.0 - shadow * -cos_th, WRAP_M)
            } else {
                (1.0, 0.0)
            };
            let ts2 = std::f64::consts::TAU * s2;
            let norm = atten / (ts2 * libm::sqrt(ts2));
            let inv = -0.5 / s2;
            let cutoff2 = 16.0 * s2;
            let floor = exact || p.pos[2] < 3.0 * s;
            let ceiling = exact || height - p.pos[2] < 3.0 * s;
            let gauss = |d2: f64| {
                if wrap > 0.0 {
                    let r = libm::sqrt(d2) + wrap;
                    libm::exp(inv * r * r)
                } else if exact || d2 < cutoff2 {
                    libm::exp(inv * d2)
                } else {
                    0.0
                }
            };
            let images = |at: [f64; 3]| {
                let h2 = (at[0] - p.pos[0]).powi(2) + (at[1] - p.pos[1]).powi(2);
                let mut g = 0.0;
                if floor {
                    let dz = at[2] + p.pos[2];
                    g += gauss(h2 + dz * dz);
                }
                if ceiling {
                    let dz = at[2] - (2.0 * height - p.pos[2]);
                    g += gauss(h2 + dz * dz);
                }
                g
            };
            let shared_images = if exact { 0.0 } else { images(board.centre) };
            let mut total = 0.0;
            for (j, sensor) in board.sensors.iter().enumerate() {
                let d = sub(*sensor, p.pos);
                let mut g = gauss(dot(d, d));
                g += if exact {
                    images(*sensor)
                } else {
                    shared_images
                };
                let f = norm * g;
                let target = if behind {
                    &mut out.shadow[j]
                } else {
                    &mut out.front[j]
                };
                for (c, m) in target.iter_mut().zip(&p.mass) {
                    *c += f * m;
                }
                total += f;
            }
            let weight = total * p.mass.iter().sum::<f64>();
            wr += weight * r_c;
            w += weight;
        }
        if w > 0.0 {
            out.distance_m = Some(wr / w);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn air(fan: f64) -> Air {
        Air::new(
            [1.5, 1.0, 0.6],
            0.05,
            0.0,
            fan,
            0.0,
            [1.5, 0.5, 0.5],
            Stream::new(1, &[1]),
            2,
            true,
        )
    }

    fn board(x: f64, facing: f64) -> BoardGeometry {
        let c = [x, 0.5, 0.25];
        BoardGeometry {
            centre: c,
            normal: [facing, 0.0, 0.0],
            sensors: [c; GAS_SENSORS],
        }
    }

    #[test]
    fn mass_is_conserved_without_losses() {
        let mut a = air(60.0);
        for i in 0..50 {
            a.release([0.75, 0.5, 0.3], [0.1, 0.0, 0.0], [1e-9 * f64::from(i); K]);
            a.step(&[]);
        }
        let before = a.airborne_kg();
        for _ in 0..2000 {
            a.step(&[]);
        }
        assert_eq!(a.puff_count(), 0, "every puff retires within 60 s");
        assert!((a.airborne_kg() / before - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_fresh_puff_matches_the_gaussian_formula() {
        let mut a = air(0.0);
        a.release([0.5, 0.5, 0.25], [0.0; 3], [1e-6, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let b = board(0.6, -1.0);
        let f = a.field_at(&b, 0.5, true);
        let s2: f64 = SIGMA0_M * SIGMA0_M;
        let direct = 1e-6 / (std::f64::consts::TAU * s2).powf(1.5) * (-0.01 / (2.0 * s2)).exp();
        // Images (floor at 0.5 m, ceiling at 0.7 m) add nothing measurable at sigma 2.5 cm.
        assert!(
            (f.front[0][0] / direct - 1.0).abs() < 1e-9,
            "{} vs {direct}",
            f.front[0][0]
        );
        assert_eq!(f.shadow[0][0], 0.0);
        // The same puff seen from a board facing away: attenuated and pushed out by the wrap.
        let behind = a.field_at(&board(0.6, 1.0), 0.5, true);
        assert!(behind.shadow[0][0] > 0.0 && behind.shadow[0][0] < 0.5 * direct);
        assert_eq!(behind.front[0][0], 0.0);
    }
}
