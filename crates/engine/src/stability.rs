//! The numerical-stability battery: stiff and extreme cases, each checked with numbers against
//! a closed form, a converged result or a physical bound. `cloudscape stability` prints the
//! table; `cargo test` runs the same cases (`tests/stability.rs`).
//!
//! Every integrator but `seed` (the design's baseline, kept as it was) must pass every case.

use glam::Vec3;
use serde::Serialize;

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
    pub name: String,
    pub params: String,
    /// Every value finite (no NaN, no infinity).
    pub finite: bool,
    /// Smallest and largest value checked (radiance, or the quantity named in `params`).
    pub min: f64,
    pub max: f64,
    /// Error against the closed form / converged result, where there is one.
    pub error: Option<f64>,
    /// The bound the error must stay under.
    pub bound: Option<f64>,
    pub pass: bool,
}

/// The whole battery.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub cases: Vec<CaseResult>,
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
        .flat_map(|p| p.to_array())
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
    let mut s = Scene::bundled_default();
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
        to_sun: Vec3::Y,
        sun_irradiance: Vec3::splat(e),
        albedo,
        g,
        ambient: Vec3::ZERO,
        multiscatter: false,
        powder: false,
        view_steps: steps,
        light_steps: 8,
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

fn stiff_media(out: &mut Vec<CaseResult>) {
    for integrator in [Integrator::Fast, Integrator::Reference] {
        let steps_list: &[u32] = if integrator == Integrator::Fast {
            &[1, 3, 64, 10_000]
        } else {
            &[1]
        };
        let mut values = Vec::new();
        let mut worst = 0.0f64;
        let mut monotone = true;
        for &steps in steps_list {
            let mut prev: Option<(f32, f32)> = None;
            for sigma in [1e-6f32, 1e-4, 1e-2, 0.1, 1.0, 10.0] {
                let (l, t, expect) = uniform_ray(integrator, sigma, 1000.0, 0.05, steps);
                values.push(l as f64);
                values.push(t as f64);
                let rel = ((l - expect) / expect).abs() as f64;
                worst = worst.max(if rel.is_finite() { rel } else { f64::INFINITY });
                // Denser: never more transmissive, never brighter behind (T · background).
                if let Some((_, pt)) = prev {
                    monotone &= t <= pt;
                }
                // Bound: single scattering with T_sun ≤ 1 can never exceed E·albedo·p.
                monotone &= l <= 2.0 * 0.9 * henyey_greenstein(0.7, 0.0) * 1.0001;
                prev = Some((l, t));
            }
        }
        out.push(
            Case {
                name: "stiff media: uniform box, closed form",
                params: format!(
                    "{}; σt 1e-6…10 /m over 1 km; view_steps {:?} (τ per step 1e-7…1e4)",
                    integrator.as_str(),
                    steps_list
                ),
                values,
                error: Some(worst),
                bound: Some(0.01),
                extra_ok: monotone,
            }
            .finish(),
        );
    }
}

