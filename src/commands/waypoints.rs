//! `scensory waypoints`: generate, order and route waypoints, then show per array what each one
//! would be labelled and how evenly the bins and the distance band are covered.

use super::{array_poses, load_rig};
use crate::Outcome;
use crate::cli::{Generator, WaypointsArgs};
use crate::output::{json, xyz, xyz_signed};
use anyhow::{Context, Result};
use scensory_arm::Planner;
use scensory_labeling::{BedBins, Coverage, DirectionBin, LabelRules, PointLabel, Vec3};
use serde::Serialize;

#[derive(Serialize)]
struct ArrayView {
    id: u8,
    local_m: [f64; 3],
    bearing_rad: f64,
    /// Quadrant index 0..=3, `null` exactly on an axis.
    bin: Option<u8>,
    distance_m: f64,
    /// Survives the dataset's boundary filter and distance band.
    usable: bool,
}

#[derive(Serialize)]
struct WaypointOut {
    index: usize,
    p_in_bed_m: [f64; 3],
    joints_rad: [f64; 5],
    /// Time to move here from the previous waypoint (or the park pose), s.
    move_in_s: f64,
    /// Number of moves on the way here (1 = straight; more = via the transit circle).
    moves: usize,
    arrays: Vec<ArrayView>,
}

#[derive(Serialize)]
struct ArrayCoverage {
    id: u8,
    /// Usable waypoints per bin 0..=3.
    bins: [usize; 4],
    /// Bins no reachable, collision-free waypoint can fill on this rig (stratified only).
    unreachable_bins: Vec<u8>,
    /// Waypoints whose distance lies in the band.
    in_band: usize,
    /// Usable waypoints per equal slice of the band.
    band_slices: Vec<usize>,
    distance_min_m: f64,
    distance_max_m: f64,
}

#[derive(Serialize)]
struct WaypointsOut {
    generator: &'static str,
    seed: u64,
    count: usize,
    band_m: [f64; 2],
    boundary_deg: f64,
    waypoints: Vec<WaypointOut>,
    return_move_s: f64,
    total_move_s: f64,
    coverage: Vec<ArrayCoverage>,
    /// Waypoints per multi-array bin 0..=3 (about the testbed centre) that pass the boundary
    /// filter.
    testbed_bins: [usize; 4],
    /// Grid points skipped, by reason.
    #[serde(skip_serializing_if = "Option::is_none")]
    skipped: Option<std::collections::BTreeMap<String, usize>>,
}

pub fn run(args: WaypointsArgs) -> Result<Outcome> {
    let rig = load_rig(&args.rig)?;
    let mut planner = Planner::new(&rig)?;
    let dataset_rules = LabelRules::default();
    let coverage =
        Coverage::for_planning(array_poses(&rig), BedBins::testbed_centre(rig.testbed_m));

    let mut reachable_cells = None;
    let mut skipped = None;
    let (generator, waypoints) = match args.generator {
        Generator::Stratified => {
            let out = planner
                .stratified(
                    args.count,
                    args.seed,
                    &coverage.targets(args.count),
                    |p, cells| coverage.cells(Vec3::from_array(p), cells),
                )
                .context("stratified waypoints")?;
            reachable_cells = Some(out.reachable_cells);
            ("stratified", out.waypoints)
        }
        Generator::Grid => {
            let out = planner.grid(args.spacing, &args.heights)?;
            skipped = Some(out.skipped);
            ("grid", out.waypoints)
        }
        Generator::List => {
            if args.points.is_empty() {
                anyhow::bail!("--generator list needs at least one --point X,Y,Z");
            }
            match planner.list(&args.points) {
                Ok(w) => ("list", w),
                Err(bad) => {
                    for (i, reason) in &bad {
                        tell!("point {i} {}: {reason}", xyz(args.points[*i]));
                    }
                    tell!(
                        "{} of {} points cannot be reached",
                        bad.len(),
                        args.points.len()
                    );
                    return Ok(Outcome::Refused);
                }
            }
        }
    };
    if waypoints.is_empty() {
        anyhow::bail!("no reachable, collision-free waypoint was generated");
    }
    let plan = planner.sequence(waypoints)?;

    let views: Vec<WaypointOut> = plan
        .waypoints
        .iter()
        .enumerate()
        .map(|(i, w)| WaypointOut {
            index: i,
            p_in_bed_m: w.p_in_bed_m,
            joints_rad: w.joints.0,
            move_in_s: plan.leg_duration_s(i),
            moves: plan.legs.get(i).map_or(0, Vec::len),
            arrays: coverage
                .arrays()
                .iter()
                .map(|a| {
                    let l = PointLabel::new(a, Vec3::from_array(w.p_in_bed_m), &dataset_rules);
                    ArrayView {
                        id: a.id,
                        local_m: l.local.to_array(),
                        bearing_rad: l.bearing_rad,
                        bin: l.bin.map(DirectionBin::index),
                        distance_m: l.distance_m,
                        usable: l.usable_bin().is_some(),
                    }
                })
                .collect(),
        })
        .collect();

    let table: Vec<ArrayCoverage> = coverage
        .arrays()
        .iter()
        .enumerate()
        .map(|(ai, a)| {
            let mut bins = [0; 4];
            let mut slices = vec![0; coverage.distance_slices()];
            let (mut lo, mut hi, mut in_band) = (f64::INFINITY, 0.0f64, 0);
            for w in &views {
                let v = &w.arrays[ai];
                lo = lo.min(v.distance_m);
                hi = hi.max(v.distance_m);
                if dataset_rules.distance_band.contains(v.distance_m) {
                    in_band += 1;
                }
                if let (true, Some(b)) = (v.usable, v.bin) {
                    bins[usize::from(b)] += 1;
                    if let Some(s) = coverage.slice_of(v.distance_m) {
                        slices[s] += 1;
                    }
                }
            }
            let unreachable_bins = reachable_cells.as_ref().map_or(Vec::new(), |cells| {
                DirectionBin::ALL
                    .iter()
                    .filter(|b| {
                        !cells
                            .get(coverage.bin_cell(ai, **b))
                            .copied()
                            .unwrap_or(false)
                    })
                    .map(|b| b.index())
                    .collect()
            });
            ArrayCoverage {
                id: a.id,
                bins,
                unreachable_bins,
                in_band,
                band_slices: slices,
                distance_min_m: lo,
                distance_max_m: hi,
            }
        })
        .collect();

    let bed = BedBins::testbed_centre(rig.testbed_m);
    let mut testbed_bins = [0; 4];
    for w in &plan.waypoints {
        let bearing = bed.bearing_rad(Vec3::from_array(w.p_in_bed_m));
        if let Some(b) =
            DirectionBin::from_bearing(bearing).filter(|_| dataset_rules.passes_boundary(bearing))
        {
            testbed_bins[usize::from(b.index())] += 1;
        }
    }
    let n = views.len();
    let out = WaypointsOut {
        generator,
        seed: args.seed,
        count: n,
        band_m: [
            dataset_rules.distance_band.min_m,
            dataset_rules.distance_band.max_m,
        ],
        boundary_deg: dataset_rules.boundary_rad.to_degrees(),
        return_move_s: plan.leg_duration_s(n),
        total_move_s: plan.total_move_s(),
        waypoints: views,
        coverage: table,
        testbed_bins,
        skipped,
    };
    if args.json {
        json(&out)?;
    } else {
        print_text(&out)?;
    }
    Ok(Outcome::Done)
}

