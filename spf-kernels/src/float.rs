//! The element types the kernels accept: f32 (SIMD microkernels) and f64 (portable loops, for
//! gradient checks).

use std::ops::{Add, AddAssign, Div, Mul, Sub};

use crate::conv_engine::{CopyRows, DwTask, FwdTask, WgradTask};
use crate::simd::Level;

/// f32 or f64.
pub(crate) trait Float:
    Copy
    + Send
    + Sync
    + 'static
    + Default
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + AddAssign
    + std::fmt::Debug
{
    const ZERO: Self;
    const ONE: Self;
    const NEG_INFINITY: Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    fn exp(self) -> Self;
    fn floor(self) -> Self;
    fn is_nan(self) -> bool;
    /// Forward rows of one convolution task at `level` (f64 always runs the portable loops).
    fn fwd_task(level: Level, task: &FwdTask<Self>);
    /// Weight-gradient partial sums of one task at `level`.
    fn wgrad_task(level: Level, task: &WgradTask<Self>, out: &mut [Self]);
    /// One depthwise plane by the row-blocked SIMD kernel; false where none covers it (f64
    /// always: the caller then runs the generic tasks).
    fn dw_task(level: Level, task: &DwTask<Self>) -> bool;
    /// Copy rows ([`CopyRows`]) at `level`.
    ///
    /// # Safety
    /// The rows lie inside both buffers and do not overlap.
    unsafe fn copy_rows(level: Level, rows: CopyRows<Self>);
}

impl Float for f32 {
    const ZERO: f32 = 0.0;
    const ONE: f32 = 1.0;
    const NEG_INFINITY: f32 = f32::NEG_INFINITY;
    fn from_f64(v: f64) -> f32 {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn exp(self) -> f32 {
        f32::exp(self)
    }
    fn floor(self) -> f32 {
        f32::floor(self)
    }
    fn is_nan(self) -> bool {
        f32::is_nan(self)
    }
    fn fwd_task(level: Level, task: &FwdTask<f32>) {
        crate::conv_micro::fwd_task_f32(level, task)
    }
    fn wgrad_task(level: Level, task: &WgradTask<f32>, out: &mut [f32]) {
        crate::conv_micro::wgrad_task_f32(level, task, out)
    }
    fn dw_task(level: Level, task: &DwTask<f32>) -> bool {
        crate::conv_micro::dw_task_f32(level, task)
    }
    unsafe fn copy_rows(level: Level, rows: CopyRows<f32>) {
        // SAFETY: the caller's.
        unsafe { crate::conv_micro::copy_rows_f32(level, rows) }
    }
}

impl Float for f64 {
    const ZERO: f64 = 0.0;
    const ONE: f64 = 1.0;
    const NEG_INFINITY: f64 = f64::NEG_INFINITY;
    fn from_f64(v: f64) -> f64 {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn exp(self) -> f64 {
        f64::exp(self)
    }
    fn floor(self) -> f64 {
        f64::floor(self)
    }
    fn is_nan(self) -> bool {
        f64::is_nan(self)
    }
    fn fwd_task(_level: Level, task: &FwdTask<f64>) {
        crate::conv_engine::fwd_task_portable(task)
    }
    fn wgrad_task(_level: Level, task: &WgradTask<f64>, out: &mut [f64]) {
        crate::conv_engine::wgrad_task_portable(task, out)
    }
    fn dw_task(_level: Level, _task: &DwTask<f64>) -> bool {
        false
    }
    unsafe fn copy_rows(_level: Level, rows: CopyRows<f64>) {
        // SAFETY: the caller's.
        unsafe { rows.portable() }
    }
}

/// A raw pointer that rayon tasks share; every task writes a disjoint part.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SyncPtr<T>(pub *mut T);
unsafe impl<T> Send for SyncPtr<T> {}
unsafe impl<T> Sync for SyncPtr<T> {}
impl<T> SyncPtr<T> {
    /// The pointer (a method, so closures capture the whole `Sync` wrapper).
    pub fn get(&self) -> *mut T {
        self.0
    }
}

/// `n` slots not written yet (no zero fill): for buffers that are written completely before
/// they are read; [`assume_init`] turns them into values once they are. Debug builds fill the
/// slots with NaN, so that a slot left unwritten shows in the tests' outputs.
pub(crate) fn uninit<T: Float>(n: usize) -> Vec<std::mem::MaybeUninit<T>> {
    if cfg!(debug_assertions) {
        return vec![std::mem::MaybeUninit::new(T::from_f64(f64::NAN)); n];
    }
    let mut v = Vec::with_capacity(n);
    // SAFETY: `MaybeUninit` slots need no initialisation; the capacity is `n`.
    unsafe { v.set_len(n) };
    v
}

/// The values of `v`.
///
/// # Safety
/// Every slot of `v` has been written.
pub(crate) unsafe fn assume_init<T>(v: Vec<std::mem::MaybeUninit<T>>) -> Vec<T> {
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: `MaybeUninit<T>` has `T`'s layout; the caller vouches for the contents.
    unsafe { Vec::from_raw_parts(v.as_mut_ptr().cast::<T>(), v.len(), v.capacity()) }
}
