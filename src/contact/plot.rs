//! P Fig. 5-like figure: measured vs fitted force–deformation loops (SVG).
//!
//! SVG only: the crate's plotters has just the SVG backend, whose text is
//! written as SVG `<text>` and needs no font files at run time. A PNG would need
//! a rasteriser with a bundled font (e.g. resvg plus a font crate); that adds a
//! large dependency tree and was not done here.

use crate::contact::fit::AveragedSetup;
use crate::contact::law::Eq1Params;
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

/// Draws measured (markers) and fitted (lines) force over deformation for each
/// curve into an SVG file of `size` pixels (P Fig. 5 shows RF-1 of both materials).
pub fn plot_fit_svg(path: &Path, title: &str, curves: &[FitCurve], size: (u32, u32)) -> Result<(), PlotError> {
    if curves.is_empty() || curves.iter().all(|c| c.d_mm.is_empty()) {
        return Err(PlotError::Empty);
    }
    let err = |e: &dyn std::fmt::Display| PlotError::Draw { path: path.display().to_string(), msg: e.to_string() };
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
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..d_max, f_min..f_max)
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
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
