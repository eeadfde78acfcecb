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

use glam::{DQuat, DVec3, EulerRot, Quat, Vec3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::skeleton::Skeleton;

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

const PI: f64 = std::f64::consts::PI;
/// Regulariser of the null-space projectors (keeps them bounded near singularities).
const PROJ_EPS: f64 = 1e-9;
const LAMBDA0: f64 = 1e-2;
/// Limited joints keep their Euler `y` this far (rad) from ±π/2: the limit box is checked on
/// the canonical decomposition (`|y| ≤ π/2`), which is ill-conditioned in f32 at gimbal lock.
const GIMBAL_MARGIN: f64 = 0.02;
const LAMBDA_MIN: f64 = 1e-6;
/// Damping of the steps that restore met levels after a step spoiled them (small errors).
const RESTORE_LAMBDA: f64 = 1e-4;
const LAMBDA_MAX: f64 = 1e4;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Fixed,
    Euler,
    Free,
}

/// The skeleton seen as unknowns.
struct Model {
    parents: Vec<i32>,
    offsets: Vec<DVec3>,
    lower: Vec<DVec3>,
    upper: Vec<DVec3>,
    kind: Vec<Kind>,
    /// First of the joint's 3 unknowns (`usize::MAX` for fixed joints); 0..3 is the root position.
    var: Vec<usize>,
    /// Unknowns that may move at all (zero-width Euler axes may not).
    movable: Vec<bool>,
    /// Strict ancestors of each joint (root first).
    ancestors: Vec<Vec<usize>>,
    n: usize,
}

fn euler_of(q: DQuat) -> DVec3 {
    let (z, y, x) = q.to_euler(EulerRot::ZYX);
    DVec3::new(x, y, z)
}

fn quat_of(e: DVec3) -> DQuat {
    DQuat::from_euler(EulerRot::ZYX, e.z, e.y, e.x)
}

fn dq(q: Quat) -> DQuat {
    DQuat::from_xyzw(q.x as f64, q.y as f64, q.z as f64, q.w as f64)
}

fn dv(v: Vec3) -> DVec3 {
    v.as_dvec3()
}

/// Rotation vector of the rotation taking `from` to `to` (world frame: `to · from⁻¹`).
fn rot_error(to: DQuat, from: DQuat) -> DVec3 {
    let mut d = to * from.conjugate();
    if d.w < 0.0 {
        d = -d;
    }
    d.normalize().to_scaled_axis()
}

impl Model {
    fn new(skel: &Skeleton, fixed: &[bool]) -> Model {
        let j = skel.len();
        let lim = skel.limits();
        let mut kind = Vec::with_capacity(j);
        let mut var = Vec::with_capacity(j);
        let mut movable = vec![true; 3];
        let mut n = 3;
        for k in 0..j {
            let (lo, hi) = (lim.lower[k].as_dvec3(), lim.upper[k].as_dvec3());
            let width = hi - lo;
            let kd = if fixed.get(k).copied().unwrap_or(false) || width.max_element() < 1e-7 {
                Kind::Fixed
            } else if lo.max_element() <= -PI + 1e-6 && hi.min_element() >= PI - 1e-6 {
                Kind::Free
            } else {
                Kind::Euler
            };
            kind.push(kd);
            if kd == Kind::Fixed {
                var.push(usize::MAX);
            } else {
                var.push(n);
                n += 3;
                for a in 0..3 {
                    movable.push(kd == Kind::Free || width[a] > 1e-7);
                }
            }
        }
        let mut lower: Vec<DVec3> = lim.lower.iter().map(|v| v.as_dvec3()).collect();
        let mut upper: Vec<DVec3> = lim.upper.iter().map(|v| v.as_dvec3()).collect();
        for k in 0..j {
            if kind[k] == Kind::Euler {
                let cap = PI / 2.0 - GIMBAL_MARGIN;
                upper[k].y = upper[k].y.min(cap);
                lower[k].y = lower[k].y.max(-cap).min(upper[k].y);
            }
        }
        let parents = skel.parents().to_vec();
        let mut ancestors: Vec<Vec<usize>> = vec![Vec::new(); j];
        for k in 1..j {
            let p = parents[k] as usize;
            let mut a = ancestors[p].clone();
            a.push(p);
            ancestors[k] = a;
        }
        Model {
            parents,
            offsets: skel.offsets().iter().map(|o| o.as_dvec3()).collect(),
            lower,
            upper,
            kind,
            var,
            movable,
            ancestors,
            n,
        }
    }

    fn len(&self) -> usize {
        self.parents.len()
    }

    /// A pose from f32 local rotations, projected into the limits.
    fn pose(&self, rot: &[Quat], root: Vec3) -> Pose {
        let j = self.len();
        let mut p = Pose {
            root: dv(root),
            local: vec![DQuat::IDENTITY; j],
            euler: vec![DVec3::ZERO; j],
            pos: vec![DVec3::ZERO; j],
            glob: vec![DQuat::IDENTITY; j],
        };
        for (k, &r) in rot.iter().enumerate().take(j) {
            let q = dq(r).normalize();
            match self.kind[k] {
                Kind::Free => p.local[k] = q,
                _ => self.set_euler(&mut p, k, euler_of(q)),
            }
        }
        self.fk(&mut p);
        p
    }

    fn set_euler(&self, p: &mut Pose, k: usize, e: DVec3) {
        let e = e.clamp(self.lower[k], self.upper[k]);
        p.euler[k] = e;
        p.local[k] = quat_of(e);
    }

    /// Set joint `k`'s local rotation (projected into its limits; fixed joints stay).
    fn set_local(&self, p: &mut Pose, k: usize, q: DQuat) {
        match self.kind[k] {
            Kind::Fixed => {}
            Kind::Free => p.local[k] = q.normalize(),
            Kind::Euler => self.set_euler(p, k, euler_of(q.normalize())),
        }
    }

