//! A fast path for the depth files of most datasets: 16-bit greyscale, non-interlaced PNG
//! (Taskonomy, ScanNet, 7-Scenes, 3DMatch, users' own maps).
//!
//! Why: a profile of the factory put the general decoder (image/png) at 45 % of a frame, a
//! third in fdeflate's inflate and a third in the Paeth unfilter, which for 2 bytes per
//! pixel runs one pixel at a time on a chain that waits for the pixel on its left. Here
//! libdeflate inflates the whole stream (about twice as fast on these files), and runs of
//! Paeth rows are unfiltered [`ROWS`] rows at once, each row one pixel behind the one above
//! (a wavefront): the rows' chains are independent, so the CPU overlaps them.
//!
//! Anything else (another colour type or depth, interlacing, a bad CRC, a corrupt stream)
//! gives `None`, and the caller decodes with the general decoder, which also words the
//! errors. The output equals the general decoder's, value for value (tested).

use std::cell::RefCell;

use super::plane::{Plane, MAX_SIDE};

/// Paeth rows unfiltered together (a multiple of 4: one SSE2 vector per 4 rows). On the
/// Taskonomy frame, in one process: 0.49-0.50 ms with 8, 0.52-0.53 ms with 4, 0.57 ms with 4
/// and no 8-step blocks (per image; a run of fewer Paeth rows takes the one-row path).
const ROWS: usize = 8;

const SIGNATURE: &[u8; 8] = b"\x89PNG\r\n\x1a\n";

thread_local! {
    // A libdeflate context per thread (it holds its tables; cheap to reuse).
    static INFLATER: RefCell<Option<libdeflater::Decompressor>> = const { RefCell::new(None) };
}

/// Decodes a 16-bit greyscale non-interlaced PNG, or `None` for anything else.
pub fn decode_gray16(bytes: &[u8]) -> Option<Plane<u16>> {
    let (width, height, idat) = parse(bytes)?;
    let (w, h) = (width as usize, height as usize);
    let stride = 1 + 2 * w;
    let size = h.checked_mul(stride)?;
    // Deflate expands at most 1032:1; a header promising more than the stream can hold is
    // left to the general decoder (and its limits) instead of allocating for it here.
    if size / 1032 > idat.len() + 1 {
        return None;
    }
    let mut raw = vec![0u8; size];
    let n = INFLATER.with(|cell| {
        let mut slot = cell.borrow_mut();
        let d = slot.get_or_insert_with(libdeflater::Decompressor::new);
        d.zlib_decompress(&idat, &mut raw).ok()
    })?;
    if n != raw.len() {
        return None;
    }
    unfilter(&mut raw, w, h)?;
    let mut data = vec![0u16; w * h];
    for (dst, row) in data.chunks_exact_mut(w).zip(raw.chunks_exact(stride)) {
        for (d, px) in dst.iter_mut().zip(row[1..].chunks_exact(2)) {
            *d = u16::from_be_bytes([px[0], px[1]]);
        }
    }
    Some(Plane { width: w, height: h, data })
}

