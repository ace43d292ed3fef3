//! Figure primitives for the report, rendered to SVG strings with plotters'
//! SVG backend (text becomes SVG `<text>`; its layout uses the bundled font of
//! [`crate::report::fonts`], so no font files are needed).

use anyhow::{Result, anyhow};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// A curve with an optional ±band (e.g. mean ± SD across runners).
#[derive(Debug, Clone)]
pub struct BandSeries {
    pub name: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// Half-width of the band around `y` (same length), if any.
    pub band: Option<Vec<f64>>,
    pub color: RGBColor,
    pub dashed: bool,
}

/// Colours used consistently: SOFT, CONTROL, tracked data.
pub const SOFT: RGBColor = RGBColor(0, 114, 178);
pub const CONTROL: RGBColor = RGBColor(213, 94, 0);
pub const DATA: RGBColor = RGBColor(120, 120, 120);

/// Colour of the study's `i`-th material (the order of `[solve] materials`): the
/// paper's pair keeps SOFT's and CONTROL's colours, further materials take the
/// rest of a colour-blind-safe palette (Okabe and Ito), then repeat.
pub fn material_color(i: usize) -> RGBColor {
    const PALETTE: [RGBColor; 6] =
        [SOFT, CONTROL, RGBColor(0, 158, 115), RGBColor(204, 121, 167), RGBColor(230, 159, 0), RGBColor(86, 180, 233)];
    PALETTE[i % PALETTE.len()]
}

/// Largest magnitude an axis end may have: far beyond any plotted quantity, and
/// small enough that the span and its padding stay finite.
const AXIS_LIMIT: f64 = 1e150;

/// A drawable axis range `lo..hi` from the extremes of the data, padded by
/// `pad` × the span. plotters' tick search does not end on an infinite, NaN or
/// empty range (issue 17: the report hung at 100 % CPU when no solve succeeded),
/// so such input gives `0..1` and a single value gets a span around it.
pub fn axis_range(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() && lo <= hi {
        (lo.clamp(-AXIS_LIMIT, AXIS_LIMIT), hi.clamp(-AXIS_LIMIT, AXIS_LIMIT))
    } else {
        (0.0, 1.0)
    };
    if hi - lo <= 1e-9 * lo.abs().max(hi.abs()) {
        let half = (0.05 * lo.abs()).max(0.5);
        (lo, hi) = (lo - half, hi + half);
    }
    let pad = if pad.is_finite() { pad.max(0.0) * (hi - lo) } else { 0.0 };
    (lo - pad, hi + pad)
}

fn bounds(series: &[BandSeries]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for (i, (&x, &y)) in s.x.iter().zip(&s.y).enumerate() {
            let b = s.band.as_ref().map_or(0.0, |b| b[i]);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y - b);
            y1 = y1.max(y + b);
        }
    }
    let (x0, x1) = axis_range(x0, x1, 0.0);
    let (y0, y1) = axis_range(y0, y1, 0.05);
    (x0, x1, y0, y1)
}

/// One panel of a band figure.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<BandSeries>,
}

