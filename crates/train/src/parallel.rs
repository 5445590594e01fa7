//! Data-parallel training over several devices (`[train] devices`).
//!
//! Each iteration the global batch is split into contiguous shards, one per device. Every
//! device rolls out its shard with a copy of the model (`fork` of device 0's parameters, so all
//! copies hold the same weights), runs its own backward, and sends its gradients to device 0,
//! where they are summed: each shard's loss is already divided by the *global* batch size, so
//! the sum is the gradient of the whole batch. Device 0 clips and steps; the next iteration
//! forks the new weights again. The shards run in one thread each when every device is a
//! distinct one (several GPUs), and one after another when a device repeats (the CPU, where a
//! second "device" is the same cores and the backends' random generators are process-wide).
//!
//! burn 0.22.1 has collective operations (`burn::tensor::distributed::all_reduce`), but its
//! flex and libtorch backends leave them unimplemented (the default `unimplemented!()` of
//! `DistributedOps`; only the CubeCL backends implement them), and `burn-collective` stops at
//! 0.21. Hence the reduction here, through `GradientsParams::to_device` and burn's
//! `GradientsAccumulator`: a gather to device 0 and a parameter broadcast, the same bytes as a
//! ring all-reduce's for two devices.

use std::ops::Range;

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::Device;
use obvln_env::NavEnv;

/// A device beyond the first, with its own environments (the env holds per-episode state).
pub struct Replica {
    pub device: Device,
    pub env: NavEnv,
    pub aug_env: NavEnv,
}

/// `n` contiguous shards of `0..b` whose sizes differ by at most one (the first ones larger).
pub fn shard_ranges(b: usize, n: usize) -> Vec<Range<usize>> {
    let n = n.max(1);
    let (q, r) = (b / n, b % n);
    let mut start = 0;
    (0..n)
        .map(|k| {
            let len = q + usize::from(k < r);
            let range = start..start + len;
            start += len;
            range
        })
        .collect()
}

/// True when the shards may run at the same time: no device appears twice.
pub fn concurrent(devices: &[Device]) -> bool {
    devices
        .iter()
        .enumerate()
        .all(|(i, d)| devices[..i].iter().all(|e| e != d))
}

/// Adds a shard's gradients (on any device) to the running sum on `master`.
pub fn reduce_into<M: Module>(
    sum: &mut GradientsAccumulator<M>,
    module: &M,
    grads: GradientsParams,
    master: &Device,
) {
    sum.accumulate(module, grads.to_device(master, module));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_batch_in_order() {
        assert_eq!(shard_ranges(8, 1), vec![0..8]);
        assert_eq!(shard_ranges(8, 2), vec![0..4, 4..8]);
        assert_eq!(shard_ranges(7, 3), vec![0..3, 3..5, 5..7]);
        assert_eq!(shard_ranges(2, 2), vec![0..1, 1..2]);
    }

    #[test]
    fn a_repeated_device_runs_shards_in_turn() {
        let cpu = Device::flex();
        assert!(concurrent(std::slice::from_ref(&cpu)));
        assert!(!concurrent(&[cpu.clone(), cpu]));
    }
}
