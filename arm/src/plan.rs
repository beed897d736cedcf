//! Waypoint plans: where the dish goes, in which order, and by which moves.
//!
//! Generators turn a request into reachable, collision-free waypoints (level dish, within joint
//! limits, clear of the testbed, the arrays and the base): `list` (explicit `bed` points; every
//! bad one is reported), `grid` (a lattice over the testbed; points that fail are skipped and
//! counted), and `stratified` (seeded: balances coverage cells the caller defines, such as each
//! array's bins and distance band). [`Planner::sequence`] then orders them to keep joint travel
//! short (nearest neighbour, then 2-opt on move time, from and back to the park pose) and routes
//! every leg: straight in joint space when that path is clear, otherwise up to a transit height
//! above every keep-out box, across, and down.

use crate::balance::{Candidate, Pool, Tally};
use crate::clearance::{Collision, Workcell};
use crate::ik::Unreachable;
use crate::model::{ArmModel, Joints};
use crate::motion::{MotionLimits, Move};
use crate::rig::Rig;
use crate::{ArmError, PlanFailure, Result, RouteTarget};
use k::nalgebra::{Isometry3, Point3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;

/// A reachable, collision-free dish position and the joints that hold it there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Waypoint {
    /// Dish centre in `bed` (m).
    pub p_in_bed_m: [f64; 3],
    /// Arm joints (rad).
    pub joints: Joints,
}

/// An ordered, routed waypoint sequence from the park pose and back.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// The waypoints, in visiting order.
    pub waypoints: Vec<Waypoint>,
    /// `legs[i]` are the moves that reach waypoint `i` from the previous one (or from park);
    /// the last leg returns to park.
    pub legs: Vec<Vec<Move>>,
}

impl Plan {
    /// Time spent moving along leg `i` (s).
    pub fn leg_duration_s(&self, i: usize) -> f64 {
        self.legs
            .get(i)
            .map_or(0.0, |l| l.iter().map(|m| m.duration_s).sum())
    }

    /// Total time spent moving (s).
    pub fn total_move_s(&self) -> f64 {
        (0..self.legs.len()).map(|i| self.leg_duration_s(i)).sum()
    }
}

/// What a grid generator kept and why it skipped the rest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GridOutcome {
    /// The kept waypoints.
    pub waypoints: Vec<Waypoint>,
    /// Skipped lattice points by reason.
    pub skipped: BTreeMap<String, usize>,
}

/// What the stratified generator drew.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StratifiedOutcome {
    /// The chosen waypoints (not yet ordered).
    pub waypoints: Vec<Waypoint>,
    /// For each cell, whether any reachable, collision-free candidate filled it: cells that are
    /// `false` cannot be covered with this rig.
    pub reachable_cells: Vec<bool>,
    /// Number of candidates drawn into the pool.
    pub pool_size: usize,
}

/// Most waypoints one stratified draw may ask for: its candidate pool grows with the count, and a
/// thousand waypoints is already hours of dwelling.
pub const MAX_STRATIFIED: usize = 1000;
/// Most candidates one pool holds (a campaign's pool serves all its trials).
pub const MAX_POOL: usize = 100_000;
/// Most dish heights one grid may stack.
pub const MAX_GRID_HEIGHTS: usize = 50;
/// Most lattice points one grid may try (each is an IK solve and a collision check).
pub const MAX_GRID_POINTS: usize = 20_000;
/// Smallest distance between two stratified waypoints (m).
const MIN_SEPARATION_M: f64 = 0.04;
/// Horizontal radius band about the waist axis from which candidates are drawn (m).
const CANDIDATE_RADIUS_M: (f64, f64) = (0.12, 0.65);
/// Radius of the transit circle about the waist axis, inside the ring of arrays (m).
const TRANSIT_RADIUS_M: f64 = 0.2;
/// Extra height of the transit level above the keep-out boxes and their clearance (m).
const TRANSIT_MARGIN_M: f64 = 0.02;

/// The arm in its workcell: kinematics, clearance, timing, and the park pose.
#[derive(Debug)]
pub struct Planner {
    model: ArmModel,
    cell: Workcell,
    limits: MotionLimits,
    park: Joints,
    base_from_bed: Isometry3<f64>,
    transit_z_m: f64,
    testbed_m: [f64; 3],
}

