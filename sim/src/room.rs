//! The mobile twin: a room, a culture on the floor or a table, and a differential-drive base
//! carrying one sensor array on an arm, for source seeking (issue 26). It reuses the testbed's
//! physics at room scale: the same puffs and well-mixed background ([`Air`], retired later, as a
//! room's plume carries metres before it is mixed), the same culture draws and emission, the
//! same board and sensor models ([`Board`]) at the array's pose, the same climate.
//!
//! The room file (TOML, paths relative to it):
//!
//! ```toml
//! [room]
//! map = "room-lab.yaml"          # a ROS map_server map: walls and obstacles
//! height_m = 2.5
//! [air]                          # every key optional
//! ventilation_m3_h = 90.0        # supply and exhaust: air changes and a drift to the grille
//! exhaust_m = [5.8, 2.5, 2.2]
//! wind_m_s = [0.01, 0.0]         # a steady draught across the room
//! meander_m_s = 0.015            # the bulk air's random drift
//! diffusivity_m2_s = [0.002, 0.006]
//! [culture]                      # where `localize` does not place it at random
//! species = "b_adusta"
//! at = [3.7, 0.8, 0.3]
//! [robot]                        # every key optional
//! start = [0.6, 0.6, 0.0]        # x, y (m), heading (deg)
//! radius_m = 0.25
//! max_speed_m_s = 0.25
//! max_turn_deg_s = 45.0
//! array_height_m = 0.35
//! array_ahead_m = 0.15
//! extend_m = 0.35
//! odometry_drift = 0.01          # std of the position drift per sqrt(m) travelled
//! [patrol]
//! route = [[0.6, 0.6], [5.4, 0.6], [5.4, 4.4], [0.6, 4.4]]
//! ```
//!
//! Simplifications, said once: the air does not see the interior obstacles (puffs reflect only
//! at the room's walls) nor the base's own wake; the array's humidity and temperature are its
//! board's, as on the testbed (its heaters dominate what the on-board SHT31 reads).

use crate::config::SimConfig;
use crate::env::Climate;
use crate::random::{Stream, derive};
use crate::sensors::Board;
use crate::species::Species;
use crate::transport::{Air, BoardGeometry};
use crate::world::{
    Culture, DT_S, board_geometry, board_settings, day_climate, draw_culture, puff_mass,
};
use crate::{Result, SimError};
use scensory_labeling::{Timestamp, wrap_angle};
use scensory_rig::map::Occupancy;
use scensory_rig::{ArrayLink, BasePose, RigError, Robot, Sample};
use serde::Deserialize;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};

const DT_NS: u64 = 50_000_000;

/// Stream ids of the room (apart from the testbed's).
mod stream {
    pub const FLOW: u64 = 101;
    pub const MEANDER: u64 = 102;
    pub const CLIMATE: u64 = 103;
    pub const UNIT: u64 = 104;
    pub const NOISE: u64 = 105;
    pub const FLUCTUATION: u64 = 106;
    pub const DRIFT: u64 = 107;
    pub const ODOMETRY: u64 = 108;
}

/// `[room]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomSection {
    /// The map_server YAML, relative to the room file.
    pub map: PathBuf,
    /// Ceiling height (m).
    #[serde(default = "height")]
    pub height_m: f64,
}

fn height() -> f64 {
    2.5
}

/// `[air]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AirSection {
    /// Ventilation (m^3/h): air changes, and a drift toward the exhaust grille.
    pub ventilation_m3_h: f64,
    /// The exhaust grille (m, map frame); default: the middle of the far x wall, near the
    /// ceiling.
    pub exhaust_m: Option<[f64; 3]>,
    /// A steady draught (m/s, map frame).
    pub wind_m_s: [f64; 2],
    /// Std of the bulk air's random drift (m/s).
    pub meander_m_s: f64,
    /// Range of the eddy diffusivity, drawn per episode (m^2/s): the lower half of the indoor
    /// range (Cheng 2011: 1e-3 to 1.3e-2), a room without the testbed's heated boards.
    pub diffusivity_m2_s: [f64; 2],
}

