//! The calibration problem and its solution: inputs (views with their cameras and detections,
//! tag sizes, the gauge, the tags that must be solved), the pipeline (tag poses → view graph →
//! Kabsch chaining → robust bundle adjustment with rejection → covariance), and the outputs.

use std::collections::{BTreeMap, BTreeSet};
use std::marker::PhantomData;

use gazemap_geometry::{Camera, Frame, PinholeCamera, Tag, Transform};
use nalgebra::{Isometry3, Matrix3, Point2};

use crate::CalibError;
use crate::init::{PosedDetection, initial_solution, pose_candidates, spanning_order};
use crate::refine::{Bundle, Gauge, LmSettings, Obs, State};

/// One detected tag in a view: its id and its corners `p0…p3` in pixels (AprilTag's order and
/// pixel convention, `docs/conventions.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct TagCorners {
    /// The tag id.
    pub tag_id: u32,
    /// The corners, pixels.
    pub corners_px: [[f64; 2]; 4],
}

impl TagCorners {
    /// The centre of the corners (mean), pixels.
    pub fn centre_px(&self) -> [f64; 2] {
        let c = &self.corners_px;
        [
            (c[0][0] + c[1][0] + c[2][0] + c[3][0]) / 4.0,
            (c[0][1] + c[1][1] + c[2][1] + c[3][1]) / 4.0,
        ]
    }
}

/// One image: its name (for messages and the report), the camera that took it and what was
/// detected in it.
#[derive(Debug, Clone)]
pub struct View {
    /// A name (the file name).
    pub name: String,
    /// The camera, with its distortion.
    pub camera: PinholeCamera,
    /// The tags found.
    pub detections: Vec<TagCorners>,
}

/// What fixes the output frame `W`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reference {
    /// This view's camera frame is the output frame (`camera_from_world` is the identity): the
    /// driver camera's reference image for a car.
    View(usize),
    /// This tag's frame is the output frame (`world_from_tag` is the identity): the central tag
    /// of a headband.
    Tag(u32),
}

/// A tag that must end up solved (a marker's), with how to name it in messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RequiredTag {
    /// The tag id.
    pub tag_id: u32,
    /// "marker 5 \"windshield, top row, 5th\"".
    pub label: String,
}

/// Settings of the solver.
///
/// | name | default | range | purpose |
/// | --- | --- | --- | --- |
/// | `huber_px` | `1.0` | > 0 | Huber threshold of the corner reprojection error, pixels: quadratic below, linear above |
/// | `reject_factor` | `6.0` | > 1 | a detection whose RMS corner error exceeds this many times the median corner error … |
/// | `reject_min_px` | `2.0` | > 0 | … and this many pixels is rejected (worst first, then refined again) |
/// | `max_rejections` | `100` | ≥ 0 | detections rejected at most |
/// | `max_iterations` | `100` | ≥ 1 | Levenberg–Marquardt iterations per refinement |
/// | `tolerance` | `1e-10` | > 0 | relative decrease of the cost at which a refinement stops |
/// | `sigma_floor_px` | `0.2` | ≥ 0 | the corner noise (per coordinate, pixels) that scales the covariance is at least this: see below |
///
/// `sigma_floor_px`: the covariance is `σ² [S⁻¹]` with `σ = max(σ̂, sigma_floor_px)`, `σ̂` the
/// residuals' estimate. A detector's corner errors on one tag are correlated (blur shrinks or
/// grows the square, moving all four corners, which the tag pose absorbs as a change of depth),
/// so the residuals understate them. On the renderer's images (blur 0.6 px, noise 2 levels) the
/// detected corners are off by 0.118 px per coordinate (RMS) while `σ̂ ≈ 0.10 px`, and with `σ̂`
/// alone only 80% of 420 markers were within 3σ; with the floor of 0.2 px, 99.8%
/// (`docs/calibration.md`, release validation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibParams {
    /// Huber threshold, pixels.
    pub huber_px: f64,
    /// Rejection: multiple of the median corner error.
    pub reject_factor: f64,
    /// Rejection: floor, pixels.
    pub reject_min_px: f64,
    /// Most detections rejected.
    pub max_rejections: usize,
    /// LM iterations.
    pub max_iterations: usize,
    /// LM stopping tolerance.
    pub tolerance: f64,
    /// Floor of the corner noise scaling the covariance, pixels.
    pub sigma_floor_px: f64,
}

