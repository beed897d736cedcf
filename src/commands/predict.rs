//! `scensory predict`: a finished run's model applied to the windows of one Parquet file, one
//! line (or JSON object) per window.

use crate::Outcome;
use crate::cli::PredictArgs;
use crate::output::json;
use anyhow::{Context, Result};
use scensory_train::predict;

pub fn run(args: PredictArgs) -> Result<Outcome> {
    let p = predict::predict(&args.model, &args.input, args.seed).with_context(|| {
        format!(
            "predicting with {} on {}",
            args.model.display(),
            args.input.display()
        )
    })?;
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
    say!(
        "{:<24} {:<20} {:>5}  {:<12} {:>7}  top 2",
        "window",
        "trial",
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
        let top: Vec<String> = w
            .top
            .iter()
            .map(|(c, v)| format!("{c} {:.1}", v * 100.0))
            .collect();
        say!(
            "{:<24} {:<20} {:>5}  {:<12} {:>7}  {}",
            w.window_id,
            w.trial_id,
            array,
            w.class,
            prob,
            top.join(", ")
        )?;
    }
    Ok(Outcome::Done)
}
