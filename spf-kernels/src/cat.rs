//! Channel concatenation as one parallel copy each way: [`cat_channels`].
//!
//! candle's `Tensor::cat` along dim 1 copies on one thread, and its backward narrows the output
//! gradient into strided views that the gradient sums then walk element by element. Here the
//! output of image `i` is a's block `i` then b's block `i` (each contiguous in NCHW), so the
//! forward and the two gradient slices are lists of contiguous runs, copied in parallel chunks.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};
use rayon::prelude::*;

use crate::conv_micro::stream_copy;
use crate::error::{KernelError, Result};
use crate::float::{Float, SyncPtr, assume_init, uninit};
use crate::resize::NearestMap;
use crate::simd::Level;
use crate::util::{OneKernel, PairKernel, dims4, run_one, run_pair, same_dtype};

/// Elements per parallel copy task (256 KiB of f32).
const CHUNK: usize = 1 << 16;

/// Outputs from this size on are written with streaming stores (`conv_micro::stream_copy`): half
/// the 32 MiB L3 cache of the machines measured, so they would leave the caches before the next
/// op reads them anyway, and a plain store first reads every line it writes.
const STREAM_MIN_BYTES: usize = 16 << 20;

/// The concatenation of `parts` in order, copied in parallel chunks of [`CHUNK`] elements.
fn concat<T: Float>(parts: &[&[T]]) -> Vec<T> {
    let total = parts.iter().map(|p| p.len()).sum();
    // Pieces of at most CHUNK elements: (offset in the output, source).
    let mut pieces = Vec::with_capacity(parts.len() + total / CHUNK);
    let mut at = 0;
    for p in parts {
        for c in p.chunks(CHUNK) {
            pieces.push((at, c));
            at += c.len();
        }
    }
    // Every element is written by exactly one piece.
    let mut out = uninit::<T>(total);
    let dst = SyncPtr(out.as_mut_ptr().cast::<T>());
    let size = std::mem::size_of::<T>();
    let stream = total * size >= STREAM_MIN_BYTES;
    let level = Level::detected();
    pieces.par_iter().for_each(|&(o, src)| {
        // SAFETY: pieces tile the output without overlap; `src` has `src.len()` elements.
        unsafe {
            let d = dst.get().add(o);
            if stream {
                stream_copy(
                    level,
                    d.cast(),
                    src.as_ptr().cast(),
                    std::mem::size_of_val(src),
                );
            } else {
                std::ptr::copy_nonoverlapping(src.as_ptr(), d, src.len());
            }
        }
    });
    // SAFETY: see above.
    unsafe { assume_init(out) }
}

/// `(n, c, inner)` of a tensor of rank ≥ 2 (inner: the product of the dims after 1).
fn split_dims(dims: &[usize]) -> (usize, usize, usize) {
    (dims[0], dims[1], dims[2..].iter().product())
}

/// `cat([a, b], 1)`: a and b of one rank ≥ 2 with the same dims but dim 1, differentiable in
/// both. On the CPU with f32 or f64 one parallel copy each way; elsewhere (other devices or
/// dtypes) candle's `Tensor::cat`, the same values.
pub fn cat_channels(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let op = "cat_channels";
    let (da, db) = (a.dims(), b.dims());
    if da.len() < 2 || da.len() != db.len() || da[0] != db[0] || da[2..] != db[2..] {
        return Err(KernelError::Shape {
            op,
            what: "operands",
            got: [da, db].concat(),
            expected: format!(
                "two shapes of one rank ≥ 2 equal but in dim 1 (got {da:?} and {db:?})"
            ),
        });
    }
    if a.dtype() != b.dtype() {
        return Err(KernelError::DType {
            op,
            got: format!("{:?} and {:?}", a.dtype(), b.dtype()),
        });
    }
    let float = matches!(a.dtype(), candle_core::DType::F32 | candle_core::DType::F64);
    if !(float && a.device().is_cpu() && b.device().is_cpu()) {
        return Ok(Tensor::cat(&[a, b], 1)?);
    }
    Ok(a.contiguous()?
        .apply_op2(&b.contiguous()?, CatChannels { ca: da[1] })?)
}

