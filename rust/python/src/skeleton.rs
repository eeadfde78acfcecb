//! Skeleton and forward kinematics bindings.

use manipret_core::{JointLimits, Skeleton};
use numpy::{
    PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::prelude::*;

use crate::convert::{flat3, flat4, ints, quats3, run, to_pyerr, vec3s, Arrays2};

/// The core skeleton: parents, rest offsets (m) and Euler-box joint limits (rad).
#[pyclass(name = "CoreSkeleton", module = "manipret._core", frozen)]
pub struct PySkeleton {
    pub inner: Skeleton,
}

#[pymethods]
impl PySkeleton {
    #[new]
    fn new(
        py: Python<'_>,
        parents: PyReadonlyArray1<'_, i32>,
        offsets: PyReadonlyArray2<'_, f32>,
        lower: PyReadonlyArray2<'_, f32>,
        upper: PyReadonlyArray2<'_, f32>,
    ) -> PyResult<Self> {
        let limits = JointLimits {
            lower: vec3s(py, "lower", &lower)?,
            upper: vec3s(py, "upper", &upper)?,
        };
        let inner = Skeleton::new(ints(&parents), vec3s(py, "offsets", &offsets)?, limits)
            .map_err(|e| to_pyerr(py, e))?;
        Ok(PySkeleton { inner })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Batched FK. `rotations (F, J, 4)` xyzw, `roots (F, 3)` → `(positions (F, J, 3),
    /// globals (F, J, 4))`.
    fn forward<'py>(
        &self,
        py: Python<'py>,
        rotations: PyReadonlyArray3<'py, f32>,
        roots: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Arrays2<'py, PyArray3<f32>, PyArray3<f32>>> {
        let (rots, f, j) = quats3(py, "rotations", &rotations)?;
        let roots = vec3s(py, "root_positions", &roots)?;
        let skel = &self.inner;
        let (pos, glob) = run(py, || {
            if j != skel.len() || roots.len() != f {
                return Err(manipret_core::Error::input(format!(
                    "forward: rotations are ({f}, {j}, 4) and root_positions ({}, 3) for a skeleton of {} joints",
                    roots.len(),
                    skel.len()
                )));
            }
            let mut pos = vec![glam::Vec3::ZERO; f * j];
            let mut glob = vec![glam::Quat::IDENTITY; f * j];
            skel.forward_batch(&rots, &roots, &mut pos, &mut glob)?;
            Ok((flat3(&pos), flat4(&glob)))
        })?;
        let pos = PyArray1::from_vec(py, pos).reshape([f, j, 3])?;
        let glob = PyArray1::from_vec(py, glob).reshape([f, j, 4])?;
        Ok((pos, glob))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySkeleton>()?;
    Ok(())
}
