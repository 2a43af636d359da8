//! Helpers shared by the infer integration tests.
#![allow(dead_code)]

use morefusion_data::frame::{Frame, Instance};
use morefusion_data::geometry::{Intrinsics, Pose, look_at};
use morefusion_data::models::ObjectModel;
use morefusion_data::render::{Light, RenderObject, render};
use nalgebra::{Point3, Vector3};

/// The camera at `eye` looking at the world origin (z up).
pub fn camera_at(eye: Point3<f64>) -> (Intrinsics, Pose) {
    let cam_to_world = look_at(&eye, &Point3::origin(), &Vector3::z()).unwrap();
    (Intrinsics::default(), cam_to_world)
}

/// Renders `objects` (model, cad-to-world) seen from `eye`: the frame (instances 1.. in order,
/// camera-frame poses) and its camera pose.
pub fn view_from(objects: &[(&ObjectModel, Pose)], eye: Point3<f64>) -> (Frame, Pose) {
    let (intr, cam_to_world) = camera_at(eye);
    let world_to_cam = cam_to_world.inverse();
    let ro: Vec<RenderObject> = objects
        .iter()
        .enumerate()
        .map(|(i, (m, p))| RenderObject {
            mesh: &m.mesh,
            pose: world_to_cam * p,
            instance_id: i as u16 + 1,
        })
        .collect();
    let out = render(&intr, &ro, None, &Light::default());
    let frame = Frame {
        id: "view".into(),
        intrinsics: intr,
        rgb: out.rgb,
        depth: out.depth,
        label: out.label,
        cam_to_world: Some(cam_to_world),
        instances: objects
            .iter()
            .enumerate()
            .map(|(i, (m, p))| Instance {
                id: i as u16 + 1,
                class_id: m.class.id,
                cad_to_cam: world_to_cam * p,
                visibility: None,
            })
            .collect(),
        layout: None,
    };
    (frame, cam_to_world)
}
