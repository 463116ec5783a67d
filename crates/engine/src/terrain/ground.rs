//! The ground's height as one function of (x, z): the terrain is the same surface whatever
//! draws it — the patch lattice, a level of the horizon's clipmap, or a probe — and at any
//! distance.

use std::sync::Arc;

use noise::{Fbm, MultiFractal, NoiseFn, Perlin};

use super::Heightmap;
use crate::scene::Terrain;

/// A scene's ground: `terrain.relief · (fbm + 1) / 2` of the Perlin fBm, or the heights of
/// `terrain.heightmap`, raised to `terrain.sea_level_m` under `terrain.water`, and bent by
/// the planet's curvature where asked ([`Ground::surface_y`]).
#[derive(Clone)]
pub struct Ground {
    fbm: Fbm<Perlin>,
    relief: f64,
    map: Option<Arc<Heightmap>>,
    map_extent_m: f64,
    map_scale: f64,
    /// `terrain.sea_level_m` under `terrain.water`.
    sea_level_m: Option<f64>,
    /// The planet's radius (m); 0 = flat.
    planet_radius_m: f64,
}

impl Ground {
    /// The ground of a scene's `[terrain]` table, with `map` the file of `terrain.heightmap`
    /// ([`super::load_heightmap`]) when given. Flat: [`Ground::bent`] adds the curvature.
    pub fn new(t: &Terrain, map: Option<Arc<Heightmap>>) -> Ground {
        let fbm: Fbm<Perlin> = Fbm::new(t.seed)
            .set_octaves(t.octaves as usize)
            .set_frequency(t.frequency)
            .set_persistence(0.5)
            .set_lacunarity(2.0);
        let map_extent_m = if t.heightmap_extent_m > 0.0 {
            t.heightmap_extent_m
        } else {
            t.extent
        };
        let map_scale = map
            .as_ref()
            .map_or(1.0, |m| m.scale(t.height_scale_m, t.relief));
        Ground {
            fbm,
            relief: t.relief,
            map,
            map_extent_m,
            map_scale,
            sea_level_m: t.water.then_some(t.sea_level_m),
            planet_radius_m: 0.0,
        }
    }

    /// The same ground on a planet of `radius_m` (0 = flat).
    pub fn bent(mut self, radius_m: f64) -> Ground {
        self.planet_radius_m = radius_m.max(0.0);
        self
    }

    /// The planet's radius the surface bends with (m); 0 = flat.
    pub fn planet_radius_m(&self) -> f64 {
        self.planet_radius_m
    }

    /// The ground's height above the sea-level plane at `(x, z)` (m): the noise or the map,
    /// and the water's surface where that lies higher. The materials read this height.
    pub fn height_m(&self, x: f64, z: f64) -> f64 {
        let ground = match &self.map {
            Some(m) => m.height_at(x, z, self.map_extent_m, self.map_scale),
            None => {
                let v = self.fbm.get([x, z]).clamp(-1.0, 1.0);
                self.relief * 0.5 * (v + 1.0)
            }
        };
        match self.sea_level_m {
            Some(sea) => ground.max(sea),
            None => ground,
        }
    }

    /// An upper bound of [`Ground::height_m`] anywhere (m): the relief of the noise, the
    /// highest sample of a map, or the water's surface where higher.
    pub fn max_height_m(&self) -> f64 {
        let ground = match &self.map {
            Some(m) => {
                m.samples.iter().fold(f64::MIN, |a, &v| a.max(f64::from(v))) * self.map_scale
            }
            None => self.relief,
        };
        ground.max(self.sea_level_m.unwrap_or(f64::MIN))
    }

    /// A lower bound of [`Ground::height_m`] anywhere (m).
    pub fn min_height_m(&self) -> f64 {
        let ground = match &self.map {
            Some(m) => {
                m.samples.iter().fold(f64::MAX, |a, &v| a.min(f64::from(v))) * self.map_scale
            }
            None => 0.0,
        };
        ground.max(self.sea_level_m.unwrap_or(f64::MIN))
    }

    /// The world `y` of the surface at `(x, z)`: [`Ground::height_m`] less the curvature's
    /// [`curvature_drop_m`].
    pub fn surface_y(&self, x: f64, z: f64) -> f64 {
        self.height_m(x, z) - curvature_drop_m(x, z, self.planet_radius_m)
    }
}

/// How far a sphere of `radius_m` tangent to the plane y = 0 at the origin lies below that
/// plane at horizontal `(x, z)` (m): `R − √(R² − r²)`, and `R` beyond a quarter turn; 0 for a
/// flat world (`radius_m = 0`).
pub fn curvature_drop_m(x: f64, z: f64, radius_m: f64) -> f64 {
    if radius_m <= 0.0 {
        return 0.0;
    }
    let r2 = x * x + z * z;
    let r2_planet = radius_m * radius_m;
    if r2 >= r2_planet {
        return radius_m;
    }
    // R − √(R² − r²) = r² / (R + √(R² − r²)): no cancellation for r ≪ R.
    r2 / (radius_m + (r2_planet - r2).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    #[test]
    fn curvature_drop_is_the_sphere_below_its_tangent_plane() {
        let r = 6_371_000.0;
        assert_eq!(curvature_drop_m(0.0, 0.0, r), 0.0);
        assert_eq!(curvature_drop_m(1.0e5, 0.0, 0.0), 0.0);
        // 100 km: r²/2R = 784.8 m (the sphere is a hair lower).
        let d = curvature_drop_m(6.0e4, 8.0e4, r);
        let exact = r - (r * r - 1.0e10).sqrt();
        assert!(
            (d - exact).abs() < 1e-6 && (d - 1.0e10 / (2.0 * r)).abs() < 0.1,
            "{d}"
        );
        // Symmetric about the tangent point.
        assert_eq!(curvature_drop_m(-6.0e4, 8.0e4, r), d);
        assert_eq!(curvature_drop_m(10.0, 20.0, 5.0), 5.0);
    }

    #[test]
    fn flat_ground_is_the_patch_meshes_heights() {
        let t = Scene::default().terrain;
        let g = Ground::new(&t, None);
        assert_eq!(g.planet_radius_m(), 0.0);
        let mut small = t.clone();
        small.resolution = 8;
        let m = super::super::Mesh::terrain(&small, None);
        for p in &m.positions {
            let h = g.height_m(f64::from(p.x), f64::from(p.z));
            assert!((h as f32 - p.y).abs() < 1e-3, "{p} vs {h}");
        }
        let bent = g.clone().bent(6_371_000.0);
        assert_eq!(bent.surface_y(0.0, 0.0), g.surface_y(0.0, 0.0));
        let (x, z) = (30_000.0, -40_000.0);
        let drop = g.surface_y(x, z) - bent.surface_y(x, z);
        assert!((drop - curvature_drop_m(x, z, 6_371_000.0)).abs() < 1e-9);
    }
}
