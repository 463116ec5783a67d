//! The far-cloud pass (`clouds.horizon`): every pixel's view ray through the cloud layer
//! beyond the box ([`crate::volume::horizon`]), in two parts — what lies behind the box, which
//! is composited over the terrain and sky before the box's clouds, and what lies in front of
//! it (an eye outside the box), composited after them.

use std::sync::atomic::{AtomicBool, Ordering};

use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;

use super::super::clouds::adaptive::{Tracer, adaptive_layer, adaptive_stride};
use super::super::clouds::layer::CloudPixel;
use super::super::clouds::temporal::{CloudHistory, Reprojection, clamp_to_fresh_neighbours};
use super::super::frame::FrameContext;
use crate::camera::View;
use crate::math::pixel_jitter;
use crate::render::Quality;
use crate::scene::Integrator;
use crate::sky::aerial::AerialPerspective;
use crate::volume::horizon::{HorizonLayer, Intervals};
use crate::volume::march::{MarchContext, RayResult};

/// The index of the far march's jitter stream (the box's uses others).
const FAR_JITTER_INDEX: u32 = 0x4f41_5252;

/// The far layer of one frame, per pixel: in front of the box and behind it.
pub(in crate::render) struct FarClouds {
    pub front: Vec<CloudPixel>,
    pub behind: Vec<CloudPixel>,
    pub view_rays: u64,
    pub density_samples: u64,
    /// Pixels (of both parts) taken from the last preview by reprojection.
    pub reprojected: u64,
}

/// The far layer's last preview: the source of its temporal reuse, as the box's
/// [`CloudHistory`] is the box's.
pub(in crate::render) type FarHistory = CloudHistory<Arc<FarClouds>>;

/// One part of each pixel's ray through the far layer: in front of the box or behind it.
struct FarTracer<'a> {
    layer: &'a HorizonLayer,
    ctx: &'a MarchContext<'a>,
    view: &'a View,
    inv_depth: &'a [f32],
    w: usize,
    behind: bool,
}

impl Tracer for FarTracer<'_> {
    type Segment = (Vec3, Intervals);

    #[inline]
    fn segment(&self, i: usize, j: usize) -> Option<(Vec3, Intervals)> {
        let inv = self.inv_depth[j * self.w + i];
        if inv < 0.0 {
            return None;
        }
        let depth_dir = self.view.depth_dir_at(i as f32 + 0.5, j as f32 + 0.5);
        // Only a ray that meets the box has a part in front of it.
        if !self.behind
            && self
                .layer
                .near_box
                .intersect_lanes(self.view.eye.into(), depth_dir, f32::INFINITY)
                .is_none()
        {
            return None;
        }
        let len = depth_dir.length();
        let dir = Vec3::from(depth_dir / len);
        let t_max = if inv > 0.0 { len / inv } else { f32::INFINITY };
        let (front, behind) = self.layer.spans(self.view.eye, dir, t_max);
        let spans = if self.behind { behind } else { front };
        (!spans.as_slice().is_empty()).then_some((dir, spans))
    }

    #[inline]
    fn span_m(&self, (_, spans): &(Vec3, Intervals)) -> f32 {
        spans.as_slice().iter().map(|(a, b)| b - a).sum()
    }

    fn march(&self, i: usize, j: usize, (dir, spans): (Vec3, Intervals)) -> RayResult {
        let jitter = pixel_jitter(i as u32, j as u32, FAR_JITTER_INDEX);
        self.layer
            .march(self.ctx, self.view.eye, dir, &spans, jitter)
    }
}

/// Marches the far layer for every pixel of the frame (`inv_depth`: 1 / the terrain's view
/// depth, 0 where there is none), adaptively as the box's clouds are
/// (`render.adaptive_tolerance`). Previews march it at half their size
/// ([`coarse_view`]), given the last preview's `history` one pixel of each 2 × 2 block with
/// the others reprojected from it as the box's previews do, and bring it to their size
/// ([`upsampled`]). Returns the frame's far clouds and, for a preview, the half-size ones it
/// was made from (the next preview's history); `None` when cancelled. A preview writes into
/// `spare`'s buffers (the last preview's far clouds, when nothing else holds them).
pub(in crate::render) fn march_far_clouds(
    frame: &FrameContext<'_>,
    layer: &HorizonLayer,
    ctx: &MarchContext<'_>,
    inv_depth: &[f32],
    history: Option<&FarHistory>,
    spare: Option<FarClouds>,
    cancel: &AtomicBool,
) -> Option<(FarClouds, Option<FarClouds>)> {
    let view = frame.view;
    if frame.quality != Quality::Preview {
        let far = march_at(frame, view, layer, ctx, inv_depth, history, cancel)?;
        return Some((far, None));
    }
    let coarse = coarse_view(frame.scene, view);
    let coarse_inv = coarse_inv_depth(view, &coarse, inv_depth);
    let half = march_at(frame, &coarse, layer, ctx, &coarse_inv, history, cancel)?;
    let fine = FineTarget {
        layer,
        ctx,
        view,
        inv_depth,
    };
    let far = upsampled(frame, &fine, &half, &coarse, &coarse_inv, spare, cancel);
    (!cancel.load(Ordering::Relaxed)).then_some((far, Some(half)))
}

