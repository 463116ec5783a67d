//! The command facade (the original design's architecture: a facade over scene, camera and
//! render managers): every change — a parameter, a camera move, loading
//! a scene, rendering — is a [`Command`] executed by the [`Facade`], which works through three
//! managers. The CLI, the viewer and the tests only build commands.
//!
//! - [`SceneManager`](crate::command::SceneManager): sun, clouds, terrain, sky, render settings
//!   (a validated [`Scene`]).
//! - [`CameraManager`](crate::command::CameraManager): the orbit camera, and the scene's camera
//!   to reset to.
//! - [`RenderManager`]: framebuffer caches (mesh, noise textures, sky) and the passes.

use crate::camera::{PITCH_LIMIT_DEG, orbit};
use crate::render::{Frame, RenderManager, SceneCheckError, check_scene};
use crate::scene::params::{self, ParamValue, ValueError};
use crate::scene::parse::apply_override;
use crate::scene::{CameraSettings, Scene, SceneError};

/// How far above the horizon terrain the viewer's camera moves stop (m).
pub const GROUND_CLEARANCE_M: f64 = 2.0;

/// One operation on the engine.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Replace the whole scene (from a file, a preset or a test); the camera resets to it.
    LoadScene(Box<Scene>),
    /// Go back to an earlier state of the same scene (undo, redo): scene and camera as given,
    /// the camera that Reset returns to unchanged.
    RestoreScene(Box<Scene>),
    /// Set one scene key (validated against the registry).
    SetParam {
        /// The dotted key, e.g. `clouds.density`.
        key: String,
        /// Its new value.
        value: ParamValue,
    },
    /// Set one key from `KEY=VALUE` text, exactly like `--set`.
    Override(String),
    /// Rotate the orbit camera (degrees); pitch is clamped.
    Orbit {
        /// Yaw change (degrees).
        d_yaw_deg: f64,
        /// Pitch change (degrees).
        d_pitch_deg: f64,
    },
    /// Multiply the camera distance (clamped to its range).
    Zoom {
        /// Multiplies the distance.
        factor: f64,
    },
    /// Move the pivot in the view plane (metres).
    Pan {
        /// Along the image's right (m).
        right_m: f64,
        /// Along the image's up (m).
        up_m: f64,
    },
    /// Restore the scene's camera.
    ResetCamera,
    /// Set the image size.
    Resize {
        /// Image width (px).
        width: u32,
        /// Image height (px).
        height: u32,
    },
    /// Set the animation time (s).
    SetTime(f64),
    /// Advance the animation time (s).
    AdvanceTime(f64),
}

