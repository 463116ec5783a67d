//! UI tests with egui_kittest (no display needed): the viewer's panels and canvas issue the
//! right commands, saves round-trip, and the UI never waits for the renderer.

use std::time::{Duration, Instant};

use cloudscape::Scene;
use cloudscape::scene::parse::{apply_override, load_scene_file};
use egui::accesskit::Role;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;

use super::file_dialog::{FileDialog, Purpose};
use super::{ORBIT_DEG_PER_POINT, ViewSettings, ViewerApp, ZOOM_PER_SCROLL_POINT};

/// A small, quick scene: the 12 km patch with cheap settings.
fn small_scene(extra: &[&str]) -> Scene {
    let mut s = Scene::bundled_patch();
    for o in ["terrain.resolution=32", "render.view_steps=16"]
        .iter()
        .chain(extra)
    {
        apply_override(&mut s, o).unwrap();
    }
    s
}

fn harness(scene: Scene) -> Harness<'static, ViewerApp> {
    let view = ViewSettings {
        resolution_scale: 0.15,
        paused: true,
        ..ViewSettings::default()
    };
    let app = ViewerApp::new(scene, None, view);
    Harness::builder()
        .with_size([900.0, 600.0])
        .build_ui_state(|ui, app: &mut ViewerApp| app.ui_contents(ui), app)
}

/// Steps the UI until `done` holds (the worker renders in the background).
fn step_until(h: &mut Harness<'static, ViewerApp>, what: &str, done: impl Fn(&ViewerApp) -> bool) {
    let start = Instant::now();
    while !done(h.state()) {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "timed out waiting for {what}"
        );
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn wait_first_frame(h: &mut Harness<'static, ViewerApp>) {
    step_until(h, "the first frame", |a| a.latest_stats().is_some());
    h.step();
}

#[test]
fn dragging_the_canvas_orbits_by_the_expected_angles() {
    let mut h = harness(small_scene(&[]));
    wait_first_frame(&mut h);
    let before = h.state().scene().camera;
    let centre = h.get_by_label("Rendered frame").rect().center();
    // Press, move in 20 small steps of (5, 2) points, release: (100, 40) points in all.
    h.drag_at(centre);
    h.step();
    let mut p = centre;
    for _ in 0..20 {
        p += egui::vec2(5.0, 2.0);
        h.hover_at(p);
        h.step();
    }
    h.drop_at(p);
    h.step();
    let after = h.state().scene().camera;
    let d_yaw = (after.yaw_deg - before.yaw_deg + 540.0).rem_euclid(360.0) - 180.0;
    let d_pitch = after.pitch_deg - before.pitch_deg;
    // Left drag of +100 points turns the camera by −100 · 0.3° in yaw, +40 · 0.3° in pitch.
    let (want_yaw, want_pitch) = (-100.0 * ORBIT_DEG_PER_POINT, 40.0 * ORBIT_DEG_PER_POINT);
    assert!(
        (d_yaw - want_yaw).abs() < 1e-3,
        "yaw changed by {d_yaw}, expected {want_yaw}"
    );
    assert!(
        (d_pitch - want_pitch).abs() < 1e-3,
        "pitch changed by {d_pitch}, expected {want_pitch}"
    );
    assert_eq!(after.distance, before.distance);
}

#[test]
fn wheel_zooms_the_distance() {
    let mut h = harness(small_scene(&[]));
    wait_first_frame(&mut h);
    let before = h.state().scene().camera.distance;
    let centre = h.get_by_label("Rendered frame").rect().center();
    h.hover_at(centre);
    h.step();
    h.event(egui::Event::MouseWheel {
        unit: egui::MouseWheelUnit::Point,
        delta: egui::vec2(0.0, 80.0),
        phase: egui::TouchPhase::Move,
        source: egui::MouseWheelSource::Wheel,
        modifiers: egui::Modifiers::NONE,
    });
    for _ in 0..120 {
        h.step();
    }
    let after = h.state().scene().camera.distance;
    let want = before * (-80.0 * ZOOM_PER_SCROLL_POINT).exp();
    assert!(
        (after / want - 1.0).abs() < 0.02,
        "distance {after}, expected ≈ {want}"
    );
}

#[test]
fn slider_change_issues_the_matching_command() {
    let mut h = harness(small_scene(&[]));
    h.step();
    h.get_by_role_and_label(Role::Slider, "Zenith")
        .set_value_accesskit(70.0);
    h.step();
    assert_eq!(h.state().scene().sun.zenith_deg, 70.0);
    h.get_by_role_and_label(Role::Slider, "Wind speed")
        .set_value_accesskit(42.0);
    h.step();
    assert_eq!(h.state().scene().clouds.wind_speed, 42.0);
    // The next render request carries the new scene.
    step_until(&mut h, "a frame with the new zenith", |a| {
        a.latest
            .as_ref()
            .is_some_and(|f| f.scene.sun.zenith_deg == 70.0 && f.scene.clouds.wind_speed == 42.0)
    });
}

#[test]
fn save_then_open_round_trips_the_scene_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("saved.toml");
    let mut h = harness(small_scene(&[
        "clouds.density=0.0123",
        "sun.azimuth_deg=33.3",
    ]));
    h.step();
    h.get_by_role_and_label(Role::Slider, "Coverage")
        .set_value_accesskit(0.61);
    h.step();
    let saved = h.state().scene();
    assert!(h.state_mut().save_scene(&path));
    assert_eq!(load_scene_file(&path).unwrap(), saved);
    // Change the scene, then open the file through the dialog's Open button.
    h.get_by_role_and_label(Role::Slider, "Coverage")
        .set_value_accesskit(0.2);
    h.step();
    assert_ne!(h.state().scene(), saved);
    h.state_mut().dialog = Some(FileDialog::new(Purpose::OpenScene, Some(&path)));
    for _ in 0..10 {
        h.step();
    }
    h.get_by_role_and_label(Role::Button, "Open").click();
    h.step();
    h.step();
    // Everything comes from the file, the resolution included.
    assert_eq!(h.state().scene(), saved);
}

