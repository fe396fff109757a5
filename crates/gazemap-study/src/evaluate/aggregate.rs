//! A phase's folds reduced to Table I (mean over folds), the train sample's standard error,
//! NLPD, angular error, solid angle, reliability diagram and the pooled per-marker rows.

use std::collections::BTreeMap;

use gazemap_formats::{MarkerSet, Phase};

use super::{
    FigureData, FoldResult, MarkerCounts, MarkerRow, PhaseEvaluation, SplitResult, TableGroups,
};

/// Mean of the values that exist.
fn mean_of(values: impl Iterator<Item = Option<f64>>) -> f64 {
    let (s, n) = values
        .flatten()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

pub(super) fn aggregate(
    phase: Phase,
    folds: Vec<FoldResult>,
    figure: FigureData,
    markers: &MarkerSet,
    groups: &TableGroups,
) -> PhaseEvaluation {
    let mut table = [[[f64::NAN; 3]; 2]; 4];
    for (g, row) in table.iter_mut().enumerate() {
        for (s, cell) in row.iter_mut().enumerate() {
            for (l, v) in cell.iter_mut().enumerate() {
                *v = mean_of(folds.iter().map(|f| {
                    let split = if s == 0 { &f.train } else { &f.test };
                    split.groups[g].coverage().map(|c| c[l])
                }));
            }
        }
    }
    let mut train_sample_se = [[0.0; 3]; 4];
    for (g, row) in train_sample_se.iter_mut().enumerate() {
        for (l, v) in row.iter_mut().enumerate() {
            // Folds without frames of the group do not enter the mean (as in the table).
            let (sum_sq, k) = folds
                .iter()
                .filter(|f| f.train.groups[g].n > 0)
                .fold((0.0, 0usize), |(s, k), f| {
                    (s + f.train_sample_se[g][l].powi(2), k + 1)
                });
            *v = if k == 0 {
                0.0
            } else {
                sum_sq.sqrt() / k as f64
            };
        }
    }
    let train_frames_evaluated = [
        folds.iter().map(|f| f.n_train_evaluated).sum(),
        folds.iter().map(|f| f.n_train).sum(),
    ];
    let split_mean = |get: fn(&SplitResult) -> f64| {
        [
            mean_of(folds.iter().map(|f| Some(get(&f.train)))),
            mean_of(folds.iter().map(|f| Some(get(&f.test)))),
        ]
    };
    let nlpd = split_mean(|s| s.nlpd);
    let angular_error_deg = split_mean(|s| s.angular_error_deg);
    let solid_angle_95_share = mean_of(folds.iter().map(|f| Some(f.solid_angle_95_share)));
    let solid_angle_share =
        [0, 1, 2].map(|l| mean_of(folds.iter().map(|f| Some(f.solid_angle_share[l]))));
    let solid_angle_share_by_group = [0, 1, 2, 3].map(|g| {
        [0, 1, 2].map(|l| {
            mean_of(folds.iter().map(|f| {
                let a = f.solid_angle_share_by_group[g][l];
                a.is_finite().then_some(a)
            }))
        })
    });
    let mut reliability = [[f64::NAN; 19]; 4];
    for (g, row) in reliability.iter_mut().enumerate() {
        for (l, v) in row.iter_mut().enumerate() {
            *v = mean_of(folds.iter().map(|f| {
                let n = f.test.groups[g].n;
                (n > 0).then(|| f.reliability[g][l] as f64 / n as f64)
            }));
        }
    }
    let mut pooled: BTreeMap<u32, MarkerCounts> = BTreeMap::new();
    for f in &folds {
        for (id, c) in &f.per_marker {
            let p = pooled.entry(*id).or_default();
            p.train.n += c.train.n;
            p.test.n += c.test.n;
            for k in 0..3 {
                p.train.inside[k] += c.train.inside[k];
                p.test.inside[k] += c.test.inside[k];
            }
            p.test_error_sum_deg += c.test_error_sum_deg;
        }
    }
    let markers = pooled
        .into_iter()
        .map(|(id, c)| MarkerRow {
            marker: id,
            group: groups.group(id),
            name: markers.get(id).map(|m| m.name.clone()).unwrap_or_default(),
            n_test: c.test.n,
            test_coverage: c.test.coverage().unwrap_or([f64::NAN; 3]),
            train_coverage: c.train.coverage().unwrap_or([f64::NAN; 3]),
            test_angular_error_deg: c.test_error_sum_deg / c.test.n.max(1) as f64,
        })
        .collect();
    PhaseEvaluation {
        phase,
        folds,
        table,
        train_sample_se,
        train_frames_evaluated,
        nlpd,
        angular_error_deg,
        solid_angle_95_share,
        solid_angle_share,
        solid_angle_share_by_group,
        reliability,
        markers,
        figure,
    }
}