    fn fk(&self, p: &mut Pose) {
        for k in 0..self.len() {
            let par = self.parents[k];
            if par < 0 {
                p.pos[k] = p.root + self.offsets[k];
                p.glob[k] = p.local[k];
            } else {
                let par = par as usize;
                p.pos[k] = p.pos[par] + p.glob[par] * self.offsets[k];
                p.glob[k] = p.glob[par] * p.local[k];
            }
        }
    }

    fn parent_glob(&self, p: &Pose, k: usize) -> DQuat {
        match self.parents[k] {
            x if x < 0 => DQuat::IDENTITY,
            x => p.glob[x as usize],
        }
    }

    /// World rotation axis of each unknown (root position unknowns: unused).
    fn axes(&self, p: &Pose) -> Vec<DVec3> {
        let mut ax = vec![DVec3::ZERO; self.n];
        for k in 0..self.len() {
            let v = self.var[k];
            match self.kind[k] {
                Kind::Fixed => {}
                Kind::Free => {
                    ax[v] = p.glob[k] * DVec3::X;
                    ax[v + 1] = p.glob[k] * DVec3::Y;
                    ax[v + 2] = p.glob[k] * DVec3::Z;
                }
                Kind::Euler => {
                    let g = self.parent_glob(p, k);
                    let e = p.euler[k];
                    let gz = g * DQuat::from_rotation_z(e.z);
                    ax[v + 2] = g * DVec3::Z;
                    ax[v + 1] = gz * DVec3::Y;
                    ax[v] = (gz * DQuat::from_rotation_y(e.y)) * DVec3::X;
                }
            }
        }
        ax
    }

    /// Apply the step `dx` (n unknowns) to a copy of `p`.
    fn apply(&self, p: &Pose, dx: &[f64]) -> Pose {
        let mut q = p.clone();
        q.root += DVec3::new(dx[0], dx[1], dx[2]);
        for k in 0..self.len() {
            let v = self.var[k];
            let d = match self.kind[k] {
                Kind::Fixed => continue,
                _ => DVec3::new(dx[v], dx[v + 1], dx[v + 2]),
            };
            match self.kind[k] {
                Kind::Free => {
                    q.local[k] = (q.local[k] * DQuat::from_scaled_axis(d)).normalize();
                }
                _ => {
                    let e = q.euler[k] + d;
                    self.set_euler(&mut q, k, e);
                }
            }
        }
        self.fk(&mut q);
        q
    }

    /// Posture error `x_ref − x` per unknown (root position and rotations).
    fn posture_delta(&self, p: &Pose, r: &Pose) -> Vec<f64> {
        let mut d = vec![0.0; self.n];
        let dr = r.root - p.root;
        d[..3].copy_from_slice(&dr.to_array());
        for k in 0..self.len() {
            let v = self.var[k];
            match self.kind[k] {
                Kind::Fixed => {}
                Kind::Free => {
                    // Local increment δ with local · exp(δ) = reference.
                    let mut e = p.local[k].conjugate() * r.local[k];
                    if e.w < 0.0 {
                        e = -e;
                    }
                    d[v..v + 3].copy_from_slice(&e.to_scaled_axis().to_array());
                }
                Kind::Euler => {
                    d[v..v + 3].copy_from_slice(&(r.euler[k] - p.euler[k]).to_array());
                }
            }
        }
        d
    }
}

#[derive(Clone)]
struct Pose {
    root: DVec3,
    local: Vec<DQuat>,
    /// Euler angles of limited joints (meaningless for free and fixed joints).
    euler: Vec<DVec3>,
    pos: Vec<DVec3>,
    glob: Vec<DQuat>,
}

/// One problem's targets, grouped by priority level.
struct Problem {
    /// Per level: (is_orientation, target index, joint, weight).
    levels: Vec<Vec<(bool, usize, usize, f64)>>,
    pos: Vec<DVec3>,
    ori: Vec<DQuat>,
}

impl Problem {
    fn residual(&self, p: &Pose, t: &(bool, usize, usize, f64)) -> DVec3 {
        let &(is_ori, i, j, _) = t;
        if is_ori {
            rot_error(self.ori[i], p.glob[j])
        } else {
            self.pos[i] - p.pos[j]
        }
    }
}

/// Prioritised cost of a pose: per level the weighted squared error and whether every target of
/// the level is within tolerance; then the posture cost.
struct Eval {
    cost: Vec<f64>,
    met: Vec<bool>,
    posture: f64,
}

impl Eval {
    fn all_met(&self) -> bool {
        self.met.iter().all(|&m| m)
    }

    /// Does `self` miss a level that `old` met?
    fn spoils(&self, old: &Eval) -> bool {
        self.met.iter().zip(&old.met).any(|(&n, &o)| o && !n)
    }

    /// Is `self` lexicographically better than `old`? A level missed by both decides alone:
    /// the LM must make progress on the highest level it misses.
    fn better_than(&self, old: &Eval) -> bool {
        self.compare(old, false)
    }

    /// As [`Self::better_than`], but a missed level left as it was passes the judgement on
    /// to the next level: an analytic stage that bends a leg toward its foot target while the
    /// hands are still off is an improvement. (In the LM this would let it creep on lower
    /// levels for its whole iteration budget.)
    fn better_deferring(&self, old: &Eval) -> bool {
        self.compare(old, true)
    }

