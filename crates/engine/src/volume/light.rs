//! Sunlight through the clouds: optical depth τ_sun(p) = ∫ σt along the ray from `p` toward
//! the sun to the cloud box exit, and T_sun = exp(−τ_sun) (Beer–Lambert).
//!
//! Three ways, one per integrator:
//! - [`march_equal_steps`]: the design's light march, `n` equal steps to the box exit (`seed`).
//! - [`march_fine`]: steps bounded by length and by optical depth per step, empty cells skipped
//!   exactly (`reference`).
//! - [`SunDepthGrid`]: τ_sun precomputed on the nodes of a grid over the box and interpolated
//!   trilinearly (`fast`, and the terrain's cloud shadows at one lookup per vertex). The grid
//!   `fast` uses is sun-aligned (sheared so that node columns are sun rays, each marched once);
//!   the axis-aligned builds remain for a grazing sun and for comparison. It stores
//!   optical depth, not transmittance: τ interpolates well (it is exactly linear for a uniform
//!   box under an overhead sun), exp(−τ) does not in dense media. It stores it in 16 bits
//!   ([`DepthCode`]): half the memory of `f32`, so the lookups of a frame's view samples stay
//!   in the core's cache.

use std::sync::Arc;

use glam::{Vec3, Vec3A};
use rayon::prelude::*;

use super::medium::CloudMedium;
use crate::math::Ray;

/// Where the ray from `p` toward the sun runs inside the box: (t_enter, t_exit), if it does.
pub fn sun_segment(medium: &CloudMedium, p: Vec3, to_sun: Vec3) -> Option<(f32, f32)> {
    medium.bounds.intersect(
        &Ray {
            origin: p,
            dir: to_sun,
        },
        f32::INFINITY,
    )
}

/// The design's light march: `n` equal steps between the box entry and exit, midpoint samples.
/// Returns (optical depth, density samples taken).
pub fn march_equal_steps(medium: &CloudMedium, p: Vec3, to_sun: Vec3, n: u32) -> (f32, u32) {
    let Some((t0, t1)) = sun_segment(medium, p, to_sun) else {
        return (0.0, 0);
    };
    let dt = (t1 - t0) / n as f32;
    let mut tau = 0.0;
    for k in 0..n {
        let q = p + to_sun * (t0 + (k as f32 + 0.5) * dt);
        tau += medium.sigma_t(q) * dt;
    }
    (tau, n)
}

/// Settings of the reference light march.
#[derive(Clone, Copy, Debug)]
pub struct FineMarch {
    /// Longest step (m).
    pub max_step_m: f32,
    /// Largest optical depth of one step, from the cell's majorant.
    pub max_step_tau: f32,
    /// Stop once τ exceeds this (T < e^−40: zero in f32 radiance).
    pub tau_cutoff: f32,
}

/// Converged light march: midpoint samples, steps ≤ `max_step_m` and ≤ `max_step_tau / σ_maj`,
/// cells with a zero majorant skipped exactly. Returns (optical depth, samples).
pub fn march_fine(medium: &CloudMedium, p: Vec3, to_sun: Vec3, s: FineMarch) -> (f32, u32) {
    let Some((t0, t1)) = sun_segment(medium, p, to_sun) else {
        return (0.0, 0);
    };
    // March on a local ray from the box entry (precision independent of where p is).
    let ray = Ray {
        origin: p + to_sun * t0,
        dir: to_sun,
    };
    let t1 = t1 - t0;
    let grid = medium.majorants();
    let mut t = 0.0f32;
    let mut tau = 0.0f32;
    let mut samples = 0;
    let mut iterations = 0u32;
    while t < t1 && tau < s.tau_cutoff && iterations < 4_000_000 {
        iterations += 1;
        let (maj, t_cell) = grid.cell_at(&ray, t);
        let t_cell = t_cell.min(t1);
        if maj <= 0.0 {
            t = t_cell;
            continue;
        }
        let dt = s
            .max_step_m
            .min(s.max_step_tau / maj)
            .min(t_cell - t)
            .max((1.0 + t) * 1e-5);
        let dt = dt.min(t1 - t);
        tau += medium.sigma_t(ray.at(t + 0.5 * dt)) * dt;
        samples += 1;
        t += dt;
    }
    (tau, samples)
}

/// Longest quadrature step of the sun-aligned grid's column marches (m). At the default 45°
/// sun a layer is 70.7 m of the sun ray, so 75 m is one midpoint sample per layer: the frame's
/// error against the reference was 1.510 % against 1.568 % with 50 m (two samples per layer)
/// at two thirds of the light pass's time; earlier, 25 and 12.5 m steps had changed the error
/// by less than 0.04 points. The grid's node spacing (94 m across, 50 m up) bounds what finer
/// samples could resolve.
const SHEARED_MAX_STEP_M: f32 = 75.0;

/// Layers spanned by one step of the sweep.
const SWEEP_JUMP: usize = 4;

/// ∫σt over `[t0, t1]` along `ray`: equal midpoint steps at most `max_step` long, samples in
/// cells with a zero majorant skipped exactly. Returns (optical depth, density samples).
fn integrate(medium: &CloudMedium, ray: &Ray, t0: f32, t1: f32, max_step: f32) -> (f32, u32) {
    let cells = RayInCells::new(medium, ray);
    integrate_in_cells(medium, ray, &cells, t0, t1, 1.0 / max_step)
}

/// A ray in majorant-cell units ([`MajorantGrid::to_cells`](super::medium::MajorantGrid::to_cells)):
/// the cells of its samples are linear in the ray parameter, so a column march converts the
/// ray once for all its layers.
struct RayInCells {
    origin: Vec3A,
    dir: Vec3A,
}

