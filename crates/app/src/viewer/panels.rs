//! The side panel's groups. Each is a small struct with a `ui` that reads the current scene and
//! pushes [`Command`]s; none of them mutates the scene.

use std::ops::RangeInclusive;

use cloudscape::Command;
use cloudscape::scene::params::{self, ParamValue};
use cloudscape::scene::{CloudShape, Integrator, Scene, SkyModel};
use egui::{Slider, Ui};

use super::ViewSettings;

/// The tooltip of a key: its documentation, name and allowed values.
fn tooltip(spec: &params::ParamSpec) -> String {
    format!("{}\n`{}`: {}", spec.doc, spec.key, spec.kind.allowed())
}

fn unit_suffix(spec: &params::ParamSpec) -> String {
    if spec.unit.is_empty() {
        String::new()
    } else {
        format!(" {}", spec.unit)
    }
}

/// A slider for a float key: label, unit suffix, a practical UI range (values outside it that
/// came from a file are kept), the key's documentation as a tooltip; `log` for a logarithmic
/// scale.
fn number_slider(
    ui: &mut Ui,
    scene: &Scene,
    (key, label): (&str, &str),
    range: RangeInclusive<f64>,
    log: bool,
    out: &mut Vec<Command>,
) {
    let Some(spec) = params::find(key) else {
        return;
    };
    let ParamValue::Float(mut v) = (spec.get)(scene) else {
        return;
    };
    let slider = Slider::new(&mut v, range)
        .text(label)
        .logarithmic(log)
        .clamping(egui::SliderClamping::Never)
        .suffix(unit_suffix(spec));
    if ui.add(slider).on_hover_text(tooltip(spec)).changed() {
        out.push(Command::SetParam {
            key: key.to_string(),
            value: ParamValue::Float(v),
        });
    }
}

pub fn float_slider(
    ui: &mut Ui,
    scene: &Scene,
    key: &str,
    label: &str,
    range: RangeInclusive<f64>,
    out: &mut Vec<Command>,
) {
    number_slider(ui, scene, (key, label), range, false, out);
}

fn log_slider(
    ui: &mut Ui,
    scene: &Scene,
    key: &str,
    label: &str,
    range: RangeInclusive<f64>,
    out: &mut Vec<Command>,
) {
    number_slider(ui, scene, (key, label), range, true, out);
}

fn int_slider(
    ui: &mut Ui,
    scene: &Scene,
    key: &str,
    label: &str,
    range: RangeInclusive<u64>,
    out: &mut Vec<Command>,
) {
    int_slider_scaled(ui, scene, (key, label), range, false, out);
}

/// [`int_slider`] on a logarithmic scale when `log`.
fn int_slider_scaled(
    ui: &mut Ui,
    scene: &Scene,
    (key, label): (&str, &str),
    range: RangeInclusive<u64>,
    log: bool,
    out: &mut Vec<Command>,
) {
    let Some(spec) = params::find(key) else {
        return;
    };
    let ParamValue::Int(mut v) = (spec.get)(scene) else {
        return;
    };
    let r = ui
        .add(
            Slider::new(&mut v, range)
                .text(label)
                .logarithmic(log)
                .suffix(unit_suffix(spec)),
        )
        .on_hover_text(tooltip(spec));
    if r.changed() {
        out.push(Command::SetParam {
            key: key.to_string(),
            value: ParamValue::Int(v),
        });
    }
}

fn seed_field(ui: &mut Ui, scene: &Scene, key: &str, out: &mut Vec<Command>) {
    let Some(spec) = params::find(key) else {
        return;
    };
    let ParamValue::Int(mut v) = (spec.get)(scene) else {
        return;
    };
    ui.horizontal(|ui| {
        let label = ui.label("Seed");
        let r = ui
            .add(egui::DragValue::new(&mut v).range(0..=u32::MAX as u64))
            .labelled_by(label.id)
            .on_hover_text(spec.doc);
        if ui
            .button("Random")
            .on_hover_text("New random seed")
            .clicked()
        {
            v = cloudscape::math::hash_u32(v as u32 ^ 0x5eed) as u64;
            out.push(Command::SetParam {
                key: key.into(),
                value: ParamValue::Int(v),
            });
        } else if r.changed() {
            out.push(Command::SetParam {
                key: key.into(),
                value: ParamValue::Int(v),
            });
        }
    });
}

