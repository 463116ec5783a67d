//! The majorant grid: per-cell upper bounds of σt over the cloud box, and one occupancy bit
//! per cell, which let every integrator skip empty space exactly. For the procedural field the
//! grid is the base texture's own trilinear lattice where the wind has carried it this frame
//! (cells one texel wide), so a cell's bound is the largest of its eight corner texels, with no
//! margin for supports that straddle cells.

use std::sync::{Arc, OnceLock};

use glam::{Vec3, Vec3A};
use rayon::prelude::*;

use crate::math::{Aabb, Ray};
use crate::noise3d::Texture3;
use crate::volume::density::CloudTextures;
use crate::volume::vol_file::VolGrid;

/// A ray's passage through one majorant cell: the cell's bound and where the ray leaves it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellCrossing {
    /// The cell's majorant σ_maj (1/m).
    pub sigma_maj: f32,
    /// The ray parameter where the ray leaves the cell.
    pub t_exit: f32,
}

/// Per-cell upper bounds of σt on a regular grid over the box.
#[derive(Clone, Debug)]
pub struct MajorantGrid {
    /// Cells per axis.
    pub dims: [usize; 3],
    /// Cell size (m).
    pub cell: Vec3,
    /// `1 / cell`, per axis (lookups multiply instead of dividing).
    pub inv_cell: Vec3,
    /// Lower corner of cell (0, 0, 0).
    pub origin: Vec3,
    values: MajorantValues,
    /// One bit per cell, set where the majorant is above zero: the view and column marches
    /// only ask whether a cell is empty, and 400 k cells fit in 50 KiB of cache this way. Each
    /// row of cells (along x) starts a new word, so rows are built in parallel.
    occupied: Vec<u64>,
    /// Words of `occupied` per row of cells.
    words_per_row: usize,
    /// `dims − 1` per axis, as floats (the clamp of [`Self::occupied_in_cells`]).
    last_cell: Vec3A,
    /// Where cells may be occupied, see [`Self::occupied_bounds`].
    occupied_bounds: Option<Aabb>,
}

/// The majorant values of a grid, x fastest: the `fast` marches only read the occupancy bits,
/// so the procedural field's values are computed (row by row, as for the bits) only when the
/// `reference` integrator or a light march first asks for them.
#[derive(Clone, Debug)]
enum MajorantValues {
    Stored(Vec<f32>),
    Lattice {
        rows: Arc<LatticeRows>,
        values: Arc<OnceLock<Vec<f32>>>,
    },
}

impl MajorantGrid {
    /// A grid of `dims` cells of size `cell` from `origin`, values in x-fastest order.
    pub fn new(dims: [usize; 3], cell: Vec3, origin: Vec3, values: Vec<f32>) -> MajorantGrid {
        let fill = |j: usize, k: usize, row: &mut [f32]| {
            let at = (k * dims[1] + j) * dims[0];
            row.copy_from_slice(&values[at..at + dims[0]]);
        };
        let (occupied, words_per_row, occupied_bounds) = occupancy(dims, cell, origin, fill);
        MajorantGrid {
            dims,
            cell,
            inv_cell: cell.recip(),
            origin,
            values: MajorantValues::Stored(values),
            occupied,
            words_per_row,
            last_cell: last_cell(dims),
            occupied_bounds,
        }
    }

    /// A grid whose rows of values `rows` computes: the occupancy bits and bounds now, the
    /// values on first use.
    pub(crate) fn from_rows(
        dims: [usize; 3],
        cell: Vec3,
        origin: Vec3,
        rows: LatticeRows,
    ) -> MajorantGrid {
        let (occupied, words_per_row, occupied_bounds) =
            occupancy(dims, cell, origin, |j, k, row| rows.fill_row(j, k, row));
        MajorantGrid {
            dims,
            cell,
            inv_cell: cell.recip(),
            origin,
            values: MajorantValues::Lattice {
                rows: Arc::new(rows),
                values: Arc::new(OnceLock::new()),
            },
            occupied,
            words_per_row,
            last_cell: last_cell(dims),
            occupied_bounds,
        }
    }

