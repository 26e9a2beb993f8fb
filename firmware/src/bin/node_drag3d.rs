//! The ADTMPC collision node (drag model, `f32`, SMID window 32, 8 plan segments) served
//! over UART0 (see the crate docs).
#![no_std]
#![no_main]

use firmware_core::models::Drag3d;
use firmware_core::node::{Endpoint, Node};
use firmware_core::protocol::MAX_FRAME;

dtmpc_firmware::node_image!(
    Endpoint<f32, Drag3d<f32>, 3, 1, 32, 8, MAX_FRAME>,
    firmware_core::presets::drag3d_adtmpc::<f32>(dtmpc_firmware::noise_bound())
        .and_then(|cfg| Node::new(cfg, firmware_core::presets::drag3d_model()))
);
