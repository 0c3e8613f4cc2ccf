//! Rendering the paper's figures as PNG with plotters, on a shipped font (DejaVu Sans, see
//! assets/DejaVuSans-LICENSE.txt) so that no system font library is needed.
//!
//! A figure is a grid of [`Panel`]s; a panel holds [`Line`]s, each a mean with a 95%
//! confidence interval per x, drawn as points with error bars (few x values: final return vs
//! N) or as a line with a shaded band (many x values: learning curves, time lines).

use std::path::Path;
use std::sync::Once;

use anyhow::{Result, anyhow, bail};
use plotters::chart::DualCoordChartContext;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Pixels of one panel.
pub const PANEL_SIZE: (u32, u32) = (640, 440);

/// A mean and its 95% confidence interval at each x.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    pub label: String,
    pub x: Vec<f64>,
    pub mean: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

/// How a panel draws its lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Points with vertical error bars, joined by thin lines.
    ErrorBars,
    /// A line with a translucent band.
    Band,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub style: Style,
    pub lines: Vec<Line>,
    /// A dashed vertical line (e.g. the switch-on time) and its legend label.
    pub marker: Option<(f64, String)>,
    /// Lines of another quantity against the same x, on a y axis of its own at the right.
    pub secondary: Option<SecondaryAxis>,
}

/// A second y axis of a panel: its label and its lines, drawn dashed in dark grey shades so
/// they read apart from the primary lines.
#[derive(Debug, Clone, PartialEq)]
pub struct SecondaryAxis {
    pub y_label: String,
    pub lines: Vec<Line>,
}

/// Colours by line index, distinguishable and printable.
const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Shades of the lines on a panel's second axis.
const SECONDARY_SHADES: [RGBColor; 2] = [RGBColor(40, 40, 40), RGBColor(120, 120, 120)];

/// Renders `panels` in a grid of `columns` into the PNG `path` (written through a temp file
/// and a rename, so a figure is never half-written).
pub fn render(path: &Path, panels: &[Panel], columns: usize) -> Result<()> {
    if panels.is_empty() {
        bail!("{}: no panels to draw", path.display());
    }
    REGISTER.call_once(|| {
        // The font is compiled in; registration only fails on a malformed font.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
    let columns = columns.clamp(1, panels.len());
    let rows = panels.len().div_ceil(columns);
    let size = (PANEL_SIZE.0 * columns as u32, PANEL_SIZE.1 * rows as u32);
    // The bitmap encoder picks the format from the extension, so the temp file ends in .png.
    let stem = path
        .file_stem()
        .map_or("figure".into(), |s| s.to_string_lossy().to_string());
    let tmp = path.with_file_name(format!(".{stem}.tmp.png"));
    {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let areas = root.split_evenly((rows, columns));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        root.present().map_err(plot_error)?;
    }
    std::fs::rename(&tmp, path)
        .map_err(|e| anyhow!("cannot move {} into place: {e}", path.display()))?;
    Ok(())
}

/// A tick label: thousands as `20k`, no trailing `.0`.
fn tick(v: f64) -> String {
    let trim = |s: String| match s.contains('.') {
        true => s.trim_end_matches('0').trim_end_matches('.').to_string(),
        false => s,
    };
    if v.abs() >= 1000.0 {
        format!("{}k", trim(format!("{:.1}", v / 1000.0)))
    } else {
        trim(format!("{v:.2}"))
    }
}

fn plot_error<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e}")
}

/// `lo..hi` of `v`, padded by 5% of its width (8% with `pad_points`, so that points and
/// error bars at the ends stay clear of the axes); 0..1 if `v` has no finite value.
fn span(v: impl Iterator<Item = f64>, pad_points: bool) -> std::ops::Range<f64> {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let width = if hi > lo { hi - lo } else { lo.abs().max(1.0) };
    let pad = if pad_points { 0.08 } else { 0.05 } * width;
    (lo - pad)..(hi + pad)
}

/// The y range that holds every mean and interval of `lines`.
fn y_span(lines: &[Line]) -> std::ops::Range<f64> {
    span(
        lines
            .iter()
            .flat_map(|l| l.low.iter().chain(&l.high).chain(&l.mean))
            .copied(),
        true,
    )
}

