//! The light pass: the cloud medium at `render.time` (density field and majorants) and, for
//! `fast`, the optical depth toward the sun on the sun-aligned grid — everything the view rays
//! and the terrain's shadows read about sunlight in the clouds.

use std::sync::Arc;

use glam::Vec3;

use super::super::cache::{Cache, CacheEvent, MediumKey, ScatteredKey, Skip, SunGridKey};
use super::super::setup::{CloudSource, CloudsToDraw, Setup};
use super::super::{FrameStats, Pass, Quality, RenderManager};
use crate::scene::{Integrator, Scene};
use crate::sky::Sky;
use crate::volume::density::{CloudMedium, CloudTextures};
use crate::volume::horizon::{
    FAR_STEP_FRACTION, FAR_SUN_CENTRE_STEP_M, FAR_SUN_COLUMNS, FAR_SUN_NESTED_HALF_M, HorizonLayer,
    REFERENCE_FAR_REFINEMENT, REFERENCE_SUN_MARCH, ScatteredProfile, reach_for,
};
use crate::volume::march::{FAST_MAX_VIEW_STEP_M, MarchContext};
use crate::volume::scattered::{ScatteredLight, ScatteredLightResolution};
use crate::volume::sun::{FineMarch, SunDepthGrid, march_equal_steps, march_fine};
use crate::volume::vol_file::VolGrid;

/// The scattered-light grid's cells at full quality (m; previews: twice as coarse). Finer
/// cells resolve the light's fall-off at cloud edges better but need more photons per cell:
/// 300 m cells left a low sun's clouds 25 % from `path` for any photon count, 150 m cells 15 %.
pub const SCATTERED_CELL_M: Vec3 = Vec3::new(150.0, 75.0, 150.0);

/// Step cap of the preview.
pub const PREVIEW_MAX_VIEW_STEPS: u32 = 32;

/// How far (in sun-depth-grid cells, per horizontal axis) a preview may shift the last grid
/// with the wind before the grid is rebuilt.
pub const PREVIEW_MAX_DRIFT_CELLS: f32 = 1.0;

/// What the light pass made: the medium (when there are clouds), the sun-depth grid (`fast`,
/// sun up) and whether the sun lights anything.
pub(in crate::render) struct Light {
    pub medium: Option<Arc<CloudMedium>>,
    pub sun_grid: Option<Arc<SunDepthGrid>>,
    pub scattered: Option<Arc<ScatteredLight>>,
    /// The layer beyond the box (`clouds.horizon`).
    pub horizon: Option<Arc<HorizonLayer>>,
    pub sun_on: bool,
}

/// Previews keep the layer's sun-depth grids while the eye's ground point stays this close to
/// their centre (m): the finest grid then still reaches 10 km around the eye, and its τ is
/// right wherever it reaches (only its detail is placed for the old eye). An orbit would
/// otherwise rebuild them (about 0.1 s) each time the eye crosses a step of their centre.
const FAR_SUN_PREVIEW_RECENTRE_M: f32 = 0.5 * crate::volume::horizon::FAR_SUN_NESTED_HALF_M[0];

/// The caches of the layer to the horizon: its medium for one moment and reach, its
/// sun-depth grid for one sun (served to later moments shifted with the wind: the layer has
/// no walls, so the shift is exact).
#[derive(Default)]
pub(in crate::render) struct HorizonCache {
    /// The layer's medium: its moment, reach, whether it has fine majorants.
    medium: Option<(MediumKey, u32, bool, Arc<CloudMedium>)>,
    sun: Option<(FarSunKey, FarSunGrids)>,
    profile: Option<(ProfileKey, Option<ScatteredProfile>)>,
}

impl HorizonCache {
    /// Drops what belongs to one moment (the medium, the profile measured on the box's
    /// light) and keeps the sun-depth grids, which any later moment takes shifted with the
    /// wind, exactly.
    pub(in crate::render) fn forget_moment(&mut self) {
        self.medium = None;
        self.profile = None;
    }
}

