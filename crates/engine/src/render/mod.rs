//! The render manager: caches that outlive frames (terrain mesh, noise textures, sky) and the
//! passes of one frame, in pipeline order:
//!
//! 1. **setup** (cached): terrain mesh, cloud noise textures, sky tables;
//! 2. **light**: the cloud medium at `render.time` (majorants) and, for `fast`, the τ_sun grid;
//!    then the **aerial perspective** table (cached): the air's transmittance and
//!    in-scattering over the view's frustum, which the later passes see their points through;
//! 3. **terrain**: per-vertex Gouraud shading `(albedo/π)·(max(0, N·L)·E_sun·T_cloud + E_sky)`
//!    with each vertex's material, and our rasterizer (depth + colour);
//! 4. **sky**: background radiance where no terrain was drawn;
//! 5. **clouds**: per pixel, the view ray through the cloud box bounded by the terrain depth,
//!    composited as `L_clouds + T_view · background`;
//! 6. **antialias** (full-quality frames, `render.antialias`): the pixels on the terrain's
//!    silhouettes and occlusion edges, averaged over 4 × 4 sub-samples of terrain, sky and
//!    clouds.
//!
//! The output is linear HDR radiance; every per-pixel value depends only on its pixel, so the
//! image is identical on any thread count.
//!
//! One concept per file: `frame.rs` runs the passes in order;
//! [`setup`](crate::render::setup), [`light`](crate::render::passes::light),
//! [`terrain`](crate::render::passes::terrain), [`sky`](crate::render::passes::sky) and
//! [`clouds`](crate::render::passes::clouds) are the passes; [`cache`](crate::render::cache)
//! holds the cache keys and the typed records of what a frame did;
//! [`budget`](crate::render::budget) checks a scene's memory and files before anything is
//! allocated; the cloud layer's machinery (the layer itself, its march, adaptive sampling,
//! temporal reuse) lives in [`clouds`](crate::render::clouds).

pub mod budget;
pub mod cache;
pub mod clouds;
mod frame;
pub mod passes;
pub mod path;
pub mod progress;
pub mod setup;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::scene::{Scene, Terrain};
use crate::sky::{AtmosphereTables, Sky};
use crate::terrain::Mesh;
use crate::volume::density::{CloudMedium, CloudTextures};
use crate::volume::scattered::ScatteredLight;
use crate::volume::sun::SunDepthGrid;
pub use budget::{
    MEMORY_LIMIT_BYTES, SceneCheckError, check_memory, check_scene, memory_estimate_bytes,
};
pub use cache::{Cache, CacheEvent, NoClouds, Pass, Skip};
use cache::{
    CloudLayerKey, MediumKey, ScatteredKey, ShadingKey, SkyKey, SkyPass, SunGridKey, Visibility,
    VisibilityKey,
};
use clouds::layer::CloudLayer;
use clouds::temporal::CloudHistory;
pub use clouds::temporal::{TEMPORAL_MAX_EYE_MOVE, TEMPORAL_MAX_GAP_S};
pub use passes::light::{PREVIEW_MAX_DRIFT_CELLS, PREVIEW_MAX_VIEW_STEPS};
pub use passes::sky::PREVIEW_SKY_STRIDE;
pub use progress::FrameProgress;
pub use setup::PREVIEW_COARSE_MESH;
pub use setup::{CloudSource, CloudsToDraw, GridError, clouds_to_draw, load_grid};

/// A frame's parts, row 0 on top, for compositing elsewhere: the frame is
/// `clouds + clouds_t · background`, the background being `terrain` where it is drawn and the
/// sky elsewhere.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameLayers {
    /// Radiance the clouds scatter toward the eye (linear RGB): the box's and, with
    /// `clouds.horizon`, the far layer's in front of the background, composited in order.
    pub clouds: Vec<Vec3>,
    /// Transmittance of the clouds along the view ray (1 = clear), of both alike.
    pub clouds_t: Vec<f32>,
    /// The terrain's radiance where it is drawn (zero elsewhere).
    pub terrain: Vec<Vec3>,
    /// Distance along the view axis to the terrain (m); infinite where there is none.
    pub depth: Vec<f32>,
}

