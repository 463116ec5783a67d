//! From linear radiance to files: exposure, the tone map, sRGB encoding, PNG and EXR, written
//! atomically (a temporary file in the target directory, renamed over the target).
//!
//! Tone map: `x = exposure · L` per channel, then the ACES filmic fit of Narkowicz (2015),
//! `f(x) = x(2.51x + 0.03) / (x(2.43x + 0.59) + 0.14)` clamped to [0, 1], then the sRGB
//! transfer function, quantised to 8 bits. EXR files hold the linear radiance as float32 RGB,
//! row 0 on top, no exposure applied.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use glam::{Vec3, Vec3A};
use image::{ImageFormat, Rgb, Rgb32FImage, RgbImage};
use rayon::prelude::*;

use crate::scene::{Scene, embed};

/// An 8-bit sRGB-encoded, tone-mapped image (not linear).
pub struct SrgbImage(pub RgbImage);

/// The output file kinds, chosen by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputKind {
    /// Tone-mapped 8-bit sRGB.
    Png,
    /// Linear float32 radiance.
    Exr,
}

impl OutputKind {
    /// The kind a file name asks for, from its extension; `None` for any other.
    pub fn from_path(path: &Path) -> Option<OutputKind> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "png" => Some(OutputKind::Png),
            "exr" => Some(OutputKind::Exr),
            _ => None,
        }
    }
}

/// ACES filmic curve (Narkowicz 2015).
#[inline]
pub fn aces_filmic(x: f32) -> f32 {
    let x = x.max(0.0);
    ((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)).clamp(0.0, 1.0)
}

