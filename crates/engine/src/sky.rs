//! The sky: a small precomputed single-scattering atmosphere (Rayleigh + Mie + ozone on a
//! spherical planet, after Nishita et al. 1993 and Bruneton's parameters), rebuilt only when
//! the sun or sky parameters change.
//!
//! It provides, for a sun of irradiance `E` (outside the atmosphere):
//! - the **sunlight reaching the scene**: `E · T_atm(sun)`, where `T_atm` is the transmittance
//!   along the sun's path through the air (air mass), times the fraction of the sun's disk above
//!   the horizon — so it reddens, darkens and fades smoothly to zero as the sun sets;
//! - the **sky radiance** in any direction, from a 64 × 64 sky-view table (bilinear), plus the
//!   sun disk;
//! - the **ambient light**: irradiance on a horizontal surface and the mean radiance of the
//!   upper hemisphere, integrated from the table.
//!
//! `sky.model = "black"` gives zero sky, zero ambient and unattenuated sunlight above the
//! horizon (none below).
//!
//! Cost: 64 · 64 view rays × 32 steps × 12-step sun paths ≈ 1.6 M density evaluations
//! (a few ms on two cores) per sun change; a lookup is 4 texel reads.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::scene::{SkyModel, Sun};

const EARTH_RADIUS_M: f64 = 6_360_000.0;
const ATMOSPHERE_TOP_M: f64 = 6_420_000.0;
/// Height of the observer (the scene's ground) above sea level.
const OBSERVER_ALTITUDE_M: f64 = 200.0;
const RAYLEIGH_SCATTERING: DVec3 = DVec3::new(5.802e-6, 13.558e-6, 33.1e-6);
const RAYLEIGH_SCALE_HEIGHT_M: f64 = 8000.0;
const MIE_SCATTERING: f64 = 3.996e-6;
const MIE_EXTINCTION: f64 = 4.44e-6;
const MIE_SCALE_HEIGHT_M: f64 = 1200.0;
const MIE_G: f64 = 0.8;
const OZONE_ABSORPTION: DVec3 = DVec3::new(0.650e-6, 1.881e-6, 0.085e-6);
const OZONE_CENTER_M: f64 = 25_000.0;
const OZONE_HALF_WIDTH_M: f64 = 15_000.0;
/// Angular radius of the sun's disk.
pub const SUN_ANGULAR_RADIUS_RAD: f64 = 0.004_65;

/// Diffuse albedo of the planet's surface seen below the horizon (beyond the terrain patch).
const GROUND_ALBEDO: f64 = 0.12;
/// Higher scattering orders, missing from the single-scattering table, roughly double the
/// skylight of a clear day (Bruneton & Neyret 2008, fig. 10); applied to the ambient terms.
const AMBIENT_MULTIPLE_SCATTERING: f32 = 2.0;

const LUT_AZIMUTH: usize = 64;
const LUT_ELEVATION: usize = 64;
const VIEW_STEPS: usize = 32;
const SUN_STEPS: usize = 12;

/// The sky for one sun position.
#[derive(Clone, Debug)]
pub struct Sky {
    /// The sky model of the scene.
    pub model: SkyModel,
    /// Unit vector toward the sun's centre (sky, sun disk).
    pub sun_dir: Vec3,
    /// Direction of the direct light: toward the sun, with the elevation held at the horizon
    /// while the upper part of the disk is still visible (so sunlight fades continuously and
    /// never comes from below the horizon).
    pub light_dir: Vec3,
    /// Sunlight reaching the scene (irradiance on a surface facing the sun), linear RGB.
    pub sun_irradiance: Vec3,
    /// Sky irradiance on a horizontal surface (upper hemisphere, cosine-weighted).
    pub ambient_irradiance: Vec3,
    /// Mean radiance of the upper hemisphere (ambient for clouds).
    pub ambient_radiance: Vec3,
    /// Sky-view table: radiance per unit sun irradiance, [elevation][relative azimuth].
    lut: Vec<Vec3>,
    /// Sun irradiance outside the atmosphere.
    e_sun: Vec3,
    /// Radiance of the sun disk (irradiance / solid angle), zero below the horizon.
    sun_disk_radiance: Vec3,
    /// Azimuth of the sun, `atan2(x, z)` (rad).
    sun_azimuth: f32,
    /// `cos` of the sun's angular radius.
    cos_sun_radius: f32,
}

