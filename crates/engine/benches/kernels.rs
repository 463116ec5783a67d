//! Criterion benches of the hot kernels, so regressions show up: one density sample, the sun
//! transmittance (the design's light march and our grid lookup), one cloud row of the default
//! frame, the sun-depth grid build, the terrain rasterization of the default frame, and the
//! sky's tables (per haze and per sun change).
//!
//! `cargo bench --bench kernels` (whole frames: `cloudscape bench`).

use std::hint::black_box;
use std::sync::Arc;

use cloudscape::camera::View;
use cloudscape::math::pixel_jitter;
use cloudscape::raster::{RasterTarget, rasterize};
use cloudscape::scene::{Integrator, Scene, SkyModel};
use cloudscape::sky::{AtmosphereTables, Sky};
use cloudscape::terrain::Mesh;
use cloudscape::volume::density::{CloudMedium, CloudTextures};
use cloudscape::volume::march::MarchContext;
use cloudscape::volume::sun::{SunDepthGrid, march_equal_steps};
use criterion::{Criterion, criterion_group, criterion_main};
use glam::Vec3;

struct Fixture {
    scene: Scene,
    medium: CloudMedium,
    to_sun: Vec3,
    points: Vec<Vec3>,
}

fn fixture() -> Fixture {
    let scene = Scene::bundled_patch();
    let textures = Arc::new(CloudTextures::bake(scene.clouds.seed));
    let medium = CloudMedium::new(&scene.clouds, 0.0, Some(textures));
    let (zen, az) = (
        scene.sun.zenith_deg.to_radians(),
        scene.sun.azimuth_deg.to_radians(),
    );
    let to_sun = Vec3::new(
        (zen.sin() * az.sin()) as f32,
        zen.cos() as f32,
        (zen.sin() * az.cos()) as f32,
    );
    // Points spread through the cloud box (a fixed lattice, no randomness).
    let (lo, hi) = (medium.bounds.min, medium.bounds.max);
    let points = (0..4096)
        .map(|k| {
            let f = |m: u32, n: u32| ((k * m + 7) % n) as f32 / n as f32;
            lo + (hi - lo) * Vec3::new(f(37, 1021), f(11, 257), f(53, 1031))
        })
        .collect();
    Fixture {
        scene,
        medium,
        to_sun,
        points,
    }
}

fn kernels(c: &mut Criterion) {
    let fx = fixture();
    c.bench_function("density_sample (4096 points)", |b| {
        b.iter(|| {
            let mut sum = 0.0f32;
            for p in &fx.points {
                sum += fx.medium.sigma_t(black_box(*p));
            }
            sum
        });
    });
    c.bench_function("light_march seed 8 steps (4096 points)", |b| {
        b.iter(|| {
            let mut sum = 0.0f32;
            for p in &fx.points {
                sum += march_equal_steps(&fx.medium, black_box(*p), fx.to_sun, 8).tau;
            }
            sum
        });
    });
    let grid = SunDepthGrid::build(&fx.medium, fx.to_sun);
    c.bench_function("light_grid lookup (4096 points)", |b| {
        b.iter(|| {
            let mut sum = 0.0f32;
            for p in &fx.points {
                sum += grid.tau(black_box(*p));
            }
            sum
        });
    });

    // One row through the middle of the default frame (1056 px), `fast` and `seed`.
    let (w, h) = (fx.scene.render.width, fx.scene.render.height);
    let view = View::new(&fx.scene.camera, w, h);
    for (name, integrator, steps) in [
        ("cloud_row fast 64 (1056 px)", Integrator::Fast, 64),
        (
            "cloud_row seed 240/8 (1056 px)",
            Integrator::EqualSteps,
            240,
        ),
    ] {
        let ctx = MarchContext {
            integrator,
            medium: &fx.medium,
            sun_grid: (integrator == Integrator::Fast).then_some(&grid),
            scattered: None,
            to_sun: fx.to_sun,
            sun_irradiance: Vec3::splat(6.0),
            albedo: 0.98,
            g: 0.5,
            ambient: Vec3::splat(0.3),
            multiscatter: true,
            powder: false,
            view_steps: steps,
            light_steps: 8,
            max_view_step_m: f32::INFINITY,
            horizon: None,
            reference_refinement: 1.0,
        };
        let j = h / 3;
        c.bench_function(name, |b| {
            b.iter(|| {
                let mut sum = Vec3::ZERO;
                for i in 0..w {
                    let ray = view.ray(i, j);
                    if let Some((t0, t1)) = fx.medium.bounds.intersect(&ray, f32::INFINITY) {
                        sum += ctx.march(&ray, t0, t1, pixel_jitter(i, j, 0)).radiance;
                    }
                }
                sum
            });
        });
    }

    let mut slow = c.benchmark_group("light_pass");
    slow.sample_size(10);
    slow.bench_function("sun_depth_grid build (sun-aligned, full)", |b| {
        b.iter(|| SunDepthGrid::build(&fx.medium, fx.to_sun).samples);
    });
    slow.bench_function("sun_depth_grid build_preview (sun-aligned, half)", |b| {
        b.iter(|| SunDepthGrid::build_preview(&fx.medium, fx.to_sun).samples);
    });
    slow.bench_function("cloud noise textures bake (per seed, cold setup)", |b| {
        b.iter(|| cloudscape::volume::density::CloudTextures::bake(black_box(1)));
    });
    slow.finish();

    c.bench_function("sky atmosphere tables (per haze)", |b| {
        b.iter(|| AtmosphereTables::new(black_box(1.0)));
    });
    let tables = AtmosphereTables::new(fx.scene.sky.haze);
    c.bench_function("sky view table and ambient (per sun change)", |b| {
        b.iter(|| Sky::with_tables(black_box(&fx.scene.sun), SkyModel::Atmosphere, &tables));
    });
    let mesh = Mesh::terrain(&fx.scene.terrain, None);
    let colors = vec![Vec3::splat(0.2); mesh.positions.len()];
    let n = w as usize * h as usize;
    let (mut color, mut inv_depth) = (vec![Vec3::ZERO; n], vec![0.0f32; n]);
    c.bench_function("terrain rasterize 256² quads at 1056×900", |b| {
        b.iter(|| {
            color.fill(Vec3::ZERO);
            inv_depth.fill(0.0);
            rasterize(
                &view,
                &mesh.positions,
                &colors,
                &mesh.indices,
                RasterTarget {
                    width: w as usize,
                    height: h as usize,
                    color: &mut color,
                    inv_depth: &mut inv_depth,
                },
            )
            .triangles_drawn
        });
    });
}

criterion_group!(benches, kernels);
criterion_main!(benches);
