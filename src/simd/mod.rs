//! The lanes the CPU kernels share. `Lane` (the SSIM blurs, Adam) is `wide`'s portable vector
//! of the width the build has: eight floats where it has AVX (one register), four otherwise
//! (SSE2 on a default x86-64 build, NEON on aarch64); eight on two 128-bit registers each ran
//! out of registers in the rasterizer's backward and spilled (measured on SSE2). The
//! rasterizer's kernels, L_rgb's rows and Adam are generic over `Simd`, which `Lane`, the
//! eight-lane `X8` and the sixteen-lane `X16` all are, so that `dispatch::avx2` and
//! `dispatch::avx512` can run them eight or sixteen wide on a CPU with AVX2 or AVX-512 that
//! the build did not assume (`on_kernel_lanes!` picks). Also the lanes' exponential and unaligned loads and stores of
//! slices.

mod dispatch;
mod ops;
mod x16;
mod x8;

pub(crate) use dispatch::{avx2, avx512, on_kernel_lanes};
pub use dispatch::{has_avx2, has_avx512, widest_lanes};
pub(crate) use x16::X16;
pub(crate) use x8::X8;

use std::ops::{
    Add, AddAssign, BitAnd, BitAndAssign, Div, DivAssign, Mul, MulAssign, Neg, Not, Sub,
};

#[cfg(target_feature = "avx")]
pub type Lane = wide::f32x8;
#[cfg(target_feature = "avx")]
pub const LANES: u32 = 8;

#[cfg(not(target_feature = "avx"))]
pub type Lane = wide::f32x4;
#[cfg(not(target_feature = "avx"))]
pub const LANES: u32 = 4;

/// What the rasterizer's kernels ask of a lane type: arithmetic, comparisons into masks (lanes
/// of all ones or all zeros) and their tests, and the exponential's bit step.
pub trait Simd:
    Copy
    + Default
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + MulAssign
    + DivAssign
    + BitAnd<Output = Self>
    + BitAndAssign
    + Not<Output = Self>
{
    /// Lanes.
    const N: usize;
    /// `[f32; N]`.
    type Array: Copy + Default + std::fmt::Debug + AsRef<[f32]> + AsMut<[f32]>;
    const ZERO: Self;
    const ONE: Self;
    fn splat(v: f32) -> Self;
    fn from_array(a: Self::Array) -> Self;
    fn to_array(self) -> Self::Array;
    fn simd_lt(self, o: Self) -> Self;
    fn simd_le(self, o: Self) -> Self;
    fn simd_gt(self, o: Self) -> Self;
    fn simd_ge(self, o: Self) -> Self;
    /// `t` where the mask `self` is set, `f` elsewhere.
    fn select(self, t: Self, f: Self) -> Self;
    fn any(self) -> bool;
    fn none(self) -> bool;
    /// The mask's set lanes.
    fn count_true(self) -> u32;
    /// The lanes' sum (in an order of the type's).
    fn reduce_add(self) -> f32;
    /// Eight vectors' sums at once.
    #[inline(always)]
    fn reduce_add_8(v: [Self; 8]) -> [f32; 8] {
        v.map(Self::reduce_add)
    }
    /// Sixteen vectors' sums at once (two rounds of eight unless the type has its own).
    #[inline(always)]
    fn reduce_add_16(v: [Self; 16]) -> [f32; 16] {
        let lo = Self::reduce_add_8([v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]]);
        let hi = Self::reduce_add_8([v[8], v[9], v[10], v[11], v[12], v[13], v[14], v[15]]);
        let mut out = [0.0; 16];
        out[..8].copy_from_slice(&lo);
        out[8..].copy_from_slice(&hi);
        out
    }
    fn abs(self) -> Self;
    /// The correctly rounded square root of each lane (the same bits at every width).
    fn sqrt(self) -> Self;
    /// The smaller of each pair, `o` where either is NaN.
    fn fast_min(self, o: Self) -> Self;
    fn fast_max(self, o: Self) -> Self;
    /// 2^n from `exp`'s shifted sum (whose low bits hold n): the float of bits (s + 127) << 23.
    fn pow2_of_shifted(self) -> Self;
    /// `self * a + b`: one fused multiply-add (one rounding) on `X8`, whose kernels run where
    /// the CPU has FMA; a multiply and an add (two roundings) on `wide`'s vectors, whose
    /// builds do not assume it.
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        self * a + b
    }
    /// The `k` (< `N`) floats of `s` from `at` in the first lanes, the others zero.
    #[inline(always)]
    fn load_part(s: &[f32], at: usize, k: usize) -> Self {
        let mut a = Self::Array::default();
        a.as_mut()[..k].copy_from_slice(&s[at..at + k]);
        Self::from_array(a)
    }
    /// Writes the first `k` (< `N`) lanes into the floats of `s` from `at`.
    #[inline(always)]
    fn store_part(self, s: &mut [f32], at: usize, k: usize) {
        s[at..at + k].copy_from_slice(&self.to_array().as_ref()[..k]);
    }
}

