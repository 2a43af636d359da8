//! Pictures for people: depth colour maps, label colours, pose axes drawn on images, and
//! contact sheets of a generated scene.

use std::path::Path;

use nalgebra::Point3;

use morefusion_data::error::Result;
use morefusion_data::format;
use morefusion_data::geometry::{Intrinsics, Pose};
use morefusion_data::imageio;

/// An RGB8 canvas.
#[derive(Debug, Clone)]
pub struct Canvas {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB8 pixels, row-major, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl Canvas {
    /// A canvas of one colour.
    pub fn new(width: u32, height: u32, fill: [u8; 3]) -> Self {
        Self {
            width,
            height,
            rgb: fill
                .iter()
                .copied()
                .cycle()
                .take((width * height * 3) as usize)
                .collect(),
        }
    }

    /// Sets a pixel; points outside the canvas are ignored.
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let i = ((y as u32 * self.width + x as u32) * 3) as usize;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A line `thickness` pixels wide (Bresenham with a square brush).
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3], thickness: i64) {
        let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as i64).clamp(1, 10_000);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (
                (a.0 + (b.0 - a.0) * t).round() as i64,
                (a.1 + (b.1 - a.1) * t).round() as i64,
            );
            for dx in -(thickness / 2)..=thickness / 2 {
                for dy in -(thickness / 2)..=thickness / 2 {
                    self.put(x + dx, y + dy, c);
                }
            }
        }
    }

    /// Copies `src` scaled by 1/`factor` (box filter) with its top-left at `(x0, y0)`.
    pub fn blit_downscaled(&mut self, src: &Canvas, factor: u32, x0: u32, y0: u32) {
        let (w, h) = (src.width / factor, src.height / factor);
        for y in 0..h {
            for x in 0..w {
                let mut acc = [0u32; 3];
                for dy in 0..factor {
                    for dx in 0..factor {
                        let i = (((y * factor + dy) * src.width + x * factor + dx) * 3) as usize;
                        for (c, a) in acc.iter_mut().enumerate() {
                            *a += src.rgb[i + c] as u32;
                        }
                    }
                }
                let n = factor * factor;
                self.put((x0 + x) as i64, (y0 + y) as i64, acc.map(|v| (v / n) as u8));
            }
        }
    }

    /// Writes the canvas as a PNG atomically (a temporary file, then a rename).
    pub fn save_png(&self, path: &Path) -> Result<()> {
        format::write_atomic(
            path,
            &imageio::encode_rgb(self.width, self.height, &self.rgb)?,
        )
    }
}

/// Turbo-like colour map of `t` in [0, 1] (blue - green - yellow - red).
pub fn colormap(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        [48, 18, 59],
        [40, 120, 240],
        [30, 210, 160],
        [160, 250, 60],
        [250, 190, 40],
        [220, 60, 20],
        [122, 4, 3],
    ];
    let x = t * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = (stops[i][k] as f64 * (1.0 - f) + stops[i + 1][k] as f64 * f) as u8;
    }
    c
}

/// A distinct colour per label value (0 = black).
pub fn label_color(label: u16) -> [u8; 3] {
    if label == 0 {
        return [0, 0, 0];
    }
    let h = (label as f64 * 0.618_033_988_75).fract();
    hsv(h, 0.75, 0.95)
}

