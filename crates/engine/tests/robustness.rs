//! Robustness under fire: random command sequences on the facade (extreme values, NaN from a
//! slider, resizes to 0 × 0 and back, scene loads), a fuzzer for the scene parser (random text,
//! random bytes, mutations of real scene files), the resource limits, cancellation, and
//! failed writes that must leave the old file intact.
//!
//! Case counts scale with `CLOUDSCAPE_FUZZ_CASES` (default 2000 for the parser, 48 command
//! sequences), so a long fuzzing run is `CLOUDSCAPE_FUZZ_CASES=200000 cargo test --release
//! --test robustness`. The files in `tests/fuzz_corpus/` are inputs that once found bugs or
//! probe edge cases; every one is replayed on each run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use cloudscape::command::{Command, Facade};
use cloudscape::scene::params::{self, Kind, ParamValue};
use cloudscape::scene::parse::{load_scene_file, parse_scene};
use cloudscape::scene::{PRESETS, Scene, scene_to_toml};
use cloudscape::volume::vol_file::{VolGrid, read_vol};
use cloudscape::{Quality, RenderManager};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

fn fuzz_cases(default: u32) -> u32 {
    std::env::var("CLOUDSCAPE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .map_or(default, |n: u32| n.max(1))
}

/// Every key's value lies in its documented range.
fn assert_valid(s: &Scene) {
    for p in params::params() {
        let v = (p.get)(s);
        assert!(p.check(&v).is_ok(), "{} = {v} left its range", p.key);
    }
    assert!(cloudscape::render::check_memory(s).is_ok());
}

/// Extreme and ordinary floats, NaN and infinities included.
fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(1e300),
        Just(-1e300),
        Just(f64::MIN_POSITIVE),
        -2.0..2.0f64,
        -1000.0..1000.0f64,
        any::<f64>(),
    ]
}

/// Integers: small valid ones (keeps renders tiny) and extremes that must be refused.
fn int() -> impl Strategy<Value = u64> {
    prop_oneof![
        0..=40u64,
        Just(16_385),
        Just(u32::MAX as u64 + 1),
        Just(u64::MAX)
    ]
}

fn small_scene() -> Scene {
    let mut s = Scene::bundled_patch();
    s.render.width = 24;
    s.render.height = 18;
    s.terrain.resolution = 16;
    s
}

fn command() -> impl Strategy<Value = Command> {
    let keys: Vec<usize> = (0..params::params().len()).collect();
    let set_param = (
        proptest::sample::select(keys),
        float(),
        int(),
        any::<bool>(),
    )
        .prop_map(|(k, f, i, b)| {
            let spec = &params::params()[k];
            let value = match &spec.kind {
                Kind::Float(_) => ParamValue::Float(f),
                Kind::Int(_) => ParamValue::Int(i),
                Kind::Bool => ParamValue::Bool(b),
                Kind::Choice(c) => ParamValue::Choice(c[i as usize % c.len()]),
                Kind::Vec3(_) => ParamValue::Vec3([f, f * 0.5, -f]),
                Kind::Path { .. } => ParamValue::Text(
                    [
                        "",
                        "missing.vol",
                        "not-a-grid.txt",
                        concat!(
                            env!("CARGO_MANIFEST_DIR"),
                            "/tests/fuzz_corpus/vol_valid.vol"
                        ),
                        concat!(
                            env!("CARGO_MANIFEST_DIR"),
                            "/tests/fuzz_corpus/vol_nan_value.vol"
                        ),
                    ][i as usize % 5]
                        .to_string(),
                ),
            };
            Command::SetParam {
                key: spec.key.to_string(),
                value,
            }
        });
    let key_names: Vec<&'static str> = params::params().iter().map(|p| p.key).collect();
    let override_text = (
        proptest::sample::select(key_names),
        prop_oneof![
            Just("nan".to_string()),
            Just("[1, 2]".to_string()),
            Just("\"x\"".to_string()),
            Just(String::new()),
            Just("1e999".to_string()),
            "[ -~]{0,12}",
        ],
    )
        .prop_map(|(k, v)| Command::Override(format!("{k}={v}")));
    let preset = (0..PRESETS.len()).prop_map(|i| {
        let mut s = parse_scene(PRESETS[i].1, PRESETS[i].0).unwrap_or_default();
        s.render.width = 20;
        s.render.height = 16;
        s.terrain.resolution = 12;
        Command::LoadScene(Box::new(s))
    });
    prop_oneof![
        4 => set_param,
        2 => override_text,
        1 => preset,
        2 => (float(), float()).prop_map(|(a, b)| Command::Orbit { d_yaw_deg: a, d_pitch_deg: b }),
        1 => float().prop_map(|f| Command::Zoom { factor: f }),
        1 => (float(), float()).prop_map(|(a, b)| Command::Pan { right_m: a, up_m: b }),
        1 => Just(Command::ResetCamera),
        2 => (int(), int()).prop_map(|(w, h)| Command::Resize {
            width: w.min(u32::MAX as u64) as u32,
            height: h.min(u32::MAX as u64) as u32,
        }),
        1 => float().prop_map(Command::SetTime),
        1 => float().prop_map(Command::AdvanceTime),
    ]
}

