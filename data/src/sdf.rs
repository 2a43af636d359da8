//! Distance and inside/outside queries on a triangle mesh: a bounding-volume hierarchy for the
//! nearest triangle, and ray crossing counts (winding numbers along three axes) for the sign.
//!
//! Sign convention: **positive inside**, as trimesh and the authors' ICC weighting use
//! (the reference-implementation notes, §3.2).

use nalgebra::{Point3, Vector3};
use rand::{Rng, RngExt};

use crate::mesh::{Aabb, Mesh};

const LEAF_SIZE: usize = 4;
/// Bins per side of the 2D triangle grids used for ray crossing counts.
const CROSSING_BINS: usize = 48;

#[derive(Debug, Clone)]
struct Node {
    min: Point3<f32>,
    max: Point3<f32>,
    /// Leaf: `start..start+count` in `order`; inner: children `left` and `left + 1`... stored
    /// explicitly for clarity.
    start: u32,
    count: u32,
    left: u32,
    right: u32,
}

/// Triangles binned on the plane orthogonal to one axis, for counting ray crossings.
#[derive(Debug, Clone)]
struct CrossingGrid {
    /// The ray axis; the grid spans the other two axes `(b, c)`.
    axis: usize,
    lo: [f32; 2],
    cell: [f32; 2],
    bins: Vec<Vec<u32>>,
}

/// Signed-distance and containment queries on a (closed) triangle mesh.
#[derive(Debug, Clone)]
pub struct SignedDistance {
    tris: Vec<[Point3<f32>; 3]>,
    order: Vec<u32>,
    nodes: Vec<Node>,
    grids: Vec<CrossingGrid>,
    aabb: Aabb,
}

