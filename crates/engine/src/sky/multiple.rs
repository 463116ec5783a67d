//! Multiple scattering in the atmosphere: a table of the light scattered one or more times
//! that arrives at a point, as a function of altitude and the sun's zenith cosine only
//! (after Hillaire 2020), kept as spherical-harmonic moments so that the view ray scatters it
//! with the real phase functions.
//!
//! At a point `x` the table integrates, over the whole sphere of directions `ω`, the light
//! that reaches `x` after scattering once — the sun's in-scattering along the ray from `x`
//! toward `ω`, with the real Rayleigh and Cornette–Shanks phase functions, plus the planet's
//! sunlit surface where the ray ends on it:
//!
//! ```text
//! L₁(x, ω) = ∫₀^ℓ T(x, y) (σ_R p_R + σ_M p_M)(ω·s) T_sun(y) dt + T(x, g) ρ/π cos θ_g T_sun(g)
//! m_k(x)   = ∫_4π p_u L₁(x, ω) B_k(ω) dω
//! ```
//!
//! with the isotropic `p_u = 1/4π` and the basis `B_k` of [`Moments`] (degree ≤ 2 in the
//! point's frame). A view ray through `x` scatters `Σ_l λ_l L^(l)(view)` toward the camera
//! (Funk–Hecke: each degree `l` of the field times the phase function's Legendre coefficient
//! `λ_l`); Rayleigh's phase has no terms above degree 2, so for the air molecules the second
//! order is exact up to the quadrature.
//!
//! The orders after it come from iterating the same integral over the table itself: order
//! `n + 1` at `x` gathers the light order `n` scatters toward `x` from every point around it
//! (read from the table there, so the field's change with altitude and sun angle is kept),
//! and the ground's reflection of it. After two iterations the rest is closed by Hillaire's
//! geometric series: `f_ms(x) = ∫_4π p_u ∫₀^ℓ T σ_s dt dω` is the fraction of light that the
//! air around `x` sends back after one more scattering, and orders beyond add
//! `L_last · f_ms / (1 − f_ms)`.
//!
//! Against the brute-force reference of [`super::reference`]: Hillaire's original (isotropic,
//! Ψ_ms only, 8 uniform bands) was 4–13 % low near the horizon under a low sun; this table is
//! within about 1 % above 10° and 2.5 % at 2° (`docs/validation-sky.md`).
//!
//! The sphere is integrated in bands of `cos θ` that narrow toward the horizon (24 bands,
//! 4 azimuths over half the circle, 20 steps per ray; coarser for the iterated orders): with 8
//! uniform bands, as in the paper, the light near the ground came out 4–19 % low.
//!
//! Everything is per unit sun irradiance outside the atmosphere. The table depends on the
//! atmosphere (its haze) and not on the sun: it is built once per haze and the sun's position
//! only chooses where it is read.

use glam::DVec3;
use rayon::prelude::*;

use super::atmosphere::{
    ATMOSPHERE_TOP_M, Atmosphere, EARTH_RADIUS_M, GROUND_ALBEDO, TransmittanceTable,
    distance_to_top,
};

const TABLE_MU_SUN: usize = 32;
const TABLE_ALTITUDE: usize = 32;
/// Directions of the sphere integral: bands of `cos θ`, azimuths over half the circle.
const SPHERE_COS: usize = 24;
const SPHERE_PHI: usize = 4;
const RAY_STEPS: usize = 20;
/// Orders after the second computed by iteration before the geometric series closes the sum.
const ITERATED_ORDERS: usize = 2;

/// The radius of `y`, the sun's zenith cosine there, and the unit `d` in the frame of
/// [`Moments`] at `y`: up, toward the sun's azimuth, across (the last taken positive: the
/// basis is even in it).
#[inline]
pub fn local_view(y: DVec3, sun: DVec3, d: DVec3) -> (f64, f64, DVec3) {
    let r = y.length();
    let up = y / r;
    let mu_sun = up.dot(sun);
    let view_y = up.dot(d);
    let toward_sun = (sun - up * mu_sun).normalize_or_zero();
    let view_x = toward_sun.dot(d);
    let view_z = (1.0 - view_x * view_x - view_y * view_y).max(0.0).sqrt();
    (r, mu_sun, DVec3::new(view_x, view_y, view_z))
}

