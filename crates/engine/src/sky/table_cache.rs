//! An on-disk cache of the atmosphere's tables (transmittance, light scattered more than
//! once), so a fresh process — every CLI render, the viewer's first picture — reads them in a
//! millisecond instead of tabulating them (about 150 ms on two cores).
//!
//! One file per haze, `atmosphere-v{TABLES_VERSION}-{haze bits:016x}.bin`, in the noise
//! textures' cache directory ([`crate::volume::texture_cache::cache_dir`]): the bytes
//! `CSATMOS1`, the version and both tables' texel counts (u32), the haze (f64 bits), the
//! transmittance texels (3 × f64 each), the multiple-scattering moments (18 × f64 each), all
//! little endian, and a CRC-32 of everything before it. A file is used only when all of that
//! matches, every value is finite, the transmittances lie in [0, 1] and the moments' mean
//! radiances are ≥ 0, and a spread of transmittance texels recomputed from the atmosphere
//! equals the stored ones bit for bit (a changed atmosphere model is caught even if
//! [`TABLES_VERSION`] was not raised); anything else is tabulated again and rewritten
//! atomically.

use std::path::{Path, PathBuf};

use glam::DVec3;

use super::AtmosphereTables;
use super::atmosphere::{Atmosphere, TransmittanceTable};
use super::multiple::{Moments, MultipleScatteringTable};

/// Raised whenever the tables' layout or the way they are computed changes.
pub const TABLES_VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"CSATMOS1";
const HEADER_BYTES: usize = 8 + 3 * 4 + 8;
/// Transmittance texels recomputed to check a file: every 997th (17 of them, spread over the
/// table's rows).
const PROBE_STRIDE: usize = 997;

/// The cache file of `haze` in `dir`.
pub fn cache_path(dir: &Path, haze: f64) -> PathBuf {
    dir.join(format!(
        "atmosphere-v{TABLES_VERSION}-{:016x}.bin",
        haze.to_bits()
    ))
}

/// The tables for `haze`: read from the cache directory when a valid copy is there, else
/// tabulated (and stored there, when a directory is set).
pub fn load_or_build(haze: f64) -> AtmosphereTables {
    let Some(dir) = crate::volume::texture_cache::cache_dir() else {
        return AtmosphereTables::new(haze);
    };
    crate::file_cache::read_or_make(
        &cache_path(&dir, haze),
        "atmosphere tables",
        |bytes| decode(bytes, haze),
        || AtmosphereTables::new(haze),
        encode,
    )
}

/// The file bytes of `t`.
pub fn encode(t: &AtmosphereTables) -> Vec<u8> {
    let (tr, ms) = (t.transmittance.texels(), t.multiple.texels());
    let mut out = Vec::with_capacity(HEADER_BYTES + 8 * (3 * tr.len() + 18 * ms.len()) + 4);
    out.extend_from_slice(MAGIC);
    for v in [TABLES_VERSION, tr.len() as u32, ms.len() as u32] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&t.atmosphere.haze.to_bits().to_le_bytes());
    let values = tr
        .iter()
        .flat_map(DVec3::to_array)
        .chain(ms.iter().flat_map(|m| m.m.iter().flat_map(DVec3::to_array)));
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// The tables of a cache file for `haze`, or why it is not one.
pub fn decode(bytes: &[u8], haze: f64) -> Result<AtmosphereTables, String> {
    let (n_tr, n_ms) = (TransmittanceTable::TEXELS, MultipleScatteringTable::TEXELS);
    let expected = HEADER_BYTES + 8 * (3 * n_tr + 18 * n_ms) + 4;
    if bytes.len() != expected {
        return Err(format!("{} bytes, not {expected}", bytes.len()));
    }
    if &bytes[..8] != MAGIC {
        return Err("not a cloudscape atmosphere cache".into());
    }
    let word = |at: usize| u32_of(&bytes[at..at + 4]);
    let long = |at: usize| long_of(&bytes[at..at + 8]);
    let header = [word(8), word(12), word(16)];
    if header != [TABLES_VERSION, n_tr as u32, n_ms as u32] || long(20) != haze.to_bits() {
        return Err(format!("header {header:?} is not these tables'"));
    }
    let body = &bytes[..expected - 4];
    if crc32fast::hash(body) != word(expected - 4) {
        return Err("checksum mismatch".into());
    }
    let values: Vec<f64> = body[HEADER_BYTES..]
        .chunks_exact(8)
        .map(|c| f64::from_bits(long_of(c)))
        .collect();
    if !values.iter().all(|v| v.is_finite()) {
        return Err("a value that is not finite".into());
    }
    let (tr, ms) = values.split_at(3 * n_tr);
    let tr: Vec<DVec3> = tr.chunks_exact(3).map(DVec3::from_slice).collect();
    if !tr
        .iter()
        .all(|v| v.min_element() >= 0.0 && v.max_element() <= 1.0)
    {
        return Err("a transmittance outside [0, 1]".into());
    }
    let ms: Vec<Moments> = ms
        .chunks_exact(18)
        .map(|c| Moments {
            m: std::array::from_fn(|k| DVec3::from_slice(&c[3 * k..])),
        })
        .collect();
    if !ms.iter().all(|m| m.m[0].min_element() >= 0.0) {
        return Err("a negative mean radiance".into());
    }
    let atmosphere = Atmosphere { haze };
    if (0..n_tr)
        .step_by(PROBE_STRIDE)
        .any(|k| TransmittanceTable::texel(&atmosphere, k) != tr[k])
    {
        return Err("texels differ from the atmosphere (another model)".into());
    }
    match (
        TransmittanceTable::from_texels(tr),
        MultipleScatteringTable::from_texels(ms),
    ) {
        (Some(transmittance), Some(multiple)) => Ok(AtmosphereTables {
            atmosphere,
            transmittance,
            multiple,
        }),
        _ => Err("wrong texel counts".into()),
    }
}

