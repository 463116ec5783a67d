//! The cloud layer beyond the box (`clouds.horizon`): the same procedural field out to the
//! horizon on the curved planet, marched with steps that grow with distance, lit by its own
//! coarse sun-depth grid, and casting shadows on the far terrain.
//!
//! **Layer coordinates.** The layer follows the planet: a world point `p` is at layer point
//! `(x, y + drop(x, z), z)`, where `drop` is how far the planet's sphere (tangent to the ground
//! plane at the origin, [`crate::terrain::ground::curvature_drop_m`]) lies below the plane. The field,
//! its majorants and its sun-depth grid live in layer coordinates, where the layer is a flat
//! slab; the sun's direction is taken as the same everywhere in them (the local vertical turns
//! by 1.3° over 150 km).
//!
//! **Beside the box.** The box keeps its own medium and light (sun-depth grid, scattered
//! light); the layer's march leaves out the part of each view ray inside the box, and the
//! terrain's shadow the part of each sun ray inside it. With `clouds.horizon` the box's field
//! has no wall fade, so the two fields meet without a seam.
//!
//! **Steps.** A view step is [`FAR_STEP_FRACTION`](crate::volume::horizon::FAR_STEP_FRACTION)
//! of its distance from the eye, at least
//! [`FAR_MIN_STEP_M`](crate::volume::horizon::FAR_MIN_STEP_M) and at most a sixteenth of its
//! span, and at most [`FAR_MAX_STEPS`](crate::volume::horizon::FAR_MAX_STEPS) per ray: a pixel's
//! cost grows with the logarithm of the distance, not with it, and a ray skimming 150 km of
//! layer costs about what one crossing a box does.
//!
//! **Light.** Single scattering with τ_sun from the layer's nested grids; with
//! `clouds.multiscatter` the higher orders and the skylight from the box's photons, read through
//! a profile over depth toward the sun and height
//! ([`ScatteredProfile`](crate::volume::horizon::ScatteredProfile)); without clouds in the box,
//! an octave sum (`Σ aⁱ · p_HG(cⁱ g) · e^{−bⁱ τ}`, a = b = c = ½, after Wrenninge's
//! multiple-scattering approximation) and the box's height term for the sky.

use std::sync::Arc;

use glam::{DVec3, Vec3};

use super::density::CloudMedium;
use super::march::{MarchContext, RayResult};
use super::phase::henyey_greenstein;
use super::sun::SunDepthGrid;
use crate::math::{Aabb, smoothstep};

/// The layer reaches at least this far from the origin (m).
pub const MIN_REACH_M: f32 = 150_000.0;
/// … and at most this far.
pub const MAX_REACH_M: f32 = 500_000.0;
/// Reaches are rounded up to a multiple of this, so a camera that moves a little keeps the
/// layer (and its grid).
pub const REACH_STEP_M: f32 = 25_000.0;
/// A view step is this fraction of its distance from the eye.
pub const FAR_STEP_FRACTION: f32 = 0.01;
/// The shortest view step (m): the box's longest.
pub const FAR_MIN_STEP_M: f32 = 50.0;
/// The most steps of one view ray through the layer.
pub const FAR_MAX_STEPS: u32 = 192;
/// How much finer than the fast march the `reference` integrator marches the layer (every
/// step bound divided, the budget multiplied): the bench's errors on a scene with the layer
/// then include the far march's.
pub const REFERENCE_FAR_REFINEMENT: f32 = 4.0;
/// The march stops once the view transmittance falls below this.
const FAR_MIN_TRANSMITTANCE: f32 = 1e-3;
/// Columns of each of the layer's sun-depth grids per grid width.
pub const FAR_SUN_COLUMNS: usize = 480;
/// Half-widths of the layer's finer sun-depth grids (m), around the eye: columns of 83 m
/// within 20 km (the box's are 94 m), of 333 m within 80 km; a coarser grid over the whole
/// reach beyond.
pub const FAR_SUN_NESTED_HALF_M: [f32; 2] = [20_000.0, 80_000.0];
/// The finer grids are centred on the eye's ground point rounded to this (m), so a camera
/// that moves a little keeps them.
pub const FAR_SUN_CENTRE_STEP_M: f32 = 5_000.0;
/// A view ray's span through the layer takes at least this many steps (a steep ray crosses
/// the layer in a few hundred metres, however far away).
pub const FAR_MIN_STEPS_PER_SPAN: f32 = 16.0;
/// Layers of the layer's sun-depth grid.
pub const FAR_SUN_LAYERS: usize = 16;

/// How far the layer must reach for an eye at `eye`: to where a ray from the eye grazing the
/// planet meets the layer's top, from the eye's horizontal distance to the origin; at least
/// [`MIN_REACH_M`], rounded up to [`REACH_STEP_M`].
pub fn reach_for(eye: Vec3, layer_top_m: f32, planet_radius_m: f64) -> f32 {
    let r = planet_radius_m.max(0.0);
    let horizon = |h: f32| (2.0 * r * f64::from(h.max(0.0))).sqrt() as f32;
    let need = if r > 0.0 {
        horizon(eye.y) + horizon(layer_top_m) + eye.x.hypot(eye.z)
    } else {
        0.0
    };
    let reach = need.clamp(MIN_REACH_M, MAX_REACH_M);
    (reach / REACH_STEP_M).ceil() * REACH_STEP_M
}

/// Bins of [`ScatteredProfile`] over `u = log2(1 + τ_sun)`, half a unit wide (τ up to 63).
const TAU_BINS: usize = 12;
/// Bins of [`ScatteredProfile`] over the height in the layer.
const HEIGHT_BINS: usize = 8;
/// View rays through the box that measure the profile.
const PROFILE_RAYS: u32 = 4096;

