//! Terrain to the horizon (`terrain.lod`): nested square levels of detail around the camera —
//! geometry clipmaps — drawn by our rasterizer like any mesh.
//!
//! Level `k` is a lattice of cells `FINEST_CELL_M · 2^k` wide on the world grid of that size,
//! centred on the camera's ground point (snapped to every second vertex), with a hole where
//! the finer level `k − 1` lies. Every vertex takes its height from the one [`Ground`]
//! function, so levels and distances agree on the surface; they differ only in how finely
//! they sample it.
//!
//! **Which level where.** A level's *vertical error* `δ_k` — how far its triangles stray from
//! the ground — is measured once per terrain by sampling cells ([`LevelErrors`]). Seen from
//! distance `d`, a vertical error `δ` spans at most `δ · f / d` pixels, with `f` the frame's
//! pixels per radian at its corner, where the projection stretches most. Level `k + 1` is
//! good enough beyond `D_{k+1} = δ_{k+1} · f / tolerance`, so level `k` reaches out to there
//! and the coarser one takes over. The finest level is the coarsest whose `D` lies below the
//! camera's height above the highest ground; the outermost reaches the horizon (at least
//! [`MIN_REACH_M`]).
//!
//! **No cracks.** A level's outer edge meets the next coarser level's hole edge, which has
//! every second of its vertices. The odd edge vertices are collapsed onto their neighbours
//! (toward lower indices, which keeps the lattice's diagonal valid on all four sides), so the
//! two levels share whole edges with bit-identical end points: no T-junction, no gap. The
//! shared vertices take their normals from differences over the coarser level's spacing on
//! both sides, so the Gouraud colours match across the seam too.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::{Ground, Mesh};

/// The finest cells (m): at the foot of a camera a few metres up.
pub const FINEST_CELL_M: f64 = 3.0;
/// Levels at most: the coarsest cells are `3 · 2^13` m ≈ 24.6 km.
pub const MAX_LEVELS: usize = 14;
/// The terrain reaches at least this far from the camera (m), and to its horizon beyond.
pub const MIN_REACH_M: f64 = 150_000.0;
/// ... but not farther than this (m): the horizon of a camera 10 km up over 2 km peaks.
pub const MAX_REACH_M: f64 = 550_000.0;
/// A level reaches at most as far as its cells span this many pixels across (at the frame's
/// centre): beyond, finer triangles than this would be drawn for detail below a pixel's
/// height on rugged ground, and the next level takes over, with the error the frame then
/// reports ([`LodSelection::error_px`]).
pub const MIN_CELL_PX: f64 = 4.0;
/// A level spans at most this many cells from its centre to its edge (a very narrow field of
/// view would ask for more; [`LodSelection::error_px`] then reports the larger bound).
pub const MAX_HALF_CELLS: i64 = 4096;
/// The measured errors are maxima over samples; this margin covers the cells not sampled.
pub const ERROR_MARGIN: f64 = 1.2;
/// Cells sampled per level to measure its error, and points per side of each.
const ERROR_SAMPLE_CELLS: usize = 512;
const ERROR_SAMPLE_SIDE: usize = 5;

/// The cell size of level `k` (m).
pub fn cell_m(level: usize) -> f64 {
    FINEST_CELL_M * (1u64 << level) as f64
}

/// How far each level's triangles stray from the ground, measured once per terrain.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelErrors {
    /// Per level, fine to coarse: the largest vertical distance (m) between the level's
    /// triangles and the ground over the sampled cells, times [`ERROR_MARGIN`], and never
    /// less than a finer level's.
    pub vertical_m: Vec<f64>,
    /// The highest ground anywhere (m, above the tangent plane).
    pub max_y: f64,
    /// The lowest ground anywhere (m, above the tangent plane).
    pub min_y: f64,
}

