//! A brute-force reference for the sky: Monte Carlo transport of sunlight through the same
//! atmosphere with every scattering order, the real phase functions (Rayleigh and
//! Cornette–Shanks), absorption by aerosols and ozone, the planet's shadow and its Lambertian
//! surface — and none of the table's approximations (no isotropic higher orders, no
//! geometric series, no tables, no quadrature of the sun's transmittance).
//!
//! Each RGB channel is traced on its own, backward from the observer:
//! - the first vertex on the view ray is drawn in proportion to the air's scattering
//!   coefficient (a piecewise-constant density over 64 segments), weighted by the
//!   transmittance to it: every path scatters at least once, so no path is wasted on
//!   clear sky;
//! - from there on, free flights by delta tracking against the atmosphere's majorant, the
//!   next direction from the phase functions (Rayleigh by rejection, Mie by Henyey–Greenstein
//!   importance sampling weighted to Cornette–Shanks), Russian roulette after three vertices;
//! - the sun by next-event estimation at every vertex, its transmittance by ratio tracking.
//!
//! The result is per unit sun irradiance outside the atmosphere, with its standard error.
//! Paths draw from their own PCG32 streams and are summed in a fixed order: the estimate is
//! the same on any thread count.

use glam::DVec3;
use rand_core::Rng;
use rand_pcg::Pcg32;
use rayon::prelude::*;

use super::atmosphere::{
    Atmosphere, EARTH_RADIUS_M, GROUND_ALBEDO, MIE_G, OBSERVER, distance_to_top, mie_phase,
    ray_hits_ground, ray_sphere, rayleigh_phase,
};

/// Where a free flight ends.
enum Flight {
    /// A real collision in the air, scattering with this single-scattering albedo.
    Collision {
        /// The collision point.
        at: DVec3,
        /// `σ_s / σ_t` there.
        albedo: f64,
    },
    /// On the ground, this far along the ray.
    Ground(f64),
    /// Out of the top of the atmosphere.
    Escape,
}

/// A Monte Carlo estimate per RGB channel.
#[derive(Clone, Copy, Debug)]
pub struct Estimate {
    /// The mean.
    pub mean: DVec3,
    /// The standard error of the mean.
    pub std_error: DVec3,
}

/// The reference sky for one atmosphere and sun.
pub struct SkyReference {
    atmosphere: Atmosphere,
    /// Unit vector toward the sun (planet frame: `+y` up at the observer).
    sun: DVec3,
    /// Scattering events a path may have (the ground counts as one); `usize::MAX` for all.
    max_vertices: usize,
}

const FIRST_VERTEX_SEGMENTS: usize = 64;
const PATHS_PER_CHUNK: u32 = 256;

impl SkyReference {
    /// The reference for `atmosphere` lit by a sun in the unit direction `to_sun`.
    pub fn new(atmosphere: Atmosphere, to_sun: DVec3) -> SkyReference {
        SkyReference {
            atmosphere,
            sun: to_sun.normalize(),
            max_vertices: usize::MAX,
        }
    }

    /// The same sky with light scattered at most `orders` times (1: single scattering).
    pub fn with_orders(mut self, orders: usize) -> SkyReference {
        self.max_vertices = orders.max(1);
        self
    }

    /// Sky radiance reaching the observer from the unit direction `view` (without the sun's
    /// disk), from `paths` paths per channel.
    pub fn radiance(&self, view: DVec3, paths: u32, seed: u64) -> Estimate {
        let view = view.normalize();
        self.estimate(paths, seed, |rng, c| self.trace_view(view, c, rng))
    }

    /// Irradiance from the sky on a horizontal surface at the observer: `π · E[L(ω)]` over
    /// cosine-distributed directions `ω` of the upper hemisphere.
    pub fn horizontal_irradiance(&self, paths: u32, seed: u64) -> Estimate {
        self.estimate(paths, seed, |rng, c| {
            let d = cosine_hemisphere(DVec3::Y, uniform(rng), uniform(rng));
            std::f64::consts::PI * self.trace_view(d, c, rng)
        })
    }

