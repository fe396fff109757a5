//! Zone masses against Monte Carlo sampling of the predicted Gaussian, and the zone-set errors.

use std::path::Path;

use gazemap_attention::{AttentionError, MassWorkspace, ZoneSet};
use gazemap_formats::{MarkerSet, ZonesFile};
use gazemap_geometry::GazeAngles;
use gazemap_study::Config;
use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use gazemap_study::simulator::car::Car;
use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn markers() -> MarkerSet {
    Car::new(&Config::default().car).unwrap().markers().clone()
}

#[test]
fn default_zones_merge_the_marker_groups() {
    let z = ZoneSet::from_markers(&markers()).unwrap();
    let names: Vec<&str> = z.zones().iter().map(|z| z.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "forward_road",
            "left_mirror",
            "rear_view_mirror",
            "right_mirror",
            "left_window",
            "right_window",
            "instrument_cluster",
            "infotainment",
            "gear_lap",
            "elsewhere"
        ]
    );
    assert_eq!(z.zones()[0].markers.len(), 13);
    let prior: f64 = z.zones().iter().map(|z| z.training_prior).sum();
    assert!((prior - 1.0).abs() < 1e-12);
}

/// The study car's markers and default zones, a head position of the simulated drivers
/// (driver-camera frame, metres) and the marker directions seen from it.
fn study_zones() -> (MarkerSet, ZoneSet, Point3<f64>, Vec<Vector3<f64>>) {
    let m = markers();
    let zones = ZoneSet::from_markers(&m).unwrap();
    let head = Point3::new(0.0, 0.05, 0.75);
    let mut units = Vec::new();
    zones.marker_directions(&head, &mut units);
    (m, zones, head, units)
}

#[test]
fn zone_masses_sum_to_one_and_match_sampling() {
    let (m, zones, head, units) = study_zones();
    let mut work = MassWorkspace::default();
    let mut out = vec![0.0; zones.len()];
    // Distributions centred between two markers of different zones, as seen from the head,
    // wide enough to cover both: in the camera frame, and in the paper's Eq. 1 space (model
    // directions scaled per axis by the driver's σ of x, y, z: d_model ∝ S⁻¹ d_camera).
    let angles = |id: u32, scale: &Vector3<f64>| {
        let d = (m.get(id).unwrap().position_m - head)
            .normalize()
            .component_div(scale);
        GazeAngles::from_direction(&d).unwrap()
    };
    let mut cases = Vec::new();
    let s = Vector3::new(0.02, 0.015, 0.03);
    for (a, b) in [(14, 1), (20, 19), (16, 4)] {
        for (frame, scale) in [
            (TargetFrame::Camera, Vector3::new(1.0, 1.0, 1.0)),
            (TargetFrame::Scaled(s), s),
        ] {
            let (ga, gb) = (angles(a, &scale), angles(b, &scale));
            cases.push((
                GazeDistribution {
                    theta: 0.5 * (ga.theta + gb.theta),
                    phi: 0.5 * (ga.phi + gb.phi),
                    sd_theta: 0.5 * (ga.theta - gb.theta).abs() + 0.02,
                    sd_phi: 0.5 * (ga.phi - gb.phi).abs() + 0.02,
                },
                frame,
            ));
        }
    }
    // Narrow distributions as the gaze model predicts them (σ of 3° and 6°) on the boundary of
    // neighbouring zones: the cells classified least deep.
    for (a, b) in [(19, 7), (14, 1), (20, 13)] {
        let one = Vector3::new(1.0, 1.0, 1.0);
        let (ga, gb) = (angles(a, &one), angles(b, &one));
        // The first point from marker a toward marker b in another zone: on a boundary.
        let at = |t: f64| {
            (
                ga.theta + t * (gb.theta - ga.theta),
                ga.phi + t * (gb.phi - ga.phi),
            )
        };
        let zone =
            |(t, p): (f64, f64)| zones.classify_model_angles(t, p, &TargetFrame::Camera, &units);
        let t = (1..=1000)
            .map(|k| k as f64 / 1000.0)
            .find(|&t| zone(at(t)) != zone(at(0.0)))
            .expect("the markers are in different zones");
        let (theta, phi) = at(t);
        for sd in [3.0f64.to_radians(), 6.0f64.to_radians()] {
            cases.push((
                GazeDistribution {
                    theta,
                    phi,
                    sd_theta: sd,
                    sd_phi: sd,
                },
                TargetFrame::Camera,
            ));
        }
    }
    // The columns too (the contours' fallback; the default takes the contours).
    let mut columns = MassWorkspace::columns_only();
    let mut by_columns = vec![0.0; zones.len()];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 4_000_000;
    for (d, frame) in cases {
        let frame: TargetFrame = frame;
        zones.masses(&d, &frame, &head, &mut work, &mut out);
        zones.masses(&d, &frame, &head, &mut columns, &mut by_columns);
        let sum: f64 = out.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12, "sum {sum}");
        let nt = Normal::new(d.theta, d.sd_theta).unwrap();
        let np = Normal::new(d.phi, d.sd_phi).unwrap();
        let mut counts = vec![0usize; zones.len()];
        for _ in 0..n {
            let (t, p) = (nt.sample(&mut rng), np.sample(&mut rng));
            counts[zones.classify_model_angles(t, p, &frame, &units)] += 1;
        }
        let mut mixed = 0;
        for (z, (&q, &c)) in out.iter().zip(&counts).enumerate() {
            let mc = c as f64 / n as f64;
            // 4e6 samples: SE ≤ 2.5e-4, so 1e-3 is four standard errors at worst.
            assert!(
                (q - mc).abs() < 1e-3,
                "{:?} zone {}: quadrature {q}, sampling {mc}; all: {:?} vs {:?}",
                d,
                zones.zones()[z].name,
                out,
                counts
                    .iter()
                    .map(|&c| c as f64 / n as f64)
                    .collect::<Vec<_>>()
            );
            assert!(
                (by_columns[z] - mc).abs() < 1e-3,
                "{d:?} zone {}: columns {}, sampling {mc}",
                zones.zones()[z].name,
                by_columns[z]
            );
            if mc > 0.01 {
                mixed += 1;
            }
        }
        assert!(mixed >= 2, "the case should straddle zones: {out:?}");
    }
}

