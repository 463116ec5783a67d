//! Adaptive pixel sampling of the cloud layer (`render.adaptive_tolerance`, `fast` only).
//!
//! Most of a cloud picture is smooth at the scale of a few pixels — clear sky through the box,
//! the inside of a cloud — and its detail sits at edges. So the view rays are marched on a
//! lattice of every 8th pixel of every 8th row first (at 900 rows; see [`adaptive_stride`]), and
//! the lattice is refined level by level, halving the spacing each time (the classic
//! subdivision of adaptive ray tracing): at each level a new pixel sits midway between two
//! (edge midpoints) or four (block centres) pixels of the coarser levels. It is interpolated
//! from them — their mean radiance, transmittance and cloud depth — when
//!
//! - its own ray meets the cloud box (a ray that misses it is known to be clear, exactly),
//! - every neighbour's ray does too, and their mean span (box entry to exit, bounded by the
//!   terrain) is within [`SPAN_TOLERANCE`] of its own: the span is interpolated as the pixel
//!   would be, so a terrain silhouette or the box's rim (a jump or a kink in the span) is
//!   marched, while across the box's side walls, where spans grow linearly from the bottom
//!   edge, the pixels are not (comparing each neighbour's span with the pixel's marched 41 %
//!   more rays at 528 × 450, for 0.03 points less error),
//! - the neighbours agree: transmittances within `tolerance`, and radiances within
//!   `tolerance` of the brighter one (per channel; with a floor of [`RADIANCE_FLOOR`] times the
//!   lattice's mean radiance, so faint differences in dark clouds do not count as edges); at
//!   the finest level, whose pixels no later level reads, within [`FINEST_LEVEL_TOLERANCE`]
//!   times `tolerance`;
//! - and, at the first level (neighbours a lattice spacing apart), where the neighbours are all
//!   clear, none of their rays crossed a cell of non-zero majorant (a cloud fringe, where a
//!   wisp narrower than the spacing may sit between them);
//!
//! and marched otherwise. Each level compares the pixels of the levels before it, marched or
//! interpolated, so a smooth region is filled in from its lattice pixels alone.
//!
//! With `tolerance` = 0, or below 224 image rows (a lattice spacing of 1), the render manager
//! runs the plain march instead: every pixel whose ray meets the box is marched. The error
//! adaptive sampling costs is measured against the reference (`cloudscape bench`,
//! `cloudscape study`, `tests/render.rs`).

use std::sync::atomic::{AtomicBool, Ordering};

use glam::Vec3;
use rayon::prelude::*;

use super::layer::{CloudLayer, CloudPixel};
use super::march::PixelSegment;
use crate::camera::View;
use crate::math::pixel_jitter;
use crate::render::filled;
use crate::volume::march::{MarchContext, RayResult};

/// Spacing (pixels) of the first marched lattice at 900 rows and more; a power of two.
pub const ADAPTIVE_STRIDE: usize = 8;
/// Image rows per pixel of lattice spacing: the spacing is the largest power of two up to
/// `rows / ROWS_PER_STRIDE` (at most [`ADAPTIVE_STRIDE`]), so the lattice spans the same angle
/// of the view at any image size (8 pixels at 900 rows, 4 at 450, 1 — every pixel marched —
/// below 224).
pub const ROWS_PER_STRIDE: usize = 112;

/// The lattice spacing for an image of `rows` rows (see [`ROWS_PER_STRIDE`]).
pub fn adaptive_stride(rows: usize) -> usize {
    let k = (rows / ROWS_PER_STRIDE).clamp(1, ADAPTIVE_STRIDE);
    1 << k.ilog2()
}

/// Largest relative difference between a pixel's ray span inside the box and the mean of its
/// neighbours' spans for the pixel to be interpolated from them.
pub const SPAN_TOLERANCE: f32 = 0.05;
/// The finest level (neighbours two pixels apart) takes the tolerance times this. A pixel
/// interpolated there is read by no later level, so what it gets wrong stays in that one
/// pixel; at a coarser level it would spread to the pixels interpolated from it. Measured on
/// the default scene against the reference: at 1056 × 900 twice the tolerance there marched
/// 20 % fewer density samples for 0.004 points more error (1.694 → 1.698 %), at 528 × 450
/// 17 % fewer for 0.08 points (1.73 → 1.80 %); raising it at every level instead cost 0.24
/// points for the same 17 %.
pub const FINEST_LEVEL_TOLERANCE: f32 = 2.0;
/// Radiance differences below this fraction of the lattice's mean radiance (per channel, times
/// the tolerance) never count as an edge.
pub const RADIANCE_FLOOR: f32 = 0.25;

