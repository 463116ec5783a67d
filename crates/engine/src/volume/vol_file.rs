//! Density grids in Mitsuba's binary `.vol` format: the exchange format with the external
//! renderer (`cloudscape export-volume` writes one, `clouds.shape = "grid"` renders one).
//!
//! Layout (little endian): bytes `VOL`, version byte 3, int32 encoding (1 = float32), int32
//! xres, yres, zres, int32 channels (1), six float32 bbox min/max (world metres), then
//! xres·yres·zres float32 values, x fastest, then y, then z. Values sit at cell centres,
//! `bbox_min + (i + 0.5)·size/res`; between them we interpolate trilinearly, clamped at the
//! faces (the outer half cells hold the face value), and σt = 0 outside the bbox.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use glam::Vec3;

use crate::math::Aabb;

/// Why a grid file (`.vol` or `.vdb`) was refused: the message names the file and what is wrong with it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct VolError(String);

impl VolError {
    /// An error with this message.
    pub(crate) fn new(message: String) -> Self {
        VolError(message)
    }

    /// The message.
    pub fn message(&self) -> &str {
        &self.0
    }
}

/// Header size in bytes.
pub const HEADER_BYTES: u64 = 48;
/// Largest grid we read or write: 512³ values (512 MiB of float32).
pub const MAX_VALUES: u64 = 512 * 512 * 512;
/// Largest extinction a grid may hold (1/m), as for `clouds.density`.
pub const MAX_SIGMA_T: f32 = 10.0;

/// A σt grid (1/m) over a box.
#[derive(Clone, Debug, PartialEq)]
pub struct VolGrid {
    /// Cells per axis.
    pub res: [usize; 3],
    /// The bbox the cells span (world, m).
    pub bounds: Aabb,
    /// x fastest, then y, then z.
    pub values: Vec<f32>,
}

impl VolGrid {
    /// The value of cell (i, j, k).
    #[inline]
    pub fn at(&self, i: usize, j: usize, k: usize) -> f32 {
        self.values[(k * self.res[1] + j) * self.res[0] + i]
    }

    /// Size of one cell (m).
    pub fn cell(&self) -> Vec3 {
        self.bounds.size() / Vec3::new(self.res[0] as f32, self.res[1] as f32, self.res[2] as f32)
    }

    /// σt at a world point: trilinear between cell centres, clamped at the faces, zero
    /// outside the bbox.
    #[inline]
    pub fn sample(&self, p: Vec3) -> f32 {
        let (lo, hi) = (self.bounds.min, self.bounds.max);
        if p.x < lo.x || p.y < lo.y || p.z < lo.z || p.x > hi.x || p.y > hi.y || p.z > hi.z {
            return 0.0;
        }
        let q = (p - lo) / self.cell() - Vec3::splat(0.5);
        let mut idx = [[0usize; 2]; 3];
        let mut f = [0.0f32; 3];
        for a in 0..3 {
            let n = self.res[a];
            let x = q[a].clamp(0.0, (n - 1) as f32);
            let i0 = (x.floor() as usize).min(n - 1);
            idx[a] = [i0, (i0 + 1).min(n - 1)];
            f[a] = x - i0 as f32;
        }
        let mut v = 0.0;
        for (dz, wz) in [(0, 1.0 - f[2]), (1, f[2])] {
            for (dy, wy) in [(0, 1.0 - f[1]), (1, f[1])] {
                for (dx, wx) in [(0, 1.0 - f[0]), (1, f[0])] {
                    let w = wx * wy * wz;
                    if w > 0.0 {
                        v += w * self.at(idx[0][dx], idx[1][dy], idx[2][dz]);
                    }
                }
            }
        }
        v
    }

    /// The largest value.
    pub fn max(&self) -> f32 {
        self.values.iter().copied().fold(0.0, f32::max)
    }

