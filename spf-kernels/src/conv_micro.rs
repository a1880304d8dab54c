//! f32 SIMD microkernels of the convolution engine: register tiles of 4 (or 1) output channels ×
//! up to 4 vectors of output columns (forward), and 4 (or 1) output channels × a few taps with
//! vector partial sums over columns (weight gradient).

use crate::conv_engine::{
    CopyRows, DW_ROWS, DwTask, FwdTask, WgradTask, fwd_task_portable, wgrad_task_portable,
};
use crate::simd::Level;
#[cfg(target_arch = "x86_64")]
use crate::simd::{Avx2, Avx512, Simd};

/// Forward rows of one task at `level`.
pub(crate) fn fwd_task_f32(level: Level, t: &FwdTask<f32>) {
    match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the level was detected on this CPU (Level::detected / Level::available).
        Level::Avx512 => unsafe { fwd_avx512(t) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { fwd_avx2(t) },
        _ => fwd_task_portable(t),
    }
}

/// One depthwise plane at `level` ([`DwTask`]); false (nothing done) where no SIMD kernel
/// covers it: the portable level, or kernel heights other than 3 and 5.
pub(crate) fn dw_task_f32(level: Level, t: &DwTask<f32>) -> bool {
    match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the level was detected on this CPU (Level::detected / Level::available).
        Level::Avx512 => unsafe { dw_avx512(t) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { dw_avx2(t) },
        _ => false,
    }
}

