//! What each sensor returns from a pose: the beam pattern, the noise and the point layout of
//! the driver that publishes it.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use super::scene::{Noise, Sensor};
use super::world::World;
use crate::msg::{Datatype, Header, PointCloud2, PointField};

/// The VLP-16's laser elevations, degrees, indexed by ring (ring 0 lowest): -15 to +15 by 2.
pub fn vlp16_elevations_deg() -> [f64; 16] {
    std::array::from_fn(|ring| -15.0 + 2.0 * ring as f64)
}

/// The VLP-16 fires its lasers in this order within one firing (interleaved elevations).
const VLP16_FIRING_ORDER: [usize; 16] = [0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15];

/// Revolutions per second of the VLP-16.
pub const VLP16_RATE_HZ: f64 = 10.0;

/// A standard normal draw (Box-Muller), from the caller's seeded generator.
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The body frame (x forward) to the optical frame (z forward, x right, y down).
pub fn body_from_optical() -> Isometry3<f64> {
    let half_pi = std::f64::consts::FRAC_PI_2;
    Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_euler_angles(-half_pi, 0.0, -half_pi),
    )
}

/// Renders one cloud of `sensor`, whose published frame sits at `map_from_sensor`.
pub fn render(
    sensor: &Sensor,
    world: &World,
    map_from_sensor: &Isometry3<f64>,
    header: Header,
    noise: &Noise,
    rng: &mut ChaCha8Rng,
) -> PointCloud2 {
    render_moving(sensor, world, &|_| *map_from_sensor, header, noise, rng)
}

/// Renders one cloud of `sensor` on a moving robot: `sensor_at(t)` places its frame `t`
/// seconds into the sweep (a VLP-16 takes 0.1 s; each point is in the sensor's frame at its
/// own time, as the driver reports it). A depth camera's frame is taken at once, at t = 0.
pub fn render_moving(
    sensor: &Sensor,
    world: &World,
    sensor_at: &dyn Fn(f64) -> Isometry3<f64>,
    header: Header,
    noise: &Noise,
    rng: &mut ChaCha8Rng,
) -> PointCloud2 {
    let map_from_sensor = &sensor_at(0.0);
    match sensor {
        Sensor::Vlp16 {
            min_range_m,
            max_range_m,
            azimuth_step_deg,
            ..
        } => render_vlp16(
            world,
            sensor_at,
            header,
            noise,
            *min_range_m,
            *max_range_m,
            *azimuth_step_deg,
            rng,
        ),
        Sensor::Depth {
            width,
            height,
            hfov_deg,
            vfov_deg,
            min_range_m,
            max_range_m,
            ..
        } => render_depth(
            world,
            map_from_sensor,
            header,
            noise,
            (*width, *height),
            (*hfov_deg, *vfov_deg),
            (*min_range_m, *max_range_m),
            rng,
        ),
    }
}

fn cast_from(
    world: &World,
    map_from_sensor: &Isometry3<f64>,
    dir_sensor: Vector3<f64>,
    max: f64,
) -> Option<super::world::Hit> {
    let o = map_from_sensor.translation.vector;
    let d = map_from_sensor.rotation * dir_sensor;
    world.cast([o.x, o.y, o.z], [d.x, d.y, d.z], max)
}

/// Fields x, y, z, intensity (float32), ring (uint16), time (float32): point_step 22, as the
/// ROS 2 velodyne driver's `velodyne_pointcloud` publishes them. Points without a return are
/// left out (an unorganised, dense cloud).
#[allow(clippy::too_many_arguments)]
fn render_vlp16(
    world: &World,
    sensor_at: &dyn Fn(f64) -> Isometry3<f64>,
    header: Header,
    noise: &Noise,
    min_m: f64,
    max_m: f64,
    step_deg: f64,
    rng: &mut ChaCha8Rng,
) -> PointCloud2 {
    let elev = vlp16_elevations_deg();
    let n_az = (360.0 / step_deg).round() as usize;
    let mut data = Vec::with_capacity(n_az * 16 * 22);
    let mut n = 0u32;
    for a in 0..n_az {
        // The head spins clockwise seen from above: azimuth decreases in the REP-103 frame.
        let az = -(a as f64 * step_deg).to_radians();
        let t_s = a as f64 / n_az as f64 / VLP16_RATE_HZ;
        let t = t_s as f32;
        let map_from_sensor = &sensor_at(t_s);
        for &ring in &VLP16_FIRING_ORDER {
            let el = elev[ring].to_radians();
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let Some(hit) = cast_from(world, map_from_sensor, dir, max_m) else {
                continue;
            };
            if rng.random::<f64>() < noise.lidar_dropout {
                continue;
            }
            let r = hit.range_m + noise.lidar_range_sigma_m * gauss(rng);
            if !(r >= min_m && r <= max_m) {
                continue;
            }
            let p = dir * r;
            let intensity = (20.0 + 80.0 * hit.cos_incidence) as f32;
            for v in [p.x as f32, p.y as f32, p.z as f32, intensity] {
                data.extend_from_slice(&v.to_le_bytes());
            }
            data.extend_from_slice(&(ring as u16).to_le_bytes());
            data.extend_from_slice(&t.to_le_bytes());
            n += 1;
        }
    }
    PointCloud2 {
        header,
        height: 1,
        width: n,
        fields: vec![
            PointField::new("x", 0, Datatype::F32),
            PointField::new("y", 4, Datatype::F32),
            PointField::new("z", 8, Datatype::F32),
            PointField::new("intensity", 12, Datatype::F32),
            PointField::new("ring", 16, Datatype::U16),
            PointField::new("time", 18, Datatype::F32),
        ],
        is_bigendian: false,
        point_step: 22,
        row_step: 22 * n,
        data,
        is_dense: true,
    }
}

