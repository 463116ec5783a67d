//! The atmosphere's medium: a spherical planet with Rayleigh and Mie scattering and ozone
//! absorption, each with its altitude profile (Bruneton 2017's Earth), and the transmittance
//! table that every sky quantity reads the sun's attenuation from.
//!
//! Positions are in the planet frame: metres from the planet's centre, `+y` up at the
//! observer. Everything here is in `f64`: a planet's radius leaves an `f32` millimetres of
//! precision only at the surface.

use glam::DVec3;
use rayon::prelude::*;

/// Radius of the planet's surface.
pub const EARTH_RADIUS_M: f64 = 6_360_000.0;
/// Radius of the top of the atmosphere.
pub const ATMOSPHERE_TOP_M: f64 = 6_420_000.0;
/// Height of the observer (the scene's ground) above sea level.
pub const OBSERVER_ALTITUDE_M: f64 = 200.0;
/// Diffuse albedo of the planet's surface (beyond the terrain patch).
pub const GROUND_ALBEDO: f64 = 0.12;

const RAYLEIGH_SCATTERING: DVec3 = DVec3::new(5.802e-6, 13.558e-6, 33.1e-6);
const RAYLEIGH_SCALE_HEIGHT_M: f64 = 8000.0;
const MIE_SCATTERING: f64 = 3.996e-6;
const MIE_EXTINCTION: f64 = 4.44e-6;
const MIE_SCALE_HEIGHT_M: f64 = 1200.0;
/// Asymmetry of the aerosols' Cornette–Shanks phase function.
pub const MIE_G: f64 = 0.8;
const OZONE_ABSORPTION: DVec3 = DVec3::new(0.650e-6, 1.881e-6, 0.085e-6);
const OZONE_CENTER_M: f64 = 25_000.0;
const OZONE_HALF_WIDTH_M: f64 = 15_000.0;

/// The observer's position in the planet frame.
pub const OBSERVER: DVec3 = DVec3::new(0.0, EARTH_RADIUS_M + OBSERVER_ALTITUDE_M, 0.0);

/// The medium's coefficients at one point (1/m, per RGB channel).
#[derive(Clone, Copy, Debug)]
pub struct Coefficients {
    /// Rayleigh scattering (no absorption).
    pub rayleigh: DVec3,
    /// Mie scattering (grey).
    pub mie: f64,
    /// Extinction: Rayleigh + Mie extinction + ozone absorption.
    pub extinction: DVec3,
}

impl Coefficients {
    /// Total scattering coefficient.
    #[inline]
    pub fn scattering(&self) -> DVec3 {
        self.rayleigh + DVec3::splat(self.mie)
    }
}

/// The atmosphere of one `sky.haze` (a scale on the aerosols' density).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Atmosphere {
    /// Scale on the Mie (aerosol) density; 1 is Bruneton's clear day.
    pub haze: f64,
}

impl Atmosphere {
    /// The coefficients at altitude `h` (m above the surface).
    #[inline]
    pub fn at_altitude(&self, h: f64) -> Coefficients {
        let rayleigh = RAYLEIGH_SCATTERING * (-h / RAYLEIGH_SCALE_HEIGHT_M).exp();
        let mie_density = self.haze * (-h / MIE_SCALE_HEIGHT_M).exp();
        let ozone = (1.0 - (h - OZONE_CENTER_M).abs() / OZONE_HALF_WIDTH_M).max(0.0);
        Coefficients {
            rayleigh,
            mie: MIE_SCATTERING * mie_density,
            extinction: rayleigh
                + DVec3::splat(MIE_EXTINCTION * mie_density)
                + OZONE_ABSORPTION * ozone,
        }
    }

    /// The coefficients at point `p` of the planet frame.
    #[inline]
    pub fn at(&self, p: DVec3) -> Coefficients {
        self.at_altitude(p.length() - EARTH_RADIUS_M)
    }

    /// An upper bound of the extinction anywhere in the atmosphere, per channel (the
    /// majorant for delta tracking): each component's maximum, summed.
    pub fn majorant(&self) -> DVec3 {
        RAYLEIGH_SCATTERING + DVec3::splat(MIE_EXTINCTION * self.haze) + OZONE_ABSORPTION
    }

    /// Transmittance from `p` along the unit `d` to the top of the atmosphere (zero where the
    /// planet is in the way), by midpoint quadrature in `steps` steps.
    pub fn transmittance_to_space(&self, p: DVec3, d: DVec3, steps: usize) -> DVec3 {
        if ray_hits_ground(p, d) {
            return DVec3::ZERO;
        }
        (-self.optical_depth(p, d, distance_to_top(p, d), steps)).exp()
    }

    /// Optical depth from `p` along the unit `d` over `[0, len]`, by midpoint quadrature in
    /// `steps` steps.
    pub fn optical_depth(&self, p: DVec3, d: DVec3, len: f64, steps: usize) -> DVec3 {
        let dt = len / steps as f64;
        let mut optical_depth = DVec3::ZERO;
        for k in 0..steps {
            let q = p + d * ((k as f64 + 0.5) * dt);
            optical_depth += self.at(q).extinction * dt;
        }
        optical_depth
    }
}

