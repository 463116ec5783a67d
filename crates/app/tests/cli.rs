//! The command-line contract: outputs, overrides, errors and exit codes.

use std::path::Path;
use std::process::{Command, Output};

fn cloudscape(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cloudscape"))
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .expect("run cloudscape")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Small, quick renders of the default scene.
const SMALL: [&str; 4] = ["--width", "64", "--height", "48"];

#[test]
fn render_png_and_exr_of_requested_size() {
    let dir = tempfile::tempdir().unwrap();
    for ext in ["png", "exr"] {
        let out = dir.path().join(format!("x.{ext}"));
        let o = cloudscape(&[&["render", "--out", out.to_str().unwrap()][..], &SMALL].concat());
        assert!(o.status.success(), "{}", stderr(&o));
        let img = image::open(&out).unwrap();
        assert_eq!((img.width(), img.height()), (64, 48));
    }
    // EXR holds linear radiance: finite, non-negative, not all zero.
    let exr = image::open(dir.path().join("x.exr")).unwrap().into_rgb32f();
    assert!(
        exr.pixels()
            .all(|p| p.0.iter().all(|c| c.is_finite() && *c >= 0.0))
    );
    assert!(exr.pixels().any(|p| p.0[1] > 0.01));
}

#[test]
fn width_height_flags_win_over_set_and_scene() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(&scene, "[render]\nwidth = 20\nheight = 10\n").unwrap();
    let out = dir.path().join("x.png");
    let o = cloudscape(&[
        "render",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--set",
        "render.width=30",
        "--width",
        "40",
        "--height",
        "8",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&out).unwrap();
    assert_eq!((img.width(), img.height()), (40, 8));
    // Without the flags, --set wins over the file.
    let o = cloudscape(&[
        "render",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--set",
        "render.width=30",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(image::open(&out).unwrap().width(), 30);
}

#[test]
fn stats_json_has_the_contract_keys_and_set_takes_effect() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let stats = dir.path().join("s.json");
    // Renders the small scene with `args` added and reads its `--stats` JSON.
    let render_stats = |args: &[&str]| -> serde_json::Value {
        let o = cloudscape(
            &[
                &[
                    "render",
                    "--out",
                    out.to_str().unwrap(),
                    "--stats",
                    stats.to_str().unwrap(),
                ][..],
                args,
                &SMALL,
            ]
            .concat(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap()
    };
    let v = render_stats(&["--set", "clouds.enabled=false"]);
    for key in [
        "total_ms",
        "setup_ms",
        "terrain_ms",
        "clouds_ms",
        "view_rays",
        "density_samples",
        "light_samples",
        "triangles_drawn",
        "threads",
    ] {
        assert!(v[key].is_number(), "{key} missing: {v}");
    }
    assert_eq!(v["threads"], 2);
    assert_eq!(v["view_rays"], 0, "clouds disabled by --set");
    assert_eq!(v["density_samples"], 0);
    assert!(v["triangles_drawn"].as_u64().unwrap() > 0);
    // The air: its table built this frame, named as pass and cache; none without it.
    let names = |v: &serde_json::Value, field: &str| -> Vec<String> {
        v[field]
            .as_array()
            .into_iter()
            .flatten()
            .map(|x| match x {
                serde_json::Value::Array(pair) => pair[0].as_str().unwrap_or("").to_owned(),
                other => other.as_str().unwrap_or("").to_owned(),
            })
            .collect()
    };
    assert!(v["aerial_ms"].as_f64().is_some_and(|ms| ms >= 0.0), "{v}");
    assert!(names(&v, "passes_run").contains(&"aerial_perspective".to_owned()));
    assert!(names(&v, "caches").contains(&"aerial_perspective".to_owned()));
    let v = render_stats(&["--set", "sky.aerial_perspective=false"]);
    assert!(!names(&v, "passes_run").contains(&"aerial_perspective".to_owned()));
    assert!(!names(&v, "caches").contains(&"aerial_perspective".to_owned()));
    // The terrain to the horizon (the default scene's) reports its levels and their error
    // bound; the patch none.
    let v = render_stats(&["--set", "terrain.lod=false"]);
    assert!(
        v["terrain_error_px"].is_null() && v["terrain_levels"].is_null(),
        "{v}"
    );
    let v = render_stats(&[]);
    assert!(
        v["terrain_error_px"]
            .as_f64()
            .is_some_and(|px| px > 0.0 && px <= 1.0),
        "{v}"
    );
    let levels = v["terrain_levels"].as_array().expect("terrain_levels");
    assert!(
        levels.len() == 2 && levels[0].as_u64() <= levels[1].as_u64(),
        "{v}"
    );
    // --threads wins over RAYON_NUM_THREADS.
    let v = render_stats(&["--threads", "1"]);
    assert_eq!(v["threads"], 1);
}

fn assert_refused(args: &[&str], must_contain: &[&str]) {
    let o = cloudscape(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{err}"
    );
    for m in must_contain {
        assert!(err.contains(m), "{args:?}: `{m}` not in: {err}");
    }
}

#[test]
fn bad_scene_files_exit_2_naming_the_key_and_position() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let o = out.to_str().unwrap();
    let cases: &[(&str, &[&str])] = &[
        (
            "[clouds]\ndensity = -1\n",
            &["clouds.density", "-1", "[0, 10]", ":2:11"],
        ),
        (
            "[clouds]\ndensty = 0.1\n",
            &["clouds.densty", "clouds.density", ":2:1"],
        ),
        (
            "[sun]\nzenith_deg = \"high\"\n",
            &["sun.zenith_deg", "wrong type"],
        ),
        ("[clouds]\nphase_g = 1.0\n", &["clouds.phase_g", "(-1, 1)"]),
        ("[render]\nwidth = 0\n", &["render.width", "[1, 16384]"]),
        ("[render\n", &["syntax", ":1:"]),
        (
            "[sky]\nmodel = \"purple\"\n",
            &["sky.model", "atmosphere", "black"],
        ),
        ("[clouds]\ndensity = nan\n", &["clouds.density", "nan"]),
    ];
    for (text, needles) in cases {
        let scene = dir.path().join("bad.toml");
        std::fs::write(&scene, text).unwrap();
        let mut needles = needles.to_vec();
        let name = scene.to_str().unwrap().to_string();
        needles.push(&name);
        assert_refused(
            &["render", "--scene", scene.to_str().unwrap(), "--out", o],
            &needles,
        );
    }
    assert_refused(
        &["render", "--scene", "/nonexistent/x.toml", "--out", o],
        &["/nonexistent/x.toml"],
    );
    std::fs::write(dir.path().join("bin.toml"), [0u8, 159, 146, 150]).unwrap();
    assert_refused(
        &[
            "render",
            "--scene",
            dir.path().join("bin.toml").to_str().unwrap(),
            "--out",
            o,
        ],
        &["binary"],
    );
}

#[test]
fn bad_set_values_exit_2_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let o = out.to_str().unwrap();
    assert_refused(
        &["render", "--out", o, "--set", "clouds.density=abc"],
        &["clouds.density", "abc"],
    );
    assert_refused(
        &["render", "--out", o, "--set", "clouds.coverage=2"],
        &["clouds.coverage", "[0, 1]"],
    );
    assert_refused(
        &["render", "--out", o, "--set", "clouds.covrage=0.5"],
        &["clouds.covrage", "clouds.coverage"],
    );
    assert_refused(
        &["render", "--out", o, "--set", "render.integrator=magic"],
        &["render.integrator", "seed", "reference", "fast"],
    );
    assert_refused(
        &["render", "--out", o, "--set", "camera.pivot=[1,2]"],
        &["camera.pivot"],
    );
    assert_refused(&["render", "--out", o, "--width", "0"], &["render.width"]);
    assert_refused(&["render", "--out", "/tmp/x.jpg"], &["png", "exr"]);
    assert_refused(
        &["render", "--out", "/nonexistent-dir/x.png"],
        &["does not exist"],
    );
    assert!(!Path::new(o).exists(), "a refused render wrote its output");
}

#[test]
fn refused_render_keeps_an_existing_output_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("keep.png");
    std::fs::write(&out, b"precious").unwrap();
    assert_refused(
        &[
            "render",
            "--out",
            out.to_str().unwrap(),
            "--set",
            "sun.zenith_deg=200",
        ],
        &["sun.zenith_deg"],
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"precious");
}

#[test]
fn help_for_every_subcommand_and_scene_dump_round_trips() {
    for sub in [
        &["--help"][..],
        &["render", "--help"],
        &["keys", "--help"],
        &["scene", "--help"],
    ] {
        let o = cloudscape(sub);
        assert!(o.status.success());
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"));
    }
    let o = cloudscape(&["scene", "--set", "clouds.density=0.07"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    let s = cloudscape::scene::parse_scene(&text, "dump").unwrap();
    assert_eq!(s.clouds.density, 0.07);
}

/// The README documents every scene key with its current default (the table is generated by
/// `cloudscape keys`).
#[test]
fn readme_documents_every_scene_key() {
    let readme = include_str!("../../../README.md");
    let o = cloudscape(&["keys"]);
    let table = String::from_utf8(o.stdout).unwrap();
    for line in table.lines().skip(2) {
        assert!(
            readme.contains(line),
            "README is missing or out of date for: {line}"
        );
    }
    for p in cloudscape::scene::params::params() {
        assert!(readme.contains(&format!("`{}`", p.key)), "{}", p.key);
    }
}

#[test]
fn empty_huge_and_oversized_inputs_are_refused_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let o = out.to_str().unwrap();
    let empty = dir.path().join("empty.toml");
    std::fs::write(&empty, "").unwrap();
    assert_refused(
        &["render", "--scene", empty.to_str().unwrap(), "--out", o],
        &["empty.toml", "empty"],
    );
    // A 1 GB (sparse) file is refused from its size, without reading it.
    let huge = dir.path().join("huge.toml");
    std::fs::File::create(&huge)
        .unwrap()
        .set_len(1 << 30)
        .unwrap();
    assert_refused(
        &["render", "--scene", huge.to_str().unwrap(), "--out", o],
        &["huge.toml", "1073741824 bytes", "limit"],
    );
    // Within the key ranges but beyond the memory limit.
    assert_refused(
        &[
            "render", "--out", o, "--width", "16384", "--height", "16384",
        ],
        &["render.width", "GiB", "limit"],
    );
    assert_refused(&["bench", "--frames", "0"], &["--frames", "[1, 100000]"]);
    assert!(!out.exists());
}

#[test]
fn bench_writes_the_contract_keys() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let o = cloudscape(&[
        "bench",
        "--width",
        "48",
        "--height",
        "36",
        "--frames",
        "4",
        "--runs",
        "1",
        "--checks",
        "2",
        "--no-scaling",
        "--no-skips",
        "--animation-frames",
        "3",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("seed 240/8") && stdout.contains("Interactive orbit"));
    assert!(
        stdout.contains("## Animation: 3 frames at 24 fps"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let keys = [
        "seed_ms",
        "default_ms",
        "seed_error",
        "default_error",
        "speedup",
        "frame_ms_median",
        "frame_ms_p95",
        "frame_terrain_ms_median",
        "frame_error_mean",
        "frame_error_max",
        "seed_cloud_error",
        "default_cloud_error",
        "frame_cloud_error_mean",
        "frame_cloud_error_max",
        "animation_frame_ms_median",
        "aa_error",
        "aa_cost",
    ];
    for key in keys {
        let x = v[key].as_f64().unwrap_or(f64::NAN);
        assert!(x.is_finite() && x >= 0.0, "{key} = {}", v[key]);
    }
    // The sections: the default scene reaches the horizon, so `horizon` repeats the top
    // level; the `patch` preset is measured with the same keys (no animation in a section);
    // the budgets come from both.
    assert_eq!(v["horizon"]["repeats_top_level"], true);
    assert_eq!(v["horizon"]["default_ms"], v["default_ms"]);
    let p = &v["patch"];
    for key in keys.iter().filter(|k| **k != "animation_frame_ms_median") {
        let x = p[key].as_f64().unwrap_or(f64::NAN);
        assert!(x.is_finite() && x >= 0.0, "patch.{key} = {}", p[key]);
    }
    assert!(p.get("repeats_top_level").is_none() && p["patch"].is_null());
    // The default scene's still frames and orbit include the far clouds; the patch has none.
    assert!(
        v["still"][1]["horizon_ms"]["median"].as_f64() > Some(0.0),
        "{v}"
    );
    assert!(v["interactive"]["pass_ms"]["far_clouds"].as_f64() > Some(0.0));
    assert!(p["still"][1]["horizon_ms"]["median"].as_f64() < Some(0.01));
    let b = &v["budgets"];
    for key in [
        "horizon_over_patch_frame",
        "horizon_terrain_ms",
        "horizon_preview_terrain_ms",
        "horizon_orbit_ms_median",
        "horizon_orbit_ms_p95",
    ] {
        assert!(
            b[key].as_f64().is_some_and(|x| x > 0.0),
            "budgets.{key}: {b}"
        );
    }
    assert!(
        stdout.contains("The landscape's budgets") && stdout.contains("## Section `patch`"),
        "{stdout}"
    );
    // Anti-aliasing brings the frame closer to the box-filtered one.
    let aa = &v["antialias"];
    assert!(aa["aa_error"].as_f64() < aa["no_aa_error"].as_f64(), "{aa}");
    assert!(aa["edge_pixels"].as_u64().is_some_and(|n| n > 0), "{aa}");
    assert!(stdout.contains("## Anti-aliasing"), "{stdout}");
    // The design's method is less accurate than the default at these settings.
    assert!(v["seed_error"].as_f64() > v["default_error"].as_f64());
    // The frame's error dilutes the clouds' error with sky and terrain pixels.
    assert!(v["default_cloud_error"].as_f64() > v["default_error"].as_f64());
    assert_eq!(
        v["interactive"]["cloud_errors"].as_array().map(Vec::len),
        Some(2)
    );
    let a = &v["animation"];
    assert_eq!(a["frames"], 3);
    for key in ["first_frame_ms", "total_ms"] {
        assert!(a[key].as_f64().is_some_and(|x| x > 0.0), "{key}: {a}");
    }
    assert!(
        a["alone_frame_ms"]["median"]
            .as_f64()
            .is_some_and(|x| x > 0.0),
        "{a}"
    );
    assert_eq!(v["interactive"]["checks"].as_array().map(Vec::len), Some(2));
    // The orbit's per-pass medians add up to no more than its median frame.
    let p = &v["interactive"]["pass_ms"];
    let passes: f64 = [
        "setup",
        "light",
        "terrain",
        "sky",
        "clouds",
        "far_clouds",
        "tonemap",
    ]
    .iter()
    .map(|k| p[*k].as_f64().unwrap_or(f64::NAN))
    .sum();
    assert!(passes > 0.0 && passes <= 1.5 * v["frame_ms_median"].as_f64().unwrap_or(0.0));
    assert!(stdout.contains("median pass times per frame"));
}

#[test]
fn export_volume_writes_a_mitsuba_grid_that_renders_like_the_scene() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let o = cloudscape(&[
        "export-volume",
        "--out",
        out.to_str().unwrap(),
        "--res",
        "16",
        "--width",
        "40",
        "--height",
        "30",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let vol = std::fs::read(out.join("density.vol")).unwrap();
    assert_eq!(vol.len(), 48 + 4 * 16 * 16 * 16);
    assert_eq!(&vol[..4], b"VOL\x03");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    for key in [
        "origin",
        "target",
        "up",
        "fov_y_deg",
        "width",
        "height",
        "sun_dir_to_light",
        "sun_irradiance",
        "albedo",
        "g",
        "background",
        "sigma_t_scale",
    ] {
        assert!(!v[key].is_null(), "scene.json lacks {key}");
    }
    assert_eq!(v["width"], 40);
    assert_eq!(v["sigma_t_scale"], 1.0);
    // The grid renders (a scene file with a relative path resolves it beside the file).
    let scene = dir.path().join("grid.toml");
    std::fs::write(
        &scene,
        "[clouds]\nshape = \"grid\"\ngrid = \"exp/density.vol\"\n",
    )
    .unwrap();
    let png = dir.path().join("g.png");
    let stats = dir.path().join("g.json");
    let o = cloudscape(&[
        "render",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--width",
        "40",
        "--height",
        "30",
        "--stats",
        stats.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert!(s["view_rays"].as_u64().unwrap_or(0) > 0);
    // Bad grids: a one-line error naming the key and the file, exit 2.
    let bad = dir.path().join("bad.vol");
    std::fs::write(&bad, &vol[..100]).unwrap();
    let o = png.to_str().unwrap();
    for (value, needles) in [
        (
            bad.to_str().unwrap().to_string(),
            &["clouds.grid", "bad.vol", "truncated"][..],
        ),
        (
            "/nonexistent/x.vol".to_string(),
            &["clouds.grid", "/nonexistent/x.vol"][..],
        ),
        ("grid.toml".to_string(), &["clouds.grid", ".vol"][..]),
    ] {
        assert_refused(
            &[
                "render",
                "--out",
                o,
                "--set",
                "clouds.shape=grid",
                "--set",
                &format!("clouds.grid=\"{value}\""),
            ],
            needles,
        );
    }
    assert_refused(
        &[
            "export-volume",
            "--out",
            out.to_str().unwrap(),
            "--res",
            "0",
        ],
        &["--res", "[1, 512]"],
    );
}

#[test]
fn study_writes_csv_markdown_plot_and_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let o = cloudscape(&[
        "study",
        "--out",
        out.to_str().unwrap(),
        "--width",
        "24",
        "--height",
        "18",
        "--repeats",
        "1",
        "--path-spp",
        "1,4",
        "--path-reference-spp",
        "64",
        "--scenes",
        "overcast,towering",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The multiple-scattering view: its table, its plot and its JSON.
    let md = std::fs::read_to_string(out.join("study.md")).unwrap();
    assert!(md.contains("## Multiple scattering"), "{md}");
    assert!(out.join("multiple_scattering.png").exists());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    let ms = &json["multiple_scattering"];
    assert_eq!(ms["path"].as_array().map(Vec::len), Some(2));
    assert!(
        ms["default_cloud_rel_rmse"]
            .as_f64()
            .is_some_and(|e| e > 0.0)
    );
    // The per-scene single-scattering table, one row per scene, and its worst case.
    assert!(
        md.contains("## Single scattering per scene") && md.contains("worst: "),
        "{md}"
    );
    let scenes = json["scenes"].as_array().unwrap();
    assert_eq!(scenes.len(), 2);
    assert!(
        scenes
            .iter()
            .all(|r| r["cloud_rel_rmse"].as_f64().is_some_and(|e| e > 0.0))
    );
    // An unknown name is refused at once, naming what is allowed.
    let bad = cloudscape(&[
        "study",
        "--out",
        out.to_str().unwrap(),
        "--scenes",
        "cumulus",
    ]);
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains("overcast, sunset, towering, alpine"),
        "{}",
        stderr(&bad)
    );
    let csv = std::fs::read_to_string(out.join("study.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("integrator,view_steps,light_steps,ms,rel_rmse,psnr"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 26, "{csv}");
    assert!(
        rows.iter()
            .any(|r| r[0] == "seed" && r[1] == "240" && r[2] == "8")
    );
    assert!(rows.iter().any(|r| r[0] == "fast" && r[1] == "64"));
    for r in &rows {
        let err: f64 = r[4].parse().unwrap();
        assert!(err.is_finite() && err >= 0.0, "{r:?}");
    }
    // The design's method converges: 300 steps beat 20 steps.
    let err_at = |steps: &str| -> f64 {
        rows.iter()
            .find(|r| r[0] == "seed" && r[1] == steps && r[2] == "8")
            .map(|r| r[4].parse().unwrap())
            .unwrap()
    };
    assert!(err_at("300") < err_at("20"));
    let md = std::fs::read_to_string(out.join("study.md")).unwrap();
    assert!(md.contains("observed order") && md.contains("Pareto"));
    for png in [
        "error_vs_time.png",
        "reference.png",
        "seed_240_8.png",
        "fast_64_8.png",
    ] {
        let img = image::open(out.join(png)).unwrap();
        assert!(img.width() > 0, "{png}");
    }
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
}

/// Killing a study half-way leaves no output at all: every file is written at the end, each
/// to a temporary file renamed into place.
#[test]
fn interrupted_study_leaves_no_half_written_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_cloudscape"))
        .args([
            "study",
            "--out",
            out.to_str().unwrap(),
            "--width",
            "64",
            "--height",
            "48",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    child.kill().unwrap();
    child.wait().unwrap();
    let left: Vec<String> = std::fs::read_dir(&out)
        .map(|d| {
            d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    assert!(left.is_empty(), "files left by a killed study: {left:?}");
}

/// `compare` reports the frame's error and the error over the reference's cloud pixels,
/// which the sky and terrain do not dilute; `--clear` names the cloudless frame.
#[test]
fn compare_reports_frame_and_cloud_pixel_errors() {
    let dir = tempfile::tempdir().unwrap();
    let file = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let render = |out: &str, extra: &[&str]| {
        let o = cloudscape(&[&["render", "--out", out][..], &SMALL, extra].concat());
        assert!(o.status.success(), "{}", stderr(&o));
    };
    render(&file("fast.exr"), &["--set", "render.view_steps=8"]);
    render(&file("ref.exr"), &["--set", "render.integrator=reference"]);
    render(&file("clear.exr"), &["--set", "clouds.enabled=false"]);
    let o = cloudscape(&[
        "compare",
        &file("fast.exr"),
        &file("ref.exr"),
        "--clear",
        &file("clear.exr"),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (frame, clouds) = (
        v["rel_rmse"].as_f64().unwrap(),
        v["cloud_rel_rmse"].as_f64().unwrap(),
    );
    let pixels = v["cloud_pixels"].as_u64().unwrap();
    assert!(pixels > 0 && pixels < 64 * 48, "{v}");
    assert!(clouds > frame && frame > 0.0, "{v}");
    // A frame of another size is refused, naming both.
    let small = file("small.exr");
    let o = cloudscape(&["render", "--out", &small, "--width", "32", "--height", "48"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cloudscape(&[
        "compare",
        &file("fast.exr"),
        &file("ref.exr"),
        "--clear",
        &file("small.exr"),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("small.exr"), "{}", stderr(&o));
}

/// `render` with the path tracer writes the sampling statistics.
#[test]
fn path_render_reports_samples_and_noise() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.png");
    let stats = dir.path().join("p.json");
    let o = cloudscape(
        &[
            &[
                "render",
                "--out",
                out.to_str().unwrap(),
                "--stats",
                stats.to_str().unwrap(),
                "--set",
                "render.integrator=path",
                "--set",
                "render.spp=4",
            ][..],
            &SMALL,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("4 spp, noise ±"), "{}", stderr(&o));
    assert!(stderr(&o).contains("of the mean"), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(v["spp"], 4);
    assert_eq!(v["paths"], 4 * 64 * 48);
    assert!(v["mean_path_vertices"].as_f64().unwrap() > 0.0);
    let noise = v["noise_rel"].as_f64().unwrap();
    assert!(noise > 0.0 && noise < 0.2, "{noise}");
    // Out-of-range keys are refused with the allowed range.
    let o = cloudscape(
        &[
            &[
                "render",
                "--out",
                out.to_str().unwrap(),
                "--set",
                "render.spp=0",
            ][..],
            &SMALL,
        ]
        .concat(),
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("render.spp"), "{}", stderr(&o));
}

/// The RGB8 pixels of every frame of an animated PNG, and its frame delay.
fn apng_frames(path: &Path) -> (Vec<Vec<u8>>, (u16, u16)) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let n = reader.info().animation_control().unwrap().num_frames;
    let mut frames = Vec::new();
    let mut delay = (0, 0);
    for _ in 0..n {
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        if let Some(fc) = reader.info().frame_control() {
            delay = (fc.delay_num, fc.delay_den);
        }
        frames.push(buf);
    }
    (frames, delay)
}

#[test]
fn animation_frames_are_the_scene_at_their_time_and_resume_keeps_what_exists() {
    let dir = tempfile::tempdir().unwrap();
    let pattern = dir.path().join("frames/f_%03d.png");
    let pattern_text = pattern.to_str().unwrap();
    let args = |extra: &'static [&'static str]| -> Vec<&str> {
        [
            &[
                "render",
                "-o",
                pattern_text,
                "--frames",
                "4",
                "--fps",
                "2",
                "--start-time",
                "10",
                "--orbit-deg-per-s",
                "20",
                "--quiet",
            ][..],
            &SMALL,
            extra,
        ]
        .concat()
    };
    let o = cloudscape(&args(&[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let frame = |k: u32| dir.path().join(format!("frames/f_{k:03}.png"));
    let pixels = |p: &Path| image::open(p).unwrap().into_rgb8().into_raw();
    for k in 0..4 {
        assert!(frame(k).is_file(), "frame {k}");
    }
    assert!(!dir.path().join("frames/f_004.png").exists());
    // Frame 3 is the still of t = 10 + 3/2 s with the camera turned by 20°/s × 1.5 s.
    let still = dir.path().join("still.png");
    let yaw = cloudscape::Scene::default().camera.yaw_deg + 30.0;
    let o = cloudscape(
        &[
            &[
                "render",
                "--out",
                still.to_str().unwrap(),
                "--set",
                "render.time=11.5",
                "--set",
                &format!("camera.yaw_deg={yaw}"),
            ][..],
            &SMALL,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(pixels(&frame(3)), pixels(&still));
    // The wind moves the clouds from frame to frame.
    assert_ne!(pixels(&frame(0)), pixels(&frame(1)));
    // --resume renders only what is missing: a frame on disk is kept as it is.
    let kept = std::fs::read(frame(0)).unwrap();
    std::fs::copy(frame(3), frame(0)).unwrap();
    std::fs::remove_file(frame(2)).unwrap();
    let o = cloudscape(&args(&["--resume"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("rendered 1 of 4 frames"),
        "{}",
        stderr(&o)
    );
    assert_eq!(pixels(&frame(0)), pixels(&frame(3)), "frame 0 was kept");
    assert!(frame(2).is_file());
    // Without --resume every frame is rendered again.
    let o = cloudscape(&args(&[]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(frame(0)).unwrap(), kept);
}

#[test]
fn animated_png_holds_every_frame_and_its_delay() {
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip.apng");
    let stats = dir.path().join("stats.json");
    let o = cloudscape(
        &[
            &[
                "render",
                "-o",
                clip.to_str().unwrap(),
                "--frames",
                "5",
                "--fps",
                "10",
                "--stats",
                stats.to_str().unwrap(),
            ][..],
            &SMALL,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let (frames, delay) = apng_frames(&clip);
    assert_eq!(frames.len(), 5);
    assert_eq!(f64::from(delay.0) / f64::from(delay.1), 0.1);
    assert!(frames.iter().all(|f| f.len() == 64 * 48 * 3));
    // Consecutive frames differ (the drift), and by little (one tenth of a second of wind).
    for pair in frames.windows(2) {
        let changed = pair[0].iter().zip(&pair[1]).filter(|(a, b)| a != b).count();
        assert!(changed > 0 && changed < pair[0].len() / 2, "{changed}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(v["frames_rendered"], 5);
    assert_eq!(v["frames"].as_array().unwrap().len(), 5);
    assert!(v["frame_ms_median"].as_f64().unwrap() > 0.0);
    // The noise textures are baked once for the whole clip.
    let rebuilt_textures = v["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| {
            f["caches"]
                .as_array()
                .unwrap()
                .iter()
                .any(|c| c[0] == "noise_textures" && c[1] == "rebuilt")
        })
        .count();
    assert_eq!(rebuilt_textures, 1, "{}", v["frames"][1]["caches"]);
}

#[test]
fn animation_targets_are_checked_before_any_frame() {
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &str, extra: &[&str], path_env: Option<&str>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_cloudscape"));
        c.args([&["render", "-o", out][..], &SMALL, extra].concat());
        if let Some(p) = path_env {
            c.env("PATH", p);
        }
        c.output().unwrap()
    };
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let empty = tempfile::tempdir().unwrap();
    let cases: [(String, &[&str], Option<&str>, &str); 6] = [
        (d("still.png"), &["--frames", "3"], None, "frame number"),
        (d("f_%04d.png"), &[], None, "add --frames"),
        (
            d("clip.gif"),
            &["--frames", "3"],
            None,
            "unknown animation type",
        ),
        (
            d("clip.mp4"),
            &["--frames", "3"],
            empty.path().to_str(),
            "needs ffmpeg on PATH",
        ),
        (
            d("clip.apng"),
            &["--frames", "3", "--resume"],
            None,
            "--resume",
        ),
        (d("f_%04d.png"), &["--frames", "0"], None, "--frames = 0"),
    ];
    for (out, extra, path_env, message) in cases {
        let o = run(&out, extra, path_env);
        assert_eq!(o.status.code(), Some(2), "{out} {extra:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(message), "{out}: {}", stderr(&o));
        assert!(
            std::fs::read_dir(dir.path()).unwrap().next().is_none(),
            "{out} wrote something"
        );
    }
    // --fps without --frames is a usage error.
    let o = run(&d("x.png"), &["--fps", "30"], None);
    assert!(!o.status.success());
}

#[test]
fn video_goes_through_ffmpeg_when_it_is_there() {
    let Some(ffmpeg) = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join("ffmpeg"))
            .find(|f| f.is_file())
    }) else {
        eprintln!("no ffmpeg on PATH: the refusal is tested above");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let clip = dir.path().join("clip.mp4");
    let o = cloudscape(
        &[
            &[
                "render",
                "-o",
                clip.to_str().unwrap(),
                "--frames",
                "6",
                "--quiet",
            ][..],
            &SMALL,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // ffprobe (shipped with ffmpeg) counts the frames.
    let probe = ffmpeg.with_file_name("ffprobe");
    let out = Command::new(probe)
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=nb_read_frames,width,height",
            "-of",
            "csv=p=0",
        ])
        .arg(&clip)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.trim(), "64,48,6", "{text}");
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(names.len(), 1, "no temporary file is left");
}

/// Runs cloudscape with `input` on its standard input.
fn cloudscape_stdin(args: &[&str], input: &[u8]) -> Output {
    use std::io::Write;
    let mut child = Command::new(env!("CARGO_BIN_EXE_cloudscape"))
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run cloudscape");
    child.stdin.take().unwrap().write_all(input).unwrap();
    child.wait_with_output().unwrap()
}

#[test]
fn scene_is_positional_in_every_command_with_scene_kept_as_an_alias() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(&scene, "[clouds]\ndensity = 0.031\n").unwrap();
    let s = scene.to_str().unwrap();
    let positional = cloudscape(&["scene", s]);
    let flag = cloudscape(&["scene", "--scene", s]);
    assert!(positional.status.success(), "{}", stderr(&positional));
    assert_eq!(positional.stdout, flag.stdout);
    assert!(String::from_utf8_lossy(&positional.stdout).contains("density = 0.031"));
    // Both at once is refused by the parser (exit 2, usage error).
    let both = cloudscape(&["scene", s, "--scene", s]);
    assert_eq!(both.status.code(), Some(2));
    // render and export-volume take it positionally too, with -o.
    let out = dir.path().join("x.png");
    let o = cloudscape(&[&["render", s, "-o", out.to_str().unwrap()][..], &SMALL].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let vol = dir.path().join("vol");
    let o = cloudscape(&[
        "export-volume",
        s,
        "-o",
        vol.to_str().unwrap(),
        "--res",
        "8",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(vol.join("density.vol").is_file());
}

#[test]
fn png_renders_carry_their_scene_and_reopen_as_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("shot.png");
    let o = cloudscape(
        &[
            &[
                "render",
                "-o",
                out.to_str().unwrap(),
                "--set",
                "sun.zenith_deg=71.5",
                "--set",
                "camera.yaw_deg=-33",
            ][..],
            &SMALL,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let expected = cloudscape(
        &[
            &[
                "scene",
                "--set",
                "sun.zenith_deg=71.5",
                "--set",
                "camera.yaw_deg=-33",
            ][..],
            &SMALL,
        ]
        .concat(),
    );
    let from_png = cloudscape(&["scene", out.to_str().unwrap()]);
    assert!(from_png.status.success(), "{}", stderr(&from_png));
    assert_eq!(
        String::from_utf8_lossy(&from_png.stdout),
        String::from_utf8_lossy(&expected.stdout)
    );
    // Rendering the PNG's scene gives the same picture, bit for bit.
    let again = dir.path().join("again.png");
    let o = cloudscape(&[
        "render",
        out.to_str().unwrap(),
        "-o",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (a, b) = (image::open(&out).unwrap(), image::open(&again).unwrap());
    assert_eq!(a.into_rgb8().into_raw(), b.into_rgb8().into_raw());
    // A PNG without a scene is refused with one line naming it (exit 2).
    let plain = dir.path().join("plain.png");
    image::RgbImage::new(4, 4).save(&plain).unwrap();
    let o = cloudscape(&["scene", plain.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("plain.png") && e.contains("without an embedded cloudscape scene"),
        "{e}"
    );
    assert_eq!(e.trim().lines().count(), 1, "{e}");
}

#[test]
fn dash_reads_the_scene_from_stdin_and_writes_the_png_to_stdout() {
    let o = cloudscape_stdin(
        &["render", "-", "-o", "-", "--width", "32", "--height", "20"],
        b"[sun]\nzenith_deg = 40\n",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::load_from_memory(&o.stdout).unwrap();
    assert_eq!((img.width(), img.height()), (32, 20));
    // The PNG on stdout carries the scene too: pipe it back in.
    let o2 = cloudscape_stdin(&["scene", "-"], &o.stdout);
    assert!(o2.status.success(), "{}", stderr(&o2));
    assert!(String::from_utf8_lossy(&o2.stdout).contains("zenith_deg = 40.0"));
    // Bad scene text on stdin names `<stdin>` and the key.
    let bad = cloudscape_stdin(&["scene", "-"], b"[clouds]\ndensty = 1\n");
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("<stdin>:2"), "{}", stderr(&bad));
}

#[test]
fn quality_presets_match_the_viewer_and_set_wins_over_them() {
    let text = |args: &[&str]| {
        let o = cloudscape(args);
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    for (name, view, light) in [
        ("low", 24, 6),
        ("medium", 32, 8),
        ("high", 128, 12),
        ("ultra", 256, 16),
    ] {
        let t = text(&["scene", "--quality", name]);
        assert!(t.contains(&format!("view_steps = {view}\n")), "{name}: {t}");
        assert!(
            t.contains(&format!("light_steps = {light}\n")),
            "{name}: {t}"
        );
    }
    let t = text(&[
        "scene",
        "--quality",
        "ultra",
        "--set",
        "render.view_steps=7",
    ]);
    assert!(t.contains("view_steps = 7\n") && t.contains("light_steps = 16\n"));
    let o = cloudscape(&["scene", "--quality", "insane"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("low"), "{}", stderr(&o));
}

#[test]
fn compare_max_rel_rmse_sets_the_exit_status() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.exr");
    let b = dir.path().join("b.exr");
    for (p, z) in [(&a, "40"), (&b, "44")] {
        let o = cloudscape(
            &[
                &["render", "-o", p.to_str().unwrap(), "--set"][..],
                &[format!("sun.zenith_deg={z}").as_str()],
                &SMALL,
            ]
            .concat(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let json = cloudscape(&["compare", a, b, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let e = v["rel_rmse"].as_f64().unwrap();
    assert!(e > 0.0);
    let loose = format!("{}", e * 1.01);
    let tight = format!("{}", e * 0.99);
    assert_eq!(
        cloudscape(&["compare", a, b, "--max-rel-rmse", &loose])
            .status
            .code(),
        Some(0)
    );
    let o = cloudscape(&["compare", a, b, "--max-rel-rmse", &tight]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("exceeds --max-rel-rmse"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        cloudscape(&["compare", a, a, "--max-rel-rmse", "0"])
            .status
            .code(),
        Some(0)
    );
    assert_eq!(
        cloudscape(&["compare", a, b, "--max-rel-rmse", "-1"])
            .status
            .code(),
        Some(2)
    );
}

#[test]
fn completions_man_page_and_version() {
    for shell in ["bash", "zsh", "fish"] {
        let o = cloudscape(&["completions", shell]);
        assert!(o.status.success(), "{shell}: {}", stderr(&o));
        let t = String::from_utf8_lossy(&o.stdout);
        assert!(
            t.contains("cloudscape") && t.contains("export-volume"),
            "{shell}"
        );
    }
    let man = cloudscape(&["man"]);
    assert!(man.status.success());
    let t = String::from_utf8_lossy(&man.stdout);
    assert!(t.starts_with(".ie") || t.contains(".TH cloudscape"), "{t}");
    assert!(t.contains("render"));
    let dir = tempfile::tempdir().unwrap();
    let o = cloudscape(&["man", "--dir", dir.path().to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("cloudscape.1").is_file());
    assert!(dir.path().join("cloudscape-render.1").is_file());
    let v = cloudscape(&["--version"]);
    let v = String::from_utf8_lossy(&v.stdout);
    assert_eq!(
        v.trim(),
        format!(
            "cloudscape {}{}",
            env!("CARGO_PKG_VERSION"),
            env!("CLOUDSCAPE_GIT_SUFFIX")
        )
    );
    // Built from a git checkout, the commit is named.
    let in_git = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .is_ok_and(|o| o.status.success());
    if in_git {
        assert!(v.contains("(git "), "{v}");
    }
}

#[test]
fn rust_log_debug_reports_each_frame() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let o = Command::new(env!("CARGO_BIN_EXE_cloudscape"))
        .args([&["render", "-o", out.to_str().unwrap()][..], &SMALL].concat())
        .env("RAYON_NUM_THREADS", "2")
        .env("RUST_LOG", "cloudscape=debug")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("frame 64×48"), "{}", stderr(&o));
    // Without RUST_LOG: no log lines, only the summary.
    let o = cloudscape(&[&["render", "-o", out.to_str().unwrap()][..], &SMALL].concat());
    assert!(!stderr(&o).contains("DEBUG"), "{}", stderr(&o));
}

/// Long jobs draw a progress bar on a terminal (`script` gives the command one), and nothing
/// when stderr is piped or with `--quiet`.
#[test]
fn progress_bars_show_on_a_terminal_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.png");
    let args = format!(
        "{} render -o {} --width 160 --height 120 --set render.integrator=reference",
        env!("CARGO_BIN_EXE_cloudscape"),
        out.display()
    );
    let Ok(tty) = Command::new("script")
        .args(["-qec", &args, "/dev/null"])
        .env("RAYON_NUM_THREADS", "2")
        .output()
    else {
        eprintln!("no `script` here: the terminal half of this test is skipped");
        return;
    };
    assert!(tty.status.success());
    let shown = String::from_utf8_lossy(&tty.stdout);
    assert!(shown.contains("% of the frame"), "{shown}");
    let quiet = Command::new("script")
        .args(["-qec", &format!("{args} --quiet"), "/dev/null"])
        .output()
        .unwrap();
    assert!(!String::from_utf8_lossy(&quiet.stdout).contains("% of the frame"));
    let piped = cloudscape(&[
        "render",
        "-o",
        out.to_str().unwrap(),
        "--width",
        "160",
        "--height",
        "120",
        "--set",
        "render.integrator=reference",
    ]);
    assert!(piped.status.success());
    assert_eq!(
        stderr(&piped).trim().lines().count(),
        1,
        "{}",
        stderr(&piped)
    );
    assert!(!stderr(&piped).contains("ETA"));
}

/// The terrain goes out as OBJ and glb with the same vertices: the glb read back by the
/// `gltf` crate, the OBJ parsed here; heights within the scene's relief, normals unit length,
/// and `--shaded` colours darker where cloud shadows fall than in the sun.
#[test]
fn export_terrain_writes_obj_and_glb_of_the_same_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("t.obj");
    let glb = dir.path().join("t.glb");
    // No rock (slopes never reach 90°), so every vertex is grass.
    let set = [
        "--set",
        "terrain.resolution=24",
        "--set",
        "terrain.rock_slope_deg=90",
    ];
    for out in [&obj, &glb] {
        let o = cloudscape(&[&["export-terrain", "-o", out.to_str().unwrap()][..], &set].concat());
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let text = std::fs::read_to_string(&obj).unwrap();
    let verts: Vec<[f32; 6]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            v.try_into().unwrap()
        })
        .collect();
    assert_eq!(verts.len(), 25 * 25);
    assert_eq!(
        text.lines().filter(|l| l.starts_with("f ")).count(),
        24 * 24 * 2
    );
    assert!(verts.iter().all(|v| (0.0..=300.0).contains(&v[1])));
    // Albedo colours: terrain.diffuse × terrain.color of the default scene.
    let want = [0.42 * 0.45, 0.62 * 0.45, 0.24 * 0.45];
    assert!(
        verts
            .iter()
            .all(|v| (0..3).all(|k| (v[3 + k] - want[k]).abs() < 1e-6))
    );
    // A sea level floods the valleys: the ground below it is flat water, the rest unchanged.
    let sea = dir.path().join("sea.obj");
    let o = cloudscape(
        &[
            &["export-terrain", "-o", sea.to_str().unwrap()][..],
            &set,
            &[
                "--set",
                "terrain.water=true",
                "--set",
                "terrain.sea_level_m=150",
            ],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let sea_text = std::fs::read_to_string(&sea).unwrap();
    let water = [0.06 * 0.45, 0.13 * 0.45, 0.2 * 0.45];
    let mut flooded = 0;
    for (l, dry) in sea_text
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .zip(&verts)
    {
        let v: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v[1], dry[1].max(150.0));
        let is_water = (0..3).all(|k| (v[3 + k] - water[k]).abs() < 1e-6);
        // Ground within the tolerance above the sea level counts as water too.
        let wet = dry[1] <= 150.0 + cloudscape::terrain::material::WATER_TOLERANCE_M;
        assert_eq!(is_water, wet, "{v:?}");
        flooded += usize::from(is_water);
    }
    assert!(
        flooded > 25 && flooded < 25 * 25 - 25,
        "{flooded} vertices under water"
    );

    let (doc, buffers, _) = gltf::import(&glb).unwrap();
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    let indices: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    assert_eq!(positions.len(), verts.len());
    for (p, v) in positions.iter().zip(&verts) {
        assert_eq!(p, &[v[0], v[1], v[2]]);
    }
    assert!(normals.iter().all(|n| {
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        (l - 1.0).abs() < 1e-5 && n[1] > 0.0
    }));
    assert_eq!(indices.len(), 24 * 24 * 6);

    // Shaded: the sun at 45°, dense overcast shadows part of the ground.
    let shaded = dir.path().join("s.obj");
    let o = cloudscape(&[
        "export-terrain",
        "-o",
        shaded.to_str().unwrap(),
        "--shaded",
        "--set",
        "terrain.resolution=24",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let lum: Vec<f32> = std::fs::read_to_string(&shaded)
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            l.split(' ')
                .skip(3)
                .map(|x| x.parse::<f32>().unwrap())
                .sum()
        })
        .collect();
    let (lo, hi) = lum
        .iter()
        .fold((f32::MAX, 0.0f32), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(lo > 0.0 && hi > 2.0 * lo, "shadowed {lo}, lit {hi}");
    // Bad output types are refused before any work.
    let o = cloudscape(&["export-terrain", "-o", "t.stl"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("use .obj or .glb"), "{}", stderr(&o));
}

/// A real DEM in, the terrain out: `assets/dem/elev.tif` (terra's Luxembourg elevation, LZW
/// int16 with no-data) imported as `terrain.heightmap`, exported as OBJ, and every vertex
/// height compared with the DEM as Python's tifffile decodes it. With 100 m samples and the
/// mesh's vertices on the sample columns, a vertex's height is the DEM sample (x aligned) or
/// the mean of two rows (the 90 rows sit half a sample off the vertex rows); no-data samples
/// take the lowest valid height.
#[test]
fn a_real_dem_round_trips_through_the_obj_export() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dem = root.join("assets/dem/elev.tif");
    let csv =
        std::fs::read_to_string(root.join("crates/app/tests/data/elev_tifffile.csv")).unwrap();
    let rows: Vec<Vec<i32>> = csv
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!((rows.len(), rows[0].len()), (90, 95));
    let lowest = rows
        .iter()
        .flatten()
        .filter(|&&v| v != -32768)
        .min()
        .copied()
        .unwrap();
    assert_eq!(lowest, 141);
    let sample = |r: usize, c: usize| {
        let v = rows[r.min(89)][c.min(94)];
        f64::from(if v == -32768 { lowest } else { v })
    };
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("lux.obj");
    let o = cloudscape(&[
        "export-terrain",
        "-o",
        obj.to_str().unwrap(),
        "--set",
        &format!("terrain.heightmap={}", toml_string(dem.to_str().unwrap())),
        "--set",
        "terrain.heightmap_extent_m=9500",
        "--set",
        "terrain.extent=9400",
        "--set",
        "terrain.resolution=94",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let verts: Vec<[f64; 3]> = std::fs::read_to_string(&obj)
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f64> = l.split(' ').take(3).map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    assert_eq!(verts.len(), 95 * 95);
    let (mut worst, mut highest) = (0.0f64, 0.0f64);
    for (k, v) in verts.iter().enumerate() {
        let (i, j) = (k % 95, k / 95);
        assert!((v[0] - (-4700.0 + 100.0 * i as f64)).abs() < 1e-3);
        assert!((v[2] - (-4700.0 + 100.0 * j as f64)).abs() < 1e-3);
        // Vertex row j lies at DEM row j − 2.5 (clamped to the edge rows).
        let expected = match j {
            0..=2 => sample(0, i),
            92.. => sample(89, i),
            _ => 0.5 * (sample(j - 3, i) + sample(j - 2, i)),
        };
        worst = worst.max((v[1] - expected).abs());
        highest = highest.max(expected);
    }
    assert!(worst < 1e-3, "worst vertex height error {worst} m");
    // The heights span the DEM's range (its 547 m peak averaged with the row beside it).
    let (lo, hi) = verts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v[1]), b.max(v[1])));
    assert_eq!((lo, hi), (141.0, highest));
    assert!(highest > 530.0);
}

/// A string as a TOML value for `--set`.
fn toml_string(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// An EXR render carries its layers and camera: the composite is `clouds + clouds.T ·
/// terrain` wherever terrain is drawn, `worldToCamera` puts the pivot straight ahead at the
/// camera's distance, and the header's scene is the scene rendered.
#[test]
fn exr_renders_carry_layers_and_the_camera() {
    use exr::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.exr");
    let o = cloudscape(&[&["render", "-o", out.to_str().unwrap()][..], &SMALL].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let image = read_all_flat_layers_from_file(&out).unwrap();
    let layer = &image.layer_data[0];
    let channel = |name: &str| -> Vec<f32> {
        let c = layer
            .channel_data
            .list
            .iter()
            .find(|c| c.name.to_string() == name)
            .unwrap_or_else(|| panic!("no channel {name}"));
        c.sample_data.values_as_f32().collect()
    };
    let (r, cr, ct, tr, z) = (
        channel("R"),
        channel("clouds.R"),
        channel("clouds.T"),
        channel("terrain.R"),
        channel("depth.Z"),
    );
    for name in ["G", "B", "clouds.G", "clouds.B", "terrain.G", "terrain.B"] {
        assert_eq!(channel(name).len(), 64 * 48);
    }
    let mut terrain_px = 0;
    let mut cloudy_px = 0;
    for k in 0..r.len() {
        assert!((0.0..=1.0).contains(&ct[k]));
        cloudy_px += usize::from(ct[k] < 0.99);
        if z[k].is_finite() {
            terrain_px += 1;
            assert!(z[k] > 0.0);
            // Anti-aliased edge pixels are the mean of their sub-samples' composites; the
            // layers hold the pixel centre's parts.
            if cloudscape::raster::is_edge_in_depth_layer(&z, 64, 48, k) {
                continue;
            }
            let composite = cr[k] + ct[k] * tr[k];
            assert!(
                (r[k] - composite).abs() <= 1e-5 + 1e-4 * r[k].abs(),
                "pixel {k}"
            );
        }
    }
    assert!(
        terrain_px > 100 && cloudy_px > 10,
        "{terrain_px} terrain, {cloudy_px} cloudy"
    );
    // The camera: the default pivot (0, 800, 0) lies on the view axis at distance 16000 m.
    let m = layer.attributes.world_to_camera.unwrap();
    let p = [0.0f32, 800.0, 0.0, 1.0];
    let cam: Vec<f32> = (0..3)
        .map(|c| (0..4).map(|r| p[r] * m[r * 4 + c]).sum())
        .collect();
    assert!(cam[0].abs() < 0.1 && cam[1].abs() < 0.1, "{cam:?}");
    assert!((cam[2] - 16000.0).abs() < 1.0, "{cam:?}");
    assert_eq!(layer.attributes.vertical_field_of_view, Some(50.0));
    let Some(AttributeValue::Text(text)) =
        layer.attributes.other.get(&Text::from("cloudscape:scene"))
    else {
        panic!("no scene in the header");
    };
    let scene = cloudscape::scene::parse_scene(&text.to_string(), "x.exr").unwrap();
    assert_eq!((scene.render.width, scene.render.height), (64, 48));
    // `compare` still reads the composite.
    let o = cloudscape(&["compare", out.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A reader that closes the pipe early (`cloudscape completions bash | head -1`) ends the
/// output quietly: no panic, no error, status 0.
#[test]
fn a_closed_stdout_ends_the_output_quietly() {
    for args in [
        &["completions", "bash"][..],
        &["man"],
        &["keys"],
        &["scene"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_cloudscape"))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).is_empty(), "{args:?}: {}", stderr(&out));
    }
}

/// OpenVDB files from the command line: the shipped asset renders; a level set, a cut file and a
/// density scale past the σt limit exit 2 with one line naming the key and the file.
#[test]
fn openvdb_grids_render_or_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let o = out.to_str().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let asset = root.join("assets/vdb/cumulus.toml");
    let r = cloudscape(&[&["render", asset.to_str().unwrap(), "-o", o][..], &SMALL].concat());
    assert!(r.status.success(), "{}", stderr(&r));
    let data = root.join("crates/engine/tests/data/vdb");
    let cut = dir.path().join("cut.vdb");
    let whole = std::fs::read(data.join("puff_zip.vdb")).unwrap();
    std::fs::write(&cut, &whole[..whole.len() / 3]).unwrap();
    let grid = |p: &std::path::Path| format!("clouds.grid={}", toml_string(p.to_str().unwrap()));
    let level_set = grid(&data.join("level_set.vdb"));
    let cut_grid = grid(&cut);
    let puff = grid(&data.join("puff_zip.vdb"));
    for (sets, needles) in [
        (
            vec![level_set.as_str()],
            vec!["clouds.grid", "level_set.vdb", "level set"],
        ),
        (
            vec![cut_grid.as_str()],
            vec!["clouds.grid", "cut.vdb", "truncated"],
        ),
        (
            vec![puff.as_str(), "clouds.grid_density_scale=50"],
            vec!["clouds.grid", "puff_zip.vdb", "clouds.grid_density_scale"],
        ),
    ] {
        let mut args = vec!["render", "-o", o, "--set", "clouds.shape=grid"];
        for s in &sets {
            args.extend(["--set", s]);
        }
        assert_refused(&args, &needles);
    }
}

/// The noise textures a render bakes and the atmosphere's tables it tabulates are cached on
/// disk: the second process reads them (the same picture), a corrupt cache file is made again
/// and rewritten, and an empty `CLOUDSCAPE_CACHE_DIR` caches nothing.
#[test]
fn baked_noise_is_cached_on_disk_and_never_trusted_blindly() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let render = |out: &str, cache_dir: &std::path::Path| {
        let o = Command::new(env!("CARGO_BIN_EXE_cloudscape"))
            .args([&["render", "-o", out][..], &SMALL].concat())
            .env("RAYON_NUM_THREADS", "2")
            .env("CLOUDSCAPE_CACHE_DIR", cache_dir)
            .env("RUST_LOG", "cloudscape=debug")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        stderr(&o)
    };
    let png = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let first = render(&png("a.png"), &cache);
    assert!(!first.contains("read from"), "{first}");
    let mut files: Vec<_> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|f| f.unwrap().path())
        .collect();
    files.sort();
    let names: Vec<_> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.len() == 2 && names[0].starts_with("atmosphere-v") && names[1].starts_with("noise-v"),
        "{names:?}"
    );
    let (tables, file) = (files[0].clone(), files[1].clone());
    let second = render(&png("b.png"), &cache);
    assert!(second.contains("noise textures read from"), "{second}");
    assert!(second.contains("atmosphere tables read from"), "{second}");
    let pixels = |p: &str| image::open(p).unwrap().to_rgb8().into_raw();
    assert!(pixels(&png("a.png")) == pixels(&png("b.png")));
    // Flip a byte: the file is refused, baked again and rewritten whole.
    let mut bytes = std::fs::read(&file).unwrap();
    bytes[5000] ^= 0x40;
    std::fs::write(&file, &bytes).unwrap();
    let mut bytes = std::fs::read(&tables).unwrap();
    bytes[3000] ^= 0x40;
    std::fs::write(&tables, &bytes).unwrap();
    let third = render(&png("c.png"), &cache);
    assert_eq!(third.matches("checksum mismatch").count(), 2, "{third}");
    assert!(pixels(&png("a.png")) == pixels(&png("c.png")));
    let fourth = render(&png("d.png"), &cache);
    assert!(fourth.contains("noise textures read from"), "{fourth}");
    assert!(fourth.contains("atmosphere tables read from"), "{fourth}");
    // Empty: no cache at all; unset: `$XDG_CACHE_HOME/cloudscape`.
    let xdg = dir.path().join("xdg");
    for (value, cached) in [(Some(""), false), (None, true)] {
        let mut c = Command::new(env!("CARGO_BIN_EXE_cloudscape"));
        c.args([&["render", "-o", &png("e.png")][..], &SMALL].concat())
            .env("XDG_CACHE_HOME", &xdg);
        match value {
            Some(v) => c.env("CLOUDSCAPE_CACHE_DIR", v),
            None => c.env_remove("CLOUDSCAPE_CACHE_DIR"),
        };
        assert!(c.output().unwrap().status.success());
        assert_eq!(xdg.join("cloudscape").exists(), cached, "{value:?}");
    }
}
