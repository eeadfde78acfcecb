//! Scene: BVHs built with obvhs, watertight ray casting and closest points with a signed
//! distance. Built once per scene, queried for every pose.
//!
//! The BVH2 topologies come from obvhs' PLOC builder; the nodes are copied into a compact
//! array whose boxes are padded by a few ulps of the extent, and traversed here with a
//! conservative slab test. That padding is what makes the traversal itself watertight: a ray
//! through a vertex that sits exactly on a box face is never culled by rounding. The triangle
//! test is the watertight one of Woop, Benthin & Wald (2013).
//!
//! Closest points walk one BVH2 per part. Rays walk one BVH over the triangles of all parts,
//! collapsed to four children per node with the leaves' triangles in packets of four
//! (`wide.rs`), so that one ray tests four boxes or four triangles with SSE operations.
//! Rays that share an origin (consecutive rays of a batch with the same origin bits, or
//! [`SceneGeometry::raycast_bundle`]) walk it in packets of eight, one ray per AVX2 lane
//! (`bundle.rs`, `packet8.rs`), with the same hits, bit for bit.

mod bundle;
mod closest;
mod mesh;
#[cfg(target_arch = "x86_64")]
mod packet8;
mod raycast;
mod wide;

use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::{bvh2::builder::build_bvh2_from_tris, triangle::Triangle, BvhBuildParams};
use rayon::prelude::*;

pub use closest::ClosestHit;
#[cfg(test)]
pub(crate) use mesh::tests::cube as test_cube;
pub use mesh::TriMesh;
pub use raycast::RayHit;

use crate::error::{Error, Result};

/// A BVH node: a padded box and either two children (`count == 0`, children at `first` and
/// `first + 1`) or `count` triangles at `order[first..first + count]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Node {
    // Vec3A: the slab test runs on SSE lanes.
    pub min: Vec3A,
    pub max: Vec3A,
    pub first: u32,
    pub count: u32,
}

/// Build parameters of the per-part BVHs of the closest-point queries: obvhs' medium preset,
/// leaves of at most 4 triangles.
pub(crate) const CLOSEST_BUILD: BvhBuildParams = BvhBuildParams {
    max_prims_per_leaf: 4,
    ..BvhBuildParams::medium_build()
};
/// Build parameters of the ray caster's BVH: obvhs' slow preset (more PLOC search and
/// reinsertion; no pre-splitting, which would list a triangle in several leaves), leaves of
/// up to 16 triangles (up to 4 packets tested in a row). Against the medium preset with
/// leaves of 4, on the office scene: 1.3x the view-cone ray rate, 1.15x random rays; no
/// change on the 51k and 205k subdivisions; the whole scene build (all BVHs) 1.3x slower
/// (0.018 s CPU for the 12.8k triangles, 0.44 s for 205k). Leaves of 24 or 32 gain nothing;
/// the very slow preset 1 % for 2.6x the build time.
pub(crate) const RAY_BUILD: BvhBuildParams = BvhBuildParams {
    pre_split: false,
    max_prims_per_leaf: 16,
    ..BvhBuildParams::slow_build()
};

/// The padded BVH2 of some triangles: nodes (root 0) and leaf slots → triangle index.
///
/// Deterministic: obvhs builds single-threaded without its `parallel` feature. Leaves of at
/// most `params.max_prims_per_leaf` triangles ([`CLOSEST_BUILD`] for the closest-point
/// queries, [`RAY_BUILD`] for the ray caster; `pre_split` must be off).
pub(crate) fn padded_bvh(corners: &[[Vec3; 3]], params: BvhBuildParams) -> (Vec<Node>, Vec<u32>) {
    let obvhs_tris: Vec<Triangle> = corners
        .iter()
        .map(|[a, b, c]| Triangle {
            v0: Vec3A::from(*a),
            v1: Vec3A::from(*b),
            v2: Vec3A::from(*c),
        })
        .collect();
    let bvh = build_bvh2_from_tris(&obvhs_tris, params, &mut Duration::default());
    let extent = corners
        .iter()
        .flatten()
        .fold(0.0f32, |m, v| m.max(v.abs().max_element()));
    // Padding far above the rounding error of the slab test, far below any real gap.
    let pad = extent.max(1e-3) * 64.0 * f32::EPSILON;
    let nodes = bvh
        .nodes
        .iter()
        .map(|n| Node {
            min: n.aabb.min - Vec3A::splat(pad),
            max: n.aabb.max + Vec3A::splat(pad),
            first: n.first_index,
            count: n.prim_count,
        })
        .collect();
    (nodes, bvh.primitive_indices)
}

