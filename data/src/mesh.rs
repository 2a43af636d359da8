//! Triangle meshes with per-vertex UVs and an RGB texture, and their axis-aligned bounds.

use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use rand::{Rng, RngExt};

/// An RGB8 texture, row 0 at the top of the image.
#[derive(Debug, Clone)]
pub struct Texture {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Row-major RGB8.
    pub data: Vec<u8>,
}

impl Texture {
    /// A texture of one colour.
    pub fn solid(rgb: [u8; 3]) -> Self {
        Self {
            width: 1,
            height: 1,
            data: rgb.to_vec(),
        }
    }

    /// Bilinear lookup at texture coordinates `(u, v)` in the OBJ convention
    /// (`v = 0` at the bottom row), wrapping outside [0, 1]. Returns linear [0, 1] RGB.
    pub fn sample(&self, u: f32, v: f32) -> [f32; 3] {
        let (w, h) = (self.width as usize, self.height as usize);
        let x = (u - u.floor()) * w as f32 - 0.5;
        let y = (1.0 - (v - v.floor())) * h as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let wrap = |i: f32, n: usize| ((i as isize).rem_euclid(n as isize)) as usize;
        let (xa, xb) = (wrap(x0, w), wrap(x0 + 1.0, w));
        let (ya, yb) = (wrap(y0, h), wrap(y0 + 1.0, h));
        let px = |xx: usize, yy: usize, c: usize| self.data[(yy * w + xx) * 3 + c] as f32;
        let mut out = [0.0; 3];
        for (c, o) in out.iter_mut().enumerate() {
            let top = px(xa, ya, c) * (1.0 - fx) + px(xb, ya, c) * fx;
            let bot = px(xa, yb, c) * (1.0 - fx) + px(xb, yb, c) * fx;
            *o = (top * (1.0 - fy) + bot * fy) / 255.0;
        }
        out
    }
}

/// Axis-aligned bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lowest corner.
    pub min: Point3<f64>,
    /// Highest corner.
    pub max: Point3<f64>,
}

impl Aabb {
    /// The bounds of a set of points; `None` when it is empty.
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Point3<f32>>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = it.next()?.cast::<f64>();
        let mut b = Self {
            min: first,
            max: first,
        };
        for p in it {
            b.grow(&p.cast());
        }
        Some(b)
    }

    /// Extends the box to hold `p`.
    pub fn grow(&mut self, p: &Point3<f64>) {
        self.min = self.min.inf(p);
        self.max = self.max.sup(p);
    }

    /// Side lengths.
    pub fn extents(&self) -> Vector3<f64> {
        self.max - self.min
    }

    /// The box centre.
    pub fn center(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }

    /// Length of the box diagonal, metres.
    pub fn diagonal(&self) -> f64 {
        self.extents().norm()
    }

    /// Volume (0 for an empty box).
    pub fn volume(&self) -> f64 {
        let e = self.extents();
        e.x.max(0.0) * e.y.max(0.0) * e.z.max(0.0)
    }

    /// Volume of the intersection with another box.
    pub fn intersection_volume(&self, other: &Aabb) -> f64 {
        let lo = self.min.sup(&other.min);
        let hi = self.max.inf(&other.max);
        let e = hi - lo;
        e.x.max(0.0) * e.y.max(0.0) * e.z.max(0.0)
    }
}

/// A textured triangle mesh. Vertices carry one UV each (OBJ "single index" layout).
#[derive(Debug, Clone)]
pub struct Mesh {
    /// Vertex positions, model frame, metres.
    pub positions: Vec<Point3<f32>>,
    /// Unit vertex normals (area-weighted face normals).
    pub normals: Vec<Vector3<f32>>,
    /// Texture coordinate per vertex.
    pub uvs: Vec<[f32; 2]>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
    /// The texture image.
    pub texture: Arc<Texture>,
    /// Closed, consistently oriented outward surface: back faces can never be visible, so the
    /// renderer skips them (computed by [`Mesh::new`]).
    pub closed: bool,
}

