//! The zero-level curve of a barrier, for the figure and for Foxglove: one drawing of
//! `h = 0`, so that both show the same boundary.

use super::Barrier;

/// The zero-level curve of `b` inside its window, as segments (marching squares on a lattice
/// of `step` metres; a saddle is resolved by the value at the square's centre).
pub fn zero_level_segments(b: &Barrier, step: f64) -> Vec<[[f64; 2]; 2]> {
    let (lo, hi) = (b.window.min, b.window.max);
    if !(step > 0.0 && hi[0] > lo[0] && hi[1] > lo[1]) {
        return Vec::new();
    }
    let nx = (((hi[0] - lo[0]) / step).ceil() as usize).clamp(1, 4096);
    let ny = (((hi[1] - lo[1]) / step).ceil() as usize).clamp(1, 4096);
    let at = |i: usize, j: usize| {
        [
            lo[0] + (hi[0] - lo[0]) * i as f64 / nx as f64,
            lo[1] + (hi[1] - lo[1]) * j as f64 / ny as f64,
        ]
    };
    let v: Vec<f64> = (0..=ny)
        .flat_map(|j| (0..=nx).map(move |i| (i, j)))
        .map(|(i, j)| b.h(at(i, j)))
        .collect();
    let val = |i: usize, j: usize| v[j * (nx + 1) + i];
    // Where the sign changes along the edge from corner a to corner b.
    let cross = |pa: [f64; 2], ha: f64, pb: [f64; 2], hb: f64| {
        let t = if ha == hb { 0.5 } else { ha / (ha - hb) };
        [pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1])]
    };
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            // Corners counter-clockwise from the lower left.
            let c = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let p = c.map(|(a, b)| at(a, b));
            let h = c.map(|(a, b)| val(a, b));
            let mut hits = Vec::with_capacity(4);
            for e in 0..4 {
                let f = (e + 1) % 4;
                if (h[e] >= 0.0) != (h[f] >= 0.0) {
                    hits.push(cross(p[e], h[e], p[f], h[f]));
                }
            }
            match hits.len() {
                2 => out.push([hits[0], hits[1]]),
                4 => {
                    // A saddle: pair the crossings around the corners that share the centre's sign.
                    let mid = [(p[0][0] + p[2][0]) / 2.0, (p[0][1] + p[2][1]) / 2.0];
                    if (b.h(mid) >= 0.0) == (h[0] >= 0.0) {
                        out.push([hits[0], hits[1]]);
                        out.push([hits[2], hits[3]]);
                    } else {
                        out.push([hits[3], hits[0]]);
                        out.push([hits[1], hits[2]]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::Window;

    /// The zero-level curve of a disc barrier lies on its circle.
    #[test]
    fn zero_level_of_a_disc_is_its_circle() {
        // h = u^2 + w^2 - 0.25 on the window [-1, 1]^2 (centre 0, scale 1): a circle of radius 0.5.
        let b = Barrier {
            window: Window {
                min: [-1.0, -1.0],
                max: [1.0, 1.0],
            },
            center: [0.0, 0.0],
            scale: [1.0, 1.0],
            monomials: vec![[0, 0], [2, 0], [0, 2]],
            coefficients: vec![-0.25, 1.0, 1.0],
        };
        let segs = zero_level_segments(&b, 0.05);
        assert!(segs.len() > 40, "{} segments", segs.len());
        for s in &segs {
            for p in s {
                let r = p[0].hypot(p[1]);
                assert!((r - 0.5).abs() < 0.01, "point at radius {r}");
            }
        }
        // The segments add up to the circle's length.
        let total: f64 = segs
            .iter()
            .map(|s| (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]))
            .sum();
        assert!(
            (total - std::f64::consts::PI).abs() < 0.02,
            "length {total}"
        );
    }
}
