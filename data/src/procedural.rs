//! The embedded default object set: 21 procedural objects with the YCB-Video class ids, names
//! and real bounding-box dimensions (metres, axes as in the YCB-Video model frame), built from
//! closed primitives (boxes, surfaces of revolution, prisms, tubes), with procedural textures
//! that make every non-symmetric class visibly asymmetric. Needs no file.

use std::f32::consts::PI;
use std::sync::Arc;

use nalgebra::{Point3, Vector3};

use crate::mesh::{Mesh, Texture};
use crate::models::{ModelSet, ModelSource, ObjectModel, ycb_video_classes};
use crate::primitives::{
    UvRect, cuboid, cup, prism, rounded_rect, solid_of_revolution, transformed, tube,
};

/// Side of the square procedural textures, pixels.
const TEXTURE_SIZE: u32 = 256;
/// Angular segments of surfaces of revolution.
const SEGMENTS: usize = 48;
/// Main body texture region (lower 3/4) and accent region (top 1/4).
const BODY: UvRect = [0.0, 1.0, 0.0, 0.75];
const ACCENT: UvRect = [0.0, 1.0, 0.75, 1.0];

/// A closed part of an object and its convex collision pieces.
struct Part {
    mesh: Mesh,
    collision: Vec<Vec<Point3<f32>>>,
}

impl Part {
    /// A convex part: its own vertices are its one collision piece.
    fn convex(mesh: Mesh) -> Self {
        let piece = mesh.positions.clone();
        Self {
            mesh,
            collision: vec![piece],
        }
    }

    fn moved(self, offset: Vector3<f32>) -> Self {
        Self {
            mesh: transformed(self.mesh, |p| p + offset),
            collision: self
                .collision
                .into_iter()
                .map(|c| c.into_iter().map(|p| p + offset).collect())
                .collect(),
        }
    }

    fn mapped(self, f: impl Fn(Point3<f32>) -> Point3<f32> + Copy) -> Self {
        Self {
            mesh: transformed(self.mesh, f),
            collision: self
                .collision
                .into_iter()
                .map(|c| c.into_iter().map(f).collect())
                .collect(),
        }
    }
}

fn ring(r: f32, z: f32, n: usize) -> impl Iterator<Item = Point3<f32>> {
    (0..n).map(move |s| {
        let th = 2.0 * PI * s as f32 / n as f32;
        Point3::new(r * th.cos(), r * th.sin(), z)
    })
}

/// Solid of revolution about z, pieces = frusta between consecutive profile points.
fn revolution(profile: &[(f32, f32)], uv: UvRect) -> Part {
    let mesh = solid_of_revolution(profile, SEGMENTS, uv);
    let collision = profile
        .windows(2)
        .map(|w| {
            ring(w[0].0.max(1e-4), w[0].1, 16)
                .chain(ring(w[1].0.max(1e-4), w[1].1, 16))
                .collect()
        })
        .collect();
    Part { mesh, collision }
}

/// Cylinder about z.
fn cylinder(r: f32, h: f32, uv: UvRect) -> Part {
    revolution(&[(r, -h / 2.0), (r, h / 2.0)], uv)
}

/// Open cup about z; pieces = 8 wall wedges per profile band plus the bottom disc.
fn cup_part(outer: &[(f32, f32)], wall: f32, bottom: f32, uv: UvRect) -> Part {
    let mesh = cup(outer, wall, bottom, SEGMENTS, uv);
    let wedges = 8;
    let mut collision = Vec::new();
    for w in outer.windows(2) {
        for k in 0..wedges {
            let mut piece = Vec::new();
            for s in 0..=2 {
                let th = 2.0 * PI * (k as f32 + s as f32 / 2.0) / wedges as f32;
                let (c, sn) = (th.cos(), th.sin());
                for &(r, z) in w {
                    for rr in [r, (r - wall).max(0.0)] {
                        piece.push(Point3::new(rr * c, rr * sn, z.max(outer[0].1 + bottom)));
                    }
                    piece.push(Point3::new(r * c, r * sn, z));
                }
            }
            collision.push(piece);
        }
    }
    let (r0, z0) = outer[0];
    collision.push(ring(r0, z0, 16).chain(ring(r0, z0 + bottom, 16)).collect());
    Part { mesh, collision }
}