/// One part: its mesh and its BVH.
#[derive(Debug, Clone)]
pub struct PartGeometry {
    pub name: String,
    pub mesh: TriMesh,
    pub(crate) nodes: Vec<Node>,
    /// Leaf slots → face index of `mesh`.
    pub(crate) order: Vec<u32>,
    /// Corners of face `order[k]` stored at `3k..3k+3`, in leaf order (cache-friendly leaves).
    pub(crate) tris: Vec<Vec3A>,
}

impl PartGeometry {
    pub fn new(name: &str, vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Result<Self> {
        let mesh = TriMesh::new(name, vertices, faces)?;
        let corners: Vec<[Vec3; 3]> = (0..mesh.faces.len()).map(|f| mesh.triangle(f)).collect();
        let (nodes, order) = padded_bvh(&corners, CLOSEST_BUILD);
        if order.len() != mesh.faces.len() || nodes.is_empty() {
            return Err(Error::compute(format!(
                "part {name:?}: BVH build returned {} primitives for {} faces",
                order.len(),
                mesh.faces.len()
            )));
        }
        let tris = order
            .iter()
            .flat_map(|&f| mesh.triangle(f as usize).map(Vec3A::from))
            .collect();
        Ok(PartGeometry {
            name: name.to_string(),
            mesh,
            nodes,
            order,
            tris,
        })
    }

    pub fn triangle_count(&self) -> usize {
        self.mesh.faces.len()
    }
}

/// Ray hits as columns: `t (n,)`, `part (n,)`, `triangle (n,)`, `point (3n,)` row-major
/// (see [`RayHit`]; a miss is `inf`, -1, -1, NaN).
#[derive(Debug, Clone, Default)]
pub struct RayColumns {
    pub t: Vec<f32>,
    pub part: Vec<i32>,
    pub triangle: Vec<i32>,
    pub point: Vec<f32>,
}

fn check_max_distance(max_distance: f32) -> Result<()> {
    if max_distance.is_nan() || max_distance < 0.0 {
        return Err(Error::input(format!(
            "raycast: max_distance must be >= 0, got {max_distance}"
        )));
    }
    Ok(())
}

/// Whether two points are the same bits (a shared origin).
fn same_bits(a: Vec3, b: Vec3) -> bool {
    a.to_array().map(f32::to_bits) == b.to_array().map(f32::to_bits)
}

/// All parts of a scene, each with its BVH.
#[derive(Debug, Clone)]
pub struct SceneGeometry {
    pub parts: Vec<PartGeometry>,
    /// One 4-wide BVH over the triangles of all parts, for the ray caster.
    pub(crate) rays: wide::RayBvh,
}

impl SceneGeometry {
    /// Build from `(name, vertices, faces)` per part. Parts are built in parallel; the result
    /// does not depend on the thread count.
    pub fn new(parts: Vec<(String, Vec<Vec3>, Vec<[u32; 3]>)>) -> Result<Self> {
        let parts = parts
            .into_par_iter()
            .map(|(n, v, f)| PartGeometry::new(&n, v, f))
            .collect::<Result<Vec<_>>>()?;
        let rays = wide::RayBvh::new(&parts)?;
        Ok(SceneGeometry { parts, rays })
    }

    /// Closest hit of every ray over all parts; rays with `|d| = 0` or non-finite input miss.
    /// Hits are at distances `t ∈ [0, max_distance]` along the normalised direction. Runs of
    /// consecutive rays with the same origin are traversed as bundles (same hits, bit for bit).
    pub fn raycast(
        &self,
        origins: &[Vec3],
        directions: &[Vec3],
        max_distance: f32,
    ) -> Result<Vec<RayHit>> {
        if origins.len() != directions.len() {
            return Err(Error::input(format!(
                "raycast: {} origins but {} directions",
                origins.len(),
                directions.len()
            )));
        }
        check_max_distance(max_distance)?;
        let same = origins.windows(2).map(|w| same_bits(w[0], w[1]));
        let segs = bundle::segments(origins.len(), same);
        let mut out = vec![RayHit::MISS; origins.len()];
        let mut items = Vec::with_capacity(segs.len());
        let mut rest = &mut out[..];
        for &seg in &segs {
            let (item, tail) = rest.split_at_mut(seg.len);
            items.push((seg, item));
            rest = tail;
        }
        items
            .into_par_iter()
            .for_each_init(bundle::RayScratch::default, |sc, (seg, item)| {
                bundle::cast_segment(
                    self,
                    seg,
                    |i| origins[i],
                    |i| directions[i],
                    max_distance,
                    sc,
                    |k, h| item[k] = *h,
                );
            });
        Ok(out)
    }

