//! Scene geometry bindings: one BVH per part, ray casting and closest points.

use manipret_core::scene::SceneGeometry;
use manipret_core::Error;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::convert::{contiguous, flat3, run, run_threads, to_pyerr, vec3s};

type F32_1<'py> = Bound<'py, PyArray1<f32>>;
type I32_1<'py> = Bound<'py, PyArray1<i32>>;
type F32_2<'py> = Bound<'py, PyArray2<f32>>;

/// The built scene: parts with their BVHs. Immutable; build a new one when parts change.
#[pyclass(name = "CoreScene", module = "manipret._core", frozen)]
pub struct PyScene {
    pub(crate) inner: SceneGeometry,
}

fn faces_of(py: Python<'_>, name: &str, a: &PyReadonlyArray2<'_, i32>) -> PyResult<Vec<[u32; 3]>> {
    let v = a.as_array();
    if v.shape()[1] != 3 {
        return Err(to_pyerr(
            py,
            Error::scene(format!(
                "part {name:?}: field 'mesh': faces must be (T, 3), got {:?}",
                v.shape()
            )),
        ));
    }
    let mut out = Vec::with_capacity(v.shape()[0]);
    for (i, r) in v.rows().into_iter().enumerate() {
        if r.iter().any(|&x| x < 0) {
            return Err(to_pyerr(
                py,
                Error::scene(format!(
                    "part {name:?}: field 'mesh': face {i} has a negative index"
                )),
            ));
        }
        out.push([r[0] as u32, r[1] as u32, r[2] as u32]);
    }
    Ok(out)
}

#[pymethods]
impl PyScene {
    /// `parts`: list of `(name, vertices (V, 3) float32, faces (T, 3) int32)`.
    #[new]
    fn new(
        py: Python<'_>,
        parts: Vec<(String, PyReadonlyArray2<'_, f32>, PyReadonlyArray2<'_, i32>)>,
    ) -> PyResult<Self> {
        let mut input = Vec::with_capacity(parts.len());
        for (name, v, f) in &parts {
            input.push((
                name.clone(),
                vec3s(py, "vertices", v)?,
                faces_of(py, name, f)?,
            ));
        }
        let inner = run(py, || SceneGeometry::new(input))?;
        Ok(PyScene { inner })
    }

    fn __len__(&self) -> usize {
        self.inner.parts.len()
    }

    /// Whether each part is a closed (watertight, consistently oriented) surface.
    fn closed(&self) -> Vec<bool> {
        self.inner.parts.iter().map(|p| p.mesh.closed).collect()
    }

    /// Triangle count of each part.
    fn triangle_counts(&self) -> Vec<usize> {
        self.inner
            .parts
            .iter()
            .map(|p| p.triangle_count())
            .collect()
    }

    /// → `(distance (n,), part (n,), triangle (n,), point (n, 3))`. `threads`: rayon threads
    /// (default: one per core); the result does not depend on it.
    #[pyo3(signature = (origins, directions, max_distance, threads=None))]
    fn raycast<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArray2<'py, f32>,
        directions: PyReadonlyArray2<'py, f32>,
        max_distance: f32,
        threads: Option<usize>,
    ) -> PyResult<(F32_1<'py>, I32_1<'py>, I32_1<'py>, F32_2<'py>)> {
        for (name, a) in [("origins", &origins), ("directions", &directions)] {
            if a.shape()[1] != 3 {
                return Err(to_pyerr(
                    py,
                    Error::input(format!(
                        "{name}: expected shape (n, 3), got {:?}",
                        a.shape()
                    )),
                ));
            }
        }
        let o = contiguous(origins.as_array());
        let d = contiguous(directions.as_array());
        let (o, d) = (o.as_ref(), d.as_ref());
        let scene = &self.inner;
        let cols = run_threads(py, threads, move || {
            scene.raycast_columns(o, d, max_distance)
        })?;
        let n = cols.t.len();
        Ok((
            PyArray1::from_vec(py, cols.t),
            PyArray1::from_vec(py, cols.part),
            PyArray1::from_vec(py, cols.triangle),
            PyArray1::from_vec(py, cols.point).reshape([n, 3])?,
        ))
    }

    /// → `(distance (n,), part (n,), triangle (n,), point (n, 3), normal (n, 3),
    /// signed_distance (n,))`.
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (points, threads=None))]
    fn closest_points<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f32>,
        threads: Option<usize>,
    ) -> PyResult<(
        F32_1<'py>,
        I32_1<'py>,
        I32_1<'py>,
        F32_2<'py>,
        F32_2<'py>,
        F32_1<'py>,
    )> {
        let p = vec3s(py, "points", &points)?;
        let scene = &self.inner;
        let (dist, part, tri, pt, nrm, sd) = run_threads(py, threads, || {
            let hits = scene.closest_points(&p);
            let pts: Vec<glam::Vec3> = hits.iter().map(|h| h.point).collect();
            let nrm: Vec<glam::Vec3> = hits.iter().map(|h| h.normal).collect();
            Ok((
                hits.iter().map(|h| h.distance).collect::<Vec<_>>(),
                hits.iter().map(|h| h.part).collect::<Vec<_>>(),
                hits.iter().map(|h| h.triangle).collect::<Vec<_>>(),
                flat3(&pts),
                flat3(&nrm),
                hits.iter().map(|h| h.signed_distance).collect::<Vec<_>>(),
            ))
        })?;
        let n = dist.len();
        Ok((
            PyArray1::from_vec(py, dist),
            PyArray1::from_vec(py, part),
            PyArray1::from_vec(py, tri),
            PyArray1::from_vec(py, pt).reshape([n, 3])?,
            PyArray1::from_vec(py, nrm).reshape([n, 3])?,
            PyArray1::from_vec(py, sd),
        ))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()?;
    Ok(())
}
