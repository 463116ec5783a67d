//! Sunlight through the clouds: optical depth τ_sun(p) = ∫ σt along the ray from `p` toward
//! the sun to the cloud box exit, and T_sun = exp(−τ_sun) (Beer–Lambert).
//!
//! Three ways, one per integrator:
//! - [`march_equal_steps`]: the design's light march, `n` equal steps to the box exit (`seed`).
//! - [`march_fine`]: steps bounded by length and by optical depth per step, empty cells skipped
//!   exactly (`reference`).
//! - [`SunDepthGrid`]: τ_sun precomputed on the nodes of a grid over the box and interpolated
//!   trilinearly (`fast`, and the terrain's cloud shadows at one lookup per vertex). It stores
//!   optical depth, not transmittance: τ interpolates well (it is exactly linear for a uniform
//!   box under an overhead sun), exp(−τ) does not in dense media.

use glam::Vec3;
use rayon::prelude::*;

use super::medium::CloudMedium;
use crate::math::Ray;

/// Where the ray from `p` toward the sun runs inside the box: (t_enter, t_exit), if it does.
pub fn sun_segment(medium: &CloudMedium, p: Vec3, to_sun: Vec3) -> Option<(f32, f32)> {
    medium.bounds.intersect(
        &Ray {
            origin: p,
            dir: to_sun,
        },
        f32::INFINITY,
    )
}

/// The design's light march: `n` equal steps between the box entry and exit, midpoint samples.
/// Returns (optical depth, density samples taken).
pub fn march_equal_steps(medium: &CloudMedium, p: Vec3, to_sun: Vec3, n: u32) -> (f32, u32) {
    let Some((t0, t1)) = sun_segment(medium, p, to_sun) else {
        return (0.0, 0);
    };
    let dt = (t1 - t0) / n as f32;
    let mut tau = 0.0;
    for k in 0..n {
        let q = p + to_sun * (t0 + (k as f32 + 0.5) * dt);
        tau += medium.sigma_t(q) * dt;
    }
    (tau, n)
}

/// Settings of the reference light march.
#[derive(Clone, Copy, Debug)]
pub struct FineMarch {
    /// Longest step (m).
    pub max_step_m: f32,
    /// Largest optical depth of one step, from the cell's majorant.
    pub max_step_tau: f32,
    /// Stop once τ exceeds this (T < e^−40: zero in f32 radiance).
    pub tau_cutoff: f32,
}

/// Converged light march: midpoint samples, steps ≤ `max_step_m` and ≤ `max_step_tau / σ_maj`,
/// cells with a zero majorant skipped exactly. Returns (optical depth, samples).
pub fn march_fine(medium: &CloudMedium, p: Vec3, to_sun: Vec3, s: FineMarch) -> (f32, u32) {
    let Some((t0, t1)) = sun_segment(medium, p, to_sun) else {
        return (0.0, 0);
    };
    // March on a local ray from the box entry (precision independent of where p is).
    let ray = Ray {
        origin: p + to_sun * t0,
        dir: to_sun,
    };
    let t1 = t1 - t0;
    let grid = medium.majorants();
    let mut t = 0.0f32;
    let mut tau = 0.0f32;
    let mut samples = 0;
    let mut iterations = 0u32;
    while t < t1 && tau < s.tau_cutoff && iterations < 4_000_000 {
        iterations += 1;
        let (maj, t_cell) = grid.cell_at(&ray, t);
        let t_cell = t_cell.min(t1);
        if maj <= 0.0 {
            t = t_cell;
            continue;
        }
        let dt = s
            .max_step_m
            .min(s.max_step_tau / maj)
            .min(t_cell - t)
            .max((1.0 + t) * 1e-5);
        let dt = dt.min(t1 - t);
        tau += medium.sigma_t(ray.at(t + 0.5 * dt)) * dt;
        samples += 1;
        t += dt;
    }
    (tau, samples)
}

/// Layers spanned by one step of the sweep.
const SWEEP_JUMP: usize = 4;

/// ∫σt over `[0, len]` along `p + dir · t`: midpoint samples at most `max_step` apart within
/// each majorant cell, cells with a zero majorant skipped exactly.
fn integrate(medium: &CloudMedium, p: Vec3, dir: Vec3, len: f32, max_step: f32) -> (f32, u32) {
    let ray = Ray { origin: p, dir };
    let grid = medium.majorants();
    let (mut t, mut tau, mut samples) = (0.0f32, 0.0f32, 0u32);
    while t < len {
        let (maj, t_cell) = grid.cell_at(&ray, t);
        let t_end = t_cell.min(len);
        if maj > 0.0 || !medium.skip_empty {
            let n = (((t_end - t) / max_step).ceil() as u32).clamp(1, 4096);
            let dt = (t_end - t) / n as f32;
            let mut sum = 0.0;
            for k in 0..n {
                sum += medium.sigma_t(ray.at(t + (k as f32 + 0.5) * dt));
            }
            tau += sum * dt;
            samples += n;
        }
        t = t_end;
    }
    (tau, samples)
}

