//! The edge pass of anti-aliasing (`render.antialias`): the visibility of the pixels on the
//! terrain's geometric edges at 4 × 4 sub-samples.
//!
//! A pixel-centre raster decides each pixel by one point, so a silhouette against the sky or a
//! ridge in front of farther ground is a staircase. The pixels where that can happen are found
//! from the pixel-centre buffer itself: a 3 × 3 neighbourhood that mixes terrain and sky, or
//! whose view depths differ by more than [`EDGE_DEPTH_RATIO`] (one surface in front of
//! another). Only those are drawn again, at the sub-sample positions `((i + ½)/4, (j + ½)/4)`
//! of the pixel — the pixel centres of a raster at 4 × the width and height — with the same
//! exact edge functions, fill rule and depth test, from the same screen triangles (kept when
//! their bounding box holds a sub-sample but no pixel centre). The frame then averages what
//! the 16 sub-samples see (terrain, sky and clouds in front of either), which is the 4 × 4
//! box-filtered picture at those pixels.

use glam::Vec3;
use rayon::prelude::*;

use super::{NO_TRIANGLE, SUB, ScreenTriangle, owned, per_vertex};

/// Sub-samples per pixel side of the edge pass.
pub const SAMPLE_GRID: usize = 4;
/// Sub-samples per edge pixel.
pub const EDGE_SAMPLES: usize = SAMPLE_GRID * SAMPLE_GRID;
/// Spacing of the sub-samples in fixed-point units (`SUB` per pixel).
const SAMPLE_STEP: i64 = SUB / SAMPLE_GRID as i64;
/// Offset of the first sub-sample from the pixel's corner (fixed point).
const SAMPLE_FIRST: i64 = SAMPLE_STEP / 2;

/// Largest ratio of the view depths within a pixel's 3 × 3 neighbourhood for the terrain there
/// to count as one continuous surface; beyond it a nearer surface occludes a farther one and
/// the pixel is drawn at sub-samples. Across a smooth slope neighbouring depths differ by far
/// less, except along grazing rows next to the far edge, which then cost a few more samples.
pub const EDGE_DEPTH_RATIO: f32 = 1.25;

/// One sub-sample of the visibility buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibilitySample {
    /// The mesh triangle drawn there; [`NO_TRIANGLE`] where none.
    pub triangle: u32,
    /// Perspective-correct weights of its three vertices.
    pub weights: Vec3,
    /// 1 / view depth; 0 where nothing was drawn.
    pub inv_depth: f32,
}

impl VisibilitySample {
    /// Nothing drawn.
    pub const EMPTY: VisibilitySample = VisibilitySample {
        triangle: NO_TRIANGLE,
        weights: Vec3::ZERO,
        inv_depth: 0.0,
    };
}

/// The pixels on the terrain's geometric edges and their [`EDGE_SAMPLES`] sub-samples each.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EdgeSamples {
    /// Pixel indices (row-major), increasing.
    pub pixels: Vec<u32>,
    /// [`EDGE_SAMPLES`] per pixel of `pixels`, sub-sample rows top to bottom, each left to
    /// right (see [`EdgeSamples::sample_position`]).
    pub samples: Vec<VisibilitySample>,
}

impl EdgeSamples {
    /// The number of edge pixels.
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// Whether no pixel is on an edge.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// The sub-samples of the `e`-th edge pixel.
    pub fn of_pixel(&self, e: usize) -> &[VisibilitySample] {
        &self.samples[e * EDGE_SAMPLES..(e + 1) * EDGE_SAMPLES]
    }

    /// The image position (pixels, row 0 on top) of sub-sample `k` of pixel `(i, j)`.
    pub fn sample_position(i: u32, j: u32, k: usize) -> (f32, f32) {
        let (kx, ky) = (k % SAMPLE_GRID, k / SAMPLE_GRID);
        let g = SAMPLE_GRID as f32;
        (
            i as f32 + (kx as f32 + 0.5) / g,
            j as f32 + (ky as f32 + 0.5) / g,
        )
    }
}