/// The multiply scattered light arriving at a point, as its spherical-harmonic moments up to
/// degree 2 in the point's frame: `y` up, `x` toward the sun's azimuth, `z` across. With the
/// sun in the x–y plane the field is even in `z`, which leaves six of the nine basis
/// functions: `1, x, y, xy, 3y² − 1, x² − z²`. Each moment is `m_k = ∫ p_u L(ω) B_k(ω) dω`
/// (a mean over the sphere); `m_0` is Hillaire's `Ψ_ms`.
///
/// Rayleigh's phase function has Legendre terms up to degree 2 only, so its in-scattering
/// from these moments is the same as from the whole field.
#[derive(Clone, Copy, Debug, Default)]
pub struct Moments {
    /// `[1, x, y, xy, 3y² − 1, x² − z²]` moments (1/sr per unit sun irradiance).
    pub m: [DVec3; 6],
}

/// The mean of `B_k²` over the sphere for the basis of [`Moments`]: dividing a moment by it
/// gives the basis function's coefficient in the expansion of `L`.
const BASIS_MEAN_SQUARE: [f64; 6] = [1.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 15.0, 4.0 / 5.0, 4.0 / 15.0];

/// The basis of [`Moments`] at the unit direction `(x, y, z)`.
#[inline]
fn basis(x: f64, y: f64, z: f64) -> [f64; 6] {
    [1.0, x, y, x * y, 3.0 * y * y - 1.0, x * x - z * z]
}

/// [`Moments`] over (altitude, sun zenith cosine), per unit sun irradiance.
pub struct MultipleScatteringTable {
    /// `[altitude row][μ_sun column]`.
    texels: Vec<Moments>,
    /// The Legendre coefficients `λ_l = 2π ∫ p(c) P_l(c) dc` of the Rayleigh (`[0]`) and
    /// Cornette–Shanks (`[1]`) phase functions for l = 1, 2 (`λ_0 = 1`).
    phase_legendre: [[f64; 2]; 2],
}

/// `2π ∫ p(c) P_l(c) dc` for l = 1, 2 (midpoint rule; the phase functions are smooth).
fn legendre_coefficients(p: impl Fn(f64) -> f64) -> [f64; 2] {
    let n = 8192;
    let (mut l1, mut l2) = (0.0, 0.0);
    for k in 0..n {
        let c = -1.0 + 2.0 * (k as f64 + 0.5) / n as f64;
        let w = 2.0 * std::f64::consts::PI * p(c) * 2.0 / n as f64;
        l1 += w * c;
        l2 += w * 0.5 * (3.0 * c * c - 1.0);
    }
    [l1, l2]
}

impl MultipleScatteringTable {
    /// Texels of the table.
    pub const TEXELS: usize = TABLE_MU_SUN * TABLE_ALTITUDE;

    /// The table's texels (row-major over altitude, then the sun's cosine).
    pub fn texels(&self) -> &[Moments] {
        &self.texels
    }

    /// A table of texels read back ([`MultipleScatteringTable::texels`]); `None` when there
    /// are not [`MultipleScatteringTable::TEXELS`] of them.
    pub fn from_texels(texels: Vec<Moments>) -> Option<MultipleScatteringTable> {
        (texels.len() == Self::TEXELS).then(|| MultipleScatteringTable {
            texels,
            phase_legendre: [
                legendre_coefficients(super::atmosphere::rayleigh_phase),
                legendre_coefficients(super::atmosphere::mie_phase),
            ],
        })
    }

    /// Builds the table for `atmosphere` from its transmittance table.
    pub fn new(atmosphere: &Atmosphere, transmittance: &TransmittanceTable) -> Self {
        let cell = |k: usize| {
            let (i_mu, i_h) = (k % TABLE_MU_SUN, k / TABLE_MU_SUN);
            let mu_sun = -1.0 + 2.0 * i_mu as f64 / (TABLE_MU_SUN - 1) as f64;
            let h = (ATMOSPHERE_TOP_M - EARTH_RADIUS_M) * i_h as f64 / (TABLE_ALTITUDE - 1) as f64;
            (h, mu_sun)
        };
        let cells = TABLE_MU_SUN * TABLE_ALTITUDE;
        let phase_legendre = [
            legendre_coefficients(super::atmosphere::rayleigh_phase),
            legendre_coefficients(super::atmosphere::mie_phase),
        ];
        let base: Vec<(Moments, DVec3)> = (0..cells)
            .into_par_iter()
            .map(|k| {
                let (h, mu) = cell(k);
                second_order(atmosphere, transmittance, h, mu, Quadrature::TABLE)
            })
            .collect();
        let mut order = MultipleScatteringTable {
            texels: base.iter().map(|b| b.0).collect(),
            phase_legendre,
        };
        let mut sum = order.texels.clone();
        for _ in 0..ITERATED_ORDERS {
            let next: Vec<Moments> = (0..cells)
                .into_par_iter()
                .map(|k| {
                    let (h, mu) = cell(k);
                    order.next_order(atmosphere, h, mu)
                })
                .collect();
            for (s, n) in sum.iter_mut().zip(&next) {
                for (a, b) in s.m.iter_mut().zip(&n.m) {
                    *a += *b;
                }
            }
            order.texels = next;
        }
        // The orders beyond: the last one's geometric series with the point's transfer.
        for ((s, last), (_, transfer)) in sum.iter_mut().zip(&order.texels).zip(&base) {
            let tail = *transfer / (DVec3::ONE - *transfer);
            for (a, b) in s.m.iter_mut().zip(&last.m) {
                *a += *b * tail;
            }
        }
        MultipleScatteringTable {
            texels: sum,
            phase_legendre,
        }
    }

