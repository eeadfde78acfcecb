//! Prioritised multi-target inverse kinematics (DESIGN.md §3.1).
//!
//! Unknowns: the root position and the local rotation of every joint that may rotate. A joint
//! whose limit box is the full `±π` cube ("free", e.g. the pelvis) is moved by local
//! rotation-vector increments; a limited joint is parametrised by its Euler angles
//! `(x, y, z)` (`R = Rz·Ry·Rx`, the convention of [`JointLimits`](crate::JointLimits)), so that
//! the box is a box on the unknowns; zero-width axes (knee twist, end sites) are never moved.
//!
//! Per problem:
//! 1. *fast path*, only if a top-priority target is off: the root is fitted to the top-priority
//!    position targets (rotation by Horn's quaternion method, translation pinned to the root's
//!    own target when it has one, at any level), then each limb (upper, middle, end) whose end
//!    has a position target (its highest-priority one, at any level) is solved by analytic
//!    two-bone IK (bend about the middle joint's hinge axis, swing, then twist toward a pole
//!    taken from the reference pose's bend). Every stage is kept only if it improves the
//!    prioritised cost;
//! 2. *Levenberg–Marquardt* with strict priorities: each iteration solves the priority levels in
//!    order, each in the null space of all higher levels (augmented-Jacobian projector), then,
//!    once the top level is met, a posture step toward the reference pose in the null space of
//!    every target. Joint limits are an active set: unknowns that would leave their box are
//!    moved onto the bound and the step is solved again without them. A step is accepted when
//!    it improves the levels lexicographically: a level already within `tolerance` must stay
//!    within it (a step that spoils it gets two restoring steps first), otherwise its cost must
//!    drop. So a lower-priority target (or the posture) can never pull a higher one off. Once
//!    every target is met, iterations go on only while the posture improves by > 1 %;
//! 3. if the top level is still off, the descent is repeated from the start pose without the
//!    fast path (a fresh iteration budget) and the better end is kept.
//!
//! Limited joints keep their Euler `y` 0.02 rad away from ±π/2 (the limit box is checked on
//! the canonical `|y| ≤ π/2` decomposition, which is ill-conditioned at gimbal lock).
//!
//! Everything runs in f64 inside; inputs and outputs are f32. Problems are independent and run
//! in parallel with rayon; each is deterministic, so the results do not depend on the number of
//! threads.

mod analytic;
mod eval;
pub(crate) mod linalg;
mod lm;
pub(crate) mod model;

use glam::{DQuat, DVec3, EulerRot, Quat, Vec3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::skeleton::Skeleton;

use eval::*;
use linalg::*;
use lm::*;
use model::*;

/// Which joints carry targets, at which priority (0 = highest), and the limb chains.
#[derive(Debug, Clone, Default)]
pub struct IkSpec {
    /// Joint index of each position target (`P` of them).
    pub position_joints: Vec<usize>,
    pub position_priorities: Vec<u32>,
    /// Joint index of each world-orientation target (`O` of them).
    pub orientation_joints: Vec<usize>,
    pub orientation_priorities: Vec<u32>,
    /// `[upper, middle, end]` joint chains (e.g. thigh, shin, foot) for the analytic two-bone
    /// stage; `parent(end) == middle`, `parent(middle) == upper` is required (others are ignored).
    pub limbs: Vec<[usize; 3]>,
    /// Joints whose local rotation stays as in the start pose (end sites, joints held on
    /// request), besides those whose limit box has zero width.
    pub fixed: Vec<bool>,
}

/// Solver settings.
#[derive(Debug, Clone, Copy)]
pub struct IkOptions {
    /// Strength of the posture step toward the reference pose (0 disables it); it acts in the
    /// null space of every target, relative to the LM damping `λ²`: step fraction `w / (w + λ²)`.
    pub posture_weight: f32,
    /// Maximum LM iterations per problem.
    pub iterations: u32,
    /// A target is met when its error is below this (metres, or radians for orientations).
    pub tolerance: f32,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            posture_weight: 0.05,
            iterations: 100,
            tolerance: 1e-4,
        }
    }
}

