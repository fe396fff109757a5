//! The contour masses of zone sets with polygons (module `zones::contour::polygons`, session
//! 13) through the public API: polygons alone against their exact masses (rectangles of the
//! camera frame's angles, independent Gaussians: products of normal probabilities pinned from
//! Python's `math.erf`), and polygons cut out of the study's marker cells (the example zones
//! file and two more polygons, one of them not convex) against the midpoint rule of the
//! Gaussian that classifies each point with `ZoneSet::classify`
//! (`ZoneSet::masses_lattice_of`), in the four kinds of frame. The rule at 900² is within
//! ≈ 3e-4 of itself at 2400² on these cases, and the contours within 1e-4 of that. Every case's masses are finite, non-negative and sum to 1, and the contour counters
//! say the contours gave them.

use std::path::Path;

use gazemap_attention::{AngleGaussian, MassWorkspace, ZoneSet};
use gazemap_formats::{MarkerSet, ZonesFile};
use gazemap_study::Config;
use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use gazemap_study::simulator::car::Car;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod support;
use support::{frame_of, gaussian_near, model_angles, random_head};

/// The masses of `g` by the default method, checked finite, non-negative and summing to 1,
/// and whether the contours gave them.
fn masses(
    zones: &ZoneSet,
    g: &AngleGaussian,
    frame: &TargetFrame,
    head: &Point3<f64>,
    work: &mut MassWorkspace,
) -> (Vec<f64>, bool) {
    let mut out = vec![0.0; zones.len()];
    let (f0, ..) = work.contour_counters();
    zones.masses_of(g, frame, head, work, &mut out);
    let (f1, ..) = work.contour_counters();
    assert!(out.iter().all(|m| m.is_finite() && *m >= 0.0), "{out:?}");
    let sum: f64 = out.iter().sum();
    assert!((sum - 1.0).abs() < 1e-12, "sum {sum}");
    (out, f1 > f0)
}

fn zones_file(text: &str) -> ZonesFile {
    ZonesFile::parse(Path::new("zones.json"), text).unwrap()
}

/// Two rectangles of the camera frame's angles (the second given clockwise) and "elsewhere":
/// with the camera frame and independent angles the masses are products of normal
/// probabilities, `(Φ(b′) − Φ(a′))(Φ(d′) − Φ(c′))`, pinned from Python's `math.erf` with
/// `Φ(x) = (1 + erf(x/√2))/2` (`[μθ, μφ, σθ, σφ]` in degrees: road, radio).
#[test]
fn rectangles_alone_take_their_exact_masses() {
    let zones = ZoneSet::from_file(
        &zones_file(
            r#"{"schema": "gazemap.zones/1", "frame": "driver_camera", "zones": [
            {"name": "road", "role": "forward_road", "polygon_deg": [[-30,-10],[30,-10],[30,20],[-30,20]]},
            {"name": "radio", "role": "off_road", "polygon_deg": [[-40,-40],[-40,-15],[-10,-15],[-10,-40]]}]}"#,
        ),
        None,
    )
    .unwrap();
    let cases: [([f64; 4], [f64; 2]); 7] = [
        (
            [0.0, 0.0, 10.0, 8.0],
            [8.857427626171391e-01, 4.821534334236351e-03],
        ),
        (
            [25.0, 5.0, 6.0, 12.0],
            [6.291239670130266e-01, 1.295843915503801e-10],
        ),
        (
            [-20.0, -20.0, 15.0, 10.0],
            [1.185042526942949e-01, 4.388733892019049e-01],
        ),
        (
            [-35.0, -30.0, 3.0, 3.0],
            [6.252879342473441e-13, 9.51800819386066e-01],
        ),
        (
            [60.0, 40.0, 10.0, 10.0],
            [3.070997138577961e-05, 2.430302341888983e-20],
        ),
        (
            [-10.0, -12.0, 4.0, 2.0],
            [1.586552084526792e-01, 3.340360063442691e-02],
        ),
        (
            [-30.0, -10.0, 5.0, 5.0],
            [2.499999995067061e-01, 1.550408001972178e-01],
        ),
    ];
    let mut work = MassWorkspace::default();
    let head = Point3::origin();
    for ([t, p, st, sp], expected) in cases {
        let g = AngleGaussian::independent(GazeDistribution {
            theta: t.to_radians(),
            phi: p.to_radians(),
            sd_theta: st.to_radians(),
            sd_phi: sp.to_radians(),
        });
        let (m, contours) = masses(&zones, &g, &TargetFrame::Camera, &head, &mut work);
        assert!(contours, "the contours gave the case {t} {p} {st} {sp}");
        for (z, want) in expected.iter().enumerate() {
            assert!(
                (m[z] - want).abs() < 2e-5,
                "case {t} {p} {st} {sp}: zone {z} {} against {want}",
                m[z]
            );
        }
        let rest = 1.0 - expected[0] - expected[1];
        assert!(
            (m[2] - rest).abs() < 4e-5,
            "elsewhere {} against {rest}",
            m[2]
        );
    }
}

