//! Runtime choice of wider vector instructions for the factory's per-pixel loops.

/// Runs `f` compiled for AVX2 when the CPU has it (checked at run time), else as built
/// (SSE2). Mark the closure `#[inline(always)]` and the code it calls too: otherwise the
/// closure is compiled on its own, without AVX2 (checked with objdump: the AVX2 copies hold
/// ymm instructions only then). The operations and their order do not change, so neither
/// does the result.
#[inline(always)]
pub fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        unsafe fn run<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { run(f) };
    }
    f()
}
