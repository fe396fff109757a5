//! `gazemap render`: gaze maps of a recording — one picture per frame (PNG files into a
//! directory, or a YUV4MPEG2 stream on standard output) or the accumulated map of the selected
//! frames. Reads the model, frames, camera, optional photo, markers and predictions; checks
//! them all before writing anything; the maps themselves are `gazemap-maps`.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::ValueEnum;
use gazemap_formats::{
    CameraFile, FrameRecord, MarkerSet, Phase, read_frames, write_bytes_atomic, write_text_atomic,
};
use gazemap_maps::figure::{FramePicture, render_accumulated, render_frame};
use gazemap_maps::render::{Rgb, cabin_view, y4m_frame, y4m_header};
use gazemap_maps::shares::{DEFAULT_SHARE_RADIUS_DEG, shares};
use gazemap_maps::surface::DEFAULT_WINDSHIELD_MARGIN_M;
use gazemap_maps::{
    DirectionDensity, MapError, MapOptions, MapScene, SceneCamera, Surface, accumulate,
};
use gazemap_study::conformal::CalibratedGaze;
use gazemap_study::model::TargetFrame;
use gazemap_study::pose_norm::method_stats;
use gazemap_study::predictions::{CalibratedRegion, parse_prediction_line};
use gazemap_study::region::chi2_2dof_radius;
use gazemap_study::stream::space_name;
use gazemap_study::{GazeDistribution, GazeModel, RegionKind, StudyError};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use crate::cmd::args::{RegionArg, flag_of};
use crate::exit::UsageError;

/// The surface the gaze is mapped onto.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ValueEnum)]
pub enum SurfaceArg {
    /// A sphere around the head (radius --distance-m, else the target's distance, else 1 m).
    #[default]
    Sphere,
    /// The windshield plane fitted to the windshield markers (needs --markers).
    Windshield,
    /// The road plane, --road-height-m below the scene camera (mounted level).
    Road,
}

/// Draw gaze maps (the paper's Fig. 6): the predicted gaze distribution on a surface seen
/// through a camera, as a heat map with the 50% and 95% region contours (white) and the
/// target marker (black circle), per frame or accumulated over the selected frames.
///
/// The prediction of each frame comes from --predictions (the JSON Lines of `gazemap
/// predict`) or, without it, from the model on the frames (whole-input normalization). The
/// model's angle space is mapped back to driver-camera directions with each driver's Eq. 1
/// statistics of the frames file (docs/maps.md). The background is --image (a photo taken by
/// the camera, of its size) or, without it, a schematic cabin view drawn from --markers.
///
/// Output: --out DIR writes DIR/<driver>_<phase>_<frame>.png per frame (with --accumulate:
/// DIR/accumulated.png and DIR/accumulated.json with the shares); --out - writes a
/// YUV4MPEG2 stream (4:4:4) on standard output.
///
/// Examples:
///   gazemap render --model gaze.model --frames drive.csv --camera examples/cabin_camera.json \
///       --markers car.json --out maps
///   gazemap render --model gaze.model --frames drive.csv --predictions gaze.jsonl \
///       --camera examples/road_camera.json --image road.png --surface road --out - \
///       | ffmpeg -i - drive.mp4
///   gazemap render --model gaze.model --frames drive.csv --camera examples/cabin_camera.json \
///       --markers car.json --frames-select 0..18000 --accumulate --out trip
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct RenderArgs {
    /// Model written by `gazemap train`.
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// Head-pose frames CSV (head positions, targets; the model's normalization statistics).
    #[arg(long, value_name = "CSV")]
    pub frames: PathBuf,
    /// Predictions written by `gazemap predict` (JSON Lines); default: predict here.
    #[arg(long, value_name = "JSONL")]
    pub predictions: Option<PathBuf>,
    /// The scene camera (gazemap.camera/1): the image the maps are drawn in.
    #[arg(long, value_name = "SCENE_CAM.json")]
    pub camera: PathBuf,
    /// A photo taken by the scene camera (PNG or JPEG, the camera's size) as background.
    #[arg(long, value_name = "PHOTO")]
    pub image: Option<PathBuf>,
    /// Markers JSON: the target marker, the windshield surface, the schematic cabin view and
    /// the shares of an accumulated map.
    #[arg(long, value_name = "JSON")]
    pub markers: Option<PathBuf>,
    /// Surface the gaze lands on.
    #[arg(long, value_enum, default_value_t = SurfaceArg::default())]
    pub surface: SurfaceArg,
    /// Sphere radius, metres (default: the target marker's distance for labelled frames, else 1 m).
    #[arg(long, value_name = "D")]
    pub distance_m: Option<f64>,
    /// --surface road: height of the scene camera above the road, metres.
    #[arg(long, value_name = "H", default_value_t = gazemap_maps::DEFAULT_ROAD_CAMERA_HEIGHT_M)]
    pub road_height_m: f64,
    /// Frames to render, by the `frame` column: A..B (B excluded), A.., ..B or A.
    #[arg(long, value_name = "RANGE")]
    pub frames_select: Option<String>,
    /// One accumulated map of the selected frames instead of one picture per frame.
    #[arg(long)]
    pub accumulate: bool,
    /// Region definition of the contours (with --predictions: the file's).
    #[arg(long, value_enum, default_value_t = flag_of(RegionKind::default()).expect("a flag"))]
    pub region: RegionArg,
    /// Frame rate written in the YUV4MPEG2 header.
    #[arg(long, value_name = "N", default_value_t = gazemap_maps::DEFAULT_Y4M_FPS)]
    pub fps: u32,
    /// The forward road direction for the shares, θ,φ in degrees in the driver-camera frame
    /// (default: the example car's, the optical axis of examples/road_camera.json).
    #[arg(
        long,
        value_name = "THETA,PHI",
        default_value_t = default_road_direction_deg(),
        allow_hyphen_values = true
    )]
    pub road_direction_deg: String,
    /// Output directory, or `-` for a YUV4MPEG2 stream on standard output.
    #[arg(long, value_name = "DIR|-")]
    pub out: PathBuf,
}

