//! Inverse kinematics binding: flat float32 arrays in, solved poses and residuals out.

use glam::{Quat, Vec3};
use manipret_core::ik::{solve_ik, IkOptions, IkProblems, IkSpec};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::convert::{flat3, flat4, run, to_pyerr};
use crate::skeleton::PySkeleton;

fn err(py: Python<'_>, msg: String) -> PyErr {
    to_pyerr(py, manipret_core::Error::input(msg))
}

fn slice<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    py: Python<'_>,
    name: &str,
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| err(py, format!("solve_ik: {name} must be C-contiguous")))
}

fn vecs3(py: Python<'_>, name: &str, v: &[f32], last: usize) -> PyResult<Vec<Vec3>> {
    if last != 3 {
        return Err(err(
            py,
            format!("solve_ik: {name} must end in 3 coordinates"),
        ));
    }
    Ok(v.chunks_exact(3)
        .map(|c| Vec3::new(c[0], c[1], c[2]))
        .collect())
}

fn quats(py: Python<'_>, name: &str, v: &[f32], last: usize) -> PyResult<Vec<Quat>> {
    if last != 4 {
        return Err(err(py, format!("solve_ik: {name} must end in 4 (xyzw)")));
    }
    Ok(v.chunks_exact(4)
        .map(|c| Quat::from_xyzw(c[0], c[1], c[2], c[3]))
        .collect())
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

/// Batched prioritised IK (see `manipret.solve_ik` for the meaning of every array).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (skeleton, position_joints, position_priorities, positions, position_weights,
    orientation_joints, orientation_priorities, orientations, orientation_weights,
    reference_rotations, reference_roots, init_rotations, init_roots, limbs, fixed,
    posture_weight, iterations, tolerance))]
fn solve_ik_batch<'py>(
    py: Python<'py>,
    skeleton: &PySkeleton,
    position_joints: PyReadonlyArray1<'py, i32>,
    position_priorities: PyReadonlyArray1<'py, i32>,
    positions: PyReadonlyArray3<'py, f32>,
    position_weights: PyReadonlyArray2<'py, f32>,
    orientation_joints: PyReadonlyArray1<'py, i32>,
    orientation_priorities: PyReadonlyArray1<'py, i32>,
    orientations: PyReadonlyArray3<'py, f32>,
    orientation_weights: PyReadonlyArray2<'py, f32>,
    reference_rotations: PyReadonlyArray3<'py, f32>,
    reference_roots: PyReadonlyArray2<'py, f32>,
    init_rotations: PyReadonlyArray3<'py, f32>,
    init_roots: PyReadonlyArray2<'py, f32>,
    limbs: PyReadonlyArray2<'py, i32>,
    fixed: PyReadonlyArray1<'py, bool>,
    posture_weight: f32,
    iterations: u32,
    tolerance: f32,
) -> PyResult<IkOut<'py>> {
    let skel = &skeleton.inner;
    let j = skel.len();
    let n = init_roots.shape()[0];
    let np = position_joints.len();
    let no = orientation_joints.len();
    let pos = vecs3(
        py,
        "positions",
        slice(py, "positions", &positions)?,
        positions.shape()[2],
    )?;
    let ori = quats(
        py,
        "orientations",
        slice(py, "orientations", &orientations)?,
        orientations.shape()[2],
    )?;
    let ref_rot = quats(
        py,
        "reference rotations",
        slice(py, "reference", &reference_rotations)?,
        reference_rotations.shape()[2],
    )?;
    let ref_root = vecs3(
        py,
        "reference roots",
        slice(py, "reference roots", &reference_roots)?,
        reference_roots.shape()[1],
    )?;
    let init_rot = quats(
        py,
        "init rotations",
        slice(py, "init", &init_rotations)?,
        init_rotations.shape()[2],
    )?;
    let init_root = vecs3(
        py,
        "init roots",
        slice(py, "init roots", &init_roots)?,
        init_roots.shape()[1],
    )?;
    let pw = slice(py, "position weights", &position_weights)?.to_vec();
    let ow = slice(py, "orientation weights", &orientation_weights)?.to_vec();
    let prio = |a: &PyReadonlyArray1<'_, i32>, name: &str| -> PyResult<Vec<u32>> {
        indices(py, name, a).map(|v| v.into_iter().map(|x| x as u32).collect())
    };
    let limbs_v = slice(py, "limbs", &limbs)?;
    if limbs.shape()[1] != 3 || limbs_v.iter().any(|&x| x < 0) {
        return Err(err(
            py,
            "solve_ik: limbs must be (L, 3) joint indices".into(),
        ));
    }
    let spec = IkSpec {
        position_joints: indices(py, "position joints", &position_joints)?,
        position_priorities: prio(&position_priorities, "priorities")?,
        orientation_joints: indices(py, "orientation joints", &orientation_joints)?,
        orientation_priorities: prio(&orientation_priorities, "priorities")?,
        limbs: limbs_v
            .chunks_exact(3)
            .map(|c| [c[0] as usize, c[1] as usize, c[2] as usize])
            .collect(),
        fixed: fixed.as_array().to_vec(),
    };
    let opts = IkOptions {
        posture_weight,
        iterations,
        tolerance,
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
