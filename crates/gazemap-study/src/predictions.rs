//! `gazemap predict`'s JSON Lines (schema `gazemap.prediction/1`, docs/formats.md), writer and
//! reader side by side: the record of one frame ([`PredictedFrame`], what
//! [`crate::stream::StreamPredictor`] hands out), its one line of JSON
//! ([`PredictedFrame::to_json`]), and the reader of such a line ([`parse_prediction_line`], what
//! `gazemap render --predictions` reads).
//!
//! Every line carries the `schema` key (not a header line): JSON Lines readers (`jq`, pandas'
//! `read_json(lines=True)`, DuckDB, Spark) take every line as a record of one shape, and files
//! are cut, concatenated and filtered by line tools (`head`, `cat` of a batch run's outputs,
//! `grep`), which a header would not survive. A line without the key (written before it
//! existed, the same layout) reads as version 1; a line of another schema is refused with
//! [`StudyError::PredictionSchema`]. Parsing a string is all this module does; the binary reads
//! and writes the files.

use gazemap_formats::Phase;
use gazemap_geometry::{GazeAngles, HeadPose};
use serde::ser::{Serialize, SerializeMap, Serializer};
use serde_json::Value;

use crate::StudyError;
use crate::model::TargetFrame;
use crate::normalize::MarkerMapping;
use crate::region::{ConfidenceRegion, GazeDistribution, RegionKind};

/// The `schema` key of every line of `gazemap predict`'s JSON Lines.
pub const PREDICTION_SCHEMA: &str = "gazemap.prediction/1";

/// A prediction of one frame with a head pose.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePrediction {
    /// The normalized input `[x, y, z, α, β, γ]` (Eq. 1).
    pub input: [f64; 6],
    /// μθ, μφ, σθ, σφ in the model's angle space.
    pub distribution: GazeDistribution,
    /// The confidence region.
    pub region: ConfidenceRegion,
    /// Its physical solid angle, steradians.
    pub solid_angle_sr: f64,
    /// The mean direction in the driver-camera frame.
    pub gaze_camera: GazeAngles,
    /// The measured head pose of the frame (its position is the apex of the gaze directions).
    pub pose: HeadPose,
    /// The map of the model's angle space to the driver-camera frame for this driver and phase
    /// (what the zone probabilities of `gazemap attend` integrate through).
    pub target_frame: TargetFrame,
    /// With a calibrated model and the ellipse region: the zone, `Σ`, `q` and `c`.
    pub calibrated: Option<CalibratedPrediction>,
}

/// A calibrated model's prediction of a frame (preset `calibrated`, ellipse regions): the
/// region is `ΔᵀΣ⁻¹Δ ≤ q` (a rotated ellipse), the calibrated density `N(μ, cΣ)` (what the
/// calibrated NLPD scores, the maps draw and the zone masses integrate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibratedPrediction {
    /// The predicted zone.
    pub zone: crate::conformal::Zone,
    /// `Σ = [Σθθ, Σθφ, Σφφ]`, radians² (model space).
    pub covariance: [f64; 3],
    /// The score threshold `q` of the prediction's level.
    pub threshold: f64,
    /// `c` (1 without conformal calibration).
    pub density_scale: f64,
}

/// What a frame gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The frame has no head pose.
    Missing,
    /// The driver and phase have no normalization statistics (yet, in running mode).
    NoStatistics {
        /// Why.
        reason: String,
    },
    /// The predicted distribution.
    Predicted(Box<FramePrediction>),
}

/// One output record.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedFrame {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index.
    pub frame: u64,
    /// Time, seconds.
    pub time_s: f64,
    /// The result.
    pub outcome: Outcome,
    /// The model's angle space (`driver_camera`, `eq1_scaled`, `mean_head_frame`).
    pub space: &'static str,
    /// The frame came while its driver's normalization was still calibrating (Eq. 1's and the
    /// calibration segment's warm-up frames, held back and predicted when it ends; the first
    /// `warmup_s` seconds of a road-anchored or offset normalization, predicted at once with
    /// the road pose found so far). Never in whole-input mode.
    pub calibrating: bool,
}

