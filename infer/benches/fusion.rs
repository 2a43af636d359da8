//! Fusion speed: integrating one 640x480 generated frame with its instances (target: under
//! 30 ms on one core, faster than OctoMap's insertPointCloud), and the four-state grid query.

use criterion::{Criterion, criterion_group, criterion_main};
use morefusion_data::geometry::{Intrinsics, OrganizedCloud};
use morefusion_data::models::{GRID_DIM, ModelSet};
use morefusion_generate::{GeneratorConfig, make_scene};
use morefusion_infer::fusion::MultiInstanceMap;

fn bench(c: &mut Criterion) {
    let models = ModelSet::procedural();
    let cfg = GeneratorConfig {
        frames: 1,
        ..GeneratorConfig::default()
    };
    // The first generated scene with at least 10 objects.
    let (frame, cam_to_world) = (0..50)
        .find_map(|s| {
            let (_, frames) = make_scene(&models, &cfg, 0, s).ok()?;
            let f = frames.into_iter().next()?;
            (f.meta.instances.iter().filter(|i| i.class_id > 0).count() >= 10).then_some(f)
        })
        .map(|f| {
            let cam = f.meta.cam_to_world.expect("generated frames have poses");
            (f, cam)
        })
        .expect("a scene with 10 objects");
    let intr: Intrinsics = frame.meta.intrinsics().unwrap();
    let depth: Vec<f32> = frame
        .depth
        .iter()
        .map(|&d| (d as f64 / frame.meta.depth_scale) as f32)
        .collect();
    let cloud = OrganizedCloud::from_depth(&depth, &intr).unwrap();
    let labels: Vec<u32> = frame.label.iter().map(|&l| l as u32).collect();
    let mut template = MultiInstanceMap::new();
    for inst in frame.meta.instances.iter().filter(|i| i.class_id > 0) {
        let m = models.require(inst.class_id).unwrap();
        let id = template.add_instance(
            inst.class_id,
            m.pitch(),
            cam_to_world * nalgebra::Point3::from(inst.cad_to_cam.translation.vector),
        );
        assert_eq!(
            id,
            inst.instance_id as u32 - 1,
            "instance ids follow the label values"
        );
    }
    // Map ids are label - 1 (label 1 is the bin, background).
    let labels: Vec<u32> = labels.iter().map(|&l| l.saturating_sub(1)).collect();
    let objects = template.instances.len();
    eprintln!("{objects} object instances");
    let mut g = c.benchmark_group("fusion");
    g.sample_size(20);
    g.bench_function(format!("integrate_640x480_{objects}_instances"), |b| {
        b.iter_batched(
            || template.clone(),
            |mut map| {
                map.integrate(&cloud, &labels, &cam_to_world);
                map
            },
            criterion::BatchSize::LargeInput,
        )
    });
    let mut map = template.clone();
    map.integrate(&cloud, &labels, &cam_to_world);
    let gf = map.grid_frame(1, &cam_to_world, GRID_DIM).unwrap();
    g.bench_function("grids_32", |b| {
        b.iter(|| map.grids(1, &gf, &cam_to_world, &|_, _| false))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
