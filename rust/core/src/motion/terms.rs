//! The residuals of the space-time solve and their Gauss–Newton normal equations.
//!
//! Per frame: position targets `w (p_j − t)`, posture `w_p (x − x_ref)` per unknown, capsule
//! samples `w_c · max(0, r + margin − d)` against the furniture (and the floor plane). Across
//! frames: first and second differences of the *offset from the reference pose* per joint
//! (`e_f = x_f ⊖ ref_f`), weighted by the joint's lever (how far its subtree reaches), so that
//! what the solve adds to the reference changes smoothly, while the reference's own motion
//! (the source's) passes through untouched.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use super::banded::Band;
use super::collide::{surface_distance, Sample};
use super::MotionOptions;
use crate::ik::model::{Kind, Model, Pose};
use crate::scene::SceneGeometry;

/// A position target of one frame: joint, world position (m), weight (residual multiplier).
pub(crate) type Target = (usize, DVec3, f64);

/// Everything a window's residuals need besides the poses.
pub(crate) struct Terms<'a> {
    pub(crate) m: &'a Model,
    pub(crate) samples: &'a [Sample],
    pub(crate) scene: Option<&'a SceneGeometry>,
    pub(crate) floor: Option<f64>,
    pub(crate) opts: &'a MotionOptions,
    /// Per joint: the farthest its subtree reaches at rest (m, ≥ 5 cm).
    pub(crate) lever: Vec<f64>,
}

/// One frame's share of the normal equations: `h` (`n × n`, row-major) and `b = −Jᵀr`.
pub(crate) struct FrameSystem {
    pub(crate) h: Vec<f64>,
    pub(crate) b: Vec<f64>,
}

/// Derivatives of a world point moving with joint `j` (at `p`): `(unknown, ∂point/∂unknown)`
/// for the root position and every movable rotation unknown of `j`'s ancestors (and of `j`
/// itself when `own`), written into `out` (cleared first: one buffer serves every call).
fn point_jacobian(
    m: &Model,
    pose: &Pose,
    axes: &[DVec3],
    (j, p, own): (usize, DVec3, bool),
    out: &mut Vec<(usize, DVec3)>,
) {
    out.clear();
    out.extend([(0, DVec3::X), (1, DVec3::Y), (2, DVec3::Z)]);
    let me = if own { Some(j) } else { None };
    for &a in m.ancestors[j].iter().chain(me.iter()) {
        let v = m.var[a];
        if v == usize::MAX {
            continue;
        }
        for s in 0..3 {
            if m.movable[v + s] {
                out.push((v + s, axes[v + s].cross(p - pose.pos[a])));
            }
        }
    }
}

/// The furniture contacts of one frame's collision samples, as the collision term found them:
/// `(sample index, depth (m, > 0), unit direction out)`, in sample order.
pub(crate) type Hits = Vec<(u32, f64, DVec3)>;

