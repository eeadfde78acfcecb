//! Packets of eight rays with one origin and one axis permutation, one ray per AVX2 lane.
//!
//! Every lane does the single-ray path's operations on its own ray, in the same order and
//! without FMA, so each lane's numbers are that ray's: the slab test against each of a node's
//! four boxes (box offsets from the shared origin computed once per node), the watertight test
//! against each triangle of a leaf (its corners' offsets from the origin computed once per
//! packet of triangles), and the same closest-hit fold ([`fold_hit`]). A lane that misses a box
//! is masked off below it; a ray therefore tests at least the triangles that its single-ray
//! walk tests, and the closest hit does not depend on the order: the hits are bit-identical
//! to [`super::raycast::cast`]. Children are visited nearest first along the packet's mean
//! direction.
//!
//! Only compiled for x86_64 and only called once AVX2 has been detected.

use std::arch::x86_64::*;

use glam::{Vec3, Vec4};

use super::raycast::{axes, fold_hit, RayHit, LEAF, SLAB_GROW};
use super::wide::{RayBvh, Tri4, EMPTY};

/// Rays per packet.
pub(super) const LANES: usize = 8;

/// A stack entry: node (or `LEAF`-marked packets), packet count, lanes that hit the box and
/// their entry distances.
pub(super) type Entry = (u32, u32, u32, [f32; LANES]);

/// The per-lane constants of a packet (lanes past the packet's rays are inert copies).
struct Packet {
    o4: [Vec4; 3],
    inv: [__m256; 3],
    sx: __m256,
    sy: __m256,
    sz: __m256,
    /// The packet's mean direction, splat per axis (child order).
    mean: [Vec4; 3],
}

/// Closest hits of up to [`LANES`] unit directions `dirs` from `o` within `max_distance`, all
/// of one axis permutation, into `best[..dirs.len()]` (`RayHit::MISS` for a miss).
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn cast8(
    g: &RayBvh,
    o: Vec3,
    dirs: &[Vec3],
    max_distance: f32,
    best: &mut [RayHit; LANES],
    st: &mut Vec<Entry>,
) {
    debug_assert!(!dirs.is_empty() && dirs.len() <= LANES);
    // Lanes past the rays repeat the first ray (masked off everywhere).
    let lane = |l: usize| dirs[if l < dirs.len() { l } else { 0 }];
    let d = [0, 1, 2].map(|a| {
        let c: [f32; LANES] = std::array::from_fn(|l| lane(l)[a]);
        _mm256_loadu_ps(c.as_ptr())
    });
    // The single-ray path's per-ray constants (`Sheared::new`, `Vec3A::recip`): correctly
    // rounded divisions, the same bits lane by lane.
    let (kx, ky, kz) = axes(dirs[0]);
    let one = _mm256_set1_ps(1.0);
    let inv = d.map(|x| _mm256_div_ps(one, x));
    let mean = dirs.iter().fold(Vec3::ZERO, |m, &d| m + d);
    let p = Packet {
        o4: [Vec4::splat(o.x), Vec4::splat(o.y), Vec4::splat(o.z)],
        inv,
        sx: _mm256_div_ps(d[kx], d[kz]),
        sy: _mm256_div_ps(d[ky], d[kz]),
        sz: inv[kz],
        mean: [
            Vec4::splat(mean.x),
            Vec4::splat(mean.y),
            Vec4::splat(mean.z),
        ],
    };
    for h in best.iter_mut() {
        *h = RayHit::MISS;
        h.t = max_distance;
    }
    // The root box (conservative like the single-ray test; see `traverse8`).
    let root = &g.root;
    let lo = [0, 1, 2].map(|a| root.min[a] - o[a]);
    let hi = [0, 1, 2].map(|a| root.max[a] - o[a]);
    let (_, hit) = slab8(&p.inv, lo, hi, _mm256_set1_ps(max_distance));
    let mask = hit & ((1u32 << dirs.len()) - 1);
    if mask == 0 {
        best.fill(RayHit::MISS);
        return;
    }
    match (kx, ky, kz) {
        (1, 2, 0) => traverse8::<1, 2, 0>(g, &p, mask, best, st),
        (2, 1, 0) => traverse8::<2, 1, 0>(g, &p, mask, best, st),
        (2, 0, 1) => traverse8::<2, 0, 1>(g, &p, mask, best, st),
        (0, 2, 1) => traverse8::<0, 2, 1>(g, &p, mask, best, st),
        (0, 1, 2) => traverse8::<0, 1, 2>(g, &p, mask, best, st),
        _ => traverse8::<1, 0, 2>(g, &p, mask, best, st),
    }
    for h in best.iter_mut().filter(|h| h.part < 0) {
        *h = RayHit::MISS;
    }
}

