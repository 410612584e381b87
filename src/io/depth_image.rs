//! Depth images on disk: 16-bit PNG in millimetres (0 = no data), as RealSense and Kinect tools write,
//! and 32-bit float TIFF in metres (NaN = no data), lossless.

use super::{write_atomic, IoError};
use crate::depth::DepthMap;
use std::path::Path;

/// The largest depth a 16-bit millimetre PNG holds, m.
pub const PNG_MAX_DEPTH_M: f64 = 65.535;

/// Encodes a depth map as a 16-bit grayscale PNG in millimetres (rounded; no data and depths beyond
/// 65.535 m become 0).
pub fn encode_png_mm(map: &DepthMap) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, map.width, map.height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        // Fast deflate: a VGA depth image in a few milliseconds instead of tens, for files about
        // a fifth larger.
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().map_err(|e| e.to_string())?;
        let mut bytes = Vec::with_capacity(map.data.len() * 2);
        for &z in &map.data {
            let mm = if z.is_finite() && z > 0.0 && (z as f64) <= PNG_MAX_DEPTH_M {
                (z as f64 * 1000.0).round() as u16
            } else {
                0
            };
            bytes.extend_from_slice(&mm.to_be_bytes());
        }
        w.write_image_data(&bytes).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Decodes a 16-bit (or 8-bit) grayscale PNG in millimetres.
pub fn decode_png_mm(bytes: &[u8]) -> Result<DepthMap, String> {
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec
        .read_info()
        .map_err(|e| format!("not a readable PNG: {e}"))?;
    let info = reader.info();
    let (w, h) = (info.width, info.height);
    if w == 0 || h == 0 {
        return Err("the PNG has no pixels".into());
    }
    let (color, depth) = reader.output_color_type();
    if color != png::ColorType::Grayscale {
        return Err(format!(
            "a depth PNG must be single-channel grayscale (16-bit, millimetres); this one is {color:?}"
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "the PNG is too large".to_string())?;
    let mut buf = vec![0; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("corrupt PNG data: {e}"))?;
    let buf = &buf[..frame.buffer_size()];
    let n = w as usize * h as usize;
    let data: Vec<f32> = match depth {
        png::BitDepth::Sixteen => buf
            .chunks_exact(2)
            .take(n)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .map(|mm| {
                if mm == 0 {
                    f32::NAN
                } else {
                    mm as f32 / 1000.0
                }
            })
            .collect(),
        png::BitDepth::Eight => buf
            .iter()
            .take(n)
            .map(|&mm| {
                if mm == 0 {
                    f32::NAN
                } else {
                    mm as f32 / 1000.0
                }
            })
            .collect(),
        other => {
            return Err(format!(
                "unsupported PNG bit depth {other:?}: use 16-bit millimetres"
            ))
        }
    };
    if data.len() != n {
        return Err("the PNG's pixel data is truncated".into());
    }
    Ok(DepthMap {
        width: w,
        height: h,
        data,
    })
}

/// Encodes a depth map as a 32-bit float grayscale TIFF in metres (NaN = no data).
pub fn encode_tiff_m(map: &DepthMap) -> Result<Vec<u8>, String> {
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut enc = tiff::encoder::TiffEncoder::new(&mut out).map_err(|e| e.to_string())?;
        enc.write_image::<tiff::encoder::colortype::Gray32Float>(map.width, map.height, &map.data)
            .map_err(|e| e.to_string())?;
    }
    Ok(out.into_inner())
}

/// Decodes a 32-bit float grayscale TIFF in metres.
pub fn decode_tiff_m(bytes: &[u8]) -> Result<DepthMap, String> {
    let mut dec = tiff::decoder::Decoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| format!("not a readable TIFF: {e}"))?;
    let (w, h) = dec.dimensions().map_err(|e| format!("corrupt TIFF: {e}"))?;
    if w == 0 || h == 0 {
        return Err("the TIFF has no pixels".into());
    }
    let img = dec
        .read_image()
        .map_err(|e| format!("corrupt TIFF data: {e}"))?;
    let data =
        match img {
            tiff::decoder::DecodingResult::F32(v) => v,
            tiff::decoder::DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
            _ => return Err(
                "a depth TIFF must hold 32-bit floats in metres (for 16-bit millimetres use PNG)"
                    .into(),
            ),
        };
    if data.len() != w as usize * h as usize {
        return Err(format!(
            "the TIFF holds {} values for {w}x{h} pixels: it must be single-channel",
            data.len()
        ));
    }
    Ok(DepthMap {
        width: w,
        height: h,
        data: data
            .into_iter()
            .map(|z| {
                if z.is_finite() && z > 0.0 {
                    z
                } else {
                    f32::NAN
                }
            })
            .collect(),
    })
}

/// Reads a depth image: `.png` (16-bit mm) or `.tif`/`.tiff` (32-bit float m).
pub fn read_depth(path: &Path) -> Result<DepthMap, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, format!("cannot read: {e}")))?;
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let r = match ext.as_str() {
        "png" => decode_png_mm(&bytes),
        "tif" | "tiff" => decode_tiff_m(&bytes),
        _ => Err(format!(
            "unknown depth image type `.{ext}`: use .png (16-bit millimetres) or .tiff (32-bit float metres)"
        )),
    };
    r.map_err(|m| IoError::new(path, m))
}

/// A depth image's file bytes for `path`'s extension: `.png` (16-bit millimetres) or `.tiff`
/// (32-bit float metres).
pub fn encode_depth(path: &Path, map: &DepthMap) -> Result<Vec<u8>, IoError> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "png" => encode_png_mm(map),
        "tif" | "tiff" => encode_tiff_m(map),
        _ => Err(format!("unknown depth image type `.{ext}`")),
    }
    .map_err(|m| IoError::new(path, m))
}

/// Writes a depth image by extension, atomically.
pub fn write_depth(path: &Path, map: &DepthMap) -> Result<(), IoError> {
    write_atomic(path, &encode_depth(path, map)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> DepthMap {
        let mut m = DepthMap::empty(5, 3);
        for (i, z) in m.data.iter_mut().enumerate() {
            *z = 0.3 + 0.1234567 * i as f32;
        }
        m.data[4] = f32::NAN;
        m
    }

    #[test]
    fn tiff_is_lossless() {
        let m = map();
        let back = decode_tiff_m(&encode_tiff_m(&m).unwrap()).unwrap();
        assert_eq!(back.width, 5);
        for (a, b) in m.data.iter().zip(&back.data) {
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
        }
    }

    #[test]
    fn png_rounds_to_millimetres_and_keeps_holes() {
        let m = map();
        let back = decode_png_mm(&encode_png_mm(&m).unwrap()).unwrap();
        for (a, b) in m.data.iter().zip(&back.data) {
            if a.is_nan() {
                assert!(b.is_nan());
            } else {
                assert!((a - b).abs() <= 0.0005 + 1e-6, "{a} {b}");
            }
        }
    }

    #[test]
    fn corrupt_files_are_errors() {
        assert!(decode_png_mm(b"not a png").is_err());
        let mut bytes = encode_png_mm(&map()).unwrap();
        bytes.truncate(bytes.len() / 2);
        assert!(decode_png_mm(&bytes).is_err());
        assert!(decode_tiff_m(b"II*\0garbage").is_err());
    }
}
