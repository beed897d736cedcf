//! One trial's figure: a panel per array with its six MOx channels (left axis, volts at the
//! divider) and HCHO (right axis, ppb; its 1 s trailing mean), each less its clean air, over minutes of the recording;
//! the phases shaded behind, the gate's window darker and its pass a green line, each waypoint
//! arrival a thin black line, each gap or link drop a red one, and a break in a line where
//! samples are missing.

use crate::Result;
use crate::draw::{FAMILY, drawing, phase_colour, save_png, series_colour, span};
use crate::trace::TrialTrace;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use scensory_dataset::recording::Phase;
use scensory_labeling::{CHANNELS, MOX_CHANNELS};
use std::path::Path;

/// The figure's width (px).
pub const WIDTH: u32 = 1400;
/// The title and legend band (px).
const HEADER: u32 = 78;
/// One array's panel (px).
const PANEL: u32 = 190;

/// The gate's pass.
const PASS: RGBColor = RGBColor(20, 130, 50);
/// Gaps and link drops.
const GAP: RGBColor = RGBColor(210, 30, 30);
/// The gate's window, over the baseline's shade.
const WINDOW: RGBColor = RGBColor(190, 190, 190);

/// The figure's size for `trace` (px).
pub fn size(trace: &TrialTrace) -> (u32, u32) {
    let panels = u32::try_from(trace.arrays.len().max(1)).unwrap_or(1);
    (WIDTH, HEADER + panels.saturating_mul(PANEL))
}

/// Draws `trace` under `title` into `file` (PNG).
pub fn draw(file: &Path, title: &str, trace: &TrialTrace) -> Result<()> {
    let e = drawing(file);
    let (w, h) = size(trace);
    save_png(file, (w, h), |root| {
        root.fill(&WHITE).map_err(&e)?;
        let (header, body) = root.split_vertically(HEADER);
        legend(&header, title).map_err(&e)?;
        if trace.arrays.is_empty() {
            body.draw(&Text::new(
                "no array samples in this recording",
                (20, 40),
                (FAMILY, 16).into_font(),
            ))
            .map_err(&e)?;
        }
        let panels = body.split_evenly((trace.arrays.len().max(1), 1));
        let x = 0.0..(trace.duration_s / 60.0).max(1.0 / 60.0);
        for (i, (panel, array)) in panels.iter().zip(&trace.arrays).enumerate() {
            let mox = span(
                array
                    .runs
                    .iter()
                    .flatten()
                    .flat_map(|(_, v)| v[..MOX_CHANNELS].to_vec()),
            );
            let hcho = span(
                array
                    .runs
                    .iter()
                    .flatten()
                    .flat_map(|(_, v)| v[MOX_CHANNELS..].to_vec()),
            );
            let mut chart = ChartBuilder::on(panel)
                .margin(6)
                .x_label_area_size(if i + 1 == trace.arrays.len() { 40 } else { 24 })
                .y_label_area_size(70)
                .right_y_label_area_size(60)
                .build_cartesian_2d(x.clone(), mox.clone())
                .map_err(&e)?
                .set_secondary_coord(x.clone(), hcho.clone());
            let band = |a: f64, b: f64, colour: RGBColor| {
                Rectangle::new(
                    [(a / 60.0, mox.start), (b / 60.0, mox.end)],
                    colour.filled(),
                )
            };
            chart
                .draw_series(
                    trace
                        .phases
                        .iter()
                        .map(|p| band(p.start_s, p.end_s, phase_colour(p.phase))),
                )
                .map_err(&e)?;
            if let Some((pass_s, window_s)) = trace.gate.and_then(|g| Some((g.pass_s, g.window_s?)))
            {
                chart
                    .draw_series(std::iter::once(band(pass_s - window_s, pass_s, WINDOW)))
                    .map_err(&e)?;
            }
            chart
                .configure_mesh()
                .disable_x_mesh()
                .light_line_style(TRANSPARENT)
                .x_desc(if i + 1 == trace.arrays.len() {
                    "minutes from the recording's start"
                } else {
                    ""
                })
                .y_desc(format!("array {}  MOx (V)", array.id))
                .label_style((FAMILY, 12))
                .draw()
                .map_err(&e)?;
            chart
                .configure_secondary_axes()
                .y_desc("HCHO (ppb)")
                .label_style((FAMILY, 12))
                .draw()
                .map_err(&e)?;
            let vline = |s: f64, colour: RGBColor, width: u32| {
                PathElement::new(
                    vec![(s / 60.0, mox.start), (s / 60.0, mox.end)],
                    colour.stroke_width(width),
                )
            };
            chart
                .draw_series(trace.dwells.iter().map(|d| vline(d.arrive_s, BLACK, 1)))
                .map_err(&e)?;
            chart
                .draw_series(trace.gaps.iter().map(|s| vline(*s, GAP, 2)))
                .map_err(&e)?;
            if let Some(g) = trace.gate {
                chart
                    .draw_series(std::iter::once(vline(g.pass_s, PASS, 2)))
                    .map_err(&e)?;
            }
            // HCHO first and lighter, under the MOx curves.
            for run in &array.runs {
                chart
                    .draw_secondary_series(LineSeries::new(
                        run.iter().map(|(t, v)| (t / 60.0, v[MOX_CHANNELS])),
                        series_colour(MOX_CHANNELS).mix(0.6).stroke_width(1),
                    ))
                    .map_err(&e)?;
            }
            for run in &array.runs {
                for ch in 0..MOX_CHANNELS {
                    chart
                        .draw_series(LineSeries::new(
                            run.iter().map(|(t, v)| (t / 60.0, v[ch])),
                            series_colour(ch).stroke_width(2),
                        ))
                        .map_err(&e)?;
                }
            }
        }
        Ok(())
    })
}