#[inline]
#[target_feature(enable = "avx2")]
unsafe fn tmax(best: &[RayHit; LANES]) -> __m256 {
    let t: [f32; LANES] = std::array::from_fn(|l| best[l].t);
    _mm256_loadu_ps(t.as_ptr())
}

#[inline]
#[target_feature(enable = "avx2")]
unsafe fn traverse8<const KX: usize, const KY: usize, const KZ: usize>(
    g: &RayBvh,
    p: &Packet,
    mask: u32,
    best: &mut [RayHit; LANES],
    st: &mut Vec<Entry>,
) {
    st.clear();
    st.push((0, 0, mask, [0.0; LANES]));
    'pop: while let Some((mut entry, mut count, mut mask, near)) = st.pop() {
        // Lanes that found a hit before their entry into this box are done with it.
        let near = _mm256_loadu_ps(near.as_ptr());
        mask &= _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(near, tmax(best))) as u32;
        if mask == 0 {
            continue;
        }
        loop {
            if entry & LEAF != 0 {
                let first = (entry & !LEAF) as usize;
                for tri in &g.packets[first..first + count as usize] {
                    leaf8::<KX, KY, KZ>(g, p, tri, mask, best);
                }
                continue 'pop;
            }
            let node = &g.wide[entry as usize];
            let lo = [0, 1, 2].map(|a| (node.lo[a] - p.o4[a]).to_array());
            let hi = [0, 1, 2].map(|a| (node.hi[a] - p.o4[a]).to_array());
            let tm = tmax(best);
            let mut kids = [0u32; 4];
            let mut nears = [_mm256_setzero_ps(); 4];
            let mut valid = node.valid;
            while valid != 0 {
                let c = valid.trailing_zeros() as usize;
                valid &= valid - 1;
                let (near, hit) = slab8(
                    &p.inv,
                    [0, 1, 2].map(|a| lo[a][c]),
                    [0, 1, 2].map(|a| hi[a][c]),
                    tm,
                );
                kids[c] = hit & mask;
                nears[c] = near;
            }
            if kids == [0; 4] {
                continue 'pop;
            }
            // Children nearest first along the mean direction (box centres).
            let key = [0, 1, 2]
                .map(|a| (node.lo[a] + node.hi[a]) * 0.5 - p.o4[a])
                .iter()
                .zip(&p.mean)
                .fold(Vec4::ZERO, |s, (c, m)| s + *c * *m)
                .to_array();
            let mut order = [(0.0f32, 0usize); 4];
            let mut k = 0;
            for lane in (0..4).filter(|&l| kids[l] != 0) {
                let mut i = k;
                while i > 0 && order[i - 1].0 < key[lane] {
                    order[i] = order[i - 1];
                    i -= 1;
                }
                order[i] = (key[lane], lane);
                k += 1;
            }
            let take = |lane: usize| match node.count[lane] {
                0 => (node.child[lane], 0),
                c => (node.child[lane] | LEAF, c),
            };
            for &(_, lane) in &order[..k - 1] {
                let (e, c) = take(lane);
                let mut n = [0.0f32; LANES];
                _mm256_storeu_ps(n.as_mut_ptr(), nears[lane]);
                st.push((e, c, kids[lane], n));
            }
            let lane = order[k - 1].1;
            (entry, count) = take(lane);
            mask = kids[lane];
        }
    }
}

/// The slab test of the eight rays against one box given by its offsets from the origin:
/// entry distances and the lanes hit within `tmax` (the single-ray `slab4`, lane for lane).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn slab8(inv: &[__m256; 3], lo: [f32; 3], hi: [f32; 3], tmax: __m256) -> (__m256, u32) {
    let t = |b: f32, a: usize| _mm256_mul_ps(_mm256_set1_ps(b), inv[a]);
    let (t1x, t2x) = (t(lo[0], 0), t(hi[0], 0));
    let (t1y, t2y) = (t(lo[1], 1), t(hi[1], 1));
    let (t1z, t2z) = (t(lo[2], 2), t(hi[2], 2));
    let near = _mm256_max_ps(
        _mm256_max_ps(
            _mm256_max_ps(_mm256_min_ps(t1x, t2x), _mm256_min_ps(t1y, t2y)),
            _mm256_min_ps(t1z, t2z),
        ),
        _mm256_setzero_ps(),
    );
    let far = _mm256_mul_ps(
        _mm256_min_ps(
            _mm256_min_ps(_mm256_max_ps(t1x, t2x), _mm256_max_ps(t1y, t2y)),
            _mm256_max_ps(t1z, t2z),
        ),
        _mm256_set1_ps(SLAB_GROW),
    );
    let hit = _mm256_cmp_ps::<_CMP_LE_OQ>(near, _mm256_min_ps(far, tmax));
    (near, _mm256_movemask_ps(hit) as u32)
}

