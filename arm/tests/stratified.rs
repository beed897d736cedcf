//! The example rig's stratified plan: coverage of every array's bins and band, and an
//! independent re-check that every waypoint and every move is clear.

// Test helpers may panic: a failed fixture is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_arm::{Planner, Rig, Workcell};
use scensory_labeling::{ArrayPose, BedBins, Coverage, DirectionBin, LabelRules, PointLabel, Vec3};

const RIG: &str = include_str!("../../examples/rig.toml");

fn coverage(rig: &Rig) -> Coverage {
    let arrays = rig
        .arrays
        .iter()
        .map(|m| ArrayPose::new(m.id, Vec3::from_array(m.position_m), m.yaw_rad))
        .collect();
    Coverage::for_planning(arrays, BedBins::testbed_centre(rig.testbed_m))
}

#[test]
fn forty_stratified_waypoints_cover_every_bin_of_every_array() {
    let rig = Rig::from_toml(RIG).unwrap();
    let cov = coverage(&rig);
    let mut planner = Planner::new(&rig).unwrap();
    let out = planner
        .stratified(40, 7, &cov.targets(40), |p, c| {
            cov.cells(Vec3::from_array(p), c)
        })
        .unwrap();
    // Every bin of every array can be reached on the example rig.
    for (ai, a) in cov.arrays().iter().enumerate() {
        for bin in DirectionBin::ALL {
            assert!(
                out.reachable_cells[cov.bin_cell(ai, bin)],
                "array {} {bin:?}",
                a.id
            );
        }
    }
    let plan = planner.sequence(out.waypoints).unwrap();
    assert_eq!(plan.waypoints.len(), 40);

    let rules = LabelRules::default();
    for a in cov.arrays() {
        let mut bins = [0usize; 4];
        for w in &plan.waypoints {
            let l = PointLabel::new(a, Vec3::from_array(w.p_in_bed_m), &rules);
            if let Some(b) = l.usable_bin() {
                assert!(rules.distance_band.contains(l.distance_m));
                bins[usize::from(b.index())] += 1;
            }
        }
        for (b, n) in bins.iter().enumerate() {
            assert!(
                *n >= 4,
                "array {} bin {b}: {n} of 40 usable waypoints",
                a.id
            );
        }
    }

    // Re-check every pose and every move with a fresh workcell.
    let cell = Workcell::new(&rig);
    let mut check = Planner::new(&rig).unwrap();
    for w in &plan.waypoints {
        let fk = check.model().fk(&w.joints).unwrap();
        cell.check_pose(&fk).unwrap();
    }
    assert_eq!(plan.legs.len(), 41);
    for leg in &plan.legs {
        for mv in leg {
            cell.check_move(check.model(), mv).unwrap();
        }
    }
    // Legs chain from park through the waypoints back to park.
    let ends: Vec<_> = plan.legs.iter().map(|l| l.last().unwrap().to).collect();
    for (w, end) in plan.waypoints.iter().zip(&ends) {
        assert_eq!(w.joints, *end);
    }
    assert_eq!(*ends.last().unwrap(), planner.park());
}

#[test]
fn same_seed_same_plan_other_seed_other_plan() {
    let rig = Rig::from_toml(RIG).unwrap();
    let cov = coverage(&rig);
    let draw = |seed| {
        let mut planner = Planner::new(&rig).unwrap();
        planner
            .stratified(12, seed, &cov.targets(12), |p, c| {
                cov.cells(Vec3::from_array(p), c)
            })
            .unwrap()
            .waypoints
    };
    assert_eq!(draw(3), draw(3));
    assert_ne!(draw(3), draw(4));
}

#[test]
fn list_reports_every_bad_point() {
    let rig = Rig::from_toml(RIG).unwrap();
    let mut planner = Planner::new(&rig).unwrap();
    // 0: fine; 1: beyond reach; 2: inside array 0's keep-out box; 3: fine.
    let bad = planner
        .list(&[
            [0.95, 0.55, 0.25],
            [1.45, 0.9, 0.2],
            [1.15, 0.5, 0.2],
            [0.6, 0.45, 0.3],
        ])
        .unwrap_err();
    let idx: Vec<usize> = bad.iter().map(|(i, _)| *i).collect();
    assert_eq!(idx, vec![1, 2]);
    assert!(bad[1].1.to_string().contains("array 0"), "{}", bad[1].1);
}