/// `n` independent problems, row-major: target `i` of problem `k` is at `[k * P + i]`.
#[derive(Debug, Clone, Copy)]
pub struct IkProblems<'a> {
    /// `n × P` world positions, metres.
    pub positions: &'a [Vec3],
    /// `n × P` weights (≥ 0; 0 disables the target in that problem).
    pub position_weights: &'a [f32],
    /// `n × O` world rotations, xyzw.
    pub orientations: &'a [Quat],
    /// `n × O` weights.
    pub orientation_weights: &'a [f32],
    /// `n × J` local rotations and `n` root positions of the reference (posture) pose.
    pub reference_rotations: &'a [Quat],
    pub reference_roots: &'a [Vec3],
    /// `n × J` and `n`: where each solve starts.
    pub init_rotations: &'a [Quat],
    pub init_roots: &'a [Vec3],
}

/// The solved poses and what is left of each target.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// `n × J` local rotations, within the joint limits.
    pub rotations: Vec<Quat>,
    /// `n` root positions, metres.
    pub roots: Vec<Vec3>,
    /// `n × P` position errors, metres.
    pub position_residuals: Vec<f32>,
    /// `n × O` orientation errors, radians.
    pub orientation_residuals: Vec<f32>,
    /// `n` LM iterations used.
    pub iterations: Vec<u32>,
}

fn check(spec: &IkSpec, skel: &Skeleton, pr: &IkProblems<'_>) -> Result<usize> {
    let j = skel.len();
    let (np, no) = (spec.position_joints.len(), spec.orientation_joints.len());
    let n = pr.init_roots.len();
    if spec.position_priorities.len() != np || spec.orientation_priorities.len() != no {
        return Err(Error::input(
            "solve_ik: one priority per target is required",
        ));
    }
    for &t in spec.position_joints.iter().chain(&spec.orientation_joints) {
        if t >= j {
            return Err(Error::input(format!(
                "solve_ik: target joint {t} out of range ({j} joints)"
            )));
        }
    }
    let sizes = [
        (pr.positions.len(), n * np, "positions"),
        (pr.position_weights.len(), n * np, "position weights"),
        (pr.orientations.len(), n * no, "orientations"),
        (pr.orientation_weights.len(), n * no, "orientation weights"),
        (pr.reference_rotations.len(), n * j, "reference rotations"),
        (pr.reference_roots.len(), n, "reference roots"),
        (pr.init_rotations.len(), n * j, "init rotations"),
    ];
    for (got, want, what) in sizes {
        if got != want {
            return Err(Error::input(format!(
                "solve_ik: {got} {what} for {n} problems (expected {want})"
            )));
        }
    }
    for (i, &jt) in spec.position_joints.iter().enumerate() {
        for k in 0..n {
            let (p, w) = (pr.positions[k * np + i], pr.position_weights[k * np + i]);
            if !p.is_finite() || !w.is_finite() || w < 0.0 {
                return Err(Error::input(format!(
                    "solve_ik: position target {i} (joint {jt}) of problem {k} is not finite or has a negative weight"
                )));
            }
        }
    }
    for (i, &jt) in spec.orientation_joints.iter().enumerate() {
        for k in 0..n {
            let (q, w) = (
                pr.orientations[k * no + i],
                pr.orientation_weights[k * no + i],
            );
            if !q.is_finite() || q.length() < 1e-6 || !w.is_finite() || w < 0.0 {
                return Err(Error::input(format!(
                    "solve_ik: orientation target {i} (joint {jt}) of problem {k} is not a finite rotation or has a negative weight"
                )));
            }
        }
    }
    let finite_q = |qs: &[Quat]| qs.iter().all(|q| q.is_finite() && q.length() > 1e-6);
    let finite_v = |vs: &[Vec3]| vs.iter().all(|v| v.is_finite());
    if !finite_q(pr.reference_rotations) || !finite_v(pr.reference_roots) {
        return Err(Error::input("solve_ik: reference pose is not finite"));
    }
    if !finite_q(pr.init_rotations) || !finite_v(pr.init_roots) {
        return Err(Error::input("solve_ik: init pose is not finite"));
    }
    Ok(n)
}

/// One problem's rotations, root, position and orientation residuals, iterations.
type OneSolution = (Vec<Quat>, Vec3, Vec<f32>, Vec<f32>, u32);

