//! Space-time motion solve: every frame of a motion at once, with the body volume as a
//! collision constraint inside the solve (DESIGN.md §3.7).
//!
//! Unknowns per frame: the root position and the rotation of every joint the IK may move
//! (the parametrisation of [`crate::ik`]: rotation-vector increments for free joints, Euler
//! angles within their limit box for limited ones; fixed joints keep their start rotation).
//! The cost (see [`terms`]) sums position targets (contacts, stance pins; weights carry the
//! priorities), the posture pull toward each frame's reference pose, one-sided capsule
//! penetration of the furniture and the floor, and the first and second time differences of the
//! offset from the reference. Its Gauss–Newton normal equations are block-banded over time, so
//! a window of `W` frames is solved by a block Cholesky in `O(W · n³)`; Levenberg–Marquardt
//! damping, re-linearising the collisions at every iteration.
//!
//! Long motions are solved in overlapping windows: each window starts where the previous one
//! left its frames and holds the two solved frames before it fixed (the temporal terms see
//! them), so the cost is linear in the frame count and the memory bounded by the window.
//! Deterministic: frames are linearised in parallel but assembled in order.

mod banded;
mod collide;
mod terms;

pub use collide::Capsule;

use glam::{DVec3, Quat, Vec3};

use crate::error::{Error, Result};
use crate::ik::model::{dv, Model, Pose};
use crate::scene::SceneGeometry;
use crate::skeleton::Skeleton;
use banded::Band;
use terms::{
    frame_cost_hits, frame_offsets, frame_systems, groups, temporal, FrameOffsets, Group, Hits,
    Target, Terms,
};

/// Weights and settings of the solve (residual multipliers: a term's cost is `(w · r)²`).
#[derive(Debug, Clone, Copy)]
pub struct MotionOptions {
    /// Frames per second of the motion (the temporal weights are per 1/30 s).
    pub fps: f32,
    /// Pull of every rotation unknown toward the reference pose, per radian.
    pub posture_weight: f32,
    /// Pull of the root toward the reference root, per metre.
    pub root_weight: f32,
    /// Second differences of the offset from the reference, per metre of lever.
    pub acceleration_weight: f32,
    /// First differences of the offset from the reference, per metre of lever.
    pub velocity_weight: f32,
    /// Capsule overlap with the furniture or the floor, per metre.
    pub collision_weight: f32,
    /// Capsules are kept this far (m) from the furniture.
    pub margin: f32,
    /// Largest distance (m) between collision samples along a bone.
    pub spacing: f32,
    /// Levenberg–Marquardt iterations per window.
    pub iterations: u32,
    /// Frames per window and frames shared by consecutive windows.
    pub window: u32,
    pub overlap: u32,
}

impl Default for MotionOptions {
    fn default() -> Self {
        MotionOptions {
            fps: 30.0,
            posture_weight: 0.3,
            root_weight: 0.3,
            acceleration_weight: 30.0,
            velocity_weight: 3.0,
            collision_weight: 300.0,
            margin: 0.005,
            spacing: 0.04,
            iterations: 20,
            window: 48,
            overlap: 16,
        }
    }
}

/// The joints that carry targets, the fixed joints and the body volume.
#[derive(Debug, Clone, Default)]
pub struct MotionSpec {
    /// Joint of each target slot (`T` of them).
    pub target_joints: Vec<usize>,
    /// Per joint: its rotation stays as in the start pose.
    pub fixed: Vec<bool>,
    pub capsules: Vec<Capsule>,
}

/// A motion of `F` frames, row-major per frame.
#[derive(Debug, Clone, Copy)]
pub struct MotionProblem<'a> {
    /// `F × T` target positions (m) and weights (0 disables the slot in that frame).
    pub targets: &'a [Vec3],
    pub target_weights: &'a [f32],
    /// `F × J` local rotations and `F` roots of the per-frame reference (posture) poses.
    pub reference_rotations: &'a [Quat],
    pub reference_roots: &'a [Vec3],
    /// `F × J` and `F`: the start of the solve (e.g. the per-frame IK solution).
    pub init_rotations: &'a [Quat],
    pub init_roots: &'a [Vec3],
    /// `F × J` and `F`: the motion whose frame-to-frame changes the output keeps (the temporal
    /// terms smooth the offset from it): the source motion, whose own dynamics pass through,
    /// while pops of per-frame references (generated poses, branch flips of a per-frame IK)
    /// do not. The reference itself when it is smooth.
    pub dynamics_rotations: &'a [Quat],
    pub dynamics_roots: &'a [Vec3],
}

