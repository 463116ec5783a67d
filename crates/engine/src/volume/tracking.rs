//! Unbiased tracking through the cloud medium against its majorant grid (the path tracer's
//! two volume queries):
//!
//! - **delta tracking** samples a free-flight distance with density `σt(t)·T(t)`: in each
//!   majorant cell, tentative collisions are exponential with rate σ_maj, and one is real with
//!   probability `σt/σ_maj` (Woodcock et al. 1965; Novák et al. 2018, §5). Empty cells are
//!   crossed whole (σ_maj = 0 means σt = 0 there);
//! - **ratio tracking** estimates the transmittance `T = exp(−∫σt)` of a segment as the
//!   product of `1 − σt/σ_maj` over the same tentative collisions (Cramer 1978; Novák et al.
//!   2014), with Russian roulette once the estimate is small, which keeps it unbiased and
//!   bounds its cost in dense clouds.
//!
//! Both are exact in expectation for any majorant that bounds σt; the grid's bounds are the
//! largest corner texel of each trilinear cell.

use super::density::CloudMedium;
use super::horizon::{HorizonLayer, Intervals};
use crate::math::Ray;
use crate::sampling::SampleStream;

/// Ratio tracking plays Russian roulette once its estimate falls below this.
pub const RATIO_TRACKING_ROULETTE_BELOW: f32 = 0.1;

/// Where a free flight ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FreeFlight {
    /// A real collision at this ray parameter (m).
    Collision(f32),
    /// The flight left the segment without a collision.
    Escaped,
}

/// The tracking state along one ray: the ray, the part of it still to walk inside the
/// medium, and where it is in the majorant grid — a 3D DDA (Amanatides & Woo 1987): the next
/// face crossed on each axis is one addition away, so crossing a cell costs a comparison, not
/// a point location.
struct Walk<'a> {
    medium: &'a CloudMedium,
    majorants: &'a [f32],
    ray: Ray,
    t: f32,
    t_end: f32,
    /// The current cell.
    cell: [i32; 3],
    /// `±1` per axis, the direction the walk moves in (0 along an axis it never crosses).
    step: [i32; 3],
    /// The ray parameter of the next face crossed on each axis.
    t_next: [f32; 3],
    /// The ray parameter between two faces of one axis.
    t_delta: [f32; 3],
    dims: [i32; 3],
    /// The cell's index in `majorants`.
    index: usize,
    /// Index strides of a step along each axis.
    strides: [isize; 3],
    /// The optical depth (in majorant units) still to cover before the next tentative
    /// collision; ≤ 0 when the next one is still to be drawn.
    tau_left: f32,
}

