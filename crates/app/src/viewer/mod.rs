//! The interactive viewer (egui/eframe, glow). Panels and mouse/keyboard handlers emit
//! [`Command`]s to the engine's facade; a background worker renders (latest request wins) and
//! the canvas shows the newest finished frame. While the user drags — or the clouds drift — the
//! worker renders a quick preview; when input stops it refines once to full quality and then
//! nothing more is rendered until something changes (reactive repaint, ~0 % CPU when idle).

mod editor;
mod export;
pub mod file_dialog;
mod files;
mod input;
pub mod panels;
mod schedule;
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
use cloudscape::scene::{Integrator, Scene, parse_scene, scene_to_toml};
use serde::{Deserialize, Serialize};

use file_dialog::{DialogResult, FileDialog, Purpose};
use panels::{CloudPanel, RenderPanel, StatsPanel, SunPanel, TerrainPanel};
use worker::{RenderRequest, RenderWorker, RenderedFrame};

/// A full-quality frame that takes longer than this shows a progress bar with Cancel.
pub const SLOW_FRAME: Duration = Duration::from_millis(500);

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
    /// The viewer renders the scene's resolution (`render.width × render.height`) × this
    /// (screenshots and exports always use the scene's own).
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
            resolution_scale: 1.0,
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
    /// Scene files opened or saved lately, newest first.
    recent: Vec<PathBuf>,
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
    /// `path`: the samples per pixel already on screen when this refinement was asked for
    /// (each request continues the accumulation until `render.spp`).
    samples: u32,
    /// The render scale it was asked at (its bits).
    scale_bits: u32,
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
    /// The scene as last opened or saved (without the clock), for the dirty marker.
    clean: Scene,
    /// A scene was just opened: mark it clean once its command has run.
    clean_pending: bool,
    undoer: egui::util::undoer::Undoer<Scene>,
    /// The window title last sent.
    title: String,
    /// Quitting waits for the unsaved-changes question.
    confirm_quit: bool,
    /// The user chose to quit as things are.
    may_close: bool,
    /// Close once the Save dialog has saved.
    quit_after_save: bool,
    recent: Vec<PathBuf>,
    /// The canvas size in pixels (for Render → Fit canvas).
    canvas_px: Option<(u32, u32)>,
    next_id: u64,
    last_input: Option<Instant>,
    last_anim: Option<Instant>,
    pending_screenshot: Option<PathBuf>,
    /// Pointer movement of the current drag already turned into camera commands (points).
    drag_applied: egui::Vec2,
    status: Option<(String, bool)>,
    dialog: Option<FileDialog>,
    export_dialog: Option<export::ExportDialog>,
    export_job: Option<export::ExportJob>,
    sun: SunPanel,
    clouds: CloudPanel,
    terrain: TerrainPanel,
    render: RenderPanel,
    stats: StatsPanel,
    ui_rate: Rate,
    render_rate: Rate,
    /// `RUST_LOG=cloudscape=debug`: one diagnostics line per second.
    log: Option<Instant>,
    last_ms: [f64; 2],
    /// CPU time of recent UI frames (ms), from eframe.
    ui_cpu_ms: VecDeque<f32>,
}

