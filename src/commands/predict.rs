//! `scensory predict`: a finished run's model applied to the windows of one Parquet file or
//! recording, one line (or JSON object) per window.

use crate::Outcome;
use crate::cli::PredictArgs;
use crate::output::json;
use anyhow::{Context, Result};
use scensory_train::predict;

pub fn run(args: PredictArgs) -> Result<Outcome> {
    let read = super::recording_reader(args.topic_map.as_deref(), args.rig.clone())?;
    let p = predict::predict(&args.model, &args.input, args.seed, &read).with_context(|| {
        format!(
            "predicting with {} on {}",
            args.model.display(),
            args.input.display()
        )
    })?;
    for w in &p.warnings {
        tell!("warning: {w}");
    }
    if args.json {
        json(&p)?;
        return Ok(Outcome::Done);
    }
    say!(
        "{} ({:?}, trained on {}, seed {}): {} window(s) of {}",
        p.model,
        p.task,
        p.dataset,
        p.seed,
        p.windows.len(),
        p.input.display()
    )?;
    let width = p
        .windows
        .iter()
        .map(|w| w.window_id.len())
        .max()
        .unwrap_or(0)
        .max(6);
    let first = p.windows.iter().filter_map(|w| w.start_ns).min();
    say!(
        "{:<width$} {:>8} {:>5}  {:<12} {:>7}  top 2",
        "window",
        "t (s)",
        "array",
        "predicted",
        "p (%)"
    )?;
    for w in &p.windows {
        let array = w
            .array_id
            .map(|a| a.to_string())
            .unwrap_or_else(|| "-".into());
        let prob = w
            .probability
            .map(|v| format!("{:.1}", v * 100.0))
            .unwrap_or_else(|| "-".into());
        // Seconds after the first window's start: the absolute stamps are in --json.
        let t = match (w.start_ns, first) {
            (Some(s), Some(f)) => format!("{:.1}", s.saturating_sub(f) as f64 / 1e9),
            _ => "-".into(),
        };
        let top: Vec<String> = w
            .top
            .iter()
            .map(|(c, v)| format!("{c} {:.1}", v * 100.0))
            .collect();
        say!(
            "{:<width$} {:>8} {:>5}  {:<12} {:>7}  {}",
            w.window_id,
            t,
            array,
            w.class,
            prob,
            top.join(", ")
        )?;
    }
    Ok(Outcome::Done)
}
