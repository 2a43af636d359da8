//! Closed (watertight) mesh primitives the procedural objects are built from, with UVs into a
//! rectangle of the object's texture atlas.
//!
//! `uv` arguments are `[u0, u1, v0, v1]`: the part of the texture the primitive uses.

use std::f32::consts::TAU;
use std::sync::Arc;

use nalgebra::{Point3, Vector3};

use crate::mesh::{Mesh, Texture};

/// A texture rectangle `[u0, u1, v0, v1]`.
pub type UvRect = [f32; 4];

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

fn placeholder_texture() -> Arc<Texture> {
    Arc::new(Texture::solid([200, 200, 200]))
}

/// Flips every triangle when the mesh's signed volume is negative, so normals point outward.
pub fn orient_outward(mesh: &mut Mesh) {
    let vol = mesh.signed_volume();
    if vol < 0.0 {
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
    mesh.recompute_normals();
}

/// An axis-aligned box centred at the origin with full `extents` (metres). Face `k` of the six
/// (+x, -x, +y, -y, +z, -z) maps to the `k`-th horizontal strip of `uv`, so faces look different.
pub fn cuboid(extents: Vector3<f32>, uv: UvRect) -> Mesh {
    let h = extents / 2.0;
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut triangles = Vec::new();
    for face in 0..6 {
        let axis = face / 2;
        let sign = if face % 2 == 0 { 1.0 } else { -1.0 };
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        let base = positions.len() as u32;
        for (i, (sb, sc)) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .into_iter()
            .enumerate()
        {
            let mut p = Vector3::zeros();
            p[axis] = sign * h[axis];
            p[b] = sb * h[b];
            p[c] = sc * h[c];
            positions.push(Point3::from(p));
            let (fu, fv) = ([0.0, 1.0, 1.0, 0.0][i], [0.0, 0.0, 1.0, 1.0][i]);
            let v0 = lerp(uv[2], uv[3], face as f32 / 6.0);
            let v1 = lerp(uv[2], uv[3], (face + 1) as f32 / 6.0);
            uvs.push([lerp(uv[0], uv[1], fu), lerp(v0, v1, fv)]);
        }
        if sign > 0.0 {
            triangles.push([base, base + 1, base + 2]);
            triangles.push([base, base + 2, base + 3]);
        } else {
            triangles.push([base, base + 2, base + 1]);
            triangles.push([base, base + 3, base + 2]);
        }
    }
    let mut m = Mesh::new(positions, uvs, triangles, placeholder_texture());
    orient_outward(&mut m);
    m
}

/// Revolves a closed profile loop `(r, z)` (r >= 0, metres) about the z axis with `segments`
/// steps. Profile points on the axis (r = 0) close the surface there. Texture: u follows the
/// angle, v the profile's arc length.
pub fn revolve(profile: &[(f32, f32)], segments: usize, uv: UvRect) -> Mesh {
    let n = profile.len();
    let mut arc = vec![0.0f32; n + 1];
    for i in 0..n {
        let (a, b) = (profile[i], profile[(i + 1) % n]);
        arc[i + 1] = arc[i] + ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    }
    let total = arc[n].max(1e-9);
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    // Rings for profile points 0..=n (the last repeats the first, so v does not wrap), each
    // with segments + 1 vertices (the seam is duplicated, so u does not wrap).
    for (i, &a) in arc.iter().enumerate() {
        let (r, z) = profile[i % n];
        for s in 0..=segments {
            let th = TAU * (s % segments) as f32 / segments as f32;
            positions.push(Point3::new(r * th.cos(), r * th.sin(), z));
            uvs.push([
                lerp(uv[0], uv[1], s as f32 / segments as f32),
                lerp(uv[2], uv[3], a / total),
            ]);
        }
    }
    let row = (segments + 1) as u32;
    let mut triangles = Vec::new();
    for i in 0..n as u32 {
        for s in 0..segments as u32 {
            let (a, b) = (i * row + s, i * row + s + 1);
            let (c, d) = ((i + 1) * row + s, (i + 1) * row + s + 1);
            triangles.push([a, c, b]);
            triangles.push([b, c, d]);
        }
    }
    let mut m = Mesh::new(positions, uvs, triangles, placeholder_texture());
    orient_outward(&mut m);
    m
}

/// A solid of revolution from an open profile `(r, z)` running bottom to top: the loop is closed
/// through the axis at both ends.
pub fn solid_of_revolution(profile: &[(f32, f32)], segments: usize, uv: UvRect) -> Mesh {
    let mut loop_ = Vec::with_capacity(profile.len() + 2);
    loop_.push((0.0, profile[0].1));
    loop_.extend_from_slice(profile);
    loop_.push((0.0, profile[profile.len() - 1].1));
    revolve(&loop_, segments, uv)
}

/// An open-topped cup wall (outer radius `r`, wall `wall`, bottom `bottom` thick) from `z0` to
/// `z1`: a watertight shell, as for a bowl, mug or pitcher.
pub fn cup(outer: &[(f32, f32)], wall: f32, bottom: f32, segments: usize, uv: UvRect) -> Mesh {
    // outer: open profile bottom to rim. Inner wall is the outer offset inward by `wall`.
    let mut loop_ = vec![(0.0, outer[0].1)];
    loop_.extend_from_slice(outer);
    for &(r, z) in outer.iter().rev() {
        let zi = z.max(outer[0].1 + bottom);
        loop_.push(((r - wall).max(0.0), zi));
    }
    loop_.dedup();
    loop_.push((0.0, outer[0].1 + bottom));
    revolve(&loop_, segments, uv)
}

/// A closed tube of varying radius along a polyline path, with flat end caps.
pub fn tube(path: &[Point3<f32>], radii: &[f32], segments: usize, uv: UvRect) -> Mesh {
    assert!(path.len() >= 2 && radii.len() == path.len());
    let n = path.len();
    let tangent = |i: usize| {
        let a = path[i.saturating_sub(1)];
        let b = path[(i + 1).min(n - 1)];
        (b - a).normalize()
    };
    // Parallel-transported frame.
    let t0 = tangent(0);
    let helper = if t0.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let mut normal = t0.cross(&helper).normalize();
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    for (i, p) in path.iter().enumerate() {
        let t = tangent(i);
        normal = (normal - t * normal.dot(&t)).normalize();
        let binormal = t.cross(&normal);
        for s in 0..=segments {
            let th = TAU * (s % segments) as f32 / segments as f32;
            positions.push(p + (normal * th.cos() + binormal * th.sin()) * radii[i]);
            uvs.push([
                lerp(uv[0], uv[1], s as f32 / segments as f32),
                lerp(uv[2], uv[3], i as f32 / (n - 1) as f32),
            ]);
        }
    }
    let row = (segments + 1) as u32;
    let mut triangles = Vec::new();
    for i in 0..(n - 1) as u32 {
        for s in 0..segments as u32 {
            let (a, b) = (i * row + s, i * row + s + 1);
            let (c, d) = ((i + 1) * row + s, (i + 1) * row + s + 1);
            triangles.push([a, c, b]);
            triangles.push([b, c, d]);
        }
    }
    for (end, ring) in [(0usize, 0u32), (n - 1, (n - 1) as u32)] {
        let centre = positions.len() as u32;
        positions.push(path[end]);
        uvs.push([
            lerp(uv[0], uv[1], 0.5),
            lerp(uv[2], uv[3], if end == 0 { 0.0 } else { 1.0 }),
        ]);
        for s in 0..segments as u32 {
            let (a, b) = (ring * row + s, ring * row + s + 1);
            triangles.push(if end == 0 {
                [centre, a, b]
            } else {
                [centre, b, a]
            });
        }
    }
    let mut m = Mesh::new(positions, uvs, triangles, placeholder_texture());
    orient_outward(&mut m);
    m
}

/// A prism: a closed convex polygon in the xy plane (counter-clockwise), extruded from `z0` to
/// `z1`. Walls map to the lower 3/4 of `uv`, caps to the top quarter.
pub fn prism(polygon: &[(f32, f32)], z0: f32, z1: f32, uv: UvRect) -> Mesh {
    let n = polygon.len();
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut triangles = Vec::new();
    let mut perim = vec![0.0f32; n + 1];
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        perim[i + 1] = perim[i] + ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    }
    let v_wall = lerp(uv[2], uv[3], 0.75);
    for (i, &pl) in perim.iter().enumerate() {
        let (x, y) = polygon[i % n];
        let u = lerp(uv[0], uv[1], pl / perim[n]);
        positions.push(Point3::new(x, y, z0));
        uvs.push([u, uv[2]]);
        positions.push(Point3::new(x, y, z1));
        uvs.push([u, v_wall]);
    }
    for i in 0..n as u32 {
        let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
        triangles.push([a, c, b]);
        triangles.push([b, c, d]);
    }
    let (xmin, xmax) = polygon.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
        (lo.min(p.0), hi.max(p.0))
    });
    let (ymin, ymax) = polygon.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
        (lo.min(p.1), hi.max(p.1))
    });
    for (z, top) in [(z0, false), (z1, true)] {
        let base = positions.len() as u32;
        for &(x, y) in polygon {
            positions.push(Point3::new(x, y, z));
            let fu = (x - xmin) / (xmax - xmin).max(1e-9);
            let fv = (y - ymin) / (ymax - ymin).max(1e-9);
            uvs.push([lerp(uv[0], uv[1], fu), lerp(v_wall, uv[3], fv)]);
        }
        for i in 1..n as u32 - 1 {
            triangles.push(if top {
                [base, base + i, base + i + 1]
            } else {
                [base, base + i + 1, base + i]
            });
        }
    }
    let mut m = Mesh::new(positions, uvs, triangles, placeholder_texture());
    orient_outward(&mut m);
    m
}