fn hsv(h: f64, s: f64, v: f64) -> [u8; 3] {
    let (r, g, b) = morefusion_inputs::augment::hsv_to_rgb(h, s, v);
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

/// Depth (metres, 0 = none) as a colour image; the range is taken from the valid pixels.
pub fn depth_image(width: u32, height: u32, depth: &[f32]) -> Canvas {
    let valid: Vec<f32> = depth.iter().copied().filter(|d| *d > 0.0).collect();
    let lo = valid.iter().copied().fold(f32::MAX, f32::min);
    let hi = valid.iter().copied().fold(f32::MIN, f32::max);
    let span = (hi - lo).max(1e-6);
    let rgb = depth
        .iter()
        .flat_map(|&d| {
            if d > 0.0 {
                colormap(((d - lo) / span) as f64)
            } else {
                [0, 0, 0]
            }
        })
        .collect();
    Canvas { width, height, rgb }
}

/// Label image as colours.
pub fn label_image(width: u32, height: u32, label: &[u16]) -> Canvas {
    Canvas {
        width,
        height,
        rgb: label.iter().flat_map(|&l| label_color(l)).collect(),
    }
}

/// Draws the x (red), y (green) and z (blue) axes of an object at `pose` (`T_obj2cam`),
/// `length` metres long.
pub fn draw_axes(canvas: &mut Canvas, intr: &Intrinsics, pose: &Pose, length: f64) {
    let o = intr.project(&(pose * Point3::origin()));
    for (axis, c) in [(0, [255, 40, 40]), (1, [40, 230, 40]), (2, [60, 90, 255])] {
        let mut tip = Point3::origin();
        tip[axis] = length;
        if let (Some(a), Some(b)) = (o, intr.project(&(pose * tip))) {
            canvas.line(a, b, c, 3);
        }
    }
}

/// A contact sheet of frames (of any dataset layout): one row per frame, colour with the
/// ground-truth pose axes of the instances in view, depth, labels, each at half resolution.
pub fn frames_contact_sheet(
    frames: &[morefusion_data::frame::Frame],
    axis_length: impl Fn(u32) -> f64,
) -> Canvas {
    let rows: Vec<[Canvas; 3]> = frames
        .iter()
        .map(|f| {
            let (w, h) = (f.width(), f.height());
            let mut c = Canvas {
                width: w,
                height: h,
                rgb: f.rgb.clone(),
            };
            for inst in f
                .instances
                .iter()
                .filter(|i| i.class_id > 0 && i.visibility.is_none_or(|v| v > 0.0))
            {
                draw_axes(
                    &mut c,
                    &f.intrinsics,
                    &inst.cad_to_cam,
                    axis_length(inst.class_id),
                );
            }
            [c, depth_image(w, h, &f.depth), label_image(w, h, &f.label)]
        })
        .collect();
    sheet_of_rows(&rows)
}

/// Rows of (colour, depth, label) images at half size on a white sheet.
fn sheet_of_rows(rows: &[[Canvas; 3]]) -> Canvas {
    let (tw, th) = rows
        .first()
        .map(|r| (r[0].width / 2, r[0].height / 2))
        .unwrap_or((1, 1));
    let gap = 4;
    let mut sheet = Canvas::new(
        3 * tw + 4 * gap,
        rows.len() as u32 * (th + gap) + gap,
        [255, 255, 255],
    );
    for (r, row) in rows.iter().enumerate() {
        for (k, img) in row.iter().enumerate() {
            sheet.blit_downscaled(
                img,
                2,
                gap + k as u32 * (tw + gap),
                gap + r as u32 * (th + gap),
            );
        }
    }
    sheet
}

/// Renders every model of a set alone from two viewpoints (front and back), in a grid with one
/// column pair per class: for checking shapes, textures and asymmetry by eye.
pub fn models_sheet(models: &morefusion_data::models::ModelSet) -> Canvas {
    use morefusion_data::render::{Light, RenderObject, render};
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    let tile = 160u32;
    let cols = 6u32;
    let list: Vec<_> = models.iter().collect();
    let rows = (list.len() as u32 * 2).div_ceil(cols);
    let mut sheet = Canvas::new(cols * tile, rows * tile, [255, 255, 255]);
    for (i, m) in list.iter().enumerate() {
        let diag = m.diagonal();
        let intr = Intrinsics {
            fx: 200.0,
            fy: 200.0,
            cx: tile as f64 / 2.0,
            cy: tile as f64 / 2.0,
            width: tile,
            height: tile,
        };
        let dist = diag * 200.0 / (tile as f64 * 0.8);
        for side in 0..2 {
            let base = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -2.2)
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.6);
            let rot = if side == 0 {
                base
            } else {
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI) * base
            };
            let centre = m.aabb().center().coords;
            let pose = Pose::from_parts(Translation3::new(0.0, 0.0, dist), rot)
                * Pose::translation(-centre.x, -centre.y, -centre.z);
            let out = render(
                &intr,
                &[RenderObject {
                    mesh: &m.mesh,
                    pose,
                    instance_id: 1,
                }],
                None,
                &Light::default(),
            );
            let mut c = Canvas {
                width: tile,
                height: tile,
                rgb: out.rgb,
            };
            for (p, l) in out.label.iter().enumerate() {
                if *l == 0 {
                    c.rgb[p * 3..p * 3 + 3].copy_from_slice(&[235, 235, 235]);
                }
            }
            let k = (2 * i + side) as u32;
            let (x0, y0) = ((k % cols) * tile, (k / cols) * tile);
            sheet.blit_downscaled(&c, 1, x0, y0);
        }
    }
    sheet
}

