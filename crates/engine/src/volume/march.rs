//! The cloud integrators: how a view ray's interval inside the cloud box is turned into the
//! radiance it carries to the eye and the transmittance of what lies behind.
//!
//! Every integrator evaluates the same source term per unit extinction at a point `p`,
//!
//! `J(p) = albedo · E_sun · [p_HG(g, cos θ) · exp(−τ_sun(p))  +  L_ms(p, −ωv)]  +  ambient term`
//!
//! — single scattering, and with `clouds.multiscatter` every higher order: `L_ms` is the light
//! that has already scattered once or more, scattered toward the eye, read from the grid the
//! photons of [`crate::volume::scattered`] traced from the sun (per unit irradiance). The integrators
//! differ only in how the ray is integrated:
//!
//! - `seed` (the original design): N equal steps, Riemann sum in the design's order
//!   `L += J·σt·Δ·T; T *= exp(−σt·Δ)`, the light march of M equal steps at every sample with
//!   σt > 0, stop when T < 0.01. It overshoots where σt·Δ is large (by τ/(1 − e^{−τ})).
//! - `fast` (the default): N equal steps with a per-pixel jittered sample inside each, cells of
//!   zero majorant skipped by whole steps (exact: the skipped samples have σt = 0), the
//!   energy-conserving analytic step `L += T · J · (1 − e^{−σt·Δ})` (= T·J·σt·∫e^{−σt s}ds;
//!   computed as `−expm1(−τ)`, exact for any τ), τ_sun from the precomputed grid, stop when
//!   T < 1e-4.
//! - `reference`: the analytic step with Δ ≤ 4 m and σ_maj·Δ ≤ 0.1, empty cells skipped, the
//!   fine light march (Δ ≤ 4 m) at every sample, stop when T < 1e-6.

use glam::{Vec3, Vec3A};

use super::density::CloudMedium;
use super::majorant::{CellCrossing, MajorantGrid};
use super::phase::henyey_greenstein;
use super::scattered::ScatteredLight;
use super::sun::{FineMarch, OpticalDepth, SunDepthGrid, march_equal_steps, march_fine};
use crate::math::{Ray, smoothstep};
use crate::scene::Integrator;

/// Reference integrator: longest view step (m).
pub const REFERENCE_VIEW_STEP_M: f32 = 4.0;
/// Reference integrator: largest majorant optical depth of one view step.
pub const REFERENCE_VIEW_STEP_TAU: f32 = 0.1;
/// Reference integrator: the light march. It integrates ∫σt, whose error depends on resolving
/// σt's variation (texels of ≥ 35 m), so steps are bounded by length only; it stops once
/// T_sun < e^−40.
pub const REFERENCE_LIGHT: FineMarch = FineMarch {
    max_step_m: 4.0,
    max_step_tau: f32::INFINITY,
    tau_cutoff: 40.0,
};
/// `fast`: the longest view step of a full-quality frame (m). Cloud features are about a
/// detail texel (the detail texture's 32 texels over `noise_scale / 5.3`: 59 m at the default
/// scale) wide; steps of 375 m (32 over a 12 km span) left the low-sun presets 27–34 % from
/// `reference`, 50 m steps about 5 %.
pub const FAST_MAX_VIEW_STEP_M: f32 = 50.0;
/// `fast`: the most steps of one view ray, whatever the cap asks.
const MAX_FAST_STEPS: u32 = 100_000;
/// Early termination thresholds on the view transmittance.
pub const SEED_MIN_TRANSMITTANCE: f32 = 0.01;
/// `fast` stops a ray once its transmittance falls below this.
pub const FAST_MIN_TRANSMITTANCE: f32 = 1e-4;
/// `reference` stops a ray once its transmittance falls below this.
pub const REFERENCE_MIN_TRANSMITTANCE: f32 = 1e-6;
/// Safety bound on the iterations of one adaptive march (never reached in valid scenes).
const MAX_ITERATIONS: u32 = 4_000_000;
/// What the source needs of a ray's direction, computed once per ray (see
/// [`MarchContext::phase_terms`]).
struct PhaseTerms {
    /// The single-scattering phase value `p_HG(g, cos θ)`.
    sun: f32,
    /// The direction the light scattered toward the eye leaves in, `−ωv`.
    toward_eye: Vec3,
}

