//! Multiply scattered sunlight: a view-independent grid of the light in the clouds that has
//! scattered at least once, traced from the sun.
//!
//! The radiance a view ray gathers at a point is `σs · ∫ p_HG(ω·ωo) L(ω) dω` over the light
//! arriving there. Its first order — sunlight scattered once — is the sun term of every
//! integrator, exact along each ray. Every higher order comes from `L_s`, the light that has
//! already scattered at least once. `L_s` changes slowly in space (over a diffusion length,
//! about `6 / σt` in a cloud of albedo 0.98) and not at all with the eye, so it is computed
//! once per medium and sun on a coarse grid and read by every view ray.
//!
//! **Estimator.** Photons leave the sun, each carrying `A⊥ / N` of the sunlight that crosses
//! the occupied part of the box (`A⊥` its cross-section seen from the sun, `N` photons), and are
//! walked through the same medium as the path tracer: free flights by delta tracking, scattering
//! with the Henyey–Greenstein phase function, the weight times the albedo at each collision,
//! Russian roulette after [`ROULETTE_AFTER_VERTICES`](crate::volume::scattered::ROULETTE_AFTER_VERTICES). After its first collision every flight
//! segment of a photon is scattered light, and its length in each grid cell is its share of that
//! cell's fluence (the track-length estimator): per unit sun irradiance,
//!
//! `φ_cell = Σ w·ℓ / V_cell`,   `F_cell = Σ w·ℓ·ω / V_cell`,
//!
//! the fluence of `L_s` and its net flux — unbiased for the cell's mean, whatever the density.
//!
//! **In-scattering.** Light that has scattered once is still peaked around the sun's direction
//! (by the phase function); light that has scattered more often is nearly isotropic. So the
//! tally keeps the two apart, order 1 and orders ≥ 2, each as its fluence and net flux. Between
//! cell centres the moments are interpolated trilinearly. Each part is then taken to be a
//! Henyey–Greenstein lobe, `L_k(ω) = φ_k · p_HG(g_k, ω·d_k)` with `d_k = F_k / |F_k|` and
//! `g_k = |F_k| / φ_k` — which has exactly the tallied fluence and flux (an HG lobe's mean cosine
//! is its g). Henyey–Greenstein lobes compose in closed form: their Legendre coefficients are
//! `g^l`, and a rotation-invariant convolution on the sphere multiplies them (Funk–Hecke), so
//!
//! `∫ p_HG(g, ω·ωo) p_HG(g_k, ω·d_k) dω = p_HG(g·g_k, ωo·d_k)`
//!
//! exactly. The radiance the view ray gathers per unit σs is `Σ_k φ_k · p_HG(g·g_k, ωo·d_k)`:
//! the glow of light scattered forward through a backlit cloud keeps its peak, which a
//! first-order (P1) expansion, bounded by `(1 + 3g)·φ/4π`, cannot.
//!
//! **Determinism.** Photon `i` draws from its own random stream, and the photons are split into
//! [`STREAMS`](crate::volume::scattered::STREAMS) fixed sets whose tallies are added in a fixed order: the grid does not depend on
//! the thread count.

use glam::{Vec3, Vec4};
use rayon::prelude::*;

use super::density::CloudMedium;
use super::phase::{henyey_greenstein, sample_henyey_greenstein};
use super::sun::SunDepthGrid;
use super::tracking::{FreeFlight, box_exit, sample_free_flight, sample_free_flight_visiting};
use crate::math::{Aabb, Ray};
use crate::sampling::SampleStream;

/// Vertices of a photon before Russian roulette may end it.
pub const ROULETTE_AFTER_VERTICES: u32 = 8;
/// The most scattering events of one photon. It bounds the cost of clouds that hardly absorb
/// (albedo near 1, where a photon's walk grows as the square of the optical depth): there the
/// orders beyond it are left out. Clouds of albedo 0.98 lose almost nothing (their weight is
/// 0.6 % after 256 events).
pub const MAX_VERTICES: u32 = 256;
/// Fixed sets of photons, each tallied on its own and added in order (see the module doc).
pub const STREAMS: usize = 8;
/// The most cells of a grid: each of the [`STREAMS`] tallies holds 48 bytes per cell while the
/// photons are traced.
pub const MAX_CELLS: usize = 1 << 19;

/// Parts of the scattered light kept apart, by the scatterings behind it.
pub const PARTS: usize = 3;
/// The part that holds skylight (every order, from its entry on).
const SKY_PART: usize = 2;

/// The part of the sunlight after `vertices` scatterings (1 or more).
#[inline]
fn part_of(vertices: u32) -> usize {
    usize::from(vertices > 1)
}