fn checkbox(ui: &mut Ui, scene: &Scene, key: &str, label: &str, out: &mut Vec<Command>) {
    let Some(spec) = params::find(key) else {
        return;
    };
    let ParamValue::Bool(mut v) = (spec.get)(scene) else {
        return;
    };
    if ui.checkbox(&mut v, label).on_hover_text(spec.doc).changed() {
        out.push(Command::SetParam {
            key: key.into(),
            value: ParamValue::Bool(v),
        });
    }
}

fn color(ui: &mut Ui, scene: &Scene, key: &str, label: &str, out: &mut Vec<Command>) {
    let Some(spec) = params::find(key) else {
        return;
    };
    let ParamValue::Vec3(v) = (spec.get)(scene) else {
        return;
    };
    let mut rgb = v.map(|c| c.clamp(0.0, 1.0) as f32);
    ui.horizontal(|ui| {
        if ui.color_edit_button_rgb(&mut rgb).changed() {
            out.push(Command::SetParam {
                key: key.into(),
                value: ParamValue::Vec3(rgb.map(|c| c as f64)),
            });
        }
        ui.label(label);
    });
}

fn choice(ui: &mut Ui, scene: &Scene, key: &str, label: &str, out: &mut Vec<Command>) {
    let Some(spec) = params::find(key) else {
        return;
    };
    let ParamValue::Choice(current) = (spec.get)(scene) else {
        return;
    };
    let params::Kind::Choice(options) = spec.kind else {
        return;
    };
    egui::ComboBox::from_label(label)
        .selected_text(current)
        .show_ui(ui, |ui| {
            for o in options {
                if ui.selectable_label(*o == current, *o).clicked() && *o != current {
                    out.push(Command::SetParam {
                        key: key.into(),
                        value: ParamValue::Choice(o),
                    });
                }
            }
        });
}

/// Sun: azimuth, zenith, intensity, colour.
#[derive(Default)]
pub struct SunPanel;

impl SunPanel {
    pub fn ui(&mut self, ui: &mut Ui, scene: &Scene, out: &mut Vec<Command>) {
        float_slider(ui, scene, "sun.azimuth_deg", "Azimuth", 0.0..=360.0, out);
        float_slider(ui, scene, "sun.zenith_deg", "Zenith", 0.0..=180.0, out);
        float_slider(ui, scene, "sun.intensity", "Intensity", 0.0..=20.0, out);
        color(ui, scene, "sun.color", "Colour", out);
    }
}

/// Clouds: layer geometry, coverage, density, wind, phase, art terms, seed.
#[derive(Default)]
pub struct CloudPanel;

