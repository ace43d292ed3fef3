//! Stages `ingest_instron` and `fit_contact`: Instron exports to the Eq. 1
//! parameters of each material and region (P Sec. 2.1, MODEL.md 12).

use crate::contact::Eq1Params;
use crate::pipeline::Artifact;
use anyhow::{Result, anyhow};

/// (RF, FF) Eq. 1 parameters of a material from the fit_contact artifact's
/// `parameters.parquet` (columns material, region, alpha1, alpha2, alpha3, beta).
pub fn fitted_parameters(fit: &Artifact, material: &str) -> Result<(Eq1Params, Eq1Params)> {
    let t = fit.table("parameters")?;
    let (mat, reg) = (t.str("material")?, t.str("region")?);
    let (a1, a2, a3, b) = (t.f64("alpha1")?, t.f64("alpha2")?, t.f64("alpha3")?, t.f64("beta")?);
    let find = |region: &str| {
        (0..t.n_rows())
            .find(|&i| mat[i] == material && reg[i] == region)
            .map(|i| Eq1Params { alpha1: a1[i], alpha2: a2[i], alpha3: a3[i], beta: b[i] })
            .ok_or_else(|| anyhow!("fit_contact has no {material}/{region} parameters"))
    };
    Ok((find("rf")?, find("ff")?))
}