impl Mesh {
    /// Builds a mesh and computes smooth vertex normals (area-weighted face normals).
    pub fn new(
        positions: Vec<Point3<f32>>,
        uvs: Vec<[f32; 2]>,
        triangles: Vec<[u32; 3]>,
        texture: Arc<Texture>,
    ) -> Self {
        let mut m = Self {
            normals: Vec::new(),
            positions,
            uvs,
            triangles,
            texture,
            closed: false,
        };
        m.recompute_normals();
        m
    }

    /// Whether every edge (vertices welded by position) is shared by exactly two triangles that
    /// traverse it in opposite directions, and the enclosed volume is positive.
    pub fn check_closed(&self) -> bool {
        use std::collections::HashMap;
        let mut ids: HashMap<[u32; 3], u32> = HashMap::new();
        let weld: Vec<u32> = self
            .positions
            .iter()
            .map(|p| {
                let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
                let n = ids.len() as u32;
                *ids.entry(key).or_insert(n)
            })
            .collect();
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &self.triangles {
            let w = t.map(|i| weld[i as usize]);
            if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
                continue;
            }
            for k in 0..3 {
                let (a, b) = (w[k], w[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += if a < b { 1 } else { -1 };
            }
        }
        let volume = self.signed_volume();
        !edges.is_empty() && edges.values().all(|&v| v == 0) && volume > 0.0
    }

    /// Recomputes the vertex normals and whether the surface is closed.
    pub fn recompute_normals(&mut self) {
        self.closed = self.check_closed();
        let mut n = vec![Vector3::zeros(); self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let fnorm = (b - a).cross(&(c - a));
            for &i in t {
                n[i as usize] += fnorm;
            }
        }
        for v in &mut n {
            let len = v.norm();
            *v = if len > 0.0 { *v / len } else { Vector3::z() };
        }
        self.normals = n;
    }

    /// Bounds of the vertices (a point at the origin for an empty mesh).
    pub fn aabb(&self) -> Aabb {
        Aabb::from_points(&self.positions).unwrap_or(Aabb {
            min: Point3::origin(),
            max: Point3::origin(),
        })
    }

    /// Appends another mesh's triangles (its texture is dropped: use for single-texture parts).
    pub fn append(&mut self, other: &Mesh) {
        let off = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.uvs.extend_from_slice(&other.uvs);
        self.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + off)));
        self.closed = self.check_closed();
    }

    /// Signed enclosed volume (positive when the triangles wind outward), cubic metres.
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize].coords.cast::<f64>());
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Total surface area, square metres.
    pub fn area(&self) -> f64 {
        self.triangles.iter().map(|t| self.triangle_area(t)).sum()
    }

    fn triangle_area(&self, t: &[u32; 3]) -> f64 {
        let [a, b, c] = t.map(|i| self.positions[i as usize].cast::<f64>());
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// `n` points uniformly distributed over the surface (area-weighted triangles, uniform
    /// barycentrics).
    pub fn sample_surface(&self, n: usize, rng: &mut impl Rng) -> Vec<Point3<f32>> {
        if self.triangles.is_empty() {
            return Vec::new();
        }
        let mut cdf = Vec::with_capacity(self.triangles.len());
        let mut acc = 0.0;
        for t in &self.triangles {
            acc += self.triangle_area(t);
            cdf.push(acc);
        }
        (0..n)
            .map(|_| {
                let r = rng.random::<f64>() * acc;
                let i = cdf
                    .partition_point(|&c| c < r)
                    .min(self.triangles.len() - 1);
                let [a, b, c] = self.triangles[i].map(|k| self.positions[k as usize]);
                let (mut s, mut t) = (rng.random::<f32>(), rng.random::<f32>());
                if s + t > 1.0 {
                    (s, t) = (1.0 - s, 1.0 - t);
                }
                a + (b - a) * s + (c - a) * t
            })
            .collect()
    }
}