/// What the far layer's scattering profile was measured on: the box's scattered light (its
/// moment, sun, optics and quality) and the eye.
struct ProfileKey {
    light: ScatteredKey,
    eye: [u32; 3],
    /// How the profile's τ toward the sun was taken.
    integrator: Integrator,
}

/// What the layer's sun-depth grids were built for: the medium (its moment), the sun, the
/// reach, the eye's snapped ground point and the quality.
struct FarSunKey {
    medium: MediumKey,
    to_sun: [u32; 3],
    reach: u32,
    centre: [u32; 2],
    quality: Quality,
}

/// The layer's sun-depth grids with the squares (centre, half-width) they cover, finest
/// first.
type FarSunGrids = Vec<(Arc<SunDepthGrid>, glam::Vec2, f32)>;

/// The light march of the far layer's profile under `reference`: the sun grid's 25 m layers
/// (the profile bins τ in half octaves; the reference's own 4 m steps would take seconds over
/// the profile's 4096 rays).
const PROFILE_REFERENCE_LIGHT: FineMarch = FineMarch {
    max_step_m: 25.0,
    max_step_tau: f32::INFINITY,
    tau_cutoff: 40.0,
};

/// The layer's sun-depth grid is rebuilt once the wind has carried it this fraction of its
/// reach (its domain's rim would show).
const HORIZON_MAX_DRIFT: f32 = 0.05;

impl Light {
    /// How the view rays and the shadow rays march through this frame's clouds.
    pub fn march_context<'a>(
        &'a self,
        scene: &Scene,
        sky: &Sky,
        quality: Quality,
        reference_refinement: f32,
    ) -> Option<MarchContext<'a>> {
        self.medium.as_deref().map(|m| MarchContext {
            integrator: scene.render.integrator,
            medium: m,
            sun_grid: self.sun_grid.as_deref(),
            scattered: self.scattered.as_deref(),
            horizon: self.horizon.as_deref(),
            to_sun: sky.light_dir,
            sun_irradiance: if self.sun_on {
                sky.sun_irradiance
            } else {
                Vec3::ZERO
            },
            albedo: scene.clouds.albedo as f32,
            g: scene.clouds.phase_g as f32,
            ambient: sky.ambient_radiance * scene.clouds.ambient as f32,
            multiscatter: scene.clouds.multiscatter,
            powder: scene.clouds.powder,
            view_steps: match quality {
                Quality::Full => scene.render.view_steps,
                Quality::Preview => scene.render.view_steps.min(PREVIEW_MAX_VIEW_STEPS),
            },
            light_steps: scene.render.light_steps,
            max_view_step_m: match quality {
                Quality::Full => FAST_MAX_VIEW_STEP_M,
                Quality::Preview => f32::INFINITY,
            },
            reference_refinement: if reference_refinement > 0.0 {
                reference_refinement
            } else {
                1.0
            },
        })
    }
}

/// While the sun moves, previews build the far layer's sun-depth grids with
/// `FAR_SUN_COLUMNS / FAR_SUN_MOVING_DIVISOR` columns per side (other previews: half of
/// `FAR_SUN_COLUMNS`, still frames: all): a quarter of the other previews' build for each
/// step of a dragged sun.
const FAR_SUN_MOVING_DIVISOR: usize = 4;

