//! The contour zone masses (module `zones::contour`: Green's theorem over the marker cells'
//! boundaries, the default method of `ZoneSet::masses_of` for marker cells; issue 11) through
//! the public API: against the columns converged to 1e-9 (`ZoneSet::masses_converged_of`) on
//! the study's car in the three kinds of frame, near a model-space pole (the reflected Gaussian;
//! also against Monte Carlo sampling), with every marker its own zone, on a degenerate square
//! lattice of markers, at other cut-offs, without "elsewhere" (the columns' fallback, to
//! rounding), and on cell boundaries, at markers and for narrow distributions. Every case's
//! masses are finite, non-negative and sum to 1, and the contour counters say which method gave
//! them (the contours, one of their fallbacks, or the single-zone shortcut before either).
//!
//! Two defects these tests found, each kept as its smallest case: the columns (the contours'
//! fallback) missed up to 3.4e-3 at cut-offs of 30° and more, where a small θ piece took
//! Simpson's rule unchecked (`the_columns_keep_the_mass_at_wide_cut_offs`), and a mean whose θ is
//! exactly a marker's with the reflected Gaussian on lost up to 2.4e-2 to "elsewhere"
//! (`a_mean_exactly_pi_from_the_reflected_mean`). Both are fixed.

use gazemap_attention::{AngleGaussian, MassWorkspace, ZoneSet};
use gazemap_formats::{Marker, MarkerGroup, MarkerSet, ZoneRole, ZoneSpec, ZonesFile};
use gazemap_study::Config;
use gazemap_study::GazeDistribution;
use gazemap_study::model::TargetFrame;
use gazemap_study::simulator::car::Car;
use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

mod support;
use support::{ANISOTROPIC, frame_of, gaussian_near, model_angles, random_head};

/// Largest per-zone difference of the contours from the converged columns: the accuracy the
/// columns' pieces keep against the same reference (`the_pieces_agree_with_the_converged_columns`
/// in `zones/columns.rs`).
const TOL: f64 = 1e-3;

fn study_markers() -> MarkerSet {
    Car::new(&Config::default().car).unwrap().markers().clone()
}

/// A random Gaussian near a random marker of `markers` seen from `head`: σ 2°–13°, the mean
/// within 15° of the marker in model space, ρ up to ±0.6 in every other case.
fn random_gaussian(
    markers: &MarkerSet,
    head: &Point3<f64>,
    frame: &TargetFrame,
    case: usize,
    rng: &mut ChaCha8Rng,
) -> AngleGaussian {
    let ids: Vec<u32> = markers.iter().map(|m| m.id).collect();
    let id = ids[rng.random_range(0..ids.len())];
    let (t, p) = model_angles(
        (markers.get(id).unwrap().position_m - head).normalize(),
        frame,
    );
    gaussian_near((t, p), 15.0, case, rng)
}

/// Which method gave a case's masses, from the change of the contour counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Method {
    Contours,
    /// Handed to the columns: unsupported, wide, seam (bisection), topology.
    Fallback(usize),
    /// Neither was asked: the single-zone shortcut (a mean deep inside one zone).
    Shortcut,
}

/// Runs cases through a default workspace (contours where they apply) and checks each against
/// the converged columns, keeping the largest difference and the methods' counts.
struct Checker<'a> {
    zones: &'a ZoneSet,
    work: MassWorkspace,
    reference: MassWorkspace,
    worst: f64,
    worst_case: String,
    /// The largest difference among the cases the contours gave.
    worst_contours: f64,
    contours: usize,
    fallbacks: [usize; 4],
    shortcuts: usize,
    /// The cases beyond the tolerance (all of them are printed when the test ends).
    failures: Vec<String>,
    /// Whether a case the columns gave (a fallback) beyond the tolerance fails too; if not, it
    /// is counted and printed (the columns' own accuracy is another test's).
    strict: bool,
    /// Fallback cases beyond the tolerance, when not strict.
    fallbacks_beyond: usize,
}

impl<'a> Checker<'a> {
    fn new(zones: &'a ZoneSet) -> Self {
        Self {
            zones,
            work: MassWorkspace::default(),
            reference: MassWorkspace::default(),
            worst: 0.0,
            worst_case: String::new(),
            worst_contours: 0.0,
            contours: 0,
            fallbacks: [0; 4],
            shortcuts: 0,
            failures: Vec::new(),
            strict: true,
            fallbacks_beyond: 0,
        }
    }

    /// [`Checker::check`] of a random case of the study's car (`random_head`, `frame_of`,
    /// `random_gaussian`), within [`TOL`]: the case and its results.
    fn check_random(
        &mut self,
        markers: &MarkerSet,
        case: usize,
        rng: &mut ChaCha8Rng,
    ) -> (AngleGaussian, TargetFrame, Point3<f64>, Vec<f64>, Method) {
        let head = random_head(rng);
        let frame = frame_of(case, rng);
        let g = random_gaussian(markers, &head, &frame, case, rng);
        let (m, method, _) = self.check(&g, &frame, &head, TOL);
        (g, frame, head, m, method)
    }

