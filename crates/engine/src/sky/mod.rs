//! The sky: a precomputed atmosphere (Rayleigh + Mie + ozone on a spherical planet, after
//! Bruneton's (2017) parameters) with every scattering order, rebuilt only when the sun or sky
//! parameters change.
//!
//! - [`atmosphere`](crate::sky::atmosphere): the medium and its transmittance table (per haze);
//! - [`multiple`](crate::sky::multiple): the table of light scattered more than once, after
//!   Hillaire (2020), as spherical-harmonic moments with the orders iterated (per haze);
//! - this module: the sky-view table (per sun) — single scattering of the sun plus the
//!   multiple-scattering table's in-scattering, marched along 64 × 64 view directions;
//! - [`reference`](crate::sky::reference): a brute-force Monte Carlo sky with every order,
//!   to validate the tables.
//!
//! It provides, for a sun of irradiance `E` (outside the atmosphere):
//! - the **sunlight reaching the scene**: `E · T_atm(sun)`, where `T_atm` is the transmittance
//!   along the sun's path through the air (air mass), times the fraction of the sun's disk above
//!   the horizon — so it reddens, darkens and fades smoothly to zero as the sun sets;
//! - the **sky radiance** in any direction, from the sky-view table (bilinear), plus the
//!   sun disk;
//! - the **ambient light**: irradiance on a horizontal surface and the mean radiance of the
//!   upper hemisphere, integrated from the sky's own radiance.
//!
//! `sky.model = "black"` gives zero sky, zero ambient and unattenuated sunlight above the
//! horizon (none below).
//!
//! Cost: the per-haze tables take tens of milliseconds, once; a sun change rebuilds only the
//! sky-view table (64 · 64 rays × 32 steps, each a density and two table reads); a lookup is
//! 4 texel reads. The measured times are in `docs/performance.md`.

pub mod aerial;
pub mod atmosphere;
pub mod multiple;
pub mod reference;
pub mod table_cache;
pub mod validation;

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::scene::{SkyModel, Sun};
use atmosphere::{
    ATMOSPHERE_TOP_M, Atmosphere, EARTH_RADIUS_M, GROUND_ALBEDO, OBSERVER, TransmittanceTable,
    mie_phase, ray_sphere, rayleigh_phase,
};
use multiple::MultipleScatteringTable;

/// Angular radius of the sun's disk.
pub const SUN_ANGULAR_RADIUS_RAD: f64 = 0.004_65;

const LUT_AZIMUTH: usize = 64;
const LUT_ELEVATION: usize = 64;
const VIEW_STEPS: usize = 32;

/// Which scattering orders the sky-view march includes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orders {
    /// The sun's light scattered once (and the sunlit ground).
    Single,
    /// Every order: single scattering plus the multiple-scattering table.
    All,
}

/// Step `k` of `steps` along a ray of length `len`: its midpoint and length. Steps grow
/// linearly with the distance (`t = len · u²`, midpoints in `u`), so the first ones resolve the
/// dense air at the observer's altitude, whose density falls by `e` within about a kilometre
/// (the aerosols' scale height) of any ray that climbs.
#[inline]
fn ray_step(len: f64, k: usize, steps: usize) -> (f64, f64) {
    let (u0, u1) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
    let u = 0.5 * (u0 + u1);
    (len * u * u, len * (u1 * u1 - u0 * u0))
}

/// The tables of one atmosphere (one `sky.haze`), independent of the sun.
pub struct AtmosphereTables {
    /// The medium.
    pub atmosphere: Atmosphere,
    /// Transmittance to space.
    pub transmittance: TransmittanceTable,
    /// Light scattered two or more times.
    pub multiple: MultipleScatteringTable,
}

impl AtmosphereTables {
    /// Builds the tables for a haze.
    pub fn new(haze: f64) -> AtmosphereTables {
        let atmosphere = Atmosphere { haze };
        let transmittance = TransmittanceTable::new(&atmosphere);
        let multiple = MultipleScatteringTable::new(&atmosphere, &transmittance);
        AtmosphereTables {
            atmosphere,
            transmittance,
            multiple,
        }
    }

    /// Sky radiance per unit sun irradiance seen from the observer along the unit `d`, for a
    /// sun in the unit direction `sun`, by marching the view ray (the sky-view table's texel
    /// function).
    pub fn scattered_radiance(&self, d: DVec3, sun: DVec3, orders: Orders) -> DVec3 {
        self.scattered_radiance_row(&[d], sun, orders)[0]
    }