impl Walk<'_> {
    /// The segment `[t0, t1]` of `ray` clipped to the medium's box, or `None` when the ray
    /// misses the box there.
    fn new<'a>(medium: &'a CloudMedium, ray: &Ray, t0: f32, t1: f32) -> Option<Walk<'a>> {
        // Outside the occupied cells σt is zero: the walk starts and ends at their bounds.
        let grid = medium.majorants();
        let (a, b) = medium.bounds.intersect(ray, t1)?;
        let (c, d) = grid.occupied_bounds()?.intersect(ray, t1)?;
        let (t, t_end) = (a.max(c).max(t0), b.min(d).min(t1));
        if t_end <= t {
            return None;
        }
        let dims = grid.dims.map(|n| n as i32);
        // Locate the cell at the middle of the first sliver of the walk, so a start on a face
        // lands in the cell the ray moves into.
        let t_probe = t + 1e-4 * grid.cell.min_element().min(t_end - t);
        let q = (ray.at(t_probe) - grid.origin) * grid.inv_cell;
        let mut cell = [0i32; 3];
        let mut step = [0i32; 3];
        let mut t_next = [f32::INFINITY; 3];
        let mut t_delta = [f32::INFINITY; 3];
        for axis in 0..3 {
            cell[axis] = (q[axis].floor() as i32).clamp(0, dims[axis] - 1);
            let d = ray.dir[axis];
            let lo = grid.origin[axis] + grid.cell[axis] * cell[axis] as f32;
            if d > 0.0 {
                step[axis] = 1;
                t_delta[axis] = grid.cell[axis] / d;
                t_next[axis] = (lo + grid.cell[axis] - ray.origin[axis]) / d;
            } else if d < 0.0 {
                step[axis] = -1;
                t_delta[axis] = -grid.cell[axis] / d;
                t_next[axis] = (lo - ray.origin[axis]) / d;
            }
        }
        let strides = [1, dims[0] as isize, dims[0] as isize * dims[1] as isize];
        let index = ((cell[2] * dims[1] + cell[1]) * dims[0] + cell[0]) as usize;
        Some(Walk {
            medium,
            majorants: grid.values(),
            ray: *ray,
            t,
            t_end,
            cell,
            step,
            t_next,
            t_delta,
            dims,
            index,
            strides,
            tau_left: 0.0,
        })
    }

    /// The axis whose face the ray crosses next.
    #[inline]
    fn next_axis(&self) -> usize {
        let t = &self.t_next;
        if t[0] <= t[1] && t[0] <= t[2] {
            0
        } else if t[1] <= t[2] {
            1
        } else {
            2
        }
    }

    /// Moves into the next cell across `axis`, at the ray parameter `exit`; ends the walk when
    /// that leaves the grid.
    #[inline]
    fn cross(&mut self, axis: usize, exit: f32) {
        self.t = exit;
        self.cell[axis] += self.step[axis];
        if self.cell[axis] < 0 || self.cell[axis] >= self.dims[axis] {
            self.t = self.t_end;
            return;
        }
        self.index = self
            .index
            .wrapping_add_signed(self.strides[axis] * self.step[axis] as isize);
        self.t_next[axis] += self.t_delta[axis];
    }

    /// The next tentative collision: `Some((t, σt/σ_maj))`, or `None` once the walk left the
    /// segment. Empty cells are crossed without a draw.
    #[inline]
    fn next_tentative(
        &mut self,
        rng: &mut SampleStream,
        evaluations: &mut u64,
    ) -> Option<(f32, f32)> {
        while self.t < self.t_end {
            let axis = self.next_axis();
            let exit = self.t_next[axis].min(self.t_end);
            let sigma_maj = self.majorants[self.index];
            if sigma_maj <= 0.0 {
                self.cross(axis, exit);
                continue;
            }
            // The distance to the next tentative collision is exponential in the majorant's
            // optical depth: one draw −ln(1 − u), u ∈ [0, 1) (finite, zero only for u = 0),
            // spent cell by cell across the faces it reaches.
            if self.tau_left <= 0.0 {
                self.tau_left = -(1.0 - rng.uniform()).ln();
            }
            let tau_cell = (exit - self.t) * sigma_maj;
            if self.tau_left >= tau_cell {
                self.tau_left -= tau_cell;
                self.cross(axis, exit);
                continue;
            }
            self.t += self.tau_left / sigma_maj;
            self.tau_left = 0.0;
            *evaluations += 1;
            let sigma_t = self.medium.sigma_t(self.ray.at(self.t));
            return Some((self.t, (sigma_t / sigma_maj).clamp(0.0, 1.0)));
        }
        None
    }
}

/// Delta tracking along `ray` over `[t0, t1]`: where the flight collides with the medium,
/// with the probability density `σt(t)·exp(−∫σt)`. Adds its density evaluations to
/// `evaluations`.
pub fn sample_free_flight(
    medium: &CloudMedium,
    ray: &Ray,
    t0: f32,
    t1: f32,
    rng: &mut SampleStream,
    evaluations: &mut u64,
) -> FreeFlight {
    sample_free_flight_visiting(medium, ray, t0, t1, rng, evaluations, |_, _| {})
}

