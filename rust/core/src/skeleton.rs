//! Skeleton, joint limits and forward kinematics.
//!
//! A joint's local rotation `q_j` acts after its rest offset: `G_j = G_parent(j) · T(offset_j) · R(q_j)`.
//! The root (joint 0) is placed by a per-pose root position: `G_0 = T(root) · T(offset_0) · R(q_0)`.
//!
//! Joint limits are boxes on the Euler angles `(x, y, z)` of the local rotation written as
//! `R = Rz(z) · Ry(y) · Rx(x)` (the ZYX order of CMU BVH files), in radians.

use glam::{EulerRot, Quat, Vec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{Error, Result};

/// Per-joint box limits on `(x, y, z)` Euler angles (radians, `R = Rz·Ry·Rx`).
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    pub lower: Vec<Vec3>,
    pub upper: Vec<Vec3>,
}

/// Euler angles `(x, y, z)` of `q` for `R = Rz(z)·Ry(y)·Rx(x)`.
pub fn quat_to_euler(q: Quat) -> Vec3 {
    let (z, y, x) = q.to_euler(EulerRot::ZYX);
    Vec3::new(x, y, z)
}

/// The rotation `Rz(e.z)·Ry(e.y)·Rx(e.x)`.
pub fn euler_to_quat(e: Vec3) -> Quat {
    Quat::from_euler(EulerRot::ZYX, e.z, e.y, e.x)
}

impl JointLimits {
    /// `q` projected into joint `j`'s box (by clamping its Euler angles).
    pub fn clamp(&self, j: usize, q: Quat) -> Quat {
        let (lo, hi) = (self.lower[j], self.upper[j]);
        // A free joint (full ±π box) needs no projection; skipping it avoids needless Euler
        // round trips near gimbal lock.
        if lo.cmple(Vec3::splat(-std::f32::consts::PI + 1e-6)).all()
            && hi.cmpge(Vec3::splat(std::f32::consts::PI - 1e-6)).all()
        {
            return q;
        }
        let e = quat_to_euler(q);
        let c = e.clamp(lo, hi);
        if c == e {
            q
        } else {
            euler_to_quat(c)
        }
    }

    /// How far (radians, ≥ 0) `q` lies outside joint `j`'s box: the largest per-angle excess.
    pub fn violation(&self, j: usize, q: Quat) -> f32 {
        let e = quat_to_euler(q);
        let below = (self.lower[j] - e).max(Vec3::ZERO);
        let above = (e - self.upper[j]).max(Vec3::ZERO);
        below.max(above).max_element()
    }
}

/// Largest `| |q|² − 1 |` (|q|² summed in f64) of a rotation that FK accepts as a unit
/// quaternion (the Python wrapper's `UNIT_TOLERANCE`).
pub const UNIT_TOLERANCE: f64 = 2e-3;
/// Largest absolute coordinate (m) of a root position that FK accepts (`MAX_COORDINATE`).
pub const MAX_COORDINATE: f32 = 1e5;
/// Most poses in one parallel leaf of the flat batched FK (~40 µs of work on one core).
pub const FK_LEAF_POSES: usize = 256;

/// `|q|²` of `q` (4 xyzw floats), summed in f64.
#[inline]
fn norm2(q: &[f32]) -> f64 {
    q.iter().map(|&x| f64::from(x) * f64::from(x)).sum()
}

/// `q` (4 xyzw floats) is a unit quaternion within [`UNIT_TOLERANCE`]; false for NaN.
#[inline]
fn is_unit(q: &[f32]) -> bool {
    (norm2(q) - 1.0).abs() <= UNIT_TOLERANCE
}

/// [`is_unit`] of `c` (4 xyzw floats), `q` being `Quat::from_slice(c)`: decided from
/// glam's f32 `|q|²` (off by under 1e-6 wherever it is near 1) unless that lies within
/// 1e-5 of the tolerance, where the f64 sum decides; so the same answer, at the cost of
/// one dot product.
#[inline]
fn is_unit_fast(q: Quat, c: &[f32]) -> bool {
    const SURE_IN: f32 = (UNIT_TOLERANCE - 1e-5) as f32;
    const SURE_OUT: f32 = (UNIT_TOLERANCE + 1e-5) as f32;
    let d = (q.length_squared() - 1.0).abs();
    // NaN fails both comparisons, as it fails `is_unit`.
    d <= SURE_IN || (d <= SURE_OUT && is_unit(c))
}

