//! Access to candle's CPU storage from the custom ops.

use candle_core::{CpuStorage, Layout, Tensor, WithDType};

use crate::error::{KernelError, Result};
use crate::float::Float;

/// The contiguous data of `s` under layout `l` (the public wrappers make operands contiguous).
pub(crate) fn data<'a, T: WithDType>(
    op: &'static str,
    s: &'a CpuStorage,
    l: &Layout,
) -> candle_core::Result<&'a [T]> {
    let all = s.as_slice::<T>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&all[a..b]),
        None => Err(KernelError::Param {
            op,
            param: "layout",
            reason: "operand is not contiguous".into(),
        }
        .into()),
    }
}

/// Check that `t` is a rank-4 CPU tensor of f32 or f64 and return its dims.
pub(crate) fn dims4(op: &'static str, what: &'static str, t: &Tensor) -> Result<[usize; 4]> {
    if !t.device().is_cpu() {
        return Err(KernelError::Device {
            op,
            device: format!("{:?}", t.device().location()),
        });
    }
    if !matches!(t.dtype(), candle_core::DType::F32 | candle_core::DType::F64) {
        return Err(KernelError::DType {
            op,
            got: format!("{what} {:?}", t.dtype()),
        });
    }
    match *t.dims() {
        [a, b, c, d] => Ok([a, b, c, d]),
        _ => Err(KernelError::Shape {
            op,
            what,
            got: t.dims().to_vec(),
            expected: "rank 4 (N, C, H, W)".into(),
        }),
    }
}

/// Error unless `a` and `b` share a dtype.
pub(crate) fn same_dtype(op: &'static str, a: &Tensor, b: &Tensor) -> Result<()> {
    if a.dtype() != b.dtype() {
        return Err(KernelError::DType {
            op,
            got: format!("{:?} and {:?}", a.dtype(), b.dtype()),
        });
    }
    Ok(())
}

/// A CPU storage of f32 or f64 from a vector of either.
pub(crate) trait IntoStorage {
    fn into_storage(self) -> CpuStorage;
}
impl IntoStorage for Vec<f32> {
    fn into_storage(self) -> CpuStorage {
        CpuStorage::F32(self)
    }
}
impl IntoStorage for Vec<f64> {
    fn into_storage(self) -> CpuStorage {
        CpuStorage::F64(self)
    }
}

/// A kernel over two operands of one float type: the ops' f32/f64 dispatch is [`run_pair`].
pub(crate) trait PairKernel {
    fn run<T: Float>(&self, a: &[T], b: &[T]) -> Vec<T>;
}

/// Run `k` on two CPU operands that are both f32 or both f64.
pub(crate) fn run_pair(
    k: &impl PairKernel,
    op: &'static str,
    (s1, l1): (&CpuStorage, &Layout),
    (s2, l2): (&CpuStorage, &Layout),
) -> candle_core::Result<CpuStorage> {
    Ok(match (s1, s2) {
        (CpuStorage::F32(_), CpuStorage::F32(_)) => k
            .run(data::<f32>(op, s1, l1)?, data::<f32>(op, s2, l2)?)
            .into_storage(),
        (CpuStorage::F64(_), CpuStorage::F64(_)) => k
            .run(data::<f64>(op, s1, l1)?, data::<f64>(op, s2, l2)?)
            .into_storage(),
        _ => {
            use candle_core::backend::BackendStorage;
            return Err(KernelError::DType {
                op,
                got: format!("{:?} and {:?}", s1.dtype(), s2.dtype()),
            }
            .into());
        }
    })
}

/// The error for a storage of a dtype the kernels do not serve.
pub(crate) fn dtype_err(op: &'static str, s: &CpuStorage) -> KernelError {
    use candle_core::backend::BackendStorage;
    KernelError::DType {
        op,
        got: format!("{:?}", s.dtype()),
    }
}

/// A kernel over one operand of one float type: the ops' f32/f64 dispatch is [`run_one`].
pub(crate) trait OneKernel {
    fn run<T: Float>(&self, x: &[T]) -> Vec<T>;
}

/// Run `k` on a CPU operand of f32 or f64.
pub(crate) fn run_one(
    k: &impl OneKernel,
    op: &'static str,
    (s, l): (&CpuStorage, &Layout),
) -> candle_core::Result<CpuStorage> {
    Ok(match s {
        CpuStorage::F32(_) => k.run(data::<f32>(op, s, l)?).into_storage(),
        CpuStorage::F64(_) => k.run(data::<f64>(op, s, l)?).into_storage(),
        other => return Err(dtype_err(op, other).into()),
    })
}
