//! Inverse kinematics binding: flat float32 arrays in, solved poses and residuals out.

use glam::{Quat, Vec3};
use manipret_core::ik::{solve_ik, IkOptions, IkProblems, IkSpec};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::convert::{c_slice, flat3, flat4, quats_of, run, to_pyerr, vec3s_of};
use crate::skeleton::PySkeleton;

fn err(py: Python<'_>, msg: String) -> PyErr {
    to_pyerr(py, manipret_core::Error::input(msg))
}

fn slice<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    py: Python<'_>,
    name: &str,
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
) -> PyResult<&'a [T]> {
    c_slice("solve_ik", name, a).map_err(|e| to_pyerr(py, e))
}

fn vecs3(py: Python<'_>, name: &str, v: &[f32], last: usize) -> PyResult<Vec<Vec3>> {
    if last != 3 {
        return Err(err(
            py,
            format!("solve_ik: {name} must end in 3 coordinates"),
        ));
    }
    Ok(vec3s_of(v))
}

fn quats(py: Python<'_>, name: &str, v: &[f32], last: usize) -> PyResult<Vec<Quat>> {
    if last != 4 {
        return Err(err(py, format!("solve_ik: {name} must end in 4 (xyzw)")));
    }
    Ok(quats_of(v))
}

fn indices(py: Python<'_>, name: &str, a: &PyReadonlyArray1<'_, i32>) -> PyResult<Vec<usize>> {
    a.as_array()
        .iter()
        .map(|&i| {
            usize::try_from(i).map_err(|_| err(py, format!("solve_ik: negative index in {name}")))
        })
        .collect()
}

/// Output of `solve_ik`: rotations (n, J, 4), roots (n, 3), position residuals (n, P),
/// orientation residuals (n, O), iterations (n,).
type IkOut<'py> = (
    Bound<'py, PyArray3<f32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<u32>>,
);

/// Every array and setting of one batch of `n` problems, read from the attributes of a Python
/// object (`manipret.ik.solve.IkBatch`): `P` position and `O` orientation targets over `J` joints.
#[derive(FromPyObject)]
struct IkBatch<'py> {
    /// (P,) int32 joint index and priority of each position target.
    #[pyo3(attribute)]
    pos_joints: PyReadonlyArray1<'py, i32>,
    #[pyo3(attribute)]
    pos_prio: PyReadonlyArray1<'py, i32>,
    /// (n, P, 3) float32 metres; (n, P) float32 weights.
    #[pyo3(attribute)]
    positions: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    pos_weights: PyReadonlyArray2<'py, f32>,
    /// (O,) int32 joints and priorities; (n, O, 4) xyzw; (n, O) weights.
    #[pyo3(attribute)]
    ori_joints: PyReadonlyArray1<'py, i32>,
    #[pyo3(attribute)]
    ori_prio: PyReadonlyArray1<'py, i32>,
    #[pyo3(attribute)]
    orientations: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    ori_weights: PyReadonlyArray2<'py, f32>,
    /// (n, J, 4) and (n, 3): the posture reference and the start pose.
    #[pyo3(attribute)]
    ref_rot: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    ref_root: PyReadonlyArray2<'py, f32>,
    #[pyo3(attribute)]
    init_rot: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    init_root: PyReadonlyArray2<'py, f32>,
    /// (L, 3) int32 limb chains; (J,) bool joints kept at their start rotation.
    #[pyo3(attribute)]
    limbs: PyReadonlyArray2<'py, i32>,
    #[pyo3(attribute)]
    fixed: PyReadonlyArray1<'py, bool>,
    #[pyo3(attribute)]
    posture_weight: f32,
    #[pyo3(attribute)]
    iterations: u32,
    #[pyo3(attribute)]
    tolerance: f32,
}

/// The targets' joints, priorities and limbs of a batch, checked.
fn spec_of(py: Python<'_>, b: &IkBatch<'_>) -> PyResult<IkSpec> {
    let prio = |a: &PyReadonlyArray1<'_, i32>, name: &str| -> PyResult<Vec<u32>> {
        indices(py, name, a).map(|v| v.into_iter().map(|x| x as u32).collect())
    };
    let limbs_v = slice(py, "limbs", &b.limbs)?;
    if b.limbs.shape()[1] != 3 || limbs_v.iter().any(|&x| x < 0) {
        return Err(err(
            py,
            "solve_ik: limbs must be (L, 3) joint indices".into(),
        ));
    }
    Ok(IkSpec {
        position_joints: indices(py, "position joints", &b.pos_joints)?,
        position_priorities: prio(&b.pos_prio, "priorities")?,
        orientation_joints: indices(py, "orientation joints", &b.ori_joints)?,
        orientation_priorities: prio(&b.ori_prio, "priorities")?,
        limbs: limbs_v
            .chunks_exact(3)
            .map(|c| [c[0] as usize, c[1] as usize, c[2] as usize])
            .collect(),
        fixed: b.fixed.as_array().to_vec(),
    })
}

/// Batched prioritised IK (see `manipret.solve_ik` for the meaning of every array).
#[pyfunction]
fn solve_ik_batch<'py>(
    py: Python<'py>,
    skeleton: &PySkeleton,
    batch: IkBatch<'py>,
) -> PyResult<IkOut<'py>> {
    let b = &batch;
    let skel = &skeleton.inner;
    let j = skel.len();
    let n = b.init_root.shape()[0];
    let np = b.pos_joints.len();
    let no = b.ori_joints.len();
    let v3 = |name: &str, a: &PyReadonlyArray2<'py, f32>| {
        vecs3(py, name, slice(py, name, a)?, a.shape()[1])
    };
    let v3r = |name: &str, a: &PyReadonlyArray3<'py, f32>| {
        vecs3(py, name, slice(py, name, a)?, a.shape()[2])
    };
    let q4 = |name: &str, a: &PyReadonlyArray3<'py, f32>| {
        quats(py, name, slice(py, name, a)?, a.shape()[2])
    };
    let pos = v3r("positions", &b.positions)?;
    let ori = q4("orientations", &b.orientations)?;
    let ref_rot = q4("reference rotations", &b.ref_rot)?;
    let ref_root = v3("reference roots", &b.ref_root)?;
    let init_rot = q4("init rotations", &b.init_rot)?;
    let init_root = v3("init roots", &b.init_root)?;
    let pw = slice(py, "position weights", &b.pos_weights)?.to_vec();
    let ow = slice(py, "orientation weights", &b.ori_weights)?.to_vec();
    let spec = spec_of(py, b)?;
    let opts = IkOptions {
        posture_weight: b.posture_weight,
        iterations: b.iterations,
        tolerance: b.tolerance,
    };
    let sol = run(py, || {
        let problems = IkProblems {
            positions: &pos,
            position_weights: &pw,
            orientations: &ori,
            orientation_weights: &ow,
            reference_rotations: &ref_rot,
            reference_roots: &ref_root,
            init_rotations: &init_rot,
            init_roots: &init_root,
        };
        solve_ik(skel, &spec, &problems, &opts)
    })?;
    let rot = PyArray1::from_vec(py, flat4(&sol.rotations)).reshape([n, j, 4])?;
    let roots = PyArray1::from_vec(py, flat3(&sol.roots)).reshape([n, 3])?;
    let pres = PyArray1::from_vec(py, sol.position_residuals).reshape([n, np])?;
    let ores = PyArray1::from_vec(py, sol.orientation_residuals).reshape([n, no])?;
    let its = PyArray1::from_vec(py, sol.iterations);
    Ok((rot, roots, pres, ores, its))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(solve_ik_batch, m)?)?;
    Ok(())
}
