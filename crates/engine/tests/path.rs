//! The `path` integrator through the whole pipeline: agreement with the deterministic
//! single-scattering reference when limited to one bounce, the terrain's closed form,
//! determinism, progressive accumulation and the noise estimate.

use std::time::Duration;

use cloudscape::scene::Scene;
use cloudscape::scene::parse::apply_override;
use cloudscape::{Frame, Quality, RenderManager};
use glam::Vec3;

fn scene(w: u32, h: u32, overrides: &[&str]) -> Scene {
    let mut s = Scene::bundled_patch();
    s.render.width = w;
    s.render.height = h;
    for o in overrides {
        apply_override(&mut s, o).unwrap();
    }
    s
}

/// The physical mode: the clouds alone on black, lit by the sun only.
const PHYSICAL: &[&str] = &[
    "sky.model=black",
    "clouds.ambient=0",
    "clouds.multiscatter=false",
    "clouds.powder=false",
    "terrain.enabled=false",
];

fn with(base: &[&str], more: &[&str]) -> Vec<String> {
    base.iter().chain(more).map(|s| (*s).to_string()).collect()
}

fn render(s: &Scene) -> Frame {
    RenderManager::new().render(s)
}

fn mean(f: &Frame) -> Vec3 {
    f.radiance.iter().copied().sum::<Vec3>() / f.radiance.len() as f32
}

/// Limited to one scattering event, the path tracer estimates single scattering: its frame
/// mean agrees with the `reference` integrator's within its own noise (4 standard errors,
/// from `noise_rel`) plus 1 % for the reference's discretisation and the shared pixel centres,
/// on a uniform box and on the procedural clouds, with the sun behind and in front.
#[test]
fn one_bounce_matches_the_single_scattering_reference() {
    let cases: [&[&str]; 3] = [
        &[
            "clouds.shape=uniform",
            "clouds.density=0.0005",
            "clouds.extent=4000",
            "clouds.thickness=1000",
            "camera.distance=9000",
            "camera.pivot=[0,2000,0]",
        ],
        &["sun.azimuth_deg=30", "sun.zenith_deg=40"],
        &[
            "sun.azimuth_deg=210",
            "sun.zenith_deg=70",
            "clouds.phase_g=0.6",
            "camera.pitch_deg=12",
        ],
    ];
    for case in cases {
        let o = with(PHYSICAL, case);
        let o: Vec<&str> = o.iter().map(String::as_str).collect();
        let reference = render(&scene(
            48,
            36,
            &with(&o, &["render.integrator=reference"])
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
        ));
        let path = render(&scene(
            48,
            36,
            &with(
                &o,
                &[
                    "render.integrator=path",
                    "render.spp=256",
                    "render.max_bounces=1",
                ],
            )
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
        ));
        let (r, p) = (mean(&reference), mean(&path));
        let noise = path.stats.noise_rel.expect("256 spp");
        let rel = ((p - r).length() / r.length()) as f64;
        eprintln!("{case:?}: path {p} reference {r}: {rel:.4} (noise {noise:.4})");
        assert!(
            rel < 4.0 * noise + 0.01,
            "{case:?}: path {p} vs reference {r}: {rel:.4} (noise {noise:.4})"
        );
        assert!(path.stats.mean_path_vertices <= 1.0);
    }
}

/// All orders are brighter than single scattering, by a factor that grows with the albedo:
/// multiple scattering adds light and never removes it.
#[test]
fn more_bounces_add_light() {
    let o = with(
        PHYSICAL,
        &[
            "render.integrator=path",
            "render.spp=32",
            "clouds.albedo=0.99",
        ],
    );
    let o: Vec<&str> = o.iter().map(String::as_str).collect();
    let one = render(&scene(
        48,
        36,
        &[o.clone(), vec!["render.max_bounces=1"]].concat(),
    ));
    let all = render(&scene(48, 36, &o));
    let (m1, ma) = (mean(&one).x, mean(&all).x);
    eprintln!("single {m1} all orders {ma}");
    assert!(ma > 1.5 * m1, "all orders {ma} vs single {m1}");
    assert!(all.stats.mean_path_vertices > one.stats.mean_path_vertices);
}