fn density(h: f64, haze: f64) -> (f64, f64, f64) {
    let rayleigh = (-h / RAYLEIGH_SCALE_HEIGHT_M).exp();
    let mie = haze * (-h / MIE_SCALE_HEIGHT_M).exp();
    let ozone = (1.0 - (h - OZONE_CENTER_M).abs() / OZONE_HALF_WIDTH_M).max(0.0);
    (rayleigh, mie, ozone)
}

fn extinction(h: f64, haze: f64) -> DVec3 {
    let (r, m, o) = density(h, haze);
    RAYLEIGH_SCATTERING * r + DVec3::splat(MIE_EXTINCTION * m) + OZONE_ABSORPTION * o
}

/// Distance along a ray from radius-vector `p` (m, planet centre at origin) in direction `d`
/// to the sphere of radius `r`, if hit ahead.
fn ray_sphere(p: DVec3, d: DVec3, r: f64) -> Option<f64> {
    let b = p.dot(d);
    let c = p.length_squared() - r * r;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let t0 = -b - s;
    let t1 = -b + s;
    if t0 > 0.0 {
        Some(t0)
    } else if t1 > 0.0 {
        Some(t1)
    } else {
        None
    }
}

/// Transmittance from point `p` toward `d` to the top of the atmosphere (0 if the planet is in
/// the way), by midpoint quadrature in `steps` steps.
fn transmittance_to_space(p: DVec3, d: DVec3, haze: f64, steps: usize) -> DVec3 {
    if let Some(t) = ray_sphere(p, d, EARTH_RADIUS_M) {
        let to_top = ray_sphere(p, d, ATMOSPHERE_TOP_M).unwrap_or(0.0);
        if t < to_top {
            return DVec3::ZERO;
        }
    }
    let Some(len) = ray_sphere(p, d, ATMOSPHERE_TOP_M) else {
        return DVec3::ONE;
    };
    let dt = len / steps as f64;
    let mut od = DVec3::ZERO;
    for k in 0..steps {
        let q = p + d * ((k as f64 + 0.5) * dt);
        od += extinction(q.length() - EARTH_RADIUS_M, haze) * dt;
    }
    (-od).exp()
}

fn rayleigh_phase(c: f64) -> f64 {
    3.0 / (16.0 * std::f64::consts::PI) * (1.0 + c * c)
}

fn mie_phase(c: f64) -> f64 {
    // Cornette–Shanks, normalised over the sphere.
    let g = MIE_G;
    let k = 3.0 / (8.0 * std::f64::consts::PI) * (1.0 - g * g) / (2.0 + g * g);
    k * (1.0 + c * c) / (1.0 + g * g - 2.0 * g * c).powf(1.5)
}

/// Fraction of the sun's disk above the horizon for a sun centre at `elevation` (rad).
pub fn sun_disk_visible_fraction(elevation: f64) -> f64 {
    let x = (elevation / SUN_ANGULAR_RADIUS_RAD).clamp(-1.0, 1.0);
    1.0 - (x.acos() - x * (1.0 - x * x).sqrt()) / std::f64::consts::PI
}

/// Maps a table row to a view elevation (rad): denser near the horizon.
fn lut_elevation(v: f64) -> f64 {
    let s = 2.0 * v - 1.0;
    s.signum() * s * s * std::f64::consts::FRAC_PI_2
}

fn lut_v(elevation: f32) -> f32 {
    let s = (elevation.abs() / std::f32::consts::FRAC_PI_2).sqrt() * elevation.signum();
    0.5 * (s + 1.0)
}