    /// [`Self::scattered_radiance`] for several directions of one elevation (the same `d.y`).
    /// Their rays pass through the same altitudes at the same distances, so the air's
    /// coefficients and the view transmittance are marched once for all of them; only the
    /// sun's angle differs.
    pub fn scattered_radiance_row(&self, dirs: &[DVec3], sun: DVec3, orders: Orders) -> Vec<DVec3> {
        self.scattered_radiance_row_from(OBSERVER, dirs, sun, orders)
    }

    /// [`Self::scattered_radiance_row`] seen from `observer` (planet-centred, m) instead of
    /// the scene's ground observer.
    pub fn scattered_radiance_row_from(
        &self,
        observer: DVec3,
        dirs: &[DVec3],
        sun: DVec3,
        orders: Orders,
    ) -> Vec<DVec3> {
        let Some(first) = dirs.first() else {
            return Vec::new();
        };
        let top = ray_sphere(observer, *first, ATMOSPHERE_TOP_M).unwrap_or(0.0);
        let ground = ray_sphere(observer, *first, EARTH_RADIUS_M).filter(|g| *g < top);
        let len = ground.unwrap_or(top);
        // A ray that meets the ground stays in the lowest air, where the density barely
        // changes along it: a third of the steps integrate it as well (to 0.5 %, against
        // the reference of one order).
        // So does a steep ray, which leaves the dense air within a few kilometres.
        let steps = if ground.is_some() {
            VIEW_STEPS / 3
        } else if first.y > 0.5 {
            VIEW_STEPS * 5 / 8
        } else {
            VIEW_STEPS
        };
        // The march shared by the row: per step its distance, radius, coefficients and the
        // transmittance from the observer to its midpoint.
        struct Step {
            t: f64,
            dt: f64,
            r: f64,
            coeff: atmosphere::Coefficients,
            t_view: DVec3,
            /// The view's cosine with the local vertical, `(O · d + t) / r`.
            view_up: f64,
            /// The multiple-scattering table at this altitude and air.
            multiple: Option<multiple::InScatteringSlice>,
        }
        let mut optical_depth = DVec3::ZERO;
        let march: Vec<Step> = (0..steps)
            .map(|k| {
                let (t, dt) = ray_step(len, k, steps);
                let r = (observer + *first * t).length();
                let coeff = self.atmosphere.at_altitude(r - EARTH_RADIUS_M);
                let t_view = (-(optical_depth + coeff.extinction * (0.5 * dt))).exp();
                optical_depth += coeff.extinction * dt;
                Step {
                    t,
                    dt,
                    r,
                    coeff,
                    t_view,
                    view_up: (observer.dot(*first) + t) / r,
                    multiple: (orders == Orders::All)
                        .then(|| self.multiple.slice(&coeff, r - EARTH_RADIUS_M)),
                }
            })
            .collect();
        let observer_sun = observer.dot(sun);
        dirs.iter()
            .map(|d| {
                let c = d.dot(sun);
                let (pr, pm) = (rayleigh_phase(c), mie_phase(c));
                let mut l = DVec3::ZERO;
                for s in &march {
                    let mu_sun = (observer_sun + s.t * c) / s.r;
                    let mut source = self.single_scattering(s.r, mu_sun, &s.coeff, pr, pm);
                    if let Some(slice) = &s.multiple {
                        source += slice.in_scattering(mu_sun, local_view(s.view_up, c, mu_sun));
                    }
                    l += s.t_view * source * s.dt;
                }
                if let Some(t) = ground {
                    // Lambertian ground lit by the attenuated sun, seen through the air in
                    // front of it. Lift the point 1 m off the sphere so its own surface does
                    // not shadow it.
                    let q = (observer + *d * t).normalize() * (EARTH_RADIUS_M + 1.0);
                    let cos_sun = q.normalize().dot(sun).max(0.0);
                    let t_sun = self.transmittance.from_point(q, sun);
                    l += (-optical_depth).exp()
                        * t_sun
                        * (GROUND_ALBEDO / std::f64::consts::PI * cos_sun);
                }
                l
            })
            .collect()
    }
}

