//! Probe runs: hold a source at points (or none) and record every array at 10 Hz, so a user can
//! compare the twin with their own rig. A script purges with the fan, waits with the box closed
//! and clean, then presents the culture on a stand at each point for its dwell, moving between
//! points in straight lines; no arm is involved.

use crate::config::SimConfig;
use crate::world::World;
use crate::{Result, SimError};
use scensory_arm::Rig;
use scensory_labeling::Timestamp;
use serde::Deserialize;
use std::path::Path;

/// One presentation point.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbePoint {
    /// Source position in `bed` (m).
    pub at: [f64; 3],
    /// How long the source stays there (s).
    pub dwell_s: f64,
}

/// A scripted probe run.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbeScript {
    /// Master seed.
    #[serde(default)]
    pub seed: u64,
    /// Species id; `None` (or `"none"`) runs with no source.
    #[serde(default)]
    pub species: Option<String>,
    /// Plate id (per-plate variation is keyed by it).
    #[serde(default = "default_sample")]
    pub sample_id: String,
    /// Fan-on purge before anything else (s); 0 for none.
    #[serde(default)]
    pub purge_s: f64,
    /// Fan off, box closed, no source, after the purge (s).
    #[serde(default)]
    pub baseline_s: f64,
    /// Stand speed between points (m/s).
    #[serde(default = "default_speed")]
    pub speed_m_s: f64,
    /// The points, in order.
    #[serde(default, rename = "point")]
    pub points: Vec<ProbePoint>,
    /// Simulator overrides.
    #[serde(default)]
    pub sim: SimConfig,
}

fn default_sample() -> String {
    "probe".into()
}

fn default_speed() -> f64 {
    0.15
}

/// One array's sample in a probe run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeRow {
    /// Seconds since the run started.
    pub t_s: f64,
    /// `purge`, `baseline` or `present`.
    pub phase: &'static str,
    /// Array id.
    pub array_id: u8,
    /// The nine channels.
    pub values: [f64; 9],
    /// Source position, while one is in the box.
    pub source_m: Option<[f64; 3]>,
}

impl ProbeScript {
    /// A script from TOML text.
    pub fn from_toml(text: &str) -> Result<Self> {
        let s: ProbeScript = toml::from_str(text).map_err(|e| SimError::Parse {
            file: "<probe script>".into(),
            message: e.to_string(),
        })?;
        s.validate()?;
        Ok(s)
    }

    /// Loads a script file.
    pub fn load(path: &Path) -> Result<Self> {
        crate::load_file(path, Self::from_toml)
    }

    /// Checks durations, speed and the config (points are checked against the rig when run).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, v: f64| SimError::InvalidValue {
            field,
            reason: format!("must be a finite number of seconds >= 0 (at most a week), got {v}"),
        };
        for (field, v) in [("purge_s", self.purge_s), ("baseline_s", self.baseline_s)] {
            if !(v.is_finite() && (0.0..=604_800.0).contains(&v)) {
                return Err(bad(field.into(), v));
            }
        }
        for (i, p) in self.points.iter().enumerate() {
            if !(p.dwell_s.is_finite() && (0.0..=604_800.0).contains(&p.dwell_s)) {
                return Err(bad(format!("point[{i}].dwell_s"), p.dwell_s));
            }
        }
        if !(self.speed_m_s.is_finite() && self.speed_m_s > 0.0 && self.speed_m_s <= 2.0) {
            return Err(SimError::InvalidValue {
                field: "speed_m_s".into(),
                reason: format!("must be in (0, 2] m/s, got {}", self.speed_m_s),
            });
        }
        if self.species.is_some() && self.points.is_empty() {
            return Err(SimError::InvalidValue {
                field: "point".into(),
                reason: "a source needs at least one point".into(),
            });
        }
        self.sim.validate()
    }

    /// The species to present, if any.
    fn source(&self) -> Option<&str> {
        self.species.as_deref().filter(|s| *s != "none")
    }

    /// Runs the script on the twin of `rig`, calling `sink` with each tick's rows (one per
    /// array, rig order).
    pub fn run(&self, rig: &Rig, mut sink: impl FnMut(&[ProbeRow])) -> Result<()> {
        self.validate()?;
        let mut world = World::new(rig, self.sim.clone(), self.seed, Timestamp::from_ns(0))?;
        if let Some(species) = self.source() {
            crate::species::Species::by_id(species)?;
            for (i, p) in self.points.iter().enumerate() {
                world.check_inside(p.at).map_err(|e| match e {
                    SimError::InvalidValue { field, reason } => SimError::InvalidValue {
                        field: format!("point[{i}].{field}"),
                        reason,
                    },
                    e => e,
                })?;
            }
        }
        let mut rows = Vec::with_capacity(world.array_ids().len());
        let mut emit = |world: &mut World, seconds: f64, phase: &'static str| {
            // Whole 0.1 s ticks, so every tick ends on the physics grid.
            let ticks = libm::ceil(seconds / 0.1 - 1e-9).max(0.0) as u64;
            for _ in 0..ticks {
                let next = world.now().plus_ns(100_000_000);
                world.advance_to(next);
                let source = world.dish_position();
                rows.clear();
                for i in 0..world.array_ids().len() {
                    for s in world.drain(i) {
                        rows.push(ProbeRow {
                            t_s: s.stamp.as_ns() as f64 / 1e9,
                            phase,
                            array_id: s.array_id,
                            values: s.values,
                            source_m: source,
                        });
                    }
                }
                rows.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
                sink(&rows);
            }
        };
        if self.purge_s > 0.0 {
            world.set_fan(true);
            emit(&mut world, self.purge_s, "purge");
            world.set_fan(false);
        }
        emit(&mut world, self.baseline_s, "baseline");
        match self.source() {
            Some(species) => {
                for (i, p) in self.points.iter().enumerate() {
                    if i == 0 {
                        world.place(species, &self.sample_id, p.at)?;
                    } else {
                        let travel = world.move_stand(p.at, self.speed_m_s)?;
                        emit(&mut world, travel, "present");
                    }
                    emit(&mut world, p.dwell_s, "present");
                }
            }
            None => {
                let total: f64 = self.points.iter().map(|p| p.dwell_s).sum();
                emit(&mut world, total, "present");
            }
        }
        Ok(())
    }

    /// Runs the script and collects every row.
    pub fn collect(&self, rig: &Rig) -> Result<Vec<ProbeRow>> {
        let mut all = Vec::new();
        self.run(rig, |rows| all.extend_from_slice(rows))?;
        Ok(all)
    }
}