    /// All majorants, x fastest (computed on the first call for the procedural field).
    pub fn values(&self) -> &[f32] {
        match &self.values {
            MajorantValues::Stored(v) => v,
            MajorantValues::Lattice { rows, values } => values.get_or_init(|| {
                let [nx, ny, nz] = self.dims;
                let mut v = vec![0.0f32; nx * ny * nz];
                v.par_chunks_mut(nx * ny)
                    .enumerate()
                    .for_each(|(k, plane)| {
                        for (j, row) in plane.chunks_exact_mut(nx).enumerate() {
                            rows.fill_row(j, k, row);
                        }
                    });
                v
            }),
        }
    }

    /// The box (world space) outside which every cell is empty, or `None` if all cells are:
    /// the bounds of the occupied cells. Fair-weather cumulus fill only the lower two thirds
    /// of the layer and fade out near its walls, so the marches skip the steps outside it
    /// without a lookup (and with the same result). It is widened by a hundredth of a cell: a
    /// point outside it is in an empty cell even after the rounding of its cell coordinates.
    pub fn occupied_bounds(&self) -> Option<Aabb> {
        self.occupied_bounds
    }

    /// The majorant of the cell the ray is in just after parameter `t`, and the parameter
    /// where the ray leaves that cell (always > t).
    ///
    /// A point within `FACE_EPS` cell widths of a face is assigned to the cell on the side the
    /// ray is moving to (a tie-break in cell units, so it works at any distance from the
    /// origin, where a nudge in metres would be lost to float rounding).
    #[inline]
    pub fn cell_at(&self, ray: &Ray, t: f32) -> CellCrossing {
        const FACE_EPS: f32 = 1e-4;
        let p = ray.at(t);
        let q = (p - self.origin) * self.inv_cell;
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let f = q[a].floor();
            let mut i = f;
            let d = ray.dir[a];
            if d > 0.0 && f + 1.0 - q[a] < FACE_EPS {
                i += 1.0;
            } else if d < 0.0 && q[a] - f < FACE_EPS {
                i -= 1.0;
            }
            idx[a] = (i.max(0.0) as usize).min(self.dims[a] - 1);
        }
        let [i, j, k] = idx;
        let v = self.values()[(k * self.dims[1] + j) * self.dims[0] + i];
        let lo = self.origin + self.cell * Vec3::new(i as f32, j as f32, k as f32);
        let hi = lo + self.cell;
        let mut t_exit = f32::INFINITY;
        for a in 0..3 {
            let d = ray.dir[a];
            if d > 0.0 {
                t_exit = t_exit.min((hi[a] - ray.origin[a]) / d);
            } else if d < 0.0 {
                t_exit = t_exit.min((lo[a] - ray.origin[a]) / d);
            }
        }
        // Progress of at least a sliver of a cell, whatever the rounding.
        let min_advance = FACE_EPS * self.cell.min_element();
        CellCrossing {
            sigma_maj: v,
            t_exit: t_exit.max(t + min_advance),
        }
    }

    /// The largest majorant.
    pub fn max(&self) -> f32 {
        self.values().iter().copied().fold(0.0, f32::max)
    }

    /// The majorant of the cell that contains `p` (clamped to the grid): a cheaper lookup
    /// than [`Self::cell_at`] when the exit distance is not needed.
    #[inline]
    pub fn value_at(&self, p: Vec3) -> f32 {
        self.values()[self.index_of(p)]
    }

    /// Whether the cell that contains `p` (clamped to the grid) has a majorant above zero —
    /// `value_at(p) > 0`, from the bit set.
    #[inline]
    pub fn occupied_at(&self, p: Vec3) -> bool {
        self.occupied_in_cells(self.to_cells(p))
    }

    /// `p` in cell units from the grid's origin (the argument of [`Self::occupied_in_cells`]):
    /// along a ray it is linear in the ray parameter, so a march steps it by one addition.
    #[inline]
    pub fn to_cells(&self, p: Vec3) -> Vec3A {
        Vec3A::from((p - self.origin) * self.inv_cell)
    }

    /// [`Self::occupied_at`] for a point given in cell units ([`Self::to_cells`]), clamped to
    /// the grid.
    #[inline]
    pub fn occupied_in_cells(&self, q: Vec3A) -> bool {
        let [x, y, z] = crate::math::trunc_lanes(q.clamp(Vec3A::ZERO, self.last_cell));
        let (x, row) = (x as usize, z as usize * self.dims[1] + y as usize);
        self.occupied[row * self.words_per_row + x / 64] & (1 << (x % 64)) != 0
    }

    #[inline]
    fn index_of(&self, p: Vec3) -> usize {
        let q = ((p - self.origin) * self.inv_cell).max(Vec3::ZERO);
        let i = (q.x as usize).min(self.dims[0] - 1);
        let j = (q.y as usize).min(self.dims[1] - 1);
        let k = (q.z as usize).min(self.dims[2] - 1);
        (k * self.dims[1] + j) * self.dims[0] + i
    }
}