    fn estimate(
        &self,
        paths: u32,
        seed: u64,
        sample: impl Fn(&mut Pcg32, usize) -> f64 + Sync,
    ) -> Estimate {
        let paths = paths.max(2);
        let chunks = paths.div_ceil(PATHS_PER_CHUNK);
        let sums: Vec<[DVec3; 2]> = (0..chunks)
            .into_par_iter()
            .map(|chunk| {
                let mut sum = [DVec3::ZERO; 2];
                let first = chunk * PATHS_PER_CHUNK;
                for i in first..(first + PATHS_PER_CHUNK).min(paths) {
                    let mut rng =
                        Pcg32::new(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15), u64::from(i));
                    let x = DVec3::new(
                        sample(&mut rng, 0),
                        sample(&mut rng, 1),
                        sample(&mut rng, 2),
                    );
                    sum[0] += x;
                    sum[1] += x * x;
                }
                sum
            })
            .collect();
        let (mut s1, mut s2) = (DVec3::ZERO, DVec3::ZERO);
        for [a, b] in sums {
            s1 += a;
            s2 += b;
        }
        let n = f64::from(paths);
        let mean = s1 / n;
        let variance = ((s2 / n - mean * mean) * (n / (n - 1.0))).max(DVec3::ZERO);
        Estimate {
            mean,
            std_error: (variance / n).map(f64::sqrt),
        }
    }

    /// One path of channel `c` seen along `view` from the observer.
    fn trace_view(&self, view: DVec3, c: usize, rng: &mut Pcg32) -> f64 {
        let atm = &self.atmosphere;
        let ground = ray_sphere(OBSERVER, view, EARTH_RADIUS_M);
        let len = ground.unwrap_or_else(|| distance_to_top(OBSERVER, view));
        // The first vertex: a segment in proportion to its scattering, then a uniform point
        // in it.
        let dt = len / FIRST_VERTEX_SEGMENTS as f64;
        let mut weights = [0.0; FIRST_VERTEX_SEGMENTS];
        let mut total = 0.0;
        for (k, w) in weights.iter_mut().enumerate() {
            *w = atm
                .at(OBSERVER + view * ((k as f64 + 0.5) * dt))
                .scattering()[c]
                * dt;
            total += *w;
        }
        let mut radiance = 0.0;
        if total > 0.0 {
            let mut pick = uniform(rng) * total;
            let mut k = 0;
            while k + 1 < FIRST_VERTEX_SEGMENTS && pick >= weights[k] {
                pick -= weights[k];
                k += 1;
            }
            let t = (k as f64 + uniform(rng)) * dt;
            let pdf = weights[k] / (total * dt);
            let y = OBSERVER + view * t;
            let at_y = atm.at(y);
            let beta =
                self.transmittance_between(OBSERVER, view, t, c) * at_y.scattering()[c] / pdf;
            radiance += self.walk_from_scattering(y, view, beta, 0, c, rng);
        }
        if let Some(t) = ground {
            // The surface seen through the whole ray.
            let beta = self.transmittance_between(OBSERVER, view, t, c);
            radiance += self.walk_from_surface(OBSERVER + view * t, beta, 0, c, rng);
        }
        radiance
    }

    /// Optical-depth quadrature from `p` along `d` over `[0, t]` (fine enough that its error
    /// is far below the estimate's noise: 128 midpoint steps of an exponential profile).
    fn transmittance_between(&self, p: DVec3, d: DVec3, t: f64, c: usize) -> f64 {
        (-self.atmosphere.optical_depth(p, d, t, 128)[c]).exp()
    }

    /// Transmittance toward the sun from `p` by ratio tracking (unbiased).
    fn sun_transmittance(&self, p: DVec3, c: usize, rng: &mut Pcg32) -> f64 {
        if ray_hits_ground(p, self.sun) {
            return 0.0;
        }
        let majorant = self.atmosphere.majorant()[c];
        let t_max = distance_to_top(p, self.sun);
        let (mut t, mut transmittance) = (0.0, 1.0);
        loop {
            t += -(1.0 - uniform(rng)).ln() / majorant;
            if t >= t_max {
                return transmittance;
            }
            let sigma_t = self.atmosphere.at(p + self.sun * t).extinction[c];
            transmittance *= 1.0 - sigma_t / majorant;
        }
    }

    /// The path from a scattering vertex at `y`, reached travelling along `d` with
    /// throughput `beta` (which already holds the scattering coefficient).
    fn walk_from_scattering(
        &self,
        mut y: DVec3,
        mut d: DVec3,
        mut beta: f64,
        first_order: usize,
        c: usize,
        rng: &mut Pcg32,
    ) -> f64 {
        let atm = &self.atmosphere;
        let mut radiance = 0.0;
        for vertex in 0.. {
            let coeff = atm.at(y);
            let (rayleigh, mie) = (coeff.rayleigh[c], coeff.mie);
            let scattering = rayleigh + mie;
            let phase =
                |cos: f64| (rayleigh * rayleigh_phase(cos) + mie * mie_phase(cos)) / scattering;
            radiance += beta * phase(d.dot(self.sun)) * self.sun_transmittance(y, c, rng);
            if first_order + vertex + 1 >= self.max_vertices {
                return radiance;
            }
            // The next direction from the mixture of the two lobes.
            let cos = if uniform(rng) * scattering < rayleigh {
                sample_rayleigh_cos(rng)
            } else {
                sample_henyey_greenstein_cos(MIE_G, uniform(rng))
            };
            let pdf =
                (rayleigh * rayleigh_phase(cos) + mie * henyey_greenstein(MIE_G, cos)) / scattering;
            beta *= phase(cos) / pdf;
            d = direction_around(d, cos, std::f64::consts::TAU * uniform(rng));
            if !self.roulette(&mut beta, vertex, rng) {
                return radiance;
            }
            match self.free_flight(y, d, ray_sphere(y, d, EARTH_RADIUS_M), c, rng) {
                Flight::Collision { at, albedo } => {
                    beta *= albedo;
                    y = at;
                }
                Flight::Ground(g) => {
                    return radiance
                        + self.walk_from_surface(
                            y + d * g,
                            beta,
                            first_order + vertex + 1,
                            c,
                            rng,
                        );
                }
                Flight::Escape => return radiance,
            }
        }
        radiance
    }

    /// The path from the planet's surface at `g` with throughput `beta`.
    fn walk_from_surface(
        &self,
        g: DVec3,
        mut beta: f64,
        order: usize,
        c: usize,
        rng: &mut Pcg32,
    ) -> f64 {
        let normal = g.normalize();
        // Lift the point off the sphere so that its own surface does not shadow it.
        let lifted = normal * (EARTH_RADIUS_M + 1.0);
        let cos_sun = normal.dot(self.sun).max(0.0);
        let mut radiance = 0.0;
        if cos_sun > 0.0 {
            radiance += beta * GROUND_ALBEDO / std::f64::consts::PI
                * cos_sun
                * self.sun_transmittance(lifted, c, rng);
        }
        if order + 1 >= self.max_vertices {
            return radiance;
        }
        beta *= GROUND_ALBEDO;
        if !self.roulette(&mut beta, 3, rng) {
            return radiance;
        }
        let d = cosine_hemisphere(normal, uniform(rng), uniform(rng));
        // The next vertex in the air above (the sphere is convex: the ray cannot meet the
        // ground again).
        match self.free_flight(lifted, d, None, c, rng) {
            Flight::Collision { at, albedo } => {
                radiance + self.walk_from_scattering(at, d, beta * albedo, order + 1, c, rng)
            }
            Flight::Ground(_) | Flight::Escape => radiance,
        }
    }

    /// A free flight of channel `c` from `p` along `d` by delta tracking against the
    /// atmosphere's majorant, up to the ground at distance `ground` (if the ray meets it) or
    /// the top of the atmosphere.
    fn free_flight(
        &self,
        p: DVec3,
        d: DVec3,
        ground: Option<f64>,
        c: usize,
        rng: &mut Pcg32,
    ) -> Flight {
        let majorant = self.atmosphere.majorant()[c];
        let top = distance_to_top(p, d);
        let mut t = 0.0;
        loop {
            t += -(1.0 - uniform(rng)).ln() / majorant;
            if let Some(g) = ground
                && t >= g
            {
                return Flight::Ground(g);
            }
            if t >= top {
                return Flight::Escape;
            }
            let q = p + d * t;
            let at_q = self.atmosphere.at(q);
            if uniform(rng) * majorant < at_q.extinction[c] {
                return Flight::Collision {
                    at: q,
                    albedo: at_q.scattering()[c] / at_q.extinction[c],
                };
            }
        }
    }

    /// Russian roulette from the fourth vertex on: survive with probability `min(1, β)`.
    fn roulette(&self, beta: &mut f64, vertex: usize, rng: &mut Pcg32) -> bool {
        if vertex < 3 || *beta >= 1.0 {
            return *beta > 0.0;
        }
        if uniform(rng) < *beta {
            *beta = 1.0;
            true
        } else {
            false
        }
    }
}