/// The title, then one legend line: the channels' colours, the phases' shades and the marks.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let text = |size: u32| {
        (FAMILY, size)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Left, VPos::Center))
    };
    area.draw(&Text::new(title.to_string(), (14, 16), text(17)))?;
    let mut x = 14;
    let y = 42;
    for (i, name) in CHANNELS[..=MOX_CHANNELS].iter().enumerate() {
        area.draw(&PathElement::new(
            vec![(x, y), (x + 22, y)],
            series_colour(i).stroke_width(3),
        ))?;
        area.draw(&Text::new(name.to_string(), (x + 27, y), text(13)))?;
        x += 34 + 9 * i32::try_from(name.len()).unwrap_or(8);
    }
    x += 16;
    for phase in Phase::ALL {
        area.draw(&Rectangle::new(
            [(x, y - 8), (x + 18, y + 8)],
            phase_colour(phase).filled(),
        ))?;
        area.draw(&Text::new(
            phase.as_str().to_string(),
            (x + 23, y),
            text(13),
        ))?;
        x += 34 + 8 * i32::try_from(phase.as_str().len()).unwrap_or(8);
    }
    let y = 64;
    let mut x = 14;
    let marks: [(&str, RGBColor, u32); 4] = [
        ("gate window", WINDOW, 10),
        ("gate passed", PASS, 2),
        ("waypoint arrival", BLACK, 1),
        ("gap / link drop", GAP, 2),
    ];
    for (name, colour, width) in marks {
        area.draw(&PathElement::new(
            vec![(x + 9, y - 8), (x + 9, y + 8)],
            colour.stroke_width(width),
        ))?;
        area.draw(&Text::new(name.to_string(), (x + 24, y), text(13)))?;
        x += 60 + 8 * i32::try_from(name.len()).unwrap_or(8);
    }
    area.draw(&Text::new(
        "every gas channel less its clean air (the mean over the gate's window as it passed); HCHO as its 1 s trailing mean"
            .to_string(),
        (x + 10, y),
        text(13),
    ))?;
    Ok(())
}