/// `dims − 1` per axis, as floats.
fn last_cell(dims: [usize; 3]) -> Vec3A {
    Vec3A::new(
        (dims[0] - 1) as f32,
        (dims[1] - 1) as f32,
        (dims[2] - 1) as f32,
    )
}

/// The occupancy bits (one row of cells per `words` words) and the bounds of the occupied
/// cells of a grid whose row `(j, k)` of values `fill` writes: one pass, rows in parallel,
/// no array of values kept.
fn occupancy(
    dims: [usize; 3],
    cell: Vec3,
    origin: Vec3,
    fill: impl Fn(usize, usize, &mut [f32]) + Sync,
) -> (Vec<u64>, usize, Option<Aabb>) {
    let words = dims[0].div_ceil(64);
    let mut occupied = vec![0u64; words * dims[1] * dims[2]];
    // Per row: the (inclusive) cell ranges holding its occupied cells, if any.
    let ranges = occupied
        .par_chunks_mut(words * dims[1])
        .enumerate()
        .map_init(
            || vec![0.0f32; dims[0]],
            |row, (k, plane_bits)| {
                let mut r: Option<[(usize, usize); 3]> = None;
                for (j, bits) in plane_bits.chunks_exact_mut(words).enumerate() {
                    fill(j, k, row);
                    // The bits, and the first and last occupied cell of the row, in one pass.
                    let mut occupied_cells: Option<(usize, usize)> = None;
                    for (i, v) in row.iter().enumerate() {
                        if *v > 0.0 {
                            bits[i / 64] |= 1 << (i % 64);
                            occupied_cells = Some((occupied_cells.map_or(i, |c| c.0), i));
                        }
                    }
                    let Some((i0, i1)) = occupied_cells else {
                        continue;
                    };
                    let here = [(i0, i1), (j, j), (k, k)];
                    r = Some(match r {
                        None => here,
                        Some(r) => {
                            std::array::from_fn(|a| (r[a].0.min(here[a].0), r[a].1.max(here[a].1)))
                        }
                    });
                }
                r
            },
        )
        .flatten()
        .reduce_with(|a, b| std::array::from_fn(|x| (a[x].0.min(b[x].0), a[x].1.max(b[x].1))));
    // Widened by a hundredth of a cell, far more than any rounding of a sample's cell
    // coordinates: a point outside is in an empty cell for certain.
    let margin = Vec3::splat(0.01) * cell;
    let bounds = ranges.map(|r| {
        let lo = Vec3::new(r[0].0 as f32, r[1].0 as f32, r[2].0 as f32);
        let hi = Vec3::new(r[0].1 as f32, r[1].1 as f32, r[2].1 as f32) + 1.0;
        Aabb::new(origin + cell * lo - margin, origin + cell * hi + margin)
    });
    (occupied, words, bounds)
}

