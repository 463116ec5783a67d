//! The orbit camera and the pinhole projection shared by the rasterizer and the ray marcher.
//!
//! The eye sits at `pivot + distance · (cos p · sin y, sin p, cos p · cos y)` for yaw `y` and
//! pitch `p`, looking at the pivot: yaw 0 is on the +Z side looking toward −Z, positive pitch
//! raises the eye and looks down. Up is world +Y; image right = forward × up; pixel (i, j) is
//! sampled at its centre (i + 0.5, j + 0.5) and row 0 is the top of the image.

use glam::{DVec3, Vec2, Vec3, Vec3A};

use crate::math::Ray;
use crate::scene::CameraSettings;

/// Pitch is clamped short of the poles so that forward × up never vanishes.
pub const PITCH_LIMIT_DEG: f64 = 89.9;

/// A camera resolved for one image size: eye, orthonormal basis and the pixel mapping.
#[derive(Clone, Copy, Debug)]
pub struct View {
    /// The eye position (world, m).
    pub eye: Vec3,
    /// Unit view direction.
    pub forward: Vec3,
    /// Unit vector to the image's right.
    pub right: Vec3,
    /// Unit vector to the image's top.
    pub up: Vec3,
    /// tan(fov_y / 2).
    pub tan_half_fov_y: f32,
    /// Width over height of the image.
    pub aspect: f32,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Image plane position (at unit forward distance, in `right` and `up` units) of image
    /// position `(px, py)`: `px · pixel_scale.x + pixel_origin.x`, `py · pixel_scale.y +
    /// pixel_origin.y` (multiplications per ray instead of divisions; see [`View::ray_at`]).
    pixel_scale: Vec2,
    pixel_origin: Vec2,
}

impl View {
    /// Resolves the orbit camera; computed in f64 so that a 1e6 m orbit keeps its precision.
    pub fn new(cam: &CameraSettings, width: u32, height: u32) -> View {
        let yaw = cam.yaw_deg.to_radians();
        let pitch = cam
            .pitch_deg
            .clamp(-PITCH_LIMIT_DEG, PITCH_LIMIT_DEG)
            .to_radians();
        let offset = DVec3::new(
            pitch.cos() * yaw.sin(),
            pitch.sin(),
            pitch.cos() * yaw.cos(),
        );
        let pivot = DVec3::from_array(cam.pivot);
        let eye = pivot + offset * cam.distance;
        let forward = -offset;
        let right = forward.cross(DVec3::Y).normalize();
        let up = right.cross(forward);
        let tan_half_fov_y = (cam.fov_y_deg.to_radians() * 0.5).tan() as f32;
        let aspect = width.max(1) as f32 / height.max(1) as f32;
        View {
            eye: eye.as_vec3(),
            forward: forward.as_vec3(),
            right: right.as_vec3(),
            up: up.as_vec3(),
            tan_half_fov_y,
            aspect,
            width: width.max(1),
            height: height.max(1),
            // sx = (2 px / width − 1) · tan · aspect, sy = (1 − 2 py / height) · tan.
            pixel_scale: Vec2::new(
                2.0 * tan_half_fov_y * aspect / width.max(1) as f32,
                -2.0 * tan_half_fov_y / height.max(1) as f32,
            ),
            pixel_origin: Vec2::new(-tan_half_fov_y * aspect, tan_half_fov_y),
        }
    }

    /// The primary ray through the centre of pixel (i, j).
    #[inline]
    pub fn ray(&self, i: u32, j: u32) -> Ray {
        self.ray_at(i as f32 + 0.5, j as f32 + 0.5)
    }

    /// The ray through a continuous image position (pixels, row 0 on top).
    #[inline]
    pub fn ray_at(&self, px: f32, py: f32) -> Ray {
        Ray {
            origin: self.eye,
            dir: self.depth_dir_at(px, py).normalize().into(),
        }
    }

    /// The direction through the centre of pixel (i, j) scaled to unit view depth
    /// (`forward · d = 1`): the point `eye + s · d` lies at view depth `s`. Needs no square
    /// root or division, unlike [`View::ray`].
    #[inline]
    pub fn depth_dir(&self, i: u32, j: u32) -> Vec3A {
        self.depth_dir_at(i as f32 + 0.5, j as f32 + 0.5)
    }