    /// The moments of the next order at altitude `h` for a sun at zenith cosine `mu_sun`,
    /// with `self` holding this order's: the light this order's field scatters toward the
    /// point from all around it, and the ground's reflection of it.
    fn next_order(&self, atmosphere: &Atmosphere, h: f64, mu_sun: f64) -> Moments {
        let (_, m) = sphere_mean(
            atmosphere,
            h,
            mu_sun,
            Quadrature::HIGHER_ORDERS,
            |y, c, d, sun| {
                let (r, mu_y, view) = local_view(y, sun, d);
                [
                    self.in_scattering(c, r - EARTH_RADIUS_M, mu_y, view),
                    DVec3::ZERO,
                ]
            },
            |g, sun| {
                let r = g.length();
                let m = self.lookup(r - EARTH_RADIUS_M, g.dot(sun) / r);
                // Irradiance of the upper hemisphere from the expansion: only `1`, `y` and
                // `3y² − 1` survive the cosine-weighted half-sphere integral.
                use std::f64::consts::PI;
                let c = |k: usize| m.m[k] / BASIS_MEAN_SQUARE[k];
                let irradiance = c(0) * PI + c(2) * (2.0 * PI / 3.0) + c(4) * (PI / 2.0);
                [
                    irradiance.max(DVec3::ZERO) * (GROUND_ALBEDO / PI),
                    DVec3::ZERO,
                ]
            },
        );
        Moments { m }
    }

    /// The multiply scattered light that air of coefficients `c` at altitude `h` sends along
    /// a view ray, for a sun at zenith cosine `mu_sun` (radiance per metre per unit sun
    /// irradiance). `view` is the ray's direction in the point's frame of [`Moments`]. By the
    /// Funk–Hecke theorem, each degree `l` of the expansion of `L` scatters as itself times
    /// the phase function's Legendre coefficient `λ_l`.
    #[inline]
    pub fn in_scattering(
        &self,
        c: &super::atmosphere::Coefficients,
        h: f64,
        mu_sun: f64,
        view: DVec3,
    ) -> DVec3 {
        let m = self.lookup(h, mu_sun);
        let b = basis(view.x, view.y, view.z);
        let degree = |k: usize| -> DVec3 { m.m[k] * (b[k] / BASIS_MEAN_SQUARE[k]) };
        let l0 = degree(0);
        let l1 = degree(1) + degree(2);
        let l2 = degree(3) + degree(4) + degree(5);
        let [[r1, r2], [m1, m2]] = self.phase_legendre;
        let rayleigh = l0 + l1 * r1 + l2 * r2;
        let mie = l0 + l1 * m1 + l2 * m2;
        // A truncated expansion can dip below zero where the light is very one-sided.
        (c.rayleigh * rayleigh + DVec3::splat(c.mie) * mie).max(DVec3::ZERO)
    }

