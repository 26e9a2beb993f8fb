//! On-target kernel measurements under QEMU with `-icount shift=0` (one instruction per ns
//! of virtual time): SysTick runs from the 25 MHz system clock, so one tick is 40
//! instructions. (The node images time their own exchanges; `harness measure-firmware` runs
//! them through whole missions for the latency, period and identification figures.) Each kernel is run `REPS` times between two SysTick reads and the count is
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
use dtmpc_firmware::{paint_stack, stack_high_water, stack_of, stack_top};
use firmware_core::boundary_layer::BoundaryLayerController;
use firmware_core::models::WingRock;
use firmware_core::node::{Channel, Outbox};
use firmware_core::plan_buffer::{PlanBuffer, Segment};
use firmware_core::protocol::*;
use firmware_core::workloads::{
    drag_control, drag_node_on_straight_plan, drag_window, frame_workloads, straight_measurement,
    straight_segment, wing_rock_control, wing_rock_window,
};

/// Instructions per SysTick tick under `-icount shift=0` on the mps2-an386 (25 MHz).
const INSTRUCTIONS_PER_TICK: u32 = 40;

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
    let model = firmware_core::presets::drag3d_model::<f32>();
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
    for (name, msg) in frame_workloads() {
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
        let crc = count(20, || {
            black_box(crc32(black_box(&frame[..frame.len().min(30)])));
        });
        hprintln!("crc32_30_bytes={}", crc);
        let mut copy = [0u8; MAX_FRAME];
        let cp = count(20, || {
            copy[..len - 1].copy_from_slice(black_box(&frame[..len - 1]));
        });
        let dec2 = count(20, || {
            copy[..len - 1].copy_from_slice(black_box(&frame[..len - 1]));
            let _ = black_box(decode_frame(&mut copy[..len - 1]));
        });
        hprintln!("frame_decode_body_{}={}", name, dec2.saturating_sub(cp));
        let cob = count(20, || {
            copy[..len - 1].copy_from_slice(black_box(&frame[..len - 1]));
            let _ = black_box(cobs_decode_in_place(&mut copy[..len - 1]));
        });
        hprintln!("cobs_decode_{}={}", name, cob.saturating_sub(cp));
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
            .push(Segment::from_wire(&straight_segment(i), &limits).ok()?)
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
    let mut node = drag_node_on_straight_plan::<f32>(3).ok()?;
    let mut k = 0u32;
    let n = count(100, || {
        k += 1;
        let mut out = Outbox::new();
        node.handle(
            Channel::Bus,
            &Frame {
                seq: 0,
                message: straight_measurement(k * 2000),
            },
            &mut out,
        );
        black_box(&out);
        out.clear();
        node.finish_period(&mut out);
        black_box(out);
    });
    hprintln!("node_step_drag3d={}", n);
    hprintln!(
        "stack_node_step_drag3d={}",
        stack_of(|| {
            let mut out = Outbox::new();
            node.handle(
                Channel::Bus,
                &Frame {
                    seq: 0,
                    message: straight_measurement(900_000),
                },
                &mut out,
            );
            node.finish_period(&mut out);
            black_box(out);
        })
    );
    Some(())
}

#[entry]
fn main() -> ! {
    paint_stack();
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
    hprintln!("stack_peak={}", stack_high_water());
    hprintln!("stack_size={}", stack_top() - 0x2000_0000);
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::wfi();
    }
}