impl RayInCells {
    fn new(medium: &CloudMedium, ray: &Ray) -> RayInCells {
        let grid = medium.majorants();
        RayInCells {
            origin: grid.to_cells(ray.origin),
            dir: Vec3A::from(ray.dir * grid.inv_cell),
        }
    }

    /// Whether the sample at `t` may have σt > 0: a sample whose majorant cell is empty has
    /// σt = 0 exactly, so one cell lookup replaces it (no walk of the cell boundaries).
    #[inline(always)]
    fn may_hold_medium(&self, medium: &CloudMedium, t: f32) -> bool {
        !medium.skip_empty
            || medium
                .majorants()
                .occupied_in_cells(self.origin + self.dir * t)
    }
}

/// [`integrate`] with the ray already in cell units and the step bound as `1 / max_step`.
#[inline(always)]
fn integrate_in_cells(
    medium: &CloudMedium,
    ray: &Ray,
    cells: &RayInCells,
    t0: f32,
    t1: f32,
    inv_max_step: f32,
) -> (f32, u32) {
    let len = t1 - t0;
    let n = ((len * inv_max_step).ceil() as u32).clamp(1, 4096);
    if n == 1 {
        return integrate_one_step(medium, ray, cells, t0, t1);
    }
    let dt = len / n as f32;
    let (mut sum, mut samples) = (0.0f32, 0u32);
    for k in 0..n {
        let t = t0 + (k as f32 + 0.5) * dt;
        if cells.may_hold_medium(medium, t) {
            sum += medium.sigma_t(ray.at(t));
            samples += 1;
        }
    }
    (sum * dt, samples)
}

/// [`integrate_in_cells`] over a segment no longer than one step: its midpoint sample, with
/// no step count, division or loop (taking the sun-aligned grid's layers so took a third off
/// its build time; the grid now takes the same midpoint samples four at a time, in
/// [`SunDepthGrid::build_sheared`]).
#[inline(always)]
fn integrate_one_step(
    medium: &CloudMedium,
    ray: &Ray,
    cells: &RayInCells,
    t0: f32,
    t1: f32,
) -> (f32, u32) {
    let len = t1 - t0;
    let t = t0 + 0.5 * len;
    if cells.may_hold_medium(medium, t) {
        (medium.sigma_t(ray.at(t)) * len, 1)
    } else {
        (0.0, 0)
    }
}

/// The largest of `values` (0 for none).
fn max_of(values: &[f32]) -> f32 {
    values.iter().copied().fold(0.0, f32::max)
}

/// Node layout of a grid of `cells` over the medium's box: (cells, nodes, cell size, origin).
fn layout(medium: &CloudMedium, cells: [usize; 3]) -> ([usize; 3], [usize; 3], Vec3, Vec3) {
    let cells = cells.map(|c| c.max(1));
    let size = medium.bounds.size();
    let cell = size / Vec3::new(cells[0] as f32, cells[1] as f32, cells[2] as f32);
    (cells, cells.map(|c| c + 1), cell, medium.bounds.min)
}

/// How a grid stores optical depth in 16 bits: `code = round(65535 · √(τ / τ_max))`, so
/// `τ = code² · τ_max / 65535²`, for `τ` in `[0, τ_max]` (larger values clamp to `τ_max`).
///
/// The square root spends the codes where transmittance is sensitive: rounding moves τ by at
/// most `√(τ · τ_max) / 65535` (plus `τ_max / 65535²`), which is e^−τ's relative error. At the
/// default clouds (τ_max ≈ 68 under a 45° sun) that is 1.3 · 10⁻⁴ at τ = 1; in a cloud of the
/// largest density (10 /m, τ_max ≈ 2 · 10⁴) 2 · 10⁻³. Half the memory of `f32` nodes matters
/// because every view sample looks up eight nodes, and those lookups miss the cache.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthCode {
    /// `τ_max / 65535²`: one code step squared, in optical depth.
    tau_per_code2: f32,
    /// `65535² / τ_max`.
    code2_per_tau: f32,
}

impl DepthCode {
    /// Codes for optical depths up to `tau_max` (at least 10⁻⁶).
    pub fn new(tau_max: f32) -> DepthCode {
        let tau_max = if tau_max.is_finite() {
            tau_max.max(1e-6)
        } else {
            f32::MAX
        };
        let codes2 = 65535.0f32 * 65535.0;
        DepthCode {
            tau_per_code2: tau_max / codes2,
            code2_per_tau: codes2 / tau_max,
        }
    }

    /// The code of `tau` (clamped to `[0, τ_max]`; NaN codes as 0).
    #[inline]
    pub fn encode(self, tau: f32) -> u16 {
        // `as` saturates: τ > τ_max gives 65535, NaN 0.
        ((tau * self.code2_per_tau).max(0.0).sqrt() + 0.5) as u16
    }

    /// The optical depth of `code`.
    #[inline]
    pub fn decode(self, code: u16) -> f32 {
        let c = code as f32;
        c * c * self.tau_per_code2
    }

    /// Largest rounding error of a coded `tau` (see the type's doc).
    pub fn max_error(self, tau: f32) -> f32 {
        let tau_max = 65535.0 * 65535.0 * self.tau_per_code2;
        (tau.max(0.0) * tau_max).sqrt() / 65535.0 + self.tau_per_code2 + 1e-6 * tau.abs()
    }
}