/// Checks the signature, the header and every chunk's CRC; returns the size and the image
/// data (the IDAT chunks' contents, joined).
fn parse(bytes: &[u8]) -> Option<(u32, u32, std::borrow::Cow<'_, [u8]>)> {
    let mut rest = bytes.strip_prefix(SIGNATURE)?;
    let mut size = None;
    let mut idat: Vec<&[u8]> = Vec::new();
    loop {
        let len = u32::from_be_bytes(rest.get(..4)?.try_into().ok()?) as usize;
        let chunk = rest.get(4..8 + len)?; // type and data
        let crc = u32::from_be_bytes(rest.get(8 + len..12 + len)?.try_into().ok()?);
        if crc32fast::hash(chunk) != crc {
            return None;
        }
        let (kind, data) = chunk.split_at(4);
        rest = &rest[12 + len..];
        match kind {
            b"IHDR" if size.is_none() => {
                // width, height, bit depth 16, colour type 0 (grey), compression, filter and
                // interlace methods 0.
                if data.len() != 13 || data[8..] != [16, 0, 0, 0, 0] {
                    return None;
                }
                let w = u32::from_be_bytes(data[0..4].try_into().ok()?);
                let h = u32::from_be_bytes(data[4..8].try_into().ok()?);
                // Larger sides go to the general decoder (and its limits).
                if w == 0 || h == 0 || w as usize > MAX_SIDE || h as usize > MAX_SIDE {
                    return None;
                }
                size = Some((w, h));
            }
            _ if size.is_none() => return None, // IHDR must come first
            b"IDAT" => idat.push(data),
            b"IEND" => break,
            // Other critical chunks (upper-case first letter) are not for greyscale images.
            _ if kind[0] & 0x20 == 0 => return None,
            _ => {} // ancillary chunks (pHYs, text, ...) say nothing about the values
        }
    }
    let (w, h) = size?;
    let data = match idat.as_slice() {
        [] => return None,
        [one] => std::borrow::Cow::Borrowed(*one),
        many => std::borrow::Cow::Owned(many.concat()),
    };
    Some((w, h, data))
}

/// Unfilters the inflated rows (filter byte, then 2 w bytes) in place; `None` for an
/// unknown filter type.
fn unfilter(raw: &mut [u8], w: usize, h: usize) -> Option<()> {
    let stride = 1 + 2 * w;
    let zero = vec![0u8; 2 * w];
    let mut scratch = Vec::with_capacity(w);
    let mut r = 0;
    while r < h {
        let (done, todo) = raw.split_at_mut(r * stride);
        let prev: &[u8] = if r == 0 { &zero } else { &done[(r - 1) * stride + 1..] };
        let run = todo.chunks_exact(stride).take(ROWS).take_while(|row| row[0] == 4).count();
        if run == ROWS {
            paeth_wavefront(prev, &mut todo[..ROWS * stride], w, &mut scratch);
            r += ROWS;
            continue;
        }
        let (filter, row) = todo[..stride].split_first_mut().expect("stride >= 1");
        match *filter {
            0 => {}
            1 => {
                for i in 2..row.len() {
                    row[i] = row[i].wrapping_add(row[i - 2]);
                }
            }
            2 => row.iter_mut().zip(prev).for_each(|(x, &b)| *x = x.wrapping_add(b)),
            3 => {
                for i in 0..row.len() {
                    let a = if i >= 2 { row[i - 2] as u16 } else { 0 };
                    row[i] = row[i].wrapping_add(((a + prev[i] as u16) / 2) as u8);
                }
            }
            4 => paeth_rows::<1>(prev, &mut todo[..stride], w),
            _ => return None,
        }
        r += 1;
    }
    Some(())
}

/// The Paeth predictor (stb_image's branch-free form of the PNG specification's).
#[inline(always)]
fn paeth(a: i16, b: i16, c: i16) -> i16 {
    let thresh = c * 3 - (a + b);
    let (lo, hi) = (a.min(b), a.max(b));
    let t0 = if hi <= thresh { lo } else { c };
    if thresh <= lo {
        hi
    } else {
        t0
    }
}

/// Unfilters [`ROWS`] consecutive Paeth rows below `prev`: with SSE2 on x86_64, else with
/// the scalar wavefront [`paeth_rows`].
fn paeth_wavefront(prev: &[u8], rows: &mut [u8], w: usize, scratch: &mut Vec<u32>) {
    #[cfg(target_arch = "x86_64")]
    {
        paeth_rows_sse2::<{ ROWS / 4 }>(prev, rows, w, scratch)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = scratch;
        paeth_rows::<ROWS>(prev, rows, w)
    }
}

