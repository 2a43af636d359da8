//! Object-level fusion, association and the multi-view pipeline on rendered and generated views.

mod common;

use morefusion_data::frame::{ClutteredYcb, Frame};
use morefusion_data::geometry::Pose;
use morefusion_data::metrics::PoseErrors;
use morefusion_data::models::{GRID_DIM, ModelSet};
use morefusion_generate::{GenerateOptions, GeneratorConfig, generate};
use morefusion_infer::association::{associate, detections_from_labels};
use morefusion_infer::fusion::MultiInstanceMap;
use morefusion_infer::pipeline::{Pipeline, PipelineConfig, PoseSource};
use nalgebra::{Point3, Translation3, UnitQuaternion};

use common::view_from as view;

fn step(
    map: &mut MultiInstanceMap,
    frame: &Frame,
    cam_to_world: &Pose,
    models: &ModelSet,
) -> Vec<Option<u32>> {
    let dets: Vec<_> = detections_from_labels(&frame.label, |l| {
        frame
            .instances
            .iter()
            .find(|i| i.id == l)
            .map(|i| i.class_id)
    })
    .into_iter()
    .map(|(_, d)| d)
    .collect();
    let cloud = frame.cloud();
    let a = associate(map, &dets, &cloud, &frame.intrinsics, cam_to_world, |c| {
        models.get(c).map(|m| m.pitch())
    });
    map.integrate(&cloud, &a.labels, cam_to_world);
    a.ids
}

#[test]
fn a_box_view_marks_its_surface_occupied_and_the_space_in_front_free() {
    let models = ModelSet::procedural();
    let m = models.require(3).unwrap();
    let eye = Point3::new(0.0, -0.3, 0.5);
    let (frame, cam_to_world) = view(&[(m, Pose::identity())], eye);
    let mut map = MultiInstanceMap::new();
    let ids = step(&mut map, &frame, &cam_to_world, &models);
    assert_eq!(ids, vec![Some(1)]);
    // Points on the visible surface are occupied in the object's map.
    let inst = map.get(1).unwrap();
    let cloud = frame.cloud();
    let w = frame.width();
    let surface: Vec<Point3<f64>> = (0..frame.label.len())
        .filter(|&i| {
            frame.label[i] == 1
                && (i as u32 % w).is_multiple_of(2)
                && (i as u32 / w).is_multiple_of(2)
        })
        .filter_map(|i| cloud.get(i as u32 % w, i as u32 / w))
        .map(|p| cam_to_world * p.cast::<f64>())
        .collect();
    let occupied = surface
        .iter()
        .filter(|p| inst.map.probability(p).is_some_and(|v| v > 0.5))
        .count();
    assert!(
        occupied as f64 > 0.9 * surface.len() as f64,
        "{occupied} of {}",
        surface.len()
    );
    // 5 cm in front of the surface towards the camera is free, 3 cm behind it is unknown.
    let (mut free, mut unknown_behind, mut n) = (0, 0, 0);
    for p in surface.iter().step_by(7) {
        let dir = (eye - p).normalize();
        n += 1;
        if map
            .background
            .probability(&(p + dir * 0.05))
            .is_some_and(|v| v < 0.5)
        {
            free += 1;
        }
        if map.background.probability(&(p - dir * 0.03)).is_none()
            && inst.map.probability(&(p - dir * 0.03)).is_none()
        {
            unknown_behind += 1;
        }
    }
    assert!(free as f64 > 0.9 * n as f64, "{free} of {n} free");
    assert!(
        unknown_behind as f64 > 0.8 * n as f64,
        "{unknown_behind} of {n} unknown behind"
    );
    // The grid query: target voxels where the surface is, free voxels, and never both.
    let gf = map.grid_frame(1, &cam_to_world, GRID_DIM).unwrap();
    let g = map.grids(1, &gf, &cam_to_world, &|_, _| false);
    let count = |v: &[bool]| v.iter().filter(|&&b| b).count();
    assert!(count(&g.target) > 50, "target {}", count(&g.target));
    assert!(count(&g.free) > 1000, "free {}", count(&g.free));
    assert!((0..gf.len()).all(|i| !(g.target[i] && g.free[i])));
}