impl PredictedFrame {
    /// The JSON Lines record of `gazemap predict` (one line, no newline): schema, driver, phase,
    /// frame, time_s, missing; for a prediction, the angles in degrees, the region, the solid
    /// angle and the driver-camera direction; without statistics, `error`. The keys are in
    /// sorted order (as a `serde_json` object writes them).
    pub fn to_json(&self) -> String {
        let mut out = Vec::with_capacity(640);
        self.write_json(&mut out);
        String::from_utf8(out).expect("serde_json writes UTF-8")
    }

    /// Appends [`PredictedFrame::to_json`]'s text to `out` (written straight from the frame,
    /// no JSON value built: `gazemap predict` reuses one buffer for every record).
    pub fn write_json(&self, out: &mut Vec<u8>) {
        serde_json::to_writer(out, &Record(self)).expect("writing JSON into memory cannot fail");
    }
}

/// The record of a frame, its keys sorted (the order of the `serde_json` object the record
/// was once built as: a test checks the text against that object's).
struct Record<'a>(&'a PredictedFrame);

impl Serialize for Record<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let f = self.0;
        let deg = f64::to_degrees;
        let p = match &f.outcome {
            Outcome::Predicted(p) => Some(&**p),
            _ => None,
        };
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("calibrating", &f.calibrating)?;
        m.serialize_entry("driver", &f.driver)?;
        if let Outcome::NoStatistics { reason } = &f.outcome {
            m.serialize_entry("error", reason)?;
        }
        m.serialize_entry("frame", &f.frame)?;
        if let Some(p) = p {
            m.serialize_entry("gaze_camera", &GazeCamera(&p.gaze_camera))?;
        }
        m.serialize_entry("missing", &matches!(f.outcome, Outcome::Missing))?;
        m.serialize_entry("phase", f.phase.as_str())?;
        if let Some(p) = p {
            m.serialize_entry("phi_deg", &deg(p.distribution.phi))?;
            m.serialize_entry("region", &Region(p))?;
        }
        m.serialize_entry("schema", PREDICTION_SCHEMA)?;
        if let Some(p) = p {
            let d = &p.distribution;
            m.serialize_entry("sigma_phi_deg", &deg(d.sd_phi))?;
            m.serialize_entry("sigma_theta_deg", &deg(d.sd_theta))?;
            m.serialize_entry("solid_angle_sr", &p.solid_angle_sr)?;
            m.serialize_entry("space", f.space)?;
            m.serialize_entry(
                "sphere_share",
                &ConfidenceRegion::sphere_share(p.solid_angle_sr),
            )?;
            m.serialize_entry("theta_deg", &deg(d.theta))?;
        }
        m.serialize_entry("time_s", &f.time_s)?;
        m.end()
    }
}

/// The record's `gaze_camera` object (degrees).
struct GazeCamera<'a>(&'a GazeAngles);

impl Serialize for GazeCamera<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(2))?;
        m.serialize_entry("phi_deg", &self.0.phi.to_degrees())?;
        m.serialize_entry("theta_deg", &self.0.theta.to_degrees())?;
        m.end()
    }
}

/// The record's `region` object: kind, level, semi-axes (degrees); with a calibrated model
/// also the shear and `calibrated`.
struct Region<'a>(&'a FramePrediction);

impl Serialize for Region<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let (r, c) = (&self.0.region, &self.0.calibrated);
        let deg = f64::to_degrees;
        let mut m = s.serialize_map(None)?;
        if let Some(c) = c {
            m.serialize_entry("calibrated", &Calibrated(c))?;
        }
        m.serialize_entry("kind", r.kind.as_str())?;
        m.serialize_entry("level", &r.level)?;
        m.serialize_entry("semi_axes_deg", &[deg(r.half_theta), deg(r.half_phi)])?;
        if c.is_some() {
            m.serialize_entry("shear", &r.shear)?;
        }
        m.end()
    }
}

/// The region's `calibrated` object (the covariance in degrees²).
struct Calibrated<'a>(&'a CalibratedPrediction);

impl Serialize for Calibrated<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let c = self.0;
        let d2 = 1f64.to_degrees().powi(2);
        let cov = c.covariance;
        let mut m = s.serialize_map(Some(4))?;
        m.serialize_entry("covariance_deg2", &[cov[0] * d2, cov[1] * d2, cov[2] * d2])?;
        m.serialize_entry("density_scale", &c.density_scale)?;
        m.serialize_entry("threshold", &c.threshold)?;
        m.serialize_entry("zone", &c.zone)?;
        m.end()
    }
}

