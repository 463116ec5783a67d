//! The numerical-stability battery: stiff and extreme cases, each checked with numbers against
//! a closed form, a converged result or a physical bound. `cloudscape stability` prints the
//! table; `cargo test` runs the same cases (`tests/stability.rs`).
//!
//! Every integrator but `seed` (the design's baseline, kept as it was) must pass every case.

mod extremes;
mod physics;

use glam::Vec3;
use serde::Serialize;

use extremes::{accepted_extremes, cameras, determinism, sizes_and_geometry, sun_positions, time};
use physics::{convergence, phase_function, reference_convergence, stiff_media};

use crate::math::{Aabb, Ray};
use crate::render::{Frame, RenderManager};
use crate::scene::parse::apply_override;
use crate::scene::{CloudShape, Integrator, Scene, parse_scene};
use crate::volume::density::CloudMedium;
use crate::volume::march::MarchContext;
use crate::volume::phase::henyey_greenstein;
use crate::volume::sun::{FineMarch, SunDepthGrid, march_fine};

/// One row of the report.
#[derive(Clone, Debug, Serialize)]
pub struct CaseResult {
    /// The case.
    pub name: String,
    /// Its parameters, as text.
    pub params: String,
    /// Every value finite (no NaN, no infinity).
    pub finite: bool,
    /// Smallest and largest value checked (radiance, or the quantity named in `params`).
    pub min: f64,
    /// Largest value checked.
    pub max: f64,
    /// Error against the closed form / converged result, where there is one.
    pub error: Option<f64>,
    /// The bound the error must stay under.
    pub bound: Option<f64>,
    /// Whether the case passed.
    pub pass: bool,
}

/// The whole battery.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Every case, in order.
    pub cases: Vec<CaseResult>,
    /// Whether every case passed.
    pub all_pass: bool,
}

struct Case<'a> {
    name: &'a str,
    params: String,
    values: Vec<f64>,
    error: Option<f64>,
    bound: Option<f64>,
    extra_ok: bool,
}

impl Case<'_> {
    fn finish(self) -> CaseResult {
        let finite = self.values.iter().all(|v| v.is_finite());
        let min = self.values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = self
            .values
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let within = match (self.error, self.bound) {
            (Some(e), Some(b)) => e.is_finite() && e <= b,
            _ => true,
        };
        CaseResult {
            name: self.name.to_string(),
            params: self.params,
            finite,
            min: if min.is_finite() { min } else { 0.0 },
            max: if max.is_finite() { max } else { 0.0 },
            error: self.error,
            bound: self.bound,
            pass: finite && within && self.extra_ok && min >= 0.0,
        }
    }
}

fn frame_values(f: &Frame) -> Vec<f64> {
    f.radiance
        .iter()
        .flat_map(glam::Vec3::to_array)
        .map(f64::from)
        .collect()
}

/// Every pixel finite and non-negative.
fn physical(f: &Frame) -> bool {
    f.radiance
        .iter()
        .all(|p| p.is_finite() && p.min_element() >= 0.0)
}

fn small(overrides: &[&str], w: u32, h: u32) -> Scene {
    let mut s = Scene::bundled_patch();
    s.render.width = w;
    s.render.height = h;
    s.terrain.resolution = 64;
    for o in overrides {
        // The battery's own overrides are valid by construction.
        if let Err(e) = apply_override(&mut s, o) {
            debug_assert!(false, "{e}");
        }
    }
    s
}

fn render(s: &Scene) -> Frame {
    RenderManager::new().render(s)
}

fn render_threads(s: &Scene, threads: usize) -> Option<Frame> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .ok()
        .map(|p| p.install(|| render(s)))
}

fn mean(f: &Frame) -> f64 {
    f.radiance
        .iter()
        .map(|p| p.element_sum() as f64)
        .sum::<f64>()
        / (3 * f.radiance.len().max(1)) as f64
}

fn rel_rmse(a: &Frame, b: &Frame) -> f64 {
    crate::output::compare(&a.radiance, &b.radiance, 1.0).rel_rmse
}

/// Uniform box under an overhead sun seen by a horizontal ray at depth `h` below the top over a
/// path `l`: returns (radiance, transmittance, closed-form radiance).
fn uniform_ray(integrator: Integrator, sigma: f32, l: f32, h: f32, steps: u32) -> (f32, f32, f32) {
    let mut c = Scene::default().clouds;
    c.shape = CloudShape::Uniform;
    c.density = sigma as f64;
    c.altitude = 0.0;
    c.thickness = 1000.0;
    c.extent = l as f64;
    let medium = CloudMedium::new(&c, 0.0, None);
    let grid = SunDepthGrid::build(&medium, Vec3::Y);
    let (g, albedo, e) = (0.7f32, 0.9f32, 2.0f32);
    let ctx = MarchContext {
        integrator,
        medium: &medium,
        sun_grid: Some(&grid),
        scattered: None,
        to_sun: Vec3::Y,
        sun_irradiance: Vec3::splat(e),
        albedo,
        g,
        ambient: Vec3::ZERO,
        multiscatter: false,
        powder: false,
        view_steps: steps,
        light_steps: 8,
        max_view_step_m: f32::INFINITY,
        horizon: None,
        reference_refinement: 1.0,
    };
    let ray = Ray {
        origin: Vec3::new(-l, 1000.0 - h, 0.0),
        dir: Vec3::X,
    };
    let Some((t0, t1)) = medium.bounds.intersect(&ray, f32::INFINITY) else {
        return (f32::NAN, f32::NAN, 0.0);
    };
    let r = ctx.march(&ray, t0, t1, 0.5);
    let expect =
        e * albedo * henyey_greenstein(g, 0.0) * (-sigma * h).exp() * -(-sigma * l).exp_m1();
    (r.radiance.x, r.transmittance, expect)
}

/// Runs every case.
pub fn run() -> Report {
    run_observed(&mut |_, _, _| {})
}

/// [`run`], telling `progress(done, total, next group)` before each group of cases and
/// `progress(total, total, "")` at the end.
pub fn run_observed(progress: &mut dyn FnMut(usize, usize, &str)) -> Report {
    type Group = fn(&mut Vec<CaseResult>);
    let groups: [(&str, Group); 10] = [
        ("stiff and thin media", stiff_media),
        ("phase function", phase_function),
        ("sun positions", sun_positions),
        ("cameras", cameras),
        ("sizes and geometry", sizes_and_geometry),
        ("time", time),
        ("convergence", convergence),
        ("reference convergence", reference_convergence),
        ("accepted extremes", accepted_extremes),
        ("determinism", determinism),
    ];
    let mut cases = Vec::new();
    for (k, (name, group)) in groups.iter().enumerate() {
        progress(k, groups.len(), name);
        group(&mut cases);
    }
    progress(groups.len(), groups.len(), "");
    let all_pass = cases.iter().all(|c| c.pass);
    Report { cases, all_pass }
}
