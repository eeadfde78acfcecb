//! The one error type of the core. The Python layer maps each kind to one exception class.

use std::fmt;

/// What went wrong, by whose fault.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The caller's input is wrong (shape, value, index). Maps to `manipret.InputError`.
    Input(String),
    /// A scene or mesh is unusable. Maps to `manipret.SceneError`.
    Scene(String),
    /// A model file or its parameters are inconsistent. Maps to `manipret.ModelError`.
    Model(String),
    /// A computation could not be carried out (non-finite state, no convergence where it is
    /// required). Maps to `manipret.ManipretError`.
    Compute(String),
}

impl Error {
    pub fn input(msg: impl Into<String>) -> Self {
        Error::Input(msg.into())
    }
    pub fn scene(msg: impl Into<String>) -> Self {
        Error::Scene(msg.into())
    }
    pub fn model(msg: impl Into<String>) -> Self {
        Error::Model(msg.into())
    }
    pub fn compute(msg: impl Into<String>) -> Self {
        Error::Compute(msg.into())
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Input(m) | Error::Scene(m) | Error::Model(m) | Error::Compute(m) => {
                f.write_str(m)
            }
        }
    }
}

impl std::error::Error for Error {}

pub type Result<T> = std::result::Result<T, Error>;
