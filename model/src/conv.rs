//! 2D and 3D convolutions whose weight gradient is one GEMM per kernel tap.
//!
//! Burn 0.22's default weight gradient (used by burn-flex) is itself a convolution: the input
//! with batch and channels swapped, convolved with the output gradient as a kernel the size of
//! the output. For the large, shallow kernels that gives (a 1x1 convolution over 32x32 pixels
//! becomes a 32x32 kernel with "batch" 2,560) burn-flex runs at 13-25 GFLOP/s, where a plain
//! matrix product runs at 80 (measured here: the 1x1 2,560 -> 1,024 layer of the PSP bottleneck,
//! batch 16 at 32x32: 10.6 s for the weight gradient against 1.05 s as a GEMM). That one path
//! was most of the paper network's training step.
//!
//! Here the weight gradient is written as what it is (eq. of the convolution's adjoint):
//!
//! `dW[o, i, k] = sum_{b, p} dY[b, o, p] * X_pad[b, i, p * stride + k * dilation]`
//!
//! one batched `[c_out, pixels] x [pixels, c_in]` matrix product per kernel tap `k` (summed
//! over the batch), on the strided slice of the padded input. The input gradient keeps Burn's transposed
//! convolution (already near forward speed on flex), the forward is Burn's own kernel.
//!
//! The custom backward is registered through Burn's backend extension (`#[backend_extension]`)
//! under autodiff for flex, burn-ndarray and the cubecl GPU backends (wgpu, cuda), where it also routes
//! around Burn 0.22.1's wrong 3D convolution weight gradient (see [`conv3d`]); without autodiff
//! [`conv2d`] and [`conv3d`] are exactly Burn's `conv2d` / `conv3d`.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::conv::{Conv2d, Conv3d};
use burn::nn::{PaddingConfig2d, PaddingConfig3d};
use burn::tensor::ops::{ConvOptions, PadMode};
use burn::tensor::{Device, Shape, Slice, Tensor};

/// Fewest input channels for which the GEMM weight gradient is used: below it each tap's
/// product is too thin (the RGB stem, 3 channels 7x7 stride 2, measured 0.69 s against Burn's
/// 0.47 s for batch 16 at 256x256), and Burn's path is kept.
const GEMM_MIN_C_IN: usize = 8;

pub use extension::GemmGradConv;

/// The backend extension in a module of its own: `allow(deprecated)` covers what
/// `#[backend_extension]` generates for burn-ndarray, whose backend type Burn deprecates (flex
/// replaces it); it is registered only for `--device ndarray`, the comparison backend.
#[allow(deprecated)]
mod extension {
    use super::*;

