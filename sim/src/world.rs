//! The simulated testbed's state and its fixed-step loop: the air, the climate, the six boards,
//! the arm carrying the dish, and the fan. Time advances only through [`World::advance_to`],
//! which steps the physics at 0.05 s and emits every board's sample at 10 Hz into a queue the
//! array links drain. All iteration is over fixed-order vectors, every random draw comes from
//! its own keyed stream, so one config and seed give bit-identical samples.

use crate::config::SimConfig;
use crate::env::{Climate, DayClimate, saturation_hpa};
use crate::random::{Stream, derive, hash_name};
use crate::sensors::{Board, BoardSettings};
use crate::species::{K, Mixture, Species};
use crate::transport::{Air, BoardGeometry, GAS_SENSORS, PUFF_DT_S};
use crate::{Result, SimError};
use scensory_arm::nalgebra::{Isometry3, Point3};
use scensory_arm::{ArmModel, Joints, Move, NamedPose, Rig, Workcell};
use scensory_labeling::Timestamp;
use scensory_rig::{ArmState, LoadRequest, RigError, Sample};
use std::collections::VecDeque;

/// Physics step (s).
pub const DT_S: f64 = 0.05;
const DT_NS: u64 = 50_000_000;

/// Seed stream ids: one per subsystem (`sim-physics.md` section 6).
mod stream {
    pub const FLOW: u64 = 1;
    pub const MEANDER: u64 = 2;
    pub const CLIMATE: u64 = 3;
    pub const UNIT: u64 = 4;
    pub const NOISE: u64 = 5;
    pub const FLUCTUATION: u64 = 6;
    pub const DRIFT: u64 = 7;
    pub const TRIAL: u64 = 8;
    pub const DAY: u64 = 9;
    pub const PLATE: u64 = 10;
}

/// Sensor layout on a board `(lateral u, up v, height above the PCB h)` in metres, gas sensors in
/// channel order (`sim-physics.md` section 1; replace with your PCB's).
pub(crate) const LAYOUT: [[f64; 3]; GAS_SENSORS] = [
    [-0.030, 0.040, 0.015],
    [0.030, 0.040, 0.015],
    [-0.030, 0.000, 0.015],
    [0.030, 0.000, 0.015],
    [-0.030, -0.040, 0.015],
    [0.030, -0.040, 0.008],
    [0.000, -0.055, 0.008],
];

/// A mounted culture: what it emits and since when.
#[derive(Debug, Clone, PartialEq)]
pub struct Culture {
    /// Species id.
    pub species: &'static str,
    /// Plate id.
    pub sample_id: String,
    /// Steady emission per class (kg/s): species median x trial factor x age x mixture.
    pub emission_kg_s: [f64; K],
    /// Lid-opening burst height relative to the steady emission.
    pub burst: f64,
    /// Burst decay time (s).
    pub burst_tau_s: f64,
    /// Final class weights of this trial.
    pub weights: [f64; K],
    /// Simulated time the lid opened (s since start).
    pub opened_s: f64,
}

/// Where the dish is carried.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Carrier {
    /// On the arm.
    Arm,
    /// Held by a probe stand along a straight, constant-speed path.
    Stand {
        from: [f64; 3],
        to: [f64; 3],
        start_s: f64,
        duration_s: f64,
    },
}

struct SimArm {
    model: ArmModel,
    bed_from_base: Isometry3<f64>,
    motion: Move,
    start_s: f64,
    torque: bool,
}

/// The whole simulated testbed.
pub struct World {
    config: SimConfig,
    seed: u64,
    start: Timestamp,
    steps: u64,
    size_m: [f64; 3],
    air: Air,
    climate: Climate,
    geometry: Vec<BoardGeometry>,
    ids: Vec<u8>,
    boards: Vec<Board>,
    queues: Vec<VecDeque<Sample>>,
    seq: Vec<u32>,
    arm: SimArm,
    carrier: Carrier,
    culture: Option<Culture>,
    dish_pos: Option<[f64; 3]>,
    day: u64,
    shadow: f64,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("seed", &self.seed)
            .field("time_s", &self.time_s())
            .field("fan_on", &self.air.fan_on())
            .field("culture", &self.culture)
            .finish_non_exhaustive()
    }
}

