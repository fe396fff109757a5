//! `gazemap tags detect` and `gazemap headpose`: the command-line glue over `gazemap-vision`
//! (argument definitions, file paths, progress and terminal output). The work is in the crate.

use std::io::{BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use gazemap_formats::import::ImportOptions;
use gazemap_formats::{CameraFile, FrameRecord, FramesWriter, Headband, LabelJoin, Phase};
use gazemap_geometry::{DriverCamera, EulerAngles};
use gazemap_vision::{
    AprilTagDetector, DetectorParams, FrameInput, FusionMethod, FusionParams, HeadPosePipeline,
    HeadbandModel, ImageDirectory, QueuedFrame, TagDetection, TagDetector, TagPose,
    TagPoseEstimator, TagPoseParams, TrackingParams, Y4mReader, frame_record, process_in_segments,
    read_image,
};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use crate::cmd::args::{PhaseArg, flag_of};
use crate::cmd::video;
use crate::exit::{BAD_INPUT, UsageError};

/// `gazemap tags …`.
#[derive(Debug, Args)]
pub struct TagsArgs {
    #[command(subcommand)]
    pub command: TagsCommand,
}

/// The subcommands of `gazemap tags`.
#[derive(Debug, Subcommand)]
pub enum TagsCommand {
    /// Detect AprilTags (tag36h11) in images; with a camera, estimate each tag's pose.
    Detect(TagsDetectArgs),
}

/// Settings of the AprilTag detector (defaults: the upstream AprilTag test's).
#[derive(Debug, Clone, Args)]
pub struct DetectorArgs {
    /// Detect quads on an image shrunk by this factor (faster; loses small tags).
    #[arg(long, default_value_t = DetectorParams::default().decimate, value_name = "FACTOR")]
    pub decimate: f32,
    /// Gaussian blur σ of the segmentation image, pixels (helps very noisy images).
    #[arg(long, default_value_t = DetectorParams::default().blur_sigma, value_name = "SIGMA_PX")]
    pub blur: f32,
    /// Snap quad edges to image gradients (worth it with --decimate > 1).
    #[arg(long)]
    pub refine_edges: bool,
    /// Bits the decoder may correct (0–3).
    #[arg(long, default_value_t = DetectorParams::default().max_hamming, value_name = "BITS")]
    pub max_hamming: u32,
    /// Threads the detector uses inside one image.
    #[arg(long, default_value_t = DetectorParams::default().threads, value_name = "N")]
    pub threads: u32,
    /// Minimum local contrast segmented, gray levels (the C library's min_white_black_diff;
    /// headpose raises it above each frame's noise, see --noise-contrast).
    #[arg(long, default_value_t = DetectorParams::default().min_white_black_diff, value_name = "LEVELS")]
    pub min_contrast: u8,
}

impl DetectorArgs {
    pub(crate) fn params(&self) -> DetectorParams {
        DetectorParams {
            max_hamming: self.max_hamming,
            decimate: self.decimate,
            blur_sigma: self.blur,
            refine_edges: self.refine_edges,
            threads: self.threads,
            min_white_black_diff: self.min_contrast,
            ..DetectorParams::default()
        }
    }
}

/// Detect AprilTags (tag36h11) in images.
///
/// Prints, for each image, every tag found: id, corrected bits (hamming), decision margin,
/// centre and corners p0…p3 in pixels. Corners follow AprilTag's convention (docs/conventions.md):
/// p0…p3 are the tag points (−1,+1), (+1,+1), (+1,−1), (−1,−1), i.e. bottom-left, bottom-right,
/// top-right, top-left of an upright tag, counter-clockwise on screen, at the outer corners of
/// the black border; (0,0) is the top-left corner of the top-left pixel. With --camera and
/// --tag-size, each tag's pose camera_from_tag is given too (corners undistorted first).
///
/// --json prints one JSON object {"schema": "gazemap.tag_detections/1", "images": [...]} with an
/// entry per image: {"file", "width", "height", "detections": [{"id", "hamming",
/// "decision_margin", "center", "corners", "homography", "pose": {"translation_m",
/// "quaternion_wxyz", "euler_deg", "object_space_error_m2"}}]}, or {"file", "error"} for an
/// image that cannot be read (docs/formats.md). Exit code 2 if any image cannot be read.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    gazemap tags detect frame_0001.png\n  \
    gazemap tags detect shots/*.jpg --json > tags.json\n  \
    gazemap tags detect photo.png --camera examples/driver_camera.json --tag-size 0.025")]
pub struct TagsDetectArgs {
    /// Images to search (PNG, JPEG, PGM/PNM; colour is converted to luma).
    #[arg(required = true, value_name = "IMAGE")]
    pub images: Vec<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// A camera file: also estimate each tag's pose in that camera's frame.
    #[arg(long, value_name = "CAMERA_JSON", requires = "tag_size")]
    pub camera: Option<PathBuf>,
    /// Edge length of the tags' black border, metres (with --camera).
    #[arg(long, value_name = "METRES", requires = "camera")]
    pub tag_size: Option<f64>,
    #[command(flatten)]
    pub detector: DetectorArgs,
}

/// How `headpose` fuses the tags' head poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Weighted geodesic median of rotations, geometric median of positions (robust).
    Geodesic,
    /// The paper's: median of each Euler angle and of each position coordinate.
    PerAngle,
}

impl From<MethodArg> for FusionMethod {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Geodesic => FusionMethod::GeodesicMedian,
            MethodArg::PerAngle => FusionMethod::PerAngleMedian,
        }
    }
}

/// Estimate the head pose of every frame from the AprilTag headband.
///
/// Reads the frames of a directory of images (PNG, JPEG, PGM) in name order, or a YUV4MPEG2
/// stream on standard input with --frames - (for example from ffmpeg), detects the headband's
/// tags, estimates each tag's pose, carries it to the head frame and fuses the estimates into
/// one head pose per frame, written as a head-pose frames CSV (docs/formats.md). A frame with too
/// few tags is kept and marked missing; an unreadable frame is reported, marked missing, and the
/// run goes on. Exit code 2 if any frame could not be read.
///
/// Offline input (a directory, a .y4m file) is processed with frames in parallel across the
/// cores (contiguous segments of frames, tracking inside each), written in frame order.
///
/// Many recordings: give several inputs (or quoted glob patterns) with --out-dir; each input is
/// written to DIR/NAME.csv (NAME: the input's name, with parent directories added where two
/// inputs share one), inputs run in parallel with one progress bar, the driver id of each is
/// NAME unless --driver is given, and an input that fails is reported while the others go on.
/// Exit code 0 when all succeeded, 2 when any failed on bad input or had unreadable frames,
/// else 1.
#[derive(Debug, Args)]
#[command(after_help = "Examples:\n  \
    gazemap headpose --frames frames/ --camera cam.json --headband headband.json --out headpose.csv\n  \
    gazemap headpose --frames 'fleet/*/frames' --camera cam.json --headband headband.json --out-dir poses/\n  \
    ffmpeg -i drive.mp4 -f yuv4mpegpipe - | gazemap headpose --frames - --camera cam.json \\\n      \
    --headband headband.json --out headpose.csv --driver d03 --phase driving")]
pub struct HeadposeArgs {
    /// A directory of images, a .y4m file, or - for a YUV4MPEG2 stream on standard input; with
    /// --out-dir, several of them or glob patterns (quoted).
    #[arg(long, value_name = "DIR|Y4M|-", num_args = 1.., required = true)]
    pub frames: Vec<PathBuf>,
    /// The driver camera's file (intrinsics and distortion; frames must have its size).
    #[arg(long, value_name = "CAMERA_JSON")]
    pub camera: PathBuf,
    /// The headband file (tag size and each tag's pose on the head).
    #[arg(long, value_name = "HEADBAND_JSON")]
    pub headband: PathBuf,
    /// The head-pose CSV to write (atomically), for one input.
    #[arg(
        long,
        value_name = "CSV",
        required_unless_present = "out_dir",
        conflicts_with = "out_dir"
    )]
    pub out: Option<PathBuf>,
    /// The directory of the outputs, one NAME.csv per input (created if needed).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// Driver id written into the CSV [default: d01; with --out-dir, each input's NAME].
    #[arg(long)]
    pub driver: Option<String>,
    /// Study phase written into the CSV.
    #[arg(long, value_enum, default_value_t = flag_of(ImportOptions::default().phase).expect("a flag"))]
    pub phase: PhaseArg,
    /// Frames per second for time_s (default: the y4m header's rate, else 30).
    #[arg(long, value_name = "FPS")]
    pub fps: Option<f64>,
    /// How the tags' head poses are fused.
    #[arg(long, value_enum,
          default_value_t = flag_of(FusionParams::default().method).expect("the default fusion has a flag"))]
    pub method: MethodArg,
    /// Frames with fewer headband tags are marked missing.
    #[arg(long, default_value_t = FusionParams::default().min_tags, value_name = "N")]
    pub min_tags: usize,
    /// Search every frame whole (no region-of-interest tracking).
    #[arg(long)]
    pub no_tracking: bool,
    /// The whole frame (no tracked region, or the headband lost in it) is first searched with
    /// quad decimation by this factor and edge refinement, then at full resolution around the
    /// tags found; the full-resolution whole frame only if that fails (1: no coarse search;
    /// 2 is faster, but loses accuracy on small tags).
    #[arg(long, default_value_t = TrackingParams::default().coarse_decimate, value_name = "FACTOR")]
    pub coarse_decimate: f32,
    /// Raise the detector's minimum contrast to this many times each frame's noise σ (at most
    /// --max-contrast gray levels), so that flat noisy areas are not searched for quads; 0: the
    /// detector's --min-contrast only.
    #[arg(long, default_value_t = TrackingParams::default().noise_contrast, value_name = "K")]
    pub noise_contrast: f64,
    /// Upper bound of the contrast derived from the noise, gray levels.
    #[arg(long, default_value_t = TrackingParams::default().max_contrast, value_name = "LEVELS")]
    pub max_contrast: u8,
    /// Workers processing frames of one offline input in parallel [default: the cores; with
    /// --out-dir and at least as many inputs as cores, 1].
    #[arg(long, value_name = "N")]
    pub frame_workers: Option<usize>,
    /// A labels CSV of the video (from `gazemap simulate --video`; docs/formats.md): the output
    /// has one row per label, joined on the video frame, with the label's driver, phase, frame,
    /// time and target instead of --driver, --phase and --fps.
    #[arg(long, value_name = "LABELS_CSV")]
    pub labels: Option<PathBuf>,
    #[command(flatten)]
    pub detector: DetectorArgs,
}

