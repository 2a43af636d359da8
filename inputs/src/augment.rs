//! Training augmentation of an instance crop (notes §2.3), seeded: mask truncation on one side
//! plus dropping of mask blobs (then re-cropped and centred again), contrast / hue / saturation /
//! value jitter, Gaussian blur, down-and-up resizing, point dropout and Gaussian point noise.
//! Blob labelling and blur are imageproc's, resizing the image crate's.

use image::imageops::{FilterType, resize};
use image::{GrayImage, Luma, RgbImage};
use imageproc::filter::gaussian_blur_f32;
use imageproc::region_labelling::{Connectivity, connected_components};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::crop::{Crop, centerize, mask_bbox};

/// Augmentation settings; defaults are the authors'.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Augmentation {
    /// Augment at all (`false`: every sample as rendered).
    pub enabled: bool,
    /// Largest truncation of one side, as a fraction of the mask box.
    pub truncate: f64,
    /// Keep the largest blob and a random number of the others.
    pub drop_blobs: bool,
    /// Linear contrast factor range.
    pub contrast: [f64; 2],
    /// Saturation and value factor range.
    pub saturation_value: [f64; 2],
    /// Hue factor range.
    pub hue: [f64; 2],
    /// Gaussian blur sigma range, pixels.
    pub blur_sigma: [f64; 2],
    /// Down-and-up resize factor range.
    pub resize: [f64; 2],
    /// Probability of dropping a point.
    pub point_dropout: f64,
    /// Standard deviation of the point noise, metres.
    pub point_noise: f64,
}

impl Default for Augmentation {
    fn default() -> Self {
        Self {
            enabled: true,
            truncate: 0.25,
            drop_blobs: true,
            contrast: [0.8, 1.2],
            saturation_value: [0.8, 1.2],
            hue: [0.95, 1.05],
            blur_sigma: [0.0, 1.0],
            resize: [0.25, 1.0],
            point_dropout: 0.05,
            point_noise: 0.003,
        }
    }
}

fn uniform(rng: &mut impl Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// Connected components (4-neighbourhood) of a mask: a label per pixel (0 = off) and the size
/// of each label (`sizes[0]` unused), by imageproc's labelling.
fn components(mask: &[bool], size: usize) -> (Vec<u32>, Vec<usize>) {
    let side = size as u32;
    let image = GrayImage::from_fn(side, side, |x, y| {
        Luma([u8::from(mask[(y * side + x) as usize])])
    });
    let label = connected_components(&image, Connectivity::Four, Luma([0u8])).into_raw();
    let mut sizes = vec![0usize; label.iter().max().map_or(1, |&m| m as usize + 1)];
    for &l in label.iter().filter(|&&l| l != 0) {
        sizes[l as usize] += 1;
    }
    (label, sizes)
}

/// Truncates the mask on one random side, keeps the largest blob and a random subset of the
/// others, and re-centres the result. Returns the crop unchanged when nothing would be left.
fn augment_mask(crop: Crop, cfg: &Augmentation, rng: &mut impl Rng) -> Crop {
    let s = crop.size;
    let Some((y1, x1, y2, x2)) = mask_bbox(|x, y| crop.pcd[y * s + x].is_some(), s, s) else {
        return crop;
    };
    let (h, w) = ((y2 - y1) as f64, (x2 - x1) as f64);
    let (mut wy1, mut wx1, mut wy2, mut wx2) = (0usize, 0usize, s, s);
    let cut = rng.random::<f64>() * cfg.truncate;
    match rng.random_range(0..4) {
        0 => wy1 = (cut * h) as usize,
        1 => wy2 = s - (cut * h) as usize,
        2 => wx1 = (cut * w) as usize,
        _ => wx2 = s - (cut * w) as usize,
    }
    let mut mask: Vec<bool> = (0..s * s)
        .map(|i| {
            crop.pcd[i].is_some() && (wy1..wy2).contains(&(i / s)) && (wx1..wx2).contains(&(i % s))
        })
        .collect();
    if cfg.drop_blobs {
        let (label, sizes) = components(&mask, s);
        if sizes.len() > 2 {
            let largest = (1..sizes.len()).max_by_key(|&i| sizes[i]).expect("a blob");
            let mut others: Vec<usize> = (1..sizes.len()).filter(|&i| i != largest).collect();
            let keep_n = rng.random_range(0..=others.len());
            for k in 0..keep_n {
                let j = rng.random_range(k..others.len());
                others.swap(k, j);
            }
            let mut keep = vec![false; sizes.len()];
            keep[largest] = true;
            for &o in &others[..keep_n] {
                keep[o] = true;
            }
            for (m, l) in mask.iter_mut().zip(&label) {
                *m = *m && keep[*l as usize];
            }
        }
    }
    let Some(bbox) = mask_bbox(|x, y| mask[y * s + x], s, s) else {
        return crop;
    };
    let mut rgb = crop.rgb;
    let mut pcd = crop.pcd;
    for i in 0..s * s {
        if !mask[i] {
            rgb[i * 3..i * 3 + 3].fill(0);
            pcd[i] = None;
        }
    }
    centerize(s, &rgb, &pcd, bbox, s)
}

fn rgb_to_hsv(r: f64, g: f64, b: f64) -> (f64, f64, f64) {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else if max == r {
        ((g - b) / d).rem_euclid(6.0) / 6.0
    } else if max == g {
        ((b - r) / d + 2.0) / 6.0
    } else {
        ((r - g) / d + 4.0) / 6.0
    };
    (h, if max == 0.0 { 0.0 } else { d / max }, max)
}

/// HSV (each in [0, 1]) to RGB in [0, 1].
pub fn hsv_to_rgb(h: f64, s: f64, v: f64) -> (f64, f64, f64) {
    let h6 = h.rem_euclid(1.0) * 6.0;
    let i = h6 as i32 as f64; // h6 in [0, 6)
    let f = h6 - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - f * s), v * (1.0 - (1.0 - f) * s));
    match i as i32 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    }
}

