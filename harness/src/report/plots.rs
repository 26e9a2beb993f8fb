//! Figures (plotters), each written as SVG and PNG from one drawing routine ([`save`]):
//!
//! - [`TopView`]: planar collision plans side by side — obstacles (known dark, not yet known
//!   light), the reference coloured by a per-knot quantity (bandwidth or speed) on one colour
//!   scale shared by the panels, the tube cross-section `‖HΩ‖` at every knot, and the flown
//!   path when there is one (thesis Figs. 4-1, 4-3, 4-4, 6-2, 6-8);
//! - [`Chart`]: stacked time-series panels with lines, shaded bands (a tube `±Ω`, a
//!   parameter box) and lines coloured by a value (bandwidth along the roll reference)
//!   (Figs. 4-2, 4-7, 4-8, 6-1, 6-3 to 6-7, 6-10, 6-11).
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`harness/assets`, Bitstream Vera
//! licence), so PNGs need no system fonts.

use crate::Error;
use host_planner::plan::Plan;
use host_planner::scenario::Obstacle;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn register_font() -> Result<(), Error> {
    static REGISTERED: std::sync::OnceLock<Result<(), Error>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
                .map_err(|_| Error::Plot("the embedded font does not parse".into()))
        })
        .clone()
}

/// A figure that can draw itself on any plotters backend.
pub trait Figure {
    /// Pixel size (width, height).
    fn size(&self) -> (u32, u32);
    /// Draws on `root` (already cleared to white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Error>;
}

fn err(e: impl std::fmt::Display) -> Error {
    Error::Plot(e.to_string())
}

/// Writes `stem.svg` and `stem.png`; returns both paths.
pub fn save(figure: &impl Figure, stem: &Path) -> Result<Vec<PathBuf>, Error> {
    register_font()?;
    if let Some(dir) = stem.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
    }
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    {
        let root = SVGBackend::new(&svg, figure.size()).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        figure.draw(&root)?;
        root.present().map_err(|e| Error::file(&svg, e))?;
    }
    {
        let root = BitMapBackend::new(&png, figure.size()).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        figure.draw(&root)?;
        root.present().map_err(|e| Error::file(&png, e))?;
    }
    Ok(vec![svg, png])
}

/// Blue (low) to red (high).
pub fn colour(v: f64, lo: f64, hi: f64) -> RGBColor {
    let s = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    RGBColor((255.0 * s) as u8, 60, (255.0 * (1.0 - s)) as u8)
}

/// A fixed palette for distinct lines.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(0, 0, 0),
];

fn circle(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..=72)
        .map(|k| {
            let a = k as f64 / 72.0 * std::f64::consts::TAU;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

fn range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        })
}

/// What colours the reference of a [`TopPanel`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Colouring {
    /// Mean planar bandwidth `(α_x + α_y)/2`.
    Bandwidth,
    /// Planar speed `‖(ẋ*, ẏ*)‖`.
    Speed,
}

impl Colouring {
    fn label(self) -> &'static str {
        match self {
            Colouring::Bandwidth => "bandwidth (1/s)",
            Colouring::Speed => "speed (m/s)",
        }
    }
}

/// One panel of a [`TopView`]: a planar plan and, optionally, the flown path.
#[derive(Clone, Debug, Default)]
pub struct TopPanel {
    /// Caption above the panel.
    pub caption: String,
    /// Reference positions at the knots.
    pub path: Vec<(f64, f64)>,
    /// Tube cross-section radius `‖(Ω_x, Ω_y)‖` at the knots.
    pub tube: Vec<f64>,
    /// The colouring quantity at the knots.
    pub value: Vec<f64>,
    /// Indices of the obstacles this plan knew (all when `None`).
    pub known: Option<Vec<usize>>,
    /// The flown (true) positions.
    pub flown: Vec<(f64, f64)>,
}

impl TopPanel {
    /// The panel of a planar plan, coloured by `colouring`.
    pub fn of_plan(plan: &Plan, colouring: Colouring, caption: impl Into<String>) -> Self {
        let (ox, oy) = match plan.outputs.as_slice() {
            [x, y, ..] => (x, y),
            _ => {
                return Self {
                    caption: caption.into(),
                    ..Self::default()
                }
            }
        };
        let n = plan.t.len();
        Self {
            caption: caption.into(),
            path: (0..n).map(|k| (ox.y[k], oy.y[k])).collect(),
            tube: (0..n).map(|k| ox.omega[k].hypot(oy.omega[k])).collect(),
            value: (0..n)
                .map(|k| match colouring {
                    Colouring::Bandwidth => 0.5 * (ox.alpha[k] + oy.alpha[k]),
                    Colouring::Speed => ox.ydot[k].hypot(oy.ydot[k]),
                })
                .collect(),
            known: None,
            flown: Vec::new(),
        }
    }
}