    fn compare(&self, old: &Eval, defer: bool) -> bool {
        for k in 0..self.cost.len() {
            match (old.met[k], self.met[k]) {
                (true, true) => continue,
                (true, false) => return false,
                (false, true) => return true,
                (false, false) => {
                    if self.cost[k] < old.cost[k] * (1.0 - 1e-12) {
                        return true;
                    }
                    if !defer || self.cost[k] > old.cost[k] * (1.0 + 1e-12) {
                        return false;
                    }
                }
            }
        }
        self.posture < old.posture
    }
}

struct Solver<'m> {
    m: &'m Model,
    opts: IkOptions,
    limbs: Vec<[usize; 3]>,
}

impl Solver<'_> {
    fn evaluate(&self, prob: &Problem, p: &Pose, reference: &Pose) -> Eval {
        // A margin below the tolerance, so that the f32 output still meets it.
        let tol = 0.9 * self.opts.tolerance as f64;
        let mut cost = Vec::with_capacity(prob.levels.len());
        let mut met = Vec::with_capacity(prob.levels.len());
        for lvl in &prob.levels {
            let mut c = 0.0;
            let mut ok = true;
            for t in lvl {
                let r = prob.residual(p, t).length();
                c += t.3 * t.3 * r * r;
                ok &= r <= tol;
            }
            cost.push(c);
            met.push(ok);
        }
        let posture = self
            .m
            .posture_delta(p, reference)
            .iter()
            .map(|d| d * d)
            .sum();
        Eval { cost, met, posture }
    }

    /// Weighted Jacobian rows and desired changes of one level.
    fn level_rows(
        &self,
        prob: &Problem,
        lvl: &[(bool, usize, usize, f64)],
        p: &Pose,
        axes: &[DVec3],
    ) -> (Vec<f64>, Vec<f64>) {
        let n = self.m.n;
        let mut jac = vec![0.0; lvl.len() * 3 * n];
        let mut e = Vec::with_capacity(lvl.len() * 3);
        for (ti, t) in lvl.iter().enumerate() {
            let &(is_ori, _, j, w) = t;
            let r = prob.residual(p, t) * w;
            e.extend_from_slice(&r.to_array());
            let rows = &mut jac[ti * 3 * n..(ti + 1) * 3 * n];
            let mut put = |v: usize, c: DVec3| {
                rows[v] = c.x * w;
                rows[n + v] = c.y * w;
                rows[2 * n + v] = c.z * w;
            };
            if !is_ori {
                put(0, DVec3::X);
                put(1, DVec3::Y);
                put(2, DVec3::Z);
            }
            let own = if is_ori { Some(j) } else { None };
            for &a in self.m.ancestors[j].iter().chain(own.iter()) {
                let v = self.m.var[a];
                if v == usize::MAX {
                    continue;
                }
                for s in 0..3 {
                    let ax = axes[v + s];
                    let c = if is_ori {
                        ax
                    } else {
                        ax.cross(p.pos[j] - p.pos[a])
                    };
                    put(v + s, c);
                }
            }
        }
        (jac, e)
    }

    /// One prioritised, damped step with the unknowns outside `free` held at `d0`.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        levels: &[(Vec<f64>, Vec<f64>)],
        free: &[bool],
        d0: &[f64],
        lambda: f64,
        posture: &[f64],
        posture_scale: f64,
    ) -> Vec<f64> {
        let n = self.m.n;
        let mut dx = d0.to_vec();
        // Rows of all higher levels (masked), and the Cholesky factor of their Gram matrix.
        let mut aug: Vec<f64> = Vec::new();
        let mut chol: Vec<f64> = Vec::new();
        let mut maug = 0;
        for (jac, e) in levels {
            let m = e.len();
            if m == 0 {
                continue;
            }
            let mut jm = jac.clone();
            for r in 0..m {
                for c in 0..n {
                    if !free[c] {
                        jm[r * n + c] = 0.0;
                    }
                }
            }
            // Residual still to remove at this level after the steps taken so far.
            let mut rhs: Vec<f64> = (0..m)
                .map(|r| e[r] - dot(&jac[r * n..(r + 1) * n], &dx))
                .collect();
            // A = Jm · N, N the projector onto the null space of the higher rows.
            let a = if maug > 0 {
                project_rows(&jm, m, &aug, maug, &chol, n)
            } else {
                jm.clone()
            };
            let mut g = gram(&a, m, n);
            for r in 0..m {
                g[r * m + r] += lambda * lambda;
            }
            if cholesky(&mut g, m) {
                chol_solve(&g, m, &mut rhs);
                for r in 0..m {
                    let y = rhs[r];
                    for c in 0..n {
                        dx[c] += a[r * n + c] * y;
                    }
                }
            }
            aug.extend_from_slice(&jm);
            maug += m;
            chol = gram(&aug, maug, n);
            for r in 0..maug {
                chol[r * maug + r] += PROJ_EPS;
            }
            if !cholesky(&mut chol, maug) {
                // Cannot happen for a regularised Gram matrix unless it is non-finite.
                return d0.to_vec();
            }
        }
        let pw = self.opts.posture_weight as f64;
        if pw > 0.0 && posture_scale > 0.0 {
            let mut z: Vec<f64> = (0..n)
                .map(|c| if free[c] { posture[c] - dx[c] } else { 0.0 })
                .collect();
            if maug > 0 {
                let pz = project_rows(&z, 1, &aug, maug, &chol, n);
                z = pz;
            }
            let s = posture_scale * pw / (pw + lambda * lambda);
            for c in 0..n {
                dx[c] += s * z[c];
            }
        }
        dx
    }

    /// A step that respects the joint limits: unknowns that would leave their box go onto
    /// the bound and the step is solved again without them.
    fn limited_step(
        &self,
        p: &Pose,
        levels: &[(Vec<f64>, Vec<f64>)],
        lambda: f64,
        posture: &[f64],
        posture_scale: f64,
    ) -> Vec<f64> {
        let n = self.m.n;
        let mut free = self.m.movable.clone();
        let mut d0 = vec![0.0; n];
        let mut dx = self.step(levels, &free, &d0, lambda, posture, posture_scale);
        for _round in 0..4 {
            let mut changed = false;
            for k in 0..self.m.len() {
                if self.m.kind[k] != Kind::Euler {
                    continue;
                }
                let v = self.m.var[k];
                for s in 0..3 {
                    if !free[v + s] {
                        continue;
                    }
                    let x = p.euler[k][s] + dx[v + s];
                    let (lo, hi) = (self.m.lower[k][s], self.m.upper[k][s]);
                    if x < lo || x > hi {
                        free[v + s] = false;
                        d0[v + s] = x.clamp(lo, hi) - p.euler[k][s];
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
            dx = self.step(levels, &free, &d0, lambda, posture, posture_scale);
        }
        dx
    }

    /// Kabsch/Horn fit of the root to the top-priority position targets.
    fn fit_root(&self, prob: &Problem, p: &Pose) -> Option<Pose> {
        let lvl = prob.levels.first()?;
        let pts: Vec<(DVec3, DVec3, f64)> = lvl
            .iter()
            .filter(|t| !t.0)
            .map(|t| (p.pos[t.2], prob.pos[t.1], t.3 * t.3))
            .collect();
        if pts.is_empty() {
            return None;
        }
        // Pivot: the root joint's own target if it has one (at any level: a seated pelvis held
        // below the hands stays on the seat), else the weighted centroids.
        let pinned = prob
            .levels
            .iter()
            .find_map(|l| l.iter().find(|t| !t.0 && t.2 == 0))
            .map(|t| prob.pos[t.1]);
        let wsum: f64 = pts.iter().map(|x| x.2).sum();
        let (pc, tc) = match pinned {
            Some(t) => (p.pos[0], t),
            None => (
                pts.iter().map(|x| x.0 * x.2).sum::<DVec3>() / wsum,
                pts.iter().map(|x| x.1 * x.2).sum::<DVec3>() / wsum,
            ),
        };
        let mut rot = DQuat::IDENTITY;
        if pts.len() >= 3 && self.m.kind[0] != Kind::Fixed {
            let mut h = [[0.0f64; 3]; 3];
            for (a, b, w) in &pts {
                let (a, b) = ((*a - pc).to_array(), (*b - tc).to_array());
                for (r, hr) in h.iter_mut().enumerate() {
                    for (c, hrc) in hr.iter_mut().enumerate() {
                        *hrc += w * a[r] * b[c];
                    }
                }
            }
            rot = horn(&h)?;
        }
        let mut q = p.clone();
        let new_root_joint = tc + rot * (p.pos[0] - pc);
        q.root = new_root_joint - self.m.offsets[0];
        self.m.set_local(&mut q, 0, rot * p.local[0]);
        self.m.fk(&mut q);
        Some(q)
    }

    /// Analytic two-bone IK of limb `[a, b, c]` toward `target`, pole from the reference pose.
    fn two_bone(
        &self,
        p: &Pose,
        limb: [usize; 3],
        target: DVec3,
        reference: &Pose,
    ) -> Option<Pose> {
        let m = self.m;
        let [a, b, c] = limb;
        if m.parents[c] != b as i32 || m.parents[b] != a as i32 || m.kind[a] == Kind::Fixed {
            return None;
        }
        let mut q = p.clone();
        let l1 = (p.pos[b] - p.pos[a]).length();
        let l2 = (p.pos[c] - p.pos[b]).length();
        let ta = target - p.pos[a];
        if ta.length() < 1e-9 || l1 < 1e-9 || l2 < 1e-9 {
            return None;
        }
        let d = ta.length().clamp((l1 - l2).abs() + 1e-9, l1 + l2 - 1e-9);
        // Bend: rotate the middle joint about its hinge so that |A − C| = d.
        if m.kind[b] != Kind::Fixed {
            let axes = m.axes(p);
            let v0 = m.var[b];
            let bc = (p.pos[c] - p.pos[b]).normalize();
            let mut best: Option<(usize, f64)> = None;
            for s in 0..3 {
                if !m.movable[v0 + s] {
                    continue;
                }
                let range = if m.kind[b] == Kind::Euler {
                    m.upper[b][s] - m.lower[b][s]
                } else {
                    2.0 * PI
                };
                let score = range * axes[v0 + s].cross(bc).length();
                if score > 1e-6 && best.map_or(true, |(_, sc)| score > sc) {
                    best = Some((s, score));
                }
            }
            if let Some((s, _)) = best {
                let ax = axes[v0 + s];
                let u = p.pos[a] - p.pos[b];
                let v = p.pos[c] - p.pos[b];
                let kk = (u.length_squared() + v.length_squared() - d * d) / 2.0;
                let r0 = u.dot(ax) * v.dot(ax);
                let pp = u.dot(v) - r0;
                let qq = u.dot(ax.cross(v));
                let amp = (pp * pp + qq * qq).sqrt();
                if amp > 1e-12 {
                    let base = qq.atan2(pp);
                    let off = ((kk - r0) / amp).clamp(-1.0, 1.0).acos();
                    let mut cands = [base + off, base - off];
                    for c in cands.iter_mut() {
                        *c = wrap(*c);
                    }
                    let phi = match m.kind[b] {
                        Kind::Euler => {
                            let (lo, hi) = (m.lower[b][s], m.upper[b][s]);
                            let x0 = p.euler[b][s];
                            // Prefer the solution inside the box, then the smaller change.
                            let dist = |phi: f64| {
                                let x = x0 + phi;
                                let out = (lo - x).max(0.0) + (x - hi).max(0.0);
                                (out, phi.abs())
                            };
                            let (d1, d2) = (dist(cands[0]), dist(cands[1]));
                            if d1 <= d2 {
                                cands[0]
                            } else {
                                cands[1]
                            }
                        }
                        _ => {
                            if cands[0].abs() <= cands[1].abs() {
                                cands[0]
                            } else {
                                cands[1]
                            }
                        }
                    };
                    match m.kind[b] {
                        Kind::Euler => {
                            let mut e = q.euler[b];
                            e[s] += phi;
                            m.set_euler(&mut q, b, e);
                        }
                        _ => {
                            let g = q.glob[b];
                            let local =
                                q.local[b] * DQuat::from_axis_angle(g.conjugate() * ax, phi);
                            m.set_local(&mut q, b, local);
                        }
                    }
                    m.fk(&mut q);
                }
            }
        }
        // Swing the upper joint so the end points at the target, then twist toward the pole.
        let ca = q.pos[c] - q.pos[a];
        if ca.length() < 1e-9 {
            return None;
        }
        let dir = ta.normalize();
        let swing = DQuat::from_rotation_arc(ca.normalize(), dir);
        let mut world = swing * q.glob[a];
        let bend = swing * (q.pos[b] - q.pos[a]);
        let rb = reference.pos[b] - reference.pos[a];
        let rc = (reference.pos[c] - reference.pos[a]).normalize_or_zero();
        let pole_ref = rb - rc * rb.dot(rc);
        if pole_ref.length() > 0.05 * l1 {
            // The reference's bend direction, carried by the root's change of rotation.
            let pole = (q.glob[0] * reference.glob[0].conjugate()) * pole_ref;
            let pb = bend - dir * bend.dot(dir);
            let pp = pole - dir * pole.dot(dir);
            if pb.length() > 1e-6 * l1 && pp.length() > 1e-6 * l1 {
                let ang = pb.cross(pp).dot(dir).atan2(pb.dot(pp));
                world = DQuat::from_axis_angle(dir, ang) * world;
            }
        }
        let local = m.parent_glob(&q, a).conjugate() * world;
        m.set_local(&mut q, a, local);
        m.fk(&mut q);
        Some(q)
    }

    fn solve(&self, prob: &Problem, init: Pose, reference: &Pose) -> (Pose, u32) {
        let ev0 = self.evaluate(prob, &init, reference);
        let fast = ev0.met.first() == Some(&false);
        let (pose, ev, it) = self.descend(
            prob,
            init.clone(),
            ev0,
            reference,
            fast,
            self.opts.iterations,
        );
        if !fast || ev.met[0] {
            return (pose, it);
        }
        // The fast path led into a local minimum: descend once more from the start pose alone
        // (with a fresh iteration budget) and keep the better end.
        let ev0 = self.evaluate(prob, &init, reference);
        let (p2, e2, it2) = self.descend(prob, init, ev0, reference, false, self.opts.iterations);
        if e2.better_than(&ev) {
            (p2, it + it2)
        } else {
            (pose, it + it2)
        }
    }

    /// Analytic two-bone IK of every limb whose end has a position target, each stage kept
    /// only if it improves the prioritised cost.
    fn reach(
        &self,
        prob: &Problem,
        mut pose: Pose,
        mut ev: Eval,
        reference: &Pose,
    ) -> (Pose, Eval) {
        for limb in &self.limbs {
            let end = limb[2];
            // The end's highest-priority position target: a lower-level one matters too (the
            // LM cannot bend a straight knee toward a foot target: at full extension the
            // hip–foot distance does not change to first order, so it drags the root instead).
            let tgt = prob
                .levels
                .iter()
                .find_map(|l| l.iter().find(|t| !t.0 && t.2 == end))
                .map(|t| prob.pos[t.1]);
            if let Some(c) = tgt.and_then(|t| self.two_bone(&pose, *limb, t, reference)) {
                let e = self.evaluate(prob, &c, reference);
                if e.better_deferring(&ev) {
                    pose = c;
                    ev = e;
                }
            }
        }
        (pose, ev)
    }

    /// Optional fast path, then LM iterations (at most `iterations`).
    fn descend(
        &self,
        prob: &Problem,
        init: Pose,
        ev0: Eval,
        reference: &Pose,
        fast: bool,
        iterations: u32,
    ) -> (Pose, Eval, u32) {
        let mut pose = init;
        let mut ev = ev0;
        if fast {
            if let Some(c) = self.fit_root(prob, &pose) {
                let e = self.evaluate(prob, &c, reference);
                if e.better_than(&ev) {
                    pose = c;
                    ev = e;
                }
            }
            (pose, ev) = self.reach(prob, pose, ev, reference);
        }
        // Levenberg–Marquardt with strict priorities.
        let mut lambda = LAMBDA0;
        let mut it = 0;
        // Once every target is met, iterations go on only while the posture still improves
        // noticeably (each step keeps every target met).
        let mut improving = self.opts.posture_weight > 0.0 && ev.posture > 1e-12;
        while it < iterations && (!ev.all_met() || improving) {
            it += 1;
            let axes = self.m.axes(&pose);
            let levels: Vec<(Vec<f64>, Vec<f64>)> = prob
                .levels
                .iter()
                .map(|l| self.level_rows(prob, l, &pose, &axes))
                .collect();
            let posture = self.m.posture_delta(&pose, reference);
            let mut accepted = false;
            while lambda <= LAMBDA_MAX {
                // Posture joins in once the top level is met: pulled along earlier, it slows the
                // top-priority targets down (and can stall them) through the nonlinearity. Its
                // step is free of the targets only to first order: when a full step spoils
                // them, shorter ones are tried, then none, before the damping grows.
                let top_met = ev.met.first().copied().unwrap_or(true);
                let scales: &[f64] = if self.opts.posture_weight > 0.0 && top_met {
                    &[1.0, 0.3, 0.0]
                } else {
                    &[0.0]
                };
                for &scale in scales {
                    let dx = self.limited_step(&pose, &levels, lambda, &posture, scale);
                    let mut cand = self.m.apply(&pose, &dx);
                    let mut e = self.evaluate(prob, &cand, reference);
                    // A step that spoils a met level (a posture step, or a lower level's step,
                    // both free of the higher levels only to first order) gets up to two
                    // restoring steps (targets only, from the new pose) before it is judged.
                    for _ in 0..2 {
                        if e.better_than(&ev) || !e.spoils(&ev) {
                            break;
                        }
                        // Only the levels that were met are restored (lightly damped): the
                        // lower ones would push on with the step that spoiled them.
                        let axes = self.m.axes(&cand);
                        let lv: Vec<(Vec<f64>, Vec<f64>)> = prob
                            .levels
                            .iter()
                            .zip(&ev.met)
                            .take_while(|(_, &met)| met)
                            .map(|(l, _)| self.level_rows(prob, l, &cand, &axes))
                            .collect();
                        let fix = self.limited_step(&cand, &lv, RESTORE_LAMBDA, &posture, 0.0);
                        cand = self.m.apply(&cand, &fix);
                        e = self.evaluate(prob, &cand, reference);
                    }
                    if e.better_than(&ev) {
                        if ev.all_met() {
                            improving = ev.posture - e.posture > 1e-2 * ev.posture;
                        }
                        pose = cand;
                        ev = e;
                        accepted = true;
                        break;
                    }
                }
                if accepted {
                    lambda = (lambda * 0.3).max(LAMBDA_MIN);
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                break;
            }
        }
        (pose, ev, it)
    }
}

fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a < -PI {
        a += 2.0 * PI;
    }
    a
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `A Aᵀ` of an `m × n` row-major matrix.
fn gram(a: &[f64], m: usize, n: usize) -> Vec<f64> {
    let mut g = vec![0.0; m * m];
    for r in 0..m {
        for c in 0..=r {
            let v = dot(&a[r * n..(r + 1) * n], &a[c * n..(c + 1) * n]);
            g[r * m + c] = v;
            g[c * m + r] = v;
        }
    }
    g
}

/// In-place Cholesky (lower triangle) of an SPD `m × m` matrix; false if not SPD.
fn cholesky(g: &mut [f64], m: usize) -> bool {
    for j in 0..m {
        let mut d = g[j * m + j];
        for k in 0..j {
            d -= g[j * m + k] * g[j * m + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        g[j * m + j] = d;
        for i in j + 1..m {
            let mut s = g[i * m + j];
            for k in 0..j {
                s -= g[i * m + k] * g[j * m + k];
            }
            g[i * m + j] = s / d;
        }
    }
    true
}

/// Solve `L Lᵀ x = b` in place.
fn chol_solve(l: &[f64], m: usize, b: &mut [f64]) {
    for i in 0..m {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * m + k] * b[k];
        }
        b[i] = s / l[i * m + i];
    }
    for i in (0..m).rev() {
        let mut s = b[i];
        for k in i + 1..m {
            s -= l[k * m + i] * b[k];
        }
        b[i] = s / l[i * m + i];
    }
}

/// Rows `x` (`m × n`) projected onto the null space of `aug` (`maug × n`):
/// `x − (x augᵀ)(aug augᵀ + ε)⁻¹ aug`, with `chol` the factor of the bracket.
fn project_rows(x: &[f64], m: usize, aug: &[f64], maug: usize, chol: &[f64], n: usize) -> Vec<f64> {
    let mut out = x.to_vec();
    let mut y = vec![0.0; maug];
    for r in 0..m {
        let row = &x[r * n..(r + 1) * n];
        for (k, yk) in y.iter_mut().enumerate() {
            *yk = dot(row, &aug[k * n..(k + 1) * n]);
        }
        chol_solve(chol, maug, &mut y);
        let o = &mut out[r * n..(r + 1) * n];
        for (k, yk) in y.iter().enumerate() {
            let arow = &aug[k * n..(k + 1) * n];
            for c in 0..n {
                o[c] -= yk * arow[c];
            }
        }
    }
    out
}

/// The rotation `R` maximising `Σ w bᵢ·R aᵢ` given `H = Σ w aᵢ bᵢᵀ` (Horn 1987).
fn horn(h: &[[f64; 3]; 3]) -> Option<DQuat> {
    let (sxx, sxy, sxz) = (h[0][0], h[0][1], h[0][2]);
    let (syx, syy, syz) = (h[1][0], h[1][1], h[1][2]);
    let (szx, szy, szz) = (h[2][0], h[2][1], h[2][2]);
    // Symmetric 4×4 matrix in (w, x, y, z).
    let nm = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    // Largest eigenvector by shifted power iteration (the shift makes the spectrum positive).
    let shift: f64 = nm.iter().flatten().map(|v| v.abs()).sum::<f64>() + 1e-12;
    let mut v = [1.0, 0.1, 0.1, 0.1];
    for _ in 0..200 {
        let mut w = [0.0; 4];
        for r in 0..4 {
            w[r] = shift * v[r] + (0..4).map(|c| nm[r][c] * v[c]).sum::<f64>();
        }
        let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm < 1e-300 || !norm.is_finite() {
            return None;
        }
        v = w.map(|x| x / norm);
    }
    Some(DQuat::from_xyzw(v[1], v[2], v[3], v[0]).normalize())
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
        .map(|k| {
            let mut levels: Vec<Vec<(bool, usize, usize, f64)>> = vec![Vec::new(); prios.len()];
            let lvl = |p: u32| prios.binary_search(&p).unwrap_or(0);
            for i in 0..np {
                let w = problems.position_weights[k * np + i] as f64;
                if w > 0.0 {
                    levels[lvl(spec.position_priorities[i])].push((
                        false,
                        i,
                        spec.position_joints[i],
                        w,
                    ));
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
        })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{euler_to_quat, JointLimits};

    /// Root, spine, an arm (shoulder, elbow hinge about y, wrist end site) and a leg (hip,
    /// knee hinge about x, ankle end site).
    fn body() -> Skeleton {
        let pi = std::f32::consts::PI;
        let parents = vec![-1, 0, 1, 2, 3, 0, 5, 6];
        let offsets = vec![
            Vec3::ZERO,
            Vec3::new(0.0, 0.3, 0.0),
            Vec3::new(0.2, 0.2, 0.0),
            Vec3::new(0.3, 0.0, 0.0),
            Vec3::new(0.25, 0.0, 0.0),
            Vec3::new(0.1, -0.05, 0.0),
            Vec3::new(0.0, -0.45, 0.0),
            Vec3::new(0.0, -0.45, 0.0),
        ];
        let lo = vec![
            Vec3::splat(-pi),
            Vec3::splat(-0.4),
            Vec3::new(-1.5, -2.0, -1.7),
            Vec3::new(-1.6, -2.6, 0.0),
            Vec3::ZERO,
            Vec3::new(-2.2, -0.7, -0.4),
            Vec3::ZERO,
            Vec3::ZERO,
        ];
        let hi = vec![
            Vec3::splat(pi),
            Vec3::splat(0.5),
            Vec3::new(1.5, 0.8, 1.5),
            Vec3::new(1.6, 0.0, 0.0),
            Vec3::ZERO,
            Vec3::new(0.5, 0.7, 0.9),
            Vec3::new(2.5, 0.0, 0.0),
            Vec3::ZERO,
        ];
        Skeleton::new(
            parents,
            offsets,
            JointLimits {
                lower: lo,
                upper: hi,
            },
        )
        .unwrap()
    }

    fn rest(n: usize, j: usize) -> (Vec<Quat>, Vec<Vec3>) {
        (
            vec![Quat::IDENTITY; n * j],
            vec![Vec3::new(0.0, 1.0, 0.0); n],
        )
    }

    fn solve(
        sk: &Skeleton,
        spec: &IkSpec,
        pos: &[Vec3],
        w: &[f32],
        n: usize,
    ) -> Result<IkSolution> {
        let (rot, root) = rest(n, sk.len());
        solve_from(sk, spec, pos, w, &rot, &root)
    }

    /// Solve from (and toward) the given pose.
    fn solve_from(
        sk: &Skeleton,
        spec: &IkSpec,
        pos: &[Vec3],
        w: &[f32],
        rot: &[Quat],
        root: &[Vec3],
    ) -> Result<IkSolution> {
        let pr = IkProblems {
            positions: pos,
            position_weights: w,
            orientations: &[],
            orientation_weights: &[],
            reference_rotations: rot,
            reference_roots: root,
            init_rotations: rot,
            init_roots: root,
        };
        solve_ik(sk, spec, &pr, &IkOptions::default())
    }

    fn spec(joints: Vec<usize>, prios: Vec<u32>) -> IkSpec {
        IkSpec {
            position_joints: joints,
            position_priorities: prios,
            limbs: vec![[2, 3, 4], [5, 6, 7]],
            ..Default::default()
        }
    }

    /// Targets from a pose inside the limits are reached, and the limits hold.
    #[test]
    fn reaches_targets_of_a_pose_within_limits() {
        let sk = body();
        let e = [
            Vec3::new(0.3, 1.0, 0.1),
            Vec3::new(0.2, -0.1, 0.1),
            Vec3::ZERO,
            Vec3::new(0.4, -0.9, -0.6),
            Vec3::new(0.3, -1.2, 0.0),
            Vec3::ZERO,
            Vec3::new(-1.0, 0.3, 0.2),
            Vec3::new(1.2, 0.0, 0.0),
            Vec3::ZERO,
        ];
        let rot: Vec<Quat> = (0..sk.len()).map(|k| euler_to_quat(e[k.min(8)])).collect();
        let (p, _) = sk.forward(&rot, Vec3::new(0.1, 0.9, -0.2));
        let s = spec(vec![0, 4, 7], vec![0, 0, 0]);
        let out = solve(&sk, &s, &[p[0], p[4], p[7]], &[1.0; 3], 1).unwrap();
        for r in &out.position_residuals {
            assert!(*r < 1e-3, "residuals {:?}", out.position_residuals);
        }
        for k in 0..sk.len() {
            assert!(sk.limits().violation(k, out.rotations[k]) < 1e-4);
        }
        assert_eq!(out.rotations[4], Quat::IDENTITY);
    }

    /// A seated pose: the hand is on top, the root and the foot one level below. The foot's
    /// target needs a bent knee, which the LM cannot start from a straight leg (it would drag
    /// the root toward the foot instead): the analytic stage bends it, and the root stays.
    #[test]
    fn lower_level_root_and_foot_hold_while_the_hand_reaches() {
        let sk = body();
        let root = Vec3::new(0.0, 1.0, 0.0);
        let hand = Vec3::new(0.5, 1.2, 0.3);
        let foot = Vec3::new(0.1, 0.5, 0.45);
        let s = spec(vec![4, 0, 7], vec![0, 1, 1]);
        let out = solve(&sk, &s, &[hand, root, foot], &[1.0; 3], 1).unwrap();
        for r in &out.position_residuals {
            assert!(*r < 1e-3, "residuals {:?}", out.position_residuals);
        }
    }

    /// Joints fixed on request keep their start rotation; the others reach.
    #[test]
    fn fixed_joints_keep_their_start_rotation() {
        let sk = body();
        let mut s = spec(vec![0, 4], vec![0, 1]);
        s.fixed = vec![false, true, false, false, false, true, true, true];
        let (mut rot, root) = rest(1, sk.len());
        rot[1] = euler_to_quat(Vec3::new(0.3, -0.2, 0.1));
        rot[6] = euler_to_quat(Vec3::new(1.0, 0.0, 0.0));
        let (p, _) = sk.forward(&rot, root[0]);
        let hand = p[4] + Vec3::new(0.0, 0.1, 0.1);
        let out = solve_from(&sk, &s, &[p[0], hand], &[1.0, 1.0], &rot, &root).unwrap();
        for k in [1, 5, 6, 7] {
            assert!(
                out.rotations[k].angle_between(rot[k]) < 1e-5,
                "joint {k} moved"
            );
        }
        assert!(
            out.position_residuals[1] < 1e-3,
            "{:?}",
            out.position_residuals
        );
    }

    /// A conflicting low-priority target never pulls the high-priority one off.
    #[test]
    fn lower_priority_cannot_pull_higher_off() {
        let sk = body();
        let hand = Vec3::new(0.5, 1.2, 0.3);
        let far = Vec3::new(-2.0, 3.0, 2.0);
        let s = spec(vec![4, 4], vec![0, 1]);
        let out = solve(&sk, &s, &[hand, far], &[1.0, 1.0], 1).unwrap();
        assert!(
            out.position_residuals[0] < 1e-3,
            "{:?}",
            out.position_residuals
        );
        // Swapped priorities: now the far one wins as much as it can.
        let s = spec(vec![4, 4], vec![1, 0]);
        let out2 = solve(&sk, &s, &[hand, far], &[1.0, 1.0], 1).unwrap();
        assert!(out2.position_residuals[1] < out.position_residuals[1]);
    }

    #[test]
    fn weight_zero_disables_and_batch_is_per_problem() {
        let sk = body();
        let s = spec(vec![4], vec![0]);
        let t = [Vec3::new(0.5, 1.2, 0.3), Vec3::new(0.5, 1.2, 0.3)];
        let out = solve(&sk, &s, &t, &[1.0, 0.0], 2).unwrap();
        assert!(out.position_residuals[0] < 1e-3);
        assert_eq!(out.iterations[1], 0);
        assert_eq!(out.roots[1], Vec3::new(0.0, 1.0, 0.0));
        let single = solve(&sk, &s, &t[..1], &[1.0], 1).unwrap();
        assert_eq!(single.rotations[..], out.rotations[..sk.len()]);
    }

    #[test]
    fn rejects_non_finite_targets() {
        let sk = body();
        let s = spec(vec![4], vec![0]);
        let err = solve(&sk, &s, &[Vec3::new(f32::NAN, 0.0, 0.0)], &[1.0], 1).unwrap_err();
        assert!(matches!(err, Error::Input(m) if m.contains("joint 4")));
    }

    /// Random poses inside the limits: hand, foot and root targets are reached from the rest
    /// pose, and `JointLimits::violation` stays below 1e-4 rad.
    #[test]
    fn random_poses_are_reached_within_limits() {
        let sk = body();
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = |lo: f32, hi: f32| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            lo + (hi - lo) * ((state >> 40) as f32 / (1u64 << 24) as f32)
        };
        let n = 64;
        let mut pos = Vec::new();
        for _ in 0..n {
            let rot: Vec<Quat> = (0..sk.len())
                .map(|k| {
                    let (lo, hi) = (sk.limits().lower[k], sk.limits().upper[k]);
                    let cap = std::f32::consts::FRAC_PI_2 - 0.05;
                    let e = if k == 0 {
                        Vec3::new(uniform(-0.3, 0.3), uniform(-3.1, 3.1), uniform(-0.3, 0.3))
                    } else {
                        Vec3::new(
                            uniform(lo.x, hi.x),
                            uniform(lo.y.max(-cap), hi.y.min(cap)),
                            uniform(lo.z, hi.z),
                        )
                    };
                    euler_to_quat(e)
                })
                .collect();
            let root = Vec3::new(uniform(-1.0, 1.0), uniform(0.7, 1.1), uniform(-1.0, 1.0));
            let (p, _) = sk.forward(&rot, root);
            pos.extend([p[0], p[4], p[7]]);
        }
        let s = spec(vec![0, 4, 7], vec![0, 0, 0]);
        let out = solve(&sk, &s, &pos, &vec![1.0; 3 * n], n).unwrap();
        let within = out.position_residuals.iter().filter(|&&r| r < 1e-3).count();
        assert!(
            within as f32 >= 0.99 * (3 * n) as f32,
            "{within} of {}",
            3 * n
        );
        for (i, q) in out.rotations.iter().enumerate() {
            assert!(sk.limits().violation(i % sk.len(), *q) <= 1e-4);
        }
    }

    #[test]
    fn horn_recovers_a_rotation() {
        let r = DQuat::from_euler(EulerRot::ZYX, 2.5, 0.3, -0.4);
        let pts = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(1.0, 2.0, -1.0)];
        let mut h = [[0.0; 3]; 3];
        for a in pts {
            let b = r * a;
            for i in 0..3 {
                for j in 0..3 {
                    h[i][j] += a[i] * b[j];
                }
            }
        }
        let q = horn(&h).unwrap();
        assert!(q.dot(r).abs() > 1.0 - 1e-9);
    }
}
