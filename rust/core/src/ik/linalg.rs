//! Small dense linear algebra on row-major f64 slices (Cholesky, null-space projection).

use super::*;
use crate::simd::avx2_kernel;

pub(crate) fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a < -PI {
        a += 2.0 * PI;
    }
    a
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Output columns computed together by [`dots_into`] (SIMD lanes).
pub(crate) const LANES: usize = 8;

/// The rows of a `rows × n` row-major matrix `a` as columns in lanes:
/// `t[k * blocks + c / LANES][c % LANES] = a[c][k]`, zero padded; returns `(blocks, t)`.
pub(crate) fn lanes_of(a: &[f64], rows: usize, n: usize) -> (usize, Vec<[f64; LANES]>) {
    let blocks = rows.div_ceil(LANES);
    let mut t = vec![[0.0f64; LANES]; n * blocks];
    for (c, row) in a.chunks_exact(n).take(rows).enumerate() {
        for (k, &v) in row.iter().enumerate() {
            t[k * blocks + c / LANES][c % LANES] = v;
        }
    }
    (blocks, t)
}

/// `out[c] = dot(x, a[c])` for `c < out.len()`, with `(blocks, t)` = [`lanes_of`]`(a)`: each
/// entry summed in index order from −0 as [`dot`] sums it (`LANES` entries at a time in SIMD
/// lanes when inlined into AVX2 code): the same bits.
#[inline(always)]
pub(crate) fn dots_into(x: &[f64], t: &[[f64; LANES]], blocks: usize, out: &mut [f64]) {
    for (blk, o) in out.chunks_mut(LANES).enumerate() {
        let mut s = [-0.0f64; LANES];
        for (k, &xk) in x.iter().enumerate() {
            let tk = &t[k * blocks + blk];
            for lane in 0..LANES {
                s[lane] += xk * tk[lane];
            }
        }
        o.copy_from_slice(&s[..o.len()]);
    }
}

avx2_kernel! {
    /// `A Aᵀ` of an `m × n` row-major matrix (each entry the [`dot`] of two rows: the same bits
    /// as the scalar loop).
    pub(crate) fn gram / gram_impl(a: &[f64], m: usize, n: usize) -> Vec<f64> {
        let mut g = vec![0.0; m * m];
        let (blocks, t) = lanes_of(a, m, n);
        for r in 0..m {
            dots_into(
                &a[r * n..(r + 1) * n],
                &t,
                blocks,
                &mut g[r * m..r * m + r + 1],
            );
            for c in 0..r {
                g[c * m + r] = g[r * m + c];
            }
        }
        g
    }
}

/// In-place Cholesky (lower triangle) of an SPD `m × m` matrix; false if not SPD. Each entry
/// by the operations of the scalar left-looking loop in its order (entries below the
/// diagonal `LANES` rows at a time in SIMD lanes under AVX2): the same bits.
pub(crate) fn cholesky(g: &mut [f64], m: usize) -> bool {
    cholesky_from(g, m, 0)
}

avx2_kernel! {
    /// [`cholesky`] of an SPD `m × m` matrix whose leading `start × start` block already holds
    /// its own factor (as [`cholesky`] leaves it: lower triangle and diagonal; the lower rows
    /// from `start` on hold the matrix): only the rows from `start` on are worked out, by the
    /// operations [`cholesky`] applies to them (the left-looking loop reads nothing of the
    /// leading block but its factor), so the lower triangle has the bits [`cholesky`] of the
    /// whole matrix gives. The entries above the diagonal are not read.
    pub(crate) fn cholesky_from / cholesky_impl(g: &mut [f64], m: usize, start: usize) -> bool {
        // `ct[k * st + i]` = `L[i][k]` (i > k, i >= start) as the columns are found, zero padded.
        let st = m + 4 * LANES;
        let mut ct = vec![0.0f64; m * st];
        let mut out: Vec<[f64; LANES]> = Vec::with_capacity(m.div_ceil(LANES));
        for j in 0..m {
            // Columns of the leading block: their diagonal is known, rows below `start` too.
            let (d, lo) = if j < start {
                (g[j * m + j], start)
            } else {
                let mut d = g[j * m + j];
                for k in 0..j {
                    d -= g[j * m + k] * g[j * m + k];
                }
                if d <= 0.0 || !d.is_finite() {
                    return false;
                }
                let d = d.sqrt();
                g[j * m + j] = d;
                (d, j + 1)
            };
            let lj = &g[j * m..j * m + j];
            out.clear();
            // The rows below in groups of 4, 2 or 1 lane blocks (independent chains of
            // subtractions; each entry by the same operations in the same order).
            let mut i0 = lo;
            while i0 < m {
                let left = m - i0;
                let take = if left > 3 * LANES {
                    column_rows::<4>(g, &ct, st, (m, j, i0), lj, d, &mut out)
                } else if left > LANES {
                    column_rows::<2>(g, &ct, st, (m, j, i0), lj, d, &mut out)
                } else {
                    column_rows::<1>(g, &ct, st, (m, j, i0), lj, d, &mut out)
                };
                i0 += take;
            }
            for (b, s) in out.iter().enumerate() {
                let i0 = lo + b * LANES;
                for (l, &v) in s.iter().enumerate().take((m - i0).min(LANES)) {
                    g[(i0 + l) * m + j] = v;
                    ct[j * st + i0 + l] = v;
                }
            }
        }
        true
    }
}

