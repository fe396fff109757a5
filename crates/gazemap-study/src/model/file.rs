//! The gaze model's file: magic bytes, a JSON header (schema, options, per phase the training
//! drivers, search reports, calibration and the coregionalized GP's parameters), then each GP in
//! the GP crate's compact binary form, and a CRC-32 of the whole file. Schema:
//! `docs/formats.md`, *Gaze model*.

use std::collections::BTreeMap;

use gazemap_formats::Phase;
use gazemap_gp::{FitReport, GpModel};
use serde::{Deserialize, Serialize};

use super::{AngleModel, GazeModel, GazeModelParams, IcmPart, PhaseModel, icm};
use crate::StudyError;
use crate::pose_norm::{PoseNormalization, check_scale};

/// Schema of the model file's `pose_normalization` field (issue 16). A file without the field
/// (written before it) reads as Eq. 1.
pub const POSE_NORMALIZATION_SCHEMA: &str = "gazemap.pose_normalization/1";

/// The model file's `pose_normalization` field: the method and, for road-anchored, the pooled
/// scale of each phase (metres and radians, `[x, y, z, α, β, γ]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseNormalizationHeader {
    schema: String,
    method: PoseNormalization,
    #[serde(default)]
    scale: BTreeMap<Phase, [f64; 6]>,
}

/// Schema name of serialized gaze models.
pub const MODEL_SCHEMA: &str = "gazemap.gaze_model/2";
/// Magic bytes of a serialized gaze model (version 2: a CRC-32 of the whole file at its end).
const MODEL_MAGIC: &[u8; 16] = b"gazemap-gaze/2\0\0";
/// Magic bytes of the first version (no checksum), refused with a clear message.
const MODEL_MAGIC_V1: &[u8; 16] = b"gazemap-gaze/1\0\0";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    schema: String,
    params: GazeModelParams,
    phases: Vec<PhaseHeader>,
    #[serde(default)]
    pose_normalization: Option<PoseNormalizationHeader>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PhaseHeader {
    phase: Phase,
    drivers: Vec<String>,
    frames: usize,
    search: [FitReport; 2],
    theta_bytes: usize,
    phi_bytes: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    calibration: Option<crate::conformal::Calibration>,
    /// The coregionalized GP (absent: independent angles).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    icm: Option<icm::IcmStored>,
}