impl LevelErrors {
    /// Samples `ERROR_SAMPLE_CELLS` cells of every level within `sample_half_m` of the origin
    /// (deterministically), each at `ERROR_SAMPLE_SIDE²` points.
    pub fn measure(ground: &Ground, sample_half_m: f64) -> LevelErrors {
        let raw: Vec<f64> = (0..MAX_LEVELS)
            .into_par_iter()
            .map(|k| {
                let s = cell_m(k);
                let mut worst = 0.0f64;
                for c in 0..ERROR_SAMPLE_CELLS {
                    let (u, v) = (unit_hash(k, c, 0), unit_hash(k, c, 1));
                    let x0 = ((u * 2.0 - 1.0) * sample_half_m / s).floor() * s;
                    let z0 = ((v * 2.0 - 1.0) * sample_half_m / s).floor() * s;
                    let h00 = ground.surface_y(x0, z0);
                    let h10 = ground.surface_y(x0 + s, z0);
                    let h01 = ground.surface_y(x0, z0 + s);
                    let h11 = ground.surface_y(x0 + s, z0 + s);
                    for a in 0..ERROR_SAMPLE_SIDE {
                        for b in 0..ERROR_SAMPLE_SIDE {
                            let fu = (a as f64 + 0.5) / ERROR_SAMPLE_SIDE as f64;
                            let fv = (b as f64 + 0.5) / ERROR_SAMPLE_SIDE as f64;
                            let drawn = lattice_cell_height([h00, h10, h01, h11], fu, fv);
                            let truth = ground.surface_y(x0 + fu * s, z0 + fv * s);
                            worst = worst.max((truth - drawn).abs());
                        }
                    }
                }
                worst * ERROR_MARGIN
            })
            .collect();
        let mut vertical_m = Vec::with_capacity(MAX_LEVELS);
        for e in raw {
            let finer = vertical_m.last().copied().unwrap_or(0.0);
            vertical_m.push(e.max(finer));
        }
        LevelErrors {
            vertical_m,
            max_y: ground.max_height_m(),
            min_y: ground.min_height_m(),
        }
    }
}

/// The height the two triangles of a lattice cell draw at `(u, v) ∈ [0, 1]²` from its corner
/// heights `[h(0,0), h(1,0), h(0,1), h(1,1)]`, split along the (1,0)–(0,1) diagonal as
/// the patch lattice's triangles split it.
pub fn lattice_cell_height(h: [f64; 4], u: f64, v: f64) -> f64 {
    let [h00, h10, h01, h11] = h;
    if u + v <= 1.0 {
        h00 + u * (h10 - h00) + v * (h01 - h00)
    } else {
        h11 + (1.0 - u) * (h01 - h11) + (1.0 - v) * (h10 - h11)
    }
}

/// A number in [0, 1) from `(level, cell, axis)`: splitmix64.
fn unit_hash(level: usize, cell: usize, axis: u64) -> f64 {
    let mut z = (level as u64) << 40 ^ (cell as u64) << 2 ^ axis;
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// What the levels are chosen for: where the eye is and how finely the frame samples angles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LodView {
    /// The eye (world, m).
    pub eye: DVec3,
    /// Pixels per radian where the frame's projection stretches most (its corner).
    pub pixels_per_radian: f64,
    /// Pixels per radian at the frame's centre (the focal length in pixels).
    pub focal_px: f64,
    /// The largest screen error allowed (px).
    pub tolerance_px: f64,
}

impl LodView {
    /// The view of a camera: `view`'s eye, and its pixels per radian at the frame's corner,
    /// `f · (1 + tan² θ_corner)` with `f` the focal length in pixels.
    pub fn of(view: &crate::camera::View, tolerance_px: f64) -> LodView {
        let (w, h) = (f64::from(view.width), f64::from(view.height));
        let focal_px = 0.5 * h / f64::from(view.tan_half_fov_y);
        let tan2_corner = (0.25 * (w * w + h * h)) / (focal_px * focal_px);
        LodView {
            eye: view.eye.as_dvec3(),
            pixels_per_radian: focal_px * (1.0 + tan2_corner),
            focal_px,
            tolerance_px,
        }
    }
}

/// Lattice vertex indices on the world grid of one level: vertex `(i, j)` lies at
/// `(i · cell, j · cell)`.
pub type LatticeIndex = [i64; 2];

/// One level of the clipmap: which cells of which lattice, and what it must leave open.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LevelKey {
    /// The level: cells of [`cell_m`]`(level)`.
    pub level: u8,
    /// The lattice vertex the square is centred on (even indices).
    pub centre: LatticeIndex,
    /// Half the square's side, in cells (even).
    pub half_cells: i64,
    /// The finer level's square (lattice vertices, inclusive), left open; `None` for the finest.
    pub hole: Option<[LatticeIndex; 2]>,
    /// The outermost level, whose outer edge meets no coarser level.
    pub outermost: bool,
}

impl LevelKey {
    /// Cells drawn: the square less the hole.
    pub fn cells(&self) -> i64 {
        let side = 2 * self.half_cells;
        let hole = self
            .hole
            .map_or(0, |[lo, hi]| (hi[0] - lo[0]) * (hi[1] - lo[1]));
        side * side - hole
    }

