//! The JSON form of a DMP, with the paper's symbols as field names.

use crate::basis::Kernels;
use crate::dmp::{Dmp, Gains};
use crate::error::PolicyError;
use crate::speed::{DEFAULT_NU_MIN, SpeedProfile};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The speed profile's JSON form: `{centers, widths, weights, nu_min}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedFile {
    /// Centres of the speed kernels.
    pub centers: Vec<f64>,
    /// Widths of the speed kernels.
    pub widths: Vec<f64>,
    /// v.
    pub weights: Vec<f64>,
    /// The floor ν_min (defaults to [`DEFAULT_NU_MIN`] when absent).
    #[serde(default = "default_nu_min")]
    pub nu_min: f64,
}

fn default_nu_min() -> f64 {
    DEFAULT_NU_MIN
}

/// A DMP's JSON form: `tau`, `alpha_z`, `beta_z`, `alpha_x`, `centers`, `widths`,
/// `weights` (one row per DOF), `goal`, `start`, and optionally `speed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpFile {
    /// τ.
    pub tau: f64,
    /// α_z.
    pub alpha_z: f64,
    /// β_z.
    pub beta_z: f64,
    /// α_x.
    pub alpha_x: f64,
    /// Kernel centres c_i.
    pub centers: Vec<f64>,
    /// Kernel widths h_i.
    pub widths: Vec<f64>,
    /// w, one row of K weights per DOF.
    pub weights: Vec<Vec<f64>>,
    /// g.
    pub goal: Vec<f64>,
    /// y₀.
    pub start: Vec<f64>,
    /// The speed profile ν(x), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<SpeedFile>,
}

impl From<Dmp> for DmpFile {
    fn from(d: Dmp) -> Self {
        let k = d.n_kernels();
        Self {
            tau: d.tau,
            alpha_z: d.gains.alpha_z,
            beta_z: d.gains.beta_z,
            alpha_x: d.gains.alpha_x,
            centers: d.kernels.centers().to_vec(),
            widths: d.kernels.widths().to_vec(),
            weights: d.weights.chunks_exact(k).map(<[f64]>::to_vec).collect(),
            goal: d.goal,
            start: d.start,
            speed: d.speed.map(|s| SpeedFile {
                centers: s.kernels().centers().to_vec(),
                widths: s.kernels().widths().to_vec(),
                weights: s.weights().to_vec(),
                nu_min: s.nu_min(),
            }),
        }
    }
}

impl TryFrom<DmpFile> for Dmp {
    type Error = PolicyError;

    fn try_from(f: DmpFile) -> Result<Self, PolicyError> {
        let kernels = Kernels::new(f.centers, f.widths)?;
        let k = kernels.len();
        if let Some(r) = f.weights.iter().position(|r| r.len() != k) {
            return Err(PolicyError::Malformed(format!(
                "weights row {r} has {} entries, expected {k} (one per kernel)",
                f.weights[r].len()
            )));
        }
        let w = DMatrix::from_row_iterator(f.weights.len(), k, f.weights.iter().flatten().copied());
        let gains = Gains {
            alpha_z: f.alpha_z,
            beta_z: f.beta_z,
            alpha_x: f.alpha_x,
        };
        let dmp = Dmp::new(
            f.tau,
            gains,
            kernels,
            w,
            DVector::from_vec(f.start),
            DVector::from_vec(f.goal),
        )?;
        Ok(match f.speed {
            None => dmp,
            Some(s) => {
                let profile = SpeedProfile::new(Kernels::new(s.centers, s.widths)?, s.weights)?
                    .with_nu_min(s.nu_min)?;
                dmp.with_speed(profile)
            }
        })
    }
}

impl Dmp {
    /// Parses and validates a DMP from its JSON form.
    pub fn from_json(text: &str) -> Result<Self, PolicyError> {
        parse_json(text)
    }

    /// The JSON form (pretty-printed); floats round-trip exactly.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a DMP always serialises")
    }
}

/// Parses and validates a DMP-like JSON form, any error as [`PolicyError::Malformed`].
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, PolicyError> {
    serde_json::from_str(text).map_err(|e| {
        // Errors raised while converting the parsed file already carry the prefix.
        let message = e.to_string();
        let message = message
            .strip_prefix("malformed DMP JSON: ")
            .unwrap_or(&message);
        PolicyError::Malformed(crate::limits::echo(message))
    })
}