/// The pixels (rows or columns, clamped to `[0, n − 1]`) that hold a sub-sample in the
/// fixed-point interval `[lo, hi]`, or `None`.
pub(super) fn sample_pixel_range(lo: i64, hi: i64, n: i64) -> Option<(usize, usize)> {
    // Sub-sample m (m = SAMPLE_GRID · pixel + k) sits at SAMPLE_STEP · m + SAMPLE_FIRST.
    let m_min = (lo - SAMPLE_FIRST + SAMPLE_STEP - 1).div_euclid(SAMPLE_STEP);
    let m_max = (hi - SAMPLE_FIRST).div_euclid(SAMPLE_STEP);
    if m_min > m_max {
        return None;
    }
    let g = SAMPLE_GRID as i64;
    let (p_min, p_max) = (m_min.div_euclid(g).max(0), m_max.div_euclid(g).min(n - 1));
    (p_min <= p_max).then_some((p_min as usize, p_max as usize))
}

/// The edge pixels of a pixel-centre visibility buffer (their sub-samples still empty).
pub(super) fn find_edges(
    width: usize,
    height: usize,
    triangle: &[u32],
    inv_depth: &[f32],
) -> EdgeSamples {
    let pixels: Vec<u32> = (0..height)
        .into_par_iter()
        .flat_map_iter(|j| {
            (0..width)
                .filter(move |&i| is_edge(i, j, width, height, triangle, inv_depth))
                .map(move |i| (j * width + i) as u32)
        })
        .collect();
    let samples = vec![VisibilitySample::EMPTY; pixels.len() * EDGE_SAMPLES];
    EdgeSamples { pixels, samples }
}

/// Whether pixel `(i, j)`'s neighbourhood mixes terrain and sky, or surfaces at depths more
/// than [`EDGE_DEPTH_RATIO`] apart.
fn is_edge(
    i: usize,
    j: usize,
    width: usize,
    height: usize,
    triangle: &[u32],
    inv_depth: &[f32],
) -> bool {
    mixes_surfaces(i, j, width, height, |k| {
        (triangle[k] != NO_TRIANGLE).then_some(inv_depth[k])
    })
}

/// Whether pixel `k` of a `width × height` view-depth layer (the EXR `depth.Z`: metres, +∞
/// where no terrain is drawn) is one the anti-aliasing pass draws from sub-samples — the same
/// criterion as the raster's, so checks that recompose a frame from its layers can skip
/// exactly those pixels.
pub fn is_edge_in_depth_layer(depth: &[f32], width: usize, height: usize, k: usize) -> bool {
    mixes_surfaces(k % width, k / width, width, height, |q| {
        depth[q].is_finite().then(|| 1.0 / depth[q])
    })
}

/// The edge criterion over pixel `(i, j)`'s 3 × 3 neighbourhood, given each pixel's inverse
/// view depth (`None` where no terrain is drawn).
fn mixes_surfaces(
    i: usize,
    j: usize,
    width: usize,
    height: usize,
    inv_depth: impl Fn(usize) -> Option<f32>,
) -> bool {
    let drawn = inv_depth(j * width + i).is_some();
    let (mut near, mut far) = (0.0f32, f32::INFINITY);
    for q in j.saturating_sub(1)..(j + 2).min(height) {
        for p in i.saturating_sub(1)..(i + 2).min(width) {
            let Some(d) = inv_depth(q * width + p) else {
                if drawn {
                    return true;
                }
                continue;
            };
            if !drawn {
                return true;
            }
            near = near.max(d);
            far = far.min(d);
        }
    }
    drawn && near > far * EDGE_DEPTH_RATIO
}

