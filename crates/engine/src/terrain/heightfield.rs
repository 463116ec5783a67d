//! Ray queries against the terrain mesh: the path tracer sees the same triangles the
//! rasterizer draws.
//!
//! The mesh is a regular lattice, so a ray walks its cells in order with a 2D DDA over
//! (x, z), skips a cell whose highest vertex lies below the ray's lowest point across it,
//! and tests the cell's two triangles (Möller–Trumbore) otherwise. The first hit is the
//! nearest, because cells are visited in ray order.

use glam::Vec3;

use super::{Ground, Mesh};
use crate::math::{Aabb, Ray};

/// Where a ray meets the terrain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceHit {
    /// Ray parameter of the hit (m).
    pub t: f32,
    /// The point hit (world, m).
    pub point: Vec3,
    /// The shading normal: the vertex normals interpolated barycentrically (the normals the
    /// rasterizer's Gouraud shading is built from).
    pub shading_normal: Vec3,
    /// The triangle's own unit normal (points up: the mesh is a heightfield).
    pub geometric_normal: Vec3,
}

/// The terrain lattice, ready for ray queries.
#[derive(Clone, Debug)]
pub struct Heightfield {
    /// Cells per side.
    n: usize,
    /// Lower x, z corner of the lattice.
    origin: [f32; 2],
    /// Cell size (m).
    step: f32,
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    /// The highest vertex of each cell, row-major.
    cell_max: Vec<f32>,
    bounds: Aabb,
}

impl Heightfield {
    /// The heightfield of a lattice mesh ([`Mesh::from_heightmap`]); `None` when `mesh` is
    /// not a square lattice of at least one cell.
    pub fn from_lattice(mesh: &Mesh) -> Option<Heightfield> {
        let verts = (mesh.positions.len() as f64).sqrt().round() as usize;
        if verts < 2 || verts * verts != mesh.positions.len() || mesh.normals.len() != verts * verts
        {
            return None;
        }
        let step = mesh.positions[1].x - mesh.positions[0].x;
        if step.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        Some(Heightfield::of_positions(
            verts - 1,
            mesh.positions.clone(),
            mesh.normals.clone(),
        ))
    }

    /// The heightfield of a lattice's `(n + 1)²` vertices, row-major from the lower corner.
    fn of_positions(n: usize, positions: Vec<Vec3>, normals: Vec<Vec3>) -> Heightfield {
        let verts = n + 1;
        let p0 = positions[0];
        let step = positions[1].x - p0.x;
        let cell_max = (0..n * n)
            .map(|c| {
                let (i, j) = (c % n, c / n);
                let k = j * verts + i;
                [k, k + 1, k + verts, k + verts + 1]
                    .map(|v| positions[v].y)
                    .into_iter()
                    .fold(f32::MIN, f32::max)
            })
            .collect();
        let bounds = positions.iter().fold(Aabb::new(p0, p0), |b, p| {
            Aabb::new(b.min.min(*p), b.max.max(*p))
        });
        Heightfield {
            n,
            origin: [p0.x, p0.z],
            step,
            positions,
            normals,
            cell_max,
            bounds,
        }
    }

    /// The lattice of `cells` × `cells` cells `step_m` wide from the lower corner `origin`
    /// (x, z), its vertices on `ground`'s surface ([`Ground::surface_y`]) and its normals from
    /// central differences over one cell, a ring of samples beyond the edge included: the
    /// normals of a level of the horizon's ground for ray queries
    /// ([`super::nested::NestedHeightfield`]).
    pub fn sample(ground: &Ground, origin: [f64; 2], step_m: f64, cells: usize) -> Heightfield {
        use rayon::prelude::*;
        let n = cells.max(1);
        let verts = n + 1;
        // Heights with a ring beyond the edge, for the edge vertices' normals.
        let side = verts + 2;
        let ys: Vec<f64> = (0..side * side)
            .into_par_iter()
            .map(|k| {
                let (i, j) = ((k % side) as f64 - 1.0, (k / side) as f64 - 1.0);
                ground.surface_y(origin[0] + i * step_m, origin[1] + j * step_m)
            })
            .collect();
        let y = |i: usize, j: usize| ys[(j + 1) * side + i + 1];
        let (mut positions, mut normals) = (
            Vec::with_capacity(verts * verts),
            Vec::with_capacity(verts * verts),
        );
        for j in 0..verts {
            for i in 0..verts {
                positions.push(Vec3::new(
                    (origin[0] + i as f64 * step_m) as f32,
                    y(i, j) as f32,
                    (origin[1] + j as f64 * step_m) as f32,
                ));
                // y(i ± 1) reads the ring at the edges: indices shift by one.
                let at = |di: isize, dj: isize| {
                    ys[((j as isize + 1 + dj) as usize) * side + (i as isize + 1 + di) as usize]
                };
                let dx = (at(1, 0) - at(-1, 0)) / (2.0 * step_m);
                let dz = (at(0, 1) - at(0, -1)) / (2.0 * step_m);
                normals.push(Vec3::new(-dx as f32, 1.0, -dz as f32).normalize());
            }
        }
        Heightfield::of_positions(n, positions, normals)
    }