/// The name of a marker mapping's angle space in the output.
pub fn space_name(mapping: MarkerMapping) -> &'static str {
    match mapping {
        MarkerMapping::None => "driver_camera",
        MarkerMapping::Eq1 => "eq1_scaled",
        MarkerMapping::MeanHeadFrame => "mean_head_frame",
    }
}

/// One record read back from `gazemap predict`'s JSON Lines.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictionRecord {
    /// Driver id.
    pub driver: String,
    /// Phase.
    pub phase: Phase,
    /// Frame index.
    pub frame: u64,
    /// The prediction (model space, radians), its region kind and the space's name; `None` for
    /// a frame without a head pose or without normalization statistics.
    pub prediction: Option<(GazeDistribution, RegionKind, String)>,
    /// A calibrated model's region (`region.calibrated`): `ΔᵀΣ⁻¹Δ ≤ threshold` at `level`.
    pub calibrated: Option<CalibratedRegion>,
}

/// The calibrated region of a prediction record (preset `calibrated`, ellipse regions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibratedRegion {
    /// `Σ = [Σθθ, Σθφ, Σφφ]`, radians² (model space).
    pub covariance: [f64; 3],
    /// The score threshold `q` of the level.
    pub threshold: f64,
    /// The level p.
    pub level: f64,
    /// `c` of the calibrated density `N(μ, cΣ)` (`None` in files written before the key).
    pub density_scale: Option<f64>,
}