impl Default for AirSection {
    fn default() -> Self {
        Self {
            ventilation_m3_h: 90.0,
            exhaust_m: None,
            wind_m_s: [0.0, 0.0],
            meander_m_s: 0.015,
            diffusivity_m2_s: [0.002, 0.006],
        }
    }
}

/// `[culture]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CultureSection {
    /// Species id.
    pub species: String,
    /// The dish centre (m, map frame).
    pub at: [f64; 3],
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotSection {
    /// Start pose: x, y (m) and heading (deg).
    pub start: [f64; 3],
    /// Footprint radius (m): the base keeps this far from obstacles.
    pub radius_m: f64,
    /// Top speed (m/s).
    pub max_speed_m_s: f64,
    /// Top turn rate (deg/s).
    pub max_turn_deg_s: f64,
    /// The array's height above the floor (m).
    pub array_height_m: f64,
    /// How far ahead of the base's centre the array rides, retracted (m).
    pub array_ahead_m: f64,
    /// How much further the arm extends it (m).
    pub extend_m: f64,
    /// Std of the odometry's position drift per square root of metre travelled.
    pub odometry_drift: f64,
}

impl Default for RobotSection {
    fn default() -> Self {
        Self {
            start: [0.6, 0.6, 0.0],
            radius_m: 0.25,
            max_speed_m_s: 0.25,
            max_turn_deg_s: 45.0,
            array_height_m: 0.35,
            array_ahead_m: 0.15,
            extend_m: 0.35,
            odometry_drift: 0.01,
        }
    }
}

/// `[patrol]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatrolSection {
    /// The route's corners, in order (m, map frame); it closes back to the first.
    pub route: Vec<[f64; 2]>,
}

/// A room file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RoomToml {
    room: RoomSection,
    #[serde(default)]
    air: AirSection,
    #[serde(default)]
    culture: Option<CultureSection>,
    #[serde(default)]
    robot: RobotSection,
    patrol: PatrolSection,
    #[serde(default)]
    sim: SimConfig,
}

/// A loaded room: its file's sections and its map.
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    /// The room file.
    pub file: PathBuf,
    /// Walls and obstacles.
    pub map: Occupancy,
    /// Ceiling height (m).
    pub height_m: f64,
    /// The air.
    pub air: AirSection,
    /// The culture, if the file places one.
    pub culture: Option<CultureSection>,
    /// The base.
    pub robot: RobotSection,
    /// The patrol route.
    pub patrol: Vec<[f64; 2]>,
    /// Simulator settings (the sensors', the emission's).
    pub sim: SimConfig,
}

/// Most patrol corners.
const MAX_ROUTE: usize = 1000;

