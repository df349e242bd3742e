//! Stage one, second half: find the floor in each cloud and label every point with its height
//! above it.
//!
//! RANSAC over planes whose normal lies within `max_tilt_deg` of vertical (PCL's
//! perpendicular-plane model), in the gravity-aligned planning frame. Only points near the
//! floor's height (`prior_floor_z_m` +- `prior_tolerance_m`) are candidates, so a wall, a desk
//! top or a vehicle's roof cannot win however many points it has.
//!
//! The floor's height is the config's `prior_floor_z_m` when set. Otherwise it is found, since
//! in an odometry or sensor frame it is not known in advance (a LiDAR on a car roof has it 1.8 m
//! below): in the first cloud that shows one, the floor is the lowest well-filled level of the
//! points at least `min_drop_below_sensor_m` below the sensor, refined by a plane fit
//! ([`GroundEstimator::find_floor`]), so a desk top, a vehicle's bonnet or a step cannot beat
//! the floor beneath it. Gravity is the planning frame's z. That height, to the nearest
//! decimetre, centres the window in which each cloud's floor plane is then fitted.
//!
//! Hypotheses are scored on a subsample; the iteration count adapts to the best inlier
//! ratio seen (`N = ln(1 - p) / ln(1 - w^3)`); the winner is refitted by least squares on all
//! its inliers. A cloud with too little floor (indoors a VLP-16 sweep may hold a few percent)
//! keeps the last good plane, or the prior. Without TF the candidates are the points at least
//! `min_drop_below_sensor_m` below the sensor, within `no_tf_max_tilt_deg` of the cloud's z,
//! and the cloud is levelled by the plane it finds.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use crate::ingest::SensorCloud;

#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    pub max_tilt_deg: f64,
    pub inlier_threshold_m: f64,
    /// Points within this height of the plane are ground.
    pub ground_tolerance_m: f64,
    /// The floor's height in the planning frame; unset: found from the first clouds.
    pub prior_floor_z_m: Option<f64>,
    pub prior_tolerance_m: f64,
    /// How high the robot's base frame stands above the floor it walks on. Set, the floor is
    /// taken to lie that far under the base where the first cloud was seen (each cloud's plane
    /// is then fitted within `prior_tolerance_m` of it), instead of being found in that cloud:
    /// a first LiDAR sweep that sees no floor, only a box top 0.35 m under the sensor, made
    /// the box top the floor of a whole live session, and the box invisible. Unset for
    /// recordings (a base frame may stand at the floor, as REP 105's `base_footprint`); maps
    /// from Digit's perception streams use Digit's pelvis height unless it is set.
    pub base_height_m: Option<f64>,
    /// The planning frame is level (z up, as Digit's `world` is): once the floor's height is
    /// known, each cloud's floor is a level plane and only its height is fitted. A tilt fitted
    /// to a depth camera's noise over its near patch (0.5 to 2 degrees seen) and carried to a
    /// LiDAR sweep's floor returns 5 m out put them 5 to 20 cm up, in the obstacle band: a
    /// goal 4.4 m away in an empty room became occupied. Off for recordings (an `odom` frame
    /// or a sensor frame may be tilted); maps from Digit's streams turn it on.
    pub level_floor: bool,
    pub min_drop_below_sensor_m: f64,
    pub no_tf_max_tilt_deg: f64,
    pub max_iterations: usize,
    pub confidence: f64,
    pub score_subsample: usize,
    pub min_inliers: usize,
    /// Seed of RANSAC's draws: perception's own, apart from the planner's (`--seed`), so a new
    /// planner seed changes the path, not the map.
    pub seed: u64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        GroundConfig {
            max_tilt_deg: 10.0,
            inlier_threshold_m: 0.04,
            ground_tolerance_m: 0.05,
            prior_floor_z_m: None,
            prior_tolerance_m: 0.3,
            base_height_m: None,
            level_floor: false,
            min_drop_below_sensor_m: 0.3,
            no_tf_max_tilt_deg: 30.0,
            max_iterations: 400,
            confidence: 0.999,
            score_subsample: 2000,
            min_inliers: 150,
            seed: 1,
        }
    }
}

