//! Heightmaps from other tools (`terrain.heightmap`): 8- or 16-bit grayscale PNG, or a GeoTIFF
//! DEM (integer or float samples, one band), sampled bilinearly between sample centres.
//!
//! The image covers a square of side `terrain.heightmap_extent_m` centred on the origin (its
//! longer side; the shorter keeps the aspect ratio), row 0 toward −Z and column 0 toward −X, as
//! a map seen from above with north up toward −Z. Beyond its edges the edge samples extend.
//! A sample `v` becomes `v · terrain.height_scale_m` metres, where PNG samples are fractions of
//! full scale (0–1) and GeoTIFF samples are taken as stored (metres for a DEM). Scale 0 means
//! automatic: `terrain.relief` for a PNG, 1 for a GeoTIFF. GeoTIFF no-data samples (the
//! `GDAL_NODATA` tag) and non-finite ones take the lowest valid height.
//!
//! Files are checked before any pixel is decoded: at most [`MAX_HEIGHTMAP_FILE_BYTES`], and
//! from their headers at most [`MAX_HEIGHTMAP_SIDE`] samples a side.

use std::path::Path;
use std::sync::Arc;

/// Largest heightmap side (samples): a 8192² map is 256 MiB of f32 heights.
pub const MAX_HEIGHTMAP_SIDE: u32 = 8192;

/// Largest heightmap file: an uncompressed 8192² float32 GeoTIFF, and some.
pub const MAX_HEIGHTMAP_FILE_BYTES: u64 = 512 << 20;

/// A heightmap file that cannot be used, with the file named.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("terrain.heightmap: {path}: {message}")]
pub struct HeightmapError {
    /// The file.
    pub path: String,
    /// What is wrong, and what is allowed.
    pub message: String,
}

/// The file kinds, by content (their first bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeightmapKind {
    /// PNG: samples are fractions of full scale.
    Png,
    /// TIFF / GeoTIFF: samples as stored.
    Tiff,
}

/// Heights on a grid of sample centres, in the file's own units (before the height scale).
#[derive(Clone, Debug, PartialEq)]
pub struct Heightmap {
    /// Samples per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major samples, row 0 first; finite.
    pub samples: Vec<f32>,
    /// What the file was.
    pub kind: HeightmapKind,
}

impl Heightmap {
    /// Reads a PNG or (Geo)TIFF heightmap.
    pub fn read(path: &Path) -> Result<Heightmap, HeightmapError> {
        let fail = |m: String| HeightmapError {
            path: path.display().to_string(),
            message: m,
        };
        let len = std::fs::metadata(path)
            .map_err(|e| fail(format!("cannot read: {e}")))?
            .len();
        if len > MAX_HEIGHTMAP_FILE_BYTES {
            return Err(fail(format!(
                "is {len} bytes; the limit is {MAX_HEIGHTMAP_FILE_BYTES} bytes"
            )));
        }
        let bytes = std::fs::read(path).map_err(|e| fail(format!("cannot read: {e}")))?;
        if bytes.starts_with(&crate::scene::embed::PNG_SIGNATURE) {
            read_png(&bytes).map_err(fail)
        } else if [b"II*\0", b"MM\0*", b"II+\0", b"MM\0+"]
            .iter()
            .any(|sig| bytes.starts_with(*sig))
        {
            // Classic TIFF and BigTIFF, either byte order.
            read_tiff(&bytes).map_err(fail)
        } else {
            Err(fail(
                "is neither a PNG nor a TIFF file (expected a 16-bit grayscale PNG or a GeoTIFF \
                 DEM)"
                    .into(),
            ))
        }
    }

    /// The sample at column `i`, row `j`, clamped to the grid.
    fn at(&self, i: isize, j: isize) -> f32 {
        let i = i.clamp(0, self.width as isize - 1) as usize;
        let j = j.clamp(0, self.height as isize - 1) as usize;
        self.samples[j * self.width + i]
    }