/// What a level knows of a pixel of the coarser levels: the layer's pixel and the
/// bookkeeping beside it.
#[derive(Clone, Copy, Debug)]
struct Px {
    pixel: CloudPixel,
    aux: Aux,
}

/// Adaptive sampling's bookkeeping of a pixel, kept beside the layer under construction.
#[derive(Clone, Copy, Debug)]
struct Aux {
    /// Length of the ray inside the box (bounded by the terrain); 0 when it misses the box.
    span: f32,
    /// Whether the ray (or, interpolated, one of its neighbours) took density samples: passed
    /// through a cell of non-zero majorant.
    sampled: bool,
}

const CLEAR_AUX: Aux = Aux {
    span: 0.0,
    sampled: false,
};

const CLEAR: Px = Px {
    pixel: CloudPixel::CLEAR,
    aux: CLEAR_AUX,
};

/// How a pass obtained a pixel.
#[derive(Clone, Copy, PartialEq)]
enum How {
    Clear,
    Marched { density: u32, light: u32 },
    Interpolated,
}

/// What adaptive sampling marches: each pixel's ray segment through a medium, its length,
/// and its march. The box's clouds ([`BoxTracer`]) and the layer beyond the box
/// (`render/passes/horizon.rs`) share the sampling.
pub(in crate::render) trait Tracer: Sync {
    /// What the march of one pixel needs.
    type Segment: Copy;
    /// The segment of pixel `(i, j)`; `None` where its ray meets no medium (clear, exactly).
    fn segment(&self, i: usize, j: usize) -> Option<Self::Segment>;
    /// Length of the segment (m), bounded by the terrain.
    fn span_m(&self, seg: &Self::Segment) -> f32;
    /// The march of pixel `(i, j)` along its segment.
    fn march(&self, i: usize, j: usize, seg: Self::Segment) -> RayResult;
}

/// The box's view rays: each pixel's ray through the cloud box, bounded by the terrain.
pub(in crate::render) struct BoxTracer<'a> {
    pub view: &'a View,
    pub ctx: &'a MarchContext<'a>,
    pub inv_depth: &'a [f32],
    pub w: usize,
}

impl Tracer for BoxTracer<'_> {
    type Segment = PixelSegment;

    /// Always inlined: as a call it returned the segment through memory, its two depths
    /// stored as two 4-byte words and read back as one 8-byte load, which the CPU cannot
    /// forward from the stores (the refinement's hottest instruction was the one after that
    /// load).
    #[inline(always)]
    fn segment(&self, i: usize, j: usize) -> Option<PixelSegment> {
        PixelSegment::of_pixel(self.view, self.ctx, self.inv_depth[j * self.w + i], i, j)
    }

    #[inline]
    fn span_m(&self, seg: &PixelSegment) -> f32 {
        seg.span_m()
    }

    fn march(&self, i: usize, j: usize, seg: PixelSegment) -> RayResult {
        let (ray, t0, t1) = seg.ray(self.view);
        self.ctx
            .march(&ray, t0, t1, pixel_jitter(i as u32, j as u32, 0))
    }
}

struct Frame<'a, T: Tracer> {
    tracer: &'a T,
    footprint: [u32; 4],
    w: usize,
    h: usize,
}

impl<T: Tracer> Frame<'_, T> {
    fn inside(&self, i: usize, j: usize) -> bool {
        let [x0, x1, y0, y1] = self.footprint;
        (x0 as usize..x1 as usize).contains(&i) && (y0 as usize..y1 as usize).contains(&j)
    }

    /// The ray segment of a pixel, if it meets the medium.
    #[inline(always)]
    fn segment(&self, i: usize, j: usize) -> Option<T::Segment> {
        if !self.inside(i, j) {
            return None;
        }
        self.tracer.segment(i, j)
    }

    fn march(&self, i: usize, j: usize, seg: T::Segment) -> (Px, How) {
        let span = self.tracer.span_m(&seg);
        let r = self.tracer.march(i, j, seg);
        (
            Px {
                pixel: CloudPixel::from(&r),
                aux: Aux {
                    span,
                    sampled: r.density_samples > 0,
                },
            },
            How::Marched {
                density: r.density_samples,
                light: r.light_samples,
            },
        )
    }

    fn trace(&self, i: usize, j: usize) -> (Px, How) {
        match self.segment(i, j) {
            Some(seg) => self.march(i, j, seg),
            None => (CLEAR, How::Clear),
        }
    }
}

