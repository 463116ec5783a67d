//! The terrain pass: Gouraud vertex colours (Lambert diffuse, sky ambient, the clouds'
//! Beer–Lambert shadow), our rasterizer's visibility buffer, and its resolve into the frame,
//! seen through the air in front of each pixel (`sky.aerial_perspective`).
//! The raster (which triangle, which weights, which depth per pixel) depends on the camera and
//! the mesh only, and the vertex colours on everything but the camera, so each is cached apart.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use glam::Vec3;
use rayon::prelude::*;

use super::super::cache::{
    Cache, CacheEvent, MediumKey, ShadingKey, Skip, SkyKey, Visibility, VisibilityKey, mesh_key,
};
use super::super::frame::FrameContext;
use super::super::setup::Setup;
use super::super::{FrameStats, Pass, Quality, RenderManager};
use super::light::Light;
use crate::raster::{
    EdgeSamples, NO_TRIANGLE, VisibilityTarget, rasterize_visibility,
    rasterize_visibility_antialiased, resolve,
};
use crate::sky::Sky;
use crate::terrain::{Materials, Mesh};
use crate::volume::march::{MarchContext, SunShadow};

impl RenderManager {
    /// Draws the terrain into `color`; returns its visibility buffer (whose depths bound the
    /// view rays) and its vertex colours, or `None` when no terrain was drawn.
    pub(in crate::render) fn terrain(
        &mut self,
        frame: &FrameContext<'_>,
        setup: &Setup,
        light: &Light,
        ctx: Option<&MarchContext<'_>>,
        color: &mut [Vec3],
        stats: &mut FrameStats,
    ) -> Option<(Arc<Visibility>, Arc<Vec<Vec3>>)> {
        let FrameContext {
            scene,
            view,
            quality,
            cancel,
            aerial,
            ..
        } = *frame;
        let cancelled = || cancel.load(Ordering::Relaxed);
        let sky: &Sky = &setup.sky;
        let (w, h) = (view.width, view.height);
        let n = w as usize * h as usize;
        let mut terrain_vis = None;
        let terrain_culled = scene.render.skip_empty
            && setup.mesh.as_ref().is_some_and(|m| {
                let b = m.bounds();
                view.outside_frustum(b.min, b.max)
            });
        match &setup.mesh {
            Some(_) if terrain_culled => stats.passes_skipped.push(Skip::TerrainOutsideFrame),
            Some(mesh) => {
                let materials = Materials::of(&scene.terrain);
                let key = ShadingKey {
                    terrain: scene.terrain.clone(),
                    sky: SkyKey::of(scene),
                    medium: light.medium.as_ref().map(|_| {
                        MediumKey::new(&scene.clouds, scene.render.time, scene.render.skip_empty)
                    }),
                    integrator: scene.render.integrator,
                    light_steps: scene.render.light_steps,
                    reference_refinement: self.reference_refinement.to_bits(),
                    sun_grid: light.sun_grid.clone(),
                    vertices: mesh.positions.len(),
                };
                let vertex_colors = match &self.shading {
                    Some((k, c)) if *k == key => {
                        stats.caches.push((Cache::TerrainShading, CacheEvent::Hit));
                        c.clone()
                    }
                    _ => {
                        let (c, light_samples) =
                            shade_vertices(mesh, &materials, sky, light.sun_on, ctx, cancel);
                        stats.light_samples += light_samples;
                        stats
                            .caches
                            .push((Cache::TerrainShading, CacheEvent::Rebuilt));
                        let c = Arc::new(c);
                        if !cancelled() {
                            self.shading = Some((key, c.clone()));
                        }
                        c
                    }
                };
                // The raster (which triangle, which weights, which depth per pixel) depends on
                // the camera and the mesh only: a new moment seen from a still camera resolves
                // the new vertex colours through the last frame's visibility buffer.
                let vis_key = VisibilityKey {
                    camera: scene.camera.clone(),
                    size: (w, h),
                    mesh: mesh_key(&scene.terrain),
                    vertices: mesh.positions.len(),
                    antialias: antialiased(scene, quality),
                };
                let vis = match self.visibility.take() {
                    Some((k, v)) if k == vis_key => {
                        stats.caches.push((Cache::TerrainRaster, CacheEvent::Hit));
                        self.visibility = Some((k, v.clone()));
                        v
                    }
                    old => {
                        // The last frame's buffers when nothing else holds them (a moving
                        // camera rebuilds the raster every frame: no fresh pages; the raster
                        // clears them as it draws).
                        let recycled = old
                            .and_then(|(_, v)| Arc::try_unwrap(v).ok())
                            .filter(|v| v.triangle.len() == n);
                        let mut v = match recycled {
                            Some(v) => v,
                            None => Visibility {
                                triangle: vec![NO_TRIANGLE; n],
                                weights: vec![Vec3::ZERO; n],
                                inv_depth: vec![0.0; n],
                                edges: EdgeSamples::default(),
                                triangles_drawn: 0,
                            },
                        };
                        let target = VisibilityTarget {
                            width: w as usize,
                            height: h as usize,
                            triangle: &mut v.triangle,
                            weights: &mut v.weights,
                            inv_depth: &mut v.inv_depth,
                        };
                        let rs = if vis_key.antialias {
                            let (rs, edges) = rasterize_visibility_antialiased(
                                view,
                                &mesh.positions,
                                &mesh.indices,
                                target,
                            );
                            v.edges = edges;
                            rs
                        } else {
                            v.edges = EdgeSamples::default();
                            rasterize_visibility(view, &mesh.positions, &mesh.indices, target)
                        };
                        v.triangles_drawn = rs.triangles_drawn;
                        let v = Arc::new(v);
                        self.visibility = Some((vis_key, v.clone()));
                        stats
                            .caches
                            .push((Cache::TerrainRaster, CacheEvent::Rebuilt));
                        v
                    }
                };
                resolve(
                    &mesh.indices,
                    &vertex_colors,
                    &vis.triangle,
                    &vis.weights,
                    color,
                );
                if let Some(air) = aerial {
                    air.apply_to_surfaces(w as usize, &vis.inv_depth, color);
                }
                stats.triangles_drawn = vis.triangles_drawn;
                terrain_vis = Some((vis, vertex_colors));
                stats.passes_run.push(Pass::Terrain);
            }
            None => stats.passes_skipped.push(match &setup.terrain_error {
                Some(e) => Skip::TerrainUnreadable(e.clone()),
                None => Skip::TerrainDisabled,
            }),
        }
        terrain_vis
    }
}

