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

/// Unit, not axis-aligned parity directions (those of the penetration metric).
const PARITY: [[f32; 3]; 3] = [
    [0.267, 0.873, 0.408],
    [-0.802, -0.267, 0.535],
    [0.408, -0.535, -0.740],
];
const PARITY_HITS: usize = 24;

/// Is `p` inside part `part` of `scene` by the parity of ray crossings (majority of three
/// directions)? Only used for open parts, whose face normals do not define an inside.
fn inside_by_parity(scene: &SceneGeometry, p: Vec3, part: i32) -> bool {
    let mut votes = 0;
    for d in PARITY {
        let d = Vec3::from(d).normalize();
        let mut o = p;
        let mut count = 0;
        for _ in 0..PARITY_HITS {
            let h = scene.raycast_one(o, d, f32::INFINITY);
            if h.part < 0 {
                break;
            }
            count += (h.part == part) as usize;
            o = h.point + 1e-4 * d;
        }
        votes += count % 2;
    }
    votes >= 2
}

/// Signed distance (m, negative inside) of `p` to the nearest furniture surface within
/// `reach`, and the unit direction in which it grows; `None` when nothing is that near.
pub(crate) fn surface_distance(
    scene: &SceneGeometry,
    closed: &[bool],
    p: DVec3,
    reach: f64,
) -> Option<(f64, DVec3)> {
    let pf = p.as_vec3();
    let h = scene.closest_within(pf, reach as f32);
    if h.part < 0 {
        return None;
    }
    let mut d = h.signed_distance as f64;
    if d < 0.0 && !closed[h.part as usize] && !inside_by_parity(scene, pf, h.part) {
        d = -d;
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
