//! An 8-bit grey image, the matcher's input.

/// An 8-bit grey image, row-major: pixel `(x, y)` (column, row) is `data[y * width + x]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Grey levels.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// A black image.
    pub fn new(width: usize, height: usize) -> GrayImage {
        GrayImage {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// An image whose pixel `(x, y)` is `f(x, y)`.
    pub fn from_fn(width: usize, height: usize, f: impl Fn(usize, usize) -> u8) -> GrayImage {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        GrayImage {
            width,
            height,
            data,
        }
    }

    /// Row `y`.
    pub fn row(&self, y: usize) -> &[u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Pixel `(x, y)`.
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    /// Checks that the buffer holds `width x height` pixels.
    pub fn check(&self) -> Result<(), String> {
        if self.data.len() != self.width * self.height {
            return Err(format!(
                "the image holds {} values for {}x{} pixels",
                self.data.len(),
                self.width,
                self.height
            ));
        }
        Ok(())
    }
}