/// The light scattered more than once in the layer beyond the box, as the box's photons
/// found it: along view rays through the box, the sunlight scattered before (per unit sun
/// irradiance, toward the eye) binned by the optical depth toward the sun, and the skylight
/// binned by height in the layer, each sample weighted by what it adds to the picture. In a field that is statistically the same
/// everywhere (the same noise, a weather map varying only its amount), what light reaches a
/// point after several scatterings depends mostly on how deep it lies toward the sun and, for
/// the sky's light, below the layer's top; so the far layer reads the box's photon grid through
/// these two curves, and the two meet at the box's walls with the same brightness.
#[derive(Clone, Debug, PartialEq)]
pub struct ScatteredProfile {
    sun: [f32; TAU_BINS],
    /// `None` without traced skylight (then the height term of the box's own fallback).
    sky: Option<[f32; HEIGHT_BINS]>,
}

/// The weighted mean per bin, empty bins (weight 0) filled from their nearest filled
/// neighbour; `None` if all are empty.
fn filled_bins<const N: usize>(sum: [f64; N], weight: [f64; N]) -> Option<[f32; N]> {
    let filled: Vec<usize> = (0..N).filter(|&k| weight[k] > 1e-12).collect();
    if filled.is_empty() {
        return None;
    }
    Some(std::array::from_fn(|k| {
        let &n = filled
            .iter()
            .min_by_key(|&&f| f.abs_diff(k))
            .unwrap_or(&filled[0]);
        (sum[n] / weight[n]) as f32
    }))
}

/// Rays of one parallel task of [`ScatteredProfile::measure`].
const PROFILE_TASK_RAYS: u32 = 256;

/// The weighted sums of a profile's bins over some of its rays.
#[derive(Default)]
struct ProfileSums {
    sun_sum: [f64; TAU_BINS],
    sun_w: [f64; TAU_BINS],
    sky_sum: [f64; HEIGHT_BINS],
    sky_w: [f64; HEIGHT_BINS],
}

impl ProfileSums {
    /// Adds ray `k` of the profile's rays from `eye`.
    fn add_ray(
        &mut self,
        medium: &CloudMedium,
        sun_tau: &impl Fn(Vec3) -> f32,
        scattered: &super::scattered::ScatteredLight,
        g: f32,
        eye: Vec3,
        k: u32,
    ) {
        let b = medium.bounds;
        // Rays from the eye through points of the box, marched in steps of the box's longest:
        // each sample weighs what it adds to the picture, `T · (1 − e^{−σΔ})`, so the profile
        // is that of the clouds' visible surfaces, as the far layer's pixels see them.
        let inner = |u: f32| WALL_BLEND + (1.0 - 2.0 * WALL_BLEND) * u;
        let f = |s: u32| crate::math::pixel_jitter(k, s, 0x5052_4f46);
        let target = b.min + b.size() * Vec3::new(inner(f(1)), f(2), inner(f(3)));
        let dir = (target - eye).normalize_or(Vec3::Y);
        let ray = crate::math::Ray { origin: eye, dir };
        let Some((t0, t1)) = b.intersect(&ray, f32::INFINITY) else {
            return;
        };
        let toward_eye = -dir;
        let dt = super::march::FAST_MAX_VIEW_STEP_M;
        let mut transmittance = 1.0f32;
        let mut t = t0 + f(4) * dt;
        while t < t1 && transmittance > 1e-3 {
            let p = ray.at(t);
            t += dt;
            let sigma = medium.sigma_t(p);
            if sigma <= 0.0 {
                continue;
            }
            let absorbed = -(-sigma * dt).exp_m1();
            let w = f64::from(transmittance * absorbed);
            transmittance *= 1.0 - absorbed;
            // Inside the band of the walls only, where no photons were lost through them.
            let (ex, ez) = ((p - b.min) / b.size(), (b.max - p) / b.size());
            if ex.x.min(ez.x).min(ex.z.min(ez.z)) < WALL_BLEND {
                continue;
            }
            let e = scattered.in_scattered(p, g, toward_eye);
            let u = (1.0 + sun_tau(p).max(0.0)).log2();
            let bin = ((u * 2.0) as usize).min(TAU_BINS - 1);
            self.sun_sum[bin] += w * f64::from(e.sun);
            self.sun_w[bin] += w;
            let h = ((p.y - b.min.y) / b.size().y).clamp(0.0, 1.0);
            let hb = ((h * HEIGHT_BINS as f32) as usize).min(HEIGHT_BINS - 1);
            self.sky_sum[hb] += w * f64::from(e.sky);
            self.sky_w[hb] += w;
        }
    }

    /// Adds another task's sums.
    fn merge(&mut self, o: &ProfileSums) {
        fn add<const N: usize>(a: &mut [f64; N], b: &[f64; N]) {
            a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
        }
        add(&mut self.sun_sum, &o.sun_sum);
        add(&mut self.sun_w, &o.sun_w);
        add(&mut self.sky_sum, &o.sky_sum);
        add(&mut self.sky_w, &o.sky_w);
    }
}

impl ScatteredProfile {
    /// Measures the profile on the box's medium, its τ_sun (`sun_tau`) and its photon grid,
    /// seen from `eye`, inside the band of [`WALL_BLEND`] along the walls (where photons that
    /// left through them are missing); `None` when the box holds no cloud there.
    pub fn measure(
        medium: &CloudMedium,
        sun_tau: impl Fn(Vec3) -> f32 + Sync,
        scattered: &super::scattered::ScatteredLight,
        g: f32,
        eye: Vec3,
    ) -> Option<ScatteredProfile> {
        use rayon::prelude::*;
        // Each task's sums are added in ray order: the same profile on any thread count.
        let tasks: Vec<ProfileSums> = (0..PROFILE_RAYS.div_ceil(PROFILE_TASK_RAYS))
            .into_par_iter()
            .map(|task| {
                let mut sums = ProfileSums::default();
                let rays =
                    task * PROFILE_TASK_RAYS..((task + 1) * PROFILE_TASK_RAYS).min(PROFILE_RAYS);
                for k in rays {
                    sums.add_ray(medium, &sun_tau, scattered, g, eye, k);
                }
                sums
            })
            .collect();
        let mut total = ProfileSums::default();
        for t in &tasks {
            total.merge(t);
        }
        let ProfileSums {
            sun_sum,
            sun_w,
            sky_sum,
            sky_w,
        } = total;
        Some(ScatteredProfile {
            sun: filled_bins(sun_sum, sun_w)?,
            sky: if scattered.has_sky() {
                filled_bins(sky_sum, sky_w)
            } else {
                None
            },
        })
    }