impl Room {
    /// Loads and checks a room file and its map.
    pub fn load(file: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).map_err(|error| SimError::Io {
            file: file.to_path_buf(),
            error,
        })?;
        let t: RoomToml = toml::from_str(&text).map_err(|e| SimError::Parse {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        let dir = file.parent().unwrap_or(Path::new(""));
        let map = Occupancy::load(&dir.join(&t.room.map)).map_err(SimError::Rig)?;
        let room = Room {
            file: file.to_path_buf(),
            map,
            height_m: t.room.height_m,
            air: t.air,
            culture: t.culture,
            robot: t.robot,
            patrol: t.patrol.route,
            sim: t.sim,
        };
        room.validate().map_err(|e| e.in_file(file))?;
        Ok(room)
    }

    fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| SimError::InvalidValue {
            field: field.into(),
            reason,
        };
        let r = &self.robot;
        for (field, v, lo, hi) in [
            ("room.height_m", self.height_m, 0.5, 20.0),
            ("robot.radius_m", r.radius_m, 0.05, 2.0),
            ("robot.max_speed_m_s", r.max_speed_m_s, 0.01, 3.0),
            ("robot.max_turn_deg_s", r.max_turn_deg_s, 1.0, 720.0),
            (
                "robot.array_height_m",
                r.array_height_m,
                0.05,
                self.height_m - 0.05,
            ),
            ("robot.array_ahead_m", r.array_ahead_m, 0.0, 2.0),
            ("robot.extend_m", r.extend_m, 0.0, 2.0),
            ("robot.odometry_drift", r.odometry_drift, 0.0, 1.0),
            ("air.ventilation_m3_h", self.air.ventilation_m3_h, 0.0, 1e5),
            ("air.meander_m_s", self.air.meander_m_s, 0.0, 1.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(bad(field, format!("must be {lo} to {hi}, got {v}")));
            }
        }
        let d = self.air.diffusivity_m2_s;
        if !(d[0] > 0.0 && d[0] <= d[1] && d[1] <= 0.1) {
            return Err(bad(
                "air.diffusivity_m2_s",
                format!("must be 0 < low <= high <= 0.1, got {d:?}"),
            ));
        }
        if !self
            .air
            .wind_m_s
            .iter()
            .all(|w| w.is_finite() && w.abs() <= 1.0)
        {
            return Err(bad("air.wind_m_s", "must be within +-1 m/s".into()));
        }
        let inflated = self.map.inflated(r.radius_m);
        let start = [r.start[0], r.start[1]];
        if !r.start[2].is_finite() || !inflated.is_free_at(start) {
            return Err(bad(
                "robot.start",
                format!(
                    "{start:?} is not a free spot for a base of radius {} m",
                    r.radius_m
                ),
            ));
        }
        if self.patrol.is_empty() || self.patrol.len() > MAX_ROUTE {
            return Err(bad(
                "patrol.route",
                format!("needs 1 to {MAX_ROUTE} corners"),
            ));
        }
        for (i, p) in self.patrol.iter().enumerate() {
            if !inflated.is_free_at(*p) {
                return Err(bad(
                    &format!("patrol.route[{i}]"),
                    format!("{p:?} is not a free spot for the base"),
                ));
            }
        }
        if let Some(c) = &self.culture {
            Species::by_id(&c.species)?;
            self.check_culture(c.at)
                .map_err(|reason| bad("culture.at", reason))?;
        }
        self.sim.validate()
    }

    /// Whether a dish may stand at `at`: inside the map, on a free cell, below the ceiling.
    pub fn check_culture(&self, at: [f64; 3]) -> std::result::Result<(), String> {
        if !(at.iter().all(|v| v.is_finite()) && at[2] > 0.0 && at[2] < self.height_m) {
            return Err(format!(
                "{at:?} is not inside the room (height 0 .. {} m)",
                self.height_m
            ));
        }
        if !self.map.is_free_at([at[0], at[1]]) {
            return Err(format!("{at:?} is on a wall or an obstacle"));
        }
        Ok(())
    }

    /// The air box's size: the map's extent and the ceiling.
    fn size_m(&self) -> [f64; 3] {
        let (lo, hi) = self.map.bounds();
        [hi[0] - lo[0], hi[1] - lo[1], self.height_m]
    }
}

/// What the base is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Idle,
    Turn { heading: f64 },
    Drive { x: f64, y: f64 },
}

/// The room being simulated: air, climate, culture, base and array.
pub struct RoomWorld {
    origin: [f64; 2],
    room_map: Occupancy,
    footprint: Occupancy,
    robot: RobotSection,
    start: Timestamp,
    steps: u64,
    air: Air,
    climate: Climate,
    board: Board,
    lateral: f64,
    powered_h: f64,
    culture: Culture,
    source: [f64; 3],
    /// The true pose: x, y, heading.
    pose: [f64; 3],
    /// The odometry's pose.
    odom: [f64; 3],
    odometry: Stream,
    motion: Motion,
    extended: f64,
    extend_to: f64,
    bumped: bool,
    travelled_m: f64,
    queue: VecDeque<Sample>,
    seq: u32,
    array_id: u8,
}

impl std::fmt::Debug for RoomWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RoomWorld")
            .field("time_s", &self.time_s())
            .field("pose", &self.pose)
            .field("source", &self.source)
            .finish_non_exhaustive()
    }
}

/// Samples held for [`ArrayLink::poll`] at most (ten minutes at 10 Hz).
const QUEUE_LIMIT: usize = 6000;

