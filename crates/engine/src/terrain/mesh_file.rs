//! The terrain mesh out to other tools: Wavefront OBJ (text, with the common `v x y z r g b`
//! vertex-colour extension) and binary glTF 2.0 (`.glb`: positions, normals, `COLOR_0`,
//! 32-bit indices). Both keep world metres and the scene's axes (Y up, right-handed), which are
//! glTF's own; colours are linear RGB in [0, 1].

use std::io::Write;
use std::path::Path;

use glam::Vec3;

use super::Mesh;

/// The mesh file kinds, chosen by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ text.
    Obj,
    /// Binary glTF 2.0.
    Glb,
}

impl MeshFormat {
    /// The format a file name asks for; `None` for any other extension.
    pub fn from_path(path: &Path) -> Option<MeshFormat> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "obj" => Some(MeshFormat::Obj),
            "glb" => Some(MeshFormat::Glb),
            _ => None,
        }
    }
}

/// Writes `mesh` with one linear RGB colour per vertex as OBJ: `v x y z r g b`, `vn`, and
/// faces `f a//a b//b c//c` (1-based, counter-clockwise seen from above).
pub fn write_obj(out: &mut impl Write, mesh: &Mesh, colors: &[Vec3]) -> std::io::Result<()> {
    writeln!(
        out,
        "# cloudscape terrain: {} vertices, {} triangles; metres, Y up; vertex colours linear RGB",
        mesh.positions.len(),
        mesh.indices.len()
    )?;
    for (p, c) in mesh.positions.iter().zip(colors) {
        writeln!(out, "v {} {} {} {} {} {}", p.x, p.y, p.z, c.x, c.y, c.z)?;
    }
    for n in &mesh.normals {
        writeln!(out, "vn {} {} {}", n.x, n.y, n.z)?;
    }
    for [a, b, c] in &mesh.indices {
        let (a, b, c) = (a + 1, b + 1, c + 1);
        writeln!(out, "f {a}//{a} {b}//{b} {c}//{c}")?;
    }
    Ok(())
}

