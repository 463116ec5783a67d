//! Light marches toward the sun: the optical depth τ_sun(p) = ∫ σt along the ray from `p`
//! toward the sun to the cloud box exit, so T_sun = exp(−τ_sun) (Beer–Lambert).
//!
//! - [`march_equal_steps`]: the original design's light march, `n` equal steps to the box exit
//!   (`seed`).
//! - [`march_fine`]: steps bounded by length and by optical depth per step, empty cells skipped
//!   exactly (`reference`, and the sun-depth grid's fallback for a grazing sun).

use glam::Vec3;

use crate::math::Ray;
use crate::volume::density::CloudMedium;
use crate::volume::majorant::CellCrossing;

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

/// The optical depth a light march found, and the density samples it took.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OpticalDepth {
    /// τ = ∫ σt along the path.
    pub tau: f32,
    /// Density samples taken.
    pub samples: u32,
}

/// The design's light march: `n` equal steps between the box entry and exit, midpoint samples.
pub fn march_equal_steps(medium: &CloudMedium, p: Vec3, to_sun: Vec3, n: u32) -> OpticalDepth {
    let Some((t0, t1)) = sun_segment(medium, p, to_sun) else {
        return OpticalDepth::default();
    };
    let dt = (t1 - t0) / n as f32;
    let mut tau = 0.0;
    for k in 0..n {
        let q = p + to_sun * (t0 + (k as f32 + 0.5) * dt);
        tau += medium.sigma_t(q) * dt;
    }
    OpticalDepth { tau, samples: n }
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
/// cells with a zero majorant skipped exactly.
pub fn march_fine(medium: &CloudMedium, p: Vec3, to_sun: Vec3, s: FineMarch) -> OpticalDepth {
    let Some((t0, t1)) = sun_segment(medium, p, to_sun) else {
        return OpticalDepth::default();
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
        let CellCrossing {
            sigma_maj: maj,
            t_exit: t_cell,
        } = grid.cell_at(&ray, t);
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
    OpticalDepth { tau, samples }
}
