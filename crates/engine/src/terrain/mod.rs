//! Terrain: a Perlin fBm heightmap (the `noise` crate) turned into a triangle grid.
//!
//! The patch spans x, z in [−extent/2, +extent/2]; heights are `relief · (fbm + 1) / 2`, so the
//! plain lies between 0 and `relief` metres. Each grid quad is split into two triangles; vertex
//! normals are the normalised average of the unit normals of the adjacent faces.

pub mod ground;
pub mod heightfield;
pub mod heightmap;
pub mod lod;
pub mod material;
pub mod mesh_file;
pub mod nested;

use glam::Vec3;
use rayon::prelude::*;

use crate::math::Aabb;
use crate::scene::Terrain;
pub use ground::Ground;
pub use heightmap::{Heightmap, HeightmapError};
pub use material::Materials;

/// The heightmap of `terrain.heightmap` (read once per file version), or `None` for the
/// Perlin terrain.
pub fn load_heightmap(t: &Terrain) -> Result<Option<std::sync::Arc<Heightmap>>, HeightmapError> {
    if t.heightmap.is_empty() {
        return Ok(None);
    }
    heightmap::load_cached(std::path::Path::new(&t.heightmap)).map(Some)
}

/// A triangle mesh with per-vertex normals, counter-clockwise seen from above (+Y).
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Vertex positions (world, m).
    pub positions: Vec<Vec3>,
    /// Unit vertex normals, averaged over the adjacent triangles.
    pub normals: Vec<Vec3>,
    /// Counter-clockwise triangles (seen from above) as vertex indices.
    pub indices: Vec<[u32; 3]>,
}

impl Mesh {
    /// Builds the triangle grid from heights on an `(n + 1)²` vertex lattice.
    pub fn from_heightmap(n: usize, extent: f32, heights: &[f32]) -> Mesh {
        let verts = n + 1;
        let step = extent / n as f32;
        let half = extent * 0.5;
        let positions: Vec<Vec3> = (0..verts * verts)
            .map(|k| {
                let (i, j) = (k % verts, k / verts);
                Vec3::new(-half + i as f32 * step, heights[k], -half + j as f32 * step)
            })
            .collect();
        let indices = lattice_triangles(n);
        let normals = vertex_normals(&positions, &indices);
        Mesh {
            positions,
            normals,
            indices,
        }
    }

    /// Builds the terrain mesh of a scene's `[terrain]` table: the Perlin fBm, or the heights
    /// of `heightmap` (the file of `terrain.heightmap`, [`load_heightmap`]) when given, with
    /// `terrain.water`, the ground below `terrain.sea_level_m` raised to it (a flat surface).
    pub fn terrain(t: &Terrain, heightmap: Option<std::sync::Arc<Heightmap>>) -> Mesh {
        let n = t.resolution as usize;
        let verts = n + 1;
        let extent = t.extent;
        let ground = Ground::new(t, heightmap);
        let heights: Vec<f32> = (0..verts * verts)
            .into_par_iter()
            .map(|k| {
                let (i, j) = (k % verts, k / verts);
                let x = -extent * 0.5 + extent * i as f64 / n as f64;
                let z = -extent * 0.5 + extent * j as f64 / n as f64;
                ground.height_m(x, z) as f32
            })
            .collect();
        Mesh::from_heightmap(n, extent as f32, &heights)
    }

    /// The same terrain on every second vertex of an `(n + 1)²` lattice (`n` even): positions
    /// and normals taken from this mesh (so the shading keeps the fine mesh's normals), a
    /// quarter of the triangles. `None` when `n` is odd or below 64.
    pub fn coarsened(&self, n: usize) -> Option<Mesh> {
        if !n.is_multiple_of(2) || n < 64 || self.positions.len() != (n + 1) * (n + 1) {
            return None;
        }
        let (verts, m) = (n + 1, n / 2);
        let coarse = m + 1;
        let pick = |k: usize| {
            let (i, j) = (k % coarse, k / coarse);
            2 * j * verts + 2 * i
        };
        let positions: Vec<Vec3> = (0..coarse * coarse)
            .map(|k| self.positions[pick(k)])
            .collect();
        let normals: Vec<Vec3> = (0..coarse * coarse)
            .map(|k| self.normals[pick(k)])
            .collect();
        Some(Mesh {
            positions,
            normals,
            indices: lattice_triangles(m),
        })
    }

