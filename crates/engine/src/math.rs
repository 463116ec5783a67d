//! Small geometric types: rays, axis-aligned boxes and a robust slab test, and the
//! deterministic per-pixel hash used for jitter, and fast arc tangents for table lookups.

use glam::{Vec3, Vec3A};

/// A ray `origin + t · dir` in world space; `dir` is unit length.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    /// Start point.
    pub origin: Vec3,
    /// Direction (unit length where the callers need distances).
    pub dir: Vec3,
}

impl Ray {
    /// The point at parameter `t`: `origin + t · dir`.
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + self.dir * t
    }
}

/// An axis-aligned box in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Aabb {
    /// The box `[min, max]`.
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Aabb { min, max }
    }

    /// `max − min`.
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }

    /// Whether `p` lies inside or on the box.
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// The parametric interval `[t_enter, t_exit]` of the ray inside the box, clipped to
    /// `[0, t_max]`, or `None` if it misses.
    ///
    /// Robust slab test: an axis with `dir == 0` is handled explicitly (the ray is inside that
    /// slab or not) instead of through `0 · ∞ = NaN`, which `f32::min/max` would silently drop;
    /// an origin inside the box gives `t_enter = 0`; a box behind the origin misses.
    ///
    /// The three slabs are intersected together in SIMD lanes (one reciprocal for all three
    /// axes: the test runs once per pixel of every frame); a ray with a zero direction
    /// component takes the per-axis path.
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<(f32, f32)> {
        self.intersect_lanes(Vec3A::from(ray.origin), Vec3A::from(ray.dir), t_max)
    }

    /// [`Aabb::intersect`] of the ray `origin + t · dir` given in SIMD lanes: a ray computed
    /// in lanes (a pixel's view ray) is tested without being stored as a [`Ray`] of `Vec3`s
    /// first, which the load of its lanes then waited on (a store that cannot be forwarded).
    #[inline]
    pub fn intersect_lanes(&self, origin: Vec3A, dir: Vec3A, t_max: f32) -> Option<(f32, f32)> {
        let inv = dir.recip();
        if !inv.is_finite() {
            return self.intersect_per_axis(
                &Ray {
                    origin: origin.into(),
                    dir: dir.into(),
                },
                t_max,
            );
        }
        let o = origin;
        let ta = (Vec3A::from(self.min) - o) * inv;
        let tb = (Vec3A::from(self.max) - o) * inv;
        let t0 = ta.min(tb).max_element().max(0.0);
        let t1 = ta.max(tb).min_element().min(t_max);
        (t0 <= t1).then_some((t0, t1))
    }

    /// [`Aabb::intersect`] one axis at a time.
    #[cold]
    #[inline(never)]
    pub fn intersect_per_axis(&self, ray: &Ray, t_max: f32) -> Option<(f32, f32)> {
        let mut t0 = 0.0f32;
        let mut t1 = t_max;
        for axis in 0..3 {
            let o = ray.origin[axis];
            let d = ray.dir[axis];
            let (lo, hi) = (self.min[axis], self.max[axis]);
            if d == 0.0 {
                if o < lo || o > hi {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / d;
            let (mut ta, mut tb) = ((lo - o) * inv, (hi - o) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            if ta > t0 {
                t0 = ta;
            }
            if tb < t1 {
                t1 = tb;
            }
            if t0 > t1 {
                return None;
            }
        }
        Some((t0, t1))
    }
}

/// A 32-bit integer hash (lowbias32): decorrelates pixel and frame indices for jitter.
pub fn hash_u32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// A deterministic value in [0, 1) for a pixel and a sequence index (no thread or entropy
/// dependence, so images are identical on any thread count).
pub fn pixel_jitter(x: u32, y: u32, index: u32) -> f32 {
    let h = hash_u32(
        x.wrapping_mul(0x9E37_79B9) ^ hash_u32(y ^ hash_u32(index.wrapping_add(0x5bd1_e995))),
    );
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// `atan(x)` for `x` in [−1, 1]: a minimax polynomial in `x²` (odd degree 11), absolute error
/// below 3e-6 rad. For direction-to-table lookups (the sky), where libm's exact arc tangents
/// cost more than the rest of the lookup.
#[inline]
fn atan_unit(x: f32) -> f32 {
    let x2 = x * x;
    let p = -0.011_721_2_f32;
    let p = p * x2 + 0.052_653_32;
    let p = p * x2 - 0.116_432_74;
    let p = p * x2 + 0.193_543_75;
    let p = p * x2 - 0.332_623_55;
    let p = p * x2 + 0.999_977_2;
    p * x
}

/// `atan2(y, x)` in (−π, π], absolute error below 3e-6 rad; 0 for (0, 0).
#[inline]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    if ax == 0.0 && ay == 0.0 {
        return 0.0;
    }
    let a = if ay <= ax {
        atan_unit(ay / ax)
    } else {
        FRAC_PI_2 - atan_unit(ax / ay)
    };
    let a = if x < 0.0 { PI - a } else { a };
    if y < 0.0 { -a } else { a }
}

/// `asin(s)` for `s` in [−1, 1] (clamped), absolute error below 3e-6 rad.
#[inline]
pub fn fast_asin(s: f32) -> f32 {
    let s = s.clamp(-1.0, 1.0);
    fast_atan2(s, (1.0 - s * s).max(0.0).sqrt())
}

/// The lanes of `v` truncated toward zero, for lanes already clamped into a grid (so within
/// the `i32` range): one `cvttps2dq` on x86-64, where `Vec3A::as_ivec3` converts lane by lane
/// with a saturation check each (a twentieth of the sun-depth grid's build and of the cloud
/// march's occupancy lookups).
#[inline(always)]
pub fn trunc_lanes(v: Vec3A) -> [i32; 3] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{__m128i, _mm_cvttps_epi32};
        let lanes: [i32; 4] = unsafe {
            // SAFETY: SSE2 is part of the x86-64 baseline; `__m128i` and `[i32; 4]` are the
            // same 16 bytes. Out-of-range or NaN lanes give i32::MIN, not undefined behaviour.
            std::mem::transmute::<__m128i, [i32; 4]>(_mm_cvttps_epi32(v.into()))
        };
        [lanes[0], lanes[1], lanes[2]]
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let c = v.as_ivec3();
        [c.x, c.y, c.z]
    }
}

