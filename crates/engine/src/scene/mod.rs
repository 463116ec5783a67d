//! The scene: everything a picture depends on, as validated plain data.
//!
//! A [`Scene`] is built once at the edge — from a TOML file ([`parse`](crate::scene::parse)),
//! from `--set KEY=VALUE` overrides, or from viewer commands — and every value in it has passed
//! the range check of its key in the [`params`](mod@crate::scene::params) registry, so the
//! renderer never sees a NaN or an out-of-range number ("parse, don't validate"). The registry is the one place that names the keys, their units,
//! ranges and defaults; the README's scene reference is generated from it.
//!
//! Conventions (stated once, pinned by tests in `camera` and `sun`):
//! - World space is right-handed, **Y up, metres**.
//! - The direction *to* the sun is `(sin z · sin a, cos z, sin z · cos a)` for zenith `z` and
//!   azimuth `a`: azimuth 0 lies toward +Z, 90 toward +X.
//! - The wind blows *toward* `wind_dir_deg`, measured like the sun's azimuth.

pub mod embed;
pub mod params;
pub mod parse;

use glam::{DVec3, Vec3};

pub use crate::volume::vdb::GridUp;
pub use params::{ParamSpec, ParamValue, params};
pub use parse::{SceneError, parse_scene, scene_to_toml};

/// The bundled default scene, embedded in the binary (also at `assets/scenes/default.toml`).
pub const DEFAULT_SCENE_TOML: &str = include_str!("../../../../assets/scenes/default.toml");

/// The named quality presets of the viewer's Render panel and of `--quality`: name,
/// `render.view_steps`, `render.light_steps`.
pub const QUALITY_PRESETS: &[(&str, u32, u32)] = &[
    ("Low", 24, 6),
    ("Medium", 32, 8),
    ("High", 128, 12),
    ("Ultra", 256, 16),
];

/// Default of `render.adaptive_tolerance`.
pub const DEFAULT_ADAPTIVE_TOLERANCE: f64 = 0.15;

/// The presets shipped in `assets/scenes/` (embedded): display name and TOML.
pub const PRESETS: &[(&str, &str)] = &[
    ("Fair-weather cumulus (default)", DEFAULT_SCENE_TOML),
    (
        "Overcast",
        include_str!("../../../../assets/scenes/overcast.toml"),
    ),
    (
        "Sunset",
        include_str!("../../../../assets/scenes/sunset.toml"),
    ),
    (
        "Towering cumulus, low sun behind",
        include_str!("../../../../assets/scenes/towering.toml"),
    ),
    (
        "Alpine valley: rock, snow, lakes",
        include_str!("../../../../assets/scenes/alpine.toml"),
    ),
    (
        "To the horizon: levels of detail, curved planet",
        HORIZON_SCENE_TOML,
    ),
    ("The 12 km patch (the original design)", PATCH_SCENE_TOML),
];

/// The `horizon` preset (`assets/scenes/horizon.toml`): terrain and clouds to the horizon.
pub const HORIZON_SCENE_TOML: &str = include_str!("../../../../assets/scenes/horizon.toml");

/// The `patch` preset (`assets/scenes/patch.toml`): the default scene's clouds and ground kept
/// to their 12 km boxes, as the original design drew them.
pub const PATCH_SCENE_TOML: &str = include_str!("../../../../assets/scenes/patch.toml");

/// Default `render.spp`.
pub const DEFAULT_SPP: u32 = 64;
/// Default `render.max_bounces`: a sample of a cloud of optical depth 100 (albedo 1, g = 0.85)
/// that crosses it by diffusion scatters about (τ(1 − g))² / (1 − g) ≈ 1500 times; Russian
/// roulette ends nearly every path long before this bound, which exists so that no path runs
/// forever.
pub const DEFAULT_MAX_BOUNCES: u32 = 100_000;

/// Which cloud integrator renders the cloud pass (`render.integrator`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Integrator {
    /// The original design's marcher (named `seed` in scene files and on the command line, as
    /// the method the project grew from): equal steps, a Riemann sum, an equal-step light march
    /// at every sample.
    EqualSteps,
    /// Converged deterministic ground truth: fine steps bounded by local optical depth.
    Reference,
    /// The default: analytic steps, empty-space skipping, precomputed sun optical depth.
    Fast,
    /// The unbiased volumetric path tracer: every scattering order, the sky and the terrain as
    /// lights and reflectors, `render.spp` samples per pixel.
    Path,
}

