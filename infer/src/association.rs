//! Instance association (notes §6.3): the map's instances are rendered into the current view,
//! each detected mask is matched to the rendered instance of its class with the largest IoU,
//! and a new instance is made when IoU < 0.4 and coverage < 0.9. Suspicious masks (mostly in
//! the image border, or small) are kept out of the map, and mask boundaries are not integrated.

use std::collections::HashMap;

use morefusion_data::geometry::{Intrinsics, OrganizedCloud, Pose};
use nalgebra::Point3;

use crate::fusion::MultiInstanceMap;

/// IoU below which (with coverage below [`NEW_COVERAGE`]) a detection starts a new instance.
pub const NEW_IOU: f64 = 0.4;
/// Share of a detection covered by a map instance's rendered mask at or above which it is that
/// instance, whatever the IoU.
pub const NEW_COVERAGE: f64 = 0.9;
/// Smallest usable mask, pixels, and bounding box (area, side), pixels. The authors use 1600,
/// 6400 and 60 for their robot camera about 0.5 m from the objects; Cluttered-YCB views are
/// 1 m away (a quarter of the area), so the defaults here are a quarter of theirs.
pub const MIN_MASK_PIXELS: usize = 400;
/// Smallest usable bounding-box area, pixels (the authors: 6400).
pub const MIN_BBOX_AREA: u32 = 1600;
/// Smallest usable bounding-box side, pixels (the authors: 60).
pub const MIN_BBOX_SIDE: u32 = 30;
/// Width of the image border band of the suspicious-mask test, as a fraction of the image.
pub const BORDER_FRACTION: f64 = 0.1;
/// Half-width of the band around mask boundaries that is not integrated, pixels.
pub const BOUNDARY_PIXELS: i64 = 2;
/// A detection whose points' centroid is this many voxels of its class from an instance's
/// centre joins that instance even when the rendered masks barely overlap.
pub const NEAR_VOXELS: f64 = 8.0;
/// Label of pixels that are neither integrated nor used for free space.
pub const UNCERTAIN: u32 = u32::MAX;

/// A detected instance mask of one frame.
#[derive(Debug, Clone)]
pub struct Detection {
    /// Pixel indices (`v * width + u`).
    pub pixels: Vec<u32>,
    /// Class of the detection (YCB-Video id).
    pub class_id: u32,
}

/// Detections from a label image: one per label value > 0, its class from `class_of`.
pub fn detections_from_labels(
    label: &[u16],
    class_of: impl Fn(u16) -> Option<u32>,
) -> Vec<(u16, Detection)> {
    let mut by: std::collections::BTreeMap<u16, Vec<u32>> = Default::default();
    for (i, &l) in label.iter().enumerate() {
        if l > 0 {
            by.entry(l).or_default().push(i as u32);
        }
    }
    by.into_iter()
        .filter_map(|(l, pixels)| class_of(l).map(|class_id| (l, Detection { pixels, class_id })))
        .collect()
}

/// A map voxel is rendered at a pixel only up to this factor of the pixel's measured depth: the
/// authors' node ray-casts each object to 1.1 x the measured depth (notes §6.3), so an object
/// hidden behind a nearer measured surface is not in the view's rendered masks and counts for
/// neither IoU nor coverage there.
pub const OCCLUSION_DEPTH_FACTOR: f64 = 1.1;

