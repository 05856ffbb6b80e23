//! The CPU rasterizer's depth sort: its keys (a visible splat's depth bits above its index)
//! ordered by a stable least-significant-digit radix sort on the depth's four bytes. The keys
//! arrive in index order, so a stable sort by depth gives the order of the whole keys (depth,
//! then index): the order of `sort_unstable`, which took most of the forward's binning time
//! (about log2 n comparisons a key, each a branch on data).

/// Bits of depth a pass orders by.
const DIGIT_BITS: u32 = 8;
const BUCKETS: usize = 1 << DIGIT_BITS;

/// Sorts `keys` (depth bits in the high 32, an index increasing along the slice in the low
/// 32) into increasing order, with `scratch` as the other buffer (kept by the caller). A pass
/// whose digit is the same for every key moves nothing and is skipped.
pub(super) fn sort_depth_keys(keys: &mut Vec<u64>, scratch: &mut Vec<u64>) {
    scratch.clear();
    scratch.resize(keys.len(), 0);
    for pass in 0..32 / DIGIT_BITS {
        let shift = 32 + pass * DIGIT_BITS;
        let digit = |k: u64| ((k >> shift) as usize) & (BUCKETS - 1);
        let mut start = [0usize; BUCKETS];
        for &k in keys.iter() {
            start[digit(k)] += 1;
        }
        if start.contains(&keys.len()) {
            continue;
        }
        let mut sum = 0;
        for s in &mut start {
            (*s, sum) = (sum, sum + *s);
        }
        for &k in keys.iter() {
            let d = digit(k);
            scratch[start[d]] = k;
            start[d] += 1;
        }
        std::mem::swap(keys, scratch);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The order of `sort_unstable` on keys of depth bits over increasing indices, with ties
    /// of depth, equal high bytes (skipped passes) and an empty list.
    #[test]
    fn orders_like_a_comparison_sort() {
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        for n in [0usize, 1, 7, 1000, 40_000] {
            let mut keys: Vec<u64> = (0..n)
                .map(|i| {
                    let depth = 0.1 + (next() % 5000) as f32 * 1e-3;
                    ((depth.to_bits() as u64) << 32) | i as u64
                })
                .collect();
            let mut want = keys.clone();
            want.sort_unstable();
            sort_depth_keys(&mut keys, &mut Vec::new());
            assert_eq!(keys, want, "{n} keys");
        }
    }
}