/// Tube along a path; pieces = consecutive chunks of the path.
fn tube_part(path: &[Point3<f32>], radii: &[f32], uv: UvRect) -> Part {
    let mesh = tube(path, radii, 24, uv);
    let mut collision = Vec::new();
    let chunk = 3;
    let mut i = 0;
    while i + 1 < path.len() {
        let j = (i + chunk).min(path.len() - 1);
        let mut piece = Vec::new();
        for k in i..=j {
            let r = radii[k];
            for d in [
                Vector3::x(),
                -Vector3::x(),
                Vector3::y(),
                -Vector3::y(),
                Vector3::z(),
                -Vector3::z(),
            ] {
                piece.push(path[k] + d * r);
            }
        }
        collision.push(piece);
        i = j;
    }
    Part { mesh, collision }
}

fn boxed(ex: f32, ey: f32, ez: f32, uv: UvRect) -> Part {
    Part::convex(cuboid(Vector3::new(ex, ey, ez), uv))
}

fn v(x: f32, y: f32, z: f32) -> Vector3<f32> {
    Vector3::new(x, y, z)
}

/// Colour scheme of a class: body, accent, and whether to draw the asymmetric logo.
struct Look {
    body: [u8; 3],
    accent: [u8; 3],
    logo: bool,
}

/// A procedural texture: banded body colour, "text" lines, an off-centre logo (a bright disc
/// and arrow in one corner of the atlas, so only one side of the object carries it), and the
/// accent region on top.
fn make_texture(class_id: u32, look: &Look) -> Texture {
    let n = TEXTURE_SIZE as usize;
    let mut data = vec![0u8; n * n * 3];
    // Cheap deterministic hash noise.
    let hash = |x: usize, y: usize| -> f32 {
        let mut h = (x as u32).wrapping_mul(374_761_393)
            ^ (y as u32).wrapping_mul(668_265_263)
            ^ class_id.wrapping_mul(2_246_822_519);
        h = (h ^ (h >> 13)).wrapping_mul(1_274_126_177);
        (h & 0xffff) as f32 / 65535.0
    };
    for y in 0..n {
        // Row 0 is the top of the image = v 1 (accent region is v > 0.75, the top quarter).
        let vv = 1.0 - (y as f32 + 0.5) / n as f32;
        for x in 0..n {
            let uu = (x as f32 + 0.5) / n as f32;
            let mut c = if vv > 0.75 {
                look.accent.map(|c| c as f32)
            } else {
                look.body.map(|c| c as f32)
            };
            if vv <= 0.75 {
                // Shade per sixth (box faces) so faces differ.
                let face = ((vv / 0.75) * 6.0).floor().min(5.0);
                let shade = 0.78 + 0.05 * face;
                // Horizontal "text" lines on the right half.
                let line = uu > 0.55
                    && uu < 0.92
                    && ((vv * 60.0) as i32 % 3 == 0)
                    && hash(x / 6, y / 3) > 0.35;
                for ch in &mut c {
                    *ch *= shade;
                    if line {
                        *ch *= 0.35;
                    }
                }
                if look.logo {
                    // Logo: a white disc with a dark arrow, off-centre in u and v.
                    let (du, dv) = (uu - 0.22, vv - 0.45);
                    let d2 = du * du + (dv * 1.3) * (dv * 1.3);
                    if d2 < 0.012 {
                        c = [245.0, 245.0, 235.0];
                        if du > -0.06
                            && du < 0.06
                            && dv.abs() < 0.025 + (0.06 - du) * 0.4
                            && du > dv.abs() - 0.06
                        {
                            c = [30.0, 30.0, 40.0];
                        }
                    }
                    // A dark stripe near one end of the v range.
                    if (0.08..0.13).contains(&vv) && uu < 0.5 {
                        c = c.map(|ch| ch * 0.3);
                    }
                }
            }
            let noise = 0.92 + 0.08 * hash(x, y);
            for (k, ch) in c.iter().enumerate() {
                data[(y * n + x) * 3 + k] = (ch * noise).clamp(0.0, 255.0) as u8;
            }
        }
    }
    Texture {
        width: TEXTURE_SIZE,
        height: TEXTURE_SIZE,
        data,
    }
}