/// Node layout of a grid of `cells` over the medium's box: (cells, nodes, cell size, origin).
fn layout(medium: &CloudMedium, cells: [usize; 3]) -> ([usize; 3], [usize; 3], Vec3, Vec3) {
    let cells = cells.map(|c| c.max(1));
    let size = medium.bounds.size();
    let cell = size / Vec3::new(cells[0] as f32, cells[1] as f32, cells[2] as f32);
    (cells, cells.map(|c| c + 1), cell, medium.bounds.min)
}

/// τ_sun on the `(nx+1)(ny+1)(nz+1)` nodes of a grid spanning the cloud box.
#[derive(Clone, Debug)]
pub struct SunDepthGrid {
    nodes: [usize; 3],
    origin: Vec3,
    cell: Vec3,
    tau: Vec<f32>,
    pub samples: u64,
}

impl SunDepthGrid {
    /// Cells of the grid along x/z and y.
    pub const CELLS_XZ: usize = 96;
    pub const CELLS_Y: usize = 24;

    /// The full-quality grid (`CELLS_XZ` × `CELLS_Y` × `CELLS_XZ`): every node marched to the
    /// box exit (exact up to the march's quadrature).
    pub fn build(medium: &CloudMedium, to_sun: Vec3) -> SunDepthGrid {
        Self::build_marched(
            medium,
            to_sun,
            [Self::CELLS_XZ, Self::CELLS_Y, Self::CELLS_XZ],
        )
    }

    /// The interactive preview's grid: the same nodes by the layer sweep (2–5× fewer samples,
    /// 0–5 % RMS transmittance diffusion; see the test below).
    pub fn build_preview(medium: &CloudMedium, to_sun: Vec3) -> SunDepthGrid {
        Self::build_sized(
            medium,
            to_sun,
            [Self::CELLS_XZ, Self::CELLS_Y, Self::CELLS_XZ],
        )
    }

