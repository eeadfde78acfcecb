//! The three manipulation features of a pose (paper §2.1; definitions in
//! `python/manipret/features.py`): visual-field ratio of the task parts, mean head distance to
//! the visible task surface, and the vertically projected body area on the task surface.
//!
//! Batched over poses with rayon; each pose is computed on its own, so the result does not
//! depend on the thread count.

use glam::{Mat3, Vec2, Vec3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::scene::{RayHit, SceneGeometry};

/// Inputs shared by every pose of a batch.
pub struct FeatureSetup<'a> {
    /// Ray directions in the gaze frame (a cone around +Z), unit.
    pub cone: &'a [Vec3],
    /// Indices of the task parts in the scene.
    pub task_parts: &'a [i32],
    /// Bones as (parent, child) joint indices, and their capsule radii (m).
    pub bones: &'a [[u32; 2]],
    pub radii: &'a [f32],
    /// Centres of the task-surface cells (m) and the footprint of one cell (m²).
    pub cells: &'a [Vec3],
    pub cell_area: f32,
    pub max_distance: f32,
    pub no_hit_distance: f32,
}

/// Features of one pose: `[ratio, mean distance (m), area (m²)]`.
pub fn pose_features(
    scene: &SceneGeometry,
    setup: &FeatureSetup<'_>,
    head: Vec3,
    gaze_frame: Mat3,
    joints: &[Vec3],
) -> [f32; 3] {
    thread_local! {
        static RAYS: std::cell::RefCell<(Vec<Vec3>, Vec<RayHit>)> = Default::default();
    }
    let mut hits = 0usize;
    let mut sum = 0.0f64;
    RAYS.with_borrow_mut(|(dirs, cone_hits)| {
        dirs.clear();
        dirs.extend(setup.cone.iter().map(|&d| gaze_frame * d));
        // One bundle from the head: the hits of one ray at a time, bit for bit.
        scene.raycast_bundle(head, dirs, setup.max_distance, cone_hits);
        for h in cone_hits.iter() {
            if h.part >= 0 && setup.task_parts.contains(&h.part) {
                hits += 1;
                sum += h.t as f64;
            }
        }
    });
    let ratio = hits as f32 / setup.cone.len().max(1) as f32;
    let mean = if hits > 0 {
        (sum / hits as f64) as f32
    } else {
        setup.no_hit_distance
    };
    [ratio, mean, projected_area(setup, joints)]
}

/// Area of cells covered, seen from above, by a capsule that passes above them.
fn projected_area(setup: &FeatureSetup<'_>, joints: &[Vec3]) -> f32 {
    // Capsules as 2D segments (x, z) with the heights of their ends, and a bounding box each
    // so that most cells are rejected by a cheap test.
    struct Cap {
        a: Vec2,
        ab: Vec2,
        inv_l2: f32,
        ya: f32,
        dy: f32,
        r2: f32,
        lo: Vec2,
        hi: Vec2,
    }
    let caps: Vec<Cap> = setup
        .bones
        .iter()
        .zip(setup.radii)
        .map(|(&[p, c], &r)| {
            let (pa, pb) = (joints[p as usize], joints[c as usize]);
            let a = Vec2::new(pa.x, pa.z);
            let b = Vec2::new(pb.x, pb.z);
            let ab = b - a;
            Cap {
                a,
                ab,
                inv_l2: 1.0 / ab.length_squared().max(1e-12),
                ya: pa.y,
                dy: pb.y - pa.y,
                r2: r * r,
                lo: a.min(b) - Vec2::splat(r),
                hi: a.max(b) + Vec2::splat(r),
            }
        })
        .collect();
    let mut covered = 0usize;
    for cell in setup.cells {
        let q = Vec2::new(cell.x, cell.z);
        let hit = caps.iter().any(|c| {
            if q.cmplt(c.lo).any() || q.cmpgt(c.hi).any() {
                return false;
            }
            let t = ((q - c.a).dot(c.ab) * c.inv_l2).clamp(0.0, 1.0);
            let d2 = (q - (c.a + c.ab * t)).length_squared();
            d2 <= c.r2 && c.ya + t * c.dy >= cell.y
        });
        covered += hit as usize;
    }
    covered as f32 * setup.cell_area
}