/// Random sequences of commands: nothing panics, a refused command changes nothing, the
/// scene always stays valid, and every rendered frame is finite.
#[test]
fn random_command_sequences_keep_the_scene_valid_and_frames_finite() {
    let mut runner = TestRunner::new(Config {
        cases: fuzz_cases(48).min(2000),
        failure_persistence: None,
        ..Config::default()
    });
    let tried = Mutex::new((0u64, 0u64, 0u64));
    // One renderer for all sequences, as in the viewer: its caches see every random scene.
    let renderer = Mutex::new(RenderManager::new());
    runner
        .run(&proptest::collection::vec(command(), 1..14), |cmds| {
            let mut facade = Facade::new(small_scene());
            for (k, cmd) in cmds.into_iter().enumerate() {
                let before = facade.scene();
                let refused = facade.execute(cmd.clone()).is_err();
                if let Ok(mut t) = tried.lock() {
                    t.0 += 1;
                    t.1 += refused as u64;
                }
                if refused {
                    prop_assert_eq!(
                        facade.scene(),
                        before,
                        "a refused {:?} changed the scene",
                        cmd
                    );
                }
                let scene = facade.scene();
                assert_valid(&scene);
                // Keep the renders small (the limits allow much more; that is tested below).
                if k % 4 == 3 && scene.pixel_count() <= 48 * 48 && scene.terrain.resolution <= 64 {
                    let mut s = scene.clone();
                    if s.render.integrator == cloudscape::scene::Integrator::Reference {
                        s.render.width = s.render.width.min(8);
                        s.render.height = s.render.height.min(8);
                    }
                    let f = match renderer.lock() {
                        Ok(mut r) => r.render(&s),
                        Err(_) => RenderManager::new().render(&s),
                    };
                    prop_assert!(
                        f.radiance.iter().all(|l| l.is_finite()),
                        "non-finite pixel after {:?}",
                        cmd
                    );
                    if let Ok(mut t) = tried.lock() {
                        t.2 += 1;
                    }
                }
            }
            Ok(())
        })
        .unwrap();
    let t = tried.into_inner().unwrap_or_default();
    eprintln!(
        "command sequences: {} commands, {} refused, {} frames rendered",
        t.0, t.1, t.2
    );
    assert!(
        t.1 > 0 && t.1 < t.0,
        "the generator should mix valid and invalid commands"
    );
}

/// A parse result is either a valid scene or a one-line error naming the origin.
fn check_parse(text: &str) {
    match parse_scene(text, "fuzz.toml") {
        Ok(s) => assert_valid(&s),
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.contains('\n'), "multi-line error: {msg:?}");
            assert!(msg.starts_with("fuzz.toml"), "{msg}");
        }
    }
}