/// `Simd` for `wide`'s vectors, each method its own.
macro_rules! simd_for_wide {
    ($t:ty, $i:ty, $n:expr) => {
        impl Simd for $t {
            const N: usize = $n;
            type Array = [f32; $n];
            const ZERO: Self = <$t>::ZERO;
            const ONE: Self = <$t>::ONE;
            #[inline(always)]
            fn splat(v: f32) -> Self {
                <$t>::splat(v)
            }
            #[inline(always)]
            fn from_array(a: Self::Array) -> Self {
                <$t>::from_array(a)
            }
            #[inline(always)]
            fn to_array(self) -> Self::Array {
                <$t>::to_array(self)
            }
            #[inline(always)]
            fn simd_lt(self, o: Self) -> Self {
                <$t>::simd_lt(self, o)
            }
            #[inline(always)]
            fn simd_le(self, o: Self) -> Self {
                <$t>::simd_le(self, o)
            }
            #[inline(always)]
            fn simd_gt(self, o: Self) -> Self {
                <$t>::simd_gt(self, o)
            }
            #[inline(always)]
            fn simd_ge(self, o: Self) -> Self {
                <$t>::simd_ge(self, o)
            }
            #[inline(always)]
            fn select(self, t: Self, f: Self) -> Self {
                <$t>::select(self, t, f)
            }
            #[inline(always)]
            fn any(self) -> bool {
                <$t>::any(self)
            }
            #[inline(always)]
            fn none(self) -> bool {
                <$t>::none(self)
            }
            #[inline(always)]
            fn count_true(self) -> u32 {
                <$t>::to_bitmask(self).count_ones()
            }
            #[inline(always)]
            fn reduce_add(self) -> f32 {
                <$t>::reduce_add(self)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn fast_min(self, o: Self) -> Self {
                <$t>::fast_min(self, o)
            }
            #[inline(always)]
            fn fast_max(self, o: Self) -> Self {
                <$t>::fast_max(self, o)
            }
            #[inline(always)]
            fn pow2_of_shifted(self) -> Self {
                let bits = (bytemuck::cast::<Self, $i>(self) + <$i>::splat(127)) << 23;
                <$t>::from_bits(bytemuck::cast(bits))
            }
        }
    };
}
simd_for_wide!(wide::f32x4, wide::i32x4, 4);
simd_for_wide!(wide::f32x8, wide::i32x8, 8);
simd_for_wide!(wide::f32x16, wide::i32x16, 16);

/// e^x for x <= 0 (clamped to [-87, 0]): x = n ln 2 + r with |r| <= ln 2 / 2, a degree-7
/// Taylor polynomial in r (truncation under 6e-9 relative), 2^n from the exponent bits. The
/// Horner steps are `Simd::mul_add`: fused on `X8` (eight lanes under AVX2 and FMA), a multiply
/// and an add on `wide`'s vectors; within 2 ulp of libm's expf either way. n is rounded by
/// adding 1.5 * 2^23, whose float has a unit last place there, and 2^n read off that sum's low
/// bits (SSE2 has no single rounding instruction).
#[inline(always)]
pub fn exp<V: Simd>(x: V) -> V {
    const SHIFT: f32 = 12_582_912.0;
    let x = x.fast_max(V::splat(-87.0)).fast_min(V::ZERO);
    let shifted = x * V::splat(std::f32::consts::LOG2_E) + V::splat(SHIFT);
    let n = shifted - V::splat(SHIFT);
    // ln 2 split so that n * LN2_HI is exact for |n| < 2^9.
    let r = (x - n * V::splat(0.693_359_4)) - n * V::splat(-2.121_944_4e-4);
    let mut p = V::splat(1.0 / 5040.0);
    for c in [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p.mul_add(r, V::splat(c));
    }
    // shifted's bits are SHIFT's plus n; SHIFT's low nine bits are zero, so shifting the sum
    // plus 127 left by 23 leaves (n + 127) << 23, the float 2^n (n >= -126 here).
    p * shifted.pow2_of_shifted()
}

/// The `V::N` floats of `s` from `at`.
#[inline(always)]
pub fn load<V: Simd>(s: &[f32], at: usize) -> V {
    let mut a = V::Array::default();
    a.as_mut().copy_from_slice(&s[at..at + V::N]);
    V::from_array(a)
}

/// The `k` (< `V::N`) floats of `s` from `at`, in the first lanes, the others zero: a
/// slice's tail short of a vector.
#[inline(always)]
pub fn load_part<V: Simd>(s: &[f32], at: usize, k: usize) -> V {
    V::load_part(s, at, k)
}

/// Writes the first `k` lanes of `v` into the floats of `s` from `at` (`load_part`'s
/// inverse).
#[inline(always)]
pub fn store_part<V: Simd>(s: &mut [f32], at: usize, k: usize, v: V) {
    v.store_part(s, at, k)
}

/// Writes `v` into the `V::N` floats of `s` from `at`.
#[inline(always)]
pub fn store<V: Simd>(s: &mut [f32], at: usize, v: V) {
    s[at..at + V::N].copy_from_slice(v.to_array().as_ref());
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lanes' exponential is within 2 ulp of libm's over the range alpha reaches (and
    /// a little past it), and 1 at 0.
    #[test]
    fn exp_matches_libm() {
        let mut worst = 0.0f32;
        for i in 0..200_000 {
            let x = -20.0 * i as f32 / 200_000.0;
            let got = exp(Lane::splat(x)).to_array()[1];
            let want = x.exp();
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 2.5e-7, "worst relative error {worst}");
        assert!(exp(Lane::ZERO).to_array().iter().all(|&v| v == 1.0));
    }

    /// `X8`, the eight-lane type the AVX2 kernels run, computes each lane's masks and
    /// selects with the same bits as `wide`'s four lanes and their exponential to rounding
    /// (its Horner steps are fused multiply-adds), and its `mul_add` rounds once.
    #[test]
    fn x8_matches_wide_lanes() {
        let xs: Vec<f32> = (0..64).map(|i| -0.37 * i as f32 + 0.5).collect();
        let four: Vec<f32> = xs
            .chunks(4)
            .flat_map(|c| {
                let v = wide::f32x4::from_array(c.try_into().unwrap());
                let e = exp(v);
                let m = v.simd_lt(wide::f32x4::splat(-3.0)) & !v.simd_gt(wide::f32x4::splat(-9.0));
                Simd::select(m, e, v.abs()).to_array()
            })
            .collect();
        let eight = avx2(|| {
            let from = |a: [f32; 8]| X8::from_array(a);
            let eight: Vec<f32> = xs
                .chunks(8)
                .flat_map(|c| {
                    let v = from(c.try_into().unwrap());
                    let e = exp(v);
                    let m = v.simd_lt(X8::splat(-3.0)) & !v.simd_gt(X8::splat(-9.0));
                    m.select(e, v.abs()).to_array()
                })
                .collect();
            let fused = X8::splat(1.0 + f32::EPSILON)
                .mul_add(X8::splat(1.0 - f32::EPSILON), X8::splat(-1.0))
                .to_array()[3];
            assert_eq!(
                fused,
                (1.0 + f32::EPSILON).mul_add(1.0 - f32::EPSILON, -1.0),
                "one rounding"
            );
            assert_ne!(fused, 0.0, "two roundings would give zero");
            let m = X8::splat(1.0).simd_lt(from([0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0]));
            let sum = from([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]).reduce_add();
            let none = X8::ZERO.simd_gt(X8::ONE).none();
            (eight, (m.count_true(), m.any(), m.none()), sum, none)
        });
        let Some((eight, mask, sum, none)) = eight else {
            eprintln!("NOT TESTED: this CPU has no AVX2, so X8 cannot run here");
            return;
        };
        for (k, (e, f)) in eight.iter().zip(&four).enumerate() {
            assert!((e - f).abs() <= 2.5e-7 * f.abs(), "lane {k}: {e} vs {f}");
            // Where the mask picked |x|, both lanes are the same bits.
            if xs[k] > -9.0 {
                assert_eq!(e, f, "lane {k}");
            }
        }
        assert_eq!(mask, (2, true, false));
        let vs: [[f32; 8]; 8] =
            std::array::from_fn(|i| std::array::from_fn(|k| (i * 8 + k) as f32));
        let sums = avx2(|| X8::reduce_add_8(vs.map(X8::from_array))).unwrap();
        assert_eq!(sums, vs.map(|v| v.iter().sum::<f32>()));
        assert_eq!(sum, 36.0);
        assert!(none);
    }

    /// `X16`, the sixteen-lane type the AVX-512 kernels run, gives `X8`'s bits lane for lane
    /// (the exponential, masks, selects, square roots) and its sums are the lanes' sums.
    #[test]
    fn x16_matches_x8_lane_for_lane() {
        let xs: Vec<f32> = (0..64).map(|i| -0.37 * i as f32 + 0.5).collect();
        fn mixed<L: Simd>(v: L) -> L {
            let m = v.simd_lt(L::splat(-3.0)) & !v.simd_gt(L::splat(-9.0));
            m.select(exp(v), v.abs().sqrt())
        }
        let Some(eight) = avx2(|| {
            let mut out = Vec::new();
            for c in xs.chunks(8) {
                out.extend(mixed(X8::from_array(c.try_into().unwrap())).to_array());
            }
            out
        }) else {
            eprintln!("NOT TESTED: this CPU has no AVX2, so X8 and X16 cannot run here");
            return;
        };
        let vs: [[f32; 16]; 8] =
            std::array::from_fn(|i| std::array::from_fn(|k| (i * 16 + k) as f32));
        // Each vector's lanes distinct from every other's, their sums exact in f32.
        let vs16: [[f32; 16]; 16] =
            std::array::from_fn(|i| std::array::from_fn(|k| ((i + 1) * (k + 3) + 7 * i) as f32));
        let want16 = vs16.map(|v| v.iter().sum::<f32>());
        let Some((sixteen, sums, sum, mask, sums16)) = avx512(|| {
            let mut out = Vec::new();
            for c in xs.chunks(16) {
                out.extend(mixed(X16::from_array(c.try_into().unwrap())).to_array());
            }
            let sums = X16::reduce_add_8(vs.map(X16::from_array));
            let sum = X16::from_array(vs[1]).reduce_add();
            let m = X16::from_array(vs[0]).simd_ge(X16::splat(13.0));
            let sums16 = X16::reduce_add_16(vs16.map(X16::from_array));
            (out, sums, sum, (m.count_true(), m.any(), m.none()), sums16)
        }) else {
            eprintln!("NOT TESTED: this CPU has no AVX-512, so X16 cannot run here");
            return;
        };
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&sixteen), bits(&eight));
        assert_eq!(sums, vs.map(|v| v.iter().sum::<f32>()));
        assert_eq!(sum, (16..32).sum::<i32>() as f32);
        assert_eq!(mask, (3, true, false));
        assert_eq!(sums16, want16, "X16::reduce_add_16 against the lanes' sums");
        // The default (two rounds of eight) on the other widths.
        let halves = |v: [f32; 16]| -> [[f32; 8]; 2] {
            [v[..8].try_into().unwrap(), v[8..].try_into().unwrap()]
        };
        let split = vs16.map(halves);
        let eight16 =
            avx2(|| X8::reduce_add_16(std::array::from_fn(|i| X8::from_array(split[i][0]))));
        let want_lo = split.map(|h| h[0].iter().sum::<f32>());
        assert_eq!(eight16, Some(want_lo), "X8::reduce_add_16");
    }

    #[test]
    fn load_and_store_round_trip() {
        let src: Vec<f32> = (0..20).map(|i| i as f32).collect();
        let mut out = vec![0.0; 20];
        store(&mut out, 3, load::<Lane>(&src, 3));
        let l = LANES as usize;
        assert_eq!(&out[3..3 + l], &src[3..3 + l]);
        assert_eq!(out[2], 0.0);
    }

    /// A slice's tail in part of a vector: `k` floats read into the first lanes (the rest
    /// zero), `k` written back and not one more, at the end of the slice too, on every width
    /// this CPU runs (the masked moves of `X8` and `X16`, the copy of the others).
    #[test]
    fn partial_loads_and_stores_touch_k_floats() {
        fn check<V: Simd>() {
            for k in 0..V::N {
                let src: Vec<f32> = (0..k + 5).map(|i| i as f32 + 1.0).collect();
                let at = 5;
                let v = V::load_part(&src, at, k);
                let a = v.to_array();
                assert_eq!(&a.as_ref()[..k], &src[at..], "{} lanes, k {k}", V::N);
                assert!(
                    a.as_ref()[k..].iter().all(|&x| x == 0.0),
                    "{} lanes, k {k}",
                    V::N
                );
                let mut out = vec![-1.0; k + 5];
                (v + V::ONE).store_part(&mut out, at, k);
                assert!(out[..at].iter().all(|&x| x == -1.0));
                let want: Vec<f32> = src[at..].iter().map(|x| x + 1.0).collect();
                assert_eq!(&out[at..], &want[..], "{} lanes, k {k}", V::N);
            }
        }
        check::<wide::f32x4>();
        check::<Lane>();
        let eight = avx2(check::<X8>);
        let sixteen = avx512(check::<X16>);
        if eight.is_none() || sixteen.is_none() {
            eprintln!(
                "NOT TESTED: X8 {} X16 {} (this CPU lacks their instructions)",
                if eight.is_some() {
                    "tested,"
                } else {
                    "not tested,"
                },
                if sixteen.is_some() {
                    "tested"
                } else {
                    "not tested"
                }
            );
        }
    }
}
