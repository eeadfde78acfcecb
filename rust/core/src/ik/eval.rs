//! One problem's targets by priority level, and the lexicographic (prioritised) cost.

use super::*;

/// One problem's targets, grouped by priority level.
pub(crate) struct Problem {
    /// Per level: (is_orientation, target index, joint, weight).
    pub(crate) levels: Vec<Vec<(bool, usize, usize, f64)>>,
    pub(crate) pos: Vec<DVec3>,
    pub(crate) ori: Vec<DQuat>,
}

impl Problem {
    pub(crate) fn residual(&self, p: &Pose, t: &(bool, usize, usize, f64)) -> DVec3 {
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
pub(crate) struct Eval {
    pub(crate) cost: Vec<f64>,
    pub(crate) met: Vec<bool>,
    pub(crate) posture: f64,
}

impl Eval {
    pub(crate) fn all_met(&self) -> bool {
        self.met.iter().all(|&m| m)
    }

    /// Does `self` miss a level that `old` met?
    pub(crate) fn spoils(&self, old: &Eval) -> bool {
        self.met.iter().zip(&old.met).any(|(&n, &o)| o && !n)
    }

    /// Is `self` lexicographically better than `old`? A level missed by both decides alone:
    /// the LM must make progress on the highest level it misses.
    pub(crate) fn better_than(&self, old: &Eval) -> bool {
        self.compare(old, false)
    }

    /// As [`Self::better_than`], but a missed level left as it was passes the judgement on
    /// to the next level: an analytic stage that bends a leg toward its foot target while the
    /// hands are still off is an improvement. (In the LM this would let it creep on lower
    /// levels for its whole iteration budget.)
    pub(crate) fn better_deferring(&self, old: &Eval) -> bool {
        self.compare(old, true)
    }

    pub(crate) fn compare(&self, old: &Eval, defer: bool) -> bool {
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
