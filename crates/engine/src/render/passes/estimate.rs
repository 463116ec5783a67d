//! The frame's estimate of its own error (`error_estimate`, `cloud_error_estimate`): the
//! frame metric of `compare`, `sqrt(Σ|x − r|² / Σ|r|²)` against the `reference` integrator's
//! frame, estimated from a few probe pixels rendered with the reference, for full-quality
//! `fast` and `seed` frames.
//!
//! The pixels are split in strata: the cloud pixels (where the frame differs from the
//! same view without clouds — the terrain without their shadows, the sky without them in
//! front — by more than [`CLOUD_PIXEL_THRESHOLD`] of
//! the frame's mean, as `compare` counts them), the other terrain pixels and the other sky
//! pixels; with `clouds.horizon` the cloud pixels the far layer covers are a stratum of their
//! own, and their probes march the far layer as the reference does. Each stratum gets a fixed number of probes, drawn with probability proportional
//! to the pixel's radiance (plus a floor) by systematic sampling of that distribution, from an
//! offset set by the scene's time and camera; `Σ |x − r|² / (n · P(p))` over a stratum's probes
//! is an unbiased estimate of its squared error. The denominators `Σ|r|²` are the frame's own
//! `Σ|x|²` (every pixel is known) plus the probes' estimate of `Σ(|r|² − |x|²)`. A probe is
//! the pixel's reference value: its view ray marched by `reference` (at [`PROBE_REFINEMENT`]),
//! over the terrain's Gouraud colour with the cloud shadows marched by `reference` at the
//! triangle's three vertices, or over the sky. Anti-aliased edge pixels are not probed (their
//! error is counted as zero).

use glam::Vec3;
use rayon::prelude::*;

use super::super::clouds::layer::{CloudLayer, CloudPixel};
use super::super::clouds::march::PixelSegment;
use super::super::frame::FrameContext;
use super::super::{FrameStats, Quality};
use super::horizon::FarClouds;
use super::light::Light;
use super::terrain::shade_vertex;
use crate::math::pixel_jitter;
use crate::output::CLOUD_PIXEL_THRESHOLD;
use crate::render::cache::Visibility;
use crate::scene::Integrator;
use crate::sky::Sky;
use crate::sky::aerial::AerialPerspective;
use crate::terrain::Materials;
use crate::terrain::Mesh;
use crate::volume::horizon::{HorizonLayer, REFERENCE_FAR_REFINEMENT, REFERENCE_SUN_MARCH};

/// Probes of a full-quality frame: cloud pixels, terrain pixels, sky pixels. The errors are
/// heavy-tailed: at cloud edges and detail, and on the terrain along the edges of the
/// clouds' shadows (a third of the default frame's squared error, in about 1 % of its
/// pixels). The sky is the same function in every integrator's full-quality frame, so its
/// few probes only guard that.
/// The fourth stratum holds the cloud pixels the far layer (`clouds.horizon`) covers: its
/// error lies mostly in a thin band of long, grazing rays at the horizon, which probes drawn
/// among all the cloud pixels hit too rarely to weigh.
pub const FULL_PROBES: [usize; STRATA] = [256, 192, 16, 256];
/// Strata of the probes: cloud pixels, terrain pixels, sky pixels, far cloud pixels.
const STRATA: usize = 4;
/// A cloud pixel is a far cloud pixel where the far layer takes more than this of the light
/// behind it.
const FAR_OPACITY: f32 = 0.01;
/// Within a stratum a pixel is probed with probability proportional to its radiance `|x|`
/// plus this fraction of the stratum's mean: the error is roughly relative, so the bright
/// pixels hold most of it (on the default scene and under a grazing sun, 256 cloud probes
/// drawn this way put the cloud estimate within 1.5 × in every one of 2000 draws, against
/// 99.7 % and 76 % drawn uniformly).
const IMPORTANCE_FLOOR: f64 = 0.01;
/// The `reference` integrator's step refinement for the probes: 10 × coarser steps than the
/// full reference. On the default frame the estimate from 1280 probes is the same within
/// 0.3 % (relative) as with 4 × coarser steps, in 2.4 × less time.
pub const PROBE_REFINEMENT: f32 = 0.1;