    /// The sunlight scattered before at optical depth `tau` toward the sun.
    #[inline]
    fn sun_at(&self, tau: f32) -> f32 {
        lerp_bins(&self.sun, (1.0 + tau.max(0.0)).log2() * 2.0 - 0.5)
    }

    /// The skylight at height fraction `h` in the layer (`None` without traced skylight).
    #[inline]
    fn sky_at(&self, h: f32) -> Option<f32> {
        self.sky
            .as_ref()
            .map(|s| lerp_bins(s, h * HEIGHT_BINS as f32 - 0.5))
    }
}

impl ScatteredProfile {
    /// The box's scattered light `e` at optical depth `tau` toward the sun and height fraction
    /// `h`, moved a fraction `w` toward this profile's.
    #[inline]
    pub fn blend(
        &self,
        e: super::scattered::InScattered,
        w: f32,
        tau: f32,
        h: f32,
    ) -> super::scattered::InScattered {
        let sky = self.sky_at(h).unwrap_or(e.sky);
        super::scattered::InScattered {
            sun: e.sun + (self.sun_at(tau) - e.sun) * w,
            sky: e.sky + (sky - e.sky) * w,
        }
    }
}

/// Linear interpolation between bin centres at bin coordinate `x` (clamped at the ends).
#[inline]
fn lerp_bins<const N: usize>(bins: &[f32; N], x: f32) -> f32 {
    let x = x.clamp(0.0, (N - 1) as f32);
    let k = (x as usize).min(N - 2);
    let f = x - k as f32;
    bins[k] + (bins[k + 1] - bins[k]) * f
}

/// The layer to the horizon of one frame.
#[derive(Clone)]
pub struct HorizonLayer {
    /// The field in layer coordinates ([`CloudMedium::layer_to_horizon`]).
    pub medium: Arc<CloudMedium>,
    /// τ toward the sun in layer coordinates, finest first, each with the centre and the
    /// half-width of the square it covers (m); empty when the sun is down.
    pub sun_grids: Vec<(Arc<SunDepthGrid>, glam::Vec2, f32)>,
    /// The box, which the layer's marches leave out.
    pub near_box: Aabb,
    /// A view step's length per metre of distance from the eye ([`FAR_STEP_FRACTION`]; twice
    /// that in previews).
    pub step_fraction: f32,
    /// Divides every step bound (the fraction, the shortest step, a span's share) and
    /// multiplies the step budget: 1 for the fast march, [`REFERENCE_FAR_REFINEMENT`] times the
    /// reference's own refinement for `reference`.
    pub refinement: f32,
    /// The planet's radius (m; 0 = flat).
    pub planet_radius_m: f64,
    /// Horizontal reach from the origin (m).
    pub reach_m: f32,
    /// The box's light scattered more than once, by depth and height (`clouds.multiscatter`
    /// with clouds in the box); `None`: the octave sum and the height term.
    pub scattered: Option<ScatteredProfile>,
    /// `reference`: τ toward the sun (this direction) by a fine march through the layer at
    /// every sample instead of the grids, whose columns (hundreds of metres to kilometres
    /// wide beyond the eye's surroundings) blur the small clouds far away.
    pub sun_march: Option<(Vec3, super::sun::FineMarch)>,
}

/// The `reference` integrator's march toward the sun through the layer.
pub const REFERENCE_SUN_MARCH: super::sun::FineMarch = super::sun::FineMarch {
    max_step_m: 25.0,
    max_step_tau: 0.25,
    tau_cutoff: 40.0,
};

/// Up to four parameter intervals along a ray.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Intervals {
    spans: [(f32, f32); 4],
    len: usize,
}

impl Intervals {
    fn push(&mut self, a: f32, b: f32) {
        if b > a && self.len < 4 {
            self.spans[self.len] = (a, b);
            self.len += 1;
        }
    }

    /// The intervals, in order along the ray.
    pub fn as_slice(&self) -> &[(f32, f32)] {
        &self.spans[..self.len]
    }
}

/// The parameters where the line `o + t·d` (unit `d`) is inside the sphere of radius `r`
/// around `c`, in f64 (a planet's sphere in f32 loses metres).
fn sphere_span(o: DVec3, d: DVec3, c: DVec3, r: f64) -> Option<(f64, f64)> {
    let oc = o - c;
    let b = oc.dot(d);
    let q = oc.length_squared() - r * r;
    let disc = b * b - q;
    if disc <= 0.0 {
        return None;
    }
    let s = disc.sqrt();
    // The nearer root without cancellation: (−b − s) or q / (−b + s).
    let (t0, t1) = if b > 0.0 {
        (-b - s, q / (-b - s))
    } else {
        (q / (-b + s), -b + s)
    };
    Some((t0.min(t1), t0.max(t1)))
}

/// The band inside the box's walls (a fraction of its width) over which the box's scattered
/// light turns into the far layer's profile: the photon grid ends at the walls (photons that
/// would scatter back in from beyond are missing), the profile is the box's mean, so the two
/// meet without a seam.
pub const WALL_BLEND: f32 = 0.15;

