//! Consistency of generated frames: depth, labels, poses and visibility agree with the models.

mod common;

use morefusion_data::generate::{BIN_INSTANCE_ID, GeneratorConfig, make_scene};
use morefusion_data::models::ModelSet;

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
