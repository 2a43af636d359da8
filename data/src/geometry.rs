//! Camera and rigid-body geometry shared by every stage.
//!
//! Conventions (see `docs/architecture.md`):
//! - metres everywhere;
//! - camera frame is OpenCV's: x right, y down, z forward;
//! - `T_a2b` maps coordinates of frame `a` into frame `b` (`p_b = T_a2b * p_a`);
//! - quaternions are `(w, x, y, z)` at every boundary (files, configs, outputs).

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion,
    Vector3,
};
use serde::{Deserialize, Serialize};

use crate::error::DataError;

/// A rigid transform (rotation + translation), `p_b = T * p_a`.
pub type Pose = Isometry3<f64>;

/// Pinhole camera intrinsics (no distortion), in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

/// Focal lengths accepted, as multiples of the image's longer side (a 640 x 480 image: 32 to
/// 64,000 px; the YCB-Video camera is 1.67, the Cluttered-YCB one 0.91).
pub const FOCAL_RANGE_PER_SIDE: (f64, f64) = (0.05, 100.0);
/// How far outside the image the principal point may lie, as a fraction of the image side.
pub const PRINCIPAL_POINT_MARGIN: f64 = 0.5;

/// Focal length of the Cluttered-YCB camera (fovy 45 degrees at 480 rows), pixels.
pub const CLUTTERED_YCB_FOCAL_PX: f64 = 579.411_228_1;

impl Default for Intrinsics {
    /// The Cluttered-YCB camera: 640x480, fx = fy = 579.41, principal point at the centre.
    fn default() -> Self {
        Self {
            fx: CLUTTERED_YCB_FOCAL_PX,
            fy: CLUTTERED_YCB_FOCAL_PX,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
        }
    }
}

impl Intrinsics {
    /// Checks that the image is not empty, the focal lengths are within
    /// `FOCAL_RANGE_PER_SIDE` times the image's longer side (a 640-pixel image: 32 to 64,000
    /// pixels; anything outside is a wrong unit or a damaged file, and a tiny focal length
    /// back-projects every pixel metres apart) and the principal point within half an image
    /// of the image (`PRINCIPAL_POINT_MARGIN`).
    pub fn validate(&self) -> Result<(), DataError> {
        let side = self.width.max(self.height) as f64;
        let (lo, hi) = (FOCAL_RANGE_PER_SIDE.0 * side, FOCAL_RANGE_PER_SIDE.1 * side);
        let inside = |c: f64, n: u32| {
            let m = PRINCIPAL_POINT_MARGIN * n as f64;
            c.is_finite() && c >= -m && c <= n as f64 + m
        };
        let focal = |f: f64| f.is_finite() && f >= lo && f <= hi;
        let ok = self.width > 0
            && self.height > 0
            && focal(self.fx)
            && focal(self.fy)
            && inside(self.cx, self.width)
            && inside(self.cy, self.height);
        if ok {
            Ok(())
        } else {
            Err(DataError::invalid(format!(
                "camera intrinsics fx = {}, fy = {}, cx = {}, cy = {}, {}x{} px: expected a \
                 non-empty image, fx and fy in {lo:.0}..={hi:.0} px ({} to {} times the longer \
                 side) and the principal point within half an image of the image",
                self.fx,
                self.fy,
                self.cx,
                self.cy,
                self.width,
                self.height,
                FOCAL_RANGE_PER_SIDE.0,
                FOCAL_RANGE_PER_SIDE.1
            )))
        }
    }

