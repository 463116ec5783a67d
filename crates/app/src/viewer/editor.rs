//! The viewer as an editor: undo and redo of scene edits and camera moves, the window title
//! with the file name and a dirty marker, the question before quitting with unsaved changes,
//! keyboard shortcuts, opening files by path (dialogs, drag-and-drop, recent files), and saves
//! that keep the user's comments, key order and unset keys (`toml_edit`).

use egui::{Key, KeyboardShortcut, Modifiers};

use super::*;

/// Ctrl+O.
pub const OPEN: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::O);
/// Ctrl+S.
pub const SAVE: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::S);
/// Ctrl+Shift+S.
pub const SAVE_AS: KeyboardShortcut =
    KeyboardShortcut::new(Modifiers::COMMAND.plus(Modifiers::SHIFT), Key::S);
/// Ctrl+Z.
pub const UNDO: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Z);
/// Ctrl+Shift+Z.
pub const REDO: KeyboardShortcut =
    KeyboardShortcut::new(Modifiers::COMMAND.plus(Modifiers::SHIFT), Key::Z);
/// F12.
pub const SCREENSHOT: KeyboardShortcut = KeyboardShortcut::new(Modifiers::NONE, Key::F12);

/// Recent scene files kept in the File menu.
pub const MAX_RECENT: usize = 8;

/// What undo restores and what "unsaved" compares: the scene without the animation clock (the
/// wind's time moves by itself and is not an edit).
pub(super) fn edit_state(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    s.render.time = 0.0;
    s
}

/// The scene text to write to `path`: the file's own TOML document with only the keys whose
/// values differ from what the file says changed (comments, key order and keys left out stay
/// as they were), or the complete scene when there is no such file.
pub fn scene_text_to_save(path: &Path, scene: &Scene) -> String {
    let Ok(text) = std::fs::read_to_string(path) else {
        return scene_to_toml(scene);
    };
    let (Ok(mut doc), Ok(on_disk)) = (
        text.parse::<toml_edit::DocumentMut>(),
        cloudscape::scene::parse::load_scene_file(path),
    ) else {
        return scene_to_toml(scene);
    };
    let dir = path.parent().unwrap_or(Path::new(""));
    for p in cloudscape::scene::params() {
        let (now, before) = ((p.get)(scene), (p.get)(&on_disk));
        if now == before {
            continue;
        }
        let (table, key) = p.split();
        let mut value = p.to_toml(scene);
        // Paths are written relative to the file when they lie beside it.
        if let toml::Value::String(s) = &value
            && let Ok(rel) = Path::new(s).strip_prefix(dir)
            && !dir.as_os_str().is_empty()
        {
            value = toml::Value::String(rel.to_string_lossy().into_owned());
        }
        let Ok(item) = value.to_string().parse::<toml_edit::Value>() else {
            return scene_to_toml(scene);
        };
        if !doc.contains_table(table) {
            doc[table] = toml_edit::table();
        }
        match doc[table].as_table_like_mut() {
            Some(t) => {
                match t.get_mut(key).and_then(toml_edit::Item::as_value_mut) {
                    // Keep the comment and spacing around the old value.
                    Some(old) => {
                        let decor = old.decor().clone();
                        *old = item;
                        *old.decor_mut() = decor;
                    }
                    None => {
                        t.insert(key, toml_edit::Item::Value(item));
                    }
                }
            }
            None => return scene_to_toml(scene),
        }
    }
    doc.to_string()
}

impl ViewerApp {
    /// The scene as the file on disk (or the start) has it, for the dirty marker.
    pub(super) fn is_dirty(&self) -> bool {
        edit_state(&self.facade.scene()) != self.clean
    }

    /// Marks the current scene as what the file holds (after an open or a save).
    pub(super) fn mark_clean(&mut self) {
        self.clean = edit_state(&self.facade.scene());
    }