#[test]
fn masses_agree_with_the_reference_grid() {
    // Random distributions (σθ log-uniform in 1°–25°, σφ/σθ in 1/4–4 within the same range, means within 10° of a random
    // marker, so most straddle zone boundaries) and head positions, in the three frames of the
    // model's angle space: the column method against the adaptive reference grid (both match
    // sampling to 1e-3 in `zone_masses_sum_to_one_and_match_sampling`).
    let m = markers();
    let zones = ZoneSet::from_markers(&m).unwrap();
    let ids: Vec<u32> = m.iter().map(|x| x.id).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut work = MassWorkspace::default();
    let (mut fast, mut slow) = (vec![0.0; zones.len()], vec![0.0; zones.len()]);
    let mut worst = (0.0f64, String::new());
    let mut straddling = 0;
    let mut largest = Vec::new();
    for case in 0..120 {
        let head = Point3::new(
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.02..0.12),
            rng.random_range(0.6..0.9),
        );
        let frame = match case % 3 {
            0 => TargetFrame::Camera,
            1 => TargetFrame::Rotated(Rotation3::from_euler_angles(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.1..0.1),
            )),
            _ => TargetFrame::Scaled(Vector3::new(
                rng.random_range(0.01..0.04),
                rng.random_range(0.01..0.04),
                rng.random_range(0.01..0.04),
            )),
        };
        let target = m
            .get(ids[rng.random_range(0..ids.len())])
            .unwrap()
            .position_m;
        let camera = (target - head).normalize();
        let model = match &frame {
            TargetFrame::Camera => camera,
            TargetFrame::Rotated(r) => r.inverse() * camera,
            TargetFrame::Scaled(s) => camera.component_div(s),
        };
        let g = GazeAngles::from_direction(&model).unwrap();
        let sd_theta = rng.random_range(1f64.ln()..25f64.ln()).exp().to_radians();
        let sd_phi = (sd_theta * rng.random_range(0.25f64.ln()..4f64.ln()).exp())
            .clamp(1f64.to_radians(), 25f64.to_radians());
        let d = GazeDistribution {
            theta: g.theta + rng.random_range(-10f64..10.0).to_radians(),
            phi: g.phi + rng.random_range(-10f64..10.0).to_radians(),
            sd_theta,
            sd_phi,
        };
        zones.masses(&d, &frame, &head, &mut work, &mut fast);
        zones.masses_reference(&d, &frame, &head, &mut work, &mut slow);
        let sum: f64 = fast.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12, "sum {sum}");
        if slow.iter().filter(|&&p| p > 0.01).count() >= 2 {
            straddling += 1;
        }
        let diff = fast
            .iter()
            .zip(&slow)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        largest.push((diff, d, frame, head, fast.clone(), slow.clone()));
        for (z, (a, b)) in fast.iter().zip(&slow).enumerate() {
            if (a - b).abs() > worst.0 {
                worst = (
                    (a - b).abs(),
                    format!(
                        "{d:?} {frame:?} zone {}: {fast:?} vs {slow:?}",
                        zones.zones()[z].name
                    ),
                );
            }
        }
    }
    eprintln!(
        "largest difference {:.2e}; {straddling} of 120 cases straddle zones",
        worst.0
    );
    assert!(straddling >= 60, "{straddling} of 120 cases straddle zones");
    // The grid's own error reaches 2.7e-3 on wide distributions (σ of 20° and more): where
    // the two differ most, 4 million samples decide (standard error ≤ 2.5e-4, so 1e-3 is
    // four of them). On every case that differed by more than 1e-3 sampling sided with the
    // quadrature (the columns when they were the default, the contours since).
    assert!(
        worst.0 < 3e-3,
        "largest difference {}: {}",
        worst.0,
        worst.1
    );
    largest.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (case, (_, d, frame, head, fast, slow)) in largest.iter().take(3).enumerate() {
        let mut units = Vec::new();
        zones.marker_directions(head, &mut units);
        let nt = Normal::new(d.theta, d.sd_theta).unwrap();
        let np = Normal::new(d.phi, d.sd_phi).unwrap();
        let mut counts = vec![0usize; zones.len()];
        let n = 4_000_000;
        let mut sampling = ChaCha8Rng::seed_from_u64(case as u64);
        for _ in 0..n {
            let (t, p) = (nt.sample(&mut sampling), np.sample(&mut sampling));
            counts[zones.classify_model_angles(t, p, frame, &units)] += 1;
        }
        for (z, (&q, &c)) in fast.iter().zip(&counts).enumerate() {
            let mc = c as f64 / n as f64;
            assert!(
                (q - mc).abs() < 1e-3,
                "{d:?} {frame:?} zone {}: masses {q}, sampling {mc}, grid {}",
                zones.zones()[z].name,
                slow[z]
            );
        }
    }
}

