//! What every trial presents (`[trial]`): the waypoint generator, the dwell range, the move
//! timing and the gap policy: the raw table, the typed [`TrialTemplate`] and [`Generator`], and
//! their checks (the `list` generator's points are checked for reach here, since they are the
//! same every trial).

use super::checks::Checks;
use scensory_arm::rig::MotionSettings;
use scensory_arm::{MAX_GRID_HEIGHTS, Planner, Rig};
use serde::{Deserialize, Serialize};

/// Default dwell range per waypoint (s), DESIGN section 5.
const DWELL_S: [f64; 2] = [10.0, 20.0];

/// Longest dwell a waypoint may have (s).
const MAX_DWELL_S: f64 = 600.0;

/// Default waypoints per trial.
const WAYPOINTS: usize = 6;

/// Most waypoints per trial (hours of dwelling already).
const MAX_WAYPOINTS: usize = 120;

/// Default grid spacing (m) and heights (m).
const GRID_SPACING_M: f64 = 0.1;

const GRID_HEIGHTS_M: [f64; 1] = [0.2];

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
enum GeneratorKind {
    #[default]
    Stratified,
    Grid,
    List,
}

impl GeneratorKind {
    fn name(self) -> &'static str {
        match self {
            GeneratorKind::Stratified => "stratified",
            GeneratorKind::Grid => "grid",
            GeneratorKind::List => "list",
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTrial {
    generator: Option<GeneratorKind>,
    waypoints: Option<usize>,
    dwell_s: Option<[f64; 2]>,
    pub(super) seed: Option<u64>,
    spacing_m: Option<f64>,
    heights_m: Option<Vec<f64>>,
    points: Option<Vec<RawPoint>>,
    velocity_fraction: Option<f64>,
    accel_rad_s2: Option<f64>,
    min_move_s: Option<f64>,
    pub(super) max_link_loss_s: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPoint {
    p_in_bed_m: [f64; 3],
    dwell_s: Option<f64>,
}

/// One explicit waypoint of the `list` generator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ListPoint {
    /// Dish centre in `bed` (m).
    pub p_in_bed_m: [f64; 3],
    /// Dwell here (s); `None` draws one from `trial.dwell_s`.
    pub dwell_s: Option<f64>,
}

/// Where each trial's waypoints come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "generator", rename_all = "snake_case")]
pub enum Generator {
    /// Seeded per trial, balancing every array's bins and distance band.
    Stratified {
        /// Waypoints per trial.
        waypoints: usize,
    },
    /// A seeded subset per trial of the reachable points of a lattice.
    Grid {
        /// Waypoints per trial.
        waypoints: usize,
        /// Lattice spacing in x and y (m).
        spacing_m: f64,
        /// Lattice heights (m).
        heights_m: Vec<f64>,
    },
    /// The same explicit points every trial.
    List {
        /// The points.
        points: Vec<ListPoint>,
    },
}

impl Generator {
    /// The generator's name in the file.
    pub fn name(&self) -> &'static str {
        match self {
            Generator::Stratified { .. } => "stratified",
            Generator::Grid { .. } => "grid",
            Generator::List { .. } => "list",
        }
    }

    /// Waypoints per trial.
    pub fn waypoints(&self) -> usize {
        match self {
            Generator::Stratified { waypoints } | Generator::Grid { waypoints, .. } => *waypoints,
            Generator::List { points } => points.len(),
        }
    }
}

/// What every trial presents.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialTemplate {
    /// Waypoint generator.
    pub generator: Generator,
    /// Dwell range per waypoint (s), `[lo, hi]`; each dwell is a seeded uniform draw.
    pub dwell_s: [f64; 2],
    /// Seed of the waypoint and dwell draws: a stratified campaign's candidate pool derives
    /// from it, a trial's grid subset and dwells from its own seed (derived from this and its
    /// index).
    pub seed: u64,
    /// Move timing in effect (the rig's `[arm]` values with the trial's overrides).
    pub motion: MotionSettings,
    /// The gap policy: an array link down longer than this (s) stops the trial as a device
    /// fault (rerun on resume). `None`: the gap is recorded and the trial goes on.
    pub max_link_loss_s: Option<f64>,
}

