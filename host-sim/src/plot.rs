//! Figures of a closed-loop run — the paper's Fig. Layout (CoM paths, rigid bar, obstacles and safe sets) and
//! the panels of Fig. Exp1 (agent 1's velocity against its reference, payload yaw, GRFs and interaction
//! wrenches, every HOCBF `h`) — and of Monte-Carlo success rates.
//!
//! Every figure is one drawing function generic over the plotters backend, rendered twice: PNG for a quick
//! look, SVG for the paper. The text font is embedded so that both look the same on every machine.
//! Logs are plotted as they are: non-finite samples break a line instead of failing the plot, and empty or
//! constant data still gets axes with a non-zero span.

use crate::record::{PushWindow, RunHeader, StepRecord};
use anyhow::{ensure, Context, Result};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::data::float::FloatPrettyPrinter;
use plotters::prelude::*;
use plotters::style::register_font;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use tandem_core::control::payload::PayloadEstimate;
use tandem_core::model::team::{BODIES, PAYLOAD, ROBOTS};

/// The family the embedded font is registered under; every text style names it.
const FONT: &str = "sans-serif";
/// DejaVu Sans (licence in `assets/DejaVuSans-LICENSE.txt`): plotters' `ab_glyph` text has no system fonts.
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Time-series figures (px): readable on a screen and as a full-width figure.
const TIME_FIGURE: (u32, u32) = (1400, 1000);
/// The forces figure (px): three rows of panels.
const FORCES_FIGURE: (u32, u32) = (1400, 1250);
/// Rate plots (px): a single panel.
const RATE_FIGURE: (u32, u32) = (1200, 800);
/// Layout width (px); its height follows the scene's aspect ratio within these bounds.
const LAYOUT_WIDTH: u32 = 1400;
const LAYOUT_HEIGHT: Range<u32> = 600..1200;

/// Text sizes (px) at the figure sizes above.
const TITLE_PX: u32 = 30;
const CAPTION_PX: u32 = 22;
const DESC_PX: u32 = 20;
const LABEL_PX: u32 = 17;
const LEGEND_PX: u32 = 17;

/// Pixels around a chart's plotting area: margin on every side, the tick-label areas left and below, and
/// the space above a figure's title.
const MARGIN: u32 = 14;
const Y_LABEL_AREA: u32 = 86;
const X_LABEL_AREA: u32 = 62;
const TITLE_TOP: u32 = 8;
/// Legend geometry, needed both to draw it and to find where it hides no data.
const LEGEND_MARGIN: u32 = 8;
const LEGEND_ICON: u32 = 34;
/// Pixels between the legend and the plotting area's edge (plotters' 5) plus some air.
const LEGEND_INSET: u32 = 12;

/// How often the layout draws the rigid bar between the three bodies (s).
const BAR_PERIOD: f64 = 1.0;
/// Success rates span [0, 1]; a little more so that markers at 0 % and 100 % are not cut by the axes.
const RATE_RANGE: Range<f64> = -0.04..1.04;

/// Tableau-10 colours: distinct on screen, in print and for the common colour-vision deficiencies.
const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const RED: RGBColor = RGBColor(214, 39, 40);
const PURPLE: RGBColor = RGBColor(148, 103, 189);
const BROWN: RGBColor = RGBColor(140, 86, 75);
const PINK: RGBColor = RGBColor(227, 119, 194);
const GREY: RGBColor = RGBColor(127, 127, 127);
const OLIVE: RGBColor = RGBColor(188, 189, 34);
const CYAN: RGBColor = RGBColor(23, 190, 207);
/// Series colours of the rate plots, in order.
const CYCLE: [RGBColor; 10] = [BLUE, ORANGE, GREEN, RED, PURPLE, BROWN, PINK, GREY, OLIVE, CYAN];
/// One colour per body, in [`BODY_NAMES`](tandem_mission::scenario::BODY_NAMES) order, the same in every figure.
const BODY_COLORS: [RGBColor; BODIES] = [BLUE, ORANGE, GREEN];
/// One colour per leg (FR, FL, RR, RL), chosen apart from the body colours.
const LEG_COLORS: [RGBColor; 4] = [RED, PURPLE, BROWN, CYAN];
/// One colour per wrench component (fx, fy, fz / τx, τy).
const COMPONENT_COLORS: [RGBColor; 3] = [RED, PURPLE, BROWN];

/// Styles shared by a drawing and its legend icon.
const fn style(r: u8, g: u8, b: u8, alpha: f64, filled: bool, stroke_width: u32) -> ShapeStyle {
    ShapeStyle {
        color: RGBAColor(r, g, b, alpha),
        filled,
        stroke_width,
    }
}
const OBSTACLE_STYLE: ShapeStyle = style(105, 105, 105, 1.0, true, 1);
const SAFE_SET_STYLE: ShapeStyle = style(50, 50, 50, 1.0, false, 2);
const PUSH_STYLE: ShapeStyle = style(255, 190, 90, 0.35, true, 1);
const BAR_STYLE: ShapeStyle = style(0, 0, 0, 1.0, false, 2);
const BAR_DOT_STYLE: ShapeStyle = style(0, 0, 0, 1.0, true, 1);
const START_STYLE: ShapeStyle = style(0, 0, 0, 1.0, true, 1);
const GOAL_STYLE: ShapeStyle = style(214, 39, 40, 1.0, false, 4);

/// Names of bodies and legs as the figures print them.
const BODY_LABELS: [&str; BODIES] = ["robot 1", "robot 2", "payload"];
const LEG_LABELS: [&str; 4] = ["FR", "FL", "RR", "RL"];

/// A 2-D chart in metres, seconds or whatever the panel's units are.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Writes `layout`, `velocity`, `yaw`, `forces` and `barrier` (and, for a full-order plant's log,
/// `fullorder`: trunk heights and joint torques; with the payload estimated, `payload_estimate`) as PNG and SVG into `dir` (created if missing) and returns
/// the files written.
pub fn write_run_plots(dir: &Path, header: &RunHeader, steps: &[StepRecord]) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let run = Run { header, steps };
    let mut written = write_figure(&dir.join("layout"), &LayoutFigure(run))?;
    written.extend(write_figure(&dir.join("velocity"), &VelocityFigure(run))?);
    written.extend(write_figure(&dir.join("yaw"), &YawFigure(run))?);
    written.extend(write_figure(&dir.join("forces"), &ForcesFigure(run))?);
    written.extend(write_figure(&dir.join("barrier"), &BarrierFigure(run))?);
    if steps.iter().any(|s| s.trunk_z.is_some()) {
        written.extend(write_figure(&dir.join("fullorder"), &FullOrderFigure(run))?);
    }
    if steps.iter().any(|s| s.payload_estimate.is_some()) {
        written.extend(write_figure(&dir.join("payload_estimate"), &PayloadFigure(run))?);
    }
    Ok(written)
}

/// Writes success rates (`y` in [0, 1], drawn as a percentage) against a swept parameter as lines with
/// markers, one per series, to `stem.png` and `stem.svg`, and returns those paths.
pub fn write_rate_plot(
    stem: &Path,
    title: &str,
    x_label: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<Vec<PathBuf>> {
    if let Some(parent) = stem.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    write_figure(
        stem,
        &RateFigure {
            title,
            x_label,
            series,
        },
    )
}

/// A figure drawn by one function for any backend, so that its PNG and SVG cannot drift apart.
trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static;
}

/// Renders `figure` to `stem.png` and `stem.svg`.
fn write_figure(stem: &Path, figure: &impl Figure) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    let (png, svg) = (with_suffix(stem, "png"), with_suffix(stem, "svg"));
    render(
        &BitMapBackend::new(&png, figure.size()).into_drawing_area(),
        figure,
    )
    .with_context(|| format!("drawing {}", png.display()))?;
    render(&SVGBackend::new(&svg, figure.size()).into_drawing_area(), figure)
        .with_context(|| format!("drawing {}", svg.display()))?;
    Ok(vec![png, svg])
}

fn render<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, figure: &impl Figure) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    figure.draw(root)?;
    root.present()?;
    Ok(())
}