    /// [`View::depth_dir`] through a continuous image position (pixels, row 0 on top).
    #[inline]
    pub fn depth_dir_at(&self, px: f32, py: f32) -> Vec3A {
        let sx = px * self.pixel_scale.x + self.pixel_origin.x;
        let sy = py * self.pixel_scale.y + self.pixel_origin.y;
        // In SIMD lanes: this runs once per pixel of every frame.
        Vec3A::from(self.forward) + Vec3A::from(self.right) * sx + Vec3A::from(self.up) * sy
    }

    /// View space of a world point: (right, up, forward depth).
    pub fn to_view(&self, p_world: Vec3) -> Vec3 {
        let d = p_world - self.eye;
        Vec3::new(d.dot(self.right), d.dot(self.up), d.dot(self.forward))
    }

    /// Clip coordinates (x, y, w) of a view-space point: the visible frustum is
    /// |x| ≤ w, |y| ≤ w with w = forward depth.
    pub fn clip_from_view(&self, p_view: Vec3) -> Vec3 {
        Vec3::new(
            p_view.x / (self.tan_half_fov_y * self.aspect),
            p_view.y / self.tan_half_fov_y,
            p_view.z,
        )
    }

    /// Pixel coordinates of a clip-space point (w > 0).
    pub fn screen_from_clip(&self, clip: Vec3) -> (f32, f32) {
        let inv_w = 1.0 / clip.z;
        (
            (clip.x * inv_w + 1.0) * 0.5 * self.width as f32,
            (1.0 - clip.y * inv_w) * 0.5 * self.height as f32,
        )
    }

    /// Whether the box `[lo, hi]` lies entirely outside the view frustum: all eight corners
    /// beyond one of its planes (near plane, left, right, top, bottom). Conservative: `false`
    /// when unsure.
    pub fn outside_frustum(&self, lo: Vec3, hi: Vec3) -> bool {
        let corners = box_corners(lo, hi).map(|p| self.clip_from_view(self.to_view(p)));
        let planes: [fn(Vec3) -> f32; 5] = [
            |c| c.z - crate::raster::NEAR_M,
            |c| c.z - c.x,
            |c| c.z + c.x,
            |c| c.z - c.y,
            |c| c.z + c.y,
        ];
        planes.iter().any(|d| corners.iter().all(|c| d(*c) < 0.0))
    }

    /// Pixel rectangle `[x0, x1) × [y0, y1)` outside which no pixel centre's ray can meet the
    /// box `[lo, hi]`: the bounding rectangle of the projected corners (the projection of a
    /// convex body in front of the eye is the hull of its projected corners), widened by one
    /// pixel for rounding. `None` (= the whole frame) when a corner lies behind the near plane.
    pub fn screen_footprint(&self, lo: Vec3, hi: Vec3) -> Option<[u32; 4]> {
        let (mut x_lo, mut y_lo) = (f32::INFINITY, f32::INFINITY);
        let (mut x_hi, mut y_hi) = (f32::NEG_INFINITY, f32::NEG_INFINITY);
        for p in box_corners(lo, hi) {
            let clip = self.clip_from_view(self.to_view(p));
            if clip.z.is_nan() || clip.z <= crate::raster::NEAR_M {
                return None;
            }
            let (x, y) = self.screen_from_clip(clip);
            x_lo = x_lo.min(x);
            x_hi = x_hi.max(x);
            y_lo = y_lo.min(y);
            y_hi = y_hi.max(y);
        }
        let clamp = |v: f32, n: u32| v.clamp(0.0, n as f32) as u32;
        Some([
            clamp(x_lo.floor() - 1.0, self.width),
            clamp(x_hi.ceil() + 1.0, self.width),
            clamp(y_lo.floor() - 1.0, self.height),
            clamp(y_hi.ceil() + 1.0, self.height),
        ])
    }
}

