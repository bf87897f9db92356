//! Figures: simulated trajectories and 2-D pictures of certified regions, as SVG and PNG.
//!
//! Every figure is written twice, `<stem>.svg` and `<stem>.png` (800×500 pixels unless a
//! function says otherwise: multi-panel figures are larger), each one atomically (temporary file in the same directory, fsync, rename; see
//! [`crate::certify::output::write_atomic`]). The two files are independent: if the PNG fails after
//! the SVG was written, the SVG stays.
//!
//! Text in the PNG is rendered with the embedded DejaVu Sans font (`assets/DejaVuSans.ttf`,
//! licence in `assets/DejaVuSans-LICENSE.txt`), registered once under the family name
//! `"sans-serif"`; without a registered font plotters cannot lay out text at all.

use std::fmt;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};

use crate::certify::output::{replace_atomically_with, write_atomic};
use crate::tools::simulate::Trajectory;

/// Default figure size in pixels (SVG and PNG); multi-panel figures are larger.
pub const FIGURE_SIZE: (u32, u32) = (800, 500);

/// At most this many series get a legend entry (the rest are drawn but unlabelled).
pub const MAX_LEGEND_ENTRIES: usize = 12;

/// Multi-panel figures ([`plot_heatmaps`], [`plot_trajectory_panels`]) take at most this many
/// panels.
pub const MAX_PANELS: usize = 16;

/// Series with more points than this are thinned (per-bucket min/max) before drawing.
const MAX_POINTS_PER_SERIES: usize = 4000;

const FONT: &str = "sans-serif";
static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Line colours (the "tab10" palette), cycled.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
/// Light enough that every [`PALETTE`] colour stays readable on it (contours drawn over the
/// region), still distinctly bluer than [`OUTSIDE_COLOUR`].
const INSIDE_COLOUR: RGBColor = RGBColor(222, 235, 250);
const OUTSIDE_COLOUR: RGBColor = RGBColor(244, 244, 244);
const BOX_COLOUR: RGBColor = RGBColor(20, 20, 20);
const MESH_COLOUR: RGBColor = RGBColor(230, 230, 230);
/// Heat-map cells whose value is not finite.
const NON_FINITE_COLOUR: RGBColor = RGBColor(150, 150, 150);
/// A viridis-like sequential ramp (9 samples of matplotlib's viridis), low to high.
const SEQUENTIAL_RAMP: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 45, 123),
    (59, 82, 139),
    (44, 114, 142),
    (33, 144, 140),
    (39, 173, 129),
    (93, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];
/// A diverging ramp: blue (most negative), white (0, the middle sample), red (most positive).
const DIVERGING_RAMP: [(u8, u8, u8); 7] = [
    (33, 102, 172),
    (103, 169, 207),
    (209, 229, 240),
    (255, 255, 255),
    (253, 219, 199),
    (239, 138, 98),
    (178, 24, 43),
];

/// Why a figure could not be produced.
#[derive(Debug)]
pub enum PlotError {
    /// Writing a file failed.
    Io(io::Error),
    /// The input cannot be drawn (message says why); nothing was written.
    InvalidInput(String),
    /// The embedded font could not be registered.
    Font(String),
    /// plotters failed while drawing.
    Draw(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::Io(e) => write!(f, "writing figure: {e}"),
            PlotError::InvalidInput(m) => write!(f, "cannot plot: {m}"),
            PlotError::Font(m) => write!(f, "font: {m}"),
            PlotError::Draw(m) => write!(f, "drawing figure: {m}"),
        }
    }
}

impl std::error::Error for PlotError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PlotError::Io(e) => Some(e),
            _ => None,
        }
    }
}

impl From<io::Error> for PlotError {
    fn from(e: io::Error) -> Self {
        PlotError::Io(e)
    }
}

fn draw_err<E: fmt::Display>(e: E) -> PlotError {
    PlotError::Draw(e.to_string())
}

fn invalid<T>(m: String) -> Result<T, PlotError> {
    Err(PlotError::InvalidInput(m))
}

/// Registers the embedded font with plotters exactly once (thread-safe).
fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            register_font(FONT, FontStyle::Normal, DEJAVU_SANS)
                .map_err(|_| "the embedded DejaVuSans.ttf is not a usable font".to_string())
        })
        .clone()
        .map_err(PlotError::Font)
}

/// A 2-D sampling of a region: `inside[i][j]` says whether the grid point `(x[i], y[j])`
/// belongs to the region. Each point is drawn as the cell around it (edges half-way to the
/// neighbouring points). `x` and `y` must be finite and strictly increasing.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RegionGrid {
    /// Grid abscissae, strictly increasing.
    pub x: Vec<f64>,
    /// Grid ordinates, strictly increasing.
    pub y: Vec<f64>,
    /// `inside[i][j]` for the point `(x[i], y[j])`; `x.len()` rows of `y.len()` entries.
    pub inside: Vec<Vec<bool>>,
}

/// Something that can draw itself on any plotters backend.
trait Figure {
    /// Width and height in pixels of both files.
    fn size(&self) -> (u32, u32) {
        FIGURE_SIZE
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>;
}

fn with_extension_appended(stem: &Path, ext: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

/// Writes `<stem>.svg` and `<stem>.png`, each atomically.
fn render<F: Figure>(stem: &Path, fig: &F) -> Result<(), PlotError> {
    ensure_font()?;
    if stem.file_name().is_none() {
        return invalid(format!("{}: not a file path stem", stem.display()));
    }

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, fig.size()).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    write_atomic(&with_extension_appended(stem, "svg"), svg.as_bytes())?;

    // The bitmap backend picks the image format from the extension: keep ".png" last.
    replace_atomically_with(
        &with_extension_appended(stem, "png"),
        ".png",
        |tmp: &Path| -> Result<(), PlotError> {
            let root = BitMapBackend::new(tmp, fig.size()).into_drawing_area();
            fig.draw(&root)?;
            root.present().map_err(draw_err)?;
            Ok(())
        },
    )
}

/// A closed interval grown to a drawable, padded axis range.
fn axis_range(lo: f64, hi: f64, pad_frac: f64) -> Result<(f64, f64), PlotError> {
    if !(lo.is_finite() && hi.is_finite()) || lo > hi {
        return invalid(format!("no finite data range (got [{lo}, {hi}])"));
    }
    let span = hi - lo;
    if !span.is_finite() {
        return invalid(format!("data range [{lo}, {hi}] is too wide to plot"));
    }
    let scale = lo.abs().max(hi.abs());
    let (lo, hi) = if span <= 1e-12 * scale || span == 0.0 {
        let pad = if scale > 0.0 { 0.1 * scale } else { 1.0 };
        (lo - pad, hi + pad)
    } else {
        (lo - pad_frac * span, hi + pad_frac * span)
    };
    if !(lo.is_finite() && hi.is_finite()) {
        return invalid("data range is too wide to plot".to_string());
    }
    Ok((lo, hi))
}

/// Splits a polyline at non-finite points into finite pieces, thinning long pieces.
fn finite_segments(points: impl Iterator<Item = (f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    let mut segs = Vec::new();
    let mut cur = Vec::new();
    for p in points {
        if p.0.is_finite() && p.1.is_finite() {
            cur.push(p);
        } else if !cur.is_empty() {
            segs.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        segs.push(cur);
    }
    segs.into_iter().map(thin).collect()
}

/// Keeps the first and last point and, per bucket, the minimum and maximum (in order), so the
/// envelope of a long series survives.
fn thin(seg: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    if seg.len() <= MAX_POINTS_PER_SERIES {
        return seg;
    }
    let buckets = MAX_POINTS_PER_SERIES / 2 - 1;
    let size = seg.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(MAX_POINTS_PER_SERIES);
    out.push(seg[0]);
    for chunk in seg.chunks(size) {
        let (mut imin, mut imax) = (0, 0);
        for (k, p) in chunk.iter().enumerate() {
            if p.1 < chunk[imin].1 {
                imin = k;
            }
            if p.1 > chunk[imax].1 {
                imax = k;
            }
        }
        let (a, b) = (imin.min(imax), imin.max(imax));
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    if let Some(&last) = seg.last() {
        out.push(last);
    }
    out
}

/// Strips trailing zeros (and a trailing point) from a decimal mantissa.
fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// Tick label for `v` on an axis spanning `[lo, hi]`: enough digits for ~10 ticks, no
/// trailing zeros, scientific notation for very large or very small magnitudes, never `-0`.
fn tick_label(v: f64, lo: f64, hi: f64) -> String {
    let step = (hi - lo) / 10.0;
    if !(v.is_finite() && step.is_finite() && step > 0.0) {
        return format!("{v}");
    }
    if v.abs() < step * 1e-6 {
        return "0".to_string();
    }
    let mag = lo.abs().max(hi.abs());
    let s = if !(1e-3..1e5).contains(&mag) {
        let p = ((mag / step).log10().ceil() as i64 + 1).clamp(0, 10) as usize;
        let s = format!("{v:.p$e}");
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim_zeros(m)),
            None => s,
        }
    } else {
        let d = ((-step.log10()).ceil() as i64 + 1).clamp(0, 12) as usize;
        trim_zeros(&format!("{v:.d$}")).to_string()
    };
    if s.parse::<f64>() == Ok(0.0) {
        "0".to_string()
    } else {
        s
    }
}

fn colour(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

fn draw_legend<'a, DB: DrawingBackend + 'a, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
) -> Result<(), PlotError>
where
    X: plotters::coord::ranged1d::Ranged<ValueType = f64>,
    Y: plotters::coord::ranged1d::Ranged<ValueType = f64>,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.6))
        .label_font((FONT, 14))
        .draw()
        .map_err(draw_err)
}