/// Every coordinate of `root` is within [`MAX_COORDINATE`]; false for NaN.
#[inline]
fn root_in_range(root: &[f32]) -> bool {
    root.iter().all(|x| x.abs() <= MAX_COORDINATE)
}

/// Why one pose of the flat FK input is refused (`rot` `J·4` xyzw floats, `root` 3), or
/// `None`: every rotation a unit quaternion within [`UNIT_TOLERANCE`] and every root
/// coordinate within [`MAX_COORDINATE`] (NaN and infinities fail both).
pub fn pose_error(rot: &[f32], root: &[f32]) -> Option<String> {
    if let Some(k) = rot.chunks_exact(4).position(|q| !is_unit(q)) {
        let n2 = norm2(&rot[4 * k..4 * k + 4]);
        return Some(format!(
            "joint {k}: rotation is not a unit quaternion (|q|² = {n2:.3})"
        ));
    }
    if !root_in_range(root) {
        return Some(format!(
            "root position {root:?} is not finite within {MAX_COORDINATE} m"
        ));
    }
    None
}

/// A joint hierarchy: parents come before children, joint 0 is the only root.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    parents: Vec<i32>,
    offsets: Vec<Vec3>,
    limits: JointLimits,
}

impl Skeleton {
    /// Checks the hierarchy: `parents[0] == -1`, `0 <= parents[j] < j` for every other joint,
    /// finite offsets, `lower <= upper`.
    pub fn new(parents: Vec<i32>, offsets: Vec<Vec3>, limits: JointLimits) -> Result<Self> {
        let n = parents.len();
        if n == 0 {
            return Err(Error::input("skeleton: no joints"));
        }
        if offsets.len() != n || limits.lower.len() != n || limits.upper.len() != n {
            return Err(Error::input(format!(
                "skeleton: {} parents but {} offsets, {} lower and {} upper limits",
                n,
                offsets.len(),
                limits.lower.len(),
                limits.upper.len()
            )));
        }
        if parents[0] != -1 {
            return Err(Error::input(
                "skeleton: joint 0 must be the root (parent -1)",
            ));
        }
        for (j, &p) in parents.iter().enumerate().skip(1) {
            if p < 0 || p as usize >= j {
                return Err(Error::input(format!(
                    "skeleton: joint {j} has parent {p}; parents must come before children"
                )));
            }
        }
        for (j, off) in offsets.iter().enumerate() {
            if !off.is_finite() {
                return Err(Error::input(format!(
                    "skeleton: joint {j} has a non-finite offset"
                )));
            }
            let (lo, hi) = (limits.lower[j], limits.upper[j]);
            if !lo.is_finite() || !hi.is_finite() || lo.cmpgt(hi).any() {
                return Err(Error::input(format!(
                    "skeleton: joint {j} has limits lower {lo} > upper {hi} or non-finite"
                )));
            }
        }
        Ok(Skeleton {
            parents,
            offsets,
            limits,
        })
    }

