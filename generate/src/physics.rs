//! The physics of the pile generator (paper §4): objects dropped one by one into the bin with
//! rapier3d and settled, kept when inside the bin and not interpenetrating.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};
use rapier3d::math::{Pose as RPose, Vector as RVec};
use rapier3d::parry::query;
use rapier3d::prelude::*;

use morefusion_data::error::{DataError, Result};
use morefusion_data::geometry::Pose;
use morefusion_data::mesh::Aabb;
use morefusion_data::models::{ModelSet, ObjectModel};
use morefusion_data::scene::{Bin, PlacedObject, SceneConfig, SceneLayout};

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
    let (mut world, ground) = bin_world(&bin, cfg);
    let mut dropped: Vec<Dropped> = Vec::new();
    for _ in 0..n_objects {
        let class_id = class_ids[rng.random_range(0..class_ids.len())];
        let model = models.require(class_id)?.clone();
        let (shapes, density) = collision_shapes(&model)?;
        for _try in 0..cfg.max_tries {
            if let Some(body) = drop_once(
                &mut world, ground, &bin, &model, &shapes, density, &dropped, cfg, rng,
            ) {
                dropped.push(Dropped { class_id, body });
                break;
            }
        }
    }
    let dropped = settle(&mut world, dropped, models, &bin, cfg)?;
    let objects = dropped
        .iter()
        .map(|d| PlacedObject {
            class_id: d.class_id,
            pose: from_rapier(world.bodies[d.body].position()),
        })
        .collect();
    Ok(SceneLayout { bin, objects })
}

/// A world with gravity, the ground and the bin's walls: fixed bodies. Returns the world and
/// the ground's body.
fn bin_world(bin: &Bin, cfg: &SceneConfig) -> (PhysicsWorld, RigidBodyHandle) {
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
    (world, ground)
}

/// The convex hulls of a model's collision pieces and the density that gives the model its
/// mass (kg / m^3, kept within 1..1e5).
fn collision_shapes(model: &ObjectModel) -> Result<(Vec<SharedShape>, f32)> {
    let shapes: Vec<SharedShape> = model
        .collision
        .iter()
        .filter_map(|piece| SharedShape::convex_hull(&piece.iter().map(rvec).collect::<Vec<_>>()))
        .collect();
    if shapes.is_empty() {
        return Err(DataError::invalid(format!(
            "class {}: no valid convex collision piece",
            model.class.name
        )));
    }
    let volume: f32 = shapes.iter().map(|s| s.mass_properties(1.0).mass()).sum();
    let density = (model.class.mass_kg as f32 / volume.max(1e-9)).clamp(1.0, 1e5);
    Ok((shapes, density))
}

/// One try at dropping `model` at a random pose in the spawn region (the interior shrunk by
/// 10% per side, up to 1.1x the rim) onto the objects `dropped` so far, held fixed: its body
/// when it starts clear of the ground and settles with at least `min_inside` of its box in
/// the bin, else `None` (the body removed).
#[allow(clippy::too_many_arguments)]
fn drop_once(
    world: &mut PhysicsWorld,
    ground: RigidBodyHandle,
    bin: &Bin,
    model: &ObjectModel,
    shapes: &[SharedShape],
    density: f32,
    dropped: &[Dropped],
    cfg: &SceneConfig,
    rng: &mut impl Rng,
) -> Option<RigidBodyHandle> {
    let interior = bin.interior();
    let ie = interior.extents();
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
    for s in shapes {
        world.insert_collider(
            ColliderBuilder::new(s.clone())
                .density(density)
                .friction(0.5),
            Some(body),
        );
    }
    if penetrates(world, body, ground) {
        world.remove_body_with_colliders(body, true);
        return None;
    }
    for d in dropped {
        world.bodies[d.body].set_body_type(RigidBodyType::Fixed, false);
    }
    for _ in 0..cfg.drop_steps {
        world.step();
        if world.bodies[body].is_sleeping() {
            break;
        }
    }
    let settled = from_rapier(world.bodies[body].position());
    if inside_fraction(&model.aabb(), &settled, bin) >= cfg.min_inside {
        return Some(body);
    }
    world.remove_body_with_colliders(body, true);
    None
}

/// Releases every dropped object and settles the pile; objects that then fall out are
/// removed and the rest settle again (up to three rounds). Returns the objects kept.
fn settle(
    world: &mut PhysicsWorld,
    mut dropped: Vec<Dropped>,
    models: &ModelSet,
    bin: &Bin,
    cfg: &SceneConfig,
) -> Result<Vec<Dropped>> {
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
            if inside_fraction(&aabb, &pose, bin) >= cfg.min_inside {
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
    Ok(dropped)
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