impl Planner {
    /// A planner for `rig`.
    pub fn new(rig: &Rig) -> Result<Self> {
        let model = ArmModel::wx200(rig.tool_offset_m)?;
        let limits = MotionLimits::from_urdf(
            model.limits(),
            rig.motion.velocity_fraction,
            rig.motion.accel_rad_s2,
            rig.motion.min_move_s,
        )?;
        let cell = Workcell::new(rig);
        let transit_z_m = cell.highest_keepout_m()
            + rig.clearance.array_m
            + rig.dish.height_m / 2.0
            + TRANSIT_MARGIN_M;
        Ok(Self {
            base_from_bed: cell.bed_from_base().inverse(),
            model,
            cell,
            limits,
            park: rig.park.joints,
            transit_z_m,
            testbed_m: rig.testbed_m,
        })
    }

    /// The park pose.
    pub fn park(&self) -> Joints {
        self.park
    }

    /// The motion limits moves are timed with.
    pub fn limits(&self) -> &MotionLimits {
        &self.limits
    }

    /// The arm model.
    pub fn model(&mut self) -> &mut ArmModel {
        &mut self.model
    }

    /// The workcell.
    pub fn workcell(&self) -> &Workcell {
        &self.cell
    }

    /// Height of the transit level in `bed` (m).
    pub fn transit_z_m(&self) -> f64 {
        self.transit_z_m
    }

    /// A `bed` point in the arm base frame.
    pub fn base_from_bed(&self, p_in_bed: [f64; 3]) -> Point3<f64> {
        self.base_from_bed * Point3::from(p_in_bed)
    }

    /// The dish centre in `bed` for `q` (forward kinematics only).
    pub fn dish_at(&mut self, q: &Joints) -> Result<[f64; 3]> {
        let fk = self.model.fk(q)?;
        let p = self.cell.bed_from_base() * Point3::from(fk.base_from_dish.translation.vector);
        Ok([p.x, p.y, p.z])
    }

    /// The dish centre in `bed` for `q`, and whether the pose is clear.
    pub fn dish_in_bed(
        &mut self,
        q: &Joints,
    ) -> Result<([f64; 3], std::result::Result<(), Collision>)> {
        let fk = self.model.fk(q)?;
        let p = self.cell.bed_from_base() * Point3::from(fk.base_from_dish.translation.vector);
        Ok(([p.x, p.y, p.z], self.cell.check_pose(&fk)))
    }

    /// Joints that hold a level dish at `p_in_bed` clear of everything, nearest to `reference`.
    pub fn reach(
        &mut self,
        p_in_bed: [f64; 3],
        reference: &Joints,
    ) -> std::result::Result<Joints, Unreachable> {
        let p = self.base_from_bed(p_in_bed);
        let solutions = self.model.ik_all(&p, reference)?;
        let mut first_collision = None;
        for q in solutions {
            // Every IK solution passed its own FK check, so it is within limits.
            self.model.chain.set_joint_positions_unchecked(&q.0);
            match self.cell.check_pose(&self.model.read_fk()) {
                Ok(()) => return Ok(q),
                Err(c) => {
                    first_collision.get_or_insert(c);
                }
            }
        }
        Err(first_collision.map_or(
            Unreachable::NotConverged { error_m: f64::NAN },
            Unreachable::Collision,
        ))
    }

    /// Times the move `from -> to`.
    pub fn timed(&self, from: Joints, to: Joints) -> Result<Move> {
        Move::plan(from, to, &self.limits)
    }

    fn clear_move(&mut self, from: Joints, to: Joints) -> std::result::Result<Move, Unreachable> {
        let mv = self
            .timed(from, to)
            .map_err(|_| Unreachable::NotConverged { error_m: f64::NAN })?;
        self.cell
            .check_move(&mut self.model, &mv)
            .map_err(Unreachable::Collision)?;
        Ok(mv)
    }