/// The drawing area of a figure.
type Root<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;
/// A chart with one category per x position and a numeric y axis.
type CategoryChart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// An SVG document of `size` on a white background drawn by `draw` (text laid out
/// with the bundled font).
fn svg_figure(size: (u32, u32), draw: impl FnOnce(&Root<'_>) -> Result<()>) -> Result<String> {
    crate::report::fonts::ensure();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        draw(&root)?;
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    Ok(svg)
}

/// A chart with `labels[i]` at x = i (small and rotated when `vertical`),
/// y over the padded range of `values` and 0, and a horizontal line at zero.
fn category_chart<'a, 'b>(
    root: &'a Root<'b>,
    title: &str,
    y_label: &str,
    labels: &[String],
    values: impl Iterator<Item = f64>,
    vertical: bool,
) -> Result<CategoryChart<'a, 'b>> {
    let (y0, y1) = values.filter(|x| x.is_finite()).fold((0.0f64, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    let (y0, y1) = axis_range(y0, y1, 0.08);
    let n = labels.len().max(1);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(if vertical { 60 } else { 40 })
        .y_label_area_size(52)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), y0..y1)
        .map_err(|e| anyhow!("{e}"))?;
    let label = |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
            labels[i as usize].clone()
        } else {
            String::new()
        }
    };
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(y_label).x_labels(n).x_label_formatter(&label).light_line_style(WHITE.mix(0.0));
    if vertical {
        // Many labels (one per runner): small and upright.
        mesh.x_label_style(("sans-serif", 9).into_font().transform(FontTransform::Rotate90));
    }
    mesh.draw().map_err(|e| anyhow!("{e}"))?;
    chart
        .draw_series(std::iter::once(PathElement::new(vec![(-0.5, 0.0), (n as f64 - 0.5, 0.0)], BLACK.mix(0.5))))
        .map_err(|e| anyhow!("{e}"))?;
    Ok(chart)
}

/// Line plot with shaded bands; returns the SVG document.
pub fn line_band_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[BandSeries],
    size: (u32, u32),
) -> Result<String> {
    svg_figure(size, |root| draw_bands(root, title, x_label, y_label, series, true))
}

/// Several band panels in a grid of `cols` columns (legend in the first panel).
pub fn panel_grid_svg(panels: &[Panel], cols: usize, panel_size: (u32, u32)) -> Result<String> {
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    crate::report::fonts::ensure();
    let mut svg = String::new();
    {
        let size = (panel_size.0 * cols as u32, panel_size.1 * rows as u32);
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let areas = root.split_evenly((rows, cols));
        for (i, (p, area)) in panels.iter().zip(areas.iter()).enumerate() {
            draw_bands(area, &p.title, &p.x_label, &p.y_label, &p.series, i == 0)?;
        }
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    Ok(svg)
}

fn draw_bands<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[BandSeries],
    legend: bool,
) -> Result<()> {
    let (x0, x1, y0, y1) = bounds(series);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(48)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| anyhow!("{e:?}"))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| anyhow!("{e:?}"))?;
    for s in series {
        if let Some(b) = &s.band {
            let mut poly: Vec<(f64, f64)> = s.x.iter().zip(&s.y).zip(b).map(|((&x, &y), &b)| (x, y + b)).collect();
            poly.extend(s.x.iter().zip(&s.y).zip(b).rev().map(|((&x, &y), &b)| (x, y - b)));
            chart.draw_series(std::iter::once(Polygon::new(poly, s.color.mix(0.18)))).map_err(|e| anyhow!("{e:?}"))?;
        }
        let pts: Vec<(f64, f64)> = s.x.iter().copied().zip(s.y.iter().copied()).collect();
        let style = ShapeStyle::from(&s.color).stroke_width(2);
        let color = s.color;
        let anno = if s.dashed {
            chart.draw_series(DashedLineSeries::new(pts, 6, 4, style)).map_err(|e| anyhow!("{e:?}"))?
        } else {
            chart.draw_series(LineSeries::new(pts, style)).map_err(|e| anyhow!("{e:?}"))?
        };
        // The legend's glyph is dashed like its line (two dashes vs one unbroken segment).
        let gap = if s.dashed { 4 } else { 0 };
        anno.label(s.name.clone()).legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (8 - gap, 0)], color.stroke_width(2))
                + PathElement::new(vec![(8 + gap, 0), (16, 0)], color.stroke_width(2))
        });
    }
    if legend {
        draw_legend(&mut chart, None)?;
    }
    Ok(())
}

