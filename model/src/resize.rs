//! Bilinear resizing (align-corners, as the PSP decoder's upsampling) as two matrix products.
//!
//! Bilinear interpolation is separable and linear: `Y = A_h X A_w^T` with `A` the
//! `[out, in]` interpolation matrix of each axis (two non-zeros per row). On burn-flex the
//! matrix form runs on the GEMM kernel and its backward is two more products, where Burn's
//! generic `interpolate` evaluates coordinates per output element: the PSP decoder's three x2
//! stages took about 7% of the paper network's training step that way (`perf`, batch 16).

use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor, TensorData};

/// Largest input axis resized by matrix product; beyond it the dense `[out, in]` matrix would
/// cost more than Burn's per-element interpolation.
const MAX_MATRIX_AXIS: usize = 256;

/// Align-corners linear interpolation along one axis of `input` samples resized to `output`:
/// the two source samples of output sample `o` and the weight of the second.
pub(crate) fn align_corners_source(o: usize, input: usize, output: usize) -> (usize, usize, f32) {
    let scale = if output > 1 {
        (input as f64 - 1.0) / (output as f64 - 1.0)
    } else {
        0.0
    };
    let src = o as f64 * scale;
    let i0 = (src.floor() as usize).min(input - 1);
    (i0, (i0 + 1).min(input - 1), (src - i0 as f64) as f32)
}

/// The `[out, in]` align-corners linear interpolation matrix of one axis.
fn axis_matrix(input: usize, output: usize) -> Vec<f32> {
    let mut a = vec![0f32; output * input];
    for i in 0..output {
        let (i0, i1, w1) = align_corners_source(i, input, output);
        a[i * input + i0] += 1.0 - w1;
        a[i * input + i1] += w1;
    }
    a
}

/// `[b, c, h, w]` -> `[b, c, size[0], size[1]]`, bilinear with aligned corners (Burn's
/// `interpolate(Bilinear, align_corners = true)`), differentiable.
pub fn resize_bilinear(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    if h > MAX_MATRIX_AXIS || w > MAX_MATRIX_AXIS || h == 0 || w == 0 {
        return interpolate(
            x,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(true)
                .with_output_size(size),
        );
    }
    let [oh, ow] = size;
    let device = x.device();
    let matrix = |input: usize, output: usize, device: &Device| {
        Tensor::<2>::from_data(
            TensorData::new(axis_matrix(input, output), [output, input]),
            device,
        )
    };
    // Rows: [1, oh, h] x [b * c, h, w] -> [b * c, oh, w]
    let rows = matrix(h, oh, &device)
        .unsqueeze::<3>()
        .matmul(x.reshape([b * c, h, w]));
    // Columns: [b * c * oh, w] x [w, ow]
    let cols = rows
        .reshape([b * c * oh, w])
        .matmul(matrix(w, ow, &device).transpose());
    cols.reshape([b, c, oh, ow])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, Tolerance};

    fn burns(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
        interpolate(
            x,
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(true)
                .with_output_size(size),
        )
    }

    #[test]
    fn equals_burns_interpolation_with_gradients() {
        let device = Device::flex().autodiff();
        for ([h, w], size) in [
            ([1, 1], [8, 8]),
            ([2, 3], [8, 8]),
            ([6, 6], [16, 16]),
            ([8, 5], [16, 10]),
            ([7, 9], [3, 4]),
        ] {
            let x = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0., 1.), &device);
            let r = Tensor::<4>::random(
                [2, 3, size[0], size[1]],
                Distribution::Normal(0., 1.),
                &device,
            );
            let run = |f: fn(Tensor<4>, [usize; 2]) -> Tensor<4>| {
                let xt = x.clone().require_grad();
                let y = f(xt.clone(), size);
                let g = (y.clone() * r.clone()).sum().backward();
                (y.into_data(), xt.grad(&g).unwrap().into_data())
            };
            let (ya, ga) = run(resize_bilinear);
            let (yb, gb) = run(burns);
            ya.assert_approx_eq::<f32>(&yb, Tolerance::absolute(1e-5));
            ga.assert_approx_eq::<f32>(&gb, Tolerance::absolute(1e-4));
        }
    }

    #[test]
    fn rows_of_the_matrix_sum_to_one_and_corners_align() {
        let a = axis_matrix(5, 9);
        for i in 0..9 {
            let s: f32 = a[i * 5..(i + 1) * 5].iter().sum();
            assert!((s - 1.0).abs() < 1e-6);
        }
        assert_eq!(a[0], 1.0);
        assert_eq!(a[8 * 5 + 4], 1.0);
        // Output 2 of 9 sits at input 1.0 exactly.
        assert!((a[2 * 5 + 1] - 1.0).abs() < 1e-6);
    }
}
