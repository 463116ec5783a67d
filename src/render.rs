//! The render manager: caches that outlive frames (terrain mesh, noise textures, sky) and the
//! passes of one frame, in pipeline order:
//!
//! 1. **setup** (cached): terrain mesh, cloud noise textures, sky tables;
//! 2. **light**: the cloud medium at `render.time` (majorants) and, for `fast`, the τ_sun grid;
//! 3. **terrain**: per-vertex Gouraud shading `(k_d/π)·color·(max(0, N·L)·E_sun·T_cloud + E_sky)`
//!    and our rasterizer (depth + colour);
//! 4. **sky**: background radiance where no terrain was drawn;
//! 5. **clouds**: per pixel, the view ray through the cloud box bounded by the terrain depth,
//!    composited as `L_clouds + T_view · background`.
//!
//! The output is linear HDR radiance; every per-pixel value depends only on its pixel, so the
//! image is identical on any thread count.

mod adaptive;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::camera::View;
use crate::math::pixel_jitter;
use crate::raster::{NO_TRIANGLE, VisibilityTarget, rasterize_visibility, resolve};
use crate::scene::{CloudShape, Clouds, Integrator, Scene, Sun, Terrain};
use crate::sky::Sky;
use crate::terrain::Mesh;
use crate::volume::grid::{VolGrid, load_cached};
use crate::volume::light::SunDepthGrid;
use crate::volume::march::MarchContext;
use crate::volume::medium::{CloudMedium, CloudTextures};

/// A rendered frame: linear radiance, row 0 on top.
#[derive(Clone, Debug)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub radiance: Vec<Vec3>,
    pub stats: FrameStats,
}

