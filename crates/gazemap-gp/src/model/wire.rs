//! Versioned serialization of a [`GpModel`] to JSON and to compact binary (postcard followed
//! by a CRC-32), as strings and bytes, never files; decoding validates every field (finite
//! numbers, consistent shapes, factors with a positive diagonal).
//!
//! **Versions.** 3 adds the input-dependent noise function (`noise`, the last field; `null`
//! for one noise level). Version-2 files still load, as homoscedastic models: in JSON the
//! missing key defaults to none; in postcard, where fields have no names, a version-2 payload
//! is exactly a version-3 payload without the final `Option` tag, so the tag of `None` (one
//! zero byte) is appended before decoding.

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use super::{FitReport, GpModel, Predictor};
use crate::data::Basis;
use crate::error::{GpError, Result};
use crate::kernel::{AnyKernel, KernelKind};
use crate::params::{BetaMode, Hyperparameters, Method};

/// Version of the serialized model layout written by this build.
pub const FORMAT_VERSION: u32 = 3;

/// The oldest layout this build reads (version 2: no noise function).
const OLDEST_READABLE_VERSION: u32 = 2;

impl GpModel {
    /// Serializes to JSON (see [`GpModel::from_json`]). Floats round-trip exactly.
    pub fn to_json(&self) -> String {
        serde_json::to_string(&Wire::from(self)).expect("a model always serializes to JSON")
    }

    /// Loads a model from JSON written by [`GpModel::to_json`].
    pub fn from_json(s: &str) -> Result<Self> {
        let w: Wire = serde_json::from_str(s).map_err(|e| GpError::Decode {
            format: "json",
            message: e.to_string(),
        })?;
        w.try_into()
    }

    /// Serializes to the compact binary form: postcard, followed by the CRC-32 (IEEE,
    /// little-endian) of the postcard bytes, so a corrupted file is refused on load.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out =
            postcard::to_stdvec(&Wire::from(self)).expect("a model always serializes to postcard");
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Loads a model from bytes written by [`GpModel::to_bytes`]: the checksum first, then the
    /// fields (every number finite, shapes consistent, factors with a positive diagonal).
    pub fn from_bytes(b: &[u8]) -> Result<Self> {
        let decode = |message: String| GpError::Decode {
            format: "postcard",
            message,
        };
        let (payload, crc) = b
            .split_last_chunk::<4>()
            .ok_or_else(|| decode("truncated: shorter than its checksum".into()))?;
        let (expected, found) = (u32::from_le_bytes(*crc), crc32fast::hash(payload));
        if expected != found {
            return Err(decode(format!(
                "checksum mismatch (stored {expected:08x}, computed {found:08x}): the file is \
                 corrupted or truncated, or was written before checksums (re-fit it)"
            )));
        }
        // The version is the payload's first field (a varint).
        let (version, _) = postcard::take_from_bytes::<u32>(payload)
            .map_err(|e| decode(format!("no format version: {e}")))?;
        let w: Wire = if version == OLDEST_READABLE_VERSION {
            let mut padded = payload.to_vec();
            padded.push(0); // `noise: None`
            postcard::from_bytes(&padded)
        } else {
            postcard::from_bytes(payload)
        }
        .map_err(|e| decode(e.to_string()))?;
        w.try_into()
    }
}

/// Packs the lower triangle of a square matrix, column by column.
fn pack_lower(a: MatRef<'_, f64>) -> Vec<f64> {
    let m = a.nrows();
    assert_eq!(a.ncols(), m, "packing a non-square factor");
    let mut out = Vec::with_capacity(m * (m + 1) / 2);
    for j in 0..m {
        out.extend_from_slice(&crate::linalg::col(a, j)[j..]);
    }
    out
}

/// [`unpack_lower`] of a Cholesky factor, whose diagonal must be positive.
fn unpack_factor(p: &[f64], m: usize) -> Result<Mat<f64>> {
    let a = unpack_lower(p, m)?;
    if let Some(j) = (0..m).find(|&j| a[(j, j)].is_nan() || a[(j, j)] <= 0.0) {
        return Err(GpError::Decode {
            format: "model",
            message: format!(
                "the Cholesky factor's diagonal entry {j} is {}, not positive",
                a[(j, j)]
            ),
        });
    }
    Ok(a)
}