/// Linear [0, 1] → sRGB-encoded [0, 1].
#[inline]
pub fn srgb_encode(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// The 8-bit sRGB code of a tone-mapped value `a` ∈ [0, 1], by the formula:
/// `round(255 · srgb_encode(a))`.
#[inline]
pub fn srgb_byte_exact(a: f32) -> u8 {
    (srgb_encode(a) * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// Buckets of the quantisation table over [0, 1]: narrow enough that no bucket holds two code
/// boundaries (the sRGB curve's steepest part, near 0, rises 3 295 codes per unit; a bucket
/// is 1/4096 wide).
const SRGB_BUCKETS: usize = 4096;

/// Per bucket of [0, 1]: the code at its start and the smallest value in it that takes the
/// next code (∞ if none). Built from [`srgb_byte_exact`] itself, by bisection over the f32
/// values, so [`srgb_byte`] returns exactly its codes without a `powf` per channel.
struct SrgbTable {
    base: Box<[u8; SRGB_BUCKETS]>,
    next: Box<[f32; SRGB_BUCKETS]>,
}

impl SrgbTable {
    /// The code of `a` ∈ [0, 1] (fixed-size arrays: the clamped index needs no bounds check).
    #[inline(always)]
    fn code(&self, a: f32) -> u8 {
        let b = ((a * SRGB_BUCKETS as f32) as usize).min(SRGB_BUCKETS - 1);
        self.base[b] + u8::from(a >= self.next[b])
    }
}

static SRGB_TABLE: std::sync::LazyLock<SrgbTable> = std::sync::LazyLock::new(|| {
    // The smallest value in [0, 1] whose code is at least `k` (the code is non-decreasing).
    let first_with = |k: u8| -> f32 {
        let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
        if srgb_byte_exact(1.0) < k {
            return f32::INFINITY;
        }
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if srgb_byte_exact(f32::from_bits(mid)) >= k {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        f32::from_bits(lo)
    };
    let mut thresholds = vec![0.0f32; 257];
    for k in 1..=255u8 {
        thresholds[k as usize] = first_with(k);
    }
    thresholds[256] = f32::INFINITY;
    let mut base = Box::new([0u8; SRGB_BUCKETS]);
    let mut next = Box::new([0.0f32; SRGB_BUCKETS]);
    for b in 0..SRGB_BUCKETS {
        let code = srgb_byte_exact(b as f32 / SRGB_BUCKETS as f32);
        base[b] = code;
        next[b] = thresholds[code as usize + 1];
    }
    SrgbTable { base, next }
});

/// [`srgb_byte_exact`] by table: the same code for every value in [0, 1].
#[inline]
pub fn srgb_byte(a: f32) -> u8 {
    SRGB_TABLE.code(a)
}

/// Tone-maps one linear radiance value to 8-bit sRGB: [`aces_filmic`] of each channel times
/// the exposure (a non-finite channel counts as 0), then [`srgb_byte`]. The three channels go
/// through the curve together in SIMD lanes (the same operations per lane, so the same bits
/// as the scalar curve).
#[inline]
pub fn tonemap_pixel(l: Vec3, exposure: f32) -> [u8; 3] {
    tonemap_with(&SRGB_TABLE, l, exposure)
}

/// [`tonemap_pixel`] with the table at hand (looked up once per block, not per pixel).
#[inline(always)]
fn tonemap_with(t: &SrgbTable, l: Vec3, exposure: f32) -> [u8; 3] {
    let c = Vec3A::from(l);
    let c = Vec3A::select(c.is_finite_mask(), c, Vec3A::ZERO) * exposure;
    let x = c.max(Vec3A::ZERO);
    let mapped =
        ((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)).clamp(Vec3A::ZERO, Vec3A::ONE);
    [t.code(mapped.x), t.code(mapped.y), t.code(mapped.z)]
}

/// Tone-maps radiance to packed 8-bit sRGB (RGB per pixel, in the order given), in parallel
/// blocks written in place: what the viewer uploads and what the bench times with each frame.
pub fn tonemap_bytes(radiance: &[Vec3], exposure: f32) -> Vec<u8> {
    const BLOCK: usize = 4096;
    let mut out = vec![0u8; 3 * radiance.len()];
    out.par_chunks_mut(3 * BLOCK)
        .zip(radiance.par_chunks(BLOCK))
        .for_each(|(bytes, block)| {
            let t = &*SRGB_TABLE;
            for (b, l) in bytes.chunks_exact_mut(3).zip(block) {
                b.copy_from_slice(&tonemap_with(t, *l, exposure));
            }
        });
    out
}

/// Tone-maps a frame.
pub fn tonemap(width: u32, height: u32, radiance: &[Vec3], exposure: f32) -> SrgbImage {
    let mut bytes = tonemap_bytes(radiance, exposure);
    // Pixels beyond the radiance given stay black.
    bytes.resize(3 * width as usize * height as usize, 0);
    SrgbImage(
        RgbImage::from_raw(width, height, bytes).unwrap_or_else(|| RgbImage::new(width, height)),
    )
}

/// Resamples a `w × h` radiance image to `out_w × out_h` by bilinear interpolation between
/// pixel centres, clamped at the edges: what a GPU texture sampler does when the viewer shows
/// a preview stretched to the full size.
pub fn resample_bilinear(w: u32, h: u32, radiance: &[Vec3], out_w: u32, out_h: u32) -> Vec<Vec3> {
    let (w, h) = (w.max(1) as usize, h.max(1) as usize);
    let at = |x: usize, y: usize| radiance.get(y * w + x).copied().unwrap_or(Vec3::ZERO);
    let mut out = Vec::with_capacity(out_w as usize * out_h as usize);
    for j in 0..out_h {
        let y = ((j as f32 + 0.5) * h as f32 / out_h as f32 - 0.5).clamp(0.0, (h - 1) as f32);
        let (y0, fy) = (y.floor() as usize, y.fract());
        let y1 = (y0 + 1).min(h - 1);
        for i in 0..out_w {
            let x = ((i as f32 + 0.5) * w as f32 / out_w as f32 - 0.5).clamp(0.0, (w - 1) as f32);
            let (x0, fx) = (x.floor() as usize, x.fract());
            let x1 = (x0 + 1).min(w - 1);
            let top = at(x0, y0).lerp(at(x1, y0), fx);
            let bottom = at(x0, y1).lerp(at(x1, y1), fx);
            out.push(top.lerp(bottom, fy));
        }
    }
    out
}

/// Why a file could not be read or written. The message names the file and the cause in one
/// line.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// No temporary file could be made beside the target.
    #[error("cannot create a temporary file in {}: {cause}", dir.display())]
    TempFile {
        /// The target's directory.
        dir: PathBuf,
        /// What the system reported.
        cause: std::io::Error,
    },
    /// Writing or syncing the temporary file failed.
    #[error("cannot write {}: {cause}", path.display())]
    Write {
        /// The target file.
        path: PathBuf,
        /// What failed.
        cause: EncodeError,
    },
    /// The temporary file could not be renamed over the target.
    #[error("cannot replace {}: {cause}", path.display())]
    Replace {
        /// The target file.
        path: PathBuf,
        /// What the rename reported.
        cause: std::io::Error,
    },
    /// An image path whose extension is neither `.png` nor `.exr`.
    #[error("{}: unknown image type: use .png or .exr", path.display())]
    UnknownImageType {
        /// The path given.
        path: PathBuf,
    },
    /// An image that could not be read.
    #[error("cannot read {}: {cause}", path.display())]
    Read {
        /// The image file.
        path: PathBuf,
        /// What the decoder reported.
        cause: image::ImageError,
    },
}

/// What the writer of [`write_atomic`] may fail with.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error(transparent)]
    /// A write failed.
    Io(#[from] std::io::Error),
    #[error(transparent)]
    /// Encoding the image failed.
    Image(#[from] image::ImageError),
    #[error(transparent)]
    /// Encoding a PNG failed.
    Png(#[from] png::EncodingError),
}

/// Writes bytes produced by `write` to `path` atomically: a temporary file in the same
/// directory, flushed and synced, then renamed over `path`. On any failure the old file is
/// untouched and the temporary file is removed.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<&mut std::fs::File>) -> Result<(), EncodeError>,
) -> Result<(), FileError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".cloudscape-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|cause| FileError::TempFile {
            dir: dir.to_path_buf(),
            cause,
        })?;
    let write_error = |cause: EncodeError| FileError::Write {
        path: path.to_path_buf(),
        cause,
    };
    {
        let mut w = BufWriter::new(tmp.as_file_mut());
        write(&mut w).map_err(write_error)?;
        w.flush().map_err(|e| write_error(e.into()))?;
    }
    tmp.as_file()
        .sync_all()
        .map_err(|e| write_error(e.into()))?;
    // Keep the permissions of the file being replaced; a new file gets rw-r--r--, not the
    // temporary file's private mode.
    let perms = std::fs::metadata(path)
        .map(|m| m.permissions())
        .ok()
        .or_else(default_permissions);
    if let Some(perms) = perms {
        let _ = std::fs::set_permissions(tmp.path(), perms);
    }
    tmp.persist(path).map_err(|e| FileError::Replace {
        path: path.to_path_buf(),
        cause: e.error,
    })?;
    Ok(())
}

fn default_permissions() -> Option<std::fs::Permissions> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        Some(std::fs::Permissions::from_mode(0o644))
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// Saves a frame as PNG (tone-mapped) or EXR (linear), atomically. A PNG carries `scene`
/// (its complete TOML, [`embed`]), so the picture reopens as the scene.
pub fn save_image(
    path: &Path,
    width: u32,
    height: u32,
    radiance: &[Vec3],
    exposure: f32,
    scene: Option<&Scene>,
) -> Result<(), FileError> {
    let kind = OutputKind::from_path(path).ok_or_else(|| FileError::UnknownImageType {
        path: path.to_path_buf(),
    })?;
    match kind {
        OutputKind::Png => {
            let bytes = tonemap_bytes(radiance, exposure);
            let text = scene.map(embed::scene_text_for_png);
            write_atomic(path, |w| {
                Ok(embed::encode_png(
                    w,
                    width,
                    height,
                    &bytes,
                    text.as_deref(),
                )?)
            })
        }
        OutputKind::Exr => {
            let mut img = Rgb32FImage::new(width, height);
            for (px, l) in img.pixels_mut().zip(radiance) {
                *px = Rgb(l.to_array());
            }
            write_atomic(path, |w| Ok(img.write_to(w, ImageFormat::OpenExr)?))
        }
    }
}

/// Writes a frame as a PNG (tone-mapped, `scene` embedded) to any writer: standard output.
pub fn write_png(
    out: &mut impl Write,
    width: u32,
    height: u32,
    radiance: &[Vec3],
    exposure: f32,
    scene: Option<&Scene>,
) -> Result<(), EncodeError> {
    let bytes = tonemap_bytes(radiance, exposure);
    let text = scene.map(embed::scene_text_for_png);
    Ok(embed::encode_png(
        out,
        width,
        height,
        &bytes,
        text.as_deref(),
    )?)
}

/// Error of an image against a reference of the same size.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImageError {
    /// Relative RMSE of linear radiance: sqrt(Σ|a − r|² / Σ|r|²) over all pixels and channels.
    pub rel_rmse: f64,
    /// Largest absolute per-channel difference of linear radiance.
    pub max_abs: f64,
    /// PSNR (dB) of the tone-mapped 8-bit sRGB images (exposure 1); infinite when identical.
    pub psnr_db: f64,
}

