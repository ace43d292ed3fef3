//! P Fig. 5-like figure: measured vs fitted force–deformation loops, as SVG and
//! as PNG.
//!
//! Both are drawn by the same code on plotters' SVG and bitmap backends. Text is
//! laid out (SVG) and rasterised (PNG) with the font compiled into the binary
//! ([`crate::report::fonts`], through plotters' `ab_glyph` renderer), so no font
//! files are needed at run time; the PNG is encoded with the `png` crate.

use crate::contact::fit::AveragedSetup;
use crate::contact::law::Eq1Params;
use crate::report::figures::axis_range;
use plotters::prelude::*;
use std::path::Path;

/// One loop of the figure.
#[derive(Debug, Clone, PartialEq)]
pub struct FitCurve {
    pub label: String,
    pub d_mm: Vec<f64>,
    pub f_measured_n: Vec<f64>,
    pub f_fitted_n: Vec<f64>,
}

impl FitCurve {
    /// The averaged curve of a setup and the Eq. 1 force fitted to it, over the
    /// samples with t ≥ 0 (the loading/unloading loop).
    pub fn from_averaged(a: &AveragedSetup, p: &Eq1Params) -> Self {
        let i0 = a.t_s.partition_point(|&t| t < 0.0);
        FitCurve {
            label: format!("{}-{}-{}", a.material.label(), a.region.label(), a.setup),
            d_mm: a.d_mm[i0..].to_vec(),
            f_measured_n: a.f_n[i0..].to_vec(),
            f_fitted_n: a.d_mm[i0..].iter().zip(&a.ddot_mm_s[i0..]).map(|(&d, &v)| p.force(d, v)).collect(),
        }
    }
}

/// Errors of the plot.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{path}: {msg}")]
    Draw { path: String, msg: String },
    #[error("nothing to plot")]
    Empty,
}

fn check_nonempty(curves: &[FitCurve]) -> Result<(), PlotError> {
    if curves.is_empty() || curves.iter().all(|c| c.d_mm.is_empty()) {
        return Err(PlotError::Empty);
    }
    Ok(())
}

/// Draws measured (markers) and fitted (lines) force over deformation for each
/// curve into an SVG file of `size` pixels (P Fig. 5 shows RF-1 of both materials).
pub fn plot_fit_svg(path: &Path, title: &str, curves: &[FitCurve], size: (u32, u32)) -> Result<(), PlotError> {
    check_nonempty(curves)?;
    super::fonts::ensure();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw { path: path.display().to_string(), msg: e.to_string() };
    let root = SVGBackend::new(path, size).into_drawing_area();
    draw_fit(&root, title, curves).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// The figure of [`plot_fit_svg`] rasterised to an RGB PNG of `size` pixels,
/// returned as the encoded file's bytes. An empty `title` draws no caption.
pub fn render_fit_png(title: &str, curves: &[FitCurve], size: (u32, u32)) -> Result<Vec<u8>, PlotError> {
    check_nonempty(curves)?;
    super::fonts::ensure();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw { path: "<png>".into(), msg: e.to_string() };
    let (w, h) = size;
    let mut rgb = vec![0u8; 3 * w as usize * h as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw_fit(&root, title, curves).map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(|e| err(&e))?;
        writer.write_image_data(&rgb).map_err(|e| err(&e))?;
        writer.finish().map_err(|e| err(&e))?;
    }
    Ok(out)
}

/// [`render_fit_png`] written to the file `path`.
pub fn plot_fit_png(path: &Path, title: &str, curves: &[FitCurve], size: (u32, u32)) -> Result<(), PlotError> {
    let bytes = render_fit_png(title, curves, size)?;
    std::fs::write(path, bytes).map_err(|e| PlotError::Draw { path: path.display().to_string(), msg: e.to_string() })
}

/// Draws the figure on any plotters backend (errors as text).
fn draw_fit<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    curves: &[FitCurve],
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let all_d = curves.iter().flat_map(|c| c.d_mm.iter());
    let d_max = all_d.copied().fold(1.0_f64, f64::max) * 1.05;
    let f_max =
        curves.iter().flat_map(|c| c.f_measured_n.iter().chain(&c.f_fitted_n)).copied().fold(1.0_f64, f64::max) * 1.05;
    let f_min = curves
        .iter()
        .flat_map(|c| c.f_measured_n.iter().chain(&c.f_fitted_n))
        .copied()
        .fold(0.0_f64, f64::min)
        .min(0.0)
        * 1.05;
    // NaN or infinite samples must not reach plotters' tick search (it does not end).
    let (d_range, f_range) = (axis_range(0.0, d_max, 0.0), axis_range(f_min, f_max, 0.0));
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut builder = ChartBuilder::on(root);
    if !title.is_empty() {
        builder.caption(title, ("sans-serif", 20));
    }
    let mut chart = builder
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(d_range.0..d_range.1, f_range.0..f_range.1)
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("deformation δ [mm]").y_desc("force F [N]").draw().map_err(|e| err(&e))?;
    let colours = [RGBColor(0, 90, 170), RGBColor(200, 60, 30), RGBColor(30, 140, 60), RGBColor(120, 60, 160)];
    for (k, c) in curves.iter().enumerate() {
        let col = colours[k % colours.len()];
        let n = c.d_mm.len().min(c.f_measured_n.len());
        let stride = (n / 120).max(1);
        chart
            .draw_series(
                (0..n).step_by(stride).map(|i| Circle::new((c.d_mm[i], c.f_measured_n[i]), 2, col.stroke_width(1))),
            )
            .map_err(|e| err(&e))?
            .label(format!("{} measured", c.label))
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, col.stroke_width(1)));
        chart
            .draw_series(LineSeries::new(c.d_mm.iter().copied().zip(c.f_fitted_n.iter().copied()), col.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(format!("{} fitted (Eq. 1)", c.label))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| err(&e))?;
    Ok(())
}
