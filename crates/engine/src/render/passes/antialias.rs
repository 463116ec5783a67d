//! The anti-aliasing pass (`render.antialias`): each pixel on the terrain's silhouettes and
//! occlusion edges becomes the mean of what its 4 × 4 sub-samples see — the terrain's Gouraud
//! colour or the sky, and the clouds in front of either, marched along the sub-sample's own
//! ray and bounded by its own depth, each seen through its own air. The sub-samples are the
//! pixel centres of a frame at 4 × the width and height, with that frame's step jitter, so
//! these pixels are what the 4 × 4 box filter of such a frame gives (see
//! [`crate::raster::EdgeSamples`]).

use std::sync::atomic::Ordering;

use glam::Vec3;
use rayon::prelude::*;

use super::super::cache::{Cache, CacheEvent, CloudLayerKey};
use super::super::clouds::layer::CloudPixel;
use super::super::clouds::march::PixelSegment;
use super::super::frame::FrameContext;
use super::super::{FrameStats, Pass, RenderManager};
use super::horizon::FarClouds;
use crate::math::pixel_jitter;
use crate::raster::{EDGE_SAMPLES, EdgeSamples, SAMPLE_GRID};
use crate::sky::Sky;
use crate::terrain::Mesh;
use crate::volume::march::MarchContext;

/// The clouds in front of every sub-sample of the edge pixels, kept with the cloud layer's
/// key: a frame that changes only the terrain's colour (or the exposure) composites them again
/// without a march.
pub(in crate::render) struct EdgeClouds {
    pub(in crate::render) key: CloudLayerKey,
    /// The edge pixels they were marched for.
    pub(in crate::render) pixels: Vec<u32>,
    /// Per sub-sample: in-scattered radiance, transmittance and the clouds' depth along the
    /// ray (as [`CloudPixel`]).
    pub(in crate::render) samples: Vec<CloudPixel>,
}

/// What the march of one sub-sample's view ray gave.
#[derive(Clone, Copy)]
struct Marched {
    radiance: Vec3,
    transmittance: f32,
    depth: f32,
    density_samples: u32,
    light_samples: u32,
    /// Whether the ray met the cloud box in front of the terrain.
    marched: bool,
}

impl Marched {
    const CLEAR: Marched = Marched {
        radiance: Vec3::ZERO,
        transmittance: 1.0,
        depth: 0.0,
        density_samples: 0,
        light_samples: 0,
        marched: false,
    };
}

impl RenderManager {
    /// Replaces the edge pixels of `color` by the mean of their sub-samples.
    #[allow(clippy::too_many_arguments)]
    pub(in crate::render) fn antialias_pass(
        &mut self,
        frame: &FrameContext<'_>,
        ctx: Option<&MarchContext<'_>>,
        sky: &Sky,
        mesh: &Mesh,
        vertex_colors: &[Vec3],
        edges: &EdgeSamples,
        far: Option<&FarClouds>,
        color: &mut [Vec3],
        stats: &mut FrameStats,
    ) {
        let FrameContext {
            scene,
            view,
            quality,
            cancel,
            aerial,
            ..
        } = *frame;
        let w = view.width;
        let g = SAMPLE_GRID as u32;
        let key = CloudLayerKey::new(scene, quality, self.reference_refinement);
        let cached = self
            .edge_clouds
            .take()
            .filter(|c| c.key == key && c.pixels == edges.pixels);
        let clouds = match cached {
            Some(c) => {
                stats.caches.push((Cache::EdgeClouds, CacheEvent::Hit));
                c
            }
            None => {
                let marched: Vec<[Marched; EDGE_SAMPLES]> = (0..edges.len())
                    .into_par_iter()
                    .map(|e| {
                        let mut out = [Marched::CLEAR; EDGE_SAMPLES];
                        let (Some(ctx), false) = (ctx, cancel.load(Ordering::Relaxed)) else {
                            return out;
                        };
                        let p = edges.pixels[e];
                        let (i, j) = (p % w, p / w);
                        for (k, s) in edges.of_pixel(e).iter().enumerate() {
                            let (x, y) = EdgeSamples::sample_position(i, j, k);
                            if let Some(seg) = PixelSegment::at(view, ctx, s.inv_depth, x, y) {
                                let (ray, t0, t1) = seg.ray(view);
                                let (kx, ky) = (k as u32 % g, k as u32 / g);
                                let jitter = pixel_jitter(g * i + kx, g * j + ky, 0);
                                let r = ctx.march(&ray, t0, t1, jitter);
                                out[k] = Marched {
                                    radiance: r.radiance,
                                    transmittance: r.transmittance,
                                    depth: r.depth,
                                    density_samples: r.density_samples,
                                    light_samples: r.light_samples,
                                    marched: true,
                                };
                            }
                        }
                        out
                    })
                    .collect();
                let mut samples = Vec::with_capacity(edges.len() * EDGE_SAMPLES);
                for m in &marched {
                    for x in m {
                        samples.push(CloudPixel {
                            radiance: x.radiance,
                            transmittance: x.transmittance,
                            depth: x.depth,
                        });
                        stats.view_rays += u64::from(x.marched);
                        stats.density_samples += u64::from(x.density_samples);
                        stats.light_samples += u64::from(x.light_samples);
                    }
                }
                stats.caches.push((Cache::EdgeClouds, CacheEvent::Rebuilt));
                EdgeClouds {
                    key,
                    pixels: edges.pixels.clone(),
                    samples,
                }
            }
        };
        if cancel.load(Ordering::Relaxed) {
            return;
        }
        let shaded: Vec<Vec3> = (0..edges.len())
            .into_par_iter()
            .map(|e| {
                let p = edges.pixels[e];
                let (i, j) = (p % w, p / w);
                let cloud = &clouds.samples[e * EDGE_SAMPLES..(e + 1) * EDGE_SAMPLES];
                let mut sum = Vec3::ZERO;
                for (k, (s, c)) in edges.of_pixel(e).iter().zip(cloud).enumerate() {
                    let (x, y) = EdgeSamples::sample_position(i, j, k);
                    let background = match mesh.indices.get(s.triangle as usize) {
                        Some(tri) => {
                            let [a, b, c] = tri.map(|v| vertex_colors[v as usize]);
                            let l = a * s.weights.x + b * s.weights.y + c * s.weights.z;
                            match aerial {
                                Some(air) => air.at(x, y, 1.0 / s.inv_depth).surface(l),
                                None => l,
                            }
                        }
                        None => sky.background(view.ray_at(x, y).dir),
                    };
                    let air = aerial.map(|a| (a, view));
                    // The far layer (`clouds.horizon`) at the pixel's centre: behind the box's
                    // clouds over the background, in front of them after.
                    let over = |c: &CloudPixel, bg: Vec3| {
                        if *c == CloudPixel::CLEAR {
                            bg
                        } else {
                            c.seen_through(air, x, y) + bg * c.transmittance
                        }
                    };
                    let background = match far {
                        Some(f) => over(&f.behind[p as usize], background),
                        None => background,
                    };
                    let near = c.seen_through(air, x, y) + background * c.transmittance;
                    sum += match far {
                        Some(f) => over(&f.front[p as usize], near),
                        None => near,
                    };
                }
                sum / EDGE_SAMPLES as f32
            })
            .collect();
        for (&p, c) in edges.pixels.iter().zip(shaded) {
            color[p as usize] = c;
        }
        self.edge_clouds = Some(clouds);
        stats.edge_pixels = edges.len() as u64;
        stats.passes_run.push(Pass::Antialias);
    }
}