impl Default for CalibParams {
    fn default() -> Self {
        Self {
            huber_px: 1.0,
            reject_factor: 6.0,
            reject_min_px: 2.0,
            max_rejections: 100,
            max_iterations: 100,
            tolerance: 1e-10,
            sigma_floor_px: 0.2,
        }
    }
}

impl CalibParams {
    /// Checks the ranges of the table.
    ///
    /// # Errors
    ///
    /// [`CalibError::InvalidParameter`] naming the parameter.
    pub fn check(&self) -> Result<(), CalibError> {
        let bad = |name, value: f64, reason: &str| CalibError::InvalidParameter {
            name,
            value: value.to_string(),
            reason: reason.to_owned(),
        };
        if !(self.huber_px.is_finite() && self.huber_px > 0.0) {
            return Err(bad("huber_px", self.huber_px, "must be finite and > 0"));
        }
        if !(self.reject_factor.is_finite() && self.reject_factor > 1.0) {
            return Err(bad(
                "reject_factor",
                self.reject_factor,
                "must be finite and > 1",
            ));
        }
        if !(self.reject_min_px.is_finite() && self.reject_min_px > 0.0) {
            return Err(bad(
                "reject_min_px",
                self.reject_min_px,
                "must be finite and > 0",
            ));
        }
        if self.max_iterations == 0 {
            return Err(bad("max_iterations", 0.0, "must be ≥ 1"));
        }
        if !(self.sigma_floor_px.is_finite() && self.sigma_floor_px >= 0.0) {
            return Err(bad(
                "sigma_floor_px",
                self.sigma_floor_px,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(bad("tolerance", self.tolerance, "must be finite and > 0"));
        }
        Ok(())
    }
}

/// A calibration problem.
#[derive(Debug, Clone)]
pub struct Problem {
    /// The views (photos and, for a car, the driver camera's reference image).
    pub views: Vec<View>,
    /// What fixes the output frame.
    pub reference: Reference,
    /// Edge length of a tag's black border, metres, for tags not in `tag_sizes_m`.
    pub tag_size_m: f64,
    /// Sizes of single tags, metres.
    pub tag_sizes_m: BTreeMap<u32, f64>,
    /// Tags that must be solved (the markers); the others are solved if connected.
    pub required: Vec<RequiredTag>,
    /// Solver settings.
    pub params: CalibParams,
}

/// Why a view takes no part in the solution.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewStatus {
    /// Solved: its pose.
    Used,
    /// No tag was detected in it.
    NoTags,
    /// Its tags share no chain of photos with the reference.
    NotConnected,
    /// Every detection of it was rejected.
    AllRejected,
}

/// A view in the solution.
#[derive(Debug, Clone)]
pub struct SolvedView<W: Frame> {
    /// The view's name.
    pub name: String,
    /// What became of it.
    pub status: ViewStatus,
    /// The tags detected in it.
    pub tags: Vec<u32>,
    /// Its pose, when used.
    pub camera_from_world: Option<Transform<Camera, W>>,
    /// RMS corner error of its kept detections after refinement, pixels.
    pub rms_px: Option<f64>,
}

/// A solved tag.
#[derive(Debug, Clone)]
pub struct SolvedTag<W: Frame> {
    /// The tag id.
    pub tag_id: u32,
    /// Edge length, metres.
    pub size_m: f64,
    /// The tag's pose in the output frame; its translation is the tag's centre.
    pub world_from_tag: Transform<W, Tag>,
    /// Covariance of the centre, m² (zero for the reference tag).
    pub centre_covariance_m2: Matrix3<f64>,
    /// Isotropic RMS 1-σ of the centre, `√(tr Σ / 3)`, metres.
    pub sigma_m: f64,
    /// The views whose detections of it were kept (indices into the problem's views).
    pub views: Vec<usize>,
    /// RMS corner error of its kept detections at the initial solution, pixels.
    pub rms_initial_px: f64,
    /// The same after refinement, pixels.
    pub rms_final_px: f64,
}

/// A detection left out of the solution.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectedDetection {
    /// Index of the view.
    pub view: usize,
    /// The view's name.
    pub view_name: String,
    /// The tag id.
    pub tag_id: u32,
    /// Its RMS corner error when it was rejected, pixels (NaN when rejected before refinement).
    pub rms_px: f64,
    /// Why.
    pub reason: String,
}