/// The legend of the labelled series, in the figures' style, at plotters' default
/// place (middle right) unless `position` says otherwise.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    position: Option<SeriesLabelPosition>,
) -> Result<()> {
    let mut labels = chart.configure_series_labels();
    if let Some(p) = position {
        labels.position(p);
    }
    labels.background_style(WHITE.mix(0.8)).border_style(BLACK.mix(0.3)).draw().map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

/// Five-number summary used for box plots (quartiles by linear interpolation).
pub fn quartiles(v: &[f64]) -> Option<[f64; 5]> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| {
        let pos = p * (s.len() - 1) as f64;
        let lo = pos.floor() as usize;
        let hi = pos.ceil() as usize;
        s[lo] + (s[hi] - s[lo]) * (pos - lo as f64)
    };
    Some([s[0], q(0.25), q(0.5), q(0.75), s[s.len() - 1]])
}

/// Box plot of several groups (whiskers at min/max, points overlaid), with a
/// horizontal reference line at zero; returns the SVG document.
pub fn box_plot_svg(title: &str, y_label: &str, groups: &[(String, Vec<f64>)], size: (u32, u32)) -> Result<String> {
    svg_figure(size, |root| {
        let labels: Vec<String> = groups.iter().map(|g| g.0.clone()).collect();
        let values = groups.iter().flat_map(|g| g.1.iter().copied());
        let mut chart = category_chart(root, title, y_label, &labels, values, false)?;
        for (i, (_, v)) in groups.iter().enumerate() {
            let Some([mn, q1, med, q3, mx]) = quartiles(v) else { continue };
            let x = i as f64;
            let w = 0.3;
            chart
                .draw_series([
                    Rectangle::new([(x - w, q1), (x + w, q3)], SOFT.mix(0.25).filled()),
                    Rectangle::new([(x - w, q1), (x + w, q3)], SOFT.stroke_width(1)),
                ])
                .map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series([
                    PathElement::new(vec![(x - w, med), (x + w, med)], BLACK.stroke_width(2)),
                    PathElement::new(vec![(x, q3), (x, mx)], BLACK.stroke_width(1)),
                    PathElement::new(vec![(x, q1), (x, mn)], BLACK.stroke_width(1)),
                ])
                .map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series(v.iter().enumerate().map(|(k, &y)| {
                    let jitter = ((k * 7919) % 13) as f64 / 13.0 * 0.3 - 0.15;
                    Circle::new((x + jitter, y), 2, CONTROL.mix(0.7).filled())
                }))
                .map_err(|e| anyhow!("{e}"))?;
        }
        Ok(())
    })
}

/// One item of an interval plot: a label, the interval and a marked point in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Interval {
    pub label: String,
    pub low: f64,
    pub high: f64,
    pub point: f64,
}

/// The contents of an interval plot: intervals in their order, the legend name of
/// the marked points.
#[derive(Debug, Clone, Copy)]
pub struct IntervalPlot<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    pub point_name: &'a str,
    pub items: &'a [Interval],
}

