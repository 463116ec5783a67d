//! Files: the open/save dialogs, scene files and screenshots (the full-quality frame of the
//! current view), each written atomically.

use super::schedule::same_picture;
use super::*;

/// The file Save writes for a scene opened from `path`: the file itself, except a picture
/// (its scene is read from the PNG, but saving writes TOML, so Save asks for a name).
pub(super) fn scene_file_path(path: PathBuf) -> Option<PathBuf> {
    let picture = path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("png"));
    (!picture).then_some(path)
}

impl ViewerApp {
    pub(super) fn file_dialog(&mut self, ctx: &egui::Context, out: &mut Vec<Command>) {
        let Some(d) = &mut self.dialog else { return };
        let purpose = d.purpose;
        match d.ui(ctx) {
            DialogResult::Open => {}
            DialogResult::Cancelled => self.dialog = None,
            DialogResult::Chosen(path) => {
                self.dialog = None;
                match purpose {
                    Purpose::OpenScene | Purpose::OpenGrid => self.open_path(&path, out),
                    Purpose::OpenHeightmap => self.open_heightmap(&path, out),
                    Purpose::SaveScene => {
                        if self.save_scene(&path) {
                            self.scene_path = Some(path);
                            if self.quit_after_save {
                                self.may_close = true;
                                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                            }
                        }
                        self.quit_after_save = false;
                    }
                    Purpose::SavePng | Purpose::SaveExr => self.save_screenshot(path),
                }
            }
        }
    }

    /// Saves the current scene as TOML, atomically. Over a scene file, only the keys that
    /// changed are rewritten: the file's comments, key order and left-out keys stay.
    pub fn save_scene(&mut self, path: &Path) -> bool {
        let text = super::editor::scene_text_to_save(path, &self.scene());
        match save_text(path, &text) {
            Ok(()) => {
                self.status = Some((format!("saved {}", path.display()), false));
                self.mark_clean();
                self.note_recent(path);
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
            Some(f)
                if f.quality == Quality::Full
                    && same_picture(&f.scene, &current)
                    && (f.stats.width, f.stats.height)
                        == (current.render.width, current.render.height) =>
            {
                let (w, h, rad) = (f.stats.width, f.stats.height, f.radiance.clone());
                let (scene, layers) = (f.scene.clone(), f.layers.clone());
                self.write_image(&path, w, h, &rad, layers.as_ref(), &scene);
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

    pub(super) fn save_screenshot_now(&mut self, frame: &RenderedFrame, path: &Path) {
        self.write_image(
            path,
            frame.stats.width,
            frame.stats.height,
            &frame.radiance,
            frame.layers.as_ref(),
            &frame.scene,
        );
    }

    pub(super) fn write_image(
        &mut self,
        path: &Path,
        w: u32,
        h: u32,
        radiance: &[glam::Vec3],
        layers: Option<&cloudscape::render::FrameLayers>,
        scene: &cloudscape::Scene,
    ) {
        let exposure = scene.render.exposure as f32;
        let is_exr = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
        let saved = match layers {
            // An EXR gets the layers and the camera, as `cloudscape render -o x.exr` writes it.
            Some(layers) if is_exr => {
                cloudscape::output::save_exr_layers(path, w, h, radiance, layers, scene)
            }
            _ => save_image(path, w, h, radiance, exposure, Some(scene)),
        };
        self.status = Some(match saved {
            Ok(()) => (format!("saved {}", path.display()), false),
            Err(e) => (format!("{e:#}"), true),
        });
    }
}