/// `stem` plus `.ext`; unlike `Path::with_extension` it keeps dots in the stem (`sweep_d0.5`).
fn with_suffix(stem: &Path, ext: &str) -> PathBuf {
    let mut name = stem.as_os_str().to_owned();
    name.push(".");
    name.push(ext);
    PathBuf::from(name)
}

/// Registers the embedded font once per process; plotters keeps it in a global table.
fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok());
    ensure!(ok, "the embedded DejaVu Sans font does not parse");
    Ok(())
}

/// The figure's title on top; returns the area below it.
fn titled<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str) -> Result<DrawingArea<DB, Shift>>
where
    DB::ErrorType: 'static,
{
    Ok(root.margin(TITLE_TOP, 0, 0, 0).titled(title, (FONT, TITLE_PX))?)
}

/// The run being plotted.
#[derive(Clone, Copy)]
struct Run<'a> {
    header: &'a RunHeader,
    steps: &'a [StepRecord],
}

impl Run<'_> {
    /// `(t, f(step))` for every tick.
    fn series(&self, f: impl Fn(&StepRecord) -> f64) -> Vec<(f64, f64)> {
        self.steps.iter().map(|s| (s.t, f(s))).collect()
    }

    /// Figure titles name the scenario so that figures of different runs cannot be mixed up.
    fn title(&self, what: &str) -> String {
        format!("{}: {what}", self.header.scenario)
    }
}

/// One line of a chart.
struct Curve {
    /// Legend entry; several curves of one colour (e.g. one body against every obstacle) share one.
    label: Option<String>,
    color: RGBColor,
    width: u32,
    dashed: bool,
    /// Marks every sample, for sparse data such as a parameter sweep.
    markers: bool,
    points: Vec<(f64, f64)>,
}

impl Curve {
    fn solid(label: impl Into<String>, color: RGBColor, width: u32, points: Vec<(f64, f64)>) -> Self {
        Curve {
            label: Some(label.into()),
            color,
            width,
            dashed: false,
            markers: false,
            points,
        }
    }

    fn dashed(label: impl Into<String>, color: RGBColor, width: u32, points: Vec<(f64, f64)>) -> Self {
        Curve {
            dashed: true,
            ..Curve::solid(label, color, width, points)
        }
    }

    fn style(&self) -> ShapeStyle {
        self.color.stroke_width(self.width)
    }

    fn legend_item(&self) -> Option<LegendItem> {
        let icon = match self.markers {
            true => Icon::MarkedLine(self.style()),
            false => Icon::Line {
                style: self.style(),
                dashed: self.dashed,
            },
        };
        self.label
            .as_ref()
            .map(|label| LegendItem::new(label.clone(), icon))
    }
}

/// What a legend entry shows next to its label, drawn as the data it names is drawn.
#[derive(Clone, Copy)]
enum Icon {
    Line {
        style: ShapeStyle,
        dashed: bool,
    },
    MarkedLine(ShapeStyle),
    Patch(ShapeStyle),
    Disc(ShapeStyle),
    Triangle(ShapeStyle),
    Cross(ShapeStyle),
    /// The rigid bar: a black line with the CoM dots at its ends.
    Bar,
}

/// A legend entry. Figures list their entries before drawing, so that the chart's ranges can leave room
/// for the legend.
struct LegendItem {
    label: String,
    icon: Icon,
}

impl LegendItem {
    fn new(label: impl Into<String>, icon: Icon) -> Self {
        LegendItem {
            label: label.into(),
            icon,
        }
    }
}

/// A time-series panel: curves against the run's time, push windows shaded behind them.
struct Panel {
    caption: String,
    y_desc: String,
    curves: Vec<Curve>,
    /// Draws `y = 0`, e.g. the boundary of the safe set.
    zero_line: bool,
}

/// Agent 1's CoM velocity against the stage-0 reference, x and y in two panels.
struct VelocityFigure<'a>(Run<'a>);

impl Figure for VelocityFigure<'_> {
    fn size(&self) -> (u32, u32) {
        TIME_FIGURE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let run = self.0;
        let panel = |axis: usize, name: &str| Panel {
            caption: format!("robot 1 CoM velocity along {name}"),
            y_desc: format!("v{name} (m/s)"),
            curves: vec![
                Curve::solid("actual", BLUE, 3, run.series(|s| s.x[0][6 + axis])),
                Curve::dashed("reference", BLACK, 2, run.series(|s| s.x_ref[0][6 + axis])),
            ],
            zero_line: false,
        };
        let panels = [panel(0, "x"), panel(1, "y")];
        draw_panels(root, &run, &run.title("agent 1 CoM velocity"), (2, 1), &panels)
    }
}

/// A full-order plant's trunk heights, and per robot the largest torque magnitude of each joint kind (hip,
/// thigh, calf, over the four legs) in every tick.
struct FullOrderFigure<'a>(Run<'a>);

impl Figure for FullOrderFigure<'_> {
    fn size(&self) -> (u32, u32) {
        TIME_FIGURE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let run = self.0;
        // One curve per robot of a per-robot quantity of the full-order plant.
        let per_robot =
            |caption: &str, y_desc: &str, value: &dyn Fn(&StepRecord) -> Option<[f64; ROBOTS]>| Panel {
                caption: caption.into(),
                y_desc: y_desc.into(),
                curves: (0..ROBOTS)
                    .map(|i| {
                        let series = run.series(|s| value(s).map_or(f64::NAN, |v| v[i]));
                        Curve::solid(BODY_LABELS[i], BODY_COLORS[i], 2, series)
                    })
                    .collect(),
                zero_line: false,
            };
        let heights = per_robot("trunk height", "z (m)", &|s| s.trunk_z);
        let torques = |i: usize| Panel {
            caption: format!("{} largest |torque| per joint kind", BODY_LABELS[i]),
            y_desc: "|τ| (N m)".into(),
            curves: ["hip", "thigh", "calf"]
                .iter()
                .enumerate()
                .map(|(k, name)| {
                    let worst = |s: &StepRecord| {
                        s.tau_max
                            .map_or(f64::NAN, |t| (0..4).map(|l| t[i][3 * l + k]).fold(0.0, f64::max))
                    };
                    Curve::solid(*name, COMPONENT_COLORS[k], 2, run.series(worst))
                })
                .collect(),
            zero_line: false,
        };
        let margins = Panel {
            zero_line: true,
            ..per_robot(
                "smallest joint margin to its range (the Go2 runtime faults below 0.05 rad)",
                "margin (rad)",
                &|s| s.joint_margin,
            )
        };
        let panels = [heights, margins, torques(0), torques(1)];
        draw_panels(
            root,
            &run,
            &run.title("trunk heights, joint margins and joint torques"),
            (4, 1),
            &panels,
        )
    }
}

/// The payload's yaw — what the NMPC turns to pass between obstacles — with its reference and, thinner,
/// the robots' yaws.
struct YawFigure<'a>(Run<'a>);

impl Figure for YawFigure<'_> {
    fn size(&self) -> (u32, u32) {
        TIME_FIGURE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let run = self.0;
        let yaw = |f: &dyn Fn(&StepRecord) -> f64| unwrap_degrees(&run.series(f));
        let panel = Panel {
            caption: "payload yaw (thick) against its reference (dashed), robot yaws (thin)".into(),
            y_desc: "yaw ψ (deg)".into(),
            curves: vec![
                Curve::solid("payload", GREEN, 5, yaw(&|s| s.x[PAYLOAD][5])),
                Curve::dashed("payload reference", BLACK, 2, yaw(&|s| s.x_ref[PAYLOAD][5])),
                Curve::solid("robot 1", BLUE, 2, yaw(&|s| s.x[0][5])),
                Curve::solid("robot 2", ORANGE, 2, yaw(&|s| s.x[1][5])),
            ],
            zero_line: false,
        };
        draw_panels(root, &run, &run.title("payload yaw"), (1, 1), &[panel])
    }
}

/// The payload estimate the NMPC worked with (mass, centre-of-mass offset) against the plant's truth. (Its
/// σ, a few tenths of a kilogram once the first window is in, would not show at this scale; it is in the
/// log.)
struct PayloadFigure<'a>(Run<'a>);

