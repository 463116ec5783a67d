//! Tileable 3D Worley (cellular) noise, baked once into periodic 3D textures and sampled with
//! trilinear filtering. The cloud density is never evaluated procedurally per sample.
//!
//! Worley noise: feature points, one per cell of a `cells³` lattice, hashed from the cell index
//! and the seed; the value is `1 − F1`, F1 the distance to the nearest feature point in cell
//! units (clamped to [0, 1]). Cells are indexed modulo `cells`, so the texture wraps seamlessly.
//! Several octaves (doubling cell counts, halving weights) are summed into one channel.
//!
//! Cost: baking is `n³ · octaves · 27` distance evaluations (≈ 0.2 s for 128³ on two cores),
//! done only when the cloud seed or shape changes; a sample is 8 texel reads.

use glam::{Vec3, Vec4};
use rayon::prelude::*;

use crate::math::hash_u32;

/// A cubic, periodic, single-channel 3D texture with texel centres at `(i + 0.5) / n`.
#[derive(Clone, Debug)]
pub struct Texture3 {
    /// Side in texels; a power of two.
    pub n: usize,
    /// `n³` texels, x fastest.
    pub data: Vec<f32>,
}

impl Texture3 {
    /// Texel value at integer coordinates (wrapped).
    #[inline]
    pub fn texel(&self, x: usize, y: usize, z: usize) -> f32 {
        let m = self.n - 1;
        self.data[((z & m) * self.n + (y & m)) * self.n + (x & m)]
    }

    /// The `n` texels of row `(y, z)` (`y, z < n`), x fastest.
    pub fn row(&self, y: usize, z: usize) -> &[f32] {
        &self.data[(z * self.n + y) * self.n..][..self.n]
    }

    /// Trilinear sample at `uvw` in texture periods (any real value: the texture repeats).
    /// Always inlined: the cloud march calls it for every sample, and as a call it is
    /// measurably slower.
    #[inline(always)]
    pub fn sample(&self, uvw: Vec3) -> f32 {
        let n = self.n as f32;
        let p = uvw * n - Vec3::splat(0.5);
        let f = p.floor();
        let t = p - f;
        let m = self.n as i64 - 1;
        // Wrap in integers (exact for any float position the caller passes).
        let x0 = (f.x as i64 & m) as usize;
        let y0 = (f.y as i64 & m) as usize;
        let z0 = (f.z as i64 & m) as usize;
        let mm = self.n - 1;
        let (x1, y1, z1) = ((x0 + 1) & mm, (y0 + 1) & mm, (z0 + 1) & mm);
        let n = self.n;
        let d = &self.data;
        let idx = |x: usize, y: usize, z: usize| (z * n + y) * n + x;
        let c000 = d[idx(x0, y0, z0)];
        let c100 = d[idx(x1, y0, z0)];
        let c010 = d[idx(x0, y1, z0)];
        let c110 = d[idx(x1, y1, z0)];
        let c001 = d[idx(x0, y0, z1)];
        let c101 = d[idx(x1, y0, z1)];
        let c011 = d[idx(x0, y1, z1)];
        let c111 = d[idx(x1, y1, z1)];
        let c00 = c000 + (c100 - c000) * t.x;
        let c10 = c010 + (c110 - c010) * t.x;
        let c01 = c001 + (c101 - c001) * t.x;
        let c11 = c011 + (c111 - c011) * t.x;
        let c0 = c00 + (c10 - c00) * t.y;
        let c1 = c01 + (c11 - c01) * t.y;
        c0 + (c1 - c0) * t.z
    }

