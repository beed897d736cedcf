//! A campaign folder read for its report: the standing of every planned trial (the same
//! [`session::status`] that `campaign status` prints), each completed trial's recording read
//! into a [`TrialTrace`], and the campaign figures drawn from them:
//!
//! - `recovery.png`: recovery time (end of the last exposure to the gate's pass) by slot, one
//!   line per day, skipped trials marked;
//! - `qc.png`: per completed trial and array, the share of the 10 Hz samples recorded, and the
//!   gaps;
//! - `species-by-day.png`: per species and day, trials completed of those planned;
//! - `coverage.png`: per array, its four bins and band slices, and the testbed's quadrants:
//!   waypoints presented (the dish where the recording has it during each dwell) of those the
//!   plan placed there, counted by the planner's own cells ([`Coverage::for_planning`]).

use crate::Result;
use crate::draw::{CellTable, FAMILY, drawing, good_shade, save_png, series_colour, span};
use crate::trace::TrialTrace;
use plotters::prelude::*;
use scensory_collector::journal::Standing;
use scensory_collector::session::{self, Status, TrialStatus};
use scensory_dataset::recording::{Recording, RigInfo};
use scensory_labeling::{ArrayPose, BedBins, Coverage, DirectionBin, Vec3};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A recording the report could not read (it is left out, the rest is drawn).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Unreadable {
    /// The recording.
    pub file: PathBuf,
    /// Why.
    pub reason: String,
}

/// A campaign folder, read for its report.
#[derive(Debug, Clone)]
pub struct CampaignFacts {
    /// Every planned trial's standing, from the plan and the journal.
    pub status: Status,
    /// The completed trials' recordings, by trial id.
    pub traces: BTreeMap<String, TrialTrace>,
    /// The rig as the first readable recording describes it.
    pub rig: Option<RigInfo>,
    /// Recordings left out.
    pub unreadable: Vec<Unreadable>,
}

impl CampaignFacts {
    /// Reads the campaign in `dir`; `progress(done, of)` after each recording.
    pub fn read(dir: &Path, progress: &mut dyn FnMut(usize, usize)) -> Result<Self> {
        let status = session::status(dir)?;
        let pre = scensory_dataset::BuildConfig::default().preprocess;
        let files: Vec<(&TrialStatus, PathBuf)> = status
            .trials
            .iter()
            .filter(|t| t.state == Standing::Completed)
            .filter_map(|t| t.file.as_ref().map(|f| (t, dir.join(f))))
            .collect();
        let mut traces = BTreeMap::new();
        let mut rig = None;
        let mut unreadable = Vec::new();
        for (i, (t, file)) in files.iter().enumerate() {
            match Recording::read(file) {
                Ok(rec) => {
                    traces.insert(t.id.clone(), TrialTrace::new(&rec, &pre));
                    if rig.is_none() {
                        rig = rec.rig;
                    }
                }
                Err(e) => unreadable.push(Unreadable {
                    file: file.clone(),
                    reason: e.to_string(),
                }),
            }
            progress(i + 1, files.len());
        }
        Ok(Self {
            status,
            traces,
            rig,
            unreadable,
        })
    }
}

