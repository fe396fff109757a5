//! Grayscale images and pixel rectangles: decoding PNG, JPEG and PGM/PNM files to 8-bit luma,
//! the integer regions of interest the detector searches, and a robust estimate of an image's
//! sensor noise (which sets the detector's contrast threshold).
//!
//! Pixel convention (`docs/conventions.md`, *Pixels and images*): `(0, 0)` is the top-left
//! corner of the top-left pixel and the centre of pixel `(i, j)` is `(i + 0.5, j + 0.5)`. A
//! [`PixelRect`] covers the pixels `x..x + width`, `y..y + height`, i.e. the continuous square
//! `[x, x + width] × [y, y + height]`, so coordinates found inside a crop convert to the full
//! image by adding `(x, y)`.

use std::path::Path;

pub use image::GrayImage;

use crate::VisionError;

/// An axis-aligned rectangle of whole pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x: u32,
    /// First row.
    pub y: u32,
    /// Number of columns.
    pub width: u32,
    /// Number of rows.
    pub height: u32,
}

impl PixelRect {
    /// The whole image.
    pub fn full(image: &GrayImage) -> Self {
        Self {
            x: 0,
            y: 0,
            width: image.width(),
            height: image.height(),
        }
    }

    /// The smallest rectangle of whole pixels that contains the continuous points, grown by
    /// `margin` pixels on every side and clipped to a `width × height` image. `None` when there
    /// are no finite points or the clipped rectangle is empty.
    pub fn around_points(
        points: impl IntoIterator<Item = [f64; 2]>,
        margin: f64,
        width: u32,
        height: u32,
    ) -> Option<Self> {
        let (mut x0, mut y0, mut x1, mut y1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for [u, v] in points {
            if u.is_finite() && v.is_finite() {
                x0 = x0.min(u);
                y0 = y0.min(v);
                x1 = x1.max(u);
                y1 = y1.max(v);
            }
        }
        if !x0.is_finite() {
            return None;
        }
        let clip = |value: f64, limit: u32| value.clamp(0.0, f64::from(limit));
        let left = clip((x0 - margin).floor(), width) as u32;
        let top = clip((y0 - margin).floor(), height) as u32;
        let right = clip((x1 + margin).ceil(), width) as u32;
        let bottom = clip((y1 + margin).ceil(), height) as u32;
        (right > left && bottom > top).then_some(Self {
            x: left,
            y: top,
            width: right - left,
            height: bottom - top,
        })
    }

    /// Number of pixels.
    pub fn area(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }

    /// True when the rectangle lies inside a `width × height` image.
    pub fn fits(&self, width: u32, height: u32) -> bool {
        u64::from(self.x) + u64::from(self.width) <= u64::from(width)
            && u64::from(self.y) + u64::from(self.height) <= u64::from(height)
    }
}

/// Decodes an image file's bytes (PNG, JPEG, or binary/ASCII PGM/PPM/PNM; the format is found
/// from the content) to 8-bit luma. Colour images are converted with the `image` crate's luma
/// weights (Rec. 709); 16-bit images are scaled to 8 bits.
///
/// # Errors
///
/// [`VisionError::BadImage`] with `path` and the decoder's message for a corrupt, truncated or
/// unsupported file.
pub fn decode_image(path: &Path, bytes: &[u8]) -> Result<GrayImage, VisionError> {
    let bad = |reason: String| VisionError::BadImage {
        path: path.to_path_buf(),
        reason,
    };
    if image::guess_format(bytes).ok() == Some(image::ImageFormat::Jpeg) && !jpeg_is_complete(bytes)
    {
        // The JPEG decoder fills a truncated scan with grey and reports success (issue 17).
        return Err(bad(
            "truncated JPEG: no end-of-image marker after its last scan".to_owned(),
        ));
    }
    let decoded = image::load_from_memory(bytes).map_err(|e| bad(e.to_string()))?;
    Ok(decoded.into_luma8())
}

/// True when a JPEG stream has an end-of-image marker (`FF D9`) after its last start-of-scan
/// marker (`FF DA`): a file cut short loses it. (An EXIF thumbnail's own markers come before
/// the main image's scan, so they do not count.)
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let last = |marker: u8| bytes.windows(2).rposition(|w| w == [0xFF, marker]);
    match (last(0xDA), last(0xD9)) {
        (Some(scan), Some(end)) => end > scan,
        _ => false,
    }
}

/// Reads and decodes an image file (see [`decode_image`]).
///
/// # Errors
///
/// [`VisionError::Io`] when the file cannot be read, [`VisionError::BadImage`] when it cannot
/// be decoded.
pub fn read_image(path: &Path) -> Result<GrayImage, VisionError> {
    let bytes = std::fs::read(path).map_err(|source| VisionError::Io {
        path: path.to_path_buf(),
        action: "cannot read",
        source,
    })?;
    decode_image(path, &bytes)
}

