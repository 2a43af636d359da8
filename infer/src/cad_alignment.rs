//! CAD alignment (paper §3.4; notes §6.5): each instance keeps its most recent pose hypotheses
//! in the world frame; the CAD model is spawned once enough older hypotheses agree with the
//! latest one.

use std::collections::VecDeque;

use morefusion_data::geometry::Pose;
use morefusion_data::metrics::{add, add_s};
use nalgebra::Point3;

/// Hypotheses kept per instance.
pub const HISTORY: usize = 6;
/// Hypotheses needed before a spawn is considered.
pub const MIN_HYPOTHESES: usize = 3;
/// Older hypotheses that must agree with the latest.
pub const MIN_AGREEING: usize = 2;
/// Agreement thresholds: ADD for asymmetric classes, ADD-S for symmetric ones, metres.
pub const ADD_THRESHOLD: f64 = 0.02;
/// Agreement threshold of symmetric classes (ADD-S), metres.
pub const ADD_S_THRESHOLD: f64 = 0.01;

/// The recent hypotheses of one instance.
#[derive(Debug, Clone, Default)]
pub struct Hypotheses {
    poses: VecDeque<Pose>,
}

impl Hypotheses {
    /// Hypotheses kept (at most the latest 6).
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether none is kept.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Adds a world-frame hypothesis; returns the pose to spawn when the latest one is
    /// confirmed by at least [`MIN_AGREEING`] older ones.
    pub fn add(&mut self, pose: Pose, points: &[Point3<f32>], symmetric: bool) -> Option<Pose> {
        self.poses.push_back(pose);
        if self.poses.len() > HISTORY {
            self.poses.pop_front();
        }
        if self.poses.len() < MIN_HYPOTHESES {
            return None;
        }
        let latest = *self.poses.back().expect("just pushed");
        let agreeing = self
            .poses
            .iter()
            .take(self.poses.len() - 1)
            .filter(|p| {
                if symmetric {
                    add_s(points, p, &latest) < ADD_S_THRESHOLD
                } else {
                    add(points, p, &latest) < ADD_THRESHOLD
                }
            })
            .count();
        (agreeing >= MIN_AGREEING).then_some(latest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn points() -> Vec<Point3<f32>> {
        (0..100)
            .map(|i| {
                let t = i as f32 / 100.0;
                Point3::new(
                    0.1 * (t - 0.5),
                    0.05 * (t * 7.0).sin(),
                    0.03 * (t * 3.0).cos(),
                )
            })
            .collect()
    }

    fn at(x: f64, angle: f64) -> Pose {
        Pose::from_parts(
            Translation3::new(x, 0.1, 0.8),
            UnitQuaternion::from_euler_angles(0.0, 0.0, angle),
        )
    }

    #[test]
    fn spawns_after_agreeing_hypotheses_only() {
        let pts = points();
        let mut h = Hypotheses::default();
        assert!(h.add(at(0.0, 0.0), &pts, false).is_none());
        assert!(
            h.add(at(0.004, 0.01), &pts, false).is_none(),
            "two are not enough"
        );
        let spawned = h.add(at(0.002, 0.02), &pts, false).expect("three agreeing");
        assert!(
            (spawned.translation.vector.x - 0.002).abs() < 1e-12,
            "the latest is spawned"
        );

        // Hypotheses that disagree (5 cm and 90 degrees apart) never spawn.
        let mut h = Hypotheses::default();
        for k in 0..8 {
            let pose = at(
                0.05 * (k % 3) as f64,
                std::f64::consts::FRAC_PI_2 * (k % 2) as f64,
            );
            assert!(h.add(pose, &pts, false).is_none(), "hypothesis {k}");
        }
        assert_eq!(h.len(), HISTORY);
    }
}
