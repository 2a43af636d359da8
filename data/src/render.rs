//! CPU z-buffer rasteriser for textured triangle meshes: RGB (texture x Lambert + ambient),
//! depth in metres (0 = no surface), an instance-label image, and each object's pixel count when
//! rendered alone (for visibility), all in one pass.
//!
//! Pixel `(u, v)` is sampled at its centre, which sits at integer coordinates (the convention of
//! [`Intrinsics::backproject`]). Depth and attributes are interpolated perspective-correctly
//! (1/z is affine in screen space). Triangles crossing the near plane are clipped.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, RngExt};

use crate::geometry::{Intrinsics, Pose};
use crate::mesh::Mesh;

/// Near clipping distance, metres.
pub const NEAR: f32 = 0.01;
/// Surfaces beyond this are not returned (depth 0), metres.
pub const FAR: f32 = 10.0;

const NO_PRIM: u32 = u32::MAX;
const GROUND_PRIM: u32 = u32::MAX - 1;

/// One object to draw: its mesh, its pose in the camera frame and its label value.
#[derive(Debug, Clone, Copy)]
pub struct RenderObject<'a> {
    /// Its mesh.
    pub mesh: &'a Mesh,
    /// `T_obj2cam`.
    pub pose: Pose,
    /// Label written for its pixels (0 is reserved for background).
    pub instance_id: u16,
}

/// An infinite ground plane `z = 0` of the world frame, with a procedural tile texture.
#[derive(Debug, Clone, Copy)]
pub struct Ground {
    /// `T_world2cam`.
    pub world_to_cam: Pose,
    /// Tile size of the floor pattern, metres.
    pub tile: f64,
    /// RGB of the two alternating tiles.
    pub colors: [[u8; 3]; 2],
}

impl Ground {
    /// The default floor (10 cm tiles of two shades) seen from `world_to_cam`.
    pub fn new(world_to_cam: Pose) -> Self {
        Self {
            world_to_cam,
            tile: 0.1,
            colors: [[150, 140, 125], [120, 112, 100]],
        }
    }
}

/// A directional light plus ambient term.
#[derive(Debug, Clone, Copy)]
pub struct Light {
    /// Direction the light travels, camera frame (unit).
    pub direction: Vector3<f32>,
    /// Ambient strength.
    pub ambient: f32,
    /// Diffuse (Lambert) strength.
    pub diffuse: f32,
}

impl Default for Light {
    /// Light from above the camera, slightly to the left.
    fn default() -> Self {
        Self {
            direction: Vector3::new(0.3, 0.5, 1.0).normalize(),
            ambient: 0.45,
            diffuse: 0.6,
        }
    }
}

impl Light {
    /// A random light: direction within 60 degrees of the viewing direction, random strengths.
    pub fn random(rng: &mut impl Rng) -> Self {
        let theta = rng.random_range(0.0..60f32.to_radians());
        let phi = rng.random_range(0.0..std::f32::consts::TAU);
        let direction = Vector3::new(
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        );
        Self {
            direction,
            ambient: rng.random_range(0.3..0.55),
            diffuse: rng.random_range(0.45..0.75),
        }
    }
}

/// What [`render`] produces; images are row-major, `width * height`.
#[derive(Debug, Clone)]
pub struct RenderOutput {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB8, row-major.
    pub rgb: Vec<u8>,
    /// Metres along the optical axis; 0 = no surface.
    pub depth: Vec<f32>,
    /// Instance id per pixel; 0 = nothing or ground.
    pub label: Vec<u16>,
    /// Per input object: pixels it covers when rendered alone at its pose.
    pub alone_pixels: Vec<u32>,
    /// Per input object: pixels where it is the visible surface.
    pub visible_pixels: Vec<u32>,
}

