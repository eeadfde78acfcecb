//! The 4-wide BVH that the ray caster traverses, collapsed from the padded BVH2.
//!
//! Each [`Node4`] holds the padded boxes of up to four children in SoA form (one `Vec4` per
//! axis and side), so one ray tests all four boxes with a handful of SSE operations. The
//! triangles of every BVH2 leaf are stored in [`Tri4`] packets of four, corner by corner and
//! axis by axis, so the watertight test runs on four triangles at once. Only the layout
//! changes: the boxes are the BVH2's padded boxes and the triangles the same `f32` corners,
//! so the traversal stays conservative and the hits stay those of the scalar test.

use glam::{Vec3A, Vec4};

use super::{padded_bvh, Node, PartGeometry, RAY_BUILD};
use crate::error::{Error, Result};

/// Marks an unused child slot (`count`) or a padding lane of a packet (`slot`).
pub(crate) const EMPTY: u32 = u32::MAX;

/// Four children: boxes `lo[axis]`, `hi[axis]` (lane = child), and per child either an inner
/// node (`count == 0`, node index `child`), a leaf (`count` packets from `child`) or nothing
/// (`count == EMPTY`, box empty).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Node4 {
    pub lo: [Vec4; 3],
    pub hi: [Vec4; 3],
    pub child: [u32; 4],
    pub count: [u32; 4],
    /// Bit per lane in use (the others have `count == EMPTY`).
    pub valid: u32,
}

/// Four triangles: `v[corner][axis]`, lane = triangle; `slot[lane]` is the triangle's leaf
/// slot (index into `PartGeometry::order` and `tris`), `EMPTY` on padding lanes (NaN corners).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tri4 {
    pub v: [[Vec4; 3]; 3],
    pub slot: [u32; 4],
}

/// The ray caster's BVH: one tree over the triangles of all parts (a ray walks one tree, not
/// one per part; parts that overlap, a chair under a desk, cost nothing extra).
#[derive(Debug, Clone)]
pub(crate) struct RayBvh {
    /// The padded box of everything (the BVH2 root).
    pub root: Node,
    pub wide: Vec<Node4>,
    pub packets: Vec<Tri4>,
    /// Per leaf slot: the triangle's corners at `3k..3k+3`, and its (part, face).
    pub tris: Vec<Vec3A>,
    pub ids: Vec<(i32, i32)>,
}

impl RayBvh {
    pub fn new(parts: &[PartGeometry]) -> Result<Self> {
        let mut corners = Vec::new();
        let mut ids = Vec::new();
        for (pi, g) in parts.iter().enumerate() {
            for f in 0..g.mesh.faces.len() {
                corners.push(g.mesh.triangle(f));
                ids.push((pi as i32, f as i32));
            }
        }
        if corners.is_empty() {
            return Ok(RayBvh {
                root: Node {
                    min: Vec3A::INFINITY,
                    max: Vec3A::NEG_INFINITY,
                    first: 0,
                    count: 0,
                },
                wide: Vec::new(),
                packets: Vec::new(),
                tris: Vec::new(),
                ids: Vec::new(),
            });
        }
        let (nodes, order) = padded_bvh(&corners, RAY_BUILD);
        if order.len() != corners.len() || nodes.is_empty() {
            return Err(Error::compute(format!(
                "scene: BVH build returned {} primitives for {} triangles",
                order.len(),
                corners.len()
            )));
        }
        let tris: Vec<Vec3A> = order
            .iter()
            .flat_map(|&i| corners[i as usize].map(Vec3A::from))
            .collect();
        let ids = order.iter().map(|&i| ids[i as usize]).collect();
        let (wide, packets) = collapse(&nodes, &tris);
        Ok(RayBvh {
            root: nodes[0],
            wide,
            packets,
            tris,
            ids,
        })
    }
}

fn area(n: &Node) -> f32 {
    let e = (n.max - n.min).max(Vec3A::ZERO);
    e.x * e.y + e.y * e.z + e.z * e.x
}

/// The wide BVH of a BVH2 (`nodes`, root 0) whose leaves point into `tris` (3 corners per
/// leaf slot): `(nodes, packets)`, root node 0.
pub(crate) fn collapse(nodes: &[Node], tris: &[Vec3A]) -> (Vec<Node4>, Vec<Tri4>) {
    let mut out = Vec::with_capacity(nodes.len() / 2 + 1);
    let mut packets = Vec::with_capacity(tris.len() / 9 + 1);
    build(nodes, tris, 0, &mut out, &mut packets);
    (out, packets)
}