/// Legend text of state `k` (of `names`), or `None` past [`MAX_LEGEND_ENTRIES`]: the last
/// entry says how many states the legend leaves out (and which).
fn legend_label(names: &[String], k: usize) -> Option<String> {
    let name = names.get(k)?;
    if k >= MAX_LEGEND_ENTRIES {
        return None;
    }
    if k + 1 == MAX_LEGEND_ENTRIES && names.len() > MAX_LEGEND_ENTRIES {
        let rest = &names[MAX_LEGEND_ENTRIES..];
        let mut list = rest[0].clone();
        if rest.len() > 1 {
            list = format!("{list} … {}", rest[rest.len() - 1]);
        }
        Some(format!("{name}  (+{} more: {list})", rest.len()))
    } else {
        Some(name.clone())
    }
}

type Chart2d<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart of states against time on `area`, mesh drawn; `compact` for a panel of a larger
/// figure (smaller caption and margins).
fn trajectory_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    compact: bool,
    x_range: (f64, f64),
    y_range: (f64, f64),
) -> Result<Chart2d<'a, DB>, PlotError> {
    let (caption_px, margin, x_area, y_area) = if compact {
        (16, 10, 40, 65)
    } else {
        (22, 15, 45, 70)
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, caption_px))
        .margin(margin)
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
        .map_err(draw_err)?;
    let (x0, x1) = x_range;
    let (y0, y1) = y_range;
    chart
        .configure_mesh()
        .x_label_formatter(&|v| tick_label(*v, x0, x1))
        .y_label_formatter(&|v| tick_label(*v, y0, y1))
        .x_desc("t")
        .y_desc("state")
        .light_line_style(MESH_COLOUR)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(draw_err)?;
    Ok(chart)
}

/// One line per state of `traj` (state `k` in `colour(k)`), broken at non-finite points;
/// with `legend`, the first piece of each line gets its [`legend_label`].
fn draw_states<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    names: &[String],
    traj: &Trajectory,
    legend: bool,
) -> Result<(), PlotError> {
    for k in 0..names.len() {
        let c = colour(k);
        let points = traj.t.iter().zip(&traj.x).map(|(&t, x)| (t, x[k]));
        for (s, seg) in finite_segments(points).into_iter().enumerate() {
            let anno = chart
                .draw_series(LineSeries::new(seg, c.stroke_width(2)))
                .map_err(draw_err)?;
            if let (0, true, Some(label)) = (s, legend, legend_label(names, k)) {
                anno.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(2))
                });
            }
        }
    }
    Ok(())
}

struct TrajectoryFigure<'a> {
    title: &'a str,
    names: &'a [String],
    traj: &'a Trajectory,
    x_range: (f64, f64),
    y_range: (f64, f64),
}

impl Figure for TrajectoryFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = trajectory_chart(root, self.title, false, self.x_range, self.y_range)?;
        draw_states(&mut chart, self.names, self.traj, true)?;
        if !self.names.is_empty() {
            draw_legend(&mut chart)?;
        }
        Ok(())
    }
}

/// Checks a trajectory against its state names and returns the finite data bounds
/// `[t_lo, t_hi, y_lo, y_hi]` (values at non-finite times are ignored), each pair drawable.
fn trajectory_bounds(names: &[String], traj: &Trajectory) -> Result<[f64; 4], PlotError> {
    if traj.t.len() != traj.x.len() {
        return invalid(format!(
            "trajectory has {} times but {} states",
            traj.t.len(),
            traj.x.len()
        ));
    }
    if traj.is_empty() {
        return invalid("empty trajectory".to_string());
    }
    if let Some(k) = traj.x.iter().position(|row| row.len() != names.len()) {
        return invalid(format!(
            "state {k} has {} components but {} names were given",
            traj.x[k].len(),
            names.len()
        ));
    }
    let finite_t = traj.t.iter().copied().filter(|t| t.is_finite());
    let t_lo = finite_t.clone().fold(f64::INFINITY, f64::min);
    let t_hi = finite_t.fold(f64::NEG_INFINITY, f64::max);
    let (mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (t, row) in traj.t.iter().zip(&traj.x) {
        if t.is_finite() {
            for v in row.iter().filter(|v| v.is_finite()) {
                y_lo = y_lo.min(*v);
                y_hi = y_hi.max(*v);
            }
        }
    }
    axis_range(t_lo, t_hi, 0.0)?;
    axis_range(y_lo, y_hi, 0.05)?;
    Ok([t_lo, t_hi, y_lo, y_hi])
}

/// Plots every state component of `traj` against time: `<path_stem>.svg` and
/// `<path_stem>.png` (800×500), one coloured line per state, axes labelled `t` and `state`,
/// legend with `names` (the first [`MAX_LEGEND_ENTRIES`], the last of them naming how many
/// more there are).
///
/// Non-finite values break the line; very long series are thinned (per-bucket min/max).
///
/// # Errors
/// [`PlotError::InvalidInput`] if `names` does not match the state dimension, the trajectory
/// is empty or has no finite value; otherwise I/O or drawing errors.
pub fn plot_trajectories(
    path_stem: &Path,
    title: &str,
    names: &[String],
    traj: &Trajectory,
) -> Result<(), PlotError> {
    let [t_lo, t_hi, y_lo, y_hi] = trajectory_bounds(names, traj)?;
    let fig = TrajectoryFigure {
        title,
        names,
        traj,
        x_range: axis_range(t_lo, t_hi, 0.0)?,
        y_range: axis_range(y_lo, y_hi, 0.05)?,
    };
    render(path_stem, &fig)
}

/// Rows and columns of a multi-panel figure: one column up to `max_single` panels, else two.
fn panel_layout(n: usize, max_single: usize) -> (usize, usize) {
    let cols = if n <= max_single { 1 } else { 2 };
    (n.div_ceil(cols), cols)
}

/// Prefixes an [`PlotError::InvalidInput`] message with the panel it is about.
fn in_panel<T>(k: usize, title: &str, r: Result<T, PlotError>) -> Result<T, PlotError> {
    r.map_err(|e| match e {
        PlotError::InvalidInput(m) => {
            PlotError::InvalidInput(format!("panel {k} ({title:?}): {m}"))
        }
        e => e,
    })
}

/// Draws `text` at `pos` (pixels of `area`), anchored at its left end, vertically centred.
fn draw_text_left<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    px: u32,
    pos: (i32, i32),
) -> Result<(), PlotError> {
    let style = TextStyle::from((FONT, px).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    area.draw_text(text, &style, pos).map_err(draw_err)
}

/// `text`, shortened with "…" until it is at most `max_w` pixels wide in `FONT` at `px`.
fn fit_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    px: u32,
    max_w: u32,
) -> Result<String, PlotError> {
    let style = TextStyle::from((FONT, px).into_font());
    let width = |s: &str| area.estimate_text_size(s, &style).map(|d| d.0);
    if width(text).map_err(draw_err)? <= max_w {
        return Ok(text.to_string());
    }
    let mut chars: Vec<char> = text.chars().collect();
    while !chars.is_empty() {
        chars.pop();
        let s: String = chars.iter().chain(std::iter::once(&'…')).collect();
        if width(&s).map_err(draw_err)? <= max_w {
            return Ok(s);
        }
    }
    Ok(String::new())
}

