//! Closest-hit ray casting: padded-box BVH traversal and the watertight ray/triangle test of
//! Woop, Benthin & Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1), 2013.

use glam::{Vec3, Vec3A, Vec4};

use super::wide::{Node4, RayBvh, Tri4, EMPTY};
use super::SceneGeometry;
use crate::simd::avx2_kernel;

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

/// Per-ray constants of the watertight test: the dominant axis and the shear, as scalars and
/// splat across four lanes (the packet test does exactly the scalar test's operations).
pub(super) struct Sheared {
    pub(super) kx: usize,
    pub(super) ky: usize,
    pub(super) kz: usize,
    o4: [Vec4; 3],
    pub(super) sx4: Vec4,
    pub(super) sy4: Vec4,
    pub(super) sz4: Vec4,
}

/// The watertight test's axes for direction `d`: `(kx, ky, kz)`, `kz` the dominant axis.
pub(super) fn axes(d: Vec3) -> (usize, usize, usize) {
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
    (kx, ky, kz)
}

impl Sheared {
    pub(super) fn new(o: Vec3, d: Vec3) -> Self {
        let (kx, ky, kz) = axes(d);
        Sheared {
            kx,
            ky,
            kz,
            o4: [Vec4::splat(o.x), Vec4::splat(o.y), Vec4::splat(o.z)],
            sx4: Vec4::splat(d[kx] / d[kz]),
            sy4: Vec4::splat(d[ky] / d[kz]),
            sz4: Vec4::splat(1.0 / d[kz]),
        }
    }

    /// The watertight test on the four triangles of `p`: `(t, U, V, W, det)` per lane and
    /// the lanes that pass (inside all three edges, `det != 0`). U, V, W are the edge
    /// functions of BC, CA, AB; a ray through an edge gives the same value (up to sign) in
    /// both triangles, so it cannot slip. Lane for lane the operations of the scalar
    /// formulation, in the same order: the same bits.
    ///
    /// The axes are compile-time constants (`KX, KY, KZ` = `self.kx, ky, kz`; one copy of
    /// the traversal per permutation), so the permuted coordinates stay in registers.
    #[inline(always)]
    fn intersect4<const KX: usize, const KY: usize, const KZ: usize>(
        &self,
        p: &Tri4,
    ) -> ([Vec4; 5], u32) {
        debug_assert_eq!((KX, KY, KZ), (self.kx, self.ky, self.kz));
        let (kx, ky, kz) = (KX, KY, KZ);
        let rel = |c: usize| {
            [
                p.v[c][0] - self.o4[0],
                p.v[c][1] - self.o4[1],
                p.v[c][2] - self.o4[2],
            ]
        };
        let (a, b, c) = (rel(0), rel(1), rel(2));
        let ax = a[kx] - self.sx4 * a[kz];
        let ay = a[ky] - self.sy4 * a[kz];
        let bx = b[kx] - self.sx4 * b[kz];
        let by = b[ky] - self.sy4 * b[kz];
        let cx = c[kx] - self.sx4 * c[kz];
        let cy = c[ky] - self.sy4 * c[kz];
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        let zero = Vec4::ZERO;
        let on_edge = (u.cmpeq(zero) | v.cmpeq(zero) | w.cmpeq(zero)).bitmask();
        if on_edge != 0 {
            // Exactly on an edge in single precision: decide in double, as the paper does.
            let (mut uu, mut vv, mut ww) = (u.to_array(), v.to_array(), w.to_array());
            let sheared = [ax, ay, bx, by, cx, cy].map(|x| x.to_array());
            for l in (0..4).filter(|l| on_edge & (1 << l) != 0) {
                [uu[l], vv[l], ww[l]] = edges_in_double(sheared.map(|x| x[l]));
            }
            (u, v, w) = (
                Vec4::from_array(uu),
                Vec4::from_array(vv),
                Vec4::from_array(ww),
            );
        }
        let neg = u.cmplt(zero) | v.cmplt(zero) | w.cmplt(zero);
        let pos = u.cmpgt(zero) | v.cmpgt(zero) | w.cmpgt(zero);
        let det = u + v + w;
        let pass = !(neg & pos).bitmask() & !det.cmpeq(zero).bitmask() & 0xf;
        if pass == 0 {
            return ([zero; 5], 0);
        }
        let az = self.sz4 * a[kz];
        let bz = self.sz4 * b[kz];
        let cz = self.sz4 * c[kz];
        let t = (u * az + v * bz + w * cz) / det;
        ([t, u, v, w, det], pass)
    }
}

/// Error bound of the slab test (Ize, "Robust BVH Ray Traversal", JCGT 2013): 1 + 2γ₃.
/// The watertight test's edge functions `(u, v, w)` of one ray and triangle in double
/// precision, from the sheared vertex coordinates `[ax, ay, bx, by, cx, cy]`: the decision
/// for a ray exactly on an edge in single precision, as the paper does. Shared by the 4-wide
/// and the 8-ray packet paths, so both decide edges alike.
#[inline]
pub(super) fn edges_in_double([ax, ay, bx, by, cx, cy]: [f32; 6]) -> [f32; 3] {
    let [ax, ay, bx, by, cx, cy] = [ax, ay, bx, by, cx, cy].map(f64::from);
    [
        (cx * by - cy * bx) as f32,
        (ax * cy - ay * cx) as f32,
        (bx * ay - by * ax) as f32,
    ]
}