fn phase_function(out: &mut Vec<CaseResult>) {
    let mut worst = 0.0f64;
    let mut values = Vec::new();
    for g in [-0.9999f32, -0.999, -0.9, -0.5, 0.0, 0.5, 0.9, 0.999, 0.9999] {
        let n = 400_000;
        let (mut m0, mut m1) = (0.0f64, 0.0f64);
        for k in 0..n {
            let (u0, u1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
            let (a, b) = (1.0 - 2.0 * u0.powi(3), 1.0 - 2.0 * u1.powi(3));
            let (a, b) = if g < 0.0 { (-a, -b) } else { (a, b) };
            let mu = 0.5 * (a + b);
            let p = henyey_greenstein(g, mu as f32) as f64;
            values.push(p);
            m0 += 2.0 * std::f64::consts::PI * p * (a - b).abs();
            m1 += 2.0 * std::f64::consts::PI * p * mu * (a - b).abs();
        }
        if g.abs() <= 0.999 {
            worst = worst.max((m0 - 1.0).abs()).max((m1 - g as f64).abs());
        }
    }
    let parse = |g: &str| parse_scene(&format!("[clouds]\nphase_g = {g}\n"), "case").is_ok();
    let contract =
        !parse("1.0") && !parse("-1.0") && !parse("1.5") && parse("0.9999") && parse("-0.9999");
    out.push(
        Case {
            name: "phase function: HG normalised, mean cosine g",
            params:
                "g −0.9999…0.9999; |∫p dΩ − 1| and |⟨cos⟩ − g| for |g| ≤ 0.999; g = ±1, 1.5 refused"
                    .into(),
            values,
            error: Some(worst),
            bound: Some(1e-3),
            extra_ok: contract,
        }
        .finish(),
    );
}

fn sun_positions(out: &mut Vec<CaseResult>) {
    for integrator in ["fast", "reference"] {
        let (w, h) = if integrator == "reference" {
            (16, 12)
        } else {
            (48, 36)
        };
        let mut values = Vec::new();
        let mut ok = true;
        for zenith in [0.0, 45.0, 89.9, 90.0, 90.1, 135.0, 180.0] {
            let base = [
                format!("render.integrator={integrator}"),
                format!("sun.zenith_deg={zenith}"),
            ];
            let s = small(&base.iter().map(String::as_str).collect::<Vec<_>>(), w, h);
            let f = render(&s);
            values.extend(frame_values(&f));
            if zenith > 90.3 {
                ok &= f.stats.light_samples == 0;
                // Physical mode below the horizon: no light at all.
                let dark = small(
                    &[
                        &base.iter().map(String::as_str).collect::<Vec<_>>()[..],
                        &[
                            "sky.model=black",
                            "clouds.ambient=0",
                            "clouds.multiscatter=false",
                        ],
                    ]
                    .concat(),
                    w,
                    h,
                );
                ok &= render(&dark).radiance.iter().all(|p| *p == Vec3::ZERO);
            }
        }
        let a0 = render(&small(
            &[
                &format!("render.integrator={integrator}"),
                "sun.azimuth_deg=0",
            ],
            w,
            h,
        ));
        let a360 = render(&small(
            &[
                &format!("render.integrator={integrator}"),
                "sun.azimuth_deg=360",
            ],
            w,
            h,
        ));
        let wrap = rel_rmse(&a0, &a360);
        out.push(
            Case {
                name: "sun: zenith 0…180, azimuth wrap",
                params: format!(
                    "{integrator}; zenith 0, 45, 89.9, 90, 90.1, 135, 180; below horizon: no light samples, black in physical mode; error = azimuth 0 vs 360"
                ),
                values,
                error: Some(wrap),
                bound: Some(1e-5),
                extra_ok: ok,
            }
            .finish(),
        );
    }
    // Smooth through the horizon with the default sky: the sun's disk sets between zenith
    // 89.73° and 90.27°; a jump would make one step dominate. Steps of 0.025° across it.
    let zs: Vec<f64> = (0..=24).map(|k| 89.7 + 0.025 * k as f64).collect();
    let means: Vec<f64> = zs
        .iter()
        .map(|z| mean(&render(&small(&[&format!("sun.zenith_deg={z}")], 48, 36))))
        .collect();
    let steps: Vec<f64> = means.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    let largest = steps.iter().copied().fold(0.0, f64::max);
    let mean_step = steps.iter().sum::<f64>() / steps.len() as f64;
    let decreasing = means.windows(2).all(|w| w[1] <= w[0] * 1.0001);
    out.push(
        Case {
            name: "sun: smooth through the horizon (default sky)",
            params: format!(
                "zenith 89.7…90.3 in 0.025° steps; frame mean {:.3e} → {:.3e}, never rising; error = largest step / mean step",
                means[0],
                means[means.len() - 1]
            ),
            values: means,
            error: Some(largest / mean_step.max(1e-30)),
            bound: Some(2.5),
            extra_ok: decreasing,
        }
        .finish(),
    );
    // Grazing light path through a 20 km uniform layer: bounded and convergent.
    let mut c = Scene::default().clouds;
    c.shape = CloudShape::Uniform;
    c.density = 0.001;
    c.extent = 20_000.0;
    let m = CloudMedium::new(&c, 0.0, None);
    let z = 89.9f32.to_radians();
    let to_sun = Vec3::new(z.sin(), z.cos(), 0.0);
    let p = Vec3::new(-9000.0, c.altitude as f32 + 10.0, 0.0);
    let taus: Vec<f64> = [16.0f32, 8.0, 4.0, 2.0]
        .iter()
        .map(|st| {
            march_fine(
                &m,
                p,
                to_sun,
                FineMarch {
                    max_step_m: *st,
                    max_step_tau: f32::INFINITY,
                    tau_cutoff: f32::INFINITY,
                },
            )
            .0 as f64
        })
        .collect();
    // Exact: the path to the box exit (through the far side wall or the top).
    let exit = m
        .bounds
        .intersect(
            &Ray {
                origin: p,
                dir: to_sun,
            },
            f32::INFINITY,
        )
        .map_or(0.0, |r| r.1) as f64;
    let exact = 0.001 * exit;
    let err = taus
        .iter()
        .map(|t| (t - exact).abs() / exact)
        .fold(0.0, f64::max);
    out.push(
        Case {
            name: "sun: grazing light path (zenith 89.9°)",
            params: format!(
                "uniform 20 km layer, σt 1e-3; light steps 16…2 m; exact τ = {exact:.3}"
            ),
            values: taus,
            error: Some(err),
            bound: Some(1e-3),
            extra_ok: true,
        }
        .finish(),
    );
}

fn cameras(out: &mut Vec<CaseResult>) {
    let cases: &[(&str, &[&str])] = &[
        (
            "inside the cloud box",
            &[
                "camera.pivot=[0,2000,0]",
                "camera.distance=50",
                "camera.pitch_deg=5",
            ],
        ),
        (
            "exactly on the box's top face",
            &[
                "camera.pivot=[0,2700,0]",
                "camera.distance=1",
                "camera.pitch_deg=0",
            ],
        ),
        (
            "1e6 m away",
            &["camera.distance=1000000", "camera.fov_y_deg=2"],
        ),
        ("pitch at the clamp (+90)", &["camera.pitch_deg=90"]),
        (
            "pitch at the clamp (−90)",
            &["camera.pitch_deg=-90", "camera.pivot=[0,6000,0]"],
        ),
        ("fov 1°", &["camera.fov_y_deg=1"]),
        ("fov 170°", &["camera.fov_y_deg=170"]),
        (
            "terrain crossing the near plane",
            &[
                "camera.pivot=[0,150,0]",
                "camera.distance=1",
                "camera.pitch_deg=-10",
            ],
        ),
        (
            "rays parallel to box faces",
            &[
                "camera.pivot=[0,1500,0]",
                "camera.distance=8000",
                "camera.pitch_deg=0",
                "camera.yaw_deg=0",
            ],
        ),
    ];
    for integrator in ["fast", "reference"] {
        let mut values = Vec::new();
        let mut ok = true;
        let mut names = Vec::new();
        for (name, o) in cases {
            // Odd sizes: the centre row and column are exactly parallel to box faces at yaw 0,
            // pitch 0.
            let (w, h) = if integrator == "reference" {
                (13, 9)
            } else {
                (41, 31)
            };
            let s = small(
                &[&[&format!("render.integrator={integrator}") as &str][..], o].concat(),
                w,
                h,
            );
            let f = render(&s);
            ok &= physical(&f);
            values.extend(frame_values(&f));
            names.push(*name);
        }
        out.push(
            Case {
                name: "camera: extreme positions and lenses",
                params: format!("{integrator}; {}", names.join("; ")),
                values,
                error: None,
                bound: None,
                extra_ok: ok,
            }
            .finish(),
        );
    }
    // The slab test itself on a ray exactly in a face plane and parallel to two faces.
    let b = Aabb::new(Vec3::ZERO, Vec3::ONE);
    let on_face = b.intersect(
        &Ray {
            origin: Vec3::new(-1.0, 0.0, 0.5),
            dir: Vec3::X,
        },
        f32::INFINITY,
    );
    let outside = b.intersect(
        &Ray {
            origin: Vec3::new(-1.0, 2.0, 0.5),
            dir: Vec3::X,
        },
        f32::INFINITY,
    );
    out.push(
        Case {
            name: "camera: slab test with rays parallel to faces",
            params:
                "ray in the face plane y = 0: hit [1, 2]; ray outside the y slab: miss (0·∞ trap)"
                    .into(),
            values: on_face
                .map(|(a, b)| vec![a as f64, b as f64])
                .unwrap_or_default(),
            error: None,
            bound: None,
            extra_ok: on_face == Some((1.0, 2.0)) && outside.is_none(),
        }
        .finish(),
    );
}

fn sizes_and_geometry(out: &mut Vec<CaseResult>) {
    let mut values = Vec::new();
    let mut ok = true;
    for (w, h) in [(1, 1), (1, 4000), (4000, 1)] {
        let f = render(&small(&[], w, h));
        ok &= f.radiance.len() == (w * h) as usize;
        values.extend(frame_values(&f));
    }
    let huge = render(&small(
        &[
            "clouds.extent=1000000",
            "terrain.extent=1000000",
            "camera.distance=900000",
        ],
        32,
        24,
    ));
    values.extend(frame_values(&huge));
    let refused = [
        "clouds.thickness=0",
        "clouds.extent=0",
        "terrain.extent=0",
        "render.width=0",
    ]
    .iter()
    .all(|o| apply_override(&mut Scene::default(), o).is_err());
    // Degenerate and sliver triangles through the rasterizer.
    let view = crate::camera::View::new(&Scene::default().camera, 64, 48);
    let e = view.eye + view.forward * 100.0;
    let (r, u) = (view.right, view.up);
    let pos = vec![
        e,
        e + r,
        e + r * 2.0,
        e,
        e + r * 40.0 + u * 1e-4,
        e + u * 30.0,
        e,
        e,
        e,
    ];
    let mut color = vec![Vec3::ZERO; 64 * 48];
    let mut depth = vec![0.0; 64 * 48];
    crate::raster::rasterize(
        &view,
        &pos,
        &vec![Vec3::ONE; pos.len()],
        &[[0, 1, 2], [3, 4, 5], [6, 7, 8]],
        crate::raster::RasterTarget {
            width: 64,
            height: 48,
            color: &mut color,
            inv_depth: &mut depth,
        },
    );
    ok &= depth.iter().all(|d| d.is_finite() && *d >= 0.0) && color.iter().all(|c| c.is_finite());
    out.push(
        Case {
            name: "geometry and sizes",
            params: "1×1, 1×4000, 4000×1 images; 1e6 m extents; zero thickness/extent/width refused; degenerate and sliver triangles".into(),
            values,
            error: None,
            bound: None,
            extra_ok: ok && refused,
        }
        .finish(),
    );
}

fn time(out: &mut Vec<CaseResult>) {
    // Wind 10 m/s toward +X; base period 5300 m, detail 1000 m: both wrap every 5300 s.
    let o = [
        "clouds.wind_speed=10",
        "clouds.wind_dir_deg=90",
        "clouds.noise_scale=5300",
    ];
    let at = |t: f64| {
        render(&small(
            &[&o[..], &[&format!("render.time={t}") as &str]].concat(),
            48,
            36,
        ))
    };
    let late = at(1.0e7);
    let one_period_earlier = at(1.0e7 - 5300.0);
    let start = at(1.0e7 - 5300.0 * 1886.0);
    let mut values = frame_values(&late);
    values.extend(frame_values(&one_period_earlier));
    let err = rel_rmse(&late, &one_period_earlier).max(rel_rmse(&start, &late));
    // Smooth drift: one second later the frame changes a little, not a lot.
    let step = rel_rmse(&at(1.0e7 - 1.0), &late);
    out.push(
        Case {
            name: "time: drift wraps by the texture period",
            params: format!("t = 1e7 s vs t − 5300 s and vs t ≈ 4.2e3 s (one and 1886 periods); 1 s of drift changes the frame by {step:.4}"),
            values,
            error: Some(err),
            bound: Some(1e-3),
            extra_ok: step > 0.0 && step < 0.1,
        }
        .finish(),
    );
}

fn convergence(out: &mut Vec<CaseResult>) {
    let reference = render(&small(&["render.integrator=reference"], 32, 24));
    let steps = [8u32, 16, 32, 64];
    let errors: Vec<f64> = steps
        .iter()
        .map(|n| {
            rel_rmse(
                &render(&small(&[&format!("render.view_steps={n}")], 32, 24)),
                &reference,
            )
        })
        .collect();
    // Observed order: least-squares slope of log error against log steps.
    let (xs, ys): (Vec<f64>, Vec<f64>) = steps
        .iter()
        .zip(&errors)
        .map(|(n, e)| ((*n as f64).ln(), e.max(1e-12).ln()))
        .unzip();
    let (mx, my) = (xs.iter().sum::<f64>() / 4.0, ys.iter().sum::<f64>() / 4.0);
    let slope = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - mx) * (y - my))
        .sum::<f64>()
        / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
    let never_worse = errors.windows(2).all(|w| w[1] <= w[0] * 1.05);
    out.push(
        Case {
            name: "convergence of `fast` toward `reference`",
            params: format!(
                "view_steps {steps:?}: rel. RMSE {:?}; observed order {:.2}",
                errors
                    .iter()
                    .map(|e| (e * 1e4).round() / 1e4)
                    .collect::<Vec<_>>(),
                -slope
            ),
            values: errors.clone(),
            error: errors.last().copied(),
            bound: Some(0.05),
            extra_ok: never_worse,
        }
        .finish(),
    );
    // Stiff case: refining never makes it worse.
    let stiff: Vec<f64> = [1u32, 4, 16, 64]
        .iter()
        .map(|n| {
            let (l, _, e) = uniform_ray(Integrator::Fast, 1.0, 1000.0, 3.0, *n);
            ((l - e) / e).abs() as f64
        })
        .collect();
    out.push(
        Case {
            name: "convergence: refining a stiff case never hurts",
            params: format!(
                "fast, σt = 1 /m, steps 1, 4, 16, 64: rel. errors {:?}",
                stiff.iter().map(|e| format!("{e:.1e}")).collect::<Vec<_>>()
            ),
            values: stiff.clone(),
            error: stiff.iter().copied().reduce(f64::max),
            bound: Some(0.01),
            extra_ok: stiff.windows(2).all(|w| w[1] <= w[0] + 1e-6),
        }
        .finish(),
    );
}

