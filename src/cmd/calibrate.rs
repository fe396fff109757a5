//! `gazemap calibrate markers` and `gazemap calibrate headband`: the command-line glue over
//! `gazemap-calib` (reading the photos and files, detection with a progress bar, the report and
//! the summary). The solver is in the crate; `docs/calibration.md` says what it does.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use clap::{Args, Subcommand};
use gazemap_calib::{
    CalibParams, Calibration, Problem, Reference, RequiredTag, TagCorners, View, ViewStatus,
    calibrate,
};
use gazemap_formats::{CameraFile, Headband, Marker, MarkerSet, TagMap, write_text_atomic};
use gazemap_geometry::{DriverCamera, Frame, Head, PinholeCamera};
use gazemap_vision::{AprilTagDetector, DetectorParams, ImageDirectory, TagDetector, read_image};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use crate::cmd::vision::DetectorArgs;
use crate::exit::UsageError;

/// `gazemap calibrate …`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    #[command(subcommand)]
    pub command: CalibrateCommand,
}

/// The subcommands of `gazemap calibrate`.
#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Measure the gaze markers' positions in the driver-camera frame from photos of their tags.
    Markers(MarkersArgs),
    /// Measure a headband's tag layout from photos of it.
    Headband(HeadbandArgs),
}

/// Measure the markers file from photos of AprilTags.
///
/// Every gaze marker carries an AprilTag (the tag map says which); helper tags are placed where
/// the driver camera sees them. The reference image is taken by the driver camera; the photos
/// by a portable camera from many angles, each showing several tags. The solver chains the
/// photos through the tags they share (weighted Kabsch), refines every tag and photo pose by a
/// robust bundle adjustment on the corner reprojection errors, and writes each marker's tag
/// centre in the driver-camera frame with its 1-σ uncertainty (sigma_m). A photo without tags
/// is skipped with a warning; detections that stay inconsistent are rejected and reported.
/// Nothing is written when the calibration fails (exit code 2 for bad input, with what to fix).
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  \
    gazemap calibrate markers --photos examples/calibration/photos \\\n    \
    --camera examples/calibration/portable_camera.json \\\n    \
    --reference examples/calibration/reference.jpg \\\n    \
    --reference-camera examples/calibration/driver_camera.json \\\n    \
    --tag-map examples/calibration/tag_map.json --out markers.json --report report/")]
pub struct MarkersArgs {
    /// Directory of photos (PNG, JPEG, PGM) taken by the portable camera.
    #[arg(long, value_name = "DIR")]
    pub photos: PathBuf,
    /// The portable camera's file (intrinsics and distortion; photos must have its size).
    #[arg(long, value_name = "CAMERA_JSON")]
    pub camera: PathBuf,
    /// The driver camera's image of the helper tags: its frame is the output frame.
    #[arg(long, value_name = "IMAGE")]
    pub reference: PathBuf,
    /// The driver camera's file.
    #[arg(long, value_name = "CAMERA_JSON")]
    pub reference_camera: PathBuf,
    /// The tag map (gazemap.tag_map/1): which tag marks which marker, tag sizes.
    #[arg(long, value_name = "TAG_MAP_JSON")]
    pub tag_map: PathBuf,
    /// The markers file to write (gazemap.markers/1, atomically).
    #[arg(long, value_name = "MARKERS_JSON")]
    pub out: PathBuf,
    /// Also write the calibration report (report.json and report.md) into this directory.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    #[command(flatten)]
    pub solver: SolverArgs,
    #[command(flatten)]
    pub detector: DetectorArgs,
}

/// Measure a headband's tag layout from photos.
///
/// The photos show the headband from all around, each with several of its tags; the central
/// tag's frame is the head frame. Writes gazemap.headband/1.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  \
    gazemap calibrate headband --photos headband_photos/ --camera phone.json \\\n    \
    --tag-size 0.025 --central-tag 0 --out headband.json")]