/// Writes `mesh` with per-vertex linear RGB colours as a binary glTF 2.0 file: one mesh, one
/// node, one buffer holding positions, normals, colours (float32 VEC3) and `u32` indices.
pub fn write_glb(out: &mut impl Write, mesh: &Mesh, colors: &[Vec3]) -> std::io::Result<()> {
    let n = mesh.positions.len();
    let mut bin: Vec<u8> = Vec::with_capacity(n * 36 + mesh.indices.len() * 12);
    for attr in [&mesh.positions[..], &mesh.normals[..], &colors[..n]] {
        for v in attr {
            for c in v.to_array() {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    for tri in &mesh.indices {
        for i in tri {
            bin.extend_from_slice(&i.to_le_bytes());
        }
    }
    let bounds = mesh.bounds();
    let vec3_bytes = n * 12;
    let view = |k: usize, target: u32| {
        serde_json::json!({
            "buffer": 0, "byteOffset": k * vec3_bytes, "byteLength": vec3_bytes, "target": target
        })
    };
    const ARRAY_BUFFER: u32 = 34962;
    const ELEMENT_ARRAY_BUFFER: u32 = 34963;
    const FLOAT: u32 = 5126;
    const UNSIGNED_INT: u32 = 5125;
    let json = serde_json::json!({
        "asset": { "version": "2.0", "generator": "cloudscape" },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0, "name": "terrain" }],
        "meshes": [{
            "name": "terrain",
            "primitives": [{
                "attributes": { "POSITION": 0, "NORMAL": 1, "COLOR_0": 2 },
                "indices": 3,
                "material": 0,
                "mode": 4
            }]
        }],
        "materials": [{
            "name": "terrain",
            "pbrMetallicRoughness": { "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                      "metallicFactor": 0.0, "roughnessFactor": 1.0 }
        }],
        "buffers": [{ "byteLength": bin.len() }],
        "bufferViews": [
            view(0, ARRAY_BUFFER),
            view(1, ARRAY_BUFFER),
            view(2, ARRAY_BUFFER),
            { "buffer": 0, "byteOffset": 3 * vec3_bytes,
              "byteLength": mesh.indices.len() * 12, "target": ELEMENT_ARRAY_BUFFER }
        ],
        "accessors": [
            { "bufferView": 0, "componentType": FLOAT, "count": n, "type": "VEC3",
              "min": bounds.min.to_array(), "max": bounds.max.to_array() },
            { "bufferView": 1, "componentType": FLOAT, "count": n, "type": "VEC3" },
            { "bufferView": 2, "componentType": FLOAT, "count": n, "type": "VEC3" },
            { "bufferView": 3, "componentType": UNSIGNED_INT,
              "count": mesh.indices.len() * 3, "type": "SCALAR" }
        ]
    });
    let mut json = serde_json::to_vec(&json).map_err(std::io::Error::other)?;
    // Chunks are 4-byte aligned: JSON padded with spaces, BIN with zeros.
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let too_big = || std::io::Error::other("the mesh is larger than a glb file can hold (4 GiB)");
    let total = u32::try_from(total).map_err(|_| too_big())?;
    out.write_all(b"glTF")?;
    out.write_all(&2u32.to_le_bytes())?;
    out.write_all(&total.to_le_bytes())?;
    for (kind, chunk) in [(b"JSON", &json), (b"BIN\0", &bin)] {
        let len = u32::try_from(chunk.len()).map_err(|_| too_big())?;
        out.write_all(&len.to_le_bytes())?;
        out.write_all(kind)?;
        out.write_all(chunk)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> (Mesh, Vec<Vec3>) {
        let heights = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let mesh = Mesh::from_heightmap(2, 10.0, &heights);
        let colors = (0..9).map(|k| Vec3::splat(k as f32 / 8.0)).collect();
        (mesh, colors)
    }

    #[test]
    fn obj_lists_every_vertex_normal_and_face() {
        let (mesh, colors) = tiny();
        let mut out = Vec::new();
        write_obj(&mut out, &mesh, &colors).unwrap();
        let text = String::from_utf8(out).unwrap();
        let count = |p: &str| text.lines().filter(|l| l.starts_with(p)).count();
        assert_eq!((count("v "), count("vn "), count("f ")), (9, 9, 8));
        assert!(text.contains("\nv 5 8 5 1 1 1\n"), "{text}");
        assert!(text.contains("\nf 1//1 4//4 2//2\n"), "{text}");
    }

    #[test]
    fn glb_has_the_header_chunks_and_sizes_of_the_spec() {
        let (mesh, colors) = tiny();
        let mut out = Vec::new();
        write_glb(&mut out, &mesh, &colors).unwrap();
        assert_eq!(&out[..4], b"glTF");
        let u32_at = |k: usize| u32::from_le_bytes(out[k..k + 4].try_into().unwrap());
        assert_eq!(u32_at(4), 2);
        assert_eq!(u32_at(8) as usize, out.len());
        let json_len = u32_at(12) as usize;
        assert_eq!(&out[16..20], b"JSON");
        assert_eq!(json_len % 4, 0);
        let json: serde_json::Value = serde_json::from_slice(&out[20..20 + json_len]).unwrap();
        let bin_at = 20 + json_len;
        assert_eq!(&out[bin_at + 4..bin_at + 8], b"BIN\0");
        assert_eq!(u32_at(bin_at) as usize, 9 * 36 + 8 * 12);
        assert_eq!(json["accessors"][0]["count"], 9);
        assert_eq!(json["accessors"][3]["count"], 24);
        assert_eq!(json["accessors"][0]["max"][1], 8.0);
        // The first position is the lattice's corner, the last index the last vertex.
        let bin = &out[bin_at + 8..];
        let f = |k: usize| f32::from_le_bytes(bin[4 * k..4 * k + 4].try_into().unwrap());
        assert_eq!([f(0), f(1), f(2)], [-5.0, 0.0, -5.0]);
        let last = u32::from_le_bytes(bin[bin.len() - 4..].try_into().unwrap());
        assert_eq!(last, mesh.indices[7][2]);
    }
}
