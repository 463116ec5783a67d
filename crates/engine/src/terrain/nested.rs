//! The ground to the horizon for ray queries (`terrain.lod` under the `path` integrator):
//! nested square lattices of the one [`Ground`] function around the camera's ground point,
//! each twice as wide and twice as coarse as the one inside it, out to the terrain's reach.
//!
//! A ray is tested against each level only where it lies inside that level's square and
//! outside the finer one's, in order along the ray, so the first hit is the nearest. Where a
//! ray crosses from one level into the next below the next level's surface (the two sample
//! the ground differently at their common edge), it stops there — a skirt along the seam —
//! so no ray slips through the gap between levels.

use glam::{DVec2, Vec3};

use super::Ground;
use super::heightfield::{Heightfield, SurfaceHit};
use crate::math::Ray;

/// Cells per side of each level.
pub const NESTED_CELLS: usize = 512;
/// Half-width of the finest level (m): cells of 11.7 m around the camera's foot.
pub const NESTED_FINEST_HALF_M: f64 = 3_000.0;

/// The nested levels around one ground point.
#[derive(Clone, Debug)]
pub struct NestedHeightfield {
    centre: [f32; 2],
    /// The levels, finest first, with their half-widths (m).
    levels: Vec<(Heightfield, f32)>,
}

/// The parameters where the ray is inside the square of `half` around `centre` (x, z),
/// clipped to `[t_min, t_max]`.
fn square_span(
    ray: &Ray,
    centre: [f32; 2],
    half: f32,
    t_min: f32,
    t_max: f32,
) -> Option<(f32, f32)> {
    let (mut t0, mut t1) = (t_min, t_max);
    for (o, d, c) in [
        (ray.origin.x, ray.dir.x, centre[0]),
        (ray.origin.z, ray.dir.z, centre[1]),
    ] {
        if d == 0.0 {
            if (o - c).abs() > half {
                return None;
            }
            continue;
        }
        let (a, b) = ((c - half - o) / d, (c + half - o) / d);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 < t1).then_some((t0, t1))
}

impl NestedHeightfield {
    /// The levels of `ground` around `centre` (x, z), from [`NESTED_FINEST_HALF_M`] doubling
    /// until one reaches `reach_m`.
    pub fn around(ground: &Ground, centre: DVec2, reach_m: f64) -> NestedHeightfield {
        let mut levels = Vec::new();
        let mut half = NESTED_FINEST_HALF_M;
        loop {
            let step = 2.0 * half / NESTED_CELLS as f64;
            // On the level's own grid, so a camera that moves a little keeps the vertices.
            let snap = |v: f64| (v / step).round() * step;
            let origin = [snap(centre.x) - half, snap(centre.y) - half];
            levels.push((
                Heightfield::sample(ground, origin, step, NESTED_CELLS),
                half as f32,
            ));
            if half >= reach_m {
                break;
            }
            half *= 2.0;
        }
        NestedHeightfield {
            centre: [centre.x as f32, centre.y as f32],
            levels,
        }
    }

