//! Shared glue: array conversion, the GIL-free guarded call, and the error mapping.
//!
//! Every binding runs its work through [`run`], which releases the GIL and turns both core
//! errors and panics into exceptions of `manipret.errors`; a panic never reaches Python as
//! `PanicException`.

use std::cell::Cell;
use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex, OnceLock};

use glam::{Quat, Vec3};
use manipret_core::Error;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyString;

/// A pair of float32 arrays returned to Python.
pub type Arrays2<'py, A, B> = (Bound<'py, A>, Bound<'py, B>);

/// Raise the `manipret.errors` exception that matches `err`.
pub fn to_pyerr(py: Python<'_>, err: Error) -> PyErr {
    let (class, msg) = match &err {
        Error::Input(m) => ("InputError", m.clone()),
        Error::Scene(m) => ("SceneError", m.clone()),
        Error::Model(m) => ("ModelError", m.clone()),
        Error::Compute(m) => ("ManipretError", m.clone()),
    };
    error_class(py, class, msg)
}

fn error_class(py: Python<'_>, class: &str, msg: String) -> PyErr {
    match py.import("manipret.errors").and_then(|m| m.getattr(class)) {
        Ok(cls) => match cls.call1((PyString::new(py, &msg),)) {
            Ok(inst) => PyErr::from_value(inst),
            Err(e) => e,
        },
        Err(e) => e,
    }
}

thread_local! {
    /// The calling thread's rayon thread count for calls given none (`None`: the global
    /// pool, one thread per core) and its pool slot; set by [`set_threads`].
    static CALL_THREADS: Cell<(Option<usize>, usize)> = const { Cell::new((None, 0)) };
}

/// Set the rayon thread count of the core calls made from the calling (Python) thread that
/// pass no `threads` of their own; `None` restores the global pool (one thread per core).
/// Returns the previous setting. The calls of each thread run on a pool of exactly that many
/// threads, one pool per `(threads, slot)` shared by every thread that asks for it: slot 0
/// (the default) is shared by all; a crowd gives each of its workers a slot of its own, so
/// that a worker's calls never queue behind another worker's on the same pool threads (a
/// rayon thread waiting inside one call may run another call injected into its pool whole,
/// which then holds the first caller until it ends). 1 means one core. The kernels are
/// deterministic: results do not depend on either.
#[pyfunction]
#[pyo3(signature = (threads=None, slot=0))]
pub fn set_threads(py: Python<'_>, threads: Option<usize>, slot: usize) -> PyResult<Option<usize>> {
    if threads == Some(0) {
        return Err(to_pyerr(
            py,
            Error::input("set_threads: threads must be >= 1, got 0"),
        ));
    }
    if let Some(n) = threads {
        pool(n, slot).map_err(|e| to_pyerr(py, e))?;
    }
    Ok(CALL_THREADS.with(|c| c.replace((threads, slot))).0)
}

/// The calling thread's setting of [`set_threads`] (its thread count).
#[pyfunction]
pub fn get_threads() -> Option<usize> {
    CALL_THREADS.with(Cell::get).0
}

/// The calling thread's pool slot ([`set_threads`]).
#[pyfunction]
pub fn get_slot() -> usize {
    CALL_THREADS.with(Cell::get).1
}

/// Run `f` without the GIL on the calling thread's rayon thread count and slot
/// ([`set_threads`]); core errors and panics become `manipret` exceptions.
pub fn run<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> Result<T, Error> + Send,
{
    match CALL_THREADS.with(Cell::get) {
        (None, _) => guarded(py, f),
        (Some(n), slot) => {
            let p = pool(n, slot).map_err(|e| to_pyerr(py, e))?;
            guarded(py, move || p.install(f))
        }
    }
}

/// Run `f` without the GIL on the current pool; core errors and panics become exceptions.
fn guarded<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> Result<T, Error> + Send,
{
    let outcome = py.detach(|| catch_unwind(AssertUnwindSafe(f)));
    match outcome {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_pyerr(py, e)),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(error_class(
                py,
                "ManipretError",
                format!("internal error in manipret core (please report): {what}"),
            ))
        }
    }
}