    /// [`Self::sample`] at four points given as lanes of their coordinates (`x[k]`, `y[k]`,
    /// `z[k]`: point `k`), each lane by the same operations in the same order as `sample`, so
    /// bit-identical to four calls: the arithmetic in SIMD lanes, the texel reads one by one.
    #[inline(always)]
    pub fn sample4(&self, x: Vec4, y: Vec4, z: Vec4) -> Vec4 {
        let n = self.n as f32;
        let half = Vec4::splat(0.5);
        let (px, py, pz) = (x * n - half, y * n - half, z * n - half);
        // Floors lane by lane (one instruction each), the texel indices from them.
        let floor = |v: Vec4| Vec4::new(v.x.floor(), v.y.floor(), v.z.floor(), v.w.floor());
        let (fx, fy, fz) = (floor(px), floor(py), floor(pz));
        let (tx, ty, tz) = (px - fx, py - fy, pz - fz);
        let m = self.n as i64 - 1;
        let mm = self.n - 1;
        let n = self.n;
        let d = &self.data;
        let mut c = [[0.0f32; 4]; 8];
        for k in 0..4 {
            let x0 = (fx[k] as i64 & m) as usize;
            let y0 = (fy[k] as i64 & m) as usize;
            let z0 = (fz[k] as i64 & m) as usize;
            let (x1, y1, z1) = ((x0 + 1) & mm, (y0 + 1) & mm, (z0 + 1) & mm);
            let idx = |x: usize, y: usize, z: usize| (z * n + y) * n + x;
            c[0][k] = d[idx(x0, y0, z0)];
            c[1][k] = d[idx(x1, y0, z0)];
            c[2][k] = d[idx(x0, y1, z0)];
            c[3][k] = d[idx(x1, y1, z0)];
            c[4][k] = d[idx(x0, y0, z1)];
            c[5][k] = d[idx(x1, y0, z1)];
            c[6][k] = d[idx(x0, y1, z1)];
            c[7][k] = d[idx(x1, y1, z1)];
        }
        let lane = |i: usize| Vec4::from_array(c[i]);
        let (c000, c100, c010, c110) = (lane(0), lane(1), lane(2), lane(3));
        let (c001, c101, c011, c111) = (lane(4), lane(5), lane(6), lane(7));
        let c00 = c000 + (c100 - c000) * tx;
        let c10 = c010 + (c110 - c010) * tx;
        let c01 = c001 + (c101 - c001) * tx;
        let c11 = c011 + (c111 - c011) * tx;
        let c0 = c00 + (c10 - c00) * ty;
        let c1 = c01 + (c11 - c01) * ty;
        c0 + (c1 - c0) * tz
    }

    /// The texture of cell maxima of the trilinear lattice: texel `(i, j, k)` holds the
    /// largest of the eight texels `(i..=i+1, j..=j+1, k..=k+1)` (wrapped), which bounds
    /// [`Self::sample`] everywhere between those texel centres.
    pub fn cell_max(&self) -> Texture3 {
        let n = self.n;
        let m = n - 1;
        // Separable: the pairwise maximum along x, then y, then z (`d` the texel offset of the
        // next one along that axis, wrapped), a row of x at a time.
        let pass = |src: &[f32], axis: usize| -> Vec<f32> {
            let mut out = vec![0.0f32; src.len()];
            out.par_chunks_mut(n).enumerate().for_each(|(r, row)| {
                let (y, z) = (r % n, r / n);
                let next_row = match axis {
                    1 => (z * n + ((y + 1) & m)) * n,
                    2 => ((((z + 1) & m) * n) + y) * n,
                    _ => r * n,
                };
                let here = &src[r * n..][..n];
                let next = &src[next_row..][..n];
                for (x, v) in row.iter_mut().enumerate() {
                    let other = if axis == 0 {
                        here[(x + 1) & m]
                    } else {
                        next[x]
                    };
                    *v = here[x].max(other);
                }
            });
            out
        };
        let x = pass(&self.data, 0);
        let xy = pass(&x, 1);
        let xyz = pass(&xy, 2);
        Texture3 { n, data: xyz }
    }

    /// Maximum texel value.
    pub fn max_value(&self) -> f32 {
        self.data.iter().copied().fold(0.0, f32::max)
    }
}