/// Gaussian blur of an RGB8 square image (imageproc's separable filter); sigma below 0.1
/// pixels leaves it as it is.
fn blur(rgb: &mut [u8], size: usize, sigma: f64) {
    if sigma < 0.1 {
        return;
    }
    let image = rgb_image(rgb, size);
    rgb.copy_from_slice(gaussian_blur_f32(&image, sigma as f32).as_raw());
}

/// Bilinear (triangle-filter) resize of a square RGB8 image from `from` to `to` pixels per side.
fn resize_rgb(rgb: &[u8], from: usize, to: usize) -> Vec<u8> {
    let side = to as u32;
    resize(&rgb_image(rgb, from), side, side, FilterType::Triangle).into_raw()
}

/// The square RGB8 image of `rgb` (row-major, `size` pixels per side).
fn rgb_image(rgb: &[u8], size: usize) -> RgbImage {
    RgbImage::from_raw(size as u32, size as u32, rgb.to_vec())
        .expect("a crop holds size x size RGB pixels")
}

/// A pair of independent standard normal samples (Box-Muller).
fn normal_pair(rng: &mut impl Rng) -> (f64, f64) {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// Applies the augmentation (mask, then RGB, then points) to a crop.
pub fn augment_crop(crop: Crop, cfg: &Augmentation, rng: &mut impl Rng) -> Crop {
    if !cfg.enabled {
        return crop;
    }
    let mut crop = augment_mask(crop, cfg, rng);
    let s = crop.size;
    // Colour.
    let contrast = uniform(rng, cfg.contrast);
    let (sat, val, hue) = (
        uniform(rng, cfg.saturation_value),
        uniform(rng, cfg.saturation_value),
        uniform(rng, cfg.hue),
    );
    for px in crop.rgb.chunks_exact_mut(3) {
        let c = [px[0], px[1], px[2]]
            .map(|v| ((v as f64 - 128.0) * contrast + 128.0).clamp(0.0, 255.0) / 255.0);
        let (h, sv, v) = rgb_to_hsv(c[0], c[1], c[2]);
        let (r, g, b) = hsv_to_rgb(h * hue, (sv * sat).min(1.0), (v * val).min(1.0));
        px.copy_from_slice(&[r, g, b].map(|x| (x * 255.0 + 0.5).clamp(0.0, 255.0) as u8));
    }
    blur(&mut crop.rgb, s, uniform(rng, cfg.blur_sigma));
    let f = uniform(rng, cfg.resize);
    let small = ((s as f64 * f).round() as usize).clamp(1, s);
    if small < s {
        crop.rgb = resize_rgb(&resize_rgb(&crop.rgb, s, small), small, s);
    }
    // Points.
    for p in crop.pcd.iter_mut() {
        if p.is_some() && rng.random::<f64>() < cfg.point_dropout {
            *p = None;
        }
        if let Some(q) = p {
            let (a, b) = normal_pair(rng);
            let (c, _) = normal_pair(rng);
            q[0] += (a * cfg.point_noise) as f32;
            q[1] += (b * cfg.point_noise) as f32;
            q[2] += (c * cfg.point_noise) as f32;
        }
    }
    crop
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn blob_crop() -> Crop {
        let s = 64;
        let inside = |x: usize, y: usize| {
            ((10..40).contains(&x) && (10..50).contains(&y))
                || ((50..58).contains(&x) && (5..12).contains(&y))
        };
        Crop {
            size: s,
            rgb: (0..s * s)
                .flat_map(|i| {
                    if inside(i % s, i / s) {
                        [180, 90, 40]
                    } else {
                        [0; 3]
                    }
                })
                .collect(),
            pcd: (0..s * s)
                .map(|i| inside(i % s, i / s).then_some([0.0, 0.0, 0.5]))
                .collect(),
        }
    }

    #[test]
    fn same_seed_same_augmentation() {
        let cfg = Augmentation::default();
        let a = augment_crop(
            blob_crop(),
            &cfg,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(4),
        );
        let b = augment_crop(
            blob_crop(),
            &cfg,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(4),
        );
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(a.pcd, b.pcd);
        let c = augment_crop(
            blob_crop(),
            &cfg,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(5),
        );
        assert_ne!(a.pcd, c.pcd);
        // Points moved by the noise, about 3 mm.
        let dz: Vec<f64> = a
            .pcd
            .iter()
            .flatten()
            .map(|p| (p[2] - 0.5) as f64)
            .collect();
        let sd = (dz.iter().map(|d| d * d).sum::<f64>() / dz.len() as f64).sqrt();
        assert!(sd > 0.002 && sd < 0.004, "{sd}");
        // Disabled is the identity.
        let off = Augmentation {
            enabled: false,
            ..cfg
        };
        let d = augment_crop(
            blob_crop(),
            &off,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(4),
        );
        assert_eq!(d.rgb, blob_crop().rgb);
    }

    #[test]
    fn blobs_blur_and_resize_known_values() {
        let c = blob_crop();
        let mask: Vec<bool> = c.pcd.iter().map(|p| p.is_some()).collect();
        let (label, sizes) = components(&mask, c.size);
        let mut blobs = sizes[1..].to_vec();
        blobs.sort_unstable();
        // 8 x 7 and 30 x 40 pixels.
        assert_eq!(blobs, vec![56, 1200]);
        assert!(label.iter().zip(&mask).all(|(l, m)| (*l != 0) == *m));
        // A flat image stays flat under blur and resize.
        let mut flat = vec![77u8; 16 * 16 * 3];
        blur(&mut flat, 16, 1.0);
        assert!(flat.iter().all(|&v| v == 77));
        assert_eq!(resize_rgb(&flat, 16, 4), vec![77u8; 4 * 4 * 3]);
        // Blur spreads a bright pixel to its neighbours.
        let mut dot = vec![0u8; 9 * 9 * 3];
        dot[(4 * 9 + 4) * 3] = 255;
        blur(&mut dot, 9, 1.0);
        assert!(dot[(4 * 9 + 4) * 3] < 255 && dot[(4 * 9 + 5) * 3] > 0);
        assert_eq!(dot[(4 * 9 + 4) * 3 + 1], 0);
    }

    #[test]
    fn hsv_roundtrip() {
        for c in [(0.2, 0.5, 0.9), (0.9, 0.1, 0.1), (0.3, 0.3, 0.3)] {
            let (h, s, v) = rgb_to_hsv(c.0, c.1, c.2);
            let (r, g, b) = hsv_to_rgb(h, s, v);
            assert!((r - c.0).abs() < 1e-9 && (g - c.1).abs() < 1e-9 && (b - c.2).abs() < 1e-9);
        }
    }
}
