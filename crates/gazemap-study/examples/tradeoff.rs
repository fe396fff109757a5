//! Issue 12's trade-off of confidence regions, coverage against area: reads the `report.json`
//! of several `gazemap evaluate` runs (one per variant: homoscedastic / heteroscedastic /
//! correlated, with and without conformal quantiles, split-style or jackknife+ / CV+) and
//! writes `tradeoff.md` (per phase, variant and level: each marker group's held-out coverage
//! and the mean solid angle of its frames' regions) and `tradeoff.png` (one panel per phase ×
//! marker group: coverage at 50, 75 and 95% against the mean region, log scale, one line per
//! variant, the nominal levels with the goal's ±2-point bands). `bench/study/variants.sh`
//! runs the variants and then this example.
//!
//! ```text
//! cargo run --release -p gazemap-study --example tradeoff -- OUT_DIR "LABEL=REPORT_DIR" …
//! ```
//!
//! A report without the per-group areas (`metrics.solid_angle_sphere_share_by_group`, written
//! since issue 12's jackknife+) is refused with its path.

use std::path::{Path, PathBuf};

use gazemap_study::figure::{FAMILY, ensure_font};
use plotters::prelude::*;
use serde_json::Value;

const PHASES: [&str; 2] = ["parked", "driving"];
const GROUPS: [(&str, &str); 4] = [
    ("all", "all markers"),
    ("left_windshield", "left windshield"),
    ("right_windshield", "right windshield"),
    ("outside_windshield", "outside the windshield"),
];
const LEVELS: [(&str, f64); 3] = [("ci50", 50.0), ("ci75", 75.0), ("ci95", 95.0)];

/// One variant's numbers: `[phase][group][level]` coverage and area, percent.
struct Variant {
    label: String,
    coverage: [[[f64; 3]; 4]; 2],
    area: [[[f64; 3]; 4]; 2],
}

fn read_variant(label: &str, dir: &Path) -> Result<Variant, String> {
    let path = dir.join("report.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let r: Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut v = Variant {
        label: label.to_owned(),
        coverage: [[[f64::NAN; 3]; 4]; 2],
        area: [[[f64::NAN; 3]; 4]; 2],
    };
    for (pi, phase) in PHASES.iter().enumerate() {
        let Some(p) = r["phases"].get(phase) else {
            continue;
        };
        let by_group = &p["metrics"]["solid_angle_sphere_share_by_group"];
        if by_group.is_null() {
            return Err(format!(
                "{}: no metrics.solid_angle_sphere_share_by_group (an older report)",
                path.display()
            ));
        }
        for (gi, (g, _)) in GROUPS.iter().enumerate() {
            for (li, (key, _)) in LEVELS.iter().enumerate() {
                let num = |x: &Value| x.as_f64().map_or(f64::NAN, |x| 100.0 * x);
                v.coverage[pi][gi][li] = num(&r["table1"][phase][g]["test"][key]);
                v.area[pi][gi][li] = num(&by_group[g][key]);
            }
        }
    }
    Ok(v)
}

fn table(variants: &[Variant]) -> String {
    let mut s = String::from(
        "Held-out coverage of each marker group's frames (mean over folds) and, in brackets, the \
         mean solid angle of those frames' regions (% of the sphere).\n\n\
         | phase | level | variant | All | Left WS | Right WS | Outside WS |\n\
         | --- | --- | --- | ---: | ---: | ---: | ---: |\n",
    );
    for (pi, phase) in PHASES.iter().enumerate() {
        for (li, (_, level)) in LEVELS.iter().enumerate() {
            for v in variants {
                if v.coverage[pi].iter().all(|g| g[li].is_nan()) {
                    continue;
                }
                let cells: Vec<String> = (0..4)
                    .map(|gi| {
                        format!(
                            "{:.2}% ({:.2}%)",
                            v.coverage[pi][gi][li], v.area[pi][gi][li]
                        )
                    })
                    .collect();
                s.push_str(&format!(
                    "| {phase} | {level:.0}% | {} | {} |\n",
                    v.label,
                    cells.join(" | ")
                ));
            }
        }
    }
    s
}

const PANEL: (u32, u32) = (560, 430);
const LEGEND_HEIGHT: u32 = 170;

