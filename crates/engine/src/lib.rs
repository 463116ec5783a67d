//! cloudscape: a CPU renderer of landscapes under volumetric clouds.
//!
//! Data flow, in module order: scene → terrain mesh → raster (depth + colour) → cloud march
//! (bounded by depth) → tone map → image. The engine knows nothing of any GUI; the binary's
//! viewer and CLI both drive it through [`command::Facade`].

/// Animations: frames through the wind's drift, the camera optionally orbiting.
pub mod animation;
/// `cloudscape bench`: per-pass times, errors against the reference, the scripted orbit.
pub mod bench;
/// The orbit camera and the pinhole projection.
pub mod camera;
/// The command facade over the scene, camera and render managers.
pub mod command;
/// `cloudscape export-volume`: the σt grid (`.vol`) and the view for an external renderer.
pub mod export;
mod file_cache;
/// Rays, boxes, the robust slab test, deterministic per-pixel hashing.
pub mod math;
/// Tileable 3D Worley noise baked into periodic textures, trilinear sampling.
pub mod noise3d;
/// Tone mapping, PNG/EXR output, atomic writes.
pub mod output;
/// The software rasterizer: clipping, Z-buffer, fill rule, Gouraud interpolation.
pub mod raster;
/// The render manager: caches and the passes of a frame.
pub mod render;
/// Per-sample random streams and direction sampling (the path tracer).
pub mod sampling;
/// Validated scene data, the key registry, TOML scene files and `--set` overrides.
pub mod scene;
/// The precomputed atmosphere: sky radiance, sunlight attenuation, ambient.
pub mod sky;
/// The numerical-stability battery behind `cloudscape stability`.
pub mod stability;
/// `cloudscape study`: error against run time per integrator and setting, the plot.
pub mod study;
/// Perlin fBm heightmap → triangle grid with averaged vertex normals.
pub mod terrain;
/// The cloud medium, phase function, sun optical depth and the integrators.
pub mod volume;

pub use command::{Command, Facade};
pub use render::{Frame, FrameStats, Quality, RenderManager};
pub use scene::Scene;
