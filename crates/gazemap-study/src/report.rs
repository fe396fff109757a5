//! The evaluation report as text: Table I in the paper's layout (`table1.md`, `table1.csv`,
//! `table1.json`), the full report (`report.json`: the beyond-the-paper metrics, the per-marker
//! table and the per-fold numbers), and a Markdown summary of the extra metrics. This module
//! only builds strings; the binary writes them.
//!
//! `table1.json` has exactly the structure
//! `{ "<phase>": { "<group>": { "<split>": { "ci50": f, "ci75": f, "ci95": f } } } }` with
//! phase ∈ {`parked`, `driving`}, group ∈ {`all`, `left_windshield`, `right_windshield`,
//! `outside_windshield`}, split ∈ {`train`, `test`}, values as fractions (mean over folds).
//! When the train split was measured on a sample of the training frames
//! ([`crate::TrainSample`]), `table1.md` says so with the standard error it implies, and
//! `report.json` gives the frames measured and the standard errors per phase and per fold.

use std::fmt::Write;

use gazemap_formats::Phase;
use serde_json::{Map, Value, json};

use crate::evaluate::{Evaluation, Group, PhaseEvaluation, Split};

/// Table I's title of a phase.
pub fn phase_title(phase: Phase) -> &'static str {
    match phase {
        Phase::Parked => "Phase 1 (while parked)",
        Phase::Driving => "Phase 2 (while driving)",
    }
}

const LEVEL_NAMES: [&str; 3] = ["50% CI", "75% CI", "95% CI"];
const LEVEL_KEYS: [&str; 3] = ["ci50", "ci75", "ci95"];

fn percent(v: f64) -> String {
    if v.is_finite() {
        format!("{:.2}%", 100.0 * v)
    } else {
        "–".to_owned()
    }
}

fn json_number(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// Table I as Markdown, in the paper's layout: a column pair (training, test) per marker group,
/// a block of three CI rows per phase.
pub fn table1_markdown(e: &Evaluation) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Table I. Gaze estimation results for phase 1 and 2 over the train and test samples, \
         for each confidence interval (CI): share of true gazes inside the {} region, mean over \
         the leave-one-driver-out folds.\n",
        match e.region {
            crate::RegionKind::Ellipse => "joint 2-D (χ², 2 dof)",
            crate::RegionKind::PerAxis => "per-axis interval",
        }
    );
    if let Some(note) = train_sample_note(e) {
        let _ = writeln!(s, "{note}\n");
    }
    s.push_str("| CI |");
    for g in Group::ALL {
        let _ = write!(
            s,
            " {} Training Data | {} Test Data |",
            g.title(),
            g.title()
        );
    }
    s.push_str("\n|---|");
    s.push_str(&"---:|".repeat(8));
    s.push('\n');
    for p in &e.phases {
        let _ = writeln!(s, "| **{}** |{}", phase_title(p.phase), " |".repeat(8));
        for (l, name) in LEVEL_NAMES.iter().enumerate() {
            let _ = write!(s, "| {name} |");
            for g in 0..4 {
                for split in 0..2 {
                    let _ = write!(s, " {} |", percent(p.table[g][split][l]));
                }
            }
            s.push('\n');
        }
    }
    s
}

/// How the train split was measured, when it was a sample: the frames per fold and the largest
/// standard error that sample implies on a train entry of the table, at 95% and over all levels.
pub fn train_sample_note(e: &Evaluation) -> Option<String> {
    let sampled: Vec<&PhaseEvaluation> = e
        .phases
        .iter()
        .filter(|p| p.train_frames_evaluated[0] < p.train_frames_evaluated[1])
        .collect();
    if sampled.is_empty() {
        return None;
    }
    let mut parts = Vec::new();
    for p in sampled {
        let folds = p.folds.len().max(1);
        let max_of = |levels: &[usize]| {
            p.train_sample_se
                .iter()
                .flat_map(|row| levels.iter().map(move |&l| row[l]))
                .fold(0.0_f64, f64::max)
        };
        parts.push(format!(
            "{}: {} of {} training frames per fold on average; standard error of a training \
             entry ≤ {:.2} percentage points at 95% (all markers: {:.2}; ≤ {:.2} at any level)",
            p.phase,
            p.train_frames_evaluated[0] / folds,
            p.train_frames_evaluated[1] / folds,
            100.0 * max_of(&[2]),
            100.0 * p.train_sample_se[0][2],
            100.0 * max_of(&[0, 1, 2]),
        ));
    }
    Some(format!(
        "Training data: measured on a seeded random sample of {} training frames per fold \
         (the fits are not affected; test data: every frame). {}.",
        e.train_sample,
        parts.join("; ")
    ))
}

/// Table I as CSV in the paper's column order; values as fractions.
pub fn table1_csv(e: &Evaluation) -> String {
    let mut s = String::from("phase,ci");
    for g in Group::ALL {
        for split in Split::ALL {
            let _ = write!(s, ",{}_{}", g.as_str(), split.as_str());
        }
    }
    s.push('\n');
    for p in &e.phases {
        for (l, key) in LEVEL_KEYS.iter().enumerate() {
            let _ = write!(s, "{},{key}", p.phase);
            for g in 0..4 {
                for split in 0..2 {
                    let v = p.table[g][split][l];
                    if v.is_finite() {
                        let _ = write!(s, ",{v:.6}");
                    } else {
                        s.push(',');
                    }
                }
            }
            s.push('\n');
        }
    }
    s
}