impl CloudPanel {
    pub fn ui(&mut self, ui: &mut Ui, scene: &Scene, out: &mut Vec<Command>) {
        checkbox(ui, scene, "clouds.enabled", "Clouds", out);
        choice(ui, scene, "clouds.shape", "Shape", out);
        let shape = scene.clouds.shape;
        if shape == CloudShape::Grid {
            // A grid is its own box and density; only a `.vdb` is seated on the altitude.
            grid_controls(ui, scene, out);
        } else {
            float_slider(ui, scene, "clouds.altitude", "Altitude", 0.0..=8000.0, out);
            float_slider(
                ui,
                scene,
                "clouds.thickness",
                "Thickness",
                50.0..=5000.0,
                out,
            );
            float_slider(
                ui,
                scene,
                "clouds.extent",
                "Extent (width)",
                1000.0..=50000.0,
                out,
            );
            log_slider(ui, scene, "clouds.density", "Density σt", 0.0001..=1.0, out);
        }
        if shape == CloudShape::Worley {
            float_slider(ui, scene, "clouds.coverage", "Coverage", 0.0..=1.0, out);
            float_slider(
                ui,
                scene,
                "clouds.wind_speed",
                "Wind speed",
                0.0..=200.0,
                out,
            );
            float_slider(
                ui,
                scene,
                "clouds.wind_dir_deg",
                "Wind direction",
                0.0..=360.0,
                out,
            );
        }
        float_slider(ui, scene, "clouds.phase_g", "Phase g", -0.95..=0.95, out);
        float_slider(ui, scene, "clouds.albedo", "Albedo", 0.0..=1.0, out);
        float_slider(ui, scene, "clouds.ambient", "Ambient", 0.0..=4.0, out);
        if shape == CloudShape::Worley {
            float_slider(ui, scene, "clouds.detail", "Edge detail", 0.0..=1.0, out);
            float_slider(
                ui,
                scene,
                "clouds.noise_scale",
                "Noise scale",
                1000.0..=40000.0,
                out,
            );
            checkbox(ui, scene, "clouds.horizon", "To the horizon", out);
            if scene.clouds.horizon {
                float_slider(ui, scene, "clouds.weather", "Weather", 0.0..=1.0, out);
            }
        }
        checkbox(ui, scene, "clouds.multiscatter", "Multiple scattering", out);
        if scene.clouds.multiscatter {
            int_slider_scaled(
                ui,
                scene,
                ("clouds.multiscatter_photons", "Photons"),
                10_000..=4_000_000,
                true,
                out,
            );
        }
        checkbox(ui, scene, "clouds.powder", "Powder (dark edges)", out);
        if shape == CloudShape::Worley {
            seed_field(ui, scene, "clouds.seed", out);
        }
    }
}

/// The grid file of `shape = grid` and how it is scaled; a `.vdb` also gets its size and up
/// axis.
fn grid_controls(ui: &mut Ui, scene: &Scene, out: &mut Vec<Command>) {
    let grid = &scene.clouds.grid;
    let name = std::path::Path::new(grid).file_name().map_or_else(
        || "none (File → Open density grid)".into(),
        |n| n.to_string_lossy(),
    );
    ui.label(format!("Grid: {name}"))
        .on_hover_text(grid.as_str());
    log_slider(
        ui,
        scene,
        "clouds.grid_density_scale",
        "Grid σt scale",
        0.001..=10.0,
        out,
    );
    if std::path::Path::new(grid)
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("vdb"))
    {
        log_slider(
            ui,
            scene,
            "clouds.grid_scale_m",
            "Grid metres per unit",
            0.01..=10000.0,
            out,
        );
        choice(ui, scene, "clouds.grid_up", "Grid up axis", out);
        float_slider(
            ui,
            scene,
            "clouds.altitude",
            "Grid bottom",
            0.0..=8000.0,
            out,
        );
    }
}

/// Camera: the orbit's pivot, distance, yaw, pitch and field of view, as numbers.
#[derive(Default)]
pub struct CameraPanel;

impl CameraPanel {
    pub fn ui(&mut self, ui: &mut Ui, scene: &Scene, out: &mut Vec<Command>) {
        let c = &scene.camera;
        ui.horizontal(|ui| {
            ui.label("Pivot");
            let mut p = c.pivot;
            let mut changed = false;
            for (v, axis) in p.iter_mut().zip(["x ", "y ", "z "]) {
                changed |= ui
                    .add(
                        egui::DragValue::new(v)
                            .speed(10.0)
                            .prefix(axis)
                            .suffix(" m"),
                    )
                    .changed();
            }
            if changed && p != c.pivot {
                out.push(Command::SetParam {
                    key: "camera.pivot".into(),
                    value: ParamValue::Vec3(p),
                });
            }
        });
        for (key, label, value, speed, unit) in [
            ("camera.distance", "Distance", c.distance, 10.0, " m"),
            ("camera.yaw_deg", "Yaw", c.yaw_deg, 0.5, "°"),
            ("camera.pitch_deg", "Pitch", c.pitch_deg, 0.5, "°"),
            ("camera.fov_y_deg", "Field of view", c.fov_y_deg, 0.2, "°"),
        ] {
            let mut v = value;
            let range = params::find(key).map_or(f64::MIN..=f64::MAX, |s| match s.kind {
                params::Kind::Float(r) => r.min..=r.max,
                _ => f64::MIN..=f64::MAX,
            });
            ui.horizontal(|ui| {
                ui.label(label);
                if ui
                    .add(
                        egui::DragValue::new(&mut v)
                            .speed(speed)
                            .range(range)
                            .suffix(unit),
                    )
                    .on_hover_text(key)
                    .changed()
                    && v != value
                {
                    out.push(Command::SetParam {
                        key: key.into(),
                        value: ParamValue::Float(v),
                    });
                }
            });
        }
    }
}