/// Mutations of a real scene file: bytes replaced, inserted, deleted, lines swapped.
fn mutated_scene() -> impl Strategy<Value = String> {
    let sources: Vec<&'static str> = PRESETS.iter().map(|p| p.1).collect();
    (
        proptest::sample::select(sources),
        proptest::collection::vec((any::<usize>(), 0..4u8, any::<char>()), 1..8),
    )
        .prop_map(|(src, edits)| {
            let mut chars: Vec<char> = src.chars().collect();
            for (pos, op, c) in edits {
                if chars.is_empty() {
                    chars.push(c);
                    continue;
                }
                let i = pos % chars.len();
                match op {
                    0 => chars[i] = c,
                    1 => chars.insert(i, c),
                    2 => {
                        chars.remove(i);
                    }
                    _ => {
                        let j = (pos / 7) % chars.len();
                        chars.swap(i, j);
                    }
                }
            }
            chars.into_iter().collect()
        })
}

/// TOML-shaped noise: tables and keys from the registry with random values.
fn toml_like() -> impl Strategy<Value = String> {
    let keys: Vec<&'static str> = params::params().iter().map(|p| p.key).collect();
    proptest::collection::vec(
        (
            proptest::sample::select(keys),
            prop_oneof![
                "[-+]?[0-9]{0,6}(\\.[0-9]{0,4})?(e[-+]?[0-9]{1,3})?",
                Just("nan".to_string()),
                Just("-inf".to_string()),
                Just("true".to_string()),
                "\"[a-z]{0,8}\"",
                "\\[[0-9., -]{0,12}\\]",
                "\\{[a-z =0-9,]{0,12}\\}",
            ],
        ),
        0..10,
    )
    .prop_map(|kv| {
        let mut s = String::new();
        for (k, v) in kv {
            let (table, key) = k.split_once('.').unwrap_or(("", k));
            s.push_str(&format!("[{table}]\n{key} = {v}\n"));
        }
        s
    })
}

#[test]
fn fuzzed_scene_text_never_panics_and_errors_are_one_line() {
    let cases = fuzz_cases(2000);
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    for (name, strategy) in [
        ("random text", any::<String>().boxed()),
        ("mutated scene files", mutated_scene().boxed()),
        ("TOML-like", toml_like().boxed()),
    ] {
        let mut runner = TestRunner::new(config.clone());
        runner
            .run(&strategy, |text| {
                check_parse(&text);
                Ok(())
            })
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    eprintln!("scene parser: 3 × {cases} fuzzed inputs");
}

#[test]
fn fuzzed_scene_files_of_random_bytes_are_refused_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.toml");
    let mut runner = TestRunner::new(Config {
        cases: fuzz_cases(2000) / 4,
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&proptest::collection::vec(any::<u8>(), 0..300), |bytes| {
            std::fs::write(&path, &bytes).unwrap();
            match load_scene_file(&path) {
                Ok(s) => assert_valid(&s),
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(!msg.contains('\n'));
                    prop_assert!(msg.starts_with(path.to_str().unwrap()), "{}", msg);
                }
            }
            Ok(())
        })
        .unwrap();
}

/// `bytes` with each edit applied: `(position, byte, 0)` overwrites, `1` cuts the file there
/// (never below `keep` bytes), `2` inserts.
fn mutated(bytes: &[u8], edits: &[(usize, u8, u8)], keep: usize) -> Vec<u8> {
    let mut bytes = bytes.to_vec();
    for &(at, byte, op) in edits {
        let k = at % bytes.len().max(1);
        match op {
            0 if !bytes.is_empty() => bytes[k] = byte,
            1 => bytes.truncate(k.max(keep)),
            _ => bytes.insert(k, byte),
        }
    }
    bytes
}