/// A pixel shows cloud when the clouds change it by more than this fraction of the frame's
/// mean (largest channel) — against the same frame without clouds, or against black in the
/// physical mode, where a frame is the clouds alone.
pub const CLOUD_PIXEL_THRESHOLD: f64 = 1e-3;

/// The pixels where `reference` shows cloud: where it differs from `clear` (the same view
/// without clouds; `None` = black, the physical mode) by more than
/// [`CLOUD_PIXEL_THRESHOLD`] of the reference's mean.
pub fn cloud_mask(reference: &[Vec3], clear: Option<&[Vec3]>) -> Vec<bool> {
    let mean = reference
        .iter()
        .map(|l| f64::from(l.max_element()))
        .sum::<f64>()
        / reference.len().max(1) as f64;
    let threshold = CLOUD_PIXEL_THRESHOLD * mean;
    reference
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let b = clear.map_or(Vec3::ZERO, |c| c[k]);
            f64::from((*r - b).abs().max_element()) > threshold
        })
        .collect()
}

/// Relative RMSE over the pixels where `mask` holds: sqrt(Σ|a − r|² / Σ|r|²) there
/// (0 when the mask is empty).
pub fn masked_rel_rmse(a: &[Vec3], reference: &[Vec3], mask: &[bool]) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for ((x, r), m) in a.iter().zip(reference).zip(mask) {
        if *m {
            num += f64::from((*x - *r).length_squared());
            den += f64::from(r.length_squared());
        }
    }
    if den > 0.0 { (num / den).sqrt() } else { 0.0 }
}

