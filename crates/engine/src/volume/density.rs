//! The cloud medium: extinction σt (1/m) at any point of the layer box, from the baked noise
//! textures, a uniform box or a density grid, with its [`MajorantGrid`](crate::volume::majorant::MajorantGrid) for empty-space
//! skipping.
//!
//! Procedural (`worley`) density, from two baked periodic textures (base shape, detail):
//!
//! `σt = density · erode(coverage_remap(B(p) · profile(h) · edge(x, z)), D(p))`
//!
//! - `B`: 3-octave Worley fBm, 128³, world period `noise_scale`; `D`: the same at 32³ with a
//!   period `noise_scale / DETAIL_PERIOD_RATIO`.
//! - `profile(h)` (h = height fraction in the layer): a flat-ish base and rounded tops.
//! - `edge`: fades the density to zero near the box's side walls (no cut walls).
//! - `coverage_remap(v) = clamp((v − (1 − c)) / c, 0, 1)`; `erode(v, d) = clamp((v − e)/(1 − e))`
//!   with `e = detail · (1 − d)`. Both only ever lower the value, so majorants of `B` bound σt.
//! - Wind scrolls the textures: the offset `wind · time` is reduced modulo each texture's
//!   period in f64, so drift stays smooth and precise at any time.

use std::sync::Arc;

use glam::{DVec3, Vec3, Vec4};
use rayon::prelude::*;

use crate::math::{Aabb, smoothstep};
use crate::noise3d::{Texture3, WorleyOctave, bake_worley_fbm};
use crate::scene::{CloudShape, Clouds};
use crate::volume::majorant::{LatticeRows, MajorantGrid, grid_majorants, texel_box_max};
use crate::volume::vol_file::VolGrid;

/// The base texture tiles this many times slower than the detail texture.
pub const DETAIL_PERIOD_RATIO: f64 = 5.3;
const BASE_SIZE: usize = 128;
const DETAIL_SIZE: usize = 32;
/// Most cells of the procedural field's majorant grid (4 MiB of f32); a finer lattice is
/// coarsened by powers of two.
pub const MAJORANT_MAX_CELLS: usize = 1 << 20;
/// Most cells of a layer's column majorants ([`CloudMedium::layer_to_horizon_columns`]; 32 MiB
/// of f32): columns four texels (312 m at the default `noise_scale`) wide over the default
/// layer's reach.
pub const COLUMN_MAJORANT_MAX_CELLS: usize = 1 << 23;

/// Which majorant grid a procedural medium gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Majorants {
    /// One cell of the density over the whole box.
    One,
    /// The texel lattice's cells ([`MAJORANT_MAX_CELLS`]).
    Fine,
    /// Columns over the whole height ([`COLUMN_MAJORANT_MAX_CELLS`]).
    Columns,
}

/// The shape of the majorant grid's cells on the texel lattice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LatticeCells {
    /// The same number of texels along every axis.
    Cubes,
    /// One cell over the whole height.
    Columns,
}

/// Fraction of the box width over which density fades out toward the side walls.
const EDGE_FADE: f32 = 0.08;

/// The baked noise textures of one cloud seed (a cache that outlives frames).
#[derive(Debug)]
pub struct CloudTextures {
    /// The seed they were baked from.
    pub seed: u32,
    /// Base shape: 128³ Worley fBm.
    pub base: Texture3,
    /// Detail: 32³ Worley fBm.
    pub detail: Texture3,
    /// Per cell of the base texture's trilinear lattice (texel centres `(i, j, k)` to
    /// `(i + 1, j + 1, k + 1)`, wrapped), the largest of its eight corner texels: an exact
    /// upper bound of the trilinear sample anywhere in that cell. Stored at texel `(i, j, k)`.
    pub base_cell_max: Texture3,
}

/// Bumped whenever the baked textures change (octaves, sizes, hashing), so textures cached on
/// disk by another version are baked again rather than read.
pub const BAKE_VERSION: u32 = 1;

/// The octaves of both textures.
const OCTAVES: [WorleyOctave; 3] = [
    WorleyOctave {
        cells: 4,
        weight: 0.625,
    },
    WorleyOctave {
        cells: 8,
        weight: 0.25,
    },
    WorleyOctave {
        cells: 16,
        weight: 0.125,
    },
];

/// The detail texture's seed for a cloud seed.
fn detail_seed(seed: u32) -> u32 {
    seed.wrapping_add(0x9e37_79b9)
}

impl CloudTextures {
    /// Sides of the base and detail textures (texels).
    pub const SIZES: [usize; 2] = [BASE_SIZE, DETAIL_SIZE];

    /// Bakes both textures for `seed` (once per seed; the render manager caches them).
    pub fn bake(seed: u32) -> CloudTextures {
        let base = bake_worley_fbm(BASE_SIZE, &OCTAVES, seed);
        let detail = bake_worley_fbm(DETAIL_SIZE, &OCTAVES, detail_seed(seed));
        Self::from_textures(seed, base, detail)
    }

    /// The textures of `seed` from their texels (read from a cache), with the cell maxima.
    pub fn from_textures(seed: u32, base: Texture3, detail: Texture3) -> CloudTextures {
        let base_cell_max = base.cell_max();
        CloudTextures {
            seed,
            base,
            detail,
            base_cell_max,
        }
    }

