//! PNG plots of a run, drawn with plotters' bitmap backend and text rendered in pure Rust
//! (ab_glyph) with the bundled DejaVu Sans (`train/assets/`, Bitstream Vera licence beside it), so
//! no system font library is needed:
//!
//! - `confusion.png`: the row-normalised confusion matrix summed over seeds, each cell shaded
//!   by its share of the true class with the % written in, class names on both axes;
//! - `seed-N/curves.png`: training and validation loss per epoch (upper panel) and validation
//!   accuracy (lower panel), the restored best epoch marked on both.
//!
//! Not here: the numbers (`metrics`, `run`) or the Markdown report, which only links these.

use super::record::{RunMetrics, RunRecord};
use crate::fit::Epoch;
use crate::{Result, TrainError};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::OnceLock;

/// `confusion.png` size (width, height) in pixels.
pub const CONFUSION_SIZE: (u32, u32) = (720, 640);
/// `curves.png` size (width, height) in pixels.
pub const CURVES_SIZE: (u32, u32) = (800, 640);

/// The background every plot is filled with.
pub const BACKGROUND: RGBColor = WHITE;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// The font family the bundled font answers to.
pub const FAMILY: &str = "sans-serif";

/// Registers the bundled font once per process, for every family name plotters asks for (other
/// crates' plots call it too); `file` names the plot in the error.
pub fn font(file: &Path) -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        [FAMILY, "serif", "monospace"]
            .iter()
            .all(|name| plotters::style::register_font(name, FontStyle::Normal, FONT).is_ok())
    });
    if ok {
        Ok(())
    } else {
        Err(TrainError::Format {
            file: file.to_path_buf(),
            message: "the bundled font DejaVuSans.ttf does not load".into(),
        })
    }
}

/// Draws a `size` picture with `draw` and writes it to `file` as a PNG, whole or not at all:
/// drawn in memory, written to a hidden sibling and renamed over `file` once complete, so an
/// interrupted or failed write (a full disk) never leaves a truncated picture under the name.
/// Registers the bundled font first.
pub fn save_png<E: From<TrainError>>(
    file: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    use image::ImageEncoder;
    font(file)?;
    let (w, h) = size;
    let mut pixels = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        draw(root.clone())?;
        root.present().map_err(drawing(file))?;
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&pixels, w, h, image::ColorType::Rgb8)
        .map_err(drawing(file))?;
    Ok(super::files::write_whole(file, &png)?)
}

fn drawing<E: std::fmt::Display>(file: &Path) -> impl Fn(E) -> TrainError + '_ {
    move |e| TrainError::Format {
        file: file.to_path_buf(),
        message: format!("drawing the plot: {e}"),
    }
}

/// White for 0, dark blue for 1.
fn shade(v: f64) -> RGBColor {
    let v = v.clamp(0.0, 1.0);
    let mix = |lo: f64, hi: f64| (hi + (lo - hi) * v).round() as u8;
    RGBColor(mix(8.0, 255.0), mix(48.0, 255.0), mix(107.0, 255.0))
}

/// Shortens `name` to `max` characters (an ellipsis marks the cut).
fn short(name: &str, max: usize) -> String {
    if name.chars().count() <= max {
        name.to_string()
    } else {
        let cut: String = name.chars().take(max.saturating_sub(1)).collect();
        format!("{cut}…")
    }
}

