//! Training, resume, checkpoints, evaluation and bad input, on a tiny generated dataset.

use std::sync::Arc;

use burn::tensor::Device;
use morefusion_data::models::ModelSet;
use morefusion_inputs::grids::OccupancyCase;
use morefusion_predict::{NetworkFileError, Predictor};
use morefusion_train::checkpoint::NetworkFile;
use morefusion_train::evaluate::{evaluate, table};
use morefusion_train::source::open_split;
use morefusion_train::trainer::{LATEST, METRICS, TrainError, train};

mod common;
use common::{config, dataset, dataset_with_seed, losses, opts, weights};

/// The header of an exported model of `network` with one class.
fn model_header(
    network: &morefusion_model::network::NetworkConfig,
) -> morefusion_train::checkpoint::Header {
    morefusion_train::checkpoint::Header {
        kind: "model".into(),
        network: network.clone(),
        crop: 64,
        points: 200,
        grid: 32,
        classes: vec![morefusion_train::checkpoint::ClassEntry {
            id: 1,
            name: "one".into(),
            symmetric: false,
            pitch: 0.01,
        }],
        config: None,
        iteration: 0,
        best_auc: None,
        param_ids: vec![],
        data_identity: None,
    }
}

#[test]
fn tiny_training_lowers_the_loss() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    // A few steps at a high learning rate lower the loss (deterministic data order and draws).
    let cfg = config(&data, 24, 2e-3);
    let run = tmp.path().join("run");
    let s = train(&cfg, &opts(&run, false, None)).unwrap();
    assert_eq!((s.start_iteration, s.end_iteration), (0, 24));
    let l = losses(&run);
    assert_eq!(l.len(), 24);
    let first: f64 = l[..6].iter().sum::<f64>() / 6.0;
    let last: f64 = l[18..].iter().sum::<f64>() / 6.0;
    assert!(last < first, "loss did not fall: {first:.4} -> {last:.4}");
    // The last validation wrote `best`; the run refuses to be overwritten without --resume.
    assert!(run.join("best.mfpose").exists());
    let e = train(&cfg, &opts(&run, false, None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("--resume"), "{e}");
}

#[test]
fn resume_continues_exactly() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    // Interrupted after 3 of 6 iterations, then resumed: same weights and Adam state as one
    // uninterrupted run.
    let cfg = config(&data, 6, 1e-3);
    let whole = tmp.path().join("whole");
    train(&cfg, &opts(&whole, false, None)).unwrap();
    let parts = tmp.path().join("parts");
    let s = train(&cfg, &opts(&parts, false, Some(3))).unwrap();
    assert_eq!(s.end_iteration, 3);
    let mid = NetworkFile::read(&parts.join(LATEST)).unwrap();
    assert_eq!(mid.header.iteration, 3);
    assert!(!mid.optimizer.is_empty());
    let s = train(&cfg, &opts(&parts, true, None)).unwrap();
    assert_eq!((s.start_iteration, s.end_iteration), (3, 6));
    let a = NetworkFile::read(&whole.join(LATEST)).unwrap();
    let b = NetworkFile::read(&parts.join(LATEST)).unwrap();
    assert_eq!(a.header.iteration, 6);
    assert_eq!(b.header.iteration, 6);
    let (la, lb) = (losses(&whole), losses(&parts));
    assert_eq!(
        la.len(),
        lb.len(),
        "the resumed log has one row per iteration"
    );
    for (x, y) in la.iter().zip(&lb) {
        assert!(
            (x - y).abs() <= 1e-5 * x.abs().max(1e-3),
            "{la:?} vs {lb:?}"
        );
    }
    // Bit-identical weights, batch-norm running statistics included.
    let (wa, wb) = (weights(&a), weights(&b));
    assert_eq!(wa.len(), wb.len());
    for ((name, x), (_, y)) in wa.iter().zip(&wb) {
        assert!(x == y, "{name} differs after resuming");
    }
    // Same weights: the networks predict the same poses on a validation frame.
    let models = Arc::new(ModelSet::procedural());
    let list = open_split(cfg.data.format, &data, "val").unwrap();
    let (pa, pb) = (
        predicted_poses(&a, &list, &models),
        predicted_poses(&b, &list, &models),
    );
    assert!(!pa.is_empty());
    for (x, y) in pa.iter().zip(&pb) {
        assert!((x.translation.vector - y.translation.vector).norm() < 1e-4);
        assert!(
            x.rotation.angle_to(&y.rotation) < 1e-3,
            "{} rad, {} m",
            x.rotation.angle_to(&y.rotation),
            (x.translation.vector - y.translation.vector).norm()
        );
    }
    check_evaluation(&b, &list, &models);
}

