//! `cloudscape bench`: what a frame costs and what its picture is worth, measured in one run.
//!
//! 1. **Still frame** per integrator (`seed` at 240 view / 8 light steps, the scene's own
//!    integrator at its quality): per-pass times over `runs` frames after a warm-up (each frame
//!    recomputes everything a new moment needs: medium, sun-depth grid, terrain shading, cloud
//!    layer; only the setup caches are kept), samples per pixel, and the error against the
//!    `reference` integrator of the same frame.
//! 2. **Interactive**: a scripted orbit with the wind on through the viewer's own path (a
//!    `Quality::Preview` frame at [`PREVIEW_SCALE`](crate::render::PREVIEW_SCALE) of the size
//!    on a persistent `RenderManager`, tone-mapped like the viewer's worker), median and p95
//!    frame time, and the error of the displayed (stretched) frame against a reference of the
//!    same camera and time at `checks` frames spread over the orbit.
//! 3. **Scaling**: time against pixel count and thread count.
//! 4. **Skips and caches**: what each saves on the default and preset scenes.
//!
//! The orbit checks use the reference at coarser step bounds (`check_refinement`, default ¼:
//! steps 4× longer) to keep the bench within minutes; the still section measures how far that
//! check reference is from the full one, so its error is part of the report.

use std::time::Instant;

use rayon::prelude::*;

use crate::command::{Command, Facade};
use crate::output::{compare, compare_clouds, resample_bilinear, tonemap_bytes};
use crate::render::{Cache, CacheEvent, PREVIEW_SCALE, preview_scene};
use crate::scene::{Integrator, Scene};
use crate::{Frame, FrameStats, Quality, RenderManager};

mod report;

use report::percentile_sorted;
pub use report::{
    AnimationResult, AntialiasResult, BenchReport, EstimatePair, InteractiveResult,
    LandscapeBudgets, OrbitPasses, ScalingRow, SkipRow, Stat, StillResult,
};

/// The design's method: `seed` at 240 view / 8 light steps.
pub const SEED_VIEW_STEPS: u32 = 240;
/// Light steps of the design's method in the bench.
pub const SEED_LIGHT_STEPS: u32 = 8;
/// Frames per measurement of the skips-and-caches section.
const SKIP_RUNS: u32 = 5;
/// Orbit speed of the scripted orbit (°/frame) and the animation step (s/frame, 30 fps).
pub const ORBIT_DEG_PER_FRAME: f64 = 0.75;
/// Scene time per frame of the scripted orbit (s): 30 fps.
pub const ORBIT_SECONDS_PER_FRAME: f64 = 1.0 / 30.0;

/// What to run.
pub struct BenchConfig {
    /// The scene measured.
    pub scene: Scene,
    /// Frames of the scripted orbit.
    pub frames: u32,
    /// Timed still frames per integrator (after one warm-up frame).
    pub runs: u32,
    /// Orbit frames checked against a reference.
    pub checks: u32,
    /// `reference_refinement` of the orbit checks (1 = the full reference).
    pub check_refinement: f32,
    /// Thread counts of the scaling section (empty: skip the section).
    pub scaling_threads: Vec<usize>,
    /// Scenes whose skips and caches are measured (name, scene at the bench size).
    pub skip_scenes: Vec<(String, Scene)>,
    /// Frames of the animation section (as `render --frames` at 24 fps; 0 skips it).
    pub animation_frames: u32,
}

impl BenchConfig {
    /// The defaults of `cloudscape bench` for a scene.
    pub fn new(scene: Scene) -> BenchConfig {
        BenchConfig {
            scene,
            frames: 120,
            runs: 5,
            checks: 8,
            check_refinement: 0.25,
            scaling_threads: vec![1, 2],
            skip_scenes: Vec::new(),
            animation_frames: 24,
        }
    }
}

