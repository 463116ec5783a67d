//! The scene-key registry: one entry per public key, with its type, unit, allowed range,
//! documentation and accessors. Parsing, `--set`, saving, the README table and the viewer's
//! sliders all read this table, so a key's name and range live in exactly one place.

use std::sync::LazyLock;

use super::{CloudShape, GridUp, Integrator, Scene, SkyModel};

/// A typed value of one scene key.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// A number.
    Float(f64),
    /// A non-negative integer.
    Int(u64),
    /// A switch.
    Bool(bool),
    /// One of a key's choices.
    Choice(&'static str),
    /// Three numbers.
    Vec3([f64; 3]),
    /// A file path (may be empty).
    Text(String),
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Float(x) if x.is_nan() => write!(f, "nan"),
            ParamValue::Float(x) if x.is_infinite() => {
                write!(f, "{}", if *x > 0.0 { "inf" } else { "-inf" })
            }
            ParamValue::Float(x) => write!(f, "{x}"),
            ParamValue::Int(x) => write!(f, "{x}"),
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Choice(s) => write!(f, "\"{s}\""),
            ParamValue::Vec3(v) => write!(f, "[{}, {}, {}]", v[0], v[1], v[2]),
            ParamValue::Text(t) => write!(f, "{t:?}"),
        }
    }
}

/// A closed or half-open interval of allowed numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
    /// Whether the lower bound is excluded.
    pub min_open: bool,
    /// Whether the upper bound is excluded.
    pub max_open: bool,
}

impl Range {
    /// `[min, max]`.
    pub const fn closed(min: f64, max: f64) -> Range {
        Range {
            min,
            max,
            min_open: false,
            max_open: false,
        }
    }
    /// `(min, max)`.
    pub const fn open(min: f64, max: f64) -> Range {
        Range {
            min,
            max,
            min_open: true,
            max_open: true,
        }
    }
    /// `(min, max]`.
    pub const fn left_open(min: f64, max: f64) -> Range {
        Range {
            min,
            max,
            min_open: true,
            max_open: false,
        }
    }
    /// Whether `x` is in the range (NaN never is).
    pub fn contains(&self, x: f64) -> bool {
        x.is_finite()
            && (if self.min_open {
                x > self.min
            } else {
                x >= self.min
            })
            && (if self.max_open {
                x < self.max
            } else {
                x <= self.max
            })
    }
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let l = if self.min_open { "(" } else { "[" };
        let r = if self.max_open { ")" } else { "]" };
        write!(f, "{l}{}, {}{r}", self.min, self.max)
    }
}

/// The type of a key, with its allowed values.
#[derive(Clone, Debug)]
pub enum Kind {
    /// A number in a range.
    Float(Range),
    /// An integer in a range.
    Int(Range),
    /// `true` or `false`.
    Bool,
    /// One of these words.
    Choice(&'static [&'static str]),
    /// Three floats, each within the range.
    Vec3(Range),
    /// A file path: empty, or ending in one of `exts`; at most 4096 bytes.
    Path {
        /// The file extensions allowed (without the dot).
        exts: &'static [&'static str],
    },
}

impl Kind {
    /// A human description of what is allowed, for error messages and docs.
    pub fn allowed(&self) -> String {
        match self {
            Kind::Float(r) => format!("a number in {r}"),
            Kind::Int(r) => format!("an integer in {r}"),
            Kind::Bool => "true or false".to_string(),
            Kind::Choice(c) => format!("one of {}", c.join(", ")),
            Kind::Vec3(r) => format!("[x, y, z] with each component in {r}"),
            Kind::Path { exts } => {
                let names: Vec<String> = exts.iter().map(|e| format!(".{e}")).collect();
                format!("a path to a {} file, or \"\"", names.join(" / "))
            }
        }
    }
}

/// One public scene key.
pub struct ParamSpec {
    /// Dotted name, e.g. `clouds.density`.
    pub key: &'static str,
    /// The type and range of its values.
    pub kind: Kind,
    /// The unit, as the key table shows it.
    pub unit: &'static str,
    /// What the key does.
    pub doc: &'static str,
    /// Reads the key's value from a scene.
    pub get: fn(&Scene) -> ParamValue,
    /// Stores an already validated value (its variant matches `kind`).
    pub set: fn(&mut Scene, ParamValue),
}

