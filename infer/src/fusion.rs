//! Object-level volumetric fusion (paper §3.1; notes §6.2): a background map at 1 cm and one
//! map per object instance at its class pitch, fed by RGB-D frames with instance masks and
//! camera poses, and queried for the four-state 32^3 grids of any instance in any camera frame.
//!
//! As the authors' `OctomapServer`: rays from the camera to every valid point (every second
//! pixel) mark free space in the background map only; each instance's points are hits in its
//! own map, the remaining points hits in the background map. Object maps never store free space.

use morefusion_data::geometry::{OrganizedCloud, Pose};
use morefusion_inputs::grids::{GridFrame, ObservedGrids};
use nalgebra::Point3;

use crate::occupancy_map::OccupancyMap;

/// Resolution of the background map, metres (the authors' launch files).
pub const BACKGROUND_RESOLUTION: f64 = 0.01;
/// Pixel stride of integration (the authors use every second pixel in x and y).
pub const PIXEL_STRIDE: u32 = 2;
/// Pixel stride of the free-space rays: 4 pixels are 7 mm at 1 m with the Cluttered-YCB camera,
/// under the 1 cm background voxel, so every voxel near a surface is still crossed.
pub const FREE_RAY_STRIDE: u32 = 4;
/// Length of the free-space rays before their endpoint, metres: more than half the largest
/// object grid (16 x 1 cm from its centre). OctoMap casts whole rays; the grids never look
/// further from a surface.
pub const FREE_BAND: f64 = 0.2;

/// One object instance of the map.
#[derive(Debug, Clone)]
pub struct MapInstance {
    /// Map id of the instance (from 1, never reused).
    pub id: u32,
    /// Its class (YCB-Video id).
    pub class_id: u32,
    /// Its occupancy map at the class pitch.
    pub map: OccupancyMap,
    /// Grid centre: the centroid of its points at the first integration (world frame).
    pub centre: Point3<f64>,
    /// Spawned CAD model pose (world frame), once CAD alignment froze it.
    pub spawned: Option<Pose>,
}

/// The background map and the object maps.
#[derive(Debug, Clone)]
pub struct MultiInstanceMap {
    /// Everything that is no object instance, at 1 cm.
    pub background: OccupancyMap,
    /// The object instances, in creation order.
    pub instances: Vec<MapInstance>,
    next_id: u32,
}

impl Default for MultiInstanceMap {
    fn default() -> Self {
        Self::new()
    }
}

impl MultiInstanceMap {
    /// An empty map.
    pub fn new() -> Self {
        Self {
            background: OccupancyMap::new(BACKGROUND_RESOLUTION),
            instances: Vec::new(),
            next_id: 1,
        }
    }

    /// The instance of map id `id`.
    pub fn get(&self, id: u32) -> Option<&MapInstance> {
        self.instances.iter().find(|i| i.id == id)
    }

    /// The instance of map id `id`, to change.
    pub fn get_mut(&mut self, id: u32) -> Option<&mut MapInstance> {
        self.instances.iter_mut().find(|i| i.id == id)
    }

    /// Creates an instance of `class_id` at pitch `pitch` centred at `centre` (world).
    pub fn add_instance(&mut self, class_id: u32, pitch: f64, centre: Point3<f64>) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        self.instances.push(MapInstance {
            id,
            class_id,
            map: OccupancyMap::new(pitch),
            centre,
            spawned: None,
        });
        id
    }

    /// Integrates one frame. `labels[i]` is the map instance id of pixel `i` (0 = background,
    /// `u32::MAX` = uncertain: neither occupied nor used for free space).
    pub fn integrate(&mut self, cloud: &OrganizedCloud, labels: &[u32], cam_to_world: &Pose) {
        let origin = Point3::from(cam_to_world.translation.vector);
        let (w, h) = (cloud.width, cloud.height);
        let mut all = Vec::new();
        let mut background = Vec::new();
        let mut per_instance: std::collections::HashMap<u32, Vec<Point3<f64>>> = Default::default();
        for v in (0..h).step_by(PIXEL_STRIDE as usize) {
            for u in (0..w).step_by(PIXEL_STRIDE as usize) {
                let Some(p) = cloud.get(u, v) else { continue };
                let l = labels[(v * w + u) as usize];
                if l == u32::MAX {
                    continue;
                }
                let pw = cam_to_world * p.cast::<f64>();
                if u % FREE_RAY_STRIDE == 0 && v % FREE_RAY_STRIDE == 0 {
                    all.push(pw);
                }
                if l == 0 {
                    background.push(pw);
                } else {
                    per_instance.entry(l).or_default().push(pw);
                }
            }
        }
        // Free space along every ray, in the background map; object endpoints are free there
        // too (they are not background).
        self.background
            .insert_rays(&origin, &background, &all, Some(FREE_BAND));
        for (id, pts) in per_instance {
            if let Some(inst) = self.get_mut(id) {
                inst.map.insert_scan(&origin, &pts, false);
            }
        }
    }

    /// The grid frame of instance `id` in the camera frame of `cam_to_world`.
    pub fn grid_frame(&self, id: u32, cam_to_world: &Pose, dim: usize) -> Option<GridFrame> {
        let inst = self.get(id)?;
        let centre = cam_to_world.inverse() * inst.centre;
        Some(GridFrame::centred(&centre, inst.map.resolution, dim))
    }

    /// The target / non-target / free grids of instance `id` in grid frame `gf` (camera frame
    /// of `cam_to_world`), as the authors' server publishes them (notes §6.2): target where its
    /// own map is above 0.5; elsewhere non-target where another map (background included) is
    /// at the clamping maximum or a spawned object's solid is; free where the background map is
    /// below 0.5. `solids` reports whether a world point is inside a spawned object other than
    /// `id`.
    pub fn grids(
        &self,
        id: u32,
        gf: &GridFrame,
        cam_to_world: &Pose,
        solids: &dyn Fn(u32, &Point3<f64>) -> bool,
    ) -> ObservedGrids {
        let n = gf.len();
        let mut g = ObservedGrids {
            target: vec![false; n],
            nontarget: vec![false; n],
            free: vec![false; n],
        };
        let own = self.get(id);
        gf.for_each_voxel(|i, c| {
            let pw = cam_to_world * c;
            if own.is_some_and(|o| o.map.probability(&pw).is_some_and(|p| p > 0.5)) {
                g.target[i] = true;
                return;
            }
            let other = self.background.is_certain(&pw)
                || self
                    .instances
                    .iter()
                    .any(|o| o.id != id && o.map.is_certain(&pw))
                || solids(id, &pw);
            if other {
                g.nontarget[i] = true;
            } else if self.background.probability(&pw).is_some_and(|p| p < 0.5) {
                g.free[i] = true;
            }
        });
        g
    }
}
