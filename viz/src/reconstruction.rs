//! The reconstruction of a multi-view run as a coloured PLY mesh: the spawned CAD models at their
//! poses, each in its instance colour, and the occupied background voxels as grey points (world
//! frame, metres). Opens in MeshLab, CloudCompare or Blender.

use morefusion_data::geometry::Pose;
use morefusion_data::models::ModelSet;
use nalgebra::Point3;
use ply_rs_bw::ply::{
    Addable, DefaultElement, ElementDef, Encoding, Ply, Property, PropertyDef, PropertyType,
    ScalarType,
};
use ply_rs_bw::writer::Writer;

use crate::visualize::label_color;

/// Colour of the background points.
const BACKGROUND_GREY: [u8; 3] = [160, 160, 160];

/// Binary (little-endian) PLY of the `spawned` models (`(class id, T_cad2world)`, coloured by
/// their index) and the `background` points, written with `ply-rs-bw`: vertices `x y z` (float)
/// with `red green blue` (uchar), triangles as `vertex_indices`. Classes the model set lacks are
/// left out.
pub fn reconstruction_ply(
    models: &ModelSet,
    spawned: &[(u32, Pose)],
    background: &[Point3<f64>],
) -> Vec<u8> {
    let mut verts: Vec<DefaultElement> = Vec::new();
    let mut faces: Vec<DefaultElement> = Vec::new();
    let vertex = |p: [f32; 3], c: [u8; 3]| {
        let mut v = DefaultElement::new();
        for (name, x) in ["x", "y", "z"].into_iter().zip(p) {
            v.insert(name.to_string(), Property::Float(x));
        }
        for (name, x) in ["red", "green", "blue"].into_iter().zip(c) {
            v.insert(name.to_string(), Property::UChar(x));
        }
        v
    };
    for (k, (class_id, pose)) in spawned.iter().enumerate() {
        let Some(m) = models.get(*class_id) else {
            continue;
        };
        let base = verts.len();
        let c = label_color(k as u16 + 1);
        for p in &m.mesh.positions {
            let q = pose * p.cast::<f64>();
            verts.push(vertex([q.x as f32, q.y as f32, q.z as f32], c));
        }
        for t in &m.mesh.triangles {
            let mut f = DefaultElement::new();
            let index = |i: u32| (base + i as usize) as i32;
            f.insert(
                "vertex_indices".to_string(),
                Property::ListInt(t.iter().map(|&i| index(i)).collect()),
            );
            faces.push(f);
        }
    }
    for p in background {
        verts.push(vertex(
            [p.x as f32, p.y as f32, p.z as f32],
            BACKGROUND_GREY,
        ));
    }
    let mut ply = Ply::<DefaultElement>::new();
    ply.header.encoding = Encoding::BinaryLittleEndian;
    ply.header.comments.push(
        "morefusion-rs: spawned CAD models and background occupied voxels (world frame, metres)"
            .to_string(),
    );
    let mut vertex_def = ElementDef::new("vertex".to_string());
    for name in ["x", "y", "z"] {
        vertex_def.properties.add(PropertyDef::new(
            name.to_string(),
            PropertyType::Scalar(ScalarType::Float),
        ));
    }
    for name in ["red", "green", "blue"] {
        vertex_def.properties.add(PropertyDef::new(
            name.to_string(),
            PropertyType::Scalar(ScalarType::UChar),
        ));
    }
    ply.header.elements.add(vertex_def);
    let mut face_def = ElementDef::new("face".to_string());
    face_def.properties.add(PropertyDef::new(
        "vertex_indices".to_string(),
        PropertyType::List(ScalarType::UChar, ScalarType::Int),
    ));
    ply.header.elements.add(face_def);
    ply.payload.insert("vertex".to_string(), verts);
    ply.payload.insert("face".to_string(), faces);
    let mut bytes = Vec::new();
    Writer::new()
        .write_ply(&mut bytes, &mut ply)
        .expect("a consistent PLY writes into memory");
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_back_as_each_spawned_model_at_its_pose_and_the_background_in_grey() {
        let models = ModelSet::procedural();
        let m = models.iter().next().expect("a procedural model");
        let (nv, nf) = (m.mesh.positions.len(), m.mesh.triangles.len());
        let pose = Pose::translation(0.1, 0.0, 0.5);
        let bg = [Point3::new(0.0, 0.0, 0.0), Point3::new(0.01, 0.0, 0.0)];
        let bytes = reconstruction_ply(&models, &[(m.class.id, pose), (9999, pose)], &bg);
        assert!(bytes.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
        let ply = ply_rs_bw::parser::Parser::<DefaultElement>::new()
            .read_ply(&mut bytes.as_slice())
            .expect("the PLY parses");
        let (verts, faces) = (&ply.payload["vertex"], &ply.payload["face"]);
        // The unknown class 9999 is left out.
        assert_eq!((verts.len(), faces.len()), (nv + 2, nf));
        let float = |e: &DefaultElement, k: &str| match e[k] {
            Property::Float(v) => v,
            ref p => panic!("{k}: {p:?}"),
        };
        let q = pose * m.mesh.positions[0].cast::<f64>();
        assert_eq!(
            [
                float(&verts[0], "x"),
                float(&verts[0], "y"),
                float(&verts[0], "z")
            ],
            [q.x as f32, q.y as f32, q.z as f32]
        );
        assert_eq!(verts[0]["red"], Property::UChar(label_color(1)[0]));
        assert_eq!(float(&verts[nv + 1], "x"), 0.01);
        for c in ["red", "green", "blue"] {
            assert_eq!(verts[nv + 1][c], Property::UChar(160));
        }
        let t = m.mesh.triangles[nf - 1];
        assert_eq!(
            faces[nf - 1]["vertex_indices"],
            Property::ListInt(t.iter().map(|&i| i as i32).collect())
        );
    }
}