/// Peak resident set size of this process (MiB), from /proc/self/status (Linux only).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Resets the peak resident set size of this process to its current size (Linux ≥ 4.0,
/// best effort), so a later [`peak_rss_mib`] measures what came after: a section of the
/// bench is not charged with the peaks of the sections before it.
pub fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The CPU model and core count, best effort.
pub fn machine_description() -> String {
    let cores = std::thread::available_parallelism()
        .map(std::num::NonZero::get)
        .unwrap_or(1);
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{model}, {cores} cores available")
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The `seed` 240/8 variant of a scene.
pub fn seed_scene(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    s.render.integrator = Integrator::EqualSteps;
    s.render.view_steps = SEED_VIEW_STEPS;
    s.render.light_steps = SEED_LIGHT_STEPS;
    s
}

fn with_integrator(scene: &Scene, integrator: Integrator) -> Scene {
    let mut s = scene.clone();
    s.render.integrator = integrator;
    s
}

/// Renders the reference of a scene (refinement 1 = the documented reference).
/// `r`'s setup caches (noise textures, mesh, sky) are shared with the caller's other renders.
pub fn reference_frame(r: &mut RenderManager, scene: &Scene, refinement: f32) -> Frame {
    let before = r.reference_refinement;
    r.reference_refinement = refinement;
    r.forget_frame_data();
    let f = r.render(&with_integrator(scene, Integrator::Reference));
    r.reference_refinement = before;
    r.forget_frame_data();
    f
}

/// Still frames: one warm-up, then `runs` frames each at a new moment (setup caches kept);
/// returns the frames and the tone-mapping time of each.
pub fn still_frames(r: &mut RenderManager, scene: &Scene, runs: u32) -> (Vec<Frame>, Vec<f64>) {
    r.forget_frame_data();
    r.render(scene);
    let exposure = scene.render.exposure as f32;
    let mut frames = Vec::new();
    let mut composite = Vec::new();
    for _ in 0..runs.max(1) {
        r.forget_frame_data();
        let f = r.render(scene);
        let t = Instant::now();
        let bytes = tonemap_bytes(&f.radiance, exposure);
        composite.push(ms_since(t));
        std::hint::black_box(bytes);
        frames.push(f);
    }
    (frames, composite)
}

/// The timed still frames of one scene: every frame's statistics and tone-mapping time, and
/// the last frame (its error is measured).
struct StillRuns {
    stats: Vec<FrameStats>,
    composite: Vec<f64>,
    last: Option<Frame>,
}

/// Still frames of several scenes alternated round by round — one warm-up each, then `runs`
/// rounds of `per_round[k]` frames of scene `k`, each at a new moment (setup caches kept) — so
/// that a drift in the machine's speed falls on every scene alike and their ratio holds.
/// A scene whose frames are much shorter takes more per round: a short frame is easily hit by
/// a burst of other work that a long frame averages out, and its median then rests on more
/// frames. Each scene's frames in a round follow one untimed frame of it: the first frame after
/// switching from another scene runs slower (its caches are cold), which would charge the
/// switch to whichever scene comes second.
fn still_runs_interleaved(
    r: &mut RenderManager,
    scenes: &[&Scene],
    per_round: &[u32],
    runs: u32,
) -> Vec<StillRuns> {
    for s in scenes {
        r.forget_frame_data();
        r.render(s);
    }
    let mut out: Vec<StillRuns> = scenes
        .iter()
        .map(|_| StillRuns {
            stats: Vec::new(),
            composite: Vec::new(),
            last: None,
        })
        .collect();
    for _ in 0..runs.max(1) {
        for ((s, o), n) in scenes.iter().zip(out.iter_mut()).zip(per_round) {
            if scenes.len() > 1 {
                r.forget_frame_data();
                std::hint::black_box(r.render(s));
            }
            for _ in 0..(*n).max(1) {
                r.forget_frame_data();
                let f = r.render(s);
                let t = Instant::now();
                let bytes = tonemap_bytes(&f.radiance, s.render.exposure as f32);
                o.composite.push(ms_since(t));
                std::hint::black_box(bytes);
                o.stats.push(f.stats.clone());
                o.last = Some(f);
            }
        }
    }
    out
}

fn still_result(
    name: &str,
    scene: &Scene,
    runs: &StillRuns,
    reference: &[glam::Vec3],
    clear: &[glam::Vec3],
) -> StillResult {
    let stat = |f: fn(&FrameStats) -> f64| Stat::of(&runs.stats.iter().map(f).collect::<Vec<_>>());
    let pixels = scene.pixel_count().max(1) as f64;
    let last = runs.last.as_ref();
    let last_stats = last.map(|f| f.stats.clone()).unwrap_or_default();
    StillResult {
        name: name.into(),
        integrator: scene.render.integrator.as_str().into(),
        view_steps: scene.render.view_steps,
        light_steps: scene.render.light_steps,
        runs: runs.stats.len() as u32,
        total_ms: stat(|s| s.total_ms),
        light_ms: stat(|s| s.light_ms),
        terrain_ms: stat(|s| s.terrain_ms),
        sky_ms: stat(|s| s.sky_ms),
        clouds_ms: stat(|s| s.clouds_ms),
        horizon_ms: stat(|s| s.horizon_ms),
        composite_ms: Stat::of(&runs.composite),
        cloud_pass_ms: stat(|s| s.clouds_ms + s.light_ms).median,
        view_rays: last_stats.view_rays,
        density_samples_per_pixel: last_stats.density_samples as f64 / pixels,
        light_samples_per_pixel: last_stats.light_samples as f64 / pixels,
        error: match last {
            Some(f) => compare(&f.radiance, reference, 1.0),
            None => compare(reference, reference, 1.0),
        },
        cloud_error: compare_clouds(
            last.map_or(reference, |f| &f.radiance),
            reference,
            Some(clear),
        ),
        error_estimate: last_stats.error_estimate,
        cloud_error_estimate: last_stats.cloud_error_estimate,
    }
}

/// The scripted orbit through the viewer's path. Returns the result and, per checked frame,
/// the scene and the displayed frame stretched to the full size.
fn orbit(
    cfg: &BenchConfig,
    temporal_reuse: bool,
) -> (InteractiveResult, Vec<(u32, Scene, Vec<glam::Vec3>)>) {
    let mut scene = cfg.scene.clone();
    scene.render.temporal_reuse &= temporal_reuse;
    let scene = &scene;
    let mut facade = Facade::new(scene.clone());
    let mut renderer = RenderManager::new();
    // The viewer has shown the scene before the orbit starts.
    renderer.render_with(&preview_scene(scene, PREVIEW_SCALE), Quality::Preview);
    let frames = cfg.frames.max(1);
    let checks = cfg.checks.min(frames);
    let check_at: Vec<u32> = (0..checks)
        .map(|i| ((2 * i + 1) * frames) / (2 * checks))
        .collect();
    let exposure = scene.render.exposure as f32;
    let (mut times, mut kept) = (Vec::new(), Vec::new());
    let mut passes: Vec<[f64; 7]> = Vec::new();
    let (mut pw, mut ph) = (0, 0);
    let (mut share_sum, mut drifted) = (0.0f64, 0u32);
    for k in 0..frames {
        // Commands cannot fail here (finite steps, clamped by the camera).
        let _ = facade.execute(Command::Orbit {
            d_yaw_deg: ORBIT_DEG_PER_FRAME,
            d_pitch_deg: 0.0,
        });
        let _ = facade.execute(Command::AdvanceTime(ORBIT_SECONDS_PER_FRAME));
        let s = facade.scene();
        let t = Instant::now();
        let f = renderer.render_with(&preview_scene(&s, PREVIEW_SCALE), Quality::Preview);
        let t_tonemap = Instant::now();
        let bytes = tonemap_bytes(&f.radiance, exposure);
        times.push(ms_since(t));
        let st = &f.stats;
        passes.push([
            st.light_ms,
            st.terrain_ms,
            st.sky_ms,
            st.clouds_ms,
            ms_since(t_tonemap),
            st.setup_ms,
            st.horizon_ms,
        ]);
        std::hint::black_box(bytes);
        (pw, ph) = (f.width, f.height);
        let in_box = f.stats.view_rays + f.stats.pixels_reprojected;
        share_sum += f.stats.pixels_reprojected as f64 / in_box.max(1) as f64;
        drifted += u32::from(
            f.stats
                .caches
                .contains(&(Cache::SunDepthGrid, CacheEvent::Drifted)),
        );
        if check_at.contains(&k) {
            let shown = resample_bilinear(
                f.width,
                f.height,
                &f.radiance,
                s.render.width,
                s.render.height,
            );
            kept.push((k, s, shown));
        }
    }
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    (
        InteractiveResult {
            frames,
            preview_width: pw,
            preview_height: ph,
            deg_per_frame: ORBIT_DEG_PER_FRAME,
            seconds_per_frame: ORBIT_SECONDS_PER_FRAME,
            frame_ms: Stat::of(&times),
            frame_ms_p95: percentile_sorted(&sorted, 0.95),
            reprojected_share: share_sum / frames as f64,
            drifted_sun_grids: drifted,
            checks: Vec::new(),
            cloud_errors: Vec::new(),
            pass_ms: {
                let m =
                    |k: usize| Stat::of(&passes.iter().map(|p| p[k]).collect::<Vec<_>>()).median;
                OrbitPasses {
                    light: m(0),
                    terrain: m(1),
                    sky: m(2),
                    clouds: m(3),
                    tonemap: m(4),
                    setup: m(5),
                    far_clouds: m(6),
                }
            },
        },
        kept,
    )
}

/// The same view without clouds: where a frame differs from it, it shows cloud.
fn clear_frame(r: &mut RenderManager, scene: &Scene) -> Vec<glam::Vec3> {
    let mut s = scene.clone();
    s.clouds.enabled = false;
    r.render(&s).radiance
}

/// The scripted orbit (section 2) with its checks against reference frames, as the viewer
/// runs it and, for comparison in the same run, with temporal reuse off (the same cameras,
/// times and reference frames).
pub fn interactive(
    cfg: &BenchConfig,
    r: &mut RenderManager,
    progress: &mut dyn FnMut(&str),
) -> (InteractiveResult, InteractiveResult) {
    progress("interactive orbit");
    let (mut with, kept) = orbit(cfg, true);
    progress("interactive orbit without temporal reuse");
    let (mut without, kept_without) = orbit(cfg, false);
    for (i, ((k, s, shown), (_, _, shown_without))) in kept.iter().zip(&kept_without).enumerate() {
        progress(&format!("orbit check {}/{}", i + 1, kept.len()));
        let check = reference_frame(r, s, cfg.check_refinement);
        let clear = clear_frame(r, s);
        let e = compare(shown, &check.radiance, 1.0);
        with.checks.push((*k, e.rel_rmse, e.psnr_db));
        with.cloud_errors
            .push(compare_clouds(shown, &check.radiance, Some(&clear)).cloud_rel_rmse);
        let e = compare(shown_without, &check.radiance, 1.0);
        without.checks.push((*k, e.rel_rmse, e.psnr_db));
        without
            .cloud_errors
            .push(compare_clouds(shown_without, &check.radiance, Some(&clear)).cloud_rel_rmse);
    }
    (with, without)
}

/// Median of `runs` frames of a scene at a new moment on a pool of `threads` threads.
fn timed_on_threads(
    r: &mut RenderManager,
    scene: &Scene,
    threads: usize,
    runs: u32,
) -> Option<(f64, f64, f64)> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .ok()?;
    Some(pool.install(|| {
        let (frames, _) = still_frames(r, scene, runs);
        let median = |f: &dyn Fn(&FrameStats) -> f64| {
            Stat::of(&frames.iter().map(|x| f(&x.stats)).collect::<Vec<_>>()).median
        };
        (
            median(&|s| s.total_ms),
            median(&|s| s.clouds_ms),
            median(&|s| s.clouds_ms + s.light_ms),
        )
    }))
}

