//! Temporal reuse between previews: each preview marches one pixel of every 2 × 2 block and
//! reprojects the other three from the last preview's cloud layer, moved by the wind and
//! clamped to the freshly marched neighbours.

use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;

use super::layer::{CloudLayer, CloudPixel};
use crate::camera::View;
use crate::render::cache::CloudLayerKey;
use crate::render::{Quality, filled};
use crate::scene::Scene;

/// Clamps every reprojected pixel's radiance (per channel) and transmittance to the range of
/// the pixels marched this frame in its 3 × 3 neighbourhood (two to four of them: one pixel of
/// each 2 × 2 block is marched). Where the reprojection brought over something the current frame
/// does not show nearby — a cloud edge seen from a moved camera, a wrong depth — the clamp
/// removes it; in smooth regions it changes nothing (the neighbourhood clamp of temporal
/// antialiasing).
pub(in crate::render) fn clamp_to_fresh_neighbours(
    hist: &Reprojection<'_>,
    w: usize,
    h: usize,
    reused: &[bool],
    pixels: &mut [CloudPixel],
) {
    // The clamp reads only the pixels marched this frame, one of each 2 × 2 block, and never
    // writes them: a quarter-size copy of their radiance and transmittance is all it needs,
    // and far cheaper than a copy of the whole layer.
    let (px, py) = hist.phase;
    let (cw, ch) = (
        w.saturating_sub(px).div_ceil(2),
        h.saturating_sub(py).div_ceil(2),
    );
    let mut fresh = filled((Vec3::ZERO, 0.0f32), cw * ch);
    fresh
        .par_chunks_mut(cw.max(1))
        .enumerate()
        .for_each(|(r, out)| {
            let row = &pixels[(py + 2 * r) * w..][..w];
            for (o, p) in out.iter_mut().zip(row.iter().skip(px).step_by(2)) {
                *o = (p.radiance, p.transmittance);
            }
        });
    pixels.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        for i in 0..w {
            if !reused[j * w + i] {
                continue;
            }
            let (mut l_lo, mut l_hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
            let (mut t_lo, mut t_hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for y in j.saturating_sub(1)..(j + 2).min(h) {
                for x in i.saturating_sub(1)..(i + 2).min(w) {
                    if hist.marches(x, y) {
                        let (radiance, transmittance) = fresh[(y - py) / 2 * cw + (x - px) / 2];
                        l_lo = l_lo.min(radiance);
                        l_hi = l_hi.max(radiance);
                        t_lo = t_lo.min(transmittance);
                        t_hi = t_hi.max(transmittance);
                    }
                }
            }
            if t_lo <= t_hi {
                row[i].radiance = row[i].radiance.clamp(l_lo, l_hi);
                row[i].transmittance = row[i].transmittance.clamp(t_lo, t_hi);
            }
        }
    });
}

/// Interleaved pixels of temporal reuse: a preview frame marches one pixel of every 2 × 2
/// block, in this order over four frames, and reprojects the other three from the last
/// preview.
pub(in crate::render) const INTERLEAVE: [(usize, usize); 4] = [(0, 0), (1, 1), (1, 0), (0, 1)];

/// The last preview's cloud layer and where it was seen from: the source of temporal reuse.
/// `L` is what was kept: the box's [`CloudLayer`], or the far layer's two parts.
pub(in crate::render) struct CloudHistory<L = Arc<CloudLayer>> {
    /// The frame's scene with the camera and the time left out.
    pub(in crate::render) key: CloudLayerKey,
    pub(in crate::render) view: View,
    pub(in crate::render) time: f64,
    pub(in crate::render) wind: Vec3,
    /// Position in [`INTERLEAVE`] of the pixels that frame marched.
    pub(in crate::render) phase: usize,
    pub(in crate::render) layer: L,
}

/// How a preview frame reuses the last one: the pixels of this frame's phase are marched, the
/// others are looked up where their cloud was in the last frame, moved by the wind.
pub(in crate::render) struct Reprojection<'a> {
    pub(in crate::render) prev: &'a View,
    /// The last frame's pixels.
    pub(in crate::render) pixels: &'a [CloudPixel],
    /// The wind's displacement of the clouds since the last frame (world metres).
    pub(in crate::render) drift: Vec3,
    pub(in crate::render) phase: (usize, usize),
    /// Index of `phase` in [`INTERLEAVE`].
    pub(in crate::render) phase_index: usize,
}

impl CloudHistory {
    /// What a history is kept under: the scene without its camera and time.
    pub(in crate::render) fn key_of(scene: &Scene) -> CloudLayerKey {
        let mut s = scene.clone();
        s.camera = Scene::default().camera;
        s.render.time = 0.0;
        CloudLayerKey::new(&s, Quality::Preview, 0.0)
    }

    /// How the box's frame of `scene` seen through `view` reuses this one, if it can
    /// ([`CloudHistory::reusable`]).
    pub(in crate::render) fn reprojection(
        &self,
        key: &CloudLayerKey,
        view: &View,
        scene: &Scene,
    ) -> Option<Reprojection<'_>> {
        self.reusable(key, view, scene)
            .then(|| self.reprojection_of(&self.layer.pixels, scene))
    }
}