/// The solved motion: `F × J` local rotations (within the joint limits), `F` roots.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionSolution {
    pub rotations: Vec<Quat>,
    pub roots: Vec<Vec3>,
    /// Total LM iterations over all windows.
    pub iterations: u32,
}

/// The furniture the body must stay out of: its geometry without the floor, and the floor's
/// height (m) when the scene has one.
#[derive(Debug, Clone, Copy)]
pub struct Obstacles<'a> {
    pub furniture: Option<&'a SceneGeometry>,
    pub floor: Option<f32>,
}

fn check(
    spec: &MotionSpec,
    skel: &Skeleton,
    pr: &MotionProblem<'_>,
    o: &MotionOptions,
) -> Result<usize> {
    let j = skel.len();
    let t = spec.target_joints.len();
    let f = pr.init_roots.len();
    if spec.fixed.len() != j {
        return Err(Error::input(format!(
            "solve_motion: fixed has {} entries for {j} joints",
            spec.fixed.len()
        )));
    }
    if let Some(&bad) = spec.target_joints.iter().find(|&&x| x >= j) {
        return Err(Error::input(format!(
            "solve_motion: target joint {bad} out of range ({j} joints)"
        )));
    }
    for c in &spec.capsules {
        let ok = c.child < j && skel.parents()[c.child] == c.parent as i32;
        if !(ok && c.radius >= 0.0 && c.floor_radius >= 0.0) {
            return Err(Error::input(format!(
                "solve_motion: capsule {}>{} is not a bone with radii >= 0",
                c.parent, c.child
            )));
        }
    }
    let sizes = [
        (pr.targets.len(), f * t, "targets"),
        (pr.target_weights.len(), f * t, "target weights"),
        (pr.reference_rotations.len(), f * j, "reference rotations"),
        (pr.reference_roots.len(), f, "reference roots"),
        (pr.init_rotations.len(), f * j, "init rotations"),
        (pr.dynamics_rotations.len(), f * j, "dynamics rotations"),
        (pr.dynamics_roots.len(), f, "dynamics roots"),
    ];
    for (got, want, what) in sizes {
        if got != want {
            return Err(Error::input(format!(
                "solve_motion: {got} {what} for {f} frames (expected {want})"
            )));
        }
    }
    let finite_q = |qs: &[Quat]| qs.iter().all(|q| q.is_finite() && q.length() > 1e-6);
    let finite_v = |vs: &[Vec3]| vs.iter().all(|v| v.is_finite());
    if !finite_v(pr.targets) || !pr.target_weights.iter().all(|w| w.is_finite() && *w >= 0.0) {
        return Err(Error::input(
            "solve_motion: targets must be finite with weights >= 0",
        ));
    }
    if !finite_q(pr.reference_rotations) || !finite_v(pr.reference_roots) {
        return Err(Error::input("solve_motion: reference poses are not finite"));
    }
    if !finite_q(pr.init_rotations) || !finite_v(pr.init_roots) {
        return Err(Error::input("solve_motion: init poses are not finite"));
    }
    let weights = [
        o.posture_weight,
        o.root_weight,
        o.acceleration_weight,
        o.velocity_weight,
        o.collision_weight,
        o.margin,
    ];
    let ok = weights.iter().all(|w| w.is_finite() && *w >= 0.0)
        && o.fps.is_finite()
        && o.fps > 0.0
        && o.spacing.is_finite()
        && o.spacing > 1e-3
        && o.window >= 3
        && o.overlap < o.window;
    if !ok {
        return Err(Error::input(
            "solve_motion: weights must be >= 0, fps > 0, spacing > 1 mm, window >= 3 and overlap < window",
        ));
    }
    Ok(f)
}

/// Per joint: the farthest any descendant lies from it at rest (m), at least 5 cm.
fn levers(m: &Model) -> Vec<f64> {
    let j = m.len();
    let mut rest = vec![DVec3::ZERO; j];
    for k in 1..j {
        rest[k] = rest[m.parents[k] as usize] + m.offsets[k];
    }
    let mut lever = vec![0.05f64; j];
    for (k, anc) in m.ancestors.iter().enumerate() {
        for &a in anc {
            lever[a] = lever[a].max((rest[k] - rest[a]).length());
        }
    }
    lever
}

