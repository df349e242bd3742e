//! `plan.png` as a figure: the map at its scale with axes in metres, a title line (input,
//! barriers, path length, times) and a legend of every colour drawn, like the paper's figures.

use super::raster::{Rgb, RgbImage};

use super::{Overlay, figure, palette};
use crate::grid::OccupancyGrid;

/// The title line's figures.
#[derive(Debug, Clone, Copy)]
pub struct Title<'a> {
    pub input: &'a str,
    pub barriers: usize,
    /// `None`: no path.
    pub path_length_m: Option<f64>,
    pub barriers_ms: f64,
    pub plan_ms: f64,
}

pub(super) const INK: Rgb = Rgb([30, 30, 30]);
pub(super) const PAPER: Rgb = Rgb([255, 255, 255]);

/// Draws `text` with the 8x8 font, `k` pixels per font pixel, its top left at (x, y).
pub(super) fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, k: i64, c: Rgb) {
    for (n, ch) in s.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY[(ch as usize).min(127)];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    for dy in 0..k {
                        for dx in 0..k {
                            let (px, py) =
                                (x + (n as i64 * 8 + col) * k + dx, y + row as i64 * k + dy);
                            if px >= 0
                                && py >= 0
                                && (px as u32) < img.width()
                                && (py as u32) < img.height()
                            {
                                img.put_pixel(px as u32, py as u32, c);
                            }
                        }
                    }
                }
            }
        }
    }
}

pub(super) fn rect(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
    for y in y0.max(0)..y1.min(img.height() as i64) {
        for x in x0.max(0)..x1.min(img.width() as i64) {
            img.put_pixel(x as u32, y as u32, c);
        }
    }
}

/// Panels side by side on white, each with its caption above it (for figures that compare
/// two maps of one walk).
pub fn side_by_side(panels: &[(&str, &RgbImage)]) -> RgbImage {
    let (gap, top) = (16i64, 28i64);
    let w = panels
        .iter()
        .map(|(_, p)| i64::from(p.width()) + gap)
        .sum::<i64>()
        + gap;
    let h = panels
        .iter()
        .map(|(_, p)| i64::from(p.height()))
        .max()
        .unwrap_or(0)
        + top
        + gap;
    let mut img = RgbImage::from_pixel(w as u32, h as u32, PAPER);
    let mut x = gap;
    for (caption, p) in panels {
        text(&mut img, x, 8, caption, 2, INK);
        img.replace(p, x, top);
        x += i64::from(p.width()) + gap;
    }
    img
}

/// A tick step in metres giving at most about ten ticks over `span_m`.
fn tick_step(span_m: f64) -> f64 {
    [0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0]
        .into_iter()
        .find(|s| span_m / s <= 10.0)
        .unwrap_or(200.0)
}

fn label(v: f64, step: f64) -> String {
    let v = if v.abs() < 1e-9 { 0.0 } else { v };
    if step < 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.0}")
    }
}

