//! Stereo images on disk: 8-bit grey PNG for a camera image, and a disparity map as a 16-bit PNG
//! holding OpenCV's signed 1/16 px values offset by 32768 (so -16, OpenCV's "none" for a search
//! from 0, is stored as 32752), the form `fixtures/stereo/` commits OpenCV's output in.

use super::{write_atomic, IoError};
use crate::stereo::{Disparity, GrayImage};
use std::path::Path;

fn decode(bytes: &[u8]) -> Result<(u32, u32, png::BitDepth, Vec<u8>), String> {
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec
        .read_info()
        .map_err(|e| format!("not a readable PNG: {e}"))?;
    let (w, h) = (reader.info().width, reader.info().height);
    let (color, depth) = reader.output_color_type();
    if color != png::ColorType::Grayscale {
        return Err(format!(
            "a stereo image must be single-channel grey; this one is {color:?}"
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "the PNG is too large".to_string())?;
    let mut buf = vec![0; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("corrupt PNG data: {e}"))?;
    buf.truncate(frame.buffer_size());
    Ok((w, h, depth, buf))
}

fn encode(w: u32, h: u32, depth: png::BitDepth, data: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(depth);
        let mut wr = enc.write_header().map_err(|e| e.to_string())?;
        wr.write_image_data(data).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Reads an 8-bit grey PNG.
pub fn read_gray(path: &Path) -> Result<GrayImage, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, format!("cannot read: {e}")))?;
    let (w, h, depth, data) = decode(&bytes).map_err(|m| IoError::new(path, m))?;
    if depth != png::BitDepth::Eight {
        return Err(IoError::new(
            path,
            format!("a camera image must be 8-bit grey; this one is {depth:?}"),
        ));
    }
    Ok(GrayImage {
        width: w as usize,
        height: h as usize,
        data,
    })
}

/// Writes an 8-bit grey PNG, atomically.
pub fn write_gray(path: &Path, img: &GrayImage) -> Result<(), IoError> {
    let bytes = encode(
        img.width as u32,
        img.height as u32,
        png::BitDepth::Eight,
        &img.data,
    )
    .map_err(|m| IoError::new(path, m))?;
    write_atomic(path, &bytes)
}

/// Reads a disparity map stored as 16-bit PNG (value + 32768, 1/16 px); `invalid` is the value
/// that marks no disparity (`(min_disparity - 1) x 16`).
pub fn read_disparity(path: &Path, invalid: i16) -> Result<Disparity, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, format!("cannot read: {e}")))?;
    let (w, h, depth, data) = decode(&bytes).map_err(|m| IoError::new(path, m))?;
    if depth != png::BitDepth::Sixteen {
        return Err(IoError::new(
            path,
            format!("a disparity PNG must be 16-bit; this one is {depth:?}"),
        ));
    }
    Ok(Disparity {
        width: w as usize,
        height: h as usize,
        data: data
            .chunks_exact(2)
            .map(|c| (u16::from_be_bytes([c[0], c[1]]) as i32 - 32768) as i16)
            .collect(),
        invalid,
    })
}

/// Writes a disparity map as 16-bit PNG (value + 32768), atomically.
pub fn write_disparity(path: &Path, d: &Disparity) -> Result<(), IoError> {
    let mut bytes = Vec::with_capacity(d.data.len() * 2);
    for &v in &d.data {
        bytes.extend_from_slice(&((v as i32 + 32768) as u16).to_be_bytes());
    }
    let png = encode(
        d.width as u32,
        d.height as u32,
        png::BitDepth::Sixteen,
        &bytes,
    )
    .map_err(|m| IoError::new(path, m))?;
    write_atomic(path, &png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let dir = std::env::temp_dir().join(format!("handeye_stereo_io_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let img = GrayImage::from_fn(7, 3, |x, y| (x * 30 + y) as u8);
        write_gray(&dir.join("a.png"), &img).unwrap();
        assert_eq!(read_gray(&dir.join("a.png")).unwrap(), img);
        let d = Disparity {
            width: 3,
            height: 2,
            data: vec![-16, 0, 17, 1023, -32768, 32767],
            invalid: -16,
        };
        write_disparity(&dir.join("d.png"), &d).unwrap();
        assert_eq!(read_disparity(&dir.join("d.png"), -16).unwrap(), d);
        assert!(read_gray(&dir.join("d.png")).is_err());
        assert!(read_gray(&dir.join("missing.png")).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
