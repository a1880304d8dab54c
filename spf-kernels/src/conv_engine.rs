//! The convolution engine shared by every convolution kernel: a zero-padded, column-phase-split
//! copy of the input ("source") in which every (input channel, tap) of an output row is one
//! contiguous run, so that forward, input-gradient (a forward pass over the zero-inserted output
//! gradient with flipped weights) and weight-gradient all reduce to dense row kernels.
//!
//! Source layout per channel: `hp` rows × `sw` column phases × `wq` columns, where padded column
//! `j·sw + p` is stored at phase `p`, index `j`. Output column `ox` of tap `kx` then reads phase
//! `(kx·dw) mod sw` at index `ox + ⌊kx·dw / sw⌋`: contiguous in `ox` for every stride.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::float::{Float, SyncPtr, assume_init, uninit};
use crate::simd::Level;

/// `$body` with `$a` bound to the activation `$act` as a value whose variant is known where
/// the body is compiled: one copy of the body per activation, so that `$a.apply` and
/// `$a.derivative` inline without a match per element and the loops vectorise.
macro_rules! per_activation {
    ($act:expr, $a:ident, $body:expr) => {
        match $act {
            Activation::None => {
                let $a = Activation::None;
                $body
            }
            Activation::Relu => {
                let $a = Activation::Relu;
                $body
            }
            Activation::Relu6 => {
                let $a = Activation::Relu6;
                $body
            }
            Activation::LeakyRelu(s) => {
                let $a = Activation::LeakyRelu(s);
                $body
            }
            Activation::Silu => {
                let $a = Activation::Silu;
                $body
            }
        }
    };
}
pub(crate) use per_activation;

/// `$body` with `$f` bound to `v ↦ act(v + b)`, one copy of the body per activation
/// ([`per_activation`]).
macro_rules! with_act {
    ($act:expr, $b:expr, $f:ident, $body:expr) => {{
        let b = $b;
        per_activation!($act, a, {
            let $f = |v| a.apply(v + b);
            $body
        })
    }};
}

/// Activation applied in the fused epilogue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// Identity.
    None,
    /// max(x, 0).
    Relu,
    /// min(max(x, 0), 6).
    Relu6,
    /// x if x ≥ 0 else slope·x.
    LeakyRelu(f32),
    /// x·σ(x).
    Silu,
}

impl Activation {
    /// The activation of `v`.
    #[inline]
    pub(crate) fn apply<T: Float>(self, v: T) -> T {
        match self {
            Activation::None => v,
            Activation::Relu => {
                if v > T::ZERO {
                    v
                } else {
                    T::ZERO
                }
            }
            Activation::Relu6 => {
                let six = T::from_f64(6.0);
                if v > six {
                    six
                } else if v > T::ZERO {
                    v
                } else {
                    T::ZERO
                }
            }
            Activation::LeakyRelu(s) => {
                if v >= T::ZERO {
                    v
                } else {
                    T::from_f64(s as f64) * v
                }
            }
            Activation::Silu => v / (T::ONE + (T::ZERO - v).exp()),
        }
    }

    /// In place: `d[i] = act(d[i] + b)`, the same values as [`Activation::apply`], with the
    /// activation chosen once outside the loop so that the loop vectorises.
    #[inline]
    pub(crate) fn bias_act<T: Float>(self, d: &mut [T], b: T) {
        with_act!(self, b, f, d.iter_mut().for_each(|d| *d = f(*d)));
    }

    /// `d[i] = act(s[i] + b)` into a row not written yet, as [`Activation::bias_act`].
    #[inline]
    pub(crate) fn bias_act_into<T: Float>(self, d: &mut [MaybeUninit<T>], s: &[T], b: T) {
        with_act!(
            self,
            b,
            f,
            d.iter_mut().zip(s).for_each(|(d, &v)| {
                d.write(f(v));
            })
        );
    }

    /// Whether act'(z) is a function of the output y = act(z) alone
    /// ([`Activation::derivative_from_output`]): identity, ReLU, ReLU6 and LeakyReLU with a
    /// slope ≥ 0 (monotone, and piecewise linear with kinks where y shows them); not SiLU.
    pub(crate) fn invertible_from_output(self) -> bool {
        match self {
            Activation::None | Activation::Relu | Activation::Relu6 => true,
            Activation::LeakyRelu(s) => s >= 0.0,
            Activation::Silu => false,
        }
    }

    /// act'(z) from y = act(z), equal to [`Activation::derivative`] at z wherever
    /// [`Activation::invertible_from_output`] holds: y > 0 ⇔ z > 0 (ReLU, LeakyReLU with
    /// slope ≥ 0; the kink at 0 takes the negative side's slope, as there), 0 < y < 6 ⇔
    /// 0 < z < 6 (ReLU6).
    #[inline]
    pub(crate) fn derivative_from_output<T: Float>(self, y: T) -> T {
        match self {
            Activation::None => T::ONE,
            Activation::Relu => {
                if y > T::ZERO {
                    T::ONE
                } else {
                    T::ZERO
                }
            }
            Activation::Relu6 => {
                if y > T::ZERO && y < T::from_f64(6.0) {
                    T::ONE
                } else {
                    T::ZERO
                }
            }
            Activation::LeakyRelu(s) => {
                if y > T::ZERO {
                    T::ONE
                } else {
                    T::from_f64(f64::from(s))
                }
            }
            // Not invertible: callers check `invertible_from_output` first.
            Activation::Silu => T::from_f64(f64::NAN),
        }
    }

    /// d act / d z at the pre-activation `z` (PyTorch's choice at the kinks: ReLU and
    /// LeakyReLU take the negative side's slope at 0, ReLU6 is 0 at 0 and at 6).
    #[inline]
    pub(crate) fn derivative(self, z: f64) -> f64 {
        match self {
            Activation::None => 1.0,
            Activation::Relu => f64::from(u8::from(z > 0.0)),
            Activation::Relu6 => f64::from(u8::from(z > 0.0 && z < 6.0)),
            Activation::LeakyRelu(s) => {
                if z > 0.0 {
                    1.0
                } else {
                    f64::from(s)
                }
            }
            Activation::Silu => {
                let sig = 1.0 / (1.0 + (-z).exp());
                sig * (1.0 + z * (1.0 - sig))
            }
        }
    }
}

/// Full geometry of one convolution call over an `n`×`cin`×`h`×`w` input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ConvGeom {
    pub n: usize,
    pub cin: usize,
    pub h: usize,
    pub w: usize,
    pub cout: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: [usize; 2],
    pub dilation: [usize; 2],
    /// Padding (top, bottom, left, right) in zero-inserted input pixels; negative crops.
    pub pad: [isize; 4],
    pub groups: usize,
    /// Zero insertion factor (rows, cols): input pixel i sits at position i·up (transposed conv).
    pub up: [usize; 2],
}