/// Terrain: relief, extent, grid, noise, material, seed.
#[derive(Default)]
pub struct TerrainPanel;

impl TerrainPanel {
    pub fn ui(&mut self, ui: &mut Ui, scene: &Scene, out: &mut Vec<Command>) {
        checkbox(ui, scene, "terrain.enabled", "Terrain", out);
        if scene.terrain.heightmap.is_empty() {
            float_slider(ui, scene, "terrain.relief", "Relief", 0.0..=2000.0, out);
        } else {
            let name = std::path::Path::new(&scene.terrain.heightmap)
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            ui.horizontal(|ui| {
                ui.label(format!("Heightmap: {name}"))
                    .on_hover_text(&scene.terrain.heightmap);
                if ui
                    .button("Noise")
                    .on_hover_text("Back to the Perlin terrain")
                    .clicked()
                {
                    out.push(Command::SetParam {
                        key: "terrain.heightmap".into(),
                        value: ParamValue::Text(String::new()),
                    });
                }
            });
            float_slider(
                ui,
                scene,
                "terrain.heightmap_extent_m",
                "Map extent (0 = extent)",
                0.0..=200000.0,
                out,
            );
            float_slider(
                ui,
                scene,
                "terrain.height_scale_m",
                "Height scale (0 = auto)",
                0.0..=5000.0,
                out,
            );
        }
        checkbox(
            ui,
            scene,
            "terrain.lod",
            "To the horizon (levels of detail)",
            out,
        );
        if scene.terrain.lod {
            float_slider(
                ui,
                scene,
                "terrain.planet_radius_m",
                "Planet radius",
                0.0..=20_000_000.0,
                out,
            );
        } else {
            float_slider(ui, scene, "terrain.extent", "Extent", 1000.0..=50000.0, out);
            int_slider(
                ui,
                scene,
                "terrain.resolution",
                "Grid resolution",
                8..=1024,
                out,
            );
        }
        log_slider(
            ui,
            scene,
            "terrain.frequency",
            "Noise frequency",
            0.00002..=0.005,
            out,
        );
        int_slider(ui, scene, "terrain.octaves", "Noise octaves", 1..=12, out);
        color(ui, scene, "terrain.color", "Grass colour", out);
        color(ui, scene, "terrain.rock_color", "Rock colour", out);
        float_slider(
            ui,
            scene,
            "terrain.rock_slope_deg",
            "Rock above slope °",
            0.0..=90.0,
            out,
        );
        color(ui, scene, "terrain.snow_color", "Snow colour", out);
        float_slider(
            ui,
            scene,
            "terrain.snow_line_m",
            "Snow line",
            -500.0..=5000.0,
            out,
        );
        checkbox(ui, scene, "terrain.water", "Water below the sea level", out);
        if scene.terrain.water {
            float_slider(
                ui,
                scene,
                "terrain.sea_level_m",
                "Sea level",
                -500.0..=5000.0,
                out,
            );
            color(ui, scene, "terrain.water_color", "Water colour", out);
        }
        float_slider(ui, scene, "terrain.diffuse", "Diffuse k_d", 0.0..=1.0, out);
        seed_field(ui, scene, "terrain.seed", out);
        ui.separator();
        choice(ui, scene, "sky.model", "Sky", out);
        if scene.sky.model == SkyModel::Atmosphere {
            float_slider(ui, scene, "sky.haze", "Haze", 0.0..=5.0, out);
            checkbox(
                ui,
                scene,
                "sky.aerial_perspective",
                "Aerial perspective",
                out,
            );
        }
    }
}

pub use cloudscape::scene::QUALITY_PRESETS;

/// Render: integrator, quality, resolution scale, animation.
#[derive(Default)]
pub struct RenderPanel;

