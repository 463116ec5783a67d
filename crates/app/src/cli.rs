//! Command-line interface (clap). Subcommands build a scene, turn it into commands for the
//! facade, and write files atomically.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand};

use cloudscape::Scene;
use cloudscape::command::{Command, Facade};
use cloudscape::output::{OutputKind, save_image, save_text};
use cloudscape::scene::params::{self, ParamValue};
use cloudscape::scene::parse::{apply_override, load_scene_file};

/// `--version`: the package version and the git commit it was built from.
const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), env!("CLOUDSCAPE_GIT_SUFFIX"));

#[derive(Parser, Debug)]
#[command(
    name = "cloudscape",
    version = VERSION,
    about = "CPU renderer of landscapes under volumetric clouds",
    long_about = "CPU renderer of landscapes under volumetric clouds: our own software rasterizer for the \
                  terrain and ray-marched volumetric clouds. With no subcommand, opens the viewer on the \
                  bundled default scene (or the last scene it showed)."
)]
pub struct Cli {
    /// Worker threads (default: RAYON_NUM_THREADS, else one per core).
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Open the interactive viewer on a scene file (or the bundled default scene).
    View(ViewArgs),
    /// Render a scene to a PNG (tone-mapped) or EXR (linear radiance) file.
    Render(RenderArgs),
    /// Print the scene-file reference: every key with its type, range, unit and default.
    Keys,
    /// Compare two EXR renders: relative RMSE of linear radiance over the frame and over the
    /// reference's cloud pixels, max error, PSNR of the tone-mapped images. The second file is
    /// the reference.
    Compare(CompareArgs),
    /// Run the numerical-stability battery (stiff media, extreme g, sun, camera, sizes, time,
    /// convergence, determinism) on small images and print the table. Exit status 1 if any
    /// case fails.
    Stability(StabilityArgs),
    /// Print a scene (the bundled default, or FILE with --set applied) as a complete TOML file.
    Scene(SceneArgs),
    /// Measure: still-frame pass times and errors against the reference (`seed` 240/8 and the
    /// default integrator), a scripted orbit through the viewer's path, scaling with pixels and
    /// threads, and what skips and caches save on the presets. Takes minutes.
    Bench(BenchArgs),
    /// Write the cloud layer's extinction σt (1/m) at render.time as DIR/density.vol (Mitsuba's
    /// binary grid format, values at cell centres) and the camera and light in world
    /// coordinates as DIR/scene.json, for an external renderer.
    ExportVolume(ExportArgs),
    /// Write the terrain mesh (world metres, Y up) with normals and vertex colours as Wavefront
    /// OBJ (.obj) or binary glTF (.glb): the surface albedo, or with --shaded the colours the
    /// renderer gives the vertices (sun, sky, cloud shadows at render.time).
    ExportTerrain(ExportTerrainArgs),
    /// Error against run time: every integrator's quality knob swept, each setting timed and
    /// compared with the reference; writes DIR/study.csv, study.md, study.json,
    /// error_vs_time.png and a few frames as PNG. Takes minutes.
    Study(StudyArgs),
    /// Print a shell completion script: `cloudscape completions bash > ~/.local/share/bash-completion/completions/cloudscape`.
    Completions(CompletionsArgs),
    /// Print the manual page (roff): `cloudscape man > cloudscape.1; man ./cloudscape.1`.
    Man(ManArgs),
}

/// Scene selection shared by the subcommands.
#[derive(Args, Debug, Clone)]
pub struct SceneSource {
    /// Scene file: TOML, or a PNG rendered by cloudscape (its scene is embedded); `-` reads
    /// it from standard input. The bundled default scene when absent.
    #[arg(value_name = "SCENE")]
    scene: Option<PathBuf>,
    /// The same as the positional SCENE.
    #[arg(long = "scene", value_name = "FILE", conflicts_with = "scene")]
    scene_flag: Option<PathBuf>,
    /// Quality preset, as in the viewer's Render panel: sets render.view_steps and
    /// render.light_steps (low 24/6, medium 32/8, high 128/12, ultra 256/16) before --set.
    #[arg(long, value_name = "PRESET", value_parser = ["low", "medium", "high", "ultra"])]
    quality: Option<String>,
    /// Override any scene key: --set clouds.density=0.02 (VALUE is TOML; a bare word is a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Image width (wins over the scene file and --set render.width).
    #[arg(long, value_name = "W")]
    width: Option<u64>,
    /// Image height (wins over the scene file and --set render.height).
    #[arg(long, value_name = "H")]
    height: Option<u64>,
}

