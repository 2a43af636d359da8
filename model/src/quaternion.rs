//! Quaternions (w, x, y, z) to rotation matrices, batched, differentiable.

use burn::tensor::Tensor;

/// Rotation matrices of quaternions `[n, 4]` (w, x, y, z), `[n, 3, 3]`. The quaternion need not
/// be unit: it is scaled by sqrt(2 / |q|^2) first (as trimesh and the authors' code do).
pub fn quaternion_to_matrix(q: Tensor<2>) -> Tensor<3> {
    let [n, _] = q.dims();
    let norm2 = q.clone().powi_scalar(2).sum_dim(1).clamp_min(1e-12); // [n, 1]
    let q = q * (norm2.recip().mul_scalar(2.0)).sqrt();
    let c = |i: usize| q.clone().narrow(1, i, 1); // [n, 1]
    let (w, x, y, z) = (c(0), c(1), c(2), c(3));
    let one = || Tensor::<2>::ones([n, 1], &q.device());
    let entries = [
        one() - (y.clone() * y.clone() + z.clone() * z.clone()),
        x.clone() * y.clone() - z.clone() * w.clone(),
        x.clone() * z.clone() + y.clone() * w.clone(),
        x.clone() * y.clone() + z.clone() * w.clone(),
        one() - (x.clone() * x.clone() + z.clone() * z.clone()),
        y.clone() * z.clone() - x.clone() * w.clone(),
        x.clone() * z.clone() - y.clone() * w.clone(),
        y.clone() * z.clone() + x.clone() * w.clone(),
        one() - (x.clone() * x + y.clone() * y),
    ];
    Tensor::cat(entries.to_vec(), 1).reshape([n, 3, 3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn matches_nalgebra_and_ignores_scale() {
        let device = Device::flex();
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.7)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -1.2);
        let w = morefusion_data::geometry::quat_to_wxyz(&q);
        let t = Tensor::<2>::from_data(
            TensorData::new(
                vec![
                    w[0] as f32 * 3.0,
                    w[1] as f32 * 3.0,
                    w[2] as f32 * 3.0,
                    w[3] as f32 * 3.0,
                ],
                [1, 4],
            ),
            &device,
        );
        let m = quaternion_to_matrix(t)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let r = q.to_rotation_matrix();
        for i in 0..3 {
            for j in 0..3 {
                assert!((m[i * 3 + j] as f64 - r[(i, j)]).abs() < 1e-5);
            }
        }
    }
}
