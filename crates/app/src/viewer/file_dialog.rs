//! A small file dialog drawn with egui (no system dialog, so it works on any desktop and under
//! Xvfb): a directory listing filtered by extension, a path field, OK / Cancel. The chosen path
//! is returned once; the caller decides what to do with it. Saving never overwrites without the
//! user choosing the name: the name field starts empty for screenshots and a replaced file is
//! named in the confirm button.

use std::path::{Path, PathBuf};

/// What the dialog is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    OpenScene,
    SaveScene,
    SavePng,
    SaveExr,
    /// A density grid (`.vol` or `.vdb`) for `clouds.shape = "grid"`.
    OpenGrid,
    OpenHeightmap,
}

impl Purpose {
    fn title(self) -> &'static str {
        match self {
            Purpose::OpenScene => "Open scene",
            Purpose::SaveScene => "Save scene as",
            Purpose::SavePng => "Save screenshot (PNG)",
            Purpose::SaveExr => "Save screenshot (EXR, linear radiance)",
            Purpose::OpenGrid => "Open density grid (.vol, .vdb)",
            Purpose::OpenHeightmap => "Open heightmap (16-bit PNG or GeoTIFF)",
        }
    }
    pub fn extension(self) -> &'static str {
        match self {
            Purpose::OpenScene | Purpose::SaveScene => "toml",
            Purpose::SavePng => "png",
            Purpose::SaveExr => "exr",
            Purpose::OpenGrid => "vol",
            Purpose::OpenHeightmap => "png",
        }
    }
    /// Whether the dialog lists `name`: its extension, and for opening a scene also PNG (a
    /// render or screenshot carries its scene).
    fn lists(self, name: &Path) -> bool {
        name.extension().is_some_and(|x| {
            x.eq_ignore_ascii_case(self.extension())
                || (self == Purpose::OpenScene && x.eq_ignore_ascii_case("png"))
                || (self == Purpose::OpenGrid && x.eq_ignore_ascii_case("vdb"))
                || (self == Purpose::OpenHeightmap
                    && (x.eq_ignore_ascii_case("tif") || x.eq_ignore_ascii_case("tiff")))
        })
    }
    fn saves(self) -> bool {
        !matches!(
            self,
            Purpose::OpenScene | Purpose::OpenGrid | Purpose::OpenHeightmap
        )
    }
}

pub struct FileDialog {
    pub purpose: Purpose,
    dir: PathBuf,
    name: String,
    entries: Vec<(String, bool)>,
    error: Option<String>,
}

/// What happened this frame.
pub enum DialogResult {
    Open,
    Cancelled,
    Chosen(PathBuf),
}

impl FileDialog {
    pub fn new(purpose: Purpose, start: Option<&Path>) -> FileDialog {
        let (dir, name) = match start {
            Some(p) if p.is_dir() => (p.to_path_buf(), String::new()),
            Some(p) => (
                p.parent()
                    .filter(|d| !d.as_os_str().is_empty())
                    .map(Path::to_path_buf)
                    .unwrap_or_else(|| PathBuf::from(".")),
                p.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            ),
            None => (
                std::env::current_dir().unwrap_or_else(|_| PathBuf::from(".")),
                String::new(),
            ),
        };
        let mut d = FileDialog {
            purpose,
            dir,
            name,
            entries: Vec::new(),
            error: None,
        };
        d.refresh();
        d
    }

    fn refresh(&mut self) {
        self.entries.clear();
        self.error = None;
        match std::fs::read_dir(&self.dir) {
            Ok(rd) => {
                for e in rd.flatten() {
                    let name = e.file_name().to_string_lossy().into_owned();
                    if name.starts_with('.') {
                        continue;
                    }
                    let is_dir = e.path().is_dir();
                    let ext_ok = self.purpose.lists(Path::new(&name));
                    if is_dir || ext_ok {
                        self.entries.push((name, is_dir));
                    }
                }
                self.entries
                    .sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            }
            Err(e) => self.error = Some(format!("cannot list {}: {e}", self.dir.display())),
        }
    }

    fn chosen_path(&self) -> Option<PathBuf> {
        let name = self.name.trim();
        if name.is_empty() {
            return None;
        }
        let mut p = self.dir.join(name);
        if self.purpose.saves() && p.extension().is_none() {
            p.set_extension(self.purpose.extension());
        }
        Some(p)
    }

    pub fn ui(&mut self, ctx: &egui::Context) -> DialogResult {
        let mut result = DialogResult::Open;
        let modal = egui::Modal::new(egui::Id::unique("file_dialog")).show(ctx, |ui| {
            ui.set_min_width(420.0);
            ui.heading(self.purpose.title());
            ui.horizontal(|ui| {
                if ui.button("Up").clicked()
                    && let Some(parent) = self.dir.parent()
                {
                    self.dir = parent.to_path_buf();
                    self.refresh();
                }
                ui.monospace(self.dir.display().to_string());
            });
            egui::ScrollArea::vertical()
                .max_height(260.0)
                .show(ui, |ui| {
                    let mut enter = None;
                    for (name, is_dir) in &self.entries {
                        let label = if *is_dir {
                            format!("[dir] {name}")
                        } else {
                            name.clone()
                        };
                        let r = ui.selectable_label(self.name == *name, label);
                        if r.clicked() {
                            if *is_dir {
                                enter = Some(name.clone());
                            } else {
                                self.name = name.clone();
                            }
                        }
                        if r.double_clicked() && !*is_dir {
                            result = DialogResult::Chosen(self.dir.join(name));
                        }
                    }
                    if let Some(d) = enter {
                        self.dir = self.dir.join(d);
                        self.name.clear();
                        self.refresh();
                    }
                });
            if let Some(e) = &self.error {
                ui.colored_label(ui.visuals().error_fg_color, e);
            }
            ui.horizontal(|ui| {
                ui.label("File name:");
                ui.add(
                    egui::TextEdit::singleline(&mut self.name)
                        .hint_text(format!("name.{}", self.purpose.extension())),
                );
            });
            let chosen = self.chosen_path();
            let exists = chosen.as_ref().is_some_and(|p| p.exists());
            ui.horizontal(|ui| {
                let verb = match (self.purpose.saves(), exists) {
                    (false, _) => "Open".to_string(),
                    (true, false) => "Save".to_string(),
                    (true, true) => "Replace existing file".to_string(),
                };
                let ok = ui.add_enabled(chosen.is_some(), egui::Button::new(verb));
                if ok.clicked()
                    && let Some(p) = chosen.clone()
                {
                    result = DialogResult::Chosen(p);
                }
                if ui.button("Cancel").clicked() {
                    result = DialogResult::Cancelled;
                }
            });
        });
        if modal.should_close() && matches!(result, DialogResult::Open) {
            result = DialogResult::Cancelled;
        }
        result
    }
}
