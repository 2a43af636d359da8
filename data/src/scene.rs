//! Physics-settled piles of objects in a bin (paper §4; authors' generator: notes §4), with
//! rapier3d.
//!
//! World frame: z up, the ground is `z = 0`, the bin's floor is centred on the origin.
//! A scene drops 8-13 objects (classes drawn with replacement) one by one from random poses
//! above the bin, holding the earlier ones fixed, keeps each that ends at least half inside the
//! bin, then lets everything settle.

use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::geometry::Pose;
use crate::mesh::{Aabb, Mesh, Texture};
use crate::primitives::{cuboid, transformed};

/// Settings of the pile generator; defaults are the authors' (notes §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Smallest and largest number of objects per scene (inclusive).
    pub objects: [usize; 2],
    /// Smallest bin outer extents (x, y, z), metres.
    pub bin_min: [f64; 3],
    /// Largest bin outer extents, metres.
    pub bin_max: [f64; 3],
    /// Wall and floor thickness, metres.
    pub wall: f64,
    /// Drop attempts per object before it is left out.
    pub max_tries: usize,
    /// Physics steps of one drop (earlier objects held).
    pub drop_steps: usize,
    /// Physics steps of the final settling.
    pub settle_steps: usize,
    /// Physics time step, seconds.
    pub dt: f64,
    /// Minimum fraction of an object's bounding box inside the bin to keep it.
    pub min_inside: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            objects: [8, 13],
            bin_min: [0.2, 0.2, 0.2],
            bin_max: [0.5, 0.5, 0.3],
            wall: 0.01,
            max_tries: 100,
            drop_steps: 1000,
            settle_steps: 10_000,
            dt: 1.0 / 240.0,
            min_inside: 0.5,
        }
    }
}

/// The largest bin extent, metres: a pile must fit in the translations a generated
/// `meta.json` may hold (`format::MAX_TRANSLATION_M`).
pub const MAX_BIN_EXTENT_M: f64 = 10.0;

impl SceneConfig {
    /// Checks the values a type cannot express; the message names the key.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(DataError::invalid(m));
        if self.objects[0] == 0 || self.objects[0] > self.objects[1] {
            return bad(format!(
                "scene.objects = {:?}: expected 1 <= min <= max",
                self.objects
            ));
        }
        for k in 0..3 {
            if self.bin_max[k].is_nan() || self.bin_max[k] > MAX_BIN_EXTENT_M {
                return bad(format!(
                    "scene.bin_max = {:?}: expected each extent at most {MAX_BIN_EXTENT_M} m",
                    self.bin_max
                ));
            }
            if !(self.bin_min[k] > 2.0 * self.wall && self.bin_min[k] <= self.bin_max[k]) {
                return bad(format!(
                    "scene bin extents {:?}..{:?}: expected min <= max and larger than two walls ({} m)",
                    self.bin_min, self.bin_max, self.wall
                ));
            }
        }
        if !(self.wall > 0.0 && self.dt > 0.0 && self.dt < 0.1 && self.max_tries > 0) {
            return bad(format!(
                "scene.wall {}, dt {}, max_tries {}: expected positive (dt < 0.1 s)",
                self.wall, self.dt, self.max_tries
            ));
        }
        if !(0.0..=1.0).contains(&self.min_inside) {
            return bad(format!(
                "scene.min_inside {}: expected a fraction in [0, 1]",
                self.min_inside
            ));
        }
        Ok(())
    }
}

/// An open box: a floor and four walls, standing on the ground centred at the world origin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    /// Outer extents (x, y, z), metres.
    pub extents: [f64; 3],
    /// Wall and floor thickness, metres.
    pub wall: f64,
}

impl Bin {
    /// The five slabs as (centre, full extents) in the world frame.
    pub fn slabs(&self) -> [(Vector3<f64>, Vector3<f64>); 5] {
        let [x, y, z] = self.extents;
        let w = self.wall;
        [
            (Vector3::new(0.0, 0.0, w / 2.0), Vector3::new(x, y, w)),
            (
                Vector3::new(x / 2.0 - w / 2.0, 0.0, z / 2.0),
                Vector3::new(w, y, z),
            ),
            (
                Vector3::new(-x / 2.0 + w / 2.0, 0.0, z / 2.0),
                Vector3::new(w, y, z),
            ),
            (
                Vector3::new(0.0, y / 2.0 - w / 2.0, z / 2.0),
                Vector3::new(x - 2.0 * w, w, z),
            ),
            (
                Vector3::new(0.0, -y / 2.0 + w / 2.0, z / 2.0),
                Vector3::new(x - 2.0 * w, w, z),
            ),
        ]
    }

    /// The space inside the walls, from the floor to the rim.
    pub fn interior(&self) -> Aabb {
        let [x, y, z] = self.extents;
        let w = self.wall;
        Aabb {
            min: Point3::new(-x / 2.0 + w, -y / 2.0 + w, w),
            max: Point3::new(x / 2.0 - w, y / 2.0 - w, z),
        }
    }

    /// The render mesh in the world frame (the bin's CAD frame is the world frame).
    pub fn mesh(&self) -> Mesh {
        let texture = Arc::new(Texture::solid([90, 120, 150]));
        let mut mesh = Mesh::new(Vec::new(), Vec::new(), Vec::new(), texture.clone());
        for (c, e) in self.slabs() {
            let slab = cuboid(e.cast::<f32>(), [0.0, 1.0, 0.0, 1.0]);
            let c = c.cast::<f32>();
            mesh.append(&transformed(slab, |p| p + c));
        }
        mesh.texture = texture;
        mesh
    }
}

/// One settled object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacedObject {
    /// Its class.
    pub class_id: u32,
    /// `T_cad2world`.
    #[serde(with = "crate::geometry::pose_rows")]
    pub pose: Pose,
}

/// A settled pile: the bin and the objects in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneLayout {
    /// The bin the objects were dropped into.
    pub bin: Bin,
    /// The settled objects (those that stayed at least half inside the bin).
    pub objects: Vec<PlacedObject>,
}
