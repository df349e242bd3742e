//! Plane geometry shared by the stages: simple polygons, their triangulation and rasterisation.

/// A point or vector in the plane, metres.
pub type P2 = [f64; 2];

/// Twice the signed area (positive when counter-clockwise).
pub fn signed_area2(poly: &[P2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

fn cross(o: P2, a: P2, b: P2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Whether segments `ab` and `cd` intersect (touching counts).
pub fn segments_intersect(a: P2, b: P2, c: P2, d: P2) -> bool {
    let d1 = cross(c, d, a);
    let d2 = cross(c, d, b);
    let d3 = cross(a, b, c);
    let d4 = cross(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |p: P2, q: P2, r: P2| {
        cross(p, q, r) == 0.0
            && r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    on(c, d, a) || on(c, d, b) || on(a, b, c) || on(a, b, d)
}

/// Why a polygon cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolygonError {
    #[error("a polygon needs at least 3 points, got {0}")]
    TooFew(usize),
    #[error("polygon point {0} is not finite")]
    NotFinite(usize),
    #[error("edges {0} and {1} cross: the polygon is not simple")]
    Crossing(usize, usize),
    #[error("the polygon has zero area")]
    ZeroArea,
}

/// Why a polygon is not simple, if it is not.
pub fn check_simple(poly: &[P2]) -> Result<(), PolygonError> {
    let n = poly.len();
    if n < 3 {
        return Err(PolygonError::TooFew(n));
    }
    if let Some(k) = poly
        .iter()
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err(PolygonError::NotFinite(k));
    }
    for i in 0..n {
        for j in i + 1..n {
            // Adjacent edges share a vertex by construction.
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            if segments_intersect(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]) {
                return Err(PolygonError::Crossing(i, j));
            }
        }
    }
    if signed_area2(poly).abs() < 1e-12 {
        return Err(PolygonError::ZeroArea);
    }
    Ok(())
}

/// The polygon in counter-clockwise order.
pub fn ccw(mut poly: Vec<P2>) -> Vec<P2> {
    if signed_area2(&poly) < 0.0 {
        poly.reverse();
    }
    poly
}

/// Ear-clipping triangulation of a simple counter-clockwise polygon (convex or concave).
/// Returns index triples, counter-clockwise.
pub fn triangulate(poly: &[P2]) -> Vec<[usize; 3]> {
    let mut idx: Vec<usize> = (0..poly.len()).collect();
    let mut tris = Vec::with_capacity(poly.len().saturating_sub(2));
    let mut guard = 0;
    while idx.len() > 3 && guard < 10 * poly.len() * poly.len() {
        guard += 1;
        let m = idx.len();
        let mut clipped = false;
        for k in 0..m {
            let (ia, ib, ic) = (idx[(k + m - 1) % m], idx[k], idx[(k + 1) % m]);
            let (a, b, c) = (poly[ia], poly[ib], poly[ic]);
            if cross(a, b, c) <= 0.0 {
                continue; // reflex or degenerate corner
            }
            let blocked = idx.iter().any(|&j| {
                j != ia && j != ib && j != ic && {
                    let p = poly[j];
                    cross(a, b, p) >= 0.0 && cross(b, c, p) >= 0.0 && cross(c, a, p) >= 0.0
                }
            });
            if !blocked {
                tris.push([ia, ib, ic]);
                idx.remove(k);
                clipped = true;
                break;
            }
        }
        if !clipped {
            // Collinear runs: drop a degenerate corner and go on.
            idx.remove(0);
        }
    }
    if idx.len() == 3 {
        tris.push([idx[0], idx[1], idx[2]]);
    }
    tris
}

/// Even-odd point-in-polygon test.
pub fn contains(poly: &[P2], p: P2) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Whether the polygon and the closed axis-aligned box `[lo, hi]` share any point.
pub fn intersects_box(poly: &[P2], lo: P2, hi: P2) -> bool {
    let in_box = |p: P2| p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1];
    if poly.iter().any(|&p| in_box(p)) {
        return true;
    }
    let corners = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]];
    if corners.iter().any(|&c| contains(poly, c)) {
        return true;
    }
    let n = poly.len();
    (0..n).any(|i| {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        (0..4).any(|k| segments_intersect(a, b, corners[k], corners[(k + 1) % 4]))
    })
}