/// `cat([resize_nearest(a, H, W), b], 1)` for `a` [N, Ca, h, w] and `b` [N, Cb, H, W] in one
/// pass, differentiable in both (a U-Net decoder's upsampling and skip concatenation). The
/// upsampled `a` is written straight into its channels of the output, and its gradient is read
/// straight from the output gradient's: the composition's intermediate tensor, its copy into
/// the concatenation and its gradient (a node of candle's backprop: a zero tensor and an add)
/// are gone. The same values as the composition, bit for bit.
pub fn upsample_nearest_cat(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let op = "upsample_nearest_cat";
    let [n, ca, h, w] = dims4(op, "upsampled operand", a)?;
    let [nb, _, oh, ow] = dims4(op, "skip operand", b)?;
    if n != nb {
        return Err(KernelError::Shape {
            op,
            what: "skip operand",
            got: b.dims().to_vec(),
            expected: format!("batch {n}, as the upsampled operand"),
        });
    }
    same_dtype(op, a, b)?;
    if h * w * oh * ow == 0 {
        return Err(KernelError::Shape {
            op,
            what: "operands",
            got: [a.dims(), b.dims()].concat(),
            expected: "non-empty planes".into(),
        });
    }
    if [h, w] == [oh, ow] {
        return cat_channels(a, b);
    }
    Ok(a.contiguous()?.apply_op2(
        &b.contiguous()?,
        UpsampleCat {
            ca,
            in_hw: [h, w],
            out_hw: [oh, ow],
        },
    )?)
}

#[derive(Debug, Clone, Copy)]
struct UpsampleCat {
    ca: usize,
    in_hw: [usize; 2],
    out_hw: [usize; 2],
}

impl UpsampleCat {
    fn forward<T: Float>(&self, a: &[T], b: &[T]) -> Vec<T> {
        let ([h, w], [oh, ow]) = (self.in_hw, self.out_hw);
        let (plane_in, plane) = (h * w, oh * ow);
        let n = a.len() / (self.ca * plane_in);
        let cb = b.len() / (n * plane);
        let c = self.ca + cb;
        let map = NearestMap::new::<T>(self.in_hw, self.out_hw);
        // Tasks: every upsampled plane, and b's block of every image in pieces of CHUNK.
        let mut pieces = Vec::new();
        for i in 0..n {
            let block = &b[i * cb * plane..(i + 1) * cb * plane];
            let at = (i * c + self.ca) * plane;
            pieces.extend(
                block
                    .chunks(CHUNK)
                    .enumerate()
                    .map(|(k, p)| (at + k * CHUNK, p)),
            );
        }
        let mut out = uninit::<T>(n * c * plane);
        let dst = SyncPtr(out.as_mut_ptr());
        (0..n * self.ca + pieces.len())
            .into_par_iter()
            .for_each(|t| {
                if t < n * self.ca {
                    let (i, ch) = (t / self.ca, t % self.ca);
                    // SAFETY: output plane (i, ch) is this task's alone.
                    let yp = unsafe {
                        std::slice::from_raw_parts_mut(dst.get().add((i * c + ch) * plane), plane)
                    };
                    map.plane_forward(&a[t * plane_in..(t + 1) * plane_in], yp);
                } else {
                    let (o, src) = pieces[t - n * self.ca];
                    // SAFETY: the pieces tile b's channels of the output, apart from the planes.
                    unsafe {
                        std::ptr::copy_nonoverlapping(
                            src.as_ptr(),
                            dst.get().add(o).cast(),
                            src.len(),
                        )
                    };
                }
            });
        // SAFETY: the planes and the pieces cover every element once.
        unsafe { assume_init(out) }
    }
}

impl PairKernel for UpsampleCat {
    fn run<T: Float>(&self, a: &[T], b: &[T]) -> Vec<T> {
        self.forward(a, b)
    }
}