fn look(body: [u8; 3], accent: [u8; 3], logo: bool) -> Look {
    Look { body, accent, logo }
}

/// The parts and look of class `id` (1..=21), before centring.
fn build(id: u32) -> (Vec<Part>, Look) {
    match id {
        1 => master_chef_can(),
        2 => (
            vec![boxed(0.0718, 0.164, 0.2134, BODY)],
            look([200, 40, 35], [240, 220, 90], true),
        ),
        3 => (
            vec![boxed(0.0495, 0.0942, 0.176, BODY)],
            look([235, 225, 80], [250, 250, 250], true),
        ),
        4 => tomato_soup_can(),
        5 => mustard_bottle(),
        6 => (
            vec![cylinder(0.0428, 0.0335, BODY)],
            look([60, 110, 190], [200, 200, 205], true),
        ),
        7 => (
            vec![boxed(0.1379, 0.1288, 0.0389, BODY)],
            look([120, 70, 40], [230, 200, 160], true),
        ),
        8 => (
            vec![boxed(0.0894, 0.1011, 0.0301, BODY)],
            look([210, 40, 60], [250, 240, 240], true),
        ),
        9 => potted_meat_can(),
        10 => banana(),
        11 => pitcher_base(),
        12 => bleach_cleanser(),
        13 => bowl(),
        14 => mug(),
        15 => power_drill(),
        16 => (
            vec![boxed(0.1039, 0.1035, 0.206, BODY)],
            look([200, 160, 100], [180, 140, 90], false),
        ),
        17 => scissors(),
        18 => large_marker(),
        19 => clamp(0.12, 0.1711, 0.0392),
        20 => clamp(0.21, 0.1643, 0.0363),
        21 => (
            vec![boxed(0.0526, 0.0779, 0.0512, BODY)],
            look([230, 150, 40], [230, 150, 40], false),
        ),
        _ => unreachable!("procedural classes are 1..=21"),
    }
}

/// Class 1, `002_master_chef_can`: its parts and look.
fn master_chef_can() -> (Vec<Part>, Look) {
    let h = 0.1402 / 2.0;
    let p = revolution(
        &[
            (0.049, -h),
            (0.0512, -h + 0.004),
            (0.0512, h - 0.004),
            (0.049, h),
        ],
        BODY,
    );
    (vec![p], look([40, 80, 170], [190, 190, 200], true))
}

/// Class 4, `005_tomato_soup_can`: its parts and look.
fn tomato_soup_can() -> (Vec<Part>, Look) {
    let h = 0.1019 / 2.0;
    let p = revolution(
        &[
            (0.032, -h),
            (0.03395, -h + 0.003),
            (0.03395, h - 0.003),
            (0.032, h),
        ],
        BODY,
    );
    (vec![p], look([200, 30, 30], [230, 230, 230], true))
}

/// Class 5, `006_mustard_bottle`: its parts and look.
fn mustard_bottle() -> (Vec<Part>, Look) {
    let h = 0.1913 / 2.0;
    let prof = [
        (0.040, -h),
        (0.0486, -h + 0.012),
        (0.0486, 0.03),
        (0.035, 0.06),
        (0.016, 0.066),
        (0.016, 0.08),
        (0.007, h),
    ];
    let sy = 0.0666 / 0.0972;
    let p = revolution(&prof, BODY).mapped(move |p| Point3::new(p.x, p.y * sy, p.z));
    (vec![p], look([240, 200, 20], [200, 40, 30], true))
}

/// Class 9, `010_potted_meat_can`: its parts and look.
fn potted_meat_can() -> (Vec<Part>, Look) {
    let poly = rounded_rect(0.1021, 0.0601, 0.012, 4);
    let p = Part::convex(prism(&poly, -0.04175, 0.04175, BODY));
    (vec![p], look([40, 70, 160], [220, 190, 60], true))
}

