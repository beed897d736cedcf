//! The picture of one localization episode, like the paper's mobile-robot figure: the evidence
//! map (the share of its maximum, white to red) on the free floor, walls and obstacles dark
//! over it, the base's trajectory (blue, a dot at the start), the source (green
//! ring) and the endpoint (the array's final position, a black cross), a title line above.

use crate::evidence::EvidenceMap;
use crate::nav::Occupancy;
use crate::{PerceptionError, Result};
use plotters::prelude::*;
use scensory_train::run::plots::save_png;
use std::path::Path;

/// Pixels per metre.
const SCALE: f64 = 100.0;
/// Margin around the map (px), and the title band above it.
const MARGIN: i32 = 20;
const TITLE: i32 = 30;

fn drawing<E: std::fmt::Display>(file: &Path) -> impl Fn(E) -> PerceptionError + '_ {
    move |e| PerceptionError::File {
        file: file.to_path_buf(),
        message: format!("drawing the episode: {e}"),
    }
}

/// What one episode's picture shows.
#[derive(Debug, Clone, Copy)]
pub struct Episode<'a> {
    /// Walls and obstacles.
    pub map: &'a Occupancy,
    /// The evidence at the end (none for a controller that keeps none).
    pub evidence: Option<&'a EvidenceMap>,
    /// The base's true path (m).
    pub trajectory: &'a [[f64; 2]],
    /// The source (m).
    pub source: [f64; 2],
    /// Where the array ended (m).
    pub endpoint: [f64; 2],
    /// The title line.
    pub title: &'a str,
}

/// Draws `e` into the PNG `file`.
pub fn episode(file: &Path, e: &Episode) -> Result<()> {
    let err = drawing(file);
    let (lo, hi) = e.map.bounds();
    let width = ((hi[0] - lo[0]) * SCALE).ceil() as i32;
    let height = ((hi[1] - lo[1]) * SCALE).ceil() as i32;
    let size = (
        (width + 2 * MARGIN) as u32,
        (height + 2 * MARGIN + TITLE) as u32,
    );
    save_png(file, size, |root| {
        root.fill(&WHITE).map_err(&err)?;
        // World (m) to pixels: y grows up in the world, down in the image.
        let px = |p: [f64; 2]| -> (i32, i32) {
            (
                MARGIN + ((p[0] - lo[0]) * SCALE).round() as i32,
                TITLE + MARGIN + height - ((p[1] - lo[1]) * SCALE).round() as i32,
            )
        };
        if let Some(ev) = e.evidence {
            let max = ev.cells().iter().copied().fold(0.0, f64::max);
            if max > 0.0 {
                let side = ev.side();
                let r = ev.config().resolution_m;
                for (i, v) in ev.cells().iter().enumerate() {
                    let share = v / max;
                    if share < 0.02 {
                        continue;
                    }
                    let c = ev.centre(i % side, i / side);
                    if c[0] < lo[0] || c[1] < lo[1] || c[0] > hi[0] || c[1] > hi[1] {
                        continue;
                    }
                    let a = px([c[0] - r / 2.0, c[1] + r / 2.0]);
                    let b = px([c[0] + r / 2.0, c[1] - r / 2.0]);
                    let fade = |full: f64| (255.0 + (full - 255.0) * share).round() as u8;
                    let colour = RGBColor(fade(200.0), fade(20.0), fade(20.0));
                    root.draw(&Rectangle::new([a, b], colour.mix(0.85).filled()))
                        .map_err(&err)?;
                }
            }
        }
        // Walls and obstacles over the evidence, so they stay dark where a ring crosses them.
        let (w, h) = e.map.size();
        let r = e.map.resolution_m();
        for iy in 0..h {
            for ix in 0..w {
                if !e.map.is_free((ix, iy)) {
                    let c = e.map.centre((ix, iy));
                    let a = px([c[0] - r / 2.0, c[1] + r / 2.0]);
                    let b = px([c[0] + r / 2.0, c[1] - r / 2.0]);
                    root.draw(&Rectangle::new([a, b], RGBColor(70, 70, 70).filled()))
                        .map_err(&err)?;
                }
            }
        }
        if e.trajectory.len() > 1 {
            let points: Vec<(i32, i32)> = e.trajectory.iter().map(|&p| px(p)).collect();
            root.draw(&PathElement::new(
                points,
                RGBColor(30, 90, 200).stroke_width(2),
            ))
            .map_err(&err)?;
        }
        if let Some(&start) = e.trajectory.first() {
            root.draw(&Circle::new(px(start), 5, RGBColor(30, 90, 200).filled()))
                .map_err(&err)?;
        }
        root.draw(&Circle::new(
            px(e.source),
            9,
            RGBColor(20, 150, 40).stroke_width(3),
        ))
        .map_err(&err)?;
        let (ex, ey) = px(e.endpoint);
        for (a, b) in [
            ((ex - 7, ey - 7), (ex + 7, ey + 7)),
            ((ex - 7, ey + 7), (ex + 7, ey - 7)),
        ] {
            root.draw(&PathElement::new(vec![a, b], BLACK.stroke_width(3)))
                .map_err(&err)?;
        }
        root.draw(&Text::new(
            e.title.to_string(),
            (MARGIN, 8),
            (scensory_train::run::plots::FAMILY, 15).into_font(),
        ))
        .map_err(&err)?;
        Ok(())
    })
}