/// The figure with axes, title and legend; `scale` pixels per cell.
pub fn annotated(grid: &OccupancyGrid, o: &Overlay<'_>, title: &Title<'_>, scale: u32) -> RgbImage {
    let map = figure(grid, o, scale);
    let (mw, mh) = (i64::from(map.width()), i64::from(map.height()));
    let (left, top, bottom, legend_w) = (64i64, 44i64, 44i64, 230i64);
    let (w, h) = (left + mw + 16 + legend_w, top + mh.max(300) + bottom);
    let mut img = RgbImage::from_pixel(w as u32, h as u32, PAPER);
    img.replace(&map, left, top);
    // Frame.
    rect(&mut img, left - 1, top - 1, left + mw + 1, top, INK);
    rect(
        &mut img,
        left - 1,
        top + mh,
        left + mw + 1,
        top + mh + 1,
        INK,
    );
    rect(&mut img, left - 1, top - 1, left, top + mh + 1, INK);
    rect(
        &mut img,
        left + mw,
        top - 1,
        left + mw + 1,
        top + mh + 1,
        INK,
    );
    // Ticks and labels in metres, at multiples of the step.
    let px_per_m = f64::from(scale) / grid.resolution_m;
    let (x0, y0) = (grid.origin[0], grid.origin[1]);
    let (x1, y1) = (x0 + mw as f64 / px_per_m, y0 + mh as f64 / px_per_m);
    let step = tick_step((x1 - x0).max(y1 - y0));
    let mut v = (x0 / step).ceil() * step;
    while v <= x1 + 1e-9 {
        let px = left + ((v - x0) * px_per_m).round() as i64;
        rect(&mut img, px, top + mh, px + 1, top + mh + 6, INK);
        let s = label(v, step);
        text(&mut img, px - 4 * s.len() as i64, top + mh + 9, &s, 1, INK);
        v += step;
    }
    let mut v = (y0 / step).ceil() * step;
    while v <= y1 + 1e-9 {
        let py = top + mh - ((v - y0) * px_per_m).round() as i64;
        rect(&mut img, left - 6, py, left, py + 1, INK);
        let s = label(v, step);
        text(&mut img, left - 9 - 8 * s.len() as i64, py - 4, &s, 1, INK);
        v += step;
    }
    text(&mut img, left + mw / 2 - 20, top + mh + 24, "x [m]", 1, INK);
    text(&mut img, 4, top - 14, "y [m]", 1, INK);
    // Title: input, barriers, path, times.
    let path = title
        .path_length_m
        .map_or_else(|| "no path".to_string(), |l| format!("path {l:.2} m"));
    let line = format!(
        "{} | {} barriers | {path} | barriers {:.0} ms, plan {:.0} ms",
        title.input, title.barriers, title.barriers_ms, title.plan_ms
    );
    let fits = ((w - 16) / 8) as usize;
    let line: String = if line.chars().count() > fits {
        let skip = line.chars().count() - fits + 3;
        format!("...{}", line.chars().skip(skip).collect::<String>())
    } else {
        line
    };
    text(&mut img, 8, 10, &line, 1, INK);
    // Legend: one row per colour drawn.
    let lx = left + mw + 16;
    let mut ly = top;
    for (c, name, kind) in palette::LEGEND {
        match kind {
            palette::Mark::Area => {
                rect(&mut img, lx, ly, lx + 14, ly + 10, INK);
                rect(&mut img, lx + 1, ly + 1, lx + 13, ly + 9, Rgb(*c));
            }
            palette::Mark::Line => rect(&mut img, lx, ly + 4, lx + 14, ly + 6, Rgb(*c)),
            palette::Mark::Dot => rect(&mut img, lx + 4, ly + 2, lx + 10, ly + 8, Rgb(*c)),
        }
        text(&mut img, lx + 20, ly + 1, name, 1, INK);
        ly += 16;
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Cell;

    #[test]
    fn the_figure_has_room_for_axes_title_and_legend() {
        let g = OccupancyGrid::new([-1.0, 2.0], 0.05, 100, 60, Cell::Free);
        let t = Title {
            input: "x.mcap",
            barriers: 3,
            path_length_m: Some(4.2),
            barriers_ms: 1.0,
            plan_ms: 2.0,
        };
        let img = annotated(&g, &Overlay::default(), &t, 4);
        assert!(img.width() > 400 && img.height() > 240);
        // Ink in the title band and left of the map (tick labels).
        let inked = |x0: u32, x1: u32, y0: u32, y1: u32| {
            (y0..y1).any(|y| (x0..x1).any(|x| *img.get_pixel(x, y) == INK))
        };
        assert!(inked(0, img.width(), 0, 30), "title");
        assert!(inked(0, 60, 44, 284), "y labels");
        assert!(inked(64, 464, 284, 320), "x labels");
        assert_eq!(tick_step(5.0), 0.5);
        assert_eq!(tick_step(60.0), 10.0);
    }
}