fn scaling(r: &mut RenderManager, cfg: &BenchConfig) -> Vec<ScalingRow> {
    let mut rows = Vec::new();
    let (w, h) = (cfg.scene.render.width, cfg.scene.render.height);
    for (integrator, scales) in [("fast", &[0.25f32, 0.5, 1.0][..]), ("seed", &[0.5, 1.0])] {
        for &scale in scales {
            let mut s = if integrator == "seed" {
                seed_scene(&cfg.scene)
            } else {
                cfg.scene.clone()
            };
            s.render.width = ((w as f32 * scale).round() as u32).max(1);
            s.render.height = ((h as f32 * scale).round() as u32).max(1);
            for &threads in &cfg.scaling_threads {
                if let Some((total, clouds, cloud_pass)) = timed_on_threads(r, &s, threads, 3) {
                    rows.push(ScalingRow {
                        integrator: s.render.integrator.as_str().into(),
                        width: s.render.width,
                        height: s.render.height,
                        threads,
                        total_ms: total,
                        clouds_ms: clouds,
                        cloud_pass_ms: cloud_pass,
                        ns_per_pixel_thread: total * 1e6 * threads as f64
                            / s.pixel_count().max(1) as f64,
                    });
                }
            }
        }
    }
    rows
}

fn skips(name: &str, scene: &Scene) -> SkipRow {
    let median = |v: Vec<f64>| Stat::of(&v).median;
    // Cold manager: the setup caches are built once.
    let mut r = RenderManager::new();
    let first = r.render(scene);
    let (on, _) = still_frames(&mut r, scene, SKIP_RUNS);
    let mut off_scene = scene.clone();
    off_scene.render.skip_empty = false;
    let (off, _) = still_frames(&mut r, &off_scene, SKIP_RUNS);
    // Camera moves and terrain recolours on a warm manager.
    let (mut moves, mut recolours) = (Vec::new(), Vec::new());
    for k in 0..SKIP_RUNS {
        let mut s = scene.clone();
        s.camera.yaw_deg += 2.0 * (k + 1) as f64;
        r.render(&s);
        let mut moved = s.clone();
        moved.camera.yaw_deg += 1.0;
        moves.push(r.render(&moved).stats.total_ms);
        let mut recoloured = moved.clone();
        recoloured.terrain.color[0] = (recoloured.terrain.color[0] * 0.5).min(1.0);
        recolours.push(r.render(&recoloured).stats.total_ms);
    }
    let last_on = &on[on.len() - 1];
    let last_off = &off[off.len() - 1];
    SkipRow {
        scene: name.into(),
        frame_ms: median(on.iter().map(|f| f.stats.total_ms).collect()),
        no_skip_ms: median(off.iter().map(|f| f.stats.total_ms).collect()),
        camera_move_ms: median(moves),
        terrain_colour_ms: median(recolours),
        setup_ms: first.stats.setup_ms,
        view_rays: last_on.stats.view_rays,
        view_rays_no_skip: last_off.stats.view_rays,
        density_samples: last_on.stats.density_samples,
        density_samples_no_skip: last_off.stats.density_samples,
        passes_skipped: last_on.stats.passes_skipped.clone(),
    }
}