struct TrajectoryPanelsFigure<'a> {
    title: &'a str,
    names: &'a [String],
    panels: &'a [(String, &'a Trajectory)],
    x_range: (f64, f64),
    y_range: (f64, f64),
}

impl TrajectoryPanelsFigure<'_> {
    fn layout(&self) -> (usize, usize) {
        panel_layout(self.panels.len(), 2)
    }
}

impl Figure for TrajectoryPanelsFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let (rows, cols) = self.layout();
        let width = if cols == 1 { 1000 } else { 1200 };
        let height = if self.panels.len() == 1 {
            500
        } else {
            (80 + 360 * rows as u32).max(500)
        };
        (width, height)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        root.fill(&WHITE).map_err(draw_err)?;
        let body = if self.title.is_empty() {
            root.clone()
        } else {
            root.titled(self.title, (FONT, 22)).map_err(draw_err)?
        };
        // Legend column on the right, as wide as its longest entry (at most a third).
        const LEGEND_PX: u32 = 14;
        let (body_w, _) = body.dim_in_pixel();
        let max_text = (body_w / 3).saturating_sub(50).max(40);
        let mut entries = Vec::new();
        let mut text_w = 0;
        for k in 0..self.names.len() {
            if let Some(label) = legend_label(self.names, k) {
                let label = fit_text(&body, &label, LEGEND_PX, max_text)?;
                let style = TextStyle::from((FONT, LEGEND_PX).into_font());
                text_w = text_w.max(body.estimate_text_size(&label, &style).map_err(draw_err)?.0);
                entries.push((label, colour(k)));
            }
        }
        let legend_w = (text_w + 50).max(90);
        let (plots, legend) = body.split_horizontally(body_w.saturating_sub(legend_w));

        let (rows, cols) = self.layout();
        let areas = plots.split_evenly((rows, cols));
        for ((name, traj), area) in self.panels.iter().zip(&areas) {
            let mut chart = trajectory_chart(area, name, true, self.x_range, self.y_range)?;
            draw_states(&mut chart, self.names, traj, false)?;
        }

        // Entries from the top of the first panel's plotting area, boxed like draw_legend.
        let row_h = 22;
        let top = 40;
        let n = entries.len() as i32;
        if n > 0 {
            legend
                .draw(&Rectangle::new(
                    [
                        (4, top - 14),
                        (legend_w as i32 - 6, top + row_h * (n - 1) + 14),
                    ],
                    BLACK.mix(0.6),
                ))
                .map_err(draw_err)?;
        }
        for (r, (label, c)) in entries.iter().enumerate() {
            let y = top + row_h * r as i32;
            let c = *c;
            legend
                .draw(&PathElement::new(vec![(12, y), (34, y)], c.stroke_width(2)))
                .map_err(draw_err)?;
            draw_text_left(&legend, label, LEGEND_PX, (40, y))?;
        }
        Ok(())
    }
}

/// Plots several trajectories of the same states side by side, for comparison:
/// `<path_stem>.svg` and `<path_stem>.png`. Each entry of `panels` is a panel titled with its
/// `String`, one coloured line per state (the same colour for the same state in every
/// panel), axes `t` and `state`; all panels share the same time range and the same state
/// range. Panels are stacked vertically (one or two panels: 1000×500, resp. 1000×800 pixels)
/// or laid out in two columns (more than two panels: 1200 wide, 360 more pixels per row of
/// two, e.g. 1200×800 for three or four). One legend of `names`, to the right of the panels,
/// lists the first [`MAX_LEGEND_ENTRIES`] states (the last of them naming how many more there
/// are).
///
/// Non-finite values break the lines; very long series are thinned (per-bucket min/max).
///
/// # Errors
/// [`PlotError::InvalidInput`] if there are no panels or more than [`MAX_PANELS`], or if for
/// some panel (named in the message) `names` does not match the state dimension, the
/// trajectory is empty or has no finite value; otherwise I/O or drawing errors.
pub fn plot_trajectory_panels(
    path_stem: &Path,
    title: &str,
    names: &[String],
    panels: &[(String, &Trajectory)],
) -> Result<(), PlotError> {
    if panels.is_empty() {
        return invalid("no panels to plot".to_string());
    }
    if panels.len() > MAX_PANELS {
        return invalid(format!(
            "{} panels, at most {MAX_PANELS} fit in one figure",
            panels.len()
        ));
    }
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for (k, (name, traj)) in panels.iter().enumerate() {
        let [t_lo, t_hi, y_lo, y_hi] = in_panel(k, name, trajectory_bounds(names, traj))?;
        b = [
            b[0].min(t_lo),
            b[1].max(t_hi),
            b[2].min(y_lo),
            b[3].max(y_hi),
        ];
    }
    let fig = TrajectoryPanelsFigure {
        title,
        names,
        panels,
        x_range: axis_range(b[0], b[1], 0.0)?,
        y_range: axis_range(b[2], b[3], 0.05)?,
    };
    render(path_stem, &fig)
}

/// Cell edges around strictly increasing grid coordinates.
fn cell_edges(c: &[f64]) -> Vec<f64> {
    let n = c.len();
    let mut e = Vec::with_capacity(n + 1);
    if n == 1 {
        let half = 0.05 * c[0].abs().max(1.0);
        return vec![c[0] - half, c[0] + half];
    }
    e.push(c[0] - 0.5 * (c[1] - c[0]));
    for w in c.windows(2) {
        e.push(0.5 * (w[0] + w[1]));
    }
    e.push(c[n - 1] + 0.5 * (c[n - 1] - c[n - 2]));
    e
}

/// Checks grid coordinates `c` (called `name`, in `what`): at least `min_len` points, finite,
/// strictly increasing.
fn check_axis(what: &str, name: &str, c: &[f64], min_len: usize) -> Result<(), PlotError> {
    if c.is_empty() {
        return invalid(format!("{what}: {name} is empty"));
    }
    if c.len() < min_len {
        return invalid(format!(
            "{what}: {name} has {} point(s), at least {min_len} are needed",
            c.len()
        ));
    }
    if let Some(v) = c.iter().find(|v| !v.is_finite()) {
        return invalid(format!("{what}: {name} contains {v}"));
    }
    if let Some(k) = c.windows(2).position(|w| w[1] <= w[0]) {
        return invalid(format!(
            "{what}: {name} is not strictly increasing at index {}",
            k + 1
        ));
    }
    Ok(())
}

/// One filled rectangle `[x0, x1] × [y0, y1]` of grid cells.
type Cell = (f64, f64, f64, f64);

/// A labelled polyline, split into finite pieces.
type Contour<'a> = (&'a str, Vec<Vec<(f64, f64)>>);

struct RegionFigure<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    /// Runs of inside cells.
    inside: Vec<Cell>,
    /// Legend text of the inside cells (none if empty).
    fill_label: &'a str,
    /// Extent of the whole grid.
    grid_extent: Cell,
    box_outline: Option<Cell>,
    contours: Vec<Contour<'a>>,
    x_range: (f64, f64),
    y_range: (f64, f64),
}

impl Figure for RegionFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(
                self.x_range.0..self.x_range.1,
                self.y_range.0..self.y_range.1,
            )
            .map_err(draw_err)?;
        let (gx0, gx1, gy0, gy1) = self.grid_extent;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(gx0, gy0), (gx1, gy1)],
                OUTSIDE_COLOUR.filled(),
            )))
            .map_err(draw_err)?;
        if !self.inside.is_empty() {
            let anno = chart
                .draw_series(self.inside.iter().map(|&(x0, x1, y0, y1)| {
                    Rectangle::new([(x0, y0), (x1, y1)], INSIDE_COLOUR.filled())
                }))
                .map_err(draw_err)?;
            if !self.fill_label.is_empty() {
                anno.label(self.fill_label).legend(|(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 22, y + 6)], INSIDE_COLOUR.filled())
                });
            }
        }
        let (x0, x1) = self.x_range;
        let (y0, y1) = self.y_range;
        chart
            .configure_mesh()
            .x_label_formatter(&|v| tick_label(*v, x0, x1))
            .y_label_formatter(&|v| tick_label(*v, y0, y1))
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .light_line_style(MESH_COLOUR.mix(0.6))
            .bold_line_style(BLACK.mix(0.12))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()
            .map_err(draw_err)?;
        if let Some((x0, x1, y0, y1)) = self.box_outline {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)],
                    BOX_COLOUR.stroke_width(2),
                )))
                .map_err(draw_err)?
                .label("box")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], BOX_COLOUR.stroke_width(2))
                });
        }
        // Earlier contours are drawn wider, so that coinciding ones (two certificates with
        // the same region) show as nested bands instead of the last one hiding the others.
        let nc = self.contours.len() as u32;
        for (k, (name, segs)) in self.contours.iter().enumerate() {
            let c = colour(k);
            let w = 2 + 2 * (nc - 1 - k as u32).min(4);
            for (s, seg) in segs.iter().enumerate() {
                let anno = chart
                    .draw_series(LineSeries::new(seg.iter().copied(), c.stroke_width(w)))
                    .map_err(draw_err)?;
                if s == 0 && k < MAX_LEGEND_ENTRIES {
                    anno.label(*name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(w))
                    });
                }
            }
        }
        draw_legend(&mut chart)?;
        Ok(())
    }
}

