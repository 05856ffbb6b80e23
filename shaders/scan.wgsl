// Exclusive prefix sum of u32, in place, in blocks of WORKGROUP_SIZE * SCAN_PER_THREAD: each
// block is scanned and its total written to `block_sums`; the host scans those recursively and
// `add_block_sums` adds each block's offset back.

struct ScanParams {
    n: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: ScanParams;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> block_sums: array<u32>;

// Padding workgroups of a 2D dispatch must not write: out-of-range writes may be clamped
// onto real elements.
fn num_blocks() -> u32 {
    return (params.n + WORKGROUP_SIZE * SCAN_PER_THREAD - 1u) / (WORKGROUP_SIZE * SCAN_PER_THREAD);
}

var<workgroup> s_sum: array<u32, WORKGROUP_SIZE>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn scan_blocks(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let block = wid.x + wid.y * nwg.x;
    if block >= num_blocks() {
        return;
    }
    let first = block * WORKGROUP_SIZE * SCAN_PER_THREAD + li * SCAN_PER_THREAD;
    var v: array<u32, SCAN_PER_THREAD>;
    var total = 0u;
    for (var k = 0u; k < SCAN_PER_THREAD; k++) {
        let i = first + k;
        var x = 0u;
        if i < params.n {
            x = data[i];
        }
        v[k] = total;
        total += x;
    }
    s_sum[li] = total;
    workgroupBarrier();
    // Hillis-Steele over the per-thread totals (inclusive).
    for (var off = 1u; off < WORKGROUP_SIZE; off <<= 1u) {
        var t = s_sum[li];
        if li >= off {
            t += s_sum[li - off];
        }
        workgroupBarrier();
        s_sum[li] = t;
        workgroupBarrier();
    }
    let before = s_sum[li] - total;
    for (var k = 0u; k < SCAN_PER_THREAD; k++) {
        let i = first + k;
        if i < params.n {
            data[i] = before + v[k];
        }
    }
    if li == WORKGROUP_SIZE - 1u {
        block_sums[block] = s_sum[li];
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn add_block_sums(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let block = wid.x + wid.y * nwg.x;
    if block >= num_blocks() {
        return;
    }
    let offset = block_sums[block];
    let first = block * WORKGROUP_SIZE * SCAN_PER_THREAD + li * SCAN_PER_THREAD;
    for (var k = 0u; k < SCAN_PER_THREAD; k++) {
        let i = first + k;
        if i < params.n {
            data[i] += offset;
        }
    }
}