/// [`sample_free_flight`], calling `visit(t, σt/σ_maj)` at every tentative collision it draws
/// (the real one included). Tentative collisions are a Poisson process of rate σ_maj, so
/// `Σ visit's second argument` over a segment is an unbiased estimate of its optical depth
/// `∫σt` — the collision estimators of the scattered-light grid add it up.
pub fn sample_free_flight_visiting(
    medium: &CloudMedium,
    ray: &Ray,
    t0: f32,
    t1: f32,
    rng: &mut SampleStream,
    evaluations: &mut u64,
    visit: impl FnMut(f32, f32),
) -> FreeFlight {
    match Walk::new(medium, ray, t0, t1) {
        Some(mut walk) => delta_tracking(&mut walk, rng, evaluations, visit),
        None => FreeFlight::Escaped,
    }
}

/// Ratio tracking along `ray` over `[t0, t1]`: an unbiased estimate of the transmittance
/// `exp(−∫σt)` in [0, 1]. Adds its density evaluations to `evaluations`.
pub fn ratio_tracking_transmittance(
    medium: &CloudMedium,
    ray: &Ray,
    t0: f32,
    t1: f32,
    rng: &mut SampleStream,
    evaluations: &mut u64,
) -> f32 {
    match Walk::new(medium, ray, t0, t1) {
        Some(mut walk) => ratio_tracking(&mut walk, rng, evaluations),
        None => 1.0,
    }
}

/// A walk that draws tentative collisions along a ray: `Some((t, σt/σ_maj))` each, `None`
/// once it has left its segment.
trait Tentatives {
    fn next_tentative(
        &mut self,
        rng: &mut SampleStream,
        evaluations: &mut u64,
    ) -> Option<(f32, f32)>;
}

impl Tentatives for Walk<'_> {
    #[inline]
    fn next_tentative(
        &mut self,
        rng: &mut SampleStream,
        evaluations: &mut u64,
    ) -> Option<(f32, f32)> {
        Walk::next_tentative(self, rng, evaluations)
    }
}

impl Tentatives for ColumnWalk<'_> {
    #[inline]
    fn next_tentative(
        &mut self,
        rng: &mut SampleStream,
        evaluations: &mut u64,
    ) -> Option<(f32, f32)> {
        ColumnWalk::next_tentative(self, rng, evaluations)
    }
}

/// Delta tracking over a walk's tentative collisions: each is real with probability
/// σt/σ_maj; `visit` sees every one drawn.
fn delta_tracking(
    walk: &mut impl Tentatives,
    rng: &mut SampleStream,
    evaluations: &mut u64,
    mut visit: impl FnMut(f32, f32),
) -> FreeFlight {
    while let Some((t, real)) = walk.next_tentative(rng, evaluations) {
        visit(t, real);
        if rng.uniform() < real {
            return FreeFlight::Collision(t);
        }
    }
    FreeFlight::Escaped
}

/// Ratio tracking over a walk's tentative collisions: the product of `1 − σt/σ_maj`, with
/// Russian roulette below [`RATIO_TRACKING_ROULETTE_BELOW`].
fn ratio_tracking(
    walk: &mut impl Tentatives,
    rng: &mut SampleStream,
    evaluations: &mut u64,
) -> f32 {
    let mut transmittance = 1.0f32;
    while let Some((_, real)) = walk.next_tentative(rng, evaluations) {
        transmittance *= 1.0 - real;
        if transmittance < RATIO_TRACKING_ROULETTE_BELOW {
            // Survive with probability ½ and double: the expectation is unchanged.
            if transmittance <= 0.0 || rng.uniform() < 0.5 {
                return 0.0;
            }
            transmittance *= 2.0;
        }
    }
    transmittance.min(1.0)
}

/// The exit parameter of a ray leaving `medium`'s box forward from inside or outside (∞ when
/// it never meets the box again): the far end for shadow rays.
pub fn box_exit(medium: &CloudMedium, ray: &Ray) -> f32 {
    medium
        .bounds
        .intersect(ray, f32::INFINITY)
        .map_or(0.0, |(_, t1)| t1)
}