    /// Whether `base` and `detail` hold what [`Self::bake`] gives for `seed` at a spread of
    /// probe texels (each recomputed exactly): a cached copy from other code is caught.
    pub fn probes_match(seed: u32, base: &Texture3, detail: &Texture3) -> bool {
        let probe = |t: &Texture3, n: usize, seed: u32| {
            (0..8usize).all(|k| {
                let p = [(k * 37 + 5) % n, (k * 71 + 11) % n, (k * 113 + 3) % n];
                t.n == n
                    && t.texel(p[0], p[1], p[2])
                        == crate::noise3d::worley_fbm_texel(n, &OCTAVES, seed, p)
            })
        };
        probe(base, BASE_SIZE, seed) && probe(detail, DETAIL_SIZE, detail_seed(seed))
    }
}

/// The weather map repeats this many times slower than the base texture: features of tens of
/// kilometres, at a ratio that is not a small fraction, so the field does not repeat across
/// the layer.
pub const WEATHER_PERIOD_RATIO: f64 = 13.7;
/// The slice of the base texture the weather map is read from (texel row along y).
const WEATHER_SLICE: usize = 37;

/// The low-frequency coverage ("weather") map of `clouds.horizon`: a factor `W(x, z)` on the
/// cloud shape, from a horizontal slice of the base texture at [`WEATHER_PERIOD_RATIO`] times
/// its period, drifting with the wind. `W = 1 + weather · (1.6 · smoothstep(s) − 1)` for the
/// slice value `s` normalised to [0, 1]: clear regions (`W = 1 − weather`) beside denser ones
/// (`W = 1 + 0.6 · weather`). Bilinear over mapped texels, so the largest of a cell's four
/// corner values bounds it there exactly (the majorants use that).
#[derive(Clone, Debug)]
pub struct WeatherMap {
    n: usize,
    /// `n²` mapped values, x fastest.
    values: Arc<[f32]>,
    inv_period: f32,
    /// Texture-space offset of the wind's drift (x, z).
    offset: glam::Vec2,
}

impl WeatherMap {
    /// The map of `clouds` at `time_s` from the base texture of `tex`.
    pub fn new(tex: &CloudTextures, clouds: &Clouds, time_s: f64) -> WeatherMap {
        let n = tex.base.n;
        let raw: Vec<f32> = (0..n * n)
            .map(|k| tex.base.texel(k % n, WEATHER_SLICE, k / n))
            .collect();
        let (lo, hi) = raw
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let span = (hi - lo).max(1e-6);
        let weather = clouds.weather as f32;
        let values = raw
            .iter()
            .map(|&v| 1.0 + weather * (1.6 * smoothstep(0.0, 1.0, (v - lo) / span) - 1.0))
            .collect();
        let period = clouds.noise_scale * WEATHER_PERIOD_RATIO;
        let offset = wrap_offset(clouds.wind_velocity() * time_s, period);
        WeatherMap {
            n,
            values,
            inv_period: (1.0 / period) as f32,
            offset: glam::Vec2::new(offset.x, offset.z),
        }
    }

    /// Lattice coordinates of a world position (texel centres at integers).
    #[inline]
    fn lattice(&self, x: f32, z: f32) -> glam::Vec2 {
        (glam::Vec2::new(x, z) * self.inv_period + self.offset) * self.n as f32
            - glam::Vec2::splat(0.5)
    }

    #[inline]
    fn value(&self, i: i64, k: i64) -> f32 {
        let m = self.n as i64 - 1;
        self.values[((k & m) as usize) * self.n + (i & m) as usize]
    }

    /// `W` at world `(x, z)`.
    #[inline]
    pub fn at(&self, x: f32, z: f32) -> f32 {
        let q = self.lattice(x, z);
        let f = q.floor();
        let t = q - f;
        let (i, k) = (f.x as i64, f.y as i64);
        let a = self.value(i, k) + (self.value(i + 1, k) - self.value(i, k)) * t.x;
        let b = self.value(i, k + 1) + (self.value(i + 1, k + 1) - self.value(i, k + 1)) * t.x;
        a + (b - a) * t.y
    }

    /// The largest `W` over world `[x0, x1] × [z0, z1]`: the largest corner of every lattice
    /// cell the rectangle touches.
    pub fn max_over(&self, x0: f32, x1: f32, z0: f32, z1: f32) -> f32 {
        let (a, b) = (self.lattice(x0, z0).floor(), self.lattice(x1, z1).floor());
        let n = self.n as i64;
        let span = |lo: f32, hi: f32| {
            let (lo, hi) = (lo as i64, hi as i64 + 1);
            if hi - lo >= n { (0, n - 1) } else { (lo, hi) }
        };
        let (i0, i1) = span(a.x, b.x);
        let (k0, k1) = span(a.y, b.y);
        let mut m = f32::NEG_INFINITY;
        for k in k0..=k1 {
            for i in i0..=i1 {
                m = m.max(self.value(i, k));
            }
        }
        m
    }
}

#[derive(Clone, Debug)]
enum Field {
    Uniform,
    Grid(Arc<VolGrid>),
    Worley {
        tex: Arc<CloudTextures>,
        /// Whether the density fades out at the box's side walls (the box alone); a layer
        /// that goes on beyond them has none.
        walls: bool,
        /// The weather map of a layer to the horizon.
        weather: Option<WeatherMap>,
        inv_base_period: f32,
        inv_detail_period: f32,
        base_offset: Vec3,
        detail_offset: Vec3,
        coverage: f32,
        inv_coverage: f32,
        detail: f32,
    },
}

