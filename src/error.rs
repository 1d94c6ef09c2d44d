//! One error type for the crate. Every variant says what went wrong in terms a user
//! can act on: config errors name the field, the value and the allowed range; an
//! unstable run names the step, the particle and the likely cause.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A scene or input field is invalid.
    Config {
        field: String,
        value: String,
        allowed: String,
    },
    /// Input that could not be read at all (malformed JSON, missing file).
    Input { context: String, message: String },
    /// The run went unstable.
    Unstable {
        step: u64,
        particle: u32,
        cause: String,
    },
    /// The GPU backend failed (no adapter, device loss, ...).
    Gpu(String),
    /// The scene needs more than the adapter's limits allow; `largest_particles` fits.
    /// Its own variant so that callers (the bench ladder) can tell "too large for this
    /// adapter" from a failure.
    GpuTooLarge {
        message: String,
        largest_particles: u64,
    },
    /// File system trouble.
    Io { path: String, message: String },
    /// SIGINT or SIGTERM stopped the run after a step, with a checkpoint written.
    Interrupted { time: f64, dir: String },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn config(
        field: impl Into<String>,
        value: impl fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Error::Config {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    pub fn io(path: impl AsRef<std::path::Path>, err: impl fmt::Display) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            message: err.to_string(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Config {
                field,
                value,
                allowed,
            } => {
                write!(f, "invalid `{field}` = {value}: allowed {allowed}")
            }
            Error::Input { context, message } => write!(f, "{context}: {message}"),
            Error::Unstable {
                step,
                particle,
                cause,
            } => {
                write!(
                    f,
                    "run unstable at step {step}, particle {particle}: {cause}"
                )
            }
            Error::Gpu(message) => write!(f, "GPU backend: {message}"),
            Error::GpuTooLarge { message, .. } => write!(f, "GPU backend: {message}"),
            Error::Io { path, message } => write!(f, "{path}: {message}"),
            Error::Interrupted { time, dir } => write!(
                f,
                "interrupted (SIGINT or SIGTERM) at t = {time:.4} s; a checkpoint is written: \
                 continue with `ellipdem run --resume {dir}`"
            ),
        }
    }
}

impl std::error::Error for Error {}
