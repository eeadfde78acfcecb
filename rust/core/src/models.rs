//! Inference of the two learned models: an RBF support-vector classifier after a standard
//! scaler (the manipulation classifier, DESIGN.md §3.3) and a multi-layer perceptron with
//! standardised inputs and outputs (the reference-pose generator, §3.4).
//!
//! Parameters are laid out as scikit-learn stores them, so a fitted `Pipeline(StandardScaler,
//! SVC)` or `MLPRegressor` is copied over as is. Everything is computed in `f64`, as
//! scikit-learn does, so the results agree with it to ~1e-12 (the contract is 1e-5).
//! Rows are independent: batches run in parallel with rayon and the result does not depend on
//! the number of threads.

use rayon::prelude::*;

use crate::error::{Error, Result};

/// Rows per rayon task: small batches stay on one thread.
const ROWS_PER_TASK: usize = 64;

fn check_finite(what: &str, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Error::model(format!(
            "{what}: non-finite value at flat index {i}"
        ))),
        None => Ok(()),
    }
}

fn check_scaler(what: &str, mean: &[f64], scale: &[f64], dim: usize) -> Result<()> {
    if mean.len() != dim || scale.len() != dim {
        return Err(Error::model(format!(
            "{what}: mean has {} and scale {} entries, expected {dim}",
            mean.len(),
            scale.len()
        )));
    }
    check_finite(&format!("{what} mean"), mean)?;
    check_finite(&format!("{what} scale"), scale)?;
    if let Some(i) = scale.iter().position(|s| *s == 0.0) {
        return Err(Error::model(format!("{what} scale: zero at index {i}")));
    }
    Ok(())
}

fn check_input(what: &str, x: &[f64], dim: usize) -> Result<usize> {
    if dim == 0 || x.len() % dim != 0 {
        return Err(Error::input(format!(
            "{what}: {} values is not a whole number of rows of {dim} features",
            x.len()
        )));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(Error::input(format!(
            "{what}: non-finite value in row {}, feature {}",
            i / dim,
            i % dim
        )));
    }
    Ok(x.len() / dim)
}

/// Binary RBF support-vector classifier behind a standard scaler.
///
/// `decision(x) = Σ_k dual_coef[k] · exp(−γ |z − sv_k|²) + intercept`, with
/// `z = (x − mean) / scale`; positive means the second class (scikit-learn's `classes_[1]`).
#[derive(Debug, Clone)]
pub struct RbfSvc {
    dim: usize,
    mean: Vec<f64>,
    scale: Vec<f64>,
    /// `n_sv × dim`, row-major, in the scaled space.
    support: Vec<f64>,
    dual_coef: Vec<f64>,
    intercept: f64,
    gamma: f64,
}

impl RbfSvc {
    /// `support` is `n_sv × dim` row-major (`support_vectors_`), `dual_coef` has `n_sv`
    /// entries (`dual_coef_[0]`), `intercept` is `intercept_[0]`, `gamma` is `_gamma`.
    pub fn new(
        mean: Vec<f64>,
        scale: Vec<f64>,
        support: Vec<f64>,
        dual_coef: Vec<f64>,
        intercept: f64,
        gamma: f64,
    ) -> Result<Self> {
        let dim = mean.len();
        if dim == 0 {
            return Err(Error::model("svc: zero features"));
        }
        check_scaler("svc scaler", &mean, &scale, dim)?;
        let n_sv = dual_coef.len();
        if n_sv == 0 || support.len() != n_sv * dim {
            return Err(Error::model(format!(
                "svc: support vectors hold {} values, expected {n_sv} × {dim} (one row per dual coefficient)",
                support.len()
            )));
        }
        check_finite("svc support_vectors", &support)?;
        check_finite("svc dual_coef", &dual_coef)?;
        if !intercept.is_finite() {
            return Err(Error::model("svc intercept: not finite"));
        }
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(Error::model(format!(
                "svc gamma: {gamma} is not a positive number"
            )));
        }
        Ok(RbfSvc {
            dim,
            mean,
            scale,
            support,
            dual_coef,
            intercept,
            gamma,
        })
    }

    pub fn n_features(&self) -> usize {
        self.dim
    }

    pub fn n_support(&self) -> usize {
        self.dual_coef.len()
    }

    fn decision_row(&self, x: &[f64], z: &mut [f64]) -> f64 {
        for k in 0..self.dim {
            z[k] = (x[k] - self.mean[k]) / self.scale[k];
        }
        let mut acc = 0.0f64;
        for (sv, a) in self.support.chunks_exact(self.dim).zip(&self.dual_coef) {
            let d2: f64 = sv
                .iter()
                .zip(z.iter())
                .map(|(s, v)| (s - v) * (s - v))
                .sum();
            acc += a * (-self.gamma * d2).exp();
        }
        acc + self.intercept
    }

    /// Decision values of `n` rows; `x` is `n × n_features` row-major.
    pub fn decision_function(&self, x: &[f64]) -> Result<Vec<f64>> {
        let n = check_input("svc input", x, self.dim)?;
        let mut out = vec![0.0; n];
        out.par_chunks_mut(ROWS_PER_TASK)
            .zip(x.par_chunks(ROWS_PER_TASK * self.dim))
            .for_each(|(o, xs)| {
                let mut z = vec![0.0; self.dim];
                for (oi, row) in o.iter_mut().zip(xs.chunks_exact(self.dim)) {
                    *oi = self.decision_row(row, &mut z);
                }
            });
        Ok(out)
    }
}