/// Renders the map's instances into the view: per pixel the nearest instance id (0 = none).
/// Each occupied voxel is splatted as a square of its projected size with a z-buffer. With
/// `measured` (the view's organized cloud), a voxel is not drawn where it lies beyond
/// [`OCCLUSION_DEPTH_FACTOR`] x the measured depth; pixels without depth do not cut (the
/// authors cap them at z = 1 m, a range of their 0.5 m robot camera, not of these views).
pub fn render_instances(
    map: &MultiInstanceMap,
    intr: &Intrinsics,
    cam_to_world: &Pose,
    measured: Option<&OrganizedCloud>,
) -> Vec<u32> {
    let (w, h) = (intr.width as i64, intr.height as i64);
    let mut depth = vec![f64::INFINITY; (w * h) as usize];
    let mut label = vec![0u32; (w * h) as usize];
    let world_to_cam = cam_to_world.inverse();
    for inst in &map.instances {
        let r = inst.map.resolution;
        for c in inst.map.occupied_centres(0.5) {
            let p = world_to_cam * c;
            if p.z <= 0.01 {
                continue;
            }
            let Some((u, v)) = intr.project(&p) else {
                continue;
            };
            let half = (0.5 * r * intr.fx / p.z).ceil() as i64;
            let (u, v) = (u.floor() as i64, v.floor() as i64);
            for y in (v - half).max(0)..=(v + half).min(h - 1) {
                for x in (u - half).max(0)..=(u + half).min(w - 1) {
                    let i = (y * w + x) as usize;
                    let hidden = measured
                        .and_then(|m| m.points.get(i).copied().flatten())
                        .is_some_and(|q| p.z > OCCLUSION_DEPTH_FACTOR * q.z as f64);
                    if !hidden && p.z < depth[i] {
                        depth[i] = p.z;
                        label[i] = inst.id;
                    }
                }
            }
        }
    }
    label
}

/// Whether a mask is too unreliable to initialise or update an instance.
pub fn suspicious(pixels: &[u32], width: u32, height: u32) -> bool {
    if pixels.len() < MIN_MASK_PIXELS {
        return true;
    }
    let (mut u0, mut v0, mut u1, mut v1) = (u32::MAX, u32::MAX, 0, 0);
    let (bw, bh) = (
        (width as f64 * BORDER_FRACTION) as u32,
        (height as f64 * BORDER_FRACTION) as u32,
    );
    let (mut border, mut centre) = (0usize, 0usize);
    for &i in pixels {
        let (u, v) = (i % width, i / width);
        u0 = u0.min(u);
        v0 = v0.min(v);
        u1 = u1.max(u);
        v1 = v1.max(v);
        if u < bw || v < bh || u >= width - bw || v >= height - bh {
            border += 1;
        } else {
            centre += 1;
        }
    }
    let (bw_, bh_) = (u1 - u0 + 1, v1 - v0 + 1);
    border > centre || bw_ * bh_ < MIN_BBOX_AREA || bw_ < MIN_BBOX_SIDE || bh_ < MIN_BBOX_SIDE
}

/// The association of one frame's detections.
#[derive(Debug, Clone)]
pub struct Association {
    /// Map instance id per detection (`None` = suspicious, not used).
    pub ids: Vec<Option<u32>>,
    /// Which detections created a new instance.
    pub created: Vec<bool>,
    /// Per pixel: map instance id, 0 background, [`UNCERTAIN`].
    pub labels: Vec<u32>,
}

/// Associates `detections` with the map (creating instances as needed); `pitch_of` gives the
/// map resolution of a class.
pub fn associate(
    map: &mut MultiInstanceMap,
    detections: &[Detection],
    cloud: &OrganizedCloud,
    intr: &Intrinsics,
    cam_to_world: &Pose,
    pitch_of: impl Fn(u32) -> Option<f64>,
) -> Association {
    let (w, h) = (intr.width, intr.height);
    let rendered = render_instances(map, intr, cam_to_world, Some(cloud));
    let mut rendered_count: HashMap<u32, usize> = Default::default();
    for &l in &rendered {
        if l > 0 {
            *rendered_count.entry(l).or_default() += 1;
        }
    }
    let mut labels = vec![0u32; (w * h) as usize];
    let mut ids = Vec::with_capacity(detections.len());
    let mut created = Vec::with_capacity(detections.len());
    for d in detections {
        let (id, new) = match pitch_of(d.class_id) {
            Some(pitch) if !suspicious(&d.pixels, w, h) => {
                match best_overlap(map, d, &rendered, &rendered_count) {
                    Some((id, iou, coverage)) if !(iou < NEW_IOU && coverage < NEW_COVERAGE) => {
                        (Some(id), false)
                    }
                    _ => near_or_new(map, d, cloud, w, cam_to_world, pitch),
                }
            }
            _ => (None, false),
        };
        let value = id.unwrap_or(UNCERTAIN);
        for &i in &d.pixels {
            labels[i as usize] = value;
        }
        ids.push(id);
        created.push(new);
    }
    mark_boundaries(&mut labels, w, h);
    Association {
        ids,
        created,
        labels,
    }
}