impl SignedDistance {
    /// Builds the acceleration structures for `mesh`. Fails (returns `None`) for an empty mesh.
    pub fn new(mesh: &Mesh) -> Option<Self> {
        if mesh.triangles.is_empty() {
            return None;
        }
        let tris: Vec<[Point3<f32>; 3]> = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| mesh.positions[i as usize]))
            .collect();
        let aabb = mesh.aabb();
        let mut s = Self {
            order: (0..tris.len() as u32).collect(),
            tris,
            nodes: Vec::new(),
            grids: Vec::new(),
            aabb,
        };
        s.build_node(0, s.tris.len());
        s.grids = (0..3).map(|axis| s.crossing_grid(axis)).collect();
        Some(s)
    }

    /// Bounds of the mesh.
    pub fn aabb(&self) -> Aabb {
        self.aabb
    }

    fn build_node(&mut self, start: usize, end: usize) -> u32 {
        let mut min = Point3::new(f32::MAX, f32::MAX, f32::MAX);
        let mut max = Point3::new(f32::MIN, f32::MIN, f32::MIN);
        for &i in &self.order[start..end] {
            for p in &self.tris[i as usize] {
                min = min.inf(p);
                max = max.sup(p);
            }
        }
        let id = self.nodes.len() as u32;
        self.nodes.push(Node {
            min,
            max,
            start: start as u32,
            count: (end - start) as u32,
            left: 0,
            right: 0,
        });
        if end - start > LEAF_SIZE {
            let ext = max - min;
            let axis = if ext.x >= ext.y && ext.x >= ext.z {
                0
            } else if ext.y >= ext.z {
                1
            } else {
                2
            };
            let tris = &self.tris;
            let centroid = |i: u32| {
                let t = &tris[i as usize];
                t[0][axis] + t[1][axis] + t[2][axis]
            };
            let mid = (start + end) / 2;
            self.order[start..end]
                .select_nth_unstable_by(mid - start, |&a, &b| centroid(a).total_cmp(&centroid(b)));
            let left = self.build_node(start, mid);
            let right = self.build_node(mid, end);
            let n = &mut self.nodes[id as usize];
            n.left = left;
            n.right = right;
            n.count = 0;
        }
        id
    }

    fn crossing_grid(&self, axis: usize) -> CrossingGrid {
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        let lo = [self.aabb.min[b] as f32, self.aabb.min[c] as f32];
        let ext = self.aabb.extents();
        let cell = [
            (ext[b] as f32 / CROSSING_BINS as f32).max(1e-9),
            (ext[c] as f32 / CROSSING_BINS as f32).max(1e-9),
        ];
        let mut bins = vec![Vec::new(); CROSSING_BINS * CROSSING_BINS];
        let clampi = |x: f32| (x.floor().max(0.0) as usize).min(CROSSING_BINS - 1);
        for (ti, t) in self.tris.iter().enumerate() {
            let (mut bmin, mut bmax) = ([f32::MAX; 2], [f32::MIN; 2]);
            for p in t {
                for (k, ax) in [b, c].into_iter().enumerate() {
                    bmin[k] = bmin[k].min(p[ax]);
                    bmax[k] = bmax[k].max(p[ax]);
                }
            }
            let (i0, i1) = (
                clampi((bmin[0] - lo[0]) / cell[0]),
                clampi((bmax[0] - lo[0]) / cell[0]),
            );
            let (j0, j1) = (
                clampi((bmin[1] - lo[1]) / cell[1]),
                clampi((bmax[1] - lo[1]) / cell[1]),
            );
            for i in i0..=i1 {
                for j in j0..=j1 {
                    bins[i * CROSSING_BINS + j].push(ti as u32);
                }
            }
        }
        CrossingGrid {
            axis,
            lo,
            cell,
            bins,
        }
    }

    /// Signed number of surface crossings of the ray from `p` along `+axis`: the winding number
    /// of a closed mesh around `p` (0 outside). Shared edges count once (top-left rule).
    fn winding_along(&self, grid: &CrossingGrid, p: &Point3<f32>) -> i32 {
        let (a, b, c) = (grid.axis, (grid.axis + 1) % 3, (grid.axis + 2) % 3);
        let (pb, pc) = (p[b], p[c]);
        let fi = (pb - grid.lo[0]) / grid.cell[0];
        let fj = (pc - grid.lo[1]) / grid.cell[1];
        if fi < 0.0
            || fj < 0.0
            || fi >= CROSSING_BINS as f32 + 1e-3
            || fj >= CROSSING_BINS as f32 + 1e-3
        {
            return 0;
        }
        let (i, j) = (
            (fi as usize).min(CROSSING_BINS - 1),
            (fj as usize).min(CROSSING_BINS - 1),
        );
        let mut winding = 0;
        for &ti in &grid.bins[i * CROSSING_BINS + j] {
            let t = &self.tris[ti as usize];
            let mut v = [[t[0][b], t[0][c]], [t[1][b], t[1][c]], [t[2][b], t[2][c]]];
            let area = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1])
                - (v[1][1] - v[0][1]) * (v[2][0] - v[0][0]);
            if area == 0.0 {
                continue;
            }
            let sign = if area > 0.0 { 1 } else { -1 };
            if area < 0.0 {
                v.swap(1, 2);
            }
            let mut w = [0.0f32; 3];
            let mut inside = true;
            for k in 0..3 {
                let (s, e) = (v[(k + 1) % 3], v[(k + 2) % 3]);
                let (dx, dy) = (e[0] - s[0], e[1] - s[1]);
                let ef = dx * (pc - s[1]) - dy * (pb - s[0]);
                let top_left = dy < 0.0 || (dy == 0.0 && dx > 0.0);
                if ef < 0.0 || (ef == 0.0 && !top_left) {
                    inside = false;
                    break;
                }
                w[k] = ef;
            }
            if !inside {
                continue;
            }
            let sum = w[0] + w[1] + w[2];
            if sum <= 0.0 {
                continue;
            }
            // Barycentrics refer to the (possibly swapped) vertex order.
            let verts = if area < 0.0 {
                [t[0], t[2], t[1]]
            } else {
                [t[0], t[1], t[2]]
            };
            let hit = (w[0] * verts[0][a] + w[1] * verts[1][a] + w[2] * verts[2][a]) / sum;
            if hit > p[a] {
                winding += sign;
            }
        }
        winding
    }

    /// Whether `p` lies inside the mesh: majority vote of the crossing counts along x, y and z,
    /// which tolerates small holes in scanned meshes. Works for unions of overlapping closed parts.
    pub fn contains(&self, p: &Point3<f32>) -> bool {
        let pd = p.cast::<f64>();
        if (0..3).any(|k| pd[k] < self.aabb.min[k] || pd[k] > self.aabb.max[k]) {
            return false;
        }
        let votes = self
            .grids
            .iter()
            .filter(|g| self.winding_along(g, p) != 0)
            .count();
        votes >= 2
    }

    /// Distance to the nearest surface point, metres.
    pub fn distance(&self, p: &Point3<f32>) -> f32 {
        self.closest_point(p).1
    }

    /// The nearest surface point and its distance.
    pub fn closest_point(&self, p: &Point3<f32>) -> (Point3<f32>, f32) {
        let mut best = (Point3::origin(), f32::MAX);
        let mut best_d2 = f32::MAX;
        let mut stack = vec![0u32];
        while let Some(id) = stack.pop() {
            let n = &self.nodes[id as usize];
            if box_distance2(&n.min, &n.max, p) >= best_d2 {
                continue;
            }
            if n.count > 0 {
                for &ti in &self.order[n.start as usize..(n.start + n.count) as usize] {
                    let t = &self.tris[ti as usize];
                    let q = closest_on_triangle(p, &t[0], &t[1], &t[2]);
                    let d2 = (q - p).norm_squared();
                    if d2 < best_d2 {
                        best_d2 = d2;
                        best = (q, d2.sqrt());
                    }
                }
            } else {
                let (l, r) = (&self.nodes[n.left as usize], &self.nodes[n.right as usize]);
                let (dl, dr) = (
                    box_distance2(&l.min, &l.max, p),
                    box_distance2(&r.min, &r.max, p),
                );
                // Visit the nearer child first (pushed last).
                if dl < dr {
                    stack.push(n.right);
                    stack.push(n.left);
                } else {
                    stack.push(n.left);
                    stack.push(n.right);
                }
            }
        }
        best
    }

    /// Signed distance, metres: positive inside, negative outside.
    pub fn signed_distance(&self, p: &Point3<f32>) -> f32 {
        let d = self.distance(p);
        if self.contains(p) { d } else { -d }
    }

    /// Centres of the voxels of a regular grid of spacing `pitch` (metres) over the bounding box
    /// that lie inside the mesh: the solid point set ICC voxelises (notes §3.2).
    pub fn solid_grid_points(&self, pitch: f64) -> Vec<Point3<f32>> {
        let ext = self.aabb.extents();
        let n = ext.map(|e| ((e / pitch).floor() as usize).max(1));
        let start =
            self.aabb.center() - n.cast::<f64>() * (pitch * 0.5) + Vector3::repeat(pitch * 0.5);
        let mut out = Vec::new();
        for i in 0..n.x {
            for j in 0..n.y {
                for k in 0..n.z {
                    let p =
                        (start + Vector3::new(i as f64, j as f64, k as f64) * pitch).cast::<f32>();
                    if self.contains(&p) {
                        out.push(p);
                    }
                }
            }
        }
        out
    }

    /// `n` points uniformly distributed inside the mesh (rejection sampling in the bounding box).
    /// Returns fewer points only if the solid is (nearly) empty.
    pub fn sample_solid(&self, n: usize, rng: &mut impl Rng) -> Vec<Point3<f32>> {
        let mut out = Vec::with_capacity(n);
        let (lo, ext) = (self.aabb.min, self.aabb.extents());
        let max_tries = n.saturating_mul(200).max(10_000);
        for _ in 0..max_tries {
            if out.len() == n {
                break;
            }
            let p = Point3::new(
                lo.x + rng.random::<f64>() * ext.x,
                lo.y + rng.random::<f64>() * ext.y,
                lo.z + rng.random::<f64>() * ext.z,
            )
            .cast::<f32>();
            if self.contains(&p) {
                out.push(p);
            }
        }
        out
    }
}

