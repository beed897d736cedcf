//! The paper's closed-loop controller (methods, "Closed-loop fungal source localization", and
//! the supplement's recovery and confirmation note), on the [`Robot`] seam:
//!
//! 1. **Patrol** the route (either way round), planning each leg with A* on the map grown by
//!    the base's radius and a 0.1 m clearance, while accepted predictions build the [`EvidenceMap`].
//! 2. A peak that holds `candidate.min_concentration` of the map within `candidate.rho_m`
//!    after `candidate.min_updates` accepted updates, within `candidate.max_distance_m` of the
//!    base (a farther one waits for the patrol to come near) and outside every suppressed spot,
//!    is a candidate: the patrol is interrupted (its index kept) to **verify** it: a stationary
//!    window, then bounded in-place rotations, each with its own dwell. It passes if the peak
//!    is still within `verify.max_shift_m`, still concentrated, and the verification added
//!    accepted observations.
//! 3. **Approach**: A* to a standoff `approach.standoff_m` short of the candidate (on the free
//!    side nearest the base), the estimate still updating; a peak that moves replans; a timeout,
//!    excess travel or lost evidence gives up.
//! 4. **Confirm**: face the candidate, extend the array, settle, then take one prediction a
//!    second: a hit is a confident one (the thresholds) whose distance is within
//!    `confirm.range_m`; `M >= 4` and `m / M >= 0.60` confirm. With `confirm.refinements` (ours,
//!    off by default) a confirmed candidate whose peak moved more than `confirm.refine_shift_m`
//!    while confirming is approached again, as long as the mean MOx excess read while
//!    confirming did not fall below the best confirmation's; when it falls the array goes back
//!    to that best spot and the episode ends there, as it does when a refinement's approach or
//!    confirmation fails.
//! 5. **Recover**: a failed verification, approach or confirmation suppresses the spot for
//!    `recovery.cooldown_s` (the evidence near it is cleared) and resumes the saved patrol;
//!    data older than `recovery.stale_s` stops the base until it flows again.
//!
//! Parameters the paper gives are its values (the evidence map's, the confirmation rule's);
//! the others it does not state, and ours are named as such in [`ControllerConfig`].

use crate::evidence::{Confirmation, EvidenceConfig, EvidenceMap, Observation, Pose2};
use crate::nav::{Cell, Occupancy, astar};
use crate::range::{fraction, non_negative, positive, positive_limit};
use crate::{PerceptionError, Result};
use scensory_labeling::wrap_angle;
use scensory_rig::Robot;
use serde::Deserialize;
use std::f64::consts::FRAC_PI_2;

/// When a peak becomes a candidate (ours: the paper says "a sufficiently concentrated peak").
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CandidateConfig {
    /// Radius of the peak's concentration (m).
    pub rho_m: f64,
    /// Least share of the map within it.
    pub min_concentration: f64,
    /// Least accepted updates before any candidate.
    pub min_updates: usize,
    /// A peak farther than this from the base waits (m): the paper retains candidates "far
    /// from the current robot pose" and reconsiders them "as the patrol acquired additional
    /// nearby observations"; how far is far it does not say (ours: about where the culture
    /// stops being smelt here).
    pub max_distance_m: f64,
    /// Keep the evidence on the map's free cells (ours, off by default): the culture stands on
    /// the free floor, so a wall, an obstacle or the outside of the room cannot hold it.
    pub on_free_floor: bool,
}

impl Default for CandidateConfig {
    fn default() -> Self {
        Self {
            rho_m: 0.3,
            min_concentration: 0.2,
            min_updates: 6,
            max_distance_m: 1.5,
            on_free_floor: false,
        }
    }
}

/// Verification (ours: the paper gives no durations or angles).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VerifyConfig {
    /// The stationary window (s).
    pub stationary_s: f64,
    /// The in-place turns, one after the other, relative to the heading (deg).
    pub rotations_deg: Vec<f64>,
    /// Dwell after each turn (s).
    pub dwell_s: f64,
    /// Largest move of the peak during verification (m).
    pub max_shift_m: f64,
    /// Least accepted observations during verification.
    pub min_accepted: usize,
}

impl Default for VerifyConfig {
    fn default() -> Self {
        Self {
            stationary_s: 5.0,
            rotations_deg: vec![45.0, -90.0, 45.0],
            dwell_s: 4.0,
            max_shift_m: 0.6,
            min_accepted: 3,
        }
    }
}

/// The approach (ours).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ApproachConfig {
    /// Standoff from the candidate to the base's centre (m): the array, extended, reaches it.
    pub standoff_m: f64,
    /// A peak that moves this far replans the approach (m).
    pub replan_shift_m: f64,
    /// Give up after this long (s).
    pub timeout_s: f64,
    /// Give up after driving this many times the planned path, plus 2 m.
    pub max_travel_factor: f64,
}