/// Whether pixel coordinate `x` is a multiple of `spacing`, a power of two (a mask, not the
/// integer division `is_multiple_of` takes for a spacing known only at run time: this runs for
/// every pixel of every level).
#[inline]
fn on_lattice(x: usize, spacing: usize) -> bool {
    debug_assert!(spacing.is_power_of_two());
    x & (spacing - 1) == 0
}

/// Whether a pixel whose ray spans `span` in the box may be interpolated from `n`.
fn agree(n: &[Px], span: f32, tolerance: f32, radiance_floor: f32, fringe_guard: bool) -> bool {
    let (mut l_lo, mut l_hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    let (mut t_lo, mut t_hi) = (f32::INFINITY, f32::NEG_INFINITY);
    let mut span_sum = 0.0;
    for p in n {
        if p.aux.span <= 0.0 {
            return false;
        }
        span_sum += p.aux.span;
        l_lo = l_lo.min(p.pixel.radiance);
        l_hi = l_hi.max(p.pixel.radiance);
        t_lo = t_lo.min(p.pixel.transmittance);
        t_hi = t_hi.max(p.pixel.transmittance);
    }
    if (span_sum / n.len() as f32 - span).abs() > SPAN_TOLERANCE * span {
        return false;
    }
    // Clear neighbours whose rays crossed cells that may hold cloud: a cloud fringe, where a
    // wisp narrower than the spacing can sit between them.
    if fringe_guard && t_lo == 1.0 && l_hi == Vec3::ZERO && n.iter().any(|p| p.aux.sampled) {
        return false;
    }
    let allowed = (l_hi.max(Vec3::splat(radiance_floor))) * tolerance;
    t_hi - t_lo <= tolerance && (l_hi - l_lo).cmple(allowed).all()
}

fn mean(n: &[Px], span: f32) -> Px {
    let k = 1.0 / n.len() as f32;
    let mut out = Px {
        pixel: CloudPixel {
            radiance: Vec3::ZERO,
            transmittance: 0.0,
            depth: 0.0,
        },
        aux: Aux {
            span,
            sampled: n.iter().any(|p| p.aux.sampled),
        },
    };
    for p in n {
        out.pixel.radiance += p.pixel.radiance * k;
        out.pixel.transmittance += p.pixel.transmittance * k;
        out.pixel.depth += p.pixel.depth * k;
    }
    out
}

/// The cloud layer by adaptive sampling (see the module doc) with a lattice of spacing
/// `stride` (a power of two, > 1) and `tolerance` > 0.
pub(in crate::render) fn march_adaptive(
    view: &View,
    ctx: &MarchContext<'_>,
    inv_depth: &[f32],
    footprint: Option<[u32; 4]>,
    stride: usize,
    tolerance: f32,
    cancel: &AtomicBool,
) -> CloudLayer {
    let (w, h) = (view.width as usize, view.height as usize);
    let tracer = BoxTracer {
        view,
        ctx,
        inv_depth,
        w,
    };
    adaptive_layer(&tracer, w, h, footprint, stride, tolerance, cancel)
}

/// The layer of `tracer`'s rays over a `w × h` frame by adaptive sampling (see the module
/// doc), with a lattice of spacing `stride` (a power of two, > 1) and `tolerance` > 0;
/// pixels outside `footprint` are clear.
pub(in crate::render) fn adaptive_layer<T: Tracer>(
    tracer: &T,
    w: usize,
    h: usize,
    footprint: Option<[u32; 4]>,
    stride: usize,
    tolerance: f32,
    cancel: &AtomicBool,
) -> CloudLayer {
    let frame = Frame {
        tracer,
        footprint: footprint.unwrap_or([0, w as u32, 0, h as u32]),
        w,
        h,
    };
    // The layer, and the bookkeeping beside it; every pixel is written by exactly one pass.
    let mut pixels = filled(CloudPixel::CLEAR, w * h);
    let mut aux = filled(CLEAR_AUX, w * h);
    let s0 = stride;
    // The lattice.
    let mut counts = pass(
        &mut pixels,
        &mut aux,
        &frame,
        s0,
        cancel,
        |i, _| on_lattice(i, s0),
        |i, j| frame.trace(i, j),
    );
    let mut coarser = coarse(&pixels, &aux, w, s0, frame.footprint);
    let (sum, hits) = coarser
        .0
        .iter()
        .filter(|p| p.aux.span > 0.0)
        .fold((0.0f32, 0u32), |(s, n), p| {
            (s + p.pixel.radiance.max_element(), n + 1)
        });
    let radiance_floor = RADIANCE_FLOOR * sum / hits.max(1) as f32;

    // Refinement, halving the spacing each level.
    // Each level reads the pixels of spacing 2s (the lattice's copy above for the first).
    let mut s = s0 / 2;
    while s >= 1 {
        if 2 * s < s0 {
            coarser = coarse(&pixels, &aux, w, 2 * s, frame.footprint);
        }
        let coarse = &coarser;
        let tolerance = if s == 1 {
            tolerance * FINEST_LEVEL_TOLERANCE
        } else {
            tolerance
        };
        let c = pass(
            &mut pixels,
            &mut aux,
            &frame,
            s,
            cancel,
            |i, j| !on_lattice(i, 2 * s) || !on_lattice(j, 2 * s),
            |i, j| refine(&frame, coarse, i, j, s, s0, tolerance, radiance_floor),
        );
        counts = std::array::from_fn(|k| counts[k] + c[k]);
        s /= 2;
    }

    CloudLayer {
        width: w,
        pixels,
        view_rays: counts[0],
        reprojected: 0,
        interpolated: counts[3],
        density_samples: counts[1],
        light_samples: counts[2],
    }
}

/// The pixels at multiples of `step` in both axes of the layer under construction, row by
/// row, and how many there are per row: what a level reads while it writes the pixels between
/// them. Only those inside `footprint` are copied: the passes write no pixel outside it, so
/// there the layer and the copy are both clear.
fn coarse(
    pixels: &[CloudPixel],
    aux: &[Aux],
    w: usize,
    step: usize,
    footprint: [u32; 4],
) -> (Vec<Px>, usize) {
    let cw = w.div_ceil(step);
    let [x0, x1, y0, y1] = footprint.map(|v| v as usize);
    let columns = x0.div_ceil(step)..x1.min(w).div_ceil(step);
    let mut out = filled(CLEAR, cw * (pixels.len() / w).div_ceil(step));
    out.par_chunks_mut(cw)
        .zip(pixels.par_chunks(w).step_by(step))
        .zip(aux.par_chunks(w).step_by(step))
        .enumerate()
        .filter(|(r, _)| (y0..y1).contains(&(r * step)))
        .for_each(|(_, ((out, row), aux_row))| {
            for c in columns.clone() {
                out[c] = Px {
                    pixel: row[c * step],
                    aux: aux_row[c * step],
                };
            }
        });
    (out, cw)
}

/// One pass over the pixels `(i, j)` with `i` and `j` multiples of `s` that `pick` selects:
/// `f` computes each (rows in parallel; `f` reads only what earlier passes wrote) and it is
/// stored in place. Pixels outside the frame's footprint (where no ray meets the box) are left
/// as they are, clear. Returns the pass's (view rays, density samples, light samples,
/// interpolated pixels).
fn pass<T: Tracer>(
    pixels: &mut [CloudPixel],
    aux: &mut [Aux],
    frame: &Frame<'_, T>,
    s: usize,
    cancel: &AtomicBool,
    pick: impl Fn(usize, usize) -> bool + Sync,
    f: impl Fn(usize, usize) -> (Px, How) + Sync,
) -> [u64; 4] {
    let w = frame.w;
    pixels
        .par_chunks_mut(w)
        .zip(aux.par_chunks_mut(w))
        .step_by(s)
        .enumerate()
        .map(|(r, (row, aux_row))| {
            let j = r * s;
            let mut c = [0u64; 4];
            let [x0, x1, y0, y1] = frame.footprint.map(|v| v as usize);
            if cancel.load(Ordering::Relaxed) || !(y0..y1).contains(&j) {
                return c;
            }
            let first = x0 / s * s;
            for i in (first..x1.min(w)).step_by(s).filter(|&i| pick(i, j)) {
                let (p, how) = f(i, j);
                row[i] = p.pixel;
                aux_row[i] = p.aux;
                match how {
                    How::Clear => {}
                    How::Marched { density, light } => {
                        c[0] += 1;
                        c[1] += density as u64;
                        c[2] += light as u64;
                    }
                    How::Interpolated => c[3] += 1,
                }
            }
            c
        })
        .reduce(|| [0; 4], |a, b| std::array::from_fn(|k| a[k] + b[k]))
}

/// One pixel of the level of spacing `s`: interpolated from the coarser pixels around it, or
/// marched.
#[allow(clippy::too_many_arguments)]
fn refine<T: Tracer>(
    frame: &Frame<'_, T>,
    (coarse, cw): &(Vec<Px>, usize),
    i: usize,
    j: usize,
    s: usize,
    stride: usize,
    tolerance: f32,
    radiance_floor: f32,
) -> (Px, How) {
    let (w, h) = (frame.w, frame.h);
    let (odd_i, odd_j) = (!on_lattice(i, 2 * s), !on_lattice(j, 2 * s));
    // The last rows and columns have no coarse pixel beyond them: marched.
    if (odd_i && i + s >= w) || (odd_j && j + s >= h) {
        return frame.trace(i, j);
    }
    let Some(seg) = frame.segment(i, j) else {
        return (CLEAR, How::Clear);
    };
    let at = |x: usize, y: usize| coarse[(y / (2 * s)) * cw + x / (2 * s)];
    let mut n = [CLEAR; 4];
    let neighbours: &[Px] = match (odd_i, odd_j) {
        (true, false) => {
            n[0] = at(i - s, j);
            n[1] = at(i + s, j);
            &n[..2]
        }
        (false, true) => {
            n[0] = at(i, j - s);
            n[1] = at(i, j + s);
            &n[..2]
        }
        _ => {
            n = [
                at(i - s, j - s),
                at(i + s, j - s),
                at(i - s, j + s),
                at(i + s, j + s),
            ];
            &n[..]
        }
    };
    let span = frame.tracer.span_m(&seg);
    // The fringe guard applies to the first level only: its neighbours are a lattice
    // spacing apart, where a wisp can hide between them; at finer levels the wisps it would
    // catch are small against the rays a guard there would add.
    if agree(neighbours, span, tolerance, radiance_floor, 2 * s == stride) {
        (mean(neighbours, span), How::Interpolated)
    } else {
        frame.march(i, j, seg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px(l: f32, t: f32, span: f32) -> Px {
        Px {
            pixel: CloudPixel {
                radiance: Vec3::splat(l),
                transmittance: t,
                depth: 1000.0,
            },
            aux: Aux {
                span,
                sampled: true,
            },
        }
    }

    #[test]
    fn the_lattice_spans_the_same_angle_at_any_size() {
        for (rows, stride) in [
            (1, 1),
            (223, 1),
            (224, 2),
            (450, 4),
            (895, 4),
            (896, 8),
            (16384, 8),
        ] {
            assert_eq!(adaptive_stride(rows), stride, "{rows} rows");
        }
    }

    #[test]
    fn neighbours_agree_only_within_the_tolerances() {
        let tol = 0.1;
        let same = [px(1.0, 0.5, 100.0), px(1.05, 0.55, 100.0)];
        assert!(agree(&same, 100.0, tol, 0.0, true));
        // Radiance apart by more than 10 % of the brighter one.
        assert!(!agree(
            &[px(1.0, 0.5, 100.0), px(1.2, 0.5, 100.0)],
            100.0,
            tol,
            0.0,
            true
        ));
        // … unless both are faint against the floor.
        assert!(agree(
            &[px(0.01, 0.5, 100.0), px(0.02, 0.5, 100.0)],
            100.0,
            tol,
            1.0,
            true
        ));
        // Transmittance apart by more than 0.1.
        assert!(!agree(
            &[px(1.0, 0.3, 100.0), px(1.0, 0.5, 100.0)],
            100.0,
            tol,
            0.0,
            true
        ));
        // A neighbour whose ray misses the box, or spans another depth (a terrain edge).
        assert!(!agree(
            &[px(0.0, 1.0, 0.0), px(0.0, 1.0, 100.0)],
            100.0,
            tol,
            0.0,
            true
        ));
        assert!(!agree(&same, 150.0, tol, 0.0, true));
        // Spans growing linearly across the neighbours (a side wall of the box) agree at the
        // midpoint, not off it (a kink: the box's rim).
        let wall = [px(1.0, 0.5, 100.0), px(1.0, 0.5, 200.0)];
        assert!(agree(&wall, 150.0, tol, 0.0, true));
        assert!(agree(&wall, 145.0, tol, 0.0, true));
        assert!(!agree(&wall, 120.0, tol, 0.0, true));
        assert!(!agree(&wall, 180.0, tol, 0.0, true));
        // Clear neighbours agree only if their rays crossed no cell that may hold cloud.
        let clear = |sampled| Px {
            aux: Aux {
                span: 100.0,
                sampled,
            },
            ..px(0.0, 1.0, 100.0)
        };
        assert!(agree(&[clear(false), clear(false)], 100.0, tol, 0.0, true));
        assert!(!agree(&[clear(false), clear(true)], 100.0, tol, 0.0, true));
        assert!(agree(&[clear(false), clear(true)], 100.0, tol, 0.0, false));
        let m = mean(&same, 100.0);
        assert!(
            (m.pixel.radiance.x - 1.025).abs() < 1e-6
                && (m.pixel.transmittance - 0.525).abs() < 1e-6
        );
    }
}
