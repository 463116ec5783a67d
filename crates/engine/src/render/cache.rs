//! What the render manager caches, keyed by exactly what each cached value depends on, and the
//! typed records a frame keeps of its caches and passes ([`FrameStats`](super::FrameStats)):
//! which cache was hit or rebuilt, which pass ran, which was skipped and why. The records
//! serialise to the strings `--stats` has always written.

use std::fmt;
use std::sync::Arc;

use glam::Vec3;
use serde::{Serialize, Serializer};

use super::Quality;
use super::setup::GridError;
use crate::scene::{CloudShape, Clouds, Integrator, Scene, Sun, Terrain};
use crate::volume::sun::SunDepthGrid;

/// A cache of the render manager, named as `--stats` names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cache {
    /// The terrain's triangle grid (and its coarse preview copy).
    TerrainMesh,
    /// The baked Worley textures of `clouds.seed`.
    NoiseTextures,
    /// The atmosphere's transmittance and multiple-scattering tables of `sky.haze`.
    AtmosphereTables,
    /// The sky-view table and ambient light for the sun and sky settings.
    Sky,
    /// The density field and majorant grid at `render.time`.
    CloudMedium,
    /// Optical depth toward the sun on the sun-aligned grid (`fast`).
    SunDepthGrid,
    /// The light scattered at least once, traced from the sun (`clouds.multiscatter`).
    ScatteredLight,
    /// Gouraud colours of the terrain's vertices, cloud shadows included.
    TerrainShading,
    /// The terrain's visibility buffer (triangle, weights, depth per pixel).
    TerrainRaster,
    /// The sky's background radiance per pixel.
    SkyPass,
    /// The clouds' radiance and transmittance per pixel.
    CloudLayer,
    /// The clouds in front of the edge pixels' sub-samples (`render.antialias`).
    EdgeClouds,
    /// The air's transmittance and in-scattering over the view's frustum
    /// (`sky.aerial_perspective`).
    AerialPerspective,
    /// The far layer's multiple-scattering profile, measured on the box's photons
    /// (`clouds.horizon`).
    ScatteredProfile,
}

/// What a frame did with a cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CacheEvent {
    /// The cached value was used as it was.
    Hit,
    /// The value was computed anew.
    Rebuilt,
    /// The last sun-depth grid was looked up shifted by the wind (previews only).
    Drifted,
}

/// A pass of the frame, named as `--stats` names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Pass {
    /// The sun-depth grid build (part of the light pass).
    SunDepthGrid,
    /// The photons of the scattered-light grid (part of the light pass).
    ScatteredLight,
    /// Terrain shading, raster and resolve.
    Terrain,
    /// The background where no terrain was drawn.
    Sky,
    /// The cloud layer's view rays.
    Clouds,
    /// The terrain's edge pixels from their sub-samples (`render.antialias`).
    Antialias,
    /// The `path` integrator's samples (the whole frame).
    PathTrace,
    /// The air's table over the view's frustum (`sky.aerial_perspective`).
    AerialPerspective,
}

/// Why there are no clouds to draw (an ordinary state of a scene, not an error).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NoClouds {
    /// `clouds.enabled = false`.
    Disabled,
    /// A `grid` whose every value is zero.
    EmptyGrid,
    /// `clouds.density = 0`.
    ZeroDensity,
    /// `clouds.coverage = 0` (procedural clouds).
    ZeroCoverage,
}

/// A pass left out of a frame, or done in part, and why. Written to `--stats` as the text of
/// its [`Display`](fmt::Display).
#[derive(Clone, Debug, PartialEq)]
pub enum Skip {
    /// No sun-depth grid: there are no clouds.
    SunGridNoClouds,
    /// No sun-depth grid: the sun is below the horizon.
    SunGridSunDown,
    /// A preview looked the last sun-depth grid up shifted by the wind.
    SunGridDrifted,
    /// The terrain's bounds lie outside the view frustum.
    TerrainOutsideFrame,
    /// `terrain.enabled = false`.
    TerrainDisabled,
    /// The heightmap of `terrain.heightmap` could not be read.
    TerrainUnreadable(crate::terrain::HeightmapError),
    /// The cloud box lies outside the view frustum.
    CloudsOutsideFrame,
    /// Only the terrain's colour changed: the last cloud layer was composited again.
    CloudLayerReused,
    /// This many pixels of a preview were reprojected from the last preview, not marched.
    CloudsReprojected(u64),
    /// Nothing to draw.
    NoClouds(NoClouds),
    /// The density grid could not be read.
    CloudsUnreadable(GridError),
    /// `clouds.horizon` with a uniform box or a grid, or the `path` integrator: the box only.
    FarCloudsBoxOnly,
}