#[test]
fn requests_while_a_render_is_in_flight_never_block_the_ui() {
    // A slow reference render is in flight while the user keeps moving a slider.
    let mut h = harness(small_scene(&["render.integrator=reference"]));
    h.step();
    step_until(
        &mut h,
        "the worker to start",
        super::ViewerApp::render_in_flight,
    );
    let mut longest = Duration::ZERO;
    let mut steps_while_busy = 0;
    for k in 0..30 {
        h.get_by_role_and_label(Role::Slider, "Azimuth")
            .set_value_accesskit(10.0 + k as f64);
        let t = Instant::now();
        h.step();
        longest = longest.max(t.elapsed());
        steps_while_busy += usize::from(h.state().render_in_flight());
    }
    assert!(
        steps_while_busy > 0,
        "the render finished too fast to test anything"
    );
    assert!(
        longest < Duration::from_secs(2),
        "a UI frame took {longest:?} while rendering"
    );
    // Back to the fast integrator: the newest request wins and arrives.
    h.state_mut().execute(cloudscape::Command::Override(
        "render.integrator=fast".into(),
    ));
    step_until(&mut h, "the newest frame", |a| {
        a.latest.as_ref().is_some_and(|f| {
            f.scene.sun.azimuth_deg == 39.0
                && f.scene.render.integrator == cloudscape::scene::Integrator::Fast
        })
    });
}

#[test]
fn keyboard_orbits_zooms_resets_and_pauses() {
    let mut h = harness(small_scene(&[]));
    h.step();
    let home = h.state().scene().camera;
    h.key_press(egui::Key::ArrowLeft);
    h.step();
    assert!(
        (h.state().scene().camera.yaw_deg - (home.yaw_deg + super::KEY_ORBIT_DEG)).abs() < 1e-9
    );
    h.key_press(egui::Key::Minus);
    h.step();
    assert!(h.state().scene().camera.distance > home.distance);
    h.key_press(egui::Key::R);
    h.step();
    assert_eq!(h.state().scene().camera, home);
    assert!(h.state().view.paused);
    h.key_press(egui::Key::Space);
    h.step();
    assert!(!h.state().view.paused);
}