/// Planar plans side by side over one obstacle field (module docs).
#[derive(Clone, Debug)]
pub struct TopView {
    /// Title of the figure.
    pub title: String,
    /// The obstacle field.
    pub obstacles: Vec<Obstacle>,
    /// What the colour shows.
    pub colouring: Colouring,
    /// The panels, left to right.
    pub panels: Vec<TopPanel>,
}

impl TopView {
    fn extent(&self) -> (f64, f64, f64) {
        let pts = self
            .panels
            .iter()
            .flat_map(|p| p.path.iter().chain(&p.flown));
        let (y_lo, y_hi) = range_of(pts.clone().map(|p| p.1));
        let (x_lo, x_hi) = range_of(pts.map(|p| p.0));
        let obs_x = self
            .obstacles
            .iter()
            .map(|o| o.center[0].abs() + o.radius)
            .fold(0.0, f64::max);
        let half = x_lo.abs().max(x_hi.abs()).max(obs_x) + 0.5;
        (half, y_lo.min(0.0) - 1.0, y_hi + 1.0)
    }
}

const TOP_PANEL_WIDTH: u32 = 420;
const TOP_HEIGHT: u32 = 900;

impl Figure for TopView {
    fn size(&self) -> (u32, u32) {
        (
            TOP_PANEL_WIDTH * self.panels.len().max(1) as u32,
            TOP_HEIGHT,
        )
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Error> {
        let (lo, hi) = range_of(self.panels.iter().flat_map(|p| p.value.iter().copied()));
        let title = format!(
            "{} — colour: {} {lo:.2} (blue) … {hi:.2} (red)",
            self.title,
            self.colouring.label()
        );
        let root = root.titled(&title, ("sans-serif", 15)).map_err(err)?;
        let (x_half, y_lo, y_hi) = self.extent();
        let areas = root.split_evenly((1, self.panels.len().max(1)));
        for (panel, area) in self.panels.iter().zip(&areas) {
            // Equal scales on both axes, so tube cross-sections and obstacles stay round:
            // the plotting area is about (w − 60) × (h − 70) px.
            let (w, h) = area.dim_in_pixel();
            let px_per_m = (f64::from(h) - 70.0) / (y_hi - y_lo);
            let half = x_half.max(0.5 * (f64::from(w) - 60.0) / px_per_m);
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.caption, ("sans-serif", 13))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(35)
                .build_cartesian_2d(-half..half, y_lo..y_hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("x (m)")
                .y_desc("y (m)")
                .disable_mesh()
                .draw()
                .map_err(err)?;
            for (j, o) in self.obstacles.iter().enumerate() {
                let known = panel.known.as_ref().is_none_or(|k| k.contains(&j));
                let shade = if known {
                    RGBColor(120, 120, 120)
                } else {
                    RGBColor(215, 215, 215)
                };
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        circle(o.center[0], o.center[1], o.radius),
                        shade.filled(),
                    )))
                    .map_err(err)?;
            }
            for ((x, y), r) in panel.path.iter().zip(&panel.tube) {
                chart
                    .draw_series(LineSeries::new(circle(*x, *y, *r), BLACK.stroke_width(1)))
                    .map_err(err)?;
            }
            for (k, seg) in panel.path.windows(2).enumerate() {
                let v = 0.5 * (panel.value[k] + panel.value.get(k + 1).copied().unwrap_or(0.0));
                chart
                    .draw_series(LineSeries::new(
                        seg.iter().copied(),
                        colour(v, lo, hi).stroke_width(3),
                    ))
                    .map_err(err)?;
            }
            if !panel.flown.is_empty() {
                chart
                    .draw_series(LineSeries::new(
                        panel.flown.iter().copied(),
                        RGBColor(0, 150, 0).stroke_width(1),
                    ))
                    .map_err(err)?;
            }
        }
        Ok(())
    }
}

/// A line of a [`Panel`].
#[derive(Clone, Debug)]
pub struct Line {
    /// Legend entry (none for unlabelled lines, e.g. Monte Carlo runs).
    pub label: Option<String>,
    /// Colour.
    pub colour: RGBColor,
    /// Width (px).
    pub width: u32,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// When set, each segment is coloured by the mean of its ends' values on the scale
    /// [`Panel::value_range`] (blue low, red high).
    pub values: Option<Vec<f64>>,
}

impl Line {
    /// A labelled line.
    pub fn new(label: &str, colour: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: Some(label.into()),
            colour,
            width: 2,
            points,
            values: None,
        }
    }
    /// An unlabelled thin line.
    pub fn thin(colour: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: None,
            colour,
            width: 1,
            points,
            values: None,
        }
    }
}

/// A shaded region between two curves on the same abscissae.
#[derive(Clone, Debug)]
pub struct Band {
    /// Legend entry.
    pub label: String,
    /// Colour (drawn translucent).
    pub colour: RGBColor,
    /// `(x, lower, upper)`.
    pub points: Vec<(f64, f64, f64)>,
}