    /// Precomputes the grid by a sweep of node layers toward the sun's far side.
    ///
    /// Layers are taken across the axis `a` along which the sun ray crosses cells fastest
    /// (largest |L_a| / cell_a), starting at the face where sun rays leave the box. A node `p`
    /// whose ray leaves the box within one layer spacing gets the direct integral to the exit;
    /// any other node steps `s = cell_a / |L_a|` toward the sun to the point `q` on the
    /// previous layer and takes `τ(p) = τ(q) + ∫ₚ^q σt`, with `τ(q)` interpolated bilinearly in
    /// that layer. Each segment integral uses midpoint samples at most half a cell apart:
    /// a few samples per node instead of a march to the exit, at the price of a little
    /// numerical diffusion of the shadow (compared with [`Self::build_marched`] in a test).
    /// Exact for a uniform medium wherever τ is linear over a cell
    /// (e.g. an overhead sun).
    pub fn build_sized(medium: &CloudMedium, to_sun: Vec3, cells: [usize; 3]) -> SunDepthGrid {
        let (cells, nodes, cell, origin) = layout(medium, cells);
        let max_step = 0.5 * cell.min_element().max(1e-3);
        // The sweep axis and the two axes spanning a layer.
        let rate = |i: usize| to_sun[i].abs() / cell[i].max(1e-6);
        let a = (0..3)
            .max_by(|&x, &y| rate(x).total_cmp(&rate(y)))
            .unwrap_or(1);
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        let la = to_sun[a];
        if la == 0.0 || !la.is_finite() {
            return Self::build_marched(medium, to_sun, cells);
        }
        // Each node reaches back SWEEP_JUMP layers at once: fewer re-interpolations (less
        // diffusion) for a slightly longer segment integral.
        let jump = SWEEP_JUMP.min(cells[a]).max(1);
        let s = jump as f32 * cell[a] / la.abs();
        let index = |n: [usize; 3]| (n[2] * nodes[1] + n[1]) * nodes[0] + n[0];
        let node = |l: usize, k: usize| {
            let mut n = [0usize; 3];
            n[a] = l;
            n[b] = k % nodes[b];
            n[c] = k / nodes[b];
            n
        };
        let mut tau = vec![0.0f32; nodes[0] * nodes[1] * nodes[2]];
        let mut samples = 0u64;
        // Layer order: from the face where sun rays leave (the max side if L_a > 0) inward.
        let order: Vec<usize> = if la > 0.0 {
            (0..nodes[a]).rev().collect()
        } else {
            (0..nodes[a]).collect()
        };
        for (step, &l) in order.iter().enumerate() {
            let results: Vec<(f32, u32)> = (0..nodes[b] * nodes[c])
                .into_par_iter()
                .map(|k| {
                    let n = node(l, k);
                    let p = origin + cell * Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32);
                    let t_exit = sun_segment(medium, p, to_sun).map_or(0.0, |(_, t1)| t1);
                    if step < jump || t_exit <= s * (1.0 + 1e-4) {
                        return integrate(medium, p, to_sun, t_exit, max_step);
                    }
                    let (seg, m) = integrate(medium, p, to_sun, s, max_step);
                    let q = p + to_sun * s;
                    let u = ((q[b] - origin[b]) / cell[b]).clamp(0.0, cells[b] as f32);
                    let v = ((q[c] - origin[c]) / cell[c]).clamp(0.0, cells[c] as f32);
                    let (u0, v0) = (
                        (u as usize).min(cells[b] - 1),
                        (v as usize).min(cells[c] - 1),
                    );
                    let (fu, fv) = (u - u0 as f32, v - v0 as f32);
                    let back = order[step - jump];
                    let at = |ub: usize, vc: usize| {
                        let mut m = [0usize; 3];
                        m[a] = back;
                        m[b] = ub;
                        m[c] = vc;
                        tau[index(m)]
                    };
                    let t0 = at(u0, v0) + (at(u0 + 1, v0) - at(u0, v0)) * fu;
                    let t1 = at(u0, v0 + 1) + (at(u0 + 1, v0 + 1) - at(u0, v0 + 1)) * fu;
                    (seg + t0 + (t1 - t0) * fv, m)
                })
                .collect();
            for (k, (t, m)) in results.into_iter().enumerate() {
                tau[index(node(l, k))] = t;
                samples += m as u64;
            }
        }
        SunDepthGrid {
            nodes,
            origin,
            cell,
            tau,
            samples,
        }
    }

    /// Precomputes the grid by marching from every node to the box exit with steps of half the
    /// smallest cell side. No optical-depth cutoff and no τ bound on the step: the grid holds ∫σt, whose
    /// accuracy depends on resolving σt's variation, not on τ, and large τ values must stay
    /// exact for the interpolation between a dense node and a clear one.
    pub fn build_marched(medium: &CloudMedium, to_sun: Vec3, cells: [usize; 3]) -> SunDepthGrid {
        let (_, nodes, cell, origin) = layout(medium, cells);
        let settings = FineMarch {
            max_step_m: 0.5 * cell.min_element().max(1e-3),
            max_step_tau: f32::INFINITY,
            tau_cutoff: f32::INFINITY,
        };
        let results: Vec<(f32, u32)> = (0..nodes[0] * nodes[1] * nodes[2])
            .into_par_iter()
            .map(|idx| {
                let i = idx % nodes[0];
                let j = (idx / nodes[0]) % nodes[1];
                let k = idx / (nodes[0] * nodes[1]);
                let p = origin + cell * Vec3::new(i as f32, j as f32, k as f32);
                march_fine(medium, p, to_sun, settings)
            })
            .collect();
        let samples = results.iter().map(|r| r.1 as u64).sum();
        SunDepthGrid {
            nodes,
            origin,
            cell,
            tau: results.into_iter().map(|r| r.0).collect(),
            samples,
        }
    }

    /// Trilinear τ_sun at a point inside (or clamped to) the box.
    #[inline]
    pub fn tau(&self, p: Vec3) -> f32 {
        let q = ((p - self.origin) / self.cell).max(Vec3::ZERO);
        let [nx, ny, nz] = self.nodes;
        let max = Vec3::new((nx - 1) as f32, (ny - 1) as f32, (nz - 1) as f32);
        let q = q.min(max);
        let i = (q.x as usize).min(nx - 2);
        let j = (q.y as usize).min(ny - 2);
        let k = (q.z as usize).min(nz - 2);
        let f = q - Vec3::new(i as f32, j as f32, k as f32);
        let at =
            |di: usize, dj: usize, dk: usize| self.tau[((k + dk) * ny + (j + dj)) * nx + (i + di)];
        let c00 = at(0, 0, 0) + (at(1, 0, 0) - at(0, 0, 0)) * f.x;
        let c10 = at(0, 1, 0) + (at(1, 1, 0) - at(0, 1, 0)) * f.x;
        let c01 = at(0, 0, 1) + (at(1, 0, 1) - at(0, 0, 1)) * f.x;
        let c11 = at(0, 1, 1) + (at(1, 1, 1) - at(0, 1, 1)) * f.x;
        let c0 = c00 + (c10 - c00) * f.y;
        let c1 = c01 + (c11 - c01) * f.y;
        c0 + (c1 - c0) * f.z
    }

    /// τ_sun for a point anywhere (e.g. the ground): the grid value where its sun ray enters
    /// the box, or 0 if the ray misses the box.
    pub fn tau_from(&self, medium: &CloudMedium, p: Vec3, to_sun: Vec3) -> f32 {
        match sun_segment(medium, p, to_sun) {
            Some((t0, _)) => self.tau(p + to_sun * t0),
            None => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{CloudShape, Scene};

    fn uniform(sigma: f64) -> CloudMedium {
        let mut c = Scene::default().clouds;
        c.shape = CloudShape::Uniform;
        c.density = sigma;
        c.altitude = 1000.0;
        c.thickness = 500.0;
        c.extent = 4000.0;
        CloudMedium::new(&c, 0.0, None)
    }

    #[test]
    fn uniform_box_overhead_sun_is_exact() {
        let m = uniform(0.01);
        let p = Vec3::new(100.0, 1200.0, -300.0); // 300 m below the top
        let expect = 0.01 * 300.0;
        let (a, _) = march_equal_steps(&m, p, Vec3::Y, 8);
        let (b, _) = march_fine(
            &m,
            p,
            Vec3::Y,
            FineMarch {
                max_step_m: 5.0,
                max_step_tau: 0.05,
                tau_cutoff: 1e9,
            },
        );
        let grid = SunDepthGrid::build(&m, Vec3::Y);
        let c = grid.tau(p);
        for v in [a, b, c] {
            assert!((v - expect).abs() < 1e-3 * expect, "{v} vs {expect}");
        }
        // From the ground below: the whole thickness.
        let g = grid.tau_from(&m, Vec3::new(0.0, 0.0, 0.0), Vec3::Y);
        assert!((g - 5.0).abs() < 1e-3, "{g}");
        // A ray that misses the box sees no cloud.
        assert_eq!(grid.tau_from(&m, Vec3::new(5000.0, 0.0, 0.0), Vec3::Y), 0.0);
    }

    #[test]
    fn slanted_sun_path_length() {
        let m = uniform(0.002);
        let to_sun = Vec3::new(0.6, 0.8, 0.0);
        let p = Vec3::new(0.0, 1100.0, 0.0); // 400 m below the top → path 500 m
        let (b, _) = march_fine(
            &m,
            p,
            to_sun,
            FineMarch {
                max_step_m: 5.0,
                max_step_tau: 0.05,
                tau_cutoff: 1e9,
            },
        );
        assert!((b - 1.0).abs() < 1e-3, "{b}");
        let grid = SunDepthGrid::build(&m, to_sun);
        assert!((grid.tau(p) - 1.0).abs() < 1e-2, "{}", grid.tau(p));
    }

    /// The sweep agrees with marching every node to the exit on the default clouds, for an
    /// overhead (exactly), an oblique and a low sun (transmittance compared: what the picture
    /// sees), at a fraction of the samples.
    #[test]
    fn sweep_matches_marching_every_node() {
        let clouds = Scene::default().clouds;
        let tex = std::sync::Arc::new(crate::volume::medium::CloudTextures::bake(clouds.seed));
        let m = CloudMedium::new(&clouds, 0.0, Some(tex));
        for to_sun in [
            Vec3::Y,
            Vec3::new(0.5, 0.7, 0.3).normalize(),
            Vec3::new(0.95, 0.12, -0.2).normalize(),
        ] {
            let cells = [
                SunDepthGrid::CELLS_XZ,
                SunDepthGrid::CELLS_Y,
                SunDepthGrid::CELLS_XZ,
            ];
            let sweep = SunDepthGrid::build_sized(&m, to_sun, cells);
            let marched = SunDepthGrid::build_marched(&m, to_sun, cells);
            let (mut se, mut n, mut worst) = (0.0f64, 0usize, 0.0f32);
            for (a, b) in sweep.tau.iter().zip(&marched.tau) {
                let d = ((-a).exp() - (-b).exp()).abs();
                se += (d * d) as f64;
                n += 1;
                worst = worst.max(d);
            }
            let rms = (se / n as f64).sqrt();
            eprintln!(
                "sun {to_sun}: rms {rms:.4} worst {worst:.3} samples {} vs {}",
                sweep.samples, marched.samples
            );
            assert!(
                rms < 0.05,
                "sun {to_sun}: RMS transmittance difference {rms}"
            );
            assert!(
                sweep.samples * 2 < marched.samples,
                "sweep {} vs marched {}",
                sweep.samples,
                marched.samples
            );
        }
    }
}
