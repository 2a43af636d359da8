//! STL files: the convex collision pieces of a YCB-Video models folder (`collision_*.stl`).
//!
//! Binary or ASCII is decided by the size: a binary file is exactly its 84-byte header plus 50
//! bytes per triangle of the count in bytes 80..84. The first bytes cannot decide it, because
//! binary files often begin their free 80-byte header with `solid `, the ASCII keyword. That is
//! also why this is not `stl_io` (0.10): it takes any file that starts with `solid ` for ASCII
//! and does not expose its binary reader.

use std::path::Path;

use nalgebra::Point3;

use crate::error::{DataError, Result};

/// The free header and the triangle count of a binary STL, bytes.
const BINARY_HEADER_BYTES: usize = 84;
/// One triangle of a binary STL (normal, three vertices, attribute count), bytes.
const BINARY_TRIANGLE_BYTES: usize = 50;

/// Reads the vertices of a binary or ASCII STL file, three per triangle in file order
/// (duplicates kept: the convex pieces hulled from them, and so the generated scenes, depend on
/// that order).
pub fn read_stl(path: &Path) -> Result<Vec<Point3<f32>>> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let mut pts = Vec::new();
    let binary_len = |n: usize| BINARY_HEADER_BYTES + BINARY_TRIANGLE_BYTES * n;
    let is_binary = bytes.len() >= BINARY_HEADER_BYTES && {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        binary_len(n) == bytes.len()
    };
    if is_binary {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        for t in 0..n {
            // After the normal's three floats.
            let base = BINARY_HEADER_BYTES + BINARY_TRIANGLE_BYTES * t + 12;
            for v in 0..3 {
                let f = |k: usize| {
                    let o = base + 12 * v + 4 * k;
                    f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]])
                };
                pts.push(Point3::new(f(0), f(1), f(2)));
            }
        }
    } else {
        let text = std::str::from_utf8(&bytes).map_err(|_| {
            DataError::format(
                path,
                "neither a binary STL (size does not match its triangle count) nor ASCII STL",
            )
        })?;
        for line in text.lines() {
            let line = line.trim();
            if let Some(rest) = line.strip_prefix("vertex") {
                let v: Vec<f32> = rest
                    .split_whitespace()
                    .filter_map(|s| s.parse().ok())
                    .collect();
                if v.len() != 3 {
                    return Err(DataError::format(path, format!("bad vertex line `{line}`")));
                }
                pts.push(Point3::new(v[0], v[1], v[2]));
            }
        }
    }
    if pts.len() < 4 || pts.iter().any(|p| !p.coords.iter().all(|v| v.is_finite())) {
        return Err(DataError::format(
            path,
            "STL has fewer than 4 finite vertices: cannot form a convex piece",
        ));
    }
    Ok(pts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A binary STL of `triangles`, its free header starting with `header`.
    fn binary(header: &[u8], triangles: &[[[f32; 3]; 3]]) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b[..header.len()].copy_from_slice(header);
        b.extend((triangles.len() as u32).to_le_bytes());
        for t in triangles {
            b.extend([0f32; 3].iter().flat_map(|f| f.to_le_bytes()));
            for v in t {
                b.extend(v.iter().flat_map(|f| f.to_le_bytes()));
            }
            b.extend([0u8; 2]);
        }
        b
    }

    const TETRA: [[[f32; 3]; 3]; 2] = [
        [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]],
        [[0.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]],
    ];

    fn read(bytes: &[u8]) -> Result<Vec<Point3<f32>>> {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("collision_0.stl");
        std::fs::write(&p, bytes).unwrap();
        read_stl(&p)
    }

    #[test]
    fn a_binary_file_whose_header_says_solid_reads_as_binary_in_file_order() {
        let pts = read(&binary(b"solid exported by a CAD tool", &TETRA)).unwrap();
        let expected: Vec<Point3<f32>> = TETRA
            .iter()
            .flatten()
            .map(|v| Point3::new(v[0], v[1], v[2]))
            .collect();
        assert_eq!(pts, expected);
    }

    #[test]
    fn an_ascii_file_reads_its_vertices() {
        let text = "solid piece\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   \
                    vertex 0.1 0 0\n   vertex 0 0.1 0\n  endloop\n endfacet\n facet normal 1 0 0\n  \
                    outer loop\n   vertex 0 0 0\n   vertex 0 0.1 0\n   vertex 0 0 0.1\n  \
                    endloop\n endfacet\nendsolid piece\n";
        assert_eq!(
            read(text.as_bytes()).unwrap(),
            read(&binary(b"", &TETRA)).unwrap()
        );
    }

    #[test]
    fn bad_files_name_the_file_and_what_is_wrong() {
        // A binary file cut short is neither binary (size) nor text.
        let mut cut = binary(b"", &TETRA);
        cut.truncate(cut.len() - 7);
        cut[90] = 0xff;
        let err = read(&cut).unwrap_err().to_string();
        assert!(
            err.contains("collision_0.stl") && err.contains("neither a binary"),
            "{err}"
        );
        let err = read(b"solid x\nvertex 1 2\nendsolid")
            .unwrap_err()
            .to_string();
        assert!(err.contains("bad vertex line `vertex 1 2`"), "{err}");
        let err = read(&binary(b"", &TETRA[..1])).unwrap_err().to_string();
        assert!(err.contains("fewer than 4 finite vertices"), "{err}");
        let nan = [[[f32::NAN, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]; 2];
        assert!(read(&binary(b"", &nan)).is_err());
    }
}