/// Draws `recovery.png` into `file`.
pub fn recovery(file: &Path, status: &Status) -> Result<()> {
    let e = drawing(file);
    save_png(file, (900, 480), |root| {
        root.fill(&WHITE).map_err(&e)?;
        let minutes = |t: &TrialStatus| t.qc.as_ref().and_then(|q| q.recovery_s).map(|s| s / 60.0);
        let slots = status
            .trials
            .iter()
            .map(|t| t.slot)
            .max()
            .unwrap_or(1)
            .max(2);
        let y = span(status.trials.iter().filter_map(minutes).chain([0.0]));
        let x = 0.5..slots as f64 + 0.5;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "recovery time by day and slot (end of the last exposure to the gate's pass)",
                (FAMILY, 17),
            )
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x, y.clone())
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("slot in the day")
            .y_desc("recovery (min)")
            .x_labels(usize::try_from(slots).unwrap_or(10).min(30))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FAMILY, 13))
            .draw()
            .map_err(&e)?;
        let mut days: Vec<u64> = status.trials.iter().map(|t| t.day).collect();
        days.dedup();
        for (i, day) in days.iter().enumerate() {
            let points: Vec<(f64, f64)> = status
                .trials
                .iter()
                .filter(|t| t.day == *day && t.state == Standing::Completed)
                .filter_map(|t| minutes(t).map(|m| (t.slot as f64, m)))
                .collect();
            let colour = series_colour(i);
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                .map_err(&e)?
                .label(format!("day {day}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(points.iter().map(|p| Circle::new(*p, 4, colour.filled())))
                .map_err(&e)?;
        }
        let skipped: Vec<(f64, f64)> = status
            .trials
            .iter()
            .filter(|t| t.state == Standing::Skipped)
            .map(|t| (t.slot as f64, y.end - (y.end - y.start) * 0.04))
            .collect();
        if !skipped.is_empty() {
            chart
                .draw_series(
                    skipped
                        .iter()
                        .map(|p| Cross::new(*p, 6, RGBColor(210, 30, 30).stroke_width(2))),
                )
                .map_err(&e)?
                .label("skipped (gate never passed)")
                .legend(|(x, y)| Cross::new((x + 10, y), 6, RGBColor(210, 30, 30).stroke_width(2)));
        }
        // The first slots recover slowest (the day's first exposures): keep the legend off them.
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperMiddle)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FAMILY, 13))
            .draw()
            .map_err(&e)?;
        Ok(())
    })
}

/// The QC table: per completed trial and array, the share of the 10 Hz samples recorded (and
/// the gaps, if any).
pub fn qc(status: &Status) -> CellTable {
    let done: Vec<&TrialStatus> = status
        .trials
        .iter()
        .filter(|t| t.state == Standing::Completed)
        .collect();
    let ids: Vec<u8> = done
        .iter()
        .find_map(|t| t.qc.as_ref())
        .map(|q| q.arrays.iter().map(|a| a.id).collect())
        .unwrap_or_default();
    let cells = done
        .iter()
        .map(|t| {
            ids.iter()
                .map(|id| {
                    let a =
                        t.qc.as_ref()
                            .and_then(|q| q.arrays.iter().find(|a| a.id == *id));
                    match a {
                        None => ("-".to_string(), good_shade(None)),
                        Some(a) => {
                            let share = if a.expected == 0 {
                                1.0
                            } else {
                                a.samples as f64 / a.expected as f64
                            };
                            let text = match a.gaps {
                                0 => format!("{:.1}%", 100.0 * share),
                                g => format!("{:.1}% {g}g", 100.0 * share),
                            };
                            // White at 95 % and below: a loss a lab would look into.
                            (text, good_shade(Some((share - 0.95) / 0.05)))
                        }
                    }
                })
                .collect()
        })
        .collect();
    CellTable {
        title: "QC per trial and array: samples recorded of 10 Hz".into(),
        note: "green 100 %, white 95 % or less; Ng = N gaps in the firmware sequence".into(),
        columns: ids.iter().map(|id| format!("array {id}")).collect(),
        rows: done
            .iter()
            .map(|t| format!("{} {}", t.id, t.species))
            .collect(),
        cells,
    }
}

/// The species-by-day table: trials completed of those planned.
pub fn species_by_day(status: &Status) -> CellTable {
    let mut days: Vec<u64> = status.trials.iter().map(|t| t.day).collect();
    days.sort_unstable();
    days.dedup();
    let mut species: Vec<&str> = Vec::new();
    for t in &status.trials {
        if !species.contains(&t.species.as_str()) {
            species.push(&t.species);
        }
    }
    let cells = species
        .iter()
        .map(|s| {
            days.iter()
                .map(|d| {
                    let of = status
                        .trials
                        .iter()
                        .filter(|t| t.day == *d && t.species == *s);
                    let planned = of.clone().count();
                    let done = of.filter(|t| t.state == Standing::Completed).count();
                    if planned == 0 {
                        ("-".to_string(), good_shade(None))
                    } else {
                        (
                            format!("{done}/{planned}"),
                            good_shade(Some(done as f64 / planned as f64)),
                        )
                    }
                })
                .collect()
        })
        .collect();
    CellTable {
        title: "species by day: trials completed of those planned".into(),
        note: "green: every planned trial recorded".into(),
        columns: days.iter().map(|d| format!("day {d}")).collect(),
        rows: species.iter().map(|s| s.to_string()).collect(),
        cells,
    }
}