/// [`paeth_rows`] with each 4 rows' bytes in the 8 lanes of an SSE2 vector (row k in lanes
/// 2k, 2k + 1). Row k's pixel above at step i is row k - 1's result of step i - 1, so the
/// whole state stays in registers: b is the last result shifted up one row (row 0's from
/// `prev`), c the last b, a the last result; only each row's filtered bytes are loaded and
/// its results stored.
#[cfg(target_arch = "x86_64")]
fn paeth_rows_sse2<const V: usize>(prev: &[u8], rows: &mut [u8], w: usize, above: &mut Vec<u32>) {
    use std::arch::x86_64::*;
    let k = 4 * V;
    let stride = 1 + 2 * w;
    assert!(prev.len() >= 2 * w && rows.len() == k * stride);
    // Row 0's pixels above as 16-bit lane pairs, so a step loads its pair with one movd.
    above.clear();
    above.extend(prev[..2 * w].chunks_exact(2).map(|p| p[0] as u32 | (p[1] as u32) << 16));
    // SAFETY: SSE2 is part of x86_64.
    let zero = unsafe { _mm_setzero_si128() };
    let mut state = Wavefront::<V> { base: rows.as_mut_ptr(), above: above.as_ptr(), stride, w, r: [zero; V], last_b: [zero; V] };
    // SAFETY: see `Wavefront::step` and `block`; the steps where some row lies outside 0..w
    // (the first and last k - 1) check each row, the others need not, and runs of 8 of
    // those go as blocks.
    unsafe {
        for i in 0..k - 1 {
            state.step::<true>(i);
        }
        let mut i = k - 1;
        while i + 8 <= w {
            state.block(i);
            i += 8;
        }
        while i < w {
            state.step::<false>(i);
            i += 1;
        }
        for i in w.max(k - 1)..w + k - 1 {
            state.step::<true>(i);
        }
    }
}

/// The registers of [`paeth_rows_sse2`]: the last step's results (row 4 v + l in 16-bit
/// lanes 2 l, 2 l + 1 of vector v) and its pixels above.
#[cfg(target_arch = "x86_64")]
struct Wavefront<const V: usize> {
    base: *mut u8,
    /// Row 0's pixels above, one u32 (two 16-bit lanes) per pixel.
    above: *const u32,
    stride: usize,
    w: usize,
    r: [std::arch::x86_64::__m128i; V],
    last_b: [std::arch::x86_64::__m128i; V],
}

#[cfg(target_arch = "x86_64")]
impl<const V: usize> Wavefront<V> {
    /// One step of vector v: `x` holds its rows' filtered bytes (16-bit lanes) and `top` the
    /// pixel above its first row in lanes 0, 1 (zero elsewhere). Returns the new results
    /// and the pixel above the next vector's first row (this vector's last row, last step).
    #[inline(always)]
    unsafe fn advance(
        &mut self,
        v: usize,
        x: std::arch::x86_64::__m128i,
        top: std::arch::x86_64::__m128i,
    ) -> (std::arch::x86_64::__m128i, std::arch::x86_64::__m128i) {
        use std::arch::x86_64::*;
        let b = _mm_or_si128(_mm_slli_si128::<4>(self.r[v]), top);
        let next_top = _mm_srli_si128::<12>(self.r[v]);
        let (a, c) = (self.r[v], self.last_b[v]);
        // paeth(a, b, c), stb_image's form, on 8 lanes.
        let thresh = _mm_sub_epi16(_mm_add_epi16(_mm_add_epi16(c, c), c), _mm_add_epi16(a, b));
        let (lo, hi) = (_mm_min_epi16(a, b), _mm_max_epi16(a, b));
        let hi_above = _mm_cmpgt_epi16(hi, thresh);
        let t0 = _mm_or_si128(_mm_and_si128(hi_above, c), _mm_andnot_si128(hi_above, lo));
        let thresh_above = _mm_cmpgt_epi16(thresh, lo);
        let pred = _mm_or_si128(_mm_and_si128(thresh_above, t0), _mm_andnot_si128(thresh_above, hi));
        self.r[v] = _mm_and_si128(_mm_add_epi16(x, pred), _mm_set1_epi16(0xff));
        self.last_b[v] = b;
        (self.r[v], next_top)
    }

