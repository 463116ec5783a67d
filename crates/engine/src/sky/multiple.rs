//! Multiple scattering in the atmosphere: Hillaire's (2020) table of the light scattered two
//! or more times, as a function of altitude and the sun's zenith cosine only.
//!
//! At a point `x` it integrates, over the whole sphere of directions `ω`, the light that
//! reaches `x` after scattering once (the sun's in-scattering along the ray from `x` toward
//! `ω`, with the planet's sunlit surface where the ray ends on it):
//!
//! ```text
//! L₂(x)   = ∫_4π p_u [ ∫₀^ℓ T(x, y) (σ_R p_R + σ_M p_M)(ω·s) T_sun(y) dt
//!                      + T(x, g) ρ/π cos θ_g T_sun(g) ] dω
//! f_ms(x) = ∫_4π p_u ∫₀^ℓ T(x, y) σ_s(y) dt dω
//! Ψ_ms(x) = L₂ / (1 − f_ms)
//! ```
//!
//! `p_u = 1/4π` is the isotropic phase function. `f_ms` is the fraction of light at `x` that
//! the surrounding air sends back to `x` after one more scattering; assuming every order is
//! spread like the second, orders 2, 3, … form the geometric series `L₂ (1 + f_ms + f_ms² …)`.
//! The sky-view march adds `σ_s(y) Ψ_ms(y)` to the sun's single scattering at every step.
//! Everything is per unit sun irradiance outside the atmosphere.
//!
//! One change from Hillaire: the first scattering inside `L₂` uses the real Rayleigh and
//! Cornette–Shanks phase functions instead of the isotropic one (it costs nothing, as the sun's
//! direction is known in every cell). Against the brute-force reference of [`super::reference`]
//! that halves the error of the overhead sun's sky; the remaining error, largest in blue near
//! the horizon under a low sun, is the isotropic second scattering (`docs/validation-sky.md`).
//!
//! The sphere is integrated in bands of `cos θ` that narrow toward the horizon (24 bands,
//! 4 azimuths over half the circle, 20 steps per ray): with 8 uniform bands, as in the paper,
//! `Ψ_ms` near the ground came out 4–19 % low.
//!
//! The table depends on the atmosphere (its haze) and not on the sun: it is built once per
//! haze and the sun's position only chooses where it is read.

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

/// `Ψ_ms` over (altitude, sun zenith cosine), per unit sun irradiance (1/sr, multiplied by
/// `σ_s` it is the in-scattered radiance per metre).
pub struct MultipleScatteringTable {
    /// `[altitude row][μ_sun column]`.
    texels: Vec<DVec3>,
}

impl MultipleScatteringTable {
    /// Builds the table for `atmosphere` from its transmittance table.
    pub fn new(atmosphere: &Atmosphere, transmittance: &TransmittanceTable) -> Self {
        let cell = |k: usize| {
            let (i_mu, i_h) = (k % TABLE_MU_SUN, k / TABLE_MU_SUN);
            let mu_sun = -1.0 + 2.0 * i_mu as f64 / (TABLE_MU_SUN - 1) as f64;
            let h = (ATMOSPHERE_TOP_M - EARTH_RADIUS_M) * i_h as f64 / (TABLE_ALTITUDE - 1) as f64;
            (h, mu_sun)
        };
        let cells = TABLE_MU_SUN * TABLE_ALTITUDE;
        let base: Vec<[DVec3; 2]> = (0..cells)
            .into_par_iter()
            .map(|k| {
                let (h, mu) = cell(k);
                second_order_and_transfer(atmosphere, transmittance, h, mu, Quadrature::TABLE)
            })
            .collect();
        let texels = base
            .iter()
            .map(|[second_order, transfer]| *second_order / (DVec3::ONE - *transfer))
            .collect();
        MultipleScatteringTable { texels }
    }

