//! `scensory sim probe`: scripted source presentations on the simulated testbed (and the
//! dispatch of `sim calibrate` and `sim fit`).

use super::load_rig;
use crate::Outcome;
use crate::cli::{ProbeArgs, SimCommand};
use crate::output::json;
use anyhow::{Context, Result, bail};
use scensory_labeling::{CHANNELS, GAS_CHANNELS, HUMIDITY, TEMPERATURE};
use scensory_sim::{ProbePoint, ProbeRow, ProbeScript, SimConfig};
use serde::Serialize;
use std::io::Write;

pub fn run(cmd: SimCommand) -> Result<Outcome> {
    match cmd {
        SimCommand::Probe(args) => probe(args),
        SimCommand::Calibrate(args) => super::calibrate::run(args),
        SimCommand::Fit(args) => super::fit::run(args),
    }
}

/// The script the flags describe.
fn script(args: &ProbeArgs) -> Result<ProbeScript> {
    let mut script = match &args.script {
        Some(path) => ProbeScript::load(path)?,
        None => {
            let species = args.species.clone().filter(|s| s != "none");
            if species.is_some() && args.at.is_none() {
                bail!("--species needs --at X,Y,Z (where to hold the source)");
            }
            let (purge_s, baseline_s) = if args.purge_first {
                (300.0, 30.0)
            } else {
                (0.0, 0.0)
            };
            let sim = match &args.config {
                Some(path) => SimConfig::load(path)?,
                None => SimConfig::default(),
            };
            ProbeScript {
                seed: 0,
                species,
                sample_id: "probe".into(),
                purge_s,
                baseline_s,
                speed_m_s: 0.15,
                points: vec![ProbePoint {
                    at: args.at.unwrap_or([0.0; 3]),
                    dwell_s: args.seconds,
                }],
                sim,
            }
        }
    };
    if let Some(seed) = args.seed {
        script.seed = seed;
    }
    script.validate()?;
    Ok(script)
}

fn probe(args: ProbeArgs) -> Result<Outcome> {
    let rig = load_rig(&args.rig)?;
    let script = script(&args)?;
    if args.csv {
        let stdout = std::io::stdout();
        let mut out = std::io::BufWriter::new(stdout.lock());
        writeln!(
            out,
            "t_s,phase,array,{},source_x_m,source_y_m,source_z_m",
            CHANNELS.join(",")
        )?;
        let mut failed = None;
        script.run(&rig, |rows| {
            if failed.is_none()
                && let Err(e) = write_rows(&mut out, rows)
            {
                failed = Some(e);
            }
        })?;
        if let Some(e) = failed {
            return Err(e).context("writing CSV to stdout");
        }
        out.flush()?;
        return Ok(Outcome::Done);
    }
    let rows = script.collect(&rig)?;
    let summary = summarize(&rows, rig.arrays.iter().map(|a| a.id).collect());
    if args.json {
        json(&summary)?;
    } else {
        print_summary(&summary, &script)?;
    }
    Ok(Outcome::Done)
}

fn write_rows(out: &mut impl Write, rows: &[ProbeRow]) -> Result<()> {
    for r in rows {
        write!(out, "{:.1},{},{}", r.t_s, r.phase, r.array_id)?;
        for v in r.values {
            write!(out, ",{v}")?;
        }
        match r.source_m {
            Some([x, y, z]) => writeln!(out, ",{x:.4},{y:.4},{z:.4}")?,
            None => writeln!(out, ",,,")?,
        }
    }
    Ok(())
}

#[derive(Serialize)]
struct ArraySummary {
    array_id: u8,
    samples: usize,
    /// Clean-air value of each gas channel (mean of the 5 s before the source).
    baseline: [f64; GAS_CHANNELS],
    /// Largest excursion above the baseline per gas channel.
    peak_above_baseline: [f64; GAS_CHANNELS],
    humidity_pct: [f64; 2],
    temperature_c: [f64; 2],
}

#[derive(Serialize)]
struct Summary {
    channels: [&'static str; 9],
    seconds: f64,
    arrays: Vec<ArraySummary>,
}

fn summarize(rows: &[ProbeRow], ids: Vec<u8>) -> Summary {
    let seconds = rows.last().map_or(0.0, |r| r.t_s);
    let present_t = rows.iter().find(|r| r.source_m.is_some()).map(|r| r.t_s);
    let arrays = ids
        .into_iter()
        .map(|id| {
            let mine: Vec<&ProbeRow> = rows.iter().filter(|r| r.array_id == id).collect();
            let before: Vec<&&ProbeRow> = match present_t {
                Some(t) => mine
                    .iter()
                    .filter(|r| r.t_s < t && r.t_s >= t - 5.0)
                    .collect(),
                None => Vec::new(),
            };
            let reference: Vec<&&ProbeRow> = if before.is_empty() {
                mine.iter().take(1).collect()
            } else {
                before
            };
            let mut baseline = [0.0; GAS_CHANNELS];
            for (c, b) in baseline.iter_mut().enumerate() {
                *b = reference.iter().map(|r| r.values[c]).sum::<f64>()
                    / reference.len().max(1) as f64;
            }
            let mut peak = [0.0f64; GAS_CHANNELS];
            let (mut h, mut t) = (
                [f64::INFINITY, f64::NEG_INFINITY],
                [f64::INFINITY, f64::NEG_INFINITY],
            );
            for r in &mine {
                for c in 0..GAS_CHANNELS {
                    peak[c] = peak[c].max(r.values[c] - baseline[c]);
                }
                h = [h[0].min(r.values[HUMIDITY]), h[1].max(r.values[HUMIDITY])];
                t = [
                    t[0].min(r.values[TEMPERATURE]),
                    t[1].max(r.values[TEMPERATURE]),
                ];
            }
            ArraySummary {
                array_id: id,
                samples: mine.len(),
                baseline,
                peak_above_baseline: peak,
                humidity_pct: h,
                temperature_c: t,
            }
        })
        .collect();
    Summary {
        channels: CHANNELS,
        seconds,
        arrays,
    }
}

fn print_summary(s: &Summary, script: &ProbeScript) -> std::io::Result<()> {
    let source = script
        .species
        .as_deref()
        .filter(|s| *s != "none")
        .unwrap_or("no source");
    say!(
        "{:.1} s simulated, {source}, seed {}, difficulty {}",
        s.seconds,
        script.seed,
        script.sim.difficulty
    )?;
    say!("peak above clean-air baseline (MOx: output units; hcho: ppb)")?;
    let gas: String = CHANNELS[..GAS_CHANNELS]
        .iter()
        .map(|c| format!(" {c:>8}"))
        .collect();
    say!(
        "{:>5}{gas} {:>13} {:>13}",
        "array",
        "humidity %RH",
        "temp degC"
    )?;
    for a in &s.arrays {
        let peaks: String = a
            .peak_above_baseline
            .iter()
            .map(|v| format!(" {v:>8.3}"))
            .collect();
        say!(
            "{:>5}{peaks} {:>6.2}-{:<6.2} {:>6.2}-{:<6.2}",
            a.array_id,
            a.humidity_pct[0],
            a.humidity_pct[1],
            a.temperature_c[0],
            a.temperature_c[1]
        )?;
    }
    Ok(())
}