/// A board standing at `p` facing `yaw` (rad, about z): its centre, normal and the sensors of
/// [`LAYOUT`] with the columns spread by `lateral` (1 = the layout's +-30 mm).
pub(crate) fn board_geometry(p: [f64; 3], yaw: f64, lateral: f64) -> BoardGeometry {
    let (s, c) = (libm::sin(yaw), libm::cos(yaw));
    let n = [c, s, 0.0];
    let t = [-s, c, 0.0];
    let sensors = LAYOUT.map(|[u, v, h]| {
        let u = u * lateral;
        [
            p[0] + u * t[0] + h * n[0],
            p[1] + u * t[1] + h * n[1],
            p[2] + v,
        ]
    });
    BoardGeometry {
        centre: p,
        normal: n,
        sensors,
    }
}

/// The boards' sensor settings under `config`.
pub(crate) fn board_settings(config: &SimConfig) -> BoardSettings {
    BoardSettings {
        k_scale: config.sensors.mox_k_scale,
        output_gain: config.sensors.mox_output_gain,
        white_v: config.mox_white_v(),
        sensitivity_spread: config.sensors.sensitivity_spread,
        i0: config.fluctuation_i0(),
        gate: config.sensors.gate,
        dt_s: DT_S,
    }
}

/// A culture of `species` opened at `opened_s`: its plate's draws keyed by `sample_id`, its
/// trial's by `trial_id`; also the trial's eddy diffusivity (m^2/s).
pub(crate) fn draw_culture(
    config: &SimConfig,
    seed: u64,
    species: &str,
    sample_id: &str,
    trial_id: &str,
    opened_s: f64,
) -> Result<(Culture, f64)> {
    let sp = Species::by_id(species)?;
    let e = &config.emission;
    let mut plate = Stream::new(seed, &[stream::PLATE, hash_name(sample_id)]);
    // Keyed by the trial id, not by how many trials ran before: a resumed campaign draws the
    // same culture for the same trial.
    let mut trial = Stream::new(seed, &[stream::TRIAL, hash_name(trial_id)]);
    let Mixture { weights: w, age, g } = sp.draw(config, &mut plate, &mut trial);
    let tau_b = trial.between(e.burst_tau_s[0], e.burst_tau_s[1]);
    let d = config.transport.d_eff_m2_s;
    let d_eff = trial.between(d[0], d[1]);
    let total_kg_s = e.scale_ug_min * 1e-9 / 60.0 * sp.relative_emission * g * age;
    Ok((
        Culture {
            species: sp.id,
            sample_id: sample_id.to_string(),
            emission_kg_s: w.map(|x| total_kg_s * x),
            burst: e.burst_equiv_s / tau_b,
            burst_tau_s: tau_b,
            weights: w,
            opened_s,
        },
        d_eff,
    ))
}

/// The puff a culture releases over one 0.1 s tick at `t` (s): its steady emission with the
/// lid-opening burst.
pub(crate) fn puff_mass(c: &Culture, t: f64) -> [f64; K] {
    let since = t - c.opened_s;
    let factor = 1.0 + c.burst * libm::exp(-since / c.burst_tau_s);
    c.emission_kg_s.map(|q| q * factor * PUFF_DT_S)
}

pub(crate) fn day_climate(config: &SimConfig, seed: u64, day: u64) -> DayClimate {
    let mut r = Stream::new(seed, &[stream::DAY, day]);
    let e = &config.env;
    let room_c = r.between(e.room_c[0], e.room_c[1]);
    let warm_rise_c = r.between(e.warm_rise_c[0], e.warm_rise_c[1]);
    let rh = r.between(e.rh_pct[0], e.rh_pct[1]);
    DayClimate {
        room_c,
        warm_rise_c,
        vapour_hpa: rh / 100.0 * saturation_hpa(room_c + warm_rise_c),
    }
}