impl Default for ApproachConfig {
    fn default() -> Self {
        Self {
            standoff_m: 0.5,
            replan_shift_m: 0.4,
            timeout_s: 120.0,
            max_travel_factor: 2.0,
        }
    }
}

/// Local confirmation (the paper's rule; the timing ours).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConfirmConfig {
    /// Least valid predictions (`M`).
    pub min_valid: usize,
    /// Least share of hits (`m / M`).
    pub min_share: f64,
    /// A hit's largest predicted distance (m).
    pub range_m: f64,
    /// Wait after extending the array (s).
    pub settle_s: f64,
    /// Predictions taken, one a second.
    pub predictions: usize,
    /// Times a confirmed candidate may be approached again (ours; 0, the default, ends the
    /// episode at the first confirmation as the paper does): the estimate keeps updating from
    /// the standoff, where the source is within the models' distance band, so a peak that moved
    /// more than `refine_shift_m` there is the better place to end.
    pub refinements: usize,
    /// Least move of the peak during confirmation that approaches it again (m).
    pub refine_shift_m: f64,
}

impl Default for ConfirmConfig {
    fn default() -> Self {
        Self {
            min_valid: 4,
            min_share: 0.60,
            range_m: 0.65,
            settle_s: 3.0,
            predictions: 8,
            refinements: 0,
            refine_shift_m: 0.2,
        }
    }
}

/// Recovery (ours).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecoveryConfig {
    /// Radius of a suppressed spot (m).
    pub suppress_radius_m: f64,
    /// How long it stays suppressed (s).
    pub cooldown_s: f64,
    /// Observations older than this stop the base (s).
    pub stale_s: f64,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        Self {
            suppress_radius_m: 0.6,
            cooldown_s: 120.0,
            stale_s: 2.0,
        }
    }
}

/// Room kept between the footprint and any obstacle on a planned path (m): the base turns
/// while it drives, so it leaves the straight line between two turning points by a few
/// centimetres, and a path that grazes the grown map would bump a corner and stall there.
const CLEARANCE_M: f64 = 0.1;

/// No progress for this long while driving is a stall (s); turning in place takes at most 4 s.
const STALL_S: f64 = 8.0;
/// Progress: the base moved this far (m).
const STALL_PROGRESS_M: f64 = 0.05;
/// How far a stalled base backs off (m).
const BACK_OFF_M: f64 = 0.3;

/// The base's body as the controller needs it (the caller fills it from its robot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Footprint radius (m).
    pub radius_m: f64,
    /// The array's distance ahead of the base's centre, retracted (m).
    pub array_ahead_m: f64,
    /// How much further the arm extends it (m).
    pub extend_m: f64,
}

/// The controller's parameters (a TOML file; every table and key optional).
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// The evidence map (the paper's values by default).
    pub evidence: EvidenceConfig,
    /// Candidates.
    pub candidate: CandidateConfig,
    /// Verification.
    pub verify: VerifyConfig,
    /// The approach.
    pub approach: ApproachConfig,
    /// Local confirmation.
    pub confirm: ConfirmConfig,
    /// Recovery.
    pub recovery: RecoveryConfig,
}