/// The view previews march the far layer through: the same camera at half the size (rounded
/// up). The far clouds are at least the box's half width away, where a pixel spans tens of
/// metres: half the preview's pixels resolve them as well as its terrain does.
pub(in crate::render) fn coarse_view(scene: &crate::scene::Scene, view: &View) -> View {
    View::new(
        &scene.camera,
        view.width.div_ceil(2).max(1),
        view.height.div_ceil(2).max(1),
    )
}

/// Two surfaces belong together when their view depths differ by at most this ratio (the
/// raster's edge criterion, [`crate::raster::EDGE_DEPTH_RATIO`]); the sky only with the sky.
fn same_surface(inv_a: f32, inv_b: f32) -> bool {
    if inv_a == 0.0 || inv_b == 0.0 {
        return inv_a == inv_b;
    }
    let (lo, hi) = (inv_a.min(inv_b), inv_a.max(inv_b));
    hi <= crate::raster::EDGE_DEPTH_RATIO * lo
}

/// The terrain's 1 / view depth for each pixel of `coarse` from the 2 × 2 pixels of `fine`
/// it covers: theirs when they show one surface (the mean) or all the sky (0); −1 where they
/// mix surfaces, a pixel the coarse layer leaves out and the fine pixels march themselves.
fn coarse_inv_depth(fine: &View, coarse: &View, inv_depth: &[f32]) -> Vec<f32> {
    let (w, h) = (fine.width as usize, fine.height as usize);
    let (cw, ch) = (coarse.width as usize, coarse.height as usize);
    let mut out = vec![0.0f32; cw * ch];
    out.par_chunks_mut(cw.max(1))
        .enumerate()
        .for_each(|(cj, row)| {
            for (ci, o) in row.iter_mut().enumerate() {
                let (mut sum, mut n, mut first, mut mixed) = (0.0f32, 0, None, false);
                for j in (2 * cj)..(2 * cj + 2).min(h) {
                    for i in (2 * ci)..(2 * ci + 2).min(w) {
                        let v = inv_depth[j * w + i];
                        let f = *first.get_or_insert(v);
                        mixed |= !same_surface(f, v);
                        sum += v;
                        n += 1;
                    }
                }
                *o = if mixed || n == 0 {
                    -1.0
                } else {
                    sum / n as f32
                };
            }
        });
    out
}

/// The bilinear taps around position `(u, v)` of a `cw × ch` grid of coarse pixels (their
/// centres at whole coordinates) that show the surface `inv` (1 / view depth, 0 the sky,
/// [`coarse_inv_depth`]), and their total weight: 0 when none does.
fn surface_taps(
    coarse_inv: &[f32],
    cw: usize,
    ch: usize,
    u: f32,
    v: f32,
    inv: f32,
) -> ([(usize, f32); 4], f32) {
    let (u, v) = (u.clamp(0.0, (cw - 1) as f32), v.clamp(0.0, (ch - 1) as f32));
    let (x0, y0) = (
        (u as usize).min(cw.saturating_sub(2)),
        (v as usize).min(ch.saturating_sub(2)),
    );
    let (x1, y1) = ((x0 + 1).min(cw - 1), (y0 + 1).min(ch - 1));
    let (wx, wy) = (u - x0 as f32, v - y0 as f32);
    let mut taps = [
        (y0 * cw + x0, (1.0 - wx) * (1.0 - wy)),
        (y0 * cw + x1, wx * (1.0 - wy)),
        (y1 * cw + x0, (1.0 - wx) * wy),
        (y1 * cw + x1, wx * wy),
    ];
    let mut total = 0.0f32;
    for (k, wt) in &mut taps {
        let c = coarse_inv[*k];
        // A small floor: a pixel on a coarse pixel's row or column still takes the
        // neighbours it needs when that pixel shows another surface.
        *wt = if c >= 0.0 && same_surface(c, inv) {
            *wt + 1e-4
        } else {
            0.0
        };
        total += *wt;
    }
    (taps, total)
}

