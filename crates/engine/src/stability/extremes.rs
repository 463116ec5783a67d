//! The cases on extreme inputs: sun positions through the horizon, extreme cameras and lenses,
//! degenerate sizes, huge times, the accepted extremes of every key, and determinism across
//! thread counts.

use super::*;

pub(super) fn sun_positions(out: &mut Vec<CaseResult>) {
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
            .tau as f64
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

pub(super) fn cameras(out: &mut Vec<CaseResult>) {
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
            "10 m above flat ground, facing the horizon",
            &[
                "terrain.relief=0",
                "camera.pivot=[0,10,0]",
                "camera.distance=1",
                "camera.pitch_deg=2",
            ],
        ),
        (
            "10 km up, looking down through the air",
            &[
                "camera.pivot=[0,10000,0]",
                "camera.distance=1",
                "camera.pitch_deg=60",
            ],
        ),
        (
            "terrain to the horizon, 10 m over the highest hills",
            &[
                "terrain.lod=true",
                "camera.pivot=[0,310,0]",
                "camera.distance=1",
                "camera.pitch_deg=1",
            ],
        ),
        (
            "terrain to the horizon from 10 km",
            &[
                "terrain.lod=true",
                "camera.pivot=[0,10000,0]",
                "camera.distance=1",
                "camera.pitch_deg=4",
            ],
        ),
        (
            "sun exactly on the horizon over the curved planet",
            &[
                "terrain.lod=true",
                "sun.zenith_deg=90",
                "camera.pivot=[0,1500,0]",
                "camera.distance=1",
                "camera.pitch_deg=2",
                "camera.yaw_deg=120",
            ],
        ),
        (
            "clouds to the horizon under a sun 5° up, from inside the layer",
            &[
                "terrain.lod=true",
                "clouds.horizon=true",
                "sun.zenith_deg=85",
                "camera.pivot=[0,2000,0]",
                "camera.distance=1",
                "camera.pitch_deg=0",
                "camera.yaw_deg=200",
            ],
        ),
        (
            "clouds to the horizon from 10 km, sun on the horizon",
            &[
                "terrain.lod=true",
                "clouds.horizon=true",
                "clouds.weather=1",
                "sun.zenith_deg=90",
                "camera.pivot=[30000,10000,0]",
                "camera.distance=1",
                "camera.pitch_deg=3",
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

pub(super) fn sizes_and_geometry(out: &mut Vec<CaseResult>) {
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

pub(super) fn time(out: &mut Vec<CaseResult>) {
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

pub(super) fn accepted_extremes(out: &mut Vec<CaseResult>) {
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

pub(super) fn determinism(out: &mut Vec<CaseResult>) {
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