    /// Bilinear interpolation at grid coordinates (`x` along a row, `y` down the rows, in
    /// samples, 0 at the first sample's centre); edge samples extend beyond the grid.
    pub fn bilinear(&self, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (i, j) = (x0 as isize, y0 as isize);
        let h = |di, dj| f64::from(self.at(i + di, j + dj));
        let top = h(0, 0) * (1.0 - fx) + h(1, 0) * fx;
        let bottom = h(0, 1) * (1.0 - fx) + h(1, 1) * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// Metres per file unit for `height_scale_m` (0 = automatic) and the scene's relief.
    pub fn scale(&self, height_scale_m: f64, relief: f64) -> f64 {
        match (height_scale_m > 0.0, self.kind) {
            (true, _) => height_scale_m,
            (false, HeightmapKind::Png) => relief,
            (false, HeightmapKind::Tiff) => 1.0,
        }
    }

    /// The height (m) at world `(x, z)` for a map of side `extent_m` centred on the origin.
    pub fn height_at(&self, x: f64, z: f64, extent_m: f64, scale: f64) -> f64 {
        let side = self.width.max(self.height) as f64;
        let per_sample = extent_m / side;
        // Sample centres: column i at x = (i + ½ − width/2) · per_sample.
        let gx = x / per_sample + self.width as f64 * 0.5 - 0.5;
        let gy = z / per_sample + self.height as f64 * 0.5 - 0.5;
        self.bilinear(gx, gy) * scale
    }
}

fn check_side(w: u32, h: u32) -> Result<(), String> {
    if w == 0 || h == 0 {
        return Err(format!("is {w} × {h} samples: empty"));
    }
    if w > MAX_HEIGHTMAP_SIDE || h > MAX_HEIGHTMAP_SIDE {
        return Err(format!(
            "is {w} × {h} samples; the limit is {MAX_HEIGHTMAP_SIDE} × {MAX_HEIGHTMAP_SIDE}"
        ));
    }
    Ok(())
}

fn read_png(bytes: &[u8]) -> Result<Heightmap, String> {
    use image::ImageDecoder;
    let mut decoder = image::codecs::png::PngDecoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| format!("is not a readable PNG ({e})"))?;
    let (w, h) = decoder.dimensions();
    check_side(w, h)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_HEIGHTMAP_SIDE);
    limits.max_image_height = Some(MAX_HEIGHTMAP_SIDE);
    limits.max_alloc = Some(1 << 30);
    decoder
        .set_limits(limits)
        .map_err(|e| format!("is too large to read ({e})"))?;
    let img = image::DynamicImage::from_decoder(decoder)
        .map_err(|e| format!("is not a readable PNG ({e})"))?;
    let samples: Vec<f32> = match &img {
        image::DynamicImage::ImageLuma8(g) => {
            g.as_raw().iter().map(|&v| v as f32 / 255.0).collect()
        }
        image::DynamicImage::ImageLuma16(g) => {
            g.as_raw().iter().map(|&v| v as f32 / 65535.0).collect()
        }
        image::DynamicImage::ImageLumaA8(_) | image::DynamicImage::ImageLumaA16(_) => img
            .to_luma16()
            .as_raw()
            .iter()
            .map(|&v| v as f32 / 65535.0)
            .collect(),
        other => {
            return Err(format!(
                "is a colour PNG ({:?}); a heightmap is grayscale (8 or 16 bits)",
                other.color()
            ));
        }
    };
    Ok(Heightmap {
        width: w as usize,
        height: h as usize,
        samples,
        kind: HeightmapKind::Png,
    })
}

/// The `GDAL_NODATA` TIFF tag: the no-data value as ASCII.
const GDAL_NODATA: u16 = 42113;

