//! The video path's command-line glue: `gazemap simulate --video DIR|-` (render the simulated
//! study's driver-camera frames and write them with their labels), `gazemap headpose --labels`
//! (join the estimated poses back to the labels) and `gazemap demo --from-video` (the whole
//! path on a reduced study, Table I beside the simulator's headband-noise model, and the pose
//! error). The work is in `gazemap_study::video` and `gazemap-vision`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::Context;
use gazemap_formats::{
    CameraFile, FrameRecord, Headband, JoinCounts, Label, LabelsFile, MeasuredPose, Phase,
    read_labels, write_bytes_atomic, write_frames, write_labels, write_text_atomic,
};
use gazemap_geometry::PinholeCamera;
use gazemap_study::simulator::SimulatedStudy;
use gazemap_study::video::{
    PoseErrorSummary, VideoFrame, VideoOptions, VideoRenderer, estimate_from_video, pose_errors,
    video_labels,
};
use gazemap_study::{Config, EvaluationOptions, report, simulate};
use gazemap_vision::{GrayImage, HeadbandModel};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::exit::UsageError;

/// The driver camera of `examples/driver_camera.json` (1280×720, f = 920 px, barrel distortion),
/// the default camera of the video.
const DRIVER_CAMERA_JSON: &str = include_str!("../../examples/driver_camera.json");
/// The headband of `examples/headband.json` (17 tags of 25 mm, the simulator's layout).
const HEADBAND_JSON: &str = include_str!("../../examples/headband.json");

/// The camera and headband of a video: the given files, or the embedded examples.
pub(crate) fn camera_and_headband(
    camera: Option<&Path>,
    headband: Option<&Path>,
) -> anyhow::Result<(PinholeCamera, HeadbandModel)> {
    let camera = match camera {
        Some(path) => CameraFile::read(path).context("reading the video camera")?,
        None => CameraFile::parse(Path::new("examples/driver_camera.json"), DRIVER_CAMERA_JSON)?,
    };
    let headband = match headband {
        Some(path) => Headband::read(path).context("reading the video headband")?,
        None => Headband::parse(Path::new("examples/headband.json"), HEADBAND_JSON)?,
    };
    let model = HeadbandModel::from_headband(&headband).context("the video headband")?;
    Ok((camera.camera, model))
}

fn progress_bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_draw_target(if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {what}, {{per_sec}}, eta {{eta}}"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar
}

/// Where `simulate --video` writes the frames.
pub(crate) enum VideoSink<'a> {
    /// PNG files `000000.png`, `000001.png`, … in a directory.
    Directory(&'a Path),
    /// A YUV4MPEG2 stream (mono) on standard output.
    Stdout,
}

/// Renders every frame of the study and writes it, in video order; returns the labels and the
/// number of frames. Frames are rendered in parallel, written in order.
pub(crate) fn write_video(
    study: &SimulatedStudy,
    sink: VideoSink<'_>,
    camera: PinholeCamera,
    model: &HeadbandModel,
) -> anyhow::Result<Vec<Label>> {
    let options = VideoOptions::new(study.config.study.seed);
    let renderer = VideoRenderer::new(camera, model, &options)?;
    let frames = video_labels(study);
    let size = renderer.camera().image_size();
    let bar = progress_bar(frames.len() as u64, "frames rendered");
    let mut stdout = std::io::stdout().lock();
    match sink {
        VideoSink::Directory(dir) => std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the video directory {}", dir.display()))?,
        VideoSink::Stdout => {
            // The frame rate as a ratio of integers (millihertz).
            let fps_milli = (study.config.study.frame_rate_hz * 1000.0).round() as u64;
            writeln!(
                stdout,
                "YUV4MPEG2 W{} H{} F{fps_milli}:1000 Ip A1:1 Cmono",
                size.width, size.height
            )?;
        }
    }
    let chunk = 8 * rayon::current_num_threads().max(1);
    for block in frames.chunks(chunk) {
        let rendered: Vec<anyhow::Result<Vec<u8>>> = block
            .par_iter()
            .map(|frame| {
                let image = renderer.render(frame);
                match sink {
                    VideoSink::Directory(_) => png_bytes(&image),
                    VideoSink::Stdout => Ok(image.into_raw()),
                }
            })
            .collect();
        for (frame, bytes) in block.iter().zip(rendered) {
            let bytes = bytes?;
            match sink {
                VideoSink::Directory(dir) => {
                    let path = dir.join(format!("{:06}.png", frame.label.video_frame));
                    write_bytes_atomic(&path, &bytes)?;
                }
                VideoSink::Stdout => {
                    stdout.write_all(b"FRAME\n")?;
                    stdout.write_all(&bytes)?;
                }
            }
            bar.inc(1);
        }
    }
    stdout.flush()?;
    bar.finish_and_clear();
    Ok(frames.into_iter().map(|f| f.label).collect())
}

