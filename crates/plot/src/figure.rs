//! Figures: panels of line series or categorical strip plots, stacked vertically.
//!
//! Drawing is done by `plotters` into an in-memory RGB buffer, and the file is written with
//! `png`. `plotters` is built without any font feature (no system fonts, no font files), and
//! its own text path panics without one, so every piece of text (titles, tick labels, axis
//! names, legends, marker labels) goes through [`TextBackend`]: a thin wrapper around the bitmap
//! backend whose `draw_text` and `estimate_text_size` use the hand-written bitmap font in
//! [`font`]. Text sizes are therefore whole multiples of the glyph cell: a `plotters` font size
//! of `10·s` pixels draws the glyphs at scale `s` (see [`font::scale_for`]).

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::TextStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use backend::TextBackend;

use crate::{PlotError, Result};

/// `Err(PlotError::Figure(msg))`.
fn fail<T>(msg: String) -> Result<T> {
    Err(PlotError::Figure(msg))
}

/// A figure: a title over panels stacked vertically, all of the same width.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels (the title band and the panels share it).
    pub height: u32,
    /// Title drawn across the top (empty: none).
    pub title: String,
    /// The panels, top to bottom.
    pub panels: Vec<Panel>,
}

/// One panel of a [`Figure`]: a chart with its title, axis names and vertical markers.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Title above the chart (empty: none).
    pub title: String,
    /// Name of the x axis.
    pub x_label: String,
    /// Name of the y axis.
    pub y_label: String,
    /// What the panel shows.
    pub kind: PanelKind,
    /// Vertical markers: a dashed line at x with a short label at the top of the chart (for
    /// skill changes and events). Markers outside the x range are left out.
    pub vlines: Vec<(f64, String)>,
}

/// What a [`Panel`] shows.
#[derive(Clone, Debug)]
pub enum PanelKind {
    /// x–y line series; the axes fit the finite data (points with a non-finite coordinate are
    /// skipped and break the line).
    Lines(Vec<Series>),
    /// A categorical x axis: one column per category with its points jittered sideways and a
    /// bar at the median of its finite values (per-condition results of the experiments).
    Strip {
        /// Category names, left to right.
        categories: Vec<String>,
        /// The points; each names its category by index.
        points: Vec<StripPoint>,
    },
}

/// A named line series. Its colour is [`PALETTE`]`[i % len]` for series `i` of its panel; a
/// legend is drawn when the panel has 2 to [`MAX_LEGEND`] series.
#[derive(Clone, Debug)]
pub struct Series {
    /// Name shown in the legend.
    pub name: String,
    /// The points, in drawing order.
    pub points: Vec<(f64, f64)>,
}

/// One point of a strip panel.
#[derive(Clone, Copy, Debug)]
pub struct StripPoint {
    /// Index into the panel's categories.
    pub category: usize,
    /// The value (non-finite values are skipped).
    pub value: f64,
    /// Filled dot (e.g. a successful trial) or hollow ring (a failed one).
    pub filled: bool,
}

/// Series and category colours, in order (a Tableau-like set of 20 distinguishable colours).
pub const PALETTE: [RGBColor; 20] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(127, 127, 127),
    RGBColor(174, 199, 232),
    RGBColor(255, 187, 120),
    RGBColor(152, 223, 138),
    RGBColor(255, 152, 150),
    RGBColor(197, 176, 213),
    RGBColor(196, 156, 148),
    RGBColor(247, 182, 210),
    RGBColor(219, 219, 141),
    RGBColor(158, 218, 229),
    RGBColor(57, 59, 121),
];

/// Most series a panel may have and still get a legend.
pub const MAX_LEGEND: usize = 12;

/// Smallest figure width, and smallest height per panel, in pixels.
const MIN_WIDTH: u32 = 240;
const MIN_PANEL_HEIGHT: u32 = 120;
/// Largest image, in pixels (width × height).
const MAX_PIXELS: u64 = 64_000_000;

/// Text colour.
const INK: RGBColor = RGBColor(20, 20, 20);
/// Marker line and label colour.
const MARKER: RGBColor = RGBColor(110, 110, 110);