    fn cases(&self) -> usize {
        self.contours + self.fallbacks.iter().sum::<usize>() + self.shortcuts
    }

    /// The masses of `g` (checked finite, non-negative, summing to 1), the method that gave
    /// them, and the converged columns' masses (checked within `tol` of them).
    fn check(
        &mut self,
        g: &AngleGaussian,
        frame: &TargetFrame,
        head: &Point3<f64>,
        tol: f64,
    ) -> (Vec<f64>, Method, Vec<f64>) {
        let n = self.zones.len();
        let (mut fast, mut slow) = (vec![0.0; n], vec![0.0; n]);
        let (f0, b0, _) = self.work.contour_counters();
        self.zones
            .masses_of(g, frame, head, &mut self.work, &mut fast);
        let (f1, b1, _) = self.work.contour_counters();
        let method = if f1 > f0 {
            self.contours += 1;
            Method::Contours
        } else if let Some(k) = (0..4).find(|&k| b1[k] > b0[k]) {
            self.fallbacks[k] += 1;
            Method::Fallback(k)
        } else {
            self.shortcuts += 1;
            Method::Shortcut
        };
        self.zones
            .masses_converged_of(g, frame, head, &mut self.reference, &mut slow);
        let what = || {
            format!(
                "{g:?} {frame:?} head {head:?} ({method:?}):\n  masses    {fast:?}\n  converged {slow:?}"
            )
        };
        assert!(
            fast.iter().all(|v| v.is_finite() && *v >= 0.0),
            "a mass not finite or negative: {}",
            what()
        );
        let sum: f64 = fast.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12, "sum {sum}: {}", what());
        let diff = fast
            .iter()
            .zip(&slow)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if method == Method::Contours {
            self.worst_contours = self.worst_contours.max(diff);
        }
        if diff > self.worst {
            self.worst = diff;
            self.worst_case = what();
        }
        if diff >= tol {
            let message = format!("difference {diff:.3e} over {tol:.0e}: {}", what());
            if self.strict || method == Method::Contours {
                self.failures.push(message);
            } else {
                eprintln!("(not a failure here: the columns gave it) {message}");
                self.fallbacks_beyond += 1;
            }
        }
        (fast, method, slow)
    }

    /// Prints the largest difference and the methods' counts; the cases beyond the tolerance.
    fn summary(&self, name: &str) -> Vec<String> {
        eprintln!(
            "{name}: {} cases, largest difference from the converged columns {:.2e} (of the \
             contours' cases {:.2e}); contours {}, fallbacks (unsupported, wide, seam, topology) {:?}, shortcut {}, \
             fallback cases beyond the tolerance (not failures here) {}\n  largest at {}",
            self.cases(),
            self.worst,
            self.worst_contours,
            self.contours,
            self.fallbacks,
            self.shortcuts,
            self.fallbacks_beyond,
            self.worst_case
        );
        self.failures
            .iter()
            .map(|f| format!("{name}: {f}"))
            .collect()
    }

    /// [`Checker::summary`], failing with every case beyond the tolerance.
    fn report(&self, name: &str) {
        let failures = self.summary(name);
        assert!(
            failures.is_empty(),
            "{} cases beyond the tolerance:\n{}",
            failures.len(),
            failures.join("\n")
        );
    }
}

#[test]
fn the_contours_agree_with_the_converged_columns_on_the_study_car() {
    // 60 random Gaussians (σ 2°–13°, ρ up to ±0.6, means within 15° of a random marker in
    // model space) at random head positions, in the camera, a rotated and two Eq. 1 frames.
    let markers = study_markers();
    let zones = ZoneSet::from_markers(&markers).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(111);
    let mut c = Checker::new(&zones);
    let mut straddling = 0;
    for case in 0..60 {
        let (_, _, _, m, _) = c.check_random(&markers, case, &mut rng);
        if m.iter().filter(|&&p| p > 0.01).count() >= 2 {
            straddling += 1;
        }
    }
    c.report("study car");
    assert!(straddling >= 30, "{straddling} of 60 cases straddle zones");
    assert!(
        c.contours >= 48,
        "the contours gave {} of 60 cases: {:?} fallbacks, {} shortcuts",
        c.contours,
        c.fallbacks,
        c.shortcuts
    );
    // The counters count every frame the contours were asked for.
    let (frames, fallbacks, evaluations) = c.work.contour_counters();
    assert_eq!(frames, c.contours);
    assert_eq!(fallbacks, c.fallbacks);
    assert!(evaluations > frames, "{evaluations} boundary points");
}