/// Draws a 2-D picture of a region: `<path_stem>.svg` and `<path_stem>.png` (800×500).
///
/// The grid cells of `grid` are filled (light blue inside the region, labelled `fill_label`
/// in the legend unless it is empty; light grey outside); the fill is light enough for
/// contours in any of the ten line colours (the "tab10" palette) to stay readable over it. `box_outline = Some([x_min, x_max, y_min, y_max])` adds a black rectangle (e.g. the
/// verification box); each entry of `contours` is a labelled polyline (e.g. a simulated
/// trajectory, or the boundary of the largest inner ball), broken at non-finite points, in the
/// palette colours in turn (distinct for up to 10 contours; the first [`MAX_LEGEND_ENTRIES`]
/// are in the legend).
/// Axes are labelled `x_label`, `y_label`; the plotted range covers the grid, the box and
/// the finite contour points.
///
/// # Errors
/// [`PlotError::InvalidInput`] for an empty or non-increasing grid, `inside` of the wrong
/// shape, or a non-finite box; otherwise I/O or drawing errors.
#[allow(clippy::too_many_arguments)]
pub fn plot_region(
    path_stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    grid: &RegionGrid,
    fill_label: &str,
    box_outline: Option<[f64; 4]>,
    contours: &[(String, Vec<(f64, f64)>)],
) -> Result<(), PlotError> {
    check_axis("region grid", "x", &grid.x, 1)?;
    check_axis("region grid", "y", &grid.y, 1)?;
    if grid.inside.len() != grid.x.len() {
        return invalid(format!(
            "region grid: inside has {} rows but x has {} points",
            grid.inside.len(),
            grid.x.len()
        ));
    }
    if let Some(i) = grid.inside.iter().position(|r| r.len() != grid.y.len()) {
        return invalid(format!(
            "region grid: inside[{i}] has {} entries but y has {} points",
            grid.inside[i].len(),
            grid.y.len()
        ));
    }
    let ex = cell_edges(&grid.x);
    let ey = cell_edges(&grid.y);
    let mut inside = Vec::new();
    for (i, col) in grid.inside.iter().enumerate() {
        let mut j = 0;
        while j < col.len() {
            if col[j] {
                let j0 = j;
                while j < col.len() && col[j] {
                    j += 1;
                }
                inside.push((ex[i], ex[i + 1], ey[j0], ey[j]));
            } else {
                j += 1;
            }
        }
    }
    let grid_extent = (ex[0], ex[ex.len() - 1], ey[0], ey[ey.len() - 1]);

    let box_outline = match box_outline {
        None => None,
        Some(b) if b.iter().all(|v| v.is_finite()) => Some((
            b[0].min(b[1]),
            b[0].max(b[1]),
            b[2].min(b[3]),
            b[2].max(b[3]),
        )),
        Some(b) => return invalid(format!("box outline {b:?} is not finite")),
    };

    let contours: Vec<Contour<'_>> = contours
        .iter()
        .map(|(name, pts)| (name.as_str(), finite_segments(pts.iter().copied())))
        .collect();

    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = grid_extent;
    if let Some((a, b, c, d)) = box_outline {
        x_lo = x_lo.min(a);
        x_hi = x_hi.max(b);
        y_lo = y_lo.min(c);
        y_hi = y_hi.max(d);
    }
    for (_, segs) in &contours {
        for &(x, y) in segs.iter().flatten() {
            x_lo = x_lo.min(x);
            x_hi = x_hi.max(x);
            y_lo = y_lo.min(y);
            y_hi = y_hi.max(y);
        }
    }
    let fig = RegionFigure {
        title,
        x_label,
        y_label,
        inside,
        fill_label,
        grid_extent,
        box_outline,
        contours,
        x_range: axis_range(x_lo, x_hi, 0.02)?,
        y_range: axis_range(y_lo, y_hi, 0.02)?,
    };
    render(path_stem, &fig)
}

/// One panel of a heat map: `z[i][j]` is the value at `(x[i], y[j])`.
///
/// Each value is drawn as the cell around its grid point (edges half-way to the neighbouring
/// points). `x` and `y` must be finite and strictly increasing, with at least 2 points each;
/// `z` has `x.len()` rows of `y.len()` entries, at least one of them finite.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HeatPanel {
    /// Panel title (shown above the panel, with the minimum and maximum of `z`).
    pub title: String,
    /// Grid abscissae, strictly increasing.
    pub x: Vec<f64>,
    /// Grid ordinates, strictly increasing.
    pub y: Vec<f64>,
    /// `z[i][j]` at `(x[i], y[j])`; non-finite values are drawn grey.
    pub z: Vec<Vec<f64>>,
}

/// The colour scale of one heat-map panel.
#[derive(Debug, Clone, Copy, PartialEq)]
enum HeatScale {
    /// Values of both signs: blue negative, white 0, red positive, saturated at `±m`.
    Diverging { m: f64 },
    /// Values of one sign: the viridis-like ramp from `lo` to `hi`.
    Sequential { lo: f64, hi: f64 },
}

/// Piecewise-linear interpolation in `ramp` at `s ∈ [0, 1]` (clamped).
fn ramp_colour(ramp: &[(u8, u8, u8)], s: f64) -> RGBColor {
    let s = if s.is_nan() { 0.5 } else { s.clamp(0.0, 1.0) };
    let pos = s * (ramp.len() - 1) as f64;
    let i = (pos.floor() as usize).min(ramp.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (ramp[i], ramp[i + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + f * (f64::from(q) - f64::from(p))).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

impl HeatScale {
    /// The scale of finite values spanning `[lo, hi]`.
    fn of(lo: f64, hi: f64) -> HeatScale {
        if lo < 0.0 && hi > 0.0 {
            HeatScale::Diverging {
                m: lo.abs().max(hi),
            }
        } else {
            HeatScale::Sequential { lo, hi }
        }
    }

    /// The values at the bottom and the top of the colour bar.
    fn ends(self) -> (f64, f64) {
        match self {
            HeatScale::Diverging { m } => (-m, m),
            HeatScale::Sequential { lo, hi } => (lo, hi),
        }
    }

    /// The colour at fraction `s ∈ [0, 1]` of the colour bar, bottom to top.
    fn at_fraction(self, s: f64) -> RGBColor {
        match self {
            HeatScale::Diverging { .. } => ramp_colour(&DIVERGING_RAMP, s),
            HeatScale::Sequential { .. } => ramp_colour(&SEQUENTIAL_RAMP, s),
        }
    }

    fn colour(self, v: f64) -> RGBColor {
        if !v.is_finite() {
            return NON_FINITE_COLOUR;
        }
        let s = match self {
            HeatScale::Diverging { m } => 0.5 + 0.5 * (v / m),
            HeatScale::Sequential { lo, hi } if hi > lo => (v - lo) / (hi - lo),
            HeatScale::Sequential { .. } => 0.5,
        };
        self.at_fraction(s)
    }
}

/// A short label for a colour-scale value: 3 significant digits, no trailing zeros,
/// scientific notation outside [0.01, 10⁴), never `-0`.
fn short_number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v == 0.0 {
            "0".to_string()
        } else {
            format!("{v}")
        };
    }
    let a = v.abs();
    if (1e-2..1e4).contains(&a) {
        let d = (2 - a.log10().floor() as i64).clamp(0, 4) as usize;
        let s = trim_zeros(&format!("{v:.d$}")).to_string();
        if s.parse::<f64>() == Ok(0.0) {
            "0".to_string()
        } else {
            s
        }
    } else {
        let s = format!("{v:.2e}");
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim_zeros(m)),
            None => s,
        }
    }
}

/// One heat-map panel, ready to draw.
struct HeatPanelDraw {
    caption: String,
    x_range: (f64, f64),
    y_range: (f64, f64),
    /// Runs of cells of one colour.
    cells: Vec<(Cell, RGBColor)>,
    scale: HeatScale,
}