/// Renders `fig` and writes it to `path` as an 8-bit RGB PNG. Errors name the problem: an empty
/// or too small figure, a panel without finite data, a strip point of an unknown category, or
/// the file that could not be written.
pub fn render_png(fig: &Figure, path: &Path) -> Result<()> {
    let bytes = encode_png(fig)?;
    nestdex_data::atomic::write_atomic(path, &bytes).map_err(|e| PlotError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Renders `fig` into the bytes of an 8-bit RGB PNG file (what [`render_png`] writes).
pub fn encode_png(fig: &Figure) -> Result<Vec<u8>> {
    let rendered = render(fig)?;
    let mut bytes = Vec::new();
    let encode_err = |e: png::EncodingError| PlotError::Draw(format!("encoding the PNG: {e}"));
    {
        let mut enc = png::Encoder::new(&mut bytes, fig.width, fig.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(encode_err)?;
        writer.write_image_data(&rendered.rgb).map_err(encode_err)?;
        writer.finish().map_err(encode_err)?;
    }
    Ok(bytes)
}

/// A rendered figure: the RGB pixels and where each panel's chart landed.
struct Rendered {
    /// `height × width × 3` bytes, row-major.
    rgb: Vec<u8>,
    /// Per panel: the chart's data ranges and pixel box.
    #[cfg_attr(not(test), allow(dead_code))]
    charts: Vec<ChartBox>,
}

/// Where a panel's chart lies: data ranges and the pixel box they map onto.
#[derive(Clone, Debug)]
#[cfg_attr(not(test), allow(dead_code))]
struct ChartBox {
    /// Data x range (left to right).
    x: (f64, f64),
    /// Data y range (bottom to top).
    y: (f64, f64),
    /// Pixel columns of the plotting area, `x0..x1`.
    px: (i32, i32),
    /// Pixel rows of the plotting area, `y0..y1` (top to bottom).
    py: (i32, i32),
    /// Pixels of the data corners `(x.0, y.0)` (bottom left) and `(x.1, y.1)` (top right).
    corners: ((i32, i32), (i32, i32)),
}

#[cfg(test)]
impl ChartBox {
    /// The pixel of data point `(x, y)`, within a pixel of where plotters puts it (linear
    /// between the corners).
    fn pixel(&self, x: f64, y: f64) -> (i32, i32) {
        let ((x0, y0), (x1, y1)) = self.corners;
        let fx = (x - self.x.0) / (self.x.1 - self.x.0);
        let fy = (y - self.y.0) / (self.y.1 - self.y.0);
        (
            x0 + (fx * f64::from(x1 - x0)).round() as i32,
            y0 + (fy * f64::from(y1 - y0)).round() as i32,
        )
    }
}

/// A figure's problems, before anything is drawn.
fn check(fig: &Figure) -> Result<()> {
    let n = fig.panels.len() as u32;
    if n == 0 {
        return fail(format!("figure '{}' has no panels to draw", fig.title));
    }
    if fig.width < MIN_WIDTH || fig.height < n.saturating_mul(MIN_PANEL_HEIGHT) {
        return fail(format!(
            "figure '{}' of {}×{} pixels is too small for {n} panels (at least {MIN_WIDTH} wide and {MIN_PANEL_HEIGHT} high per panel)",
            fig.title, fig.width, fig.height
        ));
    }
    if u64::from(fig.width) * u64::from(fig.height) > MAX_PIXELS {
        return fail(format!(
            "figure '{}' of {}×{} pixels is larger than {MAX_PIXELS} pixels",
            fig.title, fig.width, fig.height
        ));
    }
    for (i, p) in fig.panels.iter().enumerate() {
        let name = || panel_name(i, p);
        match &p.kind {
            PanelKind::Lines(series) => {
                if !series.iter().flat_map(|s| &s.points).any(|p| finite(*p)) {
                    return fail(format!("{}: no finite data to plot", name()));
                }
            }
            PanelKind::Strip { categories, points } => {
                if categories.is_empty() {
                    return fail(format!("{}: a strip panel needs a category", name()));
                }
                if let Some(pt) = points.iter().find(|pt| pt.category >= categories.len()) {
                    return fail(format!(
                        "{}: a point names category {} but there are {} categories",
                        name(),
                        pt.category,
                        categories.len()
                    ));
                }
                if !points.iter().any(|pt| pt.value.is_finite()) {
                    return fail(format!("{}: no finite data to plot", name()));
                }
            }
        }
    }
    Ok(())
}

/// "panel 2 ('hand effort')" or "panel 2".
fn panel_name(i: usize, p: &Panel) -> String {
    if p.title.is_empty() {
        format!("panel {i}")
    } else {
        format!("panel {i} ('{}')", p.title)
    }
}

/// Draws `fig` into a fresh RGB buffer.
fn render(fig: &Figure) -> Result<Rendered> {
    check(fig)?;
    let mut rgb = vec![255u8; fig.width as usize * fig.height as usize * 3];
    let mut charts = Vec::with_capacity(fig.panels.len());
    {
        let backend = TextBackend {
            inner: BitMapBackend::with_buffer(&mut rgb, (fig.width, fig.height)),
        };
        let root = backend.into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let body = if fig.title.is_empty() {
            root.clone()
        } else {
            let (title, scale) = fit(&fig.title, 3, fig.width.saturating_sub(16));
            root.titled(&title, text_style(scale)).map_err(draw_err)?
        };
        let areas = body.split_evenly((fig.panels.len(), 1));
        for (panel, area) in fig.panels.iter().zip(&areas) {
            charts.push(draw_panel(panel, area)?);
        }
        root.present().map_err(draw_err)?;
    }
    Ok(Rendered { rgb, charts })
}

/// A plotters error as a [`PlotError`].
fn draw_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// The drawing area type every panel is drawn on.
type Area<'a> = DrawingArea<TextBackend<'a>, Shift>;
/// A panel's chart.
type Chart<'a, 'b> = ChartContext<'b, TextBackend<'a>, Coords>;
/// Data coordinates of every chart: f64 on both axes.
type Coords = Cartesian2d<RangedCoordf64, RangedCoordf64>;

/// Draws one (checked) panel into `area`.
fn draw_panel(panel: &Panel, area: &Area<'_>) -> Result<ChartBox> {
    let (x, y) = match &panel.kind {
        PanelKind::Lines(series) => {
            let pts = || {
                series
                    .iter()
                    .flat_map(|s| &s.points)
                    .filter(|p| finite(**p))
            };
            let x = data_range(pts().map(|p| p.0)).expect("checked");
            let y = data_range(pts().map(|p| p.1)).expect("checked");
            (widen(x, 0.0), widen(y, 0.05))
        }
        PanelKind::Strip { categories, points } => {
            let y = data_range(points.iter().map(|p| p.value)).expect("checked");
            ((-0.5, categories.len() as f64 - 0.5), widen(y, 0.08))
        }
    };
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(8)
        .margin_right(24)
        .x_label_area_size(46)
        .y_label_area_size(86);
    if !panel.title.is_empty() {
        let (title, scale) = fit(&panel.title, 2, area.dim_in_pixel().0.saturating_sub(16));
        builder.caption(title, text_style(scale));
    }
    let mut chart = builder
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(draw_err)?;

    let (x_dec, y_dec) = (decimals(x, 8), decimals(y, 6));
    let x_fmt = move |v: &f64| format_tick(*v, x_dec);
    let y_fmt = move |v: &f64| format_tick(*v, y_dec);
    let strip = matches!(panel.kind, PanelKind::Strip { .. });
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(if strip { 0 } else { 8 })
        .y_labels(6)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(text_style(1))
        .axis_desc_style(text_style(2))
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .light_line_style(RGBColor(242, 242, 242))
        .bold_line_style(RGBColor(218, 218, 218))
        .axis_style(INK);
    if strip {
        mesh.disable_x_mesh();
    }
    mesh.draw().map_err(draw_err)?;

    draw_vlines(&mut chart, &panel.vlines, x, y)?;
    match &panel.kind {
        PanelKind::Lines(series) => draw_lines(&mut chart, series)?,
        PanelKind::Strip { categories, points } => {
            draw_strip(&mut chart, area, categories, points, y)?
        }
    }

    let (px, py) = chart.plotting_area().get_pixel_range();
    Ok(ChartBox {
        x,
        y,
        px: (px.start, px.end),
        py: (py.start, py.end),
        corners: (
            chart.backend_coord(&(x.0, y.0)),
            chart.backend_coord(&(x.1, y.1)),
        ),
    })
}

/// Dashed vertical markers with staggered labels; a label that would overlap the previous one
/// on each of the label rows is left out (its line is still drawn).
fn draw_vlines(
    chart: &mut Chart<'_, '_>,
    vlines: &[(f64, String)],
    x: (f64, f64),
    y: (f64, f64),
) -> Result<()> {
    const ROWS: usize = 3;
    let mut row_end = [i32::MIN; ROWS];
    let mut visible: Vec<&(f64, String)> = vlines
        .iter()
        .filter(|(v, _)| v.is_finite() && *v >= x.0 && *v <= x.1)
        .collect();
    visible.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (v, label) in visible {
        chart
            .draw_series(DashedLineSeries::new(
                [(*v, y.0), (*v, y.1)],
                5,
                4,
                MARKER.stroke_width(1),
            ))
            .map_err(draw_err)?;
        if label.is_empty() {
            continue;
        }
        let (px, top) = chart.backend_coord(&(*v, y.1));
        let (w, h) = font::text_size(label, 1);
        let right = chart.plotting_area().get_pixel_range().0.end;
        // Right of the line, or left of it where it would run past the chart.
        let x0 = if px + 3 + w as i32 <= right {
            px + 3
        } else {
            px - 3 - w as i32
        };
        if let Some(row) = (0..ROWS).find(|&r| row_end[r] < x0) {
            row_end[row] = x0 + w as i32 + 4;
            let pos = (x0, top + 3 + row as i32 * (h as i32 + 2));
            let style = text_style(1).color(&MARKER);
            draw_text_abs(chart, label, &style, pos)?;
        }
    }
    Ok(())
}

/// Draws `text` at backend pixel `pos` (top-left anchored) on the chart's drawing area.
fn draw_text_abs(
    chart: &Chart<'_, '_>,
    text: &str,
    style: &TextStyle<'_>,
    pos: (i32, i32),
) -> Result<()> {
    let area = chart.plotting_area().strip_coord_spec();
    let (bx, by) = area.get_base_pixel();
    area.draw_text(text, style, (pos.0 - bx, pos.1 - by))
        .map_err(draw_err)
}

/// The line series (split at non-finite points) and, for 2 to [`MAX_LEGEND`] series, a legend
/// in the top-right corner of the chart.
fn draw_lines(chart: &mut Chart<'_, '_>, series: &[Series]) -> Result<()> {
    let width = if series.len() <= 6 { 2 } else { 1 };
    for (i, s) in series.iter().enumerate() {
        let style = PALETTE[i % PALETTE.len()].stroke_width(width);
        for run in s.points.split(|p| !finite(*p)) {
            match run {
                [] => {}
                [p] => {
                    chart
                        .draw_series(std::iter::once(Circle::new(*p, 1, style.filled())))
                        .map_err(draw_err)?;
                }
                _ => {
                    chart
                        .draw_series(LineSeries::new(run.iter().copied(), style))
                        .map_err(draw_err)?;
                }
            }
        }
    }
    if (2..=MAX_LEGEND).contains(&series.len()) {
        draw_legend(chart, series)?;
    }
    Ok(())
}

/// A boxed legend in the top-right corner of the chart: a colour swatch and the name per series.
fn draw_legend(chart: &Chart<'_, '_>, series: &[Series]) -> Result<()> {
    const SWATCH: i32 = 16;
    const PAD: i32 = 5;
    let (_, line_h) = font::text_size("X", 1);
    let line_h = line_h as i32 + 3;
    let text_w = series
        .iter()
        .map(|s| font::text_size(&s.name, 1).0 as i32)
        .max()
        .unwrap_or(0);
    let area = chart.plotting_area().strip_coord_spec();
    let (w, _) = area.dim_in_pixel();
    let box_w = PAD * 3 + SWATCH + text_w;
    let box_h = PAD * 2 + line_h * series.len() as i32 - 3;
    let x0 = w as i32 - box_w - 6;
    let y0 = 6;
    area.draw(&Rectangle::new(
        [(x0, y0), (x0 + box_w, y0 + box_h)],
        WHITE.mix(0.88).filled(),
    ))
    .map_err(draw_err)?;
    area.draw(&Rectangle::new(
        [(x0, y0), (x0 + box_w, y0 + box_h)],
        RGBColor(160, 160, 160).stroke_width(1),
    ))
    .map_err(draw_err)?;
    for (i, s) in series.iter().enumerate() {
        let top = y0 + PAD + i as i32 * line_h;
        let mid = top + 3;
        let colour = PALETTE[i % PALETTE.len()];
        area.draw(&Rectangle::new(
            [(x0 + PAD, mid - 1), (x0 + PAD + SWATCH, mid + 1)],
            colour.filled(),
        ))
        .map_err(draw_err)?;
        area.draw_text(&s.name, &text_style(1), (x0 + PAD * 2 + SWATCH, top))
            .map_err(draw_err)?;
    }
    Ok(())
}

/// The strip panel's contents: category names under their columns, jittered dots (filled or
/// hollow) in the category's colour, and a black bar at each category's median.
fn draw_strip(
    chart: &mut Chart<'_, '_>,
    area: &Area<'_>,
    categories: &[String],
    points: &[StripPoint],
    y: (f64, f64),
) -> Result<()> {
    let mut per_category: Vec<Vec<f64>> = vec![Vec::new(); categories.len()];
    for (i, pt) in points.iter().enumerate() {
        if !pt.value.is_finite() {
            continue;
        }
        let c = pt.category;
        let x = c as f64 + jitter(i);
        let colour = PALETTE[c % PALETTE.len()];
        let style = if pt.filled {
            colour.filled()
        } else {
            colour.stroke_width(1)
        };
        chart
            .draw_series(std::iter::once(Circle::new((x, pt.value), 3, style)))
            .map_err(draw_err)?;
        per_category[c].push(pt.value);
    }
    for (c, values) in per_category.iter_mut().enumerate() {
        if let Some(m) = median(values) {
            let c = c as f64;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(c - 0.32, m), (c + 0.32, m)],
                    INK.stroke_width(2),
                )))
                .map_err(draw_err)?;
        }
    }
    // Category names, centred under their columns, shortened to fit a column.
    let (bx, by) = area.get_base_pixel();
    let (left, _) = chart.backend_coord(&(-0.5, y.0));
    let (right, bottom) = chart.backend_coord(&(categories.len() as f64 - 0.5, y.0));
    let column_px = ((right - left) / categories.len() as i32).max(1);
    let max_chars = (column_px as usize / font::ADVANCE).max(1);
    for (c, name) in categories.iter().enumerate() {
        let label = shorten(name, max_chars);
        let (px, _) = chart.backend_coord(&(c as f64, y.0));
        let style = text_style(1).pos(Pos::new(HPos::Center, VPos::Top));
        area.draw_text(&label, &style, (px - bx, bottom - by + 6))
            .map_err(draw_err)?;
    }
    Ok(())
}

