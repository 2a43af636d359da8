//! Rotation parameterisations to rotation matrices, batched, differentiable: quaternions
//! (w, x, y, z; the paper) and the continuous 6D representation of Zhou et al. (CVPR 2019).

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

/// Rotation matrices of 6D vectors `[n, 6]` (Zhou et al., CVPR 2019, eq. 16): the first two
/// columns `a1 = x[0..3]`, `a2 = x[3..6]` made orthonormal by Gram-Schmidt,
/// `b1 = a1 / |a1|`, `b2 = normalise(a2 - (b1 . a2) b1)`, `b3 = b1 x b2`, `R = [b1 b2 b3]`
/// (columns), `[n, 3, 3]`. Continuous everywhere (a quaternion's sign is not), so nearby
/// rotations always have nearby parameters.
pub fn six_d_to_matrix(x: Tensor<2>) -> Tensor<3> {
    let [n, _] = x.dims();
    let normalise = |v: Tensor<2>| {
        let norm = v.clone().powi_scalar(2).sum_dim(1).add_scalar(1e-12).sqrt();
        v / norm
    };
    let b1 = normalise(x.clone().narrow(1, 0, 3));
    let a2 = x.narrow(1, 3, 3);
    let dot = (b1.clone() * a2.clone()).sum_dim(1); // [n, 1]
    let b2 = normalise(a2 - b1.clone() * dot);
    let c = |v: &Tensor<2>, i: usize| v.clone().narrow(1, i, 1);
    let b3 = Tensor::cat(
        vec![
            c(&b1, 1) * c(&b2, 2) - c(&b1, 2) * c(&b2, 1),
            c(&b1, 2) * c(&b2, 0) - c(&b1, 0) * c(&b2, 2),
            c(&b1, 0) * c(&b2, 1) - c(&b1, 1) * c(&b2, 0),
        ],
        1,
    );
    Tensor::stack::<3>(vec![b1, b2, b3], 2).reshape([n, 3, 3])
}

/// How the heads parameterise each point's rotation.
#[derive(burn::config::Config, Debug, Copy, PartialEq, Eq)]
pub enum RotationRepr {
    /// A quaternion (w, x, y, z), normalised: the paper.
    Quaternion,
    /// Two 3-vectors made orthonormal (Zhou et al., CVPR 2019): continuous.
    SixD,
}

impl RotationRepr {
    /// Head outputs per point and class.
    pub fn dims(self) -> usize {
        match self {
            Self::Quaternion => 4,
            Self::SixD => 6,
        }
    }

    /// Rotation matrices `[n, 3, 3]` of raw head outputs `[n, dims]`.
    pub fn to_matrix(self, x: Tensor<2>) -> Tensor<3> {
        match self {
            Self::Quaternion => quaternion_to_matrix(x),
            Self::SixD => six_d_to_matrix(x),
        }
    }

    /// Head outputs per point from the dims (the inverse of [`Self::dims`]).
    pub fn from_dims(dims: usize) -> Option<Self> {
        match dims {
            4 => Some(Self::Quaternion),
            6 => Some(Self::SixD),
            _ => None,
        }
    }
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
        let c = q.quaternion().coords; // (i, j, k, w), written w-first with w >= 0
        let sign = if c.w < 0.0 { -1.0 } else { 1.0 };
        let w = [sign * c.w, sign * c.x, sign * c.y, sign * c.z];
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

    fn host(t: Tensor<3>) -> Vec<f32> {
        t.into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap()
    }

    #[test]
    fn six_d_known_values() {
        let device = Device::flex();
        let r = (UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.5))
        .to_rotation_matrix();
        // The first two columns give back the rotation; so do scaled columns and a second
        // column with a component along the first (Gram-Schmidt removes it).
        let col = |j: usize| [r[(0, j)], r[(1, j)], r[(2, j)]].map(|v| v as f32);
        let (c0, c1) = (col(0), col(1));
        let mut rows = Vec::new();
        rows.extend(c0);
        rows.extend(c1);
        rows.extend(c0.map(|v| 3.0 * v));
        rows.extend((0..3).map(|i| 0.5 * c1[i] + 0.7 * c0[i]));
        let m = host(six_d_to_matrix(Tensor::<2>::from_data(
            TensorData::new(rows, [2, 6]),
            &device,
        )));
        for k in 0..2 {
            for i in 0..3 {
                for j in 0..3 {
                    let v = m[k * 9 + i * 3 + j] as f64;
                    assert!(
                        (v - r[(i, j)]).abs() < 1e-5,
                        "sample {k} ({i},{j}): {v} vs {}",
                        r[(i, j)]
                    );
                }
            }
        }
        // The canonical vector (1,0,0, 0,1,0) is the identity.
        let id = host(six_d_to_matrix(Tensor::<2>::from_data(
            TensorData::new(vec![1f32, 0., 0., 0., 1., 0.], [1, 6]),
            &device,
        )));
        for i in 0..3 {
            for j in 0..3 {
                assert!((id[i * 3 + j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn six_d_gives_rotations_with_finite_difference_gradients() {
        let device = Device::flex().autodiff();
        let x0 = [0.3f32, -1.1, 0.4, 0.9, 0.2, -0.5];
        // Any input is a proper rotation: R^T R = I, det R = 1.
        let m = host(six_d_to_matrix(Tensor::<2>::from_data(
            TensorData::new(x0.to_vec(), [1, 6]),
            &device,
        )));
        let mm =
            nalgebra::Matrix3::from_row_slice(&m.iter().map(|&v| v as f64).collect::<Vec<_>>());
        assert!((mm.transpose() * mm - nalgebra::Matrix3::identity()).norm() < 1e-5);
        assert!((mm.determinant() - 1.0).abs() < 1e-5);
        // d/dx of sum(W . R) against central differences (f64 on the host, f32 in the tensor).
        let w: Vec<f32> = (0..9).map(|i| (i as f32 * 0.37).sin()).collect();
        let f = |x: &[f32]| -> Tensor<1> {
            let t = Tensor::<2>::from_data(TensorData::new(x.to_vec(), [1, 6]), &device);
            let wt = Tensor::<3>::from_data(TensorData::new(w.clone(), [1, 3, 3]), &device);
            (six_d_to_matrix(t) * wt).sum()
        };
        let x =
            Tensor::<2>::from_data(TensorData::new(x0.to_vec(), [1, 6]), &device).require_grad();
        let wt = Tensor::<3>::from_data(TensorData::new(w.clone(), [1, 3, 3]), &device);
        let grads = (six_d_to_matrix(x.clone()) * wt).sum().backward();
        let g = x
            .grad(&grads)
            .unwrap()
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap();
        let scalar = |t: Tensor<1>| {
            t.into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap()[0] as f64
        };
        let h = 1e-3f32;
        for i in 0..6 {
            let (mut up, mut down) = (x0, x0);
            up[i] += h;
            down[i] -= h;
            let fd = (scalar(f(&up)) - scalar(f(&down))) / (2.0 * h as f64);
            assert!(
                (fd - g[i] as f64).abs() < 2e-3,
                "d/dx{i}: analytic {} vs numeric {fd}",
                g[i]
            );
        }
    }
}