    /// The file bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_BYTES as usize + 4 * self.values.len());
        out.extend_from_slice(b"VOL");
        out.push(3);
        for v in [
            1i32,
            self.res[0] as i32,
            self.res[1] as i32,
            self.res[2] as i32,
            1,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in self
            .bounds
            .min
            .to_array()
            .iter()
            .chain(&self.bounds.max.to_array())
        {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in &self.values {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Parses file bytes; `origin` names the file in errors.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<VolGrid, VolError> {
        let header = parse_header(bytes, bytes.len() as u64, origin)?;
        let mut values = Vec::with_capacity(header.count());
        for (n, c) in bytes[HEADER_BYTES as usize..].chunks_exact(4).enumerate() {
            let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if !(v.is_finite() && (0.0..=MAX_SIGMA_T).contains(&v)) {
                let [rx, ry, _] = header.res;
                return Err(VolError(format!(
                    "{origin}: value {v} at cell ({}, {}, {}) is not an extinction in [0, {MAX_SIGMA_T}] 1/m",
                    n % rx,
                    (n / rx) % ry,
                    n / (rx * ry)
                )));
            }
            values.push(v);
        }
        Ok(VolGrid {
            res: header.res,
            bounds: header.bounds,
            values,
        })
    }
}

struct Header {
    res: [usize; 3],
    bounds: Aabb,
}

impl Header {
    fn count(&self) -> usize {
        self.res.iter().product()
    }
}

/// Checks the header against the file length before anything large is allocated.
fn parse_header(bytes: &[u8], file_len: u64, origin: &str) -> Result<Header, VolError> {
    if bytes.len() < HEADER_BYTES as usize {
        return Err(VolError(format!(
            "{origin}: {} bytes is too short for a .vol header ({HEADER_BYTES} bytes)",
            bytes.len()
        )));
    }
    if &bytes[0..3] != b"VOL" {
        return Err(VolError(format!(
            "{origin}: not a .vol grid (the file does not start with the bytes `VOL`)"
        )));
    }
    if bytes[3] != 3 {
        return Err(VolError(format!(
            "{origin}: .vol version {} is not supported (expected 3)",
            bytes[3]
        )));
    }
    let int = |k: usize| i32::from_le_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
    let float = |k: usize| f32::from_le_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
    let encoding = int(4);
    if encoding != 1 {
        return Err(VolError(format!(
            "{origin}: .vol encoding {encoding} is not supported (expected 1 = float32)"
        )));
    }
    let res_raw = [int(8), int(12), int(16)];
    if res_raw.iter().any(|&r| r < 1) {
        return Err(VolError(format!(
            "{origin}: grid resolution {} × {} × {} must be at least 1 in each axis",
            res_raw[0], res_raw[1], res_raw[2]
        )));
    }
    // In u128: three i32 sides overflow u64.
    let count: u128 = res_raw.iter().map(|&r| r as u128).product();
    if count > u128::from(MAX_VALUES) {
        return Err(VolError(format!(
            "{origin}: grid resolution {} × {} × {} has {count} values, more than the limit of {MAX_VALUES} (512³)",
            res_raw[0], res_raw[1], res_raw[2]
        )));
    }
    let channels = int(20);
    if channels != 1 {
        return Err(VolError(format!(
            "{origin}: {channels} channels per cell; a density grid has 1"
        )));
    }
    let lo = Vec3::new(float(24), float(28), float(32));
    let hi = Vec3::new(float(36), float(40), float(44));
    if !(lo.is_finite() && hi.is_finite() && lo.cmplt(hi).all()) {
        return Err(VolError(format!(
            "{origin}: bounding box {lo} – {hi} must be finite with min < max in every axis"
        )));
    }
    let expected = HEADER_BYTES + 4 * count as u64;
    if file_len != expected {
        return Err(VolError(format!(
            "{origin}: the header promises {} × {} × {} float32 values ({expected} bytes in all) but the file has {file_len} bytes{}",
            res_raw[0],
            res_raw[1],
            res_raw[2],
            if file_len < expected {
                " (truncated?)"
            } else {
                ""
            }
        )));
    }
    Ok(Header {
        res: res_raw.map(|r| r as usize),
        bounds: Aabb::new(lo, hi),
    })
}

/// Reads a `.vol` file, refusing anything malformed with a one-line message naming the file.
pub fn read_vol(path: &Path) -> Result<VolGrid, VolError> {
    let origin = path.display().to_string();
    if path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        != Some("vol".into())
    {
        return Err(VolError(format!("{origin}: not a .vol file")));
    }
    let meta =
        std::fs::metadata(path).map_err(|e| VolError(format!("{origin}: cannot read: {e}")))?;
    if meta.is_dir() {
        return Err(VolError(format!(
            "{origin}: is a directory, not a .vol file"
        )));
    }
    // Check the header against the file size before reading the values.
    let mut head = [0u8; HEADER_BYTES as usize];
    {
        use std::io::Read;
        let mut f = std::fs::File::open(path)
            .map_err(|e| VolError(format!("{origin}: cannot read: {e}")))?;
        let n = f
            .read(&mut head)
            .map_err(|e| VolError(format!("{origin}: cannot read: {e}")))?;
        parse_header(&head[..n], meta.len(), &origin)?;
    }
    let bytes = std::fs::read(path).map_err(|e| VolError(format!("{origin}: cannot read: {e}")))?;
    VolGrid::from_bytes(&bytes, &origin)
}

/// Writes a grid atomically.
pub fn write_vol(path: &Path, grid: &VolGrid) -> Result<(), crate::output::FileError> {
    let bytes = grid.to_bytes();
    crate::output::write_atomic(path, |w| {
        w.write_all(&bytes)?;
        Ok(())
    })
}

/// The cache key: the bits of the σt scale.
static CACHE: crate::file_cache::FileCache<VolGrid, u64> = crate::file_cache::FileCache::new();

/// Reads a grid through a one-entry cache keyed by path, modification time, size and the scale
/// `sigma_t_per_value` its values are multiplied by (`clouds.grid_density_scale`), so the scene
/// check and the renderer read a file once.
pub fn load_cached(path: &Path, sigma_t_per_value: f64) -> Result<Arc<VolGrid>, VolError> {
    CACHE.get_or_read_keyed(
        path,
        sigma_t_per_value.to_bits(),
        |e| VolError(format!("{}: cannot read: {e}", path.display())),
        |p| {
            let mut grid = read_vol(p)?;
            if sigma_t_per_value != 1.0 {
                let s = sigma_t_per_value as f32;
                for v in &mut grid.values {
                    *v *= s;
                }
                let max = grid.max();
                if max > MAX_SIGMA_T {
                    return Err(VolError(format!(
                        "{}: σt reaches {max} 1/m with clouds.grid_density_scale = {sigma_t_per_value}; the limit is {MAX_SIGMA_T} 1/m",
                        p.display()
                    )));
                }
            }
            Ok(grid)
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> VolGrid {
        let res = [4, 3, 2];
        VolGrid {
            res,
            bounds: Aabb::new(Vec3::new(-2.0, 0.0, 10.0), Vec3::new(2.0, 3.0, 12.0)),
            values: (0..24).map(|v| v as f32 * 0.1).collect(),
        }
    }

    #[test]
    fn bytes_round_trip_and_header_layout() {
        let g = grid();
        let b = g.to_bytes();
        assert_eq!(b.len(), 48 + 24 * 4);
        assert_eq!(&b[..4], b"VOL\x03");
        assert_eq!(i32::from_le_bytes([b[8], b[9], b[10], b[11]]), 4);
        assert_eq!(VolGrid::from_bytes(&b, "g.vol").unwrap(), g);
    }

    #[test]
    fn sampling_hits_cell_centres_clamps_at_faces_and_is_zero_outside() {
        let g = grid();
        let c = g.cell(); // 1 × 1 × 1
        for (i, j, k) in [(0, 0, 0), (3, 2, 1), (1, 2, 0)] {
            let p = g.bounds.min + c * (Vec3::new(i as f32, j as f32, k as f32) + 0.5);
            assert!((g.sample(p) - g.at(i, j, k)).abs() < 1e-6);
        }
        // Halfway between two centres along x: the mean.
        let p = g.bounds.min + c * Vec3::new(1.0, 0.5, 0.5);
        assert!((g.sample(p) - 0.5 * (g.at(0, 0, 0) + g.at(1, 0, 0))).abs() < 1e-6);
        // On the face: clamped to the face cell's value.
        assert!((g.sample(g.bounds.min) - g.at(0, 0, 0)).abs() < 1e-6);
        assert_eq!(g.sample(g.bounds.min - Vec3::splat(0.01)), 0.0);
        assert_eq!(g.sample(g.bounds.max + Vec3::X * 0.01), 0.0);
    }

    #[test]
    fn malformed_files_give_one_line_errors() {
        let good = grid().to_bytes();
        let mut cases: Vec<(Vec<u8>, &str)> = vec![
            (Vec::new(), "too short"),
            (b"VOX\x03".repeat(12), "VOL"),
            (good[..60].to_vec(), "truncated"),
            ([good.clone(), vec![0; 8]].concat(), "file has"),
        ];
        let mut v = good.clone();
        v[3] = 2;
        cases.push((v, "version"));
        let mut v = good.clone();
        v[4] = 2;
        cases.push((v, "encoding"));
        let mut v = good.clone();
        v[8..12].copy_from_slice(&(-4i32).to_le_bytes());
        cases.push((v, "at least 1"));
        let mut v = good.clone();
        for k in [8, 12, 16] {
            v[k..k + 4].copy_from_slice(&100_000i32.to_le_bytes());
        }
        cases.push((v, "limit"));
        let mut v = good.clone();
        v[20..24].copy_from_slice(&3i32.to_le_bytes());
        cases.push((v, "channels"));
        let mut v = good.clone();
        v[36..40].copy_from_slice(&(-5.0f32).to_le_bytes());
        cases.push((v, "min < max"));
        let mut v = good.clone();
        v[48..52].copy_from_slice(&f32::NAN.to_le_bytes());
        cases.push((v, "cell (0, 0, 0)"));
        let mut v = good;
        v[52..56].copy_from_slice(&(-1.0f32).to_le_bytes());
        cases.push((v, "cell (1, 0, 0)"));
        for (bytes, needle) in cases {
            let e = VolGrid::from_bytes(&bytes, "g.vol").unwrap_err();
            assert!(
                e.message().starts_with("g.vol: ") && !e.message().contains('\n'),
                "{e}"
            );
            assert!(e.message().contains(needle), "`{needle}` not in: {e}");
        }
    }

    #[test]
    fn read_vol_refuses_wrong_paths() {
        let dir = tempfile::tempdir().unwrap();
        assert!(
            read_vol(&dir.path().join("missing.vol"))
                .unwrap_err()
                .message()
                .contains("cannot read")
        );
        let txt = dir.path().join("grid.txt");
        std::fs::write(&txt, grid().to_bytes()).unwrap();
        assert!(read_vol(&txt).unwrap_err().message().contains("not a .vol"));
        let ok = dir.path().join("grid.vol");
        write_vol(&ok, &grid()).unwrap();
        assert_eq!(read_vol(&ok).unwrap(), grid());
        assert_eq!(*load_cached(&ok, 1.0).unwrap(), grid());
        let doubled = load_cached(&ok, 2.0).unwrap();
        assert_eq!(doubled.values[5], 2.0 * grid().values[5]);
        assert!(
            load_cached(&ok, 10.0)
                .unwrap_err()
                .message()
                .contains("clouds.grid_density_scale")
        );
    }
}