#[test]
fn screenshots_save_the_full_quality_frame_as_png_and_exr() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(small_scene(&[]));
    wait_first_frame(&mut h);
    for name in ["shot.png", "shot.exr"] {
        let path = dir.path().join(name);
        h.state_mut().save_screenshot(path.clone());
        step_until(&mut h, name, |_| path.exists());
        let img = image::open(&path).unwrap();
        let stats = h.state().latest_stats().unwrap().clone();
        assert_eq!(
            (img.width(), img.height()),
            (stats.width, stats.height),
            "{name}"
        );
        assert!(stats.width > 10 && stats.height > 10);
    }
    // The EXR has the layers `cloudscape render -o x.exr` writes, and its composite is the
    // clouds over the attenuated terrain.
    let exr = exr::prelude::read_all_flat_layers_from_file(dir.path().join("shot.exr")).unwrap();
    let channel = |name: &str| -> Vec<f32> {
        exr.layer_data[0]
            .channel_data
            .list
            .iter()
            .find(|c| c.name.to_string() == name)
            .unwrap_or_else(|| panic!("no channel {name}"))
            .sample_data
            .values_as_f32()
            .collect()
    };
    let (r, cr, ct, tr, z) = (
        channel("R"),
        channel("clouds.R"),
        channel("clouds.T"),
        channel("terrain.R"),
        channel("depth.Z"),
    );
    let terrain_px: Vec<usize> = (0..r.len()).filter(|&k| z[k].is_finite()).collect();
    assert!(!terrain_px.is_empty());
    // Anti-aliased edge pixels are the mean of their sub-samples' composites; the layers hold
    // the pixel centre's parts.
    let size = exr.layer_data[0].size;
    let (w, rows) = (size.width(), size.height());
    let on_edge = |k: usize| cloudscape::raster::is_edge_in_depth_layer(&z, w, rows, k);
    for &k in terrain_px.iter().filter(|&&k| !on_edge(k)) {
        let composite = cr[k] + ct[k] * tr[k];
        assert!(
            (r[k] - composite).abs() <= 1e-5 + 1e-4 * r[k].abs(),
            "pixel {k}"
        );
    }
    // The PNG carries the scene of the picture: it opens as that scene (camera included),
    // and Save would not write TOML over the picture.
    let png = dir.path().join("shot.png");
    let reopened = cloudscape::scene::parse::load_scene_file(&png).unwrap();
    let shown = h.state().latest_frame_scene().unwrap();
    assert_eq!(reopened, shown);
    assert_eq!(reopened.camera, h.state().scene().camera);
    assert_eq!(super::files::scene_file_path(png.clone()), None);
    let toml = dir.path().join("s.toml");
    assert_eq!(super::files::scene_file_path(toml.clone()), Some(toml));
}

/// A slow full-quality render that is running when the worker is dropped (the viewer quits)
/// is cancelled: the drop returns (no deadlock, the thread is joined) without waiting for the
/// frame, and the worker counts the cancellation.
#[test]
fn quitting_cancels_the_render_in_flight() {
    use super::worker::{RenderRequest, RenderWorker};
    let mut s = small_scene(&["render.integrator=reference"]);
    s.render.width = 320;
    s.render.height = 240;
    let worker = RenderWorker::spawn();
    worker.request(RenderRequest {
        id: 1,
        scene: s,
        quality: cloudscape::Quality::Full,
    });
    std::thread::sleep(Duration::from_millis(200));
    assert!(worker.is_busy());
    let counter = worker.cancel_counter();
    drop(worker);
    assert_eq!(counter.load(std::sync::atomic::Ordering::Relaxed), 1);
}

/// A newer request cancels a full-quality refinement in flight: the old frame never arrives,
/// the new one does.
#[test]
fn a_new_request_cancels_a_refinement_in_flight() {
    use super::worker::{RenderRequest, RenderWorker};
    let mut slow = small_scene(&["render.integrator=reference"]);
    slow.render.width = 320;
    slow.render.height = 240;
    let mut quick = small_scene(&[]);
    quick.render.width = 40;
    quick.render.height = 30;
    let worker = RenderWorker::spawn();
    worker.request(RenderRequest {
        id: 1,
        scene: slow,
        quality: cloudscape::Quality::Full,
    });
    std::thread::sleep(Duration::from_millis(200));
    worker.request(RenderRequest {
        id: 2,
        scene: quick,
        quality: cloudscape::Quality::Preview,
    });
    let t = Instant::now();
    let frame = loop {
        if let Some(f) = worker.poll() {
            break f;
        }
        assert!(t.elapsed() < Duration::from_secs(120), "no frame arrived");
        std::thread::sleep(Duration::from_millis(5));
    };
    assert_eq!(frame.id, 2, "the cancelled refinement was delivered");
    assert_eq!(worker.cancelled_count(), 1);
}

