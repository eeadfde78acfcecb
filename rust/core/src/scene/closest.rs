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
    /// The leaf slot of `face` in its part's BVH.
    slot: u32,
}

/// A triangle to start a query from: `(part, leaf slot)` of an earlier query's hit.
pub(crate) type Seed = (i32, u32);

/// Whether the candidate `(d2, part, face)` comes before `best`: the nearest, ties to the
/// lower part, then to the lower face (what visiting the parts in order and each part's
/// triangles nearest first finds, whatever the start).
fn before(d2: f32, part: i32, face: i32, best: &Best) -> bool {
    d2 < best.d2 || (d2 == best.d2 && (part < best.part || (part == best.part && face < best.face)))
}

/// Triangle in leaf slot `k` of part `pi` (`g`) as a candidate for the point `p`: `best`
/// becomes it when it comes [`before`] `best`.
fn offer(g: &PartGeometry, pi: i32, k: usize, p: Vec3, best: &mut Best) {
    let t = &g.tris[3 * k..3 * k + 3];
    let (q, feat) = closest_on_triangle(p, t[0].into(), t[1].into(), t[2].into());
    let d2 = (q - p).length_squared();
    let face = g.order[k] as i32;
    if before(d2, pi, face, best) {
        *best = Best {
            d2,
            part: pi,
            face,
            point: q,
            feature: feat,
            slot: k as u32,
        };
    }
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
                offer(g, pi, k as usize, p, best);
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

#[cfg(test)]
pub(super) fn closest(scene: &SceneGeometry, p: Vec3) -> ClosestHit {
    closest_within(scene, p, f32::INFINITY)
}

/// [`closest_within`] starting from the triangle `seed` (a neighbouring query point's hit:
/// a near candidate at once, so the traversal prunes boxes farther than it from the start,
/// other parts' whole trees too). The same hit as without a seed, bit for bit: the hit is the
/// first candidate in the order of [`before`] wherever the search starts. Returns the hit
/// and its triangle as the next query's seed (None for a miss).
pub(super) fn closest_seeded(
    scene: &SceneGeometry,
    p: Vec3,
    max_distance: f32,
    seed: Option<Seed>,
) -> (ClosestHit, Option<Seed>) {
    let mut best = Best {
        d2: max_distance * max_distance,
        part: -1,
        face: -1,
        point: Vec3::ZERO,
        feature: FACE,
        slot: 0,
    };
    if let (true, Some((pi, k))) = (p.is_finite(), seed) {
        if let Some(g) = scene.parts.get(pi as usize) {
            let k = k as usize;
            if g.tris.get(3 * k..3 * k + 3).is_some() {
                offer(g, pi, k, p, &mut best);
            }
        }
    }
    let hit = search(scene, p, best);
    (hit.0, hit.1)
}

/// The closest surface point of `p` among surfaces within `max_distance` of it (a miss
/// beyond): the traversal prunes every box farther than that.
pub(super) fn closest_within(scene: &SceneGeometry, p: Vec3, max_distance: f32) -> ClosestHit {
    closest_seeded(scene, p, max_distance, None).0
}

/// Every part's search from `best` (a start candidate, or the bound alone), and the hit.
fn search(scene: &SceneGeometry, p: Vec3, mut best: Best) -> (ClosestHit, Option<Seed>) {
    let miss = ClosestHit {
        distance: f32::INFINITY,
        signed_distance: f32::INFINITY,
        part: -1,
        triangle: -1,
        point: Vec3::splat(f32::NAN),
        normal: Vec3::splat(f32::NAN),
    };
    if !p.is_finite() {
        return (miss, None);
    }
    for (pi, g) in scene.parts.iter().enumerate() {
        closest_in_part(g, pi as i32, p, &mut best);
    }
    if best.part < 0 {
        return (miss, None);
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
    let hit = ClosestHit {
        distance,
        signed_distance,
        part: best.part,
        triangle: best.face,
        point: best.point,
        normal: m.face_normals[f],
    };
    (hit, Some((best.part, best.slot)))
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

    /// Two cubes side by side and a finely split sheet (many leaves): seeded queries from
    /// every triangle of every part give the unseeded hit bit for bit, ties between the
    /// parts (points midway between the cubes) included.
    #[test]
    fn seeded_queries_give_the_unseeded_hit() {
        let (v, f) = cube();
        let shifted: Vec<Vec3> = v.iter().map(|p| *p + Vec3::new(2.0, 0.0, 0.0)).collect();
        let n = 12;
        let mut sv = Vec::new();
        let mut sf = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                let (x, z) = (i as f32 / n as f32, j as f32 / n as f32);
                sv.push(Vec3::new(
                    3.0 * x - 0.5,
                    -0.3 + 0.1 * (7.0 * x).sin(),
                    2.0 * z - 0.5,
                ));
            }
        }
        for i in 0..n as u32 {
            for j in 0..n as u32 {
                let a = i * (n as u32 + 1) + j;
                sf.push([a, a + 1, a + n as u32 + 2]);
                sf.push([a, a + n as u32 + 2, a + n as u32 + 1]);
            }
        }
        let s = SceneGeometry::new(vec![
            ("a".into(), v, f.clone()),
            ("b".into(), shifted, f),
            ("sheet".into(), sv, sf),
        ])
        .unwrap();
        let mut seeds = vec![None];
        for (pi, g) in s.parts.iter().enumerate() {
            seeds.extend((0..g.order.len() as u32).map(|k| Some((pi as i32, k))));
        }
        let mut pts = vec![Vec3::new(1.5, 0.5, 0.5), Vec3::new(1.5, 0.25, 0.75)];
        for i in 0..9 {
            for j in 0..7 {
                for k in 0..5 {
                    pts.push(Vec3::new(
                        i as f32 * 0.45 - 0.6,
                        j as f32 * 0.3 - 0.4,
                        k as f32 * 0.4 - 0.3,
                    ));
                }
            }
        }
        let bits = |h: &ClosestHit| {
            (
                h.distance.to_bits(),
                h.signed_distance.to_bits(),
                h.part,
                h.triangle,
                h.point.to_array().map(f32::to_bits),
                h.normal.to_array().map(f32::to_bits),
            )
        };
        for p in &pts {
            let want = closest(&s, *p);
            for &seed in &seeds {
                let (got, next) = closest_seeded(&s, *p, f32::INFINITY, seed);
                assert_eq!(bits(&got), bits(&want), "{p:?} from {seed:?}");
                assert_eq!(next.map(|(pi, _)| pi), Some(want.part));
            }
        }
        // Midway between the cubes the first part wins the tie, from either cube's seed.
        assert_eq!(closest(&s, pts[0]).part, 0);
        let got: Vec<_> = s.closest_points(&pts).iter().map(bits).collect();
        let want: Vec<_> = pts.iter().map(|p| bits(&closest(&s, *p))).collect();
        assert_eq!(got, want);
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
