//! Reading and writing views and masks (JPEG / PNG through the `image` crate), atomically.

use std::path::Path;

use crate::VisualError;
use crate::image::{Gray, Rgb};

fn decode_error(path: &Path, e: impl std::fmt::Display) -> VisualError {
    VisualError::Data {
        file: path.to_path_buf(),
        problem: format!("cannot decode the image: {e}"),
    }
}

/// An RGB image file (JPEG, PNG, …).
pub fn read_rgb(path: &Path) -> Result<Rgb, VisualError> {
    let bytes = std::fs::read(path).map_err(|e| obvln_io::IoError::io(path, e))?;
    let img = ::image::load_from_memory(&bytes)
        .map_err(|e| decode_error(path, e))?
        .to_rgb8();
    Ok(Rgb {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.into_raw(),
    })
}

/// A one-channel image file (a mask PNG); colour files are converted to grey.
pub fn read_gray(path: &Path) -> Result<Gray, VisualError> {
    let bytes = std::fs::read(path).map_err(|e| obvln_io::IoError::io(path, e))?;
    let img = ::image::load_from_memory(&bytes)
        .map_err(|e| decode_error(path, e))?
        .to_luma8();
    Ok(Gray {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.into_raw(),
    })
}

fn encode(
    path: &Path,
    w: usize,
    h: usize,
    data: &[u8],
    color: ::image::ExtendedColorType,
) -> Result<(), VisualError> {
    let format = ::image::ImageFormat::from_path(path).map_err(|e| decode_error(path, e))?;
    let mut bytes = Vec::new();
    let mut cursor = std::io::Cursor::new(&mut bytes);
    match format {
        ::image::ImageFormat::Jpeg => {
            // cv2.imwrite's default quality
            ::image::codecs::jpeg::JpegEncoder::new_with_quality(&mut cursor, 95)
                .encode(data, w as u32, h as u32, color)
                .map_err(|e| decode_error(path, e))?;
        }
        other => {
            ::image::write_buffer_with_format(&mut cursor, data, w as u32, h as u32, color, other)
                .map_err(|e| decode_error(path, e))?;
        }
    }
    obvln_io::atomic_write_bytes(path, &bytes)?;
    Ok(())
}

/// Writes an RGB image (format from the extension), atomically.
pub fn write_rgb(path: &Path, img: &Rgb) -> Result<(), VisualError> {
    encode(
        path,
        img.width,
        img.height,
        &img.data,
        ::image::ExtendedColorType::Rgb8,
    )
}

/// Writes a one-channel image (masks: PNG), atomically.
pub fn write_gray(path: &Path, img: &Gray) -> Result<(), VisualError> {
    encode(
        path,
        img.width,
        img.height,
        &img.data,
        ::image::ExtendedColorType::L8,
    )
}
