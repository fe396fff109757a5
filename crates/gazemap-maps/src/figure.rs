//! Whole pictures: one frame's gaze map (the paper's Fig. 6: heat map, white 50% and 95%
//! contours, the target marker as a black circle, legend, caption) and a drive's accumulated
//! map with the shares beside it, on a background (a photo, or the schematic cabin view).

use nalgebra::Point3;

use crate::MapError;
use crate::contour::{CONTOUR_POINTS, Contour};
use crate::density::DirectionDensity;
use crate::map::{MapOptions, MapSceneRef};
use crate::render::{self, HeatStyle, Overlay, Rgb};
use gazemap_study::RegionKind;

/// The contour levels drawn, innermost first.
pub const CONTOUR_LEVELS: [f64; 2] = [0.50, 0.95];

/// Opacity of the heat map's top colour.
pub const HEAT_OPACITY: f32 = 0.85;

/// What one frame's picture shows.
#[derive(Debug, Clone)]
pub struct FramePicture<'a> {
    /// Head position, C.
    pub head: Point3<f64>,
    /// The prediction, if the frame has one.
    pub density: Option<&'a DirectionDensity>,
    /// The region kind of the contours (the evaluation's).
    pub region: RegionKind,
    /// The target marker (position in C, label), when the frame is labelled.
    pub target: Option<(Point3<f64>, String)>,
    /// Caption lines.
    pub title: Vec<String>,
}

/// Renders one frame (see the module documentation). Returns the picture and the frame's mass
/// in the image.
pub fn render_frame(
    view: &MapSceneRef<'_>,
    background: &Rgb,
    picture: &FramePicture<'_>,
    options: &MapOptions,
) -> Result<(Rgb, f64), MapError> {
    let mut canvas = background.clone();
    let mut overlay = Overlay {
        title: picture.title.clone(),
        ..Overlay::default()
    };
    let mut style = HeatStyle {
        scale_max: 0.0,
        legend_title: "P(gaze in pixel)".to_owned(),
        opacity: HEAT_OPACITY,
    };
    let mut mass = 0.0;
    if let Some(density) = picture.density {
        let map = view.frame_map(&picture.head, density, options);
        mass = map.mass();
        style.scale_max = f64::from(map.max());
        render::blend_heat(&mut canvas, &map.to_dense(), &style);
        for level in CONTOUR_LEVELS {
            let region = density
                .region(picture.region, level)
                .map_err(|e| MapError::Render {
                    message: e.to_string(),
                })?;
            let c = Contour::of_region(view, &picture.head, density, &region, CONTOUR_POINTS);
            overlay.contours.push((c, format!("{:.0}%", level * 100.0)));
        }
        overlay.title.push(format!(
            "{:.1}% of the probability in the image",
            100.0 * mass
        ));
    }
    if let Some((p, label)) = &picture.target {
        overlay.target = view.pixel_of_point(p).map(|px| (px, label.clone()));
    }
    render::draw_overlay(&mut canvas, &overlay, &style)?;
    Ok((canvas, mass))
}

/// Renders an accumulated map (image-sized sums of pixel probabilities) with caption and notes.
pub fn render_accumulated(
    background: &Rgb,
    acc: &[f64],
    title: Vec<String>,
    notes: Vec<String>,
) -> Result<Rgb, MapError> {
    let mut canvas = background.clone();
    let max = acc.iter().copied().fold(0.0, f64::max);
    let style = HeatStyle {
        scale_max: max,
        legend_title: "frames per pixel".to_owned(),
        opacity: HEAT_OPACITY,
    };
    let values: Vec<f32> = acc.iter().map(|v| *v as f32).collect();
    render::blend_heat(&mut canvas, &values, &style);
    render::draw_overlay(
        &mut canvas,
        &Overlay {
            title,
            notes,
            ..Overlay::default()
        },
        &style,
    )?;
    Ok(canvas)
}
