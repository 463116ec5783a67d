//! Setup: what outlives frames and is built once per setting — the terrain mesh (and its
//! coarse preview copy), the baked cloud noise textures, the sky tables — and what the cloud
//! pass has to draw at all.

use std::sync::Arc;

use super::cache::{Cache, CacheEvent, NoClouds, SkyKey, mesh_key};
use super::{FrameStats, Quality, RenderManager};
use crate::scene::{CloudShape, Clouds, Scene, SkyModel, Terrain};
use crate::sky::{AtmosphereTables, Sky};
use std::collections::HashMap;
use std::ops::Range;

use rayon::prelude::*;

use crate::terrain::lod::{self, BlockShape, HeightTile, LatticeIndex, LevelErrors, LodView};
use crate::terrain::{Ground, HeightmapError, Mesh, load_heightmap};
use crate::volume::density::CloudTextures;
use crate::volume::vdb::{self, Placement};
use crate::volume::vol_file::{VolError, VolGrid, load_cached};

/// Whether previews draw the terrain on every second vertex.
pub const PREVIEW_COARSE_MESH: bool = true;

/// The horizon terrain's screen-space error bound (px, `terrain.lod`).
pub const LOD_TOLERANCE_PX: f64 = 1.0;

/// The eye's sky is built for altitudes this far apart (m): the horizon's dip changes by a
/// hundredth of a pixel between them.
const EYE_SKY_ALTITUDE_STEP_M: f64 = 25.0;

/// Frames a built block of the horizon terrain is kept unused, so a camera that returns
/// finds it.
pub(super) const LOD_KEEP_FRAMES: u64 = 16;

/// Whether a frame rasterizes the terrain to the horizon (`terrain.lod`); the `path`
/// integrator traces its own nested lattices of the same ground instead
/// ([`crate::terrain::nested`]).
pub(super) fn lod_drawn(scene: &Scene) -> bool {
    scene.terrain.lod && scene.render.integrator != crate::scene::Integrator::Path
}

/// The horizon terrain (`terrain.lod`): its ground, the levels' errors, the blocks built
/// lately and the mesh they were last joined into.
pub(super) struct LodTerrain {
    key: Terrain,
    map_id: Option<usize>,
    ground: Ground,
    errors: LevelErrors,
    /// Built blocks and the generation that last drew them.
    built: HashMap<BlockShape, (u64, Arc<Mesh>)>,
    /// The heights of the blocks built lately (level, block), for their next shapes.
    tiles: HashMap<(u8, LatticeIndex), (u64, Arc<HeightTile>)>,
    joined: Option<LodMesh>,
}

/// The horizon terrain's blocks around one camera, joined into one mesh.
#[derive(Clone)]
pub(super) struct LodMesh {
    /// The blocks drawn and their vertices in the mesh.
    pub blocks: Arc<Vec<(BlockShape, Range<usize>)>>,
    pub mesh: Arc<Mesh>,
    /// Counts the joined meshes: the raster's and the shading's caches are keyed by it.
    pub generation: u64,
    /// The error bound the levels meet (px, [`lod::LodSelection::error_px`]).
    pub error_px: f64,
    /// The finest and coarsest levels.
    pub levels: [u32; 2],
}

/// Where a frame's cloud density comes from.
#[derive(Clone, Debug)]
pub enum CloudSource {
    /// The procedural field (`worley` or `uniform`).
    Procedural,
    /// A static σt grid (`shape = "grid"`), read once through a cache.
    Grid(Arc<VolGrid>),
}

/// What the cloud pass has to draw.
#[derive(Clone, Debug)]
pub enum CloudsToDraw {
    /// Clouds from this source.
    Draw(CloudSource),
    /// Nothing, for this ordinary reason.
    Nothing(NoClouds),
    /// The density grid could not be read.
    Unreadable(GridError),
}

impl CloudsToDraw {
    /// The grid, when the clouds come from one.
    pub fn grid(&self) -> Option<&Arc<VolGrid>> {
        match self {
            CloudsToDraw::Draw(CloudSource::Grid(g)) => Some(g),
            _ => None,
        }
    }
}

