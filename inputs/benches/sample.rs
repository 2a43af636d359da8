//! Sample extraction with all grids (observed and full) and augmentation, for every target of a
//! generated frame; YCB meshes when `../shared` is present. Target: >= 100 samples/s on 2 cores.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use morefusion_data::frame::ClutteredYcb;
use morefusion_data::models::ModelSet;
use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};
use morefusion_inputs::augment::Augmentation;
use morefusion_inputs::sample::{Extracted, Mode, SampleConfig, extract_sample};
use rand::SeedableRng;
use rayon::prelude::*;

fn bench(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/ycb/models");
    let (models, kind) = match ModelSet::load_folder(&dir) {
        Ok(m) => (m, "ycb"),
        Err(_) => (ModelSet::procedural(), "procedural"),
    };
    let tmp = tempfile::tempdir().unwrap();
    let cfg = GeneratorConfig {
        frames: 4,
        ..GeneratorConfig::default()
    };
    generate(
        &models,
        &cfg,
        &GenerateOptions {
            out: tmp.path().to_path_buf(),
            scenes: 2,
            seed: 1,
            jobs: 0,
        },
        &|_, _, _| {},
    )
    .unwrap();
    let ds = ClutteredYcb::open(tmp.path()).unwrap();
    let frames: Vec<_> = ds
        .frames(morefusion_data::frame::SplitName::All)
        .unwrap()
        .iter()
        .map(|&(s, f)| ds.read_frame(s, f).unwrap())
        .collect();
    let clouds: Vec<_> = frames.iter().map(|f| f.cloud()).collect();
    let jobs: Vec<(usize, usize)> = frames
        .iter()
        .enumerate()
        .flat_map(|(i, f)| (0..f.instances.len()).map(move |k| (i, k)))
        .collect();
    let scfg = SampleConfig::default();
    let aug = Augmentation::default();
    let run = |seed: u64| -> usize {
        jobs.par_iter()
            .map(|&(i, k)| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + (i * 100 + k) as u64);
                let m = Mode::Train {
                    rng: &mut rng,
                    augmentation: &aug,
                };
                matches!(
                    extract_sample(&frames[i], &clouds[i], k, &models, &scfg, m).unwrap(),
                    Extracted::Sample(_)
                ) as usize
            })
            .sum()
    };
    let n = run(0); // warm-up: builds the models' solid grids
    eprintln!(
        "{kind}: {n} samples from {} frames ({} instances)",
        frames.len(),
        jobs.len()
    );
    let mut group = c.benchmark_group("sample");
    group.throughput(Throughput::Elements(n as u64));
    group.sample_size(10);
    group.bench_function(format!("extract_train_with_grids_{kind}"), |b| {
        b.iter(|| run(1))
    });
    // As the data loader does it: every item reads and decodes its frame's PNGs first.
    let keys: Vec<(u32, u32)> = ds.frames(morefusion_data::frame::SplitName::All).unwrap();
    let from_disk = |seed: u64| -> usize {
        jobs.par_iter()
            .map(|&(i, k)| {
                let (s, f) = keys[i];
                let frame = ds.read_frame(s, f).unwrap();
                let cloud = frame.cloud();
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + (i * 100 + k) as u64);
                let m = Mode::Train {
                    rng: &mut rng,
                    augmentation: &aug,
                };
                matches!(
                    extract_sample(&frame, &cloud, k, &models, &scfg, m).unwrap(),
                    Extracted::Sample(_)
                ) as usize
            })
            .sum()
    };
    group.bench_function(format!("read_frame_and_extract_{kind}"), |b| {
        b.iter(|| from_disk(1))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
