//! Forward + backward time of the non-convolution layers of the paper network at its sizes.
use burn::nn::{BatchNormConfig, DropoutConfig, PReluConfig};
use burn::tensor::activation::{log_softmax, relu};
use burn::tensor::{Device, Distribution, Tensor};
use std::time::Instant;

fn time(name: &str, dims: [usize; 4], f: &dyn Fn(Tensor<4>) -> Tensor<4>) {
    let dev = Device::flex().autodiff();
    let x = Tensor::<4>::random(dims, Distribution::Default, &dev).require_grad();
    let t = Instant::now();
    let y = f(x.clone());
    let _: f32 = y.clone().sum().into_scalar();
    let fw = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let g = y.sum().backward();
    let _: f32 = x.grad(&g).unwrap().sum().into_scalar();
    println!(
        "{name} {dims:?}: fwd {fw:.3}s bwd {:.3}s",
        t.elapsed().as_secs_f64()
    );
}

fn main() {
    let dev = Device::flex().autodiff();
    for dims in [[16, 64, 128, 128], [16, 64, 64, 64], [16, 512, 32, 32]] {
        let bn = BatchNormConfig::new(dims[1]).init(&dev);
        time("batchnorm+relu", dims, &|x| relu(bn.forward(x)));
    }
    for dims in [[16, 256, 64, 64], [16, 64, 128, 128], [16, 64, 256, 256]] {
        let p = PReluConfig::new().init(&dev);
        time("prelu", dims, &|x| p.forward(x));
        let d = DropoutConfig::new(0.15).init();
        time("dropout", dims, &|x| d.forward(x));
    }
    time("log_softmax", [16, 32, 256, 256], &|x| log_softmax(x, 1));
}