impl ControllerConfig {
    /// Reads a controller file.
    pub fn load(file: &std::path::Path) -> Result<Self> {
        let bad = |message: String| PerceptionError::File {
            file: file.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(file).map_err(|e| bad(e.to_string()))?;
        let c: ControllerConfig = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        c.validate().map_err(|e| bad(e.to_string()))?;
        Ok(c)
    }

    /// Every value in its range, the first one out named by its field: a negative distance or
    /// a fraction above one would otherwise run, and never take a candidate or confirm.
    pub fn validate(&self) -> Result<()> {
        self.evidence.validate()?;
        let (c, v, a, f, r) = (
            &self.candidate,
            &self.verify,
            &self.approach,
            &self.confirm,
            &self.recovery,
        );
        positive("candidate.rho_m", c.rho_m)?;
        positive_limit("candidate.max_distance_m", c.max_distance_m)?;
        positive("verify.max_shift_m", v.max_shift_m)?;
        positive("approach.standoff_m", a.standoff_m)?;
        positive("approach.replan_shift_m", a.replan_shift_m)?;
        positive_limit("approach.timeout_s", a.timeout_s)?;
        positive_limit("approach.max_travel_factor", a.max_travel_factor)?;
        positive("confirm.range_m", f.range_m)?;
        positive("recovery.suppress_radius_m", r.suppress_radius_m)?;
        positive_limit("recovery.stale_s", r.stale_s)?;
        non_negative("verify.stationary_s", v.stationary_s)?;
        non_negative("verify.dwell_s", v.dwell_s)?;
        non_negative("confirm.settle_s", f.settle_s)?;
        non_negative("confirm.refine_shift_m", f.refine_shift_m)?;
        non_negative("recovery.cooldown_s", r.cooldown_s)?;
        fraction("candidate.min_concentration", c.min_concentration)?;
        fraction("confirm.min_share", f.min_share)
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Local confirmation passed.
    Confirmed,
    /// The hill-climbing baseline stopped where the gas stopped rising.
    Settled,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Patrol,
    Verify {
        candidate: [f64; 2],
        started_s: f64,
        accepted_at_start: usize,
        /// Index of the next turn; `None` during the stationary window.
        turn: Option<usize>,
        /// When the current window (stationary or dwell) ends; `None` while turning.
        until_s: Option<f64>,
        heading: f64,
    },
    Approach {
        candidate: [f64; 2],
        started_s: f64,
        travelled_at_start: f64,
        budget_m: f64,
    },
    Confirm {
        candidate: [f64; 2],
        /// When the settle ends and predictions start being taken.
        ready_s: Option<f64>,
        next_take_s: f64,
        confirmation: Confirmation,
        taken: usize,
        /// The taken predictions' total MOx excess (V), summed.
        excess_v: f64,
    },
    /// Back at the best confirmation: the array extending, then done.
    Finishing,
    Done(Outcome),
}

/// What happened, for the caller's log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Event {
    /// Seconds since the episode started.
    pub t_s: f64,
    /// What.
    pub what: String,
}

/// The controller. See the module docs.
#[derive(Debug)]
pub struct Controller {
    config: ControllerConfig,
    body: Body,
    /// The map grown by the footprint and the clearance: where the base's centre may go.
    map: Occupancy,
    evidence: EvidenceMap,
    phase: Phase,
    route: Vec<[f64; 2]>,
    next_corner: usize,
    path: Vec<[f64; 2]>,
    suppressed: Vec<([f64; 2], f64)>,
    extended: bool,
    last_observation_s: Option<f64>,
    stale: bool,
    first_candidate_s: Option<f64>,
    travelled_m: f64,
    last_pose: Option<[f64; 2]>,
    events: Vec<Event>,
    /// Refinements of the current candidate so far.
    refined: usize,
    /// The current candidate's best confirmation so far: where, and its mean MOx excess (V).
    best_confirmed: Option<([f64; 2], f64)>,
    /// Driving back to `best_confirmed`, where the episode ends: no replanning on the way.
    returning: bool,
    /// Where the base last made progress, and when (the stall check).
    progress: ([f64; 2], f64),
    /// Where the last stall was, and how many came after it there.
    stalls: ([f64; 2], u32),
    /// The path was dropped mid-way (stale data, a stall): the approach plans again once the
    /// base is idle, rather than take the empty path for its arrival.
    replan: bool,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

impl Controller {
    /// A controller on `map` (walls and obstacles; grown here by the body's radius and a clearance) that
    /// patrols `route` in its order, or reversed with `reverse`.
    pub fn new(
        config: ControllerConfig,
        body: Body,
        map: &Occupancy,
        mut route: Vec<[f64; 2]>,
        reverse: bool,
    ) -> Result<Self> {
        if route.is_empty() {
            return Err(PerceptionError::Config {
                field: "patrol.route".into(),
                reason: "needs at least one corner".into(),
            });
        }
        if reverse {
            route.reverse();
        }
        let mut evidence = EvidenceMap::new(config.evidence.clone())?;
        if config.candidate.on_free_floor {
            evidence.restrict(|p| map.is_free_at(p));
        }
        Ok(Self {
            map: map.inflated(body.radius_m + CLEARANCE_M),
            evidence,
            config,
            body,
            phase: Phase::Patrol,
            route,
            next_corner: 0,
            path: Vec::new(),
            suppressed: Vec::new(),
            extended: false,
            last_observation_s: None,
            stale: false,
            first_candidate_s: None,
            travelled_m: 0.0,
            last_pose: None,
            events: Vec::new(),
            refined: 0,
            best_confirmed: None,
            returning: false,
            progress: ([f64::NAN; 2], 0.0),
            stalls: ([f64::NAN; 2], 0),
            replan: false,
        })
    }

    /// The evidence so far.
    pub fn evidence(&self) -> &EvidenceMap {
        &self.evidence
    }

    /// When the first candidate appeared (s), if one did.
    pub fn first_candidate_s(&self) -> Option<f64> {
        self.first_candidate_s
    }

    /// What happened so far.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// The phase's name.
    pub fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Patrol => "patrol",
            Phase::Verify { .. } => "verify",
            Phase::Approach { .. } => "approach",
            Phase::Confirm { .. } | Phase::Finishing => "confirm",
            Phase::Done(_) => "done",
        }
    }

    /// Where the array is (the evidence's sensor pose) for base pose `(x, y, heading)`.
    pub fn array_pose(&self, x: f64, y: f64, heading: f64) -> Pose2 {
        let ahead = self.body.array_ahead_m
            + if self.extended {
                self.body.extend_m
            } else {
                0.0
            };
        Pose2 {
            x: x + ahead * heading.cos(),
            y: y + ahead * heading.sin(),
            heading,
        }
    }

