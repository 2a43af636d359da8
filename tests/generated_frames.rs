//! Consistency of generated frames: depth, labels, poses and visibility agree with the models.

mod common;

use morefusion_data::models::ModelSet;
use morefusion_generate::{BIN_INSTANCE_ID, GeneratorConfig, make_scene};

fn check_scene(models: &ModelSet, frames: u32) {
    let cfg = GeneratorConfig {
        frames,
        ..GeneratorConfig::default()
    };
    let (layout, rendered) = make_scene(models, &cfg, 11, 0).unwrap();
    assert!(!layout.objects.is_empty());
    let intr = cfg.camera;
    let w = intr.width as usize;
    for frame in &rendered {
        let meta = &frame.meta;
        assert_eq!(meta.instances[0].instance_id, BIN_INSTANCE_ID);
        assert_eq!(meta.instances[0].class_id, 0);
        let (mut on_surface, mut checked) = (0usize, 0usize);
        for inst in &meta.instances[1..] {
            let model = models.require(inst.class_id).unwrap();
            let pixels: Vec<usize> = (0..frame.label.len())
                .filter(|&i| frame.label[i] == inst.instance_id)
                .collect();
            assert!((0.0..=1.0).contains(&inst.visibility));
            if pixels.is_empty() {
                assert!(inst.visibility == 0.0);
                continue;
            }
            assert!(inst.visibility > 0.0);
            let to_cad = inst.cad_to_cam.inverse();
            for &i in pixels.iter().step_by(7) {
                let d = frame.depth[i] as f64 / meta.depth_scale;
                assert!(d > 0.0, "labelled pixel without depth");
                let (u, v) = ((i % w) as f64, (i / w) as f64);
                let p = intr.backproject(u, v, d);
                let (pu, pv) = intr.project(&p).unwrap();
                assert!((pu - u).abs() < 1e-6 && (pv - v).abs() < 1e-6);
                // The back-projected point lies on the model surface at its pose.
                let q = (to_cad * p).cast::<f32>();
                checked += 1;
                if model.sdf().distance(&q) < 0.0015 {
                    on_surface += 1;
                }
            }
        }
        let frac = on_surface as f64 / checked.max(1) as f64;
        eprintln!("{on_surface}/{checked} object depth pixels on the model surface");
        assert!(
            frac > 0.97,
            "only {frac:.3} of object depth pixels lie on their model's surface"
        );
    }
}

#[test]
fn procedural_frames_are_consistent() {
    check_scene(&ModelSet::procedural(), 2);
}

#[test]
fn ycb_mesh_frames_are_consistent() {
    let Some(dir) = common::ycb_models() else {
        return;
    };
    check_scene(&ModelSet::load_folder(&dir).unwrap(), 1);
}

/// `[trajectory] look_at`: the authors' box of all bodies (bin walls included) moves the
/// cameras' view directions (the eyes and the pile stay); every optical axis still passes through that box.
#[test]
fn the_all_bodies_look_at_box_moves_only_the_cameras() {
    use morefusion_data::trajectory::LookAtBox;
    let models = ModelSet::procedural();
    let mut cfg = GeneratorConfig {
        frames: 5,
        ..GeneratorConfig::default()
    };
    let (ours, ours_frames) = make_scene(&models, &cfg, 5, 0).unwrap();
    cfg.trajectory.look_at = LookAtBox::AllBodies;
    let (theirs, theirs_frames) = make_scene(&models, &cfg, 5, 0).unwrap();
    let poses = |l: &morefusion_data::scene::SceneLayout| -> Vec<_> {
        l.objects.iter().map(|o| o.pose).collect()
    };
    assert_eq!(poses(&ours), poses(&theirs));
    let cam = |f: &morefusion_generate::RenderedFrame| f.meta.cam_to_world.unwrap();
    assert!(
        ours_frames
            .iter()
            .zip(&theirs_frames)
            .any(|(a, b)| cam(a).rotation.angle_to(&cam(b).rotation) > 1e-3)
    );
    // The bin's outer box: x, y within half its extents, z from 0 to its height.
    let e = theirs.bin.extents;
    for f in &theirs_frames {
        let c = cam(f);
        let (o, d) = (c.translation.vector, c.rotation * nalgebra::Vector3::z());
        // Closest approach of the axis to the bin centre lies inside the (slightly grown) box.
        let centre = nalgebra::Vector3::new(0.0, 0.0, e[2] / 2.0);
        let t = (centre - o).dot(&d);
        let p = o + d * t;
        assert!(
            p.x.abs() <= e[0] / 2.0 + 0.05 && p.y.abs() <= e[1] / 2.0 + 0.05,
            "axis passes at {p:?}, bin {e:?}"
        );
    }
}