/// Terrain only, black sky, sun high: a Lambertian surface under a directional light gives
/// `(albedo/π)·E·cos θ`, which is what the rasterizer's Gouraud shading computes at the
/// vertices. The frame means agree within 2 % (the path tracer interpolates normals per
/// point, and shadows the terrain by itself).
#[test]
fn terrain_only_matches_the_rasterizer() {
    let base = [
        "sky.model=black",
        "clouds.enabled=false",
        "sun.zenith_deg=25",
    ];
    let raster = render(&scene(96, 72, &base));
    let path = render(&scene(
        96,
        72,
        &[&base[..], &["render.integrator=path", "render.spp=4"]].concat(),
    ));
    let (r, p) = (mean(&raster), mean(&path));
    let rel = (p - r).length() / r.length();
    eprintln!("terrain: path {p} raster {r}: {rel:.4}");
    assert!(rel < 0.02, "path {p} vs raster {r}: {rel}");
    // One bounce (the terrain) and nothing after it: the black sky returns nothing.
    assert!(path.stats.mean_path_vertices <= 1.0);
}

/// Same scene, same seed: the same pixels on one and two threads; another seed changes them.
#[test]
fn identical_pixels_on_one_and_two_threads() {
    let s = scene(40, 30, &["render.integrator=path", "render.spp=3"]);
    let on = |threads: usize, s: &Scene| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| render(s))
    };
    let (a, b) = (on(1, &s), on(2, &s));
    assert_eq!(a.radiance, b.radiance);
    assert_eq!(a.stats.paths, b.stats.paths);
    let mut other = s.clone();
    other.render.sample_seed = 1;
    assert_ne!(on(2, &other).radiance, a.radiance);
}

/// Accumulated one sample per call (the viewer, with a zero time budget) or all at once (the
/// command line): the same picture, bit for bit, and the stats count the samples so far.
#[test]
fn progressive_accumulation_equals_one_shot() {
    let s = scene(40, 30, &["render.integrator=path", "render.spp=4"]);
    let once = render(&s);
    let mut r = RenderManager::new();
    r.path_time_budget = Some(Duration::ZERO);
    let mut last = None;
    for k in 1..=4 {
        let f = r.render(&s);
        assert_eq!(f.stats.spp, k);
        last = Some(f);
    }
    let last = last.unwrap();
    assert_eq!(last.radiance, once.radiance);
    assert_eq!(once.stats.spp, 4);
    // Done: another call adds nothing.
    assert_eq!(r.render(&s).stats.spp, 4);
    // A preview is one fresh sample per call.
    assert_eq!(r.render_with(&s, Quality::Preview).stats.spp, 1);
}

/// The noise estimate falls as 1/√spp (×½ from 8 to 32 spp, within 25 %), and the frame's
/// actual deviation from a 4× longer render agrees with it in size.
#[test]
fn noise_estimate_falls_as_one_over_root_spp() {
    let o = with(PHYSICAL, &["render.integrator=path"]);
    let o: Vec<&str> = o.iter().map(String::as_str).collect();
    let at = |spp: u32, seed: u32| {
        let mut s = scene(48, 36, &o);
        s.render.spp = spp;
        s.render.sample_seed = seed;
        render(&s)
    };
    let (f8, f32_) = (at(8, 0), at(32, 0));
    let (n8, n32) = (f8.stats.noise_rel.unwrap(), f32_.stats.noise_rel.unwrap());
    let ratio = n32 / n8;
    eprintln!("noise {n8} → {n32}");
    assert!((ratio - 0.5).abs() < 0.125, "noise {n8} → {n32}: ×{ratio}");
    // The frame mean of two independent 8-spp renders differs by about √2 · noise.
    let other = at(8, 7);
    let (a, b) = (mean(&f8).x as f64, mean(&other).x as f64);
    let diff = (a - b).abs() / a;
    assert!(
        diff < 5.0 * std::f64::consts::SQRT_2 * n8,
        "means differ by {diff}, noise {n8}"
    );
    assert!(at(1, 0).stats.noise_rel.is_none());
}

/// The bundled default scene (terrain and clouds to the horizon) at `w × h`.
fn horizon_scene(w: u32, h: u32, overrides: &[&str]) -> Scene {
    let mut s = Scene::bundled_default();
    assert!(
        s.terrain.lod && s.clouds.horizon,
        "the default reaches the horizon"
    );
    s.render.width = w;
    s.render.height = h;
    for o in overrides {
        apply_override(&mut s, o).unwrap();
    }
    s
}

/// Relative RMSE of `image` against `reference` over the frame.
fn rel_rmse(image: &Frame, reference: &Frame) -> f64 {
    let (mut err, mut norm) = (0.0f64, 0.0f64);
    for (a, b) in image.radiance.iter().zip(&reference.radiance) {
        err += f64::from((*a - *b).length_squared());
        norm += f64::from(b.length_squared());
    }
    (err / norm).sqrt()
}