impl fmt::Display for NoClouds {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            NoClouds::Disabled => "clouds.enabled = false",
            NoClouds::EmptyGrid => "clouds.grid holds no density",
            NoClouds::ZeroDensity => "clouds.density = 0",
            NoClouds::ZeroCoverage => "clouds.coverage = 0",
        })
    }
}

impl fmt::Display for Skip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Skip::SunGridNoClouds => f.write_str("sun_depth_grid (no clouds)"),
            Skip::SunGridSunDown => f.write_str("sun_depth_grid (sun below horizon)"),
            Skip::SunGridDrifted => {
                f.write_str("sun_depth_grid (preview: last grid shifted by the wind)")
            }
            Skip::TerrainOutsideFrame => f.write_str("terrain (outside the frame)"),
            Skip::FarCloudsBoxOnly => f.write_str(
                "far clouds (clouds.horizon needs procedural clouds and a marching integrator)",
            ),
            Skip::TerrainDisabled => f.write_str("terrain (terrain.enabled = false)"),
            Skip::TerrainUnreadable(e) => write!(f, "terrain ({e})"),
            Skip::CloudsOutsideFrame => f.write_str("clouds (cloud box outside the frame)"),
            Skip::CloudLayerReused => {
                f.write_str("clouds (cloud layer reused: only terrain colour changed)")
            }
            Skip::CloudsReprojected(n) => {
                write!(f, "clouds: {n} pixels reprojected from the last preview")
            }
            Skip::NoClouds(why) => write!(f, "clouds ({why})"),
            Skip::CloudsUnreadable(why) => write!(f, "clouds ({why})"),
        }
    }
}

impl Serialize for Skip {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl Cache {
    /// The name `--stats` gives the cache.
    pub fn as_str(self) -> &'static str {
        match self {
            Cache::TerrainMesh => "terrain_mesh",
            Cache::NoiseTextures => "noise_textures",
            Cache::AtmosphereTables => "atmosphere_tables",
            Cache::Sky => "sky",
            Cache::CloudMedium => "cloud_medium",
            Cache::SunDepthGrid => "sun_depth_grid",
            Cache::ScatteredLight => "scattered_light",
            Cache::TerrainShading => "terrain_shading",
            Cache::TerrainRaster => "terrain_raster",
            Cache::SkyPass => "sky_pass",
            Cache::CloudLayer => "cloud_layer",
            Cache::EdgeClouds => "edge_clouds",
            Cache::AerialPerspective => "aerial_perspective",
            Cache::ScatteredProfile => "scattered_profile",
        }
    }
}

impl CacheEvent {
    /// The name `--stats` gives the event.
    pub fn as_str(self) -> &'static str {
        match self {
            CacheEvent::Hit => "hit",
            CacheEvent::Rebuilt => "rebuilt",
            CacheEvent::Drifted => "drifted",
        }
    }
}

impl Pass {
    /// The name `--stats` gives the pass.
    pub fn as_str(self) -> &'static str {
        match self {
            Pass::SunDepthGrid => "sun_depth_grid",
            Pass::ScatteredLight => "scattered_light",
            Pass::Terrain => "terrain",
            Pass::Sky => "sky",
            Pass::Clouds => "clouds",
            Pass::Antialias => "antialias",
            Pass::PathTrace => "path_trace",
            Pass::AerialPerspective => "aerial_perspective",
        }
    }
}

