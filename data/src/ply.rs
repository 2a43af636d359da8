//! PLY meshes (read with `ply-rs-bw`): BOP's object models, in millimetres.
//!
//! Vertices `x, y, z` (any scalar type), optional texture coordinates (`texture_u` /
//! `texture_v`, or `s` / `t`, `u` / `v`) with a `comment TextureFile <image>` header line, or
//! vertex colours (`red`, `green`, `blue`); faces as `vertex_indices` (or `vertex_index`)
//! lists, polygons split into triangle fans.

use std::path::Path;
use std::sync::Arc;

use nalgebra::Point3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{DefaultElement, Property};

use crate::error::{DataError, Result};
use crate::imageio::load_texture;
use crate::mesh::{Mesh, Texture};

/// Grey of a model without texture or vertex colours.
const UNTEXTURED_GREY: [u8; 3] = [180, 180, 180];

fn scalar(e: &DefaultElement, names: &[&str]) -> Option<f64> {
    names.iter().find_map(|n| e.get(*n)).and_then(|p| match p {
        Property::Double(v) => Some(*v),
        p => p.to_f32_lossy().map(f64::from),
    })
}

fn indices(p: &Property) -> Option<Vec<i64>> {
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUChar(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUShort(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListInt(v) => v.iter().map(|&x| x as i64).collect(),
        Property::ListUInt(v) => v.iter().map(|&x| x as i64).collect(),
        _ => return None,
    })
}

