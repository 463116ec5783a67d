//! Our software rasterizer: perspective projection, clipping, a Z-buffer, a top-left-style fill
//! rule on fixed-point edge functions, and Gouraud (per-vertex colour) interpolation.
//!
//! Pipeline: vertices → clip space (x, y, w) → triangles clipped against the near plane and a
//! guard band (a triangle partly behind the camera is clipped, never dropped) → snapped to
//! 1/256-pixel fixed point → binned into row bands → each band rasterized in parallel (rayon,
//! disjoint `&mut` rows, no `unsafe`).
//!
//! Fill rule: a pixel centre exactly on an edge belongs to the triangle only if that edge is
//! "owned" (`dy < 0`, or `dy == 0 && dx > 0` in the triangle's positive orientation). A shared
//! edge is traversed in opposite directions by its two triangles, so exactly one owns it: no
//! cracks and no pixel drawn twice. Edge functions are exact `i64` arithmetic.
//!
//! Output: a visibility buffer — per pixel the mesh triangle drawn there and the
//! perspective-correct weights of its three vertices — which
//! [`resolve`](crate::raster::resolve) turns into Gouraud colours from per-vertex colours. The
//! raster depends only on the camera and the mesh, so a frame whose vertex colours changed (the
//! clouds' shadows moved) but whose camera did not reuses it and only resolves.
//!
//! Depth: the buffer holds `1 / w` (w = view depth in metres), which interpolates linearly in
//! screen space; larger is nearer, 0 is empty. Ties keep the earlier triangle (deterministic).

mod clip;
mod edges;

pub use edges::{
    EDGE_DEPTH_RATIO, EDGE_SAMPLES, EdgeSamples, SAMPLE_GRID, VisibilitySample,
    is_edge_in_depth_layer,
};

use clip::{CLIP_PLANES, ClipVertex, FRUSTUM, Polygon, clip_polygon, inside_clip_planes};
use glam::Vec3;
use rayon::prelude::*;

use crate::camera::View;

/// Near clipping plane: view depth in metres.
pub const NEAR_M: f32 = 0.5;
/// Guard band: triangles are clipped to |x|, |y| ≤ GUARD · w, keeping fixed-point coordinates
/// small; outside the real frustum (|x|, |y| ≤ w) nothing is visible anyway.
const GUARD: f32 = 2.0;
/// Sub-pixel precision: 8 bits.
const SUBPIXEL: f32 = 256.0;
const SUB: i64 = 256;
/// Rows per band of the parallel raster.
const BAND_ROWS: usize = 16;
/// Mesh triangles per parallel task of triangle setup (clipped into fewer than 2^16 screen
/// triangles: a bin stores an index in the chunk in 16 bits).
const SETUP_CHUNK: usize = 4096;

/// A triangle ready to rasterize: fixed-point screen positions, 1/w, vertex weights / w, and
/// the mesh triangle it belongs to.
#[derive(Clone, Copy, Debug)]
struct ScreenTriangle {
    x: [i64; 3],
    y: [i64; 3],
    inv_w: [f32; 3],
    bary_over_w: [Vec3; 3],
    tri: u32,
    /// Pixel rows whose centre the bounding box covers (inclusive), clamped to the image;
    /// `row_min > row_max` when it covers none.
    row_min: usize,
    row_max: usize,
    /// Pixel rows with a sub-sample row of the edge pass in the bounding box (the same way);
    /// empty unless the raster keeps sub-samples.
    sample_row_min: usize,
    sample_row_max: usize,
}

impl ScreenTriangle {
    /// The rows of the bands it is binned into: both ranges.
    fn bin_rows(&self) -> (usize, usize) {
        match (
            self.row_min <= self.row_max,
            self.sample_row_min <= self.sample_row_max,
        ) {
            (true, true) => (
                self.row_min.min(self.sample_row_min),
                self.row_max.max(self.sample_row_max),
            ),
            (false, true) => (self.sample_row_min, self.sample_row_max),
            _ => (self.row_min, self.row_max),
        }
    }
}

/// Marks a pixel of the visibility buffer where no triangle was drawn.
pub const NO_TRIANGLE: u32 = u32::MAX;

