//! The estimator of one path sample: the radiance arriving at the eye along a camera ray,
//! with every scattering order.
//!
//! A path leaves the eye and, at each step, flies freely through the clouds by delta tracking
//! (bounded by the terrain the ray would hit). At a real collision it scatters with
//! probability σs/σt (its weight times the albedo); on the terrain it reflects with the
//! Lambertian albedo `k_d · color`. At every vertex the sun, a directional light, is added by
//! next-event estimation: the BSDF or phase value toward it, times its irradiance, times the
//! transmittance toward it by ratio tracking (zero where the terrain is in the way). The new
//! direction is drawn from the Henyey–Greenstein phase function or the cosine lobe, so the
//! weight changes only by the albedo. A path that escapes gathers the sky's radiance — the
//! environment light — and the sun's disk only on the camera ray itself (after a vertex the
//! sun is counted by next-event estimation, never twice). After
//! [`ROULETTE_AFTER_VERTICES`] vertices, Russian roulette ends a path with probability
//! `1 − max(weight)` and divides the survivors' weight by the rest: unbiased, and weights
//! stay at most about 1.

use glam::Vec3;

use crate::math::Ray;
use crate::sampling::{SampleStream, cosine_hemisphere};
use crate::sky::Sky;
use crate::terrain::Materials;
use crate::terrain::heightfield::{Heightfield, SurfaceHit};
use crate::terrain::nested::NestedHeightfield;
use crate::volume::density::CloudMedium;
use crate::volume::phase::{henyey_greenstein, sample_henyey_greenstein};
use crate::volume::tracking::{
    FreeFlight, LayerTracking, box_exit, ratio_tracking_transmittance, sample_free_flight,
};

/// Vertices before Russian roulette may end a path.
pub const ROULETTE_AFTER_VERTICES: u32 = 8;
/// How far a ray leaving the terrain starts above it (m): clear of the triangle it left at
/// any coordinate of the scene (f32 spacing at 10 km is 1 mm).
const SURFACE_OFFSET_M: f32 = 0.05;

/// The light arriving from infinitely far away along a direction.
#[derive(Clone, Copy)]
pub enum Environment<'a> {
    /// The scene's sky: its radiance, and the sun's disk seen directly by the camera.
    Sky(&'a Sky),
    /// The same radiance from every direction, and no sun disk: the "white furnace" in which
    /// a non-absorbing medium must vanish (every pixel sees exactly this radiance).
    Uniform(Vec3),
}

impl Environment<'_> {
    /// Radiance from `dir`; `camera_ray` adds the sun's disk.
    fn radiance(&self, dir: Vec3, camera_ray: bool) -> Vec3 {
        match self {
            Environment::Sky(sky) if camera_ray => sky.background(dir),
            Environment::Sky(sky) => sky.sky_radiance(dir),
            Environment::Uniform(l) => *l,
        }
    }
}

/// The clouds a path flies through: the box, and the layer beyond it to the horizon
/// (`clouds.horizon`), which leaves the box's part of every ray to the box.
#[derive(Clone, Copy, Default)]
pub struct PathMedium<'a> {
    /// The box's medium.
    pub near: Option<&'a CloudMedium>,
    /// The layer beyond the box.
    pub far: Option<&'a LayerTracking>,
}

impl PathMedium<'_> {
    /// The box alone.
    pub fn near(medium: Option<&CloudMedium>) -> PathMedium<'_> {
        PathMedium {
            near: medium,
            far: None,
        }
    }

    /// Delta tracking over `(0, t_max)`: the layer's spans in front of the box, the box, the
    /// spans behind it, in order — a flight that leaves one part without a collision goes on
    /// into the next with a fresh draw, which the exponential's lack of memory allows.
    fn free_flight(
        &self,
        ray: &Ray,
        t_max: f32,
        rng: &mut SampleStream,
        evals: &mut u64,
    ) -> FreeFlight {
        let spans = self.far.map(|f| (f, f.spans(ray, t_max)));
        if let Some((far, (front, _))) = &spans {
            for &span in front.as_slice() {
                if let hit @ FreeFlight::Collision(_) = far.free_flight(ray, span, rng, evals) {
                    return hit;
                }
            }
        }
        if let Some(m) = self.near
            && let hit @ FreeFlight::Collision(_) =
                sample_free_flight(m, ray, 0.0, t_max, rng, evals)
        {
            return hit;
        }
        if let Some((far, (_, behind))) = &spans {
            for &span in behind.as_slice() {
                if let hit @ FreeFlight::Collision(_) = far.free_flight(ray, span, rng, evals) {
                    return hit;
                }
            }
        }
        FreeFlight::Escaped
    }

    /// Ratio tracking along the whole ray: the product of its parts' estimates.
    fn transmittance(&self, ray: &Ray, rng: &mut SampleStream, evals: &mut u64) -> f32 {
        let mut tr = match self.near {
            Some(m) => ratio_tracking_transmittance(m, ray, 0.0, box_exit(m, ray), rng, evals),
            None => 1.0,
        };
        if let Some(far) = self.far {
            let (front, behind) = far.spans(ray, f32::INFINITY);
            for &span in front.as_slice().iter().chain(behind.as_slice()) {
                if tr <= 0.0 {
                    break;
                }
                tr *= far.transmittance(ray, span, rng, evals);
            }
        }
        tr
    }
}