    /// The square's lower and upper lattice vertices.
    pub fn square(&self) -> [LatticeIndex; 2] {
        let w = self.half_cells;
        [
            [self.centre[0] - w, self.centre[1] - w],
            [self.centre[0] + w, self.centre[1] + w],
        ]
    }

    /// The square's half side (m).
    pub fn half_side_m(&self) -> f64 {
        self.half_cells as f64 * cell_m(self.level as usize)
    }
}

/// The reach of the terrain from an eye `eye_y` metres up, over ground at most `max_y` high,
/// on a planet of `planet_radius_m` (0 = flat): the distance to the horizon plus that of the
/// highest peaks beyond it, within [`MIN_REACH_M`]..[`MAX_REACH_M`].
pub fn reach_m(eye_y: f64, max_y: f64, planet_radius_m: f64) -> f64 {
    if planet_radius_m <= 0.0 {
        return MIN_REACH_M;
    }
    let horizon = |h: f64| (2.0 * planet_radius_m * h.max(0.0) + h.max(0.0).powi(2)).sqrt();
    (horizon(eye_y) + horizon(max_y)).clamp(MIN_REACH_M, MAX_REACH_M)
}

/// The levels chosen for a view and the error bound they meet.
#[derive(Clone, Debug, PartialEq)]
pub struct LodSelection {
    /// Fine to coarse.
    pub levels: Vec<LevelKey>,
    /// The largest screen distance (px) between the drawn surface and the ground that the
    /// levels' measured errors allow: within the tolerance unless [`MIN_CELL_PX`] cut a level
    /// short. Ground nearer the eye than the finest level's good distance (a few tens of
    /// metres: a camera just over the grass) is not counted.
    pub error_px: f64,
}

/// The levels for `view`, fine to coarse (see the module's text).
pub fn select_levels(view: &LodView, errors: &LevelErrors, reach_m: f64) -> Vec<LevelKey> {
    select(view, errors, reach_m).levels
}

/// [`select_levels`] with the error bound the levels meet.
pub fn select(view: &LodView, errors: &LevelErrors, reach_m: f64) -> LodSelection {
    let h_min = (view.eye.y - errors.max_y).max(0.0);
    // Beyond this distance a level's error is within the tolerance.
    let good_beyond =
        |k: usize| errors.vertical_m[k] * view.pixels_per_radian / view.tolerance_px.max(1e-6);
    let finest = (0..MAX_LEVELS)
        .rev()
        .find(|&k| good_beyond(k) <= h_min)
        .unwrap_or(0);
    let mut levels: Vec<LevelKey> = Vec::new();
    for k in finest..MAX_LEVELS {
        let s = cell_m(k);
        let snap = |v: f64| 2 * (v / (2.0 * s)).round() as i64;
        let centre = [snap(view.eye.x), snap(view.eye.z)];
        // Within this horizontal radius the next level would be too coarse.
        let coarser_too_coarse = if k + 1 < MAX_LEVELS {
            let d = good_beyond(k + 1);
            (d * d - h_min * h_min)
                .max(0.0)
                .sqrt()
                .min(s * view.focal_px / MIN_CELL_PX)
        } else {
            f64::INFINITY
        };
        // The eye lies within one cell of the centre on each axis.
        let last_level = k + 1 == MAX_LEVELS;
        let cover_m = (coarser_too_coarse + s).min(reach_m);
        let needed = (cover_m / s).ceil() as i64;
        // The outermost reaches the horizon, unless that takes more cells than a level has.
        let outermost = last_level || (cover_m >= reach_m && needed <= MAX_HALF_CELLS);
        let mut half = if last_level {
            needed
        } else {
            needed.min(MAX_HALF_CELLS)
        };
        let hole = levels.last().map(|finer| {
            let [lo, hi] = finer.square();
            [[lo[0] / 2, lo[1] / 2], [hi[0] / 2, hi[1] / 2]]
        });
        if let Some([lo, hi]) = hole {
            // At least two cells of this level around the hole.
            for axis in 0..2 {
                half = half
                    .max(centre[axis] - lo[axis] + 2)
                    .max(hi[axis] - centre[axis] + 2);
            }
        }
        let half = (half.max(2) + 1) & !1;
        levels.push(LevelKey {
            level: k as u8,
            centre,
            half_cells: half,
            hole,
            outermost,
        });
        if outermost {
            break;
        }
    }
    // Each level is seen from at least the eye's height over the ground, and from beyond
    // its hole's edge. The finest cells seen from closer than their own good distance (an
    // eye a few metres over the ground) are the limit of the scheme: not counted.
    let error_px = levels
        .iter()
        .filter(|l| l.hole.is_some() || good_beyond(l.level as usize) <= h_min)
        .map(|l| {
            let s = cell_m(l.level as usize);
            let inner = l.hole.map_or(0.0, |[lo, hi]| {
                let lo = [lo[0] as f64 * s, lo[1] as f64 * s];
                let hi = [hi[0] as f64 * s, hi[1] as f64 * s];
                let (ex, ez) = (view.eye.x, view.eye.z);
                (ex - lo[0])
                    .min(hi[0] - ex)
                    .min(ez - lo[1])
                    .min(hi[1] - ez)
                    .max(0.0)
            });
            let d = (inner * inner + h_min * h_min).sqrt().max(1e-3);
            errors.vertical_m[l.level as usize] * view.pixels_per_radian / d
        })
        .fold(0.0, f64::max);
    LodSelection { levels, error_px }
}