/// The window squeezed to nothing (or minimised, which egui reports as a zero-size screen)
/// and back: no panic, no zero-size render request, and pictures resume.
#[test]
fn window_resized_to_zero_and_back_keeps_working() {
    let mut h = harness(small_scene(&[]));
    h.step();
    for size in [[0.0, 0.0], [1.0, 1.0], [0.0, 600.0], [3.0, 2.0]] {
        h.set_size(egui::vec2(size[0], size[1]));
        for _ in 0..5 {
            h.step();
        }
        let s = h.state().scene();
        assert!(s.render.width >= 1 && s.render.height >= 1, "{size:?}");
    }
    h.set_size(egui::vec2(900.0, 600.0));
    h.step();
    let want = h.state().scene();
    step_until(&mut h, "a frame after the resize", |a| {
        a.shown_scene()
            .is_some_and(|s| s.render.width == want.render.width)
    });
}

/// Opens `path` through File > Open density grid and waits for a frame of it: the grid becomes
/// the cloud layer (`clouds.shape = "grid"`) and is marched.
fn open_grid_and_render(h: &mut Harness<'static, ViewerApp>, path: &std::path::Path) {
    h.state_mut().dialog = Some(FileDialog::new(Purpose::OpenGrid, Some(path)));
    for _ in 0..10 {
        h.step();
    }
    h.get_by_role_and_label(Role::Button, "Open").click();
    h.step();
    h.step();
    let s = h.state().scene();
    assert_eq!(s.clouds.shape, cloudscape::scene::CloudShape::Grid);
    assert_eq!(s.clouds.grid, path.display().to_string());
    step_until(h, "a frame of the grid", |a| {
        a.shown_scene()
            .is_some_and(|s| s.clouds.shape == cloudscape::scene::CloudShape::Grid)
    });
    assert!(h.state().latest_stats().is_some_and(|st| st.view_rays > 0));
}

/// File > Open density grid: the chosen `.vol` becomes the cloud layer (`clouds.shape =
/// "grid"`), and a frame of it is rendered.
#[test]
fn opening_a_density_grid_renders_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("box.vol");
    let grid = cloudscape::volume::vol_file::VolGrid {
        res: [4, 2, 4],
        bounds: cloudscape::math::Aabb::new(
            glam::Vec3::new(-3000.0, 1500.0, -3000.0),
            glam::Vec3::new(3000.0, 2500.0, 3000.0),
        ),
        values: vec![0.004; 32],
    };
    cloudscape::volume::vol_file::write_vol(&path, &grid).unwrap();
    let mut h = harness(small_scene(&[]));
    h.step();
    open_grid_and_render(&mut h, &path);
}

/// An OpenVDB file opens the same way; the Clouds panel then offers its size and up axis, and a
/// level set (not a density) changes nothing and says why.
#[test]
fn opening_an_openvdb_grid_renders_it_and_refuses_a_level_set() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../engine/tests/data/vdb");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("puff.vdb");
    std::fs::copy(data.join("puff_blosc.vdb"), &path).unwrap();
    let bad = dir.path().join("surface.vdb");
    std::fs::copy(data.join("level_set.vdb"), &bad).unwrap();
    let mut h = harness(small_scene(&["clouds.grid_scale_m=40"]));
    h.step();
    let mut cmds = Vec::new();
    h.state_mut().open_path(&bad, &mut cmds);
    assert!(cmds.is_empty());
    let status = h.state().status.clone().unwrap();
    assert!(status.1 && status.0.contains("level set"), "{status:?}");
    open_grid_and_render(&mut h, &path);
    assert!(
        h.query_all_by_label("Grid metres per unit")
            .next()
            .is_some()
    );
    assert!(h.query_all_by_label("Grid up axis").next().is_some());
    assert!(h.query_all_by_label("Grid bottom").next().is_some());
    // The procedural cloud's controls do not apply to a grid and are not shown.
    assert!(h.query_all_by_label("Coverage").next().is_none());
    assert!(h.query_all_by_label("Noise scale").next().is_none());
}