/// A value refused for a key: the message names the key, the value and what is allowed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ValueError {
    /// No such key (with the nearest valid key when one is close).
    #[error("{}", unknown_key_message(key))]
    UnknownKey {
        /// The key as written.
        key: String,
    },
    /// The right type, outside the key's range.
    #[error("{key} = {value} is out of range: expected {allowed}")]
    OutOfRange {
        /// The key.
        key: &'static str,
        /// The value, as written.
        value: String,
        /// What the key allows.
        allowed: String,
    },
    /// A value of another type.
    #[error("{key} = {value} has the wrong type: expected {allowed}")]
    WrongType {
        /// The key.
        key: &'static str,
        /// The value, as written.
        value: String,
        /// What the key allows.
        allowed: String,
    },
    /// A word that is not one of the key's choices.
    #[error("{key} = \"{value}\" is not allowed: expected {allowed}")]
    NotAllowed {
        /// The key.
        key: &'static str,
        /// The word given.
        value: String,
        /// What the key allows.
        allowed: String,
    },
    /// An array of the wrong length.
    #[error("{key} = {value} has {len} components: expected {allowed}")]
    WrongLength {
        /// The key.
        key: &'static str,
        /// The value, as written.
        value: String,
        /// Its number of components.
        len: usize,
        /// What the key allows.
        allowed: String,
    },
    /// A TOML value no key takes (a date, a table).
    #[error("{key} has an unsupported value: expected {allowed}")]
    Unsupported {
        /// The key.
        key: &'static str,
        /// What the key allows.
        allowed: String,
    },
}

impl ParamSpec {
    /// Checks a typed value against the key's kind and range.
    pub fn check(&self, value: &ParamValue) -> Result<(), ValueError> {
        let ok = match (&self.kind, value) {
            (Kind::Float(r), ParamValue::Float(x)) => r.contains(*x),
            (Kind::Int(r), ParamValue::Int(x)) => r.contains(*x as f64),
            (Kind::Bool, ParamValue::Bool(_)) => true,
            (Kind::Choice(c), ParamValue::Choice(s)) => c.contains(s),
            (Kind::Vec3(r), ParamValue::Vec3(v)) => v.iter().all(|x| r.contains(*x)),
            (Kind::Path { exts }, ParamValue::Text(t)) => {
                t.is_empty()
                    || (t.len() <= 4096
                        && !t.contains('\0')
                        && std::path::Path::new(t)
                            .extension()
                            .and_then(|e| e.to_str())
                            .is_some_and(|e| exts.iter().any(|x| e.eq_ignore_ascii_case(x))))
            }
            _ => false,
        };
        if ok {
            Ok(())
        } else {
            Err(ValueError::OutOfRange {
                key: self.key,
                value: value.to_string(),
                allowed: self.kind.allowed(),
            })
        }
    }

    /// Converts a TOML value into this key's type, checking its range.
    pub fn from_toml(&self, v: &toml::Value) -> Result<ParamValue, ValueError> {
        let shown = toml_shown(v);
        let wrong_type = || ValueError::WrongType {
            key: self.key,
            value: shown.clone(),
            allowed: self.kind.allowed(),
        };
        let value = match &self.kind {
            Kind::Float(_) => ParamValue::Float(number(v).ok_or_else(wrong_type)?),
            Kind::Int(_) => match v {
                toml::Value::Integer(i) if *i >= 0 => ParamValue::Int(*i as u64),
                toml::Value::Integer(_) => {
                    return Err(ValueError::OutOfRange {
                        key: self.key,
                        value: shown,
                        allowed: self.kind.allowed(),
                    });
                }
                toml::Value::Float(f) if f.fract() == 0.0 && *f >= 0.0 && *f < 1.8e19 => {
                    ParamValue::Int(*f as u64)
                }
                _ => return Err(wrong_type()),
            },
            Kind::Bool => ParamValue::Bool(v.as_bool().ok_or_else(wrong_type)?),
            Kind::Choice(choices) => {
                let s = v.as_str().ok_or_else(wrong_type)?;
                match choices.iter().find(|c| **c == s) {
                    Some(c) => ParamValue::Choice(c),
                    None => {
                        return Err(ValueError::NotAllowed {
                            key: self.key,
                            value: s.to_string(),
                            allowed: self.kind.allowed(),
                        });
                    }
                }
            }
            Kind::Vec3(_) => {
                let arr = v.as_array().ok_or_else(wrong_type)?;
                if arr.len() != 3 {
                    return Err(ValueError::WrongLength {
                        key: self.key,
                        value: shown,
                        len: arr.len(),
                        allowed: self.kind.allowed(),
                    });
                }
                let mut out = [0.0; 3];
                for (o, x) in out.iter_mut().zip(arr) {
                    *o = number(x).ok_or_else(wrong_type)?;
                }
                ParamValue::Vec3(out)
            }
            Kind::Path { .. } => ParamValue::Text(v.as_str().ok_or_else(wrong_type)?.to_string()),
        };
        self.check(&value)?;
        Ok(value)
    }