/// A half-open range of frame indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FrameRange {
    start: Option<u64>,
    end: Option<u64>,
}

fn parse_range(s: &str) -> Result<FrameRange, UsageError> {
    let bad = || {
        UsageError(format!(
            "--frames-select {s:?}: expected A..B, A.., ..B or A (frame numbers)"
        ))
    };
    let num = |t: &str| -> Result<Option<u64>, UsageError> {
        let t = t.trim();
        if t.is_empty() {
            Ok(None)
        } else {
            t.parse().map(Some).map_err(|_| bad())
        }
    };
    let r = match s.split_once("..") {
        Some((a, b)) => FrameRange {
            start: num(a)?,
            end: num(b)?,
        },
        None => {
            let a = num(s)?.ok_or_else(bad)?;
            FrameRange {
                start: Some(a),
                end: Some(a + 1),
            }
        }
    };
    if let (Some(a), Some(b)) = (r.start, r.end)
        && b <= a
    {
        return Err(UsageError(format!(
            "--frames-select {s:?}: the range is empty"
        )));
    }
    Ok(r)
}

/// One frame to draw.
struct Job {
    record: FrameRecord,
    density: Option<DirectionDensity>,
    region: RegionKind,
    why_none: Option<String>,
}

/// What a prediction knows of a calibrated model's distribution (preset `calibrated`).
enum Calibrated<'m> {
    /// Independent angles: the model's own Gaussian.
    No,
    /// From the model: the zone's calibration (density `N(μ, cΣ)`, conformal regions).
    Model(CalibratedGaze<'m>, bool),
    /// From a predictions file: its covariance and threshold at one level. The map draws the
    /// Gaussian whose region at that level is the file's (`Σ` scaled by `q / χ²₂(p)`).
    File(CalibratedRegion),
}

impl Calibrated<'_> {
    fn density(&self, d: GazeDistribution, frame: TargetFrame) -> DirectionDensity {
        match self {
            Calibrated::No => DirectionDensity::new(d, frame),
            Calibrated::Model(gaze, conformal) => {
                DirectionDensity::calibrated(gaze, *conformal, frame)
            }
            Calibrated::File(c) => {
                let scale = chi2_2dof_radius(c.level).map_or(1.0, |r| c.threshold / (r * r));
                DirectionDensity::with_covariance(
                    d.theta,
                    d.phi,
                    c.covariance.map(|v| v * scale),
                    frame,
                )
                .unwrap_or_else(|| DirectionDensity::new(d, frame))
            }
        }
    }
}