/// `text` at the largest scale up to `max_scale` at which it fits in `width` pixels; at scale 1,
/// shortened to fit.
fn fit(text: &str, max_scale: u32, width: u32) -> (String, u32) {
    match (1..=max_scale)
        .rev()
        .find(|&s| font::text_size(text, s).0 <= width)
    {
        Some(s) => (text.to_string(), s),
        None => (shorten(text, (width as usize + 1) / font::ADVANCE), 1),
    }
}

/// A deterministic sideways offset in −0.25 … 0.25 columns for point `i` (golden-ratio
/// sequence, so neighbours spread out).
fn jitter(i: usize) -> f64 {
    ((i as f64 * 0.618_033_988_75).fract() - 0.5) * 0.5
}

/// The median of finite `values` (reordered in place; `nestdex-eval`'s), `None` when empty.
fn median(values: &mut [f64]) -> Option<f64> {
    nestdex_eval::quantile::median_in_place(values).ok()
}

/// `name` cut to `max` characters, ending in `.` when cut.
fn shorten(name: &str, max: usize) -> String {
    if name.chars().count() <= max {
        name.to_string()
    } else {
        let mut s: String = name.chars().take(max.saturating_sub(1)).collect();
        s.push('.');
        s
    }
}

/// Both coordinates finite.
fn finite(p: (f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// Smallest and largest finite value, `None` when there is none.
fn data_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `(lo, hi)` padded by `frac` of its span on each side; a single value gets a span of its own.
fn widen((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let span = hi - lo;
    if span > 0.0 && span.is_finite() {
        (lo - frac * span, hi + frac * span)
    } else {
        let pad = (lo.abs() * 0.1).max(0.5);
        (lo - pad, hi + pad)
    }
}

/// Decimals that tell apart ticks about `(hi − lo) / n` apart (one more than the step needs, as
/// steps may be 2.5 × 10^k; [`format_tick`] trims the zeros).
fn decimals((lo, hi): (f64, f64), n: usize) -> usize {
    let step = (hi - lo) / n as f64;
    if !(step.is_finite() && step > 0.0) {
        return 2;
    }
    (1 - step.log10().floor() as i32).clamp(0, 9) as usize
}

/// A tick label: `v` with `dec` decimals, trailing zeros trimmed, very large or small magnitudes
/// in exponent form.
fn format_tick(v: f64, dec: usize) -> String {
    if v != 0.0 && (v.abs() >= 1e7 || dec > 6) {
        return format!("{v:.2e}");
    }
    let mut s = format!("{v:.dec$}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" { "0".into() } else { s }
}

/// A text style whose glyphs [`TextBackend`] draws at `scale`.
fn text_style(scale: u32) -> TextStyle<'static> {
    ("sans-serif", f64::from(scale) * 10.0)
        .into_font()
        .color(&INK)
}

/// [`TextBackend`]: plotters' bitmap backend with the built-in font.
mod backend {
    use plotters::prelude::{BitMapBackend, DrawingBackend};
    use plotters_backend::{
        BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
        text_anchor::{HPos, VPos},
    };

    use super::font;

    /// The bitmap backend, with text drawn from the built-in [`font`] instead of a font library.
    /// Everything else is passed straight to the wrapped [`BitMapBackend`].
    pub struct TextBackend<'a> {
        pub(super) inner: BitMapBackend<'a>,
    }

    /// Result type of [`TextBackend`]'s drawing calls.
    type DrawResult<'a> =
        Result<(), DrawingErrorKind<<BitMapBackend<'a> as DrawingBackend>::ErrorType>>;

    impl<'a> DrawingBackend for TextBackend<'a> {
        type ErrorType = <BitMapBackend<'a> as DrawingBackend>::ErrorType;

        fn get_size(&self) -> (u32, u32) {
            self.inner.get_size()
        }

        fn ensure_prepared(&mut self) -> DrawResult<'a> {
            self.inner.ensure_prepared()
        }

        fn present(&mut self) -> DrawResult<'a> {
            self.inner.present()
        }

        fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> DrawResult<'a> {
            self.inner.draw_pixel(point, color)
        }

        fn draw_line<S: BackendStyle>(
            &mut self,
            from: BackendCoord,
            to: BackendCoord,
            style: &S,
        ) -> DrawResult<'a> {
            self.inner.draw_line(from, to, style)
        }

        fn draw_rect<S: BackendStyle>(
            &mut self,
            upper_left: BackendCoord,
            bottom_right: BackendCoord,
            style: &S,
            fill: bool,
        ) -> DrawResult<'a> {
            self.inner.draw_rect(upper_left, bottom_right, style, fill)
        }

        fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
            &mut self,
            path: I,
            style: &S,
        ) -> DrawResult<'a> {
            self.inner.draw_path(path, style)
        }

        fn draw_circle<S: BackendStyle>(
            &mut self,
            center: BackendCoord,
            radius: u32,
            style: &S,
            fill: bool,
        ) -> DrawResult<'a> {
            self.inner.draw_circle(center, radius, style, fill)
        }

        fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
            &mut self,
            vert: I,
            style: &S,
        ) -> DrawResult<'a> {
            self.inner.fill_polygon(vert, style)
        }

        fn blit_bitmap(
            &mut self,
            pos: BackendCoord,
            size: (u32, u32),
            src: &[u8],
        ) -> DrawResult<'a> {
            self.inner.blit_bitmap(pos, size, src)
        }

        /// Draws `text` with the built-in font at the style's scale, honouring its anchor and its
        /// rotation (plotters rotates the y-axis name by 270°).
        fn draw_text<T: BackendTextStyle>(
            &mut self,
            text: &str,
            style: &T,
            pos: BackendCoord,
        ) -> DrawResult<'a> {
            let color = style.color();
            if color.alpha == 0.0 {
                return Ok(());
            }
            let scale = font::scale_for(style.size());
            let (w, h) = font::text_size(text, scale);
            let (w, h) = (w as i32, h as i32);
            let anchor = style.anchor();
            let dx = match anchor.h_pos {
                HPos::Left => 0,
                HPos::Center => -w / 2,
                HPos::Right => -w,
            };
            let dy = match anchor.v_pos {
                VPos::Top => 0,
                VPos::Center => -h / 2,
                VPos::Bottom => -h,
            };
            let transform = style.transform();
            let mut result = Ok(());
            font::for_each_pixel(text, scale, |x, y| {
                if result.is_ok() {
                    let (tx, ty) = transform.transform(x + dx, y + dy);
                    result = self.inner.draw_pixel((pos.0 + tx, pos.1 + ty), color);
                }
            });
            result
        }

        fn estimate_text_size<T: BackendTextStyle>(
            &self,
            text: &str,
            style: &T,
        ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
            Ok(font::text_size(text, font::scale_for(style.size())))
        }
    }
}

