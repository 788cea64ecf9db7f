//! Counted floating-point work of the linear algebra (feature `flops`, off by default).
//!
//! The benchmarks' GFLOP/s must come from a count, not an estimate: every kernel of [`super::linalg`] and
//! [`super::gemm`] adds the operations it executes (a multiply-add is two; steps a kernel skips because
//! an operand is zero are not counted). Without the feature [`add`] is empty and the counts fold away.
//! Not counted: the model's evaluations and dual-number Jacobians, and the interior-point loop's own
//! vector arithmetic, which are not written as kernels.

#[cfg(feature = "flops")]
use core::sync::atomic::{AtomicUsize, Ordering};

#[cfg(feature = "flops")]
static COUNT: AtomicUsize = AtomicUsize::new(0);

/// Adds `n` floating-point operations to the count.
#[inline(always)]
pub fn add(n: usize) {
    #[cfg(feature = "flops")]
    COUNT.fetch_add(n, Ordering::Relaxed);
    #[cfg(not(feature = "flops"))]
    let _ = n;
}

/// The operations counted since the last call (`None` when the feature is off). The count is global: read
/// it around work that runs alone.
pub fn take() -> Option<usize> {
    #[cfg(feature = "flops")]
    return Some(COUNT.swap(0, Ordering::Relaxed));
    #[cfg(not(feature = "flops"))]
    None
}