/// `gazemap simulate --video`: writes the video (`video` is a directory or `-`) and
/// `out/labels.csv`; returns the number of frames.
pub(crate) fn simulate_video(
    study: &SimulatedStudy,
    out: &Path,
    video: &Path,
    camera: Option<&Path>,
    headband: Option<&Path>,
) -> anyhow::Result<usize> {
    let (camera, model) = camera_and_headband(camera, headband)?;
    let sink = if video == Path::new("-") {
        VideoSink::Stdout
    } else {
        VideoSink::Directory(video)
    };
    let labels = write_video(study, sink, camera, &model)?;
    write_labels(&out.join("labels.csv"), &labels)?;
    Ok(labels.len())
}

fn png_bytes(image: &GrayImage) -> anyhow::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .context("encoding a PNG frame")?;
    Ok(bytes)
}

/// `gazemap headpose --labels`: the labels file, read before the video is processed; a
/// malformed record is an error (a skipped label would shift every frame after it).
pub(crate) fn read_join_labels(labels_path: &Path) -> anyhow::Result<LabelsFile> {
    let file = read_labels(labels_path).context("reading --labels")?;
    if !file.skipped.is_empty() {
        for e in file.skipped.iter().take(20) {
            eprintln!("error: {e}");
        }
        return Err(UsageError(format!(
            "{}: {} malformed label record(s); fix the labels file so no frame is shifted",
            labels_path.display(),
            file.skipped.len()
        ))
        .into());
    }
    Ok(file)
}

/// What was measured in a head-pose record (its `frame` is the video index), for the join of
/// `gazemap headpose --labels`.
pub(crate) fn measured_of(r: &FrameRecord) -> MeasuredPose {
    MeasuredPose {
        pose: r.pose,
        tags_used: r.tags_used,
        residual: r.residual,
    }
}

/// `gazemap headpose --labels`: prints what did not join.
pub(crate) fn warn_unjoined(counts: JoinCounts) {
    let JoinCounts {
        unmeasured,
        unlabelled,
    } = counts;
    if unmeasured > 0 || unlabelled > 0 {
        eprintln!(
            "warning: --labels: {unmeasured} label(s) name a frame the video does not have (written missing); {unlabelled} video frame(s) have no label (not written)"
        );
    }
}

/// The reduced study of `demo --from-video`: 4 drivers (2 male), each marker looked at once per
/// phase, at 15 frames per second — 9 724 frames at the default seed, a few minutes of rendering and
/// detection in release on 2 cores (BENCHMARKS.md).
pub(crate) const FROM_VIDEO_STUDY: &str =
    "[study]\nlooks_per_marker = 1\nframe_rate_hz = 15.0\n[drivers]\ncount = 4\nmale = 2\n";

