//! Closest-hit ray casting: padded-box BVH traversal and the watertight ray/triangle test of
//! Woop, Benthin & Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1), 2013.

use glam::{Vec3, Vec3A};

use super::{PartGeometry, SceneGeometry};

/// The first surface a ray meets. `part == -1` (and `t == inf`) on a miss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    pub t: f32,
    pub part: i32,
    pub triangle: i32,
    pub point: Vec3,
}

impl RayHit {
    pub const MISS: RayHit = RayHit {
        t: f32::INFINITY,
        part: -1,
        triangle: -1,
        point: Vec3::splat(f32::NAN),
    };
}

/// Per-ray constants of the watertight test: the dominant axis and the shear.
struct Sheared {
    o: Vec3A,
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f32,
    sy: f32,
    sz: f32,
}

impl Sheared {
    fn new(o: Vec3, d: Vec3) -> Self {
        let a = d.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        // Keep the winding of the triangle after the permutation.
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Sheared {
            o: o.into(),
            kx,
            ky,
            kz,
            sx: d[kx] / d[kz],
            sy: d[ky] / d[kz],
            sz: 1.0 / d[kz],
        }
    }

    /// `(t, U, V, W, det)` or `None`. U, V, W are the edge functions of BC, CA, AB; a ray
    /// through an edge gives the same value (up to sign) in both triangles, so it cannot slip.
    #[inline]
    fn intersect(&self, tri: &[Vec3A]) -> Option<(f32, f32, f32, f32, f32)> {
        // Arrays, not Vec3: indexing a Vec3 by a runtime axis is a branch, an array a load.
        let (a, b, c) = (
            (tri[0] - self.o).to_array(),
            (tri[1] - self.o).to_array(),
            (tri[2] - self.o).to_array(),
        );
        let (kx, ky, kz) = (self.kx, self.ky, self.kz);
        let ax = a[kx] - self.sx * a[kz];
        let ay = a[ky] - self.sy * a[kz];
        let bx = b[kx] - self.sx * b[kz];
        let by = b[ky] - self.sy * b[kz];
        let cx = c[kx] - self.sx * c[kz];
        let cy = c[ky] - self.sy * c[kz];
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        // Exactly on an edge in single precision: decide in double, as the paper does.
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let (ax, ay, bx, by, cx, cy) = (
                ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
            );
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let az = self.sz * a[kz];
        let bz = self.sz * b[kz];
        let cz = self.sz * c[kz];
        let t = (u * az + v * bz + w * cz) / det;
        Some((t, u, v, w, det))
    }
}

/// Error bound of the slab test (Ize, "Robust BVH Ray Traversal", JCGT 2013): 1 + 2γ₃.
const SLAB_GROW: f32 = 1.0 + 2.0 * (3.0 * f32::EPSILON * 0.5) / (1.0 - 3.0 * f32::EPSILON * 0.5);

#[inline]
fn slab(min: Vec3A, max: Vec3A, o: Vec3A, inv: Vec3A, tmax: f32) -> Option<f32> {
    let t1 = (min - o) * inv;
    let t2 = (max - o) * inv;
    // A NaN (0·inf) only arises for a ray lying in a padded face plane: nothing inside the box
    // can be hit from there, so whatever the SSE min/max make of it is correct.
    let near = t1.min(t2).max_element().max(0.0);
    let far = t1.max(t2).min_element() * SLAB_GROW;
    (near <= far.min(tmax)).then_some(near)
}