/// What a frame cost and what it did (`--stats` JSON).
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct FrameStats {
    /// The frame: every pass, including per-frame light data; not the cache builds.
    pub total_ms: f64,
    /// Builds of caches that outlive the frame (noise textures, terrain mesh, sky tables).
    pub setup_ms: f64,
    pub light_ms: f64,
    pub terrain_ms: f64,
    pub sky_ms: f64,
    pub clouds_ms: f64,
    pub width: u32,
    pub height: u32,
    pub integrator: String,
    pub view_rays: u64,
    /// Pixels of a preview taken from the last preview (temporal reuse) instead of marched.
    pub pixels_reprojected: u64,
    /// Pixels of the cloud layer interpolated from marched neighbours by adaptive sampling
    /// (`render.adaptive_tolerance`).
    pub pixels_interpolated: u64,
    pub density_samples: u64,
    pub light_samples: u64,
    pub triangles_drawn: u64,
    pub threads: u64,
    pub passes_run: Vec<String>,
    pub passes_skipped: Vec<String>,
    /// Per cache: "hit" or "rebuilt".
    pub caches: Vec<(String, String)>,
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

/// Whether previews draw the terrain on every second vertex.
pub const PREVIEW_COARSE_MESH: bool = true;

/// Columns between exact sky evaluations in a preview (linear in between). Measured along
/// rows of 0.11° pixels (a 528-pixel preview): 16 columns are at most 0.5 % from the exact sky
/// for the default sun and 2 % in the glow of a sun 2° above the horizon (mean 1e-4); 4
/// columns were 0.1 % and 0.4 % at twice the orbit's sky time (4.0 against 2.1 ms).
pub const PREVIEW_SKY_STRIDE: usize = 16;

/// Step cap of the preview.
pub const PREVIEW_MAX_VIEW_STEPS: u32 = 32;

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

/// Memory a frame may need (estimate, see [`memory_estimate_bytes`]): half of the 24 GiB
/// machine we target, so the rest of the system keeps running.
pub const MEMORY_LIMIT_BYTES: u64 = 12 << 30;

/// Bytes per pixel: colour and depth (16), the terrain's visibility buffer (20: triangle,
/// weights, depth), the cloud layer and the last preview's (2 × 20: radiance, transmittance,
/// depth), the sky background cache (13) and per-pass masks (2), the tone-mapped image and
/// encoder copies (≤ 32, EXR holds float RGB twice), adaptive sampling's bookkeeping beside
/// the layer it builds (8: span, flag) and its coarse copy (≤ 7), rounded up.
const BYTES_PER_PIXEL: u64 = 140;
/// Bytes per terrain quad: two triangles' indices and screen setup (≈ 150) and one vertex's
/// position, normal, colour and clip coordinates (≈ 60).
const BYTES_PER_QUAD: u64 = 210;
/// Noise textures, majorants, sun-depth grid, sky tables and the program itself.
const FIXED_BYTES: u64 = 64 << 20;

/// An upper estimate of the memory a render of `scene` needs.
pub fn memory_estimate_bytes(scene: &Scene) -> u64 {
    let quads = if scene.terrain.enabled {
        let n = scene.terrain.resolution as u64 + 1;
        n * n
    } else {
        0
    };
    FIXED_BYTES + scene.pixel_count() * BYTES_PER_PIXEL + quads * BYTES_PER_QUAD
}

/// Refuses a scene whose render would need more than [`MEMORY_LIMIT_BYTES`], before anything
/// is allocated; the message names the keys that decide it.
pub fn check_memory(scene: &Scene) -> Result<(), String> {
    let need = memory_estimate_bytes(scene);
    if need <= MEMORY_LIMIT_BYTES {
        return Ok(());
    }
    let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
    Err(format!(
        "render.width × render.height = {} × {} (and terrain.resolution = {}) need an estimated \
         {:.1} GiB, more than the limit of {:.0} GiB: lower the image size",
        scene.render.width,
        scene.render.height,
        scene.terrain.resolution,
        gib(need),
        gib(MEMORY_LIMIT_BYTES)
    ))
}

/// Caches keyed by the parameters they depend on, and the passes.
#[derive(Default)]
pub struct RenderManager {
    /// Divides the `reference` integrator's step bounds (0 or 1 = as documented; 2 = twice as
    /// fine, used to measure the reference's own convergence; 0.5 = twice as coarse).
    pub reference_refinement: f32,
    mesh: Option<(Terrain, Arc<Mesh>)>,
    /// The preview's terrain mesh (every second vertex), built with the mesh.
    preview_mesh: Option<Arc<Mesh>>,
    textures: Option<Arc<CloudTextures>>,
    sky: Option<(SkyKey, Arc<Sky>)>,
    medium: Option<(MediumKey, Arc<CloudMedium>)>,
    sun_grid: Option<(SunGridKey, Arc<SunDepthGrid>)>,
    shading: Option<(ShadingKey, Arc<Vec<Vec3>>)>,
    cloud_layer: Option<(CloudLayerKey, Arc<CloudLayer>)>,
    /// The last preview's cloud layer, for temporal reuse.
    history: Option<CloudHistory>,
    /// The last frame's sky background, for frames from the same camera.
    sky_pass: Option<SkyPass>,
    /// The last frame's terrain visibility buffer, for frames from the same camera.
    visibility: Option<(VisibilityKey, Arc<Visibility>)>,
    grid_id: Option<usize>,
}

/// What the cloud medium (density field + majorants) depends on: the cloud shape parameters
/// and the time, not the optical art terms.
#[derive(Clone, PartialEq)]
struct MediumKey {
    clouds: Clouds,
    time: f64,
    skip_empty: bool,
    /// The grid read (identity: a changed file is a new grid).
    grid: Option<usize>,
}

impl MediumKey {
    fn new(c: &Clouds, time: f64, skip_empty: bool) -> MediumKey {
        let mut clouds = c.clone();
        clouds.albedo = 0.0;
        clouds.phase_g = 0.0;
        clouds.ambient = 0.0;
        clouds.multiscatter = false;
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
    fn drift_to(&self, later: &MediumKey) -> Option<Vec3> {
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

/// How far (in sun-depth-grid cells, per horizontal axis) a preview may shift the last grid
/// with the wind before the grid is rebuilt.
pub const PREVIEW_MAX_DRIFT_CELLS: f32 = 1.0;

/// What the sun-depth grid depends on: the medium, the sun direction, the quality and the
/// resolution (`render.light_steps`).
#[derive(Clone, PartialEq)]
struct SunGridKey {
    medium: MediumKey,
    to_sun: [u32; 3],
    quality: Quality,
    /// Columns per box width of the full-quality grid (from `render.light_steps`).
    columns: usize,
}

/// What the terrain's vertex colours depend on (not the camera): the terrain, the sky, the
/// clouds' shadow (the medium and how the integrator computes sun transmittance).
#[derive(Clone)]
struct ShadingKey {
    terrain: Terrain,
    sky: SkyKey,
    medium: Option<MediumKey>,
    integrator: Integrator,
    light_steps: u32,
    reference_refinement: u32,
    /// The grid actually used (held, so pointer identity is meaningful).
    sun_grid: Option<Arc<SunDepthGrid>>,
    /// Vertices of the mesh shaded (the preview's coarse mesh has fewer).
    vertices: usize,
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
    }
}

/// What the terrain's raster depends on: the camera, the image size, the mesh.
#[derive(Clone, PartialEq)]
struct VisibilityKey {
    camera: crate::scene::CameraSettings,
    size: (u32, u32),
    mesh: Terrain,
    /// Vertices of the mesh drawn (the preview's coarse mesh has fewer).
    vertices: usize,
}

/// The terrain's visibility buffer (see [`crate::raster`]).
struct Visibility {
    triangle: Vec<u32>,
    weights: Vec<Vec3>,
    inv_depth: Vec<f32>,
    triangles_drawn: u64,
}

/// What the background of every pixel depends on.
#[derive(Clone, PartialEq)]
struct SkyPassKey {
    camera: crate::scene::CameraSettings,
    size: (u32, u32),
    sky: SkyKey,
    /// Previews interpolate the sky along rows; a full-quality frame never reuses theirs.
    quality: Quality,
}

/// The background radiance of the pixels a frame computed it for (`computed`); the other
/// entries hold terrain colours and are never read.
struct SkyPass {
    key: SkyPassKey,
    background: Vec<Vec3>,
    computed: Vec<bool>,
}

#[derive(Clone, PartialEq)]
struct SkyKey {
    sun: Sun,
    sky: crate::scene::Sky,
}

/// The mesh depends on the terrain's shape, not its material.
fn mesh_key(t: &Terrain) -> Terrain {
    let mut k = t.clone();
    k.color = [0.0; 3];
    k.diffuse = 0.0;
    k.enabled = true;
    k
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Whether the box `[lo, hi]` lies entirely outside the view frustum: all eight corners beyond
/// one of its planes (near plane, left, right, top, bottom). Conservative: `false` when unsure.
pub fn outside_frustum(view: &View, lo: Vec3, hi: Vec3) -> bool {
    let corners: Vec<Vec3> = (0..8)
        .map(|k| {
            let p = Vec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            );
            view.clip_from_view(view.to_view(p))
        })
        .collect();
    let planes: [fn(Vec3) -> f32; 5] = [
        |c| c.z - crate::raster::NEAR_M,
        |c| c.z - c.x,
        |c| c.z + c.x,
        |c| c.z - c.y,
        |c| c.z + c.y,
    ];
    planes.iter().any(|d| corners.iter().all(|c| d(*c) < 0.0))
}

/// Whether the cloud pass has anything to draw: `Err(reason)` if not; for `shape = "grid"`,
/// the grid (read through a cache, so a file is read once).
pub fn clouds_visible(c: &Clouds) -> Result<Option<Arc<VolGrid>>, String> {
    if !c.enabled {
        return Err("clouds.enabled = false".into());
    }
    if c.shape == CloudShape::Grid {
        let grid = load_grid(c)?;
        if grid.max() <= 0.0 {
            return Err("clouds.grid holds no density".into());
        }
        return Ok(Some(grid));
    }
    if c.density <= 0.0 {
        return Err("clouds.density = 0".into());
    }
    if c.shape == CloudShape::Worley && c.coverage <= 0.0 {
        return Err("clouds.coverage = 0".into());
    }
    Ok(None)
}

/// The `.vol` grid of `clouds.grid`, or an error naming the key.
pub fn load_grid(c: &Clouds) -> Result<Arc<VolGrid>, String> {
    if c.grid.is_empty() {
        return Err("clouds.shape = \"grid\" needs clouds.grid = \"FILE.vol\"".into());
    }
    load_cached(std::path::Path::new(&c.grid)).map_err(|e| format!("clouds.grid: {e}"))
}

/// Checks what a scene needs beyond its key ranges before anything is allocated: the memory
/// estimate, and for `shape = "grid"` a readable, valid grid file.
pub fn check_scene(scene: &Scene) -> Result<(), String> {
    check_memory(scene)?;
    if scene.clouds.shape == CloudShape::Grid {
        load_grid(&scene.clouds)?;
    }
    Ok(())
}

impl RenderManager {
    pub fn new() -> Self {
        Self::default()
    }

    fn mesh(&mut self, t: &Terrain, stats: &mut FrameStats) -> Arc<Mesh> {
        let key = mesh_key(t);
        if let Some((k, m)) = &self.mesh
            && *k == key
        {
            stats.caches.push(("terrain_mesh".into(), "hit".into()));
            return m.clone();
        }
        let m = Arc::new(Mesh::terrain(t));
        self.preview_mesh = m.coarsened(t.resolution as usize).map(Arc::new);
        self.mesh = Some((key, m.clone()));
        stats.caches.push(("terrain_mesh".into(), "rebuilt".into()));
        m
    }

    fn textures(&mut self, seed: u32, stats: &mut FrameStats) -> Arc<CloudTextures> {
        if let Some(t) = &self.textures
            && t.seed == seed
        {
            stats.caches.push(("noise_textures".into(), "hit".into()));
            return t.clone();
        }
        let t = Arc::new(CloudTextures::bake(seed));
        self.textures = Some(t.clone());
        stats
            .caches
            .push(("noise_textures".into(), "rebuilt".into()));
        t
    }

    fn sky(&mut self, scene: &Scene, stats: &mut FrameStats) -> Arc<Sky> {
        let key = SkyKey {
            sun: scene.sun.clone(),
            sky: scene.sky.clone(),
        };
        if let Some((k, s)) = &self.sky
            && *k == key
        {
            stats.caches.push(("sky".into(), "hit".into()));
            return s.clone();
        }
        let s = Arc::new(Sky::new(&scene.sun, scene.sky.model, scene.sky.haze));
        self.sky = Some((key, s.clone()));
        stats.caches.push(("sky".into(), "rebuilt".into()));
        s
    }

    /// The cloud medium at the scene's time (rebuilt when the cloud shape or the time change).
    fn medium(
        &mut self,
        scene: &Scene,
        textures: Option<Arc<CloudTextures>>,
        grid: Option<Arc<VolGrid>>,
        stats: &mut FrameStats,
    ) -> Arc<CloudMedium> {
        let mut key = MediumKey::new(&scene.clouds, scene.render.time, scene.render.skip_empty);
        key.grid = grid.as_ref().map(|g| Arc::as_ptr(g) as usize);
        if let Some((k, m)) = &self.medium
            && *k == key
        {
            stats.caches.push(("cloud_medium".into(), "hit".into()));
            return m.clone();
        }
        let m = match grid {
            Some(g) => CloudMedium::from_grid(g),
            None => CloudMedium::new(&scene.clouds, scene.render.time, textures),
        };
        let m = Arc::new(m.with_skipping(scene.render.skip_empty));
        self.medium = Some((key, m.clone()));
        stats.caches.push(("cloud_medium".into(), "rebuilt".into()));
        m
    }

    /// The τ_sun grid (rebuilt when the medium, the sun or the quality change; a camera move
    /// reuses it).
    fn sun_grid(
        &mut self,
        scene: &Scene,
        medium: &CloudMedium,
        to_sun: Vec3,
        quality: Quality,
        stats: &mut FrameStats,
    ) -> Arc<SunDepthGrid> {
        let columns = SunDepthGrid::columns_for(scene.render.light_steps);
        let key = SunGridKey {
            medium: MediumKey::new(&scene.clouds, scene.render.time, scene.render.skip_empty),
            to_sun: to_sun.to_array().map(f32::to_bits),
            quality,
            columns,
        };
        // A full-quality grid of the same medium, sun and resolution also serves a preview.
        if let Some((k, g)) = &self.sun_grid
            && k.medium == key.medium
            && k.to_sun == key.to_sun
            && k.columns == key.columns
            && (k.quality == quality || k.quality == Quality::Full)
        {
            stats.caches.push(("sun_depth_grid".into(), "hit".into()));
            return g.clone();
        }
        // A preview at a later moment of clouds that only drift reuses the grid, shifted by
        // the wind's displacement, while that stays under `PREVIEW_MAX_DRIFT_CELLS` cells.
        if quality == Quality::Preview
            && let Some((k, g)) = &self.sun_grid
            && k.to_sun == key.to_sun
            && k.columns == key.columns
            && let Some(drift) = k.medium.drift_to(&key.medium)
        {
            let cell = g.cell_size();
            if drift.x.abs() <= PREVIEW_MAX_DRIFT_CELLS * cell.x
                && drift.z.abs() <= PREVIEW_MAX_DRIFT_CELLS * cell.z
            {
                stats
                    .caches
                    .push(("sun_depth_grid".into(), "drifted".into()));
                stats
                    .passes_skipped
                    .push("sun_depth_grid (preview: last grid shifted by the wind)".into());
                return Arc::new(g.drifted(drift));
            }
        }
        let columns = match quality {
            Quality::Full => columns,
            Quality::Preview => columns.min(SunDepthGrid::PREVIEW_CELLS_XZ),
        };
        let g = Arc::new(SunDepthGrid::build_sheared(
            medium,
            to_sun,
            columns,
            SunDepthGrid::SHEARED_CELLS_Y,
        ));
        stats.light_samples += g.samples;
        stats.passes_run.push("sun_depth_grid".into());
        stats
            .caches
            .push(("sun_depth_grid".into(), "rebuilt".into()));
        self.sun_grid = Some((key, g.clone()));
        g
    }

    /// Drops what belongs to one moment of the scene (cloud medium, sun-depth grid, terrain
    /// shading, cloud layer, preview history) and keeps the setup caches (mesh, noise textures,
    /// sky tables) and what depends on the camera only (terrain raster, sky background): the
    /// next frame costs what a frame at a new time costs. Used to time still frames.
    pub fn forget_frame_data(&mut self) {
        self.medium = None;
        self.sun_grid = None;
        self.shading = None;
        self.cloud_layer = None;
        self.history = None;
    }

    /// Renders one frame of a validated scene at full quality.
    pub fn render(&mut self, scene: &Scene) -> Frame {
        self.render_with(scene, Quality::Full)
    }

    /// Renders one frame of a validated scene.
    pub fn render_with(&mut self, scene: &Scene, quality: Quality) -> Frame {
        self.render_frame(scene, quality, &AtomicBool::new(false)).0
    }

    /// Renders one frame unless `cancel` is set meanwhile: the long passes (terrain shading
    /// with marched shadows, the cloud rows) check it, so a frame stops within about one
    /// row's work. Returns `None` when cancelled; nothing partial enters the caches.
    pub fn render_cancellable(
        &mut self,
        scene: &Scene,
        quality: Quality,
        cancel: &AtomicBool,
    ) -> Option<Frame> {
        let (frame, cancelled) = self.render_frame(scene, quality, cancel);
        (!cancelled).then_some(frame)
    }

    fn render_frame(
        &mut self,
        scene: &Scene,
        quality: Quality,
        cancel: &AtomicBool,
    ) -> (Frame, bool) {
        let cancelled = || cancel.load(Ordering::Relaxed);
        let (w, h) = (scene.render.width.max(1), scene.render.height.max(1));
        let n = w as usize * h as usize;
        let mut stats = FrameStats {
            width: w,
            height: h,
            integrator: scene.render.integrator.as_str().into(),
            threads: rayon::current_num_threads() as u64,
            ..Default::default()
        };
        let view = View::new(&scene.camera, w, h);

        // 1. Setup: caches.
        let t_setup = Instant::now();
        let clouds_on = clouds_visible(&scene.clouds);
        // A grid file replaced on disk is a new medium: nothing derived from the old one stays.
        let grid_id = clouds_on
            .as_ref()
            .ok()
            .and_then(|g| g.as_ref().map(|g| Arc::as_ptr(g) as usize));
        if grid_id.is_some() && grid_id != self.grid_id {
            self.forget_frame_data();
        }
        self.grid_id = grid_id;
        let mesh = scene.terrain.enabled.then(|| {
            let full = self.mesh(&scene.terrain, &mut stats);
            match (&self.preview_mesh, quality) {
                // A preview draws the mesh on every second vertex (a quarter of the triangles).
                (Some(coarse), Quality::Preview) if PREVIEW_COARSE_MESH => coarse.clone(),
                _ => full,
            }
        });
        let textures = match (&clouds_on, scene.clouds.shape) {
            (Ok(_), CloudShape::Worley) => Some(self.textures(scene.clouds.seed, &mut stats)),
            _ => None,
        };
        let sky = self.sky(scene, &mut stats);
        stats.setup_ms = ms_since(t_setup);

        let t_frame = Instant::now();
        // 2. Light: the medium at this time, the τ_sun grid.
        let t_light = Instant::now();
        let medium = match &clouds_on {
            Ok(grid) => Some(self.medium(scene, textures, grid.clone(), &mut stats)),
            Err(_) => None,
        };
        let sun_on = sky.sun_irradiance.max_element() > 0.0 && sky.light_dir.y >= 0.0;
        let sun_grid = match (&medium, scene.render.integrator) {
            (Some(m), Integrator::Fast) if sun_on => {
                Some(self.sun_grid(scene, m, sky.light_dir, quality, &mut stats))
            }
            (_, Integrator::Fast) => {
                let why = if medium.is_none() {
                    "no clouds"
                } else {
                    "sun below horizon"
                };
                stats.passes_skipped.push(format!("sun_depth_grid ({why})"));
                None
            }
            _ => None,
        };
        let ctx = medium.as_deref().map(|m| MarchContext {
            integrator: scene.render.integrator,
            medium: m,
            sun_grid: sun_grid.as_deref(),
            to_sun: sky.light_dir,
            sun_irradiance: if sun_on {
                sky.sun_irradiance
            } else {
                Vec3::ZERO
            },
            albedo: scene.clouds.albedo as f32,
            g: scene.clouds.phase_g as f32,
            ambient: sky.ambient_radiance * scene.clouds.ambient as f32,
            multiscatter: scene.clouds.multiscatter,
            powder: scene.clouds.powder,
            view_steps: match quality {
                Quality::Full => scene.render.view_steps,
                Quality::Preview => scene.render.view_steps.min(PREVIEW_MAX_VIEW_STEPS),
            },
            light_steps: scene.render.light_steps,
            reference_refinement: if self.reference_refinement > 0.0 {
                self.reference_refinement
            } else {
                1.0
            },
        });
        stats.light_ms = ms_since(t_light);

        // The frame's radiance buffer (terrain, then sky, then clouds over them).
        let mut color = filled(Vec3::ZERO, n);
        let mut terrain_vis: Option<Arc<Visibility>> = None;

        // 3. Terrain.
        let t_terrain = Instant::now();
        let terrain_culled = scene.render.skip_empty
            && mesh.as_ref().is_some_and(|m| {
                let (lo, hi) = m.bounds();
                outside_frustum(&view, lo, hi)
            });
        match &mesh {
            Some(_) if terrain_culled => stats
                .passes_skipped
                .push("terrain (outside the frame)".into()),
            Some(mesh) => {
                let albedo = Vec3::from_array(scene.terrain.color.map(|c| c as f32))
                    * (scene.terrain.diffuse as f32 / std::f32::consts::PI);
                let key = ShadingKey {
                    terrain: scene.terrain.clone(),
                    sky: SkyKey {
                        sun: scene.sun.clone(),
                        sky: scene.sky.clone(),
                    },
                    medium: medium.as_ref().map(|_| {
                        MediumKey::new(&scene.clouds, scene.render.time, scene.render.skip_empty)
                    }),
                    integrator: scene.render.integrator,
                    light_steps: scene.render.light_steps,
                    reference_refinement: self.reference_refinement.to_bits(),
                    sun_grid: sun_grid.clone(),
                    vertices: mesh.positions.len(),
                };
                let vertex_colors = match &self.shading {
                    Some((k, c)) if *k == key => {
                        stats.caches.push(("terrain_shading".into(), "hit".into()));
                        c.clone()
                    }
                    _ => {
                        let (c, light_samples) =
                            shade_vertices(mesh, albedo, &sky, sun_on, ctx.as_ref(), cancel);
                        stats.light_samples += light_samples;
                        stats
                            .caches
                            .push(("terrain_shading".into(), "rebuilt".into()));
                        let c = Arc::new(c);
                        if !cancelled() {
                            self.shading = Some((key, c.clone()));
                        }
                        c
                    }
                };
                // The raster (which triangle, which weights, which depth per pixel) depends on
                // the camera and the mesh only: a new moment seen from a still camera resolves
                // the new vertex colours through the last frame's visibility buffer.
                let vis_key = VisibilityKey {
                    camera: scene.camera.clone(),
                    size: (w, h),
                    mesh: mesh_key(&scene.terrain),
                    vertices: mesh.positions.len(),
                };
                let vis = match self.visibility.take() {
                    Some((k, v)) if k == vis_key => {
                        stats.caches.push(("terrain_raster".into(), "hit".into()));
                        self.visibility = Some((k, v.clone()));
                        v
                    }
                    old => {
                        // The last frame's buffers when nothing else holds them (a moving
                        // camera rebuilds the raster every frame: no fresh pages; the raster
                        // clears them as it draws).
                        let recycled = old
                            .and_then(|(_, v)| Arc::try_unwrap(v).ok())
                            .filter(|v| v.triangle.len() == n);
                        let mut v = match recycled {
                            Some(v) => v,
                            None => Visibility {
                                triangle: vec![NO_TRIANGLE; n],
                                weights: vec![Vec3::ZERO; n],
                                inv_depth: vec![0.0; n],
                                triangles_drawn: 0,
                            },
                        };
                        let rs = rasterize_visibility(
                            &view,
                            &mesh.positions,
                            &mesh.indices,
                            VisibilityTarget {
                                width: w as usize,
                                height: h as usize,
                                triangle: &mut v.triangle,
                                weights: &mut v.weights,
                                inv_depth: &mut v.inv_depth,
                            },
                        );
                        v.triangles_drawn = rs.triangles_drawn;
                        let v = Arc::new(v);
                        self.visibility = Some((vis_key, v.clone()));
                        stats
                            .caches
                            .push(("terrain_raster".into(), "rebuilt".into()));
                        v
                    }
                };
                resolve(
                    &mesh.indices,
                    &vertex_colors,
                    &vis.triangle,
                    &vis.weights,
                    &mut color,
                );
                stats.triangles_drawn = vis.triangles_drawn;
                terrain_vis = Some(vis);
                stats.passes_run.push("terrain".into());
            }
            None => stats
                .passes_skipped
                .push("terrain (terrain.enabled = false)".into()),
        }
        stats.terrain_ms = ms_since(t_terrain);
        // 1 / view depth of the terrain per pixel (0: none), which bounds the view rays.
        let no_terrain;
        let inv_depth: &[f32] = match &terrain_vis {
            Some(v) => &v.inv_depth,
            None => {
                no_terrain = vec![0.0f32; n];
                &no_terrain
            }
        };

        // 4. Sky, only where no terrain was drawn. The background of a pixel depends on its
        //    ray and the sky only, so for the same camera, size and sky the last frame's values
        //    are copied (a new moment of the clouds with a still camera).
        let t_sky = Instant::now();
        let sky_key = SkyPassKey {
            camera: scene.camera.clone(),
            size: (w, h),
            sky: SkyKey {
                sun: scene.sun.clone(),
                sky: scene.sky.clone(),
            },
            quality,
        };
        let cached = self.sky_pass.take().filter(|p| p.key == sky_key);
        let hit = cached.is_some();
        let mut computed = vec![false; n];
        color
            .par_chunks_mut(w as usize)
            .zip(inv_depth.par_chunks(w as usize))
            .zip(computed.par_chunks_mut(w as usize))
            .enumerate()
            .for_each(|(j, ((row, depth), done))| {
                let dir = |i: usize| view.ray(i as u32, j as u32).dir;
                // Preview: the sky's radiance every `PREVIEW_SKY_STRIDE` columns, linear in
                // between (the orbit camera has no roll, so rows run along the horizon and the
                // sky varies slowly along them); the sun disk stays exact per pixel.
                let mut span = (usize::MAX, Vec3::ZERO, Vec3::ZERO, 1.0f32);
                let mut interpolated = |i: usize| {
                    let i0 = i / PREVIEW_SKY_STRIDE * PREVIEW_SKY_STRIDE;
                    if span.0 != i0 {
                        let i1 = (i0 + PREVIEW_SKY_STRIDE).min(w as usize - 1);
                        let a = sky.sky_radiance(dir(i0));
                        let b = if i1 > i0 {
                            sky.sky_radiance(dir(i1))
                        } else {
                            a
                        };
                        span = (i0, a, b, (i1 - i0).max(1) as f32);
                    }
                    span.1.lerp(span.2, (i - i0) as f32 / span.3)
                };
                for (i, (c, d)) in row.iter_mut().zip(depth).enumerate() {
                    if *d > 0.0 {
                        continue;
                    }
                    let k = j * w as usize + i;
                    *c = match &cached {
                        Some(p) if p.computed[k] => p.background[k],
                        _ if quality == Quality::Preview => interpolated(i) + sky.sun_disk(dir(i)),
                        _ => sky.background(dir(i)),
                    };
                    done[i] = true;
                }
            });
        if hit {
            stats.caches.push(("sky_pass".into(), "hit".into()));
            self.sky_pass = cached;
        } else {
            stats.caches.push(("sky_pass".into(), "rebuilt".into()));
            if !cancelled() {
                // Copied on both threads: 2.8 MB a frame while the camera moves.
                let mut background = Vec::with_capacity(color.len());
                background.par_extend(color.par_iter().copied());
                self.sky_pass = Some(SkyPass {
                    key: sky_key,
                    background,
                    computed,
                });
            }
        }
        stats.passes_run.push("sky".into());
        stats.sky_ms = ms_since(t_sky);

        // 5. Clouds, composited over the background. The cloud layer (in-scattered radiance
        //    and transmittance per pixel) does not depend on the terrain's colour, so it is
        //    kept and reused when only that (or the exposure) changed.
        let t_clouds = Instant::now();
        let clouds_culled = scene.render.skip_empty
            && ctx
                .as_ref()
                .is_some_and(|c| outside_frustum(&view, c.medium.bounds.min, c.medium.bounds.max));
        match (&ctx, &clouds_on) {
            (Some(_), _) if clouds_culled => stats
                .passes_skipped
                .push("clouds (cloud box outside the frame)".into()),
            (Some(ctx), _) => {
                let key = CloudLayerKey::new(scene, quality, self.reference_refinement);
                let layer = match &self.cloud_layer {
                    Some((k, layer)) if *k == key => {
                        stats.caches.push(("cloud_layer".into(), "hit".into()));
                        stats.passes_skipped.push(
                            "clouds (cloud layer reused: only terrain colour changed)".into(),
                        );
                        layer.clone()
                    }
                    _ => {
                        let footprint = if scene.render.skip_empty {
                            screen_footprint(&view, ctx.medium.bounds.min, ctx.medium.bounds.max)
                        } else {
                            None
                        };
                        let temporal = quality == Quality::Preview
                            && scene.render.integrator == Integrator::Fast
                            && scene.render.temporal_reuse;
                        let history_key = temporal.then(|| CloudHistory::key_of(scene));
                        let reuse = match (&self.history, &history_key) {
                            (Some(h), Some(k)) => h.reprojection(k, &view, scene),
                            _ => None,
                        };
                        let tolerance = scene.render.adaptive_tolerance as f32;
                        let stride = adaptive::adaptive_stride(h as usize);
                        let adaptive = scene.render.integrator == Integrator::Fast
                            && tolerance > 0.0
                            && stride > 1
                            && reuse.is_none();
                        let layer = Arc::new(if adaptive {
                            adaptive::march_adaptive(
                                &view, ctx, inv_depth, footprint, stride, tolerance, cancel,
                            )
                        } else {
                            march_cloud_layer(
                                &view,
                                ctx,
                                inv_depth,
                                footprint,
                                reuse.as_ref(),
                                cancel,
                            )
                        });
                        let phase = reuse.as_ref().map_or(0, |r| r.phase_index + 1);
                        if let Some(k) = history_key
                            && !cancelled()
                        {
                            self.history = Some(CloudHistory {
                                key: k,
                                view,
                                time: scene.render.time,
                                wind: scene.clouds.wind_velocity().as_vec3(),
                                phase: phase % INTERLEAVE.len(),
                                layer: layer.clone(),
                            });
                        }
                        stats.pixels_reprojected = layer.reprojected;
                        stats.pixels_interpolated = layer.interpolated;
                        if layer.reprojected > 0 {
                            stats.passes_skipped.push(format!(
                                "clouds: {} pixels reprojected from the last preview",
                                layer.reprojected
                            ));
                        }
                        stats.view_rays = layer.view_rays;
                        stats.density_samples = layer.density_samples;
                        stats.light_samples += layer.light_samples;
                        stats.caches.push(("cloud_layer".into(), "rebuilt".into()));
                        stats.passes_run.push("clouds".into());
                        if !cancelled() {
                            self.cloud_layer = Some((key, layer.clone()));
                        }
                        layer
                    }
                };
                layer.composite_over(&mut color);
            }
            (None, Err(why)) => stats.passes_skipped.push(format!("clouds ({why})")),
            (None, Ok(_)) => stats.passes_skipped.push("clouds".into()),
        }
        stats.clouds_ms = ms_since(t_clouds);
        stats.total_ms = ms_since(t_frame);
        let frame = Frame {
            width: w,
            height: h,
            radiance: color,
            stats,
        };
        (frame, cancelled())
    }
}

/// What the cloud layer of a frame depends on: everything but the terrain's colour and the
/// exposure (the terrain's *depth* bounds the view rays, so its shape and the camera count).
#[derive(Clone, PartialEq)]
struct CloudLayerKey {
    scene: Scene,
    quality: Quality,
    reference_refinement: u32,
}

impl CloudLayerKey {
    fn new(scene: &Scene, quality: Quality, reference_refinement: f32) -> CloudLayerKey {
        let mut scene = scene.clone();
        scene.terrain.color = [0.0; 3];
        scene.terrain.diffuse = 0.0;
        scene.render.exposure = 1.0;
        CloudLayerKey {
            scene,
            quality,
            reference_refinement: reference_refinement.to_bits(),
        }
    }
}

/// The clouds of one frame, separable from what lies behind them: a pixel's final radiance is
/// `radiance + transmittance · background`.
pub struct CloudLayer {
    width: usize,
    /// Per pixel; [`CloudPixel::CLEAR`] where no ray entered the cloud box.
    pixels: Vec<CloudPixel>,
    view_rays: u64,
    /// Pixels taken from the previous preview by reprojection instead of a march.
    reprojected: u64,
    /// Pixels interpolated from their neighbours by adaptive sampling instead of a march.
    interpolated: u64,
    density_samples: u64,
    light_samples: u64,
}

/// One pixel of the cloud layer: what the clouds add in front of the background and how much
/// of the background they let through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct CloudPixel {
    /// In-scattered radiance toward the eye (linear RGB).
    pub radiance: Vec3,
    pub transmittance: f32,
    /// Distance from the eye to the cloud along the ray (see
    /// [`crate::volume::march::RayResult::depth`]); zero where no ray entered the cloud box.
    pub depth: f32,
}

impl CloudPixel {
    /// A pixel whose ray does not meet the clouds.
    pub const CLEAR: CloudPixel = CloudPixel {
        radiance: Vec3::ZERO,
        transmittance: 1.0,
        depth: 0.0,
    };
}

impl CloudLayer {
    fn composite_over(&self, background: &mut [Vec3]) {
        background
            .par_chunks_mut(self.width)
            .zip(self.pixels.par_chunks(self.width))
            .for_each(|(row, cloud)| {
                for (px, c) in row.iter_mut().zip(cloud) {
                    if c.transmittance < 1.0 || c.radiance != Vec3::ZERO {
                        *px = c.radiance + *px * c.transmittance;
                    }
                }
            });
    }
}

/// Pixel rectangle `[x0, x1) × [y0, y1)` outside which no pixel centre's ray can meet the box
/// `[lo, hi]`: the bounding rectangle of the projected corners (the projection of a convex body
/// in front of the eye is the hull of its projected corners), widened by one pixel for
/// rounding. `None` (= the whole frame) when a corner lies behind the near plane.
pub fn screen_footprint(view: &View, lo: Vec3, hi: Vec3) -> Option<[u32; 4]> {
    let (mut x_lo, mut y_lo) = (f32::INFINITY, f32::INFINITY);
    let (mut x_hi, mut y_hi) = (f32::NEG_INFINITY, f32::NEG_INFINITY);
    for k in 0..8 {
        let p = Vec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        );
        let clip = view.clip_from_view(view.to_view(p));
        if clip.z.is_nan() || clip.z <= crate::raster::NEAR_M {
            return None;
        }
        let (x, y) = view.screen_from_clip(clip);
        x_lo = x_lo.min(x);
        x_hi = x_hi.max(x);
        y_lo = y_lo.min(y);
        y_hi = y_hi.max(y);
    }
    let clamp = |v: f32, n: u32| v.clamp(0.0, n as f32) as u32;
    Some([
        clamp(x_lo.floor() - 1.0, view.width),
        clamp(x_hi.ceil() + 1.0, view.width),
        clamp(y_lo.floor() - 1.0, view.height),
        clamp(y_hi.ceil() + 1.0, view.height),
    ])
}

/// `n` copies of `value`, written on all threads: a frame allocates a few buffers of some MB
/// (colour, cloud layer), and filled on one thread they took 2–3 % of an orbit frame.
pub(crate) fn filled<T: Copy + Send + Sync>(value: T, n: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    v.par_extend(rayon::iter::repeat_n(value, n));
    v
}

/// Where the view ray of a pixel runs inside the cloud box, bounded by the terrain, in view
/// depths along the direction scaled to unit view depth ([`View::depth_dir`]). Adaptive
/// sampling needs every pixel's span but marches few of them, so the normalized ray (a square
/// root and a division more) is made only for those that are marched.
#[derive(Clone, Copy, Debug)]
struct PixelSegment {
    /// The pixel's direction with `forward · d = 1`.
    depth_dir: glam::Vec3A,
    /// View depths of the box entry and exit (entry < exit).
    depth0: f32,
    depth1: f32,
}

impl PixelSegment {
    /// The pixel `(i, j)`'s segment (`inv_depth` = 1 / the terrain's view depth at the pixel,
    /// 0 where there is none); `None` when the ray does not meet the box in front of the
    /// terrain.
    #[inline]
    fn of_pixel(
        view: &View,
        ctx: &MarchContext<'_>,
        inv_depth: f32,
        i: usize,
        j: usize,
    ) -> Option<PixelSegment> {
        let depth_dir = view.depth_dir(i as u32, j as u32);
        let (depth0, mut depth1) =
            ctx.medium
                .bounds
                .intersect_lanes(view.eye.into(), depth_dir, f32::INFINITY)?;
        // The terrain bounds the ray at its view depth (a division only where it does).
        if inv_depth > 0.0 && depth1 * inv_depth > 1.0 {
            depth1 = 1.0 / inv_depth;
        }
        (depth1 > depth0).then_some(PixelSegment {
            depth_dir,
            depth0,
            depth1,
        })
    }

    /// Length of the ray inside the box (m).
    #[inline]
    fn span_m(&self) -> f32 {
        (self.depth1 - self.depth0) * self.depth_dir.length()
    }

    /// The normalized view ray and the box entry and exit distances along it (m).
    #[inline]
    fn ray(&self, view: &View) -> (crate::math::Ray, f32, f32) {
        let len = self.depth_dir.length();
        let ray = crate::math::Ray {
            origin: view.eye,
            dir: (self.depth_dir * len.recip()).into(),
        };
        (ray, self.depth0 * len, self.depth1 * len)
    }
}

/// Marches every pixel's view ray through the cloud box, bounded by the terrain's depth
/// (`inv_depth` = 1/view depth, 0 where no terrain); only inside `footprint` when given.
fn march_cloud_layer(
    view: &View,
    ctx: &MarchContext<'_>,
    inv_depth: &[f32],
    footprint: Option<[u32; 4]>,
    history: Option<&Reprojection<'_>>,
    cancel: &AtomicBool,
) -> CloudLayer {
    let (w, h) = (view.width as usize, view.height as usize);
    let [x0, x1, y0, y1] = footprint.unwrap_or([0, view.width, 0, view.height]);
    let mut pixels = filled(CloudPixel::CLEAR, w * h);
    let mut reused = vec![false; w * h];
    let counts: [u64; 4] = pixels
        .par_chunks_mut(w)
        .zip(inv_depth.par_chunks(w))
        .zip(reused.par_chunks_mut(w))
        .enumerate()
        .filter(|(j, _)| (y0..y1).contains(&(*j as u32)))
        .map(|(j, ((row, depth), reused_row))| {
            let mut c = [0u64; 4];
            if cancel.load(Ordering::Relaxed) {
                return c;
            }
            for i in x0 as usize..x1 as usize {
                let Some(seg) = PixelSegment::of_pixel(view, ctx, depth[i], i, j) else {
                    continue;
                };
                let (ray, t0, t1) = seg.ray(view);
                if let Some(hist) = history
                    && !hist.marches(i, j)
                    && let Some(px) = hist.lookup(i, j, &ray, t0, t1)
                {
                    row[i] = px;
                    reused_row[i] = true;
                    c[3] += 1;
                    continue;
                }
                let r = ctx.march(&ray, t0, t1, pixel_jitter(i as u32, j as u32, 0));
                row[i] = CloudPixel {
                    radiance: r.radiance,
                    transmittance: r.transmittance,
                    depth: r.depth,
                };
                c[0] += 1;
                c[1] += r.density_samples as u64;
                c[2] += r.light_samples as u64;
            }
            c
        })
        .reduce(|| [0; 4], |a, b| std::array::from_fn(|k| a[k] + b[k]));
    if let Some(hist) = history {
        clamp_to_fresh_neighbours(hist, w, h, &reused, &mut pixels);
    }
    CloudLayer {
        width: w,
        pixels,
        view_rays: counts[0],
        density_samples: counts[1],
        light_samples: counts[2],
        reprojected: counts[3],
        interpolated: 0,
    }
}

/// Clamps every reprojected pixel's radiance (per channel) and transmittance to the range of
/// the pixels marched this frame in its 3 × 3 neighbourhood (two to four of them: one pixel of
/// each 2 × 2 block is marched). Where the reprojection brought over something the current frame
/// does not show nearby — a cloud edge seen from a moved camera, a wrong depth — the clamp
/// removes it; in smooth regions it changes nothing (the neighbourhood clamp of temporal
/// antialiasing).
fn clamp_to_fresh_neighbours(
    hist: &Reprojection<'_>,
    w: usize,
    h: usize,
    reused: &[bool],
    pixels: &mut [CloudPixel],
) {
    // The clamp reads only the pixels marched this frame, one of each 2 × 2 block, and never
    // writes them: a quarter-size copy of their radiance and transmittance is all it needs
    // (copying the whole layer had been 3 % of an orbit frame, on one thread).
    let (px, py) = hist.phase;
    let (cw, ch) = (
        w.saturating_sub(px).div_ceil(2),
        h.saturating_sub(py).div_ceil(2),
    );
    let mut fresh = filled((Vec3::ZERO, 0.0f32), cw * ch);
    fresh
        .par_chunks_mut(cw.max(1))
        .enumerate()
        .for_each(|(r, out)| {
            let row = &pixels[(py + 2 * r) * w..][..w];
            for (o, p) in out.iter_mut().zip(row.iter().skip(px).step_by(2)) {
                *o = (p.radiance, p.transmittance);
            }
        });
    pixels.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        for i in 0..w {
            if !reused[j * w + i] {
                continue;
            }
            let (mut l_lo, mut l_hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
            let (mut t_lo, mut t_hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for y in j.saturating_sub(1)..(j + 2).min(h) {
                for x in i.saturating_sub(1)..(i + 2).min(w) {
                    if hist.marches(x, y) {
                        let (radiance, transmittance) = fresh[(y - py) / 2 * cw + (x - px) / 2];
                        l_lo = l_lo.min(radiance);
                        l_hi = l_hi.max(radiance);
                        t_lo = t_lo.min(transmittance);
                        t_hi = t_hi.max(transmittance);
                    }
                }
            }
            if t_lo <= t_hi {
                row[i].radiance = row[i].radiance.clamp(l_lo, l_hi);
                row[i].transmittance = row[i].transmittance.clamp(t_lo, t_hi);
            }
        }
    });
}

/// Interleaved pixels of temporal reuse: a preview frame marches one pixel of every 2 × 2
/// block, in this order over four frames, and reprojects the other three from the last
/// preview.
const INTERLEAVE: [(usize, usize); 4] = [(0, 0), (1, 1), (1, 0), (0, 1)];

/// The last preview's cloud layer and where it was seen from: the source of temporal reuse.
struct CloudHistory {
    /// The frame's scene with the camera and the time left out.
    key: CloudLayerKey,
    view: View,
    time: f64,
    wind: Vec3,
    /// Position in [`INTERLEAVE`] of the pixels that frame marched.
    phase: usize,
    layer: Arc<CloudLayer>,
}

/// How a preview frame reuses the last one: the pixels of this frame's phase are marched, the
/// others are looked up where their cloud was in the last frame, moved by the wind.
struct Reprojection<'a> {
    prev: &'a View,
    layer: &'a CloudLayer,
    /// The wind's displacement of the clouds since the last frame (world metres).
    drift: Vec3,
    phase: (usize, usize),
    /// Index of `phase` in [`INTERLEAVE`].
    phase_index: usize,
}

