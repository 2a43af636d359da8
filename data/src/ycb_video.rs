//! The real YCB-Video dataset's per-frame `-meta.mat` (MATLAB v5, read with `matfile`).
//!
//! Arrays come back column-major (MATLAB order): `poses` is [3, 4, N], so entry (r, c) of pose
//! n is at `r + 3 * (c + 4 * n)`.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use crate::error::{DataError, Result};
use crate::geometry::{Intrinsics, Pose, pose_from_rt};

/// What the pose pipeline needs from a `-meta.mat`.
#[derive(Debug, Clone)]
pub struct YcbVideoMeta {
    /// Class id (1..21) of each object.
    pub class_ids: Vec<u32>,
    /// `T_cad2cam` of each object.
    pub poses: Vec<Pose>,
    /// Row-major `K`.
    pub k: [[f64; 3]; 3],
    /// Depth PNG units per metre.
    pub factor_depth: f64,
}

fn numbers(a: &matfile::Array) -> Vec<f64> {
    use matfile::NumericData::*;
    match a.data() {
        Double { real, .. } => real.clone(),
        Single { real, .. } => real.iter().map(|&v| v as f64).collect(),
        UInt8 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        Int8 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        UInt16 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        Int16 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        UInt32 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        Int32 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        UInt64 { real, .. } => real.iter().map(|&v| v as f64).collect(),
        Int64 { real, .. } => real.iter().map(|&v| v as f64).collect(),
    }
}

impl YcbVideoMeta {
    /// Reads `poses`, `cls_indexes`, `intrinsic_matrix` and `factor_depth`.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
        let mat = matfile::MatFile::parse(bytes.as_slice()).map_err(|e| {
            DataError::format(path, format!("not a readable MATLAB v5 file: {e:?}"))
        })?;
        let get = |name: &str| {
            mat.find_by_name(name).ok_or_else(|| {
                DataError::format(
                    path,
                    format!("has no `{name}` array (expected a YCB-Video -meta.mat)"),
                )
            })
        };
        let cls: Vec<u32> = numbers(get("cls_indexes")?)
            .iter()
            .map(|&v| {
                if v.fract() == 0.0 && (1.0..=f64::from(u16::MAX)).contains(&v) {
                    Ok(v as u32)
                } else {
                    Err(DataError::format(
                        path,
                        format!("`cls_indexes` holds {v}: expected whole class ids 1, 2, ..."),
                    ))
                }
            })
            .collect::<Result<_>>()?;
        let poses_arr = get("poses")?;
        let size = poses_arr.size().clone();
        let n = if size.len() == 2 {
            1
        } else {
            size.get(2).copied().unwrap_or(0)
        };
        if size.len() < 2 || size[0] != 3 || size[1] != 4 || n != cls.len() {
            return Err(DataError::format(
                path,
                format!(
                    "`poses` has size {size:?}: expected [3, 4, N] with N = {} (the length of cls_indexes)",
                    cls.len()
                ),
            ));
        }
        let p = numbers(poses_arr);
        let poses = (0..n)
            .map(|i| {
                let at = |r: usize, c: usize| p[r + 3 * (c + 4 * i)];
                let rot = Matrix3::from_fn(at);
                let t = Vector3::new(at(0, 3), at(1, 3), at(2, 3));
                pose_from_rt(&rot, &t)
                    .map_err(|e| DataError::format(path, format!("pose {i}: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        let km = get("intrinsic_matrix")?;
        if km.size() != &vec![3, 3] {
            return Err(DataError::format(
                path,
                format!(
                    "`intrinsic_matrix` has size {:?}: expected [3, 3]",
                    km.size()
                ),
            ));
        }
        let kv = numbers(km);
        let mut k = [[0.0; 3]; 3];
        for (r, row) in k.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = kv[r + 3 * c];
            }
        }
        let factor_depth = numbers(get("factor_depth")?)
            .first()
            .copied()
            .unwrap_or(0.0);
        crate::format::check_depth_scale_named("`factor_depth`", factor_depth)
            .map_err(|e| DataError::format(path, e.to_string()))?;
        Ok(Self {
            class_ids: cls,
            poses,
            k,
            factor_depth,
        })
    }

    /// The camera of the frame, for images of `width` x `height`.
    pub fn intrinsics(&self, width: u32, height: u32) -> Result<Intrinsics> {
        Intrinsics::from_rows(&self.k, width, height)
    }
}