impl World {
    /// The testbed of `rig` under `config`, seeded by `seed`, starting at `start` on day 0 with
    /// the arm at its park pose, the fan off and no dish.
    pub fn new(rig: &Rig, config: SimConfig, seed: u64, start: Timestamp) -> Result<Self> {
        config.validate()?;
        let size_m = rig.testbed_m;
        let exhaust =
            config
                .transport
                .exhaust_m
                .unwrap_or([size_m[0], 0.5 * size_m[1], 0.8 * size_m[2]]);
        let air = Air::new(
            size_m,
            DT_S,
            config.bulk_m_s(),
            config.transport.fan_m3_h,
            config.transport.wall_per_h,
            exhaust,
            Stream::new(seed, &[stream::FLOW]),
            derive(seed, &[stream::MEANDER]),
            config.merge_puffs,
        );
        let climate = Climate::new(
            day_climate(&config, seed, 0),
            config.env.powered_h * 3600.0,
            DT_S,
            Stream::new(seed, &[stream::CLIMATE]),
        );
        let lateral = config.sensors.column_offset_m / 0.03;
        let geometry: Vec<BoardGeometry> = rig
            .arrays
            .iter()
            .map(|a| board_geometry(a.position_m, a.yaw_rad, lateral))
            .collect();
        let settings = board_settings(&config);
        let boards = rig
            .arrays
            .iter()
            .map(|a| {
                let id = u64::from(a.id);
                let mut units = Stream::new(seed, &[stream::UNIT, id]);
                let rise = config.env.board_rise_c;
                let rise_c = units.between(rise[0], rise[1]);
                Board::new(
                    settings,
                    units,
                    Stream::new(seed, &[stream::NOISE, id]),
                    Stream::new(seed, &[stream::FLUCTUATION, id]),
                    Stream::new(seed, &[stream::DRIFT, id]),
                    rise_c,
                )
            })
            .collect();
        let model = ArmModel::wx200(rig.tool_offset_m)?;
        let bed_from_base = *Workcell::new(rig).bed_from_base();
        let park = rig.park.joints;
        let n = rig.arrays.len();
        let mut world = Self {
            shadow: config.shadow(),
            config,
            seed,
            start,
            steps: 0,
            size_m,
            air,
            climate,
            geometry,
            ids: rig.arrays.iter().map(|a| a.id).collect(),
            boards,
            queues: vec![VecDeque::new(); n],
            seq: vec![0; n],
            arm: SimArm {
                model,
                bed_from_base,
                motion: Move {
                    from: park,
                    to: park,
                    duration_s: 0.0,
                    accel_s: 0.0,
                },
                start_s: 0.0,
                torque: true,
            },
            carrier: Carrier::Arm,
            culture: None,
            dish_pos: None,
            day: 0,
        };
        world.start_day(0);
        Ok(world)
    }

