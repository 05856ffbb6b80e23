//! `X16`: sixteen float lanes in one AVX-512 register, for the rasterizer's kernels, which
//! `dispatch::avx512` runs compiled for AVX-512 on a CPU that has it. A tile row is sixteen
//! pixels, so at sixteen lanes a row is one group: each splat's span is composited once a row
//! instead of once for each of the row's two eight-lane groups, and the backward reduces a
//! splat's gradient across the row without merging two groups' events. Masks are vectors of
//! all-ones lanes, as `Simd` asks; LLVM keeps them in mask registers where the operations
//! allow (the comparisons and blends are mask instructions on AVX-512).
//!
//! Safety: an AVX-512 instruction on a CPU without it is undefined behaviour, so X16's
//! operations must run only where the CPU has AVX-512F and DQ. `X16` is the crate's own
//! (`pub(crate)`), and the crate runs it only through `dispatch::avx512`, which checks the
//! CPU first (`Kernel::Lanes16` is resolved to eight or four lanes where the check fails).
//! Off x86-64, `X16` is `wide`'s portable sixteen lanes.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
pub(crate) use avx512::X16;
#[cfg(not(target_arch = "x86_64"))]
pub(crate) type X16 = wide::f32x16;

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use crate::simd::ops::vector_ops;
    use crate::simd::{Simd, X8};

    #[derive(Clone, Copy)]
    #[repr(transparent)]
    pub(crate) struct X16(__m512);

    /// An operation on X16s: an intrinsic that needs AVX-512 (see the module's safety).
    macro_rules! op {
        ($e:expr) => {
            // SAFETY: X16's operations run only on CPUs with AVX-512F and DQ (module
            // documentation).
            unsafe { $e }
        };
    }

    vector_ops!(X16: add _mm512_add_ps, sub _mm512_sub_ps, mul _mm512_mul_ps, div _mm512_div_ps,
        and _mm512_and_ps, xor _mm512_xor_ps, splat _mm512_set1_ps, ones _mm512_castsi512_ps(_mm512_set1_epi32(-1)));

    impl X16 {
        /// The lanes whose sign bit is set (a mask's set lanes).
        #[inline(always)]
        fn bits(self) -> __mmask16 {
            op!(_mm512_movepi32_mask(_mm512_castps_si512(self.0)))
        }

        /// The mask vector of a comparison's mask register.
        #[inline(always)]
        fn of_bits(k: __mmask16) -> X16 {
            X16(op!(_mm512_castsi512_ps(_mm512_movm_epi32(k))))
        }

        /// The low and high eight lanes.
        #[inline(always)]
        fn halves(self) -> (X8, X8) {
            (
                X8(op!(_mm512_castps512_ps256(self.0))),
                X8(op!(_mm512_extractf32x8_ps::<1>(self.0))),
            )
        }
    }

    /// The rounds of `X16::reduce_add_16`'s tree: functions, not closures, because a
    /// closure is compiled apart from the AVX-512 function it is called in (see
    /// `reduce_add_8`).
    mod tree {
        use std::arch::x86_64::*;

        /// Blocks (a0 a1 b0 b1) + (a2 a3 b2 b3) of 128 bits.
        #[inline(always)]
        pub fn halves(a: __m512, b: __m512) -> __m512 {
            op!(_mm512_add_ps(
                _mm512_shuffle_f32x4::<0x44>(a, b),
                _mm512_shuffle_f32x4::<0xEE>(a, b)
            ))
        }
        /// Blocks (a0 a2 b0 b2) + (a1 a3 b1 b3).
        #[inline(always)]
        pub fn quarters(a: __m512, b: __m512) -> __m512 {
            op!(_mm512_add_ps(
                _mm512_shuffle_f32x4::<0x88>(a, b),
                _mm512_shuffle_f32x4::<0xDD>(a, b)
            ))
        }
        /// In each block, lanes (a0 a1 b0 b1) + (a2 a3 b2 b3).
        #[inline(always)]
        pub fn pairs(a: __m512, b: __m512) -> __m512 {
            op!(_mm512_add_ps(
                _mm512_shuffle_ps::<0x44>(a, b),
                _mm512_shuffle_ps::<0xEE>(a, b)
            ))
        }
        /// In each block, lanes (a0 a2 b0 b2) + (a1 a3 b1 b3).
        #[inline(always)]
        pub fn singles(a: __m512, b: __m512) -> __m512 {
            op!(_mm512_add_ps(
                _mm512_shuffle_ps::<0x88>(a, b),
                _mm512_shuffle_ps::<0xDD>(a, b)
            ))
        }
    }

    impl Simd for X16 {
        const N: usize = 16;
        type Array = [f32; 16];
        // SAFETY: a bit copy of sixteen floats into their vector type (no instruction).
        const ZERO: X16 = X16(unsafe { std::mem::transmute::<[f32; 16], __m512>([0.0; 16]) });
        const ONE: X16 = X16(unsafe { std::mem::transmute::<[f32; 16], __m512>([1.0; 16]) });

        #[inline(always)]
        fn splat(v: f32) -> X16 {
            X16(op!(_mm512_set1_ps(v)))
        }
        #[inline(always)]
        fn from_array(a: [f32; 16]) -> X16 {
            // The pointer reads sixteen floats of `a`.
            X16(op!(_mm512_loadu_ps(a.as_ptr())))
        }
        #[inline(always)]
        fn to_array(self) -> [f32; 16] {
            let mut a = [0.0; 16];
            op!(_mm512_storeu_ps(a.as_mut_ptr(), self.0));
            a
        }
        // Ordered comparisons, quiet, as `X8`'s.
        #[inline(always)]
        fn simd_lt(self, o: X16) -> X16 {
            X16::of_bits(op!(_mm512_cmp_ps_mask::<_CMP_LT_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn simd_le(self, o: X16) -> X16 {
            X16::of_bits(op!(_mm512_cmp_ps_mask::<_CMP_LE_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn simd_gt(self, o: X16) -> X16 {
            X16::of_bits(op!(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn simd_ge(self, o: X16) -> X16 {
            X16::of_bits(op!(_mm512_cmp_ps_mask::<_CMP_GE_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn select(self, t: X16, f: X16) -> X16 {
            X16(op!(_mm512_mask_blend_ps(self.bits(), f.0, t.0)))
        }
        #[inline(always)]
        fn any(self) -> bool {
            self.bits() != 0
        }
        #[inline(always)]
        fn none(self) -> bool {
            self.bits() == 0
        }
        #[inline(always)]
        fn count_true(self) -> u32 {
            self.bits().count_ones()
        }
        /// The halves added first, then `X8`'s sum of theirs.
        #[inline(always)]
        fn reduce_add(self) -> f32 {
            let (lo, hi) = self.halves();
            (lo + hi).reduce_add()
        }
        /// A tree of four rounds, each pairing vectors and adding the halves that a shuffle
        /// lines up (256-bit halves, then 128-bit quarters, then pairs and single lanes
        /// within the quarters), so that every instruction works on sixteen lanes; vectors
        /// the caller passes as constant zeros fold away. The last round leaves vector
        /// 4m + k's sum in lane 4k + m, which one permutation puts in place. 37 instructions
        /// for the backward's eleven sums where two rounds of `reduce_add_8` took about 60.
        #[inline(always)]
        fn reduce_add_16(v: [X16; 16]) -> [f32; 16] {
            let mut p = [op!(_mm512_setzero_ps()); 8];
            for k in 0..8 {
                p[k] = tree::halves(v[2 * k].0, v[2 * k + 1].0);
            }
            let mut r = [op!(_mm512_setzero_ps()); 4];
            for k in 0..4 {
                r[k] = tree::quarters(p[2 * k], p[2 * k + 1]);
            }
            let w = tree::singles(tree::pairs(r[0], r[1]), tree::pairs(r[2], r[3]));
            // Output lane i takes vector i's sum from lane 4 (i % 4) + i / 4.
            let from = op!(_mm512_setr_epi32(
                0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15
            ));
            X16(op!(_mm512_permutexvar_ps(from, w))).to_array()
        }
        /// The halves of each added, then `X8`'s eight sums at once.
        #[inline(always)]
        fn reduce_add_8(v: [X16; 8]) -> [f32; 8] {
            // No `map` with a closure: a closure is compiled apart from the AVX-512 function
            // it is called in, and there the intrinsics were calls (measured: 40% of a
            // training step).
            let mut folded = [X8::ZERO; 8];
            for k in 0..8 {
                let (lo, hi) = v[k].halves();
                folded[k] = lo + hi;
            }
            X8::reduce_add_8(folded)
        }
        #[inline(always)]
        fn abs(self) -> X16 {
            X16(op!(_mm512_abs_ps(self.0)))
        }
        #[inline(always)]
        fn sqrt(self) -> X16 {
            X16(op!(_mm512_sqrt_ps(self.0)))
        }
        #[inline(always)]
        fn fast_min(self, o: X16) -> X16 {
            X16(op!(_mm512_min_ps(self.0, o.0)))
        }
        #[inline(always)]
        fn fast_max(self, o: X16) -> X16 {
            X16(op!(_mm512_max_ps(self.0, o.0)))
        }
        #[inline(always)]
        fn mul_add(self, a: X16, b: X16) -> X16 {
            X16(op!(_mm512_fmadd_ps(self.0, a.0, b.0)))
        }
        // Masked: a copy through an array was a call to memcpy per tail (Adam's three SH
        // colours an item at degree 0).
        #[inline(always)]
        fn load_part(s: &[f32], at: usize, k: usize) -> X16 {
            let s = &s[at..at + k];
            let mask = ((1u32 << k.min(16)) - 1) as __mmask16;
            // The mask covers at most the slice's k floats: masked-off lanes are not read.
            X16(op!(_mm512_maskz_loadu_ps(mask, s.as_ptr())))
        }
        #[inline(always)]
        fn store_part(self, s: &mut [f32], at: usize, k: usize) {
            let s = &mut s[at..at + k];
            let mask = ((1u32 << k.min(16)) - 1) as __mmask16;
            op!(_mm512_mask_storeu_ps(s.as_mut_ptr(), mask, self.0))
        }
        #[inline(always)]
        fn pow2_of_shifted(self) -> X16 {
            let bits = op!(_mm512_add_epi32(
                _mm512_castps_si512(self.0),
                _mm512_set1_epi32(127)
            ));
            X16(op!(_mm512_castsi512_ps(_mm512_slli_epi32::<23>(bits))))
        }
    }
}
