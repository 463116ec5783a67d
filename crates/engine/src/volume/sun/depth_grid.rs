//! The sun-depth grid: τ_sun precomputed on the nodes of a grid over the cloud box and
//! interpolated trilinearly (`fast`, and the terrain's cloud shadows at one lookup per vertex).
//!
//! The grid `fast` uses is sun-aligned: sheared so that node columns are sun rays, each marched
//! once from the box top down. A sun too low for the sheared domain falls back to an
//! axis-aligned grid whose every node is marched to the box exit. The grid stores optical
//! depth, not transmittance: τ interpolates well (it is exactly linear for a uniform box under
//! an overhead sun), exp(−τ) does not in dense media. It stores it in 16 bits
//! ([`DepthCode`]): half the memory of `f32`, so the lookups of a frame's view samples stay in
//! the core's cache.

use std::sync::Arc;

use glam::{Vec3, Vec3A};
use rayon::prelude::*;

use super::depth_code::DepthCode;
use super::march::{FineMarch, OpticalDepth, march_fine, sun_segment};
use crate::math::Ray;
use crate::volume::density::CloudMedium;

/// Longest quadrature step of the sun-aligned grid's column marches (m). At the default 45°
/// sun a layer is about 71 m of the sun ray, so 75 m is one midpoint sample per layer; the
/// grid's node spacing bounds what finer samples could resolve.
const SUN_ALIGNED_MAX_STEP_M: f32 = 75.0;

/// A ray in majorant-cell units ([`MajorantGrid::to_cells`](super::density::MajorantGrid::to_cells)):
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
/// no step count, division or loop, since a column's layers are each one step (the grid takes
/// the same midpoint samples four at a time, in [`SunDepthGrid::build_sun_aligned`]).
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

/// Where the nodes of an axis-aligned grid over the medium's box lie.
struct GridLayout {
    /// Nodes per axis (cells + 1).
    nodes: [usize; 3],
    /// Cell size (m).
    cell: Vec3,
    /// The box's lower corner, node (0, 0, 0).
    origin: Vec3,
}

impl GridLayout {
    /// The layout of `cells` cells per axis (at least one) over the medium's box.
    fn new(medium: &CloudMedium, cells: [usize; 3]) -> GridLayout {
        let cells = cells.map(|c| c.max(1));
        let size = medium.bounds.size();
        GridLayout {
            nodes: cells.map(|c| c + 1),
            cell: size / Vec3::new(cells[0] as f32, cells[1] as f32, cells[2] as f32),
            origin: medium.bounds.min,
        }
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
    /// Density samples the build took.
    pub samples: u64,
}

impl SunDepthGrid {
    /// Cells along x/z and y of the axis-aligned grid, the fallback for a sun too low for the
    /// sun-aligned one.
    pub const FALLBACK_CELLS_XZ: usize = 96;
    /// Layers of the axis-aligned fallback grid.
    pub const FALLBACK_CELLS_Y: usize = 24;

    /// The full-quality grid: the sun-aligned grid at [`Self::SUN_ALIGNED_CELLS_XZ`] columns per
    /// box width and [`Self::layers_for`] the box's thickness.
    pub fn build(medium: &CloudMedium, to_sun: Vec3) -> SunDepthGrid {
        Self::build_sun_aligned(
            medium,
            to_sun,
            Self::SUN_ALIGNED_CELLS_XZ,
            Self::layers_for_sun(medium.bounds.size().y, to_sun),
        )
    }

    /// The interactive preview's grid: the sun-aligned grid at `PREVIEW_CELLS_XZ` columns.
    pub fn build_preview(medium: &CloudMedium, to_sun: Vec3) -> SunDepthGrid {
        Self::build_sun_aligned(
            medium,
            to_sun,
            Self::PREVIEW_CELLS_XZ,
            Self::layers_for_sun(medium.bounds.size().y, to_sun),
        )
    }

    /// Columns per box width of the `fast` integrator's grid for `render.light_steps`:
    /// [`Self::COLUMNS_PER_LIGHT_STEP`] per step (the default 8 steps give
    /// [`Self::SUN_ALIGNED_CELLS_XZ`]), between 16 and [`Self::MAX_COLUMNS`].
    pub fn columns_for(light_steps: u32) -> usize {
        (Self::COLUMNS_PER_LIGHT_STEP * light_steps as usize).clamp(16, Self::MAX_COLUMNS)
    }

    /// See [`Self::columns_for`].
    pub const COLUMNS_PER_LIGHT_STEP: usize = 16;
    /// At most this many columns per box width (16 light steps): leaves the sheared domain room
    /// for a sun 80° from the zenith within [`Self::SUN_ALIGNED_MAX_NODES`].
    pub const MAX_COLUMNS: usize = 256;