impl AtmosphereTables {
    /// The sunlight that air of coefficients `coeff` at radius `r` scatters once toward the
    /// eye, per metre and per unit sun irradiance: `T_sun · (σ_R p_R + σ_M p_M)`, for a sun at
    /// zenith cosine `mu_sun` there and the phase functions `pr`, `pm` of the view's angle
    /// to the sun. The sun is directional: the planet shadows it where it is below the
    /// point's horizon.
    #[inline]
    pub fn single_scattering(
        &self,
        r: f64,
        mu_sun: f64,
        coeff: &atmosphere::Coefficients,
        pr: f64,
        pm: f64,
    ) -> DVec3 {
        self.transmittance.to_space(r, mu_sun)
            * (coeff.rayleigh * pr + DVec3::splat(coeff.mie * pm))
    }
}

/// The view direction in a point's frame of the multiple-scattering table (as
/// `multiple::local_view`, from the cosines alone): up, toward the sun's azimuth, across;
/// `view_up` is the view's cosine with the local vertical, `c` its cosine with the sun.
#[inline]
pub(crate) fn local_view(view_up: f64, c: f64, mu_sun: f64) -> DVec3 {
    let sin_sun = (1.0 - mu_sun * mu_sun).max(1e-12).sqrt();
    let view_x = ((c - mu_sun * view_up) / sin_sun).clamp(-1.0, 1.0);
    let view_z = (1.0 - view_x * view_x - view_up * view_up).max(0.0).sqrt();
    DVec3::new(view_x, view_up, view_z)
}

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
    /// The sky seen from the camera's altitude, when it was built for one
    /// ([`Sky::seen_from`]); the lighting keeps the ground observer's.
    eye: Option<std::sync::Arc<EyeSky>>,
}

/// Fraction of the sun's disk above the horizon for a sun centre at `elevation` (rad).
pub fn sun_disk_visible_fraction(elevation: f64) -> f64 {
    let x = (elevation / SUN_ANGULAR_RADIUS_RAD).clamp(-1.0, 1.0);
    1.0 - (x.acos() - x * (1.0 - x * x).sqrt()) / std::f64::consts::PI
}

/// A sky-view table seen from `observer` (planet-centred, m) for a sun in the unit direction
/// `sun`: radiance per unit sun irradiance, [row][relative azimuth], in a frame where the sun
/// lies at relative azimuth 0, with row `v ∈ [0, 1]` at the view elevation `elevation(v)`.
fn sky_view_table(
    tables: &AtmosphereTables,
    observer: DVec3,
    sun: DVec3,
    elevation: impl Fn(f64) -> f64 + Sync,
) -> Vec<Vec3> {
    let sun_az = sun.x.atan2(sun.z);
    let rows: Vec<Vec<DVec3>> = (0..LUT_ELEVATION)
        .into_par_iter()
        .map(|ie| {
            let el = elevation(ie as f64 / (LUT_ELEVATION - 1) as f64);
            let dirs: Vec<DVec3> = (0..LUT_AZIMUTH)
                .map(|ia| {
                    let rel = std::f64::consts::PI * ia as f64 / (LUT_AZIMUTH - 1) as f64;
                    let az = sun_az + rel;
                    DVec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos())
                })
                .collect();
            tables.scattered_radiance_row_from(observer, &dirs, sun, Orders::All)
        })
        .collect();
    rows.iter().flatten().map(DVec3::as_vec3).collect()
}

/// Maps a row of the eye's table to a view elevation (rad): denser near the horizon, which
/// lies `dip` below the horizontal.
fn eye_lut_elevation(v: f64, dip: f64) -> f64 {
    let s = 2.0 * v - 1.0;
    if s >= 0.0 {
        -dip + s * s * (std::f64::consts::FRAC_PI_2 + dip)
    } else {
        -dip - s * s * (std::f64::consts::FRAC_PI_2 - dip)
    }
}

fn eye_lut_v(elevation: f32, dip: f32) -> f32 {
    use std::f32::consts::FRAC_PI_2;
    let s = if elevation >= -dip {
        ((elevation + dip) / (FRAC_PI_2 + dip)).max(0.0).sqrt()
    } else {
        -((-dip - elevation) / (FRAC_PI_2 - dip)).max(0.0).sqrt()
    };
    0.5 * (s + 1.0)
}

