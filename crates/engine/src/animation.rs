//! Animations: a run of frames through the wind's drift, the camera optionally orbiting the
//! pivot. Frame `k` shows the scene at `render.time = start + k / fps` with the camera's yaw
//! turned by `orbit · k / fps`; it is a function of `k` alone, so any frame can be rendered on
//! its own (a resumed run gives the same pictures as an uninterrupted one), and rendering the
//! frames in order through one render manager reuses every cache the time does not touch.

use crate::scene::Scene;
use crate::scene::params::MAX_TIME;

/// The largest number of frames of one animation.
pub const MAX_FRAMES: u32 = 1_000_000;

/// When and from where each frame of an animation is seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timeline {
    /// Number of frames.
    pub frames: u32,
    /// Frames per second of animation time (the wind's clock, `render.time`).
    pub fps: f64,
    /// `render.time` of the first frame (s).
    pub start_time: f64,
    /// The camera's yaw rate around the pivot (°/s of animation time; 0 holds it still).
    pub orbit_deg_per_s: f64,
}

impl Timeline {
    /// A timeline, or a message naming the value that is out of range and what is allowed.
    pub fn new(
        frames: u32,
        fps: f64,
        start_time: f64,
        orbit_deg_per_s: f64,
    ) -> Result<Timeline, String> {
        if frames == 0 || frames > MAX_FRAMES {
            return Err(format!(
                "--frames = {frames} is out of range: expected an integer in [1, {MAX_FRAMES}]"
            ));
        }
        if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
            return Err(format!(
                "--fps = {fps} is out of range: expected a number in (0, 1000]"
            ));
        }
        if !(start_time.is_finite() && (0.0..=MAX_TIME).contains(&start_time)) {
            return Err(format!(
                "--start-time = {start_time} is out of range: expected seconds in [0, {MAX_TIME}]"
            ));
        }
        if !(orbit_deg_per_s.is_finite() && orbit_deg_per_s.abs() <= 36_000.0) {
            return Err(format!(
                "--orbit-deg-per-s = {orbit_deg_per_s} is out of range: expected a number in \
                 [-36000, 36000]"
            ));
        }
        Ok(Timeline {
            frames,
            fps,
            start_time,
            orbit_deg_per_s,
        })
    }

    /// Animation time of frame `k` after the first (s).
    pub fn elapsed(&self, k: u32) -> f64 {
        f64::from(k) / self.fps
    }

    /// `base` as frame `k` shows it: its time advanced (wrapping past the largest
    /// `render.time`, as the viewer's clock does) and its camera turned.
    pub fn scene_at(&self, base: &Scene, k: u32) -> Scene {
        let mut s = base.clone();
        let t = self.start_time + self.elapsed(k);
        s.render.time = if t > MAX_TIME {
            t.rem_euclid(MAX_TIME)
        } else {
            t
        };
        if self.orbit_deg_per_s != 0.0 {
            s.camera.yaw_deg =
                (base.camera.yaw_deg + self.orbit_deg_per_s * self.elapsed(k)).rem_euclid(360.0);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_step_the_clock_and_the_camera() {
        let base = Scene::default();
        let t = Timeline::new(48, 24.0, 10.0, 90.0).unwrap();
        let s0 = t.scene_at(&base, 0);
        assert_eq!(s0.render.time, 10.0);
        assert_eq!(s0.camera.yaw_deg, base.camera.yaw_deg.rem_euclid(360.0));
        let s24 = t.scene_at(&base, 24);
        assert!((s24.render.time - 11.0).abs() < 1e-12);
        let turned = (s24.camera.yaw_deg - base.camera.yaw_deg).rem_euclid(360.0);
        assert!((turned - 90.0).abs() < 1e-9, "{turned}");
        // Everything else is the base scene's.
        let mut same = s24.clone();
        same.render.time = base.render.time;
        same.camera.yaw_deg = base.camera.yaw_deg;
        assert_eq!(format!("{same:?}"), format!("{base:?}"));
        // Without an orbit the camera is the base's exactly.
        let still = Timeline::new(2, 24.0, 0.0, 0.0).unwrap();
        assert_eq!(still.scene_at(&base, 1).camera, base.camera);
    }

    #[test]
    fn time_wraps_past_the_largest_and_bad_values_are_named() {
        let t = Timeline::new(2, 1.0, MAX_TIME, 0.0).unwrap();
        let s = t.scene_at(&Scene::default(), 1);
        assert!((0.0..=MAX_TIME).contains(&s.render.time));
        assert!((s.render.time - 1.0).abs() < 1e-6, "{}", s.render.time);
        for (r, field) in [
            (Timeline::new(0, 24.0, 0.0, 0.0), "--frames"),
            (Timeline::new(2, 0.0, 0.0, 0.0), "--fps"),
            (Timeline::new(2, f64::NAN, 0.0, 0.0), "--fps"),
            (Timeline::new(2, 24.0, -1.0, 0.0), "--start-time"),
            (
                Timeline::new(2, 24.0, 0.0, f64::INFINITY),
                "--orbit-deg-per-s",
            ),
        ] {
            let e = r.unwrap_err();
            assert!(e.starts_with(field), "{e}");
        }
    }
}