impl RenderOutput {
    /// Visible / alone pixels of object `i` (0 when it is not in view at all).
    pub fn visibility(&self, i: usize) -> f64 {
        if self.alone_pixels[i] == 0 {
            0.0
        } else {
            self.visible_pixels[i] as f64 / self.alone_pixels[i] as f64
        }
    }
}

/// Per-pixel visibility buffer: the nearest primitive and its barycentrics.
struct Buffers {
    depth: Vec<f32>,
    prim: Vec<u32>,
    object: Vec<u16>,
    bary: Vec<[f32; 2]>,
    stamp: Vec<u32>,
}

#[derive(Clone, Copy)]
struct ClipVert {
    p: Vector3<f32>,
    /// Barycentrics with respect to the original triangle.
    l: [f32; 3],
}

/// Renders the objects (and the ground plane when given) with the light.
pub fn render(
    intr: &Intrinsics,
    objects: &[RenderObject],
    ground: Option<&Ground>,
    light: &Light,
) -> RenderOutput {
    let (w, h) = (intr.width as usize, intr.height as usize);
    let n = w * h;
    let mut buf = Buffers {
        depth: vec![f32::INFINITY; n],
        prim: vec![NO_PRIM; n],
        object: vec![0; n],
        bary: vec![[0.0; 2]; n],
        stamp: vec![u32::MAX; n],
    };
    if let Some(g) = ground {
        fill_ground(intr, g, &mut buf);
    }
    let mut alone = vec![0u32; objects.len()];
    for (oi, obj) in objects.iter().enumerate() {
        alone[oi] = rasterize_object(intr, obj, oi, &mut buf);
    }
    shade(intr, objects, ground, light, &buf, alone)
}

/// The mask of one object rendered alone (true where it covers the pixel).
pub fn render_alone_mask(intr: &Intrinsics, object: &RenderObject) -> Vec<bool> {
    let out = render(intr, std::slice::from_ref(object), None, &Light::default());
    out.label.iter().map(|&l| l == object.instance_id).collect()
}

