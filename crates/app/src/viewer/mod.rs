//! The interactive viewer (egui/eframe, glow). Panels and mouse/keyboard handlers emit
//! [`Command`]s to the engine's facade; a background worker renders (latest request wins) and
//! the canvas shows the newest finished frame. While the user drags — or the clouds drift — the
//! worker renders a quick preview; when input stops it refines once to full quality and then
//! nothing more is rendered until something changes (reactive repaint, ~0 % CPU when idle).

pub mod file_dialog;
pub mod panels;
#[cfg(test)]
mod tests;
pub mod worker;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[cfg(test)]
use cloudscape::FrameStats;
use cloudscape::Quality;
use cloudscape::command::{Command, Facade};
use cloudscape::output::{save_image, save_text};
use cloudscape::render::preview_scene;
use cloudscape::scene::parse::load_scene_file;
use cloudscape::scene::{Scene, parse_scene, scene_to_toml};
use serde::{Deserialize, Serialize};

use file_dialog::{DialogResult, FileDialog, Purpose};
use panels::{CloudPanel, RenderPanel, StatsPanel, SunPanel, TerrainPanel};
use worker::{RenderRequest, RenderWorker, RenderedFrame};

/// Degrees of yaw/pitch per point of left-drag.
pub const ORBIT_DEG_PER_POINT: f64 = 0.3;
/// Zoom: the distance is multiplied by `exp(−scroll · ZOOM_PER_SCROLL_POINT)`.
pub const ZOOM_PER_SCROLL_POINT: f64 = 0.0025;
/// Degrees per arrow-key press.
pub const KEY_ORBIT_DEG: f64 = 5.0;
/// Distance factor per +/- key press.
pub const KEY_ZOOM_FACTOR: f64 = 1.15;
/// After the last input, wait this long before refining to full quality.
pub const SETTLE: Duration = Duration::from_millis(250);

pub use cloudscape::scene::PRESETS;

/// Viewer settings that are not part of the scene; persisted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViewSettings {
    /// Render resolution = canvas size in pixels × this.
    pub resolution_scale: f32,
    /// Preview resolution relative to the full render while interacting.
    pub preview_scale: f32,
    pub paused: bool,
    /// Animation speed: simulated seconds per real second.
    pub animation_speed: f32,
}

impl Default for ViewSettings {
    fn default() -> Self {
        ViewSettings {
            resolution_scale: 0.75,
            preview_scale: cloudscape::render::PREVIEW_SCALE,
            paused: false,
            animation_speed: 10.0,
        }
    }
}

/// Everything persisted across restarts (eframe storage). `#[serde(default)]` so an old
/// state never breaks a newer build.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
struct Persisted {
    view: ViewSettings,
    scene_toml: Option<String>,
    scene_path: Option<PathBuf>,
}

/// A rolling rate counter.
#[derive(Default)]
struct Rate(VecDeque<Instant>);

impl Rate {
    fn tick(&mut self, now: Instant) {
        self.0.push_back(now);
        while self
            .0
            .front()
            .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(2))
        {
            self.0.pop_front();
        }
    }
    fn per_second(&self) -> f32 {
        match (self.0.front(), self.0.back()) {
            (Some(a), Some(b)) if self.0.len() > 1 => {
                (self.0.len() - 1) as f32 / b.duration_since(*a).as_secs_f32().max(1e-3)
            }
            _ => 0.0,
        }
    }
}

/// What a displayed or requested frame shows.
#[derive(Clone, Debug, PartialEq)]
struct FrameKey {
    scene: Scene,
    quality: Quality,
    /// The progressive refinement of a full frame: the same scene with every cloud pixel
    /// marched (`render.adaptive_tolerance = 0`).
    refined: bool,
}

