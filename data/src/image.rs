//! 8-bit PNG images on disk (RGB photos, label maps), written atomically.

use crate::error::{DataError, Result};
use std::path::Path;

/// An 8-bit image, row-major, `channels` interleaved (1 = gray/labels, 3 = RGB).
#[derive(Clone, Debug, PartialEq)]
pub struct Image8 {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<u8>,
}

impl Image8 {
    pub fn new(width: usize, height: usize, channels: usize) -> Self {
        Image8 { width, height, channels, data: vec![0; width * height * channels] }
    }

    pub fn pixel(&self, x: usize, y: usize) -> &[u8] {
        let i = (y * self.width + x) * self.channels;
        &self.data[i..i + self.channels]
    }

    pub fn read(path: &Path) -> Result<Image8> {
        let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
        let mut dec = png::Decoder::new(std::io::BufReader::new(file));
        dec.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = dec.read_info().map_err(|e| DataError::invalid(path, format!("not a readable PNG: {e}")))?;
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).map_err(|e| DataError::invalid(path, format!("corrupt PNG: {e}")))?;
        let channels = info.color_type.samples();
        buf.truncate(info.buffer_size());
        Ok(Image8 { width: info.width as usize, height: info.height as usize, channels, data: buf })
    }

    /// Width and height from the PNG header only.
    pub fn read_size(path: &Path) -> Result<(usize, usize)> {
        let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
        let reader = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .map_err(|e| DataError::invalid(path, format!("not a readable PNG: {e}")))?;
        let info = reader.info();
        Ok((info.width as usize, info.height as usize))
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(match self.channels {
                1 => png::ColorType::Grayscale,
                3 => png::ColorType::Rgb,
                4 => png::ColorType::Rgba,
                c => panic!("cannot encode {c} channels"),
            });
            enc.set_depth(png::BitDepth::Eight);
            enc.set_compression(png::Compression::Fast);
            let mut w = enc.write_header().expect("in-memory PNG header");
            w.write_image_data(&self.data).expect("in-memory PNG data");
        }
        out
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        Ok(geometry::error::write_atomic(path, &self.encode())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut im = Image8::new(5, 3, 3);
        im.data.iter_mut().enumerate().for_each(|(i, v)| *v = (i * 7) as u8);
        let p = dir.path().join("a.png");
        im.write(&p).unwrap();
        assert_eq!(Image8::read(&p).unwrap(), im);
        assert_eq!(Image8::read_size(&p).unwrap(), (5, 3));
        std::fs::write(&p, b"not a png").unwrap();
        assert!(Image8::read(&p).unwrap_err().to_string().contains("a.png"));
    }
}
