//! The GPU backends against flex, on tiny shapes: wgpu (CI runs these on Mesa's software
//! Vulkan, lavapipe) and CUDA where a driver is present (`tools/gpu_check.sh`): the custom
//! operations with their gradients, and forward, backward and one Adam step of the tiny
//! MoreFusion and DenseFusion* networks.
//!
//! Tolerance: every compared tensor within `REL` of its own largest magnitude on flex (plus
//! `ABS`): both backends compute in f32, wgpu's reductions and matrix
//! products sum in another order. After the Adam step, whose first update is `lr * g / (|g| + eps)` (about the sign of
//! the gradient), the weights are compared where the gradient is above a hundredth of its
//! tensor's largest (a gradient near zero, such as a bias before batch norm, has a sign that
//! is rounding noise on either backend).

#![cfg(any(feature = "wgpu", feature = "cuda"))]

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use morefusion_test_support::gpu_devices;

/// The tests of this file take turns on the GPU. Run side by side on one wgpu device of wgpu's
/// GL fallback (llvmpipe through EGL, where no Vulkan driver is installed), the 7x7/2
/// convolution's input gradient once came back wrong in one of 36 rounds (an entry -4.06
/// against flex's 4.91) while every rerun alone was right: a fault of concurrent submission,
/// which these kernel checks do not set out to test and which must not make them flaky.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn gpu_turn() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}
use morefusion_model::input::{PoseBatch, synthetic_samples};
use morefusion_model::loss::{CONFIDENCE_LAMBDA, pose_distance, pose_loss};
use morefusion_model::network::NetworkConfig;
use morefusion_model::occupancy_voxelize::occupancy_voxelize;
use morefusion_model::params::{named_gradients, named_values};
use morefusion_model::sparse_conv::{average_voxelize_sparse, sparse_conv3d};
use morefusion_model::trilinear::trilinear_sample;
use morefusion_model::voxelize::average_voxelize;

/// Relative tolerance (of the tensor's largest magnitude on flex).
const REL: f32 = 1e-4;
/// Absolute floor of the tolerance.
const ABS: f32 = 1e-7;
/// Adam step of the network comparison.
const LR: f64 = 1e-3;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

/// `got` (the GPU) equals `want` (flex) within [`REL`] of `want`'s largest magnitude + [`ABS`].
fn assert_close(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    let tol = REL * scale + ABS;
    let (k, worst) = got
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .enumerate()
        .fold((0, 0f32), |m, (k, d)| if d > m.1 { (k, d) } else { m });
    assert!(
        worst <= tol && got.iter().all(|v| v.is_finite()),
        "{what}: entry {k} differs by {worst} (tolerance {tol}): GPU {} vs flex {}",
        got[k],
        want[k]
    );
}

/// A seeded random tensor with the same values on both devices.
fn same_random<const D: usize>(shape: [usize; D], lo: f64, hi: f64, seed: u64) -> TensorData {
    let flex = Device::flex();
    flex.seed(seed);
    Tensor::<D>::random(shape, Distribution::Uniform(lo, hi), &flex).into_data()
}

/// The operation `f` of `inputs` on flex and on the GPU (autodiff), with the gradient of
/// `sum(f * r)` for a fixed random `r`: output and every input gradient compared.
fn check_op<const D: usize, const N: usize>(
    name: &str,
    inputs: [TensorData; N],
    f: impl Fn(&[Tensor<D>; N]) -> Tensor<D>,
    with_grad: [bool; N],
    gpu: &Device,
) {
    let run = |device: &Device| {
        let xs: [Tensor<D>; N] = std::array::from_fn(|i| {
            let t = Tensor::<D>::from_data(inputs[i].clone(), device);
            if with_grad[i] { t.require_grad() } else { t }
        });
        let y = f(&xs);
        let r = Tensor::<D>::from_data(same_random(y.dims(), -1.0, 1.0, 99), device);
        let g = (y.clone() * r).sum().backward();
        let grads: Vec<Vec<f32>> = (0..N)
            .filter(|&i| with_grad[i])
            .map(|i| values(xs[i].grad(&g).expect("gradient")))
            .collect();
        (values(y), grads)
    };
    let (y_flex, g_flex) = run(&Device::flex().autodiff());
    let (y_gpu, g_gpu) = run(&gpu.clone().autodiff());
    assert!(
        y_flex.iter().any(|v| *v != 0.0),
        "{name}: all-zero output, nothing compared"
    );
    assert_close(&format!("{name} output"), &y_gpu, &y_flex);
    for (k, (a, b)) in g_gpu.iter().zip(&g_flex).enumerate() {
        assert!(b.iter().any(|v| *v != 0.0), "{name}: gradient {k} all zero");
        assert_close(&format!("{name} gradient {k}"), a, b);
    }
}

#[test]
fn custom_ops_on_the_gpu_equal_flex_with_gradients() {
    let _turn = gpu_turn();
    for (choice, gpu) in gpu_devices() {
        eprintln!("custom ops on {}", choice.name());
        custom_ops(&gpu);
    }
}