    /// Step i: row k's pixel i - k, for the rows k with i - k in 0..w.
    ///
    /// SAFETY: `base` holds 4 V rows of `stride` = 1 + 2 w bytes and `above` w values;
    /// without `EDGE`, i - k must lie in 0..w for every row k (4 V - 1 <= i < w). Every
    /// access is then to row k's pixel j < w, inside its row. SSE2 is part of x86_64.
    #[inline(always)]
    unsafe fn step<const EDGE: bool>(&mut self, i: usize) {
        use std::arch::x86_64::*;
        let (base, stride, w) = (self.base, self.stride, self.w);
        let zero = _mm_setzero_si128();
        let mut top = if !EDGE || i < w { _mm_cvtsi32_si128(*self.above.add(i) as i32) } else { zero };
        for v in 0..V {
            // This step's filtered bytes: row k's pixel i - k, as 16-bit word k - 4 v.
            let mut x = zero;
            macro_rules! load {
                ($l:literal) => {
                    let j = i.wrapping_sub(4 * v + $l);
                    if !EDGE || j < w {
                        let at = base.add((4 * v + $l) * stride + 1 + 2 * j);
                        x = _mm_insert_epi16::<$l>(x, std::ptr::read_unaligned(at as *const u16) as i32);
                    }
                };
            }
            load!(0);
            load!(1);
            load!(2);
            load!(3);
            let (mut r, next_top) = self.advance(v, _mm_unpacklo_epi8(x, zero), top);
            top = next_top;
            if EDGE && i < 4 * V - 1 {
                // Rows below i have not started: their left and upper-left pixels are 0.
                let row = (4 * v) as i16;
                let rows = _mm_set_epi16(row + 3, row + 3, row + 2, row + 2, row + 1, row + 1, row, row);
                let started = _mm_cmplt_epi16(rows, _mm_set1_epi16(i as i16 + 1));
                r = _mm_and_si128(r, started);
                self.r[v] = r;
                self.last_b[v] = _mm_and_si128(self.last_b[v], started);
            }
            let out = _mm_packus_epi16(r, r);
            macro_rules! store {
                ($l:literal) => {
                    let j = i.wrapping_sub(4 * v + $l);
                    if !EDGE || j < w {
                        let at = base.add((4 * v + $l) * stride + 1 + 2 * j);
                        std::ptr::write_unaligned(at as *mut u16, _mm_extract_epi16::<$l>(out) as u16);
                    }
                };
            }
            store!(0);
            store!(1);
            store!(2);
            store!(3);
        }
    }