/// A render's PNG (its scene embedded) with random bytes changed, cut or inserted: opening it
/// as a scene either gives a valid scene or a one-line error naming the file.
#[test]
fn fuzzed_scene_pngs_are_refused_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("shot.png");
    let mut scene = Scene::bundled_default();
    scene.render.width = 6;
    scene.render.height = 4;
    let radiance = vec![glam::Vec3::splat(0.3); 24];
    cloudscape::output::save_image(&path, 6, 4, &radiance, 1.0, Some(&scene)).unwrap();
    let valid = std::fs::read(&path).unwrap();
    assert_eq!(load_scene_file(&path).unwrap(), scene);
    let mut runner = TestRunner::new(Config {
        cases: fuzz_cases(2000) / 4,
        failure_persistence: None,
        ..Config::default()
    });
    let edits = proptest::collection::vec((any::<usize>(), any::<u8>(), 0..3u8), 1..6);
    runner
        .run(&edits, |edits| {
            let bytes = mutated(&valid, &edits, 0);
            std::fs::write(&path, &bytes).unwrap();
            match load_scene_file(&path) {
                Ok(s) => assert_valid(&s),
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(!msg.contains('\n'));
                    prop_assert!(msg.starts_with(path.to_str().unwrap()), "{}", msg);
                }
            }
            // The same bytes on standard input (`cloudscape scene -`).
            match cloudscape::scene::parse::load_scene_bytes(&bytes, "<stdin>", dir.path()) {
                Ok(s) => assert_valid(&s),
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(!msg.contains('\n') && msg.starts_with("<stdin>"), "{}", msg);
                }
            }
            Ok(())
        })
        .unwrap();
}

/// Heightmaps with random bytes changed, cut or inserted — the shipped GeoTIFF DEM and a
/// 16-bit PNG — are read or refused with one line naming the file; never a panic, never a
/// non-finite height.
#[test]
fn fuzzed_heightmaps_are_refused_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("h.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_fn(7, 5, |i, j| {
        image::Luma([(i * 9000 + j * 1000) as u16])
    })
    .save(&png)
    .unwrap();
    let tif = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/dem/elev.tif");
    let sources = [std::fs::read(&png).unwrap(), std::fs::read(tif).unwrap()];
    let path = dir.path().join("fuzzed");
    let mut runner = TestRunner::new(Config {
        cases: fuzz_cases(2000) / 4,
        failure_persistence: None,
        ..Config::default()
    });
    let edits = proptest::collection::vec((any::<usize>(), any::<u8>(), 0..3u8), 1..6);
    runner
        .run(&(0..2usize, edits), |(which, edits)| {
            // Cuts keep the 8-byte signature, so the reader for the format is the one tested.
            let bytes = mutated(&sources[which], &edits, 8);
            std::fs::write(&path, &bytes).unwrap();
            match cloudscape::terrain::Heightmap::read(&path) {
                Ok(m) => prop_assert!(m.samples.iter().all(|v| v.is_finite())),
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(!msg.contains('\n'));
                    prop_assert!(msg.contains(path.to_str().unwrap()), "{}", msg);
                }
            }
            Ok(())
        })
        .unwrap();
}

/// OpenVDB files written by OpenVDB (Blosc, zlib, 16-bit floats) with random bytes changed, cut
/// or inserted: read or refused with one line naming the file; never a panic, never a value
/// outside [0, ∞), never a grid past the size limit.
#[test]
fn fuzzed_openvdb_files_are_refused_cleanly() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vdb");
    let sources: Vec<Vec<u8>> = ["puff_blosc.vdb", "puff_zip.vdb", "puff_half.vdb"]
        .iter()
        .map(|f| std::fs::read(data.join(f)).unwrap())
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fuzzed.vdb");
    let mut runner = TestRunner::new(Config {
        cases: fuzz_cases(2000) / 4,
        failure_persistence: None,
        ..Config::default()
    });
    let edits = proptest::collection::vec((any::<usize>(), any::<u8>(), 0..3u8), 1..6);
    runner
        .run(&(0..sources.len(), edits), |(which, edits)| {
            // Cuts keep the magic number, so the tree reader is what is tested.
            let bytes = mutated(&sources[which], &edits, 8);
            std::fs::write(&path, &bytes).unwrap();
            check_vdb(&path);
            Ok(())
        })
        .unwrap();
}