impl ViewerApp {
    /// A viewer on a scene (no persistence); used by tests and as the base of [`Self::from_creation`].
    pub fn new(scene: Scene, scene_path: Option<PathBuf>, view: ViewSettings) -> ViewerApp {
        let clean = editor::edit_state(&scene);
        ViewerApp {
            facade: Facade::new(scene),
            view,
            scene_path,
            clean,
            clean_pending: false,
            undoer: egui::util::undoer::Undoer::default(),
            title: String::new(),
            confirm_quit: false,
            may_close: false,
            quit_after_save: false,
            recent: Vec::new(),
            canvas_px: None,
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
            export_dialog: None,
            export_job: None,
            sun: SunPanel,
            clouds: CloudPanel,
            terrain: TerrainPanel,
            render: RenderPanel,
            stats: StatsPanel,
            ui_rate: Rate::default(),
            render_rate: Rate::default(),
            log: log::log_enabled!(log::Level::Debug).then(Instant::now),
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
            Some((s, p)) => (s, files::scene_file_path(p)),
            None => match persisted
                .scene_toml
                .as_deref()
                .map(|t| parse_scene(t, "saved state"))
            {
                Some(Ok(s)) => (s, persisted.scene_path.clone()),
                _ => (Scene::bundled_default(), None),
            },
        };
        let mut app = ViewerApp::new(scene, path, persisted.view);
        app.recent = persisted.recent;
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

    /// The scene the newest frame was rendered from (its size is the frame's).
    #[cfg(test)]
    pub fn latest_frame_scene(&self) -> Option<Scene> {
        self.latest.as_ref().map(|f| f.scene.clone())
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
        self.canvas_px = canvas_px;
        self.keyboard(ui, &mut commands);
        self.shortcuts(ui.ctx(), &mut commands);
        self.dropped_files(ui.ctx(), &mut commands);
        self.file_dialog(ui.ctx(), &mut commands);
        self.export_ui(ui.ctx());

        let had_input = !commands.is_empty();
        for c in commands {
            self.execute(c);
        }
        if self.clean_pending {
            self.clean_pending = false;
            self.mark_clean();
        }
        self.editor_frame(ui.ctx());
        if had_input {
            self.last_input = Some(now);
        }
        if canvas_px.is_some() {
            self.schedule_render(ui.ctx(), now);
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
            log::debug!(
                "ui_fps={:.1} ui_cpu_p95_ms={p95:.2} render_fps={:.2} full_ms={:.1} preview_ms={:.1} busy={} cancelled={}",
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
                self.texture = Some(ctx.load_texture("frame", image, egui::TextureOptions::LINEAR));
            }
        }
        while let Some((id, key)) = self.in_flight.pop_front() {
            if id == frame.id {
                self.shown = Some(key);
                break;
            }
        }
        // A path-traced screenshot waits for the last sample.
        let complete = frame.stats.integrator != Integrator::Path.as_str()
            || frame.stats.spp >= frame.scene.render.spp;
        if frame.quality == Quality::Full
            && complete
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
                    let ctx = ui.ctx().clone();
                    let sc = |s: &egui::KeyboardShortcut| ctx.format_shortcut(s);
                    if ui
                        .add(egui::Button::new("Open scene…").shortcut_text(sc(&editor::OPEN)))
                        .clicked()
                    {
                        self.dialog = Some(FileDialog::new(
                            Purpose::OpenScene,
                            self.scene_path.as_deref(),
                        ));
                    }
                    ui.add_enabled_ui(!self.recent.is_empty(), |ui| {
                        ui.menu_button("Open recent", |ui| {
                            for p in self.recent.clone() {
                                if ui.button(p.display().to_string()).clicked() {
                                    self.open_path(&p, out);
                                }
                            }
                        });
                    });
                    if ui
                        .add(egui::Button::new("Save scene").shortcut_text(sc(&editor::SAVE)))
                        .clicked()
                    {
                        match self.scene_path.clone() {
                            Some(p) => {
                                self.save_scene(&p);
                            }
                            None => {
                                self.dialog = Some(FileDialog::new(Purpose::SaveScene, None));
                            }
                        }
                    }
                    if ui
                        .add(
                            egui::Button::new("Save scene as…").shortcut_text(sc(&editor::SAVE_AS)),
                        )
                        .clicked()
                    {
                        self.dialog = Some(FileDialog::new(
                            Purpose::SaveScene,
                            self.scene_path.as_deref(),
                        ));
                    }
                    if ui.button("Open density grid (.vol, .vdb)…").clicked() {
                        self.dialog = Some(FileDialog::new(Purpose::OpenGrid, None));
                    }
                    if ui.button("Open heightmap (PNG, GeoTIFF)…").clicked() {
                        self.dialog = Some(FileDialog::new(Purpose::OpenHeightmap, None));
                    }
                    ui.separator();
                    if ui
                        .add(
                            egui::Button::new("Quick screenshot")
                                .shortcut_text(sc(&editor::SCREENSHOT)),
                        )
                        .on_hover_text("A PNG beside the scene file, named by the time")
                        .clicked()
                    {
                        self.quick_screenshot();
                    }
                    if ui.button("Save screenshot (PNG)…").clicked() {
                        self.dialog = Some(FileDialog::new(Purpose::SavePng, None));
                    }
                    if ui.button("Save screenshot (EXR)…").clicked() {
                        self.dialog = Some(FileDialog::new(Purpose::SaveExr, None));
                    }
                    if ui
                        .add_enabled(
                            self.export_job.is_none(),
                            egui::Button::new("Export animation…"),
                        )
                        .clicked()
                    {
                        self.export_dialog = Some(export::ExportDialog::default());
                    }
                    ui.separator();
                    if ui
                        .add(egui::Button::new("Quit").shortcut_text("Ctrl+Q"))
                        .clicked()
                    {
                        self.request_quit(&ctx);
                    }
                });
                ui.menu_button("Edit", |ui| {
                    let ctx = ui.ctx().clone();
                    let current = editor::edit_state(&self.facade.scene());
                    let (can_undo, can_redo) = (
                        self.undoer.has_undo(&current),
                        self.undoer.has_redo(&current),
                    );
                    if ui
                        .add_enabled(
                            can_undo,
                            egui::Button::new("Undo")
                                .shortcut_text(ctx.format_shortcut(&editor::UNDO)),
                        )
                        .clicked()
                    {
                        self.undo(out);
                    }
                    if ui
                        .add_enabled(
                            can_redo,
                            egui::Button::new("Redo")
                                .shortcut_text(ctx.format_shortcut(&editor::REDO)),
                        )
                        .clicked()
                    {
                        self.redo(out);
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
                    egui::CollapsingHeader::new("Camera")
                        .default_open(false)
                        .show(ui, |ui| panels::CameraPanel.ui(ui, &scene, out));
                    egui::CollapsingHeader::new("Terrain & sky")
                        .default_open(false)
                        .show(ui, |ui| self.terrain.ui(ui, &scene, out));
                    egui::CollapsingHeader::new("Render")
                        .default_open(true)
                        .show(ui, |ui| {
                            self.render
                                .ui(ui, &scene, &mut self.view, self.canvas_px, out);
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
                                self.facade.scene().render.spp,
                                preview,
                                ui_fps,
                                render_fps,
                            );
                        });
                });
            });
    }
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
            recent: self.recent.clone(),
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