impl Figure for PayloadFigure<'_> {
    fn size(&self) -> (u32, u32) {
        TIME_FIGURE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let run = self.0;
        let est = |f: &dyn Fn(&PayloadEstimate) -> f64| {
            run.steps
                .iter()
                .filter_map(|s| s.payload_estimate.map(|e| (s.t, f(&e))))
                .collect::<Vec<_>>()
        };
        let truth = |v: Option<f64>| {
            let t = padded_span(run.steps.iter().map(|s| s.t), 0.0);
            v.map(|v| vec![(t.start, v), (t.end, v)]).unwrap_or_default()
        };
        let t = run.header.payload_truth;
        let mass = Panel {
            caption: "payload mass: the estimate the NMPC used against the truth (dashed)".into(),
            y_desc: "mass (kg)".into(),
            curves: vec![
                Curve::solid("estimate", GREEN, 4, est(&|e| e.mass_kg)),
                Curve::dashed("true", BLACK, 2, truth(t.map(|t| t.mass_kg))),
            ],
            zero_line: false,
        };
        let com = Panel {
            caption: "payload centre of mass along the bar, from the model's".into(),
            y_desc: "offset (m)".into(),
            curves: vec![
                Curve::solid("estimate", GREEN, 4, est(&|e| e.com_offset_m)),
                Curve::dashed("true", BLACK, 2, truth(t.map(|t| t.com_offset_m))),
            ],
            zero_line: true,
        };
        draw_panels(root, &run, &run.title("payload estimate"), (2, 1), &[mass, com])
    }
}

/// Applied vertical GRFs per leg and the NMPC's interaction forces and torques, a column per robot: the
/// wrenches are noisy, and two robots' in one panel would hide each other.
struct ForcesFigure<'a>(Run<'a>);

impl Figure for ForcesFigure<'_> {
    fn size(&self) -> (u32, u32) {
        FORCES_FIGURE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let run = self.0;
        let grf = |robot: usize| Panel {
            caption: format!("{} applied GRF fz per leg", BODY_LABELS[robot]),
            y_desc: "fz (N)".into(),
            curves: (0..4)
                .map(|leg| {
                    Curve::solid(
                        LEG_LABELS[leg],
                        LEG_COLORS[leg],
                        2,
                        run.series(|s| s.grf[robot][leg][2]),
                    )
                })
                .collect(),
            zero_line: false,
        };
        let force = |robot: usize| Panel {
            caption: format!("{} NMPC interaction force λ", BODY_LABELS[robot]),
            y_desc: "force (N)".into(),
            curves: wrench_curves(&run, robot, 0, &["fx", "fy", "fz"]),
            zero_line: true,
        };
        let torque = |robot: usize| Panel {
            caption: format!("{} NMPC interaction torque λ", BODY_LABELS[robot]),
            y_desc: "torque (N·m)".into(),
            curves: wrench_curves(&run, robot, 3, &["τx", "τy"]),
            zero_line: true,
        };
        let panels = [grf(0), grf(1), force(0), force(1), torque(0), torque(1)];
        let title = run.title("ground reaction forces and interaction wrenches");
        draw_panels(root, &run, &title, (3, 2), &panels)
    }
}

/// The NMPC wrench components `first..first + names.len()` of `robot`, a colour per component.
fn wrench_curves(run: &Run<'_>, robot: usize, first: usize, names: &[&str]) -> Vec<Curve> {
    let component = |k: usize| run.series(|s| s.lambda[robot][first + k]);
    names
        .iter()
        .enumerate()
        .map(|(k, name)| Curve::solid(*name, COMPONENT_COLORS[k], 2, component(k)))
        .collect()
}

/// Every HOCBF `h` of a body–obstacle pair; safety means every line stays above zero.
struct BarrierFigure<'a>(Run<'a>);

impl Figure for BarrierFigure<'_> {
    fn size(&self) -> (u32, u32) {
        TIME_FIGURE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let run = self.0;
        let obstacles = run.steps.iter().map(|s| s.h.len()).max().unwrap_or(0);
        let h = |o: usize, b: usize| run.series(|s| s.h.get(o).map_or(f64::NAN, |hb| hb[b]));
        let mut curves = Vec::new();
        for b in 0..BODIES {
            for o in 0..obstacles {
                let curve = Curve::solid(BODY_LABELS[b], BODY_COLORS[b], 2, h(o, b));
                curves.push(Curve {
                    label: curve.label.filter(|_| o == 0),
                    ..curve
                });
            }
        }
        let panel = Panel {
            caption: barrier_caption(run.steps, obstacles),
            y_desc: "h (m)".into(),
            curves,
            zero_line: true,
        };
        let title = run.title("HOCBF h of every body against every obstacle");
        draw_panels(root, &run, &title, (1, 1), &[panel])
    }
}

/// Names the closest approach, which is what the barrier figure is read for.
fn barrier_caption(steps: &[StepRecord], obstacles: usize) -> String {
    if obstacles == 0 {
        return "no obstacles".into();
    }
    let closest = steps
        .iter()
        .flat_map(|s| {
            s.h.iter()
                .enumerate()
                .flat_map(move |(o, hb)| (0..BODIES).map(move |b| (hb[b], o, b, s.t)))
        })
        .filter(|(h, ..)| h.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match closest {
        Some((h, o, b, t)) => {
            format!(
                "min h = {h:.3} m: {} against obstacle {} at t = {t:.2} s",
                BODY_LABELS[b],
                o + 1
            )
        }
        None => "no finite h".into(),
    }
}

/// Title on top, then `panels` in a `grid` of (rows, columns), all on the run's time axis.
fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run<'_>,
    title: &str,
    grid: (usize, usize),
    panels: &[Panel],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let body = titled(root, title)?;
    let t_range = padded_span(run.steps.iter().map(|s| s.t), 0.0);
    for (area, panel) in body.split_evenly(grid).iter().zip(panels) {
        draw_panel(area, panel, &t_range, &run.header.pushes)?;
    }
    Ok(())
}

/// One panel under its caption: push windows, the zero line, the curves, and a legend where it hides no
/// data.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    t_range: &Range<f64>,
    pushes: &[PushWindow],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let area = area
        .margin(TITLE_TOP, 0, 0, 0)
        .titled(&panel.caption, (FONT, CAPTION_PX))?;
    let windows = push_windows(pushes, t_range);
    let push_item = (!windows.is_empty()).then(|| LegendItem::new("push", Icon::Patch(PUSH_STYLE)));
    let items: Vec<LegendItem> = push_item
        .into_iter()
        .chain(panel.curves.iter().filter_map(Curve::legend_item))
        .collect();
    let zero_line = match panel.zero_line {
        true => vec![(t_range.start, 0.0), (t_range.end, 0.0)],
        false => Vec::new(),
    };
    // The zero line is read like data: the legend must not hide it either.
    let points = || {
        panel
            .curves
            .iter()
            .flat_map(|c| c.points.iter().copied())
            .chain(zero_line.iter().copied())
    };
    let y_data = padded_span(points().map(|p| p.1), 0.06);
    let legend_px = legend_box(&items)?;
    let mut chart = fitted_chart(&area, |px| {
        (
            t_range.clone(),
            room_for_legend(points(), t_range, &y_data, legend_px, px),
        )
    })?;
    draw_mesh(&mut chart, "time t (s)", &panel.y_desc, tick_label)?;
    let y = chart.y_range();
    chart.draw_series(
        windows
            .iter()
            .map(|&(t0, t1)| Rectangle::new([(t0, y.start), (t1, y.end)], PUSH_STYLE)),
    )?;
    chart.draw_series(LineSeries::new(zero_line.iter().copied(), BLACK.stroke_width(2)))?;
    for curve in &panel.curves {
        draw_curve(&mut chart, curve)?;
    }
    draw_legend(&mut chart, &items, points())
}