    /// The dish straight above `q`'s dish position at the transit height, and the point of the
    /// transit circle (at [`TRANSIT_RADIUS_M`] from the waist axis) in the same direction.
    fn transit_of(&mut self, q: &Joints) -> std::result::Result<(Joints, Joints), Unreachable> {
        let fk = self.model.fk(q).map_err(|_| Unreachable::NonFinite)?;
        let p = self.cell.bed_from_base() * Point3::from(fk.base_from_dish.translation.vector);
        let up = self.reach([p.x, p.y, self.transit_z_m], q)?;
        let b = self.cell.bed_from_base().translation.vector;
        let (dx, dy) = (p.x - b.x, p.y - b.y);
        let r = dx.hypot(dy).max(1e-9);
        let k = TRANSIT_RADIUS_M / r;
        let circle = self.reach([b.x + k * dx, b.y + k * dy, self.transit_z_m], &up)?;
        Ok((up, circle))
    }

    /// Moves through `stops`, each leg checked, skipping legs that do not move.
    fn clear_chain(&mut self, stops: &[Joints]) -> std::result::Result<Vec<Move>, Unreachable> {
        let mut moves = Vec::with_capacity(stops.len());
        for pair in stops.windows(2) {
            if pair[0].max_abs_diff(&pair[1]) > 1e-9 {
                moves.push(self.clear_move(pair[0], pair[1])?);
            }
        }
        Ok(moves)
    }

    /// Whether the dish can come down from the transit circle onto `q`: out to above it at the
    /// transit height, then down.
    fn descends_clear(&mut self, q: &Joints) -> bool {
        self.transit_of(q)
            .is_ok_and(|(up, circle)| self.clear_chain(&[circle, up, *q]).is_ok())
    }

    /// Collision-free moves from `from` to `to`: one straight joint move if its path is clear,
    /// else up to the transit height, in to the transit circle, round it, out and down.
    pub fn route(
        &mut self,
        from: Joints,
        to: Joints,
    ) -> std::result::Result<Vec<Move>, Unreachable> {
        let direct = match self.clear_move(from, to) {
            Ok(mv) => return Ok(vec![mv]),
            Err(e) => e,
        };
        let via = (|| {
            let (up_a, circle_a) = self.transit_of(&from)?;
            let (up_b, circle_b) = self.transit_of(&to)?;
            self.clear_chain(&[from, up_a, circle_a, circle_b, up_b, to])
        })();
        // Report the direct path's problem: it is the one a user would picture.
        via.map_err(|_: Unreachable| direct)
    }

    /// Explicit waypoints. Every point that cannot be reached is reported, with its index.
    pub fn list(
        &mut self,
        points: &[[f64; 3]],
    ) -> std::result::Result<Vec<Waypoint>, Vec<(usize, Unreachable)>> {
        let mut out = Vec::with_capacity(points.len());
        let mut bad = Vec::new();
        for (i, &p) in points.iter().enumerate() {
            match self.reach(p, &Joints::HOME) {
                Ok(q) => {
                    out.push(Waypoint {
                        p_in_bed_m: p,
                        joints: q,
                    });
                }
                Err(e) => bad.push((i, e)),
            }
        }
        if bad.is_empty() { Ok(out) } else { Err(bad) }
    }

