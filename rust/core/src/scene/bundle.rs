//! Bundles of rays that share one origin (the classifier's view cone: 256 rays from a head),
//! traversed in packets.
//!
//! The rays of a bundle are grouped by the watertight test's axis permutation (input order
//! within a group) and cut into packets of up to eight rays of one permutation, each walked
//! through the BVH at once with one ray per AVX2 lane (`packet8.rs`). Every lane does its
//! ray's single-ray arithmetic, so the hits are bit-identical to [`super::raycast::cast`].
//! Without AVX2 the rays are cast one by one. Sorting the rays of a group in Morton order of
//! their directions (neighbours in one packet) measured no faster on the view cone, whose
//! rays visit about three wide nodes each, most of them shared by the whole cone.
//!
//! Batches ([`segments`]) send runs of consecutive rays with the same origin here and the
//! other rays down the single-ray path.

use glam::Vec3;

use super::raycast::{axes, RayHit};
use super::SceneGeometry;

/// Rays grouped at a time.
const CHUNK: usize = 4096;

/// Buffers reused across bundles (one per thread).
#[derive(Default)]
pub(crate) struct BundleScratch {
    order: Vec<u32>,
    /// Starts of the permutation groups in `order` (group 6: the end).
    groups: [usize; 7],
    dirs: Vec<Vec3>,
    #[cfg(target_arch = "x86_64")]
    stack: Vec<super::packet8::Entry>,
    single: super::raycast::Stack,
}

/// Closest hit of every ray `o + t·dirs[i]` over all parts, into `out[i]` (`out.len() ==
/// dirs.len()`): the hits of [`super::raycast::cast`] on each ray, bit for bit.
pub(super) fn cast_bundle(
    scene: &SceneGeometry,
    o: Vec3,
    dirs: &[Vec3],
    max_distance: f32,
    sc: &mut BundleScratch,
    out: &mut [RayHit],
) {
    debug_assert_eq!(dirs.len(), out.len());
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { bundle_avx2(scene, o, dirs, max_distance, sc, out) };
    }
    for (h, &d) in out.iter_mut().zip(dirs) {
        *h = super::raycast::cast(scene, o, d, max_distance, &mut sc.single);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bundle_avx2(
    scene: &SceneGeometry,
    o: Vec3,
    dirs: &[Vec3],
    max_distance: f32,
    sc: &mut BundleScratch,
    out: &mut [RayHit],
) {
    use super::packet8::{cast8, LANES};
    out.fill(RayHit::MISS);
    let g = &scene.rays;
    if g.wide.is_empty() || !o.is_finite() {
        return;
    }
    for (d, out) in dirs.chunks(CHUNK).zip(out.chunks_mut(CHUNK)) {
        group_rays(d, sc);
        for p in 0..6 {
            let group = &sc.order[sc.groups[p]..sc.groups[p + 1]];
            for packet in group.chunks(LANES) {
                let mut lane_dirs = [Vec3::ZERO; LANES];
                for (l, &i) in packet.iter().enumerate() {
                    lane_dirs[l] = sc.dirs[i as usize];
                }
                let mut best = [RayHit::MISS; LANES];
                cast8(
                    g,
                    o,
                    &lane_dirs[..packet.len()],
                    max_distance,
                    &mut best,
                    &mut sc.stack,
                );
                for (&i, h) in packet.iter().zip(best) {
                    out[i as usize] = h;
                }
            }
        }
    }
}

/// Fills `sc.dirs` with the unit directions of `dirs` (the single-ray path's normalisation,
/// NaN for a ray that misses: zero or non-finite direction) and `sc.order` with the indices of
/// the other rays grouped by axis permutation (in input order within a group); `sc.groups`
/// delimits the groups in `sc.order`.
fn group_rays(dirs: &[Vec3], sc: &mut BundleScratch) {
    sc.dirs.clear();
    let mut perms = [0u8; CHUNK];
    let mut counts = [0usize; 7];
    for (i, &d) in dirs.iter().enumerate() {
        let len = d.length();
        let ok = d.is_finite() && len != 0.0 && len.is_finite();
        let u = if ok { d / len } else { Vec3::NAN };
        sc.dirs.push(u);
        // 6: no ray. kx is one of the two other axes than kz: (kz, kx) -> 0..6.
        let perm = if ok {
            let (kx, _, kz) = axes(u);
            2 * kz + usize::from(kx != (kz + 1) % 3)
        } else {
            6
        };
        perms[i] = perm as u8;
        counts[perm] += 1;
    }
    let mut at = [0usize; 7];
    for p in 1..7 {
        at[p] = at[p - 1] + counts[p - 1];
    }
    sc.groups = at;
    sc.order.clear();
    sc.order.resize(at[6], 0);
    for (i, &p) in perms[..dirs.len()].iter().enumerate() {
        let p = p as usize;
        if p < 6 {
            sc.order[at[p]] = i as u32;
            at[p] += 1;
        }
    }
}

/// Runs of at least this many consecutive rays with the same origin go through the packets.
pub(super) const MIN_BUNDLE: usize = 8;
/// Rays per work item of the parallel loop: single rays, and shared-origin runs.
const SINGLE_ITEM: usize = 256;
const BUNDLE_ITEM: usize = CHUNK;

/// A work item of a ray batch: rays `start..start + len`, all from one origin if `bundle`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Segment {
    pub start: usize,
    pub len: usize,
    pub bundle: bool,
}

