//! OpenVDB `.vdb` files: a reader of our own for scalar density grids, written against the
//! file format of OpenVDB 3 and later (file versions 222–224: Houdini, Blender, EmberGen,
//! `pyopenvdb`).
//!
//! A file holds grids; each is a sparse tree (a root table of nodes, internal nodes of 2⁵ and
//! 2⁴ children per axis, leaves of 8³ voxels) whose topology is stored first and whose leaf
//! values follow, compressed with zlib or Blosc and with inactive values left out. We read the
//! grid named `density` (or the first float grid), resample its active voxel bounding box into
//! a dense [`VolGrid`](crate::volume::vol_file::VolGrid), and place it in the scene. Everything
//! read from the file is checked before it is used: sizes against the bytes present, so a
//! corrupt or hostile file is a one-line error, and the dense grid is bounded by
//! [`MAX_VALUES`](crate::volume::vol_file::MAX_VALUES) (larger grids are box-filtered down by a
//! whole factor).

pub mod blosc;

use std::path::Path;
use std::sync::Arc;

use glam::Vec3;

use crate::math::Aabb;
use crate::volume::vol_file::{self, VolError, VolGrid};

/// Largest `.vdb` file we read (bytes).
pub const MAX_FILE_BYTES: u64 = 1 << 30;
/// Largest box filter: a grid whose active box needs more (beyond 8192³ voxels) is refused
/// rather than blurred beyond recognition.
pub const MAX_FILTER: u64 = 16;
/// The file format versions read: OpenVDB 3.0 (2014) and later.
pub const FILE_VERSIONS: std::ops::RangeInclusive<u32> = 222..=224;

const MAGIC: i64 = 0x5644_4220;
const COMPRESS_ZIP: u32 = 0x1;
const COMPRESS_ACTIVE_MASK: u32 = 0x2;
const COMPRESS_BLOSC: u32 = 0x4;

/// The voxels of one grid over its active bounding box, in the grid's index space.
#[derive(Clone, Debug, PartialEq)]
pub struct IndexGrid {
    /// The grid's name in the file.
    pub name: String,
    /// Index of the first voxel of the active bounding box.
    pub min: [i64; 3],
    /// Cells per axis of `values`.
    pub res: [usize; 3],
    /// Voxels per cell along each axis: 1, or the box filter that brought a large grid under
    /// [`vol_file::MAX_VALUES`].
    pub factor: usize,
    /// Cell values, x fastest, then y, then z.
    pub values: Vec<f32>,
    /// The index-to-world map of the file: `world = voxel_size · ijk + translation`, in the
    /// file's units; voxel centres sit on integer indices.
    pub voxel_size: [f64; 3],
    /// See `voxel_size`.
    pub translation: [f64; 3],
    /// Cells read with a negative density, set to 0.
    pub negative_cells: u64,
}

/// Which axis of a `.vdb` file points up (`clouds.grid_up`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GridUp {
    /// +Y up (Houdini, EmberGen, Maya).
    Y,
    /// +Z up (Blender, 3ds Max).
    Z,
}

impl GridUp {
    /// The names scene files accept.
    pub const NAMES: &'static [&'static str] = &["y", "z"];
    /// The scene-file name.
    pub fn as_str(self) -> &'static str {
        match self {
            GridUp::Y => "y",
            GridUp::Z => "z",
        }
    }
    /// The axis of a scene-file name.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "y" => Some(GridUp::Y),
            "z" => Some(GridUp::Z),
            _ => None,
        }
    }
}

/// Where and how a `.vdb` grid goes into the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Metres per unit of the file's world space.
    pub metres_per_unit: f64,
    /// The file's up axis.
    pub up: GridUp,
    /// Height of the grid's bottom (m); it is centred over the origin in x and z.
    pub bottom_m: f64,
    /// Extinction (1/m) of a density of 1.
    pub sigma_t_per_density: f64,
}

