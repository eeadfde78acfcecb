//! Closest surface point over all parts, with a signed distance.
//!
//! Sign: the angle-weighted pseudonormal of the closest feature (face, edge or vertex;
//! Bærentzen & Aanæs, IEEE TVCG 2005). For a closed part this is exactly inside (negative) /
//! outside (positive). For an open part (most real furniture) it is the side of the nearest
//! surface: negative behind the face normals, consistent across edges and vertices.

use glam::{Vec3, Vec3A};

use super::{PartGeometry, SceneGeometry};

/// The nearest surface point. `part == -1` only for a non-finite query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestHit {
    pub distance: f32,
    pub signed_distance: f32,
    pub part: i32,
    pub triangle: i32,
    pub point: Vec3,
    /// Unit face normal of `triangle`.
    pub normal: Vec3,
}

/// Which feature of a triangle is nearest: vertex 0..3, edge 3..6 (01, 12, 20), face 6.
pub(crate) type Feature = u8;
pub(crate) const FACE: Feature = 6;

/// Ericson, Real-Time Collision Detection, §5.1.5, with the feature it ends in.
pub(crate) fn closest_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> (Vec3, Feature) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, 0);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, 1);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + v * ab, 3);
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, 2);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + w * ac, 5);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + w * (c - b), 4);
    }
    let denom = va + vb + vc;
    if denom == 0.0 || !denom.is_finite() {
        // Zero-area triangle not caught above: nearest of its three edges.
        let cands = [
            (closest_on_segment(p, a, b), 3),
            (closest_on_segment(p, b, c), 4),
            (closest_on_segment(p, c, a), 5),
        ];
        let mut best = cands[0];
        for cand in &cands[1..] {
            if (cand.0 - p).length_squared() < (best.0 - p).length_squared() {
                best = *cand;
            }
        }
        return best;
    }
    let inv = 1.0 / denom;
    (a + ab * (vb * inv) + ac * (vc * inv), FACE)
}

fn closest_on_segment(p: Vec3, a: Vec3, b: Vec3) -> Vec3 {
    let ab = b - a;
    let l2 = ab.length_squared();
    if l2 == 0.0 {
        return a;
    }
    a + ab * ((p - a).dot(ab) / l2).clamp(0.0, 1.0)
}

fn box_dist2(p: Vec3, min: Vec3A, max: Vec3A) -> f32 {
    let p = Vec3A::from(p);
    let d = (min - p).max(p - max).max(Vec3A::ZERO);
    d.length_squared()
}

struct Best {
    d2: f32,
    part: i32,
    face: i32,
    point: Vec3,
    feature: Feature,
}

fn closest_in_part(g: &PartGeometry, pi: i32, p: Vec3, best: &mut Best) {
    let mut stack: [(u32, f32); 128] = [(0, 0.0); 128];
    let mut sp = 0usize;
    stack[0] = (0, box_dist2(p, g.nodes[0].min, g.nodes[0].max));
    sp += 1;
    while sp > 0 {
        sp -= 1;
        let (ni, nd2) = stack[sp];
        if nd2 > best.d2 {
            continue;
        }
        let node = g.nodes[ni as usize];
        if node.count > 0 {
            for k in node.first..node.first + node.count {
                let k = k as usize;
                let t = &g.tris[3 * k..3 * k + 3];
                let (q, feat) = closest_on_triangle(p, t[0].into(), t[1].into(), t[2].into());
                let d2 = (q - p).length_squared();
                let face = g.order[k] as i32;
                if d2 < best.d2 || (d2 == best.d2 && best.part == pi && face < best.face) {
                    *best = Best {
                        d2,
                        part: pi,
                        face,
                        point: q,
                        feature: feat,
                    };
                }
            }
            continue;
        }
        let (l, r) = (node.first as usize, node.first as usize + 1);
        let dl = box_dist2(p, g.nodes[l].min, g.nodes[l].max);
        let dr = box_dist2(p, g.nodes[r].min, g.nodes[r].max);
        let mut push = |i: usize, d: f32| {
            if d <= best.d2 && sp < stack.len() {
                stack[sp] = (i as u32, d);
                sp += 1;
            }
        };
        if dl <= dr {
            push(r, dr);
            push(l, dl);
        } else {
            push(l, dl);
            push(r, dr);
        }
    }
}