pub struct HeadbandArgs {
    /// Directory of photos of the headband.
    #[arg(long, value_name = "DIR")]
    pub photos: PathBuf,
    /// The camera's file.
    #[arg(long, value_name = "CAMERA_JSON")]
    pub camera: PathBuf,
    /// Edge length of the tags' black border, metres.
    #[arg(long, value_name = "METRES")]
    pub tag_size: f64,
    /// The central tag's id: its frame is the head frame.
    #[arg(long, default_value_t = 0, value_name = "ID")]
    pub central_tag: u32,
    /// The headband file to write (gazemap.headband/1, atomically).
    #[arg(long, value_name = "HEADBAND_JSON")]
    pub out: PathBuf,
    /// Also write the calibration report (report.json and report.md) into this directory.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    #[command(flatten)]
    pub solver: SolverArgs,
    #[command(flatten)]
    pub detector: DetectorArgs,
}

/// Settings of the solver.
#[derive(Debug, Clone, Args)]
pub struct SolverArgs {
    /// Huber threshold of the corner reprojection error, pixels.
    #[arg(long, default_value_t = CalibParams::default().huber_px, value_name = "PX")]
    pub huber: f64,
    /// Reject detections whose RMS corner error exceeds this many pixels and
    /// 6 × the median.
    #[arg(long, default_value_t = CalibParams::default().reject_min_px, value_name = "PX")]
    pub reject_min: f64,
    /// Floor of the corner noise (per coordinate, pixels) that scales the uncertainties
    /// (sigma_m): the residuals understate a detector's correlated corner errors
    /// (docs/calibration.md).
    #[arg(long, default_value_t = CalibParams::default().sigma_floor_px, value_name = "PX")]
    pub sigma_floor: f64,
}

impl SolverArgs {
    fn params(&self) -> CalibParams {
        CalibParams {
            huber_px: self.huber,
            reject_min_px: self.reject_min,
            sigma_floor_px: self.sigma_floor,
            ..CalibParams::default()
        }
    }
}

/// A photo read and searched.
struct Searched {
    name: String,
    detections: Result<Vec<TagCorners>, String>,
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Reads and searches every photo of `dir`, in parallel, with a progress bar; checks each
/// photo's size against the camera.
fn search_photos(
    dir: &Path,
    camera: &PinholeCamera,
    camera_path: &Path,
    params: DetectorParams,
) -> anyhow::Result<Vec<Searched>> {
    let files: Vec<PathBuf> = ImageDirectory::open(dir)
        .with_context(|| format!("reading the photos of --photos {}", dir.display()))?
        .files()
        .to_vec();
    let bar = ProgressBar::with_draw_target(Some(files.len() as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} photos ({elapsed})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message("detecting tags");
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<Searched>>>> =
        Mutex::new((0..files.len()).map(|_| None).collect());
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(files.len().max(1));
    let size = camera.image_size();
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                let mut detector = match AprilTagDetector::new(params) {
                    Ok(d) => d,
                    Err(e) => {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        if i < files.len() {
                            results.lock().expect("no panic")[i] = Some(Err(e.into()));
                        }
                        return;
                    }
                };
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(path) = files.get(i) else { break };
                    let name = file_name(path);
                    let result = match read_image(path) {
                        Err(e) => Ok(Searched {
                            name,
                            detections: Err(e.to_string()),
                        }),
                        Ok(image) if (image.width(), image.height()) != (size.width, size.height) => {
                            Err(anyhow::Error::new(UsageError(format!(
                                "photo {}: the image is {}×{} px but the camera file {} describes {}×{} px: give the camera file of the camera that took the photos",
                                path.display(),
                                image.width(),
                                image.height(),
                                camera_path.display(),
                                size.width,
                                size.height
                            ))))
                        }
                        Ok(image) => detector
                            .detect(&image)
                            .map(|found| Searched {
                                name,
                                detections: Ok(found
                                    .into_iter()
                                    .map(|d| TagCorners {
                                        tag_id: d.id,
                                        corners_px: d.corners,
                                    })
                                    .collect()),
                            })
                            .map_err(anyhow::Error::from),
                    };
                    results.lock().expect("no panic")[i] = Some(result);
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    results
        .into_inner()
        .expect("no panic")
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err(anyhow::anyhow!("a photo was not searched"))))
        .collect()
}