/// The share of the medium's full density added to a cell's mean σt before the σt-weighted
/// fluence is divided by it.
pub const SIGMA_FLOOR: f32 = 1e-3;

/// A photon's column with less optical depth than this is not walked (it would collide with
/// probability below 1e-4).
const EMPTY_COLUMN_TAU: f32 = 1e-4;

/// The stream scramble of photon random numbers (distinct from the path tracer's pixels).
const PHOTON_SCRAMBLE: u32 = 0x5ca7_7e1d;

/// How finely the scattered light is resolved and how many photons estimate it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScatteredLightResolution {
    /// Cells per axis over the cloud box.
    pub cells: [usize; 3],
    /// Photons traced from the sun.
    pub photons: u32,
    /// Photons traced from the sky (0: no skylight in the grid).
    pub sky_photons: u32,
}

impl ScatteredLightResolution {
    /// Cells about `cell_m` wide (at least `min_cells` per axis, at most 256) over a box of
    /// `size` metres, coarsened alike on every axis to at most [`MAX_CELLS`], and `photons`
    /// photons from the sun and `sky_photons` from the sky.
    pub fn for_box(
        size: Vec3,
        cell_m: Vec3,
        min_cells: usize,
        photons: u32,
        sky_photons: u32,
    ) -> Self {
        let n = |s: f32, c: f32| ((s / c).ceil() as usize).clamp(min_cells.max(1), 256);
        let mut cells = [
            n(size.x, cell_m.x),
            n(size.y, cell_m.y),
            n(size.z, cell_m.z),
        ];
        let total = cells.iter().product::<usize>();
        if total > MAX_CELLS {
            let f = (MAX_CELLS as f64 / total as f64).cbrt();
            cells = cells.map(|c| ((c as f64 * f).floor() as usize).max(1));
        }
        ScatteredLightResolution {
            cells,
            photons,
            sky_photons,
        }
    }
}

/// The light scattered at least once, per unit sun irradiance, on a regular grid over the
/// cloud box (see the module doc).
#[derive(Clone, Debug)]
pub struct ScatteredLight {
    /// Lower corner of the grid (world, m).
    origin: Vec3,
    /// Cell size (m).
    cell: Vec3,
    inv_cell: Vec3,
    dims: [usize; 3],
    /// Per cell, per part (order 1, orders ≥ 2): the σt-weighted fluence and flux `(⟨σt·φ⟩,
    /// ⟨σt·F⟩)` per unit sun irradiance.
    moments: Vec<[Vec4; PARTS]>,
    /// Per cell: its mean σt (1/m).
    sigma_mean: Vec<f32>,
    /// Added to the interpolated mean σt before dividing by it: [`SIGMA_FLOOR`] of the
    /// medium's full density.
    sigma_floor: f32,
    /// How far the wind has carried the medium since the grid was traced (see
    /// [`Self::drifted`]).
    drift: Vec3,
    /// Photons traced (sun and sky).
    pub photons: u64,
    /// Photons traced from the sky.
    sky_photons: u32,
    /// Scattering events of all photons.
    pub vertices: u64,
    /// Density evaluations of their tracking.
    pub density_samples: u64,
}

/// One stream's running sums per cell and part: `Σ w·ℓ` and `Σ w·ℓ·ω`.
struct Tally {
    sums: Vec<[Vec4; PARTS]>,
    vertices: u64,
    density_samples: u64,
}

/// Where photons start: uniformly over the sun-facing faces of a box, by projected area.
struct Emitter {
    /// Faces facing the light: (corner, edge u, edge v, cumulative share of the projected
    /// area); the first `count` are set.
    faces: [(Vec3, Vec3, Vec3, f32); 3],
    count: usize,
    /// The box's cross-section seen from the sun (m²).
    projected_area: f32,
}

impl Emitter {
    fn new(b: Aabb, to_sun: Vec3) -> Emitter {
        let s = b.size();
        let mut faces = [(Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, 0.0f32); 3];
        let mut count = 0;
        let mut total = 0.0f32;
        for axis in 0..3 {
            let d = to_sun[axis];
            if d.abs() <= 1e-6 {
                continue;
            }
            let (u_axis, v_axis) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut corner = b.min;
            if d > 0.0 {
                corner[axis] = b.max[axis];
            }
            let mut eu = Vec3::ZERO;
            eu[u_axis] = s[u_axis];
            let mut ev = Vec3::ZERO;
            ev[v_axis] = s[v_axis];
            total += s[u_axis] * s[v_axis] * d.abs();
            faces[count] = (corner, eu, ev, total);
            count += 1;
        }
        for f in &mut faces[..count] {
            f.3 /= total.max(f32::MIN_POSITIVE);
        }
        Emitter {
            faces,
            count,
            projected_area: total,
        }
    }