/// `frame` (`w × h`) box-filtered `s × s` into a `w/s × h/s` frame.
pub fn box_filter(frame: &[glam::Vec3], w: usize, h: usize, s: usize) -> Vec<glam::Vec3> {
    let (w1, h1) = (w / s, h / s);
    (0..w1 * h1)
        .into_par_iter()
        .map(|p| {
            let (i, j) = (p % w1, p / w1);
            let mut sum = glam::DVec3::ZERO;
            for y in s * j..s * (j + 1) {
                for x in s * i..s * (i + 1) {
                    sum += frame[y * w + x].as_dvec3();
                }
            }
            (sum / (s * s) as f64).as_vec3()
        })
        .collect()
}

/// The anti-aliasing section: still frames with and without `render.antialias`, alternated,
/// and both against the box-filtered pixel-centre frame at 4 × the size.
pub fn antialias(cfg: &BenchConfig, r: &mut RenderManager) -> AntialiasResult {
    let scene = &cfg.scene;
    let with = |aa: bool, tolerance: Option<f64>| {
        let mut s = scene.clone();
        s.render.antialias = aa;
        if let Some(t) = tolerance {
            s.render.adaptive_tolerance = t;
        }
        s
    };
    let (on, off) = (with(true, None), with(false, None));
    let runs = still_runs_interleaved(r, &[&on, &off], &[1, 1], cfg.runs);
    let t = Instant::now();
    let reference = {
        let g = crate::raster::SAMPLE_GRID;
        let mut fine = off.clone();
        fine.render.width *= g as u32;
        fine.render.height *= g as u32;
        let f = RenderManager::new().render(&fine);
        box_filter(&f.radiance, f.width as usize, f.height as usize, g)
    };
    let reference_ms = ms_since(t);
    let error =
        |f: Option<&Frame>| f.map_or(0.0, |f| compare(&f.radiance, &reference, 1.0).rel_rmse);
    let mut refined = |aa: bool| {
        r.forget_frame_data();
        let f = r.render(&with(aa, Some(0.0)));
        compare(&f.radiance, &reference, 1.0).rel_rmse
    };
    let (aa_error_refined, no_aa_error_refined) = (refined(true), refined(false));
    let ms = |k: usize| Stat::of(&runs[k].stats.iter().map(|s| s.total_ms).collect::<Vec<_>>());
    let (aa_ms, no_aa_ms) = (ms(0), ms(1));
    AntialiasResult {
        aa_error: error(runs[0].last.as_ref()),
        no_aa_error: error(runs[1].last.as_ref()),
        aa_error_refined,
        no_aa_error_refined,
        aa_cost: aa_ms.median / no_aa_ms.median.max(1e-9),
        aa_ms,
        no_aa_ms,
        antialias_pass_ms: Stat::of(
            &runs[0]
                .stats
                .iter()
                .map(|s| s.antialias_ms)
                .collect::<Vec<_>>(),
        ),
        edge_pixels: runs[0].stats.last().map_or(0, |s| s.edge_pixels),
        reference_ms,
    }
}