/// Class 10, `011_banana`: its parts and look.
fn banana() -> (Vec<Part>, Look) {
    let n = 13;
    let path: Vec<Point3<f32>> = (0..n)
        .map(|i| {
            let t = -1.0 + 2.0 * i as f32 / (n - 1) as f32;
            Point3::new(0.07 * (1.0 - t * t), 0.08 * t, 0.0)
        })
        .collect();
    let radii: Vec<f32> = (0..n)
        .map(|i| {
            let t = -1.0 + 2.0 * i as f32 / (n - 1) as f32;
            (0.0183 * (1.0 - 0.7 * t.powi(4))).max(0.005)
        })
        .collect();
    (
        vec![tube_part(&path, &radii, BODY)],
        look([230, 200, 50], [90, 70, 30], true),
    )
}

/// Class 11, `019_pitcher_base`: its parts and look.
fn pitcher_base() -> (Vec<Part>, Look) {
    let h = 0.2424 / 2.0;
    let body = cup_part(
        &[
            (0.05, -h),
            (0.060, -h + 0.05),
            (0.060, h - 0.05),
            (0.055, h),
        ],
        0.004,
        0.006,
        BODY,
    );
    let handle = handle_path(0.057, 0.032, 0.07, 0.012);
    (
        vec![body, tube_part(&handle, &[0.008; 13], ACCENT)],
        look([70, 130, 200], [50, 90, 160], true),
    )
}

/// Class 12, `021_bleach_cleanser`: its parts and look.
fn bleach_cleanser() -> (Vec<Part>, Look) {
    let h = 0.2506 / 2.0;
    let prof = [
        (0.045, -h),
        (0.0512, -h + 0.01),
        (0.0512, 0.05),
        (0.040, 0.08),
        (0.018, 0.095),
        (0.018, h),
    ];
    let sy = 0.0677 / 0.1024;
    let p = revolution(&prof, BODY).mapped(move |p| Point3::new(p.x, p.y * sy, p.z));
    (vec![p], look([235, 235, 240], [40, 90, 200], true))
}

/// Class 13, `024_bowl`: its parts and look.
fn bowl() -> (Vec<Part>, Look) {
    let h = 0.055 / 2.0;
    let p = cup_part(
        &[
            (0.04, -h),
            (0.065, -h + 0.01),
            (0.078, h - 0.01),
            (0.0807, h),
        ],
        0.004,
        0.004,
        BODY,
    );
    (vec![p], look([200, 50, 40], [200, 50, 40], false))
}

/// Class 14, `025_mug`: its parts and look.
fn mug() -> (Vec<Part>, Look) {
    let (r, h) = (0.0931 / 2.0, 0.0813 / 2.0);
    let body = cup_part(
        &[(r - 0.002, -h), (r, -h + 0.004), (r, h)],
        0.004,
        0.006,
        BODY,
    );
    let handle = handle_path(r - 0.002, 0.022, 0.0195, 0.0);
    (
        vec![body, tube_part(&handle, &[0.0045; 13], BODY)],
        look([190, 40, 40], [230, 230, 230], true),
    )
}

/// Class 15, `035_power_drill`: its parts and look.
fn power_drill() -> (Vec<Part>, Look) {
    let body = tube_part(
        &[Point3::new(-0.09, 0.06, 0.0), Point3::new(0.05, 0.06, 0.0)],
        &[0.028, 0.028],
        BODY,
    );
    let chuck = tube_part(
        &[Point3::new(0.05, 0.06, 0.0), Point3::new(0.092, 0.06, 0.0)],
        &[0.013, 0.009],
        ACCENT,
    );
    let handle = boxed(0.04, 0.11, 0.04, BODY).moved(v(-0.045, -0.005, 0.0));
    let battery = boxed(0.09, 0.0335, 0.0573, ACCENT).moved(v(-0.045, -0.0768, 0.0));
    (
        vec![body, chuck, handle, battery],
        look([40, 60, 60], [220, 180, 30], true),
    )
}