/// The procedural field's majorants on the base texture's lattice, a row of cells at a time
/// (see [`CloudMedium::texel_lattice_majorants`]).
#[derive(Debug)]
pub(crate) struct LatticeRows {
    pub(crate) dims: [usize; 3],
    pub(crate) tex: Arc<CloudTextures>,
    /// Per cell, the largest base texel over its texel box when cells span several texels
    /// (x fastest); `None` when they are one texel wide (then `base_cell_max` has it).
    pub(crate) b_max: Option<Vec<f32>>,
    /// Per axis and cell, the wrapped texel index of the cell's first corner.
    pub(crate) wrapped: [Vec<usize>; 3],
    /// Largest height profile per layer, largest wall fade per column (x) and row (z).
    pub(crate) shape_y: Vec<f32>,
    pub(crate) fade_x: Vec<f32>,
    pub(crate) fade_z: Vec<f32>,
    /// Per column of cells (x fastest, then z), the weather map's largest value there.
    pub(crate) weather_xz: Option<Vec<f32>>,
    pub(crate) density: f32,
    pub(crate) coverage: f32,
    pub(crate) inv_coverage: f32,
}

impl LatticeRows {
    /// The bound of σt in a cell whose base texels reach `b` and whose height profile × wall
    /// fade reach `shape_max`.
    #[inline]
    fn bound(&self, b: f32, shape_max: f32) -> f32 {
        // (The factor 1 + 1e-5 covers the samples' own rounding of the height and edge
        // terms.)
        let m = ((b * shape_max * (1.0 + 1e-5) - (1.0 - self.coverage)) * self.inv_coverage)
            .clamp(0.0, 1.0);
        // A small relative margin keeps the bound safe against f32 rounding (a sample near a
        // face may round into the neighbouring cell, where the trilinear value differs from
        // the bound by as little).
        if m > 0.0 {
            self.density * (m * 1.0001 + 1e-6).min(1.0)
        } else {
            0.0
        }
    }

    /// The majorants of the cells `(·, j, k)`.
    fn fill_row(&self, j: usize, k: usize, row: &mut [f32]) {
        let (dims, n) = (self.dims, self.tex.base.n);
        let shape_j = self.shape_y[j];
        if shape_j <= 0.0 {
            row.fill(0.0);
            return;
        }
        let fade_k = self.fade_z[k];
        let bound = |v: &mut f32, b: f32, fade_i: f32| {
            *v = self.bound(b, shape_j * fade_i.min(fade_k));
        };
        if let Some(w) = &self.weather_xz {
            // The layer to the horizon: no walls, a weather factor per column.
            let w = &w[k * dims[0]..][..dims[0]];
            for (i, (v, &w)) in row.iter_mut().zip(w).enumerate() {
                let b = match &self.b_max {
                    Some(b) => b[(k * dims[1] + j) * dims[0] + i],
                    None => self.tex.base_cell_max.texel(
                        self.wrapped[0][i],
                        self.wrapped[1][j],
                        self.wrapped[2][k],
                    ),
                };
                *v = self.bound(b, shape_j * self.fade_x[i].min(fade_k) * w);
            }
            return;
        }
        match &self.b_max {
            Some(b) => {
                let b = &b[(k * dims[1] + j) * dims[0]..][..dims[0]];
                for ((v, &b), &f) in row.iter_mut().zip(b).zip(&self.fade_x) {
                    bound(v, b, f);
                }
            }
            None => {
                // The row's texels of `base_cell_max`, in runs that do not wrap (contiguous
                // slices: no index per cell).
                let texels = self
                    .tex
                    .base_cell_max
                    .row(self.wrapped[1][j], self.wrapped[2][k]);
                let mut i = 0;
                while i < dims[0] {
                    let x = self.wrapped[0][i];
                    let run = (n - x).min(dims[0] - i);
                    let cells = row[i..i + run].iter_mut();
                    for ((v, &b), &f) in
                        cells.zip(&texels[x..x + run]).zip(&self.fade_x[i..i + run])
                    {
                        bound(v, b, f);
                    }
                    i += run;
                }
            }
        }
    }
}