fn box_distance2(min: &Point3<f32>, max: &Point3<f32>, p: &Point3<f32>) -> f32 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let v = if p[k] < min[k] {
            min[k] - p[k]
        } else if p[k] > max[k] {
            p[k] - max[k]
        } else {
            0.0
        };
        d2 += v * v;
    }
    d2
}

/// Closest point on triangle `abc` to `p` (Ericson, Real-Time Collision Detection, 5.1.5).
fn closest_on_triangle(
    p: &Point3<f32>,
    a: &Point3<f32>,
    b: &Point3<f32>,
    c: &Point3<f32>,
) -> Point3<f32> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::cuboid;
    use rand::SeedableRng;

    #[test]
    fn box_signed_distance_matches_analytic() {
        let mesh = cuboid(Vector3::new(0.1, 0.2, 0.3), [0.0, 1.0, 0.0, 1.0]);
        let sdf = SignedDistance::new(&mesh).unwrap();
        // Centre: 0.05 from the nearest (x) faces, inside.
        assert!((sdf.signed_distance(&Point3::origin()) - 0.05).abs() < 1e-6);
        // Outside along z.
        assert!((sdf.signed_distance(&Point3::new(0.0, 0.0, 0.25)) + 0.1).abs() < 1e-6);
        // Grid points: every voxel centre of a 1 cm grid inside the box is found.
        let pts = sdf.solid_grid_points(0.01);
        assert_eq!(pts.len(), 10 * 20 * 30);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let solid = sdf.sample_solid(500, &mut rng);
        assert_eq!(solid.len(), 500);
        assert!(
            solid
                .iter()
                .all(|p| p.x.abs() <= 0.05 && p.y.abs() <= 0.1 && p.z.abs() <= 0.15)
        );
    }
}
