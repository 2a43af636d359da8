//! ICC on rendered views of procedural objects: interpenetrating boxes are separated back onto
//! their observed surfaces, an object in observed free space is pushed out, bad input is safe.

mod common;

use burn::tensor::Device;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{Intrinsics, Pose};
use morefusion_data::models::{GRID_DIM, ModelSet, ObjectModel};
use morefusion_infer::icc::{IccConfig, IccModel, IccObject, icc};
use morefusion_infer::icp::{IcpConfig, icp};
use morefusion_inputs::grids::{GridFrame, observed_grids};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

/// The sugar box: a plain cuboid 9 x 17.5 x 4.5 cm.
const BOX_CLASS: u32 = 3;

/// World = camera-looking-down frame; objects near the world origin, camera 0.6 m away.
const EYE: [f64; 3] = [0.0, -0.35, 0.5];

fn camera() -> (Intrinsics, Pose) {
    common::camera_at(Point3::from(EYE))
}

/// Renders `objects` (model, cad-to-world) and returns the frame (camera frame poses).
fn view(objects: &[(&ObjectModel, Pose)]) -> Frame {
    common::view_from(objects, Point3::from(EYE)).0
}

/// The ICC input of instance `k` of `frame` with hypothesis `pose`: grid centred at the true
/// centre, observed target and no-entry (other surfaces + free space) grids.
fn object<'a>(
    frame: &Frame,
    k: usize,
    model: &ObjectModel,
    icc_model: &'a IccModel,
    pose: Pose,
) -> IccObject<'a> {
    let truth = frame.instances[k].cad_to_cam;
    let aabb = model.aabb();
    let centre = truth * nalgebra::center(&aabb.min, &aabb.max);
    let grid = GridFrame::centred(&centre, model.pitch(), GRID_DIM);
    let cloud = frame.cloud();
    let g = observed_grids(frame, &cloud, frame.instances[k].id, &grid);
    IccObject {
        model: icc_model,
        pose,
        grid,
        noentry: (0..grid.len())
            .map(|i| g.nontarget[i] || g.free[i])
            .collect(),
        target: g.target,
    }
}

/// Deepest point of `a` (at `pa`) inside `b` (at `pb`), metres.
fn penetration(a: &IccModel, pa: &Pose, bm: &ObjectModel, pb: &Pose) -> f64 {
    let to_b = pb.inverse() * pa;
    a.points
        .iter()
        .map(|p| bm.signed_distance(&(to_b * p.cast::<f64>()).cast::<f32>()) as f64)
        .fold(0.0, f64::max)
}

fn add(model: &ObjectModel, a: &Pose, b: &Pose) -> f64 {
    model
        .points
        .iter()
        .map(|p| {
            let p = p.cast::<f64>();
            (a * p - b * p).norm()
        })
        .sum::<f64>()
        / model.points.len() as f64
}

/// Two sugar boxes side by side, 5 mm apart, lying flat, each hypothesis pushed `shift` metres
/// towards the other, the first one's also turned by `turn`.
struct TwoBoxes {
    models: ModelSet,
    icc_model: IccModel,
    frame: Frame,
    /// Hypotheses and true poses (camera frame).
    ha: Pose,
    hb: Pose,
    ta: Pose,
    tb: Pose,
}

