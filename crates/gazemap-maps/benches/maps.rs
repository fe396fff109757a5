//! Criterion benches of gazemap-maps at the demo's size (1280×720, the schematic cabin camera,
//! a sphere around the head, a prediction in the Eq. 1 space with the spread of the simulated
//! study's predictions, σ ≈ 8° × 11°): one frame's heat map with the 50% and 95% contours (the
//! issue's 5 ms bar, one core), the same plus blending and drawing the picture (no PNG
//! encoding), and the road camera's 1920×1080 road-plane map.
//!
//! `cargo bench -p gazemap-maps`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use gazemap_maps::contour::CONTOUR_POINTS;
use gazemap_maps::figure::{FramePicture, render_frame};
use gazemap_maps::render::Rgb;
use gazemap_maps::scene::{CabinGeometry, camera_behind_head};
use gazemap_maps::{Contour, DirectionDensity, MapOptions, MapScene, SceneCamera, Surface};
use gazemap_study::model::TargetFrame;
use gazemap_study::{GazeDistribution, RegionKind};
use nalgebra::{Point3, Vector3};

fn road() -> SceneCamera {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/road_camera.json"
    );
    let f = gazemap_formats::CameraFile::read(std::path::Path::new(path)).unwrap();
    SceneCamera::new(f.name, f.camera, f.driver_camera_from_camera)
}

fn head() -> Point3<f64> {
    Point3::new(0.0, 0.0, 0.8104)
}

fn density_towards(
    target: &Point3<f64>,
    frame: TargetFrame,
    sd_deg: (f64, f64),
) -> DirectionDensity {
    let s = match frame {
        TargetFrame::Scaled(s) => s,
        _ => Vector3::new(1.0, 1.0, 1.0),
    };
    let g =
        gazemap_geometry::GazeAngles::from_direction(&(target - head()).component_div(&s)).unwrap();
    DirectionDensity::new(
        GazeDistribution {
            theta: g.theta,
            phi: g.phi,
            sd_theta: sd_deg.0.to_radians(),
            sd_phi: sd_deg.1.to_radians(),
        },
        frame,
    )
}

fn benches(c: &mut Criterion) {
    let r = road();
    let cabin = camera_behind_head(
        &head(),
        &r.direction_in_driver_camera(&Vector3::z()),
        &r.direction_in_driver_camera(&Vector3::y()),
        CabinGeometry::default(),
    )
    .unwrap();
    let scene = MapScene::new(cabin, Surface::sphere(0.85).unwrap());
    let view = scene.view();
    // Marker 7 of examples/markers.json (windshield, middle row).
    let target = Point3::new(0.030769, 0.183663, -0.024925);
    let eq1 = TargetFrame::Scaled(Vector3::new(0.021, 0.016, 0.034));
    let density = density_towards(&target, eq1, (8.0, 11.0));
    let options = MapOptions::default();
    let regions: Vec<_> = [0.5, 0.95]
        .iter()
        .map(|&l| density.region(RegionKind::Ellipse, l).unwrap())
        .collect();
    let rect = view.tail_rect(&head(), &density, &options);
    eprintln!("tail rectangle {}×{} px", rect.width(), rect.height());
    c.bench_function("frame heat map + 50/95% contours, 1280x720 sphere", |b| {
        b.iter(|| {
            let map = view.frame_map(&head(), &density, &options);
            let contours: Vec<Contour> = regions
                .iter()
                .map(|reg| Contour::of_region(&view, &head(), &density, reg, CONTOUR_POINTS))
                .collect();
            black_box((map, contours))
        })
    });
    c.bench_function("frame heat map exact (every pixel), 1280x720 sphere", |b| {
        b.iter(|| black_box(view.frame_map_exact(&head(), &density, &options)))
    });
    let background = Rgb::filled(1280, 720, [60, 60, 60]);
    c.bench_function(
        "frame picture (map, contours, blend, legend; no PNG), 1280x720",
        |b| {
            b.iter(|| {
                let picture = FramePicture {
                    head: head(),
                    density: Some(&density),
                    region: RegionKind::Ellipse,
                    target: Some((target, "target 7".into())),
                    title: vec!["bench".into()],
                };
                black_box(render_frame(&view, &background, &picture, &options).unwrap())
            })
        },
    );
    let road_scene = MapScene::new(r.clone(), Surface::road(&r, 1.35).unwrap());
    let road_view = road_scene.view();
    let ahead = r.origin() + r.direction_in_driver_camera(&Vector3::new(1.0, 0.4, 20.0));
    let road_density = density_towards(&ahead, TargetFrame::Camera, (5.0, 4.0));
    c.bench_function("frame heat map, 1920x1080 road camera, road plane", |b| {
        b.iter(|| black_box(road_view.frame_map(&head(), &road_density, &options)))
    });
}

criterion_group! {
    name = maps;
    config = Criterion::default().sample_size(20);
    targets = benches
}
criterion_main!(maps);