/// The visibility buffer, row-major, row 0 on top.
pub struct VisibilityTarget<'a> {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Index of the mesh triangle drawn; [`NO_TRIANGLE`] where none.
    pub triangle: &'a mut [u32],
    /// Perspective-correct weights of the triangle's three vertices (summing to 1).
    pub weights: &'a mut [Vec3],
    /// 1 / view depth; 0 where nothing was drawn.
    pub inv_depth: &'a mut [f32],
}

/// The frame's colour and depth buffers, row-major, row 0 on top.
pub struct RasterTarget<'a> {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Linear radiance per pixel, row 0 on top.
    pub color: &'a mut [Vec3],
    /// 1 / view depth; 0 where nothing was drawn.
    pub inv_depth: &'a mut [f32],
}

/// What one raster pass did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RasterStats {
    /// Triangles (after clipping, counting the pieces) sent to the pixel loop.
    pub triangles_drawn: u64,
    /// Pixels written (depth test passed).
    pub fragments: u64,
}

/// A vertex on screen.
#[derive(Clone, Copy, Debug)]
struct Projected {
    /// Fixed-point screen position (`SUBPIXEL` units per pixel).
    x: i64,
    y: i64,
    /// `1 / w`, w the view depth.
    inv_w: f32,
    /// The vertex weights over the mesh triangle, divided by w.
    bary_over_w: Vec3,
}

impl Projected {
    const ZERO: Projected = Projected {
        x: 0,
        y: 0,
        inv_w: 0.0,
        bary_over_w: Vec3::ZERO,
    };
}

fn to_screen(view: &View, v: &ClipVertex) -> Projected {
    let (sx, sy) = view.screen_from_clip(v.clip);
    let inv_w = 1.0 / v.clip.z;
    Projected {
        x: (sx * SUBPIXEL).round() as i64,
        y: (sy * SUBPIXEL).round() as i64,
        inv_w,
        bary_over_w: v.bary * inv_w,
    }
}

/// Clips and projects one triangle (not trivially outside the frustum) into zero or more
/// screen triangles.
fn setup_triangle(
    view: &View,
    tri: [ClipVertex; 3],
    projected: Option<[Projected; 3]>,
    tri_index: u32,
    subsamples: bool,
    out: &mut Vec<ScreenTriangle>,
) {
    let (width, height) = (view.width as i64, view.height as i64);
    if let Some(mut p) = projected {
        // Inside every clip plane: the vertices' projections, computed once per vertex (their
        // weights are the unit vectors).
        for (k, v) in p.iter_mut().enumerate() {
            v.bary_over_w = Vec3::AXES[k] * v.inv_w;
        }
        emit_fan(&p, width, height, tri_index, subsamples, out);
        return;
    }
    // No allocation per triangle: the polygon lives on the stack.
    let mut poly = Polygon::from_triangle(tri);
    let mut tmp = Polygon::default();
    for plane in CLIP_PLANES {
        clip_polygon(poly.as_slice(), plane, &mut tmp);
        std::mem::swap(&mut poly, &mut tmp);
        if poly.len < 3 {
            return;
        }
    }
    let mut s = [Projected::ZERO; Polygon::CAPACITY];
    for (dst, v) in s.iter_mut().zip(poly.as_slice()) {
        *dst = to_screen(view, v);
    }
    emit_fan(&s[..poly.len], width, height, tri_index, subsamples, out);
}

