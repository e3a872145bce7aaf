//! A user's depth or disparity map as `pcmf infer` reads it: 16-bit PNG, EXR or `.npy`.
//! Outside the trainer so that the readers can be fuzzed without libtorch.

use std::path::Path;

use crate::sources::decode::{self, Plane};
use crate::sources::frame::FrameError;

/// Reads a depth or disparity map ([`crate::sample::MapKind`] says which; the values are
/// read as they are either way): 16-bit PNG, EXR (channel Y or the first), or .npy (2-D,
/// float32/float64/uint16/uint8). Values are multiplied by `scale`; values that are not
/// finite and positive after that are invalid (0 in the result).
pub fn read_map(path: &Path, scale: f64) -> Result<Plane<f32>, FrameError> {
    let bytes = decode::read_file(path)?;
    map_from_bytes(&bytes, path, scale)
}

/// [`read_map`] on a file's bytes; `path` names the file in errors and its extension says
/// the format.
pub fn map_from_bytes(bytes: &[u8], path: &Path, scale: f64) -> Result<Plane<f32>, FrameError> {
    let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).unwrap_or_default();
    let raw: Plane<f32> = match ext.as_str() {
        "png" => {
            let p = decode::depth_png16(bytes, path)?;
            Plane { width: p.width, height: p.height, data: p.data.iter().map(|&v| v as f32).collect() }
        }
        "exr" => decode::depth_exr(bytes, path)?,
        "npy" => read_npy(bytes, path)?,
        _ => return Err(FrameError::new(path, "unknown map format (expected .png, .exr or .npy)")),
    };
    let data = raw
        .data
        .iter()
        .map(|&v| {
            let v = v as f64 * scale;
            if v > 0.0 && v.is_finite() && (v as f32) > 0.0 {
                v as f32
            } else {
                0.0
            }
        })
        .collect();
    Ok(Plane { width: raw.width, height: raw.height, data })
}

fn read_npy(bytes: &[u8], path: &Path) -> Result<Plane<f32>, FrameError> {
    let bad = |r: String| FrameError::new(path, r);
    let npy = npyz::NpyFile::new(bytes).map_err(|e| bad(format!("bad .npy ({e})")))?;
    let shape: Vec<u64> = npy.shape().to_vec();
    let (h, w) = match shape.as_slice() {
        [h, w] | [h, w, 1] | [1, h, w] => (*h as usize, *w as usize),
        s => return Err(bad(format!(".npy has shape {s:?}, expected (H, W)"))),
    };
    if npy.order() != npyz::Order::C {
        return Err(bad(".npy is in Fortran order; save it C-contiguous".into()));
    }
    let descr = npy.dtype().descr();
    let data: Vec<f32> = match descr.trim_matches('\'').trim_start_matches(['<', '|', '=']) {
        "f4" => npy.into_vec::<f32>().map_err(|e| bad(format!("bad .npy data ({e})")))?,
        "f8" => npy.into_vec::<f64>().map_err(|e| bad(format!("bad .npy data ({e})")))?.into_iter().map(|v| v as f32).collect(),
        "u2" => npy.into_vec::<u16>().map_err(|e| bad(format!("bad .npy data ({e})")))?.into_iter().map(|v| v as f32).collect(),
        "u1" => npy.into_vec::<u8>().map_err(|e| bad(format!("bad .npy data ({e})")))?.into_iter().map(|v| v as f32).collect(),
        d => return Err(bad(format!(".npy dtype {d} is not float32, float64, uint16 or uint8"))),
    };
    if data.len() != w * h {
        return Err(bad(format!(".npy holds {} values, its shape says {w}x{h}", data.len())));
    }
    Ok(Plane { width: w, height: h, data })
}