/// The push windows clipped to the time axis, so that their shading stays inside the plotting area.
fn push_windows(pushes: &[PushWindow], t_range: &Range<f64>) -> Vec<(f64, f64)> {
    pushes
        .iter()
        .map(|p| (p.t0.max(t_range.start), p.t1.min(t_range.end)))
        .filter(|(t0, t1)| t0 < t1)
        .collect()
}

/// Builds the chart on `area` twice: once to measure its plotting area, then with the ranges `fit` chooses
/// for that size (equal aspect, room for the legend). Building draws nothing without a caption.
fn fitted_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    fit: impl FnOnce((u32, u32)) -> (Range<f64>, Range<f64>),
) -> Result<Chart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    let px = builder
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?
        .plotting_area()
        .dim_in_pixel();
    let (x, y) = fit(px);
    Ok(builder.build_cartesian_2d(x, y)?)
}

/// Axes, grid and axis descriptions in the figures' fonts; `y_label` formats the y ticks.
fn draw_mesh<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    x_desc: &str,
    y_desc: &str,
    y_label: fn(f64) -> String,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (x, y) = (chart.x_range(), chart.y_range());
    let x_tick = |v: &f64| tick_label(snap_zero(*v, &x));
    let y_tick = |v: &f64| y_label(snap_zero(*v, &y));
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&x_tick)
        .y_label_formatter(&y_tick)
        .label_style((FONT, LABEL_PX))
        .axis_desc_style((FONT, DESC_PX))
        .bold_line_style(BLACK.mix(0.12))
        .light_line_style(BLACK.mix(0.04))
        .draw()?;
    Ok(())
}

/// Tick values as plotters prints them.
fn tick_label(v: f64) -> String {
    FloatPrettyPrinter {
        allow_scientific: false,
        min_decimal: 1,
        max_decimal: 5,
    }
    .print(v)
}

fn percent_label(v: f64) -> String {
    format!("{:.0} %", v * 100.0)
}

/// A tick meant to be zero but off by rounding, which would print as "-0.0", is zero.
fn snap_zero(v: f64, range: &Range<f64>) -> f64 {
    if v.abs() <= 1e-9 * (range.end - range.start).abs() {
        0.0
    } else {
        v
    }
}

/// Draws `curve`, broken where samples are not finite.
fn draw_curve<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>, curve: &Curve) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let style = curve.style();
    for run in finite_runs(&curve.points) {
        // A lone sample (a one-tick log, a gap on both sides) is no line, but still data to show.
        if curve.markers || run.len() == 1 {
            chart.draw_series(run.iter().map(|&p| Circle::new(p, 6, style.filled())))?;
        }
        for piece in pieces_without_sharp_turns(&run, |p| chart.backend_coord(p)) {
            if curve.dashed {
                chart.draw_series(DashedLineSeries::new(piece.iter().copied(), 10, 7, style))?;
            } else {
                chart.draw_series(LineSeries::new(piece.iter().copied(), style))?;
            }
        }
    }
    Ok(())
}

/// `run` cut into pieces that meet at its sharp turns on screen (more than 90°). Plotters' bitmap backend
/// strokes a wide line as one polygon, whose inner corner at a sharp turn lies far off the line: a noisy
/// signal would grow long spikes across the figure. Pieces sharing the turning sample do not.
fn pieces_without_sharp_turns(
    run: &[(f64, f64)],
    to_px: impl Fn(&(f64, f64)) -> (i32, i32),
) -> Vec<&[(f64, f64)]> {
    let px: Vec<(i64, i64)> = run
        .iter()
        .map(to_px)
        .map(|(x, y)| (i64::from(x), i64::from(y)))
        .collect();
    let mut pieces = Vec::new();
    let mut start = 0;
    // The last sample that moved to a new pixel, and the step that got there.
    let mut arrival: Option<(usize, (i64, i64))> = None;
    for k in 1..run.len() {
        let step = (px[k].0 - px[k - 1].0, px[k].1 - px[k - 1].1);
        if step == (0, 0) {
            continue;
        }
        if let Some((vertex, before)) = arrival {
            if before.0 * step.0 + before.1 * step.1 < 0 {
                pieces.push(&run[start..=vertex]);
                start = vertex;
            }
        }
        arrival = Some((k, step));
    }
    pieces.push(&run[start..]);
    pieces
}

/// Pixel size of the legend of `items` as plotters lays it out; zero without items.
fn legend_box(items: &[LegendItem]) -> Result<(u32, u32)> {
    if items.is_empty() {
        return Ok((0, 0));
    }
    let font: TextStyle = (FONT, LEGEND_PX).into();
    let mut text = MultiLineText::<(i32, i32), &str>::new((0, 0), &font);
    items.iter().for_each(|item| text.push_line(item.label.as_str()));
    let (w, h) = text.estimate_dimension()?;
    Ok((
        w.max(0) as u32 + LEGEND_ICON + 2 * LEGEND_MARGIN,
        h.max(0) as u32 + 2 * LEGEND_MARGIN,
    ))
}

/// Draws the legend of `items` in the corner of the plotting area where it covers the fewest `points`.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    items: &[LegendItem],
    points: impl Iterator<Item = (f64, f64)>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    if items.is_empty() {
        return Ok(());
    }
    for item in items {
        add_legend_item(chart, item)?;
    }
    let area_px = chart.plotting_area().dim_in_pixel();
    let (corner, _) = quietest_corner(
        points,
        &chart.x_range(),
        &chart.y_range(),
        legend_box(items)?,
        area_px,
    );
    chart
        .configure_series_labels()
        .position(corner)
        .margin(LEGEND_MARGIN)
        .legend_area_size(LEGEND_ICON)
        .label_font((FONT, LEGEND_PX))
        .background_style(WHITE.mix(0.88))
        .border_style(BLACK.mix(0.5))
        .draw()?;
    Ok(())
}

/// Registers `item` with the chart without drawing anything: curves broken into pieces keep one entry,
/// and the entry exists even without finite samples.
fn add_legend_item<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>, item: &LegendItem) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let entry = chart.draw_series(std::iter::empty::<EmptyElement<(f64, f64), DB>>())?;
    entry.label(item.label.as_str());
    // Icons are 26 px wide; (x, y) is their left end's centre.
    match item.icon {
        Icon::Line { style, dashed } => {
            // A solid line is two touching pieces, so that both kinds are one element type.
            let (end, start) = if dashed { (10, 16) } else { (13, 13) };
            entry.legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new([(0, 0), (end, 0)], style)
                    + PathElement::new([(start, 0), (26, 0)], style)
            })
        }
        Icon::MarkedLine(style) => entry.legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new([(0, 0), (26, 0)], style)
                + Circle::new((13, 0), 6, style.filled())
        }),
        Icon::Patch(style) => {
            entry.legend(move |(x, y)| Rectangle::new([(x, y - 7), (x + 26, y + 7)], style))
        }
        Icon::Disc(style) => entry.legend(move |(x, y)| Circle::new((x + 13, y), 8, style)),
        Icon::Triangle(style) => entry.legend(move |(x, y)| TriangleMarker::new((x + 13, y), 9, style)),
        Icon::Cross(style) => entry.legend(move |(x, y)| Cross::new((x + 13, y), 7, style)),
        Icon::Bar => entry.legend(|(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new([(0, 0), (26, 0)], BAR_STYLE)
                + Circle::new((0, 0), 4, BAR_DOT_STYLE)
                + Circle::new((26, 0), 4, BAR_DOT_STYLE)
        }),
    };
    Ok(())
}

/// The corner whose legend-sized box holds the fewest points, and how many it holds (ties: upper right,
/// upper left, lower right, lower left).
fn quietest_corner(
    points: impl Iterator<Item = (f64, f64)>,
    x: &Range<f64>,
    y: &Range<f64>,
    box_px: (u32, u32),
    area_px: (u32, u32),
) -> (SeriesLabelPosition, usize) {
    let fx = legend_fraction(box_px.0, area_px.0);
    let fy = legend_fraction(box_px.1, area_px.1);
    let mut counts = [0usize; 4];
    for (px, py) in points.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        let u = (px - x.start) / (x.end - x.start);
        let v = (py - y.start) / (y.end - y.start);
        let (right, left, top, bottom) = (u >= 1.0 - fx, u <= fx, v >= 1.0 - fy, v <= fy);
        let inside = [right && top, left && top, right && bottom, left && bottom];
        for (count, hit) in counts.iter_mut().zip(inside) {
            *count += usize::from(hit);
        }
    }
    let best = (0..4).min_by_key(|&i| counts[i]).unwrap_or(0);
    let corners = [
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::LowerRight,
        SeriesLabelPosition::LowerLeft,
    ];
    (corners[best].clone(), counts[best])
}

