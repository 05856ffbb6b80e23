//! How much memory a run holds, for the leak check (`topogs bench --speed`,
//! `tests/train_memory.rs`) and `reconstruct`'s peak: the process's resident and peak resident
//! memory from `/proc/self/status`, and the GPU buffer memory and object counts wgpu keeps
//! (its `counters` feature). Reads only; on systems without `/proc` the process figures are None.

/// One sample of the memory a process and its GPU device hold.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MemorySample {
    /// Resident set (VmRSS), bytes.
    pub resident: Option<u64>,
    /// Peak resident set so far (VmHWM), bytes.
    pub peak_resident: Option<u64>,
    /// Bytes wgpu has allocated for buffers on the device (0 where the backend does not count).
    pub gpu_buffer_bytes: u64,
    /// Live wgpu buffers and bind groups: objects that a per-step leak would pile up.
    pub gpu_buffers: u64,
    pub gpu_bind_groups: u64,
}

/// A `/proc/self/status` field in kB, as bytes.
fn status_field(status: &str, key: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kb: u64 = line[key.len()..]
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}

/// The process's resident and peak resident memory (None off Linux).
pub fn process_memory() -> (Option<u64>, Option<u64>) {
    match std::fs::read_to_string("/proc/self/status") {
        Ok(s) => (status_field(&s, "VmRSS:"), status_field(&s, "VmHWM:")),
        Err(_) => (None, None),
    }
}

/// Where the resident memory is, for finding what grows: anonymous and shared-memory pages
/// (`/proc/self/status` RssAnon, RssShmem) and the bytes malloc has handed out and not had
/// back (glibc's `mallinfo2`: in use in the arenas plus mmapped blocks; None off glibc).
pub fn breakdown() -> (Option<u64>, Option<u64>, Option<u64>) {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    (
        status_field(&s, "RssAnon:"),
        status_field(&s, "RssShmem:"),
        heap_in_use(),
    )
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn heap_in_use() -> Option<u64> {
    /// glibc's `struct mallinfo2` (all size_t).
    #[repr(C)]
    struct MallInfo2 {
        arena: usize,
        ordblks: usize,
        smblks: usize,
        hblks: usize,
        hblkhd: usize,
        usmblks: usize,
        fsmblks: usize,
        uordblks: usize,
        fordblks: usize,
        keepcost: usize,
    }
    extern "C" {
        fn mallinfo2() -> MallInfo2;
    }
    // The crate denies unsafe code; this one FFI call is the heap figure the leak test reads.
    // SAFETY: mallinfo2 takes no arguments and returns a plain struct by value (glibc >= 2.33).
    #[allow(unsafe_code)]
    let m = unsafe { mallinfo2() };
    Some((m.uordblks + m.hblkhd) as u64)
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn heap_in_use() -> Option<u64> {
    None
}

/// The process's memory and `device`'s buffer memory now.
pub fn sample(device: &wgpu::Device) -> MemorySample {
    let (resident, peak_resident) = process_memory();
    let hal = device.get_internal_counters().hal;
    MemorySample {
        resident,
        peak_resident,
        gpu_buffer_bytes: hal.buffer_memory.read().max(0) as u64,
        gpu_buffers: hal.buffers.read().max(0) as u64,
        gpu_bind_groups: hal.bind_groups.read().max(0) as u64,
    }
}

/// The process's memory now, with no device to count.
pub fn sample_process() -> MemorySample {
    let (resident, peak_resident) = process_memory();
    MemorySample {
        resident,
        peak_resident,
        ..Default::default()
    }
}

/// Bytes as MiB with one decimal, "-" when unknown.
pub fn mib(bytes: Option<u64>) -> String {
    bytes.map_or("-".into(), |b| {
        format!("{:.1}", b as f64 / (1024.0 * 1024.0))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_fields_parse_as_bytes() {
        let s = "Name:\ttopogs\nVmHWM:\t  204800 kB\nVmRSS:\t  102400 kB\n";
        assert_eq!(status_field(s, "VmRSS:"), Some(100 * 1024 * 1024));
        assert_eq!(status_field(s, "VmHWM:"), Some(200 * 1024 * 1024));
        assert_eq!(status_field(s, "VmSwap:"), None);
    }
}