/// Runs the bench; `progress` hears what is being measured.
/// Frames of an animation (`render --frames`, 24 fps) rendered in order through one render
/// manager, against the same frames each rendered alone by a fresh one (every cache built
/// again, as N separate runs of `render` would).
pub fn animation(scene: &Scene, frames: u32) -> Option<AnimationResult> {
    let timeline = crate::animation::Timeline::new(frames, 24.0, scene.render.time, 0.0).ok()?;
    let mut r = RenderManager::new();
    let ms: Vec<f64> = (0..frames)
        .map(|k| {
            let t = Instant::now();
            r.render(&timeline.scene_at(scene, k));
            ms_since(t)
        })
        .collect();
    // Alone: the first, middle and last frames, each through a fresh manager.
    let alone: Vec<f64> = [0, frames / 2, frames - 1]
        .iter()
        .map(|&k| {
            let t = Instant::now();
            RenderManager::new().render(&timeline.scene_at(scene, k));
            ms_since(t)
        })
        .collect();
    let total: f64 = ms.iter().sum();
    Some(AnimationResult {
        frames,
        fps: timeline.fps,
        frame_ms: Stat::of(&ms),
        first_frame_ms: ms[0],
        total_ms: total,
        alone_frame_ms: Stat::of(&alone),
    })
}