/// On the default scene the path tracer sees the ground to the horizon, as the rasterizer's
/// levels of detail draw it: clouds off, its frame is within 6 % (rel. RMSE, noise included)
/// of the `fast` frame from the default camera 6.8 km up and from one 1.1 km up looking
/// level — where the patch alone ended 6 km out, and the sky showed beyond.
#[test]
fn the_ground_reaches_the_horizon() {
    for camera in [&[][..], &["camera.pitch_deg=5", "camera.distance=3000"][..]] {
        let base = [camera, &["clouds.enabled=false"][..]].concat();
        let raster = render(&horizon_scene(88, 75, &base));
        let path = render(&horizon_scene(
            88,
            75,
            &[&base[..], &["render.integrator=path", "render.spp=8"]].concat(),
        ));
        let e = rel_rmse(&path, &raster);
        let (p, r) = (mean(&path), mean(&raster));
        eprintln!("{camera:?}: rel RMSE {e:.4}, means {p} / {r}");
        assert!(e < 0.06, "{camera:?}: path is {e:.4} from the raster");
        assert!(
            (p - r).length() < 0.03 * r.length(),
            "{camera:?}: {p} vs {r}"
        );
    }
}

/// The cloud layer beyond the box, seen from 40 km out (outside the box), limited to one
/// scattering event: the path tracer's mean matches the `reference` integrator's far march
/// within its noise (4 standard errors) plus 1.5 %: the layer's tracking on the curved planet
/// and the march agree on the same field.
#[test]
fn one_bounce_matches_the_reference_on_the_far_layer() {
    let o = with(
        PHYSICAL,
        &[
            "camera.pivot=[40000.0,1500.0,0.0]",
            "camera.distance=6000",
            "camera.pitch_deg=10",
        ],
    );
    let o: Vec<&str> = o.iter().map(String::as_str).collect();
    let reference = render(&horizon_scene(
        48,
        40,
        &[&o[..], &["render.integrator=reference"]].concat(),
    ));
    let path = render(&horizon_scene(
        48,
        40,
        &[
            &o[..],
            &[
                "render.integrator=path",
                "render.spp=128",
                "render.max_bounces=1",
            ],
        ]
        .concat(),
    ));
    let (r, p) = (mean(&reference), mean(&path));
    let noise = path.stats.noise_rel.expect("128 spp");
    let rel = ((p - r).length() / r.length()) as f64;
    eprintln!("far layer: path {p} reference {r}: {rel:.4} (noise {noise:.4})");
    assert!(r.length() > 0.005, "the layer is in view: {r}");
    assert!(
        rel < 4.0 * noise + 0.015,
        "path {p} vs reference {r}: {rel:.4} (noise {noise:.4})"
    );
}

/// The default scene to the horizon, clouds and terrain: the same pixels on one and two
/// threads.
#[test]
fn the_horizon_scene_is_identical_on_one_and_two_threads() {
    let s = horizon_scene(32, 24, &["render.integrator=path", "render.spp=2"]);
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| render(&s))
    };
    assert_eq!(on(1).radiance, on(2).radiance);
}

/// The layer 100 km and more away, seen from the default camera with one bounce: the
/// `reference` integrator's far march, which marches toward the sun at every sample, is within
/// 8 % of the path tracer's exact single scattering there (its view steps, a fraction of the
/// distance, leave it a few per cent dark), and within 2 % over the frame. The sun-depth
/// grids it read before made that band a third too bright.
#[test]
fn the_reference_is_right_about_the_far_layer() {
    let reference = render(&horizon_scene(
        66,
        56,
        &[PHYSICAL, &["render.integrator=reference"]].concat(),
    ));
    let path = render(&horizon_scene(
        66,
        56,
        &[
            PHYSICAL,
            &[
                "render.integrator=path",
                "render.spp=96",
                "render.max_bounces=1",
            ],
        ]
        .concat(),
    ));
    // The top eighth of the frame: the layer beyond about 100 km.
    let band = |f: &Frame| {
        let rows = f.height as usize / 8;
        let w = f.width as usize;
        f.radiance[..rows * w].iter().copied().sum::<Vec3>() / (rows * w) as f32
    };
    let (r, p) = (band(&reference), band(&path));
    let far = ((r - p).length() / p.length()) as f64;
    let (rm, pm) = (mean(&reference), mean(&path));
    let whole = ((rm - pm).length() / pm.length()) as f64;
    let noise = path.stats.noise_rel.expect("96 spp");
    eprintln!("far band: reference {r} path {p}: {far:.4}; frame {whole:.4} (noise {noise:.4})");
    assert!(p.length() > 0.005, "the far layer is in view: {p}");
    assert!(far < 0.08, "far band: reference {r} vs path {p}: {far:.4}");
    assert!(
        whole < 4.0 * noise + 0.02,
        "frame: {rm} vs {pm}: {whole:.4}"
    );
}
