//! Levenberg–Marquardt with strict priorities: level rows, null-space steps with an active set
//! for the joint limits, the descent loop.

use super::*;

/// Regulariser of the null-space projectors (keeps them bounded near singularities).
pub(crate) const PROJ_EPS: f64 = 1e-9;
pub(crate) const LAMBDA0: f64 = 1e-2;
pub(crate) const LAMBDA_MIN: f64 = 1e-6;
/// Damping of the steps that restore met levels after a step spoiled them (small errors).
pub(crate) const RESTORE_LAMBDA: f64 = 1e-4;
pub(crate) const LAMBDA_MAX: f64 = 1e4;

/// [`Solver::factors`] of one mask of free unknowns.
pub(crate) struct Factors {
    free: Vec<bool>,
    /// The free unknowns.
    cols: Vec<usize>,
    /// Per non-empty level (its index): its masked rows projected onto the null space of the
    /// higher levels' (`m × nf`), and their Gram matrix (`m × m`).
    levels: Vec<(usize, Vec<f64>, Vec<f64>)>,
    /// The masked rows of every level, row-major (`maug × nf`).
    aug: Vec<f64>,
    maug: usize,
    /// The Cholesky factor of `aug augᵀ + PROJ_EPS·I`; `None` if a level's factor failed
    /// (the step is then the held values).
    chol: Option<Vec<f64>>,
}

pub(crate) struct Solver<'m> {
    pub(crate) m: &'m Model,
    pub(crate) opts: IkOptions,
    pub(crate) limbs: Vec<[usize; 3]>,
}

impl Solver<'_> {
    pub(crate) fn evaluate(&self, prob: &Problem, p: &Pose, reference: &Pose) -> Eval {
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
    pub(crate) fn level_rows(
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

    /// What a step with the unknowns outside `free` held takes from the level rows alone
    /// (not from the damping, the held values or the posture): per level its rows in the
    /// null space of the higher ones and their Gram matrix, and the factor of all rows.
    pub(crate) fn factors(&self, levels: &[(Vec<f64>, Vec<f64>)], free: &[bool]) -> Factors {
        let n = self.m.n;
        // The step is solved on the free unknowns alone (`cols`, `nf` of them): the masked
        // rows are zero in every other column, so those columns add only zero terms and
        // their unknowns keep `d0`.
        let cols: Vec<usize> = (0..n).filter(|&c| free[c]).collect();
        let nf = cols.len();
        let mut f = Factors {
            free: free.to_vec(),
            cols,
            levels: Vec::with_capacity(levels.len()),
            aug: Vec::new(),
            maug: 0,
            chol: Some(Vec::new()),
        };
        // Rows of all higher levels (masked), and the Cholesky factor of their Gram matrix.
        let mut maug = 0;
        for (li, (jac, e)) in levels.iter().enumerate() {
            let m = e.len();
            if m == 0 {
                continue;
            }
            let jm: Vec<f64> = (0..m)
                .flat_map(|r| f.cols.iter().map(move |&c| jac[r * n + c]))
                .collect();
            let chol = f.chol.as_deref().unwrap_or_default();
            // A = Jm · N, N the projector onto the null space of the higher rows.
            let a = if maug > 0 {
                project_rows(&jm, m, &f.aug, maug, chol, nf)
            } else {
                jm.clone()
            };
            let g = gram(&a, m, nf);
            f.levels.push((li, a, g));
            f.aug.extend_from_slice(&jm);
            // The factor of the rows so far extended by this level's (the same bits as
            // factoring the whole Gram matrix again). `None` cannot happen for a regularised
            // Gram matrix unless it is non-finite.
            f.chol = gram_factor_extend(chol, maug, &f.aug, maug + m, nf, PROJ_EPS);
            if f.chol.is_none() {
                break;
            }
            maug += m;
            f.maug = maug;
        }
        f
    }

    /// One prioritised, damped step with the unknowns outside `free` held at `d0`; `cache`:
    /// the [`Self::factors`] of these `levels` already found (for other masks too).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn step(
        &self,
        levels: &[(Vec<f64>, Vec<f64>)],
        free: &[bool],
        d0: &[f64],
        lambda: f64,
        posture: &[f64],
        posture_scale: f64,
        cache: &mut Vec<Factors>,
    ) -> Vec<f64> {
        let n = self.m.n;
        let k = match cache.iter().position(|f| f.free == free) {
            Some(k) => k,
            None => {
                cache.push(self.factors(levels, free));
                cache.len() - 1
            }
        };
        let f = &cache[k];
        let Some(chol) = &f.chol else {
            return d0.to_vec();
        };
        let (cols, nf) = (&f.cols, f.cols.len());
        let mut dx = d0.to_vec();
        let mut dxf: Vec<f64> = cols.iter().map(|&c| dx[c]).collect();
        for (li, a, g0) in &f.levels {
            let (jac, e) = &levels[*li];
            let m = e.len();
            // Residual still to remove at this level after the steps taken so far.
            let mut rhs: Vec<f64> = (0..m)
                .map(|r| e[r] - dot(&jac[r * n..(r + 1) * n], &dx))
                .collect();
            let mut g = g0.clone();
            for r in 0..m {
                g[r * m + r] += lambda * lambda;
            }
            if cholesky(&mut g, m) {
                chol_solve(&g, m, &mut rhs);
                for r in 0..m {
                    let y = rhs[r];
                    for c in 0..nf {
                        dxf[c] += a[r * nf + c] * y;
                    }
                }
                for (i, &c) in cols.iter().enumerate() {
                    dx[c] = dxf[i];
                }
            }
        }
        let pw = self.opts.posture_weight as f64;
        if pw > 0.0 && posture_scale > 0.0 {
            let maug = f.maug;
            let mut z: Vec<f64> = cols.iter().map(|&c| posture[c] - dx[c]).collect();
            if maug > 0 {
                z = project_rows(&z, 1, &f.aug, maug, chol, nf);
            }
            let s = posture_scale * pw / (pw + lambda * lambda);
            for (i, &c) in cols.iter().enumerate() {
                dx[c] += s * z[i];
            }
        }
        dx
    }

    /// A step that respects the joint limits: unknowns that would leave their box go onto
    /// the bound and the step is solved again without them. `cache` as for [`Self::step`]:
    /// the same for every step from the same `levels` (the damping and posture retries).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn limited_step(
        &self,
        p: &Pose,
        levels: &[(Vec<f64>, Vec<f64>)],
        lambda: f64,
        posture: &[f64],
        posture_scale: f64,
        cache: &mut Vec<Factors>,
    ) -> Vec<f64> {
        let n = self.m.n;
        let mut free = self.m.movable.clone();
        let mut d0 = vec![0.0; n];
        let mut dx = self.step(levels, &free, &d0, lambda, posture, posture_scale, cache);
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
            dx = self.step(levels, &free, &d0, lambda, posture, posture_scale, cache);
        }
        dx
    }
}