/// Splits a projected convex polygon into a fan of screen triangles, keeping those whose
/// bounding box contains at least one pixel centre (or, with `subsamples`, one sub-sample of
/// the edge pass).
fn emit_fan(
    s: &[Projected],
    width: i64,
    height: i64,
    tri: u32,
    subsamples: bool,
    out: &mut Vec<ScreenTriangle>,
) {
    for k in 1..s.len() - 1 {
        let v = [s[0], s[k], s[k + 1]];
        let ys = per_vertex(|k| v[k].y);
        let xs = per_vertex(|k| v[k].x);
        let (ymin, ymax) = (ys[0].min(ys[1]).min(ys[2]), ys[0].max(ys[1]).max(ys[2]));
        let (xmin, xmax) = (xs[0].min(xs[1]).min(xs[2]), xs[0].max(xs[1]).max(xs[2]));
        // Rows (columns) whose centre j + 0.5 lies in [ymin, ymax] ([xmin, xmax]).
        let row_min = ((ymin - SUB / 2 + SUB - 1).div_euclid(SUB)).max(0);
        let row_max = ((ymax - SUB / 2).div_euclid(SUB)).min(height - 1);
        let col_min = ((xmin - SUB / 2 + SUB - 1).div_euclid(SUB)).max(0);
        let col_max = ((xmax - SUB / 2).div_euclid(SUB)).min(width - 1);
        let centres = row_min <= row_max && col_min <= col_max;
        let (mut sample_row_min, mut sample_row_max) = (1, 0);
        if subsamples {
            let rows = edges::sample_pixel_range(ymin, ymax, height);
            let cols = edges::sample_pixel_range(xmin, xmax, width);
            if let (Some(r), Some(_)) = (rows, cols) {
                (sample_row_min, sample_row_max) = r;
            }
        }
        if !centres && sample_row_min > sample_row_max {
            continue;
        }
        let (row_min, row_max) = if centres {
            (row_min as usize, row_max as usize)
        } else {
            (1, 0)
        };
        out.push(ScreenTriangle {
            x: xs,
            y: ys,
            inv_w: per_vertex(|k| v[k].inv_w),
            bary_over_w: per_vertex(|k| v[k].bary_over_w),
            tri,
            row_min,
            row_max,
            sample_row_min,
            sample_row_max,
        });
    }
}

/// `[f(0), f(1), f(2)]`, one value per vertex (or edge) of a triangle, always inlined:
/// `[T; 3]::map` was left here as a call whose result the caller read back through the stack
/// (a load waiting on a store it could not be forwarded from: a tenth of the raster's samples
/// on one instruction).
#[inline(always)]
fn per_vertex<T>(mut f: impl FnMut(usize) -> T) -> [T; 3] {
    [f(0), f(1), f(2)]
}

#[inline]
fn owned(dx: i64, dy: i64) -> bool {
    dy < 0 || (dy == 0 && dx > 0)
}

/// Rasterizes one triangle into the rows `[band_row0, band_row0 + rows)`.
fn raster_into_band(
    t: &ScreenTriangle,
    width: usize,
    band_row0: usize,
    out: BandTarget<'_>,
) -> u64 {
    let BandTarget {
        triangle,
        weights,
        inv_depth: depth,
    } = out;
    let rows = depth.len() / width;
    let (mut x, mut y, mut iw, mut cw) = (t.x, t.y, t.inv_w, t.bary_over_w);
    let edge = |x: &[i64; 3], y: &[i64; 3], a: usize, b: usize, px: i64, py: i64| {
        (x[b] - x[a]) * (py - y[a]) - (y[b] - y[a]) * (px - x[a])
    };
    let mut area = edge(&x, &y, 0, 1, x[2], y[2]);
    if area == 0 {
        return 0;
    }
    if area < 0 {
        x.swap(1, 2);
        y.swap(1, 2);
        iw.swap(1, 2);
        cw.swap(1, 2);
        area = -area;
    }
    let inv_area = 1.0 / area as f64;
    let xmin = *x.iter().min().unwrap_or(&0);
    let xmax = *x.iter().max().unwrap_or(&0);
    let col_min = ((xmin - SUB / 2 + SUB - 1).div_euclid(SUB)).max(0) as usize;
    let col_max_i = ((xmax - SUB / 2).div_euclid(SUB)).min(width as i64 - 1);
    if col_max_i < col_min as i64 {
        return 0;
    }
    let col_max = col_max_i as usize;
    let r0 = t.row_min.max(band_row0);
    let r1 = t.row_max.min(band_row0 + rows - 1);
    if r0 > r1 {
        return 0;
    }
    // Edge k is opposite vertex k: e0 = edge(1→2), e1 = edge(2→0), e2 = edge(0→1).
    let pairs = [(1usize, 2usize), (2, 0), (0, 1)];
    let bias = per_vertex(|k| {
        let (a, b) = pairs[k];
        if owned(x[b] - x[a], y[b] - y[a]) {
            0
        } else {
            -1
        }
    });
    let step_x = per_vertex(|k| {
        let (a, b) = pairs[k];
        -(y[b] - y[a]) * SUB
    });
    let step_y = per_vertex(|k| {
        let (a, b) = pairs[k];
        (x[b] - x[a]) * SUB
    });
    let px0 = col_min as i64 * SUB + SUB / 2;
    let py0 = r0 as i64 * SUB + SUB / 2;
    let mut row_e = per_vertex(|k| edge(&x, &y, pairs[k].0, pairs[k].1, px0, py0));
    let mut written = 0;
    for row in r0..=r1 {
        let mut e = row_e;
        let base = (row - band_row0) * width;
        for col in col_min..=col_max {
            if e[0] + bias[0] >= 0 && e[1] + bias[1] >= 0 && e[2] + bias[2] >= 0 {
                let l0 = (e[0] as f64 * inv_area) as f32;
                let l1 = (e[1] as f64 * inv_area) as f32;
                let l2 = 1.0 - l0 - l1;
                let inv_w = l0 * iw[0] + l1 * iw[1] + l2 * iw[2];
                let idx = base + col;
                if inv_w > depth[idx] {
                    depth[idx] = inv_w;
                    triangle[idx] = t.tri;
                    weights[idx] = (cw[0] * l0 + cw[1] * l1 + cw[2] * l2) / inv_w;
                    written += 1;
                }
            }
            for k in 0..3 {
                e[k] += step_x[k];
            }
        }
        for k in 0..3 {
            row_e[k] += step_y[k];
        }
    }
    written
}

