//! The ICC point sets of the 21 YCB-Video objects (issue 15 item 5): every class, thin ones
//! included (scissors, clamps, bowl and mug walls), has a point in every pitch cell its solid
//! touches, and so a usable set for the collision checks.

mod common;

use morefusion_data::models::ModelSet;

/// Fewest ICC points a class may have: below this the occupancy voxelisation of ICC (32^3 at
/// the class pitch, diag / 32) sees a few scattered voxels, not the object.
const MIN_ICC_POINTS: usize = 200;

#[test]
fn every_ycb_class_has_a_usable_icc_point_set() {
    let Some(dir) = common::ycb_models() else {
        return;
    };
    let models = ModelSet::load_folder(&dir).unwrap();
    assert_eq!(models.class_ids().len(), 21);
    for m in models.iter() {
        let cells = m.icc_points();
        let centres = m.solid_grid_points();
        eprintln!(
            "{:2} {:24} {:5} ICC points ({:5} pitch-cell centres inside)",
            m.class.id,
            m.class.name,
            cells.len(),
            centres.len()
        );
        assert!(
            cells.len() >= MIN_ICC_POINTS,
            "{}: {} ICC points",
            m.class.name,
            cells.len()
        );
        // A point per touched cell: never fewer than the cells whose centre is inside.
        assert!(
            cells.len() >= centres.len(),
            "{}: {} < {}",
            m.class.name,
            cells.len(),
            centres.len()
        );
        // Every point is inside or next to the surface (the fine solid's half-voxel band).
        let pitch = m.pitch() as f32;
        for p in &cells {
            let d = m.signed_distance(p);
            assert!(d > -pitch, "{}: {p} is {} m outside", m.class.name, -d);
        }
    }
}
