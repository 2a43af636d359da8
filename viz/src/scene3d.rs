//! A 3D scene of a prediction or a multi-view run as glTF 2.0 binary (`.glb`: opens in any
//! browser glTF viewer and in Blender): the observed point cloud in colour, each object's CAD
//! model (vertex colours from its texture) at its pose, the cameras (a glTF camera and a
//! frustum drawn as lines) and, for a run, the fused map's occupied voxels as cubes.
//!
//! The JSON part is built with `gltf-json` (the gltf-rs project's typed glTF schema); the
//! binary container (a 12-byte header, a JSON chunk and a BIN chunk, glTF 2.0 §4.4) is written
//! here. Node layout: one root node `scene` converts the scene frame to glTF's y-up frame; its
//! children are `point cloud`, one node per camera, one per object (named by the caller, matrix
//! = the object's CAD-to-scene pose, exactly) and `occupied voxels`.

use std::collections::BTreeMap;

use gltf_json as json;
use json::validation::{Checked::Valid, USize64};
use morefusion_data::geometry::{Intrinsics, Pose};
use morefusion_data::models::ModelSet;
use nalgebra::{Matrix4, Point3};

/// How the scene frame is oriented, which the root node turns into glTF's y-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneFrame {
    /// A camera frame (x right, y down, z forward: `predict`): turned 180 degrees about x.
    Camera,
    /// A world frame with z up (the generated scenes' and `run`'s): turned -90 degrees about x.
    ZUp,
}

/// A CAD model placed in the scene.
#[derive(Debug, Clone)]
pub struct SceneObject {
    /// The node's name (e.g. `instance 3 006_mustard_bottle refined`).
    pub name: String,
    /// Its class (a model of `models`).
    pub class_id: u32,
    /// `T_cad2scene`.
    pub pose: Pose,
    /// Drawn see-through (an estimate shown beside its refinement).
    pub ghost: bool,
}

/// A camera of the scene.
#[derive(Debug, Clone)]
pub struct SceneCamera {
    /// The node's name.
    pub name: String,
    /// Its intrinsics (field of view and aspect of the glTF camera, the frustum's shape).
    pub intrinsics: Intrinsics,
    /// `T_cam2scene` (camera frame: x right, y down, z forward).
    pub cam_to_scene: Pose,
}

/// Everything a `.glb` shows.
pub struct Scene3d<'a> {
    /// The object models (meshes and textures) of the objects' classes.
    pub models: &'a ModelSet,
    /// How the scene frame is oriented.
    pub frame: SceneFrame,
    /// Coloured points, scene frame, metres.
    pub points: Vec<([f32; 3], [u8; 3])>,
    /// The cameras.
    pub cameras: Vec<SceneCamera>,
    /// The placed models.
    pub objects: Vec<SceneObject>,
    /// Occupied voxels: centres (scene frame) and the side, metres.
    pub voxels: (Vec<Point3<f64>>, f64),
}

/// The coloured points of `frame`'s depth image, moved into the scene frame by `to_scene`.
pub fn frame_points(
    frame: &morefusion_data::frame::Frame,
    to_scene: &Pose,
) -> Vec<([f32; 3], [u8; 3])> {
    frame
        .cloud()
        .points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let w = to_scene * p.as_ref()?.cast::<f64>();
            let c = [frame.rgb[3 * i], frame.rgb[3 * i + 1], frame.rgb[3 * i + 2]];
            Some(([w.x as f32, w.y as f32, w.z as f32], c))
        })
        .collect()
}

/// The most points written (a 640 x 480 frame has 307,200; beyond, every k-th is kept).
pub const MAX_SCENE_POINTS: usize = 200_000;
/// The most voxels written as cubes (beyond, every k-th is kept).
pub const MAX_SCENE_VOXELS: usize = 20_000;
/// Depth of the drawn camera frustum, metres.
const FRUSTUM_DEPTH_M: f64 = 0.1;
/// The estimate's opacity beside its refinement.
const GHOST_ALPHA: f32 = 0.35;

/// The binary buffer and the JSON document being built.
struct Builder {
    root: json::Root,
    bin: Vec<u8>,
    buffer: json::Index<json::Buffer>,
}