/// The photon count of multiple scattering is offered while multiple scattering is on, and
/// not when it is off.
#[test]
fn the_photon_count_is_offered_with_multiple_scattering() {
    let mut h = harness(small_scene(&[]));
    h.step();
    assert!(h.query_all_by_label("Photons").next().is_some());
    let mut h = harness(small_scene(&["clouds.multiscatter=false"]));
    h.step();
    assert!(h.query_all_by_label("Photons").next().is_none());
}

/// Progressive refinement: with the camera still, the full frame (adaptive sampling,
/// interpolated pixels) is followed by the same frame with every cloud pixel marched, and then
/// nothing more is rendered.
#[test]
fn a_still_camera_refines_to_every_pixel_marched() {
    let view = ViewSettings {
        resolution_scale: 0.6,
        paused: true,
        ..ViewSettings::default()
    };
    let app = ViewerApp::new(small_scene(&[]), None, view);
    let mut h = Harness::builder()
        .with_size([900.0, 600.0])
        .build_ui_state(|ui, app: &mut ViewerApp| app.ui_contents(ui), app);
    let full = |a: &ViewerApp| {
        a.latest
            .as_ref()
            .filter(|f| f.quality == cloudscape::Quality::Full)
            .map(|f| (f.stats.pixels_interpolated, f.stats.view_rays))
    };
    step_until(&mut h, "the adaptive full frame", |a| {
        full(a).is_some_and(|(interpolated, _)| interpolated > 0)
    });
    let (interpolated, rays) = full(h.state()).unwrap_or_default();
    assert!(
        h.state().scene().render.height >= 224,
        "the canvas is too small for adaptive sampling"
    );
    step_until(&mut h, "the refined frame", |a| {
        full(a).is_some_and(|(i, _)| i == 0)
    });
    let (_, refined_rays) = full(h.state()).unwrap_or_default();
    assert_eq!(
        refined_rays,
        rays + interpolated,
        "every in-box pixel marched"
    );
    assert!(h.state().shown.as_ref().is_some_and(|k| k.refined));
    for _ in 0..20 {
        h.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        !h.state().render_in_flight(),
        "rendering after the refinement"
    );
}

/// Choosing `path` while the camera is still: the picture accumulates over several frames
/// (each shows more samples than the last), stops at `render.spp`, and the Stats panel shows
/// the count.
#[test]
fn path_accumulates_progressively_and_stops_at_spp() {
    let mut h = harness(small_scene(&[]));
    wait_first_frame(&mut h);
    h.state_mut().execute(cloudscape::Command::Override(
        "render.integrator=path".into(),
    ));
    h.state_mut()
        .execute(cloudscape::Command::Override("render.spp=24".into()));
    let mut seen: Vec<u32> = Vec::new();
    let start = Instant::now();
    loop {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "timed out: {seen:?}"
        );
        h.step();
        std::thread::sleep(Duration::from_millis(10));
        let Some(f) = h.state().latest.as_ref() else {
            continue;
        };
        if f.scene.render.integrator != cloudscape::scene::Integrator::Path
            || f.quality != cloudscape::Quality::Full
        {
            continue;
        }
        if seen.last() != Some(&f.stats.spp) {
            seen.push(f.stats.spp);
        }
        if f.stats.spp >= 24 {
            break;
        }
    }
    assert!(seen.len() >= 2, "one frame only: {seen:?}");
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    assert_eq!(seen.last(), Some(&24), "stops at render.spp");
    let done = h.state().latest_stats().unwrap().clone();
    assert!(done.noise_rel.is_some_and(|n| n > 0.0 && n < 0.1));
    // Nothing more is asked for once done.
    for _ in 0..20 {
        h.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(!h.state().render_in_flight());
    assert_eq!(h.state().latest_stats().unwrap().spp, 24);
    let _ = h.get_by_label("24 / 24 spp (done)");
}