/// Distance along a ray from `p` in the unit direction `d` to the sphere of radius `r`
/// centred on the planet, if it is hit ahead.
pub fn ray_sphere(p: DVec3, d: DVec3, r: f64) -> Option<f64> {
    let b = p.dot(d);
    let c = p.length_squared() - r * r;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let (t0, t1) = (-b - s, -b + s);
    if t0 > 0.0 {
        Some(t0)
    } else if t1 > 0.0 {
        Some(t1)
    } else {
        None
    }
}

/// Whether the ray from `p` (inside the atmosphere, above the ground) along `d` meets the
/// planet's surface.
#[inline]
pub fn ray_hits_ground(p: DVec3, d: DVec3) -> bool {
    let b = p.dot(d);
    b < 0.0 && b * b - (p.length_squared() - EARTH_RADIUS_M * EARTH_RADIUS_M) >= 0.0
}

/// Distance from `p` (inside the atmosphere) along `d` to the top of the atmosphere.
#[inline]
pub fn distance_to_top(p: DVec3, d: DVec3) -> f64 {
    let b = p.dot(d);
    let c = p.length_squared() - ATMOSPHERE_TOP_M * ATMOSPHERE_TOP_M;
    (-b + (b * b - c).max(0.0).sqrt()).max(0.0)
}

/// Rayleigh's phase function (1/sr) at cosine `c` of the scattering angle.
#[inline]
pub fn rayleigh_phase(c: f64) -> f64 {
    3.0 / (16.0 * std::f64::consts::PI) * (1.0 + c * c)
}

/// The Cornette–Shanks phase function (1/sr) of the aerosols at cosine `c`, normalised over
/// the sphere.
#[inline]
pub fn mie_phase(c: f64) -> f64 {
    let g = MIE_G;
    let k = 3.0 / (8.0 * std::f64::consts::PI) * (1.0 - g * g) / (2.0 + g * g);
    k * (1.0 + c * c) / (1.0 + g * g - 2.0 * g * c).powf(1.5)
}

/// Transmittance to the top of the atmosphere as a function of radius `r` and the cosine `μ`
/// of the direction's zenith angle, for directions that miss the ground — Bruneton's (2017)
/// parametrisation, which puts the table's resolution where transmittance changes fastest
/// (near the horizon) and makes both ends exact.
pub struct TransmittanceTable {
    /// `[r row][μ column]`.
    texels: Vec<DVec3>,
}

const TRANSMITTANCE_MU: usize = 256;
const TRANSMITTANCE_R: usize = 64;
const TRANSMITTANCE_STEPS: usize = 64;

/// `sqrt(R_top² − R_ground²)`: the distance to the top along the horizon from the ground.
fn horizon_length() -> f64 {
    (ATMOSPHERE_TOP_M * ATMOSPHERE_TOP_M - EARTH_RADIUS_M * EARTH_RADIUS_M).sqrt()
}

impl TransmittanceTable {
    /// Tabulates `atmosphere`'s transmittance.
    pub fn new(atmosphere: &Atmosphere) -> TransmittanceTable {
        let texels = (0..Self::TEXELS)
            .into_par_iter()
            .map(|k| Self::texel(atmosphere, k))
            .collect();
        TransmittanceTable { texels }
    }

    /// Texels of the table.
    pub const TEXELS: usize = TRANSMITTANCE_MU * TRANSMITTANCE_R;

    /// Texel `k` of `atmosphere`'s table (row-major over r, then μ).
    pub fn texel(atmosphere: &Atmosphere, k: usize) -> DVec3 {
        let big_h = horizon_length();
        let (i_mu, i_r) = (k % TRANSMITTANCE_MU, k / TRANSMITTANCE_MU);
        let x_mu = i_mu as f64 / (TRANSMITTANCE_MU - 1) as f64;
        let x_r = i_r as f64 / (TRANSMITTANCE_R - 1) as f64;
        let rho = big_h * x_r;
        let r = (rho * rho + EARTH_RADIUS_M * EARTH_RADIUS_M).sqrt();
        let (d_min, d_max) = (ATMOSPHERE_TOP_M - r, rho + big_h);
        let d = d_min + x_mu * (d_max - d_min);
        let mu = if d <= 0.0 {
            1.0
        } else {
            ((big_h * big_h - rho * rho - d * d) / (2.0 * r * d)).clamp(-1.0, 1.0)
        };
        let p = DVec3::new(0.0, r, 0.0);
        let dir = DVec3::new((1.0 - mu * mu).max(0.0).sqrt(), mu, 0.0);
        // Along the exact length `d`, not a re-intersection: at the horizon texel the
        // ray grazes the ground, where a ground test would flip on rounding.
        (-atmosphere.optical_depth(p, dir, d, TRANSMITTANCE_STEPS)).exp()
    }

    /// The table's texels.
    pub fn texels(&self) -> &[DVec3] {
        &self.texels
    }

