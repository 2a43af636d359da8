//! Refinement of a generated frame's perturbed poses: ICC, ICP and ICC+ICP all lower the error.

mod common;

use burn::tensor::Device;
use morefusion_data::frame::ClutteredYcb;
use morefusion_data::geometry::Pose;
use morefusion_data::metrics::add;
use morefusion_data::models::ModelSet;
use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};
use morefusion_infer::refine::{Hypothesis, IccModels, Method, RefineConfig, refine_frame};
use nalgebra::{Translation3, Unit, UnitQuaternion, Vector3};

#[test]
fn refinement_lowers_the_error_of_perturbed_poses() {
    let tmp = tempfile::tempdir().unwrap();
    let models = ModelSet::procedural();
    let cfg = GeneratorConfig {
        frames: 1,
        ..GeneratorConfig::default()
    };
    generate(
        &models,
        &cfg,
        &GenerateOptions {
            out: tmp.path().into(),
            scenes: 2,
            seed: 11,
            jobs: 0,
        },
        &|_, _, _| {},
    )
    .unwrap();
    let ds = ClutteredYcb::open(tmp.path()).unwrap();
    let device = Device::flex().autodiff();
    let mut icc_models = IccModels::default();
    let mut totals = [0.0f64; 4];
    let mut count = 0;
    for scene in 0..2 {
        let frame = ds.read_frame(scene, 0).unwrap();
        let hyps: Vec<Hypothesis> = frame
            .instances
            .iter()
            .filter(|i| i.class_id > 0 && i.visibility.unwrap_or(0.0) > 0.3)
            .enumerate()
            .map(|(k, i)| {
                let s = if k % 2 == 0 { 1.0 } else { -1.0 };
                let axis = Unit::new_normalize(Vector3::new(0.4, s, -0.3));
                Hypothesis {
                    instance_id: i.id,
                    class_id: i.class_id,
                    pose: Pose::from_parts(
                        Translation3::from(
                            i.cad_to_cam.translation.vector
                                + Vector3::new(0.007 * s, -0.005, 0.006),
                        ),
                        UnitQuaternion::from_axis_angle(&axis, 0.15) * i.cad_to_cam.rotation,
                    ),
                }
            })
            .collect();
        assert!(!hyps.is_empty());
        for (mi, method) in Method::ALL.iter().enumerate() {
            let (poses, warnings) = refine_frame(
                &frame,
                &hyps,
                &models,
                &mut icc_models,
                *method,
                &RefineConfig::default(),
                &device,
            );
            assert!(warnings.is_empty(), "{warnings:?}");
            for (h, p) in hyps.iter().zip(&poses) {
                assert!(p.to_homogeneous().iter().all(|v| v.is_finite()));
                let inst = frame
                    .instances
                    .iter()
                    .find(|x| x.id == h.instance_id)
                    .unwrap();
                let m = models.require(h.class_id).unwrap();
                totals[mi] += add(&m.points, &inst.cad_to_cam, p);
            }
        }
        count += hyps.len();
    }
    let mean = totals.map(|t| t / count as f64 * 1000.0);
    eprintln!(
        "mean ADD (mm) none {:.1}, icp {:.1}, icc {:.1}, icc+icp {:.1}",
        mean[0], mean[1], mean[2], mean[3]
    );
    assert!(mean[2] < 0.6 * mean[0], "ICC did not help: {mean:?}");
    assert!(mean[1] < 0.6 * mean[0], "ICP did not help: {mean:?}");
    assert!(mean[3] < 0.6 * mean[0], "ICC+ICP did not help: {mean:?}");
    assert!("icc+icp".parse::<Method>().is_ok());
    assert!(
        "icx"
            .parse::<Method>()
            .unwrap_err()
            .to_string()
            .contains("icx")
    );
}

/// Class-level hypotheses (a BOP results CSV has no instance ids) go to the instance of their
/// class whose observed points are nearest: two objects of one class and one of another.
#[test]
fn class_level_hypotheses_are_given_the_nearest_instance_of_their_class() {
    use morefusion_infer::refine::assign_instances;
    let models = ModelSet::procedural();
    let (a, b) = (models.get(5).unwrap(), models.get(13).unwrap());
    let at =
        |x: f64, y: f64| Pose::from_parts(Translation3::new(x, y, 0.1), UnitQuaternion::identity());
    let (frame, _) = common::view_from(
        &[(a, at(-0.12, 0.0)), (a, at(0.12, 0.0)), (b, at(0.0, 0.12))],
        nalgebra::Point3::new(0.0, -0.3, 0.8),
    );
    let truth = |id: u16| {
        frame
            .instances
            .iter()
            .find(|i| i.id == id)
            .unwrap()
            .cad_to_cam
    };
    let nudge = |p: Pose, dx: f64| {
        Pose::from_parts(
            Translation3::from(p.translation.vector + Vector3::new(dx, 0.01, -0.01)),
            p.rotation,
        )
    };
    let hyps = vec![
        (5, nudge(truth(2), 0.02), 0.9),
        (13, nudge(truth(3), -0.01), 0.5),
        (5, nudge(truth(1), -0.02), 0.7),
        // A third object of class 5 where none is: no instance left within reach.
        (5, nudge(truth(2), 0.5), 0.1),
        // A class the frame does not have.
        (7, truth(1), 0.8),
    ];
    assert_eq!(
        assign_instances(&frame, &hyps),
        vec![Some(2), Some(3), Some(1), None, None]
    );
}