impl ConvGeom {
    pub fn cin_g(&self) -> usize {
        self.cin / self.groups
    }
    pub fn cout_g(&self) -> usize {
        self.cout / self.groups
    }
    pub fn kg(&self) -> usize {
        self.cin_g() * self.kh * self.kw
    }
    /// A 1×1 convolution with stride 1 and no padding or zero insertion: a matrix product of
    /// the weights with the input's planes, which need no padded copy.
    pub(crate) fn is_pointwise(&self) -> bool {
        [
            self.kh,
            self.kw,
            self.stride[0],
            self.stride[1],
            self.up[0],
            self.up[1],
        ] == [1; 6]
            && self.pad == [0; 4]
    }
    /// One input and one output channel per group (and more than one group).
    pub(crate) fn is_depthwise(&self) -> bool {
        self.groups > 1 && self.cin == self.groups && self.cout == self.groups
    }
    /// The geometry of the input gradient as a forward pass ([`input_grad`]): stride 1 over
    /// the output gradient with the strides' zeros inserted, padded so that the output is the
    /// input's size.
    pub(crate) fn transposed(&self) -> ConvGeom {
        let [oh, ow] = self.out_hw().expect("validated by the caller");
        let [ekh, ekw] = self.eff_k();
        let pt = ekh as isize - 1 - self.pad[0];
        let pl = ekw as isize - 1 - self.pad[2];
        let hd = ((oh - 1) * self.stride[0] + 1) as isize;
        let wd = ((ow - 1) * self.stride[1] + 1) as isize;
        let pb = (self.h + ekh - 1) as isize - hd - pt;
        let pr = (self.w + ekw - 1) as isize - wd - pl;
        ConvGeom {
            n: self.n,
            cin: self.cout,
            h: oh,
            w: ow,
            cout: self.cin,
            kh: self.kh,
            kw: self.kw,
            stride: [1, 1],
            dilation: self.dilation,
            pad: [pt, pb, pl, pr],
            groups: self.groups,
            up: self.stride,
        }
    }
    fn eff_k(&self) -> [usize; 2] {
        [
            (self.kh - 1) * self.dilation[0] + 1,
            (self.kw - 1) * self.dilation[1] + 1,
        ]
    }
    /// Padded source height and width (may be smaller than the kernel: then no output).
    fn padded(&self) -> [isize; 2] {
        let hi = ((self.h - 1) * self.up[0] + 1) as isize;
        let wi = ((self.w - 1) * self.up[1] + 1) as isize;
        [
            hi + self.pad[0] + self.pad[1],
            wi + self.pad[2] + self.pad[3],
        ]
    }
    /// Output height and width, or `None` when the padded input is smaller than the kernel.
    pub fn out_hw(&self) -> Option<[usize; 2]> {
        let [hp, wp] = self.padded();
        let [ekh, ekw] = self.eff_k();
        if hp < ekh as isize || wp < ekw as isize {
            return None;
        }
        Some([
            (hp as usize - ekh) / self.stride[0] + 1,
            (wp as usize - ekw) / self.stride[1] + 1,
        ])
    }
    fn src(&self) -> SrcGeom {
        let [hp, wp] = self.padded();
        let sw = self.stride[1];
        let wq = (wp as usize).div_ceil(sw);
        // Wide rows start on whole vectors (with the 64-byte aligned source of
        // `SrcGeom::build`): a tap at column shift 0 then loads without crossing cache lines,
        // and the other shifts cross on fewer loads. Narrow rows keep their length (the flat
        // layout's dropped columns grow with it).
        let wq = if wq >= 64 { wq.next_multiple_of(8) } else { wq };
        SrcGeom {
            c: self.cin,
            hin: self.h,
            win: self.w,
            up: self.up,
            pt: self.pad[0],
            pl: self.pad[2],
            hp: hp as usize,
            wp: wp as usize,
            sw,
            wq,
        }
    }
    /// Source offsets of every (channel-in-group, ky, kx) tap for output row 0, column 0.
    fn offsets(&self, s: &SrcGeom) -> Vec<usize> {
        self.offsets_with_plane(s, s.plane())
    }
    /// [`ConvGeom::offsets`] in a source whose channels are `plane` elements apart.
    fn offsets_with_plane(&self, s: &SrcGeom, plane: usize) -> Vec<usize> {
        let mut offs = Vec::with_capacity(self.kg());
        for ci in 0..self.cin_g() {
            for ky in 0..self.kh {
                for kx in 0..self.kw {
                    let c = kx * self.dilation[1];
                    offs.push(
                        ci * plane
                            + ky * self.dilation[0] * s.rowlen()
                            + (c % s.sw) * s.wq
                            + c / s.sw,
                    );
                }
            }
        }
        offs
    }
}

/// The padded, phase-split source of one image.
#[derive(Debug, Clone, Copy)]
struct SrcGeom {
    c: usize,
    hin: usize,
    win: usize,
    up: [usize; 2],
    pt: isize,
    pl: isize,
    hp: usize,
    wp: usize,
    sw: usize,
    wq: usize,
}

impl SrcGeom {
    fn rowlen(&self) -> usize {
        self.sw * self.wq
    }
    fn plane(&self) -> usize {
        self.hp * self.rowlen()
    }
    /// Index into the input of padded position `q` along one axis, if it holds a pixel.
    #[inline]
    fn map(q: usize, pad: isize, up: usize, n: usize) -> Option<usize> {
        let r = q as isize - pad;
        if r < 0 || !(r as usize).is_multiple_of(up) {
            return None;
        }
        let i = r as usize / up;
        (i < n).then_some(i)
    }
    /// The column and row maps of the padded source, for [`RowFill::fill`].
    fn row_fill(&self) -> RowFill {
        let rowlen = self.rowlen();
        let cols: Vec<Option<usize>> = (0..rowlen)
            .map(|q| {
                let (p, j) = (q / self.wq, q % self.wq);
                let col = j * self.sw + p;
                if col >= self.wp {
                    None
                } else {
                    SrcGeom::map(col, self.pl, self.up[1], self.win)
                }
            })
            .collect();
        // The input row of every padded row, once (not a division per row and plane).
        let row_of = (0..self.hp)
            .map(|r| SrcGeom::map(r, self.pt, self.up[0], self.hin))
            .collect();
        let mut fill = RowFill {
            runs: self.runs(&cols),
            cols,
            row_of,
            win: self.win,
            consecutive: None,
        };
        fill.consecutive = fill.consecutive_rows();
        fill
    }

    /// The [`RowFill::runs`] of a row whose slots hold input columns `cols`: one run per column
    /// phase without zero insertion, one run of every `up`-th slot with it; `None` for both
    /// together. Checked against `cols` (debug builds).
    fn runs(&self, cols: &[Option<usize>]) -> Option<Vec<Run>> {
        let (sw, up) = (self.sw, self.up[1]);
        let ceil_div = |a: isize, b: usize| if a <= 0 { 0 } else { (a as usize).div_ceil(b) };
        let runs: Vec<Run> = if up == 1 {
            // Phase p, index j: input column j·sw + col0 (col0 = p − pl), a pixel while it is
            // inside the input, column j·sw + p is inside the padded width and j < wq.
            (0..sw)
                .filter_map(|p| {
                    let col0 = p as isize - self.pl;
                    let j_lo = ceil_div(-col0, sw);
                    let j_hi = ceil_div(self.wp as isize - p as isize, sw)
                        .min(ceil_div(self.win as isize - col0, sw))
                        .min(self.wq);
                    (j_hi > j_lo).then(|| Run {
                        dst: p * self.wq + j_lo,
                        dst_step: 1,
                        src: (j_lo as isize * sw as isize + col0) as usize,
                        src_step: sw,
                        len: j_hi - j_lo,
                    })
                })
                .collect()
        } else if sw == 1 {
            // Slot pl + i·up holds input column i, for the slots inside the padded width.
            let i_lo = ceil_div(-self.pl, up);
            let i_hi = ceil_div(self.wp as isize - self.pl, up).min(self.win);
            (i_hi > i_lo)
                .then(|| Run {
                    dst: (self.pl + (i_lo * up) as isize) as usize,
                    dst_step: up,
                    src: i_lo,
                    src_step: 1,
                    len: i_hi - i_lo,
                })
                .into_iter()
                .collect()
        } else {
            return None;
        };
        if cfg!(debug_assertions) {
            let mut want = vec![None; cols.len()];
            for r in &runs {
                for i in 0..r.len {
                    want[r.dst + i * r.dst_step] = Some(r.src + i * r.src_step);
                }
            }
            assert_eq!(want, cols, "source row runs of {self:?}");
        }
        Some(runs)
    }

    /// An uninitialised buffer of `len` elements starting on a 64-byte boundary: the whole
    /// allocation and the offset of the start; the slots around the `len` are zeroed.
    fn aligned<T: Float>(len: usize) -> (Vec<MaybeUninit<T>>, usize) {
        let align = 64 / std::mem::size_of::<T>();
        let mut whole = uninit::<T>(len + align);
        let off = whole.as_ptr().align_offset(64).min(align);
        let (head, rest) = whole.split_at_mut(off);
        zero(head);
        zero(&mut rest[len..]);
        (whole, off)
    }