pub(super) const SLAB_GROW: f32 =
    1.0 + 2.0 * (3.0 * f32::EPSILON * 0.5) / (1.0 - 3.0 * f32::EPSILON * 0.5);

#[inline]
pub(super) fn slab(min: Vec3A, max: Vec3A, o: Vec3A, inv: Vec3A, tmax: f32) -> Option<f32> {
    let t1 = (min - o) * inv;
    let t2 = (max - o) * inv;
    // A NaN (0·inf) only arises for a ray lying in a padded face plane: nothing inside the box
    // can be hit from there, so whatever the SSE min/max make of it is correct.
    let near = t1.min(t2).max_element().max(0.0);
    let far = t1.max(t2).min_element() * SLAB_GROW;
    (near <= far.min(tmax)).then_some(near)
}

/// The slab test of one ray against the four boxes of `n`: entry distances and the lanes
/// hit within `tmax`. Per lane the same arithmetic as [`slab`] (conservative the same way).
#[inline(always)]
fn slab4(n: &Node4, r: &Ray4, tmax: f32) -> (Vec4, u32) {
    let (o, inv) = (&r.o, &r.inv);
    let t1x = (n.lo[0] - o[0]) * inv[0];
    let t2x = (n.hi[0] - o[0]) * inv[0];
    let t1y = (n.lo[1] - o[1]) * inv[1];
    let t2y = (n.hi[1] - o[1]) * inv[1];
    let t1z = (n.lo[2] - o[2]) * inv[2];
    let t2z = (n.hi[2] - o[2]) * inv[2];
    let near = t1x
        .min(t2x)
        .max(t1y.min(t2y))
        .max(t1z.min(t2z))
        .max(Vec4::ZERO);
    let far = t1x.max(t2x).min(t1y.max(t2y)).min(t1z.max(t2z)) * SLAB_GROW;
    let hit = near.cmple(far.min(Vec4::splat(tmax))).bitmask();
    (near, hit)
}

/// A stack entry: a wide node, or a leaf's packets (`LEAF` bit, first packet, count), with
/// the entry distance of its box.
pub(super) const LEAF: u32 = 1 << 31;

/// A traversal stack: (entry, packet count, entry distance). Reused across rays.
pub(crate) type Stack = Vec<(u32, u32, f32)>;

/// Closest hit with `t <= best.t`, the root box already hit; ties keep the lower
/// (part, triangle).
#[inline(always)]
fn traverse<const KX: usize, const KY: usize, const KZ: usize>(
    g: &RayBvh,
    s: &Sheared,
    r: &Ray4,
    best: &mut RayHit,
    st: &mut Stack,
) {
    st.clear();
    st.push((0, 0, 0.0));
    'pop: while let Some((mut entry, mut count, near)) = st.pop() {
        if near > best.t {
            continue;
        }
        // Descend into the nearest child hit without a round trip through the stack.
        loop {
            if entry & LEAF != 0 {
                let first = (entry & !LEAF) as usize;
                for p in &g.packets[first..first + count as usize] {
                    leaf_hits::<KX, KY, KZ>(g, s, p, best);
                }
                continue 'pop;
            }
            let node = &g.wide[entry as usize];
            let (nears, hit) = slab4(node, r, best.t);
            let mut hit = hit & node.valid;
            if hit == 0 {
                continue 'pop;
            }
            let take = |lane: usize| match node.count[lane] {
                0 => (node.child[lane], 0),
                c => (node.child[lane] | LEAF, c),
            };
            if hit & (hit - 1) == 0 {
                (entry, count) = take(hit.trailing_zeros() as usize);
                continue;
            }
            let nears = nears.to_array();
            // Hit children sorted far to near: all but the nearest go on the stack.
            let mut order = [(0.0f32, 0usize); 4];
            let mut k = 0;
            while hit != 0 {
                let lane = hit.trailing_zeros() as usize;
                hit &= hit - 1;
                let mut i = k;
                while i > 0 && order[i - 1].0 < nears[lane] {
                    order[i] = order[i - 1];
                    i -= 1;
                }
                order[i] = (nears[lane], lane);
                k += 1;
            }
            for &(t, lane) in &order[..k - 1] {
                let (e, c) = take(lane);
                st.push((e, c, t));
            }
            (entry, count) = take(order[k - 1].1);
        }
    }
}

/// A ray's origin and inverse direction splat across four lanes.
struct Ray4 {
    o: [Vec4; 3],
    inv: [Vec4; 3],
}

