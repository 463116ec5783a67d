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
    mut visit: impl FnMut(f32, f32),
) -> FreeFlight {
    let Some(mut walk) = Walk::new(medium, ray, t0, t1) else {
        return FreeFlight::Escaped;
    };
    while let Some((t, real)) = walk.next_tentative(rng, evaluations) {
        visit(t, real);
        if rng.uniform() < real {
            return FreeFlight::Collision(t);
        }
    }
    FreeFlight::Escaped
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
    let Some(mut walk) = Walk::new(medium, ray, t0, t1) else {
        return 1.0;
    };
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
}