    /// Simulated seconds since the start.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * DT_S
    }

    /// The simulated time.
    pub fn now(&self) -> Timestamp {
        self.start.plus_ns(self.steps * DT_NS)
    }

    /// The campaign day in force.
    pub fn day(&self) -> u64 {
        self.day
    }

    /// The config in force.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The array ids, in rig order.
    pub fn array_ids(&self) -> &[u8] {
        &self.ids
    }

    /// The mounted culture, if any.
    pub fn culture(&self) -> Option<&Culture> {
        self.culture.as_ref()
    }

    /// The air (background, wall store, puffs), for inspection and tests.
    pub fn air(&self) -> &Air {
        &self.air
    }

    /// The air, mutably (tests seed a background with it).
    pub fn air_mut(&mut self) -> &mut Air {
        &mut self.air
    }

    /// What array `index`'s gas sensors saw at the last output tick (ppm per class).
    pub fn exposure_ppm(&self, index: usize) -> Option<&[[f64; K]; GAS_SENSORS]> {
        self.boards.get(index).map(Board::exposure_ppm)
    }

    /// The dish centre in `bed`, while a dish is in the box.
    pub fn dish_position(&self) -> Option<[f64; 3]> {
        self.dish_pos
    }

    /// Starts campaign day `day`: that day's room climate and each MOx's day drift.
    pub fn start_day(&mut self, day: u64) {
        self.day = day;
        self.climate
            .set_day(day_climate(&self.config, self.seed, day));
        for (b, id) in self.boards.iter_mut().zip(&self.ids) {
            let mut r = Stream::new(self.seed, &[stream::DRIFT, 1000 + day, u64::from(*id)]);
            b.set_day_drift(self.config.sensors.drift_day, &mut r);
        }
    }

    /// Steps the physics until the simulated time reaches `t` (whole steps; never backwards).
    pub fn advance_to(&mut self, t: Timestamp) {
        while self.now().plus_ns(DT_NS) <= t {
            self.step();
        }
    }

    /// Steps the physics for `s` seconds.
    pub fn advance_s(&mut self, s: f64) {
        let t = self.now().plus_s(s);
        self.advance_to(t);
    }

    /// Takes the samples array `index` (rig order) produced so far.
    pub fn drain(&mut self, index: usize) -> Vec<Sample> {
        self.queues
            .get_mut(index)
            .map(|q| q.drain(..).collect())
            .unwrap_or_default()
    }

    /// Switches the fan.
    pub fn set_fan(&mut self, on: bool) {
        self.air.set_fan(on);
    }

    /// Whether the fan runs.
    pub fn fan_on(&self) -> bool {
        self.air.fan_on()
    }

    /// The operator opens the box, mounts `request`'s culture on the arm's holder, takes the lid
    /// off and closes the box.
    pub fn load(&mut self, request: &LoadRequest) -> std::result::Result<(), RigError> {
        self.mount(
            &request.species,
            &request.sample_id,
            &request.trial_id,
            Carrier::Arm,
        )
    }

    /// The operator opens the box and removes the culture.
    pub fn unload(&mut self) -> std::result::Result<(), RigError> {
        if self.culture.take().is_none() {
            return Err(RigError::Invalid("no sample is loaded".into()));
        }
        self.dish_pos = None;
        self.open_box();
        Ok(())
    }

    /// Places a culture of `species` on a stand at `at` (the probe's way to hold a source); its
    /// trial draws are keyed by `sample_id`.
    pub fn place(&mut self, species: &str, sample_id: &str, at: [f64; 3]) -> Result<()> {
        self.check_inside(at)?;
        let t = self.time_s();
        self.mount(
            species,
            sample_id,
            sample_id,
            Carrier::Stand {
                from: at,
                to: at,
                start_s: t,
                duration_s: 0.0,
            },
        )
        .map_err(SimError::Rig)
    }

    /// Moves the stand-held culture in a straight line to `to` at `speed_m_s`; returns the
    /// travel time (s).
    pub fn move_stand(&mut self, to: [f64; 3], speed_m_s: f64) -> Result<f64> {
        self.check_inside(to)?;
        let from = self
            .dish_pos
            .filter(|_| matches!(self.carrier, Carrier::Stand { .. }))
            .ok_or_else(|| RigError::Invalid("no culture on the stand".into()))?;
        let d = from
            .iter()
            .zip(&to)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        let duration_s = d / speed_m_s.max(1e-6);
        self.carrier = Carrier::Stand {
            from,
            to,
            start_s: self.time_s(),
            duration_s,
        };
        Ok(duration_s)
    }

    /// Errors unless `p` lies inside the testbed.
    pub fn check_inside(&self, p: [f64; 3]) -> Result<()> {
        for (i, (x, l)) in p.iter().zip(&self.size_m).enumerate() {
            if !(x.is_finite() && *x > 0.0 && x < l) {
                return Err(SimError::InvalidValue {
                    field: format!("at[{i}]"),
                    reason: format!(
                        "{x} m is outside the testbed (0 .. {l} m along {})",
                        ["x", "y", "z"][i]
                    ),
                });
            }
        }
        Ok(())
    }

    fn mount(
        &mut self,
        species: &str,
        sample_id: &str,
        trial_id: &str,
        carrier: Carrier,
    ) -> std::result::Result<(), RigError> {
        if self.culture.is_some() {
            return Err(RigError::Invalid("a sample is already loaded".into()));
        }
        let (culture, d_eff) =
            draw_culture(&self.config, self.seed, species, sample_id, trial_id, 0.0)
                .map_err(|e| RigError::Invalid(e.to_string()))?;
        self.open_box();
        self.carrier = carrier;
        self.air.set_diffusivity(d_eff);
        self.culture = Some(Culture {
            opened_s: self.time_s(),
            ..culture
        });
        self.dish_pos = Some(self.carried_position());
        Ok(())
    }

    fn open_box(&mut self) {
        let x = self.config.transport.open_exchange;
        self.air.open_box(x);
        self.climate.open_box(x);
    }

    // ---- arm ----------------------------------------------------------------------------

    fn arm_joints_at(&self, t_s: f64) -> Joints {
        self.arm.motion.joints_at(t_s - self.arm.start_s)
    }

    /// Starts an arm move (the servos' time-based profile).
    pub fn arm_move(
        &mut self,
        target: Joints,
        duration_s: f64,
        accel_s: f64,
    ) -> std::result::Result<(), RigError> {
        if !self.arm.torque {
            return Err(RigError::Unsafe(
                "torque is off; enable it before moving".into(),
            ));
        }
        if !(duration_s.is_finite() && duration_s >= 0.0 && accel_s.is_finite() && accel_s >= 0.0) {
            return Err(RigError::Invalid(format!(
                "move timing must be finite and non-negative (duration {duration_s} s, accel {accel_s} s)"
            )));
        }
        self.arm
            .model
            .check_limits(&target)
            .map_err(|e| RigError::Invalid(e.to_string()))?;
        let t = self.time_s();
        self.arm.motion = Move {
            from: self.arm_joints_at(t),
            to: target,
            duration_s,
            accel_s: accel_s.min(duration_s / 2.0),
        };
        self.arm.start_s = t;
        Ok(())
    }

    /// The arm's joint state now.
    pub fn arm_state(&self) -> ArmState {
        let t = self.time_s();
        let q = self.arm_joints_at(t);
        let h = 1e-3;
        let q2 = self.arm_joints_at(t + h);
        let moving = t < self.arm.start_s + self.arm.motion.duration_s;
        ArmState {
            stamp: self.now(),
            positions: q,
            velocities: std::array::from_fn(|i| (q2.0[i] - q.0[i]) / h),
            moving,
            torque: self.arm.torque,
        }
    }

    /// Holds or releases torque; releasing only at rest in the sleep pose.
    pub fn arm_torque(&mut self, on: bool) -> std::result::Result<(), RigError> {
        if !on {
            let s = self.arm_state();
            let sleep = NamedPose::Sleep.joints();
            if s.moving || s.positions.max_abs_diff(&sleep) > 0.05 {
                return Err(RigError::Unsafe(
                    "torque off is allowed only at rest in the sleep pose".into(),
                ));
            }
        }
        self.arm.torque = on;
        Ok(())
    }

    fn carried_position(&mut self) -> [f64; 3] {
        let t = self.time_s();
        match self.carrier {
            Carrier::Stand {
                from,
                to,
                start_s,
                duration_s,
            } => {
                let s = if duration_s > 0.0 {
                    ((t - start_s) / duration_s).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                std::array::from_fn(|i| from[i] + s * (to[i] - from[i]))
            }
            Carrier::Arm => {
                let q = self.arm_joints_at(t);
                match self.arm.model.fk(&q) {
                    Ok(fk) => {
                        let p = self.arm.bed_from_base
                            * Point3::from(fk.base_from_dish.translation.vector);
                        [p.x, p.y, p.z]
                    }
                    // Limits were checked when the move started; keep the last position.
                    Err(_) => self.dish_pos.unwrap_or([0.0; 3]),
                }
            }
        }
    }

    // ---- the loop -------------------------------------------------------------------------

    fn step(&mut self) {
        self.steps += 1;
        let t = self.time_s();
        let tick = self.steps.is_multiple_of(2);
        // The dish: where it is now and how fast it moves.
        let mut dish_velocity = [0.0; 3];
        if self.culture.is_some() {
            let p = self.carried_position();
            if let Some(prev) = self.dish_pos {
                dish_velocity = std::array::from_fn(|i| (p[i] - prev[i]) / DT_S);
            }
            self.dish_pos = Some(p);
        }
        // Release one puff per 0.1 s carrying what the culture emitted over that time.
        if tick && let (Some(c), Some(p)) = (&self.culture, self.dish_pos) {
            self.air.release(p, dish_velocity, puff_mass(c, t));
        }
        self.air.step(&self.geometry);
        let fan = if self.air.fan_on() {
            self.air.fan_rate_per_s()
        } else {
            0.0
        };
        self.climate.step(fan, self.culture.is_some());
        if !tick {
            return;
        }
        let stamp = self.now();
        let powered_h = self.config.env.powered_h + t / 3600.0;
        let exact = self.config.exact_field;
        let background = *self.air.background();
        let air_c = self.climate.air_c();
        for (i, board) in self.boards.iter_mut().enumerate() {
            let field = self.air.field_at(&self.geometry[i], self.shadow, exact);
            let t_b = air_c + board.rise_c;
            let rh_b = self.climate.rh_at(t_b);
            let values = board.tick(&field, &background, t_b, rh_b, powered_h);
            self.seq[i] = self.seq[i].wrapping_add(1);
            self.queues[i].push_back(Sample {
                array_id: self.ids[i],
                seq: self.seq[i],
                stamp,
                values,
            });
        }
    }
}
