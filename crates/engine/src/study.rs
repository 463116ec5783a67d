//! `cloudscape study`: error against run time for every integrator and quality setting.
//!
//! The reference frame is rendered once (with a measure of its own convergence: its change when
//! its step resolution doubles); every setting is timed (median of `repeats` frames after a
//! warm-up, each recomputing what a new moment needs) and compared with it: relative RMSE of
//! linear radiance over the frame and over cloud pixels only, the largest error, PSNR and SSIM
//! of the tone-mapped images. The outputs — `study.csv`, `study.md`, `error_vs_time.png` and a
//! few frames as PNG — are written only at the end, each to a temporary file renamed into
//! place, so an interrupted study leaves no half-written file.

use glam::Vec3;
use serde::Serialize;

use crate::bench::{Stat, reference_frame, still_frames};
use crate::output::{cloud_mask, compare, masked_rel_rmse, tonemap};
use crate::scene::{Integrator, Scene};
use crate::{Frame, RenderManager};

/// One measured setting.
#[derive(Clone, Debug, Serialize)]
pub struct StudyRow {
    /// The integrator's scene-file name.
    pub integrator: String,
    /// `render.view_steps`.
    pub view_steps: u32,
    /// `render.light_steps`.
    pub light_steps: u32,
    /// Median frame time (`total_ms`) and its spread.
    pub ms: f64,
    /// Fastest frame (ms).
    pub ms_min: f64,
    /// Slowest frame (ms).
    pub ms_max: f64,
    /// Relative RMSE of linear radiance against the reference, over the frame.
    pub rel_rmse: f64,
    /// Relative RMSE over the pixels the clouds change.
    pub cloud_rel_rmse: f64,
    /// Largest absolute difference of linear radiance.
    pub max_abs: f64,
    /// PSNR of the tone-mapped image (dB).
    pub psnr: f64,
    /// Mean SSIM (8 × 8 windows) of the tone-mapped images, from the `image-compare` crate.
    pub ssim: f64,
    /// Density samples per pixel.
    pub density_samples_per_pixel: f64,
}

/// Fitted behaviour of one integrator.
#[derive(Clone, Debug, Serialize)]
pub struct Convergence {
    /// The integrator's scene-file name.
    pub integrator: String,
    /// What was swept.
    pub knob: String,
    /// −slope of log(error) against log(steps), least squares over the sweep.
    pub order: f64,
    /// Time (ms, log–log interpolated along the sweep) to reach the error of `seed` at
    /// 240/8; `None` if the sweep never reaches it.
    pub ms_to_seed240_error: Option<f64>,
}

/// The whole study.
#[derive(Clone, Debug, Serialize)]
pub struct StudyReport {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Worker threads.
    pub threads: usize,
    /// Frames timed per setting.
    pub repeats: u32,
    /// Time of the reference frame (ms).
    pub reference_ms: f64,
    /// The reference against itself with steps twice as long (rel. RMSE): the change when its
    /// resolution doubles.
    pub reference_self_change: f64,
    /// The error of `seed` at 240/8, the original design's setting.
    pub seed240_error: f64,
    /// One row per setting.
    pub rows: Vec<StudyRow>,
    /// Per integrator and sweep, the observed order of convergence.
    pub convergence: Vec<Convergence>,
    /// The multiple-scattering view (`cloudscape study --path-spp`), when asked for.
    pub multiple_scattering: Option<MultipleScatteringStudy>,
    /// Per scene of `cloudscape study --scenes`: the default integrator's single scattering
    /// against `reference`.
    pub scenes: Vec<SceneRow>,
    /// The sky against its brute-force reference (`cloudscape study --sky-paths`), when
    /// asked for.
    pub sky: Option<crate::sky::validation::SkyValidation>,
}

/// A setting to measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Setting {
    /// The integrator.
    pub integrator: Integrator,
    /// `render.view_steps`.
    pub view_steps: u32,
    /// `render.light_steps`.
    pub light_steps: u32,
}

impl Setting {
    fn new(integrator: Integrator, view_steps: u32, light_steps: u32) -> Setting {
        Setting {
            integrator,
            view_steps,
            light_steps,
        }
    }
}