    fn note(&mut self, t_s: f64, what: String) {
        self.events.push(Event { t_s, what });
    }

    /// One control step at `t_s` (s since the start) with the observations that arrived since
    /// the last: updates the evidence and drives the robot. `Some` once the episode is over.
    pub fn step(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        observations: &[Observation],
    ) -> Result<Option<Outcome>> {
        if let Phase::Done(o) = self.phase {
            return Ok(Some(o));
        }
        let pose = robot.pose()?;
        let here = [pose.x, pose.y];
        if let Some(last) = self.last_pose {
            self.travelled_m += dist(last, here);
        }
        self.last_pose = Some(here);
        let sensor = self.array_pose(pose.x, pose.y, pose.heading);
        for o in observations {
            self.evidence.update(sensor, o);
        }
        if !observations.is_empty() {
            self.last_observation_s = Some(t_s);
        }
        self.suppressed.retain(|(_, until)| *until > t_s);
        // Stale data: hold still until it flows again.
        let stale = self
            .last_observation_s
            .is_none_or(|l| t_s - l > self.config.recovery.stale_s);
        if stale && self.last_observation_s.is_some() {
            if !self.stale {
                robot.stop()?;
                self.note(t_s, "stale data: stopped".into());
            }
            self.stale = true;
            self.progress = (here, t_s);
            return Ok(None);
        }
        if self.stale {
            self.stale = false;
            // Resume whatever was interrupted: the next step re-issues motion.
            self.path.clear();
            self.replan = true;
        }
        if self.stalled(t_s, robot, here, pose.heading)? {
            return Ok(None);
        }
        let busy = robot.busy()?;
        match self.phase.clone() {
            Phase::Patrol => self.patrol(t_s, robot, here, busy)?,
            Phase::Verify { .. } => self.verify(t_s, robot, pose.heading, busy)?,
            Phase::Approach { .. } => self.approach(t_s, robot, here, pose.heading, busy)?,
            Phase::Confirm { .. } => self.confirm(t_s, robot, observations, busy)?,
            Phase::Finishing if !busy => {
                robot.stop()?;
                self.phase = Phase::Done(Outcome::Confirmed);
            }
            Phase::Finishing | Phase::Done(_) => {}
        }
        Ok(match self.phase {
            Phase::Done(o) => Some(o),
            _ => None,
        })
    }

    /// Whether the base is stalled while it should be driving (patrol, approach): no progress
    /// for `STALL_S`. Odometry drifts (centimetres per metre driven), so a path planned clear of
    /// an obstacle can still bump its corner, and the base then stands there. It backs off
    /// `BACK_OFF_M` the way it came (free: it just drove there; the obstacle's direction, from
    /// the drifted pose, could be off), a quarter turn further at each stall in the same spot,
    /// and plans again from there.
    fn stalled(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        here: [f64; 2],
        heading: f64,
    ) -> Result<bool> {
        let driving = matches!(self.phase, Phase::Patrol | Phase::Approach { .. });
        let moved = dist(here, self.progress.0);
        // (NaN before the first step: that is progress too.)
        if !driving || moved.is_nan() || moved > STALL_PROGRESS_M {
            self.progress = (here, t_s);
            return Ok(false);
        }
        if t_s - self.progress.1 < STALL_S {
            return Ok(false);
        }
        self.progress = (here, t_s);
        // Stalled again where the last back-off started: that way was blocked too, so turn
        // the next one by a quarter.
        self.stalls = match self.stalls {
            (at, n) if dist(at, here) < 2.0 * STALL_PROGRESS_M => (at, n + 1),
            _ => (here, 0),
        };
        let a = heading + std::f64::consts::PI + f64::from(self.stalls.1 % 4) * FRAC_PI_2;
        let away = [
            here[0] + BACK_OFF_M * a.cos(),
            here[1] + BACK_OFF_M * a.sin(),
        ];
        self.note(
            t_s,
            format!("stalled at ({:.2}, {:.2}): backing off", here[0], here[1]),
        );
        robot.go_to(away[0], away[1])?;
        self.path.clear();
        self.replan = true;
        Ok(true)
    }

    /// A candidate, if the map holds one near the base (`here`) and outside the suppressed
    /// spots.
    fn candidate(&self, here: [f64; 2]) -> Option<[f64; 2]> {
        let c = &self.config.candidate;
        if self.evidence.updates() < c.min_updates {
            return None;
        }
        let (peak, _) = self.evidence.peak()?;
        let suppressed = self
            .suppressed
            .iter()
            .any(|(s, _)| dist(*s, peak) <= self.config.recovery.suppress_radius_m);
        let near = dist(peak, here) <= c.max_distance_m;
        (near && !suppressed && self.evidence.concentration(c.rho_m) >= c.min_concentration)
            .then_some(peak)
    }

