//! What the bench measured: the report's types (also the `--json` file's shape).

use serde::Serialize;

use crate::output::{CloudError, ImageError};
use crate::render::Skip;

/// Median, minimum and maximum of a set of timings (ms).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Stat {
    /// Median.
    pub median: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Stat {
    /// The statistics of `values` (zeros for none).
    pub fn of(values: &[f64]) -> Stat {
        if values.is_empty() {
            return Stat::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        Stat {
            median: percentile_sorted(&v, 0.5),
            min: v[0],
            max: v[v.len() - 1],
        }
    }
}

/// One integrator's still frame.
#[derive(Clone, Debug, Serialize)]
pub struct StillResult {
    /// What the row measures.
    pub name: String,
    /// The integrator's scene-file name.
    pub integrator: String,
    /// `render.view_steps`.
    pub view_steps: u32,
    /// `render.light_steps`.
    pub light_steps: u32,
    /// Timed frames.
    pub runs: u32,
    /// The frame (ms).
    pub total_ms: Stat,
    /// The light pass (ms).
    pub light_ms: Stat,
    /// The terrain pass (ms).
    pub terrain_ms: Stat,
    /// The sky pass (ms).
    pub sky_ms: Stat,
    /// The cloud pass (ms).
    pub clouds_ms: Stat,
    /// The far-cloud pass (`clouds.horizon`; ms).
    pub horizon_ms: Stat,
    /// Tone mapping to 8-bit sRGB (what the viewer's worker does after each render).
    pub composite_ms: Stat,
    /// The cloud pass including its light data: `clouds_ms + light_ms` (per-run medians).
    pub cloud_pass_ms: f64,
    /// View rays marched.
    pub view_rays: u64,
    /// Density samples per pixel.
    pub density_samples_per_pixel: f64,
    /// Light samples per pixel.
    pub light_samples_per_pixel: f64,
    /// The error against the reference.
    pub error: ImageError,
    /// The error over the reference's cloud pixels (where the clouds change the picture).
    pub cloud_error: CloudError,
    /// The last frame's own estimate of `error.rel_rmse` (`error_estimate`).
    pub error_estimate: Option<f64>,
    /// The last frame's own estimate of `cloud_error.cloud_rel_rmse`.
    pub cloud_error_estimate: Option<f64>,
}

/// The scripted orbit.
#[derive(Clone, Debug, Serialize)]
pub struct InteractiveResult {
    /// Frames of the orbit.
    pub frames: u32,
    /// Preview width (px).
    pub preview_width: u32,
    /// Preview height (px).
    pub preview_height: u32,
    /// Orbit speed (°/frame).
    pub deg_per_frame: f64,
    /// Scene time per frame (s).
    pub seconds_per_frame: f64,
    /// Frame time (ms).
    pub frame_ms: Stat,
    /// 95th percentile of the frame time (ms).
    pub frame_ms_p95: f64,
    /// Of the pixels whose ray meets the cloud box, the share taken from the last preview by
    /// temporal reuse instead of marched (mean over the orbit).
    pub reprojected_share: f64,
    /// Frames whose sun-depth grid was the last one shifted by the wind, not rebuilt.
    pub drifted_sun_grids: u32,
    /// Per checked frame: index, rel. RMSE, PSNR.
    pub checks: Vec<(u32, f64, f64)>,
    /// Per checked frame (in the order of `checks`): the rel. RMSE over the reference's
    /// cloud pixels.
    pub cloud_errors: Vec<f64>,
    /// Median time of each pass over the orbit's frames (ms).
    pub pass_ms: OrbitPasses,
}

/// A frame's own error estimate beside the error measured against the reference.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EstimatePair {
    /// Which frame.
    pub frame: String,
    /// `error_estimate`.
    pub estimate: Option<f64>,
    /// The measured rel. RMSE.
    pub measured: f64,
    /// `cloud_error_estimate`.
    pub cloud_estimate: Option<f64>,
    /// The measured rel. RMSE over the reference's cloud pixels.
    pub cloud_measured: f64,
}

/// Median per-pass times of the orbit's frames (ms): where an interactive frame goes.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct OrbitPasses {
    /// The light pass (ms).
    pub light: f64,
    /// The terrain pass (ms).
    pub terrain: f64,
    /// The sky pass (ms).
    pub sky: f64,
    /// The cloud pass (ms).
    pub clouds: f64,
    /// The tone map (ms).
    pub tonemap: f64,
    /// Setup (ms): with `terrain.lod`, choosing and building the blocks around the moved
    /// camera.
    pub setup: f64,
    /// The far-cloud pass (`clouds.horizon`; ms).
    pub far_clouds: f64,
}

/// One row of the scaling section.
#[derive(Clone, Debug, Serialize)]
pub struct ScalingRow {
    /// The integrator's scene-file name.
    pub integrator: String,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Worker threads.
    pub threads: usize,
    /// The frame (ms).
    pub total_ms: f64,
    /// The cloud pass (ms).
    pub clouds_ms: f64,
    /// The cloud pass with its light data, `clouds_ms + light_ms` (median over the frames).
    pub cloud_pass_ms: f64,
    /// Nanoseconds of cloud pass per pixel and thread.
    pub ns_per_pixel_thread: f64,
}

