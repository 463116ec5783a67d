//! 16-bit codes of optical depth: how the sun-depth grid stores τ in half the memory of `f32`.

/// How a grid stores optical depth in 16 bits: `code = round(65535 · √(τ / τ_max))`, so
/// `τ = code² · τ_max / 65535²`, for `τ` in `[0, τ_max]` (larger values clamp to `τ_max`).
///
/// The square root spends the codes where transmittance is sensitive: rounding moves τ by at
/// most `√(τ · τ_max) / 65535` (plus `τ_max / 65535²`), which is e^−τ's relative error. At the
/// default clouds (τ_max ≈ 68 under a 45° sun) that is 1.3 · 10⁻⁴ at τ = 1; in a cloud of the
/// largest density (10 /m, τ_max ≈ 2 · 10⁴) 2 · 10⁻³. Half the memory of `f32` nodes matters
/// because every view sample looks up eight nodes, and those lookups miss the cache.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthCode {
    /// `τ_max / 65535²`: one code step squared, in optical depth.
    pub(super) tau_per_code2: f32,
    /// `65535² / τ_max`.
    code2_per_tau: f32,
}

impl DepthCode {
    /// Codes for optical depths up to `tau_max` (at least 10⁻⁶).
    pub fn new(tau_max: f32) -> DepthCode {
        let tau_max = if tau_max.is_finite() {
            tau_max.max(1e-6)
        } else {
            f32::MAX
        };
        let codes2 = 65535.0f32 * 65535.0;
        DepthCode {
            tau_per_code2: tau_max / codes2,
            code2_per_tau: codes2 / tau_max,
        }
    }

    /// The code of `tau` (clamped to `[0, τ_max]`; NaN codes as 0).
    #[inline]
    pub fn encode(self, tau: f32) -> u16 {
        // `as` saturates: τ > τ_max gives 65535, NaN 0.
        ((tau * self.code2_per_tau).max(0.0).sqrt() + 0.5) as u16
    }

    /// The optical depth of `code`.
    #[inline]
    pub fn decode(self, code: u16) -> f32 {
        let c = code as f32;
        c * c * self.tau_per_code2
    }

    /// Largest rounding error of a coded `tau` (see the type's doc).
    pub fn max_error(self, tau: f32) -> f32 {
        let tau_max = 65535.0 * 65535.0 * self.tau_per_code2;
        (tau.max(0.0) * tau_max).sqrt() / 65535.0 + self.tau_per_code2 + 1e-6 * tau.abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_codes_round_trip_within_their_bound() {
        for tau_max in [1.0f32, 68.0, 2.0e4] {
            let code = DepthCode::new(tau_max);
            let mut last = 0u16;
            for k in 0..=20_000u32 {
                // Dense near zero, where transmittance is most sensitive.
                let tau = tau_max * (k as f32 / 20_000.0).powi(3);
                let c = code.encode(tau);
                let back = code.decode(c);
                assert!(
                    (back - tau).abs() <= code.max_error(tau),
                    "τ_max {tau_max}: {tau} → {c} → {back} (bound {})",
                    code.max_error(tau)
                );
                assert!(c >= last, "codes grow with τ");
                last = c;
            }
            assert_eq!(code.encode(0.0), 0);
            assert_eq!(code.decode(0), 0.0);
            assert_eq!(code.encode(2.0 * tau_max), u16::MAX);
            assert_eq!(code.encode(-1.0), 0);
            assert_eq!(code.encode(f32::NAN), 0);
            assert!((code.decode(u16::MAX) - tau_max).abs() <= 1e-5 * tau_max);
        }
        // At the default clouds' bound, transmittance is off by less than 2·10⁻⁴ up to τ = 1.
        assert!(DepthCode::new(68.0).max_error(1.0) < 2e-4);
    }
}