impl IndexGrid {
    /// The grid as extinction over a box in the scene: scaled, turned so `up` is +Y, its
    /// bottom at `bottom_m` and centred over the origin.
    pub fn place(self, p: &Placement) -> Result<VolGrid, String> {
        let [nx, ny, nz] = self.res;
        let scale = p.sigma_t_per_density as f32;
        // The file's world box of the cells, then in metres with the file's axes.
        let size: [f64; 3] = std::array::from_fn(|a| {
            self.voxel_size[a] * (self.res[a] * self.factor) as f64 * p.metres_per_unit
        });
        let (res, size_m, values) = match p.up {
            GridUp::Y => (self.res, size, self.values),
            GridUp::Z => {
                // (x, y, z) of the file → (x, z, −y) in the scene: right-handed both ways.
                let mut v = Vec::with_capacity(self.values.len());
                for c in 0..ny {
                    for b in 0..nz {
                        for a in 0..nx {
                            v.push(self.values[(b * ny + (ny - 1 - c)) * nx + a]);
                        }
                    }
                }
                ([nx, nz, ny], [size[0], size[2], size[1]], v)
            }
        };
        let mut values = values;
        for (n, v) in values.iter_mut().enumerate() {
            *v *= scale;
            if *v > vol_file::MAX_SIGMA_T {
                let [rx, ry, _] = res;
                return Err(format!(
                    "σt {} 1/m in cell ({}, {}, {}) of grid `{}` exceeds {} 1/m; lower clouds.grid_density_scale ({})",
                    *v,
                    n % rx,
                    (n / rx) % ry,
                    n / (rx * ry),
                    self.name,
                    vol_file::MAX_SIGMA_T,
                    p.sigma_t_per_density
                ));
            }
        }
        let size = Vec3::new(size_m[0] as f32, size_m[1] as f32, size_m[2] as f32);
        if !(size.is_finite() && size.min_element() > 0.0) {
            return Err(format!(
                "grid `{}` spans {size} m, which is not a box",
                self.name
            ));
        }
        let lo = Vec3::new(-0.5 * size.x, p.bottom_m as f32, -0.5 * size.z);
        Ok(VolGrid {
            res,
            bounds: Aabb::new(lo, lo + size),
            values,
        })
    }
}

/// Reads the density grid of a `.vdb` file, refusing anything malformed with a one-line
/// message naming the file.
pub fn read_vdb(path: &Path) -> Result<IndexGrid, VolError> {
    let origin = path.display().to_string();
    let err = |m: String| VolError::new(format!("{origin}: {m}"));
    let meta = std::fs::metadata(path).map_err(|e| err(format!("cannot read: {e}")))?;
    if meta.is_dir() {
        return Err(err("is a directory, not a .vdb file".into()));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(err(format!(
            "is {} MiB; the limit for a .vdb file is {} MiB",
            meta.len() >> 20,
            MAX_FILE_BYTES >> 20
        )));
    }
    let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
    from_bytes(&bytes, &origin)
}

/// Parses the bytes of a `.vdb` file; `origin` names the file in errors.
pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<IndexGrid, VolError> {
    read_file(bytes).map_err(|m| VolError::new(format!("{origin}: {m}")))
}

/// Reads a placed grid through a one-entry cache keyed by path, modification time, size and
/// placement.
pub fn load_cached(path: &Path, placement: &Placement) -> Result<Arc<VolGrid>, VolError> {
    static CACHE: crate::file_cache::FileCache<VolGrid, Placement> =
        crate::file_cache::FileCache::new();
    CACHE.get_or_read_keyed(
        path,
        *placement,
        |e| VolError::new(format!("{}: cannot read: {e}", path.display())),
        |p| {
            let g = read_vdb(p)?;
            if g.negative_cells > 0 {
                log::info!(
                    "{}: {} cells of negative density read as 0",
                    p.display(),
                    g.negative_cells
                );
            }
            if g.factor > 1 {
                log::info!(
                    "{}: grid `{}` box-filtered by {} to {:?} cells",
                    p.display(),
                    g.name,
                    g.factor,
                    g.res
                );
            }
            g.place(placement)
                .map_err(|m| VolError::new(format!("{}: {m}", p.display())))
        },
    )
}

/// A bounds-checked reader over the file's bytes.
struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| format!("truncated at byte {} reading {what}", self.pos))?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let s = self.take(N, what)?;
        Ok(std::array::from_fn(|i| s[i]))
    }
    fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.array::<1>(what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn i32(&mut self, what: &str) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    fn i64(&mut self, what: &str) -> Result<i64, String> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }
    fn f64(&mut self, what: &str) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    fn vec3d(&mut self, what: &str) -> Result<[f64; 3], String> {
        Ok([self.f64(what)?, self.f64(what)?, self.f64(what)?])
    }
    fn coord(&mut self, what: &str) -> Result<[i64; 3], String> {
        Ok([
            i64::from(self.i32(what)?),
            i64::from(self.i32(what)?),
            i64::from(self.i32(what)?),
        ])
    }
    /// A length-prefixed string.
    fn string(&mut self, what: &str) -> Result<String, String> {
        let n = self.u32(what)? as usize;
        Ok(String::from_utf8_lossy(self.take(n, what)?).into_owned())
    }
    fn seek(&mut self, pos: i64, what: &str) -> Result<(), String> {
        match usize::try_from(pos) {
            Ok(p) if p <= self.bytes.len() => {
                self.pos = p;
                Ok(())
            }
            _ => Err(format!(
                "{what} offset {pos} lies outside the file's {} bytes (truncated?)",
                self.bytes.len()
            )),
        }
    }
}