impl TwoBoxes {
    fn new(shift: f64, turn: UnitQuaternion<f64>) -> Self {
        let models = ModelSet::procedural();
        let m = models.require(BOX_CLASS).unwrap();
        let icc_model = IccModel::from_object(m);
        let ext = m.aabb();
        let width = ext.max.x - ext.min.x;
        let gap = 0.005;
        let world_a = Pose::from_parts(
            Translation3::new(-(width + gap) / 2.0, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        let world_b = Pose::from_parts(
            Translation3::new((width + gap) / 2.0, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        let frame = view(&[(m, world_a), (m, world_b)]);
        let (ta, tb) = (frame.instances[0].cad_to_cam, frame.instances[1].cad_to_cam);
        let (_, cam_to_world) = camera();
        let shift = cam_to_world.inverse().rotation * Vector3::new(shift, 0.0, 0.0);
        let ha = Pose::from_parts(
            Translation3::from(ta.translation.vector + shift),
            turn * ta.rotation,
        );
        let hb = Pose::from_parts(
            Translation3::from(tb.translation.vector - shift),
            tb.rotation,
        );
        Self {
            models,
            icc_model,
            frame,
            ha,
            hb,
            ta,
            tb,
        }
    }

    fn model(&self) -> &ObjectModel {
        self.models.require(BOX_CLASS).unwrap()
    }

    /// The ICC input of both boxes.
    fn objects(&self) -> Vec<IccObject<'_>> {
        let m = self.model();
        vec![
            object(&self.frame, 0, m, &self.icc_model, self.ha),
            object(&self.frame, 1, m, &self.icc_model, self.hb),
        ]
    }
}

#[test]
fn interpenetrating_boxes_are_separated_onto_their_observed_surfaces() {
    // 1.25 cm each: 2 cm of interpenetration.
    let set_up = TwoBoxes::new(0.0125, UnitQuaternion::identity());
    let (icc_model, frame) = (&set_up.icc_model, &set_up.frame);
    let (ha, hb, ta, tb) = (set_up.ha, set_up.hb, set_up.ta, set_up.tb);
    let m = set_up.model();
    let before = penetration(icc_model, &ha, m, &hb);
    // The faces overlap by 2 cm; the deepest solid sample point (voxel centres at the class
    // pitch, 6 mm) sits a little less deep.
    assert!(
        before > 0.012 && before <= 0.02,
        "set-up penetration {before}"
    );
    let objects = set_up.objects();
    let device = Device::flex().autodiff();
    let r = icc(&objects, &IccConfig::default(), &device).unwrap();
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert!(r.refined.iter().all(|&x| x));
    let after = penetration(icc_model, &r.poses[0], m, &r.poses[1]);
    let (ea, eb) = (add(m, &r.poses[0], &ta), add(m, &r.poses[1], &tb));
    eprintln!(
        "penetration {:.1} -> {:.1} mm in {} iterations; ADD {:.1} / {:.1} mm (from {:.1} / {:.1}); loss {:.3} -> {:.3}",
        before * 1e3,
        after * 1e3,
        r.iterations,
        ea * 1e3,
        eb * 1e3,
        add(m, &ha, &ta) * 1e3,
        add(m, &hb, &tb) * 1e3,
        r.losses[0],
        r.losses.last().unwrap()
    );
    assert!(after <= 0.1 * before, "penetration {before} -> {after}");
    assert!(ea < 0.005 && eb < 0.005, "ICC ADD {ea} / {eb}");
    // ICP on the observed points after ICC keeps them there.
    let cloud = frame.cloud();
    for (k, (pose, truth)) in r.poses.iter().zip([ta, tb]).enumerate() {
        let observed: Vec<Point3<f64>> = (0..frame.label.len())
            .filter(|&i| frame.label[i] == k as u16 + 1)
            .filter_map(|i| {
                let w = frame.width();
                cloud.get(i as u32 % w, i as u32 / w).map(|p| p.cast())
            })
            .collect();
        let pts: Vec<Point3<f64>> = m.points.iter().map(|p| p.cast()).collect();
        let refined = icp(&observed, &pts, pose, &IcpConfig::default()).unwrap();
        let e = add(m, &refined, &truth);
        eprintln!("  ICC + ICP ADD {:.1} mm", e * 1e3);
        assert!(e < 0.005, "ICC + ICP ADD {e}");
    }
}

#[test]
fn an_object_in_observed_free_space_is_pushed_out() {
    let models = ModelSet::procedural();
    let m = models.require(BOX_CLASS).unwrap();
    let icc_model = IccModel::from_object(m);
    let frame = view(&[(m, Pose::identity())]);
    let truth = frame.instances[0].cad_to_cam;
    // 2 cm towards the camera: into the free space in front of the observed surface.
    let toward = -truth.translation.vector.normalize() * 0.02;
    let start = Pose::from_parts(
        Translation3::from(truth.translation.vector + toward),
        truth.rotation,
    );
    let o = object(&frame, 0, m, &icc_model, start);
    let free_fraction = |pose: &Pose| {
        let n = icc_model
            .points
            .iter()
            .filter(|p| {
                o.grid
                    .voxel_of(&(pose * p.cast::<f64>()))
                    .is_some_and(|v| o.noentry[v])
            })
            .count();
        n as f64 / icc_model.points.len() as f64
    };
    let before = free_fraction(&start);
    let device = Device::flex().autodiff();
    let r = icc(std::slice::from_ref(&o), &IccConfig::default(), &device).unwrap();
    let after = free_fraction(&r.poses[0]);
    let (e0, e1) = (add(m, &start, &truth), add(m, &r.poses[0], &truth));
    eprintln!(
        "points in no-entry space {before:.3} -> {after:.3}; ADD {:.1} -> {:.1} mm",
        e0 * 1e3,
        e1 * 1e3
    );
    assert!(before > 0.05, "set-up: {before}");
    assert!(after < 0.5 * before, "{before} -> {after}");
    assert!(e1 < 0.5 * e0, "ADD {e0} -> {e1}");
}

#[test]
fn bad_input_leaves_objects_unrefined_and_never_yields_nan() {
    let models = ModelSet::procedural();
    let m = models.require(BOX_CLASS).unwrap();
    let icc_model = IccModel::from_object(m);
    let empty_model = IccModel {
        points: vec![],
        sdf: vec![],
        surface: vec![],
    };
    let frame = view(&[(m, Pose::identity())]);
    let truth = frame.instances[0].cad_to_cam;
    let mut nan = truth;
    nan.translation.vector.x = f64::NAN;
    let good = object(&frame, 0, m, &icc_model, truth);
    let mut no_points = good.clone();
    no_points.model = &empty_model;
    let mut bad_pose = good.clone();
    bad_pose.pose = nan;
    // An empty grid: nothing observed, nothing forbidden.
    let mut empty = good.clone();
    empty.target = vec![false; empty.grid.len()];
    empty.noentry = vec![false; empty.grid.len()];
    let device = Device::flex().autodiff();
    let r = icc(
        &[bad_pose, no_points, empty],
        &IccConfig::default(),
        &device,
    )
    .unwrap();
    assert_eq!(r.refined, vec![false, false, true]);
    assert_eq!(r.warnings.len(), 2, "{:?}", r.warnings);
    assert!(r.poses[2].to_homogeneous().iter().all(|v| v.is_finite()));
    assert!(r.losses.iter().all(|l| l.is_finite()));
    // A grid of the wrong size is an error.
    let mut wrong = good.clone();
    wrong.target.pop();
    assert!(icc(&[wrong], &IccConfig::default(), &device).is_err());
}

/// A hypothesis tens of centimetres from its object (a weak estimator's, or another method's
/// BOP file): none of its points reaches its grid, the objective is a constant, and ICC leaves
/// the pose where it is instead of panicking in `backward` (second bad-input probe).
#[test]
fn a_pose_far_from_its_grid_is_left_unmoved_without_a_panic() {
    let models = ModelSet::procedural();
    let m = models.require(BOX_CLASS).unwrap();
    let icc_model = IccModel::from_object(m);
    let frame = view(&[(m, Pose::identity())]);
    let mut far = frame.instances[0].cad_to_cam;
    far.translation.vector.x += 0.4;
    let objects = [object(&frame, 0, m, &icc_model, far)];
    let device = Device::flex().autodiff();
    let (loss, grad) =
        morefusion_infer::icc::icc_objective(&objects, &IccConfig::default(), &device);
    assert!(loss.is_finite());
    assert!(grad.iter().all(|&g| g == 0.0), "{grad:?}");
    let r = icc(&objects, &IccConfig::default(), &device).unwrap();
    let moved = (r.poses[0].translation.vector - far.translation.vector).norm();
    assert!(moved < 1e-9, "moved {moved} m");
}

/// The gradient of the ICC objective in q and t, from autodiff, against central finite
/// differences on the interpenetrating-boxes set-up (rotated as well as shifted, so that the
/// quaternion components matter). A detached graph would give zeros; a wrong chain rule through
/// the quaternion, the wrong sign or scale. The objective is only piecewise smooth (which point
/// is nearest to a voxel, and so its interior / surface weight, is a constant of the step), so
/// differences over a tenth of a voxel agree within 50% (measured: 0.4-34%), not to machine
/// precision.
#[test]
fn the_icc_gradient_matches_finite_differences_in_q_and_t() {
    let set_up = TwoBoxes::new(0.012, UnitQuaternion::from_euler_angles(0.05, -0.08, 0.1));
    let ha = set_up.ha;
    let objects = set_up.objects();
    let device = Device::flex().autodiff();
    let cfg = IccConfig::default();
    let (loss, grad) = morefusion_infer::icc::icc_objective(&objects, &cfg, &device);
    assert!(loss.is_finite());
    // Central differences of object 0's parameters (w, x, y, z, tx, ty, tz). The quaternion is
    // perturbed without renormalising: the objective normalises it, as the optimiser sees it.
    let q = ha.rotation.quaternion();
    let t = ha.translation.vector;
    let base = [q.w, q.i, q.j, q.k, t.x, t.y, t.z];
    let at = |v: &[f64; 7]| {
        let mut o = objects.clone();
        o[0].pose = Pose::from_parts(
            Translation3::new(v[4], v[5], v[6]),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3])),
        );
        morefusion_infer::icc::icc_objective(&o, &cfg, &device).0
    };
    let mut checked = 0;
    for i in 0..7 {
        // Steps of about a tenth of a voxel (pitch ~6 mm) in t, and ~0.01 rad in q.
        let h = if i < 4 { 5e-3 } else { 5e-4 };
        let (mut plus, mut minus) = (base, base);
        plus[i] += h;
        minus[i] -= h;
        let fd = (at(&plus) - at(&minus)) / (2.0 * h);
        let g = grad[i];
        eprintln!("param {i}: autodiff {g:+.4}, finite difference {fd:+.4}");
        if fd.abs() > 0.05 {
            assert!(
                g * fd > 0.0 && (g - fd).abs() <= 0.5 * fd.abs(),
                "param {i}: autodiff {g} vs finite difference {fd}"
            );
            checked += 1;
        }
    }
    assert!(
        checked >= 3,
        "only {checked} parameters had a measurable slope"
    );
    let norm_t = grad[4..7].iter().map(|g| g * g).sum::<f64>().sqrt();
    let norm_q = grad[0..4].iter().map(|g| g * g).sum::<f64>().sqrt();
    assert!(
        norm_t > 0.0 && norm_q > 0.0,
        "a zero gradient: q {norm_q}, t {norm_t}"
    );
}

