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
use super::super::setup::{LOD_KEEP_FRAMES, LodMesh, Setup};
use super::super::{FrameStats, Pass, Quality, RenderManager, ShadedBlock};
use super::light::Light;
use crate::camera::View;
use crate::raster::{EdgeSamples, NO_TRIANGLE, VisibilityTarget, rasterize_surface, resolve};
use crate::sky::Sky;
use crate::sky::aerial::AerialPerspective;
use crate::terrain::lod::{self, BlockShape};
use crate::terrain::{Materials, Mesh};
use crate::volume::march::{MarchContext, SunShadow};
use std::collections::HashMap;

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
                    lod: setup.lod.as_ref().map(|l| l.generation),
                };
                let vertex_colors = match &self.shading {
                    Some((k, c)) if *k == key => {
                        stats.caches.push((Cache::TerrainShading, CacheEvent::Hit));
                        c.clone()
                    }
                    _ => {
                        let started = std::time::Instant::now();
                        let (c, light_samples) = match &setup.lod {
                            Some(lod) => self.shade_blocks(
                                lod,
                                &key,
                                quality,
                                &materials,
                                sky,
                                light.sun_on,
                                ctx,
                                cancel,
                            ),
                            None => {
                                shade_vertices(mesh, &materials, sky, light.sun_on, ctx, cancel)
                            }
                        };
                        log::debug!(
                            "terrain: {} vertices shaded in {:.1} ms",
                            mesh.positions.len(),
                            started.elapsed().as_secs_f64() * 1e3
                        );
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
                    lod: setup.lod.as_ref().map(|l| l.generation),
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
                        let started = std::time::Instant::now();
                        // The ground to the horizon surrounds the eye: its back faces are
                        // hidden (the patch's are not, seen from beyond its rim).
                        let (rs, edges) = rasterize_surface(
                            view,
                            &mesh.positions,
                            &mesh.indices,
                            target,
                            vis_key.antialias,
                            setup.lod.is_some(),
                        );
                        v.edges = edges;
                        v.triangles_drawn = rs.triangles_drawn;
                        log::debug!(
                            "terrain: {} triangles rasterized in {:.1} ms",
                            mesh.indices.len(),
                            started.elapsed().as_secs_f64() * 1e3
                        );
                        let v = Arc::new(v);
                        self.visibility = Some((vis_key, v.clone()));
                        stats
                            .caches
                            .push((Cache::TerrainRaster, CacheEvent::Rebuilt));
                        v
                    }
                };
                resolve_through_air(mesh, &vertex_colors, aerial, view, &vis, color);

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

/// The terrain's vertex colours `colors` seen from `view` through the air: `T · L + S` with
/// each vertex's own air, or `None` where the table does not hold a vertex exactly (behind
/// the eye, beyond the frame's sides: [`AerialPerspective::at_point`]).
fn seen_vertex_colors(
    air: &AerialPerspective,
    view: &View,
    positions: &[Vec3],
    colors: &[Vec3],
) -> Vec<Option<Vec3>> {
    positions
        .par_iter()
        .zip(colors.par_iter())
        .with_min_len(1024)
        .map(|(&p, &l)| air.at_point(view, p).map(|a| a.surface(l)))
        .collect()
}

/// Resolves the terrain's visibility buffer `vis` into `color`: the Gouraud colours seen
/// through the air in front of each pixel (`sky.aerial_perspective`), or without air when
/// `air` is `None`.
///
/// A triangle whose three vertices the air's table holds interpolates their seen colours:
/// across one triangle the air changes nearly linearly, because the level of detail keeps
/// a triangle's depth span a small share of its depth (the error is measured in
/// `the_air_over_a_triangle_is_its_vertices_air`), and there are about a third as many
/// vertices as terrain pixels. The others (beyond the frame's sides, or reaching behind
/// the eye) look the air up at each pixel.
pub(in crate::render) fn resolve_through_air(
    mesh: &Mesh,
    colors: &[Vec3],
    air: Option<&AerialPerspective>,
    view: &View,
    vis: &Visibility,
    color: &mut [Vec3],
) {
    let Some(air) = air else {
        resolve(&mesh.indices, colors, &vis.triangle, &vis.weights, color);
        return;
    };
    let seen = seen_vertex_colors(air, view, &mesh.positions, colors);
    let w = view.width as usize;
    color
        .par_chunks_mut(w.max(1))
        .zip(vis.triangle.par_chunks(w.max(1)))
        .zip(vis.weights.par_chunks(w.max(1)))
        .zip(vis.inv_depth.par_chunks(w.max(1)))
        .enumerate()
        .for_each(|(j, (((row, triangle), weights), inv_depth))| {
            for (i, (((c, &t), wt), &inv)) in row
                .iter_mut()
                .zip(triangle)
                .zip(weights)
                .zip(inv_depth)
                .enumerate()
            {
                let Some(tri) = mesh.indices.get(t as usize) else {
                    continue;
                };
                let [a, b, d] = tri.map(|v| seen[v as usize]);
                *c = match (a, b, d) {
                    (Some(a), Some(b), Some(d)) => a * wt.x + b * wt.y + d * wt.z,
                    _ => {
                        let [a, b, d] = tri.map(|v| colors[v as usize]);
                        let l = a * wt.x + b * wt.y + d * wt.z;
                        air.at(i as f32 + 0.5, j as f32 + 0.5, 1.0 / inv).surface(l)
                    }
                };
            }
        });
}