/// Turns searched photos into views, warning about photos without tags or unreadable.
fn photo_views(
    searched: Vec<Searched>,
    camera: PinholeCamera,
    warnings: &mut Vec<String>,
) -> Vec<View> {
    let mut views = Vec::new();
    for s in searched {
        match s.detections {
            Ok(d) => {
                if d.is_empty() {
                    let w = format!("photo {}: no AprilTag found; skipped", s.name);
                    eprintln!("warning: {w}");
                    warnings.push(w);
                }
                views.push(View {
                    name: s.name,
                    camera,
                    detections: d,
                });
            }
            Err(e) => {
                let w = format!("photo {}: cannot be read ({e}); skipped", s.name);
                eprintln!("warning: {w}");
                warnings.push(w);
            }
        }
    }
    views
}

/// `gazemap calibrate markers`.
pub fn markers(args: &MarkersArgs) -> anyhow::Result<ExitCode> {
    gazemap_formats::check_output(
        &args.out,
        &[
            &args.camera,
            &args.reference,
            &args.reference_camera,
            &args.tag_map,
        ],
    )?;
    let tag_map = TagMap::read(&args.tag_map).context("reading --tag-map")?;
    let camera = CameraFile::read(&args.camera).context("reading --camera")?;
    let reference_camera =
        CameraFile::read(&args.reference_camera).context("reading --reference-camera")?;
    let params = args.detector.params();
    // The reference image.
    let image = read_image(&args.reference).context("reading --reference")?;
    let rsize = reference_camera.camera.image_size();
    if (image.width(), image.height()) != (rsize.width, rsize.height) {
        return Err(UsageError(format!(
            "reference image {}: the image is {}×{} px but the camera file {} describes {}×{} px: give the driver camera's file with --reference-camera",
            args.reference.display(),
            image.width(),
            image.height(),
            args.reference_camera.display(),
            rsize.width,
            rsize.height
        ))
        .into());
    }
    let mut detector = AprilTagDetector::new(params).context("setting up the tag detector")?;
    let reference_detections: Vec<TagCorners> = detector
        .detect(&image)
        .context("detecting tags in the reference image")?
        .into_iter()
        .map(|d| TagCorners {
            tag_id: d.id,
            corners_px: d.corners,
        })
        .collect();
    drop(detector);
    let searched = search_photos(&args.photos, &camera.camera, &args.camera, params)?;
    let mut warnings = Vec::new();
    let mut views = vec![View {
        name: file_name(&args.reference),
        camera: reference_camera.camera,
        detections: reference_detections,
    }];
    views.extend(photo_views(searched, camera.camera, &mut warnings));
    let problem = Problem {
        views,
        reference: Reference::View(0),
        tag_size_m: tag_map.tag_size_m,
        tag_sizes_m: tag_map.tag_sizes_m.clone(),
        required: tag_map
            .markers
            .iter()
            .map(|m| RequiredTag {
                tag_id: m.tag_id,
                label: format!("marker {} {:?}", m.id, m.name),
            })
            .collect(),
        params: args.solver.params(),
    };
    let solution = calibrate::<DriverCamera>(&problem).context("calibrating the markers")?;
    let markers = MarkerSet::new(tag_map.markers.iter().map(|m| {
        let tag = &solution.tags[&m.tag_id];
        Marker {
            id: m.id,
            name: m.name.clone(),
            group: m.group,
            position_m: tag.world_from_tag.translation().into(),
            sigma_m: Some(tag.sigma_m),
            table_group: m.table_group,
        }
    }))
    .map_err(|id| anyhow::anyhow!("duplicate marker id {id} in the tag map"))?;
    view_warnings(&solution, &mut warnings);
    let report = Report::new("markers", &problem, &solution, Some(&tag_map), warnings);
    finish(&report, args.report.as_deref(), &args.out, |out| {
        markers.write(out)
    })
}