impl Sky {
    /// Precomputes the sky for a sun and model.
    pub fn new(sun: &Sun, model: SkyModel, haze: f64) -> Sky {
        let sun_dir = sun.dir_to_sun();
        let e_sun = sun.irradiance();
        let elevation = (sun_dir.y as f64).clamp(-1.0, 1.0).asin();
        if model == SkyModel::Black {
            let above = if sun_dir.y > 0.0 { 1.0 } else { 0.0 };
            return Sky {
                model,
                sun_dir,
                light_dir: sun_dir,
                sun_irradiance: e_sun * above,
                ambient_irradiance: Vec3::ZERO,
                ambient_radiance: Vec3::ZERO,
                lut: Vec::new(),
                e_sun,
                sun_disk_radiance: Vec3::ZERO,
                sun_azimuth: 0.0,
                cos_sun_radius: 1.0,
            };
        }
        let observer = DVec3::new(0.0, EARTH_RADIUS_M + OBSERVER_ALTITUDE_M, 0.0);
        let sun_d = sun_dir.as_dvec3();
        // Sunlight at the scene: the path is evaluated with the disk's centre held at least at
        // its upper limb (so the path never grazes into the planet), times the visible
        // fraction of the disk: continuous through sunset.
        let fraction = sun_disk_visible_fraction(elevation);
        let e_eval = elevation.max(SUN_ANGULAR_RADIUS_RAD);
        let d_eval = DVec3::new(
            e_eval.cos() * sun_d.x / (sun_d.x.hypot(sun_d.z)).max(1e-12),
            e_eval.sin(),
            e_eval.cos() * sun_d.z / (sun_d.x.hypot(sun_d.z)).max(1e-12),
        );
        let d_eval = if sun_d.x.hypot(sun_d.z) < 1e-9 {
            DVec3::Y
        } else {
            d_eval
        };
        let t_sun = transmittance_to_space(observer, d_eval, haze, 256);
        let sun_irradiance = (e_sun.as_dvec3() * t_sun * fraction).as_vec3();
        let omega = 2.0 * std::f64::consts::PI * (1.0 - SUN_ANGULAR_RADIUS_RAD.cos());
        let sun_disk_radiance = (e_sun.as_dvec3() * t_sun / omega).as_vec3();

        // Sky-view table in a frame where the sun lies at relative azimuth 0.
        let sun_az = sun_d.x.atan2(sun_d.z);
        let lut: Vec<Vec3> = (0..LUT_ELEVATION * LUT_AZIMUTH)
            .into_par_iter()
            .map(|k| {
                let (ia, ie) = (k % LUT_AZIMUTH, k / LUT_AZIMUTH);
                let el = lut_elevation(ie as f64 / (LUT_ELEVATION - 1) as f64);
                let rel = std::f64::consts::PI * ia as f64 / (LUT_AZIMUTH - 1) as f64;
                let az = sun_az + rel;
                let d = DVec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
                single_scattering(observer, d, sun_d, haze).as_vec3()
            })
            .collect();
        let horizontal = Vec3::new(sun_dir.x, 0.0, sun_dir.z)
            .try_normalize()
            .unwrap_or(Vec3::Z);
        let light_dir = if sun_dir.y >= 0.0 {
            sun_dir
        } else {
            horizontal
        };
        let mut sky = Sky {
            model,
            sun_dir,
            light_dir,
            sun_irradiance,
            ambient_irradiance: Vec3::ZERO,
            ambient_radiance: Vec3::ZERO,
            lut,
            e_sun,
            sun_disk_radiance,
            sun_azimuth: sun_dir.x.atan2(sun_dir.z),
            cos_sun_radius: SUN_ANGULAR_RADIUS_RAD.cos() as f32,
        };
        // Ambient: integrate the upper hemisphere (midpoint rule in elevation and azimuth).
        let (ne, na) = (32, 64);
        let mut irr = DVec3::ZERO;
        let mut rad = DVec3::ZERO;
        for ie in 0..ne {
            let el = (ie as f64 + 0.5) / ne as f64 * std::f64::consts::FRAC_PI_2;
            for ia in 0..na {
                let az = (ia as f64 + 0.5) / na as f64 * std::f64::consts::TAU;
                let d = DVec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
                let l = sky.sky_radiance(d.as_vec3()).as_dvec3();
                let d_omega = el.cos()
                    * (std::f64::consts::FRAC_PI_2 / ne as f64)
                    * (std::f64::consts::TAU / na as f64);
                irr += l * el.sin() * d_omega;
                rad += l * d_omega;
            }
        }
        sky.ambient_irradiance = irr.as_vec3() * AMBIENT_MULTIPLE_SCATTERING;
        sky.ambient_radiance =
            (rad / std::f64::consts::TAU).as_vec3() * AMBIENT_MULTIPLE_SCATTERING;
        sky
    }

