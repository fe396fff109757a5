//! `gazemap demo`'s maps (Fig. 6 style): a light model trained without the held-out driver,
//! three maps of parked fixations on the sphere at the target's distance and the accumulated
//! map of the driver's drive with its shares, on the schematic cabin view. The maps themselves
//! are `gazemap-maps`; `render` is the command that draws them from user files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use gazemap_formats::{CameraFile, FrameRecord, MarkerSet, Phase};
use gazemap_maps::figure::{FramePicture, render_accumulated, render_frame};
use gazemap_maps::render::cabin_view;
use gazemap_maps::shares::{DEFAULT_SHARE_RADIUS_DEG, shares};
use gazemap_maps::{DirectionDensity, MapOptions, MapScene, SceneCamera, Surface, accumulate};
use gazemap_study::model::TargetFrame;
use gazemap_study::pose_norm::method_stats;
use gazemap_study::stream::Outcome;
use gazemap_study::{GazeDistribution, Normalization, PredictOptions, RegionKind, StreamPredictor};
use nalgebra::{Point3, Vector3};

use crate::cmd::render::{default_road_direction_deg, parse_direction};

/// The cabin camera of the demo (the example car's schematic view).
const CABIN_CAMERA_JSON: &str = include_str!("../../examples/cabin_camera.json");

/// The markers of the demo's Fig. 6-style maps: a windshield marker, a mirror, the radio.
const DEMO_MARKERS: [(u32, &str); 3] = [(7, "windshield"), (14, "mirror"), (20, "radio")];