impl RenderManager {
    /// The light pass of a frame.
    pub(in crate::render) fn light(
        &mut self,
        scene: &Scene,
        setup: &Setup,
        quality: Quality,
        stats: &mut FrameStats,
    ) -> Light {
        let sky = &setup.sky;
        let medium = match &setup.clouds {
            CloudsToDraw::Draw(source) => {
                let grid = match source {
                    CloudSource::Grid(g) => Some(g.clone()),
                    CloudSource::Procedural => None,
                };
                Some(self.medium(scene, setup.textures.clone(), grid, stats))
            }
            _ => None,
        };
        let sun_on = sky.sun_irradiance.max_element() > 0.0 && sky.light_dir.y >= 0.0;
        let sun_grid = match (&medium, scene.render.integrator) {
            (Some(m), Integrator::Fast) if sun_on => {
                Some(self.sun_grid(scene, m, sky.light_dir, quality, stats))
            }
            (_, Integrator::Fast) => {
                stats.passes_skipped.push(if medium.is_none() {
                    Skip::SunGridNoClouds
                } else {
                    Skip::SunGridSunDown
                });
                None
            }
            _ => None,
        };
        // Traced while sunlight or skylight reaches the clouds: the sky's part stays on as the
        // sun sets, so the clouds' ambient light does not jump at the horizon.
        let ambient = sky.ambient_radiance * scene.clouds.ambient as f32;
        let scattered = match &medium {
            Some(m)
                if (sun_on || ambient.max_element() > 0.0)
                    && scene.clouds.multiscatter
                    && scene.render.integrator != Integrator::Path =>
            {
                Some(self.scattered_light(
                    scene,
                    m,
                    sun_grid.as_deref(),
                    if sun_on { sky.light_dir } else { -Vec3::Y },
                    ambient,
                    quality,
                    stats,
                ))
            }
            _ => None,
        };
        let horizon = match (&medium, &setup.clouds, &setup.textures) {
            (Some(_), CloudsToDraw::Draw(CloudSource::Procedural), Some(tex))
                if scene.clouds.horizon && scene.render.integrator != Integrator::Path =>
            {
                let eye = crate::camera::View::new(&scene.camera, 1, 1).eye;
                let mut layer = self.horizon_layer(
                    scene,
                    eye,
                    tex.clone(),
                    sky.light_dir,
                    sun_on,
                    quality,
                    stats,
                );
                // The far layer's multiple scattering, as the box's photons found it.
                if let (Some(m), Some(l)) = (&medium, &scattered)
                    && scene.clouds.multiscatter
                {
                    let key = ProfileKey {
                        light: ScatteredKey {
                            medium: MediumKey::new(
                                &scene.clouds,
                                scene.render.time,
                                scene.render.skip_empty,
                            ),
                            to_sun: sky.light_dir.to_array().map(f32::to_bits),
                            albedo_g: [
                                scene.clouds.albedo.to_bits(),
                                scene.clouds.phase_g.to_bits(),
                            ],
                            photons: scene.clouds.multiscatter_photons,
                            sky: ambient.max_element() > 0.0,
                            quality,
                        },
                        eye: eye.to_array().map(f32::to_bits),
                        integrator: scene.render.integrator,
                    };
                    layer.scattered = self.scattered_profile(key, stats, || {
                        // τ toward the sun as the frame's integrator takes it: the sun grid
                        // of `fast`, equal steps for `seed`, a fine march for `reference`.
                        let to_sun = sky.light_dir;
                        let light_steps = scene.render.light_steps;
                        let integrator = scene.render.integrator;
                        let sun_tau = |p: Vec3| match (sun_grid.as_ref(), integrator) {
                            (Some(g), _) => g.tau(p),
                            (None, Integrator::Reference) => {
                                march_fine(m, p, to_sun, PROFILE_REFERENCE_LIGHT).tau
                            }
                            (None, _) => march_equal_steps(m, p, to_sun, light_steps).tau,
                        };
                        ScatteredProfile::measure(m, sun_tau, l, scene.clouds.phase_g as f32, eye)
                    });
                }
                Some(Arc::new(layer))
            }
            (Some(_), _, _) if scene.clouds.horizon => {
                stats.passes_skipped.push(Skip::FarCloudsBoxOnly);
                None
            }
            _ => None,
        };
        Light {
            medium,
            sun_grid,
            scattered,
            horizon,
            sun_on,
        }
    }