impl CustomOp2 for UpsampleCat {
    fn name(&self) -> &'static str {
        "spf-upsample-nearest-cat"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, cb) = (l2.dims()[0], l2.dims()[1]);
        let out = run_pair(self, "upsample_nearest_cat", (s1, l1), (s2, l2))?;
        Ok((
            out,
            Shape::from((n, self.ca + cb, self.out_hw[0], self.out_hw[1])),
        ))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let total = grad.dims()[1];
        let da = a
            .track_op()
            .then(|| {
                grad.apply_op1_no_bwd(&UpsampleCatGrad {
                    op: *self,
                    c: total,
                })
            })
            .transpose()?;
        let db = b
            .track_op()
            .then(|| {
                grad.apply_op1_no_bwd(&ChannelSlice {
                    lo: self.ca,
                    hi: total,
                })
            })
            .transpose()?;
        Ok((da, db))
    }
}

/// Output gradient (`c` channels) → the upsampled operand's gradient of an [`UpsampleCat`].
#[derive(Debug, Clone, Copy)]
struct UpsampleCatGrad {
    op: UpsampleCat,
    c: usize,
}

impl OneKernel for UpsampleCatGrad {
    fn run<T: Float>(&self, g: &[T]) -> Vec<T> {
        let (r, c) = (self.op, self.c);
        let ([h, w], [oh, ow]) = (r.in_hw, r.out_hw);
        let plane = oh * ow;
        let map = NearestMap::new::<T>(r.in_hw, r.out_hw);
        let mut da = vec![T::ZERO; g.len() / (c * plane) * r.ca * h * w];
        da.par_chunks_mut(h * w).enumerate().for_each(|(t, dp)| {
            let (i, ch) = (t / r.ca, t % r.ca);
            let o = (i * c + ch) * plane;
            map.plane_backward(&g[o..o + plane], dp);
        });
        da
    }
}

impl CustomOp1 for UpsampleCatGrad {
    fn name(&self) -> &'static str {
        "spf-upsample-nearest-cat-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let n = l.dims()[0];
        let [h, w] = self.op.in_hw;
        let out = run_one(self, "upsample_nearest_cat backward", (s, l))?;
        Ok((out, Shape::from((n, self.op.ca, h, w))))
    }
}

/// The forward copy: image i's `per_image[0]` elements of a, then its `per_image[1]` of b.
struct CatKernel {
    n: usize,
    per_image: [usize; 2],
}

impl PairKernel for CatKernel {
    fn run<T: Float>(&self, a: &[T], b: &[T]) -> Vec<T> {
        let [ka, kb] = self.per_image;
        let parts: Vec<&[T]> = (0..self.n)
            .flat_map(|i| [&a[i * ka..(i + 1) * ka], &b[i * kb..(i + 1) * kb]])
            .collect();
        concat(&parts)
    }
}

#[derive(Debug, Clone, Copy)]
struct CatChannels {
    /// Channels of the first operand.
    ca: usize,
}

impl CustomOp2 for CatChannels {
    fn name(&self) -> &'static str {
        "spf-cat-channels"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, ca, inner) = split_dims(l1.dims());
        let cb = l2.dims()[1];
        let k = CatKernel {
            n,
            per_image: [ca * inner, cb * inner],
        };
        let out = run_pair(&k, "cat_channels", (s1, l1), (s2, l2))?;
        let mut dims = l1.dims().to_vec();
        dims[1] = ca + cb;
        Ok((out, Shape::from(dims)))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let total = grad.dims()[1];
        // Only the gradients the graph uses (none for an operand outside it).
        let slice = |t: &Tensor, lo: usize, hi: usize| {
            t.track_op()
                .then(|| grad.apply_op1_no_bwd(&ChannelSlice { lo, hi }))
                .transpose()
        };
        Ok((slice(a, 0, self.ca)?, slice(b, self.ca, total)?))
    }
}

/// The backward copy: channels `lo..hi` of each of `n` images of `c` channels of `inner`.
struct SliceKernel {
    n: usize,
    c: usize,
    inner: usize,
    lo: usize,
    hi: usize,
}

impl OneKernel for SliceKernel {
    fn run<T: Float>(&self, x: &[T]) -> Vec<T> {
        let (c, inner) = (self.c, self.inner);
        let parts: Vec<&[T]> = (0..self.n)
            .map(|i| &x[(i * c + self.lo) * inner..(i * c + self.hi) * inner])
            .collect();
        concat(&parts)
    }
}