/// One octave of the Worley fBm: `cells` feature cells per period, weighted by `weight`.
#[derive(Clone, Copy, Debug)]
pub struct WorleyOctave {
    /// Cells per texture period along each axis.
    pub cells: u32,
    /// Weight of this octave in the sum.
    pub weight: f32,
}

/// The feature point of a (wrapped) cell, in cell units within the cell: [0, 1)³.
#[inline]
fn feature_point(cx: u32, cy: u32, cz: u32, salt: u32) -> Vec3 {
    let h = hash_u32(cx ^ hash_u32(cy ^ hash_u32(cz ^ salt)));
    let a = hash_u32(h ^ 0x68e3_1da4);
    let b = hash_u32(a ^ 0xb529_7a4d);
    let to01 = |v: u32| (v >> 8) as f32 * (1.0 / 16_777_216.0);
    Vec3::new(to01(h), to01(a), to01(b))
}

/// `1 − F1` of periodic Worley noise with `cells` cells per period at `p` (in periods).
pub fn worley(p: Vec3, cells: u32, salt: u32) -> f32 {
    FeaturePoints::new(cells, salt).worley(p)
}

/// The feature points of every cell of one periodic Worley octave, computed once: the bake
/// evaluates 27 neighbours per texel, and a table lookup is much cheaper than the hash chain.
struct FeaturePoints {
    cells: u32,
    /// `feature_point(cx, cy, cz)` at `(cz · cells + cy) · cells + cx`.
    points: Vec<Vec3>,
}

impl FeaturePoints {
    fn new(cells: u32, salt: u32) -> Self {
        let c = cells as usize;
        let mut points = Vec::with_capacity(c * c * c);
        for cz in 0..cells {
            for cy in 0..cells {
                for cx in 0..cells {
                    points.push(feature_point(cx, cy, cz, salt));
                }
            }
        }
        FeaturePoints { cells, points }
    }

    /// `1 − F1` at `p` (in periods).
    #[inline]
    fn worley(&self, p: Vec3) -> f32 {
        let q = p * self.cells as f32;
        let base = q.floor();
        let local = q - base;
        let c = i64::from(self.cells);
        // The wrapped cell indices of the three neighbours along an axis, with one integer
        // division at most (none inside the period, where the bake samples): a division per
        // neighbour cost more than all the distances.
        let around = |b: f32| {
            let b = b as i64;
            let b = if (0..c).contains(&b) {
                b
            } else {
                b.rem_euclid(c)
            } as usize;
            let last = self.cells as usize - 1;
            [
                if b == 0 { last } else { b - 1 },
                b,
                if b == last { 0 } else { b + 1 },
            ]
        };
        let (xs, ys, zs) = (around(base.x), around(base.y), around(base.z));
        let n = self.cells as usize;
        let mut best = f32::MAX;
        for (dz, cz) in (-1i8..=1).zip(zs) {
            for (dy, cy) in (-1i8..=1).zip(ys) {
                let row = &self.points[(cz * n + cy) * n..][..n];
                for (dx, cx) in (-1i8..=1).zip(xs) {
                    let fp = Vec3::new(f32::from(dx), f32::from(dy), f32::from(dz)) + row[cx];
                    best = best.min((fp - local).length_squared());
                }
            }
        }
        1.0 - best.sqrt().min(1.0)
    }
}

/// The octaves of one fBm bake, each with its weight and table of feature points.
struct FbmTables {
    octaves: Vec<(f32, FeaturePoints)>,
    total: f32,
}

impl FbmTables {
    fn new(octaves: &[WorleyOctave], seed: u32) -> Self {
        let total: f32 = octaves
            .iter()
            .map(|o| o.weight)
            .sum::<f32>()
            .max(f32::MIN_POSITIVE);
        let octaves = octaves
            .iter()
            .enumerate()
            .map(|(k, o)| {
                let salt = hash_u32(seed ^ hash_u32(k as u32 + 0x1234_5678));
                (o.weight, FeaturePoints::new(o.cells, salt))
            })
            .collect();
        FbmTables { octaves, total }
    }