/// The share of the plotting area's `area` pixels the legend's `size` pixels take, with its inset.
fn legend_fraction(size: u32, area: u32) -> f64 {
    (f64::from(size + LEGEND_INSET) / f64::from(area.max(1))).min(1.0)
}

/// `y` raised, if every corner of the plot holds data, so that the legend gets a free strip on top instead
/// of hiding data; the strip takes at most half the plot.
fn room_for_legend(
    points: impl Iterator<Item = (f64, f64)>,
    x: &Range<f64>,
    y: &Range<f64>,
    box_px: (u32, u32),
    area_px: (u32, u32),
) -> Range<f64> {
    if box_px.1 == 0 || quietest_corner(points, x, y, box_px, area_px).1 == 0 {
        return y.clone();
    }
    // A hair more than the strip, so that the data's top stays clear of it despite rounding.
    let strip = legend_fraction(box_px.1, area_px.1).min(0.49) + 0.01;
    y.start..y.start + (y.end - y.start) / (1.0 - strip)
}

/// CoM paths of the robots and the payload in the xy-plane to scale, the rigid bar between them about
/// every second, obstacles solid and their safe sets dashed, the payload's start and goal.
struct LayoutFigure<'a>(Run<'a>);

impl Figure for LayoutFigure<'_> {
    fn size(&self) -> (u32, u32) {
        layout_size(&layout_bounds(self.0.header, self.0.steps))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let Run { header, steps } = self.0;
        let area = titled(root, &self.0.title("CoM paths in the xy-plane"))?;
        let paths: Vec<Curve> = (0..BODIES)
            .map(|b| {
                Curve::solid(
                    BODY_LABELS[b],
                    BODY_COLORS[b],
                    3,
                    steps.iter().map(|s| xy(s, b)).collect(),
                )
            })
            .collect();
        let bars = bars(steps);
        let (start, goal) = (finite_xy(header.start_xy), finite_xy(header.goal_xy));
        let items = layout_legend(header, &paths, !bars.is_empty(), start.is_some(), goal.is_some());
        // What the legend must not hide: the paths and the obstacles' outlines.
        let mut points: Vec<(f64, f64)> = paths.iter().flat_map(|c| c.points.iter().copied()).collect();
        for o in &header.obstacles {
            points.extend(circle((o.xy[0], o.xy[1]), o.radius.max(header.d_thr)));
        }
        let mut chart = layout_chart(&area, &layout_bounds(header, steps), legend_box(&items)?, &points)?;
        draw_mesh(&mut chart, "x (m)", "y (m)", tick_label)?;
        draw_obstacles(&mut chart, header)?;
        for path in &paths {
            draw_curve(&mut chart, path)?;
        }
        draw_bars(&mut chart, &bars)?;
        if let Some(start) = start {
            chart.draw_series([TriangleMarker::new(start, 11, START_STYLE)])?;
        }
        if let Some(goal) = goal {
            chart.draw_series([Cross::new(goal, 9, GOAL_STYLE)])?;
        }
        draw_legend(&mut chart, &items, points.into_iter())
    }
}

/// Body `b`'s CoM in the plane.
fn xy(s: &StepRecord, b: usize) -> (f64, f64) {
    (s.x[b][0], s.x[b][1])
}

fn finite_xy(p: [f64; 2]) -> Option<(f64, f64)> {
    p.iter().all(|v| v.is_finite()).then_some((p[0], p[1]))
}

/// The layout's legend: only what the figure shows.
fn layout_legend(
    header: &RunHeader,
    paths: &[Curve],
    bars: bool,
    start: bool,
    goal: bool,
) -> Vec<LegendItem> {
    let mut items = Vec::new();
    if !header.obstacles.is_empty() {
        items.push(LegendItem::new("obstacle", Icon::Disc(OBSTACLE_STYLE)));
        let safe_set = format!("safe set (d_thr = {:.2} m)", header.d_thr);
        items.push(LegendItem::new(
            safe_set,
            Icon::Line {
                style: SAFE_SET_STYLE,
                dashed: true,
            },
        ));
    }
    items.extend(paths.iter().filter_map(Curve::legend_item));
    if bars {
        items.push(LegendItem::new(
            format!("rigid bar (every {BAR_PERIOD:.0} s)"),
            Icon::Bar,
        ));
    }
    if start {
        items.push(LegendItem::new("payload start", Icon::Triangle(START_STYLE)));
    }
    if goal {
        items.push(LegendItem::new("payload goal", Icon::Cross(GOAL_STYLE)));
    }
    items
}

/// The region the layout must show: every finite CoM, every safe set, start and goal, with some air.
fn layout_bounds(header: &RunHeader, steps: &[StepRecord]) -> (Range<f64>, Range<f64>) {
    let mut points: Vec<(f64, f64)> = steps
        .iter()
        .flat_map(|s| (0..BODIES).map(move |b| xy(s, b)))
        .collect();
    for o in &header.obstacles {
        let r = o.radius.max(header.d_thr);
        points.extend([(o.xy[0] - r, o.xy[1] - r), (o.xy[0] + r, o.xy[1] + r)]);
    }
    points.extend([header.start_xy, header.goal_xy].map(|p| (p[0], p[1])));
    (
        padded_span(points.iter().map(|p| p.0), 0.05),
        padded_span(points.iter().map(|p| p.1), 0.05),
    )
}

/// Canvas size of the layout: fixed width, height from the scene's aspect ratio so that little of the
/// canvas is empty, clamped for very long or very tall scenes.
fn layout_size(bounds: &(Range<f64>, Range<f64>)) -> (u32, u32) {
    let (x, y) = bounds;
    let (extra_w, extra_h) = layout_overhead();
    let plot_h = f64::from(LAYOUT_WIDTH - extra_w) * (y.end - y.start) / (x.end - x.start);
    let (min, max) = (f64::from(LAYOUT_HEIGHT.start), f64::from(LAYOUT_HEIGHT.end));
    (
        LAYOUT_WIDTH,
        (plot_h + f64::from(extra_h)).round().clamp(min, max) as u32,
    )
}

/// Pixels of the layout canvas outside its plotting area (title, margins, tick labels), for sizing it.
fn layout_overhead() -> (u32, u32) {
    (
        2 * MARGIN + Y_LABEL_AREA,
        2 * MARGIN + X_LABEL_AREA + TITLE_TOP + TITLE_PX + 10,
    )
}

/// The layout's chart on `area`: `bounds` widened so that a metre is as many pixels along x as along y
/// (circles stay circles, distances read true), with room for a legend of `legend_px` that hides none of
/// `points`.
fn layout_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    bounds: &(Range<f64>, Range<f64>),
    legend_px: (u32, u32),
    points: &[(f64, f64)],
) -> Result<Chart<'a, DB>>
where
    DB::ErrorType: 'static,
{
    fitted_chart(area, |px| {
        let (x, y) = equal_aspect(bounds, px);
        // Widening the raised y about its centre keeps the strip on top: it takes at most half the plot.
        let y = room_for_legend(points.iter().copied(), &x, &y, legend_px, px);
        equal_aspect(&(x, y), px)
    })
}

/// Widens the narrower of `bounds` about its centre until x and y have the same metres per pixel in an
/// area of `px` pixels.
fn equal_aspect(bounds: &(Range<f64>, Range<f64>), px: (u32, u32)) -> (Range<f64>, Range<f64>) {
    let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let (x, y) = bounds;
    let scale = ((x.end - x.start) / w).max((y.end - y.start) / h);
    let around = |r: &Range<f64>, n: f64| {
        let c = 0.5 * (r.start + r.end);
        c - 0.5 * scale * n..c + 0.5 * scale * n
    };
    (around(x, w), around(y, h))
}

