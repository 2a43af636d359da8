//! Pose-error metrics of the YCB-Video protocol (notes §5.1-5.2): ADD, ADD-S (k-d tree nearest
//! neighbours), ADD(-S), and the area under the accuracy-threshold curve up to 0.1 m exactly as
//! the YCB-Video toolbox's `VOCap` computes it.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;

use crate::geometry::Pose;

/// Largest error threshold of the AUC, metres.
pub const AUC_MAX_THRESHOLD: f64 = 0.1;
/// Threshold of the "< 2 cm" rate, metres.
pub const SUCCESS_THRESHOLD: f64 = 0.02;

/// The three distances of one pose estimate, metres (`f64::INFINITY` for a missed detection).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseErrors {
    /// ADD: mean distance of corresponding model points, metres.
    #[serde(deserialize_with = "null_as_infinity")]
    pub add: f64,
    /// ADD-S: mean distance to the nearest transformed model point, metres.
    #[serde(deserialize_with = "null_as_infinity")]
    pub add_s: f64,
    /// ADD-S for symmetric classes, ADD otherwise.
    #[serde(deserialize_with = "null_as_infinity")]
    pub add_or_add_s: f64,
    /// Geodesic angle between the two rotations, degrees, in [0, 180] (NaN in files written
    /// before it was recorded).
    #[serde(default = "unknown", deserialize_with = "null_as_nan")]
    pub rotation_deg: f64,
    /// Distance between the two translations (the CAD origins), metres.
    #[serde(default = "unknown", deserialize_with = "null_as_nan")]
    pub translation: f64,
    /// Whether the class is symmetric (its ADD(-S) is ADD-S, its rotation error is not
    /// reported); false in files written before it was recorded.
    #[serde(default)]
    pub symmetric: bool,
}

fn unknown() -> f64 {
    f64::NAN
}

/// JSON has no infinity: serde_json writes the distances of a missed detection as `null`; read
/// them back as infinite.
fn null_as_infinity<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

/// A `null` (how serde_json writes NaN) read back as NaN: an unknown value.
pub fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Rotation error above which a pose counts as a near-symmetry flip when its ADD-S is small.
pub const FLIP_ROTATION_DEG: f64 = 90.0;
/// ADD-S below which a large rotation error counts as a near-symmetry flip, metres.
pub const FLIP_ADD_S: f64 = 0.01;

/// Geodesic rotation error between two poses, degrees: the angle of `R_truth^T R_pred`,
/// `acos((trace - 1) / 2)`, in [0, 180].
pub fn rotation_error_deg(truth: &Pose, pred: &Pose) -> f64 {
    truth.rotation.angle_to(&pred.rotation).to_degrees()
}

/// Translation error between two poses: `|t_truth - t_pred|`, metres.
pub fn translation_error(truth: &Pose, pred: &Pose) -> f64 {
    (truth.translation.vector - pred.translation.vector).norm()
}

impl PoseErrors {
    /// A missed detection: every error infinite.
    pub const MISSED: Self = Self {
        add: f64::INFINITY,
        add_s: f64::INFINITY,
        add_or_add_s: f64::INFINITY,
        rotation_deg: f64::INFINITY,
        translation: f64::INFINITY,
        symmetric: false,
    };

    /// ADD, ADD-S and ADD(-S) of `pred` against `truth` on the model `points` (CAD frame).
    pub fn compute(points: &[Point3<f32>], truth: &Pose, pred: &Pose, symmetric: bool) -> Self {
        let add = add(points, truth, pred);
        let add_s = add_s(points, truth, pred);
        Self {
            add,
            add_s,
            add_or_add_s: if symmetric { add_s } else { add },
            rotation_deg: rotation_error_deg(truth, pred),
            translation: translation_error(truth, pred),
            symmetric,
        }
    }

    /// A large rotation error with a small ADD-S: the pose is a near-symmetry of the truth
    /// (rotation error above [`FLIP_ROTATION_DEG`], ADD-S under [`FLIP_ADD_S`]).
    pub fn is_near_symmetry_flip(&self) -> bool {
        self.rotation_deg > FLIP_ROTATION_DEG && self.add_s < FLIP_ADD_S
    }
}

