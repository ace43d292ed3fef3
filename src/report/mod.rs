//! The study report: figures (SVG) and an HTML + Markdown document built only
//! from artifacts, with the artifact keys behind every number.

pub mod animation;
pub mod design;
pub mod doc;
pub mod figures;
pub mod fit_plot;
pub mod fonts;
pub mod gaps;
pub mod sections;