/// The sky-view table of an eye above the scene's ground observer: what the frame's
/// background shows when the camera flies high over the terrain to the horizon.
#[derive(Clone, Debug)]
pub struct EyeSky {
    /// The eye's altitude above the planet (m).
    pub altitude_m: f64,
    /// How far the horizon lies below the horizontal (rad): `acos(R / (R + h))`.
    pub dip_rad: f32,
    /// The vertical at the eye (world, unit): the normal of the terrain's planet below it,
    /// from which elevations are measured, so the sky's horizon is the terrain's ([`Y`] for
    /// an eye above the origin or a flat planet).
    ///
    /// [`Y`]: Vec3::Y
    pub up: Vec3,
    /// Radiance per unit sun irradiance, [elevation][relative azimuth], rows by
    /// [`eye_lut_elevation`] (shared by the eyes of one altitude).
    lut: std::sync::Arc<Vec<Vec3>>,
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
    /// Precomputes the sky for a sun and model (building the haze's tables: a caller that
    /// keeps them across sun changes uses [`Sky::with_tables`]).
    pub fn new(sun: &Sun, model: SkyModel, haze: f64) -> Sky {
        if model == SkyModel::Black {
            return Sky::black(sun);
        }
        Sky::with_tables(sun, model, &AtmosphereTables::new(haze))
    }

    fn black(sun: &Sun) -> Sky {
        let sun_dir = sun.dir_to_sun();
        let above = if sun_dir.y > 0.0 { 1.0 } else { 0.0 };
        Sky {
            model: SkyModel::Black,
            sun_dir,
            light_dir: sun_dir,
            sun_irradiance: sun.irradiance() * above,
            ambient_irradiance: Vec3::ZERO,
            ambient_radiance: Vec3::ZERO,
            lut: Vec::new(),
            e_sun: sun.irradiance(),
            sun_disk_radiance: Vec3::ZERO,
            sun_azimuth: 0.0,
            cos_sun_radius: 1.0,
            eye: None,
        }
    }