/// Channels `lo..hi` (dim 1) of a contiguous tensor, as a new contiguous tensor.
#[derive(Debug, Clone, Copy)]
struct ChannelSlice {
    lo: usize,
    hi: usize,
}

impl CustomOp1 for ChannelSlice {
    fn name(&self) -> &'static str {
        "spf-channel-slice"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, c, inner) = split_dims(l.dims());
        let k = SliceKernel {
            n,
            c,
            inner,
            lo: self.lo,
            hi: self.hi,
        };
        let out = run_one(&k, "cat_channels backward", (s, l))?;
        let mut dims = l.dims().to_vec();
        dims[1] = self.hi - self.lo;
        Ok((out, Shape::from(dims)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};

    fn randn(shape: &[usize], dtype: DType) -> Tensor {
        Tensor::randn(0f32, 1.0, shape, &Device::Cpu)
            .unwrap()
            .to_dtype(dtype)
            .unwrap()
    }

    /// The fused op equals `resize_nearest` then `cat_channels` bit for bit, forward and both
    /// gradients: ×2, a non-integer factor each way, a size not a multiple, f32 and f64, planes
    /// of b's block split across CHUNK pieces.
    #[test]
    fn upsample_cat_equals_resize_then_cat_bit_for_bit() {
        for (sa, sb) in [
            ([2, 3, 5, 7], [2, 4, 10, 14]),
            ([1, 2, 4, 6], [1, 3, 7, 13]),
            ([2, 5, 3, 4], [2, 2, 8, 9]),
            ([1, 2, 60, 70], [1, 9, 120, 140]),
        ] {
            for dtype in [DType::F32, DType::F64] {
                let (a, b) = (
                    Var::from_tensor(&randn(&sa, dtype)).unwrap(),
                    Var::from_tensor(&randn(&sb, dtype)).unwrap(),
                );
                let r = randn(&[sb[0], sa[1] + sb[1], sb[2], sb[3]], dtype);
                let run = |fused: bool| {
                    let y = if fused {
                        upsample_nearest_cat(a.as_tensor(), b.as_tensor()).unwrap()
                    } else {
                        let up = crate::resize_nearest(a.as_tensor(), sb[2], sb[3]).unwrap();
                        cat_channels(&up, b.as_tensor()).unwrap()
                    };
                    let g = (&y * &r).unwrap().sum_all().unwrap().backward().unwrap();
                    let bits = |t: &Tensor| {
                        t.to_dtype(DType::F64)
                            .unwrap()
                            .flatten_all()
                            .unwrap()
                            .to_vec1::<f64>()
                            .unwrap()
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>()
                    };
                    [
                        bits(&y),
                        bits(g.get(a.as_tensor()).unwrap()),
                        bits(g.get(b.as_tensor()).unwrap()),
                    ]
                };
                assert!(run(true) == run(false), "{sa:?} {sb:?} {dtype:?}");
            }
        }
    }

    #[test]
    fn upsample_cat_rejects_other_batches_and_empty_planes() {
        let a = randn(&[2, 3, 4, 4], DType::F32);
        assert!(upsample_nearest_cat(&a, &randn(&[1, 2, 8, 8], DType::F32)).is_err());
        assert!(upsample_nearest_cat(&a, &randn(&[2, 2, 0, 8], DType::F32)).is_err());
        assert!(upsample_nearest_cat(&a, &randn(&[2, 2, 8, 8], DType::F64)).is_err());
    }

    #[test]
    fn forward_equals_candle_cat_at_every_rank() {
        // Sizes straddle CHUNK so that runs are split across tasks.
        for (sa, sb) in [
            (vec![3, 2], vec![3, 5]),
            (vec![2, 3, 7], vec![2, 1, 7]),
            (vec![2, 5, 130, 110], vec![2, 3, 130, 110]),
        ] {
            for dtype in [DType::F32, DType::F64] {
                let (a, b) = (randn(&sa, dtype), randn(&sb, dtype));
                let ours = cat_channels(&a, &b).unwrap();
                let theirs = Tensor::cat(&[&a, &b], 1).unwrap();
                assert_eq!(ours.dims(), theirs.dims());
                let d = (ours - theirs).unwrap().abs().unwrap();
                let d = d.flatten_all().unwrap().max(0).unwrap();
                assert_eq!(
                    d.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap(),
                    0.0
                );
            }
        }
    }

    /// An output of at least [`STREAM_MIN_BYTES`] goes through the streaming copy; part
    /// boundaries off the 32-byte grid (planes of 1401 elements) exercise its head and tail.
    #[test]
    fn large_outputs_are_streamed_and_equal_candle_cat() {
        let (sa, sb) = ([1, 3, 1024, 1401], [1, 1, 1024, 1401]);
        const { assert!(4 * 1024 * 1401 * 4 >= STREAM_MIN_BYTES) };
        let (a, b) = (randn(&sa, DType::F32), randn(&sb, DType::F32));
        let ours = cat_channels(&a, &b).unwrap();
        let theirs = Tensor::cat(&[&a, &b], 1).unwrap();
        let d = (ours - theirs).unwrap().abs().unwrap().max_all().unwrap();
        assert_eq!(d.to_scalar::<f32>().unwrap(), 0.0);
    }

    #[test]
    fn gradients_equal_candle_cats_and_skip_untracked_operands() {
        let a = Var::from_tensor(&randn(&[2, 3, 40, 900], DType::F32)).unwrap();
        let b = randn(&[2, 4, 40, 900], DType::F32);
        let b_var = Var::from_tensor(&b).unwrap();
        // A loss whose gradient differs at every element: Σ cat · r.
        let r = randn(&[2, 7, 40, 900], DType::F32);
        let loss = |y: Tensor| (y * &r).unwrap().sum_all().unwrap();
        let ours = loss(cat_channels(a.as_tensor(), b_var.as_tensor()).unwrap())
            .backward()
            .unwrap();
        let theirs = loss(Tensor::cat(&[a.as_tensor(), b_var.as_tensor()], 1).unwrap())
            .backward()
            .unwrap();
        for v in [a.as_tensor(), b_var.as_tensor()] {
            let (g0, g1) = (ours.get(v).unwrap(), theirs.get(v).unwrap());
            let d = (g0 - g1).unwrap().abs().unwrap().max_all().unwrap();
            assert_eq!(d.to_scalar::<f32>().unwrap(), 0.0);
        }
        // b as a plain tensor (not a variable): no gradient for it, a's unchanged.
        let g = loss(cat_channels(a.as_tensor(), &b).unwrap())
            .backward()
            .unwrap();
        assert!(g.get(&b).is_none());
        let d = (g.get(a.as_tensor()).unwrap() - theirs.get(a.as_tensor()).unwrap())
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap();
        assert_eq!(d.to_scalar::<f32>().unwrap(), 0.0);
    }

    #[test]
    fn mismatched_shapes_and_dtypes_are_typed_errors() {
        let a = randn(&[1, 2, 3, 4], DType::F32);
        for b in [
            randn(&[1, 2, 3, 5], DType::F32),
            randn(&[2, 2, 3, 4], DType::F32),
            randn(&[1, 2, 12], DType::F32),
        ] {
            assert!(matches!(
                cat_channels(&a, &b),
                Err(KernelError::Shape { .. })
            ));
        }
        assert!(matches!(
            cat_channels(&a, &randn(&[1, 2, 3, 4], DType::F64)),
            Err(KernelError::DType { .. })
        ));
        assert!(matches!(
            cat_channels(&randn(&[4], DType::F32), &randn(&[4], DType::F32)),
            Err(KernelError::Shape { .. })
        ));
    }

    #[test]
    fn other_dtypes_fall_back_to_candle() {
        let a = Tensor::new(&[[1u32, 2], [3, 4]], &Device::Cpu).unwrap();
        let b = Tensor::new(&[[5u32], [6]], &Device::Cpu).unwrap();
        let y = cat_channels(&a, &b).unwrap();
        assert_eq!(y.to_vec2::<u32>().unwrap(), [[1, 2, 5], [3, 4, 6]]);
    }
}