    /// The surface's height (world y) and shading normal above `(x, z)` on the lattice's
    /// triangles, `None` outside its footprint.
    pub fn surface_at(&self, x: f32, z: f32) -> Option<(f32, Vec3)> {
        let (u, v) = (
            (x - self.origin[0]) / self.step,
            (z - self.origin[1]) / self.step,
        );
        let n = self.n as f32;
        if !(0.0..=n).contains(&u) || !(0.0..=n).contains(&v) {
            return None;
        }
        let (i, j) = (
            (u.floor() as usize).min(self.n - 1),
            (v.floor() as usize).min(self.n - 1),
        );
        let (fu, fv) = (u - i as f32, v - j as f32);
        let verts = self.n + 1;
        let a = j * verts + i;
        let (b, c, d) = (a + 1, a + verts, a + verts + 1);
        // The cell's triangles `[a, c, b]` (u + v ≤ 1) and `[b, c, d]`, as the mesh splits it.
        let (k, w) = if fu + fv <= 1.0 {
            ([a, b, c], [1.0 - fu - fv, fu, fv])
        } else {
            ([d, c, b], [fu + fv - 1.0, 1.0 - fu, 1.0 - fv])
        };
        let y = (0..3).map(|m| self.positions[k[m]].y * w[m]).sum();
        let normal = (0..3)
            .map(|m| self.normals[k[m]] * w[m])
            .sum::<Vec3>()
            .normalize_or(Vec3::Y);
        Some((y, normal))
    }

    /// The lattice's footprint (world, m) and height range.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }

