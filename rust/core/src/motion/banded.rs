//! Block-banded symmetric positive definite systems: `W` blocks of `n` unknowns, coupled to
//! the two previous blocks (second differences over time). Cholesky in place of the band, so
//! a window of `W` frames costs `O(W · n³)`, never a `(W·n)²` matrix. The dense blocks use the
//! IK's Cholesky and triangular solves.

use rayon::prelude::*;

use crate::ik::linalg::{backward, cholesky, forward, LANES};
use crate::simd::avx2_kernel;

/// The lower band of a symmetric block matrix: `diag[f] = H(f, f)`, `sub1[f] = H(f, f−1)`,
/// `sub2[f] = H(f, f−2)`, each `n × n` row-major (entries of blocks before frame 0 unused),
/// over a chosen subset of a frame's unknowns: `map[v]` is the block index of unknown `v`
/// (`usize::MAX` for one left out), the identity for [`Band::zeros`].
pub(crate) struct Band {
    pub(crate) n: usize,
    pub(crate) diag: Vec<Vec<f64>>,
    pub(crate) sub1: Vec<Vec<f64>>,
    pub(crate) sub2: Vec<Vec<f64>>,
    map: Vec<usize>,
}

impl Band {
    #[cfg(test)]
    pub(crate) fn zeros(frames: usize, n: usize) -> Band {
        Band::on(frames, n, (0..n).collect())
    }

    /// A zero band over the unknowns `act` (of a frame's `n`), in that order: what the band
    /// over all `n` restricted to `act` would be, with [`Band::add`] still taking indices
    /// among the `n` (those outside `act` must not be added to).
    pub(crate) fn over(frames: usize, n: usize, act: &[usize]) -> Band {
        let mut map = vec![usize::MAX; n];
        for (i, &v) in act.iter().enumerate() {
            map[v] = i;
        }
        Band::on(frames, act.len(), map)
    }

    fn on(frames: usize, n: usize, map: Vec<usize>) -> Band {
        let z = || vec![vec![0.0; n * n]; frames];
        Band {
            n,
            diag: z(),
            sub1: z(),
            sub2: z(),
            map,
        }
    }

    /// Set `H(f, f)` to the `act` rows and columns of the full `h` (`m × m`, `m` = the
    /// frame's unknowns, `act` the band's, as given to [`Band::over`]).
    pub(crate) fn set_diag(&mut self, f: usize, h: &[f64], m: usize, act: &[usize]) {
        let d = &mut self.diag[f];
        for (i, &r) in act.iter().enumerate() {
            let row = &h[r * m..(r + 1) * m];
            for (j, &c) in act.iter().enumerate() {
                d[i * act.len() + j] = row[c];
            }
        }
    }

    /// Zero the blocks off the diagonal (`H(f, f−1)`, `H(f, f−2)`), keeping the storage.
    pub(crate) fn clear_coupling(&mut self) {
        for blk in self.sub1.iter_mut().chain(self.sub2.iter_mut()) {
            blk.fill(0.0);
        }
    }

    /// Overwrite this band's entries with `other`'s (same shape) and factor it in place as
    /// [`Band::factor`] does, each frame's blocks copied just before they are worked on (while
    /// they are in cache) and `damp[i]` added to the diagonal entry `i` of frame
    /// `i / n` after the copy (`damp`: `W·n`); false when not positive definite (the frames
    /// after the failing one are then left as they were).
    pub(crate) fn factor_from(&mut self, other: &Band, damp: &[f64]) -> bool {
        let n = self.n;
        for f in 0..self.frames() {
            self.diag[f].copy_from_slice(&other.diag[f]);
            for (i, d) in damp[f * n..(f + 1) * n].iter().enumerate() {
                self.diag[f][i * n + i] += d;
            }
            self.sub1[f].copy_from_slice(&other.sub1[f]);
            self.sub2[f].copy_from_slice(&other.sub2[f]);
            if !self.factor_frame(f) {
                return false;
            }
        }
        true
    }

    pub(crate) fn frames(&self) -> usize {
        self.diag.len()
    }