    /// Build the source of one image `data` [c][hin][win], starting on a 64-byte boundary;
    /// `slack` zeros follow the planes so that vector loads past a row's end stay inside the
    /// buffer.
    fn build<T: Float>(&self, data: &[T], slack: usize) -> Source<T> {
        let plane = self.plane();
        let rowlen = self.rowlen();
        let fill = self.row_fill();
        let (mut whole, off) = SrcGeom::aligned::<T>(self.c * plane + slack);
        // Every slot is written below: padding and slack with zeros, the rest from `data`.
        let (planes, tail) = whole[off..off + self.c * plane + slack].split_at_mut(self.c * plane);
        zero(tail);
        planes
            .par_chunks_mut(plane)
            .zip(data.par_chunks(self.hin * self.win))
            .for_each(|(dst, src)| fill.fill_rows(src, 0, dst, rowlen));
        // SAFETY: every row of every plane and the slack were written above, the slots around
        // them by `aligned`.
        Source {
            buf: unsafe { assume_init(whole) },
            off,
        }
    }

    /// Padded rows `r0..r0 + rows` of the planes `data` [c][hin][win] (rows past the padded
    /// height are zeros), each plane `rows` rows long, starting on a 64-byte boundary and
    /// followed by `slack` zeros; one thread (a task's band of a [`forward_with`] pass).
    fn build_band<T: Float>(
        &self,
        fill: &RowFill,
        data: &[T],
        [r0, rows]: [usize; 2],
        slack: usize,
    ) -> Source<T> {
        let rowlen = self.rowlen();
        let c = data.len() / (self.hin * self.win);
        let band = rows * rowlen;
        let (mut whole, off) = SrcGeom::aligned::<T>(c * band + slack);
        let (planes, tail) = whole[off..off + c * band + slack].split_at_mut(c * band);
        zero(tail);
        for (dst, src) in planes
            .chunks_exact_mut(band)
            .zip(data.chunks_exact(self.hin * self.win))
        {
            fill.fill_rows(src, r0, dst, rowlen);
        }
        // SAFETY: every row of every plane, the slack and the slots around them were written.
        Source {
            buf: unsafe { assume_init(whole) },
            off,
        }
    }
}

/// Zeros into `d`.
fn zero<T: Float>(d: &mut [MaybeUninit<T>]) {
    d.iter_mut().for_each(|d| {
        d.write(T::ZERO);
    })
}

/// How the padded source's rows are filled from one input plane ([`SrcGeom::row_fill`]).
struct RowFill {
    /// Input column of each source slot of a row, if it holds a pixel (the general case).
    cols: Vec<Option<usize>>,
    /// Input row of each padded row, if it holds pixels.
    row_of: Vec<Option<usize>>,
    win: usize,
    /// The slots that hold pixels as strided runs, in slot order, when the row has that form
    /// (no stride and zero insertion together: every forward and input-gradient pass); the
    /// other slots are zeros.
    runs: Option<Vec<Run>>,
    /// [`RowFill::consecutive_rows`], once.
    consecutive: Option<(usize, usize, usize)>,
}

/// Slots `dst + i·dst_step` of a source row hold input columns `src + i·src_step`, i < `len`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Run {
    dst: usize,
    dst_step: usize,
    src: usize,
    src_step: usize,
    len: usize,
}

impl Run {
    /// The run's pixels of the input row `srow` into their slots of `drow`. Loops the compiler
    /// vectorises for the steps that occur (1 and 2: copies, the phases of stride 2, the zero
    /// insertion of a stride-2 input gradient), with no `memcpy` call for a deep layer's short
    /// rows (long unit-stride rows do call it).
    #[inline]
    fn copy<T: Float>(&self, srow: &[T], drow: &mut [MaybeUninit<T>]) {
        if self.len == 0 {
            return;
        }
        let n = self.len - 1;
        let s = &srow[self.src..=self.src + n * self.src_step];
        let d = &mut drow[self.dst..=self.dst + n * self.dst_step];
        match (self.src_step, self.dst_step) {
            (1, 1) if self.len >= 64 => {
                // SAFETY: `MaybeUninit<T>` has `T`'s layout; `len` slots in both (a long row:
                // libc's `memcpy`, wider than these loops compiled without AVX).
                let s = unsafe { &*(s as *const [T] as *const [MaybeUninit<T>]) };
                d.copy_from_slice(s);
            }
            (1, 1) => {
                let mut dc = d.chunks_exact_mut(8);
                let mut sc = s.chunks_exact(8);
                for (d, s) in (&mut dc).zip(&mut sc) {
                    for (d, &v) in d.iter_mut().zip(s) {
                        d.write(v);
                    }
                }
                for (d, &v) in dc.into_remainder().iter_mut().zip(sc.remainder()) {
                    d.write(v);
                }
            }
            (2, 1) => {
                for (d, p) in d[..n].iter_mut().zip(s.chunks_exact(2)) {
                    d.write(p[0]);
                }
                d[n].write(s[2 * n]);
            }
            (1, 2) => {
                for (p, &v) in d.chunks_exact_mut(2).zip(&s[..n]) {
                    p[0].write(v);
                }
                d[2 * n].write(s[n]);
            }
            (ss, ds) => {
                for i in 0..=n {
                    d[i * ds].write(s[i * ss]);
                }
            }
        }
    }
}

impl RowFill {
    /// Padded rows `r0..` of the plane `src` [hin][win] into the rows of `dst`, `rowlen` slots
    /// each (zeros past the padded height). The kind of row is chosen once per call, not per
    /// row: deep layers have thousands of planes of a few short rows.
    fn fill_rows<T: Float>(&self, src: &[T], r0: usize, dst: &mut [MaybeUninit<T>], rowlen: usize) {
        // (input row or None, destination row) of every row.
        let rows = dst.chunks_exact_mut(rowlen).enumerate().map(|(i, d)| {
            let iy = self.row_of.get(r0 + i).copied().flatten();
            (iy.map(|iy| &src[iy * self.win..(iy + 1) * self.win]), d)
        });
        match &self.runs {
            None => {
                for (srow, drow) in rows {
                    let Some(srow) = srow else {
                        zero(drow);
                        continue;
                    };
                    for (d, c) in drow.iter_mut().zip(&self.cols) {
                        d.write(c.map_or(T::ZERO, |ix| srow[ix]));
                    }
                }
            }
            Some(runs) if runs.iter().any(|run| run.dst_step != 1) => {
                // Zero insertion: zeros, then every pixel into its slot.
                for (srow, drow) in rows {
                    zero(drow);
                    let Some(srow) = srow else { continue };
                    for run in runs {
                        run.copy(srow, drow);
                    }
                }
            }
            Some(runs) => {
                // Consecutive slots (one run per column phase): zeros only in the gaps.
                for (srow, drow) in rows {
                    let Some(srow) = srow else {
                        zero(drow);
                        continue;
                    };
                    let mut at = 0;
                    for run in runs {
                        zero(&mut drow[at..run.dst]);
                        run.copy(srow, drow);
                        at = run.dst + run.len;
                    }
                    zero(&mut drow[at..]);
                }
            }
        }
    }
}

impl RowFill {
    /// The padded rows that hold input rows, when they are consecutive and hold consecutive
    /// input rows (no zero insertion): (first padded row, its input row, count).
    fn consecutive_rows(&self) -> Option<(usize, usize, usize)> {
        let r0 = self.row_of.iter().position(Option::is_some)?;
        let iy0 = self.row_of[r0]?;
        let rows = self.row_of[r0..]
            .iter()
            .enumerate()
            .take_while(|&(i, r)| *r == Some(iy0 + i))
            .count();
        let rest_empty = self.row_of[r0 + rows..].iter().all(Option::is_none);
        rest_empty.then_some((r0, iy0, rows))
    }