/// `gazemap demo`'s maps: a model trained on every driver but the first (the held-out driver
/// of Fig. 5; every 3rd frame, 32 inducing points), that driver's frames predicted (whole-input normalization), three Fig. 6-style
/// maps of parked fixations (a windshield marker, the left mirror, the radio) on a sphere at
/// the target's distance, and the accumulated map of the driver's driving phase with its
/// shares, on the schematic cabin view. Returns the files written and summary lines.
pub fn demo_maps(
    records: &[FrameRecord],
    markers: &MarkerSet,
    out: &Path,
    quick: bool,
) -> anyhow::Result<(Vec<PathBuf>, Vec<String>)> {
    let mut drivers: Vec<&str> = records.iter().map(|r| r.driver.as_str()).collect();
    drivers.sort();
    drivers.dedup();
    let test = drivers[0].to_owned();
    // A lighter model than the evaluation's (every 3rd training frame, 32 inducing points), so
    // that the maps add a few seconds to the demo.
    let params = gazemap_study::GazeModelParams::new(gazemap_study::Preset::Full)
        .inducing(if quick { 16 } else { 32 })
        .search_frames(if quick { 600 } else { 1000 })
        .check()?;
    let training: Vec<&FrameRecord> = records
        .iter()
        .filter(|r| r.driver != test)
        .step_by(3)
        .collect();
    let model = params
        .fit(training.iter().copied(), markers, &mut |_, _, _| {})
        .context("fitting the maps' model")?;
    let own: Vec<FrameRecord> = records
        .iter()
        .filter(|r| r.driver == test)
        .cloned()
        .collect();
    let options = PredictOptions {
        region: RegionKind::Ellipse,
        level: 0.95,
        normalization: Normalization::Whole,
    }
    .check()?;
    let mut predictor = StreamPredictor::new(&model, options);
    for r in &own {
        predictor.push(r.clone())?;
    }
    let mut predicted: BTreeMap<(Phase, u64), (GazeDistribution, [f64; 6])> = BTreeMap::new();
    for f in predictor.finish()? {
        if let Outcome::Predicted(p) = f.outcome {
            predicted.insert((f.phase, f.frame), (p.distribution, p.input));
        }
    }
    let stats = method_stats(
        own.iter(),
        model.params().normalization,
        model.pose_normalization(),
        model.pose_scale(),
    );
    let mapping = model.params().normalization.markers;
    let density_of = |r: &FrameRecord| -> Option<DirectionDensity> {
        let s = stats.get(&(r.driver.clone(), r.phase))?.as_ref().ok()?;
        let (d, input) = predicted.get(&(r.phase, r.frame))?;
        let frame = TargetFrame::new(mapping, s);
        // A calibrated model (`--preset calibrated`): the zone's calibrated distribution.
        // A coregionalized model: the correlation of (θ, φ) at the frame.
        let m = model.phase(r.phase)?;
        let rho = match &m.icm {
            Some(_) => m.predict_one_joint(input).ok()?.1,
            None => 0.0,
        };
        Some(match (&m.calibration, &m.icm) {
            (Some(c), _) => DirectionDensity::calibrated(
                &c.apply_joint(s, input, *d, rho),
                c.options.conformal,
                frame,
            ),
            (None, Some(_)) => DirectionDensity::calibrated(
                &gazemap_study::conformal::CalibratedGaze::uncalibrated(*d, rho),
                false,
                frame,
            ),
            (None, None) => DirectionDensity::new(*d, frame),
        })
    };
    let cabin = CameraFile::parse(Path::new("examples/cabin_camera.json"), CABIN_CAMERA_JSON)?;
    let camera = SceneCamera::new(cabin.name, cabin.camera, cabin.driver_camera_from_camera);
    let heads: Vec<Vector3<f64>> = own
        .iter()
        .filter_map(|r| r.pose.map(|p| p.position_m))
        .collect();
    let mean_head = Point3::from(heads.iter().sum::<Vector3<f64>>() / heads.len().max(1) as f64);
    let background = cabin_view(&camera, markers, &mean_head)?;
    let scene = MapScene::new(camera.clone(), Surface::sphere(1.0)?);
    let dir = out.join("maps");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut written = Vec::new();
    let mut summary = Vec::new();
    let map_options = MapOptions::default();
    for (id, group) in DEMO_MARKERS {
        let Some(marker) = markers.get(id) else {
            continue;
        };
        // The middle frame of the driver's first parked fixation on the marker.
        let fixation: Vec<&FrameRecord> = own
            .iter()
            .filter(|r| r.phase == Phase::Parked && r.target == Some(id) && r.pose.is_some())
            .collect();
        let first_run: Vec<&&FrameRecord> = fixation
            .iter()
            .enumerate()
            .take_while(|(k, r)| *k == 0 || r.frame == fixation[k - 1].frame + 1)
            .map(|(_, r)| r)
            .collect();
        let Some(r) = first_run.get(first_run.len() / 2) else {
            continue;
        };
        let Some(density) = density_of(r) else {
            continue;
        };
        let head = Point3::from(r.pose.expect("filtered").position_m);
        let radius = (marker.position_m - head).norm();
        let view = scene.with_surface(Surface::sphere(radius)?);
        let picture = FramePicture {
            head,
            density: Some(&density),
            region: RegionKind::Ellipse,
            target: Some((marker.position_m, format!("target {id}"))),
            title: vec![
                format!(
                    "driver {} (held out) · parked · frame {} · looking at marker {id}: {}",
                    r.driver, r.frame, marker.name
                ),
                format!(
                    "gaze on a sphere of {radius:.2} m around the head (the target's distance)"
                ),
            ],
        };
        let (rgb, mass) = render_frame(&view, &background, &picture, &map_options)?;
        let path = dir.join(format!("fig6_marker{id:02}_{group}.png"));
        gazemap_formats::write_bytes_atomic(&path, &rgb.to_png()?)?;
        summary.push(format!(
            "Fig. 6 map, marker {id} ({group}): {:.1}% of the probability in the view",
            100.0 * mass
        ));
        written.push(path);
    }
    // The accumulated map of the driving phase.
    // Every 6th frame (5 frames/s; --quick: every 30th) keeps the demo's run time.
    let stride = if quick { 30 } else { 6 };
    let driving: Vec<(Point3<f64>, DirectionDensity)> = own
        .iter()
        .filter(|r| r.phase == Phase::Driving)
        .step_by(stride)
        .filter_map(|r| Some((Point3::from(r.pose?.position_m), density_of(r)?)))
        .collect();
    if !driving.is_empty() {
        let view = scene.view();
        let (w, h) = camera.size();
        let acc = accumulate(
            driving.len(),
            w as usize,
            h as usize,
            |k| Some(view.frame_map(&driving[k].0, &driving[k].1, &map_options)),
            &|_| {},
        );
        let s = shares(
            &view,
            &acc,
            driving.len(),
            &mean_head,
            markers,
            &parse_direction(&default_road_direction_deg())?,
            DEFAULT_SHARE_RADIUS_DEG.to_radians(),
        );
        let mut notes = vec![format!(
            "share of the probability ({} frames):",
            driving.len()
        )];
        for (area, v) in &s.areas {
            notes.push(format!("{}\t{:.1}%", area.name(), 100.0 * v));
        }
        notes.push(format!("outside the image\t{:.1}%", 100.0 * s.outside));
        let seconds = (driving.len() * stride) as f64 / 30.0;
        let title = vec![
            format!(
                "accumulated gaze map: driver {test} (held out), driving phase, {} frames (every {stride}th, {seconds:.0} s)",
                driving.len()
            ),
            "gaze on a sphere of 1 m around the head".to_owned(),
        ];
        let rgb = render_accumulated(&background, &acc, title, notes.clone())?;
        let path = dir.join("accumulated_driving.png");
        gazemap_formats::write_bytes_atomic(&path, &rgb.to_png()?)?;
        written.push(path);
        summary.push(format!(
            "accumulated driving map ({} frames): {}",
            driving.len(),
            s.areas
                .iter()
                .map(|(a, v)| format!("{} {:.1}%", a.name(), 100.0 * v))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok((written, summary))
}
