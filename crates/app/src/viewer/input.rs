//! Mouse and keyboard: the canvas turns drags, the wheel and key presses into camera commands.

use super::*;

/// The largest rectangle of `width : height` centred in `canvas` (bars on two sides).
pub(super) fn letterbox(canvas: egui::Rect, width: u32, height: u32) -> egui::Rect {
    let aspect = width.max(1) as f32 / height.max(1) as f32;
    let size = if canvas.width() > canvas.height() * aspect {
        egui::vec2(canvas.height() * aspect, canvas.height())
    } else {
        egui::vec2(canvas.width(), canvas.width() / aspect)
    };
    egui::Rect::from_center_size(canvas.center(), size)
}

impl ViewerApp {
    /// The central canvas: shows the newest frame, turns mouse input into camera commands.
    /// Returns the render size in pixels (None while the canvas has no area).
    pub(super) fn canvas(
        &mut self,
        ui: &mut egui::Ui,
        out: &mut Vec<Command>,
    ) -> Option<(u32, u32)> {
        let mut px = None;
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE.fill(egui::Color32::from_gray(20)))
            .show(ui, |ui| {
                let rect = ui.available_rect_before_wrap();
                let ppp = ui.ctx().pixels_per_point();
                let (w, h) = ((rect.width() * ppp).round(), (rect.height() * ppp).round());
                if w >= 1.0 && h >= 1.0 {
                    px = Some((w.min(16384.0) as u32, h.min(16384.0) as u32));
                }
                // The scene's own resolution, fitted into the canvas with its aspect ratio.
                let scene = self.facade.scene();
                let fitted = letterbox(rect, scene.render.width, scene.render.height);
                let sense = egui::Sense::click_and_drag();
                let response = match &self.texture {
                    Some(t) => ui.put(
                        fitted,
                        egui::Image::new(t)
                            .fit_to_exact_size(fitted.size())
                            .sense(sense)
                            .alt_text("Rendered frame"),
                    ),
                    None => {
                        let r = ui.allocate_rect(fitted, sense);
                        ui.put(fitted, egui::Label::new("rendering…"));
                        r
                    }
                };
                self.canvas_input(ui, &response, fitted.height(), out);
                self.slow_frame_progress(ui, fitted);
            });
        px
    }

    /// A full-quality frame slower than [`SLOW_FRAME`]: a progress bar over the canvas's
    /// bottom-left corner, with Cancel (the picture stays as it is until the next change).
    fn slow_frame_progress(&mut self, ui: &egui::Ui, canvas: egui::Rect) {
        let Some((elapsed, fraction)) = self.worker.slow_render(SLOW_FRAME) else {
            return;
        };
        let text = match fraction {
            Some(f) => format!(
                "rendering {:.0} % · {:.1} s",
                f * 100.0,
                elapsed.as_secs_f64()
            ),
            None => format!("rendering · {:.1} s", elapsed.as_secs_f64()),
        };
        egui::Area::new(egui::Id::unique("slow-frame-progress"))
            .order(egui::Order::Foreground)
            .fixed_pos(canvas.left_bottom() + egui::vec2(12.0, -48.0))
            .show(ui.ctx(), |ui| {
                egui::Frame::popup(ui.style()).show(ui, |ui| {
                    ui.horizontal(|ui| {
                        ui.add(
                            egui::ProgressBar::new(fraction.unwrap_or(0.0) as f32)
                                .desired_width(260.0)
                                .text(text),
                        );
                        if ui.button("Cancel").clicked() {
                            self.worker.cancel_running();
                            self.status = Some((
                                "frame cancelled: change anything to render again".into(),
                                false,
                            ));
                        }
                    });
                });
            });
        ui.ctx().request_repaint_after(Duration::from_millis(100));
    }

    /// The movement of the current drag since the last call, measured from the press origin
    /// (so the few points before egui decides that a press is a drag are not lost).
    pub(super) fn drag_step(&mut self, ui: &egui::Ui, r: &egui::Response) -> egui::Vec2 {
        if r.drag_started() {
            self.drag_applied = egui::Vec2::ZERO;
        }
        let total = ui.input(
            |i| match (i.pointer.press_origin(), i.pointer.interact_pos()) {
                (Some(a), Some(b)) => b - a,
                _ => egui::Vec2::ZERO,
            },
        );
        let step = total - self.drag_applied;
        self.drag_applied = total;
        step
    }

    pub(super) fn canvas_input(
        &mut self,
        ui: &egui::Ui,
        r: &egui::Response,
        height_points: f32,
        out: &mut Vec<Command>,
    ) {
        let dragging = r.dragged_by(egui::PointerButton::Primary)
            || r.dragged_by(egui::PointerButton::Secondary);
        let d = if dragging {
            self.drag_step(ui, r)
        } else {
            egui::Vec2::ZERO
        };
        if r.dragged_by(egui::PointerButton::Primary) && d != egui::Vec2::ZERO {
            out.push(Command::Orbit {
                d_yaw_deg: -d.x as f64 * ORBIT_DEG_PER_POINT,
                d_pitch_deg: d.y as f64 * ORBIT_DEG_PER_POINT,
            });
        }
        if r.dragged_by(egui::PointerButton::Secondary) && d != egui::Vec2::ZERO {
            let cam = self.facade.camera();
            // Metres per point at the pivot's distance: the image's height spans 2·d·tan(fov/2).
            let m_per_pt = 2.0 * cam.distance * (cam.fov_y_deg.to_radians() * 0.5).tan()
                / height_points.max(1.0) as f64;
            out.push(Command::Pan {
                right_m: -d.x as f64 * m_per_pt,
                up_m: d.y as f64 * m_per_pt,
            });
        }
        if r.double_clicked() {
            out.push(Command::ResetCamera);
        }
        if r.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                out.push(Command::Zoom {
                    factor: (-(scroll as f64) * ZOOM_PER_SCROLL_POINT).exp(),
                });
            }
        }
    }

    pub(super) fn keyboard(&mut self, ui: &egui::Ui, out: &mut Vec<Command>) {
        if ui.ctx().egui_wants_keyboard_input() || self.dialog.is_some() {
            return;
        }
        use egui::Key;
        ui.input(|i| {
            let k = KEY_ORBIT_DEG;
            for (key, dy, dp) in [
                (Key::ArrowLeft, k, 0.0),
                (Key::ArrowRight, -k, 0.0),
                (Key::ArrowUp, 0.0, k),
                (Key::ArrowDown, 0.0, -k),
            ] {
                if i.key_pressed(key) {
                    out.push(Command::Orbit {
                        d_yaw_deg: dy,
                        d_pitch_deg: dp,
                    });
                }
            }
            if i.key_pressed(Key::Plus) || i.key_pressed(Key::Equals) {
                out.push(Command::Zoom {
                    factor: 1.0 / KEY_ZOOM_FACTOR,
                });
            }
            if i.key_pressed(Key::Minus) {
                out.push(Command::Zoom {
                    factor: KEY_ZOOM_FACTOR,
                });
            }
            if i.key_pressed(Key::R) {
                out.push(Command::ResetCamera);
            }
            if i.key_pressed(Key::Space) {
                self.view.paused = !self.view.paused;
            }
        });
        // Outside the input closure: the viewport command needs the context's write lock.
        if ui.input(|i| i.modifiers.command && i.key_pressed(Key::Q)) {
            let ctx = ui.ctx().clone();
            self.request_quit(&ctx);
        }
    }
}
