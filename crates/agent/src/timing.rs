//! Where a rollout's time goes: the policies wrap their model calls in [`model`], which adds the
//! call's wall time to a per-thread clock; the training loop reads it with [`take_model_time`]
//! and counts the rest of the rollout as host work (env stepping, graph map, feature reads,
//! batching). The loop itself stays model-agnostic.

use std::cell::Cell;
use std::time::{Duration, Instant};

use burn::tensor::Device;

thread_local! {
    static MODEL_TIME: Cell<Duration> = const { Cell::new(Duration::ZERO) };
}

/// Runs one model call and adds its time to this thread's model clock. The device is synced
/// before the clock stops, so an asynchronous backend (CUDA) is charged here and not at the next
/// host read.
pub fn model<T>(device: &Device, call: impl FnOnce() -> T) -> T {
    let start = Instant::now();
    let out = call();
    // a failed sync surfaces at the next read of a result; the clock only measures
    let _ = device.sync();
    MODEL_TIME.with(|t| t.set(t.get() + start.elapsed()));
    out
}

/// The model time accumulated on this thread since the last call, and resets the clock.
pub fn take_model_time() -> Duration {
    MODEL_TIME.with(|t| t.replace(Duration::ZERO))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accumulates_and_resets() {
        let device = Device::flex();
        let _ = take_model_time();
        let v = model(&device, || {
            std::thread::sleep(Duration::from_millis(20));
            7
        });
        assert_eq!(v, 7);
        model(&device, || std::thread::sleep(Duration::from_millis(10)));
        let t = take_model_time();
        assert!(t >= Duration::from_millis(30), "{t:?}");
        assert_eq!(take_model_time(), Duration::ZERO);
    }
}
