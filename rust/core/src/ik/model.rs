//! The skeleton seen as unknowns: joint kinds, Euler/rotation-vector parametrisation, FK and
//! the posture delta.

use super::*;

pub(crate) const PI: f64 = std::f64::consts::PI;

/// Limited joints keep their Euler `y` this far (rad) from ±π/2: the limit box is checked on
/// the canonical decomposition (`|y| ≤ π/2`), which is ill-conditioned in f32 at gimbal lock.
pub(crate) const GIMBAL_MARGIN: f64 = 0.02;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Kind {
    Fixed,
    Euler,
    Free,
}

/// The skeleton seen as unknowns.
pub(crate) struct Model {
    pub(crate) parents: Vec<i32>,
    pub(crate) offsets: Vec<DVec3>,
    pub(crate) lower: Vec<DVec3>,
    pub(crate) upper: Vec<DVec3>,
    pub(crate) kind: Vec<Kind>,
    /// First of the joint's 3 unknowns (`usize::MAX` for fixed joints); 0..3 is the root position.
    pub(crate) var: Vec<usize>,
    /// Unknowns that may move at all (zero-width Euler axes may not).
    pub(crate) movable: Vec<bool>,
    /// Strict ancestors of each joint (root first).
    pub(crate) ancestors: Vec<Vec<usize>>,
    pub(crate) n: usize,
}

pub(crate) fn euler_of(q: DQuat) -> DVec3 {
    let (z, y, x) = q.to_euler(EulerRot::ZYX);
    DVec3::new(x, y, z)
}

pub(crate) fn quat_of(e: DVec3) -> DQuat {
    DQuat::from_euler(EulerRot::ZYX, e.z, e.y, e.x)
}

pub(crate) fn dq(q: Quat) -> DQuat {
    DQuat::from_xyzw(q.x as f64, q.y as f64, q.z as f64, q.w as f64)
}

pub(crate) fn dv(v: Vec3) -> DVec3 {
    v.as_dvec3()
}

/// Rotation vector of the rotation taking `from` to `to` (world frame: `to · from⁻¹`).
pub(crate) fn rot_error(to: DQuat, from: DQuat) -> DVec3 {
    let mut d = to * from.conjugate();
    if d.w < 0.0 {
        d = -d;
    }
    d.normalize().to_scaled_axis()
}

impl Model {
    pub(crate) fn new(skel: &Skeleton, fixed: &[bool]) -> Model {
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

    pub(crate) fn len(&self) -> usize {
        self.parents.len()
    }

    /// A pose from f32 local rotations, projected into the limits.
    pub(crate) fn pose(&self, rot: &[Quat], root: Vec3) -> Pose {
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

    pub(crate) fn set_euler(&self, p: &mut Pose, k: usize, e: DVec3) {
        let e = e.clamp(self.lower[k], self.upper[k]);
        p.euler[k] = e;
        p.local[k] = quat_of(e);
    }

    /// Set joint `k`'s local rotation (projected into its limits; fixed joints stay).
    pub(crate) fn set_local(&self, p: &mut Pose, k: usize, q: DQuat) {
        match self.kind[k] {
            Kind::Fixed => {}
            Kind::Free => p.local[k] = q.normalize(),
            Kind::Euler => self.set_euler(p, k, euler_of(q.normalize())),
        }
    }

    pub(crate) fn fk(&self, p: &mut Pose) {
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

    pub(crate) fn parent_glob(&self, p: &Pose, k: usize) -> DQuat {
        match self.parents[k] {
            x if x < 0 => DQuat::IDENTITY,
            x => p.glob[x as usize],
        }
    }

    /// World rotation axis of each unknown (root position unknowns: unused).
    pub(crate) fn axes(&self, p: &Pose) -> Vec<DVec3> {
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
    pub(crate) fn apply(&self, p: &Pose, dx: &[f64]) -> Pose {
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
    pub(crate) fn posture_delta(&self, p: &Pose, r: &Pose) -> Vec<f64> {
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
pub(crate) struct Pose {
    pub(crate) root: DVec3,
    pub(crate) local: Vec<DQuat>,
    /// Euler angles of limited joints (meaningless for free and fixed joints).
    pub(crate) euler: Vec<DVec3>,
    pub(crate) pos: Vec<DVec3>,
    pub(crate) glob: Vec<DQuat>,
}
