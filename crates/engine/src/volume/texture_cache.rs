//! An on-disk cache of the baked cloud noise textures, so a fresh process (every CLI render,
//! the viewer's first picture) reads them in milliseconds instead of baking them.
//!
//! One file per seed, `noise-v{BAKE_VERSION}-{seed:08x}.bin`: the bytes `CSNOISE1`, the bake
//! version, the seed and both texture sides (u32, little endian), the base and detail texels
//! (f32), and a CRC-32 of everything before it. A file is used only when all of that matches,
//! every texel is in [0, 1], and probe texels recomputed from the noise equal the stored ones;
//! anything else (missing, cut, corrupt, written by another version) is baked again and
//! rewritten atomically. The directory is off unless the program sets one
//! ([`set_cache_dir`](crate::volume::texture_cache::set_cache_dir)); the `cloudscape` binary
//! uses `CLOUDSCAPE_CACHE_DIR`, else `$XDG_CACHE_HOME/cloudscape`, else `~/.cache/cloudscape`.

use std::path::{Path, PathBuf};
use std::sync::RwLock;

use crate::noise3d::Texture3;
use crate::volume::density::{BAKE_VERSION, CloudTextures};

const MAGIC: &[u8; 8] = b"CSNOISE1";
const HEADER_BYTES: usize = 8 + 4 * 4;

static DIR: RwLock<Option<PathBuf>> = RwLock::new(None);

/// Where baked textures are cached (`None`: nowhere, the default).
pub fn set_cache_dir(dir: Option<PathBuf>) {
    if let Ok(mut d) = DIR.write() {
        *d = dir;
    }
}

/// The cache directory, when one is set.
pub fn cache_dir() -> Option<PathBuf> {
    DIR.read().ok().and_then(|d| d.clone())
}

/// The cache file of `seed` in `dir`.
pub fn cache_path(dir: &Path, seed: u32) -> PathBuf {
    dir.join(format!("noise-v{BAKE_VERSION}-{seed:08x}.bin"))
}

/// The textures of `seed`: read from the cache directory when a valid copy is there, else
/// baked (and stored there, when a directory is set).
pub fn load_or_bake(seed: u32) -> CloudTextures {
    let Some(dir) = cache_dir() else {
        return CloudTextures::bake(seed);
    };
    crate::file_cache::read_or_make(
        &cache_path(&dir, seed),
        "noise textures",
        |bytes| decode(bytes, seed).map(|(b, d)| CloudTextures::from_textures(seed, b, d)),
        || CloudTextures::bake(seed),
        encode,
    )
}

/// The file bytes of `t`.
pub fn encode(t: &CloudTextures) -> Vec<u8> {
    let mut out =
        Vec::with_capacity(HEADER_BYTES + 4 * (t.base.data.len() + t.detail.data.len()) + 4);
    out.extend_from_slice(MAGIC);
    for v in [BAKE_VERSION, t.seed, t.base.n as u32, t.detail.n as u32] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in t.base.data.iter().chain(&t.detail.data) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// The base and detail textures of a cache file for `seed`, or why it is not one.
pub fn decode(bytes: &[u8], seed: u32) -> Result<(Texture3, Texture3), String> {
    let [nb, nd] = CloudTextures::SIZES;
    let texels = nb.pow(3) + nd.pow(3);
    let expected = HEADER_BYTES + 4 * texels + 4;
    if bytes.len() != expected {
        return Err(format!("{} bytes, not {expected}", bytes.len()));
    }
    if &bytes[..8] != MAGIC {
        return Err("not a cloudscape noise cache".into());
    }
    let word =
        |at: usize| u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let header = [word(8), word(12), word(16), word(20)];
    if header != [BAKE_VERSION, seed, nb as u32, nd as u32] {
        return Err(format!("header {header:?} is not this bake's"));
    }
    let body = &bytes[..expected - 4];
    if crc32fast::hash(body) != word(expected - 4) {
        return Err("checksum mismatch".into());
    }
    let values: Vec<f32> = body[HEADER_BYTES..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    if !values.iter().all(|v| (0.0..=1.0).contains(v)) {
        return Err("a texel outside [0, 1]".into());
    }
    let (b, d) = values.split_at(nb.pow(3));
    let base = Texture3 {
        n: nb,
        data: b.to_vec(),
    };
    let detail = Texture3 {
        n: nd,
        data: d.to_vec(),
    };
    if !CloudTextures::probes_match(seed, &base, &detail) {
        return Err("texels differ from the noise (another bake)".into());
    }
    Ok((base, detail))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cache_file_round_trips_and_every_fault_is_caught() {
        let t = CloudTextures::bake(7);
        let bytes = encode(&t);
        let (base, detail) = decode(&bytes, 7).unwrap();
        assert!(base.data == t.base.data && detail.data == t.detail.data);
        assert!(decode(&bytes, 8).unwrap_err().contains("header"));
        assert!(decode(&bytes[..bytes.len() - 1], 7).is_err());
        let mut flipped = bytes.clone();
        flipped[HEADER_BYTES + 1000] ^= 1;
        assert!(decode(&flipped, 7).unwrap_err().contains("checksum"));
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert!(decode(&magic, 7).unwrap_err().contains("not a cloudscape"));
        // Another bake's texels with a valid checksum: caught by the probes.
        let mut other = encode(&CloudTextures::bake(7));
        let n = HEADER_BYTES + 4 * t.base.data.len();
        for b in &mut other[HEADER_BYTES..n] {
            *b = 0;
        }
        let len = other.len();
        let crc = crc32fast::hash(&other[..len - 4]);
        other[len - 4..].copy_from_slice(&crc.to_le_bytes());
        assert!(decode(&other, 7).unwrap_err().contains("another bake"));
    }
}
