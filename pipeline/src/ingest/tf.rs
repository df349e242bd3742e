//! A transform tree with time: static edges hold for all time, dynamic edges are interpolated
//! between their samples (linear translation, slerp rotation) and never extrapolated beyond a
//! small tolerance, as tf2 does.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::msg::Transform;

/// The largest translation accepted (m): beyond it a transform is a corrupt value, not a
/// place a robot walks (and metre coordinates lose a cell's precision).
pub const MAX_TRANSLATION_M: f64 = crate::grid::MAX_COORD_M;

/// `parent_from_child` as an isometry. As tf2 does, a quaternion whose squared norm is more than
/// 0.01 from 1 is refused (a float32 round trip is normalised); so is a non-finite value or a
/// translation beyond [`MAX_TRANSLATION_M`].
pub fn isometry(t: &Transform) -> Option<Isometry3<f64>> {
    let [x, y, z, w] = t.rotation_xyzw;
    let q = Quaternion::new(w, x, y, z);
    let n2 = q.norm_squared();
    if !((n2 - 1.0).abs() <= 0.01)
        || t.translation
            .iter()
            .any(|v| !(v.abs() <= MAX_TRANSLATION_M))
    {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(t.translation[0], t.translation[1], t.translation[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[derive(Debug, Clone, Default)]
struct Edge {
    parent: String,
    fixed: Option<Isometry3<f64>>,
    /// Samples by time stamp (ns).
    samples: BTreeMap<u64, Isometry3<f64>>,
}

/// Why a lookup failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TfError {
    #[error("no transform connects `{from}` to `{to}`")]
    Unconnected { from: String, to: String },
    #[error(
        "transform `{parent}` -> `{child}` has no sample near t = {t_ns} ns (samples span {first_ns}..{last_ns})"
    )]
    OutOfRange {
        parent: String,
        child: String,
        t_ns: u64,
        first_ns: u64,
        last_ns: u64,
    },
}

/// The buffer of every transform seen, keyed by child frame (a frame has one parent).
#[derive(Debug, Clone, Default)]
pub struct TfTree {
    edges: HashMap<String, Edge>,
    /// How far beyond the first or last sample a lookup may reach (ns).
    pub tolerance_ns: u64,
}

impl TfTree {
    pub fn new(tolerance_ns: u64) -> Self {
        TfTree {
            edges: HashMap::new(),
            tolerance_ns,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// Adds `parent_from_child`; `stamp_ns` is ignored for static transforms.
    pub fn insert(
        &mut self,
        parent: &str,
        child: &str,
        stamp_ns: u64,
        t: Isometry3<f64>,
        is_static: bool,
    ) {
        let e = self.edges.entry(child.to_string()).or_default();
        e.parent = parent.to_string();
        if is_static {
            e.fixed = Some(t);
        } else {
            e.samples.insert(stamp_ns, t);
        }
    }

    /// Every frame named, sorted.
    pub fn frames(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .edges
            .iter()
            .flat_map(|(c, e)| [c.clone(), e.parent.clone()])
            .collect();
        v.sort();
        v.dedup();
        v
    }

    /// Parent of each child, sorted by child.
    pub fn edges(&self) -> Vec<(String, String, bool)> {
        let mut v: Vec<_> = self
            .edges
            .iter()
            .map(|(c, e)| (e.parent.clone(), c.clone(), e.fixed.is_some()))
            .collect();
        v.sort();
        v
    }

    /// Whether any transform names `frame`, as parent or child.
    pub fn has_frame(&self, frame: &str) -> bool {
        self.edges.contains_key(frame) || self.edges.values().any(|e| e.parent == frame)
    }

    /// The root of the tree holding `frame` (`frame` itself when nothing is above it; `None`
    /// on a cycle).
    pub fn root_of(&self, frame: &str) -> Option<String> {
        let mut f = frame;
        for _ in 0..=self.edges.len() {
            match self.edges.get(f) {
                Some(e) => f = &e.parent,
                None => return Some(f.to_string()),
            }
        }
        None
    }

    /// The newest sample of any dynamic edge.
    pub fn newest_ns(&self) -> Option<u64> {
        self.edges
            .values()
            .filter_map(|e| e.samples.last_key_value().map(|(&t, _)| t))
            .max()
    }

    /// The latest sample time of a dynamic edge on the chain from `frame` up to the root.
    pub fn latest_ns(&self, frame: &str) -> Option<u64> {
        let mut f = frame;
        let mut latest: Option<u64> = None;
        for _ in 0..self.edges.len() + 1 {
            let Some(e) = self.edges.get(f) else { break };
            if e.fixed.is_none()
                && let Some((&t, _)) = e.samples.last_key_value()
            {
                latest = Some(latest.map_or(t, |l| l.min(t)));
            }
            f = &e.parent;
        }
        latest
    }

    fn edge_at(&self, child: &str, e: &Edge, t_ns: u64) -> Result<Isometry3<f64>, TfError> {
        if let Some(f) = e.fixed {
            return Ok(f);
        }
        let out = || {
            let first = e.samples.first_key_value().map_or(0, |s| *s.0);
            let last = e.samples.last_key_value().map_or(0, |s| *s.0);
            TfError::OutOfRange {
                parent: e.parent.clone(),
                child: child.to_string(),
                t_ns,
                first_ns: first,
                last_ns: last,
            }
        };
        let before = e.samples.range(..=t_ns).next_back();
        let after = e.samples.range(t_ns..).next();
        match (before, after) {
            (Some((&ta, a)), Some((&tb, b))) => {
                if ta == tb {
                    return Ok(*a);
                }
                let s = (t_ns - ta) as f64 / (tb - ta) as f64;
                Ok(a.lerp_slerp(b, s))
            }
            (Some((&ta, a)), None) if t_ns - ta <= self.tolerance_ns => Ok(*a),
            (None, Some((&tb, b))) if tb - t_ns <= self.tolerance_ns => Ok(*b),
            _ => Err(out()),
        }
    }

    /// `root_from_frame` and the root's name.
    fn to_root(&self, frame: &str, t_ns: u64) -> Result<(Isometry3<f64>, String), TfError> {
        let mut acc = Isometry3::identity();
        let mut f = frame.to_string();
        // A chain longer than the number of edges has a cycle.
        for _ in 0..=self.edges.len() {
            let Some(e) = self.edges.get(&f) else {
                return Ok((acc, f));
            };
            acc = self.edge_at(&f, e, t_ns)? * acc;
            f = e.parent.clone();
        }
        Err(TfError::Unconnected {
            from: frame.to_string(),
            to: "(a cycle)".into(),
        })
    }

    /// `target_from_source` at `t_ns`.
    pub fn lookup(&self, target: &str, source: &str, t_ns: u64) -> Result<Isometry3<f64>, TfError> {
        let (root_from_source, r1) = self.to_root(source, t_ns)?;
        let (root_from_target, r2) = self.to_root(target, t_ns)?;
        if r1 != r2 {
            return Err(TfError::Unconnected {
                from: source.to_string(),
                to: target.to_string(),
            });
        }
        Ok(root_from_target.inverse() * root_from_source)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    fn yaw(x: f64, y: f64, a: f64) -> Isometry3<f64> {
        Isometry3::new(Vector3::new(x, y, 0.0), Vector3::new(0.0, 0.0, a))
    }

    #[test]
    fn interpolates_and_chains() {
        let mut tf = TfTree::new(0);
        tf.insert("map", "base", 0, yaw(0.0, 0.0, 0.0), false);
        tf.insert("map", "base", 1000, yaw(2.0, 0.0, 1.0), false);
        tf.insert("base", "lidar", 0, yaw(0.5, 0.0, 0.0), true);
        let t = tf.lookup("map", "lidar", 500).unwrap();
        let p = t * Point3::origin();
        let expect = yaw(1.0, 0.0, 0.5) * Point3::new(0.5, 0.0, 0.0);
        assert!((p - expect).norm() < 1e-12);
        let inv = tf.lookup("lidar", "map", 500).unwrap();
        assert!(((inv * t).to_homogeneous() - nalgebra::Matrix4::identity()).norm() < 1e-12);
        assert!(matches!(
            tf.lookup("map", "lidar", 1001),
            Err(TfError::OutOfRange { .. })
        ));
        assert!(matches!(
            tf.lookup("map", "camera", 10),
            Err(TfError::Unconnected { .. })
        ));
        assert_eq!(tf.latest_ns("lidar"), Some(1000));
        assert_eq!(tf.frames(), ["base", "lidar", "map"]);
        assert_eq!(tf.root_of("lidar").as_deref(), Some("map"));
        assert_eq!(tf.root_of("elsewhere").as_deref(), Some("elsewhere"));
        assert!(tf.has_frame("map") && tf.has_frame("lidar") && !tf.has_frame("odom"));
        assert_eq!(tf.newest_ns(), Some(1000));
    }

    #[test]
    fn bad_quaternions_are_refused() {
        assert!(
            isometry(&Transform {
                translation: [0.0; 3],
                rotation_xyzw: [0.0; 4]
            })
            .is_none()
        );
        // As tf2: a squared norm more than 0.01 from 1 is refused, a nearer one normalised.
        let q = |w: f64| Transform {
            translation: [1.0, 0.0, 0.0],
            rotation_xyzw: [0.0, 0.0, 0.0, w],
        };
        assert!(isometry(&q(2.0)).is_none());
        assert!(isometry(&q(1.006)).is_none());
        let t = isometry(&q(1.004)).unwrap();
        assert!((t.rotation.angle()).abs() < 1e-12);
        // A translation beyond 1e6 m (a corrupt value) is refused.
        let far = Transform {
            translation: [2e6, 0.0, 0.0],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        assert!(isometry(&far).is_none());
    }
}
