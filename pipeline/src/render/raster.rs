//! An RGB raster and its PNG encoding (through the `png` crate): all the figures need, without
//! a general image library.

use std::path::Path;

/// One pixel's colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rgb(pub [u8; 3]);

/// A `width` x `height` raster, row-major from the top-left pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    width: u32,
    height: u32,
    pixels: Vec<Rgb>,
}

/// A PNG that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("encoding the PNG: {0}")]
    Encode(#[from] png::EncodingError),
}

impl RgbImage {
    /// A black raster.
    pub fn new(width: u32, height: u32) -> Self {
        Self::from_pixel(width, height, Rgb::default())
    }

    pub fn from_pixel(width: u32, height: u32, c: Rgb) -> Self {
        RgbImage {
            width,
            height,
            pixels: vec![c; width as usize * height as usize],
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    fn index(&self, x: u32, y: u32) -> usize {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside {} x {}",
            self.width,
            self.height
        );
        y as usize * self.width as usize + x as usize
    }

    /// Sets a pixel; outside the raster is a bug (it panics, as indexing does).
    pub fn put_pixel(&mut self, x: u32, y: u32, c: Rgb) {
        let i = self.index(x, y);
        self.pixels[i] = c;
    }

    pub fn get_pixel(&self, x: u32, y: u32) -> &Rgb {
        &self.pixels[self.index(x, y)]
    }

    pub fn pixels(&self) -> impl Iterator<Item = &Rgb> {
        self.pixels.iter()
    }

    /// Copies `top` in with its top-left corner at (`x`, `y`), clipped to this raster.
    pub fn replace(&mut self, top: &RgbImage, x: i64, y: i64) {
        for ty in 0..top.height {
            let py = y + i64::from(ty);
            if py < 0 || py >= i64::from(self.height) {
                continue;
            }
            for tx in 0..top.width {
                let px = x + i64::from(tx);
                if px >= 0 && px < i64::from(self.width) {
                    self.put_pixel(px as u32, py as u32, *top.get_pixel(tx, ty));
                }
            }
        }
    }

    /// The raster as an 8-bit RGB PNG.
    pub fn write_png(&self, out: impl std::io::Write) -> Result<(), PngError> {
        let mut enc = png::Encoder::new(out, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        let bytes: Vec<u8> = self.pixels.iter().flat_map(|p| p.0).collect();
        w.write_image_data(&bytes)?;
        w.finish()?;
        Ok(())
    }

    /// Writes the PNG file `path`.
    pub fn save(&self, path: &Path) -> Result<(), PngError> {
        let f = std::io::BufWriter::new(std::fs::File::create(path)?);
        self.write_png(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_png_decodes_to_the_pixels_written() {
        let mut img = RgbImage::from_pixel(5, 3, Rgb([10, 20, 30]));
        img.put_pixel(4, 2, Rgb([255, 0, 7]));
        let mut top = RgbImage::from_pixel(2, 2, Rgb([1, 2, 3]));
        top.put_pixel(1, 1, Rgb([9, 9, 9]));
        // Clipped at the top and on the right.
        img.replace(&top, 4, -1);
        let mut bytes = Vec::new();
        img.write_png(&mut bytes).unwrap();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (5, 3));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        let px = |x: usize, y: usize| &buf[(y * 5 + x) * 3..(y * 5 + x) * 3 + 3];
        assert_eq!(px(0, 0), [10, 20, 30]);
        // top's (0, 1) lands at (4, 0); its other pixels fall outside.
        assert_eq!(px(4, 0), [1, 2, 3]);
        assert_eq!(px(4, 2), [255, 0, 7]);
        assert_eq!(px(3, 0), [10, 20, 30]);
    }
}