/// The solution of a [`Problem`], in the output frame `W`.
#[derive(Debug, Clone)]
pub struct Calibration<W: Frame> {
    /// Every view, in the problem's order.
    pub views: Vec<SolvedView<W>>,
    /// The solved tags, by id.
    pub tags: BTreeMap<u32, SolvedTag<W>>,
    /// Detections rejected, in the order they were.
    pub rejected: Vec<RejectedDetection>,
    /// RMS corner error of the kept detections at the initial (Kabsch-chained) solution, px.
    pub rms_initial_px: f64,
    /// RMS corner error of the kept detections after refinement, pixels.
    pub rms_final_px: f64,
    /// The corner noise σ̂ per coordinate estimated from the residuals, pixels.
    pub sigma_px: f64,
    /// The noise that scales the covariance, `max(σ̂, sigma_floor_px)`, pixels.
    pub sigma_used_px: f64,
    /// Levenberg–Marquardt iterations, summed over the refinements.
    pub iterations: usize,
    /// False when a Levenberg–Marquardt run stopped at `max_iterations` before converging.
    pub converged: bool,
    /// Wall time of the global refinement (every Levenberg–Marquardt run, the rejections and
    /// the covariance), seconds: for the benchmark.
    pub refine_seconds: f64,
    frames: PhantomData<W>,
}

/// A photo is rejected whole when its RMS corner error exceeds this multiple of the median
/// photo's (and half of `reject_min_px`).
const VIEW_REJECT_FACTOR: f64 = 3.0;

