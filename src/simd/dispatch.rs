//! Running a kernel compiled for AVX2 when the CPU has it and the build did not assume it:
//! the call of a `#[target_feature]` function, made only after the CPU was asked.
#![allow(unsafe_code)]

/// Whether this CPU runs AVX2 and FMA, which the eight-lane kernels are compiled for (the
/// answer is cached by the standard library; false off x86-64).
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Runs `f` compiled for AVX2 and FMA, or returns `None` where the CPU lacks either. Only
/// what inlines into `f` is compiled so: the kernels mark their lane code `#[inline(always)]`
/// and `f` should be an `#[inline(always)]` closure. FMA is enabled for `X8::mul_add` (the
/// exponential's Horner steps, the compositing sums, the blurs' taps): one rounding where
/// four lanes round twice, so eight and four lanes agree to rounding, not to the bit.
#[inline(always)]
pub(crate) fn avx2<R>(f: impl FnOnce() -> R) -> Option<R> {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: calling a function compiled for AVX2 needs only a CPU that has AVX2,
        // checked just above.
        return Some(unsafe { with_avx2(f) });
    }
    let _ = f;
    None
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `f::<simd::X8>(args)` run under `avx2` where `eight`, `f::<Four>(args)` otherwise:
/// `on_lanes!(eight, Four, f(args))`, for a function generic over `Simd` whose lane code is
/// `#[inline(always)]`. `eight` must hold only where the CPU has AVX2.
macro_rules! on_lanes {
    ($eight:expr, $four:ty, $($f:ident)::+ ( $($a:expr),* $(,)? )) => {
        if $eight {
            $crate::simd::avx2(#[inline(always)] || $($f)::+::<$crate::simd::X8>($($a),*))
                .expect("eight lanes only where the CPU has AVX2")
        } else {
            $($f)::+::<$four>($($a),*)
        }
    };
}
pub(crate) use on_lanes;
