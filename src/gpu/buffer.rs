//! Buffers that grow and are never shrunk or re-created per call, and blocking read-backs:
//! `read_buffer` (a staging buffer per call, for one-off reads) and `ReadBack` (one staging
//! buffer kept for a caller that reads every step).

use super::{GpuContext, GpuError};

/// A storage buffer that is re-allocated only when a call needs more than it holds, so steady
/// state training allocates nothing. Contents are not preserved across growth.
#[derive(Debug)]
pub struct GrowBuffer {
    pub buffer: wgpu::Buffer,
    label: &'static str,
    usage: wgpu::BufferUsages,
}

impl GrowBuffer {
    pub fn new(device: &wgpu::Device, label: &'static str, usage: wgpu::BufferUsages) -> Self {
        // 256 bytes: never zero-sized (not allowed as a binding) and aligned for offsets.
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: 256,
            usage,
            mapped_at_creation: false,
        });
        GrowBuffer {
            buffer,
            label,
            usage,
        }
    }

    /// A storage buffer usable as copy source and destination.
    pub fn storage(device: &wgpu::Device, label: &'static str) -> Self {
        Self::new(
            device,
            label,
            wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_DST
                | wgpu::BufferUsages::COPY_SRC,
        )
    }

    /// Makes room for `bytes`; grows by 1.5x at least so a slowly growing scene re-allocates
    /// rarely. Returns whether the buffer was replaced.
    pub fn ensure(&mut self, device: &wgpu::Device, bytes: u64) -> bool {
        let bytes = bytes.max(4).next_multiple_of(256);
        if bytes <= self.buffer.size() {
            return false;
        }
        let size = bytes.max(self.buffer.size() * 3 / 2).next_multiple_of(256);
        self.buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(self.label),
            size,
            usage: self.usage,
            mapped_at_creation: false,
        });
        true
    }
}

/// Copies `bytes` bytes from the start of `src` to the CPU (blocking). For tests, the CLI and
/// the one count per frame the rasterizer needs; never in an inner loop.
pub fn read_buffer(
    ctx: &GpuContext,
    src: &wgpu::Buffer,
    offset: u64,
    bytes: u64,
) -> Result<Vec<u8>, GpuError> {
    let size = bytes.max(4).next_multiple_of(4);
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read-back"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("read-back"),
        });
    enc.copy_buffer_to_buffer(src, offset, &staging, 0, size);
    ctx.queue.submit([enc.finish()]);
    let slice = staging.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.wait()?;
    rx.recv()
        .map_err(|e| GpuError::Map(e.to_string()))?
        .map_err(|e| GpuError::Map(e.to_string()))?;
    let data = slice
        .get_mapped_range()
        .map_err(|e| GpuError::Map(e.to_string()))?
        .to_vec();
    staging.unmap();
    Ok(data[..bytes as usize].to_vec())
}

/// A staging buffer kept between reads, for what is read back every training step (gradients,
/// the image, loss sums). A new MAP_READ buffer per read made a step allocate and free
/// megabytes of host-visible memory; on lavapipe that memory is the process heap, where
/// blocks of changing size were not handed back and the resident size grew every step.
#[derive(Debug)]
pub struct ReadBack {
    label: &'static str,
    staging: Option<wgpu::Buffer>,
}

impl ReadBack {
    pub fn new(label: &'static str) -> Self {
        ReadBack {
            label,
            staging: None,
        }
    }

    /// Bytes the staging buffer holds now (0 before the first read).
    pub fn capacity(&self) -> u64 {
        self.staging.as_ref().map_or(0, |b| b.size())
    }

    /// Copies each (buffer, offset, bytes) range to the CPU in one submission and one wait.
    pub fn read_many(
        &mut self,
        ctx: &GpuContext,
        ranges: &[(&wgpu::Buffer, u64, u64)],
    ) -> Result<Vec<Vec<u8>>, GpuError> {
        let sizes: Vec<u64> = ranges
            .iter()
            .map(|r| r.2.max(4).next_multiple_of(8))
            .collect();
        let total: u64 = sizes.iter().sum::<u64>().max(8);
        if self.capacity() < total {
            // Grown by half again so that a slowly growing scene re-allocates rarely.
            let size = total.max(self.capacity() * 3 / 2).next_multiple_of(256);
            self.staging = Some(ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        let staging = self.staging.as_ref().expect("allocated above");
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some(self.label),
            });
        let mut at = 0;
        for (r, &size) in ranges.iter().zip(&sizes) {
            // Copies need a multiple of 4; the tail past `bytes` is dropped below.
            let copy = r.2.max(4).next_multiple_of(4).min(r.0.size() - r.1);
            enc.copy_buffer_to_buffer(r.0, r.1, staging, at, copy);
            at += size;
        }
        ctx.queue.submit([enc.finish()]);
        let slice = staging.slice(..total);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        ctx.wait()?;
        rx.recv()
            .map_err(|e| GpuError::Map(e.to_string()))?
            .map_err(|e| GpuError::Map(e.to_string()))?;
        let out = {
            let data = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Map(e.to_string()))?;
            let mut at = 0usize;
            ranges
                .iter()
                .zip(&sizes)
                .map(|(r, &size)| {
                    let v = data[at..at + r.2 as usize].to_vec();
                    at += size as usize;
                    v
                })
                .collect()
        };
        staging.unmap();
        Ok(out)
    }

    /// One range, as `read_buffer` but into the kept staging buffer.
    pub fn read(
        &mut self,
        ctx: &GpuContext,
        src: &wgpu::Buffer,
        offset: u64,
        bytes: u64,
    ) -> Result<Vec<u8>, GpuError> {
        Ok(self
            .read_many(ctx, &[(src, offset, bytes)])?
            .pop()
            .expect("one range"))
    }
}
