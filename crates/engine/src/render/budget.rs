//! What a scene needs before anything is allocated: an estimate of a frame's memory against
//! [`MEMORY_LIMIT_BYTES`], and for `shape = "grid"` a readable, valid grid file.

use super::setup::{GridError, load_grid};
use crate::scene::{CloudShape, Scene};

/// Memory a frame may need (estimate, see [`memory_estimate_bytes`]): half of a 24 GiB
/// machine, so the rest of the system keeps running.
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

/// Why a scene cannot be rendered although every key is in range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SceneCheckError {
    /// The frame would need more memory than [`MEMORY_LIMIT_BYTES`].
    #[error(
        "render.width × render.height = {width} × {height} (and terrain.resolution = \
         {resolution}) need an estimated {:.1} GiB, more than the limit of {:.0} GiB: lower the \
         image size",
        gib(*need_bytes),
        gib(*limit_bytes)
    )]
    Memory {
        /// `render.width`.
        width: u32,
        /// `render.height`.
        height: u32,
        /// `terrain.resolution`.
        resolution: u32,
        /// The estimate (bytes).
        need_bytes: u64,
        /// [`MEMORY_LIMIT_BYTES`].
        limit_bytes: u64,
    },
    /// `shape = "grid"` without a readable, valid grid.
    #[error(transparent)]
    Grid(#[from] GridError),
    /// `terrain.heightmap` names a file that is not a usable heightmap.
    #[error(transparent)]
    Heightmap(#[from] crate::terrain::HeightmapError),
}

fn gib(bytes: u64) -> f64 {
    bytes as f64 / (1u64 << 30) as f64
}

/// Refuses a scene whose render would need more than [`MEMORY_LIMIT_BYTES`], before anything
/// is allocated; the message names the keys that decide it.
pub fn check_memory(scene: &Scene) -> Result<(), SceneCheckError> {
    let need = memory_estimate_bytes(scene);
    if need <= MEMORY_LIMIT_BYTES {
        return Ok(());
    }
    Err(SceneCheckError::Memory {
        width: scene.render.width,
        height: scene.render.height,
        resolution: scene.terrain.resolution,
        need_bytes: need,
        limit_bytes: MEMORY_LIMIT_BYTES,
    })
}

/// Checks what a scene needs beyond its key ranges before anything is allocated: the memory
/// estimate, and for `shape = "grid"` a readable, valid grid file.
pub fn check_scene(scene: &Scene) -> Result<(), SceneCheckError> {
    check_memory(scene)?;
    if scene.clouds.shape == CloudShape::Grid {
        load_grid(&scene.clouds)?;
    }
    if scene.terrain.enabled {
        crate::terrain::load_heightmap(&scene.terrain)?;
    }
    Ok(())
}
