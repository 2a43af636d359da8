//! Helpers of the training tests: a tiny generated dataset, the test config and options, the
//! log's losses and a network file's weights.
#![allow(dead_code)]

use std::path::Path;
use std::sync::{Mutex, MutexGuard};

use burn::tensor::Device;
use morefusion_data::models::ModelSet;
use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};
use morefusion_train::checkpoint::NetworkFile;
use morefusion_train::config::TrainConfig;
use morefusion_train::trainer::{LogRow, METRICS, TrainOptions, read_log};

pub fn dataset(dir: &Path) {
    dataset_with_seed(dir, 5);
}

/// Six 3-frame scenes of the procedural objects generated with `seed` into `dir`.
pub fn dataset_with_seed(dir: &Path, seed: u64) {
    let cfg = GeneratorConfig {
        frames: 3,
        ..GeneratorConfig::default()
    };
    generate(
        &ModelSet::procedural(),
        &cfg,
        &GenerateOptions {
            out: dir.into(),
            scenes: 6,
            seed,
            jobs: 0,
        },
        &|_, _, _| {},
    )
    .unwrap();
}

/// The flex backend has one random generator per process: a training run seeds it before the
/// initial weights and before each step's dropout, and a run on another test thread that seeds
/// or draws in between changes them. Every test of a binary that trains holds this lock for its
/// whole length, so that its runs are the same whichever tests run beside it.
static GENERATOR: Mutex<()> = Mutex::new(());

/// Holds the generator (see [`GENERATOR`]); a test that panicked while holding it does not
/// poison it for the others.
pub fn generator_lock() -> MutexGuard<'static, ()> {
    GENERATOR.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn config(dataset: &Path, iterations: usize, lr: f64) -> TrainConfig {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/test_tiny.toml"),
    )
    .unwrap();
    let mut cfg = TrainConfig::from_toml(&text, "test_tiny.toml").unwrap();
    cfg.data.dataset = dataset.to_path_buf();
    cfg.train.iterations = Some(iterations);
    cfg.train.lr = lr;
    cfg.train.val_every = Some(1000);
    cfg.train.val_instances = 8;
    cfg.train.checkpoint_every = 2;
    cfg
}

pub fn opts(out: &Path, resume: bool, stop_after: Option<usize>) -> TrainOptions {
    TrainOptions {
        out: out.into(),
        resume,
        devices: vec![Device::flex()],
        progress: false,
        stop_after,
        allow_changed_settings: false,
        stop: None,
    }
}

pub fn losses(run: &Path) -> Vec<f64> {
    read_log(&run.join(METRICS))
        .unwrap()
        .into_iter()
        .filter_map(|r| match r {
            LogRow::Train { loss, .. } => Some(loss),
            LogRow::Val { .. } => None,
        })
        .collect()
}

/// Every float tensor of a network file's weights, by module path.
pub fn weights(f: &NetworkFile) -> Vec<(String, Vec<f32>)> {
    use burn::module::{Module, ModuleVisitor, Param};
    #[derive(Default)]
    struct V(Vec<String>, Vec<(String, Vec<f32>)>);
    impl ModuleVisitor for V {
        fn enter_module(&mut self, n: &str, _: &str) {
            self.0.push(n.into());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.0.pop();
        }
        fn visit_float<const D: usize>(&mut self, p: &Param<burn::tensor::Tensor<D>>) {
            let v = p
                .val()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap();
            self.1.push((self.0.join("."), v));
        }
    }
    let mut v = V::default();
    f.network(&Device::flex()).unwrap().visit(&mut v);
    v.1
}