/// Folds the hits of one packet into `best`, lane by lane in slot order.
#[inline(always)]
fn leaf_hits<const KX: usize, const KY: usize, const KZ: usize>(
    g: &RayBvh,
    s: &Sheared,
    p: &Tri4,
    best: &mut RayHit,
) {
    let ([t, u, v, w, det], mut pass) = s.intersect4::<KX, KY, KZ>(p);
    if pass == 0 {
        return;
    }
    let (t, u, v, w, det) = (
        t.to_array(),
        u.to_array(),
        v.to_array(),
        w.to_array(),
        det.to_array(),
    );
    while pass != 0 {
        let l = pass.trailing_zeros() as usize;
        pass &= pass - 1;
        let k = p.slot[l];
        if k == EMPTY {
            continue;
        }
        fold_hit(g, k as usize, [t[l], u[l], v[l], w[l], det[l]], best);
    }
}

/// Keeps the triangle at leaf slot `k` in `best` if its hit `[t, U, V, W, det]` (the
/// watertight test passed) is within `[0, best.t]` and before `best` in (t, part, triangle).
#[inline(always)]
pub(super) fn fold_hit(g: &RayBvh, k: usize, [t, u, v, w, det]: [f32; 5], best: &mut RayHit) {
    if !(t >= 0.0 && t <= best.t) {
        return;
    }
    let (pi, face) = g.ids[k];
    let better = t < best.t
        || (t == best.t && (pi < best.part || (pi == best.part && face < best.triangle)));
    if better {
        let tri = &g.tris[3 * k..3 * k + 3];
        let inv_det = 1.0 / det;
        best.t = t;
        best.part = pi;
        best.triangle = face;
        // Barycentric point: on the triangle's plane, unlike o + t·d.
        best.point =
            ((u * inv_det) * tri[0] + (v * inv_det) * tri[1] + (w * inv_det) * tri[2]).into();
    }
}

avx2_kernel! {
    /// Closest hit of one ray over all parts (one BVH over all of them): the smallest
    /// (t, part, triangle) of the triangles hit within `max_distance`, whatever the visiting order.
    pub(super) fn cast / cast_impl(
        scene: &SceneGeometry,
        o: Vec3,
        d: Vec3,
        max_distance: f32,
        st: &mut Stack,
    ) -> RayHit {
        let len = d.length();
        if !(o.is_finite() && d.is_finite()) || len == 0.0 || !len.is_finite() {
            return RayHit::MISS;
        }
        let d = d / len;
        let s = Sheared::new(o, d);
        let inv = Vec3A::from(d).recip();
        let o = Vec3A::from(o);
        let r = Ray4 {
            o: [Vec4::splat(o.x), Vec4::splat(o.y), Vec4::splat(o.z)],
            inv: [Vec4::splat(inv.x), Vec4::splat(inv.y), Vec4::splat(inv.z)],
        };
        let mut best = RayHit::MISS;
        best.t = max_distance;
        let g = &scene.rays;
        if !g.wide.is_empty() && slab(g.root.min, g.root.max, o, inv, best.t).is_some() {
            match (s.kx, s.ky, s.kz) {
                (1, 2, 0) => traverse::<1, 2, 0>(g, &s, &r, &mut best, st),
                (2, 1, 0) => traverse::<2, 1, 0>(g, &s, &r, &mut best, st),
                (2, 0, 1) => traverse::<2, 0, 1>(g, &s, &r, &mut best, st),
                (0, 2, 1) => traverse::<0, 2, 1>(g, &s, &r, &mut best, st),
                (0, 1, 2) => traverse::<0, 1, 2>(g, &s, &r, &mut best, st),
                _ => traverse::<1, 0, 2>(g, &s, &r, &mut best, st),
            }
        }
        if best.part < 0 {
            RayHit::MISS
        } else {
            best
        }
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
    fn simd_encodings_give_the_same_bits() {
        // A soup of random triangles and random rays: the AVX2-encoded traversal and the
        // baseline one return bit-identical hits (no FMA, same operation order).
        let mut state = 99u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        let mut v = Vec::new();
        let mut f = Vec::new();
        for i in 0..500u32 {
            let c = Vec3::new(rnd(), rnd(), rnd()) * 2.0;
            for _ in 0..3 {
                v.push(c + Vec3::new(rnd(), rnd(), rnd()) * 0.2);
            }
            f.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let s = SceneGeometry::new(vec![("soup".into(), v, f)]).unwrap();
        let mut st = Stack::new();
        let mut hits = 0;
        for _ in 0..5000 {
            let o = Vec3::new(rnd(), rnd(), rnd()) * 3.0;
            let d = Vec3::new(rnd(), rnd(), rnd());
            let a = cast_impl(&s, o, d, f32::INFINITY, &mut st);
            let b = cast(&s, o, d, f32::INFINITY, &mut st);
            assert_eq!(a.t.to_bits(), b.t.to_bits());
            assert_eq!((a.part, a.triangle), (b.part, b.triangle));
            let same_point =
                a.point.to_array().map(f32::to_bits) == b.point.to_array().map(f32::to_bits);
            assert!(same_point);
            hits += (a.part >= 0) as usize;
        }
        assert!(
            hits > 300,
            "{hits} hits: the test must exercise the triangle test"
        );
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