/// Cells per side of a block: levels are built, culled and shaded in blocks.
pub const BLOCK_CELLS: i64 = 32;

/// One block of one level: the level's cells `[block · BLOCK_CELLS, (block + 1) · BLOCK_CELLS)`
/// on each axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BlockKey {
    /// The level the block belongs to.
    pub level: LevelKey,
    /// The block's index on the level's world grid of blocks.
    pub block: LatticeIndex,
}

impl BlockKey {
    /// The lattice vertices the block's cells span, clipped to its level's square.
    pub fn span(&self) -> [LatticeIndex; 2] {
        let [lo, hi] = self.level.square();
        let b = self.block;
        [
            [
                (b[0] * BLOCK_CELLS).max(lo[0]),
                (b[1] * BLOCK_CELLS).max(lo[1]),
            ],
            [
                ((b[0] + 1) * BLOCK_CELLS).min(hi[0]),
                ((b[1] + 1) * BLOCK_CELLS).min(hi[1]),
            ],
        ]
    }

    /// Whether the hole covers the whole block.
    pub fn in_hole(&self) -> bool {
        let [lo, hi] = self.span();
        self.level.hole.is_some_and(|[hl, hh]| {
            lo[0] >= hl[0] && hi[0] <= hh[0] && lo[1] >= hl[1] && hi[1] <= hh[1]
        })
    }

    /// World bounds of the block's surface, conservative: the ground's height range less the
    /// curvature's drop over the block.
    pub fn bounds(&self, ground: &Ground, errors: &LevelErrors) -> (Vec3, Vec3) {
        let s = cell_m(self.level.level as usize);
        let [lo, hi] = self.span();
        let (x0, z0, x1, z1) = (
            lo[0] as f64 * s,
            lo[1] as f64 * s,
            hi[0] as f64 * s,
            hi[1] as f64 * s,
        );
        let r = ground.planet_radius_m();
        let nearest = |a: f64, b: f64| {
            if a > 0.0 {
                a
            } else if b < 0.0 {
                b
            } else {
                0.0
            }
        };
        let farthest = |a: f64, b: f64| if a.abs() > b.abs() { a } else { b };
        let drop_min = super::ground::curvature_drop_m(nearest(x0, x1), nearest(z0, z1), r);
        let drop_max = super::ground::curvature_drop_m(farthest(x0, x1), farthest(z0, z1), r);
        (
            Vec3::new(x0 as f32, (errors.min_y - drop_max) as f32 - 1.0, z0 as f32),
            Vec3::new(x1 as f32, (errors.max_y - drop_min) as f32 + 1.0, z1 as f32),
        )
    }
}

/// The blocks of `levels` that `view` may see (none wholly in a hole, none outside its
/// frustum), fine to coarse and in row order within a level.
pub fn select_blocks(
    levels: &[LevelKey],
    ground: &Ground,
    errors: &LevelErrors,
    view: &crate::camera::View,
) -> Vec<BlockKey> {
    let mut out = Vec::new();
    for level in levels {
        let [lo, hi] = level.square();
        let (b0, b1) = (
            [lo[0].div_euclid(BLOCK_CELLS), lo[1].div_euclid(BLOCK_CELLS)],
            [
                (hi[0] - 1).div_euclid(BLOCK_CELLS),
                (hi[1] - 1).div_euclid(BLOCK_CELLS),
            ],
        );
        for bj in b0[1]..=b1[1] {
            for bi in b0[0]..=b1[0] {
                let key = BlockKey {
                    level: *level,
                    block: [bi, bj],
                };
                if key.in_hole() {
                    continue;
                }
                let (min, max) = key.bounds(ground, errors);
                if !view.outside_frustum(min, max) {
                    out.push(key);
                }
            }
        }
    }
    out
}

