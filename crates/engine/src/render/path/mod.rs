//! The `path` integrator's pass: the whole frame (terrain, sky, clouds) by path tracing,
//! `render.spp` samples per pixel, accumulated progressively.
//!
//! Samples are added one pass over the image at a time, and each pixel's sum adds them in
//! sample order, so a frame accumulated over many calls (the viewer, while the camera is
//! still) is bit-identical to one rendered at once (the command line), on any thread count.
//! The accumulation outlives frames: the next call for the same scene and quality continues
//! where the last one stopped, until `render.spp`.

pub mod trace;

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::cache::MediumKey;
use super::frame::FrameContext;
use super::passes::light::Light;
use super::setup::Setup;
use super::{FrameStats, Pass, Quality, RenderManager};
use crate::sampling::SampleStream;
use crate::scene::Scene;
use crate::scene::{CloudShape, Terrain};
use crate::terrain::heightfield::Heightfield;
use crate::terrain::nested::NestedHeightfield;
use crate::terrain::{Ground, load_heightmap};
use crate::volume::density::CloudMedium;
use crate::volume::horizon::{HorizonLayer, reach_for};
use crate::volume::tracking::LayerTracking;
use trace::{Environment, PathGround, PathMedium, PathSample, PathScene};

/// The nested ground is centred on the eye's ground point rounded to this (m), so a camera
/// that moves a little (an orbit's preview) keeps it: well inside the finest level's half.
const GROUND_CENTRE_STEP_M: f64 = 500.0;
/// The eye height the ground's reach is sized for is rounded up to this (m).
const GROUND_HEIGHT_STEP_M: f64 = 1_000.0;

/// What the nested ground was built for: the terrain, its centre (x, z) and reach (bits).
type GroundKey = (Terrain, [u64; 2], u64);

/// What the `path` integrator traces beyond the patch and the box, kept while its keys hold:
/// the ground to the horizon (`terrain.lod`) and the cloud layer beyond the box
/// (`clouds.horizon`).
#[derive(Default)]
pub(in crate::render) struct PathWorld {
    /// The nested ground and what it was built for.
    ground: Option<(GroundKey, Arc<NestedHeightfield>)>,
    /// The medium's key and the reach (bits) the layer was built for.
    layer: Option<((MediumKey, u32), Arc<LayerTracking>)>,
}

impl PathWorld {
    /// The ground to the horizon around `eye` (`None`: its heightmap cannot be read).
    fn ground(&mut self, t: &Terrain, eye: Vec3) -> Option<Arc<NestedHeightfield>> {
        let snap = |v: f32| (f64::from(v) / GROUND_CENTRE_STEP_M).round() * GROUND_CENTRE_STEP_M;
        let centre = [snap(eye.x), snap(eye.z)];
        let map = load_heightmap(t).ok()?;
        let ground = Ground::new(t, map).bent(t.planet_radius_m);
        let height =
            (f64::from(eye.y).max(0.0) / GROUND_HEIGHT_STEP_M).ceil() * GROUND_HEIGHT_STEP_M;
        let max_y = ground.max_height_m();
        let reach = crate::terrain::lod::reach_m(height + max_y, max_y, t.planet_radius_m);
        let key = (t.clone(), centre.map(f64::to_bits), reach.to_bits());
        if let Some((k, g)) = &self.ground
            && *k == key
        {
            return Some(g.clone());
        }
        let started = Instant::now();
        let g = Arc::new(NestedHeightfield::around(
            &ground,
            glam::DVec2::from_array(centre),
            reach,
        ));
        log::debug!(
            "path ground to the horizon built in {:.1} ms",
            started.elapsed().as_secs_f64() * 1e3
        );
        self.ground = Some((key, g.clone()));
        Some(g)
    }

