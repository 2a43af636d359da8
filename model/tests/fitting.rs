//! Tiny networks fit one batch: the loss falls tenfold, the coordinate head reaches the true
//! pose. Each fit starts from a seeded initialisation, one fit at a time (the flex generator
//! is one per process; a fit holds [`GENERATOR`] from its seeding to its last dropout mask, and
//! no other test binary's tests share the process). Unseeded, the limits failed by chance:
//! over seeds 0-15 the six-D overfit took 64-163 steps and missed 300 once (seed 8); over
//! seeds 0-11 DenseFusion*'s coordinate fit took 26-266 steps, and once missed 400 in CI.

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use morefusion_model::input::{PoseBatch, synthetic_batch};
use morefusion_model::loss::{CONFIDENCE_LAMBDA, pose_loss};
use morefusion_model::network::{NetworkConfig, PoseNet};
use morefusion_model::quaternion::RotationRepr;
use std::sync::{Mutex, MutexGuard};

/// Seeds the flex generator before each network's initialisation.
const INIT_SEED: u64 = 11;

/// Optimisation steps allowed for the coordinate fit to reach its tolerance.
const MAX_STEPS: usize = 400;

/// Optimisation steps allowed for the loss to fall tenfold.
const OVERFIT_STEPS: usize = 300;

/// Held by a fit from its seeding to its end, so that no other fit draws in between.
static GENERATOR: Mutex<()> = Mutex::new(());

/// The network initialised on a flex autodiff device whose generator is seeded with
/// [`INIT_SEED`], the batch it fits, and the lock that keeps the generator to this fit.
fn seeded_start(cfg: &NetworkConfig) -> (PoseNet, PoseBatch, MutexGuard<'static, ()>) {
    let guard = GENERATOR
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let device = Device::flex().autodiff();
    device.seed(INIT_SEED);
    let net = cfg.init(&device);
    let batch = synthetic_batch(2, 32, 64, 32, 50, 3, &device);
    (net, batch, guard)
}

/// With the coordinate head, one batch is fitted until the estimate of the asymmetric sample
/// (the rigid fit's rotation of its points to their predicted coordinates, the best point's
/// translation) is its true pose (within 5 degrees and 5 mm), which it is not at the start.
#[test]
fn tiny_models_with_coordinates_fit_one_batch_to_the_true_pose() {
    for cfg in [NetworkConfig::tiny(), NetworkConfig::tiny_densefusion()] {
        let reached = fit_coordinates(cfg.with_coordinates(true));
        assert!(
            reached.is_some(),
            "the coordinate fit did not reach 5 degrees / 5 mm in {MAX_STEPS} steps"
        );
    }
}

/// The step at which the fit reached the tolerance, `None` if it did not in [`MAX_STEPS`].
fn fit_coordinates(cfg: NetworkConfig) -> Option<usize> {
    use nalgebra::{Matrix3, UnitQuaternion, Vector3};
    let (mut net, batch, _generator) = seeded_start(&cfg);
    let q: Vec<f32> = batch.quaternion.clone().into_data().try_to_vec().unwrap();
    let t: Vec<f32> = batch.translation.clone().into_data().try_to_vec().unwrap();
    let r_true = *UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        f64::from(q[0]),
        f64::from(q[1]),
        f64::from(q[2]),
        f64::from(q[3]),
    ))
    .to_rotation_matrix()
    .matrix();
    let t_true = Vector3::new(f64::from(t[0]), f64::from(t[1]), f64::from(t[2]));
    let error = |r: &Matrix3<f64>, t: &Vector3<f64>| {
        let c = ((r.transpose() * r_true).trace() - 1.0) / 2.0;
        (c.clamp(-1.0, 1.0).acos().to_degrees(), (t - t_true).norm())
    };
    let mut optim = AdamConfig::new().init();
    let mut start = None;
    for step in 0..MAX_STEPS {
        let out = net.forward(&batch);
        let est = out.estimates(&batch.points, &batch.symmetric);
        assert!(est[0].fitted && !est[1].fitted, "sample 1 is symmetric");
        let (deg, m) = error(&est[0].rotation, &est[0].translation);
        let start = *start.get_or_insert((deg, m));
        if deg < 5.0 && m < 5e-3 {
            assert!(
                start.0 > 10.0,
                "the untrained fit is already right: {start:?}"
            );
            eprintln!("{start:?} -> ({deg:.2} deg, {m:.4} m) at step {step}");
            return Some(step);
        }
        let loss = pose_loss(&out, &batch, step >= 100, CONFIDENCE_LAMBDA);
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(3e-3, net, grads);
    }
    None
}

#[test]
fn tiny_model_with_six_d_rotations_overfits_one_batch() {
    overfit(NetworkConfig::tiny().with_rotation(RotationRepr::SixD));
}

#[test]
fn tiny_model_overfits_one_batch() {
    overfit(NetworkConfig::tiny());
}

/// The loss falls below a tenth of its first value within [`OVERFIT_STEPS`].
fn overfit(cfg: NetworkConfig) {
    let (mut net, batch, _generator) = seeded_start(&cfg);
    let mut optim = AdamConfig::new().init();
    let mut first = None;
    let mut last = f32::MAX;
    for step in 0..OVERFIT_STEPS {
        let out = net.forward(&batch);
        let loss = pose_loss(&out, &batch, step >= 100, CONFIDENCE_LAMBDA);
        let value: f32 = loss.clone().into_scalar();
        first.get_or_insert(value);
        last = value;
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(3e-3, net, grads);
        if value < first.unwrap() / 10.0 {
            eprintln!("loss {} -> {value} at step {step}", first.unwrap());
            return;
        }
    }
    panic!(
        "loss went from {} to {last} in {OVERFIT_STEPS} steps, not 10x lower",
        first.unwrap()
    );
}
