//! One training step's loss and gradients with the batch split over several devices.
//!
//! The configured batch is the global batch: it is cut into one contiguous shard per device
//! (sizes differing by at most one), each device runs a copy of the network forked onto it on its
//! shard in its own thread, and the shard's loss is scaled by `shard / batch` before backward,
//! so that the gradients, moved to the first device and summed with Burn's
//! [`GradientsAccumulator`], are the gradient of the full batch's mean loss. This is what
//! `burn::train`'s multi-device strategy does with the optimiser on the main device
//! (`MultiDeviceOptim::OptimMainDevice`: fork per device, `GradientsParams::to_device`,
//! accumulate, one optimiser step), with the difference that burn-train gives every device a
//! batch of its own and sums unscaled gradients, where this keeps the config's batch and
//! learning rate meaning the same for any number of devices.
//!
//! Batch norm normalises each shard by its own statistics (as DDP without synchronised batch
//! norm); the running statistics are the average of the devices' updates (Burn's
//! `RunningState` folds per-thread updates by averaging, see
//! [`PoseNet::sync_running_stats`]).

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::Device;
use morefusion_model::input::{FlatSample, PoseBatch};
use morefusion_model::loss::{CONFIDENCE_LAMBDA, pose_loss};
use morefusion_model::network::PoseNet;

use crate::error::TrainError;
use crate::validation::batch_add;

/// Loss and gradients of one training step.
pub struct StepGradients {
    /// Mean loss over the batch.
    pub loss: f64,
    /// Mean ADD(-S) of the most confident point over the batch, metres.
    pub add: f64,
    /// Gradients of the batch's mean loss, on the first device.
    pub grads: GradientsParams,
}

/// How the shards of a batch are run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardRun {
    /// One thread per shard, concurrently (data-parallel training).
    Parallel,
    /// One after another on the calling thread (gradient accumulation; the reference the
    /// parallel run is tested against).
    Sequential,
}

/// Contiguous shard ranges of `batch` items over `parts` devices, sizes differing by at most one.
pub fn shard_ranges(batch: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let (base, extra) = (batch / parts, batch % parts);
    let mut start = 0;
    (0..parts)
        .map(|k| {
            let len = base + usize::from(k < extra);
            let r = start..start + len;
            start += len;
            r
        })
        .collect()
}

