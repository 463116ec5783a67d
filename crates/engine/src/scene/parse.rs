//! Scene files (TOML) and `--set KEY=VALUE` overrides, with errors that name the file, the
//! line and column, the key, the value and what is allowed.

use std::path::Path;

use toml::de::{DeTable, DeValue};

use super::Scene;
use super::params::{self, ParamSpec, ValueError};

/// Scene files larger than this are refused before they are read (no scene needs it).
pub const MAX_SCENE_FILE_BYTES: u64 = 1 << 20;

/// An error in a scene file or an override. `Display` gives one line:
/// `FILE:LINE:COLUMN: message`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}{}: {message}", .position.map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default())]
pub struct SceneError {
    /// The file name, or `--set` for a command-line override.
    pub origin: String,
    /// 1-based line and column, where the error has a place in the text.
    pub position: Option<(usize, usize)>,
    /// What is wrong, naming the key and what is allowed.
    pub message: String,
}

impl SceneError {
    fn at(origin: &str, text: &str, offset: Option<usize>, message: impl Into<String>) -> Self {
        SceneError {
            origin: origin.to_string(),
            position: offset.map(|o| line_col(text, o)),
            message: one_line(&message.into()),
        }
    }
}

fn one_line(s: &str) -> String {
    s.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// 1-based line and column (in characters) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..text.floor_char_boundary(offset)];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Parses a scene from TOML text; every key has a default, so `""` is the default scene.
pub fn parse_scene(text: &str, origin: &str) -> Result<Scene, SceneError> {
    let mut scene = Scene::default();
    apply_toml(&mut scene, text, origin)?;
    Ok(scene)
}

/// Applies the keys present in `text` on top of `scene`.
pub fn apply_toml(scene: &mut Scene, text: &str, origin: &str) -> Result<(), SceneError> {
    let spanned = DeTable::parse(text).map_err(|e| {
        SceneError::at(
            origin,
            text,
            e.span().map(|s| s.start),
            format!("TOML syntax error: {}", e.message()),
        )
    })?;
    let root = spanned.get_ref();
    let mut tables: Vec<_> = root.iter().collect();
    tables.sort_by_key(|(k, _)| k.span().start);
    for (tkey, tval) in tables {
        let tname: &str = tkey.get_ref();
        let DeValue::Table(table) = tval.get_ref() else {
            let msg = if params::params().iter().any(|p| p.split().0 == tname) {
                format!("`{tname}` must be a table ([{tname}])")
            } else {
                params::unknown_key_message(tname)
            };
            return Err(SceneError::at(origin, text, Some(tkey.span().start), msg));
        };
        if !params::params().iter().any(|p| p.split().0 == tname) {
            let hint = match params::nearest_key(&format!("{tname}.x")) {
                Some(k) => format!(" (did you mean [{}]?)", k.split('.').next().unwrap_or(k)),
                None => String::new(),
            };
            return Err(SceneError::at(
                origin,
                text,
                Some(tkey.span().start),
                format!(
                    "unknown table [{tname}]{hint}: expected render, camera, sun, clouds, terrain or sky"
                ),
            ));
        }
        let mut entries: Vec<_> = table.iter().collect();
        entries.sort_by_key(|(k, _)| k.span().start);
        for (k, v) in entries {
            let key = format!("{tname}.{}", k.get_ref());
            let spec = params::find(&key).ok_or_else(|| {
                SceneError::at(
                    origin,
                    text,
                    Some(k.span().start),
                    params::unknown_key_message(&key),
                )
            })?;
            let value = de_to_value(v.get_ref());
            let typed = value
                .as_ref()
                .ok_or_else(|| ValueError::Unsupported {
                    key: spec.key,
                    allowed: spec.kind.allowed(),
                })
                .and_then(|value| spec.from_toml(value))
                .map_err(|e| SceneError::at(origin, text, Some(v.span().start), e.to_string()))?;
            (spec.set)(scene, typed);
        }
    }
    Ok(())
}

/// Converts the spanned parse tree's value into a plain `toml::Value` (numbers parsed).
fn de_to_value(v: &DeValue<'_>) -> Option<toml::Value> {
    Some(match v {
        DeValue::String(s) => toml::Value::String(s.to_string()),
        DeValue::Boolean(b) => toml::Value::Boolean(*b),
        DeValue::Integer(i) => {
            let digits: String = i.as_str().chars().filter(|c| *c != '_').collect();
            let (neg, body) = match digits.strip_prefix('-') {
                Some(b) => (true, b.to_string()),
                None => (false, digits.trim_start_matches('+').to_string()),
            };
            let body = body
                .trim_start_matches("0x")
                .trim_start_matches("0o")
                .trim_start_matches("0b");
            let n = i64::from_str_radix(body, i.radix()).ok()?;
            toml::Value::Integer(if neg { -n } else { n })
        }
        DeValue::Float(f) => {
            let s: String = f.as_str().chars().filter(|c| *c != '_').collect();
            let x = match s.trim_start_matches('+') {
                "inf" => f64::INFINITY,
                "-inf" => f64::NEG_INFINITY,
                "nan" | "-nan" => f64::NAN,
                other => other.parse().ok()?,
            };
            toml::Value::Float(x)
        }
        DeValue::Array(a) => toml::Value::Array(
            a.iter()
                .map(|x| de_to_value(x.get_ref()))
                .collect::<Option<Vec<_>>>()?,
        ),
        DeValue::Table(_) | DeValue::Datetime(_) => return None,
    })
}

/// Applies one `KEY=VALUE` override. VALUE is a TOML value; a bare word that is not one is
/// taken as a string (`render.integrator=seed`).
pub fn apply_override(scene: &mut Scene, assignment: &str) -> Result<(), SceneError> {
    let err = |m: String| SceneError {
        origin: "--set".into(),
        position: None,
        message: m,
    };
    let (key, raw) = assignment.split_once('=').ok_or_else(|| {
        err(format!(
            "`{assignment}` is not KEY=VALUE (e.g. --set clouds.density=0.02)"
        ))
    })?;
    let (key, raw) = (key.trim(), raw.trim());
    let spec: &ParamSpec =
        params::find(key).ok_or_else(|| err(params::unknown_key_message(key)))?;
    let doc = format!("v = {raw}");
    let value = match doc.parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let typed = spec.from_toml(&value).map_err(|e| err(e.to_string()))?;
    (spec.set)(scene, typed);
    Ok(())
}

/// Writes the scene as TOML: every key, in registry order, one table each.
pub fn scene_to_toml(scene: &Scene) -> String {
    let mut out = String::from("# cloudscape scene (TOML). Every key is optional; see README.\n");
    let mut current = "";
    for p in params::params() {
        let (table, key) = p.split();
        if table != current {
            out.push_str(&format!("\n[{table}]\n"));
            current = table;
        }
        out.push_str(&format!("{key} = {}\n", p.to_toml(scene)));
    }
    out
}

/// PNG files are read up to this many bytes: their scene chunk precedes the image data.
pub const MAX_PNG_HEAD_BYTES: u64 = 8 << 20;

/// Reads and parses a scene file — TOML, or a PNG written by cloudscape with its scene
/// embedded ([`embed`](super::embed)) — refusing missing, huge, binary and non-UTF-8 files
/// with a message that names the file. Relative paths in the scene resolve beside the file.
pub fn load_scene_file(path: &Path) -> Result<Scene, SceneError> {
    use std::io::Read;
    let origin = path.display().to_string();
    let fail = |m: String| SceneError {
        origin: origin.clone(),
        position: None,
        message: m,
    };
    let meta = std::fs::metadata(path).map_err(|e| fail(format!("cannot read scene file: {e}")))?;
    if meta.is_dir() {
        return Err(fail("is a directory, not a scene file".into()));
    }
    let mut head = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_PNG_HEAD_BYTES).read_to_end(&mut head))
        .map_err(|e| fail(format!("cannot read scene file: {e}")))?;
    if !super::embed::is_png(&head) && meta.len() > MAX_SCENE_FILE_BYTES {
        return Err(fail(format!(
            "scene file is {} bytes; the limit is {} bytes",
            meta.len(),
            MAX_SCENE_FILE_BYTES
        )));
    }
    load_scene_bytes(&head, &origin, path.parent().unwrap_or(Path::new("")))
}

