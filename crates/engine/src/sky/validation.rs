//! The sky's tables against the brute-force reference ([`super::reference`]): sky radiance
//! in a fixed set of directions and the irradiance on a horizontal surface, for a few sun
//! zenith angles. Written by `cloudscape study --sky-paths` and checked by the tests.

use std::time::Instant;

use glam::DVec3;
use serde::Serialize;

use super::reference::SkyReference;
use super::{AtmosphereTables, Orders, Sky};
use crate::scene::{Scene, SkyModel};

/// One quantity compared.
#[derive(Clone, Debug, Serialize)]
pub struct SkyCheck {
    /// Sun zenith angle (°).
    pub sun_zenith_deg: f64,
    /// `"radiance"` (one direction) or `"irradiance"` (horizontal surface, sky only).
    pub quantity: &'static str,
    /// View elevation (°), for radiance.
    pub elevation_deg: f64,
    /// View azimuth from the sun's (°), for radiance.
    pub azimuth_from_sun_deg: f64,
    /// The reference, per unit sun irradiance, RGB.
    pub reference: [f64; 3],
    /// The reference's standard error relative to it (largest channel).
    pub reference_noise_rel: f64,
    /// The sky's relative error per channel (what the renderer uses).
    pub error: [f64; 3],
    /// The same for single scattering alone, with the ambient doubled as before multiple
    /// scattering was modelled (for comparison).
    pub single_error: [f64; 3],
}

impl SkyCheck {
    /// The largest channel error, in absolute value.
    pub fn worst(&self) -> f64 {
        self.error.iter().fold(0.0f64, |m, e| m.max(e.abs()))
    }

    /// The error of the luminance (Rec. 709 weights).
    pub fn luminance_error(&self) -> f64 {
        luminance_error(self.reference, self.error)
    }

    /// The same for single scattering.
    pub fn single_luminance_error(&self) -> f64 {
        luminance_error(self.reference, self.single_error)
    }
}

/// The whole comparison.
#[derive(Clone, Debug, Serialize)]
pub struct SkyValidation {
    /// `sky.haze`.
    pub haze: f64,
    /// Reference paths per channel and quantity.
    pub paths: u32,
    /// Every comparison.
    pub checks: Vec<SkyCheck>,
    /// Building the haze's tables (transmittance, multiple scattering), median (ms).
    pub tables_ms: f64,
    /// A sun change: the sky-view table and the ambient, median (ms).
    pub sun_change_ms: f64,
}

/// The sun zenith angles of the comparison (°).
pub const ZENITHS_DEG: [f64; 3] = [0.0, 60.0, 85.0];

/// The view directions (elevation, azimuth from the sun), degrees.
pub const DIRECTIONS_DEG: [(f64, f64); 8] = [
    (90.0, 0.0),
    (45.0, 180.0),
    (45.0, 90.0),
    (30.0, 0.0),
    (10.0, 180.0),
    (10.0, 90.0),
    (10.0, 30.0),
    (2.0, 180.0),
];

fn luminance_error(reference: [f64; 3], error: [f64; 3]) -> f64 {
    const W: [f64; 3] = [0.2126, 0.7152, 0.0722];
    let lum: f64 = (0..3).map(|c| W[c] * reference[c]).sum();
    (0..3).map(|c| W[c] * reference[c] * error[c]).sum::<f64>() / lum
}

fn relative(got: DVec3, reference: DVec3) -> [f64; 3] {
    ((got - reference) / reference).to_array()
}

/// Compares the sky of `haze` with the reference at `zeniths` (°) in `directions`, with
/// `paths` reference paths per channel and quantity.
pub fn validate_sky(
    haze: f64,
    zeniths: &[f64],
    directions: &[(f64, f64)],
    paths: u32,
) -> SkyValidation {
    let time = |f: &mut dyn FnMut()| {
        let mut ms: Vec<f64> = (0..5)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        ms[2]
    };
    let tables_ms = time(&mut || drop(AtmosphereTables::new(haze)));
    let tables = AtmosphereTables::new(haze);
    let mut sun = Scene::default().sun;
    sun.azimuth_deg = 0.0;
    sun.intensity = 1.0;
    sun.zenith_deg = 60.0;
    let sun_change_ms = time(&mut || drop(Sky::with_tables(&sun, SkyModel::Atmosphere, &tables)));
    let mut checks = Vec::new();
    for (iz, &zenith) in zeniths.iter().enumerate() {
        sun.zenith_deg = zenith;
        let sky = Sky::with_tables(&sun, SkyModel::Atmosphere, &tables);
        let e_sun = sky.e_sun.as_dvec3();
        let to_sun = sky.sun_dir.as_dvec3();
        let reference = SkyReference::new(tables.atmosphere, to_sun);
        let seed = 1000 * iz as u64;
        for (k, &(el, az)) in directions.iter().enumerate() {
            let (el_r, az_r) = (el.to_radians(), (az + sun.azimuth_deg).to_radians());
            let d = DVec3::new(el_r.cos() * az_r.sin(), el_r.sin(), el_r.cos() * az_r.cos());
            let r = reference.radiance(d, paths, seed + k as u64);
            let got = sky.sky_radiance(d.as_vec3()).as_dvec3() / e_sun;
            let single = tables.scattered_radiance(d, to_sun, Orders::Single);
            checks.push(SkyCheck {
                sun_zenith_deg: zenith,
                quantity: "radiance",
                elevation_deg: el,
                azimuth_from_sun_deg: az,
                reference: r.mean.to_array(),
                reference_noise_rel: (r.std_error / r.mean).max_element(),
                error: relative(got, r.mean),
                single_error: relative(single, r.mean),
            });
        }
        let r = reference.horizontal_irradiance(paths, seed + 999);
        let got = sky.ambient_irradiance.as_dvec3() / e_sun;
        let single = single_irradiance(&tables, to_sun) * 2.0;
        checks.push(SkyCheck {
            sun_zenith_deg: zenith,
            quantity: "irradiance",
            elevation_deg: 90.0,
            azimuth_from_sun_deg: 0.0,
            reference: r.mean.to_array(),
            reference_noise_rel: (r.std_error / r.mean).max_element(),
            error: relative(got, r.mean),
            single_error: relative(single, r.mean),
        });
    }
    SkyValidation {
        haze,
        paths,
        checks,
        tables_ms,
        sun_change_ms,
    }
}