/// A robust estimate of the standard deviation of an image's pixel noise, gray levels: from the
/// differences of horizontally adjacent pixels on every `row_step`-th row (for white noise of σ
/// they are normal with σ√2), the median of their absolute values (robust to the edges and
/// texture, which change few neighbour pairs), interpolated inside its integer bin, divided by
/// Φ⁻¹(¾)·√2. Smooth shading adds nothing; noise correlated between neighbours (demosaicing,
/// compression) reads lower than its σ. A noise-free image reads ≈ 0.26 (the bin of 0 is taken
/// as spread over [0, ½)); 0 for an image narrower than 2 pixels.
pub fn noise_sigma(image: &GrayImage, row_step: u32) -> f64 {
    let (w, h) = (image.width() as usize, image.height() as usize);
    if w < 2 || h == 0 {
        return 0.0;
    }
    let raw = image.as_raw();
    let mut histogram = [0u64; 256];
    let mut count = 0u64;
    for row in (0..h).step_by(row_step.max(1) as usize) {
        let line = &raw[row * w..(row + 1) * w];
        for pair in line.windows(2) {
            histogram[usize::from(pair[0].abs_diff(pair[1]))] += 1;
        }
        count += (w - 1) as u64;
    }
    // The median of a continuous |d| whose values are spread uniformly over [k − ½, k + ½)
    // around each integer k (over [0, ½) for 0, which holds half the width).
    let half = count as f64 / 2.0;
    let mut below = 0.0;
    for (k, &n) in histogram.iter().enumerate() {
        let n = n as f64;
        if n > 0.0 && below + n >= half {
            let (start, width) = if k == 0 {
                (0.0, 0.5)
            } else {
                (k as f64 - 0.5, 1.0)
            };
            let median = start + width * (half - below) / n;
            // Φ⁻¹(0.75) = 0.674 489 75…
            return median / (0.674_489_750_196_081_7 * std::f64::consts::SQRT_2);
        }
        below += n;
    }
    0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_truncated_jpeg_is_refused_and_a_whole_one_decodes() {
        let mut jpeg = Vec::new();
        let img = GrayImage::from_fn(64, 48, |x, y| image::Luma([(x * 4 + y) as u8]));
        image::DynamicImage::ImageLuma8(img)
            .write_to(
                &mut std::io::Cursor::new(&mut jpeg),
                image::ImageFormat::Jpeg,
            )
            .unwrap();
        let path = Path::new("photo.jpg");
        assert_eq!(decode_image(path, &jpeg).unwrap().dimensions(), (64, 48));
        let cut = &jpeg[..jpeg.len() * 2 / 3];
        let err = decode_image(path, cut).unwrap_err();
        assert!(err.to_string().contains("truncated JPEG"), "{err}");
    }

    #[test]
    fn rect_around_points_is_clipped_and_grown() {
        let rect = PixelRect::around_points([[10.2, 20.7], [30.5, 25.0]], 2.0, 32, 100).unwrap();
        assert_eq!(
            rect,
            PixelRect {
                x: 8,
                y: 18,
                width: 24,
                height: 9
            }
        );
        assert!(rect.fits(32, 100));
        assert_eq!(
            PixelRect::around_points([[f64::NAN, 1.0]], 2.0, 32, 32),
            None
        );
        assert_eq!(
            PixelRect::around_points([[-50.0, -50.0]], 2.0, 32, 32),
            None
        );
    }

    #[test]
    fn corrupt_bytes_are_a_bad_image_naming_the_file() {
        let err =
            decode_image(Path::new("frame_0001.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap_err();
        assert!(matches!(err, VisionError::BadImage { .. }));
        assert!(
            err.to_string().starts_with("frame_0001.png: cannot decode"),
            "{err}"
        );
        assert!(err.is_bad_input());
    }

    /// Seeded Gaussian noise of known σ on a smooth ramp with a few hard edges: the estimate is
    /// within 8% of σ (the quantization to whole gray levels and the sample's spread).
    #[test]
    fn noise_sigma_recovers_the_noise_of_a_shaded_image() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for sigma in [1.5, 3.0, 6.0] {
            let noise = Normal::new(0.0, sigma).unwrap();
            let image = GrayImage::from_fn(320, 240, |x, y| {
                let edge = if (x / 40) % 2 == 0 { 0.0 } else { 90.0 };
                let v = 60.0 + 0.2 * f64::from(x) + 0.1 * f64::from(y) + edge;
                image::Luma([(v + noise.sample(&mut rng)).round().clamp(0.0, 255.0) as u8])
            });
            let got = noise_sigma(&image, 2);
            assert!(
                (got / sigma - 1.0).abs() < 0.08,
                "σ {sigma}: estimated {got}"
            );
        }
        assert_eq!(noise_sigma(&GrayImage::new(1, 5), 1), 0.0);
        // A flat image reads as the quantization's floor (|d| spread over [0, ½)).
        assert!(noise_sigma(&GrayImage::new(8, 8), 1) < 0.3);
    }

    #[test]
    fn a_pgm_decodes_to_its_bytes() {
        let pgm = b"P5\n3 2\n255\n\x00\x10\x20\x30\x40\xff";
        let image = decode_image(Path::new("x.pgm"), pgm).unwrap();
        assert_eq!((image.width(), image.height()), (3, 2));
        assert_eq!(image.as_raw(), &[0, 16, 32, 48, 64, 255]);
    }
}