    /// Horizontal cells of the sun-aligned grid per box width, and its layers: finer columns
    /// buy accuracy across sun rays (where shadow edges are) at a build time that grows with
    /// their square; layers resolve τ along each sun ray, which under a low sun changes from 0
    /// to several within a cloud top's first tens of metres (see [`Self::layers_for`]).
    pub const SUN_ALIGNED_CELLS_XZ: usize = 128;
    /// The fewest layers of the sun-aligned grid.
    pub const SUN_ALIGNED_CELLS_Y: usize = 24;
    /// The most layers of the sun-aligned grid.
    pub const SUN_ALIGNED_MAX_CELLS_Y: usize = 128;
    /// The thickest layer of the sun-aligned grid (m).
    pub const SUN_ALIGNED_LAYER_M: f32 = 25.0;

    /// Layers of the sun-aligned grid for a cloud box `thickness_m` thick: at most
    /// [`Self::SUN_ALIGNED_LAYER_M`] apart, between [`Self::SUN_ALIGNED_CELLS_Y`] and
    /// [`Self::SUN_ALIGNED_MAX_CELLS_Y`]. Layers 50 m apart (24 over the 1.2 km default box)
    /// left the sunlit tops of clouds under a low sun tens of per cent too dark.
    pub fn layers_for(thickness_m: f32) -> usize {
        ((thickness_m / Self::SUN_ALIGNED_LAYER_M).ceil() as usize)
            .clamp(Self::SUN_ALIGNED_CELLS_Y, Self::SUN_ALIGNED_MAX_CELLS_Y)
    }

    /// [`Self::layers_for`], and for a low sun enough layers that consecutive ones are at most
    /// 75 m (the column march's longest step) apart along the sun's ray: τ is interpolated
    /// linearly between layers along it, and at 5° elevation 25 m layers are 287 m of ray
    /// apart. The column march takes a step per 75 m anyway, so the extra layers cost memory
    /// more than samples; at most [`Self::SUN_ALIGNED_GRAZING_MAX_CELLS_Y`].
    pub fn layers_for_sun(thickness_m: f32, to_sun: Vec3) -> usize {
        let along_ray = if to_sun.y > 1e-3 {
            ((thickness_m / (SUN_ALIGNED_MAX_STEP_M * to_sun.y)).ceil() as usize)
                .min(Self::SUN_ALIGNED_GRAZING_MAX_CELLS_Y)
        } else {
            0
        };
        Self::layers_for(thickness_m).max(along_ray)
    }
    /// The most layers of the sun-aligned grid under a low sun.
    pub const SUN_ALIGNED_GRAZING_MAX_CELLS_Y: usize = 256;
    /// Columns of the preview's grid: coarser, for the half-size preview frames.
    pub const PREVIEW_CELLS_XZ: usize = 96;
    /// Largest node count per horizontal axis of the sun-aligned grid (a low sun widens its
    /// domain, and its columns spread out to stay within it); the axis-aligned marched grid
    /// serves only a sun within 0.06° of the horizon.
    pub const SUN_ALIGNED_MAX_NODES: usize = 512;