/// `gazemap calibrate headband`.
pub fn headband(args: &HeadbandArgs) -> anyhow::Result<ExitCode> {
    gazemap_formats::check_output(&args.out, &[&args.camera])?;
    if !(args.tag_size.is_finite() && args.tag_size > 0.0) {
        return Err(UsageError(format!(
            "--tag-size {}: the tags' black-border edge must be a positive length in metres",
            args.tag_size
        ))
        .into());
    }
    let camera = CameraFile::read(&args.camera).context("reading --camera")?;
    let searched = search_photos(
        &args.photos,
        &camera.camera,
        &args.camera,
        args.detector.params(),
    )?;
    let mut warnings = Vec::new();
    let views = photo_views(searched, camera.camera, &mut warnings);
    let problem = Problem {
        views,
        reference: Reference::Tag(args.central_tag),
        tag_size_m: args.tag_size,
        tag_sizes_m: Default::default(),
        required: Vec::new(),
        params: args.solver.params(),
    };
    let solution = calibrate::<Head>(&problem).context("calibrating the headband")?;
    let headband = Headband {
        tag_family: "tag36h11".into(),
        tag_size_m: args.tag_size,
        central_tag_id: args.central_tag,
        tags: solution
            .tags
            .iter()
            .map(|(&id, t)| (id, t.world_from_tag))
            .collect(),
    };
    view_warnings(&solution, &mut warnings);
    let report = Report::new("headband", &problem, &solution, None, warnings);
    finish(&report, args.report.as_deref(), &args.out, |out| {
        headband.write(out)
    })
}

/// Warnings about photos that took no part (besides those without tags, already warned about)
/// and about a refinement that did not converge.
fn view_warnings<W: Frame>(solution: &Calibration<W>, warnings: &mut Vec<String>) {
    for v in &solution.views {
        let why = match v.status {
            ViewStatus::NotConnected => "shares no chain of tags with the reference; not used",
            ViewStatus::AllRejected => "every detection in it was rejected; not used",
            _ => continue,
        };
        let w = format!("photo {}: {why}", v.name);
        eprintln!("warning: {w}");
        warnings.push(w);
    }
    if !solution.converged {
        let w = "the refinement stopped at its iteration limit before converging".to_owned();
        eprintln!("warning: {w}");
        warnings.push(w);
    }
}

/// Writes the output (by `write`) and, with `report_dir`, its report — together or not at all
/// — then prints the summary.
fn finish(
    report: &Report,
    report_dir: Option<&Path>,
    out: &Path,
    write: impl FnOnce(&Path) -> Result<(), gazemap_formats::FormatError>,
) -> anyhow::Result<ExitCode> {
    gazemap_formats::write_together(|| -> anyhow::Result<()> {
        if let Some(dir) = report_dir {
            report.write(dir)?;
        }
        write(out).context("writing --out")?;
        Ok(())
    })?;
    print_summary(report, out);
    Ok(ExitCode::SUCCESS)
}

fn print_summary(report: &Report, out: &Path) {
    let s = &report.summary;
    println!(
        "calibrated {} tags from {} of {} views ({} detections rejected)",
        s.tags_solved, s.views_used, s.views_total, s.detections_rejected
    );
    println!(
        "corner reprojection RMS: {:.3} px initial → {:.3} px refined (noise σ̂ {:.3} px, {:.3} px used for σ)",
        s.rms_initial_px, s.rms_final_px, s.sigma_px, s.sigma_used_px
    );
    if let Some((label, sigma)) = &s.worst_sigma {
        println!("worst σ: {label}, {:.2} mm", sigma * 1e3);
    }
    println!("wrote {}", out.display());
}