/// The loss and gradients of `net` (on `devices[0]`, an autodiff device) over `items`, one shard
/// per autodiff device in `devices`. `dropout_seed` seeds each device's generator (shard `k`
/// with `dropout_seed + k`) before its forward pass.
#[allow(clippy::too_many_arguments)]
pub fn step_gradients(
    net: &PoseNet,
    items: &[FlatSample],
    crop: usize,
    grid: usize,
    symmetric: bool,
    devices: &[Device],
    dropout_seed: u64,
    run: ShardRun,
) -> Result<StepGradients, TrainError> {
    let main = devices.first().ok_or(TrainError::NoDevice)?;
    if items.len() < devices.len() {
        return Err(TrainError::TooManyDevices {
            devices: devices.len(),
            batch: items.len(),
        });
    }
    let total = items.len() as f64;
    // Each shard's loss, ADD and gradients weighted by its share of the batch.
    let shard = |k: usize, range: std::ops::Range<usize>| -> Result<StepGradients, TrainError> {
        let device = &devices[k];
        let local = if k == 0 {
            net.clone()
        } else {
            net.clone().fork(device)
        };
        device.seed(dropout_seed.wrapping_add(k as u64));
        let part = &items[range];
        let batch = PoseBatch::stack(part, crop, grid, device)?;
        let out = local.forward(&batch);
        let loss = pose_loss(&out, &batch, symmetric, CONFIDENCE_LAMBDA);
        let value: f32 = loss.clone().into_scalar();
        let weight = part.len() as f64 / total;
        let grads = GradientsParams::from_grads(loss.mul_scalar(weight).backward(), &local);
        let grads = if k == 0 {
            grads
        } else {
            grads.to_device(main, &local)
        };
        Ok(StepGradients {
            loss: f64::from(value) * weight,
            add: batch_add(&out, &batch, part) * weight,
            grads,
        })
    };
    let ranges = shard_ranges(items.len(), devices.len());
    let results: Vec<Result<StepGradients, TrainError>> = match run {
        ShardRun::Sequential => ranges
            .into_iter()
            .enumerate()
            .map(|(k, r)| shard(k, r))
            .collect(),
        ShardRun::Parallel => std::thread::scope(|scope| {
            let handles: Vec<_> = ranges
                .into_iter()
                .enumerate()
                .map(|(k, r)| {
                    let shard = &shard;
                    scope.spawn(move || shard(k, r))
                })
                .collect();
            handles
                .into_iter()
                .enumerate()
                .map(|(k, h)| {
                    h.join()
                        .unwrap_or(Err(TrainError::DeviceThreadPanicked { device: k }))
                })
                .collect()
        }),
    };
    let mut accumulator = GradientsAccumulator::new();
    let (mut loss, mut add) = (0.0, 0.0);
    for r in results {
        let r = r?;
        loss += r.loss;
        add += r.add;
        accumulator.accumulate(net, r.grads);
    }
    Ok(StepGradients {
        loss,
        add,
        grads: accumulator.grads(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use morefusion_model::input::synthetic_samples;
    use morefusion_model::network::NetworkConfig;
    use morefusion_model::params::named_gradients;

    #[test]
    fn shards_cover_the_batch_evenly() {
        assert_eq!(shard_ranges(5, 2), vec![0..3, 3..5]);
        assert_eq!(shard_ranges(16, 4), vec![0..4, 4..8, 8..12, 12..16]);
        assert_eq!(shard_ranges(3, 3), vec![0..1, 1..2, 2..3]);
    }

    /// Every gradient of `other` equals that of `reference` within `rel` of the reference
    /// tensor's largest magnitude; more than 10 tensors have gradients.
    fn assert_same_gradients(
        net: &PoseNet,
        reference: &GradientsParams,
        other: &GradientsParams,
        rel: f32,
    ) {
        let (a, b) = (named_gradients(net, reference), named_gradients(net, other));
        assert_eq!(a.len(), b.len());
        assert!(a.len() > 10, "gradients for {} tensors", a.len());
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            let scale = x.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
            for (u, v) in x.iter().zip(y) {
                assert!((u - v).abs() <= rel * scale, "{name}: {u} vs {v}");
            }
        }
    }

    #[test]
    fn parallel_shards_give_the_sequential_accumulation() {
        // Two "devices" (both flex: CI has no GPU) run their shards in two threads; the result
        // must be the gradient accumulated over the same shards one after the other. The PSP
        // dropout draws from the device's generator, which the two threads share here, so the
        // network is used without dropout (each shard seeded alike in both runs otherwise).
        let device = Device::flex().autodiff();
        let cfg = NetworkConfig::tiny();
        device.seed(3);
        let net = cfg.init(&device).without_dropout();
        let items = synthetic_samples(5, 64, 40, 32, 30, 11);
        let devices = [device.clone(), device.clone()];
        let run = |r| step_gradients(&net, &items, 64, 32, false, &devices, 9, r).unwrap();
        let seq = run(ShardRun::Sequential);
        let par = run(ShardRun::Parallel);
        assert!((seq.loss - par.loss).abs() < 1e-6 * seq.loss.abs().max(1.0));
        assert!((seq.add - par.add).abs() < 1e-9);
        assert_same_gradients(&net, &seq.grads, &par.grads, 1e-4);
    }

    #[test]
    fn two_shards_give_the_gradient_of_the_size_weighted_loss() {
        // Computed independently of the shard weighting and the accumulator: one graph with
        // both shards' mean losses weighted 3/5 and 2/5 (batch norm normalises per shard, so
        // this, not the unsharded batch, is what a two-device step must equal), and symmetric
        // classes on ADD-S.
        let device = Device::flex().autodiff();
        device.seed(6);
        let net = NetworkConfig::tiny().init(&device).without_dropout();
        let mut items = synthetic_samples(5, 64, 40, 32, 30, 14);
        items[1].symmetric = 1.0;
        items[4].symmetric = 1.0;
        let devices = [device.clone(), device.clone()];
        let step = step_gradients(
            &net,
            &items,
            64,
            32,
            true,
            &devices,
            0,
            ShardRun::Sequential,
        )
        .unwrap();
        let a = PoseBatch::stack(&items[..3], 64, 32, &device).unwrap();
        let b = PoseBatch::stack(&items[3..], 64, 32, &device).unwrap();
        let (out_a, out_b) = (net.forward(&a), net.forward(&b));
        let la = pose_loss(&out_a, &a, true, CONFIDENCE_LAMBDA);
        let lb = pose_loss(&out_b, &b, true, CONFIDENCE_LAMBDA);
        // The reported ADD of the most confident point: the shards' means weighted the same way.
        let add =
            0.6 * batch_add(&out_a, &a, &items[..3]) + 0.4 * batch_add(&out_b, &b, &items[3..]);
        assert!(add > 0.0);
        assert!(
            (step.add - add).abs() < 1e-6 * add,
            "ADD {} vs {add}",
            step.add
        );
        let total = la.mul_scalar(0.6) + lb.mul_scalar(0.4);
        let value: f32 = total.clone().into_scalar();
        let grads = GradientsParams::from_grads(total.backward(), &net);
        assert!(
            (step.loss - f64::from(value)).abs() < 1e-5 * f64::from(value).abs().max(1e-3),
            "{} vs {value}",
            step.loss
        );
        assert_same_gradients(&net, &grads, &step.grads, 1e-4);
    }

    #[test]
    fn running_statistics_of_the_device_threads_are_folded() {
        // The batch-norm updates happen on the devices' threads; `sync_running_stats` must fold
        // them into the statistics a saved checkpoint holds (no optimiser step here, so only
        // the statistics can change what the saved network computes).
        let device = Device::flex().autodiff();
        device.seed(5);
        let net = NetworkConfig::tiny().init(&device).without_dropout();
        let items = synthetic_samples(4, 64, 40, 32, 30, 13);
        let dir = tempfile::tempdir().unwrap();
        let saved_eval = |net: &PoseNet, name: &str| {
            let path = dir.path().join(name);
            net.save(&path).unwrap();
            let loaded = NetworkConfig::tiny()
                .init(&Device::flex())
                .load(&path)
                .unwrap();
            let batch = PoseBatch::stack(&items, 64, 32, &Device::flex()).unwrap();
            let out = loaded.forward(&batch).confidence;
            out.into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap()
        };
        let before = saved_eval(&net, "before.bpk");
        let devices = [device.clone(), device];
        step_gradients(&net, &items, 64, 32, false, &devices, 1, ShardRun::Parallel).unwrap();
        net.sync_running_stats();
        let after = saved_eval(&net, "after.bpk");
        let change = before
            .iter()
            .zip(&after)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(
            change > 1e-4,
            "saved network unchanged ({change}): statistics not folded"
        );
    }

    #[test]
    fn one_device_is_the_whole_batch() {
        // With one device the step is the plain full-batch loss and gradient.
        let device = Device::flex().autodiff();
        device.seed(4);
        let net = NetworkConfig::tiny().init(&device).without_dropout();
        let items = synthetic_samples(3, 64, 40, 32, 30, 12);
        let step = step_gradients(
            &net,
            &items,
            64,
            32,
            true,
            std::slice::from_ref(&device),
            0,
            ShardRun::Parallel,
        )
        .unwrap();
        let batch = PoseBatch::stack(&items, 64, 32, &device).unwrap();
        let out = net.forward(&batch);
        let loss: f32 = pose_loss(&out, &batch, true, CONFIDENCE_LAMBDA).into_scalar();
        assert!((step.loss - f64::from(loss)).abs() < 1e-5 * f64::from(loss).abs().max(1.0));
    }

    #[test]
    fn a_batch_smaller_than_the_devices_is_refused_and_one_per_device_runs() {
        let device = Device::flex().autodiff();
        let net = NetworkConfig::tiny().init(&device);
        let items = synthetic_samples(1, 64, 40, 32, 30, 1);
        let devices = [device.clone(), device];
        let err = step_gradients(&net, &items, 64, 32, false, &devices, 0, ShardRun::Parallel)
            .err()
            .unwrap();
        assert!(
            matches!(
                err,
                TrainError::TooManyDevices {
                    devices: 2,
                    batch: 1
                }
            ),
            "{err}"
        );
        // As many samples as devices is the smallest batch accepted: one sample per shard.
        let items = synthetic_samples(2, 64, 40, 32, 30, 1);
        let step =
            step_gradients(&net, &items, 64, 32, false, &devices, 0, ShardRun::Parallel).unwrap();
        assert!(step.loss.is_finite() && step.add.is_finite());
    }

    /// `--devices 2` on two wgpu devices (in CI: two devices of Mesa's software Vulkan adapter,
    /// the default one and the CPU-type one, which are separate Burn devices with their own
    /// queues): the shards' gradients, moved to the first device and accumulated there, equal
    /// the same shards accumulated on flex within 2e-3 of each tensor's largest magnitude.
    #[cfg(feature = "wgpu")]
    #[test]
    fn two_wgpu_devices_give_the_accumulated_gradient() {
        let Some(first) = morefusion_test_support::wgpu_device() else {
            return;
        };
        let second = Device::wgpu(burn::tensor::DeviceKind::Cpu);
        if let Err(e) =
            morefusion_model::device::probe(morefusion_model::device::DeviceChoice::Wgpu, &second)
        {
            assert!(
                std::env::var("CI").as_deref() != Ok("true"),
                "CI=true: no second wgpu device (the CPU adapter): {e}"
            );
            eprintln!("skipped: no CPU-type wgpu adapter for a second device: {e}");
            return;
        }
        assert_ne!(first, second, "two handles of one device");
        let flex = Device::flex().autodiff();
        flex.seed(8);
        let net = NetworkConfig::tiny().init(&flex).without_dropout();
        // Three samples of 32-pixel crops: shards of 2 and 1, ADD and ADD-S rows.
        let mut items = synthetic_samples(3, 32, 40, 32, 30, 15);
        items[2].symmetric = 1.0;
        let on_flex = step_gradients(
            &net,
            &items,
            32,
            32,
            true,
            &[flex.clone(), flex.clone()],
            0,
            ShardRun::Sequential,
        )
        .unwrap();
        let gpus = [first.autodiff(), second.autodiff()];
        // The network lives on the first device, as in training.
        let on_first = net.clone().fork(&gpus[0]);
        let on_gpus = step_gradients(
            &on_first,
            &items,
            32,
            32,
            true,
            &gpus,
            0,
            ShardRun::Parallel,
        )
        .unwrap();
        assert!(
            (on_flex.loss - on_gpus.loss).abs() < 2e-3 * on_flex.loss.abs().max(1e-3),
            "loss {} on flex, {} on two wgpu devices",
            on_flex.loss,
            on_gpus.loss
        );
        let grads = on_gpus.grads.to_device(&flex, &net);
        assert_same_gradients(&net, &on_flex.grads, &grads, 2e-3);
    }
}