/// What triangle setup needs of a vertex, computed once per vertex.
struct VertexSetup {
    clip: Vec3,
    finite: bool,
    /// Bit k set: outside plane k of `FRUSTUM`.
    outside: u8,
    /// Its projection, when inside every clipping plane.
    projected: Option<Projected>,
}

/// One band's rows of the visibility buffer.
struct BandTarget<'a> {
    triangle: &'a mut [u32],
    weights: &'a mut [Vec3],
    inv_depth: &'a mut [f32],
}

/// Draws an indexed triangle mesh into a visibility buffer (which triangle, which vertex
/// weights, which depth per pixel). The target is cleared first (`NO_TRIANGLE` and zero depth),
/// band by band as it is drawn, so a buffer can be reused as it is. The weights of a pixel no
/// triangle covers are left as they were: nothing reads them ([`resolve`] skips the pixel).
pub fn rasterize_visibility(
    view: &View,
    positions: &[Vec3],
    indices: &[[u32; 3]],
    target: VisibilityTarget<'_>,
) -> RasterStats {
    rasterize_visibility_inner(view, positions, indices, target, false, false).0
}

/// [`rasterize_visibility`], and then the 4 × 4 sub-samples of the pixels on the terrain's
/// geometric edges (see [`EdgeSamples`]): the visibility a raster at 4 × the width and height
/// would give there, from the same triangles.
pub fn rasterize_visibility_antialiased(
    view: &View,
    positions: &[Vec3],
    indices: &[[u32; 3]],
    target: VisibilityTarget<'_>,
) -> (RasterStats, EdgeSamples) {
    let (stats, edges) = rasterize_visibility_inner(view, positions, indices, target, true, false);
    (stats, edges.unwrap_or_default())
}

/// [`rasterize_visibility`] (with `antialias`, [`rasterize_visibility_antialiased`]) of a
/// surface the eye sees only from its front: with `cull_back_faces` a triangle whose front
/// (counter-clockwise seen from +Y for the terrain) faces away from the eye is not drawn. That
/// holds for ground that surrounds the eye and lies below it — the far side of every hill is
/// hidden by its near side — and it halves the far terrain's overdraw near the horizon.
pub fn rasterize_surface(
    view: &View,
    positions: &[Vec3],
    indices: &[[u32; 3]],
    target: VisibilityTarget<'_>,
    antialias: bool,
    cull_back_faces: bool,
) -> (RasterStats, EdgeSamples) {
    let (stats, edges) =
        rasterize_visibility_inner(view, positions, indices, target, antialias, cull_back_faces);
    (stats, edges.unwrap_or_default())
}

