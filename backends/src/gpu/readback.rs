//! Readback: copying the outputs to mappable buffers, mapping them, and the loop-fuel check on the result.

use super::{ms, Gpu, GpuError, GpuRunOptions};
use crate::inputs::{BufferData, Inputs};
use crate::layout::{BindingKind, BindingLayout};
use lalo_ir::Kernel;
use std::time::{Duration, Instant};

impl Gpu {
    /// Copies the output buffers to mappable ones and reads them: one buffer per output, one element per
    /// invocation, and the host milliseconds it took.
    pub(super) fn read_outputs(
        &self,
        k: &Kernel,
        layout: &BindingLayout,
        buffers: &[wgpu::Buffer],
        inputs: &Inputs,
        o: &GpuRunOptions,
    ) -> Result<(Vec<BufferData>, f64), GpuError> {
        let dev = &self.device;
        let readback_start = Instant::now();
        let mut outputs = Vec::with_capacity(k.outputs.len());
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("lalo readback"),
        });
        let mut staging = Vec::new();
        for (b, buf) in layout.bindings.iter().skip(1).zip(buffers) {
            if let BindingKind::Output(_) = b.kind {
                let s = dev.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("readback"),
                    size: buf.size(),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_buffer_to_buffer(buf, 0, &s, 0, buf.size());
                staging.push((b.elem, s));
            }
        }
        let index = self.queue.submit([enc.finish()]);
        self.wait(k, index, o.timeout, "readback")?;
        let n = inputs.invocations() as usize;
        for (elem, s) in &staging {
            let bytes = self.read_buffer(k, s, o.timeout)?;
            let mut data =
                BufferData::from_le_bytes(*elem, &bytes[..n * 4]).map_err(|e| GpuError::Run {
                    kernel: k.name.clone(),
                    message: e.to_string(),
                })?;
            data.words.truncate(n);
            outputs.push(data);
        }
        let readback_ms = ms(readback_start.elapsed());
        Ok((outputs, readback_ms))
    }

    /// Maps a `MAP_READ` buffer whose copies have completed and returns its bytes.
    pub(super) fn read_buffer(
        &self,
        k: &Kernel,
        buf: &wgpu::Buffer,
        timeout: Duration,
    ) -> Result<Vec<u8>, GpuError> {
        let (tx, rx) = std::sync::mpsc::channel();
        buf.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        let r = self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(timeout),
        });
        self.check_no_loss(k)?;
        let failed = |message: String| GpuError::Run {
            kernel: k.name.clone(),
            message,
        };
        if let Err(wgpu::PollError::Timeout) = r {
            return Err(GpuError::Timeout {
                kernel: k.name.clone(),
                seconds: timeout.as_secs_f64(),
                what: "readback",
            });
        }
        match rx.recv_timeout(timeout) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(failed(format!("mapping a buffer failed: {e}"))),
            Err(_) => return Err(failed("mapping a buffer never completed".into())),
        }
        let bytes = buf
            .get_mapped_range(..)
            .map_err(|e| failed(format!("reading a mapped buffer failed: {e}")))?
            .to_vec();
        buf.unmap();
        Ok(bytes)
    }
}