/// Hermite smoothstep of `x` between `e0` and `e1`.
#[inline]
pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    // A product with the reciprocal: constant edges fold into one multiplication.
    let t = ((x - e0) * (1.0 / (e1 - e0))).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Aabb {
        Aabb::new(Vec3::ZERO, Vec3::ONE)
    }

    #[test]
    fn lanes_truncate_like_casts_within_the_grid() {
        for v in [
            Vec3A::new(0.0, 0.99, 1.0),
            Vec3A::new(127.999, 3.5, 64.0),
            Vec3A::new(1e6, 0.25, 511.5),
        ] {
            let c = v.as_ivec3();
            assert_eq!(trunc_lanes(v), [c.x, c.y, c.z], "{v}");
        }
        // Outside the i32 range or NaN: some integer, never undefined behaviour or a panic.
        let _ = trunc_lanes(Vec3A::new(f32::NAN, 1e12, -1e12));
    }

    #[test]
    fn ray_hits_box_through_faces() {
        let r = Ray {
            origin: Vec3::new(-1.0, 0.5, 0.5),
            dir: Vec3::X,
        };
        assert_eq!(unit_box().intersect(&r, f32::INFINITY), Some((1.0, 2.0)));
    }

    #[test]
    fn ray_parallel_to_faces_inside_and_outside_slab() {
        // Parallel to the y and z faces, inside their slabs.
        let inside = Ray {
            origin: Vec3::new(-1.0, 0.25, 0.75),
            dir: Vec3::X,
        };
        assert_eq!(
            unit_box().intersect(&inside, f32::INFINITY),
            Some((1.0, 2.0))
        );
        // Exactly on a face plane (y = 0): inside the closed slab.
        let on_face = Ray {
            origin: Vec3::new(-1.0, 0.0, 0.5),
            dir: Vec3::X,
        };
        assert_eq!(
            unit_box().intersect(&on_face, f32::INFINITY),
            Some((1.0, 2.0))
        );
        // Outside the y slab: the 0·∞ trap would give NaN and a false hit.
        let outside = Ray {
            origin: Vec3::new(-1.0, 2.0, 0.5),
            dir: Vec3::X,
        };
        assert_eq!(unit_box().intersect(&outside, f32::INFINITY), None);
    }

    #[test]
    fn origin_inside_and_box_behind() {
        let r = Ray {
            origin: Vec3::splat(0.5),
            dir: Vec3::Y,
        };
        assert_eq!(unit_box().intersect(&r, f32::INFINITY), Some((0.0, 0.5)));
        let behind = Ray {
            origin: Vec3::new(2.0, 0.5, 0.5),
            dir: Vec3::X,
        };
        assert_eq!(unit_box().intersect(&behind, f32::INFINITY), None);
        // t_max bounds the interval (terrain depth).
        let r = Ray {
            origin: Vec3::new(-1.0, 0.5, 0.5),
            dir: Vec3::X,
        };
        assert_eq!(unit_box().intersect(&r, 1.5), Some((1.0, 1.5)));
        assert_eq!(unit_box().intersect(&r, 0.5), None);
    }

    #[test]
    fn diagonal_ray() {
        let d = Vec3::ONE.normalize();
        let r = Ray {
            origin: Vec3::splat(-1.0),
            dir: d,
        };
        let (t0, t1) = unit_box().intersect(&r, f32::INFINITY).unwrap();
        assert!((t0 - 3f32.sqrt()).abs() < 1e-5 && (t1 - 2.0 * 3f32.sqrt()).abs() < 1e-5);
    }

    #[test]
    fn simd_slab_test_agrees_with_the_per_axis_one() {
        let b = Aabb::new(Vec3::new(-3.0, 1.0, -2.0), Vec3::new(4.0, 2.5, 5.0));
        let u = |k: u32| hash_u32(k) as f32 / u32::MAX as f32 * 2.0 - 1.0;
        let (mut hits, mut misses) = (0, 0);
        for k in 0..20_000u32 {
            let origin = Vec3::new(u(6 * k), u(6 * k + 1), u(6 * k + 2)) * 10.0;
            let dir = Vec3::new(u(6 * k + 3), u(6 * k + 4), u(6 * k + 5)).normalize();
            let r = Ray { origin, dir };
            let t_max = if k % 3 == 0 { 8.0 } else { f32::INFINITY };
            match (b.intersect(&r, t_max), b.intersect_per_axis(&r, t_max)) {
                (Some((a0, a1)), Some((b0, b1))) => {
                    assert!((a0 - b0).abs() < 1e-4 && (a1 - b1).abs() < 1e-4, "{r:?}");
                    hits += 1;
                }
                (None, None) => misses += 1,
                // Grazing a corner: both agree the segment is empty or a point.
                (Some((a0, a1)), None) => assert!(a1 - a0 < 1e-4, "{r:?}"),
                (None, Some((b0, b1))) => assert!(b1 - b0 < 1e-4, "{r:?}"),
            }
        }
        assert!(hits > 1000 && misses > 1000, "{hits} hits, {misses} misses");
    }

    #[test]
    fn jitter_is_in_unit_interval_and_varies() {
        let mut sum = 0.0;
        for i in 0..1000 {
            let j = pixel_jitter(i % 37, i / 37, 3);
            assert!((0.0..1.0).contains(&j));
            sum += j;
        }
        assert!((sum / 1000.0 - 0.5).abs() < 0.05);
    }
    #[test]
    fn fast_arc_tangents_match_libm() {
        let mut worst = 0.0f32;
        for k in 0..200_000u32 {
            let a = (k as f32 / 200_000.0) * std::f32::consts::TAU;
            let r = 0.001 + 3.0 * pixel_jitter(k, 1, 2);
            let (y, x) = (r * a.sin(), r * a.cos());
            worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
            let s = 2.0 * pixel_jitter(k, 3, 4) - 1.0;
            worst = worst.max((fast_asin(s) - s.asin()).abs());
        }
        for (y, x) in [
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
        ] {
            worst = worst.max((fast_atan2(y, x) - f32::atan2(y, x)).abs());
        }
        assert!(worst < 3e-6, "worst error {worst} rad");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        assert!((fast_asin(1.0) - std::f32::consts::FRAC_PI_2).abs() < 3e-6);
    }
}