/// What the cloud pass of `c` draws; for `shape = "grid"` the grid is read through a cache, so
/// a file is read once.
pub fn clouds_to_draw(c: &Clouds) -> CloudsToDraw {
    if !c.enabled {
        return CloudsToDraw::Nothing(NoClouds::Disabled);
    }
    if c.shape == CloudShape::Grid {
        return match load_grid(c) {
            Err(e) => CloudsToDraw::Unreadable(e),
            Ok(grid) if grid.max() <= 0.0 => CloudsToDraw::Nothing(NoClouds::EmptyGrid),
            Ok(grid) => CloudsToDraw::Draw(CloudSource::Grid(grid)),
        };
    }
    if c.density <= 0.0 {
        return CloudsToDraw::Nothing(NoClouds::ZeroDensity);
    }
    if c.shape == CloudShape::Worley && c.coverage <= 0.0 {
        return CloudsToDraw::Nothing(NoClouds::ZeroCoverage);
    }
    CloudsToDraw::Draw(CloudSource::Procedural)
}

/// Why `clouds.shape = "grid"` has no grid to draw.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GridError {
    /// No file named.
    #[error("clouds.shape = \"grid\" needs clouds.grid = \"FILE.vol\"")]
    NoFile,
    /// The file could not be read or is not a valid grid.
    #[error("clouds.grid: {0}")]
    Unreadable(VolError),
}

/// The grid of `clouds.grid` (`.vol`, or `.vdb` placed by the `clouds.grid_*` keys), or an
/// error naming the key.
pub fn load_grid(c: &Clouds) -> Result<Arc<VolGrid>, GridError> {
    if c.grid.is_empty() {
        return Err(GridError::NoFile);
    }
    let path = std::path::Path::new(&c.grid);
    let is_vdb = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("vdb"));
    if is_vdb {
        let placement = Placement {
            metres_per_unit: c.grid_scale_m,
            up: c.grid_up,
            bottom_m: c.altitude,
            sigma_t_per_density: c.grid_density_scale,
        };
        vdb::load_cached(path, &placement)
    } else {
        load_cached(path, c.grid_density_scale)
    }
    .map_err(GridError::Unreadable)
}

/// The setup caches a frame reads.
pub(super) struct Setup {
    pub clouds: CloudsToDraw,
    /// The mesh to draw (the coarse copy in a preview, the levels around the camera with
    /// `terrain.lod`), when the terrain is on.
    pub mesh: Option<Arc<Mesh>>,
    /// The horizon terrain's blocks (`None`: the patch lattice).
    pub lod: Option<LodMesh>,
    /// Why there is no mesh although the terrain is on: its heightmap cannot be read.
    pub terrain_error: Option<HeightmapError>,
    /// The noise textures, for procedural Worley clouds.
    pub textures: Option<Arc<CloudTextures>>,
    pub sky: Arc<Sky>,
}

impl RenderManager {
    /// The setup caches for `scene`, built where missing or stale.
    pub(super) fn setup(
        &mut self,
        scene: &Scene,
        quality: Quality,
        stats: &mut FrameStats,
    ) -> Setup {
        let clouds = clouds_to_draw(&scene.clouds);
        // A grid file replaced on disk is a new medium: nothing derived from the old one stays.
        let grid_id = clouds.grid().map(|g| Arc::as_ptr(g) as usize);
        if grid_id.is_some() && grid_id != self.grid_id {
            self.forget_frame_data();
        }
        self.grid_id = grid_id;
        let mut terrain_error = None;
        let mut lod = None;
        let mesh = match scene.terrain.enabled.then(|| {
            if lod_drawn(scene) {
                self.lod_mesh(scene, stats).map(|l| {
                    let m = l.mesh.clone();
                    lod = Some(l);
                    m
                })
            } else {
                self.mesh(&scene.terrain, stats)
            }
        }) {
            Some(Ok(m)) if lod.is_some() => Some(m),
            Some(Ok(full)) => Some(match (&self.preview_mesh, quality) {
                // A preview draws the mesh on every second vertex (a quarter of the triangles).
                (Some(coarse), Quality::Preview) if PREVIEW_COARSE_MESH => coarse.clone(),
                _ => full,
            }),
            Some(Err(e)) => {
                terrain_error = Some(e);
                None
            }
            None => None,
        };
        let textures = match (&clouds, scene.clouds.shape) {
            (CloudsToDraw::Draw(_), CloudShape::Worley) => {
                Some(self.textures(scene.clouds.seed, stats))
            }
            _ => None,
        };
        let sky = self.sky(scene, stats);
        let sky = self.eye_sky(scene, sky, stats);
        if let Some(l) = &lod {
            stats.terrain_error_px = Some(l.error_px);
            stats.terrain_levels = Some(l.levels);
        }
        self.drawn_mesh = mesh
            .clone()
            .map(|m| (lod.as_ref().map(|l| l.generation), m));
        Setup {
            clouds,
            mesh,
            lod,
            terrain_error,
            textures,
            sky,
        }
    }

