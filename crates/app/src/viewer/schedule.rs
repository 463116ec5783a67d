//! The render schedule: what to render next — a resize, an animation step, a preview while
//! interacting, the progressive refinements when input stops, or nothing.

use super::*;

impl ViewerApp {
    /// Decides what to render next: resize, animation step, preview while interacting, one
    /// full-quality refinement when input stops, nothing when nothing changed.
    pub(super) fn schedule_render(&mut self, ctx: &egui::Context, now: Instant) {
        // The scene's resolution × the viewer's render scale; a pending screenshot wants the
        // scene's own.
        let scale = if self.pending_screenshot.is_some() {
            1.0
        } else {
            self.view.resolution_scale.clamp(0.1, 1.0)
        };
        let animating = self.animating() && self.pending_screenshot.is_none();
        if animating {
            if !self.worker.is_busy() {
                if let Some(t) = self.last_anim {
                    let dt = now.duration_since(t).as_secs_f64().min(0.5)
                        * self.view.animation_speed as f64;
                    self.execute(Command::AdvanceTime(dt));
                }
                self.last_anim = Some(now);
            }
        } else {
            self.last_anim = None;
        }
        let settling = self
            .last_input
            .map(|t| now.duration_since(t) < SETTLE)
            .unwrap_or(false);
        let pointer_down = ctx.input(|i| i.pointer.any_down());
        let quality = if settling
            || animating
            || (pointer_down
                && self
                    .last_input
                    .is_some_and(|t| now.duration_since(t) < SETTLE * 4))
        {
            Quality::Preview
        } else {
            Quality::Full
        };
        let mut key = FrameKey {
            scene: self.facade.scene(),
            quality,
            refined: false,
            samples: 0,
            scale_bits: scale.to_bits(),
        };
        // Progressive refinement: once the full frame of this scene is on screen, if it
        // interpolated pixels (adaptive sampling), the same frame with every cloud pixel
        // marched follows.
        if quality == Quality::Full
            && self.shown.as_ref().is_some_and(|s| {
                s.quality == Quality::Full
                    && s.scene == key.scene
                    && (s.refined || {
                        self.latest
                            .as_ref()
                            .is_some_and(|f| f.stats.pixels_interpolated > 0)
                    })
            })
        {
            key.refined = true;
        }
        // Progressive path tracing: while the full frame of this scene on screen has fewer
        // than `render.spp` samples, ask for the next batch (the worker's manager continues
        // the same accumulation).
        if quality == Quality::Full
            && key.scene.render.integrator == Integrator::Path
            && let Some(shown) = self.shown.as_ref()
            && shown.quality == Quality::Full
            && shown.scene == key.scene
        {
            let done = self.latest.as_ref().map_or(0, |f| f.stats.spp);
            key.samples = if done < key.scene.render.spp {
                done
            } else {
                shown.samples
            };
        }
        let already = self.shown.as_ref() == Some(&key)
            || self.in_flight.back().map(|(_, k)| k) == Some(&key);
        // A full frame also satisfies a preview request of the same scene.
        let full_shown = quality == Quality::Preview
            && self
                .shown
                .as_ref()
                .is_some_and(|s| s.quality == Quality::Full && s.scene == key.scene);
        if !already && !full_shown {
            let scene = match quality {
                Quality::Preview => preview_scene(&key.scene, self.view.preview_scale * scale),
                Quality::Full if key.refined => preview_scene(&refined_scene(&key.scene), scale),
                Quality::Full => preview_scene(&key.scene, scale),
            };
            self.next_id += 1;
            self.worker.request(RenderRequest {
                id: self.next_id,
                scene,
                quality,
            });
            self.in_flight.push_back((self.next_id, key));
        }
        if settling {
            ctx.request_repaint_after(SETTLE);
        }
    }
}

/// The last stage of progressive refinement: every cloud pixel marched.
fn refined_scene(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    s.render.adaptive_tolerance = 0.0;
    s
}

/// Whether two scenes give the same picture apart from the image size (and apart from
/// adaptive sampling when `a` is the refined frame, which is `b`'s picture at its best).
pub(super) fn same_picture(a: &Scene, b: &Scene) -> bool {
    let mut a = a.clone();
    a.render.width = b.render.width;
    a.render.height = b.render.height;
    if a.render.adaptive_tolerance == 0.0 {
        a.render.adaptive_tolerance = b.render.adaptive_tolerance;
    }
    a == *b
}
