//! The reconstruction of a multi-view run as a coloured PLY mesh: the spawned CAD models at their
//! poses, each in its instance colour, and the occupied background voxels as grey points (world
//! frame, metres). Opens in MeshLab, CloudCompare or Blender.

use morefusion_data::geometry::Pose;
use morefusion_data::models::ModelSet;
use nalgebra::Point3;

use crate::visualize::label_color;

/// Colour of the background points.
const BACKGROUND_GREY: [u8; 3] = [160, 160, 160];

/// ASCII PLY of the `spawned` models (`(class id, T_cad2world)`, coloured by their index) and
/// the `background` points. Classes the model set lacks are left out.
pub fn reconstruction_ply(
    models: &ModelSet,
    spawned: &[(u32, Pose)],
    background: &[Point3<f64>],
) -> String {
    let mut verts: Vec<([f32; 3], [u8; 3])> = Vec::new();
    let mut faces: Vec<[usize; 3]> = Vec::new();
    for (k, (class_id, pose)) in spawned.iter().enumerate() {
        let Some(m) = models.get(*class_id) else {
            continue;
        };
        let base = verts.len();
        let c = label_color(k as u16 + 1);
        for p in &m.mesh.positions {
            let q = pose * p.cast::<f64>();
            verts.push(([q.x as f32, q.y as f32, q.z as f32], c));
        }
        for t in &m.mesh.triangles {
            faces.push([
                base + t[0] as usize,
                base + t[1] as usize,
                base + t[2] as usize,
            ]);
        }
    }
    for p in background {
        verts.push(([p.x as f32, p.y as f32, p.z as f32], BACKGROUND_GREY));
    }
    let mut s = String::new();
    s.push_str(&format!(
        "ply\nformat ascii 1.0\ncomment morefusion-rs: spawned CAD models and background occupied voxels (world frame, metres)\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        verts.len(),
        faces.len()
    ));
    for (p, c) in &verts {
        s.push_str(&format!(
            "{:.5} {:.5} {:.5} {} {} {}\n",
            p[0], p[1], p[2], c[0], c[1], c[2]
        ));
    }
    for f in &faces {
        s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_the_vertices_and_faces_of_each_spawned_model_and_the_background() {
        let models = ModelSet::procedural();
        let m = models.iter().next().expect("a procedural model");
        let (nv, nf) = (m.mesh.positions.len(), m.mesh.triangles.len());
        let pose = Pose::translation(0.1, 0.0, 0.5);
        let bg = [Point3::new(0.0, 0.0, 0.0), Point3::new(0.01, 0.0, 0.0)];
        let ply = reconstruction_ply(&models, &[(m.class.id, pose), (9999, pose)], &bg);
        assert!(
            ply.contains(&format!("element vertex {}\n", nv + 2)),
            "{}",
            &ply[..300]
        );
        assert!(ply.contains(&format!("element face {nf}\n")));
        let body = ply.split("end_header\n").nth(1).unwrap();
        assert_eq!(body.lines().count(), nv + 2 + nf);
        assert!(body.lines().nth(nv).unwrap().ends_with(" 160 160 160"));
    }
}
