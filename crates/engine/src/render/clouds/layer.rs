//! The cloud layer: the clouds of one frame, separable from what lies behind them.

use glam::Vec3;
use rayon::prelude::*;

use crate::camera::View;
use crate::sky::aerial::AerialPerspective;
use crate::volume::march::RayResult;

/// The clouds of one frame, separable from what lies behind them: a pixel's final radiance is
/// `radiance + transmittance · background`.
pub struct CloudLayer {
    pub(in crate::render) width: usize,
    /// Per pixel; [`CloudPixel::CLEAR`] where no ray entered the cloud box.
    pub(in crate::render) pixels: Vec<CloudPixel>,
    pub(in crate::render) view_rays: u64,
    /// Pixels taken from the previous preview by reprojection instead of a march.
    pub(in crate::render) reprojected: u64,
    /// Pixels interpolated from their neighbours by adaptive sampling instead of a march.
    pub(in crate::render) interpolated: u64,
    pub(in crate::render) density_samples: u64,
    pub(in crate::render) light_samples: u64,
}

/// One pixel of the cloud layer: what the clouds add in front of the background and how much
/// of the background they let through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloudPixel {
    /// In-scattered radiance toward the eye (linear RGB).
    pub radiance: Vec3,
    /// Fraction of the background seen through the clouds.
    pub transmittance: f32,
    /// Distance from the eye to the cloud along the ray (see
    /// [`crate::volume::march::RayResult::depth`]); zero where no ray entered the cloud box.
    pub depth: f32,
}

impl From<&RayResult> for CloudPixel {
    /// The pixel of one marched view ray.
    #[inline]
    fn from(r: &RayResult) -> CloudPixel {
        CloudPixel {
            radiance: r.radiance,
            transmittance: r.transmittance,
            depth: r.depth,
        }
    }
}

impl CloudPixel {
    /// A pixel whose ray does not meet the clouds.
    pub const CLEAR: CloudPixel = CloudPixel {
        radiance: Vec3::ZERO,
        transmittance: 1.0,
        depth: 0.0,
    };
}

impl CloudLayer {
    /// `radiance + transmittance · background` per pixel, in place; with the air of
    /// `aerial`, the clouds are seen through the air in front of them (at the pixel's cloud
    /// depth), and the background keeps its own.
    pub(in crate::render) fn composite_over(
        &self,
        background: &mut [Vec3],
        aerial: Option<(&AerialPerspective, &View)>,
    ) {
        background
            .par_chunks_mut(self.width)
            .zip(self.pixels.par_chunks(self.width))
            .enumerate()
            .for_each(|(j, (row, cloud))| {
                for (i, (px, c)) in row.iter_mut().zip(cloud).enumerate() {
                    if c.transmittance < 1.0 || c.radiance != Vec3::ZERO {
                        *px = c.seen_through(aerial, i as f32 + 0.5, j as f32 + 0.5)
                            + *px * c.transmittance;
                    }
                }
            });
    }
}

impl CloudPixel {
    /// The radiance the clouds of this pixel add at image position `(px, py)`: as marched,
    /// or seen through the air in front of them (at their depth).
    #[inline]
    pub(in crate::render) fn seen_through(
        &self,
        aerial: Option<(&AerialPerspective, &View)>,
        px: f32,
        py: f32,
    ) -> Vec3 {
        match aerial {
            Some((air, view)) if self.depth > 0.0 => air
                .along_ray(view, px, py, self.depth)
                .cloud(self.radiance, self.transmittance),
            _ => self.radiance,
        }
    }
}