impl Integrator {
    /// The names scene files and the command line accept.
    pub const NAMES: &'static [&'static str] = &["fast", "seed", "reference", "path"];
    /// The integrator's name in scene files.
    pub fn as_str(self) -> &'static str {
        match self {
            Integrator::EqualSteps => "seed",
            Integrator::Reference => "reference",
            Integrator::Fast => "fast",
            Integrator::Path => "path",
        }
    }
    /// The integrator of a scene-file name.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "seed" => Some(Integrator::EqualSteps),
            "reference" => Some(Integrator::Reference),
            "fast" => Some(Integrator::Fast),
            "path" => Some(Integrator::Path),
            _ => None,
        }
    }
}

/// How the cloud layer's extinction is defined (`clouds.shape`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CloudShape {
    /// Procedural cumulus from baked tileable Worley textures, shaped by coverage.
    Worley,
    /// The whole box is a homogeneous medium of extinction `clouds.density`.
    Uniform,
    /// A static σt grid read from the `.vol` or `.vdb` file `clouds.grid`.
    Grid,
}

impl CloudShape {
    /// The names scene files accept.
    pub const NAMES: &'static [&'static str] = &["worley", "uniform", "grid"];
    /// The shape's scene-file name.
    pub fn as_str(self) -> &'static str {
        match self {
            CloudShape::Worley => "worley",
            CloudShape::Uniform => "uniform",
            CloudShape::Grid => "grid",
        }
    }
    /// The shape of a scene-file name.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "worley" => Some(CloudShape::Worley),
            "uniform" => Some(CloudShape::Uniform),
            "grid" => Some(CloudShape::Grid),
            _ => None,
        }
    }
}

/// The background and ambient light model (`sky.model`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SkyModel {
    /// Black background, no ambient light, sunlight not attenuated (verification).
    Black,
    /// Single-scattering Rayleigh + Mie + ozone atmosphere, precomputed per sun position.
    Atmosphere,
}

impl SkyModel {
    /// The names scene files accept.
    pub const NAMES: &'static [&'static str] = &["atmosphere", "black"];
    /// The model's scene-file name.
    pub fn as_str(self) -> &'static str {
        match self {
            SkyModel::Black => "black",
            SkyModel::Atmosphere => "atmosphere",
        }
    }
    /// The model of a scene-file name.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "black" => Some(SkyModel::Black),
            "atmosphere" => Some(SkyModel::Atmosphere),
            _ => None,
        }
    }
}

/// `[render]`: image size, integrator and its quality knobs, animation time, exposure.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    /// `render.width` (its range and meaning: the key table, `cloudscape keys`).
    pub width: u32,
    /// `render.height` (its range and meaning: the key table, `cloudscape keys`).
    pub height: u32,
    /// `render.integrator` (its range and meaning: the key table, `cloudscape keys`).
    pub integrator: Integrator,
    /// `render.view_steps` (its range and meaning: the key table, `cloudscape keys`).
    pub view_steps: u32,
    /// `render.light_steps` (its range and meaning: the key table, `cloudscape keys`).
    pub light_steps: u32,
    /// Seconds of cloud drift.
    pub time: f64,
    /// Linear exposure multiplier applied before the tone map.
    pub exposure: f64,
    /// Debug switch: `false` turns off every exact skip (empty-space skipping, pass culling)
    /// to verify that skipping does not change the picture.
    pub skip_empty: bool,
    /// Temporal reuse between interactive previews (`render.temporal_reuse`).
    pub temporal_reuse: bool,
    /// Adaptive pixel sampling of the clouds (`render.adaptive_tolerance`): the largest
    /// relative difference between marched neighbours across which a pixel is interpolated
    /// instead of marched; 0 marches every pixel.
    pub adaptive_tolerance: f64,
    /// `render.antialias`: full-quality frames average 4 × 4 sub-samples at the terrain's
    /// geometric edges (see [`crate::raster::EdgeSamples`]).
    pub antialias: bool,
    /// `render.spp`: samples per pixel of the `path` integrator.
    pub spp: u32,
    /// `render.max_bounces`: the most scattering events of one `path` sample.
    pub max_bounces: u32,
    /// `render.sample_seed`: selects the `path` integrator's random streams.
    pub sample_seed: u32,
}

/// `[camera]`: the orbit camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSettings {
    /// `camera.pivot` (its range and meaning: the key table, `cloudscape keys`).
    pub pivot: [f64; 3],
    /// `camera.distance` (its range and meaning: the key table, `cloudscape keys`).
    pub distance: f64,
    /// `camera.yaw_deg` (its range and meaning: the key table, `cloudscape keys`).
    pub yaw_deg: f64,
    /// `camera.pitch_deg` (its range and meaning: the key table, `cloudscape keys`).
    pub pitch_deg: f64,
    /// `camera.fov_y_deg` (its range and meaning: the key table, `cloudscape keys`).
    pub fov_y_deg: f64,
}