    /// Drives along `self.path`, one waypoint at a time; `true` once the path is done.
    fn follow(&mut self, robot: &mut dyn Robot, busy: bool) -> Result<bool> {
        if busy {
            return Ok(false);
        }
        if self.path.is_empty() {
            return Ok(true);
        }
        let next = self.path.remove(0);
        robot.go_to(next[0], next[1])?;
        Ok(false)
    }

    /// The A* path from `from` to `to` as waypoints (turning points only), if there is one.
    fn plan(&self, from: [f64; 2], to: [f64; 2]) -> Option<Vec<[f64; 2]>> {
        let (a, b) = (self.nearest_free(from)?, self.map.cell_of(to)?);
        let cells = astar(&self.map, a, b)?;
        Some(waypoints(&self.map, &cells))
    }

    /// The free cell nearest `p` (the base may have drifted onto a grown obstacle's edge).
    fn nearest_free(&self, p: [f64; 2]) -> Option<Cell> {
        let c = self.map.cell_of(p)?;
        if self.map.is_free(c) {
            return Some(c);
        }
        let (w, h) = self.map.size();
        (1..=10isize).find_map(|r| {
            (-r..=r)
                .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
                .map(|(dx, dy)| (c.0 as isize + dx, c.1 as isize + dy))
                .filter(|&(x, y)| x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h)
                .map(|(x, y)| (x as usize, y as usize))
                .find(|&n| self.map.is_free(n))
        })
    }

    fn patrol(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        here: [f64; 2],
        busy: bool,
    ) -> Result<()> {
        // A dropped path is planned again below, from wherever the base is.
        self.replan = false;
        if let Some(candidate) = self.candidate(here) {
            robot.stop()?;
            self.path.clear();
            self.refined = 0;
            self.best_confirmed = None;
            self.returning = false;
            self.first_candidate_s.get_or_insert(t_s);
            self.note(
                t_s,
                format!(
                    "candidate at ({:.2}, {:.2}): verifying",
                    candidate[0], candidate[1]
                ),
            );
            self.phase = Phase::Verify {
                candidate,
                started_s: t_s,
                accepted_at_start: self.evidence.updates(),
                turn: None,
                until_s: Some(t_s + self.config.verify.stationary_s),
                heading: 0.0,
            };
            return Ok(());
        }
        if self.follow(robot, busy)? {
            // The leg is done: plan the next one.
            let corner = self.route[self.next_corner % self.route.len()];
            if dist(here, corner) < 0.1 {
                self.next_corner = (self.next_corner + 1) % self.route.len();
            }
            let corner = self.route[self.next_corner % self.route.len()];
            match self.plan(here, corner) {
                Some(p) => self.path = p,
                None => {
                    self.note(
                        t_s,
                        format!("no path to patrol corner {}: skipped", self.next_corner),
                    );
                    self.next_corner = (self.next_corner + 1) % self.route.len();
                }
            }
        }
        Ok(())
    }

    fn give_up(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        spot: [f64; 2],
        why: &str,
    ) -> Result<()> {
        robot.stop()?;
        if let Some((best, _)) = self.best_confirmed {
            return self.fall_back(t_s, robot, best, why);
        }
        if self.extended {
            robot.extend_array(false)?;
            self.extended = false;
        }
        self.suppressed
            .push((spot, t_s + self.config.recovery.cooldown_s));
        // Clear the evidence near the spot, so the map does not re-propose it at once.
        let r = self.config.recovery.suppress_radius_m;
        self.evidence.clear_near(spot, r);
        self.path.clear();
        self.note(
            t_s,
            format!(
                "{why}: ({:.2}, {:.2}) suppressed, patrol resumed",
                spot[0], spot[1]
            ),
        );
        self.phase = Phase::Patrol;
        Ok(())
    }

    /// A refinement failed (its approach or its confirmation) after the candidate was
    /// confirmed: the confirmation stands, so the array goes back to the best one and the
    /// episode ends there; failing on the way back, it ends where it stands.
    fn fall_back(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        best: [f64; 2],
        why: &str,
    ) -> Result<()> {
        if self.returning {
            self.note(
                t_s,
                format!("{why} on the way back: confirmed where it stands"),
            );
            self.phase = Phase::Done(Outcome::Confirmed);
            return Ok(());
        }
        if self.extended {
            robot.extend_array(false)?;
            self.extended = false;
        }
        self.note(
            t_s,
            format!(
                "{why} while refining: back to the best confirmation ({:.2}, {:.2})",
                best[0], best[1]
            ),
        );
        self.head_back();
        self.path.clear();
        self.start_approach(t_s, robot, best)
    }

    /// From here on the approach goes back to the best confirmation, without replanning or
    /// refining, and the episode ends there.
    fn head_back(&mut self) {
        self.refined = self.config.confirm.refinements;
        self.returning = true;
    }