/// A picture of what the network gets for one sample. Top row: the crop with the sampled points
/// (green dots), the four-state middle slice across z (self red, other blue, free light green,
/// unknown grey), and projections along the camera z axis of self, other and free. Bottom row
/// (when built): projections of the full target, other-targets and background solids.
pub fn sample_sheet(s: &morefusion_inputs::sample::Sample) -> Canvas {
    let tile = 256u32;
    let d = s.grid.dim;
    let rows = if s.full.is_some() { 2 } else { 1 };
    let mut sheet = Canvas::new(5 * tile + 6 * 4, rows * (tile + 4) + 4, [255, 255, 255]);
    let at = |col: u32, row: u32| (4 + col * (tile + 4), 4 + row * (tile + 4));
    // Crop and points.
    let size = s.crop.size as u32;
    let mut crop = Canvas {
        width: size,
        height: size,
        rgb: s.crop.rgb.clone(),
    };
    for &p in &s.pixels {
        let (x, y) = ((p % size) as i64, (p / size) as i64);
        crop.put(x, y, [0, 255, 0]);
    }
    let (x0, y0) = at(0, 0);
    for y in 0..tile.min(size) {
        for x in 0..tile.min(size) {
            let i = ((y * size + x) * 3) as usize;
            sheet.put(
                (x0 + x) as i64,
                (y0 + y) as i64,
                [crop.rgb[i], crop.rgb[i + 1], crop.rgb[i + 2]],
            );
        }
    }
    let scale = tile as usize / d;
    let mut draw_grid = |col: u32, row: u32, colour: &dyn Fn(usize, usize) -> [u8; 3]| {
        let (x0, y0) = at(col, row);
        for gy in 0..d {
            for gx in 0..d {
                let c = colour(gx, gy);
                for dy in 0..scale {
                    for dx in 0..scale {
                        sheet.put(
                            (x0 as usize + gx * scale + dx) as i64,
                            (y0 as usize + gy * scale + dy) as i64,
                            c,
                        );
                    }
                }
            }
        }
    };
    let idx = |x: usize, y: usize, z: usize| (x * d + y) * d + z;
    let o = &s.observed;
    let unknown = o.unknown();
    draw_grid(1, 0, &|x, y| {
        let i = idx(x, y, d / 2);
        if o.target[i] {
            [220, 40, 40]
        } else if o.nontarget[i] {
            [40, 80, 220]
        } else if o.free[i] {
            [190, 240, 190]
        } else if unknown[i] {
            [150, 150, 150]
        } else {
            [0, 0, 0]
        }
    });
    let project = |g: &[bool], x: usize, y: usize| (0..d).filter(|&z| g[idx(x, y, z)]).count();
    let shade = |n: usize, base: [u8; 3]| {
        if n == 0 {
            [250, 250, 250]
        } else {
            let t = (n as f64 / d as f64).sqrt().min(1.0);
            base.map(|c| (255.0 - (255.0 - c as f64) * (0.35 + 0.65 * t)) as u8)
        }
    };
    draw_grid(2, 0, &|x, y| shade(project(&o.target, x, y), [220, 40, 40]));
    draw_grid(3, 0, &|x, y| {
        shade(project(&o.nontarget, x, y), [40, 80, 220])
    });
    draw_grid(4, 0, &|x, y| shade(project(&o.free, x, y), [30, 160, 30]));
    if let Some(f) = &s.full {
        let others: Vec<bool> = f.nontarget.iter().map(|&l| l != 0).collect();
        draw_grid(2, 1, &|x, y| shade(project(&f.target, x, y), [200, 30, 30]));
        draw_grid(3, 1, &|x, y| shade(project(&others, x, y), [30, 60, 200]));
        draw_grid(4, 1, &|x, y| {
            shade(project(&f.background, x, y), [120, 90, 40])
        });
    }
    sheet
}