/// A rendered frame: linear radiance, row 0 on top.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Linear radiance per pixel, row 0 on top.
    pub radiance: Vec<Vec3>,
    /// What the frame cost and did.
    pub stats: FrameStats,
}

/// What a frame cost and what it did (`--stats` JSON).
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct FrameStats {
    /// The frame: every pass, including per-frame light data; not the cache builds.
    pub total_ms: f64,
    /// Builds of caches that outlive the frame (noise textures, terrain mesh, sky tables).
    pub setup_ms: f64,
    /// The light pass: cloud medium and sun-depth grid (ms).
    pub light_ms: f64,
    /// The terrain pass: shading, raster, resolve (ms).
    pub terrain_ms: f64,
    /// The sky pass (ms).
    pub sky_ms: f64,
    /// The cloud pass (ms).
    pub clouds_ms: f64,
    /// The anti-aliasing pass: the edge pixels' sub-samples shaded and averaged (ms; their
    /// raster is part of the terrain pass).
    pub antialias_ms: f64,
    /// The aerial-perspective table's build or lookup (ms; applying it is part of the passes
    /// that draw the terrain and the clouds).
    pub aerial_ms: f64,
    /// The far-cloud pass: the layer beyond the box (`clouds.horizon`; ms).
    pub horizon_ms: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// The integrator's scene-file name.
    pub integrator: String,
    /// View rays marched through the clouds.
    pub view_rays: u64,
    /// Pixels of a preview taken from the last preview (temporal reuse) instead of marched.
    pub pixels_reprojected: u64,
    /// Pixels of the cloud layer interpolated from marched neighbours by adaptive sampling
    /// (`render.adaptive_tolerance`).
    pub pixels_interpolated: u64,
    /// Density samples of the view rays.
    pub density_samples: u64,
    /// Density samples of the light marches and the sun-depth grid.
    pub light_samples: u64,
    /// Photons traced for the scattered-light grid (`clouds.multiscatter`; 0 when reused).
    pub multiscatter_photons: u64,
    /// The frame's estimate of its own error: `compare`'s rel. RMSE against the `reference`
    /// frame, from probe pixels rendered with the reference (full-quality `fast` and `seed`
    /// frames; `null` otherwise).
    pub error_estimate: Option<f64>,
    /// The same over the cloud pixels (`null` without cloud pixels).
    pub cloud_error_estimate: Option<f64>,
    /// Probe pixels of the estimate.
    pub error_probes: u64,
    /// The estimate's time (ms).
    pub estimate_ms: f64,
    /// Terrain triangles drawn.
    pub triangles_drawn: u64,
    /// `terrain.lod`: the bound (px) on the screen distance between the drawn terrain and
    /// the full-resolution ground that the levels of detail meet; `null` for the patch.
    pub terrain_error_px: Option<f64>,
    /// `terrain.lod`: the finest and coarsest levels of detail drawn (their cells are
    /// `3 · 2^level` m); `null` for the patch.
    pub terrain_levels: Option<[u32; 2]>,
    /// Pixels on the terrain's edges drawn from 4 × 4 sub-samples (`render.antialias`).
    pub edge_pixels: u64,
    /// Worker threads.
    pub threads: u64,
    /// The passes that ran.
    pub passes_run: Vec<Pass>,
    /// The passes left out, and why.
    pub passes_skipped: Vec<Skip>,
    /// Per cache read: what the frame did with it.
    pub caches: Vec<(Cache, CacheEvent)>,
    /// `path`: samples per pixel accumulated in this frame's picture (0 for the other
    /// integrators).
    pub spp: u32,
    /// `path`: paths traced for this picture (pixels × spp).
    pub paths: u64,
    /// `path`: mean scattering vertices per path (clouds and ground).
    pub mean_path_vertices: f64,
    /// `path`: the standard error of the frame's mean luminance relative to it — the noise
    /// left in the picture. `null` below 2 spp and for the deterministic integrators.
    pub noise_rel: Option<f64>,
}

