//! Running a kernel compiled for AVX2, or for AVX-512, when the CPU has it and the build did
//! not assume it: the call of a `#[target_feature]` function, made only after the CPU was
//! asked.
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

/// Whether this CPU runs AVX-512 F and DQ besides AVX2 and FMA, which the sixteen-lane
/// kernels are compiled for (false off x86-64).
pub fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        has_avx2()
            && std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512dq")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The widest lanes the CPU runs (16 with AVX-512, 8 with AVX2, else 4), or fewer where the
/// environment's `TOPOGS_LANES` asks for them (4, 8 or 16; a width the CPU lacks, or
/// anything else, is ignored): the width the lane kernels take by default. Read once.
pub fn widest_lanes() -> usize {
    static WIDTH: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *WIDTH.get_or_init(|| {
        let have = if has_avx512() {
            16
        } else if has_avx2() {
            8
        } else {
            4
        };
        match std::env::var("TOPOGS_LANES")
            .ok()
            .and_then(|v| v.trim().parse().ok())
        {
            Some(w @ (4 | 8 | 16)) if w <= have => w,
            _ => have,
        }
    })
}

/// `avx2` for AVX-512: runs `f` compiled for AVX-512 F and DQ (and AVX2 and FMA), or returns
/// `None` where the CPU lacks any of them.
#[inline(always)]
pub(crate) fn avx512<R>(f: impl FnOnce() -> R) -> Option<R> {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: calling a function compiled for AVX-512 F and DQ, AVX2 and FMA needs
        // only a CPU that has them, checked just above.
        return Some(unsafe { with_avx512(f) });
    }
    let _ = f;
    None
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
fn with_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `f::<simd::X16>(args)` run under `avx512` where `width` is 16, `f::<simd::X8>(args)`
/// under `avx2` where it is 8, `f::<Four>(args)` otherwise: `on_kernel_lanes!(width, Four,
/// f(args))`. A width of 16 must hold only where the CPU has AVX-512 (`has_avx512`), 8 only
/// where it has AVX2.
macro_rules! on_kernel_lanes {
    ($width:expr, $four:ty, $($f:ident)::+ ( $($a:expr),* $(,)? )) => {
        match $width {
            16 => $crate::simd::avx512(
                #[inline(always)] || $($f)::+::<$crate::simd::X16>($($a),*)
            )
            .expect("sixteen lanes only where the CPU has AVX-512"),
            8 => $crate::simd::avx2(#[inline(always)] || $($f)::+::<$crate::simd::X8>($($a),*))
                .expect("eight lanes only where the CPU has AVX2"),
            _ => $($f)::+::<$four>($($a),*),
        }
    };
}
pub(crate) use on_kernel_lanes;