fn zones_file(text: &str) -> ZonesFile {
    ZonesFile::parse(Path::new("zones.json"), text).unwrap()
}

#[test]
fn bad_zone_sets_say_what_is_wrong() {
    let m = markers();
    let head = r#"{"schema": "gazemap.zones/1", "frame": "driver_camera", "#;
    // An unknown marker.
    let f = zones_file(&format!(
        r#"{head}"zones": [{{"name": "road", "role": "forward_road", "markers": [1, 99]}}]}}"#
    ));
    let e = ZoneSet::from_file(&f, Some(&m)).unwrap_err();
    assert!(
        matches!(e, AttentionError::UnknownMarker { marker: 99, .. }),
        "{e}"
    );
    // A marker in two zones.
    let f = zones_file(&format!(
        r#"{head}"zones": [{{"name": "road", "role": "forward_road", "markers": [1, 2]}},
        {{"name": "mirror", "role": "driving_related", "markers": [2]}}]}}"#
    ));
    let e = ZoneSet::from_file(&f, Some(&m)).unwrap_err().to_string();
    assert!(
        e.contains("\"road\" and \"mirror\" overlap") && e.contains("marker 2"),
        "{e}"
    );
    // Markers left out.
    let f = zones_file(&format!(
        r#"{head}"zones": [{{"name": "road", "role": "forward_road", "markers": [1, 2]}}]}}"#
    ));
    let e = ZoneSet::from_file(&f, Some(&m)).unwrap_err().to_string();
    assert!(e.contains("marker 3") && e.contains("unassigned"), "{e}");
    // Overlapping polygons.
    let f = zones_file(&format!(
        r#"{head}"zones": [{{"name": "road", "role": "forward_road", "polygon_deg": [[-30,-10],[30,-10],[30,20],[-30,20]]}},
        {{"name": "phone", "role": "off_road", "polygon_deg": [[20,0],[40,0],[40,-30],[20,-30]]}}]}}"#
    ));
    let e = ZoneSet::from_file(&f, None).unwrap_err().to_string();
    assert!(e.contains("\"road\" and \"phone\" overlap"), "{e}");
    // Polygons that leave directions out, without "elsewhere".
    let f = zones_file(&format!(
        r#"{head}"elsewhere": false, "zones": [{{"name": "road", "role": "forward_road", "polygon_deg": [[-30,-10],[30,-10],[30,20],[-30,20]]}}]}}"#
    ));
    let e = ZoneSet::from_file(&f, None).unwrap_err().to_string();
    assert!(
        e.contains("leave directions unassigned") && e.contains("θ"),
        "{e}"
    );
    // Marker zones without the markers file.
    let f = zones_file(&format!(
        r#"{head}"zones": [{{"name": "road", "role": "forward_road", "markers": [1]}}]}}"#
    ));
    assert!(matches!(
        ZoneSet::from_file(&f, None).unwrap_err(),
        AttentionError::MarkersNeeded { .. }
    ));
}