/// The `schema` key of `tags detect --json` (docs/formats.md).
pub const TAG_DETECTIONS_SCHEMA: &str = "gazemap.tag_detections/1";

/// `tags detect --json`: the schema and one entry per image, in the order given.
#[derive(Serialize)]
struct DetectionsOut<'a> {
    schema: &'static str,
    images: Vec<ImageOut<'a>>,
}

#[derive(Serialize)]
struct PoseOut {
    translation_m: [f64; 3],
    quaternion_wxyz: [f64; 4],
    euler_deg: [f64; 3],
    object_space_error_m2: f64,
}

#[derive(Serialize)]
struct DetectionOut<'a> {
    #[serde(flatten)]
    detection: &'a TagDetection,
    #[serde(skip_serializing_if = "Option::is_none")]
    pose: Option<PoseOut>,
}

#[derive(Serialize)]
#[serde(untagged)]
enum ImageOut<'a> {
    Found {
        file: String,
        width: u32,
        height: u32,
        detections: Vec<DetectionOut<'a>>,
    },
    Failed {
        file: String,
        error: String,
    },
}

fn pose_out(pose: &TagPose<DriverCamera>) -> PoseOut {
    let t = pose.camera_from_tag.translation();
    let mut q = pose.camera_from_tag.rotation().into_inner();
    if q.w < 0.0 {
        q = -q;
    }
    let e = EulerAngles::from_quaternion(&pose.camera_from_tag.rotation()).to_degrees();
    PoseOut {
        translation_m: [t.x, t.y, t.z],
        quaternion_wxyz: [q.w, q.i, q.j, q.k],
        euler_deg: e,
        object_space_error_m2: pose.object_space_error,
    }
}