impl HorizonLayer {
    /// The layer's sun-depth grids toward `to_sun`, finest first with the squares they
    /// cover: nested around `centre` (the eye's ground point; [`FAR_SUN_NESTED_HALF_M`]),
    /// each from a medium of its own square (its majorants), and over the whole of `medium`
    /// (the layer's reach); the finest with the box's layers, and each with as many of
    /// `columns` as the sheared domain of a low sun leaves room for (beyond it the grid would
    /// fall back to coarse cells).
    #[allow(clippy::too_many_arguments)]
    pub fn build_sun_grids(
        clouds: &crate::scene::Clouds,
        time_s: f64,
        textures: &Arc<super::density::CloudTextures>,
        medium: &Arc<CloudMedium>,
        centre: glam::Vec2,
        to_sun: Vec3,
        columns: usize,
    ) -> Vec<(Arc<SunDepthGrid>, glam::Vec2, f32)> {
        use rayon::prelude::*;
        let reach = 0.5 * medium.bounds.size().x;
        let mut squares: Vec<(glam::Vec2, f32, bool)> = FAR_SUN_NESTED_HALF_M
            .iter()
            .filter(|&&half| half < reach)
            .map(|&half| (centre, half, false))
            .collect();
        squares.push((glam::Vec2::ZERO, reach, true));
        squares
            .into_par_iter()
            .enumerate()
            .map(|(n, (c, half, whole))| {
                let m = if whole {
                    medium.clone()
                } else {
                    Arc::new(CloudMedium::layer_to_horizon(
                        clouds,
                        time_s,
                        textures.clone(),
                        c,
                        half,
                    ))
                };
                let size = m.bounds.size();
                let layers = if n == 0 {
                    SunDepthGrid::layers_for_sun(size.y, to_sun)
                } else {
                    FAR_SUN_LAYERS
                };
                let shear = if to_sun.y > 1e-3 {
                    (to_sun.x.abs().max(to_sun.z.abs()) / to_sun.y) * size.y
                } else {
                    0.0
                };
                let room = (SunDepthGrid::SUN_ALIGNED_MAX_NODES - 2) as f32
                    / (1.0 + shear / size.x.max(1.0));
                let columns = columns.min(room.floor().max(1.0) as usize);
                let g = SunDepthGrid::build_sun_aligned(&m, to_sun, columns, layers);
                (Arc::new(g), c, half)
            })
            .collect()
    }

    /// The layer as the `path` integrator traces it: the field of `medium` (with its fine
    /// majorants) beside the box `near_box`, within `reach_m` of the origin on the planet of
    /// `planet_radius_m`; no sun grids nor march settings (the tracer reads neither).
    pub fn for_tracking(
        medium: Arc<CloudMedium>,
        near_box: Aabb,
        planet_radius_m: f64,
        reach_m: f32,
    ) -> HorizonLayer {
        HorizonLayer {
            medium,
            sun_grids: Vec::new(),
            near_box,
            step_fraction: FAR_STEP_FRACTION,
            refinement: 1.0,
            planet_radius_m,
            reach_m,
            scattered: None,
            sun_march: None,
        }
    }

    /// How far toward the far layer's scattered light a point of the box is, and the profile:
    /// 1 at the walls, 0 from [`WALL_BLEND`] of the box's width inward; `None` without a
    /// profile or inside that.
    #[inline]
    pub fn wall_blend(&self, p: Vec3) -> Option<(f32, &ScatteredProfile)> {
        let profile = self.scattered.as_ref()?;
        let (lo, hi, size) = (self.near_box.min, self.near_box.max, self.near_box.size());
        let ex = ((p.x - lo.x).min(hi.x - p.x)) / size.x.max(1e-3);
        let ez = ((p.z - lo.z).min(hi.z - p.z)) / size.z.max(1e-3);
        let w = 1.0 - smoothstep(0.0, WALL_BLEND, ex.min(ez));
        (w > 0.0).then_some((w, profile))
    }

    /// τ toward the sun at a layer point: by a fine march through the layer
    /// ([`HorizonLayer::sun_march`]), or from the finest grid that covers it.
    #[inline]
    fn sun_tau(&self, q: Vec3) -> f32 {
        if let Some((to_sun, fine)) = self.sun_march {
            return super::sun::march_fine(&self.medium, q, to_sun, fine).tau;
        }
        for (g, centre, half) in &self.sun_grids {
            let p = q - g.drift();
            // A cell's margin inside the rim: the sheared columns and the interpolation.
            let inner = half - 2.0 * g.cell_size().x;
            if (p.x - centre.x).abs() <= inner && (p.z - centre.y).abs() <= inner {
                return g.tau(q);
            }
        }
        self.sun_grids.last().map_or(0.0, |(g, _, _)| g.tau(q))
    }

    /// Layer coordinates of a world point.
    #[inline]
    pub fn to_layer(&self, p: Vec3) -> Vec3 {
        // `R − √(R² − r²) = r² / (R + √((R − r)(R + r)))` in f32: no cancellation, and a
        // relative error of a few 1e-7 (micrometres over the reach).
        let r_planet = self.planet_radius_m as f32;
        if r_planet <= 0.0 {
            return p;
        }
        let r2 = p.x * p.x + p.z * p.z;
        let r = r2.sqrt().min(r_planet);
        let drop = r2 / (r_planet + ((r_planet - r) * (r_planet + r)).sqrt());
        Vec3::new(p.x, p.y + drop, p.z)
    }

