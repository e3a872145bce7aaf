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

/// The narrowest map `pcmf infer` recovers, in pixels a side. The plane solver samples the
/// map on a grid of up to 96 points along its longer side and needs planes of at least 2 %
/// of those samples; the focal network needs angles between surfaces. Below 16 pixels a side
/// a map cannot hold two planes of more than a handful of pixels.
pub const MIN_SIDE: usize = 16;

/// The fewest valid pixels `pcmf infer` recovers from: half of the tiny networks' 2,048 points
/// a pass (the paper's network draws 20,000). Below it, every point of the cloud is drawn more
/// than twice a pass on average, and the shift and focal answers rest on a few hundred depths.
pub const MIN_VALID_PIXELS: usize = 1024;

/// The share of valid pixels under which a map is marked sparse (the factory's default
/// `min_valid_fraction`: training skips such frames, so the networks never saw one).
pub const SPARSE_SHARE: f64 = 0.05;

/// Refuses a map too small to say anything about its focal or shift (the reason names the
/// sizes and the minimums); returns the warnings of a map that passes but is weak.
pub fn check_size(map: &Plane<f32>, path: &Path) -> Result<Vec<String>, FrameError> {
    let (w, h) = (map.width, map.height);
    if w < MIN_SIDE || h < MIN_SIDE {
        return Err(FrameError::new(path, format!("map is {w}x{h}: too small to recover a focal or shift from (at least {MIN_SIDE}x{MIN_SIDE} pixels)")));
    }
    let valid = map.data.iter().filter(|&&v| v > 0.0).count();
    if valid < MIN_VALID_PIXELS {
        return Err(FrameError::new(path, format!("map has {valid} valid pixels: too few to recover a focal or shift from (at least {MIN_VALID_PIXELS})")));
    }
    let share = valid as f64 / (w * h) as f64;
    let mut warnings = Vec::new();
    if share < SPARSE_SHARE {
        warnings.push(format!(
            "sparse: {:.1} % of pixels are valid (the networks were trained on maps with at least {:.0} %)",
            100.0 * share,
            100.0 * SPARSE_SHARE
        ));
    }
    Ok(warnings)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn map(w: usize, h: usize, valid: usize) -> Plane<f32> {
        Plane { width: w, height: h, data: (0..w * h).map(|i| if i < valid { 1.0 } else { 0.0 }).collect() }
    }

    #[test]
    fn maps_below_the_minimums_are_refused_and_sparse_ones_warned() {
        let p = Path::new("m.npy");
        for (w, h) in [(1, 1), (4, 4), (15, 200), (200, 15)] {
            let e = check_size(&map(w, h, w * h), p).unwrap_err().to_string();
            assert!(e.contains(&format!("{w}x{h}")) && e.contains("at least 16x16") && e.ends_with("m.npy"), "{e}");
        }
        // 16 x 16 is wide enough, but 256 pixels are too few; 32 x 32 all valid is the first to pass.
        let e = check_size(&map(16, 16, 256), p).unwrap_err().to_string();
        assert!(e.contains("256 valid pixels") && e.contains("at least 1024"), "{e}");
        assert_eq!(check_size(&map(32, 32, 1024), p).unwrap(), Vec::<String>::new());
        assert!(check_size(&map(32, 32, 1023), p).is_err());
        // 1,100 of 40,000 pixels (2.75 %): recovered, with a warning.
        let w = check_size(&map(200, 200, 1100), p).unwrap();
        assert_eq!(w.len(), 1);
        assert!(w[0].starts_with("sparse: 2.8 %"), "{w:?}");
        assert!(check_size(&map(200, 200, 2000), p).unwrap().is_empty(), "5 % is not sparse");
    }
}
