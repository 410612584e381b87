//! Stereo images on disk (see [`crate::stereo::png`] for the formats): 8-bit grey PNG camera
//! images and 16-bit PNG disparity maps in OpenCV's 1/16 px values.

use super::{write_atomic, IoError};
use crate::stereo::png::{decode_disparity, decode_gray, encode_disparity, encode_gray};
use crate::stereo::{Disparity, GrayImage};
use std::path::Path;

fn read(path: &Path) -> Result<Vec<u8>, IoError> {
    std::fs::read(path).map_err(|e| IoError::new(path, format!("cannot read: {e}")))
}

/// Reads an 8-bit grey PNG.
pub fn read_gray(path: &Path) -> Result<GrayImage, IoError> {
    decode_gray(&read(path)?).map_err(|m| IoError::new(path, m))
}

/// Writes an 8-bit grey PNG, atomically.
pub fn write_gray(path: &Path, img: &GrayImage) -> Result<(), IoError> {
    write_atomic(path, &encode_gray(img).map_err(|m| IoError::new(path, m))?)
}

/// Reads a disparity map stored as 16-bit PNG (value + 32768, 1/16 px); `invalid` is the value
/// that marks no disparity (`(min_disparity - 1) x 16`).
pub fn read_disparity(path: &Path, invalid: i16) -> Result<Disparity, IoError> {
    decode_disparity(&read(path)?, invalid).map_err(|m| IoError::new(path, m))
}

/// Writes a disparity map as 16-bit PNG (value + 32768), atomically.
pub fn write_disparity(path: &Path, d: &Disparity) -> Result<(), IoError> {
    write_atomic(
        path,
        &encode_disparity(d).map_err(|m| IoError::new(path, m))?,
    )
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