    /// The pixels of the plane `src` [hin][win] into their slots of `dst` (rows of `rowlen`),
    /// leaving every other slot as it is: for a buffer whose padding is already zero. A plane of
    /// unit stride is one [`Float::copy_rows`] call (no `memcpy` call per row of a deep layer's
    /// tiny planes); others go row by row through [`Run::copy`].
    fn fill_pixels<T: Float>(&self, level: Level, src: &[T], dst: &mut [T], rowlen: usize) {
        // SAFETY: `MaybeUninit<T>` has `T`'s layout, and only values are written.
        let dst = unsafe { &mut *(dst as *mut [T] as *mut [MaybeUninit<T>]) };
        let Some(runs) = &self.runs else {
            // Stride and zero insertion together (not a forward or input-gradient pass).
            return self.fill_rows(src, 0, dst, rowlen);
        };
        if let ([run], Some((r0, iy0, rows))) = (&runs[..], self.consecutive)
            && (run.src_step, run.dst_step) == (1, 1)
            && r0 + rows <= dst.len() / rowlen
        {
            // Unit stride, no zero insertion: one call for the plane.
            let c = CopyRows {
                src: src[iy0 * self.win + run.src..].as_ptr(),
                src_pitch: self.win,
                dst: dst[r0 * rowlen + run.dst..].as_mut_ptr().cast::<T>(),
                dst_pitch: rowlen,
                rows,
                len: run.len,
            };
            // SAFETY: rows iy0.. of the input and r0.. of the buffer (checked above), `len`
            // elements from the run's column: inside both.
            return unsafe { T::copy_rows(level, c) };
        }
        for (r, drow) in dst.chunks_exact_mut(rowlen).enumerate() {
            let Some(iy) = self.row_of.get(r).copied().flatten() else {
                continue;
            };
            let srow = &src[iy * self.win..(iy + 1) * self.win];
            for run in runs {
                run.copy(srow, drow);
            }
        }
    }
}

/// A source built by [`SrcGeom::build`]: its first element is `buf[off]`.
struct Source<T> {
    buf: Vec<T>,
    off: usize,
}

impl<T> Source<T> {
    fn as_ptr(&self) -> *const T {
        self.buf[self.off..].as_ptr()
    }
}

/// Pack `cout_g`×`kg` weights of every group: blocks of 4 output channels interleaved
/// (`[k][4]`), then the remaining channels one by one (`[k]`).
fn pack_weights<T: Float>(w: &[T], cout_g: usize, kg: usize) -> Vec<T> {
    let mut out = vec![T::ZERO; w.len()];
    let nb = cout_g / 4;
    // One task per group and block of 4 channels (or single channel after the blocks), each
    // writing its packed block in order; the same layout as `packed_index`.
    out.par_chunks_mut(cout_g * kg)
        .zip(w.par_chunks(cout_g * kg))
        .for_each(|(og, wg)| {
            let (blocks, singles) = og.split_at_mut(nb * 4 * kg);
            blocks
                .par_chunks_mut(4 * kg)
                .enumerate()
                .for_each(|(b, ob)| {
                    let rows: [&[T]; 4] =
                        std::array::from_fn(|m| &wg[(b * 4 + m) * kg..(b * 4 + m + 1) * kg]);
                    for (k, o4) in ob.chunks_exact_mut(4).enumerate() {
                        for (o, row) in o4.iter_mut().zip(rows) {
                            *o = row[k];
                        }
                    }
                });
            singles.copy_from_slice(&wg[nb * 4 * kg..]);
        });
    out
}

#[inline]
pub(crate) fn packed_index(co: usize, k: usize, kg: usize, nb: usize) -> usize {
    if co < nb * 4 {
        (co / 4) * 4 * kg + k * 4 + co % 4
    } else {
        nb * 4 * kg + (co - nb * 4) * kg + k
    }
}

/// One forward task: rows `oy0..oy1` of every output channel of one group of one image.
#[derive(Debug)]
pub(crate) struct FwdTask<'a, T> {
    pub kg: usize,
    pub cout_g: usize,
    /// The group's packed weights.
    pub wp: &'a [T],
    /// The group's first source channel.
    pub src: *const T,
    pub offs: &'a [usize],
    /// Source elements between consecutive output rows.
    pub row_step: usize,
    pub ow: usize,
    /// Output of the group's first channel, row 0.
    pub y: *mut T,
    /// Elements between output channels.
    pub y_cstride: usize,
    pub oy0: usize,
    pub oy1: usize,
}

/// One depthwise plane for the row-blocked kernel (`conv_micro::dw_block`): vertical stride
/// and dilation 1, so output row `oy`, kernel row `ky` reads source row `oy + ky`.
#[derive(Debug)]
pub(crate) struct DwTask<'a, T> {
    pub kh: usize,
    pub kw: usize,
    /// The channel's weights [kh][kw].
    pub w: &'a [T],
    /// Row 0 of the padded (phase-split) plane; [`DW_ROWS`] − 1 rows of zeros follow it, then
    /// [`slack`] elements.
    pub src: *const T,
    /// Source elements between rows.
    pub pitch: usize,
    /// Offset of kernel column kx within a source row (its phase and shift).
    pub cols: &'a [usize],
    pub oh: usize,
    pub ow: usize,
    /// Output plane, rows `ow` apart.
    pub y: *mut T,
}

/// Rows of `len` elements from `src` to `dst` ([`Float::copy_rows`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct CopyRows<T> {
    pub src: *const T,
    pub src_pitch: usize,
    pub dst: *mut T,
    pub dst_pitch: usize,
    pub rows: usize,
    pub len: usize,
}

impl<T: Copy> CopyRows<T> {
    /// Row by row with `copy_nonoverlapping`.
    ///
    /// # Safety
    /// The rows lie inside both buffers and do not overlap.
    pub(crate) unsafe fn portable(self) {
        for r in 0..self.rows {
            // SAFETY: the caller's.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    self.src.add(r * self.src_pitch),
                    self.dst.add(r * self.dst_pitch),
                    self.len,
                )
            }
        }
    }
}

/// Output rows of one block of the row-blocked depthwise kernel.
pub(crate) const DW_ROWS: usize = 4;

/// One weight-gradient task: rows `oy0..oy1` of one image, every group.
#[derive(Debug)]
pub(crate) struct WgradTask<'a, T> {
    pub groups: usize,
    pub cout_g: usize,
    pub src: *const T,
    /// Source elements between groups.
    pub src_gstride: usize,
    pub offs: &'a [usize],
    pub row_step: usize,
    /// Output gradient of the image, rows padded with zeros to `owr` (a multiple of 16).
    pub dy: *const T,
    /// Elements between output-gradient channels.
    pub dy_cstride: usize,
    pub owr: usize,
    pub ow: usize,
    pub oy0: usize,
    pub oy1: usize,
    /// The taps this task sums (`k0..k1` of `kg`); its output is [cout][k1 − k0].
    pub k0: usize,
    pub k1: usize,
}

/// Slack (elements) after the source so that 4×16-lane loads past a row end stay in bounds.
fn slack(ow: usize) -> usize {
    ow.next_multiple_of(16) + 128
}

/// Rows per task so that a task holds roughly 2¹⁸ multiply-adds, with at least `want_tasks`
/// tasks in all (times `other_tasks` per row chunk) when the problem allows.
fn rows_per_task(work_per_row: usize, rows: usize, other_tasks: usize, want_tasks: usize) -> usize {
    let by_work = (1usize << 18).div_ceil(work_per_row.max(1));
    // Row chunks needed for `want_tasks` in all: none beyond one when the other tasks (groups:
    // 1152 of them in a deep depthwise layer) already make enough.
    let runs_wanted = want_tasks.div_ceil(other_tasks.max(1)).max(1);
    let by_count = rows.div_ceil(runs_wanted).max(1);
    by_work.min(by_count).clamp(1, rows.max(1))
}

/// A few tasks per thread of the current pool.
fn tasks_for_threads() -> usize {
    4 * rayon::current_num_threads().max(1)
}

/// Vector lanes that the row-length heuristics count in (the widest SIMD level's).
const LANES: usize = 16;

/// Whether output rows `rows` at a time are better computed as one flattened run over the
/// padded source than row by row.
///
/// With unit stride, output pixel (oy, ox) of every tap reads source element `oy·P + ox` past
/// the tap's offset, where `P` is the padded row length: a run of consecutive rows is one
/// contiguous stretch of `(rows − 1)·P + ow` elements whose `P − ow` columns between rows are
/// computed and dropped. For narrow outputs (the deep stages of an encoder, 4–16 px wide) that
/// fills the vector lanes that row-by-row evaluation leaves idle: at `ow = 4` a row uses 4 of
/// 16 lanes, a 3×3 convolution's flat run 4 of every 6.
pub(crate) fn flat_rows(g: &ConvGeom, ow: usize, rows: usize) -> bool {
    let s = g.src();
    if g.stride[0] != 1 || s.sw != 1 || rows < 2 {
        return false;
    }
    let row_vectors = rows * ow.div_ceil(LANES);
    let flat_vectors = ((rows - 1) * s.rowlen() + ow).div_ceil(LANES);
    10 * flat_vectors < 9 * row_vectors
}