/// What the estimate reads of a finished frame.
pub(in crate::render) struct Finished<'a> {
    pub color: &'a [Vec3],
    pub layer: Option<&'a CloudLayer>,
    pub terrain: Option<(&'a Visibility, &'a Mesh)>,
    /// The far layer's pixels (`clouds.horizon`).
    pub far: Option<&'a FarClouds>,
    pub sky: &'a Sky,
    pub light: &'a Light,
}

/// What lies behind a pixel's clouds: `color` with the clouds composited over it taken off
/// again (`(color − L) / T`), front to back; `None` where they are nearly opaque.
fn peeled(
    color: Vec3,
    layers: &[Option<CloudPixel>],
    air: Option<(&AerialPerspective, &crate::camera::View)>,
    x: f32,
    y: f32,
) -> Option<Vec3> {
    layers.iter().flatten().try_fold(color, |c, px| {
        (px.transmittance > 1e-3).then(|| (c - px.seen_through(air, x, y)) / px.transmittance)
    })
}

/// Sets `stats.error_estimate` and `stats.cloud_error_estimate` for a `fast` or `seed` frame.
pub(in crate::render) fn estimate_error(
    frame: &FrameContext<'_>,
    done: &Finished<'_>,
    stats: &mut FrameStats,
) {
    let FrameContext {
        scene,
        view,
        quality,
        ..
    } = *frame;
    // Previews carry none: what the viewer shows of one is the preview stretched to the
    // canvas, and its error is mostly that stretch, which probes at the preview's own size do
    // not see (and their reference marches would cost a third of a preview's time).
    if quality == Quality::Preview
        || !matches!(
            scene.render.integrator,
            Integrator::Fast | Integrator::EqualSteps
        )
    {
        return;
    }
    let color = done.color;
    let n = color.len();
    let w = view.width as usize;
    // The strata: cloud pixels as `compare` counts them — where the frame differs from the
    // same view without clouds (the terrain without their shadows, the sky without them in
    // front) by more than the threshold — and the other terrain and sky pixels.
    let mean = ordered_sum(color, |_, c| [f64::from(c.max_element()), 0.0])[0] / n.max(1) as f64;
    let threshold = (CLOUD_PIXEL_THRESHOLD * mean) as f32;
    let materials = Materials::of(&scene.terrain);
    let unshadowed: Option<Vec<Vec3>> = done.terrain.map(|(_, mesh)| {
        mesh.positions
            .par_iter()
            .zip(&mesh.normals)
            .map(|(p, nrm)| shade_vertex(*p, *nrm, &materials, done.sky, done.light.sun_on, None).0)
            .collect()
    });
    let air = frame.aerial.map(|a| (a, view));
    // The air in front of a surface at pixel `k`'s centre.
    let surface_air = |k: usize, inv_depth: f32, l: Vec3| match frame.aerial {
        Some(a) => a
            .at((k % w) as f32 + 0.5, (k / w) as f32 + 0.5, 1.0 / inv_depth)
            .surface(l),
        None => l,
    };
    // The clouds composited over pixel `k`, front to back: the far layer in front of the
    // box, the box's, the far layer behind it.
    let clouds_at = |k: usize| {
        [
            done.far.map(|f| f.front[k]),
            done.layer.map(|l| l.pixels[k]),
            done.far.map(|f| f.behind[k]),
        ]
    };
    let is_cloud = |k: usize| {
        let terrain = done.terrain.and_then(|(v, mesh)| {
            let tri = mesh.indices.get(v.triangle[k] as usize)?;
            let c = unshadowed.as_ref()?;
            let wt = v.weights[k];
            let l =
                c[tri[0] as usize] * wt.x + c[tri[1] as usize] * wt.y + c[tri[2] as usize] * wt.z;
            Some(surface_air(k, v.inv_depth[k], l))
        });
        let clear = match terrain {
            Some(t) => t,
            None => {
                let (x, y) = ((k % w) as f32 + 0.5, (k / w) as f32 + 0.5);
                match peeled(color[k], &clouds_at(k), air, x, y) {
                    Some(c) => c,
                    None => return true,
                }
            }
        };
        (color[k] - clear).abs().max_element() > threshold
    };
    let edges = done.terrain.map(|(v, _)| &v.edges);
    let on_edge = |k: usize| edges.is_some_and(|e| e.pixels.binary_search(&(k as u32)).is_ok());
    let on_terrain = |k: usize| {
        done.terrain
            .is_some_and(|(v, _)| v.triangle[k] != crate::raster::NO_TRIANGLE)
    };
    let far_opaque = |k: usize| {
        done.far.is_some_and(|f| {
            1.0 - f.front[k].transmittance * f.behind[k].transmittance > FAR_OPACITY
        })
    };
    let stratum: Vec<u8> = (0..n)
        .into_par_iter()
        .map(|k| match (is_cloud(k), on_terrain(k)) {
            (true, _) if far_opaque(k) => 3,
            (true, _) => 0,
            (false, true) => 1,
            (false, false) => 2,
        })
        .collect();
    let is_cloud_stratum = |s: u8| s == 0 || s == 3;
    let [sum_all, sum_cloud] = ordered_sum(color, |k, c| {
        let x2 = f64::from(c.length_squared());
        [
            x2,
            if is_cloud_stratum(stratum[k]) {
                x2
            } else {
                0.0
            },
        ]
    });
    let strata: [Vec<u32>; STRATA] = std::array::from_fn(|s| {
        (0..n as u32)
            .into_par_iter()
            .filter(|&k| stratum[k as usize] == s as u8)
            .collect()
    });
    let counts = FULL_PROBES;
    let mut reference = scene.clone();
    reference.render.integrator = Integrator::Reference;
    let ctx = done
        .light
        .march_context(&reference, done.sky, Quality::Full, PROBE_REFINEMENT);
    // The far layer as the full reference marches it (its steps are already coarse: the
    // probes' refinement would make them coarser than `fast`'s).
    let far_reference = done.light.horizon.as_deref().map(|l| HorizonLayer {
        refinement: REFERENCE_FAR_REFINEMENT,
        sun_march: (done.sky.light_dir.y >= 0.0)
            .then_some((done.sky.light_dir, REFERENCE_SUN_MARCH)),
        ..l.clone()
    });
    let seed = (scene.render.time.to_bits()
        ^ scene.camera.yaw_deg.to_bits().rotate_left(17)
        ^ scene.camera.pitch_deg.to_bits().rotate_left(41)) as u32;
    let materials = Materials::of(&scene.terrain);
    // Per stratum: Σ|x − r|² and Σ(|r|² − |x|²), scaled to the stratum's size.
    let probed: [(f64, f64); STRATA] = std::array::from_fn(|s| {
        let list = &strata[s];
        let probes = counts[s].min(list.len());
        if probes == 0 {
            return (0.0, 0.0);
        }
        // Probe k sits at the (k + offset)/n quantile of the stratum's |x| + floor: pixel p is
        // drawn with probability q_p = n · (|x_p| + floor) / W.
        let offset = pixel_jitter(s as u32, 0, seed) as f64;
        let magnitude: Vec<f64> = list
            .iter()
            .map(|&p| f64::from(color[p as usize].length()))
            .collect();
        let floor = IMPORTANCE_FLOOR * magnitude.iter().sum::<f64>() / list.len() as f64 + 1e-30;
        let mut cdf = Vec::with_capacity(list.len());
        let mut total = 0.0f64;
        for m in &magnitude {
            total += m + floor;
            cdf.push(total);
        }
        let terms: Vec<(f64, f64)> = (0..probes)
            .into_par_iter()
            .map(|k| {
                let u = (k as f64 + offset) / probes as f64 * total;
                let at = cdf.partition_point(|&c| c <= u).min(list.len() - 1);
                let p = list[at] as usize;
                // 1 / (n · P(p)): the weight of this probe's pixel.
                let weight = total / ((magnitude[at] + floor) * probes as f64);
                if on_edge(p) {
                    return (0.0, 0.0);
                }
                let (i, j) = (p % w, p / w);
                let ray = view.ray(i as u32, j as u32);
                let mut inv_depth = 0.0;
                let background = match done.terrain {
                    Some((vis, mesh)) if vis.triangle[p] != crate::raster::NO_TRIANGLE => {
                        inv_depth = vis.inv_depth[p];
                        let tri = mesh.indices[vis.triangle[p] as usize];
                        let wts = vis.weights[p];
                        let [a, b, c] = tri.map(|v| {
                            let v = v as usize;
                            let (c, _) = shade_vertex(
                                mesh.positions[v],
                                mesh.normals[v],
                                &materials,
                                done.sky,
                                done.light.sun_on,
                                ctx.as_ref(),
                            );
                            c
                        });
                        surface_air(p, inv_depth, a * wts.x + b * wts.y + c * wts.z)
                    }
                    // The sky is the same function in the reference's frame: the frame's own
                    // background (its sun rim anti-aliased as the reference's would be).
                    _ => peeled(color[p], &clouds_at(p), air, i as f32 + 0.5, j as f32 + 0.5)
                        .unwrap_or_else(|| done.sky.background(ray.dir)),
                };
                // The far layer behind the box and in front of it, marched as the reference
                // marches it.
                let (far_front, far_behind) = match (&far_reference, ctx.as_ref()) {
                    (Some(layer), Some(c)) => {
                        let depth_dir = view.depth_dir_at(i as f32 + 0.5, j as f32 + 0.5);
                        let len = depth_dir.length();
                        let dir = Vec3::from(depth_dir / len);
                        let t_max = if inv_depth > 0.0 {
                            len / inv_depth
                        } else {
                            f32::INFINITY
                        };
                        let (front, behind) = layer.spans(view.eye, dir, t_max);
                        let jitter = pixel_jitter(i as u32, j as u32, 0x4f41_5252);
                        let seen = |spans: &crate::volume::horizon::Intervals| {
                            (!spans.as_slice().is_empty()).then(|| {
                                let m = layer.march(c, view.eye, dir, spans, jitter);
                                CloudPixel::from(&m)
                            })
                        };
                        (seen(&front), seen(&behind))
                    }
                    _ => (None, None),
                };
                let over = |px: Option<CloudPixel>, under: Vec3| match px {
                    Some(px) => {
                        px.seen_through(air, i as f32 + 0.5, j as f32 + 0.5)
                            + under * px.transmittance
                    }
                    None => under,
                };
                let background = over(far_behind, background);
                let r = match ctx.as_ref().and_then(|c| {
                    Some((
                        c,
                        PixelSegment::at(view, c, inv_depth, i as f32 + 0.5, j as f32 + 0.5)?,
                    ))
                }) {
                    Some((ctx, seg)) => {
                        let (ray, t0, t1) = seg.ray(view);
                        let m = ctx.march(&ray, t0, t1, pixel_jitter(i as u32, j as u32, 0));
                        let cloud = CloudPixel::from(&m);
                        cloud.seen_through(air, i as f32 + 0.5, j as f32 + 0.5)
                            + background * m.transmittance
                    }
                    None => background,
                };
                let r = over(far_front, r);
                let x = color[p];
                (
                    weight * f64::from((x - r).length_squared()),
                    weight * (f64::from(r.length_squared()) - f64::from(x.length_squared())),
                )
            })
            .collect();
        // Summed in probe order: the same estimate on any thread count.
        terms.iter().fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
    });
    // The denominators Σ|r|²: the frame's Σ|x|², corrected by the probes' Σ(|r|² − |x|²) (a
    // control variate: exact in expectation, and nearly noiseless while x is close to r).
    let squared: f64 = probed.iter().map(|p| p.0).sum();
    let frame_r2 = (sum_all + probed.iter().map(|p| p.1).sum::<f64>()).max(1e-30);
    let cloud_r2 = (sum_cloud + probed[0].1 + probed[3].1).max(1e-30);
    stats.error_estimate = Some((squared / frame_r2).sqrt());
    stats.cloud_error_estimate = (!strata[0].is_empty() || !strata[3].is_empty())
        .then(|| ((probed[0].0 + probed[3].0) / cloud_r2).sqrt());
    stats.error_probes = (0..STRATA)
        .map(|s| counts[s].min(strata[s].len()) as u64)
        .sum();
}

/// `Σ_k f(k, x_k)` over `values`, two sums at once, in chunks of a fixed size whose sums are
/// added in order: the same bits on any thread count.
fn ordered_sum(values: &[Vec3], f: impl Fn(usize, &Vec3) -> [f64; 2] + Sync) -> [f64; 2] {
    const CHUNK: usize = 4096;
    let chunks: Vec<[f64; 2]> = values
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(c, chunk)| {
            chunk.iter().enumerate().fold([0.0; 2], |a, (k, x)| {
                let v = f(c * CHUNK + k, x);
                [a[0] + v[0], a[1] + v[1]]
            })
        })
        .collect();
    chunks
        .iter()
        .fold([0.0; 2], |a, v| [a[0] + v[0], a[1] + v[1]])
}