/// The m×m lower-triangular matrix of a packed lower triangle (strict upper triangle zero).
fn unpack_lower(p: &[f64], m: usize) -> Result<Mat<f64>> {
    if p.len() != m * (m + 1) / 2 {
        return Err(GpError::Decode {
            format: "model",
            message: format!(
                "packed factor has {} values, expected {}",
                p.len(),
                m * (m + 1) / 2
            ),
        });
    }
    let mut a = Mat::zeros(m, m);
    let mut k = 0;
    for j in 0..m {
        let len = m - j;
        a.col_as_slice_mut(j)[j..].copy_from_slice(&p[k..k + len]);
        k += len;
    }
    Ok(a)
}

/// A column-major copy of a matrix.
fn to_vec(a: MatRef<'_, f64>) -> Vec<f64> {
    (0..a.ncols())
        .flat_map(|j| crate::linalg::col(a, j).iter().copied())
        .collect()
}

/// Length scales as a number (isotropic) or an array (ARD) in JSON; always a sequence in
/// binary formats (postcard cannot decode self-describing unions).
mod length_scale_serde {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Either {
        One(f64),
        Many(Vec<f64>),
    }

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() && v.len() == 1 {
            v[0].serialize(s)
        } else {
            v.serialize(s)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        if d.is_human_readable() {
            Ok(match Either::deserialize(d)? {
                Either::One(x) => vec![x],
                Either::Many(v) => v,
            })
        } else {
            Vec::deserialize(d)
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireHyper {
    sigma_f: f64,
    #[serde(with = "length_scale_serde")]
    length_scale: Vec<f64>,
    sigma_n: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WirePredictor {
    dim: usize,
    /// Row-major centres.
    centers: Vec<f64>,
    weights: Vec<f64>,
    /// Packed lower triangle of L.
    l: Vec<f64>,
    l_b: Option<Vec<f64>>,
    marginal_g: Option<Vec<f64>>,
    marginal_l_a: Option<Vec<f64>>,
}

/// The serialized layout (format version 2: version 1 had no warm-start fields in the report).
/// Unknown keys are errors (usually typos), as in gazemap's other JSON files.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Wire {
    format_version: u32,
    method: Method,
    basis: Basis,
    kernel: KernelKind,
    beta_mode: BetaMode,
    n_train: usize,
    hyperparameters: WireHyper,
    beta: Vec<f64>,
    log_marginal_likelihood: f64,
    fit: FitReport,
    predictor: WirePredictor,
    /// The input-dependent noise function (format version 3; absent = one noise level).
    #[serde(default)]
    noise: Option<crate::noise::NoiseFunction>,
}

impl From<&GpModel> for Wire {
    fn from(m: &GpModel) -> Self {
        let pr = &m.predictor;
        Wire {
            format_version: FORMAT_VERSION,
            method: m.method,
            basis: pr.basis,
            kernel: pr.kernel.kind(),
            beta_mode: m.beta_mode,
            n_train: m.n_train,
            hyperparameters: WireHyper {
                sigma_f: m.hyper.sigma_f,
                length_scale: m.hyper.length_scale.clone(),
                sigma_n: m.hyper.sigma_n,
            },
            beta: pr.beta.clone(),
            log_marginal_likelihood: m.lml,
            fit: m.report.clone(),
            predictor: WirePredictor {
                dim: pr.dim,
                centers: pr.centers.clone(),
                weights: pr.weights.clone(),
                l: pack_lower(pr.l.as_ref()),
                l_b: pr.l_b.as_ref().map(|l| pack_lower(l.as_ref())),
                marginal_g: pr.marginal.as_ref().map(|(g, _)| to_vec(g.as_ref())),
                marginal_l_a: pr.marginal.as_ref().map(|(_, l)| to_vec(l.as_ref())),
            },
            noise: m.hyper.noise.clone(),
        }
    }
}

impl TryFrom<Wire> for GpModel {
    type Error = GpError;
    fn try_from(w: Wire) -> Result<Self> {
        if !(OLDEST_READABLE_VERSION..=FORMAT_VERSION).contains(&w.format_version) {
            return Err(GpError::FormatVersion {
                found: w.format_version,
                supported: FORMAT_VERSION,
            });
        }
        let hyper = Hyperparameters {
            sigma_f: w.hyperparameters.sigma_f,
            length_scale: w.hyperparameters.length_scale,
            sigma_n: w.hyperparameters.sigma_n,
            noise: w.noise,
        };
        hyper.check(true)?;
        if let Some(f) = &hyper.noise {
            f.check(w.predictor.dim).map_err(|e| GpError::Decode {
                format: "model",
                message: format!("the noise function: {e}"),
            })?;
        }
        let kernel = AnyKernel::new(w.kernel, &hyper.length_scale)?;
        let wp = w.predictor;
        let m = wp.weights.len();
        let p = w.beta.len();
        if m == 0 {
            return Err(GpError::Decode {
                format: "model",
                message: "the model has no centres".into(),
            });
        }
        if wp.dim == 0 || wp.centers.len() != m * wp.dim {
            return Err(GpError::Decode {
                format: "model",
                message: "centres do not match weights and dimension".into(),
            });
        }
        if w.kernel == KernelKind::ArdSquaredExponential && hyper.length_scale.len() != wp.dim {
            return Err(GpError::Decode {
                format: "model",
                message: "ARD length scales do not match the dimension".into(),
            });
        }
        let marginal = match (wp.marginal_g, wp.marginal_l_a) {
            (Some(g), Some(l_a)) if g.len() == m * p && l_a.len() == p * p => Some((g, l_a)),
            (None, None) => None,
            _ => {
                return Err(GpError::Decode {
                    format: "model",
                    message: "inconsistent marginal-beta factors".into(),
                });
            }
        };
        // Every stored number must be finite, and the triangular factors' diagonals positive:
        // a corrupted value would otherwise predict nonsense without a word.
        let fields: [(&str, &[f64]); 5] = [
            ("centres", &wp.centers),
            ("weights", &wp.weights),
            ("beta", &w.beta),
            ("factor", &wp.l),
            ("basis factor", wp.l_b.as_deref().unwrap_or(&[])),
        ];
        for (name, values) in fields {
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(GpError::Decode {
                    format: "model",
                    message: format!("{name}[{i}] = {} is not a finite number", values[i]),
                });
            }
        }
        if let Some((g, l_a)) = &marginal
            && g.iter().chain(l_a).any(|v| !v.is_finite())
        {
            return Err(GpError::Decode {
                format: "model",
                message: "the marginal-beta factors hold a non-finite number".into(),
            });
        }
        let expected_p = w.basis.n_functions(wp.dim, p);
        if expected_p != p {
            return Err(GpError::Decode {
                format: "model",
                message: format!(
                    "basis {:?} needs {expected_p} coefficients, found {p}",
                    w.basis
                ),
            });
        }
        let predictor = Predictor {
            kernel,
            centers_cols: Predictor::columns(&wp.centers, wp.dim),
            centers: wp.centers,
            dim: wp.dim,
            weights: wp.weights,
            sigma_f2: hyper.sigma_f * hyper.sigma_f,
            noise_var: hyper.sigma_n * hyper.sigma_n,
            noise: hyper.noise.clone(),
            basis: w.basis,
            beta: w.beta,
            l: unpack_factor(&wp.l, m)?,
            l_b: wp.l_b.map(|l| unpack_factor(&l, m)).transpose()?,
            marginal: marginal.map(|(g, l_a)| {
                (
                    MatRef::from_column_major_slice(&g, m, p).to_owned(),
                    MatRef::from_column_major_slice(&l_a, p, p).to_owned(),
                )
            }),
        };
        predictor.assert_shapes();
        Ok(GpModel {
            method: w.method,
            beta_mode: w.beta_mode,
            hyper,
            lml: w.log_marginal_likelihood,
            n_train: w.n_train,
            report: w.fit,
            predictor,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_roundtrip() {
        let a = [1.0, 2.0, 3.0, 0.0, 4.0, 5.0, 0.0, 0.0, 6.0];
        let a = MatRef::from_column_major_slice(&a, 3, 3);
        assert_eq!(pack_lower(a), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(unpack_lower(&pack_lower(a), 3).unwrap(), a.to_owned());
    }
}