    /// The value as a TOML value (for saving).
    pub fn to_toml(&self, scene: &Scene) -> toml::Value {
        match (self.get)(scene) {
            ParamValue::Float(x) => toml::Value::Float(x),
            ParamValue::Int(x) => toml::Value::Integer(x as i64),
            ParamValue::Bool(b) => toml::Value::Boolean(b),
            ParamValue::Choice(s) => toml::Value::String(s.to_string()),
            ParamValue::Vec3(v) => {
                toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect())
            }
            ParamValue::Text(t) => toml::Value::String(t),
        }
    }

    /// The table (`clouds`) and the key within it (`density`).
    pub fn split(&self) -> (&'static str, &'static str) {
        self.key.split_once('.').unwrap_or(("", self.key))
    }
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn toml_shown(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("\"{s}\""),
        toml::Value::Float(f) if f.is_nan() => "nan".into(),
        toml::Value::Float(f) if f.is_infinite() => {
            if *f > 0.0 {
                "inf".into()
            } else {
                "-inf".into()
            }
        }
        other => other.to_string(),
    }
}

/// Finds a key by its dotted name.
pub fn find(key: &str) -> Option<&'static ParamSpec> {
    params().iter().find(|p| p.key == key)
}

/// The valid key closest to `key` (edit distance), for "did you mean" hints.
pub fn nearest_key(key: &str) -> Option<&'static str> {
    params()
        .iter()
        .map(|p| (strsim_levenshtein(key, p.key), p.key))
        .filter(|(d, k)| *d <= (k.len() / 2).max(3))
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
}

fn strsim_levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != *cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

macro_rules! float {
    ($key:literal, $($f:ident).+, $range:expr, $unit:literal, $doc:literal) => {
        ParamSpec {
            key: $key,
            kind: Kind::Float($range),
            unit: $unit,
            doc: $doc,
            get: |s| ParamValue::Float(s.$($f).+),
            set: |s, v| {
                if let ParamValue::Float(x) = v {
                    s.$($f).+ = x;
                }
            },
        }
    };
}

macro_rules! int {
    ($key:literal, $($f:ident).+, $ty:ty, $range:expr, $unit:literal, $doc:literal) => {
        ParamSpec {
            key: $key,
            kind: Kind::Int($range),
            unit: $unit,
            doc: $doc,
            get: |s| ParamValue::Int(s.$($f).+ as u64),
            set: |s, v| {
                if let ParamValue::Int(x) = v {
                    s.$($f).+ = x as $ty;
                }
            },
        }
    };
}

macro_rules! boolean {
    ($key:literal, $($f:ident).+, $doc:literal) => {
        ParamSpec {
            key: $key,
            kind: Kind::Bool,
            unit: "",
            doc: $doc,
            get: |s| ParamValue::Bool(s.$($f).+),
            set: |s, v| {
                if let ParamValue::Bool(x) = v {
                    s.$($f).+ = x;
                }
            },
        }
    };
}

macro_rules! vec3 {
    ($key:literal, $($f:ident).+, $range:expr, $unit:literal, $doc:literal) => {
        ParamSpec {
            key: $key,
            kind: Kind::Vec3($range),
            unit: $unit,
            doc: $doc,
            get: |s| ParamValue::Vec3(s.$($f).+),
            set: |s, v| {
                if let ParamValue::Vec3(x) = v {
                    s.$($f).+ = x;
                }
            },
        }
    };
}

