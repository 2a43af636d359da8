//! Camera trajectories around a pile (paper §4; notes §4): keyframe eyes at a fixed distance
//! from the bin centre and 45-90 degrees elevation, keyframe look-at targets inside the pile,
//! both interpolated smoothly (Catmull-Rom) to the frames of a scene.

use nalgebra::{Point3, Vector3};
use rand::{Rng, RngExt};

use morefusion_data::error::{DataError, Result};
use morefusion_data::geometry::{Pose, look_at};
use morefusion_data::mesh::Aabb;
use morefusion_data::trajectory::TrajectoryConfig;

/// Uniform Catmull-Rom interpolation of `keys` at parameter `t` in [0, keys.len() - 1].
fn catmull_rom<T>(keys: &[T], t: f64) -> T
where
    T: Copy
        + std::ops::Add<Output = T>
        + std::ops::Sub<Output = T>
        + std::ops::Mul<f64, Output = T>,
{
    let n = keys.len();
    let i = (t.floor() as usize).min(n - 2);
    let s = t - i as f64;
    let p1 = keys[i];
    let p2 = keys[i + 1];
    let p0 = if i == 0 { p1 - (p2 - p1) } else { keys[i - 1] };
    let p3 = if i + 2 < n {
        keys[i + 2]
    } else {
        p2 + (p2 - p1)
    };
    let (s2, s3) = (s * s, s * s * s);
    (p1 * 2.0
        + (p2 - p0) * s
        + (p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3) * s2
        + (p1 * 3.0 - p0 - p2 * 3.0 + p3) * s3)
        * 0.5
}

/// `frames` camera-to-world poses looking into `pile` from around `centre`.
pub fn camera_trajectory(
    centre: &Point3<f64>,
    pile: &Aabb,
    frames: usize,
    cfg: &TrajectoryConfig,
    rng: &mut impl Rng,
) -> Result<Vec<Pose>> {
    cfg.validate()?;
    if frames == 0 {
        return Err(DataError::invalid(
            "trajectory: frames must be at least 1".to_string(),
        ));
    }
    let k = cfg.keyframes;
    let ext = pile.extents();
    let mut targets: Vec<Vector3<f64>> = (0..k)
        .map(|_| {
            Vector3::new(
                pile.min.x + ext.x * rng.random::<f64>(),
                pile.min.y + ext.y * rng.random::<f64>(),
                pile.min.z + ext.z * rng.random::<f64>(),
            )
        })
        .collect();
    // Greedy nearest-neighbour order, so the look-at point moves smoothly.
    for i in 1..k {
        let prev = targets[i - 1];
        let j = (i..k)
            .min_by(|&a, &b| {
                (targets[a] - prev)
                    .norm()
                    .total_cmp(&(targets[b] - prev).norm())
            })
            .expect("non-empty");
        targets.swap(i, j);
    }
    let (elo, ehi) = (
        cfg.elevation_deg[0].to_radians(),
        cfg.elevation_deg[1].to_radians(),
    );
    let step = cfg.max_azimuth_step_deg.to_radians();
    let mut az = vec![rng.random_range(0.0..std::f64::consts::TAU)];
    for i in 1..k {
        az.push(az[i - 1] + rng.random_range(-step..=step));
    }
    let el: Vec<f64> = (0..k).map(|_| rng.random_range(elo..=ehi)).collect();
    let up = Vector3::z();
    (0..frames)
        .map(|f| {
            let t = if frames == 1 {
                0.0
            } else {
                (k - 1) as f64 * f as f64 / (frames - 1) as f64
            };
            let a = catmull_rom(&az, t);
            let e = catmull_rom(&el, t).clamp(elo, ehi);
            let target = Point3::from(catmull_rom(&targets, t));
            let dir = Vector3::new(e.cos() * a.sin(), -e.cos() * a.cos(), e.sin());
            let eye = centre + dir * cfg.distance;
            look_at(&eye, &target, &up)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn eyes_are_at_distance_and_elevation_and_move_smoothly() {
        let centre = Point3::new(0.0, 0.0, 0.1);
        let pile = Aabb {
            min: Point3::new(-0.1, -0.1, 0.0),
            max: Point3::new(0.1, 0.1, 0.15),
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let poses =
            camera_trajectory(&centre, &pile, 15, &TrajectoryConfig::default(), &mut rng).unwrap();
        assert_eq!(poses.len(), 15);
        for (i, p) in poses.iter().enumerate() {
            let eye = Point3::from(p.translation.vector);
            let d = eye - centre;
            assert!((d.norm() - 1.0).abs() < 1e-9);
            let elev = (d.z / d.norm()).asin().to_degrees();
            assert!((45.0 - 1e-6..=90.0 + 1e-6).contains(&elev), "{elev}");
            // The optical axis passes through the pile box (looks at a point inside it).
            let axis = p.rotation * Vector3::z();
            let closest = (0..200).map(|s| eye + axis * (s as f64 * 0.01)).any(|q| {
                q.x >= -0.1 && q.x <= 0.1 && q.y >= -0.1 && q.y <= 0.1 && q.z >= 0.0 && q.z <= 0.15
            });
            assert!(closest);
            if i > 0 {
                let prev = Point3::from(poses[i - 1].translation.vector);
                assert!(
                    (eye - prev).norm() < 0.6,
                    "jump of {} m",
                    (eye - prev).norm()
                );
            }
        }
    }
}
