//! Random numbers and direction sampling for the path tracer.
//!
//! Every pixel sample owns its own random stream: a PCG32 generator whose stream is selected
//! by the pixel and whose state is seeded by the sample index. What a sample draws depends
//! only on (pixel, sample index), never on the thread or the order pixels run in, so a frame
//! is identical on any thread count and a frame accumulated progressively is identical to one
//! rendered at once.

use glam::Vec3;
use rand_core::Rng;
use rand_pcg::Pcg32;

/// The random stream of one pixel sample.
pub struct SampleStream(Pcg32);

impl SampleStream {
    /// The stream of sample `sample` of pixel `(x, y)` (`scramble` varies the whole
    /// sequence, e.g. per frame of an animation; 0 for stills).
    pub fn new(x: u32, y: u32, sample: u32, scramble: u32) -> SampleStream {
        let pixel = (u64::from(y) << 32) | u64::from(x);
        let state = (u64::from(scramble) << 32) | u64::from(sample);
        // Pcg32 makes the stream increment odd itself; the splitmix-style multiply spreads
        // neighbouring sample indices over the state space.
        SampleStream(Pcg32::new(
            state.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x853c_49e6_748f_ea9b,
            pixel,
        ))
    }

    /// A uniform number in [0, 1) (24 random bits: every value is exact in f32).
    #[inline]
    pub fn uniform(&mut self) -> f32 {
        (self.0.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// Two uniform numbers in [0, 1).
    #[inline]
    pub fn uniform2(&mut self) -> [f32; 2] {
        [self.uniform(), self.uniform()]
    }
}

/// An orthonormal basis `(t, b)` completing the unit vector `n` (Duff et al. 2017, "Building
/// an orthonormal basis, revisited"): continuous everywhere except the sign flip at n.z = 0.
#[inline]
pub fn orthonormal_basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// The unit vector at polar angle `acos(cos_theta)` from `axis` and azimuth `phi` around it.
#[inline]
pub fn direction_around(axis: Vec3, cos_theta: f32, phi: f32) -> Vec3 {
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    let (t, b) = orthonormal_basis(axis);
    let (s, c) = phi.sin_cos();
    (t * (sin_theta * c) + b * (sin_theta * s) + axis * cos_theta).normalize()
}

/// A cosine-distributed direction about the unit normal `n` (pdf `cos θ / π`): Malley's
/// method, a uniform point on the disk lifted to the hemisphere.
#[inline]
pub fn cosine_hemisphere(n: Vec3, u: [f32; 2]) -> Vec3 {
    let cos_theta = (1.0 - u[0]).max(0.0).sqrt();
    direction_around(n, cos_theta, std::f32::consts::TAU * u[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f32> = {
            let mut s = SampleStream::new(3, 7, 11, 0);
            (0..8).map(|_| s.uniform()).collect()
        };
        let b: Vec<f32> = {
            let mut s = SampleStream::new(3, 7, 11, 0);
            (0..8).map(|_| s.uniform()).collect()
        };
        assert_eq!(a, b);
        for (x, y, k) in [(4, 7, 11), (3, 8, 11), (3, 7, 12), (7, 3, 11)] {
            let mut s = SampleStream::new(x, y, k, 0);
            let c: Vec<f32> = (0..8).map(|_| s.uniform()).collect();
            assert_ne!(a, c, "({x}, {y}, {k})");
        }
    }

    /// The mean of the first draw over many samples of one pixel, and over neighbouring
    /// pixels, is ½ within 4 standard errors: the streams are not correlated by index.
    #[test]
    fn first_draws_are_uniform_across_samples_and_pixels() {
        let n = 20_000u32;
        let by_sample: f64 = (0..n)
            .map(|k| f64::from(SampleStream::new(5, 5, k, 0).uniform()))
            .sum::<f64>()
            / f64::from(n);
        let by_pixel: f64 = (0..n)
            .map(|k| f64::from(SampleStream::new(k % 200, k / 200, 0, 0).uniform()))
            .sum::<f64>()
            / f64::from(n);
        let se = (1.0 / 12.0 / f64::from(n)).sqrt();
        assert!((by_sample - 0.5).abs() < 4.0 * se, "{by_sample}");
        assert!((by_pixel - 0.5).abs() < 4.0 * se, "{by_pixel}");
    }

    #[test]
    fn basis_is_orthonormal() {
        for n in [
            Vec3::X,
            Vec3::Y,
            Vec3::Z,
            -Vec3::Z,
            Vec3::new(0.3, -0.5, 0.81).normalize(),
        ] {
            let (t, b) = orthonormal_basis(n);
            for (u, v) in [(t, b), (t, n), (b, n)] {
                assert!(u.dot(v).abs() < 1e-6);
            }
            for u in [t, b] {
                assert!((u.length() - 1.0).abs() < 1e-6);
            }
        }
    }

    /// Cosine sampling: E[cos θ] = 2/3 and every direction lies in the hemisphere.
    #[test]
    fn cosine_hemisphere_has_the_cosine_moments() {
        let n = Vec3::new(0.2, 0.9, -0.1).normalize();
        let mut s = SampleStream::new(1, 2, 3, 0);
        let m = 100_000;
        let mut sum = 0.0f64;
        for _ in 0..m {
            let d = cosine_hemisphere(n, s.uniform2());
            let c = d.dot(n);
            assert!(c >= -1e-6);
            sum += f64::from(c);
        }
        let mean = sum / f64::from(m);
        // Var(cos θ) = 1/2 − 4/9 = 1/18.
        let se = (1.0 / 18.0 / f64::from(m)).sqrt();
        assert!((mean - 2.0 / 3.0).abs() < 4.0 * se, "{mean}");
    }
}
