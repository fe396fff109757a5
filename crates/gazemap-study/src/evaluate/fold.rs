//! One fold of the evaluation: fit the phase model on the training drivers, predict the test
//! frames and the sampled training frames, and count coverage, density, angular error, solid
//! angle, reliability and the per-marker rows.

use std::collections::BTreeMap;

use gazemap_formats::MarkerSet;

use super::{
    FigureData, FoldResult, GpSummary, Group, MarkerCounts, RELIABILITY_LEVELS, Split, SplitResult,
    TableGroups, sample_standard_error, split_fold,
};
use crate::StudyError;
use crate::model::{Angle, PhaseModel, Preset, TargetFrame};
use crate::normalize::{Normalizer, Sample};
use crate::region::{ConfidenceRegion, TABLE_LEVELS, normalized_distance};

use super::EvaluationOptions;

fn gp_summary(m: &gazemap_gp::GpModel, search: &gazemap_gp::FitReport) -> GpSummary {
    let h = m.hyperparameters();
    GpSummary {
        sigma_f: h.sigma_f,
        length_scale: h.length_scale[0],
        sigma_n: h.sigma_n,
        noise: h.noise.as_ref().map_or("constant", |f| f.basis.as_str()),
        sigma_n_is: if h.noise.is_some() {
            "the noise sd at the centre of the training inputs (input-dependent noise)"
        } else {
            "the noise sd (one level for every input)"
        },
        beta: m.beta().to_vec(),
        converged: search.converged,
        iterations: search.iterations,
    }
}

/// At most this many test frames per fold have the solid angle of their jackknife+ / CV+
/// regions measured (on a grid; an even thinning): the mean region of a fold.
pub const PLUS_SOLID_ANGLE_FRAMES: usize = 300;

