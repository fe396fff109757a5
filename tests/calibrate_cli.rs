//! End-to-end tests of `gazemap calibrate markers` and `gazemap calibrate headband` through the
//! real binary: the example data solves, every bad input of issue 9 exits 2 with a message that
//! names what to fix and writes nothing, and a rendered headband is measured.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use gazemap_calib::scene::{PhotoPlan, SceneTag, Visibility, plan_photos, tag_facing};
use gazemap_formats::{CameraFile, Headband, MarkerSet, TagMap};
use gazemap_geometry::{Camera, Head, Transform};
use gazemap_vision::{GrayImage, RenderParams, TagScene};
use rand::SeedableRng;

fn gazemap(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gazemap"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/calibration")
        .join(name)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// `calibrate markers` with the example's files, overridden where given.
fn run_markers(
    photos: &Path,
    camera: &Path,
    reference: &Path,
    tag_map: &Path,
    out: &Path,
    report: Option<&Path>,
) -> Output {
    let (photos, camera, reference, tag_map, out) =
        (s(photos), s(camera), s(reference), s(tag_map), s(out));
    let driver = s(&example("driver_camera.json"));
    let mut args = vec![
        "calibrate",
        "markers",
        "--photos",
        &photos,
        "--camera",
        &camera,
        "--reference",
        &reference,
        "--reference-camera",
        &driver,
        "--tag-map",
        &tag_map,
        "--out",
        &out,
    ];
    let report = report.map(s);
    if let Some(r) = &report {
        args.extend(["--report", r]);
    }
    gazemap(&args)
}

fn copy_photos(to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(example("photos")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, to.join(p.file_name().unwrap())).unwrap();
    }
}

fn save_png(image: &GrayImage, path: &Path) {
    image.save(path).unwrap();
}

fn portable() -> CameraFile {
    CameraFile::read(&example("portable_camera.json")).unwrap()
}

/// A photo by the portable camera of the given tags placed 0.5 m in front of it.
fn photo_of(tags: &[(u32, f64, f64)], path: &Path) {
    let camera = portable().camera;
    let scene = TagScene::<Camera>::new(
        tags.iter().map(|&(id, x, y)| {
            let pose = tag_facing(
                nalgebra::Point3::new(x, y, 0.5),
                nalgebra::Point3::origin(),
                -nalgebra::Vector3::y(),
                0.0,
            );
            (id, 0.05, Transform::from_isometry(pose))
        }),
        RenderParams::default(),
    )
    .unwrap();
    let frame = scene.render(&camera, &Transform::<Camera, Camera>::identity(), 3);
    save_png(&frame.image, path);
}

#[test]
fn the_example_is_solved_within_the_bars_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("markers.json");
    let report = dir.path().join("report");
    // A tag map that declares one marker's Table I group: it reaches the markers file.
    let mut map = TagMap::read(&example("tag_map.json")).unwrap();
    map.markers[0].table_group = Some(gazemap_formats::TableGroup::OutsideWindshield);
    let tag_map = dir.path().join("tag_map.json");
    map.write(&tag_map).unwrap();
    let o = run_markers(
        &example("photos"),
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &tag_map,
        &out,
        Some(&report),
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("calibrated 27 tags"), "{stdout}");
    assert!(stdout.contains("worst σ: marker"), "{stdout}");
    let solved = MarkerSet::read(&out).unwrap();
    for m in &map.markers {
        assert_eq!(
            solved.get(m.id).unwrap().table_group,
            m.table_group,
            "marker {}",
            m.id
        );
    }
    let truth = MarkerSet::read(&example("truth_markers.json")).unwrap();
    let mut errors: Vec<f64> = truth
        .iter()
        .map(|t| (solved.get(t.id).unwrap().position_m - t.position_m).norm())
        .collect();
    errors.sort_by(f64::total_cmp);
    let (median, max) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    assert!(
        median <= 0.003 && max <= 0.010,
        "median {median}, max {max}"
    );
    assert!(
        solved
            .iter()
            .all(|m| m.sigma_m.is_some_and(|s| s > 0.0 && s < 0.01))
    );
    // The report, both forms.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(json["schema"], "gazemap.calibration_report/1");
    assert_eq!(json["tags"].as_array().unwrap().len(), 27);
    assert!(
        json["summary"]["rms_final_px"].as_f64().unwrap()
            <= json["summary"]["rms_initial_px"].as_f64().unwrap()
    );
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(md.contains("| 118 | marker | 18 right side window"), "{md}");
    // The output is a valid markers file for `formats check`.
    let o = gazemap(&["formats", "check", &s(&out), &s(&example("tag_map.json"))]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[test]
fn a_photo_without_tags_is_skipped_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let photos = dir.path().join("photos");
    copy_photos(&photos);
    save_png(
        &GrayImage::from_pixel(1280, 960, image::Luma([90])),
        &photos.join("photo_99.png"),
    );
    let out = dir.path().join("markers.json");
    let o = run_markers(
        &photos,
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &example("tag_map.json"),
        &out,
        None,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: photo photo_99.png: no AprilTag found; skipped"),
        "{}",
        stderr(&o)
    );
    assert!(out.exists());
}