    /// The layer beyond the box at the scene's time, seen from `eye`: its medium (rebuilt per moment, or when
    /// the camera needs a longer reach) and its sun-depth grid (per sun; later moments shift
    /// it with the wind).
    #[allow(clippy::too_many_arguments)]
    fn horizon_layer(
        &mut self,
        scene: &Scene,
        eye: Vec3,
        textures: Arc<CloudTextures>,
        to_sun: Vec3,
        sun_on: bool,
        quality: Quality,
        stats: &mut FrameStats,
    ) -> HorizonLayer {
        let clouds = &scene.clouds;
        let top = (clouds.altitude + clouds.thickness) as f32;
        let reach = reach_for(eye, top, scene.terrain.planet_radius_m);
        let key = MediumKey::new(clouds, scene.render.time, scene.render.skip_empty);
        let cache = &mut self.horizon;
        let sun_key = to_sun.to_array().map(f32::to_bits);
        let snap = |v: f32| (v / FAR_SUN_CENTRE_STEP_M).round() * FAR_SUN_CENTRE_STEP_M;
        let centre = glam::Vec2::new(snap(eye.x), snap(eye.z));
        let centre_key = [centre.x.to_bits(), centre.y.to_bits()];
        // The last sun-depth grids, shifted with the wind, while they serve.
        let cached = match &cache.sun {
            Some((k, grids))
                if sun_on
                    && k.to_sun == sun_key
                    && k.reach == reach.to_bits()
                    && (k.centre == centre_key
                        || quality == Quality::Preview
                            && (glam::Vec2::new(
                                f32::from_bits(k.centre[0]),
                                f32::from_bits(k.centre[1]),
                            ) - glam::Vec2::new(eye.x, eye.z))
                            .length()
                                <= FAR_SUN_PREVIEW_RECENTRE_M)
                    && (k.quality == quality || k.quality == Quality::Full) =>
            {
                k.medium
                    .drift_to(&key)
                    .filter(|d| d.length() <= HORIZON_MAX_DRIFT * FAR_SUN_NESTED_HALF_M[0])
                    .map(|d| {
                        grids
                            .iter()
                            .map(|(g, c, half)| (Arc::new(g.drifted(d)), *c, *half))
                            .collect::<Vec<_>>()
                    })
            }
            _ => None,
        };
        // A preview that rebuilds the grids for a new sun, the sun being dragged: each step
        // builds them coarser, and the still frame after the drag builds them anew.
        let sun_moving = quality == Quality::Preview
            && cached.is_none()
            && matches!(&cache.sun, Some((k, _)) if k.to_sun != sun_key);
        // Only the grids' build reads the layer's majorants: without it, one cell will do.
        let fine = sun_on && cached.is_none();
        let medium = match &cache.medium {
            Some((k, r, f, m)) if *k == key && *r == reach.to_bits() && (*f || !fine) => m.clone(),
            _ => {
                let build = if fine {
                    CloudMedium::layer_to_horizon
                } else {
                    CloudMedium::layer_to_horizon_coarse
                };
                let m = Arc::new(
                    build(
                        clouds,
                        scene.render.time,
                        textures.clone(),
                        glam::Vec2::ZERO,
                        reach,
                    )
                    .with_skipping(scene.render.skip_empty),
                );
                cache.medium = Some((key.clone(), reach.to_bits(), fine, m.clone()));
                m
            }
        };
        let sun_grids = if sun_on {
            match cached {
                Some(g) => {
                    stats
                        .caches
                        .push((Cache::SunDepthGrid, CacheEvent::Drifted));
                    g
                }
                None => {
                    let columns = match quality {
                        Quality::Full => FAR_SUN_COLUMNS,
                        Quality::Preview if sun_moving => FAR_SUN_COLUMNS / FAR_SUN_MOVING_DIVISOR,
                        Quality::Preview => FAR_SUN_COLUMNS / 2,
                    };
                    let grids = HorizonLayer::build_sun_grids(
                        clouds,
                        scene.render.time,
                        &textures,
                        &medium,
                        centre,
                        to_sun,
                        columns,
                    );
                    stats.light_samples += grids.iter().map(|(g, _, _)| g.samples).sum::<u64>();
                    stats
                        .caches
                        .push((Cache::SunDepthGrid, CacheEvent::Rebuilt));
                    let built_for = FarSunKey {
                        medium: key.clone(),
                        to_sun: sun_key,
                        reach: reach.to_bits(),
                        centre: centre_key,
                        quality,
                    };
                    cache.sun = Some((built_for, grids.clone()));
                    grids
                }
            }
        } else {
            Vec::new()
        };
        HorizonLayer {
            medium,
            sun_grids,
            near_box: crate::math::Aabb::new(clouds.box_min(), clouds.box_max()),
            planet_radius_m: scene.terrain.planet_radius_m,
            reach_m: reach,
            scattered: None,
            step_fraction: match quality {
                Quality::Full => FAR_STEP_FRACTION,
                Quality::Preview => 2.0 * FAR_STEP_FRACTION,
            },
            refinement: match scene.render.integrator {
                Integrator::Reference => {
                    let own = self.reference_refinement;
                    REFERENCE_FAR_REFINEMENT * if own > 0.0 { own } else { 1.0 }
                }
                _ => 1.0,
            },
            sun_march: (scene.render.integrator == Integrator::Reference && sun_on)
                .then_some((to_sun, REFERENCE_SUN_MARCH)),
        }
    }