/// Detects tags in each image and prints them. Exit code 2 if any image cannot be read.
pub fn tags_detect(args: &TagsDetectArgs) -> anyhow::Result<ExitCode> {
    let mut detector =
        AprilTagDetector::new(args.detector.params()).context("setting up the tag detector")?;
    let estimator = match (&args.camera, args.tag_size) {
        (Some(path), Some(size)) => {
            let camera =
                CameraFile::read(path).context("reading the camera given with --camera")?;
            Some(
                TagPoseEstimator::new(camera.camera, size, TagPoseParams::default())
                    .context("--tag-size")?,
            )
        }
        _ => None,
    };
    let mut stdout = std::io::stdout().lock();
    let mut bad = 0usize;
    let mut found = Vec::new();
    for path in &args.images {
        let image = match read_image(path) {
            Ok(image) => image,
            Err(e) => {
                bad += 1;
                eprintln!("error: {e}");
                found.push((path, Err(e.to_string())));
                continue;
            }
        };
        if let Some(estimator) = &estimator {
            let size = estimator.camera().image_size();
            if (image.width(), image.height()) != (size.width, size.height) {
                eprintln!(
                    "warning: {}: image is {}×{} px, the camera file describes {}×{} px; poses assume the camera's calibration",
                    path.display(),
                    image.width(),
                    image.height(),
                    size.width,
                    size.height
                );
            }
        }
        let detections = detector
            .detect(&image)
            .with_context(|| format!("detecting tags in {}", path.display()))?;
        let poses: Vec<Option<TagPose<DriverCamera>>> = detections
            .iter()
            .map(|d| {
                let estimator = estimator.as_ref()?;
                match estimator.estimate(d) {
                    Ok(pose) => Some(pose),
                    Err(e) => {
                        eprintln!("warning: {}: {e}", path.display());
                        None
                    }
                }
            })
            .collect();
        found.push((path, Ok((image.width(), image.height(), detections, poses))));
    }
    if args.json {
        let images: Vec<ImageOut<'_>> = found
            .iter()
            .map(|(path, result)| match result {
                Ok((width, height, detections, poses)) => ImageOut::Found {
                    file: path.display().to_string(),
                    width: *width,
                    height: *height,
                    detections: detections
                        .iter()
                        .zip(poses)
                        .map(|(detection, pose)| DetectionOut {
                            detection,
                            pose: pose.as_ref().map(pose_out),
                        })
                        .collect(),
                },
                Err(error) => ImageOut::Failed {
                    file: path.display().to_string(),
                    error: error.clone(),
                },
            })
            .collect();
        let out = DetectionsOut {
            schema: TAG_DETECTIONS_SCHEMA,
            images,
        };
        serde_json::to_writer_pretty(&mut stdout, &out)?;
        writeln!(stdout)?;
    } else {
        for (path, result) in &found {
            let Ok((width, height, detections, poses)) = result else {
                writeln!(stdout, "{}: unreadable", path.display())?;
                continue;
            };
            writeln!(
                stdout,
                "{}: {width}×{height}, {} tags",
                path.display(),
                detections.len()
            )?;
            for (d, pose) in detections.iter().zip(poses) {
                let c = &d.corners;
                write!(
                    stdout,
                    "  id {:3}  hamming {}  margin {:6.1}  centre ({:.2}, {:.2})  corners ({:.2}, {:.2}) ({:.2}, {:.2}) ({:.2}, {:.2}) ({:.2}, {:.2})",
                    d.id,
                    d.hamming,
                    d.decision_margin,
                    d.center[0],
                    d.center[1],
                    c[0][0],
                    c[0][1],
                    c[1][0],
                    c[1][1],
                    c[2][0],
                    c[2][1],
                    c[3][0],
                    c[3][1]
                )?;
                if let Some(pose) = pose {
                    let p = pose_out(pose);
                    write!(
                        stdout,
                        "  t ({:.4}, {:.4}, {:.4}) m  pitch/yaw/roll ({:.2}, {:.2}, {:.2})°",
                        p.translation_m[0],
                        p.translation_m[1],
                        p.translation_m[2],
                        p.euler_deg[0],
                        p.euler_deg[1],
                        p.euler_deg[2]
                    )?;
                }
                writeln!(stdout)?;
            }
        }
    }
    stdout.flush()?;
    Ok(if bad == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(BAD_INPUT)
    })
}

