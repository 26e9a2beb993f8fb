//! The pendulum's ADTMPC node (`f32`, SMID window 32, 8 plan segments) served over UART0:
//! the whole image (`docs/your-own-system.md`, step 7).
#![no_std]
#![no_main]

use dtmpc_firmware::firmware_core::node::{Endpoint, Node};
use dtmpc_firmware::firmware_core::protocol::MAX_FRAME;
use pendulum::Pendulum;

dtmpc_firmware::node_image!(
    Endpoint<f32, Pendulum, 1, 2, 32, 8, MAX_FRAME>,
    pendulum::node_config::<f32>(dtmpc_firmware::noise_bound()).and_then(|cfg| Node::new(cfg, Pendulum))
);