/// Table I as a JSON value with the documented structure.
pub fn table1_value(e: &Evaluation) -> Value {
    let mut root = Map::new();
    for p in &e.phases {
        let mut groups = Map::new();
        for (g, group) in Group::ALL.iter().enumerate() {
            let mut splits = Map::new();
            for (k, split) in Split::ALL.iter().enumerate() {
                let mut levels = Map::new();
                for (l, key) in LEVEL_KEYS.iter().enumerate() {
                    levels.insert((*key).to_owned(), json_number(p.table[g][k][l]));
                }
                splits.insert(split.as_str().to_owned(), Value::Object(levels));
            }
            groups.insert(group.as_str().to_owned(), Value::Object(splits));
        }
        root.insert(p.phase.as_str().to_owned(), Value::Object(groups));
    }
    Value::Object(root)
}

/// The `schema` key of `table1.json` (docs/formats.md).
pub const TABLE1_SCHEMA: &str = "gazemap.table1/1";

/// `table1.json`: [`table1_value`] with its `schema` key, pretty-printed with a final newline.
pub fn table1_json(e: &Evaluation) -> String {
    let mut v = table1_value(e);
    if let Value::Object(root) = &mut v {
        root.insert("schema".into(), Value::String(TABLE1_SCHEMA.into()));
    }
    let mut s = serde_json::to_string_pretty(&v).expect("JSON values serialize");
    s.push('\n');
    s
}

fn levels_value(v: &[f64; 3]) -> Value {
    let mut m = Map::new();
    for (key, x) in LEVEL_KEYS.iter().zip(v) {
        m.insert((*key).to_owned(), json_number(*x));
    }
    Value::Object(m)
}

fn phase_value(p: &PhaseEvaluation) -> Value {
    let folds: Vec<Value> = p
        .folds
        .iter()
        .map(|f| {
            let split = |s: &crate::evaluate::SplitResult| {
                let mut groups = Map::new();
                for (g, c) in Group::ALL.iter().zip(&s.groups) {
                    let cov = c.coverage();
                    let mut m = Map::new();
                    m.insert("frames".into(), json!(c.n));
                    for (l, key) in LEVEL_KEYS.iter().enumerate() {
                        m.insert(
                            (*key).to_owned(),
                            cov.map_or(Value::Null, |c| json_number(c[l])),
                        );
                    }
                    groups.insert(g.as_str().to_owned(), Value::Object(m));
                }
                json!({
                    "coverage": groups,
                    "nlpd": json_number(s.nlpd),
                    "angular_error_deg": json_number(s.angular_error_deg),
                })
            };
            let se: Map<String, Value> = Group::ALL
                .iter()
                .zip(&f.train_sample_se)
                .map(|(g, row)| (g.as_str().to_owned(), levels_value(row)))
                .collect();
            json!({
                "test_driver": f.test_driver,
                "train_drivers": f.train_drivers,
                "train_frames": f.n_train,
                "train_frames_evaluated": f.n_train_evaluated,
                "train_sample_se": se,
                "test_frames": f.n_test,
                "calibration_drivers": f.calibration_drivers,
                "gp": { "theta": f.theta, "phi": f.phi },
                "train": split(&f.train),
                "test": split(&f.test),
                "solid_angle_95_sr": json_number(f.solid_angle_95_sr),
                "solid_angle_95_sphere_share": json_number(f.solid_angle_95_share),
                "solid_angle_sphere_share": levels_value(&f.solid_angle_share),
                "plus_fold_drivers": f.plus_fold_drivers,
            })
        })
        .collect();
    let markers: Vec<Value> = p
        .markers
        .iter()
        .map(|m| {
            json!({
                "marker": m.marker,
                "name": m.name,
                "table_group": m.group.map(|g| g.as_str()),
                "test_frames": m.n_test,
                "test": { "ci50": json_number(m.test_coverage[0]), "ci75": json_number(m.test_coverage[1]), "ci95": json_number(m.test_coverage[2]) },
                "train": { "ci50": json_number(m.train_coverage[0]), "ci75": json_number(m.train_coverage[1]), "ci95": json_number(m.train_coverage[2]) },
                "test_angular_error_deg": json_number(m.test_angular_error_deg),
            })
        })
        .collect();
    let se: Map<String, Value> = Group::ALL
        .iter()
        .zip(&p.train_sample_se)
        .map(|(g, row)| (g.as_str().to_owned(), levels_value(row)))
        .collect();
    let reliability: Map<String, Value> = Group::ALL
        .iter()
        .zip(&p.reliability)
        .map(|(g, row)| {
            (
                g.as_str().to_owned(),
                Value::Array(row.iter().map(|c| json_number(*c)).collect()),
            )
        })
        .collect();
    json!({
        "reliability": {
            "levels": crate::evaluate::RELIABILITY_LEVELS,
            "test_coverage": reliability,
        },
        "train_sample": {
            "train_frames_evaluated": p.train_frames_evaluated[0],
            "train_frames": p.train_frames_evaluated[1],
            "table1_train_se": se,
        },
        "metrics": {
            "nlpd": { "train": json_number(p.nlpd[0]), "test": json_number(p.nlpd[1]) },
            "angular_error_deg": { "train": json_number(p.angular_error_deg[0]), "test": json_number(p.angular_error_deg[1]) },
            "solid_angle_95_sphere_share": json_number(p.solid_angle_95_share),
            "solid_angle_sphere_share": levels_value(&p.solid_angle_share),
            "solid_angle_sphere_share_by_group": Group::ALL
                .iter()
                .zip(&p.solid_angle_share_by_group)
                .map(|(g, row)| (g.as_str().to_owned(), levels_value(row)))
                .collect::<Map<String, Value>>(),
        },
        "markers": markers,
        "folds": folds,
        "figure_fold": p.figure.test_driver,
    })
}