/// Per cell of a `dims` grid, the largest texel of the periodic texture `tex` in the texel
/// box `range(0, i) × range(1, j) × range(2, k)` (inclusive integer bounds, any integers: the
/// texture wraps; a range of a full period or more covers the whole axis).
///
/// The box is a product of per-axis ranges, so the maximum is separable: first along x for
/// every texel row `(y, z)` that some cell needs, then along y, then along z. That reads each
/// texel a few times instead of once per overlapping cell, and gives exactly the same values
/// as the direct maximum (checked in a test).
pub(crate) fn texel_box_max(
    tex: &Texture3,
    dims: [usize; 3],
    range: impl Fn(usize, usize) -> (i64, i64),
) -> Vec<f32> {
    let n = tex.n as i64;
    let nu = tex.n;
    // Per axis: the distinct ranges (wrapped texel indices; the texture repeats, so cells a
    // period apart share one, and a range of a period or more is the whole axis) and, per
    // cell, which of them it has. The stages below work on the distinct ranges only.
    let mut cell_range: [Vec<usize>; 3] = Default::default();
    let ranges: Vec<Vec<Vec<usize>>> = (0..3)
        .map(|a| {
            let mut keys: Vec<(i64, i64)> = Vec::new();
            cell_range[a] = (0..dims[a])
                .map(|c| {
                    let (lo, hi) = range(a, c);
                    let key = if hi - lo >= n {
                        (0, n - 1)
                    } else {
                        (lo.rem_euclid(n), hi - lo)
                    };
                    match keys.iter().position(|k| *k == key) {
                        Some(u) => u,
                        None => {
                            keys.push(key);
                            keys.len() - 1
                        }
                    }
                })
                .collect();
            keys.iter()
                .map(|&(lo, len)| (lo..=lo + len).map(|t| t.rem_euclid(n) as usize).collect())
                .collect()
        })
        .collect();
    let needed = |a: usize| {
        let mut m = vec![false; nu];
        for r in &ranges[a] {
            for &t in r {
                m[t] = true;
            }
        }
        m
    };
    let (need_y, need_z) = (needed(1), needed(2));
    let [ux, uy, uz] = [ranges[0].len(), ranges[1].len(), ranges[2].len()];
    // Stage 1, along x: `along_x[(z·n + y)·ux + u]` for the needed texel rows.
    let mut along_x = vec![0.0f32; nu * nu * ux];
    along_x
        .par_chunks_mut(nu * ux)
        .enumerate()
        .filter(|(z, _)| need_z[*z])
        .for_each(|(z, plane)| {
            for y in (0..nu).filter(|y| need_y[*y]) {
                let row = tex.row(y, z);
                for (u, r) in ranges[0].iter().enumerate() {
                    plane[y * ux + u] = r.iter().fold(0.0f32, |m, &x| m.max(row[x]));
                }
            }
        });
    // Stage 2, along y: `along_y[(z·uy + v)·ux + u]`.
    let mut along_y = vec![0.0f32; nu * uy * ux];
    along_y
        .par_chunks_mut(uy * ux)
        .enumerate()
        .filter(|(z, _)| need_z[*z])
        .for_each(|(z, plane)| {
            for (v, r) in ranges[1].iter().enumerate() {
                for u in 0..ux {
                    plane[v * ux + u] = r
                        .iter()
                        .fold(0.0f32, |m, &y| m.max(along_x[(z * nu + y) * ux + u]));
                }
            }
        });
    // Stage 3, along z: the distinct boxes, `(w·uy + v)·ux + u`.
    let mut boxes = vec![0.0f32; uz * uy * ux];
    boxes
        .par_chunks_mut(uy * ux)
        .enumerate()
        .for_each(|(w, plane)| {
            for (vu, m) in plane.iter_mut().enumerate() {
                *m = ranges[2][w]
                    .iter()
                    .fold(0.0f32, |m, &z| m.max(along_y[z * uy * ux + vu]));
            }
        });
    // The cells, `(k·dy + j)·dx + i`.
    let [dx, dy, dz] = dims;
    let mut out = vec![0.0f32; dz * dy * dx];
    out.par_chunks_mut(dy * dx)
        .enumerate()
        .for_each(|(k, plane)| {
            let w = cell_range[2][k];
            for (ji, v) in plane.iter_mut().enumerate() {
                let (j, i) = (ji / dx, ji % dx);
                *v = boxes[(w * uy + cell_range[1][j]) * ux + cell_range[0][i]];
            }
        });
    out
}

