//! `lalo view`: the traversal kernel rendered live into a window.
//!
//! Every frame the kernel (kept on the device by [`lalo_backends::gpu::ResidentKernel`]) writes its pixels
//! into its `rgba` storage buffer, and a render pass draws that buffer onto the window's surface texture
//! ([`present`]): the image never crosses to the host. The host writes the camera (the kernel's uniform
//! block) and reads back 20 bytes (two GPU timestamps and the overflow count), both counted where the buffers
//! are written and mapped, and recorded in the report.
//!
//! Keys switch the lowering, backend, builder, traversal and stack size without restarting (the kernel is
//! recompiled and uploaded again, the compile time shown); the mouse and keys move the camera ([`orbit`]).
//! `--shade` and the `v` key draw the frame as a heatmap of a counter or the mismatch overlay instead
//! ([`shade`]), composed on the host as `lalo render --shade` composes it. `--frames K` renders K frames and exits; `--keys` scripts key presses, one per frame, so tests can switch
//! the lowering mid-run. Screenshots are read back from the presented surface texture, not the kernel's
//! buffer.

mod app;
pub mod orbit;
pub mod present;
pub mod rays;
mod report;
pub mod shade;

pub use app::{run, Key, ViewOptions, KEYS_HELP};
pub use report::{FrameRecord, ViewReport};