    fn mesh(&mut self, t: &Terrain, stats: &mut FrameStats) -> Result<Arc<Mesh>, HeightmapError> {
        let key = mesh_key(t);
        let map = load_heightmap(t)?;
        let map_id = map.as_ref().map(|m| Arc::as_ptr(m) as usize);
        if map_id != self.heightmap_id {
            self.forget_frame_data();
            self.visibility = None;
        }
        if let Some((k, m)) = &self.mesh
            && *k == key
            && map_id == self.heightmap_id
        {
            stats.caches.push((Cache::TerrainMesh, CacheEvent::Hit));
            return Ok(m.clone());
        }
        self.heightmap_id = map_id;
        let started = std::time::Instant::now();
        let m = Arc::new(Mesh::terrain(t, map.clone()));
        self.preview_mesh = m.coarsened(t.resolution as usize).map(Arc::new);
        log::debug!("terrain mesh built in {:.1} ms", ms_since(started));
        self.mesh = Some((key, m.clone()));
        stats.caches.push((Cache::TerrainMesh, CacheEvent::Rebuilt));
        Ok(m)
    }

    /// The horizon terrain's blocks in the scene's view, joined into one mesh: blocks are
    /// built where missing, the rest reused.
    fn lod_mesh(
        &mut self,
        scene: &Scene,
        stats: &mut FrameStats,
    ) -> Result<LodMesh, HeightmapError> {
        let t = &scene.terrain;
        let key = mesh_key(t);
        let map = load_heightmap(t)?;
        let map_id = map.as_ref().map(|m| Arc::as_ptr(m) as usize);
        let stale = self
            .lod
            .as_ref()
            .is_none_or(|l| l.key != key || l.map_id != map_id);
        if stale {
            let started = std::time::Instant::now();
            // The errors are sampled where the ground has features: a map's square (its
            // edges extend flat beyond), or the noise around the origin.
            let sample_half_m = if map.is_some() {
                0.5 * if t.heightmap_extent_m > 0.0 {
                    t.heightmap_extent_m
                } else {
                    t.extent
                }
            } else {
                30_000.0
            };
            let ground = Ground::new(t, map).bent(t.planet_radius_m);
            let errors = LevelErrors::measure(&ground, sample_half_m);
            log::debug!(
                "terrain level errors measured in {:.1} ms: {:?}",
                ms_since(started),
                errors.vertical_m
            );
            self.lod = Some(LodTerrain {
                key,
                map_id,
                ground,
                errors,
                built: HashMap::new(),
                tiles: HashMap::new(),
                joined: None,
            });
        }
        let Some(state) = self.lod.as_mut() else {
            unreachable!("the horizon terrain was just set")
        };
        let view = crate::camera::View::new(
            &scene.camera,
            scene.render.width.max(1),
            scene.render.height.max(1),
        );
        let lod_view = LodView::of(&view, LOD_TOLERANCE_PX);
        let reach = lod::reach_m(
            lod_view.eye.y,
            state.errors.max_y,
            state.ground.planet_radius_m(),
        );
        let selection = lod::select(&lod_view, &state.errors, reach);
        let levels = &selection.levels;
        let keys: Vec<BlockShape> = lod::select_blocks(levels, &state.ground, &state.errors, &view)
            .iter()
            .map(lod::BlockKey::shape)
            .collect();
        if let Some(joined) = &state.joined
            && joined.blocks.len() == keys.len()
            && joined.blocks.iter().zip(&keys).all(|((a, _), b)| a == b)
        {
            stats.caches.push((Cache::TerrainMesh, CacheEvent::Hit));
            return Ok(joined.clone());
        }
        let started = std::time::Instant::now();
        self.lod_generation += 1;
        let generation = self.lod_generation;
        let missing: Vec<BlockShape> = keys
            .iter()
            .filter(|k| !state.built.contains_key(k))
            .copied()
            .collect();
        // The ground is evaluated once per block, whatever shapes the moving levels cut it to.
        let mut tiles_missing: Vec<(u8, LatticeIndex)> = missing
            .iter()
            .map(|k| (k.level, k.block))
            .filter(|t| !state.tiles.contains_key(t))
            .collect();
        tiles_missing.sort_unstable();
        tiles_missing.dedup();
        let ground = &state.ground;
        let fresh_tiles: Vec<((u8, LatticeIndex), Arc<HeightTile>)> = tiles_missing
            .par_iter()
            .map(|&(level, block)| {
                (
                    (level, block),
                    Arc::new(HeightTile::of(ground, level, block)),
                )
            })
            .collect();
        for (t, tile) in fresh_tiles {
            state.tiles.insert(t, (generation, tile));
        }
        let tiles = &state.tiles;
        let fresh: Vec<(BlockShape, Arc<Mesh>)> = missing
            .par_iter()
            .filter_map(|k| {
                let (_, tile) = tiles.get(&(k.level, k.block))?;
                Some((*k, Arc::new(lod::build_shape(k, tile))))
            })
            .collect();
        for (k, m) in fresh {
            state.built.insert(k, (generation, m));
        }
        for k in &keys {
            if let Some(t) = state.tiles.get_mut(&(k.level, k.block)) {
                t.0 = generation;
            }
        }
        state
            .tiles
            .retain(|_, (used, _)| *used + LOD_KEEP_FRAMES >= generation);
        let meshes: Vec<Arc<Mesh>> = keys
            .iter()
            .filter_map(|k| {
                let entry = state.built.get_mut(k)?;
                entry.0 = generation;
                Some(entry.1.clone())
            })
            .collect();
        state
            .built
            .retain(|_, (used, _)| *used + LOD_KEEP_FRAMES >= generation);
        let (joined, ranges) = lod::join(&meshes.iter().map(|m| &**m).collect::<Vec<_>>());
        let joined = Arc::new(joined);
        log::debug!(
            "terrain levels {:?}: {} blocks ({} built) joined in {:.1} ms: {} vertices, {} \
             triangles",
            levels.iter().map(|k| k.level).collect::<Vec<_>>(),
            keys.len(),
            missing.len(),
            ms_since(started),
            joined.positions.len(),
            joined.indices.len()
        );
        let lod = LodMesh {
            blocks: Arc::new(keys.into_iter().zip(ranges).collect()),
            mesh: joined,
            generation,
            error_px: selection.error_px,
            levels: [
                levels.first().map_or(0, |l| u32::from(l.level)),
                levels.last().map_or(0, |l| u32::from(l.level)),
            ],
        };
        state.joined = Some(lod.clone());
        stats.caches.push((Cache::TerrainMesh, CacheEvent::Rebuilt));
        Ok(lod)
    }

