//! Line charts for the benchmark figures (`pipeline/benches/figures/`): series of measured
//! points on linear or logarithmic axes, with a title, axis labels and a legend, drawn with
//! the same 8x8 font as `plan.png`.

use super::raster::{Rgb, RgbImage};

use super::annotate::{INK, PAPER, rect, text};

/// One measured curve; a dashed one is a reference (an expected shape, not a measurement).
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

/// A chart: its title, axes and curves.
#[derive(Debug, Clone)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
}

const COLOURS: [Rgb; 6] = [
    Rgb([31, 119, 180]),
    Rgb([214, 39, 40]),
    Rgb([44, 160, 44]),
    Rgb([148, 103, 189]),
    Rgb([255, 127, 14]),
    Rgb([90, 90, 90]),
];

/// An axis: data range to pixels, linear or logarithmic (decades), with its tick values.
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Axis {
    fn new(values: impl Iterator<Item = f64>, log: bool) -> Axis {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() {
            (lo, hi) = (1.0, 10.0);
        }
        if log {
            Axis {
                lo: lo.log10().floor(),
                hi: hi.log10().ceil().max(lo.log10().floor() + 1.0),
                log,
            }
        } else {
            let step = nice_step((hi - lo.min(0.0)).max(1e-12));
            Axis {
                lo: (lo.min(0.0) / step).floor() * step,
                hi: ((hi / step).ceil() * step).max(step),
                log,
            }
        }
    }

    /// Where `v` falls, 0 at `lo` and 1 at `hi`.
    fn frac(&self, v: f64) -> f64 {
        let v = if self.log { v.max(1e-300).log10() } else { v };
        (v - self.lo) / (self.hi - self.lo)
    }

    fn ticks(&self) -> Vec<(f64, String)> {
        if self.log {
            (self.lo as i64..=self.hi as i64)
                .map(|e| (10f64.powi(e as i32), format_decade(e)))
                .collect()
        } else {
            let step = nice_step(self.hi - self.lo);
            let n = ((self.hi - self.lo) / step).round() as i64;
            (0..=n)
                .map(|k| {
                    let v = self.lo + k as f64 * step;
                    (v, format_value(v))
                })
                .collect()
        }
    }
}

/// A step of 1, 2 or 5 times a power of ten giving at most eight ticks.
fn nice_step(span: f64) -> f64 {
    let base = 10f64.powf((span / 8.0).log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * base)
        .find(|s| span / s <= 8.0)
        .unwrap_or(10.0 * base)
}

fn format_decade(e: i64) -> String {
    match e {
        -3..=-1 => format!("{}", 10f64.powi(e as i32)),
        0..=5 => format!("{}", 10i64.pow(e as u32)),
        _ => format!("1e{e}"),
    }
}

fn format_value(v: f64) -> String {
    if v.abs() >= 1000.0 || v == v.round() {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

/// A line of width 2 from `a` to `b` (pixels), every other 6-pixel stretch left out if dashed.
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb, dashed: bool) {
    let n = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
    for i in 0..=n {
        if dashed && (i / 6) % 2 == 1 {
            continue;
        }
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        rect(img, x as i64, y as i64, x as i64 + 2, y as i64 + 2, c);
    }
}

/// Draws the chart, `w` x `h` pixels.
pub fn chart(c: &Chart, w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(w, h, PAPER);
    let (left, right, top, bottom) = (76i64, 24i64, 40i64, 52i64);
    let (pw, ph) = (i64::from(w) - left - right, i64::from(h) - top - bottom);
    let all = || c.series.iter().flat_map(|s| s.points.iter());
    let xa = Axis::new(all().map(|p| p.0), c.log_x);
    let ya = Axis::new(all().map(|p| p.1), c.log_y);
    let px = |x: f64| left as f64 + xa.frac(x) * pw as f64;
    let py = |y: f64| (top + ph) as f64 - ya.frac(y) * ph as f64;
    // Frame, ticks and labels.
    rect(&mut img, left - 1, top, left, top + ph + 1, INK);
    rect(&mut img, left - 1, top + ph, left + pw, top + ph + 1, INK);
    for (v, s) in xa.ticks() {
        let x = px(v) as i64;
        rect(&mut img, x, top + ph, x + 1, top + ph + 6, INK);
        rect(&mut img, x, top, x + 1, top + ph, Rgb([232, 232, 232]));
        text(&mut img, x - 4 * s.len() as i64, top + ph + 9, &s, 1, INK);
    }
    for (v, s) in ya.ticks() {
        let y = py(v) as i64;
        rect(&mut img, left - 6, y, left, y + 1, INK);
        rect(&mut img, left, y, left + pw, y + 1, Rgb([232, 232, 232]));
        text(&mut img, left - 9 - 8 * s.len() as i64, y - 4, &s, 1, INK);
    }
    text(&mut img, left, 10, &c.title, 1, INK);
    let xl = &c.x_label;
    text(
        &mut img,
        left + pw / 2 - 4 * xl.len() as i64,
        top + ph + 28,
        xl,
        1,
        INK,
    );
    text(&mut img, 4, top - 14, &c.y_label, 1, INK);
    // Curves and the legend (top left, inside the frame).
    for (k, s) in c.series.iter().enumerate() {
        let col = COLOURS[k % COLOURS.len()];
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(x, y)| (px(x), py(y)))
            .collect();
        for pair in pts.windows(2) {
            line(&mut img, pair[0], pair[1], col, s.dashed);
        }
        if !s.dashed {
            for &(x, y) in &pts {
                rect(
                    &mut img,
                    x as i64 - 2,
                    y as i64 - 2,
                    x as i64 + 4,
                    y as i64 + 4,
                    col,
                );
            }
        }
        let ly = top + 8 + 14 * k as i64;
        line(
            &mut img,
            ((left + 10) as f64, (ly + 3) as f64),
            ((left + 34) as f64, (ly + 3) as f64),
            col,
            s.dashed,
        );
        text(&mut img, left + 40, ly, &s.name, 1, INK);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_cover_the_data_and_points_land_inside_the_frame() {
        let a = Axis::new([3.0, 4000.0].into_iter(), true);
        assert_eq!((a.lo, a.hi), (0.0, 4.0));
        assert!((a.frac(100.0) - 0.5).abs() < 1e-12);
        let l = Axis::new([0.3, 7.2].into_iter(), false);
        assert!(l.lo <= 0.0 && l.hi >= 7.2 && l.ticks().len() <= 9);
        let img = chart(
            &Chart {
                title: "t".into(),
                x_label: "x".into(),
                y_label: "y".into(),
                log_x: true,
                log_y: false,
                series: vec![Series {
                    name: "s".into(),
                    points: vec![(1.0, 1.0), (100.0, 3.0)],
                    dashed: false,
                }],
            },
            400,
            300,
        );
        // The first series' colour is drawn.
        assert!(img.pixels().any(|p| *p == COLOURS[0]));
    }
}
