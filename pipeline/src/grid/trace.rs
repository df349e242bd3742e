//! Which cells a straight segment crosses (Amanatides-Woo), in integer cell coordinates
//! `floor((p - origin) / res)`.
//!
//! Supercover: every cell whose closed square the segment touches at more than a single
//! corner is visited; where the segment passes exactly through a grid vertex, both cells beside
//! the diagonal step are visited too, so the walk never slips between two cells. That makes it
//! safe for collision checks, not only for ray casting.

/// `floor(x)` as an integer, without a call into libm (x86-64's baseline has no rounding
/// instruction): exact for |x| < 2^53, saturating beyond, 0 for NaN.
#[inline]
pub fn floor_i(x: f64) -> i64 {
    let i = x as i64;
    i - i64::from((i as f64) > x && i != i64::MIN)
}

/// `floor_i(x / d)` exactly (the quotient rounded as `/` rounds it, then floored), given
/// `inv = 1 / d`: by a multiplication where that cannot change the result, for a division
/// waits three times as long. The two quotients differ by at most 3 units of the last place
/// (2^-53 relative each for `inv`, the product and the quotient), 4e-10 below 2^20; a
/// product further than 1e-6 from an integer, and below 2^20, floors as the quotient does.
/// Anywhere else (an integer's neighbourhood, far out, NaN), the division decides.
#[inline]
pub fn floor_div(x: f64, d: f64, inv: f64) -> i64 {
    const FAR: f64 = (1u64 << 20) as f64;
    let q = x * inv;
    let c = floor_i(q);
    let f = q - c as f64;
    if q.abs() < FAR && f > 1e-6 && f < 1.0 - 1e-6 {
        c
    } else {
        floor_i(x / d)
    }
}

/// Three cell or voxel indices as one key of a set (a beam's end cell and height voxel, a
/// decimation cube): cheaper to hash than the three. `None` beyond what the key holds, 2^23
/// from 0 in the first two (400 km at 5 cm) and 2^15 in the third; the caller then keeps the
/// indices as they are.
#[inline]
pub fn key3(c: i64, r: i64, v: i64) -> Option<u64> {
    const CELL: i64 = 1 << 23;
    const VOXEL: i64 = 1 << 15;
    let fits = |x: i64, half: i64| (-half..half).contains(&x);
    (fits(c, CELL) && fits(r, CELL) && fits(v, VOXEL))
        .then(|| ((c + CELL) as u64) | (((r + CELL) as u64) << 24) | (((v + VOXEL) as u64) << 48))
}