/// A `.vdb` file reads to a bounded, finite, non-negative grid or a one-line error.
fn check_vdb(path: &std::path::Path) {
    match cloudscape::volume::vdb::read_vdb(path) {
        Ok(g) => {
            assert!(g.values.iter().all(|v| v.is_finite() && *v >= 0.0));
            assert_eq!(g.values.len(), g.res.iter().product::<usize>());
            assert!(g.values.len() as u64 <= cloudscape::volume::vol_file::MAX_VALUES);
        }
        Err(e) => {
            assert!(!e.message().contains('\n'), "{e}");
            assert!(e.message().starts_with(path.to_str().unwrap()), "{e}");
        }
    }
}

/// The corpus: inputs that found bugs or probe edge cases, replayed every run.
#[test]
fn fuzz_corpus_replays_cleanly() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_corpus");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with("heightmap_") {
            match cloudscape::terrain::Heightmap::read(&path) {
                Ok(m) => assert!(m.samples.iter().all(|v| v.is_finite())),
                Err(e) => assert!(!e.to_string().contains('\n'), "{name}: {e}"),
            }
        } else if path.extension().is_some_and(|e| e == "vdb") {
            check_vdb(&path);
        } else if path.extension().is_some_and(|e| e == "vol") {
            match read_vol(&path) {
                Ok(g) => assert!(g.values.iter().all(|v| v.is_finite() && *v >= 0.0)),
                Err(e) => assert!(!e.message().contains('\n'), "{}: {e}", path.display()),
            }
        } else {
            match load_scene_file(&path) {
                Ok(s) => assert_valid(&s),
                Err(e) => assert!(!e.to_string().contains('\n'), "{}: {e}", path.display()),
            }
        }
        n += 1;
    }
    assert!(n >= 10, "corpus has {n} files");
}

#[test]
fn saved_scenes_round_trip_through_the_parser() {
    let mut runner = TestRunner::new(Config {
        cases: fuzz_cases(2000) / 10,
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&proptest::collection::vec(command(), 1..10), |cmds| {
            let mut facade = Facade::new(small_scene());
            for c in cmds {
                let _ = facade.execute(c);
            }
            let s = facade.scene();
            let back = parse_scene(&scene_to_toml(&s), "saved.toml");
            prop_assert_eq!(back.as_ref(), Ok(&s));
            Ok(())
        })
        .unwrap();
}

/// Image sizes within the key ranges but beyond the memory limit are refused before any
/// allocation, naming the keys; sizes within it are accepted.
#[test]
fn memory_limit_refuses_huge_frames_before_allocating() {
    let mut facade = Facade::new(small_scene());
    let e = facade
        .execute(Command::Resize {
            width: 16384,
            height: 16384,
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("render.width") && e.contains("GiB"), "{e}");
    assert_eq!(facade.scene().render.width, 24);
    assert!(
        facade
            .execute(Command::Resize {
                width: 4096,
                height: 4096
            })
            .is_ok()
    );
    let mut big = small_scene();
    big.render.width = 16384;
    big.render.height = 16384;
    assert!(facade.execute(Command::LoadScene(Box::new(big))).is_err());
}

/// A render cancelled mid-frame returns promptly with nothing, leaves no partial data in the
/// caches (the next frame equals a fresh render), and a flag set before the frame cancels it.
#[test]
fn cancelled_render_stops_and_leaves_the_caches_clean() {
    let mut s = small_scene();
    s.render.integrator = cloudscape::scene::Integrator::Reference;
    s.render.width = 160;
    s.render.height = 120;
    let mut r = RenderManager::new();
    let cancel = Arc::new(AtomicBool::new(false));
    let setter = {
        let c = cancel.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(100));
            c.store(true, Ordering::Relaxed);
        })
    };
    // A reference frame of this size takes seconds; the flag arrives after 0.1 s.
    let progress = cloudscape::render::FrameProgress::new();
    let out = r.render_cancellable(&s, Quality::Full, &cancel, &progress);
    setter.join().unwrap();
    assert!(out.is_none(), "the render ignored the cancel flag");
    let (done, total) = progress.counts();
    assert!(total > 0 && done < total, "{done} of {total} rows");
    let pre_set = AtomicBool::new(true);
    assert!(
        r.render_cancellable(&s, Quality::Full, &pre_set, &progress)
            .is_none()
    );
    let mut small = s.clone();
    small.render.width = 32;
    small.render.height = 24;
    let again = r.render(&small);
    assert_eq!(again.radiance, RenderManager::new().render(&small).radiance);
}