/// Fits and measures one fold.
pub(super) fn run_fold(
    samples: &[&Sample],
    test_driver: &str,
    normalizer: &Normalizer,
    (markers, groups): (&MarkerSet, &TableGroups),
    options: &EvaluationOptions,
    keep_figure: bool,
    stream: u64,
) -> Result<(FoldResult, Option<FigureData>), StudyError> {
    let (train, test) = split_fold(samples, test_driver);
    let phase = samples[0].phase;
    let mut model: PhaseModel = options
        .model
        .fit_phase(&train, &mut |_: Angle, _: &gazemap_gp::FitEvent| {})?;
    let mut plus = None;
    if options.model.params().preset == Preset::Calibrated {
        // The calibration sees the training drivers only (`train`), never `test_driver`.
        let (c, p) = crate::conformal::calibrate_plus(
            &options.model,
            &model,
            &train,
            normalizer,
            markers,
            groups,
        )?;
        model.calibration = Some(c);
        plus = p;
    }
    let mut reliability = [[0usize; 19]; 4];
    let measured: Vec<&Sample> = options
        .train_sample
        .indices(train.len(), options.model.params().seed, stream)
        .into_iter()
        .map(|i| train[i])
        .collect();
    let mapping = options.model.params().normalization.markers;
    let mut per_marker: BTreeMap<u32, MarkerCounts> = BTreeMap::new();
    let mut figure = keep_figure.then(|| FigureData {
        phase,
        test_driver: test_driver.to_owned(),
        train: Vec::new(),
        test: Vec::new(),
    });
    // Mean solid angle of the test frames' regions at the table's levels.
    let mut solid = ([0.0; 3], 0usize);
    // …and per group of the frame's true marker (what the group's frames get).
    let mut solid_by_group = [([0.0; 3], 0usize); 4];
    let mut splits = [SplitResult::default(), SplitResult::default()];
    for (split, set) in [(Split::Train, &measured), (Split::Test, &test)] {
        let inputs: Vec<[f64; 6]> = set.iter().map(|s| s.input).collect();
        let predictions = model.predict_joint(&inputs)?;
        // Jackknife+ / CV+: every fold model predicts every frame (K predictions per frame).
        let fold_predictions = match &plus {
            Some(p) => p.predict_folds(&inputs)?,
            None => Vec::new(),
        };
        // The plus regions' solid angle is measured on a grid, on an even thinning of the
        // test frames (at most PLUS_SOLID_ANGLE_FRAMES per fold).
        let solid_stride = if plus.is_some() {
            set.len().div_ceil(PLUS_SOLID_ANGLE_FRAMES).max(1)
        } else {
            1
        };
        let result = &mut splits[split as usize];
        let (mut nlpd, mut err) = (0.0, 0.0);
        // Frames of a driver share the target frame: look it up once per driver.
        let mut frames: BTreeMap<&str, TargetFrame> = BTreeMap::new();
        for (index, (s, (d, rho))) in set.iter().zip(&predictions).enumerate() {
            let frame = match frames.get(s.driver.as_str()) {
                Some(f) => *f,
                None => {
                    let f = TargetFrame::new(mapping, normalizer.stats(&s.driver, phase)?);
                    frames.insert(&s.driver, f);
                    f
                }
            };
            let (t, p) = (s.target.theta, s.target.phi);
            // The score of the truth, its thresholds at the table's and the diagram's levels,
            // the 95% region and the density: calibrated, or the model's own χ² ellipses.
            let measure_area = split == Split::Test && index % solid_stride == 0;
            let area = |r: &ConfidenceRegion| {
                if frame.preserves_area() {
                    r.solid_angle()
                } else {
                    r.solid_angle_with(|th, ph| frame.area_factor(th, ph))
                }
            };
            let mut areas = [0.0; 3];
            // The calibrated prediction; with coregionalized angles and no calibration, the
            // model's own rotated ellipses.
            let joint = match (&model.calibration, &plus) {
                (Some(c), None) => {
                    Some(c.apply_joint(normalizer.stats(&s.driver, phase)?, &s.input, *d, *rho))
                }
                (None, _) if model.icm.is_some() => {
                    Some(crate::conformal::CalibratedGaze::uncalibrated(*d, *rho))
                }
                _ => None,
            };
            let (inside, reliable, nll) = match (&model.calibration, &plus, joint) {
                (Some(c), Some(plus), _) => {
                    let g = c.apply(normalizer.stats(&s.driver, phase)?, &s.input, *d);
                    let folds: Vec<_> = fold_predictions.iter().map(|f| f[index]).collect();
                    let region = plus.region(&g, &folds);
                    let count = region.count(t, p);
                    let inside = TABLE_LEVELS.map(|l| count < region.bound(l));
                    let reliable = RELIABILITY_LEVELS.map(|l| count < region.bound(l));
                    if measure_area {
                        for (a, &l) in areas.iter_mut().zip(&TABLE_LEVELS) {
                            *a = if frame.preserves_area() {
                                region.solid_angle_with(l, |_, _| 1.0)
                            } else {
                                region.solid_angle_with(l, |th, ph| frame.area_factor(th, ph))
                            };
                        }
                    }
                    (inside, reliable, g.neg_log_density(t, p))
                }
                (_, _, Some(g)) => {
                    let score = g.score(t, p);
                    let mut inside = [false; 3];
                    for (i, &l) in TABLE_LEVELS.iter().enumerate() {
                        inside[i] = score <= g.threshold(l)?;
                    }
                    let mut reliable = [false; 19];
                    for (i, &l) in RELIABILITY_LEVELS.iter().enumerate() {
                        reliable[i] = score <= g.threshold(l)?;
                    }
                    if measure_area {
                        for (a, &l) in areas.iter_mut().zip(&TABLE_LEVELS) {
                            *a = area(&g.region(l)?);
                        }
                    }
                    (inside, reliable, g.neg_log_density(t, p))
                }
                (_, _, None) => {
                    let regions: Vec<ConfidenceRegion> = TABLE_LEVELS
                        .iter()
                        .map(|&l| d.region(options.region, l))
                        .collect::<Result<_, _>>()?;
                    let m2 = d.mahalanobis2(t, p);
                    let mut reliable = [false; 19];
                    for (i, &l) in RELIABILITY_LEVELS.iter().enumerate() {
                        reliable[i] = m2 <= crate::region::chi2_2dof_radius(l)?.powi(2);
                    }
                    if measure_area {
                        for (a, r) in areas.iter_mut().zip(&regions) {
                            *a = area(r);
                        }
                    }
                    (
                        [0, 1, 2].map(|k| regions[k].contains(t, p)),
                        reliable,
                        d.neg_log_density(t, p),
                    )
                }
            };
            for (gi, (g, counts)) in Group::ALL.iter().zip(result.groups.iter_mut()).enumerate() {
                if groups.contains(*g, s.marker) {
                    counts.add(inside);
                    if split == Split::Test {
                        for (c, r) in reliability[gi].iter_mut().zip(reliable) {
                            *c += usize::from(r);
                        }
                    }
                }
            }
            nlpd += nll;
            let mean = gazemap_geometry::GazeAngles::new(d.theta, d.phi);
            let e = frame
                .to_camera(&mean)
                .angle_to(&frame.to_camera(&s.target))
                .to_degrees();
            err += e;
            let m = per_marker.entry(s.marker).or_default();
            match split {
                Split::Train => m.train.add(inside),
                Split::Test => {
                    m.test.add(inside);
                    m.test_error_sum_deg += e;
                    if measure_area {
                        for (sum, a) in solid.0.iter_mut().zip(areas) {
                            *sum += a;
                        }
                        solid.1 += 1;
                        for (g, acc) in Group::ALL.iter().zip(solid_by_group.iter_mut()) {
                            if groups.contains(*g, s.marker) {
                                for (sum, a) in acc.0.iter_mut().zip(areas) {
                                    *sum += a;
                                }
                                acc.1 += 1;
                            }
                        }
                    }
                }
            }
            if let Some(f) = figure.as_mut() {
                let dist = [
                    normalized_distance(t, d.theta, d.sd_theta),
                    normalized_distance(p, d.phi, d.sd_phi),
                ];
                match split {
                    Split::Train => f.train.push(dist),
                    Split::Test => f.test.push(dist),
                }
            }
        }
        let n = set.len().max(1) as f64;
        result.nlpd = nlpd / n;
        result.angular_error_deg = err / n;
    }
    let solid_angle_sr = solid.0.map(|a| a / solid.1.max(1) as f64);
    let solid_angle_95_sr = solid_angle_sr[2];
    let [train_split, test_split] = splits;
    let mut train_sample_se = [[0.0; 3]; 4];
    for (g, (se, counts)) in Group::ALL
        .iter()
        .zip(train_sample_se.iter_mut().zip(&train_split.groups))
    {
        let total = train
            .iter()
            .filter(|s| groups.contains(*g, s.marker))
            .count();
        if let Some(c) = counts.coverage() {
            *se = c.map(|c| sample_standard_error(c, counts.n, total));
        }
    }
    Ok((
        FoldResult {
            phase,
            test_driver: test_driver.to_owned(),
            train_drivers: model.drivers.clone(),
            n_train: train.len(),
            n_train_evaluated: measured.len(),
            train_sample_se,
            n_test: test.len(),
            calibration_drivers: model
                .calibration
                .as_ref()
                .map(|c| c.drivers.clone())
                .unwrap_or_default(),
            calibration: model.calibration.clone(),
            reliability,
            theta: gp_summary(&model.theta, &model.search[0]),
            phi: gp_summary(&model.phi, &model.search[1]),
            train: train_split,
            test: test_split,
            solid_angle_95_sr,
            solid_angle_95_share: ConfidenceRegion::sphere_share(solid_angle_95_sr),
            solid_angle_share: solid_angle_sr.map(ConfidenceRegion::sphere_share),
            solid_angle_share_by_group: solid_by_group.map(|(sum, n)| {
                sum.map(|a| {
                    if n == 0 {
                        f64::NAN
                    } else {
                        ConfidenceRegion::sphere_share(a / n as f64)
                    }
                })
            }),
            plus_fold_drivers: plus
                .as_ref()
                .map(|p| p.folds.iter().map(|m| m.drivers.clone()).collect())
                .unwrap_or_default(),
            per_marker,
        },
        figure,
    ))
}