    /// The nearest hit of `ray` with parameter in `(t_min, t_max)`, if any.
    pub fn intersect(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<SurfaceHit> {
        let (a, b) = self.bounds.intersect_per_axis(ray, t_max)?;
        let (t_start, t_end) = (a.max(t_min), b.min(t_max));
        if t_end < t_start {
            return None;
        }
        let n = self.n as i64;
        let inv_step = 1.0 / self.step;
        let start = ray.at(t_start);
        let cell_of = |v: f32, o: f32| (((v - o) * inv_step).floor() as i64).clamp(0, n - 1);
        let (mut i, mut j) = (
            cell_of(start.x, self.origin[0]),
            cell_of(start.z, self.origin[1]),
        );
        // The 2D DDA: parameters of the next x and z cell faces, and their spacing.
        let axis = |d: f32, o: f32, p: f32, c: i64| -> (i64, f32, f32) {
            if d > 0.0 {
                let face = o + (c + 1) as f32 * self.step;
                (1, t_start + (face - p) / d, self.step / d)
            } else if d < 0.0 {
                let face = o + c as f32 * self.step;
                (-1, t_start + (face - p) / d, -self.step / d)
            } else {
                (0, f32::INFINITY, f32::INFINITY)
            }
        };
        let (di, mut next_x, dx) = axis(ray.dir.x, self.origin[0], start.x, i);
        let (dj, mut next_z, dz) = axis(ray.dir.z, self.origin[1], start.z, j);
        let mut t_cell = t_start;
        loop {
            let t_leave = next_x.min(next_z).min(t_end);
            let lowest = ray.at(t_cell).y.min(ray.at(t_leave).y);
            if lowest <= self.cell_max[(j * n + i) as usize]
                && let Some(hit) = self.hit_cell(ray, i as usize, j as usize, t_min, t_max)
            {
                return Some(hit);
            }
            if t_leave >= t_end {
                return None;
            }
            if next_x < next_z {
                i += di;
                t_cell = next_x;
                next_x += dx;
            } else {
                j += dj;
                t_cell = next_z;
                next_z += dz;
            }
            if !(0..n).contains(&i) || !(0..n).contains(&j) {
                return None;
            }
        }
    }

    /// The nearer hit of the cell's two triangles (the mesh's `[a, c, b]` and `[b, c, d]`).
    fn hit_cell(
        &self,
        ray: &Ray,
        i: usize,
        j: usize,
        t_min: f32,
        t_max: f32,
    ) -> Option<SurfaceHit> {
        let verts = self.n + 1;
        let a = j * verts + i;
        let (b, c, d) = (a + 1, a + verts, a + verts + 1);
        let first = self.hit_triangle(ray, [a, c, b], t_min, t_max);
        let limit = first.map_or(t_max, |h| h.t);
        self.hit_triangle(ray, [b, c, d], t_min, limit).or(first)
    }

    /// Möller–Trumbore: the hit with `t` in `(t_min, t_max)` of triangle `tri`, either side.
    fn hit_triangle(
        &self,
        ray: &Ray,
        tri: [usize; 3],
        t_min: f32,
        t_max: f32,
    ) -> Option<SurfaceHit> {
        let [p0, p1, p2] = tri.map(|k| self.positions[k]);
        let (e1, e2) = (p1 - p0, p2 - p0);
        let pv = ray.dir.cross(e2);
        let det = e1.dot(pv);
        if det.abs() < 1e-12 {
            return None;
        }
        let inv = 1.0 / det;
        let tv = ray.origin - p0;
        let u = tv.dot(pv) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let qv = tv.cross(e1);
        let v = ray.dir.dot(qv) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let t = e2.dot(qv) * inv;
        if t <= t_min || t >= t_max {
            return None;
        }
        let [n0, n1, n2] = tri.map(|k| self.normals[k]);
        let shading = (n0 * (1.0 - u - v) + n1 * u + n2 * v).normalize_or(Vec3::Y);
        let mut geometric = e1.cross(e2).normalize_or(Vec3::Y);
        if geometric.y < 0.0 {
            geometric = -geometric;
        }
        Some(SurfaceHit {
            t,
            point: ray.at(t),
            shading_normal: shading,
            geometric_normal: geometric,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(origin: Vec3, dir: Vec3) -> Ray {
        Ray {
            origin,
            dir: dir.normalize(),
        }
    }

    /// A flat lattice at y = 2: every downward ray hits it at the plane, in and only in the
    /// lattice's footprint.
    #[test]
    fn flat_lattice_hits_at_the_plane() {
        let m = Mesh::from_heightmap(8, 16.0, &[2.0; 81]);
        let h = Heightfield::from_lattice(&m).expect("lattice");
        let r = ray(Vec3::new(1.3, 10.0, -2.7), Vec3::new(0.2, -1.0, 0.1));
        let hit = h.intersect(&r, 0.0, f32::INFINITY).expect("hit");
        assert!((hit.point.y - 2.0).abs() < 1e-4, "{hit:?}");
        assert!((hit.shading_normal - Vec3::Y).length() < 1e-5);
        // Outside the footprint, parallel above it, or pointing away: no hit.
        assert!(
            h.intersect(&ray(Vec3::new(20.0, 10.0, 0.0), -Vec3::Y), 0.0, 1e9)
                .is_none()
        );
        assert!(
            h.intersect(&ray(Vec3::new(0.0, 3.0, 0.0), Vec3::X), 0.0, 1e9)
                .is_none()
        );
        assert!(
            h.intersect(&ray(Vec3::new(0.0, 3.0, 0.0), Vec3::Y), 0.0, 1e9)
                .is_none()
        );
        // t_max before the plane: no hit.
        assert!(h.intersect(&r, 0.0, 5.0).is_none());
    }

    /// On the real terrain, the hit of a grazing ray agrees with a fine search along the ray
    /// for the first point below the bilinear-free triangle surface, and no earlier cell is
    /// skipped: a brute-force test of every triangle finds the same nearest hit.
    #[test]
    fn terrain_hits_match_brute_force() {
        let mut t = crate::scene::Scene::default().terrain;
        t.resolution = 32;
        let m = Mesh::terrain(&t, None);
        let h = Heightfield::from_lattice(&m).expect("lattice");
        let mut found = 0;
        for k in 0..200u32 {
            let f = |s: u32| crate::math::pixel_jitter(k, s, 7);
            let origin = Vec3::new(
                (f(0) - 0.5) * 14_000.0,
                50.0 + f(1) * 1500.0,
                (f(2) - 0.5) * 14_000.0,
            );
            let dir = Vec3::new(f(3) - 0.5, -0.05 - 0.5 * f(4), f(5) - 0.5);
            let r = ray(origin, dir);
            let fast = h.intersect(&r, 0.0, f32::INFINITY).map(|x| x.t);
            let brute = m
                .indices
                .iter()
                .filter_map(|tri| {
                    h.hit_triangle(&r, tri.map(|v| v as usize), 0.0, f32::INFINITY)
                        .map(|x| x.t)
                })
                .fold(None, |acc: Option<f32>, t| {
                    Some(acc.map_or(t, |a| a.min(t)))
                });
            match (fast, brute) {
                (Some(a), Some(b)) => {
                    assert!((a - b).abs() < 1e-2 * b.max(1.0), "ray {k}: {a} vs {b}");
                    found += 1;
                }
                (None, None) => {}
                other => panic!("ray {k}: {other:?}"),
            }
        }
        assert!(found > 50, "only {found} rays hit");
    }
}