    /// The cloud layer beyond the box `near` for `eye`.
    fn layer(
        &mut self,
        scene: &Scene,
        textures: &Arc<crate::volume::density::CloudTextures>,
        near: &CloudMedium,
        eye: Vec3,
    ) -> Arc<LayerTracking> {
        let clouds = &scene.clouds;
        let top = (clouds.altitude + clouds.thickness) as f32;
        let reach = reach_for(eye, top, scene.terrain.planet_radius_m);
        let key = (
            MediumKey::new(clouds, scene.render.time, scene.render.skip_empty),
            reach.to_bits(),
        );
        if let Some((k, l)) = &self.layer
            && *k == key
        {
            return l.clone();
        }
        let started = Instant::now();
        let medium = CloudMedium::layer_to_horizon_columns(
            clouds,
            scene.render.time,
            textures.clone(),
            glam::Vec2::ZERO,
            reach,
        )
        .with_skipping(scene.render.skip_empty);
        let layer = Arc::new(LayerTracking::new(HorizonLayer::for_tracking(
            Arc::new(medium),
            near.bounds,
            scene.terrain.planet_radius_m,
            reach,
        )));
        log::debug!(
            "path cloud layer built in {:.1} ms",
            started.elapsed().as_secs_f64() * 1e3
        );
        self.layer = Some((key, layer.clone()));
        layer
    }
}

/// The running sums of one scene's samples.
pub(in crate::render) struct PathAccumulation {
    /// The scene (with `render.spp` cleared) and quality the sums belong to.
    key: (Scene, Quality),
    /// Samples per pixel so far.
    samples: u32,
    /// Σ radiance per pixel.
    sum: Vec<DVec3>,
    /// Σ luminance² per pixel (the noise estimate).
    luminance_sq: Vec<f64>,
    /// Σ vertices over all paths.
    vertices: u64,
    /// Σ density evaluations over all paths.
    density_samples: u64,
}

/// Rec. 709 luminance of linear RGB.
fn luminance(l: DVec3) -> f64 {
    l.dot(DVec3::new(0.2126, 0.7152, 0.0722))
}

impl PathAccumulation {
    fn new(key: (Scene, Quality), pixels: usize) -> PathAccumulation {
        PathAccumulation {
            key,
            samples: 0,
            sum: vec![DVec3::ZERO; pixels],
            luminance_sq: vec![0.0; pixels],
            vertices: 0,
            density_samples: 0,
        }
    }

    /// The standard error of the frame's mean luminance relative to it: `None` below two
    /// samples per pixel (no per-pixel variance yet) or on a black frame.
    fn noise_rel(&self) -> Option<f64> {
        let n = f64::from(self.samples);
        if self.samples < 2 {
            return None;
        }
        let (mut mean_sum, mut var_sum) = (0.0f64, 0.0f64);
        for (s, q) in self.sum.iter().zip(&self.luminance_sq) {
            let l = luminance(*s);
            mean_sum += l / n;
            // Variance of the pixel's mean: the sample variance over n.
            var_sum += ((q - l * l / n) / (n - 1.0)).max(0.0) / n;
        }
        let pixels = self.sum.len().max(1) as f64;
        let mean = mean_sum / pixels;
        (mean > 0.0).then(|| var_sum.sqrt() / pixels / mean)
    }
}