impl GazeModel {
    /// Serializes: magic, a JSON header (schema, options, training drivers), then each GP in
    /// the GP crate's compact binary form.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bodies = Vec::new();
        let phases = self
            .phases
            .iter()
            .map(|(phase, m)| {
                let t = m.theta.to_bytes();
                let p = m.phi.to_bytes();
                let h = PhaseHeader {
                    phase: *phase,
                    drivers: m.drivers.clone(),
                    frames: m.frames,
                    search: m.search.clone(),
                    theta_bytes: t.len(),
                    phi_bytes: p.len(),
                    calibration: m.calibration.clone(),
                    icm: m.icm.as_ref().map(|i| i.stored().clone()),
                };
                bodies.extend(t);
                bodies.extend(p);
                h
            })
            .collect();
        let header = Header {
            schema: MODEL_SCHEMA.to_owned(),
            params: self.params,
            phases,
            pose_normalization: Some(PoseNormalizationHeader {
                schema: POSE_NORMALIZATION_SCHEMA.to_owned(),
                method: self.params.pose_normalization,
                scale: self.pose_scale.clone(),
            }),
        };
        let json = serde_json::to_vec(&header).expect("the header serializes");
        let mut out = Vec::with_capacity(MODEL_MAGIC.len() + 8 + json.len() + bodies.len());
        out.extend_from_slice(MODEL_MAGIC);
        out.extend_from_slice(&(json.len() as u64).to_le_bytes());
        out.extend_from_slice(&json);
        out.extend_from_slice(&bodies);
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Loads a model written by [`GazeModel::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, StudyError> {
        let bad = |message: String| StudyError::ModelFile { message };
        if bytes.starts_with(MODEL_MAGIC_V1) {
            return Err(bad(
                "written by an older gazemap (format 1, without a checksum): train it again"
                    .to_owned(),
            ));
        }
        let (bytes, crc) = bytes
            .split_last_chunk::<4>()
            .ok_or_else(|| bad("not a gazemap gaze model (too short)".to_owned()))?;
        let rest = bytes
            .strip_prefix(MODEL_MAGIC.as_slice())
            .ok_or_else(|| bad("not a gazemap gaze model (bad magic bytes)".to_owned()))?;
        let (expected, found) = (u32::from_le_bytes(*crc), crc32fast::hash(bytes));
        if expected != found {
            return Err(bad(format!(
                "checksum mismatch (stored {expected:08x}, computed {found:08x}): the file is \
                 corrupted or truncated"
            )));
        }
        let (len, rest) = rest
            .split_first_chunk::<8>()
            .ok_or_else(|| bad("truncated header".to_owned()))?;
        let len = usize::try_from(u64::from_le_bytes(*len))
            .map_err(|_| bad("header length overflows".to_owned()))?;
        if rest.len() < len {
            return Err(bad("truncated header".to_owned()));
        }
        let header: Header =
            serde_json::from_slice(&rest[..len]).map_err(|e| bad(format!("header: {e}")))?;
        if header.schema != MODEL_SCHEMA {
            return Err(bad(format!(
                "schema {:?}, this build reads {MODEL_SCHEMA:?}",
                header.schema
            )));
        }
        let mut body = &rest[len..];
        let mut take = |n: usize, what: &str| -> Result<GpModel, StudyError> {
            if body.len() < n {
                return Err(bad(format!("truncated {what} GP")));
            }
            let (head, tail) = body.split_at(n);
            body = tail;
            GpModel::from_bytes(head).map_err(|e| bad(format!("{what} GP: {e}")))
        };
        let mut phases = BTreeMap::new();
        for h in header.phases {
            let theta = take(h.theta_bytes, "theta")?;
            let phi = take(h.phi_bytes, "phi")?;
            for (what, gp) in [("theta", &theta), ("phi", &phi)] {
                if gp.dim() != 6 {
                    return Err(bad(format!("{what} GP has {} inputs, not 6", gp.dim())));
                }
            }
            phases.insert(
                h.phase,
                PhaseModel {
                    theta,
                    phi,
                    search: h.search,
                    drivers: h.drivers,
                    frames: h.frames,
                    calibration: h.calibration,
                    icm: h.icm.map(IcmPart::from_stored).transpose()?,
                },
            );
        }
        if !body.is_empty() {
            return Err(bad(format!("{} trailing bytes", body.len())));
        }
        let mut params = header.params;
        let coregionalized = params.angles == AngleModel::Coregionalized;
        if let Some((phase, _)) = phases
            .iter()
            .find(|(_, m)| m.icm.is_some() != coregionalized)
        {
            return Err(bad(format!(
                "the options say {} angles, the {phase} model {} a coregionalized GP",
                params.angles.as_str(),
                if coregionalized { "has no" } else { "has" }
            )));
        }
        let mut pose_scale = BTreeMap::new();
        if let Some(n) = header.pose_normalization {
            if n.schema != POSE_NORMALIZATION_SCHEMA {
                return Err(bad(format!(
                    "pose_normalization schema {:?}, this build reads {POSE_NORMALIZATION_SCHEMA:?}",
                    n.schema
                )));
            }
            if n.method.uses_pooled_scale() {
                for phase in phases.keys() {
                    let s = n.scale.get(phase).ok_or_else(|| {
                        bad(format!(
                            "road-anchored model without a pooled scale for {phase}"
                        ))
                    })?;
                    check_scale(*phase, s).map_err(|e| bad(e.to_string()))?;
                }
            }
            params.pose_normalization = n.method;
            pose_scale = n.scale;
        }
        Ok(Self {
            params,
            phases,
            pose_scale,
        })
    }
}