/// While the camera or the wind moves, a block keeps the shadows it was shaded with as long as
/// the wind has moved the clouds by at most this share of the block's cells: its Gouraud
/// colours cannot show a finer shift. Still frames shade every moment anew.
const PREVIEW_SHADOW_DRIFT_CELLS: f64 = 0.25;

impl RenderManager {
    /// The horizon terrain's vertex colours, block by block. A block the clouds cannot shadow
    /// (no sun ray from it meets their box) keeps its colours while the sun, sky and ground
    /// stay — the wind and the clouds' shape do not reach it; a block under their shadow
    /// keeps its colours for one moment, and in previews while the wind has moved the clouds
    /// by less than [`PREVIEW_SHADOW_DRIFT_CELLS`] of its cells. So a moving camera shades
    /// only the blocks that came into view, and a new moment only the blocks under the
    /// clouds. Returns the joined mesh's colours and the light samples taken.
    #[allow(clippy::too_many_arguments)]
    fn shade_blocks(
        &mut self,
        lod: &LodMesh,
        key: &ShadingKey,
        quality: Quality,
        materials: &Materials,
        sky: &Sky,
        sun_on: bool,
        ctx: Option<&MarchContext<'_>>,
        cancel: &AtomicBool,
    ) -> (Vec<Vec3>, u64) {
        let moment = ShadingKey {
            vertices: 0,
            lod: None,
            ..key.clone()
        };
        // The shadowed blocks' cache holds every moment of one scene; each block knows its own.
        let timeless = ShadingKey {
            medium: moment.medium.as_ref().map(|m| MediumKey {
                time: 0.0,
                ..m.clone()
            }),
            sun_grid: None,
            ..moment.clone()
        };
        let unshadowed = ShadingKey {
            medium: None,
            sun_grid: None,
            ..moment.clone()
        };
        for (cache, k) in [
            (&mut self.block_shading, &timeless),
            (&mut self.block_unshadowed, &unshadowed),
        ] {
            if cache.as_ref().is_none_or(|(c, _)| c != k) {
                *cache = Some((k.clone(), HashMap::new()));
            }
        }
        let (Some((_, shadowed)), Some((_, sunlit))) =
            (self.block_shading.as_mut(), self.block_unshadowed.as_mut())
        else {
            unreachable!("the block caches were just set")
        };
        let (time, wind_m_s) = moment
            .medium
            .as_ref()
            .map_or((0.0, 0.0), |m| (m.time, m.clouds.wind_velocity().length()));
        // Whether a block shaded under the clouds serves this frame.
        let current = |b: &BlockShape, e: &ShadedBlock| match quality {
            Quality::Full => {
                e.time == time
                    && match (&e.grid, &moment.sun_grid) {
                        (Some(a), Some(b)) => Arc::ptr_eq(a, b),
                        (None, None) => true,
                        _ => false,
                    }
            }
            Quality::Preview => {
                wind_m_s * (time - e.time).abs()
                    <= PREVIEW_SHADOW_DRIFT_CELLS * lod::cell_m(usize::from(b.level))
            }
        };
        // The clouds' box, widened by a tenth so that no interpolation of the sun-depth grid
        // at its rim is missed, and where the sun's rays from a block may meet it.
        let shadow = ctx.filter(|_| sun_on).map(|c| {
            let b = c.medium.bounds;
            let margin = 0.1 * (b.max - b.min);
            (b.min - margin, b.max + margin, c.to_sun)
        });
        // The layer to the horizon can shadow any block.
        let layer_everywhere = sun_on && ctx.is_some_and(|c| c.horizon.is_some());
        let under_clouds = |range: &std::ops::Range<usize>| -> bool {
            let Some((lo, hi, to_sun)) = shadow else {
                return false;
            };
            if layer_everywhere {
                return true;
            }
            if to_sun.y <= 1e-4 {
                return true;
            }
            let pts = &lod.mesh.positions[range.clone()];
            let (pmin, pmax) = pts.iter().fold(
                (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
                |(a, b), p| (a.min(*p), b.max(*p)),
            );
            // The block's box swept along the sun up to the clouds' top.
            let reach = ((hi.y - pmin.y) / to_sun.y).max(0.0);
            let (smin, smax) = (
                pmin.min(pmin + to_sun * reach),
                pmax.max(pmax + to_sun * reach),
            );
            smin.cmple(hi).all() && smax.cmpge(lo).all()
        };
        let mesh = &lod.mesh;
        // Whether the clouds can shadow each block: first, so the shading below and the
        // join after it agree on which cache a block is in.
        let shaded_under: Vec<bool> = lod.blocks.iter().map(|(_, r)| under_clouds(r)).collect();
        let missing: Vec<(BlockShape, std::ops::Range<usize>, bool)> = lod
            .blocks
            .iter()
            .zip(&shaded_under)
            .filter(|((b, _), shaded)| {
                let cached = if **shaded {
                    shadowed.get(b).is_some_and(|e| current(b, e))
                } else {
                    sunlit.contains_key(b)
                };
                !cached
            })
            .map(|((b, range), &shaded)| (*b, range.clone(), shaded))
            .collect();
        let fresh: Vec<(BlockShape, Vec<Vec3>, u64, bool)> = missing
            .par_iter()
            .map(|(b, range, shaded)| {
                let mut samples = 0u64;
                let colors = mesh.positions[range.clone()]
                    .iter()
                    .zip(&mesh.normals[range.clone()])
                    .map(|(p, n)| {
                        let ctx = ctx.filter(|_| *shaded && !cancel.load(Ordering::Relaxed));
                        let (c, s) = shade_vertex(*p, *n, materials, sky, sun_on, ctx);
                        samples += u64::from(s);
                        c
                    })
                    .collect();
                (*b, colors, samples, *shaded)
            })
            .collect();
        let cancelled = cancel.load(Ordering::Relaxed);
        let mut light_samples = 0;
        for (b, c, samples, shaded) in fresh {
            light_samples += samples;
            let entry = ShadedBlock {
                used: lod.generation,
                time,
                grid: moment.sun_grid.clone(),
                colors: Arc::new(c),
            };
            // Nothing shaded after a cancel (shadows left out) is kept.
            if shaded && cancelled {
                shadowed.insert(
                    b,
                    ShadedBlock {
                        time: f64::NAN,
                        ..entry
                    },
                );
                continue;
            }
            let cache = if shaded { &mut *shadowed } else { &mut *sunlit };
            cache.insert(b, entry);
        }
        let mut colors = Vec::with_capacity(mesh.positions.len());
        for ((b, _), &shaded) in lod.blocks.iter().zip(&shaded_under) {
            let entry = if shaded {
                shadowed.get_mut(b)
            } else {
                sunlit.get_mut(b)
            };
            if let Some(e) = entry {
                e.used = e.used.max(lod.generation);
                colors.extend_from_slice(&e.colors);
            }
        }
        // Blocks out of view stay a few frames, for a camera that returns.
        for cache in [shadowed, sunlit] {
            cache.retain(|_, e| e.used + LOD_KEEP_FRAMES >= lod.generation);
        }
        if cancelled {
            self.block_shading = None;
        }
        (colors, light_samples)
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
    let albedo_over_pi = materials.albedo_at(p, normal) * std::f32::consts::FRAC_1_PI;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    /// The air seen through each terrain pixel, from its triangle's vertices' air, is the air
    /// the table gives at the pixel's own depth and direction: within 0.3 % of the terrain's
    /// radiance over the terrain's pixels, from the default camera, from a low one looking
    /// at the horizon, from a high one looking down, and over the 12 km patch.
    #[test]
    fn the_air_over_a_triangle_is_its_vertices_air() {
        let mut low = Scene::default();
        low.camera.pitch_deg = 1.0;
        low.camera.pivot = [0.0, 200.0, 0.0];
        low.camera.distance = 600.0;
        let mut high = Scene::default();
        high.camera.pitch_deg = 55.0;
        high.camera.distance = 12000.0;
        let mut facing_sun = low.clone();
        facing_sun.camera.yaw_deg = facing_sun.sun.azimuth_deg + 180.0;
        for (name, mut scene) in [
            ("default", Scene::default()),
            ("low", low),
            ("high", high),
            ("facing the sun", facing_sun),
            ("patch", Scene::bundled_patch()),
        ] {
            scene.render.width = 264;
            scene.render.height = 225;
            scene.clouds.enabled = false;
            let mut r = RenderManager::new();
            r.render(&scene);
            let view = View::new(&scene.camera, 264, 225);
            let (Some((_, vis)), Some((_, colors)), Some((_, mesh)), Some((_, air))) =
                (&r.visibility, &r.shading, &r.drawn_mesh, &r.aerial)
            else {
                panic!("{name}: the frame drew terrain through the air");
            };
            let mut per_vertex = vec![Vec3::ZERO; 264 * 225];
            resolve_through_air(mesh, colors, Some(air), &view, vis, &mut per_vertex);
            let mut per_pixel = vec![Vec3::ZERO; 264 * 225];
            resolve(
                &mesh.indices,
                colors,
                &vis.triangle,
                &vis.weights,
                &mut per_pixel,
            );
            air.apply_to_surfaces(264, &vis.inv_depth, &mut per_pixel);
            let (mut num, mut den, mut drawn) = (0.0f64, 0.0f64, 0);
            for ((a, b), &inv) in per_vertex.iter().zip(&per_pixel).zip(&vis.inv_depth) {
                if inv > 0.0 {
                    num += f64::from((*a - *b).length_squared());
                    den += f64::from(b.length_squared());
                    drawn += 1;
                }
            }
            let rel = (num / den).sqrt();
            assert!(drawn > 5000, "{name}: {drawn} terrain pixels");
            assert!(rel < 3e-3, "{name}: {:.3} %", rel * 100.0);
        }
    }
}
