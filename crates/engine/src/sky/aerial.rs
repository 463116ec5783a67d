//! Aerial perspective: the air between the eye and what it sees. A surface or a cloud at
//! distance `t` along a view ray is seen as `T_air(t) · L + S_air(t)`, where `T_air` is the
//! air's transmittance (per RGB channel) and `S_air` the sunlight and skylight the air
//! scatters toward the eye in front of it — the same atmosphere, the same single-scattering
//! source and the same multiple-scattering table as the sky.
//!
//! The table is the camera's frustum: view directions on a lattice of screen nodes every
//! [`AerialPerspective::tile_px`] pixels, and for each, `S` and `T` at [`SLICES`] + 1 view
//! depths `z_k = z_max (k / SLICES)²` (dense near the eye, where the surfaces are and the air
//! is densest along a climbing ray). A lookup interpolates the four nodes around the pixel
//! and the two slices around the depth; beyond `z_max` it holds the last slice.
//!
//! Positions map into the planet frame of [`atmosphere`](super::atmosphere) with the scene's
//! ground (y = 0) at the observer's altitude: the eye sits at `y + OBSERVER_ALTITUDE_M` above
//! the sphere, straight above the planet's centre.

use glam::{DVec3, Vec3, Vec4};
use rayon::prelude::*;

use super::atmosphere::{
    EARTH_RADIUS_M, OBSERVER_ALTITUDE_M, mie_phase, ray_sphere, rayleigh_phase,
};
use super::{AtmosphereTables, local_view};
use crate::camera::View;

/// Depth slices of the table.
pub const SLICES: usize = 32;
/// Integration steps per slice: one step (a midpoint rule over each slice) is within 0.5 %
/// of sixteen (`the_table_is_converged_in_its_steps`).
const STEPS_PER_SLICE: usize = 1;

/// The air's transmittance and in-scattering over the frustum of one view.
#[derive(Clone, Debug)]
pub struct AerialPerspective {
    /// Screen nodes per row and per column.
    cols: usize,
    rows: usize,
    /// Pixels between nodes.
    tile_px: f32,
    /// Its inverse.
    inv_tile: f32,
    /// The farthest view depth of the table (m).
    z_max: f32,
    /// Its inverse.
    inv_z_max: f32,
    /// Per node (row-major), `SLICES + 1` entries: the in-scattered radiance (linear RGB)
    /// and the transmittance per channel, in SIMD lanes (the fourth is unused).
    entries: Vec<[Vec4; 2]>,
}

/// What the air does to what lies at one depth: `seen = transmittance · L + inscatter`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AirSegment {
    /// Radiance the air scatters toward the eye in front of the point (linear RGB).
    pub inscatter: Vec3,
    /// Transmittance of the air in front of it, per channel.
    pub transmittance: Vec3,
}

impl AirSegment {
    /// No air.
    pub const CLEAR: AirSegment = AirSegment {
        inscatter: Vec3::ZERO,
        transmittance: Vec3::ONE,
    };

    /// A surface of radiance `l` seen through the air.
    #[inline]
    pub fn surface(&self, l: Vec3) -> Vec3 {
        self.transmittance * l + self.inscatter
    }

    /// A cloud seen through the air: its in-scattered radiance `l` and transmittance
    /// `t_cloud`. The air in front of the cloud scatters in what the cloud hides of the air
    /// behind it, `(1 − t_cloud) · S`; the background keeps its own air (the surface's
    /// segment, or the sky, whose radiance holds the whole ray's air).
    #[inline]
    pub fn cloud(&self, l: Vec3, t_cloud: f32) -> Vec3 {
        self.transmittance * l + self.inscatter * (1.0 - t_cloud)
    }
}