/// The zone shares of `n` samples of the plane Gaussian `g` (model angles; a sample's φ may go
/// beyond ±π/2, its direction is still `(−sin θ cos φ, sin φ, −cos θ cos φ)`, which
/// `classify_model_angles` takes), and the share of samples beyond a pole.
fn sampled(
    zones: &ZoneSet,
    g: &AngleGaussian,
    frame: &TargetFrame,
    head: &Point3<f64>,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<f64>, f64) {
    let mut units = Vec::new();
    zones.marker_directions(head, &mut units);
    let d = &g.dist;
    let c = (1.0 - g.rho * g.rho).sqrt();
    let mut counts = vec![0usize; zones.len()];
    let mut beyond = 0usize;
    for _ in 0..n {
        let u: f64 = StandardNormal.sample(rng);
        let v: f64 = StandardNormal.sample(rng);
        let theta = d.theta + d.sd_theta * u;
        let phi = d.phi + d.sd_phi * (g.rho * u + c * v);
        beyond += usize::from(phi.abs() > 0.5 * std::f64::consts::PI);
        counts[zones.classify_model_angles(theta, phi, frame, &units)] += 1;
    }
    (
        counts.iter().map(|&k| k as f64 / n as f64).collect(),
        beyond as f64 / n as f64,
    )
}

#[test]
fn near_a_model_pole_the_reflected_gaussian_keeps_the_mass() {
    // Eq. 1 frames with a small σy put the low targets (bottom windshield row, speedometer,
    // radio, gear lever: model φ of 77°–88° in the first frame) near the model pole φ = π/2,
    // and with σy = 6 mm the top row near φ = −π/2; means whose distance to the pole is 1 to
    // 4.5 σφ, so the Gaussian's mass beyond the pole (up to 16%: the directions of
    // (θ + π, π − φ)) is that of the reflected Gaussian. Against the converged columns (1e-3)
    // and sampling (1e6 samples: standard error at most 5e-4; 1.5e-3 is three of them).
    let markers = study_markers();
    let zones = ZoneSet::from_markers(&markers).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(222);
    let mut sampling = ChaCha8Rng::seed_from_u64(223);
    let mut c = Checker::new(&zones);
    let frames = [
        Vector3::new(0.3, 0.02, 0.3),
        Vector3::new(0.25, 0.03, 0.35),
        Vector3::from(ANISOTROPIC),
        Vector3::new(0.3, 0.006, 0.3),
    ];
    let (low, top) = ([10u32, 11, 12, 13, 19, 20, 21], [1u32, 2, 3, 17]);
    let mut worst_mc = (0.0f64, String::new());
    let mut most_beyond = 0.0f64;
    let cases = 12;
    for case in 0..cases {
        let head = random_head(&mut rng);
        let s = frames[case % frames.len()];
        let frame = TargetFrame::Scaled(s);
        // The last frame's cases alternate between the poles.
        let (ids, pole): (&[u32], f64) = if case % 8 == 7 {
            (&top, -1.0)
        } else {
            (&low, 1.0)
        };
        let id = ids[rng.random_range(0..ids.len())];
        let (t, _) = model_angles(
            (markers.get(id).unwrap().position_m - head).normalize(),
            &frame,
        );
        let sd_phi = rng.random_range(1.5f64..5.0).to_radians();
        let gap = rng.random_range(1.0..4.5) * sd_phi;
        let g = AngleGaussian {
            dist: GazeDistribution {
                theta: t + rng.random_range(-20f64..20.0).to_radians(),
                phi: pole * (0.5 * std::f64::consts::PI - gap),
                sd_theta: rng.random_range(3f64..15.0).to_radians(),
                sd_phi,
            },
            rho: if case % 2 == 1 {
                rng.random_range(-0.6..0.6)
            } else {
                0.0
            },
        };
        let (fast, method, slow) = c.check(&g, &frame, &head, TOL);
        let (mc, beyond) = sampled(&zones, &g, &frame, &head, 1_000_000, &mut sampling);
        most_beyond = most_beyond.max(beyond);
        let diff = fast
            .iter()
            .zip(&mc)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let what = format!(
            "{g:?} {frame:?} head {head:?} ({method:?}), {:.2} σφ from the pole \
             ({beyond:.4} of the samples beyond it):\n  masses    {fast:?}\n  \
             converged {slow:?}\n  sampling  {mc:?}",
            gap / sd_phi
        );
        if diff > worst_mc.0 {
            worst_mc = (diff, what.clone());
        }
        assert!(diff < 1.5e-3, "difference from sampling {diff:.3e}: {what}");
    }
    c.report("near a pole");
    eprintln!(
        "near a pole: largest difference from sampling {:.2e}, largest share beyond the pole \
         {most_beyond:.3}\n  at {}",
        worst_mc.0, worst_mc.1
    );
    // Some case had a tenth of its mass beyond the pole: the reflection was needed.
    assert!(most_beyond > 0.1, "at most {most_beyond} beyond the pole");
    assert!(
        c.contours >= cases / 2,
        "the contours gave {} of {cases} cases: {:?} fallbacks, {} shortcuts",
        c.contours,
        c.fallbacks,
        c.shortcuts
    );
}