/// Cuts `n` rays into work items: runs of at least [`MIN_BUNDLE`] consecutive rays with the
/// same origin (`same_as_previous` yields, for rays 1..n, whether the ray's origin is the
/// previous ray's, bit for bit) become bundles of up to [`BUNDLE_ITEM`] rays, the other rays
/// single-ray items of up to [`SINGLE_ITEM`].
pub(super) fn segments(n: usize, same_as_previous: impl IntoIterator<Item = bool>) -> Vec<Segment> {
    let flush = |out: &mut Vec<Segment>, from: usize, to: usize, bundle: bool| {
        let item = if bundle { BUNDLE_ITEM } else { SINGLE_ITEM };
        let mut s = from;
        while s < to {
            let len = item.min(to - s);
            out.push(Segment {
                start: s,
                len,
                bundle,
            });
            s += len;
        }
    };
    let mut out = Vec::new();
    let mut single = 0; // start of the pending single rays
    let mut close = |out: &mut Vec<Segment>, run: usize, end: usize| {
        if end - run >= MIN_BUNDLE {
            flush(out, single, run, false);
            flush(out, run, end, true);
            single = end;
        }
    };
    let mut run = 0; // start of the current run of one origin
    for (j, same) in (1..n).zip(same_as_previous) {
        if !same {
            close(&mut out, run, j);
            run = j;
        }
    }
    if n > 0 {
        close(&mut out, run, n);
    }
    flush(&mut out, single, n, false);
    out
}

/// Buffers of one thread of a ray batch.
#[derive(Default)]
pub(super) struct RayScratch {
    pub stack: super::raycast::Stack,
    pub bundle: BundleScratch,
    pub dirs: Vec<Vec3>,
    pub hits: Vec<RayHit>,
}