pub struct ViewerApp {
    facade: Facade,
    pub view: ViewSettings,
    scene_path: Option<PathBuf>,
    worker: RenderWorker,
    texture: Option<egui::TextureHandle>,
    latest: Option<RenderedFrame>,
    shown: Option<FrameKey>,
    /// Requests not answered yet, oldest first (the worker may drop superseded ones).
    in_flight: VecDeque<(u64, FrameKey)>,
    next_id: u64,
    last_input: Option<Instant>,
    last_anim: Option<Instant>,
    pending_screenshot: Option<PathBuf>,
    /// Pointer movement of the current drag already turned into camera commands (points).
    drag_applied: egui::Vec2,
    status: Option<(String, bool)>,
    dialog: Option<FileDialog>,
    sun: SunPanel,
    clouds: CloudPanel,
    terrain: TerrainPanel,
    render: RenderPanel,
    stats: StatsPanel,
    ui_rate: Rate,
    render_rate: Rate,
    /// `CLOUDSCAPE_VIEWER_LOG=1`: one diagnostics line per second on stderr.
    log: Option<Instant>,
    last_ms: [f64; 2],
    /// CPU time of recent UI frames (ms), from eframe.
    ui_cpu_ms: VecDeque<f32>,
}

impl ViewerApp {
    /// A viewer on a scene (no persistence); used by tests and as the base of [`Self::from_creation`].
    pub fn new(scene: Scene, scene_path: Option<PathBuf>, view: ViewSettings) -> ViewerApp {
        ViewerApp {
            facade: Facade::new(scene),
            view,
            scene_path,
            worker: RenderWorker::spawn(),
            texture: None,
            latest: None,
            shown: None,
            in_flight: VecDeque::new(),
            next_id: 0,
            last_input: None,
            last_anim: None,
            pending_screenshot: None,
            drag_applied: egui::Vec2::ZERO,
            status: None,
            dialog: None,
            sun: SunPanel,
            clouds: CloudPanel,
            terrain: TerrainPanel,
            render: RenderPanel,
            stats: StatsPanel,
            ui_rate: Rate::default(),
            render_rate: Rate::default(),
            log: std::env::var_os("CLOUDSCAPE_VIEWER_LOG").map(|_| Instant::now()),
            last_ms: [0.0; 2],
            ui_cpu_ms: VecDeque::new(),
        }
    }

    /// Starts from the command line's scene, else the persisted last scene, else the default.
    fn from_creation(
        cc: &eframe::CreationContext<'_>,
        scene_arg: Option<(Scene, PathBuf)>,
    ) -> ViewerApp {
        let persisted: Persisted = cc
            .storage
            .and_then(|s| eframe::get_value(s, eframe::APP_KEY))
            .unwrap_or_default();
        let (scene, path) = match scene_arg {
            Some((s, p)) => (s, Some(p)),
            None => match persisted
                .scene_toml
                .as_deref()
                .map(|t| parse_scene(t, "saved state"))
            {
                Some(Ok(s)) => (s, persisted.scene_path.clone()),
                _ => (Scene::bundled_default(), None),
            },
        };
        let app = ViewerApp::new(scene, path, persisted.view);
        app.worker.set_repaint_context(&cc.egui_ctx);
        app
    }

    /// The current scene (with the current camera).
    pub fn scene(&self) -> Scene {
        self.facade.scene()
    }

    /// Runs one command through the facade; a refused command shows its error.
    pub fn execute(&mut self, cmd: Command) -> bool {
        match self.facade.execute(cmd) {
            Ok(()) => true,
            Err(e) => {
                self.status = Some((e.to_string(), true));
                false
            }
        }
    }

    fn animating(&self) -> bool {
        !self.view.paused
            && self.view.animation_speed > 0.0
            && self.facade.scene().clouds.wind_speed > 0.0
    }

    /// Whether a render is queued or running.
    #[cfg(test)]
    pub fn render_in_flight(&self) -> bool {
        self.worker.is_busy()
    }

    /// The scene of the frame on screen.
    #[cfg(test)]
    pub fn shown_scene(&self) -> Option<&Scene> {
        self.shown.as_ref().map(|k| &k.scene)
    }

    /// The stats of the newest finished frame.
    #[cfg(test)]
    pub fn latest_stats(&self) -> Option<&FrameStats> {
        self.latest.as_ref().map(|f| &f.stats)
    }