    fn verify(&mut self, t_s: f64, robot: &mut dyn Robot, heading: f64, busy: bool) -> Result<()> {
        let Phase::Verify {
            candidate,
            started_s,
            accepted_at_start,
            turn,
            until_s,
            heading: base_heading,
        } = self.phase.clone()
        else {
            return Ok(());
        };
        let v = self.config.verify.clone();
        // A window (stationary or dwell) still running, or a turn still turning.
        match until_s {
            Some(u) if t_s < u => return Ok(()),
            None if busy => return Ok(()),
            None => {
                // The turn is done: dwell.
                self.phase = Phase::Verify {
                    candidate,
                    started_s,
                    accepted_at_start,
                    turn,
                    until_s: Some(t_s + v.dwell_s),
                    heading: base_heading,
                };
                return Ok(());
            }
            Some(_) => {}
        }
        let next = turn.map_or(0, |i| i + 1);
        let base = if turn.is_none() {
            heading
        } else {
            base_heading
        };
        if let Some(deg) = v.rotations_deg.get(next) {
            let target = wrap_angle(heading + deg.to_radians());
            robot.rotate_to(target)?;
            self.phase = Phase::Verify {
                candidate,
                started_s,
                accepted_at_start,
                turn: Some(next),
                until_s: None,
                heading: base,
            };
            return Ok(());
        }
        // Every window is done: judge.
        let accepted = self.evidence.updates() - accepted_at_start;
        let peak = self.evidence.peak().map(|p| p.0);
        let held = peak.is_some_and(|p| dist(p, candidate) <= v.max_shift_m)
            && self.evidence.concentration(self.config.candidate.rho_m)
                >= self.config.candidate.min_concentration
            && accepted >= v.min_accepted;
        match (held, peak) {
            (true, Some(refined)) => {
                self.note(
                    t_s,
                    format!(
                        "verified at ({:.2}, {:.2}) after {:.0} s: approaching",
                        refined[0],
                        refined[1],
                        t_s - started_s
                    ),
                );
                self.start_approach(t_s, robot, refined)
            }
            _ => self.give_up(t_s, robot, candidate, "verification failed"),
        }
    }

    /// Where to confirm next after a confirmation at `candidate` that read `excess_v` on
    /// average, if anywhere (counts the refinement): the peak, if it moved more than
    /// `refine_shift_m` and the gas did not fall below the best confirmation so far (it says
    /// whether the last move brought the array nearer the source); else, once, back to that best
    /// one, where the episode then ends.
    fn refine(&mut self, excess_v: f64, candidate: [f64; 2]) -> Option<[f64; 2]> {
        let shift_m = self.config.confirm.refine_shift_m;
        let best = match self.best_confirmed {
            Some((at, v)) if excess_v < v => {
                // The gas fell: the last move went away from the source.
                self.head_back();
                return Some(at);
            }
            _ => {
                self.best_confirmed = Some((candidate, excess_v));
                candidate
            }
        };
        let peak = self.evidence.peak()?.0;
        (dist(peak, best) > shift_m).then(|| {
            self.refined += 1;
            peak
        })
    }

    /// The standoff goal for `candidate`: `standoff_m` from it toward the base where free, else
    /// the first free point on that circle, turning away from the base's side.
    fn standoff(&self, from: [f64; 2], candidate: [f64; 2]) -> Option<[f64; 2]> {
        let s = self.config.approach.standoff_m;
        let toward = (from[1] - candidate[1]).atan2(from[0] - candidate[0]);
        (0..24).find_map(|k| {
            let off =
                ((k + 1) / 2) as f64 * 15f64.to_radians() * if k % 2 == 0 { 1.0 } else { -1.0 };
            let a = toward + off;
            let p = [candidate[0] + s * a.cos(), candidate[1] + s * a.sin()];
            self.map
                .cell_of(p)
                .filter(|&c| self.map.is_free(c))
                .map(|_| p)
        })
    }

    fn start_approach(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        candidate: [f64; 2],
    ) -> Result<()> {
        let pose = robot.pose()?;
        let here = [pose.x, pose.y];
        let path = self
            .standoff(here, candidate)
            .and_then(|goal| self.plan(here, goal));
        let Some(path) = path else {
            return self.give_up(t_s, robot, candidate, "no collision-free standoff");
        };
        let length: f64 = std::iter::once(here)
            .chain(path.iter().copied())
            .collect::<Vec<_>>()
            .windows(2)
            .map(|w| dist(w[0], w[1]))
            .sum();
        self.path = path;
        self.phase = Phase::Approach {
            candidate,
            started_s: t_s,
            travelled_at_start: self.travelled_m,
            budget_m: self.config.approach.max_travel_factor * length + 2.0,
        };
        Ok(())
    }