    /// [`Self::in_scattering`] at one altitude and one air, for any sun and view: the table's
    /// row there with the phase functions' coefficients folded in, so that a lookup is one
    /// interpolation in the sun's cosine and a dot product with the basis.
    pub fn slice(&self, c: &super::atmosphere::Coefficients, h: f64) -> InScatteringSlice {
        let v =
            (h / (ATMOSPHERE_TOP_M - EARTH_RADIUS_M)).clamp(0.0, 1.0) * (TABLE_ALTITUDE - 1) as f64;
        let v0 = (v.floor() as usize).min(TABLE_ALTITUDE - 2);
        let fv = v - v0 as f64;
        let [[r1, r2], [m1, m2]] = self.phase_legendre;
        let degree = [0, 1, 1, 2, 2, 2];
        let weight: [DVec3; 6] = std::array::from_fn(|k| {
            let (lr, lm) = match degree[k] {
                0 => (1.0, 1.0),
                1 => (r1, m1),
                _ => (r2, m2),
            };
            (c.rayleigh * lr + DVec3::splat(c.mie * lm)) / BASIS_MEAN_SQUARE[k]
        });
        let columns = (0..TABLE_MU_SUN)
            .map(|i| {
                let a = &self.texels[v0 * TABLE_MU_SUN + i].m;
                let b = &self.texels[(v0 + 1) * TABLE_MU_SUN + i].m;
                std::array::from_fn(|k| a[k].lerp(b[k], fv) * weight[k])
            })
            .collect();
        InScatteringSlice { columns }
    }

    /// The moments at altitude `h` (m) for a sun at zenith cosine `mu_sun` (bilinear).
    #[inline]
    pub fn lookup(&self, h: f64, mu_sun: f64) -> Moments {
        let u = ((mu_sun + 1.0) * 0.5).clamp(0.0, 1.0) * (TABLE_MU_SUN - 1) as f64;
        let v =
            (h / (ATMOSPHERE_TOP_M - EARTH_RADIUS_M)).clamp(0.0, 1.0) * (TABLE_ALTITUDE - 1) as f64;
        let (u0, v0) = (
            (u.floor() as usize).min(TABLE_MU_SUN - 2),
            (v.floor() as usize).min(TABLE_ALTITUDE - 2),
        );
        let (fu, fv) = (u - u0 as f64, v - v0 as f64);
        let w = [
            (u0, v0, (1.0 - fu) * (1.0 - fv)),
            (u0 + 1, v0, fu * (1.0 - fv)),
            (u0, v0 + 1, (1.0 - fu) * fv),
            (u0 + 1, v0 + 1, fu * fv),
        ];
        let mut m = Moments::default();
        for (i, j, w) in w {
            let t = &self.texels[j * TABLE_MU_SUN + i];
            for (acc, v) in m.m.iter_mut().zip(&t.m) {
                *acc += *v * w;
            }
        }
        m
    }
}

/// [`MultipleScatteringTable::in_scattering`] at one altitude and air, per sun cosine.
pub struct InScatteringSlice {
    /// Per `μ_sun` column, the moments times the phase coefficients and the air's scattering,
    /// over the basis' mean squares.
    columns: Vec<[DVec3; 6]>,
}

impl InScatteringSlice {
    /// The in-scattering for a sun at zenith cosine `mu_sun` along `view` (in the point's
    /// frame).
    #[inline]
    pub fn in_scattering(&self, mu_sun: f64, view: DVec3) -> DVec3 {
        let u = ((mu_sun + 1.0) * 0.5).clamp(0.0, 1.0) * (TABLE_MU_SUN - 1) as f64;
        let u0 = (u.floor() as usize).min(TABLE_MU_SUN - 2);
        let fu = u - u0 as f64;
        let b = basis(view.x, view.y, view.z);
        let (a, c) = (&self.columns[u0], &self.columns[u0 + 1]);
        let mut sum = DVec3::ZERO;
        for k in 0..6 {
            sum += a[k].lerp(c[k], fu) * b[k];
        }
        sum.max(DVec3::ZERO)
    }
}

/// Distance from `x` (on or above the ground) along `d` to the ground, if the ray meets it:
/// zero for a downward ray from a point on the surface.
fn distance_to_ground(x: DVec3, d: DVec3) -> Option<f64> {
    let b = x.dot(d);
    let disc = b * b - (x.length_squared() - EARTH_RADIUS_M * EARTH_RADIUS_M);
    (b < 0.0 && disc >= 0.0).then(|| (-b - disc.sqrt()).max(0.0))
}

/// How finely the table integrates the sphere.
#[derive(Clone, Copy, Debug)]
pub struct Quadrature {
    /// Bands of `cos θ` over the sphere.
    pub cos_bands: usize,
    /// Azimuths per band.
    pub azimuths: usize,
    /// Steps along each ray.
    pub steps: usize,
}

impl Quadrature {
    /// The table's quadrature of the second order.
    pub const TABLE: Quadrature = Quadrature {
        cos_bands: SPHERE_COS,
        azimuths: SPHERE_PHI,
        steps: RAY_STEPS,
    };
    /// The quadrature of the iterated orders: their light is smoother.
    pub const HIGHER_ORDERS: Quadrature = Quadrature {
        cos_bands: 12,
        azimuths: 3,
        steps: 16,
    };
}