fn fill_ground(intr: &Intrinsics, g: &Ground, buf: &mut Buffers) {
    let n_cam = g.world_to_cam.rotation * Vector3::z();
    let p0 = g.world_to_cam.translation.vector;
    let w = intr.width as usize;
    let num = n_cam.dot(&p0);
    for (i, d) in buf.depth.iter_mut().enumerate() {
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let ray = Vector3::new((u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0);
        let den = n_cam.dot(&ray);
        if den.abs() < 1e-12 {
            continue;
        }
        let z = num / den;
        if z > NEAR as f64 && z < FAR as f64 {
            *d = z as f32;
            buf.prim[i] = GROUND_PRIM;
        }
    }
}

/// Rasterises one object into the buffers; returns the number of pixels it covers alone.
fn rasterize_object(intr: &Intrinsics, obj: &RenderObject, index: usize, buf: &mut Buffers) -> u32 {
    let (fx, fy, cx, cy) = (
        intr.fx as f32,
        intr.fy as f32,
        intr.cx as f32,
        intr.cy as f32,
    );
    let pose = obj.pose.cast::<f32>();
    let cam: Vec<Vector3<f32>> = obj
        .mesh
        .positions
        .iter()
        .map(|p| (pose * p).coords)
        .collect();
    // Screen position and 1/z of every vertex in front of the near plane.
    let screen: Vec<[f32; 3]> = cam
        .iter()
        .map(|c| {
            if c.z >= NEAR {
                [fx * c.x / c.z + cx, fy * c.y / c.z + cy, 1.0 / c.z]
            } else {
                [f32::NAN; 3]
            }
        })
        .collect();
    let mut raster = Raster {
        width: intr.width as i32,
        height: intr.height as i32,
        stamp: index as u32,
        object: index as u16,
        covered: 0,
    };
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut poly = [ClipVert {
        p: Vector3::zeros(),
        l: [0.0; 3],
    }; 4];
    for (ti, t) in obj.mesh.triangles.iter().enumerate() {
        let v = [cam[t[0] as usize], cam[t[1] as usize], cam[t[2] as usize]];
        if v[0].z < NEAR && v[1].z < NEAR && v[2].z < NEAR {
            continue;
        }
        // Back faces of a closed surface are hidden by its front faces (also for coverage).
        if obj.mesh.closed && (v[1] - v[0]).cross(&(v[2] - v[0])).dot(&v[0]) >= 0.0 {
            continue;
        }
        if v[0].z >= NEAR && v[1].z >= NEAR && v[2].z >= NEAR {
            let s = [
                screen[t[0] as usize],
                screen[t[1] as usize],
                screen[t[2] as usize],
            ];
            raster.triangle(&s, &identity, ti as u32, buf);
            continue;
        }
        let src = [
            ClipVert {
                p: v[0],
                l: [1.0, 0.0, 0.0],
            },
            ClipVert {
                p: v[1],
                l: [0.0, 1.0, 0.0],
            },
            ClipVert {
                p: v[2],
                l: [0.0, 0.0, 1.0],
            },
        ];
        let count = clip_near(&src, &mut poly);
        for k in 1..count.saturating_sub(1) {
            let tri = [poly[0], poly[k], poly[k + 1]];
            let s = tri.map(|c| {
                [
                    fx * c.p.x / c.p.z + cx,
                    fy * c.p.y / c.p.z + cy,
                    1.0 / c.p.z,
                ]
            });
            raster.triangle(&s, &[tri[0].l, tri[1].l, tri[2].l], ti as u32, buf);
        }
    }
    raster.covered
}

/// Rasterisation state of one object.
struct Raster {
    width: i32,
    height: i32,
    stamp: u32,
    object: u16,
    covered: u32,
}

impl Raster {
    /// Draws a screen-space triangle `s` (x, y, 1/z per corner) whose corners have barycentrics
    /// `l` with respect to mesh triangle `prim`.
    #[inline]
    fn triangle(&mut self, s: &[[f32; 3]; 3], l: &[[f32; 3]; 3], prim: u32, buf: &mut Buffers) {
        let area =
            (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[1][1] - s[0][1]) * (s[2][0] - s[0][0]);
        if area.abs() < 1e-12 || !area.is_finite() {
            return;
        }
        let inv_area = 1.0 / area;
        let xmin = s[0][0].min(s[1][0]).min(s[2][0]).ceil().max(0.0) as i32;
        let xmax = s[0][0]
            .max(s[1][0])
            .max(s[2][0])
            .floor()
            .min((self.width - 1) as f32) as i32;
        let ymin = s[0][1].min(s[1][1]).min(s[2][1]).ceil().max(0.0) as i32;
        let ymax = s[0][1]
            .max(s[1][1])
            .max(s[2][1])
            .floor()
            .min((self.height - 1) as f32) as i32;
        if xmin > xmax || ymin > ymax {
            return;
        }
        // Edge functions, normalised so that e0 + e1 + e2 = 1 inside: e_k(x, y) = a_k x + b_k y + c_k.
        let edge = |i: usize, j: usize| {
            let a = -(s[j][1] - s[i][1]) * inv_area;
            let b = (s[j][0] - s[i][0]) * inv_area;
            let c = -(a * s[i][0] + b * s[i][1]);
            (a, b, c)
        };
        let (a0, b0, c0) = edge(1, 2);
        let (a1, b1, c1) = edge(2, 0);
        let w = self.width as usize;
        for py in ymin..=ymax {
            let fyp = py as f32;
            let row = py as usize * w;
            for px in xmin..=xmax {
                let fxp = px as f32;
                let e0 = a0 * fxp + b0 * fyp + c0;
                let e1 = a1 * fxp + b1 * fyp + c1;
                let e2 = 1.0 - e0 - e1;
                if e0 < 0.0 || e1 < 0.0 || e2 < 0.0 {
                    continue;
                }
                let idx = row + px as usize;
                if buf.stamp[idx] != self.stamp {
                    buf.stamp[idx] = self.stamp;
                    self.covered += 1;
                }
                let inv_z = e0 * s[0][2] + e1 * s[1][2] + e2 * s[2][2];
                if inv_z <= 0.0 {
                    continue;
                }
                let z = 1.0 / inv_z;
                if z >= buf.depth[idx] || z > FAR {
                    continue;
                }
                // Perspective-correct weights of the corners, then of the mesh triangle.
                let (q0, q1, q2) = (e0 * s[0][2] * z, e1 * s[1][2] * z, e2 * s[2][2] * z);
                buf.depth[idx] = z;
                buf.prim[idx] = prim;
                buf.object[idx] = self.object;
                buf.bary[idx] = [
                    q0 * l[0][1] + q1 * l[1][1] + q2 * l[2][1],
                    q0 * l[0][2] + q1 * l[1][2] + q2 * l[2][2],
                ];
            }
        }
    }
}

/// Sutherland-Hodgman clipping of a triangle against `z >= NEAR`; returns the vertex count.
fn clip_near(src: &[ClipVert; 3], out: &mut [ClipVert; 4]) -> usize {
    let mut n = 0;
    for i in 0..3 {
        let (a, b) = (src[i], src[(i + 1) % 3]);
        let (ina, inb) = (a.p.z >= NEAR, b.p.z >= NEAR);
        if ina {
            out[n] = a;
            n += 1;
        }
        if ina != inb {
            let t = (NEAR - a.p.z) / (b.p.z - a.p.z);
            let lerp = |x: f32, y: f32| x + (y - x) * t;
            out[n] = ClipVert {
                p: a.p + (b.p - a.p) * t,
                l: [
                    lerp(a.l[0], b.l[0]),
                    lerp(a.l[1], b.l[1]),
                    lerp(a.l[2], b.l[2]),
                ],
            };
            out[n].p.z = NEAR;
            n += 1;
        }
    }
    n
}

fn shade(
    intr: &Intrinsics,
    objects: &[RenderObject],
    ground: Option<&Ground>,
    light: &Light,
    buf: &Buffers,
    alone_pixels: Vec<u32>,
) -> RenderOutput {
    let (w, h) = (intr.width as usize, intr.height as usize);
    let n = w * h;
    let mut rgb = vec![0u8; n * 3];
    let mut depth = vec![0.0f32; n];
    let mut label = vec![0u16; n];
    let mut visible = vec![0u32; objects.len()];
    let rotations: Vec<Rotation3<f32>> = objects
        .iter()
        .map(|o| o.pose.rotation.to_rotation_matrix().cast::<f32>())
        .collect();
    let to_light = -light.direction;
    let cam_to_world = ground.map(|g| g.world_to_cam.inverse());
    for i in 0..n {
        let prim = buf.prim[i];
        if prim == NO_PRIM {
            continue;
        }
        depth[i] = buf.depth[i];
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let view = Vector3::new(
            ((u - intr.cx) / intr.fx) as f32,
            ((v - intr.cy) / intr.fy) as f32,
            1.0,
        )
        .normalize();
        let (albedo, mut normal) = if prim == GROUND_PRIM {
            let g = ground.expect("ground prims only come from a ground plane");
            let p_cam = intr.backproject(u, v, buf.depth[i] as f64);
            let p_world: Point3<f64> = cam_to_world.expect("ground") * p_cam;
            let tile = ((p_world.x / g.tile).floor() as i64 + (p_world.y / g.tile).floor() as i64)
                .rem_euclid(2) as usize;
            let c = g.colors[tile];
            (
                c.map(|x| x as f32 / 255.0),
                g.world_to_cam.rotation.cast::<f32>() * Vector3::z(),
            )
        } else {
            let oi = buf.object[i] as usize;
            let obj = &objects[oi];
            visible[oi] += 1;
            label[i] = obj.instance_id;
            let t = obj.mesh.triangles[prim as usize];
            let [l1, l2] = buf.bary[i];
            let l0 = 1.0 - l1 - l2;
            let uv0 = obj.mesh.uvs[t[0] as usize];
            let uv1 = obj.mesh.uvs[t[1] as usize];
            let uv2 = obj.mesh.uvs[t[2] as usize];
            let tu = l0 * uv0[0] + l1 * uv1[0] + l2 * uv2[0];
            let tv = l0 * uv0[1] + l1 * uv1[1] + l2 * uv2[1];
            let nm = obj.mesh.normals[t[0] as usize] * l0
                + obj.mesh.normals[t[1] as usize] * l1
                + obj.mesh.normals[t[2] as usize] * l2;
            (obj.mesh.texture.sample(tu, tv), rotations[oi] * nm)
        };
        // Two-sided: a normal facing away from the viewer belongs to the back of a thin or
        // inconsistently wound surface.
        if normal.dot(&view) > 0.0 {
            normal = -normal;
        }
        let len = normal.norm();
        let lambert = if len > 0.0 {
            (normal.dot(&to_light) / len).max(0.0)
        } else {
            0.0
        };
        let k = light.ambient + light.diffuse * lambert;
        for c in 0..3 {
            rgb[i * 3 + c] = (albedo[c] * k * 255.0).clamp(0.0, 255.0) as u8;
        }
    }
    RenderOutput {
        width: intr.width,
        height: intr.height,
        rgb,
        depth,
        label,
        alone_pixels,
        visible_pixels: visible,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::look_at;
    use crate::primitives::cuboid;
    use nalgebra::{Translation3, UnitQuaternion};

    fn small() -> Intrinsics {
        Intrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: 160.0,
            cy: 120.0,
            width: 320,
            height: 240,
        }
    }

    #[test]
    fn ground_plane_depth_is_exact() {
        let intr = small();
        let cam2world = look_at(
            &Point3::new(0.3, -0.6, 0.7),
            &Point3::new(0.0, 0.0, 0.0),
            &Vector3::z(),
        )
        .unwrap();
        let g = Ground::new(cam2world.inverse());
        let out = render(&intr, &[], Some(&g), &Light::default());
        let mut checked = 0;
        for (i, &d) in out.depth.iter().enumerate() {
            if d == 0.0 {
                continue;
            }
            let (u, v) = ((i % 320) as f64, (i / 320) as f64);
            let p_world = cam2world * intr.backproject(u, v, d as f64);
            assert!(
                p_world.z.abs() < 1e-3,
                "pixel {u},{v}: world z {}",
                p_world.z
            );
            checked += 1;
        }
        assert!(checked > 50_000);
        assert!(out.label.iter().all(|&l| l == 0));
    }

    #[test]
    fn box_depth_matches_analytic_and_clipping_keeps_near_faces() {
        let intr = small();
        let mesh = cuboid(Vector3::new(0.2, 0.2, 0.2), [0.0, 1.0, 0.0, 1.0]);
        // A box seen face-on: its front face is the plane z = 0.5 - 0.1 = 0.4.
        let pose = Pose::from_parts(Translation3::new(0.0, 0.0, 0.5), UnitQuaternion::identity());
        let obj = RenderObject {
            mesh: &mesh,
            pose,
            instance_id: 3,
        };
        let out = render(&intr, &[obj], None, &Light::default());
        let covered: Vec<usize> = (0..out.depth.len())
            .filter(|&i| out.label[i] == 3)
            .collect();
        // Expected footprint: |x| <= 0.1 at z = 0.4 -> 75 px half-width.
        assert!(
            (covered.len() as i64 - 151 * 151).abs() < 400,
            "{} px",
            covered.len()
        );
        for &i in &covered {
            assert!((out.depth[i] - 0.4).abs() < 1e-3);
        }
        assert_eq!(out.alone_pixels[0], covered.len() as u32);
        assert!((out.visibility(0) - 1.0).abs() < 1e-12);
        // Rotated box: depth at each pixel equals the ray-box intersection.
        let rot = UnitQuaternion::from_euler_angles(0.4, 0.3, 0.2);
        let pose = Pose::from_parts(Translation3::new(0.02, -0.01, 0.6), rot);
        let obj = RenderObject {
            mesh: &mesh,
            pose,
            instance_id: 1,
        };
        let out = render(&intr, &[obj], None, &Light::default());
        let inv = pose.inverse();
        let mut n = 0;
        for (i, &d) in out.depth.iter().enumerate() {
            if d == 0.0 {
                continue;
            }
            let (u, v) = ((i % 320) as f64, (i / 320) as f64);
            let dir = Vector3::new((u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0);
            let z = ray_box(&inv, &dir, 0.1).expect("rendered pixel must hit the box");
            assert!((z - d as f64).abs() < 1e-3, "pixel {u},{v}: {d} vs {z}");
            n += 1;
        }
        assert!(n > 1000);
        // A floor slab reaching behind the camera: its top face (y = 0.09, facing the camera)
        // crosses the near plane and is clipped; the part in front keeps its exact depth.
        let slab = cuboid(Vector3::new(1.0, 0.02, 3.0), [0.0, 1.0, 0.0, 1.0]);
        let pose = Pose::translation(0.0, 0.1, 0.5);
        let out = render(
            &intr,
            &[RenderObject {
                mesh: &slab,
                pose,
                instance_id: 1,
            }],
            None,
            &Light::default(),
        );
        let mut n = 0;
        for v in (intr.cy as usize + 10)..240 {
            let u = 160;
            let d = out.depth[v * 320 + u] as f64;
            let want = 0.09 * intr.fy / (v as f64 - intr.cy);
            if want < 1.9 {
                assert!((d - want).abs() < 1e-3, "row {v}: {d} vs {want}");
                n += 1;
            }
        }
        assert!(n > 50);
    }

    /// Slab intersection of a camera ray with a cube of half-size `h` posed by `inv^-1`.
    fn ray_box(inv: &Pose, dir: &Vector3<f64>, h: f64) -> Option<f64> {
        let o = inv * Point3::origin();
        let d = inv.rotation * dir;
        let (mut t0, mut t1) = (f64::MIN, f64::MAX);
        for k in 0..3 {
            let (a, b) = ((-h - o[k]) / d[k], (h - o[k]) / d[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        (t0 <= t1 && t0 > 0.0).then_some(t0) // dir.z = 1, so t is the camera z
    }

    #[test]
    fn labels_agree_with_alone_masks_and_visibility() {
        let intr = small();
        let mesh = cuboid(Vector3::new(0.1, 0.1, 0.1), [0.0, 1.0, 0.0, 1.0]);
        let a = RenderObject {
            mesh: &mesh,
            pose: Pose::translation(0.0, 0.0, 0.5),
            instance_id: 1,
        };
        let b = RenderObject {
            mesh: &mesh,
            pose: Pose::translation(0.05, 0.0, 0.7),
            instance_id: 2,
        };
        let out = render(&intr, &[a, b], None, &Light::default());
        let ma = render_alone_mask(&intr, &a);
        let mb = render_alone_mask(&intr, &b);
        for i in 0..out.label.len() {
            match out.label[i] {
                1 => assert!(ma[i]),
                2 => assert!(mb[i] && !ma[i]),
                _ => assert!(!ma[i] && !mb[i]),
            }
        }
        assert_eq!(
            out.alone_pixels[1] as usize,
            mb.iter().filter(|&&m| m).count()
        );
        let vis_b = out.visibility(1);
        assert!(vis_b > 0.2 && vis_b < 0.9, "{vis_b}");
    }
}
