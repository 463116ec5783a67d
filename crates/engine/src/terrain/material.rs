//! The ground's materials: grass, rock on steep slopes, snow above a snow line and water below
//! a sea level, picked from a point's height and its surface normal alone.
//!
//! Every consumer of the terrain's colour — the Gouraud vertex colours, the path tracer's
//! ground hits, the error estimate's probes and the exported mesh — asks [`Materials::albedo`],
//! so the four agree. The weights are smooth functions of height and slope (smoothsteps over
//! bands a few degrees or tens of metres wide), so the colour has no edge that depends on the
//! mesh's resolution, and it holds without a texture at every distance.

use glam::Vec3;

use crate::scene::Terrain;

/// Half the width of the slope band over which grass turns to rock (°).
pub const ROCK_BAND_DEG: f32 = 4.0;
/// Half the height of the band over which the ground whitens at the snow line (m).
pub const SNOW_BAND_M: f32 = 40.0;
/// Slope beyond which snow no longer lies (it slides off): it blends out over
/// ± [`ROCK_BAND_DEG`] around this angle (°).
pub const SNOW_HOLD_SLOPE_DEG: f32 = 45.0;

/// Heights this close above the sea level still count as water: a ray's hit point on the flat
/// water surface carries the rounding of its origin and direction (millimetres at 20 km).
pub const WATER_TOLERANCE_M: f32 = 0.05;

/// The terrain's materials of one scene, as diffuse reflectances (albedo, linear RGB).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Materials {
    /// Gentle slopes below the snow line: `terrain.diffuse × terrain.color`.
    pub grass: Vec3,
    /// Steep slopes: `terrain.diffuse × terrain.rock_color`.
    pub rock: Vec3,
    /// Above the snow line: `terrain.diffuse × terrain.snow_color`.
    pub snow: Vec3,
    /// At and below the sea level (with `terrain.water`): `terrain.diffuse ×
    /// terrain.water_color`.
    pub water: Vec3,
    /// `terrain.rock_slope_deg`.
    pub rock_slope_deg: f32,
    /// `terrain.snow_line_m`.
    pub snow_line_m: f32,
    /// `terrain.sea_level_m` with `terrain.water`, else −∞ (no water).
    pub sea_level_m: f32,
    /// The planet the drawn surface bends with (`terrain.planet_radius_m` under
    /// `terrain.lod`, else 0 = flat): [`Materials::albedo_at`] reads heights above it.
    pub planet_radius_m: f64,
}

impl Materials {
    /// The materials of a scene's `[terrain]` table.
    pub fn of(t: &Terrain) -> Materials {
        let albedo = |c: [f64; 3]| Vec3::from_array(c.map(|v| (v * t.diffuse) as f32));
        Materials {
            grass: albedo(t.color),
            rock: albedo(t.rock_color),
            snow: albedo(t.snow_color),
            water: albedo(t.water_color),
            rock_slope_deg: t.rock_slope_deg as f32,
            snow_line_m: t.snow_line_m as f32,
            sea_level_m: if t.water {
                t.sea_level_m as f32
            } else {
                f32::NEG_INFINITY
            },
            planet_radius_m: if t.lod { t.planet_radius_m } else { 0.0 },
        }
    }

    /// The materials of the `terrain.extent` patch (the `path` integrator's ground and
    /// `export-terrain`'s mesh), which is flat whatever `terrain.lod` says.
    pub fn of_patch(t: &Terrain) -> Materials {
        Materials {
            planet_radius_m: 0.0,
            ..Materials::of(t)
        }
    }

    /// [`Materials::albedo`] at a point of the drawn surface (world, m): its height is
    /// measured from the planet's surface, not from the plane the curvature bends away from.
    pub fn albedo_at(&self, p: Vec3, normal: Vec3) -> Vec3 {
        let drop =
            super::ground::curvature_drop_m(f64::from(p.x), f64::from(p.z), self.planet_radius_m);
        self.albedo((f64::from(p.y) + drop) as f32, normal)
    }

    /// The diffuse reflectance of the ground at height `height_m` (world y) whose unit surface
    /// normal is `normal`: water at or below the sea level (the mesh is flat there), else
    /// grass turning to rock where the slope passes `rock_slope_deg`, under snow above the
    /// snow line where the slope is gentle enough to hold it.
    pub fn albedo(&self, height_m: f32, normal: Vec3) -> Vec3 {
        if height_m <= self.sea_level_m + WATER_TOLERANCE_M {
            return self.water;
        }
        let slope_deg = normal.y.clamp(-1.0, 1.0).acos().to_degrees();
        let rock = smoothstep(
            self.rock_slope_deg - ROCK_BAND_DEG,
            self.rock_slope_deg + ROCK_BAND_DEG,
            slope_deg,
        );
        let ground = self.grass.lerp(self.rock, rock);
        let snow = smoothstep(
            self.snow_line_m - SNOW_BAND_M,
            self.snow_line_m + SNOW_BAND_M,
            height_m,
        ) * (1.0
            - smoothstep(
                SNOW_HOLD_SLOPE_DEG - ROCK_BAND_DEG,
                SNOW_HOLD_SLOPE_DEG + ROCK_BAND_DEG,
                slope_deg,
            ));
        ground.lerp(self.snow, snow)
    }