/// How much work a frame may take.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Quality {
    /// The scene's settings as they are.
    #[default]
    Full,
    /// Interactive preview (the viewer while the user drags or the clouds drift): the
    /// sun-depth grid at half resolution and at most `PREVIEW_MAX_VIEW_STEPS` steps.
    Preview,
}

/// The viewer's preview resolution relative to the full image (its default; the viewer
/// persists the user's choice).
pub const PREVIEW_SCALE: f32 = 0.5;

/// The scene of an interactive preview frame: the same scene at `scale` of its size (rounded,
/// at least 1 px), rendered with [`Quality::Preview`] and shown stretched to the full size.
/// The viewer and `cloudscape bench` both use it.
pub fn preview_scene(scene: &Scene, scale: f32) -> Scene {
    let s = scale.clamp(0.1, 1.0);
    let mut scene = scene.clone();
    scene.render.width = ((scene.render.width as f32 * s).round() as u32).max(1);
    scene.render.height = ((scene.render.height as f32 * s).round() as u32).max(1);
    scene
}

/// One block of the horizon terrain shaded: its vertex colours, the generation that last
/// drew it, and the moment (the medium's time) and sun-depth grid its shadows came from.
pub(in crate::render) struct ShadedBlock {
    pub(in crate::render) used: u64,
    pub(in crate::render) time: f64,
    pub(in crate::render) grid: Option<Arc<crate::volume::sun::depth_grid::SunDepthGrid>>,
    pub(in crate::render) colors: Arc<Vec<Vec3>>,
}

/// The horizon terrain's shaded blocks.
type BlockColors = std::collections::HashMap<crate::terrain::lod::BlockShape, ShadedBlock>;

/// Caches keyed by the parameters they depend on, and the passes.
#[derive(Default)]
pub struct RenderManager {
    /// Divides the `reference` integrator's step bounds (0 or 1 = as documented; 2 = twice as
    /// fine, used to measure the reference's own convergence; 0.5 = twice as coarse).
    pub reference_refinement: f32,
    mesh: Option<(Terrain, Arc<Mesh>)>,
    /// The preview's terrain mesh (every second vertex), built with the mesh.
    preview_mesh: Option<Arc<Mesh>>,
    /// The horizon terrain (`terrain.lod`).
    lod: Option<setup::LodTerrain>,
    /// Counts the horizon terrain's joined meshes (their generation).
    lod_generation: u64,
    /// The mesh the last frame drew and its horizon generation (`None`: the patch).
    drawn_mesh: Option<(Option<u64>, Arc<Mesh>)>,
    textures: Option<Arc<CloudTextures>>,
    /// The atmosphere's tables of the last `sky.haze` (its bits), kept across sun changes.
    atmosphere: Option<(u64, Arc<AtmosphereTables>)>,
    sky: Option<(SkyKey, Arc<Sky>)>,
    /// The sky seen from the camera's altitude, per quantum of altitude (`terrain.lod`).
    eye_sky: Option<(SkyKey, i64, Arc<Sky>)>,
    medium: Option<(MediumKey, Arc<CloudMedium>)>,
    sun_grid: Option<(SunGridKey, Arc<SunDepthGrid>)>,
    scattered: Option<(ScatteredKey, Arc<ScatteredLight>)>,
    /// The cloud layer beyond the box (`clouds.horizon`).
    horizon: passes::light::HorizonCache,
    shading: Option<(ShadingKey, Arc<Vec<Vec3>>)>,
    /// The horizon terrain's vertex colours per block (`terrain.lod`), for one scene but for
    /// the moment; each block knows the moment it was shaded for.
    block_shading: Option<(ShadingKey, BlockColors)>,
    /// The same for the blocks the clouds cannot shadow, for one sun, sky and ground.
    block_unshadowed: Option<(ShadingKey, BlockColors)>,
    cloud_layer: Option<(CloudLayerKey, Arc<CloudLayer>)>,
    /// The far layer's pixels of the last frame (`clouds.horizon`), for frames that change
    /// only the terrain's colour.
    far_clouds: Option<(CloudLayerKey, Arc<passes::horizon::FarClouds>)>,
    /// The far layer's last preview, for temporal reuse.
    far_history: Option<passes::horizon::FarHistory>,
    /// The clouds in front of the edge pixels' sub-samples (`render.antialias`).
    edge_clouds: Option<passes::antialias::EdgeClouds>,
    /// The air over the last view's frustum (`sky.aerial_perspective`).
    aerial: Option<(cache::AerialKey, Arc<crate::sky::aerial::AerialPerspective>)>,
    /// The last preview's cloud layer, for temporal reuse.
    history: Option<CloudHistory>,
    /// The last frame's sky background, for frames from the same camera.
    sky_pass: Option<SkyPass>,
    /// The last frame's terrain visibility buffer, for frames from the same camera.
    visibility: Option<(VisibilityKey, Arc<Visibility>)>,
    grid_id: Option<usize>,
    /// The heightmap the mesh was built from (its address), so a file replaced on disk
    /// rebuilds the mesh and what was shaded on it.
    heightmap_id: Option<usize>,
    /// The `path` integrator's running sums for the last scene it rendered.
    path: Option<path::PathAccumulation>,
    /// The `path` integrator's ground and cloud layer to the horizon.
    path_world: path::PathWorld,
    /// How long one `path` frame may add samples before it returns the picture so far (at
    /// least one sample per pixel is always added); `None` renders all of `render.spp` at
    /// once. The viewer sets it, so its picture refines progressively.
    pub path_time_budget: Option<std::time::Duration>,
}