/// The peak resident memory (MiB) of what a user's renderer holds: a fresh one drawing the
/// scene's frame, cold then warm. Measured before anything bigger has run in the process,
/// since the allocator keeps freed pages resident and the peak starts from there.
fn fresh_render_peak_rss_mib(scene: &Scene) -> Option<f64> {
    reset_peak_rss();
    let mut fresh = RenderManager::new();
    fresh.render(scene);
    fresh.render(scene);
    drop(fresh);
    peak_rss_mib()
}

/// The whole bench.
pub fn run(cfg: &BenchConfig, progress: &mut dyn FnMut(&str)) -> BenchReport {
    // Before the bench's own reference frames, which need more.
    progress("peak memory of the default frame");
    let peak = fresh_render_peak_rss_mib(&cfg.scene);
    run_with_peak(cfg, peak, progress)
}

/// [`run`] with the peak memory of the default frame measured beforehand.
fn run_with_peak(
    cfg: &BenchConfig,
    default_render_peak_rss_mib: Option<f64>,
    progress: &mut dyn FnMut(&str),
) -> BenchReport {
    let t_bench = Instant::now();
    let scene = &cfg.scene;
    progress("reference frame");
    let t = Instant::now();
    let mut r = RenderManager::new();
    let reference = reference_frame(&mut r, scene, 1.0);
    let reference_ms = ms_since(t);
    let check_reference_error = if cfg.checks > 0 && cfg.check_refinement != 1.0 {
        progress("check reference against the reference");
        compare(
            &reference_frame(&mut r, scene, cfg.check_refinement).radiance,
            &reference.radiance,
            1.0,
        )
        .rel_rmse
    } else {
        0.0
    };
    progress("still frames: the default integrator and seed 240/8, alternated");
    let default_name = format!(
        "{} {} (default)",
        scene.render.integrator.as_str(),
        scene.render.view_steps
    );
    let seed_s = seed_scene(scene);
    // The default's frames are an order of magnitude shorter than seed's: three per round.
    let runs = still_runs_interleaved(&mut r, &[scene, &seed_s], &[3, 1], cfg.runs);
    let clear = clear_frame(&mut r, scene);
    let default = still_result(&default_name, scene, &runs[0], &reference.radiance, &clear);
    let seed = still_result(
        "seed 240/8 (the design)",
        &seed_s,
        &runs[1],
        &reference.radiance,
        &clear,
    );
    progress("anti-aliasing: still frames with and without, and the 4 × 4 box-filtered frame");
    let antialias = antialias(cfg, &mut r);
    let (interactive, interactive_without_temporal_reuse) = interactive(cfg, &mut r, progress);
    let errors: Vec<f64> = interactive.checks.iter().map(|c| c.1).collect();
    let cloud_errors = &interactive.cloud_errors;
    let scaling = if cfg.scaling_threads.is_empty() {
        Vec::new()
    } else {
        progress("scaling");
        scaling(&mut r, cfg)
    };
    let animation = if cfg.animation_frames > 0 {
        progress("animation frames");
        animation(scene, cfg.animation_frames)
    } else {
        None
    };
    let mut skip_rows = Vec::new();
    for (name, s) in &cfg.skip_scenes {
        progress(&format!("skips and caches: {name}"));
        skip_rows.push(skips(name, s));
    }
    let error_estimates: Vec<EstimatePair> = [&seed, &default]
        .iter()
        .map(|x| EstimatePair {
            frame: format!("still: {}", x.name),
            estimate: x.error_estimate,
            measured: x.error.rel_rmse,
            cloud_estimate: x.cloud_error_estimate,
            cloud_measured: x.cloud_error.cloud_rel_rmse,
        })
        .collect();
    BenchReport {
        machine: machine_description(),
        threads: rayon::current_num_threads(),
        width: scene.render.width,
        height: scene.render.height,
        seed_ms: seed.total_ms.median,
        default_ms: default.total_ms.median,
        seed_error: seed.error.rel_rmse,
        default_error: default.error.rel_rmse,
        seed_cloud_error: seed.cloud_error.cloud_rel_rmse,
        default_cloud_error: default.cloud_error.cloud_rel_rmse,
        speedup: seed.total_ms.median / default.total_ms.median.max(1e-9),
        cloud_speedup: seed.cloud_pass_ms / default.cloud_pass_ms.max(1e-9),
        still: vec![seed, default],
        reference_ms,
        check_reference_error,
        check_refinement: cfg.check_refinement,
        frame_ms_median: interactive.frame_ms.median,
        frame_ms_p95: interactive.frame_ms_p95,
        frame_terrain_ms_median: interactive.pass_ms.terrain,
        frame_error_mean: if errors.is_empty() {
            0.0
        } else {
            errors.iter().sum::<f64>() / errors.len() as f64
        },
        frame_error_max: errors.iter().copied().fold(0.0, f64::max),
        frame_cloud_error_mean: if cloud_errors.is_empty() {
            0.0
        } else {
            cloud_errors.iter().sum::<f64>() / cloud_errors.len() as f64
        },
        frame_cloud_error_max: cloud_errors.iter().copied().fold(0.0, f64::max),
        interactive,
        interactive_without_temporal_reuse,
        scaling,
        animation_frame_ms_median: animation.as_ref().map(|a| a.frame_ms.median),
        animation,
        skips: skip_rows,
        default_render_peak_rss_mib,
        aa_error: antialias.aa_error,
        aa_cost: antialias.aa_cost,
        antialias,
        error_estimates,
        bench_seconds: t_bench.elapsed().as_secs_f64(),
        patch: None,
        horizon: None,
        repeats_top_level: false,
        budgets: None,
    }
}

