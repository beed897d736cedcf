//! What every figure shares: the bundled font (the training plots' DejaVu Sans, so no system
//! font library is needed), the phase colours, value ranges, and the labelled table of shaded
//! cells that the QC, species-by-day and coverage figures are drawn as.

use crate::{ReportError, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use scensory_dataset::recording::Phase;
use std::path::Path;

pub use scensory_train::run::plots::{FAMILY, save_png, span};

/// Turns a drawing error into a [`ReportError`] naming `file`.
pub fn drawing<E: std::fmt::Display>(file: &Path) -> impl Fn(E) -> ReportError + '_ {
    move |e| ReportError::Draw {
        file: file.to_path_buf(),
        message: format!("drawing the figure: {e}"),
    }
}

/// A phase's background (light, so the signals over it stay readable).
pub fn phase_colour(phase: Phase) -> RGBColor {
    match phase {
        Phase::Purge => RGBColor(205, 225, 250),
        Phase::Baseline => RGBColor(232, 232, 232),
        Phase::Load => RGBColor(252, 240, 200),
        Phase::Present => RGBColor(214, 240, 214),
        Phase::Unload => RGBColor(250, 222, 205),
    }
}

/// One colour per series (matplotlib's tab10, in order).
pub fn series_colour(i: usize) -> RGBColor {
    const TAB10: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    TAB10[i % TAB10.len()]
}

/// White for 0, green for 1; `None` (nothing expected) light grey.
pub fn good_shade(v: Option<f64>) -> RGBColor {
    match v {
        None => RGBColor(240, 240, 240),
        Some(v) => {
            let v = v.clamp(0.0, 1.0);
            let mix = |lo: f64, hi: f64| (hi + (lo - hi) * v).round() as u8;
            RGBColor(mix(65.0, 255.0), mix(171.0, 255.0), mix(93.0, 255.0))
        }
    }
}

/// A table of shaded cells: rows and columns labelled, each cell shaded and written in.
pub struct CellTable {
    /// The caption above the table.
    pub title: String,
    /// The line below it (what the shades mean).
    pub note: String,
    /// Column labels.
    pub columns: Vec<String>,
    /// Row labels.
    pub rows: Vec<String>,
    /// `[row][column]`: the text and the shade.
    pub cells: Vec<Vec<(String, RGBColor)>>,
}

/// The narrowest cell (px); wider where a column's label needs it.
const CELL_W: u32 = 74;
/// Roughly what a character of the 12 px labels takes (px).
const CHAR_W: u32 = 7;
const CELL_H: u32 = 24;
const ROW_LABEL_W: u32 = 170;
const TOP: u32 = 76;
const BOTTOM: u32 = 44;

impl CellTable {
    /// A cell's width (px): room for the longest column label.
    fn cell_w(&self) -> u32 {
        let longest = self
            .columns
            .iter()
            .map(|c| c.chars().count())
            .max()
            .unwrap_or(0);
        (u32::try_from(longest)
            .unwrap_or(u32::MAX)
            .saturating_mul(CHAR_W)
            + 12)
            .max(CELL_W)
    }

    /// The picture's size in pixels.
    pub fn size(&self) -> (u32, u32) {
        let cols = u32::try_from(self.columns.len()).unwrap_or(u32::MAX);
        let rows = u32::try_from(self.rows.len()).unwrap_or(u32::MAX);
        (
            (ROW_LABEL_W + 20 + cols.saturating_mul(self.cell_w())).max(560),
            TOP + BOTTOM + rows.saturating_mul(CELL_H),
        )
    }

    /// Draws the table into `file` (PNG).
    pub fn draw(&self, file: &Path) -> Result<()> {
        let e = drawing(file);
        let (w, h) = self.size();
        save_png(file, (w, h), |root| {
            root.fill(&WHITE).map_err(&e)?;
            let text = |size: u32, h: HPos| {
                (FAMILY, size)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(h, VPos::Center))
            };
            root.draw(&Text::new(
                self.title.clone(),
                (12, 18),
                text(17, HPos::Left),
            ))
            .map_err(&e)?;
            let x0 = ROW_LABEL_W as i32;
            let (cw, ch) = (self.cell_w() as i32, CELL_H as i32);
            for (c, label) in self.columns.iter().enumerate() {
                let x = x0 + c as i32 * cw + cw / 2;
                root.draw(&Text::new(
                    label.clone(),
                    (x, TOP as i32 - 14),
                    text(12, HPos::Center),
                ))
                .map_err(&e)?;
            }
            for (r, (label, row)) in self.rows.iter().zip(&self.cells).enumerate() {
                let y = TOP as i32 + r as i32 * ch;
                root.draw(&Text::new(
                    label.clone(),
                    (12, y + ch / 2),
                    text(12, HPos::Left),
                ))
                .map_err(&e)?;
                for (c, (value, shade)) in row.iter().enumerate() {
                    let x = x0 + c as i32 * cw;
                    root.draw(&Rectangle::new([(x, y), (x + cw, y + ch)], shade.filled()))
                        .map_err(&e)?;
                    root.draw(&Rectangle::new(
                        [(x, y), (x + cw, y + ch)],
                        RGBColor(200, 200, 200),
                    ))
                    .map_err(&e)?;
                    root.draw(&Text::new(
                        value.clone(),
                        (x + cw / 2, y + ch / 2),
                        text(12, HPos::Center),
                    ))
                    .map_err(&e)?;
                }
            }
            root.draw(&Text::new(
                self.note.clone(),
                (12, h as i32 - BOTTOM as i32 / 2),
                text(12, HPos::Left),
            ))
            .map_err(&e)?;
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shades_run_from_white_to_green_and_grey_for_nothing_expected() {
        assert_eq!(good_shade(Some(0.0)), RGBColor(255, 255, 255));
        assert_eq!(good_shade(Some(1.0)), RGBColor(65, 171, 93));
        assert_eq!(good_shade(Some(3.0)), good_shade(Some(1.0)));
        assert_eq!(good_shade(None), RGBColor(240, 240, 240));
    }
}
