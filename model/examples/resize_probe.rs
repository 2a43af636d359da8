//! Bilinear 2x upsampling (align corners) forward / backward times on flex: Burn's
//! `interpolate` against ours (`model::resize`).

use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Distribution, Tensor};
use std::time::Instant;

fn burns(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    interpolate(
        x,
        InterpolateOptions::new(InterpolateMode::Bilinear)
            .with_align_corners(true)
            .with_output_size(size),
    )
}

fn main() {
    let dev = Device::flex().autodiff();
    type F = fn(Tensor<4>, [usize; 2]) -> Tensor<4>;
    for (c, hw) in [(1024, 32), (256, 64), (64, 128)] {
        for (name, f) in [
            ("interpolate", burns as F),
            ("matrix", morefusion_model::resize::resize_bilinear as F),
        ] {
            let x =
                Tensor::<4>::random([16, c, hw, hw], Distribution::Default, &dev).require_grad();
            let t = Instant::now();
            let y = f(x.clone(), [2 * hw, 2 * hw]);
            let _: f32 = y.clone().sum().into_scalar();
            let fw = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let g = y.sum().backward();
            let _: f32 = x.grad(&g).unwrap().sum().into_scalar();
            println!(
                "{name} c{c} {hw}->{}: fwd {fw:.3}s bwd {:.3}s",
                2 * hw,
                t.elapsed().as_secs_f64()
            );
        }
    }
}