/// The mean over the sphere of directions `ω` at altitude `h` of two integrals along the ray
/// from there toward `ω`: `∫ T(x, y) source(y, ω) dt`, plus the ground's radiance seen through
/// the whole ray where it ends on the planet — by midpoint quadrature in `cos θ`, `φ` and
/// distance. `source` and `ground` return two quantities at once (two integrals share their
/// rays); the result is the second one's mean and the first one's [`Moments`].
fn sphere_mean(
    atmosphere: &Atmosphere,
    h: f64,
    mu_sun: f64,
    q: Quadrature,
    source: impl Fn(DVec3, &super::atmosphere::Coefficients, DVec3, DVec3) -> [DVec3; 2],
    ground: impl Fn(DVec3, DVec3) -> [DVec3; 2],
) -> (DVec3, [DVec3; 6]) {
    use std::f64::consts::PI;
    let x = DVec3::new(0.0, EARTH_RADIUS_M + h, 0.0);
    let sun = DVec3::new((1.0 - mu_sun * mu_sun).max(0.0).sqrt(), mu_sun, 0.0);
    let mut second = DVec3::ZERO;
    let mut moments = [DVec3::ZERO; 6];
    for i in 0..q.cos_bands {
        // Bands of `cos θ = s |s|` at midpoints of `s`: narrow near the horizon, where the
        // rays are long and the light changes fastest with the angle. A band's share of the
        // sphere is `|s| Δs` (the shares sum to exactly 1).
        let s = 1.0 - 2.0 * (i as f64 + 0.5) / q.cos_bands as f64;
        let cos_theta = s * s.abs();
        let share = s.abs() * 2.0 / q.cos_bands as f64;
        let sin_theta = (1.0 - cos_theta * cos_theta).sqrt();
        // The sun lies in the x–y plane: the integrand is even in φ, so half the circle
        // (φ in [0, π]) carries the whole integral.
        for j in 0..q.azimuths {
            let phi = PI * (j as f64 + 0.5) / q.azimuths as f64;
            let d = DVec3::new(sin_theta * phi.cos(), cos_theta, sin_theta * phi.sin());
            let hit = distance_to_ground(x, d);
            let len = hit.unwrap_or_else(|| distance_to_top(x, d));
            let mut optical_depth = DVec3::ZERO;
            let mut along = [DVec3::ZERO; 2];
            for k in 0..q.steps {
                let (t, dt) = super::ray_step(len, k, q.steps);
                let y = x + d * t;
                let c = atmosphere.at(y);
                let t_view = (-(optical_depth + c.extinction * (0.5 * dt))).exp();
                optical_depth += c.extinction * dt;
                let [a, b] = source(y, &c, d, sun);
                along[0] += t_view * a * dt;
                along[1] += t_view * b * dt;
            }
            if let Some(t) = hit {
                let [a, b] = ground(x + d * t, sun);
                let t_view = (-optical_depth).exp();
                along[0] += t_view * a;
                along[1] += t_view * b;
            }
            let w = share / q.azimuths as f64;
            second += along[1] * w;
            for (m, b) in moments.iter_mut().zip(basis(d.x, d.y, d.z)) {
                *m += along[0] * (w * b);
            }
        }
    }
    (second, moments)
}

/// The moments of the second order `L₂` at one point, and the transfer `f_ms` there.
pub fn second_order(
    atmosphere: &Atmosphere,
    transmittance: &TransmittanceTable,
    h: f64,
    mu_sun: f64,
    q: Quadrature,
) -> (Moments, DVec3) {
    use super::atmosphere::{mie_phase, rayleigh_phase};
    let (transfer, second_order) = sphere_mean(
        atmosphere,
        h,
        mu_sun,
        q,
        |y, c, d, sun| {
            // The sun's light scattered at `y` toward `x` (travelling along −d): the real
            // phase functions at the angle between the sun's light and that path.
            let cos = d.dot(sun);
            let phased = c.rayleigh * rayleigh_phase(cos) + DVec3::splat(c.mie * mie_phase(cos));
            [phased * transmittance.from_point(y, sun), c.scattering()]
        },
        |g, sun| {
            let cos_sun = (g.dot(sun) / g.length()).max(0.0);
            let lit = transmittance.from_point(g * (1.0 + 1e-7), sun)
                * (GROUND_ALBEDO / std::f64::consts::PI * cos_sun);
            [lit, DVec3::ZERO]
        },
    );
    (Moments { m: second_order }, transfer)
}
