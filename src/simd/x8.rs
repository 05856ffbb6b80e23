//! `X8`: eight float lanes in one AVX register, for the kernels that `dispatch::avx2` runs
//! compiled for AVX2 on a CPU that has it and a build that did not assume it. `wide`'s own
//! eight-lane type is chosen when that crate is compiled (two SSE2 halves on a default x86-64
//! build, even inside an AVX2 function), and a plain `[f32; 8]` with a loop per operation
//! left the backward scalar (LLVM split its structs of arrays into floats and spilled them:
//! 52% of its time on the stack, measured); hence the intrinsics.
//!
//! Safety: an AVX2 instruction on a CPU without AVX2 is undefined behaviour, so X8's
//! operations must run only where the CPU has it. `X8` is the crate's own (`pub(crate)`), and
//! the crate runs it only through `dispatch::avx2`, which checks the CPU first
//! (`Kernel::Lanes8` is resolved to four lanes where the check fails). Off x86-64, `X8` is
//! `wide`'s portable eight lanes.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
pub(crate) use avx::X8;
#[cfg(not(target_arch = "x86_64"))]
pub(crate) type X8 = wide::f32x8;

#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::*;

    use crate::simd::ops::vector_ops;
    use crate::simd::Simd;

    #[derive(Clone, Copy)]
    #[repr(transparent)]
    pub(crate) struct X8(pub(crate) __m256);

    /// An operation on X8s: an intrinsic that needs AVX or AVX2 (see the module's safety).
    macro_rules! op {
        ($e:expr) => {
            // SAFETY: X8's operations run only on CPUs with AVX2 (module documentation).
            unsafe { $e }
        };
    }

    vector_ops!(X8: add _mm256_add_ps, sub _mm256_sub_ps, mul _mm256_mul_ps, div _mm256_div_ps,
        and _mm256_and_ps, xor _mm256_xor_ps, splat _mm256_set1_ps, ones _mm256_castsi256_ps(_mm256_set1_epi32(-1)));

    /// The mask of the first `k` lanes (sign bits set), for the masked moves.
    #[inline(always)]
    fn first_lanes(k: usize) -> __m256i {
        op!(_mm256_cmpgt_epi32(
            _mm256_set1_epi32(k.min(8) as i32),
            _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7)
        ))
    }

    impl X8 {
        #[inline(always)]
        fn sign_bits(self) -> u32 {
            op!(_mm256_movemask_ps(self.0)) as u32
        }
    }

    impl Simd for X8 {
        const N: usize = 8;
        type Array = [f32; 8];
        // SAFETY: a bit copy of eight floats into their vector type (no instruction).
        const ZERO: X8 = X8(unsafe { std::mem::transmute::<[f32; 8], __m256>([0.0; 8]) });
        const ONE: X8 = X8(unsafe { std::mem::transmute::<[f32; 8], __m256>([1.0; 8]) });

        #[inline(always)]
        fn splat(v: f32) -> X8 {
            X8(op!(_mm256_set1_ps(v)))
        }
        #[inline(always)]
        fn from_array(a: [f32; 8]) -> X8 {
            // The pointer reads eight floats of `a`.
            X8(op!(_mm256_loadu_ps(a.as_ptr())))
        }
        #[inline(always)]
        fn to_array(self) -> [f32; 8] {
            let mut a = [0.0; 8];
            op!(_mm256_storeu_ps(a.as_mut_ptr(), self.0));
            a
        }
        // Ordered comparisons, quiet: the masks SSE2's cmpltps and friends give `wide`.
        #[inline(always)]
        fn simd_lt(self, o: X8) -> X8 {
            X8(op!(_mm256_cmp_ps::<_CMP_LT_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn simd_le(self, o: X8) -> X8 {
            X8(op!(_mm256_cmp_ps::<_CMP_LE_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn simd_gt(self, o: X8) -> X8 {
            X8(op!(_mm256_cmp_ps::<_CMP_GT_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn simd_ge(self, o: X8) -> X8 {
            X8(op!(_mm256_cmp_ps::<_CMP_GE_OQ>(self.0, o.0)))
        }
        #[inline(always)]
        fn select(self, t: X8, f: X8) -> X8 {
            X8(op!(_mm256_blendv_ps(f.0, t.0, self.0)))
        }
        #[inline(always)]
        fn any(self) -> bool {
            self.sign_bits() != 0
        }
        #[inline(always)]
        fn none(self) -> bool {
            self.sign_bits() == 0
        }
        #[inline(always)]
        fn count_true(self) -> u32 {
            self.sign_bits().count_ones()
        }
        /// The two halves added first, then lane 0 to 3 of their sum: eight lanes added in
        /// a row were one chain of seven dependent adds per sum (the backward's per-splat
        /// reduction of eleven sums, measured slower than four lanes' before this).
        #[inline(always)]
        fn reduce_add(self) -> f32 {
            let half = op!(_mm_add_ps(
                _mm256_castps256_ps128(self.0),
                _mm256_extractf128_ps::<1>(self.0)
            ));
            let mut a = [0.0f32; 4];
            op!(_mm_storeu_ps(a.as_mut_ptr(), half));
            a.iter().sum()
        }
        /// Two rounds of pairwise adds within 128-bit halves, then the halves added: ten
        /// instructions for the eight sums where one at a time took about sixty.
        #[inline(always)]
        fn reduce_add_8(v: [X8; 8]) -> [f32; 8] {
            let h = |a: X8, b: X8| op!(_mm256_hadd_ps(a.0, b.0));
            let (h01, h23, h45, h67) = (h(v[0], v[1]), h(v[2], v[3]), h(v[4], v[5]), h(v[6], v[7]));
            // Lane k < 4 of q0123 sums v[k]'s lanes 0 to 3, lane 4 + k its lanes 4 to 7.
            let q0123 = op!(_mm256_hadd_ps(h01, h23));
            let q4567 = op!(_mm256_hadd_ps(h45, h67));
            let lo = op!(_mm256_permute2f128_ps::<0x20>(q0123, q4567));
            let hi = op!(_mm256_permute2f128_ps::<0x31>(q0123, q4567));
            X8(op!(_mm256_add_ps(lo, hi))).to_array()
        }
        #[inline(always)]
        fn abs(self) -> X8 {
            let magnitude = op!(_mm256_castsi256_ps(_mm256_set1_epi32(i32::MAX)));
            X8(op!(_mm256_and_ps(self.0, magnitude)))
        }
        #[inline(always)]
        fn sqrt(self) -> X8 {
            X8(op!(_mm256_sqrt_ps(self.0)))
        }
        #[inline(always)]
        fn fast_min(self, o: X8) -> X8 {
            X8(op!(_mm256_min_ps(self.0, o.0)))
        }
        #[inline(always)]
        fn fast_max(self, o: X8) -> X8 {
            X8(op!(_mm256_max_ps(self.0, o.0)))
        }
        #[inline(always)]
        fn mul_add(self, a: X8, b: X8) -> X8 {
            X8(op!(_mm256_fmadd_ps(self.0, a.0, b.0)))
        }
        // Masked, as `X16`'s.
        #[inline(always)]
        fn load_part(s: &[f32], at: usize, k: usize) -> X8 {
            let s = &s[at..at + k];
            // The mask covers at most the slice's k floats: masked-off lanes are not read.
            X8(op!(_mm256_maskload_ps(s.as_ptr(), first_lanes(k))))
        }
        #[inline(always)]
        fn store_part(self, s: &mut [f32], at: usize, k: usize) {
            let s = &mut s[at..at + k];
            op!(_mm256_maskstore_ps(s.as_mut_ptr(), first_lanes(k), self.0))
        }
        #[inline(always)]
        fn pow2_of_shifted(self) -> X8 {
            let bits = op!(_mm256_add_epi32(
                _mm256_castps_si256(self.0),
                _mm256_set1_epi32(127)
            ));
            X8(op!(_mm256_castsi256_ps(_mm256_slli_epi32::<23>(bits))))
        }
    }
}