/// The x range that holds every point of the primary lines and the marker, and the y ranges
/// (primary, secondary) that hold every point and interval with room left at the top for the
/// legend in the upper right corner, so that it covers no line.
fn ranges(panel: &Panel) -> [std::ops::Range<f64>; 3] {
    let xs = panel.lines.iter().flat_map(|l| l.x.iter()).copied();
    let mut x = span(xs, panel.style == Style::ErrorBars);
    if let Some((m, _)) = panel.marker {
        x = x.start.min(m)..x.end.max(m);
    }
    let secondary = panel.secondary.as_ref().map_or(&[][..], |s| &s.lines[..]);
    let entries = panel.lines.len() + secondary.len() + usize::from(panel.marker.is_some());
    // A legend entry is about 5% of a panel's plotting height; the lines keep at least half.
    let free = (0.05 * entries as f64 + 0.03).min(0.5);
    let room = |y: std::ops::Range<f64>| y.start..y.start + (y.end - y.start) / (1.0 - free);
    let secondary = match secondary.is_empty() {
        true => 0.0..1.0,
        false => room(y_span(secondary)),
    };
    [x, room(y_span(&panel.lines)), secondary]
}

/// A panel's chart: the lines on the left axis, the secondary lines on the right.
type Chart<'a, 'b> = DualCoordChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<RangedCoordf64, RangedCoordf64>,
    Cartesian2d<RangedCoordf64, RangedCoordf64>,
>;

fn draw_panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<()> {
    let [x_range, y_range, secondary_range] = ranges(panel);
    let y_span = y_range.clone();
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(60)
        .right_y_label_area_size(if panel.secondary.is_some() { 60 } else { 0 })
        .build_cartesian_2d(x_range.clone(), y_range)
        .map_err(plot_error)?
        .set_secondary_coord(x_range, secondary_range);
    chart
        .configure_mesh()
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(plot_error)?;
    // Error bars of different lines at the same x are spread apart by a little.
    let (x0, x1) = (chart.x_range().start, chart.x_range().end);
    let n_lines = panel.lines.len() as f64;
    for (i, line) in panel.lines.iter().enumerate() {
        let dodge = match panel.style {
            Style::ErrorBars => (i as f64 - (n_lines - 1.0) / 2.0) * 0.012 * (x1 - x0),
            Style::Band => 0.0,
        };
        draw_line(
            &mut chart,
            panel.style,
            line,
            COLOURS[i % COLOURS.len()],
            dodge,
        )?;
    }
    if let Some(secondary) = &panel.secondary {
        draw_secondary(&mut chart, secondary)?;
    }
    if let Some((x, label)) = &panel.marker {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(*x, y_span.start), (*x, y_span.end)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(plot_error)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 13))
        .background_style(WHITE.mix(0.7))
        .border_style(BLACK.mix(0.4))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(plot_error)?;
    Ok(())
}

/// One line on the left axis, shifted right by `dodge`: its band or error bars, then the
/// mean, which the legend names.
fn draw_line(
    chart: &mut Chart,
    style: Style,
    line: &Line,
    colour: RGBColor,
    dodge: f64,
) -> Result<()> {
    let points = line
        .x
        .iter()
        .zip(&line.mean)
        .map(|(&x, &y)| (x + dodge, y))
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    if style == Style::Band {
        let upper = line.x.iter().zip(&line.high).map(|(&x, &y)| (x, y));
        let lower = line.x.iter().zip(&line.low).rev().map(|(&x, &y)| (x, y));
        let outline: Vec<(f64, f64)> = upper
            .chain(lower)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                outline,
                colour.mix(0.18).filled(),
            )))
            .map_err(plot_error)?;
    }
    let width = if style == Style::Band { 2 } else { 1 };
    chart
        .draw_series(LineSeries::new(points, colour.stroke_width(width)))
        .map_err(plot_error)?
        .label(&line.label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
    if style == Style::ErrorBars {
        let bars = line
            .x
            .iter()
            .zip(line.mean.iter().zip(line.low.iter().zip(&line.high)))
            .filter(|(x, (m, (l, h)))| [**x, **m, **l, **h].iter().all(|v| v.is_finite()))
            .map(|(&x, (&m, (&l, &h)))| {
                ErrorBar::new_vertical(x + dodge, l, m, h, colour.filled().stroke_width(2), 10)
            });
        chart.draw_series(bars).map_err(plot_error)?;
    }
    Ok(())
}

