// One pass of a stable LSD radix sort (RADIX_BITS per pass) of u32 keys with u32 values:
// `count` builds each block's bucket histogram (stored bucket-major so that one exclusive scan
// of the whole table gives every (bucket, block) its output offset), `scatter` writes each
// element to its offset plus its rank among equal digits earlier in the block. The rank comes
// from a workgroup scan of 16 bucket counters packed two per u32 (a block round has at most
// 256 elements, which fits 16 bits), which needs no subgroup operations.

struct SortParams {
    n: u32,
    shift: u32,
    num_blocks: u32,
    _pad0: u32,
}

@group(0) @binding(0) var<uniform> params: SortParams;
@group(0) @binding(1) var<storage, read> keys_in: array<u32>;
@group(0) @binding(2) var<storage, read> vals_in: array<u32>;
@group(0) @binding(3) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(4) var<storage, read_write> vals_out: array<u32>;
@group(0) @binding(5) var<storage, read_write> hist: array<u32>;

var<workgroup> s_hist: array<atomic<u32>, RADIX_BUCKETS>;
var<workgroup> s_lo: array<vec4<u32>, WORKGROUP_SIZE>;
var<workgroup> s_hi: array<vec4<u32>, WORKGROUP_SIZE>;
var<workgroup> s_base: array<u32, RADIX_BUCKETS>;

fn digit(key: u32) -> u32 {
    return (key >> params.shift) & (RADIX_BUCKETS - 1u);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn count(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let block = wid.x + wid.y * nwg.x;
    if block >= params.num_blocks {
        return;
    }
    if li < RADIX_BUCKETS {
        atomicStore(&s_hist[li], 0u);
    }
    workgroupBarrier();
    for (var k = 0u; k < SORT_BLOCK / WORKGROUP_SIZE; k++) {
        let i = block * SORT_BLOCK + k * WORKGROUP_SIZE + li;
        if i < params.n {
            atomicAdd(&s_hist[digit(keys_in[i])], 1u);
        }
    }
    workgroupBarrier();
    if li < RADIX_BUCKETS {
        hist[li * params.num_blocks + block] = atomicLoad(&s_hist[li]);
    }
}

fn packed_count(lo: vec4<u32>, hi: vec4<u32>, d: u32) -> u32 {
    let lane = (d >> 1u) & 3u;
    let word = select(lo[lane], hi[lane], d >= 8u);
    return (word >> ((d & 1u) * 16u)) & 0xffffu;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn scatter(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let block = wid.x + wid.y * nwg.x;
    if block >= params.num_blocks {
        return;
    }
    if li < RADIX_BUCKETS {
        s_base[li] = hist[li * params.num_blocks + block];
    }
    for (var round = 0u; round < SORT_BLOCK / WORKGROUP_SIZE; round++) {
        let i = block * SORT_BLOCK + round * WORKGROUP_SIZE + li;
        let valid = i < params.n;
        var key = 0u;
        var d = 0u;
        var lo = vec4<u32>(0u);
        var hi = vec4<u32>(0u);
        if valid {
            key = keys_in[i];
            d = digit(key);
            let inc = 1u << ((d & 1u) * 16u);
            let lane = (d >> 1u) & 3u;
            if d >= 8u {
                hi[lane] = inc;
            } else {
                lo[lane] = inc;
            }
        }
        s_lo[li] = lo;
        s_hi[li] = hi;
        workgroupBarrier();
        for (var off = 1u; off < WORKGROUP_SIZE; off <<= 1u) {
            var a = s_lo[li];
            var b = s_hi[li];
            if li >= off {
                a += s_lo[li - off];
                b += s_hi[li - off];
            }
            workgroupBarrier();
            s_lo[li] = a;
            s_hi[li] = b;
            workgroupBarrier();
        }
        if valid {
            let rank = packed_count(s_lo[li], s_hi[li], d) - 1u;
            let dst = s_base[d] + rank;
            keys_out[dst] = key;
            vals_out[dst] = vals_in[i];
        }
        workgroupBarrier();
        if li < RADIX_BUCKETS {
            s_base[li] += packed_count(s_lo[WORKGROUP_SIZE - 1u], s_hi[WORKGROUP_SIZE - 1u], li);
        }
        workgroupBarrier();
    }
}