/// `height(p) = normal . p + offset`; the normal is unit and points up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub normal: [f64; 3],
    pub offset: f64,
}

impl Plane {
    pub fn height(&self, p: [f64; 3]) -> f64 {
        self.normal[0] * p[0] + self.normal[1] * p[1] + self.normal[2] * p[2] + self.offset
    }
    /// The plane's z above `(x, y)` (`None` for a vertical plane).
    pub fn z_at(&self, x: f64, y: f64) -> Option<f64> {
        let [a, b, c] = self.normal;
        (c.abs() > 1e-9).then(|| -(a * x + b * y + self.offset) / c)
    }
    pub fn tilt_deg(&self) -> f64 {
        self.normal[2].clamp(-1.0, 1.0).acos().to_degrees()
    }
    fn horizontal(z: f64) -> Plane {
        Plane {
            normal: [0.0, 0.0, 1.0],
            offset: -z,
        }
    }
}

/// Where a cloud's plane came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaneSource {
    Fitted,
    LastGood,
    Prior,
}

/// A point after ground removal: position in the plane of the map and height above the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labelled {
    pub xy: [f64; 2],
    pub h: f64,
}

/// A cloud after ground removal.
#[derive(Debug, Clone)]
pub struct Segmented {
    pub topic: String,
    /// The sensor's marking and clearing range.
    pub max_range_m: f64,
    /// The sensor's range noise (`SensorCloud::noise`).
    pub noise: crate::ingest::RangeNoise,
    /// The sensor: position and height above the floor.
    pub origin: Labelled,
    pub ground: Vec<Labelled>,
    /// Every point that is not ground (heights above or below it).
    pub rest: Vec<Labelled>,
    pub plane: Plane,
    pub source: PlaneSource,
    pub inliers: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GroundError {
    #[error(
        "{topic} message {index}: no ground plane found and no earlier plane or floor height to fall back on"
    )]
    NoGround { topic: String, index: usize },
}

/// The floor's height in the planning frame, and where it came from (in `report.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Floor {
    /// The centre of the window each cloud's floor plane is fitted in.
    pub z_m: f64,
    /// `config`, or the cloud it was found in.
    pub from: String,
    /// The median height of the fitted floor planes under their sensors (set by stage one).
    pub fitted_z_m: Option<f64>,
}

/// Fits the floor cloud by cloud, remembering the last good plane.
#[derive(Debug, Clone)]
pub struct GroundEstimator {
    pub cfg: GroundConfig,
    last_good: Option<Plane>,
    floor: Option<Floor>,
    /// Buffers kept from cloud to cloud (a sweep's would otherwise be allocated, and their
    /// pages faulted in, at every cloud): the floor's candidates, and the labelled points of
    /// the clouds given back (`recycle`).
    cand: Vec<Vector3<f64>>,
    spare: (Vec<Labelled>, Vec<Labelled>),
}

fn plane_through(a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>) -> Option<Plane> {
    let n = (b - a).cross(&(c - a));
    let len = n.norm();
    if len < 1e-9 {
        return None;
    }
    let mut n = n / len;
    if n.z < 0.0 {
        n = -n;
    }
    Some(Plane {
        normal: [n.x, n.y, n.z],
        offset: -n.dot(&a),
    })
}