/// Features of `n` poses: `heads (n)`, `gaze_frames (n)` (columns: x, y, gaze axis),
/// `joints (n·J)` row-major. Returns `n` feature triples.
pub fn manipulation_features(
    scene: &SceneGeometry,
    setup: &FeatureSetup<'_>,
    heads: &[Vec3],
    gaze_frames: &[Mat3],
    joints: &[Vec3],
) -> Result<Vec<[f32; 3]>> {
    let n = heads.len();
    if gaze_frames.len() != n || n == 0 && !joints.is_empty() || (n > 0 && joints.len() % n != 0) {
        return Err(Error::input(format!(
            "manipulation_features: {n} heads, {} gaze frames, {} joint positions",
            gaze_frames.len(),
            joints.len()
        )));
    }
    if setup.bones.len() != setup.radii.len() {
        return Err(Error::input(
            "manipulation_features: bones and radii differ in length",
        ));
    }
    let j = joints.len().checked_div(n).unwrap_or(0);
    if let Some(bad) = setup.bones.iter().flatten().find(|&&b| b as usize >= j) {
        return Err(Error::input(format!(
            "manipulation_features: bone joint {bad} out of range for {j} joints"
        )));
    }
    if let Some(bad) = setup
        .task_parts
        .iter()
        .find(|&&p| p < 0 || p as usize >= scene.parts.len())
    {
        return Err(Error::input(format!(
            "manipulation_features: task part {bad} out of range for {} parts",
            scene.parts.len()
        )));
    }
    Ok((0..n)
        .into_par_iter()
        .map(|i| {
            pose_features(
                scene,
                setup,
                heads[i],
                gaze_frames[i],
                &joints[i * j..(i + 1) * j],
            )
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slab() -> SceneGeometry {
        // A 1 m × 1 m desk top at y = 0.7, centred at the origin.
        let v = vec![
            Vec3::new(-0.5, 0.7, -0.5),
            Vec3::new(0.5, 0.7, -0.5),
            Vec3::new(0.5, 0.7, 0.5),
            Vec3::new(-0.5, 0.7, 0.5),
        ];
        SceneGeometry::new(vec![("desk".into(), v, vec![[0, 2, 1], [0, 3, 2]])]).unwrap()
    }

    #[test]
    fn looking_down_sees_the_desk_looking_up_does_not() {
        let scene = slab();
        let cone = [Vec3::Z];
        let cells: Vec<Vec3> = (0..10)
            .flat_map(|i| {
                (0..10).map(move |k| Vec3::new(-0.45 + 0.1 * i as f32, 0.7, -0.45 + 0.1 * k as f32))
            })
            .collect();
        let setup = FeatureSetup {
            cone: &cone,
            task_parts: &[0],
            bones: &[[0, 1]],
            radii: &[0.05],
            cells: &cells,
            cell_area: 0.01,
            max_distance: 4.0,
            no_hit_distance: 4.0,
        };
        let head = Vec3::new(0.0, 1.2, 0.0);
        // Gaze down: the frame maps +Z to -Y.
        let down = Mat3::from_cols(Vec3::X, Vec3::Z, -Vec3::Y);
        let up = Mat3::from_cols(Vec3::X, -Vec3::Z, Vec3::Y);
        let arm = [Vec3::new(-0.45, 0.8, 0.01), Vec3::new(0.45, 0.8, 0.01)];
        let f = manipulation_features(
            &scene,
            &setup,
            &[head, head],
            &[down, up],
            &[arm, arm].concat(),
        )
        .unwrap();
        assert_eq!(f[0][0], 1.0);
        assert!((f[0][1] - 0.5).abs() < 1e-5);
        assert_eq!(f[1][0], 0.0);
        assert_eq!(f[1][1], 4.0);
        // The arm covers one row of 10 cells (z = 0.05 is 4 cm away, z = -0.05 is 6 cm).
        assert!((f[0][2] - 0.10).abs() < 1e-6, "area {}", f[0][2]);
    }
}