    /// The far layer's scattering profile for `key`. A full frame measures it anew unless
    /// the same light was measured from the same eye. A preview keeps the last one while
    /// the sun and the optics stay: the profile is a mean over the box's clouds by depth
    /// toward the sun and by height, which neither the wind nor the camera's path shifts by
    /// much, and measuring it costs more than the rest of a preview's light pass.
    fn scattered_profile(
        &mut self,
        key: ProfileKey,
        stats: &mut FrameStats,
        measure: impl FnOnce() -> Option<ScatteredProfile>,
    ) -> Option<ScatteredProfile> {
        let quality = key.light.quality;
        if let Some((k, p)) = &self.horizon.profile {
            let exact = k.light.medium == key.light.medium
                && k.light.same_light(&key.light)
                && k.eye == key.eye
                && k.integrator == key.integrator
                && (k.light.quality == quality || k.light.quality == Quality::Full);
            if exact {
                stats
                    .caches
                    .push((Cache::ScatteredProfile, CacheEvent::Hit));
                return p.clone();
            }
            if quality == Quality::Preview
                && k.light.same_light(&key.light)
                && k.integrator == key.integrator
            {
                stats
                    .caches
                    .push((Cache::ScatteredProfile, CacheEvent::Drifted));
                return p.clone();
            }
        }
        let p = measure();
        stats
            .caches
            .push((Cache::ScatteredProfile, CacheEvent::Rebuilt));
        self.horizon.profile = Some((key, p.clone()));
        p
    }

    /// The cloud medium at the scene's time (rebuilt when the cloud shape or the time change).
    fn medium(
        &mut self,
        scene: &Scene,
        textures: Option<Arc<CloudTextures>>,
        grid: Option<Arc<VolGrid>>,
        stats: &mut FrameStats,
    ) -> Arc<CloudMedium> {
        let mut key = MediumKey::new(&scene.clouds, scene.render.time, scene.render.skip_empty);
        key.grid = grid.as_ref().map(|g| Arc::as_ptr(g) as usize);
        if let Some((k, m)) = &self.medium
            && *k == key
        {
            stats.caches.push((Cache::CloudMedium, CacheEvent::Hit));
            return m.clone();
        }
        let m = match grid {
            Some(g) => CloudMedium::from_grid(g),
            None => CloudMedium::new(&scene.clouds, scene.render.time, textures),
        };
        let m = Arc::new(m.with_skipping(scene.render.skip_empty));
        self.medium = Some((key, m.clone()));
        stats.caches.push((Cache::CloudMedium, CacheEvent::Rebuilt));
        m
    }