/// The little-endian u32 of 4 bytes.
fn u32_of(c: &[u8]) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(c);
    u32::from_le_bytes(b)
}

/// The little-endian u64 of 8 bytes.
fn long_of(c: &[u8]) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(c);
    u64::from_le_bytes(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Why a file was refused.
    fn why(r: Result<AtmosphereTables, String>) -> String {
        match r {
            Err(e) => e,
            Ok(_) => panic!("a faulty file was accepted"),
        }
    }

    /// A file reads back as the same tables (the sky they give is bit-identical), and a wrong
    /// haze, a cut, a flipped bit, a wrong magic and another model's texels with a valid
    /// checksum are each refused.
    #[test]
    fn a_cache_file_round_trips_and_every_fault_is_caught() {
        let t = AtmosphereTables::new(1.0);
        let bytes = encode(&t);
        let Ok(back) = decode(&bytes, 1.0) else {
            panic!("the file was refused")
        };
        assert_eq!(back.transmittance.texels(), t.transmittance.texels());
        assert!(
            back.multiple
                .texels()
                .iter()
                .zip(t.multiple.texels())
                .all(|(a, b)| a.m == b.m)
        );
        let scene = crate::scene::Scene::default();
        let (a, b) = (
            crate::sky::Sky::with_tables(&scene.sun, scene.sky.model, &t),
            crate::sky::Sky::with_tables(&scene.sun, scene.sky.model, &back),
        );
        for dir in [DVec3::Y, DVec3::new(1.0, 0.05, 0.3).normalize()] {
            let d = dir.as_vec3();
            assert_eq!(a.sky_radiance(d), b.sky_radiance(d));
        }
        assert!(why(decode(&bytes, 2.0)).contains("header"));
        why(decode(&bytes[..bytes.len() - 1], 1.0));
        let mut flipped = bytes.clone();
        flipped[HEADER_BYTES + 1000] ^= 1;
        assert!(why(decode(&flipped, 1.0)).contains("checksum"));
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert!(why(decode(&magic, 1.0)).contains("not a cloudscape"));
        // Another model's transmittances (scaled by a half) with a valid checksum: caught by
        // the probes.
        let mut other = bytes.clone();
        for c in other[HEADER_BYTES..HEADER_BYTES + 8 * 3 * TransmittanceTable::TEXELS]
            .chunks_exact_mut(8)
        {
            let v = 0.5 * f64::from_bits(long_of(c));
            c.copy_from_slice(&v.to_bits().to_le_bytes());
        }
        let len = other.len();
        let crc = crc32fast::hash(&other[..len - 4]);
        other[len - 4..].copy_from_slice(&crc.to_le_bytes());
        assert!(why(decode(&other, 1.0)).contains("another model"));
    }
}