/// Split `cout_g` output channels into chunks (multiples of 4 but the last) so that, times
/// `other_tasks` (groups × row runs), there are about four tasks per thread, none below 2¹⁶
/// multiply-adds (`work_per_channel` per channel). Returns the chunk length.
fn channel_chunk(cout_g: usize, work_per_channel: usize, other_tasks: usize) -> usize {
    let want = tasks_for_threads().div_ceil(other_tasks.max(1));
    let by_work = (cout_g * work_per_channel) / (1usize << 16);
    let chunks = want.min(by_work).min(cout_g / 4).max(1);
    cout_g.div_ceil(chunks).next_multiple_of(4).min(cout_g)
}

/// How a forward pass walks the output rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum RowLayout {
    /// Row by row, straight into the output: tasks are (group, chunk of rows).
    Rows,
    /// Flattened runs of this many rows (see [`flat_rows`]) into a scratch buffer whose valid
    /// columns are copied out: tasks are (group, chunk of output channels, run).
    Flat(usize),
}

/// Convolution forward: `x` [n][cin][h][w], `w` [cout][cin/groups][kh][kw] → [n][cout][oh][ow],
/// each output value passed through `act(v + bias[co])`.
pub(crate) fn forward<T: Float>(
    level: Level,
    g: &ConvGeom,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    if g.is_pointwise() {
        return forward_pointwise(level, g, x, w, bias, act);
    }
    if g.is_depthwise() {
        return forward_depthwise(level, g, x, w, bias, act);
    }
    forward_with(level, g, x, w, bias, act, layout_of(g))
}

/// Depthwise forward (one input and one output channel per group): tasks are (image, chunk of
/// channels), and each task pads one channel's plane at a time into its own buffer, which stays
/// in L1 between its fill and the microkernel's reads, then writes the output rows in place
/// (row by row, or as one flattened run through a scratch row where [`flat_rows`] says so).
///
/// The buffer is zeroed once per task: a plane's padding slots are never written, so each
/// channel only copies its pixels ([`RowFill::fill_pixels`]). Before, one padded copy of the
/// whole image was built first, on the caller's thread, and the flattened run went through a
/// scratch buffer per task.
fn forward_depthwise<T: Float>(
    level: Level,
    g: &ConvGeom,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    let [oh, ow] = g.out_hw().expect("validated by the caller");
    let s = g.src();
    let (pitch, plane) = (s.rowlen(), s.plane());
    let offs = g.offsets(&s);
    let kg = g.kg();
    let fill = s.row_fill();
    // The row-blocked kernel where it applies (f32 SIMD, kernel height 3 or 5: tried per
    // plane), else the generic tasks, flattened for narrow planes.
    let blocked = g.stride[0] == 1 && g.dilation[0] == 1;
    // Kernel row 0's taps: each column's offset within a source row.
    let cols = &offs[..g.kw];
    let flat = flat_rows(g, ow, oh);
    let (hw_in, hw_out) = (g.h * g.w, oh * ow);
    let cchunk = channel_chunk(g.cout, kg * hw_out, g.n);
    let cchunks = g.cout.div_ceil(cchunk);
    // Every output value is written once, by a microkernel or by the flat run's copy-out.
    let mut y = uninit::<T>(g.n * g.cout * hw_out);
    let yp = SyncPtr(y.as_mut_ptr().cast::<T>());
    (0..g.n * cchunks).into_par_iter().for_each(|t| {
        let (ni, cc) = (t / cchunks, t % cchunks);
        let (c0, c1) = (cc * cchunk, ((cc + 1) * cchunk).min(g.cout));
        // The plane, the row-blocked kernel's rows below it and the slack.
        let len_buf = plane + (DW_ROWS - 1) * pitch + slack(ow);
        let (mut buf, off) = SrcGeom::aligned::<T>(len_buf);
        zero(&mut buf[off..off + len_buf]);
        // SAFETY: every slot was zeroed above (`aligned` zeroes the slots around them).
        let mut buf = unsafe { assume_init(buf) };
        // The flattened run's scratch row, allocated when first used.
        let len = (oh - 1) * pitch + ow;
        let mut run = Vec::new();
        for c in c0..c1 {
            let xc = &x[(ni * g.cin + c) * hw_in..(ni * g.cin + c + 1) * hw_in];
            fill.fill_pixels(level, xc, &mut buf[off..off + plane], pitch);
            // SAFETY: channel c of image ni is this task's alone.
            let yc = unsafe { yp.get().add((ni * g.cout + c) * hw_out) };
            let mut task = FwdTask {
                kg,
                cout_g: 1,
                wp: &w[c * kg..(c + 1) * kg],
                src: buf[off..].as_ptr(),
                offs: &offs,
                row_step: g.stride[0] * pitch,
                ow,
                y: yc,
                y_cstride: hw_out,
                oy0: 0,
                oy1: oh,
            };
            let b = bias.map_or(T::ZERO, |b| b[c]);
            let dw = DwTask {
                kh: g.kh,
                kw: g.kw,
                w: task.wp,
                src: task.src,
                pitch,
                cols,
                oh,
                ow,
                y: yc,
            };
            let blocked_done = blocked && T::dw_task(level, &dw);
            if !blocked_done && flat {
                run.resize(len, T::ZERO);
                (task.row_step, task.ow, task.y, task.oy1) = (0, len, run.as_mut_ptr(), 1);
                T::fwd_task(level, &task);
                for oy in 0..oh {
                    // SAFETY: row oy of channel c, not written yet.
                    let out = unsafe {
                        std::slice::from_raw_parts_mut(yc.add(oy * ow).cast::<MaybeUninit<T>>(), ow)
                    };
                    act.bias_act_into(out, &run[oy * pitch..], b);
                }
                continue;
            }
            if !blocked_done {
                T::fwd_task(level, &task);
            }
            if bias.is_some() || act != Activation::None {
                // SAFETY: a kernel wrote the channel's plane.
                let out = unsafe { std::slice::from_raw_parts_mut(yc, hw_out) };
                act.bias_act(out, b);
            }
        }
    });
    // SAFETY: the tasks cover every (image, channel); each writes its channel's plane.
    unsafe { assume_init(y) }
}

/// Columns of one [`forward_pointwise`] task: a multiple of every SIMD level's widest tile
/// (AVX2 6 × 8, AVX-512 4 × 16 lanes), about 2¹⁶ source elements per task.
fn pointwise_cols(kg: usize, hw: usize) -> usize {
    (65536 / kg.max(1))
        .next_multiple_of(192)
        .min(hw.next_multiple_of(192))
}