impl RoomWorld {
    /// `room` with a culture of `species` at `at` (checked), seeded by `seed`; the base at its
    /// start, the array retracted, time `start`. The culture's lid opened long enough ago that
    /// its burst is over (it stood there before the robot came in).
    pub fn new(
        room: &Room,
        species: &str,
        at: [f64; 3],
        seed: u64,
        start: Timestamp,
    ) -> Result<Self> {
        room.check_culture(at)
            .map_err(|reason| SimError::InvalidValue {
                field: "culture.at".into(),
                reason,
            })?;
        let config = &room.sim;
        let size = room.size_m();
        let (lo, _) = room.map.bounds();
        let a = &room.air;
        let exhaust = a
            .exhaust_m
            .map(|e| [e[0] - lo[0], e[1] - lo[1], e[2]])
            .unwrap_or([size[0], 0.5 * size[1], 0.9 * size[2]]);
        let mut air = Air::new(
            size,
            DT_S,
            a.meander_m_s,
            a.ventilation_m3_h,
            config.transport.wall_per_h,
            exhaust,
            Stream::new(seed, &[stream::FLOW]),
            derive(seed, &[stream::MEANDER]),
            config.merge_puffs,
        )
        .at_room_scale(1.0, 120.0, [a.wind_m_s[0], a.wind_m_s[1], 0.0]);
        air.set_fan(a.ventilation_m3_h > 0.0);
        let (culture, _) = draw_culture(config, seed, species, "room", "room", -600.0)?;
        let mut d = Stream::new(seed, &[stream::FLOW, 1]);
        air.set_diffusivity(d.between(a.diffusivity_m2_s[0], a.diffusivity_m2_s[1]));
        let climate = Climate::new(
            day_climate(config, seed, 0),
            config.env.powered_h * 3600.0,
            DT_S,
            Stream::new(seed, &[stream::CLIMATE]),
        );
        let mut units = Stream::new(seed, &[stream::UNIT]);
        let rise = config.env.board_rise_c;
        let rise_c = units.between(rise[0], rise[1]);
        let board = Board::new(
            board_settings(config),
            units,
            Stream::new(seed, &[stream::NOISE]),
            Stream::new(seed, &[stream::FLUCTUATION]),
            Stream::new(seed, &[stream::DRIFT]),
            rise_c,
        );
        let r = &room.robot;
        let pose = [r.start[0], r.start[1], r.start[2].to_radians()];
        Ok(Self {
            origin: lo,
            footprint: room.map.inflated(r.radius_m),
            room_map: room.map.clone(),
            robot: r.clone(),
            start,
            steps: 0,
            air,
            climate,
            board,
            lateral: config.sensors.column_offset_m / 0.03,
            powered_h: config.env.powered_h,
            culture,
            source: at,
            pose,
            odom: pose,
            odometry: Stream::new(seed, &[stream::ODOMETRY]),
            motion: Motion::Idle,
            extended: 0.0,
            extend_to: 0.0,
            bumped: false,
            travelled_m: 0.0,
            queue: VecDeque::new(),
            seq: 0,
            array_id: 0,
        })
    }