/// Hidden-layer activation, named as scikit-learn names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Logistic,
    Tanh,
    Relu,
}

impl Activation {
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "identity" => Ok(Activation::Identity),
            "logistic" => Ok(Activation::Logistic),
            "tanh" => Ok(Activation::Tanh),
            "relu" => Ok(Activation::Relu),
            other => Err(Error::model(format!(
                "mlp activation: {other:?} is not one of identity, logistic, tanh, relu"
            ))),
        }
    }

    fn apply(self, v: &mut [f64]) {
        match self {
            Activation::Identity => {}
            Activation::Logistic => v.iter_mut().for_each(|x| *x = 1.0 / (1.0 + (-*x).exp())),
            Activation::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
            Activation::Relu => v.iter_mut().for_each(|x| *x = x.max(0.0)),
        }
    }
}

/// One dense layer: `out = in · W + b`, `W` is `n_in × n_out` row-major (`coefs_[l]`).
#[derive(Debug, Clone)]
pub struct Dense {
    pub n_in: usize,
    pub n_out: usize,
    pub weights: Vec<f64>,
    pub bias: Vec<f64>,
}

/// A multi-layer perceptron regressor (scikit-learn `MLPRegressor` layout: hidden layers with
/// one activation, identity output) with standardised inputs and outputs:
/// `y = mlp((x − x_mean) / x_scale) · y_scale + y_mean`.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    activation: Activation,
    x_mean: Vec<f64>,
    x_scale: Vec<f64>,
    y_mean: Vec<f64>,
    y_scale: Vec<f64>,
}

impl Mlp {
    pub fn new(
        layers: Vec<Dense>,
        activation: Activation,
        x_mean: Vec<f64>,
        x_scale: Vec<f64>,
        y_mean: Vec<f64>,
        y_scale: Vec<f64>,
    ) -> Result<Self> {
        if layers.is_empty() {
            return Err(Error::model("mlp: no layers"));
        }
        for (l, d) in layers.iter().enumerate() {
            if d.n_in == 0 || d.n_out == 0 || d.weights.len() != d.n_in * d.n_out {
                return Err(Error::model(format!(
                    "mlp coefs[{l}]: {} values, expected {} × {}",
                    d.weights.len(),
                    d.n_in,
                    d.n_out
                )));
            }
            if d.bias.len() != d.n_out {
                return Err(Error::model(format!(
                    "mlp intercepts[{l}]: {} values, expected {}",
                    d.bias.len(),
                    d.n_out
                )));
            }
            if l > 0 && layers[l - 1].n_out != d.n_in {
                return Err(Error::model(format!(
                    "mlp coefs[{l}]: takes {} inputs but layer {} gives {}",
                    d.n_in,
                    l - 1,
                    layers[l - 1].n_out
                )));
            }
            check_finite(&format!("mlp coefs[{l}]"), &d.weights)?;
            check_finite(&format!("mlp intercepts[{l}]"), &d.bias)?;
        }
        check_scaler("mlp input scaler", &x_mean, &x_scale, layers[0].n_in)?;
        let n_out = layers[layers.len() - 1].n_out;
        check_scaler("mlp output scaler", &y_mean, &y_scale, n_out)?;
        Ok(Mlp {
            layers,
            activation,
            x_mean,
            x_scale,
            y_mean,
            y_scale,
        })
    }

    pub fn n_inputs(&self) -> usize {
        self.layers[0].n_in
    }

    pub fn n_outputs(&self) -> usize {
        self.layers[self.layers.len() - 1].n_out
    }

    fn forward_row(&self, x: &[f64], out: &mut [f64], a: &mut Vec<f64>, b: &mut Vec<f64>) {
        a.clear();
        a.extend(
            x.iter()
                .zip(&self.x_mean)
                .zip(&self.x_scale)
                .map(|((v, m), s)| (v - m) / s),
        );
        let last = self.layers.len() - 1;
        for (l, d) in self.layers.iter().enumerate() {
            b.clear();
            b.extend_from_slice(&d.bias);
            for (i, ai) in a.iter().enumerate() {
                let w = &d.weights[i * d.n_out..(i + 1) * d.n_out];
                for (bo, wo) in b.iter_mut().zip(w) {
                    *bo += ai * wo;
                }
            }
            if l < last {
                self.activation.apply(b);
            }
            std::mem::swap(a, b);
        }
        for (k, o) in out.iter_mut().enumerate() {
            *o = a[k] * self.y_scale[k] + self.y_mean[k];
        }
    }

