//! Stereo images as PNG bytes: 8-bit grey for a camera image, and a disparity map as 16-bit
//! holding OpenCV's signed 1/16 px values offset by 32768 (so -16, OpenCV's "none" for a search
//! from 0, is stored as 32752), the form `fixtures/stereo/` commits OpenCV's output in.

use super::{Disparity, GrayImage};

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
        enc.set_compression(png::Compression::Fast);
        let mut wr = enc.write_header().map_err(|e| e.to_string())?;
        wr.write_image_data(data).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// An 8-bit grey PNG's image.
pub fn decode_gray(bytes: &[u8]) -> Result<GrayImage, String> {
    let (w, h, depth, data) = decode(bytes)?;
    if depth != png::BitDepth::Eight {
        return Err(format!(
            "a camera image must be 8-bit grey; this one is {depth:?}"
        ));
    }
    Ok(GrayImage {
        width: w as usize,
        height: h as usize,
        data,
    })
}

/// An image as 8-bit grey PNG bytes.
pub fn encode_gray(img: &GrayImage) -> Result<Vec<u8>, String> {
    encode(
        img.width as u32,
        img.height as u32,
        png::BitDepth::Eight,
        &img.data,
    )
}

/// A disparity map from 16-bit PNG bytes (value + 32768, 1/16 px); `invalid` is the value that
/// marks no disparity (`(min_disparity - 1) x 16`).
pub fn decode_disparity(bytes: &[u8], invalid: i16) -> Result<Disparity, String> {
    let (w, h, depth, data) = decode(bytes)?;
    if depth != png::BitDepth::Sixteen {
        return Err(format!(
            "a disparity PNG must be 16-bit; this one is {depth:?}"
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

/// A disparity map as 16-bit PNG bytes (value + 32768).
pub fn encode_disparity(d: &Disparity) -> Result<Vec<u8>, String> {
    let mut bytes = Vec::with_capacity(d.data.len() * 2);
    for &v in &d.data {
        bytes.extend_from_slice(&((v as i32 + 32768) as u16).to_be_bytes());
    }
    encode(
        d.width as u32,
        d.height as u32,
        png::BitDepth::Sixteen,
        &bytes,
    )
}