fn reference_convergence(out: &mut Vec<CaseResult>) {
    let s = small(&["render.integrator=reference"], 16, 12);
    let at = |r: f32| {
        let mut m = RenderManager::new();
        m.reference_refinement = r;
        m.render(&s)
    };
    let (f1, f2, f4) = (at(1.0), at(2.0), at(4.0));
    let (d1, d2) = (rel_rmse(&f1, &f4), rel_rmse(&f2, &f4));
    let order = if d2 > 0.0 && d1 > 0.0 {
        (d1 / d2).log2()
    } else {
        f64::INFINITY
    };
    out.push(
        Case {
            name: "convergence of `reference` under step refinement",
            params: format!(
                "steps ÷1, ÷2 vs ÷4: rel. RMSE {d1:.2e}, {d2:.2e}; observed order {order:.2}"
            ),
            values: frame_values(&f1),
            error: Some(d1),
            bound: Some(1e-3),
            extra_ok: d2 <= d1 * 1.05,
        }
        .finish(),
    );
}

fn accepted_extremes(out: &mut Vec<CaseResult>) {
    let overrides: &[&str] = &[
        "clouds.density=1e-6",
        "clouds.density=10",
        "clouds.phase_g=0.9999",
        "clouds.phase_g=-0.9999",
        "clouds.albedo=0",
        "sun.intensity=0",
        "camera.pitch_deg=89.999",
        "camera.pitch_deg=-89.999",
        "render.view_steps=1",
        "render.light_steps=1",
        "render.time=1e7",
        "sun.azimuth_deg=360",
    ];
    let mut values = Vec::new();
    let mut ok = true;
    for o in overrides {
        let mut s = small(&[], 24, 18);
        ok &= apply_override(&mut s, o).is_ok();
        let f = render(&s);
        ok &= physical(&f);
        values.extend(frame_values(&f));
    }
    out.push(
        Case {
            name: "accepted extremes render",
            params: overrides.join(", "),
            values,
            error: None,
            bound: None,
            extra_ok: ok,
        }
        .finish(),
    );
}