/// A zone of marker cells.
fn spec(name: String, role: ZoneRole, markers: Vec<u32>) -> ZoneSpec {
    ZoneSpec {
        name,
        role,
        markers,
        polygon: Vec::new(),
        dwell_mean_s: None,
    }
}

/// The default zones of `markers` (the groups' zones, "elsewhere" left out) as a zones file's.
fn default_specs(markers: &MarkerSet) -> Vec<ZoneSpec> {
    let zones = ZoneSet::from_markers(markers).unwrap();
    zones
        .zones()
        .iter()
        .filter(|z| !z.markers.is_empty())
        .map(|z| {
            let role = match z.role {
                gazemap_attention::ZoneRoleName::ForwardRoad => ZoneRole::ForwardRoad,
                gazemap_attention::ZoneRoleName::DrivingRelated => ZoneRole::DrivingRelated,
                gazemap_attention::ZoneRoleName::OffRoad => ZoneRole::OffRoad,
            };
            spec(z.name.clone(), role, z.markers.clone())
        })
        .collect()
}

#[test]
fn every_marker_its_own_zone() {
    // One zone per marker (and "elsewhere"): every Voronoi edge is between two zones, so each
    // is integrated once for both (+ to one cell's zone, − to the other's).
    let markers = study_markers();
    let file = ZonesFile {
        cutoff_rad: None,
        elsewhere: true,
        zones: markers
            .iter()
            .map(|m| {
                let role = if m.id == 1 {
                    ZoneRole::ForwardRoad
                } else {
                    ZoneRole::OffRoad
                };
                spec(format!("marker_{}", m.id), role, vec![m.id])
            })
            .collect(),
    };
    let zones = ZoneSet::from_file(&file, Some(&markers)).unwrap();
    assert_eq!(zones.len(), markers.len() + 1);
    let mut rng = ChaCha8Rng::seed_from_u64(333);
    let mut c = Checker::new(&zones);
    let mut most_zones = 0;
    for case in 0..40 {
        let (_, _, _, m, _) = c.check_random(&markers, case, &mut rng);
        most_zones = most_zones.max(m.iter().filter(|&&p| p > 0.01).count());
    }
    c.report("every marker its own zone");
    assert!(most_zones >= 4, "at most {most_zones} zones above 1%");
    assert!(
        c.contours >= 32,
        "the contours gave {} of 40 cases: {:?} fallbacks, {} shortcuts",
        c.contours,
        c.fallbacks,
        c.shortcuts
    );
}

#[test]
fn a_square_lattice_of_markers() {
    // The degenerate car of `a_replayed_chain_gives_the_walks_masses` (zones/columns.rs): a
    // 5 × 5 lattice of markers 0.2 m apart on the plane z = 1, of alternating groups, seen from
    // the origin (four markers on one circle at every lattice square's centre: Voronoi vertices
    // of degree four, with two to four zones there), straight ahead, where model θ is ±π (the
    // seam of atan2). Means on the lattice's vertices, square centres and edge midpoints, and
    // near random markers.
    let groups = [
        MarkerGroup::Windshield,
        MarkerGroup::Mirror,
        MarkerGroup::Radio,
    ];
    let lattice = MarkerSet::new((0..25).map(|k| {
        let (r, col) = (k / 5, k % 5);
        Marker {
            id: k as u32 + 1,
            name: format!("m{}", k + 1),
            group: groups[(r + col) % 3],
            position_m: Point3::new(-0.4 + 0.2 * col as f64, -0.4 + 0.2 * r as f64, 1.0),
            sigma_m: None,
            table_group: None,
        }
    }))
    .unwrap();
    let zones = ZoneSet::from_markers(&lattice).unwrap();
    let head = Point3::origin();
    let mut rng = ChaCha8Rng::seed_from_u64(444);
    let mut c = Checker::new(&zones);
    let cases = 48;
    for case in 0..cases {
        let frame = match case % 3 {
            0 => TargetFrame::Camera,
            1 => TargetFrame::Rotated(Rotation3::from_euler_angles(0.05, -0.1, 0.02)),
            _ => TargetFrame::Scaled(Vector3::new(0.45, 0.2, 0.25)),
        };
        let g = if case % 2 == 0 {
            // A lattice point of spacing 0.1 m (in the camera frame).
            let x = -0.4 + 0.1 * rng.random_range(0..9) as f64;
            let y = -0.4 + 0.1 * rng.random_range(0..9) as f64;
            let (theta, phi) = model_angles(Vector3::new(x, y, 1.0).normalize(), &frame);
            let sd = rng.random_range(2f64..12.0).to_radians();
            AngleGaussian {
                dist: GazeDistribution {
                    theta,
                    phi,
                    sd_theta: sd,
                    sd_phi: sd * rng.random_range(0.5..2.0),
                },
                rho: if case % 4 == 2 {
                    rng.random_range(-0.6..0.6)
                } else {
                    0.0
                },
            }
        } else {
            random_gaussian(&lattice, &head, &frame, case, &mut rng)
        };
        c.check(&g, &frame, &head, TOL);
    }
    c.report("square lattice");
    assert!(
        c.contours >= cases / 2,
        "the contours gave {} of {cases} cases: {:?} fallbacks, {} shortcuts",
        c.contours,
        c.fallbacks,
        c.shortcuts
    );
}

