//! The weight gradient of 3D convolutions at the occupancy branch's shapes against a direct
//! sum in f64, for Burn's `conv3d` and for `morefusion_model::conv::conv3d`, on the device that
//! `DEVICE=cpu|wgpu|cuda` names (default cpu). Found here: on wgpu (Mesa's lavapipe) Burn
//! 0.22.1's is wrong from 24^3 on, which is why GPU 3D convolutions take the per-tap GEMM.
//! `DEVICE=wgpu cargo run --release -p morefusion-model --features wgpu --example wgrad_check`
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Distribution, Tensor};
use morefusion_model::device::DeviceChoice;

type Conv = fn(Tensor<5>, Tensor<5>, Option<Tensor<1>>, ConvOptions<3>) -> Tensor<5>;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

/// `dW[o, i, k] = sum_{b, p} dY[b, o, p] X[b, i, p + k * dil - pad]`, in f64.
#[allow(clippy::too_many_arguments)]
fn direct(
    x: &[f32],
    dy: &[f32],
    b: usize,
    ci: usize,
    co: usize,
    n: usize,
    pad: usize,
    dil: usize,
) -> Vec<f64> {
    let at = |bb: usize, c: usize, ch: usize, z: usize, y: usize, w: usize| {
        ((((bb * ch + c) * n + z) * n + y) * n) + w
    };
    let mut out = vec![0f64; co * ci * 27];
    for (k, o) in out.iter_mut().enumerate() {
        let (oc, ic, kz, ky, kx) = (k / (ci * 27), k / 27 % ci, k / 9 % 3, k / 3 % 3, k % 3);
        let shift = |v: usize, kk: usize| (v + kk * dil).checked_sub(pad).filter(|&s| s < n);
        for bb in 0..b {
            for z in 0..n {
                let Some(iz) = shift(z, kz) else { continue };
                for y in 0..n {
                    let Some(iy) = shift(y, ky) else { continue };
                    for w in 0..n {
                        let Some(ix) = shift(w, kx) else { continue };
                        *o += dy[at(bb, oc, co, z, y, w)] as f64
                            * x[at(bb, ic, ci, iz, iy, ix)] as f64;
                    }
                }
            }
        }
    }
    out
}

fn main() {
    let choice: DeviceChoice = std::env::var("DEVICE")
        .unwrap_or_else(|_| "cpu".into())
        .parse()
        .unwrap();
    let dev = choice.device().unwrap().autodiff();
    let flex = Device::flex();
    for (b, ci, co, n, pad, dil) in [
        (3, 1, 4, 8, 1, 1),
        (3, 1, 4, 16, 1, 1),
        (3, 1, 4, 24, 1, 1),
        (3, 1, 4, 32, 1, 1),
        (3, 4, 4, 32, 2, 2),
    ] {
        flex.seed(1);
        let xd =
            Tensor::<5>::random([b, ci, n, n, n], Distribution::Bernoulli(0.3), &flex).into_data();
        let wd = Tensor::<5>::random([co, ci, 3, 3, 3], Distribution::Uniform(-0.5, 0.5), &flex)
            .into_data();
        let rd = Tensor::<5>::random([b, co, n, n, n], Distribution::Uniform(-1.0, 1.0), &flex)
            .into_data();
        let want = direct(
            &xd.clone().convert::<f32>().try_into_vec::<f32>().unwrap(),
            &rd.clone().convert::<f32>().try_into_vec::<f32>().unwrap(),
            b,
            ci,
            co,
            n,
            pad,
            dil,
        );
        let scale = want.iter().fold(0f64, |m, v| m.max(v.abs()));
        for (name, f) in [
            ("burn", burn::tensor::module::conv3d as Conv),
            ("ours", morefusion_model::conv::conv3d as Conv),
        ] {
            let x = Tensor::<5>::from_data(xd.clone(), &dev);
            let w = Tensor::<5>::from_data(wd.clone(), &dev).require_grad();
            let y = f(
                x,
                w.clone(),
                None,
                ConvOptions::new([1; 3], [pad; 3], [dil; 3], 1),
            );
            let g = (y * Tensor::<5>::from_data(rd.clone(), &dev))
                .sum()
                .backward();
            let got = values(w.grad(&g).unwrap());
            let worst = got
                .iter()
                .zip(&want)
                .fold(0f64, |m, (a, e)| m.max((*a as f64 - e).abs()));
            println!(
                "{} {name}: batch {b}, {ci} -> {co} channels, {n}^3, pad {pad}, dilation {dil}: weight gradient error {worst:.2e} of {scale:.2e}",
                choice.name()
            );
        }
    }
}