/// The eight corners of the box `[lo, hi]`, corner `k` taking `hi` on the axes of its set bits
/// (x = bit 0, y = bit 1, z = bit 2).
pub fn box_corners(lo: Vec3, hi: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|k| {
        Vec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// Stepping the orbit: what mouse drags and keys do (used by the viewer's commands).
pub mod orbit {
    use super::*;

    /// Clamp range of `camera.distance`.
    pub const DISTANCE_RANGE: (f64, f64) = (1.0, 1.0e6);

    /// Turns the orbit camera by yaw and pitch (degrees); pitch is clamped to ±`PITCH_LIMIT_DEG`.
    pub fn rotate(cam: &mut CameraSettings, d_yaw_deg: f64, d_pitch_deg: f64) {
        if d_yaw_deg.is_finite() {
            cam.yaw_deg = (cam.yaw_deg + d_yaw_deg).rem_euclid(360.0);
        }
        if d_pitch_deg.is_finite() {
            cam.pitch_deg = (cam.pitch_deg + d_pitch_deg).clamp(-PITCH_LIMIT_DEG, PITCH_LIMIT_DEG);
        }
    }

    /// Multiplies the distance by `factor`, clamped.
    pub fn zoom(cam: &mut CameraSettings, factor: f64) {
        if factor.is_finite() && factor > 0.0 {
            cam.distance = (cam.distance * factor).clamp(DISTANCE_RANGE.0, DISTANCE_RANGE.1);
        }
    }

    /// Moves the pivot in the view plane by (right, up) metres.
    pub fn pan(cam: &mut CameraSettings, right_m: f64, up_m: f64) {
        if !(right_m.is_finite() && up_m.is_finite()) {
            return;
        }
        let v = View::new(cam, 1, 1);
        let delta = v.right.as_dvec3() * right_m + v.up.as_dvec3() * up_m;
        for (p, d) in cam.pivot.iter_mut().zip(delta.to_array()) {
            *p = (*p + d).clamp(-1.0e7, 1.0e7);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(yaw: f64, pitch: f64) -> CameraSettings {
        CameraSettings {
            pivot: [0.0, 0.0, 0.0],
            distance: 10.0,
            yaw_deg: yaw,
            pitch_deg: pitch,
            fov_y_deg: 90.0,
        }
    }

    #[test]
    fn yaw_zero_sits_on_plus_z_looking_minus_z() {
        let v = View::new(&cam(0.0, 0.0), 100, 100);
        assert!((v.eye - Vec3::new(0.0, 0.0, 10.0)).length() < 1e-5);
        assert!((v.forward - Vec3::NEG_Z).length() < 1e-6);
        // right = forward × up = (−Z) × Y = +X
        assert!((v.right - Vec3::X).length() < 1e-6);
        assert!((v.up - Vec3::Y).length() < 1e-6);
    }

    #[test]
    fn positive_pitch_raises_the_eye_and_looks_down() {
        let v = View::new(&cam(0.0, 30.0), 100, 100);
        assert!(v.eye.y > 0.0);
        assert!(v.forward.y < 0.0);
    }

    #[test]
    fn centre_ray_is_forward_and_row_zero_is_top() {
        let v = View::new(&cam(40.0, 10.0), 101, 51);
        let r = v.ray(50, 25);
        assert!((r.dir - v.forward).length() < 1e-5);
        assert!(v.ray(50, 0).dir.dot(v.up) > 0.0);
        assert!(v.ray(100, 25).dir.dot(v.right) > 0.0);
    }

    #[test]
    fn projection_inverts_ray_generation() {
        let v = View::new(&cam(25.0, 15.0), 320, 200);
        let r = v.ray(37, 151);
        let p = r.at(7.0);
        let (sx, sy) = v.screen_from_clip(v.clip_from_view(v.to_view(p)));
        assert!(
            (sx - 37.5).abs() < 1e-3 && (sy - 151.5).abs() < 1e-3,
            "{sx} {sy}"
        );
    }

    #[test]
    fn pitch_clamped_at_pole_gives_finite_basis() {
        let v = View::new(&cam(0.0, 90.0), 10, 10);
        assert!(v.right.is_finite() && v.up.is_finite() && v.forward.is_finite());
        let mut c = cam(0.0, 0.0);
        orbit::rotate(&mut c, 0.0, 500.0);
        assert_eq!(c.pitch_deg, PITCH_LIMIT_DEG);
    }
}
