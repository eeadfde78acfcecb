//! Skeleton and forward kinematics bindings.

use manipret_core::{skeleton, JointLimits, Skeleton};
use numpy::{
    PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::convert::{contiguous, ints, run_threads, to_pyerr, vec3s, Arrays2};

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
    /// globals (F, J, 4))`, float32. `threads`: rayon threads (default: one per core); the
    /// result does not depend on it. The arrays are read, checked (unit quaternions within
    /// `FK_UNIT_TOLERANCE`, roots within `FK_MAX_COORDINATE` m; `InputError` naming the first
    /// bad pose) and written in place inside the GIL-free section (no serial work).
    #[pyo3(signature = (rotations, roots, threads=None))]
    fn forward<'py>(
        &self,
        py: Python<'py>,
        rotations: PyReadonlyArray3<'py, f32>,
        roots: PyReadonlyArray2<'py, f32>,
        threads: Option<usize>,
    ) -> PyResult<Arrays2<'py, PyArray3<f32>, PyArray3<f32>>> {
        let (rs, ps) = (rotations.shape(), roots.shape());
        let (f, j) = (rs[0], rs[1]);
        if rs[2] != 4 || j != self.inner.len() || ps != [f, 3] {
            return Err(to_pyerr(
                py,
                manipret_core::Error::input(format!(
                    "forward: rotations are {rs:?} and root_positions {ps:?}; expected \
                     (F, {}, 4) and (F, 3)",
                    self.inner.len()
                )),
            ));
        }
        let rot = contiguous(rotations.as_array());
        let root = contiguous(roots.as_array());
        // Uninitialised (no serial memset of the outputs in this thread): the kernel writes
        // every element, and on an error the arrays are dropped unread.
        // SAFETY: f32 has no invalid bit patterns and nothing reads the arrays before the
        // kernel has filled them.
        let pos = unsafe { PyArray3::<f32>::new(py, [f, j, 3], false) };
        let glob = unsafe { PyArray3::<f32>::new(py, [f, j, 4], false) };
        {
            let (mut pw, mut gw) = (pos.readwrite(), glob.readwrite());
            let (p_out, g_out) = (pw.as_slice_mut()?, gw.as_slice_mut()?);
            let skel = &self.inner;
            let (rot, root) = (rot.as_ref(), root.as_ref());
            run_threads(py, threads, move || {
                skel.forward_batch_flat(rot, root, p_out, g_out)
            })?;
        }
        Ok((pos, glob))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySkeleton>()?;
    m.add("FK_UNIT_TOLERANCE", skeleton::UNIT_TOLERANCE)?;
    m.add("FK_MAX_COORDINATE", skeleton::MAX_COORDINATE)?;
    Ok(())
}