macro_rules! choice {
    ($key:literal, $($f:ident).+, $ty:ident, $doc:literal) => {
        ParamSpec {
            key: $key,
            kind: Kind::Choice($ty::NAMES),
            unit: "",
            doc: $doc,
            get: |s| ParamValue::Choice(s.$($f).+.as_str()),
            set: |s, v| {
                if let ParamValue::Choice(x) = v {
                    if let Some(e) = $ty::from_name(x) {
                        s.$($f).+ = e;
                    }
                }
            },
        }
    };
}

/// Largest image side (pixels). With the per-pixel buffers (~40 bytes) a 16384² frame needs
/// about 11 GB; the memory estimate (`render::budget`) decides what is refused.
pub const MAX_IMAGE_SIDE: f64 = 16384.0;
/// Largest terrain grid (quads per side): 2049² vertices, 8.4 M triangles, ~0.5 GB.
pub const MAX_TERRAIN_RESOLUTION: f64 = 2048.0;
/// Largest step counts per ray.
pub const MAX_VIEW_STEPS: f64 = 10_000.0;
/// Largest `render.light_steps`.
pub const MAX_LIGHT_STEPS: f64 = 1_000.0;
/// Largest `render.spp`.
pub const MAX_SPP: f64 = 1_000_000.0;
/// Largest `render.max_bounces`.
pub const MAX_BOUNCES: f64 = 10_000_000.0;
/// Largest animation time (s).
pub const MAX_TIME: f64 = 1.0e7;