/// Waypoints per coverage cell: planned (every trial of the plan) and presented (the dwells of
/// the completed trials, where the recording has the dish).
#[derive(Debug, Clone, PartialEq)]
pub struct CellCount {
    /// The cells, numbered as [`Coverage`] numbers them.
    pub coverage: Coverage,
    /// Planned waypoints per cell.
    pub planned: Vec<usize>,
    /// Presented waypoints per cell.
    pub presented: Vec<usize>,
}

impl CellCount {
    /// Counts `facts`' waypoints on its rig's cells; `None` without a readable recording (no rig).
    pub fn of(facts: &CampaignFacts) -> Option<Self> {
        let rig = facts.rig.as_ref()?;
        let arrays = rig
            .arrays
            .iter()
            .map(|a| ArrayPose::new(a.id, Vec3::from_array(a.position_m), a.yaw_rad))
            .collect();
        let coverage = Coverage::for_planning(arrays, BedBins::testbed_centre(rig.testbed_m));
        let tally = |points: &mut dyn Iterator<Item = [f64; 3]>| {
            let mut per_cell = vec![0usize; coverage.cell_count()];
            let mut cells = Vec::new();
            for p in points {
                cells.clear();
                coverage.cells(Vec3::from_array(p), &mut cells);
                for c in &cells {
                    if let Some(n) = per_cell.get_mut(*c) {
                        *n += 1;
                    }
                }
            }
            per_cell
        };
        let planned = tally(&mut facts.status.trials.iter().flat_map(|t| t.planned_m.clone()));
        let presented = tally(
            &mut facts
                .traces
                .values()
                .flat_map(|t| t.dwells.iter().filter_map(|d| d.dish_m)),
        );
        Some(Self {
            coverage,
            planned,
            presented,
        })
    }

    /// The table: a row per array (its bins, then its band slices) and one for the testbed's
    /// quadrants (bins only).
    pub fn table(&self) -> CellTable {
        let c = &self.coverage;
        let cell = |i: usize| {
            let (p, n) = (
                self.presented.get(i).copied().unwrap_or(0),
                self.planned.get(i).copied().unwrap_or(0),
            );
            if n == 0 {
                (format!("{p}/0"), good_shade(None))
            } else {
                (format!("{p}/{n}"), good_shade(Some(p as f64 / n as f64)))
            }
        };
        let band = c.rules().distance_band;
        let slices = c.distance_slices();
        let edge = |k: usize| band.min_m + (band.max_m - band.min_m) * k as f64 / slices as f64;
        let mut columns: Vec<String> = DirectionBin::ALL
            .iter()
            .map(|b| b.name().to_string())
            .collect();
        columns.extend((0..slices).map(|k| format!("{:.2}-{:.2} m", edge(k), edge(k + 1))));
        let mut rows = Vec::new();
        let mut cells = Vec::new();
        for (ai, a) in c.arrays().iter().enumerate() {
            rows.push(format!("array {}", a.id));
            cells.push(
                DirectionBin::ALL
                    .iter()
                    .map(|b| cell(c.bin_cell(ai, *b)))
                    .chain((0..slices).map(|s| cell(c.slice_cell(ai, s))))
                    .collect(),
            );
        }
        if c.bed_bins().is_some() {
            rows.push("testbed quadrants".into());
            cells.push(
                DirectionBin::ALL
                    .iter()
                    .map(|b| cell(c.bed_cell(*b)))
                    .chain((0..slices).map(|_| ("".to_string(), WHITE)))
                    .collect(),
            );
        }
        CellTable {
            title:
                "coverage: waypoints presented of those planned, per array's bin and distance slice"
                    .into(),
            note: format!(
                "as the planner counts them: clear of bin boundaries by {:.0} deg, inside the {:.2}-{:.2} m band; green: all presented",
                c.rules().boundary_rad.to_degrees(),
                band.min_m,
                band.max_m
            ),
            columns,
            rows,
            cells,
        }
    }
}
