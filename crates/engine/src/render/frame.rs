//! One frame: the passes in pipeline order, each timed, and nothing else.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::Vec3;

use super::cache::CloudLayerKey;
use super::clouds::temporal::{CloudHistory, INTERLEAVE};
use super::passes::estimate::{Finished, estimate_error};
use super::passes::horizon::{coarse_view, composite, march_far_clouds};
use super::{Frame, FrameProgress, FrameStats, Quality, RenderManager, filled};
use crate::camera::View;
use crate::scene::{Integrator, Scene};
use crate::sky::aerial::AerialPerspective;
use std::sync::Arc;

/// What every pass of a frame reads: the scene, its view, the quality and the cancel flag.
#[derive(Clone, Copy)]
pub(super) struct FrameContext<'a> {
    pub scene: &'a Scene,
    pub view: &'a View,
    pub quality: Quality,
    pub cancel: &'a AtomicBool,
    pub progress: &'a FrameProgress,
    /// The air in front of the frame's surfaces and clouds (`None` without air, and until
    /// the light pass has run).
    pub aerial: Option<&'a AerialPerspective>,
}

/// The frame's air and view, as the composites take them.
fn air<'a>(frame: &FrameContext<'a>) -> Option<(&'a AerialPerspective, &'a View)> {
    frame.aerial.map(|a| (a, frame.view))
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl RenderManager {
    /// Renders `scene`; the flag says whether `cancel` was set meanwhile (then the frame is
    /// incomplete and nothing partial entered the caches).
    pub(super) fn render_frame(
        &mut self,
        scene: &Scene,
        quality: Quality,
        cancel: &AtomicBool,
        progress: &FrameProgress,
    ) -> (Frame, bool) {
        let (w, h) = (scene.render.width.max(1), scene.render.height.max(1));
        let n = w as usize * h as usize;
        let mut stats = FrameStats {
            width: w,
            height: h,
            integrator: scene.render.integrator.as_str().into(),
            threads: rayon::current_num_threads() as u64,
            ..Default::default()
        };
        let view = View::new(&scene.camera, w, h);
        let frame = FrameContext {
            scene,
            view: &view,
            quality,
            cancel,
            progress,
            aerial: None,
        };

        // 1. Setup: the caches that outlive frames.
        let t = Instant::now();
        let setup = self.setup(scene, quality, &mut stats);
        stats.setup_ms = ms_since(t);

        let t_frame = Instant::now();
        // 2. Light: the medium at this time, the sun-depth grid.
        let t = Instant::now();
        let light = self.light(scene, &setup, quality, &mut stats);
        let ctx = light.march_context(scene, &setup.sky, quality, self.reference_refinement);
        stats.light_ms = ms_since(t);

        // The air between the eye and what it sees.
        let t = Instant::now();
        let aerial = self.aerial(&frame, &setup, &light, &mut stats);
        let frame = FrameContext {
            aerial: aerial.as_deref(),
            ..frame
        };
        stats.aerial_ms = ms_since(t);

        // The frame's radiance buffer: terrain, then sky, then clouds over them.
        let mut color = filled(Vec3::ZERO, n);

        // The path tracer draws everything at once.
        if scene.render.integrator == Integrator::Path {
            let t = Instant::now();
            self.path_pass(&frame, &setup, &light, &mut color, &mut stats);
            stats.clouds_ms = ms_since(t);
        } else {
            // 3. Terrain.
            let t = Instant::now();
            let terrain =
                self.terrain(&frame, &setup, &light, ctx.as_ref(), &mut color, &mut stats);
            stats.terrain_ms = ms_since(t);
            // 1 / view depth of the terrain per pixel (0: none), which bounds the view rays.
            let no_terrain;
            let inv_depth: &[f32] = match &terrain {
                Some((v, _)) => &v.inv_depth,
                None => {
                    no_terrain = vec![0.0f32; n];
                    &no_terrain
                }
            };

            // 4. Sky, where no terrain was drawn.
            let t = Instant::now();
            self.sky_pass(&frame, &setup.sky, inv_depth, &mut color, &mut stats);
            stats.sky_ms = ms_since(t);

            // 5. The cloud layer beyond the box (`clouds.horizon`): what lies behind the box
            // over the terrain and sky now, what lies in front of it after the box's clouds.
            let t = Instant::now();
            let mut far_marched = false;
            let far = match (&light.horizon, ctx.as_ref()) {
                (Some(layer), Some(ctx)) => {
                    // Like the box's layer, kept while only the terrain's colour changes.
                    let key = CloudLayerKey::new(scene, quality, self.reference_refinement);
                    let far = match &self.far_clouds {
                        Some((k, f)) if *k == key => Some(f.clone()),
                        _ => {
                            // Previews reuse the last preview's far pixels as the box's do.
                            let temporal = quality == Quality::Preview
                                && scene.render.integrator == Integrator::Fast
                                && scene.render.temporal_reuse;
                            let history_key = temporal.then(|| CloudHistory::key_of(scene));
                            // Previews march the far layer at half their size, and keep
                            // that for the next one.
                            let history_view = match quality {
                                Quality::Preview => coarse_view(scene, &view),
                                Quality::Full => view,
                            };
                            let (marched, phase) = {
                                let history = match (&self.far_history, &history_key) {
                                    (Some(h), Some(k)) if h.reusable(k, &history_view, scene) => {
                                        Some(h)
                                    }
                                    _ => None,
                                };
                                let phase = history.map_or(0, |h| h.phase + 1) % INTERLEAVE.len();
                                let spare = match quality {
                                    Quality::Preview => self
                                        .far_clouds
                                        .take()
                                        .and_then(|(_, f)| Arc::try_unwrap(f).ok()),
                                    Quality::Full => None,
                                };
                                let f = march_far_clouds(
                                    &frame, layer, ctx, inv_depth, history, spare, cancel,
                                );
                                (f, phase)
                            };
                            marched.map(|(far, half)| {
                                let far = Arc::new(far);
                                far_marched = true;
                                self.far_clouds = Some((key, far.clone()));
                                if let Some(k) = history_key {
                                    self.far_history = Some(CloudHistory {
                                        key: k,
                                        view: history_view,
                                        time: scene.render.time,
                                        wind: scene.clouds.wind_velocity().as_vec3(),
                                        phase,
                                        layer: half.map_or_else(|| far.clone(), Arc::new),
                                    });
                                }
                                far
                            })
                        }
                    };
                    if let Some(f) = &far {
                        composite(&f.behind, w as usize, &mut color, air(&frame));
                    }
                    far
                }
                _ => None,
            };
            stats.horizon_ms = ms_since(t);

            // 6. The box's clouds, composited over terrain, sky and the far layer.
            let t = Instant::now();
            let layer = self.cloud_pass(
                &frame,
                ctx.as_ref(),
                &setup.clouds,
                inv_depth,
                &mut color,
                &mut stats,
            );
            stats.clouds_ms = ms_since(t);
            if let Some(far) = &far {
                let t = Instant::now();
                composite(&far.front, w as usize, &mut color, air(&frame));
                stats.horizon_ms += ms_since(t);
                if far_marched {
                    stats.view_rays += far.view_rays;
                    stats.density_samples += far.density_samples;
                    stats.pixels_reprojected += far.reprojected;
                }
            }

            // 7. Anti-aliasing: the terrain's edge pixels from their sub-samples.
            if let (Some((vis, colors)), Some(mesh)) = (&terrain, &setup.mesh)
                && !vis.edges.is_empty()
            {
                let t = Instant::now();
                self.antialias_pass(
                    &frame,
                    ctx.as_ref(),
                    &setup.sky,
                    mesh,
                    colors,
                    &vis.edges,
                    far.as_deref(),
                    &mut color,
                    &mut stats,
                );
                stats.antialias_ms = ms_since(t);
            }

            // 8. The frame's own error, from probe pixels rendered with the reference.
            if !cancel.load(Ordering::Relaxed) {
                let t = Instant::now();
                let done = Finished {
                    color: &color,
                    layer: layer.as_deref(),
                    terrain: terrain
                        .as_ref()
                        .and_then(|(v, _)| Some((&**v, setup.mesh.as_deref()?))),
                    far: far.as_deref(),
                    sky: &setup.sky,
                    light: &light,
                };
                estimate_error(&frame, &done, &mut stats);
                stats.estimate_ms = ms_since(t);
            }
        }
        stats.total_ms = ms_since(t_frame);
        log::debug!(
            "frame {w}×{h} {:?}: {:.1} ms (setup {:.1}, light {:.1}, terrain {:.1}, sky {:.1}, \
             clouds {:.1}, antialias {:.1}); caches {:?}; skipped {}",
            quality,
            stats.total_ms,
            stats.setup_ms,
            stats.light_ms,
            stats.terrain_ms,
            stats.sky_ms,
            stats.clouds_ms,
            stats.antialias_ms,
            stats.caches,
            stats
                .passes_skipped
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("; ")
        );
        let frame = Frame {
            width: w,
            height: h,
            radiance: color,
            stats,
        };
        (frame, cancel.load(Ordering::Relaxed))
    }
}
