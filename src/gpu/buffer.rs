//! Buffers that grow and are never shrunk or re-created per call, and a blocking read-back.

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
