//! # dtmpc-firmware — the controller node on a Cortex-M4F (QEMU `mps2-an386`)
//!
//! - [`Uart`]: the board's CMSDK APB UART (UART0 at `0x4000_4000`).
//! - [`serve`]: the processor-in-the-loop loop. Per control period the harness sends one
//!   *exchange* on UART0: `host_len:u16-LE host_bytes bus_len:u16-LE bus_bytes` — the
//!   bytes the host link and the sensor bus would carry (frames of `docs/wire-format.md`).
//!   The node takes the host bytes, then the bus bytes, then does the period's background
//!   work (identification), exactly as the harness's in-process link does, and answers each
//!   frame it sends with a channel tag (`0x01` host link, `0x02` bus) followed by the frame,
//!   then a timing record `0x04 work:u32 command:u32 identify:u32 flags:u8` (all LE, SysTick
//!   ticks of the core clock: `work` all processing of the exchange, UART waits excluded;
//!   `command` from the last byte of a bus Measurement frame to its Command frame encoded;
//!   `identify` the background work; `flags` bit 0 an SMID update completed, bit 1 one is
//!   still running), then `0xFF` (end of exchange). On hardware the two channels would be
//!   two peripherals; the envelope only multiplexes them onto QEMU's one socket
//!   deterministically, so a run is lock-step in the plant's time.
//! - `0xFFFF` as the host length queries the stack high-water mark (painted at boot):
//!   answered `0x03 stack:u32-LE 0xFF`.
//! - The panic handler executes `udf` (a fault). No panic is reachable: the release ELF
//!   contains no `core::panicking` code (checked by `harness measure-firmware`).
//!
//! - [`node_image!`]: a whole node image in one line, for the shipped nodes and a user's own
//!   model (`docs/your-own-system.md`, step 7).
//!
//! The accelerometer noise bound `N` is compiled in from the environment variable
//! `DTMPC_NOISE` (default 0; the harness sets it when it builds the image).
#![no_std]

// For [`node_image!`]: a user's image needs no version matching with these.
#[doc(hidden)]
pub use cortex_m;
pub use cortex_m_rt;
pub use firmware_core;

use core::panic::PanicInfo;
use firmware_core::model::Model;
use firmware_core::node::{Channel, Endpoint};
use firmware_core::Real;

/// A CMSDK APB UART.
pub struct Uart {
    base: usize,
}

/// UART0 of the mps2-an386.
pub const UART0: usize = 0x4000_4000;

impl Uart {
    /// The UART at `base`, enabled (TX and RX, baud divider 16).
    ///
    /// # Safety
    /// `base` must be a CMSDK APB UART's register block, used by nothing else.
    pub unsafe fn new(base: usize) -> Self {
        let u = Self { base };
        u.reg(0x10).write_volatile(16);
        u.reg(0x08).write_volatile(0b11);
        u
    }
    fn reg(&self, offset: usize) -> *mut u32 {
        (self.base + offset) as *mut u32
    }
    /// Blocks for one received byte.
    pub fn read(&self) -> u8 {
        // SAFETY: the register block is ours (constructor contract).
        unsafe {
            while self.reg(0x04).read_volatile() & 0b10 == 0 {}
            self.reg(0x00).read_volatile() as u8
        }
    }
    /// Blocks until the byte is in the transmit buffer.
    pub fn write(&self, b: u8) {
        // SAFETY: as above.
        unsafe {
            while self.reg(0x04).read_volatile() & 0b01 != 0 {}
            self.reg(0x00).write_volatile(u32::from(b));
        }
    }
    fn read_u16(&self) -> u16 {
        let lo = self.read();
        u16::from_le_bytes([lo, self.read()])
    }
}

/// The compiled-in accelerometer noise bound (`DTMPC_NOISE`, default 0).
pub fn noise_bound() -> f64 {
    option_env!("DTMPC_NOISE")
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|n| n.is_finite() && *n >= 0.0)
        .unwrap_or(0.0)
}

const PAINT: u32 = 0xA5A5_5A5A;
const RAM_START: u32 = 0x2000_0000;

extern "C" {
    static _stack_start: u32;
    static __sdata: u32;
    static __ebss: u32;
}

/// With flip-link (this crate's linker, `.cargo/config.toml`) the stack sits below
/// `.data`/`.bss` and grows down towards the start of RAM, where an overflow faults.
/// `harness` refuses an image linked otherwise.
pub fn flip_link_layout() -> bool {
    core::ptr::addr_of!(__sdata) as u32 >= stack_top()
}

/// The lowest address the stack may reach: the start of RAM with flip-link, the end of
/// `.bss` with the default layout (so painting never overwrites the statics either way).
fn stack_bottom() -> u32 {
    if flip_link_layout() {
        RAM_START
    } else {
        core::ptr::addr_of!(__ebss) as u32
    }
}

/// Fills the stack region below the caller's frame with a pattern, for
/// [`stack_high_water`].
pub fn paint_stack() {
    let sp = cortex_m::register::msp::read();
    let mut p = stack_bottom();
    while p + 64 < sp {
        // SAFETY: below the live stack, inside RAM, not used by anything else.
        unsafe { (p as *mut u32).write_volatile(PAINT) };
        p += 4;
    }
}

/// The lowest stack address written since the last [`paint_stack`].
pub fn lowest_touched() -> u32 {
    let sp = cortex_m::register::msp::read();
    let mut low = stack_bottom();
    // SAFETY: reading RAM below the live stack.
    while low < sp && unsafe { (low as *const u32).read_volatile() } == PAINT {
        low += 4;
    }
    low
}