    /// The light scattered at least once (rebuilt when the medium, the sun, the albedo, g or
    /// the photon count change; a camera move reuses it, a full-quality grid serves previews,
    /// and a preview of clouds that only drifted shifts the last grid with the wind).
    #[allow(clippy::too_many_arguments)]
    fn scattered_light(
        &mut self,
        scene: &Scene,
        medium: &CloudMedium,
        sun: Option<&SunDepthGrid>,
        to_sun: Vec3,
        ambient: Vec3,
        quality: Quality,
        stats: &mut FrameStats,
    ) -> Arc<ScatteredLight> {
        let photons = scene.clouds.multiscatter_photons;
        // Skylight is traced when the clouds get sky light at all, with half as many photons.
        let sky = ambient.max_element() > 0.0;
        let sky_photons = |n: u32| if sky { n / 2 } else { 0 };
        let resolution = match quality {
            Quality::Full => ScatteredLightResolution::for_box(
                medium.bounds.size(),
                SCATTERED_CELL_M,
                4,
                photons,
                sky_photons(photons),
            ),
            Quality::Preview => ScatteredLightResolution::for_box(
                medium.bounds.size(),
                SCATTERED_CELL_M * 2.0,
                2,
                (photons / 8).max(1),
                sky_photons((photons / 8).max(1)),
            ),
        };
        let key = ScatteredKey {
            medium: MediumKey::new(&scene.clouds, scene.render.time, scene.render.skip_empty),
            to_sun: to_sun.to_array().map(f32::to_bits),
            albedo_g: [
                scene.clouds.albedo.to_bits(),
                scene.clouds.phase_g.to_bits(),
            ],
            photons,
            sky,
            quality,
        };
        if let Some((k, l)) = &self.scattered
            && k.medium == key.medium
            && k.same_light(&key)
            && (k.quality == quality || k.quality == Quality::Full)
        {
            stats.caches.push((Cache::ScatteredLight, CacheEvent::Hit));
            return l.clone();
        }
        if quality == Quality::Preview
            && let Some((k, l)) = &self.scattered
            && k.same_light(&key)
            && let Some(drift) = k.medium.drift_to(&key.medium)
        {
            let cell = l.cell_size();
            if drift.x.abs() <= PREVIEW_MAX_DRIFT_CELLS * cell.x
                && drift.z.abs() <= PREVIEW_MAX_DRIFT_CELLS * cell.z
            {
                stats
                    .caches
                    .push((Cache::ScatteredLight, CacheEvent::Drifted));
                return Arc::new(l.drifted(drift));
            }
        }
        let l = Arc::new(ScatteredLight::trace(
            medium,
            to_sun,
            scene.clouds.albedo as f32,
            scene.clouds.phase_g as f32,
            sun,
            // Where the wind has carried the clouds: the photons start, and deposit, at the same
            // places relative to them at any moment.
            medium.wind_phase_m(),
            resolution,
        ));
        stats.multiscatter_photons += l.photons;
        stats.passes_run.push(Pass::ScatteredLight);
        stats
            .caches
            .push((Cache::ScatteredLight, CacheEvent::Rebuilt));
        self.scattered = Some((key, l.clone()));
        l
    }