/// What one block's mesh depends on: its level's cell, its cells (the block cut to its
/// level's square), the part of the hole among them and which of its sides lie on the level's
/// outer edge. A camera that moves shifts every level's square and hole, but most blocks keep
/// their shape: caches of built and shaded blocks are keyed by it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BlockShape {
    /// The level: cells of [`cell_m`]`(level)`.
    pub level: u8,
    /// The block's block index on its level's world grid of blocks.
    pub block: LatticeIndex,
    /// The lattice vertices its cells span ([`BlockKey::span`]).
    pub span: [LatticeIndex; 2],
    /// The hole's cells among them (lower and upper lattice vertices), if any.
    pub hole: Option<[LatticeIndex; 2]>,
    /// Whether its low-`i`, high-`i`, low-`j` and high-`j` sides lie on the level's outer
    /// edge, which meets a coarser level (none for the outermost level).
    pub outer_edges: [bool; 4],
}

impl BlockKey {
    /// The block's [`BlockShape`].
    pub fn shape(&self) -> BlockShape {
        let [blo, bhi] = self.span();
        let [lo, hi] = self.level.square();
        let hole = self.level.hole.and_then(|[hl, hh]| {
            let (a, b) = (
                [hl[0].max(blo[0]), hl[1].max(blo[1])],
                [hh[0].min(bhi[0]), hh[1].min(bhi[1])],
            );
            (a[0] < b[0] && a[1] < b[1]).then_some([a, b])
        });
        let edges = !self.level.outermost;
        BlockShape {
            level: self.level.level,
            block: self.block,
            span: [blo, bhi],
            hole,
            outer_edges: [
                edges && blo[0] == lo[0],
                edges && bhi[0] == hi[0],
                edges && blo[1] == lo[1],
                edges && bhi[1] == hi[1],
            ],
        }
    }
}

/// Lattice vertices of a height tile beyond its block on each side (for the normals'
/// differences over the coarser spacing at an outer edge).
const TILE_PAD: i64 = 2;

/// The ground's heights over one whole block of one level and `TILE_PAD` vertices around
/// it: what every shape of that block reads, so that a block cut anew by a moved square
/// costs no new evaluation of the ground.
#[derive(Clone, Debug)]
pub struct HeightTile {
    /// The lattice vertex of the first height.
    origin: LatticeIndex,
    side: usize,
    heights: Vec<f64>,
}

impl HeightTile {
    /// The tile of block `block` of level `level` (see [`BlockShape`]).
    pub fn of(ground: &Ground, level: u8, block: LatticeIndex) -> HeightTile {
        let s = cell_m(level as usize);
        let origin = [
            block[0] * BLOCK_CELLS - TILE_PAD,
            block[1] * BLOCK_CELLS - TILE_PAD,
        ];
        let side = (BLOCK_CELLS + 1 + 2 * TILE_PAD) as usize;
        let heights = (0..side * side)
            .map(|k| {
                let (i, j) = (origin[0] + (k % side) as i64, origin[1] + (k / side) as i64);
                ground.surface_y(i as f64 * s, j as f64 * s)
            })
            .collect();
        HeightTile {
            origin,
            side,
            heights,
        }
    }

    #[inline]
    fn at(&self, i: i64, j: i64) -> f64 {
        self.heights[(j - self.origin[1]) as usize * self.side + (i - self.origin[0]) as usize]
    }
}

/// Builds one block's triangles (world positions, the ground's normals, counter-clockwise
/// seen from above).
pub fn build_block(ground: &Ground, block: &BlockKey) -> Mesh {
    let shape = block.shape();
    build_shape(&shape, &HeightTile::of(ground, shape.level, shape.block))
}