    /// Predictions of `n` rows: `x` is `n × n_inputs`, the result `n × n_outputs`, row-major.
    pub fn predict(&self, x: &[f64]) -> Result<Vec<f64>> {
        let din = self.n_inputs();
        let dout = self.n_outputs();
        let n = check_input("mlp input", x, din)?;
        let mut out = vec![0.0; n * dout];
        out.par_chunks_mut(ROWS_PER_TASK * dout)
            .zip(x.par_chunks(ROWS_PER_TASK * din))
            .for_each(|(o, xs)| {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                for (orow, row) in o.chunks_exact_mut(dout).zip(xs.chunks_exact(din)) {
                    self.forward_row(row, orow, &mut a, &mut b);
                }
            });
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svc_by_hand() {
        // One support vector at the origin of the scaled space.
        let svc = RbfSvc::new(
            vec![1.0, 2.0],
            vec![2.0, 4.0],
            vec![0.0, 0.0],
            vec![2.0],
            -0.5,
            0.5,
        )
        .unwrap();
        let d = svc.decision_function(&[1.0, 2.0, 3.0, 6.0]).unwrap();
        assert!((d[0] - 1.5).abs() < 1e-12);
        // z = (1, 1): |z|² = 2.
        assert!((d[1] - (2.0 * (-1.0f64).exp() - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn svc_rejects_bad_parameters() {
        assert!(RbfSvc::new(vec![0.0], vec![0.0], vec![0.0], vec![1.0], 0.0, 1.0).is_err());
        assert!(RbfSvc::new(vec![0.0], vec![1.0], vec![0.0, 1.0], vec![1.0], 0.0, 1.0).is_err());
        assert!(RbfSvc::new(vec![0.0], vec![1.0], vec![f64::NAN], vec![1.0], 0.0, 1.0).is_err());
        assert!(RbfSvc::new(vec![0.0], vec![1.0], vec![0.0], vec![1.0], 0.0, -1.0).is_err());
        let svc = RbfSvc::new(vec![0.0], vec![1.0], vec![0.0], vec![1.0], 0.0, 1.0).unwrap();
        assert!(svc.decision_function(&[f64::NAN]).is_err());
    }

    #[test]
    fn mlp_by_hand() {
        let layers = vec![
            Dense {
                n_in: 2,
                n_out: 1,
                weights: vec![1.0, -1.0],
                bias: vec![0.5],
            },
            Dense {
                n_in: 1,
                n_out: 2,
                weights: vec![2.0, 3.0],
                bias: vec![0.0, 1.0],
            },
        ];
        let mlp = Mlp::new(
            layers,
            Activation::Relu,
            vec![0.0, 0.0],
            vec![1.0, 1.0],
            vec![10.0, 0.0],
            vec![1.0, 2.0],
        )
        .unwrap();
        let y = mlp.predict(&[1.0, 0.0, 0.0, 1.0]).unwrap();
        // Row 0: h = relu(1.5) = 1.5 → (3, 5.5) → (13, 11).
        assert_eq!(&y[..2], &[13.0, 11.0]);
        // Row 1: h = relu(-0.5) = 0 → (0, 1) → (10, 2).
        assert_eq!(&y[2..], &[10.0, 2.0]);
    }

    #[test]
    fn mlp_rejects_mismatched_layers() {
        let layers = vec![
            Dense {
                n_in: 2,
                n_out: 3,
                weights: vec![0.0; 6],
                bias: vec![0.0; 3],
            },
            Dense {
                n_in: 2,
                n_out: 1,
                weights: vec![0.0; 2],
                bias: vec![0.0],
            },
        ];
        let r = Mlp::new(
            layers,
            Activation::Tanh,
            vec![0.0; 2],
            vec![1.0; 2],
            vec![0.0],
            vec![1.0],
        );
        assert!(matches!(r, Err(Error::Model(_))));
    }

    #[test]
    fn batches_match_rows() {
        let mut w = Vec::new();
        for i in 0..12 {
            w.push((i as f64 * 0.37).sin());
        }
        let layers = vec![
            Dense {
                n_in: 3,
                n_out: 4,
                weights: w,
                bias: vec![0.1, -0.2, 0.3, 0.0],
            },
            Dense {
                n_in: 4,
                n_out: 1,
                weights: vec![1.0, -1.0, 0.5, 2.0],
                bias: vec![0.0],
            },
        ];
        let mlp = Mlp::new(
            layers,
            Activation::Logistic,
            vec![0.0; 3],
            vec![1.0; 3],
            vec![0.0],
            vec![1.0],
        )
        .unwrap();
        let x: Vec<f64> = (0..3 * 500).map(|i| (i as f64 * 0.11).cos()).collect();
        let all = mlp.predict(&x).unwrap();
        for r in [0, 63, 64, 499] {
            let one = mlp.predict(&x[r * 3..r * 3 + 3]).unwrap();
            assert_eq!(one[0], all[r]);
        }
    }
}