    /// A start point for the uniform numbers `u` (stratified by the caller), carried by
    /// `drift` (m) along the face and wrapped around it: the same photon starts at the same
    /// place relative to clouds that the wind has moved.
    fn sample(&self, u: [f32; 3], drift: Vec3) -> Vec3 {
        let faces = &self.faces[..self.count];
        let f = faces.iter().find(|f| u[0] < f.3).or(faces.last()).copied();
        match f {
            Some((corner, eu, ev, _)) => {
                let along = |e: Vec3, u: f32| {
                    let len2 = e.length_squared();
                    if len2 > 0.0 {
                        (u + drift.dot(e) / len2).rem_euclid(1.0)
                    } else {
                        u
                    }
                };
                corner + eu * along(eu, u[1]) + ev * along(ev, u[2])
            }
            None => Vec3::ZERO,
        }
    }
}

/// The additive recurrence of the plastic number (Roberts' R3 sequence): well-spread start
/// points for photon `i`, shifted per stream.
fn r3(i: u32, shift: [f32; 3]) -> [f32; 3] {
    const A: [f64; 3] = [
        0.819_172_513_396_164_4,
        0.671_043_606_703_789_2,
        0.549_700_477_901_970_6,
    ];
    let i = f64::from(i);
    [0, 1, 2].map(|k| ((f64::from(shift[k]) + A[k] * i).fract()) as f32)
}