    /// Where the ray from `eye` along unit `dir` is in the layer within its reach, over
    /// `(0, t_max)`, leaving out the box: the spans in front of the box, then those behind.
    pub fn spans(&self, eye: Vec3, dir: Vec3, t_max: f32) -> (Intervals, Intervals) {
        // A ray that starts and ends (on the terrain) below the layer stays below it: its
        // height above the sphere is convex in t (the sphere falls away quadratically), so it
        // is highest at an end. Half the frame's pixels end on the terrain.
        let base = self.medium.bounds.min.y;
        if t_max.is_finite()
            && self.to_layer(eye).y < base
            && self.to_layer(eye + dir * t_max).y < base
        {
            return Default::default();
        }
        let (lo, hi) = (
            self.medium.bounds.min.y as f64,
            self.medium.bounds.max.y as f64,
        );
        let (o, d) = (eye.as_dvec3(), dir.as_dvec3());
        // In the shell (or the slab of a flat planet).
        let mut shell = [(0.0f64, 0.0f64); 2];
        let mut n_shell = 0;
        if self.planet_radius_m > 0.0 {
            let r = self.planet_radius_m;
            let c = DVec3::new(0.0, -r, 0.0);
            if let Some((a0, a1)) = sphere_span(o, d, c, r + hi) {
                match sphere_span(o, d, c, r + lo) {
                    Some((b0, b1)) if b1 > a0 && b0 < a1 => {
                        shell[0] = (a0, b0.max(a0));
                        shell[1] = (b1.min(a1), a1);
                        n_shell = 2;
                    }
                    _ => {
                        shell[0] = (a0, a1);
                        n_shell = 1;
                    }
                }
            }
        } else if d.y.abs() > 1e-12 {
            let (t_lo, t_hi) = ((lo - o.y) / d.y, (hi - o.y) / d.y);
            shell[0] = (t_lo.min(t_hi), t_lo.max(t_hi));
            n_shell = 1;
        } else if o.y >= lo && o.y <= hi {
            shell[0] = (0.0, f64::INFINITY);
            n_shell = 1;
        }
        // Within the reach (a vertical cylinder around the origin).
        let reach = f64::from(self.reach_m);
        let dxz = glam::DVec2::new(d.x, d.z);
        let oxz = glam::DVec2::new(o.x, o.z);
        let a = dxz.length_squared();
        let (c0, c1) = if a > 1e-18 {
            let b = oxz.dot(dxz) / a;
            let disc = b * b - (oxz.length_squared() - reach * reach) / a;
            if disc <= 0.0 {
                return Default::default();
            }
            (-b - disc.sqrt(), -b + disc.sqrt())
        } else if oxz.length() <= reach {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            return Default::default();
        };
        let box_span = self
            .near_box
            .intersect_lanes(eye.into(), dir.into(), f32::INFINITY)
            .map(|(b0, b1)| (f64::from(b0.max(0.0)), f64::from(b1)));
        let (mut front, mut behind) = (Intervals::default(), Intervals::default());
        for &(s0, s1) in &shell[..n_shell] {
            let t0 = s0.max(c0).max(0.0);
            let t1 = s1.min(c1).min(f64::from(t_max));
            if t1 <= t0 {
                continue;
            }
            match box_span {
                Some((b0, b1)) if b1 > b0 => {
                    front.push(t0 as f32, t1.min(b0) as f32);
                    behind.push(t0.max(b1) as f32, t1 as f32);
                }
                _ => behind.push(t0 as f32, t1 as f32),
            }
        }
        (front, behind)
    }

    /// Marches the view ray over the spans, in order: the radiance the layer adds there and
    /// its transmittance. `jitter` ∈ [0, 1) places the samples inside their steps.
    pub fn march(
        &self,
        ctx: &MarchContext<'_>,
        eye: Vec3,
        dir: Vec3,
        spans: &Intervals,
        jitter: f32,
    ) -> RayResult {
        let mut out = RayResult {
            transmittance: 1.0,
            ..Default::default()
        };
        let sun_on = ctx.sun_irradiance.max_element() > 0.0 && ctx.to_sun.y >= 0.0;
        let cos = dir.dot(ctx.to_sun);
        let phase_sun = henyey_greenstein(ctx.g, cos);
        // The octaves of the light scattered more than once (see the module doc).
        let octaves: [(f32, f32); 3] = std::array::from_fn(|i| {
            let k = 0.5f32.powi(i as i32 + 1);
            (k * henyey_greenstein(ctx.g * k, cos), k)
        });
        let ambient_on = ctx.ambient.max_element() > 0.0;
        let (base, inv_thick) = (
            self.medium.bounds.min.y,
            1.0 / self.medium.bounds.size().y.max(1e-3),
        );
        // Steps of `f · t` (at least the minimum) take `ln(t1 / t0) / f` steps over a span
        // beyond `t_floor`, where `f · t` reaches the minimum, and one per minimum step before
        // it. A ray that would need more than the budget (a long span skimming the layer)
        // stretches every step alike, so its near steps stay finer than its far ones.
        let refine = self.refinement.max(1e-3);
        let (f, min_step) = (self.step_fraction / refine, FAR_MIN_STEP_M / refine);
        let max_steps = (FAR_MAX_STEPS as f32 * refine).ceil() as u32;
        let t_floor = min_step / f;
        let needed: f32 = spans
            .as_slice()
            .iter()
            .map(|&(a, b)| {
                let near = (b.min(t_floor) - a).max(0.0) / min_step;
                let a = a.max(t_floor);
                near + if b > a { (b / a).ln() / f } else { 0.0 }
            })
            .sum();
        let stretch = (needed / max_steps as f32).max(1.0);
        let (f, min_step) = (f * stretch, min_step * stretch);
        let sun_lit = sun_on && !self.sun_grids.is_empty();
        let mut depth_sum = 0.0f32;
        let mut steps = 0u32;
        for &(t0, t1) in spans.as_slice() {
            let mut t = t0;
            let span_cap = (t1 - t0) / (FAR_MIN_STEPS_PER_SPAN * refine);
            // The budget's rounding may leave a few steps over.
            while t < t1 && steps < 2 * max_steps {
                // Steps grow with distance, at least a few per span.
                let dt = (f * t).min(span_cap).max(min_step).min(t1 - t);
                steps += 1;
                let ts = t + jitter * dt;
                t += dt;
                let q = self.to_layer(eye + dir * ts);
                // No majorant lookup first: over the layer's reach its cells are hundreds of
                // metres wide and mostly occupied, so the lookup cost more than the samples it
                // saved (design.md).
                let sigma = self.medium.sigma_t(q);
                out.density_samples += 1;
                if sigma <= 0.0 {
                    continue;
                }
                let mut j = Vec3::ZERO;
                let h = ((q.y - base) * inv_thick).clamp(0.0, 1.0);
                if sun_lit {
                    let tau = self.sun_tau(q);
                    let mut s = phase_sun * (-tau).exp();
                    if ctx.multiscatter {
                        s += match &self.scattered {
                            Some(p) => p.sun_at(tau),
                            None => octaves
                                .iter()
                                .map(|&(w, k)| w * (-k * tau).exp())
                                .sum::<f32>(),
                        };
                    }
                    j += ctx.sun_irradiance * s;
                }
                if ambient_on {
                    let sky = match self.scattered.as_ref().and_then(|p| p.sky_at(h)) {
                        Some(s) => s,
                        None => {
                            (0.25 + 0.75 * smoothstep(0.0, 1.0, h))
                                * (1.0 / (4.0 * std::f32::consts::PI))
                        }
                    };
                    j += ctx.ambient * sky;
                }
                let absorbed = -(-sigma * dt).exp_m1();
                let t_before = out.transmittance;
                out.radiance += j * ctx.albedo * (out.transmittance * absorbed);
                out.transmittance *= 1.0 - absorbed;
                depth_sum += ts * (t_before - out.transmittance);
                if out.transmittance < FAR_MIN_TRANSMITTANCE {
                    out.transmittance = 0.0;
                    break;
                }
            }
            if out.transmittance == 0.0 {
                break;
            }
        }
        let opacity = 1.0 - out.transmittance;
        out.depth = if opacity > 1e-4 {
            depth_sum / opacity
        } else {
            spans
                .as_slice()
                .first()
                .map_or(0.0, |&(a, b)| 0.5 * (a + b))
        };
        out
    }