/// Obstacles as filled circles numbered as in the barrier caption, safe sets as dashed circles.
fn draw_obstacles<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>, header: &RunHeader) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let number = TextStyle::from((FONT, LABEL_PX))
        .color(&WHITE)
        .pos(Pos::new(HPos::Center, VPos::Center));
    for (i, o) in header.obstacles.iter().enumerate() {
        let centre = (o.xy[0], o.xy[1]);
        chart.draw_series([Polygon::new(circle(centre, o.radius), OBSTACLE_STYLE)])?;
        chart.draw_series(DashedLineSeries::new(
            circle(centre, header.d_thr),
            10,
            7,
            SAFE_SET_STYLE,
        ))?;
        chart.draw_series([Text::new(format!("{}", i + 1), centre, number.clone())])?;
    }
    Ok(())
}

/// A closed polygon approximating the circle of radius `r` about `c`; empty if it cannot be drawn.
fn circle(c: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    const SIDES: usize = 96;
    if !(r.is_finite() && r > 0.0 && c.0.is_finite() && c.1.is_finite()) {
        return Vec::new();
    }
    (0..=SIDES)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / SIDES as f64;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
        .collect()
}

/// The rigid bar robot 1 – payload – robot 2 about every [`BAR_PERIOD`], where all three CoMs are known.
/// Two robots: the bar is the line through them and the payload between.
fn bars(steps: &[StepRecord]) -> Vec<[(f64, f64); BODIES]> {
    const _: () = assert!(ROBOTS == 2);
    bar_indices(steps, BAR_PERIOD)
        .into_iter()
        .map(|k| [xy(&steps[k], 0), xy(&steps[k], PAYLOAD), xy(&steps[k], 1)])
        .filter(|bar| bar.iter().all(|p| p.0.is_finite() && p.1.is_finite()))
        .collect()
}

/// Indices of the first tick at or after each multiple of `period` from the first tick's time.
fn bar_indices(steps: &[StepRecord], period: f64) -> Vec<usize> {
    let mut next = f64::NEG_INFINITY;
    let mut picked = Vec::new();
    for (k, s) in steps.iter().enumerate().filter(|(_, s)| s.t.is_finite()) {
        if s.t >= next {
            picked.push(k);
            next = if next.is_finite() {
                next + period
            } else {
                s.t + period
            };
            // A gap in the log skips the multiples it contains instead of drawing them all at once.
            while next <= s.t {
                next += period;
            }
        }
    }
    picked
}

/// The bars as black lines with the three CoMs dotted.
fn draw_bars<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    bars: &[[(f64, f64); BODIES]],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart.draw_series(bars.iter().map(|bar| PathElement::new(bar.to_vec(), BAR_STYLE)))?;
    chart.draw_series(bars.iter().flatten().map(|&p| Circle::new(p, 4, BAR_DOT_STYLE)))?;
    Ok(())
}

/// Success rates against a swept parameter.
struct RateFigure<'a> {
    title: &'a str,
    x_label: &'a str,
    series: &'a [(String, Vec<(f64, f64)>)],
}

impl Figure for RateFigure<'_> {
    fn size(&self) -> (u32, u32) {
        RATE_FIGURE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let area = titled(root, self.title)?;
        let curves: Vec<Curve> = self
            .series
            .iter()
            .zip(CYCLE.iter().cycle())
            .map(|((label, points), &color)| {
                let mut sorted = points.clone();
                sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
                Curve {
                    markers: true,
                    ..Curve::solid(label, color, 3, sorted)
                }
            })
            .collect();
        let items: Vec<LegendItem> = curves.iter().filter_map(Curve::legend_item).collect();
        let points = || curves.iter().flat_map(|c| c.points.iter().copied());
        let x = padded_span(points().map(|p| p.0), 0.04);
        let legend_px = legend_box(&items)?;
        let mut chart = fitted_chart(&area, |px| {
            (
                x.clone(),
                room_for_legend(points(), &x, &RATE_RANGE, legend_px, px),
            )
        })?;
        draw_mesh(&mut chart, self.x_label, "success rate", percent_label)?;
        for curve in &curves {
            draw_curve(&mut chart, curve)?;
        }
        draw_legend(&mut chart, &items, points())
    }
}

/// The maximal runs of consecutive finite points: a NaN in a log is a gap, not a zero.
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|p| !(p.0.is_finite() && p.1.is_finite()))
        .filter(|run| !run.is_empty())
        .map(<[_]>::to_vec)
        .collect()
}

/// Angles (rad) to degrees without the ±180° jumps of wrapping, so that a turn reads as one curve.
fn unwrap_degrees(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut previous: Option<f64> = None;
    let mut offset = 0.0;
    points
        .iter()
        .map(|&(t, a)| {
            if !a.is_finite() {
                return (t, f64::NAN);
            }
            if let Some(p) = previous {
                offset -= std::f64::consts::TAU * ((a - p) / std::f64::consts::TAU).round();
            }
            previous = Some(a);
            (t, (a + offset).to_degrees())
        })
        .collect()
}