impl SceneSource {
    /// The scene file named, positionally or with `--scene`.
    fn path(&self) -> Option<&Path> {
        self.scene.as_deref().or(self.scene_flag.as_deref())
    }

    /// Loads the scene, applies `--quality`, `--set` in order, then `--width/--height`.
    pub fn load(&self) -> anyhow::Result<Scene> {
        let mut scene = match self.path() {
            Some(p) => read_scene_arg(p)?,
            None => Scene::bundled_default(),
        };
        if let Some(q) = &self.quality
            && let Some((_, view, light)) = cloudscape::scene::QUALITY_PRESETS
                .iter()
                .find(|(name, ..)| name.eq_ignore_ascii_case(q))
        {
            scene.render.view_steps = *view;
            scene.render.light_steps = *light;
        }
        for s in &self.set {
            apply_override(&mut scene, s)?;
        }
        if let Some(w) = self.width {
            params::set(&mut scene, "render.width", ParamValue::Int(w))
                .map_err(|m| anyhow::anyhow!("--width: {m}"))?;
        }
        if let Some(h) = self.height {
            params::set(&mut scene, "render.height", ParamValue::Int(h))
                .map_err(|m| anyhow::anyhow!("--height: {m}"))?;
        }
        cloudscape::render::check_scene(&scene).map_err(|m| match self.path() {
            Some(p) => anyhow::anyhow!("{}: {m}", p.display()),
            None => anyhow::anyhow!(m),
        })?;
        Ok(scene)
    }
}

/// Reads the scene a command names: a file, or standard input for `-` (relative paths in it
/// then resolve against the working directory).
pub(crate) fn read_scene_arg(path: &Path) -> anyhow::Result<Scene> {
    use std::io::Read;
    if path.as_os_str() != "-" {
        return Ok(load_scene_file(path)?);
    }
    let mut bytes = Vec::new();
    std::io::stdin()
        .lock()
        .take(cloudscape::scene::parse::MAX_PNG_HEAD_BYTES)
        .read_to_end(&mut bytes)
        .context("cannot read the scene from standard input")?;
    Ok(cloudscape::scene::parse::load_scene_bytes(
        &bytes,
        "<stdin>",
        Path::new(""),
    )?)
}