/// Emits the wide node for BVH2 node `n` (an inner node, or a leaf root of a tiny part).
fn build(nodes: &[Node], tris: &[Vec3A], n: usize, out: &mut Vec<Node4>, packets: &mut Vec<Tri4>) {
    let mut kids: Vec<usize> = if nodes[n].count > 0 {
        vec![n]
    } else {
        let f = nodes[n].first as usize;
        vec![f, f + 1]
    };
    // Open the inner child of largest area until there are four (SAH-style collapse).
    while kids.len() < 4 {
        let Some((i, _)) = kids
            .iter()
            .enumerate()
            .filter(|(_, &k)| nodes[k].count == 0)
            .max_by(|a, b| area(&nodes[*a.1]).total_cmp(&area(&nodes[*b.1])))
        else {
            break;
        };
        let f = nodes[kids[i]].first as usize;
        kids[i] = f;
        kids.insert(i + 1, f + 1);
    }
    let me = out.len();
    out.push(Node4 {
        lo: [Vec4::splat(f32::INFINITY); 3],
        hi: [Vec4::splat(f32::NEG_INFINITY); 3],
        child: [0; 4],
        count: [EMPTY; 4],
        valid: 0,
    });
    let (mut lo, mut hi) = ([[f32::INFINITY; 4]; 3], [[f32::NEG_INFINITY; 4]; 3]);
    let (mut child, mut count) = ([0u32; 4], [EMPTY; 4]);
    for (lane, &k) in kids.iter().enumerate() {
        let b = &nodes[k];
        for a in 0..3 {
            lo[a][lane] = b.min[a];
            hi[a][lane] = b.max[a];
        }
        if b.count > 0 {
            child[lane] = packets.len() as u32;
            count[lane] = leaf_packets(tris, b.first, b.count, packets);
        } else {
            child[lane] = out.len() as u32;
            count[lane] = 0;
            build(nodes, tris, k, out, packets);
        }
    }
    out[me] = Node4 {
        lo: lo.map(Vec4::from_array),
        hi: hi.map(Vec4::from_array),
        child,
        count,
        valid: (1 << kids.len()) - 1,
    };
}

/// Packs leaf slots `first..first + count` into packets of four; returns the packet count.
fn leaf_packets(tris: &[Vec3A], first: u32, count: u32, packets: &mut Vec<Tri4>) -> u32 {
    let slots: Vec<u32> = (first..first + count).collect();
    for group in slots.chunks(4) {
        let mut v = [[[f32::NAN; 4]; 3]; 3];
        let mut slot = [EMPTY; 4];
        for (lane, &k) in group.iter().enumerate() {
            slot[lane] = k;
            for (corner, vc) in v.iter_mut().enumerate() {
                let p = tris[3 * k as usize + corner];
                for a in 0..3 {
                    vc[a][lane] = p[a];
                }
            }
        }
        packets.push(Tri4 {
            v: v.map(|c| c.map(Vec4::from_array)),
            slot,
        });
    }
    slots.len().div_ceil(4) as u32
}

#[cfg(test)]
mod tests {
    use super::super::mesh::tests::cube;
    use super::*;

    #[test]
    fn every_triangle_lands_in_one_packet_lane() {
        let (v, f) = cube();
        let scene = super::super::SceneGeometry::new(vec![("cube".into(), v, f)]).unwrap();
        let g = &scene.rays;
        let mut seen: Vec<u32> = g
            .packets
            .iter()
            .flat_map(|p| p.slot)
            .filter(|&s| s != EMPTY)
            .collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..12).collect::<Vec<_>>());
        // Every leaf child's box holds its triangles.
        for n in &g.wide {
            for lane in 0..4 {
                if n.count[lane] == 0 || n.count[lane] == EMPTY {
                    continue;
                }
                let c = n.child[lane] as usize;
                for p in &g.packets[c..c + n.count[lane] as usize] {
                    for (l, &s) in p.slot.iter().enumerate() {
                        if s == EMPTY {
                            continue;
                        }
                        for corner in 0..3 {
                            for a in 0..3 {
                                let x = p.v[corner][a][l];
                                assert!(n.lo[a][lane] <= x && x <= n.hi[a][lane]);
                            }
                        }
                    }
                }
            }
        }
    }
}