    /// `Ψ_ms` at altitude `h` (m) for a sun at zenith cosine `mu_sun` (bilinear).
    #[inline]
    pub fn lookup(&self, h: f64, mu_sun: f64) -> DVec3 {
        let u = ((mu_sun + 1.0) * 0.5).clamp(0.0, 1.0) * (TABLE_MU_SUN - 1) as f64;
        let v =
            (h / (ATMOSPHERE_TOP_M - EARTH_RADIUS_M)).clamp(0.0, 1.0) * (TABLE_ALTITUDE - 1) as f64;
        let (u0, v0) = (
            (u.floor() as usize).min(TABLE_MU_SUN - 2),
            (v.floor() as usize).min(TABLE_ALTITUDE - 2),
        );
        let (fu, fv) = (u - u0 as f64, v - v0 as f64);
        let at = |i: usize, j: usize| self.texels[j * TABLE_MU_SUN + i];
        let a = at(u0, v0).lerp(at(u0 + 1, v0), fu);
        let b = at(u0, v0 + 1).lerp(at(u0 + 1, v0 + 1), fu);
        a.lerp(b, fv)
    }
}

/// Distance from `x` (on or above the ground) along `d` to the ground, if the ray meets it:
/// zero for a downward ray from a point on the surface.
fn distance_to_ground(x: DVec3, d: DVec3) -> Option<f64> {
    let b = x.dot(d);
    let disc = b * b - (x.length_squared() - EARTH_RADIUS_M * EARTH_RADIUS_M);
    (b < 0.0 && disc >= 0.0).then(|| (-b - disc.sqrt()).max(0.0))
}

/// How finely [`psi_ms`] integrates.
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
    /// The table's quadrature.
    pub const TABLE: Quadrature = Quadrature {
        cos_bands: SPHERE_COS,
        azimuths: SPHERE_PHI,
        steps: RAY_STEPS,
    };
}

/// The mean over the sphere of directions `ω` at altitude `h` of two integrals along the ray
/// from there toward `ω`: `∫ T(x, y) source(y, ω) dt`, plus the ground's radiance seen through
/// the whole ray where it ends on the planet — by midpoint quadrature in `cos θ`, `φ` and
/// distance. `source` and `ground` return two quantities at once (two integrals share their
/// rays).
fn sphere_mean(
    atmosphere: &Atmosphere,
    h: f64,
    mu_sun: f64,
    q: Quadrature,
    source: impl Fn(DVec3, &super::atmosphere::Coefficients, DVec3, DVec3) -> [DVec3; 2],
    ground: impl Fn(DVec3, DVec3) -> [DVec3; 2],
) -> [DVec3; 2] {
    use std::f64::consts::PI;
    let x = DVec3::new(0.0, EARTH_RADIUS_M + h, 0.0);
    let sun = DVec3::new((1.0 - mu_sun * mu_sun).max(0.0).sqrt(), mu_sun, 0.0);
    let mut mean = [DVec3::ZERO; 2];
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
            mean[0] += along[0] * w;
            mean[1] += along[1] * w;
        }
    }
    mean
}

/// `Ψ_ms` at one point: the second order `L₂` and the transfer `f_ms`, closed by the
/// geometric series.
pub fn psi_ms(
    atmosphere: &Atmosphere,
    transmittance: &TransmittanceTable,
    h: f64,
    mu_sun: f64,
    q: Quadrature,
) -> DVec3 {
    let [second_order, transfer] =
        second_order_and_transfer(atmosphere, transmittance, h, mu_sun, q);
    second_order / (DVec3::ONE - transfer)
}

/// `[L₂, f_ms]` at one point.
fn second_order_and_transfer(
    atmosphere: &Atmosphere,
    transmittance: &TransmittanceTable,
    h: f64,
    mu_sun: f64,
    q: Quadrature,
) -> [DVec3; 2] {
    use super::atmosphere::{mie_phase, rayleigh_phase};
    sphere_mean(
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
    )
}