/// Least-squares plane (smallest principal axis) through points (an iterator walked twice).
fn refit<'a>(points: impl Iterator<Item = &'a Vector3<f64>> + Clone) -> Option<Plane> {
    let len = points.clone().count();
    if len < 3 {
        return None;
    }
    let c = points.clone().sum::<Vector3<f64>>() / len as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let (k, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut n: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    if n.z < 0.0 {
        n = -n;
    }
    let n = n.try_normalize(1e-12)?;
    Some(Plane {
        normal: [n.x, n.y, n.z],
        offset: -n.dot(&c),
    })
}

impl GroundEstimator {
    pub fn new(cfg: GroundConfig) -> Self {
        let floor = cfg.prior_floor_z_m.map(|z| Floor {
            z_m: z,
            from: "config".into(),
            fitted_z_m: None,
        });
        GroundEstimator {
            cfg,
            last_good: None,
            floor,
            cand: Vec::new(),
            spare: Default::default(),
        }
    }

    /// The floor's height, once known.
    pub fn floor(&self) -> Option<&Floor> {
        self.floor.as_ref()
    }

    /// The floor's height for a cloud with TF: known, or found in this cloud.
    fn floor_z(&mut self, cloud: &SensorCloud) -> Option<f64> {
        if let (None, Some(h), Some(b)) = (&self.floor, self.cfg.base_height_m, cloud.base_z) {
            tracing::info!(
                "floor at z = {:.3} m in the planning frame: {h} m under the base at {} message {}",
                b - h,
                cloud.topic,
                cloud.index
            );
            self.floor = Some(Floor {
                z_m: b - h,
                from: format!(
                    "{h} m under the base at {} message {}",
                    cloud.topic, cloud.index
                ),
                fitted_z_m: None,
            });
        }
        if self.floor.is_none() && self.cfg.base_height_m.is_some() && cloud.base_z.is_none() {
            tracing::warn!(
                "[ground] base_height_m is set, but {} message {} has no base pose (no base frame in the transforms): its floor is sought in the cloud",
                cloud.topic,
                cloud.index
            );
        }
        if self.floor.is_none() {
            // A stream of its own (fixed, so still deterministic), so that finding the floor
            // changes no cloud's RANSAC draws.
            let mut own = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0x0f100);
            let pts: Vec<Vector3<f64>> = cloud.points.iter().map(|&p| p.into()).collect();
            let z = self.find_floor(&pts, cloud.origin, &mut own)?;
            tracing::info!(
                "floor at z = {z:.3} m in the planning frame, found in {} message {}",
                cloud.topic,
                cloud.index
            );
            // The level only centres the window each cloud's plane is fitted in: to the nearest
            // decimetre, so that a centimetre's change in the first cloud changes no map.
            self.floor = Some(Floor {
                z_m: (z * 10.0).round() / 10.0,
                from: format!("{} message {}", cloud.topic, cloud.index),
                fitted_z_m: None,
            });
        }
        self.floor.as_ref().map(|f| f.z_m)
    }

    /// The floor's height under a sensor at `origin`. Its level is the lowest 10 cm band of the
    /// points at least `min_drop_below_sensor_m` below the sensor that holds `min_inliers`
    /// points and a twentieth of the fullest band's: nothing is seen through a floor, and
    /// walls put more points in a band than a LiDAR's few floor returns do, so the floor is
    /// neither the fullest band nor the lowest point. Where a plane fitted within
    /// `prior_tolerance_m` of that level (within `max_tilt_deg` of the planning frame's z)
    /// explains half as many points again as the level does flat, the floor is seen tilted, and
    /// its height under the sensor is that plane's, not its far, low edge's.
    pub fn find_floor(
        &self,
        pts: &[Vector3<f64>],
        origin: [f64; 3],
        rng: &mut ChaCha8Rng,
    ) -> Option<f64> {
        const BAND: f64 = 0.05;
        let top = origin[2] - self.cfg.min_drop_below_sensor_m;
        let below: Vec<Vector3<f64>> = pts.iter().filter(|p| p.z < top).copied().collect();
        let lo = below.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        if below.len() < self.cfg.min_inliers || !lo.is_finite() {
            return None;
        }
        let n = ((top - lo) / BAND).floor().min(99_999.0) as usize + 1;
        let mut bins = vec![0usize; n];
        for p in &below {
            bins[(((p.z - lo) / BAND) as usize).min(n - 1)] += 1;
        }
        // A level is two neighbouring bins, so a floor on a bin edge is not split in half.
        let level = |i: usize| bins[i] + bins.get(i + 1).copied().unwrap_or(0);
        let most = (0..n).map(level).max()?;
        let need = self.cfg.min_inliers.max(most / 20);
        let i = (0..n).find(|&i| level(i) >= need)?;
        // The level's mean height.
        let (a, b) = (lo + i as f64 * BAND, lo + (i + 2) as f64 * BAND);
        let in_level: Vec<f64> = below
            .iter()
            .map(|p| p.z)
            .filter(|&z| z >= a && z < b)
            .collect();
        let seed = in_level.iter().sum::<f64>() / in_level.len().max(1) as f64;
        // A tilted plane through the level replaces it only if it explains clearly more points
        // than the level does as a horizontal plane.
        let thr = self.cfg.inlier_threshold_m;
        let flat = below.iter().filter(|p| (p.z - seed).abs() < thr).count();
        let tol = self.cfg.prior_tolerance_m;
        let near: Vec<Vector3<f64>> = below
            .into_iter()
            .filter(|p| (p.z - seed).abs() < tol)
            .collect();
        Some(
            self.ransac(&near, self.cfg.max_tilt_deg, rng)
                .filter(|&(_, n)| 2 * n >= 3 * flat)
                .and_then(|(pl, _)| pl.z_at(origin[0], origin[1]))
                .unwrap_or(seed),
        )
    }

    /// `level_floor`: the level plane at the height that holds the most of `cand` within the
    /// inlier threshold (their mean height); `None` if too few inliers.
    fn level(&self, cand: &[Vector3<f64>]) -> Option<(Plane, usize)> {
        let thr = self.cfg.inlier_threshold_m;
        let mut z: Vec<f64> = cand.iter().map(|p| p.z).collect();
        z.sort_by(f64::total_cmp);
        // The window of 2 thr holding the most heights (two pointers over the sorted heights).
        let (mut best, mut at, mut j) = (0, 0, 0);
        for i in 0..z.len() {
            while z[j] < z[i] - 2.0 * thr {
                j += 1;
            }
            if i + 1 - j > best {
                (best, at) = (i + 1 - j, j);
            }
        }
        if best < self.cfg.min_inliers.max(3) {
            return None;
        }
        let mean = z[at..at + best].iter().sum::<f64>() / best as f64;
        Some((Plane::horizontal(mean), best))
    }

    /// RANSAC over `cand` with the tilt limit; `None` if too few inliers.
    fn ransac(
        &self,
        cand: &[Vector3<f64>],
        max_tilt_deg: f64,
        rng: &mut ChaCha8Rng,
    ) -> Option<(Plane, usize)> {
        let cfg = &self.cfg;
        if cand.len() < cfg.min_inliers.max(3) {
            return None;
        }
        let min_nz = max_tilt_deg.to_radians().cos();
        let stride = cand.len().div_ceil(cfg.score_subsample.max(1));
        let sub: Vec<Vector3<f64>> = cand.iter().step_by(stride).copied().collect();
        let thr = cfg.inlier_threshold_m;
        let score = |pl: &Plane| {
            sub.iter()
                .filter(|p| pl.height([p.x, p.y, p.z]).abs() < thr)
                .count()
        };
        let mut best: Option<(Plane, usize)> = None;
        let mut needed = cfg.max_iterations;
        let mut it = 0;
        while it < needed.min(cfg.max_iterations) {
            it += 1;
            let i = rng.random_range(0..sub.len());
            let j = rng.random_range(0..sub.len());
            let k = rng.random_range(0..sub.len());
            let Some(pl) = plane_through(sub[i], sub[j], sub[k]) else {
                continue;
            };
            if pl.normal[2] < min_nz {
                continue;
            }
            let s = score(&pl);
            if best.is_none_or(|b| s > b.1) {
                best = Some((pl, s));
                let w = s as f64 / sub.len() as f64;
                let denom = (1.0 - w.powi(3)).ln();
                if denom < 0.0 {
                    needed = ((1.0 - cfg.confidence).ln() / denom).ceil().max(1.0) as usize;
                }
            }
        }
        let (pl, _) = best?;
        let fit = refit(
            cand.iter()
                .filter(|p| pl.height([p.x, p.y, p.z]).abs() < thr),
        )?;
        let inl2 = cand
            .iter()
            .filter(|p| fit.height([p.x, p.y, p.z]).abs() < thr)
            .count();
        (fit.normal[2] >= min_nz && inl2 >= cfg.min_inliers).then_some((fit, inl2))
    }

    /// Takes back a cloud's labelled points, whose buffers the next cloud's will fill.
    pub fn recycle(&mut self, seg: Segmented) {
        self.spare = (seg.ground, seg.rest);
    }

    /// Finds the floor of one cloud and labels its points.
    pub fn segment(
        &mut self,
        cloud: &SensorCloud,
        rng: &mut ChaCha8Rng,
    ) -> Result<Segmented, GroundError> {
        let cfg = self.cfg.clone();
        let o = Vector3::from(cloud.origin);
        let pts = cloud.points.iter().map(|&p| Vector3::from(p));
        let floor_z = if cloud.has_tf {
            self.floor_z(cloud)
        } else {
            None
        };
        let mut cand = std::mem::take(&mut self.cand);
        cand.clear();
        let tilt = match floor_z {
            Some(z) => {
                let (lo, hi) = (z - cfg.prior_tolerance_m, z + cfg.prior_tolerance_m);
                cand.extend(pts.clone().filter(|p| p.z > lo && p.z < hi));
                cfg.max_tilt_deg
            }
            None if cloud.has_tf => cfg.max_tilt_deg,
            None => {
                let top = o.z - cfg.min_drop_below_sensor_m;
                cand.extend(pts.clone().filter(|p| p.z < top));
                cfg.no_tf_max_tilt_deg
            }
        };
        let fitted = match floor_z {
            Some(_) if cfg.level_floor => self.level(&cand),
            _ => self.ransac(&cand, tilt, rng),
        };
        self.cand = cand;
        let fitted = fitted.filter(|(pl, _)| {
            // With TF, the plane must pass near the floor under the sensor too.
            floor_z.is_none_or(|z| pl.height([o.x, o.y, z]).abs() <= cfg.prior_tolerance_m)
        });
        let (plane, source, inliers) = match (fitted, self.last_good, floor_z) {
            (Some((pl, n)), _, _) => {
                self.last_good = Some(pl);
                (pl, PlaneSource::Fitted, n)
            }
            (None, Some(pl), _) => (pl, PlaneSource::LastGood, 0),
            (None, None, Some(z)) => (Plane::horizontal(z), PlaneSource::Prior, 0),
            (None, None, None) => {
                return Err(GroundError::NoGround {
                    topic: cloud.topic.clone(),
                    index: cloud.index,
                });
            }
        };
        // Without TF, level the cloud: rotate the plane's normal onto z.
        let level = if cloud.has_tf {
            Rotation3::identity()
        } else {
            let n = Unit::new_normalize(Vector3::from(plane.normal));
            Rotation3::rotation_between(&n, &Vector3::z_axis()).unwrap_or_else(Rotation3::identity)
        };
        let label = |p: &Vector3<f64>| {
            let q = level * p;
            Labelled {
                xy: [q.x, q.y],
                h: plane.height([p.x, p.y, p.z]),
            }
        };
        let (mut ground, mut rest) = std::mem::take(&mut self.spare);
        ground.clear();
        rest.clear();
        for p in pts {
            let l = label(&p);
            if l.h.abs() <= cfg.ground_tolerance_m {
                ground.push(l);
            } else {
                rest.push(l);
            }
        }
        Ok(Segmented {
            topic: cloud.topic.clone(),
            max_range_m: cloud.max_range_m,
            noise: cloud.noise,
            origin: label(&o),
            ground,
            rest,
            plane,
            source,
            inliers,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn cloud(points: Vec<[f64; 3]>, has_tf: bool) -> SensorCloud {
        SensorCloud {
            topic: "/t".into(),
            index: 0,
            stamp_ns: 0,
            frame_id: "s".into(),
            points,
            origin: [0.0, 0.0, if has_tf { 1.3 } else { 0.0 }],
            kind: crate::ingest::SensorKind::Lidar,
            max_range_m: 12.0,
            noise: Default::default(),
            has_tf,
            base_z: None,
        }
    }

    /// A tilted floor, a big wall and a desk top: the floor wins.
    #[test]
    fn finds_a_tilted_floor_among_walls_and_desks() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut pts = vec![];
        let tilt = 3f64.to_radians();
        for i in 0..60 {
            for j in 0..60 {
                let (x, y) = (i as f64 * 0.07, j as f64 * 0.07);
                pts.push([x, y, 0.02 + x * tilt.tan() * 0.5]); // floor: 3,600 points
            }
        }
        for i in 0..200 {
            for k in 0..100 {
                pts.push([5.0, i as f64 * 0.02, k as f64 * 0.05]); // wall: 20,000 points
                pts.push([1.0 + i as f64 * 0.005, 2.0 + k as f64 * 0.005, 0.75]); // desk
            }
        }
        let mut g = GroundEstimator::new(GroundConfig::default());
        let s = g.segment(&cloud(pts, true), &mut rng).unwrap();
        assert_eq!(s.source, PlaneSource::Fitted);
        assert!(
            (s.plane.tilt_deg() - 1.5).abs() < 0.25,
            "{}",
            s.plane.tilt_deg()
        );
        assert!(
            s.ground.len() >= 3600 && s.ground.len() <= 4000,
            "{}",
            s.ground.len()
        );
        // The desk top is 0.75 m up (less the tilt), the wall's foot is ground-adjacent.
        assert!(s.rest.iter().any(|p| (p.h - 0.7).abs() < 0.06));
        // A cloud with no floor keeps the last good plane.
        let s2 = g
            .segment(&cloud(vec![[1.0, 1.0, 1.0]; 10], true), &mut rng)
            .unwrap();
        assert_eq!((s2.source, s2.plane), (PlaneSource::LastGood, s.plane));
    }

    #[test]
    fn no_floor_and_no_prior_is_an_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut g = GroundEstimator::new(GroundConfig::default());
        assert!(
            g.segment(&cloud(vec![[1.0, 1.0, 1.0]; 10], false), &mut rng)
                .is_err()
        );
        // With TF but no floor in sight and none configured: still an error...
        assert!(
            g.segment(&cloud(vec![[1.0, 1.0, 1.0]; 10], true), &mut rng)
                .is_err()
        );
        // ...and with the floor's height configured, that height.
        let mut g = GroundEstimator::new(GroundConfig {
            prior_floor_z_m: Some(0.0),
            ..Default::default()
        });
        let with_tf = g
            .segment(&cloud(vec![[1.0, 1.0, 1.0]; 10], true), &mut rng)
            .unwrap();
        assert_eq!(with_tf.source, PlaneSource::Prior);
    }

    /// The floor is the lowest well-filled level below the sensor, not the fullest one: a wall
    /// and a desk top hold more points than a LiDAR's sparse floor returns.
    #[test]
    fn finds_the_floor_beneath_walls_and_desks() {
        let mut pts = vec![];
        for i in 0..300 {
            // Sparse floor returns 1.8 m below the sensor, a few noisy points under it.
            let (x, y) = ((i % 20) as f64 * 0.4 - 4.0, (i / 20) as f64 * 0.4 - 3.0);
            pts.push(Vector3::new(x, y, -1.8 + 0.01 * ((i % 5) as f64 - 2.0)));
        }
        for i in 0..20 {
            pts.push(Vector3::new(
                i as f64 * 0.37,
                (i % 7) as f64 - 3.0,
                -2.4 - i as f64 * 0.05,
            ));
        }
        for i in 0..3000 {
            pts.push(Vector3::new(
                5.0,
                i as f64 * 0.003,
                -1.8 + (i % 170) as f64 * 0.01,
            )); // wall
            let (x, y) = (1.0 + (i % 50) as f64 * 0.02, 3.0 + (i / 50) as f64 * 0.02);
            pts.push(Vector3::new(x, y, -1.05)); // desk top
        }
        let mut g = GroundEstimator::new(GroundConfig::default());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let z = g.find_floor(&pts, [0.0; 3], &mut rng).unwrap();
        assert!((z + 1.8).abs() < 0.02, "{z}");
        assert_eq!(
            g.find_floor(&pts[..100], [0.0; 3], &mut rng),
            None,
            "too few points"
        );
        let mut c = cloud(pts.iter().map(|p| [p.x, p.y, p.z]).collect(), true);
        c.origin = [0.0, 0.0, 0.0];
        let s = g.segment(&c, &mut rng).unwrap();
        assert_eq!(g.floor().map(|f| f.z_m), Some(-1.8));
        assert!(
            (s.plane.height([0.0, 2.0, -1.8])).abs() < 0.03,
            "{:?}",
            s.plane
        );
    }
}