    /// A table of texels read back ([`TransmittanceTable::texels`]); `None` when there are
    /// not [`TransmittanceTable::TEXELS`] of them.
    pub fn from_texels(texels: Vec<DVec3>) -> Option<TransmittanceTable> {
        (texels.len() == Self::TEXELS).then_some(TransmittanceTable { texels })
    }

    /// Transmittance to space from radius `r` along a direction at cosine `mu` from the
    /// zenith; zero where the planet is in the way.
    #[inline]
    pub fn to_space(&self, r: f64, mu: f64) -> DVec3 {
        let r = r.clamp(EARTH_RADIUS_M, ATMOSPHERE_TOP_M);
        let big_h = horizon_length();
        let rho = (r * r - EARTH_RADIUS_M * EARTH_RADIUS_M).max(0.0).sqrt();
        // Below the geometric horizon the ray meets the ground.
        if mu < 0.0 && r * r * (mu * mu - 1.0) + EARTH_RADIUS_M * EARTH_RADIUS_M >= 0.0 {
            return DVec3::ZERO;
        }
        let d = (-r * mu
            + (r * r * (mu * mu - 1.0) + ATMOSPHERE_TOP_M * ATMOSPHERE_TOP_M)
                .max(0.0)
                .sqrt())
        .max(0.0);
        let (d_min, d_max) = (ATMOSPHERE_TOP_M - r, rho + big_h);
        let x_mu = ((d - d_min) / (d_max - d_min)).clamp(0.0, 1.0);
        let x_r = rho / big_h;
        let u = x_mu * (TRANSMITTANCE_MU - 1) as f64;
        let v = x_r * (TRANSMITTANCE_R - 1) as f64;
        let (u0, v0) = (
            (u.floor() as usize).min(TRANSMITTANCE_MU - 2),
            (v.floor() as usize).min(TRANSMITTANCE_R - 2),
        );
        let (fu, fv) = (u - u0 as f64, v - v0 as f64);
        let at = |i: usize, j: usize| self.texels[j * TRANSMITTANCE_MU + i];
        let t0 = at(u0, v0).lerp(at(u0 + 1, v0), fu);
        let t1 = at(u0, v0 + 1).lerp(at(u0 + 1, v0 + 1), fu);
        t0.lerp(t1, fv)
    }

    /// Transmittance to space from point `p` along the unit direction `d`.
    #[inline]
    pub fn from_point(&self, p: DVec3, d: DVec3) -> DVec3 {
        let r = p.length();
        self.to_space(r, p.dot(d) / r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_matches_fine_quadrature() {
        let atm = Atmosphere { haze: 1.0 };
        let table = TransmittanceTable::new(&atm);
        let mut worst: f64 = 0.0;
        for h in [0.0, 200.0, 1500.0, 8000.0, 30_000.0, 59_000.0] {
            for el_deg in [90.0, 60.0, 30.0, 10.0, 3.0, 1.0, 0.3, 0.0, -0.5, -2.0] {
                let p = DVec3::new(0.0, EARTH_RADIUS_M + h, 0.0);
                let el = f64::to_radians(el_deg);
                let d = DVec3::new(el.cos(), el.sin(), 0.0);
                let exact = atm.transmittance_to_space(p, d, 4096);
                let got = table.from_point(p, d);
                if exact.min_element() < 1e-3 {
                    // Where the sun is nearly gone, only the absolute value matters.
                    assert!((got - exact).abs().max_element() < 1e-3, "{h} {el_deg}");
                    continue;
                }
                let rel = ((got - exact) / exact).abs().max_element();
                worst = worst.max(rel);
                assert!(rel < 0.01, "h {h} el {el_deg}: {got} vs {exact}");
            }
        }
        assert!(worst > 0.0);
    }

    #[test]
    fn the_ground_blocks_and_space_is_clear() {
        let atm = Atmosphere { haze: 1.0 };
        let table = TransmittanceTable::new(&atm);
        let p = OBSERVER;
        assert_eq!(table.from_point(p, -DVec3::Y), DVec3::ZERO);
        let top = DVec3::new(0.0, ATMOSPHERE_TOP_M, 0.0);
        let t = table.from_point(top, DVec3::Y);
        assert!((t - DVec3::ONE).abs().max_element() < 1e-9, "{t}");
        // The zenith's transmittance is Beer–Lambert of the columns' closed forms.
        let column = RAYLEIGH_SCATTERING * RAYLEIGH_SCALE_HEIGHT_M * (-200.0f64 / 8000.0).exp()
            + DVec3::splat(MIE_EXTINCTION * MIE_SCALE_HEIGHT_M * (-200.0f64 / 1200.0).exp())
            + OZONE_ABSORPTION * OZONE_HALF_WIDTH_M;
        let expected = (-column).exp();
        let got = table.from_point(p, DVec3::Y);
        assert!(
            ((got - expected) / expected).abs().max_element() < 2e-3,
            "{got} vs {expected}"
        );
    }
}