/// Draws the sub-samples of `edges` from the binned screen triangles of the pixel-centre
/// raster: band by band in parallel, each band's triangles in mesh order (the order decides
/// equal depths, so the samples are the same on any thread count).
pub(super) fn raster_samples(
    chunks: &[(Vec<ScreenTriangle>, Vec<Vec<u16>>)],
    width: usize,
    band_rows: usize,
    edges: &mut EdgeSamples,
) {
    let Some(bands) = chunks.first().map(|c| c.1.len()) else {
        return;
    };
    let starts: Vec<usize> = (0..=bands)
        .map(|b| {
            edges
                .pixels
                .partition_point(|&p| (p as usize) < b * band_rows * width)
        })
        .collect();
    let mut rest = &mut edges.samples[..];
    let mut parts = Vec::with_capacity(bands);
    for b in 0..bands {
        let (part, tail) = rest.split_at_mut((starts[b + 1] - starts[b]) * EDGE_SAMPLES);
        parts.push((b, part));
        rest = tail;
    }
    let pixels = &edges.pixels;
    parts.into_par_iter().for_each(|(b, samples)| {
        let band_pixels = &pixels[starts[b]..starts[b + 1]];
        if band_pixels.is_empty() {
            return;
        }
        for (screen, bins) in chunks {
            for &k in &bins[b] {
                raster_triangle_samples(&screen[k as usize], width, band_pixels, samples);
            }
        }
    });
}

