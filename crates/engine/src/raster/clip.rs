//! Clipping in clip space: triangles against the near plane and a guard band
//! (Sutherland–Hodgman, with edge intersections in a canonical order so shared edges stay
//! crack-free), and the real frustum planes for trivial rejection.

use glam::Vec3;

use super::{GUARD, NEAR_M};

/// A vertex in clip space with its weights over the mesh triangle's three vertices (a unit
/// vector for a mesh vertex; clipping makes new vertices on the triangle's edges).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct ClipVertex {
    pub(super) clip: Vec3,
    pub(super) bary: Vec3,
}

impl ClipVertex {
    fn lerp(self, other: ClipVertex, t: f32) -> ClipVertex {
        ClipVertex {
            clip: self.clip + (other.clip - self.clip) * t,
            bary: self.bary + (other.bary - self.bary) * t,
        }
    }
}

/// Plane `a·x + b·y + c·w ≥ 0` in clip space.
#[derive(Clone, Copy)]
pub(super) struct Plane(f32, f32, f32, f32);

impl Plane {
    pub(super) fn dist(&self, v: Vec3) -> f32 {
        self.0 * v.x + self.1 * v.y + self.2 * v.z + self.3
    }
}

pub(super) const CLIP_PLANES: [Plane; 5] = [
    Plane(0.0, 0.0, 1.0, -NEAR_M), // w ≥ near
    Plane(-1.0, 0.0, GUARD, 0.0),  // x ≤ G w
    Plane(1.0, 0.0, GUARD, 0.0),   // x ≥ −G w
    Plane(0.0, -1.0, GUARD, 0.0),  // y ≤ G w
    Plane(0.0, 1.0, GUARD, 0.0),   // y ≥ −G w
];

/// Real frustum planes, for trivial rejection (all three vertices outside one plane).
pub(super) const FRUSTUM: [Plane; 5] = [
    Plane(0.0, 0.0, 1.0, -NEAR_M),
    Plane(-1.0, 0.0, 1.0, 0.0),
    Plane(1.0, 0.0, 1.0, 0.0),
    Plane(0.0, -1.0, 1.0, 0.0),
    Plane(0.0, 1.0, 1.0, 0.0),
];

/// A convex polygon of at most [`Polygon::CAPACITY`] vertices, on the stack.
#[derive(Clone, Copy)]
pub(super) struct Polygon {
    v: [ClipVertex; Polygon::CAPACITY],
    pub(super) len: usize,
}

impl Default for Polygon {
    fn default() -> Self {
        let zero = ClipVertex {
            clip: Vec3::ZERO,
            bary: Vec3::ZERO,
        };
        Polygon {
            v: [zero; Polygon::CAPACITY],
            len: 0,
        }
    }
}

impl Polygon {
    /// A triangle clipped by `n` planes has at most `3 + n` vertices; twice that leaves room
    /// for rounding that makes a clipped polygon slightly non-convex.
    pub(super) const CAPACITY: usize = 2 * (3 + CLIP_PLANES.len());

    pub(super) fn from_triangle(tri: [ClipVertex; 3]) -> Polygon {
        let mut p = Polygon::default();
        p.v[..3].copy_from_slice(&tri);
        p.len = 3;
        p
    }

    pub(super) fn as_slice(&self) -> &[ClipVertex] {
        &self.v[..self.len]
    }

    /// Drops the vertex when full (only a degenerate sliver could get there).
    fn push(&mut self, v: ClipVertex) {
        if let Some(slot) = self.v.get_mut(self.len) {
            *slot = v;
            self.len += 1;
        }
    }
}

/// Sutherland–Hodgman clipping of a convex polygon against one plane. The intersection of an
/// edge is computed from its endpoints in a canonical order, so an edge shared by two
/// triangles is clipped to bit-identical points (no cracks along clipped edges).
pub(super) fn clip_polygon(input: &[ClipVertex], plane: Plane, out: &mut Polygon) {
    out.len = 0;
    for k in 0..input.len() {
        let a = input[k];
        let b = input[(k + 1) % input.len()];
        let (da, db) = (plane.dist(a.clip), plane.dist(b.clip));
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let canonical = (a.clip.x, a.clip.y, a.clip.z) < (b.clip.x, b.clip.y, b.clip.z);
            let (p, q, dp, dq) = if canonical {
                (a, b, da, db)
            } else {
                (b, a, db, da)
            };
            out.push(p.lerp(q, dp / (dp - dq)));
        }
    }
}

/// Whether a clip-space vertex lies inside every clipping plane (its triangles need no
/// clipping if all three do).
pub(super) fn inside_clip_planes(v: &ClipVertex) -> bool {
    CLIP_PLANES.iter().all(|p| p.dist(v.clip) >= 0.0)
}