/// `report.json`: the model options, Table I, the extra metrics, per-marker and per-fold
/// numbers.
pub fn report_json(e: &Evaluation) -> String {
    let mut phases = Map::new();
    for p in &e.phases {
        phases.insert(p.phase.as_str().to_owned(), phase_value(p));
    }
    let v = json!({
        "schema": "gazemap.evaluation/1",
        "model": e.model,
        "region": e.region.as_str(),
        "train_sample": e.train_sample,
        "table_groups": e.table_groups.source,
        "table1": table1_value(e),
        "phases": phases,
    });
    let mut s = serde_json::to_string_pretty(&v).expect("JSON values serialize");
    s.push('\n');
    s
}

/// The beyond-the-paper metrics and the per-marker table, as Markdown.
pub fn metrics_markdown(e: &Evaluation) -> String {
    let mut s = String::new();
    s.push_str(
        "| phase | 95% region, mean solid angle (% of sphere, test) | angular error of μ, train / test (°) | NLPD, train / test (nats) |\n|---|---:|---:|---:|\n",
    );
    for p in &e.phases {
        let _ = writeln!(
            s,
            "| {} | {:.2}% | {:.2} / {:.2} | {:.3} / {:.3} |",
            p.phase,
            100.0 * p.solid_angle_95_share,
            p.angular_error_deg[0],
            p.angular_error_deg[1],
            p.nlpd[0],
            p.nlpd[1]
        );
    }
    for p in &e.phases {
        let _ = writeln!(
            s,
            "\n{} — per marker (test frames pooled over folds)\n\n| marker | name | test frames | 50% | 75% | 95% | angular error (°) |\n|---:|---|---:|---:|---:|---:|---:|",
            phase_title(p.phase)
        );
        for m in &p.markers {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {:.2} |",
                m.marker,
                m.name,
                m.n_test,
                percent(m.test_coverage[0]),
                percent(m.test_coverage[1]),
                percent(m.test_coverage[2]),
                m.test_angular_error_deg
            );
        }
    }
    s
}

/// Table I for a terminal: fixed-width columns.
pub fn table1_terminal(e: &Evaluation) -> String {
    let mut s = String::new();
    let _ = write!(s, "{:<8}", "CI");
    for g in Group::ALL {
        let _ = write!(s, "{:>24}", g.title());
    }
    let _ = write!(s, "\n{:<8}", "");
    for _ in Group::ALL {
        let _ = write!(s, "{:>12}{:>12}", "train", "test");
    }
    s.push('\n');
    for p in &e.phases {
        let _ = writeln!(s, "{}", phase_title(p.phase));
        for (l, name) in LEVEL_NAMES.iter().enumerate() {
            let _ = write!(s, "{name:<8}");
            for g in 0..4 {
                for split in 0..2 {
                    let _ = write!(s, "{:>12}", percent(p.table[g][split][l]));
                }
            }
            s.push('\n');
        }
    }
    s
}

/// Table I's test entries of several evaluations side by side (one row block per phase and
/// level, one row per evaluation), with the mean 95% solid angle and the test NLPD: the
/// comparison of presets and variants.
pub fn table1_side_by_side(evaluations: &[(&str, &Evaluation)]) -> String {
    let mut s = String::from(
        "| phase | level | variant | All | Left WS | Right WS | Outside WS | 95% region (% of sphere) | NLPD |\n|---|---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    let Some((_, first)) = evaluations.first() else {
        return s;
    };
    for (k, p) in first.phases.iter().enumerate() {
        for (l, name) in LEVEL_NAMES.iter().enumerate() {
            for (label, e) in evaluations {
                let Some(q) = e.phases.get(k).filter(|q| q.phase == p.phase) else {
                    continue;
                };
                let _ = write!(s, "| {} | {name} | {label} |", p.phase);
                for g in 0..4 {
                    let _ = write!(s, " {} |", percent(q.table[g][1][l]));
                }
                let _ = writeln!(
                    s,
                    " {:.2}% | {:.3} |",
                    100.0 * q.solid_angle_95_share,
                    q.nlpd[1]
                );
            }
        }
    }
    s
}