/// Closest hit in one part with `t <= best.t` (ties keep the lower triangle index).
fn cast_part(g: &PartGeometry, pi: i32, s: &Sheared, o: Vec3A, inv: Vec3A, best: &mut RayHit) {
    let mut stack: [u32; 128] = [0; 128];
    let mut sp = 0usize;
    if slab(g.nodes[0].min, g.nodes[0].max, o, inv, best.t).is_none() {
        return;
    }
    stack[sp] = 0;
    sp += 1;
    while sp > 0 {
        sp -= 1;
        let node = g.nodes[stack[sp] as usize];
        if node.count > 0 {
            for k in node.first..node.first + node.count {
                let k = k as usize;
                let Some((t, u, v, w, det)) = s.intersect(&g.tris[3 * k..3 * k + 3]) else {
                    continue;
                };
                let face = g.order[k] as i32;
                let better = t < best.t || (t == best.t && best.part == pi && face < best.triangle);
                if t >= 0.0 && better {
                    let tri = &g.tris[3 * k..3 * k + 3];
                    let inv_det = 1.0 / det;
                    best.t = t;
                    best.part = pi;
                    best.triangle = face;
                    // Barycentric point: on the triangle's plane, unlike o + t·d.
                    best.point =
                        ((u * inv_det) * tri[0] + (v * inv_det) * tri[1] + (w * inv_det) * tri[2])
                            .into();
                }
            }
            continue;
        }
        let (l, r) = (node.first as usize, node.first as usize + 1);
        let tl = slab(g.nodes[l].min, g.nodes[l].max, o, inv, best.t);
        let tr = slab(g.nodes[r].min, g.nodes[r].max, o, inv, best.t);
        // Push the far child first so that the near one is popped next.
        let mut push = |i: usize| {
            if sp < stack.len() {
                stack[sp] = i as u32;
                sp += 1;
            }
        };
        match (tl, tr) {
            (Some(a), Some(b)) => {
                if a <= b {
                    push(r);
                    push(l);
                } else {
                    push(l);
                    push(r);
                }
            }
            (Some(_), None) => push(l),
            (None, Some(_)) => push(r),
            (None, None) => {}
        }
    }
}

pub(super) fn cast(scene: &SceneGeometry, o: Vec3, d: Vec3, max_distance: f32) -> RayHit {
    let len = d.length();
    if !(o.is_finite() && d.is_finite()) || len == 0.0 || !len.is_finite() {
        return RayHit::MISS;
    }
    let d = d / len;
    let s = Sheared::new(o, d);
    let inv = Vec3A::from(d).recip();
    let o = Vec3A::from(o);
    let mut best = RayHit::MISS;
    best.t = max_distance;
    for (pi, g) in scene.parts.iter().enumerate() {
        cast_part(g, pi as i32, &s, o, inv, &mut best);
    }
    if best.part < 0 {
        RayHit::MISS
    } else {
        best
    }
}

#[cfg(test)]
mod tests {
    use super::super::mesh::tests::cube;
    use super::*;

    fn cube_scene() -> SceneGeometry {
        let (v, f) = cube();
        SceneGeometry::new(vec![("cube".into(), v, f)]).unwrap()
    }

    #[test]
    fn hits_the_near_face() {
        let s = cube_scene();
        let h = &s
            .raycast(
                &[Vec3::new(0.3, 0.4, -2.0)],
                &[Vec3::Z * 3.0],
                f32::INFINITY,
            )
            .unwrap()[0];
        assert_eq!(h.part, 0);
        assert!((h.t - 2.0).abs() < 1e-6);
        assert!(h.point.abs_diff_eq(Vec3::new(0.3, 0.4, 0.0), 1e-6));
        assert!(h.triangle == 0 || h.triangle == 1);
        // Inside: the far face.
        let h = &s
            .raycast(&[Vec3::splat(0.5)], &[Vec3::Y], f32::INFINITY)
            .unwrap()[0];
        assert!((h.t - 0.5).abs() < 1e-6 && (h.triangle == 6 || h.triangle == 7));
    }

    #[test]
    fn max_distance_and_degenerate_rays_miss() {
        let s = cube_scene();
        let o = [Vec3::new(0.3, 0.4, -2.0); 3];
        let d = [Vec3::Z, Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 1.0)];
        let h = s.raycast(&o, &d, 1.5).unwrap();
        assert!(h.iter().all(|h| h.part == -1 && h.t.is_infinite()));
        assert!(s.raycast(&o, &d[..1], 1.0).is_err());
    }

    #[test]
    fn edges_and_vertices_never_slip() {
        // Rays from inside the closed cube aimed exactly at points of every edge (the quad
        // diagonals and the cube edges) and at every corner: each must hit.
        let s = cube_scene();
        let mut o = Vec::new();
        let mut d = Vec::new();
        let (v, f) = cube();
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        for tri in &f {
            for k in 0..3 {
                let (a, b) = (v[tri[k] as usize], v[tri[(k + 1) % 3] as usize]);
                for i in 0..50 {
                    let target = a.lerp(b, i as f32 / 49.0);
                    let origin = Vec3::splat(0.5) + Vec3::new(rnd(), rnd(), rnd()) * 0.49;
                    o.push(origin);
                    d.push(target - origin);
                }
            }
        }
        let hits = s.raycast(&o, &d, f32::INFINITY).unwrap();
        let misses = hits.iter().filter(|h| h.part < 0).count();
        assert_eq!(misses, 0);
    }
}