    /// Precomputes the sky for a sun and model over an atmosphere's tables.
    pub fn with_tables(sun: &Sun, model: SkyModel, tables: &AtmosphereTables) -> Sky {
        if model == SkyModel::Black {
            return Sky::black(sun);
        }
        let sun_dir = sun.dir_to_sun();
        let e_sun = sun.irradiance();
        let elevation = (sun_dir.y as f64).clamp(-1.0, 1.0).asin();
        let sun_d = sun_dir.as_dvec3();
        // Sunlight at the scene: the path is evaluated with the disk's centre held at least at
        // its upper limb (so the path never grazes into the planet), times the visible
        // fraction of the disk: continuous through sunset.
        let fraction = sun_disk_visible_fraction(elevation);
        let e_eval = elevation.max(SUN_ANGULAR_RADIUS_RAD);
        let horizontal_length = sun_d.x.hypot(sun_d.z);
        let d_eval = if horizontal_length < 1e-9 {
            DVec3::Y
        } else {
            DVec3::new(
                e_eval.cos() * sun_d.x / horizontal_length,
                e_eval.sin(),
                e_eval.cos() * sun_d.z / horizontal_length,
            )
        };
        let t_sun = tables
            .atmosphere
            .transmittance_to_space(OBSERVER, d_eval, 256);
        let sun_irradiance = (e_sun.as_dvec3() * t_sun * fraction).as_vec3();
        let omega = 2.0 * std::f64::consts::PI * (1.0 - SUN_ANGULAR_RADIUS_RAD.cos());
        let sun_disk_radiance = (e_sun.as_dvec3() * t_sun / omega).as_vec3();

        let lut = sky_view_table(tables, OBSERVER, sun_d, lut_elevation);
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
            eye: None,
        };
        // Ambient: integrate the sky's own radiance over the upper hemisphere (midpoint rule
        // in elevation and azimuth).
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
        sky.ambient_irradiance = irr.as_vec3();
        sky.ambient_radiance = (rad / std::f64::consts::TAU).as_vec3();
        sky
    }

    /// The sun's irradiance outside the atmosphere (what the air's in-scattering scales).
    pub fn solar_irradiance(&self) -> Vec3 {
        self.e_sun
    }

    /// Sky radiance seen in direction `dir` (without the sun disk).
    pub fn sky_radiance(&self, dir: Vec3) -> Vec3 {
        if self.model == SkyModel::Black {
            return Vec3::ZERO;
        }
        let el = crate::math::fast_asin(dir.y);
        self.lookup(&self.lut, dir, lut_v(el))
    }

    /// This sky with its background seen from an eye `altitude_m` above the planet (the
    /// sunlight and the ambient light stay the ground observer's: they light the ground).
    pub fn seen_from(&self, tables: &AtmosphereTables, altitude_m: f64) -> Sky {
        if self.model == SkyModel::Black {
            return self.clone();
        }
        let r = EARTH_RADIUS_M + altitude_m.max(0.0);
        let dip = (EARTH_RADIUS_M / r).clamp(-1.0, 1.0).acos();
        let observer = DVec3::new(0.0, r, 0.0);
        let lut = sky_view_table(tables, observer, self.sun_dir.as_dvec3(), |v| {
            eye_lut_elevation(v, dip)
        });
        let mut sky = self.clone();
        sky.eye = Some(std::sync::Arc::new(EyeSky {
            altitude_m,
            dip_rad: dip as f32,
            up: Vec3::Y,
            lut: std::sync::Arc::new(lut),
        }));
        sky
    }

    /// This sky with the eye's vertical `up` (unit): its background seen from an eye whose
    /// planet's normal is tilted from the world's Y, as it is away from the origin on a
    /// curved planet. The eye's table is shared.
    pub fn with_eye_up(&self, up: Vec3) -> Sky {
        let mut sky = self.clone();
        if let Some(eye) = &self.eye {
            sky.eye = Some(std::sync::Arc::new(EyeSky {
                up,
                ..(**eye).clone()
            }));
        }
        sky
    }

    /// The eye's table this sky's background comes from, if any.
    pub fn eye(&self) -> Option<&EyeSky> {
        self.eye.as_deref()
    }

    /// Sky radiance the camera sees in direction `dir` (without the sun disk): from the eye's
    /// altitude where [`Sky::seen_from`] built it, else [`Sky::sky_radiance`].
    pub fn view_radiance(&self, dir: Vec3) -> Vec3 {
        let Some(eye) = &self.eye else {
            return self.sky_radiance(dir);
        };
        let el = crate::math::fast_asin(dir.dot(eye.up).clamp(-1.0, 1.0));
        let v = eye_lut_v(el, eye.dip_rad);
        self.lookup(&eye.lut, dir, v)
    }

    /// Bilinear lookup of a sky-view table at `dir`'s azimuth and table row coordinate `v`.
    /// In f32 with polynomial arc tangents (error < 3e-6 rad, a ten-thousandth of a table
    /// cell): the table's resolution, not the lookup's precision, limits the result.
    fn lookup(&self, lut: &[Vec3], dir: Vec3, v: f32) -> Vec3 {
        use std::f32::consts::{PI, TAU};
        let az = crate::math::fast_atan2(dir.x, dir.z);
        // Angular distance from the sun's azimuth, in [0, π] (both azimuths are in [−π, π]).
        let mut rel = (az - self.sun_azimuth).abs();
        if rel > PI {
            rel = TAU - rel;
        }
        let u = rel / PI * (LUT_AZIMUTH - 1) as f32;
        let v = v * (LUT_ELEVATION - 1) as f32;
        let (u0, v0) = (
            u.floor().min((LUT_AZIMUTH - 2) as f32),
            v.floor().min((LUT_ELEVATION - 2) as f32),
        );
        let (fu, fv) = (u - u0, v - v0);
        let (u0, v0) = (u0.max(0.0) as usize, v0.max(0.0) as usize);
        let at = |a: usize, e: usize| lut[e * LUT_AZIMUTH + a];
        let l0 = at(u0, v0).lerp(at(u0 + 1, v0), fu);
        let l1 = at(u0, v0 + 1).lerp(at(u0 + 1, v0 + 1), fu);
        l0.lerp(l1, fv) * self.e_sun
    }

    /// Background radiance: the sky the camera sees plus the sun disk.
    pub fn background(&self, dir: Vec3) -> Vec3 {
        self.view_radiance(dir) + self.sun_disk(dir)
    }

    /// Whether `dir` is within `margin` (radians) of the sun disk's rim or inside it: where a
    /// pixel may see part of the disk.
    pub fn near_sun_disk(&self, dir: Vec3, margin: f32) -> bool {
        let radius = self.cos_sun_radius.clamp(-1.0, 1.0).acos();
        self.model != SkyModel::Black
            && dir.dot(self.sun_dir) > (radius + margin).min(std::f32::consts::PI).cos()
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