    /// The whole UI, one pass: a table of contents.
    pub fn ui_contents(&mut self, ui: &mut egui::Ui) {
        let now = Instant::now();
        self.ui_rate.tick(now);
        self.worker.set_repaint_context(ui.ctx());
        self.receive_frames(ui.ctx(), now);

        let mut commands = Vec::new();
        self.menu_bar(ui, &mut commands);
        self.side_panel(ui, &mut commands);
        let canvas_px = self.canvas(ui, &mut commands);
        self.keyboard(ui, &mut commands);
        self.file_dialog(ui.ctx(), &mut commands);

        let had_input = !commands.is_empty();
        for c in commands {
            self.execute(c);
        }
        if had_input {
            self.last_input = Some(now);
        }
        if let Some(px) = canvas_px {
            self.schedule_render(ui.ctx(), px, now);
        }
        if let Some(t) = self.log
            && now.duration_since(t) >= Duration::from_secs(1)
        {
            self.log = Some(now);
            let mut cpu: Vec<f32> = self.ui_cpu_ms.drain(..).collect();
            cpu.sort_by(f32::total_cmp);
            let p95 = cpu
                .get(cpu.len().saturating_sub(1) * 95 / 100)
                .copied()
                .unwrap_or(0.0);
            eprintln!(
                "viewer: ui_fps={:.1} ui_cpu_p95_ms={p95:.2} render_fps={:.2} full_ms={:.1} preview_ms={:.1} busy={} cancelled={}",
                self.ui_rate.per_second(),
                self.render_rate.per_second(),
                self.last_ms[0],
                self.last_ms[1],
                self.worker.is_busy(),
                self.worker.cancelled_count()
            );
        }
    }

    fn receive_frames(&mut self, ctx: &egui::Context, now: Instant) {
        let Some(mut frame) = self.worker.poll() else {
            return;
        };
        self.render_rate.tick(now);
        let slot = usize::from(frame.quality == Quality::Preview);
        self.last_ms[slot] = frame.stats.total_ms;
        let image = std::mem::replace(
            &mut frame.image,
            egui::ColorImage::filled([1, 1], egui::Color32::BLACK),
        );
        match &mut self.texture {
            Some(t) => t.set(image, egui::TextureOptions::LINEAR),
            None => {
                self.texture = Some(ctx.load_texture("frame", image, egui::TextureOptions::LINEAR))
            }
        }
        while let Some((id, key)) = self.in_flight.pop_front() {
            if id == frame.id {
                self.shown = Some(key);
                break;
            }
        }
        if frame.quality == Quality::Full
            && let Some(path) = self.pending_screenshot.take()
        {
            self.save_screenshot_now(&frame, &path);
        }
        self.latest = Some(frame);
    }

    fn menu_bar(&mut self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
        egui::Panel::top("menu").show(ui, |ui| {
            egui::MenuBar::new().ui(ui, |ui| {
                ui.menu_button("File", |ui| {
                    if ui.button("Open scene…").clicked() {
                        self.dialog = Some(FileDialog::new(
                            Purpose::OpenScene,
                            self.scene_path.as_deref(),
                        ));
                    }
                    if ui
                        .add_enabled(self.scene_path.is_some(), egui::Button::new("Save scene"))
                        .clicked()
                        && let Some(p) = self.scene_path.clone()
                    {
                        self.save_scene(&p);
                    }
                    if ui.button("Save scene as…").clicked() {
                        self.dialog = Some(FileDialog::new(
                            Purpose::SaveScene,
                            self.scene_path.as_deref(),
                        ));
                    }
                    if ui.button("Open density grid (.vol)…").clicked() {
                        self.dialog = Some(FileDialog::new(Purpose::OpenGrid, None));
                    }
                    ui.separator();
                    if ui.button("Save screenshot (PNG)…").clicked() {
                        self.dialog = Some(FileDialog::new(Purpose::SavePng, None));
                    }
                    if ui.button("Save screenshot (EXR)…").clicked() {
                        self.dialog = Some(FileDialog::new(Purpose::SaveExr, None));
                    }
                    ui.separator();
                    if ui.button("Quit (Ctrl+Q)").clicked() {
                        ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
                    }
                });
                ui.menu_button("Presets", |ui| {
                    for (name, toml) in PRESETS {
                        if ui.button(*name).clicked() {
                            match parse_scene(toml, name) {
                                Ok(mut s) => {
                                    let cur = self.facade.scene();
                                    s.render.width = cur.render.width;
                                    s.render.height = cur.render.height;
                                    out.push(Command::LoadScene(Box::new(s)));
                                    self.scene_path = None;
                                    self.status = Some((format!("preset: {name}"), false));
                                }
                                Err(e) => self.status = Some((e.to_string(), true)),
                            }
                        }
                    }
                });
                ui.menu_button("View", |ui| {
                    if ui.button("Reset view (R, double-click)").clicked() {
                        out.push(Command::ResetCamera);
                    }
                    let label = if self.view.paused {
                        "Play wind (Space)"
                    } else {
                        "Pause wind (Space)"
                    };
                    if ui.button(label).clicked() {
                        self.view.paused = !self.view.paused;
                    }
                });
                if let Some((msg, is_err)) = &self.status {
                    let color = if *is_err {
                        ui.visuals().error_fg_color
                    } else {
                        ui.visuals().weak_text_color()
                    };
                    ui.colored_label(color, msg);
                }
            });
        });
    }