/// Everything a view-ray march needs, for one frame.
pub struct MarchContext<'a> {
    /// Which integrator marches.
    pub integrator: Integrator,
    /// The medium marched through.
    pub medium: &'a CloudMedium,
    /// τ_sun grid (`fast` only).
    pub sun_grid: Option<&'a SunDepthGrid>,
    /// Light scattered at least once (`clouds.multiscatter`): every order ≥ 2.
    pub scattered: Option<&'a ScatteredLight>,
    /// Unit vector toward the sun.
    pub to_sun: Vec3,
    /// Sunlight reaching the clouds; zero when the sun is below the horizon.
    pub sun_irradiance: Vec3,
    /// Single-scattering albedo σs/σt.
    pub albedo: f32,
    /// Henyey–Greenstein asymmetry.
    pub g: f32,
    /// Ambient radiance (sky mean × clouds.ambient); zero turns the term off.
    pub ambient: Vec3,
    /// Whether the light scattered more than once is added (`clouds.multiscatter`, from
    /// `scattered`).
    pub multiscatter: bool,
    /// The powder term (art term).
    pub powder: bool,
    /// Steps per view ray (`seed`, `fast`).
    pub view_steps: u32,
    /// Steps of the light march (`seed`).
    pub light_steps: u32,
    /// `fast`: the longest view step (m); a longer span takes more than `view_steps` steps.
    /// Infinite: exactly `view_steps` equal steps (previews, the convergence tests).
    pub max_view_step_m: f32,
    /// The cloud layer beyond the box (`clouds.horizon`): its shadow on the terrain.
    pub horizon: Option<&'a super::horizon::HorizonLayer>,
    /// `reference` only: divides its step bounds (1 = the reference; 2 = twice as fine, to
    /// measure its own convergence; 0.5 = twice as coarse, the bench's cheaper checks).
    pub reference_refinement: f32,
}

/// The result of one view ray through the clouds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RayResult {
    /// In-scattered radiance toward the eye (linear RGB).
    pub radiance: Vec3,
    /// Transmittance of the interval: what lies behind is seen times this.
    pub transmittance: f32,
    /// Where along the ray the cloud is: the opacity-weighted mean ray parameter
    /// `∫ t·dα / ∫ dα` (α = 1 − T) — the depth temporal reuse reprojects with and the air in
    /// front of the cloud is taken at. The middle of the interval when the ray gathered
    /// (almost) no opacity.
    pub depth: f32,
    /// Density samples taken along the view ray.
    pub density_samples: u32,
    /// Density samples taken by its light marches.
    pub light_samples: u32,
}

/// How much sunlight reaches a point through the clouds, and the density samples it took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SunShadow {
    /// Beer–Lambert transmittance toward the sun, in [0, 1].
    pub transmittance: f32,
    /// Density samples taken.
    pub samples: u32,
}

