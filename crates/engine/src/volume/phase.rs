//! The Henyey–Greenstein phase function, normalised over the sphere.
//!
//! `p(cos θ) = (1 − g²) / (4π · (1 + g² − 2g cos θ)^{3/2})`, where θ is the angle between the
//! light's propagation direction and the scattered direction toward the eye. With `ωv` the
//! view ray's direction (eye → scene) and `ωs` the direction to the sun, `cos θ = ωv · ωs`:
//! looking toward the sun gives the forward peak for g > 0. (pbrt writes `+2g cos θ` with `wo`
//! pointing back to the viewer; that is the same function.)

use std::f32::consts::PI;

/// HG phase value (1/sr) for asymmetry `g` (−1 < g < 1) at `cos_theta`.
///
/// Stable up to |g| = 0.9999: the denominator `1 + g² − 2g cos θ` is evaluated as a sum of
/// two non-negative terms around the peak, `(1 − g)² + 2g(1 − cos θ)` for g ≥ 0 and
/// `(1 + g)² − 2g(1 + cos θ)` for g < 0, so it never cancels to zero.
#[inline]
pub fn henyey_greenstein(g: f32, cos_theta: f32) -> f32 {
    let c = cos_theta.clamp(-1.0, 1.0);
    let denom = if g >= 0.0 {
        (1.0 - g) * (1.0 - g) + 2.0 * g * (1.0 - c)
    } else {
        (1.0 + g) * (1.0 + g) - 2.0 * g * (1.0 + c)
    };
    let denom = denom.max(f32::MIN_POSITIVE);
    (1.0 - g * g) / (4.0 * PI * denom * denom.sqrt())
}

/// A scattered direction drawn from the HG distribution about the propagation direction
/// `forward` (unit), for uniform numbers `u`: `cos θ` by inverting the HG CDF,
/// `cos θ = (1 + g² − ((1 − g²)/(1 − g + 2g·u₀))²) / 2g` (uniform for |g| < 1e-3), azimuth
/// `2π·u₁`. Its pdf is [`henyey_greenstein`]`(g, cos θ)`, so a path's weight is unchanged by
/// a scattering event (phase value / pdf = 1).
#[inline]
pub fn sample_henyey_greenstein(g: f32, forward: glam::Vec3, u: [f32; 2]) -> glam::Vec3 {
    let cos_theta = if g.abs() < 1e-3 {
        1.0 - 2.0 * u[0]
    } else {
        let s = (1.0 - g * g) / (1.0 - g + 2.0 * g * u[0]);
        ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
    };
    crate::sampling::direction_around(forward, cos_theta, std::f32::consts::TAU * u[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫ p dΩ and ∫ p cos θ dΩ by the midpoint rule in μ = cos θ, with nodes concentrated at
    /// the forward (g > 0) or backward (g < 0) peak, in f64.
    fn moments(g: f32) -> (f64, f64) {
        let n = 400_000;
        let mut m0 = 0.0f64;
        let mut m1 = 0.0f64;
        for k in 0..n {
            // u ∈ (0,1) → μ = 1 − 2u³ (dense near μ = 1); mirrored for g < 0.
            let u0 = k as f64 / n as f64;
            let u1 = (k + 1) as f64 / n as f64;
            let (a, b) = (1.0 - 2.0 * u0.powi(3), 1.0 - 2.0 * u1.powi(3));
            let (a, b) = if g < 0.0 { (-a, -b) } else { (a, b) };
            let mu = 0.5 * (a + b);
            let p = henyey_greenstein(g, mu as f32) as f64;
            let dmu = (a - b).abs();
            m0 += 2.0 * std::f64::consts::PI * p * dmu;
            m1 += 2.0 * std::f64::consts::PI * p * mu * dmu;
        }
        (m0, m1)
    }

    #[test]
    fn normalised_and_mean_cosine_is_g() {
        for g in [-0.999, -0.9, -0.5, 0.0, 0.3, 0.76, 0.9, 0.99, 0.999] {
            let (m0, m1) = moments(g);
            assert!((m0 - 1.0).abs() < 1e-3, "g={g}: ∫p dΩ = {m0}");
            assert!((m1 - g as f64).abs() < 2e-3, "g={g}: mean cosine {m1}");
        }
    }

    #[test]
    fn isotropic_and_forward_peak() {
        assert!((henyey_greenstein(0.0, 0.3) - 1.0 / (4.0 * PI)).abs() < 1e-7);
        assert!(henyey_greenstein(0.8, 1.0) > henyey_greenstein(0.8, -1.0) * 100.0);
        for g in [0.9999f32, -0.9999] {
            for c in [-1.0, -0.5, 0.0, 0.999, 1.0] {
                let p = henyey_greenstein(g, c);
                assert!(p.is_finite() && p >= 0.0, "g={g} c={c}: {p}");
            }
        }
    }

    /// Sampled directions have the distribution's mean cosine (g) and its histogram: the
    /// fraction in each of 8 bins of cos θ matches ∫ p dΩ over the bin within 4 standard errors.
    #[test]
    fn sampling_follows_the_phase_function() {
        use crate::sampling::SampleStream;
        let forward = glam::Vec3::new(0.3, -0.4, 0.866).normalize();
        for g in [-0.5f32, 0.0, 0.3, 0.7, 0.9] {
            let n = 200_000u32;
            let mut s = SampleStream::new(9, 9, 0, 0);
            let mut bins = [0u32; 8];
            let mut mean = 0.0f64;
            for _ in 0..n {
                let d = sample_henyey_greenstein(g, forward, s.uniform2());
                assert!((d.length() - 1.0).abs() < 1e-4);
                let c = d.dot(forward).clamp(-1.0, 1.0);
                mean += f64::from(c);
                bins[(((c + 1.0) * 4.0) as usize).min(7)] += 1;
            }
            mean /= f64::from(n);
            assert!((mean - f64::from(g)).abs() < 0.01, "g {g}: mean cos {mean}");
            for (b, count) in bins.iter().enumerate() {
                // ∫ p dΩ over cos θ in [c0, c1] = 2π ∫ p dμ, by the midpoint rule.
                let (c0, c1) = (b as f64 / 4.0 - 1.0, (b + 1) as f64 / 4.0 - 1.0);
                let m = 2000;
                let p: f64 = (0..m)
                    .map(|k| {
                        let mu = c0 + (c1 - c0) * (k as f64 + 0.5) / m as f64;
                        f64::from(henyey_greenstein(g, mu as f32)) * (c1 - c0) / m as f64
                    })
                    .sum::<f64>()
                    * std::f64::consts::TAU;
                let expected = p * f64::from(n);
                let se = (expected * (1.0 - p)).sqrt().max(1.0);
                assert!(
                    (f64::from(*count) - expected).abs() < 4.0 * se + 2.0,
                    "g {g} bin {b}: {count} against {expected:.0}"
                );
            }
        }
    }
}