    /// The 3x3 matrix `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Row-major `K`, as written to `meta.json`.
    pub fn to_rows(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Builds intrinsics from a row-major `K` and an image size.
    pub fn from_rows(k: &[[f64; 3]; 3], width: u32, height: u32) -> Result<Self, DataError> {
        // A pinhole K: no skew, and the last row (0, 0, 1). A skewed or unnormalised K (a
        // projection matrix scaled by its depth, say) would be read as another camera.
        let tol = 1e-6;
        let zero = |v: f64| v.abs() <= tol * (1.0 + k[0][0].abs());
        if !(zero(k[0][1]) && zero(k[1][0]) && zero(k[2][0]) && zero(k[2][1]))
            || (k[2][2] - 1.0).abs() > tol
        {
            return Err(DataError::invalid(format!(
                "camera matrix K = {k:?}: expected a pinhole [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] \
                 (no skew, last row 0 0 1)"
            )));
        }
        let intr = Self {
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
            width,
            height,
        };
        intr.validate()?;
        Ok(intr)
    }

    /// Projects a camera-frame point to continuous pixel coordinates `(u, v)` (u = column).
    /// Returns `None` for points at or behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        if p.z <= 0.0 {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Back-projects pixel `(u, v)` (continuous; pixel centres are at integers) at depth `z`.
    /// `x = z (u - cx) / fx`, `y = z (v - cy) / fy`.
    pub fn backproject(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::new(z * (u - self.cx) / self.fx, z * (v - self.cy) / self.fy, z)
    }

    /// Vertical field of view in radians.
    pub fn fovy(&self) -> f64 {
        2.0 * (0.5 * self.height as f64 / self.fy).atan()
    }
}

/// An organised point cloud: one camera-frame point per pixel, `None` where depth is invalid.
#[derive(Debug, Clone)]
pub struct OrganizedCloud {
    /// Width, points.
    pub width: u32,
    /// Height, points.
    pub height: u32,
    /// Row-major, `height * width` entries.
    pub points: Vec<Option<Point3<f32>>>,
}

impl OrganizedCloud {
    /// Back-projects a depth image (metres, row-major, 0 or non-finite = no return).
    pub fn from_depth(depth: &[f32], intr: &Intrinsics) -> Result<Self, DataError> {
        let n = intr.width as usize * intr.height as usize;
        if depth.len() != n {
            return Err(DataError::invalid(format!(
                "depth has {} pixels but the camera is {}x{} ({} pixels)",
                depth.len(),
                intr.width,
                intr.height,
                n
            )));
        }
        let w = intr.width as usize;
        let points = depth
            .iter()
            .enumerate()
            .map(|(i, &z)| {
                if z.is_finite() && z > 0.0 {
                    let (u, v) = ((i % w) as f64, (i / w) as f64);
                    Some(intr.backproject(u, v, z as f64).cast::<f32>())
                } else {
                    None
                }
            })
            .collect();
        Ok(Self {
            width: intr.width,
            height: intr.height,
            points,
        })
    }

    /// The point at column `u`, row `v`.
    pub fn get(&self, u: u32, v: u32) -> Option<Point3<f32>> {
        self.points[(v * self.width + u) as usize]
    }
}

/// Converts a quaternion given as `(w, x, y, z)` into a unit quaternion.
/// Fails for non-finite or (near) zero quaternions.
pub fn quat_from_wxyz(q: [f64; 4]) -> Result<UnitQuaternion<f64>, DataError> {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !norm.is_finite() || norm < 1e-12 {
        return Err(DataError::invalid(format!(
            "quaternion (w, x, y, z) = {q:?}: expected finite and non-zero"
        )));
    }
    Ok(UnitQuaternion::from_quaternion(Quaternion::new(
        q[0], q[1], q[2], q[3],
    )))
}

/// The `(w, x, y, z)` components of a unit quaternion, with `w >= 0`.
pub fn quat_to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.quaternion().coords; // nalgebra stores (i, j, k, w)
    let s = if c.w < 0.0 { -1.0 } else { 1.0 };
    [s * c.w, s * c.x, s * c.y, s * c.z]
}

/// A 4x4 row-major matrix of a pose, as written to files.
pub fn pose_to_rows(pose: &Pose) -> [[f64; 4]; 4] {
    let m = pose.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    rows
}

/// Tolerance on `R^T R = I` and `det R = 1` when reading a rigid transform from a file.
pub const RIGID_TOLERANCE: f64 = 1e-4;