/// File → Export animation… writes the frames of the current view in the background, with
/// the progress shown and the UI running; a bad name is refused in the dialog.
#[test]
fn export_animation_writes_frames_from_the_dialog() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(small_scene(&["render.width=200", "render.height=150"]));
    wait_first_frame(&mut h);
    h.get_by_role_and_label(Role::Button, "File").click();
    for _ in 0..4 {
        h.step();
    }
    h.get_by_role_and_label(Role::Button, "Export animation…")
        .click();
    for _ in 0..2 {
        h.step();
    }
    assert!(h.state().export_dialog.is_some());
    // A name without a frame number is refused where it was typed.
    let d = h.state_mut().export_dialog.as_mut().unwrap();
    d.frames = 3;
    d.fps = 10.0;
    d.path = dir.path().join("still.png").display().to_string();
    h.step();
    h.get_by_role_and_label(Role::Button, "Export").click();
    h.step();
    h.step();
    let d = h.state().export_dialog.as_ref().unwrap();
    assert!(
        d.error.as_deref().unwrap().contains("frame number"),
        "{:?}",
        d.error
    );
    assert!(h.state().export_job.is_none());
    let pattern = dir.path().join("f_%02d.png").display().to_string();
    h.state_mut().export_dialog.as_mut().unwrap().path = pattern;
    h.step();
    h.get_by_role_and_label(Role::Button, "Export").click();
    h.step();
    assert!(h.state().export_job.is_some());
    assert!(h.state().export_dialog.is_none());
    step_until(&mut h, "the export", |a| a.export_job.is_none());
    for k in 0..3 {
        assert!(
            dir.path().join(format!("f_{k:02}.png")).is_file(),
            "frame {k}"
        );
    }
    let (msg, is_err) = h.state().status.clone().unwrap();
    assert!(!is_err && msg.contains("exported 3 frames"), "{msg}");
    // The frames have the scene's resolution.
    let s = h.state().scene();
    let img = image::open(dir.path().join("f_00.png")).unwrap();
    assert_eq!(
        (img.width(), img.height()),
        (s.render.width, s.render.height)
    );
}

#[test]
fn a_running_export_can_be_cancelled() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(small_scene(&[]));
    wait_first_frame(&mut h);
    let clip = dir.path().join("clip.apng");
    h.state_mut()
        .start_export(10_000, 24.0, 0.0, &clip)
        .unwrap();
    step_until(&mut h, "the first exported frame", |a| {
        a.export_job
            .as_ref()
            .is_some_and(|j| j.done.load(std::sync::atomic::Ordering::Relaxed) > 0)
    });
    h.get_by_role_and_label(Role::Button, "Cancel").click();
    step_until(&mut h, "the cancellation", |a| a.export_job.is_none());
    let (msg, is_err) = h.state().status.clone().unwrap();
    assert!(is_err && msg.contains("cancelled"), "{msg}");
    // Nothing of a cancelled clip is left: no file, no temporary file.
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
}

/// A slow full-quality frame shows its progress over the canvas; Cancel stops it, the picture
/// stays, and nothing renders again until the scene changes.
#[test]
fn slow_frames_show_progress_and_cancel() {
    let mut s = small_scene(&["render.integrator=reference"]);
    s.terrain.resolution = 16;
    let view = ViewSettings {
        resolution_scale: 0.6,
        paused: true,
        ..ViewSettings::default()
    };
    let app = ViewerApp::new(s, None, view);
    let mut h = Harness::builder()
        .with_size([900.0, 600.0])
        .build_ui_state(|ui, app: &mut ViewerApp| app.ui_contents(ui), app);
    step_until(&mut h, "the progress bar", |a| {
        a.worker.slow_render(super::SLOW_FRAME).is_some()
    });
    // An area is measured on its first frame and drawn from the second.
    h.step();
    h.step();
    let before = h.state().worker.cancelled_count();
    h.get_by_label("Cancel").click();
    h.step();
    step_until(&mut h, "the cancellation", |a| {
        a.worker.cancelled_count() > before && !a.worker.is_busy()
    });
    for _ in 0..5 {
        h.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        !h.state().worker.is_busy(),
        "the cancelled frame was asked for again"
    );
    assert!(h.query_by_label("Cancel").is_none());
}