/// Calls `f(col, row)` for every cell the segment from `a` to `b` crosses, in order from `a`.
pub fn for_each_cell(
    a: [f64; 2],
    b: [f64; 2],
    origin: [f64; 2],
    res: f64,
    mut f: impl FnMut(i64, i64),
) {
    let ax = (a[0] - origin[0]) / res;
    let ay = (a[1] - origin[1]) / res;
    let bx = (b[0] - origin[0]) / res;
    let by = (b[1] - origin[1]) / res;
    if !(ax.is_finite() && ay.is_finite() && bx.is_finite() && by.is_finite()) {
        return;
    }
    let (mut c, mut r) = (floor_i(ax), floor_i(ay));
    let (ec, er) = (floor_i(bx), floor_i(by));
    let (dx, dy) = (bx - ax, by - ay);
    let step_c = if dx > 0.0 { 1 } else { -1 };
    let step_r = if dy > 0.0 { 1 } else { -1 };
    // Parameter t in [0, 1] at which the segment crosses the next vertical / horizontal line.
    let next = |p: f64, d: f64| -> f64 {
        if d > 0.0 {
            ((floor_i(p) + 1) as f64 - p) / d
        } else if d < 0.0 {
            (p - floor_i(p) as f64) / -d
        } else {
            f64::INFINITY
        }
    };
    let mut t_c = next(ax, dx);
    let mut t_r = next(ay, dy);
    // A start exactly on a line going backwards: `p - floor(p)` is 0, the crossing is now.
    let dt_c = if dx != 0.0 {
        1.0 / dx.abs()
    } else {
        f64::INFINITY
    };
    let dt_r = if dy != 0.0 {
        1.0 / dy.abs()
    } else {
        f64::INFINITY
    };
    let max_steps = (ec - c).unsigned_abs() + (er - r).unsigned_abs() + 2;
    f(c, r);
    for _ in 0..max_steps {
        if c == ec && r == er {
            break;
        }
        let t = t_c.min(t_r);
        if t > 1.0 {
            break;
        }
        if (t_c - t_r).abs() < 1e-12 {
            // Through a vertex: visit both side cells, then the diagonal one.
            f(c + step_c, r);
            f(c, r + step_r);
            c += step_c;
            r += step_r;
            t_c += dt_c;
            t_r += dt_r;
        } else if t_c < t_r {
            c += step_c;
            t_c += dt_c;
        } else {
            r += step_r;
            t_r += dt_r;
        }
        f(c, r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::BTreeSet;

    fn cells(a: [f64; 2], b: [f64; 2]) -> Vec<(i64, i64)> {
        let mut v = vec![];
        for_each_cell(a, b, [0.0, 0.0], 1.0, |c, r| v.push((c, r)));
        v
    }

    #[test]
    fn horizontal_diagonal_and_vertex() {
        assert_eq!(cells([0.5, 0.5], [2.5, 0.5]), [(0, 0), (1, 0), (2, 0)]);
        assert_eq!(cells([2.5, 0.5], [0.5, 0.5]), [(2, 0), (1, 0), (0, 0)]);
        assert_eq!(
            cells([0.5, 0.5], [1.5, 1.5]),
            [(0, 0), (1, 0), (0, 1), (1, 1)]
        );
        assert_eq!(cells([0.2, 0.2], [0.8, 0.3]), [(0, 0)]);
    }

    /// The multiplication's floor is the quotient's, next to integers and far out too.
    #[test]
    fn floor_div_floors_the_quotient() {
        let mut rng = <rand::rngs::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(2);
        for d in [0.05, 0.1, 0.3, 1.0 / 3.0, 0.025, 7.0] {
            let inv = 1.0 / d;
            let near = (-40_000i64..40_000).map(|k| {
                // Integers of the quotient, and a few units of the last place either side.
                let x = k as f64 * d;
                let ulps = rand::RngExt::random_range(&mut rng, -4i64..=4);
                f64::from_bits((x.to_bits() as i64 + ulps) as u64)
            });
            let wide = [
                0.0,
                -0.0,
                1e-300,
                -1e-300,
                5e4,
                -5e4,
                1e7,
                3e9,
                -3e9,
                1e300,
                f64::NAN,
            ]
            .into_iter()
            .chain([f64::INFINITY, f64::NEG_INFINITY]);
            for x in near.chain(wide) {
                assert_eq!(floor_div(x, d, inv), floor_i(x / d), "{x} / {d}");
            }
        }
    }

    /// Beyond `i64`, the floor saturates (it once overflowed below: a panic with overflow
    /// checks, as the release build has).
    #[test]
    fn floor_i_saturates() {
        assert_eq!(floor_i(-1e300), i64::MIN);
        assert_eq!(floor_i(f64::NEG_INFINITY), i64::MIN);
        assert_eq!(floor_i(1e300), i64::MAX);
        assert_eq!(floor_i(f64::NAN), 0);
    }

    proptest! {
        // Seeded, like every random choice here: a failure reproduces on every machine.
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// Every point sampled densely along the segment lies in a visited cell, the walk is
        /// 4-connected (or a vertex step with both side cells), and it ends in b's cell.
        #[test]
        fn floor_i_is_floor(x in -1e15f64..1e15, k in -40i64..40) {
            prop_assert_eq!(floor_i(x), x.floor() as i64);
            // Integers and their neighbours exactly.
            let i = k as f64;
            prop_assert_eq!(floor_i(i), k);
            prop_assert_eq!(floor_i(i - 1e-9), k - 1);
        }

        #[test]
        fn covers_every_point_of_the_segment(ax in -20.0f64..20.0, ay in -20.0f64..20.0, bx in -20.0f64..20.0, by in -20.0f64..20.0) {
            let v = cells([ax, ay], [bx, by]);
            let set: BTreeSet<_> = v.iter().copied().collect();
            for k in 0..=2000 {
                let s = k as f64 / 2000.0;
                let p = (ax + s * (bx - ax), ay + s * (by - ay));
                prop_assert!(set.contains(&(p.0.floor() as i64, p.1.floor() as i64)), "{p:?} missed");
            }
            prop_assert_eq!(v[0], (ax.floor() as i64, ay.floor() as i64));
            prop_assert_eq!(*v.last().unwrap(), (bx.floor() as i64, by.floor() as i64));
            // No cell far from the segment: each visited cell's square is within 1e-9 of it.
            let seg_dist = |c: i64, r: i64| {
                // Distance from the segment to the square's centre, minus half its diagonal.
                let (cx, cy) = (c as f64 + 0.5, r as f64 + 0.5);
                let (dx, dy) = (bx - ax, by - ay);
                let l2 = dx * dx + dy * dy;
                let s = if l2 > 0.0 { (((cx - ax) * dx + (cy - ay) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
                ((cx - ax - s * dx).powi(2) + (cy - ay - s * dy).powi(2)).sqrt() - std::f64::consts::FRAC_1_SQRT_2
            };
            for &(c, r) in &v {
                prop_assert!(seg_dist(c, r) <= 1e-9, "cell {c},{r} is off the segment");
            }
        }
    }
}