/// The ICC objective's gradient on every parameter of both objects (14: quaternion and
/// translation of each) against central differences, tight enough to catch a wrong chain rule.
///
/// The default objective is not smooth enough for that: each voxel's interior / surface weight
/// comes from its nearest point (piecewise constant in the pose), and with `delta_t = 2` voxels
/// a point reaches cells outside the 3x3x3 neighbourhood the voxelisation visits, so cells
/// jump in and out as points cross voxel faces. Both make the objective discontinuous, and a
/// finite difference across a jump is wrong by jump / 2h however small h is. With the weights
/// off and `delta_t = 1` voxel (every cell within reach is in the neighbourhood) the objective
/// is continuous and piecewise smooth: its derivative only kinks where a voxel's nearest point
/// changes, and over ~1,000 points such a kink inside one step moves the difference by far less
/// than the tolerance. Steps: 1e-4 m in t (1/60 of a ~6 mm voxel: no point moves far enough to
/// cross many kinks) and 1e-3 in q (a comparable motion at the objects' ~5 cm radius); the f32
/// objective (~1) rounds at ~1e-7, so differences carry ~1e-3 of round-off in t, 1e-4 in q.
/// Tolerance: 5% of the slope plus 0.02.
#[test]
fn the_smooth_icc_objective_matches_central_differences_on_every_parameter() {
    let set_up = TwoBoxes::new(0.012, UnitQuaternion::from_euler_angles(0.05, -0.08, 0.1));
    let objects = set_up.objects();
    let device = Device::flex().autodiff();
    let cfg = IccConfig {
        threshold_voxels: 1.0,
        sdf_weighting: false,
        ..IccConfig::default()
    };
    let (loss, grad) = morefusion_infer::icc::icc_objective(&objects, &cfg, &device);
    assert!(loss.is_finite());
    let params = |o: &IccObject| {
        let q = o.pose.rotation.quaternion();
        let t = o.pose.translation.vector;
        [q.w, q.i, q.j, q.k, t.x, t.y, t.z]
    };
    let mut worst = 0f64;
    for obj in 0..2 {
        let base = params(&objects[obj]);
        for i in 0..7 {
            let h = if i < 4 { 1e-3 } else { 1e-4 };
            let at = |d: f64| {
                let mut v = base;
                v[i] += d;
                let mut o = objects.clone();
                o[obj].pose = Pose::from_parts(
                    Translation3::new(v[4], v[5], v[6]),
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        v[0], v[1], v[2], v[3],
                    )),
                );
                morefusion_infer::icc::icc_objective(&o, &cfg, &device).0
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            let g = grad[obj * 7 + i];
            let err = (g - fd).abs() / (0.05 * fd.abs() + 0.02);
            eprintln!("object {obj} param {i}: autodiff {g:+.5}, central difference {fd:+.5}");
            worst = worst.max(err);
            assert!(
                err <= 1.0,
                "object {obj} param {i}: autodiff {g} vs central difference {fd}"
            );
        }
    }
    eprintln!("worst error / tolerance: {worst:.3}");
    let norm: f64 = grad.iter().map(|g| g * g).sum::<f64>().sqrt();
    assert!(
        norm > 0.1,
        "the set-up has a slope to check: |grad| = {norm}"
    );
}