/// The right axis and its lines, dashed with crosses at the points.
fn draw_secondary(chart: &mut Chart, secondary: &SecondaryAxis) -> Result<()> {
    chart
        .configure_secondary_axes()
        .y_label_formatter(&|v| tick(*v))
        .y_desc(&secondary.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(plot_error)?;
    for (i, line) in secondary.lines.iter().enumerate() {
        let shade = SECONDARY_SHADES[i % SECONDARY_SHADES.len()];
        let points: Vec<(f64, f64)> = line
            .x
            .iter()
            .zip(&line.mean)
            .map(|(&x, &y)| (x, y))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        chart
            .draw_secondary_series(DashedLineSeries::new(
                points.clone(),
                5,
                3,
                shade.stroke_width(2),
            ))
            .map_err(plot_error)?
            .label(&line.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], shade.stroke_width(2))
            });
        chart
            .draw_secondary_series(
                points
                    .into_iter()
                    .map(|p| Cross::new(p, 4, shade.stroke_width(2))),
            )
            .map_err(plot_error)?;
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn line(label: &str, n: usize) -> Line {
        let x: Vec<f64> = (0..n).map(|i| i as f64 * 10.0).collect();
        let mean: Vec<f64> = x.iter().map(|v| (v / 20.0).sin()).collect();
        Line {
            label: label.into(),
            low: mean.iter().map(|m| m - 0.2).collect(),
            high: mean.iter().map(|m| m + 0.2).collect(),
            x,
            mean,
        }
    }

    /// The width and height in a PNG's header (after checking its signature).
    pub(crate) fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(
            &bytes[..8],
            b"\x89PNG\r\n\x1a\n",
            "{} is a PNG",
            path.display()
        );
        let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
        (be(&bytes[16..20]), be(&bytes[20..24]))
    }

    #[test]
    fn both_styles_render_a_grid_of_panels_of_the_expected_size() {
        let tmp = tempfile::tempdir().unwrap();
        let panel = |style, marker| Panel {
            title: "A panel".into(),
            x_label: "time (ms)".into(),
            y_label: "P_beta".into(),
            style,
            lines: vec![line("one", 30), line("two", 30)],
            marker,
            secondary: None,
        };
        let path = tmp.path().join("grid.png");
        let panels = [
            panel(Style::Band, Some((100.0, "switch-on".to_string()))),
            panel(Style::ErrorBars, None),
            panel(Style::Band, None),
        ];
        render(&path, &panels, 2).unwrap();
        assert_eq!(png_size(&path), (2 * PANEL_SIZE.0, 2 * PANEL_SIZE.1));
        assert!(!tmp.path().join(".grid.tmp.png").exists());
        // Text is drawn with the shipped font: the image is not blank around the title.
        let bytes = std::fs::metadata(&path).unwrap().len();
        assert!(
            bytes > 20_000,
            "a drawn figure compresses to more than {bytes} bytes"
        );
        assert!(render(&tmp.path().join("none.png"), &[], 1).is_err());
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick(20000.0), "20k");
        assert_eq!(tick(2500.0), "2.5k");
        assert_eq!(tick(25.0), "25");
        assert_eq!(tick(0.5), "0.5");
        assert_eq!(tick(-1.25), "-1.25");
    }

    #[test]
    fn non_finite_values_are_skipped_not_fatal() {
        let tmp = tempfile::tempdir().unwrap();
        let mut l = line("gappy", 5);
        l.mean[2] = f64::NAN;
        l.low[3] = f64::INFINITY;
        let panel = Panel {
            title: "gaps".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            style: Style::ErrorBars,
            lines: vec![l],
            marker: None,
            secondary: None,
        };
        let path = tmp.path().join("gaps.png");
        render(&path, &[panel], 1).unwrap();
        assert_eq!(png_size(&path), PANEL_SIZE);
    }
}