fn determinism(out: &mut Vec<CaseResult>) {
    let scenes = [
        small(&["camera.pivot=[0,2000,0]", "camera.distance=50"], 32, 24),
        small(&["sun.zenith_deg=89.9", "render.time=1e7"], 32, 24),
        small(
            &[
                "render.integrator=reference",
                "clouds.density=10",
                "clouds.shape=uniform",
            ],
            12,
            9,
        ),
        small(&["camera.fov_y_deg=170", "clouds.phase_g=0.9999"], 32, 24),
    ];
    let mut ok = true;
    for s in &scenes {
        match (render_threads(s, 1), render_threads(s, 2)) {
            (Some(a), Some(b)) => ok &= a.radiance == b.radiance,
            _ => ok = false,
        }
    }
    out.push(
        Case {
            name: "determinism on 1 and 2 threads",
            params: "camera in the box; grazing sun at t = 1e7 s; reference in σt = 10; fov 170° with g = 0.9999".into(),
            values: vec![],
            error: None,
            bound: None,
            extra_ok: ok,
        }
        .finish(),
    );
}

/// Runs every case.
pub fn run() -> Report {
    let mut cases = Vec::new();
    stiff_media(&mut cases);
    phase_function(&mut cases);
    sun_positions(&mut cases);
    cameras(&mut cases);
    sizes_and_geometry(&mut cases);
    time(&mut cases);
    convergence(&mut cases);
    reference_convergence(&mut cases);
    accepted_extremes(&mut cases);
    determinism(&mut cases);
    let all_pass = cases.iter().all(|c| c.pass);
    Report { cases, all_pass }
}

/// The report as a Markdown table.
pub fn markdown(report: &Report) -> String {
    let mut s = String::from(
        "| case | parameters | finite | min | max | error | bound | pass |\n|---|---|---|---|---|---|---|---|\n",
    );
    let num = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2e}"));
    for c in &report.cases {
        s.push_str(&format!(
            "| {} | {} | {} | {:.3e} | {:.3e} | {} | {} | {} |\n",
            c.name.replace('|', "\\|"),
            c.params.replace('|', "\\|"),
            if c.finite { "yes" } else { "NO" },
            c.min,
            c.max,
            num(c.error),
            num(c.bound),
            if c.pass { "pass" } else { "FAIL" }
        ));
    }
    s
}