/// The predictor of the network in `f` on flex, without the other objects' occupancy.
fn predictor(f: &NetworkFile, models: &Arc<ModelSet>) -> Predictor {
    Predictor::new(
        &f.network(&Device::flex()).unwrap(),
        Device::flex(),
        f.sample_config(),
        OccupancyCase::EmptyNontarget,
        models.clone(),
    )
}

/// The poses the network in `f` predicts on the first frame of `list`.
fn predicted_poses(
    f: &NetworkFile,
    list: &morefusion_train::source::FrameList,
    models: &Arc<ModelSet>,
) -> Vec<morefusion_data::geometry::Pose> {
    let frame = list.read(0, models).unwrap();
    predictor(f, models)
        .predict_frame(&frame)
        .into_iter()
        .filter_map(|o| match o {
            morefusion_predict::Outcome::Predicted(p) => Some(p.pose),
            _ => None,
        })
        .collect()
}

/// Evaluation of the checkpoint `b` on two frames of `list`: every target gets a row, the
/// table has the class mean and AUCs in range.
fn check_evaluation(
    b: &NetworkFile,
    list: &morefusion_train::source::FrameList,
    models: &Arc<ModelSet>,
) {
    let p = predictor(b, models);
    let results = evaluate(&p, list, &[], Some(2), false).unwrap();
    assert!(!results.is_empty());
    let t = table("all", &results, models, |_| true);
    assert_eq!(t.mean.instances, results.len());
    assert!(
        t.rows
            .iter()
            .all(|r| (0.0..=100.0).contains(&r.auc_add_or_add_s))
    );
    assert!(
        t.rows.iter().all(|r| r.auc_add_s >= r.auc_add - 1e-9),
        "ADD-S <= ADD per instance, so its AUC is at least ADD's"
    );
}

#[test]
fn devices_a_batch_cannot_be_split_over_are_refused() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    let cfg = config(&data, 3, 1e-3);
    let mut sharded_cfg = cfg.clone();
    sharded_cfg.train.shards = 2;
    let mut o = opts(&tmp.path().join("five"), false, None);
    o.devices = vec![Device::flex(); 5];
    let e = train(&cfg, &o).unwrap_err().to_string();
    assert!(e.contains("5 devices for batch 4"), "{e}");
    let mut o = opts(&tmp.path().join("shards-and-devices"), false, None);
    o.devices = vec![Device::flex(); 2];
    let e = train(&sharded_cfg, &o).unwrap_err().to_string();
    assert!(e.contains("shards = 2 with 2 devices"), "{e}");
}

#[test]
fn bad_checkpoints_and_datasets_are_clear_errors() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let missing = NetworkFile::read(&tmp.path().join("nope.mfpose"))
        .err()
        .unwrap();
    assert!(
        matches!(missing, NetworkFileError::Io { .. }),
        "{missing:?}"
    );
    let missing = missing.to_string();
    assert!(missing.contains("nope.mfpose"), "{missing}");
    let junk = tmp.path().join("junk.mfpose");
    std::fs::write(&junk, b"hello world, not a model").unwrap();
    let e = NetworkFile::read(&junk).err().unwrap();
    assert!(matches!(e.content(), NetworkFileError::WrongMagic), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("magic") && e.contains("junk.mfpose"), "{e}");

    // A real file, truncated.
    let device = Device::flex();
    let cfg = morefusion_model::network::NetworkConfig::tiny();
    let net = cfg.init(&device);
    let header = model_header(&cfg);
    let good = tmp.path().join("good.mfpose");
    NetworkFile::pack(header.clone(), &net, None)
        .unwrap()
        .write(&good)
        .unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let cut = tmp.path().join("cut.mfpose");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = NetworkFile::read(&cut).err().unwrap();
    assert!(
        matches!(
            e.content(),
            NetworkFileError::TruncatedSection { .. } | NetworkFileError::TruncatedBefore { .. }
        ),
        "{e:?}"
    );
    let e = e.to_string();
    assert!(e.contains("truncated"), "{e}");

    // Weights of another configuration.
    let mut other = header;
    other.network = morefusion_model::network::NetworkConfig::small();
    let mut f = NetworkFile::read(&good).unwrap();
    f.header = other;
    let e = f.network(&device).err().unwrap();
    assert!(matches!(e, NetworkFileError::WeightsMismatch(_)), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("do not fit"), "{e}");

    // A dataset folder without frames.
    let e = open_split(
        morefusion_train::config::DatasetFormat::ClutteredYcb,
        tmp.path(),
        "train",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("dataset.json"), "{e}");
}