    /// The window title: the file name, a dot when there are unsaved changes.
    pub fn window_title(&self) -> String {
        let name = self
            .scene_path
            .as_deref()
            .and_then(Path::file_name)
            .map_or_else(
                || "untitled".to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
        let dirty = if self.is_dirty() { " •" } else { "" };
        format!("{name}{dirty} — cloudscape")
    }

    /// Once a frame: feeds the undo history and keeps the window title current.
    pub(super) fn editor_frame(&mut self, ctx: &egui::Context) {
        let state = edit_state(&self.facade.scene());
        let time = ctx.input(|i| i.time);
        self.undoer.feed_state(time, &state);
        let title = self.window_title();
        if self.title != title {
            ctx.send_viewport_cmd(egui::ViewportCommand::Title(title.clone()));
            self.title = title;
        }
        // Quitting with unsaved changes asks first.
        if ctx.input(|i| i.viewport().close_requested()) && self.is_dirty() && !self.may_close {
            ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
            self.confirm_quit = true;
        }
        if self.confirm_quit {
            self.quit_dialog(ctx);
        }
    }

    /// Asks for a close; with unsaved changes the viewer asks what to do first.
    pub fn request_quit(&mut self, ctx: &egui::Context) {
        if self.is_dirty() && !self.may_close {
            self.confirm_quit = true;
        } else {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }

    fn quit_dialog(&mut self, ctx: &egui::Context) {
        let mut choice = None;
        egui::Modal::new(egui::Id::unique("quit_dialog")).show(ctx, |ui| {
            ui.heading("Unsaved changes");
            let name = self
                .scene_path
                .as_deref()
                .map_or_else(|| "The scene".to_string(), |p| p.display().to_string());
            ui.label(format!("{name} has changes that are not saved."));
            ui.horizontal(|ui| {
                if ui.button("Save").clicked() {
                    choice = Some(0);
                }
                if ui.button("Quit without saving").clicked() {
                    choice = Some(1);
                }
                if ui.button("Cancel").clicked() {
                    choice = Some(2);
                }
            });
        });
        match choice {
            Some(0) => {
                self.confirm_quit = false;
                match self.scene_path.clone() {
                    Some(p) => {
                        if self.save_scene(&p) {
                            self.may_close = true;
                            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                        }
                    }
                    None => {
                        self.quit_after_save = true;
                        self.dialog = Some(FileDialog::new(Purpose::SaveScene, None));
                    }
                }
            }
            Some(1) => {
                self.confirm_quit = false;
                self.may_close = true;
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
            Some(2) => self.confirm_quit = false,
            _ => {}
        }
    }

    /// Undo: back to the last stable scene (a drag is one step).
    pub fn undo(&mut self, out: &mut Vec<Command>) {
        let current = edit_state(&self.facade.scene());
        if let Some(s) = self.undoer.undo(&current).cloned() {
            self.restore(s, out);
        }
    }

    /// Redo what the last undo took back.
    pub fn redo(&mut self, out: &mut Vec<Command>) {
        let current = edit_state(&self.facade.scene());
        if let Some(s) = self.undoer.redo(&current).cloned() {
            self.restore(s, out);
        }
    }

    fn restore(&mut self, mut s: Scene, out: &mut Vec<Command>) {
        s.render.time = self.facade.scene().render.time;
        out.push(Command::RestoreScene(Box::new(s)));
    }

    /// The editor's keyboard shortcuts (not while a text field has the keyboard).
    pub(super) fn shortcuts(&mut self, ctx: &egui::Context, out: &mut Vec<Command>) {
        if ctx.egui_wants_keyboard_input() || self.dialog.is_some() {
            return;
        }
        // Longest first: Ctrl+Shift+S must not also count as Ctrl+S.
        let pressed = ctx.input_mut(|i| {
            [REDO, UNDO, SAVE_AS, SAVE, OPEN, SCREENSHOT].map(|s| i.consume_shortcut(&s))
        });
        let [redo, undo, save_as, save, open, screenshot] = pressed;
        if redo {
            self.redo(out);
        } else if undo {
            self.undo(out);
        }
        if save_as || (save && self.scene_path.is_none()) {
            self.dialog = Some(FileDialog::new(
                Purpose::SaveScene,
                self.scene_path.as_deref(),
            ));
        } else if save && let Some(p) = self.scene_path.clone() {
            self.save_scene(&p);
        }
        if open {
            self.dialog = Some(FileDialog::new(
                Purpose::OpenScene,
                self.scene_path.as_deref(),
            ));
        }
        if screenshot {
            self.quick_screenshot();
        }
    }

    /// F12: a PNG named by the time beside the scene file (or in the working directory).
    pub fn quick_screenshot(&mut self) {
        let dir = self
            .scene_path
            .as_deref()
            .and_then(Path::parent)
            .filter(|d| !d.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let mut path = dir.join(format!("cloudscape-{secs}.png"));
        let mut k = 1;
        while path.exists() {
            path = dir.join(format!("cloudscape-{secs}-{k}.png"));
            k += 1;
        }
        self.save_screenshot(path);
    }

    /// Opens a file by what it is: a scene (TOML or a cloudscape PNG), a density grid (`.vol`)
    /// or a heightmap (GeoTIFF). Dialogs, drag-and-drop and the recent list come here.
    pub fn open_path(&mut self, path: &Path, out: &mut Vec<Command>) {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        match ext.as_str() {
            "toml" | "png" => match load_scene_file(path) {
                Ok(s) => {
                    out.push(Command::LoadScene(Box::new(s)));
                    self.status = Some((format!("opened {}", path.display()), false));
                    self.scene_path = files::scene_file_path(path.to_path_buf());
                    self.clean_pending = true;
                    self.note_recent(path);
                }
                Err(e) => self.status = Some((e.to_string(), true)),
            },
            "vol" | "vdb" => self.open_grid(path, out),
            "tif" | "tiff" => self.open_heightmap(path, out),
            _ => {
                self.status = Some((
                    format!(
                        "{}: not a file the viewer opens (.toml, scene .png, .vol, .vdb, .tif)",
                        path.display()
                    ),
                    true,
                ));
            }
        }
    }

    /// A density grid (`.vol` or `.vdb`) as the cloud layer, checked first so a bad file
    /// changes nothing.
    pub fn open_grid(&mut self, path: &Path, out: &mut Vec<Command>) {
        let is_vdb = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("vdb"));
        let read = if is_vdb {
            cloudscape::volume::vdb::read_vdb(path).map(|g| {
                format!(
                    "grid `{}`, {} × {} × {} cells",
                    g.name, g.res[0], g.res[1], g.res[2]
                )
            })
        } else {
            cloudscape::volume::vol_file::read_vol(path)
                .map(|g| format!("{} × {} × {} cells", g.res[0], g.res[1], g.res[2]))
        };
        match read {
            Ok(what) => {
                out.push(Command::Override(format!(
                    "clouds.grid={}",
                    toml::Value::String(path.display().to_string())
                )));
                out.push(Command::Override("clouds.shape=grid".into()));
                self.status = Some((format!("clouds from {} ({what})", path.display()), false));
            }
            Err(e) => self.status = Some((e.to_string(), true)),
        }
    }

    /// A heightmap as the terrain, checked first so a bad file changes nothing.
    pub fn open_heightmap(&mut self, path: &Path, out: &mut Vec<Command>) {
        match cloudscape::terrain::heightmap::load_cached(path) {
            Ok(map) => {
                out.push(Command::Override(format!(
                    "terrain.heightmap={}",
                    toml::Value::String(path.display().to_string())
                )));
                self.status = Some((
                    format!(
                        "terrain from {} ({} × {} samples)",
                        path.display(),
                        map.width,
                        map.height
                    ),
                    false,
                ));
            }
            Err(e) => self.status = Some((e.to_string(), true)),
        }
    }

    /// Files dropped on the window open as [`Self::open_path`] does.
    pub(super) fn dropped_files(&mut self, ctx: &egui::Context, out: &mut Vec<Command>) {
        let paths: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        for p in paths {
            self.open_path(&p, out);
        }
    }

    /// Puts a scene file at the top of the recent list.
    pub(super) fn note_recent(&mut self, path: &Path) {
        let path = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        self.recent.retain(|p| *p != path);
        self.recent.insert(0, path);
        self.recent.truncate(MAX_RECENT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saving_keeps_comments_order_and_unset_keys() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        let text = "# my sky\n[sun]\nzenith_deg = 60.0 # low\nazimuth_deg = 10.0\n\n[clouds]\n# thin\ndensity = 0.01\n";
        std::fs::write(&path, text).unwrap();
        let mut scene = load_scene_file(&path).unwrap();
        scene.sun.zenith_deg = 70.0;
        scene.terrain.relief = 450.0;
        let out = scene_text_to_save(&path, &scene);
        assert_eq!(
            out,
            "# my sky\n[sun]\nzenith_deg = 70.0 # low\nazimuth_deg = 10.0\n\n[clouds]\n# thin\ndensity = 0.01\n\n[terrain]\nrelief = 450.0\n"
        );
        // What is written reads back as the scene.
        std::fs::write(&path, &out).unwrap();
        assert_eq!(load_scene_file(&path).unwrap(), scene);
        // No file yet: the complete scene.
        let fresh = dir.path().join("new.toml");
        assert_eq!(scene_text_to_save(&fresh, &scene), scene_to_toml(&scene));
    }
}