/// Class 17, `037_scissors`: its parts and look.
fn scissors() -> (Vec<Part>, Look) {
    let blade_a = Part::convex(prism(
        &[
            (-0.010, -0.03),
            (0.004, -0.03),
            (0.002, 0.115),
            (-0.002, 0.115),
        ],
        -0.0035,
        0.0,
        BODY,
    ));
    let blade_b = Part::convex(prism(
        &[
            (-0.004, -0.03),
            (0.010, -0.03),
            (0.002, 0.115),
            (-0.002, 0.115),
        ],
        0.0,
        0.0035,
        BODY,
    ));
    let ring_path = |cx: f32| -> Vec<Point3<f32>> {
        (0..17)
            .map(|i| {
                let th = 2.0 * PI * (0.02 + 0.96 * i as f32 / 16.0) + PI / 2.0;
                Point3::new(cx + 0.019 * th.cos(), -0.06 + 0.019 * th.sin(), 0.0)
            })
            .collect()
    };
    let ring_a = tube_part(&ring_path(-0.02), &[0.0075; 17], ACCENT);
    let ring_b = tube_part(&ring_path(0.02), &[0.0075; 17], ACCENT);
    let arm_a = tube_part(
        &[
            Point3::new(-0.02, -0.041, 0.0),
            Point3::new(-0.004, -0.02, 0.0),
        ],
        &[0.005, 0.005],
        ACCENT,
    );
    let arm_b = tube_part(
        &[
            Point3::new(0.02, -0.041, 0.0),
            Point3::new(0.004, -0.02, 0.0),
        ],
        &[0.005, 0.005],
        ACCENT,
    );
    (
        vec![blade_a, blade_b, ring_a, ring_b, arm_a, arm_b],
        look([200, 200, 210], [20, 20, 25], true),
    )
}

/// Class 18, `040_large_marker`: its parts and look.
fn large_marker() -> (Vec<Part>, Look) {
    let body = revolution(
        &[
            (0.0094, -0.0605),
            (0.0094, 0.035),
            (0.006, 0.05),
            (0.003, 0.0605),
        ],
        BODY,
    );
    let clip =
        boxed(0.005, 0.004, 0.04, ACCENT).moved(v(0.0094 + 0.0016 + 0.0025 - 0.0005, 0.0, -0.035));
    let rot = |p: Point3<f32>| Point3::new(p.x, p.z, -p.y); // axis z -> y
    (
        vec![body.mapped(rot), clip.mapped(rot)],
        look([30, 30, 35], [230, 230, 235], true),
    )
}

/// A C-shaped handle path in the xz plane on the +x side of a body of radius `r0`.
fn handle_path(r0: f32, half_height: f32, reach: f32, z_offset: f32) -> Vec<Point3<f32>> {
    (0..13)
        .map(|i| {
            let phi = PI * i as f32 / 12.0;
            Point3::new(
                r0 + reach * phi.sin(),
                0.0,
                z_offset + half_height * phi.cos(),
            )
        })
        .collect()
}

/// A bar clamp of bounding box `w x h x t`: a bar, two jaws and a handle, composed of boxes.
fn clamp(w: f32, h: f32, t: f32) -> (Vec<Part>, Look) {
    let bar = boxed(0.022, h, t * 0.6, BODY).moved(v(-w / 2.0 + 0.011, 0.0, 0.0));
    let jaw_top =
        boxed(w * 0.75, 0.022, t, ACCENT).moved(v(-w / 2.0 + w * 0.375, h / 2.0 - 0.011, 0.0));
    let jaw_mid =
        boxed(w * 0.7, 0.022, t, ACCENT).moved(v(-w / 2.0 + w * 0.35, h / 2.0 - 0.06, 0.0));
    let handle =
        boxed(w * 0.5, 0.03, t * 0.8, BODY).moved(v(w / 2.0 - w * 0.25, -h / 2.0 + 0.04, 0.0));
    let lever =
        boxed(0.02, h * 0.45, t * 0.7, BODY).moved(v(-w / 2.0 + 0.03, -h / 2.0 + h * 0.225, 0.0));
    (
        vec![bar, jaw_top, jaw_mid, handle, lever],
        look([30, 30, 30], [240, 160, 20], true),
    )
}