/// Runs with a failure expected: exit 2, the message contains every `expected`, no output.
fn expect_bad(o: &Output, out: &Path, expected: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for e in expected {
        assert!(err.contains(e), "missing {e:?} in: {err}");
    }
    assert!(!out.exists(), "no output on failure");
}

#[test]
fn bad_inputs_exit_2_naming_what_to_fix_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("markers.json");
    let map = TagMap::read(&example("tag_map.json")).unwrap();

    // A marker whose tag is in no photo.
    let mut extra = map.clone();
    extra.markers.push(gazemap_formats::TagMapMarker {
        id: 22,
        tag_id: 150,
        name: "glovebox".into(),
        group: gazemap_formats::MarkerGroup::Other,
        table_group: None,
    });
    let unseen = dir.path().join("unseen.json");
    extra.write(&unseen).unwrap();
    let o = run_markers(
        &example("photos"),
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &unseen,
        &out,
        None,
    );
    expect_bad(
        &o,
        &out,
        &["marker 22 \"glovebox\" (tag 150) is in none of the photos"],
    );

    // A marker seen only in a photo not connected to the reference (with tag 151, which no
    // other photo shows).
    let photos = dir.path().join("island");
    copy_photos(&photos);
    photo_of(
        &[(150, -0.08, 0.0), (151, 0.08, 0.0)],
        &photos.join("island.png"),
    );
    let o = run_markers(
        &photos,
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &unseen,
        &out,
        None,
    );
    expect_bad(
        &o,
        &out,
        &[
            "marker 22 \"glovebox\" (tag 150) is seen only in photos not connected to the reference view: island.png",
            "take a photo that shows tag 2",
            "together with tag 150",
        ],
    );

    // Two tags of one id in one photo.
    let photos = dir.path().join("twice");
    copy_photos(&photos);
    photo_of(
        &[(101, -0.08, 0.0), (101, 0.08, 0.0)],
        &photos.join("twice.png"),
    );
    let o = run_markers(
        &photos,
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &example("tag_map.json"),
        &out,
        None,
    );
    expect_bad(&o, &out, &["twice.png: tag 101 is detected twice"]);

    // A reference image without any tag.
    let blank = dir.path().join("blank.png");
    save_png(&GrayImage::from_pixel(1280, 720, image::Luma([80])), &blank);
    let o = run_markers(
        &example("photos"),
        &example("portable_camera.json"),
        &blank,
        &example("tag_map.json"),
        &out,
        None,
    );
    expect_bad(
        &o,
        &out,
        &["the reference view \"blank.png\" shows no AprilTag"],
    );

    // A camera file that does not match the photos' size.
    let o = run_markers(
        &example("photos"),
        &example("driver_camera.json"),
        &example("reference.jpg"),
        &example("tag_map.json"),
        &out,
        None,
    );
    expect_bad(
        &o,
        &out,
        &[
            "the image is 1280×960 px but the camera file",
            "describes 1280×720 px",
        ],
    );

    // A tag map naming an unknown family, and one with duplicate ids.
    let text = std::fs::read_to_string(example("tag_map.json")).unwrap();
    let family = dir.path().join("family.json");
    std::fs::write(&family, text.replace("tag36h11", "tag16h5")).unwrap();
    let o = run_markers(
        &example("photos"),
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &family,
        &out,
        None,
    );
    expect_bad(
        &o,
        &out,
        &["family.json:", "unknown tag family \"tag16h5\""],
    );
    let duplicate = dir.path().join("duplicate.json");
    std::fs::write(
        &duplicate,
        text.replacen("\"tag_id\": 102", "\"tag_id\": 101", 1),
    )
    .unwrap();
    let o = run_markers(
        &example("photos"),
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &duplicate,
        &out,
        None,
    );
    expect_bad(&o, &out, &["duplicate.json:", "duplicate tag id 101"]);
}