    /// The albedo of every vertex of a mesh.
    pub fn vertex_albedos(&self, positions: &[Vec3], normals: &[Vec3]) -> Vec<Vec3> {
        positions
            .iter()
            .zip(normals)
            .map(|(p, n)| self.albedo_at(*p, *n))
            .collect()
    }
}

/// 0 below `lo`, 1 above `hi`, the cubic Hermite ramp between (a step where `lo ≥ hi`).
fn smoothstep(lo: f32, hi: f32, x: f32) -> f32 {
    if hi <= lo {
        return if x >= hi { 1.0 } else { 0.0 };
    }
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    fn materials() -> Materials {
        let mut t = Scene::default().terrain;
        t.snow_line_m = 1000.0;
        t.water = true;
        t.sea_level_m = 50.0;
        Materials::of(&t)
    }

    /// A unit normal `deg` degrees from the vertical.
    fn slope(deg: f32) -> Vec3 {
        let a = deg.to_radians();
        Vec3::new(a.sin(), a.cos(), 0.0)
    }

    #[test]
    fn each_material_holds_where_it_belongs() {
        let m = materials();
        let d = Scene::default().terrain.diffuse as f32;
        assert!((m.grass - Vec3::new(0.42, 0.62, 0.24) * d).length() < 1e-6);
        // Flat ground between sea and snow: grass; steep: rock; high and gentle: snow; at
        // and below the sea level: water, whatever the normal.
        assert_eq!(m.albedo(300.0, Vec3::Y), m.grass);
        assert_eq!(m.albedo(300.0, slope(m.rock_slope_deg + 5.0)), m.rock);
        assert_eq!(m.albedo(1100.0, Vec3::Y), m.snow);
        assert_eq!(m.albedo(1100.0, slope(60.0)), m.rock);
        assert_eq!(m.albedo(50.0, Vec3::Y), m.water);
        assert_eq!(m.albedo(-20.0, slope(30.0)), m.water);
        // Without `terrain.water` there is none, at any height.
        let mut dry = Scene::default().terrain;
        dry.sea_level_m = 50.0;
        let dry = Materials::of(&dry);
        assert_eq!(dry.albedo(-20.0, Vec3::Y), dry.grass);
    }

    #[test]
    fn materials_blend_continuously_and_monotonically() {
        let m = materials();
        // Across the rock band the albedo moves steadily from grass to rock, with no jump.
        let mut last = m.albedo(300.0, Vec3::Y);
        for k in 1..=400 {
            let a = m.albedo(300.0, slope(k as f32 * 0.1));
            assert!((a - last).length() < 0.01, "jump at {}°", k as f32 * 0.1);
            let (to_rock, was) = ((a - m.rock).length(), (last - m.rock).length());
            assert!(
                to_rock <= was + 1e-6,
                "away from rock at {}°",
                k as f32 * 0.1
            );
            last = a;
        }
        assert_eq!(last, m.rock);
        // Through the snow band, likewise.
        let mut last = m.albedo(900.0, Vec3::Y);
        for k in 1..=200 {
            let a = m.albedo(900.0 + k as f32, Vec3::Y);
            assert!((a - last).length() < 0.01, "jump at {} m", 900 + k);
            last = a;
        }
        assert_eq!(last, m.snow);
    }

    /// The default scene's rolling hills are grass; the alpine preset's vertices hold every
    /// material, grass the most.
    #[test]
    fn the_presets_hold_the_materials_their_relief_calls_for() {
        let share = |t: &Terrain| {
            let mesh = super::super::Mesh::terrain(t, None);
            let m = Materials::of_patch(t);
            let mut counts = [0usize; 4];
            for a in m.vertex_albedos(&mesh.positions, &mesh.normals) {
                let d = [m.grass, m.rock, m.snow, m.water].map(|c| (a - c).length());
                let nearest = (0..4).min_by(|&i, &j| d[i].total_cmp(&d[j])).unwrap_or(0);
                counts[nearest] += 1;
            }
            counts.map(|c| c as f64 / mesh.positions.len() as f64)
        };
        assert_eq!(share(&Scene::default().terrain), [1.0, 0.0, 0.0, 0.0]);
        let alpine = crate::scene::PRESETS
            .iter()
            .find(|p| p.1.contains("[terrain]") && p.0.starts_with("Alpine"))
            .map(|p| crate::scene::parse_scene(p.1, p.0).expect("the preset parses"))
            .expect("an alpine preset");
        let [grass, rock, snow, water] = share(&alpine.terrain);
        assert!(grass > 0.4, "grass {grass}");
        for (name, s) in [("rock", rock), ("snow", snow), ("water", water)] {
            assert!((0.01..0.4).contains(&s), "{name} {s}");
        }
    }

    #[test]
    fn smoothstep_ends_and_middle() {
        assert_eq!(smoothstep(0.0, 2.0, -1.0), 0.0);
        assert_eq!(smoothstep(0.0, 2.0, 3.0), 1.0);
        assert_eq!(smoothstep(0.0, 2.0, 1.0), 0.5);
        assert_eq!(smoothstep(1.0, 1.0, 1.0), 1.0);
        assert_eq!(smoothstep(1.0, 1.0, 0.5), 0.0);
    }
}