    /// The sun-aligned grid: node columns run along sun rays (a grid sheared by the sun's
    /// slope), so each column is one ray marched once from the box top down, recording τ at
    /// every layer: τ_j = τ_{j+1} + ∫ σt from layer j to layer j+1 along the ray. No
    /// interpolation enters the build (no numerical diffusion), each column costs one march,
    /// and the resolution across rays — where shadows have their edges — can be twice that of
    /// the axis-aligned grid for less work. Falls back to [`Self::build_marched`] for a sun too
    /// low for the sheared domain (more than `SUN_ALIGNED_MAX_NODES` nodes across).
    pub fn build_sun_aligned(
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
                [
                    Self::FALLBACK_CELLS_XZ,
                    Self::FALLBACK_CELLS_Y,
                    Self::FALLBACK_CELLS_XZ,
                ],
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
        // A low sun widens the sheared domain: its columns spread out to fit it.
        let across = (hi.x - lo.x).max(hi.z - lo.z);
        let target = (size.x.max(size.z) / cells_xz.max(1) as f32)
            .max(across / (Self::SUN_ALIGNED_MAX_NODES - 2) as f32)
            .max(1e-3);
        let n_x = ((hi.x - lo.x) / target).ceil() as usize;
        let n_z = ((hi.z - lo.z) / target).ceil() as usize;
        if n_x + 1 > Self::SUN_ALIGNED_MAX_NODES || n_z + 1 > Self::SUN_ALIGNED_MAX_NODES {
            return fallback();
        }
        let (n_x, n_z) = (n_x.max(1), n_z.max(1));
        let cell = Vec3::new((hi.x - lo.x) / n_x as f32, dy, (hi.z - lo.z) / n_z as f32);
        let nodes = [n_x + 1, cells_y + 1, n_z + 1];
        // Steps along a sun ray need not be finer than half the columns' spacing across them,
        // which bounds what the grid resolves (the box's columns, about 100 m apart, keep the
        // 75 m steps; the far layer's coarser grids, 333 m to 2 km apart, take fewer).
        let max_step = SUN_ALIGNED_MAX_STEP_M
            .max(0.5 * cell.x.min(cell.z))
            .max(1e-3);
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

    /// Precomputes the grid by marching from every node to the box exit with steps of half the
    /// smallest cell side. No optical-depth cutoff and no τ bound on the step: the grid holds ∫σt, whose
    /// accuracy depends on resolving σt's variation, not on τ, and large τ values must stay
    /// exact for the interpolation between a dense node and a clear one.
    pub fn build_marched(medium: &CloudMedium, to_sun: Vec3, cells: [usize; 3]) -> SunDepthGrid {
        let GridLayout {
            nodes,
            cell,
            origin,
        } = GridLayout::new(medium, cells);
        let settings = FineMarch {
            max_step_m: 0.5 * cell.min_element().max(1e-3),
            max_step_tau: f32::INFINITY,
            tau_cutoff: f32::INFINITY,
        };
        let results: Vec<OpticalDepth> = (0..nodes[0] * nodes[1] * nodes[2])
            .into_par_iter()
            .map(|idx| {
                let i = idx % nodes[0];
                let j = (idx / nodes[0]) % nodes[1];
                let k = idx / (nodes[0] * nodes[1]);
                let p = origin + cell * Vec3::new(i as f32, j as f32, k as f32);
                march_fine(medium, p, to_sun, settings)
            })
            .collect();
        let samples = results.iter().map(|r| r.samples as u64).sum();
        let tau: Vec<f32> = results.into_iter().map(|r| r.tau).collect();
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
    use crate::volume::sun::march::march_equal_steps;

    #[test]
    fn light_steps_map_to_grid_columns() {
        assert_eq!(
            SunDepthGrid::columns_for(8),
            SunDepthGrid::SUN_ALIGNED_CELLS_XZ
        );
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
    fn uniform_box_overhead_sun_is_exact() {
        let m = uniform(0.01);
        let p = Vec3::new(100.0, 1200.0, -300.0); // 300 m below the top
        let expect = 0.01 * 300.0;
        let a = march_equal_steps(&m, p, Vec3::Y, 8).tau;
        let b = march_fine(
            &m,
            p,
            Vec3::Y,
            FineMarch {
                max_step_m: 5.0,
                max_step_tau: 0.05,
                tau_cutoff: 1e9,
            },
        )
        .tau;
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
        let b = march_fine(
            &m,
            p,
            to_sun,
            FineMarch {
                max_step_m: 5.0,
                max_step_tau: 0.05,
                tau_cutoff: 1e9,
            },
        )
        .tau;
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
        let g = SunDepthGrid::build_sun_aligned(&m, to_sun, 64, 16);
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
        let tex = std::sync::Arc::new(crate::volume::density::CloudTextures::bake(clouds.seed));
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
                let exact = march_fine(&m, p, to_sun, fine).tau;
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

    /// A sun 1° above the horizon shears the grid's domain across 80 km: its columns spread
    /// out to fit the node limit, and the grid stays sun-aligned (it was the axis-aligned
    /// grid of marches from every node, nine times slower), its nodes within 0.01 RMS of
    /// transmittance of the converged march (0.002 measured).
    #[test]
    fn a_grazing_sun_keeps_the_sun_aligned_grid() {
        let clouds = Scene::default().clouds;
        let tex = std::sync::Arc::new(crate::volume::density::CloudTextures::bake(clouds.seed));
        let m = CloudMedium::new(&clouds, 0.0, Some(tex));
        let elevation = 1.0f32.to_radians();
        let to_sun = Vec3::new(elevation.cos(), elevation.sin(), 0.0);
        let g = SunDepthGrid::build_sun_aligned(
            &m,
            to_sun,
            SunDepthGrid::PREVIEW_CELLS_XZ,
            SunDepthGrid::layers_for_sun(m.bounds.size().y, to_sun),
        );
        assert!(g.shear != glam::Vec2::ZERO, "the marched fallback");
        assert!(g.nodes[0] <= SunDepthGrid::SUN_ALIGNED_MAX_NODES);
        let fine = FineMarch {
            max_step_m: 5.0,
            max_step_tau: f32::INFINITY,
            tau_cutoff: f32::INFINITY,
        };
        let (mut se, mut n, mut lit) = (0.0f64, 0usize, 0usize);
        let [nx, ny, nz] = g.nodes;
        for idx in (0..nx * ny * nz).step_by(3001) {
            let (i, j, k) = (idx % nx, (idx / nx) % ny, idx / (nx * ny));
            let h = j as f32 * g.cell.y;
            let p = Vec3::new(
                g.origin.x + i as f32 * g.cell.x + g.shear.x * h,
                g.origin.y + h,
                g.origin.z + k as f32 * g.cell.z + g.shear.y * h,
            );
            if !(p.x >= m.bounds.min.x && p.x <= m.bounds.max.x) {
                continue;
            }
            let exact = march_fine(&m, p, to_sun, fine).tau;
            let d = f64::from((-g.node_tau(i, j, k)).exp() - (-exact).exp());
            se += d * d;
            n += 1;
            lit += usize::from(exact < 2.0);
        }
        let rms = (se / n as f64).sqrt();
        assert!(n > 200 && lit > 20, "{n} nodes, {lit} lit");
        assert!(rms < 0.01, "RMS transmittance error at the nodes {rms}");
    }

    #[test]
    fn drifted_grid_follows_the_wind() {
        use crate::volume::density::CloudTextures;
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
