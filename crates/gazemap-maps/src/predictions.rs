//! The predictions JSON Lines that `gazemap render --predictions` reads: what `gazemap
//! predict` writes (`gazemap_study::stream::PredictedFrame::to_json`, schema in
//! `docs/formats.md`), parsed back line by line. Parsing a string is all this module does; the
//! binary reads the file.

use gazemap_formats::Phase;
use gazemap_study::{GazeDistribution, RegionKind};
use serde_json::Value;

/// One parsed record.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionRecord {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index.
    pub frame: u64,
    /// The prediction (model space), its region kind and the space's name; `None` for a frame
    /// without a head pose or without normalization statistics.
    pub prediction: Option<(GazeDistribution, RegionKind, String)>,
}

/// Why a line is not a prediction record.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct PredictionLineError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// Parses line `line` (1-based, for messages) of a predictions file.
pub fn parse_prediction_line(
    text: &str,
    line: usize,
) -> Result<PredictionRecord, PredictionLineError> {
    let err = |message: String| PredictionLineError { line, message };
    let v: Value = serde_json::from_str(text).map_err(|e| err(format!("not JSON: {e}")))?;
    let s = |key: &str| -> Result<&str, PredictionLineError> {
        v.get(key)
            .and_then(Value::as_str)
            .ok_or_else(|| err(format!("`{key}` is missing or not text")))
    };
    let num = |key: &str| -> Result<f64, PredictionLineError> {
        v.get(key)
            .and_then(Value::as_f64)
            .filter(|x| x.is_finite())
            .ok_or_else(|| err(format!("`{key}` is missing or not a finite number")))
    };
    let driver = s("driver")?.to_owned();
    let phase: Phase = s("phase")?.parse().map_err(|e: String| err(e))?;
    let frame = v
        .get("frame")
        .and_then(Value::as_u64)
        .ok_or_else(|| err("`frame` is missing or not a non-negative integer".to_owned()))?;
    let predicted = v.get("theta_deg").is_some();
    let prediction = if predicted {
        let sd_theta = num("sigma_theta_deg")?.to_radians();
        let sd_phi = num("sigma_phi_deg")?.to_radians();
        if !(sd_theta > 0.0 && sd_phi > 0.0) {
            return Err(err("standard deviations must be positive".to_owned()));
        }
        let kind = match v.pointer("/region/kind").and_then(Value::as_str) {
            Some("ellipse") | None => RegionKind::Ellipse,
            Some("per_axis") => RegionKind::PerAxis,
            Some(other) => return Err(err(format!("unknown region kind `{other}`"))),
        };
        Some((
            GazeDistribution {
                theta: num("theta_deg")?.to_radians(),
                phi: num("phi_deg")?.to_radians(),
                sd_theta,
                sd_phi,
            },
            kind,
            s("space")?.to_owned(),
        ))
    } else {
        None
    };
    Ok(PredictionRecord {
        driver,
        phase,
        frame,
        prediction,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_what_predict_writes() {
        let line = r#"{"driver":"d01","phase":"driving","frame":12,"time_s":0.4,"missing":false,"space":"eq1_scaled","theta_deg":10.0,"phi_deg":-5.0,"sigma_theta_deg":2.0,"sigma_phi_deg":3.0,"region":{"kind":"per_axis","level":0.95,"semi_axes_deg":[3.9,5.8]},"solid_angle_sr":0.01,"sphere_share":0.001,"gaze_camera":{"theta_deg":1.0,"phi_deg":2.0}}"#;
        let r = parse_prediction_line(line, 1).unwrap();
        assert_eq!(
            (r.driver.as_str(), r.phase, r.frame),
            ("d01", Phase::Driving, 12)
        );
        let (d, kind, space) = r.prediction.unwrap();
        assert!((d.theta - 10f64.to_radians()).abs() < 1e-15);
        assert_eq!((kind, space.as_str()), (RegionKind::PerAxis, "eq1_scaled"));
        let missing = r#"{"driver":"d01","phase":"parked","frame":3,"time_s":0.1,"missing":true}"#;
        assert!(
            parse_prediction_line(missing, 2)
                .unwrap()
                .prediction
                .is_none()
        );
        let bad =
            parse_prediction_line(r#"{"driver":"d01","phase":"x","frame":1}"#, 7).unwrap_err();
        assert_eq!(bad.line, 7);
        assert!(parse_prediction_line("{", 1).is_err());
    }
}