static PARAMS: LazyLock<Vec<ParamSpec>> = LazyLock::new(|| {
    vec![
        int!(
            "render.width",
            render.width,
            u32,
            Range::closed(1.0, MAX_IMAGE_SIDE),
            "px",
            "Image width."
        ),
        int!(
            "render.height",
            render.height,
            u32,
            Range::closed(1.0, MAX_IMAGE_SIDE),
            "px",
            "Image height."
        ),
        choice!(
            "render.integrator",
            render.integrator,
            Integrator,
            "Integrator: `fast` (default, what the viewer uses), `seed` (the original design's marcher), `reference` (converged single scattering), `path` (unbiased path tracer: all scattering orders, sky and terrain light; `render.spp` samples per pixel)."
        ),
        int!(
            "render.view_steps",
            render.view_steps,
            u32,
            Range::closed(1.0, MAX_VIEW_STEPS),
            "",
            "Steps along each view ray's interval in the cloud box (`seed`, `fast`; `reference` and `path` ignore it). `fast` takes more on long spans: a full frame's steps are at most 50 m long."
        ),
        int!(
            "render.light_steps",
            render.light_steps,
            u32,
            Range::closed(1.0, MAX_LIGHT_STEPS),
            "",
            "Steps of the light march toward the sun (`seed`); `fast`: its sun optical-depth grid has 16 columns per box width per step (8 steps: 128 columns; 16 to 256)."
        ),
        float!(
            "render.time",
            render.time,
            Range::closed(0.0, MAX_TIME),
            "s",
            "Seconds of cloud drift."
        ),
        boolean!(
            "render.skip_empty",
            render.skip_empty,
            "Debug: false turns off the exact skips (empty space, off-screen passes) to verify that they do not change the picture."
        ),
        boolean!(
            "render.temporal_reuse",
            render.temporal_reuse,
            "Interactive previews (`fast`) march one pixel of each 2 × 2 block per frame and reproject the other three from the last preview; full-quality frames never do."
        ),
        float!(
            "render.adaptive_tolerance",
            render.adaptive_tolerance,
            Range::closed(0.0, 1.0),
            "",
            "`fast`: march the clouds on a lattice of every 8th pixel of every 8th row (at 900 rows; every 4th at 450; every pixel below 224 rows), then fill in the rest level by level, interpolating a pixel from its neighbours where they agree within this relative tolerance (twice it at the finest level, whose pixels no later level reads) and its ray spans the same depth, and marching it where they do not; 0 marches every pixel. The viewer refines to 0 once the camera stops."
        ),
        boolean!(
            "render.antialias",
            render.antialias,
            "Full-quality frames (`fast`, `seed`, `reference`) draw the pixels on the terrain's silhouettes and occlusion edges at 4 × 4 sub-samples and average what each sees (terrain, sky, clouds): the 4 × 4 box-filtered picture there. false samples pixel centres only. Previews never do it."
        ),
        int!(
            "render.spp",
            render.spp,
            u32,
            Range::closed(1.0, MAX_SPP),
            "",
            "`path`: samples per pixel. Noise falls as 1/√spp; the viewer accumulates them progressively while the camera is still."
        ),
        int!(
            "render.max_bounces",
            render.max_bounces,
            u32,
            Range::closed(1.0, MAX_BOUNCES),
            "",
            "`path`: the most scattering events (in the clouds and on the ground) of one sample. Russian roulette after the 8th ends paths without bias; the default never truncates clouds of optical depth 100+ (1 = single scattering)."
        ),
        int!(
            "render.sample_seed",
            render.sample_seed,
            u32,
            Range::closed(0.0, u32::MAX as f64),
            "",
            "`path`: selects the random streams. The same seed gives the same picture on any thread count; two seeds give independent pictures (to average them, or to measure the noise)."
        ),
        float!(
            "render.exposure",
            render.exposure,
            Range::left_open(0.0, 1.0e4),
            "×",
            "Linear exposure before the tone map."
        ),
        vec3!(
            "camera.pivot",
            camera.pivot,
            Range::closed(-1.0e7, 1.0e7),
            "m",
            "Orbit pivot [x, y, z]."
        ),
        float!(
            "camera.distance",
            camera.distance,
            Range::closed(1.0, 1.0e6),
            "m",
            "Distance from the pivot."
        ),
        float!(
            "camera.yaw_deg",
            camera.yaw_deg,
            Range::closed(-36000.0, 36000.0),
            "°",
            "Yaw around +Y; 0 puts the camera on the +Z side looking toward −Z."
        ),
        float!(
            "camera.pitch_deg",
            camera.pitch_deg,
            Range::closed(-90.0, 90.0),
            "°",
            "Pitch; positive raises the camera and looks down. Clamped internally to ±89.9."
        ),
        float!(
            "camera.fov_y_deg",
            camera.fov_y_deg,
            Range::closed(1.0, 170.0),
            "°",
            "Vertical field of view."
        ),
        float!(
            "sun.azimuth_deg",
            sun.azimuth_deg,
            Range::closed(0.0, 360.0),
            "°",
            "0 toward +Z, 90 toward +X."
        ),
        float!(
            "sun.zenith_deg",
            sun.zenith_deg,
            Range::closed(0.0, 180.0),
            "°",
            "0 overhead, 90 on the horizon, >90 below it."
        ),
        float!(
            "sun.intensity",
            sun.intensity,
            Range::closed(0.0, 1.0e6),
            "irradiance",
            "Sun irradiance (linear) outside the atmosphere."
        ),
        vec3!(
            "sun.color",
            sun.color,
            Range::closed(0.0, 1.0e3),
            "linear RGB",
            "Sun colour, multiplies the intensity."
        ),
        boolean!("clouds.enabled", clouds.enabled, "Draw the cloud layer."),
        choice!(
            "clouds.shape",
            clouds.shape,
            CloudShape,
            "`worley`: procedural clouds; `uniform`: the whole box has extinction `clouds.density` (coverage ignored); `grid`: the static grid of `clouds.grid` (coverage, wind and the box keys do not apply, except that `clouds.altitude` seats a `.vdb` grid)."
        ),
        float!(
            "clouds.altitude",
            clouds.altitude,
            Range::closed(-1.0e5, 1.0e5),
            "m",
            "Height of the layer's bottom."
        ),
        float!(
            "clouds.thickness",
            clouds.thickness,
            Range::left_open(0.0, 1.0e5),
            "m",
            "Height of the layer box."
        ),
        float!(
            "clouds.extent",
            clouds.extent,
            Range::left_open(0.0, 1.0e6),
            "m",
            "Width of the layer box: x and z in [−extent/2, +extent/2]."
        ),
        boolean!(
            "clouds.horizon",
            clouds.horizon,
            "Procedural clouds: the layer goes on beyond the box to the horizon (at least 150 km around the origin, on the curved planet of `terrain.planet_radius_m`), marched with steps that grow with distance (`path` tracks it exactly) and varied by the weather map (`clouds.weather`); the box keeps its full-quality light. Off: the box alone, its density fading out at its walls. The bundled scenes but `patch` turn it on."
        ),
        float!(
            "clouds.weather",
            clouds.weather,
            Range::closed(0.0, 1.0),
            "",
            "How strongly a low-frequency weather map (features of tens of km, drifting with the wind) varies the clouds of `clouds.horizon` across the layer: 0 = the same field everywhere, 1 = clear regions beside dense ones."
        ),
        float!(
            "clouds.coverage",
            clouds.coverage,
            Range::closed(0.0, 1.0),
            "",
            "How much of the layer is cloud: 0 clear sky, 1 overcast."
        ),
        float!(
            "clouds.density",
            clouds.density,
            Range::closed(0.0, 10.0),
            "1/m",
            "Extinction σt at full noise density."
        ),
        float!(
            "clouds.albedo",
            clouds.albedo,
            Range::closed(0.0, 1.0),
            "",
            "Single-scattering albedo: σs = albedo · σt."
        ),
        float!(
            "clouds.phase_g",
            clouds.phase_g,
            Range::open(-1.0, 1.0),
            "",
            "Henyey–Greenstein asymmetry g."
        ),
        float!(
            "clouds.wind_speed",
            clouds.wind_speed,
            Range::closed(0.0, 1000.0),
            "m/s",
            "Drift speed of the clouds."
        ),
        float!(
            "clouds.wind_dir_deg",
            clouds.wind_dir_deg,
            Range::closed(0.0, 360.0),
            "°",
            "Direction the wind blows toward (0 toward +Z, 90 toward +X)."
        ),
        float!(
            "clouds.ambient",
            clouds.ambient,
            Range::closed(0.0, 100.0),
            "×",
            "Sky ambient in the clouds (art term); 0 = none."
        ),
        boolean!(
            "clouds.multiscatter",
            clouds.multiscatter,
            "Multiple scattering: light scattered more than once, traced from the sun by photons onto a grid (every order; `path` is its reference, `fast`, `reference` and `seed` use it). Off: single scattering only."
        ),
        int!(
            "clouds.multiscatter_photons",
            clouds.multiscatter_photons,
            u32,
            Range::closed(1000.0, 100_000_000.0),
            "",
            "Photons traced for `clouds.multiscatter` when the sun or the clouds change (a camera move reuses them): more is less noise (the error falls about as 1/√photons) for proportionally more time; previews trace an eighth on a grid twice as coarse."
        ),
        boolean!(
            "clouds.powder",
            clouds.powder,
            "Powder / dark-edge term (art term)."
        ),
        int!(
            "clouds.seed",
            clouds.seed,
            u32,
            Range::closed(0.0, u32::MAX as f64),
            "",
            "Seed of the cloud noise."
        ),
        float!(
            "clouds.noise_scale",
            clouds.noise_scale,
            Range::closed(100.0, 1.0e6),
            "m",
            "World period of the base cloud noise."
        ),
        float!(
            "clouds.detail",
            clouds.detail,
            Range::closed(0.0, 1.0),
            "",
            "Erosion of the cloud edges by detail noise."
        ),
        ParamSpec {
            key: "clouds.grid",
            kind: Kind::Path {
                exts: &["vol", "vdb"],
            },
            unit: "",
            doc: "Density grid for `shape = \"grid\"`: Mitsuba's `.vol` (σt in 1/m over its own box, e.g. from `cloudscape export-volume`) or OpenVDB's `.vdb` (the float grid named `density`, else the first float grid; its bottom at `clouds.altitude`, centred over the origin); relative paths are relative to the scene file.",
            get: |s| ParamValue::Text(s.clouds.grid.clone()),
            set: |s, v| {
                if let ParamValue::Text(t) = v {
                    s.clouds.grid = t;
                }
            },
        },
        float!(
            "clouds.grid_scale_m",
            clouds.grid_scale_m,
            Range::left_open(0.0, 1.0e6),
            "m",
            "Metres per unit of a `.vdb` file's world space (its voxel size × this is the cell size)."
        ),
        choice!(
            "clouds.grid_up",
            clouds.grid_up,
            GridUp,
            "The axis of a `.vdb` file that points up: `y` (Houdini, EmberGen) or `z` (Blender)."
        ),
        float!(
            "clouds.grid_density_scale",
            clouds.grid_density_scale,
            Range::closed(0.0, 1.0e6),
            "1/m",
            "σt per unit of the grid file's values: a `.vdb` density of 1, or a `.vol` value of 1 (1/m), becomes this extinction."
        ),
        boolean!("terrain.enabled", terrain.enabled, "Draw the terrain."),
        int!(
            "terrain.seed",
            terrain.seed,
            u32,
            Range::closed(0.0, u32::MAX as f64),
            "",
            "Seed of the terrain noise."
        ),
        float!(
            "terrain.extent",
            terrain.extent,
            Range::left_open(0.0, 1.0e6),
            "m",
            "Side of the square terrain patch."
        ),
        int!(
            "terrain.resolution",
            terrain.resolution,
            u32,
            Range::closed(1.0, MAX_TERRAIN_RESOLUTION),
            "quads",
            "Grid resolution: quads per side (2 triangles each)."
        ),
        float!(
            "terrain.relief",
            terrain.relief,
            Range::closed(0.0, 1.0e4),
            "m",
            "Height range of the hills."
        ),
        float!(
            "terrain.frequency",
            terrain.frequency,
            Range::left_open(0.0, 1.0),
            "1/m",
            "Base frequency of the Perlin fBm."
        ),
        int!(
            "terrain.octaves",
            terrain.octaves,
            u32,
            Range::closed(1.0, 12.0),
            "",
            "fBm octaves."
        ),
        vec3!(
            "terrain.color",
            terrain.color,
            Range::closed(0.0, 1.0),
            "linear RGB",
            "Colour of grass: gentle slopes between the sea level and the snow line (albedo = diffuse × color)."
        ),
        float!(
            "terrain.diffuse",
            terrain.diffuse,
            Range::closed(0.0, 1.0),
            "",
            "Diffuse reflectance k_d of every material (albedo = diffuse × its colour)."
        ),
        ParamSpec {
            key: "terrain.heightmap",
            kind: Kind::Path {
                exts: &["png", "tif", "tiff"],
            },
            unit: "",
            doc: "Heights from a file instead of the Perlin noise: a grayscale PNG (16 or 8 bits) or a GeoTIFF DEM (one band), sampled bilinearly; relative paths are relative to the scene file.",
            get: |s| ParamValue::Text(s.terrain.heightmap.clone()),
            set: |s, v| {
                if let ParamValue::Text(t) = v {
                    s.terrain.heightmap = t;
                }
            },
        },
        float!(
            "terrain.heightmap_extent_m",
            terrain.heightmap_extent_m,
            Range::closed(0.0, 1.0e6),
            "m",
            "Side of the square the heightmap covers (its longer side), centred on the origin, north (row 0) toward −Z; 0 = `terrain.extent`."
        ),
        float!(
            "terrain.height_scale_m",
            terrain.height_scale_m,
            Range::closed(0.0, 1.0e5),
            "m",
            "Metres per heightmap unit: a PNG sample at full scale is this high, a GeoTIFF sample is multiplied by it; 0 = automatic (`terrain.relief` for a PNG, 1 for a GeoTIFF in metres)."
        ),
        vec3!(
            "terrain.rock_color",
            terrain.rock_color,
            Range::closed(0.0, 1.0),
            "linear RGB",
            "Colour of steep slopes (albedo = diffuse × rock_color)."
        ),
        float!(
            "terrain.rock_slope_deg",
            terrain.rock_slope_deg,
            Range::closed(0.0, 90.0),
            "°",
            "Slope at which grass turns to rock, blended over ±4°; 90 = no rock."
        ),
        vec3!(
            "terrain.snow_color",
            terrain.snow_color,
            Range::closed(0.0, 1.0),
            "linear RGB",
            "Colour above the snow line (albedo = diffuse × snow_color)."
        ),
        float!(
            "terrain.snow_line_m",
            terrain.snow_line_m,
            Range::closed(-1.0e5, 1.0e5),
            "m",
            "Height above which the ground is snow, blended over ±40 m, except on slopes steeper than 45° (the default lies above the bundled scenes' hills)."
        ),
        boolean!(
            "terrain.water",
            terrain.water,
            "Flood the ground below `terrain.sea_level_m` with a flat water surface."
        ),
        vec3!(
            "terrain.water_color",
            terrain.water_color,
            Range::closed(0.0, 1.0),
            "linear RGB",
            "Colour of the water surface (albedo = diffuse × water_color)."
        ),
        float!(
            "terrain.sea_level_m",
            terrain.sea_level_m,
            Range::closed(-1.0e5, 1.0e5),
            "m",
            "Height of the water surface of `terrain.water` (a DEM's sea is at 0 m)."
        ),
        boolean!(
            "terrain.lod",
            terrain.lod,
            "Draw the terrain to the horizon in levels of detail around the camera, within 1 px of the full-resolution ground (`terrain.extent` and `terrain.resolution` then shape only `export-terrain`'s mesh; `path` traces the same ground to the horizon in nested lattices). The bundled scenes but `patch` turn it on."
        ),
        float!(
            "terrain.planet_radius_m",
            terrain.planet_radius_m,
            Range::closed(0.0, 1.0e9),
            "m",
            "Radius of the planet the terrain of `terrain.lod` bends with, tangent to the ground plane at the origin; 0 = flat."
        ),
        choice!(
            "sky.model",
            sky.model,
            SkyModel,
            "`atmosphere`: daylight sky, sun attenuation, ambient; `black`: black background, no ambient, unattenuated sun."
        ),
        float!(
            "sky.haze",
            sky.haze,
            Range::closed(0.0, 10.0),
            "×",
            "Aerosol amount of the atmosphere (1 = clear day)."
        ),
        boolean!(
            "sky.aerial_perspective",
            sky.aerial_perspective,
            "`atmosphere`: the air between the eye and the terrain and clouds dims them and scatters sunlight and skylight in front of them, as the sky's air does, so distance fades to the sky's colour; false draws them as if through a vacuum."
        ),
    ]
});