    /// Steps i0..i0 + 8 as [`Self::step`], with each row's 8 filtered pixels loaded at once
    /// and transposed (8 shuffles instead of 32 inserts) and the results transposed back
    /// into one 16-byte store per row.
    ///
    /// SAFETY: as `step` without `EDGE`, for i0 and i0 + 7: 4 V - 1 <= i0 and i0 + 8 <= w.
    #[inline(always)]
    unsafe fn block(&mut self, i0: usize) {
        use std::arch::x86_64::*;
        let (base, stride) = (self.base, self.stride);
        let zero = _mm_setzero_si128();
        let row_at = |k: usize| base.add(k * stride + 1 + 2 * (i0 - k)) as *mut __m128i;
        // xs[v][q]: steps 2q and 2q + 1 of vector v's rows (words 0-3: step 2q, row l in
        // word l; words 4-7: step 2q + 1).
        let mut xs = [[zero; 4]; V];
        for (v, xv) in xs.iter_mut().enumerate() {
            let l: [__m128i; 4] = std::array::from_fn(|l| _mm_loadu_si128(row_at(4 * v + l)));
            let (t0, t1) = (_mm_unpacklo_epi16(l[0], l[1]), _mm_unpackhi_epi16(l[0], l[1]));
            let (t2, t3) = (_mm_unpacklo_epi16(l[2], l[3]), _mm_unpackhi_epi16(l[2], l[3]));
            *xv = [_mm_unpacklo_epi32(t0, t2), _mm_unpackhi_epi32(t0, t2), _mm_unpacklo_epi32(t1, t3), _mm_unpackhi_epi32(t1, t3)];
        }
        // outs[v][q]: the results of steps 2q, 2q + 1, bytes in the layout of xs.
        let mut outs = [[zero; 4]; V];
        for q in 0..4 {
            let mut pair = [[zero; 2]; V];
            for (h, step) in [(0, 2 * q), (1, 2 * q + 1)] {
                let mut top = _mm_cvtsi32_si128(*self.above.add(i0 + step) as i32);
                for v in 0..V {
                    let x = if h == 0 { _mm_unpacklo_epi8(xs[v][q], zero) } else { _mm_unpackhi_epi8(xs[v][q], zero) };
                    let (r, next_top) = self.advance(v, x, top);
                    pair[v][h] = r;
                    top = next_top;
                }
            }
            for v in 0..V {
                outs[v][q] = _mm_packus_epi16(pair[v][0], pair[v][1]);
            }
        }
        for (v, o) in outs.iter().enumerate() {
            // Back from (step, row) to (row, step): words M[s][l] -> row l's 8 steps.
            let (a0, a1) = (_mm_unpacklo_epi16(o[0], o[1]), _mm_unpackhi_epi16(o[0], o[1]));
            let (a2, a3) = (_mm_unpacklo_epi16(o[2], o[3]), _mm_unpackhi_epi16(o[2], o[3]));
            let (b0, b1) = (_mm_unpacklo_epi16(a0, a1), _mm_unpackhi_epi16(a0, a1));
            let (b2, b3) = (_mm_unpacklo_epi16(a2, a3), _mm_unpackhi_epi16(a2, a3));
            _mm_storeu_si128(row_at(4 * v), _mm_unpacklo_epi64(b0, b2));
            _mm_storeu_si128(row_at(4 * v + 1), _mm_unpackhi_epi64(b0, b2));
            _mm_storeu_si128(row_at(4 * v + 2), _mm_unpacklo_epi64(b1, b3));
            _mm_storeu_si128(row_at(4 * v + 3), _mm_unpackhi_epi64(b1, b3));
        }
    }
}