#[test]
fn a_rendered_headband_is_measured_from_10_photos() {
    let headband = Headband::read(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/headband.json"
    )))
    .unwrap();
    let tags: Vec<SceneTag> = headband
        .tags
        .iter()
        .map(|(&id, p)| SceneTag {
            tag_id: id,
            size_m: headband.tag_size_m,
            world_from_tag: *p.isometry(),
        })
        .collect();
    let camera = portable().camera;
    let plan = PhotoPlan {
        centre: nalgebra::Point3::new(0.0, 0.0, 0.09),
        axes: [
            nalgebra::Vector3::x(),
            nalgebra::Vector3::z(),
            -nalgebra::Vector3::y(),
        ],
        half_extents: [0.25, 0.25, 0.1],
        min_distance_m: 0.17,
        count: 10,
        candidates: 2000,
    };
    let vis = Visibility {
        max_incidence_deg: 60.0,
        ..Visibility::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    let poses = plan_photos(&camera, &tags, &[0], &plan, &vis, &mut rng);
    assert_eq!(poses.len(), 10);
    let scene = TagScene::<Head>::new(
        tags.iter().map(|t| {
            (
                t.tag_id,
                t.size_m,
                Transform::from_isometry(t.world_from_tag),
            )
        }),
        RenderParams::default(),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let photos = dir.path().join("photos");
    std::fs::create_dir_all(&photos).unwrap();
    for (k, p) in poses.iter().enumerate() {
        let frame = scene.render(
            &camera,
            &Transform::<Camera, Head>::from_isometry(*p),
            k as u64,
        );
        save_png(&frame.image, &photos.join(format!("head_{k:02}.png")));
    }
    let out = dir.path().join("headband.json");
    let o = gazemap(&[
        "calibrate",
        "headband",
        "--photos",
        &s(&photos),
        "--camera",
        &s(&example("portable_camera.json")),
        "--tag-size",
        "0.025",
        "--central-tag",
        "0",
        "--out",
        &s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let solved = Headband::read(&out).unwrap();
    // A central tag no photo shows.
    let out2 = dir.path().join("headband2.json");
    let o2 = gazemap(&[
        "calibrate",
        "headband",
        "--photos",
        &s(&photos),
        "--camera",
        &s(&example("portable_camera.json")),
        "--tag-size",
        "0.025",
        "--central-tag",
        "99",
        "--out",
        &s(&out2),
    ]);
    assert_eq!(o2.status.code(), Some(2), "{}", stderr(&o2));
    assert!(
        stderr(&o2).contains("no photo shows the central tag 99"),
        "{}",
        stderr(&o2)
    );
    assert!(!out2.exists());
    assert_eq!(solved.tags.len(), headband.tags.len());
    for (id, truth) in &headband.tags {
        let t = &solved.tags[id];
        let dp = (t.translation() - truth.translation()).norm();
        let da = t.angle_to(truth).to_degrees();
        assert!(
            dp <= 0.001 && da <= 0.3,
            "tag {id}: {:.3} mm, {da:.3}°",
            dp * 1e3
        );
    }
}

#[path = "../crates/gazemap-calib/tests/support.rs"]
#[allow(dead_code)]
mod support;

#[test]
fn a_photo_taken_with_another_camera_is_rejected_and_reported() {
    // The example scene, plus one photo rendered with a camera 7% longer in focal length and
    // 30 px off in principal point than the camera file says.
    let scene = support::cabin_scene(2026, 10);
    let c = support::portable_camera();
    let i = c.intrinsics();
    let wrong = gazemap_geometry::PinholeCamera::new(
        c.image_size(),
        gazemap_geometry::Intrinsics {
            fx: i.fx * 1.07,
            fy: i.fy * 1.07,
            cx: i.cx + 30.0,
            cy: i.cy - 20.0,
        },
        c.distortion(),
    )
    .unwrap();
    let renderer = TagScene::<gazemap_geometry::DriverCamera>::new(
        scene.cabin.tags.iter().map(|t| {
            (
                t.tag_id,
                t.size_m,
                Transform::from_isometry(t.world_from_tag),
            )
        }),
        RenderParams::default(),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let photos = dir.path().join("photos");
    copy_photos(&photos);
    let frame = renderer.render(
        &wrong,
        &Transform::<Camera, gazemap_geometry::DriverCamera>::from_isometry(scene.photo_poses[4]),
        77,
    );
    assert!(frame.visible.len() >= 6, "{:?}", frame.visible);
    save_png(&frame.image, &photos.join("photo_10.png"));
    let out = dir.path().join("markers.json");
    let report = dir.path().join("report");
    let o = run_markers(
        &photos,
        &example("portable_camera.json"),
        &example("reference.jpg"),
        &example("tag_map.json"),
        &out,
        Some(&report),
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("report.json")).unwrap())
            .unwrap();
    let rejected = json["rejected"].as_array().unwrap();
    assert!(
        rejected.iter().any(|r| r["photo"] == "photo_10.png"),
        "{rejected:?}"
    );
    assert!(
        rejected.iter().all(|r| r["photo"] == "photo_10.png"),
        "only the wrong photo: {rejected:?}"
    );
    let solved = MarkerSet::read(&out).unwrap();
    let truth = MarkerSet::read(&example("truth_markers.json")).unwrap();
    let mut errors: Vec<f64> = truth
        .iter()
        .map(|t| (solved.get(t.id).unwrap().position_m - t.position_m).norm())
        .collect();
    errors.sort_by(f64::total_cmp);
    let (median, max) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    assert!(
        median <= 0.003 && max <= 0.010,
        "median {median}, max {max}"
    );
}