fn rasterize_visibility_inner(
    view: &View,
    positions: &[Vec3],
    indices: &[[u32; 3]],
    target: VisibilityTarget<'_>,
    antialias: bool,
    cull_back_faces: bool,
) -> (RasterStats, Option<EdgeSamples>) {
    // Per vertex, once: clip coordinates, the frustum planes it is outside of (bit k: plane
    // k of `FRUSTUM`), and its projection when it is inside every clipping plane.
    let vertices: Vec<VertexSetup> = positions
        .par_iter()
        .map(|p| {
            let clip = view.clip_from_view(view.to_view(*p));
            let v = ClipVertex {
                clip,
                bary: Vec3::ZERO,
            };
            let finite = clip.is_finite();
            let outside = FRUSTUM
                .iter()
                .enumerate()
                .fold(0u8, |m, (k, pl)| m | (u8::from(pl.dist(clip) < 0.0) << k));
            VertexSetup {
                clip,
                finite,
                outside,
                projected: (finite && inside_clip_planes(&v)).then(|| to_screen(view, &v)),
            }
        })
        .collect();
    let width = target.width;
    let bands = target.height.div_ceil(BAND_ROWS);
    // Screen triangles per chunk of mesh triangles, kept per chunk (no concatenation), and
    // binned per chunk: `bins[band]` lists, in mesh order, the chunk's triangles that touch the
    // band (a chunk of 4096 triangles clips into fewer than 2^16).
    let chunks: Vec<(Vec<ScreenTriangle>, Vec<Vec<u16>>)> = indices
        .par_chunks(SETUP_CHUNK)
        .enumerate()
        .map(|(c, chunk)| {
            let mut out = Vec::with_capacity(chunk.len() + chunk.len() / 8);
            for (k, tri) in chunk.iter().enumerate() {
                let v = per_vertex(|k| &vertices[tri[k] as usize]);
                // Skipped: a non-finite vertex, or all three outside one frustum plane.
                if !(v[0].finite && v[1].finite && v[2].finite)
                    || v[0].outside & v[1].outside & v[2].outside != 0
                {
                    continue;
                }
                if cull_back_faces {
                    let [a, b, d] = tri.map(|i| positions[i as usize]);
                    if (b - a).cross(d - a).dot(view.eye - a) < 0.0 {
                        continue;
                    }
                }
                let pre = match (v[0].projected, v[1].projected, v[2].projected) {
                    (Some(a), Some(b), Some(d)) => Some([a, b, d]),
                    _ => None,
                };
                let clip = per_vertex(|a| ClipVertex {
                    clip: v[a].clip,
                    bary: Vec3::AXES[a],
                });
                setup_triangle(
                    view,
                    clip,
                    pre,
                    (c * SETUP_CHUNK + k) as u32,
                    antialias,
                    &mut out,
                );
            }
            let mut bins: Vec<Vec<u16>> = vec![Vec::new(); bands];
            for (k, t) in out.iter().enumerate() {
                let (row_min, row_max) = t.bin_rows();
                for bin in bins
                    .iter_mut()
                    .take(row_max / BAND_ROWS + 1)
                    .skip(row_min / BAND_ROWS)
                {
                    bin.push(k as u16);
                }
            }
            (out, bins)
        })
        .collect();
    // Each band clears its rows, then draws its triangles chunk by chunk in mesh order (the
    // order decides equal depths, so the picture is the same on any thread count).
    let fragments: u64 = target
        .triangle
        .par_chunks_mut(BAND_ROWS * width)
        .zip(target.weights.par_chunks_mut(BAND_ROWS * width))
        .zip(target.inv_depth.par_chunks_mut(BAND_ROWS * width))
        .enumerate()
        .map(|(band, ((triangle, weights), inv_depth))| {
            triangle.fill(NO_TRIANGLE);
            inv_depth.fill(0.0);
            let mut written = 0;
            for (screen, bins) in &chunks {
                for &k in &bins[band] {
                    written += raster_into_band(
                        &screen[k as usize],
                        width,
                        band * BAND_ROWS,
                        BandTarget {
                            triangle: &mut *triangle,
                            weights: &mut *weights,
                            inv_depth: &mut *inv_depth,
                        },
                    );
                }
            }
            written
        })
        .sum();
    let stats = RasterStats {
        triangles_drawn: chunks.iter().map(|c| c.0.len() as u64).sum(),
        fragments,
    };
    let edges = antialias.then(|| {
        let mut edges = edges::find_edges(
            target.width,
            target.height,
            target.triangle,
            target.inv_depth,
        );
        edges::raster_samples(&chunks, target.width, BAND_ROWS, &mut edges);
        edges
    });
    (stats, edges)
}