/// Association renders the map against the measured depth (notes §6.3): an instance hidden
/// behind a nearer measured surface is not in the view's rendered masks, so a second object of
/// its class in front of it, covering its silhouette, is a new instance instead of matching the
/// hidden one (coverage 1 against the rendering without the depth test).
#[test]
fn an_instance_hidden_behind_a_nearer_surface_does_not_take_the_detection_in_front() {
    use morefusion_infer::association::render_instances;
    let models = ModelSet::procedural();
    let a = models.require(3).unwrap();
    let eye = Point3::new(0.0, -0.3, 0.5);
    let mut map = MultiInstanceMap::new();
    let (f1, c1) = view(&[(a, Pose::identity())], eye);
    assert_eq!(step(&mut map, &f1, &c1, &models), vec![Some(1)]);
    // A second object of the class, 40% of the way to the camera on the line of sight.
    let front = Pose::from_parts(
        Translation3::from(eye.coords * 0.4),
        UnitQuaternion::identity(),
    );
    let (f2, c2) = view(&[(a, Pose::identity()), (a, front)], eye);
    let hidden = f2.label.iter().filter(|&&l| l == 1).count();
    assert!(hidden < 50, "the first object shows {hidden} pixels");
    let cloud = f2.cloud();
    let count = |r: &[u32]| r.iter().filter(|&&l| l == 1).count();
    let without = count(&render_instances(&map, &f2.intrinsics, &c2, None));
    let with = count(&render_instances(&map, &f2.intrinsics, &c2, Some(&cloud)));
    assert!(
        without > 1000,
        "rendered without the depth test: {without} pixels"
    );
    assert_eq!(with, 0, "rendered behind the nearer surface");
    let front_pixels: Vec<usize> = (0..f2.label.len()).filter(|&i| f2.label[i] == 2).collect();
    let rendered = render_instances(&map, &f2.intrinsics, &c2, None);
    let covered = front_pixels.iter().filter(|&&i| rendered[i] == 1).count();
    assert!(
        covered as f64 > 0.9 * without as f64,
        "the front object covers {covered} of the {without} pixels of the hidden one"
    );
    let ids = step(&mut map, &f2, &c2, &models);
    assert_eq!(*ids.last().unwrap(), Some(2), "{ids:?}");
    assert_eq!(map.instances.len(), 2);
}

#[test]
fn an_object_keeps_its_id_across_frames_and_a_new_one_gets_a_new_id() {
    let models = ModelSet::procedural();
    let (a, b) = (models.require(3).unwrap(), models.require(1).unwrap());
    let pa = Pose::identity();
    let pb = Pose::from_parts(
        Translation3::new(0.2, 0.05, 0.0),
        UnitQuaternion::identity(),
    );
    let mut map = MultiInstanceMap::new();
    let (f1, c1) = view(&[(a, pa)], Point3::new(0.0, -0.3, 0.5));
    assert_eq!(step(&mut map, &f1, &c1, &models), vec![Some(1)]);
    // Another viewpoint, and a second object.
    let (f2, c2) = view(&[(a, pa), (b, pb)], Point3::new(0.15, -0.35, 0.45));
    assert_eq!(step(&mut map, &f2, &c2, &models), vec![Some(1), Some(2)]);
    let (f3, c3) = view(&[(a, pa), (b, pb)], Point3::new(-0.1, -0.3, 0.55));
    assert_eq!(step(&mut map, &f3, &c3, &models), vec![Some(1), Some(2)]);
    assert_eq!(map.instances.len(), 2);
}

#[test]
fn a_generated_sequence_spawns_most_visible_objects_within_2cm() {
    let tmp = tempfile::tempdir().unwrap();
    let models = ModelSet::procedural();
    generate(
        &models,
        &GeneratorConfig::default(),
        &GenerateOptions {
            out: tmp.path().into(),
            scenes: 3,
            seed: 4,
            jobs: 0,
        },
        &|_, _, _| {},
    )
    .unwrap();
    let ds = ClutteredYcb::open(tmp.path()).unwrap();
    let (mut visible, mut good) = (0, 0);
    for scene in 0..3 {
        // The stand-in estimator: truth + up to 1 cm per axis and 10 degrees, fresh each frame.
        let source = PoseSource::PerturbedTruth {
            translation: 0.01,
            rotation_deg: 10.0,
            seed: scene as u64,
        };
        let mut pipe = Pipeline::new(&models, source, PipelineConfig::default());
        // Per object: world pose (the scene is static) and its best visibility over the views.
        let mut objects: std::collections::BTreeMap<u16, (u32, Pose, f64)> = Default::default();
        for f in 0..ds.info.frames_per_scene {
            let frame = ds.read_frame(scene, f).unwrap();
            let cam = frame.cam_to_world.unwrap();
            pipe.process(&frame, &cam);
            for i in frame.instances.iter().filter(|i| i.class_id > 0) {
                let e = objects
                    .entry(i.id)
                    .or_insert((i.class_id, cam * i.cad_to_cam, 0.0));
                e.2 = e.2.max(i.visibility.unwrap_or(0.0));
            }
        }
        for &(class_id, truth, _) in objects.values().filter(|o| o.2 > 0.5) {
            visible += 1;
            let m = models.require(class_id).unwrap();
            let ok = pipe.map.instances.iter().any(|mi| {
                mi.class_id == class_id
                    && mi.spawned.is_some_and(|p| {
                        PoseErrors::compute(&m.points, &truth, &p, m.class.symmetric).add_or_add_s
                            < 0.02
                    })
            });
            good += ok as usize;
        }
        // No duplicate instances beyond a couple of split-up ones.
        assert!(
            pipe.map.instances.len() <= objects.len() + 2,
            "scene {scene}"
        );
    }
    eprintln!("{good} of {visible} objects with visibility > 0.5 spawned within 2 cm");
    assert!(visible >= 5);
    assert!(2 * good > visible, "{good} of {visible}");
}
