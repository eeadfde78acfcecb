//! The fast path: Horn fit of the root, analytic two-bone limbs.

use super::*;

impl Solver<'_> {
    /// Kabsch/Horn fit of the root to the top-priority position targets.
    pub(crate) fn fit_root(&self, prob: &Problem, p: &Pose) -> Option<Pose> {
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
    pub(crate) fn two_bone(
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
            self.bend(p, &mut q, limb, d);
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

    /// Bend limb `[a, b, c]` of `q` about the middle joint's best hinge axis (the movable axis
    /// with the largest range times leverage, measured on `p`) so that `|A − C| = d`.
    pub(crate) fn bend(&self, p: &Pose, q: &mut Pose, limb: [usize; 3], d: f64) {
        let m = self.m;
        let [a, b, c] = limb;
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
                        m.set_euler(q, b, e);
                    }
                    _ => {
                        let g = q.glob[b];
                        let local = q.local[b] * DQuat::from_axis_angle(g.conjugate() * ax, phi);
                        m.set_local(q, b, local);
                    }
                }
                m.fk(q);
            }
        }
    }

    /// Analytic two-bone IK of every limb whose end has a position target, each stage kept
    /// only if it improves the prioritised cost.
    pub(crate) fn reach(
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
}

/// The rotation `R` maximising `Σ w bᵢ·R aᵢ` given `H = Σ w aᵢ bᵢᵀ` (Horn 1987).
pub(crate) fn horn(h: &[[f64; 3]; 3]) -> Option<DQuat> {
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
