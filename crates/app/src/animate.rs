//! `cloudscape render --frames N`: an animation written as an image sequence, an animated PNG
//! or (through ffmpeg) a video. Every file appears whole or not at all: frames and clips are
//! written beside their target and renamed over it.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};

use cloudscape::Scene;
use cloudscape::animation::Timeline;
use cloudscape::command::{Command, Facade};
use cloudscape::output::{OutputKind, save_image, save_text, tonemap_bytes};
use cloudscape::render::FrameStats;

/// Video containers written through ffmpeg.
const VIDEO_EXTENSIONS: [&str; 4] = ["mp4", "mov", "mkv", "webm"];

/// Where an animation goes.
#[derive(Debug, PartialEq)]
pub enum Target {
    /// One image per frame: the path with its `%d` / `%0Nd` replaced by the frame number.
    Sequence {
        /// The text before the number.
        prefix: String,
        /// The text after it.
        suffix: String,
        /// Zero-padded width of the number (0: none).
        digits: usize,
    },
    /// An animated PNG.
    Apng(PathBuf),
    /// A video encoded by ffmpeg.
    Video(PathBuf),
}

/// The frame-number field of a pattern: `(start, end, digits)` of its single `%d` or `%0Nd`.
fn number_field(s: &str) -> anyhow::Result<Option<(usize, usize, usize)>> {
    let mut found = None;
    let bytes = s.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let mut j = i + 1;
            while j < bytes.len() && bytes[j].is_ascii_digit() {
                j += 1;
            }
            if j < bytes.len() && bytes[j] == b'd' {
                if found.is_some() {
                    bail!("--out {s}: more than one frame number (%d) in the pattern");
                }
                let digits = if j > i + 1 {
                    s[i + 1..j].parse::<usize>().unwrap_or(0).min(10)
                } else {
                    0
                };
                found = Some((i, j + 1, digits));
                i = j;
            }
        }
        i += 1;
    }
    Ok(found)
}

impl Target {
    /// The target `out` names for an animation.
    pub fn parse(out: &Path) -> anyhow::Result<Target> {
        let text = out.to_string_lossy().into_owned();
        let ext = out
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        if ext == "apng" {
            return Ok(Target::Apng(out.to_path_buf()));
        }
        if VIDEO_EXTENSIONS.contains(&ext.as_str()) {
            return Ok(Target::Video(out.to_path_buf()));
        }
        if OutputKind::from_path(out).is_none() {
            bail!(
                "--out {text}: unknown animation type: use a frame pattern (f_%04d.png, \
                 f_%04d.exr), .apng, or a video ({})",
                VIDEO_EXTENSIONS.map(|e| format!(".{e}")).join(", ")
            );
        }
        match number_field(&text)? {
            Some((start, end, digits)) => Ok(Target::Sequence {
                prefix: text[..start].to_string(),
                suffix: text[end..].to_string(),
                digits,
            }),
            None => bail!(
                "--out {text}: an animation of images needs the frame number in the name, \
                 e.g. frames/f_%04d.png (or write a .apng or a video)"
            ),
        }
    }

    /// The file of frame `k` of a sequence.
    pub fn frame_path(&self, k: u32) -> Option<PathBuf> {
        match self {
            Target::Sequence {
                prefix,
                suffix,
                digits,
            } => Some(PathBuf::from(format!("{prefix}{k:0digits$}{suffix}"))),
            _ => None,
        }
    }

    /// Whether a path given to a still render holds a frame pattern (it then needs
    /// `--frames`).
    pub fn is_pattern(out: &Path) -> bool {
        matches!(number_field(&out.to_string_lossy()), Ok(Some(_)) | Err(_))
    }
}

/// What the run does besides rendering.
pub struct Options<'a> {
    /// Keep the frames of a sequence that are already on disk.
    pub resume: bool,
    /// Write every rendered frame's statistics here (JSON).
    pub stats: Option<PathBuf>,
    /// Called after each frame with the frames done so far (rendered or kept).
    pub progress: &'a mut dyn FnMut(u32),
    /// Set from elsewhere to stop after the current frame; nothing of a clip is written, the
    /// frames of a sequence written so far stay.
    pub cancel: Option<&'a AtomicBool>,
}

/// What a finished run did.
#[derive(Debug)]
pub struct Summary {
    /// Frames rendered.
    pub rendered: u32,
    /// Frames of a sequence kept from an earlier run (`--resume`).
    pub kept: u32,
    /// Median time of a rendered frame, setup included (ms).
    pub frame_ms_median: f64,
    /// Wall time of the whole run (s).
    pub seconds: f64,
}

/// The run was cancelled.
#[derive(Debug, thiserror::Error)]
#[error("the animation was cancelled after {0} frames")]
pub struct Cancelled(pub u32);

