//! 8-bit images on disk (RGB photos, label maps) through the `image` crate: PNG and JPEG are
//! read; PNG is written, atomically.

use crate::error::{DataError, Result};
use image::{ExtendedColorType, ImageEncoder, ImageFormat, ImageReader};
use std::path::Path;

/// File extensions [`Image8::read`] accepts (lower case).
pub const READ_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// An 8-bit image, row-major, `channels` interleaved (1 = gray/labels, 2 = gray + alpha,
/// 3 = RGB, 4 = RGBA).
#[derive(Clone, Debug, PartialEq)]
pub struct Image8 {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<u8>,
}

/// Opens `path` for decoding; the format comes from the file's first bytes, or from its
/// extension when those are not recognised.
fn reader(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>> {
    ImageReader::open(path).and_then(|r| r.with_guessed_format()).map_err(|e| DataError::io(path, e))
}

/// "PNG", "JPEG", … for error messages.
fn format_name(format: Option<ImageFormat>) -> String {
    format.map_or_else(|| "unknown format".to_string(), |f| format!("{f:?}").to_uppercase())
}

/// Whether a JPEG's last scan is followed by its end-of-image marker. The `image` crate's JPEG
/// decoder is lenient and fills a truncated file's missing part with grey; a capture must not
/// read that as pixels. Entropy-coded data stuffs every 0xFF byte (FF 00), so FF D9 after the
/// last start-of-scan (FF DA) can only be the marker.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let Some(sos) = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]) else { return false };
    bytes[sos + 2..].windows(2).any(|w| w == [0xFF, 0xD9])
}

impl Image8 {
    pub fn new(width: usize, height: usize, channels: usize) -> Self {
        Image8 { width, height, channels, data: vec![0; width * height * channels] }
    }

    pub fn pixel(&self, x: usize, y: usize) -> &[u8] {
        let i = (y * self.width + x) * self.channels;
        &self.data[i..i + self.channels]
    }

    /// Reads a PNG or JPEG image (palette and 16-bit PNGs become 8-bit gray, RGB or RGBA;
    /// CMYK JPEGs RGB). The channels are the file's: 1, 2, 3 or 4.
    /// A JPEG that ends before its end-of-image marker is an error (truncated).
    pub fn read(path: &Path) -> Result<Image8> {
        let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
        let mut r = ImageReader::new(std::io::Cursor::new(&bytes[..]))
            .with_guessed_format()
            .map_err(|e| DataError::io(path, e))?;
        if r.format().is_none()
            && let Some(f) = path.extension().and_then(ImageFormat::from_extension)
        {
            r.set_format(f);
        }
        let kind = format_name(r.format());
        let im = r.decode().map_err(|e| DataError::invalid(path, format!("cannot decode the image ({kind}): {e}")))?;
        if kind == "JPEG" && !jpeg_is_complete(&bytes) {
            return Err(DataError::invalid(
                path,
                "truncated JPEG: no end-of-image marker after the last scan (the missing pixels would be grey)",
            ));
        }
        let (width, height) = (im.width() as usize, im.height() as usize);
        let color = im.color();
        let (channels, data) = match (color.has_color(), color.has_alpha()) {
            (false, false) => (1, im.into_luma8().into_raw()),
            (false, true) => (2, im.into_luma_alpha8().into_raw()),
            (true, false) => (3, im.into_rgb8().into_raw()),
            (true, true) => (4, im.into_rgba8().into_raw()),
        };
        Ok(Image8 { width, height, channels, data })
    }

    /// Width and height from the file's header only.
    pub fn read_size(path: &Path) -> Result<(usize, usize)> {
        let r = reader(path)?;
        let kind = format_name(r.format());
        let (w, h) = r
            .into_dimensions()
            .map_err(|e| DataError::invalid(path, format!("cannot read the image's header ({kind}): {e}")))?;
        Ok((w as usize, h as usize))
    }

    /// The same image with 3 channels: gray is repeated, alpha dropped.
    pub fn into_rgb(self) -> Image8 {
        let c = self.channels;
        if c == 3 {
            return self;
        }
        let mut data = Vec::with_capacity(self.width * self.height * 3);
        for px in self.data.chunks_exact(c) {
            match c {
                1 | 2 => data.extend_from_slice(&[px[0]; 3]),
                _ => data.extend_from_slice(&px[..3]),
            }
        }
        Image8 { width: self.width, height: self.height, channels: 3, data }
    }

    fn color_type(&self) -> Option<ExtendedColorType> {
        match self.channels {
            1 => Some(ExtendedColorType::L8),
            2 => Some(ExtendedColorType::La8),
            3 => Some(ExtendedColorType::Rgb8),
            4 => Some(ExtendedColorType::Rgba8),
            _ => None,
        }
    }

    /// PNG bytes (fast compression, Sub filter). Panics unless `channels` is 1 to 4 and `data`
    /// holds `width × height × channels` bytes ([`Image8::write`] reports those as errors).
    pub fn encode(&self) -> Vec<u8> {
        let color = self.color_type().unwrap_or_else(|| panic!("cannot encode {} channels", self.channels));
        let mut out = Vec::new();
        image::codecs::png::PngEncoder::new_with_quality(
            &mut out,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        )
        .write_image(&self.data, self.width as u32, self.height as u32, color)
        .expect("in-memory PNG");
        out
    }