/// A 1×1, stride-1, unpadded convolution ([`ConvGeom::is_pointwise`]) straight from the input:
/// each image's planes are one row of h·w columns and tap k is channel k's plane, so the
/// microkernels read the input where it lies (no padded source copy) and write the output in
/// place (no scratch). Tasks are (image, group, block of columns, block of output channels).
/// The vector loads of a block's last partial vector would run past the end of the last
/// channel's plane, so the columns after the last whole vector of the plane are copied, every
/// channel's, into a small zero-padded buffer that the microkernels read instead.
fn forward_pointwise<T: Float>(
    level: Level,
    g: &ConvGeom,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
) -> Vec<T> {
    let hw = g.h * g.w;
    let (kg, cout_g) = (g.kg(), g.cout_g());
    let wp = pack_weights(w, cout_g, kg);
    let offs: Vec<usize> = (0..kg).map(|k| k * hw).collect();
    let cols = pointwise_cols(kg, hw);
    let col_blocks = hw.div_ceil(cols);
    let cchunk = channel_chunk(cout_g, kg * cols.min(hw), g.n * g.groups * col_blocks);
    let cchunks = cout_g.div_ceil(cchunk);
    // The last whole vector of a plane, at the widest level's lanes.
    let hw_vec = hw - hw % LANES;
    // Every output value is written once, by a microkernel.
    let mut y = uninit::<T>(g.n * g.cout * hw);
    let yp = SyncPtr(y.as_mut_ptr().cast::<T>());
    let xp = SyncPtr(x.as_ptr() as *mut T);
    let tasks = g.n * g.groups * col_blocks * cchunks;
    (0..tasks).into_par_iter().for_each(|t| {
        let (ni, rest) = (
            t / (g.groups * col_blocks * cchunks),
            t % (g.groups * col_blocks * cchunks),
        );
        let (gi, rest) = (rest / (col_blocks * cchunks), rest % (col_blocks * cchunks));
        let (cb, cc) = (rest / cchunks, rest % cchunks);
        let (c0, c1) = (cc * cchunk, ((cc + 1) * cchunk).min(cout_g));
        let (p0, p1) = (cb * cols, ((cb + 1) * cols).min(hw));
        let wp = &wp[(gi * cout_g + c0) * kg..(gi * cout_g + c1) * kg];
        // SAFETY: the group's planes are inside x; columns p0..p1 of channels c0..c1 of image
        // ni, group gi belong to this task alone.
        let (src, out) = unsafe {
            (
                xp.get().add((ni * g.cin + gi * g.cin_g()) * hw),
                yp.get().add((ni * g.cout + gi * cout_g + c0) * hw),
            )
        };
        let task = |src: *const T, offs: &[usize], p0: usize, p1: usize| {
            T::fwd_task(
                level,
                &FwdTask {
                    kg,
                    cout_g: c1 - c0,
                    wp,
                    src,
                    offs,
                    row_step: 0,
                    ow: p1 - p0,
                    // SAFETY: column p0 of the task's first output plane.
                    y: unsafe { out.add(p0) },
                    y_cstride: hw,
                    oy0: 0,
                    oy1: 1,
                },
            )
        };
        let split = p1.min(hw_vec).max(p0);
        if split > p0 {
            // SAFETY: column p0 of the group's first plane.
            task(unsafe { src.add(p0) }, &offs, p0, split);
        }
        if p1 > split {
            // The tail columns of every plane, each padded with zeros to whole vectors.
            let (tn, tl) = (p1 - split, (p1 - split).next_multiple_of(LANES));
            let mut tail = vec![T::ZERO; kg * tl];
            for (k, t) in tail.chunks_mut(tl).enumerate() {
                // SAFETY: columns split..p1 of plane k of the group.
                let col = unsafe { std::slice::from_raw_parts(src.add(k * hw + split), tn) };
                t[..tn].copy_from_slice(col);
            }
            let tail_offs: Vec<usize> = (0..kg).map(|k| k * tl).collect();
            task(tail.as_ptr(), &tail_offs, split, p1);
        }
        if bias.is_some() || act != Activation::None {
            for co in c0..c1 {
                // SAFETY: as above; the columns were written by the kernels.
                let row = unsafe {
                    std::slice::from_raw_parts_mut(out.add((co - c0) * hw + p0), p1 - p0)
                };
                act.bias_act(row, bias.map_or(T::ZERO, |b| b[gi * cout_g + co]));
            }
        }
    });
    // SAFETY: the tasks cover every (image, channel, column).
    unsafe { assume_init(y) }
}

/// [`forward`] with the row layout chosen by the caller.
pub(crate) fn forward_with<T: Float>(
    level: Level,
    g: &ConvGeom,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
    act: Activation,
    layout: RowLayout,
) -> Vec<T> {
    let [oh, ow] = g.out_hw().expect("validated by the caller");
    let s = g.src();
    let pitch = s.rowlen();
    let offs = g.offsets(&s);
    let (kg, cout_g) = (g.kg(), g.cout_g());
    let wp = pack_weights(w, cout_g, kg);
    // Every output value is written once, by a microkernel or by the epilogue.
    let mut y = uninit::<T>(g.n * g.cout * oh * ow);
    let (rows, cchunk) = match layout {
        RowLayout::Rows => (
            rows_per_task(cout_g * kg * ow, oh, g.groups, tasks_for_threads()),
            cout_g,
        ),
        RowLayout::Flat(run) => {
            let runs = oh.div_ceil(run);
            (
                run,
                channel_chunk(cout_g, kg * run * pitch, g.groups * runs),
            )
        }
    };
    let (runs, cchunks) = (oh.div_ceil(rows), cout_g.div_ceil(cchunk));
    // Banded: each row task builds the padded rows it reads (its band) itself, from the input
    // in cache, instead of one whole padded copy per image written to memory and read back.
    let band_rows = (rows - 1) * g.stride[0] + (g.kh - 1) * g.dilation[0] + 1;
    let banded = banded(g, layout, std::mem::size_of::<T>());
    let fill = banded.then(|| s.row_fill());
    let band_offs = g.offsets_with_plane(&s, band_rows * pitch);
    for n in 0..g.n {
        let ximg = &x[n * g.cin * g.h * g.w..(n + 1) * g.cin * g.h * g.w];
        let src = (!banded).then(|| s.build(ximg, slack(ow)));
        let yimg = SyncPtr(y[n * g.cout * oh * ow..].as_mut_ptr().cast::<T>());
        let srcp = SyncPtr(src.as_ref().map_or(std::ptr::null(), |s| s.as_ptr()) as *mut T);
        (0..g.groups * cchunks * runs)
            .into_par_iter()
            .for_each(|t| {
                let (gi, rest) = (t / (cchunks * runs), t % (cchunks * runs));
                let (cc, r) = (rest / runs, rest % runs);
                let (c0, c1) = (cc * cchunk, ((cc + 1) * cchunk).min(cout_g));
                let (oy0, oy1) = (r * rows, ((r + 1) * rows).min(oh));
                // Output channel co of the task, row oy.
                // SAFETY: rows oy0..oy1 of channels c0..c1 of group gi belong to this task alone.
                let out_ptr = |co: usize, oy: usize| unsafe {
                    yimg.get().add((gi * cout_g + co) * oh * ow + oy * ow)
                };
                // SAFETY: as `out_ptr`; the row has been written (by the microkernel).
                let out_row = |co: usize, oy: usize| unsafe {
                    std::slice::from_raw_parts_mut(out_ptr(co, oy), ow)
                };
                // SAFETY: as `out_ptr`; the row is not written yet.
                let out_row_uninit = |co: usize, oy: usize| unsafe {
                    std::slice::from_raw_parts_mut(out_ptr(co, oy).cast::<MaybeUninit<T>>(), ow)
                };
                let bias_of = |co: usize| bias.map_or(T::ZERO, |b| b[gi * cout_g + co]);
                // Chunks start at multiples of 4: their packing is the group's, shifted.
                let wp = &wp[(gi * cout_g + c0) * kg..(gi * cout_g + c1) * kg];
                // The group's first source channel (unbanded: banded tasks build their own).
                // SAFETY: group offsets stay inside the source (cin_g planes per group).
                let src_g = || unsafe { srcp.get().add(gi * g.cin_g() * s.plane()) };
                match layout {
                    RowLayout::Rows => {
                        // The band (banded) or the image's source: the first source row the
                        // task reads, its taps' offsets and the band's first output row.
                        let band = banded.then(|| {
                            let plane_in = g.h * g.w;
                            let planes =
                                &ximg[gi * g.cin_g() * plane_in..(gi + 1) * g.cin_g() * plane_in];
                            let fill = fill.as_ref().expect("built when banded");
                            s.build_band(fill, planes, [oy0 * g.stride[0], band_rows], slack(ow))
                        });
                        let (src, offs, first) = match &band {
                            Some(b) => (b.as_ptr(), &band_offs, oy0),
                            None => (src_g().cast_const(), &offs, 0),
                        };
                        let task = FwdTask {
                            kg,
                            cout_g: c1 - c0,
                            wp,
                            src,
                            offs,
                            row_step: g.stride[0] * pitch,
                            ow,
                            y: out_ptr(c0, first),
                            y_cstride: oh * ow,
                            oy0: oy0 - first,
                            oy1: oy1 - first,
                        };
                        T::fwd_task(level, &task);
                        if bias.is_some() || act != Activation::None {
                            for co in c0..c1 {
                                for oy in oy0..oy1 {
                                    act.bias_act(out_row(co, oy), bias_of(co));
                                }
                            }
                        }
                    }
                    RowLayout::Flat(_) => {
                        let len = (oy1 - oy0 - 1) * pitch + ow;
                        // Written completely by the microkernel.
                        let mut tmp = uninit::<T>((c1 - c0) * len);
                        let task = FwdTask {
                            kg,
                            cout_g: c1 - c0,
                            wp,
                            // SAFETY: the run starts inside the group's source planes and reads at
                            // most as far as the last row's vectors in row-by-row order.
                            src: unsafe { src_g().add(oy0 * pitch) },
                            offs: &offs,
                            row_step: 0,
                            ow: len,
                            y: tmp.as_mut_ptr().cast::<T>(),
                            y_cstride: len,
                            oy0: 0,
                            oy1: 1,
                        };
                        T::fwd_task(level, &task);
                        // SAFETY: the microkernel wrote all `len` columns of every channel.
                        let tmp = unsafe { assume_init(tmp) };
                        for co in c0..c1 {
                            let run = &tmp[(co - c0) * len..(co - c0 + 1) * len];
                            for oy in oy0..oy1 {
                                let src = &run[(oy - oy0) * pitch..];
                                act.bias_act_into(out_row_uninit(co, oy), src, bias_of(co));
                            }
                        }
                    }
                }
            });
    }
    // SAFETY: the tasks cover every (image, channel, row); each writes its rows completely.
    unsafe { assume_init(y) }
}