fn transformed(points: &[Point3<f32>], pose: &Pose) -> Vec<[f64; 3]> {
    points
        .iter()
        .map(|p| {
            let q = pose * p.cast::<f64>();
            [q.x, q.y, q.z]
        })
        .collect()
}

/// ADD: mean distance between corresponding model points under the two poses.
pub fn add(points: &[Point3<f32>], truth: &Pose, pred: &Pose) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let s: f64 = points
        .iter()
        .map(|p| {
            let p = p.cast::<f64>();
            ((truth * p) - (pred * p)).norm()
        })
        .sum();
    s / points.len() as f64
}

/// ADD-S: mean over the ground-truth-transformed points of the distance to the nearest
/// predicted-transformed point (k-d tree on the predicted points, as the evaluation code).
pub fn add_s(points: &[Point3<f32>], truth: &Pose, pred: &Pose) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let predicted = transformed(points, pred);
    let Ok(tree) = ImmutableKdTree::<f64, 3>::new_from_slice(&predicted) else {
        return f64::NAN;
    };
    let s: f64 = transformed(points, truth)
        .iter()
        .map(|q| {
            tree.query(q)
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute()
                .distance
                .sqrt()
        })
        .sum();
    s / points.len() as f64
}

/// Area under the accuracy-threshold curve for thresholds up to `max` (VOCap of the YCB-Video
/// toolbox, notes §5.2), in [0, 1]. Errors above `max` (and infinite ones, missed detections)
/// count in the denominator but never as correct. An empty list gives 0.
pub fn vocap_auc(errors: &[f64], max: f64) -> f64 {
    let n = errors.len();
    if n == 0 {
        return 0.0;
    }
    let mut d: Vec<f64> = errors
        .iter()
        .map(|&e| {
            if e.is_nan() || e > max {
                f64::INFINITY
            } else {
                e
            }
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let finite: Vec<f64> = d.iter().copied().take_while(|e| e.is_finite()).collect();
    if finite.is_empty() {
        return 0.0;
    }
    // rec = [0, d_1..d_m, max], prec = [0, 1/n..m/n, m/n]
    let m = finite.len();
    let mut rec = Vec::with_capacity(m + 2);
    let mut prec: Vec<f64> = Vec::with_capacity(m + 2);
    rec.push(0.0);
    prec.push(0.0);
    for (k, &e) in finite.iter().enumerate() {
        rec.push(e);
        prec.push((k + 1) as f64 / n as f64);
    }
    rec.push(max);
    prec.push(m as f64 / n as f64);
    // (The toolbox then takes the running maximum of the precision: a no-op here, where the
    // precision is non-decreasing by construction.)
    // Right-endpoint sum where rec changes.
    let mut area = 0.0;
    for i in 1..rec.len() {
        if rec[i] != rec[i - 1] {
            area += (rec[i] - rec[i - 1]) * prec[i];
        }
    }
    area / max
}

/// Fraction of errors below `threshold` (infinite ones count as failures).
pub fn success_rate(errors: &[f64], threshold: f64) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    errors.iter().filter(|&&e| e < threshold).count() as f64 / errors.len() as f64
}

/// The accuracy-threshold curve for plotting: `(threshold, fraction of errors <= threshold)` at
/// `steps + 1` thresholds in [0, `max`].
pub fn accuracy_curve(errors: &[f64], max: f64, steps: usize) -> Vec<(f64, f64)> {
    let mut d: Vec<f64> = errors.iter().copied().filter(|e| !e.is_nan()).collect();
    d.sort_by(f64::total_cmp);
    let n = errors.len().max(1) as f64;
    (0..=steps)
        .map(|i| {
            let th = max * i as f64 / steps.max(1) as f64;
            let k = d.partition_point(|&e| e <= th);
            (th, k as f64 / n)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missed_and_unknown_errors_survive_a_json_round_trip() {
        let json = serde_json::to_string(&PoseErrors::MISSED).unwrap();
        assert!(json.contains("null"), "{json}");
        let back: PoseErrors = serde_json::from_str(&json).unwrap();
        assert!(back.add.is_infinite() && back.add_s.is_infinite());
        assert!(back.add_or_add_s.is_infinite());
        let old: PoseErrors =
            serde_json::from_str(r#"{"add":0.01,"add_s":0.005,"add_or_add_s":0.01}"#).unwrap();
        assert!(old.rotation_deg.is_nan() && old.translation.is_nan());
    }
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn auc_of_hand_made_lists() {
        // One error of 0 among one: accuracy 1 from threshold 0, AUC 1.
        assert!((vocap_auc(&[0.0], 0.1) - 1.0).abs() < 1e-12);
        // Errors 0.02 and 0.06 of n = 2: rec [0, .02, .06, .1], prec [0, .5, 1, 1]
        // area = .02*.5 + .04*1 + .04*1 = 0.09 -> 0.9.
        assert!((vocap_auc(&[0.06, 0.02], 0.1) - 0.9).abs() < 1e-12);
        // Add an error above 0.1 and a missed detection (n = 4): prec [0, .25, .5, .5]
        // area = .02*.25 + .04*.5 + .04*.5 = 0.045 -> 0.45.
        let e = [0.02, 0.5, 0.06, f64::INFINITY];
        assert!((vocap_auc(&e, 0.1) - 0.45).abs() < 1e-12);
        // Nothing below the maximum, or nothing at all: 0.
        assert_eq!(vocap_auc(&[0.2, f64::INFINITY], 0.1), 0.0);
        assert_eq!(vocap_auc(&[], 0.1), 0.0);
        // Ties: two errors of 0.05 (n = 2): rec [0, .05, .05, .1], prec [0, .5, 1, 1]:
        // .05*.5 + (skip) + .05*1 = 0.075 -> 0.75.
        assert!((vocap_auc(&[0.05, 0.05], 0.1) - 0.75).abs() < 1e-12);
        assert!((success_rate(&e, 0.03) - 0.25).abs() < 1e-12);
        let curve = accuracy_curve(&e, 0.1, 10);
        assert_eq!(curve.first().unwrap().1, 0.0);
        assert!((curve.last().unwrap().1 - 0.5).abs() < 1e-12);
    }

    fn box_points() -> Vec<Point3<f32>> {
        let mut v = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..5 {
                    v.push(Point3::new(
                        i as f32 * 0.02 - 0.04,
                        j as f32 * 0.01 - 0.02,
                        k as f32 * 0.005 - 0.01,
                    ));
                }
            }
        }
        v
    }

    #[test]
    fn add_is_zero_at_the_truth_and_add_s_never_exceeds_add() {
        let pts = box_points();
        let truth = Pose::from_parts(
            Translation3::new(0.1, -0.05, 0.7),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        );
        let e = PoseErrors::compute(&pts, &truth, &truth, false);
        assert!(e.add.abs() < 1e-9 && e.add_s.abs() < 1e-9);
        // A pure translation of 1 cm: ADD exactly 1 cm.
        let moved = Pose::from_parts(
            Translation3::from(truth.translation.vector + Vector3::new(0.01, 0.0, 0.0)),
            truth.rotation,
        );
        assert!((add(&pts, &truth, &moved) - 0.01).abs() < 1e-9);
        // A half turn about the box's z axis is a symmetry of the box: ADD-S 0, ADD large.
        let flipped = truth * Pose::rotation(Vector3::z() * std::f64::consts::PI);
        let e = PoseErrors::compute(&pts, &truth, &flipped, true);
        assert!(e.add_s < 1e-6, "{e:?}");
        assert!(e.add > 0.02);
        assert_eq!(e.add_or_add_s, e.add_s);
        for angle in [0.05, 0.3, 1.0, 2.0] {
            let p = truth * Pose::rotation(Vector3::new(0.3, 0.5, 0.8).normalize() * angle);
            assert!(add_s(&pts, &truth, &p) <= add(&pts, &truth, &p) + 1e-12);
        }
    }

    #[test]
    fn add_s_of_a_shift_along_the_grid_is_the_hand_computed_nearest_distance() {
        // The box's points lie 2 cm apart in x (5 columns), 1 cm in y, 0.5 cm in z. Shifted
        // 1.5 cm along x, each truth point's nearest shifted point is the next column's, 0.5 cm
        // away, except the first column's (its nearest is its own shift, 1.5 cm): ADD-S =
        // 4/5 x 0.5 cm + 1/5 x 1.5 cm = 0.7 cm, ADD = 1.5 cm.
        let pts = box_points();
        let truth = Pose::from_parts(
            Translation3::new(0.1, -0.05, 0.7),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        );
        let shifted = truth * Pose::translation(0.015, 0.0, 0.0);
        let e = PoseErrors::compute(&pts, &truth, &shifted, true);
        assert!((e.add_s - 0.007).abs() < 1e-7, "{e:?}");
        assert!((e.add - 0.015).abs() < 1e-7, "{e:?}");
        assert_eq!(e.add_or_add_s, e.add_s);
        let e = PoseErrors::compute(&pts, &truth, &shifted, false);
        assert_eq!(e.add_or_add_s, e.add);
    }

    #[test]
    fn an_error_equal_to_the_maximum_counts_and_a_flip_is_strictly_beyond_both_bounds() {
        // The toolbox keeps errors equal to the maximum (`D(D > max) = inf`): errors 0.05 and
        // 0.1 of n = 2, rec [0, .05, .1, .1], prec [0, .5, 1, 1]: .05*.5 + .05*1 -> 0.75
        // (0.5 if the error of 0.1 were dropped).
        assert!((vocap_auc(&[0.05, 0.1], 0.1) - 0.75).abs() < 1e-12);
        let flip = |rotation_deg: f64, add_s: f64| {
            PoseErrors {
                rotation_deg,
                add_s,
                ..PoseErrors::MISSED
            }
            .is_near_symmetry_flip()
        };
        assert!(flip(FLIP_ROTATION_DEG + 1e-9, FLIP_ADD_S - 1e-9));
        assert!(!flip(FLIP_ROTATION_DEG, 0.0), "at the rotation bound");
        assert!(!flip(179.0, FLIP_ADD_S), "at the ADD-S bound");
        // A success is an error below the threshold, not at it.
        assert_eq!(success_rate(&[0.02, 0.03, 0.04], 0.03), 1.0 / 3.0);
    }

    #[test]
    fn rotation_and_translation_errors_of_hand_computed_poses() {
        let truth = Pose::from_parts(
            Translation3::new(0.1, -0.05, 0.7),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        );
        assert!(rotation_error_deg(&truth, &truth).abs() < 1e-6);
        assert!(translation_error(&truth, &truth).abs() < 1e-12);
        // A 30-degree turn about x in the object frame, and 3-4-0 cm off: 30 deg, 5 cm.
        let pred = Pose::from_parts(
            Translation3::new(0.13, -0.01, 0.7),
            truth.rotation
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians()),
        );
        assert!((rotation_error_deg(&truth, &pred) - 30.0).abs() < 1e-9);
        assert!((translation_error(&truth, &pred) - 0.05).abs() < 1e-12);
        // Applied in the camera frame instead, the angle is the same (geodesic distance).
        let pred = Pose::from_parts(
            truth.translation,
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 135f64.to_radians())
                * truth.rotation,
        );
        assert!((rotation_error_deg(&truth, &pred) - 135.0).abs() < 1e-9);
        // A half turn is 180 degrees, never 0 (q and -q are the same rotation).
        let half = truth * Pose::rotation(Vector3::z() * std::f64::consts::PI);
        assert!((rotation_error_deg(&truth, &half) - 180.0).abs() < 1e-6);
        let e = PoseErrors::compute(&box_points(), &truth, &half, true);
        assert!((e.rotation_deg - 180.0).abs() < 1e-6 && e.translation < 1e-12);
        // The box's half turn about z is a symmetry: a near-symmetry flip; 30 degrees is not.
        assert!(e.is_near_symmetry_flip());
        let tilted = truth * Pose::rotation(Vector3::x() * 30f64.to_radians());
        assert!(!PoseErrors::compute(&box_points(), &truth, &tilted, true).is_near_symmetry_flip());
        assert!(!PoseErrors::MISSED.is_near_symmetry_flip());
    }
}
