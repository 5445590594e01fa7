//! Ctrl-C / SIGTERM during training: the handler only raises a flag; the loop finishes the
//! current iteration, writes a resumable checkpoint and stops with [`crate::TrainError::Interrupted`].

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

#[cfg(unix)]
extern "C" fn on_signal(_signum: i32) {
    // async-signal-safe: an atomic store only
    REQUESTED.store(true, Ordering::SeqCst);
}

#[cfg(unix)]
unsafe extern "C" {
    /// libc's `signal(2)` (libc is linked by std on every unix target).
    fn signal(signum: i32, handler: extern "C" fn(i32)) -> usize;
}

const SIGINT: i32 = 2;
const SIGTERM: i32 = 15;

/// Routes SIGINT and SIGTERM to the flag (the `train` binary calls this once at start).
pub fn install() {
    #[cfg(unix)]
    // SAFETY: `on_signal` is an `extern "C" fn(i32)` that only stores to an atomic, which is
    // async-signal-safe; replacing the default disposition of SIGINT/SIGTERM has no other effect.
    unsafe {
        signal(SIGINT, on_signal);
        signal(SIGTERM, on_signal);
    }
}

/// Whether a stop was requested.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// Raises the flag as a signal would (tests).
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}