/// Sets every float weight to NaN (a diverged run).
struct Poison;

impl burn::module::ModuleMapper for Poison {
    fn map_float<const D: usize>(
        &mut self,
        p: burn::module::Param<burn::tensor::Tensor<D>>,
    ) -> burn::module::Param<burn::tensor::Tensor<D>> {
        p.map(|t| t.mul_scalar(f32::NAN))
    }
}

/// A tiny network and the network files written of it into a scratch folder; it holds the
/// generator lock while it lives (its weights are drawn from the process's generator).
struct NetFiles {
    _generator: std::sync::MutexGuard<'static, ()>,
    tmp: tempfile::TempDir,
    device: Device,
    net: morefusion_model::network::PoseNet,
    header: morefusion_train::checkpoint::Header,
}

impl NetFiles {
    fn new() -> Self {
        let generator = common::generator_lock();
        let device = Device::flex();
        let cfg = morefusion_model::network::NetworkConfig::tiny();
        Self {
            _generator: generator,
            tmp: tempfile::tempdir().unwrap(),
            net: cfg.init(&device),
            header: model_header(&cfg),
            device,
        }
    }

    /// Writes `net` under `header` as `name`.
    fn write(
        &self,
        name: &str,
        header: &morefusion_train::checkpoint::Header,
        net: &morefusion_model::network::PoseNet,
    ) -> std::path::PathBuf {
        let path = self.tmp.path().join(name);
        NetworkFile::pack(header.clone(), net, None)
            .unwrap()
            .write(&path)
            .unwrap();
        path
    }

    /// The bytes of a good file, checked to load.
    fn good_bytes(&self) -> Vec<u8> {
        let good = self.write("good.mfpose", &self.header, &self.net);
        NetworkFile::read(&good)
            .unwrap()
            .network(&self.device)
            .unwrap();
        std::fs::read(&good).unwrap()
    }