    fn side_panel(&mut self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
        let scene = self.facade.scene();
        let preview = self
            .latest
            .as_ref()
            .is_some_and(|f| f.quality == Quality::Preview);
        let (ui_fps, render_fps) = (self.ui_rate.per_second(), self.render_rate.per_second());
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(330.0)
            .size_range(240.0..=460.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    egui::CollapsingHeader::new("Sun")
                        .default_open(true)
                        .show(ui, |ui| self.sun.ui(ui, &scene, out));
                    egui::CollapsingHeader::new("Clouds")
                        .default_open(true)
                        .show(ui, |ui| self.clouds.ui(ui, &scene, out));
                    egui::CollapsingHeader::new("Terrain & sky")
                        .default_open(false)
                        .show(ui, |ui| self.terrain.ui(ui, &scene, out));
                    egui::CollapsingHeader::new("Render")
                        .default_open(true)
                        .show(ui, |ui| {
                            self.render.ui(ui, &scene, &mut self.view, out);
                            if ui.button("Reset view").clicked() {
                                out.push(Command::ResetCamera);
                            }
                        });
                    egui::CollapsingHeader::new("Stats")
                        .default_open(true)
                        .show(ui, |ui| {
                            self.stats.ui(
                                ui,
                                self.latest.as_ref().map(|f| &f.stats),
                                preview,
                                ui_fps,
                                render_fps,
                            )
                        });
                });
            });
    }

    /// The central canvas: shows the newest frame, turns mouse input into camera commands.
    /// Returns the render size in pixels (None while the canvas has no area).
    fn canvas(&mut self, ui: &mut egui::Ui, out: &mut Vec<Command>) -> Option<(u32, u32)> {
        let mut px = None;
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE.fill(egui::Color32::from_gray(20)))
            .show(ui, |ui| {
                let rect = ui.available_rect_before_wrap();
                let ppp = ui.ctx().pixels_per_point();
                let scale = self.view.resolution_scale.clamp(0.05, 1.0);
                let (w, h) = (
                    (rect.width() * ppp * scale).round(),
                    (rect.height() * ppp * scale).round(),
                );
                if w >= 1.0 && h >= 1.0 {
                    px = Some((w.min(16384.0) as u32, h.min(16384.0) as u32));
                }
                let sense = egui::Sense::click_and_drag();
                let response = match &self.texture {
                    Some(t) => ui.add(
                        egui::Image::new(t)
                            .fit_to_exact_size(rect.size())
                            .sense(sense)
                            .alt_text("Rendered frame"),
                    ),
                    None => {
                        let r = ui.allocate_rect(rect, sense);
                        ui.put(rect, egui::Label::new("rendering…"));
                        r
                    }
                };
                self.canvas_input(ui, &response, rect.height(), out);
            });
        px
    }

    /// The movement of the current drag since the last call, measured from the press origin
    /// (so the few points before egui decides that a press is a drag are not lost).
    fn drag_step(&mut self, ui: &egui::Ui, r: &egui::Response) -> egui::Vec2 {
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

    fn canvas_input(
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

    fn keyboard(&mut self, ui: &egui::Ui, out: &mut Vec<Command>) {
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
            ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }

    fn file_dialog(&mut self, ctx: &egui::Context, out: &mut Vec<Command>) {
        let Some(d) = &mut self.dialog else { return };
        let purpose = d.purpose;
        match d.ui(ctx) {
            DialogResult::Open => {}
            DialogResult::Cancelled => self.dialog = None,
            DialogResult::Chosen(path) => {
                self.dialog = None;
                match purpose {
                    Purpose::OpenScene => match load_scene_file(&path) {
                        Ok(mut s) => {
                            let cur = self.facade.scene();
                            s.render.width = cur.render.width;
                            s.render.height = cur.render.height;
                            out.push(Command::LoadScene(Box::new(s)));
                            self.status = Some((format!("opened {}", path.display()), false));
                            self.scene_path = Some(path);
                        }
                        Err(e) => self.status = Some((e.to_string(), true)),
                    },
                    Purpose::SaveScene => {
                        if self.save_scene(&path) {
                            self.scene_path = Some(path);
                        }
                    }
                    Purpose::SavePng | Purpose::SaveExr => self.save_screenshot(path),
                    Purpose::OpenGrid => {
                        out.push(Command::Override(format!(
                            "clouds.grid={}",
                            toml::Value::String(path.display().to_string())
                        )));
                        out.push(Command::Override("clouds.shape=grid".into()));
                        self.status = Some((format!("clouds from {}", path.display()), false));
                    }
                }
            }
        }
    }

    /// Saves the current scene as TOML, atomically.
    pub fn save_scene(&mut self, path: &Path) -> bool {
        match save_text(path, &scene_to_toml(&self.scene())) {
            Ok(()) => {
                self.status = Some((format!("saved {}", path.display()), false));
                true
            }
            Err(e) => {
                self.status = Some((format!("{e:#}"), true));
                false
            }
        }
    }

    /// Saves the full-quality frame of the current scene (now, or when it is ready).
    pub fn save_screenshot(&mut self, path: PathBuf) {
        let current = self.scene();
        match &self.latest {
            Some(f) if f.quality == Quality::Full && same_picture(&f.scene, &current) => {
                let (w, h, rad) = (f.stats.width, f.stats.height, f.radiance.clone());
                self.write_image(&path, w, h, &rad, current.render.exposure as f32);
            }
            _ => {
                self.status = Some((
                    format!("rendering full quality for {}…", path.display()),
                    false,
                ));
                self.pending_screenshot = Some(path);
                self.view.paused = true;
            }
        }
    }

    fn save_screenshot_now(&mut self, frame: &RenderedFrame, path: &Path) {
        self.write_image(
            path,
            frame.stats.width,
            frame.stats.height,
            &frame.radiance,
            frame.scene.render.exposure as f32,
        );
    }

    fn write_image(&mut self, path: &Path, w: u32, h: u32, radiance: &[glam::Vec3], exposure: f32) {
        self.status = Some(match save_image(path, w, h, radiance, exposure) {
            Ok(()) => (format!("saved {}", path.display()), false),
            Err(e) => (format!("{e:#}"), true),
        });
    }

    /// Decides what to render next: resize, animation step, preview while interacting, one
    /// full-quality refinement when input stops, nothing when nothing changed.
    fn schedule_render(&mut self, ctx: &egui::Context, (w, h): (u32, u32), now: Instant) {
        let cur = self.facade.scene();
        if (cur.render.width, cur.render.height) != (w, h) {
            self.execute(Command::Resize {
                width: w,
                height: h,
            });
        }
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
                Quality::Preview => preview_scene(&key.scene, self.view.preview_scale),
                Quality::Full if key.refined => refined_scene(&key.scene),
                Quality::Full => key.scene.clone(),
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
fn same_picture(a: &Scene, b: &Scene) -> bool {
    let mut a = a.clone();
    a.render.width = b.render.width;
    a.render.height = b.render.height;
    if a.render.adaptive_tolerance == 0.0 {
        a.render.adaptive_tolerance = b.render.adaptive_tolerance;
    }
    a == *b
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        if self.log.is_some()
            && let Some(cpu) = frame.info().cpu_usage
        {
            self.ui_cpu_ms.push_back(cpu * 1e3);
        }
        self.ui_contents(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        let p = Persisted {
            view: self.view.clone(),
            scene_toml: Some(scene_to_toml(&self.facade.scene())),
            scene_path: self.scene_path.clone(),
        };
        eframe::set_value(storage, eframe::APP_KEY, &p);
    }
}

/// Opens the viewer window (blocks until it is closed).
pub fn run(scene_arg: Option<(Scene, PathBuf)>) -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("cloudscape")
            .with_inner_size([1280.0, 820.0])
            .with_min_inner_size([480.0, 320.0]),
        persist_window: true,
        ..Default::default()
    };
    eframe::run_native(
        "cloudscape",
        options,
        Box::new(move |cc| Ok(Box::new(ViewerApp::from_creation(cc, scene_arg)))),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the viewer window: {e}"))
}