fn palette(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(90, 90, 90),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

fn figure(variants: &[Variant]) -> Result<Vec<u8>, Box<dyn std::error::Error>> {
    ensure_font();
    let (w, h) = (4 * PANEL.0, 2 * PANEL.1 + LEGEND_HEIGHT);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let (plots, legend) = root.split_vertically(2 * PANEL.1);
        // The x range: every finite area, with margin, on a log scale.
        let areas: Vec<f64> = variants
            .iter()
            .flat_map(|v| v.area.iter().flatten().flatten().copied())
            .filter(|a| a.is_finite() && *a > 0.0)
            .collect();
        let lo = areas
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .max(1e-3)
            / 1.3;
        let hi = areas.iter().copied().fold(0.0, f64::max).min(100.0) * 1.3;
        for (k, panel) in plots.split_evenly((2, 4)).iter().enumerate() {
            let (pi, gi) = (k / 4, k % 4);
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{}, {}", PHASES[pi], GROUPS[gi].1), (FAMILY, 19))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(48)
                .build_cartesian_2d((lo..hi).log_scale(), 30.0..101.0)?;
            chart
                .configure_mesh()
                .x_desc("mean region of the group's frames (% of the sphere)")
                .y_desc("held-out coverage (%)")
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 14))
                .light_line_style(RGBColor(238, 238, 238))
                .x_label_formatter(&|x| {
                    if *x >= 1.0 {
                        format!("{x:.0}")
                    } else {
                        format!("{x:.2}")
                    }
                })
                .draw()?;
            let band = RGBColor(120, 200, 120).mix(0.25);
            for (_, level) in LEVELS {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(lo, level - 2.0), (hi, level + 2.0)],
                    band.filled(),
                )))?;
                chart.draw_series(LineSeries::new(
                    vec![(lo, level), (hi, level)],
                    RGBColor(60, 140, 60).stroke_width(1),
                ))?;
            }
            for (vi, v) in variants.iter().enumerate() {
                let color = palette(vi);
                let points: Vec<(f64, f64)> = (0..3)
                    .map(|li| (v.area[pi][gi][li], v.coverage[pi][gi][li]))
                    .filter(|(a, c)| a.is_finite() && *a > 0.0 && c.is_finite())
                    .collect();
                chart.draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))?;
                // Circles at 50 and 75%, a triangle at 95%.
                chart.draw_series(points.iter().enumerate().map(|(li, &(x, y))| {
                    if li == 2 {
                        TriangleMarker::new((x, y), 6, color.filled()).into_dyn()
                    } else {
                        Circle::new((x, y), 4, color.filled()).into_dyn()
                    }
                }))?;
            }
        }
        // The legend: one entry per variant, in columns.
        legend.fill(&WHITE)?;
        let cols = 3usize;
        let col_w = (w as usize - 40) / cols;
        for (vi, v) in variants.iter().enumerate() {
            let (cx, cy) = (20 + (vi % cols) * col_w, 14 + (vi / cols) * 24);
            let color = palette(vi);
            legend.draw(&PathElement::new(
                vec![(cx as i32, cy as i32 + 8), (cx as i32 + 34, cy as i32 + 8)],
                color.stroke_width(3),
            ))?;
            legend.draw(&Text::new(
                v.label.clone(),
                (cx as i32 + 42, cy as i32),
                (FAMILY, 16),
            ))?;
        }
        let note = "circles: 50% and 75%, triangle: 95%; green: nominal level ± 2 points \
                    (the goal); x: log scale, 100% = the whole sphere";
        legend.draw(&Text::new(
            note,
            (20, LEGEND_HEIGHT as i32 - 26),
            (FAMILY, 15),
        ))?;
        root.present()?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or("RGB buffer of the wrong size")?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)?;
    Ok(out.into_inner())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((out, specs)) = args.split_first() else {
        eprintln!("usage: tradeoff OUT_DIR LABEL=REPORT_DIR …");
        std::process::exit(2);
    };
    if specs.is_empty() {
        eprintln!("usage: tradeoff OUT_DIR LABEL=REPORT_DIR …");
        std::process::exit(2);
    }
    let mut variants = Vec::new();
    for spec in specs {
        let Some((label, dir)) = spec.rsplit_once('=') else {
            eprintln!("{spec:?}: expected LABEL=REPORT_DIR");
            std::process::exit(2);
        };
        match read_variant(label, Path::new(dir)) {
            Ok(v) => variants.push(v),
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(2);
            }
        }
    }
    let out = PathBuf::from(out);
    std::fs::create_dir_all(&out)?;
    let md = table(&variants);
    let png = figure(&variants)?;
    gazemap_formats::write_together(|| -> Result<(), gazemap_formats::FormatError> {
        gazemap_formats::write_bytes_atomic(&out.join("tradeoff.md"), md.as_bytes())?;
        gazemap_formats::write_bytes_atomic(&out.join("tradeoff.png"), &png)
    })?;
    print!("{md}");
    eprintln!("wrote {}", out.join("tradeoff.png").display());
    Ok(())
}