pub(super) fn check_trial(
    c: &mut Checks,
    raw: &RawTrial,
    rig: Option<&Rig>,
) -> (Generator, [f64; 2]) {
    let dwell = raw.dwell_s.unwrap_or(DWELL_S);
    let [lo, hi] = dwell;
    let dwell_ok = lo.is_finite() && hi.is_finite() && 1.0 <= lo && lo <= hi && hi <= MAX_DWELL_S;
    if !dwell_ok {
        c.add(
            "trial.dwell_s",
            format!("must be 1 <= lo <= hi <= {MAX_DWELL_S} s, got [{lo}, {hi}]"),
        );
    }
    let kind = raw.generator.unwrap_or_default();
    let only = |c: &mut Checks, field: &str, given: bool, owner: &str| {
        if given {
            c.add(
                format!("trial.{field}"),
                format!(
                    "is only used by the {owner} generator, not by `{}`",
                    kind.name()
                ),
            );
        }
    };
    let count = |c: &mut Checks| {
        let n = raw.waypoints.unwrap_or(WAYPOINTS);
        if !(1..=MAX_WAYPOINTS).contains(&n) {
            c.add(
                "trial.waypoints",
                format!("must be 1 to {MAX_WAYPOINTS}, got {n}"),
            );
        }
        n
    };
    let generator = match kind {
        GeneratorKind::Stratified => {
            only(c, "spacing_m", raw.spacing_m.is_some(), "grid");
            only(c, "heights_m", raw.heights_m.is_some(), "grid");
            only(c, "points", raw.points.is_some(), "list");
            Generator::Stratified {
                waypoints: count(c),
            }
        }
        GeneratorKind::Grid => {
            only(c, "points", raw.points.is_some(), "list");
            let waypoints = count(c);
            let spacing_m = raw.spacing_m.unwrap_or(GRID_SPACING_M);
            if !(spacing_m.is_finite() && spacing_m >= 0.01) {
                c.add(
                    "trial.spacing_m",
                    format!("must be at least 0.01 m, got {spacing_m}"),
                );
            }
            let heights_m = raw
                .heights_m
                .clone()
                .unwrap_or_else(|| GRID_HEIGHTS_M.to_vec());
            if !(1..=MAX_GRID_HEIGHTS).contains(&heights_m.len()) {
                c.add(
                    "trial.heights_m",
                    format!(
                        "must list 1 to {} heights, got {}",
                        MAX_GRID_HEIGHTS,
                        heights_m.len()
                    ),
                );
            }
            let top = rig.map_or(f64::INFINITY, |r| r.testbed_m[2]);
            for (i, z) in heights_m.iter().enumerate() {
                if !(z.is_finite() && *z > 0.0 && *z < top) {
                    c.add(
                        format!("trial.heights_m[{i}]"),
                        format!("must be above the floor and below the ceiling ({top} m), got {z}"),
                    );
                }
            }
            Generator::Grid {
                waypoints,
                spacing_m,
                heights_m,
            }
        }
        GeneratorKind::List => {
            if raw.waypoints.is_some() {
                c.add(
                    "trial.waypoints",
                    "the list generator visits every point of trial.points: leave waypoints out",
                );
            }
            only(c, "spacing_m", raw.spacing_m.is_some(), "grid");
            only(c, "heights_m", raw.heights_m.is_some(), "grid");
            let raw_points = raw.points.as_deref().unwrap_or_default();
            if raw_points.is_empty() {
                c.add(
                    "trial.points",
                    "the list generator needs at least one point",
                );
            }
            let mut points = Vec::with_capacity(raw_points.len());
            for (i, p) in raw_points.iter().enumerate() {
                let f = format!("trial.points[{i}]");
                // `bed` starts at a floor corner, so a point with a coordinate below zero is
                // outside every testbed; with the rig at hand its size bounds the rest.
                let size = rig.map_or([f64::INFINITY; 3], |r| r.testbed_m);
                let inside = p
                    .p_in_bed_m
                    .iter()
                    .zip(size)
                    .all(|(v, s)| v.is_finite() && *v >= 0.0 && *v <= s);
                if !inside {
                    let bound = rig.map_or("every coordinate at least 0".to_string(), |r| {
                        format!("within [0, 0, 0]..{:?} m", r.testbed_m)
                    });
                    c.add(
                        format!("{f}.p_in_bed_m"),
                        format!("{:?} is outside the testbed ({bound})", p.p_in_bed_m),
                    );
                }
                if let (Some(d), true) = (p.dwell_s, dwell_ok)
                    && !(d.is_finite() && lo <= d && d <= hi)
                {
                    c.add(
                        format!("{f}.dwell_s"),
                        format!("{d} s is outside trial.dwell_s [{lo}, {hi}]"),
                    );
                }
                points.push(ListPoint {
                    p_in_bed_m: p.p_in_bed_m,
                    dwell_s: p.dwell_s,
                });
            }
            if raw_points.len() > MAX_WAYPOINTS {
                c.add(
                    "trial.points",
                    format!("at most {MAX_WAYPOINTS} points, got {}", raw_points.len()),
                );
            }
            Generator::List { points }
        }
    };
    (generator, dwell)
}

/// The list generator's points are the same every trial, so they are checked here, with
/// everything else, rather than only when the campaign is planned.
pub(super) fn check_list_reach(
    c: &mut Checks,
    rig: &Rig,
    motion: MotionSettings,
    points: &[ListPoint],
) {
    let mut rig = rig.clone();
    rig.motion = motion;
    let mut planner = match Planner::new(&rig) {
        Ok(p) => p,
        Err(e) => {
            c.add(
                "campaign.rig",
                format!("the arm planner cannot use this rig: {e}"),
            );
            return;
        }
    };
    let p: Vec<[f64; 3]> = points.iter().map(|p| p.p_in_bed_m).collect();
    if let Err(bad) = planner.list(&p) {
        for (i, why) in bad {
            c.add(format!("trial.points[{i}]"), format!("unreachable: {why}"));
        }
    }
}

pub(super) fn check_motion(c: &mut Checks, raw: &RawTrial, rig: Option<&Rig>) -> MotionSettings {
    // The rig's values stand when the trial does not override them (placeholders while the rig
    // is missing: the campaign is refused then anyway).
    let base = rig.map_or(
        MotionSettings {
            velocity_fraction: 0.5,
            accel_rad_s2: 5.0,
            min_move_s: 1.0,
        },
        |r| r.motion,
    );
    let velocity_fraction = raw.velocity_fraction.unwrap_or(base.velocity_fraction);
    if !(velocity_fraction.is_finite() && velocity_fraction > 0.0 && velocity_fraction <= 1.0) {
        c.add(
            "trial.velocity_fraction",
            format!("must be in (0, 1], got {velocity_fraction}"),
        );
    }
    let accel_rad_s2 = match raw.accel_rad_s2 {
        Some(v) => c.positive("trial.accel_rad_s2", v),
        None => base.accel_rad_s2,
    };
    let min_move_s = match raw.min_move_s {
        Some(v) => c.non_negative("trial.min_move_s", v),
        None => base.min_move_s,
    };
    MotionSettings {
        velocity_fraction,
        accel_rad_s2,
        min_move_s,
    }
}