    fn textures(&mut self, seed: u32, stats: &mut FrameStats) -> Arc<CloudTextures> {
        if let Some(t) = &self.textures
            && t.seed == seed
        {
            stats.caches.push((Cache::NoiseTextures, CacheEvent::Hit));
            return t.clone();
        }
        let started = std::time::Instant::now();
        let t = Arc::new(crate::volume::texture_cache::load_or_bake(seed));
        log::debug!("noise textures ready in {:.1} ms", ms_since(started));
        self.textures = Some(t.clone());
        stats
            .caches
            .push((Cache::NoiseTextures, CacheEvent::Rebuilt));
        t
    }

    pub(super) fn atmosphere_tables(
        &mut self,
        haze: f64,
        stats: &mut FrameStats,
    ) -> Arc<AtmosphereTables> {
        if let Some((bits, t)) = &self.atmosphere
            && *bits == haze.to_bits()
        {
            stats
                .caches
                .push((Cache::AtmosphereTables, CacheEvent::Hit));
            return t.clone();
        }
        let started = std::time::Instant::now();
        let t = Arc::new(crate::sky::table_cache::load_or_build(haze));
        log::debug!("atmosphere tables ready in {:.1} ms", ms_since(started));
        self.atmosphere = Some((haze.to_bits(), t.clone()));
        stats
            .caches
            .push((Cache::AtmosphereTables, CacheEvent::Rebuilt));
        t
    }