/// Builds the procedural model of class `id` (1..=21).
pub fn model(id: u32) -> ObjectModel {
    let classes = ycb_video_classes();
    let class = classes[(id - 1) as usize].clone();
    let (parts, look) = build(id);
    let texture = Arc::new(make_texture(id, &look));
    let mut mesh = Mesh::new(Vec::new(), Vec::new(), Vec::new(), texture.clone());
    let mut collision = Vec::new();
    for p in &parts {
        mesh.append(&p.mesh);
        collision.extend(p.collision.iter().cloned());
    }
    // Centre the model frame on its bounding box, as the YCB-Video models are (to a few mm).
    let c = mesh.aabb().center().coords.cast::<f32>();
    for p in &mut mesh.positions {
        *p -= c;
    }
    for piece in &mut collision {
        for p in piece {
            *p -= c;
        }
    }
    mesh.texture = texture;
    ObjectModel::new(class, mesh, collision, Vec::new())
        .expect("procedural meshes are non-empty and finite")
}

/// All 21 procedural classes.
impl ModelSet {
    /// The embedded default: the 21 procedural classes of this module.
    pub fn procedural() -> Self {
        model_set()
    }
}

/// The 21 procedural classes (built in parallel): the embedded default model set.
pub fn model_set() -> ModelSet {
    use rayon::prelude::*;
    let models: Vec<ObjectModel> = (1..=21).into_par_iter().map(model).collect();
    ModelSet::new(ModelSource::Procedural, ycb_video_classes(), models)
        .expect("21 procedural models")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Real YCB-Video bounding-box extents (metres) of each class, axes in the model frame.
    const EXTENTS: [[f32; 3]; 21] = [
        [0.1025, 0.1024, 0.1402],
        [0.0718, 0.1640, 0.2134],
        [0.0495, 0.0942, 0.1760],
        [0.0679, 0.0677, 0.1019],
        [0.0972, 0.0666, 0.1913],
        [0.0856, 0.0855, 0.0335],
        [0.1379, 0.1288, 0.0389],
        [0.0894, 0.1011, 0.0301],
        [0.1021, 0.0601, 0.0835],
        [0.1089, 0.1784, 0.0367],
        [0.1491, 0.1448, 0.2424],
        [0.1024, 0.0677, 0.2506],
        [0.1615, 0.1612, 0.0550],
        [0.1170, 0.0931, 0.0813],
        [0.1842, 0.1875, 0.0573],
        [0.1039, 0.1035, 0.2060],
        [0.0961, 0.2015, 0.0157],
        [0.0210, 0.1210, 0.0189],
        [0.1200, 0.1711, 0.0392],
        [0.2100, 0.1643, 0.0363],
        [0.0526, 0.0779, 0.0512],
    ];

    #[test]
    fn procedural_models_have_real_dimensions_and_are_solid() {
        let set = model_set();
        assert_eq!(set.class_ids(), (1..=21).collect::<Vec<_>>());
        for m in set.iter() {
            let ext = m.aabb().extents();
            let want = EXTENTS[(m.class.id - 1) as usize];
            let want_diag = (want[0].powi(2) + want[1].powi(2) + want[2].powi(2)).sqrt() as f64;
            // The grid pitch (diag / 32) is what the pipeline uses: within 10% of the real one.
            assert!(
                (m.diagonal() - want_diag).abs() / want_diag < 0.10,
                "{}: diag {} vs {}",
                m.class.name,
                m.diagonal(),
                want_diag
            );
            for k in 0..3 {
                assert!(
                    (ext[k] as f32 - want[k]).abs() < 0.35 * want[k] + 0.01,
                    "{} axis {k}: {} vs {}",
                    m.class.name,
                    ext[k],
                    want[k]
                );
            }
            // Watertight solid: the bbox centre region has inside points and the solid grid is
            // a reasonable part of the bbox.
            let solid = m.solid_grid_points();
            assert!(
                solid.len() > 20,
                "{}: only {} solid voxels",
                m.class.name,
                solid.len()
            );
            assert!(m.points.len() == crate::models::EVAL_POINTS);
            assert!(!m.collision.is_empty());
        }
    }
}