/// Correlated angles (a calibrated model's rotated ellipse, `AngleGaussian`): the column
/// method against the reference grid, both against sampling, on Gaussians straddling zones with
/// ρ from −0.8 to 0.8 in the camera and Eq. 1 frames; ρ = 0 is the independent method exactly.
#[test]
fn correlated_masses_agree_with_the_grid_and_with_sampling() {
    use gazemap_attention::AngleGaussian;
    let (m, zones, head, units) = study_zones();
    let mut work = MassWorkspace::default();
    let (mut fast, mut slow, mut plain) = (
        vec![0.0; zones.len()],
        vec![0.0; zones.len()],
        vec![0.0; zones.len()],
    );
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let s = Vector3::new(0.02, 0.015, 0.03);
    let n = 400_000;
    for (k, (a, b)) in [(14, 1), (20, 19), (16, 4), (19, 7)]
        .into_iter()
        .enumerate()
    {
        let frame = if k % 2 == 0 {
            TargetFrame::Camera
        } else {
            TargetFrame::Scaled(s)
        };
        let angles = |id: u32| {
            let d = (m.get(id).unwrap().position_m - head).normalize();
            let d = match &frame {
                TargetFrame::Scaled(s) => d.component_div(s),
                _ => d,
            };
            GazeAngles::from_direction(&d).unwrap()
        };
        let (ga, gb) = (angles(a), angles(b));
        let dist = GazeDistribution {
            theta: 0.5 * (ga.theta + gb.theta),
            phi: 0.5 * (ga.phi + gb.phi),
            sd_theta: 0.35 * (ga.theta - gb.theta).abs() + 0.03,
            sd_phi: 0.35 * (ga.phi - gb.phi).abs() + 0.03,
        };
        zones.masses(&dist, &frame, &head, &mut work, &mut plain);
        zones.masses_of(
            &AngleGaussian::independent(dist),
            &frame,
            &head,
            &mut work,
            &mut fast,
        );
        assert_eq!(plain, fast, "ρ = 0 is the independent method");
        for rho in [-0.8, 0.5, 0.8] {
            let g = AngleGaussian { dist, rho };
            zones.masses_of(&g, &frame, &head, &mut work, &mut fast);
            zones.masses_reference_of(&g, &frame, &head, &mut work, &mut slow);
            let sum: f64 = fast.iter().sum();
            assert!((sum - 1.0).abs() < 1e-12, "sum {sum}");
            let nt = Normal::new(0.0, 1.0).unwrap();
            let mut counts = vec![0usize; zones.len()];
            let c = (1.0 - rho * rho).sqrt();
            for _ in 0..n {
                let (u, v) = (nt.sample(&mut rng), nt.sample(&mut rng));
                let t = dist.theta + dist.sd_theta * u;
                let p = dist.phi + dist.sd_phi * (rho * u + c * v);
                counts[zones.classify_model_angles(t, p, &frame, &units)] += 1;
            }
            let mut mixed = 0;
            for z in 0..zones.len() {
                let mc = counts[z] as f64 / n as f64;
                // 4e5 samples: SE ≤ 7.9e-4; 3.2e-3 is four of them.
                assert!(
                    (fast[z] - mc).abs() < 3.2e-3 && (fast[z] - slow[z]).abs() < 3e-3,
                    "ρ {rho}, {dist:?}, zone {}: columns {}, grid {}, sampling {mc}",
                    zones.zones()[z].name,
                    fast[z],
                    slow[z]
                );
                if mc > 0.01 {
                    mixed += 1;
                }
            }
            assert!(
                mixed >= 2,
                "ρ {rho}: the case should straddle zones: {fast:?}"
            );
        }
        // The correlation moves mass: ρ = ±0.8 give different masses.
        zones.masses_of(
            &AngleGaussian { dist, rho: 0.8 },
            &frame,
            &head,
            &mut work,
            &mut fast,
        );
        zones.masses_of(
            &AngleGaussian { dist, rho: -0.8 },
            &frame,
            &head,
            &mut work,
            &mut slow,
        );
        let moved = fast
            .iter()
            .zip(&slow)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            moved > 0.02,
            "{a}-{b}: the correlation changes nothing ({moved})"
        );
    }
}