    /// Writes the tiny network under `header` as `name`: `read` refuses it as an invalid header
    /// whose message holds `message`.
    fn refused_header(
        &self,
        name: &str,
        header: &morefusion_train::checkpoint::Header,
        message: &str,
    ) {
        let e = NetworkFile::read(&self.write(name, header, &self.net))
            .err()
            .unwrap();
        assert!(
            matches!(e.content(), NetworkFileError::InvalidHeader(_)),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(e.contains(message), "{e}");
    }
}

#[test]
fn a_flipped_byte_anywhere_in_a_network_file_is_refused() {
    let files = NetFiles::new();
    let bytes = files.good_bytes();
    // Every single flipped byte is caught (by the magic, a length, or the checksum); a sample of
    // positions over the whole file, the last 8 (the checksum itself) included.
    let flipped = files.tmp.path().join("flipped.mfpose");
    let step = (bytes.len() / 97).max(1);
    for at in (0..bytes.len())
        .step_by(step)
        .chain(bytes.len() - 8..bytes.len())
    {
        let mut b = bytes.clone();
        b[at] ^= 0x10;
        std::fs::write(&flipped, &b).unwrap();
        let e = NetworkFile::read(&flipped).err();
        assert!(
            e.is_some(),
            "a flipped byte at {at} of {} loaded",
            bytes.len()
        );
    }
    let mut b = bytes.clone();
    b[bytes.len() / 2] ^= 0x01;
    std::fs::write(&flipped, &b).unwrap();
    let e = NetworkFile::read(&flipped).err().unwrap();
    assert!(
        matches!(e.content(), NetworkFileError::ChecksumMismatch { .. }),
        "{e:?}"
    );
    let e = e.to_string();
    assert!(
        e.contains("checksum") && e.contains("flipped.mfpose"),
        "{e}"
    );
}

#[test]
fn trailing_bytes_after_a_network_file_are_refused() {
    let files = NetFiles::new();
    let mut b = files.good_bytes();
    b.extend_from_slice(b"extra");
    let path = files.tmp.path().join("trailing.mfpose");
    std::fs::write(&path, &b).unwrap();
    let e = NetworkFile::read(&path).err().unwrap();
    assert!(
        matches!(
            e.content(),
            NetworkFileError::TrailingBytes {
                count: 5,
                checksummed: true
            }
        ),
        "{e:?}"
    );
    let e = e.to_string();
    assert!(e.contains("5 unexpected bytes"), "{e}");
}

#[test]
fn format_1_is_refused_by_read_with_the_command_that_converts_it_and_read_by_read_legacy() {
    let files = NetFiles::new();
    let bytes = files.good_bytes();
    // Format 1 has no checksum.
    let mut v1 = bytes[..bytes.len() - 8].to_vec();
    v1[..8].copy_from_slice(b"MFPOSE01");
    let old = files.tmp.path().join("old.mfpose");
    std::fs::write(&old, &v1).unwrap();
    let e = NetworkFile::read(&old).err().unwrap();
    assert!(matches!(e.content(), NetworkFileError::OldFormat), "{e:?}");
    let e = e.to_string();
    assert!(
        e.contains("format 1") && e.contains("morefusion export"),
        "{e}"
    );
    NetworkFile::read_legacy(&old)
        .unwrap()
        .network(&files.device)
        .unwrap();
}

#[test]
fn network_file_headers_that_make_no_sense_are_refused() {
    let files = NetFiles::new();
    let mut h = files.header.clone();
    h.kind = "weights".into();
    files.refused_header("kind.mfpose", &h, "unknown kind");
    let mut h = files.header.clone();
    h.classes.clear();
    files.refused_header("noclass.mfpose", &h, "class table is empty");
    // A pitch the header check refuses (before typed errors this case was a NaN pitch, which
    // JSON writes as null: refused by the parser, and "pitch" matched only the file name).
    let mut h = files.header.clone();
    h.classes[0].pitch = -0.01;
    files.refused_header("negative.mfpose", &h, "grid pitch -0.01");
    let mut h = files.header.clone();
    h.classes[0].pitch = f64::NAN;
    let e = NetworkFile::read(&files.write("nan-pitch.mfpose", &h, &files.net))
        .err()
        .unwrap();
    assert!(
        matches!(e.content(), NetworkFileError::DamagedHeader(_)),
        "{e:?}"
    );
    assert!(e.to_string().contains("damaged header"), "{e}");
}

#[test]
fn a_network_file_of_nan_weights_is_read_but_refused_on_load_naming_a_weight() {
    use burn::module::Module;
    let files = NetFiles::new();
    // A whole, checksummed file.
    let nan = files.write(
        "nan.mfpose",
        &files.header,
        &files.net.clone().map(&mut Poison),
    );
    let f = NetworkFile::read(&nan).unwrap();
    let e = f.network(&files.device).err().unwrap();
    assert!(
        matches!(e, NetworkFileError::NonFiniteWeights { .. }),
        "{e:?}"
    );
    let e = e.to_string();
    assert!(e.contains("NaN or infinite"), "{e}");
}

#[test]
fn runs_are_not_damaged_by_resume_mistakes() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    let mut cfg = config(&data, 4, 1e-3);
    cfg.train.val_every = Some(2);
    let run = tmp.path().join("run");