/// Unfilters `K` consecutive Paeth rows (each a filter byte and 2 w bytes) below `prev`.
/// Step i does pixel i - k of row k, for every k: row k's pixel j needs row k - 1's
/// pixels j and j - 1 (done at steps before i) and its own pixel j - 1 (done at step i - 1),
/// and the K rows' dependency chains run side by side.
#[inline(always)]
fn paeth_rows<const K: usize>(prev: &[u8], rows: &mut [u8], w: usize) {
    let stride = 1 + 2 * w;
    assert!(prev.len() >= 2 * w && rows.len() == K * stride);
    // Left (a) and upper-left (c) neighbours of each row's next pixel, per byte.
    let mut a = [[0i16; 2]; K];
    let mut c = [[0i16; 2]; K];
    for i in 0..w + K - 1 {
        for k in 0..K {
            let j = i.wrapping_sub(k);
            if j >= w {
                continue;
            }
            let x = k * stride + 1 + 2 * j;
            // SAFETY: j < w, so x + 1 < (k + 1) * stride <= rows.len(), and the row above's
            // bytes lie at x - stride (k > 0) or at 2 j in prev (len >= 2 w), checked above.
            unsafe {
                let (b0, b1) = if k == 0 {
                    (*prev.get_unchecked(2 * j) as i16, *prev.get_unchecked(2 * j + 1) as i16)
                } else {
                    (*rows.get_unchecked(x - stride) as i16, *rows.get_unchecked(x + 1 - stride) as i16)
                };
                let p = rows.as_mut_ptr().add(x);
                let v0 = (*p).wrapping_add(paeth(a[k][0], b0, c[k][0]) as u8);
                let v1 = (*p.add(1)).wrapping_add(paeth(a[k][1], b1, c[k][1]) as u8);
                *p = v0;
                *p.add(1) = v1;
                a[k] = [v0 as i16, v1 as i16];
                c[k] = [b0, b1];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;

    fn encode(w: u32, h: u32, values: &[u16], filter: FilterType) -> Vec<u8> {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
        let mut out = Vec::new();
        PngEncoder::new_with_quality(&mut out, CompressionType::Fast, filter).write_image(&bytes, w, h, image::ExtendedColorType::L16).unwrap();
        out
    }

    fn general(bytes: &[u8]) -> Vec<u16> {
        image::load_from_memory_with_format(bytes, image::ImageFormat::Png).unwrap().into_luma16().into_raw()
    }

    #[test]
    fn same_values_as_the_general_decoder_for_every_filter() {
        let mut rng = crate::util::seed::rng(11, &[]);
        for (w, h) in [(1, 1), (1, 9), (7, 1), (5, 4), (33, 17), (64, 11)] {
            // Smooth ramps (Paeth's home ground), random noise and runs of no data.
            let values: Vec<u16> = (0..w * h)
                .map(|i| match rand::RngExt::random_range(&mut rng, 0..6u32) {
                    0 => u16::MAX,
                    1 => rand::RngExt::random(&mut rng),
                    _ => (1000 + 37 * (i % w) + 91 * (i / w)) as u16,
                })
                .collect();
            for filter in [FilterType::NoFilter, FilterType::Sub, FilterType::Up, FilterType::Avg, FilterType::Paeth, FilterType::Adaptive] {
                let png = encode(w, h, &values, filter);
                let fast = decode_gray16(&png).unwrap_or_else(|| panic!("{w}x{h} {filter:?}: not taken"));
                assert_eq!((fast.width, fast.height), (w as usize, h as usize));
                assert_eq!(fast.data, values, "{w}x{h} {filter:?}");
                assert_eq!(fast.data, general(&png));
            }
        }
    }

    #[test]
    fn real_depth_files_decode_as_with_the_general_decoder() {
        let real = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real");
        let mut n = 0;
        for e in walkdir::WalkDir::new(&real).into_iter().filter_map(Result::ok) {
            let p = e.path();
            if p.extension().is_none_or(|x| x != "png") {
                continue;
            }
            let bytes = std::fs::read(p).unwrap();
            let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).unwrap();
            if let image::DynamicImage::ImageLuma16(buf) = img {
                let fast = decode_gray16(&bytes).unwrap_or_else(|| panic!("fast path not taken: {}", p.display()));
                assert_eq!(fast.data, buf.into_raw(), "{}", p.display());
                n += 1;
            } else {
                assert!(decode_gray16(&bytes).is_none(), "{}", p.display());
            }
        }
        assert!(n >= 12, "only {n} 16-bit PNGs under {}", real.display());
    }

    #[test]
    fn paeth_rows_of_every_width() {
        // Rows filtered here (Paeth throughout, so the wavefront runs), unfiltered back.
        let mut rng = crate::util::seed::rng(12, &[]);
        for w in 1..=9 {
            let h = 9;
            let img: Vec<u8> = (0..h * 2 * w).map(|_| rand::RngExt::random(&mut rng)).collect();
            let mut raw = vec![0u8; h * (1 + 2 * w)];
            for r in 0..h {
                raw[r * (1 + 2 * w)] = 4;
                for i in 0..2 * w {
                    let px = |r: usize, i: usize| if r < h && i < 2 * w { img[r * 2 * w + i] as i16 } else { 0 };
                    let a = if i >= 2 { px(r, i - 2) } else { 0 };
                    let b = if r >= 1 { px(r - 1, i) } else { 0 };
                    let c = if r >= 1 && i >= 2 { px(r - 1, i - 2) } else { 0 };
                    raw[r * (1 + 2 * w) + 1 + i] = img[r * 2 * w + i].wrapping_sub(paeth(a, b, c) as u8);
                }
            }
            unfilter(&mut raw, w, h).unwrap();
            let back: Vec<u8> = raw.chunks_exact(1 + 2 * w).flat_map(|r| r[1..].to_vec()).collect();
            assert_eq!(back, img, "width {w}");
        }
    }

    /// A PNG of random filtered rows (filter types from `filters`), the IDAT split at
    /// random: what any encoder could write, and what the general decoder must agree with.
    fn random_png(rng: &mut rand_chacha::ChaCha8Rng, w: usize, h: usize, filters: std::ops::Range<u8>) -> Vec<u8> {
        use rand::RngExt;
        use std::io::Write;
        let mut raw = Vec::new();
        for _ in 0..h {
            raw.push(rng.random_range(filters.clone()));
            raw.extend((0..2 * w).map(|_| rng.random::<u8>()));
        }
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(&raw).unwrap();
        let idat = z.finish().unwrap();
        let mut png = SIGNATURE.to_vec();
        let mut chunk = |kind: &[u8], data: &[u8]| {
            png.extend((data.len() as u32).to_be_bytes());
            let body = [kind, data].concat();
            png.extend(&body);
            png.extend(crc32fast::hash(&body).to_be_bytes());
        };
        let mut ihdr = (w as u32).to_be_bytes().to_vec();
        ihdr.extend((h as u32).to_be_bytes());
        ihdr.extend([16, 0, 0, 0, 0]);
        chunk(b"IHDR", &ihdr);
        chunk(b"tEXt", b"Comment\0ancillary chunks are skipped");
        let mut rest = &idat[..];
        while !rest.is_empty() {
            let n = rng.random_range(1..=rest.len());
            chunk(b"IDAT", &rest[..n]);
            rest = &rest[n..];
        }
        chunk(b"IEND", b"");
        png
    }

    #[test]
    fn random_rows_of_every_filter_agree_with_the_general_decoder() {
        let mut rng = crate::util::seed::rng(13, &[]);
        for case in 0..300 {
            let (w, h) = (rand::RngExt::random_range(&mut rng, 1..40usize), rand::RngExt::random_range(&mut rng, 1..24usize));
            // Mostly Paeth runs (the wavefront and its 8-step blocks), and some unknown filter
            // types (5), which both decoders refuse.
            let filters = if case % 10 == 9 {
                0..6
            } else if case % 2 == 0 {
                4..5
            } else {
                0..5
            };
            let png = random_png(&mut rng, w, h, filters);
            let general = image::load_from_memory_with_format(&png, image::ImageFormat::Png).ok().map(|i| i.into_luma16().into_raw());
            assert_eq!(decode_gray16(&png).map(|p| p.data), general, "case {case}: {w}x{h}");
        }
    }

    #[test]
    fn other_files_are_left_to_the_general_decoder() {
        let png = encode(6, 5, &[500; 30], FilterType::Paeth);
        assert!(decode_gray16(&png).is_some());
        // 8-bit, colour, a flipped data byte (CRC), truncation, no IEND, not a PNG.
        let mut eight = Vec::new();
        PngEncoder::new(&mut eight).write_image(&[7u8; 30], 6, 5, image::ExtendedColorType::L8).unwrap();
        assert!(decode_gray16(&eight).is_none());
        let mut rgb = Vec::new();
        PngEncoder::new(&mut rgb).write_image(&[7u8; 90], 6, 5, image::ExtendedColorType::Rgb8).unwrap();
        assert!(decode_gray16(&rgb).is_none());
        let mut flipped = png.clone();
        let at = flipped.len() - 20;
        flipped[at] ^= 1;
        assert!(decode_gray16(&flipped).is_none());
        assert!(decode_gray16(&png[..png.len() - 30]).is_none());
        assert!(decode_gray16(&png[..png.len() - 12]).is_none());
        assert!(decode_gray16(b"not a png at all").is_none());
        // A header promising far more than the stream could inflate to (checked before any
        // allocation), with valid CRCs.
        let mut rng = crate::util::seed::rng(14, &[]);
        let mut huge = random_png(&mut rng, 4, 4, 4..5);
        huge[16..24].copy_from_slice(&[0, 0, 0x3e, 0x80, 0, 0, 0x3e, 0x80]); // 16000 x 16000
        let crc = crc32fast::hash(&huge[12..29]).to_be_bytes();
        huge[29..33].copy_from_slice(&crc);
        assert!(parse(&huge).is_some_and(|(w, h, _)| (w, h) == (16000, 16000)));
        assert!(decode_gray16(&huge).is_none());
    }
}