/// The first directory of `PATH` holding an executable `name`.
fn find_on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// A temporary file beside `target` with its extension, renamed over it by `persist`.
fn temp_beside(target: &Path) -> anyhow::Result<tempfile::NamedTempFile> {
    let dir = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let ext = target
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    tempfile::Builder::new()
        .prefix(".cloudscape-")
        .suffix(&ext)
        .tempfile_in(dir)
        .with_context(|| format!("cannot create a temporary file in {}", dir.display()))
}

/// Renames the finished temporary file over `out`, with `out`'s permissions if it exists and
/// the usual `rw-r--r--` otherwise (a temporary file is private to its owner).
fn persist(file: tempfile::NamedTempFile, out: &Path) -> anyhow::Result<()> {
    file.as_file().sync_all()?;
    let perms = std::fs::metadata(out).map(|m| m.permissions()).ok();
    #[cfg(unix)]
    let perms = perms.or_else(|| {
        use std::os::unix::fs::PermissionsExt;
        Some(std::fs::Permissions::from_mode(0o644))
    });
    if let Some(perms) = perms {
        let _ = std::fs::set_permissions(file.path(), perms);
    }
    file.persist(out)
        .with_context(|| format!("cannot replace {}", out.display()))?;
    Ok(())
}

/// The delay of one frame as a PNG fraction of a second.
fn frame_delay(fps: f64) -> (u16, u16) {
    for scale in [1000.0f64, 100.0, 10.0, 1.0] {
        let den = (fps * scale).round();
        if den <= f64::from(u16::MAX) && den >= 1.0 {
            return (scale as u16, den as u16);
        }
    }
    (1, u16::MAX)
}

/// The frame sink of one target.
enum Sink {
    Sequence,
    Apng {
        file: tempfile::NamedTempFile,
        writer: png::Writer<std::io::BufWriter<std::fs::File>>,
    },
    Video {
        file: tempfile::NamedTempFile,
        child: std::process::Child,
    },
}

