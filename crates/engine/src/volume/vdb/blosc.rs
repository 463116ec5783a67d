//! Decompression of Blosc 1 chunks, the codec OpenVDB writes by default.
//!
//! The Rust crates for Blosc bind the C library; this decoder reads the chunk format itself
//! (a 16-byte header, one offset per block, each block optionally split into one stream per
//! byte of the element and byte-shuffled) and hands each stream to a pure-Rust codec: LZ4
//! (`lz4_flex`, what OpenVDB uses) or zlib (`flate2`). Every size comes from the header and is
//! checked against the size the caller expects and the bytes present, so a corrupt chunk is an
//! error and never a large allocation.

/// Bit 0 of the flags: the block's bytes are shuffled (all first bytes, then all second bytes…).
const BYTE_SHUFFLE: u8 = 0x1;
/// Bit 1: the data follow the header uncompressed.
const MEMCPYED: u8 = 0x2;
/// Bit 2: bit shuffle, which OpenVDB never writes.
const BIT_SHUFFLE: u8 = 0x4;
/// Bit 4: the blocks are not split into one stream per element byte.
const NO_SPLIT: u8 = 0x10;
/// Splitting needs elements of at most this many bytes…
const MAX_SPLITS: usize = 16;
/// …and at least this many elements per block.
const MIN_SPLIT_ELEMENTS: usize = 128;
const HEADER: usize = 16;

/// Decompresses one Blosc chunk that must hold exactly `expected` bytes.
pub fn decompress(chunk: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    if chunk.len() < HEADER {
        return Err(format!(
            "blosc chunk of {} bytes is shorter than its header",
            chunk.len()
        ));
    }
    let word = |at: usize| {
        u32::from_le_bytes([chunk[at], chunk[at + 1], chunk[at + 2], chunk[at + 3]]) as usize
    };
    let (version, flags, typesize) = (chunk[0], chunk[2], usize::from(chunk[3]).max(1));
    let (nbytes, blocksize, cbytes) = (word(4), word(8), word(12));
    if version == 0 || version > 4 {
        return Err(format!("blosc format version {version} is not Blosc 1"));
    }
    if nbytes != expected {
        return Err(format!(
            "blosc chunk holds {nbytes} bytes where {expected} were expected"
        ));
    }
    if cbytes > chunk.len() || cbytes < HEADER {
        return Err(format!(
            "blosc chunk says {cbytes} compressed bytes but {} are present",
            chunk.len()
        ));
    }
    let chunk = &chunk[..cbytes];
    if flags & MEMCPYED != 0 {
        let data = chunk
            .get(HEADER..HEADER + nbytes)
            .ok_or("uncompressed blosc chunk is truncated")?;
        return Ok(data.to_vec());
    }
    if flags & BIT_SHUFFLE != 0 {
        return Err("blosc bit shuffle is not supported (OpenVDB writes byte shuffle)".into());
    }
    if nbytes == 0 {
        return Ok(Vec::new());
    }
    if blocksize == 0 || blocksize > nbytes {
        return Err(format!(
            "blosc block size {blocksize} is not in 1..={nbytes}"
        ));
    }
    let nblocks = nbytes.div_ceil(blocksize);
    let starts_end = HEADER + 4 * nblocks;
    if starts_end > chunk.len() {
        return Err(format!(
            "blosc chunk is too short for its {nblocks} block offsets"
        ));
    }
    let codec = Codec::from_flags(flags)?;
    let shuffled = flags & BYTE_SHUFFLE != 0 && typesize > 1;
    let mut out = vec![0u8; nbytes];
    let mut scratch = vec![0u8; blocksize];
    for (b, block_out) in out.chunks_mut(blocksize).enumerate() {
        let start = word(HEADER + 4 * b);
        if start < starts_end || start > chunk.len() {
            return Err(format!("blosc block {b} starts outside the chunk"));
        }
        let bsize = block_out.len();
        let leftover = bsize != blocksize;
        let splits = if flags & NO_SPLIT == 0
            && !leftover
            && typesize <= MAX_SPLITS
            && blocksize / typesize >= MIN_SPLIT_ELEMENTS
        {
            typesize
        } else {
            1
        };
        let stream_len = bsize / splits;
        let dest = if shuffled {
            &mut scratch[..bsize]
        } else {
            &mut *block_out
        };
        let mut at = start;
        for s in 0..splits {
            let len_bytes = chunk
                .get(at..at + 4)
                .ok_or_else(|| format!("blosc block {b} is truncated"))?;
            let csize =
                i32::from_le_bytes([len_bytes[0], len_bytes[1], len_bytes[2], len_bytes[3]]);
            at += 4;
            let csize = usize::try_from(csize)
                .map_err(|_| format!("blosc block {b} has a negative stream size"))?;
            let src = chunk
                .get(at..at + csize)
                .ok_or_else(|| format!("blosc block {b} is truncated"))?;
            at += csize;
            let target = &mut dest[s * stream_len..(s + 1) * stream_len];
            if csize == stream_len {
                target.copy_from_slice(src);
            } else {
                codec
                    .decompress(src, target)
                    .map_err(|e| format!("blosc block {b}: {e}"))?;
            }
        }
        if shuffled {
            unshuffle(&scratch[..bsize], typesize, block_out);
        }
    }
    Ok(out)
}