impl MarchContext<'_> {
    /// Whether the sun contributes at all (light marches are skipped otherwise).
    fn sun_on(&self) -> bool {
        self.sun_irradiance.max_element() > 0.0 && self.to_sun.y >= 0.0
    }

    /// τ_sun at `p` with the integrator's light method.
    #[inline]
    fn sun_tau(&self, p: Vec3) -> OpticalDepth {
        match self.integrator {
            Integrator::EqualSteps => {
                march_equal_steps(self.medium, p, self.to_sun, self.light_steps)
            }
            // `path` frames never march view rays; where a deterministic light march is asked
            // of one, it is the reference's.
            Integrator::Reference | Integrator::Path => {
                march_fine(self.medium, p, self.to_sun, self.reference_light())
            }
            Integrator::Fast => match self.sun_grid {
                Some(g) => OpticalDepth {
                    tau: g.tau(p),
                    samples: 0,
                },
                None => march_equal_steps(self.medium, p, self.to_sun, self.light_steps),
            },
        }
    }

    /// Sun transmittance through the clouds seen from any point (the terrain's cloud shadow),
    /// and the density samples it took.
    pub fn sun_transmittance_from(&self, p: Vec3) -> SunShadow {
        if !self.sun_on() {
            return SunShadow {
                transmittance: 0.0,
                samples: 0,
            };
        }
        let depth = match (self.integrator, self.sun_grid) {
            (Integrator::Fast, Some(g)) => OpticalDepth {
                tau: g.tau_from(self.medium, p, self.to_sun),
                samples: 0,
            },
            _ => self.sun_tau_anywhere(p),
        };
        let beyond_box = self.horizon.map_or(0.0, |h| h.sun_tau_from(p, self.to_sun));
        SunShadow {
            transmittance: (-(depth.tau + beyond_box)).exp(),
            samples: depth.samples,
        }
    }

    fn sun_tau_anywhere(&self, p: Vec3) -> OpticalDepth {
        match self.integrator {
            Integrator::Reference => {
                march_fine(self.medium, p, self.to_sun, self.reference_light())
            }
            _ => march_equal_steps(self.medium, p, self.to_sun, self.light_steps),
        }
    }

    fn reference_light(&self) -> FineMarch {
        let r = self.reference_refinement.max(1e-3);
        FineMarch {
            max_step_m: REFERENCE_LIGHT.max_step_m / r,
            ..REFERENCE_LIGHT
        }
    }

    /// The phase terms of the source along one ray: the scattering angle is the same at every
    /// sample of a ray, so they are evaluated once per ray, not per sample.
    #[inline]
    fn phase_terms(&self, ray_dir: Vec3) -> PhaseTerms {
        PhaseTerms {
            sun: henyey_greenstein(self.g, ray_dir.dot(self.to_sun)),
            toward_eye: -ray_dir,
        }
    }

    /// The scattered-light grid, when `clouds.multiscatter` adds it.
    #[inline]
    fn scattered_light(&self) -> Option<&ScatteredLight> {
        self.scattered.filter(|_| self.multiscatter)
    }

    /// Source per unit extinction J(p) (see the module doc), given σt(p) > 0.
    #[inline]
    fn source(&self, p: Vec3, sigma_t: f32, phase: &PhaseTerms, samples: &mut u32) -> Vec3 {
        let mut j = Vec3::ZERO;
        let scattered = self.scattered_light();
        let mut earlier = scattered.map(|l| l.in_scattered(p, self.g, phase.toward_eye));
        // Beside a layer that goes on beyond the box, the box's scattered light near its walls
        // turns into the far layer's (see `horizon::HorizonLayer::wall_blend`).
        let blend = self.horizon.and_then(|h| h.wall_blend(p));
        if self.sun_on() {
            let OpticalDepth { tau, samples: n } = self.sun_tau(p);
            *samples += n;
            if let (Some(e), Some((w, profile))) = (earlier.as_mut(), blend) {
                let h = ((p.y - self.medium.bounds.min.y) / self.medium.bounds.size().y)
                    .clamp(0.0, 1.0);
                *e = profile.blend(*e, w, tau, h);
            }
            let mut s = phase.sun * (-tau).exp();
            if let Some(e) = earlier {
                s += e.sun;
            }
            let s = if self.powder {
                s * (1.0 - (-2.0 * sigma_t * 60.0).exp() * 0.8)
            } else {
                s
            };
            j += self.sun_irradiance * s;
        }
        if !self.sun_on()
            && let (Some(e), Some((w, profile))) = (earlier.as_mut(), blend)
        {
            let h =
                ((p.y - self.medium.bounds.min.y) / self.medium.bounds.size().y).clamp(0.0, 1.0);
            *e = profile.blend(*e, w, 0.0, h);
        }
        if self.ambient.max_element() > 0.0 {
            match (scattered, earlier) {
                // Skylight traced through the clouds, every order.
                (Some(l), Some(e)) if l.has_sky() => j += self.ambient * e.sky,
                _ => {
                    // Isotropic sky light, brighter toward the layer top (a crude occlusion
                    // term).
                    let h = ((p.y - self.medium.bounds.min.y) / self.medium.bounds.size().y)
                        .clamp(0.0, 1.0);
                    j += self.ambient
                        * (0.25 + 0.75 * smoothstep(0.0, 1.0, h))
                        * (1.0 / (4.0 * std::f32::consts::PI));
                }
            }
        }
        j * self.albedo
    }

    /// Marches the view ray over `[t0, t1]` (already clipped to the box and the terrain).
    /// `jitter` ∈ [0, 1) places the `fast` integrator's sample inside each step.
    ///
    /// The march runs on a local ray starting at the box entry, so its precision depends on
    /// the size of the box, not on how far away the camera is.
    pub fn march(&self, ray: &Ray, t0: f32, t1: f32, jitter: f32) -> RayResult {
        let local = Ray {
            origin: ray.at(t0),
            dir: ray.dir,
        };
        let len = t1 - t0;
        if len.is_nan() || len <= 0.0 {
            return RayResult {
                transmittance: 1.0,
                ..Default::default()
            };
        }
        let mut out = match self.integrator {
            Integrator::EqualSteps => self.march_seed(&local, 0.0, len),
            Integrator::Fast => self.march_fast(&local, 0.0, len, jitter),
            Integrator::Reference | Integrator::Path => self.march_reference(&local, 0.0, len),
        };
        out.depth = t0
            + if out.depth > 0.0 {
                out.depth
            } else {
                0.5 * len
            };
        out
    }

    fn march_seed(&self, ray: &Ray, t0: f32, t1: f32) -> RayResult {
        let n = self.view_steps.max(1);
        let dt = (t1 - t0) / n as f32;
        let phase = self.phase_terms(ray.dir);
        let mut out = RayResult {
            transmittance: 1.0,
            ..Default::default()
        };
        let mut depth_sum = 0.0f32;
        for k in 0..n {
            let t = t0 + (k as f32 + 0.5) * dt;
            let p = ray.at(t);
            let sigma = self.medium.sigma_t(p);
            out.density_samples += 1;
            if sigma > 0.0 {
                let j = self.source(p, sigma, &phase, &mut out.light_samples);
                out.radiance += j * sigma * dt * out.transmittance;
                let t_before = out.transmittance;
                out.transmittance *= (-sigma * dt).exp();
                depth_sum += t * (t_before - out.transmittance);
                if out.transmittance < SEED_MIN_TRANSMITTANCE {
                    break;
                }
            }
        }
        let opacity = 1.0 - out.transmittance;
        if opacity > 1e-4 {
            out.depth = depth_sum / opacity;
        }
        out
    }

    fn march_fast(&self, ray: &Ray, t0: f32, t1: f32, jitter: f32) -> RayResult {
        // At least `view_steps`, and steps no longer than the cap: a view ray skimming a
        // 12 km box through 32 steps of 375 m under-samples clouds a few hundred metres wide.
        let by_length = ((t1 - t0) / self.max_view_step_m).ceil();
        let n = if by_length > self.view_steps as f32 {
            (by_length as u32).min(MAX_FAST_STEPS)
        } else {
            self.view_steps.max(1)
        };
        let dt = (t1 - t0) / n as f32;
        let phase = self.phase_terms(ray.dir);
        let grid = self.medium.majorants();
        let mut out = RayResult {
            transmittance: 1.0,
            ..Default::default()
        };
        let mut depth_sum = 0.0f32;
        // The samples' positions in majorant cells: one addition per step.
        let q_first = grid.to_cells(ray.at(t0 + jitter * dt));
        let q_step = Vec3A::from(ray.dir * (dt * grid.inv_cell));
        let steps = if self.medium.skip_empty {
            occupied_steps(grid, ray.origin.into(), ray.dir.into(), t0, dt, jitter, n)
        } else {
            0..n
        };
        // The majorant cells are about one step wide: one lookup per step decides, and a
        // sample in an empty cell is skipped (its σt is zero exactly). The densities do not
        // depend on what the ray gathered before them, so they are taken four at a time
        // (`sigma_t_lanes`, the same values) and accumulated in order; those past an early
        // termination are not counted.
        let skip_empty = self.medium.skip_empty;
        let mut occupied =
            steps.filter(|&k| !skip_empty || grid.occupied_in_cells(q_first + q_step * k as f32));
        'groups: loop {
            let mut ks = [0u32; 4];
            let mut len = 0;
            while len < 4 {
                match occupied.next() {
                    Some(k) => {
                        ks[len] = k;
                        len += 1;
                    }
                    None => break,
                }
            }
            if len == 0 {
                break;
            }
            let t_of = |l: usize| t0 + (ks[l.min(len - 1)] as f32 + jitter) * dt;
            let ts = glam::Vec4::new(t_of(0), t_of(1), t_of(2), t_of(3));
            // `ray.at(t)` in lanes: the same products and sums per lane.
            let (o, d) = (ray.origin, ray.dir);
            let along = |o: f32, d: f32| glam::Vec4::splat(o) + glam::Vec4::splat(d) * ts;
            let sigmas =
                self.medium
                    .sigma_t_lanes(along(o.x, d.x), along(o.y, d.y), along(o.z, d.z));
            for l in 0..len {
                let (t, sigma) = (ts[l], sigmas[l]);
                out.density_samples += 1;
                if sigma > 0.0 {
                    let p = ray.at(t);
                    let j = self.source(p, sigma, &phase, &mut out.light_samples);
                    let tau = sigma * dt;
                    let t_before = out.transmittance;
                    // e^−τ − 1, accurate for a thin step; the step's transmittance is 1 + that.
                    let absorbed = -(-tau).exp_m1();
                    out.radiance += j * (out.transmittance * absorbed);
                    out.transmittance *= 1.0 - absorbed;
                    if out.transmittance < FAST_MIN_TRANSMITTANCE {
                        // Treated as opaque from here: what lies behind is not seen.
                        out.transmittance = 0.0;
                    }
                    depth_sum += t * (t_before - out.transmittance);
                    if out.transmittance == 0.0 {
                        break 'groups;
                    }
                }
            }
            if len < 4 {
                break;
            }
        }
        let opacity = 1.0 - out.transmittance;
        if opacity > 1e-4 {
            out.depth = depth_sum / opacity;
        }
        out
    }

    fn march_reference(&self, ray: &Ray, t0: f32, t1: f32) -> RayResult {
        let phase = self.phase_terms(ray.dir);
        let grid = self.medium.majorants();
        let mut out = RayResult {
            transmittance: 1.0,
            ..Default::default()
        };
        // Accumulate in f64: thousands of small steps.
        let mut radiance = glam::DVec3::ZERO;
        let mut transmittance = 1.0f64;
        let mut depth_sum = 0.0f64;
        let mut t = t0;
        let mut iterations = 0;
        while t < t1 && iterations < MAX_ITERATIONS {
            iterations += 1;
            let CellCrossing {
                sigma_maj: maj,
                t_exit: t_cell,
            } = grid.cell_at(ray, t);
            let t_cell = t_cell.min(t1);
            if maj <= 0.0 && self.medium.skip_empty {
                t = t_cell;
                continue;
            }
            let refine = self.reference_refinement.max(1e-3);
            let dt = (REFERENCE_VIEW_STEP_M / refine)
                .min(REFERENCE_VIEW_STEP_TAU / refine / maj)
                .min(t_cell - t)
                .max((1.0 + t.abs()) * 1e-5)
                .min(t1 - t);
            let p = ray.at(t + 0.5 * dt);
            let sigma = self.medium.sigma_t(p);
            out.density_samples += 1;
            if sigma > 0.0 {
                let j = self.source(p, sigma, &phase, &mut out.light_samples);
                let tau = sigma as f64 * dt as f64;
                radiance += j.as_dvec3() * (transmittance * -(-tau).exp_m1());
                let t_before = transmittance;
                transmittance *= (-tau).exp();
                if transmittance < REFERENCE_MIN_TRANSMITTANCE as f64 {
                    // Treated as opaque from here: what lies behind is not seen.
                    transmittance = 0.0;
                }
                depth_sum += f64::from(t + 0.5 * dt) * (t_before - transmittance);
                if transmittance == 0.0 {
                    break;
                }
            }
            t += dt;
        }
        out.radiance = radiance.as_vec3();
        out.transmittance = transmittance as f32;
        if 1.0 - transmittance > 1e-4 {
            out.depth = (depth_sum / (1.0 - transmittance)) as f32;
        }
        out
    }
}