impl Solver<'_> {
    pub(crate) fn solve(&self, prob: &Problem, init: Pose, reference: &Pose) -> (Pose, u32) {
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

    /// Optional fast path, then LM iterations (at most `iterations`).
    ///
    /// No stall test before the cap (measured on the crowd bench, Dec 2026): the long
    /// descents are problems with an unmet level that crawl (relative decrease 1e-5 to
    /// 1e-10 per iteration, steps 1e-6 to 1e-3 while the damping is high) and then
    /// escape (the cap ends 15-23 % below where a stall test stops). Stopping a step
    /// under 1e-6 (max-norm) that lowers the first unmet level by under 1e-9 of it moved
    /// crowd joints by up to 1.07 m; the same test only at the least damping never fired
    /// (0 of 2,430 problems), so neither is kept.
    pub(crate) fn descend(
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
            // The factors of these rows, found once for all the retries below.
            let mut cache = Vec::new();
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
                    let dx = self.limited_step(&pose, &levels, lambda, &posture, scale, &mut cache);
                    let cand = self.m.apply(&pose, &dx);
                    let e = self.evaluate(prob, &cand, reference);
                    let (cand, e) = self.restore(prob, cand, e, &ev, reference, &posture);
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

    /// A step that spoils a level `ev` met (a posture step, or a lower level's step, both
    /// free of the higher levels only to first order) gets up to two restoring steps
    /// (targets only, from the new pose `cand`, whose evaluation is `e`) before it is judged.
    fn restore(
        &self,
        prob: &Problem,
        mut cand: Pose,
        mut e: Eval,
        ev: &Eval,
        reference: &Pose,
        posture: &[f64],
    ) -> (Pose, Eval) {
        for _ in 0..2 {
            if e.better_than(ev) || !e.spoils(ev) {
                break;
            }
            // Only the levels that were met are restored (lightly damped): the lower ones
            // would push on with the step that spoiled them.
            let axes = self.m.axes(&cand);
            let lv: Vec<(Vec<f64>, Vec<f64>)> = prob
                .levels
                .iter()
                .zip(&ev.met)
                .take_while(|(_, &met)| met)
                .map(|(l, _)| self.level_rows(prob, l, &cand, &axes))
                .collect();
            let fix = self.limited_step(&cand, &lv, RESTORE_LAMBDA, posture, 0.0, &mut Vec::new());
            cand = self.m.apply(&cand, &fix);
            e = self.evaluate(prob, &cand, reference);
        }
        (cand, e)
    }
}
