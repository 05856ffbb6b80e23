//! The lane type the CPU kernels share (the rasterizer's pixel loops, the SSIM blurs, Adam):
//! `wide`'s portable vectors, eight floats where the build has AVX (one register), four
//! otherwise (SSE2 on a default x86-64 build, NEON on aarch64). Eight on two 128-bit
//! registers each ran out of registers in the rasterizer's backward and spilled (measured on
//! SSE2). Also the lanes' exponential and unaligned loads and stores of slices.

#[cfg(target_feature = "avx")]
pub type Lane = wide::f32x8;
#[cfg(target_feature = "avx")]
pub type LaneI = wide::i32x8;
#[cfg(target_feature = "avx")]
pub const LANES: u32 = 8;

#[cfg(not(target_feature = "avx"))]
pub type Lane = wide::f32x4;
#[cfg(not(target_feature = "avx"))]
pub type LaneI = wide::i32x4;
#[cfg(not(target_feature = "avx"))]
pub const LANES: u32 = 4;

const L: usize = LANES as usize;

/// e^x for x <= 0 (clamped to [-87, 0]): x = n ln 2 + r with |r| <= ln 2 / 2, a degree-7
/// Taylor polynomial in r (truncation under 6e-9 relative), 2^n from the exponent bits. In
/// plain multiplies and adds, no fused multiply-add, so that a forward and its backward, and
/// two machines, compute the same bits; within 2 ulp of libm's expf. n is rounded by adding
/// 1.5 * 2^23, whose float has a unit last place there, and 2^n read off that sum's low bits
/// (SSE2 has no single rounding instruction).
#[inline(always)]
pub fn exp_lanes(x: Lane) -> Lane {
    const SHIFT: f32 = 12_582_912.0;
    let x = x.fast_max(Lane::splat(-87.0)).fast_min(Lane::ZERO);
    let shifted = x * Lane::splat(std::f32::consts::LOG2_E) + Lane::splat(SHIFT);
    let n = shifted - Lane::splat(SHIFT);
    // ln 2 split so that n * LN2_HI is exact for |n| < 2^9.
    let r = (x - n * Lane::splat(0.693_359_4)) - n * Lane::splat(-2.121_944_4e-4);
    let mut p = Lane::splat(1.0 / 5040.0);
    for c in [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + Lane::splat(c);
    }
    // shifted's bits are SHIFT's plus n; SHIFT's low nine bits are zero, so shifting the sum
    // plus 127 left by 23 leaves (n + 127) << 23, the float 2^n (n >= -126 here).
    let bits: LaneI = (bytemuck::cast::<Lane, LaneI>(shifted) + LaneI::splat(127)) << 23;
    p * Lane::from_bits(bytemuck::cast(bits))
}

/// The `LANES` floats of `s` from `at`.
#[inline(always)]
pub fn load(s: &[f32], at: usize) -> Lane {
    let a: [f32; L] = s[at..at + L].try_into().expect("LANES floats");
    Lane::from_array(a)
}

/// Writes `v` into the `LANES` floats of `s` from `at`.
#[inline(always)]
pub fn store(s: &mut [f32], at: usize, v: Lane) {
    s[at..at + L].copy_from_slice(&v.to_array());
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lanes' exponential is within 2 ulp of libm's over the range alpha reaches (and
    /// a little past it), and 1 at 0.
    #[test]
    fn exp_lanes_matches_libm() {
        let mut worst = 0.0f32;
        for i in 0..200_000 {
            let x = -20.0 * i as f32 / 200_000.0;
            let got = exp_lanes(Lane::splat(x)).to_array()[1];
            let want = x.exp();
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 2.5e-7, "worst relative error {worst}");
        assert!(exp_lanes(Lane::ZERO).to_array().iter().all(|&v| v == 1.0));
    }

    #[test]
    fn load_and_store_round_trip() {
        let src: Vec<f32> = (0..20).map(|i| i as f32).collect();
        let mut out = vec![0.0; 20];
        store(&mut out, 3, load(&src, 3));
        assert_eq!(&out[3..3 + L], &src[3..3 + L]);
        assert_eq!(out[2], 0.0);
    }
}