fn custom_ops(gpu: &Device) {
    let dim = 8;
    // Points in voxel coordinates, some outside the grid (dropped by the voxelisations).
    let vox = same_random([2, 40, 3], -1.0, dim as f64 + 0.5, 1);
    let feats = same_random([2, 40, 5], -1.0, 1.0, 2);
    check_op(
        "average_voxelize",
        [feats.clone(), vox.clone()],
        |[f, v]| average_voxelize(f.clone(), v.clone(), dim).reshape([2, 5, 512]),
        [true, false],
        gpu,
    );
    check_op(
        "trilinear_sample",
        [same_random([2, 5, 512], -1.0, 1.0, 3), vox.clone()],
        |[g, v]| trilinear_sample(g.clone().reshape([2, 5, dim, dim, dim]), v.clone()),
        [true, true],
        gpu,
    );
    check_op(
        "occupancy_voxelize",
        [vox.clone()],
        |[v]| occupancy_voxelize(v.clone(), dim, 2.0).reshape([2, 512, 1]),
        [true],
        gpu,
    );
    check_op(
        "sparse voxels + sparse_conv3d",
        [feats, vox, same_random([4, 5, 64], -0.5, 0.5, 4)],
        |[f, v, w]| {
            let sparse = average_voxelize_sparse(f.clone(), v.clone(), dim);
            sparse_conv3d(&sparse, w.clone().reshape([4, 5, 4, 4, 4]), 2, 1).reshape([2, 4, 64])
        },
        [true, false, true],
        gpu,
    );
    // The 3D convolutions of the occupancy branch at its full 32^3 grid (where Burn 0.22.1's
    // own weight gradient on wgpu is wrong, so `conv::conv3d` takes the per-tap GEMM there):
    // k3 padding 1, and k3 dilation 2 padding 2.
    for (c_in, pad, dil) in [(1, 1, 1), (4, 2, 2)] {
        let n = 32 * 32 * 32;
        check_op(
            &format!("conv3d {c_in} -> 4 channels at 32^3, dilation {dil}"),
            [
                same_random([3, c_in, n], 0.0, 1.0, 10),
                same_random([4, c_in, 27], -0.5, 0.5, 11),
            ],
            |[x, w]| {
                morefusion_model::conv::conv3d(
                    x.clone().reshape([3, c_in, 32, 32, 32]),
                    w.clone().reshape([4, c_in, 3, 3, 3]),
                    None,
                    burn::tensor::ops::ConvOptions::new([1; 3], [pad; 3], [dil; 3], 1),
                )
                .reshape([3, 4, n])
            },
            [true, true],
            gpu,
        );
    }
    // The pose distance: ADD rows and ADD-S rows (nearest model point by the k-d tree).
    check_op(
        "pose_distance (ADD and ADD-S rows)",
        [
            same_random([3, 6, 9], -1.0, 1.0, 6),
            same_random([3, 6, 3], -0.1, 0.1, 7),
            same_random([3, 4, 1], -1.0, 1.0, 5),
            same_random([3, 3, 1], -0.1, 0.1, 8),
            same_random([3, 25, 3], -0.05, 0.05, 9),
        ],
        |[r, t, q, tt, m]| {
            let q: Tensor<2> = q.clone().reshape([3, 4]);
            let q = q.clone() / q.powf_scalar(2.0).sum_dim(1).sqrt();
            pose_distance(
                r.clone().reshape([3, 6, 3, 3]),
                t.clone(),
                q,
                tt.clone().reshape([3, 3]),
                m.clone(),
                &[false, true, true],
            )
            .reshape([3, 6, 1])
        },
        [true, true, false, false, false],
        gpu,
    );
}