    /// Simulated seconds since the start.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * DT_S
    }

    /// The simulated time.
    pub fn now(&self) -> Timestamp {
        self.start.plus_ns(self.steps * DT_NS)
    }

    /// The true base pose (x, y, heading), where odometry says [`Robot::pose`].
    pub fn true_pose(&self) -> [f64; 3] {
        self.pose
    }

    /// The dish centre (m, map frame).
    pub fn source(&self) -> [f64; 3] {
        self.source
    }

    /// The culture.
    pub fn culture(&self) -> &Culture {
        &self.culture
    }

    /// The walls and obstacles.
    pub fn map(&self) -> &Occupancy {
        &self.room_map
    }

    /// Metres the base has driven.
    pub fn travelled_m(&self) -> f64 {
        self.travelled_m
    }

    /// Whether the last drive stopped short at an obstacle.
    pub fn bumped(&self) -> bool {
        self.bumped
    }

    /// The array's centre (m, map frame) and the way it faces (rad), from the true pose.
    pub fn array_pose(&self) -> ([f64; 3], f64) {
        let [x, y, h] = self.pose;
        let ahead = self.robot.array_ahead_m + self.extended;
        (
            [
                x + ahead * h.cos(),
                y + ahead * h.sin(),
                self.robot.array_height_m,
            ],
            h,
        )
    }

    /// Steps the room until the simulated time reaches `t`.
    pub fn advance_to(&mut self, t: Timestamp) {
        while self.now().plus_ns(DT_NS) <= t {
            self.step();
        }
    }

    fn geometry(&self) -> BoardGeometry {
        let (p, h) = self.array_pose();
        let local = [p[0] - self.origin[0], p[1] - self.origin[1], p[2]];
        board_geometry(local, h, self.lateral)
    }

    fn step(&mut self) {
        self.steps += 1;
        let t = self.time_s();
        let tick = self.steps.is_multiple_of(2);
        self.move_base();
        if tick {
            let s = self.source;
            let local = [s[0] - self.origin[0], s[1] - self.origin[1], s[2]];
            self.air
                .release(local, [0.0; 3], puff_mass(&self.culture, t));
        }
        let geometry = self.geometry();
        self.air.step(std::slice::from_ref(&geometry));
        self.climate.step(self.air.fan_rate_per_s(), false);
        if !tick {
            return;
        }
        let field = self.air.field_at(&geometry, 0.5, false);
        let background = *self.air.background();
        let t_b = self.climate.air_c() + self.board.rise_c;
        let rh_b = self.climate.rh_at(t_b);
        let values = self
            .board
            .tick(&field, &background, t_b, rh_b, self.powered_h + t / 3600.0);
        self.seq = self.seq.wrapping_add(1);
        if self.queue.len() >= QUEUE_LIMIT {
            self.queue.pop_front();
        }
        self.queue.push_back(Sample {
            array_id: self.array_id,
            seq: self.seq,
            stamp: self.now(),
            values,
        });
    }

    /// One physics step of the base: the arm, then the turn or the drive.
    fn move_base(&mut self) {
        let dt = DT_S;
        let arm_speed = 0.2;
        let de = (self.extend_to - self.extended).clamp(-arm_speed * dt, arm_speed * dt);
        self.extended += de;
        let turn = self.robot.max_turn_deg_s.to_radians() * dt;
        let heading_to = |h: f64, target: f64| wrap_angle(target - h);
        match self.motion {
            Motion::Idle => {}
            Motion::Turn { heading } => {
                let e = heading_to(self.pose[2], heading);
                let dh = e.clamp(-turn, turn);
                self.turn_by(dh);
                if (e - dh).abs() < 1e-3 {
                    self.motion = Motion::Idle;
                }
            }
            Motion::Drive { x, y } => {
                let (dx, dy) = (x - self.pose[0], y - self.pose[1]);
                let dist = dx.hypot(dy);
                if dist < 0.02 {
                    self.motion = Motion::Idle;
                    return;
                }
                let e = heading_to(self.pose[2], dy.atan2(dx));
                let dh = e.clamp(-turn, turn);
                self.turn_by(dh);
                // Drive only roughly facing the goal; slow down for the last few centimetres.
                if (e - dh).abs() < 20f64.to_radians() {
                    let ds = (self.robot.max_speed_m_s * dt).min(dist);
                    let next = [
                        self.pose[0] + ds * self.pose[2].cos(),
                        self.pose[1] + ds * self.pose[2].sin(),
                    ];
                    if !self.footprint.is_free_at(next) {
                        self.bumped = true;
                        self.motion = Motion::Idle;
                        return;
                    }
                    self.pose[0] = next[0];
                    self.pose[1] = next[1];
                    self.travelled_m += ds;
                    let drift = self.robot.odometry_drift * ds.sqrt();
                    self.odom[0] += ds * self.odom[2].cos() + drift * self.odometry.normal();
                    self.odom[1] += ds * self.odom[2].sin() + drift * self.odometry.normal();
                }
            }
        }
    }

    fn turn_by(&mut self, dh: f64) {
        self.pose[2] = wrap_angle(self.pose[2] + dh);
        self.odom[2] = wrap_angle(self.odom[2] + dh);
    }
}