/// Solve `n` independent prioritised IK problems (parallel, deterministic).
pub fn solve_ik(
    skel: &Skeleton,
    spec: &IkSpec,
    problems: &IkProblems<'_>,
    opts: &IkOptions,
) -> Result<IkSolution> {
    let n = check(spec, skel, problems)?;
    let ok = opts.tolerance.is_finite()
        && opts.tolerance > 0.0
        && opts.posture_weight.is_finite()
        && opts.posture_weight >= 0.0;
    if !ok {
        return Err(Error::input(
            "solve_ik: tolerance must be > 0 and posture_weight >= 0",
        ));
    }
    let model = Model::new(skel, &spec.fixed);
    let j = skel.len();
    let (np, no) = (spec.position_joints.len(), spec.orientation_joints.len());
    let mut prios: Vec<u32> = spec
        .position_priorities
        .iter()
        .chain(&spec.orientation_priorities)
        .copied()
        .collect();
    prios.sort_unstable();
    prios.dedup();
    let limbs: Vec<[usize; 3]> = spec
        .limbs
        .iter()
        .copied()
        .filter(|l| l.iter().all(|&x| x < j))
        .collect();
    let ctx = Solver {
        m: &model,
        opts: *opts,
        limbs,
    };
    let results: Vec<OneSolution> = (0..n)
        .into_par_iter()
        .map(|k| solve_one(skel, spec, problems, &prios, &model, &ctx, k))
        .collect();
    let mut out = IkSolution {
        rotations: Vec::with_capacity(n * j),
        roots: Vec::with_capacity(n),
        position_residuals: Vec::with_capacity(n * np),
        orientation_residuals: Vec::with_capacity(n * no),
        iterations: Vec::with_capacity(n),
    };
    for (rot, root, pres, ores, it) in results {
        out.rotations.extend(rot);
        out.roots.push(root);
        out.position_residuals.extend(pres);
        out.orientation_residuals.extend(ores);
        out.iterations.push(it);
    }
    Ok(out)
}

/// Problem `k` of the batch: its levels, start and reference poses, the solve, and the output in
/// f32 with its residuals.
fn solve_one(
    skel: &Skeleton,
    spec: &IkSpec,
    problems: &IkProblems<'_>,
    prios: &[u32],
    model: &Model,
    ctx: &Solver<'_>,
    k: usize,
) -> OneSolution {
    let j = skel.len();
    let (np, no) = (spec.position_joints.len(), spec.orientation_joints.len());
    let mut levels: Vec<Vec<(bool, usize, usize, f64)>> = vec![Vec::new(); prios.len()];
    let lvl = |p: u32| prios.binary_search(&p).unwrap_or(0);
    for i in 0..np {
        let w = problems.position_weights[k * np + i] as f64;
        if w > 0.0 {
            levels[lvl(spec.position_priorities[i])].push((false, i, spec.position_joints[i], w));
        }
    }
    for i in 0..no {
        let w = problems.orientation_weights[k * no + i] as f64;
        if w > 0.0 {
            levels[lvl(spec.orientation_priorities[i])].push((
                true,
                i,
                spec.orientation_joints[i],
                w,
            ));
        }
    }
    levels.retain(|l| !l.is_empty());
    let prob = Problem {
        levels,
        pos: problems.positions[k * np..(k + 1) * np]
            .iter()
            .map(|&v| dv(v))
            .collect(),
        ori: problems.orientations[k * no..(k + 1) * no]
            .iter()
            .map(|&q| dq(q).normalize())
            .collect(),
    };
    let reference = model.pose(
        &problems.reference_rotations[k * j..(k + 1) * j],
        problems.reference_roots[k],
    );
    let init = model.pose(
        &problems.init_rotations[k * j..(k + 1) * j],
        problems.init_roots[k],
    );
    let (pose, it) = ctx.solve(&prob, init, &reference);
    // Output in f32, projected by the skeleton's own limits; residuals from that output.
    let rot: Vec<Quat> = (0..j)
        .map(|jj| {
            let q = pose.local[jj].as_quat().normalize();
            let lim = skel.limits();
            // Zero-width joints (end sites) come out exact; joints fixed on request keep
            // their start rotation (already within the limits).
            let q = if (lim.upper[jj] - lim.lower[jj]).max_element() < 1e-7 {
                crate::skeleton::euler_to_quat(lim.lower[jj])
            } else {
                lim.clamp(jj, q)
            };
            if q.w < 0.0 {
                -q
            } else {
                q
            }
        })
        .collect();
    let root = pose.root.as_vec3();
    let (pos, glob) = skel.forward(&rot, root);
    let pres = (0..np)
        .map(|i| (problems.positions[k * np + i] - pos[spec.position_joints[i]]).length())
        .collect();
    let ores = (0..no)
        .map(|i| {
            let t = dq(problems.orientations[k * no + i]).normalize();
            rot_error(t, dq(glob[spec.orientation_joints[i]])).length() as f32
        })
        .collect();
    (rot, root, pres, ores, it)
}

#[cfg(test)]
mod tests;