impl Builder {
    fn new() -> Self {
        let mut root = json::Root {
            asset: json::Asset {
                generator: Some(format!("morefusion-rs {}", env!("CARGO_PKG_VERSION"))),
                ..Default::default()
            },
            ..Default::default()
        };
        let buffer = root.push(json::Buffer {
            byte_length: USize64(0),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
        Self {
            root,
            bin: Vec::new(),
            buffer,
        }
    }

    /// Appends `bytes` as a buffer view (4-byte aligned, as accessors of f32 / u32 need).
    fn view(
        &mut self,
        bytes: &[u8],
        target: json::buffer::Target,
    ) -> json::Index<json::buffer::View> {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: self.buffer,
            byte_length: USize64(bytes.len() as u64),
            byte_offset: Some(USize64(offset as u64)),
            byte_stride: None,
            name: None,
            target: Some(Valid(target)),
            extensions: None,
            extras: Default::default(),
        })
    }

    /// An accessor of `count` elements of `ty` / `component` over a new view of `bytes`.
    #[allow(clippy::too_many_arguments)]
    fn accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        ty: json::accessor::Type,
        component: json::accessor::ComponentType,
        normalized: bool,
        bounds: Option<([f32; 3], [f32; 3])>,
        target: json::buffer::Target,
    ) -> json::Index<json::Accessor> {
        let view = self.view(bytes, target);
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: Some(USize64(0)),
            count: USize64(count as u64),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(ty),
            min: bounds.map(|(lo, _)| json::Value::from(lo.to_vec())),
            max: bounds.map(|(_, hi)| json::Value::from(hi.to_vec())),
            name: None,
            normalized,
            sparse: None,
        })
    }

    /// Positions `[n, 3]` (with their bounds, which glTF requires).
    fn positions(&mut self, p: &[[f32; 3]]) -> json::Index<json::Accessor> {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in p {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        if p.is_empty() {
            (lo, hi) = ([0.0; 3], [0.0; 3]);
        }
        let bytes: Vec<u8> = p.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        self.accessor(
            &bytes,
            p.len(),
            json::accessor::Type::Vec3,
            json::accessor::ComponentType::F32,
            false,
            Some((lo, hi)),
            json::buffer::Target::ArrayBuffer,
        )
    }

    /// Vertex colours `[n, 3]`, 8-bit normalised.
    fn colors(&mut self, c: &[[u8; 3]]) -> json::Index<json::Accessor> {
        // Each element of an 8-bit VEC3 attribute is padded to 4 bytes (glTF 2.0 §3.6.2.4).
        let bytes: Vec<u8> = c.iter().flat_map(|v| [v[0], v[1], v[2], 255]).collect();
        let view = self.view(&bytes, json::buffer::Target::ArrayBuffer);
        self.root.buffer_views[view.value()].byte_stride = Some(json::buffer::Stride(4));
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: Some(USize64(0)),
            count: USize64(c.len() as u64),
            component_type: Valid(json::accessor::GenericComponentType(
                json::accessor::ComponentType::U8,
            )),
            extensions: None,
            extras: Default::default(),
            type_: Valid(json::accessor::Type::Vec3),
            min: None,
            max: None,
            name: None,
            normalized: true,
            sparse: None,
        })
    }

    /// Vertex indices.
    fn indices(&mut self, idx: &[u32]) -> json::Index<json::Accessor> {
        let bytes: Vec<u8> = idx.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.accessor(
            &bytes,
            idx.len(),
            json::accessor::Type::Scalar,
            json::accessor::ComponentType::U32,
            false,
            None,
            json::buffer::Target::ElementArrayBuffer,
        )
    }

    /// A material: base colour `rgba` times the vertex colours; see-through where alpha < 1.
    fn material(&mut self, name: &str, rgba: [f32; 4]) -> json::Index<json::Material> {
        self.root.push(json::Material {
            name: Some(name.into()),
            alpha_mode: Valid(if rgba[3] < 1.0 {
                json::material::AlphaMode::Blend
            } else {
                json::material::AlphaMode::Opaque
            }),
            double_sided: true,
            pbr_metallic_roughness: json::material::PbrMetallicRoughness {
                base_color_factor: json::material::PbrBaseColorFactor(rgba),
                metallic_factor: json::material::StrengthFactor(0.0),
                roughness_factor: json::material::StrengthFactor(0.9),
                ..Default::default()
            },
            ..Default::default()
        })
    }

    /// A mesh of one primitive.
    fn mesh(
        &mut self,
        name: &str,
        mode: json::mesh::Mode,
        attributes: Vec<(json::mesh::Semantic, json::Index<json::Accessor>)>,
        indices: Option<json::Index<json::Accessor>>,
        material: Option<json::Index<json::Material>>,
    ) -> json::Index<json::Mesh> {
        let attributes: BTreeMap<_, _> =
            attributes.into_iter().map(|(s, a)| (Valid(s), a)).collect();
        self.root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some(name.into()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                extensions: None,
                extras: Default::default(),
                indices,
                material,
                mode: Valid(mode),
                targets: None,
            }],
            weights: None,
        })
    }

    fn node(&mut self, node: json::Node) -> json::Index<json::Node> {
        self.root.push(node)
    }
}

