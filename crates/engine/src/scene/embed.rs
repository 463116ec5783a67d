//! A scene carried inside a PNG: every PNG that cloudscape writes holds the complete scene
//! TOML in an `iTXt` chunk (keyword [`PNG_SCENE_KEYWORD`]) placed before the image data, so
//! a render or a screenshot reopens as the exact scene that made it.
//!
//! Reading looks at the chunks before the first `IDAT` only, through the `png` crate with an
//! allocation limit: the pixels are never decoded, and a header that claims a huge image
//! costs nothing.

use std::io::Cursor;
use std::path::Path;

use super::{Scene, scene_to_toml};

/// The `iTXt` keyword of the embedded scene.
pub const PNG_SCENE_KEYWORD: &str = "cloudscape:scene";

/// The eight bytes every PNG file starts with.
pub const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// Bytes the PNG decoder may allocate while reading the chunks before the image data (the
/// scene text is at most [`MAX_SCENE_FILE_BYTES`](super::parse::MAX_SCENE_FILE_BYTES)).
const PNG_METADATA_LIMIT_BYTES: usize = 4 << 20;

/// Whether `bytes` start like a PNG file.
pub fn is_png(bytes: &[u8]) -> bool {
    bytes.starts_with(&PNG_SIGNATURE)
}

/// The scene's TOML as a PNG embeds it: [`scene_to_toml`], with relative file paths
/// (`clouds.grid`, `terrain.heightmap`) made absolute where the file exists, since the picture
/// may be opened from anywhere.
pub fn scene_text_for_png(scene: &Scene) -> String {
    let mut s = scene.clone();
    for path in [&mut s.clouds.grid, &mut s.terrain.heightmap] {
        if !path.is_empty()
            && Path::new(path.as_str()).is_relative()
            && let Ok(abs) = std::fs::canonicalize(path.as_str())
        {
            *path = abs.to_string_lossy().into_owned();
        }
    }
    scene_to_toml(&s)
}

/// Why a PNG holds no scene.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PngSceneError {
    /// The PNG could not be read up to its image data.
    #[error("is not a readable PNG file ({0})")]
    Unreadable(String),
    /// The header claims an image larger than any cloudscape writes.
    #[error(
        "claims {width} × {height} pixels, larger than any image cloudscape writes \
         ({max} × {max}): not a cloudscape render",
        max = super::params::MAX_IMAGE_SIDE
    )]
    TooLarge {
        /// Width in the header (px).
        width: u32,
        /// Height in the header (px).
        height: u32,
    },
    /// A readable PNG without the chunk.
    #[error(
        "is a PNG without an embedded cloudscape scene (renders and screenshots of cloudscape \
         carry one)"
    )]
    NoScene,
    /// The chunk is there but its text cannot be decoded.
    #[error("its embedded scene cannot be decoded ({0})")]
    BadText(String),
}

/// The scene TOML embedded in the PNG whose first bytes are `head` (the whole file, or at
/// least everything before its image data).
pub fn scene_text_from_png(head: &[u8]) -> Result<String, PngSceneError> {
    let limits = png::Limits {
        bytes: PNG_METADATA_LIMIT_BYTES,
    };
    let decoder = png::Decoder::new_with_limits(Cursor::new(head), limits);
    let reader = decoder
        .read_info()
        .map_err(|e| PngSceneError::Unreadable(e.to_string()))?;
    let (w, h) = (reader.info().width, reader.info().height);
    let max = super::params::MAX_IMAGE_SIDE as u32;
    if w > max || h > max {
        return Err(PngSceneError::TooLarge {
            width: w,
            height: h,
        });
    }
    let chunk = reader
        .info()
        .utf8_text
        .iter()
        .find(|c| c.keyword == PNG_SCENE_KEYWORD)
        .ok_or(PngSceneError::NoScene)?;
    let mut chunk = chunk.clone();
    chunk
        .decompress_text_with_limit(super::parse::MAX_SCENE_FILE_BYTES as usize)
        .map_err(|e| PngSceneError::BadText(e.to_string()))?;
    chunk
        .get_text()
        .map_err(|e| PngSceneError::BadText(e.to_string()))
}