impl AerialPerspective {
    /// The table for `view`, with the sun of outside-atmosphere irradiance `e_sun` in the
    /// unit direction `to_sun`, out to view depth `z_max`, with nodes every `tile_px` pixels.
    pub fn new(
        tables: &AtmosphereTables,
        view: &View,
        to_sun: Vec3,
        e_sun: Vec3,
        z_max: f32,
        tile_px: f32,
    ) -> AerialPerspective {
        let tile_px = tile_px.max(1.0);
        let cols = (view.width as f32 / tile_px).ceil() as usize + 1;
        let rows = (view.height as f32 / tile_px).ceil() as usize + 1;
        let z_max = z_max.max(1.0);
        let eye = DVec3::new(
            0.0,
            EARTH_RADIUS_M + OBSERVER_ALTITUDE_M + f64::from(view.eye.y),
            0.0,
        );
        let sun = to_sun.as_dvec3().normalize_or(DVec3::Y);
        let e_sun = e_sun.as_dvec3();
        let nodes: Vec<(Vec<Vec3>, Vec<Vec3>)> = (0..rows * cols)
            .into_par_iter()
            .map(|k| {
                let (a, b) = (k % cols, k / cols);
                let depth_dir = view.depth_dir_at(a as f32 * tile_px, b as f32 * tile_px);
                march_node(
                    tables,
                    eye,
                    depth_dir.into(),
                    sun,
                    e_sun,
                    z_max,
                    STEPS_PER_SLICE,
                )
            })
            .collect();
        let mut entries = Vec::with_capacity(rows * cols * (SLICES + 1));
        for (s, t) in nodes {
            entries.extend(
                s.iter()
                    .zip(&t)
                    .map(|(s, t)| [s.extend(0.0), t.extend(0.0)]),
            );
        }
        AerialPerspective {
            cols,
            rows,
            tile_px,
            inv_tile: 1.0 / tile_px,
            z_max,
            inv_z_max: 1.0 / z_max,
            entries,
        }
    }

    /// Pixels between the table's nodes.
    pub fn tile_px(&self) -> f32 {
        self.tile_px
    }

    /// The farthest view depth of the table (m).
    pub fn z_max(&self) -> f32 {
        self.z_max
    }

    /// The air in front of the point at view depth `z` (m) seen through image position
    /// `(px, py)` (pixels, row 0 on top).
    pub fn at(&self, px: f32, py: f32, z: f32) -> AirSegment {
        if z.is_nan() || z <= 0.0 {
            return AirSegment::CLEAR;
        }
        let fx = (px * self.inv_tile).clamp(0.0, (self.cols - 1) as f32);
        let fy = (py * self.inv_tile).clamp(0.0, (self.rows - 1) as f32);
        let (a0, b0) = (
            (fx as usize).min(self.cols.saturating_sub(2)),
            (fy as usize).min(self.rows.saturating_sub(2)),
        );
        let (a1, b1) = ((a0 + 1).min(self.cols - 1), (b0 + 1).min(self.rows - 1));
        let (wx, wy) = (fx - a0 as f32, fy - b0 as f32);
        let u = (z * self.inv_z_max).min(1.0).sqrt() * SLICES as f32;
        let k0 = (u as usize).min(SLICES - 1);
        let wz = u - k0 as f32;
        let sample = |a: usize, b: usize| {
            let base = (b * self.cols + a) * (SLICES + 1) + k0;
            let (e0, e1) = (self.entries[base], self.entries[base + 1]);
            [e0[0].lerp(e1[0], wz), e0[1].lerp(e1[1], wz)]
        };
        let [s00, t00] = sample(a0, b0);
        let [s10, t10] = sample(a1, b0);
        let [s01, t01] = sample(a0, b1);
        let [s11, t11] = sample(a1, b1);
        AirSegment {
            inscatter: s00.lerp(s10, wx).lerp(s01.lerp(s11, wx), wy).truncate(),
            transmittance: t00.lerp(t10, wx).lerp(t01.lerp(t11, wx), wy).truncate(),
        }
    }

