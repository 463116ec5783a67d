//! Volumetric clouds: the medium (extinction field), the phase function, the sun's optical
//! depth, and the integrators that march view rays through the cloud box.
//!
//! The radiance leaving the cloud layer toward the eye along a view ray is
//!
//! `L = ∫ T_view(s) · σs(s) · p_HG(cos θ) · T_sun(s) · E_sun ds  (+ optional art terms)`,
//!
//! with `T_view(s) = exp(−∫₀ˢ σt)`, `σs = albedo · σt`, `cos θ = dot(view dir, dir to sun)`
//! and `T_sun` the Beer–Lambert transmittance from `s` to the box exit toward the sun.

pub mod density;
pub mod grid;
pub mod majorant;
pub mod march;
pub mod phase;
pub mod sun;