/// Draws one triangle into the sub-samples of `pixels` (edge pixels of one band, increasing)
/// with the pixel-centre raster's edge functions, fill rule and depth test.
fn raster_triangle_samples(
    t: &ScreenTriangle,
    width: usize,
    pixels: &[u32],
    samples: &mut [VisibilitySample],
) {
    if t.sample_row_min > t.sample_row_max {
        return;
    }
    let (mut x, mut y, mut iw, mut cw) = (t.x, t.y, t.inv_w, t.bary_over_w);
    let edge = |x: &[i64; 3], y: &[i64; 3], a: usize, b: usize, px: i64, py: i64| {
        (x[b] - x[a]) * (py - y[a]) - (y[b] - y[a]) * (px - x[a])
    };
    let mut area = edge(&x, &y, 0, 1, x[2], y[2]);
    if area == 0 {
        return;
    }
    if area < 0 {
        x.swap(1, 2);
        y.swap(1, 2);
        iw.swap(1, 2);
        cw.swap(1, 2);
        area = -area;
    }
    let inv_area = 1.0 / area as f64;
    let (xmin, xmax) = (x[0].min(x[1]).min(x[2]), x[0].max(x[1]).max(x[2]));
    let Some((col_min, col_max)) = sample_pixel_range(xmin, xmax, width as i64) else {
        return;
    };
    let pairs = [(1usize, 2usize), (2, 0), (0, 1)];
    let bias = per_vertex(|k| {
        let (a, b) = pairs[k];
        if owned(x[b] - x[a], y[b] - y[a]) {
            0
        } else {
            -1
        }
    });
    let (first_row, last_row) = (
        pixels[0] as usize / width,
        pixels[pixels.len() - 1] as usize / width,
    );
    for row in t.sample_row_min.max(first_row)..=t.sample_row_max.min(last_row) {
        let lo = pixels.partition_point(|&p| (p as usize) < row * width + col_min);
        let hi = pixels.partition_point(|&p| (p as usize) <= row * width + col_max);
        for (e, &p) in pixels.iter().enumerate().take(hi).skip(lo) {
            let col = p as usize % width;
            let out = &mut samples[e * EDGE_SAMPLES..(e + 1) * EDGE_SAMPLES];
            for (k, s) in out.iter_mut().enumerate() {
                let (kx, ky) = ((k % SAMPLE_GRID) as i64, (k / SAMPLE_GRID) as i64);
                let px = col as i64 * SUB + SAMPLE_FIRST + kx * SAMPLE_STEP;
                let py = row as i64 * SUB + SAMPLE_FIRST + ky * SAMPLE_STEP;
                let e = per_vertex(|k| edge(&x, &y, pairs[k].0, pairs[k].1, px, py));
                if e[0] + bias[0] < 0 || e[1] + bias[1] < 0 || e[2] + bias[2] < 0 {
                    continue;
                }
                let l0 = (e[0] as f64 * inv_area) as f32;
                let l1 = (e[1] as f64 * inv_area) as f32;
                let l2 = 1.0 - l0 - l1;
                let inv_w = l0 * iw[0] + l1 * iw[1] + l2 * iw[2];
                if inv_w > s.inv_depth {
                    *s = VisibilitySample {
                        triangle: t.tri,
                        weights: (cw[0] * l0 + cw[1] * l1 + cw[2] * l2) / inv_w,
                        inv_depth: inv_w,
                    };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::View;
    use crate::raster::{VisibilityTarget, rasterize_visibility, rasterize_visibility_antialiased};
    use crate::scene::CameraSettings;

    /// A camera looking down −Z at the plane z = 0 from z = 10 (90° fov).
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

    struct Buffers {
        triangle: Vec<u32>,
        inv_depth: Vec<f32>,
        edges: Option<EdgeSamples>,
    }

    fn draw(w: u32, h: u32, pos: &[Vec3], idx: &[[u32; 3]], antialias: bool) -> Buffers {
        let v = view(w, h);
        let n = (w * h) as usize;
        let (mut triangle, mut weights, mut inv_depth) =
            (vec![NO_TRIANGLE; n], vec![Vec3::ZERO; n], vec![0.0; n]);
        let target = VisibilityTarget {
            width: w as usize,
            height: h as usize,
            triangle: &mut triangle,
            weights: &mut weights,
            inv_depth: &mut inv_depth,
        };
        let edges = if antialias {
            Some(rasterize_visibility_antialiased(&v, pos, idx, target).1)
        } else {
            rasterize_visibility(&v, pos, idx, target);
            None
        };
        Buffers {
            triangle,
            inv_depth,
            edges,
        }
    }

    /// A quad in front of a larger tilted one (an occlusion edge), the sky around them, and a
    /// sliver just above the near quad's top edge, which at 96 × 72 lies in screen rows
    /// 20.6–20.7: it covers the sub-sample row 20.625 but no pixel centre.
    fn scene() -> (Vec<Vec3>, Vec<[u32; 3]>) {
        // At 7 m from the camera (z = 3), 90° fov, 72 rows: screen row 36 − 36·y/7.
        let row_y = |row: f32| (36.0 - row) * 7.0 / 36.0;
        let pos = vec![
            // The far quad, tilted in depth.
            Vec3::new(-7.3, -6.1, -2.0),
            Vec3::new(6.7, -5.2, -1.0),
            Vec3::new(7.1, 6.4, -3.0),
            Vec3::new(-6.2, 5.9, -2.5),
            // The near quad, its top edge along screen row 20.9.
            Vec3::new(-3.1, -2.4, 3.0),
            Vec3::new(2.9, -3.3, 2.0),
            Vec3::new(3.6, row_y(20.9), 3.0),
            Vec3::new(-2.2, row_y(20.9), 3.0),
            // The sliver: a wedge from row 20.7 up to 20.6.
            Vec3::new(-2.0, row_y(20.7), 3.0),
            Vec3::new(3.0, row_y(20.7), 3.0),
            Vec3::new(3.0, row_y(20.6), 3.0),
        ];
        let idx = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [8, 9, 10]];
        (pos, idx)
    }

    /// The sub-samples are what a raster at 4 × the width and height draws at its pixel
    /// centres (up to the vertex snapping, 1/256 of a pixel at either size), and every pixel
    /// whose 4 × 4 block there mixes triangles or sky is an edge pixel.
    #[test]
    fn sub_samples_match_a_raster_at_four_times_the_size() {
        let (pos, idx) = scene();
        let (w, h) = (96u32, 72u32);
        let g = SAMPLE_GRID as u32;
        let aa = draw(w, h, &pos, &idx, true);
        let fine = draw(w * g, h * g, &pos, &idx, false);
        let edges = aa.edges.expect("drawn with sub-samples");
        assert!(edges.len() > 200, "{} edge pixels", edges.len());
        let (mut same, mut total) = (0usize, 0usize);
        for (e, &p) in edges.pixels.iter().enumerate() {
            let (i, j) = (p % w, p / w);
            for (k, s) in edges.of_pixel(e).iter().enumerate() {
                let (kx, ky) = (k as u32 % g, k as u32 / g);
                let f = ((g * j + ky) * w * g + g * i + kx) as usize;
                total += 1;
                if s.triangle == fine.triangle[f] {
                    same += 1;
                    let d = (s.inv_depth - fine.inv_depth[f]).abs();
                    assert!(
                        d <= 1e-4 * fine.inv_depth[f],
                        "depth {s:?} vs {}",
                        fine.inv_depth[f]
                    );
                }
            }
        }
        assert!(
            same as f64 >= 0.998 * total as f64,
            "{same} of {total} sub-samples agree"
        );
        // The sliver covers no pixel centre, but sub-samples of its pixels.
        let sliver = edges.samples.iter().filter(|s| s.triangle == 4).count();
        assert!(sliver > 0, "the sliver drew no sub-sample");
        assert!(
            !aa.triangle.contains(&4),
            "the sliver covers a pixel centre"
        );
        // Every block of the fine raster that mixes surfaces (sky, the far quad, the near
        // quad; the sliver aside) belongs to an edge pixel.
        let surface = |t: u32| match t {
            0 | 1 => 1,
            2 | 3 => 2,
            _ => 0,
        };
        for j in 0..h {
            for i in 0..w {
                let block: Vec<u32> = (0..EDGE_SAMPLES as u32)
                    .map(|k| fine.triangle[((g * j + k / g) * w * g + g * i + k % g) as usize])
                    .filter(|&t| t != 4)
                    .map(surface)
                    .collect();
                if block.iter().any(|&t| t != block[0]) {
                    assert!(
                        edges.pixels.binary_search(&(j * w + i)).is_ok(),
                        "pixel ({i}, {j}) mixes {block:?} but is not an edge pixel"
                    );
                }
            }
        }
        // The depth-layer criterion (what checks of the EXR layers use) picks exactly the
        // edge pixels.
        let depth: Vec<f32> = (0..aa.triangle.len())
            .map(|k| match aa.triangle[k] {
                NO_TRIANGLE => f32::INFINITY,
                _ => 1.0 / aa.inv_depth[k],
            })
            .collect();
        let from_layer: Vec<u32> = (0..depth.len())
            .filter(|&k| is_edge_in_depth_layer(&depth, w as usize, h as usize, k))
            .map(|k| k as u32)
            .collect();
        assert_eq!(from_layer, edges.pixels);
        // The pixel-centre buffer is the one drawn without sub-samples.
        let plain = draw(w, h, &pos, &idx, false);
        assert_eq!(plain.triangle, aa.triangle);
        assert_eq!(plain.inv_depth, aa.inv_depth);
    }

    /// The same sub-samples on one thread as on two.
    #[test]
    fn sub_samples_do_not_depend_on_the_thread_count() {
        let (pos, idx) = scene();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a thread pool")
                .install(|| draw(160, 120, &pos, &idx, true).edges)
        };
        assert_eq!(run(1), run(2));
    }

    #[test]
    fn sample_ranges_hold_exactly_the_sub_samples_inside() {
        // Sub-samples of pixel 0 sit at 32, 96, 160, 224 (1/256 px).
        assert_eq!(sample_pixel_range(0, 31, 10), None);
        assert_eq!(sample_pixel_range(32, 32, 10), Some((0, 0)));
        assert_eq!(sample_pixel_range(225, 287, 10), None);
        assert_eq!(sample_pixel_range(200, 300, 10), Some((0, 1)));
        assert_eq!(sample_pixel_range(-500, 5000, 10), Some((0, 9)));
        assert_eq!(sample_pixel_range(3000, 9000, 10), None);
    }
}