pub(super) fn closest(scene: &SceneGeometry, p: Vec3) -> ClosestHit {
    closest_within(scene, p, f32::INFINITY)
}

/// [`closest`] among surfaces within `max_distance` of `p` (a miss beyond): the traversal
/// prunes every box farther than that.
pub(super) fn closest_within(scene: &SceneGeometry, p: Vec3, max_distance: f32) -> ClosestHit {
    let miss = ClosestHit {
        distance: f32::INFINITY,
        signed_distance: f32::INFINITY,
        part: -1,
        triangle: -1,
        point: Vec3::splat(f32::NAN),
        normal: Vec3::splat(f32::NAN),
    };
    if !p.is_finite() {
        return miss;
    }
    let mut best = Best {
        d2: max_distance * max_distance,
        part: -1,
        face: -1,
        point: Vec3::ZERO,
        feature: FACE,
    };
    for (pi, g) in scene.parts.iter().enumerate() {
        closest_in_part(g, pi as i32, p, &mut best);
    }
    if best.part < 0 {
        return miss;
    }
    let m = &scene.parts[best.part as usize].mesh;
    let f = best.face as usize;
    let pn = match best.feature {
        0..=2 => m.vertex_pn[f][best.feature as usize],
        3..=5 => m.edge_pn[f][best.feature as usize - 3],
        _ => m.face_normals[f],
    };
    let distance = best.d2.sqrt();
    let side = (p - best.point).dot(pn);
    let signed_distance = if side < 0.0 { -distance } else { distance };
    ClosestHit {
        distance,
        signed_distance,
        part: best.part,
        triangle: best.face,
        point: best.point,
        normal: m.face_normals[f],
    }
}

#[cfg(test)]
mod tests {
    use super::super::mesh::tests::cube;
    use super::*;

    #[test]
    fn cube_signed_distance_everywhere() {
        let (v, f) = cube();
        let s = SceneGeometry::new(vec![("cube".into(), v, f)]).unwrap();
        let mut pts = Vec::new();
        for i in 0..11 {
            for j in 0..11 {
                for k in 0..11 {
                    pts.push(Vec3::new(i as f32, j as f32, k as f32) * 0.2 - Vec3::splat(0.5));
                }
            }
        }
        for (p, h) in pts.iter().zip(s.closest_points(&pts)) {
            // Exact SDF of the box [0,1]^3.
            let q = (*p - Vec3::splat(0.5)).abs() - Vec3::splat(0.5);
            let sdf = q.max(Vec3::ZERO).length() + q.max_element().min(0.0);
            assert!(
                (h.signed_distance - sdf).abs() < 1e-5,
                "{p:?}: {} vs {sdf}",
                h.signed_distance
            );
            assert!(((h.point - *p).length() - h.distance).abs() < 1e-5);
        }
    }

    #[test]
    fn features() {
        let (a, b, c) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        assert_eq!(
            closest_on_triangle(Vec3::new(-1.0, -1.0, 0.0), a, b, c).1,
            0
        );
        assert_eq!(closest_on_triangle(Vec3::new(0.5, -1.0, 0.0), a, b, c).1, 3);
        assert_eq!(closest_on_triangle(Vec3::new(1.0, 1.0, 0.0), a, b, c).1, 4);
        let (q, feat) = closest_on_triangle(Vec3::new(0.2, 0.2, 1.0), a, b, c);
        assert_eq!(feat, FACE);
        assert!(q.abs_diff_eq(Vec3::new(0.2, 0.2, 0.0), 1e-6));
    }
}
