//! The body volume against the scene: capsule samples along the bones, their signed distance
//! to the furniture and to the floor plane, and the outward direction that pushes them free.

use glam::{DVec3, Vec3};

use crate::scene::SceneGeometry;

/// One capsule of the body volume: the bone `parent → child` and its radius (m). Against the
/// floor plane the capsule counts with `floor_radius` (0 for leg bones: their axis must stay
/// above the floor, a sole is thinner than its capsule).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub parent: usize,
    pub child: usize,
    pub radius: f32,
    pub floor_radius: f32,
}

/// A point on a bone axis: `(1 − t)·parent + t·child`, with its capsule's radii.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    pub(crate) parent: usize,
    pub(crate) child: usize,
    pub(crate) t: f64,
    pub(crate) radius: f64,
    pub(crate) floor_radius: f64,
}

/// Samples every `spacing` metres (at least both ends) along each capsule of bone length
/// `|offset[child]|`.
pub(crate) fn samples(capsules: &[Capsule], offsets: &[DVec3], spacing: f64) -> Vec<Sample> {
    let mut out = Vec::new();
    for c in capsules {
        let len = offsets[c.child].length();
        let k = ((len / spacing).ceil() as usize).max(1);
        for i in 0..=k {
            out.push(Sample {
                parent: c.parent,
                child: c.child,
                t: i as f64 / k as f64,
                radius: c.radius as f64,
                floor_radius: c.floor_radius as f64,
            });
        }
    }
    out
}

/// Parity directions (not axis-aligned, so that they rarely run along a face) and the most
/// crossings followed per ray: those of the penetration metric
/// (`manipret.report.volume._PARITY_DIRECTIONS`, `_PARITY_HITS`).
const PARITY: [[f64; 3]; 3] = [
    [0.267, 0.873, 0.408],
    [-0.802, -0.267, 0.535],
    [0.408, -0.535, -0.740],
];
const PARITY_HITS: usize = 24;
/// A point whose rays leave an open part in at least this many [`escape_directions`]
/// without crossing it is outside it, whatever the parity says (the metric's
/// `_ESCAPES_OUTSIDE`).
pub(crate) const ESCAPES_OUTSIDE: usize = 2;

/// The metric's 9 escape directions (`manipret.report.volume._escape_directions`, computed
/// the same way in float64): the axes and cube diagonals that do not point down, turned
/// slightly off the axes. None points down: real furniture meshes are often open underneath.
pub fn escape_directions() -> Vec<DVec3> {
    let mut raw: Vec<DVec3> = Vec::with_capacity(14);
    for s in [1.0, -1.0] {
        raw.extend([DVec3::X * s, DVec3::Y * s, DVec3::Z * s]);
    }
    let r3 = 3.0f64.sqrt();
    for x in [-1.0, 1.0] {
        for y in [-1.0, 1.0] {
            for z in [-1.0, 1.0] {
                raw.push(DVec3::new(x / r3, y / r3, z / r3));
            }
        }
    }
    let turn = DVec3::new(0.031, 0.017, -0.023);
    raw.into_iter()
        .map(|d| d + turn)
        .filter(|d| d.y > -0.1)
        .map(|d| d / (d.x * d.x + d.y * d.y + d.z * d.z).sqrt())
        .collect()
}

/// A ray from `p` along `d` through the whole scene (as the metric's `_march`: a float64
/// origin stepped 1e-4 m past each hit, cast in float32, at most [`PARITY_HITS`] hits of any
/// part): how many surfaces of `part` it crosses (with `first`, it stops at the first one),
/// and whether it left the scene.
fn march(scene: &SceneGeometry, p: Vec3, part: i32, d: DVec3, first: bool) -> (usize, bool) {
    let mut o = p.as_dvec3();
    let df = d.as_vec3();
    let mut count = 0;
    for _ in 0..PARITY_HITS {
        let h = scene.raycast_one(o.as_vec3(), df, f32::INFINITY);
        if h.part < 0 {
            return (count, true);
        }
        o = h.point.as_dvec3() + 1e-4 * d;
        if h.part == part {
            count += 1;
            if first {
                break;
            }
        }
    }
    (count, false)
}

