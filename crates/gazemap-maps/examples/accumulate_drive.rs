//! Times the accumulation of a 10-minute drive at 30 frames/s (18 000 frames) on a 1280×720
//! map (the schematic cabin camera, a sphere of 1 m around the head): per-frame heads and
//! predictions vary as in a drive (seeded), the maps are summed with `accumulate` on the
//! rayon pool (`RAYON_NUM_THREADS=2` for the bar).
//!
//! `RAYON_NUM_THREADS=2 cargo run --release -p gazemap-maps --example accumulate_drive`

use std::time::Instant;

use gazemap_maps::scene::{CabinGeometry, camera_behind_head};
use gazemap_maps::{DirectionDensity, MapOptions, MapScene, SceneCamera, Surface, accumulate};
use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/road_camera.json"
    );
    let f = gazemap_formats::CameraFile::read(std::path::Path::new(path)).unwrap();
    let road = SceneCamera::new(f.name, f.camera, f.driver_camera_from_camera);
    let head0 = Point3::new(0.0, 0.0, 0.8104);
    let cabin = camera_behind_head(
        &head0,
        &road.direction_in_driver_camera(&Vector3::z()),
        &road.direction_in_driver_camera(&Vector3::y()),
        CabinGeometry::default(),
    )
    .unwrap();
    let scene = MapScene::new(cabin, Surface::sphere(1.0).unwrap());
    let view = scene.view();
    let n = 18_000;
    let mut rng = ChaCha8Rng::seed_from_u64(2017);
    let eq1 = Vector3::new(0.021, 0.016, 0.034);
    // Road looking with glances: the mean wanders around the road direction in model space.
    let road_model = gazemap_geometry::GazeAngles::from_direction(
        &road
            .direction_in_driver_camera(&Vector3::z())
            .component_div(&eq1),
    )
    .unwrap();
    let frames: Vec<(Point3<f64>, DirectionDensity)> = (0..n)
        .map(|_| {
            let head = head0
                + Vector3::new(
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.02..0.02),
                    rng.random_range(-0.03..0.03),
                );
            let d = GazeDistribution {
                theta: road_model.theta + rng.random_range(-0.6..0.6),
                phi: road_model.phi + rng.random_range(-0.3..0.5),
                sd_theta: rng.random_range(6.0f64..10.0).to_radians(),
                sd_phi: rng.random_range(8.0f64..13.0).to_radians(),
            };
            (head, DirectionDensity::new(d, TargetFrame::Scaled(eq1)))
        })
        .collect();
    let options = MapOptions::default();
    let started = Instant::now();
    let acc = accumulate(
        n,
        1280,
        720,
        |k| Some(view.frame_map(&frames[k].0, &frames[k].1, &options)),
        &|_| {},
    );
    let elapsed = started.elapsed().as_secs_f64();
    let mass: f64 = acc.iter().sum();
    println!(
        "accumulated {n} frames on 1280x720 in {elapsed:.1} s with {} threads ({:.2} ms/frame/thread); mass in the image {mass:.1} ({:.1}% of the frames)",
        rayon::current_num_threads(),
        1e3 * elapsed * rayon::current_num_threads() as f64 / n as f64,
        100.0 * mass / n as f64
    );
}