/// The watertight test of the lanes in `mask` against the four triangles of `tri`, one
/// triangle at a time across the lanes (the single-ray `intersect4`, lane for lane), hits
/// folded into `best`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn leaf8<const KX: usize, const KY: usize, const KZ: usize>(
    g: &RayBvh,
    p: &Packet,
    tri: &Tri4,
    mask: u32,
    best: &mut [RayHit; LANES],
) {
    // Corner offsets from the origin, the single-ray test's subtraction.
    let rel = [0, 1, 2].map(|c| [0, 1, 2].map(|a| (tri.v[c][a] - p.o4[a]).to_array()));
    let zero = _mm256_setzero_ps();
    for (l, &slot) in tri.slot.iter().enumerate() {
        if slot == EMPTY {
            continue;
        }
        let s = |c: usize, a: usize| _mm256_set1_ps(rel[c][a][l]);
        let shear =
            |c: usize, sk: __m256, k: usize| _mm256_sub_ps(s(c, k), _mm256_mul_ps(sk, s(c, KZ)));
        let (ax, ay) = (shear(0, p.sx, KX), shear(0, p.sy, KY));
        let (bx, by) = (shear(1, p.sx, KX), shear(1, p.sy, KY));
        let (cx, cy) = (shear(2, p.sx, KX), shear(2, p.sy, KY));
        let edge = |px: __m256, py: __m256, qx: __m256, qy: __m256| {
            _mm256_sub_ps(_mm256_mul_ps(px, qy), _mm256_mul_ps(py, qx))
        };
        let mut u = edge(cx, cy, bx, by);
        let mut v = edge(ax, ay, cx, cy);
        let mut w = edge(bx, by, ax, ay);
        let is0 = |x: __m256| _mm256_cmp_ps::<_CMP_EQ_OQ>(x, zero);
        let on_edge =
            _mm256_movemask_ps(_mm256_or_ps(_mm256_or_ps(is0(u), is0(v)), is0(w))) as u32 & mask;
        if on_edge != 0 {
            (u, v, w) = edges_in_f64([ax, ay, bx, by, cx, cy], [u, v, w], on_edge);
        }
        let lt = |x: __m256| _mm256_cmp_ps::<_CMP_LT_OQ>(x, zero);
        let gt = |x: __m256| _mm256_cmp_ps::<_CMP_GT_OQ>(x, zero);
        let neg = _mm256_or_ps(_mm256_or_ps(lt(u), lt(v)), lt(w));
        let pos = _mm256_or_ps(_mm256_or_ps(gt(u), gt(v)), gt(w));
        let det = _mm256_add_ps(_mm256_add_ps(u, v), w);
        let pass = !(_mm256_movemask_ps(_mm256_and_ps(neg, pos)) as u32)
            & !(_mm256_movemask_ps(is0(det)) as u32)
            & mask;
        if pass == 0 {
            continue;
        }
        let z = |c: usize| _mm256_mul_ps(p.sz, s(c, KZ));
        let (az, bz, cz) = (z(0), z(1), z(2));
        let num = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(u, az), _mm256_mul_ps(v, bz)),
            _mm256_mul_ps(w, cz),
        );
        let t = _mm256_div_ps(num, det);
        let [t, u, v, w, det] = [t, u, v, w, det].map(|x| {
            let mut a = [0.0f32; LANES];
            _mm256_storeu_ps(a.as_mut_ptr(), x);
            a
        });
        let mut pass = pass;
        while pass != 0 {
            let r = pass.trailing_zeros() as usize;
            pass &= pass - 1;
            fold_hit(
                g,
                slot as usize,
                [t[r], u[r], v[r], w[r], det[r]],
                &mut best[r],
            );
        }
    }
}

/// The edge functions of the lanes in `lanes` recomputed in double precision, as the
/// single-ray test does for a ray exactly on an edge.
#[cold]
#[target_feature(enable = "avx2")]
unsafe fn edges_in_f64(
    sheared: [__m256; 6],
    uvw: [__m256; 3],
    lanes: u32,
) -> (__m256, __m256, __m256) {
    let arr = |x: __m256| {
        let mut a = [0.0f32; LANES];
        _mm256_storeu_ps(a.as_mut_ptr(), x);
        a
    };
    let sheared = sheared.map(arr);
    let [mut uu, mut vv, mut ww] = uvw.map(arr);
    for l in (0..LANES).filter(|l| lanes & (1 << l) != 0) {
        [uu[l], vv[l], ww[l]] = super::raycast::edges_in_double(sheared.map(|x| x[l]));
    }
    (
        _mm256_loadu_ps(uu.as_ptr()),
        _mm256_loadu_ps(vv.as_ptr()),
        _mm256_loadu_ps(ww.as_ptr()),
    )
}
