//! Physics-settled piles of objects in a bin (paper §4; authors' generator: notes §4), with
//! rapier3d.
//!
//! World frame: z up, the ground is `z = 0`, the bin's floor is centred on the origin.
//! A scene drops 8-13 objects (classes drawn with replacement) one by one from random poses
//! above the bin, holding the earlier ones fixed, keeps each that ends at least half inside the
//! bin, then lets everything settle.

use std::sync::Arc;

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};
use rapier3d::math::{Pose as RPose, Vector as RVec};
use rapier3d::parry::query;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::geometry::Pose;
use crate::mesh::{Aabb, Mesh, Texture};
use crate::models::ModelSet;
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

impl SceneConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(DataError::invalid(m));
        if self.objects[0] == 0 || self.objects[0] > self.objects[1] {
            return bad(format!(
                "scene.objects = {:?}: expected 1 <= min <= max",
                self.objects
            ));
        }
        for k in 0..3 {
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
    pub class_id: u32,
    /// `T_cad2world`.
    #[serde(with = "crate::format::pose_rows")]
    pub pose: Pose,
}

/// A settled pile: the bin and the objects in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneLayout {
    pub bin: Bin,
    pub objects: Vec<PlacedObject>,
}

fn to_rapier(p: &Pose) -> RPose {
    let t = p.translation.vector.cast::<f32>();
    let q = p.rotation.quaternion().coords.cast::<f32>(); // (i, j, k, w)
    RPose::from_parts(
        RVec::new(t.x, t.y, t.z),
        rapier3d::math::Rotation::from_xyzw(q.x, q.y, q.z, q.w).normalize(),
    )
}

fn from_rapier(p: &RPose) -> Pose {
    let t = p.translation;
    let q = p.rotation;
    let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q.w as f64, q.x as f64, q.y as f64, q.z as f64,
    ));
    Pose::from_parts(Translation3::new(t.x as f64, t.y as f64, t.z as f64), uq)
}

fn rvec(p: &Point3<f32>) -> RVec {
    RVec::new(p.x, p.y, p.z)
}

struct Dropped {
    class_id: u32,
    body: RigidBodyHandle,
}

/// Fraction of the model's world bounding box (at `pose`) inside the bin interior.
pub fn inside_fraction(model_aabb: &Aabb, pose: &Pose, bin: &Bin) -> f64 {
    let world = world_aabb(model_aabb, pose);
    let vol = world.volume();
    if vol <= 0.0 {
        0.0
    } else {
        world.intersection_volume(&bin.interior()) / vol
    }
}

fn world_aabb(model_aabb: &Aabb, pose: &Pose) -> Aabb {
    let (lo, hi) = (model_aabb.min, model_aabb.max);
    let mut out: Option<Aabb> = None;
    for i in 0..8 {
        let c = Point3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        let p = pose * c;
        match &mut out {
            Some(b) => b.grow(&p),
            None => out = Some(Aabb { min: p, max: p }),
        }
    }
    out.expect("eight corners")
}

/// A random orientation, uniform over SO(3).
pub fn random_rotation(rng: &mut impl Rng) -> UnitQuaternion<f64> {
    // Shoemake's method.
    let (u1, u2, u3) = (
        rng.random::<f64>(),
        rng.random::<f64>(),
        rng.random::<f64>(),
    );
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let tau = std::f64::consts::TAU;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

/// Generates one settled pile with classes drawn (with replacement) from `class_ids`.
pub fn generate_scene(
    models: &ModelSet,
    class_ids: &[u32],
    cfg: &SceneConfig,
    rng: &mut impl Rng,
) -> Result<SceneLayout> {
    cfg.validate()?;
    if class_ids.is_empty() {
        return Err(DataError::invalid(
            "scene generation: no object classes to draw from".to_string(),
        ));
    }
    for &c in class_ids {
        models.require(c)?;
    }
    let mut ext = [0.0; 3];
    for (k, e) in ext.iter_mut().enumerate() {
        *e = rng.random_range(cfg.bin_min[k]..=cfg.bin_max[k]);
    }
    let bin = Bin {
        extents: ext,
        wall: cfg.wall,
    };
    let n_objects = rng.random_range(cfg.objects[0]..=cfg.objects[1]);

    let mut world = PhysicsWorld::new();
    world.gravity = RVec::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = cfg.dt as f32;
    let ground = world.insert_body(RigidBodyBuilder::fixed());
    world.insert_collider(
        ColliderBuilder::new(SharedShape::halfspace(RVec::Z)).friction(0.6),
        Some(ground),
    );
    let bin_body = world.insert_body(RigidBodyBuilder::fixed());
    for (c, e) in bin.slabs() {
        let col = ColliderBuilder::cuboid(e.x as f32 / 2.0, e.y as f32 / 2.0, e.z as f32 / 2.0)
            .translation(RVec::new(c.x as f32, c.y as f32, c.z as f32))
            .friction(0.6);
        world.insert_collider(col, Some(bin_body));
    }

    let interior = bin.interior();
    let ie = interior.extents();
    let mut dropped: Vec<Dropped> = Vec::new();
    for _ in 0..n_objects {
        let class_id = class_ids[rng.random_range(0..class_ids.len())];
        let model = models.require(class_id)?.clone();
        let shapes: Vec<SharedShape> = model
            .collision
            .iter()
            .filter_map(|piece| {
                SharedShape::convex_hull(&piece.iter().map(rvec).collect::<Vec<_>>())
            })
            .collect();
        if shapes.is_empty() {
            return Err(DataError::invalid(format!(
                "class {}: no valid convex collision piece",
                model.class.name
            )));
        }
        let volume: f32 = shapes.iter().map(|s| s.mass_properties(1.0).mass()).sum();
        let density = (model.class.mass_kg as f32 / volume.max(1e-9)).clamp(1.0, 1e5);
        for _try in 0..cfg.max_tries {
            // Random pose in the spawn region: the interior shrunk by 10% per side, up to 1.1x the rim.
            let pos = Vector3::new(
                interior.min.x + ie.x * rng.random_range(0.1..0.9),
                interior.min.y + ie.y * rng.random_range(0.1..0.9),
                interior.min.z + ie.z * rng.random_range(0.1..1.1),
            );
            let pose = Pose::from_parts(Translation3::from(pos), random_rotation(rng));
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(to_rapier(&pose))
                    .can_sleep(true),
            );
            for s in &shapes {
                world.insert_collider(
                    ColliderBuilder::new(s.clone())
                        .density(density)
                        .friction(0.5),
                    Some(body),
                );
            }
            if penetrates(&world, body, ground) {
                world.remove_body_with_colliders(body, true);
                continue;
            }
            for d in &dropped {
                world.bodies[d.body].set_body_type(RigidBodyType::Fixed, false);
            }
            for _ in 0..cfg.drop_steps {
                world.step();
                if world.bodies[body].is_sleeping() {
                    break;
                }
            }
            let settled = from_rapier(world.bodies[body].position());
            if inside_fraction(&model.aabb(), &settled, &bin) >= cfg.min_inside {
                dropped.push(Dropped { class_id, body });
                break;
            }
            world.remove_body_with_colliders(body, true);
        }
    }
    // Release everything and settle; objects that then fall out are removed and the rest settle again.
    for _round in 0..3 {
        for d in &dropped {
            world.bodies[d.body].set_body_type(RigidBodyType::Dynamic, true);
        }
        for _ in 0..cfg.settle_steps {
            world.step();
            if dropped.iter().all(|d| world.bodies[d.body].is_sleeping()) {
                break;
            }
        }
        let before = dropped.len();
        let mut kept = Vec::new();
        for d in dropped {
            let pose = from_rapier(world.bodies[d.body].position());
            let aabb = models.require(d.class_id)?.aabb();
            if inside_fraction(&aabb, &pose, &bin) >= cfg.min_inside {
                kept.push(d);
            } else {
                world.remove_body_with_colliders(d.body, true);
            }
        }
        dropped = kept;
        if dropped.len() == before {
            break;
        }
    }
    let objects = dropped
        .iter()
        .map(|d| PlacedObject {
            class_id: d.class_id,
            pose: from_rapier(world.bodies[d.body].position()),
        })
        .collect();
    Ok(SceneLayout { bin, objects })
}