impl Robot for RoomWorld {
    fn pose(&mut self) -> std::result::Result<BasePose, RigError> {
        Ok(BasePose {
            stamp: self.now(),
            x: self.odom[0],
            y: self.odom[1],
            heading: self.odom[2],
        })
    }

    fn go_to(&mut self, x: f64, y: f64) -> std::result::Result<(), RigError> {
        if !(x.is_finite() && y.is_finite()) {
            return Err(RigError::Invalid(format!("goal ({x}, {y}) is not finite")));
        }
        if self.extend_to > 0.0 || self.extended > 0.0 {
            return Err(RigError::Unsafe("retract the array before driving".into()));
        }
        // Odometry is what the caller knows: the goal is taken in its frame.
        let (ox, oy) = (x - self.odom[0], y - self.odom[1]);
        self.bumped = false;
        self.motion = Motion::Drive {
            x: self.pose[0] + ox,
            y: self.pose[1] + oy,
        };
        Ok(())
    }

    fn rotate_to(&mut self, heading: f64) -> std::result::Result<(), RigError> {
        if !heading.is_finite() {
            return Err(RigError::Invalid(format!(
                "heading {heading} is not finite"
            )));
        }
        let turn = wrap_angle(heading - self.odom[2]);
        self.motion = Motion::Turn {
            heading: wrap_angle(self.pose[2] + turn),
        };
        Ok(())
    }

    fn extend_array(&mut self, extended: bool) -> std::result::Result<(), RigError> {
        self.extend_to = if extended { self.robot.extend_m } else { 0.0 };
        Ok(())
    }

    fn stop(&mut self) -> std::result::Result<(), RigError> {
        self.motion = Motion::Idle;
        Ok(())
    }

    fn busy(&mut self) -> std::result::Result<bool, RigError> {
        Ok(self.motion != Motion::Idle || (self.extended - self.extend_to).abs() > 1e-9)
    }
}

impl ArrayLink for RoomWorld {
    fn array_id(&self) -> u8 {
        self.array_id
    }