/// Intervals side by side (a vertical bar from `low` to `high` with `point`
/// marked) and a zero line; returns the SVG document.
pub fn interval_plot_svg(plot: &IntervalPlot<'_>, size: (u32, u32)) -> Result<String> {
    let IntervalPlot { title, y_label, point_name, items } = *plot;
    svg_figure(size, |root| {
        let labels: Vec<String> = items.iter().map(|i| i.label.clone()).collect();
        let values = items.iter().flat_map(|i| [i.low, i.high, i.point]);
        let mut chart = category_chart(root, title, y_label, &labels, values, true)?;
        let drawn = items.iter().enumerate().filter(|(_, it)| it.low.is_finite() && it.high.is_finite());
        chart
            .draw_series(drawn.map(|(i, it)| {
                let x = i as f64;
                PathElement::new(vec![(x, it.low), (x, it.high)], SOFT.stroke_width(3))
            }))
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .draw_series(
                items
                    .iter()
                    .enumerate()
                    .filter(|(_, it)| it.point.is_finite())
                    .map(|(i, it)| Circle::new((i as f64, it.point), 4, CONTROL.filled())),
            )
            .map_err(|e| anyhow!("{e}"))?
            .label(point_name)
            .legend(|(x, y)| Circle::new((x, y), 4, CONTROL.filled()));
        // The callers sort the intervals by their point, ascending: the upper left
        // is where no interval reaches (in the middle right the legend hid a runner).
        draw_legend(&mut chart, Some(SeriesLabelPosition::UpperLeft))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_ranges_are_finite_and_nonempty_whatever_the_data() {
        let cases = [
            (f64::INFINITY, f64::NEG_INFINITY), // no data
            (f64::NAN, f64::NAN),
            (3.0, 3.0),
            (1e17, 1e17),
            (-1e308, 1e308),
            (0.0, f64::INFINITY),
            (2.0, 1.0),
        ];
        for (lo, hi) in cases {
            for pad in [0.0, 0.05] {
                let (a, b) = axis_range(lo, hi, pad);
                assert!(a.is_finite() && b.is_finite() && b > a && (b - a).is_finite(), "{lo}..{hi}: {a}..{b}");
            }
        }
        assert_eq!(axis_range(0.0, 10.0, 0.0), (0.0, 10.0), "ordinary data keep their range");
    }

    #[test]
    fn degenerate_panels_render() {
        // Empty, NaN-only and single-valued series used to hang plotters' tick search.
        let nan = BandSeries {
            name: "nan".into(),
            x: vec![f64::NAN; 3],
            y: vec![f64::NAN; 3],
            band: None,
            color: SOFT,
            dashed: false,
        };
        let one = BandSeries { name: "one".into(), x: vec![5.0], y: vec![2.0], band: Some(vec![0.0]), ..nan.clone() };
        let panels: Vec<Panel> = [vec![], vec![nan], vec![one]]
            .into_iter()
            .map(|series| Panel { title: "p".into(), x_label: "x".into(), y_label: "y".into(), series })
            .collect();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || tx.send(panel_grid_svg(&panels, 3, (200, 150)).map(|s| s.len())));
        // A watchdog, not a timing assertion: a hang fails here instead of stalling the suite.
        let len = rx.recv_timeout(std::time::Duration::from_secs(120)).expect("rendering hung").unwrap();
        assert!(len > 500);
        let groups = vec![("a".to_string(), vec![f64::NAN]), ("b".to_string(), vec![])];
        assert!(box_plot_svg("t", "y", &groups, (200, 150)).unwrap().starts_with("<svg"));
    }

    #[test]
    fn figures_render_to_nonempty_svg() {
        let x: Vec<f64> = (0..50).map(|i| i as f64 * 2.0).collect();
        let y: Vec<f64> = x.iter().map(|v| (v / 20.0).sin()).collect();
        let s = BandSeries { name: "SOFT".into(), x, y, band: Some(vec![0.1; 50]), color: SOFT, dashed: false };
        let svg = line_band_svg("GRF", "% cycle", "BW", &[s], (480, 320)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("SOFT") && svg.contains("<polygon"));
        let b = box_plot_svg("dE", "%", &[("W=1".into(), vec![-1.0, 0.5, -0.3]), ("W=10".into(), vec![])], (400, 300))
            .unwrap();
        assert!(b.contains("W=1") && b.contains("<rect"));
        assert_eq!(quartiles(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap(), [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(quartiles(&[4.0, 1.0]).unwrap()[2], 2.5);
        let iv = |label: &str, low, high, point| Interval { label: label.into(), low, high, point };
        let items = [iv("S001-M00", -1.0, 0.4, -0.8), iv("S001-M01", f64::NAN, f64::NAN, f64::NAN)];
        let plot = IntervalPlot { title: "dE over starts", y_label: "%", point_name: "best J", items: &items };
        let i = interval_plot_svg(&plot, (400, 300)).unwrap();
        assert!(i.starts_with("<svg") && i.contains("S001-M00") && i.contains("best J"));
    }
}