    /// The convolutions with a GEMM weight gradient, as a Burn backend extension (flex; and the
    /// cubecl GPU backends, where Burn 0.22.1's own 3D weight gradient is wrong, see [`conv3d`]).
    #[backend_extension(
        Autodiff,
        Flex,
        NdArray: cfg(feature = "ndarray"),
        Cube: cfg(any(feature = "wgpu", feature = "cuda"))
    )]
    pub trait GemmGradConv: Backend {
        /// 2D convolution without bias: `x` `[batch, c_in, h, w]`, `weight` `[c_out, c_in, kh, kw]`
        /// -> `[batch, c_out, h_out, w_out]`.
        fn conv2d_gemm_grad(
            x: FloatTensor<Self>,
            weight: FloatTensor<Self>,
            options: ConvOptions<2>,
        ) -> FloatTensor<Self>;

        /// 3D convolution without bias: `x` `[batch, c_in, d, h, w]`, `weight`
        /// `[c_out, c_in, kd, kh, kw]` -> `[batch, c_out, d_out, h_out, w_out]`.
        fn conv3d_gemm_grad(
            x: FloatTensor<Self>,
            weight: FloatTensor<Self>,
            options: ConvOptions<3>,
        ) -> FloatTensor<Self>;
    }

    /// On every registered backend the extension's ops without autodiff are Burn's own
    /// convolution forward; the GEMM weight gradient is the autodiff side's.
    macro_rules! forward_is_burns {
        ($($(#[$attr:meta])* $backend:ty;)+) => {$(
            $(#[$attr])*
            impl GemmGradConv for $backend {
                fn conv2d_gemm_grad(
                    x: FloatTensor<Self>,
                    weight: FloatTensor<Self>,
                    options: ConvOptions<2>,
                ) -> FloatTensor<Self> {
                    Rank::forward::<Self>(x, weight, options)
                }

                fn conv3d_gemm_grad(
                    x: FloatTensor<Self>,
                    weight: FloatTensor<Self>,
                    options: ConvOptions<3>,
                ) -> FloatTensor<Self> {
                    Rank::forward::<Self>(x, weight, options)
                }
            }
        )+};
    }

    forward_is_burns! {
        Flex;
        /// burn-ndarray (`--device ndarray`) takes the per-tap 3D weight gradient as the GPUs
        /// do ([`conv3d`] routes every backend but flex there) and Burn's own 2D one.
        #[cfg(feature = "ndarray")]
        burn::backend::NdArray;
        #[cfg(any(feature = "wgpu", feature = "cuda"))]
        burn::backend::Cube;
    }
}

/// The Burn convolution ops of one spatial rank `N` (2 or 3).
struct Rank;

trait ConvOps<const N: usize> {
    /// Burn's convolution without bias.
    fn forward<B: Backend>(
        x: FloatTensor<B>,
        weight: FloatTensor<B>,
        options: ConvOptions<N>,
    ) -> FloatTensor<B>;
    /// Burn's input gradient (a transposed convolution).
    fn x_backward<B: Backend>(
        x: FloatTensor<B>,
        weight: FloatTensor<B>,
        grad: FloatTensor<B>,
        options: ConvOptions<N>,
    ) -> FloatTensor<B>;
}

impl ConvOps<2> for Rank {
    fn forward<B: Backend>(
        x: FloatTensor<B>,
        weight: FloatTensor<B>,
        options: ConvOptions<2>,
    ) -> FloatTensor<B> {
        B::conv2d(x, weight, None, options)
    }
    fn x_backward<B: Backend>(
        x: FloatTensor<B>,
        weight: FloatTensor<B>,
        grad: FloatTensor<B>,
        options: ConvOptions<2>,
    ) -> FloatTensor<B> {
        B::conv2d_x_backward(x, weight, grad, options)
    }
}

impl ConvOps<3> for Rank {
    fn forward<B: Backend>(
        x: FloatTensor<B>,
        weight: FloatTensor<B>,
        options: ConvOptions<3>,
    ) -> FloatTensor<B> {
        B::conv3d(x, weight, None, options)
    }
    fn x_backward<B: Backend>(
        x: FloatTensor<B>,
        weight: FloatTensor<B>,
        grad: FloatTensor<B>,
        options: ConvOptions<3>,
    ) -> FloatTensor<B> {
        B::conv3d_x_backward(x, weight, grad, options)
    }
}

/// Backward of the `N`-d convolution: Burn's input gradient, [`weight_grad_gemm`] for the
/// weight.
#[derive(Debug)]
struct ConvGemmBackward<const N: usize>;

impl<B: Backend, const N: usize> Backward<B, 2> for ConvGemmBackward<N>
where
    Rank: ConvOps<N>,
{
    type State = (FloatTensor<B>, FloatTensor<B>, ConvOptions<N>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, weight, options) = ops.state;
        if let Some(node) = node_x {
            let gx =
                Rank::x_backward::<B>(x.clone(), weight.clone(), grad.clone(), options.clone());
            grads.register::<B>(node.id, gx);
        }
        if let Some(node) = node_w {
            let gw = weight_grad_gemm::<B, N>(x, grad, weight.shape(), &options);
            grads.register::<B>(node.id, gw);
        }
    }
}

/// The convolution on autodiff with [`ConvGemmBackward`] registered.
fn autodiff_conv<B: Backend, C: CheckpointStrategy, const N: usize>(
    x: FloatTensor<Autodiff<B, C>>,
    weight: FloatTensor<Autodiff<B, C>>,
    options: ConvOptions<N>,
) -> FloatTensor<Autodiff<B, C>>
where
    Rank: ConvOps<N>,
{
    match ConvGemmBackward::<N>
        .prepare::<C>([x.node(), weight.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let (x, w) = (x.into_primitive(), weight.into_primitive());
            let y = Rank::forward::<B>(x.clone(), w.clone(), options.clone());
            prep.finish((x, w, options), y)
        }
        OpsKind::UnTracked(prep) => prep.finish(Rank::forward::<B>(
            x.into_primitive(),
            weight.into_primitive(),
            options,
        )),
    }
}