    /// The levels' half-widths (m), finest first.
    pub fn half_widths(&self) -> impl Iterator<Item = f32> + '_ {
        self.levels.iter().map(|(_, h)| *h)
    }

    /// The nearest hit of `ray` with parameter in `(t_min, t_max)`, if any.
    pub fn intersect(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<SurfaceHit> {
        // Each level's part of the ray: inside its square, outside the finer one's. The
        // levels' squares are only about centred alike (each on its own grid), so the finer
        // square's span is clipped to the coarser's.
        let mut segments: [(f32, f32, usize); 2 * 16] = [(0.0, 0.0, 0); 32];
        let mut count = 0;
        let mut inner: Option<(f32, f32)> = None;
        for (k, (field, half)) in self.levels.iter().enumerate().take(16) {
            let centre = [field.bounds().min.x + half, field.bounds().min.z + half];
            let Some((a, b)) = square_span(ray, centre, *half, t_min, t_max) else {
                // A ray that misses a square misses those around it only if it starts
                // outside them; keep looking outward.
                continue;
            };
            let mut push = |t0: f32, t1: f32| {
                if t1 > t0 {
                    segments[count] = (t0, t1, k);
                    count += 1;
                }
            };
            match inner {
                Some((c, d)) => {
                    push(a, c.max(a).min(b));
                    push(d.max(a).min(b), b);
                }
                None => push(a, b),
            }
            inner = Some(match inner {
                Some((c, d)) => (a.min(c), b.max(d)),
                None => (a, b),
            });
        }
        let segments = &mut segments[..count];
        segments.sort_by(|x, y| x.0.total_cmp(&y.0));
        for &(t0, t1, k) in segments.iter() {
            let field = &self.levels[k].0;
            if t0 > t_min {
                // Entering this level across a seam: below its surface, the seam's skirt.
                let p = ray.at(t0);
                if let Some((y, normal)) = field.surface_at(p.x, p.z)
                    && p.y < y
                {
                    return Some(SurfaceHit {
                        t: t0,
                        point: Vec3::new(p.x, y, p.z),
                        shading_normal: normal,
                        geometric_normal: normal,
                    });
                }
            }
            if let Some(hit) = field.intersect(ray, t0, t1) {
                return Some(hit);
            }
        }
        None
    }

    /// The surface's height (world y) under `(x, z)` from the finest level that covers it.
    pub fn surface_y(&self, x: f32, z: f32) -> Option<f32> {
        self.levels
            .iter()
            .find_map(|(f, _)| f.surface_at(x, z).map(|(y, _)| y))
    }

    /// The centre the levels were placed around (x, z).
    pub fn centre(&self) -> [f32; 2] {
        self.centre
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    fn ground() -> Ground {
        let t = Scene::bundled_default().terrain;
        Ground::new(&t, None).bent(t.planet_radius_m)
    }

    /// Rays from cameras 20 m to 10 km up, aimed below their horizon (within the levels'
    /// reach), all hit the ground — no ray slips through a seam between levels — and every
    /// hit lies on the ground's surface within the coarsest level's sampling error.
    #[test]
    fn rays_below_the_horizon_hit_the_ground_on_its_surface() {
        let g = ground();
        let r = g.planet_radius_m();
        let errors = crate::terrain::lod::LevelErrors::measure(&g, 30_000.0);
        for (k, height) in [20.0f32, 300.0, 1500.0, 10_000.0].into_iter().enumerate() {
            let centre = DVec2::new(1234.0 * k as f64, -777.0);
            let reach = crate::terrain::lod::reach_m(
                f64::from(height) + g.max_height_m(),
                g.max_height_m(),
                r,
            );
            let field = NestedHeightfield::around(&g, centre, reach);
            let eye = Vec3::new(
                centre.x as f32,
                g.surface_y(centre.x, centre.y) as f32 + height,
                centre.y as f32,
            );
            // The horizon's depression below level: acos(R / (R + h)).
            let dip = (r / (r + f64::from(eye.y))).acos() as f32;
            let mut hits = 0;
            for n in 0..400u32 {
                let f = |s: u32| crate::math::pixel_jitter(n, s, 11 + k as u32);
                let azimuth = f(0) * std::f32::consts::TAU;
                // From just below the horizon down to straight down.
                let below = dip + 0.002 + f(1).powi(3) * (std::f32::consts::FRAC_PI_2 - dip);
                let dir = Vec3::new(
                    below.cos() * azimuth.cos(),
                    -below.sin(),
                    below.cos() * azimuth.sin(),
                );
                let ray = Ray { origin: eye, dir };
                let hit = field
                    .intersect(&ray, 0.0, f32::INFINITY)
                    .unwrap_or_else(|| panic!("{height} m up, ray {n} ({below} rad down) missed"));
                let exact = g.surface_y(f64::from(hit.point.x), f64::from(hit.point.z)) as f32;
                // Each level strays from the ground by at most the horizon terrain's measured
                // error for cells as wide (a level of the rasterizer's clipmap).
                let c = field.centre();
                let off = (hit.point.x - c[0]).abs().max((hit.point.z - c[1]).abs());
                let half = field
                    .half_widths()
                    .find(|h| *h >= off - 1.0)
                    .expect("inside");
                let step = 2.0 * f64::from(half) / NESTED_CELLS as f64;
                let level = (step / crate::terrain::lod::FINEST_CELL_M).log2().ceil() as usize;
                let tolerance = 1.0 + errors.vertical_m[level.min(errors.vertical_m.len() - 1)];
                assert!(
                    f64::from((hit.point.y - exact).abs()) < tolerance,
                    "{height} m up, ray {n}: hit {} vs ground {exact} ({step} m cells)",
                    hit.point.y
                );
                hits += 1;
            }
            assert_eq!(hits, 400);
            // Up toward the sky: nothing.
            let up = Ray {
                origin: eye,
                dir: Vec3::new(0.6, 0.1, 0.2).normalize(),
            };
            assert!(field.intersect(&up, 0.0, f32::INFINITY).is_none());
        }
    }

    /// Within the finest level the nested field is that lattice: a steep ray's hit matches
    /// the lattice's own.
    #[test]
    fn the_finest_level_answers_near_the_centre() {
        let g = ground();
        let field = NestedHeightfield::around(&g, DVec2::ZERO, 20_000.0);
        assert_eq!(field.half_widths().count(), 4);
        let ray = Ray {
            origin: Vec3::new(100.0, 2000.0, -50.0),
            dir: Vec3::new(0.3, -1.0, 0.2).normalize(),
        };
        let nested = field.intersect(&ray, 0.0, f32::INFINITY).expect("hit");
        let finest = field.levels[0]
            .0
            .intersect(&ray, 0.0, f32::INFINITY)
            .expect("hit");
        assert_eq!(nested, finest);
    }
}