/// Objects drawn over an image at given poses: each model rendered (shaded, textured) and
/// blended 60 / 40 over `rgb`, with its silhouette outlined in `colors[i]` and its axes drawn.
pub fn pose_overlay(
    intr: &Intrinsics,
    rgb: &[u8],
    objects: &[(&morefusion_data::mesh::Mesh, Pose)],
    colors: &[[u8; 3]],
) -> Canvas {
    let (w, h) = (intr.width, intr.height);
    let mut canvas = Canvas {
        width: w,
        height: h,
        rgb: rgb.to_vec(),
    };
    let render_objects: Vec<morefusion_data::render::RenderObject> = objects
        .iter()
        .enumerate()
        .map(|(i, (mesh, pose))| morefusion_data::render::RenderObject {
            mesh,
            pose: *pose,
            instance_id: i as u16 + 1,
        })
        .collect();
    let out = morefusion_data::render::render(
        intr,
        &render_objects,
        None,
        &morefusion_data::render::Light::default(),
    );
    for i in 0..(w * h) as usize {
        if out.label[i] > 0 {
            for c in 0..3 {
                canvas.rgb[i * 3 + c] =
                    (0.6 * out.rgb[i * 3 + c] as f64 + 0.4 * rgb[i * 3 + c] as f64) as u8;
            }
        }
    }
    let (wi, hi) = (w as i64, h as i64);
    for y in 0..hi {
        for x in 0..wi {
            let l = out.label[(y * wi + x) as usize];
            if l == 0 {
                continue;
            }
            let edge = [(-1, 0), (1, 0), (0, -1), (0, 1)].iter().any(|(dx, dy)| {
                let (nx, ny) = (x + dx, y + dy);
                nx < 0 || ny < 0 || nx >= wi || ny >= hi || out.label[(ny * wi + nx) as usize] != l
            });
            if edge {
                let c = colors[(l as usize - 1) % colors.len().max(1)];
                for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
                    canvas.put(x + dx, y + dy, c);
                }
            }
        }
    }
    for (_, pose) in objects {
        draw_axes(&mut canvas, intr, pose, 0.05);
    }
    canvas
}

#[cfg(test)]
mod tests {
    use super::*;
    use morefusion_data::geometry::Intrinsics;
    use morefusion_data::imageio::read_rgb;
    use morefusion_data::models::ModelSet;
    use nalgebra::{Translation3, UnitQuaternion};

    const GREY: [u8; 3] = [90, 90, 90];

    /// Whether `image` has `color` within `r` pixels of `(x, y)`.
    fn near(
        image: &morefusion_data::imageio::Image<u8>,
        (x, y): (f64, f64),
        color: [u8; 3],
        r: i64,
    ) -> bool {
        (-r..=r).any(|dy| {
            (-r..=r).any(|dx| {
                let (u, v) = (x.round() as i64 + dx, y.round() as i64 + dy);
                u >= 0
                    && v >= 0
                    && (u as u32) < image.width
                    && (v as u32) < image.height
                    && image.data[((v as u32 * image.width + u as u32) * 3) as usize..][..3]
                        == color
            })
        })
    }

    #[test]
    fn an_overlay_png_draws_the_model_and_its_axes_where_the_pose_projects() {
        let intr = Intrinsics::from_rows(
            &[[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]],
            320,
            240,
        )
        .unwrap();
        let models = ModelSet::from_option(None).unwrap();
        let model = models.iter().next().unwrap();
        let pose = Pose::from_parts(
            Translation3::new(0.03, -0.02, 0.6),
            UnitQuaternion::from_euler_angles(0.4, -0.3, 0.8),
        );
        let background: Vec<u8> = GREY.repeat(320 * 240);
        let canvas = pose_overlay(&intr, &background, &[(&model.mesh, pose)], &[[250, 200, 0]]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("overlay.png");
        canvas.save_png(&path).unwrap();
        let image = read_rgb(&path).unwrap();
        assert_eq!((image.width, image.height), (320, 240));
        // Each axis tip (5 cm along the object's x, y, z) drawn in its colour where it projects.
        for (axis, color) in [(0, [255, 40, 40]), (1, [40, 230, 40]), (2, [60, 90, 255])] {
            let mut tip = Point3::origin();
            tip[axis] = 0.05;
            let at = intr.project(&(pose * tip)).unwrap();
            assert!(
                near(&image, at, color, 2),
                "axis {axis} not drawn at {at:?}"
            );
            // ... and not somewhere else: the tip of the mirrored axis is not that colour.
            let mut back = Point3::origin();
            back[axis] = -0.05;
            let away = intr.project(&(pose * back)).unwrap();
            assert!(
                !near(&image, away, color, 1),
                "axis {axis} drawn at {away:?}"
            );
        }
        // The model is blended over the background around its origin's projection, the
        // silhouette outlined, the corners left as they were.
        let centre = intr.project(&(pose * Point3::origin())).unwrap();
        let changed = |(x, y): (f64, f64)| {
            let i = ((y as u32 * 320 + x as u32) * 3) as usize;
            image.data[i..i + 3] != GREY
        };
        assert!(changed((centre.0 + 3.0, centre.1 + 3.0)));
        assert!(!changed((2.0, 2.0)) && !changed((317.0, 237.0)));
        assert!(
            image.data.chunks_exact(3).any(|p| p == [250, 200, 0]),
            "no outline"
        );
    }
}