/// τ_sun on the `(nx+1)(ny+1)(nz+1)` nodes of a grid spanning the cloud box.
#[derive(Clone, Debug)]
pub struct SunDepthGrid {
    nodes: [usize; 3],
    /// Origin and cell size in the grid's (sheared) coordinates `(x', y, z')`.
    origin: Vec3,
    cell: Vec3,
    /// `1 / cell` (lookups multiply instead of dividing).
    inv_cell: Vec3,
    /// Horizontal displacement per metre of height along the sun ray, `(L_x/L_y, L_z/L_y)`;
    /// zero for the axis-aligned grids. A world point maps to
    /// `x' = x − shear.x·(y − origin.y)`, `z' = z − shear.y·(y − origin.y)`, so every grid
    /// column `(x', z')` is one sun ray.
    shear: glam::Vec2,
    /// How far the wind has carried the medium since the grid was built (world metres, zero
    /// for a grid of the frame's own time): lookups sample the grid at `p − drift`.
    drift: Vec3,
    /// Offset in `tau` of one node step along x', y and z' (the builds store in whichever
    /// order they compute: x fastest, or column by column for the sun-aligned grid).
    strides: [usize; 3],
    /// The nodes' τ in [`DepthCode`]s; shared between a grid and its drifted copies.
    tau: Arc<[u16]>,
    code: DepthCode,
    pub samples: u64,
}

impl SunDepthGrid {
    /// Cells of the grid along x/z and y.
    pub const CELLS_XZ: usize = 96;
    pub const CELLS_Y: usize = 24;

    /// The full-quality grid (`CELLS_XZ` × `CELLS_Y` × `CELLS_XZ`): every node marched to the
    /// box exit (exact up to the march's quadrature).
    pub fn build(medium: &CloudMedium, to_sun: Vec3) -> SunDepthGrid {
        Self::build_sheared(
            medium,
            to_sun,
            Self::SHEARED_CELLS_XZ,
            Self::SHEARED_CELLS_Y,
        )
    }

    /// The interactive preview's grid: the sun-aligned grid at `PREVIEW_CELLS_XZ` columns.
    pub fn build_preview(medium: &CloudMedium, to_sun: Vec3) -> SunDepthGrid {
        Self::build_sheared(
            medium,
            to_sun,
            Self::PREVIEW_CELLS_XZ,
            Self::SHEARED_CELLS_Y,
        )
    }

    /// Columns per box width of the `fast` integrator's grid for `render.light_steps`:
    /// [`Self::COLUMNS_PER_LIGHT_STEP`] per step (the default 8 steps give
    /// [`Self::SHEARED_CELLS_XZ`]), between 16 and [`Self::MAX_COLUMNS`].
    pub fn columns_for(light_steps: u32) -> usize {
        (Self::COLUMNS_PER_LIGHT_STEP * light_steps as usize).clamp(16, Self::MAX_COLUMNS)
    }

    /// See [`Self::columns_for`].
    pub const COLUMNS_PER_LIGHT_STEP: usize = 16;
    /// At most this many columns per box width (16 light steps): leaves the sheared domain room
    /// for a sun 80° from the zenith within [`Self::SHEARED_MAX_NODES`].
    pub const MAX_COLUMNS: usize = 256;

    /// Horizontal cells of the sun-aligned grid per box width, and its layers: finer columns
    /// buy accuracy across sun rays (where shadow edges are) at a build time that grows with
    /// their square, while more layers change little (`cloudscape study` measures both).
    pub const SHEARED_CELLS_XZ: usize = 128;
    pub const SHEARED_CELLS_Y: usize = 24;
    /// Columns of the preview's grid (half of the former 192-column grid: the orbit's error
    /// budget was measured with it).
    pub const PREVIEW_CELLS_XZ: usize = 96;
    /// Largest node count per horizontal axis of the sun-aligned grid (a low sun widens its
    /// domain); beyond it the axis-aligned marched grid is used.
    pub const SHEARED_MAX_NODES: usize = 512;