/// A built-in bitmap font for ASCII 32–126, drawn without any font file.
///
/// Each glyph is 5 pixels wide and 9 rows high: a 5×7 body (capitals and digits fill it,
/// lower case uses its bottom 5 rows) over 2 rows for descenders (`g j p q y , ;` and `_`). Glyphs
/// are spaced [`ADVANCE`] pixels apart; text is one line. Any other character is drawn as `?`.
pub mod font {
    /// Columns of a glyph.
    pub const WIDTH: usize = 5;
    /// Rows of a glyph (7 above the baseline, 2 below).
    pub const ROWS: usize = 9;
    /// Horizontal distance between glyph origins at scale 1.
    pub const ADVANCE: usize = WIDTH + 1;

    /// The glyph table source: each character and its 9 rows of 5 pixels, top to bottom, `#`
    /// set and `.` clear, rows separated by one space. Checked (order, size, characters) when
    /// compiling.
    const SOURCE: [(char, &str); 95] = [
        (' ', "..... ..... ..... ..... ..... ..... ..... ..... ....."),
        ('!', "..#.. ..#.. ..#.. ..#.. ..#.. ..... ..#.. ..... ....."),
        ('"', ".#.#. .#.#. .#.#. ..... ..... ..... ..... ..... ....."),
        ('#', ".#.#. .#.#. ##### .#.#. ##### .#.#. .#.#. ..... ....."),
        ('$', "..#.. .#### #.#.. .###. ..#.# ####. ..#.. ..... ....."),
        ('%', "##... ##..# ...#. ..#.. .#... #..## ...## ..... ....."),
        ('&', ".##.. #..#. #.#.. .#... #.#.# #..#. .##.# ..... ....."),
        (
            '\'',
            "..#.. ..#.. .#... ..... ..... ..... ..... ..... .....",
        ),
        ('(', "...#. ..#.. .#... .#... .#... ..#.. ...#. ..... ....."),
        (')', ".#... ..#.. ...#. ...#. ...#. ..#.. .#... ..... ....."),
        ('*', "..... ..#.. #.#.# .###. #.#.# ..#.. ..... ..... ....."),
        ('+', "..... ..#.. ..#.. ##### ..#.. ..#.. ..... ..... ....."),
        (',', "..... ..... ..... ..... ..... .##.. .##.. ..#.. .#..."),
        ('-', "..... ..... ..... ##### ..... ..... ..... ..... ....."),
        ('.', "..... ..... ..... ..... ..... .##.. .##.. ..... ....."),
        ('/', "..... ....# ...#. ..#.. .#... #.... ..... ..... ....."),
        ('0', ".###. #...# #..## #.#.# ##..# #...# .###. ..... ....."),
        ('1', "..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###. ..... ....."),
        ('2', ".###. #...# ....# ...#. ..#.. .#... ##### ..... ....."),
        ('3', "##### ...#. ..#.. ...#. ....# #...# .###. ..... ....."),
        ('4', "...#. ..##. .#.#. #..#. ##### ...#. ...#. ..... ....."),
        ('5', "##### #.... ####. ....# ....# #...# .###. ..... ....."),
        ('6', "..##. .#... #.... ####. #...# #...# .###. ..... ....."),
        ('7', "##### ....# ...#. ..#.. .#... .#... .#... ..... ....."),
        ('8', ".###. #...# #...# .###. #...# #...# .###. ..... ....."),
        ('9', ".###. #...# #...# .#### ....# ...#. .##.. ..... ....."),
        (':', "..... .##.. .##.. ..... .##.. .##.. ..... ..... ....."),
        (';', "..... .##.. .##.. ..... .##.. .##.. ..#.. .#... ....."),
        ('<', "...#. ..#.. .#... #.... .#... ..#.. ...#. ..... ....."),
        ('=', "..... ..... ##### ..... ##### ..... ..... ..... ....."),
        ('>', ".#... ..#.. ...#. ....# ...#. ..#.. .#... ..... ....."),
        ('?', ".###. #...# ....# ...#. ..#.. ..... ..#.. ..... ....."),
        ('@', ".###. #...# ....# .##.# #.#.# #.#.# .###. ..... ....."),
        ('A', ".###. #...# #...# ##### #...# #...# #...# ..... ....."),
        ('B', "####. #...# #...# ####. #...# #...# ####. ..... ....."),
        ('C', ".###. #...# #.... #.... #.... #...# .###. ..... ....."),
        ('D', "###.. #..#. #...# #...# #...# #..#. ###.. ..... ....."),
        ('E', "##### #.... #.... ####. #.... #.... ##### ..... ....."),
        ('F', "##### #.... #.... ####. #.... #.... #.... ..... ....."),
        ('G', ".###. #...# #.... #.### #...# #...# .#### ..... ....."),
        ('H', "#...# #...# #...# ##### #...# #...# #...# ..... ....."),
        ('I', ".###. ..#.. ..#.. ..#.. ..#.. ..#.. .###. ..... ....."),
        ('J', "..### ...#. ...#. ...#. ...#. #..#. .##.. ..... ....."),
        ('K', "#...# #..#. #.#.. ##... #.#.. #..#. #...# ..... ....."),
        ('L', "#.... #.... #.... #.... #.... #.... ##### ..... ....."),
        ('M', "#...# ##.## #.#.# #.#.# #...# #...# #...# ..... ....."),
        ('N', "#...# #...# ##..# #.#.# #..## #...# #...# ..... ....."),
        ('O', ".###. #...# #...# #...# #...# #...# .###. ..... ....."),
        ('P', "####. #...# #...# ####. #.... #.... #.... ..... ....."),
        ('Q', ".###. #...# #...# #...# #.#.# #..#. .##.# ..... ....."),
        ('R', "####. #...# #...# ####. #.#.. #..#. #...# ..... ....."),
        ('S', ".#### #.... #.... .###. ....# ....# ####. ..... ....."),
        ('T', "##### ..#.. ..#.. ..#.. ..#.. ..#.. ..#.. ..... ....."),
        ('U', "#...# #...# #...# #...# #...# #...# .###. ..... ....."),
        ('V', "#...# #...# #...# #...# #...# .#.#. ..#.. ..... ....."),
        ('W', "#...# #...# #...# #.#.# #.#.# #.#.# .#.#. ..... ....."),
        ('X', "#...# #...# .#.#. ..#.. .#.#. #...# #...# ..... ....."),
        ('Y', "#...# #...# .#.#. ..#.. ..#.. ..#.. ..#.. ..... ....."),
        ('Z', "##### ....# ...#. ..#.. .#... #.... ##### ..... ....."),
        ('[', ".###. .#... .#... .#... .#... .#... .###. ..... ....."),
        (
            '\\',
            "..... #.... .#... ..#.. ...#. ....# ..... ..... .....",
        ),
        (']', ".###. ...#. ...#. ...#. ...#. ...#. .###. ..... ....."),
        ('^', "..#.. .#.#. #...# ..... ..... ..... ..... ..... ....."),
        ('_', "..... ..... ..... ..... ..... ..... ..... ##### ....."),
        ('`', ".#... ..#.. ...#. ..... ..... ..... ..... ..... ....."),
        ('a', "..... ..... .###. ....# .#### #...# .#### ..... ....."),
        ('b', "#.... #.... #.##. ##..# #...# #...# ####. ..... ....."),
        ('c', "..... ..... .###. #.... #.... #...# .###. ..... ....."),
        ('d', "....# ....# .##.# #..## #...# #...# .#### ..... ....."),
        ('e', "..... ..... .###. #...# ##### #.... .###. ..... ....."),
        ('f', "..##. .#..# .#... ###.. .#... .#... .#... ..... ....."),
        ('g', "..... ..... .#### #...# #...# .#### ....# #...# .###."),
        ('h', "#.... #.... #.##. ##..# #...# #...# #...# ..... ....."),
        ('i', "..#.. ..... .##.. ..#.. ..#.. ..#.. .###. ..... ....."),
        ('j', "...#. ..... ..##. ...#. ...#. ...#. ...#. #..#. .##.."),
        ('k', "#.... #.... #..#. #.#.. ##... #.#.. #..#. ..... ....."),
        ('l', ".##.. ..#.. ..#.. ..#.. ..#.. ..#.. .###. ..... ....."),
        ('m', "..... ..... ##.#. #.#.# #.#.# #.#.# #.#.# ..... ....."),
        ('n', "..... ..... #.##. ##..# #...# #...# #...# ..... ....."),
        ('o', "..... ..... .###. #...# #...# #...# .###. ..... ....."),
        ('p', "..... ..... ####. #...# #...# ####. #.... #.... #...."),
        ('q', "..... ..... .#### #...# #...# .#### ....# ....# ....#"),
        ('r', "..... ..... #.##. ##..# #.... #.... #.... ..... ....."),
        ('s', "..... ..... .#### #.... .###. ....# ####. ..... ....."),
        ('t', ".#... .#... ###.. .#... .#... .#..# ..##. ..... ....."),
        ('u', "..... ..... #...# #...# #...# #..## .##.# ..... ....."),
        ('v', "..... ..... #...# #...# #...# .#.#. ..#.. ..... ....."),
        ('w', "..... ..... #...# #...# #.#.# #.#.# .#.#. ..... ....."),
        ('x', "..... ..... #...# .#.#. ..#.. .#.#. #...# ..... ....."),
        ('y', "..... ..... #...# #...# #...# .#### ....# #...# .###."),
        ('z', "..... ..... ##### ...#. ..#.. .#... ##### ..... ....."),
        ('{', "...#. ..#.. ..#.. .#... ..#.. ..#.. ...#. ..... ....."),
        ('|', "..#.. ..#.. ..#.. ..#.. ..#.. ..#.. ..#.. ..... ....."),
        ('}', ".#... ..#.. ..#.. ...#. ..#.. ..#.. .#... ..... ....."),
        ('~', "..... ..... .#... #.#.# ...#. ..... ..... ..... ....."),
    ];