/// Draws `confusion.png` for the run into `file`.
pub fn confusion(file: &Path, record: &RunRecord, metrics: &RunMetrics) -> Result<()> {
    let e = drawing(file);
    let (w, h) = CONFUSION_SIZE;
    save_png(file, (w, h), |root| {
        root.fill(&BACKGROUND).map_err(&e)?;
        let names = &record.classes;
        let k = names.len().max(1) as i32;
        let rows = metrics.summary.confusion.row_normalised();
        let (left, top, right, bottom) = (150i32, 80i32, 30i32, 70i32);
        let grid = (w as i32 - left - right).min(h as i32 - top - bottom);
        let cell = grid / k;
        let grid = cell * k;
        let centre = |s: u32| {
            TextStyle::from((FAMILY, s).into_font()).pos(Pos::new(HPos::Center, VPos::Center))
        };
        let title = format!(
            "{} on {}: confusion (% of true class, {} seed(s))",
            record.config.model.label(),
            record.manifest_id,
            metrics.seeds.len()
        );
        root.draw(&Text::new(title, (w as i32 / 2, 22), centre(18)))
            .map_err(&e)?;
        let label_size = if cell < 60 { 11 } else { 14 };
        let max_chars = (cell / 8).max(3) as usize;
        for (t, row) in rows.iter().enumerate() {
            let y0 = top + t as i32 * cell;
            for (p, &v) in row.iter().enumerate() {
                let x0 = left + p as i32 * cell;
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + cell, y0 + cell)],
                    shade(v).filled(),
                ))
                .map_err(&e)?;
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + cell, y0 + cell)],
                    RGBColor(200, 200, 200),
                ))
                .map_err(&e)?;
                let ink = if v > 0.5 { WHITE } else { BLACK };
                let text = centre(label_size).color(&ink);
                root.draw(&Text::new(
                    format!("{:.1}", v * 100.0),
                    (x0 + cell / 2, y0 + cell / 2),
                    text,
                ))
                .map_err(&e)?;
            }
        }
        let right_aligned =
            TextStyle::from((FAMILY, 13).into_font()).pos(Pos::new(HPos::Right, VPos::Center));
        for (i, name) in names.iter().enumerate() {
            let mid = i as i32 * cell + cell / 2;
            root.draw(&Text::new(
                short(name, 18),
                (left - 8, top + mid),
                right_aligned.clone(),
            ))
            .map_err(&e)?;
            root.draw(&Text::new(
                short(name, max_chars),
                (left + mid, top - 14),
                centre(13),
            ))
            .map_err(&e)?;
        }
        root.draw(&Text::new(
            "predicted",
            (left + grid / 2, top - 40),
            centre(14),
        ))
        .map_err(&e)?;
        root.draw(&Text::new("true", (left - 120, top - 14), centre(14)))
            .map_err(&e)?;
        root.draw(&Text::new(
            format!("test split of {}; rows sum to 100 %", record.manifest_id),
            (w as i32 / 2, top + grid + 30),
            centre(13),
        ))
        .map_err(&e)?;
        Ok(())
    })
}

/// The range `values` span, widened a little (and made non-empty).
pub fn span(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() || !hi.is_finite() {
        return 0.0..1.0;
    }
    let pad = ((hi - lo) * 0.08).max(1e-3);
    (lo - pad)..(hi + pad)
}

/// An epoch axis label: epochs are whole, so a whole tick is named without decimals ("10", not
/// "10.0") and a tick between two epochs is left unnamed.
fn epoch_label(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-6 {
        format!("{v:.0}")
    } else {
        String::new()
    }
}