    /// Add `v` to `H(f + a, f + b)` at `(r, c)` (indices among the frame's unknowns),
    /// `0 ≤ b ≤ a ≤ b + 2`: only the lower band is stored (the matrix is symmetric), so
    /// callers add the blocks with `a ≥ b` only.
    pub(crate) fn add(&mut self, f: usize, a: usize, b: usize, r: usize, c: usize, v: f64) {
        debug_assert!(a >= b && a - b <= 2);
        let n = self.n;
        let (r, c) = (self.map[r], self.map[c]);
        if r == usize::MAX || c == usize::MAX {
            return; // an unknown left out of the band (not movable): as `compact()` dropped it
        }
        debug_assert!(r < n && c < n, "an unknown outside the band");
        let (fa, fb) = (f + a, f + b);
        let m = match fa - fb {
            0 => &mut self.diag[fa],
            1 => &mut self.sub1[fa],
            _ => &mut self.sub2[fa],
        };
        m[r * n + c] += v;
    }

    /// Factor in place (`L Lᵀ`, lower blocks); false when the matrix is not positive definite.
    #[cfg(test)]
    pub(crate) fn factor(&mut self) -> bool {
        (0..self.frames()).all(|f| self.factor_frame(f))
    }

    /// Frame `f` of [`Band::factor`] (the frames before it factored).
    fn factor_frame(&mut self, f: usize) -> bool {
        let n = self.n;
        {
            if f >= 2 {
                let mut x = std::mem::take(&mut self.sub2[f]);
                right_solve_lt(&self.diag[f - 2], n, &mut x);
                self.sub2[f] = x;
            }
            if f >= 1 {
                let mut x = std::mem::take(&mut self.sub1[f]);
                if f >= 2 {
                    sub_abt(&mut x, &self.sub2[f], &self.sub1[f - 1], n, false);
                }
                right_solve_lt(&self.diag[f - 1], n, &mut x);
                self.sub1[f] = x;
            }
            let mut d = std::mem::take(&mut self.diag[f]);
            if f >= 1 {
                sub_abt(&mut d, &self.sub1[f], &self.sub1[f], n, true);
            }
            if f >= 2 {
                sub_abt(&mut d, &self.sub2[f], &self.sub2[f], n, true);
            }
            let ok = cholesky(&mut d, n);
            self.diag[f] = d;
            ok
        }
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

/// Blocks of at least this many unknowns are worked on by rayon tasks of `LANES` rows
/// (each row computed alone, so the bits do not depend on the threads).
const PAR_MIN: usize = 24;

/// Rows of `X` solved together by [`right_solve_wide`] (four groups of `LANES` lanes: four
/// independent chains of additions, where one group waits on each addition's latency).
const WIDE: usize = 4 * LANES;

/// The first index of `row` that is not zero (`row.len()` when all are).
fn lead(row: &[f64]) -> usize {
    row.iter().position(|&v| v != 0.0).unwrap_or(row.len())
}

/// `X ← X L⁻ᵀ` (each row `x` of `X` becomes the solution of `L y = x`): every row by the
/// operations of [`forward`] in its order, up to [`WIDE`] rows at a time in SIMD lanes, the
/// last rows one by one (the same bits). The leading entries that are zero in every row
/// of a group are skipped: their solution is zero and their products leave the sums as
/// they are (the band holds no −0, so `s − 0 = s` bit for bit).
fn right_solve_lt(l: &[f64], n: usize, x: &mut [f64]) {
    let full = n - n % LANES;
    let (head, tail) = x.split_at_mut(full * n);
    if n >= PAR_MIN {
        head.par_chunks_mut(WIDE * n)
            .for_each(|rows| right_solve_wide(l, n, rows));
    } else {
        head.chunks_mut(WIDE * n)
            .for_each(|rows| right_solve_wide(l, n, rows));
    }
    for row in tail.chunks_exact_mut(n) {
        let k0 = lead(row);
        forward_from(l, n, row, k0);
    }
}

/// [`forward`] of a `b` whose first `k0` entries are zero (their solution is zero).
fn forward_from(l: &[f64], m: usize, b: &mut [f64], k0: usize) {
    for i in k0..m {
        let mut s = b[i];
        for k in k0..i {
            s -= l[i * m + k] * b[k];
        }
        b[i] = s / l[i * m + i];
    }
}

avx2_kernel! {
    /// [`right_solve_lt`] of at most [`WIDE`] rows (a multiple of `LANES`; missing lanes
    /// computed on zeros and dropped).
    fn right_solve_wide / right_solve_wide_impl(l: &[f64], n: usize, x: &mut [f64]) {
        const G: usize = WIDE / LANES;
        let mut xt = vec![[[0.0f64; LANES]; G]; n];
        let mut k0 = n;
        for (r, row) in x.chunks_exact(n).enumerate() {
            k0 = k0.min(lead(row));
            for (i, &v) in row.iter().enumerate() {
                xt[i][r / LANES][r % LANES] = v;
            }
        }
        for i in k0..n {
            let li = &l[i * n + k0..i * n + i];
            let mut s = xt[i];
            for (k, &lik) in li.iter().enumerate() {
                let yk = &xt[k0 + k];
                for g in 0..G {
                    for lane in 0..LANES {
                        s[g][lane] -= lik * yk[g][lane];
                    }
                }
            }
            let d = l[i * n + i];
            for sg in s.iter_mut() {
                for v in sg.iter_mut() {
                    *v /= d;
                }
            }
            xt[i] = s;
        }
        for (r, row) in x.chunks_exact_mut(n).enumerate() {
            for (i, v) in row.iter_mut().enumerate().skip(k0) {
                *v = xt[i][r / LANES][r % LANES];
            }
        }
    }
}

/// Rows of `A` whose dot products [`sub_abt_rows`] sums together (four independent chains
/// of additions per lane group).
const ROWS: usize = 4;

/// `B` in lanes by column block: `t[blk * n + k][lane] = b[blk · LANES + lane][k]`, zero
/// padded (each block's `k` contiguous).
fn lanes_by_block(b: &[f64], n: usize) -> Vec<[f64; LANES]> {
    let blocks = n.div_ceil(LANES);
    let mut t = vec![[0.0f64; LANES]; n * blocks];
    for (c, row) in b.chunks_exact(n).enumerate() {
        let blk = &mut t[(c / LANES) * n..(c / LANES + 1) * n];
        for (k, &v) in row.iter().enumerate() {
            blk[k][c % LANES] = v;
        }
    }
    t
}

/// `D ← D − A Bᵀ` for `n × n` row-major blocks; with `lower`, only the lower triangle
/// (`c ≤ r`) of `D` (all that [`cholesky`] reads). Each entry's dot product is summed in
/// index order as a scalar loop would (`Σ_k a[r][k]·b[c][k]` from −0, then subtracted),
/// `LANES` columns and [`ROWS`] rows at a time in SIMD lanes: the same bits. All-zero rows
/// of `A` leave their row of `D` untouched; the leading `k` at which a group's rows of `A`
/// are all zero are skipped (their products are ±0 and a sum that is zero when the first
/// nonzero product comes is replaced by it; an entry whose every product is zero is ±0 and
/// `D`, holding no −0, is left as it is either way).
fn sub_abt(d: &mut [f64], a: &[f64], b: &[f64], n: usize, lower: bool) {
    let bt = lanes_by_block(b, n);
    let run = |(i, (dr, ar)): (usize, (&mut [f64], &[f64]))| {
        sub_abt_rows(dr, ar, i * LANES, &bt, n, lower)
    };
    if n >= PAR_MIN {
        d.par_chunks_mut(LANES * n)
            .zip(a.par_chunks(LANES * n))
            .enumerate()
            .for_each(run);
    } else {
        d.chunks_mut(LANES * n)
            .zip(a.chunks(LANES * n))
            .enumerate()
            .for_each(run);
    }
}

avx2_kernel! {
    /// [`sub_abt`] of the rows from `r0` (`d`, `a`: those rows), `B` as [`lanes_by_block`]
    /// gives it.
    fn sub_abt_rows / sub_abt_rows_impl(
        d: &mut [f64],
        a: &[f64],
        r0: usize,
        bt: &[[f64; LANES]],
        n: usize,
        lower: bool,
    ) {
        let zero = vec![0.0f64; n];
        let rows = a.len() / n;
        let mut g0 = 0;
        while g0 < rows {
            let g1 = (g0 + ROWS).min(rows);
            // The group's rows of `A` (a zero row pads it), their first nonzero entries.
            let mut ar: [&[f64]; ROWS] = [&zero; ROWS];
            let mut live = [false; ROWS];
            let mut k0 = n;
            for (q, i) in (g0..g1).enumerate() {
                ar[q] = &a[i * n..(i + 1) * n];
                let lq = lead(ar[q]);
                live[q] = lq < n;
                k0 = k0.min(lq);
            }
            if k0 < n {
                let cols = if lower { r0 + g1 } else { n };
                for blk in 0..cols.div_ceil(LANES) {
                    let bk = &bt[blk * n..(blk + 1) * n];
                    let mut s = [[-0.0f64; LANES]; ROWS];
                    for k in k0..n {
                        let t = bk[k];
                        for q in 0..ROWS {
                            let x = ar[q][k];
                            for lane in 0..LANES {
                                s[q][lane] += x * t[lane];
                            }
                        }
                    }
                    for (q, i) in (g0..g1).enumerate() {
                        if !live[q] {
                            continue;
                        }
                        let end = if lower { r0 + i + 1 } else { n };
                        let c0 = blk * LANES;
                        let c1 = (c0 + LANES).min(end);
                        let dr = &mut d[i * n..(i + 1) * n];
                        for c in c0..c1 {
                            dr[c] -= s[q][c - c0];
                        }
                    }
                }
            }
            g0 = g1;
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

    /// The scalar kernels the SIMD ones replace, as they were.
    fn right_solve_lt_scalar(l: &[f64], n: usize, x: &mut [f64]) {
        for r in 0..n {
            forward(l, n, &mut x[r * n..(r + 1) * n]);
        }
    }

    fn sub_abt_scalar(d: &mut [f64], a: &[f64], b: &[f64], n: usize) {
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

    /// The SIMD kernels give the scalar kernels' bits (sizes around the lane counts, zero
    /// rows and entries, rows that start with zeros as the factor's `H(f, f−2) L⁻ᵀ` do), and
    /// `lower` only the lower triangle. No −0: the band holds none (its entries are sums
    /// from +0, differences and quotients by positive pivots), which the kernels' skipping
    /// of leading zeros relies on.
    #[test]
    fn kernels_match_scalar_bits() {
        let mut seed = 11u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (seed >> 33) as f64 / (1u64 << 31) as f64;
            match (seed >> 20) % 7 {
                0 | 1 => 0.0,
                _ => (u - 0.5) * 3.0,
            }
        };
        for n in [1, 3, 7, 8, 9, 16, 17, 31, 32, 33, 59, 66, 69, 70] {
            // Row r: zero up to a lead that grows with r (the block-diagonal H(f, f−2) after
            // X L⁻ᵀ), some rows all zero, a few rows dense.
            let a: Vec<f64> = (0..n * n)
                .map(|i| {
                    let (r, c) = (i / n, i % n);
                    let lead = if r % 7 == 3 { 0 } else { r * 3 / 4 };
                    if r % 5 == 2 || c < lead {
                        0.0
                    } else {
                        rnd()
                    }
                })
                .collect();
            let b: Vec<f64> = (0..n * n).map(|_| rnd()).collect();
            let d0: Vec<f64> = (0..n * n).map(|_| rnd()).collect();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let (mut d1, mut d2) = (d0.clone(), d0.clone());
            sub_abt_scalar(&mut d1, &a, &b, n);
            sub_abt(&mut d2, &a, &b, n, false);
            assert_eq!(bits(&d1), bits(&d2), "sub_abt n={n}");
            let mut d3 = d0.clone();
            sub_abt(&mut d3, &a, &b, n, true);
            for r in 0..n {
                for c in 0..n {
                    let want = if c <= r { d1[r * n + c] } else { d0[r * n + c] };
                    assert_eq!(d3[r * n + c].to_bits(), want.to_bits(), "lower n={n}");
                }
            }
            // A well-conditioned lower-triangular L.
            let mut l = vec![0.0; n * n];
            for i in 0..n {
                for k in 0..i {
                    l[i * n + k] = rnd() * 0.3;
                }
                l[i * n + i] = 1.0 + rnd().abs();
            }
            let (mut x1, mut x2) = (a.clone(), a.clone());
            right_solve_lt_scalar(&l, n, &mut x1);
            right_solve_lt(&l, n, &mut x2);
            assert_eq!(bits(&x1), bits(&x2), "right_solve_lt n={n}");
        }
    }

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
        // `factor_from` of the undamped band and the damping gives the bits of the damped
        // band factored in place.
        let damp: Vec<f64> = (0..m).map(|i| 0.5 + 0.1 * i as f64).collect();
        let mut damped = Band::zeros(w, n);
        assert!(damped.factor_from(&band, &damp));
        let mut by_hand = Band::zeros(w, n);
        for f in 0..w {
            by_hand.diag[f] = band.diag[f].clone();
            by_hand.sub1[f] = band.sub1[f].clone();
            by_hand.sub2[f] = band.sub2[f].clone();
            for i in 0..n {
                by_hand.diag[f][i * n + i] += damp[f * n + i];
            }
        }
        assert!(by_hand.factor());
        for f in 0..w {
            for (x, y) in [
                (&damped.diag[f], &by_hand.diag[f]),
                (&damped.sub1[f], &by_hand.sub1[f]),
                (&damped.sub2[f], &by_hand.sub2[f]),
            ] {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(x), bits(y), "frame {f}");
            }
        }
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