/// How many per-frame notes (missing, unreadable) are printed before they are only counted.
const MAX_NOTES: usize = 20;

/// Estimates the head pose of every frame and writes the head-pose CSV (or, with --out-dir,
/// one per input). Exit code 2 if any frame could not be read.
pub fn headpose(args: &HeadposeArgs) -> anyhow::Result<ExitCode> {
    if let Some(driver) = &args.driver
        && driver.trim().is_empty()
    {
        return Err(UsageError(
            "--driver is empty: it names the driver in every row of the CSV".to_owned(),
        )
        .into());
    }
    if let Some(fps) = args.fps
        && !(fps.is_finite() && fps > 0.0)
    {
        return Err(UsageError(format!("--fps {fps}: must be a positive number")).into());
    }
    if args.frame_workers == Some(0) {
        return Err(UsageError("--frame-workers 0: must be at least 1".to_owned()).into());
    }
    let setup = HeadposeSetup::new(args)?;
    let cores = rayon::current_num_threads();
    let Some(out_dir) = &args.out_dir else {
        let [input] = args.frames.as_slice() else {
            return Err(UsageError(format!(
                "{} inputs given with --out: give one input with --out, or several with --out-dir",
                args.frames.len()
            ))
            .into());
        };
        let out = args.out.as_ref().expect("clap requires --out or --out-dir");
        gazemap_formats::check_output(out, &[input, &args.camera, &args.headband])?;
        if let Some(labels) = &args.labels {
            gazemap_formats::check_output(out, &[labels])?;
        }
        let driver = args.driver.as_deref().unwrap_or("d01");
        let workers = args.frame_workers.unwrap_or(cores);
        let done = headpose_one(args, &setup, input, out, driver, workers, true, &|_| {})?;
        eprintln!("headpose: {} → {}", done.summary, out.display());
        return Ok(ExitCode::from(done.code));
    };
    if args.labels.is_some() {
        return Err(UsageError(
            "--labels joins the labels of one video: give one input with --out".to_owned(),
        )
        .into());
    }
    let jobs = crate::cmd::batch::plan(
        &args.frames,
        out_dir,
        "csv",
        &[&args.camera, &args.headband],
    )?;
    let workers = args
        .frame_workers
        .unwrap_or(if jobs.len() >= cores { 1 } else { cores });
    Ok(crate::cmd::batch::run_all(
        "headpose",
        &jobs,
        "frames",
        |job, tick| {
            let driver = args.driver.as_deref().unwrap_or(&job.name);
            headpose_one(
                args,
                &setup,
                &job.input,
                &job.output,
                driver,
                workers,
                false,
                tick,
            )
        },
    ))
}