/// The top of the stack (`_stack_start`).
pub fn stack_top() -> u32 {
    core::ptr::addr_of!(_stack_start) as u32
}

/// Bytes of stack ever used below the top of the stack since [`paint_stack`].
pub fn stack_high_water() -> u32 {
    stack_top() - lowest_touched()
}

/// Bytes of stack `f` uses below the caller's frame (paint, run, scan).
#[inline(never)]
pub fn stack_of(f: impl FnOnce()) -> u32 {
    let sp = cortex_m::register::msp::read();
    paint_stack();
    f();
    sp.saturating_sub(lowest_touched())
}

/// SysTick's current value (counts down; 24 bits).
fn ticks() -> u32 {
    cortex_m::peripheral::SYST::get_current()
}

/// Ticks from `since` to now (SysTick counts down and wraps at 2²⁴).
fn elapsed(since: u32) -> u32 {
    since.wrapping_sub(ticks()) & 0x00FF_FFFF
}

/// Starts SysTick from the core clock, free running (no interrupt): the node's own clock for
/// the timing record of every exchange (cycles on hardware, instructions / 40 under QEMU with
/// `-icount shift=0`).
pub fn start_cycle_counter(syst: &mut cortex_m::peripheral::SYST) {
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();
}

/// Serves exchanges forever (module docs). An exchange whose host length is `0xFFFF`
/// is a query instead: the node answers `0x03`, its stack high-water mark as `u32-LE`, and
/// `0xFF`. Every other exchange ends with the timing record `0x04`, then `0xFF` (module docs).
pub fn serve<
    T: Real,
    Mo: Model<T, M, P>,
    const M: usize,
    const P: usize,
    const W: usize,
    const S: usize,
    const N: usize,
>(
    endpoint: &mut Endpoint<T, Mo, M, P, W, S, N>,
    uart: &Uart,
) -> ! {
    let send = |out: Channel, bytes: &[u8]| {
        uart.write(match out {
            Channel::Host => 0x01,
            Channel::Bus => 0x02,
        });
        for &x in bytes {
            uart.write(x);
        }
    };
    loop {
        let host = uart.read_u16();
        if host == 0xFFFF {
            uart.write(0x03);
            for b in stack_high_water().to_le_bytes() {
                uart.write(b);
            }
            uart.write(0xFF);
            continue;
        }
        let (mut work, mut command) = (0u32, 0u32);
        for (ch, n) in [(Channel::Host, Some(host)), (Channel::Bus, None)] {
            let n = n.unwrap_or_else(|| uart.read_u16());
            for _ in 0..n {
                let b = uart.read();
                let start = ticks();
                endpoint.receive(
                    ch,
                    &[b],
                    |_| {},
                    |out, bytes| {
                        if out == Channel::Bus {
                            command = command.max(elapsed(start));
                        }
                        send(out, bytes);
                    },
                );
                work = work.saturating_add(elapsed(start));
            }
        }
        let start = ticks();
        let report = endpoint.idle(send);
        let identify = elapsed(start);
        work = work.saturating_add(identify);
        let busy = endpoint.node().identifier().smid().busy();
        uart.write(0x04);
        for v in [work, command, identify] {
            for b in v.to_le_bytes() {
                uart.write(b);
            }
        }
        uart.write(u8::from(report.is_some()) | (u8::from(busy) << 1));
        uart.write(0xFF);
    }
}

/// Defines a node image's entry point (`#![no_std]`, `#![no_main]` binary): paints the
/// stack, starts the cycle counter, builds the node with `$node` (an expression of type
/// `Result<Node<…>, E>`), keeps its endpoint of type `$endpoint` (an
/// `Endpoint<T, Model, M, P, W, S, N>`) in a static, so its size counts as static RAM, not
/// stack, and [`serve`]s it on UART0. A node that cannot be built (a bad configuration)
/// faults at boot (`udf`): the harness sees an image that never answers.
///
/// ```ignore
/// #![no_std]
/// #![no_main]
/// use dtmpc_firmware::firmware_core::{node::{Endpoint, Node}, protocol::MAX_FRAME};
/// dtmpc_firmware::node_image!(
///     Endpoint<f32, my_model::Pendulum, 1, 2, 32, 8, MAX_FRAME>,
///     my_model::node_config::<f32>(dtmpc_firmware::noise_bound())
///         .and_then(|cfg| Node::new(cfg, my_model::Pendulum))
/// );
/// ```
///
/// The image must be linked with flip-link (see [`flip_link_layout`]): copy
/// `firmware/.cargo/config.toml`.
#[macro_export]
macro_rules! node_image {
    ($endpoint:ty, $node:expr) => {
        #[$crate::cortex_m_rt::entry]
        fn main() -> ! {
            $crate::paint_stack();
            if let Some(mut cp) = $crate::cortex_m::Peripherals::take() {
                $crate::start_cycle_counter(&mut cp.SYST);
            }
            // SAFETY: UART0 is used by nothing else in a node image.
            let uart = unsafe { $crate::Uart::new($crate::UART0) };
            let endpoint = ($node).ok().and_then(|node| {
                $crate::cortex_m::singleton!(: $endpoint = $crate::firmware_core::node::Endpoint::new(node))
            });
            match endpoint {
                Some(ep) => $crate::serve(ep, &uart),
                None => $crate::cortex_m::asm::udf(),
            }
        }
    };
}

#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    cortex_m::asm::udf()
}
