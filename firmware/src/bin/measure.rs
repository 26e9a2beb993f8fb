//! On-target measurements under QEMU with `-icount shift=0` (one instruction per ns of
//! virtual time): SysTick runs from the 25 MHz system clock, so one tick is 40
//! instructions. Each kernel is run `REPS` times between two SysTick reads and the count is
//! divided by `REPS`; the count includes the loop overhead (a few instructions). Peak stack
//! is measured by painting: the stack region (below `.data`/`.bss` with flip-link) is filled
//! with a pattern before the kernels run, and the lowest overwritten word is found after.
//! Results are printed over semihosting as `key=value` lines; then QEMU exits.
#![no_std]
#![no_main]

use core::hint::black_box;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use dtmpc_firmware as _; // the panic handler
use firmware_core::boundary_layer::BoundaryLayerController;
use firmware_core::models::WingRock;
use firmware_core::node::{Node, Outbox};
use firmware_core::plan_buffer::{PlanBuffer, Segment};
use firmware_core::protocol::*;
use firmware_core::workloads::{
    drag_control, drag_model, drag_window, wing_rock_control, wing_rock_window,
};

/// Instructions per SysTick tick under `-icount shift=0` on the mps2-an386 (25 MHz).
const INSTRUCTIONS_PER_TICK: u32 = 40;
const PAINT: u32 = 0xA5A5_5A5A;

extern "C" {
    static _stack_start: u32;
}

fn ticks() -> u32 {
    cortex_m::peripheral::SYST::get_current()
}

/// Instructions per run of `f`, averaged over `reps` runs.
fn count(reps: u32, mut f: impl FnMut()) -> u32 {
    let a = ticks();
    for _ in 0..reps {
        f();
    }
    let b = ticks();
    (a.wrapping_sub(b) & 0x00FF_FFFF) * INSTRUCTIONS_PER_TICK / reps
}

/// Peak stack (bytes below the caller's frame) used by `f`: paint, run, scan.
#[inline(never)]
fn stack_of(f: impl FnOnce()) -> u32 {
    let sp = cortex_m::register::msp::read();
    let bottom = 0x2000_0000u32;
    let mut p = bottom;
    while p + 64 < sp {
        // SAFETY: below the live stack, inside RAM.
        unsafe { (p as *mut u32).write_volatile(PAINT) };
        p += 4;
    }
    f();
    let mut low = bottom;
    // SAFETY: reading the painted region.
    while low < sp && unsafe { (low as *const u32).read_volatile() } == PAINT {
        low += 4;
    }
    sp - low
}

fn segment(index: u16) -> PlanSegment {
    PlanSegment {
        plan: 1,
        index,
        last: false,
        t0_us: 3_500_000 * u32::from(index),
        dt_us: 500_000,
        knots: (0..KNOTS_PER_SEGMENT)
            .map(|k| {
                let t = 0.5 * (7 * index as usize + k) as f32;
                Knot {
                    y: values([0.0, t, 1.0]),
                    ydot: values([0.0, 1.0, 0.0]),
                    alpha: values([2.0, 2.0, 2.0]),
                }
            })
            .collect(),
    }
}