/// Column-major f32 of a 4x4 matrix, as glTF's `matrix`.
fn column_major(m: &Matrix4<f64>) -> [f32; 16] {
    let mut out = [0f32; 16];
    for (o, v) in out.iter_mut().zip(m.iter()) {
        *o = *v as f32;
    }
    out
}

/// The 4x4 `matrix` of a node with `pose`.
pub fn node_matrix(pose: &Pose) -> [f32; 16] {
    column_major(&pose.to_homogeneous())
}

/// Every k-th element of `v`, so that at most `max` remain.
fn thin<T: Clone>(v: &[T], max: usize) -> Vec<T> {
    let step = v.len().div_ceil(max.max(1)).max(1);
    v.iter().step_by(step).cloned().collect()
}

/// The mesh of class `class_id`: positions, normals, texture colours per vertex.
fn class_mesh(
    b: &mut Builder,
    models: &ModelSet,
    class_id: u32,
    material: json::Index<json::Material>,
    label: &str,
) -> Option<json::Index<json::Mesh>> {
    let m = models.get(class_id)?;
    let mesh = &m.mesh;
    let positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| [p.x, p.y, p.z]).collect();
    let normals: Vec<[f32; 3]> = mesh.normals.iter().map(|n| [n.x, n.y, n.z]).collect();
    let colors: Vec<[u8; 3]> = mesh
        .uvs
        .iter()
        .map(|uv| {
            let c = mesh.texture.sample(uv[0], uv[1]);
            c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        })
        .collect();
    let idx: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    let pos = b.positions(&positions);
    let mut attributes = vec![(json::mesh::Semantic::Positions, pos)];
    if normals.len() == positions.len() {
        let nb: Vec<u8> = normals
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let n = b.accessor(
            &nb,
            normals.len(),
            json::accessor::Type::Vec3,
            json::accessor::ComponentType::F32,
            false,
            None,
            json::buffer::Target::ArrayBuffer,
        );
        attributes.push((json::mesh::Semantic::Normals, n));
    }
    if colors.len() == positions.len() {
        attributes.push((json::mesh::Semantic::Colors(0), b.colors(&colors)));
    }
    let indices = b.indices(&idx);
    Some(b.mesh(
        &format!("{} {label}", m.class.name),
        json::mesh::Mode::Triangles,
        attributes,
        Some(indices),
        Some(material),
    ))
}

/// The frustum of `k` as lines in its camera frame: the centre to the four image corners at
/// `FRUSTUM_DEPTH_M`, and the rectangle between them.
fn frustum(
    b: &mut Builder,
    k: &Intrinsics,
    material: json::Index<json::Material>,
) -> json::Index<json::Mesh> {
    let z = FRUSTUM_DEPTH_M;
    let corner = |u: f64, v: f64| {
        [
            ((u - k.cx) / k.fx * z) as f32,
            ((v - k.cy) / k.fy * z) as f32,
            z as f32,
        ]
    };
    let (w, h) = (k.width as f64, k.height as f64);
    let p = [
        [0.0, 0.0, 0.0],
        corner(0.0, 0.0),
        corner(w, 0.0),
        corner(w, h),
        corner(0.0, h),
    ];
    let idx = [0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1];
    let pos = b.positions(&p);
    let indices = b.indices(&idx);
    b.mesh(
        "camera frustum",
        json::mesh::Mode::Lines,
        vec![(json::mesh::Semantic::Positions, pos)],
        Some(indices),
        Some(material),
    )
}