/// The study, camera and headband of `gazemap demo --from-video` (flags of `gazemap demo`).
#[derive(Debug, Clone, clap::Args)]
pub struct FromVideoArgs {
    /// With --from-video: a study file (TOML) instead of the reduced study; keys it leaves out
    /// take the default study's values, as in `gazemap simulate --config`.
    #[arg(long, value_name = "STUDY_TOML", requires = "from_video")]
    pub video_study: Option<PathBuf>,
    /// With --from-video: the number of drivers (at least 2, for leave-one-driver-out; half of
    /// them male, rounded down), instead of the study's 4. Fewer drivers: a quicker check.
    #[arg(long, value_name = "N", requires = "from_video")]
    pub video_drivers: Option<u32>,
    /// With --from-video: the camera frame rate, Hz, instead of the study's 15 (at least one
    /// frame per fixation: 2 Hz is the lowest the default protocol allows). Every frame is
    /// rendered and detected, so the run time is proportional to it.
    #[arg(long, value_name = "HZ", requires = "from_video")]
    pub video_frame_rate_hz: Option<f64>,
    /// With --from-video: the driver camera of the video (default: examples/driver_camera.json).
    #[arg(long, value_name = "CAMERA_JSON", requires = "from_video")]
    pub video_camera: Option<PathBuf>,
    /// With --from-video: the headband of the video (default: examples/headband.json, the
    /// simulator's layout).
    #[arg(long, value_name = "HEADBAND_JSON", requires = "from_video")]
    pub video_headband: Option<PathBuf>,
}

impl FromVideoArgs {
    /// The study of the run: the reduced study (or `--video-study`), with the drivers, frame
    /// rate and seed given; checked, so a bad value is a clear error before any rendering.
    pub(crate) fn config(&self, seed: Option<u64>) -> anyhow::Result<Config> {
        let mut config = match &self.video_study {
            Some(path) => {
                let text = gazemap_formats::read_text(path).context("reading --video-study")?;
                Config::from_toml_str(&text, &path.display().to_string())
                    .with_context(|| format!("--video-study {}", path.display()))?
            }
            None => Config::from_toml_str(FROM_VIDEO_STUDY, "demo --from-video")?,
        };
        if let Some(n) = self.video_drivers {
            if n < 2 {
                return Err(UsageError(format!(
                    "--video-drivers {n}: the leave-one-driver-out evaluation needs at least 2"
                ))
                .into());
            }
            config.drivers.count = n;
            config.drivers.male = n / 2;
        }
        if let Some(hz) = self.video_frame_rate_hz {
            config.study.frame_rate_hz = hz;
        }
        if let Some(seed) = seed {
            config.study.seed = seed;
        }
        config.check().map_err(|e| {
            UsageError(format!(
                "the study of --from-video (with --video-drivers / --video-frame-rate-hz): {e}"
            ))
        })?;
        Ok(config)
    }
}