/// Solves a calibration problem.
///
/// # Errors
///
/// [`CalibError`]: parameters out of range, a tag size that is not positive, two detections of
/// one tag in a view, a reference without tags, a required tag never seen, seen only in views
/// not connected to the reference, or entirely rejected, and a numerical failure.
pub fn calibrate<W: Frame>(problem: &Problem) -> Result<Calibration<W>, CalibError> {
    problem.params.check()?;
    if problem.views.is_empty() {
        return Err(CalibError::NoViews);
    }
    if let Reference::View(r) = problem.reference
        && r >= problem.views.len()
    {
        return Err(CalibError::InvalidParameter {
            name: "reference",
            value: r.to_string(),
            reason: format!("there are {} views", problem.views.len()),
        });
    }
    // Sizes and duplicates.
    let mut sizes: BTreeMap<u32, f64> = BTreeMap::new();
    for view in &problem.views {
        let mut seen: BTreeMap<u32, [f64; 2]> = BTreeMap::new();
        for d in &view.detections {
            if let Some(first) = seen.insert(d.tag_id, d.centre_px()) {
                return Err(CalibError::DuplicateTagInView {
                    view: view.name.clone(),
                    tag_id: d.tag_id,
                    first,
                    second: d.centre_px(),
                });
            }
            let size = problem
                .tag_sizes_m
                .get(&d.tag_id)
                .copied()
                .unwrap_or(problem.tag_size_m);
            if !(size.is_finite() && size > 0.0) {
                return Err(CalibError::BadTagSize {
                    tag_id: d.tag_id,
                    size_m: size,
                });
            }
            sizes.insert(d.tag_id, size);
        }
    }
    let mut rejected = Vec::new();
    // Tag poses per view.
    let mut detections = Vec::new();
    for (v, view) in problem.views.iter().enumerate() {
        for d in &view.detections {
            let corners = d.corners_px.map(|[u, w]| Point2::new(u, w));
            let size = sizes[&d.tag_id];
            match pose_candidates(&view.camera, d.tag_id, &corners, size) {
                Some(candidates) => {
                    let mut twice = 0.0;
                    for k in 0..4 {
                        let (a, b) = (corners[k], corners[(k + 1) % 4]);
                        twice += a.x * b.y - b.x * a.y;
                    }
                    detections.push(PosedDetection {
                        view: v,
                        tag: d.tag_id,
                        corners_px: corners,
                        side_px: (0.5_f64 * f64::abs(twice)).sqrt(),
                        candidates,
                    });
                }
                None => rejected.push(RejectedDetection {
                    view: v,
                    view_name: view.name.clone(),
                    tag_id: d.tag_id,
                    rms_px: f64::NAN,
                    reason: "its corners give no tag pose (degenerate, or outside the lens model)"
                        .into(),
                }),
            }
        }
    }
    let views_tags: Vec<BTreeSet<u32>> = (0..problem.views.len())
        .map(|v| {
            detections
                .iter()
                .filter(|d| d.view == v)
                .map(|d| d.tag)
                .collect()
        })
        .collect();
    // The root of the chaining.
    let root = match problem.reference {
        Reference::View(r) => {
            if views_tags[r].is_empty() {
                return Err(CalibError::ReferenceWithoutTags {
                    view: problem.views[r].name.clone(),
                });
            }
            r
        }
        Reference::Tag(t) => (0..problem.views.len())
            .filter(|&v| views_tags[v].contains(&t))
            .max_by_key(|&v| (views_tags[v].len(), std::cmp::Reverse(v)))
            .ok_or(CalibError::ReferenceTagNotSeen { tag_id: t })?,
    };
    let order = spanning_order(&views_tags, root);
    let connected_views: BTreeSet<usize> = order.iter().map(|(v, _)| *v).collect();
    let connected_tags: BTreeSet<u32> = connected_views
        .iter()
        .flat_map(|v| views_tags[*v].iter().copied())
        .collect();
    check_required(problem, &views_tags, &connected_tags, root)?;

    let init = initial_solution(&detections, &sizes, &order);
    // Express in the output frame.
    let world_from_root = match problem.reference {
        Reference::View(_) => Isometry3::identity(),
        Reference::Tag(t) => init.world_from_tag[&t].inverse(),
    };
    let mut state = State {
        views: (0..problem.views.len())
            .map(|v| {
                init.world_from_view
                    .get(&v)
                    .map(|root_from_view| (world_from_root * root_from_view).inverse())
            })
            .collect(),
        tags: init
            .world_from_tag
            .iter()
            .map(|(&t, p)| (t, world_from_root * p))
            .collect(),
    };
    if let Reference::Tag(t) = problem.reference {
        state.tags.insert(t, Isometry3::identity());
    }
    if let Reference::View(r) = problem.reference {
        state.views[r] = Some(Isometry3::identity());
    }
    let mut obs = Vec::new();
    let mut obs_detection = Vec::new();
    for (i, d) in detections.iter().enumerate() {
        if state.views[d.view].is_none() || !state.tags.contains_key(&d.tag) {
            continue;
        }
        obs.push(Obs {
            view: d.view,
            tag: d.tag,
            corners: d.corners_px,
        });
        obs_detection.push(i);
    }
    let cameras: Vec<PinholeCamera> = problem.views.iter().map(|v| v.camera).collect();
    decide_in_images(&mut state, &detections, &obs, &cameras, &sizes, problem);
    let gauge = match problem.reference {
        Reference::View(r) => Gauge::View(r),
        Reference::Tag(t) => Gauge::Tag(t),
    };
    let initial_state = state.clone();
    let settings = LmSettings {
        huber_px: problem.params.huber_px,
        max_iterations: problem.params.max_iterations,
        tolerance: problem.params.tolerance,
    };
    let mut iterations = 0;
    // Detections not projectable at the initial solution are rejected first.
    {
        let bundle = Bundle {
            cameras: &cameras,
            sizes: &sizes,
            obs: &obs,
            gauge,
        };
        let rms = bundle.observation_rms(&state);
        let mut keep = Vec::new();
        for (k, o) in obs.iter().enumerate() {
            if rms[k].is_finite() {
                keep.push(o.clone());
            } else {
                rejected.push(RejectedDetection {
                    view: o.view,
                    view_name: problem.views[o.view].name.clone(),
                    tag_id: o.tag,
                    rms_px: f64::NAN,
                    reason: "a corner is behind the camera at the initial solution".into(),
                });
            }
        }
        obs = keep;
    }
    let refine_start = std::time::Instant::now();
    let mut converged = true;
    let mut rejections = 0;
    loop {
        let bundle = Bundle {
            cameras: &cameras,
            sizes: &sizes,
            obs: &obs,
            gauge,
        };
        let report = bundle.refine(&mut state, &settings);
        iterations += report.iterations;
        converged &= report.converged;
        if rejections >= problem.params.max_rejections {
            break;
        }
        let rms = bundle.observation_rms(&state);
        let mut all: Vec<f64> = rms.clone();
        all.sort_by(f64::total_cmp);
        let median = all.get(all.len() / 2).copied().unwrap_or(0.0);
        let threshold = (problem.params.reject_factor * median).max(problem.params.reject_min_px);
        let worst = rms
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(k, &e)| (k, e));
        let Some((k, e)) = worst else { break };
        if e <= threshold {
            // Then whole views: one whose detections all sit well above the others' (a photo
            // taken with another camera than its file says) goes, with every detection of it.
            let mut per_view: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
            for (o, e) in obs.iter().zip(&rms) {
                per_view.entry(o.view).or_default().push(*e);
            }
            let view_rms: Vec<(usize, f64)> = per_view
                .iter()
                .filter(|(v, _)| gauge != Gauge::View(**v))
                .map(|(v, es)| {
                    (
                        *v,
                        (es.iter().map(|e| e * e).sum::<f64>() / es.len() as f64).sqrt(),
                    )
                })
                .collect();
            let mut sorted: Vec<f64> = view_rms.iter().map(|x| x.1).collect();
            sorted.sort_by(f64::total_cmp);
            let typical = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
            let view_threshold =
                (VIEW_REJECT_FACTOR * typical).max(0.5 * problem.params.reject_min_px);
            let worst_view = view_rms
                .iter()
                .copied()
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|&(_, e)| e > view_threshold);
            let Some((bad_view, view_e)) = worst_view else {
                break;
            };
            let mut kept = Vec::new();
            for (o, e) in obs.drain(..).zip(&rms) {
                if o.view == bad_view {
                    rejected.push(RejectedDetection {
                        view: o.view,
                        view_name: problem.views[o.view].name.clone(),
                        tag_id: o.tag,
                        rms_px: *e,
                        reason: format!(
                            "its photo's RMS corner error {view_e:.2} px is above {view_threshold:.2} px ({VIEW_REJECT_FACTOR} × the median photo's {typical:.2} px): the whole photo is inconsistent (a wrong camera file, or the camera moved)"
                        ),
                    });
                } else {
                    kept.push(o);
                }
            }
            obs = kept;
            rejections += 1;
            state.views[bad_view] = None;
            let tags_left: BTreeSet<u32> = obs.iter().map(|o| o.tag).collect();
            state
                .tags
                .retain(|t, _| tags_left.contains(t) || gauge == Gauge::Tag(*t));
            continue;
        }
        let o = obs.remove(k);
        rejections += 1;
        rejected.push(RejectedDetection {
            view: o.view,
            view_name: problem.views[o.view].name.clone(),
            tag_id: o.tag,
            rms_px: e,
            reason: format!(
                "RMS corner error {e:.2} px after robust refinement, above the threshold {threshold:.2} px (max of {} × the median {median:.2} px and {} px)",
                problem.params.reject_factor, problem.params.reject_min_px
            ),
        });
        // A view or tag left without detections drops out.
        let views_left: BTreeSet<usize> = obs.iter().map(|o| o.view).collect();
        let tags_left: BTreeSet<u32> = obs.iter().map(|o| o.tag).collect();
        for (v, pose) in state.views.iter_mut().enumerate() {
            if pose.is_some() && !views_left.contains(&v) && gauge != Gauge::View(v) {
                *pose = None;
            }
        }
        state
            .tags
            .retain(|t, _| tags_left.contains(t) || gauge == Gauge::Tag(*t));
    }
    // Required tags that lost all detections.
    let tags_left: BTreeSet<u32> = obs.iter().map(|o| o.tag).collect();
    for req in &problem.required {
        if !tags_left.contains(&req.tag_id) {
            let reasons: Vec<String> = rejected
                .iter()
                .filter(|r| r.tag_id == req.tag_id)
                .map(|r| format!("{}: {}", r.view_name, r.reason))
                .collect();
            return Err(CalibError::RequiredTagRejected {
                label: req.label.clone(),
                tag_id: req.tag_id,
                reasons: reasons.join("; "),
            });
        }
    }
    let bundle = Bundle {
        cameras: &cameras,
        sizes: &sizes,
        obs: &obs,
        gauge,
    };
    let (covariances, sigma_px) =
        bundle
            .centre_covariances(&state)
            .ok_or_else(|| CalibError::Numerical {
                reason: "the reduced normal equations are singular at the solution".into(),
            })?;
    let refine_seconds = refine_start.elapsed().as_secs_f64();
    let sigma_used_px = sigma_px.max(problem.params.sigma_floor_px);
    let inflation = if sigma_px > 0.0 {
        (sigma_used_px / sigma_px).powi(2)
    } else {
        1.0
    };
    let rms_initial = bundle.observation_rms(&initial_state);
    let rms_final = bundle.observation_rms(&state);
    let pooled = |values: &[f64]| {
        if values.is_empty() {
            0.0
        } else {
            (values.iter().map(|e| e * e).sum::<f64>() / values.len() as f64).sqrt()
        }
    };
    let mut tags = BTreeMap::new();
    for (&t, pose) in &state.tags {
        let ks: Vec<usize> = (0..obs.len()).filter(|&k| obs[k].tag == t).collect();
        let cov = covariances.get(&t).copied().unwrap_or_else(Matrix3::zeros) * inflation;
        let before: Vec<f64> = ks.iter().map(|&k| rms_initial[k]).collect();
        let after: Vec<f64> = ks.iter().map(|&k| rms_final[k]).collect();
        tags.insert(
            t,
            SolvedTag {
                tag_id: t,
                size_m: sizes.get(&t).copied().unwrap_or(problem.tag_size_m),
                world_from_tag: Transform::from_isometry(*pose),
                centre_covariance_m2: cov,
                sigma_m: (cov.trace().max(0.0) / 3.0).sqrt(),
                views: ks.iter().map(|&k| obs[k].view).collect(),
                rms_initial_px: pooled(&before),
                rms_final_px: pooled(&after),
            },
        );
    }
    let views = problem
        .views
        .iter()
        .enumerate()
        .map(|(v, view)| {
            let ks: Vec<usize> = (0..obs.len()).filter(|&k| obs[k].view == v).collect();
            let status = if views_tags[v].is_empty() {
                if view.detections.is_empty() {
                    ViewStatus::NoTags
                } else {
                    ViewStatus::AllRejected
                }
            } else if !connected_views.contains(&v) {
                ViewStatus::NotConnected
            } else if state.views[v].is_none() || (ks.is_empty() && gauge != Gauge::View(v)) {
                ViewStatus::AllRejected
            } else {
                ViewStatus::Used
            };
            let used = status == ViewStatus::Used;
            SolvedView {
                name: view.name.clone(),
                status,
                tags: view.detections.iter().map(|d| d.tag_id).collect(),
                camera_from_world: state.views[v]
                    .filter(|_| used)
                    .map(Transform::from_isometry),
                rms_px: (used && !ks.is_empty())
                    .then(|| pooled(&ks.iter().map(|&k| rms_final[k]).collect::<Vec<_>>())),
            }
        })
        .collect();
    Ok(Calibration {
        views,
        tags,
        rejected,
        rms_initial_px: pooled(&rms_initial),
        rms_final_px: pooled(&rms_final),
        sigma_px,
        sigma_used_px,
        iterations,
        converged,
        refine_seconds,
        frames: PhantomData,
    })
}

