//! Relationship descriptor bindings: encode joint positions against scene samples, inspect the
//! sparse weights, transfer to corresponding target samples.

use glam::{Mat3, Vec3};
use manipret_core::descriptors::{DescriptorParams, Descriptors, Samples};
use manipret_core::Error;
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::convert::{flat3, run, to_pyerr, vec3s};

/// `(s, 3, 3)` float32, row-major matrices whose columns are tangent, bitangent, normal.
fn mats3(py: Python<'_>, name: &str, a: &PyReadonlyArray3<'_, f32>) -> PyResult<Vec<Mat3>> {
    let v = a.as_array();
    let s = v.shape();
    if s[1] != 3 || s[2] != 3 {
        return Err(to_pyerr(
            py,
            Error::input(format!("{name}: expected shape (s, 3, 3), got {s:?}")),
        ));
    }
    Ok((0..s[0])
        .map(|i| {
            let c = |k: usize| Vec3::new(v[[i, 0, k]], v[[i, 1, k]], v[[i, 2, k]]);
            Mat3::from_cols(c(0), c(1), c(2))
        })
        .collect())
}

/// Encoded descriptors of `F` frames × `J` joints (sparse rows per frame and joint).
#[pyclass(name = "CoreDescriptors", module = "manipret._core", frozen)]
pub struct PyDescriptors {
    inner: Descriptors,
}

#[pymethods]
impl PyDescriptors {
    /// `positions (F, J, 3)`, `samples_pos (S, 3)`, `frames (S, 3, 3)`, `normals (S, 3)`,
    /// `mask (S,)` bool or None, `parts (S,)` int32 or None.
    #[staticmethod]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (positions, samples_pos, frames, normals, body_height, fade_fraction, mask=None, parts=None))]
    fn encode(
        py: Python<'_>,
        positions: PyReadonlyArray3<'_, f32>,
        samples_pos: PyReadonlyArray2<'_, f32>,
        frames: PyReadonlyArray3<'_, f32>,
        normals: PyReadonlyArray2<'_, f32>,
        body_height: f32,
        fade_fraction: f32,
        mask: Option<PyReadonlyArray1<'_, bool>>,
        parts: Option<PyReadonlyArray1<'_, i32>>,
    ) -> PyResult<Self> {
        let ps = positions.shape();
        if ps[2] != 3 {
            return Err(to_pyerr(
                py,
                Error::input(format!("positions: expected shape (F, J, 3), got {ps:?}")),
            ));
        }
        let nj = ps[1];
        let pos: Vec<Vec3> = positions
            .as_array()
            .as_standard_layout()
            .as_slice()
            .expect("standard layout")
            .chunks_exact(3)
            .map(|c| Vec3::new(c[0], c[1], c[2]))
            .collect();
        let sp = vec3s(py, "samples_pos", &samples_pos)?;
        let fr = mats3(py, "frames", &frames)?;
        let nr = vec3s(py, "normals", &normals)?;
        let mask: Option<Vec<bool>> = mask.map(|m| m.as_array().iter().copied().collect());
        let parts: Option<Vec<u32>> = match parts {
            None => None,
            Some(p) => {
                let v = p.as_array();
                if let Some(i) = v.iter().position(|x| *x < 0) {
                    return Err(to_pyerr(
                        py,
                        Error::input(format!("parts: negative part index at sample {i}")),
                    ));
                }
                Some(v.iter().map(|x| *x as u32).collect())
            }
        };
        let params = DescriptorParams {
            body_height,
            fade_fraction,
        };
        let inner = run(py, || {
            let samples = Samples {
                positions: &sp,
                frames: &fr,
                normals: &nr,
                mask: mask.as_deref(),
                parts: parts.as_deref(),
            };
            Descriptors::encode(&pos, nj, samples, params)
        })?;
        Ok(PyDescriptors { inner })
    }

    /// `target_pos (S, 3)`, `target_frames (S, 3, 3)` → joint positions `(F, J, 3)` float32.
    fn transfer<'py>(
        &self,
        py: Python<'py>,
        target_pos: PyReadonlyArray2<'py, f32>,
        target_frames: PyReadonlyArray3<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let tp = vec3s(py, "target_pos", &target_pos)?;
        let tf = mats3(py, "target_frames", &target_frames)?;
        let d = &self.inner;
        let out = run(py, || d.transfer(&tp, &tf))?;
        PyArray1::from_vec(py, flat3(&out)).reshape([d.n_frames, d.n_joints, 3])
    }

    #[getter]
    fn n_frames(&self) -> usize {
        self.inner.n_frames
    }
    #[getter]
    fn n_joints(&self) -> usize {
        self.inner.n_joints
    }
    #[getter]
    fn n_samples(&self) -> usize {
        self.inner.n_samples
    }
    #[getter]
    fn n_parts(&self) -> usize {
        self.inner.n_parts
    }
    #[getter]
    fn nnz(&self) -> usize {
        self.inner.nnz()
    }
    /// `(F·J + 1,)` int64 row starts.
    #[getter]
    fn indptr<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        PyArray1::from_iter(py, self.inner.indptr.iter().map(|&v| v as i64))
    }
    /// `(nnz,)` int32 sample indices.
    #[getter]
    fn indices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        PyArray1::from_iter(py, self.inner.indices.iter().map(|&v| v as i32))
    }
    /// `(nnz,)` float32 normalised weights.
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, &self.inner.weights)
    }
    /// `(nnz, 3)` float32 local offsets (m), recomputed from the stored joints and samples.
    #[getter]
    fn offsets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        PyArray1::from_vec(py, flat3(&self.inner.offsets())).reshape([self.inner.nnz(), 3])
    }
    /// `(F, J)` float32 distance to the nearest usable sample (m).
    #[getter]
    fn nearest_distance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let d = &self.inner;
        PyArray1::from_slice(py, &d.nearest_distance).reshape([d.n_frames, d.n_joints])
    }
    /// `(F, J)` int32 index of the nearest usable sample.
    #[getter]
    fn nearest_index<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i32>>> {
        let d = &self.inner;
        PyArray1::from_iter(py, d.nearest_index.iter().map(|&v| v as i32))
            .reshape([d.n_frames, d.n_joints])
    }
    /// `(F, J, P)` float32 share of each joint's weight carried by each part.
    #[getter]
    fn part_share<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let d = &self.inner;
        PyArray1::from_slice(py, &d.part_share).reshape([d.n_frames, d.n_joints, d.n_parts])
    }
    /// `(F, J, P)` float32 distance to the nearest usable sample of each part (m, inf if none).
    #[getter]
    fn part_distance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let d = &self.inner;
        PyArray1::from_slice(py, &d.part_distance).reshape([d.n_frames, d.n_joints, d.n_parts])
    }
    /// `(F, J)` bool: the joint's weights fell back to fade only.
    #[getter]
    fn fallback<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        let d = &self.inner;
        PyArray1::from_slice(py, &d.fallback).reshape([d.n_frames, d.n_joints])
    }
    /// `(S,)` bool usable-sample mask used at encode time.
    #[getter]
    fn mask<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.inner.mask)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDescriptors>()?;
    Ok(())
}