/// Forward, loss, gradients and one Adam step of `cfg` on flex and on the GPU from the same
/// weights and batch (ADD-S rows included).
fn check_network(name: &str, cfg: NetworkConfig, gpu: &Device) {
    let flex = Device::flex().autodiff();
    let gpu = gpu.clone().autodiff();
    flex.seed(5);
    let net_flex = cfg.init(&flex).without_dropout();
    let net_gpu = net_flex.clone().fork(&gpu);
    // Two samples: one ADD row, one ADD-S row.
    let mut items = synthetic_samples(2, 32, 48, 32, 30, 21);
    items[1].symmetric = 1.0;
    let batch = |d: &Device| PoseBatch::stack(&items, 32, 32, d).unwrap();
    let (b_flex, b_gpu) = (batch(&flex), batch(&gpu));
    let (o_flex, o_gpu) = (net_flex.forward(&b_flex), net_gpu.forward(&b_gpu));
    assert_close(
        &format!("{name} rotation"),
        &values(o_gpu.rotation.clone()),
        &values(o_flex.rotation.clone()),
    );
    assert_close(
        &format!("{name} translation"),
        &values(o_gpu.translation.clone()),
        &values(o_flex.translation.clone()),
    );
    assert_close(
        &format!("{name} confidence"),
        &values(o_gpu.confidence.clone()),
        &values(o_flex.confidence.clone()),
    );
    let l_flex = pose_loss(&o_flex, &b_flex, true, CONFIDENCE_LAMBDA);
    let l_gpu = pose_loss(&o_gpu, &b_gpu, true, CONFIDENCE_LAMBDA);
    assert_close(
        &format!("{name} loss"),
        &values(l_gpu.clone()),
        &values(l_flex.clone()),
    );
    let g_flex = GradientsParams::from_grads(l_flex.backward(), &net_flex);
    let g_gpu = GradientsParams::from_grads(l_gpu.backward(), &net_gpu);
    let (gv_flex, gv_gpu) = (
        named_gradients(&net_flex, &g_flex),
        named_gradients(&net_gpu, &g_gpu),
    );
    assert!(gv_flex.len() > 10, "{name}: {} gradients", gv_flex.len());
    assert_eq!(gv_flex.len(), gv_gpu.len());
    for ((path, a), (_, b)) in gv_gpu.iter().zip(&gv_flex) {
        assert_close(&format!("{name} gradient of {path}"), a, b);
    }
    let stepped_flex = AdamConfig::new().init().step(LR, net_flex.clone(), g_flex);
    let stepped_gpu = AdamConfig::new().init().step(LR, net_gpu, g_gpu);
    let before = named_values(&net_flex);
    let (after_flex, after_gpu) = (named_values(&stepped_flex), named_values(&stepped_gpu));
    let grads: std::collections::HashMap<&str, &Vec<f32>> =
        gv_flex.iter().map(|(p, g)| (p.as_str(), g)).collect();
    let (mut compared, mut total) = (0usize, 0usize);
    for (((path, w0), (_, wf)), (_, wg)) in before.iter().zip(&after_flex).zip(&after_gpu) {
        let Some(g) = grads.get(path.as_str()) else {
            continue;
        };
        let big = g.iter().fold(0f32, |m, v| m.max(v.abs())) * 1e-2;
        total += g.len();
        for (k, gk) in g.iter().enumerate() {
            if gk.abs() <= big {
                continue;
            }
            compared += 1;
            assert!(
                (wf[k] - wg[k]).abs() <= 0.01 * LR as f32 + 1e-6 * w0[k].abs(),
                "{name} {path}[{k}] after one Adam step: GPU {} vs flex {}",
                wg[k],
                wf[k]
            );
        }
    }
    assert!(
        compared * 2 > total,
        "{name}: only {compared} of {total} weights compared after the step"
    );
}

#[test]
fn tiny_morefusion_on_the_gpu_equals_flex() {
    let _turn = gpu_turn();
    for (choice, gpu) in gpu_devices() {
        check_network(
            &format!("MoreFusion tiny on {}", choice.name()),
            NetworkConfig::tiny(),
            &gpu,
        );
    }
}

#[test]
fn tiny_densefusion_on_the_gpu_equals_flex() {
    let _turn = gpu_turn();
    for (choice, gpu) in gpu_devices() {
        let name = format!("DenseFusion* tiny on {}", choice.name());
        check_network(&name, NetworkConfig::tiny_densefusion(), &gpu);
    }
}

/// The 2D convolutions of the tiny ResNet stem and blocks through `conv::forward2d`'s path,
/// run 12 times each on the GPU against flex: a backend whose weight gradient is wrong only
/// some of the time (seen once in CI: one entry of the stem's `conv1.weight` gradient 0.0503
/// against 0.0473 in the DenseFusion* test, right in every rerun) fails here on some round.
#[test]
fn conv2d_weight_gradients_on_the_gpu_equal_flex_every_time() {
    let _turn = gpu_turn();
    use burn::tensor::ops::ConvOptions;
    use morefusion_model::conv::conv2d;
    for (choice, gpu) in gpu_devices() {
        // (batch, c_in, c_out, size, kernel, stride, padding): the stem 7x7/2 on the 32-pixel
        // crop, a 3x3 block conv, a 1x1 projection.
        for (b, ci, co, n, k, s, p) in [
            (3, 3, 8, 32, 7, 2, 3),
            (3, 8, 8, 8, 3, 1, 1),
            (3, 8, 16, 8, 1, 2, 0),
        ] {
            let x = same_random([b, ci, n, n], -1.0, 1.0, 11);
            let w = same_random([co, ci, k, k], -0.5, 0.5, 12);
            for round in 0..12 {
                check_op(
                    &format!(
                        "conv2d {ci}->{co} {k}x{k}/{s} at {n} on {}, round {round}",
                        choice.name()
                    ),
                    [x.clone(), w.clone()],
                    |[x, w]| {
                        conv2d(
                            x.clone(),
                            w.clone(),
                            None,
                            ConvOptions::new([s, s], [p, p], [1, 1], 1),
                        )
                    },
                    [true, true],
                    &gpu,
                );
            }
        }
    }
}