/// 24 random cases (as on the study car) for each of the cut-offs 10°, 30° and 45° of the
/// study car's default zones (one random stream through the three), each cut-off's checker.
fn cut_off_cases(strict: bool) -> Vec<(f64, usize, usize)> {
    let markers = study_markers();
    let mut rng = ChaCha8Rng::seed_from_u64(555);
    let (mut counts, mut failures) = (Vec::new(), Vec::new());
    for cutoff_deg in [10.0f64, 30.0, 45.0] {
        let file = ZonesFile {
            cutoff_rad: Some(cutoff_deg.to_radians()),
            elsewhere: true,
            zones: default_specs(&markers),
        };
        let zones = ZoneSet::from_file(&file, Some(&markers)).unwrap();
        assert_eq!(zones.cutoff_rad(), cutoff_deg.to_radians());
        let mut c = Checker::new(&zones);
        c.strict = strict;
        let cases = 24;
        for case in 0..cases {
            c.check_random(&markers, case, &mut rng);
        }
        failures.extend(c.summary(&format!("cut-off {cutoff_deg}°")));
        counts.push((cutoff_deg, c.contours, cases));
    }
    assert!(
        failures.is_empty(),
        "{} cases beyond the tolerance:\n{}",
        failures.len(),
        failures.join("\n")
    );
    counts
}

#[test]
fn the_contours_agree_at_other_cut_offs() {
    // The default zones of the study's car with cut-offs of 10° (cells that do not touch:
    // "elsewhere" between them), 30° and 45° (caps far out; cells reaching near the model
    // pole in the Eq. 1 frames, some holding it): every case the contours gave is within 1e-3 of the converged
    // columns. The cases handed to the columns are checked too in `other_cut_offs`.
    let counts = cut_off_cases(false);
    // The contours give nearly all cases at every cut-off: at 30° and 45° the gear lever's cell
    // holds the model pole in the Eq. 1 frames, and is closed through the pole's line (before
    // session 12 most of those cases fell back to the columns).
    for &(cutoff, contours, cases) in &counts {
        assert!(
            contours * 5 >= cases * 4,
            "{cutoff}°: the contours gave {contours} of {cases}"
        );
    }
}

#[test]
fn other_cut_offs() {
    // As `the_contours_agree_at_other_cut_offs`, every case within 1e-3 of the converged
    // columns, whichever method gave it.
    cut_off_cases(true);
}