/// The rendered instance of the detection's class that it overlaps most by IoU: its id, the
/// IoU and the share of its rendered pixels the detection covers.
fn best_overlap(
    map: &MultiInstanceMap,
    d: &Detection,
    rendered: &[u32],
    rendered_count: &HashMap<u32, usize>,
) -> Option<(u32, f64, f64)> {
    let mut overlap: HashMap<u32, usize> = Default::default();
    for &i in &d.pixels {
        let l = rendered[i as usize];
        if l > 0 && map.get(l).is_some_and(|m| m.class_id == d.class_id) {
            *overlap.entry(l).or_default() += 1;
        }
    }
    overlap
        .iter()
        .map(|(&id, &inter)| {
            let r = rendered_count[&id];
            let iou = inter as f64 / (d.pixels.len() + r - inter) as f64;
            let coverage = inter as f64 / r as f64;
            (id, iou, coverage)
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// A detection that overlaps no instance enough: the instance of its class whose centre is
/// near the detection's centroid (a view from another side renders little of a partly seen
/// instance), else a new instance there. Returns the id and whether it is new; `None` for a
/// detection without valid points.
fn near_or_new(
    map: &mut MultiInstanceMap,
    d: &Detection,
    cloud: &OrganizedCloud,
    w: u32,
    cam_to_world: &Pose,
    pitch: f64,
) -> (Option<u32>, bool) {
    let pts: Vec<Point3<f64>> = d
        .pixels
        .iter()
        .filter_map(|&i| cloud.get(i % w, i / w))
        .map(|p| cam_to_world * p.cast::<f64>())
        .collect();
    if pts.is_empty() {
        return (None, false);
    }
    let c = Point3::from(
        pts.iter()
            .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
            / pts.len() as f64,
    );
    // Within a quarter of the grid (8 voxels).
    let near = map
        .instances
        .iter()
        .filter(|i| i.class_id == d.class_id)
        .map(|i| (i.id, (i.centre - c).norm()))
        .filter(|&(_, dist)| dist < NEAR_VOXELS * pitch)
        .min_by(|a, b| a.1.total_cmp(&b.1));
    match near {
        Some((id, _)) => (Some(id), false),
        None => (Some(map.add_instance(d.class_id, pitch, c)), true),
    }
}

/// Marks the pixels within [`BOUNDARY_PIXELS`] of another label [`UNCERTAIN`]: mask
/// boundaries are not integrated (depth edges mix surfaces).
fn mark_boundaries(labels: &mut [u32], w: u32, h: u32) {
    let src = labels.to_vec();
    let (wi, hi) = (w as i64, h as i64);
    for y in 0..hi {
        for x in 0..wi {
            let l = src[(y * wi + x) as usize];
            if l == 0 || l == UNCERTAIN {
                continue;
            }
            let edge = (-BOUNDARY_PIXELS..=BOUNDARY_PIXELS).any(|dy| {
                (-BOUNDARY_PIXELS..=BOUNDARY_PIXELS).any(|dx| {
                    let (nx, ny) = (x + dx, y + dy);
                    nx >= 0 && ny >= 0 && nx < wi && ny < hi && src[(ny * wi + nx) as usize] != l
                })
            });
            if edge {
                labels[(y * wi + x) as usize] = UNCERTAIN;
            }
        }
    }
}