impl Terms<'_> {
    /// Cost of one frame's own terms, with `lin` its normal equations, and the frame's
    /// furniture [`Hits`]; with `known` (the hits of this very pose, found before) the
    /// furniture is not queried again (the same bits) and no hits are returned.
    pub(crate) fn frame_hits(
        &self,
        pose: &Pose,
        reference: &Pose,
        targets: &[Target],
        lin: bool,
        known: Option<&Hits>,
    ) -> (f64, Option<FrameSystem>, Hits) {
        let n = self.m.n;
        let mut sys = lin.then(|| FrameSystem {
            h: vec![0.0; n * n],
            b: vec![0.0; n],
        });
        let axes = if lin { self.m.axes(pose) } else { Vec::new() };
        let mut cost = 0.0;
        let mut jac = Vec::new();
        for &(j, t, w) in targets {
            let r = pose.pos[j] - t;
            cost += w * w * r.length_squared();
            if let Some(s) = sys.as_mut() {
                point_jacobian(self.m, pose, &axes, (j, pose.pos[j], false), &mut jac);
                accumulate_vec(s, &jac, r, w * w);
            }
        }
        cost += self.posture(pose, reference, sys.as_mut());
        let (c, hits) = self.collisions(pose, &axes, sys.as_mut(), known);
        cost += c;
        if let Some(s) = sys.as_mut() {
            for v in 0..n {
                if !self.m.movable[v] {
                    s.h[v * n + v] += 1.0;
                }
            }
        }
        (cost, sys, hits)
    }

    fn posture(&self, pose: &Pose, reference: &Pose, sys: Option<&mut FrameSystem>) -> f64 {
        let n = self.m.n;
        let e = offsets(self.m, pose, reference);
        let wp = self.opts.posture_weight as f64;
        let wr = self.opts.root_weight as f64;
        let mut cost = 0.0;
        let mut w2 = vec![0.0; n];
        for v in 0..n {
            if self.m.movable[v] {
                let w = if v < 3 { wr } else { wp };
                w2[v] = w * w;
                cost += w2[v] * e[v] * e[v];
            }
        }
        if let Some(s) = sys {
            for v in 0..n {
                s.h[v * n + v] += w2[v];
                s.b[v] -= w2[v] * e[v];
            }
        }
        cost
    }

    /// The collision term's cost (with `sys` its normal equations) and the furniture hits
    /// found (`known`: those of this pose, used instead of querying; then none are returned).
    fn collisions(
        &self,
        pose: &Pose,
        axes: &[DVec3],
        mut sys: Option<&mut FrameSystem>,
        known: Option<&Hits>,
    ) -> (f64, Hits) {
        let wc = self.opts.collision_weight as f64;
        let margin = self.opts.margin as f64;
        let mut cost = 0.0;
        let mut found: Hits = Vec::new();
        let mut next = 0;
        // Buffers reused by every sample (no allocation per sample): its hits (the furniture's
        // and the floor's, at most two), the point's Jacobian and the residual row.
        let mut jac = Vec::new();
        let mut row: Vec<(usize, f64)> = Vec::new();
        for (si, smp) in self.samples.iter().enumerate() {
            let (a, b) = (pose.pos[smp.parent], pose.pos[smp.child]);
            let p = a + (b - a) * smp.t;
            let mut hits = [(0.0, DVec3::ZERO); 2];
            let mut nh = 0;
            if let Some(known) = known {
                if let Some(&(k, depth, dir)) = known.get(next) {
                    if k as usize == si {
                        hits[nh] = (depth, dir);
                        nh += 1;
                        next += 1;
                    }
                }
            } else if let Some(scene) = self.scene {
                let reach = smp.radius + margin;
                if let Some((d, dir)) = surface_distance(scene, p, reach) {
                    if d < reach {
                        hits[nh] = (reach - d, dir);
                        nh += 1;
                        found.push((si as u32, reach - d, dir));
                    }
                }
            }
            if let Some(fl) = self.floor {
                let depth = smp.floor_radius - (p.y - fl);
                if depth > 0.0 {
                    hits[nh] = (depth, DVec3::Y);
                    nh += 1;
                }
            }
            for &(depth, dir) in &hits[..nh] {
                cost += wc * wc * depth * depth;
                if let Some(s) = sys.as_deref_mut() {
                    // r = wc (depth − dir·Δp): row −wc dirᵀ J.
                    point_jacobian(self.m, pose, axes, (smp.child, p, false), &mut jac);
                    row.clear();
                    row.extend(jac.iter().map(|&(v, d)| (v, -dir.dot(d))));
                    accumulate_row(s, &row, depth, wc * wc);
                }
            }
        }
        (cost, found)
    }
}

/// `h += w² JᵀJ`, `b −= w² Jᵀ r` for a 3-row residual `r` with sparse columns `jac`.
fn accumulate_vec(s: &mut FrameSystem, jac: &[(usize, DVec3)], r: DVec3, w2: f64) {
    let n = s.b.len();
    for &(c1, d1) in jac {
        s.b[c1] -= w2 * d1.dot(r);
        for &(c2, d2) in jac {
            s.h[c1 * n + c2] += w2 * d1.dot(d2);
        }
    }
}

