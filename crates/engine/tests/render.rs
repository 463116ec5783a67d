//! Whole-frame behaviour: physics through the full pipeline, determinism, skipped passes.

use cloudscape::render::{Cache, CacheEvent, Skip};
use cloudscape::scene::parse::apply_override;
use cloudscape::scene::{Integrator, Scene};
use cloudscape::volume::phase::henyey_greenstein;
use cloudscape::{Frame, RenderManager};

fn scene(overrides: &[&str]) -> Scene {
    let mut s = Scene::bundled_patch();
    s.render.width = 96;
    s.render.height = 72;
    for o in overrides {
        apply_override(&mut s, o).unwrap();
    }
    s
}

fn render_with_threads(s: &Scene, threads: usize) -> Frame {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| RenderManager::new().render(s))
}

#[test]
fn identical_pixels_on_one_and_two_threads() {
    for integrator in ["fast", "seed", "reference"] {
        let mut s = scene(&[
            &format!("render.integrator={integrator}"),
            "render.time=37.5",
        ]);
        if integrator == "reference" {
            s.render.width = 40;
            s.render.height = 30;
        }
        let a = render_with_threads(&s, 1);
        let b = render_with_threads(&s, 2);
        assert_eq!(a.radiance, b.radiance, "{integrator}");
        assert_eq!(a.stats.density_samples, b.stats.density_samples);
        assert_eq!(a.stats.error_estimate, b.stats.error_estimate);
    }
}

/// The physical mode through the whole pipeline: a uniform box under an overhead sun, camera
/// inside the layer looking horizontally: the centre pixel's ray is horizontal at depth h
/// below the top and crosses L metres of medium, so
/// L_pixel = E · albedo · p_HG(0) · e^{−σ h} · (1 − e^{−σ L}).
#[test]
fn physical_mode_uniform_box_matches_closed_form() {
    // (integrator, σt, depth of the eye below the box top): thin (σL = 0.05) and thick (σL = 500).
    for (integrator, sigma, h) in [
        ("reference", 2e-5f32, 300.0f32),
        ("fast", 2e-5, 300.0),
        ("reference", 0.2, 2.0),
        ("fast", 0.2, 2.0),
    ] {
        let s = scene(&[
            "sky.model=black",
            "clouds.ambient=0",
            "clouds.multiscatter=false",
            "clouds.shape=uniform",
            &format!("clouds.density={sigma}"),
            "clouds.albedo=0.8",
            "clouds.phase_g=0.7",
            "clouds.altitude=1000",
            "clouds.thickness=1000",
            "clouds.extent=5000",
            "terrain.enabled=false",
            "sun.zenith_deg=0",
            "sun.intensity=3",
            "sun.color=[1,1,1]",
            // Eye at x = z = 0, h below the top, inside the box, looking toward −Z (yaw 0, pitch 0).
            &format!("camera.pivot=[0,{},-100]", 2000.0 - h),
            "camera.distance=100",
            "camera.yaw_deg=0",
            "camera.pitch_deg=0",
            &format!("render.integrator={integrator}"),
            "render.width=3",
            "render.height=3",
        ]);
        let f = RenderManager::new().render(&s);
        assert!(s.is_physical_mode());
        let centre = f.radiance[4];
        let l = 2500.0f32;
        let expect =
            3.0 * 0.8 * henyey_greenstein(0.7, 0.0) * (-sigma * h).exp() * -(-sigma * l).exp_m1();
        let rel = (centre.x - expect).abs() / expect;
        assert!(
            rel < 5e-3,
            "{integrator} σ={sigma}: {} vs {expect} ({rel})",
            centre.x
        );
        assert_eq!(centre.x, centre.z, "grey medium, white sun");
    }
}

#[test]
fn disabled_or_empty_clouds_run_no_cloud_pass_and_match() {
    let off = RenderManager::new().render(&scene(&["clouds.enabled=false"]));
    assert_eq!(off.stats.view_rays, 0);
    assert_eq!(off.stats.density_samples, 0);
    for o in ["clouds.density=0", "clouds.coverage=0"] {
        let f = RenderManager::new().render(&scene(&[o]));
        assert_eq!(f.stats.view_rays, 0, "{o}");
        assert_eq!(f.stats.density_samples, 0, "{o}");
        assert_eq!(
            f.radiance, off.radiance,
            "{o}: must equal the clouds-disabled image"
        );
    }
    let no_terrain = RenderManager::new().render(&scene(&["terrain.enabled=false"]));
    assert_eq!(no_terrain.stats.triangles_drawn, 0);
}

#[test]
fn sun_below_horizon_takes_no_light_samples() {
    for integrator in ["fast", "seed", "reference"] {
        let f = RenderManager::new().render(&scene(&[
            "sun.zenith_deg=100",
            &format!("render.integrator={integrator}"),
            "render.width=32",
            "render.height=24",
        ]));
        assert_eq!(f.stats.light_samples, 0, "{integrator}");
        assert!(
            f.radiance
                .iter()
                .all(|p| p.is_finite() && p.min_element() >= 0.0)
        );
    }
}

fn rebuilt(f: &Frame) -> Vec<&str> {
    f.stats
        .caches
        .iter()
        .filter(|(_, v)| *v == CacheEvent::Rebuilt)
        .map(|(k, _)| k.as_str())
        .collect()
}