/// The error over the pixels where the reference shows cloud ([`cloud_mask`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CloudError {
    /// Relative RMSE of linear radiance over the cloud pixels.
    pub cloud_rel_rmse: f64,
    /// How many pixels show cloud.
    pub cloud_pixels: usize,
}

/// The error of `a` over the reference's cloud pixels (see [`cloud_mask`] for `clear`).
pub fn compare_clouds(a: &[Vec3], reference: &[Vec3], clear: Option<&[Vec3]>) -> CloudError {
    let mask = cloud_mask(reference, clear);
    CloudError {
        cloud_rel_rmse: masked_rel_rmse(a, reference, &mask),
        cloud_pixels: mask.iter().filter(|m| **m).count(),
    }
}

/// Compares linear radiance images (same size) — see [`ImageError`].
pub fn compare(a: &[Vec3], reference: &[Vec3], exposure: f32) -> ImageError {
    let (mut num, mut den, mut max_abs, mut se8) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (x, r) in a.iter().zip(reference) {
        num += (*x - *r).length_squared() as f64;
        den += r.length_squared() as f64;
        max_abs = max_abs.max((*x - *r).abs().max_element() as f64);
        let (p, q) = (tonemap_pixel(*x, exposure), tonemap_pixel(*r, exposure));
        for c in 0..3 {
            let d = p[c] as f64 - q[c] as f64;
            se8 += d * d;
        }
    }
    let n8 = (reference.len() * 3).max(1) as f64;
    let mse8 = se8 / n8;
    ImageError {
        rel_rmse: if den > 0.0 {
            (num / den).sqrt()
        } else {
            num.sqrt()
        },
        max_abs,
        psnr_db: if mse8 > 0.0 {
            10.0 * (255.0f64 * 255.0 / mse8).log10()
        } else {
            f64::INFINITY
        },
    }
}