    // --resume where there is no run.
    let e = train(&cfg, &opts(&run, true, None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("holds no run to resume"), "{e}");
    assert!(!run.join(LATEST).exists());

    // A stop request (Ctrl-C) after the first iteration: latest written, an error returned.
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let mut o = opts(&run, false, None);
    o.stop = Some(stop);
    let e = train(&cfg, &o).unwrap_err();
    assert!(
        matches!(
            e,
            TrainError::Interrupted {
                iteration: 1,
                total: 4,
                ..
            }
        ),
        "{e:?}"
    );
    let e = e.to_string();
    assert!(e.starts_with("interrupted"), "{e}");
    assert!(e.contains("after iteration 1 of 4"), "{e}");
    assert_eq!(
        NetworkFile::read(&run.join(LATEST))
            .unwrap()
            .header
            .iteration,
        1
    );

    // A temporary file a kill left behind is cleaned up by the next start; the run completes.
    let stale = run.join(".latest.mfpose.tmp4242");
    std::fs::write(&stale, b"half").unwrap();
    let s = train(&cfg, &opts(&run, true, None)).unwrap();
    assert_eq!((s.start_iteration, s.end_iteration), (1, 4));
    assert!(!stale.exists());

    // Another batch on resume: refused naming the key; accepted with the override.
    let mut longer = cfg.clone();
    longer.train.iterations = Some(5);
    longer.train.batch = 3;
    let e = train(&longer, &opts(&run, true, None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("train.batch (4 -> 3)") && e.contains("train.iterations (4 -> 5)"),
        "{e}"
    );
    let mut o = opts(&run, true, None);
    o.allow_changed_settings = true;
    let s = train(&longer, &o).unwrap();
    assert_eq!((s.start_iteration, s.end_iteration), (4, 5));

    // latest.mfpose gone, best.mfpose and the log there: --resume refuses and changes nothing;
    // a fresh start there is refused too.
    std::fs::remove_file(run.join(LATEST)).unwrap();
    let best = std::fs::read(run.join("best.mfpose")).unwrap();
    let log = std::fs::read(run.join(METRICS)).unwrap();
    let e = train(&longer, &opts(&run, true, None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("best.mfpose and metrics.jsonl") && e.contains("no latest.mfpose"),
        "{e}"
    );
    assert!(e.contains("up to iteration 5"), "{e}");
    let e = train(&longer, &opts(&run, false, None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a run is already there (best.mfpose, metrics.jsonl)"),
        "{e}"
    );
    assert_eq!(std::fs::read(run.join("best.mfpose")).unwrap(), best);
    assert_eq!(std::fs::read(run.join(METRICS)).unwrap(), log);

    // A latest.mfpose without optimiser state (e.g. best.mfpose copied over it): refused.
    std::fs::copy(run.join("best.mfpose"), run.join(LATEST)).unwrap();
    let e = train(&longer, &opts(&run, true, None)).unwrap_err();
    assert!(matches!(e, TrainError::NoOptimiserState { .. }), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("no optimiser state"), "{e}");
    assert_eq!(std::fs::read(run.join(METRICS)).unwrap(), log);
}

#[test]
fn a_batch_larger_than_the_training_split_and_zero_iterations_are_refused() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    let cfg = config(&data, 4, 1e-3);
    let mut big = cfg.clone();
    big.train.batch = 1000;
    let e = train(&big, &opts(&tmp.path().join("big"), false, None)).unwrap_err();
    assert!(
        matches!(e, TrainError::BatchTooLarge { batch: 1000, .. }),
        "{e:?}"
    );
    let e = e.to_string();
    assert!(
        e.contains("train.batch = 1000") && e.contains("instances"),
        "{e}"
    );
    let mut zero = cfg.clone();
    zero.train.iterations = Some(0);
    let e = train(&zero, &opts(&tmp.path().join("zero"), false, None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("iterations = 0"), "{e}");
}

/// The second bad-input probe: `--resume` on a dataset regenerated with other settings went on
/// silently, mixing two datasets and choosing `best.mfpose` across two validation sets; a run
/// killed before its first checkpoint could be neither resumed nor started again.
#[test]
fn a_resume_on_regenerated_data_is_refused_and_a_run_without_checkpoint_restarts() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    let mut cfg = config(&data, 4, 1e-3);
    cfg.train.val_every = Some(2);
    let run = tmp.path().join("run");
    train(&cfg, &opts(&run, false, Some(2))).unwrap();
    let before = NetworkFile::read(&run.join(LATEST)).unwrap();
    let identity = before.header.data_identity.clone().expect("recorded");
    assert!(identity.contains("dataset.json xxh3"), "{identity}");

    // The same folder regenerated with another seed: same size, other content.
    std::fs::remove_dir_all(&data).unwrap();
    dataset_with_seed(&data, 6);
    let e = train(&cfg, &opts(&run, true, None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("the data (") && e.contains("--allow-changed-settings"),
        "{e}"
    );
    assert_eq!(
        NetworkFile::read(&run.join(LATEST))
            .unwrap()
            .header
            .iteration,
        2,
        "nothing trained"
    );
    // Allowed on purpose: the best AUC of the other validation set is forgotten.
    let mut o = opts(&run, true, None);
    o.allow_changed_settings = true;
    let s = train(&cfg, &o).unwrap();
    assert_eq!((s.start_iteration, s.end_iteration), (2, 4));
    let after = NetworkFile::read(&run.join(LATEST)).unwrap();
    assert_ne!(
        after.header.data_identity.as_deref(),
        Some(identity.as_str())
    );
    assert_eq!(after.header.best_auc.map(|(_, it)| it), Some(4));

    // A run killed before its first checkpoint: a log and nothing else. A fresh start goes.
    let early = tmp.path().join("early");
    std::fs::create_dir_all(&early).unwrap();
    std::fs::write(early.join(METRICS), b"").unwrap();
    let s = train(&cfg, &opts(&early, false, Some(1))).unwrap();
    assert_eq!(s.end_iteration, 1);
}

/// `train.init`: a new run starts from a network file's weights (not the seeded ones), and a
/// file of another network or other classes is refused naming it.
#[test]
fn a_run_initialised_from_a_network_file_starts_from_its_weights() {
    let _generator = common::generator_lock();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    let source = tmp.path().join("source");
    train(&config(&data, 4, 2e-3), &opts(&source, false, None)).unwrap();
    let source_file = NetworkFile::read(&source.join(LATEST)).unwrap();

    // One step at a negligible rate: the parameters stay the file's.
    let distance = |init: Option<&std::path::Path>, out: &str| {
        let mut cfg = config(&data, 1, 1e-12);
        cfg.train.init = init.map(|p| p.to_path_buf());
        let run = tmp.path().join(out);
        train(&cfg, &opts(&run, false, None)).unwrap();
        let after = NetworkFile::read(&run.join(LATEST)).unwrap();
        assert_eq!(after.header.iteration, 1, "a new run, not a resume");
        weights(&after)
            .iter()
            .zip(weights(&source_file))
            .flat_map(|((na, a), (nb, b))| {
                assert_eq!(na, &nb);
                // Batch norm's running statistics move with the step's forward pass.
                let moved = na.contains("running_");
                a.iter()
                    .zip(b)
                    .filter(|_| !moved)
                    .map(|(x, y)| (x - y).abs())
                    .collect::<Vec<_>>()
            })
            .fold(0f32, f32::max)
    };
    let from_file = distance(Some(&source.join(LATEST)), "from-file");
    let seeded = distance(None, "seeded");
    assert!(
        from_file < 1e-6,
        "initialised run is {from_file} from the file"
    );
    assert!(seeded > 1e-3, "the seeded run is {seeded} from the file");

    // Another network: refused, naming the file and what differs.
    let mut other = config(&data, 1, 1e-3);
    other.network = morefusion_model::network::NetworkConfig::small();
    other.train.init = Some(source.join(LATEST));
    let e = train(&other, &opts(&tmp.path().join("other-net"), false, None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("latest.mfpose") && e.contains("[network]") && e.contains("differs"),
        "{e}"
    );
    // Other classes (the same network; the header names other classes): refused.
    let mut renamed = NetworkFile::read(&source.join(LATEST)).unwrap();
    renamed.header.classes[0].name = "not_this_class".into();
    let renamed_path = tmp.path().join("renamed.mfpose");
    renamed.write(&renamed_path).unwrap();
    let mut cfg = config(&data, 1, 1e-3);
    cfg.train.init = Some(renamed_path);
    let e = train(&cfg, &opts(&tmp.path().join("other-classes"), false, None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("renamed.mfpose") && e.contains("not_this_class"),
        "{e}"
    );
    // With ImageNet weights as well: refused by the config check.
    let mut both = config(&data, 1, 1e-3);
    both.train.init = Some(source.join(LATEST));
    both.train.imagenet = Some("resnet18.pth".into());
    let e = both.validate().unwrap_err().to_string();
    assert!(e.contains("imagenet and init"), "{e}");
}