    pub fn len(&self) -> usize {
        self.parents.len()
    }
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }
    pub fn parents(&self) -> &[i32] {
        &self.parents
    }
    pub fn offsets(&self) -> &[Vec3] {
        &self.offsets
    }
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// World positions and rotations of one pose. `rotations.len() == self.len()`;
    /// the outputs must have the same length.
    pub fn forward_into(
        &self,
        rotations: &[Quat],
        root: Vec3,
        positions: &mut [Vec3],
        globals: &mut [Quat],
    ) {
        for j in 0..self.len() {
            let local = rotations[j];
            let p = self.parents[j];
            if p < 0 {
                positions[j] = root + self.offsets[j];
                globals[j] = local;
            } else {
                let p = p as usize;
                positions[j] = positions[p] + globals[p] * self.offsets[j];
                globals[j] = globals[p] * local;
            }
        }
    }

    /// World positions and rotations of one pose, as new vectors.
    pub fn forward(&self, rotations: &[Quat], root: Vec3) -> (Vec<Vec3>, Vec<Quat>) {
        let mut pos = vec![Vec3::ZERO; self.len()];
        let mut rot = vec![Quat::IDENTITY; self.len()];
        self.forward_into(rotations, root, &mut pos, &mut rot);
        (pos, rot)
    }

    /// Batched FK over `F` poses: `rotations` is `F·J` row-major, `roots` is `F`.
    /// Fills `positions` and `globals` (each `F·J`). Parallel over poses.
    pub fn forward_batch(
        &self,
        rotations: &[Quat],
        roots: &[Vec3],
        positions: &mut [Vec3],
        globals: &mut [Quat],
    ) -> Result<()> {
        let j = self.len();
        let f = roots.len();
        if rotations.len() != f * j || positions.len() != f * j || globals.len() != f * j {
            return Err(Error::input(format!(
                "forward: {} rotations for {f} poses of {j} joints",
                rotations.len()
            )));
        }
        positions
            .par_chunks_mut(j)
            .zip(globals.par_chunks_mut(j))
            .zip(rotations.par_chunks(j).zip(roots.par_iter()))
            .for_each(|((pos, glob), (rot, root))| self.forward_into(rot, *root, pos, glob));
        Ok(())
    }

    /// One pose of [`Skeleton::forward_batch_flat`] in one pass over the joints: reads
    /// `rot` (`J·4` xyzw) and `root` (3), writes `pos_out` (`J·3`) and `glob_out` (`J·4`),
    /// with `pos`/`glob` (`J`) as scratch; the operations of [`Skeleton::forward_into`], so
    /// the same bits. False (outputs unspecified) when [`pose_error`] would refuse the pose.
    #[inline]
    fn forward_flat_pose(
        &self,
        rot: &[f32],
        root: &[f32],
        pos: &mut [Vec3],
        glob: &mut [Quat],
        pos_out: &mut [f32],
        glob_out: &mut [f32],
    ) -> bool {
        let mut ok = root_in_range(root);
        let root = Vec3::from_slice(root);
        let parts = rot.chunks_exact(4).zip(pos_out.chunks_exact_mut(3));
        let parts = parts.zip(glob_out.chunks_exact_mut(4)).zip(&self.parents);
        for (j, (((c, p_out), g_out), &p)) in parts.enumerate() {
            let local = Quat::from_slice(c);
            ok &= is_unit_fast(local, c);
            let (pj, gj) = if p < 0 {
                (root + self.offsets[j], local)
            } else {
                let p = p as usize;
                (pos[p] + glob[p] * self.offsets[j], glob[p] * local)
            };
            pos[j] = pj;
            glob[j] = gj;
            p_out.copy_from_slice(&pj.to_array());
            g_out.copy_from_slice(&gj.to_array());
        }
        ok
    }

    /// Batched FK on flat float32 buffers, the layout of numpy arrays: `rotations` is
    /// `(F, J, 4)` xyzw, `roots` `(F, 3)`; fills `positions` `(F, J, 3)` and `globals`
    /// `(F, J, 4)`. Same values as [`Skeleton::forward_batch`].
    ///
    /// The inputs are checked pose by pose inside the parallel loop (see [`pose_error`]), so
    /// a caller that holds numpy buffers does no serial work: an input error names the first
    /// bad pose (the same at any thread count); the outputs are then unspecified. Poses are
    /// handed out in leaves of at most [`FK_LEAF_POSES`], so a worker that the OS preempts
    /// strands at most one leaf (the other worker steals the rest).
    pub fn forward_batch_flat(
        &self,
        rotations: &[f32],
        roots: &[f32],
        positions: &mut [f32],
        globals: &mut [f32],
    ) -> Result<()> {
        let j = self.len();
        let f = roots.len() / 3;
        if roots.len() != 3 * f
            || rotations.len() != 4 * f * j
            || positions.len() != 3 * f * j
            || globals.len() != 4 * f * j
        {
            return Err(Error::input(format!(
                "forward: {} rotation and {} root floats for {f} poses of {j} joints",
                rotations.len(),
                roots.len()
            )));
        }
        let bad = AtomicBool::new(false);
        positions
            .par_chunks_mut(3 * j)
            .zip(globals.par_chunks_mut(4 * j))
            .zip(rotations.par_chunks(4 * j).zip(roots.par_chunks(3)))
            .with_min_len(32)
            .with_max_len(FK_LEAF_POSES)
            .for_each_init(
                || (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]),
                |(pos, glob), ((pos_out, glob_out), (rot_in, root))| {
                    if !self.forward_flat_pose(rot_in, root, pos, glob, pos_out, glob_out) {
                        bad.store(true, Ordering::Relaxed);
                    }
                },
            );
        if bad.into_inner() {
            // Rare path: find the first bad pose serially, for a message that does not
            // depend on the thread count.
            let first = rotations
                .chunks_exact(4 * j)
                .zip(roots.chunks_exact(3))
                .enumerate()
                .find_map(|(i, (r, o))| pose_error(r, o).map(|e| (i, e)));
            if let Some((i, e)) = first {
                return Err(Error::input(format!("forward: pose {i}: {e}")));
            }
        }
        Ok(())
    }

    /// Index of every joint's children, in order.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.len()];
        for (j, &p) in self.parents.iter().enumerate().skip(1) {
            c[p as usize].push(j);
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> Skeleton {
        let n = 3;
        Skeleton::new(
            vec![-1, 0, 1],
            vec![Vec3::ZERO, Vec3::X, Vec3::X],
            JointLimits {
                lower: vec![Vec3::splat(-3.2); n],
                upper: vec![Vec3::splat(3.2); n],
            },
        )
        .unwrap()
    }

    #[test]
    fn fk_chain_bends() {
        let s = chain();
        let q = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let (p, _) = s.forward(
            &[Quat::IDENTITY, q, Quat::IDENTITY],
            Vec3::new(0.0, 1.0, 0.0),
        );
        assert!((p[1] - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-6);
        assert!((p[2] - Vec3::new(1.0, 2.0, 0.0)).length() < 1e-6);
    }

    #[test]
    fn rejects_bad_parent_order() {
        let l = JointLimits {
            lower: vec![Vec3::ZERO; 2],
            upper: vec![Vec3::ZERO; 2],
        };
        assert!(Skeleton::new(vec![-1, 1], vec![Vec3::ZERO; 2], l).is_err());
    }

    #[test]
    fn euler_round_trip_and_clamp() {
        let e = Vec3::new(0.3, -0.2, 0.5);
        let back = quat_to_euler(euler_to_quat(e));
        assert!((back - e).length() < 1e-5);
        let l = JointLimits {
            lower: vec![Vec3::new(0.0, -0.1, -0.1)],
            upper: vec![Vec3::new(1.0, 0.1, 0.1)],
        };
        let c = l.clamp(0, euler_to_quat(e));
        assert!(l.violation(0, c) < 1e-5);
        assert!(l.violation(0, euler_to_quat(e)) > 0.3);
    }

    #[test]
    fn batch_matches_single() {
        let s = chain();
        let rots: Vec<Quat> = (0..30)
            .map(|i| Quat::from_rotation_y(i as f32 * 0.1))
            .collect();
        let roots: Vec<Vec3> = (0..10).map(|i| Vec3::splat(i as f32)).collect();
        let mut pos = vec![Vec3::ZERO; 30];
        let mut glob = vec![Quat::IDENTITY; 30];
        s.forward_batch(&rots, &roots, &mut pos, &mut glob).unwrap();
        for f in 0..10 {
            let (p, _) = s.forward(&rots[f * 3..f * 3 + 3], roots[f]);
            assert_eq!(&pos[f * 3..f * 3 + 3], &p[..]);
        }
        let flat_rot: Vec<f32> = rots.iter().flat_map(|q| q.to_array()).collect();
        let flat_root: Vec<f32> = roots.iter().flat_map(|p| p.to_array()).collect();
        let (mut fp, mut fg) = (vec![0.0; 90], vec![0.0; 120]);
        s.forward_batch_flat(&flat_rot, &flat_root, &mut fp, &mut fg)
            .unwrap();
        let want: Vec<f32> = pos.iter().flat_map(|p| p.to_array()).collect();
        assert_eq!(fp, want);
        let want: Vec<f32> = glob.iter().flat_map(|q| q.to_array()).collect();
        assert_eq!(fg, want);
        assert!(s
            .forward_batch_flat(&flat_rot[4..], &flat_root, &mut fp, &mut fg)
            .is_err());
    }

    /// `n` poses of `chain()` with varied unit rotations, as flat xyzw and root floats.
    fn flat_poses(n: usize) -> (Vec<f32>, Vec<f32>) {
        let rot = (0..3 * n)
            .flat_map(|i| {
                let a = Vec3::new(i as f32 * 0.37, i as f32 * 0.11 + 1.0, 0.5).normalize();
                Quat::from_axis_angle(a, i as f32 * 0.013).to_array()
            })
            .collect();
        let root = (0..3 * n).map(|i| (i % 17) as f32 * 0.1).collect();
        (rot, root)
    }

    fn flat_fk(s: &Skeleton, rot: &[f32], root: &[f32], threads: usize) -> Result<Vec<f32>> {
        let n = root.len() / 3;
        let (mut p, mut g) = (vec![0.0; 9 * n], vec![0.0; 12 * n]);
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| s.forward_batch_flat(rot, root, &mut p, &mut g))?;
        p.extend(g);
        Ok(p)
    }

    #[test]
    fn flat_batch_same_bits_at_any_thread_count() {
        // 5,000 poses: many leaves of FK_LEAF_POSES, split differently at each count.
        let s = chain();
        let (rot, root) = flat_poses(5000);
        let one = flat_fk(&s, &rot, &root, 1).unwrap();
        for threads in [2, 3] {
            assert_eq!(flat_fk(&s, &rot, &root, threads).unwrap(), one);
        }
    }

    #[test]
    fn flat_batch_refuses_the_first_bad_pose_at_any_thread_count() {
        let s = chain();
        let (rot, root) = flat_poses(3000);
        let mut cases = Vec::new();
        for (k, v) in [(4 * (3 * 2500 + 1), 0.0), (4 * (3 * 700 + 2), f32::NAN)] {
            let mut r = rot.clone();
            r[k..k + 4].iter_mut().for_each(|x| *x *= v);
            cases.push((r, root.clone()));
        }
        for v in [f32::INFINITY, 2e5] {
            let mut o = root.clone();
            o[3 * 1200 + 1] = v;
            cases.push((rot.clone(), o));
        }
        // Two bad poses: the first one is named.
        let (mut r, mut o) = (cases[0].0.clone(), root.clone());
        o[3 * 2999] = f32::NAN;
        r[4 * (3 * 10)] = 2.0;
        cases.push((r, o));
        let want = [
            "pose 2500: joint 1",
            "pose 700: joint 2",
            "pose 1200: root",
            "pose 1200: root",
            "pose 10: joint 0",
        ];
        for ((r, o), w) in cases.iter().zip(want) {
            for threads in [1, 2, 3] {
                let e = flat_fk(&s, r, o, threads).unwrap_err().to_string();
                assert!(e.contains(w), "{threads} threads: {e}, want {w}");
            }
        }
    }

    #[test]
    fn fast_unit_check_agrees_with_the_f64_sum() {
        // Directions scaled so that |q|² sweeps both edges of the tolerance in steps far
        // finer than the 1e-5 band, plus non-finite and zero quaternions.
        let mut n = 0;
        for d in 0..50 {
            let dir = Quat::from_xyzw(1.0 + d as f32, -0.3 * d as f32, 0.7, 0.2 - d as f32 * 0.05)
                .normalize();
            for edge in [1.0 - UNIT_TOLERANCE, 1.0 + UNIT_TOLERANCE] {
                for k in -400..=400 {
                    let n2 = edge + k as f64 * 5e-8;
                    let c = (dir * n2.sqrt() as f32).to_array();
                    let fast = is_unit_fast(Quat::from_slice(&c), &c);
                    assert_eq!(fast, is_unit(&c), "{c:?}");
                    n += usize::from(fast);
                }
            }
        }
        assert!(
            n > 30_000 && n < 50_000,
            "{n} accepted: both sides of the edges seen"
        );
        for c in [
            [f32::NAN, 0.0, 0.0, 1.0],
            [f32::INFINITY, 0.0, 0.0, 0.0],
            [0.0; 4],
            [1e20, 0.0, 0.0, 0.0],
        ] {
            assert!(!is_unit_fast(Quat::from_slice(&c), &c) && !is_unit(&c));
        }
    }
}
