//! Fig. 5 of the paper: the normalized distances (Eq. 3) `(dθ, dφ)` of every training and test
//! sample of one fold, with the circles of the 50, 75 and 95% regions (radius
//! `√(−2 ln(1 − p))`), rendered with `plotters` into memory and encoded as PNG bytes; and the
//! reliability diagram of each marker group ([`render_reliability_png`]). No I/O.
//!
//! Text uses DejaVu Sans, embedded (`assets/DejaVuSans.ttf`, Bitstream Vera licence with the
//! DejaVu changes in the public domain; `assets/DejaVuSans-LICENSE.txt`).

use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::StudyError;
use crate::evaluate::FigureData;
use crate::region::{TABLE_LEVELS, chi2_2dof_radius};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// The family name the embedded font is registered under (for other figures, e.g. the maps).
pub const FAMILY: &str = "gazemap-sans";

/// Registers the embedded DejaVu Sans with plotters under [`FAMILY`] (once).
pub fn ensure_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // The embedded file is a valid TrueType font (a unit test renders with it).
        let _ = register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// Width and height of the figure, pixels.
pub const FIGURE_SIZE: (u32, u32) = (900, 800);

fn plot_error(e: impl std::fmt::Display) -> StudyError {
    StudyError::Figure {
        message: e.to_string(),
    }
}

/// Renders Fig. 5 of one fold into an RGB buffer (`FIGURE_SIZE`, row-major, 3 bytes a pixel).
pub fn render_fig5_rgb(data: &FigureData) -> Result<Vec<u8>, StudyError> {
    ensure_font();
    let (w, h) = FIGURE_SIZE;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let r95 = chi2_2dof_radius(0.95)?;
        // Axis range: the 95% circle with margin, or the bulk of the points (99th percentile).
        let mut radii: Vec<f64> = data
            .train
            .iter()
            .chain(&data.test)
            .map(|d| d[0].abs().max(d[1].abs()))
            .filter(|r| r.is_finite())
            .collect();
        radii.sort_by(f64::total_cmp);
        let q99 = radii
            .get((radii.len() as f64 * 0.99) as usize)
            .copied()
            .unwrap_or(r95);
        let lim = (r95 * 1.4).max(q99 * 1.05).min(12.0);
        let title = format!(
            "Normalized distance to the predicted mean — {}, held-out driver {}",
            data.phase, data.test_driver
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FAMILY, 20))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(56)
            .build_cartesian_2d(-lim..lim, -lim..lim)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("dθ = (θ_true − μθ) / σθ")
            .y_desc("dφ = (φ_true − μφ) / σφ")
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(plot_error)?;
        let train_color = RGBColor(70, 110, 200).mix(0.25);
        let test_color = RGBColor(220, 60, 40).mix(0.6);
        let inside = |d: &&[f64; 2]| d[0].abs() <= lim && d[1].abs() <= lim;
        chart
            .draw_series(
                data.train
                    .iter()
                    .filter(inside)
                    .map(|d| Circle::new((d[0], d[1]), 1, train_color.filled())),
            )
            .map_err(plot_error)?
            .label(format!("training samples ({})", data.train.len()))
            .legend(move |(x, y)| Circle::new((x, y), 4, train_color.filled()));
        chart
            .draw_series(
                data.test
                    .iter()
                    .filter(inside)
                    .map(|d| Circle::new((d[0], d[1]), 2, test_color.filled())),
            )
            .map_err(plot_error)?
            .label(format!("test samples ({})", data.test.len()))
            .legend(move |(x, y)| Circle::new((x, y), 4, test_color.filled()));
        let styles = [
            RGBColor(30, 30, 30),
            RGBColor(30, 140, 60),
            RGBColor(150, 40, 160),
        ];
        for (&level, color) in TABLE_LEVELS.iter().zip(styles) {
            let r = chi2_2dof_radius(level)?;
            let circle: Vec<(f64, f64)> = (0..=360)
                .map(|k| {
                    let t = (k as f64).to_radians();
                    (r * t.cos(), r * t.sin())
                })
                .collect();
            chart
                .draw_series(LineSeries::new(circle, color.stroke_width(3)))
                .map_err(plot_error)?
                .label(format!("{:.0}% region (r = {r:.2})", 100.0 * level))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x - 10, y), (x + 10, y)], color.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .label_font((FAMILY, 15))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(buf)
}

