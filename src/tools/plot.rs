//! Figures: simulated trajectories and 2-D pictures of certified regions, as SVG and PNG.
//!
//! Every figure is written twice, `<stem>.svg` and `<stem>.png` (800×500 pixels), each one
//! atomically (temporary file in the same directory, fsync, rename; see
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

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::certify::output::{replace_atomically_with, write_atomic};
use crate::tools::simulate::Trajectory;

/// Figure size in pixels (SVG and PNG).
pub const FIGURE_SIZE: (u32, u32) = (800, 500);

/// At most this many series get a legend entry (the rest are drawn but unlabelled).
pub const MAX_LEGEND_ENTRIES: usize = 12;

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
const INSIDE_COLOUR: RGBColor = RGBColor(190, 218, 245);
const OUTSIDE_COLOUR: RGBColor = RGBColor(244, 244, 244);
const BOX_COLOUR: RGBColor = RGBColor(20, 20, 20);
const MESH_COLOUR: RGBColor = RGBColor(230, 230, 230);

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
        let root = SVGBackend::with_string(&mut svg, FIGURE_SIZE).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    write_atomic(&with_extension_appended(stem, "svg"), svg.as_bytes())?;

    // The bitmap backend picks the image format from the extension: keep ".png" last.
    replace_atomically_with(
        &with_extension_appended(stem, "png"),
        ".png",
        |tmp: &Path| -> Result<(), PlotError> {
            let root = BitMapBackend::new(tmp, FIGURE_SIZE).into_drawing_area();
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
        let (x0, x1) = self.x_range;
        let (y0, y1) = self.y_range;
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
        for (k, name) in self.names.iter().enumerate() {
            let c = colour(k);
            let points = self
                .traj
                .t
                .iter()
                .zip(&self.traj.x)
                .map(|(&t, x)| (t, x[k]));
            for (s, seg) in finite_segments(points).into_iter().enumerate() {
                let anno = chart
                    .draw_series(LineSeries::new(seg, c.stroke_width(2)))
                    .map_err(draw_err)?;
                if s == 0 && k < MAX_LEGEND_ENTRIES {
                    // The last entry says how many states the legend leaves out (and which).
                    let label =
                        if k + 1 == MAX_LEGEND_ENTRIES && self.names.len() > MAX_LEGEND_ENTRIES {
                            let rest = &self.names[MAX_LEGEND_ENTRIES..];
                            let mut list = rest[0].clone();
                            if rest.len() > 1 {
                                list = format!("{list} … {}", rest[rest.len() - 1]);
                            }
                            format!("{name}  (+{} more: {list})", rest.len())
                        } else {
                            name.clone()
                        };
                    anno.label(label).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(2))
                    });
                }
            }
        }
        if !self.names.is_empty() {
            draw_legend(&mut chart)?;
        }
        Ok(())
    }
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
    let fig = TrajectoryFigure {
        title,
        names,
        traj,
        x_range: axis_range(t_lo, t_hi, 0.0)?,
        y_range: axis_range(y_lo, y_hi, 0.05)?,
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

fn check_axis(name: &str, c: &[f64]) -> Result<(), PlotError> {
    if c.is_empty() {
        return invalid(format!("region grid: {name} is empty"));
    }
    if let Some(v) = c.iter().find(|v| !v.is_finite()) {
        return invalid(format!("region grid: {name} contains {v}"));
    }
    if let Some(k) = c.windows(2).position(|w| w[1] <= w[0]) {
        return invalid(format!(
            "region grid: {name} is not strictly increasing at index {}",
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
            chart
                .draw_series(self.inside.iter().map(|&(x0, x1, y0, y1)| {
                    Rectangle::new([(x0, y0), (x1, y1)], INSIDE_COLOUR.filled())
                }))
                .map_err(draw_err)?
                .label("certified region")
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 22, y + 6)], INSIDE_COLOUR.filled())
                });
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
        for (k, (name, segs)) in self.contours.iter().enumerate() {
            let c = colour(k);
            for (s, seg) in segs.iter().enumerate() {
                let anno = chart
                    .draw_series(LineSeries::new(seg.iter().copied(), c.stroke_width(2)))
                    .map_err(draw_err)?;
                if s == 0 && k < MAX_LEGEND_ENTRIES {
                    anno.label(*name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(2))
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
/// The grid cells of `grid` are filled (light blue inside the region, light grey outside);
/// `box_outline = Some([x_min, x_max, y_min, y_max])` adds a black rectangle (e.g. the
/// verification box); each entry of `contours` is a labelled polyline (e.g. a simulated
/// trajectory, or the boundary of the largest inner ball), broken at non-finite points.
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
    box_outline: Option<[f64; 4]>,
    contours: &[(String, Vec<(f64, f64)>)],
) -> Result<(), PlotError> {
    check_axis("x", &grid.x)?;
    check_axis("y", &grid.y)?;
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
        grid_extent,
        box_outline,
        contours,
        x_range: axis_range(x_lo, x_hi, 0.02)?,
        y_range: axis_range(y_lo, y_hi, 0.02)?,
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
        let svg = fs::read_to_string(with_extension_appended(stem, "svg")).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(60)]);
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("<text"), "the SVG has text");
        let png = fs::read(with_extension_appended(stem, "png")).unwrap();
        assert!(png.len() > 5000, "png has {} bytes", png.len());
        assert!(png.starts_with(PNG_MAGIC));
        // IHDR: width and height are big-endian u32 at bytes 16..24.
        assert_eq!(&png[16..20], &800u32.to_be_bytes());
        assert_eq!(&png[20..24], &500u32.to_be_bytes());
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
            let r = plot_region(&dir.path().join("bad"), "b", "x", "y", g, None, &[]);
            assert!(matches!(r, Err(PlotError::InvalidInput(_))), "{g:?}");
        }
        let r = plot_region(
            &dir.path().join("bad"),
            "b",
            "x",
            "y",
            &single,
            Some([0.0, f64::INFINITY, 0.0, 1.0]),
            &[],
        );
        assert!(matches!(r, Err(PlotError::InvalidInput(_))));
        only_files(
            dir.path(),
            &["empty.svg", "empty.png", "single.svg", "single.png"],
        );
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