    /// The sun-aligned grid: node columns run along sun rays (a grid sheared by the sun's
    /// slope), so each column is one ray marched once from the box top down, recording τ at
    /// every layer: τ_j = τ_{j+1} + ∫ σt from layer j to layer j+1 along the ray. No
    /// interpolation enters the build (no numerical diffusion), each column costs one march,
    /// and the resolution across rays — where shadows have their edges — can be twice that of
    /// the axis-aligned grid for less work. Falls back to [`Self::build_marched`] for a sun too
    /// low for the sheared domain (more than `SHEARED_MAX_NODES` nodes across).
    pub fn build_sheared(
        medium: &CloudMedium,
        to_sun: Vec3,
        cells_xz: usize,
        cells_y: usize,
    ) -> SunDepthGrid {
        let b = medium.bounds;
        let size = b.size();
        let fallback = || {
            Self::build_marched(
                medium,
                to_sun,
                [Self::CELLS_XZ, Self::CELLS_Y, Self::CELLS_XZ],
            )
        };
        if !to_sun.is_finite() || to_sun.y <= 1e-3 {
            return fallback();
        }
        let shear = glam::Vec2::new(to_sun.x / to_sun.y, to_sun.z / to_sun.y);
        let cells_y = cells_y.max(1);
        let dy = size.y / cells_y as f32;
        // The sheared domain: every (x', z') whose ray meets the box at some height.
        let reach = shear * size.y;
        let lo = Vec3::new(
            b.min.x - reach.x.max(0.0),
            b.min.y,
            b.min.z - reach.y.max(0.0),
        );
        let hi = Vec3::new(
            b.max.x - reach.x.min(0.0),
            b.max.y,
            b.max.z - reach.y.min(0.0),
        );
        let target = (size.x.max(size.z) / cells_xz.max(1) as f32).max(1e-3);
        let n_x = ((hi.x - lo.x) / target).ceil() as usize;
        let n_z = ((hi.z - lo.z) / target).ceil() as usize;
        if n_x + 1 > Self::SHEARED_MAX_NODES || n_z + 1 > Self::SHEARED_MAX_NODES {
            return fallback();
        }
        let (n_x, n_z) = (n_x.max(1), n_z.max(1));
        let cell = Vec3::new((hi.x - lo.x) / n_x as f32, dy, (hi.z - lo.z) / n_z as f32);
        let nodes = [n_x + 1, cells_y + 1, n_z + 1];
        let max_step = SHEARED_MAX_STEP_M.max(1e-3);
        let seg_len = dy / to_sun.y;
        let grid = medium.majorants();
        let inv_max_step = 1.0 / max_step;
        // Whether every layer is one step (at the default sun, 70.7 m of ray per layer
        // against 75 m steps): then not even the step count is computed per layer.
        let one_step_per_layer = seg_len * inv_max_step <= 1.0;
        let occupied = grid.occupied_bounds();
        let to_sun_lanes = Vec3A::from(to_sun);
        // Stored column by column (`tau[(k · nx + i) · ny + j]`), the order the columns are
        // integrated in: no transpose, and a lookup's eight nodes are as close together.
        // Written in place in the shared buffer the grid keeps (not copied into one after:
        // 1.7 MB a frame at the default sun).
        // Every τ is at most the largest σt over the longest sun path in the box.
        let code =
            DepthCode::new(1.001 * medium.density * (size.y / to_sun.y).min(size.length()) + 1e-3);
        let mut tau: Arc<[u16]> =
            std::iter::repeat_n(0u16, nodes[0] * nodes[1] * nodes[2]).collect();
        let Some(tau_nodes) = Arc::get_mut(&mut tau) else {
            unreachable!("a new Arc has no other owner")
        };
        let samples: u64 = tau_nodes
            .par_chunks_mut(nodes[0] * nodes[1])
            .enumerate()
            .map(|(k, row)| {
                let mut samples = 0u64;
                // Per row of columns, reused by each: the layers' optical depths, and the
                // midpoint samples to take (layer, length, ray parameter).
                let mut layer_tau = vec![0.0f32; cells_y];
                let mut pending = vec![(0usize, 0.0f32, 0.0f32); cells_y];
                for (i, col) in row.chunks_exact_mut(nodes[1]).enumerate() {
                    // The column's sun ray from its bottom node; layer j spans
                    // [j·seg_len, (j+1)·seg_len] along it, and only the part inside the box
                    // (one intersection per column) holds medium.
                    // Both box tests take the column's origin in lanes, as computed (not
                    // read back from a `Ray` just stored: a load that waits on the stores).
                    let origin =
                        Vec3A::new(lo.x + i as f32 * cell.x, lo.y, lo.z + k as f32 * cell.z);
                    let Some((t_in, t_out)) =
                        b.intersect_lanes(origin, to_sun_lanes, cells_y as f32 * seg_len)
                    else {
                        continue;
                    };
                    // Only the layers that meet the bounds of the occupied cells hold medium
                    // (none if the column misses them); each is integrated over its part in
                    // the box as before, so the skipped layers are exactly those of zero σt.
                    let Some((t_a, t_b)) = occupied
                        .and_then(|o| o.intersect_lanes(origin, to_sun_lanes, f32::INFINITY))
                    else {
                        continue;
                    };
                    let ray = Ray {
                        origin: origin.into(),
                        dir: to_sun,
                    };
                    let cells = RayInCells::new(medium, &ray);
                    // Layers above the exit keep τ = 0, layers below the entry the whole
                    // column's τ; the layers between are integrated from the top down.
                    let top = ((t_out.min(t_b) / seg_len).ceil() as usize).min(cells_y);
                    let bottom = ((t_in.max(t_a) / seg_len) as usize).min(top);
                    let mut tau = 0.0f32;
                    if one_step_per_layer {
                        // Each layer is one midpoint sample (`integrate_one_step`), independent
                        // of the others: they are taken four at a time (`sigma_t_lanes`, the
                        // same values), then summed from the top down as the loop below does.
                        layer_tau[bottom..top].fill(0.0);
                        // Each layer's sample is written and kept by advancing the count
                        // (no branch on the occupancy, which the sweep could not predict).
                        let mut n_pending = 0;
                        for j in (bottom..top).rev() {
                            let t0 = t_in.max(j as f32 * seg_len);
                            let t1 = t_out.min((j + 1) as f32 * seg_len);
                            let len = t1 - t0;
                            let t = t0 + 0.5 * len;
                            pending[n_pending] = (j, len, t);
                            n_pending += usize::from(t1 > t0 && cells.may_hold_medium(medium, t));
                        }
                        let pending = &pending[..n_pending];
                        for group in pending.chunks(4) {
                            // The points `ray.at(t)` made in lanes (the same products and
                            // sums per lane), not as four `Vec3` transposed into lanes:
                            // read back from the stack, those were one 16-byte load over
                            // stores of 8 and 4 bytes, which cannot be forwarded.
                            let at = |l: usize| group[l.min(group.len() - 1)].2;
                            let ts = glam::Vec4::new(at(0), at(1), at(2), at(3));
                            let along =
                                |o: f32, d: f32| glam::Vec4::splat(o) + glam::Vec4::splat(d) * ts;
                            let (o, d) = (ray.origin, ray.dir);
                            let sigma = medium.sigma_t_lanes(
                                along(o.x, d.x),
                                along(o.y, d.y),
                                along(o.z, d.z),
                            );
                            for (&(j, len, _), s) in group.iter().zip(sigma) {
                                layer_tau[j] = s * len;
                            }
                        }
                        samples += pending.len() as u64;
                        for j in (bottom..top).rev() {
                            tau += layer_tau[j];
                            col[j] = code.encode(tau);
                        }
                    } else {
                        for j in (bottom..top).rev() {
                            let t0 = t_in.max(j as f32 * seg_len);
                            let t1 = t_out.min((j + 1) as f32 * seg_len);
                            if t1 > t0 {
                                let (d, m) =
                                    integrate_in_cells(medium, &ray, &cells, t0, t1, inv_max_step);
                                tau += d;
                                samples += m as u64;
                            }
                            col[j] = code.encode(tau);
                        }
                    }
                    col[..bottom].fill(code.encode(tau));
                }
                samples
            })
            .sum();
        SunDepthGrid {
            nodes,
            origin: lo,
            cell,
            inv_cell: cell.recip(),
            shear,
            strides: [nodes[1], 1, nodes[0] * nodes[1]],
            drift: Vec3::ZERO,
            tau,
            code,
            samples,
        }
    }