/// Cubes of side `side` at `centres` (8 corners, 12 triangles each; viewers compute the flat
/// normals glTF asks for when a mesh has none).
fn voxel_mesh(
    b: &mut Builder,
    centres: &[Point3<f64>],
    side: f64,
    material: json::Index<json::Material>,
) -> json::Index<json::Mesh> {
    const FACES: [[u32; 3]; 12] = [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    let h = side / 2.0;
    let mut pos = Vec::with_capacity(centres.len() * 8);
    let mut idx = Vec::with_capacity(centres.len() * 36);
    for (i, c) in centres.iter().enumerate() {
        let base = (i * 8) as u32;
        for (dx, dy, dz) in [
            (-h, -h, -h),
            (h, -h, -h),
            (h, h, -h),
            (-h, h, -h),
            (-h, -h, h),
            (h, -h, h),
            (h, h, h),
            (-h, h, h),
        ] {
            pos.push([(c.x + dx) as f32, (c.y + dy) as f32, (c.z + dz) as f32]);
        }
        idx.extend(FACES.iter().flatten().map(|v| base + v));
    }
    let p = b.positions(&pos);
    let indices = b.indices(&idx);
    b.mesh(
        "occupied voxels",
        json::mesh::Mode::Triangles,
        vec![(json::mesh::Semantic::Positions, p)],
        Some(indices),
        Some(material),
    )
}

/// A node with a name, a matrix and optionally a mesh / camera / children.
fn named(name: &str, matrix: Option<[f32; 16]>) -> json::Node {
    json::Node {
        name: Some(name.into()),
        matrix,
        ..Default::default()
    }
}

/// The `.glb` bytes of `scene`. Objects whose class `scene.models` lacks are left out.
pub fn write_glb(scene: &Scene3d) -> Vec<u8> {
    let mut b = Builder::new();
    let solid = b.material("vertex colours", [1.0, 1.0, 1.0, 1.0]);
    let ghost = b.material("estimate (see-through)", [1.0, 1.0, 1.0, GHOST_ALPHA]);
    let line = b.material("camera", [0.1, 0.4, 1.0, 1.0]);
    let grey = b.material("occupied voxels", [0.6, 0.6, 0.6, 1.0]);
    let mut children: Vec<_> = point_cloud_node(&mut b, &scene.points, solid)
        .into_iter()
        .collect();
    for c in &scene.cameras {
        children.push(camera_node(&mut b, c, line));
    }
    children.extend(object_nodes(&mut b, scene, solid, ghost));
    children.extend(voxels_node(&mut b, &scene.voxels, grey));
    let to_gltf = match scene.frame {
        SceneFrame::Camera => opencv_to_gltf(),
        SceneFrame::ZUp => Matrix4::new(
            1.0, 0.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, 0.0, //
            0.0, -1.0, 0.0, 0.0, //
            0.0, 0.0, 0.0, 1.0,
        ),
    };
    let root = b.node(json::Node {
        children: Some(children),
        ..named("scene", Some(column_major(&to_gltf)))
    });
    let s = b.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("morefusion".into()),
        nodes: vec![root],
    });
    b.root.scene = Some(s);
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    b.root.buffers[0].byte_length = USize64(b.bin.len() as u64);
    glb(
        &json::serialize::to_vec(&b.root).expect("a glTF document serialises"),
        &b.bin,
    )
}

/// A glTF camera looks down its -z with y up, the OpenCV camera down +z with y down: a turn of
/// 180 degrees about x takes one to the other (it is its own inverse).
fn opencv_to_gltf() -> Matrix4<f64> {
    Matrix4::from_diagonal(&nalgebra::Vector4::new(1.0, -1.0, -1.0, 1.0))
}

