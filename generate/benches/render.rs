//! One 640x480 render of a settled pile of 10 objects (YCB meshes from `../shared/ycb/models`
//! when present, else the procedural set), single-threaded. Target: >= 20 frames/s with YCB meshes.

use criterion::{Criterion, criterion_group, criterion_main};
use morefusion_data::geometry::{Intrinsics, look_at};
use morefusion_data::models::ModelSet;
use morefusion_data::render::{Ground, Light, RenderObject, render};
use morefusion_data::scene::SceneConfig;
use morefusion_generate::BIN_INSTANCE_ID;
use morefusion_generate::physics::generate_scene;
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;

fn models() -> (ModelSet, &'static str) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/ycb/models");
    match ModelSet::load_folder(&dir) {
        Ok(m) => (m, "ycb"),
        Err(_) => (ModelSet::procedural(), "procedural"),
    }
}

fn bench(c: &mut Criterion) {
    let (models, kind) = models();
    // A pile with at least 10 objects kept (bins are random; small ones hold fewer), cut to 10.
    let cfg = SceneConfig {
        objects: [13, 13],
        bin_min: [0.4, 0.4, 0.25],
        ..SceneConfig::default()
    };
    let ids = models.class_ids();
    let mut layout = (0..50u64)
        .map(|s| {
            generate_scene(
                &models,
                &ids,
                &cfg,
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(s),
            )
            .unwrap()
        })
        .find(|l| l.objects.len() >= 10)
        .expect("a pile of 10 objects within 50 seeds");
    layout.objects.truncate(10);
    let bin = layout.bin.mesh();
    let cam = look_at(
        &Point3::new(0.3, -0.6, 0.75),
        &Point3::new(0.0, 0.0, 0.1),
        &Vector3::z(),
    )
    .unwrap();
    let w2c = cam.inverse();
    let mut objects = vec![RenderObject {
        mesh: &bin,
        pose: w2c,
        instance_id: BIN_INSTANCE_ID,
    }];
    for (i, o) in layout.objects.iter().enumerate() {
        objects.push(RenderObject {
            mesh: &models.require(o.class_id).unwrap().mesh,
            pose: w2c * o.pose,
            instance_id: 2 + i as u16,
        });
    }
    let tris: usize = objects.iter().map(|o| o.mesh.triangles.len()).sum();
    eprintln!(
        "render bench: {kind} meshes, {} objects kept, {tris} triangles",
        layout.objects.len()
    );
    let intr = Intrinsics::default();
    let ground = Ground::new(w2c);
    c.bench_function(
        &format!("render_640x480_{}objects_{kind}", layout.objects.len()),
        |b| b.iter(|| render(&intr, &objects, Some(&ground), &Light::default())),
    );
}

criterion_group! { name = benches; config = Criterion::default().sample_size(20); targets = bench }
criterion_main!(benches);
