//! File → Export animation…: the wind's drift of the current view (and an optional orbit)
//! rendered in the background to frames, an animated PNG or a video, with progress and
//! Cancel — the same writer as `cloudscape render --frames`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread::JoinHandle;

use cloudscape::animation::Timeline;

use super::*;
use crate::animate::{self, Summary, Target};

/// The settings the dialog edits.
pub struct ExportDialog {
    pub(super) frames: u32,
    pub(super) fps: f64,
    pub(super) orbit_deg_per_s: f64,
    pub(super) path: String,
    pub(super) error: Option<String>,
}

impl Default for ExportDialog {
    fn default() -> Self {
        ExportDialog {
            frames: 48,
            fps: 24.0,
            orbit_deg_per_s: 0.0,
            path: "animation/f_%04d.png".into(),
            error: None,
        }
    }
}

/// An export running on its own thread.
pub struct ExportJob {
    total: u32,
    pub(super) done: Arc<AtomicU32>,
    cancel: Arc<AtomicBool>,
    handle: Option<JoinHandle<anyhow::Result<Summary>>>,
    target: String,
    started: Instant,
}

impl ExportJob {
    /// Whether the thread has finished.
    pub fn finished(&self) -> bool {
        self.handle.as_ref().is_none_or(JoinHandle::is_finished)
    }
}

impl ViewerApp {
    /// Starts exporting the current scene (its view, size and time) as `frames` frames.
    pub fn start_export(
        &mut self,
        frames: u32,
        fps: f64,
        orbit_deg_per_s: f64,
        path: &Path,
    ) -> Result<(), String> {
        if self.export_job.is_some() {
            return Err("an export is already running".into());
        }
        let scene = self.scene();
        let timeline = Timeline::new(frames, fps, scene.render.time, orbit_deg_per_s)?;
        let target = Target::parse(path).map_err(|e| format!("{e:#}"))?;
        let done = Arc::new(AtomicU32::new(0));
        let cancel = Arc::new(AtomicBool::new(false));
        let (d, c) = (done.clone(), cancel.clone());
        let described = animate::describe(&target);
        let handle = std::thread::Builder::new()
            .name("export".into())
            .spawn(move || {
                let mut progress = |k: u32| d.store(k, Ordering::Relaxed);
                animate::render(
                    &scene,
                    timeline,
                    &target,
                    animate::Options {
                        resume: false,
                        stats: None,
                        progress: &mut progress,
                        cancel: Some(&c),
                    },
                )
            })
            .map_err(|e| format!("cannot start the export: {e}"))?;
        self.export_job = Some(ExportJob {
            total: frames,
            done,
            cancel,
            handle: Some(handle),
            target: described,
            started: Instant::now(),
        });
        Ok(())
    }

    /// Asks the running export to stop after its current frame.
    pub fn cancel_export(&self) {
        if let Some(j) = &self.export_job {
            j.cancel.store(true, Ordering::Relaxed);
        }
    }

    /// The dialog, the progress window, and the end of a finished export.
    pub(super) fn export_ui(&mut self, ctx: &egui::Context) {
        if let Some(job) = &mut self.export_job
            && job.finished()
        {
            let result = job.handle.take().map(JoinHandle::join);
            self.status = Some(match result {
                Some(Ok(Ok(s))) => (
                    format!(
                        "exported {} frames in {:.1} s to {}",
                        s.rendered, s.seconds, job.target
                    ),
                    false,
                ),
                Some(Ok(Err(e))) => (format!("{e:#}"), true),
                _ => ("the export stopped unexpectedly".into(), true),
            });
            self.export_job = None;
        }
        if let Some(job) = &self.export_job {
            let done = job.done.load(Ordering::Relaxed);
            let elapsed = job.started.elapsed().as_secs_f64();
            let eta = if done > 0 {
                elapsed / f64::from(done) * f64::from(job.total - done.min(job.total))
            } else {
                f64::NAN
            };
            let mut cancel = false;
            egui::Window::new("Exporting animation")
                .collapsible(false)
                .resizable(false)
                .show(ctx, |ui| {
                    ui.label(&job.target);
                    ui.add(
                        egui::ProgressBar::new(done as f32 / job.total.max(1) as f32).text(
                            if eta.is_finite() {
                                format!("{done} / {} frames, {eta:.0} s left", job.total)
                            } else {
                                format!("{done} / {} frames", job.total)
                            },
                        ),
                    );
                    cancel = ui.button("Cancel").clicked();
                });
            if cancel {
                self.cancel_export();
            }
            ctx.request_repaint_after(Duration::from_millis(100));
            return;
        }
        let Some(d) = &mut self.export_dialog else {
            return;
        };
        let (mut start, mut close) = (false, false);
        egui::Window::new("Export animation")
            .collapsible(false)
            .resizable(false)
            .show(ctx, |ui| {
                egui::Grid::new("export").num_columns(2).show(ui, |ui| {
                    ui.label("Frames");
                    ui.add(egui::DragValue::new(&mut d.frames).range(1..=100_000));
                    ui.end_row();
                    ui.label("Frames per second");
                    ui.add(egui::DragValue::new(&mut d.fps).range(1.0..=240.0));
                    ui.end_row();
                    ui.label("Orbit (°/s)");
                    ui.add(egui::DragValue::new(&mut d.orbit_deg_per_s).range(-360.0..=360.0));
                    ui.end_row();
                    ui.label("Output");
                    ui.add(
                        egui::TextEdit::singleline(&mut d.path)
                            .desired_width(260.0)
                            .id_salt("export path"),
                    )
                    .on_hover_text(
                        "frames: a pattern such as animation/f_%04d.png or .exr; \
                         or clip.apng; or a video (.mp4, .mov, .mkv, .webm) through ffmpeg",
                    );
                    ui.end_row();
                });
                ui.label(format!(
                    "{} s of wind at the view's size, from its time",
                    f64::from(d.frames) / d.fps
                ));
                if let Some(e) = &d.error {
                    ui.colored_label(ui.visuals().error_fg_color, e);
                }
                ui.horizontal(|ui| {
                    start = ui.button("Export").clicked();
                    close = ui.button("Close").clicked();
                });
            });
        if close {
            self.export_dialog = None;
        } else if start {
            let (frames, fps, orbit, path) =
                (d.frames, d.fps, d.orbit_deg_per_s, PathBuf::from(&d.path));
            match self.start_export(frames, fps, orbit, &path) {
                Ok(()) => self.export_dialog = None,
                Err(e) => {
                    if let Some(d) = &mut self.export_dialog {
                        d.error = Some(e);
                    }
                }
            }
        }
    }
}