impl RenderPanel {
    pub fn ui(
        &mut self,
        ui: &mut Ui,
        scene: &Scene,
        view: &mut ViewSettings,
        canvas_px: Option<(u32, u32)>,
        out: &mut Vec<Command>,
    ) {
        choice(ui, scene, "render.integrator", "Integrator", out);
        if scene.render.integrator == Integrator::Reference {
            ui.small("reference: converged single scattering, slow (seconds to minutes)");
        }
        if scene.render.integrator == Integrator::Path {
            ui.small(
                "path: every scattering order, the sky and the ground as lights; samples \
                 accumulate while the camera and the clouds are still (Space pauses the wind)",
            );
            int_slider(ui, scene, "render.spp", "Samples per pixel", 1..=4096, out);
            int_slider(
                ui,
                scene,
                "render.max_bounces",
                "Max bounces",
                1..=100_000,
                out,
            );
        }
        let current = QUALITY_PRESETS
            .iter()
            .find(|(_, v, l)| *v == scene.render.view_steps && *l == scene.render.light_steps)
            .map_or("Custom", |p| p.0);
        egui::ComboBox::from_label("Quality")
            .selected_text(current)
            .show_ui(ui, |ui| {
                for (name, v, l) in QUALITY_PRESETS {
                    if ui.selectable_label(*name == current, *name).clicked() {
                        out.push(Command::SetParam {
                            key: "render.view_steps".into(),
                            value: ParamValue::Int(*v as u64),
                        });
                        out.push(Command::SetParam {
                            key: "render.light_steps".into(),
                            value: ParamValue::Int(*l as u64),
                        });
                    }
                }
            });
        int_slider(ui, scene, "render.view_steps", "View steps", 1..=512, out);
        int_slider(ui, scene, "render.light_steps", "Light steps", 1..=64, out);
        log_slider(ui, scene, "render.exposure", "Exposure", 0.05..=20.0, out);
        checkbox(
            ui,
            scene,
            "render.temporal_reuse",
            "Temporal reuse while moving",
            out,
        );
        checkbox(ui, scene, "render.antialias", "Anti-aliased edges", out);
        float_slider(
            ui,
            scene,
            "render.adaptive_tolerance",
            "Adaptive tolerance",
            0.0..=0.5,
            out,
        );
        ui.horizontal(|ui| {
            let (mut w, mut h) = (scene.render.width, scene.render.height);
            ui.label("Resolution");
            let dw = ui.add(egui::DragValue::new(&mut w).range(1..=16384).suffix(" px"));
            ui.label("×");
            let dh = ui.add(egui::DragValue::new(&mut h).range(1..=16384).suffix(" px"));
            if (dw.changed() || dh.changed()) && (w, h) != (scene.render.width, scene.render.height)
            {
                out.push(Command::Resize {
                    width: w,
                    height: h,
                });
            }
            if let Some((cw, ch)) = canvas_px
                && ui
                    .button("Fit canvas")
                    .on_hover_text("The canvas's size in pixels")
                    .clicked()
            {
                out.push(Command::Resize {
                    width: cw,
                    height: ch,
                });
            }
        })
        .response
        .on_hover_text(
            "render.width × render.height: the size of renders, screenshots and exports; the \
             canvas shows it fitted with its aspect ratio",
        );
        ui.add(
            Slider::new(&mut view.resolution_scale, 0.2..=1.0)
                .text("Render scale")
                .suffix(" ×"),
        )
        .on_hover_text(
            "The viewer renders the resolution × this (faster on slow machines); screenshots \
             and exports use the full resolution",
        );
        ui.horizontal(|ui| {
            let label = if view.paused { "Play" } else { "Pause" };
            if ui.button(label).on_hover_text("Space").clicked() {
                view.paused = !view.paused;
            }
            ui.add(
                Slider::new(&mut view.animation_speed, 0.0..=50.0)
                    .text("Speed")
                    .suffix(" ×"),
            );
        });
        float_slider(ui, scene, "render.time", "Time", 0.0..=3600.0, out);
    }
}