    /// The air in front of the world point `p_world` seen from `view`, where the table holds
    /// it exactly: in front of the eye and inside the table's screen nodes. `None` elsewhere
    /// (behind the eye, beyond the frame's sides), where [`AerialPerspective::at`] would
    /// clamp the direction.
    #[inline]
    pub fn at_point(&self, view: &View, p_world: Vec3) -> Option<AirSegment> {
        let p_view = view.to_view(p_world);
        if p_view.z.is_nan() || p_view.z <= 0.0 {
            return None;
        }
        let (px, py) = view.screen_from_clip(view.clip_from_view(p_view));
        let x_max = (self.cols - 1) as f32 * self.tile_px;
        let y_max = (self.rows - 1) as f32 * self.tile_px;
        ((0.0..=x_max).contains(&px) && (0.0..=y_max).contains(&py))
            .then(|| self.at(px, py, p_view.z))
    }

    /// Every surface pixel of a frame `width` pixels wide seen through the air: `color[k] =
    /// T · color[k] + S` where `inv_depth[k] > 0` (1 / view depth, at pixel centres).
    pub fn apply_to_surfaces(&self, width: usize, inv_depth: &[f32], color: &mut [Vec3]) {
        color
            .par_chunks_mut(width.max(1))
            .zip(inv_depth.par_chunks(width.max(1)))
            .enumerate()
            .for_each(|(j, (row, inv))| {
                let py = j as f32 + 0.5;
                for (i, (c, &w)) in row.iter_mut().zip(inv).enumerate() {
                    if w > 0.0 {
                        *c = self.at(i as f32 + 0.5, py, 1.0 / w).surface(*c);
                    }
                }
            });
    }

    /// The air in front of the point at distance `t` (m) along the unit view ray through
    /// image position `(px, py)` of `view`.
    pub fn along_ray(&self, view: &View, px: f32, py: f32, t: f32) -> AirSegment {
        let dir = view.depth_dir_at(px, py);
        self.at(px, py, t / dir.length())
    }
}