/// Is `p` inside open part `part` of `scene`, by the metric's rule
/// (`manipret.report.volume._trusted_sign`)? The parity of ray crossings says so (majority of
/// the three [`PARITY`] directions) and the point does not see out of the part, upward or
/// sideways, in [`ESCAPES_OUTSIDE`] or more of the [`escape_directions`] (parity misleads on
/// single-sided shells: a layered cushion whose top faces down). Only used for open parts,
/// whose face normals do not define an inside.
pub(crate) fn inside_open_part(scene: &SceneGeometry, p: Vec3, part: i32) -> bool {
    let votes: usize = PARITY
        .iter()
        .map(|&d| march(scene, p, part, DVec3::from(d), false).0 % 2)
        .sum();
    if votes < 2 {
        return false;
    }
    let mut escapes = 0;
    for d in escape_directions() {
        escapes += march(scene, p, part, d, true).1 as usize;
        if escapes >= ESCAPES_OUTSIDE {
            return false;
        }
    }
    true
}

/// Signed distance (m, negative inside) of `p` to the nearest furniture surface within
/// `reach`, and the unit direction in which it grows; `None` when nothing is that near.
/// On an open part the sign is the metric's (behind the nearest face and inside by
/// [`inside_open_part`]), and next to a two-sided face ([`TriMesh::two_sided`](crate::scene::TriMesh::two_sided)),
/// where the face says nothing, by [`inside_open_part`] alone.
pub(crate) fn surface_distance(
    scene: &SceneGeometry,
    p: DVec3,
    reach: f64,
) -> Option<(f64, DVec3)> {
    let pf = p.as_vec3();
    let h = scene.closest_within(pf, reach as f32);
    if h.part < 0 {
        return None;
    }
    let mut d = h.signed_distance as f64;
    let mesh = &scene.parts[h.part as usize].mesh;
    if !mesh.closed && (d < 0.0 || mesh.two_sided[h.triangle as usize]) {
        let inside = inside_open_part(scene, pf, h.part);
        d = if inside { -d.abs() } else { d.abs() };
    }
    let away = p - h.point.as_dvec3();
    let len = away.length();
    let dir = if len > 1e-6 {
        away / len
    } else {
        h.normal.as_dvec3()
    };
    // Inside, the distance grows toward the surface (and beyond it).
    Some(if d < 0.0 { (d, -dir) } else { (d, dir) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A single-sided square sheet at height `y` (m), half-size `half`, its normal up or down.
    fn sheet(y: f32, half: f32, normal_up: bool) -> SceneGeometry {
        let v = vec![
            Vec3::new(-half, y, -half),
            Vec3::new(half, y, -half),
            Vec3::new(half, y, half),
            Vec3::new(-half, y, half),
        ];
        let f = if normal_up {
            vec![[0, 2, 1], [0, 3, 2]]
        } else {
            vec![[0, 1, 2], [0, 2, 3]]
        };
        SceneGeometry::new(vec![("seat".into(), v, f)]).unwrap()
    }

    #[test]
    fn escape_directions_are_the_metrics() {
        let d = escape_directions();
        assert_eq!(d.len(), 9);
        for v in &d {
            assert!((v.length() - 1.0).abs() < 1e-12 && v.y > -0.1);
        }
        // The first (+x turned) and last (+x+y+z diagonal turned), as the metric computes them.
        let a = DVec3::new(1.031, 0.017, -0.023);
        assert!((d[0] - a / a.length()).length() < 1e-15);
        let r = 1.0 / 3.0f64.sqrt();
        let b = DVec3::new(r + 0.031, r + 0.017, r - 0.023);
        assert!((d[8] - b / b.length()).length() < 1e-15);
    }

    #[test]
    fn a_point_above_a_flipped_cushion_sheet_is_outside() {
        // The sheet faces down: the face normal says "behind", two of the three parity rays
        // cross it once, but the point sees out upward and sideways: outside, 3.6 cm up.
        let s = sheet(0.744, 0.2, false);
        let p = Vec3::new(0.0, 0.78, 0.0);
        let votes: usize = PARITY
            .iter()
            .map(|&d| march(&s, p, 0, DVec3::from(d), false).0 % 2)
            .sum();
        assert!(votes >= 2, "parity alone would call it inside");
        assert!(s.closest_within(p, 0.1).signed_distance < 0.0);
        assert!(!inside_open_part(&s, p, 0));
        let (d, dir) = surface_distance(&s, p.as_dvec3(), 0.1).unwrap();
        assert!((d - 0.036).abs() < 1e-4, "{d}");
        assert!(dir.y > 0.99, "pushed up, away from the sheet: {dir}");
    }

    /// A 60 × 40 × 60 cm box whose every face has a back-to-back twin (an open part by the
    /// closed-mesh test), the twins listed before or after the outward faces.
    fn doubled_box(twins_first: bool) -> (SceneGeometry, Vec3, Vec3) {
        let (v, f) = crate::scene::test_cube();
        let v: Vec<Vec3> = v.iter().map(|&p| p * Vec3::new(0.6, 0.4, 0.6)).collect();
        let back: Vec<[u32; 3]> = f.iter().map(|&[a, b, c]| [a, c, b]).collect();
        let faces = if twins_first {
            [back, f].concat()
        } else {
            [f, back].concat()
        };
        let s = SceneGeometry::new(vec![("cabinet".into(), v, faces)]).unwrap();
        (s, Vec3::ZERO, Vec3::new(0.6, 0.4, 0.6))
    }

    #[test]
    fn the_side_of_a_two_sided_face_does_not_depend_on_which_twin_is_nearest() {
        // 1 cm inside and 1 cm outside each wall but the bottom, on a grid over the wall: the
        // signed distance is -1 / +1 cm whichever twin the closest-point query meets first
        // (the face normal of the nearest twin had decided it: a sample 6.5 mm inside the
        // island counter's double-faced panel was outside or inside by 36 um of its start).
        for twins_first in [false, true] {
            let (s, lo, hi) = doubled_box(twins_first);
            let mesh = &s.parts[0].mesh;
            assert!(!mesh.closed && mesh.two_sided.iter().all(|&t| t));
            let mid = (lo + hi) / 2.0;
            for axis in [0usize, 1, 2] {
                for side in [-1.0f32, 1.0] {
                    if axis == 1 && side < 0.0 {
                        continue; // the bottom: the inside test looks up and sideways only
                    }
                    let wall = if side > 0.0 { hi[axis] } else { lo[axis] };
                    for (a, b) in [(0.3f32, 0.3f32), (0.2, 0.7), (0.8, 0.4), (0.6, 0.55)] {
                        let mut p = mid;
                        let others: Vec<usize> = (0..3).filter(|&k| k != axis).collect();
                        p[others[0]] = lo[others[0]] + a * (hi[others[0]] - lo[others[0]]);
                        p[others[1]] = lo[others[1]] + b * (hi[others[1]] - lo[others[1]]);
                        for (off, want) in [(-0.01f32, -0.01f64), (0.01, 0.01)] {
                            p[axis] = wall + side * off;
                            let (d, _) = surface_distance(&s, p.as_dvec3(), 0.1).unwrap();
                            assert!(
                                (d - want).abs() < 1e-4,
                                "twins first {twins_first}, axis {axis} side {side} at {p}: {d}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_point_inside_an_open_bottomed_box_stays_inside() {
        // A box with no bottom face (an upholstered base): rays down leave, the others cross.
        let (v, f) = crate::scene::test_cube();
        let v: Vec<Vec3> = v.iter().map(|&p| p * Vec3::new(0.6, 0.4, 0.6)).collect();
        let open: Vec<[u32; 3]> = f
            .into_iter()
            .filter(|t| {
                let [a, b, c] = t.map(|i| v[i as usize]);
                (b - a).cross(c - a).normalize().y > -0.5
            })
            .collect();
        let s = SceneGeometry::new(vec![("base".into(), v.clone(), open)]).unwrap();
        let lo = v.iter().fold(Vec3::INFINITY, |m, &p| m.min(p));
        let hi = v.iter().fold(Vec3::NEG_INFINITY, |m, &p| m.max(p));
        let mid = (lo + hi) / 2.0;
        assert!(inside_open_part(&s, mid, 0));
        let (d, _) = surface_distance(&s, mid.as_dvec3(), 0.5).unwrap();
        assert!((d + 0.2).abs() < 1e-4, "{d}");
    }
}
