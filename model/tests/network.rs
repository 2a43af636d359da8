//! Network-level checks on flex: shapes of the paper configs, saving and loading, and bad
//! batches (fitting one batch: `fitting.rs`, seeded).

use burn::module::Module;
use burn::tensor::Device;
use morefusion_model::ModelError;
use morefusion_model::input::{FlatSample, PoseBatch, synthetic_batch};
use morefusion_model::network::NetworkConfig;
use morefusion_model::quaternion::RotationRepr;

fn check_output(cfg: NetworkConfig, b: usize, crop: usize, points: usize) {
    let cfg_has_coordinates = cfg.has_coordinates();
    let device = Device::flex();
    let net = cfg.init(&device);
    let batch = synthetic_batch(b, crop, points, 32, 100, 1, &device);
    let out = net.forward(&batch);
    assert_eq!(out.rotation.dims(), [b, points, 3, 3]);
    assert_eq!(out.translation.dims(), [b, points, 3]);
    assert_eq!(out.confidence.dims(), [b, points]);
    // Every point's rotation is orthonormal: R^T R = I.
    let rtr = out
        .rotation
        .clone()
        .swap_dims(2, 3)
        .matmul(out.rotation.clone())
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    for (k, v) in rtr.iter().enumerate() {
        let (i, j) = ((k / 3) % 3, k % 3);
        assert!(
            (v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-3,
            "R^T R entry {k}: {v}"
        );
    }
    let c = out
        .confidence
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(c.iter().all(|&v| v > 0.0 && v < 1.0));
    let (q, t, conf) = out.best();
    assert_eq!((q.dims(), t.dims(), conf.dims()), ([b, 3, 3], [b, 3], [b]));
    assert_eq!(
        out.coordinates.as_ref().map(|c| c.dims()),
        cfg_has_coordinates.then_some([b, points, 3])
    );
}

#[test]
fn paper_configs_give_per_point_poses() {
    check_output(NetworkConfig::paper(), 1, 256, 1000);
    check_output(NetworkConfig::paper_densefusion(), 1, 256, 1000);
    check_output(NetworkConfig::small(), 2, 128, 500);
    check_output(
        NetworkConfig::tiny().with_rotation(RotationRepr::SixD),
        2,
        32,
        64,
    );
    check_output(
        NetworkConfig::small_densefusion().with_rotation(RotationRepr::SixD),
        2,
        64,
        100,
    );
    check_output(NetworkConfig::tiny().with_coordinates(true), 2, 32, 64);
    check_output(
        NetworkConfig::tiny_densefusion().with_coordinates(true),
        2,
        32,
        64,
    );
}

#[test]
fn saved_and_loaded_model_gives_identical_outputs() {
    let device = Device::flex();
    let cfg = NetworkConfig::tiny();
    let net = cfg.init(&device);
    let batch = synthetic_batch(2, 32, 64, 32, 50, 4, &device);
    let before = net
        .forward(&batch)
        .translation
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.bpk");
    net.save(&path).unwrap();
    let fresh = cfg.init(&device);
    assert_ne!(
        fresh
            .forward(&batch)
            .translation
            .into_data()
            .try_to_vec::<f32>()
            .unwrap(),
        before
    );
    let loaded = fresh.load(&path).unwrap();
    let after = loaded
        .forward(&batch)
        .translation
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(
        before
            .iter()
            .zip(&after)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    // Another configuration or a truncated file is an error, not a panic.
    let other = NetworkConfig::small().init(&device);
    assert!(matches!(
        other.load(&path),
        Err(ModelError::CheckpointMismatch { .. })
    ));
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    assert!(cfg.init(&device).load(&path).is_err());
    let e = cfg
        .init(&device)
        .load(&dir.path().join("missing.bpk"))
        .unwrap_err();
    assert!(matches!(e, ModelError::CheckpointNotFound { .. }), "{e:?}");
    assert!(
        e.to_string().contains("missing.bpk: checkpoint not found"),
        "{e}"
    );
    let _ = net.num_params();
}

#[test]
fn bad_batches_are_errors() {
    let device = Device::flex();
    let ok = FlatSample {
        rgb: vec![0.0; 3 * 8 * 8],
        pixels: vec![0; 4],
        points: vec![0.0; 12],
        origin: [0.0; 3],
        pitch: 0.01,
        class_id: 3,
        occupancy: vec![0.0; 4 * 32 * 32 * 32],
        quaternion: [1.0, 0.0, 0.0, 0.0],
        translation: [0.0; 3],
        model_points: vec![0.0; 6],
        symmetric: 0.0,
    };
    assert!(PoseBatch::stack(std::slice::from_ref(&ok), 8, 32, &device).is_ok());
    let mut short = ok.clone();
    short.points.pop();
    let err = PoseBatch::stack(&[ok.clone(), short], 8, 32, &device).unwrap_err();
    assert!(
        matches!(err, ModelError::BatchShapes { sample: 1, .. }),
        "{err:?}"
    );
    let err = err.to_string();
    assert!(
        err.contains("sample 1") && err.contains("mismatched"),
        "{err}"
    );
    let mut unknown = ok;
    // Beyond the most classes a network may have (the network's own count is checked where
    // it is known: the training set-up and the network file's class table).
    unknown.class_id = 1001;
    let err = PoseBatch::stack(&[unknown], 8, 32, &device).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::BatchClass {
                sample: 0,
                class: 1001,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("class id 1001"), "{err}");
}

#[test]
fn configs_round_trip_through_toml() {
    for cfg in [
        NetworkConfig::paper(),
        NetworkConfig::small_densefusion(),
        NetworkConfig::tiny(),
    ] {
        let text = toml::to_string(&cfg).unwrap();
        let back = NetworkConfig::from_toml(&text).unwrap();
        assert_eq!(format!("{back:?}"), format!("{cfg:?}"));
    }
}

/// The shipped `configs/network-*.toml` are the presets (regenerate them with
/// `MOREFUSION_WRITE_CONFIGS=1 cargo test -p morefusion-model --release shipped`).
#[test]
fn shipped_network_configs_are_the_presets() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let presets = [
        ("paper", NetworkConfig::paper()),
        ("paper-densefusion", NetworkConfig::paper_densefusion()),
        ("small", NetworkConfig::small()),
        ("small-densefusion", NetworkConfig::small_densefusion()),
        ("tiny", NetworkConfig::tiny()),
    ];
    for (name, cfg) in presets {
        let path = dir.join(format!("network-{name}.toml"));
        if std::env::var("MOREFUSION_WRITE_CONFIGS").is_ok() {
            let text = format!(
                "# Network preset `{name}` (NetworkConfig::{}).\n{}",
                name.replace('-', "_"),
                toml::to_string(&cfg).unwrap()
            );
            std::fs::write(&path, text).unwrap();
        }
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let parsed = NetworkConfig::from_toml(&text).unwrap();
        assert_eq!(
            format!("{parsed:?}"),
            format!("{cfg:?}"),
            "{}",
            path.display()
        );
    }
}