#[test]
fn camera_move_rebuilds_no_cache_and_time_rebuilds_only_the_light() {
    let mut r = RenderManager::new();
    let first = r.render(&scene(&[]));
    assert!(
        first
            .stats
            .caches
            .iter()
            .all(|(_, v)| *v == CacheEvent::Rebuilt)
    );
    assert_eq!(first.stats.caches.len(), 13, "{:?}", first.stats.caches);
    // A camera move re-renders (the terrain raster, the sky background and the cloud layer are
    // the frame itself) but rebuilds no other cache and takes no light samples.
    let moved = scene(&["camera.yaw_deg=80", "camera.distance=9000"]);
    let second = r.render(&moved);
    assert_eq!(
        rebuilt(&second),
        [
            "aerial_perspective",
            "terrain_raster",
            "sky_pass",
            "cloud_layer",
            "edge_clouds"
        ],
        "{:?}",
        second.stats.caches
    );
    assert_eq!(
        second.stats.light_samples, 0,
        "no light work for a camera move"
    );
    assert_ne!(first.radiance, second.radiance);
    // The same frame from a fresh manager (no caches) is identical: reuse is exact.
    assert_eq!(
        RenderManager::new().render(&moved).radiance,
        second.radiance
    );
    // A terrain colour or cloud albedo change reuses the light data but the scattered light
    // (traced with the albedo); only the shading reruns (and the sky background: this camera
    // is not the last frame's).
    let recolour = [
        "camera.yaw_deg=80",
        "terrain.color=[0.5,0.2,0.1]",
        "clouds.albedo=0.5",
    ];
    assert_eq!(
        rebuilt(&r.render(&scene(&recolour))),
        [
            "scattered_light",
            "aerial_perspective",
            "terrain_shading",
            "terrain_raster",
            "sky_pass",
            "cloud_layer",
            "edge_clouds"
        ]
    );
    // Advancing the time rebuilds the medium, the light and the shading, not the mesh,
    // the textures or the sky (tables and background).
    let later_scene = scene(&[&recolour[..], &["render.time=10"]].concat());
    let later = r.render(&later_scene);
    assert_eq!(
        rebuilt(&later),
        [
            "cloud_medium",
            "sun_depth_grid",
            "scattered_light",
            "terrain_shading",
            "cloud_layer",
            "edge_clouds"
        ]
    );
    // The reused terrain raster and sky background are exact too.
    assert_eq!(
        RenderManager::new().render(&later_scene).radiance,
        later.radiance
    );
}

/// A terrain colour (or exposure) change re-shades the terrain but reuses the cloud layer:
/// no view ray is marched, and the picture equals a render from scratch.
#[test]
fn terrain_colour_change_reuses_the_cloud_layer() {
    for quality in [cloudscape::Quality::Full, cloudscape::Quality::Preview] {
        let mut r = RenderManager::new();
        let first = r.render_with(&scene(&[]), quality);
        assert!(first.stats.view_rays > 0);
        let recoloured = scene(&[
            "terrain.color=[0.8,0.3,0.1]",
            "terrain.diffuse=0.9",
            "terrain.rock_slope_deg=6",
            "terrain.snow_line_m=180",
        ]);
        let second = r.render_with(&recoloured, quality);
        assert_eq!(second.stats.view_rays, 0, "{:?}", second.stats);
        assert_eq!(second.stats.density_samples, 0);
        assert!(
            second
                .stats
                .caches
                .contains(&(Cache::CloudLayer, CacheEvent::Hit))
        );
        assert_ne!(first.radiance, second.radiance);
        let fresh = RenderManager::new().render_with(&recoloured, quality);
        assert_eq!(fresh.radiance, second.radiance);
        // A change of the terrain's shape changes its depth: the layer is marched again.
        let reshaped = r.render_with(&scene(&["terrain.relief=900"]), quality);
        assert!(reshaped.stats.view_rays > 0);
    }
}

/// The materials reach every integrator's picture, each where it belongs: a plain flooded by
/// `terrain.water` renders exactly as grass of the water's colour (fast, and path with the
/// same random streams), and the rock of a steep terrain, or the snow above a snow line below
/// every hill, shows as exactly that colour change.
#[test]
fn ground_materials_colour_the_picture_where_they_belong() {
    for integrator in ["fast", "path"] {
        let base = [
            &format!("render.integrator={integrator}")[..],
            "render.spp=2",
            "terrain.relief=0",
            "clouds.coverage=0.7",
        ];
        let water = [
            &base[..],
            &["terrain.water=true", "terrain.water_color=[0.2,0.5,0.9]"],
        ]
        .concat();
        let grass = [&base[..], &["terrain.color=[0.2,0.5,0.9]"]].concat();
        let (a, b) = (
            RenderManager::new().render(&scene(&water)),
            RenderManager::new().render(&scene(&grass)),
        );
        assert_eq!(a.radiance, b.radiance, "{integrator}");
        let plain = RenderManager::new().render(&scene(&base));
        assert_ne!(a.radiance, plain.radiance, "{integrator}");
    }
    // Snow everywhere (a snow line below the lowest hill) is grass of the snow's colour; rock
    // everywhere (any slope is steeper than 0° + the blend) likewise on sloped ground.
    let snow = RenderManager::new().render(&scene(&["terrain.snow_line_m=-100"]));
    let white = RenderManager::new().render(&scene(&["terrain.color=[0.95,0.96,0.98]"]));
    assert_eq!(snow.radiance, white.radiance);
    let hills = scene(&["terrain.relief=2000", "terrain.rock_slope_deg=90"]);
    let mut rocky = hills.clone();
    rocky.terrain.rock_slope_deg = 0.0;
    let (grass, rock) = (
        RenderManager::new().render(&hills),
        RenderManager::new().render(&rocky),
    );
    let mut bare = hills.clone();
    bare.terrain.enabled = false;
    let bare = RenderManager::new().render(&bare);
    let differ = |a: &Frame, b: &Frame| {
        a.radiance
            .iter()
            .zip(&b.radiance)
            .filter(|(x, y)| x != y)
            .count()
    };
    // The terrain pixels change colour, except where opaque cloud hides the ground.
    let (changed, terrain) = (differ(&grass, &rock), differ(&grass, &bare));
    assert!(terrain > 1000, "{terrain} terrain pixels");
    assert!(
        changed as f64 >= 0.8 * terrain as f64,
        "{changed} of {terrain}"
    );
}