/// Parses a scene from the bytes of a scene file (TOML or a cloudscape PNG; at most the first
/// [`MAX_PNG_HEAD_BYTES`] of a PNG are needed), named `origin` in errors. A relative
/// `clouds.grid` resolves against `base_dir`.
pub fn load_scene_bytes(bytes: &[u8], origin: &str, base_dir: &Path) -> Result<Scene, SceneError> {
    let fail = |m: String| SceneError {
        origin: origin.to_string(),
        position: None,
        message: m,
    };
    let text = if super::embed::is_png(bytes) {
        super::embed::scene_text_from_png(bytes).map_err(|e| fail(e.to_string()))?
    } else {
        if bytes.len() as u64 > MAX_SCENE_FILE_BYTES {
            return Err(fail(format!(
                "scene is more than {MAX_SCENE_FILE_BYTES} bytes, the limit"
            )));
        }
        if bytes.contains(&0) {
            return Err(fail("is a binary file, not a TOML scene".into()));
        }
        String::from_utf8(bytes.to_vec()).map_err(|e| {
            fail(format!(
                "is not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ))
        })?
    };
    if text.trim_start_matches('\u{feff}').trim().is_empty() {
        return Err(fail(
            "is empty: a scene file needs at least one key (without a scene argument the \
             bundled default scene is used)"
                .into(),
        ));
    }
    let mut scene = parse_scene(&text, origin)?;
    for path in [&mut scene.clouds.grid, &mut scene.terrain.heightmap] {
        if !path.is_empty() && Path::new(path.as_str()).is_relative() {
            *path = base_dir.join(path.as_str()).to_string_lossy().into_owned();
        }
    }
    Ok(scene)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Integrator, Scene};

    #[test]
    fn empty_file_is_default_scene() {
        assert_eq!(parse_scene("", "x.toml").unwrap(), Scene::default());
    }

    #[test]
    fn integers_accepted_for_floats() {
        let s = parse_scene("[clouds]\ndensity = 1\n", "x.toml").unwrap();
        assert_eq!(s.clouds.density, 1.0);
    }

    #[test]
    fn unknown_key_named_with_position_and_hint() {
        let e = parse_scene("[clouds]\n\ndensty = 0.1\n", "x.toml").unwrap_err();
        assert_eq!(e.position, Some((3, 1)));
        assert!(e.message.contains("clouds.densty"), "{e}");
        assert!(e.message.contains("clouds.density"), "{e}");
        assert!(e.to_string().starts_with("x.toml:3:1: "), "{e}");
    }

    #[test]
    fn out_of_range_names_key_value_range_position() {
        let e = parse_scene("[clouds]\nphase_g = 1.0\n", "s.toml").unwrap_err();
        assert_eq!(e.position, Some((2, 11)));
        assert!(e.message.contains("clouds.phase_g = 1"), "{e}");
        assert!(e.message.contains("(-1, 1)"), "{e}");
        let e = parse_scene("[sun]\nintensity = nan\n", "s.toml").unwrap_err();
        assert!(e.message.contains("sun.intensity = nan"), "{e}");
        let e = parse_scene("[sun]\nintensity = -inf\n", "s.toml").unwrap_err();
        assert!(e.message.contains("-inf"), "{e}");
    }

    #[test]
    fn wrong_type_and_syntax_errors() {
        let e = parse_scene("[render]\nwidth = \"big\"\n", "s.toml").unwrap_err();
        assert!(
            e.message.contains("render.width") && e.message.contains("wrong type"),
            "{e}"
        );
        let e = parse_scene("[render\nwidth = 3\n", "s.toml").unwrap_err();
        assert!(e.message.contains("syntax"), "{e}");
        assert!(e.position.is_some());
        assert!(!e.to_string().contains('\n'));
        let e = parse_scene("width = 3\n", "s.toml").unwrap_err();
        assert!(e.message.contains("unknown"), "{e}");
    }

    #[test]
    fn overrides() {
        let mut s = Scene::default();
        apply_override(&mut s, "render.integrator=seed").unwrap();
        assert_eq!(s.render.integrator, Integrator::EqualSteps);
        apply_override(&mut s, "render.integrator=\"reference\"").unwrap();
        assert_eq!(s.render.integrator, Integrator::Reference);
        apply_override(&mut s, "camera.pivot=[0,1500,0]").unwrap();
        assert_eq!(s.camera.pivot, [0.0, 1500.0, 0.0]);
        apply_override(&mut s, "clouds.density=0.02").unwrap();
        assert_eq!(s.clouds.density, 0.02);
        assert!(apply_override(&mut s, "clouds.density=abc").is_err());
        assert!(apply_override(&mut s, "clouds.nope=1").is_err());
        assert!(apply_override(&mut s, "clouds.density").is_err());
        assert!(apply_override(&mut s, "render.width=0").is_err());
    }

    #[test]
    fn save_round_trips_exactly() {
        let mut s = Scene::default();
        s.clouds.density = 0.1 + 0.2;
        s.camera.pivot = [1.0 / 3.0, -2.5, 1e-7];
        s.render.integrator = Integrator::Reference;
        let text = scene_to_toml(&s);
        assert_eq!(parse_scene(&text, "saved.toml").unwrap(), s);
    }
}