/// Reads a 4x4 row-major homogeneous matrix as a rigid transform.
/// Fails when it is not rigid (orthonormal rotation with det +1, last row 0 0 0 1) or not finite.
pub fn pose_from_rows(rows: &[[f64; 4]; 4]) -> Result<Pose, DataError> {
    let m = Matrix4::from_fn(|r, c| rows[r][c]);
    pose_from_matrix(&m)
}

/// Reads a homogeneous matrix as a rigid transform; see [`pose_from_rows`].
pub fn pose_from_matrix(m: &Matrix4<f64>) -> Result<Pose, DataError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(DataError::invalid(
            "pose matrix has non-finite entries".to_string(),
        ));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    let last_ok = m[(3, 0)].abs() < RIGID_TOLERANCE
        && m[(3, 1)].abs() < RIGID_TOLERANCE
        && m[(3, 2)].abs() < RIGID_TOLERANCE
        && (m[(3, 3)] - 1.0).abs() < RIGID_TOLERANCE;
    pose_from_rt(&r, &t).and_then(|p| {
        if last_ok {
            Ok(p)
        } else {
            Err(DataError::invalid(format!(
                "pose matrix last row {} {} {} {}: expected 0 0 0 1",
                m[(3, 0)],
                m[(3, 1)],
                m[(3, 2)],
                m[(3, 3)]
            )))
        }
    })
}

/// Builds a pose from a rotation matrix and translation, checking the rotation is orthonormal.
pub fn pose_from_rt(r: &Matrix3<f64>, t: &Vector3<f64>) -> Result<Pose, DataError> {
    let orth = (r.transpose() * r - Matrix3::identity()).abs().max();
    let det = r.determinant();
    if !(orth < RIGID_TOLERANCE && (det - 1.0).abs() < RIGID_TOLERANCE) {
        return Err(DataError::invalid(format!(
            "rotation is not a rigid rotation (|R^T R - I| = {orth:.2e}, det = {det:.6}); expected an orthonormal matrix with det +1"
        )));
    }
    let rot = Rotation3::from_matrix_unchecked(*r);
    // Within the tolerance `r` may be off orthonormal (YCB-Video's poses are single precision):
    // the quaternion of such a matrix is not of unit length, so it is normalised here.
    let q = UnitQuaternion::from_rotation_matrix(&rot).into_inner();
    Ok(Isometry3::from_parts(
        Translation3::from(*t),
        UnitQuaternion::new_normalize(q),
    ))
}

/// Camera-to-world pose of a camera at `eye` looking at `target`, with the image's "up" direction
/// (the camera's -y axis) as close as possible to `up`. OpenCV frame: z toward the target,
/// y down in the image.
pub fn look_at(
    eye: &Point3<f64>,
    target: &Point3<f64>,
    up: &Vector3<f64>,
) -> Result<Pose, DataError> {
    let z = target - eye;
    if z.norm() < 1e-9 {
        return Err(DataError::invalid(
            "look-at: eye and target coincide".to_string(),
        ));
    }
    let z = z.normalize();
    // Camera y points down in the image, i.e. opposite to `up` projected on the image plane.
    let mut x = z.cross(up);
    if x.norm() < 1e-9 {
        // Looking along `up`: any perpendicular will do; pick one deterministically.
        let alt = if z.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        x = z.cross(&alt);
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Matrix3::from_columns(&[x, y, z]);
    pose_from_rt(&r, &eye.coords)
}

/// Serde helper: a [`Pose`] as a 4x4 row-major matrix, checked to be rigid when read.
pub mod pose_rows {
    use super::*;

    /// Writes the 4x4 rows.
    pub fn serialize<S: serde::Serializer>(
        pose: &Pose,
        s: S,
    ) -> std::result::Result<S::Ok, S::Error> {
        pose_to_rows(pose).serialize(s)
    }

    /// Reads 4x4 rows, refused unless they are a rigid transform.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(
        d: D,
    ) -> std::result::Result<Pose, D::Error> {
        let rows = <[[f64; 4]; 4]>::deserialize(d)?;
        pose_from_rows(&rows).map_err(serde::de::Error::custom)
    }
}

/// [`pose_rows`] for an optional pose (absent = `None`).
pub mod optional_pose_rows {
    use super::*;