/// Weight gradient: Σ over images and output pixels of dy·x → [cout][cin/groups][kh][kw].
pub(crate) fn weight_grad<T: Float>(level: Level, g: &ConvGeom, x: &[T], dy: &[T]) -> Vec<T> {
    let [oh, ow] = g.out_hw().expect("validated by the caller");
    if flat_rows(g, ow, oh) {
        weight_grad_flat(level, g, x, dy)
    } else {
        weight_grad_rows(level, g, x, dy)
    }
}

/// A copy of one image's output gradient `dy` [c][oh][ow] with rows `pitch` apart and channels
/// `cstride` apart, zeros elsewhere (`pitch ≥ ow`, `cstride ≥ oh·pitch`).
fn pitched<T: Float>(dy: &[T], [c, oh, ow]: [usize; 3], pitch: usize, cstride: usize) -> Vec<T> {
    // Every slot is written: each row's values then its zeros, then the channel's tail.
    let mut out = uninit::<T>(c * cstride);
    out.par_chunks_mut(cstride)
        .zip(dy.par_chunks(oh * ow))
        .for_each(|(d, s)| {
            let (rows, tail) = d.split_at_mut(oh * pitch);
            for (drow, srow) in rows.chunks_mut(pitch).zip(s.chunks(ow)) {
                for (d, &v) in drow[..ow].iter_mut().zip(srow) {
                    d.write(v);
                }
                zero(&mut drow[ow..]);
            }
            zero(tail);
        });
    // SAFETY: see above; `cstride ≥ oh·pitch`.
    unsafe { assume_init(out) }
}

/// Weight gradient row by row. The output rows are cut into chunks that fit [`WGRAD_ROW_BYTES`]
/// (source and output-gradient rows together, so that a chunk's rows stay in cache while every
/// tap and channel block walks them), and the chunks into at most [`WGRAD_PARTIALS`] runs, each
/// summed in chunk order into its own partial sum; the partials are then added in order. The
/// chunks and runs depend only on the shapes, so the gradient is the same bits whatever the
/// thread count and whichever thread runs what (training runs repeat exactly). The parallel
/// tasks are (run, block of taps): each run's taps are split until there are a few tasks per
/// thread, which changes no sum.
pub(crate) fn weight_grad_rows<T: Float>(level: Level, g: &ConvGeom, x: &[T], dy: &[T]) -> Vec<T> {
    let [oh, ow] = g.out_hw().expect("validated by the caller");
    let s = g.src();
    let offs = g.offsets(&s);
    let (kg, cout_g) = (g.kg(), g.cout_g());
    let owr = ow.next_multiple_of(16);
    let mut total = vec![T::ZERO; g.cout * kg];
    let row_bytes = (g.cin * s.rowlen() * g.stride[0] + g.cout * owr) * std::mem::size_of::<T>();
    let rows = (WGRAD_ROW_BYTES / row_bytes.max(1)).clamp(1, oh.max(1));
    let chunks = oh.div_ceil(rows);
    let partials = chunks.min(WGRAD_PARTIALS);
    // Blocks of taps: multiples of 4 (the microkernels' tap blocks) but the last.
    let kchunks = tasks_for_threads()
        .div_ceil(partials)
        .min(kg.div_ceil(4))
        .max(1);
    let klen = kg.div_ceil(kchunks).next_multiple_of(4).min(kg);
    let kchunks = kg.div_ceil(klen);
    for n in 0..g.n {
        let src = s.build(
            &x[n * g.cin * g.h * g.w..(n + 1) * g.cin * g.h * g.w],
            slack(owr),
        );
        let dy_img = &dy[n * g.cout * oh * ow..(n + 1) * g.cout * oh * ow];
        let dyp = pitched(dy_img, [g.cout, oh, ow], owr, oh * owr);
        let srcp = SyncPtr(src.as_ptr() as *mut T);
        let dyp_p = SyncPtr(dyp.as_ptr() as *mut T);
        // Task (p, kc): run p's sums over taps k0..k1, as [cout][k1 − k0].
        let parts: Vec<Vec<T>> = (0..partials * kchunks)
            .into_par_iter()
            .map(|t| {
                let (p, kc) = (t / kchunks, t % kchunks);
                let (k0, k1) = (kc * klen, ((kc + 1) * klen).min(kg));
                let mut acc = vec![T::ZERO; g.cout * (k1 - k0)];
                for c in p * chunks / partials..(p + 1) * chunks / partials {
                    let task = WgradTask {
                        groups: g.groups,
                        cout_g,
                        src: srcp.get(),
                        src_gstride: g.cin_g() * s.plane(),
                        offs: &offs,
                        row_step: g.stride[0] * s.rowlen(),
                        dy: dyp_p.get(),
                        dy_cstride: oh * owr,
                        owr,
                        ow,
                        oy0: c * rows,
                        oy1: ((c + 1) * rows).min(oh),
                        k0,
                        k1,
                    };
                    T::wgrad_task(level, &task, &mut acc);
                }
                acc
            })
            .collect();
        // The partials added to the total in run order (per element, so the same bits), one
        // task per output channel's row of the result.
        total.par_chunks_mut(kg).enumerate().for_each(|(co, row)| {
            for p in 0..partials {
                for kc in 0..kchunks {
                    let (k0, k1) = (kc * klen, ((kc + 1) * klen).min(kg));
                    let part = &parts[p * kchunks + kc][co * (k1 - k0)..(co + 1) * (k1 - k0)];
                    for (t, &v) in row[k0..k1].iter_mut().zip(part) {
                        *t += v;
                    }
                }
            }
        });
    }
    total
}

/// Whether [`forward_with`] builds each row task's band of the padded source in the task
/// (see [`BAND_MIN_CIN`], [`BAND_MIN_BYTES`]) for elements of `elem_bytes`.
pub(crate) fn banded(g: &ConvGeom, layout: RowLayout, elem_bytes: usize) -> bool {
    let s = g.src();
    layout == RowLayout::Rows
        && g.cin_g() >= BAND_MIN_CIN
        && s.c * s.plane() * elem_bytes >= BAND_MIN_BYTES
}

/// The row layout [`forward`] chooses for `g` (1×1 stride-1 convolutions excepted: they take
/// neither).
pub(crate) fn layout_of(g: &ConvGeom) -> RowLayout {
    let [oh, ow] = g.out_hw().expect("validated by the caller");
    // Flattened runs of whole rows, up to ~2048 source elements each.
    let run = (2048 / g.src().rowlen().max(1)).clamp(1, oh);
    if flat_rows(g, ow, run) {
        RowLayout::Flat(run)
    } else {
        RowLayout::Rows
    }
}

/// Input channels per group from which [`forward_with`] builds each row task's band of the
/// padded source itself (groups of 2–3 channels keep one whole copy per image: their tasks are
/// too small to pay for the band's set-up; depthwise convolutions take
/// [`forward_depthwise`]).
const BAND_MIN_CIN: usize = 4;

/// Padded source bytes per image from which [`forward_with`] builds bands (a smaller source
/// stays in cache between its build and its reads).
const BAND_MIN_BYTES: usize = 2 << 20;