#[derive(Args, Debug)]
struct RenderArgs {
    #[command(flatten)]
    source: SceneSource,
    /// Output image: .png (tone-mapped sRGB, the scene embedded), .exr (linear float32
    /// radiance) or `-` (PNG on standard output). With --frames:
    /// a frame pattern (frames/f_%04d.png or .exr), an animated .apng, or a video (.mp4, .mov,
    /// .mkv, .webm; needs ffmpeg on PATH).
    #[arg(short = 'o', long, value_name = "FILE")]
    out: PathBuf,
    /// Write frame statistics as JSON (with --frames: every rendered frame's, and the median
    /// time a frame).
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
    /// Render an animation of N frames of the wind's drift.
    #[arg(long, value_name = "N")]
    frames: Option<u32>,
    /// Frames per second of the animation's clock (`render.time` advances 1/FPS a frame).
    #[arg(long, default_value_t = 24.0, value_name = "FPS", requires = "frames")]
    fps: f64,
    /// `render.time` of the first frame (default: the scene's).
    #[arg(long, value_name = "SECONDS", requires = "frames")]
    start_time: Option<f64>,
    /// Turn the camera around the pivot at this rate (degrees per second of animation time).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "DEG",
        requires = "frames",
        allow_negative_numbers = true
    )]
    orbit_deg_per_s: f64,
    /// Keep the frames of a sequence already on disk and render only the missing ones.
    #[arg(long, requires = "frames")]
    resume: bool,
    /// No progress bar (one shows on a terminal for frames slower than half a second and for
    /// animations).
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct ViewArgs {
    /// Scene file to open: TOML, or a PNG rendered by cloudscape.
    #[arg(value_name = "SCENE")]
    scene: Option<PathBuf>,
    /// The same as the positional SCENE.
    #[arg(long = "scene", value_name = "FILE", conflicts_with = "scene")]
    scene_flag: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct CompareArgs {
    /// The image to measure (.exr).
    image: PathBuf,
    /// The reference (.exr), e.g. rendered with --set render.integrator=reference.
    reference: PathBuf,
    /// The same view without clouds (.exr, --set clouds.enabled=false): cloud pixels are
    /// where the reference differs from it. Without it, where the reference is not black
    /// (the physical mode: --set sky.model=black --set terrain.enabled=false).
    #[arg(long, value_name = "FILE")]
    clear: Option<PathBuf>,
    /// Print JSON instead of a line of text.
    #[arg(long)]
    json: bool,
    /// Exit with status 1 when the relative RMSE over the frame exceeds X (for scripts and
    /// CI); the numbers are printed either way.
    #[arg(long, value_name = "X")]
    max_rel_rmse: Option<f64>,
}

#[derive(Args, Debug)]
struct ManArgs {
    /// Write cloudscape.1 and one page per subcommand (cloudscape-render.1, …) into DIR
    /// instead of printing the main page.
    #[arg(long, value_name = "DIR")]
    dir: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct CompletionsArgs {
    /// The shell to write completions for.
    shell: clap_complete::Shell,
}

#[derive(Args, Debug)]
struct StabilityArgs {
    /// Also write the report as JSON: {"cases": [{"name", "pass", ...}], "all_pass"}.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct BenchArgs {
    #[command(flatten)]
    source: SceneSource,
    /// Frames of the scripted orbit.
    #[arg(long, default_value_t = 120, value_name = "N")]
    frames: u32,
    /// Timed still frames per integrator, after one warm-up.
    #[arg(long, default_value_t = 5, value_name = "N")]
    runs: u32,
    /// Orbit frames checked against a reference frame of the same camera and time.
    #[arg(long, default_value_t = 8, value_name = "N")]
    checks: u32,
    /// Leave out the scaling section (time against pixels and threads).
    #[arg(long)]
    no_scaling: bool,
    /// Leave out the skips-and-caches section (the presets).
    #[arg(long)]
    no_skips: bool,
    /// Leave out the `patch` and `horizon` sections (the same still, anti-aliasing and orbit
    /// measurements on the 12 km patch and on the `horizon` preset, which is the scene itself
    /// when that reaches the horizon) and the budgets from them.
    #[arg(long)]
    no_sections: bool,
    /// Frames of the animation section (`render --frames` at 24 fps against frames rendered
    /// alone); 0 leaves it out.
    #[arg(long, default_value_t = 24, value_name = "N")]
    animation_frames: u32,
    /// Also write the numbers as JSON.
    #[arg(long, value_name = "FILE.json")]
    json: Option<PathBuf>,
    /// Also write the report as a Markdown page headed by the machine and the command that
    /// produced it (docs/performance.md is one).
    #[arg(long, value_name = "FILE.md")]
    markdown: Option<PathBuf>,
    /// No progress display (a terminal shows the stage being measured).
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct ExportArgs {
    #[command(flatten)]
    source: SceneSource,
    /// Output directory (created if needed).
    #[arg(short = 'o', long, value_name = "DIR")]
    out: PathBuf,
    /// Grid resolution per axis (N³ cells over the cloud box).
    #[arg(long, default_value_t = 128, value_name = "N")]
    res: usize,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(Args, Debug)]
struct ExportTerrainArgs {
    #[command(flatten)]
    source: SceneSource,
    /// Output mesh: .obj or .glb.
    #[arg(short = 'o', long, value_name = "FILE")]
    out: PathBuf,
    /// Vertex colours as rendered (Lambert sun with cloud shadows plus sky ambient, linear
    /// radiance) instead of the albedo (each vertex's material: `terrain.diffuse` × grass, rock, snow or water colour).
    #[arg(long)]
    shaded: bool,
}

#[derive(Args, Debug)]
struct StudyArgs {
    #[command(flatten)]
    source: SceneSource,
    /// Output directory (created if needed).
    #[arg(short = 'o', long, value_name = "DIR")]
    out: PathBuf,
    /// Timed frames per setting (the median is reported), after one warm-up.
    #[arg(long, default_value_t = 5, value_name = "N")]
    repeats: u32,
    /// Add the multiple-scattering view (physical mode): `path` at each of these spp against
    /// converged `path`, and the default integrator against it; writes
    /// multiple_scattering.png.
    #[arg(long, value_name = "SPP,SPP,...", value_delimiter = ',')]
    path_spp: Vec<u32>,
    /// Samples per pixel of the converged `path` frame of --path-spp.
    #[arg(long, default_value_t = 1024, value_name = "N")]
    path_reference_spp: u32,
    /// Also measure the default integrator's single scattering against `reference` on these
    /// scenes, at the study's size: preset names (default, overcast, sunset, towering, alpine), scene
    /// files, or directories of .toml files.
    #[arg(long, value_name = "DIR|FILE|PRESET,...", value_delimiter = ',')]
    scenes: Vec<String>,
    /// Also validate the sky (the scene's `sky.haze`) against a brute-force Monte Carlo
    /// integration of the same atmosphere with every scattering order, at sun zenith 0°, 60°
    /// and 85°, with N paths per channel and quantity (200000 gives about 0.2 % noise).
    #[arg(long, value_name = "N")]
    sky_paths: Option<u32>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

/// The preset names `study --scenes` accepts, in the order of `cloudscape::scene::PRESETS`.
const PRESET_NAMES: [&str; 7] = [
    "default", "overcast", "sunset", "towering", "alpine", "horizon", "patch",
];

/// The scenes of `study --scenes`: presets by name, files, and every .toml file of a
/// directory (sorted by name).
fn study_scenes(items: &[String]) -> anyhow::Result<Vec<(String, Scene)>> {
    let mut out = Vec::new();
    for item in items {
        let path = Path::new(item);
        if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(path)
                .with_context(|| format!("--scenes {item}: cannot read the directory"))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "toml"))
                .collect();
            files.sort();
            if files.is_empty() {
                bail!("--scenes {item}: the directory has no .toml scene files");
            }
            for f in files {
                out.push((f.display().to_string(), load_scene_file(&f)?));
            }
        } else if path.is_file() {
            out.push((item.clone(), load_scene_file(path)?));
        } else if let Some(k) = PRESET_NAMES.iter().position(|n| n == item) {
            let text = cloudscape::scene::PRESETS[k].1;
            out.push((item.clone(), cloudscape::scene::parse_scene(text, item)?));
        } else {
            bail!(
                "--scenes {item}: not a directory, a scene file or a preset (expected one of {})",
                PRESET_NAMES.join(", ")
            );
        }
    }
    Ok(out)
}

#[derive(Args, Debug)]
struct SceneArgs {
    #[command(flatten)]
    source: SceneSource,
}

/// Writes to standard output. A reader that stops early (`cloudscape keys | head`) closes the
/// pipe: that ends the output quietly, as it does for other command-line tools.
pub(crate) fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("cannot write to standard output"),
    }
}