/// What the fine pixels that the coarse layer cannot serve march themselves with.
struct FineTarget<'a> {
    layer: &'a HorizonLayer,
    ctx: &'a MarchContext<'a>,
    view: &'a View,
    inv_depth: &'a [f32],
}

/// The half-size far layer `half` (seen through `coarse`) at the frame's size: each pixel
/// interpolates bilinearly the coarse pixels around it that show its surface (the same sky,
/// or terrain at a depth within [`same_surface`]), so far clouds neither bleed over a hill's
/// edge nor lose the hill behind them; a pixel with none such (at an edge) marches itself.
/// The coarse pixels are seen through the air first (a quarter of the lookups), so the
/// frame's pixels carry the radiance the air lets through and no depth. A part that holds no
/// cloud anywhere (the part in front of the box, for an eye above it) stays empty.
fn upsampled(
    frame: &FrameContext<'_>,
    fine: &FineTarget<'_>,
    half: &FarClouds,
    coarse: &View,
    coarse_inv: &[f32],
    spare: Option<FarClouds>,
    cancel: &AtomicBool,
) -> FarClouds {
    let view = fine.view;
    let (w, h) = (view.width as usize, view.height as usize);
    let (cw, ch) = (coarse.width as usize, coarse.height as usize);
    // Coarse pixel coordinates per fine pixel.
    let (sx, sy) = (cw as f32 / w as f32, ch as f32 / h as f32);
    let seen = |part: &[CloudPixel]| -> Option<Vec<(Vec3, f32)>> {
        if part.iter().all(|p| p.transmittance >= 1.0) {
            return None;
        }
        let air = frame.aerial.map(|a| (a, view));
        Some(
            part.par_iter()
                .enumerate()
                .map(|(k, p)| {
                    let (fx, fy) = (((k % cw) as f32 + 0.5) / sx, ((k / cw) as f32 + 0.5) / sy);
                    (p.seen_through(air, fx, fy), p.transmittance)
                })
                .collect(),
        )
    };
    let coarse_parts = [seen(&half.front), seen(&half.behind)];
    // Every pixel of a part is written below: the last preview's buffers serve as they are
    // (a moving camera would otherwise fault in fresh pages every frame).
    let mut spare = spare.map(|f| [f.front, f.behind]);
    let mut parts: [Vec<CloudPixel>; 2] = std::array::from_fn(|k| match &coarse_parts[k] {
        None => Vec::new(),
        Some(_) => match spare.as_mut().map(|p| std::mem::take(&mut p[k])) {
            Some(v) if v.len() == w * h => v,
            _ => vec![CloudPixel::CLEAR; w * h],
        },
    });
    let [front, behind] = &mut parts;
    fn row_slices(v: &mut [CloudPixel], w: usize, h: usize) -> Vec<Option<&mut [CloudPixel]>> {
        if v.is_empty() {
            (0..h).map(|_| None).collect()
        } else {
            v.chunks_mut(w.max(1)).map(Some).collect()
        }
    }
    let rows: Vec<_> = row_slices(front, w, h)
        .into_iter()
        .zip(row_slices(behind, w, h))
        .collect();
    let counts: [u64; 2] = rows
        .into_par_iter()
        .enumerate()
        .map(|(j, (front_row, behind_row))| {
            let mut c = [0u64; 2];
            if cancel.load(Ordering::Relaxed) {
                return c;
            }
            let mut out = [front_row, behind_row];
            let v = (j as f32 + 0.5) * sy - 0.5;
            for i in 0..w {
                let inv = fine.inv_depth[j * w + i];
                let u = (i as f32 + 0.5) * sx - 0.5;
                let (taps, total) = surface_taps(coarse_inv, cw, ch, u, v, inv);
                if total > 0.0 {
                    for (row, coarse) in out.iter_mut().zip(&coarse_parts) {
                        let (Some(row), Some(coarse)) = (row.as_deref_mut(), coarse) else {
                            continue;
                        };
                        let (mut l, mut t) = (Vec3::ZERO, 0.0f32);
                        for &(k, wt) in &taps {
                            l += coarse[k].0 * wt;
                            t += coarse[k].1 * wt;
                        }
                        row[i] = CloudPixel {
                            radiance: l / total,
                            transmittance: t / total,
                            depth: 0.0,
                        };
                    }
                    continue;
                }
                // No coarse pixel shows this pixel's surface: it marches its parts itself.
                for (behind, row) in [false, true].into_iter().zip(out.iter_mut()) {
                    let Some(row) = row.as_deref_mut() else {
                        continue;
                    };
                    let tracer = FarTracer {
                        layer: fine.layer,
                        ctx: fine.ctx,
                        view,
                        inv_depth: fine.inv_depth,
                        w,
                        behind,
                    };
                    row[i] = CloudPixel::CLEAR;
                    if let Some(seg) = tracer.segment(i, j) {
                        let r = tracer.march(i, j, seg);
                        let p = CloudPixel::from(&r);
                        let air = frame.aerial.map(|a| (a, view));
                        row[i] = CloudPixel {
                            radiance: p.seen_through(air, i as f32 + 0.5, j as f32 + 0.5),
                            depth: 0.0,
                            ..p
                        };
                        c[0] += 1;
                        c[1] += u64::from(r.density_samples);
                    }
                }
            }
            c
        })
        .reduce(|| [0; 2], |a, b| [a[0] + b[0], a[1] + b[1]]);
    let [front, behind] = parts;
    FarClouds {
        front,
        behind,
        view_rays: half.view_rays + counts[0],
        density_samples: half.density_samples + counts[1],
        reprojected: half.reprojected,
    }
}