fn read_photo(path: &Path, camera: &SceneCamera) -> anyhow::Result<Rgb> {
    let img = image::open(path)
        .map_err(|e| UsageError(format!("cannot read --image {}: {e}", path.display())))?
        .to_rgb8();
    let (width, height) = camera.size();
    if img.dimensions() != (width, height) {
        return Err(MapError::ImageSizeMismatch {
            camera: camera.name.clone(),
            width,
            height,
            photo_width: img.width(),
            photo_height: img.height(),
        })
        .with_context(|| format!("--image {} with --camera", path.display()));
    }
    Ok(Rgb {
        width,
        height,
        data: img.into_raw(),
    })
}

/// `--road-direction-deg`'s default: the library's [`gazemap_maps::DEFAULT_ROAD_DIRECTION_DEG`].
pub(crate) fn default_road_direction_deg() -> String {
    let [theta, phi] = gazemap_maps::DEFAULT_ROAD_DIRECTION_DEG;
    format!("{theta},{phi}")
}

pub(crate) fn parse_direction(s: &str) -> Result<Vector3<f64>, UsageError> {
    let bad = || {
        UsageError(format!(
            "--road-direction-deg {s:?}: expected THETA,PHI in degrees"
        ))
    };
    let (a, b) = s.split_once(',').ok_or_else(bad)?;
    let t: f64 = a.trim().parse().map_err(|_| bad())?;
    let p: f64 = b.trim().parse().map_err(|_| bad())?;
    Ok(
        gazemap_geometry::GazeAngles::new(t.to_radians(), p.to_radians())
            .to_direction()
            .into_inner(),
    )
}