fn check_required(
    problem: &Problem,
    views_tags: &[BTreeSet<u32>],
    connected_tags: &BTreeSet<u32>,
    root: usize,
) -> Result<(), CalibError> {
    for req in &problem.required {
        let seen_in: Vec<usize> = (0..views_tags.len())
            .filter(|&v| views_tags[v].contains(&req.tag_id))
            .collect();
        if seen_in.is_empty() {
            return Err(CalibError::RequiredTagNotSeen {
                label: req.label.clone(),
                tag_id: req.tag_id,
            });
        }
        if connected_tags.contains(&req.tag_id) {
            continue;
        }
        // The disconnected component of this tag.
        let component = spanning_order(views_tags, seen_in[0]);
        let component_views: Vec<usize> = component.iter().map(|(v, _)| *v).collect();
        let component_tags: BTreeSet<u32> = component_views
            .iter()
            .flat_map(|v| views_tags[*v].iter().copied())
            .collect();
        // A connecting tag: one the reference view sees, the one most views see.
        let required: BTreeSet<u32> = problem.required.iter().map(|r| r.tag_id).collect();
        let count = |t: u32| views_tags.iter().filter(|s| s.contains(&t)).count();
        let connecting = views_tags[root]
            .iter()
            .copied()
            .filter(|t| !required.contains(t))
            .max_by_key(|&t| (count(t), std::cmp::Reverse(t)))
            .or_else(|| {
                connected_tags
                    .iter()
                    .copied()
                    .max_by_key(|&t| (count(t), std::cmp::Reverse(t)))
            });
        let component_list: Vec<String> = component_tags.iter().map(u32::to_string).collect();
        let suggestion = match connecting {
            Some(c) => format!(
                "take a photo that shows tag {c} (seen from the reference view, connected) together with tag {} or another tag of these photos ({})",
                req.tag_id,
                component_list.join(", ")
            ),
            None => "take photos that link these tags to the tags of the reference view".into(),
        };
        return Err(CalibError::RequiredTagNotConnected {
            label: req.label.clone(),
            tag_id: req.tag_id,
            views: seen_in
                .iter()
                .map(|&v| problem.views[v].name.clone())
                .collect(),
            component_tags: component_tags.into_iter().collect(),
            connecting_tag: connecting,
            suggestion,
        });
    }
    Ok(())
}