/// Majorants of a σt grid: per majorant cell, the largest value whose trilinear support (one
/// grid cell around its centre) touches the cell. At most 64 cells per axis.
pub(crate) fn grid_majorants(g: &VolGrid) -> ([usize; 3], Vec<f32>) {
    let dims = g.res.map(|r| r.clamp(1, 64));
    let size = g.bounds.size();
    let cell = size / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32);
    let gcell = g.cell();
    let values = (0..dims[0] * dims[1] * dims[2])
        .into_par_iter()
        .map(|idx| {
            let m = [
                idx % dims[0],
                (idx / dims[0]) % dims[1],
                idx / (dims[0] * dims[1]),
            ];
            let mut range = [(0usize, 0usize); 3];
            for a in 0..3 {
                let lo = m[a] as f32 * cell[a] / gcell[a] - 0.5;
                let hi = (m[a] + 1) as f32 * cell[a] / gcell[a] - 0.5;
                let n = g.res[a] as i64;
                let a0 = (lo.floor() as i64 - 1).clamp(0, n - 1) as usize;
                let a1 = (hi.ceil() as i64 + 1).clamp(0, n - 1) as usize;
                range[a] = (a0, a1);
            }
            let mut v = 0.0f32;
            for k in range[2].0..=range[2].1 {
                for j in range[1].0..=range[1].1 {
                    for i in range[0].0..=range[0].1 {
                        v = v.max(g.at(i, j, k));
                    }
                }
            }
            v
        })
        .collect();
    (dims, values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separable_box_max_equals_the_direct_maximum() {
        let tex = CloudTextures::bake(11);
        let t = &tex.base;
        let n = t.n as i64;
        // Ranges that wrap, overlap, exceed a period, and start at negative texels.
        let dims = [7, 3, 5];
        let range = |a: usize, c: usize| -> (i64, i64) {
            let c = c as i64;
            match a {
                0 => (c * 19 - 40, c * 19 - 33),
                1 => (c * 3 + 120, c * 3 + 126),
                _ if c == 2 => (5, 5 + n + 3),
                _ => (c * 31 - 7, c * 31 + 2),
            }
        };
        let fast = texel_box_max(t, dims, range);
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let r = |a: usize, c: usize| {
                        let (lo, hi) = range(a, c);
                        if hi - lo >= n { (0, n - 1) } else { (lo, hi) }
                    };
                    let ((xa, xb), (ya, yb), (za, zb)) = (r(0, i), r(1, j), r(2, k));
                    let mut m = 0.0f32;
                    for z in za..=zb {
                        for y in ya..=yb {
                            for x in xa..=xb {
                                m = m.max(t.texel(
                                    x.rem_euclid(n) as usize,
                                    y.rem_euclid(n) as usize,
                                    z.rem_euclid(n) as usize,
                                ));
                            }
                        }
                    }
                    assert_eq!(fast[(k * dims[1] + j) * dims[0] + i], m, "cell {i} {j} {k}");
                }
            }
        }
    }
}