/// What every input of `headpose` shares: the camera, the headband and the settings.
struct HeadposeSetup {
    camera: CameraFile,
    model: HeadbandModel,
    detector: DetectorParams,
    fusion: FusionParams,
    tracking: TrackingParams,
}

impl HeadposeSetup {
    fn new(args: &HeadposeArgs) -> anyhow::Result<Self> {
        let camera =
            CameraFile::read(&args.camera).context("reading the camera given with --camera")?;
        let headband =
            Headband::read(&args.headband).context("reading the headband given with --headband")?;
        let model = HeadbandModel::from_headband(&headband)
            .with_context(|| format!("{}", args.headband.display()))?;
        let detector = args.detector.params();
        // Checked once here, so that a bad setting is one usage error, not one per worker.
        AprilTagDetector::new(detector).context("setting up the tag detector")?;
        let fusion = FusionParams {
            method: args.method.into(),
            min_tags: args.min_tags,
            ..FusionParams::default()
        };
        let tracking = TrackingParams {
            enabled: !args.no_tracking,
            coarse_decimate: args.coarse_decimate,
            noise_contrast: args.noise_contrast,
            max_contrast: args.max_contrast,
            ..TrackingParams::default()
        };
        let s = Self {
            camera,
            model,
            detector,
            fusion,
            tracking,
        };
        s.pipeline()
            .context("--min-tags, --coarse-decimate or --noise-contrast")?;
        Ok(s)
    }