impl RenderManager {
    /// A manager with every cache empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// The separate layers of the full-quality frame of `scene` just rendered (from the
    /// caches it left: the cloud layer, the terrain's visibility buffer and vertex colours,
    /// each used only when its key is this scene's); `None` for the `path` integrator, which
    /// does not separate them.
    pub fn frame_layers(&self, scene: &Scene) -> Option<FrameLayers> {
        if scene.render.integrator == crate::scene::Integrator::Path {
            return None;
        }
        let (width, height) = (scene.render.width, scene.render.height);
        let n = width as usize * height as usize;
        let cloud_key = CloudLayerKey::new(scene, Quality::Full, self.reference_refinement);
        // The air the frame was seen through: the layers hold what the picture composites.
        let view = crate::camera::View::new(&scene.camera, width, height);
        let aerial = self
            .aerial
            .as_ref()
            .filter(|(k, _)| {
                passes::aerial::aerial_on(scene)
                    && k.camera == scene.camera
                    && k.size == (width, height)
            })
            .map(|(_, a)| (&**a, &view));
        let (clouds, clouds_t) = match &self.cloud_layer {
            Some((k, layer)) if *k == cloud_key && layer.pixels.len() == n => (
                layer
                    .pixels
                    .iter()
                    .enumerate()
                    .map(|(k, p)| {
                        let (x, y) = ((k % width as usize) as f32, (k / width as usize) as f32);
                        p.seen_through(aerial, x + 0.5, y + 0.5)
                    })
                    .collect(),
                layer.pixels.iter().map(|p| p.transmittance).collect(),
            ),
            _ => (vec![Vec3::ZERO; n], vec![1.0; n]),
        };
        let (mut clouds, mut clouds_t) = (clouds, clouds_t);
        // The far layer, behind the box and in front of it, folded in as the frame composites
        // it (a part without cloud leaves the pixel as it was).
        if let Some((k, far)) = &self.far_clouds
            && *k == cloud_key
            && far.behind.len() == n
        {
            for (idx, (l, t)) in clouds.iter_mut().zip(clouds_t.iter_mut()).enumerate() {
                let (x, y) = (
                    (idx % width as usize) as f32 + 0.5,
                    (idx / width as usize) as f32 + 0.5,
                );
                let behind = &far.behind[idx];
                if behind.transmittance < 1.0 {
                    *l += *t * behind.seen_through(aerial, x, y);
                    *t *= behind.transmittance;
                }
                if let Some(front) = far.front.get(idx)
                    && front.transmittance < 1.0
                {
                    *l = front.seen_through(aerial, x, y) + front.transmittance * *l;
                    *t *= front.transmittance;
                }
            }
        }
        let mut terrain = vec![Vec3::ZERO; n];
        let mut depth = vec![f32::INFINITY; n];
        if let (Some((vk, vis)), Some((sk, colors)), Some((generation, mesh))) =
            (&self.visibility, &self.shading, &self.drawn_mesh)
            && scene.terrain.enabled
            && vk.lod == *generation
            && sk.lod == *generation
            && vk.camera == scene.camera
            && vk.size == (width, height)
            && vis.triangle.len() == n
            && colors.len() == mesh.positions.len()
        {
            passes::terrain::resolve_through_air(
                mesh,
                colors,
                aerial.map(|(air, _)| air),
                &view,
                vis,
                &mut terrain,
            );
            for (d, inv) in depth.iter_mut().zip(&vis.inv_depth) {
                if *inv > 0.0 {
                    *d = 1.0 / inv;
                }
            }
        }
        Some(FrameLayers {
            clouds,
            clouds_t,
            terrain,
            depth,
        })
    }

