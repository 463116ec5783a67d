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
        let inv = self.inv_depth[j * self.w + i];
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
/// (`render.adaptive_tolerance`), or, given the last preview's `history`, one pixel of each
/// 2 × 2 block with the others reprojected from it as the box's previews do. `None` when
/// cancelled.
pub(in crate::render) fn march_far_clouds(
    frame: &FrameContext<'_>,
    layer: &HorizonLayer,
    ctx: &MarchContext<'_>,
    inv_depth: &[f32],
    history: Option<&FarHistory>,
    cancel: &AtomicBool,
) -> Option<FarClouds> {
    let view = frame.view;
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
                let depth_dir = view.depth_dir_at(i as f32 + 0.5, j as f32 + 0.5);
                let len = depth_dir.length();
                let dir = Vec3::from(depth_dir / len);
                let inv = tracer.inv_depth[j * w + i];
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
                    row[i] = CloudPixel {
                        radiance: r.radiance,
                        transmittance: r.transmittance,
                        depth: r.depth,
                    };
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
                        CloudPixel {
                            radiance: r.radiance,
                            transmittance: r.transmittance,
                            depth: r.depth,
                        }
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
