//! The scene as one triangle mesh (floor and every solid) behind parry3d's BVH, and the ground
//! truth footprint map.

use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;

use super::scene::{Scene, Solid};
use crate::geom;
use crate::grid::{Cell, OccupancyGrid};

/// Obstacles count for the ground truth where they overlap this height band above the floor.
pub const GT_BAND_M: [f64; 2] = [0.05, 1.8];

/// Something a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub range_m: f64,
    /// Cosine between the ray and the surface normal (1 head-on).
    pub cos_incidence: f64,
}

/// The ray-casting world.
#[derive(Debug)]
pub struct World {
    mesh: TriMesh,
}

impl World {
    pub fn new(scene: &Scene) -> Result<Self, parry3d::shape::TriMeshBuilderError> {
        let mut verts: Vec<Vector> = Vec::new();
        let mut tris: Vec<[u32; 3]> = Vec::new();
        // The floor, one metre beyond the walls.
        let m = scene.room.wall_thickness_m + 1.0;
        let (lo, hi) = (scene.room.min, scene.room.max);
        let floor = [
            [lo[0] - m, lo[1] - m],
            [hi[0] + m, lo[1] - m],
            [hi[0] + m, hi[1] + m],
            [lo[0] - m, hi[1] + m],
        ];
        let base = verts.len() as u32;
        verts.extend(
            floor
                .iter()
                .map(|p| Vector::new(p[0] as f32, p[1] as f32, 0.0)),
        );
        tris.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]]);
        for s in scene.solids() {
            add_prism(&s, &mut verts, &mut tris);
        }
        let mesh = TriMesh::new(verts, tris)?;
        Ok(World { mesh })
    }

    /// The first surface along a ray from `origin` in direction `dir` (unit), within `max_m`.
    pub fn cast(&self, origin: [f64; 3], dir: [f64; 3], max_m: f64) -> Option<Hit> {
        let o = Vector::new(origin[0] as f32, origin[1] as f32, origin[2] as f32);
        let d = Vector::new(dir[0] as f32, dir[1] as f32, dir[2] as f32);
        let ray = Ray::new(o, d);
        let hit = self
            .mesh
            .cast_local_ray_and_get_normal(&ray, max_m as f32, true)?;
        let cos = f64::from(hit.normal.dot(d).abs()).clamp(0.0, 1.0);
        Some(Hit {
            range_m: f64::from(hit.time_of_impact),
            cos_incidence: cos,
        })
    }
}

fn add_prism(s: &Solid, verts: &mut Vec<Vector>, tris: &mut Vec<[u32; 3]>) {
    let n = s.footprint.len() as u32;
    let base = verts.len() as u32;
    for z in [s.z[0], s.z[1]] {
        verts.extend(
            s.footprint
                .iter()
                .map(|p| Vector::new(p[0] as f32, p[1] as f32, z as f32)),
        );
    }
    for t in geom::triangulate(&s.footprint) {
        let [a, b, c] = t.map(|i| i as u32);
        tris.push([base + n + a, base + n + b, base + n + c]); // top, facing up
        tris.push([base + c, base + b, base + a]); // bottom, facing down
    }
    for i in 0..n {
        let j = (i + 1) % n;
        tris.push([base + i, base + j, base + n + j]);
        tris.push([base + i, base + n + j, base + n + i]);
    }
}

/// The ground truth: every cell that the footprint of a solid overlapping [`GT_BAND_M`] touches
/// is occupied, the rest of the room (walls included) free.
pub fn ground_truth(scene: &Scene) -> OccupancyGrid {
    let res = scene.recording.gt_resolution_m;
    let t = if scene.room.no_walls {
        0.0
    } else {
        scene.room.wall_thickness_m
    };
    let origin = [scene.room.min[0] - t, scene.room.min[1] - t];
    let w = ((scene.room.max[0] + t - origin[0]) / res - 1e-9)
        .ceil()
        .max(1.0) as usize;
    let h = ((scene.room.max[1] + t - origin[1]) / res - 1e-9)
        .ceil()
        .max(1.0) as usize;
    let mut grid = OccupancyGrid::new(origin, res, w, h, Cell::Free);
    for s in scene.solids() {
        if !(s.z[1] > GT_BAND_M[0] && s.z[0] < GT_BAND_M[1]) {
            continue;
        }
        rasterize(&mut grid, &s.footprint);
    }
    grid
}

/// Marks every cell whose interior the polygon overlaps.
pub fn rasterize(grid: &mut OccupancyGrid, poly: &[geom::P2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in poly {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let res = grid.resolution_m;
    let c0 = ((lo[0] - grid.origin[0]) / res).floor().max(0.0) as usize;
    let r0 = ((lo[1] - grid.origin[1]) / res).floor().max(0.0) as usize;
    let c1 = (((hi[0] - grid.origin[0]) / res).ceil().max(0.0) as usize).min(grid.width);
    let r1 = (((hi[1] - grid.origin[1]) / res).ceil().max(0.0) as usize).min(grid.height);
    // Shrinking the cell a hair keeps a face lying on a grid line out of the neighbouring cell.
    let eps = res * 1e-6;
    for row in r0..r1 {
        for col in c0..c1 {
            let (a, b) = grid.cell_box(col, row);
            if geom::intersects_box(poly, [a[0] + eps, a[1] + eps], [b[0] - eps, b[1] - eps]) {
                grid.set(col, row, Cell::Occupied);
            }
        }
    }
}