    fn sky(&mut self, scene: &Scene, stats: &mut FrameStats) -> Arc<Sky> {
        let key = SkyKey::of(scene);
        if let Some((k, s)) = &self.sky
            && *k == key
        {
            stats.caches.push((Cache::Sky, CacheEvent::Hit));
            return s.clone();
        }
        let started = std::time::Instant::now();
        let s = Arc::new(if scene.sky.model == SkyModel::Black {
            Sky::new(&scene.sun, scene.sky.model, scene.sky.haze)
        } else {
            let tables = self.atmosphere_tables(scene.sky.haze, stats);
            Sky::with_tables(&scene.sun, scene.sky.model, &tables)
        });
        log::debug!("sky built in {:.1} ms (tables included)", ms_since(started));
        self.sky = Some((key, s.clone()));
        stats.caches.push((Cache::Sky, CacheEvent::Rebuilt));
        s
    }

    /// The sky of `scene` with its background seen from the camera's altitude, for the
    /// terrain to the horizon: from high up the horizon dips below the horizontal, and the
    /// terrain's edge meets the sky there (the `path` integrator's nested ground as much as
    /// the rasterizer's levels). Other scenes keep the ground observer's sky.
    fn eye_sky(&mut self, scene: &Scene, sky: Arc<Sky>, stats: &mut FrameStats) -> Arc<Sky> {
        if !scene.terrain.lod || scene.sky.model == SkyModel::Black {
            return sky;
        }
        let eye = crate::camera::View::new(&scene.camera, 1, 1).eye.as_dvec3();
        // The eye's height above the terrain's planet and the planet's normal there (the
        // plane is tangent to the sphere at the origin): the sky's horizon is the terrain's.
        let r = scene.terrain.planet_radius_m;
        let (height_m, up) = if r > 0.0 {
            let v = eye - glam::DVec3::new(0.0, -r, 0.0);
            (v.length() - r, v.normalize().as_vec3())
        } else {
            (eye.y, glam::Vec3::Y)
        };
        let altitude_m = crate::sky::atmosphere::OBSERVER_ALTITUDE_M + height_m;
        let quantum = (altitude_m / EYE_SKY_ALTITUDE_STEP_M).round() as i64;
        let key = SkyKey::of(scene);
        if let Some((k, q, s)) = &self.eye_sky
            && *k == key
            && *q == quantum
        {
            return match s.eye() {
                Some(e) if e.up == up => s.clone(),
                _ => Arc::new(s.with_eye_up(up)),
            };
        }
        let started = std::time::Instant::now();
        let tables = self.atmosphere_tables(scene.sky.haze, stats);
        let s = Arc::new(
            sky.seen_from(&tables, quantum as f64 * EYE_SKY_ALTITUDE_STEP_M)
                .with_eye_up(up),
        );
        log::debug!(
            "sky from {:.0} m built in {:.1} ms",
            quantum as f64 * EYE_SKY_ALTITUDE_STEP_M,
            ms_since(started)
        );
        self.eye_sky = Some((key, quantum, s.clone()));
        s
    }
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