/// `h += w² ggᵀ`, `b −= w² g r` for one scalar residual row `g`.
fn accumulate_row(s: &mut FrameSystem, row: &[(usize, f64)], r: f64, w2: f64) {
    let n = s.b.len();
    for &(c1, g1) in row {
        s.b[c1] -= w2 * g1 * r;
        for &(c2, g2) in row {
            s.h[c1 * n + c2] += w2 * g1 * g2;
        }
    }
}

/// Offset `x ⊖ x_ref` per unknown: root position difference, rotation vector of
/// `ref⁻¹ · local` (free joints), Euler differences (limited joints).
pub(crate) fn offsets(m: &Model, pose: &Pose, reference: &Pose) -> Vec<f64> {
    m.posture_delta(pose, reference)
        .iter()
        .map(|d| -d)
        .collect()
}

/// `∂e/∂δ` of a free joint with offset `e` (the inverse right Jacobian of SO(3)).
pub(crate) fn offset_jacobian(e: DVec3) -> DMat3 {
    let th = e.length();
    let k = DMat3::from_cols(
        DVec3::new(0.0, e.z, -e.y),
        DVec3::new(-e.z, 0.0, e.x),
        DVec3::new(e.y, -e.x, 0.0),
    );
    let c = if th < 1e-4 {
        1.0 / 12.0
    } else {
        1.0 / (th * th) - (1.0 + th.cos()) / (2.0 * th * th.sin())
    };
    DMat3::IDENTITY + 0.5 * k + c * (k * k)
}

/// One group of unknowns that the temporal terms treat together: its first unknown, its size
/// (3 for a free joint, 1 for a root or Euler axis) and its lever (m).
#[derive(Clone, Copy)]
pub(crate) struct Group {
    pub(crate) var: usize,
    pub(crate) size: usize,
    pub(crate) lever: f64,
}

pub(crate) fn groups(m: &Model, lever: &[f64]) -> Vec<Group> {
    let mut g: Vec<Group> = (0..3)
        .map(|v| Group {
            var: v,
            size: 1,
            lever: 1.0,
        })
        .collect();
    for (k, &lk) in lever.iter().enumerate().take(m.len()) {
        let v = m.var[k];
        match m.kind[k] {
            Kind::Fixed => {}
            Kind::Free => g.push(Group {
                var: v,
                size: 3,
                lever: lk,
            }),
            Kind::Euler => {
                for s in 0..3 {
                    if m.movable[v + s] {
                        g.push(Group {
                            var: v + s,
                            size: 1,
                            lever: lk,
                        });
                    }
                }
            }
        }
    }
    g
}

/// The offsets of a frame and their Jacobians, per group.
pub(crate) struct FrameOffsets {
    pub(crate) e: Vec<f64>,
    pub(crate) jac: Vec<DMat3>,
}

pub(crate) fn frame_offsets(
    m: &Model,
    groups: &[Group],
    pose: &Pose,
    reference: &Pose,
) -> FrameOffsets {
    let e = offsets(m, pose, reference);
    let jac = groups
        .iter()
        .map(|g| {
            if g.size == 3 {
                offset_jacobian(DVec3::new(e[g.var], e[g.var + 1], e[g.var + 2]))
            } else {
                DMat3::IDENTITY
            }
        })
        .collect();
    FrameOffsets { e, jac }
}

