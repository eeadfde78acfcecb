//! manipret-core: the algorithms of manipret, free of Python.
//!
//! Conventions (see DESIGN.md §2): right-handed, Y up, metres, radians; quaternions xyzw;
//! a skeleton at rest faces +Z. Every batched entry point is deterministic: results do not
//! depend on the number of rayon threads.

pub mod descriptors;
pub mod error;
pub mod features;
pub mod ik;
pub mod models;
pub mod motion;
pub mod scene;
mod simd;
pub mod skeleton;

pub use error::{Error, Result};
pub use skeleton::{JointLimits, Skeleton};
