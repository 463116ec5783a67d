//! Setup: what outlives frames and is built once per setting — the terrain mesh (and its
//! coarse preview copy), the baked cloud noise textures, the sky tables — and what the cloud
//! pass has to draw at all.

use std::sync::Arc;

use super::cache::{Cache, CacheEvent, NoClouds, SkyKey, mesh_key};
use super::{FrameStats, Quality, RenderManager};
use crate::scene::{CloudShape, Clouds, Scene, SkyModel, Terrain};
use crate::sky::{AtmosphereTables, Sky};
use crate::terrain::{HeightmapError, Mesh, load_heightmap};
use crate::volume::density::CloudTextures;
use crate::volume::vdb::{self, Placement};
use crate::volume::vol_file::{VolError, VolGrid, load_cached};

/// Whether previews draw the terrain on every second vertex.
pub const PREVIEW_COARSE_MESH: bool = true;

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
    /// The mesh to draw (the coarse copy in a preview), when the terrain is on.
    pub mesh: Option<Arc<Mesh>>,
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
        let mesh = match scene
            .terrain
            .enabled
            .then(|| self.mesh(&scene.terrain, stats))
        {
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
        Setup {
            clouds,
            mesh,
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
        let m = Arc::new(Mesh::terrain(t, map.as_deref()));
        self.preview_mesh = m.coarsened(t.resolution as usize).map(Arc::new);
        log::debug!("terrain mesh built in {:.1} ms", ms_since(started));
        self.mesh = Some((key, m.clone()));
        stats.caches.push((Cache::TerrainMesh, CacheEvent::Rebuilt));
        Ok(m)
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
        let t = Arc::new(AtmosphereTables::new(haze));
        log::debug!("atmosphere tables built in {:.1} ms", ms_since(started));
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
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