/// The calibration report (`docs/formats.md`, *Calibration report*).
#[derive(Serialize)]
struct Report {
    schema: &'static str,
    kind: &'static str,
    summary: Summary,
    photos: Vec<PhotoOut>,
    tags: Vec<TagOut>,
    rejected: Vec<RejectedOut>,
    warnings: Vec<String>,
}

#[derive(Serialize)]
struct Summary {
    views_total: usize,
    views_used: usize,
    tags_solved: usize,
    detections_rejected: usize,
    rms_initial_px: f64,
    rms_final_px: f64,
    sigma_px: f64,
    sigma_used_px: f64,
    iterations: usize,
    /// (what, σ in metres) of the tag (marker for a car) with the largest σ.
    worst_sigma: Option<(String, f64)>,
}

#[derive(Serialize)]
struct PhotoOut {
    name: String,
    status: &'static str,
    tags: Vec<u32>,
    rms_px: Option<f64>,
}

#[derive(Serialize)]
struct TagOut {
    tag_id: u32,
    role: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    marker_id: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    size_m: f64,
    position_m: [f64; 3],
    quaternion_wxyz: [f64; 4],
    sigma_m: f64,
    rms_initial_px: f64,
    rms_final_px: f64,
    photos: Vec<String>,
}

#[derive(Serialize)]
struct RejectedOut {
    photo: String,
    tag_id: u32,
    rms_px: Option<f64>,
    reason: String,
}

impl Report {
    fn new<W: Frame>(
        kind: &'static str,
        problem: &Problem,
        solution: &Calibration<W>,
        tag_map: Option<&TagMap>,
        warnings: Vec<String>,
    ) -> Self {
        let photos: Vec<PhotoOut> = solution
            .views
            .iter()
            .map(|v| PhotoOut {
                name: v.name.clone(),
                status: match v.status {
                    ViewStatus::Used => "used",
                    ViewStatus::NoTags => "no_tags",
                    ViewStatus::NotConnected => "not_connected",
                    ViewStatus::AllRejected => "all_rejected",
                },
                tags: v.tags.clone(),
                rms_px: v.rms_px,
            })
            .collect();
        let tags: Vec<TagOut> = solution
            .tags
            .values()
            .map(|t| {
                let marker = tag_map.and_then(|m| m.marker_of_tag(t.tag_id));
                let p = t.world_from_tag.translation();
                let mut q = t.world_from_tag.rotation().into_inner();
                if q.w < 0.0 {
                    q = -q;
                }
                TagOut {
                    tag_id: t.tag_id,
                    role: match (kind, marker) {
                        ("headband", _) => "headband",
                        (_, Some(_)) => "marker",
                        _ => "helper",
                    },
                    marker_id: marker.map(|m| m.id),
                    name: marker.map(|m| m.name.clone()),
                    size_m: t.size_m,
                    position_m: [p.x, p.y, p.z],
                    quaternion_wxyz: [q.w, q.i, q.j, q.k],
                    sigma_m: t.sigma_m,
                    rms_initial_px: t.rms_initial_px,
                    rms_final_px: t.rms_final_px,
                    photos: t
                        .views
                        .iter()
                        .map(|&v| problem.views[v].name.clone())
                        .collect(),
                }
            })
            .collect();
        let worst_sigma = tags
            .iter()
            .filter(|t| t.role != "helper")
            .max_by(|a, b| a.sigma_m.total_cmp(&b.sigma_m))
            .map(|t| {
                let label = match (t.marker_id, &t.name) {
                    (Some(id), Some(name)) => format!("marker {id} {name:?} (tag {})", t.tag_id),
                    _ => format!("tag {}", t.tag_id),
                };
                (label, t.sigma_m)
            });
        Self {
            schema: "gazemap.calibration_report/1",
            kind,
            summary: Summary {
                views_total: solution.views.len(),
                views_used: solution
                    .views
                    .iter()
                    .filter(|v| v.status == ViewStatus::Used)
                    .count(),
                tags_solved: solution.tags.len(),
                detections_rejected: solution.rejected.len(),
                rms_initial_px: solution.rms_initial_px,
                rms_final_px: solution.rms_final_px,
                sigma_px: solution.sigma_px,
                sigma_used_px: solution.sigma_used_px,
                iterations: solution.iterations,
                worst_sigma,
            },
            photos,
            tags,
            rejected: solution
                .rejected
                .iter()
                .map(|r| RejectedOut {
                    photo: r.view_name.clone(),
                    tag_id: r.tag_id,
                    rms_px: r.rms_px.is_finite().then_some(r.rms_px),
                    reason: r.reason.clone(),
                })
                .collect(),
            warnings,
        }
    }