/// Parses line `line` (1-based, for messages) of a predictions file: a record, or
/// [`StudyError::PredictionLine`] saying what is wrong (a line to report and skip), or
/// [`StudyError::PredictionSchema`] for a line of another schema (the whole file is of another
/// version: stop).
pub fn parse_prediction_line(text: &str, line: usize) -> Result<PredictionRecord, StudyError> {
    let err = |message: String| StudyError::PredictionLine { line, message };
    let v: Value = serde_json::from_str(text).map_err(|e| err(format!("not JSON: {e}")))?;
    match v.get("schema") {
        None => {}
        Some(Value::String(s)) if s == PREDICTION_SCHEMA => {}
        Some(Value::String(s)) => {
            return Err(StudyError::PredictionSchema {
                line,
                found: s.clone(),
                expected: PREDICTION_SCHEMA,
            });
        }
        Some(_) => return Err(err("`schema` is not text".to_owned())),
    }
    let s = |key: &str| -> Result<&str, StudyError> {
        v.get(key)
            .and_then(Value::as_str)
            .ok_or_else(|| err(format!("`{key}` is missing or not text")))
    };
    let num = |key: &str| -> Result<f64, StudyError> {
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
    let calibrated = match v.pointer("/region/calibrated") {
        None | Some(Value::Null) => None,
        Some(c) => {
            let bad = || {
                err("`region.calibrated` needs `covariance_deg2` [3 numbers], a positive `threshold` and `region.level`".to_owned())
            };
            let cov: Vec<f64> = c
                .get("covariance_deg2")
                .and_then(Value::as_array)
                .filter(|a| a.len() == 3)
                .and_then(|a| a.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
                .ok_or_else(bad)?;
            let threshold = c
                .get("threshold")
                .and_then(Value::as_f64)
                .filter(|q| *q > 0.0 && q.is_finite())
                .ok_or_else(bad)?;
            let level = v
                .pointer("/region/level")
                .and_then(Value::as_f64)
                .filter(|p| *p > 0.0 && *p < 1.0)
                .ok_or_else(bad)?;
            let r2 = 1f64.to_radians().powi(2);
            let covariance = [cov[0] * r2, cov[1] * r2, cov[2] * r2];
            let [a, b, d] = covariance;
            if !(covariance.iter().all(|x| x.is_finite()) && a > 0.0 && d > 0.0 && a * d > b * b) {
                return Err(err(
                    "`region.calibrated.covariance_deg2` is not positive definite".to_owned(),
                ));
            }
            let density_scale = match c.get("density_scale") {
                None => None,
                Some(s) => Some(
                    s.as_f64()
                        .filter(|s| *s > 0.0 && s.is_finite())
                        .ok_or_else(|| {
                            err("`region.calibrated.density_scale` is not a positive number"
                                .to_owned())
                        })?,
                ),
            };
            Some(CalibratedRegion {
                covariance,
                threshold,
                level,
                density_scale,
            })
        }
    };
    Ok(PredictionRecord {
        driver,
        phase,
        frame,
        prediction,
        calibrated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{Map, json};

    /// The record as the former writer built it (a `serde_json` object, then its text): the
    /// reference of [`PredictedFrame::write_json`].
    fn reference_json(f: &PredictedFrame) -> String {
        let mut o = Map::new();
        o.insert("schema".into(), PREDICTION_SCHEMA.into());
        o.insert("driver".into(), f.driver.clone().into());
        o.insert("phase".into(), f.phase.as_str().into());
        o.insert("frame".into(), f.frame.into());
        o.insert("time_s".into(), f.time_s.into());
        o.insert(
            "missing".into(),
            matches!(f.outcome, Outcome::Missing).into(),
        );
        o.insert("calibrating".into(), f.calibrating.into());
        match &f.outcome {
            Outcome::Missing => {}
            Outcome::NoStatistics { reason } => {
                o.insert("error".into(), reason.clone().into());
            }
            Outcome::Predicted(p) => {
                let deg = f64::to_degrees;
                let (d, r) = (&p.distribution, &p.region);
                o.insert("space".into(), f.space.into());
                o.insert("theta_deg".into(), deg(d.theta).into());
                o.insert("phi_deg".into(), deg(d.phi).into());
                o.insert("sigma_theta_deg".into(), deg(d.sd_theta).into());
                o.insert("sigma_phi_deg".into(), deg(d.sd_phi).into());
                let mut region = json!({
                    "kind": r.kind.as_str(),
                    "level": r.level,
                    "semi_axes_deg": [deg(r.half_theta), deg(r.half_phi)],
                });
                if let Some(c) = &p.calibrated {
                    let d2 = deg(1.0).powi(2);
                    let cov = c.covariance;
                    region["shear"] = r.shear.into();
                    region["calibrated"] = json!({
                        "zone": c.zone,
                        "covariance_deg2": [cov[0] * d2, cov[1] * d2, cov[2] * d2],
                        "threshold": c.threshold,
                        "density_scale": c.density_scale,
                    });
                }
                o.insert("region".into(), region);
                o.insert("solid_angle_sr".into(), p.solid_angle_sr.into());
                o.insert(
                    "sphere_share".into(),
                    ConfidenceRegion::sphere_share(p.solid_angle_sr).into(),
                );
                o.insert(
                    "gaze_camera".into(),
                    json!({
                        "theta_deg": deg(p.gaze_camera.theta),
                        "phi_deg": deg(p.gaze_camera.phi),
                    }),
                );
            }
        }
        Value::Object(o).to_string()
    }

    #[test]
    fn parses_what_predict_writes() {
        let line = r#"{"schema":"gazemap.prediction/1","driver":"d01","phase":"driving","frame":12,"time_s":0.4,"missing":false,"calibrating":false,"space":"eq1_scaled","theta_deg":10.0,"phi_deg":-5.0,"sigma_theta_deg":2.0,"sigma_phi_deg":3.0,"region":{"kind":"per_axis","level":0.95,"semi_axes_deg":[3.9,5.8]},"solid_angle_sr":0.01,"sphere_share":0.001,"gaze_camera":{"theta_deg":1.0,"phi_deg":2.0}}"#;
        let r = parse_prediction_line(line, 1).unwrap();
        assert_eq!(
            (r.driver.as_str(), r.phase, r.frame),
            ("d01", Phase::Driving, 12)
        );
        let (d, kind, space) = r.prediction.unwrap();
        assert!((d.theta - 10f64.to_radians()).abs() < 1e-15);
        assert_eq!((kind, space.as_str()), (RegionKind::PerAxis, "eq1_scaled"));
        let missing = r#"{"schema":"gazemap.prediction/1","driver":"d01","phase":"parked","frame":3,"time_s":0.1,"missing":true,"calibrating":false}"#;
        assert!(
            parse_prediction_line(missing, 2)
                .unwrap()
                .prediction
                .is_none()
        );
        let bad =
            parse_prediction_line(r#"{"driver":"d01","phase":"x","frame":1}"#, 7).unwrap_err();
        assert!(
            matches!(bad, StudyError::PredictionLine { line: 7, .. }),
            "{bad}"
        );
        assert!(parse_prediction_line("{", 1).is_err());
        assert!(r.calibrated.is_none());
        // A calibrated model's region: the covariance back in radians², the threshold, the
        // level; a covariance that is not positive definite is an error on its line.
        let calibrated = line.replace(
            r#""region":{"kind":"per_axis","level":0.95,"semi_axes_deg":[3.9,5.8]}"#,
            r#""region":{"kind":"ellipse","level":0.5,"semi_axes_deg":[3.9,5.8],"shear":0.3,"calibrated":{"zone":{"marker":7},"covariance_deg2":[4.0,1.2,9.0],"threshold":1.7}}"#,
        );
        let c = parse_prediction_line(&calibrated, 1)
            .unwrap()
            .calibrated
            .unwrap();
        let r2 = 1f64.to_radians().powi(2);
        assert_eq!((c.threshold, c.level, c.density_scale), (1.7, 0.5, None));
        let scaled = calibrated.replace(
            r#""threshold":1.7"#,
            r#""threshold":1.7,"density_scale":1.25"#,
        );
        let s = parse_prediction_line(&scaled, 1)
            .unwrap()
            .calibrated
            .unwrap();
        assert_eq!(s.density_scale, Some(1.25));
        for (got, want) in c.covariance.iter().zip([4.0, 1.2, 9.0]) {
            assert!((got - want * r2).abs() < 1e-18, "{got}");
        }
        let singular = calibrated.replace("[4.0,1.2,9.0]", "[4.0,6.0,9.0]");
        assert!(matches!(
            parse_prediction_line(&singular, 9),
            Err(StudyError::PredictionLine { line: 9, .. })
        ));
    }

    #[test]
    fn a_line_without_schema_is_version_1_and_another_schema_is_refused() {
        // A line written before the key existed: the same layout, read as version 1.
        let old = r#"{"driver":"d01","phase":"parked","frame":3,"time_s":0.1,"missing":true}"#;
        assert_eq!(parse_prediction_line(old, 1).unwrap().frame, 3);
        let newer =
            r#"{"schema":"gazemap.prediction/2","driver":"d01","phase":"parked","frame":3}"#;
        let e = parse_prediction_line(newer, 4).unwrap_err();
        assert!(matches!(e, StudyError::PredictionSchema { line: 4, .. }));
        assert!(e.to_string().contains("gazemap.prediction/2"), "{e}");
        assert!(e.is_bad_input());
    }

    #[test]
    fn what_to_json_writes_reads_back() {
        let frame = PredictedFrame {
            driver: "d,02".into(),
            phase: Phase::Parked,
            frame: 5,
            time_s: 0.2,
            outcome: Outcome::Missing,
            space: "eq1_scaled",
            calibrating: true,
        };
        let line = frame.to_json();
        let v: Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["schema"], PREDICTION_SCHEMA);
        let r = parse_prediction_line(&line, 1).unwrap();
        assert_eq!(
            (r.driver.as_str(), r.phase, r.frame),
            ("d,02", Phase::Parked, 5)
        );
        assert!(r.prediction.is_none());
    }

    #[test]
    fn write_json_is_the_former_writers_text() {
        // Every kind of record (missing, without statistics, predicted with and without a
        // calibrated region, the region kinds, calibrated zones of each shape), with texts to
        // escape, numbers of every magnitude, signed zeros and non-finite values (null): the
        // text equals the `serde_json` object's the records were built as (byte for byte).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let number = |rng: &mut rand_chacha::ChaCha8Rng| -> f64 {
            match rng.random_range(0..12) {
                0 => f64::NAN,
                1 => f64::INFINITY,
                2 => -0.0,
                3 => 0.0,
                4 => 1.0,
                5 => 10f64.powi(rng.random_range(-30..30)) * rng.random_range(-1.0..1.0),
                _ => rng.random_range(-2.0..2.0),
            }
        };
        let zones = [
            crate::conformal::Zone::LeftWindshield,
            crate::conformal::Zone::All,
            crate::conformal::Zone::Marker(7),
            crate::conformal::Zone::HeadBin(3),
        ];
        let drivers = ["d01", "d,\"02\"", "tab\there", "ü\u{1}"];
        let mut out = Vec::new();
        for i in 0..600u64 {
            let outcome = match i % 5 {
                0 => Outcome::Missing,
                1 => Outcome::NoStatistics {
                    reason: format!("no \"statistics\" yet\n{i}"),
                },
                _ => Outcome::Predicted(Box::new(FramePrediction {
                    input: [0.0; 6],
                    distribution: GazeDistribution {
                        theta: number(&mut rng),
                        phi: number(&mut rng),
                        sd_theta: number(&mut rng),
                        sd_phi: number(&mut rng),
                    },
                    region: ConfidenceRegion {
                        kind: if i % 2 == 0 {
                            RegionKind::Ellipse
                        } else {
                            RegionKind::PerAxis
                        },
                        level: number(&mut rng),
                        theta: number(&mut rng),
                        phi: number(&mut rng),
                        half_theta: number(&mut rng),
                        half_phi: number(&mut rng),
                        shear: number(&mut rng),
                    },
                    solid_angle_sr: number(&mut rng),
                    gaze_camera: GazeAngles {
                        theta: number(&mut rng),
                        phi: number(&mut rng),
                    },
                    pose: HeadPose::default(),
                    target_frame: TargetFrame::Camera,
                    calibrated: (i % 5 == 4).then(|| CalibratedPrediction {
                        zone: zones[(i / 5) as usize % zones.len()],
                        covariance: [number(&mut rng), number(&mut rng), number(&mut rng)],
                        threshold: number(&mut rng),
                        density_scale: number(&mut rng),
                    }),
                })),
            };
            let frame = PredictedFrame {
                driver: drivers[i as usize % drivers.len()].into(),
                phase: if i % 3 == 0 {
                    Phase::Parked
                } else {
                    Phase::Driving
                },
                frame: i * 1_000_003,
                time_s: number(&mut rng),
                outcome,
                space: "eq1_scaled",
                calibrating: i % 7 == 0,
            };
            let expected = reference_json(&frame);
            assert_eq!(frame.to_json(), expected);
            // Appending: the buffer keeps what it held.
            out.clear();
            out.extend_from_slice(b"x");
            frame.write_json(&mut out);
            assert_eq!(&out[1..], expected.as_bytes());
        }
        // One record's text, pinned (the former writer's, session 12).
        let pinned = PredictedFrame {
            driver: "d01".into(),
            phase: Phase::Driving,
            frame: 7,
            time_s: 0.25,
            outcome: Outcome::Predicted(Box::new(FramePrediction {
                input: [0.0; 6],
                distribution: GazeDistribution {
                    theta: 0.1,
                    phi: -0.2,
                    sd_theta: 0.05,
                    sd_phi: 0.07,
                },
                region: ConfidenceRegion {
                    kind: RegionKind::Ellipse,
                    level: 0.95,
                    theta: 0.1,
                    phi: -0.2,
                    half_theta: 0.12,
                    half_phi: 0.17,
                    shear: 0.3,
                },
                solid_angle_sr: 0.064,
                gaze_camera: GazeAngles {
                    theta: 0.11,
                    phi: -0.19,
                },
                pose: HeadPose::default(),
                target_frame: TargetFrame::Camera,
                calibrated: Some(CalibratedPrediction {
                    zone: crate::conformal::Zone::Marker(7),
                    covariance: [0.0025, 0.0001, 0.0049],
                    threshold: 5.99,
                    density_scale: 1.25,
                }),
            })),
            space: "eq1_scaled",
            calibrating: false,
        };
        assert_eq!(
            pinned.to_json(),
            r#"{"calibrating":false,"driver":"d01","frame":7,"gaze_camera":{"phi_deg":-10.886198107485642,"theta_deg":6.302535746439055},"missing":false,"phase":"driving","phi_deg":-11.459155902616466,"region":{"calibrated":{"covariance_deg2":[8.207015875029361,0.32828063500117444,16.085751115057544],"density_scale":1.25,"threshold":5.99,"zone":{"marker":7}},"kind":"ellipse","level":0.95,"semi_axes_deg":[6.875493541569878,9.740282517223996],"shear":0.3},"schema":"gazemap.prediction/1","sigma_phi_deg":4.010704565915763,"sigma_theta_deg":2.8647889756541165,"solid_angle_sr":0.064,"space":"eq1_scaled","sphere_share":0.005092958178940651,"theta_deg":5.729577951308233,"time_s":0.25}"#
        );
    }
}