/// The far layer marched through `view` (the frame's, or a preview's [`coarse_view`]), with
/// `inv_depth` its pixels' terrain bounds (−1: a pixel left clear).
fn march_at(
    frame: &FrameContext<'_>,
    view: &View,
    layer: &HorizonLayer,
    ctx: &MarchContext<'_>,
    inv_depth: &[f32],
    history: Option<&FarHistory>,
    cancel: &AtomicBool,
) -> Option<FarClouds> {
    let (w, h) = (view.width as usize, view.height as usize);
    let tolerance = frame.scene.render.adaptive_tolerance as f32;
    let stride = adaptive_stride(h);
    let part = |behind: bool| {
        let tracer = FarTracer {
            layer,
            ctx,
            view,
            inv_depth,
            w,
            behind,
        };
        // As for the box: only the fast integrator samples adaptively.
        if frame.scene.render.integrator == Integrator::Fast && tolerance > 0.0 && stride > 1 {
            let l = adaptive_layer(&tracer, w, h, None, stride, tolerance, cancel);
            (l.pixels, l.view_rays, l.density_samples, 0)
        } else {
            let (p, rays, samples) = every_pixel(&tracer, w, h, cancel);
            (p, rays, samples, 0)
        }
    };
    if let Some(prev) = history {
        let tracer = FarTracer {
            layer,
            ctx,
            view,
            inv_depth,
            w,
            behind: true,
        };
        let hist = [
            prev.reprojection_of(&prev.layer.front, frame.scene),
            prev.reprojection_of(&prev.layer.behind, frame.scene),
        ];
        let far = reprojected(&tracer, w, h, &hist, cancel);
        return (!cancel.load(Ordering::Relaxed)).then_some(far);
    }
    let ((front, rays_f, samples_f, kept_f), (behind, rays_b, samples_b, kept_b)) =
        rayon::join(|| part(false), || part(true));
    if cancel.load(Ordering::Relaxed) {
        return None;
    }
    Some(FarClouds {
        front,
        behind,
        view_rays: rays_f + rays_b,
        density_samples: samples_f + samples_b,
        reprojected: kept_f + kept_b,
    })
}