impl<B: Backend, C: CheckpointStrategy> GemmGradConv for Autodiff<B, C> {
    fn conv2d_gemm_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        autodiff_conv::<B, C, 2>(x, weight, options)
    }

    fn conv3d_gemm_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<3>,
    ) -> FloatTensor<Self> {
        autodiff_conv::<B, C, 3>(x, weight, options)
    }
}

/// Weight gradient of an `N`-d convolution (groups 1) as one batched GEMM per kernel tap:
/// `x` `[batch, c_in, s_1..s_N]`, `grad` `[batch, c_out, o_1..o_N]` -> `weight_shape`
/// `[c_out, c_in, k_1..k_N]`.
///
/// At stride 1 no input patch is copied: in the padded input flattened per channel, the
/// window of tap `k` is contiguous if every output row is taken at the padded width (the
/// extra `k_N - 1` columns are multiplied by zeros padded onto `dY`), so each tap's matrix is
/// a strided view. At larger strides each tap's strided slice is copied once.
fn weight_grad_gemm<B: Backend, const N: usize>(
    x: FloatTensor<B>,
    grad: FloatTensor<B>,
    weight_shape: Shape,
    options: &ConvOptions<N>,
) -> FloatTensor<B> {
    let xs = x.shape();
    let gs = grad.shape();
    let (batch, c_in, c_out) = (xs[0], xs[1], gs[1]);
    let out: Vec<usize> = (0..N).map(|d| gs[2 + d]).collect();
    let kernel: Vec<usize> = (0..N).map(|d| weight_shape[2 + d]).collect();
    let padded: Vec<usize> = (0..N)
        .map(|d| xs[2 + d] + options.padding[d].0 + options.padding[d].1)
        .collect();
    let taps: usize = kernel.iter().product();
    let unit_stride = options.stride.iter().all(|&s| s == 1);
    let tap_index = |tap: usize| {
        let mut index = [0usize; N];
        let mut rest = tap;
        for d in (0..N).rev() {
            index[d] = rest % kernel[d];
            rest /= kernel[d];
        }
        index
    };
    // Pad the input; at stride 1 one more slab along the first spatial axis keeps the last
    // tap's window (which runs `k_N - 1` elements past the plane) inside the buffer.
    let overrun = unit_stride && kernel.iter().skip(1).any(|&k| k > 1);
    let mut pads = vec![(0, 0), (0, 0)];
    pads.extend(options.padding);
    if overrun {
        pads[2].1 += 1;
    }
    let x = if pads.iter().any(|&(a, b)| a + b > 0) {
        B::float_pad(x, &pads, PadMode::Constant(0.0))
    } else {
        x
    };

    let mut columns = Vec::with_capacity(taps);
    if unit_stride {
        // dY at the padded width of every inner axis, zeros beyond the output: [batch, c_out, P']
        let mut gpads = vec![(0, 0); N + 2];
        for d in 1..N {
            gpads[2 + d].1 = padded[d] - out[d];
        }
        let g = if gpads.iter().any(|&(_, b)| b > 0) {
            B::float_pad(grad, &gpads, PadMode::Constant(0.0))
        } else {
            grad
        };
        let rows: usize = out[0] * padded[1..].iter().product::<usize>();
        let g = B::float_reshape(g, Shape::new([batch, c_out, rows]));
        let plane: usize = x.shape()[2..].iter().product();
        let flat = B::float_reshape(x, Shape::new([batch, c_in, plane]));
        for tap in 0..taps {
            let index = tap_index(tap);
            let offset: usize = (0..N)
                .map(|d| index[d] * options.dilation[d] * padded[d + 1..].iter().product::<usize>())
                .sum();
            let window = B::float_slice(
                flat.clone(),
                &[
                    Slice::full(),
                    Slice::full(),
                    Slice::new(offset as isize, Some((offset + rows) as isize), 1),
                ],
            );
            columns.push(tap_product::<B>(g.clone(), window, c_out, c_in));
        }
    } else {
        let pixels: usize = out.iter().product();
        let g = B::float_reshape(grad, Shape::new([batch, c_out, pixels]));
        for tap in 0..taps {
            let index = tap_index(tap);
            let mut slices = vec![Slice::full(), Slice::full()];
            for d in 0..N {
                let start = index[d] * options.dilation[d];
                let end = start + (out[d] - 1) * options.stride[d] + 1;
                slices.push(Slice::new(
                    start as isize,
                    Some(end as isize),
                    options.stride[d] as isize,
                ));
            }
            let patch = B::float_slice(x.clone(), &slices);
            let patch = B::float_reshape(patch, Shape::new([batch, c_in, pixels]));
            columns.push(tap_product::<B>(g.clone(), patch, c_out, c_in));
        }
    }
    B::float_reshape(B::float_cat(columns, 2), weight_shape)
}