/// The Stats panel's line for a frame's error estimate: percent, or a plain number below
/// 0.01 % (a frame with the sun disk in view has nearly all its energy there).
pub fn estimate_text(frame: f64, clouds: Option<f64>) -> String {
    let pct = |x: f64| {
        if x >= 1e-4 {
            format!("{:.2} %", 100.0 * x)
        } else {
            format!("{x:.1e}")
        }
    };
    match clouds {
        Some(c) => format!("{}, clouds {}", pct(frame), pct(c)),
        None => pct(frame),
    }
}

/// Stats of the newest frame.
#[derive(Default)]
pub struct StatsPanel;

impl StatsPanel {
    pub fn ui(
        &mut self,
        ui: &mut Ui,
        stats: Option<&cloudscape::FrameStats>,
        target_spp: u32,
        preview: bool,
        ui_fps: f32,
        render_fps: f32,
    ) {
        let Some(s) = stats else {
            ui.label("rendering the first frame…");
            return;
        };
        egui::Grid::new("stats")
            .num_columns(2)
            .striped(true)
            .show(ui, |ui| {
                let mut row = |k: &str, v: String| {
                    ui.label(k);
                    ui.add(egui::Label::new(egui::RichText::new(v).monospace()).wrap());
                    ui.end_row();
                };
                row(
                    "frame",
                    format!(
                        "{}×{} {}{}",
                        s.width,
                        s.height,
                        s.integrator,
                        if preview { " (preview)" } else { "" }
                    ),
                );
                if s.integrator == Integrator::Path.as_str() {
                    row(
                        "samples",
                        format!(
                            "{} / {} spp{}",
                            s.spp,
                            target_spp,
                            if s.spp >= target_spp { " (done)" } else { "" }
                        ),
                    );
                    row(
                        "noise",
                        s.noise_rel
                            .map_or("—".into(), |n| format!("±{n:.2e} of the mean")),
                    );
                    row("vertices/path", format!("{:.2}", s.mean_path_vertices));
                }
                if let Some(e) = s.error_estimate {
                    row("error (est.)", estimate_text(e, s.cloud_error_estimate));
                }
                row("total", format!("{:.1} ms", s.total_ms));
                row("  sun grid", format!("{:.1} ms", s.light_ms));
                if s.caches
                    .iter()
                    .any(|(c, _)| *c == cloudscape::render::Cache::AerialPerspective)
                {
                    row("  air", format!("{:.1} ms", s.aerial_ms));
                }
                row("  terrain", format!("{:.1} ms", s.terrain_ms));
                row("  sky", format!("{:.1} ms", s.sky_ms));
                row("  clouds", format!("{:.1} ms", s.clouds_ms));
                if s.horizon_ms > 0.0 {
                    row("  far clouds", format!("{:.1} ms", s.horizon_ms));
                }
                if s.edge_pixels > 0 {
                    row("  antialias", format!("{:.1} ms", s.antialias_ms));
                }
                if s.error_probes > 0 {
                    row("  error probes", format!("{:.1} ms", s.estimate_ms));
                }
                row("setup", format!("{:.1} ms", s.setup_ms));
                row("view rays", format!("{}", s.view_rays));
                if s.pixels_reprojected > 0 {
                    row("reprojected px", format!("{}", s.pixels_reprojected));
                }
                if s.pixels_interpolated > 0 {
                    row("interpolated px", format!("{}", s.pixels_interpolated));
                }
                row("density samples", format!("{}", s.density_samples));
                row("light samples", format!("{}", s.light_samples));
                row("triangles", format!("{}", s.triangles_drawn));
                if let (Some(px), Some([fine, coarse])) = (s.terrain_error_px, s.terrain_levels) {
                    row("terrain levels", format!("{fine}–{coarse}, ≤ {px:.2} px"));
                }
                row("threads", format!("{}", s.threads));
                row("render fps", format!("{render_fps:.1}"));
                row("UI fps", format!("{ui_fps:.0}"));
                if !s.passes_skipped.is_empty() {
                    let skipped: Vec<String> =
                        s.passes_skipped.iter().map(ToString::to_string).collect();
                    row("skipped", skipped.join(", "));
                }
                let caches: Vec<String> =
                    s.caches.iter().map(|(k, v)| format!("{k}: {v}")).collect();
                row("caches", caches.join(", "));
            });
    }
}