/// The air of `scene`'s view as a frame sees it, with its far depth at `z_max`.
fn air_of(scene: &Scene, z_max: f32) -> cloudscape::sky::aerial::AerialPerspective {
    let tables = cloudscape::sky::AtmosphereTables::new(scene.sky.haze);
    let sky = cloudscape::sky::Sky::with_tables(&scene.sun, scene.sky.model, &tables);
    let view =
        cloudscape::camera::View::new(&scene.camera, scene.render.width, scene.render.height);
    cloudscape::sky::aerial::AerialPerspective::new(
        &tables,
        &view,
        sky.sun_dir,
        sky.solar_irradiance(),
        z_max,
        1.0,
    )
}

/// `sky.aerial_perspective`: every surface pixel is `T · L + S` of the air in front of it
/// (the table looked up at its depth), for the rasterizing integrators and for `path` (at its
/// first vertex); the sky's pixels, which hold the whole ray's air, are unchanged; the
/// black sky has no air.
#[test]
fn surfaces_are_seen_through_the_air_in_front_of_them() {
    for integrator in ["fast", "path"] {
        let base = [
            &format!("render.integrator={integrator}")[..],
            "render.spp=1",
            "render.antialias=false",
            "clouds.enabled=false",
        ];
        let on = scene(&base);
        let off = scene(&[&base[..], &["sky.aerial_perspective=false"]].concat());
        let (with_air, without) = (
            RenderManager::new().render(&on),
            RenderManager::new().render(&off),
        );
        // The terrain's depth per pixel, from the rasterizer (the path tracer's first hits
        // are the same surface).
        let mut raster = on.clone();
        raster.render.integrator = Integrator::Fast;
        let mut m = RenderManager::new();
        m.render(&raster);
        let depth = m.frame_layers(&raster).expect("layers").depth;
        let far = depth
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0, f32::max);
        let air = air_of(&on, far * 1.5);
        let (w, mut surfaces, mut worst) = (on.render.width as usize, 0, 0.0f32);
        let h = on.render.height as usize;
        for (k, &z) in depth.iter().enumerate() {
            let (a, b) = (with_air.radiance[k], without.radiance[k]);
            // On the silhouettes the path tracer's ray and the raster's pixel centre may
            // see different surfaces.
            if integrator == "path" && cloudscape::raster::is_edge_in_depth_layer(&depth, w, h, k) {
                continue;
            }
            if !z.is_finite() {
                assert_eq!(a, b, "{integrator}: sky pixel {k}");
                continue;
            }
            surfaces += 1;
            let seen = air
                .at((k % w) as f32 + 0.5, (k / w) as f32 + 0.5, z)
                .surface(b);
            worst = worst.max((a - seen).length() / seen.length());
        }
        assert!(surfaces > 1000, "{surfaces}");
        assert!(worst < 0.01, "{integrator}: {worst}");
        let changed = (0..depth.len())
            .filter(|&k| (with_air.radiance[k] - without.radiance[k]).length() > 1e-3)
            .count();
        assert!(
            changed >= surfaces / 2,
            "{integrator}: {changed} of {surfaces} changed"
        );
    }
    let black = scene(&["sky.model=black"]);
    let mut no_air = black.clone();
    no_air.sky.aerial_perspective = false;
    assert_eq!(
        RenderManager::new().render(&black).radiance,
        RenderManager::new().render(&no_air).radiance
    );
}

#[test]
fn cloud_pass_is_bounded_by_terrain_depth() {
    // Clouds entirely below the terrain surface (altitude −2000, 500 m thick) cannot be seen
    // from above: every terrain pixel must equal the cloud-free render.
    let base = ["camera.pitch_deg=60", "sun.zenith_deg=30"];
    let hidden = RenderManager::new().render(&scene(
        &[
            &base[..],
            &["clouds.altitude=-2000", "clouds.thickness=500"],
        ]
        .concat(),
    ));
    let none =
        RenderManager::new().render(&scene(&[&base[..], &["clouds.enabled=false"]].concat()));
    let mut terrain_pixels = 0;
    for (a, b) in hidden.radiance.iter().zip(&none.radiance) {
        if (a - b).abs().max_element() == 0.0 {
            terrain_pixels += 1;
        }
    }
    assert!(
        terrain_pixels > hidden.radiance.len() / 3,
        "{terrain_pixels}"
    );
}

#[test]
fn default_scene_fast_is_close_to_reference_and_seed_is_worse_at_few_steps() {
    let rel_rmse = |a: &Frame, b: &Frame| {
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for (x, y) in a.radiance.iter().zip(&b.radiance) {
            num += (*x - *y).length_squared() as f64;
            den += y.length_squared() as f64;
        }
        (num / den).sqrt()
    };
    let small = ["render.width=64", "render.height=54"];
    let reference = RenderManager::new().render(&scene(
        &[&small[..], &["render.integrator=reference"]].concat(),
    ));
    let fast = RenderManager::new().render(&scene(&small));
    let seed20 = RenderManager::new().render(&scene(
        &[
            &small[..],
            &["render.integrator=seed", "render.view_steps=20"],
        ]
        .concat(),
    ));
    let e_fast = rel_rmse(&fast, &reference);
    let e_seed = rel_rmse(&seed20, &reference);
    eprintln!("rel RMSE vs reference: fast {e_fast:.4}, seed@20 {e_seed:.4}");
    assert!(e_fast < 0.05, "fast {e_fast}");
    assert!(e_fast < e_seed, "fast {e_fast} vs seed@20 {e_seed}");
    assert_eq!(reference.stats.integrator, Integrator::Reference.as_str());
}