/// The cloud layer's extinction field for one frame (one time).
#[derive(Clone, Debug)]
pub struct CloudMedium {
    /// The layer box (world, m).
    pub bounds: Aabb,
    /// σt at full noise density (1/m).
    pub density: f32,
    /// Whether marches may skip cells whose majorant is zero (`render.skip_empty`).
    pub skip_empty: bool,
    /// `1 / bounds.size()`.
    inv_size: Vec3,
    field: Field,
    majorant: MajorantGrid,
}

/// Vertical profile of cumulus: a soft base, a rounded top.
#[inline]
fn height_profile(h: f32) -> f32 {
    smoothstep(0.0, 0.12, h) * (1.0 - smoothstep(0.3, 1.0, h))
}

/// [`height_profile`] in four lanes (the same operations per lane).
#[inline(always)]
fn height_profile4(h: Vec4) -> Vec4 {
    smoothstep4(0.0, 0.12, h) * (Vec4::ONE - smoothstep4(0.3, 1.0, h))
}

/// [`smoothstep`] in four lanes (the same operations per lane).
#[inline(always)]
fn smoothstep4(e0: f32, e1: f32, x: Vec4) -> Vec4 {
    let t = ((x - Vec4::splat(e0)) * (1.0 / (e1 - e0))).clamp(Vec4::ZERO, Vec4::ONE);
    t * t * (Vec4::splat(3.0) - t * 2.0)
}

/// Upper bound of `height_profile` over [h0, h1] (product of a rising and a falling factor).
fn height_profile_max(h0: f32, h1: f32) -> f32 {
    smoothstep(0.0, 0.12, h1) * (1.0 - smoothstep(0.3, 1.0, h0))
}

fn wrap_offset(offset_m: DVec3, period_m: f64) -> Vec3 {
    // Texture coordinates are `p / period + offset`; moving the clouds by +wind·t samples the
    // texture at p − wind·t. Reduced modulo one period in f64.
    (-(offset_m / period_m)).rem_euclid(DVec3::ONE).as_vec3()
}

impl CloudMedium {
    /// Builds the medium of `clouds` at `time_s`. `textures` must be given for `worley`.
    /// With `clouds.horizon`, the box is a part of the layer: no fade at its walls, and the
    /// weather map.
    pub fn new(clouds: &Clouds, time_s: f64, textures: Option<Arc<CloudTextures>>) -> CloudMedium {
        let bounds = Aabb::new(clouds.box_min(), clouds.box_max());
        Self::procedural(clouds, time_s, textures, bounds, !clouds.horizon)
    }

    /// The layer of `clouds.horizon` over a square of x and z, in the
    /// layer's own coordinates `(x, height above the planet's sphere, z)`: the same field as
    /// the box's at the same coordinates, with the weather map and no walls. It goes through
    /// the box too; what looks through it (the far march, the terrain's shadows) leaves out
    /// the part inside the box, which the box's own medium lights.
    ///
    /// `centre_xz` and `half_m`: the square of the layer this medium covers.
    pub fn layer_to_horizon(
        clouds: &Clouds,
        time_s: f64,
        textures: Arc<CloudTextures>,
        centre_xz: glam::Vec2,
        half_m: f32,
    ) -> CloudMedium {
        Self::layer_square(clouds, time_s, textures, centre_xz, half_m, Majorants::Fine)
    }

    /// [`Self::layer_to_horizon`] with one majorant cell over the whole square (σt never
    /// exceeds the density): for what reads no majorants, as the far march does, which then
    /// skips the fine grid's build at every moment. The field is the same.
    pub fn layer_to_horizon_coarse(
        clouds: &Clouds,
        time_s: f64,
        textures: Arc<CloudTextures>,
        centre_xz: glam::Vec2,
        half_m: f32,
    ) -> CloudMedium {
        Self::layer_square(clouds, time_s, textures, centre_xz, half_m, Majorants::One)
    }

    /// [`Self::layer_to_horizon`] with majorants for tracking through columns: one cell over
    /// the layer's whole height, as narrow as [`COLUMN_MAJORANT_MAX_CELLS`] allows (the path
    /// tracer's [`crate::volume::tracking::LayerTracking`] reads the largest of each column).
    pub fn layer_to_horizon_columns(
        clouds: &Clouds,
        time_s: f64,
        textures: Arc<CloudTextures>,
        centre_xz: glam::Vec2,
        half_m: f32,
    ) -> CloudMedium {
        Self::layer_square(
            clouds,
            time_s,
            textures,
            centre_xz,
            half_m,
            Majorants::Columns,
        )
    }

    /// The layer over the square of `centre_xz` and `half_m`, with fine or one-cell majorants.
    fn layer_square(
        clouds: &Clouds,
        time_s: f64,
        textures: Arc<CloudTextures>,
        centre_xz: glam::Vec2,
        half_m: f32,
        majorants: Majorants,
    ) -> CloudMedium {
        let (lo, hi) = (clouds.box_min(), clouds.box_max());
        let bounds = Aabb::new(
            Vec3::new(centre_xz.x - half_m, lo.y, centre_xz.y - half_m),
            Vec3::new(centre_xz.x + half_m, hi.y, centre_xz.y + half_m),
        );
        let mut layer = clouds.clone();
        layer.horizon = true;
        layer.shape = CloudShape::Worley;
        Self::procedural_with(&layer, time_s, Some(textures), bounds, false, majorants)
    }