/// `sum_b dY_b X_b^T`: `g` `[batch, c_out, P]`, `patch` `[batch, c_in, P]` -> `[c_out, c_in, 1]`.
fn tap_product<B: Backend>(
    g: FloatTensor<B>,
    patch: FloatTensor<B>,
    c_out: usize,
    c_in: usize,
) -> FloatTensor<B> {
    let per_item = B::float_matmul(g, B::float_swap_dims(patch, 1, 2));
    B::float_reshape(B::float_sum_dim(per_item, 0), Shape::new([c_out, c_in, 1]))
}

/// Whether a convolution takes the GEMM weight gradient: flex under autodiff, groups 1 and at
/// least [`GEMM_MIN_C_IN`] input channels; otherwise Burn's convolution runs unchanged.
fn uses_gemm_grad(device: &Device, c_in: usize, groups: usize) -> bool {
    groups == 1
        && c_in >= GEMM_MIN_C_IN
        && device.is_autodiff()
        && device.clone().inner() == Device::flex()
}

/// `conv2d` as Burn's, with the GEMM weight gradient on flex under autodiff.
///
/// `x` `[batch, c_in, h, w]`, `weight` `[c_out, c_in / groups, kh, kw]`, `bias` `[c_out]`.
pub fn conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    options: ConvOptions<2>,
) -> Tensor<4> {
    if !uses_gemm_grad(&x.device(), x.dims()[1], options.groups) {
        return burn::tensor::module::conv2d(x, weight, bias, options);
    }
    let y = Tensor::<4>::from_dispatch(<Dispatch as GemmGradConv>::conv2d_gemm_grad(
        x.into_dispatch(),
        weight.into_dispatch(),
        options,
    ));
    match bias {
        Some(b) => y + b.reshape([1, -1, 1, 1]),
        None => y,
    }
}

/// `conv3d` as Burn's, with the GEMM weight gradient on flex under autodiff.
///
/// `x` `[batch, c_in, d, h, w]`, `weight` `[c_out, c_in / groups, kd, kh, kw]`, `bias` `[c_out]`.
pub fn conv3d(
    x: Tensor<5>,
    weight: Tensor<5>,
    bias: Option<Tensor<1>>,
    options: ConvOptions<3>,
) -> Tensor<5> {
    let device = x.device();
    if options.groups == 1 && device.is_autodiff() && device.clone().inner() != Device::flex() {
        // On the cubecl GPU backends every 3D convolution takes the per-tap GEMM weight
        // gradient: Burn 0.22.1's own is wrong there once the grid is large (wgpu on Mesa's
        // lavapipe, `examples/wgrad_check.rs`: for batch 3 at 24^3 and 32^3 its error is as
        // large as the gradient, 2.6e2 of 3.0e2; at 8^3 and 16^3 it is right), which
        // silently corrupted the occupancy branch's weight gradients; the per-tap products
        // are right there (2e-6 relative). Tested in `model/tests/gpu.rs`.
        return gemm_grad_conv3d(x, weight, bias, options);
    }
    if options.stride.iter().any(|&s| s > 1) {
        // Strided 3D convolutions keep Burn's backward on flex: its weight gradient beats one
        // GEMM per tap there (measured with the probe that is now the `conv3d` group of
        // `benches/layers.rs`, batch 16: the `cpu_small` conv3 occupancy part 16 -> 32, k4 s2
        // at 32^3, backward 0.32 s against 0.66 s; conv4 0.06 s against 0.14 s), where the 64
        // strided tap copies dominate.
        return burn::tensor::module::conv3d(x, weight, bias, options);
    }
    conv3d_tap_gemm(x, weight, bias, options)
}

/// [`conv3d`] with the one-GEMM-per-tap weight gradient at any stride (where
/// [`uses_gemm_grad`] allows it; `benches/layers.rs` (`conv3d`) compares it with Burn's).
pub fn conv3d_tap_gemm(
    x: Tensor<5>,
    weight: Tensor<5>,
    bias: Option<Tensor<1>>,
    options: ConvOptions<3>,
) -> Tensor<5> {
    if !uses_gemm_grad(&x.device(), x.dims()[1], options.groups) {
        return burn::tensor::module::conv3d(x, weight, bias, options);
    }
    gemm_grad_conv3d(x, weight, bias, options)
}