/// Horizontal irradiance of single scattering alone (midpoint rule over the hemisphere).
fn single_irradiance(tables: &AtmosphereTables, to_sun: DVec3) -> DVec3 {
    use std::f64::consts::{FRAC_PI_2, TAU};
    let (ne, na) = (32, 64);
    let mut irr = DVec3::ZERO;
    for ie in 0..ne {
        let el = (ie as f64 + 0.5) / ne as f64 * FRAC_PI_2;
        for ia in 0..na {
            let az = (ia as f64 + 0.5) / na as f64 * TAU;
            let d = DVec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
            let l = tables.scattered_radiance(d, to_sun, Orders::Single);
            irr += l * el.sin() * el.cos() * (FRAC_PI_2 / ne as f64) * (TAU / na as f64);
        }
    }
    irr
}

/// The comparison as a Markdown table.
pub fn markdown(v: &SkyValidation) -> String {
    let mut s = format!(
        "Sky against the brute-force reference (haze {}, {} paths per channel; errors in %, \
         luminance and R / G / B):\n\n\
         | sun zenith | quantity | elevation | azimuth from sun | reference noise | error (lum.) | error R / G / B | single scattering, ambient ×2 (lum.) |\n\
         |---:|---|---:|---:|---:|---:|---|---:|\n",
        v.haze, v.paths
    );
    let pct = |e: [f64; 3]| {
        format!(
            "{:+.1} / {:+.1} / {:+.1}",
            e[0] * 100.0,
            e[1] * 100.0,
            e[2] * 100.0
        )
    };
    for c in &v.checks {
        let (el, az) = if c.quantity == "irradiance" {
            ("—".to_string(), "—".to_string())
        } else {
            (
                format!("{}°", c.elevation_deg),
                format!("{}°", c.azimuth_from_sun_deg),
            )
        };
        s += &format!(
            "| {}° | {} | {} | {} | {:.2} % | {:+.1} | {} | {:+.1} |\n",
            c.sun_zenith_deg,
            c.quantity,
            el,
            az,
            c.reference_noise_rel * 100.0,
            c.luminance_error() * 100.0,
            pct(c.error),
            c.single_luminance_error() * 100.0
        );
    }
    s += &format!(
        "\nTables per haze: {:.1} ms; per sun change: {:.1} ms (medians of 5).\n",
        v.tables_ms, v.sun_change_ms
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tables against the reference, in bounds set by the measured errors plus the
    /// reference's noise (20 000 paths: about 0.6 %): overhead and mid-sky within 3 %,
    /// the low sky (10° and less) within 7 %, the horizontal irradiance within 3.5 %; and in
    /// every check closer to the reference than single scattering.
    #[test]
    fn sky_matches_the_brute_force_reference() {
        let dirs = [(90.0, 0.0), (45.0, 90.0), (10.0, 180.0), (2.0, 180.0)];
        let v = validate_sky(1.0, &ZENITHS_DEG, &dirs, 20_000);
        for c in &v.checks {
            let bound = match (c.quantity, c.elevation_deg) {
                ("irradiance", _) => 0.03,
                (_, el) if el > 20.0 => 0.02,
                _ => 0.05,
            };
            assert!(c.luminance_error().abs() < bound, "{c:?}");
            assert!(
                c.luminance_error().abs() < c.single_luminance_error().abs(),
                "{c:?}"
            );
        }
    }

    /// Single scattering of the sky-view march against the reference limited to one
    /// scattering: the march's quadrature and the transmittance table agree per channel within
    /// 0.5 % plus three times the reference's noise (0.3–1 %).
    #[test]
    fn single_scattering_matches_the_reference_of_one_order() {
        let tables = AtmosphereTables::new(1.0);
        for zenith in ZENITHS_DEG {
            let z = f64::to_radians(zenith);
            let to_sun = DVec3::new(z.sin(), z.cos(), 0.0);
            let reference = SkyReference::new(tables.atmosphere, to_sun).with_orders(1);
            for (el, az) in [(90.0f64, 0.0f64), (30.0, 0.0), (10.0, 180.0), (2.0, 90.0)] {
                let (el, az) = (el.to_radians(), az.to_radians());
                let d = DVec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
                let d = DVec3::new(d.z, d.y, d.x);
                let r = reference.radiance(d, 40_000, 5);
                let got = tables.scattered_radiance(d, to_sun, Orders::Single);
                let err = relative(got, r.mean);
                let noise = (r.std_error / r.mean).max_element();
                assert!(noise < 0.015, "{noise}");
                assert!(
                    err.iter().all(|e| e.abs() < 0.005 + 3.0 * noise),
                    "z {zenith} {d}: {err:?} (noise {noise})"
                );
            }
        }
    }
}