    fn pipeline(&self) -> Result<HeadPosePipeline<AprilTagDetector>, gazemap_vision::VisionError> {
        HeadPosePipeline::new(
            AprilTagDetector::new(self.detector)?,
            self.camera.camera,
            self.model.clone(),
            TagPoseParams::default(),
            self.fusion,
            self.tracking,
        )
    }
}

/// Frames of a segment of a stream (decoded images wait in memory: 64 frames of 1280×720 are
/// 59 MB); a directory's segments hold file names and are longer.
const STREAM_SEGMENT: usize = 64;
const FILE_SEGMENT: usize = 256;

/// One input of `headpose` into `out`. `own_bar`: a progress bar of this input's frames (one
/// input), else the frames are counted through `tick`.
#[allow(clippy::too_many_arguments)]
fn headpose_one(
    args: &HeadposeArgs,
    setup: &HeadposeSetup,
    input: &Path,
    out: &Path,
    driver: &str,
    workers: usize,
    own_bar: bool,
    tick: &(dyn Fn(u64) + Sync),
) -> anyhow::Result<crate::cmd::batch::Done> {
    let camera = &setup.camera;
    let size = camera.camera.image_size();
    let y4m_size_check = |reader_size: (u32, u32), what: &str| -> anyhow::Result<()> {
        // Every frame of a stream has the header's size: a camera file of another size is
        // the wrong file, said once before any frame rather than once per frame.
        if reader_size != (size.width, size.height) {
            let (w, h) = reader_size;
            return Err(UsageError(format!(
                "the frames of the y4m {what} are {w}×{h} px but the camera file {} describes {}×{} px: give the camera file of the camera that recorded the stream",
                args.camera.display(),
                size.width,
                size.height
            ))
            .into());
        }
        Ok(())
    };
    let (source, total, header_fps, segment): (
        Box<dyn Iterator<Item = QueuedFrame>>,
        Option<u64>,
        _,
        usize,
    ) = if input.as_os_str() == "-" || input.is_file() {
        // A y4m stream: standard input or a file.
        let (source, context, what): (Box<dyn std::io::Read>, String, String) =
            if input.as_os_str() == "-" {
                (
                    Box::new(std::io::stdin()),
                    "reading the y4m stream on standard input (--frames -)".to_owned(),
                    "stream".to_owned(),
                )
            } else {
                let file = gazemap_formats::open_input(input)?;
                (
                    Box::new(file),
                    format!("reading the y4m file {}", input.display()),
                    format!("file {}", input.display()),
                )
            };
        let reader = Y4mReader::new(BufReader::with_capacity(1 << 20, source)).context(context)?;
        y4m_size_check(reader.size(), &what)?;
        let rate = reader
            .frame_rate()
            .map(|(n, d)| f64::from(n) / f64::from(d));
        (
            Box::new(reader.map(QueuedFrame::from)),
            None,
            rate,
            STREAM_SEGMENT,
        )
    } else {
        let dir = ImageDirectory::open(input).context("--frames")?;
        let files = dir.files().to_vec();
        let n = files.len() as u64;
        // One segment per worker when the recording is short, so that every core works.
        let segment = (files.len().div_ceil(workers.max(1))).clamp(1, FILE_SEGMENT);
        (
            Box::new(files.into_iter().enumerate().map(|(i, path)| QueuedFrame {
                index: i as u64,
                name: path.display().to_string(),
                input: FrameInput::File(path),
            })),
            Some(n),
            None,
            segment,
        )
    };
    let fps = args.fps.or(header_fps).unwrap_or(30.0);
    let phase = Phase::from(args.phase);

    let bar = match total {
        Some(n) => ProgressBar::new(n),
        None => ProgressBar::new_spinner(),
    };
    bar.set_draw_target(if own_bar && std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    bar.set_style(
        ProgressStyle::with_template(if total.is_some() {
            "{elapsed_precise} [{bar:30}] {pos}/{len} frames, {per_sec}, eta {eta}"
        } else {
            "{elapsed_precise} {spinner} {pos} frames, {per_sec}"
        })
        .expect("valid template")
        .progress_chars("=> "),
    );

    let started = Instant::now();
    // Every record streams into the output's temporary file as its frame comes out of the
    // pipeline (in frame order), renamed over `out` at the end; a failed run leaves no file.
    // With --labels (read first, so a bad file fails before the work), each label's row is
    // written once its video frame has come out of the pipeline: streamed when the labels are in
    // video-frame order, else joined at the end from the measured poses (`LabelJoin`).
    let labels = args
        .labels
        .as_deref()
        .map(crate::cmd::video::read_join_labels)
        .transpose()?;
    let mut join = labels.as_ref().map(|l| LabelJoin::new(&l.labels));
    let (mut frames, mut written) = (0usize, 0usize);
    let (mut unreadable, mut missing, mut notes) = (0usize, 0usize, 0usize);
    let label = if own_bar {
        String::new()
    } else {
        format!("{}: ", input.display())
    };
    let mut note = |bar: &ProgressBar, text: String| {
        if notes < MAX_NOTES {
            bar.suspend(|| eprintln!("{label}{text}"));
        }
        notes += 1;
    };
    gazemap_formats::write_atomic_with(out, |w| -> anyhow::Result<()> {
        let write_error = gazemap_formats::write_error(out);
        let mut writer = FramesWriter::new(w).map_err(&write_error)?;
        // The first write error stops the writing (the frames still in flight are drained).
        let mut failed: Option<std::io::Error> = None;
        let mut write = |record: &FrameRecord| {
            if failed.is_none() {
                match writer.write(record) {
                    Ok(()) => written += 1,
                    Err(e) => failed = Some(e),
                }
            }
        };
        process_in_segments(
            source,
            workers,
            segment,
            || setup.pipeline(),
            |(index, name, result)| {
                let time_s = index as f64 / fps;
                let record = match result {
                    Ok(result) => {
                        if result.estimate.is_missing() {
                            missing += 1;
                            note(
                                &bar,
                                format!(
                                    "note: frame {index} ({name}): {} headband tags found, {} needed: marked missing",
                                    result.estimate.tags_used.len(),
                                    args.min_tags
                                ),
                            );
                        }
                        frame_record(driver, phase, index, time_s, &result.estimate)
                    }
                    Err(e) => {
                        unreadable += 1;
                        missing += 1;
                        note(&bar, format!("error: {e}: frame marked missing"));
                        FrameRecord {
                            driver: driver.to_owned(),
                            phase,
                            frame: index,
                            time_s,
                            target: None,
                            pose: None,
                            tags_used: 0,
                            residual: None,
                            calibration: false,
                        }
                    }
                };
                frames += 1;
                match &mut join {
                    Some(join) => join.push(record.frame, video::measured_of(&record), |r| write(&r)),
                    None => write(&record),
                }
                bar.inc(1);
                tick(1);
            },
        )
        .context("setting up the head-pose pipeline")?;
        if let Some(join) = join.take() {
            video::warn_unjoined(join.finish(|r| write(&r)));
        }
        if let Some(e) = failed {
            return Err(write_error(e).into());
        }
        writer.finish().map_err(&write_error)?;
        Ok(())
    })
    .context("writing the head-pose CSV")?;
    bar.finish_and_clear();
    let elapsed = started.elapsed().as_secs_f64();
    if notes > MAX_NOTES {
        eprintln!("{label}… {} more notes not shown", notes - MAX_NOTES);
    }
    Ok(crate::cmd::batch::Done {
        code: if unreadable == 0 { 0 } else { BAD_INPUT },
        summary: format!(
            "{frames} frames ({} with a pose, {missing} missing, {unreadable} unreadable) in {elapsed:.1} s, {:.1} frames/s; {written} rows written",
            frames - missing,
            frames as f64 / elapsed.max(1e-9),
        ),
    })
}