/// Draws `curves.png` of one seed's `history` into `file`; `best_epoch` (0-based) is marked.
pub fn curves(file: &Path, seed: u64, history: &[Epoch], best_epoch: usize) -> Result<()> {
    let e = drawing(file);
    save_png(file, CURVES_SIZE, |root| {
        root.fill(&BACKGROUND).map_err(&e)?;
        let (upper, lower) = root.split_vertically(CURVES_SIZE.1 / 2);
        let n = history.len().max(2) as f64;
        let x = 1.0..n;
        let best = (best_epoch + 1) as f64;
        let red = RGBColor(200, 30, 30);
        let green = RGBColor(30, 140, 60);

        let losses = history.iter().flat_map(|r| [r.train_loss, r.val_loss]);
        let y = span(losses);
        let mut chart = ChartBuilder::on(&upper)
            .caption(
                format!(
                    "seed {seed}: loss per epoch (best epoch {})",
                    best_epoch + 1
                ),
                (FAMILY, 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(x.clone(), y.clone())
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("epoch")
            .x_label_formatter(&epoch_label)
            .y_desc("loss")
            .draw()
            .map_err(&e)?;
        let series = |f: fn(&Epoch) -> f64| {
            history
                .iter()
                .map(move |r| ((r.epoch + 1) as f64, f(r)))
                .collect::<Vec<_>>()
        };
        chart
            .draw_series(LineSeries::new(
                series(|r| r.train_loss),
                BLUE.stroke_width(2),
            ))
            .map_err(&e)?
            .label("train loss")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                series(|r| r.val_loss),
                green.stroke_width(2),
            ))
            .map_err(&e)?
            .label("validation loss")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], green.stroke_width(2))
            });
        chart
            .draw_series(LineSeries::new(
                vec![(best, y.start), (best, y.end)],
                red.stroke_width(1),
            ))
            .map_err(&e)?
            .label("best epoch")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(&e)?;

        let acc = series(|r| r.val_accuracy * 100.0);
        let y = span(acc.iter().map(|p| p.1));
        let mut chart = ChartBuilder::on(&lower)
            .caption("validation accuracy (%)", (FAMILY, 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(x, y.clone())
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("epoch")
            .x_label_formatter(&epoch_label)
            .y_desc("accuracy (%)")
            .draw()
            .map_err(&e)?;
        chart
            .draw_series(LineSeries::new(acc.clone(), green.stroke_width(2)))
            .map_err(&e)?;
        chart
            .draw_series(LineSeries::new(
                vec![(best, y.start), (best, y.end)],
                red.stroke_width(1),
            ))
            .map_err(&e)?;
        if let Some(&point) = acc.get(best_epoch) {
            chart
                .draw_series(std::iter::once(Circle::new(point, 5, red.filled())))
                .map_err(&e)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_epoch_is_labelled_whole_and_a_tick_between_epochs_not_at_all() {
        assert_eq!(epoch_label(&10.0), "10");
        assert_eq!(epoch_label(&30.000000000000004), "30");
        assert_eq!(epoch_label(&1.0), "1");
        assert_eq!(epoch_label(&2.5), "");
    }

    #[test]
    fn a_plot_is_written_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.png");
        save_png(&file, (40, 30), |root| {
            root.fill(&RED).map_err(drawing(&file))?;
            Ok::<(), TrainError>(())
        })
        .unwrap();
        let back = image::open(&file).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (40, 30));
        assert_eq!(back.get_pixel(20, 15).0, [255, 0, 0]);
        let listing = |d: &Path| std::fs::read_dir(d).unwrap().count();
        assert_eq!(listing(dir.path()), 1, "no part file left");
        // A drawing that fails writes nothing, and an old picture stays as it was.
        let failed = save_png(&file, (40, 30), |_| {
            Err(TrainError::Format {
                file: file.clone(),
                message: "no data".into(),
            })
        });
        assert!(failed.is_err());
        assert_eq!(image::open(&file).unwrap().to_rgb8(), back);
        // An unwritable place is an error naming the file, and leaves nothing behind.
        let nowhere = dir.path().join("missing/q.png");
        let e = save_png(&nowhere, (4, 4), |_| Ok::<(), TrainError>(())).unwrap_err();
        assert!(e.to_string().contains("missing/.q.png.part"), "{e}");
        assert_eq!(listing(dir.path()), 1);
    }

    #[test]
    fn shades_run_from_white_to_dark_blue() {
        assert_eq!(shade(0.0), RGBColor(255, 255, 255));
        assert_eq!(shade(1.0), RGBColor(8, 48, 107));
        assert_eq!(shade(2.0), shade(1.0));
    }

    #[test]
    fn long_names_are_cut_with_an_ellipsis() {
        assert_eq!(short("alpha", 8), "alpha");
        assert_eq!(short("pleurotus", 5), "pleu…");
    }
}