/// `rows` rows of `len` elements from `src` (rows `src_pitch` apart) to `dst` (rows
/// `dst_pitch` apart) at `level`: whole vectors and one masked vector per row, with no
/// `memcpy` call per row (a deep layer's planes have a few rows of a few pixels).
///
/// Safety: the rows lie inside both buffers and do not overlap.
pub(crate) unsafe fn copy_rows_f32(level: Level, rows: CopyRows<f32>) {
    match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the level was detected on this CPU; the rows are the caller's.
        Level::Avx512 => unsafe { copy_rows_avx512(rows) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { copy_rows_avx2(rows) },
        // SAFETY: as the caller's.
        _ => unsafe { rows.portable() },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn copy_rows_avx512(rows: CopyRows<f32>) {
    unsafe { copy_rows_simd::<Avx512>(rows) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn copy_rows_avx2(rows: CopyRows<f32>) {
    unsafe { copy_rows_simd::<Avx2>(rows) }
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn copy_rows_simd<S: Simd>(c: CopyRows<f32>) {
    let l = S::LANES;
    let (whole, rest) = (c.len / l * l, c.len % l);
    for r in 0..c.rows {
        // SAFETY: inside both rows (the caller's); the masked lanes touch nothing.
        unsafe {
            let (s, d) = (c.src.add(r * c.src_pitch), c.dst.add(r * c.dst_pitch));
            let mut i = 0;
            while i < whole {
                S::store(d.add(i), S::load(s.add(i)));
                i += l;
            }
            if rest > 0 {
                S::store_first(d.add(whole), S::load_first(s.add(whole), rest), rest);
            }
        }
    }
}

/// `bytes` bytes from `src` to `dst` with non-temporal (streaming) stores at `level`, so that
/// an output larger than the caches is written without first being read into them; a plain
/// copy at the portable level.
///
/// Safety: both ranges are valid and do not overlap.
pub(crate) unsafe fn stream_copy(level: Level, dst: *mut u8, src: *const u8, bytes: usize) {
    match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: AVX2 was detected (AVX-512F CPUs have it too); the ranges are the caller's.
        Level::Avx2 | Level::Avx512 => unsafe { stream_copy_avx2(dst, src, bytes) },
        // SAFETY: the caller's.
        _ => unsafe { std::ptr::copy_nonoverlapping(src, dst, bytes) },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn stream_copy_avx2(dst: *mut u8, src: *const u8, bytes: usize) {
    use std::arch::x86_64::*;
    // SAFETY (whole body): inside both ranges; streaming stores go to 32-byte aligned
    // addresses (the head up to the first one is a plain copy).
    unsafe {
        let head = dst.align_offset(32).min(bytes);
        std::ptr::copy_nonoverlapping(src, dst, head);
        let (mut d, mut s) = (dst.add(head), src.add(head));
        let mut left = bytes - head;
        while left >= 128 {
            for k in 0..4 {
                let v = _mm256_loadu_si256(s.add(32 * k).cast());
                _mm256_stream_si256(d.add(32 * k).cast(), v);
            }
            (d, s, left) = (d.add(128), s.add(128), left - 128);
        }
        std::ptr::copy_nonoverlapping(s, d, left);
        // Streaming stores are weakly ordered: make them visible before the task ends.
        _mm_sfence();
    }
}

/// Weight-gradient partial sums of one task at `level`.
pub(crate) fn wgrad_task_f32(level: Level, t: &WgradTask<f32>, out: &mut [f32]) {
    match level {
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => unsafe { wgrad_avx512(t, out) },
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => unsafe { wgrad_avx2(t, out) },
        _ => wgrad_task_portable(t, out),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fwd_avx512(t: &FwdTask<f32>) {
    unsafe { fwd_simd::<Avx512>(t) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fwd_avx2(t: &FwdTask<f32>) {
    unsafe { fwd_simd::<Avx2>(t) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn wgrad_avx512(t: &WgradTask<f32>, out: &mut [f32]) {
    unsafe { wgrad_simd::<Avx512>(t, out, 4) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn wgrad_avx2(t: &WgradTask<f32>, out: &mut [f32]) {
    unsafe { wgrad_simd::<Avx2>(t, out, 2) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dw_avx512(t: &DwTask<f32>) -> bool {
    unsafe { dw_simd::<Avx512>(t) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dw_avx2(t: &DwTask<f32>) -> bool {
    unsafe { dw_simd::<Avx2>(t) }
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn dw_simd<S: Simd>(t: &DwTask<f32>) -> bool {
    // SAFETY (both): the caller's task geometry (see DwTask).
    match t.kh {
        3 => unsafe { dw_plane::<S, 3>(t) },
        5 => unsafe { dw_plane::<S, 5>(t) },
        _ => return false,
    }
    true
}

/// Every output row of the plane, [`DW_ROWS`] rows × 2 (or 1) vectors of columns at a time.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn dw_plane<S: Simd, const KH: usize>(t: &DwTask<f32>) {
    let l = S::LANES;
    for oy0 in (0..t.oh).step_by(DW_ROWS) {
        let mut ox0 = 0;
        while ox0 < t.ow {
            // SAFETY: as dw_block's.
            if t.ow - ox0 > l {
                unsafe { dw_block::<S, KH, DW_ROWS, 2>(t, oy0, ox0) };
                ox0 += 2 * l;
            } else {
                unsafe { dw_block::<S, KH, DW_ROWS, 1>(t, oy0, ox0) };
                ox0 += l;
            }
        }
    }
}

/// Output rows `oy0..oy0 + R` (those below `oh`) × `NV` vectors of columns from `ox0` of a
/// depthwise plane with vertical stride and dilation 1: source row `oy0 + j` serves output row
/// `oy0 + r` through kernel row `j − r`, so each source vector is loaded once for up to `KH`
/// rows (the generic tile loads it once per tap). Registers: `R·NV` accumulators, the `KH`
/// weights of one kernel column, `NV` source vectors (15 of AVX2's 16 at 4 × 2 and KH = 5).
///
/// Safety: rows `oy0 .. oy0 + R + KH − 1` of the source, `NV` vectors past `ox0` plus the
/// largest column offset, are inside its buffer ([`DwTask`]).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn dw_block<S: Simd, const KH: usize, const R: usize, const NV: usize>(
    t: &DwTask<f32>,
    oy0: usize,
    ox0: usize,
) {
    let l = S::LANES;
    unsafe {
        let mut acc = [[S::zero(); NV]; R];
        for kx in 0..t.kw {
            let mut wv = [S::zero(); KH];
            for (ky, w) in wv.iter_mut().enumerate() {
                *w = S::splat(*t.w.get_unchecked(ky * t.kw + kx));
            }
            let base = t.src.add(oy0 * t.pitch + *t.cols.get_unchecked(kx) + ox0);
            for j in 0..R + KH - 1 {
                let mut xv = [S::zero(); NV];
                for (v, x) in xv.iter_mut().enumerate() {
                    *x = S::load(base.add(j * t.pitch + v * l));
                }
                for (r, ar) in acc.iter_mut().enumerate() {
                    if j >= r && j - r < KH {
                        for (a, x) in ar.iter_mut().zip(xv) {
                            *a = S::fmadd(wv[j - r], x, *a);
                        }
                    }
                }
            }
        }
        let nvalid = t.ow - ox0;
        for (r, ar) in acc.iter().enumerate().take(t.oh - oy0) {
            store_row::<S, NV>(t.y.add((oy0 + r) * t.ow + ox0), ar, nvalid);
        }
    }
}

/// The first `nvalid` columns of the vectors `row` to `y` (a masked store for a partial last
/// vector, nothing past `nvalid`).
///
/// Safety: `y` holds `nvalid` elements.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store_row<S: Simd, const NV: usize>(y: *mut f32, row: &[S::V; NV], nvalid: usize) {
    let l = S::LANES;
    for (v, a) in row.iter().enumerate() {
        let s = v * l;
        // SAFETY: columns s.. below nvalid (the caller's).
        unsafe {
            if s + l <= nvalid {
                S::store(y.add(s), *a);
            } else if s < nvalid {
                S::store_first(y.add(s), *a, nvalid - s);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn fwd_simd<S: Simd>(t: &FwdTask<f32>) {
    let l = S::LANES;
    let nb = t.cout_g / 4;
    let kg = t.kg;
    let offs = t.offs.as_ptr();
    for oy in t.oy0..t.oy1 {
        // SAFETY (whole block): offsets + row_step·oy + column < source length + slack; output
        // rows oy of the task's channels are its own.
        unsafe {
            let src = t.src.add(oy * t.row_step);
            let y = t.y.add(oy * t.ow);
            let mut ox0 = 0;
            while ox0 < t.ow {
                let nvalid = t.ow - ox0;
                let nv = nvalid.div_ceil(l).min(S::NV_MAX);
                let (s, yo) = (src.add(ox0), y.add(ox0));
                for b in 0..nb {
                    let w = t.wp.as_ptr().add(b * 4 * kg);
                    let yb = yo.add(b * 4 * t.y_cstride);
                    // Four packed channels, S::MR at a time (weights interleaved by 4).
                    for h in 0..4 / S::MR {
                        let (w, yb) = (w.add(h * S::MR), yb.add(h * S::MR * t.y_cstride));
                        macro_rules! go {
                            ($mr:literal, $nv:literal) => {
                                tile::<S, $mr, 4, $nv>(kg, w, s, offs, yb, t.y_cstride, nvalid)
                            };
                        }
                        match (S::MR, nv) {
                            (4, 1) => go!(4, 1),
                            (4, 2) => go!(4, 2),
                            (4, 3) => go!(4, 3),
                            (4, _) => go!(4, 4),
                            (_, 1) => go!(2, 1),
                            (_, 2) => go!(2, 2),
                            (_, 3) => go!(2, 3),
                            (_, 4) => go!(2, 4),
                            (_, 5) => go!(2, 5),
                            (_, _) => go!(2, 6),
                        }
                    }
                }
                for co in nb * 4..t.cout_g {
                    let w = t.wp.as_ptr().add(nb * 4 * kg + (co - nb * 4) * kg);
                    let yb = yo.add(co * t.y_cstride);
                    match nv {
                        1 => tile::<S, 1, 1, 1>(kg, w, s, offs, yb, t.y_cstride, nvalid),
                        2 => tile::<S, 1, 1, 2>(kg, w, s, offs, yb, t.y_cstride, nvalid),
                        3 => tile::<S, 1, 1, 3>(kg, w, s, offs, yb, t.y_cstride, nvalid),
                        4 => tile::<S, 1, 1, 4>(kg, w, s, offs, yb, t.y_cstride, nvalid),
                        5 => tile::<S, 1, 1, 5>(kg, w, s, offs, yb, t.y_cstride, nvalid),
                        _ => tile::<S, 1, 1, 6>(kg, w, s, offs, yb, t.y_cstride, nvalid),
                    }
                }
                ox0 += nv * l;
            }
        }
    }
}

/// `MR` output channels × `NV` vectors of columns: y[m][ox] = Σ_k w[k·WS + m]·src[offs[k] + ox]
/// (`WS`: the packed block width the weights are interleaved by); stores the first `nvalid`
/// columns.
///
/// Register budget: `MR·NV` accumulators, `MR` broadcast weights and one source vector at a
/// time (each source vector is loaded once per tap and used by all `MR` channels). With AVX2's
/// 16 registers a 4 × 3 tile needs 17 and LLVM spilled an accumulator to the stack, a
/// store-to-load round trip in every tap's dependency chain; the 2 × 6 tile needs 15.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn tile<S: Simd, const MR: usize, const WS: usize, const NV: usize>(
    kg: usize,
    w: *const f32,
    src: *const f32,
    offs: *const usize,
    y: *mut f32,
    y_cstride: usize,
    nvalid: usize,
) {
    let l = S::LANES;
    unsafe {
        let mut acc = [[S::zero(); NV]; MR];
        for k in 0..kg {
            let p = src.add(*offs.add(k));
            let mut wv = [S::zero(); MR];
            for (m, wm) in wv.iter_mut().enumerate() {
                *wm = S::splat(*w.add(k * WS + m));
            }
            for v in 0..NV {
                let xv = S::load(p.add(v * l));
                for m in 0..MR {
                    acc[m][v] = S::fmadd(wv[m], xv, acc[m][v]);
                }
            }
        }
        for (m, am) in acc.iter().enumerate() {
            store_row::<S, NV>(y.add(m * y_cstride), am, nvalid);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn wgrad_simd<S: Simd>(t: &WgradTask<f32>, out: &mut [f32], nk_max: usize) {
    let cout_g = t.cout_g;
    let nb = cout_g / 4;
    let co_blocks = (0..nb)
        .map(|b| (b * 4, 4))
        .chain((nb * 4..cout_g).map(|c| (c, 1)));
    let co_blocks: Vec<(usize, usize)> = co_blocks.collect();
    // The task's taps k0..k1, in blocks of nk_max; its output is [cout][k1 − k0].
    let nk_out = t.k1 - t.k0;
    let nkb = nk_out / nk_max;
    let k_blocks: Vec<(usize, usize)> = (0..nkb)
        .map(|b| (t.k0 + b * nk_max, nk_max))
        .chain((t.k0 + nkb * nk_max..t.k1).map(|k| (k, 1)))
        .collect();
    for gi in 0..t.groups {
        // SAFETY: pointers stay inside dy (cout·dy_cstride) and the source (+ slack).
        unsafe {
            let src = t.src.add(gi * t.src_gstride);
            let dy = t.dy.add(gi * cout_g * t.dy_cstride);
            let og = out.as_mut_ptr().add(gi * cout_g * nk_out);
            for &(co, mr) in &co_blocks {
                for &(k0, nk) in &k_blocks {
                    let d = dy.add(co * t.dy_cstride);
                    let o = t.offs.as_ptr().add(k0);
                    let dst = og.add(co * nk_out + (k0 - t.k0));
                    macro_rules! go {
                        ($mr:literal, $nk:literal) => {
                            wtile::<S, $mr, $nk>(d, t.dy_cstride, src, o, t, dst, nk_out)
                        };
                    }
                    match (mr, nk) {
                        (4, 4) => go!(4, 4),
                        (4, 2) => go!(4, 2),
                        (4, _) => go!(4, 1),
                        (_, 4) => go!(1, 4),
                        (_, 2) => go!(1, 2),
                        _ => go!(1, 1),
                    }
                }
            }
        }
    }
}

/// dW[m][j] += Σ_{oy, ox} dy[m][oy][ox] · src[offs[j] + oy·row_step + ox]; `out` rows are
/// `out_stride` apart.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn wtile<S: Simd, const MR: usize, const NK: usize>(
    dy: *const f32,
    dy_cstride: usize,
    src: *const f32,
    offs: *const usize,
    t: &WgradTask<f32>,
    out: *mut f32,
    out_stride: usize,
) {
    let l = S::LANES;
    unsafe {
        let mut acc = [[S::zero(); NK]; MR];
        let mut off = [0usize; NK];
        for (j, o) in off.iter_mut().enumerate() {
            *o = *offs.add(j);
        }
        for oy in t.oy0..t.oy1 {
            let d = dy.add(oy * t.owr);
            let s = src.add(oy * t.row_step);
            let mut ox = 0;
            while ox < t.owr {
                let mut dv = [S::zero(); MR];
                for (m, v) in dv.iter_mut().enumerate() {
                    *v = S::load(d.add(m * dy_cstride + ox));
                }
                for j in 0..NK {
                    let sv = S::load(s.add(off[j] + ox));
                    for m in 0..MR {
                        acc[m][j] = S::fmadd(dv[m], sv, acc[m][j]);
                    }
                }
                ox += l;
            }
        }
        for m in 0..MR {
            for j in 0..NK {
                *out.add(m * out_stride + j) += S::hsum(acc[m][j]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The streaming copy at every level equals the source for every head misalignment and
    /// length around its 128-byte blocks, and writes nothing outside the destination range.
    #[test]
    fn stream_copy_copies_exactly_the_range() {
        let src: Vec<u8> = (0..1200u32).map(|i| (i * 7 + 3) as u8).collect();
        for level in Level::available() {
            for off in 0..40 {
                for len in [0, 1, 31, 32, 33, 127, 128, 129, 300, 1000] {
                    let mut dst = vec![0xAAu8; 1100];
                    // SAFETY: off + len ≤ 1040 < 1100 and 3 + len ≤ 1003 < 1200; two buffers.
                    unsafe {
                        stream_copy(level, dst.as_mut_ptr().add(off), src[3..].as_ptr(), len)
                    };
                    assert_eq!(
                        &dst[off..off + len],
                        &src[3..3 + len],
                        "{level:?} {off} {len}"
                    );
                    assert!(
                        dst[..off]
                            .iter()
                            .chain(&dst[off + len..])
                            .all(|&b| b == 0xAA)
                    );
                }
            }
        }
    }
}