/// The distance from `p` to the polygon (its boundary and inside): 0 inside.
pub fn distance_to_polygon(poly: &[P2], p: P2) -> f64 {
    if poly.len() >= 3 && contains(poly, p) {
        return 0.0;
    }
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p[0] - (a[0] + t * dx)).hypot(p[1] - (a[1] + t * dy))
        })
        .fold(f64::INFINITY, f64::min)
}

/// A rectangle of size `size` centred at `center`, rotated by `yaw`, counter-clockwise.
pub fn rect(center: P2, size: P2, yaw: f64) -> Vec<P2> {
    let (s, c) = yaw.sin_cos();
    let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
    [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]
        .iter()
        .map(|p| {
            [
                center[0] + c * p[0] - s * p[1],
                center[1] + s * p[0] + c * p[1],
            ]
        })
        .collect()
}

/// A regular polygon circumscribing the circle (so it covers the whole disc).
pub fn circle(center: P2, radius: f64, sides: usize) -> Vec<P2> {
    let r = radius / (std::f64::consts::PI / sides as f64).cos();
    (0..sides)
        .map(|k| {
            let a = std::f64::consts::TAU * (k as f64 + 0.5) / sides as f64;
            [center[0] + r * a.cos(), center[1] + r * a.sin()]
        })
        .collect()
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn tri_area2(poly: &[P2], t: [usize; 3]) -> f64 {
        cross(poly[t[0]], poly[t[1]], poly[t[2]])
    }

    #[test]
    fn concave_l_triangulates_to_its_area() {
        let l = vec![
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ];
        let tris = triangulate(&l);
        assert_eq!(tris.len(), 4);
        let sum: f64 = tris.iter().map(|&t| tri_area2(&l, t)).sum();
        assert!((sum - signed_area2(&l)).abs() < 1e-12);
        assert!(tris.iter().all(|&t| tri_area2(&l, t) > 0.0));
        assert!(contains(&l, [0.5, 1.5]) && !contains(&l, [1.5, 1.5]));
    }

    #[test]
    fn self_crossing_polygon_is_refused() {
        let bow = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(
            check_simple(&bow)
                .unwrap_err()
                .to_string()
                .contains("cross")
        );
        assert!(check_simple(&[[0.0, 0.0], [1.0, 0.0]]).is_err());
    }

    proptest! {
        // Seeded, like every random choice here: a failure reproduces on every machine.
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        // Star-shaped polygons (random radii around a centre) are simple, often concave.
        #[test]
        fn star_polygons_triangulate_exactly(radii in proptest::collection::vec(0.2f64..2.0, 3..24)) {
            let n = radii.len();
            let poly: Vec<P2> = radii.iter().enumerate().map(|(k, r)| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                [r * a.cos(), r * a.sin()]
            }).collect();
            prop_assert!(check_simple(&poly).is_ok());
            let tris = triangulate(&poly);
            prop_assert_eq!(tris.len(), n - 2);
            let sum: f64 = tris.iter().map(|&t| tri_area2(&poly, t)).sum();
            prop_assert!((sum - signed_area2(&poly)).abs() < 1e-9);
        }

        /// The distance to a polygon is the distance to its closest boundary point (sampled
        /// densely, an upper bound within the sampling step), 0 inside.
        #[test]
        fn distance_to_polygon_matches_its_boundary(
            radii in proptest::collection::vec(0.2f64..2.0, 3..12),
            px in -3.0f64..3.0, py in -3.0f64..3.0,
        ) {
            let n = radii.len();
            let poly: Vec<P2> = radii.iter().enumerate().map(|(k, r)| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                [r * a.cos(), r * a.sin()]
            }).collect();
            let d = distance_to_polygon(&poly, [px, py]);
            if contains(&poly, [px, py]) {
                prop_assert_eq!(d, 0.0);
            } else {
                let mut best = f64::INFINITY;
                for i in 0..n {
                    let (a, b) = (poly[i], poly[(i + 1) % n]);
                    for k in 0..=1000 {
                        let t = k as f64 / 1000.0;
                        let q = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                        best = best.min((q[0] - px).hypot(q[1] - py));
                    }
                }
                prop_assert!(d <= best + 1e-12 && d >= best - 4e-3, "{} vs {}", d, best);
            }
        }

        #[test]
        fn wrap_angle_is_in_range(a in -100.0f64..100.0) {
            let w = wrap_angle(a);
            prop_assert!(w > -std::f64::consts::PI && w <= std::f64::consts::PI);
            prop_assert!(((a - w) / std::f64::consts::TAU).round() * std::f64::consts::TAU - (a - w) < 1e-9);
        }
    }
}