/// The ground a path meets: the `terrain.extent` patch's lattice, or the nested lattices to
/// the horizon (`terrain.lod`).
#[derive(Clone, Copy)]
pub enum PathGround<'a> {
    /// The patch.
    Patch(&'a Heightfield),
    /// To the horizon.
    Horizon(&'a NestedHeightfield),
}

impl PathGround<'_> {
    fn intersect(&self, ray: &Ray) -> Option<SurfaceHit> {
        match self {
            PathGround::Patch(h) => h.intersect(ray, 0.0, f32::INFINITY),
            PathGround::Horizon(h) => h.intersect(ray, 0.0, f32::INFINITY),
        }
    }
}

/// What the path tracer sees of a scene at one moment.
pub struct PathScene<'a> {
    /// The clouds.
    pub medium: PathMedium<'a>,
    /// The terrain, when it is on.
    pub terrain: Option<PathGround<'a>>,
    /// The environment light: the sky.
    pub environment: Environment<'a>,
    /// Unit vector toward the sun (the direct light's direction).
    pub to_sun: Vec3,
    /// Sunlight reaching the scene; zero when the sun is down.
    pub sun_irradiance: Vec3,
    /// Single-scattering albedo of the clouds σs/σt.
    pub cloud_albedo: f32,
    /// Henyey–Greenstein asymmetry of the clouds.
    pub g: f32,
    /// The terrain's materials: its Lambertian albedo at each point hit.
    pub terrain_materials: Materials,
    /// The most scattering events of a path (`render.max_bounces`).
    pub max_bounces: u32,
}

/// One path sample's result.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PathSample {
    /// Radiance toward the eye (linear RGB).
    pub radiance: Vec3,
    /// Scattering vertices of the path (in the clouds and on the ground).
    pub vertices: u32,
    /// Density evaluations of its tracking.
    pub density_samples: u64,
    /// Distance along the camera ray to the path's first vertex (a collision in the clouds
    /// or the ground); 0 when the ray escaped to the sky. The air in front of that vertex
    /// is what the camera sees the rest of the path through.
    pub first_vertex_t: f32,
}