    /// Sky radiance seen in direction `dir` (without the sun disk).
    pub fn sky_radiance(&self, dir: Vec3) -> Vec3 {
        if self.model == SkyModel::Black {
            return Vec3::ZERO;
        }
        // In f32 with polynomial arc tangents (error < 3e-6 rad, a ten-thousandth of a table
        // cell): the table's resolution, not the lookup's precision, limits the result.
        use std::f32::consts::{PI, TAU};
        let el = crate::math::fast_asin(dir.y);
        let az = crate::math::fast_atan2(dir.x, dir.z);
        // Angular distance from the sun's azimuth, in [0, π] (both azimuths are in [−π, π]).
        let mut rel = (az - self.sun_azimuth).abs();
        if rel > PI {
            rel = TAU - rel;
        }
        let u = rel / PI * (LUT_AZIMUTH - 1) as f32;
        let v = lut_v(el) * (LUT_ELEVATION - 1) as f32;
        let (u0, v0) = (
            u.floor().min((LUT_AZIMUTH - 2) as f32),
            v.floor().min((LUT_ELEVATION - 2) as f32),
        );
        let (fu, fv) = (u - u0, v - v0);
        let (u0, v0) = (u0.max(0.0) as usize, v0.max(0.0) as usize);
        let at = |a: usize, e: usize| self.lut[e * LUT_AZIMUTH + a];
        let l0 = at(u0, v0).lerp(at(u0 + 1, v0), fu);
        let l1 = at(u0, v0 + 1).lerp(at(u0 + 1, v0 + 1), fu);
        l0.lerp(l1, fv) * self.e_sun
    }

    /// Background radiance: the sky plus the sun disk.
    pub fn background(&self, dir: Vec3) -> Vec3 {
        self.sky_radiance(dir) + self.sun_disk(dir)
    }

    /// The sun disk's radiance along `dir` (zero off the disk).
    #[inline]
    pub fn sun_disk(&self, dir: Vec3) -> Vec3 {
        if self.model != SkyModel::Black
            && dir.dot(self.sun_dir) > self.cos_sun_radius
            && dir.y > 0.0
        {
            self.sun_disk_radiance
        } else {
            Vec3::ZERO
        }
    }
}