/// The graph decides each tag's pose in image space: among the consensus pose and every view's
/// candidates (both ambiguous solutions) carried to the world frame, the one with the lowest
/// robust reprojection cost over all the views that see the tag.
fn decide_in_images(
    state: &mut State,
    detections: &[PosedDetection],
    obs: &[Obs],
    cameras: &[PinholeCamera],
    sizes: &BTreeMap<u32, f64>,
    problem: &Problem,
) {
    let k = problem.params.huber_px;
    let cost = |tag: u32, pose: &Isometry3<f64>| -> f64 {
        let mut total = 0.0;
        for o in obs.iter().filter(|o| o.tag == tag) {
            let Some(view) = state.views[o.view].as_ref() else {
                continue;
            };
            total += match crate::refine::residuals(
                &cameras[o.view],
                view,
                pose,
                sizes[&tag],
                &o.corners,
            ) {
                Some(r) => r
                    .iter()
                    .map(|e| {
                        let e = e.norm();
                        if e <= k { e * e } else { 2.0 * k * e - k * k }
                    })
                    .sum::<f64>(),
                None => 1e12,
            };
        }
        total
    };
    let tags: Vec<u32> = state.tags.keys().copied().collect();
    for tag in tags {
        if problem.reference == Reference::Tag(tag) {
            continue;
        }
        let mut best = (cost(tag, &state.tags[&tag]), state.tags[&tag]);
        for d in detections.iter().filter(|d| d.tag == tag) {
            let Some(camera_from_world) = state.views[d.view].as_ref() else {
                continue;
            };
            for c in &d.candidates {
                let pose = camera_from_world.inverse() * c;
                let e = cost(tag, &pose);
                if e < best.0 {
                    best = (e, pose);
                }
            }
        }
        state.tags.insert(tag, best.1);
    }
}