    /// The full terrain mesh and the Gouraud colours of its vertices (sun, sky ambient, cloud
    /// shadows) as the last full-quality frame shaded them; `None` before such a frame.
    pub fn terrain_shading(&self) -> Option<(Arc<Mesh>, Arc<Vec<Vec3>>)> {
        let (generation, mesh) = self.drawn_mesh.as_ref()?;
        let (key, colors) = self.shading.as_ref()?;
        (key.lod == *generation && colors.len() == mesh.positions.len())
            .then(|| (mesh.clone(), colors.clone()))
    }

    /// Drops what belongs to one moment of the scene (cloud medium, sun-depth grid, terrain
    /// shading, cloud layer and far clouds, preview history) and keeps the setup caches
    /// (mesh, noise textures, sky tables), what depends on the camera only (terrain raster,
    /// sky background) and the far layer's sun-depth grids, which a new moment takes shifted
    /// with the wind: the next frame costs what a frame at a new time costs. Used to time
    /// still frames.
    pub fn forget_frame_data(&mut self) {
        self.medium = None;
        self.sun_grid = None;
        self.scattered = None;
        self.shading = None;
        self.block_shading = None;
        self.cloud_layer = None;
        self.edge_clouds = None;
        self.history = None;
        self.path = None;
        self.path_world = Default::default();
        self.horizon.forget_moment();
        self.far_clouds = None;
        self.far_history = None;
    }

    /// Renders one frame of a validated scene at full quality.
    pub fn render(&mut self, scene: &Scene) -> Frame {
        self.render_with(scene, Quality::Full)
    }

    /// Renders one frame of a validated scene.
    pub fn render_with(&mut self, scene: &Scene, quality: Quality) -> Frame {
        self.render_frame(
            scene,
            quality,
            &AtomicBool::new(false),
            &FrameProgress::new(),
        )
        .0
    }

    /// Renders one frame, counting its long passes off in `progress` (reset first), for a
    /// progress bar on another thread.
    pub fn render_observed(
        &mut self,
        scene: &Scene,
        quality: Quality,
        progress: &FrameProgress,
    ) -> Frame {
        progress.reset();
        self.render_frame(scene, quality, &AtomicBool::new(false), progress)
            .0
    }

    /// Renders one frame unless `cancel` is set meanwhile: the long passes (terrain shading
    /// with marched shadows, the cloud rows) check it, so a frame stops within about one
    /// row's work. Returns `None` when cancelled; nothing partial enters the caches.
    pub fn render_cancellable(
        &mut self,
        scene: &Scene,
        quality: Quality,
        cancel: &AtomicBool,
        progress: &FrameProgress,
    ) -> Option<Frame> {
        progress.reset();
        let (frame, cancelled) = self.render_frame(scene, quality, cancel, progress);
        (!cancelled).then_some(frame)
    }
}

/// `n` copies of `value`, written on all threads: a frame allocates a few buffers of some MB
/// (colour, cloud layer), and a single thread filling them would leave the other idle.
pub(crate) fn filled<T: Copy + Send + Sync>(value: T, n: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    v.par_extend(rayon::iter::repeat_n(value, n));
    v
}