    /// A lattice over the testbed interior, `spacing_m` apart in x and y, at each of `heights_m`;
    /// points the arm cannot hold clear are skipped and counted by reason.
    pub fn grid(&mut self, spacing_m: f64, heights_m: &[f64]) -> Result<GridOutcome> {
        if !(spacing_m.is_finite() && spacing_m >= 0.01) {
            return Err(ArmError::InvalidValue {
                field: "spacing_m".into(),
                reason: format!("must be at least 0.01 m, got {spacing_m}"),
            });
        }
        if !(1..=MAX_GRID_HEIGHTS).contains(&heights_m.len()) {
            return Err(ArmError::InvalidValue {
                field: "heights_m".into(),
                reason: format!(
                    "must list 1 to {MAX_GRID_HEIGHTS} heights, got {}",
                    heights_m.len()
                ),
            });
        }
        let n = |len: f64| (len / spacing_m).floor() as usize;
        let (nx, ny) = (n(self.testbed_m[0]), n(self.testbed_m[1]));
        let points = nx.saturating_sub(1) * ny.saturating_sub(1) * heights_m.len();
        if points > MAX_GRID_POINTS {
            return Err(ArmError::InvalidValue {
                field: "spacing_m".into(),
                reason: format!(
                    "{spacing_m} m over {} heights makes {points} lattice points, more than {MAX_GRID_POINTS}: space them wider",
                    heights_m.len()
                ),
            });
        }
        let mut waypoints = Vec::new();
        let mut skipped = BTreeMap::new();
        for &z in heights_m {
            for i in 1..nx.max(1) {
                for j in 1..ny.max(1) {
                    let p = [i as f64 * spacing_m, j as f64 * spacing_m, z];
                    match self.reach(p, &Joints::HOME) {
                        Ok(q) => waypoints.push(Waypoint {
                            p_in_bed_m: p,
                            joints: q,
                        }),
                        Err(e) => {
                            let key = match e {
                                Unreachable::Collision(c) => {
                                    format!("collision with {}", c.obstacle)
                                }
                                Unreachable::OutOfReach { .. } => "out of reach".into(),
                                Unreachable::JointLimit { joint, .. } => format!("{joint} limit"),
                                other => other.to_string(),
                            };
                            *skipped.entry(key).or_insert(0) += 1;
                        }
                    }
                }
            }
        }
        Ok(GridOutcome { waypoints, skipped })
    }

    /// Draws `count` waypoints so the cells named by `cells_of` (a `bed` point -> the indices of
    /// the cells it fills) are covered as evenly as the geometry allows, each cell `c` relative
    /// to its wanted fill `targets[c]`: a [`Planner::candidate_pool`] for `count` waypoints, and
    /// one [`Planner::draw`] from it.
    pub fn stratified(
        &mut self,
        count: usize,
        seed: u64,
        targets: &[f64],
        cells_of: impl Fn([f64; 3], &mut Vec<usize>),
    ) -> Result<StratifiedOutcome> {
        check_count(count)?;
        let mut pool = self.candidate_pool(count, targets.len(), seed, cells_of);
        let mut counts = vec![0; targets.len()];
        let waypoints = self.draw(
            &mut pool,
            count,
            &mut [Tally {
                counts: &mut counts,
                targets,
            }],
        )?;
        Ok(StratifiedOutcome {
            waypoints,
            reachable_cells: pool.reachable_cells().to_vec(),
            pool_size: pool.len(),
        })
    }

    /// A seeded pool of reachable, collision-free candidates for `waypoints` waypoints in all
    /// (25 per waypoint, at least 3000 and at most [`MAX_POOL`]), drawn uniformly over the arm's
    /// workspace, with the cells (of `cell_count`) `cells_of` says each fills; points that fill
    /// none are not kept. The seed sets the candidates and the pool's tie-breaks.
    pub fn candidate_pool(
        &mut self,
        waypoints: usize,
        cell_count: usize,
        seed: u64,
        cells_of: impl Fn([f64; 3], &mut Vec<usize>),
    ) -> Pool {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pool_target = waypoints.saturating_mul(25).clamp(3000, MAX_POOL);
        let mut pool = Vec::with_capacity(pool_target);
        let mut scratch = Vec::new();
        let z_hi = self.testbed_m[2];
        let base = self.cell.bed_from_base().translation.vector;
        let (r0, r1) = CANDIDATE_RADIUS_M;
        for _ in 0..pool_target * 40 {
            if pool.len() >= pool_target {
                break;
            }
            let r = rng.random_range(r0 * r0..r1 * r1).sqrt();
            let a = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let z = rng.random_range(0.0..z_hi);
            let p = [base.x + r * a.cos(), base.y + r * a.sin(), z];
            scratch.clear();
            cells_of(p, &mut scratch);
            if scratch.is_empty() {
                continue;
            }
            if let Ok(q) = self.reach(p, &Joints::HOME) {
                pool.push(Candidate {
                    waypoint: Waypoint {
                        p_in_bed_m: p,
                        joints: q,
                    },
                    cells: scratch.clone(),
                });
            }
        }
        Pool::new(pool, cell_count, &mut rng)
    }