    /// Optical depth toward the sun through the layer from a world point (the terrain's cloud
    /// shadow), leaving out the part of the sun ray inside the box.
    pub fn sun_tau_from(&self, p: Vec3, to_sun: Vec3) -> f32 {
        if self.sun_grids.is_empty() || to_sun.y <= 0.0 {
            return 0.0;
        }
        let q = self.to_layer(p);
        // τ where the sun ray enters the layer from below (or at the point, inside it).
        let base = self.medium.bounds.min.y;
        if q.y > self.medium.bounds.max.y {
            return 0.0;
        }
        let entry = q + to_sun * ((base - q.y) / to_sun.y).max(0.0);
        let all = self.sun_tau(entry);
        if all <= 0.0 {
            return 0.0;
        }
        let inside_box = match self
            .near_box
            .intersect_lanes(p.into(), to_sun.into(), f32::INFINITY)
        {
            Some((b0, b1)) if b1 > b0.max(0.0) => {
                let a = self.to_layer(p + to_sun * b0.max(0.0));
                let b = self.to_layer(p + to_sun * b1);
                (self.sun_tau(a) - self.sun_tau(b)).max(0.0)
            }
            _ => 0.0,
        };
        (all - inside_box).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;
    use crate::volume::density::CloudTextures;
    use crate::volume::sun::{FineMarch, march_fine};

    /// A layer of the default clouds (`clouds.horizon`) reaching `reach_m`, without sun grids.
    fn layer(planet_radius_m: f64, reach_m: f32, tex: Arc<CloudTextures>) -> HorizonLayer {
        let mut clouds = Scene::default().clouds;
        clouds.horizon = true;
        let medium = Arc::new(CloudMedium::layer_to_horizon(
            &clouds,
            0.0,
            tex,
            glam::Vec2::ZERO,
            reach_m,
        ));
        HorizonLayer::for_tracking(
            medium,
            Aabb::new(clouds.box_min(), clouds.box_max()),
            planet_radius_m,
            reach_m,
        )
    }

    /// The point at sea level on the Earth-sized planet `r` metres from the origin, at
    /// azimuth `a` (rad).
    fn sea_level_point(r: f32, a: f32) -> Vec3 {
        let p = Vec3::new(r * a.cos(), 0.0, r * a.sin());
        let drop = crate::terrain::ground::curvature_drop_m(p.x as f64, p.z as f64, 6_371_000.0);
        p - Vec3::Y * drop as f32
    }

    fn near(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn spans_on_a_flat_planet_are_the_slab_outside_the_box() {
        let tex = Arc::new(CloudTextures::bake(1));
        let l = layer(0.0, 150_000.0, tex);
        // Straight up beside the box: the layer's thickness, all behind the box.
        let (front, behind) = l.spans(Vec3::new(20_000.0, 500.0, 0.0), Vec3::Y, f32::INFINITY);
        assert!(front.as_slice().is_empty());
        assert_eq!(behind.as_slice(), &[(1000.0, 2200.0)]);
        // Straight up through the box: the box has it all.
        let (front, behind) = l.spans(Vec3::new(0.0, 500.0, 0.0), Vec3::Y, f32::INFINITY);
        assert!(front.as_slice().is_empty() && behind.as_slice().is_empty());
        // Level inside the layer, toward and through the box: in front of it up to its wall
        // at x = −6 km, behind it from its far wall to the reach.
        let eye = Vec3::new(-20_000.0, 2100.0, 0.0);
        let (front, behind) = l.spans(eye, Vec3::X, f32::INFINITY);
        let (f, b) = (front.as_slice(), behind.as_slice());
        assert!(f.len() == 1 && near(f[0].0, 0.0, 1e-3) && near(f[0].1, 14_000.0, 0.05));
        assert!(b.len() == 1 && near(b[0].0, 26_000.0, 0.05) && near(b[0].1, 170_000.0, 0.05));
        // The terrain bounds the ray.
        let (_, behind) = l.spans(eye, Vec3::X, 30_000.0);
        assert_eq!(behind.as_slice().last().map(|s| s.1), Some(30_000.0));
    }

    /// A ray ending at `t_max` has the spans of the unbounded ray cut at `t_max`, also where
    /// the march skips the computation because both ends lie below the layer.
    #[test]
    fn bounded_spans_are_the_unbounded_ones_cut() {
        let tex = Arc::new(CloudTextures::bake(1));
        for r in [0.0, 6_371_000.0] {
            let l = layer(r, 300_000.0, tex.clone());
            let mut k = 0x9e37_79b9_u32;
            let mut next = || {
                k = crate::math::hash_u32(k);
                k as f32 / u32::MAX as f32
            };
            let mut skipped = 0;
            for _ in 0..3000 {
                let eye = Vec3::new(
                    (next() - 0.5) * 40_000.0,
                    10.0 + next() * 3000.0,
                    (next() - 0.5) * 40_000.0,
                );
                let (phi, up) = (next() * std::f32::consts::TAU, (next() - 0.6) * 0.3);
                let dir = Vec3::new(phi.cos(), up, phi.sin()).normalize();
                let t_max = 1000.0 + next() * 300_000.0;
                let (f_inf, b_inf) = l.spans(eye, dir, f32::INFINITY);
                let (f, b) = l.spans(eye, dir, t_max);
                let cut = |spans: &Intervals| -> Vec<(f32, f32)> {
                    spans
                        .as_slice()
                        .iter()
                        .filter(|s| s.0 < t_max)
                        .map(|&(a, c)| (a, c.min(t_max)))
                        .filter(|s| s.1 > s.0)
                        .collect()
                };
                for (bounded, unbounded) in [(&f, cut(&f_inf)), (&b, cut(&b_inf))] {
                    let got = bounded.as_slice();
                    assert_eq!(got.len(), unbounded.len(), "R {r}, {eye} {dir} to {t_max}");
                    for (g, u) in got.iter().zip(&unbounded) {
                        assert!(near(g.0, u.0, 0.5) && near(g.1, u.1, 0.5), "{g:?} {u:?}");
                    }
                }
                skipped += u32::from(
                    l.to_layer(eye).y < 1500.0 && l.to_layer(eye + dir * t_max).y < 1500.0,
                );
            }
            assert!(skipped > 300, "{skipped} rays below the layer at both ends");
        }
    }

    #[test]
    fn spans_on_a_curved_planet_meet_the_layer_where_the_planet_falls_away() {
        let tex = Arc::new(CloudTextures::bake(1));
        let r = 6_371_000.0f64;
        let l = layer(r, 500_000.0, tex);
        // A level ray 10 m above the ground at the origin, below the box: it rises through
        // the curved layer where the sphere's drop reaches the layer's base and top.
        let eye = Vec3::new(0.0, 10.0, 0.0);
        let (front, behind) = l.spans(eye, Vec3::X, f32::INFINITY);
        assert!(front.as_slice().is_empty());
        let b = behind.as_slice();
        // |eye + t x − c| = R + h  ⇒  t = √((R + h)² − (R + 10)²).
        let at = |h: f64| ((r + h).powi(2) - (r + 10.0).powi(2)).sqrt() as f32;
        assert_eq!(b.len(), 1, "{b:?}");
        assert!(
            near(b[0].0, at(1500.0), 1.0),
            "{b:?} against {}",
            at(1500.0)
        );
        assert!(
            near(b[0].1, at(2700.0), 1.0),
            "{b:?} against {}",
            at(2700.0)
        );
        // Looking down from above the layer, a ray that grazes below the layer's base comes
        // out of it twice: before it dips under the base and after it rises again.
        let eye = Vec3::new(0.0, 1415.0, -300_000.0);
        let dir = Vec3::new(0.0, -0.00005, 1.0).normalize();
        let (_, behind) = l.spans(eye, dir, f32::INFINITY);
        let b = behind.as_slice();
        assert!(b.len() <= 2 && !b.is_empty(), "{b:?}");
        for &(t0, t1) in b {
            for k in 0..=8 {
                let t = t0 + (t1 - t0) * k as f32 / 8.0;
                let q = l.to_layer(eye + dir * t);
                assert!(
                    q.y >= 1500.0 - 1.0 && q.y <= 2700.0 + 1.0,
                    "layer height {} at t = {t}",
                    q.y
                );
            }
        }
    }

    #[test]
    fn layer_coordinates_follow_the_planet_to_centimetres() {
        let tex = Arc::new(CloudTextures::bake(1));
        let r = 6_371_000.0;
        let l = layer(r, 500_000.0, tex);
        for x in [0.0f32, 1000.0, 50_000.0, 150_000.0, 499_000.0] {
            let p = Vec3::new(x * 0.6, 1800.0, x * 0.8);
            let exact =
                crate::terrain::ground::curvature_drop_m(p.x as f64, p.z as f64, r) + 1800.0;
            let q = l.to_layer(p);
            assert!(
                (q.y as f64 - exact).abs() < 0.02 + exact * 1e-6,
                "at {x} m: {} against {exact}",
                q.y
            );
        }
    }

    #[test]
    fn the_far_layer_is_the_box_field_where_they_overlap() {
        let tex = Arc::new(CloudTextures::bake(1));
        let mut clouds = Scene::default().clouds;
        clouds.horizon = true;
        for time in [0.0, 321.5] {
            let box_medium = CloudMedium::new(&clouds, time, Some(tex.clone()));
            let far = CloudMedium::layer_to_horizon(
                &clouds,
                time,
                tex.clone(),
                glam::Vec2::ZERO,
                150_000.0,
            );
            let b = box_medium.bounds;
            let mut cloudy = 0;
            for k in 0..20_000u32 {
                let f = |s: u32| crate::math::pixel_jitter(k, s, 3);
                let p = b.min + b.size() * Vec3::new(f(1), f(2), f(3));
                let (a, c) = (box_medium.sigma_t(p), far.sigma_t(p));
                assert_eq!(a.to_bits(), c.to_bits(), "at {p}: {a} against {c}");
                cloudy += usize::from(a > 0.0);
            }
            assert!(cloudy > 200, "{cloudy} cloudy points");
        }
    }

    #[test]
    fn shadows_beyond_the_box_match_a_march_through_the_layer() {
        let tex = Arc::new(CloudTextures::bake(1));
        let mut clouds = Scene::default().clouds;
        clouds.horizon = true;
        let mut l = layer(6_371_000.0, 150_000.0, tex.clone());
        let to_sun = Scene::default().sun.dir_to_sun();
        l.sun_grids = HorizonLayer::build_sun_grids(
            &clouds,
            0.0,
            &tex,
            &l.medium,
            glam::Vec2::new(20_000.0, 0.0),
            to_sun,
            FAR_SUN_COLUMNS,
        );
        let fine = FineMarch {
            max_step_m: 5.0,
            max_step_tau: f32::INFINITY,
            tau_cutoff: f32::INFINITY,
        };
        let (mut sum_err, mut sum_ref, mut shadowed) = (0.0f64, 0.0f64, 0);
        let (mut signed, mut t_err, mut n) = (0.0f64, 0.0f64, 0);
        for k in 0..400u32 {
            let f = |s: u32| crate::math::pixel_jitter(k, s, 9);
            // Ground points 10–60 km out, where the sun rays miss the box.
            let (r, a) = (10_000.0 + 50_000.0 * f(1), std::f32::consts::TAU * f(2));
            let p = sea_level_point(r, a);
            if l.near_box
                .intersect_lanes(p.into(), to_sun.into(), f32::INFINITY)
                .is_some()
            {
                continue;
            }
            let got = l.sun_tau_from(p, to_sun);
            let exact = march_fine(&l.medium, l.to_layer(p), to_sun, fine).tau;
            sum_err += f64::from((got - exact).abs());
            sum_ref += f64::from(exact);
            signed += f64::from(got - exact);
            t_err += f64::from(((-got).exp() - (-exact).exp()).abs());
            n += 1;
            shadowed += usize::from(exact > 0.5);
        }
        // The grids are 83–333 m across sun rays here: shadow edges blur over a cell (the
        // mean |Δτ|), but no bias, and the transmittance the ground sees is within a few
        // hundredths.
        assert!(shadowed > 20, "{shadowed} shadowed points");
        assert!(sum_err < 0.2 * sum_ref, "mean |Δτ| {sum_err} of {sum_ref}");
        assert!(signed.abs() < 0.03 * sum_ref, "bias {signed} of {sum_ref}");
        assert!(t_err / (n as f64) < 0.05, "mean |ΔT| {}", t_err / n as f64);
    }

    /// The grids over 80 km and over the whole reach, whose columns are 333 m and 2 km apart
    /// and whose marches step by half that: the ground 30–140 km out under a sun 15° up
    /// sees the transmittance of a fine march through the layer within a few hundredths on
    /// average, without bias.
    #[test]
    fn far_shadows_of_the_coarse_grids_match_a_march() {
        let tex = Arc::new(CloudTextures::bake(1));
        let mut clouds = Scene::default().clouds;
        clouds.horizon = true;
        let mut l = layer(6_371_000.0, 150_000.0, tex.clone());
        let elevation = 15.0f32.to_radians();
        let to_sun = Vec3::new(
            0.3 * elevation.cos(),
            elevation.sin(),
            0.95 * elevation.cos(),
        );
        let to_sun = to_sun.normalize();
        l.sun_grids = HorizonLayer::build_sun_grids(
            &clouds,
            0.0,
            &tex,
            &l.medium,
            glam::Vec2::ZERO,
            to_sun,
            FAR_SUN_COLUMNS,
        );
        let fine = FineMarch {
            max_step_m: 10.0,
            max_step_tau: f32::INFINITY,
            tau_cutoff: f32::INFINITY,
        };
        let (mut sum_ref, mut signed, mut t_err, mut n, mut shadowed) =
            (0.0f64, 0.0f64, 0.0f64, 0, 0);
        for k in 0..300u32 {
            let f = |s: u32| crate::math::pixel_jitter(k, s, 11);
            let (r, a) = (30_000.0 + 110_000.0 * f(1), std::f32::consts::TAU * f(2));
            let p = sea_level_point(r, a);
            let got = l.sun_tau_from(p, to_sun);
            let exact = march_fine(&l.medium, l.to_layer(p), to_sun, fine).tau;
            sum_ref += f64::from(exact);
            signed += f64::from(got - exact);
            t_err += f64::from(((-got).exp() - (-exact).exp()).abs());
            n += 1;
            shadowed += usize::from(exact > 0.5);
        }
        assert!(shadowed > 20, "{shadowed} shadowed points");
        assert!(signed.abs() < 0.05 * sum_ref, "bias {signed} of {sum_ref}");
        assert!(t_err / (n as f64) < 0.08, "mean |ΔT| {}", t_err / n as f64);
    }

    #[test]
    fn reach_covers_the_horizon_of_the_eye_and_the_layer() {
        let r = 6_371_000.0;
        // 800 m up: 101 km to the eye's horizon, 185 km to the layer top's.
        let reach = reach_for(Vec3::new(0.0, 800.0, 0.0), 2700.0, r);
        assert!((286_000.0..=300_000.0).contains(&reach), "{reach}");
        assert_eq!(reach % REACH_STEP_M, 0.0);
        assert_eq!(
            reach_for(Vec3::new(0.0, 1.0e6, 0.0), 2700.0, r),
            MAX_REACH_M
        );
        assert_eq!(reach_for(Vec3::ZERO, 2700.0, 0.0), MIN_REACH_M);
    }
}
