//! Runtime CPU-feature dispatch for the numeric kernels: the release build targets baseline
//! x86-64 (SSE2) so one binary runs everywhere, and the hot loops are compiled a second time
//! with AVX2 and FMA enabled and chosen at run time (docs/DESIGN.md §12).
//!
//! Every kernel asks [`level`], which is decided once per process: the best level the CPU
//! has, unless the environment variable `DME_SIMD=portable` forces the portable path (so
//! both paths can be tested on one machine).

use std::sync::OnceLock;

/// The instruction sets the kernels are compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum CpuLevel {
    /// Baseline code, on every CPU.
    Portable,
    /// x86-64 with AVX2 and FMA.
    Avx2Fma,
}

/// Environment variable that caps the level: `portable` forces the portable path; `avx2` (or
/// unset) uses AVX2 and FMA when the CPU has them.
pub const SIMD_ENV: &str = "DME_SIMD";

/// The level the kernels run at in this process (detected once, then cached).
pub fn level() -> CpuLevel {
    static LEVEL: OnceLock<CpuLevel> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let detected = detect();
        match std::env::var(SIMD_ENV) {
            Ok(v) if v.trim().eq_ignore_ascii_case("portable") => CpuLevel::Portable,
            _ => detected,
        }
    })
}

/// The best level this CPU supports.
fn detect() -> CpuLevel {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return CpuLevel::Avx2Fma;
        }
    }
    CpuLevel::Portable
}

/// Whether the kernels run with AVX2 and FMA: the CPU has them and the environment did not
/// force the portable path.
pub fn avx2_fma() -> bool {
    level() >= CpuLevel::Avx2Fma
}

/// Run `f` compiled with AVX2 and FMA enabled when [`avx2_fma`], else as is.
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
        // SAFETY: the CPU was detected to have AVX2 and FMA (`level` never reports more).
        return unsafe { with_avx2(f) };
    }
    f()
}
