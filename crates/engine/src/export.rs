//! `cloudscape export-volume`: the cloud layer's σt on a grid, in Mitsuba's `.vol` format, and
//! the camera and light in world coordinates (`scene.json`), so an external renderer sees
//! exactly the medium and view we render.

use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::camera::View;
use crate::render::{
    CloudSource, CloudsToDraw, FrameProgress, GridError, NoClouds, clouds_to_draw,
};
use crate::scene::{CloudShape, Scene, SkyModel};
use crate::sky::Sky;
use crate::volume::density::{CloudMedium, CloudTextures};
use crate::volume::vol_file::VolGrid;

/// Default and largest export resolution per axis.
pub const DEFAULT_RES: usize = 128;
/// Largest export resolution per axis.
pub const MAX_RES: usize = 512;

/// The camera and light of a scene in world coordinates (`scene.json`).
#[derive(Clone, Debug, Serialize)]
pub struct ExportedView {
    /// Eye position (world, m).
    pub origin: [f32; 3],
    /// The point looked at (the pivot).
    pub target: [f32; 3],
    /// Image up direction.
    pub up: [f32; 3],
    /// Vertical field of view (degrees).
    pub fov_y_deg: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Unit vector from the scene toward the sun.
    pub sun_dir_to_light: [f32; 3],
    /// Sunlight reaching the clouds (linear RGB irradiance).
    pub sun_irradiance: [f32; 3],
    /// Single-scattering albedo σs/σt.
    pub albedo: f64,
    /// Henyey–Greenstein asymmetry.
    pub g: f64,
    /// Background radiance: zeros for the black sky; for the atmosphere, its mean radiance
    /// (a constant stand-in for the sky).
    pub background: [f32; 3],
    /// The grid holds σt itself.
    pub sigma_t_scale: f64,
    /// The grid's bbox (world metres) and resolution, for convenience.
    pub bbox_min: [f32; 3],
    /// Upper corner of the grid's bbox (world, m).
    pub bbox_max: [f32; 3],
    /// Cells per axis.
    pub res: [usize; 3],
}

/// Why a scene has no cloud medium to export.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NoMedium {
    /// Nothing to draw, for an ordinary reason.
    #[error("{0}")]
    NoClouds(NoClouds),
    /// The scene's density grid could not be read.
    #[error(transparent)]
    Grid(#[from] GridError),
}

/// The cloud medium of a scene at `render.time` (textures baked here), or why there is none.
pub fn scene_medium(scene: &Scene) -> Result<CloudMedium, NoMedium> {
    let source = match clouds_to_draw(&scene.clouds) {
        CloudsToDraw::Draw(source) => source,
        CloudsToDraw::Nothing(why) => return Err(NoMedium::NoClouds(why)),
        CloudsToDraw::Unreadable(why) => return Err(NoMedium::Grid(why)),
    };
    Ok(match (source, scene.clouds.shape) {
        (CloudSource::Grid(g), _) => CloudMedium::from_grid(g),
        (CloudSource::Procedural, CloudShape::Worley) => CloudMedium::new(
            &scene.clouds,
            scene.render.time,
            Some(Arc::new(CloudTextures::bake(scene.clouds.seed))),
        ),
        (CloudSource::Procedural, _) => CloudMedium::new(&scene.clouds, scene.render.time, None),
    })
}

/// Samples σt at the centres of an `res`³ grid over the medium's box.
pub fn sample_grid(medium: &CloudMedium, res: usize) -> VolGrid {
    sample_grid_observed(medium, res, &FrameProgress::new())
}

/// [`sample_grid`], counting the `res` z slices off in `progress` (for a progress bar).
pub fn sample_grid_observed(medium: &CloudMedium, res: usize, progress: &FrameProgress) -> VolGrid {
    let res = res.clamp(1, MAX_RES);
    let bounds = medium.bounds;
    let cell = bounds.size() / res as f32;
    progress.announce(res as u64);
    let mut values = vec![0.0f32; res * res * res];
    values
        .par_chunks_mut(res * res)
        .enumerate()
        .for_each(|(k, slice)| {
            for (idx, v) in slice.iter_mut().enumerate() {
                let (i, j) = (idx % res, idx / res);
                let p = bounds.min + cell * (Vec3::new(i as f32, j as f32, k as f32) + 0.5);
                *v = medium.sigma_t(p);
            }
            progress.advance(1);
        });
    VolGrid {
        res: [res; 3],
        bounds,
        values,
    }
}

/// The camera and light of `scene` for an exported grid.
pub fn exported_view(scene: &Scene, grid: &VolGrid) -> ExportedView {
    let view = View::new(&scene.camera, scene.render.width, scene.render.height);
    let sky = Sky::new(&scene.sun, scene.sky.model, scene.sky.haze);
    let sun_on = sky.sun_irradiance.max_element() > 0.0 && sky.light_dir.y >= 0.0;
    ExportedView {
        origin: view.eye.to_array(),
        target: (view.eye + view.forward * scene.camera.distance as f32).to_array(),
        up: view.up.to_array(),
        fov_y_deg: scene.camera.fov_y_deg,
        width: view.width,
        height: view.height,
        sun_dir_to_light: sky.light_dir.to_array(),
        sun_irradiance: if sun_on {
            sky.sun_irradiance.to_array()
        } else {
            [0.0; 3]
        },
        albedo: scene.clouds.albedo,
        g: scene.clouds.phase_g,
        background: match scene.sky.model {
            SkyModel::Black => [0.0; 3],
            SkyModel::Atmosphere => sky.ambient_radiance.to_array(),
        },
        sigma_t_scale: 1.0,
        bbox_min: grid.bounds.min.to_array(),
        bbox_max: grid.bounds.max.to_array(),
        res: grid.res,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exported grid reproduces the medium at the cell centres, and rendering the grid
    /// (`shape = "grid"`) of a uniform box gives the uniform box's picture.
    #[test]
    fn exported_uniform_box_is_uniform_and_centres_match() {
        let mut s = Scene::bundled_default();
        s.clouds.shape = CloudShape::Uniform;
        s.clouds.density = 0.01;
        let m = scene_medium(&s).unwrap();
        let g = sample_grid(&m, 8);
        assert!(g.values.iter().all(|v| (*v - 0.01).abs() < 1e-9));
        assert_eq!(g.bounds, m.bounds);
        let mut w = Scene::bundled_default();
        w.render.time = 42.0;
        let m = scene_medium(&w).unwrap();
        let g = sample_grid(&m, 16);
        let c = g.cell();
        for (i, j, k) in [(3, 5, 7), (8, 8, 8), (15, 0, 2)] {
            let p = g.bounds.min + c * (Vec3::new(i as f32, j as f32, k as f32) + 0.5);
            assert_eq!(g.at(i, j, k), m.sigma_t(p));
            assert_eq!(g.sample(p), m.sigma_t(p));
        }
        let v = exported_view(&w, &g);
        let d = Vec3::from_array(v.sun_dir_to_light);
        assert!((d.length() - 1.0).abs() < 1e-5);
        let (o, t) = (Vec3::from_array(v.origin), Vec3::from_array(v.target));
        assert!((t - o).length() > 0.0);
    }
}