/// Saves a frame as a multi-channel EXR, atomically: the composite `R G B`, then its layers
/// `clouds.R G B` (radiance the clouds scatter to the eye), `clouds.T` (their transmittance),
/// `terrain.R G B` and `depth.Z` (distance along the view axis, m; infinite where there is no
/// terrain), all linear float32, with the camera in the header: `worldToCamera` (OpenEXR's
/// convention: row vectors, left-handed, y up, z forward), the vertical field of view, and the
/// complete scene TOML in the text attribute `cloudscape:scene`.
pub fn save_exr_layers(
    path: &Path,
    width: u32,
    height: u32,
    radiance: &[Vec3],
    layers: &crate::render::FrameLayers,
    scene: &Scene,
) -> Result<(), FileError> {
    use exr::prelude::*;
    let (w, h) = (width as usize, height as usize);
    let channel = |name: &str, v: Vec<f32>| AnyChannel::new(name, FlatSamples::F32(v));
    let rgb = |prefix: &str, v: &[Vec3]| {
        [(0, "R"), (1, "G"), (2, "B")].map(|(k, c)| {
            channel(
                &format!("{prefix}{c}"),
                v.iter().map(|p| p.to_array()[k]).collect(),
            )
        })
    };
    let mut channels: Vec<AnyChannel<FlatSamples>> = Vec::new();
    channels.extend(rgb("", radiance));
    channels.extend(rgb("clouds.", &layers.clouds));
    channels.push(channel("clouds.T", layers.clouds_t.clone()));
    channels.extend(rgb("terrain.", &layers.terrain));
    channels.push(channel("depth.Z", layers.depth.clone()));
    let view = crate::camera::View::new(&scene.camera, width, height);
    let (e, r, u, f) = (view.eye, view.right, view.up, view.forward);
    let world_to_camera = [
        r.x,
        u.x,
        f.x,
        0.0, //
        r.y,
        u.y,
        f.y,
        0.0, //
        r.z,
        u.z,
        f.z,
        0.0, //
        -e.dot(r),
        -e.dot(u),
        -e.dot(f),
        1.0,
    ];
    let mut attributes = LayerAttributes {
        software_name: Some(Text::from("cloudscape")),
        world_to_camera: Some(world_to_camera),
        vertical_field_of_view: Some(scene.camera.fov_y_deg as f32),
        ..LayerAttributes::default()
    };
    let text = embed::scene_text_for_png(scene);
    attributes.other.insert(
        Text::from("cloudscape:scene"),
        AttributeValue::Text(Text::new_or_none(text.as_str()).unwrap_or_default()),
    );
    let layer = Layer::new(
        (w, h),
        attributes,
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(channels.into()),
    );
    let image = Image::from_layer(layer);
    write_atomic(path, |out| {
        image
            .write()
            .to_buffered(out)
            .map_err(|e| EncodeError::Io(std::io::Error::other(e.to_string())))
    })
}

/// Reads an EXR written by [`save_image`] back as linear radiance.
pub fn load_exr(path: &Path) -> Result<(u32, u32, Vec<Vec3>), FileError> {
    let img = image::open(path)
        .map_err(|cause| FileError::Read {
            path: path.to_path_buf(),
            cause,
        })?
        .into_rgb32f();
    let (w, h) = img.dimensions();
    Ok((w, h, img.pixels().map(|p| Vec3::from_array(p.0)).collect()))
}