    /// The glyphs, one row bitmask per row (bit 4 is the leftmost column), indexed by
    /// `char − 32`.
    static GLYPHS: [[u8; ROWS]; 95] = build();

    /// Parses [`SOURCE`]; a malformed or misplaced entry stops the build.
    const fn build() -> [[u8; ROWS]; 95] {
        let mut out = [[0u8; ROWS]; 95];
        let mut i = 0;
        while i < 95 {
            let (ch, rows) = SOURCE[i];
            assert!(ch as u32 == 32 + i as u32, "glyph table out of order");
            out[i] = parse(rows.as_bytes());
            i += 1;
        }
        out
    }

    /// One glyph's rows from `"#.#.. .#..."`-style text.
    const fn parse(src: &[u8]) -> [u8; ROWS] {
        assert!(
            src.len() == ROWS * ADVANCE - 1,
            "a glyph has 9 rows of 5 pixels"
        );
        let mut rows = [0u8; ROWS];
        let mut r = 0;
        while r < ROWS {
            let mut c = 0;
            while c < WIDTH {
                match src[r * ADVANCE + c] {
                    b'#' => rows[r] |= 1 << (WIDTH - 1 - c),
                    b'.' => {}
                    _ => panic!("glyph pixels are '#' or '.'"),
                }
                c += 1;
            }
            assert!(
                r + 1 == ROWS || src[r * ADVANCE + WIDTH] == b' ',
                "glyph rows are separated by one space"
            );
            r += 1;
        }
        rows
    }

