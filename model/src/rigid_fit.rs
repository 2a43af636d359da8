//! Pose from dense correspondences: a robust, weighted rigid fit (Kabsch 1976; Umeyama 1991
//! without scale) of each observed point to its predicted object-frame coordinate.
//!
//! With the coordinate head (`coordinates = true`) every sampled point `p_i` (camera frame)
//! is given a predicted position `q_i` on the CAD model (object frame). The pose `(R, t)` then
//! minimises `sum_i w_i |R q_i + t - p_i|^2`; the weights are re-estimated a few times from the
//! residuals (Cauchy / Lorentzian weights, iteratively reweighted least squares), so points
//! whose coordinates are wrong (mask edges, occluders) lose their say.

use nalgebra::{Matrix3, Vector3};

/// Reweighting rounds of [`robust_rigid_fit`] after the first, unweighted fit.
pub const REWEIGHT_ITERATIONS: usize = 4;
/// Lower bound of the Cauchy scale, metres: residuals below it count as inliers at full weight
/// (about the depth noise of a close-range sensor).
pub const MIN_RESIDUAL_SCALE_M: f64 = 0.002;
/// Median absolute residual to the scale of a Gaussian's standard deviation.
const MAD_TO_SIGMA: f64 = 1.4826;

/// A rigid transform `x -> R x + t` from the object frame into the camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidFit {
    /// Rotation, object to camera.
    pub rotation: Matrix3<f64>,
    /// Metres.
    pub translation: Vector3<f64>,
    /// Median residual `|R q_i + t - p_i|` over the points, metres.
    pub median_residual: f64,
}

/// The weighted least-squares rigid transform taking `source[i]` onto `target[i]` (Kabsch):
/// `argmin_{R, t} sum_i w_i |R s_i + t - d_i|^2` with `det R = +1`. `None` for fewer than
/// three points of positive weight, non-finite input, or collinear points (the rotation about
/// their line is then undetermined).
pub fn weighted_kabsch(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    weights: &[f64],
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let n = source.len();
    if n != target.len() || n != weights.len() {
        return None;
    }
    let used = weights.iter().filter(|&&w| w > 0.0).count();
    let total: f64 = weights.iter().filter(|w| w.is_finite()).sum();
    if used < 3 || total.is_nan() || total <= 0.0 {
        return None;
    }
    let mut cs = Vector3::zeros();
    let mut cd = Vector3::zeros();
    for ((s, d), &w) in source.iter().zip(target).zip(weights) {
        cs += s * w;
        cd += d * w;
    }
    cs /= total;
    cd /= total;
    // Cross-covariance H = sum w (s - cs)(d - cd)^T; R = V diag(1, 1, sign) U^T for H = U S V^T.
    let mut h = Matrix3::zeros();
    for ((s, d), &w) in source.iter().zip(target).zip(weights) {
        h += (s - cs) * (d - cd).transpose() * w;
    }
    if !h.iter().all(|v| v.is_finite()) {
        return None;
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut sv = svd.singular_values;
    sv.as_mut_slice()
        .sort_by(|a, b| b.partial_cmp(a).unwrap_or(std::cmp::Ordering::Equal));
    // The second singular value vanishes for collinear points (scale-free test).
    if sv[1].is_nan() || sv[1] <= 1e-9 * sv[0].max(1e-300) {
        return None;
    }
    let v = v_t.transpose();
    let sign = (v * u.transpose()).determinant().signum();
    let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, sign));
    let r = v * fix * u.transpose();
    let t = cd - r * cs;
    Some((r, t))
}

/// [`weighted_kabsch`] with `1 + REWEIGHT_ITERATIONS` rounds: all points at weight 1, then
/// Cauchy weights `1 / (1 + (r_i / sigma)^2)` from the residuals of the previous fit, with
/// `sigma = max(1.4826 * median r, MIN_RESIDUAL_SCALE_M)`.
pub fn robust_rigid_fit(source: &[Vector3<f64>], target: &[Vector3<f64>]) -> Option<RigidFit> {
    let mut weights = vec![1.0; source.len()];
    let mut fit = None;
    for round in 0..=REWEIGHT_ITERATIONS {
        let (r, t) = weighted_kabsch(source, target, &weights)?;
        let residuals: Vec<f64> = source
            .iter()
            .zip(target)
            .map(|(s, d)| (r * s + t - d).norm())
            .collect();
        let median = median(&residuals);
        fit = Some(RigidFit {
            rotation: r,
            translation: t,
            median_residual: median,
        });
        if round == REWEIGHT_ITERATIONS {
            break;
        }
        let sigma = (MAD_TO_SIGMA * median).max(MIN_RESIDUAL_SCALE_M);
        for (w, r) in weights.iter_mut().zip(&residuals) {
            *w = 1.0 / (1.0 + (r / sigma).powi(2));
        }
    }
    fit
}

fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};

    /// A hand-made pose: 70 degrees about (1, 2, -1), then t = (0.1, -0.05, 0.8) m.
    fn truth() -> (Matrix3<f64>, Vector3<f64>) {
        let axis = Unit::new_normalize(Vector3::new(1.0, 2.0, -1.0));
        let r = Rotation3::from_axis_angle(&axis, 70f64.to_radians());
        (*r.matrix(), Vector3::new(0.1, -0.05, 0.8))
    }

    /// Points of a 10 x 6 x 4 cm box's surface grid (object frame).
    fn box_points() -> Vec<Vector3<f64>> {
        let mut pts = Vec::new();
        for i in 0..5 {
            for j in 0..4 {
                for k in 0..3 {
                    pts.push(Vector3::new(
                        -0.05 + 0.025 * i as f64,
                        -0.03 + 0.02 * j as f64,
                        -0.02 + 0.02 * k as f64,
                    ));
                }
            }
        }
        pts
    }

    #[test]
    fn exact_correspondences_give_the_pose() {
        let (r, t) = truth();
        let src = box_points();
        let dst: Vec<_> = src.iter().map(|s| r * s + t).collect();
        let (r_fit, t_fit) = weighted_kabsch(&src, &dst, &vec![1.0; src.len()]).unwrap();
        assert!((r_fit - r).abs().max() < 1e-12, "{r_fit} vs {r}");
        assert!((t_fit - t).abs().max() < 1e-12);
        assert!((r_fit.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_mirrored_point_set_still_gives_a_rotation() {
        // Targets mirrored through a plane: the best proper rotation has det +1, not -1.
        let src = box_points();
        let dst: Vec<_> = src.iter().map(|s| Vector3::new(-s.x, s.y, s.z)).collect();
        let (r, _) = weighted_kabsch(&src, &dst, &vec![1.0; src.len()]).unwrap();
        assert!((r.determinant() - 1.0).abs() < 1e-9);
        assert!((r * r.transpose() - Matrix3::identity()).abs().max() < 1e-9);
    }

    #[test]
    fn weights_select_the_points_that_count() {
        // Half the points follow the pose, half a different one; zero weight on the second
        // half gives the first pose exactly.
        let (r, t) = truth();
        let src = box_points();
        let n = src.len();
        let dst: Vec<_> = src
            .iter()
            .enumerate()
            .map(|(i, s)| {
                if i < n / 2 {
                    r * s + t
                } else {
                    s + Vector3::new(0.3, 0.0, 0.0)
                }
            })
            .collect();
        let w: Vec<f64> = (0..n).map(|i| if i < n / 2 { 1.0 } else { 0.0 }).collect();
        let (r_fit, t_fit) = weighted_kabsch(&src, &dst, &w).unwrap();
        assert!((r_fit - r).abs().max() < 1e-9);
        assert!((t_fit - t).abs().max() < 1e-9);
    }

    #[test]
    fn outliers_are_down_weighted() {
        // 20% of the coordinates wrong by 5-8 cm, the rest with 1 mm noise: the robust fit is
        // within 1 mm / 1 degree, the plain least-squares fit is not.
        let (r, t) = truth();
        let src = box_points();
        let dst: Vec<_> = src
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let noise = Vector3::new(
                    ((i * 7) % 5) as f64 - 2.0,
                    ((i * 3) % 5) as f64 - 2.0,
                    ((i * 11) % 5) as f64 - 2.0,
                ) * 0.0005;
                let outlier = if i % 5 == 0 {
                    Vector3::new(0.05 + 0.001 * i as f64, -0.06, 0.07)
                } else {
                    Vector3::zeros()
                };
                r * s + t + noise + outlier
            })
            .collect();
        let angle = |a: &Matrix3<f64>| {
            let c = ((a.transpose() * r).trace() - 1.0) / 2.0;
            c.clamp(-1.0, 1.0).acos().to_degrees()
        };
        let plain = weighted_kabsch(&src, &dst, &vec![1.0; src.len()]).unwrap();
        let robust = robust_rigid_fit(&src, &dst).unwrap();
        assert!(
            (robust.translation - t).norm() < 1e-3,
            "{}",
            robust.translation - t
        );
        assert!(angle(&robust.rotation) < 1.0, "{}", angle(&robust.rotation));
        assert!((plain.1 - t).norm() > 5e-3, "{}", (plain.1 - t).norm());
        assert!(robust.median_residual < 2e-3);
    }

    #[test]
    fn degenerate_input_gives_none() {
        let line: Vec<_> = (0..10).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(weighted_kabsch(&line, &line, &[1.0; 10]).is_none());
        let two = &box_points()[..2];
        assert!(weighted_kabsch(two, two, &[1.0; 2]).is_none());
        let src = box_points();
        let mut dst = src.clone();
        dst[3].x = f64::NAN;
        assert!(weighted_kabsch(&src, &dst, &vec![1.0; src.len()]).is_none());
        assert!(weighted_kabsch(&src, &src, &vec![0.0; src.len()]).is_none());
    }
}
