//! The ICC timing problem: 10 procedural objects with 32^3 grids, shared by the criterion bench
//! (`infer/benches/icc.rs`) and `morefusion bench-icc` (the GPU pack's ICC row), so that both
//! time the same refinement.

use crate::icc::{IccModel, IccObject};
use morefusion_data::error::DataError;
use morefusion_data::geometry::Pose;
use morefusion_data::models::{GRID_DIM, ModelSet};
use morefusion_inputs::grids::GridFrame;
use nalgebra::{Point3, Translation3, UnitQuaternion};

/// Spacing of the 5 x 2 layout, metres: neighbours' grids overlap.
const SPACING: f64 = 0.12;
/// Distance of the layout from the camera, metres.
const DEPTH: f64 = 0.7;
/// How far each initial pose is off its grid centre, metres.
const OFFSET: f64 = 0.005;

/// The classes of the problem: the first ten procedural objects.
const CLASSES: [u32; 10] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10];

/// The objects' point sets (built once; [`objects`] borrows them).
pub fn models(set: &ModelSet) -> Result<Vec<IccModel>, DataError> {
    CLASSES
        .iter()
        .map(|&k| Ok(IccModel::from_object(set.require(k)?)))
        .collect()
}

/// Ten objects in a 5 x 2 layout 12 cm apart at 0.7 m, each 5 mm off its grid centre and
/// turned a little, observed as a slab of target voxels with free space in front of it.
pub fn objects<'a>(
    set: &ModelSet,
    models: &'a [IccModel],
) -> Result<Vec<IccObject<'a>>, DataError> {
    CLASSES
        .iter()
        .zip(models)
        .enumerate()
        .map(|(i, (&k, model))| {
            let centre = Point3::new(
                (i % 5) as f64 * SPACING - 2.0 * SPACING,
                (i / 5) as f64 * SPACING - SPACING / 2.0,
                DEPTH,
            );
            let grid = GridFrame::centred(&centre, set.require(k)?.pitch(), GRID_DIM);
            let n = grid.len();
            Ok(IccObject {
                model,
                pose: Pose::from_parts(
                    Translation3::new(centre.x + OFFSET, centre.y, centre.z),
                    UnitQuaternion::from_euler_angles(0.1 * i as f64, 0.2, 0.0),
                ),
                grid,
                target: (0..n)
                    .map(|v| v % (GRID_DIM * GRID_DIM) / GRID_DIM == 20)
                    .collect(),
                noentry: (0..n).map(|v| v % GRID_DIM < 6).collect(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_objects_with_full_grids() {
        let set = ModelSet::procedural();
        let models = models(&set).unwrap();
        let objects = objects(&set, &models).unwrap();
        assert_eq!(objects.len(), 10);
        for o in &objects {
            assert_eq!(o.target.len(), GRID_DIM.pow(3));
            assert!(o.target.iter().any(|&t| t) && o.noentry.iter().any(|&t| t));
        }
    }
}