/// Writes text atomically (scene files, JSON).
pub fn save_text(path: &Path, text: &str) -> Result<(), FileError> {
    write_atomic(path, |w| Ok(w.write_all(text.as_bytes())?))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table gives the formula's code: around every bucket start and every code boundary
    /// (±64 ulps, where a table could be off), and on 4 M values spread over [0, 1].
    #[test]
    fn srgb_table_gives_the_exact_codes() {
        let check = |a: f32| {
            if (0.0..=1.0).contains(&a) {
                assert_eq!(srgb_byte(a), srgb_byte_exact(a), "a = {a:e}");
            }
        };
        let near = |a: f32| {
            let bits = a.to_bits() as i64;
            for d in -64..=64i64 {
                check(f32::from_bits((bits + d).max(0) as u32));
            }
        };
        let t = &*SRGB_TABLE;
        for b in 0..SRGB_BUCKETS {
            near(b as f32 / SRGB_BUCKETS as f32);
            if t.next[b].is_finite() {
                near(t.next[b]);
            }
        }
        near(1.0);
        for k in 0..4_000_000u32 {
            check(k as f32 / 4_000_000.0);
        }
    }

    #[test]
    fn tonemap_pixel_is_the_scalar_curve_per_channel() {
        for k in 0..200_000u32 {
            let x = f32::from_bits(0x3000_0000 + k * 7919) * 0.37;
            let l = Vec3::new(x, x * 3.1, f32::from_bits(k.wrapping_mul(2_654_435_761)));
            let scalar = |c: f32| {
                let c = if c.is_finite() { c } else { 0.0 };
                srgb_byte(aces_filmic(c * 1.7))
            };
            assert_eq!(
                tonemap_pixel(l, 1.7),
                [scalar(l.x), scalar(l.y), scalar(l.z)],
                "{l}"
            );
        }
    }

    #[test]
    fn tonemap_bytes_are_the_pixels_in_order() {
        // Not a multiple of the parallel block: the last block is partial.
        let radiance: Vec<Vec3> = (0..10_007)
            .map(|k| {
                Vec3::new(
                    k as f32 * 1e-4,
                    (k % 97) as f32 * 0.03,
                    1.0 / (1 + k) as f32,
                )
            })
            .collect();
        let bytes = tonemap_bytes(&radiance, 1.3);
        assert_eq!(bytes.len(), 3 * radiance.len());
        for (b, l) in bytes.chunks_exact(3).zip(&radiance) {
            assert_eq!(b, tonemap_pixel(*l, 1.3));
        }
    }

    #[test]
    fn tonemap_is_monotone_and_bounded() {
        let mut prev = 0u8;
        for k in 0..200 {
            let v = tonemap_pixel(Vec3::splat(k as f32 * 0.05), 1.0)[0];
            assert!(v >= prev);
            prev = v;
        }
        assert_eq!(tonemap_pixel(Vec3::ZERO, 1.0), [0, 0, 0]);
        assert_eq!(tonemap_pixel(Vec3::splat(1e9), 1.0), [255, 255, 255]);
        assert_eq!(tonemap_pixel(Vec3::splat(f32::NAN), 1.0), [0, 0, 0]);
    }

    /// Cloud pixels are where the reference differs from the clear frame; the error there is
    /// not diluted by the rest of the frame.
    #[test]
    fn cloud_error_counts_only_cloud_pixels() {
        let clear = vec![Vec3::splat(1.0); 1000];
        let mut reference = clear.clone();
        for r in reference.iter_mut().take(10) {
            *r = Vec3::splat(2.0);
        }
        let mut image = reference.clone();
        for x in image.iter_mut().take(10) {
            *x = Vec3::splat(2.2);
        }
        let c = compare_clouds(&image, &reference, Some(&clear));
        assert_eq!(c.cloud_pixels, 10);
        assert!((c.cloud_rel_rmse - 0.1).abs() < 1e-6, "{c:?}");
        let frame = compare(&image, &reference, 1.0).rel_rmse;
        assert!(frame < 0.5 * c.cloud_rel_rmse, "{frame}");
        // On black (the physical mode) every non-zero pixel is cloud.
        assert_eq!(compare_clouds(&image, &reference, None).cloud_pixels, 1000);
    }

    #[test]
    fn compare_measures_relative_error() {
        let r = vec![Vec3::ONE; 4];
        let e = compare(&r, &r, 1.0);
        assert_eq!(e.rel_rmse, 0.0);
        assert!(e.psnr_db.is_infinite());
        let a: Vec<Vec3> = r.iter().map(|v| *v * 1.1).collect();
        let e = compare(&a, &r, 1.0);
        assert!((e.rel_rmse - 0.1).abs() < 1e-6, "{}", e.rel_rmse);
        assert!((e.max_abs - 0.1).abs() < 1e-6);
        assert!(e.psnr_db.is_finite() && e.psnr_db > 20.0);
    }

    #[test]
    fn atomic_write_failure_keeps_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.txt");
        save_text(&p, "old").unwrap();
        let r = write_atomic(&p, |_| Err(std::io::Error::other("disk full").into()));
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "temp file left behind"
        );
    }
}