impl fmt::Display for Cache {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Display for CacheEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Display for Pass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What the cloud medium (density field + majorants) depends on: the cloud shape parameters
/// and the time, not the optical art terms.
#[derive(Clone, PartialEq)]
pub(super) struct MediumKey {
    pub(super) clouds: Clouds,
    pub(super) time: f64,
    pub(super) skip_empty: bool,
    /// The grid read (identity: a changed file is a new grid).
    pub(super) grid: Option<usize>,
}

impl MediumKey {
    pub(super) fn new(c: &Clouds, time: f64, skip_empty: bool) -> MediumKey {
        let mut clouds = c.clone();
        clouds.albedo = 0.0;
        clouds.phase_g = 0.0;
        clouds.ambient = 0.0;
        clouds.multiscatter = false;
        clouds.multiscatter_photons = 0;
        clouds.powder = false;
        let static_grid = clouds.shape == CloudShape::Grid;
        if static_grid {
            clouds.wind_speed = 0.0;
        }
        MediumKey {
            clouds,
            time: if static_grid { 0.0 } else { time },
            skip_empty,
            grid: None,
        }
    }
}

impl MediumKey {
    /// The wind's displacement from the moment of `self` to that of `later`, when the two
    /// media differ only in time (procedural clouds, same everything else), else `None`.
    pub(super) fn drift_to(&self, later: &MediumKey) -> Option<Vec3> {
        let same = MediumKey {
            time: self.time,
            ..later.clone()
        };
        if same != *self || self.clouds.shape != CloudShape::Worley {
            return None;
        }
        let d = self.clouds.wind_velocity() * (later.time - self.time);
        d.is_finite().then(|| d.as_vec3())
    }
}

/// What the sun-depth grid depends on: the medium, the sun direction, the quality and the
/// resolution (`render.light_steps`).
#[derive(Clone, PartialEq)]
pub(super) struct SunGridKey {
    pub(super) medium: MediumKey,
    pub(super) to_sun: [u32; 3],
    pub(super) quality: Quality,
    /// Columns per box width of the full-quality grid (from `render.light_steps`).
    pub(super) columns: usize,
}

/// What the scattered-light grid depends on: the medium, the sun's direction, the clouds'
/// albedo and g, the photon count and the quality (its cells).
#[derive(Clone, PartialEq)]
pub(super) struct ScatteredKey {
    pub(super) medium: MediumKey,
    pub(super) to_sun: [u32; 3],
    pub(super) albedo_g: [u64; 2],
    pub(super) photons: u32,
    /// Whether skylight is traced too (the clouds get sky light).
    pub(super) sky: bool,
    pub(super) quality: Quality,
}

impl ScatteredKey {
    /// Whether `other` asks for the same light through a medium (sun, optics, photons, sky),
    /// whatever the medium and quality.
    pub(super) fn same_light(&self, other: &ScatteredKey) -> bool {
        self.to_sun == other.to_sun
            && self.albedo_g == other.albedo_g
            && self.photons == other.photons
            && self.sky == other.sky
    }
}

/// What the terrain's vertex colours depend on (not the camera): the terrain, the sky, the
/// clouds' shadow (the medium and how the integrator computes sun transmittance).
#[derive(Clone)]
pub(super) struct ShadingKey {
    pub(super) terrain: Terrain,
    pub(super) sky: SkyKey,
    pub(super) medium: Option<MediumKey>,
    pub(super) integrator: Integrator,
    pub(super) light_steps: u32,
    pub(super) reference_refinement: u32,
    /// The grid actually used (held, so pointer identity is meaningful).
    pub(super) sun_grid: Option<Arc<SunDepthGrid>>,
    /// Vertices of the mesh shaded (the preview's coarse mesh has fewer).
    pub(super) vertices: usize,
    /// The horizon terrain's mesh generation (`None`: the patch lattice).
    pub(super) lod: Option<u64>,
}

impl PartialEq for ShadingKey {
    fn eq(&self, o: &Self) -> bool {
        let grids = match (&self.sun_grid, &o.sun_grid) {
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            (None, None) => true,
            _ => false,
        };
        grids
            && self.terrain == o.terrain
            && self.sky == o.sky
            && self.medium == o.medium
            && self.integrator == o.integrator
            && self.light_steps == o.light_steps
            && self.reference_refinement == o.reference_refinement
            && self.vertices == o.vertices
            && self.lod == o.lod
    }
}

/// What the terrain's raster depends on: the camera, the image size, the mesh.
#[derive(Clone, PartialEq)]
pub(super) struct VisibilityKey {
    pub(super) camera: crate::scene::CameraSettings,
    pub(super) size: (u32, u32),
    pub(super) mesh: Terrain,
    /// Vertices of the mesh drawn (the preview's coarse mesh has fewer).
    pub(super) vertices: usize,
    /// The horizon terrain's mesh generation (`None`: the patch lattice).
    pub(super) lod: Option<u64>,
    /// Whether the edge pixels were drawn at sub-samples too (`render.antialias`).
    pub(super) antialias: bool,
}

/// The terrain's visibility buffer (see [`crate::raster`]).
pub(super) struct Visibility {
    pub(super) triangle: Vec<u32>,
    pub(super) weights: Vec<Vec3>,
    pub(super) inv_depth: Vec<f32>,
    /// The edge pixels' sub-samples (empty without `render.antialias`).
    pub(super) edges: crate::raster::EdgeSamples,
    pub(super) triangles_drawn: u64,
}

/// What the background of every pixel depends on.
#[derive(Clone, PartialEq)]
pub(super) struct SkyPassKey {
    pub(super) camera: crate::scene::CameraSettings,
    pub(super) size: (u32, u32),
    pub(super) sky: SkyKey,
    /// Previews interpolate the sky along rows; a full-quality frame never reuses theirs.
    pub(super) quality: Quality,
    /// Anti-aliased frames average the sun disk over the pixels at its rim.
    pub(super) antialias: bool,
}

/// The background radiance of the pixels a frame computed it for (`computed`); the other
/// entries hold terrain colours and are never read.
pub(super) struct SkyPass {
    pub(super) key: SkyPassKey,
    pub(super) background: Vec<Vec3>,
    pub(super) computed: Vec<bool>,
}

#[derive(Clone, PartialEq)]
pub(super) struct SkyKey {
    pub(super) sun: Sun,
    pub(super) sky: crate::scene::Sky,
}

impl SkyKey {
    /// The sun and sky of a scene, but for `sky.aerial_perspective`: the air in front of
    /// the surfaces changes neither the sky nor the light that reaches them.
    pub(super) fn of(scene: &Scene) -> SkyKey {
        let mut sky = scene.sky.clone();
        sky.aerial_perspective = true;
        SkyKey {
            sun: scene.sun.clone(),
            sky,
        }
    }
}

/// What the aerial-perspective table depends on: the view, the sun and the air, how far the
/// frame's surfaces and clouds reach, and the nodes' spacing.
#[derive(Clone, PartialEq)]
pub(super) struct AerialKey {
    pub(super) camera: crate::scene::CameraSettings,
    pub(super) size: (u32, u32),
    pub(super) sky: SkyKey,
    pub(super) z_max_bits: u32,
    pub(super) tile_bits: u32,
}

/// The mesh depends on the terrain's shape, not its material.
pub(super) fn mesh_key(t: &Terrain) -> Terrain {
    let mut k = t.clone();
    clear_materials(&mut k);
    k.enabled = true;
    k
}

/// Clears the keys that colour the ground without shaping it (the materials of
/// [`Materials`](crate::terrain::Materials); `terrain.sea_level_m` shapes it and stays).
fn clear_materials(t: &mut Terrain) {
    t.color = [0.0; 3];
    t.diffuse = 0.0;
    t.rock_color = [0.0; 3];
    t.rock_slope_deg = 0.0;
    t.snow_color = [0.0; 3];
    t.snow_line_m = 0.0;
    t.water_color = [0.0; 3];
}

/// What the cloud layer of a frame depends on: everything but the terrain's colour, the
/// air in front of the clouds and the exposure (the terrain's *depth* bounds the view rays, so its shape and the camera count).
#[derive(Clone, PartialEq)]
pub(super) struct CloudLayerKey {
    pub(super) scene: Scene,
    pub(super) quality: Quality,
    pub(super) reference_refinement: u32,
}

impl CloudLayerKey {
    pub(super) fn new(scene: &Scene, quality: Quality, reference_refinement: f32) -> CloudLayerKey {
        let mut scene = scene.clone();
        clear_materials(&mut scene.terrain);
        scene.render.exposure = 1.0;
        // The air in front of the clouds is applied as they are composited.
        scene.sky.aerial_perspective = true;
        CloudLayerKey {
            scene,
            quality,
            reference_refinement: reference_refinement.to_bits(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--stats` keeps the strings it wrote before these records were typed.
    #[test]
    fn records_serialise_to_the_stats_strings() {
        let caches = vec![
            (Cache::TerrainMesh, CacheEvent::Rebuilt),
            (Cache::SunDepthGrid, CacheEvent::Drifted),
            (Cache::SkyPass, CacheEvent::Hit),
        ];
        assert_eq!(
            serde_json::to_string(&caches).unwrap(),
            r#"[["terrain_mesh","rebuilt"],["sun_depth_grid","drifted"],["sky_pass","hit"]]"#
        );
        let skipped = vec![
            Skip::SunGridSunDown,
            Skip::CloudsReprojected(12),
            Skip::NoClouds(NoClouds::ZeroCoverage),
            Skip::TerrainDisabled,
        ];
        assert_eq!(
            serde_json::to_string(&skipped).unwrap(),
            r#"["sun_depth_grid (sun below horizon)","clouds: 12 pixels reprojected from the last preview","clouds (clouds.coverage = 0)","terrain (terrain.enabled = false)"]"#
        );
        assert_eq!(
            serde_json::to_string(&[Pass::SunDepthGrid, Pass::Clouds]).unwrap(),
            r#"["sun_depth_grid","clouds"]"#
        );
        for c in [
            Cache::TerrainRaster,
            Cache::CloudLayer,
            Cache::NoiseTextures,
        ] {
            assert_eq!(serde_json::to_string(&c).unwrap(), format!("\"{c}\""));
        }
    }
}