impl CloudHistory {
    fn key_of(scene: &Scene) -> CloudLayerKey {
        let mut s = scene.clone();
        s.camera = Scene::default().camera;
        s.render.time = 0.0;
        CloudLayerKey::new(&s, Quality::Preview, 0.0)
    }

    /// How the frame of `scene` seen through `view` reuses this one, if it can: the same
    /// scene but for the camera and the time, the same image size, at most
    /// `TEMPORAL_MAX_GAP_S` apart in time and with the eye moved by at most
    /// `TEMPORAL_MAX_EYE_MOVE` of its distance to the pivot.
    fn reprojection(
        &self,
        key: &CloudLayerKey,
        view: &View,
        scene: &Scene,
    ) -> Option<Reprojection<'_>> {
        let dt = scene.render.time - self.time;
        let moved = (view.eye - self.view.eye).length();
        let ok = self.key == *key
            && (self.view.width, self.view.height) == (view.width, view.height)
            && dt.abs() <= TEMPORAL_MAX_GAP_S
            && moved <= TEMPORAL_MAX_EYE_MOVE * scene.camera.distance as f32;
        if !ok {
            return None;
        }
        let phase_index = self.phase;
        Some(Reprojection {
            prev: &self.view,
            layer: &self.layer,
            drift: self.wind * dt as f32,
            phase: INTERLEAVE[phase_index],
            phase_index,
        })
    }
}

