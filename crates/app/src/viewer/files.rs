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
                    Purpose::OpenScene => match load_scene_file(&path) {
                        Ok(mut s) => {
                            let cur = self.facade.scene();
                            s.render.width = cur.render.width;
                            s.render.height = cur.render.height;
                            out.push(Command::LoadScene(Box::new(s)));
                            self.status = Some((format!("opened {}", path.display()), false));
                            self.scene_path = scene_file_path(path);
                        }
                        Err(e) => self.status = Some((e.to_string(), true)),
                    },
                    Purpose::SaveScene => {
                        if self.save_scene(&path) {
                            self.scene_path = Some(path);
                        }
                    }
                    Purpose::SavePng | Purpose::SaveExr => self.save_screenshot(path),
                    Purpose::OpenHeightmap => {
                        match cloudscape::terrain::heightmap::load_cached(&path) {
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
                let scene = f.scene.clone();
                self.write_image(&path, w, h, &rad, &scene);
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
            &frame.scene,
        );
    }

    pub(super) fn write_image(
        &mut self,
        path: &Path,
        w: u32,
        h: u32,
        radiance: &[glam::Vec3],
        scene: &cloudscape::Scene,
    ) {
        let exposure = scene.render.exposure as f32;
        self.status = Some(
            match save_image(path, w, h, radiance, exposure, Some(scene)) {
                Ok(()) => (format!("saved {}", path.display()), false),
                Err(e) => (format!("{e:#}"), true),
            },
        );
    }
}