/// The example zones file's marker cells and phone holder, a centre stack over several cells
/// and an L-shaped (not convex) dashboard polygon, on the study's car: random heads, the four
/// kinds of frame, Gaussians of σ 2°–13° (correlated in every other case) near a polygon's
/// vertex or centre or near a random marker. Against the midpoint lattice of 900² points.
#[test]
fn polygons_cut_out_of_cells_agree_with_the_lattice() {
    let mut text: String = include_str!("../../../examples/zones.json").to_owned();
    let extra = r#"{"name": "phone_holder", "role": "off_road", "polygon_deg": [[-38, -30], [-28, -30], [-28, -20], [-38, -20]]},
    {"name": "centre_stack", "role": "off_road", "polygon_deg": [[-20, -45], [5, -45], [5, -22], [-20, -22]]},
    {"name": "dashboard", "role": "driving_related", "polygon_deg": [[10, -30], [40, -30], [40, -8], [30, -8], [30, -20], [10, -20]]}"#;
    let at = text
        .find(r#"{"name": "phone_holder""#)
        .expect("the example has its phone holder");
    let end = at + text[at..].find('}').unwrap() + 1;
    text.replace_range(at..end, extra);
    let markers: MarkerSet = Car::new(&Config::default().car).unwrap().markers().clone();
    let zones = ZoneSet::from_file(&zones_file(&text), Some(&markers)).unwrap();
    let polygons: [&[[f64; 2]]; 3] = [
        &[
            [-38.0, -30.0],
            [-28.0, -30.0],
            [-28.0, -20.0],
            [-38.0, -20.0],
        ],
        &[[-20.0, -45.0], [5.0, -45.0], [5.0, -22.0], [-20.0, -22.0]],
        &[
            [10.0, -30.0],
            [40.0, -30.0],
            [40.0, -8.0],
            [30.0, -8.0],
            [30.0, -20.0],
            [10.0, -20.0],
        ],
    ];
    let ids: Vec<u32> = markers.iter().map(|m| m.id).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut work = MassWorkspace::default();
    let (mut worst, mut contours, cases) = (0.0f64, 0, 48);
    for case in 0..cases {
        let head = random_head(&mut rng);
        let frame = frame_of(case, &mut rng);
        // The camera direction the Gaussian is centred near.
        let near = if case % 3 == 2 {
            let id = ids[rng.random_range(0..ids.len())];
            (markers.get(id).unwrap().position_m - head).normalize()
        } else {
            let p = polygons[rng.random_range(0..polygons.len())];
            let v = if case % 3 == 0 {
                p[rng.random_range(0..p.len())]
            } else {
                let n = p.len() as f64;
                [
                    p.iter().map(|v| v[0]).sum::<f64>() / n,
                    p.iter().map(|v| v[1]).sum::<f64>() / n,
                ]
            };
            let (t, f) = (v[0].to_radians(), v[1].to_radians());
            Vector3::new(-f.cos() * t.sin(), f.sin(), -f.cos() * t.cos())
        };
        let (t, p) = model_angles(near, &frame);
        let g = gaussian_near((t, p), 5.0, case, &mut rng);
        let (m, by_contours) = masses(&zones, &g, &frame, &head, &mut work);
        contours += usize::from(by_contours);
        let mut reference = vec![0.0; zones.len()];
        zones.masses_lattice_of(&g, &frame, &head, 900, &mut reference);
        let diff = m
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        worst = worst.max(diff);
        assert!(
            diff < 1e-3,
            "case {case} ({frame:?}, {g:?}): {m:?} against {reference:?}"
        );
    }
    eprintln!("largest difference from the lattice: {worst:.2e}; contours {contours}/{cases}");
    assert!(
        contours == cases,
        "the contours gave {contours} of {cases} cases"
    );
}

/// A polygon around a model pole (here the camera's zenith, the camera frame) is handed to the
/// reference grid, whose masses still sum to 1.
#[test]
fn a_polygon_around_a_pole_takes_the_grid() {
    let zones = ZoneSet::from_file(
        &zones_file(
            r#"{"schema": "gazemap.zones/1", "frame": "driver_camera", "zones": [
            {"name": "road", "role": "forward_road", "polygon_deg": [[-30,-10],[30,-10],[30,20],[-30,20]]},
            {"name": "sky", "role": "off_road", "polygon_deg": [[-170,60],[170,60],[170,90],[-170,90]]}]}"#,
        ),
        None,
    )
    .unwrap();
    let g = AngleGaussian::independent(GazeDistribution {
        theta: 0.0,
        phi: 50f64.to_radians(),
        sd_theta: 0.2,
        sd_phi: 0.2,
    });
    let mut work = MassWorkspace::default();
    let (m, contours) = masses(
        &zones,
        &g,
        &TargetFrame::Camera,
        &Point3::origin(),
        &mut work,
    );
    assert!(!contours, "a vertex at the pole: the grid");
    assert!(m[1] > 0.05, "the sky's mass {}", m[1]);
}

