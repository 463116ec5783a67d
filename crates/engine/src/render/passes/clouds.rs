//! The cloud pass: the cloud layer (in-scattered radiance and transmittance per pixel) marched
//! through the box bounded by the terrain's depth — every pixel, adaptively, or reprojected
//! from the last preview — and composited over the background as `L_clouds + T_view · L_bg`.
//! The layer does not depend on the terrain's colour, so it is kept and reused when only that
//! (or the exposure) changed.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use glam::Vec3;

use super::super::cache::{Cache, CacheEvent, CloudLayerKey, Skip};
use super::super::clouds::adaptive::{adaptive_stride, march_adaptive};
use super::super::clouds::layer::CloudLayer;
use super::super::clouds::march::march_cloud_layer;
use super::super::clouds::temporal::{CloudHistory, INTERLEAVE};
use super::super::frame::FrameContext;
use super::super::setup::CloudsToDraw;
use super::super::{FrameStats, Pass, Quality, RenderManager};
use crate::scene::Integrator;
use crate::volume::march::MarchContext;

impl RenderManager {
    /// Composites the clouds of this frame over `color` (terrain and sky); returns the cloud
    /// layer composited, if any.
    pub(in crate::render) fn cloud_pass(
        &mut self,
        frame: &FrameContext<'_>,
        ctx: Option<&MarchContext<'_>>,
        clouds: &CloudsToDraw,
        inv_depth: &[f32],
        color: &mut [Vec3],
        stats: &mut FrameStats,
    ) -> Option<Arc<CloudLayer>> {
        let FrameContext {
            scene,
            view,
            quality,
            cancel,
            progress,
            aerial,
        } = *frame;
        let cancelled = || cancel.load(Ordering::Relaxed);
        let clouds_culled = scene.render.skip_empty
            && ctx.is_some_and(|c| view.outside_frustum(c.medium.bounds.min, c.medium.bounds.max));
        match (ctx, clouds) {
            (Some(_), _) if clouds_culled => stats.passes_skipped.push(Skip::CloudsOutsideFrame),
            (Some(ctx), _) => {
                let key = CloudLayerKey::new(scene, quality, self.reference_refinement);
                let layer = match &self.cloud_layer {
                    Some((k, layer)) if *k == key => {
                        stats.caches.push((Cache::CloudLayer, CacheEvent::Hit));
                        stats.passes_skipped.push(Skip::CloudLayerReused);
                        layer.clone()
                    }
                    _ => {
                        let footprint = if scene.render.skip_empty {
                            view.screen_footprint(ctx.medium.bounds.min, ctx.medium.bounds.max)
                        } else {
                            None
                        };
                        let temporal = quality == Quality::Preview
                            && scene.render.integrator == Integrator::Fast
                            && scene.render.temporal_reuse;
                        let history_key = temporal.then(|| CloudHistory::key_of(scene));
                        let reuse = match (&self.history, &history_key) {
                            (Some(h), Some(k)) => h.reprojection(k, view, scene),
                            _ => None,
                        };
                        let tolerance = scene.render.adaptive_tolerance as f32;
                        let stride = adaptive_stride(view.height as usize);
                        let adaptive = scene.render.integrator == Integrator::Fast
                            && tolerance > 0.0
                            && stride > 1
                            && reuse.is_none();
                        let layer = Arc::new(if adaptive {
                            march_adaptive(
                                view, ctx, inv_depth, footprint, stride, tolerance, cancel,
                            )
                        } else {
                            march_cloud_layer(
                                view,
                                ctx,
                                inv_depth,
                                footprint,
                                reuse.as_ref(),
                                cancel,
                                progress,
                            )
                        });
                        let phase = reuse.as_ref().map_or(0, |r| r.phase_index + 1);
                        if let Some(k) = history_key
                            && !cancelled()
                        {
                            self.history = Some(CloudHistory {
                                key: k,
                                view: *view,
                                time: scene.render.time,
                                wind: scene.clouds.wind_velocity().as_vec3(),
                                phase: phase % INTERLEAVE.len(),
                                layer: layer.clone(),
                            });
                        }
                        stats.pixels_reprojected = layer.reprojected;
                        stats.pixels_interpolated = layer.interpolated;
                        if layer.reprojected > 0 {
                            stats
                                .passes_skipped
                                .push(Skip::CloudsReprojected(layer.reprojected));
                        }
                        stats.view_rays = layer.view_rays;
                        stats.density_samples = layer.density_samples;
                        stats.light_samples += layer.light_samples;
                        stats.caches.push((Cache::CloudLayer, CacheEvent::Rebuilt));
                        stats.passes_run.push(Pass::Clouds);
                        if !cancelled() {
                            self.cloud_layer = Some((key, layer.clone()));
                        }
                        layer
                    }
                };
                layer.composite_over(color, aerial.map(|a| (a, view)));
                return Some(layer);
            }
            (None, CloudsToDraw::Nothing(why)) => stats.passes_skipped.push(Skip::NoClouds(*why)),
            (None, CloudsToDraw::Unreadable(why)) => {
                stats
                    .passes_skipped
                    .push(Skip::CloudsUnreadable(why.clone()));
            }
            // The light pass builds a medium for every source: nothing to skip or draw.
            (None, CloudsToDraw::Draw(_)) => {}
        }
        None
    }
}