    /// Axis-aligned bounds of the vertices.
    pub fn bounds(&self) -> Aabb {
        let (min, max) = self.positions.iter().fold(
            (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        Aabb::new(min, max)
    }
}

/// The two triangles of every quad of an `(n + 1)²` vertex lattice (row-major vertices),
/// counter-clockwise seen from +Y (x right, z toward the viewer below).
pub(crate) fn lattice_triangles(n: usize) -> Vec<[u32; 3]> {
    let verts = n + 1;
    let mut indices = Vec::with_capacity(n * n * 2);
    for j in 0..n {
        for i in 0..n {
            let a = (j * verts + i) as u32;
            let b = a + 1;
            let c = a + verts as u32;
            let d = c + 1;
            indices.push([a, c, b]);
            indices.push([b, c, d]);
        }
    }
    indices
}

/// Vertex normals: the normalised average of the unit normals of the adjacent faces.
/// Degenerate faces (zero area) contribute nothing; an isolated vertex gets +Y.
pub fn vertex_normals(positions: &[Vec3], indices: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = vec![Vec3::ZERO; positions.len()];
    for tri in indices {
        let [a, b, c] = tri.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a);
        let len = n.length();
        if len > 0.0 && len.is_finite() {
            let n = n / len;
            for &i in tri {
                acc[i as usize] += n;
            }
        }
    }
    acc.into_iter()
        .map(|n| n.try_normalize().unwrap_or(Vec3::Y))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_grid_normals_point_up() {
        let m = Mesh::from_heightmap(4, 10.0, &[2.0; 25]);
        assert_eq!(m.indices.len(), 32);
        for n in &m.normals {
            assert!((*n - Vec3::Y).length() < 1e-6);
        }
        // Every face is counter-clockwise seen from above: its normal points up.
        for t in &m.indices {
            let [a, b, c] = t.map(|i| m.positions[i as usize]);
            assert!((b - a).cross(c - a).y > 0.0);
        }
    }

    #[test]
    fn tilted_plane_has_exact_normal() {
        // y = 0.5 x: normal ∝ (−0.5, 1, 0).
        let n = 6;
        let extent = 12.0;
        let heights: Vec<f32> = (0..(n + 1) * (n + 1))
            .map(|k| 0.5 * (-6.0 + 2.0 * (k % (n + 1)) as f32))
            .collect();
        let m = Mesh::from_heightmap(n, extent, &heights);
        let expect = Vec3::new(-0.5, 1.0, 0.0).normalize();
        for nrm in &m.normals {
            assert!((*nrm - expect).length() < 1e-5, "{nrm}");
        }
    }

    #[test]
    fn ridge_vertex_averages_adjacent_faces() {
        // A symmetric roof y = 1 − |x| along x = 0: the ridge normal is +Y, flanks are ±45°.
        let n = 2;
        let heights: Vec<f32> = (0..9).map(|k| 1.0 - ((k % 3) as f32 - 1.0).abs()).collect();
        let m = Mesh::from_heightmap(n, 2.0, &heights);
        let ridge = m.normals[4];
        assert!((ridge - Vec3::Y).length() < 1e-5, "{ridge}");
        let flank = m.normals[3]; // x = −1 edge: only the left faces, slope +1 → (−1, 1, 0)/√2
        assert!((flank - Vec3::new(-1.0, 1.0, 0.0).normalize()).length() < 1e-5);
    }

    #[test]
    fn terrain_is_deterministic_and_within_relief() {
        let t = crate::scene::Scene::default().terrain;
        let mut small = t.clone();
        small.resolution = 32;
        let a = Mesh::terrain(&small, None);
        let b = Mesh::terrain(&small, None);
        assert_eq!(a.positions, b.positions);
        let Aabb { min: lo, max: hi } = a.bounds();
        assert!(lo.y >= 0.0 && hi.y <= small.relief as f32 && hi.y > lo.y);
    }
    #[test]
    fn coarsened_mesh_keeps_every_second_vertex() {
        let t = crate::scene::Scene::default().terrain;
        let n = t.resolution as usize;
        let full = Mesh::terrain(&t, None);
        let coarse = full.coarsened(n).expect("even resolution");
        let c = n / 2 + 1;
        assert_eq!(coarse.positions.len(), c * c);
        assert_eq!(coarse.indices.len(), full.indices.len() / 4);
        // Corners and an interior vertex are the fine mesh's vertices, normals included.
        for (ci, cj) in [(0, 0), (c - 1, 0), (0, c - 1), (c - 1, c - 1), (7, 11)] {
            let (fk, ck) = (2 * cj * (n + 1) + 2 * ci, cj * c + ci);
            assert_eq!(coarse.positions[ck], full.positions[fk]);
            assert_eq!(coarse.normals[ck], full.normals[fk]);
        }
        // Same footprint, and the relief within the fine mesh's.
        let (Aabb { min: lo, max: hi }, Aabb { min: flo, max: fhi }) =
            (coarse.bounds(), full.bounds());
        assert_eq!((lo.x, lo.z, hi.x, hi.z), (flo.x, flo.z, fhi.x, fhi.z));
        assert!(lo.y >= flo.y && hi.y <= fhi.y);
        assert!(
            coarse
                .indices
                .iter()
                .flatten()
                .all(|&i| (i as usize) < c * c)
        );
        assert!(full.coarsened(n - 1).is_none());
    }
}
