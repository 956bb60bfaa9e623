//! `dynreg-igtl`: an OpenIGTLink server for 3D Slicer (its OpenIGTLinkIF module) and any
//! other OpenIGTLink client, off the hot path. It streams the implant target, the commanded
//! and the actual drill tip (TRANSFORM, robot base, mm) and the gate's state (STATUS), and
//! takes a plan placement from a client as a plan-update request to registration.
//! docs/slicer.md says how to connect and what to expect.
//!
//! - [`crc`]: OpenIGTLink's CRC-64 (ECMA-182);
//! - [`wire`]: the header, TRANSFORM and STATUS, encoder and decoder with typed errors;
//! - [`frame`]: an outgoing message in header version 1 and 2 (a client gets version 1
//!   until it sends version 2 itself);
//! - [`poses`]: dynreg's poses as OpenIGTLink matrices;
//! - [`status`]: the gate's state as a STATUS;
//! - [`task`]: the server's logic, a pure task (`new(config)`, `process(input, output)`);
//! - [`clients`]: the non-blocking TCP side with bounded per-client queues;
//! - [`process`]: the process: the pipeline's topics and the clients through the task.
//!
//! Safety: nothing a client sends reaches the pipeline except a plan TRANSFORM, forwarded to
//! registration's control service, which refuses it while the gate tracks and gives a plan
//! change a new registration id, so an armed gate holds until an operator arms it.
#![deny(missing_docs)]

pub mod clients;
pub mod crc;
pub mod frame;
pub mod poses;
pub mod process;
pub mod status;
pub mod task;
pub mod wire;