/// Fixed-point iterations of the reprojected depth (1 = the last frame's depth at this pixel).
const REPROJECTION_ITERATIONS: usize = 1;

/// Temporal reuse applies between previews at most this far apart in scene time (s).
pub const TEMPORAL_MAX_GAP_S: f64 = 1.0;
/// … and with the eye moved by at most this fraction of the camera distance.
pub const TEMPORAL_MAX_EYE_MOVE: f32 = 0.1;

impl Reprojection<'_> {
    fn marches(&self, i: usize, j: usize) -> bool {
        (i & 1, j & 1) == self.phase
    }

    /// The last frame's (radiance, transmittance, depth) for this frame's pixel `(i, j)`,
    /// whose ray meets the cloud box over `[t0, t1]`; `None` when that point was outside
    /// the last frame or its box (then the pixel is marched).
    ///
    /// The cloud point is the ray at the last frame's depth for this pixel (a second fixed-point
    /// step with the depth found at the reprojected position changed the orbit's error by
    /// 0.02 % and cost a tenth of the lookups' time, so `REPROJECTION_ITERATIONS` is 1); the
    /// point moved by `drift` since the last frame, so the last frame saw it at `p − drift`. Radiance and transmittance are
    /// interpolated bilinearly, the depth is taken from the nearest pixel (depths of
    /// neighbouring pixels can belong to different clouds).
    fn lookup(
        &self,
        i: usize,
        j: usize,
        ray: &crate::math::Ray,
        t0: f32,
        t1: f32,
    ) -> Option<CloudPixel> {
        let (w, h) = (self.prev.width as usize, self.prev.height as usize);
        let last = &self.layer.pixels;
        let mut z = last[j * w + i].depth;
        if z <= 0.0 {
            z = 0.5 * (t0 + t1);
        }
        let mut out = None;
        for _ in 0..REPROJECTION_ITERATIONS {
            let p = ray.at(z.clamp(t0, t1)) - self.drift;
            let clip = self.prev.clip_from_view(self.prev.to_view(p));
            if clip.z.is_nan() || clip.z <= crate::raster::NEAR_M {
                return None;
            }
            let (sx, sy) = self.prev.screen_from_clip(clip);
            let (fx, fy) = (sx - 0.5, sy - 0.5);
            if !(fx >= 0.0 && fy >= 0.0 && fx <= (w - 1) as f32 && fy <= (h - 1) as f32) {
                return None;
            }
            let (xa, ya) = (
                (fx as usize).min(w.saturating_sub(2)),
                (fy as usize).min(h.saturating_sub(2)),
            );
            let (xb, yb) = ((xa + 1).min(w - 1), (ya + 1).min(h - 1));
            let (ax, ay) = (fx - xa as f32, fy - ya as f32);
            let near = (if ay < 0.5 { ya } else { yb }) * w + if ax < 0.5 { xa } else { xb };
            let zn = last[near].depth;
            if zn <= 0.0 {
                // The last frame's ray there missed the box: no cloud to bring over.
                return None;
            }
            // That cloud point, now (moved by the wind), as a distance along this ray.
            let (xn, yn) = ((near % w) as u32, (near / w) as u32);
            let zn = (self.prev.ray(xn, yn).at(zn) + self.drift - ray.origin).length();
            let [k00, k10, k01, k11] = [ya * w + xa, ya * w + xb, yb * w + xa, yb * w + xb];
            let wts = [
                (1.0 - ax) * (1.0 - ay),
                ax * (1.0 - ay),
                (1.0 - ax) * ay,
                ax * ay,
            ];
            let mut px = CloudPixel {
                radiance: Vec3::ZERO,
                transmittance: 0.0,
                depth: zn,
            };
            for (k, wt) in [k00, k10, k01, k11].into_iter().zip(wts) {
                let c = &last[k];
                px.radiance += c.radiance * wt;
                px.transmittance += c.transmittance * wt;
            }
            out = Some(px);
            z = zn;
        }
        out
    }
}