impl<L> CloudHistory<L> {
    /// Whether the frame of `scene` seen through `view` can reuse this one: the same scene
    /// but for the camera and the time, the same image size, at most `TEMPORAL_MAX_GAP_S`
    /// apart in time and with the eye moved by at most `TEMPORAL_MAX_EYE_MOVE` of its
    /// distance to the pivot.
    pub(in crate::render) fn reusable(
        &self,
        key: &CloudLayerKey,
        view: &View,
        scene: &Scene,
    ) -> bool {
        let dt = scene.render.time - self.time;
        let moved = (view.eye - self.view.eye).length();
        self.key == *key
            && (self.view.width, self.view.height) == (view.width, view.height)
            && dt.abs() <= TEMPORAL_MAX_GAP_S
            && moved <= TEMPORAL_MAX_EYE_MOVE * scene.camera.distance as f32
    }

    /// The reprojection of `pixels`, kept in this history, into the frame of `scene`.
    pub(in crate::render) fn reprojection_of<'a>(
        &'a self,
        pixels: &'a [CloudPixel],
        scene: &Scene,
    ) -> Reprojection<'a> {
        let dt = scene.render.time - self.time;
        Reprojection {
            prev: &self.view,
            pixels,
            drift: self.wind * dt as f32,
            phase: INTERLEAVE[self.phase],
            phase_index: self.phase,
        }
    }
}

/// Fixed-point iterations of the reprojected depth (1 = the last frame's depth at this pixel).
const REPROJECTION_ITERATIONS: usize = 1;

/// Temporal reuse applies between previews at most this far apart in scene time (s).
pub const TEMPORAL_MAX_GAP_S: f64 = 1.0;
/// … and with the eye moved by at most this fraction of the camera distance.
pub const TEMPORAL_MAX_EYE_MOVE: f32 = 0.1;

impl Reprojection<'_> {
    pub(in crate::render) fn marches(&self, i: usize, j: usize) -> bool {
        (i & 1, j & 1) == self.phase
    }

    /// The last frame's (radiance, transmittance, depth) for this frame's pixel `(i, j)`,
    /// whose ray meets the cloud box over `[t0, t1]`; `None` when that point was outside
    /// the last frame or its box (then the pixel is marched).
    ///
    /// The cloud point is the ray at the last frame's depth for this pixel (one fixed-point
    /// step: a second one barely changes the result, see `REPROJECTION_ITERATIONS`); the
    /// point moved by `drift` since the last frame, so the last frame saw it at `p − drift`.
    /// Radiance and transmittance are
    /// interpolated bilinearly, the depth is taken from the nearest pixel (depths of
    /// neighbouring pixels can belong to different clouds).
    pub(in crate::render) fn lookup(
        &self,
        i: usize,
        j: usize,
        ray: &crate::math::Ray,
        t0: f32,
        t1: f32,
    ) -> Option<CloudPixel> {
        let (w, h) = (self.prev.width as usize, self.prev.height as usize);
        let last = self.pixels;
        let mut z = last[j * w + i].depth;
        if z <= 0.0 {
            z = 0.5 * (t0 + t1);
        }
        let mut out = None;
        for _ in 0..REPROJECTION_ITERATIONS {
            let p = ray.at(z.clamp(t0, t1)) - self.drift;
            let clip = self.prev.clip_from_view(self.prev.to_view(p));
            if clip.z.is_nan() || clip.z <= crate::raster::NEAR_M {
                return None;
            }
            let (sx, sy) = self.prev.screen_from_clip(clip);
            let (fx, fy) = (sx - 0.5, sy - 0.5);
            if !(fx >= 0.0 && fy >= 0.0 && fx <= (w - 1) as f32 && fy <= (h - 1) as f32) {
                return None;
            }
            let (xa, ya) = (
                (fx as usize).min(w.saturating_sub(2)),
                (fy as usize).min(h.saturating_sub(2)),
            );
            let (xb, yb) = ((xa + 1).min(w - 1), (ya + 1).min(h - 1));
            let (ax, ay) = (fx - xa as f32, fy - ya as f32);
            let near = (if ay < 0.5 { ya } else { yb }) * w + if ax < 0.5 { xa } else { xb };
            let zn = last[near].depth;
            if zn <= 0.0 {
                // The last frame's ray there missed the box: no cloud to bring over.
                return None;
            }
            // That cloud point, now (moved by the wind), as a distance along this ray.
            let (xn, yn) = ((near % w) as u32, (near / w) as u32);
            let zn = (self.prev.ray(xn, yn).at(zn) + self.drift - ray.origin).length();
            let [k00, k10, k01, k11] = [ya * w + xa, ya * w + xb, yb * w + xa, yb * w + xb];
            let wts = [
                (1.0 - ax) * (1.0 - ay),
                ax * (1.0 - ay),
                (1.0 - ax) * ay,
                ax * ay,
            ];
            let mut px = CloudPixel {
                radiance: Vec3::ZERO,
                transmittance: 0.0,
                depth: zn,
            };
            for (k, wt) in [k00, k10, k01, k11].into_iter().zip(wts) {
                let c = &last[k];
                px.radiance += c.radiance * wt;
                px.transmittance += c.transmittance * wt;
            }
            out = Some(px);
            z = zn;
        }
        out
    }
}