    fn procedural(
        clouds: &Clouds,
        time_s: f64,
        textures: Option<Arc<CloudTextures>>,
        bounds: Aabb,
        walls: bool,
    ) -> CloudMedium {
        Self::procedural_with(clouds, time_s, textures, bounds, walls, Majorants::Fine)
    }

    /// The procedural medium, with the majorant grid `majorants` asks for.
    fn procedural_with(
        clouds: &Clouds,
        time_s: f64,
        textures: Option<Arc<CloudTextures>>,
        bounds: Aabb,
        walls: bool,
        majorants: Majorants,
    ) -> CloudMedium {
        let density = clouds.density as f32;
        let field = match (clouds.shape, textures) {
            (CloudShape::Worley, Some(tex)) => {
                let offset = clouds.wind_velocity() * time_s;
                let detail_period = clouds.noise_scale / DETAIL_PERIOD_RATIO;
                let weather = clouds
                    .horizon
                    .then(|| WeatherMap::new(&tex, clouds, time_s));
                Field::Worley {
                    walls,
                    weather,
                    tex,
                    inv_base_period: (1.0 / clouds.noise_scale) as f32,
                    inv_detail_period: (1.0 / detail_period) as f32,
                    base_offset: wrap_offset(offset, clouds.noise_scale),
                    detail_offset: wrap_offset(offset, detail_period),
                    coverage: clouds.coverage as f32,
                    inv_coverage: (1.0 / clouds.coverage) as f32,
                    detail: clouds.detail as f32,
                }
            }
            _ => Field::Uniform,
        };
        let mut medium = CloudMedium {
            bounds,
            density,
            skip_empty: true,
            inv_size: bounds.size().recip(),
            field,
            majorant: MajorantGrid::new([1, 1, 1], bounds.size(), bounds.min, vec![density]),
        };
        match majorants {
            Majorants::One => {}
            Majorants::Fine => medium.majorant = medium.build_majorants(LatticeCells::Cubes),
            Majorants::Columns => {
                medium.majorant = medium.build_majorants(LatticeCells::Columns);
            }
        }
        medium
    }

    /// The medium of a σt grid (`clouds.shape = "grid"`): the grid's bbox, its values.
    pub fn from_grid(grid: Arc<VolGrid>) -> CloudMedium {
        let mut medium = CloudMedium {
            bounds: grid.bounds,
            density: grid.max(),
            skip_empty: true,
            inv_size: grid.bounds.size().recip(),
            field: Field::Grid(grid),
            majorant: MajorantGrid::new([1, 1, 1], Vec3::ONE, Vec3::ZERO, vec![0.0]),
        };
        medium.majorant = medium.build_majorants(LatticeCells::Cubes);
        medium
    }

    /// The same medium with empty-space skipping on or off.
    pub fn with_skipping(mut self, skip_empty: bool) -> CloudMedium {
        self.skip_empty = skip_empty;
        self
    }

    /// How far the wind has carried procedural clouds, in metres modulo the base texture's
    /// period (`None` for a uniform box or a grid, which never move): a function of the
    /// medium's state alone, so two moments with the same clouds give the same value.
    pub fn wind_phase_m(&self) -> Option<Vec3> {
        match &self.field {
            Field::Worley {
                inv_base_period,
                base_offset,
                ..
            } => Some((Vec3::ONE - *base_offset).fract() / *inv_base_period),
            _ => None,
        }
    }

    /// The majorant grid of this medium.
    pub fn majorants(&self) -> &MajorantGrid {
        &self.majorant
    }

    /// Extinction coefficient σt (1/m) at a point inside the box.
    #[inline]
    pub fn sigma_t(&self, p: Vec3) -> f32 {
        match &self.field {
            Field::Uniform => self.density,
            Field::Grid(g) => g.sample(p),
            Field::Worley {
                tex,
                walls,
                weather,
                inv_base_period,
                inv_detail_period,
                base_offset,
                detail_offset,
                coverage,
                inv_coverage,
                detail,
            } => {
                let (lo, hi, inv) = (self.bounds.min, self.bounds.max, self.inv_size);
                let h = ((p.y - lo.y) * inv.y).clamp(0.0, 1.0);
                let mut shape = height_profile(h);
                if *walls {
                    let ex = ((p.x - lo.x) * inv.x).min((hi.x - p.x) * inv.x);
                    let ez = ((p.z - lo.z) * inv.z).min((hi.z - p.z) * inv.z);
                    shape *= smoothstep(0.0, EDGE_FADE, ex.min(ez));
                }
                if let Some(w) = weather {
                    shape *= w.at(p.x, p.z);
                }
                if shape <= 0.0 {
                    return 0.0;
                }
                let b = tex.base.sample(p * *inv_base_period + *base_offset);
                let v = (b * shape - (1.0 - coverage)) * inv_coverage;
                if v <= 0.0 {
                    return 0.0;
                }
                let v = v.min(1.0);
                let d = tex.detail.sample(p * *inv_detail_period + *detail_offset);
                let e = detail * (1.0 - d);
                let v = ((v - e) / (1.0 - e).max(1e-3)).clamp(0.0, 1.0);
                self.density * v
            }
        }
    }