/// Whether any collider of `body` penetrates a collider of another body (the ground excepted).
fn penetrates(world: &PhysicsWorld, body: RigidBodyHandle, ground: RigidBodyHandle) -> bool {
    let mine: Vec<&Collider> = world
        .colliders
        .iter()
        .filter(|(_, c)| c.parent() == Some(body))
        .map(|(_, c)| c)
        .collect();
    for (_, other) in world.colliders.iter() {
        let parent = other.parent();
        if parent == Some(body) || parent == Some(ground) {
            continue;
        }
        for c in &mine {
            if let Ok(Some(contact)) = query::contact(
                c.position(),
                c.shape(),
                other.position(),
                other.shape(),
                0.0,
            ) && contact.dist < 0.0
            {
                return true;
            }
        }
    }
    false
}

/// The deepest penetration (metres) between any two objects of a layout, by their convex pieces.
pub fn max_penetration(models: &ModelSet, layout: &SceneLayout) -> Result<f64> {
    let mut shapes: Vec<Vec<(RPose, SharedShape)>> = Vec::new();
    for o in &layout.objects {
        let model = models.require(o.class_id)?;
        let pose = to_rapier(&o.pose);
        shapes.push(
            model
                .collision
                .iter()
                .filter_map(|piece| {
                    SharedShape::convex_hull(&piece.iter().map(rvec).collect::<Vec<_>>())
                })
                .map(|s| (pose, s))
                .collect(),
        );
    }
    let mut worst = 0.0f64;
    for i in 0..shapes.len() {
        for j in i + 1..shapes.len() {
            for (pa, sa) in &shapes[i] {
                for (pb, sb) in &shapes[j] {
                    if let Ok(Some(c)) = query::contact(pa, sa.as_ref(), pb, sb.as_ref(), 0.0) {
                        worst = worst.max(-c.dist as f64);
                    }
                }
            }
        }
    }
    Ok(worst)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn settled_piles_are_inside_the_bin_and_do_not_interpenetrate() {
        let models = ModelSet::procedural();
        let ids = models.class_ids();
        for seed in 0..2u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let layout = generate_scene(&models, &ids, &SceneConfig::default(), &mut rng).unwrap();
            assert!(
                layout.objects.len() >= 4,
                "only {} objects kept",
                layout.objects.len()
            );
            for o in &layout.objects {
                let f = inside_fraction(
                    &models.require(o.class_id).unwrap().aabb(),
                    &o.pose,
                    &layout.bin,
                );
                assert!(f >= 0.5, "class {} only {f:.2} inside", o.class_id);
            }
            let pen = max_penetration(&models, &layout).unwrap();
            assert!(pen < 0.005, "penetration {pen} m");
        }
    }

    #[test]
    fn same_seed_same_scene() {
        let models = ModelSet::procedural();
        let ids = models.class_ids();
        let cfg = SceneConfig {
            objects: [3, 4],
            ..SceneConfig::default()
        };
        let a = generate_scene(
            &models,
            &ids,
            &cfg,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(7),
        )
        .unwrap();
        let b = generate_scene(
            &models,
            &ids,
            &cfg,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(7),
        )
        .unwrap();
        assert_eq!(a, b);
    }
}