/// Runs of [`weight_grad_rows`], each with its own partial sum (a constant, so that the
/// summation order is the same on every machine).
const WGRAD_PARTIALS: usize = 8;

/// Bytes of source and output-gradient rows that one chunk of [`weight_grad_rows`] spans (about
/// half of a 512 KiB L2 cache).
const WGRAD_ROW_BYTES: usize = 192 << 10;

/// Weight gradient over each image as one flattened run (see [`flat_rows`]): the output
/// gradient is laid out with the source's row pitch (zeros in the dropped columns, so they add
/// nothing), and tasks are (group, chunk of output channels), each owning its rows of the result.
pub(crate) fn weight_grad_flat<T: Float>(level: Level, g: &ConvGeom, x: &[T], dy: &[T]) -> Vec<T> {
    let [oh, ow] = g.out_hw().expect("validated by the caller");
    let s = g.src();
    let pitch = s.rowlen();
    let offs = g.offsets(&s);
    let (kg, cout_g) = (g.kg(), g.cout_g());
    let run = (oh * pitch).next_multiple_of(LANES);
    // Zeros after each channel's run cover the last vector's overhang.
    let cstride = oh * pitch + LANES;
    let mut total = vec![T::ZERO; g.cout * kg];
    let cchunk = channel_chunk(cout_g, kg * run, g.groups);
    let cchunks = cout_g.div_ceil(cchunk);
    let totalp = SyncPtr(total.as_mut_ptr());
    for n in 0..g.n {
        // The run reads up to `pitch` elements past the last row's columns.
        let src = s.build(
            &x[n * g.cin * g.h * g.w..(n + 1) * g.cin * g.h * g.w],
            slack(ow) + pitch,
        );
        let dy_img = &dy[n * g.cout * oh * ow..(n + 1) * g.cout * oh * ow];
        let dyf = pitched(dy_img, [g.cout, oh, ow], pitch, cstride);
        let srcp = SyncPtr(src.as_ptr() as *mut T);
        let dyp = SyncPtr(dyf.as_ptr() as *mut T);
        (0..g.groups * cchunks).into_par_iter().for_each(|t| {
            let (gi, cc) = (t / cchunks, t % cchunks);
            let (c0, c1) = (cc * cchunk, ((cc + 1) * cchunk).min(cout_g));
            let co = gi * cout_g + c0;
            let task = WgradTask {
                groups: 1,
                cout_g: c1 - c0,
                // SAFETY: group and channel offsets stay inside the buffers.
                src: unsafe { srcp.get().add(gi * g.cin_g() * s.plane()) },
                src_gstride: 0,
                offs: &offs,
                row_step: 0,
                dy: unsafe { dyp.get().add(co * cstride) },
                dy_cstride: cstride,
                owr: run,
                ow: run,
                oy0: 0,
                oy1: 1,
                k0: 0,
                k1: kg,
            };
            // SAFETY: channels c0..c1 of group gi are this task's rows of the result alone.
            let out = unsafe {
                std::slice::from_raw_parts_mut(totalp.get().add(co * kg), (c1 - c0) * kg)
            };
            T::wgrad_task(level, &task, out);
        });
    }
    total
}

/// Input gradient: the transposed convolution of `dy` [n][cout][oh][ow] with `w` → [n][cin][h][w],
/// computed as a stride-1 forward pass over the zero-inserted `dy` with flipped, transposed weights.
pub(crate) fn input_grad<T: Float>(level: Level, g: &ConvGeom, dy: &[T], w: &[T]) -> Vec<T> {
    let (cin_g, cout_g) = (g.cin_g(), g.cout_g());
    let (kh, kw) = (g.kh, g.kw);
    // w_t[g·cin_g + ci][co][ky][kx] = w[g·cout_g + co][ci][kh-1-ky][kw-1-kx], written in order,
    // one task per transposed filter (g, ci).
    let taps = kh * kw;
    let mut wt = vec![T::ZERO; w.len()];
    wt.par_chunks_mut(cout_g * taps)
        .enumerate()
        .for_each(|(f, dst)| {
            let (gi, ci) = (f / cin_g, f % cin_g);
            for (co, d) in dst.chunks_exact_mut(taps).enumerate() {
                let s0 = ((gi * cout_g + co) * cin_g + ci) * taps;
                // Flipping both axes reverses the filter's taps.
                for (d, &v) in d.iter_mut().zip(w[s0..s0 + taps].iter().rev()) {
                    *d = v;
                }
            }
        });
    let tg = g.transposed();
    debug_assert_eq!(tg.out_hw(), Some([g.h, g.w]));
    forward(level, &tg, dy, &wt, None, Activation::None)
}

/// Portable forward rows (f64, and f32 on CPUs without AVX2).
pub(crate) fn fwd_task_portable<T: Float>(t: &FwdTask<T>) {
    let nb = t.cout_g / 4;
    for oy in t.oy0..t.oy1 {
        for co in 0..t.cout_g {
            // SAFETY: the task owns rows oy0..oy1 of its channels; source rows are in bounds.
            let yrow = unsafe {
                std::slice::from_raw_parts_mut(t.y.add(co * t.y_cstride + oy * t.ow), t.ow)
            };
            yrow.fill(T::ZERO);
            for (k, &off) in t.offs.iter().enumerate().take(t.kg) {
                let wv = t.wp[packed_index(co, k, t.kg, nb)];
                let srow =
                    unsafe { std::slice::from_raw_parts(t.src.add(oy * t.row_step + off), t.ow) };
                for (y, &x) in yrow.iter_mut().zip(srow) {
                    *y += wv * x;
                }
            }
        }
    }
}

/// Portable weight-gradient partial sums; `out` is [cout][k1 − k0].
pub(crate) fn wgrad_task_portable<T: Float>(t: &WgradTask<T>, out: &mut [T]) {
    let nk = t.k1 - t.k0;
    for gi in 0..t.groups {
        for oy in t.oy0..t.oy1 {
            for co in 0..t.cout_g {
                let c = gi * t.cout_g + co;
                // SAFETY: dy rows are owr long and oh per channel; source rows are in bounds.
                let drow = unsafe {
                    std::slice::from_raw_parts(t.dy.add(c * t.dy_cstride + oy * t.owr), t.ow)
                };
                for k in t.k0..t.k1 {
                    let off = t.offs[k];
                    let srow = unsafe {
                        std::slice::from_raw_parts(
                            t.src.add(gi * t.src_gstride + oy * t.row_step + off),
                            t.ow,
                        )
                    };
                    let mut s = T::ZERO;
                    for (&d, &x) in drow.iter().zip(srow) {
                        s += d * x;
                    }
                    out[c * nk + k - t.k0] += s;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The strided runs of a source row hold exactly the slots and input columns of the
    /// per-slot map, over strides, zero insertion, crops and paddings, kernel widths, dilations
    /// and widths (including rows padded to whole vectors).
    #[test]
    fn source_row_runs_equal_the_per_slot_map() {
        let mut checked = 0;
        for w in [1, 2, 3, 7, 16, 19, 70] {
            for (stride, up) in [(1, 1), (2, 1), (3, 1), (1, 2), (1, 3)] {
                for pl in -2..=3isize {
                    for pr in -2..=3isize {
                        for (kw, dil) in [(1, 1), (3, 1), (3, 2), (5, 1)] {
                            let g = ConvGeom {
                                n: 1,
                                cin: 1,
                                h: 4,
                                w,
                                cout: 1,
                                kh: 1,
                                kw,
                                stride: [1, stride],
                                dilation: [1, dil],
                                pad: [0, 0, pl, pr],
                                groups: 1,
                                up: [1, up],
                            };
                            if g.out_hw().is_none() {
                                continue;
                            }
                            let s = g.src();
                            let fill = s.row_fill();
                            let runs = fill.runs.as_ref().expect("runs for these geometries");
                            let mut got = vec![None; fill.cols.len()];
                            for r in runs {
                                for i in 0..r.len {
                                    got[r.dst + i * r.dst_step] = Some(r.src + i * r.src_step);
                                }
                            }
                            assert_eq!(got, fill.cols, "{g:?}");
                            checked += 1;
                        }
                    }
                }
            }
        }
        assert!(checked > 3000, "{checked} geometries");
    }
}