/// [`build_block`] of a block's shape, with the heights of its block's tile.
pub fn build_shape(shape: &BlockShape, tile: &HeightTile) -> Mesh {
    let s = cell_m(shape.level as usize);
    let [blo, bhi] = shape.span;
    let height = |i: i64, j: i64| tile.at(i, j);
    let in_hole = |i: i64, j: i64| {
        shape
            .hole
            .is_some_and(|[hl, hh]| i >= hl[0] && i < hh[0] && j >= hl[1] && j < hh[1])
    };
    let [edge_i0, edge_i1, edge_j0, edge_j1] = shape.outer_edges;
    let on_edge_column = |i: i64| (edge_i0 && i == blo[0]) || (edge_i1 && i == bhi[0]);
    let on_edge_row = |j: i64| (edge_j0 && j == blo[1]) || (edge_j1 && j == bhi[1]);
    let on_outer_edge = |i: i64, j: i64| on_edge_column(i) || on_edge_row(j);
    // Odd vertices of the outer edge fall onto their lower neighbour along it: the coarser
    // level has only the even ones.
    let collapse = |i: i64, j: i64| -> LatticeIndex {
        if on_edge_row(j) && i.rem_euclid(2) == 1 {
            [i - 1, j]
        } else if on_edge_column(i) && j.rem_euclid(2) == 1 {
            [i, j - 1]
        } else {
            [i, j]
        }
    };
    let lattice_side = (bhi[0] - blo[0] + 1) as usize;
    let slot = |v: LatticeIndex| (v[1] - blo[1]) as usize * lattice_side + (v[0] - blo[0]) as usize;
    let mut compact = vec![u32::MAX; lattice_side * (bhi[1] - blo[1] + 1) as usize];
    let mut vertices: Vec<LatticeIndex> = Vec::new();
    let mut indices: Vec<[u32; 3]> = Vec::new();
    for j in blo[1]..bhi[1] {
        for i in blo[0]..bhi[0] {
            if in_hole(i, j) {
                continue;
            }
            let a = collapse(i, j);
            let b = collapse(i + 1, j);
            let c = collapse(i, j + 1);
            let d = collapse(i + 1, j + 1);
            for tri in [[a, c, b], [b, c, d]] {
                // Drop what a collapse merged into a segment. A triangle whose corners the
                // collapse lined up seen from above stays: it stands upright between the
                // hills of its corners and closes the surface there.
                if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                    continue;
                }
                let t = tri.map(|v| {
                    let k = slot(v);
                    if compact[k] == u32::MAX {
                        compact[k] = vertices.len() as u32;
                        vertices.push(v);
                    }
                    compact[k]
                });
                indices.push(t);
                // An upright one is seen from either side: both windings, so back-face
                // culling keeps the one facing the eye.
                let [p, q, r] = tri;
                if (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]) == 0 {
                    indices.push([t[0], t[2], t[1]]);
                }
            }
        }
    }
    let (positions, normals): (Vec<Vec3>, Vec<Vec3>) = vertices
        .iter()
        .map(|&[i, j]| {
            // The outer edge's vertices are the coarser level's: differences over its spacing.
            let m = if on_outer_edge(i, j) { 2 } else { 1 };
            let dx = (height(i + m, j) - height(i - m, j)) / (2.0 * m as f64 * s);
            let dz = (height(i, j + m) - height(i, j - m)) / (2.0 * m as f64 * s);
            let normal = DVec3::new(-dx, 1.0, -dz).normalize().as_vec3();
            let p = Vec3::new(
                (i as f64 * s) as f32,
                height(i, j) as f32,
                (j as f64 * s) as f32,
            );
            (p, normal)
        })
        .unzip();
    Mesh {
        positions,
        normals,
        indices,
    }
}