/// Solve a whole motion (see the module docs).
pub fn solve_motion(
    skel: &Skeleton,
    spec: &MotionSpec,
    problem: &MotionProblem<'_>,
    obstacles: Obstacles<'_>,
    opts: &MotionOptions,
) -> Result<MotionSolution> {
    let n_frames = check(spec, skel, problem, opts)?;
    let m = Model::new(skel, &spec.fixed);
    let j = skel.len();
    let samples = collide::samples(&spec.capsules, &m.offsets, opts.spacing as f64);
    let terms = Terms {
        m: &m,
        samples: &samples,
        scene: obstacles.furniture,
        floor: obstacles.floor.map(|f| f as f64),
        opts,
        lever: levers(&m),
    };
    let grp = groups(&m, &terms.lever);
    // One pose per frame from `F × J` rotations and `F` roots.
    let poses_of = |rot: &[Quat], roots: &[Vec3]| -> Vec<Pose> {
        (0..n_frames)
            .map(|f| m.pose(&rot[f * j..(f + 1) * j], roots[f]))
            .collect()
    };
    let refs = poses_of(problem.reference_rotations, problem.reference_roots);
    let mut poses = poses_of(problem.init_rotations, problem.init_roots);
    let dynamics = poses_of(problem.dynamics_rotations, problem.dynamics_roots);
    let t = spec.target_joints.len();
    let targets: Vec<Vec<Target>> = (0..n_frames)
        .map(|f| {
            (0..t)
                .filter(|&i| problem.target_weights[f * t + i] > 0.0)
                .map(|i| {
                    (
                        spec.target_joints[i],
                        dv(problem.targets[f * t + i]),
                        problem.target_weights[f * t + i] as f64,
                    )
                })
                .collect()
        })
        .collect();
    let (w, stride) = (opts.window as usize, (opts.window - opts.overlap) as usize);
    // The windows run on a rayon worker (the caller waits): the solve's many small parallel
    // sections (per frame of the factorisation) then split work between workers instead of
    // each waking the pool from outside it.
    let iterations = rayon::scope(|_| {
        let mut iterations = 0;
        let mut start = 0;
        while start < n_frames {
            let end = (start + w).min(n_frames);
            let fixed = start.min(2);
            iterations += solve_window(
                &terms,
                &grp,
                &mut poses,
                (&refs, &dynamics),
                &targets,
                (start - fixed, start, end),
            );
            if end == n_frames {
                break;
            }
            start += stride;
        }
        iterations
    });
    let mut out = MotionSolution {
        rotations: Vec::with_capacity(n_frames * j),
        roots: Vec::with_capacity(n_frames),
        iterations,
    };
    for p in &poses {
        out.rotations.extend(p.local.iter().map(|q| {
            let q = q.as_quat().normalize();
            if q.w < 0.0 {
                -q
            } else {
                q
            }
        }));
        out.roots.push(p.root.as_vec3());
    }
    Ok(out)
}

/// Weights of the temporal terms, per 1/30 s.
fn temporal_weights(o: &MotionOptions) -> (f64, f64) {
    let k = o.fps as f64 / 30.0;
    (
        o.acceleration_weight as f64 * k * k,
        o.velocity_weight as f64 * k,
    )
}

/// Total cost of the window frames `lo..hi` (unknowns from `start`).
#[cfg(test)]
fn window_cost(
    t: &Terms<'_>,
    grp: &[Group],
    poses: &[Pose],
    (refs, dynamics): (&[Pose], &[Pose]),
    targets: &[Vec<Target>],
    span: (usize, usize, usize),
) -> f64 {
    window_cost_hits(t, grp, poses, (refs, dynamics), targets, span).0
}

/// [`window_cost`], the furniture [`Hits`] of the frames `start..hi` and the offsets of the
/// frames `lo..hi` (what the next linearisation of these poses needs: the same values).
fn window_cost_hits(
    t: &Terms<'_>,
    grp: &[Group],
    poses: &[Pose],
    (refs, dynamics): (&[Pose], &[Pose]),
    targets: &[Vec<Target>],
    span: (usize, usize, usize),
) -> (f64, Vec<Hits>, Vec<FrameOffsets>) {
    let (lo, start, hi) = span;
    let (own, hits) = frame_cost_hits(t, &poses[start..hi], &refs[start..hi], &targets[start..hi]);
    let offs: Vec<_> = (lo..hi)
        .map(|f| frame_offsets(t.m, grp, &poses[f], &dynamics[f]))
        .collect();
    let cost = own + temporal(grp, &offs, start - lo, temporal_weights(t.opts), None);
    (cost, hits, offs)
}