/// The cloud layer beyond the box (`clouds.horizon`) for the same two queries: its field in
/// layer coordinates ([`HorizonLayer`]), where the planet's curvature lifts every point by
/// the sphere's drop. A straight world ray is curved there, but its x and z are the same in
/// both: the largest majorant of each column of the layer's grid bounds σt along any path
/// through that column, so the walk is a 2D DDA over columns, and the samples read the field
/// at the ray's layer point. The part of a ray inside the box is left out (the box is traced
/// by its own medium).
pub struct LayerTracking {
    layer: HorizonLayer,
    /// The largest majorant of each column, row-major over (x, z).
    columns: Vec<f32>,
    dims: [i32; 2],
    origin: [f32; 2],
    cell: [f32; 2],
}

impl LayerTracking {
    /// The tracking of `layer`, whose medium has its column majorants
    /// ([`CloudMedium::layer_to_horizon_columns`]; any majorant grid will do).
    pub fn new(layer: HorizonLayer) -> LayerTracking {
        let grid = layer.medium.majorants();
        let [nx, ny, nz] = grid.dims;
        let values = grid.values();
        let columns = (0..nx * nz)
            .map(|c| {
                let (i, k) = (c % nx, c / nx);
                (0..ny)
                    .map(|j| values[(k * ny + j) * nx + i])
                    .fold(0.0f32, f32::max)
            })
            .collect();
        LayerTracking {
            columns,
            dims: [nx as i32, nz as i32],
            origin: [grid.origin.x, grid.origin.z],
            cell: [grid.cell.x, grid.cell.z],
            layer,
        }
    }

    /// The layer.
    pub fn layer(&self) -> &HorizonLayer {
        &self.layer
    }

    /// The ray's spans in the layer over `(0, t_max)`: those in front of the box, then those
    /// behind it.
    pub fn spans(&self, ray: &Ray, t_max: f32) -> (Intervals, Intervals) {
        self.layer.spans(ray.origin, ray.dir, t_max)
    }

    /// Delta tracking over one span: where the flight collides in it.
    pub fn free_flight(
        &self,
        ray: &Ray,
        span: (f32, f32),
        rng: &mut SampleStream,
        evaluations: &mut u64,
    ) -> FreeFlight {
        delta_tracking(
            &mut ColumnWalk::new(self, ray, span),
            rng,
            evaluations,
            |_, _| {},
        )
    }

    /// Ratio tracking over one span: an unbiased estimate of its transmittance.
    pub fn transmittance(
        &self,
        ray: &Ray,
        span: (f32, f32),
        rng: &mut SampleStream,
        evaluations: &mut u64,
    ) -> f32 {
        ratio_tracking(&mut ColumnWalk::new(self, ray, span), rng, evaluations)
    }
}

/// [`Walk`] over the layer's columns.
struct ColumnWalk<'a> {
    tracking: &'a LayerTracking,
    ray: Ray,
    t: f32,
    t_end: f32,
    cell: [i32; 2],
    step: [i32; 2],
    t_next: [f32; 2],
    t_delta: [f32; 2],
    tau_left: f32,
}