fn read_tiff(bytes: &[u8]) -> Result<Heightmap, String> {
    use tiff::decoder::{Decoder, DecodingResult, Limits};
    let bad = |e: tiff::TiffError| format!("is not a readable TIFF ({e})");
    let mut limits = Limits::default();
    limits.decoding_buffer_size = 1 << 30;
    limits.intermediate_buffer_size = 1 << 28;
    let mut decoder = Decoder::new(std::io::Cursor::new(bytes))
        .map_err(bad)?
        .with_limits(limits);
    let (w, h) = decoder.dimensions().map_err(bad)?;
    check_side(w, h)?;
    let nodata: Option<f64> = decoder
        .get_tag_ascii_string(tiff::tags::Tag::Unknown(GDAL_NODATA))
        .ok()
        .and_then(|s| s.trim().trim_end_matches('\0').parse().ok());
    let image = decoder.read_image().map_err(bad)?;
    let samples: Vec<f64> = match image {
        DecodingResult::U8(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::U16(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::U32(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::I8(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::I16(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::I32(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::F32(v) => v.into_iter().map(f64::from).collect(),
        DecodingResult::F64(v) => v,
        _ => return Err("has a sample type a heightmap cannot use".into()),
    };
    let n = w as usize * h as usize;
    if samples.len() != n {
        return Err(format!(
            "has {} samples for {w} × {h}: one band (a DEM) is expected",
            samples.len()
        ));
    }
    let valid = |v: f64| v.is_finite() && nodata.is_none_or(|nd| v != nd);
    let lowest = samples
        .iter()
        .copied()
        .filter(|&v| valid(v))
        .fold(f64::INFINITY, f64::min);
    if !lowest.is_finite() {
        return Err("holds no valid sample (all no-data or non-finite)".into());
    }
    let samples = samples
        .into_iter()
        .map(|v| if valid(v) { v as f32 } else { lowest as f32 })
        .collect();
    Ok(Heightmap {
        width: w as usize,
        height: h as usize,
        samples,
        kind: HeightmapKind::Tiff,
    })
}

static CACHE: crate::file_cache::FileCache<Heightmap> = crate::file_cache::FileCache::new();

/// Reads a heightmap through a one-entry cache keyed by path, modification time and size, so
/// the scene check and the mesh build read a file once, and a file replaced on disk is read
/// again.
pub fn load_cached(path: &Path) -> Result<Arc<Heightmap>, HeightmapError> {
    CACHE.get_or_read(
        path,
        |e| HeightmapError {
            path: path.display().to_string(),
            message: format!("cannot read: {e}"),
        },
        Heightmap::read,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(width: usize, height: usize, f: impl Fn(usize, usize) -> f32) -> Heightmap {
        Heightmap {
            width,
            height,
            samples: (0..width * height)
                .map(|k| f(k % width, k / width))
                .collect(),
            kind: HeightmapKind::Tiff,
        }
    }

    #[test]
    fn bilinear_is_exact_on_a_plane_and_at_samples() {
        let m = map(5, 4, |i, j| 2.0 * i as f32 + 3.0 * j as f32);
        for (x, y) in [(0.0, 0.0), (1.5, 2.25), (3.9, 0.1), (4.0, 3.0)] {
            assert!((m.bilinear(x, y) - (2.0 * x + 3.0 * y)).abs() < 1e-9);
        }
        // Beyond the edges the edge samples extend.
        assert_eq!(m.bilinear(-3.0, 0.0), 0.0);
        assert_eq!(m.bilinear(10.0, 10.0), 2.0 * 4.0 + 3.0 * 3.0);
    }

    #[test]
    fn world_placement_centres_the_map_with_north_toward_minus_z() {
        // 4 × 2 samples over 400 m: 100 m a sample, centres at x = −150, −50, 50, 150 and
        // z = −50, 50.
        let m = map(4, 2, |i, j| (10 * j + i) as f32);
        assert_eq!(m.height_at(-150.0, -50.0, 400.0, 1.0), 0.0);
        assert_eq!(m.height_at(150.0, -50.0, 400.0, 1.0), 3.0);
        assert_eq!(m.height_at(-150.0, 50.0, 400.0, 2.0), 20.0);
        assert!((m.height_at(0.0, 0.0, 400.0, 1.0) - 6.5).abs() < 1e-9);
    }

    #[test]
    fn png_16_bit_reads_as_fractions_of_full_scale_and_colour_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.png");
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(3, 2, |i, j| {
            image::Luma([(i * 20000 + j * 5000) as u16])
        });
        img.save(&p).unwrap();
        let m = Heightmap::read(&p).unwrap();
        assert_eq!((m.width, m.height, m.kind), (3, 2, HeightmapKind::Png));
        assert!((m.samples[2] - 40000.0 / 65535.0).abs() < 1e-7);
        assert!((m.samples[5] - 45000.0 / 65535.0).abs() < 1e-7);
        assert_eq!(m.scale(0.0, 300.0), 300.0);
        image::RgbImage::new(2, 2).save(&p).unwrap();
        let e = Heightmap::read(&p).unwrap_err();
        assert!(e.to_string().contains("colour PNG"), "{e}");
    }

    #[test]
    fn tiff_keeps_values_and_fills_no_data_with_the_lowest() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("dem.tif");
        {
            let f = std::fs::File::create(&p).unwrap();
            let mut enc = tiff::encoder::TiffEncoder::new(f).unwrap();
            let mut img = enc
                .new_image::<tiff::encoder::colortype::Gray32Float>(3, 2)
                .unwrap();
            img.encoder()
                .write_tag(tiff::tags::Tag::Unknown(GDAL_NODATA), "-9999")
                .unwrap();
            img.write_data(&[120.5, -9999.0, 130.0, 140.0, f32::NAN, 110.25])
                .unwrap();
        }
        let m = Heightmap::read(&p).unwrap();
        assert_eq!(m.kind, HeightmapKind::Tiff);
        assert_eq!(m.samples, vec![120.5, 110.25, 130.0, 140.0, 110.25, 110.25]);
        assert_eq!(m.scale(0.0, 300.0), 1.0);
    }

    #[test]
    fn huge_headers_and_strangers_are_refused_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.png");
        std::fs::write(&p, b"not an image").unwrap();
        assert!(Heightmap::read(&p).unwrap_err().message.contains("neither"));
        // A PNG header that claims 100 000 × 100 000 samples.
        let mut png = Vec::new();
        crate::scene::embed::encode_png(&mut png, 1, 1, &[0, 0, 0], None).unwrap();
        png[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        png[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let crc = crate::scene::embed::tests::png_crc32(&png[12..29]);
        png[29..33].copy_from_slice(&crc.to_be_bytes());
        std::fs::write(&p, &png).unwrap();
        let e = Heightmap::read(&p).unwrap_err();
        assert!(e.message.contains("100000 × 100000"), "{e}");
    }
}