    fn poll(&mut self) -> std::result::Result<Vec<Sample>, RigError> {
        Ok(self.queue.drain(..).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 x 3 m room of 0.1 m cells with a 1 x 1 m table in the middle.
    fn room(dir: &Path) -> Room {
        let (w, h) = (40usize, 30usize);
        let mut px = Vec::new();
        for row in 0..h {
            for col in 0..w {
                let (x, y) = (col as f64 * 0.1 + 0.05, (h - 1 - row) as f64 * 0.1 + 0.05);
                let wall = col == 0 || row == 0 || col == w - 1 || row == h - 1;
                let table = (1.5..2.5).contains(&x) && (1.0..2.0).contains(&y);
                px.push(if wall || table { 0u8 } else { 254 });
            }
        }
        let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
        pgm.extend(px);
        std::fs::write(dir.join("r.pgm"), pgm).unwrap();
        std::fs::write(
            dir.join("r.yaml"),
            "image: r.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        )
        .unwrap();
        let file = dir.join("room.toml");
        std::fs::write(
            &file,
            "[room]\nmap = \"r.yaml\"\nheight_m = 2.4\n[robot]\nstart = [0.5, 0.5, 0.0]\n[patrol]\nroute = [[0.5, 0.5], [3.5, 0.5], [3.5, 2.5], [0.5, 2.5]]\n",
        )
        .unwrap();
        Room::load(&file).unwrap()
    }

    #[test]
    fn the_base_drives_turns_and_stops_at_obstacles() {
        let dir = tempfile::tempdir().unwrap();
        let r = room(dir.path());
        let mut w = RoomWorld::new(&r, "p513", [3.0, 2.5, 0.3], 1, Timestamp::from_ns(0)).unwrap();
        w.go_to(2.5, 0.5).unwrap();
        assert!(w.busy().unwrap());
        // 2 m at 0.25 m/s: 8 s.
        w.advance_to(Timestamp::from_ns(7_900_000_000));
        assert!(w.busy().unwrap());
        w.advance_to(Timestamp::from_ns(8_200_000_000));
        assert!(!w.busy().unwrap());
        let [x, y, _] = w.true_pose();
        assert!((x - 2.5).abs() < 0.03 && (y - 0.5).abs() < 1e-9, "{x} {y}");
        // Odometry drifted a little, not much: 1 cm per sqrt(m).
        let p = w.pose().unwrap();
        assert!((p.x - x).abs() < 0.05 && (p.y - y).abs() < 0.05, "{p:?}");
        // Turning to face +y takes 2 s at 45 deg/s.
        w.rotate_to(std::f64::consts::FRAC_PI_2).unwrap();
        w.advance_to(Timestamp::from_ns(10_300_000_000));
        assert!(!w.busy().unwrap());
        assert!((w.true_pose()[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        // Straight into the table (y 1.0 .. 2.0 at x 2.5 is its edge; the footprint is 0.25):
        // the base stops short, bumped.
        w.go_to(2.0, 2.5).unwrap();
        w.advance_to(Timestamp::from_ns(30_000_000_000));
        assert!(w.bumped() && !w.busy().unwrap());
        assert!(w.map().is_free_at([w.true_pose()[0], w.true_pose()[1]]));
        // The array extends ahead, and driving with it out is refused.
        w.extend_array(true).unwrap();
        assert!(w.busy().unwrap());
        w.advance_to(Timestamp::from_ns(32_000_000_000));
        assert!(!w.busy().unwrap());
        let ((ax, ay, _), _) = {
            let (p, h) = w.array_pose();
            ((p[0], p[1], p[2]), h)
        };
        let [x, y, h] = w.true_pose();
        assert!(((ax - x).hypot(ay - y) - 0.5).abs() < 1e-9 && h.is_finite());
        assert!(matches!(w.go_to(0.5, 0.5), Err(RigError::Unsafe(_))));
    }

    #[test]
    fn the_array_smells_the_culture_near_it_and_little_far_away() {
        let dir = tempfile::tempdir().unwrap();
        let r = room(dir.path());
        let gas = |at: [f64; 2]| {
            let mut room = r.clone();
            room.robot.start = [at[0], at[1], 0.0];
            let mut w =
                RoomWorld::new(&room, "t508", [1.0, 0.6, 0.3], 3, Timestamp::from_ns(0)).unwrap();
            w.advance_to(Timestamp::from_ns(10_000_000_000));
            let first: Vec<Sample> = w.poll().unwrap();
            w.advance_to(Timestamp::from_ns(70_000_000_000));
            let later = w.poll().unwrap();
            assert_eq!(first.len() + later.len(), 700, "10 Hz");
            // The mean MQ-3 reading over the last minute against the first 10 s.
            let mean = |s: &[Sample]| s.iter().map(|s| s.values[0]).sum::<f64>() / s.len() as f64;
            mean(&later) - mean(&first)
        };
        // Facing +x from 0.3 m behind the dish, against 2.8 m away.
        let near = gas([0.55, 0.6]);
        let far = gas([3.5, 2.5]);
        assert!(near > 5.0 * far.abs().max(1e-4), "near {near}, far {far}");
    }

    #[test]
    fn a_room_file_with_problems_names_them() {
        let dir = tempfile::tempdir().unwrap();
        let r = room(dir.path());
        let file = dir.path().join("room.toml");
        let text = std::fs::read_to_string(&file).unwrap();
        std::fs::write(
            &file,
            text.replace("start = [0.5, 0.5, 0.0]", "start = [2.0, 1.5, 0.0]"),
        )
        .unwrap();
        let e = Room::load(&file).unwrap_err().to_string();
        assert!(e.contains("room.toml") && e.contains("robot.start"), "{e}");
        assert!(r.check_culture([2.0, 1.5, 0.3]).is_err(), "on the table");
        assert!(
            r.check_culture([1.0, 1.0, 3.0]).is_err(),
            "above the ceiling"
        );
        let e = RoomWorld::new(&r, "p513", [9.0, 1.0, 0.3], 1, Timestamp::from_ns(0)).unwrap_err();
        assert!(e.to_string().contains("culture.at"), "{e}");
    }
}