/// A grid as listed in the file's table.
struct Descriptor {
    name: String,
    type_name: String,
    tree: Option<TreeType>,
    instance_of: String,
    grid_pos: i64,
}

/// The value type and node sizes of a scalar tree, from a type name such as
/// `Tree_float_5_4_3` (with `_HalfFloat` when the values are stored as 16-bit floats).
#[derive(Clone, Debug)]
struct TreeType {
    scalar: Scalar,
    half: bool,
    /// log2 of the children per axis of each level, root's children first, leaves last.
    log2_dims: Vec<u32>,
}

impl TreeType {
    fn parse(type_name: &str) -> Option<TreeType> {
        let (name, half) = match type_name.strip_suffix("_HalfFloat") {
            Some(n) => (n, true),
            None => (type_name, false),
        };
        let mut parts = name.strip_prefix("Tree_")?.split('_');
        let scalar = match parts.next()? {
            "float" => Scalar::F32,
            "double" => Scalar::F64,
            _ => return None,
        };
        let log2_dims: Vec<u32> = parts.map(|p| p.parse().ok()).collect::<Option<_>>()?;
        let valid = (2..=5).contains(&log2_dims.len())
            && log2_dims.iter().all(|d| (2..=7).contains(d))
            && log2_dims.iter().sum::<u32>() <= 20;
        valid.then_some(TreeType {
            scalar,
            half,
            log2_dims,
        })
    }

    /// log2 of the voxels per axis a node of `level` spans.
    fn total_log2(&self, level: usize) -> u32 {
        self.log2_dims[level..].iter().sum()
    }
}

#[derive(Clone, Copy, Debug)]
enum Scalar {
    F32,
    F64,
}