/// Both parts of every pixel (one span computation each), the pixels of this frame's phase
/// marched and the others reprojected from the last preview (`hist`: its front and its
/// behind part) where it saw far clouds there, then clamped to their marched neighbours.
fn reprojected(
    tracer: &FarTracer<'_>,
    w: usize,
    h: usize,
    hist: &[Reprojection<'_>; 2],
    cancel: &AtomicBool,
) -> FarClouds {
    let mut parts = [
        vec![CloudPixel::CLEAR; w * h],
        vec![CloudPixel::CLEAR; w * h],
    ];
    let mut reused = [vec![false; w * h], vec![false; w * h]];
    let [front, behind] = &mut parts;
    let [reused_front, reused_behind] = &mut reused;
    let view = tracer.view;
    let counts: [u64; 3] = front
        .par_chunks_mut(w.max(1))
        .zip(behind.par_chunks_mut(w.max(1)))
        .zip(reused_front.par_chunks_mut(w.max(1)))
        .zip(reused_behind.par_chunks_mut(w.max(1)))
        .enumerate()
        .map(|(j, (((front_row, behind_row), reused_f), reused_b))| {
            let mut c = [0u64; 3];
            if cancel.load(Ordering::Relaxed) {
                return c;
            }
            let jitter_of = |i: usize| pixel_jitter(i as u32, j as u32, FAR_JITTER_INDEX);
            for i in 0..w {
                let inv = tracer.inv_depth[j * w + i];
                if inv < 0.0 {
                    continue;
                }
                let depth_dir = view.depth_dir_at(i as f32 + 0.5, j as f32 + 0.5);
                let len = depth_dir.length();
                let dir = Vec3::from(depth_dir / len);
                let t_max = if inv > 0.0 { len / inv } else { f32::INFINITY };
                let (front_spans, behind_spans) = tracer.layer.spans(view.eye, dir, t_max);
                let ray = crate::math::Ray {
                    origin: view.eye,
                    dir,
                };
                for (k, (spans, row, reused_row)) in [
                    (front_spans, &mut *front_row, &mut *reused_f),
                    (behind_spans, &mut *behind_row, &mut *reused_b),
                ]
                .into_iter()
                .enumerate()
                {
                    let s = spans.as_slice();
                    let (Some(first), Some(last)) = (s.first(), s.last()) else {
                        continue;
                    };
                    if !hist[k].marches(i, j)
                        && let Some(px) = hist[k].lookup(i, j, &ray, first.0, last.1)
                    {
                        row[i] = px;
                        reused_row[i] = true;
                        c[2] += 1;
                        continue;
                    }
                    let r = tracer
                        .layer
                        .march(tracer.ctx, view.eye, dir, &spans, jitter_of(i));
                    row[i] = CloudPixel::from(&r);
                    c[0] += 1;
                    c[1] += u64::from(r.density_samples);
                }
            }
            c
        })
        .reduce(|| [0; 3], |a, b| std::array::from_fn(|k| a[k] + b[k]));
    for (k, (pixels, reused)) in parts.iter_mut().zip(&reused).enumerate() {
        clamp_to_fresh_neighbours(&hist[k], w, h, reused, pixels);
    }
    let [front, behind] = parts;
    FarClouds {
        front,
        behind,
        view_rays: counts[0],
        density_samples: counts[1],
        reprojected: counts[2],
    }
}

/// Every pixel marched (no adaptive sampling): the pixels, rays and density samples.
fn every_pixel(
    tracer: &FarTracer<'_>,
    w: usize,
    h: usize,
    cancel: &AtomicBool,
) -> (Vec<CloudPixel>, u64, u64) {
    let rows: Vec<(Vec<CloudPixel>, u64, u64)> = (0..h)
        .into_par_iter()
        .map(|j| {
            let (mut rays, mut samples) = (0u64, 0u64);
            if cancel.load(Ordering::Relaxed) {
                return (vec![CloudPixel::CLEAR; w], 0, 0);
            }
            let row = (0..w)
                .map(|i| match tracer.segment(i, j) {
                    Some(seg) => {
                        let r = tracer.march(i, j, seg);
                        rays += 1;
                        samples += u64::from(r.density_samples);
                        CloudPixel::from(&r)
                    }
                    None => CloudPixel::CLEAR,
                })
                .collect();
            (row, rays, samples)
        })
        .collect();
    let mut out = Vec::with_capacity(w * h);
    let (mut rays, mut samples) = (0, 0);
    for (row, r, s) in rows {
        out.extend(row);
        rays += r;
        samples += s;
    }
    (out, rays, samples)
}

/// `color = L + T · color` for every pixel of `layer`, the clouds seen through the air.
pub(in crate::render) fn composite(
    layer: &[CloudPixel],
    width: usize,
    color: &mut [Vec3],
    aerial: Option<(&AerialPerspective, &crate::camera::View)>,
) {
    // A part with no cloud anywhere is left empty (see `upsampled`).
    if layer.is_empty() {
        return;
    }
    color
        .par_chunks_mut(width.max(1))
        .zip(layer.par_chunks(width.max(1)))
        .enumerate()
        .for_each(|(j, (row, cloud))| {
            for (i, (px, c)) in row.iter_mut().zip(cloud).enumerate() {
                // A span without cloud leaves the pixel as it was (and its air is the air
                // already applied behind it).
                if c.transmittance < 1.0 {
                    *px = c.seen_through(aerial, i as f32 + 0.5, j as f32 + 0.5)
                        + *px * c.transmittance;
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    #[test]
    fn coarse_pixels_hold_one_surface_or_none() {
        let fine = View::new(&Scene::default().camera, 4, 2);
        let coarse = View::new(&Scene::default().camera, 2, 1);
        // Left block: sky and terrain (mixed). Right block: one hill at depths 1000–1100 m.
        let inv = [
            0.0,
            1e-3,
            1.0 / 1000.0,
            1.0 / 1100.0,
            0.0,
            0.0,
            1.0 / 1050.0,
            1.0 / 1000.0,
        ];
        let c = coarse_inv_depth(&fine, &coarse, &inv);
        assert_eq!(c[0], -1.0);
        let mean = (1.0 / 1000.0 + 1.0 / 1100.0 + 1.0 / 1050.0 + 1.0 / 1000.0) / 4.0;
        assert!((c[1] - mean).abs() < 1e-9, "{c:?}");
        // All sky, and a hill in front of a far one (more than the edge ratio apart).
        let sky = coarse_inv_depth(&fine, &coarse, &[0.0; 8]);
        assert_eq!(sky, vec![0.0, 0.0]);
        let two = [1e-3, 1e-3, 1e-4, 1e-4, 1e-3, 1e-3, 1e-4, 1e-4];
        assert_eq!(coarse_inv_depth(&fine, &coarse, &two), vec![1e-3, 1e-4]);
    }

    #[test]
    fn fine_pixels_take_only_coarse_pixels_of_their_surface() {
        // A 3 × 2 coarse grid: sky on the left column, a hill at 1 km in the middle, a
        // mixed pixel on the right (top) and a far hill at 10 km (bottom).
        let (cw, ch) = (3, 2);
        let grid = [0.0, 1e-3, -1.0, 0.0, 1e-3, 1e-4];
        // Between all four left pixels: a sky pixel takes the sky ones only, half each.
        let (taps, total) = surface_taps(&grid, cw, ch, 0.5, 0.5, 0.0);
        let used: Vec<(usize, f32)> = taps.into_iter().filter(|t| t.1 > 0.0).collect();
        assert_eq!(used.iter().map(|t| t.0).collect::<Vec<_>>(), vec![0, 3]);
        assert!((used[0].1 / total - 0.5).abs() < 1e-3);
        // A hill pixel there takes the hill's two pixels.
        let (taps, total) = surface_taps(&grid, cw, ch, 0.5, 0.5, 1.05e-3);
        let used: Vec<usize> = taps.iter().filter(|t| t.1 > 0.0).map(|t| t.0).collect();
        assert_eq!(used, vec![1, 4]);
        assert!(total > 0.0);
        // On the right: never the mixed pixel; the far hill only for the far hill.
        let (taps, _) = surface_taps(&grid, cw, ch, 1.5, 0.5, 1e-4);
        let used: Vec<usize> = taps.iter().filter(|t| t.1 > 0.0).map(|t| t.0).collect();
        assert_eq!(used, vec![5]);
        // A surface no neighbour shows: no taps, the pixel marches itself.
        assert_eq!(surface_taps(&grid, cw, ch, 1.5, 0.5, 0.5).1, 0.0);
        // One surface everywhere: the bilinear weights (plus the floor), at the grid's edges
        // clamped to it.
        let flat = [1e-3; 6];
        let (taps, total) = surface_taps(&flat, cw, ch, 0.25, 0.75, 1e-3);
        let w: Vec<f32> = taps.iter().map(|t| t.1 / total).collect();
        let expect = [0.75 * 0.25, 0.25 * 0.25, 0.75 * 0.75, 0.25 * 0.75];
        for (a, b) in w.iter().zip(expect) {
            assert!((a - b).abs() < 1e-3, "{w:?}");
        }
        let (taps, total) = surface_taps(&flat, cw, ch, -3.0, 9.0, 1e-3);
        assert!(total > 0.0 && taps.iter().all(|t| t.0 < 6));
    }
}