impl RenderManager {
    /// Draws the frame into `color` by path tracing: continues the accumulation of this
    /// scene, adding passes of one sample per pixel until `render.spp`, the time budget
    /// ([`RenderManager::path_time_budget`]; a preview takes one pass) or a cancel.
    pub(in crate::render) fn path_pass(
        &mut self,
        frame: &FrameContext<'_>,
        setup: &Setup,
        light: &Light,
        color: &mut [Vec3],
        stats: &mut FrameStats,
    ) {
        let FrameContext {
            scene,
            view,
            quality,
            cancel,
            progress,
            aerial,
        } = *frame;
        let (w, h) = (view.width as usize, view.height as usize);
        // The ground and the clouds to the horizon where the scene has them; the patch and
        // the box otherwise.
        let (mut patch, mut nested) = (None, None);
        if setup.mesh.is_some() && scene.terrain.lod {
            nested = self.path_world.ground(&scene.terrain, view.eye);
        } else {
            patch = setup.mesh.as_deref().and_then(Heightfield::from_lattice);
        }
        let terrain = match (&nested, &patch) {
            (Some(n), _) => Some(PathGround::Horizon(n)),
            (None, Some(p)) => Some(PathGround::Patch(p)),
            _ => None,
        };
        let far = match (&light.medium, &setup.textures) {
            (Some(near), Some(tex))
                if scene.clouds.horizon && scene.clouds.shape == CloudShape::Worley =>
            {
                Some(self.path_world.layer(scene, tex, near, view.eye))
            }
            _ => None,
        };
        let materials = if nested.is_some() {
            crate::terrain::Materials::of(&scene.terrain)
        } else {
            crate::terrain::Materials::of_patch(&scene.terrain)
        };
        let path_scene = PathScene {
            medium: PathMedium {
                near: light.medium.as_deref(),
                far: far.as_deref(),
            },
            terrain,
            environment: Environment::Sky(&setup.sky),
            to_sun: setup.sky.light_dir,
            sun_irradiance: if light.sun_on {
                setup.sky.sun_irradiance
            } else {
                Vec3::ZERO
            },
            cloud_albedo: scene.clouds.albedo as f32,
            g: scene.clouds.phase_g as f32,
            terrain_materials: materials,
            max_bounces: scene.render.max_bounces.max(1),
        };
        let target = match quality {
            Quality::Full => scene.render.spp.max(1),
            Quality::Preview => 1,
        };
        let mut key_scene = scene.clone();
        key_scene.render.spp = 0;
        let key = (key_scene, quality);
        let mut acc = match self.path.take() {
            Some(a) if a.key == key && a.sum.len() == w * h && a.samples <= target => a,
            _ => PathAccumulation::new(key, w * h),
        };
        let budget = match quality {
            Quality::Full => self.path_time_budget,
            Quality::Preview => Some(Duration::ZERO),
        };
        let started = Instant::now();
        let mut samples_this_frame = 0u32;
        progress.announce(u64::from(target - acc.samples.min(target)) * h as u64);
        while acc.samples < target {
            let k = acc.samples;
            let pass: Option<Vec<PathSample>> = (0..h)
                .into_par_iter()
                .map(|j| {
                    if cancel.load(Ordering::Relaxed) {
                        return None;
                    }
                    let row = (0..w)
                        .map(|i| {
                            let mut rng =
                                SampleStream::new(i as u32, j as u32, k, scene.render.sample_seed);
                            let mut sample =
                                path_scene.radiance(view.ray(i as u32, j as u32), &mut rng);
                            // The camera sees the path from its first vertex on through the
                            // air in front of that vertex.
                            if let Some(air) = aerial
                                && sample.first_vertex_t > 0.0
                            {
                                let (x, y) = (i as f32 + 0.5, j as f32 + 0.5);
                                sample.radiance = air
                                    .along_ray(view, x, y, sample.first_vertex_t)
                                    .surface(sample.radiance);
                            }
                            sample
                        })
                        .collect::<Vec<_>>();
                    progress.advance(1);
                    Some(row)
                })
                .collect::<Option<Vec<Vec<PathSample>>>>()
                .map(|rows| rows.into_iter().flatten().collect());
            let Some(pass) = pass else {
                break;
            };
            acc.sum
                .par_iter_mut()
                .zip(acc.luminance_sq.par_iter_mut())
                .zip(pass.par_iter())
                .for_each(|((s, q), p)| {
                    let l = p.radiance.as_dvec3();
                    *s += l;
                    *q += luminance(l) * luminance(l);
                });
            acc.vertices += pass.iter().map(|p| u64::from(p.vertices)).sum::<u64>();
            acc.density_samples += pass.iter().map(|p| p.density_samples).sum::<u64>();
            acc.samples += 1;
            samples_this_frame += 1;
            if budget.is_some_and(|b| started.elapsed() >= b) {
                break;
            }
        }
        let n = f64::from(acc.samples.max(1));
        color
            .par_iter_mut()
            .zip(acc.sum.par_iter())
            .for_each(|(c, s)| *c = (*s / n).as_vec3());
        let paths = u64::from(acc.samples) * (w * h) as u64;
        stats.spp = acc.samples;
        stats.paths = paths;
        stats.mean_path_vertices = if paths > 0 {
            acc.vertices as f64 / paths as f64
        } else {
            0.0
        };
        stats.noise_rel = acc.noise_rel();
        stats.density_samples = acc.density_samples;
        stats.view_rays = u64::from(samples_this_frame) * (w * h) as u64;
        stats.passes_run.push(Pass::PathTrace);
        self.path = Some(acc);
    }
}