    /// The glyph of `ch` (`?` for characters outside ASCII 32–126).
    pub fn glyph(ch: char) -> &'static [u8; ROWS] {
        let code = ch as u32;
        let i = if (32..127).contains(&code) {
            code - 32
        } else {
            '?' as u32 - 32
        };
        &GLYPHS[i as usize]
    }

    /// The glyph scale for a plotters font size in pixels: `size / 10`, rounded, at least 1.
    pub fn scale_for(size: f64) -> u32 {
        let s = (size / 10.0).round();
        if s.is_finite() && s >= 1.0 {
            s.min(16.0) as u32
        } else {
            1
        }
    }

    /// Width and height in pixels of `text` at `scale` (no trailing gap; the full 9-row cell).
    pub fn text_size(text: &str, scale: u32) -> (u32, u32) {
        let n = text.chars().count();
        let w = if n == 0 { 0 } else { n * ADVANCE - 1 };
        (w as u32 * scale, ROWS as u32 * scale)
    }

    /// Calls `set(x, y)` for every set pixel of `text` at `scale`, relative to the text's top-left
    /// corner.
    pub fn for_each_pixel(text: &str, scale: u32, mut set: impl FnMut(i32, i32)) {
        let s = scale as i32;
        for (k, ch) in text.chars().enumerate() {
            let left = (k * ADVANCE) as i32 * s;
            for (r, bits) in glyph(ch).iter().enumerate() {
                for c in 0..WIDTH {
                    if bits & (1 << (WIDTH - 1 - c)) == 0 {
                        continue;
                    }
                    for dy in 0..s {
                        for dx in 0..s {
                            set(left + c as i32 * s + dx, r as i32 * s + dy);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory of the calling test's own (tests run in parallel).
    fn temp_dir(test: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("nestdex-plot-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Decodes a PNG file: (width, height, RGB bytes).
    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut reader = png::Decoder::new(file).read_info().unwrap();
        let mut buf = vec![0u8; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    fn px(rgb: &[u8], w: u32, x: i32, y: i32) -> [u8; 3] {
        let i = (y as usize * w as usize + x as usize) * 3;
        [rgb[i], rgb[i + 1], rgb[i + 2]]
    }

    fn is(c: RGBColor, p: [u8; 3]) -> bool {
        p == [c.0, c.1, c.2]
    }

    /// Pixels of colour `c` within `r` pixels of `(x, y)`.
    fn near(rgb: &[u8], w: u32, (x, y): (i32, i32), r: i32, c: RGBColor) -> usize {
        let mut n = 0;
        for yy in y - r..=y + r {
            for xx in x - r..=x + r {
                if is(c, px(rgb, w, xx, yy)) {
                    n += 1;
                }
            }
        }
        n
    }

    fn lines_panel(title: &str, series: Vec<Series>) -> Panel {
        Panel {
            title: title.into(),
            x_label: "x".into(),
            y_label: "y".into(),
            kind: PanelKind::Lines(series),
            vlines: vec![],
        }
    }

    fn diagonal() -> Series {
        Series {
            name: "y = x".into(),
            points: (0..=100)
                .map(|i| (i as f64 / 100.0, i as f64 / 100.0))
                .collect(),
        }
    }

    #[test]
    fn font_table_is_complete_and_sized() {
        // Space is blank, every printable character but space has pixels.
        assert!(font::glyph(' ').iter().all(|&r| r == 0));
        for code in 33u8..127 {
            let g = font::glyph(code as char);
            assert!(
                g.iter().any(|&r| r != 0),
                "glyph {:?} is blank",
                code as char
            );
        }
        assert_eq!(font::glyph('é'), font::glyph('?'));
        // 'T': full top row, then the centre column.
        assert_eq!(font::glyph('T')[0], 0b11111);
        assert_eq!(font::glyph('T')[3], 0b00100);
        assert_eq!(font::text_size("abc", 2), (2 * 17, 18));
        assert_eq!(font::text_size("", 1), (0, 9));
        let mut n = 0;
        font::for_each_pixel("I", 2, |x, y| {
            assert!((0..10).contains(&x) && (0..18).contains(&y));
            n += 1;
        });
        // 'I' has 3 + 5 + 3 = 11 set pixels, 4 device pixels each at scale 2.
        assert_eq!(n, 11 * 4);
    }

    #[test]
    fn a_line_lies_on_the_diagonal_of_its_chart() {
        let fig = Figure {
            width: 640,
            height: 400,
            title: "Known line".into(),
            panels: vec![lines_panel("y = x", vec![diagonal()])],
        };
        let dir = temp_dir("diagonal");
        let path = dir.join("diagonal.png");
        render_png(&fig, &path).unwrap();
        let (w, h, rgb) = decode(&path);
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!((w, h), (640, 400));

        let colour = PALETTE[0];
        let chart = render(&fig).unwrap().charts.remove(0);
        // The chart box is inside the image, below the title, and takes most of it.
        assert!(chart.px.0 > 40 && chart.px.1 < 640 && chart.px.1 - chart.px.0 > 400);
        assert!(chart.py.0 > 30 && chart.py.1 < 400 && chart.py.1 - chart.py.0 > 200);
        // The series colour is at the data points (0.25, 0.25) and (0.75, 0.75) …
        for t in [0.25, 0.5, 0.75] {
            let p = chart.pixel(t, t);
            assert!(
                near(&rgb, w, p, 2, colour) > 0,
                "no series pixel near {p:?}"
            );
        }
        // … but not at (0.25, 0.75) or (0.75, 0.25).
        for (x, y) in [(0.25, 0.75), (0.75, 0.25)] {
            assert_eq!(near(&rgb, w, chart.pixel(x, y), 4, colour), 0);
        }
        // Independently of the reported box: every series pixel lies on one rising straight
        // line through the bounding box of all of them.
        let mut pts = Vec::new();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                if is(colour, px(&rgb, w, x, y)) {
                    pts.push((x, y));
                }
            }
        }
        assert!(pts.len() > 300, "{} series pixels", pts.len());
        let (x0, x1) = (
            pts.iter().map(|p| p.0).min().unwrap(),
            pts.iter().map(|p| p.0).max().unwrap(),
        );
        let (y0, y1) = (
            pts.iter().map(|p| p.1).min().unwrap(),
            pts.iter().map(|p| p.1).max().unwrap(),
        );
        assert!(x1 - x0 > 400 && y1 - y0 > 200);
        for &(x, y) in &pts {
            let fx = (x - x0) as f64 / (x1 - x0) as f64;
            let fy = (y1 - y) as f64 / (y1 - y0) as f64;
            assert!(
                (fx - fy).abs() < 0.02,
                "pixel ({x}, {y}) is off the diagonal"
            );
        }
        // The y range is padded 5 % each side, the x range fits exactly.
        assert_eq!((chart.x.0, chart.x.1), (0.0, 1.0));
        assert!((chart.y.0 + 0.05).abs() < 1e-12 && (chart.y.1 - 1.05).abs() < 1e-12);
    }

    #[test]
    fn titles_and_labels_are_drawn_as_dark_pixels() {
        let fig = Figure {
            width: 640,
            height: 400,
            title: "TITLE".into(),
            panels: vec![lines_panel("", vec![diagonal()])],
        };
        let rendered = render(&fig).unwrap();
        let chart = &rendered.charts[0];
        let dark = |x0: i32, x1: i32, y0: i32, y1: i32| {
            let mut n = 0;
            for y in y0..y1 {
                for x in x0..x1 {
                    let p = px(&rendered.rgb, 640, x, y);
                    if p.iter().all(|&v| v < 80) {
                        n += 1;
                    }
                }
            }
            n
        };
        // The title band above the chart: "TITLE" at scale 3 is centred at the top.
        let title = dark(0, 640, 0, chart.py.0 - 5);
        assert!(title > 100, "{title} dark pixels in the title band");
        assert_eq!(dark(0, 260, 0, 20), 0, "the title is centred");
        assert!(dark(280, 360, 0, 40) > 100);
        // Tick labels and the x axis name below the chart, the y axis name at its left.
        assert!(dark(chart.px.0, chart.px.1, chart.py.1 + 3, 400) > 50);
        assert!(dark(0, chart.px.0 - 3, chart.py.0, chart.py.1) > 50);
        // Without a title the band is empty.
        let untitled = Figure {
            title: String::new(),
            ..fig
        };
        let r = render(&untitled).unwrap();
        assert!(r.charts[0].py.0 < chart.py.0);
    }

    #[test]
    fn a_legend_and_markers_are_drawn_for_several_series() {
        let mut two = vec![diagonal(), diagonal()];
        two[1].name = "other".into();
        two[1].points.iter_mut().for_each(|p| p.1 = 1.0 - p.1);
        let mut panel = lines_panel("two", two);
        panel.vlines = vec![(0.5, "grasp".into()), (7.0, "outside".into())];
        let fig = Figure {
            width: 640,
            height: 300,
            title: String::new(),
            panels: vec![panel],
        };
        let r = render(&fig).unwrap();
        let c = &r.charts[0];
        // The marker at x = 0.5 draws grey dashes down the chart.
        let (mx, _) = c.pixel(0.5, 0.0);
        let grey = (c.py.0..c.py.1)
            .filter(|&y| (mx - 1..=mx + 1).any(|x| is(MARKER, px(&r.rgb, 640, x, y))))
            .count();
        assert!(grey > 20, "{grey} marker pixels");
        // The legend's swatch of series 1 sits in the top-right corner.
        let corner = (c.px.1 - 150, c.py.0 + 5);
        let mut swatch = 0;
        for y in corner.1..corner.1 + 40 {
            for x in corner.0..c.px.1 {
                if is(PALETTE[1], px(&r.rgb, 640, x, y)) {
                    swatch += 1;
                }
            }
        }
        assert!(swatch >= 16 * 2, "{swatch} swatch pixels");
    }

    #[test]
    fn a_strip_panel_puts_points_in_their_columns() {
        let mut points = Vec::new();
        for i in 0..6 {
            points.push(StripPoint {
                category: 0,
                value: 1.0 + i as f64 * 0.1,
                filled: i % 2 == 0,
            });
            points.push(StripPoint {
                category: 2,
                value: 3.0 + i as f64 * 0.1,
                filled: true,
            });
        }
        points.push(StripPoint {
            category: 1,
            value: f64::NAN,
            filled: true,
        });
        let fig = Figure {
            width: 600,
            height: 320,
            title: "strip".into(),
            panels: vec![Panel {
                title: "success rate".into(),
                x_label: "condition".into(),
                y_label: "value".into(),
                kind: PanelKind::Strip {
                    categories: vec!["a".into(), "b".into(), "c".into()],
                    points,
                },
                vlines: vec![],
            }],
        };
        let r = render(&fig).unwrap();
        let c = &r.charts[0];
        assert_eq!(c.x, (-0.5, 2.5));
        let column = |x: i32| ((x - c.px.0) * 3 / (c.px.1 - c.px.0)) as usize;
        let mut seen = [[0usize; 3]; 3]; // [colour][column]
        for y in c.py.0..c.py.1 {
            for x in c.px.0..c.px.1 {
                for (k, colour) in PALETTE[..3].iter().enumerate() {
                    if is(*colour, px(&r.rgb, 600, x, y)) {
                        seen[k][column(x)] += 1;
                    }
                }
            }
        }
        assert!(seen[0][0] > 30, "{seen:?}");
        assert!(seen[2][2] > 30, "{seen:?}");
        assert_eq!(
            seen[0][1] + seen[0][2] + seen[2][0] + seen[2][1],
            0,
            "{seen:?}"
        );
        assert_eq!(seen[1], [0, 0, 0], "the NaN point is not drawn: {seen:?}");
        // Category 2's dots are higher up than category 0's (values 3.x against 1.x).
        let (_, y_low) = c.pixel(0.0, 1.25);
        let (_, y_high) = c.pixel(2.0, 3.25);
        assert!(y_high < y_low);
        // The median bar of column 0 (value 1.25) is black at the column's centre.
        let (bx, by) = c.pixel(0.0, 1.25);
        assert!(near(&r.rgb, 600, (bx + 8, by), 1, INK) > 0);
    }

    #[test]
    fn bad_figures_are_errors_that_name_the_problem() {
        let nan = Series {
            name: "nan".into(),
            points: vec![(0.0, f64::NAN), (f64::NAN, 1.0)],
        };
        let fig = Figure {
            width: 640,
            height: 400,
            title: "t".into(),
            panels: vec![
                lines_panel("ok", vec![diagonal()]),
                lines_panel("bad", vec![nan]),
            ],
        };
        let dir = temp_dir("bad");
        let e = render_png(&fig, &dir.join("nan.png"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("panel 1 ('bad')") && e.contains("no finite data"),
            "{e}"
        );

        let empty = Figure {
            panels: vec![],
            ..fig.clone()
        };
        let e = render(&empty).err().unwrap().to_string();
        assert!(e.contains("no panels"), "{e}");

        let tiny = Figure {
            width: 100,
            panels: vec![lines_panel("ok", vec![diagonal()])],
            ..fig.clone()
        };
        assert!(
            render(&tiny)
                .err()
                .unwrap()
                .to_string()
                .contains("too small")
        );

        let strip = Figure {
            panels: vec![Panel {
                title: String::new(),
                x_label: String::new(),
                y_label: String::new(),
                kind: PanelKind::Strip {
                    categories: vec!["a".into()],
                    points: vec![StripPoint {
                        category: 3,
                        value: 1.0,
                        filled: true,
                    }],
                },
                vlines: vec![],
            }],
            ..fig.clone()
        };
        let e = render(&strip).err().unwrap().to_string();
        assert!(
            e.contains("category 3") && e.contains("1 categories"),
            "{e}"
        );

        let ok = Figure {
            panels: vec![lines_panel("ok", vec![diagonal()])],
            ..fig
        };
        let blocked = dir.join("not-a-dir");
        std::fs::write(&blocked, b"x").unwrap();
        let target = blocked.join("figure.png");
        let e = render_png(&ok, &target).unwrap_err().to_string();
        let nan_written = dir.join("nan.png").exists();
        std::fs::remove_dir_all(&dir).ok();
        assert!(
            e.contains("cannot write") && e.contains("figure.png"),
            "{e}"
        );
        assert!(!nan_written, "a failed figure leaves no file");
    }

    #[test]
    fn ticks_are_short_and_exact() {
        assert_eq!(format_tick(0.25, decimals((0.0, 1.0), 8)), "0.25");
        assert_eq!(format_tick(0.30000000000000004, 2), "0.3");
        assert_eq!(format_tick(-0.0001, 2), "0");
        assert_eq!(format_tick(1500.0, decimals((0.0, 4000.0), 8)), "1500");
        assert_eq!(format_tick(2.5e8, 0), "2.50e8");
        assert_eq!(widen((1.0, 1.0), 0.05), (0.5, 1.5));
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert!((0..100).all(|i| jitter(i).abs() <= 0.25));
        assert_eq!(fit("abc", 3, 100), ("abc".to_string(), 3));
        assert_eq!(fit("abcdef", 3, 60), ("abcdef".to_string(), 1)); // 35 px at 1, 70 at 2
        assert_eq!(fit("abcdefghij", 2, 30), ("abcd.".to_string(), 1));
    }
}