impl ScatteredLight {
    /// Traces `resolution.photons` photons from the sun (`to_sun`, unit, above the horizon)
    /// through `medium` with the clouds' `albedo` and Henyey–Greenstein `g`. With the frame's
    /// sun-depth grid, photons whose column holds no cloud are not walked. `wind_drift` is how
    /// far the wind has carried procedural clouds (`None` for a still grid): photon `i` then
    /// starts at the same place relative to the clouds at any time, so grids of neighbouring
    /// moments share their noise and the clouds do not shimmer as they drift.
    pub fn trace(
        medium: &CloudMedium,
        to_sun: Vec3,
        albedo: f32,
        g: f32,
        sun: Option<&SunDepthGrid>,
        wind_drift: Option<Vec3>,
        resolution: ScatteredLightResolution,
    ) -> ScatteredLight {
        let b = medium.bounds;
        let dims = resolution.cells.map(|n| n.max(1));
        let cell = b.size() / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32);
        // For drifting clouds the cells move with them (one more cell per horizontal axis
        // covers the box), so a photon deposits into the same cell of the clouds at any time.
        let (origin, dims) = match wind_drift {
            Some(d) => (
                b.min
                    + Vec3::new(
                        d.x.rem_euclid(cell.x) - cell.x,
                        0.0,
                        d.z.rem_euclid(cell.z) - cell.z,
                    ),
                [dims[0] + 1, dims[1], dims[2] + 1],
            ),
            None => (b.min, dims),
        };
        let n_cells = dims[0] * dims[1] * dims[2];
        let mut light = ScatteredLight {
            origin,
            cell,
            inv_cell: cell.recip(),
            dims,
            moments: vec![[Vec4::ZERO; PARTS]; n_cells],
            sigma_mean: vec![0.0; n_cells],
            sigma_floor: SIGMA_FLOOR * medium.density,
            drift: Vec3::ZERO,
            photons: 0,
            sky_photons: 0,
            vertices: 0,
            density_samples: 0,
        };
        let Some(occupied) = medium.majorants().occupied_bounds() else {
            return light;
        };
        // Clouds that drift start their photons over the whole box (the occupied part changes
        // as they move); a still grid over the part it occupies.
        let drift = wind_drift.unwrap_or(Vec3::ZERO);
        let emit_box = match wind_drift {
            Some(_) => b,
            None => Aabb::new(occupied.min.max(b.min), occupied.max.min(b.max)),
        };
        // No sunlight from a sun below the horizon; the sky's light stays.
        let n = if to_sun.y >= 0.0 {
            resolution.photons
        } else {
            0
        };
        if (n == 0 && resolution.sky_photons == 0)
            || albedo <= 0.0
            || emit_box.size().min_element().is_nan()
            || emit_box.size().min_element() <= 0.0
        {
            return light;
        }
        let emitter = Emitter::new(emit_box, to_sun);
        let n_sky = resolution.sky_photons;
        // The largest cross-section of the box from the upper hemisphere bounds every sky
        // photon's weight by 1.
        let e = emit_box.size();
        let sky_area_max = e.x * e.z + e.y * (e.x + e.z);
        let tallies: Vec<Tally> = (0..STREAMS)
            .into_par_iter()
            .map(|s| {
                let mut tally = Tally {
                    sums: vec![[Vec4::ZERO; PARTS]; n_cells],
                    vertices: 0,
                    density_samples: 0,
                };
                let mut shift_rng = SampleStream::new(s as u32, 0, 0, PHOTON_SCRAMBLE);
                let shift = [
                    shift_rng.uniform(),
                    shift_rng.uniform(),
                    shift_rng.uniform(),
                ];
                let mut k = 0u32;
                let mut i = s as u32;
                while i < n {
                    let mut rng = SampleStream::new(i, 1, 0, PHOTON_SCRAMBLE);
                    let start = emitter.sample(r3(k, shift), drift);
                    let ray = Ray {
                        origin: start,
                        dir: -to_sun,
                    };
                    // A photon whose whole path through the box meets (almost) no cloud would
                    // cross it without a collision: its walk adds nothing, so it is not walked.
                    let far = ray.at(box_exit(medium, &ray));
                    if sun.is_none_or(|sun| sun.tau(far) > EMPTY_COLUMN_TAU) {
                        let (w, sky) = (1.0, false);
                        light.walk(
                            medium, start, -to_sun, albedo, g, w, sky, &mut rng, &mut tally,
                        );
                    }
                    k += 1;
                    i += STREAMS as u32;
                }
                // Sky photons: a direction from the upper hemisphere, uniform in solid angle,
                // entering the box's cross-section seen from there; weight A⊥(ω) / A⊥ max.
                let (mut k, mut i) = (0u32, s as u32);
                while i < n_sky {
                    let mut rng = SampleStream::new(i, 2, 0, PHOTON_SCRAMBLE);
                    let [u0, u1] = rng.uniform2();
                    let mu = 1.0 - u0;
                    let r = (1.0 - mu * mu).max(0.0).sqrt();
                    let (sin, cos) = (std::f32::consts::TAU * u1).sin_cos();
                    let from = Vec3::new(r * cos, mu, r * sin);
                    let sky_emitter = Emitter::new(emit_box, from);
                    let start = sky_emitter.sample(r3(k, shift), drift);
                    let w = sky_emitter.projected_area / sky_area_max;
                    light.walk(
                        medium, start, -from, albedo, g, w, true, &mut rng, &mut tally,
                    );
                    k += 1;
                    i += STREAMS as u32;
                }
                tally
            })
            .collect();
        // Per unit sun irradiance: each photon carries A⊥/N; fluence is per cell volume. Per
        // unit sky radiance: a sky photon carries A⊥(ω)·2π/N_sky (uniform in solid angle).
        let volume = cell.x * cell.y * cell.z;
        let sun_scale = emitter.projected_area / n.max(1) as f32 / volume;
        let sky_scale = sky_area_max * std::f32::consts::TAU / n_sky.max(1) as f32 / volume;
        let scale: [f32; PARTS] =
            std::array::from_fn(|k| if k == SKY_PART { sky_scale } else { sun_scale });
        for t in &tallies {
            light.vertices += t.vertices;
            light.density_samples += t.density_samples;
        }
        light.moments.par_iter_mut().enumerate().for_each(|(c, m)| {
            let mut sum = [Vec4::ZERO; PARTS];
            for t in &tallies {
                for (s, v) in sum.iter_mut().zip(&t.sums[c]) {
                    *s += *v;
                }
            }
            *m = std::array::from_fn(|k| sum[k] * scale[k]);
        });
        light.sigma_mean = light.mean_extinction(medium);
        light.photons = u64::from(n) + u64::from(n_sky);
        light.sky_photons = n_sky;
        light
    }

    /// Each cell's mean σt, from the 2 × 2 × 2 points of a regular lattice inside it (taken
    /// four at a time).
    fn mean_extinction(&self, medium: &CloudMedium) -> Vec<f32> {
        let [nx, ny, nz] = self.dims;
        let mut out = vec![0.0f32; nx * ny * nz];
        let (q1, q3) = (0.25f32, 0.75f32);
        out.par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(k, plane)| {
                for j in 0..ny {
                    for i in 0..nx {
                        let lo = self.origin + self.cell * Vec3::new(i as f32, j as f32, k as f32);
                        let (x0, x1) = (lo.x + q1 * self.cell.x, lo.x + q3 * self.cell.x);
                        let (y0, y1) = (lo.y + q1 * self.cell.y, lo.y + q3 * self.cell.y);
                        let (z0, z1) = (lo.z + q1 * self.cell.z, lo.z + q3 * self.cell.z);
                        let x = Vec4::new(x0, x1, x0, x1);
                        let y = Vec4::new(y0, y0, y1, y1);
                        let a = medium.sigma_t_lanes(x, y, Vec4::splat(z0));
                        let b = medium.sigma_t_lanes(x, y, Vec4::splat(z1));
                        plane[j * nx + i] = (a.iter().sum::<f32>() + b.iter().sum::<f32>()) * 0.125;
                    }
                }
            });
        out
    }

    /// One photon from `start` along `dir` (see the module doc).
    #[allow(clippy::too_many_arguments)]
    fn walk(
        &self,
        medium: &CloudMedium,
        start: Vec3,
        dir: Vec3,
        albedo: f32,
        g: f32,
        weight: f32,
        sky: bool,
        rng: &mut SampleStream,
        tally: &mut Tally,
    ) {
        let mut ray = Ray { origin: start, dir };
        let mut weight = weight;
        let mut vertices = 0u32;
        let Tally {
            sums,
            density_samples,
            ..
        } = tally;
        loop {
            let t_exit = box_exit(medium, &ray);
            let flight = if vertices > 0 || sky {
                let part = if sky { SKY_PART } else { part_of(vertices) };
                let w = Vec4::new(1.0, ray.dir.x, ray.dir.y, ray.dir.z) * weight;
                sample_free_flight_visiting(
                    medium,
                    &ray,
                    0.0,
                    t_exit,
                    rng,
                    density_samples,
                    |t, real| sums[self.cell_of(ray.at(t))][part] += w * real,
                )
            } else {
                sample_free_flight(medium, &ray, 0.0, t_exit, rng, density_samples)
            };
            let FreeFlight::Collision(t) = flight else {
                break;
            };
            vertices += 1;
            weight *= albedo;
            if vertices >= MAX_VERTICES || weight <= 0.0 {
                break;
            }
            if vertices >= ROULETTE_AFTER_VERTICES {
                let survive = weight.min(1.0);
                if rng.uniform() >= survive {
                    break;
                }
                weight /= survive;
            }
            let origin = ray.at(t);
            ray = Ray {
                origin,
                dir: sample_henyey_greenstein(g, ray.dir, rng.uniform2()),
            };
        }
        tally.vertices += u64::from(vertices);
    }

    /// The index of the cell that contains `p` (clamped to the grid).
    #[inline]
    fn cell_of(&self, p: Vec3) -> usize {
        let q = ((p - self.origin) * self.inv_cell).max(Vec3::ZERO);
        let i = (q.x as usize).min(self.dims[0] - 1);
        let j = (q.y as usize).min(self.dims[1] - 1);
        let k = (q.z as usize).min(self.dims[2] - 1);
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    /// This grid serving a later moment of a medium the wind has carried by `drift` (world
    /// metres) since it was traced: `L_s(p, t) ≈ L_s(p − drift, t_traced)`.
    pub fn drifted(&self, drift: Vec3) -> ScatteredLight {
        ScatteredLight {
            drift,
            ..self.clone()
        }
    }

    /// Cells per axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Cell size (m).
    pub fn cell_size(&self) -> Vec3 {
        self.cell
    }

    /// The fluence and flux `(φ, F)` of each part at `p` (clamped to the grid): the
    /// σt-weighted moments and the mean σt interpolated trilinearly, then divided — so a cell of
    /// clear air beside a cloud (no σt, no collisions) does not dilute the cloud's light.
    #[inline]
    pub fn moments_at(&self, p: Vec3) -> [Vec4; PARTS] {
        let q = (p - self.drift - self.origin) * self.inv_cell - Vec3::splat(0.5);
        let last = Vec3::new(
            (self.dims[0] - 1) as f32,
            (self.dims[1] - 1) as f32,
            (self.dims[2] - 1) as f32,
        );
        let q = q.clamp(Vec3::ZERO, last);
        let f = q.floor();
        let w = q - f;
        let (i0, j0, k0) = (f.x as usize, f.y as usize, f.z as usize);
        let i1 = (i0 + 1).min(self.dims[0] - 1);
        let j1 = (j0 + 1).min(self.dims[1] - 1);
        let k1 = (k0 + 1).min(self.dims[2] - 1);
        let mut m = [Vec4::ZERO; PARTS];
        let mut sigma = 0.0f32;
        for (k, wz) in [(k0, 1.0 - w.z), (k1, w.z)] {
            for (j, wy) in [(j0, 1.0 - w.y), (j1, w.y)] {
                for (i, wx) in [(i0, 1.0 - w.x), (i1, w.x)] {
                    let c = (k * self.dims[1] + j) * self.dims[0] + i;
                    let wt = wx * wy * wz;
                    for (m, v) in m.iter_mut().zip(&self.moments[c]) {
                        *m += *v * wt;
                    }
                    sigma += self.sigma_mean[c] * wt;
                }
            }
        }
        // The floor keeps the few photons that crossed a wisp the cell's eight σt samples
        // missed from dividing by almost nothing (a bright speck where a view ray meets it).
        if sigma > 0.0 {
            let inv = 1.0 / (sigma + self.sigma_floor);
            m.map(|v| v * inv)
        } else {
            [Vec4::ZERO; PARTS]
        }
    }

    /// Radiance scattered toward the eye at `p` by light that has scattered before, per unit
    /// σs (1/sr), for the clouds' asymmetry `g` and the light's outgoing direction `toward_eye`
    /// (`−view dir`): `Σ_k φ_k · p_HG(g·g_k, ωo·d_k)` over the sunlight's parts per unit sun
    /// irradiance, and over the skylight's per unit sky radiance.
    #[inline]
    pub fn in_scattered(&self, p: Vec3, g: f32, toward_eye: Vec3) -> InScattered {
        let mut out = InScattered::default();
        for (k, m) in self.moments_at(p).into_iter().enumerate() {
            let phi = m.x;
            if phi > 0.0 {
                let flux = Vec3::new(m.y, m.z, m.w);
                let len = flux.length();
                // The lobe's mean cosine, below 1 for any real tally; 0 leaves it isotropic.
                let g_k = (len / phi).min(0.999);
                let cos = if len > 0.0 {
                    flux.dot(toward_eye) / len
                } else {
                    0.0
                };
                let l = phi * henyey_greenstein(g * g_k, cos);
                if k == SKY_PART {
                    out.sky += l;
                } else {
                    out.sun += l;
                }
            }
        }
        out
    }

    /// Whether skylight was traced.
    pub fn has_sky(&self) -> bool {
        self.sky_photons > 0
    }
}

