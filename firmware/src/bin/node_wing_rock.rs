//! The ADTMPC wing-rock node (`f32`, SMID window 32, 8 plan segments) served over UART0
//! (see the crate docs).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use dtmpc_firmware::{noise_bound, paint_stack, serve, start_cycle_counter, Uart, UART0};
use firmware_core::models::WingRock;
use firmware_core::node::{Endpoint, Node};
use firmware_core::protocol::MAX_FRAME;

type Ep = Endpoint<f32, WingRock, 1, 4, 32, 8, MAX_FRAME>;

#[entry]
fn main() -> ! {
    paint_stack();
    if let Some(mut cp) = cortex_m::Peripherals::take() {
        start_cycle_counter(&mut cp.SYST);
    }
    // SAFETY: UART0 is used by nothing else.
    let uart = unsafe { Uart::new(UART0) };
    let node = firmware_core::presets::wing_rock_adtmpc::<f32>(noise_bound())
        .and_then(|cfg| Node::<f32, _, 1, 4, 32, 8>::new(cfg, WingRock));
    // The node lives in a static (.bss), so its size is part of the static RAM, not the stack.
    let endpoint = node
        .ok()
        .and_then(|node| cortex_m::singleton!(: Ep = Endpoint::new(node)));
    match endpoint {
        Some(ep) => serve(ep, &uart),
        None => cortex_m::asm::udf(),
    }
}