/// An organised `height x width` cloud in the optical frame, fields x, y, z (float32) and 4
/// bytes of padding (point_step 16), NaN where there is no return, as the RealSense driver
/// publishes after its decimation filter. Depth noise grows with depth squared.
#[allow(clippy::too_many_arguments)]
fn render_depth(
    world: &World,
    map_from_optical: &Isometry3<f64>,
    header: Header,
    noise: &Noise,
    (w, h): (u32, u32),
    (hfov, vfov): (f64, f64),
    (min_m, max_m): (f64, f64),
    rng: &mut ChaCha8Rng,
) -> PointCloud2 {
    let fx = f64::from(w) / 2.0 / (hfov.to_radians() / 2.0).tan();
    let fy = f64::from(h) / 2.0 / (vfov.to_radians() / 2.0).tan();
    let (cx, cy) = (f64::from(w) / 2.0, f64::from(h) / 2.0);
    let mut data = Vec::with_capacity((w * h * 16) as usize);
    for v in 0..h {
        for u in 0..w {
            // A pixel's ray with unit depth, then normalised for the cast.
            let ray = Vector3::new(
                (f64::from(u) + 0.5 - cx) / fx,
                (f64::from(v) + 0.5 - cy) / fy,
                1.0,
            );
            let len = ray.norm();
            // Range along the ray converts to depth (z) by the ray's length at unit depth.
            let depth = cast_from(world, map_from_optical, ray / len, max_m * len)
                .map(|hit| hit.range_m / len);
            let p = match depth {
                Some(z) if z >= min_m && z <= max_m => {
                    let zn = z + noise.depth_sigma_per_m2 * z * z * gauss(rng);
                    Point3::from(ray * zn)
                }
                _ => Point3::new(f64::NAN, f64::NAN, f64::NAN),
            };
            for c in [p.x as f32, p.y as f32, p.z as f32, 0.0] {
                data.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    PointCloud2 {
        header,
        height: h,
        width: w,
        fields: vec![
            PointField::new("x", 0, Datatype::F32),
            PointField::new("y", 4, Datatype::F32),
            PointField::new("z", 8, Datatype::F32),
        ],
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * w,
        data,
        is_dense: false,
    }
}

/// A robot patrolling an ellipse of a scene, seen by its VLP-16 (`patrol`).
#[derive(Debug, Clone)]
pub struct Patrol {
    /// The VLP-16's mount on the base.
    pub base_from_sensor: Isometry3<f64>,
    /// Each pose of the lap: the base in the map, and the sweep there (points in the
    /// sensor's frame, float32; beams without a return left out).
    pub sweeps: Vec<(Isometry3<f64>, Vec<[f32; 3]>)>,
}

/// `poses` sweeps of `scene`'s VLP-16 from a base walking once round the ellipse at `centre`
/// with semi-axes `radii`, facing along it, each rendered at its pose standing still; `None`
/// when the scene has no VLP-16.
pub fn patrol(
    scene: &super::Scene,
    world: &World,
    centre: [f64; 2],
    radii: [f64; 2],
    poses: usize,
    rng: &mut ChaCha8Rng,
) -> Option<Patrol> {
    let lidar = scene
        .sensors
        .iter()
        .find(|s| matches!(s, Sensor::Vlp16 { .. }))?;
    let (xyz, rpy) = lidar.mount();
    let base_from_sensor = Isometry3::from_parts(
        nalgebra::Translation3::new(xyz[0], xyz[1], xyz[2]),
        nalgebra::UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    );
    let mut sweeps = Vec::with_capacity(poses);
    for k in 0..poses {
        let a = k as f64 / poses as f64 * std::f64::consts::TAU;
        let base = Isometry3::new(
            Vector3::new(
                centre[0] + radii[0] * a.cos(),
                centre[1] + radii[1] * a.sin(),
                scene.trajectory.base_height_m,
            ),
            Vector3::new(0.0, 0.0, a + std::f64::consts::FRAC_PI_2),
        );
        let at = base * base_from_sensor;
        let cloud = render_moving(lidar, world, &|_| at, Header::default(), &scene.noise, rng);
        let mut pts = vec![];
        cloud
            .for_each_point(["x", "y", "z"], |[x, y, z]| {
                if x.is_finite() && y.is_finite() && z.is_finite() {
                    pts.push([x as f32, y as f32, z as f32]);
                }
            })
            .ok()?;
        sweeps.push((base, pts));
    }
    Some(Patrol {
        base_from_sensor,
        sweeps,
    })
}