/// `S` and `T` at the slice depths along one node's ray; `depth_dir` has unit view depth.
fn march_node(
    tables: &AtmosphereTables,
    eye: DVec3,
    depth_dir: Vec3,
    sun: DVec3,
    e_sun: DVec3,
    z_max: f32,
    steps_per_slice: usize,
) -> (Vec<Vec3>, Vec<Vec3>) {
    let scale = f64::from(depth_dir.length());
    let d = depth_dir.as_dvec3() / scale;
    let c = d.dot(sun);
    let (pr, pm) = (rayleigh_phase(c), mie_phase(c));
    let (eye_up, eye_sun) = (eye.dot(d), eye.dot(sun));
    let mut s = Vec::with_capacity(SLICES + 1);
    let mut t_out = Vec::with_capacity(SLICES + 1);
    s.push(Vec3::ZERO);
    t_out.push(Vec3::ONE);
    let (mut radiance, mut optical_depth) = (DVec3::ZERO, DVec3::ZERO);
    // Nothing lies beyond the planet's surface: the air ends where the ray meets it.
    let t_ground = ray_sphere(eye, d, EARTH_RADIUS_M).unwrap_or(f64::INFINITY);
    let ray_at =
        |k: usize| (f64::from(z_max) * (k as f64 / SLICES as f64).powi(2) * scale).min(t_ground);
    for k in 0..SLICES {
        let (t0, t1) = (ray_at(k), ray_at(k + 1));
        let dt = (t1 - t0) / steps_per_slice as f64;
        for m in 0..steps_per_slice {
            let t = t0 + (m as f64 + 0.5) * dt;
            let r = (eye + d * t).length();
            let h = (r - EARTH_RADIUS_M).max(0.0);
            let coeff = tables.atmosphere.at_altitude(h);
            let t_view = (-(optical_depth + coeff.extinction * (0.5 * dt))).exp();
            optical_depth += coeff.extinction * dt;
            let mu_sun = (eye_sun + t * c) / r;
            let view_up = (eye_up + t) / r;
            let source = tables.single_scattering(r, mu_sun, &coeff, pr, pm)
                + tables
                    .multiple
                    .in_scattering(&coeff, h, mu_sun, local_view(view_up, c, mu_sun));
            radiance += t_view * source * dt;
        }
        s.push((radiance * e_sun).as_vec3());
        t_out.push((-optical_depth).exp().as_vec3());
    }
    (s, t_out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;
    use crate::sky::Sky;

    fn tables() -> AtmosphereTables {
        AtmosphereTables::new(1.0)
    }

    fn view(pitch_deg: f64, pivot_y: f64) -> View {
        let mut cam = Scene::default().camera;
        cam.pitch_deg = pitch_deg;
        cam.pivot = [0.0, pivot_y, 0.0];
        View::new(&cam, 64, 48)
    }

    /// At zero depth the air does nothing; with depth the transmittance falls and the
    /// in-scattering grows, in every channel, blue fastest (Rayleigh ∝ λ⁻⁴).
    #[test]
    fn air_thickens_with_depth() {
        let sun = Scene::default().sun;
        let v = view(0.0, 800.0);
        let ap =
            AerialPerspective::new(&tables(), &v, sun.dir_to_sun(), sun.irradiance(), 80e3, 8.0);
        assert_eq!(ap.at(30.0, 30.0, 0.0), AirSegment::CLEAR);
        // A ray 4° above the horizontal.
        let mut last = AirSegment::CLEAR;
        for k in 1..=40 {
            let a = ap.at(30.0, 20.0, k as f32 * 2000.0);
            for c in 0..3 {
                assert!(a.transmittance[c] < last.transmittance[c] + 1e-7, "{k}");
                assert!(a.inscatter[c] > last.inscatter[c] - 1e-7, "{k}");
            }
            last = a;
        }
        assert!(
            last.transmittance.z < last.transmittance.y
                && last.transmittance.y < last.transmittance.x
        );
        assert!(
            last.transmittance.z < 0.5 && last.transmittance.x > 0.5,
            "{last:?}"
        );
    }

    /// A horizontal ray at the ground: over a few kilometres the air's density hardly
    /// changes, so `T = e^{−σ_t t}` with the ground's extinction (curvature lifts the ray by
    /// t²/2R: a metre at 4 km).
    #[test]
    fn horizontal_transmittance_is_beer_lambert() {
        let tables = tables();
        // Pitch 0 from a pivot at y = 0: the centre row looks horizontally from the eye's
        // height; put the eye at the ground.
        let mut cam = Scene::default().camera;
        cam.pitch_deg = 0.0;
        cam.pivot = [0.0, 0.0, 0.0];
        let v = View::new(&cam, 64, 48);
        let sun = Scene::default().sun;
        let ap =
            AerialPerspective::new(&tables, &v, sun.dir_to_sun(), sun.irradiance(), 4000.0, 8.0);
        let sigma = tables
            .atmosphere
            .at_altitude(OBSERVER_ALTITUDE_M)
            .extinction;
        for t in [500.0f32, 2000.0, 4000.0] {
            let a = ap.at(32.0, 24.0, t);
            let want = (-sigma * f64::from(t)).exp();
            for c in 0..3 {
                let rel = (f64::from(a.transmittance[c]) - want[c]).abs() / want[c];
                assert!(rel < 2e-3, "t {t}: {} vs {}", a.transmittance[c], want[c]);
            }
        }
    }

    /// Out to the top of the atmosphere, the air seen from the ground is the sky: an upward
    /// ray's in-scattering equals the sky-view table's radiance in that direction.
    #[test]
    fn the_whole_ray_of_air_is_the_sky() {
        let tables = tables();
        for (zenith, az) in [(45.0, 120.0), (80.0, 10.0), (20.0, 300.0)] {
            let mut sun = Scene::default().sun;
            sun.zenith_deg = zenith;
            sun.azimuth_deg = az;
            let sky = Sky::with_tables(&sun, crate::scene::SkyModel::Atmosphere, &tables);
            // Eye at the ground looking 25° up.
            let mut cam = Scene::default().camera;
            cam.pitch_deg = -25.0;
            cam.pivot = [0.0, 0.0, 0.0];
            cam.distance = 1.0;
            let v = View::new(&cam, 64, 48);
            let ap = AerialPerspective::new(&tables, &v, sky.sun_dir, sun.irradiance(), 600e3, 8.0);
            let (px, py) = (32.0, 24.0);
            let a = ap.at(px, py, 600e3);
            let sky_l = sky.sky_radiance(v.ray_at(px, py).dir);
            let rel = (a.inscatter - sky_l).length() / sky_l.length();
            assert!(
                rel < 0.03,
                "zenith {zenith}: air {:?} vs sky {sky_l:?}",
                a.inscatter
            );
            assert!(a.transmittance.max_element() < 0.95);
        }
    }

    /// One midpoint step per slice integrates the air as sixteen do, to 0.5 %: the air's
    /// density changes over kilometres, and the slices near the eye are short.
    #[test]
    fn the_table_is_converged_in_its_steps() {
        let tables = tables();
        let sun = Scene::default().sun;
        let eye = DVec3::new(0.0, EARTH_RADIUS_M + OBSERVER_ALTITUDE_M + 6800.0, 0.0);
        for (dir, z_max) in [
            (Vec3::new(0.3, -0.35, -0.88), 30e3),
            (Vec3::new(0.0, 0.05, 1.0), 150e3),
            (Vec3::new(-0.7, -0.02, 0.7), 300e3),
        ] {
            let run = |steps| {
                march_node(
                    &tables,
                    eye,
                    dir.normalize(),
                    sun.dir_to_sun().as_dvec3(),
                    sun.irradiance().as_dvec3(),
                    z_max,
                    steps,
                )
            };
            let ((s1, t1), (s16, t16)) = (run(1), run(16));
            for k in [4, 12, SLICES] {
                let ds = (s1[k] - s16[k]).length() / s16[k].length();
                let dt = (t1[k] - t16[k]).abs().max_element();
                assert!(ds < 5e-3 && dt < 2e-3, "{dir} slice {k}: {ds} {dt}");
            }
        }
    }

    /// Nodes 1.3° apart (24 pixels of a 900-row frame at the default field of view, the
    /// frames' spacing) give within 1 % of nodes 6 × closer: the air varies smoothly across
    /// the screen, the sun's forward-scattering peak included.
    #[test]
    fn lookups_between_nodes_interpolate_smoothly() {
        let tables = tables();
        // The default view, and a low camera facing a sun 10° up (in the frame's middle).
        let default = Scene::default();
        let mut facing = default.clone();
        facing.camera.yaw_deg = 180.0;
        facing.camera.pitch_deg = 0.0;
        facing.camera.pivot = [0.0, 300.0, 0.0];
        facing.sun.azimuth_deg = 0.0;
        facing.sun.zenith_deg = 80.0;
        for scene in [default, facing] {
            let v = View::new(&scene.camera, 264, 225);
            let (to_sun, e_sun) = (scene.sun.dir_to_sun(), scene.sun.irradiance());
            let at = |tile| AerialPerspective::new(&tables, &v, to_sun, e_sun, 40e3, tile);
            let (coarse, fine) = (at(6.0), at(1.0));
            for (px, py, z) in [
                (5.0, 7.0, 9000.0),
                (140.0, 100.0, 25000.0),
                (263.0, 224.0, 3000.0),
                (77.5, 150.5, 16000.0),
                (200.5, 60.5, 39000.0),
                (132.5, 83.5, 20000.0),
            ] {
                let (a, b) = (coarse.at(px, py, z), fine.at(px, py, z));
                let ds = (a.inscatter - b.inscatter).length() / b.inscatter.length();
                let dt = (a.transmittance - b.transmittance).length() / b.transmittance.length();
                assert!(ds < 0.01 && dt < 0.01, "({px}, {py}, {z}): {ds} {dt}");
            }
        }
    }
}