/// Gouraud vertex colours: `albedo/π·(max(0, N·L)·E_sun·T_cloud + E_sky·(1 + N_y)/2)`, where
/// `albedo` already includes 1/π. Returns the colours and the light samples taken.
fn shade_vertices(
    mesh: &Mesh,
    albedo_over_pi: Vec3,
    sky: &Sky,
    sun_on: bool,
    ctx: Option<&MarchContext<'_>>,
    cancel: &AtomicBool,
) -> (Vec<Vec3>, u64) {
    let shaded: Vec<(Vec3, u32)> = mesh
        .positions
        .par_iter()
        .zip(mesh.normals.par_iter())
        .map(|(p, nrm)| {
            let ambient = sky.ambient_irradiance * (0.5 * (1.0 + nrm.y));
            let cos = nrm.dot(sky.light_dir).max(0.0);
            let (t_cloud, samples) = match ctx {
                _ if cancel.load(Ordering::Relaxed) => (0.0, 0),
                Some(ctx) if sun_on && cos > 0.0 => ctx.sun_transmittance_from(*p),
                _ => (1.0, 0),
            };
            let direct = if sun_on {
                sky.sun_irradiance * (cos * t_cloud)
            } else {
                Vec3::ZERO
            };
            (albedo_over_pi * (direct + ambient), samples)
        })
        .collect();
    let samples = shaded.iter().map(|s| s.1 as u64).sum();
    (shaded.into_iter().map(|s| s.0).collect(), samples)
}