/// The point cloud (thinned to `MAX_SCENE_POINTS`) as one node; none without points.
fn point_cloud_node(
    b: &mut Builder,
    points: &[([f32; 3], [u8; 3])],
    solid: json::Index<json::Material>,
) -> Option<json::Index<json::Node>> {
    let pts = thin(points, MAX_SCENE_POINTS);
    if pts.is_empty() {
        return None;
    }
    let p: Vec<[f32; 3]> = pts.iter().map(|(p, _)| *p).collect();
    let c: Vec<[u8; 3]> = pts.iter().map(|(_, c)| *c).collect();
    let pa = b.positions(&p);
    let ca = b.colors(&c);
    let mesh = b.mesh(
        "point cloud",
        json::mesh::Mode::Points,
        vec![
            (json::mesh::Semantic::Positions, pa),
            (json::mesh::Semantic::Colors(0), ca),
        ],
        None,
        Some(solid),
    );
    Some(b.node(json::Node {
        mesh: Some(mesh),
        ..named("point cloud", None)
    }))
}

/// A camera: the node is the camera's pose turned into glTF's camera convention
/// ([`opencv_to_gltf`]), and the frustum (drawn in the OpenCV frame) a child that turns it back.
fn camera_node(
    b: &mut Builder,
    c: &SceneCamera,
    line: json::Index<json::Material>,
) -> json::Index<json::Node> {
    let flip = opencv_to_gltf();
    let k = &c.intrinsics;
    let cam = b.root.push(json::Camera {
        name: Some(c.name.clone()),
        orthographic: None,
        perspective: Some(json::camera::Perspective {
            aspect_ratio: Some(k.width as f32 / k.height as f32),
            yfov: (2.0 * (k.height as f64 / (2.0 * k.fy)).atan()) as f32,
            zfar: None,
            znear: 0.01,
            extensions: None,
            extras: Default::default(),
        }),
        type_: Valid(json::camera::Type::Perspective),
        extensions: None,
        extras: Default::default(),
    });
    let mesh = frustum(b, k, line);
    let lines = b.node(json::Node {
        mesh: Some(mesh),
        ..named(&format!("{} frustum", c.name), Some(column_major(&flip)))
    });
    b.node(json::Node {
        camera: Some(cam),
        children: Some(vec![lines]),
        ..named(
            &c.name,
            Some(column_major(&(c.cam_to_scene.to_homogeneous() * flip))),
        )
    })
}

/// The objects: one mesh per class and look, shared by the nodes that place it; objects of a
/// class without a model are left out.
fn object_nodes(
    b: &mut Builder,
    scene: &Scene3d,
    solid: json::Index<json::Material>,
    ghost: json::Index<json::Material>,
) -> Vec<json::Index<json::Node>> {
    let mut meshes: BTreeMap<(u32, bool), Option<json::Index<json::Mesh>>> = BTreeMap::new();
    let mut nodes = Vec::new();
    for o in &scene.objects {
        let mesh = *meshes.entry((o.class_id, o.ghost)).or_insert_with(|| {
            let (material, label) = if o.ghost {
                (ghost, "estimate")
            } else {
                (solid, "model")
            };
            class_mesh(b, scene.models, o.class_id, material, label)
        });
        if let Some(mesh) = mesh {
            nodes.push(b.node(json::Node {
                mesh: Some(mesh),
                ..named(&o.name, Some(node_matrix(&o.pose)))
            }));
        }
    }
    nodes
}

/// The occupied voxels (thinned to `MAX_SCENE_VOXELS`) as one node of cubes; none without voxels.
fn voxels_node(
    b: &mut Builder,
    (centres, side): &(Vec<Point3<f64>>, f64),
    grey: json::Index<json::Material>,
) -> Option<json::Index<json::Node>> {
    if centres.is_empty() {
        return None;
    }
    let kept = thin(centres, MAX_SCENE_VOXELS);
    let mesh = voxel_mesh(b, &kept, *side, grey);
    Some(b.node(json::Node {
        mesh: Some(mesh),
        ..named("occupied voxels", None)
    }))
}