impl PathScene<'_> {
    fn sun_on(&self) -> bool {
        self.sun_irradiance.max_element() > 0.0
    }

    /// Transmittance from `p` toward the sun: the clouds by ratio tracking, zero behind the
    /// terrain.
    fn sun_transmittance(&self, p: Vec3, rng: &mut SampleStream, evals: &mut u64) -> f32 {
        let ray = Ray {
            origin: p,
            dir: self.to_sun,
        };
        if let Some(t) = self.terrain
            && t.intersect(&ray).is_some()
        {
            return 0.0;
        }
        self.medium.transmittance(&ray, rng, evals)
    }

    /// The radiance along `ray` (from the eye), one sample.
    pub fn radiance(&self, ray: Ray, rng: &mut SampleStream) -> PathSample {
        let mut out = PathSample::default();
        let mut ray = ray;
        let mut weight = Vec3::ONE;
        loop {
            let hit = self.terrain.and_then(|t| t.intersect(&ray));
            let t_surface = hit.map_or(f32::INFINITY, |h| h.t);
            let flight = self
                .medium
                .free_flight(&ray, t_surface, rng, &mut out.density_samples);
            if out.vertices == 0 {
                out.first_vertex_t = match (flight, hit) {
                    (FreeFlight::Collision(t), _) => t,
                    (FreeFlight::Escaped, Some(h)) => h.t,
                    (FreeFlight::Escaped, None) => 0.0,
                };
            }
            match (flight, hit) {
                (FreeFlight::Collision(t), _) => {
                    let p = ray.at(t);
                    weight *= self.cloud_albedo;
                    if self.sun_on() {
                        let phase = henyey_greenstein(self.g, ray.dir.dot(self.to_sun));
                        let tr = self.sun_transmittance(p, rng, &mut out.density_samples);
                        out.radiance += weight * self.sun_irradiance * (phase * tr);
                    }
                    let dir = sample_henyey_greenstein(self.g, ray.dir, rng.uniform2());
                    ray = Ray { origin: p, dir };
                }
                (FreeFlight::Escaped, Some(h)) => {
                    let origin = h.point + h.geometric_normal * SURFACE_OFFSET_M;
                    let n = h.shading_normal;
                    let albedo = self.terrain_materials.albedo_at(h.point, n);
                    let brdf = albedo * std::f32::consts::FRAC_1_PI;
                    if self.sun_on() {
                        let cos = n.dot(self.to_sun);
                        if cos > 0.0 && h.geometric_normal.dot(self.to_sun) > 0.0 {
                            let tr = self.sun_transmittance(origin, rng, &mut out.density_samples);
                            out.radiance += weight * brdf * self.sun_irradiance * (cos * tr);
                        }
                    }
                    // Cosine sampling: BRDF · cos / pdf = albedo.
                    weight *= albedo;
                    let dir = cosine_hemisphere(n, rng.uniform2());
                    if dir.dot(h.geometric_normal) <= 0.0 {
                        // Below the triangle itself (shading normal tilted past it): no light.
                        out.vertices += 1;
                        return out;
                    }
                    ray = Ray { origin, dir };
                }
                (FreeFlight::Escaped, None) => {
                    out.radiance += weight * self.environment.radiance(ray.dir, out.vertices == 0);
                    return out;
                }
            }
            out.vertices += 1;
            if out.vertices >= self.max_bounces || weight.max_element() <= 0.0 {
                return out;
            }
            if out.vertices >= ROULETTE_AFTER_VERTICES {
                let survive = weight.max_element().min(1.0);
                if rng.uniform() >= survive {
                    return out;
                }
                weight /= survive;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;
    use crate::volume::density::CloudTextures;
    use std::sync::Arc;

    /// The white furnace: in a uniform environment of radiance 1 with no sun, a medium of
    /// albedo 1 only redirects light, so every path's expected radiance is exactly 1 —
    /// whatever the density, g and the number of scattering events. Any bias in free-flight
    /// sampling, phase sampling or Russian roulette shows as a mean away from 1.
    #[test]
    fn white_furnace_conserves_radiance() {
        let scene = Scene::default();
        let tex = Arc::new(CloudTextures::bake(scene.clouds.seed));
        for (density, g) in [(0.05, 0.0), (0.2, 0.8), (0.05, -0.3)] {
            let mut clouds = scene.clouds.clone();
            clouds.density = density;
            let medium = CloudMedium::new(&clouds, 0.0, Some(tex.clone()));
            let ps = PathScene {
                medium: PathMedium::near(Some(&medium)),
                terrain: None,
                environment: Environment::Uniform(Vec3::ONE),
                to_sun: Vec3::Y,
                sun_irradiance: Vec3::ZERO,
                cloud_albedo: 1.0,
                g,
                terrain_materials: Materials::of_patch(&scene.terrain),
                max_bounces: 1_000_000,
            };
            let c = 0.5 * (medium.bounds.min + medium.bounds.max);
            let eye = c - Vec3::new(0.0, 0.0, 9000.0) + Vec3::new(0.0, -300.0, 0.0);
            let (n, mut sum, mut vertices) = (4000u32, 0.0f64, 0u64);
            for k in 0..n {
                let mut rng = SampleStream::new(k % 64, k / 64, 0, 0);
                let target = c + Vec3::new(
                    (rng.uniform() - 0.5) * 4000.0,
                    (rng.uniform() - 0.5) * 600.0,
                    0.0,
                );
                let s = ps.radiance(
                    Ray {
                        origin: eye,
                        dir: (target - eye).normalize(),
                    },
                    &mut rng,
                );
                sum += f64::from(s.radiance.x);
                vertices += u64::from(s.vertices);
                assert_eq!(s.radiance.x, s.radiance.z);
            }
            let mean = sum / f64::from(n);
            let mean_vertices = vertices as f64 / f64::from(n);
            assert!(
                mean_vertices > 1.0,
                "σ {density}: {mean_vertices} vertices per path"
            );
            // Weights above 1 come only from roulette survivors; a few percent of noise.
            assert!((mean - 1.0).abs() < 0.03, "σ {density}, g {g}: mean {mean}");
        }
    }
}