/// The default sweeps: `seed` view steps 20…300 at 8 light steps (the sweep the original
/// course design timed and scored for realism) and light steps 2…32 at 240 view steps;
/// `fast` view steps 8…256.
pub fn default_settings() -> Vec<Setting> {
    let mut s: Vec<Setting> = (1..=15)
        .map(|k| Setting::new(Integrator::EqualSteps, 20 * k, 8))
        .collect();
    s.extend([2, 4, 16, 32].map(|l| Setting::new(Integrator::EqualSteps, 240, l)));
    s.extend([8, 16, 32, 48, 64, 128, 256].map(|v| Setting::new(Integrator::Fast, v, 8)));
    s
}

fn with_setting(scene: &Scene, setting: Setting) -> Scene {
    let mut s = scene.clone();
    s.render.integrator = setting.integrator;
    s.render.view_steps = setting.view_steps;
    s.render.light_steps = setting.light_steps;
    s
}

fn ssim(w: u32, h: u32, a: &[Vec3], b: &[Vec3], exposure: f32) -> f64 {
    let (ta, tb) = (tonemap(w, h, a, exposure), tonemap(w, h, b, exposure));
    image_compare::rgb_similarity_structure(&image_compare::Algorithm::MSSIMSimple, &ta.0, &tb.0)
        .map_or(f64::NAN, |s| s.score)
}

/// Progress: (steps done, steps in all, what is running).
pub type Progress<'a> = &'a mut dyn FnMut(u64, u64, &str);

/// Runs the study on `scene` (at its size).
pub fn run(
    scene: &Scene,
    settings: &[Setting],
    repeats: u32,
    progress: Progress<'_>,
) -> (StudyReport, Vec<(String, Frame)>) {
    let total = settings.len() as u64 + 3;
    progress(0, total, "reference");
    let t = std::time::Instant::now();
    let mut r = RenderManager::new();
    let reference = reference_frame(&mut r, scene, 1.0);
    let reference_ms = t.elapsed().as_secs_f64() * 1e3;
    progress(
        1,
        total,
        "reference at half resolution (its own convergence)",
    );
    let coarse = reference_frame(&mut r, scene, 0.5);
    let reference_self_change = compare(&coarse.radiance, &reference.radiance, 1.0).rel_rmse;
    progress(2, total, "cloud mask");
    let mut no_clouds = scene.clone();
    no_clouds.clouds.enabled = false;
    let background = r.render(&no_clouds);
    let mask = cloud_mask(&reference.radiance, Some(&background.radiance));
    let exposure = scene.render.exposure as f32;
    let (w, h) = (scene.render.width, scene.render.height);
    let pixels = scene.pixel_count().max(1) as f64;
    let keep = [
        Setting::new(Integrator::EqualSteps, 240, 8),
        Setting::new(Integrator::EqualSteps, 40, 8),
        Setting::new(Integrator::Fast, 64, 8),
        Setting::new(Integrator::Fast, 8, 8),
    ];
    let mut frames = vec![("reference".to_string(), reference.clone())];
    let mut rows = Vec::new();
    for (k, setting) in settings.iter().enumerate() {
        let label = format!(
            "{} {}/{}",
            setting.integrator.as_str(),
            setting.view_steps,
            setting.light_steps
        );
        progress(3 + k as u64, total, &label);
        let s = with_setting(scene, *setting);
        let (runs, _) = still_frames(&mut r, &s, repeats);
        let times: Vec<f64> = runs.iter().map(|f| f.stats.total_ms).collect();
        let stat = Stat::of(&times);
        let Some(last) = runs.into_iter().last() else {
            continue;
        };
        let e = compare(&last.radiance, &reference.radiance, exposure);
        rows.push(StudyRow {
            integrator: setting.integrator.as_str().into(),
            view_steps: setting.view_steps,
            light_steps: setting.light_steps,
            ms: stat.median,
            ms_min: stat.min,
            ms_max: stat.max,
            rel_rmse: e.rel_rmse,
            cloud_rel_rmse: masked_rel_rmse(&last.radiance, &reference.radiance, &mask),
            max_abs: e.max_abs,
            psnr: e.psnr_db,
            ssim: ssim(w, h, &last.radiance, &reference.radiance, exposure),
            density_samples_per_pixel: last.stats.density_samples as f64 / pixels,
        });
        if keep.contains(setting) {
            frames.push((label.replace([' ', '/'], "_"), last));
        }
    }
    progress(total, total, "done");
    let seed240_error = rows
        .iter()
        .find(|r| r.integrator == "seed" && r.view_steps == 240 && r.light_steps == 8)
        .map_or(f64::NAN, |r| r.rel_rmse);
    let convergence = ["seed", "fast"]
        .iter()
        .filter_map(|name| {
            let sweep: Vec<&StudyRow> = rows
                .iter()
                .filter(|r| r.integrator == *name && r.light_steps == 8)
                .collect();
            (sweep.len() >= 2).then(|| Convergence {
                integrator: name.to_string(),
                knob: "view_steps (light_steps = 8)".into(),
                order: -slope(
                    &sweep
                        .iter()
                        .map(|r| ((r.view_steps as f64).ln(), r.rel_rmse.max(1e-12).ln()))
                        .collect::<Vec<_>>(),
                ),
                ms_to_seed240_error: time_to_reach(&sweep, seed240_error),
            })
        })
        .collect();
    (
        StudyReport {
            width: w,
            height: h,
            threads: rayon::current_num_threads(),
            repeats,
            reference_ms,
            reference_self_change,
            seed240_error,
            rows,
            convergence,
            multiple_scattering: None,
            scenes: Vec::new(),
            sky: None,
        },
        frames,
    )
}

