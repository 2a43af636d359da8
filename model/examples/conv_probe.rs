//! Per-layer 2D convolution forward / backward times on flex: Burn's convolution against ours
//! (`model::conv`), at the network's layer sizes.

use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Distribution, Tensor};
use std::time::Instant;

type F = fn(Tensor<4>, Tensor<4>, Option<Tensor<1>>, ConvOptions<2>) -> Tensor<4>;

fn main() {
    let dev = Device::flex().autodiff();
    let cases = [
        (16, 64, 64, 256, 3, 1, 1),
        (16, 1024, 256, 64, 3, 1, 1),
        (16, 512, 512, 32, 3, 4, 1),
        (16, 3, 64, 256, 7, 1, 2),
        (16, 2560, 1024, 32, 1, 1, 1),
        // the `cpu_small` ResNet's stride-2 3x3 convolutions (widths 16..128, crop 128)
        (16, 16, 32, 32, 3, 1, 2),
        (16, 32, 64, 16, 3, 1, 2),
        (16, 64, 128, 8, 3, 1, 2),
    ];
    for (b, ci, co, hw, k, d, s) in cases {
        for (name, f) in [
            ("burn", burn::tensor::module::conv2d as F),
            ("gemm", morefusion_model::conv::conv2d as F),
        ] {
            let x =
                Tensor::<4>::random([b, ci, hw, hw], Distribution::Default, &dev).require_grad();
            let w = Tensor::<4>::random([co, ci, k, k], Distribution::Default, &dev).require_grad();
            let p = d * (k - 1) / 2;
            let opts = ConvOptions::new([s, s], [p, p], [d, d], 1);
            let t = Instant::now();
            let y = f(x.clone(), w.clone(), None, opts.clone());
            let _: f32 = y.clone().sum().into_scalar();
            let fw = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let g = y.sum().backward();
            let _: f32 = x.grad(&g).unwrap().sum().into_scalar::<f32>()
                + w.grad(&g).unwrap().sum().into_scalar::<f32>();
            let bw = t.elapsed().as_secs_f64();
            println!("{name} b{b} ci{ci} co{co} hw{hw} k{k} d{d} s{s}: fwd {fw:.2}s bwd {bw:.2}s");
        }
    }
}