    fn approach(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        here: [f64; 2],
        heading: f64,
        busy: bool,
    ) -> Result<()> {
        let Phase::Approach {
            candidate,
            started_s,
            travelled_at_start,
            budget_m,
        } = self.phase.clone()
        else {
            return Ok(());
        };
        let a = self.config.approach.clone();
        if t_s - started_s > a.timeout_s {
            return self.give_up(t_s, robot, candidate, "approach timed out");
        }
        if self.replan {
            if !busy {
                self.replan = false;
                return self.start_approach(t_s, robot, candidate);
            }
            return Ok(());
        }
        if self.travelled_m - travelled_at_start > budget_m {
            return self.give_up(t_s, robot, candidate, "approach drove too far");
        }
        if self.evidence.concentration(self.config.candidate.rho_m)
            < 0.5 * self.config.candidate.min_concentration
        {
            return self.give_up(t_s, robot, candidate, "evidence lost on the approach");
        }
        if let Some((peak, _)) = self.evidence.peak()
            && !self.returning
            && dist(peak, candidate) > a.replan_shift_m
        {
            robot.stop()?;
            self.note(
                t_s,
                format!(
                    "the estimate moved to ({:.2}, {:.2}): replanning",
                    peak[0], peak[1]
                ),
            );
            return self.start_approach(t_s, robot, peak);
        }
        if self.follow(robot, busy)? {
            let face = (candidate[1] - here[1]).atan2(candidate[0] - here[0]);
            if wrap_angle(face - heading).abs() > 2f64.to_radians() {
                robot.rotate_to(face)?;
                return Ok(());
            }
            robot.extend_array(true)?;
            self.extended = true;
            if self.returning {
                self.note(t_s, "back at the best confirmation: array extended".into());
                self.phase = Phase::Finishing;
                return Ok(());
            }
            self.note(t_s, "at the standoff: array extended, confirming".into());
            self.phase = Phase::Confirm {
                candidate,
                ready_s: None,
                next_take_s: 0.0,
                confirmation: Confirmation {
                    min_valid: self.config.confirm.min_valid,
                    min_share: self.config.confirm.min_share,
                    ..Confirmation::default()
                },
                taken: 0,
                excess_v: 0.0,
            };
        }
        Ok(())
    }

    fn confirm(
        &mut self,
        t_s: f64,
        robot: &mut dyn Robot,
        observations: &[Observation],
        busy: bool,
    ) -> Result<()> {
        let Phase::Confirm {
            candidate,
            ready_s,
            next_take_s,
            mut confirmation,
            mut taken,
            mut excess_v,
        } = self.phase.clone()
        else {
            return Ok(());
        };
        let c = self.config.confirm.clone();
        let Some(ready) = ready_s else {
            if !busy {
                let ready = t_s + c.settle_s;
                self.phase = Phase::Confirm {
                    candidate,
                    ready_s: Some(ready),
                    next_take_s: ready,
                    confirmation,
                    taken,
                    excess_v,
                };
            }
            return Ok(());
        };
        let mut next = next_take_s;
        if t_s >= ready
            && t_s >= next_take_s
            && let Some(o) = observations.last()
        {
            let hit = self.evidence.weight(o).is_some() && o.distance_m <= c.range_m;
            confirmation.record(hit);
            taken += 1;
            excess_v += o.gas_excess_v;
            next = t_s + 1.0;
        }
        if taken >= c.predictions {
            if confirmation.confirmed() && self.refined < c.refinements {
                let here = excess_v / taken as f64;
                if let Some(next) = self.refine(here, candidate) {
                    robot.extend_array(false)?;
                    self.extended = false;
                    self.note(
                        t_s,
                        format!(
                            "confirmed ({} of {} hits, {here:.2} V): refining at ({:.2}, {:.2}), {} of {}",
                            confirmation.hits, confirmation.valid, next[0], next[1], self.refined, c.refinements
                        ),
                    );
                    return self.start_approach(t_s, robot, next);
                }
            }
            if confirmation.confirmed() {
                self.note(
                    t_s,
                    format!(
                        "confirmed: {} of {} hits",
                        confirmation.hits, confirmation.valid
                    ),
                );
                robot.stop()?;
                self.phase = Phase::Done(Outcome::Confirmed);
                return Ok(());
            }
            let why = format!(
                "confirmation failed ({} of {} hits)",
                confirmation.hits, confirmation.valid
            );
            return self.give_up(t_s, robot, candidate, &why);
        }
        self.phase = Phase::Confirm {
            candidate,
            ready_s,
            next_take_s: next,
            confirmation,
            taken,
            excess_v,
        };
        Ok(())
    }
}