/// The levels' meshes joined into one, and where each level's vertices lie in it.
pub fn join(levels: &[&Mesh]) -> (Mesh, Vec<std::ops::Range<usize>>) {
    let vertices: usize = levels.iter().map(|m| m.positions.len()).sum();
    let triangles: usize = levels.iter().map(|m| m.indices.len()).sum();
    let mut out = Mesh {
        positions: Vec::with_capacity(vertices),
        normals: Vec::with_capacity(vertices),
        indices: Vec::with_capacity(triangles),
    };
    let mut ranges = Vec::with_capacity(levels.len());
    for m in levels {
        let base = out.positions.len();
        out.positions.extend_from_slice(&m.positions);
        out.normals.extend_from_slice(&m.normals);
        out.indices
            .extend(m.indices.iter().map(|t| t.map(|i| i + base as u32)));
        ranges.push(base..out.positions.len());
    }
    (out, ranges)
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;
    use crate::camera::View;
    use crate::scene::{CameraSettings, Scene};

    fn ground() -> Ground {
        Ground::new(&Scene::default().terrain, None).bent(6_371_000.0)
    }

    fn errors(g: &Ground) -> LevelErrors {
        LevelErrors::measure(g, 30_000.0)
    }

    /// Every block of every level (no frustum).
    fn all_blocks(levels: &[LevelKey]) -> Vec<BlockKey> {
        let mut out = Vec::new();
        for level in levels {
            let [lo, hi] = level.square();
            for bj in lo[1].div_euclid(BLOCK_CELLS)..=(hi[1] - 1).div_euclid(BLOCK_CELLS) {
                for bi in lo[0].div_euclid(BLOCK_CELLS)..=(hi[0] - 1).div_euclid(BLOCK_CELLS) {
                    let b = BlockKey {
                        level: *level,
                        block: [bi, bj],
                    };
                    if !b.in_hole() {
                        out.push(b);
                    }
                }
            }
        }
        out
    }

    #[test]
    fn errors_grow_with_the_cell_and_bound_the_sampled_cells() {
        let g = ground();
        let e = errors(&g);
        assert_eq!(e.vertical_m.len(), MAX_LEVELS);
        assert!(e.vertical_m.windows(2).all(|w| w[1] >= w[0]));
        // Fine cells resolve the finest octave (208 m): centimetres; coarse ones miss hills.
        assert!(
            e.vertical_m[0] < 0.1 && e.vertical_m[8] > 10.0,
            "{:?}",
            e.vertical_m
        );
        // Within the relief (and the curvature's chord error) everywhere.
        let relief = Scene::default().terrain.relief;
        let s = cell_m(MAX_LEVELS - 1);
        assert!(e.vertical_m[MAX_LEVELS - 1] <= ERROR_MARGIN * (relief + s * s / 8.0 / 6.371e6));
        assert_eq!((e.min_y, e.max_y), (0.0, relief));
    }

    #[test]
    fn levels_nest_and_reach_the_horizon() {
        let g = ground();
        let e = errors(&g);
        for eye_y in [10.0, 300.0, 1500.0, 6800.0, 10_000.0] {
            let view = LodView {
                eye: DVec3::new(-7000.0, eye_y, 12_345.0),
                pixels_per_radian: 1467.0,
                focal_px: 965.0,
                tolerance_px: 1.0,
            };
            let reach = reach_m(eye_y, e.max_y, 6_371_000.0);
            assert!(reach >= MIN_REACH_M);
            let levels = select_levels(&view, &e, reach);
            let last = levels.last().expect("a level");
            assert!(last.outermost && last.half_side_m() >= reach - cell_m(last.level as usize));
            for pair in levels.windows(2) {
                let (fine, coarse) = (&pair[0], &pair[1]);
                assert_eq!(coarse.level, fine.level + 1);
                let [lo, hi] = fine.square();
                assert_eq!(
                    coarse.hole,
                    Some([[lo[0] / 2, lo[1] / 2], [hi[0] / 2, hi[1] / 2]])
                );
                let [clo, chi] = coarse.square();
                let [hlo, hhi] = coarse.hole.expect("a hole");
                assert!((0..2).all(|a| clo[a] + 2 <= hlo[a] && hhi[a] + 2 <= chi[a]));
            }
            // Cells of at most 5 m at the foot of a low camera.
            if eye_y <= 10.0 {
                assert!(cell_m(levels[0].level as usize) <= 5.0, "{:?}", levels[0]);
            }
        }
    }

    /// The levels join into a watertight surface: every edge of every triangle is met by
    /// the reverse edge of another (bit-identical end points), but for the outermost level's
    /// rim; and the triangles, all counter-clockwise seen from above, cover the outer square
    /// exactly once.
    #[test]
    fn levels_join_without_cracks_or_overlaps() {
        let g = ground();
        let e = errors(&g);
        for (eye, ppr) in [
            (DVec3::new(-7000.0, 800.0, 12_345.0), 40.0),
            (DVec3::new(123.0, 30.0, -77.0), 20.0),
            (DVec3::new(5_000.0, 9_000.0, 0.0), 60.0),
        ] {
            let view = LodView {
                eye,
                pixels_per_radian: ppr,
                focal_px: ppr / 1.5,
                tolerance_px: 1.0,
            };
            let levels = select_levels(&view, &e, 40_000.0);
            assert!(levels.len() >= 3, "{levels:?}");
            let key = |p: Vec3| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
            let mut edges: HashMap<([u32; 3], [u32; 3]), i32> = HashMap::new();
            let mut area = 0.0f64;
            for b in all_blocks(&levels) {
                let m = build_block(&g, &b);
                // An upright sliver comes in both windings: count one.
                let mut seen = std::collections::HashSet::new();
                for t in &m.indices {
                    let mut sorted = *t;
                    sorted.sort_unstable();
                    if !seen.insert(sorted) {
                        continue;
                    }
                    let [p, q, r] = t.map(|i| m.positions[i as usize]);
                    let up = (f64::from(q.x - p.x)) * f64::from(r.z - p.z)
                        - f64::from(q.z - p.z) * f64::from(r.x - p.x);
                    // Counter-clockwise seen from +Y: (q − p) × (r − p) points up (or
                    // sideways: the upright triangles at the corners of a level).
                    assert!(up <= 0.0, "{b:?}: {p} {q} {r}");
                    area += -0.5 * up;
                    for (a, c) in [(p, q), (q, r), (r, p)] {
                        *edges.entry((key(a), key(c))).or_default() += 1;
                    }
                }
            }
            let last = levels.last().expect("a level");
            let side = 2.0 * last.half_side_m();
            assert!(
                (area - side * side).abs() < 1e-6 * side * side,
                "{area} vs {}",
                side * side
            );
            let half = last.half_side_m() as f32;
            let s = cell_m(last.level as usize);
            let c = [last.centre[0] as f64 * s, last.centre[1] as f64 * s];
            let on_rim = |k: [u32; 3]| {
                let (x, z) = (f32::from_bits(k[0]), f32::from_bits(k[2]));
                (f64::from(x) - c[0]).abs() as f32 == half
                    || (f64::from(z) - c[1]).abs() as f32 == half
            };
            for ((a, b), n) in &edges {
                assert_eq!(*n, 1, "edge drawn twice");
                if !edges.contains_key(&(*b, *a)) {
                    assert!(on_rim(*a) && on_rim(*b), "open edge inside the terrain");
                }
            }
        }
    }

    /// The ≤ 1 px bound: points on the drawn triangles and the ground right above or below
    /// them project at most a pixel apart, from low, middle and high cameras.
    #[test]
    fn drawn_surface_is_within_a_pixel_of_the_ground() {
        let g = ground();
        let e = errors(&g);
        let cameras = [
            ([0.0, 400.0, 0.0], 3000.0, 30.0, 2.0),
            ([0.0, 800.0, 0.0], 16000.0, 30.0, 22.0),
            ([2000.0, 100.0, -3000.0], 200.0, 200.0, 10.0),
            ([0.0, 0.0, 0.0], 10_000.0, 100.0, 60.0),
        ];
        for (pivot, distance, yaw_deg, pitch_deg) in cameras {
            let cam = CameraSettings {
                pivot,
                distance,
                yaw_deg,
                pitch_deg,
                fov_y_deg: 50.0,
            };
            let view = View::new(&cam, 1056, 900);
            let lod_view = LodView::of(&view, 1.0);
            let reach = reach_m(lod_view.eye.y, e.max_y, g.planet_radius_m());
            let selection = select(&lod_view, &e, reach);
            assert!(selection.error_px <= 1.0, "{}", selection.error_px);
            let levels = selection.levels;
            let blocks = select_blocks(&levels, &g, &e, &view);
            let project = |p: Vec3| {
                let clip = view.clip_from_view(view.to_view(p));
                (clip.z > 1.0).then(|| view.screen_from_clip(clip))
            };
            let mut worst = 0.0f32;
            let mut sampled = 0;
            for (n, b) in blocks.iter().enumerate() {
                let m = build_block(&g, b);
                for (k, t) in m.indices.iter().enumerate().step_by(3) {
                    let [p, q, r] = t.map(|i| m.positions[i as usize]);
                    let (u, v) = (unit_hash(n, k, 0) as f32, unit_hash(n, k, 1) as f32);
                    let (u, v) = if u + v > 1.0 {
                        (1.0 - u, 1.0 - v)
                    } else {
                        (u, v)
                    };
                    let drawn = p + (q - p) * u + (r - p) * v;
                    let truth = Vec3::new(
                        drawn.x,
                        g.surface_y(f64::from(drawn.x), f64::from(drawn.z)) as f32,
                        drawn.z,
                    );
                    let (Some(a), Some(c)) = (project(drawn), project(truth)) else {
                        continue;
                    };
                    if !(0.0..1056.0).contains(&a.0) || !(0.0..900.0).contains(&a.1) {
                        continue;
                    }
                    sampled += 1;
                    worst = worst.max((a.0 - c.0).hypot(a.1 - c.1));
                }
            }
            assert!(sampled > 5_000, "{sampled}");
            eprintln!("camera {pivot:?} {distance} m: worst {worst:.3} px over {sampled} points");
            assert!(worst <= 1.0, "camera {pivot:?} {distance}: {worst} px");
            assert!(
                f64::from(worst) <= selection.error_px,
                "{worst} > {}",
                selection.error_px
            );
        }
    }
}