/// Cost of the temporal terms over frames `fr` (window frames, the first `fixed` of which are
/// solved frames before the window), and with `band`/`b` their normal equations on the
/// unknown frames (window index `f − fixed`).
pub(crate) fn temporal(
    groups: &[Group],
    fr: &[FrameOffsets],
    fixed: usize,
    weights: (f64, f64),
    mut lin: Option<(&mut Band, &mut [f64])>,
) -> f64 {
    let (w_acc, w_vel) = weights;
    let mut cost = 0.0;
    let n_fr = fr.len();
    // (first frame, coefficients): velocities e_{f+1} − e_f, accelerations e_{f−1} − 2e_f + e_{f+1}.
    let mut stencils: Vec<(usize, &[f64], f64)> = Vec::new();
    for f in 0..n_fr.saturating_sub(1) {
        if f + 1 >= fixed {
            stencils.push((f, &[-1.0, 1.0], w_vel));
        }
    }
    for f in 0..n_fr.saturating_sub(2) {
        if f + 2 >= fixed {
            stencils.push((f, &[1.0, -2.0, 1.0], w_acc));
        }
    }
    for &(f0, coef, w) in &stencils {
        if w <= 0.0 {
            continue;
        }
        for (gi, g) in groups.iter().enumerate() {
            let wl = w * g.lever;
            let w2 = wl * wl;
            let mut r = DVec3::ZERO;
            for (i, &c) in coef.iter().enumerate() {
                let e = &fr[f0 + i].e;
                for s in 0..g.size {
                    r[s] += c * e[g.var + s];
                }
            }
            cost += w2 * r.length_squared();
            let Some((band, b)) = lin.as_mut() else {
                continue;
            };
            // `b` holds every unknown of a frame (the band may hold fewer).
            let n = b.len() / band.frames();
            for (i, &ci) in coef.iter().enumerate() {
                let fi = f0 + i;
                if fi < fixed {
                    continue;
                }
                let li = fi - fixed;
                let mi = fr[fi].jac[gi];
                // b −= w² cᵢ Mᵢᵀ r
                let gr = mi.transpose() * r * (w2 * ci);
                for s in 0..g.size {
                    b[li * n + g.var + s] -= gr[s];
                }
                for (k, &ck) in coef.iter().enumerate().take(i + 1) {
                    let fk = f0 + k;
                    if fk < fixed {
                        continue;
                    }
                    let lk = fk - fixed;
                    let blk = mi.transpose() * fr[fk].jac[gi] * (w2 * ci * ck);
                    for r_ in 0..g.size {
                        for c_ in 0..g.size {
                            band.add(lk, li - lk, 0, g.var + r_, g.var + c_, blk.col(c_)[r_]);
                        }
                    }
                }
            }
        }
    }
    cost
}

/// The frames' own systems, in parallel (deterministic: each frame alone); `known`: the
/// frames' furniture [`Hits`] at these poses (from [`frame_cost_hits`]), not queried again.
pub(crate) fn frame_systems(
    t: &Terms<'_>,
    poses: &[Pose],
    refs: &[Pose],
    targets: &[Vec<Target>],
    known: Option<&[Hits]>,
) -> (f64, Vec<FrameSystem>) {
    let out: Vec<(f64, FrameSystem)> = poses
        .par_iter()
        .zip(refs.par_iter())
        .zip(targets.par_iter())
        .enumerate()
        .map(|(f, ((p, r), tg))| {
            let (c, s, _) = t.frame_hits(p, r, tg, true, known.map(|k| &k[f]));
            (c, s.expect("linearised"))
        })
        .collect();
    let cost = out.iter().map(|(c, _)| c).sum();
    (cost, out.into_iter().map(|(_, s)| s).collect())
}

/// The frames' own cost, in parallel, and each frame's furniture [`Hits`].
pub(crate) fn frame_cost_hits(
    t: &Terms<'_>,
    poses: &[Pose],
    refs: &[Pose],
    targets: &[Vec<Target>],
) -> (f64, Vec<Hits>) {
    let out: Vec<(f64, Hits)> = poses
        .par_iter()
        .zip(refs.par_iter())
        .zip(targets.par_iter())
        .map(|((p, r), tg)| {
            let (c, _, h) = t.frame_hits(p, r, tg, false, None);
            (c, h)
        })
        .collect();
    let cost = out.iter().map(|(c, _)| c).sum();
    (cost, out.into_iter().map(|(_, h)| h).collect())
}
