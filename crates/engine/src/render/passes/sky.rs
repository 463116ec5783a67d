//! The sky pass: the atmosphere's background radiance where no terrain was drawn. The
//! background of a pixel depends on its ray and the sky only, so for the same camera, size and
//! sky the last frame's values are copied (a new moment of the clouds under a still camera).

use std::sync::atomic::Ordering;

use glam::Vec3;
use rayon::prelude::*;

use super::super::cache::{Cache, CacheEvent, SkyKey, SkyPass, SkyPassKey};
use super::super::frame::FrameContext;
use super::super::{FrameStats, Pass, Quality, RenderManager};
use super::terrain::antialiased;
use crate::raster::{EDGE_SAMPLES, EdgeSamples};
use crate::sky::Sky;

/// Columns between exact sky evaluations in a preview (linear in between): the orbit camera
/// has no roll, so rows run along the horizon, where the sky varies slowly; the error this
/// leaves is in `docs/performance.md`, and a test bounds it.
pub const PREVIEW_SKY_STRIDE: usize = 16;

impl RenderManager {
    /// Fills `color` with the sky wherever the terrain left it empty (`inv_depth` 0).
    pub(in crate::render) fn sky_pass(
        &mut self,
        frame: &FrameContext<'_>,
        sky: &Sky,
        inv_depth: &[f32],
        color: &mut [Vec3],
        stats: &mut FrameStats,
    ) {
        let FrameContext {
            scene,
            view,
            quality,
            cancel,
            ..
        } = *frame;
        let cancelled = || cancel.load(Ordering::Relaxed);
        let (w, h) = (view.width, view.height);
        let n = w as usize * h as usize;
        let sky_key = SkyPassKey {
            camera: scene.camera.clone(),
            size: (w, h),
            sky: SkyKey::of(scene),
            quality,
            antialias: antialiased(scene, quality),
        };
        let cached = self.sky_pass.take().filter(|p| p.key == sky_key);
        // Anti-aliased, the pixels that may see part of the sun disk average it over their
        // 4 × 4 sub-samples (the sky itself is smooth at that scale): its rim is the sharpest
        // edge of the picture, a hundred thousand times the sky's radiance.
        let pixel_rad = 2.0 * view.tan_half_fov_y / h.max(1) as f32;
        let sun_rim = |i: usize, j: usize, dir: Vec3| -> Option<Vec3> {
            if !sky_key.antialias || !sky.near_sun_disk(dir, 2.0 * pixel_rad) {
                return None;
            }
            let disk = (0..EDGE_SAMPLES)
                .map(|k| {
                    let (x, y) = EdgeSamples::sample_position(i as u32, j as u32, k);
                    sky.sun_disk(view.ray_at(x, y).dir)
                })
                .sum::<Vec3>();
            Some(sky.view_radiance(dir) + disk / EDGE_SAMPLES as f32)
        };
        let hit = cached.is_some();
        let mut computed = vec![false; n];
        color
            .par_chunks_mut(w as usize)
            .zip(inv_depth.par_chunks(w as usize))
            .zip(computed.par_chunks_mut(w as usize))
            .enumerate()
            .for_each(|(j, ((row, depth), done))| {
                let dir = |i: usize| view.ray(i as u32, j as u32).dir;
                // Preview: the sky's radiance every `PREVIEW_SKY_STRIDE` columns, linear in
                // between (the orbit camera has no roll, so rows run along the horizon and the
                // sky varies slowly along them); the sun disk stays exact per pixel.
                let mut span = (usize::MAX, Vec3::ZERO, Vec3::ZERO, 1.0f32);
                let mut interpolated = |i: usize| {
                    let i0 = i / PREVIEW_SKY_STRIDE * PREVIEW_SKY_STRIDE;
                    if span.0 != i0 {
                        let i1 = (i0 + PREVIEW_SKY_STRIDE).min(w as usize - 1);
                        let a = sky.view_radiance(dir(i0));
                        let b = if i1 > i0 {
                            sky.view_radiance(dir(i1))
                        } else {
                            a
                        };
                        span = (i0, a, b, (i1 - i0).max(1) as f32);
                    }
                    span.1.lerp(span.2, (i - i0) as f32 / span.3)
                };
                for (i, (c, d)) in row.iter_mut().zip(depth).enumerate() {
                    if *d > 0.0 {
                        continue;
                    }
                    let k = j * w as usize + i;
                    *c = match &cached {
                        Some(p) if p.computed[k] => p.background[k],
                        _ if quality == Quality::Preview => interpolated(i) + sky.sun_disk(dir(i)),
                        _ => {
                            let d = dir(i);
                            sun_rim(i, j, d).unwrap_or_else(|| sky.background(d))
                        }
                    };
                    done[i] = true;
                }
            });
        if hit {
            stats.caches.push((Cache::SkyPass, CacheEvent::Hit));
            self.sky_pass = cached;
        } else {
            stats.caches.push((Cache::SkyPass, CacheEvent::Rebuilt));
            if !cancelled() {
                // Copied on both threads: a few MB a frame while the camera moves.
                let mut background = Vec::with_capacity(color.len());
                background.par_extend(color.par_iter().copied());
                self.sky_pass = Some(SkyPass {
                    key: sky_key,
                    background,
                    computed,
                });
            }
        }
        stats.passes_run.push(Pass::Sky);
    }
}
