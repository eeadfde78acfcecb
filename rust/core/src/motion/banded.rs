//! Block-banded symmetric positive definite systems: `W` blocks of `n` unknowns, coupled to
//! the two previous blocks (second differences over time). Cholesky in place of the band, so
//! a window of `W` frames costs `O(W · n³)`, never a `(W·n)²` matrix. The dense blocks use the
//! IK's Cholesky and triangular solves.

use crate::ik::linalg::{backward, cholesky, forward};

/// The lower band of a symmetric block matrix: `diag[f] = H(f, f)`, `sub1[f] = H(f, f−1)`,
/// `sub2[f] = H(f, f−2)`, each `n × n` row-major (entries of blocks before frame 0 unused).
pub(crate) struct Band {
    pub(crate) n: usize,
    pub(crate) diag: Vec<Vec<f64>>,
    pub(crate) sub1: Vec<Vec<f64>>,
    pub(crate) sub2: Vec<Vec<f64>>,
}

impl Band {
    pub(crate) fn zeros(frames: usize, n: usize) -> Band {
        let z = || vec![vec![0.0; n * n]; frames];
        Band {
            n,
            diag: z(),
            sub1: z(),
            sub2: z(),
        }
    }

    pub(crate) fn frames(&self) -> usize {
        self.diag.len()
    }

    /// Add `v` to `H(f + a, f + b)` at `(r, c)`, `0 ≤ b ≤ a ≤ b + 2`: only the lower band is
    /// stored (the matrix is symmetric), so callers add the blocks with `a ≥ b` only.
    pub(crate) fn add(&mut self, f: usize, a: usize, b: usize, r: usize, c: usize, v: f64) {
        debug_assert!(a >= b && a - b <= 2);
        let n = self.n;
        let (fa, fb) = (f + a, f + b);
        let m = match fa - fb {
            0 => &mut self.diag[fa],
            1 => &mut self.sub1[fa],
            _ => &mut self.sub2[fa],
        };
        m[r * n + c] += v;
    }

    /// Factor in place (`L Lᵀ`, lower blocks); false when the matrix is not positive definite.
    pub(crate) fn factor(&mut self) -> bool {
        let n = self.n;
        for f in 0..self.frames() {
            if f >= 2 {
                let mut x = std::mem::take(&mut self.sub2[f]);
                right_solve_lt(&self.diag[f - 2], n, &mut x);
                self.sub2[f] = x;
            }
            if f >= 1 {
                let mut x = std::mem::take(&mut self.sub1[f]);
                if f >= 2 {
                    sub_abt(&mut x, &self.sub2[f], &self.sub1[f - 1], n);
                }
                right_solve_lt(&self.diag[f - 1], n, &mut x);
                self.sub1[f] = x;
            }
            let mut d = std::mem::take(&mut self.diag[f]);
            if f >= 1 {
                sub_abt(&mut d, &self.sub1[f], &self.sub1[f], n);
            }
            if f >= 2 {
                sub_abt(&mut d, &self.sub2[f], &self.sub2[f], n);
            }
            if !cholesky(&mut d, n) {
                return false;
            }
            self.diag[f] = d;
        }
        true
    }

    /// Solve `L Lᵀ x = b` (`b`: `W·n`, frame-major) in place, after [`Band::factor`].
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let n = self.n;
        let w = self.frames();
        for f in 0..w {
            let (done, rest) = b.split_at_mut(f * n);
            let y = &mut rest[..n];
            if f >= 1 {
                sub_ax(y, &self.sub1[f], &done[(f - 1) * n..f * n], n);
            }
            if f >= 2 {
                sub_ax(y, &self.sub2[f], &done[(f - 2) * n..(f - 1) * n], n);
            }
            forward(&self.diag[f], n, y);
        }
        for f in (0..w).rev() {
            let (head, tail) = b.split_at_mut((f + 1) * n);
            let x = &mut head[f * n..];
            if f + 1 < w {
                sub_atx(x, &self.sub1[f + 1], &tail[..n], n);
            }
            if f + 2 < w {
                sub_atx(x, &self.sub2[f + 2], &tail[n..2 * n], n);
            }
            backward(&self.diag[f], n, x);
        }
    }
}

/// `X ← X L⁻ᵀ` (each row `x` of `X` becomes the solution of `L y = x`).
fn right_solve_lt(l: &[f64], n: usize, x: &mut [f64]) {
    for r in 0..n {
        forward(l, n, &mut x[r * n..(r + 1) * n]);
    }
}

/// `D ← D − A Bᵀ` for `n × n` row-major blocks.
fn sub_abt(d: &mut [f64], a: &[f64], b: &[f64], n: usize) {
    for r in 0..n {
        let ar = &a[r * n..(r + 1) * n];
        if ar.iter().all(|&v| v == 0.0) {
            continue;
        }
        for c in 0..n {
            let bc = &b[c * n..(c + 1) * n];
            let s: f64 = ar.iter().zip(bc).map(|(x, y)| x * y).sum();
            d[r * n + c] -= s;
        }
    }
}

/// `y ← y − A x`.
fn sub_ax(y: &mut [f64], a: &[f64], x: &[f64], n: usize) {
    for (r, yr) in y.iter_mut().enumerate().take(n) {
        let s: f64 = a[r * n..(r + 1) * n]
            .iter()
            .zip(x)
            .map(|(p, q)| p * q)
            .sum();
        *yr -= s;
    }
}

/// `y ← y − Aᵀ x`.
fn sub_atx(y: &mut [f64], a: &[f64], x: &[f64], n: usize) {
    for (r, &xr) in x.iter().enumerate().take(n) {
        if xr == 0.0 {
            continue;
        }
        for (c, yc) in y.iter_mut().enumerate().take(n) {
            *yc -= a[r * n + c] * xr;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random SPD block-pentadiagonal matrix, solved by the band and by a dense Cholesky.
    #[test]
    fn band_solve_matches_dense() {
        let (w, n) = (6, 4);
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        // H = Aᵀ A + I with A coupling frames f..f+2 (so the band is exact).
        let m = w * n;
        let mut dense = vec![0.0; m * m];
        let mut band = Band::zeros(w, n);
        for f in 0..w - 2 {
            let row: Vec<f64> = (0..3 * n).map(|_| rnd()).collect();
            for a in 0..3 {
                for b in 0..3 {
                    for r in 0..n {
                        for c in 0..n {
                            let v = row[a * n + r] * row[b * n + c];
                            dense[((f + a) * n + r) * m + (f + b) * n + c] += v;
                            if a >= b {
                                band.add(f, a, b, r, c, v);
                            }
                        }
                    }
                }
            }
        }
        for i in 0..m {
            dense[i * m + i] += 1.0;
            band.add(i / n, 0, 0, i % n, i % n, 1.0);
        }
        let b: Vec<f64> = (0..m).map(|_| rnd()).collect();
        let mut xb = b.clone();
        assert!(band.factor());
        band.solve(&mut xb);
        // Residual of the dense system.
        for i in 0..m {
            let s: f64 = (0..m).map(|k| dense[i * m + k] * xb[k]).sum();
            assert!((s - b[i]).abs() < 1e-10, "row {i}: {s} vs {}", b[i]);
        }
    }
}
