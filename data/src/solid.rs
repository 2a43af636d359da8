//! A model's solid as a fine voxel grid in its CAD frame (the authors' `binvox -d 64`): fast
//! inside queries for the "full" occupancy grids, ICC's collision points and the multi-view
//! system's spawned objects.

use nalgebra::{Point3, Vector3};

use crate::sdf::SignedDistance;

/// Side of the solid occupancy grid a model is voxelised into (along its longest axis), as the
/// authors' `binvox -d 64`.
pub const SOLID_RESOLUTION: usize = 64;

/// A model's solid as a fine voxel grid in its CAD frame, for fast inside queries.
#[derive(Debug, Clone)]
pub struct SolidGrid {
    /// Lowest corner of the grid, CAD frame.
    pub min: Point3<f64>,
    /// Cell side, metres.
    pub cell: f64,
    /// Cells along x, y and z.
    pub dims: [usize; 3],
    /// Whether each cell is solid, index `(i * dims[1] + j) * dims[2] + k` (z fastest).
    pub bits: Vec<bool>,
    /// Centres of the solid cells, CAD frame.
    pub centres: Vec<Point3<f32>>,
}

impl SolidGrid {
    /// Voxelises `model` as binvox does (`-d 64`, which fills every voxel a face touches): a cell
    /// is solid when its centre is inside the mesh or within half a cell of its surface, so thin
    /// walls (bowl, mug, clamps, scissors) are solid too.
    pub fn build(sdf: &SignedDistance) -> Self {
        use rayon::prelude::*;
        let aabb = sdf.aabb();
        let ext = aabb.extents();
        let cell = ext.max() / SOLID_RESOLUTION as f64;
        let half = (cell * 0.5) as f32;
        let dims = [0, 1, 2].map(|k| ((ext[k] / cell).ceil() as usize).max(1));
        let bits: Vec<bool> = (0..dims[0] * dims[1] * dims[2])
            .into_par_iter()
            .map(|idx| {
                let (i, j, k) = (
                    idx / (dims[1] * dims[2]),
                    (idx / dims[2]) % dims[1],
                    idx % dims[2],
                );
                let p = (aabb.min
                    + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * cell)
                    .cast::<f32>();
                sdf.contains(&p) || sdf.distance(&p) <= half
            })
            .collect();
        let centres = (0..bits.len())
            .filter(|&idx| bits[idx])
            .map(|idx| {
                let (i, j, k) = (
                    idx / (dims[1] * dims[2]),
                    (idx / dims[2]) % dims[1],
                    idx % dims[2],
                );
                (aabb.min + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * cell)
                    .cast::<f32>()
            })
            .collect();
        Self {
            min: aabb.min,
            cell,
            dims,
            bits,
            centres,
        }
    }

    /// The ICC point set as the authors build it (notes §3.2): the solid cells' centres
    /// voxel-downsampled at `pitch` (Open3D's `voxel_down_sample`: cells counted from the
    /// centres' minimum corner, one point per cell at the mean of its centres), so every
    /// `pitch` cell the solid touches has a point. In cell order.
    pub fn cell_points(&self, pitch: f64) -> Vec<Point3<f32>> {
        use std::collections::BTreeMap;
        let Some(lo) = self.centres.iter().copied().reduce(|a, b| a.inf(&b)) else {
            return Vec::new();
        };
        if pitch.is_nan() || pitch <= 0.0 {
            return Vec::new();
        }
        let lo = lo.cast::<f64>();
        let mut cells: BTreeMap<[i64; 3], (Vector3<f64>, usize)> = BTreeMap::new();
        for p in &self.centres {
            let p = p.cast::<f64>();
            let key = ((p - lo) / pitch).map(|x| x.floor() as i64);
            let e = cells
                .entry([key.x, key.y, key.z])
                .or_insert((Vector3::zeros(), 0));
            e.0 += p.coords;
            e.1 += 1;
        }
        cells
            .values()
            .map(|(sum, count)| Point3::from(sum / *count as f64).cast::<f32>())
            .collect()
    }

    /// Whether `p` (CAD frame) lies in a solid cell.
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let v = (p - self.min) / self.cell;
        if v.x < 0.0 || v.y < 0.0 || v.z < 0.0 {
            return false;
        }
        let (i, j, k) = (v.x as usize, v.y as usize, v.z as usize);
        if i >= self.dims[0] || j >= self.dims[1] || k >= self.dims[2] {
            return false;
        }
        self.bits[(i * self.dims[1] + j) * self.dims[2] + k]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::cuboid;

    #[test]
    fn solid_cell_points_cover_a_box_cell_by_cell() {
        // A 10 x 20 x 30 cm box at 1 cm: the 64-voxel solid (4.7 mm cells) is the box plus
        // the half-cell surface band, so every 1 cm cell of the box has one point (the band
        // adds at most one layer of cells per axis), and no point lies past the band.
        let mesh = cuboid(Vector3::new(0.1, 0.2, 0.3), [0.0, 1.0, 0.0, 1.0]);
        let sdf = crate::sdf::SignedDistance::new(&mesh).unwrap();
        let solid = SolidGrid::build(&sdf);
        let points = solid.cell_points(0.01);
        assert!(
            (10 * 20 * 30..=11 * 21 * 31).contains(&points.len()),
            "{}",
            points.len()
        );
        let band = solid.cell as f32;
        for p in &points {
            assert!(
                p.x.abs() <= 0.05 + band && p.y.abs() <= 0.1 + band && p.z.abs() <= 0.15 + band,
                "{p}"
            );
        }
        // Deterministic, in cell order.
        assert_eq!(points, solid.cell_points(0.01));
    }

    #[test]
    fn thin_walls_keep_a_point_in_every_cell_they_cross() {
        // A cup 8 cm across and 10 cm tall with 2 mm walls: at its pitch (diag / 32, 4.0 mm)
        // most pitch-cell centres miss the wall; the cell points do not.
        let outer = [(0.04, 0.0), (0.04, 0.1)];
        let mesh = crate::primitives::cup(&outer, 0.002, 0.004, 48, [0.0, 1.0, 0.0, 1.0]);
        let sdf = crate::sdf::SignedDistance::new(&mesh).unwrap();
        let pitch = mesh.aabb().extents().norm() / 32.0;
        let centres = sdf.solid_grid_points(pitch);
        let cells = SolidGrid::build(&sdf).cell_points(pitch);
        // The wall's area over a cell face: side 2 pi r h + bottom pi r^2 (a surface crosses
        // at least that many cells).
        let area = std::f64::consts::TAU * 0.04 * 0.1 + std::f64::consts::PI * 0.04 * 0.04;
        let crossed = area / (pitch * pitch);
        assert!(
            cells.len() as f64 > 0.8 * crossed,
            "{} cell points, at least {crossed:.0} cells crossed",
            cells.len()
        );
        assert!(
            cells.len() > 3 * centres.len(),
            "{} vs {}",
            cells.len(),
            centres.len()
        );
        // Every point lies in or next to the wall.
        for p in &cells {
            assert!(
                sdf.distance(p) < 0.5 * pitch as f32,
                "{p} is {} m off",
                sdf.distance(p)
            );
        }
    }
}