    /// [`Self::raycast`] on flat row-major `(n, 3)` origins and directions, the hits as
    /// columns (what the Python binding returns): no intermediate copies of the rays or hits
    /// (but for a bundle's own buffers).
    pub fn raycast_columns(
        &self,
        origins: &[f32],
        directions: &[f32],
        max_distance: f32,
    ) -> Result<RayColumns> {
        if origins.len() != directions.len() || origins.len() % 3 != 0 {
            return Err(Error::input(format!(
                "raycast: {} origin and {} direction coordinates (expected two (n, 3) arrays)",
                origins.len(),
                directions.len()
            )));
        }
        check_max_distance(max_distance)?;
        let n = origins.len() / 3;
        let at = |a: &[f32], i: usize| Vec3::from_slice(&a[3 * i..3 * i + 3]);
        let o3 = origins.chunks_exact(3);
        let same = o3
            .clone()
            .zip(o3.skip(1))
            .map(|(a, b)| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
        let segs = bundle::segments(n, same);
        let mut out = RayColumns {
            t: vec![0.0; n],
            part: vec![0; n],
            triangle: vec![0; n],
            point: vec![0.0; 3 * n],
        };
        let mut items = Vec::with_capacity(segs.len());
        let (mut t, mut p, mut f, mut pt) = (
            &mut out.t[..],
            &mut out.part[..],
            &mut out.triangle[..],
            &mut out.point[..],
        );
        for &seg in &segs {
            let (t0, t1) = t.split_at_mut(seg.len);
            let (p0, p1) = p.split_at_mut(seg.len);
            let (f0, f1) = f.split_at_mut(seg.len);
            let (pt0, pt1) = pt.split_at_mut(3 * seg.len);
            items.push((seg, t0, p0, f0, pt0));
            (t, p, f, pt) = (t1, p1, f1, pt1);
        }
        items.into_par_iter().for_each_init(
            bundle::RayScratch::default,
            |sc, (seg, t, p, f, pt)| {
                bundle::cast_segment(
                    self,
                    seg,
                    |i| at(origins, i),
                    |i| at(directions, i),
                    max_distance,
                    sc,
                    |k, h| {
                        (t[k], p[k], f[k]) = (h.t, h.part, h.triangle);
                        pt[3 * k..3 * k + 3].copy_from_slice(&h.point.to_array());
                    },
                );
            },
        );
        Ok(out)
    }

    /// Closest hits of rays that share one origin, `origin + t·directions[i]`, into `out`
    /// (cleared first): the hits of [`Self::raycast_one`] on each ray, bit for bit, traversed
    /// in packets of neighbouring directions (for kernels that cast a cone per pose inside a
    /// parallel loop).
    pub fn raycast_bundle(
        &self,
        origin: Vec3,
        directions: &[Vec3],
        max_distance: f32,
        out: &mut Vec<RayHit>,
    ) {
        thread_local! {
            static SCRATCH: std::cell::RefCell<bundle::BundleScratch> =
                std::cell::RefCell::new(bundle::BundleScratch::default());
        }
        out.clear();
        out.resize(directions.len(), RayHit::MISS);
        SCRATCH.with_borrow_mut(|sc| {
            bundle::cast_bundle(self, origin, directions, max_distance, sc, out)
        });
    }

    /// Closest hit of one ray (for kernels that cast their own rays inside a parallel loop).
    pub fn raycast_one(&self, origin: Vec3, direction: Vec3, max_distance: f32) -> RayHit {
        thread_local! {
            static STACK: std::cell::RefCell<raycast::Stack> = const {
                std::cell::RefCell::new(Vec::new())
            };
        }
        STACK.with_borrow_mut(|st| raycast::cast(self, origin, direction, max_distance, st))
    }

    /// Closest surface point of one query point among surfaces within `max_distance` (a miss,
    /// `part == -1`, when there is none): for kernels that query inside a parallel loop.
    pub fn closest_within(&self, point: Vec3, max_distance: f32) -> ClosestHit {
        closest::closest_within(self, point, max_distance)
    }

    /// Closest surface point of every query point over all parts. Each query starts from the
    /// previous point's triangle (a body's samples along a bone are neighbours): the same hits
    /// as separate queries, bit for bit ([`closest::closest_seeded`]), at any thread count.
    pub fn closest_points(&self, points: &[Vec3]) -> Vec<ClosestHit> {
        points
            .par_iter()
            .with_min_len(64)
            .map_init(
                || None,
                |seed, &p| {
                    let (hit, next) = closest::closest_seeded(self, p, f32::INFINITY, *seed);
                    if next.is_some() {
                        *seed = next;
                    }
                    hit
                },
            )
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_triangle_part_builds() {
        let g =
            PartGeometry::new("tri", vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]).unwrap();
        assert_eq!(g.nodes.len(), 1);
        assert_eq!(g.nodes[0].count, 1);
    }
}