/// Undoes the byte shuffle: `shuffled` holds byte 0 of every element, then byte 1, …; the
/// bytes past the last whole element are stored as they are.
fn unshuffle(shuffled: &[u8], typesize: usize, out: &mut [u8]) {
    let elements = shuffled.len() / typesize;
    for j in 0..typesize {
        for i in 0..elements {
            out[i * typesize + j] = shuffled[j * elements + i];
        }
    }
    let whole = elements * typesize;
    out[whole..].copy_from_slice(&shuffled[whole..]);
}

/// The compressor named in bits 5–7 of the flags.
#[derive(Clone, Copy)]
enum Codec {
    Lz4,
    Zlib,
}

impl Codec {
    fn from_flags(flags: u8) -> Result<Codec, String> {
        match flags >> 5 {
            1 => Ok(Codec::Lz4),
            3 => Ok(Codec::Zlib),
            0 => Err("blosc codec blosclz is not supported (OpenVDB writes lz4)".into()),
            2 => Err("blosc codec snappy is not supported (OpenVDB writes lz4)".into()),
            4 => Err("blosc codec zstd is not supported (OpenVDB writes lz4)".into()),
            c => Err(format!("blosc codec {c} is unknown")),
        }
    }

    /// Decompresses `src` so that it fills `out` exactly.
    fn decompress(self, src: &[u8], out: &mut [u8]) -> Result<(), String> {
        let n = match self {
            Codec::Lz4 => {
                lz4_flex::block::decompress_into(src, out).map_err(|e| format!("lz4: {e}"))?
            }
            Codec::Zlib => inflate_into(src, out)?,
        };
        if n == out.len() {
            Ok(())
        } else {
            Err(format!("stream decodes to {n} bytes, not {}", out.len()))
        }
    }
}

/// Inflates a zlib stream into `out`, which it must fill exactly; returns the bytes written.
pub fn inflate_into(src: &[u8], out: &mut [u8]) -> Result<usize, String> {
    let mut z = flate2::Decompress::new(true);
    match z.decompress(src, out, flate2::FlushDecompress::Finish) {
        Ok(flate2::Status::StreamEnd) => Ok(z.total_out() as usize),
        Ok(_) => Err(format!(
            "zlib stream does not end within {} bytes",
            out.len()
        )),
        Err(e) => Err(format!("zlib: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chunk by hand: one block of `typesize`-byte elements, split and shuffled, each stream
    /// stored raw (a stream whose size equals its decoded size is a copy).
    fn raw_split_chunk(data: &[u8], typesize: usize) -> Vec<u8> {
        let n = data.len();
        let elements = n / typesize;
        let mut shuffled = vec![0u8; n];
        for j in 0..typesize {
            for i in 0..elements {
                shuffled[j * elements + i] = data[i * typesize + j];
            }
        }
        let mut c = vec![2, 1, BYTE_SHUFFLE | (1 << 5), typesize as u8];
        for v in [n as u32, n as u32, 0] {
            c.extend_from_slice(&v.to_le_bytes());
        }
        c.extend_from_slice(&20u32.to_le_bytes());
        for s in shuffled.chunks(elements) {
            c.extend_from_slice(&(s.len() as i32).to_le_bytes());
            c.extend_from_slice(s);
        }
        let len = c.len() as u32;
        c[12..16].copy_from_slice(&len.to_le_bytes());
        c
    }

    #[test]
    fn shuffled_split_block_round_trips() {
        let data: Vec<u8> = (0..512u32)
            .flat_map(|v| (v as f32 * 0.25).to_le_bytes())
            .collect();
        let c = raw_split_chunk(&data, 4);
        assert_eq!(decompress(&c, data.len()).unwrap(), data);
    }

    #[test]
    fn lz4_streams_decode() {
        let data: Vec<u8> = (0..2048u32).map(|v| (v % 7) as u8).collect();
        let packed = lz4_flex::block::compress(&data);
        let mut c = vec![2, 1, 1 << 5, 1];
        for v in [data.len() as u32, data.len() as u32, 0, 20] {
            c.extend_from_slice(&v.to_le_bytes());
        }
        c.extend_from_slice(&(packed.len() as i32).to_le_bytes());
        c.extend_from_slice(&packed);
        let len = c.len() as u32;
        c[12..16].copy_from_slice(&len.to_le_bytes());
        assert_eq!(decompress(&c, data.len()).unwrap(), data);
    }

    #[test]
    fn corrupt_chunks_are_errors() {
        let data: Vec<u8> = (0..512u32).flat_map(u32::to_le_bytes).collect();
        let good = raw_split_chunk(&data, 4);
        assert!(
            decompress(&good, data.len() + 4)
                .unwrap_err()
                .contains("expected")
        );
        assert!(
            decompress(&good[..10], data.len())
                .unwrap_err()
                .contains("header")
        );
        assert!(decompress(&good[..good.len() - 1], data.len()).is_err());
        let mut bad = good.clone();
        bad[8..12].copy_from_slice(&0u32.to_le_bytes());
        assert!(
            decompress(&bad, data.len())
                .unwrap_err()
                .contains("block size")
        );
        let mut bad = good.clone();
        bad[16..20].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(
            decompress(&bad, data.len())
                .unwrap_err()
                .contains("outside")
        );
        let mut bad = good;
        bad[2] = BIT_SHUFFLE | (1 << 5);
        assert!(
            decompress(&bad, data.len())
                .unwrap_err()
                .contains("bit shuffle")
        );
    }
}