/// The smallest failing cases found, fixed since: a Gaussian of the study's car whose masses
/// by the columns' pieces (the contours' fallback) missed 3.4e-3 in an Eq. 1 frame once the
/// cut-off is 30° or more (also without "elsewhere", cut-off 180°), and in rotated frames a
/// case that missed 1.3e-3 at 45° and one that missed 1.2e-3 without "elsewhere"; the
/// converged columns agree with sampling. The columns gave the left mirror about half its mass
/// (0.0039 against 0.0073): the θ quadrature's small tail piece took Simpson's rule on its
/// ends and middle unchecked, while the mirror filled its columns up to just before the piece's
/// end (a kink) and none at it.
#[test]
fn the_columns_keep_the_mass_at_wide_cut_offs() {
    let markers = study_markers();
    let scaled = (
        AngleGaussian {
            dist: GazeDistribution {
                theta: -0.2756498100610633,
                phi: 0.47892651381511653,
                sd_theta: 0.20718884367028087,
                sd_phi: 0.13450403226184596,
            },
            rho: 0.0,
        },
        TargetFrame::Scaled(Vector3::new(0.45, 0.2, 0.25)),
        Point3::new(
            -0.002706383430822565,
            0.00012419473094165136,
            0.7776070511395498,
        ),
    );
    // nalgebra prints a matrix by columns: these are R's columns.
    let rotated = (
        AngleGaussian {
            dist: GazeDistribution {
                theta: 0.08650329383272083,
                phi: 0.006058246570163944,
                sd_theta: 0.17872489093958116,
                sd_phi: 0.1253380696659257,
            },
            rho: -0.3122097446868342,
        },
        TargetFrame::Rotated(Rotation3::from_matrix_unchecked(
            nalgebra::Matrix3::from_columns(&[
                Vector3::new(0.9554730249155536, 0.06276375134551279, -0.2883262217970479),
                Vector3::new(
                    -0.029259973988058997,
                    0.9924537942521373,
                    0.11907695073671665,
                ),
                Vector3::new(
                    0.29362416893188464,
                    -0.10533839656827405,
                    0.9500992946147708,
                ),
            ]),
        )),
        Point3::new(-0.04189603935973088, 0.0750739347079079, 0.7906534431084788),
    );
    let rotated_45 = (
        AngleGaussian {
            dist: GazeDistribution {
                theta: 0.20479348231195652,
                phi: 0.2897536679863092,
                sd_theta: 0.20999358972964124,
                sd_phi: 0.053325266523602505,
            },
            rho: -0.39797788398464345,
        },
        TargetFrame::Rotated(Rotation3::from_matrix_unchecked(
            nalgebra::Matrix3::from_columns(&[
                Vector3::new(
                    0.9808151636659863,
                    -0.04665565084711401,
                    -0.18927457559560595,
                ),
                Vector3::new(
                    0.023232063305911276,
                    0.9919932464497263,
                    -0.12413569282314685,
                ),
                Vector3::new(0.19355073225750064, 0.11735693095068878, 0.9740459254061999),
            ]),
        )),
        Point3::new(
            0.048884604231772655,
            0.03889504774344166,
            0.6654987158200963,
        ),
    );
    let mut sampling = ChaCha8Rng::seed_from_u64(777);
    let mut failures = Vec::new();
    for (cutoff_deg, elsewhere, (g, frame, head)) in [
        (30.0f64, true, scaled),
        (45.0, true, scaled),
        (45.0, true, rotated_45),
        (180.0, false, scaled),
        (180.0, false, rotated),
    ] {
        let file = ZonesFile {
            cutoff_rad: Some(cutoff_deg.to_radians()),
            elsewhere,
            zones: default_specs(&markers),
        };
        let zones = ZoneSet::from_file(&file, Some(&markers)).unwrap();
        let n = zones.len();
        let (mut fast, mut slow) = (vec![0.0; n], vec![0.0; n]);
        zones.masses_of(
            &g,
            &frame,
            &head,
            &mut MassWorkspace::columns_only(),
            &mut fast,
        );
        zones.masses_converged_of(&g, &frame, &head, &mut MassWorkspace::default(), &mut slow);
        let (mc, _) = sampled(&zones, &g, &frame, &head, 1_000_000, &mut sampling);
        let diff = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max)
        };
        let what = format!(
            "cut-off {cutoff_deg}°, elsewhere {elsewhere}, {g:?} {frame:?} head {head:?}:\n  \
             columns   {fast:?}\n  converged {slow:?}\n  sampling  {mc:?}"
        );
        // The reference is right: sampling (1e6: standard error at most 5e-4) agrees with it.
        assert!(diff(&slow, &mc) < 1.5e-3, "{what}");
        if diff(&fast, &slow) >= TOL {
            failures.push(format!(
                "columns − converged {:.2e}: {what}",
                diff(&fast, &slow)
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn without_elsewhere_the_columns_give_the_masses() {
    // Without "elsewhere" every direction must be in a marker's cell: a zones file needs the
    // cut-off at 180° (with the default 20° `from_file` refuses it). The contours do not apply
    // (the "unsupported" fallback): the masses are the columns' own, to rounding.
    let markers = study_markers();
    let refused = ZonesFile {
        cutoff_rad: None,
        elsewhere: false,
        zones: default_specs(&markers),
    };
    assert!(ZoneSet::from_file(&refused, Some(&markers)).is_err());
    let file = ZonesFile {
        cutoff_rad: Some(std::f64::consts::PI),
        ..refused
    };
    let zones = ZoneSet::from_file(&file, Some(&markers)).unwrap();
    assert_eq!(zones.elsewhere(), None);
    let mut rng = ChaCha8Rng::seed_from_u64(666);
    // Every case is the columns': their differences from the converged columns are printed, not
    // failures here (one of them, once 1.2e-3, is kept in `the_columns_keep_the_mass_at_wide_cut_offs`).
    let mut c = Checker::new(&zones);
    c.strict = false;
    let mut columns = MassWorkspace::columns_only();
    let mut plain = vec![0.0; zones.len()];
    let cases = 16;
    for case in 0..cases {
        let (g, frame, head, m, method) = c.check_random(&markers, case, &mut rng);
        zones.masses_of(&g, &frame, &head, &mut columns, &mut plain);
        for (a, b) in m.iter().zip(&plain) {
            assert!(
                (a - b).abs() < 1e-12,
                "{g:?} {frame:?} head {head:?} ({method:?}):\n  default      {m:?}\n  columns only {plain:?}"
            );
        }
        assert_ne!(method, Method::Contours);
    }
    c.report("without elsewhere");
    assert_eq!(c.contours, 0);
    assert!(
        c.fallbacks[0] >= cases / 2 && c.fallbacks[0] + c.shortcuts == cases,
        "{:?} fallbacks, {} shortcuts",
        c.fallbacks,
        c.shortcuts
    );
    // The columns-only workspace never asks the contours.
    assert_eq!(columns.contour_counters().0, 0);
    assert_eq!(columns.contour_counters().1, [0; 4]);
}

/// Means exactly on the boundary of two zones' cells (found by bisection between the two
/// markers' model angles), exactly on the cut-off circle (between an outer marker's cell and
/// "elsewhere"), exactly at a Voronoi vertex of three zones and exactly at a marker, with very
/// narrow (σ = 0.5°), narrow and elongated, and moderate Gaussians, in the four kinds of frame,
/// each within 1e-3 of the converged columns. A narrow Gaussian on a boundary or the cut-off
/// circle splits about evenly; at a vertex of three zones it has mass in all three. `gear`:
/// only the means whose θ is the gear lever's (at it, and on its cut-off circle straight
/// below it, toward the camera's floor and the model pole), or all the others.
fn edge_cases(gear: bool) {
    let markers = study_markers();
    let zones = ZoneSet::from_markers(&markers).unwrap();
    let head = Point3::new(0.0, 0.05, 0.75);
    let mut units = Vec::new();
    zones.marker_directions(&head, &mut units);
    let ids: Vec<u32> = markers.iter().map(|m| m.id).collect();
    let unit = |id: u32| units[ids.iter().position(|&i| i == id).unwrap()];
    let zone_of = |id: u32| zones.zone_of_marker(id).unwrap();
    // Voronoi vertices of three zones within the cut-off: the spherical circumcentres of
    // three markers of different zones nearer to them than to any other marker.
    let mut vertices = Vec::new();
    for (a, &i) in ids.iter().enumerate() {
        for (b, &j) in ids.iter().enumerate().skip(a + 1) {
            for &k in &ids[b + 1..] {
                let (zi, zj, zk) = (zone_of(i), zone_of(j), zone_of(k));
                if zi == zj || zj == zk || zi == zk {
                    continue;
                }
                let (u, v, w) = (unit(i), unit(j), unit(k));
                let mut n = (v - u).cross(&(w - u)).normalize();
                if n.dot(&u) < 0.0 {
                    n = -n;
                }
                let r = n.dot(&u);
                let nearest = units.iter().map(|x| n.dot(x)).fold(-1.0, f64::max);
                if r >= nearest - 1e-12 && r > zones.cutoff_rad().cos() {
                    vertices.push(n);
                }
            }
        }
    }
    assert!(
        vertices.len() >= 2,
        "{} Voronoi vertices of three zones",
        vertices.len()
    );
    vertices.truncate(3);
    let mut rng = ChaCha8Rng::seed_from_u64(888);
    let mut c = Checker::new(&zones);
    let (mut splits, mut triples) = (0, 0);
    let narrow = 0.5f64.to_radians();
    let gaussian =
        |(theta, phi): (f64, f64), (sd_theta, sd_phi, rho): (f64, f64, f64)| AngleGaussian {
            dist: GazeDistribution {
                theta,
                phi,
                sd_theta,
                sd_phi,
            },
            rho,
        };
    let widths = [
        (narrow, narrow, 0.0),
        (narrow, 4f64.to_radians(), -0.6),
        (3f64.to_radians(), 3f64.to_radians(), 0.5),
    ];
    for case in 0..4 {
        let frame = frame_of(case, &mut rng);
        let at = |id: u32| model_angles(unit(id), &frame);
        let zone = |(t, p): (f64, f64)| zones.classify_model_angles(t, p, &frame, &units);
        // The point of the segment from `a` to `b` (model angles) where the zone changes.
        let boundary = |a: (f64, f64), b: (f64, f64)| {
            let on = |s: f64| (a.0 + s * (b.0 - a.0), a.1 + s * (b.1 - a.1));
            assert_ne!(zone(on(0.0)), zone(on(1.0)), "{a:?} and {b:?} in one zone");
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if zone(on(mid)) == zone(on(0.0)) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            (on(lo), zone(on(0.0)), zone(on(1.0)))
        };
        let mut points = Vec::new();
        // Cells of two zones: road–left mirror, road–speedometer, radio–gear lever,
        // road–right mirror, road–rear-view mirror, speedometer–radio.
        let pairs: &[(u32, u32)] = if gear {
            &[]
        } else {
            &[(1, 14), (7, 19), (20, 21), (4, 16), (3, 15), (19, 20)]
        };
        for &(a, b) in pairs {
            points.push(boundary(at(a), at(b)));
        }
        // The cut-off circle: outward from the side windows (along θ) and the gear lever
        // (along φ, toward the camera's floor).
        let outward: &[(u32, f64, f64)] = if gear {
            &[(21, 0.0, 40.0)]
        } else {
            &[(17, -40.0, 0.0), (18, 40.0, 0.0)]
        };
        for &(id, dt, dp) in outward {
            let (t, p) = at(id);
            let out = (t + dt.to_radians(), (p + dp.to_radians()).min(1.55));
            let (mean, inside, outside) = boundary((t, p), out);
            assert_eq!(Some(outside), zones.elsewhere(), "marker {id}");
            points.push((mean, inside, outside));
        }
        for (mean, first, second) in points {
            for w in widths {
                let g = gaussian(mean, w);
                let (m, _, _) = c.check(&g, &frame, &head, TOL);
                if w.0 == narrow && w.1 == narrow {
                    assert!(
                        m[first] > 0.3 && m[second] > 0.3,
                        "{g:?} {frame:?}: not split between zones {first} and {second}: {m:?}"
                    );
                    splits += 1;
                }
            }
        }
        for v in vertices.iter().filter(|_| !gear) {
            for w in widths {
                let g = gaussian(model_angles(*v, &frame), w);
                let (m, _, _) = c.check(&g, &frame, &head, TOL);
                if w.0 == narrow && w.1 == narrow {
                    assert!(
                        m.iter().filter(|&&p| p > 0.05).count() >= 3,
                        "{g:?} {frame:?}: a vertex of three zones: {m:?}"
                    );
                    triples += 1;
                }
            }
        }
        let at_markers: &[u32] = if gear { &[21] } else { &[1, 7, 15] };
        for &id in at_markers {
            for w in [
                widths[0],
                widths[2],
                (6f64.to_radians(), 6f64.to_radians(), 0.0),
            ] {
                c.check(&gaussian(at(id), w), &frame, &head, TOL);
            }
        }
    }
    c.report(if gear {
        "the gear lever's θ"
    } else {
        "boundaries, markers, narrow"
    });
    if gear {
        assert_eq!((splits, triples), (4, 0));
    } else {
        assert_eq!((splits, triples), (32, 4 * vertices.len()));
    }
    let asked = c.cases() - c.shortcuts;
    assert!(
        c.contours * 5 >= asked * 4,
        "the contours gave {} of the {asked} cases not taken by the shortcut: {:?} fallbacks",
        c.contours,
        c.fallbacks
    );
}

#[test]
fn boundaries_markers_and_narrow_distributions() {
    // All of `edge_cases` but the means whose θ is exactly the gear lever's (the next test).
    edge_cases(false);
}

#[test]
fn boundaries_markers_and_narrow_distributions_at_the_gear_lever() {
    edge_cases(true);
}

#[test]
fn a_mean_exactly_pi_from_the_reflected_mean() {
    // The case that found a defect, fixed since: the camera frame, the default zones, the mean
    // exactly at the gear lever's model angles, σ = 6° (its distance to the pole is 4.48 σφ,
    // so the reflected Gaussian, mean (μθ + π, π − μφ), is integrated too), ρ = 0. The
    // reflected mean is exactly π from the gear cell's centre in θ; re-wrapping it per cell
    // picked the other copy than the branch key the cells' sharing of edges was decided with,
    // and the gear cell lost 2.4e-2 to "elsewhere" (the converged columns give 0.99835,
    // sampling 0.9982). Each cell now takes the means of its branch key.
    let markers = study_markers();
    let zones = ZoneSet::from_markers(&markers).unwrap();
    let head = Point3::new(0.0, 0.05, 0.75);
    let frame = TargetFrame::Camera;
    let (theta, phi) = model_angles(
        (markers.get(21).unwrap().position_m - head).normalize(),
        &frame,
    );
    let gear = zones.zone_of_marker(21).unwrap();
    let mut sampling = ChaCha8Rng::seed_from_u64(999);
    let mut failures = Vec::new();
    for offset in [0.0f64, 1e-6] {
        let g = AngleGaussian::independent(GazeDistribution {
            theta: theta + offset.to_radians(),
            phi,
            sd_theta: 6f64.to_radians(),
            sd_phi: 6f64.to_radians(),
        });
        let n = zones.len();
        let (mut fast, mut slow) = (vec![0.0; n], vec![0.0; n]);
        let mut work = MassWorkspace::default();
        zones.masses_of(&g, &frame, &head, &mut work, &mut fast);
        assert_eq!(work.contour_counters().0, 1, "the contours gave it");
        zones.masses_converged_of(&g, &frame, &head, &mut work, &mut slow);
        let (mc, _) = sampled(&zones, &g, &frame, &head, 1_000_000, &mut sampling);
        assert!((slow[gear] - mc[gear]).abs() < 1.5e-3, "{slow:?} vs {mc:?}");
        if (fast[gear] - slow[gear]).abs() >= TOL {
            failures.push(format!(
                "θ offset {offset}°, {g:?}: gear lever: contours {}, converged {}, sampling {}\n  \
                 contours  {fast:?}\n  converged {slow:?}",
                fast[gear], slow[gear], mc[gear]
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