/// Range of the finite `values` widened by `pad` of its length on each side. Without finite values it is
/// [0, 1]; a constant gets a span around it, since plotters cannot map an empty range.
fn padded_span(values: impl IntoIterator<Item = f64>, pad: f64) -> Range<f64> {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return 0.0..1.0;
    }
    let span = hi - lo;
    if span <= 1e-9 * lo.abs().max(hi.abs()).max(1.0) {
        let half = (0.1 * lo.abs()).max(0.5);
        return lo - half..hi + half;
    }
    lo - pad * span..hi + pad * span
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::ObstacleInfo;

    /// A team driving 6 m along x and swerving around two obstacles, 60 Hz, with a push on the payload.
    fn synthetic_run(n: usize) -> (RunHeader, Vec<StepRecord>) {
        let header = RunHeader {
            scenario: "unit-test swerve".into(),
            ts: 0.05,
            d_thr: 0.7,
            obstacles: vec![
                ObstacleInfo {
                    xy: [2.5, 0.5],
                    radius: 0.3,
                },
                ObstacleInfo {
                    xy: [4.5, -0.6],
                    radius: 0.25,
                },
            ],
            start_xy: [0.0, 0.0],
            goal_xy: [6.0, 0.0],
            pushes: vec![PushWindow {
                t0: 2.0,
                t1: 2.4,
                body: "payload".into(),
                force: [0.0, 40.0, 0.0],
            }],
            payload_truth: None,
        };
        let dt = 1.0 / 60.0;
        let centre = |t: f64| {
            let x = 6.0 * t / ((n.max(2) - 1) as f64 * dt);
            let bump = |c: f64, a: f64| a * (-((x - c) / 0.7).powi(2)).exp();
            (x, bump(2.5, -0.45) + bump(4.5, 0.4))
        };
        let steps = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let (p, q) = (centre(t), centre(t + dt));
                let yaw = (q.1 - p.1).atan2(q.0 - p.0);
                let mut x = [[0.0; 12]; 3];
                for (b, offset) in [(0, 0.55), (1, -0.55), (2, 0.0)] {
                    x[b][0] = p.0 + offset * yaw.cos();
                    x[b][1] = p.1 + offset * yaw.sin();
                    x[b][2] = if b == 2 { 0.45 } else { 0.3 };
                    // The robots' yaws swing about the bar's (their hips turn under the mount).
                    x[b][5] = yaw + [0.15, -0.15, 0.0][b] * (2.0 * t).sin();
                    x[b][6] = (q.0 - p.0) / dt;
                    x[b][7] = (q.1 - p.1) / dt;
                }
                let mut x_ref = x;
                for body in &mut x_ref {
                    body[6] = 6.0 / ((n.max(2) - 1) as f64 * dt);
                    body[7] = 0.0;
                    body[5] = 0.0;
                }
                let stance = (k / 12) % 2 == 0;
                let contact = [[stance, !stance, !stance, stance]; 2];
                let mut grf = [[[0.0; 3]; 4]; 2];
                for r in 0..2 {
                    for leg in 0..4 {
                        if contact[r][leg] {
                            grf[r][leg] = [
                                2.0 * (t * 3.0).sin(),
                                1.0,
                                75.0 + 10.0 * (t * 5.0 + leg as f64).sin(),
                            ];
                        }
                    }
                }
                let lam = |s: f64| {
                    [
                        3.0 * (t + s).sin(),
                        2.0 * (t + s).cos(),
                        25.0 + s,
                        0.5 * t.sin(),
                        -0.4 * t.cos(),
                    ]
                };
                let h = header
                    .obstacles
                    .iter()
                    .map(|o| {
                        let d = |b: usize| (x[b][0] - o.xy[0]).hypot(x[b][1] - o.xy[1]) - header.d_thr;
                        [d(0), d(1), d(2)]
                    })
                    .collect();
                StepRecord {
                    t,
                    x,
                    x_meas: x,
                    x_ref,
                    plan_p: vec![[[p.0, p.1, 0.3]; 3]; 4],
                    grf,
                    contact,
                    lambda: [lam(0.0), lam(1.0)],
                    lambda_plant: [lam(0.1), lam(1.1)],
                    h,
                    solve_ms: 4.0,
                    iterations: 6,
                    status: "converged".into(),
                    relaxed_rows: 0,
                    mount_error: 1e-4,
                    trunk_z: None,
                    tau_max: None,
                    tau_demand: None,
                    joint_margin: None,
                    payload_estimate: None,
                }
            })
            .collect();
        (header, steps)
    }

    /// One line of a rate plot, as `write_rate_plot` takes it.
    type RateSeries = (String, Vec<(f64, f64)>);

    const FIGURES: [&str; 5] = ["layout", "velocity", "yaw", "forces", "barrier"];

    /// Where the tests write: a fresh temporary directory, or `$TANDEM_PLOT_DIR/<case>` to keep the
    /// figures for looking at them.
    fn out_dir(case: &str) -> (Option<tempfile::TempDir>, PathBuf) {
        match std::env::var_os("TANDEM_PLOT_DIR") {
            Some(root) => (None, PathBuf::from(root).join(case)),
            None => {
                let tmp = tempfile::tempdir().expect("tempdir");
                let path = tmp.path().to_path_buf();
                (Some(tmp), path)
            }
        }
    }

    /// The width and height in a PNG's IHDR chunk, after checking the signature.
    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).expect("read png");
        assert!(bytes.len() > 24, "{} is too short", path.display());
        assert_eq!(
            &bytes[..8],
            b"\x89PNG\r\n\x1a\n",
            "{} lacks the PNG signature",
            path.display()
        );
        assert_eq!(
            &bytes[12..16],
            b"IHDR",
            "{} does not start with IHDR",
            path.display()
        );
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        (be(16), be(20))
    }

    /// Checks the five run figures in both formats: present, of the expected size, naming the scenario.
    fn check_run_files(paths: &[PathBuf], dir: &Path, header: &RunHeader, layout: (u32, u32)) {
        assert_eq!(paths.len(), 2 * FIGURES.len());
        for name in FIGURES {
            let size = match name {
                "layout" => layout,
                "forces" => FORCES_FIGURE,
                _ => TIME_FIGURE,
            };
            let png = dir.join(format!("{name}.png"));
            let svg = dir.join(format!("{name}.svg"));
            assert!(
                paths.contains(&png) && paths.contains(&svg),
                "{name} missing from {paths:?}"
            );
            assert_eq!(png_size(&png), size, "{}", png.display());
            let text = std::fs::read_to_string(&svg).expect("svg is text");
            assert!(text.contains("<svg"), "{} is not SVG", svg.display());
            assert!(
                text.contains(&format!("width=\"{}\"", size.0)),
                "{} has the wrong width",
                svg.display()
            );
            assert!(
                text.contains(&header.scenario),
                "{} lacks the scenario name",
                svg.display()
            );
            assert!(
                text.trim_end().ends_with("</svg>"),
                "{} is truncated",
                svg.display()
            );
        }
    }

    #[test]
    fn run_plots_are_written_as_png_and_svg_of_the_requested_size() {
        let (header, steps) = synthetic_run(420);
        let (_tmp, dir) = out_dir("run");
        let paths = write_run_plots(&dir, &header, &steps).expect("plots");
        let layout = layout_size(&layout_bounds(&header, &steps));
        assert_eq!(layout.0, LAYOUT_WIDTH);
        assert!(LAYOUT_HEIGHT.contains(&layout.1), "layout height {}", layout.1);
        check_run_files(&paths, &dir, &header, layout);
        let barrier = std::fs::read_to_string(dir.join("barrier.svg")).unwrap();
        assert!(
            barrier.contains("min h = "),
            "the barrier caption names the closest approach"
        );
    }

    #[test]
    fn degenerate_runs_plot_without_error() {
        let (header, steps) = synthetic_run(300);
        let mut nan = steps.clone();
        for s in nan.iter_mut().step_by(7) {
            s.x[0] = [f64::NAN; 12];
            s.x_ref[2][5] = f64::INFINITY;
            s.grf[1][2][2] = f64::NAN;
            s.lambda[0][3] = f64::NAN;
            s.h[1][2] = f64::NAN;
        }
        nan[5].t = f64::NAN;
        let mut all_nan = steps[..20].to_vec();
        all_nan.iter_mut().for_each(|s| s.x = [[f64::NAN; 12]; 3]);
        let no_obstacles = RunHeader {
            obstacles: Vec::new(),
            pushes: Vec::new(),
            ..header.clone()
        };
        let mut obstacle_free = steps.clone();
        obstacle_free.iter_mut().for_each(|s| s.h.clear());
        let constant = vec![steps[0].clone(); 50];
        let cases: [(&str, &RunHeader, &[StepRecord]); 6] = [
            ("empty", &header, &[]),
            ("one-step", &header, &steps[..1]),
            ("nan", &header, &nan),
            ("all-nan", &header, &all_nan),
            ("no-obstacles", &no_obstacles, &obstacle_free),
            ("constant", &header, &constant),
        ];
        for (case, header, steps) in cases {
            let (_tmp, dir) = out_dir(case);
            let paths = write_run_plots(&dir, header, steps).unwrap_or_else(|e| panic!("{case}: {e:#}"));
            check_run_files(&paths, &dir, header, layout_size(&layout_bounds(header, steps)));
        }
    }

    #[test]
    fn layout_has_equal_metres_per_pixel_along_x_and_y() {
        ensure_font().unwrap();
        for bounds in [
            (0.0..12.0, -1.0..1.5),
            (-1.0..1.0, -5.0..5.0),
            (3.0..4.0, 3.0..4.0),
        ] {
            let size = layout_size(&(bounds.clone()));
            let mut buffer = vec![0u8; (size.0 * size.1 * 3) as usize];
            let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
            let chart = layout_chart(&root, &bounds, (0, 0), &[]).unwrap();
            let (x, y) = (chart.x_range(), chart.y_range());
            assert!(
                x.start <= bounds.0.start && x.end >= bounds.0.end,
                "{x:?} cuts {bounds:?}"
            );
            assert!(
                y.start <= bounds.1.start && y.end >= bounds.1.end,
                "{y:?} cuts {bounds:?}"
            );
            let at = |p: (f64, f64)| chart.backend_coord(&p);
            let (o, ex, ey) = (
                at((x.start, y.start)),
                at((x.start + 1.0, y.start)),
                at((x.start, y.start + 1.0)),
            );
            let (px_x, px_y) = (f64::from(ex.0 - o.0), f64::from(o.1 - ey.1));
            assert!(px_x > 10.0, "{px_x} px per metre");
            assert!(
                (px_x - px_y).abs() <= 0.01 * px_x + 1.0,
                "{px_x} vs {px_y} px per metre for {bounds:?}"
            );
        }
    }

    #[test]
    fn layout_height_follows_the_scene_within_bounds() {
        let (w, h) = layout_overhead();
        let square = layout_size(&(0.0..1.0, 0.0..1.0));
        assert_eq!(
            square,
            (LAYOUT_WIDTH, (LAYOUT_WIDTH - w + h).min(LAYOUT_HEIGHT.end))
        );
        assert_eq!(layout_size(&(0.0..100.0, 0.0..1.0)).1, LAYOUT_HEIGHT.start);
        assert_eq!(layout_size(&(0.0..1.0, 0.0..100.0)).1, LAYOUT_HEIGHT.end);
        let medium = layout_size(&(0.0..10.0, 0.0..5.0)).1;
        assert!(
            LAYOUT_HEIGHT.start < medium && medium < LAYOUT_HEIGHT.end,
            "{medium}"
        );
    }

    #[test]
    fn rate_plots_are_written_for_normal_and_degenerate_series() {
        let (_tmp, dir) = out_dir("rates");
        let sweep = |f: fn(f64) -> f64| (0..8).map(|i| (10.0 * i as f64, f(i as f64))).collect::<Vec<_>>();
        let cases: Vec<(&str, Vec<RateSeries>)> = vec![
            (
                "push_sweep_d0.5",
                vec![
                    ("with CBF".into(), sweep(|i| 1.0 - 0.02 * i)),
                    ("without CBF".into(), sweep(|i| (0.9 - 0.15 * i).max(0.0))),
                    (
                        "with gaps".into(),
                        sweep(|i| if i == 3.0 { f64::NAN } else { 0.5 }),
                    ),
                ],
            ),
            ("no-series", vec![]),
            ("empty-series", vec![("nothing".into(), vec![])]),
            ("one-point", vec![("single".into(), vec![(2.0, 1.0)])]),
            (
                "all-nan",
                vec![("nan".into(), vec![(f64::NAN, 0.5), (1.0, f64::NAN)])],
            ),
        ];
        for (name, series) in cases {
            let stem = dir.join(name);
            let paths = write_rate_plot(&stem, &format!("success rate {name}"), "push force (N)", &series)
                .unwrap_or_else(|e| panic!("{name}: {e:#}"));
            let png = dir.join(format!("{name}.png"));
            let svg = dir.join(format!("{name}.svg"));
            assert_eq!(paths, vec![png.clone(), svg.clone()]);
            assert_eq!(png_size(&png), RATE_FIGURE);
            let text = std::fs::read_to_string(&svg).unwrap();
            assert!(
                text.contains("<svg") && text.contains(&format!("success rate {name}")),
                "{name}"
            );
        }
    }

    #[test]
    fn spans_are_never_empty_and_skip_non_finite_values() {
        assert_eq!(padded_span([], 0.1), 0.0..1.0);
        assert_eq!(padded_span([f64::NAN, f64::INFINITY], 0.1), 0.0..1.0);
        assert_eq!(padded_span([2.0, f64::NAN, 4.0], 0.5), 1.0..5.0);
        for c in [0.0, 3.0, -250.0, 1e-12] {
            let r = padded_span([c, c, c], 0.1);
            assert!(r.start < c && c < r.end, "{c}: {r:?}");
        }
        assert_eq!(padded_span([1.0, 7.0, 3.0], 0.0), 1.0..7.0);
    }

    #[test]
    fn non_finite_samples_break_lines() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 3.0),
            (f64::NAN, 0.0),
            (f64::NAN, 1.0),
        ];
        assert_eq!(
            finite_runs(&pts),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]
        );
        assert!(finite_runs(&[]).is_empty());
    }

    #[test]
    fn lines_are_cut_at_sharp_turns_on_screen() {
        let px = |p: &(f64, f64)| (p.0 as i32, p.1 as i32);
        // A spike down and back up, with a repeated pixel at its tip: cut at the tip only.
        let spike = [
            (0.0, 0.0),
            (1.0, 0.0),
            (2.0, 80.0),
            (2.2, 80.0),
            (3.0, 0.0),
            (4.0, -20.0),
        ];
        let pieces = pieces_without_sharp_turns(&spike, px);
        assert_eq!(pieces, vec![&spike[..3], &spike[2..]]);
        // Right angles and gentle bends stay one piece; so do a lone sample and an empty run.
        let bends = [(0.0, 0.0), (5.0, 0.0), (5.0, 5.0), (10.0, 9.0), (20.0, 10.0)];
        assert_eq!(pieces_without_sharp_turns(&bends, px), vec![&bends[..]]);
        assert_eq!(pieces_without_sharp_turns(&bends[..1], px), vec![&bends[..1]]);
        assert_eq!(
            pieces_without_sharp_turns(&[], px).concat(),
            Vec::<(f64, f64)>::new()
        );
    }

    #[test]
    fn yaw_is_unwrapped_across_pi() {
        let pi = std::f64::consts::PI;
        let raw = [
            (0.0, pi - 0.1),
            (1.0, -pi + 0.1),
            (2.0, f64::NAN),
            (3.0, -pi + 0.3),
            (4.0, pi - 0.1),
        ];
        let deg: Vec<f64> = unwrap_degrees(&raw).iter().map(|p| p.1).collect();
        let expect = [180.0 - 5.73, 180.0 + 5.73, f64::NAN, 180.0 + 17.19, 180.0 - 5.73];
        for (d, e) in deg.iter().zip(expect) {
            assert!(d.is_nan() && e.is_nan() || (d - e).abs() < 0.01, "{deg:?}");
        }
    }

    #[test]
    fn bars_are_about_one_period_apart() {
        let (_, steps) = synthetic_run(400);
        let picked = bar_indices(&steps, 1.0);
        let times: Vec<f64> = picked.iter().map(|&k| steps[k].t).collect();
        assert_eq!(times.len(), 7, "{times:?}");
        for (i, t) in times.iter().enumerate() {
            assert!((t - i as f64).abs() < 1.0 / 60.0 + 1e-9, "{times:?}");
        }
        assert!(bar_indices(&[], 1.0).is_empty());
    }

    #[test]
    fn legend_goes_where_the_data_is_not() {
        let (x, y) = (0.0..10.0, 0.0..10.0);
        let corner =
            |pts: &[(f64, f64)]| quietest_corner(pts.iter().copied(), &x, &y, (200, 100), (1000, 500));
        assert_eq!(corner(&[]), (SeriesLabelPosition::UpperRight, 0));
        assert_eq!(corner(&[(9.5, 9.5)]), (SeriesLabelPosition::UpperLeft, 0));
        assert_eq!(
            corner(&[(9.5, 9.5), (0.5, 9.5)]),
            (SeriesLabelPosition::LowerRight, 0)
        );
        let three = [(9.5, 9.5), (0.5, 9.5), (9.5, 0.5), (f64::NAN, 0.5)];
        assert_eq!(corner(&three), (SeriesLabelPosition::LowerLeft, 0));
        // A point in the middle is in no corner; one in every corner leaves none free.
        assert_eq!(corner(&[(5.0, 5.0)]), (SeriesLabelPosition::UpperRight, 0));
        assert_eq!(corner(&[(9.5, 9.5), (0.5, 9.5), (9.5, 0.5), (0.5, 0.5)]).1, 1);
    }

    #[test]
    fn a_full_plot_is_raised_to_free_a_strip_for_the_legend() {
        let (x, y, legend, area) = (0.0..10.0, 0.0..10.0, (200, 100), (1000, 500));
        let busy: Vec<(f64, f64)> = (0..=100)
            .flat_map(|i| [(0.1 * i as f64, 0.0), (0.1 * i as f64, 10.0)])
            .collect();
        let raised = room_for_legend(busy.iter().copied(), &x, &y, legend, area);
        assert_eq!(raised.start, y.start);
        assert!(raised.end > y.end, "{raised:?}");
        assert_eq!(
            quietest_corner(busy.iter().copied(), &x, &raised, legend, area).1,
            0,
            "{raised:?}"
        );
        let quiet = [(5.0, 5.0)];
        assert_eq!(
            room_for_legend(quiet.iter().copied(), &x, &y, legend, area),
            y,
            "nothing to make room for"
        );
        assert_eq!(
            room_for_legend(busy.iter().copied(), &x, &y, (0, 0), area),
            y,
            "no legend"
        );
    }
}
