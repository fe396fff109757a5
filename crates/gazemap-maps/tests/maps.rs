//! Numeric tests of the maps crate against references: closed forms (the solid angle of a
//! pinhole image, a hand-computed road-plane hit), the camera model itself (a marker's pixel),
//! and sampling of the predicted Gaussian (the mass inside the drawn 95% contour, the mass of
//! an accumulated map). Random generators are seeded.

use std::f64::consts::PI;
use std::path::Path;

use gazemap_formats::{CameraFile, MarkerSet};
use gazemap_geometry::{
    Camera, Distortion, DriverCamera, ImageSize, Intrinsics, PinholeCamera, Transform,
};
use gazemap_maps::contour::{CONTOUR_POINTS, point_in_polygon};
use gazemap_maps::render::{self, HeatStyle, Overlay};
use gazemap_maps::scene::{CabinGeometry, camera_behind_head};
use gazemap_maps::{
    Contour, DirectionDensity, MapOptions, MapScene, SceneCamera, Surface, accumulate,
};
use gazemap_study::model::TargetFrame;
use gazemap_study::{GazeDistribution, RegionKind};
use nalgebra::{Point2, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn camera_file(name: &str) -> SceneCamera {
    let path = Path::new(ROOT).join("examples").join(name);
    let f = CameraFile::read(&path).unwrap();
    SceneCamera::new(f.name, f.camera, f.driver_camera_from_camera)
}

fn markers() -> MarkerSet {
    MarkerSet::read(&Path::new(ROOT).join("examples/markers.json")).unwrap()
}

/// The nominal head of the example car (the simulator's vehicle origin, 0.81 m in front of
/// the driver camera along its axis).
fn head() -> Point3<f64> {
    Point3::new(0.0, 0.0, 0.8112)
}

fn cabin(width: u32, height: u32, focal_px: f64) -> SceneCamera {
    let road = camera_file("road_camera.json");
    camera_behind_head(
        &head(),
        &road.direction_in_driver_camera(&Vector3::z()),
        &road.direction_in_driver_camera(&Vector3::y()),
        CabinGeometry {
            width,
            height,
            focal_px,
            ..CabinGeometry::default()
        },
    )
    .unwrap()
}

/// An Eq. 1-scaled model space (σ of the head position, metres), the paper's mapping.
fn eq1_frame() -> TargetFrame {
    TargetFrame::Scaled(Vector3::new(0.021, 0.016, 0.034))
}

/// A prediction in the Eq. 1 space whose mean points at a marker, seen from the head.
fn prediction_at(marker: &Point3<f64>, frame: TargetFrame, sd_deg: (f64, f64)) -> DirectionDensity {
    let d = marker - head();
    let s = match frame {
        TargetFrame::Scaled(s) => s,
        _ => Vector3::new(1.0, 1.0, 1.0),
    };
    let u = d.component_div(&s);
    let g = gazemap_geometry::GazeAngles::from_direction(&u).unwrap();
    // σ in model space: the scaling stretches angles; choose σ so the region is a few degrees
    // in C (checked by the contour staying in the image).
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

fn sample_directions(density: &DirectionDensity, n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let d = density.distribution();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let nt = Normal::new(d.theta, d.sd_theta).unwrap();
    let np = Normal::new(d.phi, d.sd_phi).unwrap();
    (0..n)
        .map(|_| density.camera_direction(nt.sample(&mut rng), np.sample(&mut rng)))
        .collect()
}

/// The library's road-direction default is the example road camera's optical axis (the
/// camera looks down the road), in the gaze angles of `docs/conventions.md`, to its 0.01°.
#[test]
fn default_road_direction_is_the_example_road_cameras_axis() {
    let road = camera_file("road_camera.json");
    let axis = road.direction_in_driver_camera(&Vector3::z());
    let angles = gazemap_geometry::GazeAngles::from_direction(&axis).unwrap();
    let [theta, phi] = gazemap_maps::DEFAULT_ROAD_DIRECTION_DEG;
    assert!(
        (angles.theta.to_degrees() - theta).abs() < 0.005,
        "θ {}",
        angles.theta.to_degrees()
    );
    assert!(
        (angles.phi.to_degrees() - phi).abs() < 0.005,
        "φ {}",
        angles.phi.to_degrees()
    );
}

#[test]
fn pixel_solid_angles_sum_to_the_pinhole_closed_form() {
    // A pinhole w × h at focal f subtends Ω = 4 asin(sin a sin b), tan a = w/2f, tan b = h/2f
    // (the solid angle of a rectangular pyramid).
    let camera = PinholeCamera::new(
        ImageSize {
            width: 640,
            height: 360,
        },
        Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 180.0,
        },
        Distortion::NONE,
    )
    .unwrap();
    let table = gazemap_maps::RayTable::new(&SceneCamera::new("t", camera, Transform::identity()));
    let (a, b) = ((320.0f64 / 500.0).atan(), (180.0f64 / 500.0).atan());
    let exact = 4.0 * (a.sin() * b.sin()).asin();
    let got = table.total_solid_angle();
    // Midpoint rule per pixel: relative error O((1/f)²).
    assert!((got - exact).abs() < 1e-5 * exact, "{got} vs {exact}");
    // With distortion the sum equals the solid angle of the undistorted footprint; check it
    // against a fine midpoint rule over the undistorted normalized coordinates of the image
    // corners' bounding region is not closed-form, so compare with 4× super-sampled pixels.
    let distorted = camera_file("road_camera.json");
    let t = gazemap_maps::RayTable::new(&distorted);
    let k = distorted.camera.intrinsics();
    let mut fine = 0.0;
    let sub = 4;
    for j in (0..1080).step_by(9) {
        for i in (0..1920).step_by(9) {
            // Solid angle of the pixel by its four corners' rays (two spherical triangles,
            // Van Oosterom–Strackee), super-sampled.
            let mut s = 0.0;
            for a in 0..sub {
                for b in 0..sub {
                    let u0 = i as f64 + a as f64 / sub as f64;
                    let v0 = j as f64 + b as f64 / sub as f64;
                    let h = 1.0 / sub as f64;
                    let ray = |u: f64, v: f64| {
                        distorted
                            .camera
                            .unproject(&Point2::new(u, v))
                            .unwrap()
                            .into_inner()
                    };
                    let (p, q, r, w) = (
                        ray(u0, v0),
                        ray(u0 + h, v0),
                        ray(u0 + h, v0 + h),
                        ray(u0, v0 + h),
                    );
                    s += triangle(&p, &q, &r) + triangle(&p, &r, &w);
                }
            }
            fine += s / t.solid_angle(i, j);
        }
    }
    let n = (1080usize.div_ceil(9) * 1920usize.div_ceil(9)) as f64;
    let mean_ratio = fine / n;
    assert!(
        (mean_ratio - 1.0).abs() < 1e-4,
        "distorted pixel solid angle ratio {mean_ratio} (fx {})",
        k.fx
    );
}

/// Solid angle of a spherical triangle of unit vectors (Van Oosterom & Strackee 1983).
fn triangle(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> f64 {
    let num = a.dot(&b.cross(c)).abs();
    let den = 1.0 + a.dot(b) + b.dot(c) + c.dot(a);
    2.0 * num.atan2(den)
}

/// `∬ f_C dΩ` of C on a 1200² grid of camera angles within 1.2 rad (θ) and 0.9 rad (φ) of the
/// mean direction (the mass is concentrated there).
fn integral_around_mean(density: &DirectionDensity) -> f64 {
    let mean = gazemap_geometry::GazeAngles::from_direction(&density.mean_direction()).unwrap();
    let n = 1200;
    let (half_t, half_p) = (1.2, 0.9);
    let mut total = 0.0;
    for a in 0..n {
        let phi = (mean.phi - half_p + 2.0 * half_p * (a as f64 + 0.5) / n as f64)
            .clamp(-PI / 2.0, PI / 2.0);
        for b in 0..n {
            let theta = mean.theta - half_t + 2.0 * half_t * (b as f64 + 0.5) / n as f64;
            let d = gazemap_geometry::GazeAngles::new(theta, phi)
                .to_direction()
                .into_inner();
            total += density.per_steradian(&d).0 * phi.cos();
        }
    }
    total * (2.0 * half_t / n as f64) * (2.0 * half_p / n as f64)
}

#[test]
fn the_density_integrates_to_one_over_the_sphere_in_every_model_space() {
    // ∬ f_C cos φ dθ dφ over C's sphere = the Gaussian's mass (1 up to the tail beyond
    // φ = ±π/2, negligible here), for the identity, a rotation and the Eq. 1 scaling: checks
    // the area factor J.
    let frames = [
        TargetFrame::Camera,
        TargetFrame::Rotated(nalgebra::Rotation3::from_euler_angles(0.1, -0.3, 0.05)),
        eq1_frame(),
    ];
    for frame in frames {
        let density = DirectionDensity::new(
            GazeDistribution {
                theta: 0.3,
                phi: 0.2,
                sd_theta: 0.15,
                sd_phi: 0.1,
            },
            frame,
        );
        // Integrate in C on a grid around the mean direction (the mass is concentrated).
        let total = integral_around_mean(&density);
        assert!((total - 1.0).abs() < 2e-3, "{frame:?}: ∫ f dΩ = {total}");
    }
}

/// Correlated angles (a calibrated prediction's rotated ellipse): the density still
/// integrates to 1 in every model space; the 95% region's boundary points are at score
/// `ΔᵀΣ⁻¹Δ = χ²₂(0.95)`; and correlated samples (Cholesky of Σ) fall inside the region 95% of
/// the time, 10⁵ samples (standard error 7e-4).
#[test]
fn a_correlated_density_integrates_to_one_and_its_region_holds_its_mass() {
    let cov = [0.15f64 * 0.15, 0.8 * 0.15 * 0.1, 0.1 * 0.1];
    for frame in [TargetFrame::Camera, eq1_frame()] {
        let density = DirectionDensity::with_covariance(0.3, 0.2, cov, frame).unwrap();
        let total = integral_around_mean(&density);
        assert!((total - 1.0).abs() < 2e-3, "{frame:?}: ∫ f dΩ = {total}");
    }
    let density = DirectionDensity::with_covariance(0.3, 0.2, cov, TargetFrame::Camera).unwrap();
    let region = density.region(RegionKind::Ellipse, 0.95).unwrap();
    assert!(region.shear != 0.0, "a rotated ellipse");
    let det = cov[0] * cov[2] - cov[1] * cov[1];
    let score = |t: f64, p: f64| {
        let (a, b) = (t - 0.3, p - 0.2);
        (cov[2] * a * a - 2.0 * cov[1] * a * b + cov[0] * b * b) / det
    };
    let q = -2.0 * 0.05f64.ln(); // χ²₂(0.95)
    for (t, p) in DirectionDensity::boundary_angles(&region, 64) {
        assert!(
            (score(t, p) - q).abs() < 1e-9 * q,
            "boundary score {}",
            score(t, p)
        );
        let d = gazemap_geometry::GazeAngles::new(t, p)
            .to_direction()
            .into_inner();
        assert!(
            (density.mahalanobis2(&d) - q).abs() < 1e-6,
            "whitened offsets"
        );
    }
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let z = Normal::new(0.0, 1.0).unwrap();
    let (l11, l21) = (cov[0].sqrt(), cov[1] / cov[0].sqrt());
    let l22 = (cov[2] - l21 * l21).sqrt();
    let samples = 100_000;
    let inside = (0..samples)
        .filter(|_| {
            let (a, b) = (z.sample(&mut rng), z.sample(&mut rng));
            region.contains(0.3 + l11 * a, 0.2 + l21 * a + l22 * b)
        })
        .count();
    let share = inside as f64 / samples as f64;
    assert!(
        (share - 0.95).abs() < 3e-3,
        "mass inside the rotated 95% ellipse: {share}"
    );
    assert!(
        DirectionDensity::with_covariance(0.0, 0.0, [1.0, 1.0, 1.0], TargetFrame::Camera).is_none()
    );
}

/// A calibrated prediction's density: its regions are the calibration's own (conformal
/// thresholds of the zone, rotated by its shape) at every level, and its density is the
/// calibration's `N(μ, cΣ)`: the same negative log density as the calibration scores (in model
/// space, where `TargetFrame::Camera` makes C's density the model's).
#[test]
fn a_calibrated_density_has_the_calibrations_regions_and_density() {
    use gazemap_study::conformal::{
        Calibration, CalibrationOptions, QUANTILE_STEPS, Zone, ZoneCalibration, ZoneRule,
    };
    // Scores heavier-tailed than χ²₂: q(p) = −3 ln(1 − p) (2 would be the Gaussian's).
    let quantiles: Vec<f64> = (1..QUANTILE_STEPS)
        .map(|i| -3.0 * (1.0 - i as f64 / QUANTILE_STEPS as f64).ln())
        .chain([40.0])
        .collect();
    let pooled = ZoneCalibration {
        zone: Zone::All,
        drivers: 15,
        frames: 20_000,
        shape: [1.0, 0.5, 1.0],
        quantiles,
        density_scale: 1.5,
    };
    let calibration = Calibration {
        options: CalibrationOptions {
            zones: ZoneRule::Pooled,
            ..CalibrationOptions::default()
        },
        mapping: gazemap_study::MarkerMapping::None,
        drivers: vec![],
        markers: vec![],
        zones: vec![],
        pooled,
    };
    let stats = gazemap_study::PoseStats {
        mean: [0.0; 6],
        sd: [1.0; 6],
        frames: 100,
    };
    let dist = GazeDistribution {
        theta: 0.2,
        phi: -0.1,
        sd_theta: 0.08,
        sd_phi: 0.05,
    };
    let gaze = calibration.apply(&stats, &[0.0; 6], dist);
    let density = DirectionDensity::calibrated(&gaze, true, TargetFrame::Camera);
    for level in [0.5, 0.75, 0.95] {
        assert_eq!(
            density.region(RegionKind::Ellipse, level).unwrap(),
            gaze.region(level).unwrap(),
            "level {level}"
        );
    }
    for (t, p) in [(0.2, -0.1), (0.25, -0.05), (0.1, -0.2)] {
        let d = gazemap_geometry::GazeAngles::new(t, p)
            .to_direction()
            .into_inner();
        // Per steradian of C = per (θ, φ) area element / cos φ.
        let got = -(density.per_steradian(&d).0 * f64::cos(p)).ln();
        let want = gaze.neg_log_density(t, p);
        assert!((got - want).abs() < 1e-9, "({t}, {p}): {got} vs {want}");
    }
}

#[test]
fn the_95_contour_contains_the_50_contour() {
    let scene = MapScene::new(cabin(1280, 720, 400.0), Surface::sphere(1.0).unwrap());
    let view = scene.view();
    let m = markers();
    for (id, sd) in [(7, (6.0, 4.0)), (15, (3.0, 5.0)), (20, (8.0, 8.0))] {
        for kind in [RegionKind::Ellipse, RegionKind::PerAxis] {
            let density = prediction_at(&m.get(id).unwrap().position_m, eq1_frame(), sd);
            let c50 = Contour::of_region(
                &view,
                &head(),
                &density,
                &density.region(kind, 0.5).unwrap(),
                CONTOUR_POINTS,
            );
            let c95 = Contour::of_region(
                &view,
                &head(),
                &density,
                &density.region(kind, 0.95).unwrap(),
                CONTOUR_POINTS,
            );
            assert!(
                c50.closed && c95.closed,
                "marker {id} {kind:?}: contours leave the view"
            );
            for p in &c50.polylines[0] {
                assert!(
                    c95.contains(p),
                    "marker {id} {kind:?}: 50% vertex {p} outside the 95% contour"
                );
            }
        }
    }
}

#[test]
fn the_mass_inside_the_drawn_95_contour_is_095() {
    // Sample the predicted Gaussian (model space), map every sample to its pixel (C, sphere,
    // camera with the same code paths as the picture) and count those inside the drawn
    // polygon. 10⁶ samples: standard error 2.2e-4.
    let scene = MapScene::new(cabin(1280, 720, 400.0), Surface::sphere(0.9).unwrap());
    let view = scene.view();
    let m = markers();
    for (kind, expected) in [
        (RegionKind::Ellipse, 0.95),
        (RegionKind::PerAxis, 0.95 * 0.95),
    ] {
        let density = prediction_at(&m.get(6).unwrap().position_m, eq1_frame(), (7.0, 5.0));
        let region = density.region(kind, 0.95).unwrap();
        let contour = Contour::of_region(&view, &head(), &density, &region, CONTOUR_POINTS);
        assert!(contour.closed);
        let samples = sample_directions(&density, 1_000_000, 11);
        let inside = samples
            .iter()
            .filter(|d| {
                view.pixel_of_direction(&head(), d)
                    .is_some_and(|p| point_in_polygon(&contour.polylines[0], &p))
            })
            .count();
        let share = inside as f64 / samples.len() as f64;
        assert!(
            (share - expected).abs() < 1e-3,
            "{kind:?}: {share} inside, expected {expected}"
        );
    }
}

#[test]
fn a_markers_pixel_is_where_the_camera_model_puts_it() {
    let m = markers();
    // Driver camera (distorted): markers in front of it (z > 0), on the sphere through each
    // marker. Road camera (distorted, rotated, offset): points ahead on the road side.
    let driver = camera_file("driver_camera.json");
    let road = camera_file("road_camera.json");
    let mut targets: Vec<(SceneCamera, Point3<f64>)> = m
        .iter()
        .filter(|k| k.position_m.z > 0.05)
        .map(|k| (driver.clone(), k.position_m))
        .collect();
    for (x, y, z) in [
        (0.0, 0.5, 8.0),
        (-2.0, 0.8, 15.0),
        (3.0, 0.2, 25.0),
        (1.5, 1.2, 4.0),
    ] {
        let p = road.origin() + road.direction_in_driver_camera(&Vector3::new(x, y, z));
        targets.push((road.clone(), p));
    }
    let mut checked = 0;
    let mut per_camera = std::collections::BTreeSet::new();
    for (camera, target) in targets {
        let d = (target - head()).normalize();
        let radius = (target - head()).norm();
        let scene = MapScene::new(camera.clone(), Surface::sphere(radius).unwrap());
        let view = scene.view();
        let got = view.pixel_of_direction(&head(), &d).expect("visible");
        // The camera model directly: transform into the camera, project with distortion.
        let in_camera = camera
            .driver_camera_from_camera
            .inverse_transform_point(&target);
        let want = camera.camera.project(&in_camera).unwrap();
        if !camera.camera.contains(&want) {
            continue;
        }
        checked += 1;
        per_camera.insert(camera.name.clone());
        assert!(
            (got - want).norm() < 1e-9,
            "{}: {got} vs {want}",
            camera.name
        );
        // And back: the pixel's ray meets the sphere where the gaze direction points.
        let ray = camera
            .direction_in_driver_camera(&camera.camera.unproject(&want).unwrap().into_inner());
        // (A camera outside the sphere sees two points per ray; one is the target.)
        let hits = scene
            .surface
            .hits_from_camera(&head(), &camera.origin(), &ray);
        let best = hits
            .iter()
            .flatten()
            .map(|h| (h.point - target).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(
            best < 1e-8 * radius.max(1.0),
            "{}: {hits:?} vs {target}",
            camera.name
        );
    }
    assert!(
        checked >= 5 && per_camera.len() == 2,
        "only {checked} targets in view ({per_camera:?})"
    );
}

#[test]
fn the_road_plane_hit_matches_a_hand_computation() {
    // The scene camera is C itself (level, +y down), 1.3 m above the road: the road is y = 1.3.
    // The pixel ray r = (0, 0.13, 1)/√1.0169 meets it at t = 1.3/(0.13/√1.0169), X = (0, 1.3, 10).
    let camera = PinholeCamera::new(
        ImageSize {
            width: 640,
            height: 480,
        },
        Intrinsics {
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
        },
        Distortion::NONE,
    )
    .unwrap();
    let scene = SceneCamera::new(
        "level",
        camera,
        Transform::<DriverCamera, Camera>::identity(),
    );
    let road = Surface::road(&scene, 1.3).unwrap();
    let head = Point3::new(0.4, 0.1, -0.5);
    let r = Vector3::new(0.0, 0.13, 1.0).normalize();
    let hit = road.hit_from_camera(&head, &scene.origin(), &r).unwrap();
    assert!(
        (hit.point - Point3::new(0.0, 1.3, 10.0)).norm() < 1e-12,
        "{}",
        hit.point
    );
    // From the head: X − p = (−0.4, 1.2, 10.5), |X − p|² = 111.85.
    let want_d = Vector3::new(-0.4, 1.2, 10.5) / 111.85f64.sqrt();
    assert!((hit.direction - want_d).norm() < 1e-12);
    // Ω_head/Ω_cam = (|X − o|²/|X − p|²)(|n·d|/|n·r|) = (101.69/111.85)(1.2/√111.85)/(0.13/√1.0169).
    let want_ratio = (101.69 / 111.85) * (1.2 / 111.85f64.sqrt()) / (0.13 / 1.0169f64.sqrt());
    assert!((hit.solid_angle_ratio - want_ratio).abs() < 1e-12 * want_ratio);
    // Above the horizon the ray misses the road: no point, nothing wrapped.
    assert!(
        road.hit_from_camera(
            &head,
            &scene.origin(),
            &Vector3::new(0.0, -0.1, 1.0).normalize()
        )
        .is_none()
    );
    // A gaze from the head pointing up never reaches the road.
    assert!(
        road.hit_from_head(&head, &Vector3::new(0.0, -0.2, 1.0).normalize())
            .is_none()
    );
    // Parallax: the same direction from the head lands on different road-camera pixels on
    // spheres of 5 m and 50 m, and the road plane fixes the depth.
    let d = Vector3::new(0.05, 0.1, 1.0).normalize();
    let s5 = Surface::sphere(5.0)
        .unwrap()
        .hit_from_head(&head, &d)
        .unwrap();
    let s50 = Surface::sphere(50.0)
        .unwrap()
        .hit_from_head(&head, &d)
        .unwrap();
    let p5 = scene.project(&s5).unwrap();
    let p50 = scene.project(&s50).unwrap();
    assert!((p5 - p50).norm() > 20.0, "parallax {p5} vs {p50}");
    let on_road = road.hit_from_head(&head, &d).unwrap();
    assert!((on_road.y - 1.3).abs() < 1e-12);
}

#[test]
fn a_maps_mass_is_the_share_of_the_density_in_the_image() {
    // Per-pixel probabilities summed over the image against the Monte Carlo share of samples
    // that land on the surface inside the image: a sphere (all in view) and the road plane
    // seen by the distorted road camera (part of the mass above the horizon).
    let m = markers();
    let cases = [
        (
            cabin(640, 360, 200.0),
            Surface::sphere(1.0).unwrap(),
            prediction_at(&m.get(8).unwrap().position_m, eq1_frame(), (6.0, 4.0)),
        ),
        (
            camera_file("road_camera.json"),
            Surface::road(&camera_file("road_camera.json"), 1.35).unwrap(),
            {
                let road = camera_file("road_camera.json");
                let ahead =
                    road.origin() + road.direction_in_driver_camera(&Vector3::new(0.0, 0.0, 20.0));
                prediction_at(&ahead, TargetFrame::Camera, (4.0, 3.0))
            },
        ),
    ];
    for (camera, surface, density) in cases {
        let (w, h) = camera.size();
        let scene = MapScene::new(camera, surface);
        let view = scene.view();
        let map = view.frame_map(&head(), &density, &MapOptions::default());
        let samples = sample_directions(&density, 400_000, 5);
        let landed = samples
            .iter()
            .filter(|d| {
                view.pixel_of_direction(&head(), d).is_some_and(|p| {
                    p.x >= 0.0 && p.y >= 0.0 && p.x < f64::from(w) && p.y < f64::from(h)
                })
            })
            .count() as f64
            / samples.len() as f64;
        let mass = map.mass();
        assert!(
            landed > 0.2,
            "{}: only {landed} lands in the image",
            scene.camera.name
        );
        assert!(
            (mass - landed).abs() < 3e-3,
            "{}: map mass {mass}, sampled share {landed}",
            scene.camera.name
        );
    }
}

#[test]
fn the_accumulated_mass_is_frames_times_the_share_in_the_image() {
    let m = markers();
    let scene = MapScene::new(cabin(640, 360, 200.0), Surface::sphere(1.0).unwrap());
    let view = scene.view();
    let ids = [1u32, 5, 7, 12, 15, 19, 20, 6];
    let frames: Vec<DirectionDensity> = (0..40)
        .map(|k| {
            prediction_at(
                &m.get(ids[k % ids.len()]).unwrap().position_m,
                eq1_frame(),
                (3.0 + k as f64 * 0.1, 4.0),
            )
        })
        .collect();
    let options = MapOptions::default();
    let singles: Vec<f64> = frames
        .iter()
        .map(|d| view.frame_map(&head(), d, &options).mass())
        .collect();
    let acc = accumulate(
        frames.len(),
        640,
        360,
        |k| Some(view.frame_map(&head(), &frames[k], &options)),
        &|_| {},
    );
    let total: f64 = acc.iter().sum();
    let expected: f64 = singles.iter().sum();
    assert!(
        (total - expected).abs() < 1e-9 * expected,
        "{total} vs {expected}"
    );
    // Every region is in view: each frame contributes 1 − ε up to the pixel quadrature.
    assert!(
        (total - frames.len() as f64).abs() < 2e-3 * frames.len() as f64,
        "{total}"
    );
}

#[test]
fn rendered_pngs_decode_at_the_camera_size_and_match_the_golden_image() {
    let camera = cabin(320, 180, 100.0);
    let m = markers();
    let scene = MapScene::new(camera.clone(), Surface::sphere(0.85).unwrap());
    let view = scene.view();
    let target = m.get(7).unwrap().position_m;
    let density = prediction_at(&target, eq1_frame(), (6.0, 4.0));
    let map = view.frame_map(&head(), &density, &MapOptions::default());
    let mut canvas = render::cabin_view(&camera, &m, &head()).unwrap();
    let style = HeatStyle {
        scale_max: f64::from(map.max()),
        legend_title: "P per pixel".into(),
        opacity: 0.85,
    };
    render::blend_heat(&mut canvas, &map.to_dense(), &style);
    let contours = [0.5, 0.95]
        .iter()
        .map(|&l| {
            (
                Contour::of_region(
                    &view,
                    &head(),
                    &density,
                    &density.region(RegionKind::Ellipse, l).unwrap(),
                    CONTOUR_POINTS,
                ),
                format!("{:.0}%", l * 100.0),
            )
        })
        .collect();
    let overlay = Overlay {
        contours,
        target: view.pixel_of_point(&target).map(|p| (p, "7".to_owned())),
        title: vec!["golden".into()],
        notes: vec![],
    };
    render::draw_overlay(&mut canvas, &overlay, &style).unwrap();
    let png = canvas.to_png().unwrap();
    let back = image::load_from_memory(&png).unwrap().to_rgb8();
    assert_eq!(back.dimensions(), (320, 180));
    let golden_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden_cabin_320x180.png");
    if std::env::var_os("GAZEMAP_BLESS").is_some() {
        std::fs::create_dir_all(golden_path.parent().unwrap()).unwrap();
        std::fs::write(&golden_path, &png).unwrap();
    }
    let golden = image::open(&golden_path)
        .expect("golden image (GAZEMAP_BLESS=1 writes it)")
        .to_rgb8();
    assert_eq!(golden.dimensions(), back.dimensions());
    // Within a small tolerance: font rasterization and rounding may differ by a level or two.
    let diffs: Vec<u32> = golden
        .as_raw()
        .iter()
        .zip(back.as_raw())
        .map(|(a, b)| u32::from(a.abs_diff(*b)))
        .collect();
    let mean = diffs.iter().sum::<u32>() as f64 / diffs.len() as f64;
    let big = diffs.iter().filter(|d| **d > 24).count() as f64 / diffs.len() as f64;
    assert!(
        mean < 1.0 && big < 0.005,
        "mean difference {mean}, share of large differences {big}"
    );
    // The y4m frame has the header's size.
    let frame = render::y4m_frame(&canvas);
    assert_eq!(frame.len(), 6 + 3 * 320 * 180);
}

#[test]
fn exp_f32_matches_std_exp() {
    let mut worst: f64 = 0.0;
    for k in 0..=86_000 {
        let x = -(k as f32) * 1e-3;
        let a = f64::from(gazemap_maps::map::exp_f32(x));
        let e = f64::from(x).exp();
        worst = worst.max(((a - e) / e).abs());
    }
    assert!(worst < 1e-6, "worst relative error {worst:e}");
}

#[test]
fn the_interpolated_map_matches_the_exact_one() {
    // The fast map (exact nodes every 8 px, bilinear in between) against exact evaluation at
    // every pixel, at the demo's 1280×720: pixel values within 0.2% of the peak (below the
    // colour map's 1/256 steps), a frame's mass within 5e-4 (the interpolation of the log
    // density is slightly biased; the measured differences are 1e-4 to 4e-4). Cases: a sphere seen from inside, the road plane (blocks at the horizon fall back
    // to exact), and the windshield plane (its outline).
    let m = markers();
    let road = camera_file("road_camera.json");
    let ahead = road.origin() + road.direction_in_driver_camera(&Vector3::new(1.0, 0.4, 20.0));
    let cases = [
        (
            cabin(1280, 720, 400.0),
            Surface::sphere(1.0).unwrap(),
            prediction_at(&m.get(6).unwrap().position_m, eq1_frame(), (8.0, 11.0)),
        ),
        (
            road.clone(),
            Surface::road(&road, 1.35).unwrap(),
            prediction_at(&ahead, TargetFrame::Camera, (5.0, 4.0)),
        ),
        (
            cabin(1280, 720, 400.0),
            Surface::windshield(&m, 0.12).unwrap(),
            prediction_at(&m.get(9).unwrap().position_m, eq1_frame(), (8.0, 11.0)),
        ),
    ];
    for (camera, surface, density) in cases {
        let scene = MapScene::new(camera, surface);
        let view = scene.view();
        let fast = view.frame_map(&head(), &density, &MapOptions::default());
        let exact = view.frame_map_exact(&head(), &density, &MapOptions::default());
        assert_eq!(fast.rect(), exact.rect());
        let peak = f64::from(exact.max());
        let worst = fast
            .to_dense()
            .iter()
            .zip(exact.to_dense())
            .map(|(a, b)| (f64::from(*a) - f64::from(b)).abs())
            .fold(0.0, f64::max);
        assert!(peak > 0.0);
        eprintln!(
            "{}: worst {:.2e} of the peak, mass {} vs {}",
            scene.camera.name,
            worst / peak,
            fast.mass(),
            exact.mass()
        );
        assert!(
            worst < 2e-3 * peak,
            "{}: worst difference {worst:e}, peak {peak:e}",
            scene.camera.name
        );
        assert!(
            (fast.mass() - exact.mass()).abs() < 5e-4,
            "{} vs {}",
            fast.mass(),
            exact.mass()
        );
    }
}