/// The hits of one work item, handed to `write(k, hit)` for its `k`-th ray: ray `i` is
/// `origin(i) + t·direction(i)`.
pub(super) fn cast_segment(
    scene: &SceneGeometry,
    seg: Segment,
    origin: impl Fn(usize) -> Vec3,
    direction: impl Fn(usize) -> Vec3,
    max_distance: f32,
    sc: &mut RayScratch,
    mut write: impl FnMut(usize, &RayHit),
) {
    let range = seg.start..seg.start + seg.len;
    if seg.bundle {
        sc.dirs.clear();
        sc.dirs.extend(range.map(direction));
        sc.hits.clear();
        sc.hits.resize(seg.len, RayHit::MISS);
        let o = origin(seg.start);
        let (dirs, hits) = (&sc.dirs, &mut sc.hits);
        cast_bundle(scene, o, dirs, max_distance, &mut sc.bundle, hits);
        for (k, h) in hits.iter().enumerate() {
            write(k, h);
        }
    } else {
        for (k, i) in range.enumerate() {
            let h =
                super::raycast::cast(scene, origin(i), direction(i), max_distance, &mut sc.stack);
            write(k, &h);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::mesh::tests::cube;
    use super::super::raycast::{cast, Stack};
    use super::*;

    fn rng(seed: u64) -> impl FnMut() -> f32 {
        let mut state = seed;
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    /// A soup of random triangles around the origin and a unit cube part.
    fn soup() -> SceneGeometry {
        let mut rnd = rng(7);
        let (mut v, mut f) = (Vec::new(), Vec::new());
        for i in 0..800u32 {
            let c = Vec3::new(rnd(), rnd(), rnd()) * 2.0;
            for _ in 0..3 {
                v.push(c + Vec3::new(rnd(), rnd(), rnd()) * 0.25);
            }
            f.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let (cv, cf) = cube();
        SceneGeometry::new(vec![("soup".into(), v, f), ("cube".into(), cv, cf)]).unwrap()
    }

    fn same(a: &RayHit, b: &RayHit) -> bool {
        let bits = |h: &RayHit| (h.t.to_bits(), h.point.to_array().map(f32::to_bits));
        (a.part, a.triangle) == (b.part, b.triangle) && bits(a) == bits(b)
    }

    /// The bundle's hits against the single-ray path's, ray by ray; returns the hit count.
    fn check(s: &SceneGeometry, o: Vec3, dirs: &[Vec3], max_distance: f32) -> usize {
        let mut out = vec![RayHit::MISS; dirs.len()];
        cast_bundle(
            s,
            o,
            dirs,
            max_distance,
            &mut BundleScratch::default(),
            &mut out,
        );
        let mut st = Stack::new();
        for (d, h) in dirs.iter().zip(&out) {
            let want = cast(s, o, *d, max_distance, &mut st);
            assert!(same(h, &want), "{o} {d}: {h:?} != {want:?}");
        }
        out.iter().filter(|h| h.part >= 0).count()
    }

    /// `n` directions in a cone of half-angle `half` (radians) around `axis`, sunflower order.
    fn cone(axis: Vec3, half: f32, n: usize) -> Vec<Vec3> {
        let z = axis.normalize();
        let x = z.any_orthonormal_vector();
        let y = z.cross(x);
        (0..n)
            .map(|k| {
                let k = k as f32 + 0.5;
                let cz = 1.0 - (1.0 - half.cos()) * k / n as f32;
                let sz = (1.0 - cz * cz).max(0.0).sqrt();
                let phi = k * std::f32::consts::PI * (3.0 - 5f32.sqrt());
                (x * phi.cos() + y * phi.sin()) * sz + z * cz
            })
            .collect()
    }

    #[test]
    fn cones_hit_what_single_rays_hit() {
        let s = soup();
        let mut rnd = rng(3);
        let mut hits = 0;
        for k in 0..60 {
            let o = Vec3::new(rnd(), rnd(), rnd()) * 3.0;
            let axis = Vec3::new(rnd(), rnd(), rnd());
            let max_distance = if k % 2 == 0 { 4.0 } else { f32::INFINITY };
            hits += check(&s, o, &cone(axis, 0.8, 256), max_distance);
        }
        assert!(
            hits > 2000,
            "{hits} hits: the test must exercise the triangles"
        );
    }

    #[test]
    fn random_directions_from_one_origin_hit_what_single_rays_hit() {
        // Every axis permutation, packets of mixed lengths, lengths other than 1.
        let s = soup();
        let mut rnd = rng(11);
        let mut hits = 0;
        for n in [1, 7, 8, 9, 100, 1000, 5000] {
            let o = Vec3::new(rnd(), rnd(), rnd()) * 2.5;
            let dirs: Vec<Vec3> = (0..n)
                .map(|_| Vec3::new(rnd(), rnd(), rnd()) * 3.0)
                .collect();
            hits += check(&s, o, &dirs, f32::INFINITY);
        }
        assert!(hits > 1000, "{hits} hits");
    }

    #[test]
    fn origins_inside_a_part_and_on_its_surface() {
        let s = soup();
        let mut rnd = rng(5);
        for o in [
            Vec3::splat(0.5),
            Vec3::new(0.1, 0.9, 0.3),
            Vec3::new(0.0, 0.5, 0.5),
            Vec3::ONE,
        ] {
            let dirs: Vec<Vec3> = (0..300).map(|_| Vec3::new(rnd(), rnd(), rnd())).collect();
            let hits = check(&s, o, &dirs, f32::INFINITY);
            if o == Vec3::splat(0.5) {
                assert_eq!(hits, 300, "from inside the cube every ray hits");
            }
        }
    }

    #[test]
    fn degenerate_rays_miss_and_do_not_disturb_the_others() {
        let s = soup();
        let mut dirs = cone(Vec3::new(1.0, 0.2, -0.3), 0.7, 40);
        dirs[3] = Vec3::ZERO;
        dirs[9] = Vec3::new(f32::NAN, 1.0, 0.0);
        dirs[17] = Vec3::new(f32::INFINITY, 0.0, 0.0);
        dirs[18] = Vec3::splat(1e-30); // length underflows to zero
        dirs[25] = Vec3::splat(f32::MAX); // length overflows
        let o = Vec3::new(-1.5, 0.4, 0.6);
        check(&s, o, &dirs, 10.0);
        let mut out = vec![RayHit::MISS; dirs.len()];
        cast_bundle(&s, o, &dirs, 10.0, &mut BundleScratch::default(), &mut out);
        for i in [3, 9, 17, 18, 25] {
            assert_eq!(out[i].part, -1, "ray {i}");
        }
        // A non-finite origin: every ray misses. Zero distance: only surfaces at t = 0.
        check(&s, Vec3::new(f32::NAN, 0.0, 0.0), &dirs, 10.0);
        check(&s, o, &dirs, 0.0);
    }

    #[test]
    fn an_empty_scene_misses() {
        let s = SceneGeometry::new(Vec::new()).unwrap();
        let dirs = cone(Vec3::Z, 0.5, 64);
        assert_eq!(check(&s, Vec3::ZERO, &dirs, f32::INFINITY), 0);
        let hits = s.raycast(&[Vec3::ZERO; 64], &dirs, 1.0).unwrap();
        assert!(hits.iter().all(|h| h.part == -1));
    }

    #[test]
    fn batches_split_into_shared_origin_runs() {
        let o = [0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 2, 3, 3];
        let segs = segments(o.len(), o.windows(2).map(|w| w[0] == w[1]));
        let seg = |start, len, bundle| Segment { start, len, bundle };
        assert_eq!(
            segs,
            vec![seg(0, 2, false), seg(2, 8, true), seg(10, 3, false)]
        );
        let segs = segments(2 * BUNDLE_ITEM + 5, std::iter::repeat(true));
        assert_eq!(segs.len(), 3);
        assert!(segs.iter().all(|s| s.bundle) && segs[2].len == 5);
        assert_eq!(segments(0, std::iter::repeat(true)), vec![]);
        assert_eq!(segments(1, std::iter::repeat(true)), vec![seg(0, 1, false)]);
        let segs = segments(SINGLE_ITEM + 1, std::iter::repeat(false));
        assert_eq!(
            segs,
            vec![seg(0, SINGLE_ITEM, false), seg(SINGLE_ITEM, 1, false)]
        );
    }

    #[test]
    fn batches_mixing_bundles_and_single_rays_hit_what_single_rays_hit() {
        // Shared-origin runs (cones), lone rays between them; both batch entry points.
        let s = soup();
        let mut rnd = rng(21);
        let (mut o, mut d) = (Vec::new(), Vec::new());
        for k in 0..12 {
            let head = Vec3::new(rnd(), rnd(), rnd()) * 3.0;
            let n = [256, 3, 8, 7, 300][k % 5];
            o.extend(std::iter::repeat(head).take(n));
            d.extend(cone(Vec3::new(rnd(), rnd(), rnd()), 0.8, n));
        }
        let hits = s.raycast(&o, &d, 5.0).unwrap();
        let flat = |v: &[Vec3]| v.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>();
        let cols = s.raycast_columns(&flat(&o), &flat(&d), 5.0).unwrap();
        let mut st = Stack::new();
        for i in 0..o.len() {
            let want = cast(&s, o[i], d[i], 5.0, &mut st);
            assert!(same(&hits[i], &want), "ray {i}");
            assert_eq!(cols.t[i].to_bits(), want.t.to_bits());
            assert_eq!((cols.part[i], cols.triangle[i]), (want.part, want.triangle));
            let pt: Vec<u32> = cols.point[3 * i..3 * i + 3]
                .iter()
                .map(|x| x.to_bits())
                .collect();
            assert_eq!(pt, want.point.to_array().map(f32::to_bits));
        }
        let mut cone_hits = Vec::new();
        s.raycast_bundle(o[0], &d[..256], 5.0, &mut cone_hits);
        assert!(cone_hits.iter().zip(&hits).all(|(a, b)| same(a, b)));
    }
}