/// ICC on the wgpu backend (Mesa's software Vulkan in CI) gives the poses it gives on flex: the
/// two-box separation, 30 iterations, within 0.1 mm and 0.1 degree (f32 reductions in another
/// order over 30 Adam steps; measured: see docs/gpu.md).
#[cfg(feature = "wgpu")]
#[test]
fn icc_on_wgpu_gives_the_poses_of_flex() {
    let Some(gpu) = morefusion_test_support::wgpu_device() else {
        return;
    };
    let set_up = TwoBoxes::new(0.0125, UnitQuaternion::identity());
    let objects = set_up.objects();
    let cfg = IccConfig {
        max_iterations: 30,
        ..IccConfig::default()
    };
    let on_flex = icc(&objects, &cfg, &Device::flex().autodiff()).unwrap();
    let on_gpu = icc(&objects, &cfg, &gpu.autodiff()).unwrap();
    assert_eq!(on_flex.iterations, on_gpu.iterations);
    for (k, (a, b)) in on_flex.poses.iter().zip(&on_gpu.poses).enumerate() {
        let dt = (a.translation.vector - b.translation.vector).norm();
        let dr = a.rotation.angle_to(&b.rotation).to_degrees();
        eprintln!("object {k}: flex vs wgpu {:.4} mm, {:.4} deg", dt * 1e3, dr);
        assert!(dt < 1e-4 && dr < 0.1, "object {k}: {dt} m, {dr} deg");
    }
    let moved = (on_flex.poses[0].translation.vector - set_up.ha.translation.vector).norm();
    assert!(
        moved > 1e-3,
        "ICC did not move the box ({moved} m): nothing was compared"
    );
}