    /// Draws `count` (1 to [`MAX_STRATIFIED`]) waypoints from `pool`, [`MIN_SEPARATION_M`]
    /// (0.04 m) apart and each with a clear way down from the transit height (so any leg can
    /// fall back on it), balancing the cells by `tallies` ([`Pool::draw`]).
    pub fn draw(
        &mut self,
        pool: &mut Pool,
        count: usize,
        tallies: &mut [Tally<'_>],
    ) -> Result<Vec<Waypoint>> {
        check_count(count)?;
        let chosen = pool.draw(count, tallies, MIN_SEPARATION_M, |w| {
            self.descends_clear(&w.joints)
        });
        if chosen.len() < count {
            return Err(ArmError::Plan(PlanFailure::TooFewWaypoints {
                placed: chosen.len(),
                requested: count,
                min_separation_m: MIN_SEPARATION_M,
                pool_size: pool.len(),
            }));
        }
        Ok(chosen)
    }

    /// Orders `waypoints` for short joint travel and routes every leg, from park and back.
    pub fn sequence(&mut self, waypoints: Vec<Waypoint>) -> Result<Plan> {
        let order = self.order(&waypoints)?;
        let waypoints: Vec<Waypoint> = order.iter().map(|&i| waypoints[i]).collect();
        let mut legs = Vec::with_capacity(waypoints.len() + 1);
        let mut at = self.park;
        let stops = waypoints
            .iter()
            .map(|w| (Some(w), w.joints))
            .chain(std::iter::once((None, self.park)));
        for (i, (wp, to)) in stops.enumerate() {
            let leg = self.route(at, to).map_err(|cause| {
                let target = wp.map_or(RouteTarget::Park, |w| RouteTarget::Waypoint {
                    index: i,
                    p_in_bed_m: w.p_in_bed_m,
                });
                ArmError::Plan(PlanFailure::NoRoute { target, cause })
            })?;
            legs.push(leg);
            at = to;
        }
        Ok(Plan { waypoints, legs })
    }

    /// Nearest neighbour from park by move time, then 2-opt with the ends pinned at park.
    fn order(&self, waypoints: &[Waypoint]) -> Result<Vec<usize>> {
        let n = waypoints.len();
        // Node 0 is park; node k + 1 is waypoint k.
        let joints: Vec<Joints> = std::iter::once(self.park)
            .chain(waypoints.iter().map(|w| w.joints))
            .collect();
        let mut cost = vec![0.0; (n + 1) * (n + 1)];
        for a in 0..=n {
            for b in (a + 1)..=n {
                let t = self.timed(joints[a], joints[b])?.duration_s;
                cost[a * (n + 1) + b] = t;
                cost[b * (n + 1) + a] = t;
            }
        }
        let c = |a: usize, b: usize| cost[a * (n + 1) + b];
        let mut tour = Vec::with_capacity(n + 2);
        tour.push(0);
        let mut left: Vec<usize> = (1..=n).collect();
        while !left.is_empty() {
            let at = tour[tour.len() - 1];
            let (k, _) = left
                .iter()
                .enumerate()
                .fold((0, f64::INFINITY), |best, (k, &b)| {
                    if c(at, b) < best.1 {
                        (k, c(at, b))
                    } else {
                        best
                    }
                });
            tour.push(left.swap_remove(k));
        }
        tour.push(0);
        // 2-opt: reverse tour[i..=j] while that shortens the tour.
        for _pass in 0..20 {
            let mut improved = false;
            for i in 1..tour.len() - 2 {
                for j in (i + 1)..tour.len() - 1 {
                    let before = c(tour[i - 1], tour[i]) + c(tour[j], tour[j + 1]);
                    let after = c(tour[i - 1], tour[j]) + c(tour[i], tour[j + 1]);
                    if after < before - 1e-9 {
                        tour[i..=j].reverse();
                        improved = true;
                    }
                }
            }
            if !improved {
                break;
            }
        }
        Ok(tour[1..tour.len() - 1].iter().map(|&k| k - 1).collect())
    }
}

fn check_count(count: usize) -> Result<()> {
    if (1..=MAX_STRATIFIED).contains(&count) {
        Ok(())
    } else {
        Err(ArmError::InvalidValue {
            field: "count".into(),
            reason: format!("must be 1 to {MAX_STRATIFIED}, got {count}"),
        })
    }
}