/// Renders Fig. 5 of one fold as PNG bytes.
pub fn render_fig5_png(data: &FigureData) -> Result<Vec<u8>, StudyError> {
    let rgb = render_fig5_rgb(data)?;
    let (w, h) = FIGURE_SIZE;
    let img = image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| StudyError::Figure {
        message: "RGB buffer of the wrong size".to_owned(),
    })?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(plot_error)?;
    Ok(out.into_inner())
}

/// Width and height of a reliability diagram, pixels.
pub const RELIABILITY_SIZE: (u32, u32) = (760, 700);

/// The reliability diagram of one marker group: the held-out drivers' coverage of the ellipse
/// against its nominal level, 5% to 95% ([`crate::evaluate::RELIABILITY_LEVELS`]), one curve
/// per phase, with the diagonal and the ±2-point band of issue 12's goal. PNG bytes.
pub fn render_reliability_png(
    e: &crate::Evaluation,
    group: crate::Group,
) -> Result<Vec<u8>, StudyError> {
    use crate::evaluate::RELIABILITY_LEVELS;
    ensure_font();
    let (w, h) = RELIABILITY_SIZE;
    let g = crate::Group::ALL
        .iter()
        .position(|x| *x == group)
        .expect("a group of the table");
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let title = format!(
            "Reliability — {}, preset {}, held-out drivers",
            group.title(),
            e.model.preset.as_str()
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FAMILY, 20))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..100.0, 0.0..100.0)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("nominal level (%)")
            .y_desc("test frames inside the region (%)")
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(plot_error)?;
        let band = RGBColor(120, 200, 120).mix(0.25);
        chart
            .draw_series(std::iter::once(Polygon::new(
                vec![
                    (0.0, 2.0),
                    (98.0, 100.0),
                    (100.0, 100.0),
                    (100.0, 98.0),
                    (2.0, 0.0),
                    (0.0, 0.0),
                ],
                band.filled(),
            )))
            .map_err(plot_error)?
            .label("nominal ± 2 points")
            .legend(move |(x, y)| {
                Rectangle::new([(x - 10, y - 5), (x + 10, y + 5)], band.filled())
            });
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, 0.0), (100.0, 100.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(plot_error)?;
        let colors = [RGBColor(40, 90, 200), RGBColor(210, 70, 30)];
        for (p, color) in e.phases.iter().zip(colors.iter().cycle()) {
            let color = *color;
            let points: Vec<(f64, f64)> = RELIABILITY_LEVELS
                .iter()
                .zip(&p.reliability[g])
                .filter(|(_, c)| c.is_finite())
                .map(|(l, c)| (100.0 * l, 100.0 * c))
                .collect();
            if points.is_empty() {
                continue;
            }
            chart
                .draw_series(LineSeries::new(points.clone(), color.stroke_width(3)))
                .map_err(plot_error)?
                .label(format!(
                    "{} (95%: {:.1}%)",
                    p.phase,
                    100.0 * p.reliability[g][RELIABILITY_LEVELS.len() - 1]
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x - 10, y), (x + 10, y)], color.stroke_width(3))
                });
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y), 3, color.filled())),
                )
                .map_err(plot_error)?;
        }
        chart
            .configure_series_labels()
            .label_font((FAMILY, 15))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| StudyError::Figure {
        message: "RGB buffer of the wrong size".to_owned(),
    })?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(plot_error)?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use gazemap_formats::Phase;

    #[test]
    fn fig5_renders_points_circles_and_text() {
        let data = FigureData {
            phase: Phase::Parked,
            test_driver: "d01".into(),
            train: (0..500)
                .map(|i| {
                    let t = i as f64 * 0.7;
                    [
                        t.sin() * (i % 7) as f64 * 0.4,
                        t.cos() * (i % 5) as f64 * 0.5,
                    ]
                })
                .collect(),
            test: vec![[0.5, -0.3], [1.5, 2.0], [-2.2, 0.1]],
        };
        let rgb = render_fig5_rgb(&data).unwrap();
        let (w, h) = FIGURE_SIZE;
        assert_eq!(rgb.len(), (w * h * 3) as usize);
        // Not blank: some dark pixels (text, axes, circles) and some coloured ones.
        let dark = rgb.chunks(3).filter(|p| p.iter().all(|&c| c < 80)).count();
        let red = rgb
            .chunks(3)
            .filter(|p| p[0] > 200 && p[1] < 150 && p[2] < 150)
            .count();
        assert!(dark > 2000, "dark pixels: {dark}");
        assert!(red > 5, "test points: {red}");
        let png = render_fig5_png(&data).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let back = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), FIGURE_SIZE);
        assert_eq!(back.into_raw(), rgb, "PNG is lossless");
    }
}