/// Gouraud colours from a visibility buffer: `Σ_k w_k · colour(vertex_k)` where a triangle was
/// drawn; other pixels are left as they are.
pub fn resolve(
    indices: &[[u32; 3]],
    vertex_colors: &[Vec3],
    triangle: &[u32],
    weights: &[Vec3],
    color: &mut [Vec3],
) {
    color
        .par_chunks_mut(4096)
        .zip(triangle.par_chunks(4096))
        .zip(weights.par_chunks(4096))
        .for_each(|((color, triangle), weights)| {
            for ((c, &t), w) in color.iter_mut().zip(triangle).zip(weights) {
                if let Some(tri) = indices.get(t as usize) {
                    let [a, b, d] = per_vertex(|k| vertex_colors[tri[k] as usize]);
                    *c = a * w.x + b * w.y + d * w.z;
                }
            }
        });
}

/// Draws an indexed triangle mesh with per-vertex colours into the target: the visibility
/// buffer, then [`resolve`].
pub fn rasterize(
    view: &View,
    positions: &[Vec3],
    vertex_colors: &[Vec3],
    indices: &[[u32; 3]],
    target: RasterTarget<'_>,
) -> RasterStats {
    let n = target.width * target.height;
    let mut triangle = vec![NO_TRIANGLE; n];
    let mut weights = vec![Vec3::ZERO; n];
    let stats = rasterize_visibility(
        view,
        positions,
        indices,
        VisibilityTarget {
            width: target.width,
            height: target.height,
            triangle: &mut triangle,
            weights: &mut weights,
            inv_depth: target.inv_depth,
        },
    );
    resolve(indices, vertex_colors, &triangle, &weights, target.color);
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::CameraSettings;

    /// A camera looking down −Z at the plane z = 0 from z = 10, 90° fov: the visible square at
    /// z = 0 spans x, y in [−10, 10].
    fn view(w: u32, h: u32) -> View {
        View::new(
            &CameraSettings {
                pivot: [0.0, 0.0, 0.0],
                distance: 10.0,
                yaw_deg: 0.0,
                pitch_deg: 0.0,
                fov_y_deg: 90.0,
            },
            w,
            h,
        )
    }

    fn draw(view: &View, pos: &[Vec3], idx: &[[u32; 3]]) -> (Vec<Vec3>, Vec<f32>, Vec<u32>) {
        let n = (view.width * view.height) as usize;
        let mut total = vec![0u32; n];
        let mut color = vec![Vec3::ZERO; n];
        let mut depth = vec![0.0; n];
        // Draw each triangle into its own buffer to count coverage per pixel.
        for tri in idx {
            let mut c = vec![Vec3::ZERO; n];
            let mut d = vec![0.0; n];
            rasterize(
                view,
                pos,
                &vec![Vec3::ONE; pos.len()],
                &[*tri],
                RasterTarget {
                    width: view.width as usize,
                    height: view.height as usize,
                    color: &mut c,
                    inv_depth: &mut d,
                },
            );
            for k in 0..n {
                total[k] += u32::from(d[k] > 0.0);
            }
        }
        rasterize(
            view,
            pos,
            &vec![Vec3::ONE; pos.len()],
            idx,
            RasterTarget {
                width: view.width as usize,
                height: view.height as usize,
                color: &mut color,
                inv_depth: &mut depth,
            },
        );
        (color, depth, total)
    }

    #[test]
    fn shared_edge_covers_each_pixel_exactly_once() {
        let v = view(64, 64);
        // A quad split along a diagonal that passes exactly through pixel centres, plus a
        // fan of slivers around an interior vertex, all inside the view.
        let pos = vec![
            Vec3::new(-6.0, -6.0, 0.0),
            Vec3::new(6.0, -6.0, 0.0),
            Vec3::new(6.0, 6.0, 0.0),
            Vec3::new(-6.0, 6.0, 0.0),
            Vec3::new(0.3, 0.17, 0.0),
        ];
        let idx = vec![[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]];
        let (_, depth, total) = draw(&v, &pos, &idx);
        let covered: Vec<usize> = (0..total.len()).filter(|&k| depth[k] > 0.0).collect();
        assert!(covered.len() > 1000);
        for k in 0..total.len() {
            assert!(total[k] <= 1, "pixel {k} drawn {} times", total[k]);
            assert_eq!(total[k] == 1, depth[k] > 0.0, "pixel {k}: crack");
        }
        // The quad spans [−6, 6] of [−10, 10] → 0.6 of 64 pixels = 38.4 → 38 or 39 per side.
        let side = (covered.len() as f64).sqrt();
        assert!((side - 38.4).abs() < 1.0, "{side}");
    }

    #[test]
    fn axis_aligned_edges_through_centres_fill_rule() {
        let v = view(20, 20);
        // 1 px = 1 world unit at z = 0; screen x = x + 10, so x = −4.5 and 5.5 fall exactly
        // on the pixel centres of columns 5 and 15: the fill rule keeps exactly one of them.
        let pos = vec![
            Vec3::new(-4.5, 0.0, 0.0),
            Vec3::new(5.5, 0.0, 0.0),
            Vec3::new(5.5, 5.0, 0.0),
            Vec3::new(-4.5, 5.0, 0.0),
        ];
        let idx = vec![[0, 1, 2], [0, 2, 3]];
        let (_, _, total) = draw(&v, &pos, &idx);
        assert!(total.iter().all(|&c| c <= 1));
        assert_eq!(total.iter().filter(|&&c| c == 1).count(), 10 * 5);
    }

    #[test]
    fn depth_order_nearer_wins_regardless_of_draw_order() {
        let v = view(32, 32);
        let near = [
            Vec3::new(-5.0, -5.0, 2.0),
            Vec3::new(5.0, -5.0, 2.0),
            Vec3::new(0.0, 5.0, 2.0),
        ];
        let far = [
            Vec3::new(-5.0, -5.0, -2.0),
            Vec3::new(5.0, -5.0, -2.0),
            Vec3::new(0.0, 5.0, -2.0),
        ];
        for order in [[near, far], [far, near]] {
            let pos: Vec<Vec3> = order.iter().flatten().copied().collect();
            let colors = vec![
                if order[0][0].z > 0.0 {
                    Vec3::X
                } else {
                    Vec3::Y
                };
                3
            ]
            .into_iter()
            .chain(vec![
                if order[1][0].z > 0.0 {
                    Vec3::X
                } else {
                    Vec3::Y
                };
                3
            ])
            .collect::<Vec<_>>();
            let mut c = vec![Vec3::ZERO; 1024];
            let mut d = vec![0.0; 1024];
            rasterize(
                &v,
                &pos,
                &colors,
                &[[0, 1, 2], [3, 4, 5]],
                RasterTarget {
                    width: 32,
                    height: 32,
                    color: &mut c,
                    inv_depth: &mut d,
                },
            );
            let centre = 16 * 32 + 16;
            assert_eq!(c[centre], Vec3::X, "near (red) triangle must win");
            assert!(
                (1.0 / d[centre] - 8.0).abs() < 1e-3,
                "depth {}",
                1.0 / d[centre]
            );
        }
    }

    /// Ground that surrounds the eye and lies below it hides its back faces: culling them
    /// draws fewer triangles and changes no pixel, sub-samples included.
    #[test]
    fn culled_back_faces_of_surrounding_ground_change_nothing() {
        let n = 64;
        let heights: Vec<f32> = (0..(n + 1) * (n + 1))
            .map(|k| {
                let (i, j) = ((k % (n + 1)) as f32, (k / (n + 1)) as f32);
                30.0 * (0.31 * i).sin() * (0.23 * j).cos() + 12.0 * (0.9 * i + 0.4 * j).sin()
            })
            .collect();
        let mesh = crate::terrain::Mesh::from_heightmap(n, 2000.0, &heights);
        let cam = crate::scene::CameraSettings {
            pivot: [0.0, 60.0, 0.0],
            distance: 1.0,
            yaw_deg: 40.0,
            pitch_deg: 3.0,
            fov_y_deg: 60.0,
        };
        let (w, h) = (96usize, 64usize);
        let v = View::new(&cam, w as u32, h as u32);
        let draw = |cull: bool| {
            let (mut t, mut wt, mut d) =
                (vec![0; w * h], vec![Vec3::ZERO; w * h], vec![0.0; w * h]);
            let (rs, edges) = rasterize_surface(
                &v,
                &mesh.positions,
                &mesh.indices,
                VisibilityTarget {
                    width: w,
                    height: h,
                    triangle: &mut t,
                    weights: &mut wt,
                    inv_depth: &mut d,
                },
                true,
                cull,
            );
            (rs, edges, t, d)
        };
        let (all, all_edges, t0, d0) = draw(false);
        let (culled, culled_edges, t1, d1) = draw(true);
        assert!(
            culled.triangles_drawn * 10 < all.triangles_drawn * 9,
            "{culled:?} {all:?}"
        );
        assert_eq!((t0, d0), (t1, d1));
        assert_eq!(all_edges, culled_edges);
        assert!(!all_edges.is_empty());
    }

    #[test]
    fn triangle_crossing_near_plane_is_clipped_not_dropped() {
        let v = view(32, 32);
        // A ground-like triangle extending from in front of the camera to behind it.
        let pos = vec![
            Vec3::new(-50.0, -3.0, -40.0),
            Vec3::new(50.0, -3.0, -40.0),
            Vec3::new(0.0, -3.0, 30.0), // behind the eye (eye at z = 10)
        ];
        let mut c = vec![Vec3::ZERO; 1024];
        let mut d = vec![0.0; 1024];
        let st = rasterize(
            &v,
            &pos,
            &[Vec3::ONE; 3],
            &[[0, 1, 2]],
            RasterTarget {
                width: 32,
                height: 32,
                color: &mut c,
                inv_depth: &mut d,
            },
        );
        assert!(st.triangles_drawn >= 1);
        // The bottom rows (looking down at the ground near the eye) are covered.
        let bottom = (31 * 32..32 * 32).filter(|&k| d[k] > 0.0).count();
        assert!(bottom > 20, "bottom row coverage {bottom}");
        assert!(d.iter().all(|x| x.is_finite() && *x >= 0.0));
        // Perspective-correct depth: pixel at the bottom centre sees the plane y = −3.
        let r = v.ray(16, 31);
        let t = 3.0 / r.dir.y.abs(); // distance along the ray to the plane y = −3
        let k = 31 * 32 + 16;
        let depth_along_forward = 1.0 / d[k];
        assert!(
            (depth_along_forward - (t * r.dir.dot(v.forward)).abs()).abs()
                < 0.05 * depth_along_forward
        );
    }

    #[test]
    fn degenerate_and_behind_triangles_are_skipped() {
        let v = view(16, 16);
        let pos = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(2.0, 2.0, 0.0), // collinear
            Vec3::new(0.0, 0.0, 20.0),
            Vec3::new(1.0, 0.0, 20.0),
            Vec3::new(0.0, 1.0, 20.0), // behind the eye
        ];
        let mut c = vec![Vec3::ZERO; 256];
        let mut d = vec![0.0; 256];
        let st = rasterize(
            &v,
            &pos,
            &[Vec3::ONE; 6],
            &[[0, 1, 2], [3, 4, 5]],
            RasterTarget {
                width: 16,
                height: 16,
                color: &mut c,
                inv_depth: &mut d,
            },
        );
        assert_eq!(st.fragments, 0);
        assert!(d.iter().all(|&x| x == 0.0));
    }
}