/// The steps `k` of a march (samples at `t0 + (k + jitter)·dt`, `k < n`) that may fall in an
/// occupied majorant cell: those inside the bounds of the occupied cells
/// ([`MajorantGrid::occupied_bounds`]), one step of margin either side. The others are in
/// empty cells for certain, so skipping them changes nothing but the time (fair-weather
/// cumulus leave the top third of the layer empty). The ray comes in SIMD lanes: read back
/// from the `Ray` the march had just stored, its origin was one 16-byte load over a 12-byte
/// store, which cannot be forwarded, and the march stalled on the instruction after it.
fn occupied_steps(
    grid: &MajorantGrid,
    origin: Vec3A,
    dir: Vec3A,
    t0: f32,
    dt: f32,
    jitter: f32,
    n: u32,
) -> std::ops::Range<u32> {
    let Some((ta, tb)) = grid
        .occupied_bounds()
        .and_then(|b| b.intersect_lanes(origin, dir, f32::INFINITY))
    else {
        return 0..0;
    };
    let k = |t: f32| (t - t0) / dt - jitter;
    let first = (k(ta).floor() - 1.0).clamp(0.0, n as f32) as u32;
    let end = (k(tb).ceil() + 1.0).clamp(0.0, n as f32) as u32;
    first..end.max(first)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{CloudShape, Scene};
    use crate::volume::phase::henyey_greenstein;

    /// The closed form of the engine issue: a uniform box under an overhead sun, viewed by a
    /// horizontal ray at depth h below the top over a path L:
    /// L = E · albedo · p_HG(0) · e^{−σ h} · (1 − e^{−σ L}).
    fn closed_form_case(
        integrator: Integrator,
        sigma: f32,
        path_l: f32,
        h: f32,
        steps: u32,
    ) -> (f32, f32) {
        let mut c = Scene::default().clouds;
        c.shape = CloudShape::Uniform;
        c.density = sigma as f64;
        c.altitude = 0.0;
        c.thickness = 1000.0;
        c.extent = path_l as f64;
        let medium = CloudMedium::new(&c, 0.0, None);
        let grid = SunDepthGrid::build(&medium, Vec3::Y);
        let g = 0.6;
        let ctx = MarchContext {
            integrator,
            medium: &medium,
            sun_grid: Some(&grid),
            scattered: None,
            to_sun: Vec3::Y,
            sun_irradiance: Vec3::splat(2.0),
            albedo: 0.9,
            g,
            ambient: Vec3::ZERO,
            multiscatter: false,
            powder: false,
            view_steps: steps,
            light_steps: 8,
            max_view_step_m: f32::INFINITY,
            horizon: None,
            reference_refinement: 1.0,
        };
        let y = 1000.0 - h;
        let ray = Ray {
            origin: Vec3::new(-path_l, y, 0.0),
            dir: Vec3::X,
        };
        let (t0, t1) = medium.bounds.intersect(&ray, f32::INFINITY).unwrap();
        let r = ctx.march(&ray, t0, t1, 0.37);
        let expect = 2.0
            * 0.9
            * henyey_greenstein(g, 0.0)
            * (-sigma * h).exp()
            * -(-sigma * path_l).exp_m1();
        (r.radiance.x, expect)
    }

    #[test]
    fn steps_outside_the_occupied_bounds_are_all_in_empty_cells() {
        let scene = Scene::bundled_default();
        let tex = std::sync::Arc::new(crate::volume::density::CloudTextures::bake(1));
        let m = CloudMedium::new(&scene.clouds, 0.0, Some(tex));
        let grid = m.majorants();
        let mut rng = 0x2545_f491_u32;
        let mut next = || {
            rng = crate::math::hash_u32(rng);
            rng as f32 / u32::MAX as f32
        };
        let (mut skipped, mut total) = (0u32, 0u32);
        for _ in 0..4000 {
            // Rays from below, inside and above the layer, in every direction (some level).
            let origin = Vec3::new(
                (next() - 0.5) * 16000.0,
                500.0 + next() * 3000.0,
                (next() - 0.5) * 16000.0,
            );
            let mut dir = Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
            if next() < 0.1 {
                dir.y = 0.0;
            }
            let Some(dir) = dir.try_normalize() else {
                continue;
            };
            let Some((t0, t1)) = m.bounds.intersect(&Ray { origin, dir }, f32::INFINITY) else {
                continue;
            };
            let ray = Ray {
                origin: origin + dir * t0,
                dir,
            };
            let n = 1 + (next() * 100.0) as u32;
            let (dt, jitter) = ((t1 - t0) / n as f32, next());
            let kept = occupied_steps(grid, ray.origin.into(), ray.dir.into(), 0.0, dt, jitter, n);
            let q_first = grid.to_cells(ray.at(jitter * dt));
            let q_step = Vec3A::from(ray.dir * (dt * grid.inv_cell));
            for k in (0..n).filter(|k| !kept.contains(k)) {
                assert!(
                    !grid.occupied_in_cells(q_first + q_step * k as f32),
                    "step {k} of {n} skipped in an occupied cell ({origin} → {dir})"
                );
                skipped += 1;
            }
            total += n;
        }
        // The top third of the default layer is empty, and its rim: many steps are skipped.
        assert!(skipped * 10 > total, "{skipped} of {total} steps skipped");
    }

    #[test]
    fn closed_form_thin_and_thick_reference_and_fast() {
        for integrator in [Integrator::Reference, Integrator::Fast] {
            for (sigma, l, h) in [(1e-4f32, 1000.0f32, 300.0f32), (1.0, 1000.0, 2.0)] {
                let (got, expect) = closed_form_case(integrator, sigma, l, h, 64);
                let rel = (got - expect).abs() / expect;
                assert!(
                    rel < 5e-3,
                    "{integrator:?} σ={sigma}: {got} vs {expect} ({rel})"
                );
            }
        }
    }

    #[test]
    fn fast_is_exact_at_any_step_count() {
        for steps in [1, 2, 7, 64, 1000] {
            for sigma in [1e-6f32, 1e-3, 0.1, 10.0] {
                let (got, expect) = closed_form_case(Integrator::Fast, sigma, 2000.0, 0.05, steps);
                let rel = (got - expect).abs() / expect.max(1e-30);
                assert!(rel < 1e-2, "steps={steps} σ={sigma}: {got} vs {expect}");
            }
        }
    }

    #[test]
    fn seed_overshoots_in_stiff_media() {
        // One step with τ = 5 brightens by τ/(1 − e^{−τ}) ≈ 5 (the design's Riemann sum).
        let (got, expect) = closed_form_case(Integrator::EqualSteps, 0.005, 1000.0, 0.0, 1);
        let ratio = got / expect;
        assert!(
            (ratio - 5.0 / (1.0 - (-5.0f32).exp())).abs() < 0.05,
            "{ratio}"
        );
    }
}