/// Errors of commands: a scene value that failed validation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// A value refused for its key.
    #[error(transparent)]
    Value(#[from] ValueError),
    /// A scene that cannot be rendered (memory, grid file).
    #[error(transparent)]
    Check(#[from] SceneCheckError),
    /// A scene file or an override that could not be read.
    #[error(transparent)]
    Scene(#[from] SceneError),
}

/// Owns the scene (all but the camera).
#[derive(Clone, Debug, Default)]
pub struct SceneManager {
    scene: Scene,
}

/// Owns the orbit camera and the scene's camera it resets to.
#[derive(Clone, Debug)]
pub struct CameraManager {
    camera: CameraSettings,
    home: CameraSettings,
}

/// The facade.
pub struct Facade {
    scenes: SceneManager,
    camera: CameraManager,
    renderer: RenderManager,
}

impl Facade {
    /// A facade over `scene`, its camera as the home camera, and empty render caches.
    pub fn new(scene: Scene) -> Facade {
        Facade {
            camera: CameraManager {
                camera: scene.camera.clone(),
                home: scene.camera.clone(),
            },
            scenes: SceneManager { scene },
            renderer: RenderManager::new(),
        }
    }

    fn load(&mut self, scene: Scene) {
        self.camera = CameraManager {
            camera: scene.camera.clone(),
            home: scene.camera.clone(),
        };
        self.scenes.scene = scene;
    }

    /// The current scene, with the current camera.
    pub fn scene(&self) -> Scene {
        let mut s = self.scenes.scene.clone();
        s.camera = self.camera.camera.clone();
        s
    }

    /// The orbit camera as it is now.
    pub fn camera(&self) -> &CameraSettings {
        &self.camera.camera
    }

    /// Executes one command. On error nothing changes.
    pub fn execute(&mut self, cmd: Command) -> Result<(), CommandError> {
        match cmd {
            Command::LoadScene(scene) => {
                check_scene(&scene)?;
                self.load(*scene);
            }
            Command::RestoreScene(scene) => self.commit(*scene, false)?,
            Command::SetParam { key, value } => {
                let mut s = self.scene();
                params::set(&mut s, &key, value)?;
                self.commit(s, key.starts_with("camera."))?;
            }
            Command::Override(text) => {
                let mut s = self.scene();
                apply_override(&mut s, &text)?;
                self.commit(s, text.trim_start().starts_with("camera."))?;
            }
            Command::Orbit {
                d_yaw_deg,
                d_pitch_deg,
            } => {
                // Into the ground, the pitch stops and the turn goes on.
                let mut turned = self.camera.camera.clone();
                orbit::rotate(&mut turned, d_yaw_deg, d_pitch_deg);
                if self.below_ground(&turned) {
                    turned = self.camera.camera.clone();
                    orbit::rotate(&mut turned, d_yaw_deg, 0.0);
                }
                self.move_camera(turned);
            }
            Command::Zoom { factor } => {
                let mut c = self.camera.camera.clone();
                orbit::zoom(&mut c, factor);
                self.move_camera(c);
            }
            Command::Pan { right_m, up_m } => {
                let mut c = self.camera.camera.clone();
                orbit::pan(&mut c, right_m, up_m);
                self.move_camera(c);
            }
            Command::ResetCamera => self.camera.camera = self.camera.home.clone(),
            Command::Resize { width, height } => {
                let mut s = self.scene();
                params::set(&mut s, "render.width", ParamValue::Int(width as u64)).and_then(
                    |_| params::set(&mut s, "render.height", ParamValue::Int(height as u64)),
                )?;
                self.commit(s, false)?;
            }
            Command::SetTime(t) => {
                let mut s = self.scene();
                params::set(&mut s, "render.time", ParamValue::Float(t))?;
                self.commit(s, false)?;
            }
            Command::AdvanceTime(dt) => {
                let t = self.scenes.scene.render.time + dt;
                // Wrap long animations instead of refusing them.
                let t = if t > params::MAX_TIME {
                    t.rem_euclid(params::MAX_TIME)
                } else {
                    t
                };
                self.execute(Command::SetTime(t))?;
            }
        }
        debug_assert!(self.camera.camera.pitch_deg.abs() <= 90.0 || PITCH_LIMIT_DEG < 90.0);
        Ok(())
    }

    /// Whether the eye of `camera` lies less than [`GROUND_CLEARANCE_M`] above the terrain
    /// drawn to the horizon (`terrain.lod`; the patch may be seen from below, and a
    /// heightmap's terrain is not checked).
    fn below_ground(&self, camera: &CameraSettings) -> bool {
        let t = &self.scenes.scene.terrain;
        if !(t.enabled && t.lod && t.heightmap.is_empty()) {
            return false;
        }
        let eye = crate::camera::View::new(camera, 1, 1).eye.as_dvec3();
        let ground = crate::terrain::Ground::new(t, None).bent(t.planet_radius_m);
        eye.y < ground.surface_y(eye.x, eye.z) + GROUND_CLEARANCE_M
    }

    /// Moves the orbit camera, unless the move takes the eye into the ground from above it
    /// (the camera stops at the ground instead; a camera already below may move anywhere).
    fn move_camera(&mut self, camera: CameraSettings) {
        if !self.below_ground(&camera) || self.below_ground(&self.camera.camera) {
            self.camera.camera = camera;
        }
    }

    /// Stores an edited scene (refused if its render would not fit in memory); a camera key
    /// also moves the home camera.
    fn commit(&mut self, s: Scene, camera_key: bool) -> Result<(), CommandError> {
        check_scene(&s)?;
        self.camera.camera = s.camera.clone();
        if camera_key {
            self.camera.home = s.camera.clone();
        }
        self.scenes.scene = s;
        Ok(())
    }

    /// Renders the current scene.
    pub fn render(&mut self) -> Frame {
        let scene = self.scene();
        self.renderer.render(&scene)
    }

    /// The render manager (its caches hold the last frame's layers).
    pub fn renderer(&self) -> &RenderManager {
        &self.renderer
    }

    /// Renders the current scene at full quality, counting its long passes off in `progress`
    /// (for a progress bar on another thread).
    pub fn render_observed(&mut self, progress: &crate::render::FrameProgress) -> Frame {
        let scene = self.scene();
        self.renderer
            .render_observed(&scene, crate::Quality::Full, progress)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_change_the_scene_and_errors_change_nothing() {
        let mut f = Facade::new(Scene::default());
        f.execute(Command::Override("clouds.density=0.02".into()))
            .unwrap();
        assert_eq!(f.scene().clouds.density, 0.02);
        let before = f.scene();
        assert!(
            f.execute(Command::Override("clouds.density=-1".into()))
                .is_err()
        );
        assert!(
            f.execute(Command::SetParam {
                key: "sun.zenith_deg".into(),
                value: ParamValue::Float(f64::NAN)
            })
            .is_err()
        );
        assert!(
            f.execute(Command::Resize {
                width: 0,
                height: 0
            })
            .is_err()
        );
        assert_eq!(f.scene(), before);
    }

    /// Over the terrain to the horizon the camera stops at the ground: pitching up from a low
    /// camera keeps the turn and the eye above the grass; zooming or panning into a hill is
    /// refused; from above, everything else moves as before.
    #[test]
    fn camera_moves_stop_at_the_horizon_terrain() {
        let mut s = Scene::default();
        s.terrain.lod = true;
        s.camera.pivot = [0.0, 300.0, 0.0];
        s.camera.distance = 2000.0;
        s.camera.pitch_deg = 5.0;
        let mut f = Facade::new(s.clone());
        let ground = crate::terrain::Ground::new(&s.terrain, None).bent(s.terrain.planet_radius_m);
        let eye_height = |f: &Facade| {
            let e = crate::camera::View::new(f.camera(), 1, 1).eye.as_dvec3();
            e.y - ground.surface_y(e.x, e.z)
        };
        assert!(eye_height(&f) > GROUND_CLEARANCE_M);
        let yaw = f.camera().yaw_deg;
        f.execute(Command::Orbit {
            d_yaw_deg: 20.0,
            d_pitch_deg: -60.0,
        })
        .unwrap();
        assert!(eye_height(&f) >= GROUND_CLEARANCE_M, "{}", eye_height(&f));
        assert_eq!(f.camera().pitch_deg, 5.0);
        assert!((f.camera().yaw_deg - yaw - 20.0).abs() < 1e-9);
        for _ in 0..400 {
            f.execute(Command::Pan {
                right_m: 0.0,
                up_m: -50.0,
            })
            .unwrap();
        }
        assert!(eye_height(&f) >= GROUND_CLEARANCE_M);
        // Up and around moves freely; the patch may still be seen from below.
        f.execute(Command::Orbit {
            d_yaw_deg: 0.0,
            d_pitch_deg: 30.0,
        })
        .unwrap();
        assert_eq!(f.camera().pitch_deg, 35.0);
        let mut patch = Facade::new(Scene::default());
        patch
            .execute(Command::Orbit {
                d_yaw_deg: 0.0,
                d_pitch_deg: -80.0,
            })
            .unwrap();
        assert!(patch.camera().pitch_deg < -50.0);
    }

    #[test]
    fn orbit_zoom_pan_reset() {
        let mut f = Facade::new(Scene::default());
        let home = f.camera().clone();
        f.execute(Command::Orbit {
            d_yaw_deg: 10.0,
            d_pitch_deg: 500.0,
        })
        .unwrap();
        assert_eq!(f.camera().pitch_deg, PITCH_LIMIT_DEG);
        assert!((f.camera().yaw_deg - (home.yaw_deg + 10.0)).abs() < 1e-9);
        f.execute(Command::Zoom { factor: 1e-9 }).unwrap();
        assert_eq!(f.camera().distance, 1.0);
        f.execute(Command::Pan {
            right_m: 5.0,
            up_m: 0.0,
        })
        .unwrap();
        assert_ne!(f.camera().pivot, home.pivot);
        f.execute(Command::ResetCamera).unwrap();
        assert_eq!(*f.camera(), home);
    }
}
