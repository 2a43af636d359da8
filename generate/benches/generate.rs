//! Generation end to end for one 15-frame scene (layout, physics, rendering, PNG encoding and
//! writing), on the machine's threads; YCB meshes when `../shared` is present.

use criterion::{Criterion, criterion_group, criterion_main};
use morefusion_data::models::ModelSet;
use morefusion_generate::{GeneratorConfig, make_scene, write_scene};

fn bench(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/ycb/models");
    let (models, kind) = match ModelSet::load_folder(&dir) {
        Ok(m) => (m, "ycb"),
        Err(_) => (ModelSet::procedural(), "procedural"),
    };
    let cfg = GeneratorConfig::default();
    let out = tempfile::tempdir().unwrap();
    let mut scene = 0u32;
    c.bench_function(&format!("generate_scene_15_frames_{kind}"), |b| {
        b.iter(|| {
            let (layout, frames) = make_scene(&models, &cfg, 0, scene).unwrap();
            write_scene(out.path(), scene, &layout, &frames).unwrap();
            scene += 1;
        })
    });
    c.bench_function(&format!("physics_layout_only_{kind}"), |b| {
        let ids = models.class_ids();
        let mut s = 0u64;
        b.iter(|| {
            use rand::SeedableRng;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s);
            s += 1;
            morefusion_generate::physics::generate_scene(&models, &ids, &cfg.scene, &mut rng)
                .unwrap()
        })
    });
}

criterion_group! { name = benches; config = Criterion::default().sample_size(10); targets = bench }
criterion_main!(benches);
