//! Volumetric clouds: the medium (extinction field), the phase function, the sun's optical
//! depth, and the integrators that march view rays through the cloud box.
//!
//! The radiance leaving the cloud layer toward the eye along a view ray is
//!
//! `L = ∫ T_view(s) · σs(s) · p_HG(cos θ) · T_sun(s) · E_sun ds  (+ optional art terms)`,
//!
//! with `T_view(s) = exp(−∫₀ˢ σt)`, `σs = albedo · σt`, `cos θ = dot(view dir, dir to sun)`
//! and `T_sun` the Beer–Lambert transmittance from `s` to the box exit toward the sun.

/// The cloud field σt: baked noise textures, a uniform box or a density grid.
pub mod density;
/// The cloud layer beyond the box, to the horizon (`clouds.horizon`).
pub mod horizon;
/// Per-cell upper bounds of σt and occupancy bits, for exact empty-space skipping.
pub mod majorant;
/// The integrators: `seed`'s equal steps, `fast` and `reference` along a view ray.
pub mod march;
/// The Henyey–Greenstein phase function.
pub mod phase;
/// Light scattered at least once, traced from the sun onto a grid: every order ≥ 2.
pub mod scattered;
/// Sunlight through the clouds: light marches, 16-bit depth codes, the sun-depth grid.
pub mod sun;
/// The baked noise textures cached on disk.
pub mod texture_cache;
/// Delta tracking and ratio tracking against the majorant grid (the path tracer).
pub mod tracking;
/// OpenVDB `.vdb` density grids, read.
pub mod vdb;
/// Mitsuba's `.vol` density grids, read and written.
pub mod vol_file;
