//! Figures (SVG, plotters): [`plan_top_view`] draws a planar collision plan — obstacles,
//! the reference coloured by a per-knot quantity (bandwidth or speed), and the tube's
//! cross-section `‖HΩ‖` at every knot — as in the thesis's Figs. 4-1, 4-3, 4-4, 6-2.

use host_planner::plan::Plan;
use host_planner::scenario::Obstacle;
use plotters::prelude::*;
use std::path::Path;

/// What colours the reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Colouring {
    /// Mean planar bandwidth `(α_x + α_y)/2`.
    Bandwidth,
    /// Planar speed `‖(ẋ*, ẏ*)‖`.
    Speed,
}

fn circle(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..=72)
        .map(|k| {
            let a = k as f64 / 72.0 * std::f64::consts::TAU;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

/// Blue (low) to red (high).
fn colour(v: f64, lo: f64, hi: f64) -> RGBColor {
    let s = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    RGBColor((255.0 * s) as u8, 60, (255.0 * (1.0 - s)) as u8)
}

/// Writes the top view of a planar plan to `path` (SVG); `title` is the caption.
pub fn plan_top_view(
    plan: &Plan,
    obstacles: &[Obstacle],
    colouring: Colouring,
    title: &str,
    path: &Path,
) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    if plan.outputs.len() < 2 {
        return Err("a top view needs x and y".into());
    }
    let (xs, ys) = (&plan.outputs[0].y, &plan.outputs[1].y);
    let value: Vec<f64> = (0..plan.t.len())
        .map(|k| match colouring {
            Colouring::Bandwidth => 0.5 * (plan.outputs[0].alpha[k] + plan.outputs[1].alpha[k]),
            Colouring::Speed => plan.outputs[0].ydot[k].hypot(plan.outputs[1].ydot[k]),
        })
        .collect();
    let (lo, hi) = value
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    let y_max = ys.iter().copied().fold(0.0, f64::max) + 1.0;
    let x_half = 0.5 * (y_max + 1.0) * 460.0 / 820.0;
    let root = SVGBackend::new(path, (520, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let label = match colouring {
        Colouring::Bandwidth => "bandwidth",
        Colouring::Speed => "speed (m/s)",
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{title} — colour: {label} {lo:.2} (blue) … {hi:.2} (red)"),
            ("sans-serif", 14),
        )
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        // Equal scales on both axes (the drawing area is about 460 × 820 px), so tube
        // cross-sections and obstacles stay round.
        .build_cartesian_2d(-x_half..x_half, -1.0f64..y_max)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(|x| e(&x))?;
    for o in obstacles {
        chart
            .draw_series(std::iter::once(Polygon::new(
                circle(o.center[0], o.center[1], o.radius),
                RGBColor(160, 160, 160).filled(),
            )))
            .map_err(|x| e(&x))?;
    }
    for k in 0..plan.t.len() {
        let om = plan.outputs[0].omega[k].hypot(plan.outputs[1].omega[k]);
        chart
            .draw_series(LineSeries::new(
                circle(xs[k], ys[k], om),
                colour(value[k], lo, hi).stroke_width(1),
            ))
            .map_err(|x| e(&x))?;
    }
    for k in 1..plan.t.len() {
        chart
            .draw_series(LineSeries::new(
                [(xs[k - 1], ys[k - 1]), (xs[k], ys[k])],
                colour(0.5 * (value[k - 1] + value[k]), lo, hi).stroke_width(3),
            ))
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))
}
