//! The per-pixel march of the cloud layer: each pixel's view ray through the cloud box,
//! bounded by the terrain's depth, or reprojected from the last preview where temporal reuse
//! allows.

use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use super::layer::{CloudLayer, CloudPixel};
use super::temporal::{Reprojection, clamp_to_fresh_neighbours};
use crate::camera::View;
use crate::math::pixel_jitter;
use crate::render::{FrameProgress, filled};
use crate::volume::march::MarchContext;

/// Where the view ray of a pixel runs inside the cloud box, bounded by the terrain, in view
/// depths along the direction scaled to unit view depth ([`View::depth_dir`]). Adaptive
/// sampling needs every pixel's span but marches few of them, so the normalized ray (a square
/// root and a division more) is made only for those that are marched.
#[derive(Clone, Copy, Debug)]
pub(in crate::render) struct PixelSegment {
    /// The pixel's direction with `forward · d = 1`.
    pub(in crate::render) depth_dir: glam::Vec3A,
    /// View depths of the box entry and exit (entry < exit).
    pub(in crate::render) depth0: f32,
    pub(in crate::render) depth1: f32,
}

impl PixelSegment {
    /// The pixel `(i, j)`'s segment (`inv_depth` = 1 / the terrain's view depth at the pixel,
    /// 0 where there is none); `None` when the ray does not meet the box in front of the
    /// terrain.
    #[inline]
    pub(in crate::render) fn of_pixel(
        view: &View,
        ctx: &MarchContext<'_>,
        inv_depth: f32,
        i: usize,
        j: usize,
    ) -> Option<PixelSegment> {
        Self::at(view, ctx, inv_depth, i as f32 + 0.5, j as f32 + 0.5)
    }

    /// [`PixelSegment::of_pixel`] through the continuous image position `(x, y)` (pixels).
    #[inline]
    pub(in crate::render) fn at(
        view: &View,
        ctx: &MarchContext<'_>,
        inv_depth: f32,
        x: f32,
        y: f32,
    ) -> Option<PixelSegment> {
        let depth_dir = view.depth_dir_at(x, y);
        let (depth0, mut depth1) =
            ctx.medium
                .bounds
                .intersect_lanes(view.eye.into(), depth_dir, f32::INFINITY)?;
        // The terrain bounds the ray at its view depth (a division only where it does).
        if inv_depth > 0.0 && depth1 * inv_depth > 1.0 {
            depth1 = 1.0 / inv_depth;
        }
        (depth1 > depth0).then_some(PixelSegment {
            depth_dir,
            depth0,
            depth1,
        })
    }

    /// Length of the ray inside the box (m).
    #[inline]
    pub(in crate::render) fn span_m(&self) -> f32 {
        (self.depth1 - self.depth0) * self.depth_dir.length()
    }

    /// The normalized view ray and the box entry and exit distances along it (m).
    #[inline]
    pub(in crate::render) fn ray(&self, view: &View) -> (crate::math::Ray, f32, f32) {
        let len = self.depth_dir.length();
        let ray = crate::math::Ray {
            origin: view.eye,
            dir: (self.depth_dir * len.recip()).into(),
        };
        (ray, self.depth0 * len, self.depth1 * len)
    }
}

/// Marches every pixel's view ray through the cloud box, bounded by the terrain's depth
/// (`inv_depth` = 1/view depth, 0 where no terrain); only inside `footprint` when given.
pub(in crate::render) fn march_cloud_layer(
    view: &View,
    ctx: &MarchContext<'_>,
    inv_depth: &[f32],
    footprint: Option<[u32; 4]>,
    history: Option<&Reprojection<'_>>,
    cancel: &AtomicBool,
    progress: &FrameProgress,
) -> CloudLayer {
    let (w, h) = (view.width as usize, view.height as usize);
    let [x0, x1, y0, y1] = footprint.unwrap_or([0, view.width, 0, view.height]);
    progress.announce(u64::from(y1.saturating_sub(y0)));
    let mut pixels = filled(CloudPixel::CLEAR, w * h);
    let mut reused = vec![false; w * h];
    let counts: [u64; 4] = pixels
        .par_chunks_mut(w)
        .zip(inv_depth.par_chunks(w))
        .zip(reused.par_chunks_mut(w))
        .enumerate()
        .filter(|(j, _)| (y0..y1).contains(&(*j as u32)))
        .map(|(j, ((row, depth), reused_row))| {
            let mut c = [0u64; 4];
            if cancel.load(Ordering::Relaxed) {
                return c;
            }
            for i in x0 as usize..x1 as usize {
                let Some(seg) = PixelSegment::of_pixel(view, ctx, depth[i], i, j) else {
                    continue;
                };
                let (ray, t0, t1) = seg.ray(view);
                if let Some(hist) = history
                    && !hist.marches(i, j)
                    && let Some(px) = hist.lookup(i, j, &ray, t0, t1)
                {
                    row[i] = px;
                    reused_row[i] = true;
                    c[3] += 1;
                    continue;
                }
                let r = ctx.march(&ray, t0, t1, pixel_jitter(i as u32, j as u32, 0));
                row[i] = CloudPixel::from(&r);
                c[0] += 1;
                c[1] += r.density_samples as u64;
                c[2] += r.light_samples as u64;
            }
            progress.advance(1);
            c
        })
        .reduce(|| [0; 4], |a, b| std::array::from_fn(|k| a[k] + b[k]));
    if let Some(hist) = history {
        clamp_to_fresh_neighbours(hist, w, h, &reused, &mut pixels);
    }
    CloudLayer {
        width: w,
        pixels,
        view_rays: counts[0],
        density_samples: counts[1],
        light_samples: counts[2],
        reprojected: counts[3],
        interpolated: 0,
    }
}