/// Encodes 8-bit sRGB `rgb` (row-major, 3 bytes a pixel) as a PNG, with `scene_toml` in its
/// scene chunk when given.
pub fn encode_png(
    out: &mut impl std::io::Write,
    width: u32,
    height: u32,
    rgb: &[u8],
    scene_toml: Option<&str>,
) -> Result<(), png::EncodingError> {
    let mut enc = png::Encoder::new(out, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    if let Some(text) = scene_toml {
        enc.add_itxt_chunk(PNG_SCENE_KEYWORD.to_string(), text.to_string())?;
    }
    let mut w = enc.write_header()?;
    w.write_image_data(rgb)?;
    w.finish()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::scene::parse::parse_scene;

    fn png_with(scene: Option<&str>, w: u32, h: u32) -> Vec<u8> {
        let mut out = Vec::new();
        encode_png(&mut out, w, h, &vec![7u8; (w * h * 3) as usize], scene).unwrap();
        out
    }

    #[test]
    fn embedded_scene_round_trips_exactly() {
        let mut s = Scene::bundled_default();
        s.clouds.density = 0.0123;
        s.camera.yaw_deg = -17.5;
        let bytes = png_with(Some(&scene_text_for_png(&s)), 5, 3);
        assert!(is_png(&bytes));
        let text = scene_text_from_png(&bytes).unwrap();
        assert_eq!(parse_scene(&text, "x.png").unwrap(), s);
        // The pixels are still an ordinary PNG.
        let img = image::load_from_memory(&bytes).unwrap().into_rgb8();
        assert_eq!((img.width(), img.height()), (5, 3));
        assert!(img.pixels().all(|p| p.0 == [7, 7, 7]));
    }

    #[test]
    fn the_scene_precedes_the_image_data() {
        // Only the first part of a long file is read: the chunk must come before IDAT.
        let bytes = png_with(Some("[clouds]\ndensity = 0.02\n"), 64, 64);
        let idat = bytes.windows(4).position(|w| w == b"IDAT").unwrap();
        let text = scene_text_from_png(&bytes[..idat + 4]).unwrap();
        assert!(text.contains("density = 0.02"));
    }

    #[test]
    fn pngs_without_a_scene_or_broken_are_refused() {
        assert_eq!(
            scene_text_from_png(&png_with(None, 2, 2)),
            Err(PngSceneError::NoScene)
        );
        let mut broken = png_with(Some("x = 1"), 2, 2);
        broken.truncate(20);
        assert!(matches!(
            scene_text_from_png(&broken),
            Err(PngSceneError::Unreadable(_))
        ));
    }

    #[test]
    fn a_header_claiming_a_huge_image_is_refused_from_the_header() {
        // 100 000 × 100 000 RGB is 30 GB of pixels; the header alone refuses it, and a
        // 16384² header is still read without decoding a pixel.
        let mut bytes = png_with(Some("[render]\nwidth = 8\n"), 1, 1);
        // IHDR: width and height at bytes 16..24; fix the chunk's CRC after the edit.
        bytes[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        bytes[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let crc = png_crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        assert_eq!(
            scene_text_from_png(&bytes),
            Err(PngSceneError::TooLarge {
                width: 100_000,
                height: 100_000
            })
        );
        bytes[16..20].copy_from_slice(&16_384u32.to_be_bytes());
        bytes[20..24].copy_from_slice(&16_384u32.to_be_bytes());
        let crc = png_crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        let text = scene_text_from_png(&bytes).unwrap();
        assert!(text.contains("width = 8"));
    }

    /// CRC-32 (ISO 3309) as PNG chunks use it; for editing test files.
    pub(crate) fn png_crc32(data: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in data {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
}
