//! Runtime CPU-feature dispatch for the numeric kernels: the release build targets baseline
//! x86-64 (SSE2) so one binary runs everywhere, and the hot loops are compiled a second time
//! with AVX2 and FMA enabled and chosen at run time.

/// Whether this CPU has AVX2 and FMA (detected once, then cached by std).
pub fn avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Run `f` compiled with AVX2 and FMA enabled when the CPU has them, else as is.
///
/// Why a trampoline: `f` (a closure over an `#[inline(always)]` kernel) is inlined into the
/// feature-enabled function, so its loops are vectorised 8 floats wide. The arithmetic is
/// element-wise in the same order either way and Rust never contracts a·b + c into an FMA
/// unasked, so both paths give bit-identical results.
#[inline(always)]
pub fn dispatch<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if avx2_fma() {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU was just detected to have AVX2 and FMA.
        return unsafe { with_avx2(f) };
    }
    f()
}