/// How converged the reference is: halving all its step bounds changes the default scene's
/// frame by less than 0.5 % (relative RMSE of linear radiance).
#[test]
fn reference_is_converged_under_step_halving() {
    let s = scene(&[
        "render.integrator=reference",
        "render.width=48",
        "render.height=40",
    ]);
    let a = RenderManager::new().render(&s);
    let mut fine = RenderManager::new();
    fine.reference_refinement = 2.0;
    let b = fine.render(&s);
    let e = cloudscape::output::compare(&a.radiance, &b.radiance, 1.0);
    eprintln!(
        "reference vs 2x finer: rel RMSE {:.5}, PSNR {:.1} dB",
        e.rel_rmse, e.psnr_db
    );
    assert!(b.stats.density_samples > a.stats.density_samples * 3 / 2);
    assert!(e.rel_rmse < 5e-3, "{e:?}");
}

/// Skipping is exact: the same frames with every skip turned off (`render.skip_empty = false`)
/// match within 1e-6 relative, while the skips save work.
#[test]
fn skipping_does_not_change_the_picture() {
    for (integrator, w, h) in [("fast", 96, 72), ("reference", 24, 18)] {
        let on = scene(&[
            &format!("render.integrator={integrator}"),
            &format!("render.width={w}"),
            &format!("render.height={h}"),
        ]);
        let mut off = on.clone();
        off.render.skip_empty = false;
        let (a, b) = (
            RenderManager::new().render(&on),
            RenderManager::new().render(&off),
        );
        let e = cloudscape::output::compare(&a.radiance, &b.radiance, 1.0);
        assert!(e.rel_rmse <= 1e-6, "{integrator}: {e:?}");
        assert!(
            b.stats.density_samples > a.stats.density_samples,
            "{integrator}: skipping saved nothing"
        );
    }
}

/// A cloud box or terrain entirely outside the frame runs no pass: zero view rays and
/// triangles, and the picture equals the unculled one.
#[test]
fn off_screen_passes_are_skipped() {
    // 39 km out on the +Z side, facing away from the scene (toward +Z): terrain and clouds
    // are behind the camera.
    let s = scene(&[
        "camera.pivot=[0,500,40000]",
        "camera.distance=1000",
        "camera.yaw_deg=180",
        "camera.pitch_deg=0",
        "camera.fov_y_deg=20",
    ]);
    let f = RenderManager::new().render(&s);
    assert_eq!(f.stats.view_rays, 0);
    assert_eq!(f.stats.triangles_drawn, 0);
    assert!(
        f.stats.passes_skipped.contains(&Skip::CloudsOutsideFrame),
        "{:?}",
        f.stats.passes_skipped
    );
    assert!(
        f.stats.passes_skipped.contains(&Skip::TerrainOutsideFrame),
        "{:?}",
        f.stats.passes_skipped
    );
    let mut unculled = s.clone();
    unculled.render.skip_empty = false;
    assert_eq!(RenderManager::new().render(&unculled).radiance, f.radiance);
}