struct HeatmapFigure<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    panels: Vec<HeatPanelDraw>,
}

impl HeatmapFigure<'_> {
    fn layout(&self) -> (usize, usize) {
        panel_layout(self.panels.len(), 1)
    }
}

/// Width of the colour bar column beside each heat-map panel.
const COLOUR_BAR_AREA: u32 = 85;

impl Figure for HeatmapFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let (rows, cols) = self.layout();
        let width = if cols == 1 { 800 } else { 1000 };
        (width, (100 + 400 * rows as u32).max(500))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        root.fill(&WHITE).map_err(draw_err)?;
        let body = if self.title.is_empty() {
            root.clone()
        } else {
            root.titled(self.title, (FONT, 22)).map_err(draw_err)?
        };
        let areas = body.split_evenly(self.layout());
        for (p, area) in self.panels.iter().zip(&areas) {
            let (w, _) = area.dim_in_pixel();
            let (plot_area, bar_area) = area.split_horizontally(w.saturating_sub(COLOUR_BAR_AREA));
            let caption = fit_text(
                &plot_area,
                &p.caption,
                15,
                plot_area.dim_in_pixel().0.saturating_sub(10),
            )?;
            let mut chart = ChartBuilder::on(&plot_area)
                .caption(caption, (FONT, 15))
                .margin(8)
                .x_label_area_size(40)
                .y_label_area_size(62)
                .build_cartesian_2d(p.x_range.0..p.x_range.1, p.y_range.0..p.y_range.1)
                .map_err(draw_err)?;
            let ((x0, x1), (y0, y1)) = (p.x_range, p.y_range);
            chart
                .configure_mesh()
                .disable_mesh()
                .x_label_formatter(&|v| tick_label(*v, x0, x1))
                .y_label_formatter(&|v| tick_label(*v, y0, y1))
                .x_labels(6)
                .y_labels(6)
                .x_desc(self.x_label)
                .y_desc(self.y_label)
                .label_style((FONT, 13))
                .axis_desc_style((FONT, 14))
                .draw()
                .map_err(draw_err)?;
            chart
                .draw_series(
                    p.cells
                        .iter()
                        .map(|&((a, b, c, d), col)| Rectangle::new([(a, c), (b, d)], col.filled())),
                )
                .map_err(draw_err)?;

            // Colour bar, as tall as the plotting area, labelled at its ends (and at 0).
            let (_, plot_y) = chart.plotting_area().get_pixel_range();
            let base_y = bar_area.get_base_pixel().1;
            let (top, bottom) = (plot_y.start - base_y, plot_y.end - base_y);
            let (bx0, bx1) = (6, 22);
            let steps = 64;
            let h = (bottom - top).max(1);
            for s in 0..steps {
                let ya = top + h * s / steps;
                let yb = top + h * (s + 1) / steps;
                let frac = 1.0 - (f64::from(s) + 0.5) / f64::from(steps);
                bar_area
                    .draw(&Rectangle::new(
                        [(bx0, ya), (bx1, yb)],
                        p.scale.at_fraction(frac).filled(),
                    ))
                    .map_err(draw_err)?;
            }
            bar_area
                .draw(&Rectangle::new([(bx0, top), (bx1, bottom)], BLACK.mix(0.6)))
                .map_err(draw_err)?;
            let (lo, hi) = p.scale.ends();
            draw_text_left(&bar_area, &short_number(hi), 12, (bx1 + 4, top + 6))?;
            draw_text_left(&bar_area, &short_number(lo), 12, (bx1 + 4, bottom - 6))?;
            if let HeatScale::Diverging { .. } = p.scale {
                draw_text_left(&bar_area, "0", 12, (bx1 + 4, (top + bottom) / 2))?;
            }
        }
        Ok(())
    }
}