    /// The τ_sun grid (rebuilt when the medium, the sun or the quality change; a camera move
    /// reuses it).
    fn sun_grid(
        &mut self,
        scene: &Scene,
        medium: &CloudMedium,
        to_sun: Vec3,
        quality: Quality,
        stats: &mut FrameStats,
    ) -> Arc<SunDepthGrid> {
        let columns = SunDepthGrid::columns_for(scene.render.light_steps);
        let key = SunGridKey {
            medium: MediumKey::new(&scene.clouds, scene.render.time, scene.render.skip_empty),
            to_sun: to_sun.to_array().map(f32::to_bits),
            quality,
            columns,
        };
        // A full-quality grid of the same medium, sun and resolution also serves a preview.
        if let Some((k, g)) = &self.sun_grid
            && k.medium == key.medium
            && k.to_sun == key.to_sun
            && k.columns == key.columns
            && (k.quality == quality || k.quality == Quality::Full)
        {
            stats.caches.push((Cache::SunDepthGrid, CacheEvent::Hit));
            return g.clone();
        }
        // A preview at a later moment of clouds that only drift reuses the grid, shifted by
        // the wind's displacement, while that stays under `PREVIEW_MAX_DRIFT_CELLS` cells.
        if quality == Quality::Preview
            && let Some((k, g)) = &self.sun_grid
            && k.to_sun == key.to_sun
            && k.columns == key.columns
            && let Some(drift) = k.medium.drift_to(&key.medium)
        {
            let cell = g.cell_size();
            if drift.x.abs() <= PREVIEW_MAX_DRIFT_CELLS * cell.x
                && drift.z.abs() <= PREVIEW_MAX_DRIFT_CELLS * cell.z
            {
                stats
                    .caches
                    .push((Cache::SunDepthGrid, CacheEvent::Drifted));
                stats.passes_skipped.push(Skip::SunGridDrifted);
                return Arc::new(g.drifted(drift));
            }
        }
        let columns = match quality {
            Quality::Full => columns,
            Quality::Preview => columns.min(SunDepthGrid::PREVIEW_CELLS_XZ),
        };
        let g = Arc::new(SunDepthGrid::build_sun_aligned(
            medium,
            to_sun,
            columns,
            SunDepthGrid::layers_for_sun(medium.bounds.size().y, to_sun),
        ));
        stats.light_samples += g.samples;
        stats.passes_run.push(Pass::SunDepthGrid);
        stats
            .caches
            .push((Cache::SunDepthGrid, CacheEvent::Rebuilt));
        self.sun_grid = Some((key, g.clone()));
        g
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{PREVIEW_SCALE, preview_scene};

    /// The width of the first (finest) far sun-depth grid's columns the manager holds.
    fn far_column_m(r: &RenderManager) -> f32 {
        let (_, grids) = r.horizon.sun.as_ref().expect("far sun-depth grids");
        grids[0].0.cell_size().x
    }

    /// Previews that follow a moving sun build the far layer's sun grids coarser; previews
    /// of a still sun keep theirs, and the still frame builds them at full resolution.
    #[test]
    fn a_dragged_sun_builds_coarser_far_grids_in_previews() {
        let mut scene = Scene::bundled_default();
        scene.render.width = 264;
        scene.render.height = 225;
        let preview = |s: &Scene| preview_scene(s, PREVIEW_SCALE);
        let mut r = RenderManager::new();
        r.render_with(&preview(&scene), Quality::Preview);
        let first = far_column_m(&r);
        scene.sun.zenith_deg += 1.0;
        r.render_with(&preview(&scene), Quality::Preview);
        let dragged = far_column_m(&r);
        let ratio = FAR_SUN_MOVING_DIVISOR as f32 / 2.0;
        assert!(
            (dragged / first - ratio).abs() < 0.05 * ratio,
            "{first} {dragged}"
        );
        // The same sun again: the grids serve as they are.
        r.render_with(&preview(&scene), Quality::Preview);
        assert_eq!(far_column_m(&r), dragged);
        r.render(&scene);
        let still = far_column_m(&r);
        let full = FAR_SUN_MOVING_DIVISOR as f32;
        assert!(
            (dragged / still - full).abs() < 0.05 * full,
            "{still} {dragged}"
        );
    }
}