/// Levenberg–Marquardt on the frames `start..hi` of `poses`, frames `lo..start` held; returns
/// the iterations used.
fn solve_window(
    t: &Terms<'_>,
    grp: &[Group],
    poses: &mut [Pose],
    (refs, dynamics): (&[Pose], &[Pose]),
    targets: &[Vec<Target>],
    span: (usize, usize, usize),
) -> u32 {
    let (lo, start, hi) = span;
    let n = t.m.n;
    let nw = hi - start;
    // The furniture hits and the offsets of the current poses, found by the cost and reused
    // by the next linearisation (the same poses, the same queries and values).
    let (mut cost, mut hits, mut offs) =
        window_cost_hits(t, grp, poses, (refs, dynamics), targets, span);
    let act: Vec<usize> = (0..n).filter(|&v| t.m.movable[v]).collect();
    // Each iteration's band and its damped copy, factored in place (both allocated once).
    let mut band = Band::over(nw, n, &act);
    let mut damped = Band::over(nw, n, &act);
    let mut lambda = 1e-3;
    let mut used = 0;
    for _ in 0..t.opts.iterations {
        used += 1;
        let (_, systems) = frame_systems(
            t,
            &poses[start..hi],
            &refs[start..hi],
            &targets[start..hi],
            Some(&hits),
        );
        // The unknowns that may move: the others have no term but their unit diagonal and a
        // zero right-hand side (their step is 0), so the system is solved on these alone.
        let na = act.len();
        band.clear_coupling();
        let mut b = vec![0.0; nw * n];
        for (f, s) in systems.iter().enumerate() {
            band.set_diag(f, &s.h, n, &act);
            b[f * n..(f + 1) * n].copy_from_slice(&s.b);
        }
        drop(systems);
        temporal(
            grp,
            &offs,
            start - lo,
            temporal_weights(t.opts),
            Some((&mut band, &mut b)),
        );
        let b: Vec<f64> = (0..nw)
            .flat_map(|f| act.iter().map(move |&v| f * n + v))
            .map(|i| b[i])
            .collect();
        let diag: Vec<f64> = (0..nw * na)
            .map(|i| band.diag[i / na][(i % na) * na + i % na])
            .collect();
        let mut improved = false;
        let mut damp = vec![0.0; diag.len()];
        while lambda < 1e8 {
            for (x, d) in damp.iter_mut().zip(&diag) {
                *x = lambda * (d + 1e-6);
            }
            if !damped.factor_from(&band, &damp) {
                lambda *= 10.0;
                continue;
            }
            let mut dxa = b.clone();
            damped.solve(&mut dxa);
            let mut dx = vec![0.0; nw * n];
            for f in 0..nw {
                for (i, &v) in act.iter().enumerate() {
                    dx[f * n + v] = dxa[f * na + i];
                }
            }
            // The trial poses go in, the old ones are kept aside (swapped, not copied).
            let mut old: Vec<Pose> = (0..nw)
                .map(|f| t.m.apply(&poses[start + f], &dx[f * n..(f + 1) * n]))
                .collect();
            poses[start..hi].swap_with_slice(&mut old);
            let (c, trial_hits, trial_offs) =
                window_cost_hits(t, grp, poses, (refs, dynamics), targets, span);
            if c < cost {
                hits = trial_hits;
                offs = trial_offs;
                let gain = (cost - c) / cost.max(1e-12);
                lambda = (lambda / 3.0).max(1e-7);
                cost = c;
                improved = gain > 1e-4;
                break;
            }
            poses[start..hi].swap_with_slice(&mut old);
            // Measured (crowd bench, 8 x 40 frames, Dec 2026): 1.9 factorisations per
            // iteration, nearly every iteration's first trial (lambda / 3) is rejected. A gain-
            // ratio schedule (Nielsen: lambda *= max(1/3, 1 - (2 rho - 1)^3), doubling on a
            // reject) cut them to 1.08 and the crowd's CPU by x1.43, but the solves take other
            // paths: the full eval lost 8 goals (241 -> 233; jerk, bones through furniture,
            // penetration frames). Kept as it is.
            lambda *= 4.0;
        }
        // The only early stop: an iteration that lowers the cost by no more than 1e-4 of it.
        // No convergence test (step max-norm, relative decrease) is added on purpose: measured
        // on the crowd bench (4 x 40 frames, Dec 2026), the windows still lower the cost by
        // 2.3 % (median; least 0.18 %) at iteration 20 with steps of 0.026 rad/m (median), so a
        // test at tolerances that keep the joints within 1e-4 m never fires; the iterations are
        // all useful and their count is a quality/speed trade (`MotionOptions::iterations`).
        if !improved {
            break;
        }
    }
    used
}

#[cfg(test)]
mod tests;