/// A cell path as the world points where it turns (and its end).
fn waypoints(map: &Occupancy, cells: &[Cell]) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for i in 1..cells.len() {
        let d = |a: Cell, b: Cell| (b.0 as isize - a.0 as isize, b.1 as isize - a.1 as isize);
        let last = i + 1 == cells.len();
        if last || d(cells[i - 1], cells[i]) != d(cells[i], cells[i + 1]) {
            out.push(map.centre(cells[i]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waypoints_keep_the_turns_only() {
        let map = Occupancy::new(5, 5, 1.0, [0.0, 0.0], vec![false; 25]).unwrap();
        let cells = [(0, 0), (1, 0), (2, 0), (3, 1), (4, 2), (4, 3)];
        assert_eq!(
            waypoints(&map, &cells),
            [[2.5, 0.5], [4.5, 2.5], [4.5, 3.5]]
        );
        assert!(waypoints(&map, &[(0, 0)]).is_empty());
    }

    #[test]
    fn planned_paths_keep_a_clearance_beyond_the_footprint() {
        // A 2 x 2 m room at 0.05 m with a 0.25 x 1 m block in its middle; a base of 0.25 m
        // radius goes from the left of the block to its right.
        let (w, h) = (40, 40);
        let occupied: Vec<bool> = (0..w * h)
            .map(|i| (18..23).contains(&(i % w)) && (10..30).contains(&(i / w)))
            .collect();
        let map = Occupancy::new(w, h, 0.05, [0.0, 0.0], occupied.clone()).unwrap();
        let body = Body {
            radius_m: 0.25,
            array_ahead_m: 0.15,
            extend_m: 0.35,
        };
        let c = Controller::new(
            ControllerConfig::default(),
            body,
            &map,
            vec![[0.3, 1.0]],
            false,
        )
        .unwrap();
        let path = c.plan([0.3, 1.0], [1.7, 1.0]).unwrap();
        let nearest = |p: [f64; 2]| {
            (0..w * h)
                .filter(|&i| occupied[i])
                .map(|i| dist(p, map.centre((i % w, i / w))))
                .fold(f64::INFINITY, f64::min)
        };
        // Every turning point clears the footprint by the clearance (to within rounding: a cell
        // exactly that far is on the edge of the grown map); the straight legs between them by
        // half of it.
        for p in &path {
            assert!(
                nearest(*p) >= 0.25 + CLEARANCE_M - 1e-9,
                "{p:?} in {path:?}"
            );
        }
        for leg in std::iter::once([0.3, 1.0])
            .chain(path.iter().copied())
            .collect::<Vec<_>>()
            .windows(2)
        {
            for k in 0..=20 {
                let f = f64::from(k) / 20.0;
                let p = [
                    leg[0][0] + f * (leg[1][0] - leg[0][0]),
                    leg[0][1] + f * (leg[1][1] - leg[0][1]),
                ];
                assert!(nearest(p) > 0.25 + CLEARANCE_M / 2.0, "{p:?} in {path:?}");
            }
        }
    }

    #[test]
    fn values_out_of_range_are_named() {
        assert!(ControllerConfig::default().validate().is_ok());
        let mut c = ControllerConfig::default();
        c.candidate.max_distance_m = -1.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("candidate.max_distance_m") && e.contains("-1"),
            "{e}"
        );
        let mut c = ControllerConfig::default();
        c.confirm.min_share = 1.5;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("confirm.min_share")
        );
        let mut c = ControllerConfig::default();
        c.verify.dwell_s = f64::NAN;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("verify.dwell_s")
        );
        let mut c = ControllerConfig::default();
        c.evidence.tau_species = 2.0;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("tau_species")
        );
    }

    #[test]
    fn the_shipped_controller_files_load_and_say_what_they_claim() {
        let examples = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        // controller.toml spells out the defaults.
        let plain = ControllerConfig::load(&examples.join("controller.toml")).unwrap();
        assert_eq!(plain, ControllerConfig::default());
        // controller-ours.toml: the defaults with our three additions.
        let ours = ControllerConfig::load(&examples.join("controller-ours.toml")).unwrap();
        let mut expected = ControllerConfig::default();
        expected.evidence.min_gas_excess_v = 0.3;
        expected.candidate.on_free_floor = true;
        expected.confirm.refinements = 6;
        assert_eq!(ours, expected);
    }

    #[test]
    fn the_defaults_are_the_papers_where_it_gives_them() {
        let c = ControllerConfig::default();
        assert_eq!(c.evidence.tau_species, 0.485);
        assert_eq!(c.evidence.tau_direction, 0.425);
        assert_eq!(c.evidence.decay, 0.985);
        assert_eq!((c.confirm.min_valid, c.confirm.min_share), (4, 0.60));
        let parsed: ControllerConfig = toml::from_str("[confirm]\nrange_m = 0.5\n").unwrap();
        assert_eq!(parsed.confirm.range_m, 0.5);
        assert_eq!(parsed.evidence, EvidenceConfig::default());
        assert!(toml::from_str::<ControllerConfig>("[verify]\nturns = 3\n").is_err());
    }
}
