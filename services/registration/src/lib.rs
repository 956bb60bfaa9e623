//! Registration: digitizer joints → the flange target that keeps the captured
//! tool-in-implant relation (docs/frames.md).
//!
//! - [`registration`]: the mathematics, pure functions;
//! - [`calibration`]: which calibration files the cell computes with, as reported;
//! - [`calibration_pose`]: the slow, vetted calibration target of `dynreg calibrate base`;
//! - [`stage`]: the stage's state machine without ports (samples in, targets out, requests);
//! - [`process`]: the process around it: the configuration, the ports, the loop;
//! - [`store`]: the captured registration saved atomically and reloaded;
//! - [`reply`]: the typed answers to operator requests;
//! - [`gate_watch`]: the gate's state as registration hears it (no `register` while tracking);
//! - [`plan_move`]: a move along the plan (`dynreg step`), fed at `[plan] feed_mm_s`;
//! - [`plan_update`]: a new plan placement from 3D Slicer (dynreg-igtl), refused while tracking;
//! - [`proposal`]: plans from the network are proposals an operator accepts (`dynreg plan`);
//! - [`predict`], [`loop_delay`], [`compensation`]: the jaw filtered and predicted ahead by
//!   the loop's measured delay, bounded (docs/tracking.md); [`fade`]: the prediction backs
//!   off by itself where it does not beat not predicting.
#![deny(missing_docs)]

pub mod calibration;
pub mod calibration_pose;
pub mod capture;
pub mod compensation;
pub mod fade;
pub mod gate_watch;
pub mod loop_delay;
pub mod plan_move;
pub mod plan_update;
pub mod predict;
pub mod process;
pub mod proposal;
pub mod registration;
pub mod reply;
pub mod stage;
pub mod store;