/// The 3D convolution through the backend extension, whatever the channels.
fn gemm_grad_conv3d(
    x: Tensor<5>,
    weight: Tensor<5>,
    bias: Option<Tensor<1>>,
    options: ConvOptions<3>,
) -> Tensor<5> {
    let y = Tensor::<5>::from_dispatch(<Dispatch as GemmGradConv>::conv3d_gemm_grad(
        x.into_dispatch(),
        weight.into_dispatch(),
        options,
    ));
    match bias {
        Some(b) => y + b.reshape([1, -1, 1, 1, 1]),
        None => y,
    }
}

/// [`Conv2d::forward`] through [`conv2d`]: `[batch, c_in, h, w]` -> `[batch, c_out, h', w']`.
/// `Same` padding goes to Burn's own forward.
pub fn forward2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let pads = match conv.padding {
        PaddingConfig2d::Valid => [(0, 0), (0, 0)],
        PaddingConfig2d::Explicit(top, left, bottom, right) => [(top, bottom), (left, right)],
        PaddingConfig2d::Same => return conv.forward(x),
    };
    let options = ConvOptions::new_with_padding(conv.stride, pads, conv.dilation, conv.groups);
    conv2d(
        x,
        conv.weight.val(),
        conv.bias.as_ref().map(|b| b.val()),
        options,
    )
}