/// All public scene keys, in file order.
pub fn params() -> &'static [ParamSpec] {
    &PARAMS
}

/// Sets one key from a typed value, with validation.
pub fn set(scene: &mut Scene, key: &str, value: ParamValue) -> Result<(), ValueError> {
    let spec = find(key).ok_or_else(|| ValueError::UnknownKey { key: key.into() })?;
    let value = match (&spec.kind, value) {
        // Integers are accepted where a float is expected.
        (Kind::Float(_), ParamValue::Int(i)) => ParamValue::Float(i as f64),
        (_, v) => v,
    };
    spec.check(&value)?;
    (spec.set)(scene, value);
    Ok(())
}

/// "unknown key `x`", with the nearest valid key when one is close.
pub fn unknown_key_message(key: &str) -> String {
    match nearest_key(key) {
        Some(k) => format!("unknown key `{key}` (did you mean `{k}`?)"),
        None => format!("unknown key `{key}`"),
    }
}

/// The README's scene reference, generated from this registry.
pub fn markdown_table() -> String {
    let defaults = Scene::default();
    let mut out =
        String::from("| key | type / range | unit | default | meaning |\n|---|---|---|---|---|\n");
    for p in params() {
        out.push_str(&format!(
            "| `{}` | {} | {} | `{}` | {} |\n",
            p.key,
            p.kind.allowed(),
            p.unit,
            (p.get)(&defaults),
            p.doc
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_default_is_within_its_range() {
        let s = Scene::default();
        for p in params() {
            p.check(&(p.get)(&s)).unwrap();
        }
    }

    #[test]
    fn set_get_round_trip_every_key() {
        let mut s = Scene::default();
        for p in params() {
            let v = (p.get)(&s);
            set(&mut s, p.key, v.clone()).unwrap();
            assert_eq!((p.get)(&s), v, "{}", p.key);
        }
    }

    #[test]
    fn nearest_key_suggests() {
        assert_eq!(nearest_key("clouds.densty"), Some("clouds.density"));
        assert_eq!(nearest_key("zzzzzzzzzzzzzzzzzz"), None);
    }

    #[test]
    fn ranges_reject_out_of_range_and_nan() {
        let mut s = Scene::default();
        assert!(set(&mut s, "clouds.phase_g", ParamValue::Float(1.0)).is_err());
        assert!(set(&mut s, "clouds.phase_g", ParamValue::Float(0.9999)).is_ok());
        assert!(set(&mut s, "clouds.density", ParamValue::Float(f64::NAN)).is_err());
        assert!(set(&mut s, "camera.fov_y_deg", ParamValue::Int(170)).is_ok());
        assert!(set(&mut s, "camera.fov_y_deg", ParamValue::Float(170.5)).is_err());
    }
}
