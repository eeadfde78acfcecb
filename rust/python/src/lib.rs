//! `manipret._core`: the PyO3 layer. Each submodule binds one part of the core; this file only
//! registers them. Nothing here computes: it converts arrays, releases the GIL, maps errors.

use pyo3::prelude::*;

mod convert;
mod descriptors;
mod features;
mod ik;
mod models;
mod motion;
mod scene;
mod skeleton;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(convert::set_threads, m)?)?;
    m.add_function(wrap_pyfunction!(convert::get_threads, m)?)?;
    m.add_function(wrap_pyfunction!(convert::get_slot, m)?)?;
    skeleton::register(m)?;
    models::register(m)?;
    descriptors::register(m)?;
    scene::register(m)?;
    ik::register(m)?;
    motion::register(m)?;
    features::register(m)?;
    Ok(())
}