impl Scalar {
    fn bytes(self) -> usize {
        match self {
            Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn read(self, c: &mut Cursor, what: &str) -> Result<f32, String> {
        Ok(match self {
            Scalar::F32 => f32::from_le_bytes(c.array(what)?),
            Scalar::F64 => c.f64(what)? as f32,
        })
    }
}

fn read_file(bytes: &[u8]) -> Result<IndexGrid, String> {
    let mut c = Cursor { bytes, pos: 0 };
    if bytes.len() < 8 || c.i64("the magic number")? != MAGIC {
        return Err("not an OpenVDB file (no VDB magic number)".into());
    }
    let version = c.u32("the file version")?;
    if !FILE_VERSIONS.contains(&version) {
        return Err(format!(
            "file format version {version}; this reader reads versions {}–{} (OpenVDB 3 and later)",
            FILE_VERSIONS.start(),
            FILE_VERSIONS.end()
        ));
    }
    c.take(8, "the library version")?;
    if c.u8("the grid-offsets flag")? == 0 {
        return Err("was written as a stream without grid offsets; save it as a file".into());
    }
    c.take(36, "the file UUID")?;
    read_metadata(&mut c)?;
    let count = c.i32("the grid count")?;
    let mut grids = Vec::new();
    for _ in 0..count.max(0) {
        let unique = c.string("a grid name")?;
        let type_name = c.string("a grid type")?;
        let instance_of = c.string("a grid's instance parent")?;
        let grid_pos = c.i64("a grid offset")?;
        c.i64("a grid offset")?;
        let end_pos = c.i64("a grid offset")?;
        // Duplicate names carry a record separator and an index.
        let name = unique
            .split('\u{1e}')
            .next()
            .unwrap_or_default()
            .to_string();
        grids.push(Descriptor {
            tree: TreeType::parse(&type_name),
            name,
            type_name,
            instance_of,
            grid_pos,
        });
        c.seek(end_pos, "a grid's end")?;
    }
    let chosen = grids
        .iter()
        .find(|g| g.name == "density" && g.tree.is_some())
        .or_else(|| grids.iter().find(|g| g.tree.is_some()));
    let Some(grid) = chosen else {
        let list: Vec<String> = grids
            .iter()
            .map(|g| format!("`{}` ({})", g.name, g.type_name))
            .collect();
        return Err(if list.is_empty() {
            "holds no grids".into()
        } else {
            format!(
                "holds no float grid to read as density (grids: {})",
                list.join(", ")
            )
        });
    };
    if !grid.instance_of.is_empty() {
        return Err(format!(
            "grid `{}` is an instance of `{}`; instanced grids are not read",
            grid.name, grid.instance_of
        ));
    }
    let tree = grid.tree.clone().ok_or("no tree type")?;
    c.seek(grid.grid_pos, "the grid")?;
    read_grid(&mut c, &grid.name, tree).map_err(|m| format!("grid `{}`: {m}", grid.name))
}

/// Skips a metadata table, returning the value of its `class` entry.
fn read_metadata(c: &mut Cursor) -> Result<String, String> {
    let count = c.i32("the metadata count")?;
    let mut class = String::new();
    for _ in 0..count.max(0) {
        let name = c.string("a metadata name")?;
        let type_name = c.string("a metadata type")?;
        let size = c.u32("a metadata size")? as usize;
        let value = c.take(size, "a metadata value")?;
        if name == "class" && type_name == "string" {
            class = String::from_utf8_lossy(value).into_owned();
        }
    }
    Ok(class)
}

/// What a grid's voxel values are read with.
struct Stream {
    compression: u32,
    tree: TreeType,
    background: f32,
}

/// An internal-node or root tile: a constant over a cube of `1 << log2` voxels per axis.
struct Tile {
    origin: [i64; 3],
    log2: u32,
    value: f32,
    active: bool,
}

/// A leaf: its origin and which voxels are active.
struct Leaf {
    origin: [i64; 3],
    active: Mask,
}

/// A node's bit mask.
#[derive(Clone, PartialEq)]
struct Mask(Vec<u64>);

impl Mask {
    fn read(c: &mut Cursor, bits: usize) -> Result<Mask, String> {
        let words = c.take(bits / 8, "a node mask")?;
        Ok(Mask(
            words
                .chunks_exact(8)
                .map(|w| u64::from_le_bytes(std::array::from_fn(|i| w[i])))
                .collect(),
        ))
    }
    fn on(&self, i: usize) -> bool {
        self.0[i >> 6] >> (i & 63) & 1 == 1
    }
    fn count_on(&self) -> usize {
        self.0.iter().map(|w| w.count_ones() as usize).sum()
    }
}

/// The offset of value `i` of a node with `1 << log2` children per axis: x major, z fastest.
fn node_offset(i: usize, log2: u32) -> [i64; 3] {
    let m = (1usize << log2) - 1;
    [
        (i >> (2 * log2)) as i64,
        ((i >> log2) & m) as i64,
        (i & m) as i64,
    ]
}

fn read_grid(c: &mut Cursor, name: &str, tree: TreeType) -> Result<IndexGrid, String> {
    let compression = c.u32("the compression flags")?;
    if compression & !(COMPRESS_ZIP | COMPRESS_ACTIVE_MASK | COMPRESS_BLOSC) != 0 {
        return Err(format!("unknown compression flags {compression:#x}"));
    }
    let class = read_metadata(c)?;
    if class == "level set" {
        return Err(
            "is a level set (a signed distance), not a density; convert it to a fog volume".into(),
        );
    }
    let (voxel_size, translation) = read_transform(c)?;
    c.i32("the buffer count")?;
    let background = tree.scalar.read(c, "the background")?;
    if !background.is_finite() {
        return Err(format!("background value {background} is not finite"));
    }
    let s = Stream {
        compression,
        tree,
        background,
    };
    let (mut tiles, mut leaves) = (Vec::new(), Vec::new());
    let root_tiles = c.u32("the root tile count")?;
    let root_children = c.u32("the root child count")?;
    let top_log2 = s.tree.total_log2(0);
    for _ in 0..root_tiles {
        let origin = c.coord("a root tile")?;
        let value = s.tree.scalar.read(c, "a root tile")?;
        let active = c.u8("a root tile")? != 0;
        tiles.push(Tile {
            origin,
            log2: top_log2,
            value,
            active,
        });
    }
    for _ in 0..root_children {
        let origin = c.coord("a root child")?;
        read_topology(c, &s, 0, origin, &mut tiles, &mut leaves)?;
    }
    tiles.retain(|t| t.active || t.value != s.background);
    let box_ = active_box(
        &tiles,
        &leaves,
        s.tree.log2_dims[s.tree.log2_dims.len() - 1],
    )
    .ok_or("has no active voxels")?;
    let mut dense = Dense::new(name, box_, s.background)?;
    for t in &tiles {
        dense.paint_cube(t.origin, t.log2, t.value)?;
    }
    let leaf_log2 = s.tree.log2_dims[s.tree.log2_dims.len() - 1];
    let leaf_values = 1usize << (3 * leaf_log2);
    let mut values = vec![0.0f32; leaf_values];
    for leaf in &leaves {
        let mask = Mask::read(c, leaf_values)?;
        read_values(c, &s, &mut values, &mask)?;
        for (i, &v) in values.iter().enumerate() {
            let o = node_offset(i, leaf_log2);
            dense.paint_voxel(
                [
                    leaf.origin[0] + o[0],
                    leaf.origin[1] + o[1],
                    leaf.origin[2] + o[2],
                ],
                v,
            )?;
        }
    }
    Ok(dense.finish(voxel_size, translation))
}

/// Reads the topology of an internal node of `level` at `origin`.
fn read_topology(
    c: &mut Cursor,
    s: &Stream,
    level: usize,
    origin: [i64; 3],
    tiles: &mut Vec<Tile>,
    leaves: &mut Vec<Leaf>,
) -> Result<(), String> {
    let log2 = s.tree.log2_dims[level];
    let n = 1usize << (3 * log2);
    let child_log2 = s.tree.total_log2(level + 1);
    let children = Mask::read(c, n)?;
    let active = Mask::read(c, n)?;
    let mut values = vec![0.0f32; n];
    read_values(c, s, &mut values, &active)?;
    let child_origin = |i: usize| {
        let o = node_offset(i, log2);
        std::array::from_fn(|a| origin[a] + (o[a] << child_log2))
    };
    for (i, &value) in values.iter().enumerate() {
        // Inactive background tiles are what the dense grid starts as.
        if !children.on(i) && (active.on(i) || value != s.background) {
            tiles.push(Tile {
                origin: child_origin(i),
                log2: child_log2,
                value,
                active: active.on(i),
            });
        }
    }
    let leaf_level = level + 2 == s.tree.log2_dims.len();
    let leaf_bits = 1usize << (3 * s.tree.log2_dims[level + 1]);
    for i in (0..n).filter(|&i| children.on(i)) {
        if leaf_level {
            leaves.push(Leaf {
                origin: child_origin(i),
                active: Mask::read(c, leaf_bits)?,
            });
        } else {
            read_topology(c, s, level + 1, child_origin(i), tiles, leaves)?;
        }
    }
    Ok(())
}

/// Reads a node's values (`dest.len()` of them), restoring the inactive ones that mask
/// compression left out.
fn read_values(c: &mut Cursor, s: &Stream, dest: &mut [f32], active: &Mask) -> Result<(), String> {
    // How the inactive values were stored (OpenVDB's per-node metadata byte).
    let kind = c.u8("a node's value encoding")?;
    if kind > 6 {
        return Err(format!("node value encoding {kind} is unknown"));
    }
    let bg = s.background;
    let mut inactive = [if kind == 0 { bg } else { -bg }, bg];
    if matches!(kind, 2 | 4 | 5) {
        inactive[0] = s.tree.scalar.read(c, "an inactive value")?;
        if kind == 5 {
            inactive[1] = s.tree.scalar.read(c, "an inactive value")?;
        }
    }
    let selection = if matches!(kind, 3..=5) {
        Some(Mask::read(c, dest.len())?)
    } else {
        None
    };
    let masked = s.compression & COMPRESS_ACTIVE_MASK != 0 && kind != 6;
    let count = if masked {
        active.count_on()
    } else {
        dest.len()
    };
    let size = if s.tree.half {
        2
    } else {
        s.tree.scalar.bytes()
    };
    // OpenVDB writes nothing at all for an empty array of 16-bit values.
    let raw = if s.tree.half && count == 0 {
        Vec::new()
    } else {
        read_data(c, s.compression, count * size)?
    };
    let decoded = raw.chunks_exact(size).map(|b| match size {
        2 => half::f16::from_le_bytes([b[0], b[1]]).to_f32(),
        4 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        _ => f64::from_le_bytes(std::array::from_fn(|i| b[i])) as f32,
    });
    if count == dest.len() {
        for (d, v) in dest.iter_mut().zip(decoded) {
            *d = v;
        }
    } else {
        let mut decoded = decoded;
        for (i, d) in dest.iter_mut().enumerate() {
            *d = if active.on(i) {
                decoded.next().ok_or("too few active values")?
            } else {
                let pick = selection.as_ref().is_some_and(|m| m.on(i));
                inactive[usize::from(pick)]
            };
        }
    }
    Ok(())
}

/// Reads `n` bytes of a value array, uncompressing them.
fn read_data(c: &mut Cursor, compression: u32, n: usize) -> Result<Vec<u8>, String> {
    if compression & (COMPRESS_BLOSC | COMPRESS_ZIP) == 0 {
        return Ok(c.take(n, "node values")?.to_vec());
    }
    let stored = c.i64("a compressed size")?;
    if stored <= 0 {
        // Stored uncompressed.
        if stored.unsigned_abs() != n as u64 {
            return Err(format!(
                "a node's values take {} bytes where {n} were expected",
                stored.unsigned_abs()
            ));
        }
        return Ok(c.take(n, "node values")?.to_vec());
    }
    let packed = c.take(
        usize::try_from(stored).map_err(|_| "a compressed size is too large")?,
        "compressed node values",
    )?;
    if compression & COMPRESS_BLOSC != 0 {
        blosc::decompress(packed, n)
    } else {
        let mut out = vec![0u8; n];
        let got = blosc::inflate_into(packed, &mut out)?;
        if got != n {
            return Err(format!(
                "zlib values hold {got} bytes where {n} were expected"
            ));
        }
        Ok(out)
    }
}

/// Reads the grid's transform: voxel size and translation of a linear map without rotation.
fn read_transform(c: &mut Cursor) -> Result<([f64; 3], [f64; 3]), String> {
    let kind = c.string("the transform type")?;
    let (scale, translation) = match kind.as_str() {
        "ScaleMap" | "UniformScaleMap" => {
            let s = c.vec3d("the transform")?;
            c.take(4 * 24, "the transform")?;
            (s, [0.0; 3])
        }
        "ScaleTranslateMap" | "UniformScaleTranslateMap" => {
            let t = c.vec3d("the transform")?;
            let s = c.vec3d("the transform")?;
            c.take(4 * 24, "the transform")?;
            (s, t)
        }
        "TranslationMap" => ([1.0; 3], c.vec3d("the transform")?),
        "AffineMap" | "UnitaryMap" => {
            let m: Vec<f64> = (0..16)
                .map(|_| c.f64("the transform"))
                .collect::<Result<_, _>>()?;
            // Row vectors: world = [i j k 1] · M.
            let diag = [m[0], m[5], m[10]];
            let largest = diag.iter().fold(0.0f64, |a, d| a.max(d.abs()));
            let off = [m[1], m[2], m[4], m[6], m[8], m[9]];
            if off.iter().any(|v| v.abs() > 1e-9 * largest) {
                return Err(
                    "has a rotated or sheared transform; only scale and translation are read"
                        .into(),
                );
            }
            (diag, [m[12], m[13], m[14]])
        }
        other => {
            return Err(format!(
                "has a `{other}` transform; only linear scale and translation maps are read"
            ));
        }
    };
    if scale.iter().any(|s| !(s.is_finite() && *s > 0.0))
        || translation.iter().any(|t| !t.is_finite())
    {
        return Err(format!(
            "has voxel size {scale:?}; each must be positive (mirrored grids are not read)"
        ));
    }
    Ok((scale, translation))
}

/// The inclusive index box of the active voxels and tiles.
fn active_box(tiles: &[Tile], leaves: &[Leaf], leaf_log2: u32) -> Option<([i64; 3], [i64; 3])> {
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    let mut grow = |a: [i64; 3], b: [i64; 3]| {
        for k in 0..3 {
            lo[k] = lo[k].min(a[k]);
            hi[k] = hi[k].max(b[k]);
        }
    };
    for t in tiles.iter().filter(|t| t.active) {
        let side = (1i64 << t.log2) - 1;
        grow(t.origin, t.origin.map(|o| o + side));
    }
    for l in leaves {
        for i in (0..1usize << (3 * leaf_log2)).filter(|&i| l.active.on(i)) {
            let o = node_offset(i, leaf_log2);
            let p = std::array::from_fn(|a| l.origin[a] + o[a]);
            grow(p, p);
        }
    }
    (lo[0] <= hi[0]).then_some((lo, hi))
}

/// The dense grid being filled: cells of `factor³` voxels over the active box.
struct Dense {
    name: String,
    min: [i64; 3],
    res: [usize; 3],
    factor: usize,
    values: Vec<f32>,
    background: f32,
    negative: u64,
}

impl Dense {
    fn new(name: &str, (lo, hi): ([i64; 3], [i64; 3]), background: f32) -> Result<Dense, String> {
        let voxels: [u64; 3] = std::array::from_fn(|a| (hi[a] - lo[a] + 1) as u64);
        let cells =
            |f: u64| -> u128 { voxels.iter().map(|&v| u128::from(v.div_ceil(f))).product() };
        // The smallest whole box filter that fits the limit.
        let total = voxels.iter().map(|&v| v as f64).product::<f64>();
        let mut factor = ((total / vol_file::MAX_VALUES as f64).cbrt().floor() as u64).max(1);
        while cells(factor) > u128::from(vol_file::MAX_VALUES) && factor <= MAX_FILTER {
            factor += 1;
        }
        if factor > MAX_FILTER {
            return Err(format!(
                "active voxels span {} × {} × {}, more than {MAX_FILTER}× the {}³ cells a grid may have; crop the grid",
                voxels[0],
                voxels[1],
                voxels[2],
                (vol_file::MAX_VALUES as f64).cbrt().round()
            ));
        }
        let res = voxels.map(|v| v.div_ceil(factor) as usize);
        Ok(Dense {
            name: name.to_string(),
            min: lo,
            res,
            factor: factor as usize,
            values: vec![background; res.iter().product()],
            background,
            negative: 0,
        })
    }

    fn cell_index(&self, p: [i64; 3]) -> Option<usize> {
        let f = self.factor as i64;
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let d = p[a] - self.min[a];
            if d < 0 || d / f >= self.res[a] as i64 {
                return None;
            }
            idx[a] = (d / f) as usize;
        }
        Some((idx[2] * self.res[1] + idx[1]) * self.res[0] + idx[0])
    }

    fn check(&self, p: [i64; 3], v: f32) -> Result<(), String> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(format!(
                "value {v} at voxel ({}, {}, {}) is not a density",
                p[0], p[1], p[2]
            ))
        }
    }

    fn paint_voxel(&mut self, p: [i64; 3], v: f32) -> Result<(), String> {
        let Some(i) = self.cell_index(p) else {
            return Ok(());
        };
        self.check(p, v)?;
        if self.factor == 1 {
            self.values[i] = v;
        } else {
            self.values[i] += (v - self.background) / (self.factor as f32).powi(3);
        }
        Ok(())
    }

    /// Paints a tile: each cell it overlaps gets its share.
    fn paint_cube(&mut self, origin: [i64; 3], log2: u32, v: f32) -> Result<(), String> {
        self.check(origin, v)?;
        let f = self.factor as i64;
        let side = 1i64 << log2;
        let mut ranges = [(0usize, 0usize); 3];
        for a in 0..3 {
            let lo = (origin[a] - self.min[a]).max(0);
            let hi = (origin[a] + side - self.min[a]).min(self.res[a] as i64 * f);
            if lo >= hi {
                return Ok(());
            }
            ranges[a] = ((lo / f) as usize, ((hi - 1) / f) as usize);
        }
        let overlap = |a: usize, cell: usize| -> f32 {
            let c0 = self.min[a] + cell as i64 * f;
            let lo = c0.max(origin[a]);
            let hi = (c0 + f).min(origin[a] + side);
            (hi - lo) as f32 / f as f32
        };
        for k in ranges[2].0..=ranges[2].1 {
            for j in ranges[1].0..=ranges[1].1 {
                for i in ranges[0].0..=ranges[0].1 {
                    let w = overlap(0, i) * overlap(1, j) * overlap(2, k);
                    let n = (k * self.res[1] + j) * self.res[0] + i;
                    if self.factor == 1 {
                        self.values[n] = v;
                    } else {
                        self.values[n] += (v - self.background) * w;
                    }
                }
            }
        }
        Ok(())
    }

    fn finish(mut self, voxel_size: [f64; 3], translation: [f64; 3]) -> IndexGrid {
        for v in &mut self.values {
            if *v < 0.0 {
                *v = 0.0;
                self.negative += 1;
            }
        }
        IndexGrid {
            name: self.name,
            min: self.min,
            res: self.res,
            factor: self.factor,
            values: self.values,
            voxel_size,
            translation,
            negative_cells: self.negative,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/vdb")
            .join(name)
    }

    /// The values OpenVDB itself reads from a fixture (see `make_fixtures.cpp`).
    fn expected(name: &str) -> ([i64; 3], [usize; 3], Vec<f32>) {
        let b = std::fs::read(data(name)).unwrap();
        let int = |k: usize| i64::from(i32::from_le_bytes(std::array::from_fn(|i| b[4 * k + i])));
        let min = [int(0), int(1), int(2)];
        let res = std::array::from_fn(|a| (int(3 + a) - min[a] + 1) as usize);
        let values = b[24..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        (min, res, values)
    }

    #[test]
    fn every_compression_reads_what_openvdb_reads() {
        let (min, res, values) = expected("puff.expected");
        assert_eq!(res, [59, 23, 31]);
        for file in [
            "puff_blosc.vdb",
            "puff_zip.vdb",
            "puff_none.vdb",
            "puff_double.vdb",
        ] {
            let g = read_vdb(&data(file)).unwrap();
            assert_eq!(
                (g.name.as_str(), g.min, g.res, g.factor),
                ("density", min, res, 1),
                "{file}"
            );
            assert!(g.values == values, "{file}: values differ from OpenVDB's");
            assert_eq!((g.voxel_size, g.translation), ([1.0; 3], [0.0; 3]));
        }
        // The constant block OpenVDB stores as tiles.
        let at = |g: &IndexGrid, p: [i64; 3]| {
            let q: [usize; 3] = std::array::from_fn(|a| (p[a] - g.min[a]) as usize);
            g.values[(q[2] * g.res[1] + q[1]) * g.res[0] + q[0]]
        };
        let g = read_vdb(&data("puff_blosc.vdb")).unwrap();
        assert_eq!(at(&g, [30, 7, 0]), 0.25);
    }

    #[test]
    fn half_floats_read_what_openvdb_reads() {
        let (min, res, values) = expected("puff_half.expected");
        let g = read_vdb(&data("puff_half.vdb")).unwrap();
        assert_eq!((g.min, g.res), (min, res));
        assert!(g.values == values);
        let (_, _, full) = expected("puff.expected");
        let worst = full
            .iter()
            .zip(&values)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(worst > 0.0 && worst < 1e-3, "{worst}");
    }

    #[test]
    fn the_density_grid_is_found_and_its_transform_read() {
        let g = read_vdb(&data("scaled_two_grids.vdb")).unwrap();
        assert_eq!(g.name, "density");
        assert_eq!(g.voxel_size, [0.5, 0.25, 2.0]);
        assert_eq!(g.translation, [10.0, 20.0, -30.0]);
        assert!(g.values == expected("puff.expected").2);
    }

    #[test]
    fn files_that_are_not_densities_are_refused_clearly() {
        for (file, needle) in [
            ("level_set.vdb", "level set"),
            ("rotated.vdb", "rotated"),
            (
                "vector_only.vdb",
                "no float grid to read as density (grids: `velocity` (Tree_vec3s_5_4_3))",
            ),
            ("puff.expected", "not an OpenVDB file"),
        ] {
            let e = read_vdb(&data(file)).unwrap_err();
            assert!(e.message().contains(needle), "{file}: {e}");
            assert!(e.message().starts_with(&data(file).display().to_string()));
        }
    }

    #[test]
    fn placement_scales_turns_and_seats_the_grid() {
        let g = read_vdb(&data("scaled_two_grids.vdb")).unwrap();
        let p = Placement {
            metres_per_unit: 10.0,
            up: GridUp::Y,
            bottom_m: 1500.0,
            sigma_t_per_density: 0.5,
        };
        let v = g.clone().place(&p).unwrap();
        assert_eq!(v.res, [59, 23, 31]);
        // 59 voxels of 0.5 units of 10 m, and so on.
        let size = v.bounds.size();
        assert!(
            (size - Vec3::new(295.0, 57.5, 620.0)).abs().max_element() < 1e-3,
            "{size}"
        );
        assert!((v.bounds.min.y - 1500.0).abs() < 1e-3);
        assert!((v.bounds.min.x + v.bounds.max.x).abs() < 1e-3);
        assert_eq!(v.values[123], 0.5 * g.values[123]);

        let z = g.clone().place(&Placement { up: GridUp::Z, ..p }).unwrap();
        assert_eq!(z.res, [59, 31, 23]);
        assert!(
            (z.bounds.size() - Vec3::new(295.0, 620.0, 57.5))
                .abs()
                .max_element()
                < 1e-3
        );
        // File voxel (i, j, k) is scene cell (i, k, ny − 1 − j).
        let (i, j, k) = (21, 5, 17);
        let file = g.values[(k * 23 + j) * 59 + i];
        assert!(file > 0.0);
        assert_eq!(z.at(i, k, 22 - j), 0.5 * file);

        let e = g
            .place(&Placement {
                sigma_t_per_density: 100.0,
                ..p
            })
            .unwrap_err();
        assert!(e.contains("clouds.grid_density_scale"), "{e}");
    }

    #[test]
    fn large_grids_are_box_filtered_under_the_limit() {
        let lo = [-5, 0, 0];
        let hi = [1018, 511, 511]; // 1024 × 512 × 512 voxels
        let mut d = Dense::new("d", (lo, hi), 0.0).unwrap();
        assert_eq!((d.factor, d.res), (2, [512, 256, 256]));
        // One voxel of 8 in a cell: an eighth of it.
        d.paint_voxel([-5, 0, 0], 0.8).unwrap();
        assert!((d.values[0] - 0.1).abs() < 1e-7);
        // A 4³ tile at an odd offset covers 1 cell whole and parts of others.
        d.paint_cube([-4, 1, 1], 2, 1.0).unwrap();
        let total: f32 = d.values.iter().sum();
        assert!((total - (0.1 + 64.0 / 8.0)).abs() < 1e-4, "{total}");
        assert!((d.values[(256 + 1) * 512 + 1] - 1.0).abs() < 1e-6);
        assert!(
            d.paint_voxel([0, 0, 0], f32::NAN)
                .unwrap_err()
                .contains("(0, 0, 0)")
        );
        // Far-apart voxels are refused, not blurred into nothing.
        let e = Dense::new("d", ([-1 << 30; 3], [1 << 30; 3]), 0.0)
            .err()
            .unwrap();
        assert!(e.contains("crop"), "{e}");
    }

    #[test]
    fn corrupt_files_are_errors_never_panics() {
        let good = std::fs::read(data("puff_blosc.vdb")).unwrap();
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        for cut in (0..good.len()).step_by(997) {
            assert!(from_bytes(&good[..cut], "t.vdb").is_err(), "cut at {cut}");
        }
        for _ in 0..300 {
            let mut b = good.clone();
            for _ in 0..1 + next() % 8 {
                let at = (next() as usize) % b.len();
                b[at] = next() as u8;
            }
            if let Err(e) = from_bytes(&b, "t.vdb") {
                assert!(e.message().starts_with("t.vdb: ") && !e.message().contains('\n'));
            }
        }
    }
}