impl ColumnWalk<'_> {
    fn new<'a>(tracking: &'a LayerTracking, ray: &Ray, (t, t_end): (f32, f32)) -> ColumnWalk<'a> {
        let probe = ray.at(t + 1e-4 * tracking.cell[0].min((t_end - t).max(0.0)));
        let (o, d) = ([ray.origin.x, ray.origin.z], [ray.dir.x, ray.dir.z]);
        let mut cell = [0i32; 2];
        let mut step = [0i32; 2];
        let mut t_next = [f32::INFINITY; 2];
        let mut t_delta = [f32::INFINITY; 2];
        for axis in 0..2 {
            let q = ([probe.x, probe.z][axis] - tracking.origin[axis]) / tracking.cell[axis];
            cell[axis] = (q.floor() as i32).clamp(0, tracking.dims[axis] - 1);
            let lo = tracking.origin[axis] + tracking.cell[axis] * cell[axis] as f32;
            if d[axis] > 0.0 {
                step[axis] = 1;
                t_delta[axis] = tracking.cell[axis] / d[axis];
                t_next[axis] = (lo + tracking.cell[axis] - o[axis]) / d[axis];
            } else if d[axis] < 0.0 {
                step[axis] = -1;
                t_delta[axis] = -tracking.cell[axis] / d[axis];
                t_next[axis] = (lo - o[axis]) / d[axis];
            }
        }
        ColumnWalk {
            tracking,
            ray: *ray,
            t,
            t_end,
            cell,
            step,
            t_next,
            t_delta,
            tau_left: 0.0,
        }
    }

    /// The next tentative collision: `Some((t, σt/σ_maj))`, or `None` once the walk left the
    /// span.
    #[inline]
    fn next_tentative(
        &mut self,
        rng: &mut SampleStream,
        evaluations: &mut u64,
    ) -> Option<(f32, f32)> {
        let tr = self.tracking;
        while self.t < self.t_end {
            let axis = usize::from(self.t_next[1] < self.t_next[0]);
            let exit = self.t_next[axis].min(self.t_end);
            let sigma_maj = tr.columns[(self.cell[1] * tr.dims[0] + self.cell[0]) as usize];
            let crosses = |walk: &mut Self| {
                walk.t = exit;
                walk.cell[axis] += walk.step[axis];
                walk.t_next[axis] += walk.t_delta[axis];
                if walk.cell[axis] < 0 || walk.cell[axis] >= tr.dims[axis] {
                    walk.t = walk.t_end;
                }
            };
            if sigma_maj <= 0.0 {
                crosses(self);
                continue;
            }
            if self.tau_left <= 0.0 {
                self.tau_left = -(1.0 - rng.uniform()).ln();
            }
            let tau_cell = (exit - self.t) * sigma_maj;
            if self.tau_left >= tau_cell {
                self.tau_left -= tau_cell;
                crosses(self);
                continue;
            }
            self.t += self.tau_left / sigma_maj;
            self.tau_left = 0.0;
            *evaluations += 1;
            let q = tr.layer.to_layer(self.ray.at(self.t));
            let sigma_t = tr.layer.medium.sigma_t(q);
            return Some((self.t, (sigma_t / sigma_maj).clamp(0.0, 1.0)));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{CloudShape, Scene};
    use glam::Vec3;

    fn uniform_box(density: f64) -> CloudMedium {
        let mut s = Scene::default();
        s.clouds.shape = CloudShape::Uniform;
        s.clouds.density = density;
        CloudMedium::new(&s.clouds, 0.0, None)
    }

    /// Through a uniform slab both estimators give exp(−σ·L) in expectation: the collision
    /// probability of delta tracking and the mean of ratio tracking, within 4 standard errors.
    #[test]
    fn uniform_box_transmittance_is_beer_lambert() {
        for density in [0.0005, 0.002, 0.01] {
            let m = uniform_box(density);
            let ray = Ray {
                origin: Vec3::new(0.0, m.bounds.min.y - 10.0, 0.0),
                dir: Vec3::Y,
            };
            let depth = f64::from(m.bounds.size().y) * density;
            let exact = (-depth).exp();
            let n = 40_000u32;
            let (mut escaped, mut ratio, mut ratio2) = (0u32, 0.0f64, 0.0f64);
            let mut evals = 0u64;
            for k in 0..n {
                let mut rng = SampleStream::new(k, 1, 0, 0);
                if sample_free_flight(&m, &ray, 0.0, f32::INFINITY, &mut rng, &mut evals)
                    == FreeFlight::Escaped
                {
                    escaped += 1;
                }
                let t = f64::from(ratio_tracking_transmittance(
                    &m,
                    &ray,
                    0.0,
                    f32::INFINITY,
                    &mut rng,
                    &mut evals,
                ));
                ratio += t;
                ratio2 += t * t;
            }
            let p = f64::from(escaped) / f64::from(n);
            let se_p = (exact * (1.0 - exact) / f64::from(n)).sqrt();
            assert!(
                (p - exact).abs() < 4.0 * se_p + 1e-4,
                "τ {depth}: {p} vs {exact}"
            );
            let mean = ratio / f64::from(n);
            let var = (ratio2 / f64::from(n) - mean * mean).max(0.0);
            let se = (var / f64::from(n)).sqrt();
            assert!(
                (mean - exact).abs() < 4.0 * se + 1e-4,
                "τ {depth}: {mean} vs {exact}"
            );
        }
    }

    /// Collision depths in a uniform medium are exponential: their mean, conditioned on a
    /// collision inside the slab, matches the truncated exponential's.
    #[test]
    fn collision_depths_are_exponential() {
        let density = 0.002f64;
        let m = uniform_box(density);
        let ray = Ray {
            origin: Vec3::new(0.0, m.bounds.min.y, 0.0),
            dir: Vec3::Y,
        };
        let l = f64::from(m.bounds.size().y);
        let (mut sum, mut hits) = (0.0f64, 0u32);
        let mut evals = 0;
        for k in 0..40_000u32 {
            let mut rng = SampleStream::new(k, 2, 0, 0);
            if let FreeFlight::Collision(t) =
                sample_free_flight(&m, &ray, 0.0, f32::INFINITY, &mut rng, &mut evals)
            {
                sum += f64::from(t);
                hits += 1;
            }
        }
        let mean = sum / f64::from(hits);
        let s = density;
        // E[t | t < L] for rate s.
        let expected = 1.0 / s - l * (-s * l).exp() / (1.0 - (-s * l).exp());
        assert!(
            (mean - expected).abs() < 0.02 * expected,
            "{mean} vs {expected}"
        );
    }

    /// On the procedural field the ratio-tracking mean matches the deterministic fine march.
    #[test]
    fn ratio_tracking_matches_the_fine_march_on_procedural_clouds() {
        let s = Scene::default();
        let tex = std::sync::Arc::new(crate::volume::density::CloudTextures::bake(s.clouds.seed));
        let m = CloudMedium::new(&s.clouds, 0.0, Some(tex));
        let c = 0.5 * (m.bounds.min + m.bounds.max);
        for dir in [Vec3::new(0.3, 1.0, 0.2), Vec3::new(1.0, 0.2, -0.4)] {
            let dir = dir.normalize();
            let p = Vec3::new(c.x, m.bounds.min.y + 0.3 * m.bounds.size().y, c.z);
            let exact = super::super::sun::march_fine(
                &m,
                p,
                dir,
                super::super::sun::FineMarch {
                    max_step_m: 1.0,
                    max_step_tau: f32::INFINITY,
                    tau_cutoff: 60.0,
                },
            );
            let exact = f64::from((-exact.tau).exp());
            let ray = Ray { origin: p, dir };
            let n = 20_000u32;
            let (mut sum, mut sum2, mut evals) = (0.0f64, 0.0f64, 0u64);
            for k in 0..n {
                let mut rng = SampleStream::new(k, 3, 0, 0);
                let t = f64::from(ratio_tracking_transmittance(
                    &m,
                    &ray,
                    0.0,
                    f32::INFINITY,
                    &mut rng,
                    &mut evals,
                ));
                sum += t;
                sum2 += t * t;
            }
            let mean = sum / f64::from(n);
            let se = ((sum2 / f64::from(n) - mean * mean).max(0.0) / f64::from(n)).sqrt();
            assert!(
                (mean - exact).abs() < 4.0 * se + 2e-3,
                "{dir}: {mean} ± {se} vs {exact}"
            );
        }
    }

    /// Through the layer beyond the box, on the curved planet: the ratio-tracking mean and
    /// delta tracking's escape rate both match the transmittance of a 10 m quadrature of the
    /// layer's field along the same straight world ray (its layer point lifted by the drop),
    /// for a ray climbing through the layer 40 km out and one skimming it for tens of km.
    #[test]
    fn the_layer_tracks_like_a_fine_march_on_the_curved_planet() {
        use crate::volume::horizon::{HorizonLayer, reach_for};
        let s = Scene::bundled_default();
        let tex = std::sync::Arc::new(crate::volume::density::CloudTextures::bake(s.clouds.seed));
        let near = CloudMedium::new(&s.clouds, 0.0, Some(tex.clone()));
        let r_planet = s.terrain.planet_radius_m;
        let top = (s.clouds.altitude + s.clouds.thickness) as f32;
        let reach = reach_for(Vec3::ZERO, top, r_planet);
        let medium =
            CloudMedium::layer_to_horizon_columns(&s.clouds, 0.0, tex, glam::Vec2::ZERO, reach);
        let tracking = LayerTracking::new(HorizonLayer::for_tracking(
            std::sync::Arc::new(medium),
            near.bounds,
            r_planet,
            reach,
        ));
        let base = tracking.layer().medium.bounds.min.y;
        let thickness = tracking.layer().medium.bounds.size().y;
        let rays = [
            // From under the layer 40 km out, climbing at 20°.
            (
                Vec3::new(40_000.0, base - 300.0, 5_000.0),
                Vec3::new(0.9, 0.36, 0.2),
            ),
            // From high in the layer 30 km out, nearly level: the planet falls away beneath.
            (
                Vec3::new(-30_000.0, base + 0.3 * thickness, 20_000.0),
                Vec3::new(-1.0, 0.02, 0.3),
            ),
        ];
        for (origin, dir) in rays {
            let ray = Ray {
                origin,
                dir: dir.normalize(),
            };
            let (front, behind) = tracking.spans(&ray, f32::INFINITY);
            assert!(front.as_slice().is_empty(), "the box is not on these rays");
            let mut tau = 0.0f64;
            for &(a, b) in behind.as_slice() {
                let steps = ((b - a) / 10.0).ceil() as usize;
                let dt = (b - a) / steps as f32;
                for k in 0..steps {
                    let p = ray.at(a + (k as f32 + 0.5) * dt);
                    tau += f64::from(
                        tracking
                            .layer()
                            .medium
                            .sigma_t(tracking.layer().to_layer(p))
                            * dt,
                    );
                }
            }
            let exact = (-tau).exp();
            assert!(
                exact > 0.02 && exact < 0.95,
                "{dir}: τ {tau} is not a useful test"
            );
            let n = 4000u32;
            let (mut sum, mut sum2, mut escaped, mut evals) = (0.0f64, 0.0f64, 0u32, 0u64);
            for k in 0..n {
                let mut rng = SampleStream::new(k, 5, 0, 0);
                let mut t = 1.0f32;
                let mut flew = true;
                for &span in behind.as_slice() {
                    t *= tracking.transmittance(&ray, span, &mut rng, &mut evals);
                    if flew
                        && tracking.free_flight(&ray, span, &mut rng, &mut evals)
                            != FreeFlight::Escaped
                    {
                        flew = false;
                    }
                }
                sum += f64::from(t);
                sum2 += f64::from(t * t);
                escaped += u32::from(flew);
            }
            let mean = sum / f64::from(n);
            let se = ((sum2 / f64::from(n) - mean * mean).max(0.0) / f64::from(n)).sqrt();
            assert!(
                (mean - exact).abs() < 4.0 * se + 2e-3,
                "{dir}: ratio tracking {mean} ± {se} vs {exact}"
            );
            let p = f64::from(escaped) / f64::from(n);
            let se_p = (exact * (1.0 - exact) / f64::from(n)).sqrt();
            assert!(
                (p - exact).abs() < 4.0 * se_p + 2e-3,
                "{dir}: delta tracking escapes {p} vs {exact}"
            );
        }
    }
}