/// Single-scattered sky radiance per unit sun irradiance, from `observer` along `d`.
fn single_scattering(observer: DVec3, d: DVec3, sun: DVec3, haze: f64) -> DVec3 {
    let top = ray_sphere(observer, d, ATMOSPHERE_TOP_M).unwrap_or(0.0);
    let ground = ray_sphere(observer, d, EARTH_RADIUS_M).filter(|g| *g < top);
    let len = ground.unwrap_or(top);
    let dt = len / VIEW_STEPS as f64;
    let c = d.dot(sun);
    let (pr, pm) = (rayleigh_phase(c), mie_phase(c));
    let mut od = DVec3::ZERO;
    let mut l = DVec3::ZERO;
    for k in 0..VIEW_STEPS {
        let q = observer + d * ((k as f64 + 0.5) * dt);
        let h = q.length() - EARTH_RADIUS_M;
        let (r, m, _) = density(h, haze);
        let ext = extinction(h, haze);
        let t_view = (-(od + ext * (0.5 * dt))).exp();
        od += ext * dt;
        // Directional sun: the planet shadows it where it is below the sample's horizon.
        let t_sun = transmittance_to_space(q, sun, haze, SUN_STEPS);
        l += t_view
            * t_sun
            * (RAYLEIGH_SCATTERING * (r * pr) + DVec3::splat(MIE_SCATTERING * m * pm))
            * dt;
    }
    if ground.is_some() {
        // Lambertian ground lit by the attenuated sun, seen through the air in front of it.
        // Lift the point 1 m off the sphere so its own surface does not shadow it.
        let q = (observer + d * len).normalize() * (EARTH_RADIUS_M + 1.0);
        let cos_sun = q.normalize().dot(sun).max(0.0);
        let t_sun = transmittance_to_space(q, sun, haze, SUN_STEPS);
        l += (-od).exp() * t_sun * (GROUND_ALBEDO / std::f64::consts::PI * cos_sun);
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    fn sun_at(zenith: f64) -> Sun {
        let mut s = Scene::default().sun;
        s.zenith_deg = zenith;
        s.azimuth_deg = 30.0;
        s.intensity = 1.0;
        s
    }

    #[test]
    fn sunlight_reddens_and_fades_to_zero_smoothly() {
        let noon = Sky::new(&sun_at(10.0), SkyModel::Atmosphere, 1.0).sun_irradiance;
        let low = Sky::new(&sun_at(85.0), SkyModel::Atmosphere, 1.0).sun_irradiance;
        assert!(noon.x > 0.7 && noon.z > 0.5, "{noon}");
        assert!(
            low.x / low.z > 2.0 * noon.x / noon.z,
            "reddening {low} vs {noon}"
        );
        let below = Sky::new(&sun_at(91.0), SkyModel::Atmosphere, 1.0).sun_irradiance;
        assert_eq!(below, Vec3::ZERO);
        // Through the horizon (89.5° to 90.5°, steps of 0.01°) the sunlight falls continuously:
        // no step changes it by more than 1 % of the extraterrestrial irradiance, and the
        // ambient changes by far less.
        let at = |z: f64| Sky::new(&sun_at(z), SkyModel::Atmosphere, 1.0);
        let mut prev = at(89.5);
        for k in 1..=100 {
            let z = 89.5 + k as f64 * 0.01;
            let s = at(z);
            let d_sun = (s.sun_irradiance - prev.sun_irradiance).abs().max_element();
            let d_amb = (s.ambient_irradiance - prev.ambient_irradiance)
                .abs()
                .max_element();
            assert!(d_sun < 0.01, "sunlight jumps by {d_sun} at {z}°");
            assert!(d_amb < 1e-3, "ambient jumps by {d_amb} at {z}°");
            assert!(s.sun_irradiance.is_finite() && s.sun_irradiance.min_element() >= 0.0);
            prev = s;
        }
        assert_eq!(
            at(90.3).sun_irradiance,
            Vec3::ZERO,
            "the whole disk has set"
        );
    }

    #[test]
    fn sky_is_blue_by_day_and_finite_everywhere() {
        let sky = Sky::new(&sun_at(30.0), SkyModel::Atmosphere, 1.0);
        let zenith = sky.sky_radiance(Vec3::Y);
        assert!(zenith.z > zenith.x, "{zenith}");
        assert!(sky.ambient_irradiance.min_element() > 0.0);
        for z in [0.0, 45.0, 89.9, 90.0, 90.1, 135.0, 180.0] {
            let s = Sky::new(&sun_at(z), SkyModel::Atmosphere, 1.0);
            for d in [
                Vec3::Y,
                Vec3::X,
                -Vec3::Y,
                Vec3::new(0.3, 0.01, -0.9).normalize(),
            ] {
                let l = s.background(d);
                assert!(l.is_finite() && l.min_element() >= 0.0, "{z} {d} {l}");
            }
        }
    }

    #[test]
    fn black_sky_is_black_and_unattenuated() {
        let s = Sky::new(&sun_at(60.0), SkyModel::Black, 1.0);
        assert_eq!(s.sun_irradiance, Vec3::ONE);
        assert_eq!(s.background(Vec3::Y), Vec3::ZERO);
        assert_eq!(s.ambient_irradiance, Vec3::ZERO);
        assert_eq!(
            Sky::new(&sun_at(90.5), SkyModel::Black, 1.0).sun_irradiance,
            Vec3::ZERO
        );
    }

    #[test]
    fn disk_fraction() {
        assert!((sun_disk_visible_fraction(0.0) - 0.5).abs() < 1e-12);
        assert_eq!(sun_disk_visible_fraction(1.0), 1.0);
        assert_eq!(sun_disk_visible_fraction(-1.0), 0.0);
    }
}