/// Runs `gazemap render`.
pub fn render(args: &RenderArgs) -> anyhow::Result<ExitCode> {
    // Everything is read and checked before anything is written.
    if let Some(d) = args.distance_m
        && !(d.is_finite() && d > 0.0)
    {
        return Err(UsageError(format!("--distance-m {d} must be a positive distance")).into());
    }
    if args.fps == 0 {
        return Err(UsageError("--fps must be at least 1".to_owned()).into());
    }
    let range = args.frames_select.as_deref().map(parse_range).transpose()?;
    let road_direction = parse_direction(&args.road_direction_deg)?;
    let bytes = gazemap_formats::read_bytes(&args.model)?;
    let model = GazeModel::from_bytes(&bytes).map_err(|e| {
        UsageError(format!(
            "--model {}: not a gaze model written by `gazemap train` ({e})",
            args.model.display()
        ))
    })?;
    let space = space_name(model.params().normalization.markers);
    let camera_file = CameraFile::read(&args.camera)?;
    let camera = SceneCamera::new(
        camera_file.name,
        camera_file.camera,
        camera_file.driver_camera_from_camera,
    );
    let markers = args.markers.as_deref().map(MarkerSet::read).transpose()?;
    let photo = args
        .image
        .as_deref()
        .map(|p| read_photo(p, &camera))
        .transpose()?;
    if photo.is_none() && markers.is_none() {
        return Err(UsageError(
            "without --image the background is the schematic cabin view, drawn from --markers: give one of them"
                .to_owned(),
        )
        .into());
    }
    let file = read_frames(&args.frames, markers.as_ref())?;
    for e in file.skipped.iter().take(10) {
        eprintln!("warning: skipped: {e}");
    }
    let all = file.records;
    if all.is_empty() {
        return Err(UsageError(format!("{}: no frames", args.frames.display())).into());
    }
    let selected: Vec<usize> = (0..all.len())
        .filter(|&k| {
            range.is_none_or(|r| {
                r.start.is_none_or(|a| all[k].frame >= a) && r.end.is_none_or(|b| all[k].frame < b)
            })
        })
        .collect();
    if selected.is_empty() {
        let lo = all.iter().map(|r| r.frame).min().unwrap_or(0);
        let hi = all.iter().map(|r| r.frame).max().unwrap_or(0);
        return Err(UsageError(format!(
            "--frames-select {}: outside the input, whose frames are {lo}..={hi}",
            args.frames_select.as_deref().unwrap_or("")
        ))
        .into());
    }

    // Predictions: from the file, or from the model with whole-input normalization.
    let mut predicted: BTreeMap<(String, Phase, u64), (GazeDistribution, RegionKind, Calibrated)> =
        BTreeMap::new();
    let default_region = args.region.kind();
    // Malformed prediction lines: reported and skipped; the run still exits 2 for them.
    let mut skipped_lines = 0usize;
    if let Some(path) = &args.predictions {
        let text = gazemap_formats::read_text(path)?;
        let mut skipped = 0usize;
        for (k, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            match parse_prediction_line(line, k + 1) {
                Ok(r) => {
                    if let Some((d, kind, s)) = r.prediction {
                        if s != space {
                            return Err(UsageError(format!(
                                "{}: line {}: predictions in angle space `{s}`, the model's is `{space}` (a different model?)",
                                path.display(),
                                k + 1
                            ))
                            .into());
                        }
                        let calibrated = r.calibrated.map_or(Calibrated::No, Calibrated::File);
                        predicted.insert((r.driver, r.phase, r.frame), (d, kind, calibrated));
                    }
                }
                // A file of another version: every line would be skipped; say why once.
                Err(e @ StudyError::PredictionSchema { .. }) => {
                    return Err(
                        anyhow::Error::new(e).context(format!("--predictions {}", path.display()))
                    );
                }
                Err(e) => {
                    skipped += 1;
                    if skipped <= 10 {
                        eprintln!("warning: {}: skipped {e}", path.display());
                    }
                }
            }
        }
        if skipped > 10 {
            eprintln!(
                "warning: {}: skipped {skipped} malformed lines in all",
                path.display()
            );
        }
        skipped_lines = skipped;
        if predicted.is_empty() {
            return Err(UsageError(format!(
                "{}: no prediction to draw ({skipped} malformed lines skipped): give the JSON Lines that `gazemap predict` writes",
                path.display()
            ))
            .into());
        }
    }
    // Eq. 1's statistics of every driver and phase over the whole input, exactly as `predict
    // --normalization whole`, training and evaluation compute them.
    // (Under the model's normalization: the road pose and pooled scale of road-anchored.)
    let stats = method_stats(
        all.iter(),
        model.params().normalization,
        model.pose_normalization(),
        model.pose_scale(),
    );
    if args.predictions.is_none() {
        // Predict the selected frames only (batched per phase), with those statistics: the
        // same inputs `gazemap predict --normalization whole` gives them.
        let mut batches: BTreeMap<Phase, (Vec<usize>, Vec<[f64; 6]>)> = BTreeMap::new();
        for &k in &selected {
            let r = &all[k];
            if let (Some(pose), Some(Ok(s))) = (&r.pose, stats.get(&(r.driver.clone(), r.phase))) {
                let b = batches.entry(r.phase).or_default();
                b.0.push(k);
                b.1.push(s.normalize(pose));
            }
        }
        for (phase, (idx, inputs)) in &batches {
            let phase_model = model.phase(*phase).ok_or_else(|| {
                UsageError(format!(
                    "the model has no GPs for phase {phase} (frames of that phase were selected)"
                ))
            })?;
            let joint = phase_model.predict_joint(inputs)?;
            for ((k, input), (d, rho)) in idx.iter().zip(inputs).zip(joint) {
                let r = &all[*k];
                // A calibrated model: the zone's calibrated distribution (docs/model.md); a
                // coregionalized one without calibration: its own correlated Gaussian.
                let calibrated = match (
                    &phase_model.calibration,
                    stats.get(&(r.driver.clone(), r.phase)),
                ) {
                    (Some(c), Some(Ok(s))) => {
                        Calibrated::Model(c.apply_joint(s, input, d, rho), c.options.conformal)
                    }
                    (None, _) if phase_model.icm.is_some() => Calibrated::Model(
                        gazemap_study::conformal::CalibratedGaze::uncalibrated(d, rho),
                        false,
                    ),
                    _ => Calibrated::No,
                };
                predicted.insert(
                    (r.driver.clone(), r.phase, r.frame),
                    (d, default_region, calibrated),
                );
            }
        }
    }

    let mapping = model.params().normalization.markers;
    let jobs: Vec<Job> = selected
        .iter()
        .map(|&k| {
            let r = &all[k];
            let key = (r.driver.clone(), r.phase, r.frame);
            let frame_space = match stats.get(&(r.driver.clone(), r.phase)) {
                Some(Ok(s)) => Some(TargetFrame::new(mapping, s)),
                _ => None,
            };
            let (density, region, why_none) = match (r.pose, predicted.get(&key), frame_space) {
                (None, _, _) => (None, default_region, Some("no head pose".to_owned())),
                (_, None, _) => (None, default_region, Some("no prediction".to_owned())),
                (_, _, None) => (
                    None,
                    default_region,
                    Some("no normalization statistics".to_owned()),
                ),
                (Some(_), Some((d, kind, calibrated)), Some(f)) => {
                    (Some(calibrated.density(*d, f)), *kind, None)
                }
            };
            Job {
                record: r.clone(),
                density,
                region,
                why_none,
            }
        })
        .collect();

    let heads: Vec<Point3<f64>> = jobs
        .iter()
        .filter_map(|j| j.record.pose.map(|p| Point3::from(p.position_m)))
        .collect();
    if heads.is_empty() {
        return Err(UsageError("no selected frame has a head pose".to_owned()).into());
    }
    let mean_head =
        Point3::from(heads.iter().map(|p| p.coords).sum::<Vector3<f64>>() / heads.len() as f64);

    let surface = match args.surface {
        SurfaceArg::Sphere => Surface::sphere(args.distance_m.unwrap_or(1.0))?,
        SurfaceArg::Windshield => {
            let m = markers.as_ref().ok_or_else(|| {
                UsageError("--surface windshield needs --markers (the plane is fitted to the windshield markers)".to_owned())
            })?;
            Surface::windshield(m, DEFAULT_WINDSHIELD_MARGIN_M)?
        }
        SurfaceArg::Road => Surface::road(&camera, args.road_height_m)
            .map_err(|e| UsageError(format!("--road-height-m: {e}")))?,
    };
    let bar = ProgressBar::new_spinner();
    bar.set_message("computing the camera's rays");
    bar.enable_steady_tick(Duration::from_millis(100));
    let scene = MapScene::new(camera.clone(), surface.clone());
    bar.finish_and_clear();
    // A surface the camera does not see (from the head's side): no pixel's ray meets it.
    let view = scene.view();
    let (w, h) = camera.size();
    let sees = (0..h as usize).step_by(4).any(|j| {
        (0..w as usize).step_by(4).any(|i| {
            scene.rays.solid_angle(i, j) > 0.0
                && surface
                    .hit_from_camera(
                        &mean_head,
                        &scene.rays.origin(),
                        &scene.rays.direction(i, j),
                    )
                    .is_some()
        })
    });
    if !sees {
        return Err(MapError::SurfaceNotVisible {
            camera: camera.name.clone(),
            surface: surface.describe(),
            detail: format!(
                " on the side of the head at ({:.2}, {:.2}, {:.2}) m",
                mean_head.x, mean_head.y, mean_head.z
            ),
        }
        .into());
    }
    let background = match photo {
        Some(p) => p,
        None => cabin_view(
            &camera,
            markers.as_ref().expect("checked above"),
            &mean_head,
        )?,
    };
    let to_stdout = args.out == Path::new("-");
    if !to_stdout {
        std::fs::create_dir_all(&args.out).with_context(|| {
            format!("cannot create the output directory {}", args.out.display())
        })?;
    }
    let options = MapOptions::default();
    let target_of = |r: &FrameRecord| -> Option<(Point3<f64>, String)> {
        let id = r.target?;
        let m = markers.as_ref()?.get(id)?;
        Some((m.position_m, format!("target {id}")))
    };

    if args.accumulate {
        let bar = progress(jobs.len() as u64, "accumulating");
        let acc = accumulate(
            jobs.len(),
            w as usize,
            h as usize,
            |k| {
                let j = &jobs[k];
                let head = Point3::from(j.record.pose?.position_m);
                Some(view.frame_map(&head, j.density.as_ref()?, &options))
            },
            &|n| bar.inc(n as u64),
        );
        bar.finish_and_clear();
        let predicted_frames = jobs.iter().filter(|j| j.density.is_some()).count();
        let s = markers.as_ref().map(|m| {
            shares(
                &view,
                &acc,
                predicted_frames,
                &mean_head,
                m,
                &road_direction,
                DEFAULT_SHARE_RADIUS_DEG.to_radians(),
            )
        });
        let mut notes = vec![format!(
            "share of the probability ({predicted_frames} frames):"
        )];
        let mut json_shares = serde_json::Map::new();
        if let Some(s) = &s {
            for (area, v) in &s.areas {
                notes.push(format!("{}\t{:.1}%", area.name(), 100.0 * v));
                json_shares.insert(area.name().to_owned(), (*v).into());
            }
            notes.push(format!(
                "{:<24}{:>6.1}%",
                "outside the image",
                100.0 * s.outside
            ));
            json_shares.insert("outside the image".to_owned(), s.outside.into());
        }
        let first = &jobs[0].record;
        let last = &jobs[jobs.len() - 1].record;
        let title = vec![
            format!(
                "accumulated gaze map: {} frames, {}–{} ({:.1} s)",
                jobs.len(),
                first.frame,
                last.frame,
                last.time_s - first.time_s
            ),
            format!(
                "on the {} seen by camera `{}`",
                surface.describe(),
                camera.name
            ),
        ];
        let picture = render_accumulated(&background, &acc, title, notes.clone())?;
        if to_stdout {
            let mut out = std::io::stdout().lock();
            out.write_all(y4m_header(w, h, args.fps).as_bytes())?;
            out.write_all(&y4m_frame(&picture))?;
            out.flush()?;
        } else {
            write_bytes_atomic(&args.out.join("accumulated.png"), &picture.to_png()?)?;
            let json = serde_json::json!({
                "frames": jobs.len(),
                "predicted_frames": predicted_frames,
                "surface": surface.describe(),
                "camera": camera.name,
                "mass_in_image": acc.iter().sum::<f64>(),
                "share_radius_deg": DEFAULT_SHARE_RADIUS_DEG,
                "shares": json_shares,
            });
            write_text_atomic(&args.out.join("accumulated.json"), &format!("{json:#}\n"))?;
            for n in &notes {
                eprintln!("{n}");
            }
            eprintln!("wrote {}", args.out.join("accumulated.png").display());
        }
        return Ok(exit_after(skipped_lines));
    }

    // One picture per frame, in parallel, written in order.
    let bar = progress(jobs.len() as u64, "rendering");
    let mut stdout = to_stdout.then(|| std::io::stdout().lock());
    if let Some(out) = stdout.as_mut() {
        out.write_all(y4m_header(w, h, args.fps).as_bytes())?;
    }
    let batch = rayon::current_num_threads().max(1) * 4;
    for chunk in jobs.chunks(batch) {
        let rendered: Vec<anyhow::Result<(String, Vec<u8>)>> = chunk
            .par_iter()
            .map(|j| {
                let r = &j.record;
                let target = target_of(r);
                let head = r
                    .pose
                    .map(|p| Point3::from(p.position_m))
                    .unwrap_or(mean_head);
                let radius = args
                    .distance_m
                    .or_else(|| target.as_ref().map(|(p, _)| (p - head).norm()))
                    .unwrap_or(1.0);
                let frame_view = match args.surface {
                    SurfaceArg::Sphere => scene.with_surface(Surface::sphere(radius)?),
                    _ => scene.view(),
                };
                let mut title = vec![format!(
                    "driver {} · {} · frame {} · t = {:.2} s",
                    r.driver, r.phase, r.frame, r.time_s
                )];
                title.push(match (&j.why_none, args.surface) {
                    (Some(why), _) => why.clone(),
                    (None, SurfaceArg::Sphere) => format!(
                        "gaze on a sphere of {radius:.2} m around the head · {} regions",
                        j.region.as_str()
                    ),
                    (None, _) => format!(
                        "gaze on the {} · {} regions",
                        surface.describe(),
                        j.region.as_str()
                    ),
                });
                let picture = FramePicture {
                    head,
                    density: j.density.as_ref(),
                    region: j.region,
                    target,
                    title,
                };
                let (rgb, _) = render_frame(&frame_view, &background, &picture, &options)?;
                let name = format!("{}_{}_{:06}.png", r.driver, r.phase, r.frame);
                let bytes = if to_stdout {
                    y4m_frame(&rgb)
                } else {
                    rgb.to_png()?
                };
                Ok((name, bytes))
            })
            .collect();
        for item in rendered {
            let (name, bytes) = item?;
            match stdout.as_mut() {
                Some(out) => out.write_all(&bytes)?,
                None => write_bytes_atomic(&args.out.join(&name), &bytes)?,
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    if let Some(out) = stdout.as_mut() {
        out.flush()?;
    } else {
        eprintln!("wrote {} pictures into {}", jobs.len(), args.out.display());
    }
    Ok(exit_after(skipped_lines))
}

/// Success, or exit 2 when malformed input lines were skipped (the maps of the others are
/// written all the same), as every command that reads a stream of records.
fn exit_after(skipped_lines: usize) -> ExitCode {
    if skipped_lines == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(crate::exit::BAD_INPUT)
    }
}

fn progress(len: u64, what: &str) -> ProgressBar {
    // indicatif draws on stderr only when it is a terminal.
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{what} {{pos}}/{{len}} frames {{wide_bar}} [{{elapsed}}<{{eta}}]"
        ))
        .expect("valid template"),
    );
    bar
}