/// Whether `scene` is the 12 km patch: neither the terrain nor the clouds go to the horizon.
pub fn is_patch(scene: &Scene) -> bool {
    !scene.terrain.lod && !scene.clouds.horizon
}

/// Whether `scene` draws both the terrain and the clouds to the horizon.
pub fn is_horizon(scene: &Scene) -> bool {
    scene.terrain.lod && scene.clouds.horizon
}

/// The patch scene at the size of `like`: the `patch` preset, the bundled default scene with
/// the terrain and the clouds kept to their boxes.
pub fn patch_scene(like: &Scene) -> Scene {
    let mut s = Scene::bundled_patch();
    s.render.width = like.render.width;
    s.render.height = like.render.height;
    s
}

/// The `horizon` preset at the size of `like`.
pub fn horizon_scene(like: &Scene) -> Scene {
    // The embedded preset is checked by a unit test; fall back to the key defaults anyway.
    let mut s = crate::scene::parse_scene(crate::scene::HORIZON_SCENE_TOML, "horizon.toml")
        .unwrap_or_default();
    s.render.width = like.render.width;
    s.render.height = like.render.height;
    s
}

/// The bench of a section's scene: the still frames, anti-aliasing and the orbit as `cfg`
/// asks (at most four orbit checks), without scaling, animation and skips.
fn section_config(cfg: &BenchConfig, scene: Scene) -> BenchConfig {
    BenchConfig {
        scene,
        frames: cfg.frames,
        runs: cfg.runs,
        checks: cfg.checks.min(4),
        check_refinement: cfg.check_refinement,
        scaling_threads: Vec::new(),
        skip_scenes: Vec::new(),
        animation_frames: 0,
    }
}