    /// The texel `(x, y, z)` of an `n³` bake.
    #[inline]
    fn texel(&self, n: usize, x: usize, y: usize, z: usize) -> f32 {
        let p = (Vec3::new(x as f32, y as f32, z as f32) + 0.5) / n as f32;
        let mut v = 0.0;
        for (weight, table) in &self.octaves {
            v += weight * table.worley(p);
        }
        v / self.total
    }
}

/// Bakes a periodic `n³` texture of Worley fBm. Deterministic for a seed, on any thread count.
pub fn bake_worley_fbm(n: usize, octaves: &[WorleyOctave], seed: u32) -> Texture3 {
    assert!(n.is_power_of_two(), "texture side must be a power of two");
    let tables = FbmTables::new(octaves, seed);
    let mut data = vec![0.0f32; n * n * n];
    data.par_chunks_mut(n * n)
        .enumerate()
        .for_each(|(z, slab)| {
            for y in 0..n {
                for x in 0..n {
                    slab[y * n + x] = tables.texel(n, x, y, z);
                }
            }
        });
    Texture3 { n, data }
}

/// One texel of [`bake_worley_fbm`]`(n, octaves, seed)`, bit-identical to the baked one: what
/// a texture read from a cache is checked against.
pub fn worley_fbm_texel(
    n: usize,
    octaves: &[WorleyOctave],
    seed: u32,
    [x, y, z]: [usize; 3],
) -> f32 {
    FbmTables::new(octaves, seed).texel(n, x, y, z)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_OCTAVES: [WorleyOctave; 2] = [
        WorleyOctave {
            cells: 2,
            weight: 0.7,
        },
        WorleyOctave {
            cells: 4,
            weight: 0.3,
        },
    ];

    #[test]
    fn worley_is_periodic() {
        for i in 0..50 {
            let p = Vec3::new(i as f32 * 0.137, i as f32 * 0.071 + 0.3, i as f32 * 0.0213);
            for shift in [Vec3::X, Vec3::Y, Vec3::Z, Vec3::ONE * 2.0] {
                let a = worley(p, 4, 9);
                let b = worley(p + shift, 4, 9);
                assert!((a - b).abs() < 1e-4, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn cell_maxima_are_the_corner_maxima_and_bound_every_sample() {
        let oct = [WorleyOctave {
            cells: 4,
            weight: 1.0,
        }];
        let t = bake_worley_fbm(16, &oct, 5);
        let m = t.cell_max();
        let n = t.n;
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let mut direct = f32::MIN;
                    for (dx, dy, dz) in (0..8).map(|c| (c & 1, (c >> 1) & 1, c >> 2)) {
                        direct = direct.max(t.texel(x + dx, y + dy, z + dz));
                    }
                    assert_eq!(m.texel(x, y, z), direct, "cell {x} {y} {z}");
                }
            }
        }
        // A sample between texel centres i and i + 1 (per axis) is bounded by cell i,
        // including cells that wrap around the period and points far outside [0, 1), and the
        // bound is attained at one of the cell's corners (it is the least such bound).
        for k in 0..20_000u32 {
            let f = |s: u32| crate::math::pixel_jitter(k, s, 3) * 5.0 - 2.0;
            let uvw = Vec3::new(f(1), f(2), f(3));
            let q = uvw * n as f32 - Vec3::splat(0.5);
            let c = q.floor();
            let cell = |v: f32| (v as i64).rem_euclid(n as i64) as usize;
            let bound = m.texel(cell(c.x), cell(c.y), cell(c.z));
            let v = t.sample(uvw);
            assert!(v <= bound + 1e-6, "{v} > {bound} at {uvw}");
            let corners = (0..8).map(|corner: u32| {
                let d = Vec3::new(
                    (corner & 1) as f32,
                    ((corner >> 1) & 1) as f32,
                    (corner >> 2) as f32,
                );
                t.sample((c + d + Vec3::splat(0.5)) / n as f32)
            });
            let attained = corners.fold(f32::MIN, f32::max);
            assert!((attained - bound).abs() < 1e-6, "{attained} vs {bound}");
        }
    }

    #[test]
    fn texture_wraps_seamlessly() {
        let t = bake_worley_fbm(16, &TWO_OCTAVES, 3);
        // Across the seam the texture is as continuous as inside it: compare the jump between
        // the last and first texel with the largest jump between neighbours inside.
        let n = t.n;
        let mut inner = 0.0f32;
        let mut seam = 0.0f32;
        for z in 0..n {
            for y in 0..n {
                for x in 0..n - 1 {
                    inner = inner.max((t.texel(x + 1, y, z) - t.texel(x, y, z)).abs());
                }
                seam = seam.max((t.texel(0, y, z) - t.texel(n - 1, y, z)).abs());
            }
        }
        assert!(seam <= inner * 1.0001, "seam {seam} inner {inner}");
        // Sampling one period apart gives the same value.
        for i in 0..100 {
            let p = Vec3::new(i as f32 * 0.0131, 0.77 - i as f32 * 0.007, i as f32 * 0.031);
            assert!((t.sample(p) - t.sample(p + Vec3::new(1.0, -2.0, 3.0))).abs() < 1e-4);
        }
    }

    #[test]
    fn trilinear_reproduces_texels_at_centres_and_interpolates() {
        let t = bake_worley_fbm(
            8,
            &[WorleyOctave {
                cells: 2,
                weight: 1.0,
            }],
            1,
        );
        let c = |x: usize| (x as f32 + 0.5) / 8.0;
        assert!((t.sample(Vec3::new(c(3), c(4), c(5))) - t.texel(3, 4, 5)).abs() < 1e-6);
        let mid = t.sample(Vec3::new(c(3) + 0.5 / 8.0, c(4), c(5)));
        let expect = 0.5 * (t.texel(3, 4, 5) + t.texel(4, 4, 5));
        assert!((mid - expect).abs() < 1e-5);
        assert!(t.data.iter().all(|v| (0.0..=1.0).contains(v)));
    }

    /// The table of feature points gives exactly the noise of hashing each cell.
    #[test]
    fn feature_point_table_matches_the_hash() {
        let (cells, salt) = (4u32, 77u32);
        let table = FeaturePoints::new(cells, salt);
        for k in 0..500 {
            let t = k as f32 * 0.618_034;
            let p = Vec3::new(t.fract(), (t * 1.7).fract(), (t * 2.3).fract()) * 2.0 - 0.5;
            let q = p * cells as f32;
            let (base, local) = (q.floor(), q - q.floor());
            let mut best = f32::MAX;
            for dz in -1i64..=1 {
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let w = |b: f32, d: i64| (b as i64 + d).rem_euclid(cells as i64) as u32;
                        let fp = Vec3::new(dx as f32, dy as f32, dz as f32)
                            + feature_point(w(base.x, dx), w(base.y, dy), w(base.z, dz), salt);
                        best = best.min((fp - local).length_squared());
                    }
                }
            }
            assert_eq!(table.worley(p), 1.0 - best.sqrt().min(1.0));
        }
    }

    #[test]
    fn a_single_texel_is_the_baked_one() {
        let t = bake_worley_fbm(16, &TWO_OCTAVES, 9);
        for p in [[0, 0, 0], [15, 3, 7], [8, 15, 1]] {
            assert_eq!(
                worley_fbm_texel(16, &TWO_OCTAVES, 9, p),
                t.texel(p[0], p[1], p[2])
            );
        }
    }

    #[test]
    fn bake_is_deterministic_and_seeded() {
        let o = [WorleyOctave {
            cells: 2,
            weight: 1.0,
        }];
        assert_eq!(
            bake_worley_fbm(8, &o, 5).data,
            bake_worley_fbm(8, &o, 5).data
        );
        assert_ne!(
            bake_worley_fbm(8, &o, 5).data,
            bake_worley_fbm(8, &o, 6).data
        );
    }
}