/// Whether a frame draws the terrain's edge pixels at sub-samples: full-quality frames of
/// the marching integrators with `render.antialias` (`path` draws every pixel itself).
pub(in crate::render) fn antialiased(scene: &crate::scene::Scene, quality: Quality) -> bool {
    scene.render.antialias
        && quality == Quality::Full
        && scene.render.integrator != crate::scene::Integrator::Path
}

/// One vertex's Gouraud colour (see [`shade_vertices`]) and the light samples it took; without
/// a march context the clouds cast no shadow.
pub(in crate::render) fn shade_vertex(
    p: Vec3,
    normal: Vec3,
    materials: &Materials,
    sky: &Sky,
    sun_on: bool,
    ctx: Option<&MarchContext<'_>>,
) -> (Vec3, u32) {
    let ambient = sky.ambient_irradiance * (0.5 * (1.0 + normal.y));
    let cos = normal.dot(sky.light_dir).max(0.0);
    let SunShadow {
        transmittance: t_cloud,
        samples,
    } = match ctx {
        Some(ctx) if sun_on && cos > 0.0 => ctx.sun_transmittance_from(p),
        _ => SunShadow {
            transmittance: 1.0,
            samples: 0,
        },
    };
    let direct = if sun_on {
        sky.sun_irradiance * (cos * t_cloud)
    } else {
        Vec3::ZERO
    };
    let albedo_over_pi = materials.albedo(p.y, normal) * std::f32::consts::FRAC_1_PI;
    (albedo_over_pi * (direct + ambient), samples)
}

/// Gouraud vertex colours: `albedo/π·(max(0, N·L)·E_sun·T_cloud + E_sky·(1 + N_y)/2)`, with
/// each vertex's albedo from its material. Returns the colours and the light samples taken.
fn shade_vertices(
    mesh: &Mesh,
    materials: &Materials,
    sky: &Sky,
    sun_on: bool,
    ctx: Option<&MarchContext<'_>>,
    cancel: &AtomicBool,
) -> (Vec<Vec3>, u64) {
    let shaded: Vec<(Vec3, u32)> = mesh
        .positions
        .par_iter()
        .zip(mesh.normals.par_iter())
        .map(|(p, nrm)| {
            let ctx = ctx.filter(|_| !cancel.load(Ordering::Relaxed));
            shade_vertex(*p, *nrm, materials, sky, sun_on, ctx)
        })
        .collect();
    let samples = shaded.iter().map(|s| s.1 as u64).sum();
    (shaded.into_iter().map(|s| s.0).collect(), samples)
}