/// The GLB container (glTF 2.0 §4.4): header `glTF`, version 2, total length; a JSON chunk
/// padded with spaces and a BIN chunk padded with zeros, each to 4 bytes.
fn glb(json_bytes: &[u8], bin: &[u8]) -> Vec<u8> {
    let pad = |n: usize| n.div_ceil(4) * 4;
    let (jl, bl) = (pad(json_bytes.len()), pad(bin.len()));
    let total = 12 + 8 + jl + if bin.is_empty() { 0 } else { 8 + bl };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(jl as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(json_bytes);
    out.resize(12 + 8 + jl, b' ');
    if !bin.is_empty() {
        out.extend_from_slice(&(bl as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(bin);
        out.resize(total, 0);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn pose(x: f64, angle: f64) -> Pose {
        Pose::from_parts(
            Translation3::new(x, 0.02, 0.7),
            UnitQuaternion::from_euler_angles(angle, -0.5 * angle, 0.3),
        )
    }

    /// The file is a valid glTF 2.0 binary (parsed and validated by the gltf crate), with the
    /// root, the cloud, the camera (and its frustum), one node per object carrying exactly its
    /// pose, and the voxels; the BIN chunk holds every buffer byte.
    #[test]
    fn a_scene_reads_back_with_its_nodes_and_their_poses() {
        let models = ModelSet::procedural();
        let ids = models.class_ids();
        let objects = vec![
            SceneObject {
                name: "instance 1 estimate".into(),
                class_id: ids[0],
                pose: pose(-0.1, 0.4),
                ghost: true,
            },
            SceneObject {
                name: "instance 1 refined".into(),
                class_id: ids[0],
                pose: pose(-0.09, 0.45),
                ghost: false,
            },
            SceneObject {
                name: "instance 2".into(),
                class_id: ids[1],
                pose: pose(0.12, -1.0),
                ghost: false,
            },
        ];
        let scene = Scene3d {
            models: &models,
            frame: SceneFrame::Camera,
            points: (0..1000)
                .map(|i| ([i as f32 * 1e-3, 0.0, 0.8], [200, (i % 256) as u8, 10]))
                .collect(),
            cameras: vec![SceneCamera {
                name: "camera".into(),
                intrinsics: Intrinsics::default(),
                cam_to_scene: Pose::identity(),
            }],
            objects: objects.clone(),
            voxels: (
                vec![Point3::new(0.0, 0.0, 0.5), Point3::new(0.01, 0.0, 0.5)],
                0.01,
            ),
        };
        let bytes = write_glb(&scene);
        assert_eq!(&bytes[..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        let g = gltf::Gltf::from_slice(&bytes).expect("a valid .glb");
        let blob = g.blob.as_ref().expect("a BIN chunk");
        assert!(g.buffers().all(|b| b.length() <= blob.len()));
        let names: Vec<String> = g
            .nodes()
            .map(|n| n.name().unwrap_or("").to_string())
            .collect();
        // scene, cloud, camera + frustum, 3 objects, voxels.
        assert_eq!(g.nodes().count(), 1 + 1 + 2 + 3 + 1, "{names:?}");
        let root = g.default_scene().unwrap().nodes().next().unwrap();
        assert_eq!(root.name(), Some("scene"));
        assert_eq!(root.children().count(), 1 + 1 + 3 + 1);
        for o in &objects {
            let n = g.nodes().find(|n| n.name() == Some(&o.name)).unwrap();
            let gltf::scene::Transform::Matrix { matrix } = n.transform() else {
                panic!("{}: not a matrix", o.name);
            };
            let m = o.pose.to_homogeneous();
            for c in 0..4 {
                for r in 0..4 {
                    assert!(
                        (matrix[c][r] as f64 - m[(r, c)]).abs() < 1e-6,
                        "{} [{r},{c}]",
                        o.name
                    );
                }
            }
            assert!(n.mesh().is_some());
        }
        // The same class's estimate and refinement share no mesh (another material), the
        // refinement and a second refined object of that class would.
        let mesh_of = |name: &str| {
            g.nodes()
                .find(|n| n.name() == Some(name))
                .unwrap()
                .mesh()
                .unwrap()
                .index()
        };
        assert_ne!(
            mesh_of("instance 1 estimate"),
            mesh_of("instance 1 refined")
        );
        let cam = g.nodes().find(|n| n.name() == Some("camera")).unwrap();
        let yfov = cam.camera().map(|c| match c.projection() {
            gltf::camera::Projection::Perspective(p) => p.yfov(),
            _ => 0.0,
        });
        assert!(
            (yfov.unwrap() - 45f32.to_radians()).abs() < 1e-4,
            "{yfov:?}"
        );
    }
}