/// A rayon pool of exactly `n` threads, built once per `(n, slot)` and kept for the process.
fn pool(n: usize, slot: usize) -> Result<Arc<rayon::ThreadPool>, Error> {
    type Pools = HashMap<(usize, usize), Arc<rayon::ThreadPool>>;
    static POOLS: OnceLock<Mutex<Pools>> = OnceLock::new();
    let mut pools = POOLS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(p) = pools.get(&(n, slot)) {
        return Ok(p.clone());
    }
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .map_err(|e| Error::compute(format!("cannot start {n} threads: {e}")))?;
    let p = Arc::new(p);
    pools.insert((n, slot), p.clone());
    Ok(p)
}

/// [`run`] on exactly `threads` rayon threads (`None`: the calling thread's setting of
/// [`set_threads`], by default the global pool, one per core), in the calling thread's slot. The kernels are deterministic,
/// so the result does not depend on the choice.
pub fn run_threads<T, F>(py: Python<'_>, threads: Option<usize>, f: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> Result<T, Error> + Send,
{
    match threads {
        None => run(py, f),
        Some(0) => Err(to_pyerr(py, Error::input("threads must be >= 1, got 0"))),
        Some(n) => {
            let slot = CALL_THREADS.with(Cell::get).1;
            let p = pool(n, slot).map_err(|e| to_pyerr(py, e))?;
            guarded(py, move || p.install(f))
        }
    }
}

fn shape_err(py: Python<'_>, name: &str, want: &str, got: &[usize]) -> PyErr {
    to_pyerr(
        py,
        Error::input(format!("{name}: expected shape {want}, got {got:?}")),
    )
}

/// `(n, 3)` float32 → `Vec<Vec3>`.
pub fn vec3s(py: Python<'_>, name: &str, a: &PyReadonlyArray2<'_, f32>) -> PyResult<Vec<Vec3>> {
    let v = a.as_array();
    if v.shape()[1] != 3 {
        return Err(shape_err(py, name, "(n, 3)", v.shape()));
    }
    // C-contiguous (what the Python wrappers pass): one chunked pass over the buffer.
    if let Some(flat) = v.as_slice() {
        return Ok(flat.chunks_exact(3).map(Vec3::from_slice).collect());
    }
    // Strided views: element by element, same values.
    Ok(v.rows()
        .into_iter()
        .map(|r| Vec3::new(r[0], r[1], r[2]))
        .collect())
}

/// `(n,)` int32 → `Vec<i32>`.
pub fn ints(a: &PyReadonlyArray1<'_, i32>) -> Vec<i32> {
    a.as_array().iter().copied().collect()
}

/// A C-contiguous array's elements, borrowed; an input error naming the binding `call` and
/// the array `name` otherwise.
pub fn c_slice<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    call: &str,
    name: &str,
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
) -> Result<&'a [T], Error> {
    a.as_slice()
        .map_err(|_| Error::input(format!("{call}: {name} must be C-contiguous")))
}

/// `n·3` floats as `n` points.
pub fn vec3s_of(v: &[f32]) -> Vec<Vec3> {
    v.chunks_exact(3).map(Vec3::from_slice).collect()
}

/// `n·4` xyzw floats as `n` quaternions.
pub fn quats_of(v: &[f32]) -> Vec<Quat> {
    v.chunks_exact(4)
        .map(|c| Quat::from_xyzw(c[0], c[1], c[2], c[3]))
        .collect()
}

/// Flatten `Vec3`s into `n·3` floats (for `(n, 3)` output arrays).
pub fn flat3(v: &[Vec3]) -> Vec<f32> {
    v.iter().flat_map(|p| p.to_array()).collect()
}

/// Flatten `Quat`s into `n·4` xyzw floats.
pub fn flat4(v: &[Quat]) -> Vec<f32> {
    v.iter().flat_map(|q| q.to_array()).collect()
}

/// The array's floats in C order: borrowed when it is C-contiguous, else copied.
pub fn contiguous<'a, D: numpy::ndarray::Dimension>(
    a: numpy::ndarray::ArrayView<'a, f32, D>,
) -> std::borrow::Cow<'a, [f32]> {
    match a.to_slice() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(a.iter().copied().collect()),
    }
}