/// Least-squares slope of y against x.
fn slope(xy: &[(f64, f64)]) -> f64 {
    let n = xy.len() as f64;
    let (mx, my) = (
        xy.iter().map(|p| p.0).sum::<f64>() / n,
        xy.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx > 0.0 { sxy / sxx } else { 0.0 }
}

/// The time at which the sweep (ordered by cost) first reaches `target` error, interpolated
/// log–log between the settings around the crossing; the cheapest setting's time if that one
/// already does.
fn time_to_reach(sweep: &[&StudyRow], target: f64) -> Option<f64> {
    if !target.is_finite() {
        return None;
    }
    let mut pts: Vec<(f64, f64)> = sweep.iter().map(|r| (r.ms, r.rel_rmse)).collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    if pts.first()?.1 <= target {
        return Some(pts[0].0);
    }
    pts.windows(2).find_map(|w| {
        let ((t0, e0), (t1, e1)) = (w[0], w[1]);
        (e0 > target && e1 <= target).then(|| {
            let f = (target.ln() - e0.ln()) / (e1.ln() - e0.ln());
            (t0.ln() + f * (t1.ln() - t0.ln())).exp()
        })
    })
}

/// Settings on the Pareto front: no other setting is both faster and more accurate.
pub fn pareto_front(rows: &[StudyRow]) -> Vec<usize> {
    (0..rows.len())
        .filter(|&i| {
            !rows.iter().enumerate().any(|(j, o)| {
                j != i
                    && o.ms <= rows[i].ms
                    && o.rel_rmse <= rows[i].rel_rmse
                    && (o.ms < rows[i].ms || o.rel_rmse < rows[i].rel_rmse)
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(integrator: &str, steps: u32, ms: f64, err: f64) -> StudyRow {
        StudyRow {
            integrator: integrator.into(),
            view_steps: steps,
            light_steps: 8,
            ms,
            ms_min: ms,
            ms_max: ms,
            rel_rmse: err,
            cloud_rel_rmse: err,
            max_abs: 0.0,
            psnr: 40.0,
            ssim: 0.99,
            density_samples_per_pixel: 1.0,
        }
    }

    #[test]
    fn slope_time_to_reach_and_pareto_front() {
        // err = steps^-2 exactly: order 2.
        let pts: Vec<(f64, f64)> = [8.0f64, 16.0, 32.0]
            .iter()
            .map(|s| (s.ln(), (s.powi(-2)).ln()))
            .collect();
        assert!((slope(&pts) + 2.0).abs() < 1e-12);
        let rows = [
            row("fast", 8, 100.0, 0.04),
            row("fast", 16, 200.0, 0.01),
            row("seed", 20, 150.0, 0.05),
        ];
        let sweep: Vec<&StudyRow> = rows[..2].iter().collect();
        // 0.02 lies halfway (in log) between 0.04 and 0.01: time √(100·200).
        let t = time_to_reach(&sweep, 0.02).unwrap();
        assert!((t - (100.0f64 * 200.0).sqrt()).abs() < 1e-9);
        assert_eq!(time_to_reach(&sweep, 0.001), None);
        assert_eq!(time_to_reach(&sweep, 0.5), Some(100.0));
        assert_eq!(pareto_front(&rows), vec![0, 1]);
    }
}

/// One `path` setting of the multiple-scattering study.
#[derive(Clone, Debug, Serialize)]
pub struct PathRow {
    /// Samples per pixel.
    pub spp: u32,
    /// Frame time (ms).
    pub ms: f64,
    /// Relative RMSE over cloud pixels against the converged `path` frame.
    pub cloud_rel_rmse: f64,
    /// The frame's own noise estimate (`noise_rel`).
    pub noise_rel: Option<f64>,
}

/// The multiple-scattering view: in the physical mode (black sky, no terrain, no ambient),
/// the path tracer's error against its own converged frame as spp grows, and the default
/// integrator with its multiple-scattering approximation against the same frame.
#[derive(Clone, Debug, Serialize)]
pub struct MultipleScatteringStudy {
    /// Samples per pixel of the converged frame.
    pub reference_spp: u32,
    /// Its time (ms).
    pub reference_ms: f64,
    /// `path` at increasing spp.
    pub path: Vec<PathRow>,
    /// −slope of log(error) against log(spp): ½ for an unbiased Monte Carlo estimator.
    pub path_order: f64,
    /// The default integrator (`fast`, `clouds.multiscatter = true`) against the converged
    /// frame: relative RMSE over cloud pixels.
    pub default_cloud_rel_rmse: f64,
    /// The default integrator's mean radiance over cloud pixels relative to `path`'s.
    pub default_mean_ratio: f64,
    /// Its frame time (ms).
    pub default_ms: f64,
}

/// The scene in the physical mode: the clouds alone on black, lit by the sun only.
pub fn physical_mode(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    s.sky.model = crate::scene::SkyModel::Black;
    s.terrain.enabled = false;
    s.clouds.ambient = 0.0;
    s.clouds.powder = false;
    s
}

/// Runs the multiple-scattering study on `scene` (at its size) in the physical mode:
/// `path` at each of `spp` against `path` at `reference_spp`, and the default integrator.
pub fn run_multiple_scattering(
    scene: &Scene,
    spp: &[u32],
    reference_spp: u32,
    progress: Progress<'_>,
) -> MultipleScatteringStudy {
    let base = physical_mode(scene);
    let total = spp.len() as u64 + 2;
    // The frame's own time (`total_ms`): the setup caches (noise textures, sky) are built
    // once per manager and are not part of a frame.
    let timed = |s: &Scene| {
        let f = RenderManager::new().render(s);
        let ms = f.stats.total_ms;
        (f, ms)
    };
    let path_at = |n: u32, seed: u32| {
        let mut s = base.clone();
        s.render.integrator = Integrator::Path;
        s.render.spp = n;
        s.render.sample_seed = seed;
        s
    };
    progress(0, total, "converged path frame");
    // An independent seed: the converged frame's noise is not correlated with the rows'.
    let (reference, reference_ms) = timed(&path_at(reference_spp, 1));
    let mask = cloud_mask(&reference.radiance, None);
    let mut rows = Vec::new();
    for (k, n) in spp.iter().enumerate() {
        progress(k as u64 + 1, total, &format!("path {n} spp"));
        let (f, ms) = timed(&path_at(*n, 0));
        rows.push(PathRow {
            spp: *n,
            ms,
            cloud_rel_rmse: masked_rel_rmse(&f.radiance, &reference.radiance, &mask),
            noise_rel: f.stats.noise_rel,
        });
    }
    progress(total - 1, total, "the default integrator");
    let mut d = base.clone();
    d.render.integrator = Integrator::Fast;
    d.clouds.multiscatter = true;
    let (default, default_ms) = timed(&d);
    let mean_over = |f: &Frame| {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for (l, m) in f.radiance.iter().zip(&mask) {
            if *m {
                sum += f64::from(l.element_sum());
                n += 1;
            }
        }
        sum / n.max(1) as f64
    };
    progress(total, total, "done");
    MultipleScatteringStudy {
        reference_spp,
        reference_ms,
        path_order: -slope(
            &rows
                .iter()
                .map(|r| (f64::from(r.spp).ln(), r.cloud_rel_rmse.max(1e-12).ln()))
                .collect::<Vec<_>>(),
        ),
        path: rows,
        default_cloud_rel_rmse: masked_rel_rmse(&default.radiance, &reference.radiance, &mask),
        default_mean_ratio: mean_over(&default) / mean_over(&reference).max(1e-300),
        default_ms,
    }
}

#[cfg(test)]
mod multiple_scattering_tests {
    use super::*;

    /// The path tracer's error against its converged frame falls as 1/√spp (order ½ within
    /// 0.15 while the converged frame's own noise is small), and the default integrator's
    /// error is reported with a positive mean ratio.
    #[test]
    fn path_error_falls_as_one_over_root_spp() {
        let mut s = Scene::default();
        s.render.width = 48;
        s.render.height = 36;
        let st = run_multiple_scattering(&s, &[1, 4, 16], 1024, &mut |_, _, _| {});
        assert_eq!(st.path.len(), 3);
        assert!(
            (st.path_order - 0.5).abs() < 0.15,
            "order {} from {:?}",
            st.path_order,
            st.path
        );
        assert!(
            st.path
                .windows(2)
                .all(|w| w[1].cloud_rel_rmse < w[0].cloud_rel_rmse)
        );
        assert!(st.default_cloud_rel_rmse > 0.0 && st.default_mean_ratio > 0.0);
    }
}

/// One scene of `cloudscape study --scenes`: the default integrator's single scattering
/// against `reference` in the physical mode.
#[derive(Clone, Debug, Serialize)]
pub struct SceneRow {
    /// The scene's name (preset name or file).
    pub scene: String,
    /// Relative RMSE over the frame.
    pub rel_rmse: f64,
    /// Relative RMSE over cloud pixels.
    pub cloud_rel_rmse: f64,
    /// Cloud pixels of the reference.
    pub cloud_pixels: usize,
    /// The default integrator's frame time (ms).
    pub default_ms: f64,
    /// The reference's frame time (ms).
    pub reference_ms: f64,
}

/// The physical mode of single scattering: [`physical_mode`] without the multiple-scattering
/// approximation, so `reference` is the exact single-scattered sunlight.
pub fn single_scattering_mode(scene: &Scene) -> Scene {
    let mut s = physical_mode(scene);
    s.clouds.multiscatter = false;
    s
}

/// For each named scene, the default integrator against `reference` in the single-scattering
/// physical mode, at `width × height`.
pub fn run_scenes(
    scenes: &[(String, Scene)],
    width: u32,
    height: u32,
    progress: Progress<'_>,
) -> Vec<SceneRow> {
    let total = scenes.len() as u64;
    scenes
        .iter()
        .enumerate()
        .map(|(k, (name, scene))| {
            progress(k as u64, total, &format!("scene {name}"));
            let mut s = single_scattering_mode(scene);
            s.render.width = width;
            s.render.height = height;
            s.render.integrator = Integrator::Fast;
            let mut r = RenderManager::new();
            let reference = reference_frame(&mut r, &s, 1.0);
            let default = r.render(&s);
            let c = crate::output::compare_clouds(&default.radiance, &reference.radiance, None);
            SceneRow {
                scene: name.clone(),
                rel_rmse: compare(&default.radiance, &reference.radiance, 1.0).rel_rmse,
                cloud_rel_rmse: c.cloud_rel_rmse,
                cloud_pixels: c.cloud_pixels,
                default_ms: default.stats.total_ms,
                reference_ms: reference.stats.total_ms,
            }
        })
        .collect()
}