/// A rectangle with rounded corners (counter-clockwise polygon), for prisms.
pub fn rounded_rect(w: f32, h: f32, radius: f32, steps: usize) -> Vec<(f32, f32)> {
    let r = radius.min(w / 2.0).min(h / 2.0);
    let corners = [
        (w / 2.0 - r, h / 2.0 - r, 0.0),
        (-w / 2.0 + r, h / 2.0 - r, 0.25),
        (-w / 2.0 + r, -h / 2.0 + r, 0.5),
        (w / 2.0 - r, -h / 2.0 + r, 0.75),
    ];
    let mut out = Vec::new();
    for (cx, cy, start) in corners {
        for s in 0..=steps {
            let th = TAU * (start + 0.25 * s as f32 / steps as f32);
            out.push((cx + r * th.cos(), cy + r * th.sin()));
        }
    }
    out.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-7 && (a.1 - b.1).abs() < 1e-7);
    out
}

/// Moves every vertex by `f` (normals recomputed). For rigid placement and axis scaling.
pub fn transformed(mut mesh: Mesh, f: impl Fn(Point3<f32>) -> Point3<f32>) -> Mesh {
    for p in &mut mesh.positions {
        *p = f(*p);
    }
    orient_outward(&mut mesh);
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitive_volumes_are_right() {
        let full = [0.0, 1.0, 0.0, 1.0];
        let b = cuboid(Vector3::new(0.1, 0.2, 0.3), full);
        assert!((b.signed_volume() - 0.006).abs() < 1e-9);
        let cyl = solid_of_revolution(&[(0.05, 0.0), (0.05, 0.1)], 256, full);
        let v = std::f64::consts::PI * 0.05f64.powi(2) * 0.1;
        assert!((cyl.signed_volume() - v).abs() / v < 1e-3);
        let p = prism(&rounded_rect(0.1, 0.06, 0.0, 1), 0.0, 0.1, full);
        assert!((p.signed_volume() - 0.0006).abs() < 1e-8);
        let c = cup(&[(0.05, 0.0), (0.05, 0.1)], 0.005, 0.005, 256, full);
        let vc = v - std::f64::consts::PI * 0.045f64.powi(2) * 0.095;
        assert!((c.signed_volume() - vc).abs() / vc < 1e-2);
        let t = tube(
            &[Point3::origin(), Point3::new(0.0, 0.0, 0.1)],
            &[0.01, 0.01],
            128,
            full,
        );
        let vt = std::f64::consts::PI * 0.01f64.powi(2) * 0.1;
        assert!((t.signed_volume() - vt).abs() / vt < 1e-2);
    }
}
