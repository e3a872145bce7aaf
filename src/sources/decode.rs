//! Decoders shared by the readers: 16-bit depth PNG, single-channel EXR depth, JSON metadata.
//! Each takes the file's bytes (so fuzz targets can call them) and the path for errors.

use std::io::Cursor;
use std::path::Path;

use crate::sources::frame::FrameError;

pub use super::plane::Plane;
use super::plane::MAX_SIDE;

pub fn read_file(path: &Path) -> Result<Vec<u8>, FrameError> {
    std::fs::read(path).map_err(|e| FrameError::new(path, format!("cannot read ({})", e.kind())))
}

/// Largest sample count a depth decoder accepts (16K x 16K, 4 channels).
const MAX_SAMPLES: u64 = 4 * 16384 * 16384;

/// A 16-bit single-channel PNG (depth). 8-bit or colour PNGs are rejected by name.
/// Non-interlaced files take the fast path of `sources::png16`; anything it leaves (and
/// every error) goes through the general decoder.
pub fn depth_png16(bytes: &[u8], path: &Path) -> Result<Plane<u16>, FrameError> {
    if let Some(plane) = super::png16::decode_gray16(bytes) {
        return Ok(plane);
    }
    depth_png16_general(bytes, path)
}

/// [`depth_png16`] through the general decoder (image/png) only.
pub fn depth_png16_general(bytes: &[u8], path: &Path) -> Result<Plane<u16>, FrameError> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png).map_err(|e| FrameError::new(path, format!("bad depth PNG ({e})")))?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    match img {
        image::DynamicImage::ImageLuma16(buf) => Ok(Plane { width, height, data: buf.into_raw() }),
        other => Err(FrameError::new(path, format!("bad depth PNG ({}, expected 16-bit single channel)", describe(&other)))),
    }
}

fn describe(img: &image::DynamicImage) -> String {
    let c = img.color();
    format!("{}-bit, {} channel(s)", c.bits_per_pixel() / c.channel_count() as u16, c.channel_count())
}

/// Depth from an EXR: the channel named `Y`, or the only channel of a one-channel image,
/// as f32 (half floats are widened).
pub fn depth_exr(bytes: &[u8], path: &Path) -> Result<Plane<f32>, FrameError> {
    use exr::prelude::*;
    // Check the header's sizes first: a corrupt header can declare a data window of
    // gigapixels, which the decoder would try to allocate (found by fuzzing).
    let meta = exr::meta::MetaData::read_from_buffered(Cursor::new(bytes), false).map_err(|e| FrameError::new(path, format!("bad depth EXR ({e})")))?;
    for h in &meta.headers {
        let (w, hh) = (h.layer_size.x(), h.layer_size.y());
        let samples = (w as u64) * (hh as u64) * h.channels.list.len().max(1) as u64;
        if w > MAX_SIDE || hh > MAX_SIDE || samples > MAX_SAMPLES {
            return Err(FrameError::new(path, format!("bad depth EXR (data window {w}x{hh} with {} channels is too large)", h.channels.list.len())));
        }
    }
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(Cursor::new(bytes))
        .map_err(|e| FrameError::new(path, format!("bad depth EXR ({e})")))?;
    let layer = image.layer_data;
    let channels = &layer.channel_data.list;
    let channel = channels.iter().find(|c| c.name.to_string() == "Y").or(if channels.len() == 1 { channels.first() } else { None }).ok_or_else(|| {
        let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();
        FrameError::new(path, format!("depth EXR has no channel Y (channels: {})", names.join(",")))
    })?;
    let (width, height) = (layer.size.x(), layer.size.y());
    let data: Vec<f32> = channel.sample_data.values_as_f32().collect();
    if data.len() != width * height {
        return Err(FrameError::new(path, "depth EXR channel size disagrees with its data window"));
    }
    Ok(Plane { width, height, data })
}

/// Writes a one-channel (`Y`) float32 EXR, ZIP-compressed, as the renderer's depth output.
pub fn write_depth_exr(path: &Path, width: usize, height: usize, depth: &[f32]) -> Result<(), FrameError> {
    use exr::prelude::*;
    let channel = AnyChannel::new("Y", FlatSamples::F32(depth.to_vec()));
    let layer = Layer::new(Vec2(width, height), LayerAttributes::default(), Encoding::SMALL_LOSSLESS, AnyChannels::sort(SmallVec::from_vec(vec![channel])));
    Image::from_layer(layer).write().to_file(path).map_err(|e| FrameError::new(path, format!("cannot write EXR ({e})")))
}

/// Parses a JSON metadata file.
pub fn json(bytes: &[u8], path: &Path) -> Result<serde_json::Value, FrameError> {
    serde_json::from_slice(bytes).map_err(|e| FrameError::new(path, format!("bad JSON ({e})")))
}