/// The defect this file's first version had, kept as its case (a frame of the study, Scaled
/// Eq. 1 frame): the L-shaped polygon's edge along φ = −20° grazes a windshield cell's cut-off
/// circle, crossing it twice between two samples. With sign changes alone both crossings were
/// missed, the whole edge was taken as inside the cell (by its middle), and the road's mass
/// came out 0.048 too large (then handed to the grid by the range check). The samples' slopes
/// now find the extremum between and both crossings.
#[test]
fn an_edge_grazing_a_cut_off_circle_crosses_it_twice() {
    let mut text: String = include_str!("../../../examples/zones.json").to_owned();
    let at = text
        .find(r#"{"name": "phone_holder""#)
        .expect("the example has its phone holder");
    let end = at + text[at..].find('}').unwrap() + 1;
    text.replace_range(
        at..end,
        r#"{"name": "dashboard", "role": "driving_related", "polygon_deg": [[10, -30], [40, -30], [40, -8], [30, -8], [30, -20], [10, -20]]}"#,
    );
    let markers: MarkerSet = Car::new(&Config::default().car).unwrap().markers().clone();
    let zones = ZoneSet::from_file(&zones_file(&text), Some(&markers)).unwrap();
    let g = AngleGaussian::independent(GazeDistribution {
        theta: -0.08242829086284176,
        phi: 0.5983405386875198,
        sd_theta: 0.13281842428259463,
        sd_phi: 0.22110569047487041,
    });
    let frame = TargetFrame::Scaled(Vector3::new(
        0.031006249471041587,
        0.008625036616417468,
        0.02034458250186044,
    ));
    let head = Point3::new(
        0.025399269441273024,
        0.02790426797333652,
        0.7742389201849386,
    );
    let mut work = MassWorkspace::default();
    let (m, contours) = masses(&zones, &g, &frame, &head, &mut work);
    assert!(contours, "the contours gave the frame");
    let mut reference = vec![0.0; zones.len()];
    zones.masses_lattice_of(&g, &frame, &head, 900, &mut reference);
    for (z, (a, b)) in m.iter().zip(&reference).enumerate() {
        assert!((a - b).abs() < 1e-4, "zone {z}: {a} against {b}");
    }
}