    /// σt at the four points `(x[k], y[k], z[k])`, given in lanes (points along a ray made in
    /// lanes need no transpose), bit-identical to four [`Self::sigma_t`] calls (each lane takes
    /// the same operations in the same order): the procedural field's arithmetic in SIMD
    /// lanes, its texture reads one by one. A lane whose profile or base value already gives
    /// zero reads what the others need and is masked out. Marches whose samples do not depend
    /// on each other (the sun-depth grid's layers, a view ray's samples before accumulation)
    /// take them four at a time.
    #[inline]
    pub fn sigma_t_lanes(&self, x: Vec4, y: Vec4, z: Vec4) -> [f32; 4] {
        let Field::Worley {
            tex,
            walls,
            weather,
            inv_base_period,
            inv_detail_period,
            base_offset,
            detail_offset,
            coverage,
            inv_coverage,
            detail,
        } = &self.field
        else {
            return std::array::from_fn(|k| self.sigma_t(Vec3::new(x[k], y[k], z[k])));
        };
        let (lo, hi, inv) = (self.bounds.min, self.bounds.max, self.inv_size);
        let h = ((y - Vec4::splat(lo.y)) * inv.y).clamp(Vec4::ZERO, Vec4::ONE);
        let mut shape = height_profile4(h);
        if *walls {
            let ex = ((x - Vec4::splat(lo.x)) * inv.x).min((Vec4::splat(hi.x) - x) * inv.x);
            let ez = ((z - Vec4::splat(lo.z)) * inv.z).min((Vec4::splat(hi.z) - z) * inv.z);
            shape *= smoothstep4(0.0, EDGE_FADE, ex.min(ez));
        }
        if let Some(w) = weather {
            shape *= Vec4::from_array(std::array::from_fn(|k| w.at(x[k], z[k])));
        }
        let mut live = shape.cmpgt(Vec4::ZERO);
        if !live.any() {
            return [0.0; 4];
        }
        let (s, o) = (*inv_base_period, *base_offset);
        let b = tex.base.sample4(
            x * s + Vec4::splat(o.x),
            y * s + Vec4::splat(o.y),
            z * s + Vec4::splat(o.z),
        );
        let v = (b * shape - Vec4::splat(1.0 - coverage)) * *inv_coverage;
        live &= v.cmpgt(Vec4::ZERO);
        if !live.any() {
            return [0.0; 4];
        }
        let v = v.min(Vec4::ONE);
        let (s, o) = (*inv_detail_period, *detail_offset);
        let d = tex.detail.sample4(
            x * s + Vec4::splat(o.x),
            y * s + Vec4::splat(o.y),
            z * s + Vec4::splat(o.z),
        );
        let e = (Vec4::ONE - d) * *detail;
        let v = ((v - e) / (Vec4::ONE - e).max(Vec4::splat(1e-3))).clamp(Vec4::ZERO, Vec4::ONE);
        Vec4::select(live, v * self.density, Vec4::ZERO).to_array()
    }