    fn markdown(&self) -> String {
        use std::fmt::Write;
        let s = &self.summary;
        let mut md = String::new();
        let _ = writeln!(md, "# Calibration report ({})\n", self.kind);
        let _ = writeln!(
            md,
            "{} tags solved from {} of {} views; {} detections rejected. Corner reprojection RMS {:.3} px initial → {:.3} px refined; estimated corner noise σ̂ {:.3} px ({:.3} px used for the uncertainties); {} Levenberg–Marquardt iterations.\n",
            s.tags_solved,
            s.views_used,
            s.views_total,
            s.detections_rejected,
            s.rms_initial_px,
            s.rms_final_px,
            s.sigma_px,
            s.sigma_used_px,
            s.iterations
        );
        if let Some((label, sigma)) = &s.worst_sigma {
            let _ = writeln!(
                md,
                "Largest uncertainty: {label}, σ = {:.2} mm.\n",
                sigma * 1e3
            );
        }
        let _ = writeln!(md, "## Tags\n");
        let _ = writeln!(
            md,
            "| tag | role | marker | position (m) | σ (mm) | RMS before (px) | RMS after (px) | photos |"
        );
        let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- | --- |");
        for t in &self.tags {
            let _ = writeln!(
                md,
                "| {} | {} | {} | ({:.4}, {:.4}, {:.4}) | {:.2} | {:.3} | {:.3} | {} |",
                t.tag_id,
                t.role,
                match (t.marker_id, &t.name) {
                    (Some(id), Some(n)) => format!("{id} {n}"),
                    _ => String::new(),
                },
                t.position_m[0],
                t.position_m[1],
                t.position_m[2],
                t.sigma_m * 1e3,
                t.rms_initial_px,
                t.rms_final_px,
                t.photos.join(", ")
            );
        }
        let _ = writeln!(md, "\n## Photos\n");
        let _ = writeln!(md, "| photo | status | tags | RMS (px) |");
        let _ = writeln!(md, "| --- | --- | --- | --- |");
        for p in &self.photos {
            let tags: Vec<String> = p.tags.iter().map(u32::to_string).collect();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                p.name,
                p.status,
                tags.join(", "),
                p.rms_px.map_or_else(String::new, |e| format!("{e:.3}"))
            );
        }
        let _ = writeln!(md, "\n## Rejected detections\n");
        if self.rejected.is_empty() {
            let _ = writeln!(md, "None.");
        } else {
            let _ = writeln!(md, "| photo | tag | RMS (px) | reason |");
            let _ = writeln!(md, "| --- | --- | --- | --- |");
            for r in &self.rejected {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} |",
                    r.photo,
                    r.tag_id,
                    r.rms_px.map_or_else(String::new, |e| format!("{e:.2}")),
                    r.reason
                );
            }
        }
        if !self.warnings.is_empty() {
            let _ = writeln!(md, "\n## Warnings\n");
            for w in &self.warnings {
                let _ = writeln!(md, "- {w}");
            }
        }
        md
    }

    fn write(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the report directory {}", dir.display()))?;
        let mut json = serde_json::to_string_pretty(self).expect("the report serializes");
        json.push('\n');
        write_text_atomic(&dir.join("report.json"), &json).context("writing the report")?;
        write_text_atomic(&dir.join("report.md"), &self.markdown())
            .context("writing the report")?;
        Ok(())
    }
}