/// A write that fails half-way leaves the old file intact and no temporary file behind.
#[test]
fn failed_write_keeps_the_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, "old").unwrap();
    let r = cloudscape::output::write_atomic(&path, |w| {
        use std::io::Write;
        w.write_all(b"half of the new cont")?;
        Err(std::io::Error::other("disk full (simulated)").into())
    });
    assert!(r.is_err());
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "temporary file left behind: {names:?}");
    // A directory that does not exist: an error, nothing created.
    let missing = dir.path().join("no/such/dir/x.png");
    assert!(cloudscape::output::save_text(&missing, "x").is_err());
}

/// A small valid grid's bytes.
fn valid_vol() -> Vec<u8> {
    VolGrid {
        res: [3, 2, 2],
        bounds: cloudscape::math::Aabb::new(glam::Vec3::ZERO, glam::Vec3::new(3.0, 2.0, 2.0)),
        values: (0..12).map(|v| v as f32 * 0.01).collect(),
    }
    .to_bytes()
}

/// The `.vol` reader under fire: random bytes, and a valid file with random bytes or whole
/// header fields overwritten (lying resolutions, encodings, bboxes, NaN values) or cut short.
/// Every input gives a valid grid or a one-line error; nothing panics or allocates wildly.
#[test]
fn fuzzed_vol_files_never_panic() {
    let cases = fuzz_cases(2000);
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    let check = |bytes: &[u8]| match VolGrid::from_bytes(bytes, "f.vol") {
        Ok(g) => {
            assert!(g.values.iter().all(|v| v.is_finite() && *v >= 0.0));
            assert_eq!(g.values.len(), g.res.iter().product::<usize>());
        }
        Err(e) => assert!(
            e.message().starts_with("f.vol: ") && !e.message().contains('\n'),
            "{e}"
        ),
    };
    let mut runner = TestRunner::new(config.clone());
    runner
        .run(&proptest::collection::vec(any::<u8>(), 0..200), |b| {
            check(&b);
            Ok(())
        })
        .unwrap();
    let mut runner = TestRunner::new(config);
    let edits = proptest::collection::vec((0usize..96, any::<u32>(), 0..3u8), 1..6);
    runner
        .run(&(edits, 0usize..120), |(edits, cut)| {
            let mut b = valid_vol();
            for (pos, word, kind) in edits {
                let i = pos % b.len();
                match kind {
                    0 => b[i] = word as u8,
                    1 => {
                        // Overwrite an aligned 4-byte header field or value.
                        let k = (i / 4) * 4;
                        if k + 4 <= b.len() {
                            b[k..k + 4].copy_from_slice(&word.to_le_bytes());
                        }
                    }
                    _ => {
                        let k = (i / 4) * 4;
                        if k + 4 <= b.len() {
                            b[k..k + 4].copy_from_slice(&f32::NAN.to_le_bytes());
                        }
                    }
                }
            }
            if cut < b.len() && cut % 3 == 0 {
                b.truncate(cut);
            }
            check(&b);
            Ok(())
        })
        .unwrap();
    eprintln!(".vol reader: 2 × {cases} fuzzed inputs");
}