/// A uniform number in [0, 1) with 53 random bits.
#[inline]
fn uniform(rng: &mut Pcg32) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// The Henyey–Greenstein phase function (1/sr) at cosine `c`.
fn henyey_greenstein(g: f64, c: f64) -> f64 {
    let denom = 1.0 + g * g - 2.0 * g * c;
    (1.0 - g * g) / (4.0 * std::f64::consts::PI * denom * denom.sqrt())
}

/// A cosine drawn from Henyey–Greenstein (inverse CDF).
fn sample_henyey_greenstein_cos(g: f64, u: f64) -> f64 {
    let s = (1.0 - g * g) / (1.0 + g - 2.0 * g * u);
    ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
}

/// A cosine drawn from Rayleigh's `(1 + c²)` by rejection from the uniform.
fn sample_rayleigh_cos(rng: &mut Pcg32) -> f64 {
    loop {
        let c = 2.0 * uniform(rng) - 1.0;
        if 2.0 * uniform(rng) <= 1.0 + c * c {
            return c;
        }
    }
}

/// The unit vector at cosine `cos_theta` from the unit `axis`, at azimuth `phi` around it.
fn direction_around(axis: DVec3, cos_theta: f64, phi: f64) -> DVec3 {
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    let (t, b) = axis.any_orthonormal_pair();
    (t * (sin_theta * phi.cos()) + b * (sin_theta * phi.sin()) + axis * cos_theta).normalize()
}

