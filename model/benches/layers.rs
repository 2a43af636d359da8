//! Forward + backward of the network's layers on flex, Burn's op against ours where the model
//! has its own (`model::conv`, `model::resize`), at the `cpu_small` network's sizes (batch 16,
//! crop 128, grid 32). These replace the one-off timing probes that were `model/examples/`:
//!
//! - `conv2d`: the ResNet's stride-2 3x3 convolutions and the 7x7 stem, `burn::module::conv2d`
//!   against `conv::conv2d` (the GEMM lowering the network uses);
//! - `conv3d`: the occupancy branch's 32^3 convolutions and the 3D CNN's stride-2 ones,
//!   `burn::module::conv3d` against `conv::conv3d_tap_gemm` (one GEMM per kernel tap);
//! - `resize`: the PSP head's bilinear 2x upsampling, `interpolate` against
//!   `resize::resize_bilinear`;
//! - `layers`: batch norm + ReLU, PReLU, dropout, log-softmax.
//!
//! `cargo bench -p morefusion-model --bench layers` (a group: `-- conv3d`).

use burn::nn::{BatchNormConfig, DropoutConfig, PReluConfig};
use burn::tensor::activation::{log_softmax, relu};
use burn::tensor::module::interpolate;
use burn::tensor::ops::{ConvOptions, InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Distribution, Tensor};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

/// Batch of every case: the training batch.
const BATCH: usize = 16;

/// Runs `f` on a fresh input of `dims` (with its gradient when `x_grad`) and back-propagates
/// the sum; returns a checksum of the gradients so that nothing is optimised away.
fn forward_backward<const D: usize>(
    dims: [usize; D],
    x_grad: bool,
    params: &[Tensor<D>],
    f: &dyn Fn(Tensor<D>) -> Tensor<D>,
    dev: &Device,
) -> f32 {
    let x = Tensor::<D>::random(dims, Distribution::Default, dev);
    let x = if x_grad { x.require_grad() } else { x };
    let g = f(x.clone()).sum().backward();
    let mut check = 0.0f32;
    if x_grad {
        check += x.grad(&g).unwrap().sum().into_scalar::<f32>();
    }
    for p in params {
        check += p.grad(&g).unwrap().sum().into_scalar::<f32>();
    }
    check
}

type Conv2d = fn(Tensor<4>, Tensor<4>, Option<Tensor<1>>, ConvOptions<2>) -> Tensor<4>;
type Conv3d = fn(Tensor<5>, Tensor<5>, Option<Tensor<1>>, ConvOptions<3>) -> Tensor<5>;

fn conv2d(c: &mut Criterion) {
    let dev = Device::flex().autodiff();
    let mut group = c.benchmark_group("conv2d");
    group.sample_size(10);
    // (c_in, c_out, side, kernel, stride): the stem on the crop, the stride-2 3x3 blocks.
    for (ci, co, side, k, s) in [
        (3, 16, 128, 7, 2),
        (16, 32, 32, 3, 2),
        (32, 64, 16, 3, 2),
        (64, 128, 8, 3, 2),
    ] {
        for (name, f) in [
            ("burn", burn::tensor::module::conv2d as Conv2d),
            ("gemm", morefusion_model::conv::conv2d as Conv2d),
        ] {
            let w = Tensor::<4>::random([co, ci, k, k], Distribution::Default, &dev).require_grad();
            let opts = ConvOptions::new([s, s], [k / 2, k / 2], [1, 1], 1);
            let id = BenchmarkId::new(name, format!("{ci}->{co} {side}^2 k{k} s{s}"));
            group.bench_function(id, |b| {
                b.iter(|| {
                    forward_backward(
                        [BATCH, ci, side, side],
                        true,
                        std::slice::from_ref(&w),
                        &|x| f(x, w.clone(), None, opts.clone()),
                        &dev,
                    )
                })
            });
        }
    }
    group.finish();
}

fn conv3d(c: &mut Criterion) {
    let dev = Device::flex().autodiff();
    let mut group = c.benchmark_group("conv3d");
    group.sample_size(10);
    // (name, c_in, c_out, side, kernel, stride, padding, dilation, input gradient): the
    // occupancy encoder (its first layer's input is data) and the 3D CNN.
    for (case, ci, co, side, k, s, p, d, x_grad) in [
        ("occupancy 1", 1, 8, 32, 3, 1, 1, 1, false),
        ("occupancy 2", 8, 16, 32, 3, 1, 2, 2, true),
        ("cnn 1", 16, 32, 32, 4, 2, 1, 1, true),
        ("cnn 2", 32, 64, 16, 4, 2, 1, 1, true),
    ] {
        for (name, f) in [
            ("burn", burn::tensor::module::conv3d as Conv3d),
            ("taps", morefusion_model::conv::conv3d_tap_gemm as Conv3d),
        ] {
            let w =
                Tensor::<5>::random([co, ci, k, k, k], Distribution::Default, &dev).require_grad();
            let opts = ConvOptions::new([s; 3], [p; 3], [d; 3], 1);
            group.bench_function(BenchmarkId::new(name, case), |b| {
                b.iter(|| {
                    forward_backward(
                        [BATCH, ci, side, side, side],
                        x_grad,
                        std::slice::from_ref(&w),
                        &|x| f(x, w.clone(), None, opts.clone()),
                        &dev,
                    )
                })
            });
        }
    }
    group.finish();
}

fn resize(c: &mut Criterion) {
    let dev = Device::flex().autodiff();
    let mut group = c.benchmark_group("resize");
    group.sample_size(10);
    let burns = |x: Tensor<4>, size: [usize; 2]| {
        interpolate(
            x,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(true)
                .with_output_size(size),
        )
    };
    // The PSP head's upsampling of the 1/2-resolution features (bottleneck 128, up 32).
    for (ch, side) in [(128, 32), (32, 64)] {
        let id = format!("{ch} channels {side}->{}", 2 * side);
        group.bench_function(BenchmarkId::new("interpolate", &id), |b| {
            b.iter(|| {
                forward_backward(
                    [BATCH, ch, side, side],
                    true,
                    &[],
                    &|x| burns(x, [2 * side, 2 * side]),
                    &dev,
                )
            })
        });
        group.bench_function(BenchmarkId::new("matrix", &id), |b| {
            b.iter(|| {
                forward_backward(
                    [BATCH, ch, side, side],
                    true,
                    &[],
                    &|x| morefusion_model::resize::resize_bilinear(x, [2 * side, 2 * side]),
                    &dev,
                )
            })
        });
    }
    group.finish();
}

fn layers(c: &mut Criterion) {
    let dev = Device::flex().autodiff();
    let mut group = c.benchmark_group("layers");
    group.sample_size(10);
    let dims = [BATCH, 32, 64, 64];
    let bn = BatchNormConfig::new(dims[1]).init(&dev);
    let prelu = PReluConfig::new().init(&dev);
    let dropout = DropoutConfig::new(0.15).init();
    let cases: [(&str, &dyn Fn(Tensor<4>) -> Tensor<4>); 4] = [
        ("batchnorm+relu", &|x| relu(bn.forward(x))),
        ("prelu", &|x| prelu.forward(x)),
        ("dropout", &|x| dropout.forward(x)),
        ("log_softmax", &|x| log_softmax(x, 1)),
    ];
    for (name, f) in cases {
        group.bench_function(name, |b| {
            b.iter(|| forward_backward(dims, true, &[], f, &dev))
        });
    }
    group.finish();
}

criterion_group!(benches, conv2d, conv3d, resize, layers);
criterion_main!(benches);