/// [`run`], then the `patch` and `horizon` sections (each measured anew unless the bench's
/// own scene is that scene) and the landscape's budgets from them.
pub fn run_with_sections(cfg: &BenchConfig, progress: &mut dyn FnMut(&str)) -> BenchReport {
    // Each scene's peak memory before any frame of the bench, the smallest scene first: a
    // peak measured later starts from what the earlier left resident, so each is an upper
    // bound, and the patch's is not charged with the horizon's.
    progress("peak memory of each section's default frame");
    let patch_peak = (!is_patch(&cfg.scene))
        .then(|| fresh_render_peak_rss_mib(&patch_scene(&cfg.scene)))
        .flatten();
    let own_peak = fresh_render_peak_rss_mib(&cfg.scene);
    let horizon_peak = (!is_horizon(&cfg.scene))
        .then(|| fresh_render_peak_rss_mib(&horizon_scene(&cfg.scene)))
        .flatten();
    let mut report = run_with_peak(cfg, own_peak, progress);
    let copy = || {
        Box::new(BenchReport {
            repeats_top_level: true,
            ..report.clone()
        })
    };
    let section = |name: &str, scene: Scene, peak, progress: &mut dyn FnMut(&str)| {
        Box::new(run_with_peak(
            &section_config(cfg, scene),
            peak,
            &mut |stage| {
                progress(&format!("{name}: {stage}"));
            },
        ))
    };
    let patch = if is_patch(&cfg.scene) {
        copy()
    } else {
        section("patch", patch_scene(&cfg.scene), patch_peak, progress)
    };
    let horizon = if is_horizon(&cfg.scene) {
        copy()
    } else {
        section("horizon", horizon_scene(&cfg.scene), horizon_peak, progress)
    };
    report.budgets = Some(LandscapeBudgets::of(&patch, &horizon));
    report.patch = Some(patch);
    report.horizon = Some(horizon);
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_median_and_percentile() {
        let s = Stat::of(&[5.0, 1.0, 3.0, 2.0, 4.0]);
        assert_eq!((s.median, s.min, s.max), (3.0, 1.0, 5.0));
        assert_eq!(Stat::of(&[1.0, 2.0]).median, 1.5);
        assert!((percentile_sorted(&[0.0, 10.0, 20.0], 0.95) - 19.0).abs() < 1e-12);
    }
}