/// What [`ScatteredLight::in_scattered`] returns.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InScattered {
    /// Sunlight scattered before (every order ≥ 2 of the view ray), per unit sun irradiance.
    pub sun: f32,
    /// Skylight (every order), per unit sky radiance.
    pub sky: f32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{CloudShape, Scene};
    use std::f64::consts::PI;

    /// A uniform box 2 km wide and 1 km high at `sigma` (1/m).
    fn uniform_box(sigma: f64) -> CloudMedium {
        let mut s = Scene::default();
        s.clouds.shape = CloudShape::Uniform;
        s.clouds.density = sigma;
        s.clouds.extent = 2000.0;
        s.clouds.altitude = 1000.0;
        s.clouds.thickness = 1000.0;
        CloudMedium::new(&s.clouds, 0.0, None)
    }

    fn resolution(photons: u32) -> ScatteredLightResolution {
        ScatteredLightResolution {
            cells: [8, 4, 8],
            photons,
            sky_photons: photons / 4,
        }
    }

    /// The fluence of once-scattered sunlight at `x` in a uniform box under an overhead sun,
    /// for isotropic scattering, by quadrature: `φ₁(x) = ∫ dω ∫ σs · E · e^{−σ·d_sun(x')} ·
    /// e^{−σ r} / 4π dr` over the box (x' = x + r·ω, d_sun its depth below the box top).
    fn once_scattered_fluence(b: Aabb, sigma: f64, albedo: f64, x: Vec3) -> f64 {
        let (n_theta, n_phi, n_r) = (96, 96, 400);
        let mut phi = 0.0;
        for it in 0..n_theta {
            let mu = -1.0 + 2.0 * (it as f64 + 0.5) / n_theta as f64;
            let s = (1.0 - mu * mu).sqrt();
            for ip in 0..n_phi {
                let a = 2.0 * PI * (ip as f64 + 0.5) / n_phi as f64;
                let dir = Vec3::new((s * a.cos()) as f32, mu as f32, (s * a.sin()) as f32);
                let ray = Ray { origin: x, dir };
                let Some((_, t1)) = b.intersect(&ray, f32::INFINITY) else {
                    continue;
                };
                let dr = f64::from(t1) / n_r as f64;
                let mut radiance = 0.0;
                for ir in 0..n_r {
                    let r = (ir as f64 + 0.5) * dr;
                    let y = f64::from(x.y) + r * mu;
                    let depth = f64::from(b.max.y) - y;
                    radiance += sigma * albedo * (-sigma * (depth + r)).exp() / (4.0 * PI) * dr;
                }
                phi += radiance * (4.0 * PI / (n_theta * n_phi) as f64);
            }
        }
        phi
    }

    /// The photons' fluence of light scattered once, against quadrature of its closed form,
    /// at three heights in the box (the cell means at the centre column), and its flux: along
    /// the axis of a box lit from straight above, down at the bottom and up at the top.
    #[test]
    fn once_scattered_fluence_matches_quadrature() {
        let (sigma, albedo) = (0.002, 0.8);
        let medium = uniform_box(sigma);
        let light = ScatteredLight::trace(
            &medium,
            Vec3::Y,
            albedo as f32,
            0.0,
            None,
            None,
            resolution(1_600_000),
        );
        for j in [0, 1, 3] {
            // The centre of cell (3, j, 3) and its neighbour (4, j, 4) straddle the box axis:
            // their mean is the fluence over the central 500 m × 500 m column of that layer,
            // which the quadrature averages over the same points.
            let y = medium.bounds.min.y + (j as f32 + 0.5) * 250.0;
            let ours = 0.25
                * [
                    (-125.0, -125.0),
                    (125.0, -125.0),
                    (-125.0, 125.0),
                    (125.0, 125.0),
                ]
                .iter()
                .map(|&(dx, dz)| light.moments_at(Vec3::new(dx, y, dz))[0].x)
                .sum::<f32>();
            // The cell means, by two-point Gauss–Legendre quadrature in each axis of the cells.
            let gauss = 125.0 / 3f32.sqrt();
            let mut expect = 0.0;
            for (cx, cz) in [
                (-125.0, -125.0),
                (125.0, -125.0),
                (-125.0, 125.0),
                (125.0, 125.0),
            ] {
                for k in 0..8 {
                    let o = |bit: usize| if k & bit == 0 { -gauss } else { gauss };
                    let p = Vec3::new(cx + o(1), y + o(2), cz + o(4));
                    expect += once_scattered_fluence(medium.bounds, sigma, albedo, p) / 32.0;
                }
            }
            let rel = (f64::from(ours) - expect) / expect;
            assert!(
                rel.abs() < 0.02,
                "layer {j}: photons {ours}, quadrature {expect} ({rel:+.3})"
            );
            let m = light.moments_at(Vec3::new(0.0, y, 0.0))[0];
            assert!(
                m.y.abs() < 0.05 * m.x && m.w.abs() < 0.05 * m.x,
                "layer {j}: {m}"
            );
            // Light scattered in the layers above flows down through the bottom layer; the top
            // layer has nothing above it, so there the light from below wins.
            if j == 0 {
                assert!(m.z < -0.05 * m.x, "bottom layer: the flux points down: {m}");
            } else if j == 3 {
                assert!(m.z > 0.05 * m.x, "top layer: the flux points up: {m}");
            }
        }
    }

    /// The grid is the same on one thread and on two, bit for bit.
    #[test]
    fn the_grid_does_not_depend_on_the_thread_count() {
        let medium = uniform_box(0.004);
        let to_sun = Vec3::new(0.5, 0.7, 0.3).normalize();
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map(|pool| {
                    pool.install(|| {
                        ScatteredLight::trace(
                            &medium,
                            to_sun,
                            0.9,
                            0.6,
                            None,
                            None,
                            resolution(20_000),
                        )
                    })
                })
                .map(|l| (l.moments, l.vertices))
        };
        let (one, two) = (on(1), on(2));
        assert!(one.is_ok() && two.is_ok());
        let (one, two) = (one.unwrap_or_default(), two.unwrap_or_default());
        assert!(one.1 > 20_000, "{} scattering events", one.1);
        assert!(one == two);
    }

    /// Nothing scatters without albedo, and a sun below the horizon sends no photons (the
    /// sky's still do).
    #[test]
    fn no_albedo_or_no_sun_gives_no_scattered_light() {
        let medium = uniform_box(0.004);
        let night =
            ScatteredLight::trace(&medium, -Vec3::Y, 0.9, 0.5, None, None, resolution(4000));
        assert_eq!(night.photons, 1000);
        let sun_only = ScatteredLightResolution {
            sky_photons: 0,
            ..resolution(5000)
        };
        for (to_sun, albedo) in [(Vec3::Y, 0.0), (-Vec3::Y, 0.9)] {
            let l = ScatteredLight::trace(&medium, to_sun, albedo, 0.5, None, None, sun_only);
            assert_eq!(l.photons, 0);
            let p = Vec3::new(0.0, 1500.0, 0.0);
            assert_eq!(l.in_scattered(p, 0.5, Vec3::X), InScattered::default());
        }
    }

    /// The composition of Henyey–Greenstein lobes the in-scattering rests on:
    /// `∫ p_HG(g, ω·ωo) p_HG(g₁, ω·d) dω = p_HG(g·g₁, ωo·d)`, by quadrature over the sphere.
    #[test]
    fn henyey_greenstein_lobes_compose_by_multiplying_g() {
        for (g, g1) in [(0.5f32, 0.7f32), (0.8, 0.4), (0.0, 0.9), (-0.3, 0.6)] {
            for cos_o in [-0.9f32, 0.0, 0.6, 0.95] {
                let wo = Vec3::new((1.0 - cos_o * cos_o).sqrt(), cos_o, 0.0);
                // μ = cos(ω, d) dense near the forward peaks, midpoint rule in u with μ = 1 − 2u².
                let (n_u, n_phi) = (4000, 720);
                let mut sum = 0.0f64;
                for iu in 0..n_u {
                    let u = (iu as f64 + 0.5) / n_u as f64;
                    let mu = 1.0 - 2.0 * u * u;
                    let dmu = 4.0 * u / n_u as f64;
                    let s = (1.0 - mu * mu).max(0.0).sqrt();
                    for ip in 0..n_phi {
                        let a = 2.0 * PI * (ip as f64 + 0.5) / n_phi as f64;
                        let w = Vec3::new((s * a.cos()) as f32, mu as f32, (s * a.sin()) as f32);
                        let v = henyey_greenstein(g, w.dot(wo)) * henyey_greenstein(g1, mu as f32);
                        sum += f64::from(v) * dmu * 2.0 * PI / n_phi as f64;
                    }
                }
                let expect = f64::from(henyey_greenstein(g * g1, cos_o));
                let rel = (sum - expect) / expect;
                assert!(
                    rel.abs() < 2e-3,
                    "g {g}, g1 {g1}, cos {cos_o}: {sum} vs {expect}"
                );
            }
        }
    }

    /// The skylight's fluence in a box under a uniform sky of radiance 1 over the upper
    /// hemisphere, with scattering negligible (albedo 10⁻⁶): the light that arrives unscattered,
    /// `φ(x) = ∫_{upper} e^{−σ·d(x, ω)} dω` (d the distance to the box's surface toward ω),
    /// by quadrature, against the photons' cell means at three heights.
    #[test]
    fn skylight_fluence_matches_quadrature() {
        let sigma = 0.0008;
        let medium = uniform_box(f64::from(sigma));
        let res = ScatteredLightResolution {
            cells: [8, 4, 8],
            photons: 0,
            sky_photons: 1_600_000,
        };
        let light = ScatteredLight::trace(&medium, Vec3::Y, 1e-6, 0.0, None, None, res);
        let b = medium.bounds;
        let unscattered = |x: Vec3| {
            let (n_mu, n_phi) = (200, 200);
            let mut phi = 0.0f64;
            for im in 0..n_mu {
                let mu = (im as f32 + 0.5) / n_mu as f32;
                let s = (1.0 - mu * mu).sqrt();
                for ip in 0..n_phi {
                    let a = std::f32::consts::TAU * (ip as f32 + 0.5) / n_phi as f32;
                    let dir = Vec3::new(s * a.cos(), mu, s * a.sin());
                    let ray = Ray { origin: x, dir };
                    let d = b.intersect(&ray, f32::INFINITY).map_or(0.0, |(_, t1)| t1);
                    phi += f64::from((-sigma * d).exp()) * 2.0 * PI / f64::from(n_mu * n_phi);
                }
            }
            phi
        };
        let gauss = 125.0 / 3f32.sqrt();
        for j in [0, 2, 3] {
            let y = b.min.y + (j as f32 + 0.5) * 250.0;
            let corners = [
                (-125.0, -125.0),
                (125.0, -125.0),
                (-125.0, 125.0),
                (125.0, 125.0),
            ];
            let ours = 0.25
                * corners
                    .iter()
                    .map(|&(dx, dz)| light.moments_at(Vec3::new(dx, y, dz))[SKY_PART].x)
                    .sum::<f32>();
            let mut expect = 0.0;
            for (cx, cz) in corners {
                for k in 0..8 {
                    let o = |bit: usize| if k & bit == 0 { -gauss } else { gauss };
                    expect += unscattered(Vec3::new(cx + o(1), y + o(2), cz + o(4))) / 32.0;
                }
            }
            let rel = (f64::from(ours) - expect) / expect;
            assert!(
                rel.abs() < 0.02,
                "layer {j}: photons {ours}, quadrature {expect} ({rel:+.3})"
            );
        }
    }

    /// A huge box gets coarser cells, never more than [`MAX_CELLS`].
    #[test]
    fn the_cell_count_is_bounded() {
        let r = ScatteredLightResolution::for_box(
            Vec3::new(1.0e6, 2.0e4, 1.0e6),
            Vec3::new(150.0, 75.0, 150.0),
            4,
            1000,
            0,
        );
        let total = r.cells.iter().product::<usize>();
        assert!(total <= MAX_CELLS && total > MAX_CELLS / 2, "{:?}", r.cells);
        let small =
            ScatteredLightResolution::for_box(Vec3::splat(300.0), Vec3::splat(150.0), 4, 1, 0);
        assert_eq!(small.cells, [4, 4, 4]);
    }
}