/// [`Conv3d::forward`] through [`conv3d`]: `[batch, c_in, d, h, w]` -> `[batch, c_out, ...]`.
/// `Same` padding goes to Burn's own forward.
pub fn forward3d(conv: &Conv3d, x: Tensor<5>) -> Tensor<5> {
    let pads = match conv.padding {
        PaddingConfig3d::Valid => [0, 0, 0],
        PaddingConfig3d::Explicit(d, h, w) => [d, h, w],
        PaddingConfig3d::Same => return conv.forward(x),
    };
    let options = ConvOptions::new(conv.stride, pads, conv.dilation, conv.groups);
    conv3d(
        x,
        conv.weight.val(),
        conv.bias.as_ref().map(|b| b.val()),
        options,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, Tolerance};

    /// Output and the gradients of input, weight and bias, through `f`, for loss `sum(y * r)`.
    fn grads2d(
        f: fn(Tensor<4>, Tensor<4>, Option<Tensor<1>>, ConvOptions<2>) -> Tensor<4>,
        x: &Tensor<4>,
        w: &Tensor<4>,
        b: &Tensor<1>,
        r: &Tensor<4>,
        options: ConvOptions<2>,
    ) -> [burn::tensor::TensorData; 4] {
        let (x, w, b) = (
            x.clone().require_grad(),
            w.clone().require_grad(),
            b.clone().require_grad(),
        );
        let y = f(x.clone(), w.clone(), Some(b.clone()), options);
        let g = (y.clone() * r.clone()).sum().backward();
        [
            y.into_data(),
            x.grad(&g).unwrap().into_data(),
            w.grad(&g).unwrap().into_data(),
            b.grad(&g).unwrap().into_data(),
        ]
    }

    #[test]
    fn conv2d_gradients_match_burns() {
        let device = Device::flex().autodiff();
        // (c_in, c_out, size, kernel, stride, dilation, padding (begin, end), groups)
        let cases = [
            (8, 5, 9, 3, 1, 1, (1, 1), 1),
            (9, 6, 11, 3, 2, 1, (1, 1), 1),
            (8, 3, 12, 3, 1, 2, (2, 2), 1),
            (8, 4, 13, 7, 2, 1, (3, 3), 1),
            (10, 8, 7, 1, 1, 1, (0, 0), 1),
            (8, 4, 10, 3, 2, 1, (0, 1), 1),
            (8, 4, 10, 3, 1, 1, (2, 0), 1),
            (3, 4, 13, 7, 2, 1, (3, 3), 1),
            (8, 6, 8, 3, 1, 1, (1, 1), 2),
        ];
        for (ci, co, s, k, stride, dil, pad, groups) in cases {
            let x = Tensor::<4>::random([2, ci, s, s + 1], Distribution::Normal(0., 1.), &device);
            let w = Tensor::<4>::random(
                [co, ci / groups, k, k],
                Distribution::Normal(0., 1.),
                &device,
            );
            let b = Tensor::<1>::random([co], Distribution::Normal(0., 1.), &device);
            let options =
                ConvOptions::new_with_padding([stride, stride], [pad, pad], [dil, dil], groups);
            let y = burn::tensor::module::conv2d(x.clone(), w.clone(), None, options.clone());
            let r = Tensor::<4>::random(y.dims(), Distribution::Normal(0., 1.), &device);
            let ours = grads2d(conv2d, &x, &w, &b, &r, options.clone());
            let burns = grads2d(burn::tensor::module::conv2d, &x, &w, &b, &r, options);
            for (a, e) in ours.iter().zip(&burns) {
                a.assert_approx_eq::<f32>(e, Tolerance::absolute(1e-3));
            }
        }
    }

    #[test]
    fn conv3d_gradients_match_burns() {
        let device = Device::flex().autodiff();
        for (ci, co, s, k, stride, pad) in [
            (8, 4, 8, 3, 2, 1),
            (9, 3, 6, 3, 1, 1),
            (8, 2, 5, 1, 1, 0),
            (2, 3, 6, 3, 1, 1),
        ] {
            let x = Tensor::<5>::random([2, ci, s, s, s], Distribution::Normal(0., 1.), &device);
            let w = Tensor::<5>::random([co, ci, k, k, k], Distribution::Normal(0., 1.), &device);
            let b = Tensor::<1>::random([co], Distribution::Normal(0., 1.), &device);
            let options = ConvOptions::new([stride; 3], [pad; 3], [1; 3], 1);
            let y = burn::tensor::module::conv3d(x.clone(), w.clone(), None, options.clone());
            let r = Tensor::<5>::random(y.dims(), Distribution::Normal(0., 1.), &device);
            let run =
                |f: fn(Tensor<5>, Tensor<5>, Option<Tensor<1>>, ConvOptions<3>) -> Tensor<5>| {
                    let (x, w, b) = (
                        x.clone().require_grad(),
                        w.clone().require_grad(),
                        b.clone().require_grad(),
                    );
                    let y = f(x.clone(), w.clone(), Some(b.clone()), options.clone());
                    let g = (y.clone() * r.clone()).sum().backward();
                    [
                        y.into_data(),
                        x.grad(&g).unwrap().into_data(),
                        w.grad(&g).unwrap().into_data(),
                        b.grad(&g).unwrap().into_data(),
                    ]
                };
            let ours = run(conv3d);
            let burns = run(burn::tensor::module::conv3d);
            for (a, e) in ours.iter().zip(&burns) {
                a.assert_approx_eq::<f32>(e, Tolerance::absolute(1e-3));
            }
        }
    }

    #[test]
    fn only_the_weight_or_only_the_input_tracked() {
        let device = Device::flex().autodiff();
        let x = Tensor::<4>::random([1, 8, 6, 6], Distribution::Normal(0., 1.), &device);
        let w = Tensor::<4>::random([3, 8, 3, 3], Distribution::Normal(0., 1.), &device);
        let options = ConvOptions::new([1, 1], [1, 1], [1, 1], 1);
        let wt = w.clone().require_grad();
        let g = conv2d(x.clone(), wt.clone(), None, options.clone())
            .sum()
            .backward();
        let expected = {
            let wt = w.clone().require_grad();
            let g = burn::tensor::module::conv2d(x.clone(), wt.clone(), None, options.clone())
                .sum()
                .backward();
            wt.grad(&g).unwrap().into_data()
        };
        wt.grad(&g)
            .unwrap()
            .into_data()
            .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-4));
        let xt = x.require_grad();
        let g = conv2d(xt.clone(), w, None, options).sum().backward();
        assert_eq!(xt.grad(&g).unwrap().dims(), [1, 8, 6, 6]);
    }

    #[test]
    fn without_autodiff_it_is_burns_conv() {
        let device = Device::flex();
        let x = Tensor::<4>::random([1, 8, 6, 6], Distribution::Normal(0., 1.), &device);
        let w = Tensor::<4>::random([3, 8, 3, 3], Distribution::Normal(0., 1.), &device);
        let options = ConvOptions::new([1, 1], [1, 1], [1, 1], 1);
        let a = conv2d(x.clone(), w.clone(), None, options.clone());
        let b = burn::tensor::module::conv2d(x, w, None, options);
        assert_eq!(a.into_data(), b.into_data());
    }
}
