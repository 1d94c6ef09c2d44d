//! SIGINT and SIGTERM stop a run cleanly. The handler only raises a flag; the run
//! checks it after each host interval (a fill step, an output interval of the
//! discharge), writes a checkpoint and returns [`Error::Interrupted`], which says how
//! to resume; the process exits with status 130. A second signal exits at once.
//!
//! The handler comes from the `ctrlc` crate (SIGINT and, with its `termination`
//! feature, SIGTERM; Ctrl-C and Ctrl-Break on Windows) rather than hand-written
//! `unsafe` signal code.

use crate::error::Error;
use std::sync::atomic::{AtomicBool, Ordering};

static RAISED: AtomicBool = AtomicBool::new(false);

/// Installs the handler, once per process (the `run` and `sweep` commands do).
pub fn install() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let installed = ctrlc::set_handler(|| {
            if RAISED.swap(true, Ordering::SeqCst) {
                eprintln!("ellipdem: interrupted again: exiting without a checkpoint");
                std::process::exit(130);
            }
            eprintln!(
                "ellipdem: interrupted: finishing the current interval and writing a checkpoint \
                 (interrupt again to quit at once)"
            );
        });
        if let Err(e) = installed {
            eprintln!(
                "ellipdem: no interrupt handler ({e}): Ctrl-C stops the run without a checkpoint"
            );
        }
    });
}

/// Whether a signal asked the run to stop.
pub fn raised() -> bool {
    RAISED.load(Ordering::SeqCst)
}

/// The error a run returns once it has written its checkpoint.
pub fn interrupted(time: f64, dir: &std::path::Path) -> Error {
    Error::Interrupted {
        time,
        dir: dir.display().to_string(),
    }
}
