//! PNG reading and writing of the dataset's images (RGB8, 16-bit depth and labels), with
//! errors that name the file and the expected layout.

use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};

use crate::error::{DataError, Result};

/// An image read from disk: size and row-major samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<T> {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Row-major samples (channels interleaved).
    pub data: Vec<T>,
}

fn encode(width: u32, height: u32, bytes: &[u8], color: ExtendedColorType) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Sub)
        .write_image(bytes, width, height, color)
        .map_err(|e| DataError::invalid(format!("PNG encoding failed: {e}")))?;
    Ok(out)
}

/// Encodes RGB8 as PNG bytes.
pub fn encode_rgb(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>> {
    encode(width, height, rgb, ExtendedColorType::Rgb8)
}

/// Encodes 16-bit grey as PNG bytes.
pub fn encode_u16(width: u32, height: u32, data: &[u16]) -> Result<Vec<u8>> {
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_ne_bytes()).collect();
    encode(width, height, &bytes, ExtendedColorType::L16)
}

fn open(path: &Path) -> Result<image::DynamicImage> {
    if !path.exists() {
        return Err(DataError::format(path, "file not found"));
    }
    image::open(path).map_err(|e| DataError::format(path, format!("cannot decode image: {e}")))
}

/// Reads an 8-bit RGB (or RGBA, alpha dropped) PNG.
pub fn read_rgb(path: &Path) -> Result<Image<u8>> {
    let img = open(path)?;
    let rgb = img.to_rgb8();
    Ok(Image {
        width: rgb.width(),
        height: rgb.height(),
        data: rgb.into_raw(),
    })
}

/// Reads a single-channel 16-bit PNG (depth); any other layout is an error.
pub fn read_u16(path: &Path) -> Result<Image<u16>> {
    match open(path)? {
        image::DynamicImage::ImageLuma16(img) => Ok(Image {
            width: img.width(),
            height: img.height(),
            data: img.into_raw(),
        }),
        other => Err(DataError::format(
            path,
            format!(
                "expected a single-channel 16-bit PNG, found {:?}",
                other.color()
            ),
        )),
    }
}

/// Reads a single-channel 8- or 16-bit PNG (label images) as u16.
pub fn read_label(path: &Path) -> Result<Image<u16>> {
    match open(path)? {
        image::DynamicImage::ImageLuma16(img) => Ok(Image {
            width: img.width(),
            height: img.height(),
            data: img.into_raw(),
        }),
        image::DynamicImage::ImageLuma8(img) => Ok(Image {
            width: img.width(),
            height: img.height(),
            data: img.into_raw().into_iter().map(u16::from).collect(),
        }),
        other => Err(DataError::format(
            path,
            format!(
                "expected a single-channel 8- or 16-bit label PNG, found {:?}",
                other.color()
            ),
        )),
    }
}

/// Reads an image file as an RGB8 texture.
pub fn load_texture(path: &Path) -> Result<crate::mesh::Texture> {
    let img = image::open(path)
        .map_err(|e| DataError::format(path, format!("cannot read texture image: {e}")))?;
    let rgb = img.to_rgb8();
    Ok(crate::mesh::Texture {
        width: rgb.width(),
        height: rgb.height(),
        data: rgb.into_raw(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn u16_roundtrip_and_wrong_depth_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        let data: Vec<u16> = (0..12).map(|i| i * 5000 + 1).collect();
        std::fs::write(&p, encode_u16(4, 3, &data).unwrap()).unwrap();
        assert_eq!(read_u16(&p).unwrap().data, data);
        let q = dir.path().join("c.png");
        std::fs::write(&q, encode_rgb(2, 1, &[1, 2, 3, 4, 5, 6]).unwrap()).unwrap();
        let err = read_u16(&q).unwrap_err().to_string();
        assert!(err.contains("c.png") && err.contains("16-bit"), "{err}");
        assert!(
            read_u16(&dir.path().join("missing.png"))
                .unwrap_err()
                .to_string()
                .contains("not found")
        );
    }
}
