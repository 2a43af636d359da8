//! Per-layer timings of the 3D convolutions of the `cpu_small` MoreFusion (batch 16, grid 32):
//! forward and backward, Burn's convolution against the one-GEMM-per-tap weight gradient
//! (`morefusion_model::conv::conv3d_tap_gemm`) and a space-to-depth rewrite.
//! `cargo run --release -p morefusion-model --example conv3d_probe`
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Distribution, Tensor};
use std::time::Instant;

type F = fn(Tensor<5>, Tensor<5>, Option<Tensor<1>>, ConvOptions<3>) -> Tensor<5>;

fn main() {
    let dev = Device::flex().autodiff();
    // (name, batch, c_in, c_out, side, kernel, stride, padding, dilation, input needs a gradient)
    let cases = [
        ("occ1", 16, 1, 8, 32, 3, 1, 1, 1, false),
        ("occ2", 16, 8, 16, 32, 3, 1, 2, 2, true),
        ("conv3 occupancy part", 16, 16, 32, 32, 4, 2, 1, 1, true),
        ("conv4", 16, 32, 64, 16, 4, 2, 1, 1, true),
        ("paper conv3 occupancy", 16, 32, 256, 32, 4, 2, 1, 1, true),
        ("paper conv4", 16, 256, 512, 16, 4, 2, 1, 1, true),
    ];
    for (name, b, ci, co, side, k, s, p, d, x_grad) in cases {
        for (impl_name, f) in [
            ("burn", burn::tensor::module::conv3d as F),
            ("taps", morefusion_model::conv::conv3d_tap_gemm as F),
            ("s2d", space_to_depth_conv as F),
        ] {
            if impl_name == "s2d" && s != 2 && d != 2 {
                continue;
            }
            let mut times = Vec::new();
            for _ in 0..3 {
                let x = Tensor::<5>::random([b, ci, side, side, side], Distribution::Default, &dev);
                let x = if x_grad { x.require_grad() } else { x };
                let w = Tensor::<5>::random([co, ci, k, k, k], Distribution::Default, &dev)
                    .require_grad();
                let opts = ConvOptions::new([s; 3], [p; 3], [d; 3], 1);
                let t = Instant::now();
                let y = f(x.clone(), w.clone(), None, opts);
                let _: f32 = y.clone().sum().into_scalar();
                let fw = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let g = y.sum().backward();
                let mut check: f32 = w.grad(&g).unwrap().sum().into_scalar();
                if x_grad {
                    check += x.grad(&g).unwrap().sum().into_scalar::<f32>();
                }
                let bw = t.elapsed().as_secs_f64();
                assert!(check.is_finite());
                times.push((fw, bw));
            }
            times.sort_by(|a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)));
            let (fw, bw) = times[1];
            println!("{name:22} {impl_name}: fwd {fw:.3} s, bwd {bw:.3} s");
        }
    }
}

/// Stride-2 (even kernel) or dilation-2 convolutions rewritten as stride-1, undilated ones.
fn space_to_depth_conv(
    x: Tensor<5>,
    w: Tensor<5>,
    bias: Option<Tensor<1>>,
    o: ConvOptions<3>,
) -> Tensor<5> {
    let [b, c, n, _, _] = x.dims();
    let [co, _, k, _, _] = w.dims();
    let p = o.padding[0].0;
    let m = n + 2 * p; // padded side, even here
    let h = m / 2;
    let x = x.pad(
        [(0, 0), (0, 0), (p, p), (p, p), (p, p)],
        burn::tensor::ops::PadMode::Constant(0.0),
    );
    if o.stride[0] == 2 {
        // [b, c, h, 2, h, 2, h, 2] -> [b, c, 2, 2, 2, h, h, h]
        let x = x
            .reshape([b * c, h, 2, h, 2, h, 2])
            .permute([0, 2, 4, 6, 1, 3, 5])
            .reshape([b, c * 8, h, h, h]);
        let kh = k / 2;
        let w = w
            .reshape([co * c, kh, 2, kh, 2, kh, 2])
            .permute([0, 2, 4, 6, 1, 3, 5])
            .reshape([co, c * 8, kh, kh, kh]);
        morefusion_model::conv::conv3d(x, w, bias, ConvOptions::new([1; 3], [0; 3], [1; 3], 1))
    } else {
        // dilation 2, stride 1: the 8 parity sub-lattices are independent convolutions.
        let x = x
            .reshape([b, c, h, 2, h, 2, h, 2])
            .permute([0, 3, 5, 7, 1, 2, 4, 6])
            .reshape([b * 8, c, h, h, h]);
        let y =
            morefusion_model::conv::conv3d(x, w, None, ConvOptions::new([1; 3], [0; 3], [1; 3], 1));
        let q = h - k + 1;
        let y = y
            .reshape([b, 2, 2, 2, co, q, q, q])
            .permute([0, 4, 5, 1, 6, 2, 7, 3])
            .reshape([b, co, 2 * q, 2 * q, 2 * q]);
        match bias {
            Some(bb) => y + bb.reshape([1, co, 1, 1, 1]),
            None => y,
        }
    }
}