/// A required positive finite number from a JSON object.
pub fn json_number(v: &serde_json::Value, key: &str, path: &Path) -> Result<f64, FrameError> {
    match v.get(key).and_then(|x| x.as_f64()) {
        Some(x) if x.is_finite() && x > 0.0 => Ok(x),
        Some(x) => Err(FrameError::new(path, format!("'{key}' is {x}, expected a positive number"))),
        None => Err(FrameError::new(path, format!("missing number '{key}'"))),
    }
}

/// Width and height of an image file from its header only (no decode).
pub fn image_size(path: &Path) -> Result<(usize, usize), FrameError> {
    image::image_dimensions(path).map(|(w, h)| (w as usize, h as usize)).map_err(|e| FrameError::new(path, format!("bad image ({e})")))
}

/// Decodes an 8-bit colour image (PNG or JPEG) to RGB.
pub fn rgb8(path: &Path) -> Result<Plane<[u8; 3]>, FrameError> {
    let bytes = read_file(path)?;
    let img = image::load_from_memory(&bytes).map_err(|e| FrameError::new(path, format!("bad colour image ({e})")))?.into_rgb8();
    let (width, height) = (img.width() as usize, img.height() as usize);
    let data = img.pixels().map(|p| p.0).collect();
    Ok(Plane { width, height, data })
}

/// A whitespace-separated numeric matrix with exactly `rows` rows of `cols` numbers (blank
/// lines ignored), e.g. ScanNet's 4x4 `intrinsic_depth.txt` or 7-Scenes' 3x3 intrinsics.
pub fn matrix(text: &str, rows: usize, cols: usize, path: &Path) -> Result<Vec<Vec<f64>>, FrameError> {
    let mut m = Vec::new();
    for (i, line) in text.lines().filter(|l| !l.trim().is_empty()).enumerate() {
        let row: Result<Vec<f64>, _> = line.split_whitespace().map(str::parse::<f64>).collect();
        let row = row.map_err(|_| FrameError::new(path, format!("bad number in matrix row {}", i + 1)))?;
        if row.len() != cols {
            return Err(FrameError::new(path, format!("matrix row {} has {} numbers, expected {cols}", i + 1, row.len())));
        }
        if row.iter().any(|x| !x.is_finite()) {
            return Err(FrameError::new(path, format!("matrix row {} has a non-finite number", i + 1)));
        }
        m.push(row);
    }
    if m.len() != rows {
        return Err(FrameError::new(path, format!("matrix has {} rows, expected {rows}", m.len())));
    }
    Ok(m)
}

/// Pinhole intrinsics from the top-left 3x3 of a camera matrix.
pub fn intrinsics_from_matrix(m: &[Vec<f64>], path: &Path) -> Result<crate::geometry::camera::Intrinsics, FrameError> {
    let k = crate::geometry::camera::Intrinsics { fx: m[0][0], fy: m[1][1], cx: m[0][2], cy: m[1][2] };
    if !k.is_finite_positive() || m[0][1] != 0.0 || m[1][0] != 0.0 {
        return Err(FrameError::new(path, format!("not a pinhole camera matrix (fx {}, fy {}, skew {})", k.fx, k.fy, m[0][1])));
    }
    Ok(k)
}

/// Depth in metres from a 16-bit PNG: `raw * scale`, `invalid` codes -> 0 (no data).
pub fn png16_to_metres(png: &Plane<u16>, scale: f64, invalid: &[u16]) -> Vec<f32> {
    let s = scale as f32;
    png.data.iter().map(|&r| if invalid.contains(&r) { 0.0 } else { r as f32 * s }).collect()
}

/// Intrinsics files parsed once per path: many frames share one file (a ScanNet scene, a
/// 3DMatch sequence). Errors are not cached, so every frame reports its own.
#[derive(Default)]
pub struct IntrinsicsCache {
    parsed: std::sync::Mutex<std::collections::HashMap<std::path::PathBuf, crate::geometry::camera::Intrinsics>>,
}

impl IntrinsicsCache {
    /// The camera matrix (`n` x `n` numbers, top-left 3x3 used) in the text file at `path`.
    pub fn matrix_file(&self, path: &Path, n: usize) -> Result<crate::geometry::camera::Intrinsics, FrameError> {
        if let Some(k) = self.parsed.lock().expect("lock").get(path) {
            return Ok(*k);
        }
        let text = String::from_utf8(read_file(path)?).map_err(|_| FrameError::new(path, "not text"))?;
        let k = intrinsics_from_matrix(&matrix(&text, n, n, path)?, path)?;
        self.parsed.lock().expect("lock").insert(path.to_path_buf(), k);
        Ok(k)
    }
}