/// File → Open heightmap: the shipped DEM becomes the terrain (a frame of it draws the
/// terrain), the Terrain panel shows it, and a file that is not a heightmap is refused in the
/// status line without changing the scene.
#[test]
fn opening_a_heightmap_makes_it_the_terrain() {
    let dem = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/dem/elev.tif");
    let mut h = harness(small_scene(&[]));
    h.step();
    h.state_mut().dialog = Some(FileDialog::new(Purpose::OpenHeightmap, Some(&dem)));
    for _ in 0..10 {
        h.step();
    }
    h.get_by_role_and_label(Role::Button, "Open").click();
    h.step();
    h.step();
    let s = h.state().scene();
    assert_eq!(s.terrain.heightmap, dem.display().to_string());
    step_until(&mut h, "a frame of the heightmap", |a| {
        a.shown_scene()
            .is_some_and(|s| !s.terrain.heightmap.is_empty())
    });
    assert!(
        h.state()
            .latest_stats()
            .is_some_and(|st| st.triangles_drawn > 0)
    );
    // Fold the sections above so the Terrain section is in view.
    for header in ["Sun", "Clouds", "Terrain & sky"] {
        // The section's header comes before any widget of the same name.
        h.get_all_by_label(header).next().unwrap().click();
        h.step();
    }
    h.step();
    assert!(h.query_by_label("Heightmap: elev.tif").is_some());
    // Not a heightmap: refused, the scene keeps the DEM.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.png");
    std::fs::write(&bad, b"not a png").unwrap();
    h.state_mut().dialog = Some(FileDialog::new(Purpose::OpenHeightmap, Some(&bad)));
    for _ in 0..10 {
        h.step();
    }
    h.get_by_role_and_label(Role::Button, "Open").click();
    h.step();
    assert_eq!(
        h.state().scene().terrain.heightmap,
        dem.display().to_string()
    );
    let status = h.state().status.clone().unwrap_or_default();
    assert!(
        status.1 && status.0.contains("neither a PNG nor a TIFF"),
        "{status:?}"
    );
}

/// A file dropped on the window, as the integration hands it to egui.
#[derive(Debug)]
struct Dropped(std::path::PathBuf);

impl egui::DroppedFile for Dropped {
    fn path(&self) -> &std::path::Path {
        &self.0
    }
    fn bytes(&self) -> Result<Vec<u8>, String> {
        std::fs::read(&self.0).map_err(|e| e.to_string())
    }
}

/// The scene's resolution is its own: kept when a file opens, shown fitted with its aspect
/// ratio, and set from the Render panel (Fit canvas takes the canvas's pixels).
#[test]
fn the_scene_resolution_is_kept_and_letterboxed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wide.toml");
    std::fs::write(
        &path,
        "[render]\nwidth = 400\nheight = 100\nview_steps = 16\n",
    )
    .unwrap();
    let mut h = harness(small_scene(&[]));
    wait_first_frame(&mut h);
    h.state_mut().dialog = Some(FileDialog::new(Purpose::OpenScene, Some(&path)));
    for _ in 0..10 {
        h.step();
    }
    h.get_by_role_and_label(Role::Button, "Open").click();
    h.step();
    let s = h.state().scene();
    assert_eq!((s.render.width, s.render.height), (400, 100));
    // The full frame rendered is the scene's size × the render scale (the panel's slider
    // holds it at its least, 0.2).
    let scale = h.state().view.resolution_scale;
    let want = (
        (400.0 * scale).round() as u32,
        (100.0 * scale).round() as u32,
    );
    step_until(&mut h, "a full frame of the wide scene", |a| {
        a.latest_stats()
            .is_some_and(|st| (st.width, st.height) == want)
    });
    h.step();
    let r = h.get_by_label("Rendered frame").rect();
    assert!((r.width() / r.height() - 4.0).abs() < 0.05, "{r:?}");
    // Fold the sections above so the Render section is in view.
    for header in ["Sun", "Clouds"] {
        h.get_all_by_label(header).next().unwrap().click();
        h.step();
    }
    h.step();
    h.get_by_role_and_label(Role::Button, "Fit canvas").click();
    h.step();
    let s = h.state().scene();
    let canvas = h.state().canvas_px.unwrap();
    assert_eq!((s.render.width, s.render.height), canvas);
    assert!(canvas.0 > 100 && canvas.1 > 100);
}

