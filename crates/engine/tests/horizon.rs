//! The terrain to the horizon (`terrain.lod`): no cracks from any camera, one picture on any
//! thread count, the sky seen from the eye's altitude, and a horizon where the far ground
//! fades toward the sky.

use cloudscape::scene::Scene;
use cloudscape::scene::parse::apply_override;
use cloudscape::terrain::Ground;
use cloudscape::{Frame, RenderManager};

fn scene(overrides: &[&str]) -> Scene {
    let mut s = Scene::bundled_patch();
    s.terrain.lod = true;
    s.render.width = 264;
    s.render.height = 225;
    for o in overrides {
        apply_override(&mut s, o).unwrap();
    }
    s
}

/// `s` rendered by a fresh manager on a pool of `threads` threads.
fn render_on(threads: usize, s: &Scene) -> Frame {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| RenderManager::new().render(s))
}

fn luminance(c: glam::Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// A number in [0, 1) from a counter (splitmix64).
fn unit(k: u64) -> f64 {
    let mut z = k.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// Black sky, no clouds, terrain only: from 24 random cameras 50 m to 10 km up, pitched
/// −10° to 60°, every pixel below the terrain's silhouette in its column is terrain (the
/// ground is a heightfield, so what a column sees of it is one run from the bottom up).
#[test]
fn no_background_shows_through_the_terrain_from_any_camera() {
    for k in 0..24u64 {
        let height = 50.0 * (200.0f64).powf(unit(4 * k));
        let pitch = -10.0 + 70.0 * unit(4 * k + 1);
        let yaw = 360.0 * unit(4 * k + 2);
        let (x, z) = (
            40_000.0 * (unit(4 * k + 3) - 0.5),
            -0.7 * 40_000.0 * (unit(4 * k + 3) - 0.5),
        );
        let defaults = Scene::bundled_default();
        let ground = Ground::new(&defaults.terrain, None).bent(defaults.terrain.planet_radius_m);
        let y = ground.surface_y(x, z) + height;
        let s = scene(&[
            "sky.model=black",
            "clouds.enabled=false",
            &format!("camera.pivot=[{x},{y},{z}]"),
            "camera.distance=1",
            &format!("camera.pitch_deg={pitch}"),
            &format!("camera.yaw_deg={yaw}"),
        ]);
        let mut r = RenderManager::new();
        let f = r.render(&s);
        let layers = r.frame_layers(&s).expect("layers");
        let (w, h) = (s.render.width as usize, s.render.height as usize);
        let mut terrain_pixels = 0;
        for i in 0..w {
            let Some(top) = (0..h).find(|&j| layers.depth[j * w + i].is_finite()) else {
                continue;
            };
            for j in top..h {
                assert!(
                    layers.depth[j * w + i].is_finite(),
                    "camera {k} ({height:.0} m, pitch {pitch:.1}°): background at ({i}, {j}) \
                     below the silhouette at row {top}"
                );
                terrain_pixels += 1;
            }
        }
        // Looking down, the ground fills the bottom of the frame.
        if pitch > 30.0 {
            assert!(terrain_pixels > w * h / 2, "camera {k}");
            assert!(layers.depth[(h - 1) * w + w / 2].is_finite(), "camera {k}");
        }
        assert!(
            f.stats.terrain_error_px.is_some_and(|e| e <= 1.0),
            "{:?}",
            f.stats
        );
    }
}

#[test]
fn identical_pixels_on_one_and_two_threads() {
    let s = scene(&["render.time=12.5"]);
    let (a, b) = (render_on(1, &s), render_on(2, &s));
    assert_eq!(a.radiance, b.radiance);
    assert_eq!(a.stats.triangles_drawn, b.stats.triangles_drawn);
}

/// The ground reaches the horizon: looking level from 1.5 km, the top terrain pixel of every
/// column lies more than 60 km away, and the picture has no sky-coloured gap below it.
/// From the eye's altitude, the horizon dips below the horizontal by `acos(R / (R + h))`.
#[test]
fn terrain_reaches_the_horizon_and_meets_the_sky_there() {
    let mut worst = 0.0f32;
    for (h, pitch) in [(1500.0f64, 0.0f64), (6000.0, 3.0), (10_000.0, 3.5)] {
        let s = scene(&[
            "clouds.enabled=false",
            &format!("camera.pivot=[0,{h},0]"),
            "camera.distance=1",
            &format!("camera.pitch_deg={pitch}"),
            "render.width=1056",
            "render.height=900",
        ]);
        let mut r = RenderManager::new();
        let f = r.render(&s);
        let layers = r.frame_layers(&s).expect("layers");
        let (w, hh) = (s.render.width as usize, s.render.height as usize);
        // The geometric horizon's row: the eye looks `pitch` down, the horizon lies `dip`
        // below the horizontal.
        let dip = (6_371_000.0f64 / (6_371_000.0 + h)).acos();
        let focal = 0.5 * hh as f64 / 25.0f64.to_radians().tan();
        // The horizon's row in column `i`: the direction of elevation −dip whose projection
        // falls in that column (bisection over its azimuth φ from the view's).
        let (sd, cd, sp, cp) = (
            dip.sin(),
            dip.cos(),
            pitch.to_radians().sin(),
            pitch.to_radians().cos(),
        );
        let horizon_row = |i: usize| {
            let a = (i as f64 + 0.5 - 0.5 * w as f64) / focal;
            let project = |phi: f64| {
                let (x, y, z) = (
                    cd * phi.sin(),
                    -sd * cp + cd * phi.cos() * sp,
                    sd * sp + cd * phi.cos() * cp,
                );
                (x / z, 0.5 * hh as f64 - focal * y / z)
            };
            let (mut lo, mut hi) = (-1.2f64, 1.2f64);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if project(mid).0 < a {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            project(0.5 * (lo + hi)).1
        };
        for i in (0..w).step_by(4) {
            let row = horizon_row(i);
            let top = (0..hh)
                .find(|&j| layers.depth[j * w + i].is_finite())
                .expect("terrain in every column");
            // The hills stand above the geometric horizon, never far below it.
            assert!(
                (top as f64) < row + 4.0,
                "h {h}: column {i} ends at {top}, horizon {row}"
            );
            assert!(layers.depth[(top + 1) * w + i] > 60_000.0, "h {h}");
            let below = luminance(f.radiance[(top + 1) * w + i]);
            let above = luminance(f.radiance[(top - 1) * w + i]);
            worst = worst.max((below - above).abs() / above);
        }
    }
    // The far ground, through more than 60 km of air, is within 12 % of the sky above it.
    assert!(worst < 0.12, "{worst}");
}

/// A new moment re-shades only the blocks under the clouds' shadow and a camera move only
/// the blocks that came into view: the frames equal fresh renders, for each integrator that
/// shades the ground.
#[test]
fn reused_blocks_render_what_a_fresh_frame_renders() {
    for integrator in ["fast", "seed"] {
        let a = scene(&[&format!("render.integrator={integrator}"), "render.time=10"]);
        let b = scene(&[&format!("render.integrator={integrator}"), "render.time=20"]);
        let mut c = b.clone();
        c.camera.yaw_deg += 3.0;
        c.camera.distance *= 0.8;
        let mut warm = RenderManager::new();
        warm.render(&a);
        for s in [&b, &c, &a] {
            let reused = warm.render(s);
            let fresh = RenderManager::new().render(s);
            assert_eq!(reused.radiance, fresh.radiance, "{integrator}");
        }
    }
}

/// The clouds shadow the ground they hang over and no other: the terrain layer darkens under
/// them by tens of percent in places, and the far ground (beyond 40 km) is the same with or
/// without them.
#[test]
fn clouds_shadow_the_near_ground_only() {
    let on = scene(&["camera.pitch_deg=12"]);
    let off = scene(&["camera.pitch_deg=12", "clouds.enabled=false"]);
    let layers = |s: &Scene| {
        let mut r = RenderManager::new();
        r.render(s);
        r.frame_layers(s).expect("layers")
    };
    let (a, b) = (layers(&on), layers(&off));
    let mut darkened = 0;
    for ((ta, tb), d) in a.terrain.iter().zip(&b.terrain).zip(&a.depth) {
        if !d.is_finite() {
            continue;
        }
        let ratio = luminance(*ta) / luminance(*tb).max(1e-6);
        if *d > 40_000.0 {
            assert!(
                (ratio - 1.0).abs() < 1e-6,
                "far ground changed by the clouds: {ratio}"
            );
        } else if ratio < 0.7 {
            darkened += 1;
        }
    }
    assert!(darkened > 200, "{darkened} shadowed pixels");
}

/// The clouds to the horizon (`clouds.horizon`) from a camera 300 m up looking level: the
/// sky just above the terrain's edge holds clouds, where the box alone leaves it clear, and
/// the far ground lies in their shadows.
#[test]
fn clouds_reach_the_horizon_and_shadow_the_far_ground() {
    let camera = [
        "camera.pivot=[0,300,0]",
        "camera.distance=6000",
        "camera.pitch_deg=3",
        "camera.yaw_deg=40",
    ];
    let with = |extra: &[&str]| {
        let mut o: Vec<&str> = camera.to_vec();
        o.extend_from_slice(extra);
        scene(&o)
    };
    let render = |s: &Scene| {
        let mut r = RenderManager::new();
        let f = r.render(s);
        (f, r.frame_layers(s).expect("layers"))
    };
    let (far, far_layers) = render(&with(&["clouds.horizon=true"]));
    let (boxed, _) = render(&with(&["clouds.horizon=false"]));
    let (clear, clear_layers) = render(&with(&["clouds.enabled=false"]));
    let (w, h) = (264usize, 225usize);
    // The 20 rows of sky above each column's terrain edge.
    let (mut band, mut cloudy_far, mut cloudy_box) = (0, 0, 0);
    for i in 0..w {
        let Some(top) = (0..h).find(|&j| clear_layers.depth[j * w + i].is_finite()) else {
            continue;
        };
        for j in top.saturating_sub(20)..top {
            let k = j * w + i;
            let c = luminance(clear.radiance[k]).max(1e-6);
            band += 1;
            cloudy_far += usize::from((luminance(far.radiance[k]) / c - 1.0).abs() > 0.03);
            cloudy_box += usize::from((luminance(boxed.radiance[k]) / c - 1.0).abs() > 0.03);
        }
    }
    assert!(band > 2000, "{band} band pixels");
    assert!(
        cloudy_far * 5 > band,
        "clouds in {cloudy_far} of {band} pixels above the horizon"
    );
    assert!(
        cloudy_box * 50 < band,
        "the box alone reaches the horizon in {cloudy_box} of {band}"
    );
    // Shadows on the ground beyond 20 km, with the layer and with the box alone.
    let (_, box_layers) = render(&with(&["clouds.horizon=false"]));
    let shadowed = |layers: &cloudscape::render::FrameLayers| {
        let mut far_ground = 0;
        let mut shadowed = 0;
        for ((a, b), d) in layers
            .terrain
            .iter()
            .zip(&clear_layers.terrain)
            .zip(&layers.depth)
        {
            if d.is_finite() && *d > 20_000.0 {
                far_ground += 1;
                shadowed += usize::from(luminance(*a) < 0.7 * luminance(*b));
            }
        }
        (shadowed, far_ground)
    };
    let ((on, ground), (off, _)) = (shadowed(&far_layers), shadowed(&box_layers));
    assert!(
        on * 25 > ground && on > 20 && on > 3 * off,
        "{on} of {ground} far ground pixels shadowed ({off} by the box alone)"
    );
    assert!(far.radiance.iter().all(|c| c.is_finite()));
}

/// The far layer continues the box: the same clouds drawn by the box (a box 60 km wide, with
/// as many photons per area) and by the far layer (beyond a 12 km box) agree — in single
/// scattering, where both read τ toward the sun from their grids, closely; with every light
/// term, where the far layer's scattered light is the 12 km box's profile, within that.
#[test]
fn the_far_layer_continues_the_box() {
    // (physical mode, rel. RMSE bound, brightness bound). With every light term the far
    // layer reads the 12 km box's photons, which miss the light the clouds scatter to each
    // other across more than the box: 8–10 % less than the 60 km box's (the box itself
    // shows the same).
    for (physical, bound, brightness) in [(true, 0.10, 0.05), (false, 0.22, 0.12)] {
        let mut o = vec![
            "clouds.horizon=true",
            "terrain.planet_radius_m=0",
            "terrain.enabled=false",
            "camera.pitch_deg=12",
            "render.time=0",
        ];
        if physical {
            o.extend(["clouds.multiscatter=false", "clouds.ambient=0"]);
        }
        // The wide box with as many photons per area as the 12 km box.
        let mut wide = o.clone();
        wide.extend(["clouds.extent=60000", "clouds.multiscatter_photons=5000000"]);
        let (near, far) = (scene(&wide), scene(&o));
        let a = RenderManager::new().render(&near);
        let b = RenderManager::new().render(&far);
        let mut clear_scene = far.clone();
        clear_scene.clouds.enabled = false;
        let clear = RenderManager::new().render(&clear_scene);
        let e = cloudscape::output::compare_clouds(&b.radiance, &a.radiance, Some(&clear.radiance));
        // The mean brightness of the clouds (what a seam at the box's walls would show).
        let mean = |f: &Frame| {
            let (mut sum, mut n) = (0.0f64, 0);
            for (c, k) in f.radiance.iter().zip(&clear.radiance) {
                if (luminance(*c) - luminance(*k)).abs() > 0.02 * luminance(*k) {
                    sum += f64::from(luminance(*c));
                    n += 1;
                }
            }
            sum / f64::from(n.max(1))
        };
        let ratio = mean(&b) / mean(&a);
        eprintln!(
            "far against box (physical {physical}): {:.4} over {} cloud pixels, mean ratio {ratio:.4}",
            e.cloud_rel_rmse, e.cloud_pixels
        );
        assert!(
            (ratio - 1.0).abs() < brightness,
            "mean cloud brightness ratio {ratio}"
        );
        assert!(e.cloud_pixels > 2000, "{} cloud pixels", e.cloud_pixels);
        assert!(
            e.cloud_rel_rmse < bound,
            "physical {physical}: {:.4} over cloud pixels",
            e.cloud_rel_rmse
        );
    }
}

#[test]
fn far_clouds_are_identical_on_one_and_two_threads() {
    let s = scene(&["render.time=12.5", "clouds.horizon=true"]);
    let (a, b) = (render_on(1, &s), render_on(2, &s));
    assert!(a.stats.horizon_ms > 0.0);
    assert_eq!(a.radiance, b.radiance);
}

/// A change of the terrain's colour keeps the far layer's pixels, as it keeps the box's: the
/// picture is the one a fresh manager renders.
#[test]
fn a_terrain_colour_change_reuses_the_far_clouds() {
    let s = scene(&["render.time=3", "clouds.horizon=true"]);
    let mut recoloured = s.clone();
    recoloured.terrain.color = [0.3, 0.5, 0.2];
    let mut r = RenderManager::new();
    let first = r.render(&s);
    let reused = r.render(&recoloured);
    let fresh = RenderManager::new().render(&recoloured);
    assert!(first.stats.view_rays > 0);
    assert_eq!(reused.radiance, fresh.radiance);
    assert!(
        reused.stats.view_rays == 0 && reused.stats.density_samples == 0,
        "{} rays, {} samples",
        reused.stats.view_rays,
        reused.stats.density_samples
    );
}

/// Previews reuse the far layer's pixels as they reuse the box's: after one orbit step with
/// the wind on, the far layer too is marched one pixel in four and reprojected elsewhere, and
/// the picture stays close to a preview marched from scratch, much closer than the last frame
/// as it was. The profile and the layer's medium are kept across previews, but the
/// full-quality frame of the same moment equals a render from scratch, and a frame after
/// `forget_frame_data` measures everything anew.
#[test]
fn far_previews_reproject_and_full_frames_stay_fresh() {
    use cloudscape::output::compare;
    use cloudscape::render::{Cache, CacheEvent, Quality};
    let s0 = scene(&[
        "clouds.horizon=true",
        "render.width=192",
        "render.height=160",
        "clouds.wind_speed=60",
        "render.time=10",
        "camera.pitch_deg=4",
    ]);
    let mut s1 = s0.clone();
    s1.camera.yaw_deg += 1.5;
    s1.render.time += 0.5;
    let mut r = RenderManager::new();
    let f0 = r.render_with(&s0, Quality::Preview);
    let f1 = r.render_with(&s1, Quality::Preview);
    let mut fresh = s1.clone();
    fresh.render.temporal_reuse = false;
    let g1 = RenderManager::new().render_with(&fresh, Quality::Preview);
    assert_eq!(g1.stats.pixels_reprojected, 0);
    assert!(f0.stats.horizon_ms > 0.0 && f1.stats.horizon_ms > 0.0);
    // More pixels are reprojected than the box alone holds: the far layer's are too (at half
    // the preview's size: 96 × 80).
    let mut box_only = s1.clone();
    box_only.clouds.horizon = false;
    let mut rb = RenderManager::new();
    let mut b0 = s0.clone();
    b0.clouds.horizon = false;
    rb.render_with(&b0, Quality::Preview);
    let box_reused = rb
        .render_with(&box_only, Quality::Preview)
        .stats
        .pixels_reprojected;
    assert!(
        f1.stats.pixels_reprojected > box_reused + (96 * 80) / 4,
        "{} reprojected with the far layer, {box_reused} without",
        f1.stats.pixels_reprojected
    );
    assert!(
        f1.stats
            .caches
            .contains(&(Cache::ScatteredProfile, CacheEvent::Drifted)),
        "{:?}",
        f1.stats.caches
    );
    let reprojected = compare(&f1.radiance, &g1.radiance, 1.0).rel_rmse;
    let stale = compare(&f0.radiance, &g1.radiance, 1.0).rel_rmse;
    assert!(
        reprojected < 0.05 && reprojected < 0.5 * stale,
        "reprojected vs fresh: {reprojected} (stale: {stale})"
    );
    assert!(f1.radiance.iter().all(|c| c.is_finite()));

    let full = r.render(&s1);
    assert_eq!(full.stats.pixels_reprojected, 0);
    assert_eq!(full.radiance, RenderManager::new().render(&s1).radiance);
    r.forget_frame_data();
    let again = r.render(&s1);
    assert!(
        again
            .stats
            .caches
            .contains(&(Cache::ScatteredProfile, CacheEvent::Rebuilt)),
        "{:?}",
        again.stats.caches
    );
    assert_eq!(again.radiance, full.radiance);
}

/// `reference` marches the far layer `REFERENCE_FAR_REFINEMENT` times finer than `fast`, and
/// its frames converge with the step count: at a quarter of the reference's refinement (the
/// fast march's far steps) the frame is further from a 4× refined reference than the
/// reference is, by more than twice.
#[test]
fn the_reference_far_march_converges_with_step_count() {
    use cloudscape::output::compare;
    let s = scene(&[
        "clouds.horizon=true",
        "render.integrator=\"reference\"",
        "render.width=96",
        "render.height=72",
        "camera.pitch_deg=3",
        "terrain.enabled=false",
    ]);
    let at = |refinement: f32| {
        let mut r = RenderManager::new();
        r.reference_refinement = refinement;
        r.render(&s)
    };
    let (coarse, reference, fine) = (at(0.25), at(1.0), at(4.0));
    assert!(reference.stats.horizon_ms > 0.0);
    let e_coarse = compare(&coarse.radiance, &fine.radiance, 1.0).rel_rmse;
    let e_reference = compare(&reference.radiance, &fine.radiance, 1.0).rel_rmse;
    eprintln!("far march against 4× refined: coarse {e_coarse:.5}, reference {e_reference:.5}");
    assert!(e_coarse > 0.0, "the refinement changes the far layer");
    assert!(
        e_reference < 0.5 * e_coarse,
        "reference {e_reference} against coarse {e_coarse}"
    );
}

/// With the far layer, a frame's own error estimate includes the far clouds: the cloud pixels
/// the layer covers are a stratum of their own, whose probes march it as the reference does.
/// Left out, the estimate was a fifth of the error measured against the `reference` frame; now
/// it is within a factor of 2 of it over the frame and over cloud pixels, toward the sun and
/// away from it (the anti-aliased edge pixels along the horizon, never probed, hold some of
/// the far layer's error: the estimate stays low rather than high).
#[test]
fn the_error_estimate_includes_the_far_clouds() {
    use cloudscape::output::{compare, compare_clouds};
    for yaw in [30.0, 250.0] {
        let mut s = scene(&[
            "clouds.horizon=true",
            "camera.pivot=[0.0, 300.0, 0.0]",
            "camera.distance=6000",
            "camera.pitch_deg=5",
        ]);
        s.camera.yaw_deg = yaw;
        let with = |o: &str| {
            let mut x = s.clone();
            apply_override(&mut x, o).unwrap();
            RenderManager::new().render(&x)
        };
        let (fast, reference, clear) = (
            with("render.integrator=fast"),
            with("render.integrator=reference"),
            with("clouds.enabled=false"),
        );
        let e = compare(&fast.radiance, &reference.radiance, 1.0).rel_rmse;
        let c = compare_clouds(&fast.radiance, &reference.radiance, Some(&clear.radiance))
            .cloud_rel_rmse;
        let (est, cloud_est) = (
            fast.stats.error_estimate.expect("an estimate"),
            fast.stats.cloud_error_estimate.expect("cloud pixels"),
        );
        eprintln!("yaw {yaw}: estimate {est:.5} measured {e:.5}; clouds {cloud_est:.5} {c:.5}");
        assert!(fast.stats.horizon_ms > 0.0);
        for (what, est, measured) in [("frame", est, e), ("clouds", cloud_est, c)] {
            assert!(
                est / measured > 0.5 && est / measured < 2.0,
                "yaw {yaw}, {what}: estimate {est}, measured {measured}"
            );
        }
    }
}

/// While the wind moves the clouds by less than a quarter of a block's cells, previews keep
/// the block's shadows (no shadow rays are traced for the terrain), a larger drift re-shades
/// the blocks whose cells it exceeds, and a still frame after such previews is the fresh still
/// frame, bit for bit.
#[test]
fn previews_keep_terrain_shadows_while_the_drift_is_small() {
    use cloudscape::Quality;
    for layer in ["false", "true"] {
        let at = |t: f64| {
            scene(&[
                &format!("render.time={t}"),
                "clouds.wind_speed=15",
                &format!("clouds.horizon={layer}"),
            ])
        };
        let mut warm = RenderManager::new();
        // Previews at the still frame's size: the same blocks.
        let mut preview = |t: f64| {
            warm.render_with(&at(t), Quality::Preview)
                .stats
                .light_samples
        };
        let first = preview(10.0);
        // 0.3 m of drift: below a quarter of the finest cells (3 m).
        let small = preview(10.02);
        // 150 m: more than a quarter of the cells of the levels up to 384 m, less than that
        // of the coarser ones.
        let large = preview(20.0);
        assert!(first > 0, "{layer}");
        assert_eq!(small, 0, "{layer}");
        assert!(large > 0, "{layer}");
        if layer == "true" {
            // The layer shadows every block, and the coarse ones keep theirs.
            assert!(large < first, "{large} of {first}");
        }
        let still = warm.render(&at(20.0));
        assert_eq!(
            still.radiance,
            RenderManager::new().render(&at(20.0)).radiance,
            "{layer}"
        );
    }
}

/// The sky's horizon is the terrain's planet's wherever the eye is: 300 km from the origin the
/// planet's normal is tilted 2.7° from the world's vertical. An eye 6 km above the ground there,
/// looking 2° below its own horizontal toward the origin and away from it, sees the terrain's
/// edge and the sky just above it where and as an eye 6 km above the origin does.
#[test]
fn the_sky_horizon_follows_the_planet_away_from_the_origin() {
    let r = 6_371_000.0f64;
    let view = |x: f64, yaw: f64, pitch: f64| {
        let y = 6000.0 - (r - (r * r - x * x).sqrt());
        let s = scene(&[
            "clouds.enabled=false",
            &format!("camera.pivot=[{x},{y},0]"),
            "camera.distance=1",
            &format!("camera.pitch_deg={pitch}"),
            &format!("camera.yaw_deg={yaw}"),
        ]);
        let mut m = RenderManager::new();
        let f = m.render(&s);
        let layers = m.frame_layers(&s).expect("layers");
        let (w, h) = (s.render.width as usize, s.render.height as usize);
        let i = w / 2;
        let top = (0..h)
            .find(|&j| layers.depth[j * w + i].is_finite())
            .expect("terrain in the middle column");
        (top, luminance(f.radiance[(top - 3) * w + i]))
    };
    let tilt = (300_000.0 / r).asin().to_degrees();
    // Toward the origin (−x) the local horizontal rises by the tilt; away from it, it falls.
    for (yaw, pitch) in [(90.0, 2.0 - tilt), (270.0, 2.0 + tilt)] {
        let (top_o, sky_o) = view(0.0, yaw, 2.0);
        let (top, sky) = view(300_000.0, yaw, pitch);
        assert!(
            top.abs_diff(top_o) <= 2,
            "yaw {yaw}: edge at {top}, {top_o} over the origin"
        );
        assert!(
            (sky / sky_o - 1.0).abs() < 0.05,
            "yaw {yaw}: sky above the edge {sky} against {sky_o}"
        );
    }
}
