//! The non-learned baseline the issue asks for beside the learned controller: gas-concentration
//! hill climbing with the same base and array. It measures the array's total MOx excess (the
//! six MOx channels, smoothed and baseline-subtracted: [`crate::mox_excess`]) over a
//! stationary window, drives a step ahead, measures again; a rise keeps the heading, anything
//! else turns it (by `turn_deg`, alternating sides, as a casting moth does); a step into an
//! obstacle turns a quarter. It stops where `patience` measurements in a row, above
//! `min_signal`, failed to rise: the source should be near. No models, no map of evidence.

use crate::Result;
use crate::controller::{Body, Outcome};
use crate::nav::Occupancy;
use scensory_rig::Robot;
use serde::Deserialize;

/// The baseline's parameters (ours: the paper runs no baseline).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HillClimbConfig {
    /// One step ahead (m).
    pub step_m: f64,
    /// The stationary window a measurement averages (s).
    pub measure_s: f64,
    /// The turn after a step that did not rise (deg).
    pub turn_deg: f64,
    /// A rise must beat the last measurement by this share.
    pub min_rise: f64,
    /// Failed rises in a row, above `min_signal`, that end the search.
    pub patience: usize,
    /// Least total MOx excess (V) that counts as smelling anything.
    pub min_signal: f64,
}

impl Default for HillClimbConfig {
    fn default() -> Self {
        Self {
            step_m: 0.4,
            measure_s: 3.0,
            turn_deg: 135.0,
            min_rise: 0.05,
            patience: 5,
            // What the array reads about 1.3 m from a culture in the example room (the same
            // level as the controller's detection gate).
            min_signal: 0.3,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Measure { until_s: f64 },
    Moving,
}

/// The baseline. See the module docs.
#[derive(Debug)]
pub struct HillClimb {
    config: HillClimbConfig,
    body: Body,
    map: Occupancy,
    state: State,
    window: Vec<f64>,
    last: Option<f64>,
    misses: usize,
    side: f64,
    done: bool,
}

impl HillClimb {
    /// The baseline on `map` (grown by the body's radius).
    pub fn new(config: HillClimbConfig, body: Body, map: &Occupancy) -> Self {
        Self {
            map: map.inflated(body.radius_m),
            body,
            config,
            state: State::Measure { until_s: 0.0 },
            window: Vec::new(),
            last: None,
            misses: 0,
            side: 1.0,
            done: false,
        }
    }

    /// The body it drives.
    pub fn body(&self) -> Body {
        self.body
    }

    /// One step at `t_s` with the total MOx excess of each update since the last.
    pub fn step(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        signals: &[f64],
    ) -> Result<Option<Outcome>> {
        if self.done {
            return Ok(Some(Outcome::Settled));
        }
        match self.state {
            State::Measure { until_s } => {
                self.window.extend_from_slice(signals);
                if t_s < until_s || self.window.is_empty() {
                    return Ok(None);
                }
                let c = self.window.iter().sum::<f64>() / self.window.len() as f64;
                self.window.clear();
                let rose = self
                    .last
                    .is_none_or(|l| c > l + self.config.min_rise * l.abs().max(1e-6));
                let pose = robot.pose()?;
                let mut heading = pose.heading;
                if !rose || c < self.config.min_signal {
                    if c >= self.config.min_signal {
                        self.misses += 1;
                        if self.misses >= self.config.patience {
                            self.done = true;
                            robot.stop()?;
                            return Ok(Some(Outcome::Settled));
                        }
                    }
                    heading += self.side * self.config.turn_deg.to_radians();
                    self.side = -self.side;
                } else {
                    self.misses = 0;
                }
                self.last = Some(c);
                // A step into an obstacle turns a quarter instead (up to four tries).
                let mut goal = None;
                for k in 0..4 {
                    let h = heading + k as f64 * std::f64::consts::FRAC_PI_2;
                    let p = [
                        pose.x + self.config.step_m * h.cos(),
                        pose.y + self.config.step_m * h.sin(),
                    ];
                    if self.map.is_free_at(p) {
                        goal = Some(p);
                        break;
                    }
                }
                match goal {
                    Some(p) => robot.go_to(p[0], p[1])?,
                    None => robot.rotate_to(heading + std::f64::consts::PI)?,
                }
                self.state = State::Moving;
            }
            State::Moving => {
                if !robot.busy()? {
                    self.window.clear();
                    self.state = State::Measure {
                        until_s: t_s + self.config.measure_s,
                    };
                }
            }
        }
        Ok(None)
    }
}