#[inline(never)]
fn measure() -> Option<()> {
    // Controller steps.
    let wr = wing_rock_control::<f32>().ok()?;
    let ctrl = BoundaryLayerController::new(wr.gains);
    let n = count(100, || {
        let _ = black_box(ctrl.command(
            &WingRock,
            black_box(&wr.unc),
            black_box(&wr.x),
            &wr.r,
            &wr.phi,
            &wr.alpha,
        ));
    });
    hprintln!("control_step_wing_rock={}", n);
    let dr = drag_control::<f32>().ok()?;
    let model = drag_model::<f32>();
    let ctrl = BoundaryLayerController::new(dr.gains);
    let n = count(100, || {
        let _ = black_box(ctrl.command(
            &model,
            black_box(&dr.unc),
            black_box(&dr.x),
            &dr.r,
            &dr.phi,
            &dr.alpha,
        ));
    });
    hprintln!("control_step_drag3d={}", n);
    let n = count(100, || {
        black_box(libm::sqrtf(black_box(2.7)));
    });
    hprintln!("libm_sqrtf={}", n);
    // SMID updates from full windows (each run on a fresh copy; the copy is counted too
    // and measured separately).
    let w = wing_rock_window::<f32>().ok()?;
    let copy = count(4, || {
        black_box(w.clone());
    });
    let n = count(4, || {
        let _ = black_box(w.clone().update());
    });
    hprintln!("smid_update_wing_rock_p4_w32={}", n.saturating_sub(copy));
    let rep = w.clone().update();
    hprintln!("smid_lp_iterations_wing_rock={}", rep.lp_iterations);
    hprintln!("smid_useful_slabs_wing_rock={}", rep.useful_slabs);
    let mut wc = w.clone();
    hprintln!(
        "stack_smid_update_wing_rock={}",
        stack_of(|| {
            let _ = black_box(wc.update());
        })
    );
    let w = drag_window::<f32>().ok()?;
    let copy = count(4, || {
        black_box(w.clone());
    });
    let n = count(4, || {
        let _ = black_box(w.clone().update());
    });
    hprintln!("smid_update_drag_p1_w32={}", n.saturating_sub(copy));
    // Frames.
    let meas = Message::Measurement(Measurement {
        t_us: 123_456,
        y: values([0.1, 5.0, 1.0]),
        ydot: values([0.0, 1.2, -0.1]),
        accel: values([0.3, -9.8, 0.0]),
    });
    for (name, msg) in [
        ("measurement", meas),
        ("plan_segment", Message::PlanSegment(segment(2))),
    ] {
        let mut buf = [0u8; MAX_FRAME];
        let enc = count(20, || {
            let _ = black_box(encode_frame(7, black_box(&msg), &mut buf));
        });
        let len = encode_frame(7, &msg, &mut buf).ok()?;
        let frame = buf.get(..len)?;
        let mut rx = FrameReceiver::<MAX_FRAME>::new();
        let dec = count(20, || {
            rx.feed(black_box(frame), |r| {
                let _ = black_box(r);
            });
        });
        hprintln!("frame_encode_{}={}", name, enc);
        hprintln!("frame_decode_{}={}", name, dec);
    }
    // Plan-segment sample: reference, α and the sound step bounds over one period.
    let limits = firmware_core::presets::drag3d_adtmpc::<f32>(0.0)
        .ok()?
        .limits;
    let mut plans = PlanBuffer::<f32, 3, 8>::new();
    for i in 0..3 {
        plans
            .push(Segment::from_wire(&segment(i), &limits).ok()?)
            .ok()?;
    }
    let mut t = 3_000_000u32;
    let n = count(100, || {
        t += 2000;
        let _ = black_box(plans.sample(1, t));
        let _ = black_box(plans.bounds_over(1, t, t + 2000));
    });
    hprintln!("plan_sample={}", n);
    // One whole node step (measurement in, command out) on the drag node.
    let cfg = firmware_core::presets::drag3d_adtmpc::<f32>(0.0).ok()?;
    let mut node = Node::<f32, _, 3, 1, 32, 8>::new(
        firmware_core::node::NodeConfig {
            telemetry_every: 0,
            smid_sample_every: 0,
            ..cfg
        },
        drag_model(),
    )
    .ok()?;
    let mut out = Outbox::new();
    let mu = ModelUpdate {
        plan: 1,
        theta_lo: values([0.0]),
        theta_hi: values([0.5]),
        phi0: values([0.3; 3]),
        omega0: values([0.1; 3]),
    };
    node.handle(
        &Frame {
            seq: 0,
            message: Message::ModelUpdate(mu),
        },
        &mut out,
    );
    for i in 0..3 {
        node.handle(
            &Frame {
                seq: 1 + i,
                message: Message::PlanSegment(segment(i)),
            },
            &mut out,
        );
    }
    let mut k = 0u32;
    let n = count(100, || {
        k += 1;
        let t = k * 2000;
        let m = Message::Measurement(Measurement {
            t_us: t,
            y: values([0.0, t as f32 * 1e-6, 1.0]),
            ydot: values([0.0, 1.0, 0.0]),
            accel: values([0.0; 3]),
        });
        let mut out = Outbox::new();
        node.handle(&Frame { seq: 0, message: m }, &mut out);
        black_box(out);
    });
    hprintln!("node_step_drag3d={}", n);
    hprintln!(
        "stack_node_step_drag3d={}",
        stack_of(|| {
            let t = 900_000;
            let m = Message::Measurement(Measurement {
                t_us: t,
                y: values([0.0, 0.9, 1.0]),
                ydot: values([0.0, 1.0, 0.0]),
                accel: values([0.0; 3]),
            });
            let mut out = Outbox::new();
            node.handle(&Frame { seq: 0, message: m }, &mut out);
            black_box(out);
        })
    );
    Some(())
}

#[entry]
fn main() -> ! {
    // Paint the stack region [RAM start, SP − 256).
    let sp = cortex_m::register::msp::read();
    let bottom = 0x2000_0000u32;
    let mut p = bottom;
    while p + 256 < sp {
        // SAFETY: below the live stack, inside RAM, not used by anything yet.
        unsafe { (p as *mut u32).write_volatile(PAINT) };
        p += 4;
    }
    let Some(cp) = cortex_m::Peripherals::take() else {
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::wfi();
        }
    };
    let mut syst = cp.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();
    let ok = measure().is_some();
    // Peak stack: the lowest overwritten word.
    let mut low = bottom;
    // SAFETY: reading the painted region.
    while low < sp && unsafe { (low as *const u32).read_volatile() } == PAINT {
        low += 4;
    }
    // SAFETY: a linker symbol; only its address is used.
    let top = core::ptr::addr_of!(_stack_start) as u32;
    hprintln!("stack_peak={}", top - low);
    hprintln!("stack_size={}", top - bottom);
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::wfi();
    }
}