/// Refuses an output path before any work is done: wrong extension or missing directory.
pub(crate) fn check_output_path(path: &Path, what: &str) -> anyhow::Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        bail!(
            "{what} {}: directory {} does not exist",
            path.display(),
            dir.display()
        );
    }
    if path.is_dir() {
        bail!("{what} {} is a directory", path.display());
    }
    Ok(())
}

fn configure_threads(threads: Option<usize>) -> anyhow::Result<()> {
    if let Some(n) = threads {
        if n == 0 || n > 1024 {
            bail!("--threads = {n} is out of range: expected an integer in [1, 1024]");
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("cannot start the worker threads")?;
    }
    Ok(())
}

pub fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    configure_threads(cli.threads)?;
    match cli.command {
        None => {
            crate::viewer::run(None)?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::View(a)) => {
            let arg = match a.scene.or(a.scene_flag) {
                Some(p) => Some((load_scene_file(&p)?, p)),
                None => None,
            };
            crate::viewer::run(arg)?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Keys) => {
            emit(&params::markdown_table())?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Scene(a)) => {
            emit(&cloudscape::scene::scene_to_toml(&a.source.load()?))?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Completions(a)) => {
            let mut cmd = <Cli as clap::CommandFactory>::command();
            let mut script = Vec::new();
            clap_complete::generate(a.shell, &mut cmd, "cloudscape", &mut script);
            emit(&String::from_utf8_lossy(&script))?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Man(a)) => {
            let cmd = <Cli as clap::CommandFactory>::command();
            match a.dir {
                None => {
                    let mut page = Vec::new();
                    clap_mangen::Man::new(cmd)
                        .render(&mut page)
                        .context("cannot write the manual page")?;
                    emit(&String::from_utf8_lossy(&page))?;
                }
                Some(dir) => {
                    std::fs::create_dir_all(&dir).with_context(|| {
                        format!("cannot create the directory {}", dir.display())
                    })?;
                    clap_mangen::generate_to(cmd, &dir).with_context(|| {
                        format!("cannot write the manual pages into {}", dir.display())
                    })?;
                    eprintln!(
                        "wrote cloudscape.1 and a page per subcommand into {}",
                        dir.display()
                    );
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Render(a)) => render(a),
        Some(Cmd::Bench(a)) => bench(a),
        Some(Cmd::ExportVolume(a)) => export_volume(a),
        Some(Cmd::ExportTerrain(a)) => export_terrain(a),
        Some(Cmd::Study(a)) => study(a),
        Some(Cmd::Stability(a)) => {
            if let Some(j) = &a.json {
                check_output_path(j, "--json")?;
            }
            let bar = crate::progress::bar(
                1,
                "{elapsed_precise} [{bar:30}] {pos}/{len} groups: {msg}",
                a.quiet,
            );
            let report = cloudscape::stability::run_observed(&mut |done, total, next| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
                bar.set_message(next.to_string());
            });
            bar.finish_and_clear();
            let failed = report.cases.iter().filter(|c| !c.pass).count();
            emit(&format!(
                "{}{} passed, {failed} failed\n",
                crate::report::stability::markdown(&report),
                report.cases.len() - failed
            ))?;
            if let Some(j) = &a.json {
                save_text(j, &(serde_json::to_string_pretty(&report)? + "\n"))?;
            }
            Ok(if report.all_pass {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Some(Cmd::Compare(a)) => {
            let (w, h, img) = cloudscape::output::load_exr(&a.image)?;
            let (rw, rh, reference) = cloudscape::output::load_exr(&a.reference)?;
            if (w, h) != (rw, rh) {
                bail!(
                    "{} is {w}×{h} but {} is {rw}×{rh}",
                    a.image.display(),
                    a.reference.display()
                );
            }
            let clear = match &a.clear {
                Some(p) => {
                    let (cw, ch, c) = cloudscape::output::load_exr(p)?;
                    if (cw, ch) != (rw, rh) {
                        bail!(
                            "--clear {} is {cw}×{ch} but {} is {rw}×{rh}",
                            p.display(),
                            a.reference.display()
                        );
                    }
                    Some(c)
                }
                None => None,
            };
            let e = cloudscape::output::compare(&img, &reference, 1.0);
            let c = cloudscape::output::compare_clouds(&img, &reference, clear.as_deref());
            if let Some(max) = a.max_rel_rmse
                && !(max.is_finite() && max >= 0.0)
            {
                bail!("--max-rel-rmse = {max} is out of range: expected a number ≥ 0");
            }
            if a.json {
                let mut v = serde_json::to_value(e)?;
                if let (Some(obj), serde_json::Value::Object(extra)) =
                    (v.as_object_mut(), serde_json::to_value(c)?)
                {
                    obj.extend(extra);
                }
                emit(&(serde_json::to_string_pretty(&v)? + "\n"))?;
            } else {
                emit(&format!(
                    "rel_rmse {:.5}  cloud_rel_rmse {:.5} ({} cloud px)  max_abs {:.4}  psnr {:.2} dB\n",
                    e.rel_rmse, c.cloud_rel_rmse, c.cloud_pixels, e.max_abs, e.psnr_db
                ))?;
            }
            match a.max_rel_rmse {
                Some(max) if e.rel_rmse > max => {
                    eprintln!("rel_rmse {:.5} exceeds --max-rel-rmse {max}", e.rel_rmse);
                    Ok(ExitCode::from(1))
                }
                _ => Ok(ExitCode::SUCCESS),
            }
        }
    }
}

fn render(a: RenderArgs) -> anyhow::Result<ExitCode> {
    let scene = a.source.load()?;
    if let Some(s) = &a.stats {
        check_output_path(s, "--stats")?;
    }
    if let Some(frames) = a.frames {
        let timeline = cloudscape::animation::Timeline::new(
            frames,
            a.fps,
            a.start_time.unwrap_or(scene.render.time),
            a.orbit_deg_per_s,
        )
        .map_err(anyhow::Error::msg)?;
        let target = crate::animate::Target::parse(&a.out)?;
        if a.resume && !matches!(target, crate::animate::Target::Sequence { .. }) {
            bail!(
                "--resume keeps frames of an image sequence; {} is one file, written whole",
                a.out.display()
            );
        }
        let bar = crate::progress::bar(
            u64::from(frames),
            "{elapsed_precise} [{bar:30}] {pos}/{len} frames, ETA {eta}",
            a.quiet,
        );
        let mut progress = |done: u32| bar.set_position(u64::from(done));
        let summary = crate::animate::render(
            &scene,
            timeline,
            &target,
            crate::animate::Options {
                resume: a.resume,
                stats: a.stats.clone(),
                progress: &mut progress,
                cancel: None,
            },
        )?;
        bar.finish_and_clear();
        eprintln!(
            "rendered {} of {frames} frames {}×{} in {:.1} s (median {:.0} ms a frame{}) → {}",
            summary.rendered,
            scene.render.width,
            scene.render.height,
            summary.seconds,
            summary.frame_ms_median,
            if summary.kept > 0 {
                format!(", {} kept from an earlier run", summary.kept)
            } else {
                String::new()
            },
            crate::animate::describe(&target)
        );
        return Ok(ExitCode::SUCCESS);
    }
    if crate::animate::Target::is_pattern(&a.out) {
        bail!(
            "--out {}: a frame pattern renders an animation: add --frames N",
            a.out.display()
        );
    }
    let to_stdout = a.out.as_os_str() == "-";
    if !to_stdout && OutputKind::from_path(&a.out).is_none() {
        bail!(
            "--out {}: unknown image type: use .png or .exr",
            a.out.display()
        );
    }
    if !to_stdout {
        check_output_path(&a.out, "--out")?;
    }
    let exposure = scene.render.exposure as f32;
    let mut facade = Facade::new(scene.clone());
    facade.execute(Command::LoadScene(Box::new(scene)))?;
    let observed = cloudscape::render::FrameProgress::new();
    let frame = crate::progress::watch(
        &observed,
        "of the frame",
        a.quiet,
        std::time::Duration::from_millis(500),
        || facade.render_observed(&observed),
    );
    if to_stdout {
        let mut out = std::io::BufWriter::new(std::io::stdout().lock());
        cloudscape::output::write_png(
            &mut out,
            frame.width,
            frame.height,
            &frame.radiance,
            exposure,
            Some(&facade.scene()),
        )
        .context("cannot write the PNG to standard output")?;
        std::io::Write::flush(&mut out).context("cannot write the PNG to standard output")?;
    } else if let (Some(OutputKind::Exr), Some(layers)) = (
        OutputKind::from_path(&a.out),
        facade.renderer().frame_layers(&facade.scene()),
    ) {
        cloudscape::output::save_exr_layers(
            &a.out,
            frame.width,
            frame.height,
            &frame.radiance,
            &layers,
            &facade.scene(),
        )?;
    } else {
        save_image(
            &a.out,
            frame.width,
            frame.height,
            &frame.radiance,
            exposure,
            Some(&facade.scene()),
        )?;
    }
    if let Some(s) = &a.stats {
        let mut json = serde_json::to_value(&frame.stats)?;
        if let (Some(m), Some(obj)) = (cloudscape::bench::peak_rss_mib(), json.as_object_mut()) {
            obj.insert("peak_rss_mib".into(), m.into());
        }
        save_text(s, &(serde_json::to_string_pretty(&json)? + "\n"))?;
    }
    let st = &frame.stats;
    let samples = match (st.spp, st.noise_rel) {
        (0, _) => String::new(),
        (n, Some(noise)) => format!(", {n} spp, noise ±{noise:.2e} of the mean"),
        (n, None) => format!(", {n} spp"),
    };
    eprintln!(
        "rendered {}×{} with `{}`{samples} in {:.0} ms (+{:.0} ms setup) on {} threads → {}",
        frame.width,
        frame.height,
        st.integrator,
        st.total_ms,
        st.setup_ms,
        st.threads,
        if to_stdout {
            "standard output (PNG)".into()
        } else {
            a.out.display().to_string()
        }
    );
    Ok(ExitCode::SUCCESS)
}

fn bench(a: BenchArgs) -> anyhow::Result<ExitCode> {
    use crate::report::bench::markdown;
    use cloudscape::bench::{BenchConfig, run, run_with_sections};
    let scene = a.source.load()?;
    if let Some(j) = &a.json {
        check_output_path(j, "--json")?;
    }
    if let Some(m) = &a.markdown {
        check_output_path(m, "--markdown")?;
    }
    for (flag, v, max) in [
        ("--frames", a.frames, 100_000),
        ("--runs", a.runs, 1000),
        ("--checks", a.checks, 1000),
    ] {
        if v == 0 && flag != "--checks" || v > max {
            bail!("{flag} = {v} is out of range: expected an integer in [1, {max}]");
        }
    }
    let mut cfg = BenchConfig::new(scene.clone());
    cfg.frames = a.frames;
    cfg.runs = a.runs;
    cfg.checks = a.checks;
    if a.animation_frames > 10_000 {
        bail!(
            "--animation-frames = {} is out of range: expected an integer in [0, 10000]",
            a.animation_frames
        );
    }
    cfg.animation_frames = a.animation_frames;
    if a.no_scaling {
        cfg.scaling_threads.clear();
    } else {
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        cfg.scaling_threads = if cores >= 2 { vec![1, 2] } else { vec![1] };
    }
    if !a.no_skips {
        let own = match a.source.path() {
            Some(p) => p.display().to_string(),
            None => "default".into(),
        };
        cfg.skip_scenes.push((own, scene.clone()));
        for (name, toml) in cloudscape::scene::PRESETS.iter().skip(1) {
            let mut s = cloudscape::scene::parse_scene(toml, name)?;
            s.render.width = scene.render.width;
            s.render.height = scene.render.height;
            cfg.skip_scenes.push(((*name).into(), s));
        }
    }
    let t0 = std::time::Instant::now();
    let spinner = crate::progress::spinner(a.quiet);
    let mut progress = |stage: &str| {
        log::info!("[{:>6.1} s] {stage}", t0.elapsed().as_secs_f64());
        spinner.set_message(stage.to_string());
    };
    let report = if a.no_sections {
        run(&cfg, &mut progress)
    } else {
        run_with_sections(&cfg, &mut progress)
    };
    spinner.finish_and_clear();
    let report_md = markdown(&report);
    emit(&report_md)?;
    if let Some(j) = &a.json {
        save_text(j, &(serde_json::to_string_pretty(&report)? + "\n"))?;
    }
    if let Some(m) = &a.markdown {
        let command: Vec<String> = std::env::args()
            .skip(1)
            .map(|arg| {
                if arg.contains(char::is_whitespace) {
                    format!("'{arg}'")
                } else {
                    arg
                }
            })
            .collect();
        let page = format!(
            "# Performance\n\nGenerated by `cloudscape {}` ({} s) on {}, release build, \
             cloudscape {}. Times are medians; compare ratios within this page, since another \
             machine or another moment gives other absolute times.\n\n{report_md}",
            command.join(" "),
            t0.elapsed().as_secs(),
            report.machine,
            env!("CARGO_PKG_VERSION"),
        );
        save_text(m, &page)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn export_volume(a: ExportArgs) -> anyhow::Result<ExitCode> {
    use cloudscape::export::{MAX_RES, exported_view, sample_grid_observed, scene_medium};
    let scene = a.source.load()?;
    if a.res == 0 || a.res > MAX_RES {
        bail!(
            "--res = {} is out of range: expected an integer in [1, {MAX_RES}]",
            a.res
        );
    }
    if a.out.exists() && !a.out.is_dir() {
        bail!("--out {} exists and is not a directory", a.out.display());
    }
    let medium = scene_medium(&scene).map_err(|m| anyhow::anyhow!("nothing to export: {m}"))?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create the directory {}", a.out.display()))?;
    let observed = cloudscape::render::FrameProgress::new();
    let grid = crate::progress::watch(
        &observed,
        "of the grid",
        a.quiet,
        std::time::Duration::from_millis(300),
        || sample_grid_observed(&medium, a.res, &observed),
    );
    let view = exported_view(&scene, &grid);
    let vol = a.out.join("density.vol");
    cloudscape::volume::vol_file::write_vol(&vol, &grid)?;
    save_text(
        &a.out.join("scene.json"),
        &(serde_json::to_string_pretty(&view)? + "\n"),
    )?;
    eprintln!(
        "wrote {} ({}³ cells, σt max {:.4} /m) and scene.json",
        vol.display(),
        grid.res[0],
        grid.max()
    );
    Ok(ExitCode::SUCCESS)
}

fn export_terrain(a: ExportTerrainArgs) -> anyhow::Result<ExitCode> {
    use cloudscape::terrain::mesh_file::{MeshFormat, write_glb, write_obj};
    let mut scene = a.source.load()?;
    let Some(format) = MeshFormat::from_path(&a.out) else {
        bail!(
            "--out {}: unknown mesh type: use .obj or .glb",
            a.out.display()
        );
    };
    check_output_path(&a.out, "--out")?;
    if !scene.terrain.enabled {
        bail!("nothing to export: terrain.enabled = false");
    }
    // A finite mesh: the `terrain.extent` patch, also of a scene drawn to the horizon (whose
    // levels of detail follow the camera), flat as the patch is drawn.
    scene.terrain.lod = false;
    let (mesh, colors) = if a.shaded {
        // One small frame shades every vertex; the picture itself is not needed.
        scene.render.width = 16;
        scene.render.height = 16;
        scene.render.skip_empty = false;
        let mut renderer = cloudscape::RenderManager::new();
        renderer.render(&scene);
        let (mesh, colors) = renderer
            .terrain_shading()
            .context("the renderer shaded no terrain")?;
        (mesh, colors.as_ref().clone())
    } else {
        let map = cloudscape::terrain::load_heightmap(&scene.terrain)?;
        let mesh = std::sync::Arc::new(cloudscape::terrain::Mesh::terrain(&scene.terrain, map));
        let colors = cloudscape::terrain::Materials::of(&scene.terrain)
            .vertex_albedos(&mesh.positions, &mesh.normals);
        (mesh, colors)
    };
    cloudscape::output::write_atomic(&a.out, |w| {
        match format {
            MeshFormat::Obj => write_obj(w, &mesh, &colors)?,
            MeshFormat::Glb => write_glb(w, &mesh, &colors)?,
        }
        Ok(())
    })?;
    eprintln!(
        "wrote {} ({} vertices, {} triangles, {} colours)",
        a.out.display(),
        mesh.positions.len(),
        mesh.indices.len(),
        if a.shaded { "shaded" } else { "albedo" }
    );
    Ok(ExitCode::SUCCESS)
}

fn study(a: StudyArgs) -> anyhow::Result<ExitCode> {
    use crate::report::study::{markdown, write_outputs};
    use cloudscape::study::{default_settings, run};
    let scene = a.source.load()?;
    if a.repeats == 0 || a.repeats > 1000 {
        bail!(
            "--repeats = {} is out of range: expected an integer in [1, 1000]",
            a.repeats
        );
    }
    if a.out.exists() && !a.out.is_dir() {
        bail!("--out {} exists and is not a directory", a.out.display());
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create the directory {}", a.out.display()))?;
    let bar = crate::progress::bar(1, "{elapsed_precise} [{bar:30}] {pos}/{len} {msg}", a.quiet);
    if let Some(n) = a.sky_paths
        && !(1000..=100_000_000).contains(&n)
    {
        bail!("--sky-paths = {n} is out of range: expected an integer in [1000, 100000000]");
    }
    if a.path_spp.iter().any(|n| *n == 0 || *n > 1_000_000) || a.path_reference_spp == 0 {
        bail!(
            "--path-spp {:?} / --path-reference-spp {}: expected integers in [1, 1000000]",
            a.path_spp,
            a.path_reference_spp
        );
    }
    // Bad scene names or files are refused before minutes of work.
    let extra_scenes = study_scenes(&a.scenes)?;
    let mut on_progress = |done: u64, total: u64, what: &str| {
        bar.set_length(total);
        bar.set_position(done);
        bar.set_message(what.to_string());
    };
    let (mut report, frames) = run(&scene, &default_settings(), a.repeats, &mut on_progress);
    if !extra_scenes.is_empty() {
        report.scenes = cloudscape::study::run_scenes(
            &extra_scenes,
            scene.render.width,
            scene.render.height,
            &mut on_progress,
        );
    }
    if !a.path_spp.is_empty() {
        let mut spp = a.path_spp.clone();
        spp.sort_unstable();
        report.multiple_scattering = Some(cloudscape::study::run_multiple_scattering(
            &scene,
            &spp,
            a.path_reference_spp,
            &mut on_progress,
        ));
    }
    if let Some(paths) = a.sky_paths {
        on_progress(0, 1, "sky against the brute-force reference");
        report.sky = Some(cloudscape::sky::validation::validate_sky(
            scene.sky.haze,
            &cloudscape::sky::validation::ZENITHS_DEG,
            &cloudscape::sky::validation::DIRECTIONS_DEG,
            paths,
        ));
    }
    bar.finish_and_clear();
    write_outputs(&a.out, &report, &frames, scene.render.exposure as f32)?;
    emit(&markdown(&report))?;
    eprintln!(
        "wrote {}/study.csv, study.md, study.json, error_vs_time.png and {} frames",
        a.out.display(),
        frames.len()
    );
    Ok(ExitCode::SUCCESS)
}