/// Reads a PLY triangle mesh, multiplying coordinates by `scale` (BOP: 0.001, mm to m).
pub fn read_ply_mesh(path: &Path, scale: f64) -> Result<Mesh> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut reader = std::io::BufReader::new(file);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut reader)
        .map_err(|e| DataError::format(path, format!("cannot read as a PLY file: {e}")))?;
    let empty = Vec::new();
    let vertices = ply.payload.get("vertex").unwrap_or(&empty);
    if vertices.is_empty() {
        return Err(DataError::format(
            path,
            "has no vertices (element `vertex`)",
        ));
    }
    let mut positions = Vec::with_capacity(vertices.len());
    let mut uvs = Vec::with_capacity(vertices.len());
    let mut colour_sum = [0.0f64; 3];
    let mut coloured = 0usize;
    let mut has_uv = true;
    for (i, v) in vertices.iter().enumerate() {
        let c = |n: &str| scalar(v, &[n]);
        let (Some(x), Some(y), Some(z)) = (c("x"), c("y"), c("z")) else {
            return Err(DataError::format(
                path,
                format!("vertex {i} has no numeric x, y, z"),
            ));
        };
        let p = [x * scale, y * scale, z * scale];
        if p.iter().any(|q| !q.is_finite()) {
            return Err(DataError::format(
                path,
                format!("vertex {i} has non-finite coordinates"),
            ));
        }
        positions.push(Point3::new(p[0] as f32, p[1] as f32, p[2] as f32));
        match (
            scalar(v, &["texture_u", "s", "u"]),
            scalar(v, &["texture_v", "t", "v"]),
        ) {
            (Some(u), Some(t)) => uvs.push([u as f32, t as f32]),
            _ => {
                has_uv = false;
                uvs.push([0.5, 0.5]);
            }
        }
        if let (Some(r), Some(g), Some(b)) = (
            v.get("red").and_then(Property::to_u8_color_lossy),
            v.get("green").and_then(Property::to_u8_color_lossy),
            v.get("blue").and_then(Property::to_u8_color_lossy),
        ) {
            colour_sum[0] += r as f64;
            colour_sum[1] += g as f64;
            colour_sum[2] += b as f64;
            coloured += 1;
        }
    }
    let faces = ply.payload.get("face").unwrap_or(&empty);
    let n = positions.len() as i64;
    let mut triangles = Vec::with_capacity(faces.len());
    for (i, f) in faces.iter().enumerate() {
        let idx = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(indices)
            .ok_or_else(|| {
                DataError::format(path, format!("face {i} has no vertex_indices list"))
            })?;
        if let Some(bad) = idx.iter().find(|&&k| k < 0 || k >= n) {
            return Err(DataError::format(
                path,
                format!("face {i} names vertex {bad}, but there are {n} vertices"),
            ));
        }
        for k in 1..idx.len().saturating_sub(1) {
            triangles.push([idx[0] as u32, idx[k] as u32, idx[k + 1] as u32]);
        }
    }
    if triangles.is_empty() {
        return Err(DataError::format(
            path,
            "has no faces (a point cloud?): expected a triangle mesh with a `face` element",
        ));
    }
    let texture_file = ply.header.comments.iter().find_map(|c| {
        let c = c.trim();
        c.strip_prefix("TextureFile").map(|f| f.trim().to_string())
    });
    let texture = match texture_file.filter(|_| has_uv) {
        Some(name) => load_texture(&path.parent().unwrap_or(Path::new(".")).join(name))?,
        None if coloured > 0 => {
            Texture::solid(colour_sum.map(|s| (s / coloured as f64).round().min(255.0) as u8))
        }
        None => Texture::solid(UNTEXTURED_GREY),
    };
    Ok(Mesh::new(positions, uvs, triangles, Arc::new(texture)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const CUBE: &str = "ply
format ascii 1.0
comment a 20 mm cube, one quad face per side
element vertex 8
property float x
property float y
property float z
property uchar red
property uchar green
property uchar blue
element face 6
property list uchar int vertex_indices
end_header
-10 -10 -10 200 0 0
10 -10 -10 200 0 0
10 10 -10 200 0 0
-10 10 -10 200 0 0
-10 -10 10 100 0 0
10 -10 10 100 0 0
10 10 10 100 0 0
-10 10 10 100 0 0
4 0 3 2 1
4 4 5 6 7
4 0 1 5 4
4 2 3 7 6
4 1 2 6 5
4 3 0 4 7
";

    #[test]
    fn an_ascii_cube_in_millimetres_reads_in_metres_with_its_colour() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("obj_000001.ply");
        std::fs::write(&p, CUBE).unwrap();
        let m = read_ply_mesh(&p, 1e-3).unwrap();
        assert_eq!(m.positions.len(), 8);
        assert_eq!(m.triangles.len(), 12, "six quads as fans");
        assert!((m.aabb().diagonal() - 0.02 * 3f64.sqrt()).abs() < 1e-6);
        assert!(m.closed, "a closed, outward cube");
        assert_eq!(m.texture.data[..3], [150, 0, 0]);
    }

    #[test]
    fn a_point_cloud_a_bad_index_and_a_non_ply_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("m.ply");
        let no_faces = CUBE
            .replace("element face 6\n", "element face 0\n")
            .lines()
            .take(21)
            .collect::<Vec<_>>()
            .join("\n")
            + "\n";
        std::fs::write(&p, no_faces).unwrap();
        let e = read_ply_mesh(&p, 1e-3).unwrap_err().to_string();
        assert!(e.contains("m.ply: has no faces"), "{e}");
        std::fs::write(&p, CUBE.replace("4 3 0 4 7", "4 3 0 4 8")).unwrap();
        let e = read_ply_mesh(&p, 1e-3).unwrap_err().to_string();
        assert!(
            e.contains("face 5 names vertex 8, but there are 8 vertices"),
            "{e}"
        );
        std::fs::write(&p, "solid stl\n").unwrap();
        let e = read_ply_mesh(&p, 1e-3).unwrap_err().to_string();
        assert!(e.contains("cannot read as a PLY file"), "{e}");
    }

    #[test]
    fn a_bop_models_folder_loads_with_its_symmetries_and_refuses_metres() {
        use crate::models::ModelSet;
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        std::fs::write(d.join("obj_000001.ply"), CUBE).unwrap();
        std::fs::write(d.join("obj_000004.ply"), CUBE).unwrap();
        std::fs::write(
            d.join("models_info.json"),
            r#"{"1": {"diameter": 34.6, "min_x": -10},
                "4": {"diameter": 34.6, "symmetries_discrete": [[0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}}"#,
        )
        .unwrap();
        // Detected by load_folder from models_info.json.
        let set = ModelSet::load_folder(d).unwrap();
        assert_eq!(set.class_ids(), vec![1, 4]);
        let (a, b) = (set.get(1).unwrap(), set.get(4).unwrap());
        assert_eq!(a.class.name, "obj_000001");
        assert!(!a.class.symmetric && b.class.symmetric);
        assert!((a.diagonal() - 0.02 * 3f64.sqrt()).abs() < 1e-6);
        assert_eq!(a.points.len(), crate::models::EVAL_POINTS);
        // The same cube written in metres: 1000x too small once read as millimetres.
        let metres = CUBE.replace("-10", "-0.01").replace("10 ", "0.01 ");
        std::fs::write(d.join("obj_000004.ply"), metres).unwrap();
        let e = ModelSet::load_folder(d).unwrap_err().to_string();
        assert!(
            e.contains("obj_000004.ply") && e.contains("is it in metres"),
            "{e}"
        );
        std::fs::write(d.join("models_info.json"), r#"{"0": {"diameter": 1}}"#).unwrap();
        let e = ModelSet::load_folder(d).unwrap_err().to_string();
        assert!(e.contains("key `0`: expected an object id >= 1"), "{e}");
    }
}