    /// Writes the 4x4 rows, or `null`.
    pub fn serialize<S: serde::Serializer>(
        pose: &Option<Pose>,
        s: S,
    ) -> std::result::Result<S::Ok, S::Error> {
        match pose {
            Some(p) => pose_rows::serialize(p, s),
            None => s.serialize_none(),
        }
    }

    /// Reads 4x4 rows (checked as [`super::pose_rows`]) or `null`.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(
        d: D,
    ) -> std::result::Result<Option<Pose>, D::Error> {
        match Option::<[[f64; 4]; 4]>::deserialize(d)? {
            Some(rows) => pose_from_rows(&rows)
                .map(Some)
                .map_err(serde::de::Error::custom),
            None => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_bottom_row_is_printed_as_numbers() {
        let mut rows = [[0.0; 4]; 4];
        for (k, row) in rows.iter_mut().enumerate() {
            row[k] = 1.0;
        }
        rows[3][2] = 0.5;
        let e = pose_from_rows(&rows).unwrap_err().to_string();
        assert!(e.contains("last row 0 0 0.5 1: expected 0 0 0 1"), "{e}");
    }

    #[test]
    fn project_backproject_roundtrip() {
        let k = Intrinsics::default();
        let p = k.backproject(100.25, 300.5, 0.8);
        let (u, v) = k.project(&p).unwrap();
        assert!((u - 100.25).abs() < 1e-9 && (v - 300.5).abs() < 1e-9);
        assert!((k.fovy().to_degrees() - 45.0).abs() < 1e-3);
    }

    #[test]
    fn quaternion_order_is_wxyz() {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let wxyz = quat_to_wxyz(&q);
        assert!((wxyz[0] - (0.5f64).sqrt()).abs() < 1e-12);
        assert!((wxyz[3] - (0.5f64).sqrt()).abs() < 1e-12);
        let back = quat_from_wxyz(wxyz).unwrap();
        assert!(back.angle_to(&q) < 1e-12);
        assert!(quat_from_wxyz([0.0; 4]).is_err());
    }

    #[test]
    fn look_at_points_z_at_target_and_y_down() {
        let eye = Point3::new(0.0, -1.0, 1.0);
        let pose = look_at(&eye, &Point3::origin(), &Vector3::z()).unwrap();
        // The target lies on the optical axis.
        let t_cam = pose.inverse() * Point3::origin();
        assert!(t_cam.x.abs() < 1e-9 && t_cam.y.abs() < 1e-9 && t_cam.z > 0.0);
        // A point above the target (world +z) appears above the centre (image y < 0).
        let above = pose.inverse() * Point3::new(0.0, 0.0, 0.1);
        assert!(above.y < 0.0);
        // Straight down also works.
        let down = look_at(
            &Point3::new(0.0, 0.0, 1.0),
            &Point3::origin(),
            &Vector3::z(),
        )
        .unwrap();
        assert!((down.inverse() * Point3::origin()).z > 0.99);
    }

    #[test]
    fn non_rigid_matrix_is_rejected() {
        let mut rows = pose_to_rows(&Pose::identity());
        rows[0][0] = 2.0;
        assert!(pose_from_rows(&rows).is_err());
        let p = Pose::from_parts(
            Translation3::new(0.1, 0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        );
        let q = pose_from_rows(&pose_to_rows(&p)).unwrap();
        assert!((q.translation.vector - p.translation.vector).norm() < 1e-12);
    }

    #[test]
    fn organised_cloud_skips_invalid_depth() {
        let k = Intrinsics {
            width: 4,
            height: 2,
            ..Intrinsics::default()
        };
        let mut depth = vec![1.0f32; 8];
        depth[3] = 0.0;
        depth[5] = f32::NAN;
        let cloud = OrganizedCloud::from_depth(&depth, &k).unwrap();
        assert!(cloud.get(3, 0).is_none() && cloud.get(1, 1).is_none());
        assert_eq!(cloud.get(0, 0).unwrap().z, 1.0);
        assert!(OrganizedCloud::from_depth(&depth[..7], &k).is_err());
    }
}