/// The per-parameter table of the README ("What a change recomputes"): starting from a warm
/// frame of the default scene, each change rebuilds exactly these caches.
#[test]
fn each_parameter_change_rebuilds_only_what_depends_on_it() {
    let table: [(&str, &[&str]); 18] = [
        (
            "camera.yaw_deg=75",
            &[
                "aerial_perspective",
                "terrain_raster",
                "sky_pass",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        (
            "render.width=80",
            &[
                "aerial_perspective",
                "terrain_raster",
                "sky_pass",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        ("render.exposure=2", &[]),
        ("terrain.color=[0.3,0.3,0.3]", &["terrain_shading"]),
        (
            "terrain.relief=500",
            &[
                "terrain_mesh",
                "aerial_perspective",
                "terrain_shading",
                "terrain_raster",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        (
            "clouds.albedo=0.8",
            &["scattered_light", "cloud_layer", "edge_clouds"],
        ),
        (
            "clouds.phase_g=0.2",
            &["scattered_light", "cloud_layer", "edge_clouds"],
        ),
        (
            "clouds.multiscatter_photons=5000",
            &["scattered_light", "cloud_layer", "edge_clouds"],
        ),
        (
            "render.time=5",
            &[
                "cloud_medium",
                "sun_depth_grid",
                "scattered_light",
                "terrain_shading",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        (
            "clouds.coverage=0.4",
            &[
                "cloud_medium",
                "sun_depth_grid",
                "scattered_light",
                "terrain_shading",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        (
            "clouds.seed=3",
            &[
                "noise_textures",
                "cloud_medium",
                "sun_depth_grid",
                "scattered_light",
                "terrain_shading",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        (
            "sun.azimuth_deg=200",
            &[
                "sky",
                "sun_depth_grid",
                "scattered_light",
                "aerial_perspective",
                "terrain_shading",
                "sky_pass",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        (
            "sun.intensity=3",
            &[
                "sky",
                "aerial_perspective",
                "terrain_shading",
                "sky_pass",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        (
            "sky.haze=2",
            &[
                "atmosphere_tables",
                "sky",
                "aerial_perspective",
                "terrain_shading",
                "sky_pass",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
        ("render.view_steps=24", &["cloud_layer", "edge_clouds"]),
        ("sky.aerial_perspective=false", &[]),
        (
            "render.adaptive_tolerance=0.05",
            &["cloud_layer", "edge_clouds"],
        ),
        (
            "render.light_steps=12",
            &[
                "sun_depth_grid",
                "terrain_shading",
                "cloud_layer",
                "edge_clouds",
            ],
        ),
    ];
    for (change, expected) in table {
        let mut r = RenderManager::new();
        r.render(&scene(&[]));
        let f = r.render(&scene(&[change]));
        assert_eq!(rebuilt(&f), expected, "{change}: {:?}", f.stats.caches);
    }
}

/// `clouds.shape = "grid"` on the exported grid of a uniform box renders the uniform box: the
/// same medium, so the same picture (up to the majorant layout's effect on step placement).
#[test]
fn grid_of_a_uniform_box_renders_like_the_uniform_box() {
    let dir = tempfile::tempdir().unwrap();
    let vol = dir.path().join("box.vol");
    for integrator in ["fast", "reference"] {
        let (w, h) = if integrator == "fast" {
            (96, 72)
        } else {
            (24, 18)
        };
        // Single scattering: the photons of the scattered light start over the occupied cells,
        // which the two media lay out differently, so their noise would differ.
        let uniform = scene(&[
            "clouds.shape=uniform",
            "clouds.multiscatter=false",
            "clouds.density=0.002",
            &format!("render.integrator={integrator}"),
            &format!("render.width={w}"),
            &format!("render.height={h}"),
        ]);
        let medium = cloudscape::export::scene_medium(&uniform).unwrap();
        let grid = cloudscape::export::sample_grid(&medium, 8);
        cloudscape::volume::vol_file::write_vol(&vol, &grid).unwrap();
        let mut g = uniform.clone();
        apply_override(&mut g, "clouds.shape=grid").unwrap();
        apply_override(&mut g, &format!("clouds.grid={:?}", vol.to_str().unwrap())).unwrap();
        let (a, b) = (
            RenderManager::new().render(&uniform),
            RenderManager::new().render(&g),
        );
        assert!(b.stats.view_rays > 0);
        let e = cloudscape::output::compare(&b.radiance, &a.radiance, 1.0);
        assert!(e.rel_rmse < 2e-3, "{integrator}: {e:?}");
    }
}

/// Temporal reuse (interactive previews): after one orbit step with the wind on, a preview
/// marches one pixel in four and reprojects the rest from the last preview. The result stays
/// close to a preview marched from scratch, and much closer than the last frame's pixels as
/// they were (so the reprojection follows the camera and the wind). Full-quality frames never
/// reproject.
#[test]
fn previews_reproject_three_pixels_in_four_and_follow_camera_and_wind() {
    use cloudscape::output::compare;
    use cloudscape::render::Quality;
    let s0 = scene(&[
        "render.width=192",
        "render.height=144",
        "clouds.wind_speed=60",
        "render.time=10",
    ]);
    let mut s1 = s0.clone();
    s1.camera.yaw_deg += 1.5;
    s1.render.time += 0.5;
    let mut r = RenderManager::new();
    let f0 = r.render_with(&s0, Quality::Preview);
    assert_eq!(f0.stats.pixels_reprojected, 0, "no history yet");
    let f1 = r.render_with(&s1, Quality::Preview);
    let mut fresh = s1.clone();
    fresh.render.temporal_reuse = false;
    let g1 = RenderManager::new().render_with(&fresh, Quality::Preview);
    assert_eq!(g1.stats.pixels_reprojected, 0);

    let (marched, reused) = (f1.stats.view_rays, f1.stats.pixels_reprojected);
    let share = reused as f64 / (marched + reused) as f64;
    assert!(
        (0.6..=0.75).contains(&share),
        "reprojected share {share:.3} ({reused} of {})",
        marched + reused
    );
    assert!(f1.stats.density_samples * 2 < g1.stats.density_samples);

    let reprojected = compare(&f1.radiance, &g1.radiance, 1.0).rel_rmse;
    let stale = compare(&f0.radiance, &g1.radiance, 1.0).rel_rmse;
    // 4.0 %: the reprojection, and the preview's scattered light shifted by the wind where the
    // fresh render traces its own (its photons follow the clouds, except at the box's walls).
    assert!(
        reprojected < 0.05,
        "reprojected vs fresh: {reprojected} (stale: {stale})"
    );
    assert!(
        reprojected < 0.5 * stale,
        "reprojection {reprojected} is no better than the stale frame {stale}"
    );
    assert!(f1.radiance.iter().all(|c| c.is_finite()));

    // The full-quality refinement of the same moment marches everything and equals a fresh
    // render.
    let full = r.render(&s1);
    assert_eq!(full.stats.pixels_reprojected, 0);
    assert_eq!(full.radiance, RenderManager::new().render(&s1).radiance);
}

#[test]
fn temporal_reuse_off_or_a_changed_scene_marches_every_pixel() {
    use cloudscape::render::Quality;
    let s0 = scene(&["render.width=128", "render.height=96"]);
    let step = |s: &Scene, extra: &[&str]| {
        let mut s = s.clone();
        s.camera.yaw_deg += 0.75;
        s.render.time += 1.0 / 30.0;
        for o in extra {
            apply_override(&mut s, o).unwrap();
        }
        s
    };
    for (extra, expect_reuse) in [
        (&[][..], true),
        (&["render.temporal_reuse=false"][..], false),
        (&["clouds.coverage=0.4"][..], false),
        (&["render.width=127"][..], false),
        (&["render.integrator=\"seed\""][..], false),
    ] {
        let mut r = RenderManager::new();
        r.render_with(&s0, Quality::Preview);
        let f = r.render_with(&step(&s0, extra), Quality::Preview);
        assert_eq!(
            f.stats.pixels_reprojected > 0,
            expect_reuse,
            "{extra:?}: {} reprojected",
            f.stats.pixels_reprojected
        );
    }
    // A long jump in time is not reprojected either.
    let mut r = RenderManager::new();
    r.render_with(&s0, Quality::Preview);
    let mut far = s0.clone();
    far.render.time += 5.0;
    assert_eq!(
        r.render_with(&far, Quality::Preview)
            .stats
            .pixels_reprojected,
        0
    );
}

/// A full-quality frame never depends on the previews before it (temporal reuse, the drifted
/// sun-depth grid, the previews' interpolated sky): after a run of previews, the refinement of
/// the same moment equals a render from scratch, bit for bit.
#[test]
fn full_frames_after_previews_equal_a_fresh_render() {
    use cloudscape::render::Quality;
    let mut s = scene(&[
        "render.width=160",
        "render.height=120",
        "clouds.wind_speed=40",
    ]);
    let mut r = RenderManager::new();
    for _ in 0..6 {
        s.camera.yaw_deg += 0.75;
        s.render.time += 1.0 / 30.0;
        r.render_with(&s, Quality::Preview);
    }
    let after_previews = r.render(&s);
    assert_eq!(
        after_previews.radiance,
        RenderManager::new().render(&s).radiance
    );
    // And a preview after the refinement does not use the refinement's caches wrongly either.
    let p = r.render_with(&s, Quality::Preview);
    assert!(p.radiance.iter().all(|c| c.is_finite()));
}

/// Adaptive sampling (`render.adaptive_tolerance`): every pixel whose ray meets the cloud box
/// is either marched or interpolated; with tolerance 0 all are marched; a tiny tolerance
/// interpolates only where the neighbours are identical (clear sky through the box), which
/// changes the picture by less than 0.15 % (wisps narrower than two pixels between clear
/// neighbours at the finer levels; measured 0.055 %); the error against the every-pixel march
/// shrinks and the rays grow as the tolerance falls.
#[test]
fn adaptive_sampling_interpolates_where_neighbours_agree() {
    let at = |tolerance: f64| {
        let mut s = scene(&["render.width=528", "render.height=450"]);
        s.render.adaptive_tolerance = tolerance;
        RenderManager::new().render(&s)
    };
    let exact = at(0.0);
    assert_eq!(exact.stats.pixels_interpolated, 0);
    let in_box = exact.stats.view_rays;
    let tiny = at(1e-6);
    assert_eq!(
        tiny.stats.view_rays + tiny.stats.pixels_interpolated,
        in_box
    );
    assert!(tiny.stats.pixels_interpolated > 0);
    let e = cloudscape::output::compare(&tiny.radiance, &exact.radiance, 1.0);
    assert!(e.rel_rmse < 1.5e-3, "tiny tolerance: {e:?}");
    let mut last = (0.0f64, 0u64);
    for tolerance in [0.4, 0.15, 0.05] {
        let f = at(tolerance);
        assert_eq!(f.stats.view_rays + f.stats.pixels_interpolated, in_box);
        let e = cloudscape::output::compare(&f.radiance, &exact.radiance, 1.0).rel_rmse;
        eprintln!(
            "tolerance {tolerance}: {} of {in_box} rays marched, {:.3} % from the exact march",
            f.stats.view_rays,
            e * 100.0
        );
        // 2.52 % at 0.4 (whose finest level interpolates at 0.8: `FINEST_LEVEL_TOLERANCE`),
        // 1.38 % at the default 0.15.
        assert!(e < 0.03, "tolerance {tolerance}: {e}");
        if last.1 > 0 {
            assert!(f.stats.view_rays > last.1, "tolerance {tolerance}");
            assert!(
                e <= last.0 * 1.05,
                "tolerance {tolerance}: {e} after {}",
                last.0
            );
        }
        last = (e, f.stats.view_rays);
    }
    // The default saves at least 40 % of the view rays here (48 % measured at this size,
    // 70 % at 1056 × 900).
    let default = at(cloudscape::scene::DEFAULT_ADAPTIVE_TOLERANCE);
    assert!(
        default.stats.view_rays * 10 < in_box * 6,
        "{}",
        default.stats.view_rays
    );
}

/// `render.light_steps` sets the resolution of `fast`'s sun-depth grid (16 columns per step):
/// more steps take more light samples in the grid and move the frame toward the reference.
#[test]
fn light_steps_set_the_fast_sun_grid_resolution() {
    let small = ["render.width=64", "render.height=54"];
    let reference = RenderManager::new().render(&scene(
        &[&small[..], &["render.integrator=reference"]].concat(),
    ));
    let at = |steps: u32| {
        let mut s = scene(&small);
        s.render.light_steps = steps;
        RenderManager::new().render(&s)
    };
    let (coarse, fine) = (at(2), at(16));
    assert!(
        fine.stats.light_samples > coarse.stats.light_samples * 4,
        "{} vs {}",
        fine.stats.light_samples,
        coarse.stats.light_samples
    );
    let e = |f: &Frame| cloudscape::output::compare(&f.radiance, &reference.radiance, 1.0).rel_rmse;
    eprintln!(
        "light_steps 2: {:.3} %, 16: {:.3} %",
        e(&coarse) * 100.0,
        e(&fine) * 100.0
    );
    assert!(e(&fine) < e(&coarse), "{} vs {}", e(&fine), e(&coarse));
}

/// A preview evaluates the sky every `PREVIEW_SKY_STRIDE` columns and interpolates along rows:
/// with clouds and terrain off, its pixels stay within 1 % of the full frame's exact sky (worst
/// pixel; the sun disk is exact in both), looking toward the sun and away from it.
#[test]
fn preview_sky_interpolation_stays_close_to_the_exact_sky() {
    for (yaw, zenith) in [("30", "45"), ("120", "60"), ("300", "30")] {
        let s = scene(&[
            "clouds.enabled=false",
            "terrain.enabled=false",
            "render.width=528",
            "render.height=450",
            "camera.pitch_deg=-10",
            &format!("camera.yaw_deg={yaw}"),
            &format!("sun.zenith_deg={zenith}"),
        ]);
        let exact = RenderManager::new().render(&s);
        let preview = RenderManager::new().render_with(&s, cloudscape::Quality::Preview);
        let worst = exact
            .radiance
            .iter()
            .zip(&preview.radiance)
            .map(|(a, b)| (*a - *b).abs().max_element() / a.max_element().max(1e-6))
            .fold(0.0f32, f32::max);
        assert!(worst < 0.01, "yaw {yaw}, zenith {zenith}: worst {worst}");
        assert!(worst > 0.0, "the preview interpolates");
    }
}

/// A moving camera rebuilds the terrain's visibility buffer in the last frame's buffers (the
/// raster clears them band by band): the frame equals a render from scratch, for full frames
/// and previews, and across a change of image size.
#[test]
fn a_moving_camera_reuses_the_raster_buffers_exactly() {
    for quality in [cloudscape::Quality::Full, cloudscape::Quality::Preview] {
        let mut r = RenderManager::new();
        r.render_with(
            &scene(&["camera.yaw_deg=10", "camera.pitch_deg=40"]),
            quality,
        );
        for s in [
            scene(&["camera.yaw_deg=35", "camera.pitch_deg=15"]),
            scene(&[
                "camera.yaw_deg=35",
                "camera.pitch_deg=15",
                "render.width=80",
            ]),
        ] {
            let moved = r.render_with(&s, quality);
            assert!(
                moved
                    .stats
                    .caches
                    .contains(&(Cache::TerrainRaster, CacheEvent::Rebuilt))
            );
            let fresh = RenderManager::new().render_with(&s, quality);
            assert_eq!(moved.radiance, fresh.radiance, "{quality:?}");
        }
    }
}

/// A reference frame counts its cloud rows off, and a path frame its rows per sample: at the
/// end all announced work is done, and the picture is the one rendered without watching.
#[test]
fn progress_counts_the_long_passes_to_completion() {
    let p = cloudscape::render::FrameProgress::new();
    for (overrides, rows) in [
        (&["render.integrator=reference"][..], None),
        (
            &["render.integrator=path", "render.spp=3"][..],
            Some(3 * 24),
        ),
    ] {
        let mut s = scene(overrides);
        s.render.width = 32;
        s.render.height = 24;
        let watched = RenderManager::new().render_observed(&s, cloudscape::Quality::Full, &p);
        let (done, total) = p.counts();
        assert!(total > 0, "{overrides:?}: no work announced");
        assert_eq!(done, total, "{overrides:?}");
        if let Some(r) = rows {
            assert_eq!(total, r);
        } else {
            assert!(total <= 24, "{total} cloud rows of 24");
        }
        assert_eq!(p.fraction(), Some(1.0));
        assert_eq!(watched.radiance, RenderManager::new().render(&s).radiance);
    }
}

/// The shipped OpenVDB asset, written by OpenVDB (Z-up, 16-bit floats) from a field this
/// renderer exported: read and placed by `assets/vdb/cumulus.toml`'s keys, it stands the right way
/// up on `clouds.altitude`, centred, with the field's cell size and values (times the asset's
/// edge window).
#[test]
fn the_openvdb_asset_reproduces_the_field_it_was_made_from() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let asset =
        cloudscape::scene::parse::load_scene_file(&root.join("assets/vdb/cumulus.toml")).unwrap();
    let placed = cloudscape::render::load_grid(&asset.clouds).unwrap();
    let file = cloudscape::volume::vdb::read_vdb(std::path::Path::new(&asset.clouds.grid)).unwrap();
    // The field, as `make_cumulus.py`'s header exports it.
    let source = scene(&[
        "clouds.extent=3000",
        "clouds.noise_scale=4000",
        "clouds.coverage=0.6",
        "clouds.seed=3",
    ]);
    let medium = cloudscape::export::scene_medium(&source).unwrap();
    let field = cloudscape::export::sample_grid(&medium, 128);
    // Z-up: the file's (x, y, z) sizes are the scene's (x, z, y).
    let [fx, fy, fz] = file.res;
    assert_eq!(placed.res, [fx, fz, fy]);
    let cell = placed.cell();
    assert!(
        (cell - field.cell()).abs().max_element() < 1e-3,
        "{cell} vs {}",
        field.cell()
    );
    assert!((placed.bounds.min.y - 1500.0).abs() < 1e-3);
    assert!((placed.bounds.min.x + placed.bounds.max.x).abs() < 1e-3);
    assert!((placed.bounds.min.z + placed.bounds.max.z).abs() < 1e-3);
    let density_scale = asset.clouds.grid_density_scale as f32;
    let (mut worst, mut compared) = (0.0f32, 0);
    for c in 0..placed.res[2] {
        for b in 0..placed.res[1] {
            for a in 0..placed.res[0] {
                // Scene cell (a, b, c) is file voxel (i, j, k), which the script wrote from the
                // field's cell (i, k, 127 − j).
                let (i, j, k) = (
                    file.min[0] as usize + a,
                    file.min[1] as usize + (fy - 1 - c),
                    file.min[2] as usize + b,
                );
                let x = (i as f32 + 0.5) / 128.0 * 2.0 - 1.0;
                let z = ((127 - j) as f32 + 0.5) / 128.0 * 2.0 - 1.0;
                let window = ((0.95 - (x * x + z * z).sqrt()) / 0.35)
                    .clamp(0.0, 1.0)
                    .powi(2);
                let want = field.at(i, k, 127 - j) / 0.02 * window * density_scale;
                if want > 0.05 * density_scale {
                    let got = placed.at(a, b, c);
                    worst = worst.max((got - want).abs() / want);
                    compared += 1;
                }
            }
        }
    }
    assert!(compared > 10_000, "{compared}");
    // 16-bit floats: a relative precision of 2⁻¹¹.
    assert!(worst < 1e-3, "worst relative difference {worst}");
    let frame = RenderManager::new().render(&asset);
    assert!(frame.stats.view_rays > 0);
}

/// `sqrt(Σ|x − r|² / Σ|r|²)`, the frame metric of `compare`.
fn rel_l2(x: &[glam::Vec3], r: &[glam::Vec3]) -> f64 {
    let (mut d, mut n) = (0.0f64, 0.0f64);
    for (a, b) in x.iter().zip(r) {
        d += f64::from((*a - *b).length_squared());
        n += f64::from(b.length_squared());
    }
    (d / n).sqrt()
}

/// `render.antialias`: at the terrain's silhouettes and occlusion edges and the sun's rim a
/// frame is the 4 × 4 box filter of the pixel-centre frame at 4 × the width and height; with
/// it off those edges alias. Terrain and sky only (the clouds' own detail is another matter),
/// a low camera facing a sun 8° up, so both kinds of edge are in view.
#[test]
fn antialiased_edges_match_the_box_filtered_frame_at_four_times_the_size() {
    let over = [
        "clouds.enabled=false",
        "camera.pitch_deg=4",
        "camera.distance=7000",
        "camera.yaw_deg=20",
        "sun.zenith_deg=82",
        "sun.azimuth_deg=200",
    ];
    let (w, h) = (160u32, 120u32);
    let at = |aa: bool, scale: u32| {
        let mut s = scene(&over);
        s.render.width = w * scale;
        s.render.height = h * scale;
        s.render.antialias = aa;
        RenderManager::new().render(&s)
    };
    let fine = at(false, 4);
    let boxed: Vec<glam::Vec3> = (0..(w * h) as usize)
        .map(|p| {
            let (i, j) = (p % w as usize, p / w as usize);
            let mut sum = glam::Vec3::ZERO;
            for q in 0..16 {
                let (x, y) = (4 * i + q % 4, 4 * j + q / 4);
                sum += fine.radiance[y * 4 * w as usize + x];
            }
            sum / 16.0
        })
        .collect();
    let on = at(true, 1);
    let off = at(false, 1);
    let (e_on, e_off) = (rel_l2(&on.radiance, &boxed), rel_l2(&off.radiance, &boxed));
    eprintln!(
        "antialias on {e_on:.5}, off {e_off:.5}, edge pixels {}",
        on.stats.edge_pixels
    );
    assert!(on.stats.edge_pixels > 100, "{}", on.stats.edge_pixels);
    assert!(
        on.stats
            .passes_run
            .iter()
            .any(|p| p.as_str() == "antialias")
    );
    assert_eq!(off.stats.edge_pixels, 0);
    assert!(e_on < 1e-3 && e_on < 0.01 * e_off, "on {e_on}, off {e_off}");
}

/// `error_estimate` and `cloud_error_estimate` estimate the frame metric of `compare` against
/// the `reference` frame (and over its cloud pixels). At 96 × 72 the probes cover most of
/// the cloud pixels, so the estimate is nearly the measured error itself; a coarser frame's
/// estimate grows with its error. `reference` and `path` frames carry none.
#[test]
fn frames_estimate_their_own_error() {
    use cloudscape::output::{compare, compare_clouds};
    let reference = RenderManager::new().render(&scene(&["render.integrator=reference"]));
    let clear = RenderManager::new().render(&scene(&["clouds.enabled=false"]));
    assert_eq!(reference.stats.error_estimate, None);
    let mut measured = Vec::new();
    for over in [
        &["render.integrator=fast"][..],
        &["render.light_steps=1"],
        &["render.integrator=seed"],
    ] {
        let f = RenderManager::new().render(&scene(over));
        let e = compare(&f.radiance, &reference.radiance, 1.0).rel_rmse;
        let c =
            compare_clouds(&f.radiance, &reference.radiance, Some(&clear.radiance)).cloud_rel_rmse;
        let (est, cloud_est) = (
            f.stats.error_estimate.expect("an estimate"),
            f.stats.cloud_error_estimate.expect("cloud pixels"),
        );
        eprintln!("{over:?}: estimate {est:.5} measured {e:.5}; clouds {cloud_est:.5} {c:.5}");
        assert!(f.stats.error_probes > 100, "{}", f.stats.error_probes);
        assert!(
            (est / e - 1.0).abs() < 0.2,
            "{over:?}: estimate {est}, measured {e}"
        );
        assert!(
            (cloud_est / c - 1.0).abs() < 0.3,
            "{over:?}: clouds {cloud_est}, {c}"
        );
        measured.push((e, est));
    }
    // A coarse sun grid is worse than the default's, and the estimate says so.
    assert!(measured[1].0 > 1.5 * measured[0].0 && measured[1].1 > 1.5 * measured[0].1);
    let path = RenderManager::new().render(&scene(&["render.integrator=path", "render.spp=1"]));
    assert_eq!(path.stats.error_estimate, None);
}
