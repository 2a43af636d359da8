//! The masked, resized crop of one instance (notes §1.1): the box of its mask resized so the
//! longer side is the crop size and pasted centred, colour bilinear and points nearest.

/// The masked crop of one instance.
#[derive(Debug, Clone)]
pub struct Crop {
    /// Side of the square crop, pixels.
    pub size: usize,
    /// RGB8, `size * size * 3`, black outside the mask and in the padding.
    pub rgb: Vec<u8>,
    /// Camera-frame point per crop pixel; `None` outside the mask, where depth is invalid, and
    /// in the padding.
    pub pcd: Vec<Option<[f32; 3]>>,
}

impl Crop {
    /// Pixels of the crop with a camera-frame point.
    pub fn valid(&self) -> usize {
        self.pcd.iter().filter(|p| p.is_some()).count()
    }
}

/// Tight box of the pixels where `mask` holds: `(y1, x1, y2, x2)`, ends exclusive.
pub fn mask_bbox(
    mask: impl Fn(usize, usize) -> bool,
    width: usize,
    height: usize,
) -> Option<(usize, usize, usize, usize)> {
    let (mut y1, mut x1, mut y2, mut x2) = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..height {
        for x in 0..width {
            if mask(x, y) {
                y1 = y1.min(y);
                x1 = x1.min(x);
                y2 = y2.max(y + 1);
                x2 = x2.max(x + 1);
            }
        }
    }
    (y1 != usize::MAX).then_some((y1, x1, y2, x2))
}

/// Resizes the box `(y1, x1, y2, x2)` of an image so its longer side is `size`, pasted centred on
/// a `size x size` canvas. RGB is bilinear (pixel-centre aligned, as OpenCV), points nearest.
pub fn centerize(
    width: usize,
    rgb: &[u8],
    pcd: &[Option<[f32; 3]>],
    bbox: (usize, usize, usize, usize),
    size: usize,
) -> Crop {
    let (y1, x1, y2, x2) = bbox;
    let (h, w) = ((y2 - y1) as f64, (x2 - x1) as f64);
    let scale = (size as f64 / h).min(size as f64 / w);
    let (nh, nw) = (
        ((h * scale).round() as usize).clamp(1, size),
        ((w * scale).round() as usize).clamp(1, size),
    );
    let (oy, ox) = ((size - nh) / 2, (size - nw) / 2);
    let mut out_rgb = vec![0u8; size * size * 3];
    let mut out_pcd = vec![None; size * size];
    let (sy, sx) = (h / nh as f64, w / nw as f64);
    for y in 0..nh {
        let fy = ((y as f64 + 0.5) * sy - 0.5).clamp(0.0, h - 1.0);
        let y0 = fy as usize; // fy >= 0: truncation is floor
        let wy = fy - y0 as f64;
        let y1b = (y0 + 1).min(h as usize - 1);
        let ny = ((y as f64 * sy) as usize).min(h as usize - 1);
        for x in 0..nw {
            let fx = ((x as f64 + 0.5) * sx - 0.5).clamp(0.0, w - 1.0);
            let x0 = fx as usize;
            let wx = fx - x0 as f64;
            let x1b = (x0 + 1).min(w as usize - 1);
            let o = (oy + y) * size + ox + x;
            for c in 0..3 {
                let px = |yy: usize, xx: usize| rgb[((y1 + yy) * width + x1 + xx) * 3 + c] as f64;
                let v = (px(y0, x0) * (1.0 - wx) + px(y0, x1b) * wx) * (1.0 - wy)
                    + (px(y1b, x0) * (1.0 - wx) + px(y1b, x1b) * wx) * wy;
                out_rgb[o * 3 + c] = (v + 0.5).clamp(0.0, 255.0) as u8;
            }
            let nx = ((x as f64 * sx) as usize).min(w as usize - 1);
            out_pcd[o] = pcd[(y1 + ny) * width + x1 + nx];
        }
    }
    Crop {
        size,
        rgb: out_rgb,
        pcd: out_pcd,
    }
}