/// A cosine-distributed direction about the unit normal `n`.
fn cosine_hemisphere(n: DVec3, u0: f64, u1: f64) -> DVec3 {
    direction_around(n, (1.0 - u0).max(0.0).sqrt(), std::f64::consts::TAU * u1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_sampling_is_normalised() {
        // The HG weight to Cornette–Shanks averages to 1 under HG sampling: the mixture is an
        // unbiased sampler of the real phase function.
        let mut rng = Pcg32::new(7, 1);
        let n = 200_000;
        let mut mean = 0.0;
        for _ in 0..n {
            let c = sample_henyey_greenstein_cos(MIE_G, uniform(&mut rng));
            mean += mie_phase(c) / henyey_greenstein(MIE_G, c);
        }
        mean /= f64::from(n);
        assert!((mean - 1.0).abs() < 0.01, "{mean}");
        // Rayleigh's ⟨c²⟩ is 2/5.
        let mut m2 = 0.0;
        for _ in 0..n {
            let c = sample_rayleigh_cos(&mut rng);
            m2 += c * c;
        }
        m2 /= f64::from(n);
        assert!((m2 - 0.4).abs() < 0.005, "{m2}");
    }

    #[test]
    fn estimate_is_the_same_on_any_thread_count() {
        let reference = SkyReference::new(Atmosphere { haze: 1.0 }, DVec3::new(0.5, 0.7, 0.2));
        let view = DVec3::new(-0.3, 0.4, 0.8);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| reference.radiance(view, 2000, 3));
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
            .install(|| reference.radiance(view, 2000, 3));
        assert_eq!(one.mean, two.mean);
        assert!(
            one.mean.min_element() > 0.0 && one.std_error.max_element() < one.mean.max_element()
        );
    }
}
