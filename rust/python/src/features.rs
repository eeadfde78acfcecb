//! Manipulation-feature binding: one batched call per scene and set of poses.

use glam::{Mat3, Vec3};
use manipret_core::features::{manipulation_features as features, FeatureSetup};
use manipret_core::Error;
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::prelude::*;

use crate::convert::{run, to_pyerr, vec3s};
use crate::scene::PyScene;

/// `(n, 3)` features of `n` poses: visual-field ratio, mean head distance (m), projected
/// area (m²). `heads (n, 3)`, `gaze_frames (n, 3, 3)` (columns x, y, gaze axis),
/// `positions (n, J, 3)`, `cone (R, 3)`, `task_parts (k,)`, `bones (B, 2)`, `radii (B,)`,
/// `cells (C, 3)`.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn manipulation_features<'py>(
    py: Python<'py>,
    scene: PyRef<'py, PyScene>,
    heads: PyReadonlyArray2<'py, f32>,
    gaze_frames: PyReadonlyArray3<'py, f32>,
    positions: PyReadonlyArray3<'py, f32>,
    cone: PyReadonlyArray2<'py, f32>,
    task_parts: PyReadonlyArray1<'py, i32>,
    bones: PyReadonlyArray2<'py, i32>,
    radii: PyReadonlyArray1<'py, f32>,
    cells: PyReadonlyArray2<'py, f32>,
    cell_area: f32,
    max_distance: f32,
    no_hit_distance: f32,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let heads = vec3s(py, "heads", &heads)?;
    let cone = vec3s(py, "cone", &cone)?;
    let cells = vec3s(py, "cells", &cells)?;
    let g = gaze_frames.as_array();
    if g.shape()[1..] != [3, 3] {
        return Err(to_pyerr(
            py,
            Error::input(format!(
                "gaze_frames: expected (n, 3, 3), got {:?}",
                g.shape()
            )),
        ));
    }
    let frames: Vec<Mat3> = (0..g.shape()[0])
        .map(|i| {
            let c = |k: usize| Vec3::new(g[[i, 0, k]], g[[i, 1, k]], g[[i, 2, k]]);
            Mat3::from_cols(c(0), c(1), c(2))
        })
        .collect();
    let p = positions.as_array();
    if p.shape()[2] != 3 {
        return Err(to_pyerr(
            py,
            Error::input(format!(
                "positions: expected (n, J, 3), got {:?}",
                p.shape()
            )),
        ));
    }
    let joints: Vec<Vec3> = p
        .outer_iter()
        .flat_map(|pose| {
            pose.rows()
                .into_iter()
                .map(|r| Vec3::new(r[0], r[1], r[2]))
                .collect::<Vec<_>>()
        })
        .collect();
    let b = bones.as_array();
    if b.shape()[1] != 2 || b.iter().any(|&v| v < 0) {
        return Err(to_pyerr(
            py,
            Error::input("bones: expected (B, 2) non-negative joint indices"),
        ));
    }
    let bones: Vec<[u32; 2]> = b
        .rows()
        .into_iter()
        .map(|r| [r[0] as u32, r[1] as u32])
        .collect();
    let radii: Vec<f32> = radii.as_array().iter().copied().collect();
    let task: Vec<i32> = task_parts.as_array().iter().copied().collect();
    let inner = &scene.inner;
    let out = run(py, || {
        let setup = FeatureSetup {
            cone: &cone,
            task_parts: &task,
            bones: &bones,
            radii: &radii,
            cells: &cells,
            cell_area,
            max_distance,
            no_hit_distance,
        };
        let f = features(inner, &setup, &heads, &frames, &joints)?;
        Ok(f.into_iter().flatten().collect::<Vec<f32>>())
    })?;
    let n = out.len() / 3;
    PyArray1::from_vec(py, out).reshape([n, 3])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(manipulation_features, m)?)?;
    Ok(())
}
