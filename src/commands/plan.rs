//! `scensory plan`: expand a campaign into its seeded schedule, check every waypoint, and show
//! the trials, the estimated durations and the counterbalancing tables.

use crate::Outcome;
use crate::cli::PlanArgs;
use crate::output::json;
use anyhow::{Result, anyhow};
use scensory_collector::CollectorError;
use scensory_collector::campaign::{
    self, Campaign, CampaignPlan, CoverageBalance, FillBalance, Holdings,
};
use scensory_dataset::store::{MANIFEST_FILE, Manifest, Store};

/// Loads and plans `path` (a follow-up of `--fill STORE/NAME@vN`'s version, if given); a
/// campaign with problems is reported on stderr (every problem, one per line) and gives
/// `Ok(None)`.
pub(super) fn load_and_plan(
    path: &std::path::Path,
    fill: Option<&str>,
) -> Result<Option<(Campaign, CampaignPlan)>> {
    let held = fill.map(holdings).transpose()?;
    let planned = Campaign::load(path).and_then(|c| {
        match &held {
            Some(h) => campaign::plan_fill(&c, h),
            None => campaign::plan(&c),
        }
        .map(|p| (c, p))
    });
    match planned {
        Ok(cp) => Ok(Some(cp)),
        Err(e @ CollectorError::Campaign { .. }) => {
            tell!("error: {e}");
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}

/// What the version `arg` (`STORE/NAME@vN`) holds, to fill.
fn holdings(arg: &str) -> Result<Holdings> {
    let (store, r) = super::train::split_dataset("--fill", arg)?;
    let (_, dir) = Store::new(&store).resolve(&r)?;
    let manifest = Manifest::load(&dir.join(MANIFEST_FILE))?;
    Holdings::from_manifest(&manifest).map_err(|e| anyhow!(e))
}

/// `1 h 05 min`, `12 min`, `45 s`.
pub(super) fn duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min", (s + 30) / 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600 + 30) / 60),
    }
}

/// `HH:MM` of a timestamp (UTC).
fn clock_time(ns: u64) -> String {
    let s = (ns / 1_000_000_000) % 86_400;
    format!("{:02}:{:02}", s / 3600, (s % 3600) / 60)
}

pub fn run(args: PlanArgs) -> Result<Outcome> {
    let Some((_, plan)) = load_and_plan(&args.campaign, args.fill.as_deref())? else {
        return Ok(Outcome::Refused);
    };
    if args.json {
        json(&plan)?;
        return Ok(Outcome::Done);
    }
    say!(
        "campaign {} (seed {}): {} trials over {} days, estimated {}",
        plan.campaign,
        plan.seed,
        plan.trials.len(),
        plan.days.len(),
        duration(plan.total_s)
    )?;
    for day in &plan.days {
        say!()?;
        say!(
            "day {}  {} {}  {} trials  estimated {}",
            day.day,
            day.date,
            clock_time(day.start.as_ns()),
            day.trials,
            duration(day.estimate_s)
        )?;
        say!(
            "  {:<4} {:<9} {:<14} {:<12} {:>5} {:>9} {:>8}",
            "slot",
            "trial",
            "species",
            "sample",
            "wpts",
            "present",
            "total"
        )?;
        for t in plan.trials.iter().filter(|t| t.slot.day == day.day) {
            say!(
                "  {:<4} {:<9} {:<14} {:<12} {:>5} {:>9} {:>8}",
                t.slot.slot,
                t.slot.id,
                t.slot.species,
                t.slot.sample,
                t.plan.waypoints.len(),
                duration(t.estimate.present_s),
                duration(t.estimate.total_s)
            )?;
        }
    }
    let b = &plan.balance;
    let width = b.species.iter().map(String::len).max().unwrap_or(7).max(7);
    for (title, table, prefix) in [("day", &b.by_day, "d"), ("slot", &b.by_slot, "s")] {
        say!()?;
        say!("species x {title}")?;
        let columns = table.first().map_or(0, Vec::len);
        let head: String = (1..=columns)
            .map(|c| format!(" {:>4}", format!("{prefix}{c}")))
            .collect();
        say!("  {:<width$}{head}", "")?;
        for (species, row) in b.species.iter().zip(table) {
            let cells: String = row.iter().map(|n| format!(" {n:>4}")).collect();
            say!("  {species:<width$}{cells}")?;
        }
    }
    coverage_tables(&plan.coverage)?;
    Ok(Outcome::Done)
}