/// `[sun]`: a directional light.
#[derive(Clone, Debug, PartialEq)]
pub struct Sun {
    /// `sun.azimuth_deg` (its range and meaning: the key table, `cloudscape keys`).
    pub azimuth_deg: f64,
    /// `sun.zenith_deg` (its range and meaning: the key table, `cloudscape keys`).
    pub zenith_deg: f64,
    /// Irradiance on a surface facing the sun, outside the atmosphere (linear units).
    pub intensity: f64,
    /// `sun.color` (its range and meaning: the key table, `cloudscape keys`).
    pub color: [f64; 3],
}

impl Sun {
    /// Unit vector pointing from the scene toward the sun.
    pub fn dir_to_sun(&self) -> Vec3 {
        let (z, a) = (self.zenith_deg.to_radians(), self.azimuth_deg.to_radians());
        DVec3::new(z.sin() * a.sin(), z.cos(), z.sin() * a.cos())
            .normalize()
            .as_vec3()
    }
    /// `intensity × color`: the irradiance before any atmospheric attenuation.
    pub fn irradiance(&self) -> Vec3 {
        DVec3::from_array(self.color).as_vec3() * self.intensity as f32
    }
}

/// `[clouds]`: the cloud layer.
#[derive(Clone, Debug, PartialEq)]
pub struct Clouds {
    /// `clouds.enabled` (its range and meaning: the key table, `cloudscape keys`).
    pub enabled: bool,
    /// `clouds.shape` (its range and meaning: the key table, `cloudscape keys`).
    pub shape: CloudShape,
    /// `clouds.altitude` (its range and meaning: the key table, `cloudscape keys`).
    pub altitude: f64,
    /// `clouds.thickness` (its range and meaning: the key table, `cloudscape keys`).
    pub thickness: f64,
    /// `clouds.extent` (its range and meaning: the key table, `cloudscape keys`).
    pub extent: f64,
    /// `clouds.horizon` (its range and meaning: the key table, `cloudscape keys`).
    pub horizon: bool,
    /// `clouds.weather` (its range and meaning: the key table, `cloudscape keys`).
    pub weather: f64,
    /// `clouds.coverage` (its range and meaning: the key table, `cloudscape keys`).
    pub coverage: f64,
    /// Extinction coefficient σt (1/m) at full noise density.
    pub density: f64,
    /// `clouds.albedo` (its range and meaning: the key table, `cloudscape keys`).
    pub albedo: f64,
    /// `clouds.phase_g` (its range and meaning: the key table, `cloudscape keys`).
    pub phase_g: f64,
    /// `clouds.wind_speed` (its range and meaning: the key table, `cloudscape keys`).
    pub wind_speed: f64,
    /// `clouds.wind_dir_deg` (its range and meaning: the key table, `cloudscape keys`).
    pub wind_dir_deg: f64,
    /// `clouds.ambient` (its range and meaning: the key table, `cloudscape keys`).
    pub ambient: f64,
    /// `clouds.multiscatter` (its range and meaning: the key table, `cloudscape keys`).
    pub multiscatter: bool,
    /// `clouds.multiscatter_photons`: photons traced from the sun for the scattered light.
    pub multiscatter_photons: u32,
    /// `clouds.powder` (its range and meaning: the key table, `cloudscape keys`).
    pub powder: bool,
    /// `clouds.seed` (its range and meaning: the key table, `cloudscape keys`).
    pub seed: u32,
    /// World period (m) of the base-shape noise texture; the detail texture tiles 5.3× faster.
    pub noise_scale: f64,
    /// How strongly the detail noise erodes the base shape's edges (0–1).
    pub detail: f64,
    /// The `.vol` or `.vdb` file of `shape = grid` ("" = none).
    pub grid: String,
    /// `clouds.grid_scale_m`: metres per unit of a `.vdb` file's world space.
    pub grid_scale_m: f64,
    /// `clouds.grid_up`: the up axis of a `.vdb` file.
    pub grid_up: GridUp,
    /// `clouds.grid_density_scale`: σt (1/m) per unit of the grid file's values.
    pub grid_density_scale: f64,
}

/// `clouds.multiscatter_photons` by default: the default scene's clouds within about 15 % of the
/// path tracer over cloud pixels (docs/validation-multiple-scattering.md).
pub const DEFAULT_MULTISCATTER_PHOTONS: u32 = 200_000;