/// Ctrl+Z takes back a slider drag as one step and a camera move as another; Ctrl+Shift+Z
/// brings them back; Edit shows them.
#[test]
fn undo_and_redo_take_back_edits_a_drag_at_a_time() {
    let mut h = harness(small_scene(&[]));
    for _ in 0..8 {
        h.step();
    }
    let start = h.state().scene();
    // One drag: three values a quarter second apart, then a still second.
    for v in [0.3, 0.35, 0.4] {
        h.get_by_role_and_label(Role::Slider, "Coverage")
            .set_value_accesskit(v);
        h.step();
    }
    for _ in 0..8 {
        h.step();
    }
    let after_drag = h.state().scene();
    assert_eq!(after_drag.clouds.coverage, 0.4);
    h.key_press(egui::Key::ArrowLeft);
    for _ in 0..8 {
        h.step();
    }
    assert_ne!(h.state().scene().camera, start.camera);
    let cmd = egui::Modifiers::COMMAND;
    h.key_press_modifiers(cmd, egui::Key::Z);
    h.step();
    let s = h.state().scene();
    assert_eq!(
        (s.camera.clone(), s.clouds.coverage),
        (start.camera.clone(), 0.4)
    );
    h.key_press_modifiers(cmd, egui::Key::Z);
    h.step();
    assert_eq!(h.state().scene().clouds.coverage, start.clouds.coverage);
    h.key_press_modifiers(cmd | egui::Modifiers::SHIFT, egui::Key::Z);
    h.step();
    assert_eq!(h.state().scene().clouds.coverage, 0.4);
}

/// The title names the file and marks unsaved changes; quitting with them asks first; saving
/// clears the mark and keeps the file's comments; dropped files open; recent files are kept.
#[test]
fn title_dirty_marker_quit_question_drop_and_recent() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mine.toml");
    std::fs::write(
        &path,
        "# my favourite sky\n[clouds]\ncoverage = 0.5 # fair\n",
    )
    .unwrap();
    let scene = load_scene_file(&path).unwrap();
    let mut s = small_scene(&[]);
    s.clouds = scene.clouds.clone();
    let mut h = harness(s);
    h.step();
    // Dropping the file opens it.
    h.input_mut()
        .dropped_files
        .push(std::sync::Arc::new(Dropped(path.clone())));
    h.step();
    h.step();
    assert_eq!(h.state().window_title(), "mine.toml — cloudscape");
    assert_eq!(
        h.state().recent.first(),
        Some(&path.canonicalize().unwrap())
    );
    h.get_by_role_and_label(Role::Slider, "Coverage")
        .set_value_accesskit(0.7);
    h.step();
    assert_eq!(h.state().window_title(), "mine.toml • — cloudscape");
    let ctx = h.ctx.clone();
    h.state_mut().request_quit(&ctx);
    h.step();
    h.step();
    assert!(h.query_by_label("Unsaved changes").is_some());
    h.get_by_role_and_label(Role::Button, "Cancel").click();
    h.step();
    h.step();
    assert!(h.query_by_label("Unsaved changes").is_none());
    // Ctrl+S saves over the file, keeping its comments.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.step();
    assert_eq!(h.state().window_title(), "mine.toml — cloudscape");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.starts_with("# my favourite sky\n[clouds]\ncoverage = 0.7 # fair\n"),
        "{text}"
    );
    // Moving the camera is a change too; the wind's clock is not.
    h.key_press(egui::Key::ArrowUp);
    h.step();
    assert!(h.state().is_dirty());
}

/// A full-quality frame's own error estimate shows in Stats, in percent (or as a number below
/// 0.01 %).
#[test]
fn stats_show_the_frames_error_estimate() {
    let mut h = harness(small_scene(&[]));
    step_until(&mut h, "a full-quality frame", |a| {
        a.latest
            .as_ref()
            .is_some_and(|f| f.quality == cloudscape::Quality::Full)
    });
    h.step();
    let s = h.state().latest_stats().unwrap().clone();
    let e = s.error_estimate.expect("an estimate");
    assert!(e > 0.0 && e < 0.2, "{e}");
    let text = super::panels::estimate_text(e, s.cloud_error_estimate);
    let _ = h.get_by_label("error (est.)");
    let _ = h.get_by_label(&text);
    assert_eq!(
        super::panels::estimate_text(0.0123, Some(2e-5)),
        "1.23 %, clouds 2.0e-5"
    );
}
