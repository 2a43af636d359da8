//! ICC speed: one iteration and 30 iterations for 10 objects with 32^3 grids on flex
//! (target: 30 iterations under 1.5 s on a 2-core CPU), or on the backend that
//! `MOREFUSION_DEVICE=cpu|wgpu|cuda` names (`tools/gpu_check.sh`); the problem is
//! `morefusion_infer::icc_bench`'s, as `morefusion bench-icc` times it.

use burn::tensor::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use morefusion_data::models::ModelSet;
use morefusion_infer::icc::{IccConfig, icc};
use morefusion_infer::icc_bench;

fn bench(c: &mut Criterion) {
    let models = ModelSet::procedural();
    let icc_models = icc_bench::models(&models).expect("the procedural objects");
    let objects = icc_bench::objects(&models, &icc_models).expect("the procedural objects");
    let points: usize = icc_models.iter().map(|m| m.points.len()).sum();
    eprintln!("10 objects, {points} model points in all");
    let choice: morefusion_model::device::DeviceChoice = std::env::var("MOREFUSION_DEVICE")
        .unwrap_or_else(|_| "cpu".into())
        .parse()
        .expect("MOREFUSION_DEVICE");
    let device: Device = choice.device().expect("the device").autodiff();
    let mut group = c.benchmark_group(format!("icc_10_objects_{}", choice.name()));
    group.sample_size(10);
    for iters in [1usize, 30] {
        let cfg = IccConfig {
            max_iterations: iters,
            early_stop_passes: usize::MAX,
            ..IccConfig::default()
        };
        group.bench_function(format!("{iters}_iterations"), |b| {
            b.iter(|| icc(&objects, &cfg, &device).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