impl Clouds {
    /// World-space bounds of the cloud layer box.
    pub fn box_min(&self) -> Vec3 {
        let h = (self.extent * 0.5) as f32;
        Vec3::new(-h, self.altitude as f32, -h)
    }
    /// Upper corner of the cloud layer box.
    pub fn box_max(&self) -> Vec3 {
        let h = (self.extent * 0.5) as f32;
        Vec3::new(h, (self.altitude + self.thickness) as f32, h)
    }
    /// Wind velocity (m/s) in world space, horizontal.
    pub fn wind_velocity(&self) -> DVec3 {
        let a = self.wind_dir_deg.to_radians();
        DVec3::new(a.sin(), 0.0, a.cos()) * self.wind_speed
    }
}

/// `[terrain]`: the heightmap patch.
#[derive(Clone, Debug, PartialEq)]
pub struct Terrain {
    /// `terrain.enabled` (its range and meaning: the key table, `cloudscape keys`).
    pub enabled: bool,
    /// `terrain.seed` (its range and meaning: the key table, `cloudscape keys`).
    pub seed: u32,
    /// `terrain.extent` (its range and meaning: the key table, `cloudscape keys`).
    pub extent: f64,
    /// Quads per side of the triangle grid.
    pub resolution: u32,
    /// Peak-to-valley height of the relief (m).
    pub relief: f64,
    /// Base frequency of the Perlin fBm (cycles per metre).
    pub frequency: f64,
    /// `terrain.octaves` (its range and meaning: the key table, `cloudscape keys`).
    pub octaves: u32,
    /// `terrain.color` (its range and meaning: the key table, `cloudscape keys`).
    pub color: [f64; 3],
    /// Diffuse reflectance k_d; the surface albedo is `diffuse × color`.
    pub diffuse: f64,
    /// `terrain.heightmap`: a PNG or GeoTIFF file, or "" for the Perlin noise.
    pub heightmap: String,
    /// `terrain.heightmap_extent_m` (0 = `extent`).
    pub heightmap_extent_m: f64,
    /// `terrain.height_scale_m` (0 = automatic).
    pub height_scale_m: f64,
    /// `terrain.rock_color`: the colour of steep slopes.
    pub rock_color: [f64; 3],
    /// `terrain.rock_slope_deg`: the slope (°) at which grass turns to rock.
    pub rock_slope_deg: f64,
    /// `terrain.snow_color`: the colour above the snow line.
    pub snow_color: [f64; 3],
    /// `terrain.snow_line_m`: the height (m) above which gentle slopes are snow.
    pub snow_line_m: f64,
    /// `terrain.water`: flood the ground below `sea_level_m` with a flat water surface.
    pub water: bool,
    /// `terrain.water_color`: the colour of the water surface.
    pub water_color: [f64; 3],
    /// `terrain.sea_level_m`: with `water`, the ground below it is flattened into a water
    /// surface.
    pub sea_level_m: f64,
    /// `terrain.lod`: the terrain to the horizon, in levels of detail around the camera.
    pub lod: bool,
    /// `terrain.planet_radius_m`: the planet the horizon terrain bends with (0 = flat).
    pub planet_radius_m: f64,
}

/// `[sky]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Sky {
    /// `sky.model` (its range and meaning: the key table, `cloudscape keys`).
    pub model: SkyModel,
    /// Multiplier of the aerosol (Mie) density: 1 = clear day, larger = hazier.
    pub haze: f64,
    /// `sky.aerial_perspective`: the air between the eye and the terrain and clouds.
    pub aerial_perspective: bool,
}

/// A complete, validated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// `[render]`.
    pub render: RenderSettings,
    /// `[camera]`.
    pub camera: CameraSettings,
    /// `[sun]`.
    pub sun: Sun,
    /// `[clouds]`.
    pub clouds: Clouds,
    /// `[terrain]`.
    pub terrain: Terrain,
    /// `[sky]`.
    pub sky: Sky,
}

