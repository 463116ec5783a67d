//! The aerial-perspective pass (`sky.aerial_perspective`): the table of the air's
//! transmittance and in-scattering over the view's frustum ([`AerialPerspective`]), built when
//! the camera, the image size, the sun or the air change, and reused otherwise. The terrain,
//! cloud, anti-aliasing and path passes look their points up in it.

use std::sync::Arc;

use super::super::cache::{AerialKey, Cache, CacheEvent, SkyKey};
use super::super::frame::FrameContext;
use super::super::setup::Setup;
use super::super::{FrameStats, Pass, Quality, RenderManager};
use super::light::Light;
use crate::camera::box_corners;
use crate::scene::{Integrator, Scene, SkyModel};
use crate::sky::aerial::AerialPerspective;
use crate::volume::horizon::reach_for;

/// Pixels between the table's nodes at full quality, for 900 image rows (1.3° at the
/// default field of view); the spacing scales with the image height.
pub const TILE_PX_AT_900_ROWS: f32 = 24.0;
/// The spacing in previews: four times as coarse (nodes 5° apart; a camera move rebuilds the
/// table every preview frame, and the preview's own error is several per cent).
const PREVIEW_TILE_SCALE: f32 = 4.0;
/// The nearest the table's far depth comes (m).
const MIN_Z_MAX_M: f32 = 100.0;
/// The farthest (m): the atmosphere's far side from any camera above it.
const MAX_Z_MAX_M: f32 = 2.0e6;

/// Whether a scene's frames see the air in front of their surfaces and clouds.
pub(in crate::render) fn aerial_on(scene: &Scene) -> bool {
    scene.sky.aerial_perspective && scene.sky.model == SkyModel::Atmosphere
}

impl RenderManager {
    /// The aerial-perspective table of this frame, or `None` when the scene has no air
    /// (`sky.model = "black"` or `sky.aerial_perspective = false`).
    pub(in crate::render) fn aerial(
        &mut self,
        frame: &FrameContext<'_>,
        setup: &Setup,
        light: &Light,
        stats: &mut FrameStats,
    ) -> Option<Arc<AerialPerspective>> {
        let FrameContext {
            scene,
            view,
            quality,
            ..
        } = *frame;
        if !aerial_on(scene) {
            return None;
        }
        // The farthest view depth anything drawn can have: the corners of the terrain's and
        // the clouds' boxes.
        let boxes = [
            setup.mesh.as_ref().map(|m| {
                let b = m.bounds();
                (b.min, b.max)
            }),
            light.medium.as_ref().map(|m| (m.bounds.min, m.bounds.max)),
            light
                .horizon
                .as_ref()
                .map(|h| (h.medium.bounds.min, h.medium.bounds.max)),
            // The path tracer's ground and layer to the horizon, which it builds itself.
            (scene.render.integrator == Integrator::Path
                && (scene.terrain.lod || scene.clouds.horizon))
                .then(|| {
                    let top = (scene.clouds.altitude + scene.clouds.thickness) as f32;
                    let reach = reach_for(view.eye, top, scene.terrain.planet_radius_m);
                    (
                        glam::Vec3::new(view.eye.x - reach, 0.0, view.eye.z - reach),
                        glam::Vec3::new(view.eye.x + reach, top, view.eye.z + reach),
                    )
                }),
        ];
        let z_far = boxes
            .iter()
            .flatten()
            .flat_map(|(lo, hi)| box_corners(*lo, *hi))
            .map(|c| view.to_view(c).z)
            .fold(0.0f32, f32::max);
        let z_max = (z_far * 1.01).clamp(MIN_Z_MAX_M, MAX_Z_MAX_M);
        let mut tile = TILE_PX_AT_900_ROWS * (view.height as f32 / 900.0).max(1.0 / 16.0);
        if quality == Quality::Preview {
            tile *= PREVIEW_TILE_SCALE;
        }
        let key = AerialKey {
            camera: scene.camera.clone(),
            size: (view.width, view.height),
            sky: SkyKey::of(scene),
            z_max_bits: z_max.to_bits(),
            tile_bits: tile.to_bits(),
        };
        if let Some((k, table)) = &self.aerial
            && *k == key
        {
            stats
                .caches
                .push((Cache::AerialPerspective, CacheEvent::Hit));
            return Some(table.clone());
        }
        // The sky's own tables, which setup has just read (looked up again only if not).
        let tables = match &self.atmosphere {
            Some((bits, t)) if *bits == scene.sky.haze.to_bits() => t.clone(),
            _ => self.atmosphere_tables(scene.sky.haze, stats),
        };
        let table = Arc::new(AerialPerspective::new(
            &tables,
            view,
            setup.sky.sun_dir,
            setup.sky.solar_irradiance(),
            z_max,
            tile,
        ));
        self.aerial = Some((key, table.clone()));
        stats
            .caches
            .push((Cache::AerialPerspective, CacheEvent::Rebuilt));
        stats.passes_run.push(Pass::AerialPerspective);
        Some(table)
    }
}