/// `G` lane blocks of column `j` of [`cholesky_from`]'s factor from row `i0` (`dims` =
/// `(m, j, i0)`): `(g[i][j] − Σ_k ct[k][i]·lj[k]) / d` in `k` order, pushed to `out` (rows
/// past `m` padded); returns the rows covered.
#[inline(always)]
fn column_rows<const G: usize>(
    g: &[f64],
    ct: &[f64],
    st: usize,
    dims: (usize, usize, usize),
    lj: &[f64],
    d: f64,
    out: &mut Vec<[f64; LANES]>,
) -> usize {
    let (m, j, i0) = dims;
    // The starting values gathered apart, so that the sums (read from them whole) stay in
    // registers.
    let mut init = [[0.0f64; LANES]; G];
    for (r, v) in init.iter_mut().flatten().enumerate().take(m - i0) {
        *v = g[(i0 + r) * m + j];
    }
    let mut s = init;
    for (col, &ljk) in ct[i0..].chunks(st).zip(lj) {
        let col = &col[..G * LANES];
        for q in 0..G {
            for lane in 0..LANES {
                s[q][lane] -= col[q * LANES + lane] * ljk;
            }
        }
    }
    for sq in s.iter_mut() {
        for v in sq.iter_mut() {
            *v /= d;
        }
    }
    out.extend_from_slice(&s);
    G * LANES
}

avx2_kernel! {
    /// The Cholesky factor of `A Aᵀ + eps·I` for the `m × n` rows `a`, given `prev`, the factor
    /// of the same for its first `start` rows (`start × start`, as this function or [`gram`] then
    /// [`cholesky`] leave it): only the Gram rows from `start` on are formed ([`gram`]'s dots)
    /// and factored ([`cholesky_from`]), so the lower triangle has the bits of
    /// `cholesky(gram(a) + eps·I)` at a fraction of the work when rows are appended level by
    /// level. `None` if the matrix is not SPD (as [`cholesky`]'s false).
    pub(crate) fn gram_factor_extend / gram_factor_extend_impl(
        prev: &[f64],
        start: usize,
        a: &[f64],
        m: usize,
        n: usize,
        eps: f64,
    ) -> Option<Vec<f64>> {
        let mut g = vec![0.0; m * m];
        for r in 0..start {
            g[r * m..r * m + r + 1].copy_from_slice(&prev[r * start..r * start + r + 1]);
        }
        let (blocks, t) = lanes_of(a, m, n);
        for r in start..m {
            dots_into(
                &a[r * n..(r + 1) * n],
                &t,
                blocks,
                &mut g[r * m..r * m + r + 1],
            );
            g[r * m + r] += eps;
        }
        cholesky_impl(&mut g, m, start).then_some(g)
    }
}

/// Solve `L Lᵀ x = b` in place.
pub(crate) fn chol_solve(l: &[f64], m: usize, b: &mut [f64]) {
    forward(l, m, b);
    backward(l, m, b);
}

/// `L y = b` in place (`L` lower triangular, row-major `m × m`).
pub(crate) fn forward(l: &[f64], m: usize, b: &mut [f64]) {
    for i in 0..m {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * m + k] * b[k];
        }
        b[i] = s / l[i * m + i];
    }
}

/// `Lᵀ x = b` in place.
pub(crate) fn backward(l: &[f64], m: usize, b: &mut [f64]) {
    for i in (0..m).rev() {
        let mut s = b[i];
        for k in i + 1..m {
            s -= l[k * m + i] * b[k];
        }
        b[i] = s / l[i * m + i];
    }
}

/// The transpose of a row-major `m × m` matrix.
fn transpose(l: &[f64], m: usize) -> Vec<f64> {
    let mut t = vec![0.0; m * m];
    for (i, row) in l.chunks_exact(m).enumerate() {
        for (k, &v) in row.iter().enumerate() {
            t[k * m + i] = v;
        }
    }
    t
}

