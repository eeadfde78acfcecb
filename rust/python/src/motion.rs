//! Space-time motion solve binding: one whole motion per call, converted and solved with the
//! GIL released.

use manipret_core::motion::{
    solve_motion, Capsule, MotionOptions, MotionProblem, MotionSpec, Obstacles,
};
use manipret_core::Error;
use numpy::{
    PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::convert::{c_slice, flat3, flat4, quats_of, run, vec3s_of};
use crate::scene::PyScene;
use crate::skeleton::PySkeleton;

/// Every array and setting of one motion solve, read from the attributes of a Python object
/// (`manipret.ik.motion.MotionBatch`): `F` frames, `J` joints, `T` target slots, `C` capsules.
#[derive(FromPyObject)]
struct MotionBatch<'py> {
    /// (T,) int32 joint of each target slot; (F, T, 3) float32 m; (F, T) float32 weights.
    #[pyo3(attribute)]
    target_joints: PyReadonlyArray1<'py, i32>,
    #[pyo3(attribute)]
    targets: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    target_weights: PyReadonlyArray2<'py, f32>,
    /// (F, J, 4) xyzw and (F, 3) m: the per-frame reference poses and the start.
    #[pyo3(attribute)]
    ref_rot: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    ref_root: PyReadonlyArray2<'py, f32>,
    #[pyo3(attribute)]
    init_rot: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    init_root: PyReadonlyArray2<'py, f32>,
    /// (F, J, 4) and (F, 3): the motion whose frame-to-frame changes the output keeps.
    #[pyo3(attribute)]
    dyn_rot: PyReadonlyArray3<'py, f32>,
    #[pyo3(attribute)]
    dyn_root: PyReadonlyArray2<'py, f32>,
    /// (J,) bool joints kept at their start rotation.
    #[pyo3(attribute)]
    fixed: PyReadonlyArray1<'py, bool>,
    /// (C, 2) int32 bones (parent, child); (C,) float32 radii against furniture and floor.
    #[pyo3(attribute)]
    bones: PyReadonlyArray2<'py, i32>,
    #[pyo3(attribute)]
    radii: PyReadonlyArray1<'py, f32>,
    #[pyo3(attribute)]
    floor_radii: PyReadonlyArray1<'py, f32>,
    /// The furniture (no floor) or None; the floor height (m) or None.
    #[pyo3(attribute)]
    furniture: Option<Py<PyScene>>,
    #[pyo3(attribute)]
    floor: Option<f32>,
    #[pyo3(attribute)]
    fps: f32,
    #[pyo3(attribute)]
    posture_weight: f32,
    #[pyo3(attribute)]
    root_weight: f32,
    #[pyo3(attribute)]
    acceleration_weight: f32,
    #[pyo3(attribute)]
    velocity_weight: f32,
    #[pyo3(attribute)]
    collision_weight: f32,
    #[pyo3(attribute)]
    margin: f32,
    #[pyo3(attribute)]
    spacing: f32,
    #[pyo3(attribute)]
    iterations: u32,
    #[pyo3(attribute)]
    window: u32,
    #[pyo3(attribute)]
    overlap: u32,
}

fn slice<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    name: &str,
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
) -> Result<&'a [T], Error> {
    c_slice("solve_motion", name, a)
}

fn spec_of(b: &MotionBatch<'_>) -> Result<MotionSpec, Error> {
    let idx = |x: i32, what: &str| {
        usize::try_from(x)
            .map_err(|_| Error::input(format!("solve_motion: negative index in {what}")))
    };
    let bones = slice("bones", &b.bones)?;
    let (radii, floor_radii) = (
        slice("radii", &b.radii)?,
        slice("floor_radii", &b.floor_radii)?,
    );
    if bones.len() != 2 * radii.len() || radii.len() != floor_radii.len() {
        return Err(Error::input(
            "solve_motion: bones (C, 2), radii (C,) and floor_radii (C,) disagree",
        ));
    }
    let mut capsules = Vec::with_capacity(radii.len());
    for (k, bc) in bones.chunks_exact(2).enumerate() {
        capsules.push(Capsule {
            parent: idx(bc[0], "bones")?,
            child: idx(bc[1], "bones")?,
            radius: radii[k],
            floor_radius: floor_radii[k],
        });
    }
    Ok(MotionSpec {
        target_joints: slice("target_joints", &b.target_joints)?
            .iter()
            .map(|&x| idx(x, "target_joints"))
            .collect::<Result<_, _>>()?,
        fixed: b.fixed.as_array().to_vec(),
        capsules,
    })
}

/// Output of `solve_motion_batch`: rotations (F, J, 4), roots (F, 3), iterations.
type MotionOut<'py> = (
    Bound<'py, PyArray3<f32>>,
    Bound<'py, numpy::PyArray2<f32>>,
    u32,
);

/// Solve one whole motion (see `manipret.ik.motion.solve_motion`): rotations (F, J, 4) and
/// roots (F, 3) float32, and the LM iterations used.
#[pyfunction]
fn solve_motion_batch<'py>(
    py: Python<'py>,
    skeleton: &PySkeleton,
    batch: MotionBatch<'py>,
) -> PyResult<MotionOut<'py>> {
    let b = &batch;
    let skel = &skeleton.inner;
    let furniture = b.furniture.as_ref().map(|s| s.bind(py).get());
    let opts = MotionOptions {
        fps: b.fps,
        posture_weight: b.posture_weight,
        root_weight: b.root_weight,
        acceleration_weight: b.acceleration_weight,
        velocity_weight: b.velocity_weight,
        collision_weight: b.collision_weight,
        margin: b.margin,
        spacing: b.spacing,
        iterations: b.iterations,
        window: b.window,
        overlap: b.overlap,
    };
    let arrays = (
        slice("targets", &b.targets),
        slice("target_weights", &b.target_weights),
        slice("ref_rot", &b.ref_rot),
        slice("ref_root", &b.ref_root),
        slice("init_rot", &b.init_rot),
        slice("init_root", &b.init_root),
        slice("dyn_rot", &b.dyn_rot),
        slice("dyn_root", &b.dyn_root),
    );
    let n_frames = b.init_root.shape()[0];
    let floor = b.floor;
    let spec = spec_of(b).map_err(|e| crate::convert::to_pyerr(py, e))?;
    let sol = run(py, move || {
        let (t, tw, rr, rt, ir, it, dr, dt) = arrays;
        let (targets, ref_rot, ref_root, init_rot, init_root) = (
            vec3s_of(t?),
            quats_of(rr?),
            vec3s_of(rt?),
            quats_of(ir?),
            vec3s_of(it?),
        );
        let (dyn_rot, dyn_root) = (quats_of(dr?), vec3s_of(dt?));
        let problem = MotionProblem {
            targets: &targets,
            target_weights: tw?,
            reference_rotations: &ref_rot,
            reference_roots: &ref_root,
            init_rotations: &init_rot,
            init_roots: &init_root,
            dynamics_rotations: &dyn_rot,
            dynamics_roots: &dyn_root,
        };
        let obstacles = Obstacles {
            furniture: furniture.map(|s| &s.inner),
            floor,
        };
        solve_motion(skel, &spec, &problem, obstacles, &opts)
    })?;
    let j = skel.len();
    let rot = PyArray1::from_vec(py, flat4(&sol.rotations)).reshape([n_frames, j, 4])?;
    let roots = PyArray1::from_vec(py, flat3(&sol.roots)).reshape([n_frames, 3])?;
    Ok((rot, roots, sol.iterations))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(solve_motion_batch, m)?)?;
    Ok(())
}