    /// Precomputes the grid by a sweep of node layers toward the sun's far side.
    ///
    /// Layers are taken across the axis `a` along which the sun ray crosses cells fastest
    /// (largest |L_a| / cell_a), starting at the face where sun rays leave the box. A node `p`
    /// whose ray leaves the box within one layer spacing gets the direct integral to the exit;
    /// any other node steps `s = cell_a / |L_a|` toward the sun to the point `q` on the
    /// previous layer and takes `τ(p) = τ(q) + ∫ₚ^q σt`, with `τ(q)` interpolated bilinearly in
    /// that layer. Each segment integral uses midpoint samples at most half a cell apart:
    /// a few samples per node instead of a march to the exit, at the price of a little
    /// numerical diffusion of the shadow (compared with [`Self::build_marched`] in a test).
    /// Exact for a uniform medium wherever τ is linear over a cell
    /// (e.g. an overhead sun).
    pub fn build_sized(medium: &CloudMedium, to_sun: Vec3, cells: [usize; 3]) -> SunDepthGrid {
        let (cells, nodes, cell, origin) = layout(medium, cells);
        let max_step = 0.5 * cell.min_element().max(1e-3);
        // The sweep axis and the two axes spanning a layer.
        let rate = |i: usize| to_sun[i].abs() / cell[i].max(1e-6);
        let a = (0..3)
            .max_by(|&x, &y| rate(x).total_cmp(&rate(y)))
            .unwrap_or(1);
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        let la = to_sun[a];
        if la == 0.0 || !la.is_finite() {
            return Self::build_marched(medium, to_sun, cells);
        }
        // Each node reaches back SWEEP_JUMP layers at once: fewer re-interpolations (less
        // diffusion) for a slightly longer segment integral.
        let jump = SWEEP_JUMP.min(cells[a]).max(1);
        let s = jump as f32 * cell[a] / la.abs();
        let index = |n: [usize; 3]| (n[2] * nodes[1] + n[1]) * nodes[0] + n[0];
        let node = |l: usize, k: usize| {
            let mut n = [0usize; 3];
            n[a] = l;
            n[b] = k % nodes[b];
            n[c] = k / nodes[b];
            n
        };
        let mut tau = vec![0.0f32; nodes[0] * nodes[1] * nodes[2]];
        let mut samples = 0u64;
        // Layer order: from the face where sun rays leave (the max side if L_a > 0) inward.
        let order: Vec<usize> = if la > 0.0 {
            (0..nodes[a]).rev().collect()
        } else {
            (0..nodes[a]).collect()
        };
        for (step, &l) in order.iter().enumerate() {
            let results: Vec<(f32, u32)> = (0..nodes[b] * nodes[c])
                .into_par_iter()
                .map(|k| {
                    let n = node(l, k);
                    let p = origin + cell * Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32);
                    let t_exit = sun_segment(medium, p, to_sun).map_or(0.0, |(_, t1)| t1);
                    let ray = Ray {
                        origin: p,
                        dir: to_sun,
                    };
                    if step < jump || t_exit <= s * (1.0 + 1e-4) {
                        return integrate(medium, &ray, 0.0, t_exit, max_step);
                    }
                    let (seg, m) = integrate(medium, &ray, 0.0, s, max_step);
                    let q = p + to_sun * s;
                    let u = ((q[b] - origin[b]) / cell[b]).clamp(0.0, cells[b] as f32);
                    let v = ((q[c] - origin[c]) / cell[c]).clamp(0.0, cells[c] as f32);
                    let (u0, v0) = (
                        (u as usize).min(cells[b] - 1),
                        (v as usize).min(cells[c] - 1),
                    );
                    let (fu, fv) = (u - u0 as f32, v - v0 as f32);
                    let back = order[step - jump];
                    let at = |ub: usize, vc: usize| {
                        let mut m = [0usize; 3];
                        m[a] = back;
                        m[b] = ub;
                        m[c] = vc;
                        tau[index(m)]
                    };
                    let t0 = at(u0, v0) + (at(u0 + 1, v0) - at(u0, v0)) * fu;
                    let t1 = at(u0, v0 + 1) + (at(u0 + 1, v0 + 1) - at(u0, v0 + 1)) * fu;
                    (seg + t0 + (t1 - t0) * fv, m)
                })
                .collect();
            for (k, (t, m)) in results.into_iter().enumerate() {
                tau[index(node(l, k))] = t;
                samples += m as u64;
            }
        }
        SunDepthGrid {
            nodes,
            origin,
            cell,
            inv_cell: cell.recip(),
            shear: glam::Vec2::ZERO,
            strides: [1, nodes[0], nodes[0] * nodes[1]],
            drift: Vec3::ZERO,
            code: DepthCode::new(max_of(&tau)),
            tau: Self::encoded(&tau),
            samples,
        }
    }

    /// Precomputes the grid by marching from every node to the box exit with steps of half the
    /// smallest cell side. No optical-depth cutoff and no τ bound on the step: the grid holds ∫σt, whose
    /// accuracy depends on resolving σt's variation, not on τ, and large τ values must stay
    /// exact for the interpolation between a dense node and a clear one.
    pub fn build_marched(medium: &CloudMedium, to_sun: Vec3, cells: [usize; 3]) -> SunDepthGrid {
        let (_, nodes, cell, origin) = layout(medium, cells);
        let settings = FineMarch {
            max_step_m: 0.5 * cell.min_element().max(1e-3),
            max_step_tau: f32::INFINITY,
            tau_cutoff: f32::INFINITY,
        };
        let results: Vec<(f32, u32)> = (0..nodes[0] * nodes[1] * nodes[2])
            .into_par_iter()
            .map(|idx| {
                let i = idx % nodes[0];
                let j = (idx / nodes[0]) % nodes[1];
                let k = idx / (nodes[0] * nodes[1]);
                let p = origin + cell * Vec3::new(i as f32, j as f32, k as f32);
                march_fine(medium, p, to_sun, settings)
            })
            .collect();
        let samples = results.iter().map(|r| r.1 as u64).sum();
        let tau: Vec<f32> = results.into_iter().map(|r| r.0).collect();
        SunDepthGrid {
            nodes,
            origin,
            cell,
            inv_cell: cell.recip(),
            shear: glam::Vec2::ZERO,
            strides: [1, nodes[0], nodes[0] * nodes[1]],
            drift: Vec3::ZERO,
            code: DepthCode::new(max_of(&tau)),
            tau: Self::encoded(&tau),
            samples,
        }
    }

    /// This grid serving a later moment of a medium that the wind has carried by `drift`
    /// (world metres, horizontal) since the build: τ_sun(p, t) ≈ τ_sun(p − drift, t_build).
    /// Exact for a field that only translates; the edge fade at the box walls does not
    /// translate, so near the walls it is an approximation (the viewer's preview uses it,
    /// `cloudscape bench` measures its error; full-quality frames never do).
    pub fn drifted(&self, drift: Vec3) -> SunDepthGrid {
        SunDepthGrid {
            drift,
            ..self.clone()
        }
    }

    /// Node values coded for a grid of `DepthCode::new(max_of(tau))`.
    fn encoded(tau: &[f32]) -> Arc<[u16]> {
        let code = DepthCode::new(max_of(tau));
        tau.iter().map(|&t| code.encode(t)).collect()
    }

    /// How the grid codes its nodes' τ.
    pub fn code(&self) -> DepthCode {
        self.code
    }

    /// The τ stored at node `(i, j, k)`.
    pub fn node_tau(&self, i: usize, j: usize, k: usize) -> f32 {
        self.code.decode(self.tau[self.index(i, j, k)])
    }

    /// See [`Self::drifted`].
    pub fn drift(&self) -> Vec3 {
        self.drift
    }

    /// Node spacing in the grid's coordinates (metres).
    pub fn cell_size(&self) -> Vec3 {
        self.cell
    }

    /// Where node `(i, j, k)` is stored in `tau`.
    #[inline]
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        let [sx, sy, sz] = self.strides;
        i * sx + j * sy + k * sz
    }

    /// Trilinear τ_sun at a point inside (or clamped to) the box.
    #[inline]
    pub fn tau(&self, p: Vec3) -> f32 {
        let p = p - self.drift;
        let h = p.y - self.origin.y;
        let p = Vec3::new(p.x - self.shear.x * h, p.y, p.z - self.shear.y * h);
        let q = ((p - self.origin) * self.inv_cell).max(Vec3::ZERO);
        let [nx, ny, nz] = self.nodes;
        let max = Vec3::new((nx - 1) as f32, (ny - 1) as f32, (nz - 1) as f32);
        let q = q.min(max);
        let i = (q.x as usize).min(nx - 2);
        let j = (q.y as usize).min(ny - 2);
        let k = (q.z as usize).min(nz - 2);
        let f = q - Vec3::new(i as f32, j as f32, k as f32);
        let [sx, sy, sz] = self.strides;
        let base = self.index(i, j, k);
        // Interpolated in code² (τ up to the constant factor, applied once at the end).
        let at = |di: usize, dj: usize, dk: usize| {
            let c = self.tau[base + di * sx + dj * sy + dk * sz] as f32;
            c * c
        };
        let c00 = at(0, 0, 0) + (at(1, 0, 0) - at(0, 0, 0)) * f.x;
        let c10 = at(0, 1, 0) + (at(1, 1, 0) - at(0, 1, 0)) * f.x;
        let c01 = at(0, 0, 1) + (at(1, 0, 1) - at(0, 0, 1)) * f.x;
        let c11 = at(0, 1, 1) + (at(1, 1, 1) - at(0, 1, 1)) * f.x;
        let c0 = c00 + (c10 - c00) * f.y;
        let c1 = c01 + (c11 - c01) * f.y;
        (c0 + (c1 - c0) * f.z) * self.code.tau_per_code2
    }

    /// τ_sun for a point anywhere (e.g. the ground): the grid value where its sun ray enters
    /// the box, or 0 if the ray misses the box.
    pub fn tau_from(&self, medium: &CloudMedium, p: Vec3, to_sun: Vec3) -> f32 {
        match sun_segment(medium, p, to_sun) {
            Some((t0, _)) => self.tau(p + to_sun * t0),
            None => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn light_steps_map_to_grid_columns() {
        assert_eq!(SunDepthGrid::columns_for(8), SunDepthGrid::SHEARED_CELLS_XZ);
        assert_eq!(SunDepthGrid::columns_for(1), 16);
        assert_eq!(SunDepthGrid::columns_for(12), 192);
        assert_eq!(SunDepthGrid::columns_for(1000), SunDepthGrid::MAX_COLUMNS);
    }
    use crate::scene::{CloudShape, Scene};

    fn uniform(sigma: f64) -> CloudMedium {
        let mut c = Scene::default().clouds;
        c.shape = CloudShape::Uniform;
        c.density = sigma;
        c.altitude = 1000.0;
        c.thickness = 500.0;
        c.extent = 4000.0;
        CloudMedium::new(&c, 0.0, None)
    }

    #[test]
    fn depth_codes_round_trip_within_their_bound() {
        for tau_max in [1.0f32, 68.0, 2.0e4] {
            let code = DepthCode::new(tau_max);
            let mut last = 0u16;
            for k in 0..=20_000u32 {
                // Dense near zero, where transmittance is most sensitive.
                let tau = tau_max * (k as f32 / 20_000.0).powi(3);
                let c = code.encode(tau);
                let back = code.decode(c);
                assert!(
                    (back - tau).abs() <= code.max_error(tau),
                    "τ_max {tau_max}: {tau} → {c} → {back} (bound {})",
                    code.max_error(tau)
                );
                assert!(c >= last, "codes grow with τ");
                last = c;
            }
            assert_eq!(code.encode(0.0), 0);
            assert_eq!(code.decode(0), 0.0);
            assert_eq!(code.encode(2.0 * tau_max), u16::MAX);
            assert_eq!(code.encode(-1.0), 0);
            assert_eq!(code.encode(f32::NAN), 0);
            assert!((code.decode(u16::MAX) - tau_max).abs() <= 1e-5 * tau_max);
        }
        // At the default clouds' bound, transmittance is off by less than 2·10⁻⁴ up to τ = 1.
        assert!(DepthCode::new(68.0).max_error(1.0) < 2e-4);
    }

    #[test]
    fn uniform_box_overhead_sun_is_exact() {
        let m = uniform(0.01);
        let p = Vec3::new(100.0, 1200.0, -300.0); // 300 m below the top
        let expect = 0.01 * 300.0;
        let (a, _) = march_equal_steps(&m, p, Vec3::Y, 8);
        let (b, _) = march_fine(
            &m,
            p,
            Vec3::Y,
            FineMarch {
                max_step_m: 5.0,
                max_step_tau: 0.05,
                tau_cutoff: 1e9,
            },
        );
        let grid = SunDepthGrid::build(&m, Vec3::Y);
        let c = grid.tau(p);
        for v in [a, b, c] {
            assert!((v - expect).abs() < 1e-3 * expect, "{v} vs {expect}");
        }
        // From the ground below: the whole thickness.
        let g = grid.tau_from(&m, Vec3::new(0.0, 0.0, 0.0), Vec3::Y);
        assert!((g - 5.0).abs() < 1e-3, "{g}");
        // A ray that misses the box sees no cloud.
        assert_eq!(grid.tau_from(&m, Vec3::new(5000.0, 0.0, 0.0), Vec3::Y), 0.0);
    }

    #[test]
    fn slanted_sun_path_length() {
        let m = uniform(0.002);
        let to_sun = Vec3::new(0.6, 0.8, 0.0);
        let p = Vec3::new(0.0, 1100.0, 0.0); // 400 m below the top → path 500 m
        let (b, _) = march_fine(
            &m,
            p,
            to_sun,
            FineMarch {
                max_step_m: 5.0,
                max_step_tau: 0.05,
                tau_cutoff: 1e9,
            },
        );
        assert!((b - 1.0).abs() < 1e-3, "{b}");
        let grid = SunDepthGrid::build(&m, to_sun);
        assert!((grid.tau(p) - 1.0).abs() < 1e-2, "{}", grid.tau(p));
    }

    /// The sweep agrees with marching every node to the exit on the default clouds, for an
    /// overhead (exactly), an oblique and a low sun (transmittance compared: what the picture
    /// sees), at a fraction of the samples.
    /// The sun-aligned grid: exact (to float) for a uniform box wherever sun rays leave
    /// through the top, and its nodes hold the converged march from the node to the box exit
    /// in the procedural clouds, for an overhead, a slanted and a low sun.
    #[test]
    fn sun_aligned_grid_is_exact_in_a_box_and_matches_marches() {
        let m = uniform(0.01);
        let to_sun = Vec3::new(0.3, 0.8, -0.2).normalize();
        let g = SunDepthGrid::build_sheared(&m, to_sun, 64, 16);
        assert!(g.shear != glam::Vec2::ZERO);
        let (lo, hi) = (m.bounds.min, m.bounds.max);
        for k in 0..200 {
            let f = |a: u32, n: u32| ((k * a + 3) % n) as f32 / n as f32;
            // Points whose sun ray leaves through the top: the inner part of the box.
            let p =
                lo + (hi - lo) * Vec3::new(0.3 + 0.4 * f(7, 97), f(13, 89), 0.3 + 0.4 * f(31, 83));
            let exact = 0.01 * (hi.y - p.y) / to_sun.y;
            assert!(
                (g.tau(p) - exact).abs() <= 1e-4 * exact.max(1.0) + g.code.max_error(exact),
                "{p}: {} vs {exact}",
                g.tau(p)
            );
        }
        let clouds = Scene::default().clouds;
        let tex = std::sync::Arc::new(crate::volume::medium::CloudTextures::bake(clouds.seed));
        let m = CloudMedium::new(&clouds, 0.0, Some(tex));
        let fine = FineMarch {
            max_step_m: 2.0,
            max_step_tau: f32::INFINITY,
            tau_cutoff: f32::INFINITY,
        };
        for to_sun in [
            Vec3::Y,
            Vec3::new(0.5, 0.7, 0.3).normalize(),
            Vec3::new(0.8, 0.25, -0.2).normalize(),
        ] {
            let g = SunDepthGrid::build(&m, to_sun);
            let (mut se, mut n) = (0.0f64, 0usize);
            let [nx, ny, nz] = g.nodes;
            for idx in (0..nx * ny * nz).step_by(97) {
                let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
                let tau = g.node_tau(i, j, k);
                let h = j as f32 * g.cell.y;
                let p = Vec3::new(
                    g.origin.x + i as f32 * g.cell.x + g.shear.x * h,
                    g.origin.y + h,
                    g.origin.z + k as f32 * g.cell.z + g.shear.y * h,
                );
                let (exact, _) = march_fine(&m, p, to_sun, fine);
                let d = ((-tau).exp() - (-exact).exp()) as f64;
                se += d * d;
                n += 1;
            }
            let rms = (se / n as f64).sqrt();
            assert!(
                rms < 0.01,
                "sun {to_sun}: RMS transmittance error at the nodes {rms}"
            );
        }
    }

    #[test]
    fn sweep_matches_marching_every_node() {
        let clouds = Scene::default().clouds;
        let tex = std::sync::Arc::new(crate::volume::medium::CloudTextures::bake(clouds.seed));
        let m = CloudMedium::new(&clouds, 0.0, Some(tex));
        for to_sun in [
            Vec3::Y,
            Vec3::new(0.5, 0.7, 0.3).normalize(),
            Vec3::new(0.95, 0.12, -0.2).normalize(),
        ] {
            let cells = [
                SunDepthGrid::CELLS_XZ,
                SunDepthGrid::CELLS_Y,
                SunDepthGrid::CELLS_XZ,
            ];
            let sweep = SunDepthGrid::build_sized(&m, to_sun, cells);
            let marched = SunDepthGrid::build_marched(&m, to_sun, cells);
            let (mut se, mut n, mut worst) = (0.0f64, 0usize, 0.0f32);
            for (a, b) in sweep.tau.iter().zip(marched.tau.iter()) {
                let (a, b) = (sweep.code.decode(*a), marched.code.decode(*b));
                let d = ((-a).exp() - (-b).exp()).abs();
                se += (d * d) as f64;
                n += 1;
                worst = worst.max(d);
            }
            let rms = (se / n as f64).sqrt();
            eprintln!(
                "sun {to_sun}: rms {rms:.4} worst {worst:.3} samples {} vs {}",
                sweep.samples, marched.samples
            );
            assert!(
                rms < 0.05,
                "sun {to_sun}: RMS transmittance difference {rms}"
            );
            assert!(
                sweep.samples * 2 < marched.samples,
                "sweep {} vs marched {}",
                sweep.samples,
                marched.samples
            );
        }
    }
    /// A grid shifted by the wind's displacement serves a later moment: away from the box's
    /// walls (where the edge fade does not move with the wind) it matches a grid built at that
    /// moment far better than the unshifted grid does.
    #[test]
    fn drifted_grid_follows_the_wind() {
        use crate::volume::medium::CloudTextures;
        let mut c = Scene::default().clouds;
        c.wind_speed = 30.0;
        c.wind_dir_deg = 60.0;
        let tex = Arc::new(CloudTextures::bake(c.seed));
        let (t0, dt) = (10.0, 4.0);
        let to_sun = Vec3::new(0.4, 0.8, -0.3).normalize();
        let before =
            SunDepthGrid::build_preview(&CloudMedium::new(&c, t0, Some(tex.clone())), to_sun);
        let m1 = CloudMedium::new(&c, t0 + dt, Some(tex));
        let now = SunDepthGrid::build_preview(&m1, to_sun);
        let drift = (c.wind_velocity() * dt).as_vec3();
        let drifted = before.drifted(drift);
        assert_eq!(drifted.drift(), drift);
        let (mut e_drift, mut e_stale, mut mean) = (0.0f64, 0.0f64, 0.0f64);
        let n = 4000u32;
        for k in 0..n {
            let f = |s: u32| crate::math::pixel_jitter(k, s, 9);
            let b = m1.bounds;
            // The middle 40 % of the box across, any height.
            let p = b.min + b.size() * Vec3::new(0.3 + 0.4 * f(1), f(2), 0.3 + 0.4 * f(3));
            let exact = now.tau(p) as f64;
            e_drift += (drifted.tau(p) as f64 - exact).abs();
            e_stale += (before.tau(p) as f64 - exact).abs();
            mean += exact;
        }
        let (e_drift, e_stale, mean) = (e_drift / n as f64, e_stale / n as f64, mean / n as f64);
        assert!(mean > 0.1, "the clouds cast shadows: mean τ {mean}");
        assert!(
            e_drift < 0.2 * e_stale,
            "drifted {e_drift} vs stale {e_stale}"
        );
        assert!(
            e_drift < 0.05 * mean,
            "drifted error {e_drift} vs mean τ {mean}"
        );
    }
}