/// `gazemap demo --from-video`.
pub(crate) fn demo_from_video(
    out: &Path,
    seed: Option<u64>,
    video: &FromVideoArgs,
    options_of: impl Fn() -> anyhow::Result<EvaluationOptions>,
    evaluate_and_write: impl Fn(
        &[FrameRecord],
        &gazemap_formats::MarkerSet,
        &EvaluationOptions,
        &Path,
    ) -> anyhow::Result<(gazemap_study::Evaluation, Vec<PathBuf>)>,
) -> anyhow::Result<std::process::ExitCode> {
    let started = Instant::now();
    let config = video.config(seed)?;
    let options = options_of()?;
    let (camera, model) = camera_and_headband(
        video.video_camera.as_deref(),
        video.video_headband.as_deref(),
    )?;
    let study = simulate(&config).context("simulating the study")?;
    let frames: Vec<VideoFrame> = video_labels(&study);
    let bar = progress_bar(frames.len() as u64, "frames rendered, detected and fused");
    let done = AtomicUsize::new(0);
    let video_started = Instant::now();
    let run = estimate_from_video(
        &frames,
        &camera,
        &model,
        &VideoOptions::new(config.study.seed),
        &|n| {
            let total = done.fetch_add(n, Ordering::Relaxed) + n;
            bar.set_position(total as u64);
        },
    )
    .context("the video path")?;
    bar.finish_and_clear();
    let video_s = video_started.elapsed().as_secs_f64();

    let data = out.join("data");
    std::fs::create_dir_all(&data)
        .with_context(|| format!("cannot create the output directory {}", data.display()))?;
    let noise_records: Vec<FrameRecord> = study.frames().cloned().collect();
    let labels: Vec<Label> = frames.iter().map(|f| f.label.clone()).collect();
    let mut written = Vec::new();
    for (name, records) in [
        ("frames_video.csv", &run.records),
        ("frames_noise_model.csv", &noise_records),
    ] {
        write_frames(&data.join(name), records.iter())?;
        written.push(data.join(name));
    }
    write_labels(&data.join("labels.csv"), &labels)?;
    study.markers().write(&data.join("markers.json"))?;
    write_text_atomic(
        &data.join("study.toml"),
        &format!(
            "# The study of `gazemap demo --from-video` (all keys; the reduced study unless --video-study, --video-drivers or --video-frame-rate-hz changed it).\n\n{}",
            config.to_toml_string()
        ),
    )?;
    written.extend(["labels.csv", "markers.json", "study.toml"].map(|n| data.join(n)));

    let video_errors = pose_errors(&study, &run.records)?;
    let noise_errors = pose_errors(&study, &noise_records)?;
    let (video_eval, w) =
        evaluate_and_write(&run.records, study.markers(), &options, &out.join("video"))?;
    written.extend(w);
    let (noise_eval, w) = evaluate_and_write(
        &noise_records,
        study.markers(),
        &options,
        &out.join("noise_model"),
    )?;
    written.extend(w);

    let text = comparison_markdown(
        camera.image_size(),
        &video_eval,
        &noise_eval,
        &video_errors,
        &noise_errors,
        run.frames,
        video_s,
    );
    write_text_atomic(&out.join("from_video.md"), &text)?;
    written.push(out.join("from_video.md"));
    let mut stdout = std::io::stdout().lock();
    write!(stdout, "{text}")?;
    writeln!(
        stdout,
        "\nin {:.1} s; wrote:",
        started.elapsed().as_secs_f64()
    )?;
    for path in &written {
        writeln!(stdout, "  {}", path.display())?;
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// The report of `demo --from-video`: pose errors of both paths, then Table I of both.
fn comparison_markdown(
    size: gazemap_geometry::ImageSize,
    video: &gazemap_study::Evaluation,
    noise: &gazemap_study::Evaluation,
    video_errors: &[PoseErrorSummary],
    noise_errors: &[PoseErrorSummary],
    frames: usize,
    video_s: f64,
) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# From video to Table I\n\n{frames} frames rendered ({}×{}, the headband at the true poses), detected and fused in {video_s:.1} s ({:.1} frames/s).\n",
        size.width,
        size.height,
        frames as f64 / video_s.max(1e-9)
    );
    let _ = writeln!(
        s,
        "## Head-pose error against the truth\n\n| phase | source | frames | missing | rotation median | rotation p95 | position median | position p95 |\n| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for (source, errors) in [
        ("video path", video_errors),
        ("headband-noise model", noise_errors),
    ] {
        for e in errors {
            let _ = writeln!(
                s,
                "| {} | {source} | {} | {:.1}% | {:.2}° | {:.2}° | {:.1} mm | {:.1} mm |",
                e.phase,
                e.frames,
                100.0 * e.missing_share,
                e.rotation_deg[0],
                e.rotation_deg[1],
                e.position_mm[0],
                e.position_mm[1]
            );
        }
    }
    let _ = writeln!(
        s,
        "\n## Table I: test coverage of the confidence regions (mean over the leave-one-driver-out folds)\n\n| phase | markers | source | 50% | 75% | 95% |\n| --- | --- | --- | ---: | ---: | ---: |"
    );
    for (k, phase) in Phase::ALL.iter().enumerate() {
        let (Some(v), Some(n)) = (video.phases.get(k), noise.phases.get(k)) else {
            continue;
        };
        for (g, group) in gazemap_study::Group::ALL.iter().enumerate() {
            for (source, p) in [("video path", v), ("headband-noise model", n)] {
                let t = p.table[g][1];
                let _ = writeln!(
                    s,
                    "| {phase} | {} | {source} | {:.1}% | {:.1}% | {:.1}% |",
                    group.as_str(),
                    100.0 * t[0],
                    100.0 * t[1],
                    100.0 * t[2]
                );
            }
        }
    }
    let _ = writeln!(
        s,
        "\nThe full tables (train and test) are in video/table1.md and noise_model/table1.md.\n\n{}\n{}",
        report::table1_terminal(video),
        report::table1_terminal(noise)
    );
    s
}