/// One time-series panel of a [`Chart`].
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// Caption.
    pub caption: String,
    /// Abscissa label.
    pub x_label: String,
    /// Ordinate label.
    pub y_label: String,
    /// Shaded bands (drawn first).
    pub bands: Vec<Band>,
    /// Lines.
    pub lines: Vec<Line>,
    /// Colour scale of value-coloured lines (label, low, high).
    pub value_range: Option<(String, f64, f64)>,
}

impl Panel {
    /// An empty panel with labels.
    pub fn new(caption: &str, x_label: &str, y_label: &str) -> Self {
        Self {
            caption: caption.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }
    fn extent(&self) -> ((f64, f64), (f64, f64)) {
        let xs = self
            .lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.0))
            .chain(self.bands.iter().flat_map(|b| b.points.iter().map(|p| p.0)));
        let ys = self
            .lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.1))
            .chain(
                self.bands
                    .iter()
                    .flat_map(|b| b.points.iter().flat_map(|p| [p.1, p.2])),
            );
        let (x0, x1) = range_of(xs);
        let (y0, y1) = range_of(ys);
        let pad = |a: f64, b: f64| {
            if !(a.is_finite() && b.is_finite()) {
                (0.0, 1.0)
            } else if b > a {
                let m = 0.05 * (b - a);
                (a - m, b + m)
            } else {
                (a - 0.5 * a.abs().max(1e-9), b + 0.5 * b.abs().max(1e-9))
            }
        };
        let x = if x1 > x0 { (x0, x1) } else { pad(x0, x1) };
        (x, pad(y0, y1))
    }
}

/// Stacked time-series panels (module docs).
#[derive(Clone, Debug)]
pub struct Chart {
    /// Title of the figure.
    pub title: String,
    /// Panels, top to bottom.
    pub panels: Vec<Panel>,
}

impl Figure for Chart {
    fn size(&self) -> (u32, u32) {
        (900, 40 + 300 * self.panels.len().max(1) as u32)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Error> {
        let root = root.titled(&self.title, ("sans-serif", 16)).map_err(err)?;
        let areas = root.split_evenly((self.panels.len().max(1), 1));
        for (panel, area) in self.panels.iter().zip(&areas) {
            let ((x0, x1), (y0, y1)) = panel.extent();
            let caption = match &panel.value_range {
                Some((label, lo, hi)) => {
                    format!(
                        "{} — colour: {label} {lo:.2} (blue) … {hi:.2} (red)",
                        panel.caption
                    )
                }
                None => panel.caption.clone(),
            };
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 13))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(70)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .light_line_style(RGBColor(240, 240, 240))
                .max_light_lines(1)
                .draw()
                .map_err(err)?;
            for b in &panel.bands {
                let poly: Vec<(f64, f64)> = b
                    .points
                    .iter()
                    .map(|p| (p.0, p.2))
                    .chain(b.points.iter().rev().map(|p| (p.0, p.1)))
                    .collect();
                let c = b.colour;
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))
                    .map_err(err)?
                    .label(b.label.as_str())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 16, y + 5)], c.mix(0.3).filled())
                    });
            }
            let mut labelled = !panel.bands.is_empty();
            for l in &panel.lines {
                let style = l.colour.stroke_width(l.width);
                match (&l.values, &panel.value_range) {
                    (Some(v), Some((_, lo, hi))) => {
                        for (k, seg) in l.points.windows(2).enumerate() {
                            let m = 0.5 * (v[k] + v.get(k + 1).copied().unwrap_or(v[k]));
                            chart
                                .draw_series(LineSeries::new(
                                    seg.iter().copied(),
                                    colour(m, *lo, *hi).stroke_width(l.width),
                                ))
                                .map_err(err)?;
                        }
                    }
                    _ => {
                        let s = chart
                            .draw_series(LineSeries::new(l.points.iter().copied(), style))
                            .map_err(err)?;
                        if let Some(label) = &l.label {
                            let c = l.colour;
                            s.label(label.as_str()).legend(move |(x, y)| {
                                PathElement::new([(x, y), (x + 16, y)], c.stroke_width(2))
                            });
                            labelled = true;
                        }
                    }
                }
            }
            if labelled {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(180, 180, 180))
                    .label_font(("sans-serif", 12))
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()
                    .map_err(err)?;
            }
        }
        Ok(())
    }
}

/// Writes the top view of one planar plan (`stem.svg`, `stem.png`).
pub fn plan_top_view(
    plan: &Plan,
    obstacles: &[Obstacle],
    colouring: Colouring,
    title: &str,
    stem: &Path,
) -> Result<Vec<PathBuf>, Error> {
    if plan.outputs.len() < 2 {
        return Err(Error::Plot("a top view needs x and y".into()));
    }
    let view = TopView {
        title: title.into(),
        obstacles: obstacles.to_vec(),
        colouring,
        panels: vec![TopPanel::of_plan(plan, colouring, "")],
    };
    save(&view, stem)
}
