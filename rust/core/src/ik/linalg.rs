//! Small dense linear algebra on row-major f64 slices (Cholesky, null-space projection).

use super::*;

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

/// `A Aᵀ` of an `m × n` row-major matrix.
pub(crate) fn gram(a: &[f64], m: usize, n: usize) -> Vec<f64> {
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
pub(crate) fn cholesky(g: &mut [f64], m: usize) -> bool {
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

/// Rows `x` (`m × n`) projected onto the null space of `aug` (`maug × n`):
/// `x − (x augᵀ)(aug augᵀ + ε)⁻¹ aug`, with `chol` the factor of the bracket.
pub(crate) fn project_rows(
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