/// Draws heat maps: `<path_stem>.svg` and `<path_stem>.png`, one panel per entry of `panels`,
/// in two columns (`ceil(n / 2)` rows; a single panel fills the figure). Sizes: 800×500 for one
/// panel, 1000×500 for two, then 400 more pixels per row (1000×900 for three or four panels).
///
/// Each panel has its own colour scale, shown as a colour bar labelled at its ends: if its
/// finite values take both signs, a diverging map centred at 0 (blue negative, white 0, red
/// positive, saturated at ± max |z|); otherwise a viridis-like ramp from min to max.
/// Non-finite cells are grey. Each panel's caption is its title followed by the minimum and
/// maximum of its finite values. Axes are labelled `x_label` and `y_label`.
///
/// # Errors
/// [`PlotError::InvalidInput`] if there are no panels or more than [`MAX_PANELS`], or if a
/// panel (named in the message) has `x` or `y` with fewer than 2 points, not finite or not
/// strictly increasing, `z` of the wrong shape, or no finite value; otherwise I/O or drawing
/// errors.
pub fn plot_heatmaps(
    path_stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    panels: &[HeatPanel],
) -> Result<(), PlotError> {
    if panels.is_empty() {
        return invalid("no heat-map panels to plot".to_string());
    }
    if panels.len() > MAX_PANELS {
        return invalid(format!(
            "{} heat-map panels, at most {MAX_PANELS} fit in one figure",
            panels.len()
        ));
    }
    let mut draws = Vec::with_capacity(panels.len());
    for (k, p) in panels.iter().enumerate() {
        let what = format!("heat-map panel {k} ({:?})", p.title);
        check_axis(&what, "x", &p.x, 2)?;
        check_axis(&what, "y", &p.y, 2)?;
        if p.z.len() != p.x.len() {
            return invalid(format!(
                "{what}: z has {} rows but x has {} points",
                p.z.len(),
                p.x.len()
            ));
        }
        if let Some(i) = p.z.iter().position(|r| r.len() != p.y.len()) {
            return invalid(format!(
                "{what}: z[{i}] has {} entries but y has {} points",
                p.z[i].len(),
                p.y.len()
            ));
        }
        let finite = p.z.iter().flatten().copied().filter(|v| v.is_finite());
        if finite.clone().next().is_none() {
            return invalid(format!("{what}: z has no finite value"));
        }
        let lo = finite.clone().fold(f64::INFINITY, f64::min);
        let hi = finite.fold(f64::NEG_INFINITY, f64::max);
        let ex = cell_edges(&p.x);
        let ey = cell_edges(&p.y);
        if ex.iter().chain(&ey).any(|e| !e.is_finite()) {
            return invalid(format!("{what}: grid is too wide to plot"));
        }
        let x_range = in_panel(k, &p.title, axis_range(ex[0], ex[ex.len() - 1], 0.0))?;
        let y_range = in_panel(k, &p.title, axis_range(ey[0], ey[ey.len() - 1], 0.0))?;
        let scale = HeatScale::of(lo, hi);
        let mut cells = Vec::new();
        for (i, col) in p.z.iter().enumerate() {
            let mut j = 0;
            while j < col.len() {
                let c = scale.colour(col[j]);
                let j0 = j;
                while j < col.len() && scale.colour(col[j]) == c {
                    j += 1;
                }
                cells.push(((ex[i], ex[i + 1], ey[j0], ey[j]), c));
            }
        }
        let range = format!("min {}, max {}", short_number(lo), short_number(hi));
        let caption = if p.title.is_empty() {
            range
        } else {
            format!("{}  ({range})", p.title)
        };
        draws.push(HeatPanelDraw {
            caption,
            x_range,
            y_range,
            cells,
            scale,
        });
    }
    let fig = HeatmapFigure {
        title,
        x_label,
        y_label,
        panels: draws,
    };
    render(path_stem, &fig)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::simulate::{simulate, SimOptions};
    use std::fs;

    const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

    fn check_files(stem: &Path) {
        check_files_sized(stem, FIGURE_SIZE);
    }

    fn check_files_sized(stem: &Path, (width, height): (u32, u32)) {
        let svg = fs::read_to_string(with_extension_appended(stem, "svg")).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(60)]);
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("<text"), "the SVG has text");
        let png = fs::read(with_extension_appended(stem, "png")).unwrap();
        assert!(png.len() > 5000, "png has {} bytes", png.len());
        assert!(png.starts_with(PNG_MAGIC));
        // IHDR: width and height are big-endian u32 at bytes 16..24.
        assert_eq!(&png[16..20], &width.to_be_bytes());
        assert_eq!(&png[20..24], &height.to_be_bytes());
    }

    fn only_files(dir: &Path, want: &[&str]) {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let mut want: Vec<String> = want.iter().map(|s| s.to_string()).collect();
        want.sort();
        assert_eq!(names, want, "no temporary files left behind");
    }

    fn damped_pair() -> Trajectory {
        let rhs = |_t: f64, x: &[f64], dx: &mut [f64]| {
            dx[0] = x[1];
            dx[1] = -4.0 * x[0] - 0.6 * x[1] + 0.2 * x[2];
            dx[2] = -0.5 * x[2] - 0.3 * x[0] * x[0];
        };
        let opts = SimOptions {
            t_end: 12.0,
            output_dt: 0.02,
            ..SimOptions::default()
        };
        simulate(rhs, &[1.0, 0.0, -0.5], &opts).unwrap()
    }

    #[test]
    fn trajectories_write_svg_and_png_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("traj");
        let traj = damped_pair();
        let names = vec!["δ₁ (rad)".to_string(), "ω₁".to_string(), "v₂".to_string()];
        plot_trajectories(&stem, "Microgrid: ẋ = f(x), x(0) ∈ Ω_c", &names, &traj).unwrap();
        check_files(&stem);
        // Overwriting works and leaves no temporary files.
        plot_trajectories(&stem, "again", &names, &traj).unwrap();
        check_files(&stem);
        only_files(dir.path(), &["traj.svg", "traj.png"]);
    }

    #[test]
    fn trajectories_edge_cases() {
        let dir = tempfile::tempdir().unwrap();
        // Constant series, a NaN gap, many series, a long series.
        let n = 20;
        let len = 10_000;
        let traj = Trajectory {
            t: (0..len).map(|k| k as f64 * 1e-3).collect(),
            x: (0..len)
                .map(|k| {
                    (0..n)
                        .map(|i| {
                            if i == 0 {
                                1.0
                            } else if i == 1 && (4000..4100).contains(&k) {
                                f64::NAN
                            } else {
                                (k as f64 * 1e-3 * (i as f64)).sin() / (i as f64)
                            }
                        })
                        .collect()
                })
                .collect(),
        };
        let names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
        let stem = dir.path().join("many");
        plot_trajectories(&stem, "twenty states", &names, &traj).unwrap();
        check_files(&stem);
        // A single point, all zero.
        let one = Trajectory {
            t: vec![0.0],
            x: vec![vec![0.0]],
        };
        plot_trajectories(&dir.path().join("one"), "", &["x".to_string()], &one).unwrap();
        check_files(&dir.path().join("one"));
        // Extreme but finite magnitudes.
        for (k, scale) in [1e-300, 1e-9, 1e12, 1e200].into_iter().enumerate() {
            let tr = Trajectory {
                t: vec![0.0, 1e6, 2e6],
                x: vec![vec![scale], vec![-2.0 * scale], vec![1.5 * scale]],
            };
            let stem = dir.path().join(format!("scale{k}"));
            plot_trajectories(&stem, "scale", &["x".to_string()], &tr).unwrap();
            check_files(&stem);
        }
        // Bad inputs are errors, and write nothing.
        let bad_names = plot_trajectories(&dir.path().join("bad"), "t", &[], &one);
        assert!(matches!(bad_names, Err(PlotError::InvalidInput(_))));
        let empty = plot_trajectories(&dir.path().join("bad"), "t", &[], &Trajectory::default());
        assert!(matches!(empty, Err(PlotError::InvalidInput(_))));
        let nan = Trajectory {
            t: vec![0.0, 1.0],
            x: vec![vec![f64::NAN], vec![f64::INFINITY]],
        };
        let r = plot_trajectories(&dir.path().join("bad"), "t", &["x".to_string()], &nan);
        assert!(matches!(r, Err(PlotError::InvalidInput(_))));
        let huge = Trajectory {
            t: vec![0.0, 1.0],
            x: vec![vec![-f64::MAX], vec![f64::MAX]],
        };
        let r = plot_trajectories(&dir.path().join("bad"), "t", &["x".to_string()], &huge);
        assert!(matches!(r, Err(PlotError::InvalidInput(_))));
        let missing = dir.path().join("no/such/dir/fig");
        let r = plot_trajectories(&missing, "t", &["x".to_string()], &one);
        assert!(matches!(r, Err(PlotError::Io(_))));
        let mut want = vec!["many.svg", "many.png", "one.svg", "one.png"];
        let scaled: Vec<String> = (0..4)
            .flat_map(|k| [format!("scale{k}.svg"), format!("scale{k}.png")])
            .collect();
        want.extend(scaled.iter().map(String::as_str));
        only_files(dir.path(), &want);
    }

    fn ellipse_grid(n: usize) -> RegionGrid {
        let x: Vec<f64> = (0..n)
            .map(|i| -2.0 + 4.0 * i as f64 / (n - 1) as f64)
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|j| -1.5 + 3.0 * j as f64 / (n - 1) as f64)
            .collect();
        let inside = x
            .iter()
            .map(|&a| {
                y.iter()
                    .map(|&b| a * a + 0.5 * a * b + 2.0 * b * b <= 2.0)
                    .collect()
            })
            .collect();
        RegionGrid { x, y, inside }
    }

    #[test]
    fn region_writes_svg_and_png_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("region");
        let grid = ellipse_grid(81);
        let traj = damped_pair();
        let path: Vec<(f64, f64)> = traj.x.iter().map(|x| (x[0], x[1] / 2.0)).collect();
        let ball: Vec<(f64, f64)> = (0..=100)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 100.0;
                (0.9 * a.cos(), 0.9 * a.sin())
            })
            .collect();
        let contours = vec![
            ("trajectory from (1, 0)".to_string(), path),
            ("largest inner ball".to_string(), ball),
        ];
        plot_region(
            &stem,
            "Certified region Ω_c = {V ≤ c}",
            "δ₁ (rad)",
            "ω₁ (rad/s)",
            &grid,
            "Ω_c",
            Some([-1.8, 1.8, -1.2, 1.2]),
            &contours,
        )
        .unwrap();
        check_files(&stem);
        only_files(dir.path(), &["region.svg", "region.png"]);
        // Run-length merging keeps the SVG small: one rectangle per column run, not per cell.
        let svg = fs::read_to_string(with_extension_appended(&stem, "svg")).unwrap();
        assert!(svg.matches("<rect").count() < 81 * 3, "too many rectangles");
    }

    #[test]
    fn region_edge_cases() {
        let dir = tempfile::tempdir().unwrap();
        // Nothing inside, no box, no contours; a single-point grid.
        let mut grid = ellipse_grid(5);
        for col in &mut grid.inside {
            col.iter_mut().for_each(|b| *b = false);
        }
        plot_region(
            &dir.path().join("empty"),
            "none",
            "x",
            "y",
            &grid,
            "",
            None,
            &[],
        )
        .unwrap();
        check_files(&dir.path().join("empty"));
        let single = RegionGrid {
            x: vec![0.0],
            y: vec![0.0],
            inside: vec![vec![true]],
        };
        let gap = vec![(
            "gap".to_string(),
            vec![(0.0, 0.0), (f64::NAN, 1.0), (0.5, 0.5)],
        )];
        plot_region(
            &dir.path().join("single"),
            "1",
            "x",
            "y",
            &single,
            "inside",
            None,
            &gap,
        )
        .unwrap();
        check_files(&dir.path().join("single"));
        // Invalid grids are errors.
        let bad = [
            RegionGrid::default(),
            RegionGrid {
                x: vec![1.0, 0.0],
                y: vec![0.0],
                inside: vec![vec![true], vec![false]],
            },
            RegionGrid {
                x: vec![0.0, 1.0],
                y: vec![0.0],
                inside: vec![vec![true]],
            },
            RegionGrid {
                x: vec![0.0, 1.0],
                y: vec![0.0, f64::NAN],
                inside: vec![vec![true, true]; 2],
            },
            RegionGrid {
                x: vec![0.0, 1.0],
                y: vec![0.0, 1.0],
                inside: vec![vec![true], vec![true, false]],
            },
        ];
        for g in &bad {
            let r = plot_region(&dir.path().join("bad"), "b", "x", "y", g, "in", None, &[]);
            assert!(matches!(r, Err(PlotError::InvalidInput(_))), "{g:?}");
        }
        let r = plot_region(
            &dir.path().join("bad"),
            "b",
            "x",
            "y",
            &single,
            "in",
            Some([0.0, f64::INFINITY, 0.0, 1.0]),
            &[],
        );
        assert!(matches!(r, Err(PlotError::InvalidInput(_))));
        only_files(
            dir.path(),
            &["empty.svg", "empty.png", "single.svg", "single.png"],
        );
    }

    fn relative_luminance(c: RGBColor) -> f64 {
        let lin = |v: u8| {
            let v = f64::from(v) / 255.0;
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        };
        0.2126 * lin(c.0) + 0.7152 * lin(c.1) + 0.0722 * lin(c.2)
    }

    fn contrast(a: RGBColor, b: RGBColor) -> f64 {
        let (la, lb) = (relative_luminance(a), relative_luminance(b));
        (la.max(lb) + 0.05) / (la.min(lb) + 0.05)
    }

    fn hex(c: RGBColor) -> String {
        format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2)
    }

    /// Whether the SVG has a text element saying exactly `t`.
    fn has_text(svg: &str, t: &str) -> bool {
        svg.contains(&format!(">\n{t}\n</text>"))
    }

    fn message(r: Result<(), PlotError>) -> String {
        match r {
            Err(PlotError::InvalidInput(m)) => m,
            other => panic!("expected InvalidInput, got {other:?}"),
        }
    }

    #[test]
    fn region_fill_label_and_ten_contours() {
        // The fill is light: every palette colour keeps some contrast on it (the olive and
        // cyan of tab10 are the weakest, ~2 even on white), and it is lighter than before.
        for &c in &PALETTE {
            assert!(contrast(c, INSIDE_COLOUR) > 1.6, "{c:?} on the fill");
        }
        assert!(relative_luminance(INSIDE_COLOUR) > 0.75);
        assert_ne!(INSIDE_COLOUR, OUTSIDE_COLOUR);

        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("levels");
        let grid = ellipse_grid(61);
        let contours: Vec<(String, Vec<(f64, f64)>)> = (0..10)
            .map(|k| {
                let r = 0.2 + 0.17 * k as f64;
                let pts = (0..=120)
                    .map(|i| {
                        let a = i as f64 * std::f64::consts::TAU / 120.0;
                        (r * a.cos(), 0.7 * r * a.sin())
                    })
                    .collect();
                (format!("level set {k}"), pts)
            })
            .collect();
        plot_region(
            &stem,
            "ten level sets",
            "x",
            "y",
            &grid,
            "Omega_c of certificate A",
            None,
            &contours,
        )
        .unwrap();
        check_files(&stem);
        let svg = fs::read_to_string(with_extension_appended(&stem, "svg")).unwrap();
        assert!(
            has_text(&svg, "Omega_c of certificate A"),
            "fill label in the legend"
        );
        assert!(!svg.contains("certified region"), "no implicit fill label");
        for (k, c) in PALETTE.iter().enumerate() {
            assert!(
                has_text(&svg, &format!("level set {k}")),
                "legend entry {k}"
            );
            assert!(
                svg.contains(&format!("stroke=\"{}\"", hex(*c))),
                "contour {k} drawn in {}",
                hex(*c)
            );
        }
        let distinct: std::collections::HashSet<_> = (0..10).map(colour).collect();
        assert_eq!(distinct.len(), 10, "10 contours, 10 colours");
        assert!(svg.contains(&hex(INSIDE_COLOUR)));
        only_files(dir.path(), &["levels.svg", "levels.png"]);
    }

    fn heat_panel(title: &str, nx: usize, ny: usize, f: impl Fn(f64, f64) -> f64) -> HeatPanel {
        let x: Vec<f64> = (0..nx)
            .map(|i| -1.0 + 2.0 * i as f64 / (nx - 1) as f64)
            .collect();
        let y: Vec<f64> = (0..ny).map(|j| 3.0 * j as f64 / (ny - 1) as f64).collect();
        let z = x
            .iter()
            .map(|&a| y.iter().map(|&b| f(a, b)).collect())
            .collect();
        HeatPanel {
            title: title.to_string(),
            x,
            y,
            z,
        }
    }

    #[test]
    fn heatmaps_write_svg_and_png_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let panels = vec![
            heat_panel("dV/dt, both signs", 60, 50, |a, b| {
                (3.0 * a).sin() * b.cos()
            }),
            heat_panel("margin ≤ 0", 40, 30, |a, b| -0.32 * a * a * b / 3.0),
            heat_panel("with holes", 30, 30, |a, b| {
                if a > 0.5 && b < 1.0 {
                    f64::NAN
                } else if a < -0.8 {
                    f64::INFINITY
                } else {
                    1e6 * (1.0 + a * b)
                }
            }),
            heat_panel("constant", 5, 4, |_, _| 2.5),
        ];
        let stem = dir.path().join("heat4");
        plot_heatmaps(&stem, "Lie derivative on (δ₁, ω₁)", "δ₁", "ω₁", &panels).unwrap();
        check_files_sized(&stem, (1000, 900));
        let svg = fs::read_to_string(with_extension_appended(&stem, "svg")).unwrap();
        for p in &panels {
            assert!(svg.contains(&p.title), "panel title {}", p.title);
        }
        assert!(svg.contains("min -0.32, max 0"), "min and max of a panel");
        assert!(
            svg.contains(&hex(NON_FINITE_COLOUR)),
            "non-finite cells are grey"
        );
        assert!(svg.contains("#FFFFFF"), "white at 0 in the diverging map");
        assert!(
            svg.contains(&hex(ramp_colour(&SEQUENTIAL_RAMP, 1.0))),
            "sequential top"
        );
        // Overwriting, and the other layouts.
        plot_heatmaps(&stem, "again", "x", "y", &panels).unwrap();
        check_files_sized(&stem, (1000, 900));
        plot_heatmaps(&dir.path().join("heat1"), "", "x", "y", &panels[..1]).unwrap();
        check_files_sized(&dir.path().join("heat1"), (800, 500));
        plot_heatmaps(&dir.path().join("heat2"), "two", "x", "y", &panels[..2]).unwrap();
        check_files_sized(&dir.path().join("heat2"), (1000, 500));
        plot_heatmaps(&dir.path().join("heat3"), "three", "x", "y", &panels[..3]).unwrap();
        check_files_sized(&dir.path().join("heat3"), (1000, 900));
        only_files(
            dir.path(),
            &[
                "heat4.svg",
                "heat4.png",
                "heat1.svg",
                "heat1.png",
                "heat2.svg",
                "heat2.png",
                "heat3.svg",
                "heat3.png",
            ],
        );
    }

    #[test]
    fn heatmaps_invalid_input() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("bad");
        let good = heat_panel("good", 3, 3, |a, b| a + b);
        let plot = |panels: &[HeatPanel]| plot_heatmaps(&stem, "t", "x", "y", panels);
        assert!(message(plot(&[])).contains("no heat-map panels"));
        let many = vec![good.clone(); MAX_PANELS + 1];
        assert!(message(plot(&many)).contains("at most"));
        let with = |f: &dyn Fn(&mut HeatPanel)| {
            let mut p = good.clone();
            p.title = "broken".to_string();
            f(&mut p);
            vec![good.clone(), p]
        };
        let cases: Vec<(Vec<HeatPanel>, &str)> = vec![
            (
                with(&|p| {
                    p.x.truncate(1);
                    p.z.truncate(1);
                }),
                "x has 1 point(s)",
            ),
            (with(&|p| p.y.clear()), "y is empty"),
            (
                with(&|p| p.y[1] = p.y[0]),
                "y is not strictly increasing at index 1",
            ),
            (with(&|p| p.x[2] = f64::NAN), "x contains NaN"),
            (
                with(&|p| p.z.pop().map(drop).unwrap_or(())),
                "z has 2 rows but x has 3",
            ),
            (
                with(&|p| p.z[1].push(0.0)),
                "z[1] has 4 entries but y has 3",
            ),
            (
                with(&|p| p.z.iter_mut().flatten().for_each(|v| *v = f64::NAN)),
                "z has no finite value",
            ),
            (
                with(&|p| p.x = vec![-f64::MAX, 0.0, f64::MAX]),
                "too wide to plot",
            ),
        ];
        for (panels, want) in &cases {
            let m = message(plot(panels));
            assert!(m.contains("heat-map panel 1 (\"broken\")"), "{m}");
            assert!(m.contains(want), "{m} (want {want})");
        }
        only_files(dir.path(), &[]);
    }

    #[test]
    fn heat_colour_scales() {
        let d = HeatScale::of(-2.0, 1.0);
        assert_eq!(d, HeatScale::Diverging { m: 2.0 });
        assert_eq!(d.ends(), (-2.0, 2.0));
        assert_eq!(d.colour(0.0), RGBColor(255, 255, 255));
        let (b, r) = (d.colour(-2.0), d.colour(2.0));
        assert!(b.2 > b.0, "negative is blue: {b:?}");
        assert!(r.0 > r.2, "positive is red: {r:?}");
        assert_eq!(d.colour(-1e9), b, "saturates");
        assert_eq!(d.colour(f64::NAN), NON_FINITE_COLOUR);
        assert_eq!(d.colour(f64::NEG_INFINITY), NON_FINITE_COLOUR);
        // One sign only (0 included): sequential from min to max.
        let s = HeatScale::of(-3.0, 0.0);
        assert_eq!(s, HeatScale::Sequential { lo: -3.0, hi: 0.0 });
        assert_eq!(s.colour(-3.0), RGBColor(68, 1, 84));
        assert_eq!(s.colour(0.0), RGBColor(253, 231, 37));
        let mid = s.colour(-1.5);
        assert_eq!(mid, RGBColor(33, 144, 140));
        // Constant panel: the middle of the ramp.
        assert_eq!(HeatScale::of(5.0, 5.0).colour(5.0), mid);
        for k in 0..=100 {
            let c = ramp_colour(&SEQUENTIAL_RAMP, k as f64 / 100.0);
            assert_ne!(c, NON_FINITE_COLOUR);
        }
        assert_eq!(short_number(0.0), "0");
        assert_eq!(short_number(-0.32), "-0.32");
        assert_eq!(short_number(2.5), "2.5");
        assert_eq!(short_number(1234.5), "1234");
        assert_eq!(short_number(-3.2e-4), "-3.2e-4");
        assert_eq!(short_number(1.5e12), "1.5e12");
        assert_eq!(short_number(1.0), "1");
    }

    #[test]
    fn trajectory_panels_write_svg_and_png_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let a = damped_pair();
        let mut b = damped_pair();
        b.x.iter_mut()
            .for_each(|x| x.iter_mut().for_each(|v| *v *= 0.3));
        b.t.iter_mut().for_each(|t| *t *= 0.5);
        let names = vec!["δ₁".to_string(), "ω₁".to_string(), "v₂".to_string()];
        let panels = vec![
            ("true network".to_string(), &a),
            ("linearised network".to_string(), &b),
        ];
        let stem = dir.path().join("cmp");
        plot_trajectory_panels(&stem, "Comparison", &names, &panels).unwrap();
        check_files_sized(&stem, (1000, 800));
        let svg = fs::read_to_string(with_extension_appended(&stem, "svg")).unwrap();
        for (title, _) in &panels {
            assert!(svg.contains(title.as_str()), "panel title {title}");
        }
        for (k, n) in names.iter().enumerate() {
            assert!(has_text(&svg, n), "legend entry {n}");
            // Same state, same colour, in both panels (plus the legend sample).
            let stroke = format!("stroke=\"{}\"", hex(colour(k)));
            assert!(
                svg.matches(&stroke).count() >= 3,
                "state {k} in both panels"
            );
        }
        plot_trajectory_panels(&stem, "again", &names, &panels).unwrap();
        check_files_sized(&stem, (1000, 800));
        plot_trajectory_panels(&dir.path().join("p1"), "", &names, &panels[..1]).unwrap();
        check_files_sized(&dir.path().join("p1"), (1000, 500));

        // Three panels in two columns, many states: the legend stops at MAX_LEGEND_ENTRIES.
        let n = 20;
        let wide = Trajectory {
            t: (0..500).map(|k| k as f64 * 0.01).collect(),
            x: (0..500)
                .map(|k| (0..n).map(|i| (k as f64 * 0.01 * i as f64).sin()).collect())
                .collect(),
        };
        let many: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
        let three = vec![
            ("one".to_string(), &wide),
            ("two".to_string(), &wide),
            ("three".to_string(), &wide),
        ];
        let stem3 = dir.path().join("p3");
        plot_trajectory_panels(&stem3, "three", &many, &three).unwrap();
        check_files_sized(&stem3, (1200, 800));
        let svg = fs::read_to_string(with_extension_appended(&stem3, "svg")).unwrap();
        assert!(has_text(&svg, "x10"));
        assert!(svg.contains("(+8 more"), "the last entry counts the rest");
        assert!(!has_text(&svg, "x12"), "no entry past the limit");
        only_files(
            dir.path(),
            &["cmp.svg", "cmp.png", "p1.svg", "p1.png", "p3.svg", "p3.png"],
        );
    }

    #[test]
    fn trajectory_panels_share_ranges() {
        let a = Trajectory {
            t: vec![0.0, 1.0],
            x: vec![vec![0.0], vec![1.0]],
        };
        let b = Trajectory {
            t: vec![0.5, 3.0],
            x: vec![vec![-2.0], vec![f64::NAN]],
        };
        let names = ["x".to_string()];
        let ba = trajectory_bounds(&names, &a).unwrap();
        let bb = trajectory_bounds(&names, &b).unwrap();
        assert_eq!(ba, [0.0, 1.0, 0.0, 1.0]);
        assert_eq!(bb, [0.5, 3.0, -2.0, -2.0]);
        let dir = tempfile::tempdir().unwrap();
        let panels = vec![("a".to_string(), &a), ("b".to_string(), &b)];
        plot_trajectory_panels(&dir.path().join("s"), "s", &names, &panels).unwrap();
        check_files_sized(&dir.path().join("s"), (1000, 800));
    }

    #[test]
    fn trajectory_panels_invalid_input() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("bad");
        let good = damped_pair();
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let plot =
            |p: &[(String, &Trajectory)], n: &[String]| plot_trajectory_panels(&stem, "t", n, p);
        assert!(message(plot(&[], &names)).contains("no panels"));
        let many: Vec<(String, &Trajectory)> =
            (0..=MAX_PANELS).map(|k| (format!("{k}"), &good)).collect();
        assert!(message(plot(&many, &names)).contains("at most"));
        let two_states = Trajectory {
            t: vec![0.0, 1.0],
            x: vec![vec![0.0, 1.0], vec![1.0, 2.0]],
        };
        let nan = Trajectory {
            t: vec![0.0, 1.0],
            x: vec![vec![f64::NAN; 3], vec![f64::INFINITY; 3]],
        };
        let ragged = Trajectory {
            t: vec![0.0, 1.0],
            x: vec![vec![0.0; 3]],
        };
        let empty = Trajectory::default();
        let cases: Vec<(&Trajectory, &str)> = vec![
            (
                &two_states,
                "state 0 has 2 components but 3 names were given",
            ),
            (&nan, "no finite data range"),
            (&ragged, "trajectory has 2 times but 1 states"),
            (&empty, "empty trajectory"),
        ];
        for (bad, want) in cases {
            let panels = vec![("fine".to_string(), &good), ("broken".to_string(), bad)];
            let m = message(plot(&panels, &names));
            assert!(m.contains("panel 1 (\"broken\")"), "{m}");
            assert!(m.contains(want), "{m} (want {want})");
        }
        only_files(dir.path(), &[]);
    }

    #[test]
    fn tick_labels_are_tidy() {
        assert_eq!(tick_label(0.5, -1.5, 1.5), "0.5");
        assert_eq!(tick_label(1.0, -1.5, 1.5), "1");
        assert_eq!(tick_label(0.25, 0.0, 3.0), "0.25");
        assert_eq!(tick_label(-1e-17, -1.0, 1.0), "0");
        assert_eq!(tick_label(0.1 + 0.2, 0.0, 1.0), "0.3");
        assert_eq!(tick_label(4.0, 0.0, 12.0), "4");
        assert_eq!(tick_label(2e-7, -5e-7, 5e-7), "2e-7");
        assert_eq!(tick_label(2.5e6, 0.0, 1e7), "2.5e6");
        assert_eq!(tick_label(0.99995, 0.9999, 1.0001), "0.99995");
    }

    #[test]
    fn thinning_keeps_envelope_and_ends() {
        let seg: Vec<(f64, f64)> = (0..100_000)
            .map(|k| (k as f64, if k == 54_321 { 10.0 } else { (k as f64).sin() }))
            .collect();
        let out = thin(seg.clone());
        assert!(out.len() <= MAX_POINTS_PER_SERIES + 2);
        assert_eq!(out[0], seg[0]);
        assert_eq!(*out.last().unwrap(), *seg.last().unwrap());
        assert!(out.iter().any(|p| p.1 == 10.0), "spike survives");
        assert!(out.windows(2).all(|w| w[0].0 <= w[1].0), "time order kept");
    }
}