/// Renders the animation of `base` along `timeline` into `target`.
pub fn render(
    base: &Scene,
    timeline: Timeline,
    target: &Target,
    opts: Options,
) -> anyhow::Result<Summary> {
    let (width, height) = (base.render.width, base.render.height);
    let exposure = base.render.exposure as f32;
    // Refuse what cannot work before any frame is rendered.
    let ffmpeg = match target {
        Target::Video(out) => Some(find_on_path("ffmpeg").with_context(|| {
            format!(
                "--out {}: writing a video needs ffmpeg on PATH, and there is none; install it \
                 (apt-get install ffmpeg) or write frames (f_%04d.png) or a .apng",
                out.display()
            )
        })?),
        _ => None,
    };
    match target {
        Target::Sequence { .. } => {
            let first = target.frame_path(0).unwrap_or_default();
            if let Some(dir) = first.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("cannot create the directory {}", dir.display()))?;
            }
        }
        Target::Apng(p) | Target::Video(p) => crate::cli::check_output_path(p, "--out")?,
    }
    let mut sink = match target {
        Target::Sequence { .. } => Sink::Sequence,
        Target::Apng(out) => {
            let file = temp_beside(out)?;
            let w = std::io::BufWriter::new(file.reopen()?);
            let mut encoder = png::Encoder::new(w, width, height);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            encoder.set_animated(timeline.frames, 0)?;
            let (num, den) = frame_delay(timeline.fps);
            encoder.set_frame_delay(num, den)?;
            let writer = encoder.write_header()?;
            Sink::Apng { file, writer }
        }
        Target::Video(out) => {
            let file = temp_beside(out)?;
            let child = std::process::Command::new(ffmpeg.unwrap_or_default())
                .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo"])
                .args(["-pix_fmt", "rgb24", "-s", &format!("{width}x{height}")])
                .args(["-r", &timeline.fps.to_string(), "-i", "-"])
                // yuv420p (what players expect) needs even sides.
                .args([
                    "-vf",
                    "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                    "-pix_fmt",
                    "yuv420p",
                ])
                .arg(file.path())
                .stdin(std::process::Stdio::piped())
                .spawn()
                .context("cannot start ffmpeg")?;
            Sink::Video { file, child }
        }
    };
    let start = Instant::now();
    let mut facade = Facade::new(base.clone());
    let mut stats: Vec<(u32, FrameStats)> = Vec::new();
    let mut skipped = 0u32;
    for k in 0..timeline.frames {
        if let (Sink::Sequence, true) = (&sink, opts.resume)
            && target.frame_path(k).is_some_and(|p| p.is_file())
        {
            skipped += 1;
            (opts.progress)(k + 1);
            continue;
        }
        if opts.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            // Dropping the sink removes a clip's temporary file (and ends ffmpeg's input).
            if let Sink::Video { mut child, .. } = sink {
                let _ = child.kill();
                let _ = child.wait();
            }
            return Err(Cancelled(k).into());
        }
        facade.execute(Command::LoadScene(Box::new(timeline.scene_at(base, k))))?;
        let frame = facade.render();
        match &mut sink {
            Sink::Sequence => {
                let path = target.frame_path(k).unwrap_or_default();
                let scene = facade.scene();
                match (
                    OutputKind::from_path(&path),
                    facade.renderer().frame_layers(&facade.scene()),
                ) {
                    (Some(OutputKind::Exr), Some(layers)) => cloudscape::output::save_exr_layers(
                        &path,
                        frame.width,
                        frame.height,
                        &frame.radiance,
                        &layers,
                        &scene,
                    )?,
                    _ => save_image(
                        &path,
                        frame.width,
                        frame.height,
                        &frame.radiance,
                        exposure,
                        Some(&scene),
                    )?,
                }
            }
            Sink::Apng { writer, .. } => {
                writer
                    .write_image_data(&tonemap_bytes(&frame.radiance, exposure))
                    .context("cannot encode the animated PNG")?;
            }
            Sink::Video { child, .. } => {
                let stdin = child.stdin.as_mut().context("ffmpeg has no input")?;
                stdin
                    .write_all(&tonemap_bytes(&frame.radiance, exposure))
                    .context("ffmpeg stopped reading frames")?;
            }
        }
        stats.push((k, frame.stats));
        (opts.progress)(k + 1);
    }
    match sink {
        Sink::Sequence => {}
        Sink::Apng { file, writer } => {
            writer.finish().context("cannot finish the animated PNG")?;
            if let Target::Apng(out) = target {
                persist(file, out)?;
            }
        }
        Sink::Video { file, mut child } => {
            drop(child.stdin.take());
            let status = child.wait().context("ffmpeg did not finish")?;
            if !status.success() {
                bail!("ffmpeg failed ({status}); nothing was written");
            }
            if let Target::Video(out) = target {
                persist(file, out)?;
            }
        }
    }
    let mut ms: Vec<f64> = stats.iter().map(|(_, s)| s.total_ms + s.setup_ms).collect();
    ms.sort_by(f64::total_cmp);
    let median = ms.get(ms.len() / 2).copied().unwrap_or(0.0);
    if let Some(path) = &opts.stats {
        let frames: Vec<serde_json::Value> = stats
            .iter()
            .map(|(k, s)| {
                let mut v = serde_json::to_value(s).unwrap_or_default();
                if let Some(o) = v.as_object_mut() {
                    o.insert("frame".into(), (*k).into());
                }
                v
            })
            .collect();
        let json = serde_json::json!({
            "frames_rendered": stats.len(),
            "frames_skipped": skipped,
            "frame_ms_median": median,
            "frames": frames,
        });
        save_text(path, &(serde_json::to_string_pretty(&json)? + "\n"))?;
    }
    Ok(Summary {
        rendered: stats.len() as u32,
        kept: skipped,
        frame_ms_median: median,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The target's files, for messages: the clip, or the first frame's name and an ellipsis.
pub fn describe(target: &Target) -> String {
    match target {
        Target::Sequence { .. } => {
            format!("{} …", target.frame_path(0).unwrap_or_default().display())
        }
        Target::Apng(p) | Target::Video(p) => p.display().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_parse_from_the_path() {
        let t = Target::parse(Path::new("out/f_%04d.png")).unwrap();
        assert_eq!(t.frame_path(7), Some(PathBuf::from("out/f_0007.png")));
        let t = Target::parse(Path::new("f%d.exr")).unwrap();
        assert_eq!(t.frame_path(12), Some(PathBuf::from("f12.exr")));
        assert_eq!(
            Target::parse(Path::new("clip.apng")).unwrap(),
            Target::Apng("clip.apng".into())
        );
        assert_eq!(
            Target::parse(Path::new("clip.MP4")).unwrap(),
            Target::Video("clip.MP4".into())
        );
        for bad in ["still.png", "f_%d_%d.png", "clip.gif"] {
            assert!(Target::parse(Path::new(bad)).is_err(), "{bad}");
        }
        assert!(Target::is_pattern(Path::new("a/f_%03d.png")));
        assert!(!Target::is_pattern(Path::new("a/f_100%.png")));
    }

    #[test]
    fn frame_delays_are_exact_fractions() {
        assert_eq!(frame_delay(24.0), (1000, 24000));
        assert_eq!(frame_delay(29.97), (1000, 29970));
        assert_eq!(frame_delay(1000.0), (10, 10000));
        let (n, d) = frame_delay(0.5);
        assert!((f64::from(n) / f64::from(d) - 2.0).abs() < 1e-9);
    }
}
