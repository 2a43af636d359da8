//! ICC speed: one iteration and 30 iterations for 10 objects with 32^3 grids on flex
//! (target: 30 iterations under 1.5 s on a 2-core CPU), or on the backend that
//! `MOREFUSION_DEVICE=cpu|wgpu|cuda` names (`tools/gpu_check.sh`).

use burn::tensor::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use morefusion_data::geometry::Pose;
use morefusion_data::models::{GRID_DIM, ModelSet};
use morefusion_infer::icc::{IccConfig, IccModel, IccObject, icc};
use morefusion_inputs::grids::GridFrame;
use nalgebra::{Point3, Translation3, UnitQuaternion};

fn bench(c: &mut Criterion) {
    let models = ModelSet::procedural();
    let classes = [1u32, 2, 3, 4, 5, 6, 7, 8, 9, 10];
    let icc_models: Vec<IccModel> = classes
        .iter()
        .map(|&k| IccModel::from_object(models.require(k).unwrap()))
        .collect();
    let objects: Vec<IccObject> = classes
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            let m = models.require(k).unwrap();
            // A 5 x 2 layout 12 cm apart at 0.7 m, each 5 mm off its grid centre (neighbours
            // overlap each other's grids).
            let centre = Point3::new(
                (i % 5) as f64 * 0.12 - 0.24,
                (i / 5) as f64 * 0.12 - 0.06,
                0.7,
            );
            let grid = GridFrame::centred(&centre, m.pitch(), GRID_DIM);
            let n = grid.len();
            IccObject {
                model: &icc_models[i],
                pose: Pose::from_parts(
                    Translation3::new(centre.x + 0.005, centre.y, centre.z),
                    UnitQuaternion::from_euler_angles(0.1 * i as f64, 0.2, 0.0),
                ),
                grid,
                // A plausible observation: a slab of target voxels, free space in front of it.
                target: (0..n)
                    .map(|v| v % (GRID_DIM * GRID_DIM) / GRID_DIM == 20)
                    .collect(),
                noentry: (0..n).map(|v| v % GRID_DIM < 6).collect(),
            }
        })
        .collect();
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