impl Default for Scene {
    /// The defaults of every key (what a scene text without keys means).
    fn default() -> Self {
        Scene {
            render: RenderSettings {
                width: 1056,
                height: 900,
                integrator: Integrator::Fast,
                view_steps: 32,
                light_steps: 8,
                time: 0.0,
                exposure: 1.0,
                skip_empty: true,
                temporal_reuse: true,
                adaptive_tolerance: DEFAULT_ADAPTIVE_TOLERANCE,
                antialias: true,
                spp: DEFAULT_SPP,
                max_bounces: DEFAULT_MAX_BOUNCES,
                sample_seed: 0,
            },
            camera: CameraSettings {
                pivot: [0.0, 800.0, 0.0],
                distance: 16000.0,
                yaw_deg: 30.0,
                pitch_deg: 22.0,
                fov_y_deg: 50.0,
            },
            sun: Sun {
                azimuth_deg: 120.0,
                zenith_deg: 45.0,
                intensity: 6.0,
                color: [1.0, 1.0, 1.0],
            },
            clouds: Clouds {
                enabled: true,
                shape: CloudShape::Worley,
                altitude: 1500.0,
                thickness: 1200.0,
                extent: 12000.0,
                horizon: false,
                weather: 0.5,
                coverage: 0.55,
                density: 0.04,
                albedo: 0.98,
                phase_g: 0.5,
                wind_speed: 15.0,
                wind_dir_deg: 60.0,
                ambient: 1.0,
                multiscatter: true,
                multiscatter_photons: DEFAULT_MULTISCATTER_PHOTONS,
                powder: false,
                seed: 1,
                noise_scale: 10000.0,
                detail: 0.45,
                grid: String::new(),
                grid_scale_m: 1.0,
                grid_up: GridUp::Y,
                grid_density_scale: 1.0,
            },
            terrain: Terrain {
                enabled: true,
                seed: 7,
                extent: 12000.0,
                resolution: 256,
                relief: 300.0,
                frequency: 0.0003,
                octaves: 5,
                color: [0.42, 0.62, 0.24],
                diffuse: 0.45,
                heightmap: String::new(),
                heightmap_extent_m: 0.0,
                height_scale_m: 0.0,
                rock_color: [0.36, 0.33, 0.29],
                rock_slope_deg: 30.0,
                snow_color: [0.95, 0.96, 0.98],
                snow_line_m: 2500.0,
                water: false,
                water_color: [0.06, 0.13, 0.2],
                sea_level_m: 0.0,
                lod: false,
                planet_radius_m: 6_371_000.0,
            },
            sky: Sky {
                model: SkyModel::Atmosphere,
                haze: 1.0,
                aerial_perspective: true,
            },
        }
    }
}

impl Scene {
    /// The bundled default scene (`assets/scenes/default.toml`).
    pub fn bundled_default() -> Scene {
        // The embedded file is checked by a unit test; fall back to the key defaults anyway.
        parse_scene(DEFAULT_SCENE_TOML, "default.toml").unwrap_or_default()
    }

    /// The `patch` preset (`assets/scenes/patch.toml`): the default scene within its boxes.
    pub fn bundled_patch() -> Scene {
        // Checked by a unit test, as the default is.
        parse_scene(PATCH_SCENE_TOML, "patch.toml").unwrap_or_default()
    }

    /// Total pixel count of the requested image.
    pub fn pixel_count(&self) -> u64 {
        self.render.width as u64 * self.render.height as u64
    }

    /// Whether the scene is in the physical verification mode: single scattering only.
    pub fn is_physical_mode(&self) -> bool {
        self.sky.model == SkyModel::Black
            && self.clouds.ambient == 0.0
            && !self.clouds.multiscatter
            && !self.clouds.powder
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_default_scene_parses() {
        parse_scene(DEFAULT_SCENE_TOML, "default.toml").expect("bundled default.toml is valid");
        let h = parse_scene(HORIZON_SCENE_TOML, "horizon.toml").expect("horizon.toml is valid");
        assert!(h.terrain.lod && h.clouds.horizon);
        let p = parse_scene(PATCH_SCENE_TOML, "patch.toml").expect("patch.toml is valid");
        assert!(!p.terrain.lod && !p.clouds.horizon);
        // The patch is the default scene within its boxes.
        let mut d = Scene::bundled_default();
        d.terrain.lod = false;
        d.clouds.horizon = false;
        assert_eq!(d, p);
    }

    #[test]
    fn sun_direction_convention() {
        let mut sun = Scene::default().sun;
        sun.zenith_deg = 90.0;
        sun.azimuth_deg = 0.0;
        assert!((sun.dir_to_sun() - Vec3::Z).length() < 1e-6);
        sun.azimuth_deg = 90.0;
        assert!((sun.dir_to_sun() - Vec3::X).length() < 1e-6);
        sun.zenith_deg = 0.0;
        assert!((sun.dir_to_sun() - Vec3::Y).length() < 1e-6);
        sun.zenith_deg = 180.0;
        assert!((sun.dir_to_sun() + Vec3::Y).length() < 1e-6);
    }
}