/// What the skips and caches save on one scene (medians of full-size frames).
#[derive(Clone, Debug, Serialize)]
pub struct SkipRow {
    /// The scene's name.
    pub scene: String,
    /// A frame at a new moment, every exact skip on.
    pub frame_ms: f64,
    /// The same with `render.skip_empty = false`.
    pub no_skip_ms: f64,
    /// A camera move: the medium, sun-depth grid and shading are reused.
    pub camera_move_ms: f64,
    /// A terrain colour change: the cloud layer is reused too.
    pub terrain_colour_ms: f64,
    /// Builds of the setup caches (mesh, noise, sky) that every later frame reuses.
    pub setup_ms: f64,
    /// View rays with the skips.
    pub view_rays: u64,
    /// View rays without them.
    pub view_rays_no_skip: u64,
    /// Density samples with the skips.
    pub density_samples: u64,
    /// Density samples without them.
    pub density_samples_no_skip: u64,
    /// The passes skipped in the frame with the skips.
    pub passes_skipped: Vec<Skip>,
}

/// Frames of an animation rendered in order against frames rendered alone.
#[derive(Clone, Debug, Serialize)]
pub struct AnimationResult {
    /// Frames rendered.
    pub frames: u32,
    /// Their rate (frames per second of `render.time`).
    pub fps: f64,
    /// Time per frame, in order through one render manager (ms).
    pub frame_ms: Stat,
    /// The first of them, which builds every cache (ms).
    pub first_frame_ms: f64,
    /// All of them (ms).
    pub total_ms: f64,
    /// A frame rendered alone by a fresh render manager (ms): what one `render` per frame costs.
    pub alone_frame_ms: Stat,
}

/// The whole bench (also the `--json` file).
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// The CPU and its cores.
    pub machine: String,
    /// Worker threads.
    pub threads: usize,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Median `total_ms` of the `seed` 240/8 still frame.
    pub seed_ms: f64,
    /// Median `total_ms` of the default integrator's still frame.
    pub default_ms: f64,
    /// Relative RMSE against the reference.
    pub seed_error: f64,
    /// Relative RMSE of the default integrator against the reference.
    pub default_error: f64,
    /// `seed`'s relative RMSE over the reference's cloud pixels.
    pub seed_cloud_error: f64,
    /// The default integrator's relative RMSE over the reference's cloud pixels.
    pub default_cloud_error: f64,
    /// seed_ms / default_ms.
    pub speedup: f64,
    /// Speedup of the cloud pass including light data (`clouds_ms + light_ms`).
    pub cloud_speedup: f64,
    /// The still frames of `seed` and the default.
    pub still: Vec<StillResult>,
    /// Time of the reference frame (ms).
    pub reference_ms: f64,
    /// The orbit checks' reference against the full reference (rel. RMSE, still frame).
    pub check_reference_error: f64,
    /// Step refinement of the orbit checks' reference.
    pub check_refinement: f32,
    /// Median frame of the orbit (ms).
    pub frame_ms_median: f64,
    /// 95th percentile frame of the orbit (ms).
    pub frame_ms_p95: f64,
    /// Median terrain pass of the orbit's frames (ms).
    pub frame_terrain_ms_median: f64,
    /// Mean error of the orbit's checked frames.
    pub frame_error_mean: f64,
    /// Largest error of the orbit's checked frames.
    pub frame_error_max: f64,
    /// Mean error over cloud pixels of the orbit's checked frames.
    pub frame_cloud_error_mean: f64,
    /// Largest error over cloud pixels of the orbit's checked frames.
    pub frame_cloud_error_max: f64,
    /// The orbit.
    pub interactive: InteractiveResult,
    /// The same orbit with `render.temporal_reuse = false` (what the reuse buys).
    pub interactive_without_temporal_reuse: InteractiveResult,
    /// Time against pixels and threads.
    pub scaling: Vec<ScalingRow>,
    /// Median time of a frame of an animation rendered in order (ms; `null` when skipped).
    pub animation_frame_ms_median: Option<f64>,
    /// The animation section.
    pub animation: Option<AnimationResult>,
    /// What the skips and caches save, per scene.
    pub skips: Vec<SkipRow>,
    /// Peak resident memory of a fresh renderer drawing the scene's frame twice (cold, then
    /// warm), measured before the bench makes its reference frames (MiB; Linux).
    pub default_render_peak_rss_mib: Option<f64>,
    /// `antialias.aa_error`: the still frame with `render.antialias` against the 4 × 4
    /// box-filtered frame at 4 × the size without it.
    pub aa_error: f64,
    /// `antialias.aa_cost`: the anti-aliased still frame's median time over the plain one's.
    pub aa_cost: f64,
    /// The anti-aliasing section.
    pub antialias: AntialiasResult,
    /// Each still frame's own error estimate beside its measured error.
    pub error_estimates: Vec<EstimatePair>,
    /// Time the bench took (s).
    pub bench_seconds: f64,
    /// The same measurements on the 12 km patch (`terrain.lod` and `clouds.horizon` off, the
    /// scene the design's method is compared on), when the bench's own scene is not it; a
    /// copy of the top level when it is. Its own sections are left out; its scaling,
    /// animation and skips sections are empty.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patch: Option<Box<BenchReport>>,
    /// The same measurements on the `horizon` preset (terrain and clouds to the horizon), or a
    /// copy of the top level when the bench's own scene reaches the horizon.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon: Option<Box<BenchReport>>,
    /// Whether this section is a copy of the top level (the bench's own scene is the
    /// section's scene).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub repeats_top_level: bool,
    /// The landscape's budgets, from the `patch` and `horizon` sections.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub budgets: Option<LandscapeBudgets>,
}