/// Per species and for the campaign: waypoints per testbed quadrant, per array bin and per band
/// slice, with the even share.
fn coverage_tables(c: &CoverageBalance) -> Result<()> {
    let edges: Vec<String> = c.slice_edges_m.iter().map(|e| format!("{e:.2}")).collect();
    say!()?;
    say!(
        "coverage: waypoints per cell, {:.0} deg clear of the bin boundaries; bins \
         back-left (BL), front-left (FL), back-right (BR), front-right (FR); testbed bins about \
         its centre; band slices {} m",
        c.boundary_deg,
        edges.join("-")
    )?;
    let row = |name: &str, bins: &[usize; 4], slices: &[usize]| {
        let b: String = bins.iter().map(|n| format!(" {n:>4}")).collect();
        let s: String = slices.iter().map(|n| format!(" {n:>4}")).collect();
        format!("    {name:<9}{b}   {s}").trim_end().to_string()
    };
    for counts in c.species.iter().chain(std::iter::once(&c.campaign)) {
        say!()?;
        say!(
            "  {} ({} waypoints; even share {:.1} a bin, {:.1} a slice)",
            counts.species,
            counts.waypoints,
            counts.bin_target,
            counts.slice_target
        )?;
        let slices = counts.arrays.first().map_or(0, |a| a.slices.len());
        let numbers: String = (1..=slices)
            .map(|k| format!(" {:>4}", format!("s{k}")))
            .collect();
        say!("    {:<9}   BL   FL   BR   FR   {numbers}", "")?;
        say!("{}", row("testbed", &counts.testbed_bins, &[]))?;
        for a in &counts.arrays {
            say!(
                "{}",
                row(&format!("array {}", a.array_id), &a.bins, &a.slices)
            )?;
        }
    }
    if !c.unreachable.is_empty() {
        say!()?;
        say!(
            "cells no waypoint can fill on this rig: {}",
            c.unreachable.join(", ")
        )?;
    }
    if let Some(f) = &c.fill {
        fill_table(f)?;
    }
    Ok(())
}

/// A follow-up's windows before and expected after: per species, the testbed quadrants' shares
/// (the largest is the multi-array direction majority floor) and the emptiest array cell.
fn fill_table(f: &FillBalance) -> Result<()> {
    say!()?;
    say!(
        "filling {}: its training and validation windows per cell, before -> expected after \
         this campaign",
        f.version
    )?;
    say!(
        "  {:<12} {:>9}   {:<27}   {:<15}   {}",
        "species",
        "win/wpt",
        "testbed BL/FL/BR/FR %",
        "majority floor",
        "emptiest array cell (of even)"
    )?;
    let shares = |b: &[f64; 4]| {
        let total: f64 = b.iter().sum::<f64>().max(1e-9);
        b.iter()
            .map(|x| format!("{:.0}", 100.0 * x / total))
            .collect::<Vec<_>>()
            .join("/")
    };
    for s in f.species.iter().chain(std::iter::once(&f.campaign)) {
        let per = s
            .windows_per_waypoint
            .map_or_else(|| "-".to_string(), |p| format!("{p:.0}"));
        say!(
            "  {:<12} {:>9}   {:<27}   {:<15}   {:.2} -> {:.2}",
            s.species,
            per,
            format!(
                "{} -> {}",
                shares(&s.before.testbed_bins),
                shares(&s.after.testbed_bins)
            ),
            format!(
                "{:.1} -> {:.1} %",
                100.0 * s.before.largest_testbed_share,
                100.0 * s.after.largest_testbed_share
            ),
            s.before.emptiest_array_cell,
            s.after.emptiest_array_cell
        )?;
    }
    if let Some(note) = &f.test_note {
        say!()?;
        say!("note: {note}")?;
    }
    Ok(())
}