/// [`backward`] given `Lᵀ` (row-major) instead of `L`: the same operations in its order.
fn backward_t(lt: &[f64], m: usize, b: &mut [f64]) {
    for i in (0..m).rev() {
        let mut s = b[i];
        for k in i + 1..m {
            s -= lt[i * m + k] * b[k];
        }
        b[i] = s / lt[i * m + i];
    }
}

avx2_kernel! {
    /// Rows `x` (`m × n`) projected onto the null space of `aug` (`maug × n`):
    /// `x − (x augᵀ)(aug augᵀ + ε)⁻¹ aug`, with `chol` the factor of the bracket.
    pub(crate) fn project_rows / project_rows_impl(
        x: &[f64],
        m: usize,
        aug: &[f64],
        maug: usize,
        chol: &[f64],
        n: usize,
    ) -> Vec<f64> {
        let mut out = x.to_vec();
        let mut y = vec![0.0; maug];
        let (blocks, t) = lanes_of(aug, maug, n);
        // `Lᵀ` row-major, so that [`backward`]'s column walk reads contiguous rows.
        let lt = if m > 1 { transpose(chol, maug) } else { Vec::new() };
        for r in 0..m {
            dots_into(&x[r * n..(r + 1) * n], &t, blocks, &mut y);
            if m > 1 {
                forward(chol, maug, &mut y);
                backward_t(&lt, maug, &mut y);
            } else {
                chol_solve(chol, maug, &mut y);
            }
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
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scalar kernels as they were.
    fn cholesky_scalar(g: &mut [f64], m: usize) -> bool {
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

    fn gram_scalar(a: &[f64], m: usize, n: usize) -> Vec<f64> {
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

    fn project_rows_scalar(
        x: &[f64],
        m: usize,
        aug: &[f64],
        maug: usize,
        chol: &[f64],
        n: usize,
    ) -> Vec<f64> {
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

    /// The lane kernels give the scalar kernels' bits (sizes around the lane count, zero and
    /// signed-zero entries).
    #[test]
    fn lane_kernels_match_scalar_bits() {
        let mut seed = 5u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (seed >> 33) as f64 / (1u64 << 31) as f64;
            match (seed >> 20) % 6 {
                0 => 0.0,
                1 => -0.0,
                _ => (u - 0.5) * 3.0,
            }
        };
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (m, n) in [
            (1, 1),
            (3, 7),
            (8, 66),
            (9, 69),
            (17, 5),
            (39, 84),
            (59, 70),
            (66, 72),
        ] {
            let a: Vec<f64> = (0..m * n).map(|_| rnd()).collect();
            assert_eq!(
                bits(&gram(&a, m, n)),
                bits(&gram_scalar(&a, m, n)),
                "gram {m}x{n}"
            );
            let mut chol = gram_scalar(&a, m, n);
            for r in 0..m {
                chol[r * m + r] += 1.0;
            }
            let mut chol2 = chol.clone();
            assert!(cholesky(&mut chol, m));
            assert!(cholesky_scalar(&mut chol2, m));
            assert_eq!(bits(&chol), bits(&chol2), "cholesky {m}");
            let mut bad = chol2.clone();
            bad[0] = -1.0;
            assert!(!cholesky(&mut bad, m));
            // Appended rows: the extended factor's lower triangle is the whole one's.
            let lower = |v: &[f64]| {
                (0..m)
                    .flat_map(|r| v[r * m..r * m + r + 1].iter().map(|x| x.to_bits()))
                    .collect::<Vec<_>>()
            };
            let mut whole = gram_scalar(&a, m, n);
            for r in 0..m {
                whole[r * m + r] += 1e-3;
            }
            assert!(cholesky_scalar(&mut whole, m));
            for start in [0, 1, m / 2, m.saturating_sub(3), m] {
                let mut prev = gram_scalar(&a[..start * n], start, n);
                for r in 0..start {
                    prev[r * start + r] += 1e-3;
                }
                assert!(cholesky(&mut prev, start));
                let ext = gram_factor_extend(&prev, start, &a, m, n, 1e-3).unwrap();
                assert_eq!(lower(&ext), lower(&whole), "extend {m}x{n} from {start}");
            }
            let mut neg = a.clone();
            neg.iter_mut().for_each(|v| *v = f64::NAN);
            assert!(gram_factor_extend(&[], 0, &neg, m, n, 1e-3).is_none());
            let x: Vec<f64> = (0..2 * n).map(|_| rnd()).collect();
            let p1 = project_rows(&x, 2, &a, m, &chol, n);
            let p2 = project_rows_scalar(&x, 2, &a, m, &chol, n);
            assert_eq!(bits(&p1), bits(&p2), "project_rows {m}x{n}");
        }
    }
}
