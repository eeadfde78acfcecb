//! Model inference bindings: the RBF SVC (manipulation classifier) and the MLP (reference-pose
//! generator). Parameters and inputs are float64, as scikit-learn keeps them, so that the
//! results agree with scikit-learn to ~1e-12.

use std::borrow::Cow;

use manipret_core::models::{Activation, Dense, Mlp, RbfSvc};
use manipret_core::Error;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::convert::{run, to_pyerr};

fn vec1(a: &PyReadonlyArray1<'_, f64>) -> Vec<f64> {
    a.as_array().iter().copied().collect()
}

/// Row-major values of a 2-D array, borrowed when it is already C-contiguous.
fn rows<'a>(a: &'a PyReadonlyArray2<'_, f64>) -> Cow<'a, [f64]> {
    match a.as_slice() {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(a.as_array().iter().copied().collect()),
    }
}

fn check_cols(py: Python<'_>, what: &str, a: &PyReadonlyArray2<'_, f64>, d: usize) -> PyResult<()> {
    let s = a.shape();
    if s[1] != d {
        return Err(to_pyerr(
            py,
            Error::input(format!(
                "{what}: expected shape (n, {d}), got ({}, {})",
                s[0], s[1]
            )),
        ));
    }
    Ok(())
}

/// Binary RBF SVC behind a standard scaler (scikit-learn layout, float64).
#[pyclass(name = "CoreSvc", module = "manipret._core", frozen)]
pub struct PySvc {
    inner: RbfSvc,
}

#[pymethods]
impl PySvc {
    #[new]
    fn new(
        py: Python<'_>,
        mean: PyReadonlyArray1<'_, f64>,
        scale: PyReadonlyArray1<'_, f64>,
        support: PyReadonlyArray2<'_, f64>,
        dual_coef: PyReadonlyArray1<'_, f64>,
        intercept: f64,
        gamma: f64,
    ) -> PyResult<Self> {
        let d = mean.len();
        if support.shape()[1] != d {
            return Err(to_pyerr(
                py,
                Error::model(format!(
                    "svc support_vectors: {} features per row, the scaler has {d}",
                    support.shape()[1]
                )),
            ));
        }
        let inner = RbfSvc::new(
            vec1(&mean),
            vec1(&scale),
            rows(&support).into_owned(),
            vec1(&dual_coef),
            intercept,
            gamma,
        )
        .map_err(|e| to_pyerr(py, e))?;
        Ok(PySvc { inner })
    }

    #[getter]
    fn n_features(&self) -> usize {
        self.inner.n_features()
    }

    #[getter]
    fn n_support(&self) -> usize {
        self.inner.n_support()
    }

    /// `x (n, d)` float64 → decision values `(n,)` float64 (positive: second class).
    fn decision_function<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        check_cols(py, "x", &x, self.inner.n_features())?;
        let xs = rows(&x);
        let svc = &self.inner;
        let out = run(py, || svc.decision_function(&xs))?;
        Ok(PyArray1::from_vec(py, out))
    }
}

/// MLP regressor with standardised inputs and outputs (scikit-learn `MLPRegressor` layout).
#[pyclass(name = "CoreMlp", module = "manipret._core", frozen)]
pub struct PyMlp {
    inner: Mlp,
}

#[pymethods]
impl PyMlp {
    #[new]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        coefs: Vec<PyReadonlyArray2<'_, f64>>,
        intercepts: Vec<PyReadonlyArray1<'_, f64>>,
        activation: &str,
        x_mean: PyReadonlyArray1<'_, f64>,
        x_scale: PyReadonlyArray1<'_, f64>,
        y_mean: PyReadonlyArray1<'_, f64>,
        y_scale: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Self> {
        if coefs.len() != intercepts.len() {
            return Err(to_pyerr(
                py,
                Error::model(format!(
                    "mlp: {} weight matrices but {} intercept vectors",
                    coefs.len(),
                    intercepts.len()
                )),
            ));
        }
        let layers = coefs
            .iter()
            .zip(&intercepts)
            .map(|(w, b)| Dense {
                n_in: w.shape()[0],
                n_out: w.shape()[1],
                weights: rows(w).into_owned(),
                bias: vec1(b),
            })
            .collect();
        let act = Activation::parse(activation).map_err(|e| to_pyerr(py, e))?;
        let inner = Mlp::new(
            layers,
            act,
            vec1(&x_mean),
            vec1(&x_scale),
            vec1(&y_mean),
            vec1(&y_scale),
        )
        .map_err(|e| to_pyerr(py, e))?;
        Ok(PyMlp { inner })
    }

    #[getter]
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }

    #[getter]
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }

    /// `x (n, d_in)` float64 → `(n, d_out)` float64.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        check_cols(py, "x", &x, self.inner.n_inputs())?;
        let n = x.shape()[0];
        let xs = rows(&x);
        let mlp = &self.inner;
        let out = run(py, || mlp.predict(&xs))?;
        PyArray1::from_vec(py, out).reshape([n, mlp.n_outputs()])
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySvc>()?;
    m.add_class::<PyMlp>()?;
    Ok(())
}
