//! Planning throughput on the example rig: IK solves per second (level dish, seeded reachable
//! targets), the time to draw, order and route 1000 stratified waypoints, and the time
//! `scensory plan examples/campaign.toml` spends planning the default 50-trial campaign
//! (budget: 3 s).
//!
//! Run: `cargo bench --bench planning`

use scensory_arm::nalgebra::Point3;
use scensory_arm::{ArmModel, Joints, Planner, Rig};
use scensory_collector::campaign::{Campaign, plan};
use scensory_labeling::{ArrayPose, BedBins, Coverage, Vec3};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const RIG: &str = include_str!("../examples/rig.toml");

/// What `plan` budgets for the default campaign.
const PLAN_BUDGET_S: f64 = 3.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rig = Rig::from_toml(RIG)?;

    // Reachable targets: FK of random level poses within the joint limits.
    let mut arm = ArmModel::wx200(rig.tool_offset_m)?;
    let limits = *arm.limits();
    let mut rng = ChaCha8Rng::seed_from_u64(860);
    let mut targets = Vec::new();
    while targets.len() < 20_000 {
        let mut q = [0.0; 5];
        for (v, l) in q.iter_mut().zip(&limits).take(3) {
            *v = rng.random_range(l.lower_rad..l.upper_rad);
        }
        q[3] = -(q[1] + q[2]);
        if limits[3].contains(q[3]) {
            let t = arm.fk(&Joints(q))?.base_from_dish.translation.vector;
            targets.push(Point3::from(t));
        }
    }
    let start = Instant::now();
    let mut solved = 0usize;
    for t in &targets {
        if arm.ik(t, &Joints::HOME).is_ok() {
            solved += 1;
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "ik: {} targets in {:.3} s = {:.0} solves/s ({} solved)",
        targets.len(),
        secs,
        targets.len() as f64 / secs,
        solved
    );

    let arrays = rig
        .arrays
        .iter()
        .map(|m| ArrayPose::new(m.id, Vec3::from_array(m.position_m), m.yaw_rad))
        .collect();
    let cov = Coverage::for_planning(arrays, BedBins::testbed_centre(rig.testbed_m));
    for count in [40, 1000] {
        let mut planner = Planner::new(&rig)?;
        let start = Instant::now();
        let drawn = planner.stratified(count, 7, &cov.targets(count), |p, c| {
            cov.cells(Vec3::from_array(p), c)
        })?;
        let drawn_s = start.elapsed().as_secs_f64();
        let plan = planner.sequence(drawn.waypoints)?;
        let total_s = start.elapsed().as_secs_f64();
        println!(
            "stratified {count}: drawn in {drawn_s:.2} s (pool {}), ordered and routed in {:.2} s, \
             total {total_s:.2} s; {:.0} s of arm motion",
            drawn.pool_size,
            total_s - drawn_s,
            plan.total_move_s()
        );
    }

    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/campaign.toml");
    let campaign = Campaign::load(&file)?;
    let start = Instant::now();
    let planned = plan(&campaign)?;
    let secs = start.elapsed().as_secs_f64();
    println!(
        "plan examples/campaign.toml: {} trials, {} waypoints in {secs:.2} s (budget {PLAN_BUDGET_S} s: {})",
        planned.trials.len(),
        planned.coverage.campaign.waypoints,
        if secs <= PLAN_BUDGET_S {
            "met"
        } else {
            "NOT met"
        }
    );
    Ok(())
}