    /// The majorant grid of the field: texel-lattice cells of `shape` for the procedural
    /// field (cubes, or columns over the whole height), the grid's own cells for a grid.
    fn build_majorants(&self, shape: LatticeCells) -> MajorantGrid {
        let whole_box = |dims: [usize; 3], values: Vec<f32>| {
            let cell =
                self.bounds.size() / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32);
            MajorantGrid::new(dims, cell, self.bounds.min, values)
        };
        match &self.field {
            Field::Uniform => whole_box([1, 1, 1], vec![self.density]),
            Field::Grid(g) => {
                let (dims, values) = grid_majorants(g);
                whole_box(dims, values)
            }
            Field::Worley {
                tex,
                walls,
                weather,
                inv_base_period,
                base_offset,
                coverage,
                inv_coverage,
                ..
            } => self.texel_lattice_majorants(
                tex,
                *walls,
                weather.as_ref(),
                *inv_base_period,
                *base_offset,
                *coverage,
                *inv_coverage,
                shape,
            ),
        }
    }

    /// Majorants of the procedural field on the base texture's own trilinear lattice, as it
    /// lies in the world at this frame's wind offset: a cell spans `stride` lattice cells per
    /// axis, texel centres `i0 + stride·i … i0 + stride·(i + 1)` (and so on), so the base
    /// sample inside it is bounded by the largest of those texels exactly (no margin for a
    /// trilinear support that straddles cells), times the largest height profile and wall fade
    /// over the part of the cell inside the box. `stride` is 1 — cells one texel wide (78 m at
    /// the default `noise_scale`, about one view step) — unless that would take more than
    /// [`MAJORANT_MAX_CELLS`]; then the smallest power of two that fits. Columns
    /// ([`LatticeCells::Columns`]) span the whole height and as few texels across as fit
    /// [`COLUMN_MAJORANT_MAX_CELLS`].
    #[allow(clippy::too_many_arguments)]
    fn texel_lattice_majorants(
        &self,
        tex: &Arc<CloudTextures>,
        walls: bool,
        weather: Option<&WeatherMap>,
        inv_base_period: f32,
        base_offset: Vec3,
        coverage: f32,
        inv_coverage: f32,
        shape: LatticeCells,
    ) -> MajorantGrid {
        let n = tex.base.n;
        let (lo, hi, size) = (self.bounds.min, self.bounds.max, self.bounds.size());
        // Lattice coordinate of a world coordinate: texel centres at integers.
        let lattice = |a: usize, x: f32| (x * inv_base_period + base_offset[a]) * n as f32 - 0.5;
        let texel_m = 1.0 / (inv_base_period * n as f32);
        let first: [i64; 3] = std::array::from_fn(|a| lattice(a, lo[a]).floor() as i64);
        let lattice_cells: [i64; 3] =
            std::array::from_fn(|a| lattice(a, hi[a]).floor() as i64 - first[a] + 1);
        // Texels per cell along each axis: powers of two alike (cubes), or one cell over the
        // whole height (columns).
        let strides = |s: i64| match shape {
            LatticeCells::Cubes => [s; 3],
            LatticeCells::Columns => [s, lattice_cells[1].max(1), s],
        };
        let max_cells = match shape {
            LatticeCells::Cubes => MAJORANT_MAX_CELLS,
            LatticeCells::Columns => COLUMN_MAJORANT_MAX_CELLS,
        } as i64;
        let cells_at = |stride: [i64; 3]| {
            std::array::from_fn::<i64, 3, _>(|a| {
                ((lattice_cells[a] + stride[a] - 1) / stride[a]).max(1)
            })
        };
        let mut s = 1i64;
        while cells_at(strides(s)).iter().product::<i64>() > max_cells {
            s *= 2;
        }
        let stride = strides(s);
        let dims = cells_at(stride).map(|c| c as usize);
        let origin = Vec3::from_array(std::array::from_fn(|a| {
            ((first[a] as f32 + 0.5) / n as f32 - base_offset[a]) / inv_base_period
        }));
        let cell_m = Vec3::from_array(stride.map(|k| texel_m * k as f32));
        // The part of cell `c` along axis `a` inside the box.
        let span = |a: usize, c: usize| {
            let x0 = (origin[a] + cell_m[a] * c as f32).clamp(lo[a], hi[a]);
            let x1 = (origin[a] + cell_m[a] * (c + 1) as f32).clamp(lo[a], hi[a]);
            (x0, x1)
        };
        let shape_y: Vec<f32> = (0..dims[1])
            .map(|j| {
                let (y0, y1) = span(1, j);
                height_profile_max((y0 - lo.y) / size.y, (y1 - lo.y) / size.y)
            })
            .collect();
        // Largest distance to the nearer wall (in box widths) over the cell's extent.
        let wall = |a: usize, c: usize| {
            let (x0, x1) = span(a, c);
            let x = (0.5 * (lo[a] + hi[a])).clamp(x0, x1);
            ((x - lo[a]) / size[a]).min((hi[a] - x) / size[a])
        };
        // The fade is monotone in the distance, so the fade of the nearer wall is the smaller
        // of the two axes' fades: one smoothstep per column and per row, not per cell.
        let fade = |a: usize, c: usize| {
            if walls {
                smoothstep(0.0, EDGE_FADE, wall(a, c))
            } else {
                1.0
            }
        };
        let fade_x: Vec<f32> = (0..dims[0]).map(|i| fade(0, i)).collect();
        let fade_z: Vec<f32> = (0..dims[2]).map(|k| fade(2, k)).collect();
        // Stride 1: the cell maxima are texels of `base_cell_max`; coarser: box maxima.
        let b_max = (stride != [1; 3]).then(|| {
            texel_box_max(&tex.base, dims, |a, c| {
                let t0 = first[a] + stride[a] * c as i64;
                (t0, t0 + stride[a])
            })
        });
        let wrapped: [Vec<usize>; 3] = std::array::from_fn(|a| {
            (0..dims[a])
                .map(|c| (first[a] + c as i64).rem_euclid(n as i64) as usize)
                .collect()
        });
        // The weather's largest value over each column of cells.
        let weather_xz = weather.map(|w| {
            (0..dims[0] * dims[2])
                .into_par_iter()
                .map(|c| {
                    let ((x0, x1), (z0, z1)) = (span(0, c % dims[0]), span(2, c / dims[0]));
                    w.max_over(x0, x1, z0, z1)
                })
                .collect()
        });
        let rows = LatticeRows {
            dims,
            weather_xz,
            tex: tex.clone(),
            b_max,
            wrapped,
            shape_y,
            fade_x,
            fade_z,
            density: self.density,
            coverage,
            inv_coverage,
        };
        MajorantGrid::from_rows(dims, cell_m, origin, rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Ray;
    use crate::scene::Scene;

    /// Checks that `m`'s majorants bound σt at random points of the box and at points on and
    /// next to the cell faces; returns (points with σt = 0 in empty cells, points with σt = 0).
    fn check_majorants(m: &CloudMedium, seed: u32) -> (usize, usize) {
        let g = m.majorants();
        let (mut skipped, mut zero, mut nonzero) = (0, 0, 0);
        for k in 0..40_000u32 {
            let f = |s: u32| crate::math::pixel_jitter(k, s, seed);
            let mut p = m.bounds.min + m.bounds.size() * Vec3::new(f(1), f(2), f(3));
            if k % 2 == 1 {
                // Onto a cell face along one axis, or a hair beside it.
                let a = (k as usize / 2) % 3;
                let face = g.origin[a] + g.cell[a] * ((p[a] - g.origin[a]) / g.cell[a]).round();
                p[a] = (face + g.cell[a] * 1e-4 * (f(4) - 0.5))
                    .clamp(m.bounds.min[a], m.bounds.max[a]);
            }
            let ray = Ray {
                origin: p,
                dir: Vec3::X,
            };
            let maj = g.cell_at(&ray, 0.0).sigma_maj;
            let s = m.sigma_t(p);
            assert!(s <= maj, "σt {s} > majorant {maj} at {p}");
            assert!(
                s <= g.value_at(p),
                "σt {s} > value_at {} at {p}",
                g.value_at(p)
            );
            assert_eq!(g.occupied_at(p), g.value_at(p) > 0.0);
            if s > 0.0 {
                nonzero += 1;
            } else {
                zero += 1;
                skipped += usize::from(!g.occupied_at(p));
            }
        }
        assert!(nonzero > 500, "the clouds are not empty: {nonzero}");
        (skipped, zero)
    }

    #[test]
    fn four_lane_density_is_bit_identical_to_four_samples() {
        let tex = Arc::new(CloudTextures::bake(5));
        let mut clouds = Scene::default().clouds;
        let mut nonzero = 0;
        for (coverage, detail, time) in [(0.55, 0.45, 17.0), (0.9, 0.0, 3.0), (0.2, 0.9, 1e5)] {
            clouds.coverage = coverage;
            clouds.detail = detail;
            let m = CloudMedium::new(&clouds, time, Some(tex.clone()));
            // Points inside the box, in the fade at its walls, and up to a fifth of its size
            // beyond them.
            let (lo, size) = (m.bounds.min, m.bounds.size());
            for k in 0..20_000u32 {
                let f = |s: u32| crate::math::pixel_jitter(k, s, 11) * 1.4 - 0.2;
                let p: [Vec3; 4] = std::array::from_fn(|l| {
                    let l = l as u32 * 3;
                    lo + size * Vec3::new(f(l), f(l + 1), f(l + 2))
                });
                let lane = |a: usize| Vec4::new(p[0][a], p[1][a], p[2][a], p[3][a]);
                let lanes = m.sigma_t_lanes(lane(0), lane(1), lane(2));
                for (q, s4) in p.iter().zip(lanes) {
                    let s1 = m.sigma_t(*q);
                    assert_eq!(s4.to_bits(), s1.to_bits(), "at {q}: {s4} against {s1}");
                    nonzero += (s1 > 0.0) as u32;
                }
            }
        }
        assert!(nonzero > 1000, "{nonzero} points with cloud");
        // Other fields: the scalar samples.
        clouds.shape = crate::scene::CloudShape::Uniform;
        let m = CloudMedium::new(&clouds, 0.0, None);
        let p = m.bounds.min + 0.5 * m.bounds.size();
        let (x, y, z) = (Vec4::splat(p.x), Vec4::splat(p.y), Vec4::splat(p.z));
        assert_eq!(m.sigma_t_lanes(x, y, z), [m.sigma_t(p); 4]);
    }

    #[test]
    fn occupied_bounds_hold_every_occupied_cell_and_are_tight() {
        let tex = Arc::new(CloudTextures::bake(3));
        let mut clouds = Scene::default().clouds;
        for (coverage, thickness) in [(0.55, 1200.0), (0.9, 3000.0), (0.2, 800.0)] {
            clouds.coverage = coverage;
            clouds.thickness = thickness;
            let m = CloudMedium::new(&clouds, 17.0, Some(tex.clone()));
            let g = m.majorants();
            let b = g.occupied_bounds().expect("these clouds are not empty");
            let [nx, ny, nz] = g.dims;
            let (mut lo, mut hi) = ([usize::MAX; 3], [0usize; 3]);
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        if g.values()[(k * ny + j) * nx + i] <= 0.0 {
                            continue;
                        }
                        let c = g.origin + g.cell * Vec3::new(i as f32, j as f32, k as f32);
                        assert!(
                            c.cmpgt(b.min).all() && (c + g.cell).cmplt(b.max).all(),
                            "occupied cell {i} {j} {k} outside {b:?}"
                        );
                        for (a, x) in [i, j, k].into_iter().enumerate() {
                            lo[a] = lo[a].min(x);
                            hi[a] = hi[a].max(x + 1);
                        }
                    }
                }
            }
            // Tight: the bounds are those of the occupied cells (within the margin of 1 % of
            // a cell).
            for a in 0..3 {
                let (c_lo, c_hi) = (
                    g.origin[a] + g.cell[a] * lo[a] as f32,
                    g.origin[a] + g.cell[a] * hi[a] as f32,
                );
                assert!(
                    (b.min[a] - c_lo).abs() < 0.011 * g.cell[a],
                    "axis {a}: {b:?}"
                );
                assert!(
                    (b.max[a] - c_hi).abs() < 0.011 * g.cell[a],
                    "axis {a}: {b:?}"
                );
            }
            if coverage < 0.6 {
                assert!(
                    hi[1] < ny,
                    "the top layers of fair-weather cumulus are empty"
                );
            }
        }
        // No cloud at all: no bounds.
        clouds.coverage = 0.0;
        let m = CloudMedium::new(&clouds, 0.0, Some(tex));
        assert_eq!(m.majorants().occupied_bounds(), None);
    }

    #[test]
    fn majorants_bound_the_density_everywhere() {
        let clouds = Scene::default().clouds;
        let tex = Arc::new(CloudTextures::bake(clouds.seed));
        // Several wind offsets: the texel lattice lies differently in the box each time.
        for (i, time) in [0.0, 123.0, 4567.8].into_iter().enumerate() {
            let m = CloudMedium::new(&clouds, time, Some(tex.clone()));
            let (skipped, zero) = check_majorants(&m, 77 + i as u32);
            // Cells one texel wide: most empty points are in cells known to be empty, so the
            // marches skip them without a density sample.
            assert!(
                skipped * 10 > zero * 7,
                "t = {time}: only {skipped} of {zero} empty points in empty cells"
            );
            let g = m.majorants();
            assert_eq!(g.cell, Vec3::splat((clouds.noise_scale / 128.0) as f32));
            assert!(g.dims.iter().product::<usize>() <= MAJORANT_MAX_CELLS);
        }
        // A fine noise (texels of 10 m) over the default box: coarsened to fit the cap.
        let mut fine = clouds.clone();
        fine.noise_scale = 1280.0;
        let m = CloudMedium::new(&fine, 50.0, Some(tex));
        let g = m.majorants();
        assert!(
            g.dims.iter().product::<usize>() <= MAJORANT_MAX_CELLS,
            "{:?}",
            g.dims
        );
        assert!(g.cell.x >= 20.0 && g.cell.x <= 80.0, "{}", g.cell);
        check_majorants(&m, 91);
    }

    #[test]
    fn majorants_bound_the_layer_to_the_horizon_and_its_weather() {
        let mut clouds = Scene::default().clouds;
        clouds.horizon = true;
        let tex = Arc::new(CloudTextures::bake(clouds.seed));
        for (i, (weather, time)) in [(0.5, 0.0), (1.0, 777.0), (0.0, 50.0)]
            .into_iter()
            .enumerate()
        {
            clouds.weather = weather;
            // The box without walls, and layers of two reaches (cells of 1 and 8 texels).
            let media = [
                CloudMedium::new(&clouds, time, Some(tex.clone())),
                CloudMedium::layer_to_horizon(
                    &clouds,
                    time,
                    tex.clone(),
                    glam::Vec2::new(5000.0, -3000.0),
                    20_000.0,
                ),
                CloudMedium::layer_to_horizon(
                    &clouds,
                    time,
                    tex.clone(),
                    glam::Vec2::ZERO,
                    150_000.0,
                ),
                // The path tracer's columns over the whole height.
                CloudMedium::layer_to_horizon_columns(
                    &clouds,
                    time,
                    tex.clone(),
                    glam::Vec2::ZERO,
                    150_000.0,
                ),
            ];
            let columns = media[3].majorants();
            assert_eq!(columns.dims[1], 1);
            assert!(columns.cell.x < 400.0, "columns {} wide", columns.cell.x);
            for (k, m) in media.iter().enumerate() {
                check_majorants(m, 200 + 10 * i as u32 + k as u32);
            }
        }
        // The weather map varies the field: over the layer, some squares of 20 km hold far
        // more cloud than others.
        clouds.weather = 1.0;
        let m = CloudMedium::layer_to_horizon(&clouds, 0.0, tex, glam::Vec2::ZERO, 150_000.0);
        let cover: Vec<f32> = (0..16)
            .map(|c| {
                let centre = Vec3::new(-150_000.0 + 20_000.0 * c as f32, 1900.0, 40_000.0);
                let n = (0..2000u32)
                    .filter(|&k| {
                        let f = |s: u32| crate::math::pixel_jitter(k, s, c) - 0.5;
                        m.sigma_t(
                            centre + Vec3::new(20_000.0 * f(1), 600.0 * f(2), 20_000.0 * f(3)),
                        ) > 0.0
                    })
                    .count();
                n as f32 / 2000.0
            })
            .collect();
        let (lo, hi) = cover
            .iter()
            .fold((1.0f32, 0.0f32), |(a, b), &c| (a.min(c), b.max(c)));
        assert!(
            hi > 0.003 && hi > 3.0 * lo,
            "cloud cover per square {cover:?}"
        );
    }

    #[test]
    fn drift_wraps_with_the_texture_period() {
        let mut clouds = Scene::default().clouds;
        clouds.wind_speed = 10.0;
        clouds.wind_dir_deg = 90.0;
        // One base period and an integer number of detail periods: time where both wrap.
        clouds.noise_scale = 5300.0;
        let period_s = clouds.noise_scale * 10.0 / clouds.wind_speed; // 10 base periods = 53 detail
        let tex = Arc::new(CloudTextures::bake(3));
        let a = CloudMedium::new(&clouds, 17.0, Some(tex.clone()));
        let b = CloudMedium::new(&clouds, 17.0 + period_s, Some(tex.clone()));
        let late = CloudMedium::new(&clouds, 9.0e6 + 17.0, Some(tex.clone()));
        let late_b = CloudMedium::new(&clouds, 9.0e6 + 17.0 + period_s, Some(tex));
        for k in 0..2000u32 {
            let f = |s: u32| crate::math::pixel_jitter(k, s, 5);
            let p = a.bounds.min + a.bounds.size() * Vec3::new(f(1), f(2), f(3));
            assert!((a.sigma_t(p) - b.sigma_t(p)).abs() < 1e-4);
            assert!((late.sigma_t(p) - late_b.sigma_t(p)).abs() < 1e-4);
        }
    }
}