    /// Writes a PNG, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        if self.color_type().is_none() {
            return Err(DataError::invalid(path, format!("cannot write an image of {} channels", self.channels)));
        }
        if self.data.len() != self.width * self.height * self.channels || self.width == 0 || self.height == 0 {
            return Err(DataError::invalid(
                path,
                format!(
                    "cannot write a {}×{} image of {} channels from {} bytes",
                    self.width,
                    self.height,
                    self.channels,
                    self.data.len()
                ),
            ));
        }
        Ok(geometry::io::write_atomic(path, &self.encode())?)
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
        // Gray, gray + alpha and RGBA keep their channels.
        for c in [1, 2, 4] {
            let mut g = Image8::new(4, 6, c);
            g.data.iter_mut().enumerate().for_each(|(i, v)| *v = (i * 11 % 256) as u8);
            g.write(&p).unwrap();
            assert_eq!(Image8::read(&p).unwrap(), g);
        }
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 20]).unwrap();
        let e = Image8::read(&p).unwrap_err().to_string();
        assert!(e.contains("a.png") && e.contains("PNG"), "truncated: {e}");
        std::fs::write(&p, b"not a png").unwrap();
        let e = Image8::read(&p).unwrap_err().to_string();
        assert!(e.contains("a.png") && e.contains("PNG"), "{e}");
        assert!(Image8::read_size(&p).unwrap_err().to_string().contains("a.png"));
        // Bad shapes are errors, not panics.
        assert!(Image8::new(2, 2, 5).write(&p).unwrap_err().to_string().contains("5 channels"));
        let short = Image8 { width: 3, height: 3, channels: 3, data: vec![0; 8] };
        assert!(short.write(&p).unwrap_err().to_string().contains("8 bytes"));
    }

    /// A smooth RGB image (JPEG's 8×8 DCT keeps it within a few levels at quality 95).
    fn smooth(w: usize, h: usize) -> Image8 {
        let mut im = Image8::new(w, h, 3);
        for y in 0..h {
            for x in 0..w {
                let i = 3 * (y * w + x);
                im.data[i] = (40 + 160 * x / w) as u8;
                im.data[i + 1] = (200 - 150 * y / h) as u8;
                im.data[i + 2] = (90.0 + ((x + y) as f32 * 0.2).sin() * 40.0) as u8;
            }
        }
        im
    }

    #[test]
    fn jpeg_round_trip_is_close_and_corrupt_jpegs_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let im = smooth(48, 40);
        for name in ["a.jpg", "b.jpeg"] {
            let p = dir.path().join(name);
            // Encoded by the `image` crate directly, not through Image8.
            let mut bytes = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95)
                .write_image(&im.data, 48, 40, ExtendedColorType::Rgb8)
                .unwrap();
            std::fs::write(&p, &bytes).unwrap();
            assert_eq!(Image8::read_size(&p).unwrap(), (48, 40));
            let back = Image8::read(&p).unwrap();
            assert_eq!((back.width, back.height, back.channels), (48, 40, 3));
            let diffs: Vec<i32> = im.data.iter().zip(&back.data).map(|(a, b)| (*a as i32 - *b as i32).abs()).collect();
            let mean = diffs.iter().sum::<i32>() as f64 / diffs.len() as f64;
            let max = *diffs.iter().max().unwrap();
            assert!(mean < 2.0 && max <= 12, "{name}: mean {mean}, max {max}");
            assert!(back != im, "{name}: JPEG is lossy; an exact match means it was not decoded as JPEG");
            // Truncated (the decoder alone would fill the rest with grey): the size still reads,
            // the pixels do not — cut inside the scan, and cut just before the end marker.
            for cut in [bytes.len() * 2 / 3, bytes.len() - 2] {
                std::fs::write(&p, &bytes[..cut]).unwrap();
                assert_eq!(Image8::read_size(&p).unwrap(), (48, 40));
                let e = Image8::read(&p).unwrap_err().to_string();
                assert!(e.contains(name) && e.contains("truncated JPEG"), "cut at {cut}: {e}");
            }
            // Garbage after the JPEG signature.
            let mut bad = bytes[..4].to_vec();
            bad.extend(std::iter::repeat_n(0x5a, 200));
            std::fs::write(&p, &bad).unwrap();
            let e = Image8::read(&p).unwrap_err().to_string();
            assert!(e.contains(name), "{e}");
            assert!(Image8::read_size(&p).is_err());
        }
        // A grayscale JPEG reads as one channel and into_rgb repeats it.
        let p = dir.path().join("g.jpg");
        let gray: Vec<u8> = (0..32 * 32).map(|i| (i % 32 * 6) as u8).collect();
        image::codecs::jpeg::JpegEncoder::new_with_quality(std::fs::File::create(&p).unwrap(), 95)
            .write_image(&gray, 32, 32, ExtendedColorType::L8)
            .unwrap();
        let g = Image8::read(&p).unwrap();
        assert_eq!(g.channels, 1);
        let rgb = g.clone().into_rgb();
        assert_eq!((rgb.channels, rgb.data.len()), (3, 32 * 32 * 3));
        assert!((0..32 * 32).all(|i| rgb.data[3 * i..3 * i + 3] == [g.data[i]; 3]));
        // A missing file names itself.
        let e = Image8::read(&dir.path().join("none.jpg")).unwrap_err().to_string();
        assert!(e.contains("none.jpg"), "{e}");
    }
}