fn print_text(out: &WaypointsOut) -> std::io::Result<()> {
    say!(
        "{} waypoints ({}, seed {}), {:.1} s of motion in total",
        out.count,
        out.generator,
        out.seed,
        out.total_move_s
    )?;
    for w in &out.waypoints {
        let via = if w.moves > 1 { " via transit" } else { "" };
        say!(
            "\n#{:<3} bed {} m   move in {:.2} s{via}",
            w.index,
            xyz(w.p_in_bed_m),
            w.move_in_s
        )?;
        for a in &w.arrays {
            let bin = a
                .bin
                .and_then(DirectionBin::from_index)
                .map_or("on an axis".to_string(), |b| {
                    format!("bin {} {}", b.index(), b.name())
                });
            let note = if a.usable { "" } else { "  (filtered out)" };
            say!(
                "     array{}  local {}  bearing {:+7.1} deg  {:<17}  {:.3} m{note}",
                a.id,
                xyz_signed(a.local_m),
                a.bearing_rad.to_degrees(),
                bin,
                a.distance_m
            )?;
        }
    }
    say!("\nback to park: {:.2} s", out.return_move_s)?;
    say!(
        "\ncoverage (usable waypoints: bearing > {:.0} deg from the axes, distance in ({}, {}) m)",
        out.boundary_deg,
        out.band_m[0],
        out.band_m[1]
    )?;
    say!("  array   bin0   bin1   bin2   bin3   in band   distance range     band slices")?;
    let pct = |c: usize| 100.0 * c as f64 / out.count.max(1) as f64;
    for c in &out.coverage {
        let slices: Vec<String> = c.band_slices.iter().map(|s| s.to_string()).collect();
        say!(
            "  {:<5} {:>5.0}% {:>5.0}% {:>5.0}% {:>5.0}%   {:>5}     {:.3}-{:.3} m    {}",
            c.id,
            pct(c.bins[0]),
            pct(c.bins[1]),
            pct(c.bins[2]),
            pct(c.bins[3]),
            c.in_band,
            c.distance_min_m,
            c.distance_max_m,
            slices.join(" ")
        )?;
    }
    let t = out.testbed_bins;
    say!(
        "  testbed {:>5.0}% {:>5.0}% {:>5.0}% {:>5.0}%   (the multi-array bins, about its centre)",
        pct(t[0]),
        pct(t[1]),
        pct(t[2]),
        pct(t[3])
    )?;
    let blocked: Vec<String> = out
        .coverage
        .iter()
        .filter(|c| !c.unreachable_bins.is_empty())
        .map(|c| format!("array{} bins {:?}", c.id, c.unreachable_bins))
        .collect();
    if !blocked.is_empty() {
        say!("  cannot be reached on this rig: {}", blocked.join(", "))?;
    }
    if let Some(skipped) = &out.skipped {
        for (reason, n) in skipped {
            say!("  skipped {n} grid points: {reason}")?;
        }
    }
    Ok(())
}
