//! RGB-D odometry on generated sequences: drift against the true camera path.

use morefusion_data::geometry::{OrganizedCloud, Pose};
use morefusion_data::models::ModelSet;
use morefusion_generate::{GeneratorConfig, make_scene};
use morefusion_infer::odometry::{Odometry, OdometryConfig, TrajectoryErrors};
use rand::{RngExt, SeedableRng};

/// Axial depth noise of a Kinect-like sensor, metres (Nguyen et al. 2012):
/// 1.2 mm + 1.9 mm x (z - 0.4 m)^2 per metre squared.
fn depth_sigma(z: f64) -> f64 {
    0.0012 + 0.0019 * (z - 0.4).powi(2)
}

/// Tracks every frame of a generated scene (the first anchored at its true pose), with sensor
/// noise added to the depth. Returns the drift, the number of frames lost and the estimated
/// camera poses.
fn track_scene(frames: u32, scene: u32) -> (TrajectoryErrors, usize, Vec<Pose>) {
    let models = ModelSet::procedural();
    // The authors' trajectories: 15-30 cm between the default 15 frames, and near the zenith
    // the look-at camera spins about its optical axis by up to 90 degrees between frames.
    let cfg = GeneratorConfig {
        frames,
        ..GeneratorConfig::default()
    };
    let (_, frames) = make_scene(&models, &cfg, 7, scene).unwrap();
    let mut odo = Odometry::new(OdometryConfig::default()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(scene as u64);
    // A standard normal sample (Box-Muller).
    let mut unit = move || {
        let (u1, u2): (f64, f64) = (rng.random(), rng.random());
        (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let mut pairs: Vec<(Pose, Pose)> = Vec::new();
    let mut lost = 0;
    for f in &frames {
        let intr = f.meta.intrinsics().unwrap();
        let depth: Vec<f32> = f
            .depth
            .iter()
            .map(|&d| {
                let z = d as f64 / f.meta.depth_scale;
                if z > 0.0 {
                    (z + depth_sigma(z) * unit()) as f32
                } else {
                    0.0
                }
            })
            .collect();
        let cloud = OrganizedCloud::from_depth(&depth, &intr).unwrap();
        let truth = f.meta.cam_to_world.unwrap();
        match odo.track(&cloud, Some(truth)) {
            Ok(t) => pairs.push((t.cam_to_world, truth)),
            Err(e) => {
                eprintln!("scene {scene}: {e}");
                lost += 1;
                pairs.push((odo.pose().unwrap(), truth));
            }
        }
    }
    let estimates = pairs.iter().map(|(e, _)| *e).collect();
    (TrajectoryErrors::compute(&pairs).unwrap(), lost, estimates)
}

#[test]
fn odometry_tracks_noisy_generated_sequences_with_little_drift() {
    for scene in 0..3 {
        let t = std::time::Instant::now();
        let (e, lost, _) = track_scene(15, scene);
        eprintln!(
            "scene {scene}, {} frames ({:.1} s): path {:.2} m, ATE {:.1} mm, max {:.1} mm / {:.2} deg, final {:.1} mm / {:.2} deg, RPE {:.2} mm / {:.3} deg, lost {lost}",
            e.frames,
            t.elapsed().as_secs_f64(),
            e.path_length,
            e.ate_rmse * 1e3,
            e.max_translation * 1e3,
            e.max_rotation_deg,
            e.final_translation * 1e3,
            e.final_rotation_deg,
            e.rpe_translation * 1e3,
            e.rpe_rotation_deg
        );
        assert_eq!(lost, 0, "scene {scene}");
        assert!(e.path_length > 1.0, "scene {scene}: {e:?}");
        assert!(
            e.ate_rmse < 0.01 && e.max_rotation_deg < 1.0,
            "scene {scene}: {e:?}"
        );
    }
}

/// The same frames give the same camera poses, bit for bit, on one thread and on three: the
/// registration's sums do not depend on how the work is split.
#[test]
fn odometry_is_bit_reproducible_whatever_the_thread_count() {
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| track_scene(4, 1).2)
    };
    let (one, three) = (on(1), on(3));
    assert_eq!(one.len(), 4);
    for (k, (a, b)) in one.iter().zip(&three).enumerate() {
        assert_eq!(a.to_homogeneous(), b.to_homogeneous(), "frame {k}");
    }
}