/// What the landscape to the horizon costs against its budgets, measured in one bench run.
#[derive(Clone, Debug, Serialize)]
pub struct LandscapeBudgets {
    /// The horizon scene's still frame over the patch scene's (medians; budget 2).
    pub horizon_over_patch_frame: f64,
    /// The horizon scene's terrain pass in a still frame at the bench size (ms; budget 8).
    pub horizon_terrain_ms: f64,
    /// The horizon scene's terrain pass in the orbit's half-size previews, with the blocks'
    /// choice and build (setup) (ms; budget 4).
    pub horizon_preview_terrain_ms: f64,
    /// The horizon scene's orbit: median frame (ms; budget 33).
    pub horizon_orbit_ms_median: f64,
    /// … and its 95th percentile (ms; budget 50).
    pub horizon_orbit_ms_p95: f64,
    /// The largest peak resident memory of the two sections (MiB; budget 500).
    pub peak_rss_mib: Option<f64>,
}

impl LandscapeBudgets {
    /// The budgets of `patch` and `horizon`.
    pub fn of(patch: &BenchReport, horizon: &BenchReport) -> LandscapeBudgets {
        let p = &horizon.interactive.pass_ms;
        LandscapeBudgets {
            horizon_over_patch_frame: horizon.default_ms / patch.default_ms.max(1e-9),
            horizon_terrain_ms: horizon.still.last().map_or(0.0, |x| x.terrain_ms.median),
            horizon_preview_terrain_ms: p.terrain + p.setup,
            horizon_orbit_ms_median: horizon.frame_ms_median,
            horizon_orbit_ms_p95: horizon.frame_ms_p95,
            peak_rss_mib: match (
                patch.default_render_peak_rss_mib,
                horizon.default_render_peak_rss_mib,
            ) {
                (Some(a), Some(b)) => Some(a.max(b)),
                (a, b) => a.or(b),
            },
        }
    }

    /// Each budget: its name, the measured value, the budget, and whether it is met.
    pub fn rows(&self) -> Vec<(&'static str, f64, f64, bool)> {
        let mut rows = vec![
            (
                "horizon frame / patch frame",
                self.horizon_over_patch_frame,
                2.0,
            ),
            (
                "terrain pass, still frame (ms)",
                self.horizon_terrain_ms,
                8.0,
            ),
            (
                "terrain pass with block setup, preview (ms)",
                self.horizon_preview_terrain_ms,
                4.0,
            ),
            ("orbit median (ms)", self.horizon_orbit_ms_median, 33.0),
            ("orbit p95 (ms)", self.horizon_orbit_ms_p95, 50.0),
        ];
        if let Some(m) = self.peak_rss_mib {
            rows.push(("peak memory (MiB)", m, 500.0));
        }
        rows.into_iter()
            .map(|(name, value, budget)| (name, value, budget, value <= budget))
            .collect()
    }
}

/// Anti-aliasing (`render.antialias`) against its reference: the same scene with
/// `render.antialias = false` rendered at 4 × the width and height and box-filtered 4 × 4.
#[derive(Clone, Debug, Default, Serialize)]
pub struct AntialiasResult {
    /// Rel. RMSE of the anti-aliased still frame against the reference.
    pub aa_error: f64,
    /// Rel. RMSE of the pixel-centre still frame (`render.antialias = false`) against it.
    pub no_aa_error: f64,
    /// The same two with every cloud pixel marched (`render.adaptive_tolerance = 0`, the
    /// viewer's still frame).
    pub aa_error_refined: f64,
    /// See [`AntialiasResult::aa_error_refined`].
    pub no_aa_error_refined: f64,
    /// Still frames with and without anti-aliasing, alternated (ms).
    pub aa_ms: Stat,
    /// See [`AntialiasResult::aa_ms`].
    pub no_aa_ms: Stat,
    /// `aa_ms` over `no_aa_ms` (medians).
    pub aa_cost: f64,
    /// The anti-aliasing pass of the frames (ms; their sub-sample raster is in the terrain
    /// pass).
    pub antialias_pass_ms: Stat,
    /// Pixels drawn from sub-samples.
    pub edge_pixels: u64,
    /// Time of the reference at 4 × the size (ms).
    pub reference_ms: f64,
}

/// Linear-interpolated percentile `q` ∈ [0, 1] of sorted values.
pub(super) fn percentile_sorted(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (x - lo as f64)
}
